"""Every shipped scenario (and the loop's other paths) gives the values stored from the pure-Python loop.

``data/closed_loop_reference.npz`` holds runs 0 and 3 of each scenario, every 10th step, and their
metrics, as the object path computes them (the controller and filter as objects, stepped in Python:
``data/make_closed_loop_reference.py``); the compiled loop, in SIMD lanes, must give them too.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import biotrack

DATA = np.load(Path(__file__).parents[1] / "data" / "closed_loop_reference.npz")
META = json.loads(str(DATA["_meta"]))


def test_every_shipped_scenario_on_the_thesis_sensor_is_stored():
    """The compiled cycle reads the thesis's sensor; the others run through the object path alone."""
    thesis = {name for name in biotrack.shipped_scenarios() if biotrack.load_scenario(name).sensor.is_thesis}
    assert {"line-4", "line-noise", "circle-noise", "high-noise"} <= thesis <= set(META["variants"])


@pytest.mark.parametrize("key", sorted(META["variants"]))
def test_the_loop_reproduces_the_stored_values_within_1e_12(key):
    spec = META["variants"][key]
    sc = biotrack.load_scenario(spec["scenario"], spec["overrides"])
    r = biotrack.simulate(sc, runs=META["runs"])
    every = META["every"]
    for name in ("true_pose", "measurement", "estimate", "covariance", "v", "w"):
        np.testing.assert_allclose(getattr(r, name)[:, ::every], DATA[f"{key}/{name}"], rtol=0, atol=1e-12, err_msg=name)
    for name, values in r.metrics().per_run.items():
        stored = DATA[f"{key}/metric/{name}"]
        np.testing.assert_allclose(values, stored, rtol=1e-12, atol=1e-12, err_msg=name)
