"""The paper's experiments through the FMUs: physics of each scenario, and figures that show the runs' data."""

import json

import numpy as np
import pytest

from ftq_fmu.experiments import CH, CRITERION, IMPULSE_WINDOW, RECOVERY_S, build_all, err, est_err, robustness_map
from ftq_fmu.systems import noise_alpha

pytestmark = pytest.mark.slow  # the paper's experiments: every run of the figures


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    return build_all(tmp_path_factory.mktemp("figures"), workers=2, progress=False, robustness=False)


def rms_after(ts, ch, t0):
    sel = ts.time > t0
    return float(np.sqrt(np.mean(err(ts, ch)[sel] ** 2)))


def test_fig4_against_the_pole_matched_pid(done):
    """With a PID whose outer loops have the FL outer loop's poles (-2), the FL controller on the
    estimates tracks psi better, the PID (second-order channels, no observer lag) X, Y and Z."""
    fl, pid = done["runs"]["fl"].result.results, done["runs"]["pid"].result.results
    assert rms_after(fl, "psi", 10.0) < rms_after(pid, "psi", 10.0)
    for ch in ("X", "Y", "Z"):
        assert rms_after(pid, ch, 10.0) < rms_after(fl, ch, 10.0), ch


def _two_percent_time(poly_order: int, lam: float = 2.0) -> float:
    """The time an error e0 (1 + s + ... + s^(n-1)/(n-1)!) e^-s, s = lam t, falls to 2 % of e0."""
    from math import exp, factorial

    from scipy.optimize import brentq

    return brentq(
        lambda t: sum((lam * t) ** j / factorial(j) for j in range(poly_order)) * exp(-lam * t) - 0.02, 0.1, 20
    )


def test_convergence_from_an_offset_matches_the_designed_poles(done):
    """Independent truth: FL's channels are chains of 4 (psi: 2) poles at -2, the PID's outer loops
    double poles at -2 (within 10 %: its attitude loop is a cascade).  The verdict follows from the times."""
    from ftq_fmu.claims import convergence_times

    fl = convergence_times(done["runs"]["offset_fl_true"].result.results)
    est = convergence_times(done["runs"]["offset_fl"].result.results)
    pid = convergence_times(done["runs"]["offset_pid"].result.results)
    for ch in ("X", "Y", "Z"):
        assert fl[ch] == pytest.approx(_two_percent_time(4), abs=5e-3), ch
        assert est[ch] == pytest.approx(fl[ch], abs=5e-3), ch  # exact estimates: the same loop, one step later
        assert pid[ch] == pytest.approx(_two_percent_time(2), rel=0.1), ch  # 2.917 s for ideal double poles
    assert fl["psi"] == pytest.approx(_two_percent_time(2), abs=5e-3)


def test_the_tracking_verdict_pairs_like_with_like(done):
    """FL and PID on the true state (the paper's comparison) and on the same estimates, under both
    couplings, recomputed from the runs' own results; the verdict follows the true-state pairing."""
    from ftq_fmu.claims import PAIRINGS
    from ftq_fmu.metrics import run_metrics

    runs = done["runs"]
    rms = {
        f"{name}{suffix}": run_metrics(runs[f"{name}{suffix}"].result.results, t_from=10.0).rms
        for name in PAIRINGS
        for suffix in ("", "_gs")
    }
    assert {runs[n].algorithm for n in rms if n.endswith("_gs")} == {"gauss-seidel"}
    better = all(rms[f"fl_true{s}"][ch] < rms[f"pid{s}"][ch] for s in ("", "_gs") for ch in CH)
    claim = next(c for c in done["claims"] if c["claim"].startswith("the FL controller tracks"))
    assert claim["verdict"].startswith("supported (true state") == better
    for ch in CH:  # Gauss-Seidel removes the one-step lag: FL on the estimates gains most
        assert rms["fl_gs"][ch] < rms["fl"][ch]
        share = claim["data"]["lag_share"][ch]
        assert share == pytest.approx(1 - rms["fl_gs"][ch] / rms["fl"][ch]) and 0 < share < 1
    from sspmaster.ssp.reader import load_system, open_package

    with open_package(runs["pid_est"].ssp) as root:  # the PID's position and velocity are the estimates
        wired = {(c.start_element, c.start_connector, c.end_connector) for c in load_system(root).connections}
    assert {("differentiator", "X_hat", "X"), ("differentiator", "dX_hat", "Vx"), ("plant", "theta", "theta")} <= wired


