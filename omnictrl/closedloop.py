"""Closed-loop simulation: a sampled controller driving a (possibly different) plant."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _display as _d
from . import validation as V
from .control import Controller
from .errors import ConfigError, SolverFailed
from .fileio import dumps, savez, write_json, write_text
from .limits import LimitReport, limit_report
from .model import OmniRobot
from .params import Limits
from .references import Reference, TrajectoryReference
from .simulate import check_state
from .trajectory import RESULT_KIND_KEY, STATE_NAMES, STATE_UNITS, Trajectory, read_npz

__all__ = ["Disturbances", "ClosedLoopResult", "closed_loop"]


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
        ``"safe"``, ``"stop"``; see :class:`omnictrl.mpc.ControlStep`).
    solve_times : numpy.ndarray, shape (K,)
        Controller wall time per sample (s).
    fine : Trajectory
        The plant at its integration step.
    limits_tau, limits_omega : float
        The plant's limits (for the violation counts).
    messages : list of str
        The controller's message per sample: why it fell back ("" when it did not).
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
        n = {s: sum(v == s for v in self.status) for s in ("fallback", "safe", "stop")}
        bad = K - sum(v == "ok" for v in self.status)
        fb = f"fallbacks {bad}" + (f" (shifted plan {n['fallback']}, feed-forward {n['safe']}, stop {n['stop']})" if bad else "")
        timing = f"solve time median {_d.num(np.median(st), 'ms', 3)} (p95 {_d.num(np.percentile(st, 95), 'ms', 3)}, max {_d.num(st.max(), 'ms', 3)}); {fb}"
        return _d.block(head, [err, timing, _d.limits_line(self.limits_report)])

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
    def limits_report(self) -> LimitReport:
        """Applied torques (at the control samples) and wheel speeds (at the plant's step)
        against the plant's limits; torques the controller asked for beyond the limit are
        reported as saturation (see :mod:`omnictrl.limits`)."""
        lim = Limits(tau_max=self.limits_tau, omega_max=self.limits_omega)
        return limit_report(self.trajectory, lim, fine=self.fine, requested=self.commanded)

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
        for s in self.status:
            run = run + 1 if s != "ok" else 0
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
        pe, he = self.position_error, self.heading_error
        st = self.solve_times
        n_fail = sum(s != "ok" for s in self.status)
        return {
            "name": self.name,
            "samples": len(self.status),
            "position RMSE [m]": float(np.sqrt(np.mean(pe**2))),
            "position max error [m]": float(pe.max()),
            "heading RMSE [rad]": float(np.sqrt(np.mean(he**2))),
            "heading max error [rad]": float(np.abs(he).max()),
            "torque limit violations [samples]": int(np.sum(np.abs(self.trajectory.u) > self.limits_tau * (1 + 1e-9))),
            "wheel-speed limit violations [fine samples]": int(np.sum(np.any(np.abs(self.fine.omega) > self.limits_omega * (1 + 1e-9), axis=1))),
            "peak torque [N m]": float(np.abs(self.trajectory.u).max()),
            "peak wheel speed [rad/s]": float(np.abs(self.fine.omega).max()),
            "solve time median [ms]": float(np.median(st) * 1e3),
            "solve time p95 [ms]": float(np.percentile(st, 95) * 1e3),
            "solve time max [ms]": float(st.max() * 1e3),
            "fallbacks": int(n_fail),
            "fallback: shifted plan [samples]": int(sum(s == "fallback" for s in self.status)),
            "safe-torque samples": int(sum(s == "safe" for s in self.status)),
            "safe-stop samples": int(sum(s == "stop" for s in self.status)),
            "solver failures": int(n_fail),
            **self._fallback_summary(),
            "limits": self.limits_report.to_dict(),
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
        )

    def to_csv(self, path: str | Path) -> Path:
        """One row per control sample: time, state, reference, applied torque, status, time."""
        path = Path(path)
        tr = self.trajectory
        n = tr.n_wheels
        head = (
            ["t[s]"]
            + [f"{a}[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"{a}_ref[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"tau{i + 1}[N m]" for i in range(n)]
            + ["status", "solve_time[s]"]
        )
        lines = [",".join(head)]
        for k in range(tr.K):
            row = [tr.t[k], *tr.x[k], *self.reference[k], *tr.u[k]]
            lines.append(",".join(repr(float(v)) for v in row) + f",{self.status[k]},{float(self.solve_times[k])!r}")
        return write_text(path, "\n".join(lines) + "\n")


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
    plant: OmniRobot,
    controller: Controller,
    reference: Reference | Trajectory,
    T: float,
    *,
    x0: object | None = None,
    dt_plant: float | None = None,
    disturbances: Disturbances | None = None,
    progress: Callable[[int, int], None] | None = None,
    name: str = "",
) -> ClosedLoopResult:
    """Run ``controller`` against ``plant`` for ``T`` seconds.

    Parameters
    ----------
    plant : OmniRobot
        The simulated robot, possibly with other parameters than the controller's model.
    controller : NMPC, VelocityLoop or any :class:`~omnictrl.mpc.Controller`
        Sampled every ``controller.dt`` seconds; given ``reference`` and reset first.
    reference : Reference or Trajectory
    T : float
        Duration (s), a whole number of control periods.
    x0 : array_like, optional
        Initial plant state; the reference's state at t = 0 by default.
    dt_plant : float, optional
        Plant integration step (RK4), a whole fraction of the control period; default a tenth.
    disturbances : Disturbances, optional
    progress : callable(k, K), optional
        Called after each sample (for progress bars).
    name : str, optional
        Label of the result; by default the controller and the reference, e.g.
        ``"NMPC (rti) on lemniscate"``.

    Returns
    -------
    ClosedLoopResult
    """
    if not isinstance(plant, OmniRobot):
        raise ConfigError.field("plant", type(plant).__name__, "an OmniRobot")
    if not isinstance(controller, Controller):
        raise ConfigError.field("controller", type(controller).__name__, "a controller with dt, set_reference, reset and step")
    if controller.nu != plant.nu:
        raise ConfigError.field("controller.nu", controller.nu, f"the plant's number of wheels, {plant.nu}")
    if isinstance(reference, Trajectory):
        reference = TrajectoryReference(reference)
    if not isinstance(reference, Reference):
        raise ConfigError.field("reference", type(reference).__name__, "a Reference or a Trajectory")
    if disturbances is not None and not isinstance(disturbances, Disturbances):
        raise ConfigError.field("disturbances", type(disturbances).__name__, "a Disturbances or None")
    V.callable_or_none("progress", progress, "a callable progress(k, K) or None")
    name = V.text("name", name) or _default_run_name(controller, reference)
    dist = disturbances or Disturbances()
    std = dist.std()
    dtc = V.positive("controller.dt", controller.dt, unit="s")
    T = V.positive("T", T, unit="s")
    V.sample_count("closed_loop(T, controller.dt)", T, dtc)
    K = int(round(T / dtc))
    if K < 1 or abs(K * dtc - T) > 1e-9 * max(T, 1.0):
        raise ConfigError.field("T", T, f"a positive whole multiple of the control period {dtc} s")
    if dt_plant is None:
        m = 10
    else:
        dt_plant = V.positive("dt_plant", dt_plant, unit="s")
        m = int(round(dtc / dt_plant))
        if m < 1 or abs(m * dt_plant - dtc) > 1e-9 * dtc:
            raise ConfigError.field("dt_plant", dt_plant, f"a whole fraction of the control period {dtc} s")
    h = dtc / m
    V.sample_count("closed_loop(T, dt_plant)", T, h)
    Fm = plant.rollout(h, m)
    controller.set_reference(reference, T)
    controller.reset()
    x = reference.state(0.0) if x0 is None else check_state(x0)
    rng = np.random.default_rng(dist.seed)
    n = plant.nu
    tmax = plant.params.limits.tau_max
    X = np.empty((K + 1, 6))
    Xf = np.empty((K * m + 1, 6))
    U = np.empty((K, n))
    Ucmd = np.empty((K, n))
    Y = np.empty((K, 6))
    status: list[str] = []
    messages: list[str] = []
    times = np.empty(K)
    X[0] = Xf[0] = x
    pending = np.zeros(n)
    for k in range(K):
        t = k * dtc
        y = x + rng.normal(0.0, 1.0, 6) * std if np.any(std) else x.copy()
        Y[k] = y
        c0 = time.perf_counter()
        step = controller.step(y, t)
        times[k] = step.solve_time if step.solve_time > 0 else time.perf_counter() - c0
        cmd = np.asarray(step.u, dtype=float).reshape(-1)
        Ucmd[k] = cmd
        status.append(step.status)
        messages.append(str(getattr(step, "message", "") or ""))
        u = pending if dist.input_delay else cmd
        pending = cmd
        if dist.saturate:
            u = np.clip(u, -tmax, tmax)
        U[k] = u
        seg = np.asarray(Fm(x, np.tile(u, (m, 1)).T)).T
        if not np.all(np.isfinite(seg)):
            raise SolverFailed(f"the plant state became non-finite at t = {t:.4g} s; the torques were {u}")
        Xf[k * m + 1 : (k + 1) * m + 1] = seg
        x = seg[-1]
        X[k + 1] = x
        if progress is not None:
            progress(k + 1, K)
    t = np.arange(K + 1) * dtc
    omega = np.asarray(plant.mapped("wheel_speeds", K + 1)(X.T)).T
    traj = Trajectory(t=t, x=X, u=U, omega=omega, name=name or "closed loop")
    tf = np.arange(K * m + 1) * h
    omf = np.asarray(plant.mapped("wheel_speeds", K * m + 1)(Xf.T)).T
    fine = Trajectory(t=tf, x=Xf, u=np.repeat(U, m, axis=0), omega=omf, name="plant")
    return ClosedLoopResult(
        trajectory=traj,
        reference=reference.state(t),
        measured=Y,
        commanded=Ucmd,
        status=status,
        solve_times=times,
        fine=fine,
        limits_tau=tmax,
        limits_omega=plant.params.limits.omega_max,
        name=name,
        messages=messages,
    )
