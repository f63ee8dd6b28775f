"""The interface every tracking controller follows, batched over runs."""

import math

import numpy as np

from .._jit import jit, jit_inline
from ..checks import check_time_step
from ..geometry import wrap_scalar

MAX_POSITION_ERROR = 1e6
"""Position errors e_X, e_Y beyond +-1e6 m are taken as +-1e6 m, so that every law's command is finite
for any finite input (no robot is that far off; a huge error from a diverged estimate must not
become an infinite or NaN command)."""


@jit
def soft_start(t, tau):
    """Feed-forward scale 1 - exp(-t / tau) of the soft start (3.11); 1 when tau == 0 (no soft start)."""
    if tau <= 0.0:
        return 1.0
    return 1.0 - math.exp(-t / tau)


@jit_inline
def condition_error(e_X, e_Y, e_theta):
    """The error a law sees: e_X, e_Y held to +-``MAX_POSITION_ERROR``, e_theta wrapped into (-pi, pi]
    (a no-op but for headings so large that one wrap of (2.55) leaves them out of range)."""
    e_X = min(max(e_X, -MAX_POSITION_ERROR), MAX_POSITION_ERROR)
    e_Y = min(max(e_Y, -MAX_POSITION_ERROR), MAX_POSITION_ERROR)
    return e_X, e_Y, wrap_scalar(e_theta)


@jit
def _conditioned(error, v_d, w_d, scale):
    """``condition_error`` over the rows of error (runs, 3), and the feed-forward scaled by the soft start."""
    out, v_out, w_out = np.empty_like(error), np.empty_like(v_d), np.empty_like(w_d)
    for i in range(error.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = condition_error(error[i, 0], error[i, 1], error[i, 2])
        v_out[i], w_out[i] = v_d[i] * scale, w_d[i] * scale
    return out, v_out, w_out


class Controller:
    """A tracking law u = (v, w) from the body-frame error, batched over runs.

    ``state_size`` is the number of internal states a robot carries, named by ``state_names`` (the
    shunting neuron's "v_s" for the bioinspired law, none for backstepping); the state is an array of
    shape (runs, state_size) that ``command`` returns anew and never modifies in place.
    """

    state_size = 0
    state_names = ()
    soft_start_tau = 0.0
    max_position_error = MAX_POSITION_ERROR
    spec = None
    """The compiled cycle's kind and parameters (``biotrack.specs``); the built-in laws give theirs."""

    def initial_state(self, runs):
        return np.zeros((runs, self.state_size))

    def command(self, t, error, v_d, w_d, state, dt):
        """Commands for errors (runs, 3) and feed-forward v_d, w_d (runs,) at time t.

        Returns ``(v, w, new_state)``; the feed-forward is scaled by the soft start (3.11) when
        ``soft_start_tau`` > 0. The heading error is wrapped into (-pi, pi] and the position error held
        to ``max_position_error``.
        """
        scale = soft_start(float(t), self.soft_start_tau)
        error = np.ascontiguousarray(error, dtype=float)
        v_d = np.ascontiguousarray(np.broadcast_to(v_d, error.shape[:1]), dtype=float)
        w_d = np.ascontiguousarray(np.broadcast_to(w_d, error.shape[:1]), dtype=float)
        error, v_d, w_d = _conditioned(error, v_d, w_d, scale)  # new arrays: the caller's are not touched
        return self._command(error, v_d, w_d, np.ascontiguousarray(state, dtype=float), check_time_step(dt))

    def _command(self, error, v_d, w_d, state, dt):
        raise NotImplementedError
