"""The whole command line under edge values: hypothesis draws scenarios from the documented key table with
values from the edges (0, tiny, huge, negative, NaN, infinite, nested tables, wrong types), runs
``biotrack run --json`` in-process on a short horizon, and every outcome is either exit 0 with finite,
strict JSON, or exit 2 with one line naming a key: never a traceback, never a NaN in a result.

``BIOTRACK_CLI_EXAMPLES`` sets the number of examples (default 120, about two minutes; raise it for a long
session); the test prints how many it ran.
"""

import dataclasses
import json
import math
import os

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.analysis.metrics import MAY_BE_UNDEFINED
from biotrack.cli import main
from biotrack.control import CommandLimits
from biotrack.plants import Disturbance
from biotrack.plants.config import PLANT_TYPES, PlantConfig
from biotrack.references import REFERENCE_TYPES
from biotrack.scenario import ControllerConfig, FilterConfig, NoiseConfig, RobotConfig
from biotrack.sensors.faults import FaultsConfig
from biotrack.sensors.odometry import OdometryConfig
from biotrack.studies.sweep import SWEEP_KEYS, Sweep

EXAMPLES = int(os.environ.get("BIOTRACK_CLI_EXAMPLES", "120"))
SECTIONS = {"controller": ControllerConfig, "filter": FilterConfig, "noise": NoiseConfig, "robot": RobotConfig,
            "disturbance": Disturbance, "faults": FaultsConfig, "limits": CommandLimits, "plant": PlantConfig,
            "odometry": OdometryConfig}
SHIPPED = biotrack.shipped_scenarios()
EDGES = [0.0, -0.0, 5e-324, 1e-308, 1e-12, 1e-6, 1e-3, 0.5, 1.0, 2.0, 3.0, 1e3, 1e6, 1e12, 1e308,
         -1.0, -1e-308, -1e6, -1e308, math.nan, math.inf, -math.inf]
INSIDE = [5e-324, 1e-308, 1e-12, 1e-6, 1e-3, 0.1, 0.5, 1.0, 2.0, 3.0, 1e3, 1e6, 1e12]
"""Positive edges: the values that pass the type and sign checks and reach the bounds or the loop."""
INTEGERS = [0, 1, -1, 2, 3, 50, 1000, 10**6 + 1, 2**63 - 1, -(2**63)]
WORDS = ["line", "circle", "ellipse", "figure_eight", "none", "ekf", "ukf", "svsf", "adaptive_ukf", "particle", "srukf",
         "backstepping", "bioinspired", "sliding_mode", "feedback_linearization", "mpc", "julier", "merwe", "sign",
         "saturation", "euler", "exact_arc", "gaussian", "student_t", "fixed", "variable", "Q", "R", "QR", "raise", "", "x"]

number = st.one_of(st.sampled_from(INSIDE), st.sampled_from(INSIDE), st.sampled_from(EDGES))
scalar = st.one_of(number, st.sampled_from(INTEGERS), st.booleans(), st.sampled_from(WORDS))
wild = st.recursive(scalar, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                     st.dictionaries(st.sampled_from(["a", "type", "x"]), inner, max_size=2)),
                    max_leaves=6)


def _vector(n):
    return st.one_of(st.lists(number, min_size=n, max_size=n), st.lists(number, min_size=n, max_size=n).map(lambda v: v[:1] + v))


covariance = st.one_of(number, _vector(3), st.lists(number, min_size=3, max_size=3).map(
    lambda d: [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]), st.lists(_vector(3), min_size=3, max_size=3))


def _kind(cls, f):
    """The strategy of edge values for a field, from its annotation and default."""
    if f.name in ("Q", "R", "P0"):
        return covariance
    if f.name == "dropout_windows":
        return st.lists(_vector(2), max_size=2)
    if f.type in (int,):
        return st.sampled_from(INTEGERS)
    if f.type in (str,):
        return st.sampled_from(WORDS)
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, tuple) or f.type is tuple:
        return _vector(len(default) if isinstance(default, tuple) else 3)
    if f.name == "psi":
        return st.one_of(number, _vector(3))
    return number


def _fields(prefix, cls):
    return {f"{prefix}.{f.name}": st.one_of(_kind(cls, f), _kind(cls, f), _kind(cls, f), wild)
            for f in dataclasses.fields(cls) if f.init}


KEYS = {"start": st.one_of(_vector(3), wild), "seed": st.one_of(st.sampled_from(INTEGERS), wild)}
for _section, _cls in SECTIONS.items():
    KEYS.update(_fields(_section, _cls))
REFERENCE_KEYS = {kind: _fields("reference", cls) for kind, cls in REFERENCE_TYPES.items()}
"""The documented keys (README's table) and their edge values; T and dt are drawn together (short runs)."""

