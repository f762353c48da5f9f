"""Closed-loop simulation: a sampled controller driving a plant, through sensors and an
estimator when given (the controller then sees only the estimate).

The run's result, :class:`ClosedLoopResult`, lives in :mod:`omnictrl.closedloop_result` and
is re-exported here."""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from . import sensors as _sensors
from . import validation as V
from ._interrupt import interruptible, raise_if_interrupted
from .closedloop_result import ClosedLoopResult, DriveRecord
from .controller import Controller, ControlStep, DisturbanceAware, check_controller, check_measurement
from .errors import ConfigError, SolverFailed
from .estimation.base import Estimate, EstimationRecord, Estimator
from .geometry import wheel_speeds_of
from .model import OmniRobot
from .params import Limits
from .plants import Plant, RigidPlant, as_plant
from .plants.base import uses_advance
from .references import Reference, TrajectoryReference
from .simulate import check_state
from .trajectory import Trajectory

__all__ = ["Disturbances", "ClosedLoopResult", "closed_loop"]

log = logging.getLogger(__name__)

#: Plant steps per control period when ``dt_plant`` is not given (1 ms at the default 10 ms,
#: 0.5 ms at 5 ms): RK4's error at that step is far below the effects a controller sees.
DEFAULT_PLANT_SUBSTEPS = 10


@dataclass(frozen=True)
class Disturbances:
    """What the plant and the measurements do that the controller does not expect.

    Parameter mismatch and wheel friction belong to the plant itself: pass a plant built from
    ``params.scaled(mass=1.2, Iz=1.2, friction=...)``.

    Parameters
    ----------
    noise_std : float or sequence of 6 float
        Standard deviation of additive Gaussian measurement noise on each state
        (m, m, rad, m/s, m/s, rad/s).
    seed : int
        Seed of the noise generator (runs are reproducible).
    input_delay : bool
        Apply each command one control sample late (the first sample applies zero torque).
    saturate : bool
        The plant clips torques to its own ``tau_max`` (a real drive does).
    """

    noise_std: float | tuple = 0.0
    seed: int = 0
    input_delay: bool = False
    saturate: bool = True

    def __post_init__(self) -> None:
        allowed = "a finite non-negative std, or 6 of them (m, m, rad, m/s, m/s, rad/s)"
        if np.ndim(self.noise_std) == 0:
            sd = V.nonnegative("Disturbances.noise_std", self.noise_std)
            object.__setattr__(self, "noise_std", sd)
        else:
            a = V.vector("Disturbances.noise_std", self.noise_std, 6)
            if np.any(a < 0):
                raise ConfigError.field("Disturbances.noise_std", a.tolist(), allowed)
            object.__setattr__(self, "noise_std", tuple(float(v) for v in a))
        object.__setattr__(self, "seed", V.seed("Disturbances.seed", self.seed))
        object.__setattr__(self, "input_delay", V.flag("Disturbances.input_delay", self.input_delay))
        object.__setattr__(self, "saturate", V.flag("Disturbances.saturate", self.saturate))

    def std(self) -> np.ndarray:
        """The noise standard deviation of each of the 6 states."""
        return np.broadcast_to(np.asarray(self.noise_std, dtype=float), (6,)).copy()


