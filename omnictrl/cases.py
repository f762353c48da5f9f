"""The paper's three open-loop cases (its section 5; closed forms in docs/model.rst)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _display as _d
from . import validation as V
from .errors import ConfigError
from .inverse import force_analysis
from .model import OmniRobot
from .references import ConstantAcceleration
from .simulate import simulate
from .trajectory import Trajectory

__all__ = ["PaperCase", "paper_case"]

#: What a case's limit excess means (said wherever the excess is reported).
PAPER_LIMITS_NOTE = (
    "as the paper publishes it: the paper applies constant torques for the whole case with no wheel-speed limit, "
    "so this excess is the paper's open-loop result reproduced, not a fault of the run; a drive held to the limit "
    "saturates instead, and the planner, the NMPC and the velocity loop keep within it"
)

_TEXT = {
    1: (
        "Case 1: 1 N along X",
        "motion along X only; Y and phi stay 0 (Fig. 7)",
    ),
    2: (
        "Case 2: 1 N m about Z",
        "X and Y stay 0; phi grows (Fig. 8)",
    ),
    3: (
        "Case 3: case-1 torques from [1, 1, phi0]",
        "phi stays phi0; X and Y grow on the line along the initial heading (Figs. 9-10)",
    ),
}


@dataclass(frozen=True)
class PaperCase:
    """One of the paper's open-loop cases.

    Attributes
    ----------
    k : int
        Case number, 1-3.
    title, expected : str
        What is applied, and what the paper reports.
    x0 : numpy.ndarray, shape (6,)
        Initial state (at rest).
    tau : numpy.ndarray, shape (n,)
        Constant wheel torques (N m) from the force analysis.
    T : float
        Duration (s).
    F_w : numpy.ndarray, shape (3,)
        The world force/torque ``[F_wx, F_wy, tau_m]`` the torques were computed for.
    """

    k: int
    title: str
    expected: str
    x0: np.ndarray
    tau: np.ndarray
    T: float
    F_w: np.ndarray

    def __repr__(self) -> str:
        """The case's title, torques, duration, start and what the paper reports."""
        head = f"PaperCase {self.k}: {self.title}"
        applied = f"tau = {_d.nums(self.tau, 'N m')} for {_d.num(self.T, 's')} from x0 = {_d.nums(self.x0)}"
        return _d.block(head, [applied, f"F_w = {_d.nums(self.F_w)} (N, N, N m)", f"expected: {self.expected}"])

    def simulate(self, robot: OmniRobot, dt: float = 1e-3, **kw) -> Trajectory:
        """Roll the case out on ``robot`` (see :func:`omnictrl.simulate`)."""
        return simulate(robot, self.x0, self.tau, self.T, dt, name=f"case{self.k}", **kw)

    def acceleration(self, robot: OmniRobot) -> np.ndarray:
        """The case's constant world acceleration ``qdd`` (m/s^2, rad/s^2), friction-free.

        The body wrench ``w = B tau`` is constant. Either it has no torque component, and then
        ``omega`` stays 0 and the body accelerates at ``Mbar^-1 w`` along a fixed line; or it is
        a pure torque, and then the body spins up in place at ``(Mbar^-1 w)_z``. Valid when
        ``Mbar`` decouples translation from rotation, as for the paper's and every symmetric
        layout; a ConfigError otherwise.
        """
        if robot.params.friction != 0.0:
            raise ConfigError.field("robot.params.friction", robot.params.friction, "0 for the closed form")
        if robot.params.coulomb != 0.0:
            raise ConfigError.field("robot.params.coulomb", robot.params.coulomb, "0 for the closed form")
        if robot.params.yaw_damping != 0.0:
            raise ConfigError.field("robot.params.yaw_damping", robot.params.yaw_damping, "0 for the closed form")
        if robot.params.has_slope:
            raise ConfigError.field("robot.params.slope_x, slope_y", (robot.params.slope_x, robot.params.slope_y), "0 for the closed form (a level floor)")
        a = np.linalg.solve(robot.Mbar, robot.B @ self.tau)
        scale = max(1.0, float(np.abs(a).max()))
        rot = abs(a[2]) > 1e-12 * scale
        trans = np.hypot(a[0], a[1]) > 1e-12 * scale
        if rot and trans:
            raise ConfigError(
                "closed form: this robot's Mbar couples the case's translation and rotation; "
                "no closed form (simulate instead)"
            )
        if rot:
            return np.array([0.0, 0.0, a[2]])
        c, s = math.cos(self.x0[2]), math.sin(self.x0[2])
        return np.array([c * a[0] - s * a[1], s * a[0] + c * a[1], 0.0])

    def reference(self, robot: OmniRobot) -> ConstantAcceleration:
        """The case's exact motion as a reference (see :meth:`acceleration`)."""
        return ConstantAcceleration(self.x0[:3], self.x0[3:], self.acceleration(robot), duration=self.T, name=f"case{self.k}")

    def closed_form(self, robot: OmniRobot, t: np.ndarray) -> np.ndarray:
        """The exact solution ``x(t)``, shape (len(t), 6), for a friction-free robot."""
        return self.reference(robot).state(np.asarray(t, dtype=float).reshape(-1))


