"""A fixed-step co-simulation master for FMI 2.0 CS FMUs described by an SSP, built on fmpy.

Shaped like libcosim: an ``Execution`` owns the instantiated components, time and cleanup; an
algorithm (``JacobiAlgorithm``, ``GaussSeidelAlgorithm``) steps them; observers record or report;
manipulators inject scenarios.  It knows nothing about quadrotors.
"""

from .algorithm import GaussSeidelAlgorithm, JacobiAlgorithm
from .execution import Execution, simulate_system
from .manipulators import ScheduledOverride, load_scenario
from .observers import ProgressObserver, Recorder

__all__ = [
    "Execution", "GaussSeidelAlgorithm", "JacobiAlgorithm", "ProgressObserver", "Recorder",
    "ScheduledOverride", "load_scenario", "simulate_system",
]  # fmt: skip
