"""State estimation: from sensor readings to the state a controller acts on."""

from types import MappingProxyType

from .base import Estimate, EstimationRecord, Estimator
from .ekf import EKF
from .mhe import MHE, MHE_NLP
from .odometry import Odometry

#: The encoder model for wheels on a real floor, as keyword arguments of the EKF and the MHE:
#: each wheel's scale error, the creep of a loaded contact, the adaptive wheel-rate noise (and
#: for the MHE the slip bound the EKF has by default). What the robustness runs use and the
#: CLI's ``--encoder-model contact``; see docs/robustness.rst for the measurements behind it.
#: Read-only: ``**CONTACT_ENCODERS["EKF"]`` passes it on; copy it (``dict(...)``) to vary it.
CONTACT_ENCODERS = MappingProxyType({
    "EKF": MappingProxyType({"estimate_wheel_scale": "per-wheel", "estimate_slip_compliance": "common", "wheel_rate_noise": "adaptive"}),
    "MHE": MappingProxyType({"estimate_wheel_scale": "per-wheel", "estimate_slip_compliance": "common", "wheel_rate_noise": "adaptive",
                             "slip_threshold": 4.0}),
})

__all__ = ["CONTACT_ENCODERS", "EKF", "MHE_NLP", "Estimate", "EstimationRecord", "Estimator", "MHE", "Odometry"]
