"""The robot's dynamics as CasADi Functions, built once (derived in docs/model.rst).

State ``x = [X, Y, phi, Xdot, Ydot, phidot]`` in the world frame (m, rad, m/s, rad/s);
input ``tau`` the wheel torques (N m) in the robot's wheel order.

Body dynamics (the paper's eqs. 14-18), with viscous wheel friction ``b``, a smoothed
Coulomb wheel friction ``c`` (``eps = COULOMB_EPS``, 0.05 rad/s) and a viscous yaw damping
``d`` of the body (roller scrub)::

    Mbar nudot + H(omega) nu = B (tau - b thetadot - c tanh(thetadot / eps)) - [0, 0, d omega],
    thetadot = A^T nu / r
    Mbar = diag(m, m, Iz) + (J / r^2) A A^T,                                   B = A / r

and ``qddot = R(phi) (nudot + [-omega vy, omega vx, 0])``, where ``nu = R(phi)^T qdot =
[vx, vy, omega]`` is the body twist (the formulas' name for it; in code it is ``twist``, and
``nu`` is the number of wheels, the inputs, as in ``OmniRobot.nu``).
"""

from __future__ import annotations

from collections import OrderedDict

import casadi as ca
import numpy as np

from . import validation as V
from .codegen import compile_function
from .errors import ConfigError
from .integrators import Method, build_discrete
from .params import COULOMB_EPS, RobotParams

__all__ = ["OmniRobot", "body_twist_rates", "mass_matrix", "rotation_matrix", "wheel_friction"]


def mass_matrix(p: RobotParams) -> np.ndarray:
    """``Mbar = diag(m, m, Iz) + (J / r^2) A A^T`` (kg, kg, kg m^2): the body's mass matrix with
    the wheels' reflected inertia, in the body frame."""
    A = p.A
    return np.diag([p.m, p.m, p.Iz]) + (p.J / p.r**2) * (A @ A.T)


def rotation_matrix(phi: ca.SX) -> ca.SX:
    """The planar rotation by heading ``phi`` (rad) as a 3 x 3 CasADi matrix: world ``[Xdot,
    Ydot, phidot] = R(phi) [vx, vy, omega]`` body (m/s, m/s, rad/s); the yaw row is the identity.

    Parameters
    ----------
    phi : casadi.SX
        Heading (rad), a CasADi scalar expression (or a number).

    Returns
    -------
    casadi.SX
        ``[[cos phi, -sin phi, 0], [sin phi, cos phi, 0], [0, 0, 1]]``.
    """
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _is_zero(v) -> bool:
    """``v`` is a plain number equal to 0 (a CasADi symbol never is)."""
    return isinstance(v, (int, float, np.floating, np.integer)) and float(v) == 0.0


def wheel_friction(thetadot, b, c, eps: float = COULOMB_EPS):
    """Friction torque at each wheel, ``b thetadot + c tanh(thetadot / eps)`` (N m).

    ``b`` (N m s/rad) and ``c`` (N m) are numbers or CasADi expressions; a term whose
    coefficient is the number 0 is left out, so a robot without Coulomb friction has exactly
    the expressions (and compiled-code cache keys) it had before the term existed.

    Parameters
    ----------
    thetadot : casadi expression, shape (n, 1)
        Wheel speeds (rad/s).
    b, c : float or casadi expression
        Viscous and Coulomb friction coefficients.
    eps : float
        Speed scale of the Coulomb term's smoothing (rad/s).
    """
    out = b * thetadot
    if not _is_zero(c):
        out = out + c * ca.tanh(thetadot / eps)
    return out


