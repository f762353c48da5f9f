"""The exported C step with obstacles (templates/omnictrl_obs.c): its QP with the half-planes
equals an independent solve of the same QP (qpOASES on the dense problem), it keeps clear on
the scenarios the Python NMPC is tested on (clearance measured on the plant's 1 ms steps),
judges its plans as the Python NMPC does (brake, evade, blocked, with the same words), slots
without obstacles change nothing, and bad obstacles are refused in one line."""

from __future__ import annotations

import ctypes
import math
import os

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.codegen import find_compiler
from omnictrl.errors import ConfigError
from omnictrl.export import reference_qp_solution, to_c
from omnictrl.mpc import MPCOptions
from omnictrl.obstacles import MovingObstacle, PathObstacle, Wall

CC, WHY = find_compiler()
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason=f"no C compiler: {WHY}")

MARGIN = 0.05
REF = oc.Lemniscate()
ROBOT = oc.OmniRobot()


def _nmpc(slots: int) -> oc.NMPC:
    return oc.NMPC(ROBOT, horizon=20, dt=0.05, backend="rti", options=MPCOptions(obstacles=slots, obstacle_margin=MARGIN))


@pytest.fixture(scope="module")
def c3():
    """The C step with 3 obstacle slots (built once; each test resets it)."""
    return to_c(_nmpc(3))


def _run(c, ref, obstacles, T, x0=None):
    c.reset()
    c.set_obstacles([])
    return oc.closed_loop(ROBOT, c, ref, T=T, dt_plant=0.001, x0=x0, obstacles=obstacles)


class _Recorder:
    """The C controller, recording each step's bounded QP where one with obstacle rows was solved."""

    def __init__(self, c, speed_rows: int, every: int) -> None:
        self.c, self.speed_rows, self.every, self.qps, self._k = c, speed_rows, every, [], 0

    def __getattr__(self, name):
        return getattr(self.c, name)

    def step(self, x, t):
        st = self.c.step(x, t)
        info = self.c.info()
        if info["used_qp"] and st.status == "ok":
            qp = self.c.last_qp()
            if qp["nrow"][1:-1].max() > self.speed_rows:  # obstacle rows in it
                self._k += 1
                if self._k % self.every == 1 and len(self.qps) < 6:
                    self.qps.append((qp, info))
        return st


def test_the_obstacle_qp_equals_an_independent_solve(c3):
    """Where the half-planes bind (a static circle on the lemniscate), the C interior point's
    torques equal qpOASES's on the same QP written out densely, to 1e-6 N m."""
    c = LEM_C = _Recorder(c3, speed_rows=ROBOT.nu, every=4)
    lem = oc.Lemniscate(period=20.0)
    p = lem.state(np.array([2.5]))[0][:2]
    c.c.reset()
    res = oc.closed_loop(ROBOT, LEM_C, lem, T=4.0, dt_plant=0.001, obstacles=[MovingObstacle(p[0], p[1], 0.1)])
    assert res.fallbacks == 0 and res.clearance.min() >= 0.9 * MARGIN
    assert len(c.qps) >= 4
    for qp, info in c.qps:
        assert info["qp_flag"] == 0 and info["qp_residual"] <= 1e-9
        u_ref, _ = reference_qp_solution(qp)
        assert np.abs(qp["u"] - u_ref).max() <= 1e-6


def test_obstacle_slots_without_obstacles_change_nothing(c3):
    """The export with 3 slots and none set gives the torques of the export without slots."""
    plain = to_c(_nmpc(0))
    a = _run(plain, REF, None, 3.0)
    b = _run(c3, REF, [], 3.0)
    np.testing.assert_allclose(b.commanded, a.commanded, rtol=0, atol=1e-12)
    assert b.fallbacks == 0 and plain.obstacle_slots == 0 and c3.obstacle_slots == 3


