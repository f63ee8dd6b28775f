"""Every controller works with every filter, all reachable by name; their keys are validated."""

import numpy as np
import pytest

import biotrack
from biotrack.scenario import ControllerConfig, FilterConfig


@pytest.mark.parametrize("filter_type", FilterConfig.TYPES)
@pytest.mark.parametrize("controller_type", ControllerConfig.TYPES)
def test_every_controller_runs_with_every_filter(controller_type, filter_type):
    sc = biotrack.load_scenario("line-noise", {"controller.type": controller_type, "filter.type": filter_type, "T": 2.0})
    r = biotrack.simulate(sc, runs=2)
    assert np.all(np.isfinite(r.v)) and np.all(np.isfinite(r.w)) and np.all(np.isfinite(r.estimate))
    error = np.hypot(*(r.true_pose[..., :2] - r.reference[:, :2]).transpose(2, 0, 1))
    assert np.all(error[:, -1] < 0.5 * error[:, 0])  # well on the way from 1.5 m


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"controller.type": "smc"}, r"controller\.type must be one of .*sliding_mode"),
        ({"controller.switching": "tanh"}, r"controller\.switching must be one of sign, saturation"),
        ({"controller.boundary_layer": 0.0}, r"controller\.boundary_layer must be a finite number > 0"),
        ({"controller.eta_theta": -1.0}, r"controller\.eta_theta must be a finite number > 0"),
        ({"controller.K_X": -1.0}, r"controller\.K_X must be a finite number >= 0"),
        ({"controller.lookahead": 0.0}, r"controller\.lookahead must be a finite number > 0"),
        ({"controller.point_gain": float("inf")}, r"controller\.point_gain must be finite"),
        ({"controller.horizon": 0}, r"controller\.horizon must be an integer >= 1"),
        ({"controller.horizon": 2.5}, r"controller\.horizon must be an integer"),
        ({"controller.v_min": 3.0}, r"controller\.v_min must be below controller\.v_max"),
        ({"controller.w_max": 0.0}, r"controller\.w_max must be a finite number > 0"),
        ({"controller.r_rate": -0.1}, r"controller\.r_rate must be a finite number >= 0"),
    ],
)
def test_bad_controller_keys_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        biotrack.load_scenario("line-noise", overrides)


def test_the_keys_round_trip_through_toml(tmp_path):
    sc = biotrack.load_scenario("circle-1", {"controller.type": "mpc", "controller.horizon": 7, "controller.switching": "saturation"})
    sc.save(tmp_path / "s.toml")
    back = biotrack.load_scenario(tmp_path / "s.toml")
    assert back == sc and back.controller.build().horizon == 7
