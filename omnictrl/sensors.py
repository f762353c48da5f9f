"""Sensor models: what a real omnidirectional robot measures, read from a plant.

Each sensor reads a plant only through :class:`omnictrl.plants.Plant` (``t``, ``state``,
``wheel_angles``), is seeded, and produces time-stamped :class:`Measurement` objects.

The sensors themselves are frozen, validated descriptions (:class:`Encoders`, :class:`Gyro`,
:class:`PoseFix`); a :class:`SensorSuite` owns the mutable part (random generators, the gyro
bias, the queue of late measurements) and samples a plant once per control period::

    suite = SensorSuite([Encoders(2048), Gyro(), PoseFix(rate=10.0, latency=0.05)], dt=0.01, seed=1)
    plant.reset(x0)
    suite.reset(plant)
    for k in range(K):
        measurements = suite.poll(plant)      # what has arrived by plant.t
        ...                                   # estimator.update(measurements, u)
        plant.step(u, 0.01)

Typical values (the defaults): a 2048 counts/rev encoder (a 512-line quadrature encoder read
x4) resolves 3.07e-3 rad; a consumer MEMS gyro has a white-noise density of ~0.005 deg/s/sqrt(Hz)
and a bias random walk of ~4e-5 rad/s/sqrt(s); an external pose fix (motion capture, a camera
or lidar localisation) gives ~1 cm and ~0.01 rad at 10 Hz, some 50 ms late.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import validation as V
from .errors import ConfigError

__all__ = ["Encoders", "Gyro", "Measurement", "PoseFix", "SensorSuite", "describe", "parse_sensors"]


@dataclass(frozen=True)
class Measurement:
    """One sensor reading.

    Attributes
    ----------
    t_taken : float
        When the quantity was measured (s, plant time).
    t_arrived : float
        When it reached the estimator (s); ``t_arrived - t_taken`` is the latency.
    kind : str
        ``"encoders"`` (value: wheel angle counts, one integer per wheel), ``"gyro"``
        (value: ``[yaw rate]``, rad/s), ``"pose"`` (value: ``[X, Y, phi]``, m, m, rad).
    value : numpy.ndarray
        The reading, in the units of its kind.
    """

    t_taken: float
    t_arrived: float
    kind: str
    value: np.ndarray


#: The kinds a suite knows, with the index that keys each kind's own random stream (so that
#: adding or removing one sensor does not change the noise of the others).
_KINDS = {"encoders": 0, "gyro": 1, "pose": 2}

#: Tolerance on "a whole multiple of dt" (relative): absorbs the rounding of 0.1 / 0.005 etc.
_WHOLE_TOL = 1e-9


def _rate(name: str, rate: Any) -> float | None:
    return None if rate is None else V.positive(name, rate, unit="Hz")


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi] (rad)."""
    return float(math.pi - np.mod(math.pi - angle, 2.0 * math.pi))