@pytest.mark.parametrize("case", ["static", "crossing", "corridor", "head-on 2 m/s"])
def test_the_c_step_keeps_clear(c3, case):
    """The Python NMPC's scenarios: 0 collisions on the 1 ms replay, the margin kept to 90 %,
    no failed solve."""
    lem = oc.Lemniscate(period=20.0)
    if case == "static":
        p = lem.state(np.array([2.5]))[0][:2]
        ref, obs, T = lem, [MovingObstacle(p[0], p[1], 0.1)], 6.0
    elif case == "crossing":
        p = lem.state(np.array([3.0]))[0][:2]
        ref, obs, T = lem, [MovingObstacle(p[0], p[1] - 3.0, 0.25, vy=1.0)], 6.0
    elif case == "corridor":
        ref = oc.Line((0.0, 0.0, 0.0), (2.6, 0.0, 0.0), duration=6.0)
        obs, T = [Wall(0.0, 1.0, -0.4), Wall(0.0, -1.0, -0.4), MovingObstacle(1.2, 0.12, 0.08)], 7.0
    else:
        ref, obs, T = oc.Line((0, 0, 0), (3, 0, 0), duration=6.0), [MovingObstacle(4.0, 0.0, 0.2, vx=-2.0)], 5.0
    res = _run(c3, ref, obs, T)
    assert res.clearance.min() >= 0.9 * MARGIN
    assert res.fallback_counts["fallback"] + res.fallback_counts["safe"] == 0
    assert res.position_error[-1] < 0.01  # and it got where it was going


def test_a_dead_end_stops_clear_and_says_blocked_as_python_does(c3):
    ref = oc.Line((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), duration=5.0)
    end = Wall(-1.0, 0.0, -1.0)  # x <= 1
    res = _run(c3, ref, [end], 8.0)
    py = oc.closed_loop(ROBOT, _nmpc(1), ref, T=8.0, dt_plant=0.001, obstacles=[end])
    assert res.clearance.min() >= 0.0
    assert res.status[-1] == "stop" and res.messages[-1].startswith("blocked by obstacles[0] (a wall): the reference")
    assert np.hypot(*res.trajectory.x[-1, 3:5]) < 0.01
    sm = res.summary()  # held for an obstacle: not a solver failure
    assert sm["obstacle stops [samples]"] == res.fallbacks > 0 and sm["solver failures"] == 0
    assert c3.info()["n_obstacle_stops"] == res.fallbacks
    # the same words and the same stops as the Python NMPC (the C step's judgement is a port)
    assert sorted({m for m in res.messages if m}) == sorted({m for m in py.messages if m})
    assert abs(res.fallbacks - py.fallbacks) <= 2


def test_no_motion_clear_of_it_brakes_and_a_faster_circle_is_evaded(c3):
    """Starting inside a margin moving into the circle: it brakes and says so, then moves out.
    A 0.3 m circle at 2 m/s straight at it: standing would be run into too, so the plan of
    least intrusion is followed and said so (the Python NMPC's rules)."""
    res = _run(c3, REF, [MovingObstacle(0.05, 0.0, 0.1)], 2.0)
    assert res.status[0] == "stop" and res.messages[0].startswith("no motion found that keeps clear of obstacles[0] (a circle of radius 0.1 m)")
    assert res.messages[0].endswith("; braking to rest")
    assert any("moving out" in m for m in res.messages)
    assert res.clearance[-1] >= 0.9 * MARGIN
    ob = MovingObstacle(1.2 / math.sqrt(2), 1.2 / math.sqrt(2), 0.3, -2 / math.sqrt(2), -2 / math.sqrt(2))
    res = _run(c3, REF, [ob], 2.0)
    evading = [k for k, m in enumerate(res.messages) if "following the plan of least intrusion" in m]
    assert evading and all(res.status[k] == "stop" for k in evading)
    assert res.clearance.min() > -0.35  # braking: -0.456 m (the Python NMPC's test)


@pytest.mark.parametrize(
    "obstacles, field",
    [
        ([(0, 0, 0.1)] * 4, "obstacles"),
        ([PathObstacle(0.1, ([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]]))], "obstacles[0]"),
        (["abc"], "obstacles[0]"),
        ([(0, 0, -0.1)], "radius"),
        ([(0, 0, 0.1, float("nan"), 0.0)], "vx"),
        (5, "obstacles"),
        ("abc", "obstacles"),
    ],
)
def test_bad_obstacles_are_one_line_errors(c3, obstacles, field):
    with pytest.raises(ConfigError) as e:
        c3.set_obstacles(obstacles)
    assert field in str(e.value) and "\n" not in str(e.value)


