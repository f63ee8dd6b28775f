"""Writes closed_loop_reference.npz: the closed loop's values through the object path (the controller
and the filter as objects, a Python loop over steps calling their batch kernels), for
test_reference_values.py, which holds the compiled loop (runs in SIMD lanes) to them.

    python tests/data/make_closed_loop_reference.py tests/data/closed_loop_reference.npz

Made again when the noise's stream changed to the counter-based one (``noise.philox``); the first
values came from the loop before it was compiled.
"""
import dataclasses
import json
import sys

import numpy as np

import biotrack


def _objects(component):
    """The component as an instance of a subclass the compiled loop does not know: the objects run it."""
    twin = type("Own" + type(component).__name__, (type(component),), {})
    return twin(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component)})


VARIANTS = {f"{n}": (n, {}) for n in biotrack.shipped_scenarios() if biotrack.load_scenario(n).sensor.is_thesis}
VARIANTS.update({
    "line-noise+ekf": ("line-noise", {"filter.type": "ekf"}),
    "line-noise+backstepping": ("line-noise", {"controller.type": "backstepping"}),
    "circle-noise+merwe": ("circle-noise", {"filter.points": "merwe", "filter.alpha": 0.5, "filter.kappa": 0.0}),
    "circle-noise+exact_arc": ("circle-noise", {"robot.integrator": "exact_arc"}),
    "high-noise+none": ("high-noise", {"filter.type": "none"}),
})
RUNS = [0, 3]
EVERY = 10
out = {}
meta = {}
for key, (name, over) in VARIANTS.items():
    sc = biotrack.load_scenario(name, over)
    r = biotrack.simulate(sc, runs=RUNS, controller=_objects(sc.controller.build()), filter=_objects(sc.filter.build(sc.noise)))
    idx = np.arange(0, sc.steps + 1, EVERY)
    cidx = np.arange(0, sc.steps, EVERY)
    for f in ("true_pose", "measurement", "estimate", "covariance"):
        out[f"{key}/{f}"] = getattr(r, f)[:, idx]
    for f in ("v", "w"):
        out[f"{key}/{f}"] = getattr(r, f)[:, cidx]
    for m, vals in r.metrics().per_run.items():
        out[f"{key}/metric/{m}"] = vals
    meta[key] = {"scenario": name, "overrides": over}
np.savez_compressed(sys.argv[1], _meta=np.array(json.dumps({"runs": RUNS, "every": EVERY, "variants": meta})), **out)
