"""The filter interface, batched over runs: the common part of the model-based filters and ``NoFilter``.

Every filter is a frozen record of its model and noise covariances with two pure methods,
``predict(x, P, u, dt)`` and ``update(x, P, z)``, over x of shape (runs, n) and P of shape
(runs, n, n); each returns new arrays. Q and R are covariances, i.e. *variances* on the diagonal,
as in the thesis. A loop steps them through ``start`` / ``predict_state`` / ``update_state``
(``state.py``), which filters that carry more than (x, P) (SVSF, adaptive UKF, particle filter)
override. Each filter's kernels live in its own module (``ekf``, ``ukf``, ...); the thesis's pose
model has a private specialisation of them (``_pose_kernels``).
"""

from dataclasses import dataclass, field

import numpy as np
from numba import types

from .._jit import jit
from ..checks import check_covariance, check_time_step
from ..specs import Spec
from . import _pose_kernels as pose
from .gating import gate_thresholds
from .health import MISSING, check_bad_covariance, measurement_status
from .models import StateSpaceModel, pose_measurement, pose_measurement_jacobian, unicycle_pose_model
from .state import Stepwise

flags = types.int8[::1]
"""The per-run status codes a batch kernel returns."""


@jit
def _measured(model_h, x, params):
    """h(x); a model function given as None is the thesis's pose model's (for compiled callers that name
    no function: a function passed inside compiled code could not be cached)."""
    if model_h is None:
        return pose_measurement(x, params)
    return model_h(x, params)


@jit
def _jacobian(model_H, x, params):
    """H(x), as ``_measured``."""
    if model_H is None:
        return pose_measurement_jacobian(x, params)
    return model_H(x, params)


@jit
def hold_unmeasured(x, z):
    """No filter's update: z where its components are finite, the previous x elsewhere; and the status
    (USED, PARTIAL, or MISSING when no component is finite)."""
    out = x.copy()
    used = 0
    for i in range(z.size):
        if np.isfinite(z[i]):
            out[i] = z[i]
            used += 1
    return out, (MISSING if used == 0 else measurement_status(used, z.size))



@jit
def _hold_unmeasured_batch(x, z):
    x_new, status = np.empty_like(z), np.empty(z.shape[0], dtype=np.int8)
    for i in range(z.shape[0]):
        x_new[i], status[i] = hold_unmeasured(x[i], z[i])
    return x_new, status


def _batch(name, value, shape):
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape[1:] != shape:
        raise ValueError(f"{name} must have shape (runs, {', '.join(map(str, shape))}), got {arr.shape}")
    return arr



ON_BAD_COVARIANCE = ("repair", "raise")



@dataclass(frozen=True)
class Filter(Stepwise):
    """Common part of the model-based filters: the model, its covariances and what to do with bad data.

    ``gate_probability`` (None: no gate) turns on the chi-square outlier gate: a measurement whose NIS
    exceeds the chi-square quantile of that probability for the number of finite components is refused.
    ``on_bad_covariance`` says what happens when P loses its Cholesky factor: "repair" (and warn) or
    "raise" (``BadCovarianceError``).

    ``predict`` and ``update`` return (x, P); ``predict_with_status`` and ``update_with_status`` also
    return each run's status code (``StepStatus``, int8 of shape (runs,)).
    """

    model: StateSpaceModel = field(default_factory=unicycle_pose_model)
    Q: np.ndarray = None
    R: np.ndarray = None
    gate_probability: float = None
    on_bad_covariance: str = "repair"

    def __post_init__(self):
        m = self.model
        object.__setattr__(self, "Q", check_covariance("filter.Q", 0.0 if self.Q is None else self.Q, m.n))
        if self.R is None:
            raise ValueError("filter.R is required: the measurement covariance")
        object.__setattr__(self, "R", check_covariance("filter.R", self.R, m.m, allow_singular=False))
        p = self.gate_probability
        if p is not None and not (isinstance(p, (int, float)) and not isinstance(p, bool) and 0 < p < 1):
            raise ValueError(f"filter.gate_probability must be a probability in (0, 1), got {p!r}")
        if self.on_bad_covariance not in ON_BAD_COVARIANCE:
            raise ValueError(f"filter.on_bad_covariance must be 'repair' or 'raise', got {self.on_bad_covariance!r}")
        object.__setattr__(self, "_gate", gate_thresholds(p, m.m))
        object.__setattr__(self, "_pose", m.is_unicycle_pose)  # the thesis's model: the kernels of ``pose``
        object.__setattr__(self, "_unicycle", m.is_unicycle and m.m <= 3)  # its motion: the prediction of ``pose``
        if self._unicycle:  # the parameters of the pose kernels (a UKF sets its sigma-point weights too)
            params = pose.filter_params(self.Q, self.R, self._pose_weights(), self._gate, self.on_bad_covariance == "raise")
            object.__setattr__(self, "_pose_params", params)

    def _pose_weights(self):
        """(Wm, Wc, scale) of the pose kernels: none but for the unscented filters."""
        return pose.NO_WEIGHTS

    spec = None
    """The compiled cycle's kind and parameters (``biotrack.specs``): the EKF's and the UKF's on the
    thesis's motion (its measurement the sensor's: ``sim.cycle.compiled_path`` checks the two agree); None
    for every other filter."""

    def _inputs(self, x, P, u=None, z=None):
        m = self.model
        out = [_batch("x", x, (m.n,)), _batch("P", P, (m.n, m.n))]
        if not (np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))):
            raise ValueError("x and P must be finite")
        if u is not None:
            out.append(_batch("u", u, (m.nu,)))
        if z is not None:
            out.append(_batch("z", z, (m.m,)))
        return out

    def _checked(self, step, where):
        check_bad_covariance(step[2], self.on_bad_covariance, where)
        return step

    def predict(self, x, P, u, dt):
        return self.predict_with_status(x, P, u, dt)[:2]

    def update(self, x, P, z):
        """Correct with z (runs, m); non-finite components are left out, an all-NaN row is predict only."""
        return self.update_with_status(x, P, z)[:2]

    def innovation(self, x, P, z):
        """The innovation y = z - z_hat (runs, m) and its covariance S (runs, m, m) that ``update(x, P, z)``
        corrects with; a non-finite component of z gives NaN in y (an update leaves it out, and uses the
        matching block of S). The NIS is y^T S^-1 y."""
        x, P, z = self._inputs(x, P, z=z)
        return self._innovation(x, P, z)



@dataclass(frozen=True)
class NoFilter(Stepwise):
    """No estimation: the controller sees the raw measurement (which must be the full state).

    A non-finite component of z keeps the previous value of that component (PARTIAL, or MISSING).
    """

    @property
    def spec(self):
        """The compiled cycle's kind and parameters (None for a subclass, whose steps may differ)."""
        return Spec(pose.NO_FILTER, pose.filter_params()) if type(self) is NoFilter else None

    def predict(self, x, P, u, dt):
        return self.predict_with_status(x, P, u, dt)[:2]

    def predict_with_status(self, x, P, u, dt):
        check_time_step(dt)
        return x, P, np.zeros(np.shape(x)[0], dtype=np.int8)

    def update(self, x, P, z):
        return self.update_with_status(x, P, z)[:2]

    def update_with_status(self, x, P, z):
        z = np.ascontiguousarray(z, dtype=float)
        x_new, status = _hold_unmeasured_batch(np.ascontiguousarray(np.broadcast_to(x, z.shape), dtype=float), z)
        return x_new, P, status


# The thesis's model has allocation-free kernels of its own (they repair a covariance with ``health``'s).