def test_convergence_is_compared_at_stated_effort(done):
    """Each controller's effort beside its times; FL at the faster poles converges before the PID on
    every channel with no more effort of any kind, so the verdict says it depends on the tuning."""
    from ftq_fmu.claims import FAST_POLE, convergence_times, effort

    runs = done["runs"]
    times = {n: convergence_times(runs[n].result.results) for n in ("offset_fl", "offset_pid", "offset_fl_fast")}
    spent = {n: effort(runs[n].result.results) for n in times}
    assert all(times["offset_fl_fast"][ch] < times["offset_pid"][ch] for ch in CH)
    assert spent["offset_fl_fast"].at_most(spent["offset_pid"]) and spent["offset_fl"].at_most(spent["offset_fl_fast"])
    assert spent["offset_pid"].tilt_deg > 2 * spent["offset_fl_fast"].tilt_deg
    claim = next(c for c in done["claims"] if c["claim"].startswith("the FL controller converges faster"))
    slower = any(times["offset_fl"][ch] >= times["offset_pid"][ch] for ch in CH)
    assert claim["verdict"].startswith("depends on the tuning") == slower
    assert f"poles {FAST_POLE:g}" in claim["numbers"] and "N^2 s" in claim["numbers"]
    for ch in ("X", "Y", "Z"):  # the faster tuning is what it says: chains of 4 poles at FAST_POLE
        assert times["offset_fl_fast"][ch] == pytest.approx(_two_percent_time(4, -FAST_POLE), abs=5e-3), ch


def test_the_sampling_study_spans_h_and_mu(done):
    """The linearised loop at every (h, mu, hold, scheme) with its decay rate, and the certified scheme
    through the FMUs; the decay rate at small h is the slow outer loop's, and the certified scheme is
    stable where the sensitivity grid measured it."""
    from ftq_fmu.experiments.sampling import MUS, STEPS, decay_rate

    study = done["sampling_study"]
    assert study["steps"] == STEPS and STEPS[0] == 0.0005 and STEPS[-1] == 0.1 and len(MUS) >= 3
    rho = study["radius"]
    for mu in MUS:
        assert -2.0 < decay_rate(rho[("first", "implicit_euler", 1, mu, 0.0005)], 0.0005) < -1.0
    assert study["stable_up_to"][("first", "implicit_euler", 1)] >= 0.004  # the sensitivity grid's range
    assert (study["stable_up_to"][("zero", "rk4", 4)] or 0.0) < study["stable_up_to"][("first", "implicit_euler", 1)]
    assert study["fmus_track_up_to"] is not None and study["fmus_track_up_to"] >= 0.004
    assert study["path"].is_file()
    data = json.loads(done["report_json"].read_text())["sampling_study"]
    assert len(data["radius"]) == len(rho) and all("decay_rate" in r for r in data["radius"])
    claim = next(c for c in done["claims"] if c["claim"].startswith("the observer is very sensitive"))
    assert f"{study['stable_up_to'][('first', 'implicit_euler', 1)] * 1e3:g} ms" in claim["verdict"]


def test_smoothness_is_measured(done):
    from ftq_fmu.claims import smoothness

    runs = done["runs"]
    fl, pid = (smoothness(runs[n].result.results, 0.0) for n in ("offset_fl_true", "offset_pid"))
    claim = next(c for c in done["claims"] if c["claim"].startswith("the FL trajectory is smoother"))
    assert claim["verdict"].startswith("supported ") == all(fl[u] < pid[u] for u in fl)
    assert claim["data"]["converging"]["offset_pid"] == pid


def test_fl_leaves_the_small_angle_zone_where_the_pid_cannot(done):
    from ftq_fmu.claims import tilt_metrics

    runs = done["runs"]
    fl, flt, pid = (tilt_metrics(runs[n]) for n in ("tilt6_fl", "tilt6_fl_true", "tilt6_pid"))
    assert fl.status == "ok" and fl.tilt_deg > 30.0 and fl.max_position_error < 0.05
    assert flt.max_position_error < fl.max_position_error  # the estimates' lag costs accuracy
    assert pid.max_position_error > 20 * fl.max_position_error  # its planner clamps the commanded attitude
    big = tilt_metrics(runs["tilt40_fl"])
    assert big.status == "ok" and big.tilt_deg > 70.0  # far beyond any small-angle zone
    stop = runs["tilt80_fl"]
    assert stop.status.startswith("failed") and "SingularityError" in stop.error  # the reconstruction's bound
    assert runs["tilt80_fl_true"].status == "ok"
    claim = next(c for c in done["claims"] if c["claim"].startswith("no small-angle"))
    assert claim["verdict"] == "supported" and "singularity stops FL" in claim["numbers"]


