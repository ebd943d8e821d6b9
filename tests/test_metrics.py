"""The summary's settling report under noise: "n/a" with the estimation error's floor, not a time."""

import numpy as np

from ftq_fmu.metrics import run_metrics
from sspmaster.timeseries import TimeSeries


def series(noise: float) -> TimeSeries:
    t = np.arange(0.0, 20.0, 1e-2)
    x = np.sin(t)
    rng = np.random.default_rng(1)
    est = x + (np.exp(-5 * t) + noise * rng.uniform(-1, 1, len(t)))
    cols = ["time", "plant.X", "reference.X_d", "differentiator.X_hat", "differentiator.T_max"]
    return TimeSeries(cols, np.column_stack([t, x, x, est, np.full_like(t, 2.65)]))


def test_without_noise_the_settling_time_is_reported():
    m = run_metrics(series(0.0))
    assert m.settles("X") and 1.0 < m.settling["X"] < 1.5  # exp(-5 t) < 1e-3 from t = 1.38 s
    assert m.settling_text("X").endswith("s  within T_max")


def test_under_noise_the_report_gives_the_floor_instead():
    m = run_metrics(series(5e-3))
    assert not m.settles("X")
    text = m.settling_text("X")
    assert text.startswith("n/a: the estimation error does not stay below 0.001") and "floor after 7.65 s" in text
    assert 4e-3 < m.floor["X"] <= 5e-3  # the largest error after T_max + 5 s: the noise's amplitude


def test_a_run_that_ends_before_the_tracking_window_says_so():
    """A run that stops before T_max + 5 s has no tracking figures: the summary says why."""
    ts = series(0.0)
    short = TimeSeries(ts.columns, ts.data[ts.time <= 3.0])
    lines = run_metrics(short).lines()
    assert "tracking error: not measured: the run ends at t = 3 s, before its window starts" in lines[0]
    assert "(T_max + 5 s = 7.65 s)" in lines[0]
    assert run_metrics(ts).lines()[0].startswith("tracking error after t = 7.65 s")
    untracked = TimeSeries(["time", "plant.X"], ts.data[:, :2])  # no reference recorded: nothing to say
    assert not any(line.startswith("tracking error") for line in run_metrics(untracked).lines())
