"""Limits on the commands a robot receives: speed |v| <= v_max, turn rate |w| <= w_max, and the rates of
change |dv/dt| <= dv_max, |dw/dt| <= dw_max, each off unless given.

One kernel applies them, after the controller and before the plant and the filter's predict, in
``simulate`` and in the online ``Tracker`` alike. Rates are taken against the previous command actually
sent, with the robot at rest (0, 0) before the first one; the command is first moved at most
``dv_max * dt`` from the previous one, then held to the bound (which keeps both, as the previous command
was inside the bound).
"""

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit, jit_inline
from ..checks import check_positive

MAX_SPEED = 1e3
"""m/s: a commanded speed beyond it is absurd for any wheeled robot; the loop stops the robot instead
(``sim.cycle.executable``)."""
MAX_TURN_RATE = 1e4
"""rad/s: a commanded turn rate beyond it is absurd; the loop stops the robot instead."""


@jit_inline
def limit_command(u, u_prev, u_max, du_max, dt):
    """One command u moved at most du_max * dt from u_prev, then held to [-u_max, u_max] (inf: no limit)."""
    reach = du_max * dt
    u = min(max(u, u_prev - reach), u_prev + reach)
    return min(max(u, -u_max), u_max)


@jit
def _limit_batch(v, w, v_prev, w_prev, bounds, dt):
    v_out, w_out = np.empty_like(v), np.empty_like(w)
    for i in range(v.size):
        v_out[i] = limit_command(v[i], v_prev[i], bounds[0], bounds[2], dt)
        w_out[i] = limit_command(w[i], w_prev[i], bounds[1], bounds[3], dt)
    return v_out, w_out


@dataclass(frozen=True)
class CommandLimits:
    """``limits``: v_max (m/s), w_max (rad/s), dv_max (m/s^2), dw_max (rad/s^2); None (the default) is no limit."""

    v_max: float = None
    w_max: float = None
    dv_max: float = None
    dw_max: float = None

    def __post_init__(self):
        given = {name: getattr(self, name) for name in ("v_max", "w_max", "dv_max", "dw_max") if getattr(self, name) is not None}
        check_positive("limits", **given)

    @property
    def active(self):
        """True when any limit is set."""
        return any(getattr(self, name) is not None for name in ("v_max", "w_max", "dv_max", "dw_max"))

    @property
    def bounds(self):
        """[v_max, w_max, dv_max, dw_max] with inf for the limits that are off."""
        return np.array([math.inf if b is None else float(b) for b in (self.v_max, self.w_max, self.dv_max, self.dw_max)])

    def apply(self, v, w, v_prev, w_prev, dt):
        """Limited commands (v, w) for batches of shape (runs,), given the previous commands and the step dt (s)."""

        def flat(a):
            return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), np.shape(v)))

        return _limit_batch(flat(v), flat(w), flat(v_prev), flat(w_prev), self.bounds, float(dt))
