"""Time steps: dt <= 0 or non-finite is refused where it enters; long predict-only stretches keep P sane."""

import math

import numpy as np
import pytest

import biotrack
from biotrack.control import Backstepping, Bioinspired
from biotrack.estimation import (
    ExtendedKalmanFilter,
    KalmanFilter,
    NoFilter,
    SigmaPoints,
    UnscentedKalmanFilter,
    linear_model,
)
from biotrack.robot import unicycle_jacobian

BAD_DT = [0.0, -0.01, -1e-300, float("nan"), float("inf"), -float("inf"), None, "0.01", True]
FILTERS = {
    "ukf": UnscentedKalmanFilter(Q=1e-6, R=1e-4),
    "ukf-merwe": UnscentedKalmanFilter(Q=1e-6, R=1e-4, points=SigmaPoints("merwe", alpha=0.1, beta=2.0, kappa=0.0)),
    "ekf": ExtendedKalmanFilter(Q=1e-6, R=1e-4),
    "kf": KalmanFilter(model=linear_model(np.eye(3), np.zeros((3, 2)), np.eye(3)), Q=1e-6, R=1e-4),
    "none": NoFilter(),
}


@pytest.mark.parametrize("dt", BAD_DT, ids=repr)
@pytest.mark.parametrize("name", FILTERS)
def test_filters_refuse_a_bad_time_step(name, dt):
    x, P, u = np.zeros((2, 3)), np.broadcast_to(np.eye(3) * 1e-4, (2, 3, 3)).copy(), np.ones((2, 2))
    with pytest.raises(ValueError, match=r"dt must be a finite number of seconds > 0"):
        FILTERS[name].predict(x, P, u, dt)
    with pytest.raises(ValueError, match=r"dt must be a finite number of seconds > 0"):
        FILTERS[name].predict_with_status(x, P, u, dt)


@pytest.mark.parametrize("dt", BAD_DT, ids=repr)
def test_controllers_and_the_tracker_refuse_a_bad_time_step(dt):
    for law in (Backstepping(), Bioinspired()):
        with pytest.raises(ValueError, match=r"dt must be a finite number of seconds > 0"):
            law.command(0.0, np.zeros((1, 3)), 1.0, 0.0, law.initial_state(1), dt)
    sc = biotrack.load_scenario("line-noise")
    with pytest.raises(ValueError, match=r"dt must be a finite number of seconds > 0"):
        biotrack.Tracker(sc.reference, sc.controller.build(), sc.filter.build(sc.noise), dt=dt)


@pytest.mark.parametrize("t_next", [0.5, 0.4, -1.0, float("nan"), float("inf"), None, "later"], ids=repr)
def test_the_tracker_refuses_time_that_does_not_move_forward(t_next):
    tracker = biotrack.Tracker.from_scenario("line-noise")
    tracker.step(0.5, [0.0, 2.5, 0.0])
    with pytest.raises(ValueError, match=r"\bt must (increase|be finite|be a finite time)"):
        tracker.step(t_next, [0.01, 2.5, 0.0])
    assert tracker.step(0.51, [0.01, 2.5, 0.0])  # the refused call changed nothing


COMMANDS = {"at rest": (0.0, 0.0), "straight": (1.0, 0.0), "circle": (1.0, 1.0), "tight turns": (2.0, -3.0)}


def _predict_only(filt, u, seconds=60.0, dt=0.01):
    x, P = np.array([[0.0, 0.0, 3.13]]), np.diag([1e-4, 1e-4, 1e-4])[None]
    history = [(x[0], P[0])]
    for _ in range(int(round(seconds / dt))):
        x, P = filt.predict(x, P, np.array([u]), dt)
        history.append((x[0], P[0]))
    return history


@pytest.mark.parametrize("name", ["ukf", "ukf-merwe", "ekf"])
@pytest.mark.parametrize("motion", COMMANDS)
def test_sixty_seconds_of_prediction_keep_P_finite_positive_definite_and_growing(name, motion):
    """6000 predict-only steps with the thesis's Q = 1e-6.

    Uncertainty never shrinks: det P never decreases, and P_{k+1} >= F_k P_k F_k^T in the Loewner sense (the
    prior's P carried by the motion, F_k the Jacobian of the step): exactly for the EKF, and for the UKF up
    to the transform's higher-order terms (Julier's points 2 sigma out see the curvature of cos theta:
    1e-6 |P| on the straight line). P_{k+1} >= P_k itself holds at rest and on a straight line; a turning
    robot rotates its position uncertainty (the position error that a heading error makes swings round
    with the path), so there P_{k+1} - P_k has a negative eigenvalue of 0.7% (circle) to 1.7% (tight
    turns) of |P|, while the transported bound holds."""
    filt, u, dt = FILTERS[name], COMMANDS[motion], 0.01
    history = _predict_only(filt, u)
    assert len(history) == 6001
    for (x, P), (_, P_next) in zip(history, history[1:]):
        assert np.all(np.isfinite(P_next)) and np.all(np.isfinite(x))
        assert np.array_equal(P_next, P_next.T)
        np.linalg.cholesky(P_next)  # positive definite
        tol = 1e-12 * np.abs(P_next).max()
        F = unicycle_jacobian(x, np.array(u), dt, np.zeros(0))
        assert np.linalg.eigvalsh(P_next - F @ P @ F.T).min() >= -(tol if name == "ekf" else 1e-5 * np.abs(P_next).max())
        assert np.linalg.det(P_next) >= np.linalg.det(P) * (1 - 1e-12)
        if motion in ("at rest", "straight"):
            assert np.linalg.eigvalsh(P_next - P).min() >= -tol
    assert np.linalg.eigvalsh(history[-1][1]).min() > np.linalg.eigvalsh(history[0][1]).min()


def test_sixty_seconds_without_measurements_through_the_tracker():
    """An all-NaN measurement means predict only; 60 s of them keep the estimate and the commands finite."""
    tracker = biotrack.Tracker.from_scenario("circle-noise")
    tracker.step(0.0, [0.0, -0.8, 0.0])
    dets = [np.linalg.det(tracker.covariance)]
    for k in range(1, 6001):
        v, w = tracker.step(0.01 * k, [math.nan] * 3)
        P = tracker.covariance
        assert math.isfinite(v) and math.isfinite(w) and np.all(np.isfinite(tracker.estimate))
        assert np.all(np.isfinite(P)) and np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0
        dets.append(np.linalg.det(P))
    assert np.all(np.diff(dets) >= -1e-12 * np.abs(dets[1:]))
