"""Checkpoints: a run writes its whole state every so often; a later run resumes from it (issue 22).

The reference is the uninterrupted run of the same system: the resumed run's CSV must equal it bit
for bit (the FMUs' states are whole: tests/test_fmu_state.py), with noise on (the plant's
generator state travels), with a multi-rate schedule (the checkpoint falls inside the slow
component's step), and after a real interruption (SIGINT to a run on the command line).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ftq_fmu
from ftq_fmu.systems import REPO, ensure_system
from sspmaster.errors import FmuError, SspError
from sspmaster.run import simulate

STOP = 3.0


@pytest.fixture(scope="module")
def archive():
    return ensure_system(REPO / "system.ssp")


def run(archive, out: Path, **kw):
    return ftq_fmu.run(archive, stop=STOP, output=out, keep_results=False, build=False, **kw)


@pytest.mark.parametrize(
    "options",
    [{"parameter_set": "noise"}, {"step_sizes": {"controller": 5e-3}}],
    ids=["noise", "controller-at-5ms"],
)
def test_a_resumed_run_gives_the_uninterrupted_runs_csv(archive, tmp_path, options):
    full, ck = tmp_path / "full.csv", tmp_path / "run.ckpt"
    res = run(archive, full, checkpoint=(ck, 1.003), **options)  # at k = 1003 and 2006: inside a 5 ms step
    data = json.loads(ck.read_text())
    assert data["step"] == 2006 and set(data["fmus"]) == {"reference", "plant", "differentiator", "controller"}
    assert res.n_steps == 3000
    lines = full.read_text().splitlines(keepends=True)
    # the interrupted run's file: rows up to t = 2.5 s, past the checkpoint at 2.006 s
    interrupted = tmp_path / "interrupted.csv"
    interrupted.write_text("".join(lines[: 1 + 2501]))
    run(archive, interrupted, resume=ck, **options)
    assert interrupted.read_bytes() == full.read_bytes()
    alone = tmp_path / "alone.csv"  # into a new file: the rows from the checkpoint on
    run(archive, alone, resume=ck, **options)
    assert alone.read_text().splitlines(keepends=True) == [lines[0], *lines[1 + 2006 :]]


def test_checkpoints_are_refused_for_fmus_without_state(types_fmu, tmp_path):
    from test_general_master import conn, ssp

    system = ssp(tmp_path, types_fmu, conn("a", "x", "b", "u"))
    with pytest.raises(SspError, match=r"get and serialize its state.*these cannot: a \(.*\), b \("):
        simulate(system, checkpoint=(tmp_path / "c.ckpt", 0.1))


@pytest.mark.parametrize("into", ["the-interrupted-csv", "a-new-csv"])
def test_a_resumed_run_prints_the_uninterrupted_runs_summary(archive, tmp_path, into):
    """The summary's figures (settling times, tracking errors, tilt) run over every row: a checkpoint
    carries their running state, so a resumed run prints the whole run's summary, also into a new
    output that holds only the rows from the checkpoint on (ab4d115: every settling time printed as
    the checkpoint's time)."""
    full, ck = tmp_path / "full.csv", tmp_path / "run.ckpt"
    stop = 8.0  # past T_max + 5 s: the tracking figures too
    whole = ftq_fmu.run(archive, stop=stop, output=full, keep_results=False, build=False, checkpoint=(ck, 3.0))
    out = tmp_path / "out.csv"
    if into == "the-interrupted-csv":
        out.write_text("".join(full.read_text().splitlines(keepends=True)[: 1 + 6500]))
    resumed = ftq_fmu.run(archive, stop=stop, output=out, keep_results=False, build=False, resume=ck)
    assert json.loads(ck.read_text())["time"] == 6.0
    assert resumed.metrics.lines() == whole.metrics.lines()
    assert any("tracking" in line.lower() or "rms" in line.lower() for line in whole.metrics.lines())


def resigned(data: dict) -> dict:
    """A checkpoint's fields with its checksum computed anew (what an editor who knew the format would do)."""
    from sspmaster.checkpoint import _checksum

    fields = {k: v for k, v in data.items() if k != "sha256"}
    return {**fields, "sha256": _checksum(fields)}


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda d: d.update(time=1.0), "checksum does not match"),  # time 1.5 -> 1.0: rows 1.0-1.5 would be lost
        (lambda d: d.update(step=1000), "checksum does not match"),  # time would run backwards
        (lambda d: d["stores"]["Real"].__setitem__(0, 0.125), "checksum does not match"),
        (lambda d: resigned_in_place(d, time=1.0), r"time 1.0 s is not its start plus its step"),
        (lambda d: resigned_in_place(d, step=1000), r"time 1.5 s is not its start plus its step"),
        (lambda d: d.update(format="sspmaster checkpoint 1"), "a checkpoint in another format"),
    ],
    ids=["time", "step", "store", "time-resigned", "step-resigned", "format-1"],
)
def test_an_edited_checkpoint_is_refused_before_anything_is_set(archive, tmp_path, edit, message):
    ck = tmp_path / "run.ckpt"
    run(archive, tmp_path / "a.csv", checkpoint=(ck, 1.5))
    data = json.loads(ck.read_text())
    assert data["step"] == 1500 and data["time"] == 1.5
    edit(data)
    ck.write_text(json.dumps(data))
    with pytest.raises(SspError, match=message):
        run(archive, tmp_path / "b.csv", resume=ck)
    assert not (tmp_path / "b.csv").exists()


