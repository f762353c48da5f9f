"""The stage-wise NLP assembler (omnictrl.ocp) and the messages its users build from it."""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest

import omnictrl as oc
from omnictrl.codegen import DEFAULT_FLAGS
from omnictrl.errors import ConfigError
from omnictrl.mpc import MPCOptions, MPCWeights
from omnictrl.mpc.base import Backend
from omnictrl.mpc.nlp import NLPSolver
from omnictrl.ocp import QRQP_MAX_ITER, Deadline, NLPOptions, StagewiseNLP, describe_violations, solver_options


def _steps(N: int, kind: str = "SX", vector: str | None = None, cap: float | None = None) -> StagewiseNLP:
    """``min sum u_k^2`` s.t. ``x_{k+1} = x_k + u_k``, ``x_0 = p``, ``x_N = 1`` (and ``x_1 <= cap``)."""
    nlp = StagewiseNLP(kind, vector=vector)
    for k in range(N + 1):
        nlp.add_variables(k, f"x{k}", 1)
        if k < N:
            nlp.add_variables(k, f"u{k}", 1, -10.0, 10.0, label=f"step (interval {k})")
    p = nlp.parameters(getattr(ca, kind).sym("p"))
    for k in range(N + 1):
        if k < N:
            nlp.add_constraint(nlp[f"x{k + 1}"] - nlp[f"x{k}"] - nlp[f"u{k}"], 0.0, 0.0, f"dynamics (interval {k})", stage=k)
        if k == 0:
            nlp.add_constraint(nlp["x0"] - p, 0.0, 0.0, "start", stage=k)
        if k == 1 and cap is not None:
            nlp.add_constraint(nlp["x1"], -ca.inf, cap, "cap (node 1)", stage=k)
        if k == N:
            nlp.add_constraint(nlp[f"x{N}"], 1.0, 1.0, "goal", stage=k)
    return nlp


def test_layout_is_stage_wise_and_bounds_follow_it():
    nlp = _steps(3, "MX", vector="w")
    assert [nlp.block(f"{v}{k}") for k in range(3) for v in "xu"] == [slice(i, i + 1) for i in range(6)]
    assert nlp.block("x3") == slice(6, 7) and nlp.nw == 7
    np.testing.assert_array_equal(nlp.lbw, [-np.inf, -10, -np.inf, -10, -np.inf, -10, -np.inf])
    # The blocks are slices of the one vector w: a value of w lands in them in that order.
    f = ca.Function("f", [nlp.w], [ca.vertcat(*[nlp[f"u{k}"] for k in range(3)])])
    np.testing.assert_array_equal(np.asarray(f(np.arange(7.0))).ravel(), [1, 3, 5])
    assert [n for n, _ in nlp.names] == ["dynamics (interval 0)", "start", "dynamics (interval 1)", "dynamics (interval 2)", "goal"]


def test_out_of_stage_order_is_refused():
    nlp = StagewiseNLP()
    nlp.add_variables(1, "a", 2)
    with pytest.raises(ConfigError, match=r"stage of variables 'b' = 0: must be >= 1"):
        nlp.add_variables(0, "b", 1)
    with pytest.raises(ConfigError, match="a name not declared before"):
        nlp.add_variables(1, "a", 1)
    with pytest.raises(ConfigError, match="3 values': must be one value or 2"):
        nlp.add_variables(2, "c", 2, lb=[0.0, 1.0, 2.0])
    nlp.add_constraint(nlp["a"], 0.0, 1.0, "late", stage=2)
    with pytest.raises(ConfigError, match=r"stage of constraint 'early' = 1: must be >= 2"):
        nlp.add_constraint(nlp["a"], 0.0, 1.0, "early", stage=1)
    with pytest.raises(RuntimeError, match="after the symbols"):
        nlp.add_variables(3, "d", 1)


def test_equality_flags_come_from_equal_bounds():
    nlp = _steps(2, cap=0.4)
    # dynamics 0, start, dynamics 1, cap, goal
    assert nlp.equality == [True, True, True, False, True]
    np.testing.assert_array_equal(nlp.ubg, [0, 0, 0, 0.4, 1])
    assert solver_options("fatrop", tol=1e-8, max_iter=10, equality=nlp.equality)["equality"] == nlp.equality
    assert nlp.options("fatrop", tol=1e-8, max_iter=10)["equality"] == nlp.equality


