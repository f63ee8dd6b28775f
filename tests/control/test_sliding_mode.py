"""Sliding mode: the sliding variables reach zero in finite time and stay; the boundary layer ends the chattering."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.control import SlidingMode, sliding_mode_law, sliding_variables
from biotrack.robot import tracking_error


def _run(name, switching):
    sc = biotrack.load_scenario(name, {"controller.type": "sliding_mode", "controller.switching": switching, "controller.soft_start_tau": 0.0})
    r = biotrack.simulate(sc)
    e = tracking_error(r.reference, r.true_pose[0])
    s = np.array([sliding_variables(*row, sc.controller.c_Y) for row in e])
    return sc.controller, r, s


def _entry_time(time, s, band):
    """The first time after which |s| stays within the band."""
    outside = np.nonzero(np.abs(s) > band)[0]
    return time[outside[-1] + 1] if outside.size else time[0]


def test_sign_switching_reaches_the_surface_in_finite_time_and_stays_there():
    """s_X obeys ds/dt = -K_X s - eta_X sgn(s): it reaches 0 within ln(1 + K_X |s(0)| / eta_X) / K_X.

    In discrete time it then stays in the quasi-sliding band |s| <= eta dt (the switch is held one step).
    """
    c, r, s = _run("circle-1", "sign")
    dt = r.dt
    bound = math.log(1 + c.K_X * abs(s[0, 0]) / c.eta_X) / c.K_X  # 1.47 s from s_X(0) = 1
    assert abs(s[0, 0]) == pytest.approx(1.0) and abs(s[0, 1]) > 2.0
    assert _entry_time(r.time, s[:, 0], c.eta_X * dt) <= bound + dt
    # s_theta: its switching gain also meets the coupling c_Y w e_X, gone once s_X = 0.
    assert _entry_time(r.time, s[:, 1], 2 * c.eta_theta * dt) <= bound + 1.0
    assert r.metrics().per_run["final_error"][0] < 0.01


def test_the_boundary_layer_removes_the_chattering():
    """With sgn the turn rate flips about its feed-forward at nearly every step (~100 per second at
    dt = 0.01); inside a boundary layer the law is linear and the flips stop (measured: 98/s -> 0/s)."""
    for name in ("line-4", "circle-1"):
        _, sign, s_sign = _run(name, "sign")
        _, sat, s_sat = _run(name, "saturation")
        settled = sign.time[:-1] > 3.0
        chatter = sign.metrics().per_run["chattering"][0]
        assert chatter > 40.0, name
        assert sat.metrics().per_run["chattering"][0] < 0.02 * chatter, name
        dw_sign = np.abs(np.diff(sign.w[0][settled])).max()
        dw_sat = np.abs(np.diff(sat.w[0][settled])).max()
        assert dw_sign > 0.5 and dw_sat < 0.01, name  # sign: jumps of ~2 eta_theta every step
        assert np.abs(s_sat[sat.time > 3.0]).max() < 0.05  # and it still slides, inside the layer


@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3), st.floats(0, 10), st.floats(-10, 10), st.sampled_from([0.0, 0.05]))
def test_commands_are_finite_for_any_finite_input(e, v_d, w_d, layer):
    v, w = sliding_mode_law(e[0], e[1], math.remainder(e[2], 2 * math.pi), v_d, w_d, 1.0, 2.0, 0.3, 0.5, 2.0, layer)
    assert math.isfinite(v) and math.isfinite(w)


def test_the_batch_equals_the_scalar_law(rng):
    err = rng.normal(size=(5, 3))
    v_d, w_d = rng.uniform(0.5, 1.5, 5), rng.normal(size=5)
    for switching, layer in (("sign", 0.0), ("saturation", 0.1)):
        c = SlidingMode(switching=switching, boundary_layer=0.1, soft_start_tau=0.0)
        v, w, _ = c.command(3.0, err, v_d, w_d, c.initial_state(5), 0.01)
        for i in range(5):
            assert (v[i], w[i]) == sliding_mode_law(*err[i], v_d[i], w_d[i], 1.0, 2.0, 0.3, 0.5, 2.0, layer)
