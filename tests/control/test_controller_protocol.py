"""check_controller accepts every built-in law and names the rule a broken controller breaks."""

import inspect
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


def _defaults(cls):
    sig = inspect.signature(cls)
    return {k: p.default for k, p in sig.parameters.items()
            if p.default is not inspect.Parameter.empty and repr(p.default) != "<factory>"}  # a factory's is built


def test_a_key_has_one_default_wherever_it_is_read():
    """A scenario's key takes the default of the component that reads it, and components that read the
    same key agree on it (``soft_start_tau`` was 0.5 in a scenario and 0.0 in the law classes)."""
    from biotrack.estimation import AdaptiveUKF, ExtendedKalmanFilter, ParticleFilter, SigmaPoints, SmoothVariableStructureFilter, SquareRootUKF, UnscentedKalmanFilter
    from biotrack.scenario.schema import ControllerConfig, FilterConfig

    pairs = [(ControllerConfig, [Backstepping, Bioinspired, SlidingMode, FeedbackLinearization, MPC]),
             (FilterConfig, [SigmaPoints, ExtendedKalmanFilter, UnscentedKalmanFilter, SquareRootUKF, AdaptiveUKF,
                             SmoothVariableStructureFilter, ParticleFilter])]
    for config, components in pairs:
        keys = _defaults(config)
        shared = 0
        for component in components:
            for key, default in _defaults(component).items():
                if key in keys and keys[key] is not None:
                    assert default == keys[key], (config.__name__, component.__name__, key, default, keys[key])
                    shared += 1
        assert shared >= 5, config.__name__
