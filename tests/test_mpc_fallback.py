"""NMPC fallback chain (issue 13, finding 2) and bounded solves / refused inputs (finding 3)."""

from __future__ import annotations

import math
import os
import re
import signal

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.mpc import MPCOptions
from omnictrl.ocp import Deadline

REF = oc.Lemniscate(amplitude=1.0, period=20.0)
# OSQP stopped after one iteration; where the RTI backend has a Riccati shortcut that would
# skip OSQP, it is switched off so that the QP really fails, and OSQP is chosen over the
# default interior point (which has no time limit and takes no OSQP setting: its iteration cap
# bounds it, tests/test_mpc_ipqp.py).
_NO_SHORTCUT = {"rti_riccati": False, "rti_qp": "osqp"}


def _plant(robot):
    return oc.OmniRobot(robot.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))


def _fail_after_first(ctrl, monkeypatch, message="injected: QP failed"):
    """Make every solve after the first one fail (a permanently failing QP)."""
    real = ctrl._solver.solve
    calls = {"n": 0}

    def solve(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 1:
            return real(*a, **kw)
        return a[1], a[2], False, message, 0

    monkeypatch.setattr(ctrl._solver, "solve", solve)


@pytest.mark.parametrize("how", ["osqp_max_iter=1", "injected"])
def test_permanently_failing_qp_does_no_worse_than_feed_forward(robot3, monkeypatch, how):
    """Before: the shifted plan was reused forever (399 fallbacks, RMSE 3.33 m, max 7.55 m)
    against 0.437 m for feed-forward alone. Now the plan is used for its remaining horizon,
    then the clipped feed-forward torque."""
    plant = _plant(robot3)
    ff = oc.closed_loop(plant, oc.FeedForward(robot3, dt=0.05), REF, 20.0).summary()["position RMSE [m]"]
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, backend="rti", options=MPCOptions(osqp_max_iter=1, **_NO_SHORTCUT))
    if how == "injected":
        _fail_after_first(ctrl, monkeypatch)
    res = oc.closed_loop(plant, ctrl, REF, 20.0)
    s = res.summary()
    assert s["position RMSE [m]"] <= 1.5 * ff
    if how == "injected" or _NO_SHORTCUT:
        assert s["fallbacks"] >= 390 and s["fallbacks"] == ctrl.n_fallbacks
        assert s["fallback: shifted plan [samples]"] <= 19  # never beyond the plan's horizon
        assert s["safe-torque samples"] == s["fallbacks"] - s["fallback: shifted plan [samples]"]
    if how == "injected":
        assert res.status[:21] == ["ok"] + ["fallback"] * 19 + ["safe"]
        assert s["fallback reasons"] == {"injected: QP failed": 399}
        assert res.fallback_reasons == s["fallback reasons"]
        assert res.fallback_counts == {"fallback": 19, "safe": 380, "stop": 0, "fault": 0} and res.fallbacks == 399
        assert s["first fallback"]["t [s]"] == pytest.approx(0.05)
        assert s["longest time without a good solve [s]"] == pytest.approx(19.95)


def test_backend_exceptions_of_any_type_are_counted_fallbacks(robot3, monkeypatch):
    """Before: only RuntimeError was caught; an injected ValueError crashed the loop."""
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05)
    real = ctrl._solver.solve
    calls = {"n": 0}

    def flaky(*a, **kw):
        calls["n"] += 1
        if 20 <= calls["n"] < 25:
            raise ValueError("injected value error\nsecond line")
        if calls["n"] == 30:
            raise ZeroDivisionError("injected division")
        return real(*a, **kw)

    monkeypatch.setattr(ctrl._solver, "solve", flaky)
    res = oc.closed_loop(robot3, ctrl, REF, 4.0)
    s = res.summary()
    assert res.status[19:24] == ["fallback"] * 5 and res.status[29] == "fallback"
    assert s["fallbacks"] == 6 == ctrl.n_fallbacks and res.status.count("ok") == len(res.status) - 6
    assert s["fallback reasons"] == {
        "backend raised ValueError: injected value error second line": 5,
        "backend raised ZeroDivisionError: injected division": 1,
    }
    assert res.messages[19].startswith("backend raised ValueError") and res.messages[0] == ""
    assert res.position_error.max() < 1e-3  # the shifted plan carries the robot through
    # A step on its own says the same.
    monkeypatch.setattr(ctrl._solver, "solve", lambda *a, **kw: 1 / 0)
    step = ctrl.step(REF.state(4.0), 4.0)
    assert step.status == "fallback" and "ZeroDivisionError" in step.message


