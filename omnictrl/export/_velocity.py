"""The sources of an exported VelocityLoop: the wheel speeds as CasADi-generated code and the
gains and settings of the fixed C step (``templates/omnictrl_vel.c``)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ._rti import Sources


def build(ctrl) -> Sources:
    """The generated Functions and data tables of a :class:`omnictrl.VelocityLoop`."""
    robot = ctrl.robot
    xs = ca.SX.sym("x", 6)
    speeds = ca.Function("oc_vel_speeds", [xs], [robot.wheel_speeds(xs)], ["x"], ["omega"])
    pose = ctrl.pose_gain is not None
    k = np.zeros(3) if not pose else np.asarray(ctrl.pose_gain, dtype=float)
    defines = {
        "OC_NU": ctrl.nu, "OC_POSE_LOOP": int(pose), "OC_FEEDFORWARD": int(ctrl.feedforward), "OC_ANTIWINDUP": int(ctrl.antiwindup),
        "OC_DT": float(ctrl.dt), "OC_KP": float(ctrl.gains.kp), "OC_KI": float(ctrl.gains.ki), "OC_TAU_MAX": float(ctrl.limits.tau_max),
        "OC_PI": math.pi,
    }
    p = robot.params
    summary = {
        "kind": "velocity", "nu": ctrl.nu, "dt": ctrl.dt, "kp": ctrl.gains.kp, "ki": ctrl.gains.ki, "tau_max": ctrl.limits.tau_max,
        "pose_gain": k.tolist() if pose else None, "feedforward": ctrl.feedforward, "antiwindup": ctrl.antiwindup,
        "model": {"name": p.name, "m": p.m, "Iz": p.Iz, "J": p.J, "r": p.r, "friction": p.friction},
    }
    return Sources([speeds], defines, {"OC_POSE_GAIN": ("double", k)}, summary)
