"""The private pose-model kernels (``estimation._pose_kernels``) against the general kernels: their contract."""


import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from biotrack.estimation import (
    ExtendedKalmanFilter,
    SigmaPoints,
    UnscentedKalmanFilter,
    ekf_predict,
    ekf_update,
    ukf_predict,
    ukf_update,
    unicycle_pose_model,
)
from biotrack.estimation import _pose_kernels as pose
from biotrack.estimation.gating import gate_thresholds
from biotrack.estimation.health import MISSING, PARTIAL, REJECTED, REPAIRED, USED
from biotrack.estimation.models import pose_measurement, pose_measurement_jacobian
from biotrack.geometry import POSE_ANGLES
from biotrack.robot import unicycle_jacobian, unicycle_model
from conftest import user_pose_model

NO_GATE = np.full(4, np.inf)
NO_GATES = (np.inf,) * 4  # as the pose kernels take them


def _covariance(rng, spread):
    A = rng.normal(size=(3, 3)) * spread
    return A @ A.T + np.eye(3) * 1e-6


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 2.0), st.sampled_from(["julier", "merwe"]))
def test_the_pose_kernels_equal_the_general_sigma_point_kernels(seed, spread, kind):
    """Prediction and correction, the Kalman-form shortcut and the sigma-point fallback alike."""
    rng = np.random.default_rng(seed)
    points = SigmaPoints(kind, kappa=1.0 if kind == "julier" else 0.0, alpha=0.7)
    Wm, Wc, scale = points.weights(3)
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
    P, Q, R = _covariance(rng, spread), _covariance(rng, 0.01), _covariance(rng, 0.05)
    u = rng.normal(size=2)
    z = x + rng.normal(size=3) * 0.1
    m = unicycle_pose_model()
    x_gen, P_gen, s_gen = ukf_predict(x, P, u, 0.05, unicycle_model, m.params, Q, Wm, Wc, scale, POSE_ANGLES)
    x_fast, P_fast, s_fast = pose.pose_ukf_predict(tuple(x), pose.sym6(P), u[0], u[1], 0.05, pose.sym6(Q), tuple(Wm), tuple(Wc), scale)
    assert s_fast == s_gen == 0
    np.testing.assert_allclose(x_fast, x_gen, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-11, atol=1e-14)
    x_gen, P_gen, s_gen = ukf_update(x, P, z, pose_measurement, m.params, R, Wm, Wc, scale, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, s_fast = pose.pose_ukf_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(Wm), tuple(Wc), scale, NO_GATES)
    assert s_fast == s_gen  # USED, plus REPAIRED where the wrapped points left P near singular
    # rounding only: the subtraction P - K S K^T loses digits relative to the size of P
    size = max(1.0, np.abs(P).max())
    np.testing.assert_allclose(np.subtract(x_fast, x_gen), 0.0, atol=1e-12 * size)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=0, atol=1e-11 * size)


def test_the_ukf_update_takes_the_sigma_point_form_when_the_heading_spread_is_wide():
    P = np.diag([0.1, 0.1, 4.0])  # points 4 rad either side of the mean: their headings wrap
    Wm, Wc, scale = SigmaPoints().weights(3)
    assert scale * P[2, 2] > pose.SHORTCUT_SPREAD**2
    x, z, R = np.array([0.0, 0.0, 3.0]), np.array([0.1, 0.0, -3.0]), np.eye(3) * 0.01
    x_gen, P_gen, _ = ukf_update(x, P, z, pose_measurement, np.zeros(0), R, Wm, Wc, scale, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, _ = pose.pose_ukf_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(Wm), tuple(Wc), scale, NO_GATES)
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), atol=1e-12)
    x_kf, _, _ = pose.pose_kalman_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), NO_GATES)
    assert abs(x_kf[2] - x_gen[2]) > 1e-3  # the points' headings wrapped: the Kalman form would differ here


