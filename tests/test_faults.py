"""Faults and hostile inputs (issue 19): each case asserts the exit code, the message and what is on
disk afterwards.  A result file is whole or absent; an interrupt ends with 130/143 and the rows up
to the last communication point in place; concurrent writers are refused; nothing escapes the
extraction folder or exhausts memory and disk; bad values are refused before any work starts."""

from __future__ import annotations

import csv
import hashlib
import io
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

import ftq_fmu
from ftq_fmu.errors import FtqError
from ftq_fmu.sweep.store import ResultsStore
from ftq_fmu.systems import REPO, build_system
from sspmaster.errors import OptionError, OutputError, SspError
from sspmaster.ssp.archive import Limits, safe_extract
from sspmaster.ssp.writer import ComponentSpec, SystemSpec, ssd_document

RUN = [sys.executable, str(REPO / "master" / "run.py")]
TUNE = [sys.executable, "-m", "ftq_fmu.tuning.cli"]
SWEEP = [sys.executable, "-m", "ftq_fmu.studies"]


@pytest.fixture(scope="module")
def archive():
    return build_system("system")


@pytest.fixture
def private_tmp(tmp_path):
    """A TMPDIR of the test's own: every extraction folder goes there, so leaks are seen."""
    d = tmp_path / "tmp"
    d.mkdir()
    return d


def env_with(tmpdir: Path, **extra) -> dict:
    return {**os.environ, "TMPDIR": str(tmpdir), **extra}


def csv_rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def assert_whole(path: Path) -> list[list[str]]:
    """A complete CSV: header, rows of one width, a newline at the end, no part file beside it."""
    assert path.is_file(), path
    assert not path.with_name(path.name + ".part").exists()
    assert path.read_bytes().endswith(b"\n")
    rows = csv_rows(path)
    assert rows[0][0] == "time" and len({len(r) for r in rows}) == 1
    return rows


def wait_for(predicate, timeout: float = 120.0, what: str = "") -> None:
    deadline = time.time() + timeout
    while not predicate():
        if time.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def part_has_rows(out: Path):
    part = out.with_name(out.name + ".part")
    return lambda: part.exists() and part.stat().st_size > 50_000


def start_long_run(archive: Path, out: Path, tmpdir: Path, **popen) -> subprocess.Popen:
    """The 40 s default run writing ``out``, returned once its first rows are in ``out.part``."""
    proc = subprocess.Popen(
        [*RUN, str(archive), "-o", str(out), "--no-progress", "--no-build"],
        env=env_with(tmpdir),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )
    wait_for(part_has_rows(out), what="the run's first rows")
    return proc


# -- interrupts -------------------------------------------------------------------------------


