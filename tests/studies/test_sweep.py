"""Sweeps on real Dask clusters on 127.0.0.1: rows equal the serial in-process run, whatever the chunk
and the cluster; a SIGKILLed sweep resumes to the same rows; the design is scipy's; bad sweep files
are refused where they enter."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

import biotrack
from conftest import require

distributed = require("distributed", "sweep")
require("pyarrow", "sweep")

from biotrack.studies import sweep as sw  # noqa: E402

SMALL = """
name = "small"
scenario = ["line-noise", "circle-noise"]
runs = 40
seed = 3
{chunk}

[common]
T = 2.0

[grid]
controller.B = [2.0, 3.5]

[lhs]
n = 3
design_seed = 5
controller.A = [1.0, 8.0]
"""

# long enough (2 workers, about 2 s of work) for a kill to land while parts are still being written
LONG = """
name = "long"
scenario = "line-noise"
runs = 2000
seed = 11
chunk = 250

[grid]
controller.B = [2.0, 3.0, 4.0, 5.0]
controller.D = [1.0, 2.0, 3.0]
"""

WAIT = 300  # s: a worker may have to compile the kernels first (20-100 s on a busy machine)


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def serial(sweep):
    """The rows a sweep must give, from simulate_metrics in this process, point after point."""
    rows = []
    for p in sweep.points:
        sc = biotrack.load_scenario(p.scenario, {**sweep.common, **p.settings})
        per_run = biotrack.simulate_metrics(sc, runs=sweep.runs, seed=sweep.seed).per_run
        rows.append((p, per_run))
    return rows


def assert_rows_equal(frame, expected, sweep):
    assert list(frame.columns[:3]) == ["point", "run", "scenario"]
    assert list(frame.columns[3 : 3 + len(sweep.keys)]) == list(sweep.keys)
    assert len(frame) == len(sweep.points) * sweep.runs
    assert not frame.duplicated(["point", "run"]).any()
    for p, per_run in expected:
        rows = frame[frame.point == p.id]
        np.testing.assert_array_equal(rows.run.to_numpy(), np.arange(sweep.runs))
        assert set(rows.scenario) == {p.scenario}
        for key in sweep.keys:
            assert set(rows[key]) == {p.settings[key]}
        assert set(per_run) <= set(frame.columns)
        for name, values in per_run.items():
            np.testing.assert_array_equal(rows[name].to_numpy(), values, err_msg=f"point {p.id} {name}")


def run_cli(*args, timeout=WAIT):
    return subprocess.run([sys.executable, "-m", "biotrack", *map(str, args)], capture_output=True, text=True, timeout=timeout)


# ---- the design ------------------------------------------------------------------------------------


def test_design_is_scenarios_x_grid_x_latin_hypercube(tmp_path):
    from scipy.stats import qmc

    s = sw.load_sweep(write(tmp_path, SMALL.format(chunk="")))
    assert s.keys == ("controller.B", "controller.A")
    assert len(s.points) == 2 * 2 * 3
    assert [p.id for p in s.points] == list(range(12))
    assert [p.scenario for p in s.points] == ["line-noise"] * 6 + ["circle-noise"] * 6
    lhs = qmc.scale(qmc.LatinHypercube(d=1, rng=5).random(3), [1.0], [8.0])[:, 0]
    for i, p in enumerate(s.points):
        assert p.settings == {"controller.B": [2.0, 3.5][(i // 3) % 2], "controller.A": lhs[i % 3]}
        sc = s.scenario(p.id)
        assert (sc.controller.B, sc.controller.A, sc.T) == (p.settings["controller.B"], p.settings["controller.A"], 2.0)
    assert s.kinds == {"controller.B": "float", "controller.A": "float"}


def test_latin_hypercube_over_an_integer_key_takes_each_integer_once(tmp_path):
    text = 'scenario = "line-4"\nruns = 2\nseed = 0\n[common]\n"controller.type" = "mpc"\n[lhs]\nn = 8\ncontroller.horizon = [2, 9]\n'
    s = sw.load_sweep(write(tmp_path, text))
    assert sorted(p.settings["controller.horizon"] for p in s.points) == list(range(2, 10))
    assert s.kinds["controller.horizon"] == "int"


def test_random_design_is_uniform_within_bounds_and_repeatable(tmp_path):
    text = 'scenario = "line-4"\nruns = 2\nseed = 0\n[random]\nn = 200\ndesign_seed = {}\ncontroller.C2 = [1.0, 3.0]\n'
    a = [p.settings["controller.C2"] for p in sw.load_sweep(write(tmp_path, text.format(4))).points]
    b = [p.settings["controller.C2"] for p in sw.load_sweep(write(tmp_path, text.format(4))).points]
    c = [p.settings["controller.C2"] for p in sw.load_sweep(write(tmp_path, text.format(5))).points]
    assert a == b != c
    assert min(a) >= 1.0 and max(a) <= 3.0
    assert abs(np.mean(a) - 2.0) < 3 * (2 / np.sqrt(12)) / np.sqrt(200)  # within 3 standard errors of the mean


def test_dotted_and_quoted_keys_are_one_key(tmp_path):
    nested = sw.load_sweep(write(tmp_path, 'scenario = "line-4"\nruns = 2\nseed = 0\n[grid]\ncontroller.B = [2.0, 3.0]\n'))
    quoted = sw.load_sweep(write(tmp_path, 'scenario = "line-4"\nruns = 2\nseed = 0\n[grid]\n"controller.B" = [2.0, 3.0]\n'))
    assert nested.points == quoted.points and nested.digest == quoted.digest


def test_scenario_file_beside_the_sweep_file(tmp_path, monkeypatch):
    (tmp_path / "mine.toml").write_text(biotrack.load_scenario("line-4", {"T": 1.0}).to_toml())
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    monkeypatch.chdir(folder)
    s = sw.load_sweep(write(tmp_path, 'scenario = "mine.toml"\nruns = 2\nseed = 0\n[grid]\ncontroller.B = [2.0]\n'))
    assert s.scenario(0).T == 1.0


BAD = [
    ("runs = 2\nseed = 0\nscenario = 'line-4'\nbogus = 1\n", "bogus is not a known key"),
    ("seed = 0\nscenario = 'line-4'\n", "runs must be an integer >= 1"),
    ("runs = 2\nscenario = 'line-4'\n", "seed must be an integer >= 0"),
    ("runs = 2\nseed = 0\n", "scenario must name a scenario"),
    ("runs = 4\nseed = 0\nchunk = 5\nscenario = 'line-4'\n", "chunk must be an integer from 1 to runs (4)"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\ncontroller.B = 3\n", "grid.controller.B must be a non-empty list"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\ncontroller.B = [3, 3.0]\n", "grid.controller.B lists 3.0 twice"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[lhs]\ncontroller.B = [1, 2]\n", "lhs.n must be an integer >= 1"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[lhs]\nn = 2\ncontroller.B = [2, 1]\n", "lhs.controller.B must have low < high"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[random]\nn = 2\ncontroller.B = [1]\n", "random.controller.B must be [low, high]"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[random]\nn = 2\n", "random must give at least one key"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[random]\nn = 2\nA = [1, 2]\n[lhs]\nn = 2\nB = [1, 2]\n", "give [random] or [lhs], not both"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[common]\n'controller.B' = 2.0\n[grid]\ncontroller.B = [3.0]\n",
     "controller.B is set in both common and grid"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\nseed = [1, 2]\n", "grid.seed: every point runs the sweep's seed"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[lhs]\nn = 2\ncontroller.type = [1, 2]\n", "lhs.controller.type must be a numeric scenario key"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\ncontroller.B = [2.0]\n'controller.B' = [3.0]\n", "grid.controller.B is given twice"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\ncontroller.B = [2.0, -1.0]\n", "point 1 (controller.B = -1.0)"),
    ("runs = 2\nseed = 0\nscenario = 'line-4'\n[grid]\ncontroller.Bogus = [2.0]\n", "controller.Bogus is not a known key"),
    ("runs = 2\nseed = 0\nscenario = 'no-such-scenario'\n", "no such shipped scenario"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_sweep_files_are_refused_naming_the_key_and_rule(tmp_path, text, message):
    with pytest.raises(ValueError, match="^sweep file") as info:
        sw.load_sweep(write(tmp_path, text))
    assert message in str(info.value)


def test_cli_refuses_a_bad_sweep_file_with_exit_2(tmp_path):
    done = run_cli("sweep", write(tmp_path, BAD[-3][0]), "--out", tmp_path / "out")
    assert done.returncode == 2, done.stderr
    assert "error: sweep file" in done.stderr and "controller.B" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_without_the_extra_the_cli_exits_2_naming_the_install(tmp_path):
    code = "import sys; sys.modules['distributed'] = None; from biotrack.cli import main; main(sys.argv[1:])"
    done = subprocess.run([sys.executable, "-c", code, "sweep", "bioinspired-gains", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "pip install 'biotrack[sweep]'" in done.stderr and "Traceback" not in done.stderr


def test_the_shipped_sweep_loads():
    s = sw.load_sweep("bioinspired-gains")
    assert "bioinspired-gains" in sw.shipped_sweeps()
    assert s.scenarios == ("line-noise", "circle-noise")
    assert set(s.keys) == {"controller.A", "controller.B", "controller.D", "controller.C2", "controller.C3"}
    assert all(s.scenario(p.id).controller.type == "bioinspired" for p in s.points)


# ---- on a LocalCluster ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small sweep run once on a LocalCluster with chunk = runs, and its serial rows."""
    folder = tmp_path_factory.mktemp("small")
    s = sw.load_sweep(write(folder, SMALL.format(chunk="chunk = 40")))
    outcome = sw.run_sweep(s, folder / "out", workers=2)
    return s, outcome, serial(s)


