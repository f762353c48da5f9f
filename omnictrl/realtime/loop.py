"""The fixed-rate control loop: a controller driving an :class:`~omnictrl.realtime.IO` on
the monotonic clock, with deadline monitoring, a watchdog and a clean stop on Ctrl-C."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import validation as V
from ..controller import Controller, check_controller
from ..errors import ConfigError, SolverFailed
from ..params import Limits
from ..references import Reference, TrajectoryReference
from ..trajectory import Trajectory
from ._tape import CsvRecord, PlantFold, Quantiles, ReferenceChunks, new_records
from .io import IO, PlantMeasurement
from .packet import DROP_REASONS
from .result import RealtimeResult, RealtimeStats

log = logging.getLogger(__name__)

__all__ = ["RealtimeResult", "RealtimeStats", "check_plant", "plot_run", "plot_timing", "run"]

#: How the run ended (:attr:`RealtimeStats.outcome`).
OUTCOMES = ("completed", "watchdog", "interrupted")


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else 0.0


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
    setup = _Setup.check(controller, io, rate_hz, T, reference, watchdog_periods, startup_timeout, limits, brake, name, on_sample, keep, record)
    controller.set_reference(setup.reference, setup.K * setup.period)
    controller.reset()
    loop = _Loop(setup)
    first = loop.first_measurement()
    check_plant(io, first, setup.n, setup.tmax)
    loop.start_clock(first)
    loop.run_samples()
    loop.finish()
    return loop.result()


@dataclass(frozen=True)
class _Setup:
    """The checked arguments of :func:`run`."""

    controller: Controller
    io: IO
    rate: float  # Hz
    period: float  # s
    K: int  # samples asked for
    kw: int  # watchdog periods
    startup_timeout: float  # s
    brake: bool
    on_sample: Callable[[int, int], None] | None
    keep: float | None  # s
    record: str | Path | None
    lim: Limits
    tmax: float  # the torque limit the commands are clipped to (N m)
    n: int  # wheels
    reference: Reference
    name: str

    @classmethod
    def check(cls, controller, io, rate_hz, T, reference, watchdog_periods, startup_timeout, limits, brake, name, on_sample, keep, record) -> _Setup:
        """Check the arguments of :func:`run` (each failure a ConfigError naming the argument)."""
        check_controller(controller)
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
        return cls(controller, io, rate, period, K, kw, startup_timeout, brake, on_sample, keep, record, lim, lim.tau_max, n, reference, name)


class _Loop:
    """A real-time run's state: the ring of the newest samples, the whole run's statistics, the last measurement."""

    def __init__(self, s: _Setup) -> None:
        self.s = s
        n, period = s.n, s.period
        C = self.C = s.K if s.keep is None else max(1, min(s.K, int(math.ceil(s.keep * s.rate - 1e-9))))
        self.X, self.W = np.empty((C, 6)), np.empty((C, n))
        self.U, self.Ucmd = np.zeros((C, n)), np.zeros((C, n))
        self.jitter, self.compute, self.cycle, self.age = np.zeros(C), np.zeros(C), np.zeros(C), np.zeros(C)
        self.fresh = np.zeros(C, dtype=bool)
        self.status = np.empty(C, dtype=object)
        self.messages = np.empty(C, dtype=object)
        self.q = {k: Quantiles() for k in ("jitter", "compute", "cycle", "age")}
        self.held = self.late = self.faults = self.bad_states = 0
        self.outcome, self.stop_time = "completed", None
        self.zeros = np.zeros(n)
        self.last_written = self.zeros
        self.refs = ReferenceChunks(s.reference, period)
        self.fold = PlantFold(self.refs, period)
        self.meas_sumsq = self.head_sumsq = self.meas_max = self.head_max = 0.0
        self.meas_count = 0
        self.io_log = getattr(s.io, "log", None)
        self.seen_seq = None
        self.received = 0
        self.validity = _validity(s.controller, s.lim)
        self.plausible = _validity(s.controller, s.lim, own=False)  # for the plant's record: the default region only
        self.why_bad = ""
        self.rec: CsvRecord | None = None
        self.k_done = 0

    def bad_measurement(self, got: PlantMeasurement, region) -> str:
        """Why the controller must not act on ``got`` in ``region`` ("" if it may)."""
        n = self.s.n
        if np.shape(got.omega) != (n,) or np.shape(got.x) != (6,):
            return f"a measurement of {np.size(got.omega)} wheel speeds and {np.size(got.x)} states (the controller has {n} wheels)"
        om = np.asarray(got.omega, dtype=float)
        wmax = getattr(region, "wheel_speed", None)
        if not np.all(np.isfinite(om)):
            return f"the measured wheel speeds {om.tolist()} rad/s: must be finite"
        if wmax is not None and float(np.max(np.abs(om))) > wmax:
            return f"the measured wheel speeds {om.tolist()} rad/s: must be within {wmax:g} rad/s"
        return _unusable(region, got.x)

    def dropped_bad(self, why: str) -> None:
        """Count a measurement dropped as unusable (a warning the first time)."""
        self.bad_states += 1
        (log.warning if self.bad_states == 1 else log.debug)("realtime.run: measurement dropped: %s", why)

    def first_measurement(self) -> PlantMeasurement:
        """Wait for the first usable measurement (it starts the clock); zero torques on Ctrl-C."""
        s, io = self.s, self.s.io
        t_wait = time.monotonic()
        m: PlantMeasurement | None = None
        try:
            while m is None:
                got = io.read()
                refused = getattr(io, "refused", None)
                if refused:
                    raise SolverFailed(f"the plant refused the hello: {refused}")
                if got is not None and np.shape(got.omega) == (s.n,):
                    self.why_bad = self.bad_measurement(got, self.validity)
                    if self.why_bad:
                        self.dropped_bad(self.why_bad)
                        got = None
                m = got
                if m is None:
                    if time.monotonic() - t_wait > s.startup_timeout:
                        raise self.no_measurement()
                    time.sleep(min(0.001, s.period))
        except KeyboardInterrupt:
            _write_safely(io, self.zeros)
            raise
        return m

    def no_measurement(self) -> SolverFailed:
        """The error when no usable measurement arrived within the startup timeout, with why."""
        io, wait = self.s.io, self.s.startup_timeout
        if self.bad_states:
            return SolverFailed(f"no usable measurement arrived within {wait:g} s from {io!r}: {self.bad_states} dropped, the last: {self.why_bad}")
        drops = {k: v for k, v in (getattr(io, "dropped", None) or {}).items() if v}
        if drops:
            hint = "; raise --max-age (max_age) if the link is slower" if "stale" in drops else ""
            return SolverFailed(
                f"no usable measurement arrived within {wait:g} s from {io!r}: every datagram was dropped "
                f"({', '.join(f'{k} {v}' for k, v in drops.items())}){hint}"
            )
        return SolverFailed(
            f"no measurement arrived within {wait:g} s from {io!r}: is the plant (omnictrl serve-plant) running, "
            "and not serving another client (it takes one at a time)?"
        )

    def start_clock(self, m: PlantMeasurement) -> None:
        """Open the record and start the clock at the first measurement ``m``."""
        s = self.s
        self.rec = CsvRecord(Path(s.record), s.n, s.rate) if s.record is not None else None
        self.start = time.monotonic()
        self.first_t = m.t
        self.last, self.last_new = m, self.start
        self.seq_last_used = m.seq
        self.k_done = 0
        self.x = m.x

    def fold_plant(self, limit_k: int) -> None:
        """Fold the plant's measurements received since the last call into its tracking error."""
        if self.io_log is None:
            return
        recs = new_records(self.io_log, self.seen_seq)
        if recs:
            self.seen_seq = recs[-1].seq
            self.received += len(recs)
            self.fold.feed([r for r in recs if not self.bad_measurement(r, self.plausible)], limit_k)  # the plant's record without what is implausible

    def run_samples(self) -> None:
        """Every sample up to T, a watchdog stop or Ctrl-C; then zero torques (or the brake's)."""
        s = self.s
        try:
            for k in range(s.K):
                if not self.sample(k):
                    break
            else:
                _sleep_until(self.start + s.K * s.period)
                got = s.io.read()
                if got is not None and not self.bad_measurement(got, self.validity):
                    self.last = got
        except KeyboardInterrupt:
            self.outcome, self.stop_time = "interrupted", self.k_done * s.period
        finally:
            # Zero torques at the end, whatever ended the run; a watchdog stop with the
            # controller's braking torques leaves those as the last command (the plant side
            # zeroes them when commands stop: serve-plant --command-timeout).
            if not (self.outcome == "watchdog" and np.any(self.last_written)):
                _write_safely(s.io, self.zeros)
                self.last_written = self.zeros
            if self.rec is not None:
                self.rec.close()

    def sample(self, k: int) -> bool:
        """Sample ``k``: measurement, command (or the watchdog's stop), timing; False on a stop."""
        s, i = self.s, k % self.C
        deadline = self.start + k * s.period
        if k:
            _sleep_until(deadline)
        wake = time.monotonic()
        self.jitter[i] = wake - deadline
        self.measure(k, i)
        if wake - self.last_new > s.kw * s.period:
            # The watchdog: no new measurement for more than kw periods.
            self.watchdog_stop(k, i, wake, deadline)
            return False
        step, cmd, why, elapsed = self.control(k)
        u = np.clip(cmd, -s.tmax, s.tmax)
        s.io.write(u)
        self.last_written = u
        done = time.monotonic()
        self.compute[i] = step.solve_time if step is not None and not why and step.solve_time > 0 else elapsed
        self.cycle[i] = done - deadline
        if done > deadline + s.period:
            self.late += 1
        self.U[i], self.Ucmd[i] = u, cmd
        self.note_status(k, i, step, why)
        # After the command went out: the whole run's statistics and record.
        self.add_timing(i)
        self.held += not self.fresh[i]
        ref = self.refs.at(k)
        if self.fresh[i]:
            self.add_error(self.x, ref)
        if self.rec is not None:
            self.rec.row(k * s.period, self.x, ref, u, self.status[i], self.compute[i])
        self.fold_plant(k + 1)
        self.k_done = k + 1
        if s.on_sample is not None:
            s.on_sample(k + 1, s.K)
        return True

    def measure(self, k: int, i: int) -> None:
        """Read the newest measurement for sample ``k`` (slot ``i``), else hold the last one."""
        got = self.s.io.read() if k else None
        if got is not None:
            why_bad = self.bad_measurement(got, self.validity)
            if why_bad:
                self.dropped_bad(why_bad)
                got = None
        if got is not None:
            self.last, self.last_new = got, time.monotonic()
        self.fresh[i] = k == 0 or got is not None
        self.seq_last_used = self.last.seq
        self.x = self.last.x
        self.age[i] = time.monotonic() - self.last.stamp
        if k == 0:
            self.fold.start(self.first_t + (self.age[0] if 0.0 <= self.age[0] < self.s.period else 0.0))
        self.X[i], self.W[i] = self.x, self.last.omega

    def watchdog_stop(self, k: int, i: int, wake: float, deadline: float) -> None:
        """The safe stop at sample ``k``: the braking torques (or zero) and the outcome ``"watchdog"``."""
        s = self.s
        u = _brake(s.controller, self.x, s.n, s.tmax) if s.brake else self.zeros
        s.io.write(u)
        self.last_written = u
        self.U[i], self.Ucmd[i] = u, u
        self.status[i] = "stop"
        self.messages[i] = f"watchdog: no new usable measurement for {(wake - self.last_new) * 1e3:.1f} ms (> {s.kw} periods)"
        self.cycle[i] = time.monotonic() - deadline
        self.outcome, self.stop_time = "watchdog", k * s.period
        self.k_done = k + 1

    def control(self, k: int) -> tuple[object, np.ndarray, str, float]:
        """The controller's step at sample ``k``: (step, torques, why it faulted or "", time taken)."""
        s = self.s
        c0 = time.perf_counter()
        # Nothing the link or the controller does ends the run with an exception: a
        # controller that raised or returned torques that are not finite is a "fault"
        # sample with the braking torques (the controller's brake(x), else zero). The
        # state was checked when it arrived (bad_measurement).
        why, step, cmd = "", None, self.zeros
        try:
            step = s.controller.step(self.x, k * s.period)
            cmd = np.asarray(step.u, dtype=float).reshape(-1)
            if cmd.shape != (s.n,) or not np.all(np.isfinite(cmd)):
                why = f"the controller returned torques {cmd.tolist()}: must be {s.n} finite values"
        except Exception as exc:
            why = f"the controller raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        c1 = time.perf_counter()
        if why:
            cmd = _brake(s.controller, self.x, s.n, s.tmax) if s.brake else self.zeros
        return step, cmd, why, c1 - c0

    def note_status(self, k: int, i: int, step, why: str) -> None:
        """The status and message of sample ``k``: the controller's, or the fault's."""
        if why:
            self.faults += 1
            (log.warning if self.faults == 1 else log.debug)("realtime.run at t = %.4g s: %s; braking", k * self.s.period, why)
            self.status[i] = "fault"
            self.messages[i] = f"fault: {why}; braking"
        else:
            self.status[i] = step.status
            self.messages[i] = str(getattr(step, "message", "") or "")

    def add_timing(self, i: int) -> None:
        """Add slot ``i``'s jitter, compute, cycle and age to the whole run's quantiles."""
        for key, arr in (("jitter", self.jitter), ("compute", self.compute), ("cycle", self.cycle), ("age", self.age)):
            self.q[key].add(arr[i])

    def add_error(self, x: np.ndarray, ref: np.ndarray) -> None:
        """Add the as-measured position and heading error of ``x`` against ``ref`` (m, rad)."""
        e, h = math.hypot(x[0] - ref[0], x[1] - ref[1]), abs(_wrap(x[2] - ref[2]))
        self.meas_sumsq, self.head_sumsq, self.meas_count = self.meas_sumsq + e * e, self.head_sumsq + h * h, self.meas_count + 1
        self.meas_max, self.head_max = max(self.meas_max, e), max(self.head_max, h)

    def finish(self) -> None:
        """Complete the statistics after the loop: the stop sample, the plant's record, the end state."""
        Kd = self.k_done
        if Kd == 0:  # interrupted before the first sample finished: keep the first measurement
            self.X[0], self.W[0], Kd = self.last.x, self.last.omega, 1
            self.status[0], self.messages[0] = "stop", "interrupted before the first command"
            self.U[0] = self.Ucmd[0] = self.zeros
            self.fresh[0] = True
            for key in self.q:
                self.q[key].add(0.0)
        elif self.outcome == "watchdog":
            # The stop sample (watchdog) is in the arrays but not yet in the statistics.
            i = (Kd - 1) % self.C
            self.add_timing(i)
            self.held += not self.fresh[i]
        self.fold_plant(Kd + 1)
        # The end state is a measurement only if a new one arrived after the last sample's (at
        # the end of the run; not after a watchdog stop, nor at an interrupt during the sleep).
        self.fresh_end = self.k_done > 0 and int(self.last.seq) != int(self.seq_last_used)
        if self.fresh_end:
            self.add_error(self.last.x, self.refs.at(Kd))
        self.Kd = Kd

    def result(self) -> RealtimeResult:
        """The kept window (samples k0 .. Kd-1 and the end state) with the plant's record and the statistics."""
        s, Kd, last = self.s, self.Kd, self.last
        k0 = max(0, Kd - self.C)
        order = np.arange(k0, Kd) % self.C
        t = np.arange(k0, Kd + 1) * s.period
        Xw = np.vstack([self.X[order], last.x[None, :]])
        Ww = np.vstack([self.W[order], np.asarray(last.omega, dtype=float).reshape(1, s.n)])
        tracked = np.concatenate([self.fresh[order], [self.fresh_end]]) if self.k_done > 0 else np.array([True, False])
        traj = Trajectory(t=t, x=Xw, u=self.U[order].copy(), omega=Ww, name=s.name)
        lag = self.fold.t0 - self.first_t if self.fold.t0 is not None else 0.0
        t_from = self.first_t + lag + t[0] - s.period
        plant_log = [r for r in (self.io_log or []) if r.t >= t_from and not self.bad_measurement(r, self.plausible)]
        fine = _fine(plant_log, self.first_t + lag, traj)
        ref_t = s.reference.state(t)
        rt = self.stats(k0, order, t, tracked)
        return RealtimeResult(
            trajectory=traj, reference=ref_t, measured=self.X[order].copy(), commanded=self.Ucmd[order].copy(), status=list(self.status[order]),
            solve_times=self.compute[order].copy(), fine=fine, limits_tau=s.tmax, limits_omega=s.lim.omega_max, name=s.name,
            messages=list(self.messages[order]), realtime=rt,
        )

    def stats(self, k0: int, order: np.ndarray, t: np.ndarray, tracked: np.ndarray) -> RealtimeStats:
        """The timing and link statistics: of the kept window ``order`` and of the whole run."""
        s, io, Kd, rec, mc = self.s, self.s.io, self.Kd, self.rec, self.meas_count
        whole = {
            "samples": int(Kd), "first kept sample": int(k0), "held": int(self.held),
            **{key: qq.stats() for key, qq in self.q.items()},
            "bad measurements": int(self.bad_states), "record rows": None if rec is None else rec.rows, "record error": None if rec is None else rec.error,
        }
        dropped = dict(getattr(io, "dropped", None) or dict.fromkeys(DROP_REASONS, 0))
        dropped["bad_state"] = dropped.get("bad_state", 0) + self.bad_states
        return RealtimeStats(
            rate_hz=s.rate, outcome=self.outcome, watchdog_periods=s.kw, stop_time=self.stop_time, safe_torque=np.asarray(self.last_written, dtype=float),
            jitter=self.jitter[order].copy(), compute=self.compute[order].copy(), cycle=self.cycle[order].copy(), age=self.age[order].copy(),
            fresh=self.fresh[order].copy(), late=self.late,
            dropped=dropped, received=self.received if self.io_log is not None else int(Kd - self.held),
            missing=int(getattr(getattr(io, "receiver", None), "missing", 0)),
            plant_rmse=self.fold.rmse, plant_max_error=self.fold.max if self.fold.count else math.nan, tracked=tracked,
            last_measurement_time=float(t[np.flatnonzero(tracked)[-1]]) if tracked.any() else None,
            whole=whole,
            measured_rmse=math.sqrt(self.meas_sumsq / mc) if mc else math.nan,
            measured_max_error=self.meas_max if mc else math.nan,
            heading_rmse=math.sqrt(self.head_sumsq / mc) if mc else math.nan,
            measured_states=int(mc),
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
    (ms) with their p50, p99 and maximum, and the cycle time over the run. Returns ``(fig,
    axes)``; drawn by :mod:`omnictrl.plotting.realtime`, which documents the figure (imported
    at the call: importing omnictrl loads no matplotlib)."""
    from ..plotting.realtime import plot_timing as draw

    return draw(result, title=title)


def plot_run(result: RealtimeResult, params, *, title: str = ""):
    """:func:`omnictrl.plotting.plot_closed_loop` of a real-time run, with where it stopped:
    drawn up to its last new measurement, the plant's own error beside the error as
    measured, held and stale states marked, a watchdog stop or an interrupt marked on every
    time axis. Returns ``(fig, axes)`` as ``plot_closed_loop``; drawn by
    :mod:`omnictrl.plotting.realtime`, which documents the figure (imported at the call:
    importing omnictrl loads no matplotlib)."""
    from ..plotting.realtime import plot_run as draw

    return draw(result, params, title=title)
