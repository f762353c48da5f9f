"""Moving-horizon estimation on the CasADi model: a bounded, warm-started NLP per sample.

The estimator keeps a window of the last ``N + 1`` samples (nodes ``0..N``, node ``N`` the
present) and, at every update, solves

.. math::

    \\min_{z_{0..N},\\, w_{0..N-1}} \\;
    \\|z_0 - \\bar z\\|^2_{P_a^{-1}}
    + \\sum_{k<N} \\|w_k\\|^2_{Q_w^{-1}}
    + \\sum_{k \\le N} \\sum_{s} m_{k,s} \\|y_{k,s} - h_s(z_k)\\|^2_{R_s^{-1}}
    \\quad \\text{s.t.} \\quad z_{k+1} = f(z_k, u_k, w_k), \\;
    \\underline z \\le z_k \\le \\bar z_{\\max}

over the same augmented state as :class:`~omnictrl.estimation.EKF`
(``z = [X, Y, phi, Xdot, Ydot, phidot, theta_1..theta_n, b, d_1..d_n, s, c]``, the wheel
scales ``s`` and the slip compliance ``c`` when asked for), whose prediction and
measurement Functions it reuses (it builds one EKF and takes them from it: one model, one
set of noise figures). ``m_{k,s}`` is a 0/1 mask parameter per node and sensor kind, so the
NLP has one fixed structure whatever arrives; a late pose fix is placed at the node where it
was *taken*, so its latency is handled exactly by the window.

The process noise ``w_k = [w_tau, w_b, w_d, w_s, w_c]`` is the EKF's: a wheel-torque noise
(N m) the plant receives on top of ``u + d``, and the random-walk steps of the gyro bias
(rad/s), the torque disturbance (N m), the wheel scales and the slip compliance.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from enum import Enum

import casadi as ca
import numpy as np

from .. import sensors as S
from .. import validation as V
from .._deprecation import renamed
from ..errors import ConfigError
from ..model import OmniRobot
from ..ocp import NLPOptions, StagewiseNLP, nlp_options
from ._common import (
    KINDS,
    check_gating,
    check_measurements,
    check_slip_threshold,
    check_wheel_rate_noise,
    chi2,
    suite_period,
    unbinds_on_failure,
    wrap_angle,
)
from ._kinematic import MHESlipTest, RateNoiseEstimate
from ._mhe_window import MHEWindow
from .base import Estimate
from .ekf import EKF

__all__ = ["MHE", "MHE_NLP", "MHESolver", "ArrivalUpdate"]

log = logging.getLogger(__name__)

#: Defaults of the window's NLP options (:class:`~omnictrl.ocp.NLPOptions`): 50 iterations,
#: 0.1 s, tolerance 1e-6, not compiled; FATROP starts from ``mu_init`` =
#: :data:`~omnictrl.ocp.FATROP_MU_INIT` unless the options set one.
MHE_NLP = NLPOptions(tol=1e-6, max_iter=50, time_limit=0.1, compiled=False)

#: Deprecated MHE keywords: old name -> its NLPOptions field.
_RENAMED = {"max_iter": "max_iter", "max_solve_time": "time_limit", "tol": "tol", "compiled": "compiled"}

#: Return statuses that count as a converged solve.
_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small"}


class MHESolver(str, Enum):
    """How the MHE solves its window each sample."""

    #: IPOPT to convergence (bounded by ``max_iter`` and ``max_solve_time``), with the
    #: Gauss-Newton Hessian (the cost's; the model's second derivatives are left out).
    IPOPT = "ipopt"
    #: FATROP to convergence, exploiting the stage-wise structure (bounded by ``max_iter``),
    #: with the exact Hessian (FATROP takes no Hessian of its own). It does not scale the
    #: problem: with near-perfect sensors (weights ~1e13) its solves fail (and are counted).
    FATROP = "fatrop"
    #: One Gauss-Newton SQP iteration per sample from the shifted previous solution (the
    #: real-time-iteration mode): one sparse KKT solve, the step projected on the bounds.
    SQP_RTI = "sqp-rti"


class ArrivalUpdate(str, Enum):
    """Where the arrival cost's mean comes from when the window moves on."""

    #: An EKF that runs ``N`` samples behind the present: the dropped node's measurements fused
    #: into the previous arrival mean, then one model step. Each measurement is counted once.
    FILTERED = "filtered"
    #: The previous solution's node 1 (a smoothed estimate), with the covariance of the EKF step
    #: linearised at that solution: what many MHE codes do (do-mpc); it counts the window's
    #: measurements again in the arrival cost, and is overconfident.
    SMOOTHED = "smoothed"