def paper_case(k: int, robot: OmniRobot | None = None, *, phi0: float = math.pi / 4, T: float = 10.0) -> PaperCase:
    """The paper's open-loop case ``k`` for ``robot`` (the default robot when omitted).

    Parameters
    ----------
    k : {1, 2, 3}
        1: ``F_w = [1, 0, 0]`` from rest at the origin; 2: ``tau_m = 1 N m`` from rest at the
        origin; 3: case 1's torques from ``[1, 1, phi0]``.
    robot : OmniRobot, optional
        Robot whose force analysis gives the torques; for more than three wheels the
        least-norm torques.
    phi0 : float
        Initial heading of case 3 (rad). Illegible in the seed ("[1,1,?]"); pi/4 by default.
    T : float
        Duration (s); the paper's figures end at 10 s.

    Returns
    -------
    PaperCase
    """
    if k not in (1, 2, 3) or isinstance(k, bool):
        raise ConfigError.field("k", k, "1, 2 or 3")
    # Beyond 1e6 rad a float64 heading keeps less than 1e-10 rad of resolution, and cos/sin of
    # it is meaningless for a model whose accuracy is checked to 1e-11 (the NMPC refuses it too).
    phi0 = V.in_range("phi0", phi0, -1e6, 1e6, unit="rad")
    T = V.positive("T", T, unit="s")
    if robot is None:
        robot = OmniRobot()
    F_w = np.array([0.0, 0.0, 1.0]) if k == 2 else np.array([1.0, 0.0, 0.0])
    tau = force_analysis(robot, 0.0, F_w)
    x0 = np.zeros(6)
    if k == 3:
        x0[:3] = [1.0, 1.0, phi0]
    title, expected = _TEXT[k]
    return PaperCase(k=k, title=title, expected=expected, x0=x0, tau=tau, T=float(T), F_w=F_w)


def case_invariants(case: PaperCase, traj: Trajectory) -> dict[str, float]:
    """The quantities that the paper says stay at their initial value, as max deviations.

    Case 1: ``|Y|`` and ``|phi|``; case 2: ``|X|`` and ``|Y|``; case 3: ``|phi - phi0|`` and
    the distance from the line through ``(1, 1)`` along the initial heading (m, rad).
    """
    x = traj.x
    if case.k == 1:
        return {"max|Y| [m]": float(np.abs(x[:, 1]).max()), "max|phi| [rad]": float(np.abs(x[:, 2]).max())}
    if case.k == 2:
        return {"max|X| [m]": float(np.abs(x[:, 0]).max()), "max|Y| [m]": float(np.abs(x[:, 1]).max())}
    phi0 = case.x0[2]
    off = -(x[:, 0] - case.x0[0]) * math.sin(phi0) + (x[:, 1] - case.x0[1]) * math.cos(phi0)
    return {
        "max|phi-phi0| [rad]": float(np.abs(x[:, 2] - phi0).max()),
        "max distance from heading line [m]": float(np.abs(off).max()),
    }


