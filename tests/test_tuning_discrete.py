"""The wheel-speed loop as a digital loop: sampled margins, the discrete design, four wheels.

The margins of ``analyse_loop(...).discrete`` come from python-control (``control.c2d`` and
``control.margin``); these tests recompute them independently: the zero-order-hold
discretisation from ``scipy.linalg.expm``, the loop's frequency response at
``z = exp(j w dt)`` with numpy, crossovers by root finding, stability from the roots of the
characteristic polynomial, and the step from the nonlinear closed loop itself.
"""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

import omnictrl as oc
from omnictrl.cli import main
from omnictrl.tuning import analyse_loop, body_step_response, design_pi, linearize
from omnictrl.velocity_loop import PIGains, VelocityLoop

DT = 0.005


@pytest.fixture(scope="module")
def robot():
    return oc.OmniRobot(oc.RobotParams(limits=oc.Limits(omega_max=math.inf)))


@pytest.fixture(scope="module")
def rubbing():
    """Viscous wheel friction makes the plant's A non-zero (a pole off z = 1)."""
    return oc.OmniRobot(oc.RobotParams(friction=0.02, limits=oc.Limits(omega_max=math.inf)))


@pytest.fixture(scope="module")
def gains(robot):
    return design_pi(robot, 20.0, 60.0)


def _zoh(A, B, dt):
    """Exact zero-order-hold discretisation: expm of [[A, B], [0, 0]] dt."""
    n, m = B.shape
    M = expm(np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]]) * dt)
    return M[:n, :n], M[:n, n:]


def _modal_response(robot, gains, v, dt, delay):
    """The sampled loop along mode ``v`` as a numpy function of omega (rad/s)."""
    P = linearize(robot)
    Ad, Bd = _zoh(P.A, P.B, dt)
    b, c = Bd @ v, v @ P.C

    def L(w):
        z = np.exp(1j * np.asarray(w, float) * dt)
        M = z[..., None, None] * np.eye(Ad.shape[0]) - Ad  # (..., 3, 3)
        plant = np.linalg.solve(M, np.broadcast_to(b, M.shape[:-1])[..., None])[..., 0] @ c
        return plant * z**-delay * (gains.kp + gains.ki * dt / (z - 1.0))

    return L


def _margins_by_hand(L, dt):
    """Gain crossover and phase margin, gain margin and its frequency, by root finding."""
    wn = math.pi / dt
    w = np.geomspace(1e-2, wn, 4000)
    Lw = L(w)
    g = np.abs(Lw) - 1.0
    k = np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:]))
    assert k.size == 1, "one gain crossover"
    wc = brentq(lambda x: abs(L(x)) - 1.0, w[k[0]], w[k[0] + 1], xtol=1e-13)
    pm = 180.0 + math.degrees(np.angle(L(wc)))
    # Phase crossovers: Im L = 0 with Re L < 0 (away from omega -> 0, where the double
    # integrator sits at -180 deg), or the Nyquist frequency itself, where L is real.
    im = Lw.imag
    cand = []
    for j in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        x = brentq(lambda x: L(x).imag, w[j], w[j + 1], xtol=1e-13)
        if L(x).real < 0 and x > 1e-3 * wc:
            cand.append((1.0 / abs(L(x)), x))
    Ln = L(wn)
    if Ln.real < 0 and abs(Ln.imag) < 1e-9 * abs(Ln):
        cand.append((1.0 / abs(Ln), wn))
    gm, wpc = min(cand)
    return wc, pm, gm, wpc


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("which, dt", [("robot", DT), ("rubbing", DT), ("robot", 1e-3)])
def test_sampled_margins_match_an_independent_frequency_response(request, gains, which, dt, delay):
    """At 1 ms python-control falls back from its polynomial method to frequency data."""
    rob = request.getfixturevalue(which)
    rep = analyse_loop(rob, gains, dt=dt, delay=delay)
    d = rep.discrete
    assert d.dt == dt and d.delay == delay and d.stable
    for i in range(rep.modes.shape[1]):
        wc, pm, gm, wpc = _margins_by_hand(_modal_response(rob, gains, rep.modes[:, i], dt, delay), dt)
        assert d.crossovers[i] == pytest.approx(wc, rel=1e-7)
        assert d.phase_margins[i] == pytest.approx(pm, abs=1e-5)
        assert d.gain_margins[i] == pytest.approx(gm, rel=1e-6)
        assert d.phase_crossovers[i] == pytest.approx(wpc, rel=1e-6)
    # Sampling costs phase: at the same gains every mode has less margin than designed.
    assert np.all(d.phase_margins < rep.phase_margins) and np.all(np.isfinite(d.gain_margins))
    assert d.Ms > rep.Ms


