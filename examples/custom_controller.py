"""A controller of one's own, run as the built-in ones are: in one simulation and in a comparison.

    python examples/custom_controller.py [--quick]

Backstepping with a saturated along-track term, on the body-frame errors (2.55), written against biotrack's controller
protocol (see docs/extending.md): subclass ``biotrack.control.Controller`` and write ``_command``.
"""

import sys
from dataclasses import dataclass

import numpy as np

import biotrack
from biotrack.control import Controller, check_controller
from biotrack.studies.compare import run_suite


@dataclass(frozen=True)
class GentleBackstepping(Controller):
    """Backstepping (3.1-3.2) whose along-track term saturates: v = v_max tanh(C1 e_X / v_max) + v_d cos e_θ,
    so a large initial error no longer makes v jump (the flaw the thesis's shunting neuron answers)."""

    C1: float = 1.0
    C2: float = 4.0
    C3: float = 3.0
    v_max: float = 0.3
    soft_start_tau: float = 0.5
    state_size = 0
    state_names = ()

    def _command(self, error, v_d, w_d, state, dt):
        e_X, e_Y, e_theta = error[:, 0], error[:, 1], error[:, 2]
        v = self.v_max * np.tanh(self.C1 * e_X / self.v_max) + v_d * np.cos(e_theta)
        w = w_d + self.C2 * v_d * e_Y + self.C3 * v_d * np.sin(e_theta)
        return v, w, state


def main(quick=False):
    mine = check_controller(GentleBackstepping())  # a ValueError names the rule it breaks
    T = {"T": 3.0} if quick else {}
    shorter = {**T, "disturbance.kick_time": 1.5} if quick else None
    scenario = biotrack.load_scenario("circle-noise", {"controller.type": "backstepping", **T})
    runs = 3 if quick else 50
    plain = biotrack.simulate(scenario, runs=runs).metrics().summary()
    gentle = biotrack.simulate(scenario, runs=runs, controller=mine).metrics().summary()
    for name in ("initial_speed_jump", "peak_accel", "steady_tracking_rmse"):
        print(f"{name:20s} backstepping {plain[name]['mean']:.4g}   gentle {gentle[name]['mean']:.4g}")
    table = run_suite("examples/my-suite.toml", runs=2 if quick else None, overrides=shorter, paths=["circle"],
                      controllers={"gentle": mine}).summary()
    print(table[["scenario", "controller", "filter", "steady_tracking_rmse", "rank"]].to_string(index=False))
    return plain, gentle, table


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