def test_every_claim_has_a_verdict_in_the_reports(done):
    data = json.loads(done["report_json"].read_text())
    assert len(data["claims"]) == len(done["claims"]) >= 6
    text = done["report"].read_text()
    for c in done["claims"]:
        assert c["verdict"].startswith(("supported", "contradicted", "not supported", "depends on")), c
        assert c["claim"] in text
    names = {s["name"] for s in data["experiments"]}
    assert {"offset_fl", "offset_pid", "tilt6_fl", "tilt80_fl"} <= names


def test_estimation_errors_below_1e3_after_tmax(done):
    fl = done["runs"]["fl"].result.results
    t_max = fl["differentiator.T_max"][-1]
    assert t_max == pytest.approx(2.65)
    after = fl.time >= t_max
    assert abs(est_err(fl, "X")[0]) == 1.0 and abs(est_err(fl, "psi")[0]) == pytest.approx(0.1)
    for ch in CH:
        assert np.max(np.abs(est_err(fl, ch)[after])) < 1e-3, ch


def test_noise_keeps_tracking_error_below_1e2(done):
    noise = done["runs"]["noise"].result.results
    late = noise.time > 10.0
    assert np.std(noise["plant.X_meas"] - noise["plant.X"]) > 4e-4  # the noise is really there
    assert noise["differentiator.T_max"][-1] == pytest.approx(106.0 / noise_alpha())  # certified at alpha = 8
    assert all(abs(est_err(noise, ch)[0]) == 0.0 for ch in CH)  # the paper's zero initial errors
    for ch in CH:
        assert np.max(np.abs(err(noise, ch)[late])) < CRITERION, ch


def test_noise_at_alpha_40_cannot_meet_the_criterion(done):
    run = done["runs"]["noise_alpha40"]
    assert run.status.startswith("failed") and "SingularityError" in run.error
    assert run.result.results.time[-1] < 10.0
    assert done["evidence"]["rms_d2X_hat_error"] > 1.0


def test_true_state_fl_beats_pid_on_every_channel(done):
    flt, pid = done["runs"]["fl_true"].result.results, done["runs"]["pid"].result.results
    for ch in CH:
        assert rms_after(flt, ch, 10.0) < rms_after(pid, ch, 10.0), ch


def test_impulse_with_true_state_leaves_z_alone(done):
    imp, impt = done["runs"]["impulse"].result.results, done["runs"]["impulse_true"].result.results
    assert np.max(np.abs(err(impt, "Z"))) < 1e-4 < 1e-2 < np.max(np.abs(err(imp, "Z")))  # only the ZOH lag


def test_report_json(done):
    data = json.loads(done["report_json"].read_text())
    by = {s["name"]: s for s in data["experiments"]}
    assert set(by) == set(done["runs"])
    for s in by.values():
        assert {
            "command",
            "differentiator",
            "noise_amplitude",
            "noise_seed",
            "max_error_after_10s",
            "rms_error_after_10s",
            "settling_s",
            "exit_status",
        } <= set(s)
    n = by["noise"]
    assert n["differentiator"]["alpha"] == noise_alpha() and n["noise_amplitude"] == 1e-3
    assert n["differentiator"]["certificate"] == "ssp/parameters/differentiator_noise.m4.cert.json"
    assert n["differentiator"]["initial_errors"] == {ch: 0.0 for ch in CH}
    assert by["fl"]["differentiator"]["certificate"] == "ssp/parameters/differentiator.m4.cert.json"
    assert by["fl"]["differentiator"]["T_max"] == pytest.approx(2.65)
    assert by["fl"]["differentiator"]["initial_errors"]["X"] == 1.0
    assert by["pid"]["differentiator"] is None and by["noise_alpha40"]["exit_status"].startswith("failed")
    assert all(v < CRITERION for v in n["max_error_after_10s"].values())


@pytest.mark.slow
def test_robustness_map_marks_pass_and_fail(tmp_path):
    rob = robustness_map(tmp_path, workers=2, alphas=(noise_alpha(), 40.0), amplitudes=(0.0, 1e-3))
    assert rob["passed"].tolist() == [[True, True], [True, False]]
    assert rob["largest_passing_alpha"] == {0.0: 40.0, 1e-3: noise_alpha()}
    assert rob["path"].is_file()


