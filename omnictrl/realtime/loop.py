"""The fixed-rate control loop: a controller driving an :class:`~omnictrl.realtime.IO` on
the monotonic clock, with deadline monitoring, a watchdog and a clean stop on Ctrl-C."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import validation as V
from ..closedloop import ClosedLoopResult
from ..control import Controller
from ..errors import ConfigError, SolverFailed
from ..fileio import savez
from ..params import Limits
from ..references import Reference, TrajectoryReference
from ..trajectory import Trajectory
from ._tape import CsvRecord, PlantFold, Quantiles, ReferenceChunks, new_records
from .io import IO, PlantMeasurement
from .packet import DROP_REASONS

log = logging.getLogger(__name__)

__all__ = ["RealtimeResult", "RealtimeStats", "check_plant", "plot_run", "plot_timing", "run"]

#: How the run ended (:attr:`RealtimeStats.outcome`).
OUTCOMES = ("completed", "watchdog", "interrupted")


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else 0.0


@dataclass(frozen=True)
class RealtimeStats:
    """Timing and link statistics of a real-time run.

    Attributes
    ----------
    rate_hz : float
        The loop's rate (Hz); its period is ``1 / rate_hz``.
    outcome : str
        ``"completed"`` (ran for T), ``"watchdog"`` (no new measurement for
        ``watchdog_periods`` periods: safe stop), ``"interrupted"`` (Ctrl-C / SIGTERM).
    watchdog_periods : int
        Periods without a new measurement that trip the watchdog.
    stop_time : float or None
        Loop time of the sample at which the watchdog tripped or the run was interrupted (s).
    safe_torque : numpy.ndarray
        The last torques written (zero after a safe stop, an interrupt or the end) (N m).
    jitter : numpy.ndarray, shape (K,)
        Wake-up time minus the sample's deadline ``start + k / rate_hz`` (s, >= 0).
    compute : numpy.ndarray, shape (K,)
        The controller's time per sample (s).
    cycle : numpy.ndarray, shape (K,)
        Deadline to command written: read, controller, write (s).
    age : numpy.ndarray, shape (K,)
        Age of the measurement used at each sample (s, now minus its stamp; for a held
        measurement the time since it was made).
    fresh : numpy.ndarray of bool, shape (K,)
        Whether a new measurement arrived for the sample (otherwise the last one was held).
    late : int
        Samples whose command went out after the next deadline (the period was overrun).
    dropped : dict
        Datagrams dropped by the IO, by reason.
    received : int
        Measurements accepted over the run.
    missing : int
        Sequence numbers skipped between the measurements the IO accepted (lost on the way, or
        dropped by the IO; a ``bad_state`` measurement was accepted by the IO and is not in it).
    plant_rmse, plant_max_error : float
        The tracking error: position error of the plant against the reference *at the sample
        times*, from the plant's own record (``fine``, interpolated), up to its last
        measurement (m). The result's ``position_rmse`` instead compares the measurement each
        sample used, up to a plant step plus the link's delay old, with the reference at the
        sample's time: larger by about the speed times that age.
    tracked : numpy.ndarray of bool, shape (K+1,), optional
        The states of the trajectory that are a measurement which arrived for that sample
        (the last: one that arrived for the end of the run); held measurements (no new one,
        after a lost packet, after the plant stopped, at an interrupt) are not, and the
        result's tracking metrics leave them out.
    last_measurement_time : float or None
        Loop time of the last sample with a new measurement (s): after it, the torques
        went out with no measurement showing that a plant applied them.
    whole : dict, optional
        The whole run when the arrays above hold only its newest samples (``run(keep=...)``):
        ``"samples"``, ``"first kept sample"``, ``"held"``, ``"jitter"`` / ``"compute"`` /
        ``"cycle"`` / ``"age"`` as ``(p50, p99, max)`` (s; percentiles from a histogram,
        within 1.2 %, the maximum exact), ``"bad measurements"``, ``"record rows"`` and
        ``"record error"``. :meth:`summary` reports these when the run was longer than the
        arrays.
    measured_rmse, measured_max_error : float
        The tracking error as measured over the whole run's states with a new measurement (m).
    heading_rmse : float
        Its heading error over the same states (rad).
    measured_states : int
        How many states those are.
    """

    rate_hz: float
    outcome: str
    watchdog_periods: int
    stop_time: float | None
    safe_torque: np.ndarray
    jitter: np.ndarray
    compute: np.ndarray
    cycle: np.ndarray
    age: np.ndarray
    fresh: np.ndarray
    late: int
    dropped: dict = field(default_factory=dict)
    received: int = 0
    missing: int = 0
    plant_rmse: float = math.nan
    plant_max_error: float = math.nan
    tracked: np.ndarray | None = None
    last_measurement_time: float | None = None
    whole: dict | None = None
    measured_rmse: float = math.nan
    measured_max_error: float = math.nan
    heading_rmse: float = math.nan
    measured_states: int = 0

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def windowed(self) -> bool:
        """Whether the arrays hold only the newest samples of a longer run."""
        return self.whole is not None and int(self.whole.get("samples", 0)) > int(self.jitter.size)

    @property
    def samples(self) -> int:
        """Samples of the whole run."""
        return int(self.whole["samples"]) if self.windowed else int(self.jitter.size)

    @property
    def held_samples(self) -> int:
        """Samples without a new measurement (the last one was used again), whole run."""
        return int(self.whole["held"]) if self.windowed else int(np.sum(~self.fresh))

    def summary(self) -> dict:
        """The statistics as a JSON-ready dict (times in ms)."""
        ms = 1e3

        w = self.windowed

        def stats(a: np.ndarray, key: str) -> dict:
            if w:
                p50, p99, mx = self.whole[key]
                return {"p50": p50 * ms, "p99": p99 * ms, "max": mx * ms}
            return {"p50": _pct(a, 50) * ms, "p99": _pct(a, 99) * ms, "max": float(a.max()) * ms if a.size else 0.0}

        whole = self.whole or {}
        return {
            "rate [Hz]": self.rate_hz,
            "outcome": self.outcome,
            "watchdog periods": self.watchdog_periods,
            "stop time [s]": self.stop_time,
            "samples": self.samples,
            "samples kept in the result (the newest)": int(self.jitter.size),
            "timing percentiles": "from a histogram, within 1.2 % (maximum exact)" if w else "exact",
            "late samples": int(self.late),
            "samples without a new measurement": self.held_samples,
            "states with a new measurement (the tracking metrics are over them)": None if self.tracked is None else int(np.sum(self.tracked)),
            "last new measurement at [s]": self.last_measurement_time,
            "jitter [ms]": stats(self.jitter, "jitter"),
            "compute [ms]": stats(self.compute, "compute"),
            "cycle [ms]": stats(self.cycle, "cycle"),
            "measurement age [ms]": stats(self.age, "age"),
            "as-measured position RMSE over the whole run [m]": _finite_or_none(self.measured_rmse),
            "as-measured position max error over the whole run [m]": _finite_or_none(self.measured_max_error),
            "as-measured heading RMSE over the whole run [rad]": _finite_or_none(self.heading_rmse),
            "bad measurements dropped (wheel count, validity)": int(whole.get("bad measurements", 0) or 0),
            "record": None if whole.get("record rows") is None else {"rows": int(whole["record rows"]), "error": whole.get("record error")},
            "measurements received": int(self.received),
            "measurements missing (sequence gaps)": int(self.missing),
            "plant position RMSE at the samples [m]": _finite_or_none(self.plant_rmse),
            "which is the tracking error": (
                "'plant position RMSE at the samples [m]' (the plant's own record at the sample times, up to its last measurement); "
                "the top-level 'position RMSE [m]' is as measured: the measurement each sample used, a plant step plus the link's delay old, "
                "against the reference at the sample's time (over the states with a new measurement)"
            ),
            "plant position max error at the samples [m]": _finite_or_none(self.plant_max_error),
            "dropped packets": {k: int(v) for k, v in self.dropped.items() if v},
            "dropped packets total": int(sum(self.dropped.values())),
            "last torques [N m]": [float(v) for v in self.safe_torque],
        }

    def line(self) -> str:
        """One line: outcome, late samples, jitter and compute percentiles, drops."""
        s = self.summary()
        j, c = s["jitter [ms]"], s["compute [ms]"]
        return (
            f"{s['outcome']}: {s['samples']} samples at {self.rate_hz:g} Hz, {s['late samples']} late, "
            f"{s['samples without a new measurement']} without a new measurement; jitter p50 {j['p50']:.3f} ms, p99 {j['p99']:.3f} ms, "
            f"max {j['max']:.3f} ms; compute p50 {c['p50']:.3f} ms, p99 {c['p99']:.3f} ms, max {c['max']:.3f} ms; "
            f"{s['measurements received']} measurements ({self.missing} missing), {s['dropped packets total']} dropped"
            + (f" ({', '.join(f'{k} {v}' for k, v in s['dropped packets'].items())})" if s["dropped packets"] else "")
        )


@dataclass(frozen=True)
class RealtimeResult(ClosedLoopResult):
    """A :class:`~omnictrl.ClosedLoopResult` of a real-time run, with its timing.

    ``trajectory`` holds the states *as measured* at the samples (the plant's own record is
    ``fine``, every measurement received, on the plant's clock shifted to the loop's start);
    ``realtime`` holds the loop's timing and link statistics. ``summary()``, ``to_json`` and
    the ``summary_json`` of ``to_npz`` include them; :meth:`timing_to_npz` writes the
    per-sample timing arrays.

    The tracking metrics (``position_rmse``, ``position_max_error``, ``heading_rmse``,
    ``heading_max_error``) are over the states with a new measurement
    (:attr:`RealtimeStats.tracked`): a held measurement (after a lost packet, after the plant
    stopped answering, at an interrupt) compared with the reference at a later time would
    show an error the plant never had. They are *as measured*; the tracking error of the
    plant itself at the sample times is :attr:`RealtimeStats.plant_rmse`.
    """

    realtime: RealtimeStats | None = None

    def __repr__(self) -> str:
        base = super().__repr__()
        rt = self.realtime
        if rt is None:
            return base
        n = int(np.sum(self._tracked())) if isinstance(self._tracked(), np.ndarray) else self.trajectory.x.shape[0]
        plant = f"{rt.plant_rmse * 1e3:.4g} mm (max {rt.plant_max_error * 1e3:.4g} mm)" if math.isfinite(rt.plant_rmse) else "n/a"
        return (
            f"{base}\n  tracking error (the plant at the sample times) RMSE {plant}; as measured, over the {n} states with a new "
            f"measurement: RMSE {self.position_rmse * 1e3:.4g} mm (max {self.position_max_error * 1e3:.4g} mm)\n  realtime {rt.line()}"
        )

    def _tracked(self) -> np.ndarray | slice:
        """The states the tracking metrics are over (all without the statistics)."""
        m = None if self.realtime is None else self.realtime.tracked
        if m is None:
            return slice(None)
        m = np.asarray(m, dtype=bool)
        return m if m.shape == (self.trajectory.x.shape[0],) and m.any() else slice(None)

    @property
    def position_rmse(self) -> float:
        """RMS distance from the reference over the states with a new measurement (m)."""
        return float(np.sqrt(np.mean(self.position_error[self._tracked()] ** 2)))

    @property
    def position_max_error(self) -> float:
        """Largest distance from the reference at a state with a new measurement (m)."""
        return float(self.position_error[self._tracked()].max())

    @property
    def heading_rmse(self) -> float:
        """RMS heading error over the states with a new measurement (rad)."""
        return float(np.sqrt(np.mean(self.heading_error[self._tracked()] ** 2)))

    @property
    def heading_max_error(self) -> float:
        """Largest absolute heading error at a state with a new measurement (rad)."""
        return float(np.abs(self.heading_error[self._tracked()]).max())

    def summary(self) -> dict:
        out = super().summary()
        if self.realtime is not None:
            out["realtime"] = self.realtime.summary()
        return out

    def timing_to_npz(self, path: str | Path) -> Path:
        """The per-sample timing (``jitter``, ``compute``, ``cycle``, ``age``, ``fresh``, s) and
        ``tracked`` (per state, K+1: the states the tracking metrics are over) as ``.npz``."""
        rt = self.realtime
        if rt is None:
            raise ConfigError.field("realtime", None, "the statistics of a real-time run")
        tracked = np.ones(self.trajectory.x.shape[0], dtype=bool) if rt.tracked is None else np.asarray(rt.tracked, dtype=bool)
        return savez(
            Path(path), jitter=rt.jitter, compute=rt.compute, cycle=rt.cycle, age=rt.age, fresh=rt.fresh, tracked=tracked, rate_hz=np.array(rt.rate_hz)
        )


def _limits(controller: object, limits: Limits | None) -> Limits:
    if limits is not None:
        if not isinstance(limits, Limits):
            raise ConfigError.field("limits", type(limits).__name__, "a Limits or None (the controller's)")
        return limits
    lim = getattr(controller, "limits", None)
    if isinstance(lim, Limits):
        return lim
    params = getattr(getattr(controller, "robot", None), "params", None)
    if isinstance(getattr(params, "limits", None), Limits):
        return params.limits
    raise ConfigError.field("limits", None, "given: the controller has no limits or robot to take the torque limit from")


def check_plant(io: IO, first: PlantMeasurement, n_wheels: int, tau_max: float) -> None:
    """Refuse a plant that does not match the controller, before the loop starts.

    The wheel count is that of the first measurement (and of the plant's answer to the hello,
    ``io.plant_info``, when the IO has one); the plant's torque limit, when it states one,
    must be at least the controller's ``tau_max`` (N m): the plant clips every command to its
    own limit, which a controller assuming a larger one does not know.

    Raises
    ------
    ConfigError
        One line naming both values.
    """
    info = getattr(io, "plant_info", None)
    nw = int(np.size(first.omega))
    if info is not None and int(getattr(info, "n_wheels", nw)) != nw:
        nw = int(info.n_wheels)
    if nw != int(n_wheels):
        raise ConfigError(
            f"the plant has {nw} wheels, the controller {int(n_wheels)}: give both ends the same robot "
            "(--four-wheel or --params for serve-plant and for run, or the robot of the export)"
        )
    plant_tau = getattr(info, "tau_max", None)
    if plant_tau is not None and float(tau_max) > float(plant_tau) * (1 + 1e-9):
        raise ConfigError(
            f"the plant's torque limit is {float(plant_tau):g} N m, the controller's {float(tau_max):g} N m: give both ends the same robot "
            "(--params), or the controller a limit no larger than the plant's"
        )


def _sleep_until(deadline: float) -> None:
    """Sleep until ``time.monotonic() >= deadline`` (absolute: no drift accumulates)."""
    while True:
        rest = deadline - time.monotonic()
        if rest <= 0:
            return
        time.sleep(rest)


def run(
    controller: Controller,
    io: IO,
    rate_hz: float,
    T: float,
    *,
    reference: Reference | Trajectory | None = None,
    watchdog_periods: int = 3,
    startup_timeout: float = 5.0,
    limits: Limits | None = None,
    brake: bool = True,
    name: str = "",
    on_sample: Callable[[int, int], None] | None = None,
    keep: float | None = 60.0,
    record: str | Path | None = None,
) -> RealtimeResult:
    """Run ``controller`` on ``io`` at ``rate_hz`` for ``T`` seconds, in real time.

    Parameters
    ----------
    controller : Controller
        Its ``dt`` must be the period ``1 / rate_hz`` (s). Given ``reference`` (or keeping its
        own) and reset before the first sample.
    io : IO
        Where measurements come from and commands go (:class:`~omnictrl.realtime.UDPIO`,
        :class:`~omnictrl.realtime.LocalIO`, a robot bridge).
    rate_hz : float
        Loop rate (Hz).
    T : float
        Duration (s), a whole number of periods.
    reference : Reference or Trajectory, optional
        What to track; default the controller's own reference.
    watchdog_periods : int
        No new measurement for more than this many periods: the safe stop (below) and the end
        of the run with outcome ``"watchdog"``.
    startup_timeout : float
        Longest wait for the first measurement before the clock starts (s); then a
        :class:`~omnictrl.errors.SolverFailed` saying no measurement arrived.
    limits : Limits, optional
        Torque limit the commands are clipped to (default the controller's).
    brake : bool
        On a watchdog stop, write the controller's braking torques at the last measured state
        if it offers them (a public ``brake(x)`` method; clipped to the limit; they stay the
        last command, for the plant side to time out), else zero. Every other ending (T
        reached, Ctrl-C, an error) writes zero torques last.
    name : str, optional
        Label of the result.
    on_sample : callable(k, K), optional
        Called after each sample's command is written (progress).
    keep : float or None
        The result holds the newest ``keep`` seconds of samples (s; None: all of them). The
        statistics (timing percentiles, late and held samples, the tracking errors as
        measured and of the plant) are over the whole run whatever ``keep`` is, so memory
        stays bounded however long the loop runs: about 0.2 kB per sample kept, plus the
        IO's own ring of measurements (:data:`omnictrl.realtime.io.DEFAULT_LOG_SIZE`).
    record : str or Path, optional
        Stream every sample to this CSV as it runs (the columns of
        :meth:`omnictrl.ClosedLoopResult.to_csv`), flushed once a second of loop time: a
        run killed mid-way leaves every sample up to the last flush. A failure to write
        stops the record with a warning (``whole["record error"]`` of the statistics),
        never the loop.

    Returns
    -------
    RealtimeResult
        A :class:`~omnictrl.ClosedLoopResult` (tracking of the measured state, torques,
        status per sample) with :class:`RealtimeStats`; cut at the sample where the watchdog
        tripped or the run was interrupted. A sample whose measured state the controller
        must not act on (not finite, outside its ``validity`` region), or whose controller
        raised or returned torques that are not finite, has status ``"fault"`` with its reason
        in ``messages`` and the braking torques (with ``brake``) or zero: nothing the link or
        the controller does ends the run with an exception. A measurement the controller must
        not act on (another wheel count, not finite, outside its ``validity`` region) is
        dropped and counted (``dropped["bad_state"]``): the sample holds the last usable one,
        and a run of them trips the watchdog.

    Notes
    -----
    Sample ``k`` is due at ``start + k / rate_hz`` on ``time.monotonic()`` (``start``: when the
    first measurement arrived); the loop sleeps until that absolute deadline, so a late sample
    does not shift the ones after it, and a sample that wakes after its deadline runs at once
    (counted in the jitter; a command written after the next deadline counts as late). Each
    sample reads the newest measurement; without a new one the last is used again, for at
    most ``watchdog_periods`` periods. A KeyboardInterrupt (Ctrl-C; SIGTERM under the
    command line) ends the loop: zero torques are written and the result so far returned.
    """
    if not isinstance(controller, Controller):
        raise ConfigError.field("controller", type(controller).__name__, "a controller with dt, set_reference, reset and step")
    for m in ("read", "write", "close"):
        if not callable(getattr(io, m, None)):
            raise ConfigError.field("io", type(io).__name__, "an IO with read(), write(u) and close() (see omnictrl.realtime.IO)")
    rate = V.positive("rate_hz", rate_hz, unit="Hz")
    period = 1.0 / rate
    dtc = V.positive("controller.dt", controller.dt, unit="s")
    if abs(dtc - period) > 1e-9 * period:
        raise ConfigError.field("controller.dt", dtc, f"the loop period 1 / rate_hz = {period:g} s")
    T = V.positive("T", T, unit="s")
    # Memory is bounded with ``keep``; without it every sample is held.
    V.sample_count("run(T, 1 / rate_hz)", T, period, limit=V.MAX_SAMPLES if keep is None else 100 * V.MAX_SAMPLES)
    K = int(round(T * rate))
    if K < 1 or abs(K * period - T) > 1e-9 * max(T, 1.0):
        raise ConfigError.field("T", T, f"a positive whole multiple of the period {period:g} s")
    kw = V.integer("watchdog_periods", watchdog_periods, minimum=1)
    startup_timeout = V.positive("startup_timeout", startup_timeout, unit="s")
    brake = V.flag("brake", brake)
    V.callable_or_none("on_sample", on_sample, "a callable on_sample(k, K) or None")
    if keep is not None:
        keep = V.positive("keep", keep, unit="s")
    if record is not None and not isinstance(record, (str, Path)):
        raise ConfigError.field("record", type(record).__name__, "a path (str or pathlib.Path) of the CSV to stream the samples to, or None")
    if record is not None and (str(record) == "" or Path(record).is_dir()):
        raise ConfigError.field("record", str(record), "a path of a CSV file to write (not a folder)")
    lim = _limits(controller, limits)
    tmax = lim.tau_max
    n = int(controller.nu)
    if reference is None:
        reference = controller.reference
        if reference is None:
            raise ConfigError.field("reference", None, "given, or set on the controller (set_reference)")
    if isinstance(reference, Trajectory):
        reference = TrajectoryReference(reference)
    if not isinstance(reference, Reference):
        raise ConfigError.field("reference", type(reference).__name__, "a Reference or a Trajectory")
    name = V.text("name", name) or f"{type(controller).__name__} on {reference.name} at {rate:g} Hz (real time)"
    controller.set_reference(reference, K * period)
    controller.reset()

    C = K if keep is None else max(1, min(K, int(math.ceil(keep * rate - 1e-9))))
    X, W = np.empty((C, 6)), np.empty((C, n))
    U, Ucmd = np.zeros((C, n)), np.zeros((C, n))
    jitter, compute, cycle, age = np.zeros(C), np.zeros(C), np.zeros(C), np.zeros(C)
    fresh = np.zeros(C, dtype=bool)
    status = np.empty(C, dtype=object)
    messages = np.empty(C, dtype=object)
    q = {k: Quantiles() for k in ("jitter", "compute", "cycle", "age")}
    held = 0
    late = 0
    faults = 0
    bad_states = 0
    outcome, stop_time = "completed", None
    zeros = np.zeros(n)
    last_written = zeros
    refs = ReferenceChunks(reference, period)
    fold = PlantFold(refs, period)
    meas_sumsq = head_sumsq = meas_max = head_max = 0.0
    meas_count = 0
    io_log = getattr(io, "log", None)
    seen_seq = None
    received = 0

    validity = _validity(controller, lim)
    plausible = _validity(controller, lim, own=False)  # for the plant's record: the default region only

    def bad_measurement(got: PlantMeasurement, region=validity) -> str:
        if np.shape(got.omega) != (n,) or np.shape(got.x) != (6,):
            return f"a measurement of {np.size(got.omega)} wheel speeds and {np.size(got.x)} states (the controller has {n} wheels)"
        om = np.asarray(got.omega, dtype=float)
        wmax = getattr(region, "wheel_speed", None)
        if not np.all(np.isfinite(om)):
            return f"the measured wheel speeds {om.tolist()} rad/s: must be finite"
        if wmax is not None and float(np.max(np.abs(om))) > wmax:
            return f"the measured wheel speeds {om.tolist()} rad/s: must be within {wmax:g} rad/s"
        return _unusable(region, got.x)

    def dropped_bad(why: str) -> None:
        nonlocal bad_states
        bad_states += 1
        (log.warning if bad_states == 1 else log.debug)("realtime.run: measurement dropped: %s", why)

    # The first usable measurement starts the clock.
    t_wait = time.monotonic()
    m: PlantMeasurement | None = None
    why_bad = ""
    try:
        while m is None:
            got = io.read()
            refused = getattr(io, "refused", None)
            if refused:
                raise SolverFailed(f"the plant refused the hello: {refused}")
            if got is not None and np.shape(got.omega) == (n,):
                why_bad = bad_measurement(got)
                if why_bad:
                    dropped_bad(why_bad)
                    got = None
            m = got
            if m is None:
                if time.monotonic() - t_wait > startup_timeout:
                    if bad_states:
                        raise SolverFailed(f"no usable measurement arrived within {startup_timeout:g} s from {io!r}: {bad_states} dropped, the last: {why_bad}")
                    drops = {k: v for k, v in (getattr(io, "dropped", None) or {}).items() if v}
                    if drops:
                        hint = "; raise --max-age (max_age) if the link is slower" if "stale" in drops else ""
                        raise SolverFailed(
                            f"no usable measurement arrived within {startup_timeout:g} s from {io!r}: every datagram was dropped "
                            f"({', '.join(f'{k} {v}' for k, v in drops.items())}){hint}"
                        )
                    raise SolverFailed(
                        f"no measurement arrived within {startup_timeout:g} s from {io!r}: is the plant (omnictrl serve-plant) running, "
                        "and not serving another client (it takes one at a time)?"
                    )
                time.sleep(min(0.001, period))
    except KeyboardInterrupt:
        _write_safely(io, zeros)
        raise
    check_plant(io, m, n, tmax)
    rec = CsvRecord(Path(record), n, rate) if record is not None else None
    start = time.monotonic()
    first_t = m.t
    last, last_new = m, start
    seq_last_used = m.seq
    k_done = 0
    x = m.x

    def fold_plant(limit_k: int) -> None:
        nonlocal seen_seq, received
        if io_log is None:
            return
        recs = new_records(io_log, seen_seq)
        if recs:
            seen_seq = recs[-1].seq
            received += len(recs)
            fold.feed([r for r in recs if not bad_measurement(r, plausible)], limit_k)  # the plant's record without what is implausible

    try:
        for k in range(K):
            i = k % C
            deadline = start + k * period
            if k:
                _sleep_until(deadline)
            wake = time.monotonic()
            jitter[i] = wake - deadline
            got = io.read() if k else None
            if got is not None:
                why_bad = bad_measurement(got)
                if why_bad:
                    dropped_bad(why_bad)
                    got = None
            if got is not None:
                last, last_new = got, time.monotonic()
            fresh[i] = k == 0 or got is not None
            seq_last_used = last.seq
            x = last.x
            age[i] = time.monotonic() - last.stamp
            if k == 0:
                fold.start(first_t + (age[0] if 0.0 <= age[0] < period else 0.0))
            X[i], W[i] = x, last.omega
            if wake - last_new > kw * period:
                # The watchdog: no new measurement for more than kw periods.
                u = _brake(controller, x, n, tmax) if brake else zeros
                io.write(u)
                last_written = u
                U[i], Ucmd[i] = u, u
                status[i] = "stop"
                messages[i] = f"watchdog: no new usable measurement for {(wake - last_new) * 1e3:.1f} ms (> {kw} periods)"
                cycle[i] = time.monotonic() - deadline
                outcome, stop_time = "watchdog", k * period
                k_done = k + 1
                break
            c0 = time.perf_counter()
            # Nothing the link or the controller does ends the run with an exception: a
            # controller that raised or returned torques that are not finite is a "fault"
            # sample with the braking torques (the controller's brake(x), else zero). The
            # state was checked when it arrived (bad_measurement).
            why, step, cmd = "", None, zeros
            if not why:
                try:
                    step = controller.step(x, k * period)
                    cmd = np.asarray(step.u, dtype=float).reshape(-1)
                    if cmd.shape != (n,) or not np.all(np.isfinite(cmd)):
                        why = f"the controller returned torques {cmd.tolist()}: must be {n} finite values"
                except Exception as exc:
                    why = f"the controller raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            c1 = time.perf_counter()
            if why:
                cmd = _brake(controller, x, n, tmax) if brake else zeros
            u = np.clip(cmd, -tmax, tmax)
            io.write(u)
            last_written = u
            done = time.monotonic()
            compute[i] = step.solve_time if step is not None and not why and step.solve_time > 0 else c1 - c0
            cycle[i] = done - deadline
            if done > deadline + period:
                late += 1
            U[i], Ucmd[i] = u, cmd
            if why:
                faults += 1
                (log.warning if faults == 1 else log.debug)("realtime.run at t = %.4g s: %s; braking", k * period, why)
                status[i] = "fault"
                messages[i] = f"fault: {why}; braking"
            else:
                status[i] = step.status
                messages[i] = str(getattr(step, "message", "") or "")
            # After the command went out: the whole run's statistics and record.
            for key, arr in (("jitter", jitter), ("compute", compute), ("cycle", cycle), ("age", age)):
                q[key].add(arr[i])
            held += not fresh[i]
            ref = refs.at(k)
            if fresh[i]:
                e, h = math.hypot(x[0] - ref[0], x[1] - ref[1]), abs(_wrap(x[2] - ref[2]))
                meas_sumsq, head_sumsq, meas_count = meas_sumsq + e * e, head_sumsq + h * h, meas_count + 1
                meas_max, head_max = max(meas_max, e), max(head_max, h)
            if rec is not None:
                rec.row(k * period, x, ref, u, status[i], compute[i])
            fold_plant(k + 1)
            k_done = k + 1
            if on_sample is not None:
                on_sample(k + 1, K)
        else:
            _sleep_until(start + K * period)
            got = io.read()
            if got is not None and not bad_measurement(got):
                last = got
    except KeyboardInterrupt:
        outcome, stop_time = "interrupted", k_done * period
    finally:
        # Zero torques at the end, whatever ended the run; a watchdog stop with the
        # controller's braking torques leaves those as the last command (the plant side
        # zeroes them when commands stop: serve-plant --command-timeout).
        if not (outcome == "watchdog" and np.any(last_written)):
            _write_safely(io, zeros)
            last_written = zeros
        if rec is not None:
            rec.close()
    Kd = k_done
    if Kd == 0:  # interrupted before the first sample finished: keep the first measurement
        X[0], W[0], Kd = last.x, last.omega, 1
        status[0], messages[0] = "stop", "interrupted before the first command"
        U[0] = Ucmd[0] = zeros
        fresh[0] = True
        for key in q:
            q[key].add(0.0)
    elif outcome == "watchdog":
        # The stop sample (watchdog) is in the arrays but not yet in the statistics.
        i = (Kd - 1) % C
        for key, arr in (("jitter", jitter), ("compute", compute), ("cycle", cycle), ("age", age)):
            q[key].add(arr[i])
        held += not fresh[i]
    fold_plant(Kd + 1)
    # The end state is a measurement only if a new one arrived after the last sample's (at
    # the end of the run; not after a watchdog stop, nor at an interrupt during the sleep).
    fresh_end = k_done > 0 and int(last.seq) != int(seq_last_used)
    if fresh_end:
        ref = refs.at(Kd)
        e, h = math.hypot(last.x[0] - ref[0], last.x[1] - ref[1]), abs(_wrap(last.x[2] - ref[2]))
        meas_sumsq, head_sumsq, meas_count = meas_sumsq + e * e, head_sumsq + h * h, meas_count + 1
        meas_max, head_max = max(meas_max, e), max(head_max, h)
    # The kept window: samples k0 .. Kd-1 (chronological) and the end state.
    k0 = max(0, Kd - C)
    order = np.arange(k0, Kd) % C
    t = np.arange(k0, Kd + 1) * period
    Xw = np.vstack([X[order], last.x[None, :]])
    Ww = np.vstack([W[order], np.asarray(last.omega, dtype=float).reshape(1, n)])
    tracked = np.concatenate([fresh[order], [fresh_end]]) if k_done > 0 else np.array([True, False])
    traj = Trajectory(t=t, x=Xw, u=U[order].copy(), omega=Ww, name=name)
    lag = fold.t0 - first_t if fold.t0 is not None else 0.0
    plant_log = [r for r in (io_log or []) if r.t >= first_t + lag + t[0] - period and not bad_measurement(r, plausible)]
    fine = _fine(plant_log, first_t + lag, traj)
    ref_t = reference.state(t)
    whole = {
        "samples": int(Kd), "first kept sample": int(k0), "held": int(held),
        **{key: qq.stats() for key, qq in q.items()},
        "bad measurements": int(bad_states), "record rows": None if rec is None else rec.rows, "record error": None if rec is None else rec.error,
    }
    dropped = dict(getattr(io, "dropped", None) or dict.fromkeys(DROP_REASONS, 0))
    dropped["bad_state"] = dropped.get("bad_state", 0) + bad_states
    rt = RealtimeStats(
        rate_hz=rate, outcome=outcome, watchdog_periods=kw, stop_time=stop_time, safe_torque=np.asarray(last_written, dtype=float),
        jitter=jitter[order].copy(), compute=compute[order].copy(), cycle=cycle[order].copy(), age=age[order].copy(), fresh=fresh[order].copy(), late=late,
        dropped=dropped, received=received if io_log is not None else int(Kd - held),
        missing=int(getattr(getattr(io, "receiver", None), "missing", 0)),
        plant_rmse=fold.rmse,
        plant_max_error=fold.max if fold.count else math.nan,
        tracked=tracked,
        last_measurement_time=float(t[np.flatnonzero(tracked)[-1]]) if tracked.any() else None,
        whole=whole,
        measured_rmse=math.sqrt(meas_sumsq / meas_count) if meas_count else math.nan,
        measured_max_error=meas_max if meas_count else math.nan,
        heading_rmse=math.sqrt(head_sumsq / meas_count) if meas_count else math.nan,
        measured_states=int(meas_count),
    )
    return RealtimeResult(
        trajectory=traj, reference=ref_t, measured=X[order].copy(), commanded=Ucmd[order].copy(), status=list(status[order]),
        solve_times=compute[order].copy(), fine=fine, limits_tau=tmax, limits_omega=lim.omega_max, name=name, messages=list(messages[order]), realtime=rt,
    )


def _wrap(a: float) -> float:
    """An angle wrapped to (-pi, pi] (rad)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def _validity(controller: Controller, lim: Limits, *, own: bool = True):
    """What a measured state must satisfy: the controller's own ``validity`` region (with
    ``own``), else the NMPC's default one (positions and headings within 1e6, wheel speeds
    within 10 x the limit) for the controller's robot; None for a controller with neither."""
    region = getattr(controller, "validity", None) if own else None
    if region is not None:
        return region
    robot = getattr(controller, "robot", None)
    if robot is None or not hasattr(robot, "A"):
        return None
    from ..mpc.base import MPCOptions, StateValidity

    return StateValidity(robot, lim, MPCOptions())


def _unusable(validity, x: np.ndarray) -> str:
    """Why the controller must not act on the measured state ``x`` ("" if it may)."""
    if not np.all(np.isfinite(x)):
        return f"the measured state {np.asarray(x).tolist()} is not finite"
    if validity is not None:
        try:
            validity.check(x)
        except ConfigError as exc:
            return f"the measured state {exc}"
    return ""


def _brake(controller: Controller, x: np.ndarray, n: int, tmax: float) -> np.ndarray:
    """The controller's braking torques at ``x`` (its public ``brake(x)``), else zero."""
    safe = getattr(controller, "brake", None)
    if callable(safe) and np.all(np.isfinite(x)):
        try:
            u = np.asarray(safe(x), dtype=float).reshape(n)
            if np.all(np.isfinite(u)):
                return np.clip(u, -tmax, tmax)
        except Exception:
            pass
    return np.zeros(n)


def _write_safely(io: IO, u: np.ndarray) -> None:
    """Write ``u`` (zero torques at the end), also while a second Ctrl-C arrives."""
    for _ in range(3):
        try:
            io.write(u)
            return
        except KeyboardInterrupt:
            continue
        except Exception:
            return


def _fine(log: list[PlantMeasurement], t0: float, traj: Trajectory) -> Trajectory:
    """The plant's own record: every measurement received, its plant time minus ``t0``
    (the loop's clock); the samples themselves when the IO keeps no log."""
    if len(log) >= 2:
        t = np.array([r.t for r in log]) - t0
        keep = np.concatenate([[True], np.diff(t) > 0])
        log = [r for r, k in zip(log, keep) if k]
        t = t[keep]
        if len(log) >= 2:
            return Trajectory(
                t=t, x=np.array([r.x for r in log]), u=np.array([r.u_applied for r in log[1:]]), omega=np.array([r.omega for r in log]), name="plant (as received)"
            )
    return Trajectory(t=traj.t, x=traj.x, u=traj.u, omega=traj.omega, name="plant (samples)")


def plot_timing(result: RealtimeResult, *, title: str = ""):
    """Histograms of a real-time run's timing: wake-up jitter and controller compute time
    (ms), with their p50, p99 and maximum marked, and the cycle time (deadline to command)
    over the run, on a scale set by the cycle times: the period is drawn when they come
    within half of it, else marked on the top edge with how far below it they stay. Returns
    ``(fig, axes)``."""
    from matplotlib.figure import Figure

    rt = result.realtime
    if rt is None:
        raise ConfigError.field("result.realtime", None, "the statistics of a real-time run (omnictrl.realtime.run)")
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    per = rt.period * 1e3
    for ax, data, what in ((axes[0], rt.jitter, "wake-up jitter"), (axes[1], rt.compute, "controller compute time")):
        d = np.asarray(data) * 1e3
        ax.hist(d, bins=min(60, max(5, d.size // 5)), color="C0", alpha=0.8)
        for q, c in ((50, "C1"), (99, "C3")):
            v = _pct(d, q)
            ax.axvline(v, color=c, ls="--", lw=1.2, label=f"p{q} {v:.3f} ms")
        ax.axvline(d.max() if d.size else 0.0, color="k", ls=":", lw=1.0, label=f"max {d.max() if d.size else 0.0:.3f} ms")
        ax.set_xlabel(f"{what} [ms]")
        ax.set_ylabel("samples [-]")
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.18), ncols=3, fontsize=8, frameon=False)
    t = np.arange(rt.cycle.size) * rt.period
    cyc = np.asarray(rt.cycle, dtype=float) * 1e3
    top = float(cyc.max()) if cyc.size else 0.0
    axes[2].plot(t, cyc, ".", ms=2, color="C0", label="cycle time (deadline to command written)")
    # The cycle times set the scale; the period is drawn when they come near it, else marked
    # on the top edge (a 50 ms line over 1-10 ms cycles squashed them into a fifth).
    if top >= 0.5 * per or not top > 0:
        axes[2].axhline(per, color="r", lw=1.0, label=f"period {per:g} ms")
        axes[2].set_ylim(0.0, 1.1 * max(per, top))
    else:
        axes[2].set_ylim(0.0, 1.15 * top)
        axes[2].plot([0.98], [0.985], "^", color="r", ms=6, transform=axes[2].transAxes, clip_on=False, ls="none",
                     label=f"period {per:g} ms, above the view (cycles up to {100 * top / per:.0f} % of it)")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("cycle time [ms]")
    axes[2].legend(loc="upper left", bbox_to_anchor=(0.0, -0.18), ncols=1, fontsize=8, frameon=False)
    head = title or result.name
    fig.suptitle(f"{head}: {rt.outcome}, {rt.late} late of {rt.jitter.size} samples, {rt.held_samples} without a new measurement", fontsize=10)
    return fig, list(axes)


def _stale(rt: RealtimeStats, n_states: int) -> np.ndarray:
    """The states whose measurement, though new, was made long before its sample: older than
    the run's median age by more than half a period (the last datagram of a plant that was
    killed, a burst delayed on the link). Their error is one the plant never had at the
    sample time."""
    out = np.zeros(n_states, dtype=bool)
    age = np.asarray(rt.age, dtype=float)
    fresh = np.asarray(rt.fresh, dtype=bool)
    if age.size and fresh.any():
        k = min(age.size, n_states)
        out[:k] = fresh[:k] & (age[:k] > float(np.median(age[fresh])) + 0.5 * rt.period)
    return out


def _plant_error(result: RealtimeResult, t: np.ndarray, ref: np.ndarray) -> np.ndarray | None:
    """The plant's own position error at the sample times ``t`` (m): its record (``fine``)
    interpolated, NaN outside it; None when the IO kept no record of its own."""
    fine = result.fine
    if fine is None or fine.name != "plant (as received)" or fine.t.size < 2:
        return None
    err = np.full(t.size, np.nan)
    ok = (t >= fine.t[0]) & (t <= fine.t[-1])
    x = np.interp(t[ok], fine.t, fine.x[:, 0])
    y = np.interp(t[ok], fine.t, fine.x[:, 1])
    err[ok] = np.hypot(x - ref[ok, 0], y - ref[ok, 1])
    return err


def _metrics(result: RealtimeResult) -> str:
    """Which error is which, with the figures the console prints: the plant at the sample
    times (the tracking error) and as measured."""
    rt = result.realtime
    upto = f", up to the last measurement at t = {rt.last_measurement_time:.3f} s" if rt.outcome != "completed" and rt.last_measurement_time is not None else ""
    plant = (f"RMSE {rt.plant_rmse * 1e3:.3g} mm, max {rt.plant_max_error * 1e3:.3g} mm" if math.isfinite(rt.plant_rmse)
             else "n/a (no plant record)")
    rmse, mx = (rt.measured_rmse, rt.measured_max_error) if math.isfinite(rt.measured_rmse) else (result.position_rmse, result.position_max_error)
    mask = result._tracked()
    n = rt.measured_states or (int(np.sum(mask)) if isinstance(mask, np.ndarray) else result.trajectory.x.shape[0])
    window = ""
    if rt.windowed:
        t = result.trajectory.t
        window = f"; drawn: the newest {t[-1] - t[0]:.4g} s of the {rt.samples * rt.period:.4g} s run (the errors are over the whole run)"
    return (
        f"tracking error (the plant at the sample times{upto}) {plant}; as measured (the state each sample used, against the "
        f"reference at the sample time, over the {n} states with a new measurement) RMSE {rmse * 1e3:.3g} mm, max {mx * 1e3:.3g} mm{window}"
    )


def plot_run(result: RealtimeResult, params, *, title: str = ""):
    """:func:`omnictrl.plotting.plot_closed_loop` of a real-time run, with where it stopped.

    The run is drawn up to its last state with a new measurement (a held measurement at the
    end, after the plant stopped answering or at an interrupt, would show an error the plant
    never had). The error panel draws the plant's own error at the sample times (its record
    interpolated: the tracking error) next to the error as measured; the title names both,
    with the figures the console prints. The scales (error axes, path colour, zoom) are set
    by the states with a current measurement: held states and stale ones (a new measurement
    made over half a period before the median age, as the last datagram of a killed plant)
    are marked on the error panel, on its edge when the view clips them. A run stopped by the
    watchdog or an interrupt has a vertical line at the stop on every time axis, named in its
    legend, and the torques sent after the last new measurement are drawn dashed on a shaded
    span, labelled "commanded (no plant)" after a watchdog stop (nothing showed a plant
    applying them) or "commanded (not measured)" after an interrupt. Returns ``(fig, axes)``
    as ``plot_closed_loop``.
    """
    import dataclasses

    from ..plotting import _legend_right, plot_closed_loop

    rt = result.realtime
    if rt is None:
        raise ConfigError.field("result.realtime", None, "the statistics of a real-time run (omnictrl.realtime.run)")
    tr = result.trajectory
    t = tr.t
    tracked = None if rt.tracked is None or len(rt.tracked) != len(t) else np.asarray(rt.tracked, dtype=bool)
    e = len(t) - 1 if tracked is None or not tracked.any() else int(np.flatnonzero(tracked)[-1])
    shown = result
    if 1 <= e < len(t) - 1:
        shown = dataclasses.replace(
            result,
            trajectory=Trajectory(t=t[: e + 1], x=tr.x[: e + 1], u=tr.u[:e], omega=tr.omega[: e + 1], name=tr.name),
            reference=result.reference[: e + 1], measured=result.measured[:e], commanded=result.commanded[:e], status=list(result.status[:e]),
            solve_times=result.solve_times[:e], messages=list(result.messages[:e]), realtime=dataclasses.replace(rt, tracked=tracked[: e + 1]),
        )
    else:
        e = len(t) - 1
    current = (np.ones(e + 1, dtype=bool) if tracked is None else tracked[: e + 1].copy()) & ~_stale(rt, e + 1)
    if not current.any():
        current[:] = True
    fig, axes = plot_closed_loop(shown, params, title=title, scaled=current, excluded="held or stale", metrics=_metrics(result),
                                 plant_error=_plant_error(result, t[: e + 1], result.reference[: e + 1]))
    _, ax_e, ax_t, _, _, ax_w, ax_he = axes
    if e < len(t) - 1:
        no_plant = rt.outcome == "watchdog"
        what = "commanded (no plant)" if no_plant else "commanded (not measured)"
        ax_t.axvspan(t[e], t[-1], color="0.88", zorder=0)
        u = np.vstack([tr.u[e:], tr.u[-1:]])
        for i in range(u.shape[1]):
            ax_t.step(t[e:], u[:, i], where="post", ls="--", lw=1, color=f"C{i}", alpha=0.7, label=what + " (shaded)" if i == 0 else None)
    if rt.outcome != "completed" and rt.stop_time is not None:
        # Named in the legends, beside the axes (a text along the line lay over the torques).
        what = {"watchdog": f"watchdog: safe stop at {rt.stop_time:.3f} s", "interrupted": f"interrupted at {rt.stop_time:.3f} s"}[rt.outcome]
        for ax in (ax_e, ax_he, ax_t, ax_w):
            ax.axvline(rt.stop_time, color="darkred", ls="-.", lw=1.2, label=what)
        ax_w.set_xlim(min(ax_w.get_xlim()[0], t[0]), max(ax_w.get_xlim()[1], t[-1] + 0.02 * (t[-1] - t[0])))
    if e < len(t) - 1 or (rt.outcome != "completed" and rt.stop_time is not None):
        for ax in (ax_e, ax_he, ax_t, ax_w):
            _legend_right(ax)
    return fig, axes
