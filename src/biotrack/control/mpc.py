"""Nonlinear model predictive control of the unicycle over a short horizon, with limits on v and w.

At every control step the controller plans N piecewise-constant commands u_j = (v_j, w_j), each held
for ``step`` seconds, minimising over the predicted unicycle (2.50), in the robot's body frame
(robot at the origin, heading 0, the reference at the body-frame error (2.55)):

    J = sum_{j=1..N} q_position |p_j - p_dj|^2 + 2 q_heading (1 - cos(theta_j - theta_dj))
      + sum_{j=0..N-1} r_speed |u_j - (v_d, w_d)|^2 + r_rate |u_j - u_{j-1}|^2

subject to v_min <= v_j <= v_max and |w_j| <= w_max, where u_{-1} is the command applied last. The
reference is predicted by holding its speed v_d and turn rate w_d over the horizon (exact on lines and
circles). The box-constrained problem is solved by scipy's L-BFGS-B with the gradient of J from the
adjoint of the prediction (``plan_cost``, a compiled kernel), warm-started from the previous plan,
which is the controller's state; the first planned command is applied (``threadpoolctl`` keeps the
solver's BLAS on one thread, which is ~10x faster for problems this small). Each robot's problem is solved
on its own, so a run's commands do not depend on the batch it is in.
"""

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit
from ..checks import check_nonnegative, check_positive
from ..robot import unicycle_step
from .base import Controller

_blas = []  # the process's ThreadpoolController, found once (finding the libraries reads /proc)


def _one_blas_thread():
    if not _blas:
        from threadpoolctl import ThreadpoolController

        _blas.append(ThreadpoolController())
    return _blas[0].limit(limits=1, user_api="blas")


@jit
def predicted_reference(e_X, e_Y, e_theta, v_d, w_d, step, horizon):
    """Reference poses (horizon, 3) at step, 2 step, ... in the body frame, (v_d, w_d) held (exact arc)."""
    out = np.empty((horizon, 3))
    x, y, th = e_X, e_Y, e_theta
    for j in range(horizon):
        x, y, th = unicycle_step(x, y, th, v_d, w_d, step, True)
        out[j, 0], out[j, 1], out[j, 2] = x, y, th
    return out


@jit
def plan_cost(z, ref, u_prev, v_d, w_d, step, q_position, q_heading, r_speed, r_rate):
    """J of the plan z = (v_0, w_0, v_1, w_1, ...) and its gradient dJ/dz (adjoint of the prediction).

    The prediction moves along the heading at mid-step, theta_j + w_j step / 2: the unicycle (2.50)
    integrated to second order, whose chord matches the exact arc to (w step)^2 / 24.
    """
    N = ref.shape[0]
    states = np.zeros((N + 1, 3))
    for j in range(N):
        mid = states[j, 2] + 0.5 * step * z[2 * j + 1]
        states[j + 1, 0] = states[j, 0] + step * z[2 * j] * math.cos(mid)
        states[j + 1, 1] = states[j, 1] + step * z[2 * j] * math.sin(mid)
        states[j + 1, 2] = states[j, 2] + step * z[2 * j + 1]
    J = 0.0
    grad = np.zeros(2 * N)
    lam_x = lam_y = lam_th = 0.0
    for j in range(N, 0, -1):
        dx = states[j, 0] - ref[j - 1, 0]
        dy = states[j, 1] - ref[j - 1, 1]
        dth = states[j, 2] - ref[j - 1, 2]
        J += q_position * (dx * dx + dy * dy) + 2.0 * q_heading * (1.0 - math.cos(dth))
        # lambda_j = dl_j/ds_j + F_j^T lambda_{j+1}; the step couples theta_j and w_j to x, y through v_j.
        lam_x += 2.0 * q_position * dx
        lam_y += 2.0 * q_position * dy
        lam_th += 2.0 * q_heading * math.sin(dth)
        v = z[2 * (j - 1)]
        mid = states[j - 1, 2] + 0.5 * step * z[2 * (j - 1) + 1]
        c, s = math.cos(mid), math.sin(mid)
        turn = step * v * (-s * lam_x + c * lam_y)  # d(x, y)_j / d theta_(j-1), contracted with lambda
        grad[2 * (j - 1)] = step * (c * lam_x + s * lam_y)
        grad[2 * (j - 1) + 1] = step * lam_th + 0.5 * step * turn
        lam_th += turn
    prev_v, prev_w = u_prev[0], u_prev[1]
    for j in range(N):
        v, w = z[2 * j], z[2 * j + 1]
        J += r_speed * ((v - v_d) ** 2 + (w - w_d) ** 2) + r_rate * ((v - prev_v) ** 2 + (w - prev_w) ** 2)
        grad[2 * j] += 2.0 * r_speed * (v - v_d) + 2.0 * r_rate * (v - prev_v)
        grad[2 * j + 1] += 2.0 * r_speed * (w - w_d) + 2.0 * r_rate * (w - prev_w)
        if j > 0:
            grad[2 * (j - 1)] -= 2.0 * r_rate * (v - prev_v)
            grad[2 * (j - 1) + 1] -= 2.0 * r_rate * (w - prev_w)
        prev_v, prev_w = v, w
    return J, grad


