"""The paper's three open-loop cases against their closed-form solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc


def _mbar(robot):
    p = robot.params
    L = p.wheels[0].distance
    # Closed form of MODEL.md for the paper's layout: Mbar = diag(m + 3J/2r^2, same, Iz + 3JL^2/r^2).
    return p.m + 1.5 * p.J / p.r**2, p.Iz + 3 * p.J * L**2 / p.r**2


def test_case_torques_from_force_analysis(robot3):
    r = robot3.params.r
    L = robot3.params.wheels[0].distance
    np.testing.assert_allclose(oc.paper_case(1, robot3).tau / r, [math.sqrt(3) / 3, 0, -math.sqrt(3) / 3], atol=1e-15)
    np.testing.assert_allclose(oc.paper_case(2, robot3).tau, r * np.ones(3) / (3 * L), rtol=1e-14)
    np.testing.assert_array_equal(oc.paper_case(3, robot3).tau, oc.paper_case(1, robot3).tau)
    np.testing.assert_array_equal(oc.paper_case(3, robot3, phi0=0.3).x0, [1, 1, 0.3, 0, 0, 0])


@pytest.mark.parametrize("phi0", [math.pi / 4, -2.0])
def test_three_cases_closed_form(robot3, phi0):
    mx, mz = _mbar(robot3)
    t = np.arange(10001) * 1e-3
    # Case 1: X = t^2 / (2 mx), Y and phi exactly zero.
    tr = oc.paper_case(1, robot3).simulate(robot3)
    np.testing.assert_allclose(tr.x[:, 0], t**2 / (2 * mx), rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.x[:, 3], t / mx, rtol=0, atol=1e-9)
    assert np.abs(tr.x[:, [1, 2, 4, 5]]).max() < 1e-12
    # Case 2: phi = t^2 / (2 mz), X and Y exactly zero.
    tr = oc.paper_case(2, robot3).simulate(robot3)
    np.testing.assert_allclose(tr.x[:, 2], t**2 / (2 * mz), rtol=1e-12, atol=1e-9)
    assert np.abs(tr.x[:, [0, 1, 3, 4]]).max() < 1e-12
    # Case 3: along the initial heading from (1, 1), phi stays phi0.
    case = oc.paper_case(3, robot3, phi0=phi0)
    tr = case.simulate(robot3)
    s = t**2 / (2 * mx)
    np.testing.assert_allclose(tr.x[:, 0], 1 + s * math.cos(phi0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.x[:, 1], 1 + s * math.sin(phi0), rtol=0, atol=1e-9)
    assert np.abs(tr.x[:, 2] - phi0).max() < 1e-12
    off = -(tr.x[:, 0] - 1) * math.sin(phi0) + (tr.x[:, 1] - 1) * math.cos(phi0)
    assert np.abs(off).max() < 1e-12
    assert np.abs(case.closed_form(robot3, t) - tr.x).max() < 1e-9


def test_four_wheel_cases_closed_form(robot4):
    for k in (1, 2, 3):
        case = oc.paper_case(k, robot4)
        tr = case.simulate(robot4)
        assert np.abs(case.closed_form(robot4, tr.t) - tr.x).max() < 1e-9
        inv = oc.cases.case_invariants(case, tr)
        assert max(inv.values()) < 1e-12


def test_case_one_with_viscous_friction(robot3_friction):
    """First-order speed response: the wheel friction b adds 3 b / (2 r^2) of body damping."""
    robot = robot3_friction
    p = robot.params
    mx, _ = _mbar(robot)
    c = 1.5 * p.friction / p.r**2
    tr = oc.paper_case(1, robot).simulate(robot)
    t = tr.t
    v = (1 / c) * (1 - np.exp(-c * t / mx))
    X = (1 / c) * (t - (mx / c) * (1 - np.exp(-c * t / mx)))
    np.testing.assert_allclose(tr.x[:, 3], v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.x[:, 0], X, rtol=0, atol=1e-9)
    assert np.abs(tr.x[:, [1, 2]]).max() < 1e-12
    with pytest.raises(oc.ConfigError, match="friction"):
        oc.paper_case(1, robot).closed_form(robot, t)


def test_bad_case_number():
    with pytest.raises(oc.ConfigError, match="k = 4: must be 1, 2 or 3"):
        oc.paper_case(4)


def test_case_2s_limit_excess_is_said_to_be_the_papers_result(tmp_path):
    """Issue 21, finding 14: the demo printed "LIMITS VIOLATED 4.31x" for case 2 and exited 0
    without saying that the excess is the paper's open-loop case as published."""
    import json

    from omnictrl.cli import main

    assert main(["cases", "--out", str(tmp_path), "--dt", "0.01"]) == 0
    cases = json.loads((tmp_path / "summary.json").read_text())["cases"]
    assert [("limits note" in c) for c in cases] == [False, True, False]
    assert not cases[1]["limits"]["ok"] and "paper applies constant torques" in cases[1]["limits note"]
    assert "as the paper publishes it" in (tmp_path / "summary.md").read_text()