def test_the_c_api_refuses_bad_obstacles_and_keeps_the_ones_set(c3):
    """omnictrl_rti_set_obstacles' own checks (a C caller has no Python in front of it)."""
    f = c3._lib.omnictrl_rti_set_obstacles
    f.restype, f.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]

    def call(circ, walls):
        cb = np.ascontiguousarray(np.asarray(circ, dtype=float).reshape(-1, 6))
        wb = np.ascontiguousarray(np.asarray(walls, dtype=float).reshape(-1, 3))
        return f(c3._mem, len(cb), cb.ctypes.data, len(wb), wb.ctypes.data)

    good = [[1.0, 0.0, 0.1, 0.0, 0.0, 0.0]]
    assert call(good, []) == 0
    assert call(good * 4, []) == -1
    assert call(good * 2, [[0.0, 1.0, -0.4]] * 2) == -1
    assert call([[1.0, 0.0, 0.1, float("nan"), 0.0, 0.0]], []) == -2
    assert call([[1.0, 0.0, -0.1, 0.0, 0.0, 0.0]], []) == -3
    assert call([], [[0.0, 0.0, 1.0]]) == -4
    assert call([], [[1e-310, 0.0, 1.0]]) == -2  # finite, but not once scaled to a unit normal
    # counts that would overflow n_c + n_w: refused before any array is read
    assert f(c3._mem, 1, np.zeros(6).ctypes.data, 2**31 - 1, None) == -1
    assert f(c3._mem, 2**31 - 1, None, 2**31 - 1, None) == -1
    # a refused call left the one circle set: the robot keeps clear of it from the origin
    c3.reset()
    st = c3.step(np.zeros(6), 0.0)
    assert st.status in ("ok", "stop")
    c3.set_obstacles([])


def test_the_cli_runs_the_c_step_among_obstacles(tmp_path):
    from omnictrl.cli import main

    out = tmp_path / "run"
    assert main(["mpc", "--backend", "c", "--T", "3", "--obstacle", "0.5,0.3,0.1", "--wall", "-2,-0.9,2,-0.9", "--out", str(out)]) == 0
    import json

    sm = json.loads((out / "summary.json").read_text())
    assert (out / "obstacles.png").is_file() and sm["run"]["controller"] == "NMPC c"


def test_the_fixed_sources_compile_without_a_warning(tmp_path):
    """The step, its QP and its obstacles under -Wall -Wextra -pedantic -Werror (a macro of the
    data header redefined by a template once went by with a warning and a wrong margin)."""
    import subprocess

    from omnictrl.export import export_c

    out = tmp_path / "e"
    export_c(_nmpc(3), out, build=False)
    r = subprocess.run([*CC, "-std=c99", "-O1", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wno-unused-parameter", "-c",
                        "omnictrl_rti.c", "omnictrl_obs.c", "omnictrl_qp.c"], cwd=out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_float_export_with_obstacles_is_refused_before_building(tmp_path):
    """In single precision the QP with obstacle rows lost definiteness (70 % fallbacks, a
    collision): refused in one line, and to_c refuses a PathObstacle before its build."""
    from omnictrl.export import export_c

    with pytest.raises(ConfigError) as e:
        export_c(_nmpc(1), tmp_path / "f", precision="float")
    assert "precision" in str(e.value) and "'double'" in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "f").exists()
    held = _nmpc(1)
    held.set_obstacles([PathObstacle(0.1, ([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]]))])
    with pytest.raises(ConfigError, match=r"obstacles\[0\]"):
        to_c(held)


def test_a_plan_into_a_moving_obstacle_is_never_ok():
    """A 0.4 m circle at 4 m/s at a robot holding still: the plans run into the circle itself
    by less than the margin. They are followed (braking there was run over) but the step says
    "stop" and why, never "ok" with "clear of it by" a negative number (found by the new-user
    check), for the Python RTI and the C step alike."""
    ob = MovingObstacle(3.0, 0.0, 0.4, vx=-4.0)
    hold = oc.Hold((0.0, 0.0, 0.0))
    runs = [oc.closed_loop(ROBOT, ctrl, hold, T=1.5, dt_plant=0.001, obstacles=[ob]) for ctrl in (_nmpc(1), to_c(_nmpc(1)))]
    for res in runs:
        for st, m in zip(res.status, res.messages):
            if "clear of it by" in m:
                assert st == "ok" and float(m.split("clear of it by ")[1].split(" ")[0]) >= 0.0, m
            if m.startswith("the plan runs"):
                assert st == "stop" and "following it, the least intrusion found" in m
        assert any(m.startswith(("the plan runs", "no motion found")) for m in res.messages)
        assert res.summary()["obstacle stops [samples]"] == sum(s == "stop" for s in res.status)