# The window problem's construction is in _mhe_window, the reading of the encoders' kinematic
# residual (rate noise, slips) in _kinematic; the protocol, the arrival cost and the solves here.
class MHE(MHEWindow, MHESlipTest):
    """Moving-horizon estimator for an omnidirectional robot (same interface as the EKF).

    Parameters
    ----------
    robot : OmniRobot
        The model the window is constrained by.
    sensors : SensorSuite
        What the robot measures; the noise figures (encoder resolution, gyro noise and bias
        walk, pose-fix covariance and latency) come from it, through the EKF it shares its
        model with.
    dt : float or None
        Update period (s), one node per update; None: the suite's (the period is stated once,
        here or in the SensorSuite).
    horizon : int
        Number of intervals ``N`` of the window (``N + 1`` nodes, ``N dt`` seconds). It must
        cover the largest latency of the suite, or late fixes would fall out of it.
    solver : {"sqp-rti", "ipopt", "fatrop"} or MHESolver
        See :class:`MHESolver`. The default, one Gauss-Newton step per sample, gives the same
        estimates as IPOPT to convergence on this (nearly linear) problem at a fraction of the
        time (benchmarks/bench_estimation.py).
    estimate_disturbance : bool
        Augment the state with the wheel-torque disturbance ``d`` (N m).
    estimate_gyro_bias : bool
        Augment the state with the gyro bias (rad/s); ignored without a gyro.
    process_noise : float
        Standard deviation of the wheel-torque process noise (N m, > 0), as the EKF's.
    disturbance_noise : float
        Random-walk intensity of ``d`` (N m/sqrt(s)).
    disturbance_std : float
        Initial standard deviation of ``d`` (N m).
    estimate_wheel_scale : bool or {"common", "per-wheel"}
        Carry the wheels' kinematic scale errors in the window, as the EKF's (default False).
    estimate_slip_compliance : bool or {"common", "per-wheel"}
        Carry the contacts' slip compliance in the window, as the EKF's (default False).
    wheel_rate_noise : float or "adaptive"
        As the EKF's (default 0: none): each interval gets a noise on the wheel angles,
        ``w_theta``, of standard deviation ``wheel_rate_noise |w_i| dt`` (its weight a
        parameter per node, from the window's wheel speeds), so uneven wheels do not drag the
        velocity with them. ``"adaptive"``: the level comes from the encoders' kinematic
        residual (:class:`~omnictrl.estimation.ekf.RateNoiseEstimate`); it needs a redundant
        reading (four wheels, or a gyro), not the slip test (the EKF's adaptive level comes from
        its slip test and needs it). The arrival covariance takes the angle noise of each
        interval leaving the window along. The initial spreads and walks of the scales and the
        compliance are the EKF's defaults.
    slip_threshold : float or None
        Slip bound, in standard deviations, as the EKF's (default None: none): an encoder
        reading whose wheel rates and the gyro are no one body twist beyond this (the
        equivalent chi-square quantile) is a slip, and each wheel whose rate misses the
        least-squares twist by more than this many standard deviations gets, over that
        interval, an angle noise as large as its miss: the count re-anchors the angle instead
        of dragging the velocity (a Huber-like bounded influence); counted in :attr:`slips` and
        as ``"slip"`` events. It needs a redundant reading (four wheels, or a gyro): unlike the
        EKF, the window has no innovation-only fallback for three wheels without a gyro.
    P0 : array_like or None
        Initial covariance, ``(6, 6)`` or the full augmented one (see :class:`EKF`).
    max_speed : float
        Bound on ``|Xdot|`` and ``|Ydot|`` at every node (m/s; inf: none).
    max_yaw_rate : float
        Bound on ``|phidot|`` (rad/s; inf: none).
    max_disturbance : float
        Bound on every ``|d_i|`` (N m; inf: none).
    options : NLPOptions or None
        The window's solve (:class:`~omnictrl.ocp.NLPOptions`, defaults :data:`MHE_NLP`):
        ``max_iter`` (IPOPT, FATROP; the RTI mode always takes one step), ``time_limit`` (s:
        IPOPT's ``max_wall_time``; FATROP has no time limit, ``max_iter`` bounds it; the RTI
        step is one linear solve of fixed size), ``tol`` (IPOPT and FATROP), ``compiled``
        (compiled C from the cache, :func:`omnictrl.codegen.build_nlpsol`; for ``"sqp-rti"``
        the step's model data through :func:`omnictrl.codegen.compile_function`, ~20 s to
        build once; it saves little here: the KKT solve dominates). Kept, resolved, as
        :attr:`options`. Replaces the keywords ``max_iter``, ``max_solve_time``, ``tol`` and
        ``compiled``, accepted for one release with a DeprecationWarning.
    gate : float or None
        Probability of the Mahalanobis (chi-square) gate, as the EKF's: a measurement whose
        NIS against the prior exceeds the ``gate`` quantile of chi-square (its size as degrees
        of freedom) is left out of the window (masked), counted in :attr:`rejected` and named
        in ``Estimate.rejected``. ``None``: no gating.
    gate_kinds : sequence of str
        The kinds gated (default the pose fix alone, as the EKF's: gating the encoders and the
        gyro, which have no outliers, locked the window out of its best data on a plant with
        uneven wheels: 302 of 400 encoder readings rejected and the estimate metres off).
    max_rejections : int
        After this many consecutive rejections of one kind (default 5), the next measurement
        of that kind is placed past the gate and the arrival covariance re-opened by its
        residual (a *recovery*, counted in :attr:`forced`): no gate lock-out.
    arrival : {"filtered", "smoothed"} or ArrivalUpdate
        How the arrival cost moves on with the window (see :class:`ArrivalUpdate`).
    assume_no_latency : bool
        Place every measurement at the present node (ignore ``t_taken``): wrong for late pose
        fixes, offered to measure what the correct placement gains.

    Attributes
    ----------
    failures : int
        Solves that failed (an exception, a non-converged or non-finite result) since the
        last reset; the estimate then is the shifted previous solution propagated with the
        model (the solver's warm start).
    dropped : int
        Measurements taken before the window's first node, dropped.
    covariance_resets : int
        Times the arrival covariance stopped being positive definite and was reset to ``P0``.
    rejected : dict
        Measurements gated out, per kind, since the last reset.
    forced : int
        Recoveries from a gate lock-out since the last reset (also ``"recovery"`` events).
    slips : int
        Encoder readings taken as slip since the last reset (``slip_threshold``).
    projections : int
        RTI steps that left the bounds and were projected back on them.
    solve_times : list of float
        Wall time of every solve since the last reset (s).
    last_status : str
        The last solve's status (the solver's return status, or the exception's message).

    Notes
    -----
    *Filling.* The NLP always has ``N + 1`` nodes. While fewer than ``N`` samples have passed,
    node 0 is the reset time and the nodes after the present carry no measurement: their
    process noise is zero at the optimum and they do not change the estimate, which is node
    ``k`` of the window (the same solution as an NLP grown to ``k + 1`` nodes).

    *Arrival cost.* When the window moves, ``(zbar, P_a)`` takes one EKF step: the dropped
    node's measurements (all of them: the window covers the latency) are fused, then one
    prediction (``F P F^T + Q``, Jacobians of the model Function by CasADi). With
    ``arrival="filtered"`` (the default) the mean is that EKF's own, an EKF running ``N``
    samples behind, so each measurement is counted once; with ``"smoothed"`` it is the
    previous solution's node 1 (do-mpc's choice), which counts the window's measurements
    twice: on the benchmark run its position RMSE is twice the filtered one and its NEES
    several times too large.

    *Covariance.* ``Estimate.P`` is the covariance of the present node of the linearised
    window problem: the arrival covariance propagated through the window by the EKF
    recursion (fusing every masked measurement, predicting between nodes), which for the
    linearised problem equals the inverse of the reduced Hessian's last-node block. It is
    re-run at each update from the oldest node that received a measurement (linearised at
    the new solution); the nodes before keep their values. The tests check it against the
    EKF's covariance (within 5 %) and the NEES against its 6 degrees of freedom. The NIS of
    a measurement is its residual at the warm start (the prior) against ``H P_prior H^T + R``.

    *Heading.* The pose fix's heading residual is ``atan2(sin e, cos e)``, smooth and wrapped.
    """

    @unbinds_on_failure
    def __init__(
        self,
        robot: OmniRobot,
        sensors: S.SensorSuite,
        dt: float | None = None,
        horizon: int = 20,
        *,
        solver: str | MHESolver = MHESolver.SQP_RTI,
        estimate_disturbance: bool = True,
        estimate_gyro_bias: bool = True,
        process_noise: float = 0.02,
        disturbance_noise: float = 0.05,
        disturbance_std: float = 0.1,
        estimate_wheel_scale: bool | str = False,
        estimate_slip_compliance: bool | str = False,
        wheel_rate_noise: float | str = 0.0,
        slip_threshold: float | None = None,
        P0: object = None,
        max_speed: float = 10.0,
        max_yaw_rate: float = 50.0,
        max_disturbance: float = 5.0,
        options: NLPOptions | None = None,
        gate: float | None = 0.999,
        gate_kinds: Sequence[str] = ("pose",),
        max_rejections: int = 5,
        arrival: str | ArrivalUpdate = ArrivalUpdate.FILTERED,
        assume_no_latency: bool = False,
        **renamed_options,
    ) -> None:
        if not isinstance(sensors, S.SensorSuite):
            raise ConfigError.field("sensors", V.shown(sensors), "a SensorSuite (omnictrl.sensors)")
        self.dt = suite_period(sensors, dt)
        self.horizon = V.integer("horizon", horizon, minimum=1, maximum=1000)
        self.solver = V.choice("solver", solver, MHESolver)
        V.positive("process_noise", process_noise, unit="N m")
        self._check_limits(max_speed, max_yaw_rate, max_disturbance)
        self.options = self._nlp_options(options, renamed_options)
        self.arrival = V.choice("arrival", arrival, ArrivalUpdate)
        self.gate, self.gate_kinds, self.max_rejections = check_gating(gate, gate_kinds, max_rejections)
        self.assume_no_latency = V.flag("assume_no_latency", assume_no_latency)
        self.wheel_rate_noise, j2 = check_wheel_rate_noise(wheel_rate_noise)
        self._j2_fixed = j2
        self.slip_threshold = check_slip_threshold(slip_threshold)
        # One model, one set of noise figures: the EKF's (it validates robot, sensors and the rest).
        self._ekf = EKF(
            robot,
            sensors,
            self.dt,
            process_noise=process_noise,
            estimate_disturbance=estimate_disturbance,
            disturbance_noise=disturbance_noise,
            disturbance_std=disturbance_std,
            estimate_gyro_bias=estimate_gyro_bias,
            gate=None,
            P0=P0,
            assume_no_latency=assume_no_latency,
            # The window's encoder model: the rigid one, with the scales and the creep when asked
            # for (the slip test and the adaptive rate noise are the EKF's own, not the window's).
            estimate_wheel_scale=estimate_wheel_scale,
            estimate_slip_compliance=estimate_slip_compliance,
            slip_threshold=None,
        )
        self._adopt_model(robot, sensors)
        self._check_redundancy(robot)
        #: Slips found (encoder readings whose wheels are no one twist with the gyro) since the reset.
        self.slips = 0
        self._rate_est = RateNoiseEstimate()
        self._j2 = j2
        self.failures = self.dropped = self.covariance_resets = self.projections = self.forced = 0
        self.rejected: dict[str, int] = {k: 0 for k in KINDS if sensors.get(k) is not None}
        # The model's wheel speeds (rad/s) of a world state, one and the window's nodes at once.
        self._ws_nodes = robot.wheel_speeds.map(self.horizon)
        lat = max([s.latency for s in sensors.sensors] + [0.0])
        if not self.assume_no_latency and lat > self.horizon * self.dt + 1e-9:
            raise ConfigError.field("horizon", horizon, f"at least {math.ceil(lat / self.dt - 1e-9)} samples (the pose fix's latency {lat:g} s at dt = {self.dt:g} s)")
        self._measurement_models()
        self._build()

    # --- construction ------------------------------------------------------------------------

    def _check_limits(self, max_speed: object, max_yaw_rate: object, max_disturbance: object) -> None:
        """The bounds on the nodes, checked."""
        self.max_speed = V.positive("max_speed", max_speed, allow_inf=True, unit="m/s")
        self.max_yaw_rate = V.positive("max_yaw_rate", max_yaw_rate, allow_inf=True, unit="rad/s")
        self.max_disturbance = V.positive("max_disturbance", max_disturbance, allow_inf=True, unit="N m")

    @staticmethod
    def _nlp_options(options: object, renamed_options: dict) -> NLPOptions:
        """The window's NLP options over :data:`MHE_NLP`, the deprecated keywords mapped in."""
        unknown = [k for k in renamed_options if k not in _RENAMED]
        if unknown:
            raise TypeError(f"MHE.__init__() got an unexpected keyword argument {unknown[0]!r}")
        return nlp_options("MHE", options, MHE_NLP, {k: (_RENAMED[k], v) for k, v in renamed_options.items()})

    @property
    def max_iter(self) -> int:
        """Deprecated: :attr:`options` ``.max_iter``."""
        renamed("MHE.max_iter", "MHE.options.max_iter")
        return self.options.max_iter

    @property
    def max_solve_time(self) -> float:
        """Deprecated: :attr:`options` ``.time_limit``."""
        renamed("MHE.max_solve_time", "MHE.options.time_limit")
        return self.options.time_limit

    @property
    def tol(self) -> float:
        """Deprecated: :attr:`options` ``.tol``."""
        renamed("MHE.tol", "MHE.options.tol")
        return self.options.tol

    @property
    def compiled(self) -> bool:
        """Deprecated: :attr:`options` ``.compiled``."""
        renamed("MHE.compiled", "MHE.options.compiled")
        return self.options.compiled

    def _adopt_model(self, robot: OmniRobot, sensors: S.SensorSuite) -> None:
        """The model, its noise figures and the state's layout, taken from the EKF."""
        ekf = self._ekf
        self.robot, self.sensors = robot, sensors
        self.process_noise = ekf.process_noise
        self.estimate_disturbance, self.estimate_gyro_bias = ekf.estimate_disturbance, ekf.estimate_gyro_bias
        self.nu, self.nz, self.index = ekf.nu, ekf.nz, ekf.index

    def _check_redundancy(self, robot: OmniRobot) -> None:
        """Whether the window's encoder model (rate noise, slip test) is on, and has the redundant reading it needs."""
        ekf = self._ekf
        self._adaptive = self.wheel_rate_noise == "adaptive"
        self._rate_on = (self._adaptive or self._j2_fixed > 0.0 or self.slip_threshold is not None) and ekf.encoders is not None
        if self._adaptive and robot.nu <= 3 and ekf.gyro is None:
            raise ConfigError.field("wheel_rate_noise", "adaptive", "a number here: the adaptive level needs a redundant reading (four wheels, or a gyro)")
        if self.slip_threshold is not None and robot.nu <= 3 and ekf.gyro is None:
            raise ConfigError.field("slip_threshold", self.slip_threshold, "None here: the slip test needs a redundant reading (four wheels, or a gyro)")

    def _measurement_models(self) -> None:
        """Each kind's noise ``R`` and affine model ``(H, c)`` (the EKF's), and the gate thresholds."""
        ekf = self._ekf
        self._R = {k: ekf.measurement_noise(k) for k in ekf.measurement_kinds}
        self._H, self._c = {}, {}
        for k in ekf.measurement_kinds:
            self._H[k], self._c[k] = ekf.measurement_matrix(k)
        self._thr = {} if self.gate is None else {k: float(chi2.ppf(self.gate, R.shape[0])) for k, R in self._R.items() if k in self.gate_kinds}

    def _build(self) -> None:
        """The window's NLP and the solver of each sample, then the covariance recursion."""
        N = self.horizon
        nlp, cost = self._window_nlp()
        solver = self.solver
        self._nlp = nlp
        if solver is MHESolver.SQP_RTI:
            self._build_rti(nlp, cost)
        else:
            self._build_nlpsol(nlp, cost)
        self._zb = [nlp.block(f"z{k}") for k in range(N + 1)]
        self._wb = [nlp.block(f"w{k}") for k in range(N)]
        self._build_covariance()


    def _build_nlpsol(self, nlp: StagewiseNLP, cost) -> None:
        solver, o = self.solver, self.options
        plugin = solver.value
        extra: dict = {}
        if solver is MHESolver.IPOPT:
            # Gauss-Newton: the Hessian of the cost alone (constant: the residuals are affine in
            # the variables but for the wrapped heading, whose curvature vanishes), not the
            # model's second derivatives, which cost ~5 ms per evaluation in the VM.
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp.ng)
            Hc = ca.triu(ca.hessian(cost, nlp.w)[0])
            extra["hess_lag"] = ca.Function("mhe_gauss_newton", [nlp.w, nlp.p, lam_f, lam_g], [lam_f * Hc], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        opts = nlp.options(plugin, deadline_name="mhe_deadline", **o.nlp_keywords(plugin, extra))
        nlp.build(f"mhe_{self.horizon}", plugin, cost, opts, compiled=bool(o.compiled))
    def __repr__(self) -> str:
        aug = [a for a, on in (("gyro bias", self.estimate_gyro_bias), ("disturbance", self.estimate_disturbance),
                               ("wheel scale", self._ekf.estimate_wheel_scale), ("slip compliance", self._ekf.estimate_slip_compliance)) if on]
        return f"MHE(N={self.horizon}, nz={self.nz}{', + ' + ' + '.join(aug) if aug else ''}, dt={self.dt:g} s, solver={self.solver.value!r})"

    # --- the estimator protocol --------------------------------------------------------------

    def reset(self, x0: object, P0: object = None, t0: float = 0.0) -> None:
        """Start at world state ``x0`` (6 values; wheel angles, bias and ``d`` zero) with
        covariance ``P0`` (``(6, 6)`` or ``(nz, nz)``; None: the constructor's) at ``t0`` (s)."""
        self._ekf.reset(x0, P0, t0)
        N, n = self.horizon, self.nu
        z0 = self._ekf.state
        self._t0 = self._ekf.t0
        self._k = 0  # samples since the reset
        self._start = 0  # the absolute sample of node 0
        self._Pa = self._ekf.covariance
        self._zbar = z0.copy()
        self._U = np.zeros((n, N + 1))  # column N: the torque held after the present
        self._slipvar = np.zeros((n, N + 1))  # column k: the wheels' slip variance over interval k - 1 -> k (rad^2)
        self._Y = {"encoders": np.zeros((n, N + 1)), "gyro": np.zeros((1, N + 1)), "pose": np.zeros((3, N + 1))}
        self._M = np.zeros((3, N + 1))
        self._w = np.zeros(self._nlp.nw)
        for k in range(N + 1):
            self._w[self._zb[k]] = z0
        self._guess = self._w.copy()
        # Per node: the covariance before and after fusing its measurements (priors: one past N).
        self._Pprior = np.repeat(self._Pa[None], N + 2, axis=0)
        self._Ppost = self._Pprior[: N + 1].copy()
        self.failures = 0
        self.dropped = 0
        self.covariance_resets = 0
        self.projections = 0
        #: Measurements rejected by the gate, per kind, since the last reset.
        self.rejected: dict[str, int] = {k: 0 for k in self._R}
        #: Recoveries from a gate lock-out (``max_rejections`` in a row), since the last reset.
        self.forced = 0
        self.slips = 0
        self._streak = {k: 0 for k in self._R}
        self.solve_times: list[float] = []
        self.last_status = ""
        self._j2 = self._j2_fixed
        self._rate_est.reset()
        self._enc_prev: tuple[float, np.ndarray] | None = None
        self._gyro_prev: float | None = None
        self._events = []
        self._est = self._estimate(())

    @property
    def t(self) -> float:
        """Time of the current belief (s)."""
        return self._t0 + self._k * self.dt

    @property
    def window(self) -> np.ndarray:
        """The window's nodes (``N + 1`` by ``nz``, a copy): node ``k`` is sample ``start + k``."""
        return np.array([self._w[b] for b in self._zb])

    def update(self, measurements: Sequence[S.Measurement], u: object) -> Estimate:
        """Advance by ``dt`` under torque ``u`` (N m, ``nu`` values; None: no time passes), place
        ``measurements`` at the nodes where they were taken, and solve the window."""
        if not hasattr(self, "_k"):
            raise ConfigError("MHE.update: call reset(x0) first")
        if u is not None:
            u = V.vector("u", u, self.nu, unit="N m")
        t_next = self.t + (self.dt if u is not None else 0.0)
        ms = check_measurements(measurements, self.sensors, self.nu, t_next, self.dt)
        if u is not None:
            self._advance(u)
        self._events: list[str] = []
        nnew = self._place(ms)
        if self._adaptive or self.slip_threshold is not None:
            self._check_encoders(ms)
        if u is None and not nnew:
            return self._est
        prior = self._w.copy()
        nis, rejected = self._nis(prior, nnew)
        self._solve()
        self._covariance(min([i for i, _ in nnew], default=self._k - self._start))
        self._est = self._estimate(tuple(nis), tuple(rejected))
        return self._est

    # --- internals ---------------------------------------------------------------------------

    def _advance(self, u: np.ndarray) -> None:
        """One sample later: shift the window if it is full (arrival cost update), set the
        torque of the new interval and extend the warm start by one model step."""
        N = self.horizon
        self._k += 1
        w = self._w
        if self._k - self._start > N:
            self._start += 1
            # Arrival cost: the dropped node's EKF step (its measurements fused, one prediction).
            if self.arrival is ArrivalUpdate.FILTERED:
                za, Pa = self._zbar, self._Pa
                for j, kind in enumerate(KINDS):
                    if self._M[j, 0]:
                        za, Pa, _ = self._ekf.fuse(za, Pa, kind, self._Y[kind][:, 0])
                self._zbar, Pa = self._ekf.predict(za, Pa, self._U[:, 0])
                if self._rate_on:
                    # The wheel angles' noise of the dropped interval (the rate noise and any
                    # slip), which the arrival filter's own prediction leaves out.
                    th = np.arange(self.nz)[self.index["theta"]]
                    ws = self._wheel_speeds(za[:6])
                    Pa = Pa.copy()
                    Pa[th, th] += self._j2 * (ws * self.dt) ** 2 + self._slipvar[:, 1]
            else:
                self._zbar = w[self._zb[1]].copy()
                Pa = self._Pprior[1].copy()
            if not (np.all(np.isfinite(Pa)) and _is_pd(Pa)):
                self.covariance_resets += 1
                log.warning("MHE: the arrival covariance stopped being positive definite at t = %.4g s; reset to P0 (%d so far)", self.t, self.covariance_resets)
                Pa = self._ekf.initial_covariance
            self._Pa = Pa
            nzw = self.nz + self.nw
            w[: w.size - nzw] = w[nzw:].copy()  # nodes 1..N and noises 1..N-1 move one stage down
            w[self._wb[N - 1]] = 0.0
            self._U[:, :-1] = self._U[:, 1:]
            self._slipvar[:, :-1] = self._slipvar[:, 1:]
            self._slipvar[:, -1] = 0.0
            for Y in self._Y.values():
                Y[:, :-1] = Y[:, 1:]
                Y[:, -1] = 0.0
            self._M[:, :-1] = self._M[:, 1:]
            self._M[:, -1] = 0.0
            self._Pprior[:-1] = self._Pprior[1:].copy()
            self._Ppost[:-1] = self._Ppost[1:].copy()
            self._Pprior[0] = self._Pa
        i = self._k - self._start  # the present node
        self._U[:, i - 1 :] = u[:, None]  # the torque over the last dt, held after the present
        for j in range(i, N + 1):
            z = w[self._zb[j - 1]]
            w[self._zb[j]] = np.clip(np.asarray(self.step(z, u, np.zeros(self.nw))).ravel(), self._lbz, self._ubz)
        self._guess = w.copy()
    def _wheel_speeds(self, x: np.ndarray) -> np.ndarray:
        """The rigid model's wheel speeds (rad/s) of world state ``x``."""
        return np.asarray(self.robot.wheel_speeds(x)).ravel()

    @property
    def wheel_rate_noise_estimate(self) -> float:
        """The relative wheel-rate noise the window uses now (0: even wheels)."""
        return math.sqrt(self._j2)

    def _place(self, ms: list[S.Measurement]) -> list[tuple[int, str]]:
        """Put each measurement at its node; returns ``(node, kind)`` of those placed."""
        out = []
        for m in ms:
            j = self._k if self.assume_no_latency else min(self._k, int(round((m.t_taken - self._t0) / self.dt)))
            i = j - self._start
            if i < 0:
                self.dropped += 1
                log.warning("MHE: a %s measurement taken at %.4g s is older than the window (%d samples); dropped", m.kind, m.t_taken, self.horizon)
                continue
            if m.kind == "encoders":
                y = self._ekf.encoders.angles(m.value)
            else:
                y = np.asarray(m.value, dtype=float).reshape(-1)
            if m.kind == "pose":
                # Near the node's heading, so that the window's data stay continuous.
                zphi = self._w[self._zb[i]][2]
                y = y.copy()
                y[2] = zphi + wrap_angle(y[2] - zphi)
            self._Y[m.kind][:, i] = y
            self._M[KINDS.index(m.kind), i] = 1.0
            out.append((i, m.kind))
        return out

    def _nis(self, prior: np.ndarray, placed: list[tuple[int, str]]) -> tuple[list, list]:
        """NIS of each placed measurement against the prior; those beyond the gate are masked
        out again (rejected, counted)."""
        out, rejected = [], []
        for i, kind in placed:
            H, R = self._H[kind], self._R[kind]
            z = prior[self._zb[i]]
            c = self._c[kind]
            r = self._Y[kind][:, i] - (H @ z + c)
            if kind == "pose":
                r[2] = wrap_angle(r[2])
            P = self._Pprior[i]
            q = float(r @ np.linalg.solve(H @ P @ H.T + R, r))
            out.append((kind, q, R.shape[0]))
            if kind not in self._thr:
                continue
            if q <= self._thr[kind]:
                self._streak[kind] = 0
            elif self._streak[kind] >= self.max_rejections:
                # A lock-out: placed past the gate, the arrival re-opened by what it says.
                self._streak[kind] = 0
                self.forced += 1
                self._events.append("recovery")
                Pa = self._Pa.copy()
                if kind == "pose":
                    span = max(self.horizon * self.dt, self.dt)
                    Pa[:3, :3] += np.diag(r**2)
                    Pa[3:6, 3:6] += np.diag((r / span) ** 2)
                else:
                    Pa[:6, :6] += np.diag(np.diag(Pa[:6, :6]))
                self._Pa = Pa
                self._Pprior[0] = Pa
                log.info("MHE: %d %s measurements rejected in a row at t = %.4g s; the next placed past the gate (counted in forced)", self.max_rejections, kind, self.t)
            else:
                self._streak[kind] += 1
                self._M[KINDS.index(kind), i] = 0.0
                self.rejected[kind] += 1
                rejected.append(kind)
        return out, rejected

    def _params(self) -> np.ndarray:
        p = np.empty(self._np)
        sl = self._p_slices
        p[sl["u"]] = self._U[:, : self.horizon].ravel(order="F")
        p[sl["enc"]] = self._Y["encoders"].ravel(order="F")
        p[sl["gyro"]] = self._Y["gyro"].ravel(order="F")
        p[sl["pose"]] = self._Y["pose"].ravel(order="F")
        p[sl["mask"]] = self._M.ravel(order="F")
        p[sl["zbar"]] = self._zbar
        p[sl["Wa"]] = np.linalg.inv(self._Pa).ravel(order="F")
        if self._rate_on:
            # The wheel angles' noise weights per interval, from the warm start's wheel speeds
            # (a floor of 1 % of the encoders' quantisation variance keeps them finite).
            X = np.array([self._w[self._zb[k]][:6] for k in range(self.horizon)])
            ws = np.asarray(self._ws_nodes(X.T)).T
            var = self._j2 * (ws * self.dt) ** 2 + 0.01 * self._ekf.encoders.angle_variance + self._slipvar[:, 1:].T
            p[sl["theta_iw"]] = (1.0 / var).ravel()
        return p

    def _solve(self) -> None:
        """Solve the window from the warm start; on failure keep the (propagated) warm start."""
        nlp = self._nlp
        w0 = np.clip(self._w, nlp.lbw, nlp.ubw)
        t = time.perf_counter()
        try:
            if self.solver is MHESolver.SQP_RTI:
                w = self._rti_step(w0)
                ok, status = w is not None, "one Gauss-Newton step"
                if not ok:
                    raise FloatingPointError("the Gauss-Newton step is not finite")
            else:
                w, status, ok = self._nlp_solve(w0)
        except Exception as exc:  # a solver error must not end the loop
            w, status, ok = None, f"exception: {exc}", False
        self.solve_times.append(time.perf_counter() - t)
        self.last_status = status
        if ok:
            self._w = w
        else:
            self.failures += 1
            log.warning("MHE: the solve at t = %.4g s failed (%s); keeping the propagated estimate (%d failures so far)", self.t, status, self.failures)
            self._w = self._guess.copy()

    def _rti_step(self, w0: np.ndarray) -> np.ndarray | None:
        """The Gauss-Newton step, projected on the bounds (counted in :attr:`projections`)."""
        w = np.asarray(self._rti(w0, self._params())).ravel()
        if not np.all(np.isfinite(w)):
            return None
        lb, ub = self._nlp.lbw, self._nlp.ubw
        if np.any(w < lb) or np.any(w > ub):
            self.projections += 1
            w = np.clip(w, lb, ub)
        return w

    def _nlp_solve(self, w0: np.ndarray) -> tuple[np.ndarray, str, bool]:
        nlp = self._nlp
        w, st = nlp.solve(w0, self._params())
        status = str(st.get("return_status", ""))
        self.last_stats = st
        ok = (bool(st.get("success", False)) or status in _OK) and bool(np.all(np.isfinite(w)))
        return w, status, ok

    def _covariance(self, first: int) -> None:
        """Re-run the covariance recursion from node ``first`` to the present, linearised at the
        solution; the earlier nodes keep the values of the solves that last changed them."""
        i_now = self._k - self._start
        w = self._w
        for j in range(min(first, i_now), i_now + 1):
            Pn, Pp = self._cov_node(self._Pprior[j], w[self._zb[j]], self._U[:, j], self._M[:, j], self._j2)
            self._Pprior[j + 1], self._Ppost[j] = np.asarray(Pn), np.asarray(Pp)
        P = self._Ppost[i_now]
        if not (np.all(np.isfinite(P)) and _is_pd(P)):
            self.covariance_resets += 1
            log.warning("MHE: the covariance stopped being positive definite at t = %.4g s; reset to P0 (%d so far)", self.t, self.covariance_resets)
            self._Pa = self._ekf.initial_covariance
            self._Pprior[:] = self._Pa
            self._Ppost[:] = self._Pa

    def _estimate(self, nis: tuple, rejected: tuple = ()) -> Estimate:
        ix = self.index
        i = self._k - self._start
        z = self._w[self._zb[i]]
        P = self._Ppost[i]
        return Estimate(
            t=self.t,
            x=z[:6].copy(),
            P=P[:6, :6].copy(),
            d=z[ix["d"]].copy() if self.estimate_disturbance else None,
            gyro_bias=float(z[ix["bias"]][0]) if self.estimate_gyro_bias else None,
            nis=nis,
            rejected=rejected,
            events=tuple(getattr(self, "_events", ())),
        )

    @property
    def z(self) -> np.ndarray:
        """The present node's full augmented state (a copy; see :attr:`index`)."""
        return self._w[self._zb[self._k - self._start]].copy()

    @property
    def P_full(self) -> np.ndarray:
        """The present node's full augmented covariance (a copy)."""
        return self._Ppost[self._k - self._start].copy()


def _is_pd(P: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return True
