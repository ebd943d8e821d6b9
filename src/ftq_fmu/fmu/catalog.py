"""Which FMUs this project makes, found from what exists (nothing to register).

- **An FMU** is a slave script ``slaves/ftq_<block>_slave.py``: the one class in it that derives from
  the adapter (``BlockSlave``, ``SampledControllerSlave``) names the FMU (its model identifier, e.g.
  ``FtqPlant``); the script's core package inside the FMU is ``ftqcore_<block>_<build tag>``.  The class's
  ``role`` (``plant``, ``reference``, ``differentiator``, ``controller``) is how the project layer
  (``api.ROLES``) finds the component in a system whatever the SSD calls it.
- **Its start values** are its block table's defaults with, over them, the parameter set its
  component binds first in the paper's system (``ssp/systems/system.ssd``), else in the first other
  system that uses it (``paper_sets``): the SSDs are the one home of what binds what.
"""

from __future__ import annotations

import ast
import functools
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FtqError
from ..paths import SSP_DIR

SLAVES = Path(__file__).resolve().parent / "slaves"
PARAMETERS = SSP_DIR / "parameters"
PAPER_SYSTEM = "system.ssd"  # the paper's system: its components' first sets are the FMUs' start values
#: seconds per step of each of the project's FMUs (by model identifier), stepped serially in the
#: host's interpreter: what a run on threads chooses interpreters of their own from
#: (``sspmaster.stepper.decide_isolated``); measured on system.ssp and system_pid.ssp over 40 s
#: (``benchmarks/parallel.py`` measures them again); their ratios are what matters
STEP_COSTS = {
    "FtqReference": 12e-6,
    "FtqPlant": 28e-6,
    "FtqDifferentiator": 37e-6,
    "FtqController": 40e-6,
    "FtqPid": 21e-6,
}
_SCRIPT_PREFIX, _SCRIPT_SUFFIX = "ftq_", "_slave.py"


class FmuBuildError(FtqError):
    """An FMU could not be built or does not validate."""


@dataclass(frozen=True)
class FmuSpec:
    name: str  # model identifier and FMU file stem
    script: str  # slave script under slaves/
    package: str  # unique name of the bundled core package
    core: str = ""  # the core module whose VARIABLES table the slave declares (``plant``, ``trajectory``)
    role: str | None = None  # the slave class's ``role``: how the project's metrics and figures find it
    #: the folder the script is in (not part of what a build depends on: the script's text is)
    folder: Path = field(default=SLAVES, repr=False, compare=False)

    @property
    def filename(self) -> str:
        return f"{self.name}.fmu"


def _table_module(tree: ast.Module) -> str:
    """The core module the script takes ``VARIABLES`` from (``from ftq_fmu.core.plant import VARIABLES``)."""
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and any(a.name == "VARIABLES" for a in node.names):
            return (node.module or "").rsplit(".", 1)[-1]
    return ""


def slave_class(script: Path, text: str | None = None) -> ast.ClassDef:
    """The one slave class of ``script`` (a class with a base named ``...Slave``; ``text``: its
    source, if not read from the file), read, not imported: an FMU's source never enters the
    process that may run the FMU."""
    tree = ast.parse(script.read_text() if text is None else text, str(script))
    classes = [
        node
        for node in tree.body
        if isinstance(node, ast.ClassDef) and any(getattr(b, "id", "").endswith("Slave") for b in node.bases)
    ]
    if len(classes) != 1:
        found = [c.name for c in classes]
        raise FmuBuildError(f"{script}: needs exactly one slave class (a subclass of BlockSlave), found {found}")
    return classes[0]


def _class_constant(cls: ast.ClassDef, name: str):
    """The literal value of ``name = ...`` in the class body (None if absent)."""
    for node in cls.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    return None


def find_specs(folder: Path = SLAVES) -> dict[str, FmuSpec]:
    """{model identifier: FmuSpec} of every ``ftq_<block>_slave.py`` in ``folder``."""
    out = {}
    for script in sorted(folder.glob(f"{_SCRIPT_PREFIX}*{_SCRIPT_SUFFIX}")):
        block = script.name[len(_SCRIPT_PREFIX) : -len(_SCRIPT_SUFFIX)]
        core = _table_module(ast.parse(script.read_text(), str(script)))
        cls = slave_class(script)
        spec = FmuSpec(cls.name, script.name, f"ftqcore_{block}", core, _class_constant(cls, "role"), folder)
        if spec.name in out:
            raise FmuBuildError(f"{script}: model identifier {spec.name} is also {out[spec.name].script}'s")
        out[spec.name] = spec
    return out


SPECS = find_specs()


@functools.lru_cache(maxsize=1)
def paper_sets() -> dict[str, str | None]:
    """{FMU name: the parameter set (under ssp/parameters/) that, over the block's table defaults, gives
    it its start values}: the first set its component binds in the paper's system
    (``ssp/systems/system.ssd``), else in the first other system that uses it; None: the defaults."""
    from sspmaster.ssp.model import NS
    from sspmaster.ssp.xmlsafe import parse_file

    systems = SSP_DIR / "systems"
    ssds = [systems / PAPER_SYSTEM, *sorted(p for p in systems.glob("*.ssd") if p.name != PAPER_SYSTEM)]
    out: dict[str, str | None] = {}
    for ssd in ssds:
        for comp in parse_file(ssd).iterfind(".//ssd:Component", NS):
            name = Path(comp.get("source", "")).stem
            if name in SPECS and name not in out:
                binding = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
                out[name] = Path(binding.get("source")).name if binding is not None else None
    return {name: out.get(name) for name in SPECS}


def paper_set(name: str) -> Path | None:
    """The path of the FMU's paper parameter set (``paper_sets``); None: its table's defaults."""
    first = paper_sets()[name]
    return PARAMETERS / first if first else None


def paper_values(name: str) -> dict:
    """The values of the FMU's paper parameter set (``paper_sets``)."""
    from sspmaster.ssp.reader import read_ssv

    path = paper_set(name)
    if path is None:
        return {}
    if not path.is_file():
        raise FmuBuildError(f"{SPECS[name].filename}: its parameter set {path} is missing")
    return {p.name: p.value for p in read_ssv(path, str(path))}