short = st.tuples(st.sampled_from([0.05, 0.1, 0.2]), st.sampled_from([0.01, 0.02, 0.05]))  # 1 to 20 steps
horizon = st.one_of(
    short, short, short,
    st.sampled_from([(1e-5, 1e-6), (2e-6, 1e-6), (0.01, 0.01)]),  # the step's edges
    st.tuples(st.sampled_from(EDGES), st.just(0.01)),  # an edge horizon (mostly refused)
    st.tuples(st.just(0.1), st.sampled_from(EDGES)),  # an edge step (mostly refused)
)


@st.composite
def scenarios(draw):
    """(base scenario, {dotted key: value}): a shipped scenario, perhaps another reference, controller,
    filter and noise, then one or two keys set to edge values."""
    base = draw(st.sampled_from(SHIPPED))
    sets = {}
    kind = draw(st.sampled_from([None, *sorted(REFERENCE_TYPES)]))
    if kind is None:
        kind = biotrack.load_scenario(base).reference.type
    else:
        sets["reference"] = {"type": kind}
    if draw(st.booleans()):
        sets["controller.type"] = draw(st.sampled_from(ControllerConfig.TYPES))
    if draw(st.booleans()):
        sets["filter.type"] = draw(st.sampled_from(FilterConfig.TYPES))
        sets["noise.Q"], sets["noise.R"] = draw(st.sampled_from([(1e-6, 1e-4), (1e-4, 1e-4), (0.0, 1e-2)]))
    if draw(st.integers(0, 3)) == 0:  # a physical plant, perhaps a robot's preset: the plant keys are then read
        sets["plant.type"] = draw(st.sampled_from(PLANT_TYPES))
        if draw(st.booleans()):
            sets["robot.preset"] = draw(st.sampled_from(["turtlebot3_burger", "turtlebot3_waffle_pi", "jackal"]))
    keys = {**KEYS, **REFERENCE_KEYS[kind]}
    names = draw(st.lists(st.sampled_from(sorted(keys)), min_size=1, max_size=2, unique=True))
    sets.update({name: draw(keys[name]) for name in names})
    sets["T"], sets["dt"] = draw(horizon)
    return base, sets