def test_impulse_is_felt_and_the_loop_recovers(done):
    imp = done["runs"]["impulse"].result.results
    t = imp.time
    worst = np.max(np.abs(np.array([err(imp, ch) for ch in CH])), axis=0)
    assert np.max(worst[(t >= IMPULSE_WINDOW[0]) & (t < IMPULSE_WINDOW[1] + 3.0)]) > 1e-2
    assert np.max(worst[t < IMPULSE_WINDOW[0]]) < 2e-3
    assert np.max(worst[t > IMPULSE_WINDOW[1] + RECOVERY_S]) < 1e-2


def test_every_cell_of_the_sensitivity_grid_tracks_and_its_radius_is_below_one(done):
    """Through the FMUs: every (scheme, sub-steps, h) tracks since the sub-steps see the ramp between
    samples, and the loop's one-step map agrees (ftq_fmu.stability; the flat-sample cells diverged)."""
    s, rho = done["sensitivity"]["stable"], done["sensitivity"]["radius"]
    assert s.shape == rho.shape == (2, 3, 4)  # implicit Euler, RK4
    assert s.all() and (rho < 1.0).all()


def _jerk_error(noise):
    from ftq_fmu.experiments import true_derivative

    return noise["differentiator.d3X_hat"] - true_derivative(noise, "X", 3)


def test_figures_show_the_runs_data(done):
    figs = done["figures"]
    assert sorted(figs) == [
        "claim_disturbance",
        "claim_offset",
        "claim_output_hold",
        "claim_tilt",
        *(f"fig{n:02d}" for n in range(4, 14)),
    ]
    runs = {k: r.result.results for k, r in done["runs"].items()}
    for fig in figs.values():
        assert fig.path.is_file() and fig.path.stat().st_size > 10_000
        assert fig.path.with_suffix(".pdf").is_file()
    fl, noise = runs["fl"], runs["noise"]
    np.testing.assert_array_equal(figs["fig06"].lines["X"]["X"][1], fl["plant.X"])
    np.testing.assert_array_equal(figs["fig06"].lines["psi"]["psi_d"][1], fl["reference.psi_d"])
    np.testing.assert_array_equal(figs["fig07"].lines["attitude"]["theta"][1], np.degrees(fl["plant.theta"]))
    x, y = figs["fig05"].lines["|X_hat - X|"]["|error|"]
    assert x[-1] <= 5.0 and np.array_equal(y, np.abs(fl["differentiator.X_hat"] - fl["plant.X"])[fl.time <= 5.0])
    assert figs["fig05"].log and figs["fig05"].vlines["T_max"] == pytest.approx(2.65)
    np.testing.assert_array_equal(figs["fig04"].lines["e_Y"]["PID"][1], np.abs(err(runs["pid"], "Y")))
    np.testing.assert_array_equal(figs["fig11"].lines["e_Z"]["error"][1], err(noise, "Z"))
    np.testing.assert_array_equal(figs["fig04"].lines["e_Z"]["FL (true state)"][1], np.abs(err(runs["fl_true"], "Z")))
    np.testing.assert_array_equal(figs["fig13"].lines["e_X"]["FL (differentiator)"][1], err(runs["impulse"], "X"))
    np.testing.assert_array_equal(figs["fig13"].lines["e_X"]["FL (true state)"][1], err(runs["impulse_true"], "X"))
    np.testing.assert_array_equal(figs["fig08"].lines["y_hat - y (order 0)"]["psi"][1], est_err(noise, "psi"))
    assert "d3y_hat - d3y (order 3)" in figs["fig08"].lines  # the derivative-estimate errors
    assert "alpha = 8" in figs["fig08"].title
    for fig in figs.values():  # every panel's y axis names its unit
        assert all("[" in fig.ylabels.get(panel, "") for panel in fig.lines), fig.name
    assert len(figs["fig09"].lines) == 2 + 4 and len(figs["fig12"].lines) == 2 + 2  # X to its jerk, psi to its rate
    np.testing.assert_array_equal(figs["fig09"].lines["d3X_hat error"]["d3X_hat"][1], _jerk_error(noise))


def test_report_tables(done):
    text = done["report"].read_text()
    for title in ("FL controller", "PID baseline", "measurement noise", "impulsive perturbation", "sensitivity"):
        assert title in text
    assert text.count("| X |") == 7 and "T_max" in text and "wall time" in text
    assert "why the noise experiment does not use alpha = 40" in text
    fl = done["runs"]["fl"].result.results
    assert f"{rms_after(fl, 'X', 10.0):.3e}" in text


