"""Conventional (Kanayama-type) backstepping control (3.1-3.2)."""

from dataclasses import dataclass

import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from ..checks import check_nonnegative, check_positive
from ..specs import spec
from .base import Controller

KIND = 0
"""The compiled cycle's code for this law; its parameters are (C1, C2, C3)."""


@jit_inline
def backstepping_law(e_X, e_Y, e_theta, v_d, w_d, C1, C2, C3):
    """(3.1) v = C1 e_X + v_d cos e_theta; (3.2) w = w_d + C2 v_d e_Y + C3 v_d sin e_theta."""
    s, c = vmath.sincos(e_theta)
    v = vmath.fma(C1, e_X, v_d * c)
    w = vmath.fma(C3 * v_d, s, vmath.fma(C2 * v_d, e_Y, w_d))
    return v, w


@jit_inline
def compiled_law(p, e_X, e_Y, e_theta, v_d, w_d, state, dt):
    """The law as the compiled cycle calls every law: parameters p, the conditioned error, the
    feed-forward, the law's state (unused here) and the step; returns (v, w, state)."""
    v, w = backstepping_law(e_X, e_Y, e_theta, v_d, w_d, p[0], p[1], p[2])
    return v, w, state


@jit
def _backstepping_batch(error, v_d, w_d, C1, C2, C3):
    runs = error.shape[0]
    v = np.empty(runs)
    w = np.empty(runs)
    for i in range(runs):
        v[i], w[i] = backstepping_law(error[i, 0], error[i, 1], error[i, 2], v_d[i], w_d[i], C1, C2, C3)
    return v, w


@dataclass(frozen=True)
class Backstepping(Controller):
    """Backstepping with gains C1, C2, C3 > 0; ``soft_start_tau`` (s) ramps the feed-forward (3.11)."""

    C1: float = 1.0
    C2: float = 4.0
    C3: float = 3.0
    soft_start_tau: float = 0.5

    def __post_init__(self):
        check_positive("controller", C1=self.C1, C2=self.C2, C3=self.C3)
        check_nonnegative("controller", soft_start_tau=self.soft_start_tau)

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (None for a subclass, whose law may differ)."""
        return spec(KIND, self.C1, self.C2, self.C3) if type(self) is Backstepping else None

    def _command(self, error, v_d, w_d, state, dt):
        v, w = _backstepping_batch(error, v_d, w_d, self.C1, self.C2, self.C3)
        return v, w, state