@given(st.integers(0, 2**32 - 1))
def test_the_pose_ekf_kernels_equal_the_general_ones(seed):
    rng = np.random.default_rng(seed)
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
    P, Q, R = _covariance(rng, 0.3), _covariance(rng, 0.01), _covariance(rng, 0.05)
    u, z = rng.normal(size=2), x + rng.normal(size=3) * 0.1
    x_gen, P_gen, _ = ekf_predict(x, P, u, 0.05, unicycle_model, unicycle_jacobian, np.zeros(0), Q)
    x_fast, P_fast, _ = pose.pose_ekf_predict(tuple(x), pose.sym6(P), u[0], u[1], 0.05, pose.sym6(Q))
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-13)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-12, atol=1e-15)
    x_gen, P_gen, _ = ekf_update(x, P, z, pose_measurement, pose_measurement_jacobian, np.zeros(0), R, POSE_ANGLES, POSE_ANGLES, NO_GATE)
    x_fast, P_fast, _ = pose.pose_kalman_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), NO_GATES)
    np.testing.assert_allclose(x_fast, x_gen, atol=1e-12)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=1e-10, atol=1e-14)


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 2.0), st.sampled_from(["ukf", "ekf"]))
def test_the_pose_innovations_equal_the_general_ones(seed, spread, kind):
    """``innovation`` of the filter objects on the thesis's model (pose kernels) and on the same model
    given as a user would (general kernels): the Kalman form, the UKF's sigma-point form beyond
    ``SHORTCUT_SPREAD``, and NaN components, which give NaN in y and leave S whole."""
    rng = np.random.default_rng(seed)
    runs = 4
    x = np.column_stack([rng.normal(size=runs), rng.normal(size=runs), rng.uniform(-np.pi, np.pi, runs)])
    P = np.stack([_covariance(rng, spread) for _ in range(runs)])
    z = x + rng.normal(size=(runs, 3)) * 0.1
    z[1, 1] = np.nan
    z[2] = np.nan
    build = UnscentedKalmanFilter if kind == "ukf" else ExtendedKalmanFilter
    fast = build(Q=1e-4, R=_covariance(rng, 0.05))
    general = build(model=user_pose_model(), Q=fast.Q, R=fast.R)
    assert fast._pose and not general._pose
    (y_fast, S_fast), (y_gen, S_gen) = fast.innovation(x, P, z), general.innovation(x, P, z)
    assert np.array_equal(np.isnan(y_fast), np.isnan(z)) and np.array_equal(np.isnan(y_gen), np.isnan(z))
    size = max(1.0, np.abs(P).max())
    np.testing.assert_allclose(y_fast, y_gen, rtol=0, atol=1e-12 * size)
    np.testing.assert_allclose(S_fast, S_gen, rtol=0, atol=1e-12 * size)


def test_the_gate_and_the_repair_in_the_pose_kernels():
    Wm, Wc, scale = SigmaPoints().weights(3)
    x, P, R = (0.0, 0.0, 0.0), pose.sym6(np.eye(3) * 1e-4), pose.sym6(np.eye(3) * 1e-4)
    far = (1.0, 0.0, 0.0)  # 70 sigma away
    assert pose.pose_ukf_update(x, P, far, R, tuple(Wm), tuple(Wc), scale, (np.inf, np.inf, np.inf, 11.34)) == (x, P, REJECTED)
    assert pose.pose_ukf_update(x, P, far, R, tuple(Wm), tuple(Wc), scale, NO_GATES)[2] == USED
    broken = (1e-4, 2e-4, 0.0, 1e-4, 0.0, 1e-4)  # not positive definite
    x_new, P_new, status = pose.pose_ukf_predict(x, broken, 1.0, 0.0, 0.01, R, tuple(Wm), tuple(Wc), scale)
    assert status == REPAIRED and pose.positive_definite(P_new)


MASKS = [m for m in np.ndindex(2, 2, 2) if 0 < sum(m) < 3]  # 1: the component is measured


@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 2.0), st.sampled_from(MASKS), st.sampled_from([np.nan, np.inf, -np.inf]),
       st.sampled_from(["ukf", "ekf"]), st.sampled_from([None, 0.9, 0.999]))
