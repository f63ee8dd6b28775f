"""The examples/ folder runs as its comments say: a scenario file of one's own, a suite of one's own,
a controller of one's own (run from the repository's root, as the README shows)."""

import json
import subprocess
import sys
from pathlib import Path

import biotrack

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(*args):
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_the_scenario_file_loads_and_runs():
    sc = biotrack.load_scenario(EXAMPLES / "my-scenario.toml")
    assert (sc.name, sc.reference.type, sc.controller.type, sc.filter.type) == ("my-figure-eight", "figure_eight", "backstepping", "ukf")
    out = json.loads(_run("-m", "biotrack", "run", "examples/my-scenario.toml", "--runs", "3", "--set", "T=2", "--json"))
    assert out["scenario"] == "my-figure-eight" and out["scenario_as_run"]["disturbance"]["wheel_radius_error"] == 0.05
    assert out["metrics"]["estimation_rmse"]["mean"] < out["metrics"]["measurement_rmse"]["mean"]


def test_the_suite_file_runs_with_its_own_scenario(tmp_path):
    out = _run("-m", "biotrack", "compare", "examples/my-suite.toml", "--runs", "2", "--set", "T=1",
               "--set", "disturbance.kick_time=0.5", "--no-figures", "--out", str(tmp_path))
    assert "mine: mean rank by steady_tracking_rmse" in out
    import pandas as pd

    summary = pd.read_csv(tmp_path / "summary.csv")
    assert set(summary.scenario) == {"eight-clean", "eight-kicked", "circle-clean", "circle-kicked"}
    assert len(summary) == 2 * (2 * 1 + 2 * 2)


def test_the_custom_controller_runs_alone_and_in_the_suite():
    out = _run("examples/custom_controller.py", "--quick")
    assert "gentle" in out and "initial_speed_jump" in out
    assert out.count("gentle") >= 4  # in the metrics and in the table's cells
