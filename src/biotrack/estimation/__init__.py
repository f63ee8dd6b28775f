"""State estimation: models, sigma points, and the KF / EKF / UKF, SVSF, adaptive UKF and particle
filter behind one interface (``state``: start / predict_state / update_state)."""

from ..checks import check_covariance
from .adaptive import AdaptiveUKF, adaptive_ukf_update, nearest_psd
from .base import ON_BAD_COVARIANCE, Filter, NoFilter
from .ekf import ExtendedKalmanFilter, KalmanFilter, ekf_innovation, ekf_predict, ekf_update
from .health import BadCovarianceError, CovarianceRepairWarning, StepStatus
from .kalman import kalman_correct
from .models import StateSpaceModel, linear_model, unicycle_pose_model
from .particle import ParticleFilter, particle_predict, particle_update, systematic_resample
from .sequence import FilteredSequence, filter_sequence
from .sigma_points import SigmaPoints, sigma_points
from .srukf import SquareRootUKF, srukf_predict, srukf_update
from .state import FilterState, Stepwise
from .svsf import SmoothVariableStructureFilter, svsf_update
from .ukf import UnscentedKalmanFilter, ukf_innovation, ukf_predict, ukf_update, unscented_transform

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
    "FilteredSequence",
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
    "filter_sequence",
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
