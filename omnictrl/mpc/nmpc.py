"""Nonlinear MPC on the wheel torques."""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from ..errors import ConfigError
from ..model import OmniRobot
from ..params import Limits
from ..references import Reference
from ..trajectory import Trajectory
from .base import Backend, ControlStep, MPCOptions, MPCWeights, ReferenceWindow, TrackingController, check_measurement
from .nlp import NLPSolver
from .rti import RTISolver

__all__ = ["NMPC", "ReferenceWindow", "check_measurement"]

log = logging.getLogger(__name__)


class NMPC(TrackingController):
    """Nonlinear model-predictive tracking control on the wheel torques.

    Each sample minimises, over the horizon of ``horizon`` steps of ``dt``,
    ``sum_k |x_k - x_ref,k|^2_Q + |tau_k - tau_ref,k|^2_R + terminal |x_N - x_ref,N|^2_Q`` subject to
    the RK4 prediction model (multiple shooting), ``|tau| <= tau_max`` and
    ``|thetadot| <= omega_max``; ``tau_ref`` is the reference's inverse-dynamics torque.

    Parameters
    ----------
    robot : OmniRobot
        The prediction model.
    horizon : int
        N, steps in the horizon.
    dt : float
        Control period (s).
    weights : MPCWeights
    limits : Limits, optional
        Defaults to the robot's.
    backend : {"rti", "ipopt", "fatrop", "sqpmethod"}
        ``"rti"``: one Gauss-Newton SQP step per sample by OSQP; the others converge the NLP.
    reference : Reference or Trajectory, optional
        What to track (settable later with :meth:`set_reference`).
    options : MPCOptions

    Notes
    -----
    The controller owns its warm start (the previous solution, shifted by one sample) and
    :meth:`reset` forgets it. A failed or late solve never raises: the step falls back to the
    shifted previous plan, then to the clipped feed-forward torque, and says so in
    :attr:`ControlStep.status`.
    """

    def __init__(
        self,
        robot: OmniRobot,
        *,
        horizon: int = 20,
        dt: float = 0.05,
        weights: MPCWeights | None = None,
        limits: Limits | None = None,
        backend: Backend | str = Backend.RTI,
        reference: Reference | Trajectory | None = None,
        options: MPCOptions | None = None,
    ) -> None:
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        if not isinstance(horizon, int) or horizon < 2:
            raise ConfigError.field("horizon", horizon, "an integer >= 2")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError.field("dt", dt, "a positive control period (s)")
        try:
            self.backend = Backend(backend)
        except ValueError:
            raise ConfigError.field("backend", backend, f"one of {[b.value for b in Backend]}") from None
        self.robot, self.N, self.dt = robot, horizon, float(dt)
        self.nu = robot.nu
        self.weights = weights or MPCWeights()
        self.limits = limits or robot.params.limits
        self.options = options or MPCOptions()
        args = (robot, self.N, self.dt, self.weights, self.limits, self.options)
        self._solver = RTISolver(*args) if self.backend is Backend.RTI else NLPSolver(*args, self.backend)
        self._preview = self.N
        self.n_fallbacks = 0
        if self.options.offset_free > 0:
            import casadi as ca

            F = robot.discrete(self.dt, "rk4", self.options.substeps)
            xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", self.nu)
            xn = F(xs, us)
            # One-step prediction and the sensitivity of the predicted velocities to a torque
            # offset: what the offset estimator needs.
            self._predict = ca.Function("predict", [xs, us], [xn, ca.jacobian(xn[3:], us)])
        self.reset()
        self._init_reference(reference)

    def reset(self) -> None:
        """Forget the warm start (the previous plan and, for RTI, its duals) and the offset."""
        self._xbar: np.ndarray | None = None
        self._ubar: np.ndarray | None = None
        self.offset = np.zeros(self.nu)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        if hasattr(self._solver, "reset"):
            self._solver.reset()

    def step(self, x: object, t: float) -> ControlStep:
        """Torques for measured state ``x`` at time ``t`` (s).

        Raises
        ------
        ConfigError
            If ``x`` is not a finite state, or no reference was set.
        """
        x = check_measurement(x)
        t0 = time.perf_counter()
        xref, uref = self._reference_at(t)
        tmax = self.limits.tau_max
        if self.options.offset_free > 0 and self._last is not None:
            xp, up = self._last
            x_pred, Bv = self._predict(xp, up + self.offset)
            err = x[3:] - np.asarray(x_pred).ravel()[3:]
            step_d = np.linalg.lstsq(np.asarray(Bv), err, rcond=None)[0]
            self.offset = np.clip(self.offset + self.options.offset_free * step_d, -tmax, tmax)
        if self._xbar is None:
            xbar = xref.copy()
            xbar[0] = x
            ubar = np.clip(uref, -tmax, tmax)
        else:
            # Shift by one sample; the new last node repeats the old one (the solve closes that
            # gap; propagating it through the model would cost a call for a mere guess).
            xbar = np.vstack([self._xbar[1:], self._xbar[-1:]])
            ubar = np.vstack([self._ubar[1:], self._ubar[-1:]])
        try:
            xs, us, ok, msg, iters = self._solver.solve(x, xbar, ubar, xref, uref, d=self.offset)
        except RuntimeError as exc:  # a solver that raises is a failed solve, not a crash
            xs, us, ok, msg, iters = xbar, ubar, False, f"solver raised: {exc}", 0
        elapsed = time.perf_counter() - t0
        budget = self.options.time_budget
        if ok and budget is not None and elapsed > budget:
            ok, msg = False, f"late: {elapsed * 1e3:.3f} ms > budget {budget * 1e3:.3f} ms"
        if ok and np.all(np.isfinite(us)):
            self._xbar, self._ubar = xs, us
            u0 = np.clip(us[0], -tmax, tmax)
            self._last = (x, u0)
            return ControlStep(u0, "ok", elapsed, xs, us, iters)
        self.n_fallbacks += 1
        if self._xbar is not None:
            # The previous plan, shifted: its torque for this sample.
            self._xbar, self._ubar = xbar, ubar
            log.info("NMPC fallback at t = %.3f s: %s", t, msg)
            u0 = np.clip(ubar[0], -tmax, tmax)
            self._last = (x, u0)
            return ControlStep(u0, "fallback", elapsed, xbar, ubar, iters, msg)
        log.warning("NMPC has no plan at t = %.3f s (%s): feed-forward torque", t, msg)
        u0 = np.clip(uref[0] - self.offset, -tmax, tmax)
        self._last = (x, u0)
        return ControlStep(u0, "safe", elapsed, None, None, iters, msg)
