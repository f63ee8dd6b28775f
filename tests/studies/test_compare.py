"""biotrack compare: suites as data, cells equal to plain simulations, intervals, ranks, files."""

import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

import biotrack
from biotrack.scenario import FilterConfig
from biotrack.studies.compare import interval95, load_suite, run_suite

TINY = """
name = "tiny"
runs = 3
seed = 4
metrics = ["steady_tracking_rmse", "tracking_rmse", "peak_speed", "estimation_rmse"]
rank_by = "tracking_rmse"
filters = ["none", "ukf"]

[common]
T = 0.6

[[controller]]
name = "bs"
set = { "controller.type" = "backstepping" }

[[controller]]
name = "mpc"
set = { "controller.type" = "mpc" }

[[path]]
name = "line"
scenario = "line-4"

[[path]]
name = "eight"
scenario = "circle-1"
set = { reference = { type = "figure_eight", size = 2.0, rate = 0.5 }, start = [0.0, -0.5, 0.0] }

[[condition]]
name = "clean"
filters = ["none"]

[[condition]]
name = "kicked"
set = { "noise.Q" = 1e-6, "noise.R" = 1e-4, "disturbance.kick_time" = 0.3, "disturbance.kick" = [0.0, 0.2, 0.0] }
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def comparison(tiny):
    return run_suite(load_suite(tiny), jobs=1)


def test_the_cells_are_paths_by_conditions_by_controllers_by_their_filters(comparison):
    cells = [(c.scenario_name, c.controller, c.filter) for c in comparison.cells]
    assert len(cells) == 2 * (2 * 1 + 2 * 2)
    assert ("eight-kicked", "mpc", "ukf") in cells and ("line-clean", "bs", "ukf") not in cells


def test_each_cell_is_the_plain_simulation_of_its_scenario(comparison):
    for cell, per_run in zip(comparison.cells, comparison.per_run):
        metrics = biotrack.simulate(cell.scenario, runs=3, seed=4).metrics().per_run
        for name, values in per_run.items():
            assert np.array_equal(values, metrics[name]), (cell.scenario_name, cell.controller, cell.filter, name)


def test_two_processes_give_the_same_numbers(tiny, comparison):
    parallel = run_suite(load_suite(tiny), jobs=2)
    for a, b in zip(comparison.per_run, parallel.per_run):
        for name in a:
            assert np.array_equal(a[name], b[name])


def test_intervals_and_ranks(comparison):
    values = np.array([0.3, 0.1, 0.4, 0.2])
    mean, lo, hi = interval95(values)
    assert (lo, hi) == pytest.approx(stats.t.interval(0.95, 3, loc=values.mean(), scale=stats.sem(values)))
    df = comparison.summary()
    for _, part in df.groupby("scenario"):
        order = part.sort_values("tracking_rmse")
        assert list(order["rank"]) == sorted(order["rank"]) and order["rank"].iloc[0] == 1
        assert np.all(part["tracking_rmse_ci_low"] <= part["tracking_rmse"]) and np.all(part["tracking_rmse"] <= part["tracking_rmse_ci_high"])


def test_the_files_and_figures(comparison, tmp_path):
    import matplotlib.image

    written = comparison.save(tmp_path)
    names = {p.name for p in written}
    assert {"summary.csv", "runs.csv", "table.md", "tracking_rmse.png", "ranks.png", "paths.png"} <= names
    for p in written:
        if p.suffix == ".png":
            assert matplotlib.image.imread(p).shape[0] > 100
    text = (tmp_path / "table.md").read_text()
    for name in ("line-clean", "line-kicked", "eight-clean", "eight-kicked", "Per condition, over the paths: mean rank / tracking_rmse (m)"):
        assert f"## {name}" in text
    import pandas as pd

    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == len(comparison.cells) * 3 and set(runs.run) == {0, 1, 2}


def test_the_standard_suite_takes_every_filter_type():
    suite = load_suite("standard")
    assert [p.name for p in suite.paths] == ["line", "circle", "ellipse", "figure-eight"]
    assert [c.name for c in suite.conditions] == ["clean", "noisy", "mismatched", "kicked"]
    assert suite.filters == FilterConfig.TYPES
    n_filters = len(FilterConfig.TYPES)
    assert len(suite.cells()) == 4 * len(suite.controllers) * (1 + 3 * n_filters)
    assert {c.scenario.controller.type for c in suite.cells()} == {"backstepping", "bioinspired", "sliding_mode", "feedback_linearization", "mpc"}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('rank_by = "tracking_rmse"', 'rank_by = "speed"'), r"rank_by must be one of the suite's metrics"),
        (('filters = ["none", "ukf"]', 'filters = ["none", "kalman"]'), r"filters: 'kalman' is not a filter type"),
        (('runs = 3', 'runs = 0'), r"runs must be an integer >= 1"),
        (('name = "tiny"', 'name = "tiny"\ncolour = "red"'), r"colour is not a known key"),
        (('scenario = "line-4"', 'scenario = "line-4"\nspeed = 2'), r"path\[0\]\.speed is not a known key"),
        (('"disturbance.kick_time" = 0.3', '"disturbance.kick_time" = 5.0'), r"scenario 'line-kicked, bs, filter none': disturbance\.kick_time must not exceed T"),
    ],
)
def test_bad_suites_are_refused_with_the_key(tiny, tmp_path, change, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace(*change))
    with pytest.raises(ValueError, match=message) as info:
        load_suite(bad)
    assert "suite file" in str(info.value)


def test_the_cli_writes_the_tables(tiny, tmp_path):
    out = subprocess.run([sys.executable, "-m", "biotrack", "compare", str(tiny), "--runs", "2", "--set", "T=0.4", "--no-figures",
                          "--out", str(tmp_path), "--set", "disturbance.kick_time=0.2"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "mean rank" in out.stdout and (tmp_path / "table.md").exists()
    bad = subprocess.run([sys.executable, "-m", "biotrack", "compare", "no-such-suite"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("error: suite") and "Traceback" not in bad.stderr


def test_a_suite_narrows_by_name_and_refuses_unknown_names():
    suite = load_suite("standard").subset(paths=["circle"], conditions=["clean", "kicked"], controllers=["mpc", "bioinspired"], filters=["none", "ukf"])
    cells = {(c.scenario_name, c.controller, c.filter) for c in suite.cells()}
    assert cells == {(f"circle-{k}", c, f) for k in ("clean", "kicked") for c in ("bioinspired", "mpc") for f in ("none", "ukf") if k != "clean" or f == "none"}
    with pytest.raises(ValueError, match=r"no path named 'spiral' \(there are line, circle, ellipse, figure-eight\)"):
        load_suite("standard").subset(paths=["spiral"])


def test_controllers_of_your_own_are_checked_and_named(tiny):
    from biotrack.control import SlidingMode

    suite = load_suite(tiny).with_controllers({"smc": SlidingMode()})
    assert [c.name for c in suite.controllers] == ["bs", "mpc", "smc"]
    with pytest.raises(ValueError, match="a controller named 'bs' is there already"):
        suite.with_controllers({"bs": SlidingMode()})
    with pytest.raises(ValueError, match="controller object: has no initial_state"):
        suite.with_controllers({"broken": object()})


def test_run_suite_narrows_reports_progress_and_spreads_over_processes_as_the_cli_does(tiny, comparison):
    seen = []
    narrowed = run_suite(tiny, paths=["eight"], conditions=["kicked"], filters=["ukf"], only_controllers=["bs"],
                         progress=seen.append)  # jobs=None: one process per core, spawned
    assert [(c.scenario_name, c.controller, c.filter) for c in narrowed.cells] == [("eight-kicked", "bs", "ukf")]
    assert seen == list(narrowed.cells)
    whole = {(c.scenario_name, c.controller, c.filter): m for c, m in zip(comparison.cells, comparison.per_run)}
    for name, values in narrowed.per_run[0].items():
        assert np.array_equal(values, whole["eight-kicked", "bs", "ukf"][name])
    with pytest.raises(ValueError, match=r"no condition named 'windy'"):
        run_suite(tiny, conditions=["windy"])
    with pytest.raises(ValueError, match=r"jobs must be an integer >= 1"):
        run_suite(tiny, jobs=0)


def test_one_run_gives_means_without_intervals_and_intervals_never_go_below_zero(tiny, tmp_path):
    one = run_suite(tiny, runs=1, jobs=1, paths=["line"])
    df = one.summary()
    assert df["tracking_rmse_ci_low"].isna().all() and df["tracking_rmse"].notna().all()
    one.save(tmp_path / "one")  # the figures draw without intervals
    values = np.array([0.0, 0.0, 0.0, 1.0])  # a mean of 0.25 whose t interval reaches below 0
    assert interval95(values)[1] < 0
    assert interval95(values, 0.0)[1] == 0.0
    from biotrack.analysis.metrics import Metrics, floor

    assert floor("tracking_rmse") == 0.0 and floor("peak_speed") is None
    summary = Metrics({"tracking_rmse": values, "peak_speed": values - 0.5}).summary()
    assert summary["tracking_rmse"]["ci95"][0] == 0.0 and summary["peak_speed"]["ci95"][0] < -0.5


def test_a_suite_varies_the_sensor_and_each_cell_is_its_plain_simulation(tmp_path):
    marks = "[[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], [0.5, 0.5]]"
    suite = tmp_path / "sensors.toml"
    suite.write_text(f"""name = "sensors"
runs = 3
seed = 4
metrics = ["estimation_rmse"]
rank_by = "estimation_rmse"
filters = ["ukf"]
[[controller]]
name = "bioinspired"
set = {{ "controller.type" = "bioinspired" }}
[[path]]
name = "circle"
scenario = "circle-noise"
[common]
T = 2.0
[[condition]]
name = "pose"
set = {{ "noise.R" = 1e-4 }}
[[condition]]
name = "gps"
set = {{ "sensor.type" = "position", "sensor.R" = 1e-4, "sensor.rate" = 10.0 }}
[[condition]]
name = "landmarks"
set = {{ "sensor.type" = "landmarks", "sensor.R" = [1e-4, 1e-4], "sensor.rate" = 5.0, "sensor.landmarks" = {marks} }}
""")
    comparison = run_suite(load_suite(suite), jobs=1)
    assert [c.scenario.sensor.type for c in comparison.cells] == ["pose", "position", "landmarks"]
    for cell, per_run in zip(comparison.cells, comparison.per_run):
        expected = biotrack.simulate(cell.scenario, runs=3, seed=4).metrics().per_run["estimation_rmse"]
        np.testing.assert_array_equal(per_run["estimation_rmse"], expected)