def test_violations_are_named_with_their_amounts():
    nlp = _steps(2, cap=0.4)
    # w = x0, u0, x1, u1, x2 with p = 0: the start is off by 0.25, the first step misses by
    # 0.5 - 0.25 - 0.1 = 0.15, x1 = 0.5 exceeds the cap by 0.1, the goal is missed by 0.3.
    w = [0.25, 0.1, 0.5, 0.2, 0.7]
    viol = nlp.violations(w, [0.0])
    names = [v["name"] for v in viol]
    assert names == ["goal", "start", "dynamics (interval 0)", "cap (node 1)"]
    np.testing.assert_allclose([v["amount"] for v in viol], [0.3, 0.25, 0.15, 0.1], atol=1e-15)
    assert nlp.violations(w, [0.0], top=2) == viol[:2]
    assert describe_violations(viol, 2) == "goal by 0.3, start by 0.25"
    # Variable bounds (|u| <= 10) are checked too, unless asked not to.
    w_out = [0.0, 12.0, 0.4, 0.6, 1.0]
    assert [v["name"] for v in nlp.violations(w_out, [0.0])] == ["dynamics (interval 0)", "step (interval 0) bounds"]
    assert nlp.violations(w_out, [0.0])[1]["amount"] == pytest.approx(2.0, abs=1e-12)
    assert [v["name"] for v in nlp.violations(w_out, [0.0], bounds=False)] == ["dynamics (interval 0)"]
    # Feasible point: nothing; a non-finite row counts as violated by inf.
    assert nlp.violations([0.0, 0.4, 0.4, 0.6, 1.0], [0.0]) == []
    assert nlp.violations([0.0, 0.4, 0.4, 0.6, math.nan], [0.0])[0]["amount"] == math.inf


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "sqpmethod"])
def test_each_solver_solves_the_same_stagewise_nlp(solver):
    """With the cap active the optimum is u = (0.4, 0.6) (cost 0.52); without, u = (0.5, 0.5)."""
    for cap, u_star in ((0.4, [0.4, 0.6]), (None, [0.5, 0.5])):
        nlp = _steps(2, cap=cap)
        cost = nlp["u0"] ** 2 + nlp["u1"] ** 2
        opts = nlp.options(solver, tol=1e-10, max_iter=100, mu_init=1e-2 if solver != "sqpmethod" else None, time_limit=10.0)
        nlp.build(f"steps_{solver}", solver, cost, opts, compiled=False)
        w, st = nlp.solve(np.zeros(nlp.nw), [0.0])
        assert st["success"], st["return_status"]
        np.testing.assert_allclose([w[nlp.block("u0")][0], w[nlp.block("u1")][0]], u_star, atol=1e-6)
        assert nlp.violations(w, [0.0]) == []


def test_options_of_each_solver():
    ip = solver_options("ipopt", tol=1e-7, max_iter=50, mu_init=1e-2, verbose=True, time_limit=0.5, expand=True, extra={"ipopt.tol": 1e-9})
    assert ip == {
        "print_time": False, "expand": True, "ipopt.print_level": 5, "ipopt.sb": "yes", "ipopt.tol": 1e-9, "ipopt.max_iter": 50,
        "ipopt.mu_init": 1e-2, "ipopt.max_wall_time": 0.5, "ipopt.max_cpu_time": 0.5,
    }
    ip0 = solver_options("ipopt", tol=1e-7, max_iter=50)
    assert "ipopt.mu_init" not in ip0 and "ipopt.max_wall_time" not in ip0 and "expand" not in ip0 and ip0["ipopt.print_level"] == 0
    fa = solver_options("fatrop", tol=1e-6, max_iter=20, mu_init=0.05, time_limit=0.5, equality=[True, False], compiled=True)
    assert fa == {
        "print_time": False, "jit_options": {"flags": list(DEFAULT_FLAGS)}, "structure_detection": "auto", "equality": [True, False],
        "fatrop.print_level": -1, "fatrop.tol": 1e-6, "fatrop.max_iter": 20, "fatrop.mu_init": 0.05,
    }
    cb = Deadline(3, 2, 1)
    sq = solver_options("sqpmethod", tol=1e-5, max_iter=7, mu_init=0.1, iteration_callback=cb, compiled=True, jit_flags=("-O1",))
    assert sq["qpsol"] == "qrqp" and sq["qpsol_options"]["max_iter"] == QRQP_MAX_ITER
    assert (sq["tol_du"], sq["tol_pr"], sq["max_iter"], sq["iteration_callback"]) == (1e-5, 1e-5, 7, cb)
    assert sq["jit_options"] == {"flags": ["-O1"]} and not any("mu" in k for k in sq)
    with pytest.raises(ConfigError, match="equality flags"):
        solver_options("fatrop", tol=1e-6, max_iter=20)
    with pytest.raises(ConfigError, match="solver = 'snopt': must be one of ipopt, fatrop, sqpmethod"):
        solver_options("snopt", tol=1e-6, max_iter=20)


