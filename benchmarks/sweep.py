"""Sweep throughput through Dask against the direct batch on the same points, in one run.

The direct batch is ``simulate_metrics(point's scenario, runs, seed)`` in this process, point after
point, its compiled loop on every core (threads). The Dask sweep is ``run_sweep`` on a LocalCluster of
one worker process per core, each on one compiled thread, writing its Parquet parts. The two alternate
``--repeats`` times; reported are medians of runs per second and their ratio (Dask / direct), with the
sweep timed from the first task submitted to the last part written, and the CPU time per run of each
(Dask: the workers' task threads and the client with its scheduler), which a busy machine disturbs
less than wall time. Cluster start and warm-up (every
worker loading the kernels and timing a batch) are timed apart, per repeat. The first repeat checks
that both give the same numbers.

    python benchmarks/sweep.py                       # the shipped bioinspired-gains, 1000 runs a point
    python benchmarks/sweep.py --runs 200 --repeats 5 my-sweep.toml
"""

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

import biotrack
from biotrack.scenario import read_document
from biotrack.studies.sweep import Sweep, load_results, run_sweep

TARGET_RATIO = 0.85
"""Dask's throughput must be at least this share of the direct batch's."""


def load(name, runs):
    """The sweep with its runs per point replaced (the design and seed as the file has them)."""
    source, doc = read_document("sweeps", "sweep", name)
    doc = {**doc, "runs": runs}
    doc.pop("chunk", None)
    return Sweep.from_dict(doc, source=source, name=doc.get("name", "sweep"), folder=os.path.dirname(str(name)) or None)


def direct(sweep):
    """Wall and CPU seconds (every thread of this process) for every point's batch here, and each
    point's metrics."""
    start, cpu = time.perf_counter(), time.process_time()
    out = [biotrack.simulate_metrics(sweep.scenario(p.id), runs=sweep.runs, seed=sweep.seed).per_run for p in sweep.points]
    return time.perf_counter() - start, time.process_time() - cpu, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", nargs="?", default="bioinspired-gains", help="a shipped sweep or a sweep file")
    parser.add_argument("--runs", type=int, default=1000, help="runs per point (default 1000)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=None, help="Dask workers (default: one per core)")
    args = parser.parse_args()
    if "BIOTRACK_THREADS" in os.environ:
        sys.exit("unset BIOTRACK_THREADS: the direct batch is to use every core")

    sweep = load(args.sweep, args.runs)
    total = len(sweep.points) * sweep.runs
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{sweep.name}: {len(sweep.points)} points x {sweep.runs} runs = {total} runs, seed {sweep.seed}")
    print(f"{platform.machine()}, {cores} cores, Python {platform.python_version()}, load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    for name in sweep.scenarios:  # compile or load the kernels before any timing
        biotrack.simulate_metrics(sweep.scenario(next(p.id for p in sweep.points if p.scenario == name)), runs=2, seed=0)

    rows = []
    for repeat in range(args.repeats):
        t_direct, cpu_direct, expected = direct(sweep)
        with tempfile.TemporaryDirectory(prefix="biotrack-sweep-bench-") as tmp:
            start = time.perf_counter()
            outcome = run_sweep(sweep, f"{tmp}/out", workers=args.workers)
            t_total = time.perf_counter() - start
            if repeat == 0:
                frame = load_results(outcome.out)
                for p, per_run in zip(sweep.points, expected):
                    rows_of = frame[frame.point == p.id]
                    for metric, values in per_run.items():
                        np.testing.assert_array_equal(rows_of[metric].to_numpy(), values)
                print(f"same numbers from both (every metric of every run); chunk {outcome.chunk} runs, "
                      f"{outcome.tasks} tasks, {outcome.workers} workers")
        cpu_dask = outcome.worker_cpu_seconds + outcome.client_cpu_seconds
        rows.append((total / t_direct, total / outcome.sweep_seconds, outcome.start_seconds, outcome.warm_up_seconds, t_total,
                     cpu_direct / total * 1e6, cpu_dask / total * 1e6))
        print(f"repeat {repeat + 1}: runs/s direct {total / t_direct:.0f}, dask {total / outcome.sweep_seconds:.0f}: "
              f"ratio {t_direct / outcome.sweep_seconds:.2f}; CPU us/run direct {rows[-1][5]:.0f}, dask {rows[-1][6]:.0f} "
              f"(client {outcome.client_cpu_seconds:.1f} s); workers busy {outcome.busy:.0%}; "
              f"start {outcome.start_seconds:.1f} s + warm-up {outcome.warm_up_seconds:.1f} s", flush=True)

    med = [statistics.median(col) for col in zip(*rows)]
    ratios = [d / r for r, d in ((row[0], row[1]) for row in rows)]
    print()
    print(f"| {'medians of ' + str(args.repeats) + ' repeats':42s} | {'value':>16s} |")
    print(f"| {'-' * 42} | {'-' * 16}:|")
    print(f"| {'direct batch, runs/s':42s} | {med[0]:16.0f} |")
    print(f"| {'Dask sweep with Parquet parts, runs/s':42s} | {med[1]:16.0f} |")
    print(f"| {'ratio Dask / direct (per repeat)':42s} | {statistics.median(ratios):8.2f} ({min(ratios):.2f}-{max(ratios):.2f}) |")
    print(f"| {'CPU per run, direct batch, us':42s} | {med[5]:16.0f} |")
    print(f"| {'CPU per run, Dask (workers + client), us':42s} | {med[6]:16.0f} |")
    print(f"| {'cluster start, s':42s} | {med[2]:16.2f} |")
    print(f"| {'warm-up (kernels loaded, timed), s':42s} | {med[3]:16.2f} |")
    print(f"| {'whole run_sweep call, s':42s} | {med[4]:16.2f} |")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    ok = statistics.median(ratios) >= TARGET_RATIO
    print(f"{'PASS' if ok else 'FAIL'}: Dask throughput {statistics.median(ratios):.0%} of the direct batch (target >= {TARGET_RATIO:.0%})")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
