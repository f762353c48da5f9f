"""Shared fixtures and an independent reference model.

``constrained_dynamics`` derives the accelerations from scratch with Lagrange-d'Alembert:
generalised coordinates (X, Y, phi, theta_1..n), a constant mass matrix, and the rolling
constraints ``r thetadot_i = (R(phi) a_i)^T qdot`` enforced by multipliers. It shares no
code with omnictrl.model, so agreement checks the model's equations, not only their coding.
"""

from __future__ import annotations

import re
import signal

import numpy as np
import pytest

import omnictrl as oc

# The tests of Ctrl-C need SIGINT delivered: a suite started in the background (`make test &`,
# nohup, a non-interactive shell's `&`) inherits it ignored, and so would every process it
# starts (an ignored signal stays ignored across exec), so those tests would fail for the way
# the suite was started. Python's own handler here; the children then start with the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

#: Tests that keep time with the wall clock (the real-time loop and its link) or that kill,
#: interrupt or signal a run in its middle: `make test` runs them on their own after the rest,
#: which it spreads over the cores (pytest-xdist), so that no other test competes with their
#: deadlines. Marked ``serial``: every test of these files, and every test whose name says so.
SERIAL_FILES = frozenset({"test_realtime.py", "test_realtime_faults.py", "test_realtime_link.py", "test_independent_realtime.py",
                          "test_verb_kills.py"})  # fmt: skip
SERIAL_NAMES = re.compile(r"kill|ctrl_c|interrupt|signal")


#: Files whose module fixtures take long (every verb run, every figure drawn, an export built):
#: a parallel run keeps each on one worker (``--dist loadgroup``) instead of building them twice.
ONE_WORKER_FILES = frozenset({"test_outputs.py", "test_figures.py", "test_export_tamper.py"})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in SERIAL_FILES or SERIAL_NAMES.search(item.name):
            item.add_marker(pytest.mark.serial)
        elif item.path.name in ONE_WORKER_FILES:
            item.add_marker(pytest.mark.xdist_group(item.path.name))


def rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def drot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


#: The documented speed scale of the smoothed Coulomb friction (rad/s), written out here.
COULOMB_EPS = 0.05


def wheel_friction_torque(params: oc.RobotParams, thetadot: np.ndarray) -> np.ndarray:
    """Viscous plus smoothed Coulomb friction torque at each wheel (N m), in numpy."""
    return params.friction * thetadot + params.coulomb * np.tanh(thetadot / COULOMB_EPS)


def constrained_dynamics(params: oc.RobotParams, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """World-frame qddot from the multiplier (KKT) formulation, in numpy (the yaw damping a
    generalised force ``-d phidot`` on ``phi``)."""
    n = params.n_wheels
    A = np.array(
        [[np.cos(w.drive), np.sin(w.drive), w.distance * np.sin(w.drive - w.position)] for w in params.wheels]
    ).T
    phi, qdot = x[2], x[3:]
    thetadot = (rot(phi) @ A).T @ qdot / params.r
    Mf = np.diag([params.m, params.m, params.Iz] + [params.J] * n)
    Q = np.concatenate([[0.0, 0.0, -params.yaw_damping * qdot[2]], tau - wheel_friction_torque(params, thetadot)])
    # Constraint G(q) zdot = 0 with z = (q, theta): -(R A)^T qdot + r thetadot = 0.
    G = np.hstack([-(rot(phi) @ A).T, params.r * np.eye(n)])
    Gdot_zdot = -(drot(phi) @ A).T @ qdot * qdot[2]
    K = np.block([[Mf, -G.T], [G, np.zeros((n, n))]])
    rhs = np.concatenate([Q, -Gdot_zdot])
    sol = np.linalg.solve(K, rhs)
    return sol[:3]


@pytest.fixture(scope="session")
def robot3() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams())


@pytest.fixture(scope="session")
def robot4() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams.four_wheel())


@pytest.fixture(scope="session")
def robot3_friction() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams(friction=2e-3))


@pytest.fixture(scope="session")
def robot3_coulomb() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams(friction=2e-3, coulomb=0.03))


@pytest.fixture(scope="session")
def robot4_coulomb() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams.four_wheel(coulomb=0.05))


@pytest.fixture(scope="session")
def robot3_yaw() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams(friction=2e-3, coulomb=0.03, yaw_damping=0.09))


@pytest.fixture(scope="session")
def robot4_yaw() -> oc.OmniRobot:
    return oc.OmniRobot(oc.RobotParams.four_wheel(yaw_damping=0.1))


def random_states(rng: np.random.Generator, k: int) -> np.ndarray:
    """States with headings over the whole circle and speeds of a few m/s and rad/s."""
    x = np.empty((k, 6))
    x[:, :2] = rng.uniform(-5, 5, (k, 2))
    x[:, 2] = rng.uniform(-np.pi, np.pi, k)
    x[:, 3:5] = rng.uniform(-2, 2, (k, 2))
    x[:, 5] = rng.uniform(-4, 4, k)
    return x


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Compiled code of the test run goes into a cache of its own, not the user's; the workers
    of a parallel run (pytest-xdist) share one, as processes share a user's cache (built once,
    under the cache's lock)."""
    import os

    old = os.environ.get("OMNICTRL_CACHE")
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = tmp_path_factory.getbasetemp().parent / "omnictrl-cache"
        shared.mkdir(mode=0o700, exist_ok=True)
        os.environ["OMNICTRL_CACHE"] = str(shared)
    else:
        os.environ["OMNICTRL_CACHE"] = str(tmp_path_factory.mktemp("omnictrl-cache"))
    yield
    if old is None:
        os.environ.pop("OMNICTRL_CACHE", None)
    else:
        os.environ["OMNICTRL_CACHE"] = old


@pytest.fixture
def mujoco_available():
    """MuJoCo, which the test extra installs: under CI a missing one fails the test (never a
    skip); a local run without the extra skips it."""
    import os

    if os.environ.get("CI"):
        import mujoco

        return mujoco
    return pytest.importorskip("mujoco")


def one_line_error(call, *fields: str, error: type = None) -> str:
    """``call()`` raises ``error`` (default ConfigError) with a one-line message holding every
    one of ``fields``; returns the message."""
    from omnictrl.errors import ConfigError

    with pytest.raises(error or ConfigError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 500, msg
    for f in fields:
        assert f in msg, msg
    return msg
