"""State estimation: from sensor readings to the state a controller acts on."""

from .base import Estimate, EstimationRecord, Estimator
from .ekf import EKF
from .mhe import MHE
from .odometry import Odometry

__all__ = ["EKF", "Estimate", "EstimationRecord", "Estimator", "MHE", "Odometry"]
