"""Reference trajectories with analytic first and second derivatives.

A reference gives the desired position p_d(t) and its derivatives; from them ``sample(t)`` forms the
desired pose P_d = (x_d, y_d, theta_d), theta_d = atan2(y_d', x_d'), and the feed-forward speeds
v_d (2.57) and w_d (2.58). References depend on time only, so the simulator samples them once for
all runs.

The built-in paths are kernels over one time t (``derivatives_at(kind, params, t)``, with the path's
``kernel_params``), so that ``sample`` and ``derivatives`` (a loop over the times) and the online
``Tracker`` (one t per control cycle, inside its compiled step) evaluate the same code.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ._jit import jit
from .checks import check_positive


class ReferenceSample(NamedTuple):
    """Desired pose (..., 3), speed v_d (...) and turn rate w_d (...) at the sampled times."""

    pose: np.ndarray
    v_d: np.ndarray
    w_d: np.ndarray


SPEED_MESSAGE = "reference: the path's speed must be > 0 at every sampled time (theta_d and w_d are undefined at rest)"


@jit
def feed_forward_at(xd, yd, xdd, ydd):
    """theta_d, v_d (2.57) and w_d (2.58) from the path's velocity (xd, yd) and acceleration (xdd, ydd).

    At rest (v_d == 0) theta_d and w_d are undefined (w_d is NaN); callers refuse such a path.
    """
    speed2 = xd * xd + yd * yd
    return math.atan2(yd, xd), math.sqrt(speed2), (xd * ydd - yd * xdd) / speed2


@jit
def _feed_forward_batch(vel, acc):
    n = vel.shape[0]
    theta, v_d, w_d = np.empty(n), np.empty(n), np.empty(n)
    at_rest = False
    for i in range(n):
        theta[i], v_d[i], w_d[i] = feed_forward_at(vel[i, 0], vel[i, 1], acc[i, 0], acc[i, 1])
        at_rest |= v_d[i] == 0.0
    return theta, v_d, w_d, at_rest


def feed_forward(vel, acc):
    """theta_d, v_d (2.57) and w_d (2.58) from the path's velocity and acceleration, shape (..., 2)."""
    vel, acc = np.broadcast_arrays(np.asarray(vel, dtype=float), np.asarray(acc, dtype=float))
    shape = vel.shape[:-1]
    theta, v_d, w_d, at_rest = _feed_forward_batch(np.ascontiguousarray(vel.reshape(-1, 2)), np.ascontiguousarray(acc.reshape(-1, 2)))
    if at_rest:
        raise ValueError(SPEED_MESSAGE)
    return theta.reshape(shape), v_d.reshape(shape), w_d.reshape(shape)


# ---- the built-in paths, one time t at a time ------------------------------------------------------
# Each kernel takes the path's 6 parameters and t and returns (x, y, x', y', x'', y'').

LINE, ON_ELLIPSE, FIGURE_EIGHT = 0, 1, 2


@jit
def _line_at(params, t):
    """p = start + speed t (cos heading, sin heading); params (x0, y0, heading, speed, -, -)."""
    x0, y0, heading, speed = params[0], params[1], params[2], params[3]
    dx, dy = math.cos(heading), math.sin(heading)
    st = speed * t
    return x0 + st * dx, y0 + st * dy, speed * dx, speed * dy, 0.0, 0.0


@jit
def _ellipse_at(params, t):
    """An ellipse (a circle when the radii are equal) traversed at phase + rate t; params (cx, cy, rx, ry, rate, phase)."""
    cx, cy, rx, ry, rate, phase = params
    a = phase + rate * t
    c, s = math.cos(a), math.sin(a)
    rate2 = rate * rate
    return cx + rx * c, cy + ry * s, -rx * rate * s, ry * rate * c, -rx * rate2 * c, -ry * rate2 * s


@jit
def _figure_eight_at(params, t):
    """Lemniscate of Gerono x = cx + a sin(r t), y = cy + (a / 2) sin(2 r t); params (a, cx, cy, r, -, -)."""
    a, cx, cy, r = params[0], params[1], params[2], params[3]
    s, c = math.sin(r * t), math.cos(r * t)
    s2, c2 = math.sin(2 * r * t), math.cos(2 * r * t)
    return cx + a * s, cy + 0.5 * a * s2, a * r * c, a * r * c2, -a * r * r * s, -2 * a * r * r * s2