class _EstimateLog:
    """The estimates of a run, recorded sample by sample."""

    def __init__(self, K: int, n: int) -> None:
        self.t = np.empty(K)
        self.x, self.truth, self.P = np.empty((K, 6)), np.empty((K, 6)), np.empty((K, 6, 6))
        self.d: np.ndarray | None = None
        self.K, self.n = K, n
        self.nis: list[tuple[float, str, float, int]] = []
        self.rejected: dict[str, int] = {}
        self.events: dict[str, int] = {}

    def _count(self, kind: str) -> None:
        self.events[kind] = self.events.get(kind, 0) + 1

    def record_fault(self, k: int, t: float, truth: np.ndarray, kind: str = "fault: estimator raised") -> None:
        """Sample ``k`` at ``t`` (s) without a usable estimate (the estimator raised, or gave
        one that cannot be used): the last one held, counted as ``kind``."""
        prev = k - 1 if k > 0 else None
        self.t[k] = t
        self.x[k] = self.x[prev] if prev is not None else truth
        self.P[k] = self.P[prev] if prev is not None else np.eye(6) * np.inf
        self.truth[k] = truth
        if self.d is not None and prev is not None:
            self.d[k] = self.d[prev]
        self._count(kind)

    def record(self, k: int, e: Estimate, truth: np.ndarray) -> None:
        self.t[k], self.x[k], self.truth[k] = float(e.t), e.x, truth
        self.P[k] = np.asarray(e.P, dtype=float)[:6, :6]
        if e.d is not None:
            if self.d is None:
                self.d = np.zeros((self.K, self.n))
            self.d[k] = e.d
        for kind, value, dof in e.nis:
            self.nis.append((float(e.t), str(kind), float(value), int(dof)))
        for kind in e.rejected:
            self.rejected[str(kind)] = self.rejected.get(str(kind), 0) + 1
        for kind in getattr(e, "events", ()):
            self._count(str(kind))

    def finish(self, estimator: str, sensors: str) -> EstimationRecord:
        nis = self.nis
        return EstimationRecord(
            estimator=estimator,
            sensors=sensors, t=self.t, x=self.x, P=self.P, truth=self.truth, d=self.d,
            nis_t=np.array([r[0] for r in nis], dtype=float), nis_kind=np.array([r[1] for r in nis], dtype=str),
            nis_value=np.array([r[2] for r in nis], dtype=float), nis_dof=np.array([r[3] for r in nis], dtype=int),
            rejected=dict(self.rejected),
            events=dict(self.events),
        )


def _default_run_name(controller: object, reference: Reference) -> str:
    """The label of a closed-loop run without a name: the controller's kind (with the NMPC's
    backend) and the reference's name, e.g. ``"NMPC (rti) on lemniscate"``,
    ``"VelocityLoop on circle"``."""
    kind = type(controller).__name__
    backend = getattr(controller, "backend", None)
    if backend is not None:
        kind += f" ({getattr(backend, 'value', backend)})"
    return f"{kind} on {reference.name}"


