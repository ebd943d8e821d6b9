"""System Structure and Parameterization (SSP 1.0): read, validate and write SSD/SSV, package .ssp."""

from .model import Component, Connection, Connector, DefaultExperiment, Parameter, System
from .reader import load_system, open_package

__all__ = [
    "Component",
    "Connection",
    "Connector",
    "DefaultExperiment",
    "Parameter",
    "System",
    "load_system",
    "open_package",
]