def test_sqpmethod_time_limit_is_a_deadline_unless_replaced():
    nlp = _steps(2)
    opts = nlp.options("sqpmethod", tol=1e-8, max_iter=10, time_limit=2.0)
    assert isinstance(nlp.deadline, Deadline) and opts["iteration_callback"] is nlp.deadline
    own = Deadline(nlp.nw, nlp.ng, 1, "own")
    opts = nlp.options("sqpmethod", tol=1e-8, max_iter=10, time_limit=2.0, extra={"iteration_callback": own})
    assert nlp.deadline is None and opts["iteration_callback"] is own
    nlp.options("ipopt", tol=1e-8, max_iter=10, time_limit=2.0)
    assert nlp.deadline is None


def test_failed_converged_mpc_solve_names_the_violated_constraint(robot3):
    """Moving at 1 m/s, the wheels turn at ~21.7 rad/s; 50 ms later they must turn at most
    1 rad/s, with 0.05 N m of torque: infeasible (every corner of the torque box leaves them
    above 20 rad/s). IPOPT fails, and the message names the worst violated constraint with
    its amount, which an independent evaluation at the returned plan confirms."""
    lim = oc.Limits(tau_max=0.05, omega_max=1.0)
    N, dt = 15, 0.05
    F = robot3.discrete(dt, "rk4", MPCOptions().substeps)
    x0 = np.array([0, 0, 0, 1.0, 0, 0.0])
    corners = np.array(np.meshgrid(*[[-lim.tau_max, lim.tau_max]] * robot3.nu)).reshape(robot3.nu, -1).T
    reach = [np.abs(np.asarray(robot3.wheel_speeds(F(x0, u))).ravel()).max() for u in corners]
    assert min(reach) > 20 * lim.omega_max
    solver = NLPSolver(robot3, N, dt, MPCWeights(), lim, MPCOptions(nlp=NLPOptions(max_iter=100)), Backend.IPOPT)
    xref = np.zeros((N + 1, 6))
    uref = np.zeros((N, robot3.nu))
    sol = solver.solve(x0, np.tile(x0, (N + 1, 1)), uref.copy(), xref, uref)
    assert not sol.ok
    m = re.search(r"; violated: (.+?) by ([0-9.eE+-]+)", sol.message)
    assert sol.message.startswith("ipopt: ") and m, sol.message
    # The constraints and torque bounds, evaluated here from the returned plan.
    amounts = {"initial state": np.abs(sol.x[0] - x0).max()}
    for k in range(N):
        amounts[f"dynamics (interval {k})"] = np.abs(sol.x[k + 1] - np.asarray(F(sol.x[k], sol.u[k])).ravel()).max()
        amounts[f"torque (interval {k}) bounds"] = max(np.abs(sol.u[k]).max() - lim.tau_max, 0.0)
    for k in range(1, N + 1):
        amounts[f"wheel speed (node {k})"] = max(np.abs(np.asarray(robot3.wheel_speeds(sol.x[k])).ravel()).max() - lim.omega_max, 0.0)
    worst = max(amounts, key=amounts.get)
    assert m.group(1) == worst
    assert float(m.group(2)) == pytest.approx(amounts[worst], rel=2e-3)
