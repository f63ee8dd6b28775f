"""Unicycle kinematics (2.50), wheel speeds (2.51-2.54) and the body-frame tracking error (2.55).

Poses are ``(x, y, theta)``; batch functions take arrays of shape ``(..., 3)``.
"""

from dataclasses import dataclass

import numpy as np

from . import vmath
from ._jit import jit, jit_inline
from .checks import check_positive
from .geometry import wrap_scalar


@jit_inline
def unicycle_step(x, y, theta, v, w, dt, exact_arc):
    """One step of x' = v cos(theta), y' = v sin(theta), theta' = w (2.50).

    Forward Euler (the thesis) or, with ``exact_arc``, the exact integral for (v, w) held over dt.
    Returns the new pose as a tuple; the heading is wrapped. Both are computed and one chosen (no
    branch, so that a loop over lanes vectorises with it).
    """
    s, c = vmath.sincos(theta)
    euler = euler_step(x, y, theta, c, s, v, w, dt)
    arc = exact_arc and abs(w * dt) > 1e-9
    r = v / w
    theta_new = theta + w * dt
    s_new, c_new = vmath.sincos(theta_new)
    return (vmath.select(arc, x + r * (s_new - s), euler[0]), vmath.select(arc, y - r * (c_new - c), euler[1]),
            vmath.select(arc, wrap_scalar(theta_new), euler[2]))


@jit_inline
def euler_step(x, y, theta, cos_theta, sin_theta, v, w, dt):
    """The forward Euler step of (2.50) given cos and sin of the heading (callers may have them already)."""
    vdt = v * dt
    return vmath.fma(vdt, cos_theta, x), vmath.fma(vdt, sin_theta, y), wrap_scalar(vmath.fma(w, dt, theta))


@jit
def unicycle_model(p, u, dt, params):
    """The unicycle as a filter's process model f(x, u, dt, params): forward Euler, params unused."""
    x, y, th = unicycle_step(p[0], p[1], p[2], u[0], u[1], dt, False)
    return np.array([x, y, th])


@jit
def unicycle_jacobian(p, u, dt, params):
    """d f / d x of the Euler unicycle, for the EKF (2.27)."""
    F = np.eye(3)
    F[0, 2] = -u[0] * dt * vmath.sin(p[2])
    F[1, 2] = u[0] * dt * vmath.cos(p[2])
    return F


@jit_inline
def body_error(x_d, y_d, theta_d, x, y, theta):
    """Tracking error in the robot's body frame (2.55): (e_X, e_Y, e_theta), e_theta wrapped."""
    s, c = vmath.sincos(theta)
    dx = x_d - x
    dy = y_d - y
    return vmath.fma(c, dx, s * dy), vmath.fma(c, dy, -s * dx), wrap_scalar(theta_d - theta)


@jit
def _step_batch(pose, v, w, dt, exact_arc):
    out = np.empty_like(pose)
    for i in range(pose.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = unicycle_step(pose[i, 0], pose[i, 1], pose[i, 2], v[i], w[i], dt, exact_arc)
    return out


@jit
def _error_batch(ref, pose):
    out = np.empty_like(pose)
    for i in range(pose.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = body_error(ref[i, 0], ref[i, 1], ref[i, 2], pose[i, 0], pose[i, 1], pose[i, 2])
    return out


def _flat(a, n):
    a = np.asarray(a, dtype=float)
    return np.ascontiguousarray(a.reshape(-1, n)) if n else np.ascontiguousarray(a.reshape(-1))


def step(pose, v, w, dt, exact_arc=False):
    """Unicycle step for poses of shape (..., 3) and speeds broadcastable to (...); returns a new array."""
    pose = np.asarray(pose, dtype=float)
    batch = pose.shape[:-1]
    v = np.broadcast_to(np.asarray(v, dtype=float), batch)
    w = np.broadcast_to(np.asarray(w, dtype=float), batch)
    out = _step_batch(_flat(pose, 3), _flat(v, 0), _flat(w, 0), float(dt), bool(exact_arc))
    return out.reshape(pose.shape)


def tracking_error(reference, pose):
    """Body-frame error (2.55) of poses (..., 3) against reference poses broadcastable to them."""
    pose = np.asarray(pose, dtype=float)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), pose.shape)
    return _error_batch(_flat(ref, 3), _flat(pose, 3)).reshape(pose.shape)


@dataclass(frozen=True)
class DifferentialDrive:
    """Wheel geometry: wheel radius R and track width D_w, in metres (2.51-2.54)."""

    wheel_radius: float = 0.05
    track_width: float = 0.3

    def __post_init__(self):
        check_positive("robot", wheel_radius=self.wheel_radius, track_width=self.track_width)

    def wheel_speeds(self, v, w):
        """(v, w) -> wheel angular speeds (w_L, w_R) in rad/s (2.51-2.52)."""
        v = np.asarray(v, dtype=float)
        w = np.asarray(w, dtype=float)
        half = 0.5 * self.track_width * w
        return (v - half) / self.wheel_radius, (v + half) / self.wheel_radius

    def body_speeds(self, w_left, w_right):
        """Wheel angular speeds -> (v, w) (2.53-2.54, with the thesis's v_L + v_R typo fixed)."""
        v_left = np.asarray(w_left, dtype=float) * self.wheel_radius
        v_right = np.asarray(w_right, dtype=float) * self.wheel_radius
        return 0.5 * (v_left + v_right), (v_right - v_left) / self.track_width
