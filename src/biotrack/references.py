"""Reference trajectories with analytic first and second derivatives.

A reference gives the desired position p_d(t) and its derivatives; from them ``sample(t)`` forms the
desired pose P_d = (x_d, y_d, theta_d), theta_d = atan2(y_d', x_d'), and the feed-forward speeds
v_d (2.57) and w_d (2.58). References depend on time only, so the simulator samples them once for
all runs.
"""

import math
from dataclasses import dataclass
from typing import Callable, ClassVar, NamedTuple

import numpy as np


class ReferenceSample(NamedTuple):
    """Desired pose (..., 3), speed v_d (...) and turn rate w_d (...) at the sampled times."""

    pose: np.ndarray
    v_d: np.ndarray
    w_d: np.ndarray


def feed_forward(vel, acc):
    """theta_d, v_d (2.57) and w_d (2.58) from the path's velocity and acceleration, shape (..., 2)."""
    xd, yd = vel[..., 0], vel[..., 1]
    xdd, ydd = acc[..., 0], acc[..., 1]
    speed2 = xd * xd + yd * yd
    if np.any(speed2 <= 0.0):
        raise ValueError("reference: the path's speed must be > 0 at every sampled time (theta_d and w_d are undefined at rest)")
    return np.arctan2(yd, xd), np.sqrt(speed2), (xd * ydd - yd * xdd) / speed2


class Reference:
    """Base of the references: subclasses give ``derivatives(t) -> (p, p', p'')``, each (..., 2)."""

    type: ClassVar[str]

    def derivatives(self, t):
        raise NotImplementedError

    def sample(self, t) -> ReferenceSample:
        t = np.asarray(t, dtype=float)
        p, vel, acc = self.derivatives(t)
        theta, v_d, w_d = feed_forward(vel, acc)
        pose = np.concatenate([p, theta[..., None]], axis=-1)
        return ReferenceSample(pose, v_d, w_d)


def _check_finite(owner, **values):
    for name, value in values.items():
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


def _check_positive(owner, **values):
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


def _point(owner, name, value):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{owner}.{name} must be a point [x, y], got {value!r}")
    _check_finite(owner, **{name: arr})
    return tuple(float(c) for c in arr)


def _on_circle(t, centre, radii, rate, phase):
    """An ellipse (a circle when the radii are equal) traversed at phase + rate * t."""
    a = phase + rate * t
    c, s = np.cos(a), np.sin(a)
    rx, ry = radii
    p = np.stack([centre[0] + rx * c, centre[1] + ry * s], axis=-1)
    vel = np.stack([-rx * rate * s, ry * rate * c], axis=-1)
    acc = np.stack([-rx * rate**2 * c, -ry * rate**2 * s], axis=-1)
    return p, vel, acc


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
        _check_positive("reference", speed=self.speed)

    def derivatives(self, t):
        direction = np.array([math.cos(self.heading), math.sin(self.heading)])
        p = np.asarray(self.start) + self.speed * t[..., None] * direction
        vel = np.broadcast_to(self.speed * direction, p.shape)
        return p, vel, np.zeros_like(p)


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
        _check_positive("reference", radius=self.radius, rate=self.rate)
        _check_finite("reference", phase=self.phase)
        if self.direction not in ("ccw", "cw"):
            raise ValueError(f"reference.direction must be 'ccw' or 'cw', got {self.direction!r}")

    def derivatives(self, t):
        sign = 1.0 if self.direction == "ccw" else -1.0
        return _on_circle(t, self.centre, (self.radius, self.radius), sign * self.rate, self.phase)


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
        _check_positive("reference", semi_axes_a=self.semi_axes[0], semi_axes_b=self.semi_axes[1], rate=self.rate)
        _check_finite("reference", phase=self.phase)

    def derivatives(self, t):
        return _on_circle(t, self.centre, self.semi_axes, self.rate, self.phase)


@dataclass(frozen=True)
class FigureEight(Reference):
    """Lemniscate of Gerono: x = cx + a sin(rate t), y = cy + a sin(rate t) cos(rate t)."""

    size: float = 2.0
    centre: tuple = (0.0, 0.0)
    rate: float = 0.5
    type: ClassVar[str] = "figure_eight"

    def __post_init__(self):
        object.__setattr__(self, "centre", _point("reference", "centre", self.centre))
        _check_positive("reference", size=self.size, rate=self.rate)

    def derivatives(self, t):
        a, r = self.size, self.rate
        s, c = np.sin(r * t), np.cos(r * t)
        s2, c2 = np.sin(2 * r * t), np.cos(2 * r * t)
        p = np.stack([self.centre[0] + a * s, self.centre[1] + 0.5 * a * s2], axis=-1)
        vel = np.stack([a * r * c, a * r * c2], axis=-1)
        acc = np.stack([-a * r * r * s, -2 * a * r * r * s2], axis=-1)
        return p, vel, acc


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
        _check_positive("reference", h=self.h)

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
