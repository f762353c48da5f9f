"""The EKF's settings: their checks (in the order of its signature, with one-line messages), the
layout of the augmented state they imply, its initial covariance, and the measurement noise and
gate thresholds the suite implies."""

from __future__ import annotations

import math

import numpy as np

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError
from ..model import OmniRobot
from ._common import STD0, check_slip_threshold, check_wheel_rate_noise, chi2, is_pd, suite_period

__all__ = ["EKFOptions"]


def _state_kind(name: str, value: object) -> str | bool:
    """An ``estimate_*`` option of an augmented state: False (none), True (``"common"``),
    ``"common"`` or ``"per-wheel"``; anything else is a one-line ConfigError naming them all."""
    if value is False or value is True:
        return "common" if value else False
    if isinstance(value, str) and value in ("common", "per-wheel"):
        return value
    raise ConfigError.field(name, V.shown(value), "False, True (= 'common'), 'common' or 'per-wheel'")


class EKFOptions:
    """The construction steps of :class:`~omnictrl.estimation.EKF` (a mixin) that check its
    settings and lay out its state."""

    def _check_inputs(self, robot: object, sensors: object, dt: object) -> None:
        """The model, the sensor suite and the update period, checked (the period is the suite's)."""
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(sensors, S.SensorSuite):
            raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite (omnictrl.sensors)")
        self.robot, self.sensors = robot, sensors
        self.dt = suite_period(sensors, dt)

    def _check_noise(self, process_noise: object, estimate_disturbance: object, disturbance_noise: object, disturbance_std: object,
                     estimate_gyro_bias: object) -> None:
        """The process noise, the disturbance state and the gyro bias state, checked."""
        self.process_noise = V.nonnegative("process_noise", process_noise, unit="N m")
        self.estimate_disturbance = V.flag("estimate_disturbance", estimate_disturbance)
        self.disturbance_noise = V.nonnegative("disturbance_noise", disturbance_noise, unit="N m/sqrt(s)")
        self.disturbance_std = V.positive("disturbance_std", disturbance_std, unit="N m")
        self.gyro = self.sensors.get("gyro")
        self.estimate_gyro_bias = V.flag("estimate_gyro_bias", estimate_gyro_bias) and self.gyro is not None

    def _check_wheel_model(self, estimate_wheel_scale: object, wheel_scale_std: object, wheel_scale_noise: object, estimate_slip_compliance: object,
                           slip_compliance_std: object, slip_compliance_noise: object, wheel_rate_noise: object, slip_threshold: object) -> None:
        """The encoder model (wheel scales, slip compliance, wheel-rate noise, slip bound), checked."""
        estimate_wheel_scale = _state_kind("estimate_wheel_scale", estimate_wheel_scale)
        #: ``"common"``, ``"per-wheel"`` or None (no scale state).
        self.wheel_scale_kind = estimate_wheel_scale or None
        self.wheel_scale_std = V.in_range("wheel_scale_std", wheel_scale_std, 0.0, 0.5, lo_open=True, unit="relative")
        self.wheel_scale_noise = V.nonnegative("wheel_scale_noise", wheel_scale_noise, unit="1/sqrt(s)")
        estimate_slip_compliance = _state_kind("estimate_slip_compliance", estimate_slip_compliance)
        #: ``"common"``, ``"per-wheel"`` or None (no slip-compliance state).
        self.slip_compliance_kind = estimate_slip_compliance or None
        self.slip_compliance_std = V.positive("slip_compliance_std", slip_compliance_std, unit="rad/s per N m")
        self.slip_compliance_noise = V.nonnegative("slip_compliance_noise", slip_compliance_noise, unit="rad/s per N m per sqrt(s)")
        self.wheel_rate_noise, self._j2_fixed = check_wheel_rate_noise(wheel_rate_noise)
        self._adaptive = self.wheel_rate_noise == "adaptive"
        self.slip_threshold = check_slip_threshold(slip_threshold)
        if self._adaptive and (self.slip_threshold is None or (self.robot.nu <= 3 and self.gyro is None)):
            raise ConfigError.field("wheel_rate_noise", "adaptive", "a number here: the adaptive level comes from the slip test's residual, "
                                    "which needs slip_threshold and a redundant reading (four wheels, or a gyro)")

    def _drive_limits(self, plausible_speed: object) -> None:
        """The plausible wheel speed and yaw rate, and the body speeds a velocity recovery
        re-opens the belief by: the drives' own."""
        robot = self.robot
        om = float(robot.params.limits.omega_max)
        if plausible_speed is None:
            plausible_speed = 10.0 * om if math.isfinite(om) else 1000.0
        self.plausible_speed = V.positive("plausible_speed", plausible_speed, unit="rad/s")
        # The largest yaw rate wheel speeds of plausible_speed can turn the body at (rad/s).
        r, L = float(robot.params.r), min(w.distance for w in robot.params.wheels)
        self.plausible_yaw_rate = self.plausible_speed * r / L
        # Body speeds a velocity recovery re-opens the belief by (m/s, rad/s): the drives' own.
        self._recovery_speed = (om if math.isfinite(om) else 25.0) * r
        self._recovery_yaw = self._recovery_speed / L

    def _layout_state(self) -> None:
        """The augmented state's size and parts (:attr:`index`), from the states asked for and the suite."""
        n = self.nu = self.robot.nu
        nb = 1 if self.estimate_gyro_bias else 0
        nd = n if self.estimate_disturbance else 0
        ns = (n if self.wheel_scale_kind == "per-wheel" else 1) if self.wheel_scale_kind and self.encoders is not None else 0
        self.estimate_wheel_scale = ns > 0
        if not self.estimate_wheel_scale:
            self.wheel_scale_kind = None
        nc = (n if self.slip_compliance_kind == "per-wheel" else 1) if self.slip_compliance_kind and self.encoders is not None else 0
        self.estimate_slip_compliance = nc > 0
        if not self.estimate_slip_compliance:
            self.slip_compliance_kind = None
        self.nz = 6 + n + nb + nd + ns + nc
        #: Slices of the augmented state: "x", "theta", "bias", "d", "scale", "compliance" (the
        #: last four may be empty).
        o = 6 + n + nb + nd
        self.index = {"x": slice(0, 6), "theta": slice(6, 6 + n), "bias": slice(6 + n, 6 + n + nb), "d": slice(6 + n + nb, o),
                      "scale": slice(o, o + ns), "compliance": slice(o + ns, self.nz)}

    def _initial_covariance(self, P0: object, name: str) -> np.ndarray:
        """The full initial covariance: each part's default, or ``P0`` (named ``name`` in messages) checked."""
        n, nz = self.nu, self.nz
        full = np.zeros((nz, nz))
        full[:6, :6] = np.diag(STD0**2)
        ix = self.index
        full[ix["theta"], ix["theta"]] = np.eye(n) * (self.encoders.angle_variance if self.encoders is not None else 1e-6)
        if self.estimate_gyro_bias:
            full[ix["bias"], ix["bias"]] = max(abs(self.gyro.initial_bias), 1e-3) ** 2
        if self.estimate_disturbance:
            full[ix["d"], ix["d"]] = np.eye(n) * self.disturbance_std**2
        if self.estimate_wheel_scale:
            full[ix["scale"], ix["scale"]] = np.eye(ix["scale"].stop - ix["scale"].start) * self.wheel_scale_std**2
        if self.estimate_slip_compliance:
            full[ix["compliance"], ix["compliance"]] = np.eye(ix["compliance"].stop - ix["compliance"].start) * self.slip_compliance_std**2
        if P0 is None:
            return full
        try:
            a = np.asarray(P0, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError.field(name, V.shown(P0), f"a (6, 6) or ({nz}, {nz}) covariance matrix") from None
        if a.shape == (6, 6):
            full[:6, :6] = a
        elif a.shape == (nz, nz):
            full = a.copy()
        else:
            raise ConfigError.field(name, V.shown(P0), f"a (6, 6) or ({nz}, {nz}) covariance matrix")
        if not np.all(np.isfinite(full)) or not np.allclose(full, full.T, rtol=1e-9, atol=1e-15) or not is_pd(full):
            raise ConfigError.field(name, V.shown(P0), "a finite, symmetric, positive definite matrix")
        return full

    def _init_measurements(self) -> None:
        """The buffer of late measurements, each kind's noise ``R``, the gate and recovery
        thresholds, and the kinds a step usually fuses."""
        sensors, n = self.sensors, self.nu
        lat = max([s.latency for s in sensors.sensors] + [0.0])
        #: Steps of history kept for late measurements (the suite's largest latency, in steps).
        self.buffer_steps = 0 if self.assume_no_latency else int(math.ceil(lat / self.dt - 1e-9)) + 1
        self._R: dict[str, np.ndarray] = {}
        if self.encoders is not None:
            self._R["encoders"] = self.encoders.angle_variance * np.eye(n)
            self._resolution = self.encoders.resolution
        if self.gyro is not None:
            self._R["gyro"] = np.array([[self.gyro.variance(sensors.period("gyro"))]])
        if self.pose is not None:
            self._R["pose"] = np.asarray(self.pose.variance, dtype=float).reshape(3, 3)
        self._thr = {} if self.gate is None else {k: float(chi2.ppf(self.gate, R.shape[0])) for k, R in self._R.items() if k in self.gate_kinds}
        # An encoder NIS beyond this, on readings that fit no slip, is the filter's error (a recovery).
        self._enc_bound = float(chi2.ppf(0.999, n))
        # The kinds read at every poll without latency, in the order a poll returns them: the
        # measurements of a step, after its prediction, in the usual case.
        self._common = tuple(s.kind for s in sensors.sensors if s.latency == 0.0 and sensors.period(s.kind) <= self.dt * (1 + 1e-9))
