"""The interface every tracking controller follows, batched over runs."""

import math

import numpy as np

from .._jit import jit
from ..geometry import wrap_angle
from ..validation import check_time_step


@jit
def soft_start(t, tau):
    """Feed-forward scale 1 - exp(-t / tau) of the soft start (3.11); 1 when tau == 0 (no soft start)."""
    if tau <= 0.0:
        return 1.0
    return 1.0 - math.exp(-t / tau)


def check_gains(owner, **gains):
    """Raise ValueError unless every gain is a finite number > 0."""
    for name, value in gains.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


def check_nonnegative(owner, **values):
    """Raise ValueError unless every value is a finite number >= 0."""
    for name, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


class Controller:
    """A tracking law u = (v, w) from the body-frame error, batched over runs.

    ``state_size`` is the number of internal states a robot carries, named by ``state_names`` (the
    shunting neuron's "v_s" for the bioinspired law, none for backstepping); the state is an array of
    shape (runs, state_size) that ``command`` returns anew and never modifies in place.
    """

    state_size = 0
    state_names = ()
    soft_start_tau = 0.0
    max_position_error = 1e6
    """Position errors e_X, e_Y beyond +-1e6 m are taken as +-1e6 m, so that every law's command is finite
    for any finite input (no robot is that far off; a huge error from a diverged estimate must not
    become an infinite or NaN command)."""

    def initial_state(self, runs):
        return np.zeros((runs, self.state_size))

    def command(self, t, error, v_d, w_d, state, dt):
        """Commands for errors (runs, 3) and feed-forward v_d, w_d (runs,) at time t.

        Returns ``(v, w, new_state)``; the feed-forward is scaled by the soft start (3.11) when
        ``soft_start_tau`` > 0. The heading error is wrapped into (-pi, pi] and the position error held
        to ``max_position_error``.
        """
        scale = soft_start(float(t), self.soft_start_tau)
        error = np.array(error, dtype=float, order="C")  # a copy: the caller's array is not touched
        error[..., :2] = np.clip(error[..., :2], -self.max_position_error, self.max_position_error)
        error[..., 2] = wrap_angle(error[..., 2])
        v_d = np.ascontiguousarray(np.broadcast_to(v_d, error.shape[:1]), dtype=float) * scale
        w_d = np.ascontiguousarray(np.broadcast_to(w_d, error.shape[:1]), dtype=float) * scale
        return self._command(error, v_d, w_d, np.ascontiguousarray(state, dtype=float), check_time_step(dt))

    def _command(self, error, v_d, w_d, state, dt):
        raise NotImplementedError