def test_shifted_plan_is_bounded_by_fallback_samples(robot3, monkeypatch):
    for n, expect in ((3, ["ok"] + ["fallback"] * 3 + ["safe"] * 4), (0, ["ok"] + ["safe"] * 7), (50, ["ok"] + ["fallback"] * 7)):
        ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, options=MPCOptions(fallback_samples=n))
        _fail_after_first(ctrl, monkeypatch)
        res = oc.closed_loop(robot3, ctrl, REF, 0.4)
        assert res.status == expect, n
    # With the default (the remaining horizon, 9 samples for N = 10) feed-forward follows.
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05)
    _fail_after_first(ctrl, monkeypatch)
    assert oc.closed_loop(robot3, ctrl, REF, 1.0).status == ["ok"] + ["fallback"] * 9 + ["safe"] * 10


def test_a_good_solve_after_fallbacks_resumes_tracking(robot3, monkeypatch):
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, options=MPCOptions(safe_stop_after=0.3))
    real = ctrl._solver.solve
    calls = {"n": 0}

    def gap(*a, **kw):
        calls["n"] += 1
        return (a[1], a[2], False, "injected", 0) if 5 <= calls["n"] < 25 else real(*a, **kw)

    monkeypatch.setattr(ctrl._solver, "solve", gap)
    res = oc.closed_loop(robot3, ctrl, REF, 3.0)
    st = res.status
    # The last good solve is at 0.15 s; 0.3 s later (sample 9) the stop begins.
    assert st[:4] == ["ok"] * 4 and st[4:9] == ["fallback"] * 5 and st[9:24] == ["stop"] * 15
    assert st[24:] == ["ok"] * (len(st) - 24)
    assert res.summary()["safe-stop samples"] == 15


def test_safe_stop_brakes_to_rest_within_the_limits(robot3, monkeypatch):
    """After ``safe_stop_after`` seconds without a good solve the robot, moving at ~0.45 m/s
    on the lemniscate, brakes to rest; a heavier plant than the model does not make it
    overshoot; torques and wheel speeds stay within the limits."""
    plant = _plant(robot3)
    lim = robot3.params.limits
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, options=MPCOptions(safe_stop_after=0.5))
    _fail_after_first(ctrl, monkeypatch)
    res = oc.closed_loop(plant, ctrl, REF, 4.0, disturbances=oc.Disturbances(saturate=False))
    st = res.status
    assert st[:10] == ["ok"] + ["fallback"] * 9 and set(st[10:]) == {"stop"}
    x = res.trajectory.x
    assert np.hypot(x[0, 3], x[0, 4]) > 0.4
    assert np.abs(x[-1, 3:]).max() < 1e-4  # at rest
    assert np.abs(res.commanded).max() <= lim.tau_max * (1 + 1e-9)
    assert np.abs(res.fine.omega).max() <= lim.omega_max
    # It decelerates without reversing: the speed never grows during the stop.
    speed = np.hypot(x[10:, 3], x[10:, 4])
    assert np.all(np.diff(speed) <= 1e-9)
    s = res.summary()
    assert s["safe-stop samples"] == len(st) - 10 and s["fallbacks"] == len(st) - 1


def test_safe_stop_without_any_good_solve(robot3, monkeypatch):
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, options=MPCOptions(safe_stop_after=0.0))
    monkeypatch.setattr(ctrl._solver, "solve", lambda *a, **kw: (a[1], a[2], False, "injected", 0))
    res = oc.closed_loop(robot3, ctrl, REF, 2.0)
    assert set(res.status) == {"stop"}
    assert np.abs(res.trajectory.x[-1, 3:]).max() < 1e-4


# --- finding 3: bounded solves and refused inputs ---------------------------------------


@pytest.mark.parametrize("backend", ["rti", "fatrop", "ipopt", "sqpmethod"])
@pytest.mark.parametrize(
    "x, field",
    [
        ([0, 0, 0, 1e6, 0, 0], r"x\[Xdot, Ydot, phidot\].*wheel speeds within 250 rad/s"),  # FATROP never returned
        ([0, 0, 0, 1e200, 0, 0], r"x\[Xdot, Ydot, phidot\]"),
        ([0, 0, 0, 0, 0, 1e4], r"x\[Xdot, Ydot, phidot\]"),
        ([0, 0, 1e300, 0, 0, 0], r"x\[phi\].*MPCOptions\.valid_heading"),
        ([1e9, 0, 0, 0, 0, 0], r"x\[X, Y\].*MPCOptions\.valid_position"),
    ],
)
def test_far_out_measurements_are_refused_before_solving(robot3, monkeypatch, backend, x, field):
    """Before: ``NMPC(robot, backend="fatrop", ...).step([0,0,0,1e6,0,0], 0)`` never returned."""
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, backend=backend, reference=REF)

    def never(*a, **kw):
        raise AssertionError("the solver must not be called")

    monkeypatch.setattr(ctrl._solver, "solve", never)
    with pytest.raises(oc.ConfigError, match=field):
        ctrl.step(x, 0.0)