def test_effort_and_smoothness_measures_against_hand_made_signals():
    """Independent truth: a 2 N thrust step held 1 s then released, and a sine of known rate."""
    from ftq_fmu.claims import effort, smoothness
    from sspmaster.timeseries import TimeSeries

    t = np.linspace(0.0, 2.0, 2001)
    u1 = np.where(t < 1.0, 21.62, 19.62)  # 2 N above its final (hover) value for 1 s
    zeros = np.zeros_like(t)
    cols = {"plant.theta": zeros, "plant.phi": np.full_like(t, np.radians(30.0)), "controller.u1": u1}
    cols |= {f"controller.u{i}": zeros for i in (2, 3, 4)}

    def series(columns):
        return TimeSeries(["time", *columns], np.column_stack([t, *columns.values()]))

    e = effort(series(cols))
    assert e.tilt_deg == pytest.approx(30.0) and e.thrust_deviation == pytest.approx(2.0)
    assert e.peak_moment_force == 0.0 and e.energy == pytest.approx(4.0, rel=2e-3)
    cols["controller.u2"] = 0.5 * np.sin(3.0 * t)  # du/dt = 1.5 cos(3 t): RMS 1.5 / sqrt(2)
    rough = smoothness(series(cols), 0.0)
    assert rough["u2"] == pytest.approx(1.5 / np.sqrt(2), rel=3e-2)


def _cells(table: str) -> list[list[str]]:
    return [row.strip("| ").split(" | ") for row in table.splitlines()[2:]]


NUMBER = r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?"


def test_the_readme_claims_table_is_what_the_report_says(done):
    """The claims table of the README and docs/paper.md is what ``ftq-figures --table`` prints for this
    run's report.json:
    the same claims, the same words, every number within 2 % (conic solvers answer slightly differently
    on another CPU, and the mu-dependent gains come from them)."""
    import re

    from ftq_fmu.experiments.table import claims_table, embedded_table
    from ftq_fmu.systems import REPO

    ours = _cells(claims_table(json.loads(done["report_json"].read_text())))
    for page in (REPO / "README.md", REPO / "docs" / "paper.md"):
        table = _cells(embedded_table(page.read_text()))
        assert len(table) == len(ours), page.name
        for mine, shown in zip(ours, table):
            assert [re.sub(NUMBER, "#", c) for c in mine] == [re.sub(NUMBER, "#", c) for c in shown], page.name
            pairs = zip(re.findall(NUMBER + "%?", " ".join(mine)), re.findall(NUMBER + "%?", " ".join(shown)))
            for a, b in pairs:  # a percentage is a difference of near-equal figures: within half a point
                tol = {"abs": 0.5} if a.endswith("%") else {"rel": 2e-2, "abs": 1e-12}
                assert float(b.rstrip("%")) == pytest.approx(float(a.rstrip("%")), **tol), (page.name, mine[0], a, b)


def test_the_output_based_hold_is_compared_with_the_open_loop_one(done):
    """The paper's suggestion for [0, T_max] from the same offsets: the claim's numbers are the runs'."""
    from ftq_fmu.claims import errors_at, hold_end

    runs = done["runs"]
    open_, pd = (runs[n].result.results for n in ("output_hold_open", "output_hold_pd"))
    t_max = hold_end(pd)
    assert t_max == pytest.approx(2.65, abs=2e-3) and hold_end(open_) == pytest.approx(t_max)
    e_open, e_pd = errors_at(open_, t_max)["position"], errors_at(pd, t_max)["position"]
    assert e_open == pytest.approx(np.sqrt(3.0), rel=0.05)  # the open-loop hold leaves the 1 m offsets as they are
    claim = next(c for c in done["claims"] if c["claim"].startswith("an output-based controller"))
    assert claim["verdict"].startswith("supported") == (e_pd < e_open)
    assert claim["data"]["output_hold_pd"]["error_at_t_max"]["position"] == pytest.approx(e_pd)


def test_the_disturbance_claim_follows_its_measurements(done):
    """Cor. 4.1 made testable: the verdict is 'supported' exactly when every measured estimation error
    after T_max is within its bound plus the undisturbed floor and the tracking stays practical."""
    claim = next(c for c in done["claims"] if c["claim"].startswith("under persistent bounded disturbances"))
    cases = {k: v for k, v in claim["data"].items() if k != "floor"}
    assert set(cases) == {"disturbance_constant", "disturbance_slow"}
    ok = all(all(e["within"]) for c in cases.values() for e in c["errors"].values())
    ok = ok and all(c["practical"] for c in cases.values())
    assert (claim["verdict"] == "supported") == ok
    slow = done["runs"]["disturbance_slow"].result.results  # the block's force reaches the plant
    assert np.max(np.abs(slow["disturbance.Fx"])) > 0.5
