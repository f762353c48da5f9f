"""What a real-time run returns: :class:`RealtimeResult`, a
:class:`~omnictrl.ClosedLoopResult` with the loop's timing and link statistics
(:class:`RealtimeStats`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..closedloop import ClosedLoopResult
from ..errors import ConfigError
from ..fileio import savez

__all__ = ["RealtimeResult", "RealtimeStats"]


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
