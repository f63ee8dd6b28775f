"""State-space models for the filters: x' = f(x, u, dt, params), z = h(x, params).

The model functions are numba functions over 1-D arrays (a plain Python function is compiled with
``numba.njit`` when the model is built); ``F`` and ``H`` are their Jacobians, needed by the EKF and,
for a linear model, the KF. ``params`` is one float array handed to all four.
"""

from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from .._jit import jit
from ..geometry import POSE_ANGLES
from ..robot import unicycle_jacobian, unicycle_model


def _compiled(fn, name):
    if fn is None or isinstance(fn, numba.core.registry.CPUDispatcher):
        return fn
    if not callable(fn):
        raise ValueError(f"model.{name} must be a function, got {fn!r}")
    return numba.njit(fn)


@dataclass(frozen=True)
class StateSpaceModel:
    """A model of n states, m measurements and nu inputs, with the angle components of each named."""

    f: Any
    h: Any
    n: int
    m: int
    nu: int
    F: Any = None
    H: Any = None
    params: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_angles: np.ndarray = None
    meas_angles: np.ndarray = None

    def __post_init__(self):
        for name in ("n", "m", "nu"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= (0 if name == "nu" else 1)):
                raise ValueError(f"model.{name} must be a positive integer, got {value!r}")
        for name in ("f", "h", "F", "H"):
            object.__setattr__(self, name, _compiled(getattr(self, name), name))
        object.__setattr__(self, "params", np.ascontiguousarray(self.params, dtype=float).ravel())
        for name, size in (("state_angles", self.n), ("meas_angles", self.m)):
            mask = getattr(self, name)
            mask = np.zeros(size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
            if mask.shape != (size,):
                raise ValueError(f"model.{name} must have shape ({size},), got {mask.shape}")
            object.__setattr__(self, name, mask)

    @property
    def is_unicycle(self):
        """True for the thesis's motion, the Euler unicycle (2.50) on the pose, whatever the measurement:
        its prediction has kernels of its own (``_pose_kernels``)."""
        return (
            self.f is unicycle_model
            and self.F in (None, unicycle_jacobian)
            and (self.n, self.nu) == (3, 2)
            and np.array_equal(self.state_angles, POSE_ANGLES)
        )

    @property
    def is_unicycle_pose(self):
        """True for the thesis's model (``unicycle_pose_model``), which has kernels of its own (``pose``)."""
        return (
            self.is_unicycle
            and self.h is pose_measurement
            and self.m == 3
            and np.array_equal(self.meas_angles, POSE_ANGLES)
        )


@jit
def pose_measurement(x, params):
    """The sensor reads the full pose (3.14): h(x) = x."""
    return x.copy()


@jit
def pose_measurement_jacobian(x, params):
    return np.eye(x.size)


def unicycle_pose_model():
    """The thesis's model: Euler unicycle (2.50) driven by (v, w), the full pose measured."""
    return StateSpaceModel(
        f=unicycle_model,
        h=pose_measurement,
        F=unicycle_jacobian,
        H=pose_measurement_jacobian,
        n=3,
        m=3,
        nu=2,
        state_angles=POSE_ANGLES,
        meas_angles=POSE_ANGLES,
    )


# A linear model packs its matrices into params as [n, nu, m, A (n*n), B (n*nu), H (m*n)].


@jit
def _linear_parts(params):
    n, nu, m = int(params[0]), int(params[1]), int(params[2])
    a = 3 + n * n
    b = a + n * nu
    A = params[3:a].copy().reshape((n, n))
    B = params[a:b].copy().reshape((n, nu))
    H = params[b : b + m * n].copy().reshape((m, n))
    return A, B, H


@jit
def linear_f(x, u, dt, params):
    A, B, _ = _linear_parts(params)
    return A @ x + B @ u


@jit
def linear_F(x, u, dt, params):
    return _linear_parts(params)[0]


@jit
def linear_h(x, params):
    return _linear_parts(params)[2] @ x


@jit
def linear_H(x, params):
    return _linear_parts(params)[2]


def linear_model(A, B, H):
    """x' = A x + B u, z = H x (the inputs to the KF (2.17-2.23)); no angle components."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    H = np.atleast_2d(np.asarray(H, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if A.shape != (n, n):
        raise ValueError(f"model.A must be square, got shape {A.shape}")
    if H.shape[1] != n:
        raise ValueError(f"model.H must have {n} columns, got shape {H.shape}")
    m, nu = H.shape[0], B.shape[1]
    params = np.concatenate([[n, nu, m], A.ravel(), B.ravel(), H.ravel()])
    return StateSpaceModel(f=linear_f, h=linear_h, F=linear_F, H=linear_H, n=n, m=m, nu=nu, params=params)


def sensor_models(sensor):
    """One measurement model per part of a sensor's sample (a ``biotrack.sensors.SensorConfig``): the
    unicycle (2.50) with the sensor's h, its Jacobian and the angles of its reading, h's parameters the
    part's (a landmark's position); the thesis's model for the pose sensor."""
    k = sensor.kind
    if k.NAME == "pose":
        return [unicycle_pose_model()]
    return [StateSpaceModel(f=unicycle_model, h=k.h, F=unicycle_jacobian, H=k.H, n=3, m=k.SIZE, nu=2, params=params,
                            state_angles=POSE_ANGLES, meas_angles=k.ANGLES) for params in sensor.parts()]
