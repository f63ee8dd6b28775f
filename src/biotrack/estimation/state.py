"""What a filter carries from one step to the next, for a batch of runs.

The KF, EKF and UKF carry only the estimate and its covariance, and their ``predict(x, P, u, dt)`` /
``update(x, P, z)`` say all they do. Some filters carry more: the SVSF its last a-posteriori
measurement error, the adaptive UKF its running Q and R estimates, the particle filter its particles.
The loop (``simulate``, ``Tracker``) therefore goes through three methods that every filter has:

    state = filt.start(x0, P0, seed=seed, runs=run_ids)
    state = filt.predict_state(state, u, dt)      # state.status: what the step did, per run
    state = filt.update_state(state, z)

where ``state`` is a ``FilterState``. ``Stepwise`` gives them to a filter by calling its
``predict_with_status`` and ``update_with_status`` and passing ``extra`` along; a filter that keeps
more overrides the ones that change it.
"""

from dataclasses import dataclass, replace

import numpy as np

from .health import USED


@dataclass(frozen=True)
class FilterState:
    """The estimate x (runs, n), its covariance P (runs, n, n), and the filter's own per-run arrays.

    ``extra`` is a tuple of arrays whose first axis is the run, laid out by the filter that made the
    state (callers pass it back unchanged). ``status`` holds each run's ``StepStatus`` code (int8,
    (runs,)) for the step that made the state (USED at the start). The methods return a new state and
    never write into one.
    """

    x: np.ndarray
    P: np.ndarray
    extra: tuple = ()
    status: np.ndarray = None

    def __post_init__(self):
        if self.status is None:
            object.__setattr__(self, "status", np.full(np.shape(self.x)[0], USED, dtype=np.int8))

    @property
    def runs(self):
        return self.x.shape[0]


def run_ids(runs, count):
    """Run indices as an int array: ``runs`` given (a list of indices), or 0 .. count - 1."""
    ids = np.arange(count) if runs is None else np.asarray(runs, dtype=np.int64).ravel()
    if ids.shape != (count,):
        raise ValueError(f"runs must name one index per run ({count}), got {ids.size}")
    return ids


class Stepwise:
    """``start`` / ``predict_state`` / ``update_state`` for a filter whose state is (x, P) alone.

    ``seed`` and ``runs`` matter to filters that draw random numbers (run i draws the same numbers
    alone as in any batch); here they are unused.
    """

    replayable = True
    """True when the whole state is (x, P), so a step can be re-run from a stored estimate and
    covariance (as ``biotrack.consistency`` does for the NIS)."""

    def start(self, x0, P0, seed=0, runs=None):
        """The state at the first measurement: estimate x0 (runs, n) with covariance P0 (runs, n, n)."""
        return FilterState(np.array(x0, dtype=float), np.array(P0, dtype=float))

    def predict_state(self, state, u, dt):
        x, P, status = self.predict_with_status(state.x, state.P, u, dt)
        return FilterState(x, P, state.extra, status)

    def update_state(self, state, z):
        x, P, status = self.update_with_status(state.x, state.P, z)
        return FilterState(x, P, state.extra, status)


def estimate_objects(filt, belief, u, dt, z):
    """The filter's half of the closed-loop cycle through its object (``sim.cycle.estimate`` is the
    compiled one): ``predict_state`` with the commands u (runs, nu) over dt, then ``update_state`` with
    z (runs, m); the status of the two steps together in the new state. A prediction that is not finite
    is returned uncorrected (the caller stops the robot)."""
    predicted = filt.predict_state(belief, u, dt)
    if not (np.all(np.isfinite(predicted.x)) and np.all(np.isfinite(predicted.P))):
        return predicted
    corrected = filt.update_state(predicted, z)
    return replace(corrected, status=predicted.status | corrected.status)
