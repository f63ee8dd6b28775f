"""Commands: finite for any finite input, held to the optional limits, and a stop on a broken estimate."""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.control import CommandLimits, limit_command
from biotrack.estimation import UnscentedKalmanFilter, unicycle_pose_model
from biotrack.scenario import ControllerConfig

any_finite = st.floats(allow_nan=False, allow_infinity=False)
huge = st.floats(1e300, 1.7e308)
error_value = st.one_of(any_finite, huge, huge.map(lambda e: -e))
LAWS = ["backstepping", "bioinspired", "sliding_mode", "feedback_linearization", "mpc"]


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=40)
@example(errors=[(1.7e308, -1.7e308, 1e308)], v_d=100.0, w_d=-100.0, t=5.0, dt=0.01, state_value=0.0, switching="sign")
@given(
    errors=st.lists(st.tuples(error_value, error_value, error_value), min_size=1, max_size=4),
    v_d=st.floats(-100, 100),
    w_d=st.floats(-100, 100),
    t=st.floats(0, 1e6),
    dt=st.floats(1e-4, 1.0),
    state_value=any_finite,
    switching=st.sampled_from(["sign", "saturation"]),
)
def test_commands_are_finite_for_any_finite_input_even_huge_errors(law, errors, v_d, w_d, t, dt, state_value, switching):
    controller = ControllerConfig(type=law, switching=switching).build()
    error = np.array(errors)
    runs = len(error)
    state = controller.initial_state(runs)
    if law == "bioinspired":
        state = np.full_like(state, state_value)  # even a shunting state far outside [-D, B]
    for _ in range(3):  # and the states it returns
        v, w, state = controller.command(t, error, v_d, w_d, state, dt)
        assert v.shape == w.shape == (runs,)
        assert np.all(np.isfinite(v)) and np.all(np.isfinite(w)) and np.all(np.isfinite(state))
    assert np.array_equal(error, np.array(errors))  # the input is not modified


def test_limit_command_against_hand_computed_values():
    inf = math.inf
    assert limit_command(5.0, 0.0, 2.0, inf, 0.01) == 2.0  # speed bound
    assert limit_command(-5.0, 0.0, 2.0, inf, 0.01) == -2.0
    assert limit_command(5.0, 0.0, inf, 10.0, 0.01) == pytest.approx(0.1)  # rate from rest
    assert limit_command(0.5, 1.0, inf, 10.0, 0.01) == pytest.approx(0.9)
    assert limit_command(1.05, 1.0, inf, 10.0, 0.01) == 1.05  # inside both: unchanged
    assert limit_command(3.0, 1.95, 2.0, 10.0, 0.01) == 2.0  # both: the rate allows 2.05, the bound 2
    assert limit_command(0.3, 0.2, inf, inf, 0.01) == 0.3


LIMITS = {"limits.v_max": 1.2, "limits.w_max": 1.5, "limits.dv_max": 2.0, "limits.dw_max": 8.0}


@pytest.mark.parametrize("name", ["line-4", "circle-1", "line-noise"])
@pytest.mark.parametrize("law", ["backstepping", "bioinspired"])
def test_simulated_commands_keep_the_limits_from_rest(name, law):
    sc = biotrack.load_scenario(name, {"controller.type": law, "T": 5.0})
    free = biotrack.simulate(sc, runs=2)
    limited = biotrack.simulate(sc.with_overrides(LIMITS), runs=2)
    dt = sc.dt
    v0 = np.concatenate([np.zeros((2, 1)), limited.v], axis=1)  # at rest before the first command
    w0 = np.concatenate([np.zeros((2, 1)), limited.w], axis=1)
    slack = 1e-12
    assert np.all(np.abs(limited.v) <= 1.2 + slack) and np.all(np.abs(limited.w) <= 1.5 + slack)
    assert np.all(np.abs(np.diff(v0, axis=1)) <= 2.0 * dt + slack)
    assert np.all(np.abs(np.diff(w0, axis=1)) <= 8.0 * dt + slack)
    m = limited.metrics().per_run
    assert np.all(m["peak_accel"] <= 2.0 + 1e-9) and np.all(m["peak_angular_accel"] <= 8.0 + 1e-9)
    # the limits did something here: the free commands break at least one of them
    fm = free.metrics().per_run
    assert np.any(fm["peak_accel"] > 2.0) or np.any(np.abs(free.w) > 1.5) or np.any(fm["peak_angular_accel"] > 8.0)
    if not np.any(sc.noise.Q_matrix):  # the robot moved by the limited commands
        p = limited.true_pose
        np.testing.assert_allclose(p[:, 1:, 0], p[:, :-1, 0] + limited.v * dt * np.cos(p[:, :-1, 2]), atol=1e-12)