def test_local_cluster_rows_equal_the_serial_run_chunk_runs(small):
    s, outcome, expected = small
    assert (outcome.parts_total, outcome.parts_written, outcome.parts_skipped, outcome.chunk) == (12, 12, 0, 40)
    assert sorted(p.name for p in (outcome.out / "parts" / "point=3").iterdir()) == ["runs=00-39.parquet"]
    assert_rows_equal(sw.load_results(outcome.out), expected, s)


def test_local_cluster_rows_equal_the_serial_run_chunk_quarter(small, tmp_path):
    s = sw.load_sweep(write(tmp_path, SMALL.format(chunk="chunk = 10")))
    outcome = sw.run_sweep(s, tmp_path / "out", workers=2)
    assert (outcome.parts_total, outcome.chunk) == (48, 10)
    assert sorted(p.name for p in (outcome.out / "parts" / "point=0").iterdir()) == [
        "runs=00-09.parquet", "runs=10-19.parquet", "runs=20-29.parquet", "runs=30-39.parquet"]
    assert not list(outcome.out.rglob("*.tmp"))
    assert_rows_equal(sw.load_results(outcome.out), small[2], s)


def test_manifest_holds_the_design_digest_and_versions(small):
    s, outcome, _ = small
    manifest = json.loads((outcome.out / "sweep.json").read_text())
    assert manifest["digest"] == s.digest and manifest["chunk"] == 40 and manifest["runs"] == 40
    assert manifest["versions"]["biotrack"] == biotrack.__version__ and manifest["versions"]["distributed"] == distributed.__version__
    assert [p["settings"] for p in manifest["points"]] == [p.settings for p in s.points]
    assert manifest["design"]["lhs"] == {"n": 3, "design_seed": 5, "controller.A": [1.0, 8.0]}
    assert set(manifest["metrics"]) == set(small[2][0][1])