def body_twist_rates(params: RobotParams, twist, tau, P=None, eps: float = COULOMB_EPS, heading=None, mass_inverse=None):
    """``(twist_dot, thetadot)``: the body-frame velocity dynamics, the one builder of them.

    ``Mbar twist_dot = B (tau - b thetadot - c tanh(thetadot / eps)) - H(omega) twist
    - [0, 0, d omega] + m [R(phi)^T g_s; 0]`` with ``thetadot = A^T twist / r`` and ``g_s =
    (slope_x, slope_y)`` the floor's slope (in-plane gravity, world frame): the layout ``A``
    and radius ``r`` are always ``params``'s. A friction, damping or slope term whose
    coefficient is the number 0 is left out (so the expressions, and compiled-code cache keys,
    are those of the model without it).

    Parameters
    ----------
    params : RobotParams
        Geometry, and the values of ``m, Iz, J, friction, coulomb, yaw_damping, slope_x,
        slope_y`` when ``P`` is omitted.
    twist : casadi expression, shape (3, 1)
        Body twist ``[vx, vy, omega]`` (m/s, rad/s).
    tau : casadi expression, shape (n, 1)
        Wheel torques (N m).
    P : sequence of 5, 6 or 8, optional
        ``[m, Iz, J, friction, coulomb, yaw_damping, slope_x, slope_y]`` (kg, kg m^2, kg m^2,
        N m s/rad, N m, N m s/rad, m/s^2, m/s^2) as numbers or CasADi symbols (identification);
        of 5 without yaw damping, of 6 without the slope. Omitted: ``params``'s numbers, with
        ``Mbar^-1`` computed in numpy (the robot's own Functions); given: ``Mbar`` is solved
        symbolically.
    eps : float
        Speed scale of the smoothed Coulomb friction (rad/s).
    heading : casadi expression, optional
        The body's heading ``phi`` (rad): needed when the slope is in the model (a world force
        seen in the body frame).
    mass_inverse : casadi expression, shape (3, 3), optional
        ``Mbar^-1`` of ``P``, built once by the caller (:func:`mass_inverse`): with ``P``
        symbolic, a solve in every RK4 stage would repeat it in the expression graph.

    Returns
    -------
    twist_dot, thetadot : casadi expressions
        Body acceleration (m/s^2, rad/s^2) and wheel speeds (rad/s).
    """
    A, r = params.A, params.r
    if P is None:
        m, Iz, J, b, c, d = params.m, params.Iz, params.J, params.friction, params.coulomb, params.yaw_damping
        gx, gy = params.slope_x, params.slope_y
    else:
        npar = P.numel() if hasattr(P, "numel") else len(P)
        if npar not in (5, 6, 8):
            raise ConfigError.field("P", f"{npar} entries", "5 ([m, Iz, J, friction, coulomb]), 6 (and yaw_damping) or 8 (and slope_x, slope_y)")
        m, Iz, J, b, c = (P[i] for i in range(5))
        d = P[5] if npar >= 6 else 0.0
        gx, gy = (P[6], P[7]) if npar == 8 else (0.0, 0.0)
    thetadot = (A.T @ twist) / r
    H_twist = ca.vertcat(-m * twist[2] * twist[1], m * twist[2] * twist[0], 0)
    # Written term by term (not tau - wheel_friction(...)) so that the floating-point operations,
    # and hence every result, are the ones of the two copies this builder replaced.
    tau_eff = tau - b * thetadot
    if not _is_zero(c):
        tau_eff = tau_eff - c * ca.tanh(thetadot / eps)
    rhs = (A / r) @ tau_eff - H_twist
    if not _is_zero(d):
        rhs = rhs - ca.vertcat(0, 0, d * twist[2])
    if not (_is_zero(gx) and _is_zero(gy)):
        if heading is None:
            raise ConfigError.field("heading", None, "the body's heading phi (a sloped floor is a world force: slope_x, slope_y nonzero)")
        co, si = ca.cos(heading), ca.sin(heading)
        rhs = rhs + ca.vertcat(m * (co * gx + si * gy), m * (-si * gx + co * gy), 0)
    if P is None:
        Mbar = np.diag([m, m, Iz]) + (J / r**2) * (A @ A.T)
        return np.linalg.inv(Mbar) @ rhs, thetadot
    if mass_inverse is not None:
        return mass_inverse @ rhs, thetadot
    Mbar = ca.diag(ca.vertcat(m, m, Iz)) + (J / r**2) * (A @ A.T)
    return ca.solve(Mbar, rhs), thetadot