def resigned_in_place(data: dict, **changes) -> None:
    data.update(changes)
    data.update(resigned(data))


@pytest.mark.parametrize(
    "options,differs",
    [
        ({"parameters": {"plant.m": 2.5}}, "--set plant.m"),
        ({"parameter_set": "noise"}, "parameter sets"),
        ({"decimation": 10}, "decimation: 1 in the checkpoint, 10 now"),
        ({"algorithm": "gauss-seidel"}, "algorithm"),
        ({"variables": ["plant.X"]}, "recorded variables"),
    ],
    ids=["set", "parameter-set", "decimation", "algorithm", "variables"],
)
def test_a_resume_that_changes_the_run_is_refused_naming_what_differs(archive, tmp_path, options, differs):
    ck = tmp_path / "run.ckpt"
    run(archive, tmp_path / "a.csv", checkpoint=(ck, 1.0))
    with pytest.raises(SspError, match="its run differs from this command's") as err:
        run(archive, tmp_path / "b.csv", resume=ck, **options)
    assert differs in str(err.value)
    assert not (tmp_path / "b.csv").exists()


def test_a_checkpoint_of_another_run_or_a_damaged_one_is_refused(archive, tmp_path):
    ck = tmp_path / "run.ckpt"
    run(archive, tmp_path / "a.csv", checkpoint=(ck, 1.0))
    with pytest.raises(SspError, match="steps from t0 = 0.0 by 0.001 s, this run from 0.0 by 0.002 s"):
        ftq_fmu.run(archive, stop=STOP, step=2e-3, resume=ck, build=False, keep_results=False)
    data = json.loads(ck.read_text())
    data["fmus"]["plant"]["guid"] = "{not-this-one}"
    other = tmp_path / "other.ckpt"
    other.write_text(json.dumps(data))
    with pytest.raises(SspError, match="checksum does not match its content"):
        run(archive, tmp_path / "b.csv", resume=other)
    other.write_text(json.dumps(resigned(data)))  # the same edit, checksum made anew: the meaning is checked
    with pytest.raises(SspError, match="component 'plant' was FMU {not-this-one}"):
        run(archive, tmp_path / "b.csv", resume=other)
    other.write_text(ck.read_text()[:500])
    with pytest.raises(SspError, match="cannot read the checkpoint"):
        run(archive, tmp_path / "b.csv", resume=other)
    short = tmp_path / "short.csv"  # an output that ends before the checkpoint: a gap, refused
    short.write_text("".join((tmp_path / "a.csv").read_text().splitlines(keepends=True)[:100]))
    with pytest.raises(SspError, match="before the checkpoint's time"):
        run(archive, short, resume=ck)
    assert len(short.read_text().splitlines()) == 100  # untouched


class _Runs:
    """Unpickled, it would run a shell command that creates the file ``path``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        import os

        return (os.system, (f"touch '{self.path}'",))


def test_a_checkpoint_holding_a_pickle_as_an_fmu_state_is_refused_and_never_runs(archive, tmp_path):
    """The master hands each FMU its state bytes as they are; the FMU refuses bytes that are not its
    state (docs/FMU_STATE.md), by name, and nothing in them runs: the pickle's command never
    creates its file (at ab4d115 it did, in the host's process)."""
    import base64
    import pickle

    ck = tmp_path / "run.ckpt"
    run(archive, tmp_path / "a.csv", checkpoint=(ck, 1.0))
    marker = tmp_path / "the-pickle-ran"
    data = json.loads(ck.read_text())
    data["fmus"]["plant"]["state"] = base64.b64encode(pickle.dumps(_Runs(marker))).decode()
    crafted = tmp_path / "crafted.ckpt"
    crafted.write_text(json.dumps(resigned(data)))  # past the checkpoint's own checksum: the FMU's check
    with pytest.raises(FmuError, match=r"FMU .plant.: fmi2DeSerializeFMUstate failed.*pickle.*never unpickled"):
        run(archive, tmp_path / "b.csv", resume=crafted)
    assert not marker.exists()
    assert not (tmp_path / "b.csv").exists()


@pytest.mark.slow
def test_interrupted_on_the_command_line_and_resumed(archive, tmp_path):
    """SIGINT to a 40 s run that writes a checkpoint every 2 s; ``--resume`` with the same ``--output``
    completes the file: it equals the run that was never interrupted, byte for byte."""
    cmd = [sys.executable, str(REPO / "master" / "run.py"), str(archive), "--no-build", "-q"]
    whole = tmp_path / "whole.csv"
    subprocess.run([*cmd, "-o", str(whole)], check=True, capture_output=True)
    out, ck = tmp_path / "out.csv", tmp_path / "run.ckpt"
    proc = subprocess.Popen(
        [*cmd, "-o", str(out), "--checkpoint", str(ck), "--checkpoint-every", "2"], stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while not ck.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    stopped = json.loads(ck.read_text())["time"]
    assert 0 < stopped < 40
    done = subprocess.run([*cmd, "-o", str(out), "--resume", str(ck)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes() == whole.read_bytes()