def test_validity_bounds_follow_the_limits_and_options(robot3):
    fast = oc.OmniRobot(robot3.params.replace(limits=oc.Limits(tau_max=0.6, omega_max=math.inf)))
    x = [0, 0, 0, 30.0, 0, 0]  # ~650 rad/s at the wheels
    with pytest.raises(oc.ConfigError, match="250 rad/s"):
        oc.NMPC(robot3, horizon=10, reference=REF).step(x, 0.0)
    oc.NMPC(fast, horizon=10, reference=REF).step(x, 0.0)  # within valid_wheel_speed = 1000 rad/s
    with pytest.raises(oc.ConfigError, match=r"MPCOptions\.valid_wheel_speed"):
        oc.NMPC(fast, horizon=10, reference=REF, options=MPCOptions(valid_wheel_speed=500.0)).step(x, 0.0)
    with pytest.raises(oc.ConfigError, match=r"x\[X, Y\]"):
        oc.NMPC(robot3, horizon=10, reference=REF, options=MPCOptions(valid_position=10.0)).step([11, 0, 0, 0, 0, 0], 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["fatrop", "sqpmethod", "ipopt", "rti"])
def test_states_just_inside_the_bounds_return(robot3, backend):
    """Just inside every bound the solvers return (a fallback, since these states cannot be
    brought back within the wheel-speed limit): the bounds are where they need to be."""
    ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend, reference=REF)
    rng = np.random.default_rng(1)
    for k in range(3):
        x = np.zeros(6)
        x[:3] = [0.999e6, -0.999e6, 0.999e6] if k else [0, 0, 0]
        d = rng.normal(size=3)
        w = np.abs(np.asarray(robot3.wheel_speeds(np.r_[x[:3], d])).ravel()).max()
        x[3:] = d * 0.99 * 250.0 / w
        ctrl.reset()
        step = ctrl.step(x, 0.0)
        assert np.all(np.abs(step.u) <= 0.6 + 1e-12)


def test_solver_wall_time_limits_are_applied(robot3):
    """``time_limit`` reaches every solver that has a time limit (IPOPT, OSQP) and the
    deadline callback of sqpmethod; a solve that hits it is a counted fallback."""
    x = REF.state(3.0) + np.array([0.3, -0.2, 0.4, 0.1, 0.0, 0.2])  # the torque limit is active
    tiny = MPCOptions(time_limit=1e-9, **_NO_SHORTCUT)
    expect = {"ipopt": "Maximum_(WallTime|CpuTime)_Exceeded", "sqpmethod": "wall-time limit", "rti": "run time limit"}
    for backend, msg in expect.items():
        ctrl = oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend, reference=REF, options=tiny)
        step = ctrl.step(x, 3.0)
        assert step.status == "safe" and ctrl.n_fallbacks == 1, backend
        assert re.search(msg, step.message), (backend, step.message)
        ok = oc.NMPC(robot3, horizon=20, dt=0.05, backend=backend, reference=REF).step(x, 3.0)
        assert ok.status == "ok", backend


def test_bad_arguments_name_the_field(robot3):
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, reference=REF)
    for t in (math.nan, math.inf, "0"):
        with pytest.raises(oc.ConfigError, match=r"^t = "):
            ctrl.step(REF.state(0.0), t)
    with pytest.raises(oc.ConfigError, match=r"^limits = .*Limits"):
        oc.NMPC(robot3, limits={"tau_max": 0.6, "omega_max": 25.0})
    with pytest.raises(oc.ConfigError, match=r"^options = "):
        oc.NMPC(robot3, options={"osqp_max_iter": 1})
    with pytest.raises(oc.ConfigError, match=r"^weights = "):
        oc.NMPC(robot3, weights=(1, 2))
    for h in (10.0, True, 1, "10"):
        with pytest.raises(oc.ConfigError, match=r"^horizon = "):
            oc.NMPC(robot3, horizon=h)
    for dt in (0, -0.05, math.nan, "0.05", True):
        with pytest.raises(oc.ConfigError, match=r"^dt = "):
            oc.NMPC(robot3, dt=dt)
    bad = dict(
        fallback_samples=-1,
        safe_stop_after=-1.0,
        time_limit=0.0,
        valid_position=math.nan,
        valid_heading=0,
        valid_speed_factor=0.5,
        valid_wheel_speed=-1,
        substeps=True,
        offset_free=2.0,
        time_budget=math.nan,
    )
    for f, v in bad.items():
        with pytest.raises(oc.ConfigError, match=rf"^MPCOptions\.{f} = "):
            MPCOptions(**{f: v})
    for f, v in dict(max_iter=2.0, tol=0.0, time_limit=-1.0, compiled=1, extra=["x"]).items():
        with pytest.raises(oc.ConfigError, match=rf"^NLPOptions\.{f} = "):
            MPCOptions(nlp=oc.NLPOptions(**{f: v}))
    with pytest.raises(oc.ConfigError, match=r"^MPCOptions\.nlp = "):
        MPCOptions(nlp={"tol": 1e-6})


