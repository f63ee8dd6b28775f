"""The compiled cycle and the object path give the same numbers for the built-in combinations.

The object path runs when a component has no ``Spec``: here a subclass of the built-in controller and
filter (types the compiled cycle does not know), so the same laws and filters run through their
objects, while the plant and the sensor step through the compiled world. Both paths are also held
to a plant of the user's own written from the thesis's equations (2.50-2.54).
"""

import dataclasses
import math

import numpy as np
import pytest

import biotrack
from biotrack.plants import signals as plant_signals
from biotrack.sim import cycle

CONTROLLERS = ["bioinspired", "backstepping", "sliding_mode", "feedback_linearization"]
FILTERS = ["none", "ekf", "ukf"]
VARIANTS = {
    "plain": {},
    "exact_arc": {"robot.integrator": "exact_arc"},
    "limits": {"limits.v_max": 1.2, "limits.dw_max": 20.0},
    "mismatch": {"disturbance.wheel_radius_error": 0.1, "disturbance.track_width_error": -0.05, "disturbance.heading_rate_bias": 0.05},
    "heavy_tails": {"disturbance.process_dof": 5.0, "disturbance.measurement_dof": 4.0},
    "kick": {"disturbance.kick_time": 1.0, "disturbance.kick": [0.2, -0.1, 0.3]},
    "spread": {"disturbance.start_std": [0.1, 0.1, 0.05]},
    "outliers": {"faults.outlier_probability": 0.05, "faults.outlier_size": 0.5},
    "dropouts": {"faults.dropout_probability": 0.1, "faults.dropout_windows": [[0.5, 0.8]]},
    "stuck": {"faults.stuck_from": 1.0, "faults.stuck_duration": 0.5},
    "bias": {"faults.bias_from": 1.2, "faults.bias": [0.1, 0.0, 0.05]},
    "gate": {"filter.gate_probability": 0.99, "faults.outlier_probability": 0.1, "faults.outlier_size": 1.0},
    "limited": {"plant.type": "limited", "plant.wheel_speed_max": 22.0, "plant.wheel_accel_max": 80.0, "plant.motor_tau": 0.02,
                "plant.latency": 2, "plant.scaling": "curvature"},
    "dynamic": {"plant.type": "dynamic", "plant.torque_max": 0.4, "plant.friction": 0.3, "robot.com_offset": 0.03},
}
FIELDS = ("true_pose", "measurement", "estimate", "covariance", "v", "w", "measurement_status")
COMPILED_APART = {"exact_arc": ("ukf",), "dynamic": ("ukf",), "heavy_tails": ("ukf",), "limited": ("ukf",), "kick": ("ukf",)}
"""The variants with a compiled loop of their own for each filter (30-50 s of CPU to compile each), each with
the UKF, whose loop of the kick and of the tails another test compiles too (``tests/test_bounds.py``). The
other variants run with every filter: they share the plain loop, or the faults' loop, which
``tests/online/test_tracker_compiled.py`` compiles for every filter. A variant's code and a filter's are
separate branches of the loop, pruned apart, so each is held once: every filter on the plain and the faults'
loops, every variant on the UKF."""
COMBINATIONS = [(f, v) for v in VARIANTS for f in FILTERS if f in COMPILED_APART.get(v, FILTERS)]


def _twin(component):
    """The same component as an instance of a subclass: it has no ``Spec``, so the objects run it."""
    twin = type("Own" + type(component).__name__, (type(component),), {})
    return twin(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component)})


@pytest.mark.parametrize(("filter_type", "variant"), COMBINATIONS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_compiled_and_object_paths_agree(controller, filter_type, variant):
    overrides = {"T": 2.0, "controller.type": controller, "filter.type": filter_type, **VARIANTS[variant]}
    if variant == "gate" and filter_type == "none":
        overrides.pop("filter.gate_probability")
    sc = biotrack.load_scenario("circle-noise", overrides)
    ctrl, filt = sc.controller.build(), sc.filter.build(sc.noise)
    own_ctrl, own_filt = _twin(ctrl), _twin(filt)
    assert cycle.compiled_path(ctrl, filt, sc.plant) and not cycle.compiled_path(own_ctrl, own_filt, sc.plant)
    compiled = biotrack.simulate(sc, runs=[0, 5], seed=3)
    objects = biotrack.simulate(sc, runs=[0, 5], seed=3, controller=own_ctrl, filter=own_filt)
    for name in FIELDS:
        np.testing.assert_allclose(getattr(compiled, name), getattr(objects, name), rtol=0, atol=1e-12, err_msg=name)
    assert compiled.plant_signals.keys() == objects.plant_signals.keys() == set(plant_signals.recorded(sc.plant))
    for name, values in compiled.plant_signals.items():
        np.testing.assert_allclose(values, objects.plant_signals[name], rtol=0, atol=1e-12, err_msg=name)
    if sc.faults.active:
        assert np.array_equal(compiled.injected_faults, objects.injected_faults) and compiled.injected_faults.any()
    streamed = biotrack.simulate_metrics(sc, runs=[0, 5], seed=3).per_run
    for name, values in objects.metrics().per_run.items():
        np.testing.assert_allclose(streamed[name], values, rtol=1e-12, atol=1e-15, err_msg=name)


@dataclasses.dataclass
class EulerUnicycle:
    """A plant of the user's own: the unicycle (2.50) on wheels of another radius (2.51-2.54), in numpy."""

    wheel_radius: float = 0.05
    true_radius: float = 0.055
    track_width: float = 0.3
    signals = ("v_executed",)

    def start(self, t, poses, seed, runs):
        return {"pose": np.array(poses, dtype=float), "v": np.zeros(len(poses))}

    def step(self, t, state, u, dt):
        v = u[:, 0] * self.true_radius / self.wheel_radius  # the nominal wheel speeds on the true wheels
        w = u[:, 1] * self.true_radius / self.wheel_radius
        x, y, theta = state["pose"].T
        theta_new = np.remainder(theta + w * dt + math.pi, 2 * math.pi) - math.pi
        return {"pose": np.stack([x + v * dt * np.cos(theta), y + v * dt * np.sin(theta), theta_new], axis=1), "v": v}

    def pose(self, state):
        return state["pose"]

    def record(self, state):
        return {"v_executed": state["v"]}


def test_a_plant_of_ones_own_runs_through_the_object_path_and_matches_the_built_in_one():
    """Without process noise, the same unicycle with a 10% wheel-radius error as the built-in plant's mismatch."""
    sc = biotrack.load_scenario("line-noise", {"T": 2.0, "noise.Q": 0.0, "filter.Q": 1e-6, "disturbance.wheel_radius_error": 0.1})
    own = biotrack.simulate(sc, runs=[0, 2], seed=4, plant=EulerUnicycle())
    built_in = biotrack.simulate(sc, runs=[0, 2], seed=4)
    np.testing.assert_allclose(own.true_pose, built_in.true_pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(own.measurement, built_in.measurement, rtol=0, atol=1e-12)
    np.testing.assert_allclose(own.plant_signals["v_executed"], 1.1 * own.v, rtol=1e-12)


def test_a_plant_that_breaks_the_protocol_is_refused():
    class NoPose:
        signals = ()

        def start(self, t, poses, seed, runs):
            return poses

        def step(self, t, state, u, dt):
            return state

        def record(self, state):
            return {}

    with pytest.raises(ValueError, match="plant NoPose: has no pose"):
        biotrack.simulate("line-4", plant=NoPose())
