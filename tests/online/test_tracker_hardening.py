"""The online Tracker over real time: process noise for the time that passed, a wild reading refused, threads."""

import dataclasses
import math
import threading

import numpy as np
import pytest

import biotrack
from biotrack import StepStatus


def _trackers(name="circle-noise"):
    """The compiled tracker and its twin on the object path (a UKF subclass has no spec)."""
    sc = biotrack.load_scenario(name)
    compiled = biotrack.Tracker.from_scenario(sc)
    f = sc.filter.build(sc.noise)
    twin = type("OwnUKF", (type(f),), {})(**{x.name: getattr(f, x.name) for x in dataclasses.fields(f)})
    objects = biotrack.Tracker(sc.reference, sc.controller.build(), twin, sc.filter.initial_covariance(sc.noise), sc.dt, sc.limits)
    assert compiled.compiled and not objects.compiled
    return sc, compiled, objects


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_the_process_noise_grows_with_the_time_that_passed(path):
    """Predicting over 1000 s adds the process noise of 1e5 nominal steps: P grows as Q (t / dt), not by one Q."""
    sc, compiled, objects = _trackers()
    tracker = compiled if path == "compiled" else objects
    r = biotrack.simulate(sc, seed=1)
    for k in range(50):
        tracker.step(r.time[k], r.measurement[0, k])
    before = tracker.covariance[0, 0]
    tracker.step(r.time[49] + 1000.0, np.full(3, np.nan))  # an outage: predict only
    grown = tracker.covariance[0, 0]
    assert grown > 0.5 * 1e-6 * 1000.0 / sc.dt and grown > 1e4 * before


def test_both_paths_scale_the_process_noise_alike():
    sc, compiled, objects = _trackers()
    r = biotrack.simulate(sc, seed=2)
    times = r.time[:60] * np.linspace(1.0, 1.7, 60)  # uneven steps
    for k in range(60):
        a, b = compiled.step(times[k], r.measurement[0, k]), objects.step(times[k], r.measurement[0, k])
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(compiled.covariance, objects.covariance, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_a_wild_reading_is_refused_and_the_estimate_recovers(path):
    sc, compiled, objects = _trackers()
    tracker = compiled if path == "compiled" else objects
    r = biotrack.simulate(sc, seed=3)
    for k in range(300):
        z = np.array([1e308, 1e308, 0.0]) if k == 100 else r.measurement[0, k]
        v, w = tracker.step(r.time[k], z)
        assert np.isfinite(v) and np.isfinite(w) and abs(w) < 50.0
        if k == 100:
            assert tracker.status & StepStatus.REJECTED
    np.testing.assert_allclose(tracker.estimate[:2], r.true_pose[0, 299, :2], atol=0.02)


def test_a_gate_of_ones_own_is_kept():
    sc = biotrack.load_scenario("line-noise", {"filter.gate_probability": 0.99})
    assert biotrack.Tracker.from_scenario(sc).filter.gate_probability == 0.99
    assert biotrack.Tracker.from_scenario("line-noise").filter.gate_probability == biotrack.online.tracker.PLAUSIBLE


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_threads_sharing_a_tracker_take_turns(path):
    sc, compiled, objects = _trackers()
    tracker = compiled if path == "compiled" else objects
    errors, clock, lock = [], [0.0], threading.Lock()

    def drive():
        try:
            for _ in range(200):
                with lock:  # the times must increase across the threads
                    clock[0] += sc.dt
                    t = clock[0]
                tracker.step(t, (1.5, 0.0, 1.5707963))
        except ValueError as exc:  # a time that arrived after a later one: refused cleanly
            if "t must increase" not in str(exc):
                errors.append(exc)
        except Exception as exc:  # anything else is a race
            errors.append(exc)

    threads = [threading.Thread(target=drive) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors and np.all(np.isfinite(tracker.estimate))


def _parts():
    sc = biotrack.load_scenario("line-noise")
    return {"reference": sc.reference, "controller": sc.controller.build(), "filter": sc.filter.build(sc.noise), "dt": sc.dt}


@pytest.mark.parametrize(
    ("given", "error", "message"),
    [
        ({"controller": None}, TypeError, r"^controller must be a controller \(state_size, initial_state and command"),
        ({"controller": "bioinspired"}, TypeError, r"^controller must be a controller"),
        ({"reference": None}, TypeError, r"^reference must be a biotrack Reference .*got None"),
        ({"reference": "line"}, TypeError, r"^reference must be a biotrack Reference .*got 'line'; Tracker.from_scenario"),
        ({"limits": "x"}, TypeError, r"^limits must be a CommandLimits .* or None \(no limits\), got 'x'"),
        ({"limits": {"v_max": 1.0}}, TypeError, r"^limits must be a CommandLimits"),
        ({"filter": "ukf"}, TypeError, r"^filter must be a biotrack filter .* or None"),
        ({"gate_probability": math.nan}, ValueError, r"^gate_probability must be a probability in \(0, 1\), or None for no gate, got nan"),
        ({"gate_probability": math.inf}, ValueError, r"^gate_probability must be a probability"),
        ({"gate_probability": 1.0}, ValueError, r"^gate_probability must be a probability"),
        ({"gate_probability": 0}, ValueError, r"^gate_probability must be a probability"),
        ({"gate_probability": True}, ValueError, r"^gate_probability must be a probability"),
        ({"gate_probability": "0.9"}, ValueError, r"^gate_probability must be a probability"),
        ({"gate_probability": math.nan, "filter": None}, ValueError, r"^gate_probability"),  # no filter to take it: still refused
        ({"seed": -1}, ValueError, r"^seed must be an integer >= 0 .*got -1"),
        ({"seed": 1.5}, ValueError, r"^seed must be an integer >= 0"),
        ({"seed": None}, ValueError, r"^seed must be an integer >= 0"),
        ({"reacquire_after": 0}, ValueError, r"^reacquire_after must be an integer >= 1 .*or None for never, got 0"),
        ({"reacquire_after": 2.5}, ValueError, r"^reacquire_after must be an integer >= 1"),
        ({"reacquire_after": math.nan}, ValueError, r"^reacquire_after must be an integer >= 1"),
        ({"reacquire_after": True}, ValueError, r"^reacquire_after must be an integer >= 1"),
    ],
)
def test_arguments_are_refused_where_they_enter_naming_the_argument_and_the_rule(given, error, message):
    with pytest.raises(error, match=message):
        biotrack.Tracker(**{**_parts(), **given})


def test_from_scenario_refuses_the_same_numbers():
    with pytest.raises(ValueError, match="^gate_probability must be a probability"):
        biotrack.Tracker.from_scenario("line-noise", gate_probability=math.nan)
    with pytest.raises(ValueError, match="^reacquire_after must be an integer >= 1"):
        biotrack.Tracker.from_scenario("line-noise", reacquire_after=-1)


def test_numbers_of_numpy_types_and_none_are_taken():
    tracker = biotrack.Tracker(**_parts(), gate_probability=np.float64(0.999), reacquire_after=np.int64(5), limits=None)
    assert tracker.filter.gate_probability == 0.999 and tracker.reacquire_after == 5 and type(tracker.reacquire_after) is int
    assert biotrack.Tracker(**_parts(), gate_probability=None, reacquire_after=None).reacquire_after is None
