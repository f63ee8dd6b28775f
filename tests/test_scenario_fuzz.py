"""The scenario loader, fuzzed: random TOML documents and values, written to a file and loaded, and random
``--set`` overrides. Only the loader's ValueError ever comes out, naming the file, the key and the rule;
whatever loads is a valid scenario that round-trips; the CLI exits 2 with the message and no traceback."""

import dataclasses
import math
import os
import re

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.cli import main
from biotrack.control import CommandLimits
from biotrack.plants.kinematic import Disturbance
from biotrack.references import REFERENCE_TYPES
from biotrack.scenario import ControllerConfig, FilterConfig, NoiseConfig, RobotConfig, parse_value
from biotrack.sensors.faults import FaultsConfig

FUZZ_EXAMPLES = int(os.environ.get("BIOTRACK_FUZZ_EXAMPLES", "100"))
"""Examples per fuzz test (raise it for a long fuzzing session)."""
SECTIONS = {"controller": ControllerConfig, "filter": FilterConfig, "noise": NoiseConfig, "robot": RobotConfig,
            "disturbance": Disturbance, "faults": FaultsConfig, "limits": CommandLimits}
TOP = ["name", "description", "start", "T", "dt", "seed"]
KEYS = TOP + ["reference.type"] + [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls) if f.init]
KEYS += sorted({f"reference.{f.name}" for cls in REFERENCE_TYPES.values() for f in dataclasses.fields(cls) if f.init})
WORDS = ["line", "circle", "ellipse", "figure_eight", "ukf", "ekf", "none", "julier", "merwe", "backstepping",
         "bioinspired", "sliding_mode", "mpc", "euler", "exact_arc", "ccw", "cw", "sign", "saturation", "repair", "raise", ""]

numbers = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.0, -0.0, 1.0, 2.0, 3.0, 0.5, 1e-4, 1e308, -1e308, 5e-324, 1e-300, 1e300, 2**53 + 1]),
)
scalars = st.one_of(numbers, st.booleans(), st.sampled_from(WORDS), st.text(max_size=8))
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(["a", "x", "type", "Q", "1"]), inner, max_size=3)),
    max_leaves=10,
)
# values shaped like the ones the keys take, to get past the type checks into the range checks
shaped = st.one_of(
    st.lists(numbers, min_size=2, max_size=3),
    st.lists(st.lists(numbers, min_size=2, max_size=3), min_size=1, max_size=3),
    st.lists(st.lists(st.floats(-1, 1), min_size=3, max_size=3), min_size=3, max_size=3),
)
any_value = st.one_of(values, shaped, numbers)

mutation = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(KEYS), any_value),
    st.tuples(st.just("delete"), st.sampled_from(KEYS), st.none()),
    st.tuples(st.just("set"), st.sampled_from(list(SECTIONS) + ["reference"]), any_value),  # a whole section
    st.tuples(st.just("set"), st.text(min_size=1, max_size=6).map(lambda k: f"filter.{k}"), any_value),  # an unknown key
    st.tuples(st.just("set"), st.text(min_size=1, max_size=6), any_value),
)


def _mutate(doc, op, key, value):
    parts = key.split(".")
    table = doc
    for part in parts[:-1]:
        if not isinstance(table.get(part), dict):
            table[part] = {}
        table = table[part]
    if op == "delete":
        table.pop(parts[-1], None)
    else:
        table[parts[-1]] = value


def _named_in(message, key):
    """The message names the key (or, for a whole section or a value that spoils a related key, its section)."""
    parts = key.split(".")
    return any(name in message for part in (key, parts[0], parts[-1]) for name in (part, repr(part)))


@settings(max_examples=FUZZ_EXAMPLES, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture], deadline=None)
@given(base=st.sampled_from(biotrack.shipped_scenarios()), mutations=st.lists(mutation, min_size=1, max_size=3))
def test_random_scenario_files_load_or_give_one_value_error(tmp_path, base, mutations):
    doc = biotrack.load_scenario(base).to_dict()
    for op, key, value in mutations:
        _mutate(doc, op, key, value)
    path = tmp_path / "fuzzed.toml"
    path.write_text(tomli_w.dumps(doc))
    try:
        sc = biotrack.load_scenario(path)
    except ValueError as exc:
        message = str(exc)
        assert message.startswith(f"scenario file '{path}': "), message
        assert "\n" not in message and "Traceback" not in message
        if len(mutations) == 1:
            assert _named_in(message, mutations[0][1]), (mutations, message)
        return
    # whatever loads is valid and round-trips through its file
    assert sc.steps >= 1
    path.write_text(sc.to_toml())
    assert biotrack.load_scenario(path) == sc


top_keys = st.one_of(st.sampled_from(TOP + list(SECTIONS) + ["reference"]), st.text(max_size=6))
section_tables = st.dictionaries(st.sampled_from([k.split(".")[-1] for k in KEYS]), any_value, max_size=6)
documents = st.dictionaries(top_keys, st.one_of(any_value, section_tables), max_size=8)


@settings(max_examples=FUZZ_EXAMPLES, suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)
@given(doc=documents)
def test_random_toml_documents_load_or_give_one_value_error(tmp_path, doc):
    path = tmp_path / "random.toml"
    path.write_text(tomli_w.dumps(doc))
    try:
        sc = biotrack.load_scenario(path)
    except ValueError as exc:
        assert str(exc).startswith(f"scenario file '{path}': ") and "\n" not in str(exc)
        return
    assert biotrack.Scenario.from_dict(sc.to_dict()) == sc