@jit
def derivatives_at(kind, params, t):
    """(x, y, x', y', x'', y'') at time t of the built-in path ``kind`` with its parameters (a 6-tuple)."""
    if kind == LINE:
        return _line_at(params, t)
    if kind == FIGURE_EIGHT:
        return _figure_eight_at(params, t)
    return _ellipse_at(params, t)


@jit
def reference_at(kind, params, t):
    """The desired pose (x_d, y_d, theta_d) and feed-forward v_d, w_d at time t (v_d == 0: at rest, refused)."""
    x, y, xd, yd, xdd, ydd = derivatives_at(kind, params, t)
    theta, v_d, w_d = feed_forward_at(xd, yd, xdd, ydd)
    return x, y, theta, v_d, w_d


@jit
def _derivatives_batch(kind, params, t):
    out = np.empty((t.size, 6))
    for i in range(t.size):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = derivatives_at(kind, params, t[i])
    return out


@jit
def _sample_batch(kind, params, t):
    pose, v_d, w_d = np.empty((t.size, 3)), np.empty(t.size), np.empty(t.size)
    at_rest = False
    for i in range(t.size):
        pose[i, 0], pose[i, 1], pose[i, 2], v_d[i], w_d[i] = reference_at(kind, params, t[i])
        at_rest |= v_d[i] == 0.0
    return pose, v_d, w_d, at_rest


class Reference:
    """Base of the references: subclasses give ``derivatives(t) -> (p, p', p'')``, each (..., 2)."""

    type: ClassVar[str]

    @property
    def kernel_params(self):
        """(kind, params) for ``derivatives_at`` when the path is built in; None for a path of its own
        (a subclass that gives its own ``derivatives``)."""
        if type(self).derivatives is not Reference.derivatives:
            return None
        return self._kernel_params()

    def _kernel_params(self):
        return None

    def derivatives(self, t):
        """(p, p', p'') at the times t, each of shape t.shape + (2,)."""
        t = np.asarray(t, dtype=float)
        compiled = self._kernel_params()
        if compiled is None:
            raise NotImplementedError("a Reference subclass gives derivatives(t)")
        kind, params = compiled
        out = _derivatives_batch(kind, params, np.ascontiguousarray(t.ravel())).reshape(t.shape + (3, 2))
        return out[..., 0, :], out[..., 1, :], out[..., 2, :]

    def sample(self, t) -> ReferenceSample:
        t = np.asarray(t, dtype=float)
        compiled = self.kernel_params
        if compiled is None:
            p, vel, acc = self.derivatives(t)
            theta, v_d, w_d = feed_forward(vel, acc)
            return ReferenceSample(np.concatenate([p, theta[..., None]], axis=-1), v_d, w_d)
        pose, v_d, w_d, at_rest = _sample_batch(*compiled, np.ascontiguousarray(t.ravel()))
        if at_rest:
            raise ValueError(SPEED_MESSAGE)
        return ReferenceSample(pose.reshape(t.shape + (3,)), v_d.reshape(t.shape), w_d.reshape(t.shape))


def _check_finite(owner, **values):
    for name, value in values.items():
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


def _point(owner, name, value):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{owner}.{name} must be a point [x, y], got {value!r}")
    _check_finite(owner, **{name: arr})
    return tuple(float(c) for c in arr)


@dataclass(frozen=True)
class Line(Reference):
    """Straight line from ``start`` along ``heading`` (rad) at ``speed`` (m/s)."""

    start: tuple = (0.0, 0.0)
    heading: float = 0.0
    speed: float = 1.0
    type: ClassVar[str] = "line"

    def __post_init__(self):
        object.__setattr__(self, "start", _point("reference", "start", self.start))
        _check_finite("reference", heading=self.heading)
        check_positive("reference", speed=self.speed)

    def _kernel_params(self):
        return LINE, (*self.start, float(self.heading), float(self.speed), 0.0, 0.0)


