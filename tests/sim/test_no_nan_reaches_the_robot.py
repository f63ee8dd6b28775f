"""No non-finite number reaches a plant or a result: a bad start covariance is repaired, a bad command is never executed."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import biotrack
from biotrack import StepStatus
from biotrack.control import Bioinspired, SlidingMode
from biotrack.control.limits import MAX_SPEED, MAX_TURN_RATE
from biotrack.estimation.health import CovarianceRepairWarning, RobotStoppedWarning
from biotrack.sim import cycle


@pytest.mark.parametrize("P0", [0.0, [1e-4, 0.0, 1e-4], [[1e-4, 1e-4, 0.0], [1e-4, 1e-4, 0.0], [0.0, 0.0, 1e-4]]], ids=["zero", "one zero variance", "rank 2"])
@pytest.mark.parametrize("filter_type", ["ukf", "ekf", "srukf", "particle"])
def test_a_singular_starting_covariance_is_repaired_with_a_warning_naming_it(P0, filter_type):
    sc = biotrack.load_scenario("line-noise", {"T": 1.0, "filter.type": filter_type, "filter.P0": P0})
    with pytest.warns(CovarianceRepairWarning, match=r"filter\.P0 is not positive definite"):
        r = biotrack.simulate(sc, runs=2)
    for name in ("true_pose", "estimate", "covariance", "v", "w"):
        assert np.all(np.isfinite(getattr(r, name))), name
    assert np.all(np.isfinite(list(r.metrics().per_run.values())))


def test_the_compiled_and_object_paths_repair_p0_alike():
    sc = biotrack.load_scenario("line-noise", {"T": 1.0, "filter.P0": 0.0})
    f = sc.filter.build(sc.noise)
    twin = type("OwnUKF", (type(f),), {})(**{x.name: getattr(f, x.name) for x in dataclasses.fields(f)})
    with pytest.warns(CovarianceRepairWarning):
        compiled = biotrack.simulate(sc, runs=2)
    with pytest.warns(CovarianceRepairWarning):
        objects = biotrack.simulate(sc, runs=2, filter=twin)
    np.testing.assert_allclose(compiled.estimate, objects.estimate, rtol=0, atol=1e-12)
    assert np.all(compiled.measurement_status[:, 1] & StepStatus.REPAIRED)


@dataclasses.dataclass(frozen=True)
class Faulty(Bioinspired):
    """The bioinspired law gone wrong between 2.005 and 2.5 s: NaN commands (a user's law with a bug)."""

    def command(self, t, error, v_d, w_d, state, dt):
        v, w, state = super().command(t, error, v_d, w_d, state, dt)
        if 2.005 <= t < 2.5:
            v = np.full_like(v, np.nan)
        return v, w, state


@dataclasses.dataclass(frozen=True)
class Wild(Bioinspired):
    """A law that asks for 1e9 m/s at 1 s."""

    def command(self, t, error, v_d, w_d, state, dt):
        v, w, state = super().command(t, error, v_d, w_d, state, dt)
        return (v * 1e9 if t >= 1.0 else v), w, state


@pytest.mark.parametrize("controller", [Faulty(), Wild()], ids=["nan", "absurd"])
def test_a_bad_command_is_never_executed_the_robot_stops_and_the_warning_says_where(controller):
    sc = biotrack.load_scenario("line-noise", {"T": 4.0})
    with pytest.warns(RobotStoppedWarning, match=rf"controller {type(controller).__name__} .* run 0 at step (201|100) "):
        r = biotrack.simulate(sc, runs=2, controller=controller)
    assert np.all(np.isfinite(r.true_pose)) and np.all(np.isfinite(r.v)) and np.all(np.isfinite(r.estimate))
    k = 201 if isinstance(controller, Faulty) else 100
    assert np.all(r.v[:, k:] == 0) and np.all(r.w[:, k:] == 0)  # at rest from the bad step on
    assert np.all(r.measurement_status[:, k + 1 :] & StepStatus.STOPPED) and not np.any(r.measurement_status[:, : k + 1] & StepStatus.STOPPED)
    np.testing.assert_allclose(r.true_pose[:, -1, :2], r.true_pose[:, k + 1, :2], atol=0.05)  # only the process noise moves it
    assert np.all(np.isfinite(list(r.metrics().per_run.values())))


def test_the_compiled_loop_stops_the_robot_too():
    """Huge gains make the built-in law's command absurd at step 1: the compiled loop stops the robot as the objects do."""
    sc = biotrack.load_scenario("line-4", {"T": 1.0})
    ctrl = SlidingMode(K_X=1e8)  # beyond what a scenario file may give (biotrack.scenario.bounds): an object of one's own
    with pytest.warns(RobotStoppedWarning, match="controller SlidingMode"):
        compiled = biotrack.simulate(sc, controller=ctrl)
    twin = type("OwnSlidingMode", (type(ctrl),), {})(**{x.name: getattr(ctrl, x.name) for x in dataclasses.fields(ctrl)})
    with pytest.warns(RobotStoppedWarning):
        objects = biotrack.simulate(sc, controller=twin)
    assert abs(compiled.v[0, 0]) < 10 and np.all(compiled.v[:, 1:] == 0) and np.all(compiled.measurement_status[:, 2:] & StepStatus.STOPPED)
    assert np.array_equal(compiled.true_pose, objects.true_pose) and np.array_equal(compiled.measurement_status, objects.measurement_status)
    assert cycle.compiled_path(ctrl, sc.filter.build(sc.noise), sc.plant)


def test_the_tracker_never_commands_an_absurd_speed():
    tracker = biotrack.Tracker(biotrack.load_scenario("line-4").reference, Wild(), dt=0.01)
    commands = [tracker.step(0.01 * k, (0.0, 0.0, 0.0)) for k in range(150)]
    assert all(abs(v) <= 1e3 for v, _ in commands) and tracker.stopped


@dataclasses.dataclass(frozen=True)
class Diverging(Bioinspired):
    """A law whose state (its neuron's v_s) goes non-finite from 1 to 1.9 s while its command stays finite."""

    def command(self, t, error, v_d, w_d, state, dt):
        v, w, state = super().command(t, error, v_d, w_d, state, dt)
        return v, w, (np.full_like(state, np.nan) if 1.0 <= t < 1.9 else state)


def test_a_law_whose_state_goes_non_finite_stops_the_robot_in_every_driver():
    """One stop rule (``cycle.executable``) for the loop over runs and the Tracker: a finite command from a law
    whose state is not finite is never executed (its next command would be computed from that state)."""
    sc = biotrack.load_scenario("line-noise", {"T": 2.0})
    with pytest.warns(RobotStoppedWarning, match=r"controller Diverging .* or its state went non-finite, in 2 run\(s\): run 0 at step 100 "):
        r = biotrack.simulate(sc, runs=2, controller=Diverging())
    assert np.all(r.v[:, 100:] == 0) and np.all(r.v[:, 1:100] != 0) and np.all(np.isfinite(r.v_s))
    tracker = biotrack.Tracker(sc.reference, Diverging(), dt=0.01)
    commands = [tracker.step(0.01 * k, tuple(sc.reference.sample(np.array([0.01 * k])).pose[0])) for k in range(100)]
    assert all(c != (0.0, 0.0) for c in commands[1:]) and not tracker.stopped
    assert tracker.step(1.0, tuple(sc.reference.sample(np.array([1.0])).pose[0])) == (0.0, 0.0) and tracker.stopped


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True))
@settings(max_examples=200, deadline=None)
def test_the_stop_rule_compiled_and_at_the_object_level_agree(v, w, law_state):
    expected = abs(v) <= MAX_SPEED and abs(w) <= MAX_TURN_RATE and math.isfinite(law_state)
    assert bool(cycle.executable(v, w, law_state)) is expected
    assert cycle.executable_runs(np.array([v]), np.array([w]), np.array([[law_state, 0.0]]))[0] == expected
