"""What packaging with pythonfmu 0.6.6 (the portable FMI 2.0 build, ``fmu/portable.py`` PYTHONFMU: its
binary needs glibc 2.14 and GLIBCXX_3.4.22) asks of the FMI 2.0 adapter (``slave_base.py``),
checked on the portable and the everyday FMUs:

- its ``Fmi2Slave.__init__`` sets ``description``, ``author`` and ``license`` to None on the instance:
  the model description still carries the block's (``BlockSlave._DESCRIBED``);
- its binary reads a ``debug`` field of every log message, which pythonfmu 0.6.7 and newer do not
  make: in a Python host that imported such a pythonfmu before the FMU (the slave then runs on the
  host's package) the FMU logs and runs, and the host lives (``BlockSlave.log``; it crashed in
  ``PySlaveInstance::clearLogBuffer``).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from fmpy import read_model_description

from ftq_fmu.fmu.build import build
from ftq_fmu.fmu.catalog import SPECS


@pytest.fixture(scope="module")
def fmus():
    """The portable FMI 2.0 FMUs (pythonfmu 0.6.6)."""
    return {p.stem: p for p in build(portable=True, fmi=2)}


@pytest.fixture(scope="module")
def everyday():
    return {p.stem: p for p in build()}


@pytest.mark.parametrize("kind", ["portable", "everyday"])
@pytest.mark.parametrize("name", sorted(SPECS))
def test_the_model_description_names_the_blocks_description_author_and_licence(fmus, everyday, kind, name):
    md = read_model_description(str((fmus if kind == "portable" else everyday)[name]))
    assert (md.author, md.license) == ("ftq-fmu", "MIT")
    own = md.description.split(" Runtime: ")[0]
    assert own and not own.startswith("."), md.description


#: a host that imported a pythonfmu whose log messages have no ``debug`` field (0.6.7 and newer)
_HOST = """
import sys
import pythonfmu.fmi2slave


class LogMsg:  # pythonfmu 0.6.7 and newer: no debug field (0.6.6's log still passes one)
    def __init__(self, status, category, msg, *debug):
        self.status, self.category, self.msg = status, category, msg


pythonfmu.fmi2slave.LogMsg = LogMsg
from fmpy import simulate_fmu

seen = []
result = simulate_fmu(sys.argv[1], stop_time=0.01, step_size=0.001, debug_logging=True,
                      logger=lambda *args: seen.append(args))
assert len(result) == 11 and seen, (len(result), len(seen))
print("ran", len(seen), "messages")
"""


def test_a_host_with_a_newer_pythonfmus_log_messages_runs_the_fmu(fmus):
    code = textwrap.dedent(_HOST)
    proc = subprocess.run(
        [sys.executable, "-c", code, str(fmus["FtqPlant"])], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0 and "ran" in proc.stdout, (proc.returncode, proc.stdout, proc.stderr[-2000:])