def closed_loop(
    plant: Plant | OmniRobot,
    controller: Controller,
    reference: Reference | Trajectory,
    T: float,
    *,
    x0: object | None = None,
    dt_plant: float | None = None,
    disturbances: Disturbances | None = None,
    sensors: _sensors.SensorSuite | Sequence | str | None = None,
    estimator: Estimator | None = None,
    x0_estimate: object | None = None,
    observe: str = "estimate",
    progress: Callable[[int, int], None] | None = None,
    name: str = "",
    obstacles: Sequence | Callable[[float], Sequence] | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` against ``plant`` for ``T`` seconds.

    Parameters
    ----------
    plant : Plant or OmniRobot
        What the torques act on: any :class:`~omnictrl.plants.Plant` (another simulator, a
        bridge to hardware), or an ``OmniRobot``, simulated as a
        :class:`~omnictrl.plants.RigidPlant` (possibly with other parameters than the
        controller's model).
    controller : NMPC, VelocityLoop or any :class:`~omnictrl.controller.Controller`
        Sampled every ``controller.dt`` seconds; given ``reference`` and reset first.
    reference : Reference or Trajectory
    T : float
        Duration (s), a whole number of control periods.
    x0 : array_like, optional
        Initial plant state; the reference's state at t = 0 by default.
    dt_plant : float, optional
        Plant step (s), a whole fraction of the control period; default a tenth. The plant is
        stepped, and its state and wheel speeds recorded, at this step.
    disturbances : Disturbances, optional
        Measurement noise on the true state (without an estimator), input delay, saturation.
    sensors : SensorSuite, sequence of sensors, or str, optional
        What the robot measures (see :mod:`omnictrl.sensors`; a sequence is polled every
        control period, a string is parsed by :func:`omnictrl.sensors.parse_sensors`). Needs an
        ``estimator``; defaults to the estimator's own suite.
    estimator : Estimator, optional
        Turns the measurements into the state the controller sees (:mod:`omnictrl.estimation`).
        ``None``: the controller sees the true state (plus ``disturbances.noise_std``). Its
        disturbance estimate, if it has one, goes to a controller that can use it
        (:class:`~omnictrl.controller.DisturbanceAware`, e.g. the NMPC).
    x0_estimate : array_like, optional
        The estimator's initial mean (default ``x0``: the start is known; its covariance is the
        estimator's own ``P0``).
    observe : {"estimate", "truth"}
        With an estimator: the controller sees the estimate (default), or the true state while
        the estimator still runs and its disturbance estimate still goes to the controller (a
        diagnostic that separates the disturbance estimate's effect from the state estimate's).
    progress : callable(k, K), optional
        Called after each sample (for progress bars).
    name : str, optional
        Label of the result; by default the controller and the reference, e.g.
        ``"NMPC (rti) on lemniscate"``.
    obstacles : sequence or callable, optional
        Obstacles the controller must keep clear of (:mod:`omnictrl.obstacles`: circles
        static, moving or along a path, walls), given to ``controller.set_obstacles`` at the
        start; or a function ``obstacles(t)`` returning those perceived at time ``t`` (s),
        called every sample (a moving obstacle's prediction then starts from what it
        returns). The result's ``clearance`` measures the footprint's gap to them at every
        plant step (for a function, to what it returned for that sample). A function that
        raises is a fault of that sample (the wheels are braked), never an exception.

    Returns
    -------
    ClosedLoopResult
        Tracking errors are the true state against the reference; with an estimator, the
        estimation errors (estimate against the true state), NEES and NIS are reported too.
    """
    setup = _Setup.check(plant, controller, reference, T, x0, dt_plant, disturbances, sensors, estimator, x0_estimate, observe, progress, name)
    run = _Run(setup, _Obstacles.check(obstacles, controller, setup.K))
    # Ctrl-C stops the run, even where CasADi turned it into a fault the loop survives.
    with interruptible():
        for k in range(setup.K):
            run.sample(k)
            raise_if_interrupted()
            if progress is not None:
                progress(k + 1, setup.K)
    return run.result()


@dataclass
class _Setup:
    """The checked inputs of a closed-loop run."""

    plant: Plant
    controller: Controller
    reference: Reference
    dist: Disturbances
    suite: _sensors.SensorSuite | None
    estimator: Estimator | None
    x0: np.ndarray
    x0_estimate: np.ndarray
    observe: str
    K: int
    m: int
    dtc: float
    name: str

    @classmethod
    def check(cls, plant, controller, reference, T, x0, dt_plant, disturbances, sensors, estimator, x0_estimate, observe, progress, name) -> _Setup:
        check_controller(controller)
        dtc = V.positive("controller.dt", controller.dt, unit="s")
        T = V.positive("T", T, unit="s")
        V.sample_count("closed_loop(T, controller.dt)", T, dtc)
        K = int(round(T / dtc))
        if K < 1 or abs(K * dtc - T) > 1e-9 * max(T, 1.0):
            raise ConfigError.field("T", T, f"a positive whole multiple of the control period {dtc} s")
        m = DEFAULT_PLANT_SUBSTEPS
        if dt_plant is not None:
            dt_plant = V.positive("dt_plant", dt_plant, unit="s")
            m = int(round(dtc / dt_plant))
            if m < 1 or abs(m * dt_plant - dtc) > 1e-9 * dtc:
                raise ConfigError.field("dt_plant", dt_plant, f"a whole fraction of the control period {dtc} s")
        V.sample_count("closed_loop(T, dt_plant)", T, dtc / m)
        # A robot is simulated with one RK4 step per plant step, as before the plant interface.
        plant = RigidPlant(plant, max_step=dtc / m) if isinstance(plant, OmniRobot) else as_plant(plant)
        if controller.nu != plant.nu:
            raise ConfigError.field("controller.nu", controller.nu, f"the plant's number of wheels, {plant.nu}")
        if isinstance(reference, Trajectory):
            reference = TrajectoryReference(reference)
        if not isinstance(reference, Reference):
            raise ConfigError.field("reference", type(reference).__name__, "a Reference or a Trajectory")
        if disturbances is not None and not isinstance(disturbances, Disturbances):
            raise ConfigError.field("disturbances", type(disturbances).__name__, "a Disturbances or None")
        dist = disturbances or Disturbances()
        V.callable_or_none("progress", progress, "a callable progress(k, K) or None")
        suite = _suite(sensors, estimator, dtc, dist.seed)
        if estimator is not None and np.any(dist.std()):
            raise ConfigError.field("disturbances.noise_std", dist.noise_std, "0 with an estimator (the sensors model the measurement noise)")
        x0 = reference.state(0.0) if x0 is None else check_state(x0)
        x0e = x0 if x0_estimate is None else check_state(x0_estimate, "x0_estimate")
        observe = V.choice("observe", observe, ("estimate", "truth"))
        name = V.text("name", name) or _default_run_name(controller, reference)
        return cls(plant, controller, reference, dist, suite, estimator, x0, x0e, observe, K, m, dtc, name)


def _suite(sensors, estimator, dtc: float, seed) -> _sensors.SensorSuite | None:
    """The sensor suite of a run (checked against the estimator), or None without one."""
    if estimator is None:
        if sensors is not None and sensors != "" and sensors != []:
            raise ConfigError.field("sensors", V.shown(sensors), "None without an estimator (pass estimator=EKF(...), MHE(...) or Odometry(...))")
        return None
    if not isinstance(estimator, Estimator):
        raise ConfigError.field("estimator", type(estimator).__name__, "an estimator with dt, reset and update (omnictrl.estimation), or None")
    V.same_period("estimator.dt", estimator.dt, dtc, f"the control period {dtc} s")
    if sensors is None:
        sensors = getattr(estimator, "sensors", None)
    if isinstance(sensors, str):
        sensors = _sensors.parse_sensors(sensors)
    if isinstance(sensors, (list, tuple)):
        sensors = _sensors.SensorSuite(list(sensors), dtc, seed=seed)
    if not isinstance(sensors, _sensors.SensorSuite):
        raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite, a list of sensors or a spec such as 'encoders,gyro,pose@10Hz+50ms'")
    if sensors.dt is not None:
        V.same_period("sensors.dt", sensors.dt, dtc, f"the control period {dtc} s (the suite is polled once per sample)")
    own = getattr(estimator, "sensors", None)
    if isinstance(own, _sensors.SensorSuite) and own is not sensors:
        # Other sensors of the same kinds are a mismatch to study (coarser encoders, a noisier
        # fix); a kind the estimator does not know it could not fuse.
        kinds, its = [x.kind for x in sensors.sensors], [x.kind for x in own.sensors]
        if sorted(kinds) != sorted(its):
            raise ConfigError.field("sensors", ", ".join(kinds) or "none", f"the kinds of sensors the estimator fuses: {', '.join(its) or 'none'}")
    if sensors.dt is None:  # a suite without a period is polled at the control period
        sensors.bind(dtc, "controller.dt", "closed_loop")
    return sensors


def _reading(name: str, value: object, n: int) -> np.ndarray:
    """A plant reading as a float vector of ``n`` values, or a one-line ConfigError."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError.field(name, V.shown(value), f"{n} numbers") from None
    if a.size != n:
        raise ConfigError.field(name, f"{a.size} values", f"{n} values (see omnictrl.plants.Plant)")
    return a


class _FaultGuard:
    """What a closed loop does when the estimate cannot be used (an estimator that raised, a
    state that is not finite or lies outside the controller's validity region): the controller
    is not called; the wheels are braked on the encoders' own speeds, within the torque limit,
    until a usable estimate returns (the controller then resumes from it).

    The brake asks the controller's model (``controller.robot``) for the torques that halve the
    body twist the encoders count (``A^T nu / r = omega``) in two samples, scaled down so that
    no torque exceeds the limit; without encoders in the suite, or a controller without a model,
    the wheels get no torque (they coast to rest on their friction).
    """

    def __init__(self, controller: Controller, limits: Limits, x0: np.ndarray, suite: _sensors.SensorSuite | None) -> None:
        self.robot = getattr(controller, "robot", None)
        self.nu = int(controller.nu)
        lim = getattr(controller, "limits", None)
        self.tau_max = float(lim.tau_max if isinstance(lim, Limits) else limits.tau_max)
        # The controller's own validity region (the NMPC's and the exported controller's);
        # without one, only a state that is not finite is unusable.
        self.validity = getattr(controller, "validity", None)
        self.last_x = np.asarray(x0, dtype=float).copy()
        enc = suite.get("encoders") if suite is not None else None
        self.resolution = enc.resolution if enc is not None else None
        self.counts: np.ndarray | None = None
        self.omega: np.ndarray | None = None
        self.dt = 0.0

    def note_encoders(self, measurements: list, dt: float) -> None:
        """The wheel speeds the encoders counted over the last sample (rad/s)."""
        if self.resolution is None:
            return
        for m in measurements:
            if getattr(m, "kind", None) == "encoders":
                c = np.asarray(m.value, dtype=float).reshape(-1)
                if self.counts is not None and self.counts.shape == c.shape:
                    self.omega = (c - self.counts) * self.resolution / dt
                self.counts, self.dt = c, dt

    def check_estimate(self, e: Estimate, n: int) -> str:
        """Why the estimate ``e`` must not reach the controller ("" if it may): a state that is
        not 6 finite numbers or lies outside the validity region, a covariance that is not
        6 x 6 (or larger) and finite, a disturbance that is not ``n`` finite numbers."""
        P = np.asarray(e.P, dtype=float) if e.P is not None else None
        if P is None or P.ndim != 2 or P.shape[0] < 6 or P.shape[1] < 6 or not np.all(np.isfinite(P[:6, :6])):
            return f"estimate P with shape {None if P is None else P.shape}: must be a finite (6, 6) covariance"
        if e.d is not None:
            d = np.asarray(e.d, dtype=float).reshape(-1)
            if d.shape != (n,) or not np.all(np.isfinite(d)):
                return f"estimate d = {d.tolist()}: must be {n} finite numbers (N m)"
        return self.check(e.x)

    def check(self, x: object) -> str:
        """Why the estimate ``x`` must not reach the controller ("" if it may)."""
        try:
            a = check_measurement(x)
            if self.validity is not None:
                self.validity.check(a)
        except ConfigError as exc:
            return f"estimate {exc}"
        except Exception as exc:  # an x that is not even an array of numbers
            return f"estimate x: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        self.last_x = a.copy()
        return ""

    def restart(self, estimator: Estimator, t: float) -> None:
        """Restart an estimator that raised at the last usable estimate (its own P0) at the
        loop's time ``t`` (s: the next readings are then its next step's), with the wheel
        angles the encoders read last where its ``reset`` takes them (the EKF's does)."""
        try:
            if self.counts is not None and "wheel_angles" in inspect.signature(estimator.reset).parameters:
                estimator.reset(self.last_x, None, t, wheel_angles=(self.counts + 0.5) * self.resolution)
            else:
                estimator.reset(self.last_x, None, t)
        except Exception:
            log.warning("closed_loop: the estimator raised and could not be reset; it is called again next sample", exc_info=True)

    def brake(self) -> np.ndarray:
        """The braking torques (N m) on the encoders' wheel speeds."""
        if not isinstance(self.robot, OmniRobot) or self.omega is None or not np.all(np.isfinite(self.omega)) or self.dt <= 0:
            return np.zeros(self.nu)
        r = float(self.robot.params.r)
        twist = np.linalg.lstsq(np.asarray(self.robot.A, dtype=float).T / r, self.omega, rcond=None)[0]
        x = np.concatenate([np.zeros(3), twist])  # body frame: phi = 0
        tau0 = np.asarray(self.robot.inverse_dynamics(x, np.zeros(3)), dtype=float).ravel()
        b = np.asarray(self.robot.inverse_dynamics(x, -twist / (2.0 * self.dt)), dtype=float).ravel() - tau0
        tmax = self.tau_max
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(b > 0, (tmax - tau0) / b, np.where(b < 0, (-tmax - tau0) / b, np.inf))
        s = float(np.clip(np.min(room), 0.0, 1.0)) if room.size else 0.0
        return np.clip(tau0 + s * b, -tmax, tmax)


class _Run:
    """The buffers of a closed-loop run, filled sample by sample."""

    def __init__(self, s: _Setup, obstacles: _Obstacles | None = None) -> None:
        self.s = s
        self.obstacles = obstacles
        K, m, n = s.K, s.m, s.plant.nu
        self.h = s.dtc / m
        s.controller.set_reference(s.reference, K * s.dtc)
        s.controller.reset()
        s.plant.reset(s.x0, 0.0)
        self.rng = np.random.default_rng(s.dist.seed)
        self.std = s.dist.std()
        self.tmax = s.plant.limits.tau_max
        self.X, self.Xf = np.empty((K + 1, 6)), np.empty((K * m + 1, 6))
        self.Wf = np.empty((K * m + 1, n))
        self.U, self.Ucmd, self.Y = np.empty((K, n)), np.empty((K, n)), np.empty((K, 6))
        self.status: list[str] = []
        self.messages: list[str] = []
        self.times = np.empty(K)
        self.X[0] = self.Xf[0] = _reading("plant.state", s.plant.state, 6)
        self.Wf[0] = _reading("plant.wheel_speeds", s.plant.wheel_speeds, n)
        self.advance = uses_advance(s.plant)
        self.pending = np.zeros(n)
        self.last_sent: np.ndarray | None = None
        self.est = _EstimateLog(K, n) if s.estimator is not None else None
        self.faults = _FaultGuard(s.controller, s.plant.limits, s.x0_estimate, s.suite)
        self._setup_drive(s, K, n)
        if s.estimator is not None:
            s.suite.reset(s.plant)
            s.estimator.reset(s.x0_estimate, None, 0.0)

    def _setup_drive(self, s: _Setup, K: int, n: int) -> None:
        """The conversion from torque to the plant motor's command (None: the plant takes torque)."""
        plant_motor = getattr(s.plant.limits, "motor", None)
        self.conv = None
        if plant_motor is None or plant_motor.command == "torque":
            return
        own = getattr(getattr(s.controller, "limits", None), "motor", None)
        self.conv = own if own is not None and own.command == plant_motor.command else plant_motor
        robot = getattr(s.controller, "robot", None)
        params = robot.params if robot is not None else getattr(getattr(s.plant, "robot", None), "params", None)
        if params is None:
            raise ConfigError.field("controller.robot", None, "an OmniRobot (a plant driven by volts or amperes needs the wheel speeds of the estimate)")
        self.speeds_per_twist = np.asarray(params.A).T / float(params.r)
        self.drive_asked, self.drive_sent = np.empty((K, n)), np.empty((K, n))

    def observe(self, k: int) -> tuple[np.ndarray, str]:
        """What the controller sees at sample ``k`` (the estimate, or the (noisy) true state),
        and why it must not see it ("" when it may): an estimator that raised, or an estimate
        that is not finite or lies outside the controller's validity region."""
        s, x = self.s, self.X[k]
        if s.estimator is None:
            return (x + self.rng.normal(0.0, 1.0, 6) * self.std if np.any(self.std) else x.copy()), ""
        ms = s.suite.poll(s.plant)
        self.faults.note_encoders(ms, s.dtc)
        try:
            e = s.estimator.update(ms, self.last_sent)
            if not isinstance(e, Estimate):
                raise ConfigError.field("estimator.update(...)", type(e).__name__, "an Estimate")
        except Exception as exc:
            why = f"the estimator raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            self.est.record_fault(k, k * s.dtc, x)
            self.faults.restart(s.estimator, k * s.dtc)
            return self.faults.last_x.copy(), why
        why = self.faults.check_estimate(e, int(s.controller.nu))
        if why:
            # Not recorded as an estimate (its shape or values may not fit the record).
            self.est.record_fault(k, k * s.dtc, x, kind="fault: unusable estimate")
            return self.faults.last_x.copy(), why
        self.est.record(k, e, x)
        if e.d is not None and isinstance(s.controller, DisturbanceAware):
            s.controller.set_disturbance(e.d)
        return (np.asarray(e.x, dtype=float).copy() if s.observe == "estimate" else x.copy()), ""

    def sample(self, k: int) -> None:
        s = self.s
        t = k * s.dtc
        y, fault = self.observe(k)
        self.Y[k] = y
        obstacle_fault = self.obstacles.update(k, t, self.s.controller) if self.obstacles is not None and not fault else ""
        c0 = time.perf_counter()
        step = None
        if obstacle_fault:
            fault = obstacle_fault
        elif not fault:
            # A controller that raises or returns torques that are not n finite numbers is a
            # fault too (as in realtime.run): the run goes on, braking on the encoders.
            try:
                step = s.controller.step(y, t)
                u_try = np.asarray(step.u, dtype=float).reshape(-1)
                n = int(s.controller.nu)
                if u_try.shape != (n,) or not np.all(np.isfinite(u_try)):
                    fault = f"controller fault: the controller returned torques {u_try.tolist()}: must be {n} finite values"
            except Exception as exc:
                fault = f"controller fault: the controller raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        else:
            fault = f"estimate fault: {fault}"
        if fault:
            # Not the controller's to act on (a bad estimate), or it failed: brake on the encoders.
            step = ControlStep(self.faults.brake(), "fault", 0.0, message=f"{fault}; braking on the encoders")
        self.times[k] = step.solve_time if step.solve_time > 0 else time.perf_counter() - c0
        cmd = np.asarray(step.u, dtype=float).reshape(-1)
        self.Ucmd[k] = cmd
        self.status.append(step.status)
        self.messages.append(str(getattr(step, "message", "") or ""))
        u = self.pending if s.dist.input_delay else cmd
        self.pending = cmd
        if s.dist.saturate:
            u = np.clip(u, -self.tmax, self.tmax)
            cmd = np.clip(cmd, -self.tmax, self.tmax)
        # The estimator is told what was sent (clipped by the drive it knows), not the delay.
        self.last_sent = cmd
        self.U[k] = u
        self._step_plant(k, self._drive_command(k, u, y, None if s.dist.input_delay else step.x_pred))
        self.X[k + 1] = self.Xf[(k + 1) * s.m]

    def _wheel_speeds(self, x: np.ndarray) -> np.ndarray:
        return wheel_speeds_of(self.speeds_per_twist, x)

    def _drive_command(self, k: int, u: np.ndarray, y: np.ndarray, x_pred: np.ndarray | None) -> np.ndarray:
        """What the plant's drive is sent for the torques ``u``: the torques themselves, or, for
        a motor taking volts or amperes, the command that makes them at the wheel speeds the
        controller sees (its estimate ``y``), with the controller's motor model if it has one
        (the plant's own physics then turn it into torque). A voltage is held over the sample
        while the back-EMF moves with the speed: with the controller's prediction of the next
        state (``x_pred``), the voltage is that of the mean of the two speeds, so that the
        sample's mean torque is the one asked (to second order), not its first instant's."""
        conv = self.conv
        if conv is None:
            return u
        w = self._wheel_speeds(y)
        if conv.command == "voltage" and x_pred is not None:
            xp = np.asarray(x_pred, dtype=float)
            if xp.ndim == 2 and xp.shape[0] >= 2 and xp.shape[1] == 6 and np.all(np.isfinite(xp[1])):
                w = 0.5 * (w + self._wheel_speeds(xp[1]))
        asked = conv.voltage(u, w) if conv.command == "voltage" else conv.current(u)
        self.drive_asked[k] = asked
        sent = conv.command_from_torque(u, w)
        self.drive_sent[k] = sent
        return sent

    def _step_plant(self, k: int, u: np.ndarray) -> None:
        """The plant over sample ``k``: ``m`` steps (or one ``advance``), its readings checked."""
        s, m, t = self.s, self.s.m, k * self.s.dtc
        rows = slice(k * m + 1, (k + 1) * m + 1)
        try:
            if self.advance:
                X, W = s.plant.advance(u, self.h, m)
            else:
                X, W = np.empty((m, 6)), np.empty((m, s.plant.nu))
                for i in range(m):
                    s.plant.step(u, self.h)
                    X[i], W[i] = _reading("plant.state", s.plant.state, 6), _reading("plant.wheel_speeds", s.plant.wheel_speeds, s.plant.nu)
        except (ConfigError, SolverFailed):
            raise
        except Exception as exc:
            raise SolverFailed(f"the plant ({type(s.plant).__name__}) raised at t = {t:.4g} s: {type(exc).__name__}: {exc}") from exc
        self.Xf[rows], self.Wf[rows] = X, W
        if not np.all(np.isfinite(self.Xf[rows])):
            raise SolverFailed(f"the plant state became non-finite at t = {t:.4g} s; the torques were {u}")
        t_end = (k + 1) * s.dtc
        if abs(float(s.plant.t) - t_end) > 1e-6 * max(1.0, t_end):
            raise ConfigError.field("plant.t", float(s.plant.t), f"{t_end:g} s after stepping to it (the plant's step(u, dt) must advance its time by dt)")

    def result(self) -> ClosedLoopResult:
        s, K, m = self.s, self.s.K, self.s.m
        t = np.arange(K + 1) * s.dtc
        traj = Trajectory(t=t, x=self.X, u=self.U, omega=self.Wf[::m].copy(), name=s.name or "closed loop")
        fine = Trajectory(t=np.arange(K * m + 1) * self.h, x=self.Xf, u=np.repeat(self.U, m, axis=0), omega=self.Wf, name="plant")
        return ClosedLoopResult(
            trajectory=traj,
            reference=s.reference.state(t),
            measured=self.Y,
            commanded=self.Ucmd,
            status=self.status,
            solve_times=self.times,
            fine=fine,
            limits_tau=self.tmax,
            limits_omega=s.plant.limits.omega_max,
            name=s.name,
            messages=self.messages,
            estimation=None if self.est is None else self.est.finish(type(s.estimator).__name__, _sensors.describe(s.suite)),
            motor=getattr(s.plant.limits, "motor", None),
            drive=None if self.conv is None else DriveRecord(self.conv.command, self.conv.unit, self.drive_asked, self.drive_sent,
                                                              self.conv.v_bus if self.conv.command == "voltage" else self.conv.i_max),
            clearance=None if self.obstacles is None else self.obstacles.clearance(fine, s),
            obstacles=tuple(self.obstacles.fixed or ()) if self.obstacles is not None else (),
        )


class _Obstacles:
    """The obstacles of a closed loop: set once, perceived each sample (a function of time), or
    those the controller already holds (set before, or by an earlier run); and what the
    clearance is measured against."""

    def __init__(self, fixed: list | None, perceive: Callable | None, K: int) -> None:
        self.fixed, self.perceive = fixed, perceive
        self.seen: list[list] = [[] for _ in range(K)]  # per sample, what the function returned

    @classmethod
    def check(cls, obstacles, controller, K: int) -> _Obstacles | None:
        held = getattr(controller, "obstacles", None) if callable(getattr(controller, "set_obstacles", None)) else None
        if obstacles is None:
            # a controller that already holds obstacles keeps clear of them: measure against them
            return cls(list(held), None, K) if isinstance(held, list) and held else None
        if not callable(getattr(controller, "set_obstacles", None)):
            if isinstance(obstacles, (list, tuple)) and not obstacles:
                return None
            raise ConfigError.field("obstacles", V.shown(obstacles), f"None for a {type(controller).__name__}: obstacles need a controller with "
                                    "set_obstacles, such as an NMPC built with MPCOptions(obstacles=...)")
        if callable(obstacles):
            return cls(None, obstacles, K)
        from .obstacles import as_obstacle

        if isinstance(obstacles, (str, bytes)) or not isinstance(obstacles, Sequence):
            raise ConfigError.field("obstacles", V.shown(obstacles), "a sequence of obstacles, a function obstacles(t) -> sequence, or None")
        fixed = [as_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)]
        controller.set_obstacles(fixed)
        return cls(fixed, None, K)

    def update(self, k: int, t: float, controller) -> str:
        """Give the controller what is perceived at ``t``; why it could not be ("" when it was)."""
        if self.perceive is None:
            return ""
        try:
            obs = list(self.perceive(t))
            controller.set_obstacles(obs)
        except Exception as exc:
            return f"obstacle fault: the obstacles function failed ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
        self.seen[k] = controller.obstacles
        return ""

    def clearance(self, fine: Trajectory, s: _Setup) -> np.ndarray:
        """The footprint's gap (m) to the obstacles at every plant step; NaN where an
        obstacle's position could not be had (a PathObstacle function that fails)."""
        # The plant's own body where it has one (its wheels may sit wider than the model's)
        own = getattr(s.plant, "params", None) or getattr(getattr(s.plant, "robot", None), "params", None)
        params = own if hasattr(own, "wheels") else getattr(getattr(s.controller, "robot", None), "params", None)
        if self.perceive is None:
            try:
                from .obstacles import clearance

                return clearance(fine, self.fixed, params)
            except ConfigError:
                pass  # a PathObstacle's function failed on the whole run: sample by sample
        out = np.full(len(fine.t), np.inf)
        for k in range(s.K):
            obs = self.fixed if self.perceive is None else self.seen[k]
            if obs:
                rows = slice(k * s.m, (k + 1) * s.m + 1)
                out[rows] = np.minimum(out[rows], _gaps(SimpleNamespace(t=fine.t[rows], x=fine.x[rows]), obs, params))
        return out


def _gaps(part, obstacles: list, params) -> np.ndarray:
    """The clearance over one sample's plant steps, each obstacle on its own: one whose position
    fails is NaN there (not an exception out of the finished run)."""
    from .obstacles import clearance

    out = np.full(len(part.t), np.inf)
    for o in obstacles:
        try:
            out = np.minimum(out, clearance(part, [o], params))
        except ConfigError:
            out = np.full(len(part.t), np.nan)  # the nearest is not known; NaN stays through minimum
    return out
