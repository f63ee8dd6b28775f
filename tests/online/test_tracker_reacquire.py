"""A gate that refuses a robot which really went elsewhere lets it back in: after ``reacquire_after``
refusals in a row the filter starts afresh from the measured pose, says so once, and flags it."""

import dataclasses
import math
import warnings

import numpy as np
import pytest

import biotrack
from biotrack import StepStatus
from biotrack.online import ReacquiredWarning
from biotrack.online.tracker import REACQUIRE_AFTER
from biotrack.robot import step as robot_step


def _tracker(path, scenario="line-noise", **kwargs):
    """The scenario's tracker, compiled or on the object path (a UKF subclass has no spec)."""
    sc = biotrack.load_scenario(scenario)
    if path == "compiled":
        tracker = biotrack.Tracker.from_scenario(sc, **kwargs)
    else:
        f = sc.filter.build(sc.noise)
        twin = type("OwnUKF", (type(f),), {})(**{x.name: getattr(f, x.name) for x in dataclasses.fields(f)})
        tracker = biotrack.Tracker(sc.reference, sc.controller.build(), twin, sc.filter.initial_covariance(sc.noise), sc.dt, sc.limits, **kwargs)
    assert tracker.compiled == (path == "compiled")
    return tracker


def _held_in_place(tracker, steps=3000):
    """The issue's case: the robot never moves from (0, 2.5, 0) while the tracker drives it for 30 s."""
    z = [0.0, 2.5, 0.0]
    far, statuses, flags = 0.0, [], []
    for k in range(steps):
        tracker.step(k * 0.01, z)
        statuses.append(tracker.status)
        flags.append(tracker.reacquired)
        far = max(far, math.hypot(tracker.estimate[0] - z[0], tracker.estimate[1] - z[1]))
    return far, statuses, flags


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_a_robot_held_in_place_is_not_locked_out(path):
    tracker = _tracker(path)
    assert tracker.reacquire_after == REACQUIRE_AFTER == 25
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        far, statuses, flags = _held_in_place(tracker)
    assert far < 1.2  # 30 m without the restarts (below)
    assert tracker.reacquisitions == sum(flags) > 50 and not tracker.stopped
    assert all(s == StepStatus.USED for s, f in zip(statuses, flags) if f)
    caught = [w for w in got if w.category is ReacquiredWarning]
    assert len(caught) == 1 and "refused 25 poses in a row" in str(caught[0].message) and "(0, 2.5, 0)" in str(caught[0].message)


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_without_restarts_the_gate_locks_the_robot_out(path):
    """reacquire_after=None: the gate as it was, refusing every pose for ever (what the restarts fix)."""
    far, statuses, flags = _held_in_place(_tracker(path, reacquire_after=None))
    assert far > 20.0 and statuses.count(StepStatus.REJECTED) > 2900 and not any(flags)


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_a_kick_is_caught_at_the_stated_refusal_and_the_warning_comes_once_until_a_reset(path):
    """A robot kicked 0.5 m sideways: 24 poses refused, the 25th starts the filter there (P0), and the
    tracker then follows the robot; a second kick restarts it again without a second warning."""
    sc = biotrack.load_scenario("line-noise")
    tracker = _tracker(path)
    rng = np.random.default_rng(3)
    pose = np.array(sc.start, dtype=float)
    kicks, caught, restarts = (200, 700), [], []
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        for k in range(1000):
            if k in kicks:
                pose = pose + [0.0, 0.5, 0.0]
            z = pose + rng.normal(0.0, 0.01, 3)
            v, w = tracker.step(k * 0.01, z)
            if k in range(kicks[0], kicks[0] + 24):
                assert tracker.status == StepStatus.REJECTED and tracker.refused_in_a_row == k - kicks[0] + 1
            if tracker.reacquired:
                restarts.append(k)
                np.testing.assert_array_equal(tracker.estimate, z)
                np.testing.assert_array_equal(tracker.covariance, sc.filter.initial_covariance(sc.noise))
                assert tracker.status == StepStatus.USED and tracker.refused_in_a_row == 0
            caught.append(math.hypot(*(tracker.estimate[:2] - pose[:2])))
            pose = robot_step(pose, v, w, sc.dt)
    assert restarts == [kicks[0] + 24, kicks[1] + 24] and tracker.reacquisitions == 2
    assert max(caught[kicks[0] + 30 : kicks[1]]) < 0.02 and max(caught[kicks[1] + 30 :]) < 0.02
    assert [w.category for w in got] == [ReacquiredWarning]
    tracker.reset()
    assert (tracker.reacquisitions, tracker.reacquired, tracker.refused_in_a_row) == (0, False, 0)
    with pytest.warns(ReacquiredWarning):  # armed again by the reset
        for k in range(30):
            tracker.step(k * 0.01, [0.0, 2.5 + (0.5 if k else 0.0), 0.0])
    assert tracker.reacquisitions == 1


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_missing_poses_do_not_end_a_run_of_refusals_and_a_taken_one_does(path):
    tracker = _tracker(path, reacquire_after=3)
    tracker.step(0.0, [0.0, 2.5, 0.0])
    far = [5.0, 2.5, 0.0]
    for t, z, refused in [(0.01, far, 1), (0.02, [math.nan] * 3, 1), (0.03, far, 2), (0.04, None, 0), (0.05, far, 1), (0.06, far, 2)]:
        tracker.step(t, tracker.estimate if z is None else z)  # None: where the filter has the robot, taken
        assert tracker.refused_in_a_row == refused and not tracker.reacquired
    with pytest.warns(ReacquiredWarning, match=r"refused 3 poses in a row \(reacquire_after = 3\); at t = 0.07 s"):
        tracker.step(0.07, far)
    assert tracker.reacquired and tracker.reacquisitions == 1
    np.testing.assert_array_equal(tracker.estimate, far)
    tracker.step(0.08, [5.01, 2.5, 0.0])
    assert tracker.status == StepStatus.USED and not tracker.reacquired and tracker.reacquisitions == 1


@pytest.mark.parametrize("path", ["compiled", "objects"])
def test_a_pose_in_part_is_refused_on_and_the_next_whole_one_restarts(path):
    tracker = _tracker(path, reacquire_after=2)
    tracker.step(0.0, [0.0, 2.5, 0.0])
    tracker.step(0.01, [5.0, 2.5, 0.0])
    tracker.step(0.02, [5.0, math.nan, 0.0])  # the second refusal, but no whole pose to start from
    assert tracker.status == StepStatus.REJECTED and tracker.refused_in_a_row == 2 and not tracker.reacquired
    with pytest.warns(ReacquiredWarning, match="refused 3 poses in a row"):
        tracker.step(0.03, [5.0, 2.5, 0.0])
    assert tracker.reacquired and tracker.status == StepStatus.USED
