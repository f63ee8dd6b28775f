"""Input-output feedback linearisation of the unicycle about a point ahead of the axle (§2.1.3).

The point p_b = (x + b cos theta, y + b sin theta), a distance b > 0 ahead of the wheel axle, moves as
dp_b/dt = M(theta) (v, w) with M = [[cos theta, -b sin theta], [sin theta, b cos theta]], invertible for
b > 0 (the decoupling matrix). The reference's point ahead, p_bd = (x_d + b cos theta_d, y_d + b sin
theta_d), moves at dp_bd/dt = v_d (cos theta_d, sin theta_d) + b w_d (-sin theta_d, cos theta_d). The law

    (v, w) = M(theta)^-1 (dp_bd/dt + K (p_bd - p_b))

makes the error of the point obey d(p_bd - p_b)/dt = -K (p_bd - p_b): a linear system, decaying as
exp(-K t) from any start. Rotated into the body frame, where M becomes diag(1, b), it reads in the
body-frame error (2.55):

    v = v_d cos e_theta - b w_d sin e_theta + K (e_X + b (cos e_theta - 1))
    w = (v_d sin e_theta + b w_d cos e_theta + K (e_Y + b sin e_theta)) / b

The heading itself is not controlled: it follows as the zero dynamics (stable while moving forward).
"""

from dataclasses import dataclass

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from ..checks import check_nonnegative, check_positive
from ..specs import spec
from .base import Controller

KIND = 3
"""The compiled cycle's code for this law; its parameters are (lookahead, point_gain)."""


@jit_inline
def point_error(e_X, e_Y, e_theta, lookahead):
    """p_bd - p_b in the robot's body frame, from the body-frame error (2.55)."""
    return e_X + lookahead * (vmath.cos(e_theta) - 1.0), e_Y + lookahead * vmath.sin(e_theta)


@jit_inline
def feedback_linearization_law(e_X, e_Y, e_theta, v_d, w_d, lookahead, K):
    """(v, w) of the linearising law above, for the point ``lookahead`` = b ahead of the axle."""
    s, c = vmath.sincos(e_theta)
    e_bX, e_bY = point_error(e_X, e_Y, e_theta, lookahead)
    v = v_d * c - lookahead * w_d * s + K * e_bX
    w = (v_d * s + lookahead * w_d * c + K * e_bY) / lookahead
    return v, w


@jit_inline
def compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt):
    """``feedback_linearization_law`` as the compiled cycle calls every law; returns (v, w, state)."""
    v, w = feedback_linearization_law(e_X, e_Y, e_theta, v_d, w_d, p[0], p[1])
    return v, w, state


@jit
def _feedback_linearization_batch(error, v_d, w_d, lookahead, K):
    runs = error.shape[0]
    v = np.empty(runs)
    w = np.empty(runs)
    for i in range(runs):
        v[i], w[i] = feedback_linearization_law(error[i, 0], error[i, 1], error[i, 2], v_d[i], w_d[i], lookahead, K)
    return v, w


@dataclass(frozen=True)
class FeedbackLinearization(Controller):
    """Feedback linearisation about the point ``lookahead`` (b, m) ahead, with error gain ``point_gain`` (K)."""

    lookahead: float = 0.2
    point_gain: float = 1.0
    soft_start_tau: float = 0.5

    def __post_init__(self):
        check_positive("controller", lookahead=self.lookahead, point_gain=self.point_gain)
        check_nonnegative("controller", soft_start_tau=self.soft_start_tau)

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (None for a subclass, whose law may differ)."""
        return spec(KIND, self.lookahead, self.point_gain) if type(self) is FeedbackLinearization else None

    def _command(self, error, v_d, w_d, state, dt):
        v, w = _feedback_linearization_batch(error, v_d, w_d, self.lookahead, self.point_gain)
        return v, w, state
