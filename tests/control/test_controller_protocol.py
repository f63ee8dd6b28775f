"""check_controller accepts every built-in law and names the rule a broken controller breaks."""

from dataclasses import dataclass

import numpy as np
import pytest

from biotrack.control import MPC, Backstepping, Bioinspired, Controller, FeedbackLinearization, SlidingMode, check_controller


@pytest.mark.parametrize("controller", [Backstepping(), Bioinspired(), SlidingMode(), SlidingMode(switching="saturation"), FeedbackLinearization(), MPC(horizon=4)])
def test_the_built_in_laws_keep_the_protocol(controller):
    assert check_controller(controller) is controller


@dataclass(frozen=True)
class _Broken(Controller):
    flaw: str = ""
    state_size = 1

    def _command(self, error, v_d, w_d, state, dt):
        v, w = error[:, 0] + v_d, error[:, 1] + w_d
        if self.flaw == "writes":
            state[:, 0] += 1.0
        if self.flaw == "couples":
            v = v + error[:, 0].mean()
        if self.flaw == "shape":
            return v, w, state[:, :0]
        if self.flaw == "nan":
            v = v / 0.0 * 0.0
        return v, w, state + 1.0


@pytest.mark.parametrize(
    ("flaw", "message"),
    [
        ("writes", "command must not write into its inputs"),
        ("couples", "robot 0's commands differ alone and in the batch"),
        ("shape", r"command must return a state of shape \(5, 1\)"),
        ("nan", "commands must be finite for finite inputs"),
    ],
)
def test_a_broken_controller_is_refused_with_the_rule(flaw, message):
    with np.errstate(all="ignore"), pytest.raises(ValueError, match=f"controller _Broken: {message}"):
        check_controller(_Broken(flaw))