@pytest.mark.parametrize("to", ["group", "pid"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_commits_the_rows_up_to_the_last_point(archive, tmp_path, private_tmp, sig, to):
    """Ctrl-C (SIGINT to the terminal's process group), SIGINT to the master alone, SIGTERM (timeout)."""
    out = tmp_path / "run.csv"
    proc = start_long_run(archive, out, private_tmp, start_new_session=True)
    if to == "group":
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    m = re.search(rf"interrupted by {sig.name} at t = ([0-9.e+-]+) s", err)
    assert m, err
    assert f"results up to t = {m.group(1)} s written to {out}" in err
    rows = assert_whole(out)
    assert float(rows[-1][0]) == pytest.approx(float(m.group(1)), abs=1e-9)
    assert 1000 < len(rows) < 40_000  # stopped early, every point from t = 0 there
    times = [float(r[0]) for r in rows[1:]]
    assert times[0] == 0.0 and all(b > a for a, b in zip(times, times[1:]))
    assert list(private_tmp.iterdir()) == []  # every extraction folder removed


@pytest.mark.slow
def test_ctrl_c_while_the_fmus_build_leaves_no_file_and_no_fmu(tmp_path, private_tmp):
    """Ctrl-C in a first run, while its FMUs are being built: exit 130, "no results written", no
    result file or folder, no half-built FMU or build folder; the next run builds and runs."""
    work, build = tmp_path / "work", tmp_path / "build"
    work.mkdir()
    env = {**env_with(private_tmp), "FTQ_BUILD_DIR": str(build)}
    cmd = [sys.executable, RUN[1], "system.ssp", "--stop", "0.1", "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=work, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for(lambda: any((build / "fmus").glob(".ftq_build_*")), what="the FMU build")
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "no results written to results/system.csv" in err
    assert not (work / "results").exists()
    assert (
        sorted(p.name for p in (build / "fmus").iterdir() if p.suffix == ".fmu" or p.name.startswith(".ftq_build_"))
        == []
    )
    again = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert (work / "results" / "system.csv").is_file()


# -- result files: whole or absent ------------------------------------------------------------


def test_a_full_disk_leaves_no_file(archive, tmp_path, private_tmp):
    """ENOSPC while the CSV is written (a 300 KiB tmpfs): exit 4, a message, nothing under the name."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare(1) to mount a small tmpfs")
    small = tmp_path / "small"
    small.mkdir()
    out = small / "out.csv"
    script = (
        f"mount -t tmpfs -o size=300k tmpfs {small} && {sys.executable} {RUN[1]} {archive} "
        f"--stop 3 --no-build --no-progress -o {out}; "
    )
    proc = subprocess.run(
        ["unshare", "-m", "sh", "-c", script + f"echo rc=$?; ls -A {small}"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
        timeout=300,
    )
    if "mount:" in proc.stderr:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    assert "No space left on device; no result file written" in proc.stderr, proc.stderr
    assert str(out) in proc.stderr
    assert proc.stdout.strip().splitlines() == ["rc=4"]  # and `ls` of the tmpfs shows nothing
    assert list(private_tmp.iterdir()) == []


def test_a_full_disk_while_a_resume_puts_the_earlier_rows_back_leaves_the_interrupted_csv(
    archive, tmp_path, private_tmp
):
    """``--resume`` into the interrupted CSV on a disk that holds the interrupted file and the new rows
    but not the whole new file as well: exit 4, and the interrupted CSV is as it was (at ab4d115 the new
    rows were renamed over it before the earlier ones were written back: they were destroyed)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare(1) to mount a small tmpfs")
    full, ck = tmp_path / "full.csv", tmp_path / "run.ckpt"
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "3", "--no-build", "--no-progress", "-o", str(full)]
        + ["--checkpoint", str(ck), "--checkpoint-every", "2"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    lines = full.read_bytes().splitlines(keepends=True)
    interrupted = b"".join(lines[: 1 + 2501])  # rows up to t = 2.5 s, past the checkpoint at 2 s
    new_rows = len(lines[0]) + sum(map(len, lines[1 + 2000 :]))
    size = len(interrupted) + new_rows + len(b"".join(lines)) // 2  # room for both, not for the merged file too
    small = tmp_path / "small"
    small.mkdir()
    out = small / "out.csv"
    script = (
        f"mount -t tmpfs -o size={size} tmpfs {small} && cp {tmp_path / 'interrupted.csv'} {out} && "
        f"{sys.executable} {RUN[1]} {archive} --stop 3 --no-build --no-progress -o {out} --resume {ck}; "
        f"echo rc=$?; cmp {out} {tmp_path / 'interrupted.csv'} && echo same; ls -A {small}"
    )
    (tmp_path / "interrupted.csv").write_bytes(interrupted)
    proc = subprocess.run(
        ["unshare", "-m", "sh", "-c", script], env=env_with(private_tmp), capture_output=True, text=True, timeout=300
    )
    if "mount:" in proc.stderr:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    report = proc.stdout.strip().splitlines()
    assert report[:2] == ["rc=4", "same"], proc.stdout + proc.stderr
    assert "No space left on device" in proc.stderr and "the interrupted file is as it was" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert "out.csv" in report[2:]  # the interrupted file; beside it at most this run's own rows, whole


def test_a_failing_write_is_an_output_error(tmp_path, monkeypatch):
    """The same in-process: a write error leaves neither the file nor its part (RLIMIT-free: a mock)."""
    from sspmaster.timeseries import CsvSink, TimeSeries

    out = tmp_path / "o.csv"
    sink = CsvSink(out, ["time", "x"], ["Real", "Real"])
    monkeypatch.setattr(sink.fh, "write", lambda s: (_ for _ in ()).throw(OSError(28, "No space left on device")))
    block = TimeSeries(["time", "x"], __import__("numpy").zeros((3, 2)))
    with pytest.raises(OutputError, match="No space left on device; no result file written"):
        sink.write(block)
    assert list(tmp_path.iterdir()) == []


def test_the_background_csv_writer_takes_a_hundred_thousand_columns(tmp_path):
    """The column names reach the background writer on its stdin: 10^5 of them were more than its
    argument list held at ab4d115 ('Argument list too long', exit 1)."""
    import numpy as np

    from sspmaster.timeseries import CsvSink, TimeSeries

    n = 100_000
    columns = ["time", *(f"comp.out{i}" for i in range(n))]
    out = tmp_path / "wide.csv"
    sink = CsvSink(out, columns, ["Real"] * (n + 1), background=True)
    assert sink.proc is not None  # the background writer, not the in-process one
    data = np.arange(3 * (n + 1), dtype=np.float64).reshape(3, n + 1)
    sink.write(TimeSeries(columns, data))
    sink.close()
    rows = csv_rows(out)
    assert rows[0] == columns and len(rows) == 4
    assert [float(v) for v in rows[3][:3]] == [2 * (n + 1), 2 * (n + 1) + 1, 2 * (n + 1) + 2]


def test_a_hundred_thousand_connections_load_run_and_record(wide_fmus, tmp_path, private_tmp):
    """10^5 connections between two FMUs (tests/wide_system.py), 10^5 + 2 recorded outputs: the run
    ends with exit 0 and every value arrives where its connection says (the sink's weighted sum of
    its inputs is exact, and the largest any pairing of the values gives).  At ab4d115 the load
    took 117 s and the record ended with 'Argument list too long'; the load's time is in
    benchmarks/wide.py."""
    from wide_system import write_ssp

    n = 100_000
    ssp = write_ssp(tmp_path / "wide.ssp", n, *wide_fmus, stop=0.3, step=0.1)
    out = tmp_path / "wide.csv"
    proc = subprocess.run(
        [*RUN, str(ssp), "-o", str(out), "--no-progress", "--no-build", "--limit", f"variables={n + 2}"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "3 steps of 0.1 s" in proc.stdout
    rows = csv_rows(out)
    assert rows[0] == ["time", *(f"a.y{i}" for i in range(n)), "b.weighted", "b.nonzero"]
    assert len(rows) == 5 and all(len(r) == n + 3 for r in rows)
    s1 = n * (n + 1) // 2  # sum of (i + 1)
    s2 = (n - 1) * n * (n + 1) // 3  # sum of (i + 1) i
    for k, row in enumerate(rows[1:]):
        assert float(row[0]) == pytest.approx(0.1 * k)
        assert [float(row[1]), float(row[n])] == [k, n - 1 + k]  # y<i> = i + k after k steps
        if k:  # Jacobi: step k took the outputs of step k - 1, u<i> = i + k - 1
            assert float(row[n + 1]) == s2 + (k - 1) * s1
            assert float(row[n + 2]) == (n - 1 if k == 1 else n)
    assert list(private_tmp.iterdir()) == []


def test_concurrent_writers_to_one_output_are_refused(archive, tmp_path, private_tmp):
    """A second and third run with the same --output are refused at once; the first run's file is whole."""
    out = tmp_path / "same.csv"
    first = start_long_run(archive, out, private_tmp)
    others = [
        subprocess.Popen(
            [*RUN, str(archive), "-o", str(out), "--stop", "1", "--no-progress", "--no-build"],
            env=env_with(private_tmp),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    for p in others:
        stdout, err = p.communicate(timeout=120)
        assert p.returncode == 4, err
        assert f"CSV output {out} is being written by another run" in err and "steps of" not in stdout
    first.send_signal(signal.SIGTERM)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 143, err
    rows = assert_whole(out)
    assert float(rows[-1][0]) > 0.5
    assert list(private_tmp.iterdir()) == []


def test_an_output_that_is_a_folder_is_refused_before_the_run(archive, tmp_path, private_tmp):
    proc = subprocess.run(
        [*RUN, str(archive), "-o", str(tmp_path), "--no-progress", "--no-build"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 4 and f"CSV output {tmp_path} is a folder" in proc.stderr
    assert "steps of" not in proc.stdout  # nothing ran
    assert list(private_tmp.iterdir()) == []


@pytest.mark.parametrize(
    "options,message",
    [
        (["-o", "{ssp}"], "--output {ssp} is the command's input MODEL"),
        (["-o", "{tmp}/r.csv", "--checkpoint", "{ssp}"], "--checkpoint {ssp} is the command's input MODEL"),
        (["-o", "{tmp}/r.csv", "--plot", "{ssp}"], "--plot {ssp} is the command's input MODEL"),
        (["-o", "{tmp}/x", "--checkpoint", "{tmp}/x"], "--output and --checkpoint name the same file {tmp}/x"),
        (["-o", "{tmp}/r.csv", "--checkpoint", "{tmp}/r.csv"], "--output and --checkpoint name the same file"),
    ],
    ids=["output-is-model", "checkpoint-is-model", "plot-is-model", "output-is-checkpoint", "same-existing"],
)
def test_an_output_that_is_an_input_or_another_output_is_refused_before_any_work(
    archive, tmp_path, private_tmp, options, message
):
    """No output path may name the model or another output: refused with exit 2 before anything runs,
    and the archive is untouched (it was overwritten at ab4d115)."""
    ssp = tmp_path / "copy.ssp"
    shutil.copyfile(archive, ssp)
    (tmp_path / "r.csv").write_text("kept\n")
    digest = hashlib.sha256(ssp.read_bytes()).hexdigest()
    args = [o.format(ssp=ssp, tmp=tmp_path) for o in options]
    proc = subprocess.run(
        [*RUN, str(ssp), *args, "--no-progress", "--no-build"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stderr
    assert message.format(ssp=ssp, tmp=tmp_path) in proc.stderr
    assert "steps of" not in proc.stdout and "Traceback" not in proc.stderr
    assert hashlib.sha256(ssp.read_bytes()).hexdigest() == digest
    assert (tmp_path / "r.csv").read_text() == "kept\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.ssp", "r.csv", "tmp"]


@pytest.mark.parametrize("same", ["json-is-ssv", "json-is-a-certificate", "ssv-is-scale-from"])
def test_a_tuner_output_that_is_an_input_or_another_output_is_refused_before_the_solve(tmp_path, same):
    """``ftq-tune --json X --ssv X`` lost the JSON at ab4d115: now refused with exit 2, nothing written."""
    from ftq_fmu.tuning import certificate

    ssv, source = tmp_path / "d.ssv", tmp_path / "source.ssv"
    shutil.copyfile(REPO / "ssp" / "parameters" / "differentiator.ssv", source)
    args = {
        "json-is-ssv": ["--json", str(ssv), "--ssv", str(ssv)],
        "json-is-a-certificate": ["--json", str(certificate.path_for(ssv, 4)), "--ssv", str(ssv)],
        "ssv-is-scale-from": ["--scale-from", str(source), "--ssv", str(source)],
    }[same]
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    proc = subprocess.run([*TUNE, *args, "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "name the same file" in proc.stderr or "is the command's input" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_closed_stdout_only_stops_the_printing(archive, tmp_path, private_tmp):
    """``run.py ... | head -1``: a stdout whose reader is gone (here closed before the run starts, so
    the first line already meets it) stops the report only; the CSV and the PNG are written whole,
    exit 0, no traceback, no part file (ab4d115: BrokenPipeError, exit 1, a 0-byte .part)."""
    out, png = tmp_path / "r.csv", tmp_path / "p.png"
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            [*RUN, str(archive), "--stop", "0.5", "-o", str(out), "--plot", str(png), "--no-progress", "--no-build"],
            stdout=write,
            stderr=subprocess.PIPE,
            env=env_with(private_tmp),
            text=True,
            timeout=600,
        )
    finally:
        os.close(write)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
    assert len(assert_whole(out)) == 1 + 501
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "r.csv", "tmp"]


def test_a_component_named_with_a_slash_runs(archive, tmp_path, private_tmp):
    """A component named ``a/b`` (an SSD's name, not a path) ran into mkdtemp at ab4d115: a traceback."""
    renamed = tmp_path / "renamed.ssp"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(renamed, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'"reference"', b'"ref/erence"')
            dst.writestr(info, data)
    out = tmp_path / "r.csv"
    proc = subprocess.run(
        [*RUN, str(renamed), "--stop", "0.2", "-o", str(out), "--no-progress", "--no-build"],
        env=env_with(private_tmp),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert any(c.startswith("ref/erence.") for c in assert_whole(out)[0])
    assert list(private_tmp.iterdir()) == []


@pytest.mark.parametrize("window", ["-inf:1", "nan:1", "0:nan", "1:0"])
def test_an_override_window_that_is_not_a_time_interval_is_exit_2(archive, tmp_path, window):
    out = tmp_path / "r.csv"
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "0.2", "-o", str(out), "--override", f"plant.Fx=1@{window}", "--no-build"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert "override of plant.Fx" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_string_in_a_checkpoints_stores_is_exit_2(archive, tmp_path):
    """A checkpoint edited (and its checksum made anew) to hold a string among the Real values."""
    import json

    from test_checkpoint import resigned

    ck, out = tmp_path / "run.ckpt", tmp_path / "a.csv"
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "1", "-o", str(out), "--checkpoint", str(ck), "--checkpoint-every", "0.5"]
        + ["--no-build", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(ck.read_text())
    data["stores"]["Real"][0] = "x"
    ck.write_text(json.dumps(resigned(data)))
    again = tmp_path / "b.csv"
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "1", "-o", str(again), "--resume", str(ck), "--no-build", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert "the checkpoint's Real values hold 'x', which is not a number" in proc.stderr
    assert "Traceback" not in proc.stderr and not again.exists()


def test_an_fmi3_array_of_a_billion_values_is_refused_by_the_variables_limit(tmp_path):
    """``<Dimension start="1000000000">``: a MemoryError at ab4d115; each value of an array counts
    toward ``--limit variables``, checked on the text before anything is parsed or allocated."""
    from ftq_fmu.fmu.build import build as build_fmus

    (fmu,) = build_fmus(["FtqDifferentiator"], fmi=3)
    huge = tmp_path / "huge.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(huge, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                assert b'<Dimension start="4"/>' in data
                data = data.replace(b'<Dimension start="4"/>', b'<Dimension start="1000000000"/>')
            dst.writestr(info, data)
    proc = subprocess.run(
        [*RUN, str(huge), "--stop", "0.01", "-o", str(tmp_path / "r.csv"), "--no-build"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert "declares 1,000,000,001 variables" in proc.stderr and "--limit variables" in proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr


def test_a_cache_that_cannot_be_written_is_warned_about_once(archive, tmp_path, private_tmp):
    """A cache folder that cannot be written (here: under a file, which stops root too): the run warns
    once and steps in Python, with the same rows as a run that has its cache; where the FMUs must be
    built and their folder cannot be written, exit 1 naming it (ab4d115: an OSError traceback)."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    common = ["--stop", "0.3", "--no-progress", "--no-build"]
    plain, cacheless = tmp_path / "plain.csv", tmp_path / "cacheless.csv"
    env = env_with(private_tmp)
    assert subprocess.run([*RUN, str(archive), *common, "-o", str(plain)], env=env, timeout=300).returncode == 0
    proc = subprocess.run(
        [*RUN, str(archive), *common, "-o", str(cacheless)],
        env={**env, "FTQ_CACHE_DIR": str(blocker / "cache"), "SSPMASTER_CACHE_DIR": str(blocker / "cache")},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("cannot be written") == 1 and str(blocker / "cache") in proc.stderr
    assert "Traceback" not in proc.stderr
    assert cacheless.read_bytes() == plain.read_bytes()
    proc = subprocess.run(
        [*RUN, "system.ssp", "--stop", "0.1", "--no-progress", "-o", str(tmp_path / "built.csv")],
        env={**env, "FTQ_FMU_DIR": str(blocker / "fmus"), "FTQ_BUILD_DIR": str(blocker / "build")},
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 1, proc.stderr
    assert f"their folder {blocker / 'fmus'} cannot be written" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "built.csv").exists()


def test_every_option_with_a_wrong_value_is_a_message_never_a_traceback(archive, tmp_path, monkeypatch):
    """The master's options, each with values a user gets wrong (empty, negative, NaN, +-inf, huge,
    not a number, a folder): an exit code and a message, never an exception, and never a run that
    takes long (in-process, so a refused value costs milliseconds)."""
    import contextlib
    import io

    from ftq_fmu.cli import run_main
    from sspmaster.cli import build_parser

    monkeypatch.chdir(tmp_path)  # a value taken as a file name (--checkpoint nan) lands here, not in the checkout
    folder = tmp_path / "a-folder"
    folder.mkdir()
    bad = ["", "-1", "nan", "inf", "-inf", "1e300", "abc", str(folder)]
    options = [max(a.option_strings, key=len) for a in build_parser()._actions if a.option_strings and a.nargs != 0]
    options = [o for o in options if o not in ("--help",)]
    assert {"--stop", "--step", "--decimation", "--checkpoint-every", "--limit", "--output"} <= set(options)
    problems = []
    for option in options:
        for value in bad:
            stop = [] if option == "--stop" else ["--stop", "0.01"]
            argv = [str(archive), *stop, "--no-build", "--no-progress", "--quiet", "-o", str(tmp_path / "o.csv")]
            err = io.StringIO()
            t0 = time.perf_counter()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    code = run_main([*argv, option, value])
            except SystemExit as exc:  # argparse: exit 2 with its usage message
                code = exc.code
            except BaseException as exc:  # noqa: BLE001 - what this test looks for
                problems.append(f"{option} {value!r}: {type(exc).__name__}: {exc}")
                continue
            if code not in (0, 1, 2, 3, 4):
                problems.append(f"{option} {value!r}: exit {code!r}")
            elif code and "error" not in err.getvalue():
                problems.append(f"{option} {value!r}: exit {code} without a message")
            if time.perf_counter() - t0 > 30:
                problems.append(f"{option} {value!r}: took {time.perf_counter() - t0:.0f} s")
    assert problems == []


def test_every_tuner_option_with_a_wrong_value_is_a_message_never_a_traceback(tmp_path, monkeypatch):
    """``ftq-tune``'s options with the same wrong values; a missing ``--fmu`` stops what passes the
    option checks before any solve, so each call costs milliseconds."""
    import contextlib
    import io

    from ftq_fmu.tuning.cli import main

    monkeypatch.chdir(tmp_path)  # a value taken as a file name lands here, not in the checkout
    folder = tmp_path / "a-folder"
    folder.mkdir()
    bad = ["", "-1", "nan", "inf", "-inf", "1e300", "abc", str(folder)]
    options = ["--m", "--mu", "--alpha", "--tmax", "--scale-from", "--json", "--ssv", "--solver", "--noise", "--h"]
    problems = []
    for option in options:
        for value in bad:
            err = io.StringIO()
            argv = [option, value, "--fmu", str(tmp_path / "missing.fmu"), "--quiet"]
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    code = main(argv)
            except BaseException as exc:  # noqa: BLE001 - what this test looks for
                problems.append(f"{option} {value!r}: {type(exc).__name__}: {exc}")
                continue
            if code not in (1, 2, 4) or "error" not in err.getvalue():
                problems.append(f"{option} {value!r}: exit {code!r}: {err.getvalue()[-200:]}")
    assert problems == []


def _walk(main, options, argv_for, tmp_path, accepted=(0,)) -> list[str]:
    """Each option with each wrong value (empty, negative, NaN, +-inf, huge, not a number, a folder)
    through ``main``: the problems (a traceback, an exit code outside 0-4, an exit without a
    message); ``argv_for(option, value)`` is the whole command line."""
    import contextlib
    import io

    folder = tmp_path / "a-folder"
    folder.mkdir(exist_ok=True)
    problems = []
    for option in options:
        for value in ["", "-1", "nan", "inf", "-inf", "1e300", "100000000", "abc", str(folder)]:
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    code = main(argv_for(option, value))
            except SystemExit as exc:  # argparse: exit 2 with its usage message
                code = exc.code
            except BaseException as exc:  # noqa: BLE001 - what this test looks for
                problems.append(f"{option} {value!r}: {type(exc).__name__}: {exc}")
                continue
            if code not in (*accepted, 1, 2, 4):
                problems.append(f"{option} {value!r}: exit {code!r}")
            elif code not in accepted and "error" not in err.getvalue():
                problems.append(f"{option} {value!r}: exit {code} without a message")
    return problems


class _ReachedError(Exception):
    """The work a command does once its options pass (replaced in the walks: they check options)."""


def test_every_sweep_option_with_a_wrong_value_is_a_message_never_a_traceback(archive, tmp_path, monkeypatch):
    """``ftq-sweep``'s options: a message and exit 1, 2 or 4 for each wrong value, or the sweep
    starts (``run_sweep`` is replaced by a stand-in that records it was reached with a usable
    folder and worker count)."""
    from ftq_fmu import studies
    from ftq_fmu.sweep import cli

    reached = []

    def stand_in(spec, out, study, executor, workers, scheduler, **kwargs):
        reached.append((out, workers, executor))
        raise _ReachedError

    monkeypatch.setattr(cli, "run_sweep", stand_in)
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "one.toml"
    spec.write_text(f'base = "{archive}"\nstop = 0.05\n[parameters]\n"plant.X0" = {{ values = [0.0] }}\n')

    def argv(option, value):
        return [value, "--quiet"] if option == "spec" else [str(spec), option, value, "--quiet"]

    def main(args):
        try:
            return studies.main(args)
        except _ReachedError:
            return 0

    options = ["spec", "--out", "--workers", "--executor", "--scheduler", "--max-cases"]
    assert _walk(main, options, argv, tmp_path) == []
    for out, workers, executor in reached:
        assert str(out) not in ("", ".") and 1 <= workers <= 1024 and executor in ("serial", "process", "dask")


def test_every_figures_option_with_a_wrong_value_is_a_message_never_a_traceback(tmp_path, monkeypatch):
    """``ftq-figures``'s options, the same way (the experiments replaced by a stand-in)."""
    import ftq_fmu.experiments as experiments

    reached = []

    def stand_in(out, workers, progress, robustness, outs):
        reached.append((out, workers))
        raise _ReachedError

    monkeypatch.setattr(experiments, "_build_all", stand_in)
    monkeypatch.chdir(tmp_path)

    def main(args):
        try:
            return experiments.main(args)
        except _ReachedError:
            return 0

    assert _walk(main, ["--out", "--workers"], lambda option, value: [option, value, "--quiet"], tmp_path) == []
    for out, workers in reached:
        assert str(out) not in ("", ".") and 1 <= workers <= 1024


def test_a_bad_plot_path_is_refused_before_the_run(archive, tmp_path):
    out = tmp_path / "r.csv"
    proc = subprocess.run(
        [*RUN, str(archive), "-o", str(out), "--plot", str(tmp_path / "fig.pgn"), "--no-build"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "unknown image format 'pgn'" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_observer_failing_at_the_end_still_closes_the_fmus(archive, tmp_path, private_tmp, monkeypatch):
    """An error while the CSV is closed: the FMUs are terminated and freed, their folders removed."""
    import tempfile

    from sspmaster import simulator as slave_mod
    from sspmaster.timeseries import CsvSink

    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))
    closed = []
    real_close = slave_mod.Simulator.close
    monkeypatch.setattr(slave_mod.Simulator, "close", lambda self: (closed.append(self.name), real_close(self))[1])

    def broken(self):
        raise OutputError("CSV output: writing failed: simulated")

    monkeypatch.setattr(CsvSink, "close", broken)
    with pytest.raises(OutputError, match="simulated"):
        ftq_fmu.run(archive, stop=0.05, output=tmp_path / "x.csv", build=False)
    assert sorted(set(closed)) == ["controller", "differentiator", "plant", "reference"]
    assert list(private_tmp.iterdir()) == []
    assert not (tmp_path / "x.csv").exists()


# -- sweeps -----------------------------------------------------------------------------------


def _spec(tmp_path: Path, archive: Path, values: str, stop: float = 20.0) -> Path:
    spec = tmp_path / "sweep.toml"
    spec.write_text(f'base = "{archive}"\nstop = {stop}\n[parameters]\n"plant.noise_seed" = {{ values = {values} }}\n')
    return spec


def _workers(pid: int) -> list[int]:
    """The pool workers of a sweep process: its children running multiprocessing's spawn_main (not
    the resource tracker)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            pass
    out = []
    for k in kids:
        try:
            if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes():
                out.append(k)
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the process tree from /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_sweep_takes_its_workers_with_it(archive, tmp_path, sig):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*SWEEP, str(_spec(tmp_path, archive, "[1, 2, 3, 4, 5, 6]")), "--out", str(out), "--quiet", "--no-plot"],
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for(lambda: len(_workers(proc.pid)) == 2, what="two pool workers")
    workers = _workers(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (-9 if sig == signal.SIGKILL else 143), err
    if sig == signal.SIGTERM:
        assert "interrupted by SIGTERM" in err and "the same command continues" in err
    wait_for(lambda: not any(_alive(w) for w in workers), timeout=10, what="the workers to exit")
    rows = csv_rows(out / "metrics.csv")
    assert len({len(r) for r in rows}) == 1  # whole rows only


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the process tree from /proc")
def test_a_killed_worker_costs_only_its_case_and_leaves_no_folder(archive, tmp_path, private_tmp):
    """SIGKILL to one pool worker (as the OOM killer would): the sweep goes on, the cases the broken
    pool had not finished run again, all are stored once, exit 0, and the workers' temporary folders
    are gone (ab4d115: BrokenProcessPool traceback, the cases in flight lost, 110 MB left behind)."""
    out = tmp_path / "out"
    spec = _spec(tmp_path, archive, "[1, 2, 3, 4]", stop=10.0)
    proc = subprocess.Popen(
        [*SWEEP, str(spec), "--out", str(out), "--quiet", "--no-plot"],
        stderr=subprocess.PIPE,
        text=True,
        env=env_with(private_tmp),
    )
    wait_for(lambda: len(_workers(proc.pid)) == 2, what="two pool workers")
    time.sleep(2.0)  # into their first cases
    os.kill(_workers(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    rows = csv_rows(out / "metrics.csv")
    header, body = rows[0], rows[1:]
    assert sorted(r[0] for r in body) == ["c0000", "c0001", "c0002", "c0003"]  # each case once
    assert all(r[header.index("status")] == "ok" for r in body)
    assert list(private_tmp.iterdir()) == []


def test_two_sweeps_on_one_folder_do_not_run_a_case_twice(archive, tmp_path):
    out = tmp_path / "out"
    spec = _spec(tmp_path, archive, "[1, 2, 3, 4]", stop=3.0)
    first = subprocess.Popen([*SWEEP, str(spec), "--out", str(out), "--quiet", "--no-plot"], stderr=subprocess.PIPE)
    lock = out / ".sweep.lock"
    wait_for(lambda: lock.exists() and b"pid" in lock.read_bytes(), what="the first sweep's lock")
    # the first sweep is held (it keeps its lock) while the second tries: on a fast machine it could
    # otherwise finish all four cases before the second has imported, and the race would not be tested
    first.send_signal(signal.SIGSTOP)
    try:
        second = subprocess.run([*SWEEP, str(spec), "--out", str(out), "--quiet", "--no-plot"], capture_output=True)
    finally:
        first.send_signal(signal.SIGCONT)
    assert second.returncode == 4, second.stderr
    assert f"is being written by another sweep (pid {first.pid})".encode() in second.stderr
    assert first.wait(timeout=300) == 0
    rows = csv_rows(out / "metrics.csv")[1:]
    assert sorted(r[0] for r in rows) == ["c0000", "c0001", "c0002", "c0003"]  # each case once


def test_a_torn_row_is_cut_and_its_case_runs_again(tmp_path, capsys):
    store = ResultsStore(tmp_path, ["p"], ["m"], "h")
    store.write_meta({})
    store.add({"case": "c0000", "status": "ok", "p": 1, "m": 0.5}, {"p": 1})
    store.add({"case": "c0001", "status": "ok", "p": 2, "m": 0.25}, {"p": 2})
    store.close()
    with (tmp_path / "metrics.csv").open("a") as fh:
        fh.write("c0002,abc,ok,,0.1")  # a crash in the middle of a row
    store = ResultsStore(tmp_path, ["p"], ["m"], "h")
    assert "dropped 1 torn or malformed row(s) (c0002)" in capsys.readouterr().err
    store.add({"case": "c0003", "status": "ok", "p": 4, "m": 0.125}, {"p": 4})
    rows = csv_rows(tmp_path / "metrics.csv")
    assert len({len(r) for r in rows}) == 1 and [r[0] for r in rows[1:]] == ["c0000", "c0001", "c0003"]
    from ftq_fmu.sweep.spec import Case

    assert store.done([Case("c0002", {"p": 3}), Case("c0000", {"p": 1})]) == {"c0000"}  # c0002 reruns
    store.close()


def test_a_sweep_folder_of_another_version_of_the_base_model_is_refused(archive, tmp_path):
    """Rerunning a sweep into the same --out after the base SSP's content changed reused the old rows
    at ab4d115; the folder's identity holds the model's SHA-256: exit 2, naming what changed."""
    base = tmp_path / "base.ssp"
    shutil.copyfile(archive, base)
    spec = _spec(tmp_path, base, "[1]", stop=0.2)
    out = tmp_path / "sweep"
    first = subprocess.run([*SWEEP, str(spec), "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    with zipfile.ZipFile(base, "a") as zf:  # the same name, another model
        zf.writestr("resources/notes.txt", "changed")
    proc = subprocess.run([*SWEEP, str(spec), "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    assert f"holds results of another version of the base model {base}" in proc.stderr and "--fresh" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_rows_that_are_not_the_sweeps_are_warned_about_and_ignored(tmp_path, capsys):
    from ftq_fmu.sweep.engine import summary
    from ftq_fmu.sweep.spec import Case

    store = ResultsStore(tmp_path, ["p"], ["m"], "h")
    store.add({"case": "c0000", "status": "ok", "p": 1, "m": 0.5}, {"p": 1})
    store.add({"case": "c9999", "status": "ok", "p": 7, "m": 9.0}, {"p": 7})  # a row of no case of the sweep
    store.add({"case": "c0001", "status": "failed", "p": 5, "m": ""}, {"p": 5})  # the case, other values
    store.expect([Case("c0000", {"p": 1}), Case("c0001", {"p": 2})])
    text = summary(store, ["p"], ["m"])
    err = capsys.readouterr().err
    assert "ignoring 2 rows that are not this sweep's cases" in err and "c0001, c9999" in err
    assert text.splitlines()[-1] == "1 cases: 1 ok, 0 failed"
    assert store.done([Case("c0000", {"p": 1}), Case("c0001", {"p": 2})]) == {"c0000"}
    store.close()


@pytest.mark.parametrize("values", ['[1, "many"]', '["many", 1]'])
def test_every_swept_value_is_checked_before_the_first_case(archive, tmp_path, values):
    out = tmp_path / "out"
    spec = tmp_path / "s.toml"
    spec.write_text(f'base = "{archive}"\nstop = 0.1\n[parameters]\n"plant.substeps" = {{ values = {values} }}\n')
    proc = subprocess.run(
        [*SWEEP, str(spec), "--out", str(out), "--quiet", "--no-plot"], capture_output=True, text=True
    )
    assert proc.returncode == 2, proc.stderr
    assert "parameter plant.substeps: 'many' is not a valid Integer" in proc.stderr
    assert not (out / "metrics.csv").exists() or len(csv_rows(out / "metrics.csv")) <= 1  # no case ran


def test_a_huge_grid_is_refused_before_it_is_generated(archive, tmp_path):
    spec = tmp_path / "big.toml"
    spec.write_text(
        f'base = "{archive}"\n[parameters]\n'
        '"plant.X0" = { grid = { start = 0, stop = 1, num = 10000 } }\n'
        '"plant.Y0" = { grid = { start = 0, stop = 1, num = 10000 } }\n'
    )
    t0 = time.perf_counter()
    proc = subprocess.run([*SWEEP, str(spec), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2 and "the sweep has 100,000,000 cases" in proc.stderr
    assert "--max-cases" in proc.stderr and "Traceback" not in proc.stderr
    assert time.perf_counter() - t0 < 60  # not a MemoryError after minutes


def test_unknown_keys_of_a_sweep_name_the_closest(tmp_path):
    from ftq_fmu.sweep.spec import SweepSpecError, load_spec

    spec = tmp_path / "s.toml"
    spec.write_text('base = "system.ssp"\nstpo = 1\n')
    with pytest.raises(SweepSpecError, match="unknown key 'stpo'; did you mean stop"):
        load_spec(spec)
    spec.write_text('base = "system.ssp"\n[parameters]\n"plant.X0" = { grid = { start = 0, stop = 1, nmu = 3 } }\n')
    with pytest.raises(SweepSpecError, match="unknown key 'nmu' of 'grid'; did you mean num"):
        load_spec(spec)


# -- the tuner ----------------------------------------------------------------------------------


def _set_with_certificates(tmp_path: Path) -> Path:
    src = REPO / "ssp" / "parameters"
    for name in ("differentiator.ssv", "differentiator.m4.cert.json", "differentiator.m2.cert.json"):
        shutil.copy(src / name, tmp_path / name.replace("differentiator", "a"))
    return tmp_path / "a.ssv"


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("solve", [False, True], ids=["scaled", "solved"])
def test_the_tuner_checks_every_output_before_it_computes(tmp_path, solve):
    ssv = _set_with_certificates(tmp_path)
    before = _digests(tmp_path)
    (tmp_path / "source").mkdir()
    source = _set_with_certificates(tmp_path / "source")  # scaled into another set: an input is never an output
    how = ["--m", "2"] if solve else ["--m", "all", "--scale-from", str(source)]
    proc = subprocess.run(
        [*TUNE, *how, "--alpha", "8", "--ssv", str(ssv), "--fmu", str(tmp_path / "missing.fmu")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and f"--fmu {tmp_path / 'missing.fmu'}: no such file" in proc.stderr
    assert "m=" not in proc.stdout  # nothing was computed
    assert _digests(tmp_path) == before  # the set and its certificates untouched
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = subprocess.run(
        [*TUNE, *how, "--alpha", "8", "--ssv", str(blocker / "b.ssv")], capture_output=True, text=True
    )
    assert proc.returncode == 4 and f"--ssv {blocker / 'b.ssv'}: cannot create its folder" in proc.stderr
    assert "m=" not in proc.stdout and "Traceback" not in proc.stderr


def test_the_tuner_writes_all_its_outputs_or_none(tmp_path):
    ssv = _set_with_certificates(tmp_path)
    proc = subprocess.run(
        [*TUNE, "--m", "all", "--alpha", "8", "--scale-from", str(ssv), "--ssv", str(tmp_path / "b.ssv")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert {"b.ssv", "b.m4.cert.json", "b.m2.cert.json"} <= set(os.listdir(tmp_path))
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".part")]


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "0"])
def test_the_tuner_refuses_a_bad_alpha(value):
    proc = subprocess.run([*TUNE, f"--alpha={value}", "--json", os.devnull], capture_output=True, text=True)
    assert proc.returncode == 2 and "--alpha must be a positive finite number" in proc.stderr


# -- hostile inputs ---------------------------------------------------------------------------


@pytest.fixture
def folder(archive, tmp_path):
    d = tmp_path / "sys"
    safe_extract(archive, d)
    return d


def rewrite_fmu(fmu: Path, edit=None, add: dict | None = None, compress=zipfile.ZIP_DEFLATED) -> None:
    """Rewrite an FMU: ``edit(modelDescription text) -> text``; ``add``: extra entries."""
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    if edit:
        entries["modelDescription.xml"] = edit(entries["modelDescription.xml"].decode()).encode()
    with zipfile.ZipFile(fmu, "w", compress) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
        for name, data in (add or {}).items():
            zf.writestr(name, data)


def expect_ssp_error(target, message: str, private_tmp: Path, monkeypatch, **kwargs):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))
    with pytest.raises(SspError, match=message) as info:
        ftq_fmu.run(target, stop=0.01, build=False, **kwargs)
    assert info.value.exit_code == 2
    assert list(private_tmp.iterdir()) == []  # nothing left behind
    return info.value


def test_a_model_identifier_that_is_a_path_is_refused(folder, tmp_path, private_tmp, monkeypatch):
    evil = tmp_path / "elsewhere"
    evil.mkdir()
    rewrite_fmu(
        folder / "resources" / "FtqPlant.fmu",
        lambda md: md.replace('modelIdentifier="FtqPlant"', 'modelIdentifier="../../../../../elsewhere/evil"'),
    )
    expect_ssp_error(
        folder, r"modelIdentifier '../../../../../elsewhere/evil' is not a C identifier", private_tmp, monkeypatch
    )


def test_many_small_entries_of_zeros_are_a_bomb(folder, tmp_path, private_tmp, monkeypatch):
    """Entries too small for the per-entry check: the whole archive's ratio refuses them."""
    ssp = tmp_path / "many.ssp"
    shutil.make_archive(str(ssp.with_suffix("")), "zip", folder)
    ssp.with_suffix(".zip").rename(ssp)
    with zipfile.ZipFile(ssp, "a", zipfile.ZIP_DEFLATED) as zf:
        for i in range(2000):
            zf.writestr(f"resources/zeros/{i}.bin", b"\0" * (16 << 10))
    expect_ssp_error(ssp, "the archive has a suspicious compression ratio", private_tmp, monkeypatch)


@pytest.mark.slow
def test_1900_entries_of_one_mib_of_zeros_are_a_bomb(folder, tmp_path, private_tmp, monkeypatch):
    """The issue's case: 1.9 GB of zeros in a small SSP (each entry exactly 1 MiB)."""
    ssp = tmp_path / "bomb.ssp"
    shutil.make_archive(str(ssp.with_suffix("")), "zip", folder)
    ssp.with_suffix(".zip").rename(ssp)
    with zipfile.ZipFile(ssp, "a", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for i in range(1900):
            zf.writestr(f"resources/zeros/{i}.bin", b"\0" * (1 << 20))
    expect_ssp_error(ssp, "suspicious compression ratio", private_tmp, monkeypatch)


def _shared_fmu_system(tmp_path: Path, fmu: Path, n: int) -> Path:
    d = tmp_path / "shared"
    (d / "resources").mkdir(parents=True)
    shutil.copy(fmu, d / "resources" / fmu.name)
    spec = SystemSpec("shared", [ComponentSpec(f"c{i}", fmu.name) for i in range(n)], [], stop_time=0.1, step_size=0.01)
    (d / "SystemStructure.ssd").write_bytes(ssd_document(spec))
    return d


@pytest.mark.slow
def test_components_sharing_a_zero_filled_fmu_are_refused(faulty_fmu, tmp_path, private_tmp, monkeypatch):
    """The issue's case: 4 components of one FMU that holds 500 MiB of zeros."""
    fmu = tmp_path / faulty_fmu.name
    shutil.copy(faulty_fmu, fmu)
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("resources/zeros.bin", "w", force_zip64=True) as f:
            for _ in range(500):
                f.write(b"\0" * (1 << 20))
    expect_ssp_error(_shared_fmu_system(tmp_path, fmu, 4), "suspicious compression ratio", private_tmp, monkeypatch)


def test_the_extraction_budget_is_shared_by_the_components_of_a_run(faulty_fmu, tmp_path, private_tmp, monkeypatch):
    """4 components of one FMU with 3 MiB that do not compress: each fits a 10 MiB budget, all do not."""
    fmu = tmp_path / faulty_fmu.name
    shutil.copy(faulty_fmu, fmu)
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_STORED) as zf:
        zf.writestr("resources/noise.bin", os.urandom(3 << 20))
    d = _shared_fmu_system(tmp_path, fmu, 4)
    ftq_fmu.run(_shared_fmu_system(tmp_path / "one", fmu, 1), build=False, limits=Limits(extract_bytes=10 << 20))
    err = expect_ssp_error(
        d, "over the limit of 10,485,760", private_tmp, monkeypatch, limits=Limits(extract_bytes=10 << 20)
    )
    assert "component 'c2'" in str(err) or "component 'c3'" in str(err)  # the first ones fitted


def test_a_model_description_with_a_million_variables_is_refused(folder, tmp_path, private_tmp, monkeypatch):
    variables = "".join(
        f'<ScalarVariable name="v{i}" valueReference="{i}" causality="local"><Real/></ScalarVariable>\n'
        for i in range(1_000_000)
    )
    rewrite_fmu(
        folder / "resources" / "FtqPlant.fmu", lambda md: md.replace("<ModelVariables>", "<ModelVariables>" + variables)
    )
    ssp = tmp_path / "many_vars.ssp"
    shutil.make_archive(str(ssp.with_suffix("")), "zip", folder)
    ssp.with_suffix(".zip").rename(ssp)
    assert ssp.stat().st_size < 20 << 20
    t0 = time.perf_counter()
    expect_ssp_error(ssp, "compression ratio|exceeds the limit|variables, over the limit", private_tmp, monkeypatch)
    assert time.perf_counter() - t0 < 20  # refused, not parsed (28 s and 2.4 GB before)


@pytest.mark.parametrize(
    "limit,message",
    [
        ("variables=50", r"declares \d+ variables, over the limit of 50 \(--limit variables=...\)"),
        ("model_description_bytes=2KiB", "exceeds the limit of 2,048"),
        ("entries=3", "entries exceed the limit of 3"),
        ("extract_bytes=100k", "over the limit of 100,000"),
        ("nonsense=1", "expected NAME=VALUE with NAME one of extract_bytes"),
        ("ratio=-4", "is not a positive amount"),
    ],
)
def test_limits_are_options(archive, tmp_path, limit, message):
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "0.01", "--no-build", "-o", str(tmp_path / "o.csv"), "--limit", limit],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and re.search(message, proc.stderr), proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "value,message",
    [
        ("4294967298", "outside the range of an FMI Integer"),
        ("2147483648", "outside the range of an FMI Integer"),
        ("99999999999999999999", "outside the range of an FMI Integer"),
        ("-2147483649", "outside the range of an FMI Integer"),
        ("inf", "is not a valid Integer"),
        ("2.5", "is not a valid Integer"),
    ],
)
def test_integer_values_outside_the_fmi_range_are_refused(archive, value, message):
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "0.01", "--no-build", "--set", f"plant.substeps={value}", "-o", os.devnull],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "plant.substeps" in proc.stderr and message in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    "text,message",
    [
        (
            '[[override]]\ntarget = "plant.Fx"\nvalue = 8\nstrat = 0.4\n',
            "unknown key of override #1 'strat'; did you mean start",
        ),
        ('[[overide]]\ntarget = "plant.Fx"\nvalue = 8\n', "unknown key 'overide'; did you mean override"),
        (
            '[[override]]\ntarget = "plant.Fx"\nvalue = 8\nstart = 0.0105\nend = 0.0109\n',
            "contains no communication point",
        ),
    ],
    ids=["strat", "overide", "window between two steps"],
)
def test_scenario_mistakes_are_errors(archive, tmp_path, text, message):
    scenario = tmp_path / "s.toml"
    scenario.write_text(text)
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "0.1", "--no-build", "--scenario", str(scenario), "-o", os.devnull],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and message in proc.stderr and "steps of" not in proc.stdout, proc.stderr


@pytest.mark.parametrize("window", ["0.0105:0.0109", "0.2", "0.0991"])
def test_an_override_window_with_no_communication_point_is_an_error(archive, window):
    proc = subprocess.run(
        [*RUN, str(archive), "--stop", "0.1", "--no-build", "--override", f"plant.Fx=80@{window}", "-o", os.devnull],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "contains no communication point of the run" in proc.stderr, proc.stderr


def test_an_override_window_holding_one_point_applies(archive):
    res = ftq_fmu.run(archive, stop=0.1, build=False, overrides=[], variables="all")
    pushed = ftq_fmu.run(
        archive,
        stop=0.1,
        build=False,
        variables="all",
        overrides=[
            __import__("sspmaster.manipulators", fromlist=["x"]).ScheduledOverride("plant.Fx", 80.0, 0.05, 0.0505)
        ],
    )
    assert abs(pushed["plant.Vx"][-1] - res["plant.Vx"][-1]) > 1e-3  # one step of 80 N moved it


def test_an_unknown_algorithm_is_an_option_error(archive):
    with pytest.raises(
        OptionError, match="unknown algorithm 'ecco'; choose one of .'gauss-seidel', 'gauss_seidel', 'jacobi'."
    ) as info:
        ftq_fmu.run(archive, algorithm="ecco", build=False)
    assert info.value.exit_code == 2


def test_every_error_type_is_an_ftq_error():
    from ftq_fmu.closed_loop import ClosedLoopError
    from ftq_fmu.fmu.build import FmuBuildError
    from ftq_fmu.tuning.tuner import TuningError

    for cls in (ClosedLoopError, FmuBuildError, TuningError, OptionError, OutputError):
        assert issubclass(cls, FtqError), cls


def test_no_working_compiler_is_a_named_build_error(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ftq_fmu.fmu.build", "FtqReference", "--dest", str(tmp_path)],
        env={**os.environ, "CC": "/bin/false"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "compiling FtqReference.so with /bin/false failed" in proc.stderr
    assert not list(tmp_path.glob("*.fmu"))


@pytest.mark.slow
def test_no_working_compiler_in_the_main_command(tmp_path):
    proc = subprocess.run(
        [*RUN, "system.ssp", "--stop", "0.01", "-o", str(tmp_path / "o.csv")],
        env={**os.environ, "CC": "/bin/false", "FTQ_BUILD_DIR": str(tmp_path / "build")},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "with /bin/false failed" in proc.stderr
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "o.csv.part").exists()


def test_python_and_python3_build_the_same_fmus():
    """`python master/run.py` then `python3 master/run.py` (one interpreter): no rebuild, same GUIDs."""
    folder = Path(sys.executable).parent
    names = [n for n in ("python", "python3") if (folder / n).exists()]
    if len(names) < 2:
        pytest.skip(f"{folder} does not have both python and python3")
    code = "from ftq_fmu.fmu.build import SPECS, source_hash; print([source_hash(s) for s in SPECS.values()])"
    hashes = {
        subprocess.run([str(folder / n), "-c", code], capture_output=True, text=True, check=True).stdout for n in names
    }
    assert len(hashes) == 1


def test_a_stale_part_file_does_not_block_the_next_run(archive, tmp_path):
    """A run killed with SIGKILL leaves its .part; the next run with that output takes it over."""
    out = tmp_path / "o.csv"
    (tmp_path / "o.csv.part").write_text("a torn leftover")
    res = ftq_fmu.run(archive, stop=0.05, output=out, build=False)
    assert res.n_steps == 50 and len(assert_whole(out)) == 52
    assert sorted(os.listdir(tmp_path)) == ["o.csv"]


def test_io_helpers_round_trip(tmp_path):
    from sspmaster.outputs import OutputFile, OutputSet

    with OutputSet() as outs:
        outs.add(tmp_path / "a.txt").write_text("a")
        outs.add(tmp_path / "b" / "c.txt").write_text("c")
        assert not (tmp_path / "a.txt").exists()  # nothing in place before the commit
    assert (tmp_path / "a.txt").read_text() == "a" and (tmp_path / "b" / "c.txt").read_text() == "c"
    with pytest.raises(RuntimeError), OutputFile(tmp_path / "d.txt") as f:
        f.write_bytes(io.BytesIO(b"d").getvalue())
        raise RuntimeError("fails before the commit")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b"]


def test_a_sweep_into_a_pipe_shows_no_progress_bar(archive, tmp_path):
    """Progress bars are for terminals: a sweep whose stderr is a pipe writes none into it."""
    spec = tmp_path / "one.toml"
    spec.write_text(f'base = "{archive}"\nstop = 0.05\n[parameters]\n"plant.X0" = {{ values = [0.0] }}\n')
    proc = subprocess.run(
        [sys.executable, "-m", "ftq_fmu.studies", str(spec), "--out", str(tmp_path / "out"), "--executor", "serial"]
        + ["--no-plot"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "%|" not in proc.stderr and "case/s" not in proc.stderr and "it/s" not in proc.stderr, proc.stderr
    assert (tmp_path / "out" / "metrics.csv").is_file()


# -- the experiments' worker processes (ftq-figures) -----------------------------------------


def _jobs(folder: Path, **kinds) -> list:
    from dying_jobs import Job

    return [Job(name, str(folder), order=i, **kind) for i, (name, kind) in enumerate(kinds.items())]


def _by_order(job) -> float:
    return -job.order  # run_in_workers starts the dearest first


def test_a_worker_that_dies_costs_only_its_experiment(tmp_path, private_tmp, monkeypatch):
    """A worker killed in the middle of a run (SIGKILL, as a crash in native code would) costs only
    that run: it runs again in a fresh worker, every other run runs once, in the workers it shared
    with the others; the workers' temporary folder is gone at the end."""
    import tempfile

    from dying_jobs import attempt, attempts

    from ftq_fmu.experiments.isolation import run_in_workers

    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))
    jobs = _jobs(tmp_path, a={}, b={}, c={"die": 1}, d={}, e={}, f={})
    done = {j.name: j for j in run_in_workers(jobs, 2, attempt, _by_order)}
    assert sorted(done) == list("abcdef") and all(j.status == "ok" for j in done.values())
    tried = {name: attempts(tmp_path, name) for name in done}
    assert len(tried["c"]) == 2 and tried["c"][0] != tried["c"][1] == done["c"].pid  # again, elsewhere
    assert all(len(tried[n]) == 1 for n in "abdef")
    assert len({pid for pids in tried.values() for pid in pids}) <= 3  # two workers and c's replacement
    assert list(private_tmp.iterdir()) == []


def test_an_experiment_whose_worker_dies_twice_is_an_error(tmp_path):
    from dying_jobs import attempt, attempts

    from ftq_fmu.experiments.isolation import run_in_workers

    with pytest.raises(FtqError, match="experiment x: its worker process died 2 times"):
        list(run_in_workers(_jobs(tmp_path, x={"die": 5}), 1, attempt, _by_order))
    assert len(attempts(tmp_path, "x")) == 2


def test_a_failed_experiment_takes_its_worker_with_it(tmp_path):
    """A run that ends as failed (its FMU failed) leaves nothing of it in a worker: the next run starts
    in a fresh process, and runs that end well share theirs."""
    from dying_jobs import attempt

    from ftq_fmu.experiments.isolation import run_in_workers

    done = {
        j.name: j for j in run_in_workers(_jobs(tmp_path, a={}, b={"fail": True}, c={}, d={}), 1, attempt, _by_order)
    }
    assert done["b"].status.startswith("failed")
    assert done["a"].pid == done["b"].pid != done["c"].pid == done["d"].pid