def test_a_folder_is_refused_without_resume_and_for_another_sweep(small, tmp_path):
    s, outcome, _ = small
    with pytest.raises(ValueError, match="already holds a sweep: add --resume"):
        sw.run_sweep(s, outcome.out, workers=1)
    other = sw.load_sweep(write(tmp_path, SMALL.format(chunk="chunk = 20")))
    with pytest.raises(ValueError, match="made from a different sweep"):
        sw.run_sweep(other, outcome.out, workers=1, resume=True)


def test_resume_of_a_finished_sweep_writes_nothing(small):
    s, outcome, expected = small
    again = sw.run_sweep(s, outcome.out, workers=1, resume=True)
    assert (again.parts_written, again.parts_skipped) == (0, 12)
    assert_rows_equal(sw.load_results(outcome.out), expected, s)


def test_report_best_settings_and_pareto_front(small):
    s, outcome, _ = small
    summary, written = sw.write_report(outcome.out)
    names = {p.name for p in written}
    assert {"report.md", "best.csv", "pareto.csv", "points.csv", "pareto.png", "sensitivity-steady_tracking_rmse.png"} <= names
    frame = sw.load_results(outcome.out)
    means = frame.groupby("point").mean(numeric_only=True)
    for scenario in s.scenarios:
        ids = [p.id for p in s.points if p.scenario == scenario]
        m = means.loc[ids]
        best = summary.best[summary.best.scenario == scenario].set_index("metric")
        assert {"steady_tracking_rmse", "peak_speed", "tracking_rmse"} <= set(best.index)
        for metric, row in best.iterrows():
            pick = {"measurements_used": m[metric].idxmax(), "initial_speed_jump": m[metric].abs().idxmin()}.get(metric, m[metric].idxmin())
            assert row.point == pick and row["mean"] == pytest.approx(m[metric][pick], rel=1e-12)
            assert row.ci_low <= row["mean"] <= row.ci_high
            assert row.margin >= 0
        for metric in summary.constant.get(scenario, []):  # left out: the same at every point
            assert m[metric].max() - m[metric].min() <= 1e-9 * m[metric].abs().max()
        front = set(summary.pareto[summary.pareto.scenario == scenario].point)
        x, y = m.peak_speed, m.steady_tracking_rmse
        for i in ids:  # on the front exactly when no other point is at least as good on both and better on one
            dominated = ((x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))).any()
            assert (i in front) == (not dominated)
    text = (outcome.out / "report" / "report.md").read_text()
    assert "## line-noise" in text and "### Pareto front" in text and "Parts: 12 of 12." in text


