"""Rollouts: input forms, errors, and the Trajectory files."""

from __future__ import annotations

import numpy as np
import pytest

import omnictrl as oc

X0 = np.array([0.0, 0.0, 0.1, 0.2, 0.0, 0.5])


def test_constant_schedule_and_callable_agree(robot3):
    tau = np.array([0.1, -0.05, 0.02])
    a = oc.simulate(robot3, X0, tau, T=1.0, dt=0.01)
    b = oc.simulate(robot3, X0, np.tile(tau, (100, 1)), T=1.0, dt=0.01)
    c = oc.simulate(robot3, X0, lambda t, x: tau, T=1.0, dt=0.01)
    assert a.x.shape == (101, 6) and a.u.shape == (100, 3) and a.omega.shape == (101, 3)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_allclose(a.x, c.x, rtol=0, atol=1e-14)


def test_mapaccum_rollout_equals_stepwise(robot4):
    rng = np.random.default_rng(0)
    U = rng.uniform(-0.3, 0.3, (50, 4))
    traj = oc.simulate(robot4, X0, U, T=0.5, dt=0.01)
    F = robot4.discrete(0.01)
    x = X0.copy()
    for k in range(50):
        x = np.asarray(F(x, U[k])).ravel()
        np.testing.assert_allclose(traj.x[k + 1], x, rtol=0, atol=1e-14)
    np.testing.assert_allclose(traj.omega[-1], np.asarray(robot4.wheel_speeds(x)).ravel(), atol=1e-14)


def test_feedback_sees_the_state(robot3):
    seen = []

    def u(t, x):
        seen.append((t, x[0]))
        return -0.1 * np.ones(3) * x[5]

    traj = oc.simulate(robot3, X0, u, T=0.05, dt=0.01)
    assert [s[0] for s in seen] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04])
    assert [s[1] for s in seen] == pytest.approx(list(traj.x[:-1, 0]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(x0=[0, 0, 0]), "x0 = '3 values'"),
        (dict(x0=[0, 0, np.nan, 0, 0, 0]), "x0 = .*finite"),
        (dict(u=np.zeros(4)), r"u = 'shape \(4,\)'.*\(3,\) or \(100, 3\)"),
        (dict(u=np.full(3, np.inf)), "u = 'non-finite"),
        (dict(T=1.005), "T = 1.005: must be a whole multiple of dt"),
        (dict(dt=0.0), "dt = 0.0"),
        (dict(u=lambda t, x: [1.0]), r"u\(t, x\) = \[1.0\]: must be 3 finite torques"),
    ],
)
def test_bad_inputs(robot3, kwargs, match):
    args = dict(x0=X0, u=np.zeros(3), T=1.0, dt=0.01)
    args.update(kwargs)
    with pytest.raises(oc.ConfigError, match=match):
        oc.simulate(robot3, args["x0"], args["u"], T=args["T"], dt=args["dt"])


def test_blow_up_is_reported(robot3):
    with pytest.raises(oc.SolverFailed, match="non-finite.*smaller dt"):
        oc.simulate(robot3, X0, np.full(3, 1e200), T=1.0, dt=0.5)


def test_trajectory_files_round_trip(robot3, tmp_path):
    traj = oc.simulate(robot3, X0, np.array([0.1, 0.0, -0.1]), T=0.1, dt=0.01, name="t1")
    back = oc.Trajectory.from_npz(traj.to_npz(tmp_path / "t.npz"))
    for f in ("t", "x", "u", "omega"):
        np.testing.assert_array_equal(getattr(back, f), getattr(traj, f))
    assert back.name == "t1"
    path = traj.to_csv(tmp_path / "t.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t[s]", "X[m]", "Y[m]", "phi[rad]"] and header[7] == "tau1[N m]"
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    np.testing.assert_array_equal(data[:, 1:7], traj.x)
    np.testing.assert_array_equal(data[:-1, 7:10], traj.u)
    assert np.isnan(data[-1, 7:10]).all()


def test_trajectory_validates_shapes():
    with pytest.raises(oc.ConfigError, match=r"Trajectory\.x"):
        oc.Trajectory(t=np.arange(3.0), x=np.zeros((2, 6)), u=np.zeros((2, 3)), omega=np.zeros((3, 3)))
    with pytest.raises(oc.ConfigError, match="strictly increasing"):
        oc.Trajectory(t=np.zeros(3), x=np.zeros((3, 6)), u=np.zeros((2, 3)), omega=np.zeros((3, 3)))
