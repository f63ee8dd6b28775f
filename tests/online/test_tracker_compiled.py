"""The compiled control cycle (``online.step``) against the component objects and ``simulate``.

``Tracker`` runs one compiled call per step for the built-in components; the same tracker built
with a controller the compiled cycle does not know (a subclass) goes through the objects, the path
every other component takes. The two must agree to the bit: commands, estimates, covariances,
status, stops, warnings and errors.
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import biotrack
from biotrack.estimation import BadCovarianceError, CovarianceRepairWarning, StepStatus
from biotrack.references import Circle, Ellipse, FigureEight, FunctionReference, Line, derivatives_at, reference_at

NAN = math.nan
LIMITS = {"limits.v_max": 1.2, "limits.w_max": 1.5, "limits.dv_max": 2.0, "limits.dw_max": 8.0}
FILTERS = ["ukf", "ekf", "none"]
CONTROLLERS = ["bioinspired", "backstepping", "sliding_mode", "feedback_linearization"]


def _objects_twin(tracker):
    """The same tracker stepping through the component objects (its controller's type unknown to ``online``)."""
    ctrl = tracker.controller
    twin_type = type("Twin" + type(ctrl).__name__, (type(ctrl),), {})
    twin = twin_type(**{f.name: getattr(ctrl, f.name) for f in dataclasses.fields(ctrl)})
    other = biotrack.Tracker(tracker.reference, twin, tracker.filter, tracker.covariance, tracker.dt, tracker.limits, tracker.seed, None,
                             tracker.reacquire_after)
    assert tracker.compiled and not other.compiled
    return other


def _wild_tracker(sc):
    """A tracker whose law has a gain of 1e9 (beyond what a scenario file may give: an object of one's own)."""
    from biotrack.control import SlidingMode

    return biotrack.Tracker(sc.reference, SlidingMode(K_X=1e9), sc.filter.build(sc.noise), sc.filter.initial_covariance(sc.noise), sc.dt)


def _state(tracker):
    return tracker.estimate, tracker.covariance, tracker.status, tracker.stopped, tracker.refused_in_a_row, tracker.reacquired, tracker.reacquisitions


def _assert_same_state(a, b):
    (xa, Pa, sa, stop_a, *gate_a), (xb, Pb, sb, stop_b, *gate_b) = _state(a), _state(b)
    assert (xa is None) == (xb is None) and sa == sb and stop_a == stop_b and gate_a == gate_b
    if xa is not None:
        np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(Pa, Pb)


def _step_both(compiled, objects, t, z):
    with warnings.catch_warnings(record=True) as got_compiled:
        warnings.simplefilter("always")
        u = compiled.step(t, z)
    with warnings.catch_warnings(record=True) as got_objects:
        warnings.simplefilter("always")
        u_objects = objects.step(t, z)
    assert type(u[0]) is float and type(u[1]) is float
    assert u == u_objects
    assert [(w.category, str(w.message)) for w in got_compiled] == [(w.category, str(w.message)) for w in got_objects]
    _assert_same_state(compiled, objects)
    for w in got_compiled:  # seen by the caller too
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return u


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("filt", FILTERS)
@pytest.mark.parametrize("limited", [False, True], ids=["free", "limited"])
def test_the_compiled_cycle_gives_the_simulated_commands_and_the_objects_bits(filt, controller, limited):
    sc = biotrack.load_scenario("circle-noise", {"T": 1.5, "filter.type": filt, "controller.type": controller, **(LIMITS if limited else {})})
    r = biotrack.simulate(sc, seed=4)
    tracker = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(tracker)
    for k in range(sc.steps):
        v, w = _step_both(tracker, objects, r.time[k], r.measurement[0, k])
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tracker.estimate, r.estimate[0, k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tracker.covariance, r.covariance[0, k], rtol=1e-9, atol=1e-18)
        assert tracker.status == r.measurement_status[0, k]
    if limited:
        assert np.abs(r.v).max() <= 1.2 and r.v[0, 0] == pytest.approx(2.0 * sc.dt)


@pytest.mark.parametrize("filt", FILTERS)
def test_dropouts_outliers_and_the_gate_as_simulated(filt):
    overrides = {"T": 2.0, "filter.type": filt, "faults.dropout_probability": 0.2, "faults.dropout_windows": [[0.5, 0.7]],
                 "faults.outlier_probability": 0.05, "faults.outlier_size": 0.3}
    if filt != "none":
        overrides["filter.gate_probability"] = 0.999
    sc = biotrack.load_scenario("line-noise", overrides)
    r = biotrack.simulate(sc, seed=1)
    tracker = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(tracker)
    for k in range(sc.steps):
        v, w = _step_both(tracker, objects, r.time[k], r.measurement[0, k])
        assert tracker.status == r.measurement_status[0, k]
        np.testing.assert_allclose([v, w], [r.v[0, k], r.w[0, k]], rtol=0, atol=1e-12)
    seen = set(r.measurement_status[0].tolist())
    assert StepStatus.MISSING in seen and (filt == "none" or StepStatus.REJECTED in seen)


@pytest.mark.parametrize("filt", ["ukf", "ekf"])
def test_a_robot_the_gate_locks_out_is_reacquired_alike_on_both_paths(filt):
    """A robot held in place while the tracker drives it, kicked 0.5 m, with some poses missing or in
    part: the restarts after ``reacquire_after`` refusals, their warning (once), flags and counts are
    the objects' to the bit."""
    sc = biotrack.load_scenario("line-noise", {"filter.type": filt, **LIMITS})
    tracker = biotrack.Tracker.from_scenario(sc, reacquire_after=4)
    objects = _objects_twin(tracker)
    assert objects.reacquire_after == 4
    rng = np.random.default_rng(7)
    pose, reacquired, seen = np.array([0.0, 2.5, 0.0]), [], set()
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        for k in range(300):
            if k == 150:
                pose = pose + [0.5, 0.0, 0.0]
            z = pose + rng.normal(0.0, 0.01, 3)
            if k % 9 == 4:
                z[:] = NAN  # missing: the run of refusals goes on
            elif k % 13 == 6:
                z[1] = NAN  # in part
            _step_both(tracker, objects, 0.01 * k, z)
            reacquired.append(tracker.reacquired)
            seen.add(tracker.status)
            if tracker.reacquired:
                assert tracker.status == StepStatus.USED and tracker.refused_in_a_row == 0
                np.testing.assert_array_equal(tracker.estimate, z)
                np.testing.assert_array_equal(tracker.covariance, sc.filter.initial_covariance(sc.noise))
    assert sum(reacquired) == tracker.reacquisitions > 5 and StepStatus.REJECTED in seen
    assert [w.category for w in got] == [biotrack.online.ReacquiredWarning]  # once: at the first restart (_step_both passes the compiled one on)


@pytest.mark.parametrize("container", [np.array, list, tuple], ids=["array", "list", "tuple"])
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("filt", FILTERS)
def test_poses_with_some_components_missing_use_the_others(filt, controller, container, rng):
    """NaN and infinite components, alone or together, from the first step on; equal to the objects' bits
    (a pose given as a list or tuple goes into the compiled cycle as three floats)."""
    sc = biotrack.load_scenario("line-noise", {"T": 1.0, "filter.type": filt, "controller.type": controller, **LIMITS})
    r = biotrack.simulate(sc, seed=2)
    tracker = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(tracker)
    statuses = set()
    for k in range(sc.steps):
        z = r.measurement[0, k].copy()
        gaps = rng.random(3) < 0.15
        z[gaps] = rng.choice([NAN, math.inf, -math.inf], size=gaps.sum())
        _step_both(tracker, objects, r.time[k], container(z.tolist()))
        statuses.add(tracker.status)
    assert {StepStatus.PARTIAL, StepStatus.USED} <= statuses
    assert tracker.estimate is not None and np.all(np.isfinite(tracker.estimate))


def test_until_the_first_whole_pose_the_tracker_waits_at_rest():
    tracker = biotrack.Tracker.from_scenario("line-noise")
    assert tracker.status is None and tracker.estimate is None and not tracker.stopped
    np.testing.assert_array_equal(tracker.covariance, 1e-4 * np.eye(3))
    assert tracker.step(0.0, [NAN, 2.5, 0.0]) == (0.0, 0.0) and tracker.status == StepStatus.MISSING
    assert tracker.estimate is None
    assert tracker.step(0.01, [0.0, 2.5, 0.1]) != (0.0, 0.0) and tracker.status == StepStatus.USED
    np.testing.assert_array_equal(tracker.estimate, [0.0, 2.5, 0.1])
    tracker.reset()
    assert tracker.status is None and tracker.estimate is None
    tracker.step(0.0, [0.0, 2.5, 0.0])  # after a reset time starts again


@pytest.mark.parametrize("filt", ["ukf", "ekf"])
def test_a_pose_1e308_off_is_refused_and_an_absurd_command_stops_the_robot(filt):
    """A pose 1.7e308 m off the estimate would make the correction overflow: it is refused (REJECTED, an
    innovation whose NIS is not finite never passes), the robot goes on; an absurd command (a law with a
    gain of 1e9) is never sent: a stop, then the filter starts from the next pose."""
    sc = biotrack.load_scenario("line-noise", {"filter.type": filt, **LIMITS})
    tracker = biotrack.Tracker.from_scenario(sc, gate_probability=None)
    objects = _objects_twin(tracker)
    poses = [(0.0, 2.5, 0.0), (1.7e308, 2.5, 0.0), (-1.7e308, 2.5, 0.0), (0.03, 2.5, 0.0), (0.04, 2.5, 0.01), (NAN, NAN, NAN), (0.06, 2.5, 0.0)]
    commands = [_step_both(tracker, objects, 0.01 * k, np.array(z)) for k, z in enumerate(poses)]
    assert all(u != (0.0, 0.0) for u in commands[1:]) and not tracker.stopped and np.all(np.isfinite(tracker.estimate))
    tracker = _wild_tracker(biotrack.load_scenario("line-noise", {"filter.type": filt}))
    objects = _objects_twin(tracker)
    assert _step_both(tracker, objects, 0.0, np.array([-1.0, 2.5, 0.0])) == (0.0, 0.0) and tracker.stopped and tracker.estimate is None
    assert _step_both(tracker, objects, 0.01, np.array([-1.0, 2.5, 0.0])) == (0.0, 0.0) and tracker.stopped


@pytest.mark.parametrize("mode", ["repair", "raise"])
def test_a_covariance_without_a_cholesky_factor_is_repaired_with_a_warning_or_refused(mode):
    """P0 = 0 has no Cholesky factor: the first predict repairs it (and warns), or raises and changes nothing."""
    sc = biotrack.load_scenario("circle-noise", {"filter.on_bad_covariance": mode})
    tracker = biotrack.Tracker(sc.reference, sc.controller.build(), sc.filter.build(sc.noise), P0=np.zeros((3, 3)), dt=sc.dt)
    objects = _objects_twin(tracker)
    _step_both(tracker, objects, 0.0, np.array([0.0, -0.8, 0.0]))
    if mode == "repair":
        with pytest.warns(CovarianceRepairWarning, match="filter predict"):
            _step_both(tracker, objects, 0.01, np.array([0.01, -0.8, 0.0]))
        assert tracker.status == StepStatus.USED | StepStatus.REPAIRED
        return
    before = _state(tracker)
    for tr in (tracker, objects):
        with pytest.raises(BadCovarianceError, match="filter predict"):
            tr.step(0.01, np.array([0.01, -0.8, 0.0]))
    _assert_same_state(tracker, objects)
    assert _state(tracker)[2] == before[2] and np.array_equal(_state(tracker)[0], before[0])


@pytest.mark.parametrize(
    ("t", "z", "message"),
    [
        (0.0, [0.0, 2.5, 0.0], r"t must increase"),
        (-1.0, [0.0, 2.5, 0.0], r"t must increase"),
        (NAN, [0.0, 2.5, 0.0], r"t must be finite"),
        (math.inf, np.array([0.0, 2.5, 0.0]), r"t must be finite"),
        ("later", np.array([0.0, 2.5, 0.0]), r"t must be a finite time"),
        (None, [0.0, 2.5, 0.0], r"t must be a finite time"),
        (0.1, [0.0, 2.5], r"z must be a pose .* shape \(2,\)"),
        (0.1, np.zeros(4), r"z must be a pose .* shape \(4,\)"),
        (0.1, np.zeros((1, 3)), r"z must be a pose .* shape \(1, 3\)"),
        (0.1, ["a", 2.5, 0.0], r"z must be a pose"),
        (0.1, [[0.0], 2.5, 0.0], r"z must be a pose"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(t, z, message):
    tracker = biotrack.Tracker.from_scenario("line-noise")
    assert tracker.compiled
    tracker.step(0.0, [0.0, 2.5, 0.0])
    before = _state(tracker)
    with pytest.raises(ValueError, match=message):
        tracker.step(t, z)
    after = _state(tracker)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1]) and before[2:] == after[2:]
    assert tracker.step(0.01, [0.0, 2.5, 0.0]) != (0.0, 0.0)


def test_time_must_increase_across_a_stop_too():
    tracker = _wild_tracker(biotrack.load_scenario("line-noise"))
    objects = _objects_twin(tracker)
    for tr in (tracker, objects):
        tr.step(0.0, [0.0, 2.5, 0.0])
        tr.step(0.01, [-1.0, 2.5, 0.0])
        tr.step(0.02, [-1.0, 2.5, 0.0])
        assert tr.stopped
        with pytest.raises(ValueError, match="t must increase"):
            tr.step(0.02, [0.0, 2.5, 0.0])


def test_any_array_like_pose_and_real_time_is_taken():
    """Lists, tuples, integers, float32, read-only and strided arrays: the same command as a float64 vector."""
    poses = [[0.0, 2.5, 0.0], (0, 2.5, 0), np.array([0.0, 2.5, 0.0], dtype=np.float32), np.array([0.0, 9, 2.5, 9, 0.0])[::2]]
    readonly = np.array([0.0, 2.5, 0.0])
    readonly.flags.writeable = False
    poses.append(readonly)
    commands = set()
    for z in poses:
        for t0 in (0, np.float64(0.0), np.int32(0)):
            tracker = biotrack.Tracker.from_scenario("line-noise")
            tracker.step(t0, z)
            commands.add(tracker.step(1, np.array([0.01, 2.5, 0.0])))
    assert len(commands) == 1


PATHS = [Line((0.0, 4.0), 0.3, 1.2), Circle((1.0, -1.0), 1.5, 0.8, 0.2, "cw"), Ellipse((1.5, 0.7), (0.5, 0.0), 0.6, 1.0), FigureEight(1.5, (0.2, 0.1), 0.7)]


@pytest.mark.parametrize("reference", PATHS, ids=lambda r: r.type)
@pytest.mark.parametrize("filt", FILTERS)
def test_every_built_in_path_runs_compiled_and_as_the_objects(reference, filt):
    sc = biotrack.load_scenario("circle-noise", {"filter.type": filt})
    tracker = biotrack.Tracker(reference, sc.controller.build(), sc.filter.build(sc.noise), dt=sc.dt, limits=biotrack.load_scenario("line-noise", LIMITS).limits)
    objects = _objects_twin(tracker)
    pose = np.array(reference.sample(0.0).pose) + [0.1, -0.2, 0.3]
    for k in range(200):
        t = 0.01 * k
        v, w = _step_both(tracker, objects, t, pose)
        pose = biotrack.robot.step(pose, v, w, 0.01)


def test_other_components_go_through_the_objects():
    sc = biotrack.load_scenario("circle-noise")
    assert biotrack.Tracker.from_scenario(sc).compiled
    assert not biotrack.Tracker.from_scenario(sc, compiled=False).compiled  # asked for
    with pytest.raises(TypeError, match="compiled must be True .* or False"):
        biotrack.Tracker.from_scenario(sc, compiled="no")
    for overrides in ({"filter.type": "particle", "filter.particles": 16}, {"filter.type": "srukf"}, {"controller.type": "mpc"}):
        assert not biotrack.Tracker.from_scenario(biotrack.load_scenario("circle-noise", overrides)).compiled
    circle = Circle()
    path = FunctionReference(lambda t: circle.derivatives(t)[0], lambda t: circle.derivatives(t)[1], lambda t: circle.derivatives(t)[2])
    tracker = biotrack.Tracker(path, sc.controller.build(), sc.filter.build(sc.noise), dt=sc.dt)
    assert not tracker.compiled
    compiled = biotrack.Tracker(circle, sc.controller.build(), sc.filter.build(sc.noise), dt=sc.dt)
    for k in range(50):
        z = np.array([1.0, 0.0, math.pi / 2]) + 0.01 * k
        assert tracker.step(0.01 * k, z) == compiled.step(0.01 * k, z)


# ---- the reference kernels ---------------------------------------------------------------------------

TIMES = np.concatenate([np.linspace(-5.0, 40.0, 450), [0.0, 1e-9, 123.456]])


def test_the_path_kernels_against_their_closed_forms():
    for t in TIMES:
        # a line: start + speed t (cos h, sin h), heading h, no turning
        kind, params = Line((1.0, -2.0), 0.4, 1.5).kernel_params
        x, y, theta, v_d, w_d = reference_at(kind, params, t)
        assert (x, y) == pytest.approx((1.0 + 1.5 * t * math.cos(0.4), -2.0 + 1.5 * t * math.sin(0.4)), abs=1e-12)
        assert (theta, v_d, w_d) == pytest.approx((0.4, 1.5, 0.0), abs=1e-12)
        # a circle clockwise: heading is the angle minus pi/2, speed r w, turn rate -w
        kind, params = Circle((1.0, -1.0), 1.5, 0.8, 0.2, "cw").kernel_params
        x, y, theta, v_d, w_d = reference_at(kind, params, t)
        a = 0.2 - 0.8 * t
        assert (x, y, v_d, w_d) == pytest.approx((1.0 + 1.5 * math.cos(a), -1.0 + 1.5 * math.sin(a), 1.2, -0.8), abs=1e-12)
        assert math.remainder(theta - (a - math.pi / 2), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        # an ellipse: on x^2/a^2 + y^2/b^2 = 1, speed and curvature in closed form
        kind, params = Ellipse((1.5, 0.7), (0.5, 0.0), 0.6, 1.0).kernel_params
        x, y, theta, v_d, w_d = reference_at(kind, params, t)
        a = 1.0 + 0.6 * t
        s, c = math.sin(a), math.cos(a)
        assert ((x - 0.5) / 1.5) ** 2 + (y / 0.7) ** 2 == pytest.approx(1.0, abs=1e-12)
        assert v_d == pytest.approx(0.6 * math.hypot(1.5 * s, 0.7 * c), abs=1e-12)
        assert w_d == pytest.approx(1.5 * 0.7 * 0.6 / ((1.5 * s) ** 2 + (0.7 * c) ** 2), abs=1e-12)
        assert (math.cos(theta), math.sin(theta)) == pytest.approx((-1.5 * s / math.hypot(1.5 * s, 0.7 * c), 0.7 * c / math.hypot(1.5 * s, 0.7 * c)), abs=1e-12)
        # the figure eight: y - cy = (x - cx) cos(r t), and its derivatives
        kind, params = FigureEight(1.5, (0.2, 0.1), 0.7).kernel_params
        x, y, xd, yd, xdd, ydd = derivatives_at(kind, params, t)
        r = 0.7
        assert y - 0.1 == pytest.approx((x - 0.2) * math.cos(r * t), abs=1e-12)
        assert (xd, yd) == pytest.approx((1.5 * r * math.cos(r * t), 1.5 * r * math.cos(2 * r * t)), abs=1e-12)
        assert (xdd, ydd) == pytest.approx((-1.5 * r * r * math.sin(r * t), -2 * 1.5 * r * r * math.sin(2 * r * t)), abs=1e-12)


@pytest.mark.parametrize("reference", [Line((0.0, 4.0), 0.3, 1.2), Circle((1.0, -1.0), 1.5, 0.8, 0.2, "cw"), Ellipse(), FigureEight()], ids=lambda r: r.type)
def test_sample_is_the_kernel_at_each_time(reference):
    s = reference.sample(TIMES)
    p, vel, acc = reference.derivatives(TIMES)
    for i, t in enumerate(TIMES):
        assert (*s.pose[i], s.v_d[i], s.w_d[i]) == reference_at(*reference.kernel_params, t)
        assert (*p[i], *vel[i], *acc[i]) == derivatives_at(*reference.kernel_params, t)
    grid = reference.sample(TIMES.reshape(-1, 3))
    assert grid.pose.shape == (TIMES.size // 3, 3, 3) and np.array_equal(grid.pose.reshape(-1, 3), s.pose)


def test_a_subclass_with_its_own_derivatives_is_sampled_from_them():
    class Shifted(Circle):
        def derivatives(self, t):
            p, vel, acc = super().derivatives(t)
            return p + 1.0, vel, acc

    shifted, circle = Shifted(), Circle()
    assert shifted.kernel_params is None
    np.testing.assert_array_equal(shifted.sample(TIMES).pose[:, :2], circle.sample(TIMES).pose[:, :2] + 1.0)


def test_a_path_at_rest_is_refused():
    rest = FunctionReference(lambda t: np.zeros(np.shape(t) + (2,)), lambda t: np.zeros(np.shape(t) + (2,)), lambda t: np.zeros(np.shape(t) + (2,)))
    with pytest.raises(ValueError, match="speed must be > 0"):
        rest.sample(TIMES)


_component = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([NAN, math.inf, -math.inf, 1.7e308, -1.7e308, 0.0]))


@given(
    filt=st.sampled_from(FILTERS),
    controller=st.sampled_from(CONTROLLERS),
    limited=st.booleans(),
    reacquire_after=st.sampled_from([None, 1, 2, biotrack.online.tracker.REACQUIRE_AFTER]),
    steps=st.lists(st.tuples(st.one_of(st.floats(-0.01, 0.5), st.sampled_from([0.0, 1e-12, 1e6])), st.tuples(_component, _component, _component)),
                   min_size=1, max_size=12),
)
def test_any_sequence_of_inputs_gives_the_objects_results_or_errors(filt, controller, limited, reacquire_after, steps):
    """Random times (some not moving forward) and poses (NaN, inf, huge or ordinary components): the
    compiled cycle returns, stops, warns, restarts after refusals and refuses exactly as the objects do."""
    sc = biotrack.load_scenario("circle-noise", {"filter.type": filt, "controller.type": controller, **(LIMITS if limited else {})})
    key = (filt, controller, limited, reacquire_after)
    tracker = _COMPILED.setdefault(key, biotrack.Tracker.from_scenario(sc, reacquire_after=reacquire_after))
    tracker.reset()
    objects = _objects_twin(tracker)
    t = 0.0
    for dt, z in steps:
        t += dt
        errors = []
        for tr in (tracker, objects):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", CovarianceRepairWarning)
                    errors.append(tr.step(t, z))
            except ValueError as e:
                errors.append(str(e))
        assert errors[0] == errors[1]
        _assert_same_state(tracker, objects)


_COMPILED = {}