def test_cli_report(small):
    done = run_cli("sweep", "report", small[1].out)
    assert done.returncode == 0, done.stderr
    assert "line-noise: best point per metric" in done.stdout and "Pareto front" in done.stdout


def test_a_sweep_without_a_design_is_one_point_a_scenario(tmp_path):
    s = sw.load_sweep(write(tmp_path, 'scenario = ["line-4", "circle-1"]\nruns = 3\nseed = 2\n[common]\nT = 1.0\n'))
    assert [p.settings for p in s.points] == [{}, {}] and s.keys == ()
    outcome = sw.run_sweep(s, tmp_path / "out", workers=1)
    frame = sw.load_results(outcome.out)
    assert list(frame.columns[:3]) == ["point", "run", "scenario"] and len(frame) == 6
    summary, written = sw.write_report(outcome.out)
    assert summary.best.empty and set(summary.pareto.point) == {0, 1}
    assert {p.name for p in written} == {"report.md", "best.csv", "pareto.csv", "points.csv", "pareto.png"}


DIVERGING = """
name = "diverging"
scenario = "line-noise"
runs = 20
seed = 0

[common]
T = 2.0
plant.type = "dynamic"

[grid]
robot.mass = [4.0, 8.0, 1000.0]
"""


def test_a_point_whose_runs_go_non_finite_is_flagged_and_never_ranked(tmp_path):
    """1000 kg on the default wheels: the dynamic plant goes NaN, which ``biotrack run`` refuses (exit 1).
    The sweep keeps the rows, flags them, says so, and the report ranks the other points only (the
    diverged point's measurement_rmse, over the steps before it went NaN, was ranked best)."""
    s = sw.load_sweep(write(tmp_path, DIVERGING))
    done = run_cli("sweep", tmp_path / "sweep.toml", "--out", tmp_path / "out", "--workers", "1")
    assert done.returncode == 0, done.stderr
    said = " ".join(done.stdout.split())
    assert "warning: 1 point(s) went non-finite in some run (point 2): flagged (diverged) and not ranked by the report" in said
    frame = sw.load_results(tmp_path / "out")
    assert frame.loc[frame.point == 2, "diverged"].all() and not frame.loc[frame.point < 2, "diverged"].any()
    assert frame.loc[frame.point == 2, "steady_tracking_rmse"].isna().all()  # the numbers as they came
    summary, _ = sw.write_report(tmp_path / "out")
    assert summary.points.set_index("point").diverged_runs.to_dict() == {0: 0, 1: 0, 2: 20}
    assert not summary.best.empty and set(summary.best.point) | set(summary.best.runner_up) <= {0, 1}
    assert "measurement_rmse" in summary.constant["line-noise"]  # the noise alone at 4 and 8 kg: once point 2's, as the lowest
    assert 2 not in set(summary.pareto.point)
    text = (tmp_path / "out" / "report" / "report.md").read_text()
    assert "### Points that went non-finite (not ranked)" in text and "| 2 | 1000 | 20 of 20 |" in text
    assert s.scenario(2).plant_config.type == "dynamic"