def _reading(name: str, value: Any, n: int, unit: str = "") -> np.ndarray:
    """A plant's reading as ``n`` finite floats (the checked path of :func:`V.vector` only on failure:
    this runs at every poll)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is not None and a.shape == (n,) and np.isfinite(a).all():
        return a
    return V.vector(name, value, n, unit=unit)


def _integer_counts(name: str, counts: Any) -> np.ndarray:
    a = np.asarray(counts)
    if a.dtype.kind not in "iu" or a.ndim > 1 or a.size == 0:
        raise ConfigError.field(name, V.shown(counts), "a 1-D array of integer encoder counts")
    return a.astype(np.int64)


@dataclass(frozen=True)
class Encoders:
    """Incremental wheel encoders: the wheel angles, quantised to whole counts.

    The reading of wheel ``i`` is the integer ``floor(theta_i * counts_per_rev / (2 pi))``
    (an ``int64`` array, one count per wheel), ``theta_i`` the plant's wheel angle since its
    reset (rad). The model is *slip-free*: the counts follow the plant's true wheel angles, which
    on a plant without slip are the rigid kinematics ``A^T R^T qdot / r`` integrated. Wheel slip
    is not a property of the encoder: it shows as a plant whose wheel angles differ from the
    rigid kinematics, and the encoders count what the wheels actually did.

    Parameters
    ----------
    counts_per_rev : int
        Counts per wheel revolution after decoding (typical: 2048 for a 512-line quadrature
        encoder read x4; 500-20000 on small robots). Resolution ``2 pi / counts_per_rev``.
    rate : float or None
        Sampling rate (Hz); ``None`` samples at every poll of the suite (the control rate).

    Notes
    -----
    The mid-bin angle ``(counts + 0.5) * resolution`` (:meth:`angles`) is unbiased for an angle
    spread uniformly over the bin, with error variance ``resolution**2 / 12``
    (:attr:`angle_variance`; 7.8e-7 rad^2, i.e. a standard deviation of 8.9e-4 rad, at 2048
    counts/rev).
    """

    counts_per_rev: int = 2048
    rate: float | None = None
    kind: ClassVar[str] = "encoders"
    latency: ClassVar[float] = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "counts_per_rev", V.integer("Encoders.counts_per_rev", self.counts_per_rev, minimum=1, maximum=2**40))
        object.__setattr__(self, "rate", _rate("Encoders.rate", self.rate))

    @property
    def resolution(self) -> float:
        """Angle of one count (rad): ``2 pi / counts_per_rev`` (3.07e-3 rad at 2048)."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def angle_variance(self) -> float:
        """Variance of the mid-bin angle's quantisation error (rad^2): ``resolution**2 / 12``."""
        return self.resolution**2 / 12.0

    def counts(self, wheel_angles: Any) -> np.ndarray:
        """The counts (``int64``) of the wheel angles ``wheel_angles`` (rad)."""
        return self._counts(V.vector("wheel_angles", wheel_angles, unit="rad"))

    def _counts(self, theta: np.ndarray) -> np.ndarray:
        c = np.floor(theta * self.counts_per_rev / (2.0 * math.pi))
        if np.abs(c).max() >= 2.0**62:
            raise ConfigError.field("wheel_angles", V.shown(theta), "angles whose counts fit in int64")
        return c.astype(np.int64)

    def angles(self, counts: Any) -> np.ndarray:
        """Mid-bin wheel angles (rad) of ``counts``: ``(counts + 0.5) * resolution``."""
        return (_integer_counts("counts", counts) + 0.5) * self.resolution

    def speeds(self, counts_now: Any, counts_prev: Any, dt: float) -> np.ndarray:
        """Wheel speeds (rad/s) by differencing two readings ``dt`` seconds apart.

        The result is the mean speed over the interval, with an error of at most one count
        per interval, ``resolution / dt`` (0.31 rad/s at 2048 counts/rev and 10 ms).
        """
        now, prev = _integer_counts("counts_now", counts_now), _integer_counts("counts_prev", counts_prev)
        if now.shape != prev.shape:
            raise ConfigError.field("counts_prev", V.shown(counts_prev), f"{now.size} counts, as many as counts_now")
        dt = V.positive("dt", dt, unit="s")
        return (now - prev) * self.resolution / dt

    def _start(self, rng: np.random.Generator) -> dict:
        return {}

    def _read(self, plant: Any, rng: np.random.Generator, period: float, ws: dict) -> np.ndarray:
        return self._counts(_reading("plant.wheel_angles", plant.wheel_angles, int(plant.nu), unit="rad"))


