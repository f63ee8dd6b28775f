"""MPC: the gradient is the cost's, the limits hold, and it tracks a line and a circle."""

import numpy as np
import pytest
from scipy.optimize import check_grad

import biotrack
from biotrack.control import MPC, plan_cost
from biotrack.control.mpc import predicted_reference


def test_the_adjoint_gradient_matches_finite_differences(rng):
    ref = predicted_reference(0.8, -0.4, 0.6, 1.0, 0.7, 0.1, 8)
    args = (ref, np.array([0.3, -0.2]), 1.0, 0.7, 0.1, 1.0, 0.3, 0.02, 0.05)
    for _ in range(5):
        z = rng.normal(size=16)
        err = check_grad(lambda z: plan_cost(z, *args)[0], lambda z: plan_cost(z, *args)[1], z)
        assert err < 1e-5 * max(1.0, np.linalg.norm(plan_cost(z, *args)[1]))


def test_the_predicted_reference_of_a_circle_stays_on_it():
    """Held (v_d, w_d) = (1, 1) from the robot's own pose traces the unit circle about (0, 1)."""
    ref = predicted_reference(0.0, 0.0, 0.0, 1.0, 1.0, 0.1, 30)
    np.testing.assert_allclose(np.hypot(ref[:, 0], ref[:, 1] - 1.0), 1.0, atol=1e-12)


def test_the_limits_hold_while_they_bind():
    sc = biotrack.load_scenario("circle-1", {"controller.type": "mpc", "controller.v_max": 1.3, "controller.v_min": 0.0, "controller.w_max": 1.5, "T": 3.0})
    r = biotrack.simulate(sc)
    assert r.v.max() <= 1.3 and r.v.min() >= 0.0 and np.abs(r.w).max() <= 1.5
    assert np.isclose(r.v.max(), 1.3) and np.isclose(np.abs(r.w).max(), 1.5)  # the limits are reached


@pytest.mark.parametrize("name", ["line-4", "circle-1"])
def test_it_tracks_a_line_and_a_circle(name):
    r = biotrack.simulate(biotrack.load_scenario(name, {"controller.type": "mpc", "T": 6.0}))
    error = np.hypot(*(r.true_pose[0, :, :2] - r.reference[:, :2]).T)
    assert error[0] > 1.0 and error[r.time > 4.0].max() < 0.01


def test_a_batch_equals_its_runs_one_at_a_time():
    sc = biotrack.load_scenario("circle-noise", {"controller.type": "mpc", "T": 0.5})
    batch = biotrack.simulate(sc, runs=3, seed=2)
    for i in range(3):
        single = biotrack.simulate(sc, runs=[i], seed=2)
        assert np.array_equal(batch.v[i], single.v[0]) and np.array_equal(batch.estimate[i], single.estimate[0])


def test_the_plan_is_the_state_and_is_not_modified():
    c = MPC(horizon=5)
    state = c.initial_state(2)
    v, w, new = c.command(0.0, np.array([[1.0, 0.5, 0.2], [0.0, -0.3, 0.0]]), 1.0, 0.0, state, 0.01)
    assert new.shape == (2, 10) and np.all(state == 0.0)
    assert np.array_equal(v, new[:, 0]) and np.array_equal(w, new[:, 1])