@dataclass(frozen=True)
class Circle(Reference):
    """Circle of ``radius`` about ``centre``, angular ``rate`` (rad/s), starting at angle ``phase``.

    ``direction`` is "ccw" or "cw"; the path speed is radius * rate.
    """

    centre: tuple = (0.0, 0.0)
    radius: float = 1.0
    rate: float = 1.0
    phase: float = 0.0
    direction: str = "ccw"
    type: ClassVar[str] = "circle"

    def __post_init__(self):
        object.__setattr__(self, "centre", _point("reference", "centre", self.centre))
        check_positive("reference", radius=self.radius, rate=self.rate)
        _check_finite("reference", phase=self.phase)
        if self.direction not in ("ccw", "cw"):
            raise ValueError(f"reference.direction must be 'ccw' or 'cw', got {self.direction!r}")

    def _kernel_params(self):
        sign = 1.0 if self.direction == "ccw" else -1.0
        return ON_ELLIPSE, (*self.centre, float(self.radius), float(self.radius), sign * self.rate, float(self.phase))


@dataclass(frozen=True)
class Ellipse(Reference):
    """Ellipse x = cx + a cos(phase + rate t), y = cy + b sin(phase + rate t); ``semi_axes`` = (a, b)."""

    semi_axes: tuple = (1.5, math.sqrt(1.5))
    centre: tuple = (0.0, 0.0)
    rate: float = 1.0
    phase: float = 0.0
    type: ClassVar[str] = "ellipse"

    def __post_init__(self):
        object.__setattr__(self, "semi_axes", _point("reference", "semi_axes", self.semi_axes))
        object.__setattr__(self, "centre", _point("reference", "centre", self.centre))
        check_positive("reference", semi_axes_a=self.semi_axes[0], semi_axes_b=self.semi_axes[1], rate=self.rate)
        _check_finite("reference", phase=self.phase)

    def _kernel_params(self):
        return ON_ELLIPSE, (*self.centre, *self.semi_axes, float(self.rate), float(self.phase))


@dataclass(frozen=True)
class FigureEight(Reference):
    """Lemniscate of Gerono: x = cx + a sin(rate t), y = cy + a sin(rate t) cos(rate t)."""

    size: float = 2.0
    centre: tuple = (0.0, 0.0)
    rate: float = 0.5
    type: ClassVar[str] = "figure_eight"

    def __post_init__(self):
        object.__setattr__(self, "centre", _point("reference", "centre", self.centre))
        check_positive("reference", size=self.size, rate=self.rate)

    def _kernel_params(self):
        return FIGURE_EIGHT, (float(self.size), *self.centre, float(self.rate), 0.0, 0.0)


@dataclass(frozen=True)
class FunctionReference(Reference):
    """A path from user functions of time: ``position(t)``, ``velocity(t)``, ``acceleration(t)``.

    Each takes an array of times and returns shape t.shape + (2,). Give the derivatives analytically;
    without them they are taken by central differences with step ``h`` (accurate to about h**2).
    """

    position: Callable
    velocity: Callable | None = None
    acceleration: Callable | None = None
    h: float = 1e-4
    type: ClassVar[str] = "function"

    def __post_init__(self):
        if not callable(self.position):
            raise ValueError("reference.position must be a callable of time")
        check_positive("reference", h=self.h)

    def _call(self, fn, t, name):
        out = np.asarray(fn(t), dtype=float)
        if out.shape != t.shape + (2,):
            raise ValueError(f"reference.{name}(t) must return shape {t.shape + (2,)}, got {out.shape}")
        return out

    def derivatives(self, t):
        p = self._call(self.position, t, "position")
        h = self.h
        if self.velocity is not None:
            vel = self._call(self.velocity, t, "velocity")
        else:
            vel = (self._call(self.position, t + h, "position") - self._call(self.position, t - h, "position")) / (2 * h)
        if self.acceleration is not None:
            acc = self._call(self.acceleration, t, "acceleration")
        elif self.velocity is not None:
            acc = (self._call(self.velocity, t + h, "velocity") - self._call(self.velocity, t - h, "velocity")) / (2 * h)
        else:
            acc = (self._call(self.position, t + h, "position") - 2 * p + self._call(self.position, t - h, "position")) / (h * h)
        return p, vel, acc


REFERENCE_TYPES = {cls.type: cls for cls in (Line, Circle, Ellipse, FigureEight)}
"""The references a scenario file can name, by ``reference.type``."""
