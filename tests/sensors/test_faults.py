"""The chi-square outlier gate and the sensor faults a scenario can inject.

Statistical checks use fixed seeds and state their bounds: a count of Bernoulli(p) events over N
trials must lie within 4 binomial standard deviations of N p.
"""

import math
import threading

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints
from filterpy.kalman import UnscentedKalmanFilter as FPUKF
from scipy.stats import chi2

import biotrack
from biotrack import StepStatus
from biotrack.estimation import ExtendedKalmanFilter, UnscentedKalmanFilter
from biotrack.sensors.faults import BIAS, DROPOUT, NEVER_STEPS, OUTLIER, STUCK, STUCK_END, STUCK_FROM, STUCK_SOURCE, FaultsConfig

NAN = float("nan")
R = np.diag([1e-4, 1e-4, 1e-4])
X = np.array([0.5, 4.0, 0.2])
P = np.diag([2e-4, 3e-4, 1e-4])

FIELDS = ("true_pose", "measurement", "estimate", "covariance", "v", "w", "measurement_status", "injected_faults")


def _within_binomial(count, trials, p, sigmas=4.0):
    return abs(count - trials * p) <= sigmas * np.sqrt(trials * p * (1 - p))


def _filterpy_innovation(z):
    """filterpy's innovation y and its covariance S for the UKF update of (X, P) with z (whole pose)."""
    ukf = FPUKF(dim_x=3, dim_z=3, dt=0.01, hx=lambda s: s.copy(), fx=lambda s, dt: s, points=JulierSigmaPoints(3, kappa=1.0))
    ukf.x, ukf.P, ukf.R = X.copy(), P.copy(), R.copy()
    ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
    ukf.update(z)
    return ukf.y, ukf.S, ukf.mahalanobis


@pytest.mark.parametrize("make", [UnscentedKalmanFilter, ExtendedKalmanFilter])
def test_the_gate_rejects_a_50_sigma_outlier_and_leaves_x_and_p_bit_equal(make):
    z = X + np.array([50 * np.sqrt(R[0, 0] + P[0, 0]), 0.0, 0.0])
    gated = make(Q=1e-6, R=R, gate_probability=0.999)
    x, Pn, status = gated.update_with_status(X[None], P[None], z[None])
    assert status[0] == StepStatus.REJECTED
    assert np.array_equal(x[0], X) and np.array_equal(Pn[0], P)
    # off by default: the same outlier is used
    x, Pn, status = make(Q=1e-6, R=R).update_with_status(X[None], P[None], z[None])
    assert status[0] == StepStatus.USED and x[0, 0] > X[0] + 0.1


def test_the_gate_threshold_is_the_chi2_quantile_of_filterpys_nis():
    """A measurement just inside the chi2(3) quantile is used, just outside it is rejected."""
    direction = np.array([1.0, -0.5, 0.3])
    y, S, _ = _filterpy_innovation(X + direction)
    nis_unit = direction @ np.linalg.solve(S, direction)  # h(x) = x: the innovation scales with the offset
    gate = chi2.ppf(0.99, 3)
    ukf = UnscentedKalmanFilter(Q=1e-6, R=R, gate_probability=0.99)
    for factor, expected in ((1 - 1e-6, StepStatus.USED), (1 + 1e-6, StepStatus.REJECTED)):
        z = X + direction * np.sqrt(gate / nis_unit * factor)
        _, _, mahalanobis = _filterpy_innovation(z)
        assert (mahalanobis**2 > gate) == (expected == StepStatus.REJECTED)
        assert ukf.update_with_status(X[None], P[None], z[None])[2][0] == expected


def test_the_gate_counts_the_measured_components_only():
    """Two finite components: the chi2(2) quantile applies (a NIS between chi2_2 and chi2_3 is rejected)."""
    ukf = UnscentedKalmanFilter(Q=1e-6, R=R, gate_probability=0.95)
    lo, hi = chi2.ppf(0.95, 2), chi2.ppf(0.95, 3)
    s = np.sqrt(R[0, 0] + P[0, 0])
    z = X + np.array([s * np.sqrt(0.5 * (lo + hi)), NAN, 0.0])  # NIS = (dx / s)^2 on (x, theta)
    x, Pn, status = ukf.update_with_status(X[None], P[None], z[None])
    assert status[0] == StepStatus.REJECTED and np.array_equal(x[0], X) and np.array_equal(Pn[0], P)
    z[1] = X[1]  # three components, the same NIS: inside the chi2(3) quantile
    assert ukf.update_with_status(X[None], P[None], z[None])[2][0] == StepStatus.USED