def write_case_report(robot: OmniRobot, out_dir, *, phi0: float = math.pi / 4, dt: float = 1e-3) -> dict:
    """Simulate the three cases and write CSV, figures and a summary into ``out_dir``.

    Files: ``case{k}.csv``, ``case{k}.png`` (Figs. 7-9: path with footprints; X, Y, phi),
    ``case{k}_wheels.png`` (torques and wheel speeds with the limits and any violation),
    ``case3_xy_time.png`` (Fig. 10), ``summary.json`` and ``summary.md``, all written
    atomically. The paper's cases ignore the motors' limits; each case's summary says whether
    and where the robot's limits are exceeded (``"limits"``, see :mod:`omnictrl.limits`).

    Returns
    -------
    dict
        The summary (also in ``summary.json``).
    """
    from pathlib import Path

    from .fileio import savefig, write_json, write_text
    from .plotting import plot_case, plot_wheels, plot_xy_time

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"robot": robot.params.name, "dt [s]": dt, "cases": []}
    lines = [f"# The paper's open-loop cases on `{robot.params.name}`", ""]
    for k in (1, 2, 3):
        case = paper_case(k, robot, phi0=phi0)
        traj = case.simulate(robot, dt=dt)
        traj.to_csv(out / f"case{k}.csv")
        lim = traj.limit_report(robot.params.limits)
        warn = "" if lim.ok else "\n" + "; ".join(
            f"{c.quantity} limit {c.limit:g} {c.unit} exceeded from t = {c.t_first:.3g} s, worst {c.ratio_text} at t = {c.t_worst:.3g} s"
            for c in lim.violations
        )
        fig, _ = plot_case(traj, robot.params, title=f"{case.title}: {case.expected}{warn}")
        savefig(fig, out / f"case{k}.png", dpi=110)
        fig, _ = plot_wheels(traj, robot.params.limits, title=f"{case.title}: wheels", report=lim)
        savefig(fig, out / f"case{k}_wheels.png", dpi=110)
        inv = case_invariants(case, traj)
        entry = {
            "case": k,
            "title": case.title,
            "expected": case.expected,
            "x0": case.x0.tolist(),
            "tau [N m]": case.tau.tolist(),
            "tau / r [N] (as the paper prints it)": (case.tau / robot.params.r).tolist(),
            "final state": traj.x[-1].tolist(),
            "invariants": inv,
            "limits": lim.to_dict(),
        }
        if not lim.ok:
            entry["limits note"] = PAPER_LIMITS_NOTE
        if robot.params.friction == 0.0 and robot.params.coulomb == 0.0 and robot.params.yaw_damping == 0.0 and not robot.params.has_slope:
            try:
                err = float(np.abs(case.closed_form(robot, traj.t) - traj.x).max())
                entry["max |x - closed form|"] = err
            except ConfigError:  # a coupled Mbar has no closed form
                pass
        summary["cases"].append(entry)
        X, Y, phi = traj.x[-1, :3]
        lines += [
            f"## {case.title}",
            f"- expected (paper): {case.expected}",
            f"- torques tau = {np.array2string(case.tau, precision=6)} N m "
            f"(tau / r = {np.array2string(case.tau / robot.params.r, precision=6)}, as printed in the paper)",
            f"- after {case.T:g} s: X = {X:.6f} m, Y = {Y:.6f} m, phi = {phi:.6f} rad",
        ]
        lines += [f"- {key}: {val:.3e}" for key, val in inv.items()]
        lines.append(f"- limits ({robot.params.limits.tau_max:g} N m, {robot.params.limits.omega_max:g} rad/s): {lim.summary_line()}")
        if not lim.ok:
            lines.append(f"- {PAPER_LIMITS_NOTE}")
        if "max |x - closed form|" in entry:
            lines.append(f"- largest deviation from the closed-form solution: {entry['max |x - closed form|']:.3e}")
        lines.append("")
        if k == 3:
            fig, _ = plot_xy_time(traj, title="Case 3 (Fig. 10): X and Y grow together, phi stays phi0")
            savefig(fig, out / "case3_xy_time.png", dpi=110)
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", "\n".join(lines))
    return summary
