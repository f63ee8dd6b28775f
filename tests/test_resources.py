"""The memory check: a simulation too large for the machine is refused before anything is allocated,
with a message naming T, dt and the runs and pointing to the streaming mode; never a raw MemoryError."""

import time
import tracemalloc
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.runtime import resources
from biotrack.runtime.resources import ResourceError, check_memory, estimate
from biotrack.sim import simulate, simulate_metrics

CASES = [
    ("line-noise", {}, True),  # compiled loop, UKF, NEES/NIS
    ("line-4", {}, False),  # compiled loop, no filter
    ("line-noise", {"controller.type": "backstepping"}, True),  # no shunting state
    ("line-noise", {"filter.type": "svsf"}, False),  # the loop over steps
    ("line-noise", {"faults.dropout_probability": 0.1}, True),  # the loop over steps, with faults
]


def test_a_result_is_as_large_as_the_estimate_says():
    for name, overrides, _ in CASES:
        sc = biotrack.load_scenario(name, {**overrides, "T": 0.5})
        result = simulate(sc, runs=3)
        arrays = sum(v.nbytes for v in vars(result).values() if isinstance(v, np.ndarray) and v.ndim >= 2 and v.shape[0] == 3)
        assert arrays <= 3 * (sc.steps + 1) * resources.history_bytes(sc) <= 1.02 * arrays + 3 * 64


@pytest.mark.parametrize(("name", "overrides", "consistency"), CASES)
def test_the_estimate_covers_the_measured_peak_and_is_not_far_above_it(name, overrides, consistency):
    sc = biotrack.load_scenario(name, {**overrides, "T": 2.0})
    runs = 100
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        warm = simulate(sc, runs=2)  # compile first: the kernels' memory is not the run's
        warm.metrics()
        if consistency:
            warm.consistency()
        tracemalloc.start()
        result = simulate(sc, runs=runs, seed=1)
        result.metrics()
        if consistency:
            result.consistency()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    need = estimate(sc, runs, consistency=consistency)
    assert peak <= need <= 1.5 * peak, (peak, need)


def test_streaming_needs_bytes_per_run_not_per_step():
    sc = biotrack.load_scenario("line-noise")
    simulate_metrics(sc, runs=2)
    tracemalloc.start()
    simulate_metrics(sc, runs=20_000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak <= estimate(sc, 20_000, histories=False) <= 1.5 * peak


def test_too_large_a_run_is_refused_at_once_naming_t_dt_and_runs(monkeypatch):
    monkeypatch.setattr(resources, "available_memory", lambda: 8e9)  # as on an 8 GB machine, whatever this one has free
    sc = biotrack.load_scenario("line-noise", {"T": 1000.0, "dt": 1e-5})  # 1e8 steps: ~90 GB of histories
    with pytest.raises(ResourceError) as info:
        check_memory(sc, 1, available=8e9)
    message = str(info.value)
    assert "T = 1000 s" in message and "dt = 1e-05 s" in message and "runs = 1" in message
    assert "biotrack.simulate_metrics" in message and "--metrics-only" in message

    def refused():  # simulate and simulate_metrics check before allocating
        with pytest.raises(ResourceError):
            simulate(sc, runs=10**6)
        with pytest.raises(ResourceError, match="the metrics"):
            simulate_metrics(sc, runs=resources.MAX_RUNS)

    refused()  # the first time compiles what the checks call (an empty kernel cache, a busy machine): not timed
    start = time.process_time()  # CPU time, every thread's: load does not stretch it
    refused()
    assert time.process_time() - start < 2  # refused before anything runs: 1e8 steps would take minutes


def test_the_cli_refuses_with_one_line_and_exit_2():
    out = CliRunner().invoke(main, ["run", "line-noise", "--runs", "100000000", "--set", "T=100"])
    assert out.exit_code == 2, out.output
    assert out.output.startswith("error: T = 100 s at dt = 0.01 s") and "--runs = 100000000" in out.output
    assert len(out.output.strip().splitlines()) == 1
    out = CliRunner().invoke(main, ["run", "line-noise", "--runs", str(resources.MAX_RUNS + 1)])
    assert out.exit_code == 2 and "--runs" in out.output


def test_the_streaming_mode_of_the_cli_runs_what_histories_cannot():
    available = resources.available_memory()
    sc = biotrack.load_scenario("line-4", {"T": 1.0})
    runs = resources.largest_runs(sc) + 1
    if available is None or runs * 200 > available:
        pytest.skip("the machine says nothing of its memory")
    with pytest.raises(ResourceError):
        check_memory(sc, runs)
    check_memory(sc, runs, histories=False)


def test_a_memory_error_is_never_raw(monkeypatch):
    import biotrack.sim.simulation

    def out_of_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(biotrack.sim.simulation, "simulate", out_of_memory)
    out = CliRunner().invoke(main, ["run", "line-4"])
    assert out.exit_code == 1 and out.output.startswith("error: out of memory") and "Traceback" not in out.output


def test_available_memory_is_a_positive_number_on_linux():
    value = resources.available_memory()
    assert value is None or value > 0


def test_largest_runs_is_the_edge_of_what_the_check_allows():
    sc = biotrack.load_scenario("line-noise")
    for consistency in (True, False):
        n = resources.largest_runs(sc, consistency=consistency, available=8e9)
        check_memory(sc, n, consistency=consistency, available=8e9)
        with pytest.raises(ResourceError):
            check_memory(sc, n + 1, consistency=consistency, available=8e9)
    assert resources.largest_runs(sc, histories=False, available=8e9) == int(0.9 * 8e9 // resources.STREAMING_PER_RUN)
