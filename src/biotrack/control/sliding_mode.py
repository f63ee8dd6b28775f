"""Sliding-mode tracking control of the unicycle (the thesis's §2.1.2, adapted from its steering form).

The thesis's law (2.9-2.12) switches the steering angle by ``k sgn(S)`` about its desired value. For the
unicycle the same idea is written on two sliding variables of the body-frame error (2.55):

    s_X = e_X,        s_theta = e_theta + atan(c_Y e_Y).

On s_X = s_theta = 0 the robot is level with the reference and heads towards its path: the error
dynamics (2.56) give de_Y/dt = -v_d c_Y e_Y / sqrt(1 + c_Y^2 e_Y^2), so e_Y -> 0 for v_d > 0. The laws

    w = w_d + c_Y v_d sin(e_theta) / (1 + c_Y^2 e_Y^2) + K_theta s_theta + eta_theta sigma(s_theta)
    v = v_d cos(e_theta) + w e_Y + K_X s_X + eta_X sigma(s_X)

give ds_X/dt = -K_X s_X - eta_X sigma(s_X) exactly, and ds_theta/dt = -K_theta s_theta
- eta_theta sigma(s_theta) - c_Y w e_X / (1 + c_Y^2 e_Y^2), whose last term vanishes once s_X = 0: each
variable reaches zero in finite time, s_X within ln(1 + K_X |s_X(0)| / eta_X) / K_X.

``sigma`` is the sign function (2.12), sgn(0) = +1, which chatters about the surface at the control
rate (the thesis's objection to sliding mode), or the saturation s / phi clipped to [-1, 1] of a
boundary layer of width phi, its classical cure: inside the layer the law is linear and smooth.
"""

from dataclasses import dataclass

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from ..checks import check_nonnegative, check_positive
from ..specs import spec
from .base import Controller

KIND = 2
"""The compiled cycle's code for this law; its parameters are (K_X, K_theta, eta_X, eta_theta, c_Y, layer)."""

SWITCHING = ("sign", "saturation")


@jit_inline
def sliding_variables(e_X, e_Y, e_theta, c_Y):
    """The sliding variables (s_X, s_theta) = (e_X, e_theta + atan(c_Y e_Y))."""
    return e_X, e_theta + vmath.atan(c_Y * e_Y)


@jit_inline
def switching_term(s, boundary_layer):
    """sgn(s) (2.12, +1 at 0) when boundary_layer == 0, else sat(s / boundary_layer)."""
    saturated = min(max(s / boundary_layer, -1.0), 1.0)  # both computed, one chosen: no branch
    return vmath.select(boundary_layer <= 0.0, vmath.select(s >= 0.0, 1.0, -1.0), saturated)


@jit_inline
def sliding_mode_law(e_X, e_Y, e_theta, v_d, w_d, K_X, K_theta, eta_X, eta_theta, c_Y, boundary_layer):
    """(v, w) of the sliding-mode law above; boundary_layer = 0 is pure sign switching."""
    s_X, s_theta = sliding_variables(e_X, e_Y, e_theta, c_Y)
    slope = 1.0 + (c_Y * e_Y) ** 2
    sin_e, cos_e = vmath.sincos(e_theta)
    w = w_d + c_Y * v_d * sin_e / slope + K_theta * s_theta + eta_theta * switching_term(s_theta, boundary_layer)
    v = v_d * cos_e + w * e_Y + K_X * s_X + eta_X * switching_term(s_X, boundary_layer)
    return v, w


@jit_inline
def compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt):
    """``sliding_mode_law`` as the compiled cycle calls every law; returns (v, w, state)."""
    v, w = sliding_mode_law(e_X, e_Y, e_theta, v_d, w_d, p[0], p[1], p[2], p[3], p[4], p[5])
    return v, w, state


@jit
def _sliding_mode_batch(error, v_d, w_d, K_X, K_theta, eta_X, eta_theta, c_Y, boundary_layer):
    runs = error.shape[0]
    v = np.empty(runs)
    w = np.empty(runs)
    for i in range(runs):
        v[i], w[i] = sliding_mode_law(
            error[i, 0], error[i, 1], error[i, 2], v_d[i], w_d[i], K_X, K_theta, eta_X, eta_theta, c_Y, boundary_layer
        )
    return v, w


@dataclass(frozen=True)
class SlidingMode(Controller):
    """Sliding mode with linear gains K_X, K_theta, switching gains eta_X, eta_theta and surface slope c_Y.

    ``switching`` is "sign" (2.12) or "saturation" with a boundary layer of width ``boundary_layer``
    (> 0; the same width, in m for s_X and rad for s_theta).
    """

    K_X: float = 1.0
    K_theta: float = 2.0
    eta_X: float = 0.3
    eta_theta: float = 0.5
    c_Y: float = 2.0
    switching: str = "sign"
    boundary_layer: float = 0.05
    soft_start_tau: float = 0.5

    def __post_init__(self):
        check_positive("controller", eta_X=self.eta_X, eta_theta=self.eta_theta, c_Y=self.c_Y, boundary_layer=self.boundary_layer)
        check_nonnegative("controller", K_X=self.K_X, K_theta=self.K_theta, soft_start_tau=self.soft_start_tau)
        if self.switching not in SWITCHING:
            raise ValueError(f"controller.switching must be one of {', '.join(SWITCHING)}, got {self.switching!r}")

    @property
    def layer(self):
        """The boundary-layer width the kernel uses: 0 for sign switching."""
        return self.boundary_layer if self.switching == "saturation" else 0.0

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (None for a subclass, whose law may differ)."""
        if type(self) is not SlidingMode:
            return None
        return spec(KIND, self.K_X, self.K_theta, self.eta_X, self.eta_theta, self.c_Y, self.layer)

    def _command(self, error, v_d, w_d, state, dt):
        v, w = _sliding_mode_batch(error, v_d, w_d, self.K_X, self.K_theta, self.eta_X, self.eta_theta, self.c_Y, self.layer)
        return v, w, state
