"""The import graph the code promises: the co-simulation master (``sspmaster``) and the project
(``ftq_fmu``) are two packages, the master knowing nothing of the project; the core stands alone,
FMU adapters import the core by its real name, the sweep engine knows no model, and ``core/`` is
exactly what an FMU carries."""

import ast
import sys
from pathlib import Path

import pytest

import ftq_fmu
import sspmaster
from ftq_fmu.fmu.build import core_files, vendored_files

PKG = Path(ftq_fmu.__file__).parent
MASTER = Path(sspmaster.__file__).parent
PROJECT_LAYER = {"api", "cli", "systems", "metrics", "experiments", "studies", "tuning", "plots", "closed_loop"}


def imports(path: Path) -> list[tuple[int, str]]:
    """(level, dotted module) of every import in a file (level 0: absolute)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(0, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module or ""))
    return out


def test_the_core_imports_only_itself_and_the_standard_library():
    for path in sorted((PKG / "core").glob("*.py")):
        for level, mod in imports(path):
            if level == 0:
                assert mod.split(".")[0] in sys.stdlib_module_names, f"{path.name} imports {mod}"
            else:
                assert level == 1, f"{path.name} reaches outside core/: {'.' * level}{mod}"


def test_slaves_import_the_core_and_the_adapter_by_their_real_names():
    for path in sorted((PKG / "fmu" / "slaves").glob("*.py")):
        mods = {m for _, m in imports(path)}
        assert mods <= {m for m in mods if m.startswith("ftq_fmu.core.")} | {"ftq_fmu.fmu.slave_base"}, path.name
        assert "ftq_fmu.fmu.slave_base" in mods and any(m.startswith("ftq_fmu.core.") for m in mods), path.name
        # a slave is one adapter class over its table: it declares the table and the adapter's hooks only
        tree = ast.parse(path.read_text())
        classes = [n for n in tree.body if isinstance(n, ast.ClassDef)]
        assert len(classes) == 1, f"{path.name}: one slave class"
        members = {n.name for n in classes[0].body if isinstance(n, ast.FunctionDef)}
        assert members <= {"build", "publish", "publish_initial", "step", "_compute"}, f"{path.name}: {members}"


def test_an_fmu_carries_exactly_the_core_and_the_adapter():
    assert set(core_files()) == set((PKG / "core").glob("*.py"))
    assert {p.relative_to(PKG).as_posix() for p in vendored_files().values()} == {
        *(f"core/{p.name}" for p in core_files()),
        "fmu/slave_base.py",
        "fmu/block.py",
        "fmu/declaration.py",
        "fmu/_runtime.py",
    }


def _code_words(path: Path) -> set[str]:
    """The identifiers and string constants of a module's code (docstrings and comments left out)."""
    tree = ast.parse(path.read_text())
    docstrings = {
        id(n.body[0].value)
        for n in ast.walk(tree)
        if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef)) and ast.get_docstring(n) is not None
    }
    words = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            words.add(node.id)
        elif isinstance(node, ast.Attribute):
            words.add(node.attr)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            words.add(node.value)
    return words


def test_the_core_speaks_no_fmi():
    """The core states names, kinds, units, defaults and meanings: FMI's causalities, type names,
    array naming (``L[1]``) and host time handling live in fmu/ (declaration.py, slave_base.py)."""
    fmi = ("causality", "Fmi", "fmi", "Real", "Integer", "Boolean", "[{", "TOLERANCE")
    for path in sorted((PKG / "core").glob("*.py")):
        found = sorted(w for w in _code_words(path) for f in fmi if f in w)
        assert not found, f"core/{path.name} speaks FMI: {found}"
    # and the rule that did live there is enforced by the adapter: an FMU input is Real
    from ftq_fmu.core.variables import Table, Variable
    from ftq_fmu.fmu.declaration import scalars

    with pytest.raises(ValueError, match="input 'n' is Integer"):
        scalars(Table("b", "", [Variable("n", "input", 1)]))


def test_the_sweep_engine_imports_nothing_of_the_project_layer():
    for path in sorted((PKG / "sweep").glob("*.py")):
        for level, mod in imports(path):
            top = mod.split(".")[0]
            if level == 2:
                assert top not in PROJECT_LAYER, f"sweep/{path.name} imports ..{mod}"
            assert not (level == 0 and mod.startswith("ftq_fmu")), f"sweep/{path.name} imports {mod}"


