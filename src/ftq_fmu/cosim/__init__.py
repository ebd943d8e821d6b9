"""A fixed-step co-simulation master for FMI 2.0 CS FMUs described by an SSP, built on fmpy.

Shaped like libcosim: an ``Execution`` owns the instantiated components (their FMI lifecycle is on
``Slave``), their values and time; an algorithm (``JacobiAlgorithm``, ``GaussSeidelAlgorithm``) owns
the connections and steps the components; observers record or report and manipulators inject
scenarios, both through a narrow ``View``.  ``simulate`` runs any SSP or FMU.  It knows nothing
about quadrotors.
"""

from .algorithm import GaussSeidelAlgorithm, JacobiAlgorithm
from .execution import Execution, View, simulate_system
from .manipulators import ScheduledOverride, load_scenario
from .observers import Observer, ProgressObserver, Recorder
from .run import CosimResult, open_model, run_system, simulate

__all__ = [
    "CosimResult",
    "Execution",
    "GaussSeidelAlgorithm",
    "JacobiAlgorithm",
    "Observer",
    "ProgressObserver",
    "Recorder",
    "ScheduledOverride",
    "View",
    "load_scenario",
    "open_model",
    "run_system",
    "simulate",
    "simulate_system",
]
