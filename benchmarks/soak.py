"""Soak: a million filter steps on the noisy circle, closed loop, and the covariance checked at every one.

Runs the thesis's circle-noise experiment (Q = 1e-6, R = 1e-4, UKF in the loop) for ``--steps`` control
steps of 0.01 s in one run, then checks every stored estimate and covariance: no NaN or Inf, P symmetric
to 1e-12 relative (max |P - P^T| / max |P|), smallest eigenvalue > 0, and no step whose covariance had
to be repaired. Exits 1 if any check fails.

    python benchmarks/soak.py                      # 10^6 steps, UKF
    python benchmarks/soak.py --filter ekf --steps 200000
"""

import argparse
import sys
import time

import numpy as np

import biotrack
from biotrack.estimation import StepStatus


def soak(steps, filter_type, scenario="circle-noise", seed=0):
    sc = biotrack.load_scenario(scenario, {"filter.type": filter_type})
    sc = sc.with_overrides({"T": steps * sc.dt})
    start = time.perf_counter()
    r = biotrack.simulate(sc, seed=seed)
    elapsed = time.perf_counter() - start
    P, x = r.covariance[0], r.estimate[0]
    largest = np.abs(P).max(axis=(1, 2))
    asymmetry = np.abs(P - np.swapaxes(P, 1, 2)).max(axis=(1, 2)) / largest
    smallest = np.linalg.eigvalsh(P)[:, 0]
    repaired = int(np.count_nonzero(r.measurement_status[0] & StepStatus.REPAIRED))
    heading_error = biotrack.geometry.wrap_angle(x[:, 2] - r.true_pose[0, :, 2])
    report = {
        "steps": r.steps,
        "filter": filter_type,
        "seconds": elapsed,
        "finite": bool(np.all(np.isfinite(P)) and np.all(np.isfinite(x))),
        "worst_relative_asymmetry": float(asymmetry.max()),
        "smallest_eigenvalue": float(smallest.min()),
        "largest_eigenvalue": float(np.linalg.eigvalsh(P)[:, -1].max()),
        "repaired_steps": repaired,
        "final_position_error": float(np.hypot(*(x[-1, :2] - r.true_pose[0, -1, :2]))),
        "estimation_rmse": float(np.sqrt(np.mean(np.sum((x[:, :2] - r.true_pose[0, :, :2]) ** 2, axis=1)))),
        "heading_rmse": float(np.sqrt(np.mean(heading_error**2))),
    }
    report["ok"] = report["finite"] and report["worst_relative_asymmetry"] <= 1e-12 and report["smallest_eigenvalue"] > 0 and repaired == 0
    return report


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10**6)
    parser.add_argument("--filter", default="ukf", choices=["ukf", "ekf"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    report = soak(args.steps, args.filter, seed=args.seed)
    width = max(map(len, report))
    for key, value in report.items():
        print(f"{key:{width}s}  {value:.6g}" if isinstance(value, float) else f"{key:{width}s}  {value}")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
