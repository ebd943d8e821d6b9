"""Host time on the communication grid (``Block.on_grid``, ``Block._step``): the core sees t0 + k h.

The adapter is driven here in-process (no FMU), as a host would drive it through pythonfmu."""

import pytest

from ftq_fmu.core.plant import VARIABLES
from ftq_fmu.fmu.slave_base import BlockSlave


class _Recorder(BlockSlave):
    variables = VARIABLES

    def build(self, p):
        self.seen = []

    def step(self, t, h):
        self.seen.append((t, self.communication_point(t, h)))


def _slave(t0):
    s = _Recorder(instance_name="recorder", resources=None)
    s.setup_experiment(t0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


@pytest.mark.parametrize("t0", [0.0, 0.1, 3.7])
def test_every_fixed_step_host_gives_the_core_the_grid(t0):
    """A host passing t0 + k h, one adding up its steps, and one off by 1e-8 of a step give the
    core the same instants bit for bit: t0 + k h, and t0 + (k + 1) h as the end of the step."""
    h, n = 1e-3, 40_000  # the 40 s of system.ssp
    grid = [(t0 + k * h, t0 + (k + 1) * h) for k in range(n)]
    exact, adding, jitter = _slave(t0), _slave(t0), _slave(t0)
    t = t0
    for k in range(n):
        assert exact.do_step(t0 + k * h, h)
        assert adding.do_step(t, h)
        assert jitter.do_step(t0 + k * h + (1e-8 * h if k % 2 else -1e-8 * h), h)
        t += h
    assert t != t0 + n * h  # the adding host did drift off the grid
    assert exact.seen == grid and adding.seen == grid and jitter.seen == grid
    assert adding.time == pytest.approx(t0 + n * h)


def test_off_grid_times_pass_unchanged_and_a_new_start_moves_the_grid():
    s = _slave(0.0)
    for t, h in [(0.0, 1e-3), (0.001, 2e-3), (0.0035, 1e-3), (0.0045, 1e-3)]:
        assert s.do_step(t, h)
    # 0.0035 is not on the 1 ms grid from 0: passed as it is, and so is its end
    assert s.seen == [(0.0, 0.001), (0.001, 0.003), (0.0035, 0.0035 + 1e-3), (0.0045, 0.0045 + 1e-3)]
    s.setup_experiment(0.0005)
    s.seen.clear()
    assert s.do_step(0.0055, 1e-3) and s.do_step(0.0065, 1e-3)  # on the grid from 0.0005
    assert s.seen == [(0.0005 + 5 * 1e-3, 0.0005 + 6 * 1e-3), (0.0005 + 6 * 1e-3, 0.0005 + 7 * 1e-3)]
