"""A fixed-step co-simulation master for FMI 2.0 and 3.0 co-simulation FMUs described by an SSP,
built on fmpy.

Shaped like libcosim: the system's ``Wiring`` (checks, stores, links; nothing instantiated), one
``Simulator`` per FMU instance (its FMI calls, its batched get/set, its state), an algorithm
(``JacobiAlgorithm``, multi-rate; ``GaussSeidelAlgorithm``) that owns the simulators and the
transfers and answers ``do_step(t)`` with the step it took, and a thin ``Execution`` (lifecycle,
loop, observers, manipulators, checkpoints).  Observers record or report and manipulators inject
scenarios, both through a narrow ``View``.  ``simulate`` runs any SSP or FMU.  It knows no
model: what it does differently for one exporter's FMUs is in ``quirks``, how an exporter's FMUs
get interpreters of their own is registered with ``interpreters``, and a project's command line is
a ``cli.Host``.
"""

from .algorithm import GaussSeidelAlgorithm, JacobiAlgorithm
from .execution import Execution, View
from .manipulators import ScheduledOverride, load_scenario
from .observers import Observer, ProgressObserver, Recorder
from .run import CosimResult, open_model, run_system, simulate
from .simulator import Simulator
from .wiring import Wiring

__version__ = "0.1.0"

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
    "Simulator",
    "Wiring",
    "simulate",
]
