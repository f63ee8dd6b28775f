"""Sigma points of the unscented transform (2.33-2.38): Julier's kappa points and the scaled points."""

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit


@dataclass(frozen=True)
class SigmaPoints:
    """2n+1 points: ``kind`` "julier" (kappa) or "merwe" (scaled: alpha, beta, kappa)."""

    kind: str = "julier"
    kappa: float = 1.0
    alpha: float = 1e-3
    beta: float = 2.0

    def __post_init__(self):
        if self.kind not in ("julier", "merwe"):
            raise ValueError(f"filter.points must be 'julier' or 'merwe', got {self.kind!r}")
        for name in ("kappa", "alpha", "beta"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"filter.{name} must be finite, got {getattr(self, name)!r}")
        if not 0 < self.alpha <= 1:
            raise ValueError(f"filter.alpha must be in (0, 1], got {self.alpha!r}")

    def lam(self, n):
        """The spread lambda: kappa for Julier's points, alpha^2 (n + kappa) - n for the scaled ones."""
        return self.kappa if self.kind == "julier" else self.alpha**2 * (n + self.kappa) - n

    def weights(self, n):
        """Mean and covariance weights (Wm, Wc) and the scale n + lambda of the points (2.34, 2.36, 2.38)."""
        lam = self.lam(n)
        scale = n + lam
        if not scale > 0:
            raise ValueError(f"filter.kappa must make n + lambda > 0 (n = {n}), got n + lambda = {scale!r}")
        Wm = np.full(2 * n + 1, _partition_weight(0.5 / scale, 2 * n))
        Wc = Wm.copy()
        Wm[0] = 1.0 - 2 * n * Wm[1]  # lambda / (n + lambda), exactly the rest of 1
        Wc[0] = Wm[0] + (0.0 if self.kind == "julier" else 1.0 - self.alpha**2 + self.beta)
        return Wm, Wc, scale


def _partition_weight(w, count):
    """w rounded (by a few units in the last place) so that 1 - count * w and every partial sum of
    1 - count * w and the count weights w are exact in floating point: the weights then sum to 1 exactly.

    Small alpha makes W_0 about -1/alpha^2 (-1e6 at alpha = 1e-3); without this the sum of the weights
    is off by ~1e-10 and so is the mean of a linear map.
    """
    total = count * w
    grid = 2.0 ** (math.frexp(2.0 * abs(total) + 2.0)[1] - 53)  # one ulp of the largest partial sum
    return round(total / (count * grid)) * grid


@jit
def sigma_points(x, P, scale):
    """Rows x, x + L_k, x - L_k, where L_k are the columns of chol(scale P) (2.33, 2.35, 2.37)."""
    return sigma_points_from_factor(x, np.linalg.cholesky(scale * P))


@jit
def sigma_points_from_factor(x, L):
    """Rows x, x + L_k, x - L_k for the columns L_k of a square root L of scale P (the square-root UKF's)."""
    n = x.size
    X = np.empty((2 * n + 1, n))
    X[0] = x
    for k in range(n):
        X[k + 1] = x + L[:, k]
        X[n + k + 1] = x - L[:, k]
    return X
