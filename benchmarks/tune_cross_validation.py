"""How well ``biotrack replay --tune`` generalises: chosen on some robots of a dataset, judged on the others.

    python benchmarks/tune_cross_validation.py DATASET [--train 3] [--samples 400] [--motion identify|search] [--json]

DATASET is a MRCLAM dataset folder (``biotrack data fetch mrclam 6 --to data``). For every way of choosing
``--train`` of its robots, ``biotrack.data.tune.tune`` chooses the UKF's settings on them and the other
robots are replayed with those settings: each split's held-out position RMSE, pooled NEES and share of
time inside the 95% ellipse, then their mean and range over the splits. ``--motion`` is the tune's: the
command scale and lag fitted by ``identify`` on the training robots and held (the default), or searched.
"""

import argparse
import itertools
import json
import platform
import time

import numpy as np

from biotrack.data import mrclam, replay
from biotrack.data.tune import MOTION, tune


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--train", type=int, default=3, help="Robots a split chooses on (the others judge).")
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--motion", choices=MOTION, default="identify")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data = mrclam.load(args.dataset)
    numbers = [r.number for r in data.robots]
    if not 1 <= args.train < len(numbers):
        raise SystemExit(f"--train must be 1 to {len(numbers) - 1} (the dataset has {len(numbers)} robots), got {args.train}")
    rows = []
    for train in itertools.combinations(numbers, args.train):
        test = [n for n in numbers if n not in train]
        start = time.perf_counter()
        chosen = tune(data, list(train), args.samples, seed=args.seed, motion=args.motion)
        m = replay.replay(data, test, [chosen.overrides]).metrics(0)["mean"]
        rows.append({"train": list(train), "test": test, "position_rmse": m["position_rmse"], "nees": m["nees"],
                     "inside_95": m["inside_95"], "seconds": time.perf_counter() - start})
        if not args.json:
            print(f"{','.join(map(str, train)):>7} -> {','.join(map(str, test)):<5} position RMSE {m['position_rmse']:.3f} m  "
                  f"NEES {m['nees']:5.2f}  inside 95% {m['inside_95']:.3f}", flush=True)
    summary = {key: {"mean": float(np.mean([r[key] for r in rows])), "min": float(np.min([r[key] for r in rows])),
                     "max": float(np.max([r[key] for r in rows]))} for key in ("position_rmse", "nees", "inside_95")}
    if args.json:
        print(json.dumps({"dataset": data.path.name, "motion": args.motion, "samples": args.samples, "splits": rows, "over_splits": summary,
                          "machine": platform.processor() or platform.machine()}))
        return
    print(f"over {len(rows)} splits ({args.motion}): " + ", ".join(f"{k} {v['mean']:.3f} ({v['min']:.3f} to {v['max']:.3f})" for k, v in summary.items()))


if __name__ == "__main__":
    main()
