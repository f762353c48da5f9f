"""Nonlinear MPC on the wheel torques."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from .. import validation as V
from .._deprecation import renamed
from ..errors import ConfigError
from ..model import OmniRobot
from ..params import Limits
from ..references import Reference
from ..traction import effective_limits
from ..trajectory import Trajectory
from .base import (
    DEFAULT_HORIZON,
    Backend,
    BackendSolution,
    ControlStep,
    MPCBackend,
    MPCOptions,
    MPCWeights,
    ReferenceWindow,
    StateValidity,
    TrackingController,
    check_measurement,
)
from .nlp import NLPSolver
from .rti import RTISolver

#: How far inside an obstacle's margin a plan's node may come, as a fraction of
#: ``MPCOptions.obstacle_margin`` (at least :data:`OBSTACLE_TOL_MIN`, m) while the step still
#: says nothing: the RTI's one linearisation leaves millimetres.
OBSTACLE_TOL_FRACTION = 0.1
OBSTACLE_TOL_MIN = 1e-3
#: "Blocked": the reference runs into an obstacle's margin within the horizon while the plan
#: starts and ends slower than :data:`BLOCKED_SPEED` (m/s) and covers less than this fraction
#: of the distance its end stays behind the reference's: the robot waits short of it.
BLOCKED_FRACTION = 0.25
BLOCKED_SPEED = 0.05
#: ... and its end is more than this (m) from the reference's.
BLOCKED_DISTANCE = 0.05
#: RTI held head-on at a circle's margin: for the next horizon its half-planes turn round it
#: by this much in all over the horizon (rad; see omnictrl.obstacles.halfplanes), towards
#: the side of the reference, so that the plan can slide round where one linearisation stalls
#: (measured on the cluster and the unknown obstacle on a plan: pi/4 and pi/3 both got round,
#: pi/2 made the QP fail, the wrong side stayed stalled).
ESCAPE_TURN = math.pi / 4

__all__ = ["NMPC", "ReferenceWindow", "check_measurement"]

log = logging.getLogger(__name__)

#: Relative tolerance (of the control period) of "``safe_stop_after`` seconds have passed":
#: times are sums of periods, whose rounding (~1e-16 s a step) must not delay the stop a sample.
_TIME_RTOL = 1e-9
#: The braking step's deceleration, as periods to stop: asking for ``qdd = -qdot / (2 dt)``
#: would halve the velocity in one sample, a margin for a plant heavier than the model.
_BRAKE_PERIODS = 2.0
#: An exception's message is cut to at most this many characters (head ... tail), so that a
#: CasADi message spanning many lines stays one readable line of the log and of the result.
_MESSAGE_MAX, _MESSAGE_HEAD, _MESSAGE_TAIL = 300, 240, 55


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
        N, steps in the horizon (default :data:`~omnictrl.mpc.base.DEFAULT_HORIZON`, 20); kept
        as :attr:`horizon` (formerly ``N``, readable for one release with a DeprecationWarning).
    dt : float
        Control period (s).
    weights : MPCWeights
    limits : Limits, optional
        Defaults to the robot's (its ``traction`` included); given limits carry their own
        ``traction`` (default none). With a finite ``traction`` the torque bound is lowered to
        what the floor takes (:func:`omnictrl.traction.effective_limits`); :attr:`limits` holds
        the bound in force.
    backend : {"rti", "ipopt", "fatrop", "sqpmethod"}
        ``"rti"``: one Gauss-Newton SQP step per sample by OSQP; the others converge the NLP.
    reference : Reference or Trajectory, optional
        What to track (settable later with :meth:`set_reference`).
    options : MPCOptions

    Notes
    -----
    The controller owns its warm start (the previous solution, shifted by one sample) and
    :meth:`reset` forgets it.

    A failed, late or raising solve (any exception from the backend) never raises from
    :meth:`step`; it is counted in :attr:`n_fallbacks` and the step falls back, saying which
    way in :attr:`ControlStep.status` and why in :attr:`ControlStep.message`:

    1. ``"fallback"``: the last good plan, shifted, for at most its remaining horizon
       (``N - 1`` samples) or ``MPCOptions.fallback_samples``, whichever is smaller;
    2. ``"safe"``: then the reference's inverse-dynamics feed-forward torque, clipped to the
       limit (the warm start is dropped: the next solve starts from the reference);
    3. ``"stop"``: once ``MPCOptions.safe_stop_after`` seconds have passed without a good
       solve, brake to rest within the torque limit.

    Every solver call is bounded by ``MPCOptions`` (iterations, and ``time_limit`` where
    the solver has a time limit), and measurements far outside the model's validity
    (``MPCOptions.valid_*``) are refused with a ConfigError before solving.
    """

    def __init__(
        self,
        robot: OmniRobot,
        *,
        horizon: int = DEFAULT_HORIZON,
        dt: float = 0.05,
        weights: MPCWeights | None = None,
        limits: Limits | None = None,
        backend: Backend | str = Backend.RTI,
        reference: Reference | Trajectory | None = None,
        options: MPCOptions | None = None,
    ) -> None:
        if not isinstance(robot, OmniRobot):
            raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot")
        horizon = V.integer("horizon", horizon, minimum=2)
        dt = V.positive("dt", dt, unit="control period, s")
        self.backend = V.choice("backend", backend, Backend)
        for name, value, kind in (("weights", weights, MPCWeights), ("limits", limits, Limits), ("options", options, MPCOptions)):
            if value is not None and not isinstance(value, kind):
                raise ConfigError.field(name, V.shown(value), f"a {kind.__name__} or None (the default)")
        self.robot, self.horizon, self.dt = robot, horizon, dt
        self.nu = robot.nu
        self.weights = weights or MPCWeights()
        # The traction limit, if the limits carry one, is a lower torque bound (omnictrl.traction).
        self.limits = effective_limits(robot.params, limits or robot.params.limits)
        self.options = options or MPCOptions()
        #: The measured states the model is fit for (:class:`StateValidity`): ``step`` refuses
        #: others, and :func:`omnictrl.closed_loop` treats such an estimate as a fault.
        self.validity = StateValidity(robot, self.limits, self.options)
        self._obstacles: list = []
        if self.options.obstacles and self.backend in (Backend.FATROP, Backend.SQP):
            # Measured: FATROP failed on 50 of 120 samples of a static obstacle on the path, and
            # sqpmethod ran into its time limit on 5; IPOPT on none.
            raise ConfigError.field("MPCOptions.obstacles", self.options.obstacles,
                                    f"0 for the {self.backend.value!r} backend (obstacles need backend 'rti' or 'ipopt')")
        if self.backend is Backend.RTI:
            # OSQP's own wall-time limit; raw settings in ``extra`` still take precedence.
            opts = dataclasses.replace(self.options, extra={"time_limit": self.options.time_limit, **self.options.extra})
            self._solver: MPCBackend = RTISolver(robot, self.horizon, self.dt, self.weights, self.limits, opts)
        else:
            self._solver = NLPSolver(robot, self.horizon, self.dt, self.weights, self.limits, self.options, self.backend)
        self._preview = self.horizon
        self.n_fallbacks = 0
        if self.options.offset_free > 0:
            F = robot.discrete(self.dt, "rk4", self.options.substeps)
            xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", self.nu)
            xn = F(xs, us)
            # One-step prediction and the sensitivity of the predicted velocities to a torque
            # offset: what the offset estimator needs.
            self._predict = ca.Function("predict", [xs, us], [xn, ca.jacobian(xn[3:], us)])
        self.reset()
        self._init_reference(reference)

    @property
    def N(self) -> int:
        """Deprecated name of :attr:`horizon`."""
        renamed("NMPC.N", "NMPC.horizon")
        return self.horizon

    def reset(self) -> None:
        """Forget the warm start (the previous plan and, for RTI, its duals) and the offset."""
        self._xbar: np.ndarray | None = None
        self._ubar: np.ndarray | None = None
        self.offset = np.zeros(self.nu)
        self._external_d: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._age = 0  # samples since the plan in _xbar/_ubar was solved
        self._t_good: float | None = None  # time of the last good solve (or of the first step)
        self._status = "ok"  # of the previous step (warnings are logged on a change only)
        self._escape: tuple | None = None  # (obstacle index, side +-1, until t): see ESCAPE_TURN
        self._solver.reset()

    def set_obstacles(self, obstacles: Sequence | None) -> None:
        """The obstacles to keep clear of from the next step on (see
        :mod:`omnictrl.obstacles`): circles static, moving at a constant velocity or along a
        predicted path, and walls; at most ``MPCOptions.obstacles`` of them; None or ``[]``:
        none.

        Parameters
        ----------
        obstacles : sequence of MovingObstacle, PathObstacle, Wall, Obstacle or (x, y, radius[, vx, vy])
            Centres and radii in m (world frame), velocities in m/s.
        """
        from ..obstacles import as_obstacles

        cap = self.options.obstacles
        obs = as_obstacles(obstacles)
        if len(obs) > cap:
            raise ConfigError.field("obstacles", f"{len(obs)} obstacles", f"at most MPCOptions.obstacles = {cap} (the slots the problem was built with)")
        self._obstacles = obs

    @property
    def obstacles(self) -> list:
        """The obstacles set (:meth:`set_obstacles`)."""
        return list(self._obstacles)

    def _obstacle_kw(self, t: float) -> dict:
        """The backend's ``obstacles`` keyword at time ``t``: the obstacles at the horizon's
        node times (none without slots).

        Raises
        ------
        ConfigError
            If a PathObstacle's prediction fails.
        """
        if not self.options.obstacles:
            return {}
        from ..geometry import footprint_radius
        from ..obstacles import snapshot

        pad = footprint_radius(self.robot.params) + self.options.obstacle_margin
        times = t + self.dt * np.arange(self.horizon + 1)
        snap = snapshot(self._obstacles, times, pad)
        esc = self._escape
        if esc is not None and self.backend is Backend.RTI and t <= esc[2] and esc[0] in snap.index[: snap.radii.size]:
            turn = np.zeros(snap.radii.size)
            turn[snap.index.index(esc[0])] = esc[1] * ESCAPE_TURN / self.horizon
            snap = dataclasses.replace(snap, turn=turn)
        return {"obstacles": snap}

    def set_disturbance(self, d: object | None) -> None:
        """Use an external estimate of the wheel-torque disturbance ``d`` (N m, ``nu`` values:
        the plant acts as if it received ``u + d``), e.g. an EKF's, from the next step on.

        It matters only for an offset-free NMPC (``MPCOptions.offset_free > 0``), where it
        replaces the internal one-step offset estimator; without offset-free action the
        prediction has no disturbance. ``None`` returns to the internal estimator;
        ``reset()`` forgets the estimate."""
        self._external_d = None if d is None else V.vector("d", d, self.nu, unit="N m")

    def step(self, x: object, t: float) -> ControlStep:
        """Torques for measured state ``x`` at time ``t`` (s).

        Raises
        ------
        ConfigError
            If ``x`` is not a finite state of 6 numbers or lies far outside the model's
            validity (``MPCOptions.valid_*``), ``t`` is not finite, or no reference was set.
            A failing solver never raises: see the fallback chain in the class notes.
        """
        x = check_measurement(x)
        t = V.finite("t", t)
        self.validity.check(x)
        t0 = time.perf_counter()
        xref, uref = self._reference_at(t)
        tmax = self.limits.tau_max
        if self._t_good is None:
            self._t_good = t  # the time without a good solve counts from the first step
        if self.options.offset_free > 0 and self._external_d is not None:
            self.offset = np.clip(self._external_d, -tmax, tmax)
        elif self.options.offset_free > 0 and self._last is not None:
            xp, up = self._last
            x_pred, Bv = self._predict(xp, up + self.offset)
            err = x[3:] - np.asarray(x_pred).ravel()[3:]
            step_d = np.linalg.lstsq(np.asarray(Bv), err, rcond=None)[0]
            self.offset = np.clip(self.offset + self.options.offset_free * step_d, -tmax, tmax)
        if self._xbar is None:
            xbar = xref.copy()
            xbar[0] = x
            ubar = np.clip(uref, -tmax, tmax)
            if self._obstacles and self._guess_runs_into_obstacles(xbar, t):
                # Linearised inside an obstacle the half-planes face the wrong way and the QP was
                # seen to fail sample after sample: start from standing where the robot is
                xbar = np.tile(np.concatenate([x[:3], np.zeros(3)]), (self.horizon + 1, 1))
                ubar = np.zeros_like(ubar)
        else:
            # Shift by one sample; the new last node repeats the old one (the solve closes that
            # gap; propagating it through the model would cost a call for a mere guess).
            xbar = np.vstack([self._xbar[1:], self._xbar[-1:]])
            ubar = np.vstack([self._ubar[1:], self._ubar[-1:]])
        try:
            okw = self._obstacle_kw(t)
        except ConfigError as exc:  # a user's obstacle prediction failed: brake, never raise
            return self._obstacle_stop(x, t, f"obstacle prediction failed ({exc}): braking to rest", t0)
        try:
            sol = BackendSolution(*self._solver.solve(x, xbar, ubar, xref, uref, d=self.offset, **okw))
            xs, us, ok, msg, iters = np.asarray(sol.x, dtype=float), np.asarray(sol.u, dtype=float), bool(sol.ok), str(sol.message), int(sol.iterations)
        except Exception as exc:
            log.debug("NMPC backend raised at t = %.3f s", t, exc_info=True)
            xs, us, ok, msg, iters = xbar, ubar, False, _exception_message(exc), 0
        elapsed = time.perf_counter() - t0
        budget = self.options.time_budget
        if ok and budget is not None and elapsed > budget:
            ok, msg = False, f"late: {elapsed * 1e3:.3f} ms > budget {budget * 1e3:.3f} ms"
        if ok and not (xs.shape == xbar.shape and us.shape == ubar.shape and np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            ok, msg = False, f"the solver returned a non-finite or misshapen plan (x {xs.shape}, u {us.shape})"
        if ok:
            self._xbar, self._ubar, self._age, self._t_good = xs, us, 0, t
            u0 = np.clip(us[0], -tmax, tmax)
            self._last = (x, u0)
            status, note = ("ok", "") if not okw else self._obstacle_verdict(xs, xref, okw["obstacles"], t)
            if status == "brake":
                return self._obstacle_stop(x, t, note, t0, iters)
            if status == "evade":  # not tracking, acting for an obstacle: a stop's status, the plan's torques
                status = "stop"
            if status != self._status and status == "stop":
                log.warning("NMPC at t = %.3f s: %s", t, note)
            self._status = status
            return ControlStep(u0, status, elapsed, xs, us, iters, note)
        return self._fallback(x, t, xbar, ubar, uref, msg or "the solver reported failure", iters, t0)

    def _fallback(self, x: np.ndarray, t: float, xbar: np.ndarray, ubar: np.ndarray, uref: np.ndarray, msg: str, iters: int, t0: float) -> ControlStep:
        """The bounded fallback chain: shifted plan, then clipped feed-forward, or the safe stop."""
        self.n_fallbacks += 1
        tmax = self.limits.tau_max
        opt = self.options
        limit = self.horizon - 1 if opt.fallback_samples is None else min(opt.fallback_samples, self.horizon - 1)
        since = t - self._t_good
        if opt.safe_stop_after is not None and since >= opt.safe_stop_after - _TIME_RTOL * self.dt:
            status, u0, xp, up = "stop", self._brake(x), None, None
        elif self._xbar is not None and self._age + 1 <= limit:
            # The previous good plan, shifted: its torque for this sample.
            self._age += 1
            self._xbar, self._ubar = xbar, ubar
            status, u0, xp, up = "fallback", np.clip(ubar[0], -tmax, tmax), xbar, ubar
        elif self._obstacles:
            # The feed-forward knows no obstacle (one drove into a wall that way): brake instead
            status, u0, xp, up = "stop", self._brake(x), None, None
            msg = f"{msg}; braking to rest (obstacles are set, and the feed-forward torque knows none)"
        else:
            status, u0, xp, up = "safe", np.clip(uref[0] - self.offset, -tmax, tmax), None, None
        if status != "fallback" and self._xbar is not None:
            # The plan is spent (or superseded by the stop): the next solve starts afresh from
            # the reference rather than from a plan that only repeats its last node.
            self._xbar = self._ubar = None
            self._solver.reset()
        if status != self._status:
            what = {"fallback": "shifted previous plan", "safe": "clipped feed-forward torque", "stop": "braking to rest"}[status]
            log.warning("NMPC at t = %.3f s, %.3f s since the last good solve (%s): %s", t, since, msg, what)
        else:
            log.info("NMPC %s at t = %.3f s: %s", status, t, msg)
        self._status = status
        self._last = (x, u0)
        return ControlStep(u0, status, time.perf_counter() - t0, xp, up, iters, msg)

    def _obstacle_verdict(self, xs: np.ndarray, xref: np.ndarray, snap, t: float = 0.0) -> tuple[str, str]:
        """What a good solve's plan says about the obstacles, checked on its nodes against every
        one (not only the rows the solver carried).

        - ``("ok", "")``: the plan keeps every margin (to within :data:`OBSTACLE_TOL_FRACTION`).
        - ``("ok", why)``: the plan comes into a margin but stays clear of the obstacle itself
          (it is followed: better than braking straight on, which was seen to collide), or the
          robot is inside a margin and the plan moves out.
        - ``("evade", why)`` also where the plan runs into a moving obstacle itself by less than
          the margin: it is followed, but the step does not say "ok".
        - ``("brake", why)``: the plan itself runs into an obstacle, deeper than the robot is now
          (a moving one: by more than the margin): no motion was found that keeps clear, and
          standing where it is would keep clear; ``("evade", why)``: the same, but something
          moving would run into the robot standing there, so the plan (of least intrusion, the
          L1 penalty's) is followed.
        - ``("stop", why)``: blocked, the plan holding at rest short of the reference (a dead
          end, or no way round found from here).

        Where a circle's margin binds (the plan in it, or held at it), the RTI turns that
        circle's half-planes round it for the next horizon (:data:`ESCAPE_TURN`): its one
        linearisation was seen to stall head-on, and to brake straight into a circle coming
        head-on that IPOPT dodged."""
        if snap.count == 0:
            return "ok", ""
        from ..obstacles import verdict_message

        margin = self.options.obstacle_margin
        g = snap.gaps(xs[:, :2])  # (N + 1, M): the nodes' gaps to each margin (m)
        gmin = g.min(axis=1)
        tol = max(OBSTACLE_TOL_FRACTION * margin, OBSTACLE_TOL_MIN)
        k = int(np.argmin(gmin[1:])) + 1
        j = int(np.argmin(g[k]))
        if gmin[k] < min(gmin[0], 0.0) - tol:
            self._set_escape(snap, j, xs, xref, t)
            # the plan collides, deeper than now: with something static braking is safe (standing
            # keeps clear of it); with something moving only by more than the margin (a plan that
            # only grazes is followed: the RTI's one linearisation leaves centimetres, and braking
            # on them stopped the robot in the way of a circle that then ran it over)
            depth = tol if snap.is_static(j) else max(margin, tol)
            if gmin[k] + margin < min(gmin[0] + margin, 0.0) - depth:
                if gmin[0] >= -tol and float(np.hypot(*xs[0, 3:5])) < BLOCKED_SPEED and snap.is_static(int(np.argmin(g[k]))):
                    # at rest and clear of a static obstacle: standing keeps clear, the plan was poor
                    return "stop", verdict_message("hold", self._obstacle_name(snap, j), gmin[0])
                into = (self._obstacle_name(snap, j), -(gmin[k] + margin))
                standing = snap.gaps(np.tile(xs[0, :2], (xs.shape[0], 1))).min(axis=0)  # staying where it is
                if standing.min() >= min(gmin[0], 0.0) - tol:
                    return "brake", verdict_message("brake", *into, when=k * self.dt)
                # Standing would be run into too (something moving comes): braking there doubled
                # the intrusion in the independent check, so the plan of least intrusion is kept
                return "evade", verdict_message("evade", *into, when=k * self.dt, other=self._obstacle_name(snap, int(np.argmin(standing))))
            if gmin[k] + margin < min(gmin[0] + margin, 0.0) - tol:
                # into a moving obstacle itself, by less than the margin: followed (braking on
                # such a plan was seen to be run over), but never "ok"
                return "evade", verdict_message("intrude", self._obstacle_name(snap, j), -(gmin[k] + margin), when=k * self.dt)
            return "ok", verdict_message("margin", self._obstacle_name(snap, j), -gmin[k], gmin[k] + margin, when=k * self.dt)
        if gmin[0] < -tol:
            j0 = int(np.argmin(g[0]))
            return "ok", verdict_message("moving_out", self._obstacle_name(snap, j0), -gmin[0], gmin[0] + margin)
        # Blocked: the plan waits at rest, short of where the reference goes, and either the
        # reference runs into an obstacle's margin or the plan is held at one (a dead end, or a
        # way round that the solver does not find from here: the RTI's one linearisation can
        # stall head-on behind a circle)
        behind = float(np.hypot(*(xs[-1, :2] - xref[-1, :2])))
        plan_path = float(np.hypot(*np.diff(xs[:, :2], axis=0).T).sum())
        at_rest = max(float(np.hypot(*xs[0, 3:5])), float(np.hypot(*xs[-1, 3:5]))) < BLOCKED_SPEED
        if not (at_rest and behind > BLOCKED_DISTANCE and plan_path < BLOCKED_FRACTION * behind):
            return "ok", ""
        gr = snap.gaps(xref[:, :2])
        hit = np.flatnonzero(gr.min(axis=1) < 0.0)
        held = gmin[1:].min() < tol
        if held:
            j = int(np.argmin(g[1:].min(axis=0)))
            if gr[-1, j] >= 0.0:  # the reference goes on beyond it: worth sliding round
                self._set_escape(snap, j, xs, xref, t)
        if hit.size:
            return "stop", verdict_message("blocked_ref", self._obstacle_name(snap, int(np.argmin(gr[hit[0]]))), when=hit[0] * self.dt)
        if held:
            return "stop", verdict_message("blocked_held", self._obstacle_name(snap, j), behind, backend=self.backend.value)
        return "ok", ""

    def _set_escape(self, snap, j: int, xs: np.ndarray, xref: np.ndarray, t: float) -> None:
        """Turn circle ``j``'s half-planes round it for the next horizon (RTI; a wall has no
        way round), towards the side of the reference's end (left when straight behind)."""
        if j >= snap.radii.size:
            return
        c, p, r_end = snap.centres[0, j], xs[0, :2], xref[-1, :2]
        cross = (c[0] - p[0]) * (r_end[1] - c[1]) - (c[1] - p[1]) * (r_end[0] - c[0])
        if self._escape is not None and self._escape[0] == snap.index[j] and t <= self._escape[2]:
            side = self._escape[1]  # keep the side chosen: turning back would undo the escape
        else:
            side = 1.0 if cross >= 0 else -1.0
        self._escape = (snap.index[j], side, t + self.horizon * self.dt)

    def _guess_runs_into_obstacles(self, xbar: np.ndarray, t: float) -> bool:
        """Whether a guess's nodes come into an obstacle's margin (False if the obstacles'
        prediction fails: the step then brakes anyway)."""
        try:
            snap = self._obstacle_kw(t)["obstacles"]
        except (ConfigError, KeyError):
            return False
        return bool(snap.count and snap.gaps(xbar[:, :2]).min() < 0.0)

    def _obstacle_name(self, snap, j: int) -> str:
        """``obstacles[i] (a wall / a circle of radius r m)`` for the snapshot's obstacle ``j``."""
        from ..obstacles import obstacle_name

        i = snap.index[j]
        return obstacle_name(self._obstacles[i], i)

    def _obstacle_stop(self, x: np.ndarray, t: float, why: str, t0: float, iters: int = 0) -> ControlStep:
        """Brake to rest within the limits (status ``"stop"``), saying why: no motion keeps
        clear, or the obstacles' prediction failed."""
        if self._status != "stop":
            log.warning("NMPC at t = %.3f s: %s", t, why)
        self._status = "stop"
        # The plan stays the next solve's guess (it is near where the robot is; starting again
        # from the reference, which runs through the obstacle, made the next QPs fail)
        u0 = self._brake(x)
        self._last = (x, u0)
        return ControlStep(u0, "stop", time.perf_counter() - t0, None, None, iters, why)

    def _brake(self, x: np.ndarray) -> np.ndarray:
        """Torques that decelerate the body towards rest without reversing it, within the limit.

        Inverse dynamics is affine in the acceleration: ``tau(qdd) = tau_0 + B qdd``. The step
        asks for ``qdd = -s qdot / (2 dt)`` (at ``s = 1`` the velocity would halve in a sample,
        which leaves margin for a heavier plant than the model) with the largest ``s`` in
        [0, 1] that keeps every torque within ``tau_max``. Every velocity component then
        shrinks, and with it every wheel speed's bound ``(|v| |a_i| + d_i |phidot|) / r``.
        """
        tmax = self.limits.tau_max
        qd = x[3:]
        tau0 = np.asarray(self.robot.inverse_dynamics(x, np.zeros(3))).ravel() - self.offset
        tau1 = np.asarray(self.robot.inverse_dynamics(x, -qd / (_BRAKE_PERIODS * self.dt))).ravel() - self.offset
        b = tau1 - tau0
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(b > 0, (tmax - tau0) / b, np.where(b < 0, (-tmax - tau0) / b, np.inf))
        s = float(np.clip(np.min(room), 0.0, 1.0))
        return np.clip(tau0 + s * b, -tmax, tmax)


def _exception_message(exc: BaseException) -> str:
    """One line naming an exception and what it said (CasADi's messages span lines)."""
    text = " ".join(str(exc).split())
    if len(text) > _MESSAGE_MAX:
        text = text[:_MESSAGE_HEAD] + " ... " + text[-_MESSAGE_TAIL:]
    return f"backend raised {type(exc).__name__}: {text}" if text else f"backend raised {type(exc).__name__}"