def test_a_measurement_with_gaps_is_corrected_as_the_general_kernels_do_on_its_finite_rows(seed, spread, mask, bad, kind, gate_probability):
    """Each way of leaving components out (``_measured``), against ``ukf_update`` / ``ekf_update``, which
    take the finite rows of h, H and R; the gate for the number of components measured included."""
    rng = np.random.default_rng(seed)
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
    P, R = _covariance(rng, spread), _covariance(rng, 0.05)
    z = x + rng.normal(size=3) * 0.3
    z[np.array(mask) == 0] = bad
    gates = gate_thresholds(gate_probability, 3)
    m = unicycle_pose_model()
    if kind == "ukf":
        Wm, Wc, scale = SigmaPoints().weights(3)
        x_gen, P_gen, s_gen = ukf_update(x, P, z, pose_measurement, m.params, R, Wm, Wc, scale, POSE_ANGLES, POSE_ANGLES, gates)
        x_fast, P_fast, s_fast = pose.pose_ukf_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(Wm), tuple(Wc), scale, tuple(gates))
    else:
        x_gen, P_gen, s_gen = ekf_update(x, P, z, pose_measurement, pose_measurement_jacobian, m.params, R, POSE_ANGLES, POSE_ANGLES, gates)
        x_fast, P_fast, s_fast = pose.pose_kalman_update(tuple(x), pose.sym6(P), tuple(z), pose.sym6(R), tuple(gates))
    assert s_fast == s_gen and s_fast & (PARTIAL | REJECTED)
    size = max(1.0, np.abs(P).max())
    np.testing.assert_allclose(np.subtract(x_fast, x_gen), 0.0, atol=1e-12 * size)
    np.testing.assert_allclose(P_fast, pose.sym6(P_gen), rtol=0, atol=1e-11 * size)


def test_no_finite_component_is_predict_only_and_without_a_filter_the_finite_ones_are_taken():
    x, P = (1.0, 2.0, 0.5), pose.sym6(np.eye(3) * 0.1)
    p = pose.filter_params(np.eye(3) * 1e-4, np.eye(3) * 1e-2, SigmaPoints().weights(3))
    for kind in (pose.UKF, pose.EKF):
        assert pose.update(kind, p, x, P, (np.nan, np.inf, np.nan)) == (x, P, MISSING)
    assert pose.update(pose.NO_FILTER, p, x, P, (1.5, np.nan, -0.25)) == ((1.5, 2.0, -0.25), P, PARTIAL)
    assert pose.update(pose.NO_FILTER, p, x, P, (1.5, 2.5, -0.25)) == ((1.5, 2.5, -0.25), P, USED)
    assert pose.update(pose.NO_FILTER, p, x, P, (np.nan,) * 3) == (x, P, MISSING)


_COMPONENT = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([np.nan, np.inf, -np.inf]))


@given(st.tuples(_COMPONENT, _COMPONENT, _COMPONENT), st.tuples(*[st.floats(-1e3, 1e3)] * 3))
def test_no_filters_update_is_the_general_hold_unmeasured(z, x):
    """The pose kernels' update without a filter is the tuple twin of ``base.hold_unmeasured``: the same
    estimate and status for every mask of missing components."""
    from biotrack.estimation.base import hold_unmeasured

    P = pose.sym6(np.eye(3))
    x_pose, P_pose, status_pose = pose.update(pose.NO_FILTER, pose.filter_params(), x, P, z)
    x_gen, status_gen = hold_unmeasured(np.array(x), np.array(z))
    assert np.array_equal(x_pose, x_gen) and P_pose == P and status_pose == status_gen


@given(st.integers(0, 2**32 - 1), st.floats(1e-4, 1.0), st.sampled_from(["ukf", "ekf"]), st.sampled_from(["julier", "merwe"]))
def test_the_fast_step_is_predict_then_update_bit_for_bit_where_it_says_exact(seed, spread, kind, points):
    """``fast_step`` (the batch loop's branch-free step) against ``predict`` then ``update`` (the scalar
    path, the online tracker's and the rare lanes'): equal to the bit where it reports ``exact``, and
    exact for the small spreads a tracking filter lives at."""
    rng = np.random.default_rng(seed)
    weights = SigmaPoints(points, kappa=1.0 if points == "julier" else 0.0, alpha=0.7).weights(3)
    p = pose.filter_params(_covariance(rng, 0.01), _covariance(rng, 0.05), weights, gate_thresholds(0.999, 3))
    k = pose.UKF if kind == "ukf" else pose.EKF
    x, P = (rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)), pose.sym6(_covariance(rng, spread))
    v, w = rng.normal(size=2)
    z = tuple(np.add(x, rng.normal(size=3) * 0.1))
    x_fast, P_fast, status_fast, exact = pose.fast_step(k, p, x, P, v, w, 0.05, z)
    x_pred, P_pred, predicted = pose.predict(k, p, x, P, v, w, 0.05)
    x_gen, P_gen, corrected = pose.update(k, p, x_pred, P_pred, z)
    if spread < 0.1:
        assert exact
    if exact:
        assert (x_fast, P_fast, status_fast) == (x_gen, P_gen, predicted | corrected)