@dataclass(frozen=True)
class Gyro:
    """A yaw-rate gyro: scale error, a random-walk bias and white noise.

    Sample ``k`` (taken every ``T_s`` seconds, ``T_s`` the sensor's period in its suite) is
    ``[(1 + scale_error) * phidot + b_k + n_k]`` (rad/s), with ``n_k`` white Gaussian noise of
    standard deviation ``noise_density / sqrt(T_s)`` and the bias ``b_0 = initial_bias``,
    ``b_{k+1} = b_k + w_k``, ``w_k`` Gaussian with standard deviation
    ``bias_random_walk * sqrt(T_s)``.

    Parameters
    ----------
    noise_density : float
        Angular random walk, the white-noise density (rad/s/sqrt(Hz)). Default
        ``deg2rad(0.005)`` = 8.7e-5 rad/s/sqrt(Hz): 0.005 deg/s/sqrt(Hz) sits among current
        consumer MEMS gyros (about 0.003 to 0.014 deg/s/sqrt(Hz) in data sheets). At 100 Hz it
        is a noise of 8.7e-4 rad/s (0.05 deg/s) per sample.
    bias_random_walk : float
        Rate random walk of the bias (rad/s/sqrt(s)). Default 4e-5, the order of the values
        used for MEMS IMUs in visual-inertial calibration (e.g. 3.9e-5 for an ADIS16448): the bias
        wanders by ~3e-4 rad/s (0.02 deg/s) in a minute.
    initial_bias : float
        Bias at the first sample (rad/s); a few 0.1 deg/s (~0.005 rad/s) for an uncalibrated MEMS
        gyro, 0 after calibration at rest.
    scale_error : float
        Relative scale-factor error, in (-1, 1) (typical +-0.01).
    rate : float or None
        Sampling rate (Hz); ``None`` samples at every poll of the suite.
    """

    noise_density: float = float(np.deg2rad(0.005))
    bias_random_walk: float = 4e-5
    initial_bias: float = 0.0
    scale_error: float = 0.0
    rate: float | None = None
    kind: ClassVar[str] = "gyro"
    latency: ClassVar[float] = 0.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "noise_density", V.nonnegative("Gyro.noise_density", self.noise_density, unit="rad/s/sqrt(Hz)"))
        s(self, "bias_random_walk", V.nonnegative("Gyro.bias_random_walk", self.bias_random_walk, unit="rad/s/sqrt(s)"))
        s(self, "initial_bias", V.finite("Gyro.initial_bias", self.initial_bias))
        s(self, "scale_error", V.in_range("Gyro.scale_error", self.scale_error, -1.0, 1.0, lo_open=True, hi_open=True))
        s(self, "rate", _rate("Gyro.rate", self.rate))

    def variance(self, period: float) -> float:
        """Variance of one sample's white noise (rad^2/s^2) at sample period ``period`` (s):
        ``noise_density**2 / period``."""
        return self.noise_density**2 / V.positive("period", period, unit="s")

    def bias_step_variance(self, period: float) -> float:
        """Variance of the bias change between two samples ``period`` seconds apart
        (rad^2/s^2): ``bias_random_walk**2 * period``."""
        return self.bias_random_walk**2 * V.positive("period", period, unit="s")

    def _start(self, rng: np.random.Generator) -> dict:
        return {"bias": self.initial_bias}

    def _read(self, plant: Any, rng: np.random.Generator, period: float, ws: dict) -> np.ndarray:
        phidot = float(_reading("plant.state", plant.state, 6)[5])
        # Both draws every sample, so the stream does not depend on which terms are zero.
        n, w = rng.standard_normal(2)
        value = (1.0 + self.scale_error) * phidot + ws["bias"] + self.noise_density / math.sqrt(period) * n
        ws["bias"] += self.bias_random_walk * math.sqrt(period) * w
        return np.array([value])


