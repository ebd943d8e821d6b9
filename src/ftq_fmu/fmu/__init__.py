"""pythonfmu adapters over the numerical core and the build that packages them as FMUs."""
