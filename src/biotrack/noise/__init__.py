"""Randomness: each run's own streams (numpy's PCG64 and ziggurat, also inside numba) and noise covariances."""

from .streams import FILTER_STREAM, covariance_sqrt, filter_generator, run_generator, standard_draws

__all__ = ["FILTER_STREAM", "covariance_sqrt", "filter_generator", "run_generator", "standard_draws"]