@dataclass(frozen=True)
class MPC(Controller):
    """Nonlinear MPC: ``horizon`` steps of ``step`` s, limits v in [v_min, v_max], |w| <= w_max.

    Weights: ``q_position`` (1/m^2), ``q_heading``, ``r_speed`` (on the deviation from the
    feed-forward), ``r_rate`` (on the change between planned commands); ``max_iterations`` of
    L-BFGS-B per control step. The state is the previous plan, (runs, 2 horizon); it starts at rest.
    """

    horizon: int = 10
    step: float = 0.1
    v_min: float = -2.0
    v_max: float = 2.0
    w_max: float = 3.0
    q_position: float = 1.0
    q_heading: float = 0.1
    r_speed: float = 0.01
    r_rate: float = 0.01
    max_iterations: int = 50
    soft_start_tau: float = 0.5

    def __post_init__(self):
        for name, most in (("horizon", 1000), ("max_iterations", 10**6)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= most:
                raise ValueError(f"controller.{name} must be an integer >= 1 and <= {most}, got {value!r}")
        check_positive("controller", step=self.step, w_max=self.w_max, q_position=self.q_position)
        check_nonnegative("controller", q_heading=self.q_heading, r_speed=self.r_speed, r_rate=self.r_rate, soft_start_tau=self.soft_start_tau)
        if not (math.isfinite(self.v_min) and math.isfinite(self.v_max) and self.v_min < self.v_max):
            raise ValueError(f"controller.v_min must be below controller.v_max (both finite), got {self.v_min!r} and {self.v_max!r}")

    @property
    def state_size(self):
        return 2 * self.horizon

    @property
    def state_names(self):
        """The plan: v_0, w_0, v_1, w_1, ... (v_0, w_0 is the command applied)."""
        return tuple(f"{u}_{j}" for j in range(self.horizon) for u in ("v", "w"))

    @property
    def bounds(self):
        """L-BFGS-B's box: v_min <= v_j <= v_max and -w_max <= w_j <= w_max for each planned command."""
        from scipy.optimize import Bounds  # imported on first use: a run without MPC never needs scipy.optimize

        return Bounds(np.tile([self.v_min, -self.w_max], self.horizon), np.tile([self.v_max, self.w_max], self.horizon))

    def plan(self, e, v_d, w_d, previous):
        """The optimal plan (2 horizon,) for one robot's error e (3,), warm-started from ``previous``."""
        return self._plan(e, v_d, w_d, previous, self.bounds)

    def _plan(self, e, v_d, w_d, previous, bounds):
        from scipy.optimize import minimize

        ref = predicted_reference(e[0], e[1], e[2], v_d, w_d, self.step, self.horizon)
        z0 = np.clip(previous, bounds.lb, bounds.ub)
        args = (ref, previous[:2].copy(), v_d, w_d, self.step, self.q_position, self.q_heading, self.r_speed, self.r_rate)
        res = minimize(plan_cost, z0, args=args, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": self.max_iterations})
        return np.clip(res.x, bounds.lb, bounds.ub)

    def _command(self, error, v_d, w_d, state, dt):
        plans = np.empty_like(state)
        bounds = self.bounds
        # L-BFGS-B's small BLAS calls run ~10x slower when OpenBLAS spreads them over threads.
        with _one_blas_thread():
            for i in range(error.shape[0]):
                plans[i] = self._plan(error[i], v_d[i], w_d[i], state[i], bounds)
        return plans[:, 0].copy(), plans[:, 1].copy(), plans
