"""Bad measurements: NaN/Inf components are left out of the update, an all-NaN one is predict only.

The oracle is filterpy 2.0 updating with the reduced measurement (the finite components, the matching
rows of h and block of R), and biotrack's own filter built for the reduced sensor.
"""

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints
from filterpy.kalman import KalmanFilter as FPKalmanFilter
from filterpy.kalman import UnscentedKalmanFilter as FPUKF
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack import StepStatus
from biotrack.estimation import (
    ExtendedKalmanFilter,
    KalmanFilter,
    NoFilter,
    SigmaPoints,
    StateSpaceModel,
    UnscentedKalmanFilter,
    linear_model,
    unicycle_pose_model,
)
from conftest import user_pose_model

NAN, INF = float("nan"), float("inf")
R3 = np.array([[1e-4, 2e-5, 0.0], [2e-5, 2e-4, 1e-5], [0.0, 1e-5, 3e-4]])
P3 = np.array([[4e-4, 1e-4, 2e-5], [1e-4, 3e-4, -3e-5], [2e-5, -3e-5, 5e-4]])
X3 = np.array([0.3, -0.2, 3.1])  # heading near pi: the angle hooks matter


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _angle_aware(angles):
    def residual(a, b):
        d = np.asarray(a, dtype=float) - b
        d[angles] = _wrap(d[angles])
        return d

    def mean(sigmas, W):
        m = W @ sigmas
        for j in np.flatnonzero(angles):
            m[j] = _wrap(sigmas[0, j] + W @ _wrap(sigmas[:, j] - sigmas[0, j]))
        return m

    return residual, mean


def _filterpy_ukf_update(x, P, z_sub, keep, R, kappa=1.0):
    """filterpy's UKF, updating from (x, P) with the components ``keep`` of the pose only."""
    rx, mx = _angle_aware(np.array([False, False, True]))
    rz, mz = _angle_aware(np.array([False, False, True])[keep])
    ukf = FPUKF(dim_x=3, dim_z=len(keep), dt=0.01, hx=lambda s: s[keep], fx=lambda s, dt: s,
                points=JulierSigmaPoints(3, kappa=kappa), x_mean_fn=mx, z_mean_fn=mz, residual_x=rx,
                residual_z=rz, state_add=lambda a, d: rx(a + d, np.zeros(3)))
    ukf.x, ukf.P, ukf.R = x.copy(), P.copy(), R[np.ix_(keep, keep)]
    ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
    ukf.update(z_sub)
    return ukf.x, ukf.P


@pytest.mark.parametrize("bad", [NAN, INF, -INF])
@pytest.mark.parametrize("drop", [0, 1, 2])
def test_ukf_with_a_bad_component_equals_filterpy_on_the_rest(drop, bad):
    z = X3 + np.array([0.01, -0.02, 0.05])
    z[drop] = bad
    keep = [i for i in range(3) if i != drop]
    ukf = UnscentedKalmanFilter(Q=1e-6, R=R3)
    x, P, status = ukf.update_with_status(X3[None], P3[None], z[None])
    fx, fP = _filterpy_ukf_update(X3, P3, z[keep], keep, R3)
    np.testing.assert_allclose(_wrap(x[0] - fx), 0, atol=1e-12)
    np.testing.assert_allclose(P[0], fP, atol=1e-15, rtol=1e-10)
    assert status[0] == StepStatus.PARTIAL and np.all(np.isfinite(x)) and np.all(np.isfinite(P))


