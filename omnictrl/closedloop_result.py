"""What a closed-loop run returns: :class:`ClosedLoopResult` (the plant's trajectory, the
reference, what the controller saw and asked for, its status and timing, the estimator's
record) with its figures and reports, saved to and read back from ``.npz``, JSON and CSV.

:func:`omnictrl.closedloop.closed_loop` computes it; it is re-exported there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _display as _d
from .drives import Motor
from .errors import ConfigError
from .estimation.base import EstimationRecord
from .fileio import dumps, savez, write_json, write_text
from .limits import LimitReport, check_limit, limit_report
from .params import Limits
from .trajectory import RESULT_KIND_KEY, STATE_NAMES, STATE_UNITS, Trajectory, read_npz

__all__ = ["ClosedLoopResult", "DriveRecord"]


@dataclass(frozen=True)
class DriveRecord:
    """What a plant's motor drive was sent in a closed loop (volts or amperes).

    Attributes
    ----------
    command : str
        "voltage" or "current".
    unit : str
        "V" or "A".
    asked : numpy.ndarray, shape (K, n)
        The command that makes the controller's torques at the estimate's wheel speeds,
        before the supply's (or the current limit's) clip.
    sent : numpy.ndarray, shape (K, n)
        What was sent: ``asked`` clipped to ``+-bound``.
    bound : float
        ``v_bus`` (V) or ``i_max`` (A).
    """

    command: str
    unit: str
    asked: np.ndarray
    sent: np.ndarray
    bound: float

    @property
    def clipped(self) -> int:
        """Samples where some wheel's command was clipped to the bound."""
        return int(np.sum(np.any(np.abs(self.asked) > self.bound * (1 + 1e-9), axis=1))) if math.isfinite(self.bound) else 0

    def summary(self) -> dict:
        """The peak command and the clipped samples (JSON-ready)."""
        peak = float(np.abs(self.sent).max()) if self.sent.size else 0.0
        return {"command": self.command, f"peak command [{self.unit}]": peak,
                f"bound [{self.unit}]": self.bound if math.isfinite(self.bound) else None,
                "peak asked / bound": (float(np.abs(self.asked).max()) / self.bound) if self.asked.size and math.isfinite(self.bound) else None,
                "clipped [samples]": self.clipped}


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop run.

    Attributes
    ----------
    trajectory : Trajectory
        Plant states at the control samples, applied torques, wheel speeds.
    reference : numpy.ndarray, shape (K+1, 6)
        Reference states at the same times.
    measured : numpy.ndarray, shape (K, 6)
        What the controller saw.
    commanded : numpy.ndarray, shape (K, n)
        What the controller asked for (before delay and saturation).
    status : list of str
        Controller status per sample (NMPC: ``"ok"``, or the fallback used: ``"fallback"``,
        ``"safe"``, ``"stop"``; see :class:`omnictrl.mpc.ControlStep`), or ``"fault"``: the
        estimate could not be used (the estimator raised, or its state was not finite or lay
        outside the controller's validity region) or the controller raised or returned torques
        that are not finite; the wheels were braked on the encoders (see :func:`closed_loop`;
        ``messages`` says which).
    solve_times : numpy.ndarray, shape (K,)
        Controller wall time per sample (s).
    fine : Trajectory
        The plant at its integration step.
    limits_tau, limits_omega : float
        The plant's limits (for the violation counts).
    messages : list of str
        The controller's message per sample: why it fell back ("" when it did not).
    estimation : EstimationRecord or None
        With an estimator in the loop: its estimates and covariances against the true state,
        NEES and NIS (see :class:`omnictrl.estimation.EstimationRecord`); ``measured`` then
        holds the estimates the controller saw.
    drive : DriveRecord or None
        With a plant whose motor takes volts or amperes (``plant.limits.motor``): the commands
        sent to it (the torques above are the controller's; the plant's drive made its own
        from the commands).
    motor : Motor or None
        The plant's motor (``plant.limits.motor``): its supply is one of the limits reported.
    clearance : numpy.ndarray or None, shape (len(fine.t),)
        With obstacles (``closed_loop(..., obstacles=...)``): the gap (m) between the robot's
        footprint and the nearest obstacle at each plant step, negative in a collision
        (:func:`omnictrl.obstacles.clearance`).
    obstacles : tuple
        The obstacles given to ``closed_loop`` as a sequence (empty without, or when they were
        perceived by a function): saved with the run, drawn by :func:`omnictrl.animation.animate`.
    """

    trajectory: Trajectory
    reference: np.ndarray
    measured: np.ndarray
    commanded: np.ndarray
    status: list
    solve_times: np.ndarray
    fine: Trajectory
    limits_tau: float
    limits_omega: float
    name: str = ""
    messages: list = field(default_factory=list)
    estimation: EstimationRecord | None = None
    drive: DriveRecord | None = field(default=None, kw_only=True)
    motor: Motor | None = field(default=None, kw_only=True)
    clearance: np.ndarray | None = field(default=None, kw_only=True)
    obstacles: tuple = field(default=(), kw_only=True)

    def __repr__(self) -> str:
        """Tracking errors, solve times, fallbacks and limits in a few lines."""
        tr, K = self.trajectory, len(self.status)
        dt = f" (dt {_d.num(tr.t[1] - tr.t[0], 's')})" if tr.K else ""
        head = f"{_d.title('ClosedLoopResult', self.name)}: {K} samples over {_d.num(tr.t[-1] - tr.t[0], 's')}{dt}"
        if not K:
            return head
        pe, he = self.position_error, np.abs(self.heading_error)
        err = (
            f"position RMSE {_d.num(np.sqrt(np.mean(pe**2)) * 1e3, 'mm')} (max {_d.num(pe.max() * 1e3, 'mm')}), "
            f"heading RMSE {_d.num(np.sqrt(np.mean(he**2)), 'rad', 3)} (max {_d.num(he.max(), 'rad', 3)})"
        )
        st = np.asarray(self.solve_times, dtype=float) * 1e3
        n = {s: sum(v == s for v in self.status) for s in ("fallback", "safe", "stop", "fault")}
        bad = K - sum(v == "ok" for v in self.status)
        fb = f"fallbacks {bad}" + (f" (shifted plan {n['fallback']}, feed-forward {n['safe']}, stop {n['stop']}, fault {n['fault']})" if bad else "")
        timing = f"solve time median {_d.num(np.median(st), 'ms', 3)} (p95 {_d.num(np.percentile(st, 95), 'ms', 3)}, max {_d.num(st.max(), 'ms', 3)}); {fb}"
        lines = [err, timing, _d.limits_line(self.limits_report)]
        if self.clearance is not None and len(self.clearance):
            cmin = float(np.min(self.clearance))
            lines.append(f"obstacle clearance min {_d.num(cmin * 1e3, 'mm')}" + (" (a collision)" if cmin < 0 else ""))
        if self.estimation is not None:
            es = self.estimation
            nees = es.nees
            ne = f", NEES mean {np.mean(nees):.3g} (6 if consistent)" if nees is not None else ", covariance unbounded (no NEES)"
            lines.append(
                f"estimation ({es.estimator}): position RMSE {_d.num(es.position_rmse * 1e3, 'mm')}, "
                f"heading RMSE {_d.num(es.heading_rmse, 'rad', 3)}{ne}"
            )
        return _d.block(head, lines)

    @property
    def position_error(self) -> np.ndarray:
        """Distance from the reference at each sample (m)."""
        d = self.trajectory.x[:, :2] - self.reference[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    @property
    def heading_error(self) -> np.ndarray:
        """Heading minus reference heading, wrapped to (-pi, pi] (rad)."""
        e = self.trajectory.x[:, 2] - self.reference[:, 2]
        return (e + np.pi) % (2 * np.pi) - np.pi

    @property
    def position_rmse(self) -> float:
        """Root-mean-square distance from the reference over the samples (m)."""
        return float(np.sqrt(np.mean(self.position_error**2)))

    @property
    def position_max_error(self) -> float:
        """Largest distance from the reference at a sample (m)."""
        return float(self.position_error.max())

    @property
    def heading_rmse(self) -> float:
        """Root-mean-square heading error (rad)."""
        return float(np.sqrt(np.mean(self.heading_error**2)))

    @property
    def heading_max_error(self) -> float:
        """Largest absolute heading error (rad)."""
        return float(np.abs(self.heading_error).max())

    @property
    def peak_torque(self) -> float:
        """Largest applied torque magnitude (N m)."""
        return float(np.abs(self.trajectory.u).max())

    @property
    def peak_wheel_speed(self) -> float:
        """Largest wheel speed magnitude at the plant's step (rad/s)."""
        return float(np.abs(self.fine.omega).max())

    @property
    def solve_time_median(self) -> float:
        """Median controller time per sample (s)."""
        return float(np.median(self.solve_times))

    @property
    def solve_time_p95(self) -> float:
        """95th percentile of the controller time per sample (s)."""
        return float(np.percentile(self.solve_times, 95))

    @property
    def solve_time_max(self) -> float:
        """Longest controller time of a sample (s)."""
        return float(np.max(self.solve_times))

    @property
    def fallbacks(self) -> int:
        """Samples without a good solve, whatever was applied instead."""
        return int(sum(s != "ok" for s in self.status))

    @property
    def fallback_counts(self) -> dict[str, int]:
        """Samples by what was applied instead of a good solve: ``"fallback"`` (the shifted
        previous plan), ``"safe"`` (feed-forward torque), ``"stop"`` (braking), ``"fault"``
        (an unusable estimate: braking on the encoders)."""
        return {k: int(sum(s == k for s in self.status)) for k in ("fallback", "safe", "stop", "fault")}

    @property
    def obstacle_stops(self) -> int:
        """Samples of status ``"stop"`` that a good solve decided for an obstacle (braking where
        no motion was found that keeps clear, holding when blocked, or an obstacle's prediction
        that failed): counted in :attr:`fallbacks` but not as solver failures."""
        return int(sum(self._obstacle_stop_mask()))

    def _obstacle_stop_mask(self) -> list[bool]:
        from .obstacles import OBSTACLE_STOPS

        msgs = list(self.messages) + [""] * (len(self.status) - len(self.messages))
        return [s == "stop" and m.startswith(OBSTACLE_STOPS) for s, m in zip(self.status, msgs)]

    @property
    def fallback_reasons(self) -> dict[str, int]:
        """The most frequent fallback messages with their counts (at most five, most frequent
        first; the rest summed under one key)."""
        return dict(self._fallback_summary()["fallback reasons"])

    @property
    def limits_report(self) -> LimitReport:
        """Applied torques (at the control samples) and wheel speeds (at the plant's step)
        against the plant's limits; torques the controller asked for beyond the limit are
        reported as saturation (see :mod:`omnictrl.limits`). With a motor plant: the voltage
        its held torques need (a torque-commanded drive), or the volts (amperes) sent, with
        those asked beyond the bound as saturation (a voltage- or current-commanded one)."""
        dr = self.drive
        lim = Limits(tau_max=self.limits_tau, omega_max=self.limits_omega, motor=self.motor if dr is None else None)
        rep = limit_report(self.trajectory, lim, fine=self.fine, requested=self.commanded)
        if dr is not None:
            # A drive sent volts (or amperes): those are what its limit bounds; what the torques
            # asked for beyond it was clipped (saturation, not a violation).
            what = "motor voltage" if dr.command == "voltage" else "motor current"
            t = self.trajectory.t[:-1]
            rep.checks[what] = check_limit(what, dr.unit, t, dr.sent, dr.bound)
            rep.checks[f"requested {what}"] = check_limit(f"requested {what}", dr.unit, t, dr.asked, dr.bound, kind="saturation")
        return rep

    def _fallback_summary(self) -> dict:
        """Why and for how long the controller fell back: the five most frequent messages
        with their counts, the first fallback, the longest run of samples without a good
        solve (s)."""
        bad = [k for k, s in enumerate(self.status) if s != "ok"]
        if not bad:
            return {"fallback reasons": {}, "first fallback": None, "longest time without a good solve [s]": 0.0}
        msgs = [(self.messages[k] if k < len(self.messages) else "") or "(no message)" for k in bad]
        counts: dict[str, int] = {}
        for m in msgs:
            counts[m] = counts.get(m, 0) + 1
        top = sorted(counts.items(), key=lambda kv: -kv[1])
        reasons = dict(top[:5])
        if len(top) > 5:
            reasons[f"({len(top) - 5} other messages)"] = sum(c for _, c in top[5:])
        run = longest = 0
        held = self._obstacle_stop_mask()
        for s, h in zip(self.status, held):
            run = run + 1 if s != "ok" and not h else 0  # a stop for an obstacle is a good solve's verdict
            longest = max(longest, run)
        t = self.trajectory.t
        dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
        k0 = bad[0]
        first = {"t [s]": float(t[k0]), "status": self.status[k0], "message": msgs[0]}
        return {"fallback reasons": reasons, "first fallback": first, "longest time without a good solve [s]": longest * dt}

    def summary(self) -> dict:
        """Tracking errors, limit violations, timing and failures (JSON-ready). ``fallbacks``
        counts every sample without a good solve, whatever was applied instead (shifted plan,
        feed-forward torque, safe stop; each also counted on its own), with the reasons."""
        n_fail = self.fallbacks
        return {
            "name": self.name,
            "samples": len(self.status),
            "position RMSE [m]": self.position_rmse,
            "position max error [m]": self.position_max_error,
            "heading RMSE [rad]": self.heading_rmse,
            "heading max error [rad]": self.heading_max_error,
            "torque limit violations [samples]": int(np.sum(np.abs(self.trajectory.u) > self.limits_tau * (1 + 1e-9))),
            "wheel-speed limit violations [fine samples]": int(np.sum(np.any(np.abs(self.fine.omega) > self.limits_omega * (1 + 1e-9), axis=1))),
            "peak torque [N m]": self.peak_torque,
            "peak wheel speed [rad/s]": self.peak_wheel_speed,
            "solve time median [ms]": self.solve_time_median * 1e3,
            "solve time p95 [ms]": self.solve_time_p95 * 1e3,
            "solve time max [ms]": self.solve_time_max * 1e3,
            "fallbacks": int(n_fail),
            "fallback: shifted plan [samples]": self.fallback_counts["fallback"],
            "safe-torque samples": self.fallback_counts["safe"],
            "safe-stop samples": self.fallback_counts["stop"],
            "fault samples (estimate or controller)": self.fallback_counts["fault"],
            "solver failures": int(n_fail - self.obstacle_stops),
            "obstacle stops [samples]": self.obstacle_stops,
            **self._fallback_summary(),
            "limits": self.limits_report.to_dict(),
            "estimation": None if self.estimation is None else self.estimation.summary(),
            **({"drive": self.drive.summary()} if self.drive is not None else {}),
            **({"obstacle clearance min [m]": float(np.min(self.clearance)),
                "collision [fine samples]": int(np.sum(self.clearance < 0))} if self.clearance is not None and len(self.clearance) else {}),
        }

    def to_json(self, path: str | Path) -> Path:
        """Write :meth:`summary` as strict JSON, atomically."""
        return write_json(path, self.summary())

    def to_npz(self, path: str | Path) -> Path:
        """Write the run to a NumPy ``.npz`` file (atomically, no pickled objects).

        The file holds the trajectory at the control samples under the keys of
        :meth:`Trajectory.to_npz` (so ``Trajectory.from_npz`` reads it too), the reference,
        measured and commanded signals, the status, message and solve time of every sample,
        the plant at its integration step (``fine.*``), the limits, and :meth:`summary` as
        strict JSON text (``summary_json``). ``.npz`` is appended to a name without it.
        :meth:`from_npz` reads it back. (The controller's predictions are not part of a
        ``ClosedLoopResult``, so they are not saved.)
        """
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        tr, fn = self.trajectory, self.fine
        return savez(
            path,
            **{
                RESULT_KIND_KEY: np.array("ClosedLoopResult"),
                "format": np.array(1),
                "t": tr.t, "x": tr.x, "u": tr.u, "omega": tr.omega, "name": np.array(tr.name),
                "result_name": np.array(self.name),
                "reference": np.asarray(self.reference, dtype=float),
                "measured": np.asarray(self.measured, dtype=float),
                "commanded": np.asarray(self.commanded, dtype=float),
                "status": np.array(list(self.status), dtype=str).reshape(-1),
                "messages": np.array(list(self.messages), dtype=str).reshape(-1),
                "solve_times": np.asarray(self.solve_times, dtype=float),
                "fine.t": fn.t, "fine.x": fn.x, "fine.u": fn.u, "fine.omega": fn.omega, "fine.name": np.array(fn.name),
                "limits_tau": np.array(float(self.limits_tau)),
                "limits_omega": np.array(float(self.limits_omega)),
                "summary_json": np.array(dumps(self.summary())),
                **_estimation_arrays(self.estimation),
                **_drive_arrays(self.drive, self.motor),
                **({"clearance": np.asarray(self.clearance, dtype=float)} if self.clearance is not None else {}),
                **_obstacle_arrays(self.obstacles, self.trajectory.t),
            },
        )

    @classmethod
    def from_npz(cls, path: str | Path) -> ClosedLoopResult:
        """Read a file written by :meth:`to_npz`.

        Raises
        ------
        ConfigError
            The file is missing, unreadable, or not a closed-loop result written by :meth:`to_npz`.
        """
        d = read_npz(path, name="ClosedLoopResult.from_npz(path)")
        kind = str(d[RESULT_KIND_KEY]) if RESULT_KIND_KEY in d else "no result type (not written by ClosedLoopResult.to_npz)"
        if kind != "ClosedLoopResult":
            raise ConfigError.field(f"{path}: {RESULT_KIND_KEY}", kind, "'ClosedLoopResult' (a file written by ClosedLoopResult.to_npz)")
        return cls(
            trajectory=Trajectory(t=d["t"], x=d["x"], u=d["u"], omega=d["omega"], name=str(d["name"])),
            reference=d["reference"],
            measured=d["measured"],
            commanded=d["commanded"],
            status=[str(s) for s in d["status"]],
            solve_times=d["solve_times"],
            fine=Trajectory(t=d["fine.t"], x=d["fine.x"], u=d["fine.u"], omega=d["fine.omega"], name=str(d["fine.name"])),
            limits_tau=float(d["limits_tau"]),
            limits_omega=float(d["limits_omega"]),
            name=str(d["result_name"]),
            messages=[str(m) for m in d["messages"]],
            estimation=_estimation_from(d),
            **_drive_from(d),
            clearance=d["clearance"] if "clearance" in d else None,
            obstacles=_obstacles_from(d),
        )

    def to_csv(self, path: str | Path) -> Path:
        """One row per control sample: time, state, reference, applied torque (and, with a motor
        taking volts or amperes, the commands sent), status, time."""
        path = Path(path)
        tr = self.trajectory
        n = tr.n_wheels
        dr = self.drive
        sent = [] if dr is None else [f"{'V' if dr.unit == 'V' else 'i'}{i + 1}_sent[{dr.unit}]" for i in range(n)]
        head = (
            ["t[s]"]
            + [f"{a}[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"{a}_ref[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"tau{i + 1}[N m]" for i in range(n)]
            + sent
            + ["status", "solve_time[s]"]
        )
        lines = [",".join(head)]
        for k in range(tr.K):
            row = [tr.t[k], *tr.x[k], *self.reference[k], *tr.u[k], *([] if dr is None else dr.sent[k])]
            lines.append(",".join(repr(float(v)) for v in row) + f",{self.status[k]},{float(self.solve_times[k])!r}")
        return write_text(path, "\n".join(lines) + "\n")


def _obstacle_arrays(obstacles: tuple, times: np.ndarray) -> dict:
    """The ``obstacles_json`` entry of a closed-loop ``.npz`` (none without obstacles)."""
    if not obstacles:
        return {}
    from .obstacles import obstacle_records

    return {"obstacles_json": np.array(dumps(obstacle_records(obstacles, times)))}


def _obstacles_from(d) -> tuple:
    """``obstacles`` of :meth:`ClosedLoopResult.from_npz` (absent in older files)."""
    if "obstacles_json" not in d:
        return ()
    import json

    from .obstacles import obstacles_from_records

    return tuple(obstacles_from_records(json.loads(str(d["obstacles_json"]))))


def _drive_arrays(dr: DriveRecord | None, motor: Motor | None) -> dict:
    """The ``drive.*`` and ``motor_json`` entries of a closed-loop ``.npz`` (none without)."""
    out = {} if motor is None else {"motor_json": np.array(dumps(motor.to_dict()))}
    if dr is not None:
        out |= {"drive.command": np.array(dr.command), "drive.unit": np.array(dr.unit), "drive.asked": dr.asked,
                "drive.sent": dr.sent, "drive.bound": np.array(float(dr.bound))}
    return out


def _drive_from(d) -> dict:
    """``drive`` and ``motor`` of :meth:`ClosedLoopResult.from_npz` (absent in older files)."""
    import json

    out: dict = {}
    if "motor_json" in d:
        out["motor"] = Motor.from_dict(json.loads(str(d["motor_json"])), "motor_json")
    if "drive.command" in d:
        out["drive"] = DriveRecord(str(d["drive.command"]), str(d["drive.unit"]), d["drive.asked"], d["drive.sent"], float(d["drive.bound"]))
    return out


def _estimation_arrays(es: EstimationRecord | None) -> dict:
    """The ``est.*`` arrays of a closed-loop ``.npz`` (none without an estimator)."""
    if es is None:
        return {}
    out = {
        "est.estimator": np.array(es.estimator), "est.sensors": np.array(es.sensors), "est.t": es.t, "est.x": es.x, "est.P": es.P, "est.truth": es.truth,
        "est.nis_t": es.nis_t, "est.nis_value": es.nis_value, "est.nis_kind": np.asarray(es.nis_kind, dtype=str),
        "est.nis_dof": es.nis_dof, "est.rejected_kinds": np.array(list(es.rejected), dtype=str),
        "est.rejected_counts": np.array(list(es.rejected.values()), dtype=int),
        "est.event_kinds": np.array(list(es.events), dtype=str), "est.event_counts": np.array(list(es.events.values()), dtype=int),
    }
    if es.d is not None:
        out["est.d"] = es.d
    return out


def _estimation_from(d: dict) -> EstimationRecord | None:
    if "est.x" not in d:
        return None
    return EstimationRecord(
        estimator=str(d["est.estimator"]), sensors=str(d["est.sensors"]) if "est.sensors" in d else "", t=d["est.t"], x=d["est.x"], P=d["est.P"], truth=d["est.truth"],
        d=d.get("est.d"), nis_t=d["est.nis_t"], nis_value=d["est.nis_value"], nis_kind=d["est.nis_kind"],
        nis_dof=d["est.nis_dof"],
        rejected={str(k): int(v) for k, v in zip(d["est.rejected_kinds"], d["est.rejected_counts"])},
        events={str(k): int(v) for k, v in zip(d.get("est.event_kinds", ()), d.get("est.event_counts", ()))},
    )