key_parts = st.lists(st.sampled_from(["filter", "noise", "x", "", "R", "type"]), min_size=1, max_size=4)
dotted = st.one_of(st.sampled_from(KEYS), st.text(max_size=12), key_parts.map(".".join))
texts = st.one_of(st.text(max_size=12), st.sampled_from(["1", "-1", "0", "nan", "inf", "true", "[1, 2]", "[[1e-4]]", "{a = 1}", "'ukf'",
                                                         "1e999", "[1, 'a']", "2.0", "[0, 0, nan]", "ukf", "julier", "[]"]))


@settings(max_examples=FUZZ_EXAMPLES, deadline=None)
@given(base=st.sampled_from(["line-noise", "circle-1", "ellipse"]), pairs=st.lists(st.tuples(dotted, texts), min_size=1, max_size=3))
def test_random_set_overrides_load_or_give_one_value_error(base, pairs):
    overrides = {key: parse_value(text) for key, text in pairs}
    try:
        sc = biotrack.load_scenario(base, overrides)
    except ValueError as exc:
        message = str(exc)
        assert message.startswith(("scenario ", "--set")), message
        return
    assert sc == biotrack.Scenario.from_dict(sc.to_dict())


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("seed", 1.0, r"seed must be an integer"),
        ("seed", True, r"seed must be an integer"),
        ("seed", -3, r"seed must be an integer >= 0"),
        ("T", True, r"T must be a number"),
        ("T", {"a": 1}, r"T must be a number"),
        ("T", 1e308, r"T / dt"),
        ("T", 10.005, r"T must be a whole number of steps dt"),
        ("dt", 1e-300, r"T / dt"),
        ("start", [0, 1, True], r"start must be a list of numbers"),
        ("start", 5, r"start must be a list of numbers"),
        ("reference", 5, r"reference must be a table"),
        ("reference.type", ["line"], r"reference\.type must be one of"),
        ("reference.type", 3, r"reference\.type must be one of"),
        ("reference.speed", [1.0], r"reference\.speed must be a number"),
        ("reference.speed", {"x": 1}, r"reference\.speed must be a number"),
        ("controller", [1, 2], r"controller must be a table"),
        ("controller.type", ["pid"], r"controller\.type must be a string"),
        ("controller.C1", True, r"controller\.C1 must be a number"),
        ("controller.horizon", 10.0, r"controller\.horizon must be an integer"),
        ("controller.horizon", 10**30, r"controller\.horizon"),
        ("filter.kappa", -3.0, r"filter\.kappa must make n \+ lambda > 0"),
        ("filter.alpha", 0.0, r"filter\.alpha must be in \(0, 1\]"),
        ("filter.points", 1, r"filter\.points must be a string"),
        ("noise.Q", [1e-6, [1e-6, 1e-6]], r"noise\.Q must be"),
        ("noise.Q", [[1e-6, 0, 0], [0, 1e-6], [0, 0, 1e-6]], r"noise\.Q must be"),
        ("noise.R", [[[1e-4]]], r"noise\.R must"),
        ("noise.R", 1e308, r"noise\.R"),
        ("noise.R", [[1e308, 1e308, 0], [1e308, 1e308, 0], [0, 0, 1]], r"noise\.R"),
        ("noise.Q", {"x": 1}, r"noise\.Q must be a variance"),
        ("filter.P0", "big", r"filter\.P0 must be a variance"),
        ("robot.wheel_radius", -1, r"robot\.wheel_radius must be a finite number > 0"),
        ("limits.v_max", [1], r"limits\.v_max must be a number"),
        ("faults.dropout_windows", [[1, "a"]], r"faults\.dropout_windows"),
        ("faults.dropout_windows", 3, r"faults\.dropout_windows"),
        ("disturbance.kick", [1, 2], r"disturbance\.kick"),
    ],
)
def test_each_kind_of_bad_value_is_named_with_its_rule(tmp_path, key, value, rule):
    doc = biotrack.load_scenario("line-noise").to_dict()
    _mutate(doc, "set", key, value)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(ValueError, match=rf"^scenario file '{re.escape(str(path))}': .*{rule}"):
        biotrack.load_scenario(path)


def test_a_file_that_is_not_text_or_not_toml_is_named(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00name = 1")
    with pytest.raises(ValueError, match=rf"^scenario file '{re.escape(str(path))}': not UTF-8 text"):
        biotrack.load_scenario(path)
    path.write_text("[[[")
    with pytest.raises(ValueError, match="not valid TOML"):
        biotrack.load_scenario(path)


@pytest.mark.parametrize(
    "args",
    [
        ["--set", "seed=1.5"],
        ["--set", "reference.type=[1]"],
        ["--set", "noise.Q=[1e-6, [1, 2]]"],
        ["--set", "T=1e308"],
        ["--set", "controller=3"],
        ["--set", "limits.dv_max=-1"],
        ["--set", "filter..Q=1"],
        ["--set", "noseparator"],
    ],
)
def test_the_cli_exits_2_with_the_message_and_no_traceback(args):
    out = CliRunner().invoke(main, ["run", "line-noise", *args])
    assert out.exit_code == 2, out.output
    assert out.output.startswith("error: ") and "Traceback" not in out.output
    assert out.exception is None or isinstance(out.exception, SystemExit)
    assert len(out.output.strip().splitlines()) == 1


def test_shipped_scenarios_have_whole_step_counts():
    for name in biotrack.shipped_scenarios():
        sc = biotrack.load_scenario(name)
        assert math.isclose(sc.steps * sc.dt, sc.T, rel_tol=1e-9)
        assert np.isfinite(sc.steps)