def test_diverged_is_the_rule_biotrack_run_fails_a_run_by():
    nan = float("nan")
    flags = sw.diverged({"tracking_rmse": [0.1, nan, 0.2, 0.3], "measurement_rmse": [nan, 0.1, 0.1, 0.1], "peak_speed": [1.0, 1.0, 1.0, float("inf")]})
    assert flags.tolist() == [False, True, False, True]  # measurement_rmse may have no value in a sound run
    assert sw.diverged({"measurement_rmse": [nan, 0.1]}).tolist() == [False, False] and sw.diverged({}).size == 0


# ---- killed and resumed ----------------------------------------------------------------------------


def test_sigkill_then_resume_gives_every_row_once_equal_to_serial(tmp_path):
    s = sw.load_sweep(write(tmp_path, LONG))
    out = tmp_path / "out"
    log = open(tmp_path / "first.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "biotrack", "sweep", tmp_path / "sweep.toml", "--out", out, "--workers", "2"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + WAIT
        while not list(out.glob("parts/*/*.parquet")):
            assert proc.poll() is None, (tmp_path / "first.log").read_text()
            assert time.monotonic() < deadline, "no part written in time"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its cluster and its workers
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail("processes of the killed sweep still run")
    written = len(list(out.glob("parts/*/*.parquet")))
    assert 0 < written < 96, "the kill must land while parts are being written"

    done = run_cli("sweep", tmp_path / "sweep.toml", "--out", out, "--workers", "2", "--resume")
    assert done.returncode == 0, done.stderr
    assert f"({written} already there)" in done.stdout
    assert "Traceback" not in done.stderr
    assert not list(out.rglob("*.tmp"))
    assert_rows_equal(sw.load_results(out), serial(s), s)


# ---- a cluster of its own: dask scheduler and dask worker processes -----------------------------------


@contextmanager
def dask_cluster(tmp_path, workers, env=None):
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (a free port the scheduler picks),
    stopped on exit."""
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    assert dask, "the dask command is missing"
    file = tmp_path / "scheduler.json"
    procs, logs = [], []

    def start(args, extra_env, name):
        logs.append(open(tmp_path / f"{name}.log", "w"))
        procs.append(subprocess.Popen([dask, *args], stdout=logs[-1], stderr=subprocess.STDOUT, env={**os.environ, **extra_env}))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(file)], {}, "scheduler")
        deadline = time.monotonic() + 60
        while not (file.is_file() and file.stat().st_size):
            assert procs[0].poll() is None and time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(workers):
            start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard"],
                  {"BIOTRACK_THREADS": "1", **(env or {})}, f"worker-{i}")
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=90)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for f in logs:
            f.close()


def test_scheduler_and_two_workers_give_the_serial_rows(small, tmp_path):
    s = small[0]
    with dask_cluster(tmp_path, 2) as address:
        done = run_cli("sweep", write(tmp_path, SMALL.format(chunk="chunk = 10")), "--scheduler", address, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert f"the cluster at {address} (2 workers)" in done.stdout
    assert "Traceback" not in done.stderr
    assert_rows_equal(sw.load_results(tmp_path / "out"), small[2], s)


def test_a_worker_with_another_biotrack_is_refused_before_anything_runs(tmp_path):
    fake = tmp_path / "other" / "biotrack"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('__version__ = "0.0.0-other"\n')
    s = sw.load_sweep(write(tmp_path, SMALL.format(chunk="")))
    with dask_cluster(tmp_path, 1, env={"PYTHONPATH": str(fake.parent)}) as address:
        with pytest.raises(sw.SweepError, match=r"workers do not run this biotrack .*has biotrack 0\.0\.0-other"):
            sw.run_sweep(s, tmp_path / "out", scheduler=address)
        with pytest.raises(ValueError, match="--workers sizes the local cluster"):
            sw.run_sweep(s, tmp_path / "out", scheduler=address, workers=2)
    assert not (tmp_path / "out").exists()
