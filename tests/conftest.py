import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))


import subprocess  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def faulty_fmu(tmp_path_factory):
    """tests/fmus/ftq_faulty_slave.py built with pythonfmu in a child process."""
    dest = tmp_path_factory.mktemp("faulty_fmu")
    script = Path(__file__).parent / "fmus" / "ftq_faulty_slave.py"
    code = f"from pythonfmu.builder import FmuBuilder; FmuBuilder.build_FMU({str(script)!r}, dest={str(dest)!r})"
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return dest / "FtqFaulty.fmu"