def mass_inverse(params: RobotParams, P):
    """``Mbar^-1`` (3 x 3) of the symbolic parameters ``P = [m, Iz, J, ...]`` and ``params``'s
    geometry, for :func:`body_twist_rates`'s ``mass_inverse``."""
    A, r = params.A, params.r
    Mbar = ca.diag(ca.vertcat(P[0], P[0], P[1])) + (P[2] / r**2) * (A @ A.T)
    return ca.inv(Mbar)


#: Most derived Functions (discretisations, rollouts, maps) an OmniRobot keeps; the least
#: recently used is dropped beyond it, so sweeping over many horizons or durations cannot grow
#: memory without bound.
CACHE_SIZE = 64


class _FunctionCache:
    """A small least-recently-used cache of derived Functions, keyed by their parameters."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = maxsize
        self._d: OrderedDict[tuple, ca.Function] = OrderedDict()

    def get_or_build(self, key: tuple, build) -> ca.Function:
        f = self._d.get(key)
        if f is None:
            f = build()
            self._d[key] = f
            while len(self._d) > self.maxsize:
                self._d.popitem(last=False)
        else:
            self._d.move_to_end(key)
        return f

    def __len__(self) -> int:
        return len(self._d)


class OmniRobot:
    """An omnidirectional robot as a set of CasADi Functions.

    The Functions are built once in the constructor from ``params``, in SX (cheap to evaluate
    and to differentiate), and never change: build another ``OmniRobot`` for other parameters.

    Parameters
    ----------
    params : RobotParams, optional
        Physical parameters; the documented defaults when omitted.

    Attributes
    ----------
    nx : int
        State size, 6.
    nu : int
        Number of wheels (inputs).
    A : numpy.ndarray, shape (3, nu)
        Body wrench ``[F_mx, F_my, tau_m] = A @ F`` for wheel traction forces ``F`` (N).
    B : numpy.ndarray, shape (3, nu)
        ``A / r``: body wrench per wheel torque.
    Mbar : numpy.ndarray, shape (3, 3)
        Body-frame mass matrix with the reflected wheel inertia (kg, kg m^2).
    forward_dynamics : casadi.Function
        ``(x[6], tau[nu]) -> (xdot[6])``.
    inverse_dynamics : casadi.Function
        ``(x[6], qdd[3]) -> (tau[nu])``: the torques that produce world acceleration ``qdd``
        at state ``x``; least-norm torques when ``nu > 3``.
    wheel_speeds : casadi.Function
        ``(x[6]) -> (omega[nu])``, wheel angular speeds (rad/s).
    body_twist : casadi.Function
        ``(x[6]) -> (twist[3])``, ``[vx, vy, omega]`` in the body frame (m/s, rad/s).
    kinetic_energy : casadi.Function
        ``(x[6]) -> (E)``, body translation and rotation plus wheel spin (J).
    body_dynamics : casadi.Function
        ``(z[6], tau[nu]) -> (zdot[6])`` in body coordinates ``z = [X, Y, phi, vx, vy, omega]``
        (pose in the world, twist in the body frame): the same model after the change of
        variables ``twist = R^T qdot``.
    wheel_speeds_body : casadi.Function
        ``(twist[3]) -> (omega[nu])``: wheel speeds from the body twist, ``A^T twist / r``.
    to_body, to_world : casadi.Function
        ``x <-> z`` conversions.
    """

    nx: int = 6

    def __init__(self, params: RobotParams | None = None) -> None:
        if params is None:
            params = RobotParams()
        if not isinstance(params, RobotParams):
            raise ConfigError.field("params", type(params).__name__, "a RobotParams")
        self.params = params
        p = params
        A = p.A
        n = A.shape[1]
        self.nu = n
        self.A = A
        self.B = A / p.r
        self.Mbar = mass_matrix(p)
        # Least-norm right inverse of B: exact inverse for 3 wheels.
        Bpinv = self.B.T @ np.linalg.inv(self.B @ self.B.T)

        self._build_world_functions(Bpinv)
        self._build_body_functions()
        self._cache = _FunctionCache(CACHE_SIZE)

    def _build_world_functions(self, Bpinv: np.ndarray) -> None:
        """The Functions of the world-frame state ``x``: forward and inverse dynamics, wheel
        speeds, body twist, kinetic energy and ``to_body`` (the velocity dynamics from
        :func:`body_twist_rates`).

        Parameters
        ----------
        Bpinv : numpy.ndarray, shape (n, 3)
            The least-norm right inverse of ``B`` (its inverse for three wheels).
        """
        p, n = self.params, self.nu
        x = ca.SX.sym("x", 6)
        tau = ca.SX.sym("tau", n)
        qdd_in = ca.SX.sym("qdd", 3)
        phi = x[2]
        qdot = x[3:6]
        R = rotation_matrix(phi)
        twist = R.T @ qdot
        vx, vy, om = twist[0], twist[1], twist[2]
        # H(omega) twist, and the transport term of the rotating frame: qdd = R (twist_dot + S twist).
        H_twist = ca.vertcat(-p.m * om * vy, p.m * om * vx, 0)
        S_twist = ca.vertcat(-om * vy, om * vx, 0)

        twist_dot, thetadot = body_twist_rates(p, twist, tau, heading=phi)
        qdd = R @ (twist_dot + S_twist)
        self.forward_dynamics = ca.Function(
            "forward_dynamics", [x, tau], [ca.vertcat(qdot, qdd)], ["x", "tau"], ["xdot"]
        )

        twist_dot_des = R.T @ qdd_in - S_twist
        wrench = self.Mbar @ twist_dot_des + H_twist
        if p.yaw_damping != 0.0:
            wrench = wrench + ca.vertcat(0, 0, p.yaw_damping * om)
        if p.has_slope:  # the wheels hold the robot against the slope's pull m R^T g_s
            wrench = wrench - p.m * (R.T @ ca.vertcat(p.slope_x, p.slope_y, 0))
        tau_out = Bpinv @ wrench + wheel_friction(thetadot, p.friction, p.coulomb)
        self.inverse_dynamics = ca.Function(
            "inverse_dynamics", [x, qdd_in], [tau_out], ["x", "qdd"], ["tau"]
        )
        self.wheel_speeds = ca.Function("wheel_speeds", [x], [thetadot], ["x"], ["omega"])
        self.body_twist = ca.Function("body_twist", [x], [twist], ["x"], ["twist"])
        # Written from its parts (body + wheel spin), not from Mbar: an independent path that
        # the power-balance test checks against the dynamics.
        energy = 0.5 * (p.m * (vx**2 + vy**2) + p.Iz * om**2) + 0.5 * p.J * ca.sumsqr(thetadot)
        self.kinetic_energy = ca.Function("kinetic_energy", [x], [energy], ["x"], ["E"])
        self.to_body = ca.Function("to_body", [x], [ca.vertcat(x[:3], twist)], ["x"], ["z"])

    def _build_body_functions(self) -> None:
        """The same dynamics in body coordinates ``z``: ``body_dynamics``,
        ``wheel_speeds_body`` and ``to_world`` (from :func:`body_twist_rates`)."""
        p, n = self.params, self.nu
        tau = ca.SX.sym("tau", n)
        # The same dynamics in body coordinates z = [X, Y, phi, vx, vy, omega]: an exact change
        # of variables (twist = R^T qdot) in which the velocity dynamics are bilinear and the wheel
        # speeds linear; the planner works in them because their derivatives are far cheaper.
        z = ca.SX.sym("z", 6)
        twist_b = z[3:6]
        Rz = rotation_matrix(z[2])
        twist_dot_b, thd_b = body_twist_rates(p, twist_b, tau, heading=z[2])
        self.body_dynamics = ca.Function(
            "body_dynamics", [z, tau], [ca.vertcat(Rz @ twist_b, twist_dot_b)], ["z", "tau"], ["zdot"]
        )
        self.wheel_speeds_body = ca.Function("wheel_speeds_body", [twist_b], [thd_b], ["twist"], ["omega"])
        self.to_world = ca.Function("to_world", [z], [ca.vertcat(z[:3], Rz @ twist_b)], ["z"], ["x"])

    def discrete(self, dt: float, method: Method | str = "rk4", substeps: int = 1) -> ca.Function:
        """The one-step map ``F(x, tau) -> x_next`` over ``dt`` seconds, torque held constant.

        Parameters
        ----------
        dt : float
            Step (s).
        method : {"rk4", "cvodes", "collocation"}
            See :class:`omnictrl.integrators.Method`.
        substeps : int
            Integration steps per ``dt`` (RK4, collocation).

        Returns
        -------
        casadi.Function
            ``(x[6], tau[nu]) -> (x_next[6])``; built once per ``(dt, method, substeps)`` and
            cached on the robot.
        """
        dt = V.positive("dt", dt, unit="s")
        m = V.choice("method", method, Method)
        substeps = V.integer("substeps", substeps, minimum=1)
        key = ("discrete", dt, m, substeps)
        return self._cache.get_or_build(key, lambda: build_discrete(self.forward_dynamics, dt, m, substeps))

    def compiled_discrete(self, dt: float, substeps: int = 1) -> ca.Function:
        """:meth:`discrete` with RK4, compiled to C (see :func:`omnictrl.codegen.compile_function`).

        Same signature and values; several times faster per call. The shared library is cached
        on disk, so only the first use on a machine pays the compile time (about 0.2 s).
        """
        dt = V.positive("dt", dt, unit="s")
        substeps = V.integer("substeps", substeps, minimum=1)
        key = ("compiled", dt, substeps)
        return self._cache.get_or_build(key, lambda: compile_function(self.discrete(dt, Method.RK4, substeps)))

    def rollout(
        self, dt: float, K: int, method: Method | str = "rk4", substeps: int = 1, *, compiled: bool = False
    ) -> ca.Function:
        """``K`` steps of :meth:`discrete` accumulated: ``(x0[6], U[nu x K]) -> X[6 x K]``.

        ``X[:, k]`` is the state after step ``k``. Built with ``mapaccum`` (one call, no Python
        loop) and cached per ``(dt, K, method, substeps, compiled)``; ``compiled=True`` uses
        :meth:`compiled_discrete` and needs ``method="rk4"``.
        """
        dt = V.positive("dt", dt, unit="s")
        m = V.choice("method", method, Method)
        K = V.integer("K", K, minimum=1, maximum=V.MAX_SAMPLES)
        substeps = V.integer("substeps", substeps, minimum=1)
        compiled = V.flag("compiled", compiled)
        if compiled and m is not Method.RK4:
            raise ConfigError.field("method", m.value, "'rk4' when compiled=True (integrator plugins do not generate C)")
        key = ("rollout", dt, K, m, substeps, compiled)
        step = (lambda: self.compiled_discrete(dt, substeps)) if compiled else (lambda: self.discrete(dt, m, substeps))
        return self._cache.get_or_build(key, lambda: step().mapaccum(K))

    def mapped(self, name: str, N: int) -> ca.Function:
        """One of the robot's Functions evaluated over ``N`` columns at once (cached ``map``).

        ``name`` is ``"forward_dynamics"``, ``"inverse_dynamics"``, ``"wheel_speeds"``,
        ``"body_twist"`` or ``"kinetic_energy"``.
        """
        allowed = ("forward_dynamics", "inverse_dynamics", "wheel_speeds", "body_twist", "kinetic_energy", "to_body", "to_world")
        name = V.choice("name", name, allowed)
        N = V.integer("N", N, minimum=1, maximum=V.MAX_SAMPLES)
        key = ("map", name, N)
        return self._cache.get_or_build(key, lambda: getattr(self, name).map(N))

    def __repr__(self) -> str:
        return f"OmniRobot(nu={self.nu}, params={self.params.name!r})"
