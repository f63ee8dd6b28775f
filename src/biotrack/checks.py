"""The validators, in one home: numbers with their bound, time steps, covariances. Each raises a ValueError
naming the key and the rule, where the input enters."""

import math
import numbers

import numpy as np


def is_real(value):
    """A real number of Python's or numpy's (not a bool, not a string or an array)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_number(name, value, above=None, at_least=None, unit="", allow_none=False):
    """``value`` as a float; a ValueError naming ``name`` unless it is a finite real number, above ``above``
    or at least ``at_least`` where given (``unit``: said after the rule, e.g. "(s)"); None passes with
    ``allow_none``."""
    if value is None and allow_none:
        return None
    rule = "" if above is None and at_least is None else f" > {above:g}" if above is not None else f" >= {at_least:g}"
    ok = is_real(value) and math.isfinite(value) and (above is None or value > above) and (at_least is None or value >= at_least)
    if not ok:
        raise ValueError(f"{name} must be a finite number{rule}{' ' + unit if unit else ''}, got {value!r}")
    return float(value)


def check_positive(owner, **values):
    """Each ``owner.name`` a finite number > 0 (gains, sizes, rates)."""
    for name, value in values.items():
        check_number(f"{owner}.{name}", value, above=0)


def check_nonnegative(owner, **values):
    """Each ``owner.name`` a finite number >= 0."""
    for name, value in values.items():
        check_number(f"{owner}.{name}", value, at_least=0)


def check_time_step(dt, name="dt"):
    """dt as a float; a ValueError unless it is a finite number of seconds > 0."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{name} must be a finite number of seconds > 0, got {dt!r}")
    return float(dt)


MAX_VARIANCE = 1e100
"""The largest covariance entry accepted: beyond it the filters' sums and products could overflow."""


def check_covariance(name, value, size, allow_singular=True):
    """A square symmetric positive semi-definite (or definite) matrix of shape (size, size).

    A number means that variance on each axis, a vector of ``size`` the diagonal.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):  # ragged lists, strings
        raise ValueError(f"{name} must be a number, {size} variances or a {size}x{size} matrix, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if arr.ndim == 0:
        arr = np.eye(size) * arr
    elif arr.ndim == 1 and arr.shape == (size,):
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ValueError(f"{name} must be a number, {size} variances or a {size}x{size} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if np.abs(arr).max(initial=0.0) > MAX_VARIANCE:
        raise ValueError(f"{name} must have entries of at most {MAX_VARIANCE:.0e} (a standard deviation of 1e50), got {np.abs(arr).max():.3g}")
    if np.any(np.diag(arr) < 0):
        raise ValueError(f"{name} is a covariance (variances on the diagonal) and must not be negative")
    largest = np.abs(arr).max()
    if np.abs(arr - arr.T).max() > 1e-12 * largest:
        raise ValueError(f"{name} must be symmetric")
    smallest = np.linalg.eigvalsh(arr / largest).min() * largest if largest > 0 else 0.0  # scaled: no overflow near 1e308
    tol = 1e-12 * largest  # relative: a verdict that does not depend on the units (R = 1e-12 I is definite)
    if smallest < -tol or (not allow_singular and smallest <= tol):
        rule = "positive semi-definite" if allow_singular else "positive definite"
        raise ValueError(f"{name} must be {rule} (smallest eigenvalue {smallest:.3g})")
    return arr