def test_the_master_imports_nothing_of_the_project_and_names_none():
    """``sspmaster`` imports no ``ftq_fmu`` module, reaches no further than itself, and its code,
    C included, names no ftq, FTQ or quadrotor: a reader can take it without the project."""
    files = sorted(MASTER.rglob("*.py"))
    assert len(files) > 20
    for path in files:
        depth = len(path.relative_to(MASTER).parts) - 1  # 0: the package's own folder
        for level, mod in imports(path):
            where = path.relative_to(MASTER)
            assert not (level == 0 and mod.split(".")[0] == "ftq_fmu"), f"{where} imports {mod}"
            assert level <= depth + 1, f"{where} reaches outside sspmaster: {'.' * level}{mod}"
    for path in [*files, *sorted(MASTER.rglob("*.c"))]:
        text = path.read_text().lower()
        assert "ftq" not in text and "quadrotor" not in text, f"{path.relative_to(MASTER)} names the project"


def test_the_project_keeps_none_of_the_master():
    """What the master needs lives in ``sspmaster``: the project has no copy of its packages or of
    its support modules (errors keeps only the project's name for the master's base error)."""
    moved = ["cosim", "ssp", "outputs.py", "interrupts.py", "timeseries.py", "csvwriter.py", "config.py"]
    assert not [name for name in moved if (PKG / name).exists()]
    assert (PKG / "errors.py").read_text().count("class ") == 0


def _functions(root: Path):
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def _body_lines(fn) -> int:
    """A function's lines, its signature and docstring aside."""
    body = fn.body
    if (
        isinstance(body[0], ast.Expr)
        and isinstance(body[0].value, ast.Constant)
        and isinstance(body[0].value.value, str)
    ):
        body = body[1:]
    return body[-1].end_lineno - body[0].lineno + 1 if body else 0


def test_few_functions_are_long():
    """At most 6 functions in src/ whose bodies run over 60 lines (signature and docstring aside)."""
    long = [f"{p.name}:{fn.name} {_body_lines(fn)}" for root in (PKG, MASTER) for p, fn in _functions(root)]
    long = [entry for entry in long if int(entry.rsplit(" ", 1)[1]) > 60]
    assert len(long) <= 6, long


def test_figures_are_drawn_in_two_places():
    """matplotlib (directly, or through the engine's ``pyplot``) is used by the engine's generic plot and the
    project's figures, nowhere else."""
    users = {
        p.relative_to(PKG.parent).as_posix()
        for root in (PKG, MASTER)
        for p in root.rglob("*.py")
        if any(m.split(".")[0] == "matplotlib" for _, m in imports(p)) or "pyplot(" in p.read_text()
    }
    assert users == {"sspmaster/plotting.py", "ftq_fmu/plots.py"}


def _module_imports(path: Path, package: str, root: Path) -> set[str]:
    """The modules of ``package`` that ``path`` imports when it is imported (top-level statements only)."""
    here = path.relative_to(root.parent).with_suffix("").parts
    if here[-1] == "__init__":
        here = here[:-1] + ("__init__",)
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == package}
        elif isinstance(node, ast.ImportFrom):
            base = list(here[:-1])[: len(here) - node.level] if node.level else []
            module = ".".join([*base, *(node.module.split(".") if node.module else [])])
            if module.split(".")[0] == package:
                found.add(module)
                found |= {f"{module}.{a.name}" for a in node.names}
    return found


@pytest.mark.parametrize("package", ["sspmaster", "ftq_fmu"])
def test_no_import_cycle(package):
    """No module imports, at import time, a module that imports it back (through any chain)."""
    root = MASTER if package == "sspmaster" else PKG
    modules = {}
    for p in root.rglob("*.py"):
        name = ".".join(p.relative_to(root.parent).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = p
    graph = {
        name: {m for m in _module_imports(p, package, root) if m in modules and m != name}
        for name, p in modules.items()
    }
    # a package's __init__ importing its own submodules is how packages are built: not a cycle
    for name in graph:
        graph[name] = {m for m in graph[name] if not m.startswith(name + ".")}
    state: dict[str, int] = {}

    def visit(node, chain):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                raise AssertionError(" -> ".join([*chain[chain.index(nxt) :], nxt]))
            if nxt not in state:
                visit(nxt, [*chain, nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