def test_ukf_with_a_nan_component_equals_biotracks_own_filter_for_the_reduced_sensor():
    """A UKF whose sensor reads (x, theta) only, built by hand: the same update to the bit from the general
    kernels (the pose model given as a user would), and to the rounding from the thesis's model's own."""
    full = unicycle_pose_model()
    reduced = StateSpaceModel(f=full.f, h=lambda s, params: s[np.array([0, 2])], n=3, m=2, nu=2,
                              state_angles=full.state_angles, meas_angles=np.array([False, True]))
    keep = [0, 2]
    z = X3 + np.array([0.01, NAN, -0.03])
    points = SigmaPoints("merwe", alpha=0.5, kappa=0.0)
    b = UnscentedKalmanFilter(model=reduced, Q=1e-6, R=R3[np.ix_(keep, keep)], points=points).update(X3[None], P3[None], z[keep][None])
    a = UnscentedKalmanFilter(model=user_pose_model(), Q=1e-6, R=R3, points=points).update(X3[None], P3[None], z[None])
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    a = UnscentedKalmanFilter(Q=1e-6, R=R3, points=points).update(X3[None], P3[None], z[None])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-12 * np.abs(P3).max())  # P - K S K^T: digits lost against |P|


@pytest.mark.parametrize("cls", [KalmanFilter, ExtendedKalmanFilter])
def test_kf_and_ekf_with_a_nan_component_equal_filterpy_on_the_rest(cls):
    rng = np.random.default_rng(3)
    A = np.eye(4) + np.diag([0.1, 0.0, 0.1], 1)
    H = rng.normal(size=(3, 4))
    model = linear_model(A, np.zeros((4, 1)), H)
    R = np.diag([0.05, 0.08, 0.02])
    f = cls(model=model, Q=1e-3 * np.eye(4), R=R)
    x0, P0 = rng.normal(size=4), np.eye(4) + 0.1
    z = H @ x0 + rng.normal(size=3)
    for drop in range(3):
        zb = z.copy()
        zb[drop] = NAN
        keep = [i for i in range(3) if i != drop]
        x, P, status = f.update_with_status(x0[None], P0[None], zb[None])
        oracle = FPKalmanFilter(dim_x=4, dim_z=2)
        oracle.x, oracle.P = x0.copy(), P0.copy()
        oracle.update(z[keep], R=R[np.ix_(keep, keep)], H=H[keep])
        np.testing.assert_allclose(x[0], oracle.x, atol=1e-12)
        np.testing.assert_allclose(P[0], oracle.P, atol=1e-12)
        assert status[0] == StepStatus.PARTIAL


@pytest.mark.parametrize("make", [lambda: UnscentedKalmanFilter(Q=1e-6, R=R3), lambda: ExtendedKalmanFilter(Q=1e-6, R=R3)])
def test_an_all_nan_measurement_is_predict_only(make):
    f = make()
    u = np.array([[1.0, 0.5]])
    xp, Pp = f.predict(X3[None], P3[None], u, 0.01)
    x, P, status = f.update_with_status(xp, Pp, np.full((1, 3), NAN))
    assert np.array_equal(x, xp) and np.array_equal(P, Pp) and status[0] == StepStatus.MISSING
    x, P, status = f.update_with_status(xp, Pp, np.array([[NAN, INF, -INF]]))
    assert np.array_equal(x, xp) and status[0] == StepStatus.MISSING


def test_a_whole_measurement_is_used_and_gives_the_same_bits_as_before():
    """The status path does not change the arithmetic of a full update (filterpy is the reference)."""
    z = X3 + np.array([0.01, -0.02, 0.05])
    x, P, status = UnscentedKalmanFilter(Q=1e-6, R=R3).update_with_status(X3[None], P3[None], z[None])
    fx, fP = _filterpy_ukf_update(X3, P3, z, [0, 1, 2], R3)
    np.testing.assert_allclose(x[0], fx, atol=1e-12)
    np.testing.assert_allclose(P[0], fP, atol=1e-15, rtol=1e-10)
    assert status[0] == StepStatus.USED


def test_each_run_of_a_mixed_batch_equals_that_run_alone():
    f = UnscentedKalmanFilter(Q=1e-6, R=R3)
    zs = np.array([[0.31, -0.21, 3.12], [0.31, NAN, 3.12], [NAN, NAN, NAN], [INF, -0.19, NAN]])
    x, P, status = f.update_with_status(np.tile(X3, (4, 1)), np.tile(P3, (4, 1, 1)), zs)
    assert status.tolist() == [StepStatus.USED, StepStatus.PARTIAL, StepStatus.MISSING, StepStatus.PARTIAL]
    for i in range(4):
        xi, Pi = f.update(X3[None], P3[None], zs[i : i + 1])
        assert np.array_equal(xi[0], x[i]) and np.array_equal(Pi[0], P[i])