@dataclass(frozen=True)
class PoseFix:
    """An external pose fix ``[X, Y, phi]`` (motion capture, camera, lidar localisation): slow,
    late, noisy and now and then wrong.

    Taken every ``1 / rate`` seconds, it is the true pose plus Gaussian noise of standard
    deviation ``std`` (``phi`` wrapped to (-pi, pi]), and it arrives ``latency`` seconds after
    it was taken. With probability ``outlier_rate``, independently per fix, the noise of that
    fix is ``outlier_scale`` times larger (an outlier).

    Parameters
    ----------
    rate : float
        Fixes per second (Hz); typical 1-100 (10 Hz for lidar localisation, 100+ Hz for motion
        capture).
    std : float or sequence of 3 floats
        Noise standard deviations of ``X``, ``Y`` (m) and ``phi`` (rad); one number for all
        three. Typical 1e-3 m for motion capture, 1e-2 to 5e-2 m for lidar or camera localisation.
    latency : float
        Delay from taking to arrival (s); typical 0.02-0.1 s. Must be a whole multiple of the
        suite's poll period ``dt``.
    outlier_rate : float
        Probability that a fix is an outlier, in [0, 1] (e.g. 0.01 for a localiser that now and
        then matches the wrong place).
    outlier_scale : float
        How many times larger an outlier's noise is (>= 1).
    """

    rate: float = 10.0
    std: tuple[float, float, float] | float = (0.01, 0.01, 0.01)
    latency: float = 0.05
    outlier_rate: float = 0.0
    outlier_scale: float = 20.0
    kind: ClassVar[str] = "pose"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "rate", V.positive("PoseFix.rate", self.rate, unit="Hz"))
        std = self.std
        if _is_scalar(std):
            std = (std, std, std)
        a = V.vector("PoseFix.std", std, 3, unit="m, m, rad")
        if np.any(a < 0.0):
            raise ConfigError.field("PoseFix.std", V.shown(self.std), "non-negative (>= 0) standard deviations (m, m, rad)")
        s(self, "std", tuple(float(v) for v in a))
        s(self, "latency", V.nonnegative("PoseFix.latency", self.latency, unit="s"))
        s(self, "outlier_rate", V.in_range("PoseFix.outlier_rate", self.outlier_rate, 0.0, 1.0))
        scale = V.real("PoseFix.outlier_scale", self.outlier_scale, "a finite number >= 1")
        if not (math.isfinite(scale) and scale >= 1.0):
            raise ConfigError.field("PoseFix.outlier_scale", V.shown(self.outlier_scale), "a finite number >= 1")
        s(self, "outlier_scale", scale)

    @property
    def variance(self) -> np.ndarray:
        """Covariance of an inlier fix (m^2, m^2, rad^2): the (3, 3) matrix ``diag(std**2)``."""
        return np.diag(np.square(self.std))

    def _start(self, rng: np.random.Generator) -> dict:
        return {}

    def _read(self, plant: Any, rng: np.random.Generator, period: float, ws: dict) -> np.ndarray:
        x = _reading("plant.state", plant.state, 6)
        # Both draws every fix, so the stream does not depend on the outlier rate.
        u = rng.random()
        e = rng.standard_normal(3) * np.asarray(self.std)
        if u < self.outlier_rate:
            e = e * self.outlier_scale
        return np.array([x[0] + e[0], x[1] + e[1], _wrap(x[2] + e[2])])


def _is_scalar(value: Any) -> bool:
    return np.ndim(value) == 0 and not isinstance(value, (str, bytes))


_Sensor = Encoders | Gyro | PoseFix


def _whole(x: float) -> int | None:
    """``round(x)`` if ``x`` is a whole number >= 1 (up to rounding), else None."""
    k = round(x)
    return k if k >= 1 and abs(x - k) <= _WHOLE_TOL * max(1.0, x) else None


def _check_plant(plant: Any) -> None:
    missing = [a for a in ("nu", "t", "state", "wheel_angles") if not hasattr(plant, a)]
    if missing:
        raise ConfigError.field("plant", type(plant).__name__, f"a plant with {', '.join(missing)} (see omnictrl.plants.Plant)")


