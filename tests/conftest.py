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


def build_test_fmu(script_name: str, dest: Path) -> Path:
    """A test slave of tests/fmus/ built with pythonfmu in a child process (its source never loads here)."""
    script = Path(__file__).parent / "fmus" / script_name
    code = f"from pythonfmu.builder import FmuBuilder; print(FmuBuilder.build_FMU({str(script)!r}, dest={str(dest)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return Path(proc.stdout.strip().splitlines()[-1])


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