@pytest.mark.parametrize("delay", [0, 1])
def test_gain_margin_is_where_the_sampled_loop_goes_unstable(robot, gains, delay):
    """At rest the modal loop is lam dt / (z - 1) (kp + ki dt / (z - 1)) z^-delay: the roots of
    (z - 1)^2 z^delay + k lam dt (kp (z - 1) + ki dt) leave the unit circle at k = GM."""
    rep = analyse_loop(robot, gains, dt=DT, delay=delay)
    for lam, gm in zip(rep.mode_gains, rep.discrete.gain_margins):
        den = np.polymul([1.0, -2.0, 1.0], [1.0] + [0.0] * delay)

        def radius(k):
            num = k * lam * DT * np.array([gains.kp, gains.ki * DT - gains.kp])
            return np.abs(np.roots(np.polyadd(den, num))).max()

        assert radius(0.99 * gm) < 1.0 < radius(1.01 * gm)
    scaled = PIGains(kp=1.01 * rep.discrete.gain_margins.min() * gains.kp, ki=1.01 * rep.discrete.gain_margins.min() * gains.ki)
    assert not analyse_loop(robot, scaled, dt=DT, delay=delay).discrete.stable


@pytest.mark.parametrize("delay", [0, 1])
def test_discrete_design_meets_the_phase_margin_of_the_sampled_loop(robot, delay):
    g = design_pi(robot, 20.0, 60.0, discrete=True, dt=DT, delay=delay)
    # The diagonal loop it was designed on, by hand at rest: G11 dt / (z - 1), delayed.
    G11 = (linearize(robot).C @ linearize(robot).B)[0, 0]
    num = G11 * DT * np.array([g.kp, g.ki * DT - g.kp])
    L = ct.tf(num, np.polymul([1.0, -2.0, 1.0], [1.0] + [0.0] * delay), DT)
    _, pm, _, wc = ct.margin(L)
    assert wc == pytest.approx(20.0, rel=1e-6) and pm == pytest.approx(60.0, abs=1e-6)
    # Designing for the sampled loop recovers what sampling (and the delay) took.
    cont = analyse_loop(robot, design_pi(robot, 20.0, 60.0), dt=DT, delay=delay).discrete
    disc = analyse_loop(robot, g, dt=DT, delay=delay).discrete
    assert disc.phase_margins.min() > cont.phase_margins.min() + 3.0
    with pytest.raises(oc.ConfigError, match="bandwidth = 700"):
        design_pi(robot, 700.0, 60.0, discrete=True, dt=DT)
    with pytest.raises(oc.ConfigError, match="phase_margin = 89"):
        design_pi(robot, 20.0, 89.0, discrete=True, dt=DT, delay=1)
    with pytest.raises(oc.ConfigError, match="delay = 1"):
        design_pi(robot, 20.0, 60.0, delay=1)


