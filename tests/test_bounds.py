"""The loader's physical bounds: values that used to pass validation and give a NaN run are refused with
the key and the rule, and a scenario at the edge of every bound runs finite."""

import re
import warnings

import numpy as np
import pytest

import biotrack
from biotrack.scenario.bounds import BOUNDS
from biotrack.sim import simulate

# what each key needs to be read at all (its controller, filter or reference), on a short horizon
CONTEXT = {
    "controller.C1": {"controller.type": "backstepping"},
    **{f"controller.{k}": {"controller.type": "sliding_mode"} for k in ("K_X", "K_theta", "eta_X", "eta_theta", "c_Y")},
    "controller.boundary_layer": {"controller.type": "sliding_mode", "controller.switching": "saturation"},
    "controller.lookahead": {"controller.type": "feedback_linearization"},
    "controller.point_gain": {"controller.type": "feedback_linearization"},
    **{f"controller.{k}": {"controller.type": "mpc", "T": 0.05, "controller.horizon": 3, "controller.max_iterations": 3}
       for k in ("step", "v_min", "v_max", "w_max", "q_position", "q_heading", "r_speed", "r_rate")},
    "filter.kappa": {"filter.type": "ukf"},
    "filter.beta": {"filter.type": "ukf", "filter.points": "merwe"},
    **{f"filter.{k}": {"filter.type": "ukf"} for k in ("Q", "R", "P0")},
    "noise.Q": {"filter.type": "ukf"},
    "noise.R": {"filter.type": "ukf"},
    "filter.psi": {"filter.type": "svsf"},
    "filter.particles": {"filter.type": "particle", "T": 0.02},
    "filter.dof": {"filter.type": "particle", "filter.likelihood": "student_t", "filter.particles": 50},
    "disturbance.kick": {"disturbance.kick_time": 0.1},
    "disturbance.estimate_offset": {"filter.type": "ukf"},
    "faults.outlier_size": {"faults.outlier_probability": 0.5, "filter.type": "ukf"},
    "faults.bias": {"faults.bias_from": 0.1, "filter.type": "ukf"},
    "reference.radius": {"_base": "circle-1"},
    "reference.rate": {"_base": "circle-1"},
    "reference.phase": {"_base": "circle-1"},
    "reference.centre": {"_base": "circle-1"},
    "reference.semi_axes": {"_base": "ellipse"},
    "reference.size": {"_base": "circle-1", "reference": {"type": "figure_eight"}},
    "dt": {"T": 1e-4},
    **{f"sensor.{k}": {"_base": "circle-landmarks"} for k in ("R", "landmarks", "max_range", "correlation_time", "range_std_slope")},
    **{f"odometry.{k}": {"filter.type": "ukf", "filter.input": "odometry"} for k in ("scale", "noise")},
    "odometry.lag": {"filter.type": "ukf", "filter.input": "odometry", "T": 0.3},
}
VECTORS = {"start": 3, "disturbance.kick": 3, "disturbance.start_std": 3, "disturbance.estimate_offset": 3,
           "faults.bias": 3, "reference.start": 2, "reference.centre": 2, "reference.semi_axes": 2, "sensor.R": 2,
           "odometry.scale": 2, "odometry.noise": 2}
POSITIVE = {"start", "disturbance.start_std", "reference.semi_axes", "faults.outlier_size", "filter.psi", "filter.particles",
            "sensor.R", "sensor.max_range", "sensor.correlation_time", "sensor.range_std_slope", "odometry.noise", "odometry.lag"}


def _load(key, value):
    overrides = {"T": 0.3, **CONTEXT.get(key, {})}
    base = overrides.pop("_base", "line-noise")
    if key in VECTORS:
        value = [value] * VECTORS[key]
    if key == "filter.particles":
        value = int(value)
    if key == "sensor.landmarks":
        value = [[value, value], [1.0, 1.0]]
    return biotrack.load_scenario(base, {**overrides, key: value})


@pytest.mark.parametrize(
    ("key", "value", "context"),
    [
        ("controller.C1", 1e308, {"controller.type": "backstepping"}),
        ("controller.C2", 1e308, {}),
        ("controller.B", 1e308, {}),
        ("controller.K_theta", 1e308, {"controller.type": "sliding_mode"}),
        ("reference.speed", 1e308, {}),
        ("reference.speed", 1e-308, {}),
        ("controller.lookahead", 1e-308, {"controller.type": "feedback_linearization"}),
        ("robot.track_width", 1e308, {}),
        ("robot.wheel_radius", 5e-324, {}),
        ("filter.beta", -1e308, {"filter.type": "ukf", "filter.points": "merwe"}),
        ("filter.dof", 1e-308, {"filter.type": "particle", "filter.likelihood": "student_t"}),
        ("disturbance.wheel_radius_error", 1e308, {}),
        ("disturbance.start_std", [1e308, 0, 0], {}),
        ("faults.outlier_size", 1e308, {"faults.outlier_probability": 0.1}),
    ],
)
def test_values_that_overflowed_a_law_are_refused_with_the_key_and_the_rule(key, value, context):
    with pytest.raises(ValueError, match=rf"^scenario 'line-noise': {re.escape(key)} must be (at most|between) .*biotrack\.scenario\.bounds"):
        biotrack.load_scenario("line-noise", {**context, key: value})


@pytest.mark.parametrize("key", sorted(BOUNDS))
def test_a_scenario_at_the_edge_of_each_bound_runs_finite(key):
    bound = BOUNDS[key]
    edges = [bound.high] + ([] if key in POSITIVE else [-bound.high])
    if bound.low > 0:
        edges.append(bound.low)
    if key == "dt":
        edges = [bound.low]  # a long step needs a long horizon: the small one is the edge that can bite
    for edge in edges:
        try:
            sc = _load(key, edge)
        except ValueError as exc:  # another key's rule (a sign, a relation) may refuse the edge: never this bound
            assert "biotrack.scenario.bounds" not in str(exc), (key, edge, exc)
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # covariance repairs are allowed at the edges; NaN is not
            result = simulate(sc, runs=2, seed=1)
        for name in ("true_pose", "estimate", "covariance", "v", "w", "wheel_speeds"):
            assert np.all(np.isfinite(getattr(result, name))), (key, edge, name)
        for name, values in result.metrics().per_run.items():
            if not name.startswith("measurement_"):  # raw-measurement metrics are NaN when every reading dropped
                assert np.all(np.isfinite(values)), (key, edge, name)


def test_just_beyond_each_bound_is_refused_by_that_bound():
    for key, bound in BOUNDS.items():
        beyond = bound.high * 1.5
        if key == "filter.particles":
            beyond = int(beyond)
        try:
            _load(key, beyond)
        except ValueError as exc:
            assert key in str(exc), (key, exc)
        else:
            raise AssertionError(f"{key} = {beyond} was accepted")


def test_the_readme_table_names_every_bound():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = text[text.index("| keys | bound | quantity |"):]
    table = table[: table.index("\n\n")]
    rows = {line.split("|")[1]: line for line in table.splitlines()[2:]}
    for key, bound in BOUNDS.items():
        row = next((r for cell, r in rows.items() if f"`{key}`" in cell or f"`{key.rpartition('.')[2]}`" in cell), None)
        assert row is not None, key
        forms = {f"{bound.high:g}", f"{bound.high:.0e}".replace("e+0", "e").replace("e+", "e")}
        assert any(f in row for f in forms), (key, forms, row)