class SensorSuite:
    """The sensors of one robot, sampled together at the control rate.

    Parameters
    ----------
    sensors : sequence of Encoders, Gyro, PoseFix
        At most one sensor of each kind (an empty sequence: no sensors, the "truth" case).
    dt : float or None
        Poll period (s): the control period, at which :meth:`poll` is called (typical 0.005-0.02).
        Every sensor's period ``1 / rate`` (``dt`` when ``rate`` is None) and every latency must
        be a whole multiple of ``dt`` (a latency may also be 0): a reading is taken only at a
        poll, and it is delivered exactly at the poll it arrives at. Nothing is rounded; a rate or
        a latency off the grid is a ConfigError naming the sensor and the allowed values.
        ``None``: the suite takes the period of what polls it (the estimator or the loop it is
        given to, see :meth:`bind`), so the period is stated once.
    seed : int or None
        Seed of the noise (0 to 2**32 - 1). Each kind has its own stream
        (``SeedSequence(seed, spawn_key=(kind index,))``), so adding a pose fix does not change
        the gyro's noise; ``reset`` restarts every stream. ``None`` draws fresh entropy once,
        at construction.

    Notes
    -----
    Poll ``k`` is at ``t0 + k dt`` (``t0`` the plant's time at :meth:`reset`). A sensor with a
    period of ``m`` polls is read at the polls ``k = 0, m, 2m, ...``; a reading taken at poll
    ``k`` with a latency of ``l`` polls is returned by poll ``k + l``. If the caller skips polls,
    a sensor due in between is read once at the next poll (a plant cannot be read in the past).
    """

    def __init__(self, sensors: Sequence[_Sensor], dt: float | None = None, seed: int | None = 0) -> None:
        self.dt: float | None = None if dt is None else V.positive("SensorSuite.dt", dt, unit="s")
        self.seed = V.seed("SensorSuite.seed", seed)
        if isinstance(sensors, (str, bytes)) or not isinstance(sensors, Sequence):
            raise ConfigError.field(
                "SensorSuite.sensors", V.shown(sensors), "a list of Encoders, Gyro, PoseFix (see parse_sensors for a text spec)"
            )
        seen: dict[str, _Sensor] = {}
        for i, s in enumerate(sensors):
            if not isinstance(s, (Encoders, Gyro, PoseFix)):
                raise ConfigError.field(f"SensorSuite.sensors[{i}]", V.shown(s), "an Encoders, Gyro or PoseFix")
            if s.kind in seen:
                raise ConfigError.field(f"SensorSuite.sensors[{i}]", s, f"at most one sensor per kind (a {s.kind} sensor is already given)")
            seen[s.kind] = s
        self.sensors: tuple[_Sensor, ...] = tuple(sensors)
        self._m: list[int] = []
        self._lat: list[int] = []
        if self.dt is not None:
            self._on_grid()
        self._entropy = self.seed if self.seed is not None else np.random.SeedSequence().entropy
        self._t0: float | None = None

    def _on_grid(self) -> None:
        """Each sensor's period and latency in polls (a ConfigError if one is off the grid)."""
        self._m = [self._period_polls(s) for s in self.sensors]
        self._lat = [self._latency_polls(s) for s in self.sensors]

    def bind(self, dt: float, name: str = "dt", owner: str = "the estimator") -> SensorSuite:
        """Give the suite the period of what polls it, or check that it already has it.

        Parameters
        ----------
        dt : float
            The owner's period (s).
        name : str
            The owner's field, named in a message.
        owner : str
            What polls the suite, named in a message.

        Returns
        -------
        SensorSuite
            This suite.
        """
        if self.dt is None:
            self.dt = V.positive(name, dt, unit="s")
            try:
                self._on_grid()
            except ConfigError:
                self.dt = None  # still unbound: a suite that fails to bind is left as it was
                raise
            return self
        V.same_period(name, dt, self.dt, f"the sensor suite's poll period, {self.dt:g} s (one update per poll)")
        return self

    def unbind(self) -> None:
        """Undo :meth:`bind` of a suite that had no period: an owner that failed to build after
        binding gives the suite back as it was."""
        self.dt = None
        self._m, self._lat = [], []

    def _bound(self, what: str) -> float:
        """The poll period, or a ConfigError naming ``what`` needs it."""
        if self.dt is None:
            raise ConfigError(
                f"SensorSuite.{what}: the suite has no poll period yet: give dt to the SensorSuite, "
                "or the suite to an estimator or closed_loop, which give it theirs"
            )
        return self.dt

    def _allowed_periods(self) -> str:
        dt = self.dt
        rates = ", ".join(f"{1.0 / (k * dt):.6g}" for k in (1, 2, 3, 4, 5, 10))
        return f"periods {dt:g}, {2 * dt:g}, {3 * dt:g}, ... s (k * dt), i.e. rates {rates}, ... Hz"

    def _period_polls(self, s: _Sensor) -> int:
        if s.rate is None:
            return 1
        m = _whole(1.0 / (s.rate * self.dt))
        if m is None:
            raise ConfigError.field(
                f"{type(s).__name__}.rate",
                s.rate,
                f"a rate whose period is a whole multiple of dt = {self.dt:g} s: {self._allowed_periods()}",
            )
        return m

    def _latency_polls(self, s: _Sensor) -> int:
        if s.latency == 0.0:
            return 0
        m = _whole(s.latency / self.dt)
        if m is None:
            raise ConfigError.field(
                f"{type(s).__name__}.latency",
                s.latency,
                f"0 or a whole multiple of dt = {self.dt:g} s ({self.dt:g}, {2 * self.dt:g}, {3 * self.dt:g}, ... s)",
            )
        return m

    def __repr__(self) -> str:
        dt = "None" if self.dt is None else f"{self.dt:g}"
        return f"SensorSuite({list(self.sensors)!r}, dt={dt}, seed={self.seed})"

    def get(self, kind: str) -> _Sensor | None:
        """The sensor of ``kind`` (``"encoders"``, ``"gyro"`` or ``"pose"``), or None if absent."""
        V.choice("kind", kind, list(_KINDS))
        return next((s for s in self.sensors if s.kind == kind), None)

    def period(self, kind: str) -> float | None:
        """Sample period (s) of the sensor of ``kind`` in this suite (None if absent): the
        ``T_s`` of :meth:`Gyro.variance`."""
        s = self.get(kind)
        return None if s is None else self._bound("period") * self._m[self.sensors.index(s)]

    def reset(self, plant: Any) -> None:
        """Start sampling ``plant`` (call after ``plant.reset``): restarts the random streams,
        the gyro bias and the poll count, and drops the queued measurements."""
        _check_plant(plant)
        self._bound("reset")
        self._t0 = V.finite("plant.t", plant.t)
        self._rngs = [np.random.default_rng(np.random.SeedSequence(self._entropy, spawn_key=(_KINDS[s.kind],))) for s in self.sensors]
        self._ws = [s._start(rng) for s, rng in zip(self.sensors, self._rngs, strict=True)]
        self._next = [0] * len(self.sensors)
        self._k = -1
        self._queue: list[tuple[int, float, int, Measurement]] = []
        self._seq = 0

    def poll(self, plant: Any) -> list[Measurement]:
        """Take the readings due at ``plant.t`` and return every measurement that has arrived.

        Returns
        -------
        list of Measurement
            The measurements with ``t_arrived <= plant.t``, not returned before, in order of
            arrival (``t_arrived``; ties in the order of the suite's sensors).
        """
        if self._t0 is None:
            raise ConfigError("SensorSuite.poll: reset(plant) must be called after the plant's reset and before the first poll")
        t = V.finite("plant.t", plant.t)
        x = (t - self._t0) / self.dt
        k = round(x)
        if abs(x - k) > 1e-6:
            raise ConfigError.field("plant.t", t, f"a poll time t0 + k dt (t0 = {self._t0:g} s, dt = {self.dt:g} s)")
        if k < self._k:
            raise ConfigError.field(
                "plant.t", t, f"at or after the previous poll (t = {self._t0 + self._k * self.dt:g} s); call reset(plant) to start again"
            )
        if k > self._k:
            for i, s in enumerate(self.sensors):
                if k >= self._next[i]:
                    m = self._m[i]
                    value = s._read(plant, self._rngs[i], m * self.dt, self._ws[i])
                    value.setflags(write=False)
                    meas = Measurement(t_taken=t, t_arrived=t + s.latency, kind=s.kind, value=value)
                    self._queue.append((k + self._lat[i], meas.t_arrived, self._seq, meas))
                    self._seq += 1
                    self._next[i] = (k // m + 1) * m
            self._k = k
        due = sorted(q for q in self._queue if q[0] <= k)
        self._queue = [q for q in self._queue if q[0] > k]
        return [q[3] for q in due]


# --- the command line's text form -------------------------------------------------------------

_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)(?:e[-+]?\d+)?"
_FORMS = "encoders[:CPR][@RATEHz], gyro[@RATEHz] or pose[@RATEHz][+LATms][~STD], comma-separated (or truth)"
_PATTERNS = {
    "encoders": re.compile(rf"encoders(?::(?P<cpr>\d+))?(?:@(?P<rate>{_NUM})hz)?"),
    "gyro": re.compile(rf"gyro(?:@(?P<rate>{_NUM})hz)?"),
    "pose": re.compile(rf"pose(?:@(?P<rate>{_NUM})hz)?(?:\+(?P<lat>{_NUM})(?P<unit>ms|s))?(?:~(?P<std>{_NUM}))?"),
}


