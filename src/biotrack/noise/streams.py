"""Process and measurement noise (3.13-3.14), seeded per run.

Covariances are *variances* (the thesis's convention: Q = 1e-6 means a standard deviation of 1e-3).
Run ``i`` of a simulation seeded with ``seed`` draws from ``SeedSequence(seed, spawn_key=(i,))``, the
i-th child of ``SeedSequence(seed)``, so a run gives the same numbers alone or in any batch: its
Gaussian noise from the counter-based stream that child keys (``noise.philox``), its other draws
from the generators of ``run_generator``.
"""

import numpy as np

from .philox import normal_rows


def covariance_sqrt(C):
    """A matrix L with L L^T = C for a symmetric PSD C (Cholesky, or eigenvectors when C is singular)."""
    try:
        return np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(C)
        return vecs * np.sqrt(np.clip(vals, 0.0, None))


def run_generator(seed, run, stream=0):
    """The random generator of run ``run`` for a simulation seeded with ``seed``.

    Streams 1, 2, ... (``spawn_key=(run, stream)``) are the run's independent draws for disturbances
    (``sim.cycle``: 1-3) and sensor faults (``faults.py``: 4); the Gaussian noise is the counter-based
    stream keyed by stream 0's ``SeedSequence(seed, spawn_key=(run,))`` (``noise.philox``).
    """
    key = (run,) if stream == 0 else (run, stream)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


FILTER_STREAM = 1
"""A filter's random numbers (the particle filter's) for run i, step k: ``spawn_key=(i, FILTER_STREAM, k)``."""


def filter_generator(seed, run, step):
    """The generator of a filter's draws at ``step`` of run ``run``, independent of the plant's noise.

    Keyed by (run, step), so the draws of run i are the same alone as in any batch, and a filter state
    gives the same next state however often it is stepped.
    """
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run, FILTER_STREAM, step))))


def standard_draws(seed, runs, steps, width=6):
    """Standard normal draws of shape (len(runs), steps + 1, width), one generator per run.

    Row k of a run holds [process noise lambda_k (3), measurement noise mu_k (3)] before scaling, as the
    closed loop draws them (``noise.philox``); ``width`` takes the first of them.
    """
    if not 1 <= width <= 6:
        raise ValueError(f"width must be 1 to 6 (a row holds six draws), got {width!r}")
    return normal_rows(seed, np.asarray(runs), steps + 1)[:, :, :width]
