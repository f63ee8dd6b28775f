"""Speed of the closed loop on each sensor kind, side by side in one run: robot-steps per second of
``simulate_metrics`` on the thesis's circle (bioinspired law, UKF, 1000 steps) read by the thesis's pose
sensor, by a position sensor (10 Hz) and by a landmark sensor (5 landmarks, 5 Hz; on time, and 0.1 s
late), each the median of repeats after a warm-up call (compile time left out), all in the compiled loop.

    python benchmarks/sensors.py [--runs 2000] [--repeats 5] [--baseline SRC]

The thesis's sensor takes the loop's branch-free step (predict and update in SIMD lanes); every other
sensor the prediction in lanes and, at the steps it reads, each lane's readings one after the other. The
pose read every step through that second path is timed too, for what the path itself costs. A late
sensor's filter predicts lane by lane: its lagged belief and its estimate one step on each step, and at
each sample that arrives the lagged belief again through the inputs since (d + 1 predictions, d = 10 at
0.1 s). The ratios are against the thesis's sensor. Each cell
runs in a process of its own; ``--baseline SRC`` (the ``src`` folder of another checkout, e.g. ``git
archive COMMIT src | tar -x -C DIR``) times the thesis's sensor there too, in turn with this checkout's,
for what the sensors cost the thesis's loop.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import biotrack
from timing import median_time  # benchmarks/timing.py

CASES = {
    "pose (the thesis's)": ("circle-noise", {}),
    "pose, the sensors' path": ("circle-noise", {"sensor.rate": 100.0}),
    "position, 10 Hz": ("circle-position", {}),
    "landmarks, 5 at 5 Hz": ("circle-landmarks", {}),
    "landmarks, 5 at 5 Hz, 0.1 s late": ("circle-landmarks", {"sensor.delay": 0.1}),
}


def _cell(name, overrides, runs, repeats):
    """Robot-steps per second of ``simulate_metrics`` on the scenario, in this process."""
    sc = biotrack.load_scenario(name, overrides)
    seconds = median_time(lambda: biotrack.simulate_metrics(sc, runs=runs), repeats)
    return runs * sc.steps / seconds


def _apart(label, runs, repeats, src=None):
    """``_cell`` of a case in a fresh process (``src``: another checkout's biotrack)."""
    env = dict(os.environ)
    if src:
        env["PYTHONPATH"] = str(Path(src).resolve())
    name, overrides = CASES[label]
    code = (f"import sys, json; sys.path.insert(0, {str(Path(__file__).parent)!r}); import sensors; "
            f"print(json.dumps(sensors._cell({name!r}, {overrides!r}, {runs}, {repeats})))")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{label} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", help="the src folder of another biotrack checkout, its thesis's sensor timed beside this one's")
    args = parser.parse_args()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), platform.processor()) \
        if os.path.exists("/proc/cpuinfo") else platform.processor()
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    print(f"{cpu}, {'AVX-512' if 'avx512f' in flags else 'AVX2' if 'avx2' in flags else 'no AVX2'}, "
          f"{len(os.sched_getaffinity(0))} cores; {args.runs} runs x 1000 steps, median of {args.repeats}, each cell a process of its own")
    rates = {label: _apart(label, args.runs, args.repeats) for label in CASES}
    if args.baseline:
        rates["pose (the thesis's), --baseline"] = _apart("pose (the thesis's)", args.runs, args.repeats, args.baseline)
        rates["pose (the thesis's), again"] = _apart("pose (the thesis's)", args.runs, args.repeats)
    base = rates["pose (the thesis's)"]
    print(f"{'sensor':34s} {'robot-steps/s':>14s} {'of the thesis sensor':>21s}")
    for label, rate in rates.items():
        print(f"{label:34s} {rate:14.3g} {rate / base:20.4f}x")


if __name__ == "__main__":
    main()
