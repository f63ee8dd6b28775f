"""A short soak (the full million steps is ``benchmarks/soak.py``, quoted in the README): the same checks over
2 x 10^5 closed-loop steps (2000 s) on the noisy circle, UKF and EKF."""

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("soak", Path(__file__).parents[2] / "benchmarks" / "soak.py")
soak = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(soak)


@pytest.mark.parametrize("filter_type", ["ukf", "ekf"])
def test_two_hundred_thousand_steps_keep_P_symmetric_positive_definite_and_finite(filter_type):
    report = soak.soak(2 * 10**5, filter_type, seed=3)
    assert report["steps"] == 2 * 10**5
    assert report["finite"] and report["repaired_steps"] == 0
    assert report["worst_relative_asymmetry"] <= 1e-12
    assert report["smallest_eigenvalue"] > 0
    assert report["estimation_rmse"] < 0.01 and report["heading_rmse"] < 0.01  # and it still tracks
    assert report["ok"]