def toml(v):
    """A Python value as TOML inline text (what ``--set`` reads)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {toml(x)}" for k, x in v.items()) + "}"


def _strict(text):
    def refuse(constant):
        raise AssertionError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def _names_a_key(message, keys):
    words = {"T", "dt", "--runs", "--seed", "--set"}
    for key in keys:
        parts = key.split(".")
        words |= {key, parts[0], parts[-1], repr(parts[-1])}
    return any(w in message for w in words)


ran = {"examples": 0, "exit 0": 0, "exit 2": 0, "sweeps": 0, "sweeps valid": 0}


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=scenarios(), runs=st.sampled_from([1, 2, 3]), seed=st.sampled_from([0, 1, 2**64 + 1]))
def test_every_cli_outcome_is_a_finite_result_or_one_line_naming_a_key(case, runs, seed):
    base, sets = case
    settings_ = {k: toml(v) for k, v in sets.items()}
    args = ["run", base, "--json", "--runs", str(runs), "--seed", str(seed)]
    for key, text in settings_.items():
        args += ["--set", f"{key}={text}"]
    out = CliRunner().invoke(main, args)
    ran["examples"] += 1
    assert "Traceback" not in out.output, out.output
    if out.exit_code == 0:
        ran["exit 0"] += 1
        doc = _strict(out.stdout)
        for name, metric in doc["metrics"].items():
            if name not in MAY_BE_UNDEFINED:
                assert metric["mean"] is not None and None not in metric["per_run"], (name, args)
        flagged = set(doc.get("null_values", []))
        assert all(p.startswith(("metrics.", "consistency.")) for p in flagged), flagged
        return
    assert out.exit_code == 2, (args, out.exit_code, out.output, out.exception)
    ran["exit 2"] += 1
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("warning: ")]  # a key read by nothing, said
    assert len(lines) == 1 and lines[0].startswith("error: "), out.output
    assert _names_a_key(lines[0], list(settings_)), (args, lines[0])


# ---- the sweep file: every document is a sweep whose every point is a scenario, or one ValueError naming a key ----

SCENARIO_KEYS = {**KEYS, **REFERENCE_KEYS["line"], "T": st.sampled_from([0.05, 0.1, 1e-9, 1e9, math.nan]),
                 "dt": st.sampled_from([0.01, 0.05, 0.0, -1.0])}
GOOD = {"controller.A": [0.5, 4.0], "controller.B": [1.0, 2, 3.0], "controller.C2": [1.0, 4.0], "controller.type": ["backstepping", "bioinspired"],
        "T": [0.1, 1.0], "noise.R": [1e-4, 1e-3], "disturbance.wheel_radius_error": [0.0, 0.1], "plant.type": ["kinematic", "limited"],
        "limits.v_max": [0.5, 2.0], "faults.outlier_probability": [0.0, 0.05]}
"""Keys and values every shipped scenario takes: most drawn sweeps are valid, so their points are built."""


@st.composite
def _sweep_keys(draw, values):
    """{key: value} of one to two keys: mostly good keys (``values(good list)``), now and then edge ones."""
    if draw(st.sampled_from([True, True, True, False])):
        keys = draw(st.lists(st.sampled_from(sorted(GOOD)), min_size=1, max_size=2, unique=True))
        return {k: draw(values(GOOD[k])) for k in keys}
    keys = draw(st.lists(st.sampled_from(sorted(SCENARIO_KEYS)), min_size=1, max_size=2, unique=True))
    return {k: draw(values(SCENARIO_KEYS[k])) for k in keys}


def _often(good, edge):
    return st.one_of(good, good, good, edge)


@st.composite
def sweep_documents(draw):
    """A sweep as a TOML document: shipped scenarios (or edge values there), runs, seed, chunk, common keys,
    a grid of up to two keys and a random or Latin-hypercube section, each from the key table's edges; now
    and then a wrong type, an unknown key or a key given twice."""
    poses = [n for n in SHIPPED if "landmarks" not in n and "position" not in n]
    doc = {"scenario": draw(_often(st.one_of(st.sampled_from(poses), st.lists(st.sampled_from(poses), min_size=1, max_size=2, unique=True)),
                                   st.one_of(st.lists(st.sampled_from(SHIPPED), max_size=2), wild))),
           "runs": draw(_often(st.sampled_from([1, 2, 200]), st.one_of(st.sampled_from(INTEGERS), wild))),
           "seed": draw(_often(st.sampled_from([0, 1]), st.one_of(st.sampled_from(INTEGERS), wild)))}
    if draw(st.booleans()):
        doc["chunk"] = draw(_often(st.sampled_from([1]), st.one_of(st.sampled_from(INTEGERS), wild)))
    if draw(st.booleans()):
        doc[draw(st.sampled_from(["name", "description"]))] = draw(_often(st.sampled_from(["a sweep", ""]), wild))
    if draw(st.booleans()):
        doc["common"] = draw(_sweep_keys(lambda v: st.sampled_from(v) if isinstance(v, list) else v))
    if draw(st.booleans()):
        doc["grid"] = draw(_sweep_keys(lambda v: st.lists(st.sampled_from(v), min_size=1, max_size=3, unique=True) if isinstance(v, list)
                                       else st.one_of(st.lists(v, min_size=1, max_size=3), wild)))
    if draw(st.booleans()):
        section = draw(st.sampled_from(["random", "lhs"]))
        bounds = st.lists(_often(st.sampled_from([0.5, 1.0, 2.0, 4.0]), number), min_size=2, max_size=2).map(sorted)
        table = draw(_sweep_keys(lambda v: _often(bounds, wild)))
        table["n"] = draw(_often(st.integers(1, 4), st.one_of(st.sampled_from([0, -1, 2.0]), wild)))
        if draw(st.booleans()):
            table["design_seed"] = draw(_often(st.sampled_from([0, 7]), st.one_of(st.sampled_from(INTEGERS), wild)))
        doc[section] = table
    if draw(st.sampled_from(range(10))) == 9:  # (sampled: integers() would favour its edge, 0)
        doc[draw(st.sampled_from(["runz", "grid", "common"]))] = draw(wild)  # an unknown key, or a section that is not a table
    return doc


def _sweep_words(doc):
    words = set(SWEEP_KEYS) | {"n", "design_seed", "point", "scenario"}
    for section in ("common", "grid", "random", "lhs"):
        table = doc.get(section)
        if isinstance(table, dict):
            for key in table:
                words |= {key, key.split(".")[-1]}
    return words


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(doc=sweep_documents())
@pytest.mark.filterwarnings("ignore::biotrack.scenario.IgnoredKeyWarning")
def test_every_sweep_file_is_a_sweep_of_scenarios_or_one_line_naming_a_key(doc):
    ran["sweeps"] += 1
    try:
        sweep = Sweep.from_dict(doc, source="'fuzz'")
    except ValueError as exc:
        message = str(exc)
        assert message.startswith("sweep 'fuzz': ") and "\n" not in message, message
        assert any(word in message for word in _sweep_words(doc)), (doc, message)
        return
    ran["sweeps valid"] += 1
    assert len(sweep.points) == len(sweep.built) >= 1
    assert all(isinstance(sc, biotrack.Scenario) for sc in sweep.built)


def test_report_the_number_of_examples():
    """Runs after the property tests (same module, in order): says how many examples they ran."""
    print(f"\nCLI property test: {ran['examples']} examples, {ran['exit 0']} exit 0, {ran['exit 2']} exit 2; "
          f"sweep files: {ran['sweeps']} examples, {ran['sweeps valid']} valid")
    assert ran["examples"] == 0 or ran["examples"] >= min(EXAMPLES, 10)
