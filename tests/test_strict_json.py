"""JSON out is strict: no NaN or Infinity anywhere (strict parsers refuse them), null plus a flag instead."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from biotrack.cli import main
from biotrack.runtime import strict_json


def _strict(text):
    """Parse as a strict parser does: NaN, Infinity and -Infinity are errors."""

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_become_null_and_are_flagged():
    doc = {"a": 1.0, "b": math.nan, "c": {"d": [1.0, math.inf, np.float64(-np.inf)], "e": np.array([1.0, 2.0])},
           "f": [{"g": np.nan}], "n": np.int64(3), "ok": np.bool_(True)}
    out = _strict(strict_json.dumps(doc))
    assert out["b"] is None and out["c"]["d"] == [1.0, None, None] and out["c"]["e"] == [1.0, 2.0]
    assert out["f"] == [{"g": None}] and out["n"] == 3 and out["ok"] is True
    assert out["null_values"] == ["b", "c.d", "f[0].g"]  # a list of numbers is flagged once


def test_a_finite_document_has_no_flag():
    assert strict_json.dumps({"a": [1.0, 2.0]}) == json.dumps({"a": [1.0, 2.0]})


def test_run_json_of_a_one_step_run_is_strict():
    # one step: no change of command, so command_roughness has no value (it printed a bare NaN)
    out = CliRunner().invoke(main, ["run", "line-noise", "--set", "T=0.01", "--json"])
    assert out.exit_code == 0, out.output
    doc = _strict(out.stdout)
    assert doc["metrics"]["command_roughness"]["mean"] is None
    assert doc["metrics"]["command_roughness"]["finite"] is False  # flagged by the metric itself (Metrics.to_dict)
    assert doc["metrics"]["peak_speed"]["mean"] is not None


@pytest.mark.parametrize("extra", [[], ["--runs", "1"]])
def test_run_json_consistency_of_one_run_is_strict(extra):
    # one run: the correlated NEES bound is undefined
    out = CliRunner().invoke(main, ["run", "line-noise", "--set", "T=0.5", "--json", *extra])
    assert out.exit_code == 0, out.output
    doc = _strict(out.stdout)
    assert doc["consistency"]["nees"]["pooled_bound_effective"] == [None, None]


def test_the_report_metrics_file_is_strict():
    from biotrack.report import render

    class Verdictless:
        key, error, verdict, data = "s", "", None, {"x": math.nan, "ys": [1.0, math.inf]}

    class Report:
        version, ok, sections, outcomes = "0", True, [Verdictless()], {}

        class config:
            seed, runs = 0, 2

    doc = _strict(render.metrics_json(Report()))
    assert doc["sections"]["s"] == {"x": None, "ys": [1.0, None]}
    assert doc["null_values"] == ["sections.s.x", "sections.s.ys"]
