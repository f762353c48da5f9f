"""The command line, end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from omnictrl.cli import main


def test_cases_command_writes_everything(tmp_path, capsys):
    assert main(["cases", "--out", str(tmp_path), "--phi0", "0.5"]) == 0
    for k in (1, 2, 3):
        assert (tmp_path / f"case{k}.png").stat().st_size > 10_000
        assert (tmp_path / f"case{k}_wheels.png").stat().st_size > 10_000
        data = np.genfromtxt(tmp_path / f"case{k}.csv", delimiter=",", skip_header=1)
        assert data.shape == (10001, 1 + 6 + 3 + 3)
    assert (tmp_path / "case3_xy_time.png").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [c["case"] for c in summary["cases"]] == [1, 2, 3]
    for c in summary["cases"]:
        assert max(c["invariants"].values()) < 1e-12
        assert c["max |x - closed form|"] < 1e-9
    assert summary["cases"][2]["x0"][2] == 0.5
    assert "Case 3" in (tmp_path / "summary.md").read_text()
    assert "case 1" in capsys.readouterr().out


def test_params_command_round_trips(tmp_path):
    import omnictrl as oc

    path = tmp_path / "p.toml"
    assert main(["params", "--four-wheel", "--out", str(path)]) == 0
    assert oc.RobotParams.from_toml(path) == oc.RobotParams.four_wheel()
    assert main(["cases", "--params", str(path), "--out", str(tmp_path / "c")]) == 0


def test_errors_are_reported_not_raised(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("m = -1.0\n")
    assert main(["cases", "--params", str(bad), "--out", str(tmp_path)]) == 2
    assert "RobotParams.m = -1.0" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    out = subprocess.run([sys.executable, "-m", "omnictrl", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("omnictrl ")
