import hashlib
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

# Build products (FMUs, archives) go to a cache of this checkout, never into the working tree: the
# tests leave a user's checkout (and CI's) as they found it.  Subprocesses inherit it.
from ftq_fmu.paths import CHECKOUT, cache_dir  # noqa: E402

_checkout = hashlib.sha256(str(CHECKOUT).encode()).hexdigest()[:10]
os.environ.setdefault("FTQ_BUILD_DIR", str(cache_dir() / f"tests-{_checkout}"))


import subprocess  # noqa: E402

import pytest  # noqa: E402
from builds import BUILD_KINDS  # noqa: E402

#: the tests that use the portable build besides those that take ``build_kind`` (its CPython takes
#: minutes to build once per user cache)
_PORTABLE_USERS = (
    "test_portable.py",
    "test_old_glibc.py",
    "test_other_pythons.py",
    "test_fmu_contents.py",
    "test_pythonfmu066.py",
)
_PORTABLE_AHEAD = "from ftq_fmu.fmu.build import build\n[build(portable=True, fmi=fmi, quiet=True) for fmi in (2, 3)]"
_ahead: list[subprocess.Popen] = []


def pytest_collection_finish(session):
    """Where the run has tests of the portable build, build it in a process of its own from the start,
    on the core the tests leave free (its fixtures then find it built, or wait on its locks; a failure
    there is theirs to report when they build it themselves)."""
    if any(
        Path(str(item.fspath)).name in _PORTABLE_USERS or "build_kind" in getattr(item, "fixturenames", ())
        for item in session.items
    ):
        cmd = [sys.executable, "-c", _PORTABLE_AHEAD]
        _ahead.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))


def pytest_sessionfinish(session, exitstatus):
    for proc in _ahead:  # a run that ended early does not leave it building
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=60)


def _build_command(script_name: str, dest: Path) -> list[str]:
    script = Path(__file__).parent / "fmus" / script_name
    code = f"from pythonfmu.builder import FmuBuilder; print(FmuBuilder.build_FMU({str(script)!r}, dest={str(dest)!r}))"
    return [sys.executable, "-c", code]


def build_test_fmu(script_name: str, dest: Path) -> Path:
    """A test slave of tests/fmus/ built with pythonfmu in a child process (its source never loads here)."""
    proc = subprocess.run(_build_command(script_name, dest), check=True, capture_output=True, text=True)
    return Path(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def wide_fmus(tmp_path_factory):
    """tests/fmus/ftq_wide_source_slave.py and ftq_wide_sink_slave.py (10^5 outputs, 10^5 inputs),
    built at once in two child processes (about 10 s each)."""
    dest = tmp_path_factory.mktemp("wide_fmus")
    procs = [
        subprocess.Popen(_build_command(name, dest), stdout=subprocess.PIPE, text=True)
        for name in ("ftq_wide_source_slave.py", "ftq_wide_sink_slave.py")
    ]
    paths = []
    for proc in procs:
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0
        paths.append(Path(out.strip().splitlines()[-1]))
    return tuple(paths)


@pytest.fixture(scope="session")
def faulty_fmu(tmp_path_factory):
    """tests/fmus/ftq_faulty_slave.py built with pythonfmu in a child process."""
    return build_test_fmu("ftq_faulty_slave.py", tmp_path_factory.mktemp("faulty_fmu"))


@pytest.fixture(scope="session")
def types_fmu(tmp_path_factory):
    return build_test_fmu("ftq_types_slave.py", tmp_path_factory.mktemp("types_fmu"))


@pytest.fixture(scope="session")
def stopper_fmu(tmp_path_factory):
    return build_test_fmu("ftq_stopper_slave.py", tmp_path_factory.mktemp("stopper_fmu"))


@pytest.fixture(scope="module", params=BUILD_KINDS)
def build_kind(request) -> str:
    """A module's FMU tests run once on each build (``builds.built``)."""
    return request.param


@pytest.fixture(scope="session")
def portable_fmus3():
    """The portable FMI 3.0 FMUs (``build(portable=True, fmi=3)``, for older glibc), {name: path}, built
    into their own folder beside the everyday ones."""
    from ftq_fmu.fmu.build import build

    return {p.stem: p for p in build(portable=True, fmi=3)}