@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_step_is_the_nonlinear_loop_at_the_samples(robot, gains, delay):
    """The analysis models the loop as VelocityLoop runs it: a small vx step of the nonlinear
    closed loop (RK4 plant, torque held over dt, optionally one sample late) matches the
    sampled linear step at every sample; the continuous step does not."""
    lin = body_step_response(robot, gains, dt=DT, delay=delay)
    v, T = 0.05, 0.5
    ref = oc.ConstantAcceleration([0, 0, 0], [v, 0, 0], [0, 0, 0], duration=T)
    loop = VelocityLoop(robot, gains, dt=DT, pose_gain=None, feedforward=False)
    res = oc.closed_loop(robot, loop, ref, T, x0=np.zeros(6), dt_plant=DT / 5, disturbances=oc.Disturbances(input_delay=bool(delay)))
    assert np.abs(res.trajectory.u).max() < 0.6  # linear range
    nu = np.asarray(robot.mapped("body_twist", res.fine.K + 1)(res.fine.x.T)).T[::5, 0] / v
    k = min(nu.size, lin["y"].size)
    assert np.allclose(lin["t"][:k], res.fine.t[::5][:k])
    err = np.abs(nu[:k] - lin["y"][:k]).max()
    assert err < 1e-9
    cont = body_step_response(robot, gains, T=lin["t"][:k])
    assert np.abs(nu[:k] - cont["y"]).max() > 100 * err


def test_four_wheels_analyse_with_the_three_wheel_structure(robot):
    """Four wheels: three modes with a loop (two equal translations, a rotation) and one
    internal mode that no torque moves; a mode's margins depend only on its gain, so with the
    gains scaled by the ratio of mode gains each mode has the three-wheel robot's margins."""
    four = oc.OmniRobot(oc.RobotParams.four_wheel(limits=oc.Limits(omega_max=math.inf)))
    g4 = design_pi(four, 20.0, 60.0)
    rep4 = analyse_loop(four, g4, dt=DT, delay=1)  # crashed: "time values must be equally spaced"
    assert rep4.modes.shape == (4, 3) and rep4.internal_modes.shape == (4, 1)
    assert np.abs(four.A @ rep4.internal_modes).max() < 1e-12
    assert rep4.mode_names == ("translation", "translation", "rotation")
    for m in (rep4, rep4.discrete):
        assert m.phase_margins[0] == pytest.approx(m.phase_margins[1], abs=1e-6)
        assert m.gain_margins[0] == pytest.approx(m.gain_margins[1], rel=1e-6)
    assert rep4.step["SteadyStateValue"] == pytest.approx(1.0, abs=1e-3)
    assert rep4.discrete.step["SteadyStateValue"] == pytest.approx(1.0, abs=1e-3)
    s = rep4.summary()
    assert s["internal modes (no loop)"] == 1 and len(s["sampled loop"]["phase margins [deg]"]) == 3
    g3 = design_pi(robot, 20.0, 60.0)
    rep3 = analyse_loop(robot, g3, dt=DT, delay=1)
    assert rep3.mode_names == ("translation", "translation", "rotation") and rep3.internal_modes.shape[1] == 0
    for i in (0, 2):  # translation, rotation
        k = rep3.mode_gains[i] / rep4.mode_gains[i]
        r4 = analyse_loop(four, PIGains(kp=k * g3.kp, ki=k * g3.ki), dt=DT, delay=1)
        for a, b in ((r4, rep3), (r4.discrete, rep3.discrete)):
            assert a.phase_margins[i] == pytest.approx(b.phase_margins[i], abs=1e-6)
            assert a.crossovers[i] == pytest.approx(b.crossovers[i], rel=1e-8)
        assert r4.discrete.gain_margins[i] == pytest.approx(rep3.discrete.gain_margins[i], rel=1e-6)


def test_tune_reports_the_sampled_loop(tmp_path, capsys):
    out = tmp_path / "tune"
    assert main(["tune", "--four-wheel", "--dt", "0.005", "--delay", "1", "--discrete", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    d = s["design (coupled plant, per mode)"]["sampled loop"]
    assert d["dt [s]"] == 0.005 and d["delay [samples]"] == 1 and d["closed loop stable"] is True
    assert "sampled loop" in s["requested"]["designed for"]
    gains = json.loads((out / "gains.json").read_text())
    four = oc.OmniRobot(oc.RobotParams.four_wheel())
    ref = design_pi(four, 20.0, 60.0, discrete=True, dt=0.005, delay=1)
    assert gains["kp"] == pytest.approx(ref.kp, rel=1e-12) and gains["ki"] == pytest.approx(ref.ki, rel=1e-12)
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("sampled at 5 ms"))
    assert "delay 1" in line and f"{d['phase margins [deg]'][0]:.1f}" in line
