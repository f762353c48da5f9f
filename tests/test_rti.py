"""The RTI backend: exact QP steps (accuracy floor), bound invariance, first-step cost."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.mpc import MPCOptions

REF = oc.Lemniscate(amplitude=1.0, period=20.0)
SPEED_60 = oc.Limits(tau_max=0.6, omega_max=60.0)  # the lemniscate needs ~11 rad/s: never reached
NO_SPEED = oc.Limits(tau_max=0.6, omega_max=math.inf)


class _Recorder:
    """An NMPC behind the controller protocol that keeps each step's iteration count."""

    def __init__(self, ctrl: oc.NMPC) -> None:
        self.ctrl, self.dt, self.nu, self.iterations = ctrl, ctrl.dt, ctrl.nu, []

    @property
    def reference(self):
        return self.ctrl.reference

    def set_reference(self, reference, T=None):
        self.ctrl.set_reference(reference, T)

    def reset(self):
        self.ctrl.reset()

    def step(self, x, t):
        s = self.ctrl.step(x, t)
        self.iterations.append(s.iterations)
        return s


def _run(model, plant, T, *, limits=None, options=None, x0=None):
    rec = _Recorder(oc.NMPC(model, horizon=20, dt=0.05, backend="rti", limits=limits, options=options))
    res = oc.closed_loop(plant, rec, REF, T, x0=x0, dt_plant=0.005)
    assert res.summary()["solver failures"] == 0
    return res.summary()["position RMSE [m]"], np.array(rec.iterations)


@pytest.mark.parametrize("name", ["robot3", "robot4"])
def test_riccati_step_is_the_exact_qp_solution(request, name):
    """Off the reference, with no bound active, the default step equals OSQP's solution of
    the same QP solved to 1e-10."""
    robot = request.getfixturevalue(name)
    x = REF.state(3.0) + np.array([0.01, -0.01, 0.02, 0.01, 0.0, 0.0])
    a = oc.NMPC(robot, backend="rti", reference=REF).step(x, 3.0)
    tight = MPCOptions(rti_riccati=False, osqp_eps=1e-10, osqp_max_iter=100000, osqp_polishing=False)
    b = oc.NMPC(robot, backend="rti", reference=REF, options=tight).step(x, 3.0)
    assert a.status == b.status == "ok" and a.iterations == 1 and b.iterations > 1
    np.testing.assert_allclose(a.u_pred, b.u_pred, atol=1e-9)
    np.testing.assert_allclose(a.x_pred, b.x_pred, atol=1e-9)


def test_task_b_accuracy_below_ten_micrometres(robot3):
    """Perfect model, start on the reference: the converged controllers track to ~0.7 um;
    one RTI step per sample must not add a QP-tolerance floor (was 0.32 mm at osqp_eps 1e-3)."""
    rmse, _ = _run(robot3, robot3, 4.0)
    assert rmse <= 10e-6


def test_inactive_speed_limit_changes_nothing(robot3):
    """Small unmodelled wheel losses: a 60 rad/s limit that is never reached changes the
    tracking error by at most 2 % (was 1.94 vs 1.62 mm, +20 %)."""
    plant = oc.OmniRobot(robot3.params.scaled(friction=6e-4))
    on, _ = _run(robot3, plant, 5.0, limits=SPEED_60)
    off, _ = _run(robot3, plant, 5.0, limits=NO_SPEED)
    assert on > 1e-4  # the model error is visible, so the comparison means something
    assert abs(on / off - 1.0) <= 0.02


def test_inactive_speed_limit_with_active_torque_bounds(robot3):
    """Starting 0.3 m off, the torque bounds are active for the first samples (OSQP runs
    there); the never-reached speed limit still changes nothing beyond 2 %."""
    x0 = REF.state(0.0) + np.array([0.3, -0.3, 0.5, 0.0, 0.0, 0.0])
    on, it_on = _run(robot3, robot3, 2.0, limits=SPEED_60, x0=x0)
    off, _ = _run(robot3, robot3, 2.0, limits=NO_SPEED, x0=x0)
    assert (it_on > 1).any()  # the constrained (OSQP) path was exercised
    assert abs(on / off - 1.0) <= 0.02


@pytest.mark.parametrize(
    ("offset", "osqp_only"),
    [((0.05, -0.05, 0.1), False), ((0.05, -0.05, 0.1), True), ((0.3, -0.3, 0.5), False)],
    ids=["task-A-start", "task-A-start-osqp-only", "far-start-torque-bounds-active"],
)
def test_first_step_costs_like_the_others(robot3, offset, osqp_only):
    """The first sample's QP is set up like the later ones (linearised about the reference,
    warm-started from the bound-free step): its iteration count is within a small factor of
    the later samples' (from task A's start it took ~600-800 against 15-40)."""
    x0 = REF.state(0.0) + np.array([*offset, 0.0, 0.0, 0.0])
    options = MPCOptions(rti_riccati=False) if osqp_only else None
    _, its = _run(robot3, robot3, 1.5, options=options, x0=x0)
    later = its[1:][its[1:] > 1] if (its[1:] > 1).any() else its[1:]  # the OSQP samples, if any
    assert its[0] <= 5 * max(np.median(later), 5)


@pytest.mark.parametrize("field", ["osqp_polishing", "rti_riccati"])
def test_flags_are_booleans(field):
    with pytest.raises(ConfigError, match=field):
        MPCOptions(**{field: 1})
