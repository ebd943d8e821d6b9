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

from importlib import import_module

__version__ = "0.1.0"

#: the public names and the module each comes from, imported when first asked for: importing one
#: module of the master (``sspmaster.interpreters``, say) loads no other, and no FMI binding
_EXPORTS = {
    "CosimResult": "run",
    "Execution": "execution",
    "GaussSeidelAlgorithm": "algorithm",
    "JacobiAlgorithm": "algorithm",
    "Observer": "observers",
    "ProgressObserver": "observers",
    "Recorder": "observers",
    "ScheduledOverride": "manipulators",
    "Simulator": "simulator",
    "View": "execution",
    "Wiring": "wiring",
    "load_scenario": "manipulators",
    "open_model": "run",
    "run_system": "run",
    "simulate": "run",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
