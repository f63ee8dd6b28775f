"""State estimation: models, sigma points, and the KF / EKF / UKF, SVSF, adaptive UKF and particle
filter behind one interface (``state``: start / predict_state / update_state)."""

from .adaptive import AdaptiveUKF, adaptive_ukf_update, nearest_psd
from .filters import (
    ON_BAD_COVARIANCE,
    ExtendedKalmanFilter,
    Filter,
    KalmanFilter,
    NoFilter,
    UnscentedKalmanFilter,
    check_covariance,
    ekf_predict,
    ekf_innovation,
    ekf_update,
    ukf_predict,
    ukf_innovation,
    ukf_update,
    unscented_transform,
)
from .health import BadCovarianceError, CovarianceRepairWarning, StepStatus
from .kalman import kalman_correct
from .models import StateSpaceModel, linear_model, unicycle_pose_model
from .particle import ParticleFilter, particle_predict, particle_update, systematic_resample
from .srukf import SquareRootUKF, srukf_predict, srukf_update
from .sigma_points import SigmaPoints, sigma_points
from .state import FilterState, Stepwise
from .svsf import SmoothVariableStructureFilter, svsf_update

__all__ = [
    "ON_BAD_COVARIANCE",
    "BadCovarianceError",
    "CovarianceRepairWarning",
    "SquareRootUKF",
    "StepStatus",
    "AdaptiveUKF",
    "srukf_predict",
    "srukf_update",
    "ExtendedKalmanFilter",
    "Filter",
    "FilterState",
    "KalmanFilter",
    "NoFilter",
    "ParticleFilter",
    "SigmaPoints",
    "SmoothVariableStructureFilter",
    "StateSpaceModel",
    "Stepwise",
    "UnscentedKalmanFilter",
    "adaptive_ukf_update",
    "check_covariance",
    "ekf_predict",
    "ekf_innovation",
    "ekf_update",
    "kalman_correct",
    "linear_model",
    "nearest_psd",
    "particle_predict",
    "particle_update",
    "sigma_points",
    "svsf_update",
    "systematic_resample",
    "ukf_predict",
    "ukf_innovation",
    "ukf_update",
    "unicycle_pose_model",
    "unscented_transform",
]
