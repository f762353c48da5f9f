"""The robot's dynamics with its inertial and friction parameters as symbols.

The identification state of one log is ``s = [vx, vy, omega, theta_1..n]`` (body twist, m/s and
rad/s, then the wheel angles, rad), followed by ``[X, Y, phi]`` (m, rad) when the log has a pose
channel: the twist dynamics do not depend on the pose, so a log without pose fixes leaves the
pose out and every state of the model stays observable. The parameter vector is
``P = [m, Iz, J, b, c]`` (kg, kg m^2, kg m^2, N m s/rad, N m): ``b`` the viscous and ``c`` the
Coulomb wheel friction, smoothed as ``c tanh(thetadot / eps)`` (``RobotParams.friction`` and
``RobotParams.coulomb``), ``P = [m, Iz, J, b, c, d]`` when the yaw damping ``d``
(``RobotParams.yaw_damping``, N m s/rad) is estimated or nonzero, and ``P = [m, Iz, J, b, c,
d, gx, gy]`` when the floor's slope (``RobotParams.slope_x``, ``slope_y``, m/s^2, a world
force: only with the pose in the state) is (:func:`n_params`), so that a model without a term
keeps exactly the Functions it had before the term existed. The dynamics are :func:`omnictrl.model.body_twist_rates`, the builder
of ``OmniRobot``'s own, with ``P`` as symbols.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ..integrators import rk4
from ..model import body_twist_rates, mass_inverse
from ..params import COULOMB_EPS, RobotParams

#: Every parameter the model has, in the order of ``P``.
PARAMS = ("m", "Iz", "J", "friction", "coulomb", "yaw_damping", "slope_x", "slope_y")
UNITS = {"m": "kg", "Iz": "kg m^2", "J": "kg m^2", "friction": "N m s/rad", "coulomb": "N m", "yaw_damping": "N m s/rad",
         "slope_x": "m/s^2", "slope_y": "m/s^2"}
#: The parameters that need the pose in the state (the slope is a world force).
WORLD = ("slope_x", "slope_y")

__all__ = ["PARAMS", "UNITS", "COULOMB_EPS", "n_params", "param_vector", "twist_rates", "step_function", "output_function", "segment_function", "geometry"]


def n_params(params: RobotParams, estimate: tuple[str, ...] = ()) -> int:
    """Length of ``P``: 8 when the slope is estimated or nonzero in ``params``, else 6 when
    ``yaw_damping`` is in ``estimate`` or nonzero in ``params``, else 5."""
    if any(nm in estimate for nm in WORLD) or params.has_slope:
        return 8
    return 6 if ("yaw_damping" in estimate or params.yaw_damping != 0.0) else 5


def param_vector(params: RobotParams, npar: int | None = None) -> np.ndarray:
    """``P`` of a RobotParams: ``[m, Iz, J, friction, coulomb]``, then ``yaw_damping`` when
    ``npar`` is 6 or 8, then ``slope_x, slope_y`` when it is 8 (by default: :func:`n_params`)."""
    npar = n_params(params) if npar is None else npar
    return np.array([getattr(params, nm) for nm in PARAMS[:npar]], dtype=float)


def twist_rates(params: RobotParams, nu, tau, P, eps: float = COULOMB_EPS, heading=None, Minv=None):
    """``(nudot, thetadot)`` of body twist ``nu`` under torques ``tau`` with parameters ``P``
    (:func:`omnictrl.model.body_twist_rates` with ``P`` given; ``heading`` for the slope,
    ``Minv`` the mass matrix's inverse when built once outside)."""
    return body_twist_rates(params, nu, tau, P, eps, heading, Minv)


def state_size(n: int, pose: bool) -> int:
    return 3 + n + (3 if pose else 0)


def step_function(params: RobotParams, pose: bool, substeps: int, eps: float = COULOMB_EPS, npar: int = 5) -> ca.Function:
    """``(s, tau, h, P[npar]) -> s_next``: ``substeps`` RK4 steps over ``h`` seconds, torque held."""
    n = params.n_wheels
    ns = state_size(n, pose)
    s = ca.SX.sym("s", ns)
    tau = ca.SX.sym("tau", n)
    h = ca.SX.sym("h")
    P = ca.SX.sym("P", npar)
    Minv = mass_inverse(params, P)  # once per step, shared by the RK4 stages

    def f(z):
        nu = z[0:3]
        nud, thd = twist_rates(params, nu, tau, P, eps, z[3 + n + 2] if pose else None, Minv)
        parts = [nud, thd]
        if pose:
            phi = z[3 + n + 2]
            c, si = ca.cos(phi), ca.sin(phi)
            parts.append(ca.vertcat(c * nu[0] - si * nu[1], si * nu[0] + c * nu[1], nu[2]))
        return ca.vertcat(*parts)

    z = rk4(f, s, h / substeps, substeps)
    return ca.Function("ident_step", [s, tau, h, P], [z], ["s", "tau", "h", "P"], ["s_next"])


def output_function(params: RobotParams, pose: bool, channels: tuple[str, ...]) -> ca.Function:
    """``(s) -> y``: the channels' predicted measurements, stacked in ``channels`` order."""
    n = params.n_wheels
    s = ca.SX.sym("s", state_size(n, pose))
    nu = s[0:3]
    parts = []
    for ch in channels:
        if ch == "wheel_angles":
            parts.append(s[3:3 + n])
        elif ch == "wheel_speeds":
            parts.append((params.A.T @ nu) / params.r)
        elif ch == "gyro":
            parts.append(nu[2])
        elif ch == "pose":
            parts.append(s[3 + n:3 + n + 3])
    return ca.Function("ident_output", [s], [ca.vertcat(*parts)], ["s"], ["y"])


def geometry(params: RobotParams) -> RobotParams:
    """``params`` with only its geometry (radius, wheel layout): every other value is a symbol of
    ``P`` in the Functions here, so this is their cache key."""
    return RobotParams(r=params.r, wheels=params.wheels, name="geometry")


def segment_function(params: RobotParams, pose: bool, channels: tuple[str, ...], L: int, substeps: int, eps: float = COULOMB_EPS,
                     npar: int = 5) -> ca.Function:
    """``(s0, TAU[n x (L-1)], H[1 x (L-1)], P[npar]) -> Y[ny x L]``: the predicted outputs of ``L``
    consecutive rows from the state ``s0`` at the first.

    Cached per geometry (not per inertial or friction value: those are ``P``) and arguments, so
    that a validation solve with the identified parameters reuses the Function, and the
    derivatives CasADi keeps on it, from the estimation solve.
    """
    return _segment_function(geometry(params), pose, channels, L, substeps, eps, npar)


@functools.lru_cache(maxsize=64)
def _segment_function(params: RobotParams, pose: bool, channels: tuple[str, ...], L: int, substeps: int, eps: float, npar: int) -> ca.Function:
    F = step_function(params, pose, substeps, eps, npar)
    g = output_function(params, pose, channels)
    n = params.n_wheels
    s0 = ca.MX.sym("s0", state_size(n, pose))
    P = ca.MX.sym("P", npar)
    TAU = ca.MX.sym("TAU", n, L - 1)
    H = ca.MX.sym("H", 1, L - 1)
    if L > 1:
        Xs = F.mapaccum("ident_roll", L - 1, [0], [0])(s0, TAU, H, P)
        S = ca.horzcat(s0, Xs)
    else:
        S = s0
    Y = g.map(L)(S)
    f = ca.Function(f"ident_segment_{L}", [s0, TAU, H, P], [Y], ["s0", "TAU", "H", "P"], ["Y"])
    # Short segments as one SX expression: evaluated and differentiated several times faster.
    return f.expand() if (L - 1) * substeps <= EXPAND_STEPS else f


#: Longest segment (in RK4 steps) built as a single SX expression.
EXPAND_STEPS = 1000
