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


def test_inverse_command(tmp_path, capsys):
    out = tmp_path / "inv"
    assert main(["inverse", "--reference", "lemniscate", "--period", "20", "--amplitude", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["feasible"] is True and summary["samples"] == 2001
    assert summary["replay (open loop, RK4, 1 ms, midpoint-held torques)"]["max position deviation [m]"] < 2e-7
    data = np.genfromtxt(out / "inverse.csv", delimiter=",", skip_header=1)
    assert data.shape == (2001, 1 + 6 + 3 + 3 + 3)
    for png in ("inverse.png", "replay.png"):
        assert (out / png).stat().st_size > 10_000
    assert "FEASIBLE" in capsys.readouterr().out


def test_inverse_command_other_references(tmp_path, capsys):
    args = [
        ["--reference", "circle", "--radius", "0.5", "--period", "4", "--spin", "1.0"],
        ["--reference", "spline", "--waypoints", "0,0,0;1,1,0.5;2,0,1", "--times", "0,3,6"],
        ["--reference", "case2"],
        ["--reference", "line", "--profile", "trapezoid", "--duration", "1.0", "--goal", "3,0,0"],
    ]
    for i, a in enumerate(args):
        assert main(["inverse", *a, "--out", str(tmp_path / str(i))]) == 0
    s = json.loads((tmp_path / "2" / "summary.json").read_text())
    assert s["feasible"] is False and s["speed violations [s]"]  # the paper's case 2 spins up past 25 rad/s
    s = json.loads((tmp_path / "3" / "summary.json").read_text())
    assert s["feasible"] is False and s["torque violations [s]"]  # 3 m in 1 s is too fast
    assert main(["inverse", "--reference", "spline", "--out", str(tmp_path / "x")]) == 2
    assert "--waypoints" in capsys.readouterr().err


def test_plan_command(tmp_path, capsys):
    out = tmp_path / "plan"
    rc = main(["plan", "--start", "0,0,0", "--goal", "2,1,1.57", "--objective", "time", "--obstacle", "1,0.5,0.2", "--N", "30", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "solved" and 2.0 < s["T [s]"] < 4.0
    assert s["replay max deviation (RK4, <= 1 ms steps)"] < 1e-4
    assert (out / "plan.png").stat().st_size > 10_000
    data = np.genfromtxt(out / "plan.csv", delimiter=",", skip_header=1)
    assert data.shape == (31, 13)
    # Infeasible (the goal lies in an obstacle): exit status 3, the reason on stderr, no plan
    # files (a standing-still placeholder would look like a plan), T null in the summary.
    capsys.readouterr()
    bad = tmp_path / "bad"
    rc = main(["plan", "--goal", "2,1,0", "--obstacle", "2,1,0.3", "--N", "10", "--out", str(bad)])
    assert rc == 3
    assert "infeasible" in capsys.readouterr().err
    assert sorted(p.name for p in bad.iterdir()) == ["summary.json"]
    s = json.loads((bad / "summary.json").read_text())
    assert s["status"] == "infeasible" and s["T [s]"] is None
    # Negative coordinates need no '=' and a weight outside 'mix' is an error, not ignored.
    assert main(["plan", "--start", "-0.5,0,0", "--goal", "0.2,-0.1,0", "--objective", "effort", "--T", "3", "--N", "10", "--out", str(tmp_path / "neg")]) == 0
    assert main(["plan", "--objective", "time", "--weight", "time=1", "--out", str(tmp_path / "w")]) == 2


def test_mpc_command(tmp_path, capsys):
    out = tmp_path / "mpc"
    rc = main(["mpc", "--reference", "circle", "--radius", "0.5", "--period", "10", "--backend", "rti", "--horizon", "10", "--mismatch", "0.2", "--T", "2", "--noise", "0.0005", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["samples"] == 40 and s["solver failures"] == 0 and s["position RMSE [m]"] < 0.01
    assert (out / "closed_loop.png").stat().st_size > 10_000
    assert len((out / "closed_loop.csv").read_text().splitlines()) == 41
    captured = capsys.readouterr()
    assert "position RMSE" in captured.out and "100%" in captured.err


def test_tune_sweep_and_compare_commands(tmp_path, capsys):
    assert main(["tune", "--bandwidth", "20", "--phase-margin", "60", "--out", str(tmp_path / "tune")]) == 0
    s = json.loads((tmp_path / "tune" / "summary.json").read_text())
    assert len(s["design (coupled plant, per mode)"]["phase margins [deg]"]) == 3
    for png in ("bode.png", "step.png"):
        assert (tmp_path / "tune" / png).stat().st_size > 10_000
    assert main(["sweep", "--bandwidth", "10,20", "--phase-margin", "60", "--T", "1", "--workers", "2", "--out", str(tmp_path / "sweep")]) == 0
    lines = (tmp_path / "sweep" / "sweep.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("id,bandwidth")
    assert (tmp_path / "sweep" / "sweep.png").exists()
    assert main(["montecarlo", "--samples", "2", "--T", "1", "--workers", "2", "--out", str(tmp_path / "mc")]) == 0
    assert main(["compare", "--mismatch", "0.2", "--T", "2", "--out", str(tmp_path / "cmp")]) == 0
    table = (tmp_path / "cmp" / "compare.md").read_text()
    assert "velocity loop" in table and "NMPC (RTI)" in table and "feed-forward only" in table
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 10_000
    assert "phase margins" in capsys.readouterr().out


def test_progress_goes_to_the_stderr_of_the_moment(monkeypatch):
    """main() run in-process installs the progress handler once; a later record must reach
    sys.stderr as it is then (a swapped and closed stream was an "I/O operation on closed
    file" logging error in the test suite)."""
    import io
    import logging

    from omnictrl.cli.app import _show_progress

    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    _show_progress()
    first.close()
    now = io.StringIO()
    monkeypatch.setattr(sys, "stderr", now)
    logging.getLogger("omnictrl.progress").info("compiled %s", "x")
    assert now.getvalue() == "omnictrl: compiled x\n"
