"""The whole command line under edge values: hypothesis draws scenarios from the documented key table with
values from the edges (0, tiny, huge, negative, NaN, infinite, nested tables, wrong types), runs
``biotrack run --json`` in-process on a short horizon, and every outcome is either exit 0 with finite,
strict JSON, or exit 2 with one line naming a key: never a traceback, never a NaN in a result.

``BIOTRACK_CLI_EXAMPLES`` sets the number of examples (default 150, a few minutes; raise it for a long
session); the test prints how many it ran.
"""

import dataclasses
import json
import math
import os

from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import biotrack
from biotrack.cli import main
from biotrack.control import CommandLimits
from biotrack.faults import FaultsConfig
from biotrack.metrics import MAY_BE_UNDEFINED
from biotrack.plants import Disturbance
from biotrack.references import REFERENCE_TYPES
from biotrack.scenario import ControllerConfig, FilterConfig, NoiseConfig, RobotConfig

EXAMPLES = int(os.environ.get("BIOTRACK_CLI_EXAMPLES", "150"))
SECTIONS = {"controller": ControllerConfig, "filter": FilterConfig, "noise": NoiseConfig, "robot": RobotConfig,
            "disturbance": Disturbance, "faults": FaultsConfig, "limits": CommandLimits}
KEYS = ["start", "seed", "reference.type"] + [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls) if f.init]
KEYS += sorted({f"reference.{f.name}" for cls in REFERENCE_TYPES.values() for f in dataclasses.fields(cls) if f.init})
"""The documented keys (README's table), but T and dt, which are drawn together to keep runs short."""

EDGES = [0.0, -0.0, 5e-324, 1e-308, 1e-12, 1e-6, 1e-3, 0.5, 1.0, 2.0, 3.0, 1e3, 1e6, 1e12, 1e308,
         -1.0, -1e-308, -1e6, -1e308, math.nan, math.inf, -math.inf]
INTEGERS = [0, 1, -1, 2, 3, 50, 1000, 10**6 + 1, 2**63 - 1, -(2**63)]
WORDS = ["line", "circle", "ellipse", "figure_eight", "none", "ekf", "ukf", "svsf", "adaptive_ukf", "particle", "srukf",
         "backstepping", "bioinspired", "sliding_mode", "feedback_linearization", "mpc", "julier", "merwe", "sign",
         "saturation", "euler", "exact_arc", "gaussian", "student_t", "fixed", "variable", "Q", "R", "QR", "raise", "", "x"]

number = st.sampled_from(EDGES)
scalar = st.one_of(number, st.sampled_from(INTEGERS), st.booleans(), st.sampled_from(WORDS))
vector = st.lists(number, min_size=2, max_size=3)
matrix = st.lists(st.lists(number, min_size=3, max_size=3), min_size=3, max_size=3)
nested = st.recursive(scalar, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.sampled_from(["a", "type", "x"]), inner, max_size=2)),
                      max_leaves=6)
value = st.one_of(scalar, scalar, vector, matrix, nested)
contexts = st.fixed_dictionaries({}, optional={
    "controller.type": st.sampled_from(ControllerConfig.TYPES),
    "filter.type": st.sampled_from(FilterConfig.TYPES),
    "reference.type": st.sampled_from(sorted(REFERENCE_TYPES)),
})
horizon = st.one_of(
    st.tuples(st.sampled_from([0.05, 0.1, 0.2]), st.sampled_from([0.01, 0.02, 0.05])),  # 1 to 20 steps
    st.sampled_from([(1e-5, 1e-6), (2e-6, 1e-6), (0.01, 0.01)]),  # the step's edges
    st.tuples(st.sampled_from(EDGES), st.just(0.01)),  # an edge horizon (mostly refused)
    st.tuples(st.just(0.1), st.sampled_from(EDGES)),  # an edge step (mostly refused)
)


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


ran = {"examples": 0, "exit 0": 0, "exit 2": 0}


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from(biotrack.shipped_scenarios()), context=contexts,
       edits=st.lists(st.tuples(st.sampled_from(KEYS), value), min_size=1, max_size=3),
       T_dt=horizon, runs=st.sampled_from([1, 2, 3]), seed=st.sampled_from([0, 1, 2**64 + 1]))
def test_every_cli_outcome_is_a_finite_result_or_one_line_naming_a_key(base, context, edits, T_dt, runs, seed):
    settings_ = {**{k: toml(v) for k, v in context.items()}, **{k: toml(v) for k, v in edits}}
    settings_["T"], settings_["dt"] = toml(T_dt[0]), toml(T_dt[1])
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
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), out.output
    assert _names_a_key(lines[0], list(settings_)), (args, lines[0])


def test_report_the_number_of_examples():
    """Runs after the property test (same module, in order): says how many examples it ran."""
    print(f"\nCLI property test: {ran['examples']} examples, {ran['exit 0']} exit 0, {ran['exit 2']} exit 2")
    assert ran["examples"] == 0 or ran["examples"] >= min(EXAMPLES, 10)
