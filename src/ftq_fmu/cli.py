"""The project's command line: ``python master/run.py system.ssp [options]`` (also ``ftq-run``).

The generic master's command line (``sspmaster.cli``) with this project's ``Host``: it builds
the project's archives and FMUs first, prints the quadrotor summary when those columns are there,
and draws the quadrotor figure for ``--plot``.  ``python -m sspmaster`` is the same without
them.
"""

from __future__ import annotations

from pathlib import Path

from sspmaster.cli import Host
from sspmaster.cli import build_parser as _generic_parser
from sspmaster.cli import run_main as _generic_main


class ProjectHost(Host):
    plot_help = "write a PNG: the quadrotor figure, or the recorded outputs"

    @property
    def prog(self) -> str:
        """As invoked: ftq-run, python master/run.py, python -m ftq_fmu."""
        from .options import invoked_as

        return invoked_as("ftq_fmu")

    def add_options(self, ap) -> None:
        ap.add_argument("--no-build", action="store_true", help="do not (re)build this project's FMUs and archives")

    def run(self, path: Path, args, **options):
        from .api import run

        return run(path, build=not args.no_build, keep_results=bool(args.plot), **options)

    def summary(self, res) -> list[str]:
        return res.metrics.lines() if getattr(res, "metrics", None) else []

    def plot(self, res, path, title: str):
        from .api import is_quadrotor
        from .plots import plot_outputs, plot_run

        by_role = res.by_role()  # the run figure names the parts by role (api.component_roles)
        return (plot_run if is_quadrotor(by_role.columns) else plot_outputs)(by_role, path, title)


def build_parser(prog: str | None = None):
    """The project's run command's options (the README's tests read them)."""
    return _generic_parser(prog, ProjectHost())


def run_main(argv=None, project: bool = True) -> int:
    """The project's command line; ``project=False``: the generic master's."""
    return _generic_main(argv, ProjectHost() if project else None)
