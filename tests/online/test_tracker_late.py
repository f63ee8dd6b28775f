"""A tracker's late readings (``history``): a reading taken before the last call is fused at the time it was
taken, the filter's part of the calls since run again (``biotrack.online.history``), as ``simulate`` fuses a
late sensor's readings; compiled and through the objects alike."""

import math

import numpy as np
import pytest

import biotrack
from biotrack.online import LateReadingError
from biotrack.sensors import SensorConfig

# the late sensors of tests/sensors/test_sensors.py (their loops compiled there): landmarks 5 steps late, the pose 3
LATE = [("circle-landmarks", {"sensor.delay": 0.05}), ("line-noise", {"sensor.rate": 20.0, "sensor.delay": 0.03})]


def _readings(r):
    return r.readings[0] if r.readings is not None else r.measurement[0]


@pytest.mark.parametrize("name, keys", LATE)
def test_fed_a_late_sensors_readings_as_they_arrive_the_tracker_gives_the_simulated_run(name, keys):
    """At step k the reading taken at k - d arrives: ``update(t[k - d], z[k - d])``, then ``command(t[k])``."""
    sc = biotrack.load_scenario(name, keys)
    d = round(sc.sensor.delay / sc.dt)
    r = biotrack.simulate(sc, runs=[1])
    z = _readings(r)
    for compiled in (True, False):
        tracker = biotrack.Tracker.from_scenario(sc, gate_probability=None, compiled=compiled)
        assert tracker.compiled == compiled and tracker.history == sc.sensor.delay
        u, x, P = [], [], []
        for k in range(r.steps):
            if k >= d:
                tracker.update(r.time[k - d], z[k - d])
            u.append(tracker.command(r.time[k]))
            x.append(tracker.estimate)
            P.append(tracker.covariance)
        u = np.array(u)
        np.testing.assert_allclose(u[:, 0], r.v[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(u[:, 1], r.w[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(x), r.estimate[0, : r.steps], rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(P), r.covariance[0, : r.steps], rtol=0, atol=1e-12)


def test_a_late_reading_is_the_same_reading_on_time_with_the_calls_since_run_again():
    """The odometry given to ``predict`` at every step (so that the commands do not depend on the estimate):
    the readings given late, and out of order, leave the estimate where the same readings on time do."""
    sc = biotrack.load_scenario("circle-landmarks")
    r = biotrack.simulate(sc, runs=[0])
    z = _readings(r)
    on_time = biotrack.Tracker.from_scenario(sc)
    late = biotrack.Tracker.from_scenario(sc, history=0.2)
    rng = np.random.default_rng(5)
    waiting, flushed, fused_late = [], 0, 0  # (step, reading) taken and not yet given to ``late``; the times all were given
    for k in range(300):
        t, u = r.time[k], (float(r.v[0, k - 1]), float(r.w[0, k - 1])) if k else (0.0, 0.0)
        for tracker in (on_time, late):
            tracker.predict(t, u)
        on_time.update(t, z[k])
        waiting.append((k, z[k]))
        if k % 12 == 11:  # the last 12 readings, up to 0.11 s late, in another order
            for i in rng.permutation(len(waiting)):
                taken, reading = waiting[i]
                late.update(r.time[taken], reading)
                fused_late += taken < k and np.isfinite(reading).any()
            waiting.clear()
        for tracker in (on_time, late):
            tracker.command(t)
        if not waiting:
            flushed += 1
            np.testing.assert_allclose(late.estimate, on_time.estimate, rtol=0, atol=1e-12)
            np.testing.assert_allclose(late.covariance, on_time.covariance, rtol=0, atol=1e-12)
    assert flushed == 25 and fused_late >= 10


def test_late_readings_of_two_sensors_compiled_and_through_the_objects():
    """Landmark readings 4 steps late and a GPS fix now and then, up to 8 steps late: the compiled tracker and
    the objects give the same commands, estimates and statuses."""
    sc = biotrack.load_scenario("circle-landmarks")
    r = biotrack.simulate(sc, runs=[2])
    z = _readings(r)
    gps = SensorConfig(type="position", R=[4e-4, 9e-4])
    compiled = biotrack.Tracker.from_scenario(sc, history=0.1)
    objects = biotrack.Tracker.from_scenario(sc, history=0.1, compiled=False)
    assert compiled.compiled and not objects.compiled
    rng = np.random.default_rng(1)
    for k in range(250):
        t = r.time[k]
        calls = [("command", t)]
        if k >= 4:
            calls.insert(0, ("update", r.time[k - 4], z[k - 4], None))
        if k % 7 == 3:
            lag = int(rng.integers(0, 9))
            taken = max(k - lag, 0)
            calls.insert(0, ("update", r.time[taken], r.true_pose[0, taken, :2] + rng.normal(0, 0.02, 2), gps))
        for call in calls:
            got = []
            for tracker in (compiled, objects):
                if call[0] == "command":
                    got.append(tracker.command(call[1]))
                else:
                    got.append(tracker.update(call[1], call[2], sensor=call[3]))
            assert got[0] == pytest.approx(got[1], abs=1e-12) if call[0] == "command" else got[0] == got[1]
            np.testing.assert_allclose(compiled.estimate, objects.estimate, rtol=0, atol=1e-12)
            np.testing.assert_allclose(compiled.covariance, objects.covariance, rtol=0, atol=1e-12)
    assert compiled.compiled


def test_what_a_history_cannot_take_is_refused_naming_it():
    sc = biotrack.load_scenario("circle-landmarks")
    for bad in (-0.1, math.nan, math.inf, "0.1"):
        with pytest.raises(ValueError, match="history must be a finite number >= 0 .s."):
            biotrack.Tracker.from_scenario(sc, history=bad)
    tracker = biotrack.Tracker.from_scenario(sc, history=0.05)
    nothing = np.full((5, 2), np.nan)
    for k in range(20):
        tracker.command(0.01 * k)
    seen = sc.sensor.kind.expected(sc.sensor, np.array([tracker.estimate]))[0]  # every landmark read where it is
    estimate = tracker.estimate
    with pytest.raises(LateReadingError, match=r"t = 0.1 s is 0.09 s before the last call \(0.19 s\).*history = 0.05 s"):
        tracker.update(0.1, seen)
    np.testing.assert_array_equal(tracker.estimate, estimate)  # nothing changed
    assert tracker.update(0.15, nothing) == biotrack.StepStatus.MISSING  # nothing read: nothing to go back for
    assert tracker.update(0.15, seen) & biotrack.StepStatus.USED
    tracker.reset()  # forgets the calls
    tracker.command(0.3)
    with pytest.raises(LateReadingError, match=r"t = 0.29 s is before the filter \(re\)started \(at 0.3 s\)"):
        tracker.update(0.29, seen)  # within the history, but from before the filter started
    with pytest.raises(ValueError, match="t must not go back"):  # the calls other than update take no time before the last
        tracker.command(0.29)
