"""Speed of the closed loop on each sensor kind, side by side in one run: robot-steps per second of
``simulate_metrics`` on the thesis's circle (bioinspired law, UKF, 1000 steps) read by the thesis's pose
sensor, by a position sensor (10 Hz) and by a landmark sensor (5 landmarks, 5 Hz), each the median of
repeats after a warm-up call (compile time left out), all in the compiled loop.

    python benchmarks/sensors.py [--runs 2000] [--repeats 5]

The thesis's sensor takes the loop's branch-free step (predict and update in SIMD lanes); every other
sensor the prediction in lanes and, at the steps it reads, each lane's readings one after the other. The
pose read every step through that second path is timed too, for what the path itself costs. The ratios
are against the thesis's sensor.
"""

import argparse
import os
import platform

import biotrack
from timing import median_time  # benchmarks/timing.py

CASES = {
    "pose (the thesis's)": ("circle-noise", {}),
    "pose, the sensors' path": ("circle-noise", {"sensor.rate": 100.0}),
    "position, 10 Hz": ("circle-position", {}),
    "landmarks, 5 at 5 Hz": ("circle-landmarks", {}),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), platform.processor()) \
        if os.path.exists("/proc/cpuinfo") else platform.processor()
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    print(f"{cpu}, {'AVX-512' if 'avx512f' in flags else 'AVX2' if 'avx2' in flags else 'no AVX2'}, "
          f"{len(os.sched_getaffinity(0))} cores; {args.runs} runs x 1000 steps, median of {args.repeats}")
    rates = {}
    for label, (name, overrides) in CASES.items():
        sc = biotrack.load_scenario(name, overrides)
        seconds = median_time(lambda sc=sc: biotrack.simulate_metrics(sc, runs=args.runs), args.repeats)
        rates[label] = args.runs * sc.steps / seconds
    base = rates["pose (the thesis's)"]
    print(f"{'sensor':26s} {'robot-steps/s':>14s} {'of the thesis sensor':>21s}")
    for label, rate in rates.items():
        print(f"{label:26s} {rate:14.3g} {rate / base:20.4f}x")


if __name__ == "__main__":
    main()