def test_injected_outliers_are_rejected_by_the_gate_and_the_estimate_is_saved():
    base = {"T": 5.0, "faults.outlier_probability": 0.05, "faults.outlier_size": 0.5}  # 50 sigma of R = 1e-4
    gated = biotrack.simulate(biotrack.load_scenario("line-noise", {**base, "filter.gate_probability": 0.999}), runs=8)
    plain = biotrack.simulate(biotrack.load_scenario("line-noise", base), runs=8)
    outliers = (gated.injected_faults & OUTLIER) != 0
    rejected = (gated.measurement_status & StepStatus.REJECTED) != 0
    assert _within_binomial(outliers.sum(), 8 * 500, 0.05)
    assert np.array_equal(outliers, (plain.injected_faults & OUTLIER) != 0)  # the same faults: seeded per run
    assert rejected[outliers].mean() >= 0.99
    assert rejected[~outliers].mean() <= 0.01
    m_gated, m_plain = gated.metrics().per_run, plain.metrics().per_run
    assert np.array_equal(m_gated["measurements_rejected"], rejected.sum(axis=1))
    assert m_gated["estimation_rmse"].mean() < 0.25 * m_plain["estimation_rmse"].mean()
    assert np.all((plain.measurement_status & StepStatus.REJECTED) == 0)


def test_the_gate_rejects_clean_measurements_at_its_false_alarm_rate():
    """Matched Q and R: NIS ~ chi2(3), so a 0.99 gate refuses about 1% of clean measurements."""
    r = biotrack.simulate(biotrack.load_scenario("line-noise", {"filter.gate_probability": 0.99}), runs=20, seed=3)
    rejected = int(r.metrics().per_run["measurements_rejected"].sum())
    assert _within_binomial(rejected, 20 * 1000, 0.01), rejected


def test_injected_dropouts_show_as_missing_at_the_configured_rate():
    r = biotrack.simulate(biotrack.load_scenario("line-noise", {"faults.dropout_probability": 0.2}), runs=10)
    dropped = (r.injected_faults & DROPOUT) != 0
    missing = r.measurement_status == StepStatus.MISSING
    assert np.array_equal(dropped, missing) and not dropped[:, 0].any()
    assert np.all(np.isnan(r.measurement[dropped])) and np.all(np.isfinite(r.estimate))
    count = int(r.metrics().per_run["measurements_missing"].sum())
    assert _within_binomial(count, 10 * 1000, 0.2), count
    assert r.metrics().per_run["measurements_used"].sum() == 10 * 1001 - count


def test_dropout_windows_are_missing_and_the_filter_coasts_through_them():
    r = biotrack.simulate(biotrack.load_scenario("circle-noise", {"faults.dropout_windows": [[2.0, 3.0], [5.5, 5.6]]}))
    t = r.time
    inside = ((t >= 2.0) & (t < 3.0)) | ((t >= 5.5) & (t < 5.6))
    assert np.array_equal(r.measurement_status[0] == StepStatus.MISSING, inside)
    assert r.metrics().per_run["measurements_missing"][0] == inside.sum() == 110
    # predict only: P grows through the window, and the estimate stays close (the model is right)
    k0, k1 = np.flatnonzero(inside)[[0, 99]]
    assert np.trace(r.covariance[0, k1]) > np.trace(r.covariance[0, k0])
    assert np.linalg.norm(r.estimate[0, k1, :2] - r.true_pose[0, k1, :2]) < 0.05


def test_a_stuck_sensor_repeats_its_last_reading_and_the_gate_catches_it():
    overrides = {"faults.stuck_from": 3.0, "faults.stuck_duration": 2.0}
    r = biotrack.simulate(biotrack.load_scenario("line-noise", overrides))
    t = r.time
    stuck = (t >= 3.0) & (t < 5.0)
    before = np.flatnonzero(t < 3.0)[-1]
    assert np.array_equal((r.injected_faults[0] & STUCK) != 0, stuck)
    assert np.all(r.measurement[0, stuck] == r.measurement[0, before])
    assert not np.any(r.measurement[0, ~stuck][before + 1 :] == r.measurement[0, before])
    gated = biotrack.simulate(biotrack.load_scenario("line-noise", {**overrides, "filter.gate_probability": 0.999}))
    late = stuck & (t >= 3.5)  # the robot has moved 0.5 m from the stuck reading by then
    assert np.all(gated.measurement_status[0, late] == StepStatus.REJECTED)
    def err(res):
        return np.linalg.norm(res.estimate[0, late, :2] - res.true_pose[0, late, :2], axis=1).max()

    assert err(gated) < 0.1 < err(r)