def describe(sensors: SensorSuite | Sequence[_Sensor]) -> str:
    """A short description of sensors for titles and reports, e.g. ``"encoders 2048
    counts/rev, gyro, pose fix 10 Hz 50 ms late (std 10 mm, 10 mrad)"``."""
    items = sensors.sensors if isinstance(sensors, SensorSuite) else list(sensors)
    out = []
    for s in items:
        rate = f" @ {s.rate:g} Hz" if getattr(s, "rate", None) is not None and not isinstance(s, PoseFix) else ""
        if isinstance(s, Encoders):
            out.append(f"encoders {s.counts_per_rev} counts/rev{rate}")
        elif isinstance(s, Gyro):
            out.append(f"gyro{rate}")
        elif isinstance(s, PoseFix):
            sd = np.broadcast_to(np.asarray(s.std, dtype=float), (3,))
            out.append(f"pose fix {s.rate:g} Hz {s.latency * 1e3:g} ms late (std {sd[0] * 1e3:.3g} mm, {sd[2] * 1e3:.3g} mrad)")
        else:
            out.append(type(s).__name__)
    return ", ".join(out)


def parse_sensors(spec: str) -> list[_Sensor]:
    """The sensors of a command-line spec such as ``"encoders,gyro,pose@10Hz+50ms"``.

    Grammar (case-insensitive, parts separated by commas, spaces ignored)::

        spec     := "" | "truth" | part ("," part)*
        part     := "encoders" [":" CPR] ["@" RATE "Hz"]
                  | "gyro" ["@" RATE "Hz"]
                  | "pose" ["@" RATE "Hz"] ["+" LATENCY ("ms" | "s")] ["~" STD]

    ``CPR`` is the counts per revolution (default 2048), ``RATE`` a rate in Hz (default: every
    poll for encoders and gyro, 10 Hz for the pose fix), ``LATENCY`` the pose fix's latency
    (default 50 ms), ``STD`` its noise standard deviation for X, Y (m) and phi (rad) alike
    (default 0.01). Everything not given takes the class defaults. Examples: ``"encoders:4096"``,
    ``"pose@5Hz"``, ``"pose@10Hz+50ms~0.02"``, ``"encoders,gyro@100Hz,pose@10Hz+0.05s"``.

    Returns
    -------
    list of Encoders, Gyro, PoseFix
        In the order given; empty for ``""`` or ``"truth"``.
    """
    spec = V.text("sensors", spec, "a sensor spec such as 'encoders,gyro,pose@10Hz+50ms'")
    s = "".join(spec.split()).lower()
    if s in ("", "truth"):
        return []
    out: list[_Sensor] = []
    for part in s.split(","):
        name = part.split(":")[0].split("@")[0].split("+")[0].split("~")[0]
        pat = _PATTERNS.get(name)
        mt = pat.fullmatch(part) if pat is not None else None
        if mt is None:
            raise ConfigError.field("sensors", part, _FORMS)
        if any(x.kind == name for x in out):
            raise ConfigError.field("sensors", spec, f"at most one {name} part")
        g = mt.groupdict()
        rate = float(g["rate"]) if g.get("rate") else None
        try:
            if name == "encoders":
                out.append(Encoders(int(g["cpr"]) if g["cpr"] else 2048, rate=rate))
            elif name == "gyro":
                out.append(Gyro(rate=rate))
            else:
                kw: dict[str, Any] = {}
                if rate is not None:
                    kw["rate"] = rate
                if g["lat"]:
                    kw["latency"] = float(g["lat"]) * (1e-3 if g["unit"] == "ms" else 1.0)
                if g["std"]:
                    kw["std"] = float(g["std"])
                out.append(PoseFix(**kw))
        except ConfigError as exc:
            raise ConfigError(f"sensors part {part!r}: {exc}") from None
    return out
