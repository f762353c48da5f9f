"""Parameter validation and the TOML round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnictrl as oc


@pytest.mark.parametrize("field", ["m", "Iz", "r"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, "heavy"])
def test_non_positive_or_non_finite_rejected(field, value):
    with pytest.raises(oc.ConfigError, match=rf"RobotParams\.{field} = .*must be"):
        oc.RobotParams(**{field: value})


def test_config_error_is_value_error():
    with pytest.raises(ValueError):
        oc.RobotParams(m=-1)


@pytest.mark.parametrize("field", ["J", "friction", "coulomb", "yaw_damping"])
def test_negative_inertia_and_friction_rejected(field):
    with pytest.raises(oc.ConfigError, match=rf"RobotParams\.{field} = -1"):
        oc.RobotParams(**{field: -1.0})


def test_rank_deficient_layout_rejected():
    # Three wheels all driving along x_m: no sideways force, rank 2.
    wheels = [oc.Wheel(position=b, distance=0.1, drive=0.0) for b in (0.0, 2.0, 4.0)]
    with pytest.raises(oc.ConfigError, match=r"RobotParams\.wheels.*rank 2.*rank\(A\) = 3"):
        oc.RobotParams(wheels=wheels)


def test_too_few_wheels_rejected():
    with pytest.raises(oc.ConfigError, match=r"RobotParams\.wheels = '2 wheels'.*at least 3"):
        oc.RobotParams(wheels=oc.symmetric_layout(3, 0.1)[:2])
    with pytest.raises(oc.ConfigError, match=r"n = 2"):
        oc.symmetric_layout(2, 0.1)


def test_wheel_and_limits_validation():
    with pytest.raises(oc.ConfigError, match=r"Wheel\.distance = 0"):
        oc.Wheel(position=0.0, distance=0.0, drive=1.0)
    with pytest.raises(oc.ConfigError, match=r"Limits\.tau_max = -1"):
        oc.Limits(tau_max=-1.0)
    assert oc.Limits(omega_max=math.inf).omega_max == math.inf
    with pytest.raises(oc.ConfigError, match=r"RobotParams\.limits"):
        oc.RobotParams(limits=(1, 2))
    with pytest.raises(oc.ConfigError, match=r"RobotParams\.wheels\[1\]"):
        oc.RobotParams(wheels=[oc.Wheel(0, 0.1, 1.57), "wheel", oc.Wheel(2, 0.1, 3.6)])


def test_params_are_frozen():
    p = oc.RobotParams()
    with pytest.raises(AttributeError):
        p.m = 3.0  # type: ignore[misc]
    q = p.replace(m=20.0)
    assert q.m == 20.0 and p.m == 11.0


def test_paper_layout_is_default():
    p = oc.RobotParams()
    deg = [math.degrees(w.drive) for w in p.wheels]
    np.testing.assert_allclose(deg, [-30.0, 90.0, 210.0], atol=1e-12)
    np.testing.assert_allclose([math.degrees(w.position) for w in p.wheels], [-120.0, 0.0, 120.0], atol=1e-12)


@pytest.mark.parametrize("preset", ["default", "four_wheel", "custom", "coulomb", "yaw_damping"])
def test_toml_round_trip(tmp_path, preset):
    if preset == "default":
        p = oc.RobotParams()
    elif preset == "four_wheel":
        p = oc.RobotParams.four_wheel(friction=1e-3)
    elif preset == "coulomb":
        p = oc.RobotParams(friction=2.5e-3, coulomb=0.0123456789012345)
    elif preset == "yaw_damping":
        p = oc.RobotParams.four_wheel(friction=1e-3, coulomb=0.02, yaw_damping=0.0876543210987654)
    else:
        p = oc.RobotParams(m=7.25, J=0.0, limits=oc.Limits(tau_max=1.5, omega_max=math.inf), name='odd "name"')
    path = tmp_path / "p.toml"
    p.to_toml(path)
    assert oc.RobotParams.from_toml(path) == p


def test_toml_errors_name_the_problem(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("m = 11.0\nmass = 3\n")
    with pytest.raises(oc.ConfigError, match=r"keys = \['mass'\]"):
        oc.RobotParams.from_toml(path)
    path.write_text("m = -2.0\n")
    with pytest.raises(oc.ConfigError, match=r"RobotParams\.m = -2\.0"):
        oc.RobotParams.from_toml(path)
    path.write_text("m = \n")
    with pytest.raises(oc.ConfigError, match="not valid TOML"):
        oc.RobotParams.from_toml(path)
    with pytest.raises(oc.ConfigError, match="an existing TOML file"):
        oc.RobotParams.from_toml(tmp_path / "missing.toml")


def test_coulomb_field_in_toml_and_older_files_still_read(tmp_path):
    p = oc.RobotParams(friction=1e-3, coulomb=0.031)
    text = p.to_toml(tmp_path / "c.toml")
    assert "coulomb = 0.031" in text
    q = oc.RobotParams.from_toml(tmp_path / "c.toml")
    assert q.coulomb == 0.031 and q == p
    assert p.to_dict()["coulomb"] == 0.031 and oc.RobotParams.from_dict(p.to_dict()) == p
    # A file written before the field existed reads with coulomb = 0 (and nothing else changes).
    old = "\n".join(line for line in oc.RobotParams(friction=1e-3).to_toml().splitlines() if not line.startswith("coulomb"))
    (tmp_path / "old.toml").write_text(old + "\n")
    r = oc.RobotParams.from_toml(tmp_path / "old.toml")
    assert r.coulomb == 0.0 and r == oc.RobotParams(friction=1e-3)
    # but the other keys are still required
    (tmp_path / "nom.toml").write_text("\n".join(line for line in old.splitlines() if not line.startswith("m =")) + "\n")
    with pytest.raises(oc.ConfigError, match=r"missing key\(s\) \['m'\]"):
        oc.RobotParams.from_toml(tmp_path / "nom.toml")
    # repr and scaled carry it
    assert "coulomb=0.031" in repr(p)
    s = p.scaled(mass=1.1)
    assert s.coulomb == 0.031 and "c 0.031" in s.name
    assert p.scaled(coulomb=0.0).coulomb == 0.0 and p.scaled(coulomb=0.2).coulomb == 0.2


def test_yaw_damping_field_in_toml_and_older_files_still_read(tmp_path):
    p = oc.RobotParams(friction=1e-3, coulomb=0.02, yaw_damping=0.085)
    text = p.to_toml(tmp_path / "d.toml")
    assert "yaw_damping = 0.085" in text
    q = oc.RobotParams.from_toml(tmp_path / "d.toml")
    assert q.yaw_damping == 0.085 and q == p
    assert p.to_dict()["yaw_damping"] == 0.085 and oc.RobotParams.from_dict(p.to_dict()) == p
    # A file written before the field existed (nor coulomb) reads with yaw_damping = 0.
    old = "\n".join(line for line in oc.RobotParams(friction=1e-3).to_toml().splitlines() if not line.startswith(("yaw_damping", "coulomb")))
    (tmp_path / "old.toml").write_text(old + "\n")
    r = oc.RobotParams.from_toml(tmp_path / "old.toml")
    assert r.yaw_damping == 0.0 and r == oc.RobotParams(friction=1e-3)
    # repr and scaled carry it
    assert "yaw_damping=0.085" in repr(p)
    s = p.scaled(mass=1.1)
    assert s.yaw_damping == 0.085 and "d 0.085" in s.name and "c 0.02" in s.name
    assert p.scaled(yaw_damping=0.0).yaw_damping == 0.0 and p.scaled(yaw_damping=0.2).yaw_damping == 0.2
    assert "d " not in oc.RobotParams().scaled(mass=1.1).name.split("(")[-1]
