"""The generic runner: any SSP (archive or folder) or a bare FMU, nothing built, no model metrics.

``simulate(path, ...)`` opens the model, runs it with a ``Recorder`` (and the given manipulators)
and returns a ``CosimResult``.  ``run_system`` is the same on an already loaded ``System``: the
one run path a project's own layer (its runs, sweeps, figures) builds on.

A bare FMU becomes a one-component system named after its model identifier, with no connections,
taking its DefaultExperiment where it has one (as ``fmpy.simulate_fmu`` does: stop = start + 1 s
and fmpy's automatic output interval otherwise); its variables are recorded as
``<modelIdentifier>.<name>``.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .errors import SspError
from .execution import Execution
from .manipulators import ScheduledOverride, load_scenario
from .observers import ProgressObserver, Recorder
from .outputs import OutputFile
from .ssp.archive import Limits, use_limits
from .ssp.model import Component, DefaultExperiment, System
from .timeseries import TimeSeries
from .wiring import Wiring


@dataclass
class CosimResult:
    results: TimeSeries | None  # None when the run kept no results in memory (``keep=False``)
    wall_time: float
    n_steps: int
    step: float
    algorithm: str
    unconnected_inputs: list[str]
    stopped_by: str | None = None  # the component that asked to terminate, if one did
    end_time: float | None = None
    columns: list[str] | None = None  # what was recorded
    #: stepping on threads: {component: lane} where components stepped at once, else why not (a
    #: sentence); None for a run on one thread
    lanes: dict[str, int] | str | None = None
    #: stepping on threads: the components whose FMUs had interpreters of their own
    own_interpreters: list[str] | None = None

    def __getitem__(self, name: str):
        return self.results[name]


def fmu_system(path: Path) -> System:
    import zipfile

    from fmpy import read_model_description

    from .fmus import check_fmu_description
    from .ssp.archive import check_model_description

    try:
        with zipfile.ZipFile(path) as zf:
            check_model_description(zf.getinfo("modelDescription.xml").file_size, str(path))
            data = zf.read("modelDescription.xml")
        check_model_description(data, str(path))
        md = read_model_description(str(path))
    except SspError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile and fmpy raise several types
        raise SspError(f"not a readable FMU: {exc}", str(path)) from None
    check_fmu_description(md, "the FMU", str(path))
    name = md.coSimulation.modelIdentifier
    de = md.defaultExperiment
    start = float(de.startTime) if de is not None and de.startTime is not None else 0.0
    stop = float(de.stopTime) if de is not None and de.stopTime is not None else start + 1.0
    if de is not None and de.stepSize is not None:
        step = float(de.stepSize)
    else:
        from fmpy.util import auto_interval

        step = float(auto_interval(stop - start))
    comp = Component(name, path.name, path)
    return System(name, path, {name: comp}, [], DefaultExperiment(start, stop, step), kind="fmu")


@contextmanager
def open_model(path: str | Path, parameter_set: str | None = None, limits: Limits | None = None):
    """Yield the ``System`` of an ``.ssp`` archive, an SSP folder or an ``.fmu``, with the SSD's
    parameter sets named ``parameter_set`` applied (default: each component's first set).

    Everything extracted while the block runs (the archive, every component's FMU) draws on one
    budget of ``limits`` (``ssp.archive.Limits``; default its documented defaults)."""
    with use_limits(limits):
        with _open_model(Path(path), parameter_set) as system:
            yield system


@contextmanager
def _open_model(path: Path, parameter_set: str | None):
    from .ssp.reader import load_system, open_package

    if not path.exists():
        raise SspError("no such file or folder", str(path))
    if path.suffix.lower() == ".fmu" and path.is_file():
        if parameter_set is not None:
            raise SspError(f"a bare FMU has no parameter sets (asked for {parameter_set!r})", str(path))
        yield fmu_system(path)
        return
    if path.suffix.lower() == ".ssd":
        raise SspError(
            "this is a System Structure Description: pass the folder that holds it as "
            "SystemStructure.ssd (with its resources/), or an .ssp archive",
            str(path),
        )
    if path.is_file() and path.suffix.lower() not in (".ssp", ".zip"):
        raise SspError("expected an .ssp archive, an SSP folder or an .fmu", str(path))
    with open_package(path) as root:
        yield load_system(root, parameter_set=parameter_set)


def check_system(root: str | Path, ssd_name: str = "SystemStructure.ssd") -> tuple[str, ...]:
    """Check an SSP folder as a run does before it instantiates anything (every connector and bound
    parameter against its FMU's variables: name, causality, type), once for the default sets and once
    per named parameter set; return the set names.  The first problem is an ``SspError``."""
    from .fmus import FmuCache
    from .ssp.bulk import paused_gc
    from .ssp.reader import load_system

    cache = FmuCache()  # each FMU is extracted once for all the sets
    try:
        with paused_gc():
            names = load_system(root, ssd_name).parameter_sets
            for name in (None, *names):
                check_wiring(load_system(root, ssd_name, name), cache)
    finally:
        cache.close()
    return names


def check_wiring(system: System, cache, step: float | None = None, **kwargs) -> Wiring:
    """The system's ``Wiring`` from its FMUs' model descriptions (extracted once into ``cache``),
    nothing instantiated: every problem a run would find before it loads a binary is an ``SspError``."""
    label = system.ssd_path.name
    descriptions = {
        name: cache.get(comp.fmu_path, name, f"{label}:{comp.line} (component {name!r}, {comp.source})")[1]
        for name, comp in system.components.items()
    }
    exp = system.experiment
    return Wiring(system, descriptions, step or exp.step_size or 1.0, **kwargs)


def run_system(
    system: System,
    *,
    start: float | None = None,
    stop: float | None = None,
    step: float | None = None,
    algorithm: str = "jacobi",
    threads: int = 1,
    own_interpreters: list[str] | None = None,
    step_costs: dict[str, float] | None = None,
    parameters: dict | None = None,
    output: str | Path | None = None,
    variables: list[str] | None = None,
    decimation: int = 1,
    manipulators=(),
    progress: bool = False,
    strict_inputs: bool = False,
    override_connections: bool = False,
    fmu_cache=None,
    keep: bool = True,
    consumers=(),
    step_sizes: dict[str, float] | None = None,
    checkpoint: tuple | None = None,
    resume: str | Path | None = None,
    observers=(),
    checkpointed: dict | None = None,
) -> CosimResult:
    """Run a loaded system; a failing run's partial results are in ``exc.partial``.

    ``keep=False`` keeps no results in memory (they stream to ``output``); ``consumers`` get the
    recorded rows block by block (``Recorder``); ``step_sizes`` {component: seconds} steps components
    at multiples of the base step (multi-rate, ``algorithm``).  ``checkpoint=(path, seconds)`` writes the
    run's state to ``path`` every so many seconds; ``resume=path`` starts from such a checkpoint (its
    rows before the checkpoint's time are kept from the existing ``output``: ``checkpoint.py``).
    ``observers``: more observers of the run (``observers.Observer``); ``checkpointed``: {name: an
    object with ``state()`` and ``restore(state)``} whose running figures a checkpoint carries (the
    consumers' accumulators); ``algorithm``: a name of
    ``algorithm.ALGORITHMS`` or an algorithm object; ``threads`` > 1 (with a name): components step
    on that many threads where their FMUs allow it (``stepper.py``), ``own_interpreters`` naming the
    components whose FMUs get interpreters of their own (default: ``stepper.decide_isolated``, from
    ``step_costs``, {model identifier: seconds per step}, where it covers every FMU)."""
    from .algorithm import make_algorithm
    from .checkpoint import Checkpoint

    if isinstance(algorithm, str):
        algorithm = make_algorithm(algorithm, threads)
        if own_interpreters is not None:
            algorithm.isolate = set(own_interpreters)
        if step_costs is not None and hasattr(algorithm, "step_costs"):
            algorithm.step_costs = dict(step_costs)

    resume = Checkpoint.read(resume) if resume is not None and not isinstance(resume, Checkpoint) else resume
    reserved = output if isinstance(output, OutputFile) or output is None else OutputFile(output, "CSV output")
    earlier = resume.time - 0.5 * resume.h if resume is not None else None
    recorder = Recorder(variables, decimation, reserved, keep=keep, consumers=consumers, keep_rows_before=earlier)
    observers = [recorder, *observers] + ([ProgressObserver()] if progress else [])
    try:
        ex = Execution(
            system,
            start=start,
            stop=stop,
            step=step,
            algorithm=algorithm,
            parameters=parameters,
            observers=observers,
            manipulators=list(manipulators),
            strict_inputs=strict_inputs,
            fmu_cache=fmu_cache,
            override_connections=override_connections,
            step_sizes=step_sizes,
            checkpoint=checkpoint,
            resume=resume,
            recording={"decimation": decimation, "variables": variables},
            checkpointed=checkpointed,
        )
    except BaseException:
        if reserved is not None:
            reserved.discard()
        raise
    try:
        ex.run()
    except Exception as exc:
        exc.partial = recorder.result  # type: ignore[attr-defined]
        exc.partial_end = recorder.last_time if recorder.committed else None  # type: ignore[attr-defined]
        exc.partial_file = recorder.committed  # type: ignore[attr-defined]
        raise
    stopped = ex.stopped_by.component if ex.stopped_by is not None else None
    return CosimResult(
        recorder.result,
        ex.wall_time,
        ex.n_steps,
        ex.h,
        ex.algorithm.name,
        ex.unconnected_inputs,
        stopped,
        ex.time,
        recorder.columns,
        getattr(ex.algorithm, "lanes", None),
        sorted(getattr(ex.algorithm, "own", None) or []) or None,
    )


def simulate(
    path: str | Path,
    *,
    scenario: str | Path | None = None,
    overrides: list[ScheduledOverride] | None = None,
    parameter_set: str | None = None,
    limits: Limits | None = None,
    **kwargs,
) -> CosimResult:
    """Run an SSP or FMU with the parameter sets named ``parameter_set``, within ``limits``
    (``ssp.archive.Limits``); ``kwargs`` as for ``run_system``."""
    manipulators = scheduled(scenario, overrides)
    with open_model(path, parameter_set, limits) as system:
        return run_system(system, manipulators=manipulators, **kwargs)


def scheduled(scenario: str | Path | None, overrides: list[ScheduledOverride] | None) -> list:
    """The input overrides of a run: ``overrides``, then those of the ``scenario`` file."""
    return list(overrides or []) + (load_scenario(scenario) if scenario else [])
