"""Discretisation: convergence order and agreement between schemes."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc

X0 = np.array([0.2, -0.1, 0.3, 0.5, -0.3, 2.0])
TAU = np.array([0.3, -0.2, 0.1])


def _endpoint(robot, dt, T=2.0, method="rk4", substeps=1):
    return oc.simulate(robot, X0, TAU, T=T, dt=dt, method=method, substeps=substeps).x[-1]


def test_rk4_convergence_order_is_four(robot3):
    ref = _endpoint(robot3, 1e-3)  # RK4 error at 1 ms is ~1e-13 here, far below the tested ones
    dts = [0.2, 0.1, 0.05, 0.025]
    errs = [np.abs(_endpoint(robot3, dt) - ref).max() for dt in dts]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < 1e-6
    np.testing.assert_allclose(orders, 4.0, atol=0.15)


def test_substeps_equal_smaller_steps(robot3):
    a = _endpoint(robot3, 0.1, substeps=4)
    b = _endpoint(robot3, 0.025)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("method", ["cvodes", "collocation"])
def test_adaptive_and_implicit_agree_with_rk4(robot3, method):
    ref = _endpoint(robot3, 1e-3)
    sub = 4 if method == "collocation" else 1
    got = _endpoint(robot3, 0.05, method=method, substeps=sub)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8)


def test_rk4_agrees_with_scipy_dop853(robot3):
    import scipy.integrate as scipy_integrate

    f = robot3.forward_dynamics
    sol = scipy_integrate.solve_ivp(
        lambda t, x: np.asarray(f(x, TAU)).ravel(), (0, 2.0), X0, method="DOP853", rtol=1e-13, atol=1e-13
    )
    np.testing.assert_allclose(_endpoint(robot3, 1e-3), sol.y[:, -1], rtol=0, atol=1e-10)


def test_bad_method_and_steps(robot3):
    with pytest.raises(oc.ConfigError, match=r"method = 'euler'.*rk4.*cvodes"):
        robot3.discrete(0.01, "euler")
    with pytest.raises(oc.ConfigError, match="dt"):
        robot3.discrete(-0.01)
    with pytest.raises(oc.ConfigError, match="substeps"):
        robot3.discrete(0.01, "rk4", 0)