def test_a_bias_step_shifts_the_measurements_from_its_time():
    bias = [0.05, -0.02, 0.1]
    r = biotrack.simulate(biotrack.load_scenario("line-noise", {"faults.bias_from": 4.0, "faults.bias": bias}), runs=4)
    after = r.time >= 4.0
    assert np.array_equal((r.injected_faults[0] & BIAS) != 0, after)
    err = (r.measurement - r.true_pose)[:, after].reshape(-1, 3)
    # the noise is N(0, 1e-4) per component: the mean error is the bias within 4 standard errors
    np.testing.assert_allclose(err.mean(axis=0), bias, atol=4 * 1e-2 / np.sqrt(err.shape[0]))
    before = (r.measurement - r.true_pose)[:, 1:][:, ~after[1:]].reshape(-1, 3)
    np.testing.assert_allclose(before.mean(axis=0), 0, atol=4 * 1e-2 / np.sqrt(before.shape[0]))


@pytest.mark.parametrize("name", ["line-noise", "circle-noise"])
def test_faults_are_seeded_per_run_a_batch_equals_its_runs_to_the_bit(name):
    overrides = {"T": 2.0, "faults.outlier_probability": 0.1, "faults.outlier_size": 0.2, "faults.dropout_probability": 0.1,
                 "faults.stuck_from": 1.0, "faults.stuck_duration": 0.2, "faults.bias_from": 1.5, "faults.bias": [0.01, 0, 0],
                 "filter.gate_probability": 0.999}
    sc = biotrack.load_scenario(name, overrides)
    batch = biotrack.simulate(sc, runs=4, seed=11)
    for i in range(4):
        single = biotrack.simulate(sc, runs=[i], seed=11)
        for f in FIELDS:
            assert np.array_equal(getattr(batch, f)[i], getattr(single, f)[0], equal_nan=True), f
    assert len({batch.injected_faults[i].tobytes() for i in range(4)}) == 4


def test_faults_that_never_fire_change_nothing():
    clean = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 1.0}), runs=2)
    late = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 1.0, "faults.bias_from": 5.0, "faults.bias": [1, 1, 1]}), runs=2)
    for f in FIELDS[:-1]:
        assert np.array_equal(getattr(clean, f), getattr(late, f)), f


def test_the_tracker_fed_faulty_measurements_reproduces_the_simulation():
    sc = biotrack.load_scenario("line-noise", {"T": 2.0, "faults.dropout_probability": 0.2, "faults.outlier_probability": 0.05,
                                               "faults.outlier_size": 0.3, "filter.gate_probability": 0.999})
    r = biotrack.simulate(sc)
    tracker = biotrack.Tracker.from_scenario(sc)
    for k in range(sc.steps):
        v, w = tracker.step(r.time[k], r.measurement[0, k])
        assert tracker.status == r.measurement_status[0, k]
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=1e-9, atol=1e-12)
    assert {StepStatus.MISSING, StepStatus.REJECTED, StepStatus.USED} <= set(r.measurement_status[0].tolist())


def test_a_scenario_with_faults_round_trips_through_toml(tmp_path):
    sc = biotrack.load_scenario("line-noise", {"faults.dropout_windows": [[1, 2]], "faults.stuck_from": 3.0,
                                               "filter.gate_probability": 0.99, "filter.on_bad_covariance": "raise"})
    sc.save(tmp_path / "f.toml")
    back = biotrack.load_scenario(tmp_path / "f.toml")
    assert back == sc and back.to_toml() == sc.to_toml()
    assert "[faults]" not in biotrack.load_scenario("line-noise").to_toml()


def _params_in_time(faults, dt, seconds=10.0):
    """faults.params(dt), or a failure if it takes more than ``seconds`` (a loop that never ends) or raises."""
    out = {}

    def work():
        try:
            out["params"] = faults.params(dt)
        except Exception as exc:  # reported below
            out["error"] = exc

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    worker.join(seconds)
    assert not worker.is_alive(), f"FaultsConfig(stuck_from={faults.stuck_from!r}).params({dt}) did not end in {seconds} s"
    assert "error" not in out, f"FaultsConfig(stuck_from={faults.stuck_from!r}).params({dt}) raised {out.get('error')!r}"
    return out["params"]


