"""Speed of the closed loop on each sensor kind, side by side in one run: robot-steps per second of
``simulate_metrics`` on the thesis's circle (bioinspired law, UKF, 1000 steps) read by the thesis's pose
sensor, by a position sensor (10 Hz) and by a landmark sensor (5 landmarks, 5 Hz), each the median of
repeats after a warm-up call (compile time left out).

    python benchmarks/sensors.py [--runs 2000] [--repeats 5]

The thesis's sensor runs in the compiled loop (SIMD lanes); the others through the loop over steps, whose
time is mostly Python's per step. To compare like with like, the pose sensor is also timed through the loop
over steps (``sensor.rate`` set to every step's rate, which takes the sensors' own path and reads the same
pose every step). The ratios are against the compiled pose sensor.
"""

import argparse
import os
import platform

import biotrack
from timing import median_time  # benchmarks/timing.py

CASES = {
    "pose (compiled loop)": ("circle-noise", {}),
    "pose (loop over steps)": ("circle-noise", {"sensor.rate": 100.0}),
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
    base = rates["pose (compiled loop)"]
    print(f"{'sensor':26s} {'robot-steps/s':>14s} {'of the compiled pose':>21s}")
    for label, rate in rates.items():
        print(f"{label:26s} {rate:14.3g} {rate / base:20.4f}x")


if __name__ == "__main__":
    main()
