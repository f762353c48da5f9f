"""Discretisation of the continuous dynamics into a one-step Function ``F(x, tau) -> x_next``.

The torque is held constant over the step (zero-order hold), as a digital controller applies it.
"""

from __future__ import annotations

import math
from enum import Enum

import casadi as ca

from .errors import ConfigError

__all__ = ["Method", "build_discrete", "rk4_states"]


class Method(str, Enum):
    """Integration schemes for :meth:`OmniRobot.discrete`."""

    #: Classic fourth-order Runge-Kutta, ``substeps`` fixed steps, built in SX: cheap Jacobians.
    RK4 = "rk4"
    #: SUNDIALS CVODES (adaptive BDF), tolerances 1e-12: a reference-quality integrator.
    CVODES = "cvodes"
    #: CasADi's implicit Legendre collocation integrator, ``substeps`` finite elements, degree 4.
    COLLOCATION = "collocation"

    @classmethod
    def parse(cls, value: Method | str, field: str = "method") -> Method:
        """Convert a string at the API edge, with a clear error naming the allowed values."""
        try:
            return cls(value)
        except ValueError:
            raise ConfigError.field(field, value, f"one of {[m.value for m in cls]}") from None


def rk4(f, z, h, steps: int = 1):
    """``steps`` classic RK4 steps of length ``h`` of ``zdot = f(z)`` (``f`` any callable on
    CasADi or NumPy values, with its inputs, such as the torques, bound in it)."""
    for _ in range(steps):
        k1 = f(z)
        k2 = f(z + h / 2 * k1)
        k3 = f(z + h / 2 * k2)
        k4 = f(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


def rk4_states(ode: ca.Function, x, u, h, substeps: int = 1) -> list:
    """The states after each of ``substeps`` RK4 steps of length ``h / substeps``.

    ``x``, ``u`` and ``h`` may be symbolic (SX/MX) or numeric; the last entry is the state at
    the end of the interval.
    """
    hs = h / substeps
    out = []
    xk = x
    for _ in range(substeps):
        k1 = ode(xk, u)
        k2 = ode(xk + hs / 2 * k1, u)
        k3 = ode(xk + hs / 2 * k2, u)
        k4 = ode(xk + hs * k3, u)
        xk = xk + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(xk)
    return out


def build_discrete(
    ode: ca.Function, dt: float, method: Method | str = Method.RK4, substeps: int = 1
) -> ca.Function:
    """One step of length ``dt`` of ``ode(x, tau) -> xdot`` as a Function.

    Parameters
    ----------
    ode : casadi.Function
        Continuous dynamics with inputs ``(x, tau)`` and output ``xdot``.
    dt : float
        Step length (s), > 0.
    method : Method or str
        ``"rk4"``, ``"cvodes"`` or ``"collocation"``.
    substeps : int
        RK4 steps, or collocation finite elements, per ``dt``; ignored by CVODES, which
        chooses its own steps.

    Returns
    -------
    casadi.Function
        ``F(x[nx], tau[nu]) -> x_next[nx]``.
    """
    method = Method.parse(method)
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ConfigError.field("dt", dt, "a positive number of seconds") from None
    if not (math.isfinite(dt) and dt > 0.0):
        raise ConfigError.field("dt", dt, "a positive, finite number of seconds")
    if not isinstance(substeps, int) or isinstance(substeps, bool) or substeps < 1:
        raise ConfigError.field("substeps", substeps, "an integer >= 1")
    nx = ode.size1_in(0)
    nu = ode.size1_in(1)

    if method is Method.RK4:
        x = ca.SX.sym("x", nx)
        u = ca.SX.sym("tau", nu)
        xk = rk4_states(ode, x, u, dt, substeps)[-1]
        return ca.Function("F_rk4", [x, u], [xk], ["x", "tau"], ["x_next"])

    xs = ca.SX.sym("x", nx)
    us = ca.SX.sym("tau", nu)
    dae = {"x": xs, "p": us, "ode": ode(xs, us)}
    if method is Method.CVODES:
        opts = {"abstol": 1e-12, "reltol": 1e-12}
    else:
        opts = {"number_of_finite_elements": substeps, "interpolation_order": 4}
    integ = ca.integrator(f"I_{method.value}", method.value, dae, 0.0, dt, opts)
    x = ca.MX.sym("x", nx)
    u = ca.MX.sym("tau", nu)
    return ca.Function(
        f"F_{method.value}", [x, u], [integ(x0=x, p=u)["xf"]], ["x", "tau"], ["x_next"]
    )
