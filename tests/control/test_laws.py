"""Controllers: the shunting neuron's bounds, the speed jump of backstepping, the Lyapunov function."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.control import Backstepping, Bioinspired, backstepping_law, bioinspired_law, shunting_step

finite = st.floats(-1e9, 1e9, allow_nan=False)


@given(
    errors=st.lists(finite, min_size=1, max_size=200),
    A=st.floats(0.01, 100),
    B=st.floats(0.01, 100),
    D=st.floats(0.01, 100),
    dt=st.floats(1e-4, 1.0),
)
def test_the_shunting_state_stays_in_minus_D_to_B(errors, A, B, D, dt):
    v_s = 0.0
    for e in errors:
        v_s = shunting_step(v_s, e, A, B, D, dt)
        assert -D <= v_s <= B


def test_shunting_step_is_the_euler_step_of_3_7():
    v_s, e, A, B, D, dt = 0.4, 0.7, 4.0, 3.0, 2.0, 0.01
    assert shunting_step(v_s, e, A, B, D, dt) == v_s + dt * (-A * v_s + (B - v_s) * e)
    assert shunting_step(v_s, -e, A, B, D, dt) == v_s + dt * (-A * v_s - (D + v_s) * e)


@given(st.lists(finite, min_size=5, max_size=5), st.floats(-10, 10), st.floats(-10, 10))
def test_commands_are_finite_for_any_finite_input(e, v_d, w_d):
    e_X, e_Y, e_th, v_s, _ = e
    assert all(map(math.isfinite, backstepping_law(e_X, e_Y, e_th, v_d, w_d, 1.0, 2.0, 4.0)))
    assert all(map(math.isfinite, bioinspired_law(e_X, e_Y, math.remainder(e_th, 2 * math.pi), v_d, w_d, 0.0, 2.0, 4.0, 4.0, 3.0, 2.0, 0.01)))


def test_backstepping_jumps_to_C1_eX_at_the_first_step_on_circle_1_and_bioinspired_does_not():
    back = biotrack.simulate(biotrack.load_scenario("circle-1", {"controller.type": "backstepping"}))
    bio = biotrack.simulate("circle-1")
    assert abs(back.v[0, 0] - 1.0) <= 1e-9  # C1 e_X(0) = 1 * 1
    assert abs(bio.v[0, 0]) < 0.05
    assert bio.metrics().per_run["peak_accel"][0] < 0.1 * back.metrics().per_run["peak_accel"][0]


def test_batch_commands_equal_the_scalar_laws(rng):
    err = rng.normal(size=(6, 3))
    v_d, w_d = rng.uniform(0.5, 1.5, 6), rng.normal(size=6)
    bs = Backstepping(C1=1.5, C2=2.0, C3=4.0, soft_start_tau=0.0)  # the law alone
    v, w, _ = bs.command(5.0, err, v_d, w_d, bs.initial_state(6), 0.01)
    for i in range(6):
        assert (v[i], w[i]) == backstepping_law(*err[i], v_d[i], w_d[i], 1.5, 2.0, 4.0)
    bio = Bioinspired(C2=2.0, C3=4.0, soft_start_tau=0.0)
    state = np.full((6, 1), 0.3)
    v, w, new = bio.command(5.0, err, v_d, w_d, state, 0.01)
    assert np.all(state == 0.3)  # inputs are not modified
    for i in range(6):
        assert (v[i], w[i], new[i, 0]) == bioinspired_law(*err[i], v_d[i], w_d[i], 0.3, 2.0, 4.0, 4.0, 3.0, 2.0, 0.01)


def test_soft_start_ramps_the_feed_forward():
    bs = Backstepping(soft_start_tau=0.5)
    zero = np.zeros((1, 3))
    v0, _, _ = bs.command(0.0, zero, 1.0, 0.0, bs.initial_state(1), 0.01)
    v1, _, _ = bs.command(0.5, zero, 1.0, 0.0, bs.initial_state(1), 0.01)
    assert v0[0] == 0.0 and v1[0] == 1.0 - math.exp(-1.0)


def test_lyapunov_function_does_not_grow_along_a_noise_free_run():
    """V = (e_X^2 + e_Y^2)/2 + (1 - cos e_theta)/C2 + v_s^2/(2B) (3.15) with B = D, after the soft start."""
    sc = biotrack.load_scenario("circle-1", {"controller.B": 2.0, "controller.D": 2.0})
    r = biotrack.simulate(sc)
    from biotrack.robot import tracking_error

    e = tracking_error(r.reference[:-1], r.true_pose[0, :-1])
    V = 0.5 * (e[:, 0] ** 2 + e[:, 1] ** 2) + (1 - np.cos(e[:, 2])) / sc.controller.C2 + r.v_s[0] ** 2 / (2 * sc.controller.B)
    settled = r.time[:-1] > 3.0  # soft start over (5 tau)
    assert V[settled][-1] < V[settled][0] and V[-1] < 1e-3
    assert np.all(np.diff(V[settled]) <= 1e-9)