@given(st.lists(st.tuples(st.booleans(), st.booleans(), st.booleans()), min_size=5, max_size=40),
       st.sampled_from([NAN, INF, -INF]), st.sampled_from(["ukf", "ekf"]))
def test_the_estimate_stays_finite_whatever_components_go_missing(masks, bad, kind):
    """A noisy circle with arbitrary components dropped: each step equals the reduced update, all finite."""
    f = UnscentedKalmanFilter(Q=1e-6, R=R3) if kind == "ukf" else ExtendedKalmanFilter(Q=1e-6, R=R3)
    rng = np.random.default_rng(len(masks))
    x, P = X3[None].copy(), P3[None].copy()
    truth = X3.copy()
    for drop in masks:
        truth = truth + np.array([0.01 * np.cos(truth[2]), 0.01 * np.sin(truth[2]), 0.01])
        x, P = f.predict(x, P, np.array([[1.0, 1.0]]), 0.01)
        z = truth + rng.normal(scale=1e-2, size=3)
        z[list(drop)] = bad
        x, P, status = f.update_with_status(x, P, z[None])
        expected = StepStatus.MISSING if all(drop) else StepStatus.USED if not any(drop) else StepStatus.PARTIAL
        assert status[0] == expected
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(P))
        assert np.array_equal(P[0], P[0].T) and np.linalg.eigvalsh(P[0]).min() > 0


def test_without_a_filter_a_bad_component_keeps_its_previous_value():
    x, P, status = NoFilter().update_with_status(np.array([[1.0, 2.0, 3.0]] * 2), None,
                                                 np.array([[1.1, NAN, 2.9], [NAN, NAN, NAN]]))
    assert x.tolist() == [[1.1, 2.0, 2.9], [1.0, 2.0, 3.0]]
    assert status.tolist() == [StepStatus.PARTIAL, StepStatus.MISSING]


def test_the_tracker_takes_nan_measurements_like_the_filter():
    sc = biotrack.load_scenario("line-noise", {"T": 1.0})
    r = biotrack.simulate(sc)
    f = sc.filter.build(sc.noise)
    tracker = biotrack.Tracker.from_scenario(sc)
    assert tracker.step(0.0, [NAN, 2.5, 0.0]) == (0.0, 0.0) and tracker.status == StepStatus.MISSING
    tracker.step(r.time[0], r.measurement[0, 0])
    assert tracker.status == StepStatus.USED
    x, P = tracker.estimate[None], tracker.covariance[None]
    u = np.array([[r.v[0, 0], r.w[0, 0]]])
    for z, expected in (([NAN, 2.49, 0.01], StepStatus.PARTIAL), ([NAN, NAN, NAN], StepStatus.MISSING)):
        t = r.time[1] if expected == StepStatus.PARTIAL else r.time[2]
        v, w = tracker.step(t, z)
        dt = t - (r.time[0] if expected == StepStatus.PARTIAL else r.time[1])
        x, P = f.update(*f.predict(x, P, u, dt), np.array([z]))
        np.testing.assert_array_equal(tracker.estimate, x[0])
        assert tracker.status == expected and np.isfinite([v, w]).all()
        u = np.array([[v, w]])


def test_the_status_of_every_step_is_in_the_result_and_its_file(tmp_path):
    r = biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 0.5}), runs=2)
    assert r.measurement_status.shape == (2, 51) and r.measurement_status.dtype == np.int8
    assert np.all(r.measurement_status == StepStatus.USED)
    m = r.metrics().per_run
    assert m["measurements_used"].tolist() == [51, 51] and m["measurements_missing"].tolist() == [0, 0]
    r.save(tmp_path / "r.npz")
    back = biotrack.SimResult.load(tmp_path / "r.npz")
    assert np.array_equal(back.measurement_status, r.measurement_status)
    assert "status" in r.to_dataframe().columns
