"""Inverse torques for 1e5 samples: one mapped call against a per-sample Python loop."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table, timeit

import omnictrl as oc


def main() -> str:
    robot = oc.OmniRobot(oc.RobotParams())
    ref = oc.Lemniscate(amplitude=1.0, period=20.0, spin=0.2)
    N = 100_000
    t = np.linspace(0.0, 20.0, N)
    s = ref.evaluate(t)
    X = np.hstack([s.q, s.qd])
    f = robot.inverse_dynamics

    def loop():
        return np.array([np.asarray(f(X[k], s.qdd[k])).ravel() for k in range(N)])

    mapped = oc.inverse_torques(robot, ref, t)
    np.testing.assert_allclose(loop(), mapped, rtol=1e-13, atol=1e-15)
    t_map = timeit(lambda: oc.inverse_torques(robot, ref, t), repeat=7)
    t_loop = timeit(loop, repeat=3, warmup=0)
    rows = [
        ["oc.inverse_torques (reference + one mapped call)", fmt_time(t_map), f"{t_map / N * 1e9:.0f} ns"],
        ["Python loop over inverse_dynamics", fmt_time(t_loop), f"{t_loop / N * 1e9:.0f} ns"],
        ["ratio loop / mapped", f"{t_loop / t_map:.1f}", ""],
    ]
    out = table([f"{N} samples, lemniscate", "median time", "per sample"], rows)
    return f"Inverse torques ({machine()}); medians, times are noisy.\n\n{out}\n"


if __name__ == "__main__":
    print(main())
