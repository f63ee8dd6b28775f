"""A filter run over a whole measured sequence: a robot's logged odometry or poses, offline."""

from dataclasses import dataclass

import numpy as np

from ..checks import check_covariance, check_time_step
from .state import estimate_objects


@dataclass(frozen=True)
class FilteredSequence:
    """The filter's estimates over a sequence: ``x`` (steps + 1, n), ``P`` (steps + 1, n, n) and each
    step's ``StepStatus`` code ``status`` (steps + 1,), int8 (the first, which starts the filter, USED);
    with a leading runs axis when the sequence had one."""

    x: np.ndarray
    P: np.ndarray
    status: np.ndarray

    @property
    def steps(self):
        return self.x.shape[-2] - 1


def filter_sequence(filter, z, u, dt, x0=None, P0=None, seed=0) -> FilteredSequence:
    """Run ``filter`` over the measurements z (steps + 1, m) with the commands u (steps, nu) between them.

    Step k predicts with u[k] over dt (a number of seconds, or one per step (steps,) for logged data
    with uneven timing), then corrects with z[k + 1]; z[0] starts the filter, as in ``simulate``: the
    estimate is x0 (default z[0], which then must be the full state) with covariance P0 (default the
    filter's R). A NaN component of a measurement is left out of its update. Leading axes of z and u
    are runs (each run filtered on its own, as the filters do in a batch).
    """
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    single = z.ndim == 2
    z, u = (z[None], u[None]) if single else (z, u)
    if z.ndim != 3 or z.shape[1] < 1:
        raise ValueError(f"z must have shape (steps + 1, m) or (runs, steps + 1, m), got {np.shape(z)}")
    runs, size, _ = z.shape
    if u.shape[:2] != (runs, size - 1):
        raise ValueError(f"u must hold one command per step between the measurements: shape ({size - 1}, nu), got {u.shape[-2:] if single else u.shape}")
    steps_dt = np.broadcast_to(np.asarray(dt, dtype=float), (size - 1,))
    for k, step in enumerate(steps_dt):
        check_time_step(float(step), name=f"dt[{k}]" if np.ndim(dt) else "dt")
    x0 = z[:, 0] if x0 is None else np.broadcast_to(np.asarray(x0, dtype=float), (runs, np.shape(x0)[-1]))
    if not np.all(np.isfinite(x0)):
        raise ValueError("x0 must be finite (the first measurement starts the filter unless x0 is given)")
    n = x0.shape[-1]
    if P0 is None:
        P0 = getattr(filter, "R", None)
        if P0 is None:
            P0 = np.zeros((n, n))
    P0 = check_covariance("P0", P0, n)
    belief = filter.start(np.array(x0), np.broadcast_to(P0, (runs, n, n)).copy(), seed=seed, runs=np.arange(runs))
    xs, Ps, status = [belief.x], [belief.P], [belief.status]
    for k in range(size - 1):
        belief = estimate_objects(filter, belief, u[:, k], float(steps_dt[k]), z[:, k + 1])
        xs.append(belief.x)
        Ps.append(belief.P)
        status.append(belief.status)
    x, P, s = np.stack(xs, axis=1), np.stack(Ps, axis=1), np.stack(status, axis=1).astype(np.int8)
    return FilteredSequence(x[0], P[0], s[0]) if single else FilteredSequence(x, P, s)