@pytest.mark.parametrize("stuck_from", [1e23, 1e308, 1.7976931348623157e308, NEVER_STEPS * 0.01, 3e14])
@pytest.mark.parametrize("duration", [None, 2.0, 1e308])
def test_a_stuck_time_beyond_any_run_is_a_sensor_that_never_sticks(stuck_from, duration):
    """From 2^52 steps on (a run has at most 1e9) the fault is never reached: found at once, not by a
    countdown that float precision never ends (1e23) or an overflow (1e308)."""
    q = _params_in_time(FaultsConfig(stuck_from=stuck_from, stuck_duration=duration), 0.01)
    assert (q[STUCK_FROM], q[STUCK_END], q[STUCK_SOURCE]) == (math.inf, math.inf, 0.0)


def test_a_stuck_time_just_within_reach_keeps_its_reading():
    """Below the bound the reading repeated is still the last before stuck_from, found in a step or two."""
    for stuck_from, dt in ((1e13, 0.01), (4e13, 0.01), (3.0, 0.01), (0.3, 0.1), (0.005, 0.01)):
        q = _params_in_time(FaultsConfig(stuck_from=stuck_from), dt)
        k = int(q[STUCK_SOURCE])
        assert q[STUCK_FROM] == stuck_from and q[STUCK_END] == math.inf
        assert k * dt < stuck_from and (k == 0 or not (k + 1) * dt < stuck_from)


@pytest.mark.parametrize("stuck_from", [1e23, 1e308])
def test_a_scenario_stuck_beyond_its_run_runs_as_one_without_the_fault(stuck_from):
    plain = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 1.0}))
    never = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 1.0, "faults.stuck_from": stuck_from}))
    assert not np.any(never.injected_faults & STUCK)
    np.testing.assert_array_equal(never.measurement, plain.measurement)
    np.testing.assert_array_equal(never.estimate, plain.estimate)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"faults.outlier_probability": 1.5}, r"faults\.outlier_probability must be a probability in \[0, 1\]"),
        ({"faults.dropout_probability": -0.1}, r"faults\.dropout_probability must be a finite number >= 0"),
        ({"faults.outlier_probability": 0.1}, r"faults\.outlier_size must be > 0"),
        ({"faults.outlier_size": "big"}, r"faults\.outlier_size must be a number"),
        ({"faults.dropout_windows": [[2.0, 1.0]]}, r"faults\.dropout_windows: each window must be \[start, end\]"),
        ({"faults.dropout_windows": [1.0, 2.0]}, r"faults\.dropout_windows: each window"),
        ({"faults.dropout_windows": 3}, r"faults\.dropout_windows must be a list"),
        ({"faults.stuck_duration": 1.0}, r"faults\.stuck_duration needs faults\.stuck_from"),
        ({"faults.stuck_from": 1.0, "faults.stuck_duration": 0.0}, r"faults\.stuck_duration must be a finite number > 0"),
        ({"faults.stuck_from": -1.0}, r"faults\.stuck_from must be a finite number >= 0"),
        ({"faults.bias": [0.1, 0, 0]}, r"faults\.bias needs faults\.bias_from"),
        ({"faults.bias": [0.1, 0], "faults.bias_from": 1.0}, r"faults\.bias must be three finite numbers"),
        ({"faults.jam": 1.0}, r"faults\.jam is not a known key"),
        ({"filter.gate_probability": 1.0}, r"filter\.gate_probability must be a probability in \(0, 1\)"),
        ({"filter.gate_probability": 0.0}, r"filter\.gate_probability must be a probability in \(0, 1\)"),
        ({"filter.on_bad_covariance": "ignore"}, r"filter\.on_bad_covariance must be 'repair' or 'raise'"),
    ],
)
def test_bad_fault_and_gate_settings_are_refused_with_the_key_and_the_rule(overrides, message):
    with pytest.raises(ValueError, match=message) as info:
        biotrack.load_scenario("line-noise", overrides)
    assert "scenario 'line-noise'" in str(info.value)


def test_the_filter_objects_check_their_gate_and_covariance_options():
    with pytest.raises(ValueError, match="gate_probability"):
        UnscentedKalmanFilter(Q=1e-6, R=R, gate_probability=2.0)
    with pytest.raises(ValueError, match="on_bad_covariance"):
        ExtendedKalmanFilter(Q=1e-6, R=R, on_bad_covariance="shrug")
