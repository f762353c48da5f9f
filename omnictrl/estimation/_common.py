"""What every estimator shares: the default initial spread, the sensor kinds, angle wrapping,
the check of an update's measurements, small numeric tests, and the checks of the settings
the EKF and the MHE have alike (one message for both)."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg.lapack import dpotrf

from .. import sensors as S
from .. import validation as V
from ..errors import ConfigError

__all__ = ["KINDS", "STD0", "all_finite", "chi2", "suite_period", "unbinds_on_failure", "check_gating", "check_measurements", "check_slip_threshold", "check_wheel_rate_noise", "is_pd",
           "wrap_angle"]

#: Default standard deviations of the initial world state (m, m, rad, m/s, m/s, rad/s).
STD0 = np.array([0.01, 0.01, 0.01, 0.01, 0.01, 0.01])

#: The sensor kinds an estimator fuses, in the suite's order (and the MHE's mask parameters').
KINDS = ("encoders", "gyro", "pose")

#: Sizes of the measurement kinds other than the encoders (whose size is the wheel count).
_SIZES = {"gyro": 1, "pose": 3}


class _Chi2:
    """``scipy.stats.chi2``, imported on first use (scipy.stats takes a second to import, and
    ``import omnictrl`` does not need it)."""

    def __getattr__(self, name: str):
        from scipy.stats import chi2 as dist

        return getattr(dist, name)


#: The chi-square distribution (``chi2.ppf``, ``chi2.cdf``), loaded when first used.
chi2 = _Chi2()


def unbinds_on_failure(init):
    """An estimator's ``__init__(self, robot, sensors, ...)``, which gives a suite without a
    period its own (:func:`suite_period`), leaving that suite without one again if it fails."""

    @functools.wraps(init)
    def __init__(self, robot, sensors, *args, **kwargs) -> None:
        unbound = isinstance(sensors, S.SensorSuite) and sensors.dt is None
        try:
            init(self, robot, sensors, *args, **kwargs)
        except BaseException:
            if unbound:
                sensors.unbind()
            raise

    return __init__


def suite_period(sensors: S.SensorSuite, dt: object) -> float:
    """An estimator's update period (s): ``dt`` given to a suite without one (and then the
    suite's), checked against the suite's if it has one, or the suite's when ``dt`` is None.
    The period is stated once, here or in the SensorSuite."""
    if dt is None:
        if sensors.dt is None:
            raise ConfigError.field("dt", None, "the update period (s), given here or to the SensorSuite (it has none)")
        return sensors.dt
    dt = V.positive("dt", dt, unit="s")
    sensors.bind(dt, "dt")
    return dt


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """``a`` wrapped into (-pi, pi] (rad)."""
    return math.pi - np.mod(math.pi - a, 2.0 * math.pi)


def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the small array ``a`` is finite (faster than numpy's ufuncs on a
    few values)."""
    return all(map(math.isfinite, a.ravel().tolist()))


def check_measurements(measurements: object, suite: S.SensorSuite, n: int, t_now: float, dt: float) -> list[S.Measurement]:
    """The measurements of one update, checked: each a :class:`~omnictrl.sensors.Measurement`
    of a kind the suite has, of the right size, finite, and not taken after ``t_now`` (s).

    Raises a one-line ConfigError naming the offending measurement otherwise. It runs at every
    update of an estimator, so the common case (a list of float or integer arrays, float
    times) takes the short path of each check.
    """
    if type(measurements) is not list and (
        isinstance(measurements, (S.Measurement, str, bytes)) or not isinstance(measurements, Sequence)
    ):
        raise ConfigError.field("measurements", V.shown(measurements), "a list of Measurement (what SensorSuite.poll returns)")
    if not measurements:
        return []
    have = [s.kind for s in suite.sensors]
    limit = t_now + 1e-6 * dt
    for i, m in enumerate(measurements):
        if not isinstance(m, S.Measurement):
            raise ConfigError.field(f"measurements[{i}]", V.shown(m), "a Measurement")
        kind = m.kind
        if kind not in have:
            raise ConfigError.field(f"measurements[{i}].kind", kind, f"one of the suite's kinds {have}")
        a = m.value
        if type(a) is not np.ndarray:
            a = np.asarray(a)
        if kind == "encoders":
            if a.dtype.kind not in "iu" or a.shape != (n,):
                raise ConfigError.field(f"measurements[{i}].value ({kind})", V.shown(m.value), f"{n} integer encoder counts")
        else:
            size = _SIZES[kind]
            if a.dtype.kind not in "iuf" or a.size != size or a.ndim > 1 or not all_finite(a):
                units = "rad/s" if kind == "gyro" else "m, m, rad"
                raise ConfigError.field(f"measurements[{i}].value ({kind})", V.shown(m.value), f"{size} finite numbers ({units})")
        t = m.t_taken
        if type(t) is not float:
            t = V.real(f"measurements[{i}].t_taken", t)
        if not math.isfinite(t):
            raise ConfigError.field(f"measurements[{i}].t_taken", m.t_taken, "a finite time (s)")
        if t > limit:
            raise ConfigError.field(f"measurements[{i}].t_taken ({kind})", t, f"at or before the estimator's time {t_now:.6g} s (not from the future)")
    return list(measurements)


def is_pd(P: np.ndarray) -> bool:
    """Whether the symmetric ``P`` is positive definite: LAPACK's Cholesky factorisation (the
    one ``numpy.linalg.cholesky`` runs, without its per-call overhead) succeeds."""
    return dpotrf(P, lower=1)[1] == 0


def check_gating(gate: object, gate_kinds: object, max_rejections: object) -> tuple[float | None, tuple[str, ...], int]:
    """The gate settings of the EKF and the MHE, checked in this order: ``(gate, gate_kinds,
    max_rejections)`` (see :class:`~omnictrl.estimation.EKF`); a one-line ConfigError otherwise."""
    gate = None if gate is None else V.in_range("gate", gate, 0.0, 1.0, lo_open=True, hi_open=True)
    if isinstance(gate_kinds, (str, bytes)) or not isinstance(gate_kinds, Sequence):
        raise ConfigError.field("gate_kinds", V.shown(gate_kinds), "a sequence of kinds among 'encoders', 'gyro', 'pose'")
    kinds = tuple(V.choice("gate_kinds", k, list(KINDS)) for k in gate_kinds)
    return gate, kinds, V.integer("max_rejections", max_rejections, minimum=1)


def check_wheel_rate_noise(wheel_rate_noise: object) -> tuple[float | str, float]:
    """``(wheel_rate_noise, j2)``: the setting checked (a relative level in [0, 1] or
    ``"adaptive"``) and the relative variance it fixes (0 when adaptive)."""
    if isinstance(wheel_rate_noise, str) and wheel_rate_noise == "adaptive":
        return "adaptive", 0.0
    level = V.in_range("wheel_rate_noise", wheel_rate_noise, 0.0, 1.0, unit="relative, or 'adaptive'")
    return level, float(level) ** 2


def check_slip_threshold(slip_threshold: object) -> float | None:
    """The slip threshold checked: None, or standard deviations in [1, 1000]."""
    return None if slip_threshold is None else V.in_range("slip_threshold", slip_threshold, 1.0, 1e3, unit="standard deviations, or None")
