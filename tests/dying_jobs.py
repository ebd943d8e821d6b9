"""Stand-in experiments for the worker processes of ``ftq_fmu.experiments.isolation`` (tests/test_faults.py):
each attempt is recorded in a folder, and a job can kill its worker or end as failed."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Job:
    name: str
    folder: str  # each attempt writes a file here: <name>.<attempt> holding its worker's pid
    die: int = 0  # its first ``die`` attempts kill their worker (SIGKILL, as a crash or the OOM killer)
    fail: bool = False  # it ends as a run whose FMU failed does
    order: int = 0  # its place in the queue (the lowest first)
    status: str = "ok"
    pid: int = 0


def attempt(job: Job) -> Job:
    """One attempt at ``job`` in the worker running it."""
    folder = Path(job.folder)
    n = len(list(folder.glob(f"{job.name}.*")))
    (folder / f"{job.name}.{n}").write_text(str(os.getpid()))
    if n < job.die:
        os.kill(os.getpid(), signal.SIGKILL)
    job.pid = os.getpid()
    if job.fail:
        job.status = "failed (exit 3)"
    return job


def attempts(folder: Path, name: str) -> list[int]:
    """The pids of the workers that tried ``name``, in order."""
    return [int((folder / f"{name}.{i}").read_text()) for i in range(len(list(folder.glob(f"{name}.*"))))]
