"""State estimation: models, sigma points and the KF / EKF / UKF behind one interface."""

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
from .sigma_points import SigmaPoints, sigma_points

__all__ = [
    "ON_BAD_COVARIANCE",
    "BadCovarianceError",
    "CovarianceRepairWarning",
    "StepStatus",
    "ExtendedKalmanFilter",
    "Filter",
    "KalmanFilter",
    "NoFilter",
    "SigmaPoints",
    "StateSpaceModel",
    "UnscentedKalmanFilter",
    "check_covariance",
    "ekf_predict",
    "ekf_innovation",
    "ekf_update",
    "kalman_correct",
    "linear_model",
    "sigma_points",
    "ukf_predict",
    "ukf_innovation",
    "ukf_update",
    "unicycle_pose_model",
    "unscented_transform",
]
