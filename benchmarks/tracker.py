"""The Tracker's asynchronous calls on each sensor kind, compiled against the objects, side by side in one
run: the median microseconds of ``update(t, z)`` (predict to t, then correct with the sample: 5 landmarks,
those in sight, or a position, or a pose) at the sensor's rate and of ``command(t)`` at every step, fed a
simulated run's readings at their own times, for a tracker of the built-in components
(each call one kernel call) and its twin through the objects (the same components, ``compiled=False``:
the path every call took before the kernels).

    python benchmarks/tracker.py [--steps 4000] [--blocks 200]

Each tracker is warmed up on the first 50 steps (compile time left out); then each call is timed, summed
over blocks of ``--steps / --blocks`` steps, and the median of the blocks' per-call times quoted (a shared
machine's pauses land in a few blocks). Each command comes half a step after its step's time.
``Tracker.step`` (pose sensor) is timed too, for what one kernel call of a whole cycle costs.
"""

import argparse
import os
import platform
import statistics
import time

import numpy as np

import biotrack

CASES = {
    "pose (circle-noise)": ("circle-noise", {}),
    "position, 10 Hz (circle-position)": ("circle-position", {}),
    "landmarks, 5 (circle-landmarks)": ("circle-landmarks", {}),
    "the same, 0.1 s late (history)": ("circle-landmarks", {"sensor.delay": 0.1}),
}


def _objects_twin(tracker):
    """The same tracker through the component objects (``compiled=False``)."""
    other = biotrack.Tracker(tracker.reference, tracker.controller, tracker.filter, tracker.covariance, tracker.dt, tracker.limits,
                             tracker.seed, None, tracker.reacquire_after, sensor=tracker.sensor, start=tracker.start, compiled=False,
                             history=tracker.history)
    assert tracker.compiled and not other.compiled
    return other


def _timed(tracker, r, z, dt, lag, steps, blocks):
    """(update us, command us): the medians over blocks of the per-call times of ``update`` with each sample
    that holds a reading (the sensor's rate: every step for the pose, 10 Hz, 5 Hz), given ``lag`` steps after
    it was taken (a late sensor's: the calls since run again), and of ``command`` at every step, half a step
    after the step's time (so that every call predicts), after 50 steps of warm-up."""
    due = np.isfinite(z.reshape(len(z), -1)).any(axis=1)
    due, z, times = np.roll(due, lag), np.roll(z, lag, axis=0), np.roll(r.time, lag)  # at step k, the sample taken at k - lag
    due[:lag] = False
    tracker.command(r.time[0])  # the filter starts at the first call: before the first reading's time
    for k in range(50):
        if due[k]:
            tracker.update(times[k], z[k])
        tracker.command(r.time[k] + 0.5 * dt)
    size = max(1, steps // blocks)
    updates, commands = [], []
    for b in range(steps // size):
        spent_update = spent_command = 0.0
        n = 0
        for k in range(50 + b * size, 50 + (b + 1) * size):
            t = r.time[k]
            t0 = time.perf_counter()
            if due[k]:
                tracker.update(times[k], z[k])
                n += 1
            t1 = time.perf_counter()
            tracker.command(t + 0.5 * dt)
            spent_update, spent_command = spent_update + (t1 - t0 if due[k] else 0.0), spent_command + time.perf_counter() - t1
        if n:
            updates.append(spent_update / n)
        commands.append(spent_command / size)
    return statistics.median(updates) * 1e6, statistics.median(commands) * 1e6


def measure(name, keys, steps, blocks):
    """{"compiled": (update us, command us), "objects": (...)} on the scenario's readings."""
    sc = biotrack.load_scenario(name, keys)
    lag = round(sc.sensor.delay / sc.dt)
    r = biotrack.simulate(biotrack.load_scenario(name, {**keys, "T": (steps + 51 + lag) * sc.dt}), runs=[0])
    z = r.readings[0] if r.readings is not None else r.measurement[0]
    compiled = biotrack.Tracker.from_scenario(sc)
    objects = _objects_twin(compiled)
    return {label: _timed(tracker, r, z, sc.dt, lag, steps, blocks) for label, tracker in (("compiled", compiled), ("objects", objects))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--blocks", type=int, default=200)
    args = parser.parse_args()
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    cpu = next((line.split(":", 1)[1].strip() for line in flags.splitlines() if line.startswith("model name")), platform.processor())
    print(f"{cpu}, {'AVX-512' if 'avx512f' in flags else 'AVX2' if 'avx2' in flags else 'no AVX2'}; "
          f"{args.steps} steps a tracker, median of {args.blocks} blocks")
    print(f"{'sensor':34s} {'update us':>10s} {'objects':>9s} {'ratio':>7s} {'command us':>11s} {'objects':>9s} {'ratio':>7s}")
    for label, (name, keys) in CASES.items():
        row = measure(name, keys, args.steps, args.blocks)
        (u, c), (uo, co) = row["compiled"], row["objects"]
        print(f"{label:34s} {u:10.2f} {uo:9.1f} {uo / u:6.0f}x {c:11.2f} {co:9.1f} {co / c:6.0f}x")
    sc = biotrack.load_scenario("circle-noise")
    r = biotrack.simulate(sc, runs=[0])
    tracker = biotrack.Tracker.from_scenario(sc)
    size = max(1, args.steps // args.blocks)
    per_block = []
    for b in range(min(args.blocks, r.steps // size)):
        t0 = time.perf_counter()
        for k in range(b * size, (b + 1) * size):
            tracker.step(r.time[k], r.measurement[0, k])
        per_block.append((time.perf_counter() - t0) / size)
    print(f"{'Tracker.step (pose), compiled':34s} {statistics.median(per_block) * 1e6:10.2f}")


if __name__ == "__main__":
    main()