def test_numpy_scalars_are_accepted(robot3):
    ctrl = oc.NMPC(robot3, horizon=np.int64(10), dt=np.float32(0.05), reference=REF, options=MPCOptions(nlp=oc.NLPOptions(max_iter=np.int64(50)), fallback_samples=np.int32(3), safe_stop_after=np.float64(1.0)))
    assert ctrl.horizon == 10 and type(ctrl.horizon) is int and ctrl.dt == 0.05
    assert type(ctrl.options.nlp.max_iter) is int and ctrl.options.fallback_samples == 3
    assert ctrl.step(REF.state(0.0), np.float64(0.0)).status == "ok"


def test_the_renamed_options_still_work_for_one_release(robot3):
    # nlp_tol, nlp_max_iter, compiled_nlp -> nlp=NLPOptions(...); max_solve_time -> time_limit;
    # NMPC.N -> NMPC.horizon: the old names give the same options, with a DeprecationWarning.
    with pytest.warns(DeprecationWarning) as warned:
        old = MPCOptions(nlp_tol=1e-9, nlp_max_iter=7, compiled_nlp=False, max_solve_time=0.5, offset_free=0.1)
    assert [str(w.message).split(" is deprecated")[0] for w in warned] == [
        "omnictrl: MPCOptions(nlp_tol=...)", "omnictrl: MPCOptions(nlp_max_iter=...)",
        "omnictrl: MPCOptions(compiled_nlp=...)", "omnictrl: MPCOptions(max_solve_time=...)",
    ]  # fmt: skip
    assert str(warned[0].message).endswith("use MPCOptions(nlp=NLPOptions(tol=...))") and warned[0].filename == __file__
    new = MPCOptions(nlp=oc.NLPOptions(tol=1e-9, max_iter=7, compiled=False), time_limit=0.5, offset_free=0.1)
    assert old == new
    assert new.nlp_options() == oc.NLPOptions(tol=1e-9, max_iter=7, time_limit=0.5, compiled=False, extra={})
    with pytest.warns(DeprecationWarning, match=r"MPCOptions\.nlp_max_iter is deprecated"):
        assert old.nlp_max_iter == 7
    with pytest.warns(DeprecationWarning, match=r"MPCOptions\.max_solve_time is deprecated"):
        assert old.max_solve_time == 0.5
    with pytest.raises(oc.ConfigError, match=r"^MPCOptions\.max_solve_time = 0.5: must be left out when time_limit is given"), pytest.warns(DeprecationWarning):
        MPCOptions(max_solve_time=0.5, time_limit=0.5)
    with pytest.raises(AttributeError, match="no_such_option"):
        MPCOptions().no_such_option  # noqa: B018
    ctrl = oc.NMPC(robot3, horizon=12, reference=REF)
    with pytest.warns(DeprecationWarning, match=r"NMPC\.N is deprecated .*use NMPC\.horizon"):
        assert ctrl.N == 12 == ctrl.horizon
    # Defaults: unchanged by the rename (the converged backends' tolerance, cap and time limit).
    assert MPCOptions().nlp_options() == oc.NLPOptions(tol=1e-8, max_iter=200, time_limit=1.0, compiled=False, extra={})


def test_ctrl_c_inside_a_converged_solve_stops_the_closed_loop(robot3, monkeypatch):
    # CasADi turns a KeyboardInterrupt raised inside a solve (here: in sqpmethod's iteration
    # callback, at its third call) into a failed solve; the run must stop, not count a fallback
    # and carry on.
    calls = []
    original = Deadline.eval

    def interrupt_on_the_third_call(self, arg):
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return original(self, arg)

    monkeypatch.setattr(Deadline, "eval", interrupt_on_the_third_call)
    ctrl = oc.NMPC(robot3, horizon=10, dt=0.05, backend="sqpmethod", reference=REF)
    with pytest.raises(KeyboardInterrupt):
        oc.closed_loop(robot3, ctrl, REF, 2.0)
    assert len(calls) >= 3 and ctrl.n_fallbacks == 0