def test_limits_are_off_by_default_and_round_trip(tmp_path):
    sc = biotrack.load_scenario("line-4")
    assert not sc.limits.active and "limits" not in sc.to_dict()
    a, b = biotrack.simulate(sc), biotrack.simulate(sc.with_overrides({"limits.v_max": 1e9}))
    assert np.array_equal(a.v, b.v)
    on = sc.with_overrides({"limits.v_max": 1.0, "limits.dw_max": 3.0})
    assert on.to_dict()["limits"] == {"v_max": 1.0, "dw_max": 3.0}
    on.save(tmp_path / "on.toml")
    back = biotrack.load_scenario(tmp_path / "on.toml")
    assert back == on and back.limits == CommandLimits(v_max=1.0, dw_max=3.0)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("limits.v_max", 0.0, r"limits\.v_max must be a finite number > 0"),
        ("limits.w_max", -1.0, r"limits\.w_max must be a finite number > 0"),
        ("limits.dv_max", "fast", r"limits\.dv_max must be a number"),
        ("limits.dw_max", float("nan"), r"limits\.dw_max must be finite"),
        ("limits.vmax", 1.0, r"limits\.vmax is not a known key"),
    ],
)
def test_bad_limits_are_refused(key, value, message):
    with pytest.raises(ValueError, match=message):
        biotrack.load_scenario("line-4", {key: value})


def test_the_tracker_applies_the_same_limits_as_the_simulator():
    sc = biotrack.load_scenario("circle-noise", {"controller.type": "backstepping", "T": 2.0, **LIMITS})
    r = biotrack.simulate(sc)
    tracker = biotrack.Tracker.from_scenario(sc)
    assert tracker.limits == sc.limits
    for k in range(sc.steps):
        v, w = tracker.step(r.time[k], r.measurement[0, k])
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=1e-9, atol=1e-12)
    assert r.v[0, 0] == pytest.approx(2.0 * sc.dt)  # rate-limited from rest


def _model_that_breaks_beyond(x_max):
    """The unicycle, except that the model gives NaN once x passes x_max (a user's model gone wrong)."""

    def f(x, u, dt, params):
        out = x.copy()
        out[0] += u[0] * dt * math.cos(x[2])
        out[1] += u[0] * dt * math.sin(x[2])
        out[2] += u[1] * dt
        if x[0] > x_max:
            out[:] = np.nan
        return out

    return dataclasses.replace(unicycle_pose_model(), f=f)


def test_a_non_finite_estimate_makes_the_tracker_stop_and_say_so():
    sc = biotrack.load_scenario("line-noise", {"T": 3.0})
    r = biotrack.simulate(sc)
    filt = UnscentedKalmanFilter(model=_model_that_breaks_beyond(1.0), Q=1e-6, R=1e-4)
    tracker = biotrack.Tracker(sc.reference, sc.controller.build(), filt, P0=sc.noise.R_matrix, dt=sc.dt)
    stops = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the filter warns as it repairs the NaN covariance
        for k in range(sc.steps):
            v, w = tracker.step(r.time[k], r.measurement[0, k])
            assert math.isfinite(v) and math.isfinite(w)
            if tracker.stopped:
                assert (v, w) == (0.0, 0.0) and tracker.estimate is None
                stops.append(k)
            else:
                assert np.all(np.isfinite(tracker.estimate))
    before = int(np.argmax(r.estimate[0, :, 0] > 1.0))
    assert stops and stops[0] >= before  # it drove normally until the model broke
    # after each stop it restarted from the next measurement (and stopped again at the next predict)
    assert not all(b == a + 1 for a, b in zip(stops, stops[1:])) or len(stops) < sc.steps - before
