"""Bioinspired backstepping control (3.5-3.10): backstepping with C1 e_X replaced by a shunting neuron."""

from dataclasses import dataclass

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from ..checks import check_nonnegative, check_positive
from ..specs import spec
from .backstepping import backstepping_law
from .base import Controller

KIND = 1
"""The compiled cycle's code for this law; its parameters are (C2, C3, A, B, D), its state v_s."""


@jit_inline
def shunting_step(v_s, e_X, A, B, D, dt):
    """One Euler step (3.10) of the Grossberg shunting neuron (3.7) driven by e_X.

    dv_s/dt = -A v_s + (B - v_s) f(e_X) - (D + v_s) g(e_X), f(e) = max(e, 0) (3.8), g(e) = max(-e, 0)
    (3.9). The exact solution never leaves [-D, B]; Euler can overshoot only when
    dt (A + |e_X|) > 1, and the state is then held to [-D, B] (never in the thesis's experiments).
    """
    f = max(e_X, 0.0)
    g = max(-e_X, 0.0)
    v_new = vmath.fma(dt, vmath.fma(-(D + v_s), g, vmath.fma(B - v_s, f, -A * v_s)), v_s)  # (3.10), products fused
    return min(max(v_new, -D), B)


@jit_inline
def bioinspired_law(e_X, e_Y, e_theta, v_d, w_d, v_s, C2, C3, A, B, D, dt):
    """(3.5) v = v_s + v_d cos e_theta, (3.6) w as backstepping; v_s is updated first, then used.

    Returns (v, w, new v_s).
    """
    v_s = shunting_step(v_s, e_X, A, B, D, dt)
    v_ff, w = backstepping_law(e_X, e_Y, e_theta, v_d, w_d, 0.0, C2, C3)
    return v_s + v_ff, w, v_s


@jit_inline
def compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, v_s, dt):
    """``bioinspired_law`` as the compiled cycle calls every law; returns (v, w, new v_s)."""
    return bioinspired_law(e_X, e_Y, e_theta, v_d, w_d, v_s, p[0], p[1], p[2], p[3], p[4], dt)


@jit
def _bioinspired_batch(error, v_d, w_d, v_s, C2, C3, A, B, D, dt):
    runs = error.shape[0]
    v = np.empty(runs)
    w = np.empty(runs)
    v_s_new = np.empty((runs, 1))
    for i in range(runs):
        v[i], w[i], v_s_new[i, 0] = bioinspired_law(
            error[i, 0], error[i, 1], error[i, 2], v_d[i], w_d[i], v_s[i, 0], C2, C3, A, B, D, dt
        )
    return v, w, v_s_new


@dataclass(frozen=True)
class Bioinspired(Controller):
    """Bioinspired backstepping: gains C2, C3 > 0 and the neuron's decay A and bounds B, D (all > 0)."""

    C2: float = 4.0
    C3: float = 3.0
    A: float = 4.0
    B: float = 3.0
    D: float = 2.0
    soft_start_tau: float = 0.5
    state_size = 1
    state_names = ("v_s",)

    def __post_init__(self):
        check_positive("controller", C2=self.C2, C3=self.C3, A=self.A, B=self.B, D=self.D)
        check_nonnegative("controller", soft_start_tau=self.soft_start_tau)

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (None for a subclass, whose law may differ)."""
        return spec(KIND, self.C2, self.C3, self.A, self.B, self.D) if type(self) is Bioinspired else None

    def _command(self, error, v_d, w_d, state, dt):
        return _bioinspired_batch(error, v_d, w_d, state, self.C2, self.C3, self.A, self.B, self.D, dt)
