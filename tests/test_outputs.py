"""Results on disk: atomic files (finding 5), strict JSON (finding 6), limits reported (finding 8)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import omnictrl as oc
from omnictrl import fileio
from omnictrl.cli import main
from omnictrl.errors import ConfigError
from omnictrl.inverse import check_feasibility


def replay_feedforward(*args, **kw):
    from omnictrl.inverse import replay_feedforward

    return replay_feedforward(*args, **kw)


def strict_load(path: Path):
    """``json.loads`` that refuses NaN, Infinity and -Infinity (RFC 8259)."""

    def refuse(const):
        raise ValueError(f"{path}: non-standard JSON constant {const}")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


# ----------------------------------------------------------------------------- CLI runs
RUNS = {
    "cases": ["cases"],
    "inverse_infeasible": ["inverse", "--reference", "lemniscate", "--period", "4"],
    "inverse_unsaturated": ["inverse", "--reference", "lemniscate", "--period", "4", "--no-saturation"],
    "inverse_feasible": ["inverse", "--reference", "lemniscate", "--period", "20", "--dt", "0.05"],
    "mpc_four_wheel_line": ["mpc", "--four-wheel", "--reference", "line", "--duration", "4"],
    "tune_small": ["tune", "--step", "0.05"],
    "tune_negative": ["tune", "--step", "-0.05"],
    "tune_tiny": ["tune", "--step", "1e-300"],
    "tune_large": ["tune", "--step", "2"],
    "compare": ["compare", "--T", "2"],
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every verb above run once in-process, recording each file that was renamed into place."""
    root = tmp_path_factory.mktemp("outputs")
    renamed: list[Path] = []
    moved: list[tuple[Path, Path]] = []  # staged folders that took the place of --out
    real_replace, real_rename, real_exchange = os.replace, os.rename, fileio._exchange

    def spy(src, dst, *a, **kw):
        renamed.append(Path(dst).resolve())
        return real_replace(src, dst, *a, **kw)

    def spy_rename(src, dst, *a, **kw):
        if Path(src).is_dir():
            moved.append((Path(src).resolve(), Path(dst).resolve()))
        return real_rename(src, dst, *a, **kw)

    def spy_exchange(a, b):
        done = real_exchange(a, b)
        if done:
            moved.append((Path(a).resolve(), Path(b).resolve()))
        return done

    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fileio.os, "replace", spy)
        mp.setattr(fileio.os, "rename", spy_rename)
        mp.setattr(fileio, "_exchange", spy_exchange)
        for name, argv in RUNS.items():
            folder = root / name
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                try:
                    rc = main([*argv, "--out", str(folder)])
                except SystemExit as exc:  # an option argparse does not know
                    rc = exc.code
            out[name] = {"rc": rc, "dir": folder, "stdout": buf.getvalue()}
        toml = root / "params" / "robot.toml"
        toml.parent.mkdir()
        with contextlib.redirect_stdout(io.StringIO()):
            out["params"] = {"rc": main(["params", "--four-wheel", "--out", str(toml)]), "dir": toml.parent, "stdout": ""}
    # A file renamed into a staged folder is in place where that folder was moved to.
    final = set()
    for f in renamed:
        for src, dst in moved:
            if f.is_relative_to(src):
                f = dst / f.relative_to(src)
        final.add(f)
    return {"root": root, "runs": out, "renamed": final}


def test_every_run_succeeds(runs):
    for name, r in runs["runs"].items():
        assert r["rc"] == 0, (name, r["stdout"])


def test_every_output_file_was_renamed_into_place(runs):
    """Finding 5: each file any verb wrote went through a temporary file and a rename; none is
    left behind."""
    files = [p for p in runs["root"].rglob("*") if p.is_file()]
    assert len(files) > 30
    leftovers = [p for p in files if p.name.startswith(".")]
    assert not leftovers
    direct = [p for p in files if p.resolve() not in runs["renamed"]]
    assert not direct, f"written in place, not atomically: {direct}"


def test_every_json_is_strict(runs):
    """Finding 6: every JSON a verb wrote parses with a strict parser."""
    found = list(runs["root"].rglob("*.json"))
    assert len(found) >= 12
    for p in found:
        strict_load(p)


def test_tune_step_zero_is_a_config_error(tmp_path, capsys):
    rc = main(["tune", "--step", "0", "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "--step" in err and "Traceback" not in err
    with pytest.raises(ConfigError, match="v = 0"):
        from omnictrl.tuning import nonlinear_step_response

        nonlinear_step_response(oc.OmniRobot(), oc.PIGains(0.2, 2.0), v=0.0)


def test_tune_step_edges_write_finite_or_explained_values(runs):
    for name in ("tune_small", "tune_negative", "tune_tiny", "tune_large"):
        s = strict_load(runs["runs"][name]["dir"] / "summary.json")
        step = s["nonlinear closed loop step (vx)"]
        for key in ("RiseTime", "SettlingTime", "Overshoot"):
            assert step[key] is not None or key in step.get("notes (null values)", {}), (name, key)
        if None in s["design (coupled plant, per mode)"]["gain margins"]:
            assert "gain margins note" in s["design (coupled plant, per mode)"]


def test_write_json_maps_nonfinite_to_null_with_the_reason(tmp_path):
    p = fileio.write_json(tmp_path / "s.json", {"cost": float("nan"), "T": np.float64(np.inf), "ok": [1.0, -np.inf]})
    d = strict_load(p)
    assert d["cost"] is None and d["T"] is None and d["ok"] == [1.0, None]
    assert d[fileio.NONFINITE_KEY] == {"/cost": "NaN", "/T": "Infinity", "/ok/1": "-Infinity"}
    with pytest.raises(TypeError):
        fileio.dumps({"x": object()})


# ----------------------------------------------------------------------------- atomic writes
def _closed_loop_result(T=0.5):
    robot = oc.OmniRobot()
    ref = oc.Lemniscate(amplitude=0.5, period=10.0)
    return oc.closed_loop(robot, oc.FeedForward(robot, dt=0.05), ref, T)


def _writers():
    robot = oc.OmniRobot()
    tr1 = oc.simulate(robot, np.zeros(6), [0.1, 0.0, -0.1], T=0.2, dt=0.01, name="a")
    tr2 = oc.simulate(robot, np.zeros(6), [0.2, 0.1, -0.1], T=0.3, dt=0.01, name="b")
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    f1 = check_feasibility(robot, ref, np.linspace(0, 1, 11))
    f2 = check_feasibility(robot, ref, np.linspace(0, 2, 31))
    cl, cl2 = _closed_loop_result(0.5), _closed_loop_result(1.0)

    def fig(n):
        from matplotlib.figure import Figure

        f = Figure()
        f.add_subplot().plot(range(n))
        return f

    return {
        "Trajectory.to_csv": ("t.csv", lambda p: tr1.to_csv(p), lambda p: tr2.to_csv(p)),
        "Trajectory.to_npz": ("t.npz", lambda p: tr1.to_npz(p), lambda p: tr2.to_npz(p)),
        "RobotParams.to_toml": ("r.toml", lambda p: oc.RobotParams().to_toml(p), lambda p: oc.RobotParams.four_wheel().to_toml(p)),
        "FeasibilityReport.to_csv": ("f.csv", lambda p: f1.to_csv(p), lambda p: f2.to_csv(p)),
        "FeasibilityReport.to_json": ("f.json", lambda p: f1.to_json(p), lambda p: f2.to_json(p)),
        "ClosedLoopResult.to_csv": ("c.csv", lambda p: cl.to_csv(p), lambda p: cl2.to_csv(p)),
        "ClosedLoopResult.to_json": ("c.json", lambda p: cl.to_json(p), lambda p: cl2.to_json(p)),
        "fileio.savefig": ("f.png", lambda p: fileio.savefig(fig(3), p), lambda p: fileio.savefig(fig(30), p)),
    }


@pytest.fixture(scope="module")
def writers():
    return _writers()


@pytest.mark.parametrize(
    "name",
    [
        "Trajectory.to_csv",
        "Trajectory.to_npz",
        "RobotParams.to_toml",
        "FeasibilityReport.to_csv",
        "FeasibilityReport.to_json",
        "ClosedLoopResult.to_csv",
        "ClosedLoopResult.to_json",
        "fileio.savefig",
    ],
)
def test_write_killed_midway_keeps_the_old_file(tmp_path, monkeypatch, writers, name):
    """A write interrupted half-way (as by kill -9) leaves the old file whole under its name,
    and no temporary file; while the new content is being written, the final name still holds
    the old file (no partial file ever appears there)."""
    fname, first, second = writers[name]
    path = tmp_path / fname
    first(path)
    old = path.read_bytes()
    seen = []

    def killed(fd):
        seen.append(path.read_bytes() == old)  # mid-write, the target is still the old file
        os.ftruncate(fd, os.fstat(fd).st_size // 2)  # half of the new content on disk
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(fileio.os, "fsync", killed)
    with pytest.raises(KeyboardInterrupt):
        second(path)
    monkeypatch.undo()
    assert seen == [True], "the write did not go through a temporary file"
    assert path.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == [fname]
    second(path)  # and an uninterrupted write replaces it
    assert path.read_bytes() != old


def test_case_csv_is_never_cut_mid_number(tmp_path, monkeypatch):
    """The finding's own scenario: `omnictrl cases` killed while overwriting case1.csv."""
    assert main(["cases", "--out", str(tmp_path)]) == 0
    old = (tmp_path / "case1.csv").read_bytes()
    calls = {"n": 0}
    real = os.fsync

    def killed(fd):
        calls["n"] += 1
        os.ftruncate(fd, os.fstat(fd).st_size // 3)
        raise KeyboardInterrupt

    monkeypatch.setattr(fileio.os, "fsync", killed)
    assert main(["cases", "--out", str(tmp_path), "--phi0", "0.3"]) == 130  # interrupted, no traceback
    monkeypatch.setattr(fileio.os, "fsync", real)
    assert calls["n"] == 1
    assert (tmp_path / "case1.csv").read_bytes() == old
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ----------------------------------------------------------------------------- limit reports
def test_check_limit_counts_ratio_and_times():
    from omnictrl.limits import check_limit

    t = np.arange(6) * 0.5
    v = np.array([[0.0, 1.0], [0.0, -2.5], [3.0, 0.0], [1.0, 0.0], [-2.0, 0.0], [2.0 * (1 + 1e-12), 0.0]])
    c = check_limit("torque", "N m", t, v, 2.0)
    assert c.violations == 2  # 2.5 and 3.0; the last sample is at the limit up to round-off
    assert c.worst_ratio == pytest.approx(1.5) and c.t_worst == 1.0 and c.wheel_worst == 1 and c.worst_value == 3.0
    assert c.t_first == 0.5 and c.intervals == [(0.5, 1.0)]
    assert c.at_limit == 4
    none = check_limit("wheel speed", "rad/s", t, v, math.inf)
    assert none.violations == 0 and none.worst_ratio is None
    assert json.loads(fileio.dumps(none.to_dict()))["limit"] is None


def test_case2_reports_the_wheel_speed_violation(runs):
    """Finding 8: case 2 spins the wheels to ~108 rad/s against 25 rad/s; the summary (md,
    JSON, CLI line) and the wheels figure say so, with the ratio of the closed form."""
    d = runs["runs"]["cases"]["dir"]
    robot = oc.OmniRobot()
    case = oc.paper_case(2, robot)
    x_end = case.closed_form(robot, np.array([case.T]))[0]
    ratio = float(np.abs(np.asarray(robot.wheel_speeds(x_end))).max()) / robot.params.limits.omega_max
    assert ratio == pytest.approx(4.31, abs=0.01)
    s = strict_load(d / "summary.json")
    c1, c2, c3 = (c["limits"] for c in s["cases"])
    assert c1["ok"] and c3["ok"] and not c2["ok"]
    w = c2["wheel speed"]
    assert w["worst ratio |value|/limit"] == pytest.approx(ratio, rel=1e-6)
    assert w["t worst [s]"] == pytest.approx(10.0)
    assert 2.0 < w["t first violation [s]"] < 2.5  # 25 rad/s reached at 10 s / 4.31
    assert w["violations [samples]"] == pytest.approx(10001 * (1 - 1 / ratio), abs=3)
    md = (d / "summary.md").read_text().split("## ")
    assert "LIMITS VIOLATED: wheel speed over 25 rad/s" in md[2] and "worst 4.31x" in md[2]
    assert "limits ok" in md[1] and "limits ok" in md[3]
    line = [ln for ln in runs["runs"]["cases"]["stdout"].splitlines() if ln.startswith("case 2")][0]
    assert "LIMITS VIOLATED" in line and "4.31x" in line


def test_wheels_figure_shades_and_annotates_violations():
    robot = oc.OmniRobot()
    case = oc.paper_case(2, robot)
    tr = case.simulate(robot, dt=0.01)
    from omnictrl.plotting import plot_wheels

    fig, (ax_t, ax_w) = plot_wheels(tr, robot.params.limits)
    assert "OVER THE LIMIT" in ax_w.get_title() and "4.31x" in ax_w.get_title()
    assert not ax_t.get_title()
    assert any(abs(ln.get_ydata()[0]) == 25.0 for ln in ax_w.get_lines() if len(ln.get_ydata()) == 2)  # limit lines
    assert len(ax_w.patches) >= 1  # the shaded violation


def test_inverse_replay_saturates_by_default(robot3):
    """Finding 8: an infeasible reference replayed with saturated torques deviates visibly;
    unsaturated (on request) it tracks, and the torque violation is counted."""
    ref = oc.Lemniscate(amplitude=1.0, period=4.0)
    sat = replay_feedforward(robot3, ref, 4.0, 1e-3)
    raw = replay_feedforward(robot3, ref, 4.0, 1e-3, saturate=False)
    tmax = robot3.params.limits.tau_max
    peak = np.abs(raw.requested).max()
    assert peak / tmax == pytest.approx(3.07, abs=0.01)
    assert sat.saturated and np.abs(sat.trajectory.u).max() <= tmax
    assert sat.position_deviation.max() > 1.0  # m: the robot cannot follow it
    assert raw.position_deviation.max() < 1e-5
    assert sat.limits_report.checks["requested torque"].worst_ratio == pytest.approx(peak / tmax)
    assert not sat.limits_report.torque.violated
    assert raw.limits_report.torque.violations > 0 and raw.limits_report.torque.worst_ratio == pytest.approx(peak / tmax)
    assert "UNSATURATED" in raw.label and "UNSATURATED" in raw.summary_line()


def test_inverse_cli_replay_is_labelled(runs):
    for name, saturated in (("inverse_infeasible", True), ("inverse_unsaturated", False)):
        r = runs["runs"][name]
        s = strict_load(r["dir"] / "summary.json")["replay (open loop, RK4, 1 ms, midpoint-held torques)"]
        assert s["saturated"] is saturated
        assert ("UNSATURATED" in s["saturation"]) is (not saturated)
        if saturated:
            assert s["max position deviation [m]"] > 1.0
            assert s["limits"]["requested torque"]["violations [samples]"] > 0
            assert "saturated at 0.6 N m" in r["stdout"]
        else:
            assert s["max position deviation [m]"] < 1e-5
            assert s["limits"]["torque"]["worst ratio |value|/limit"] == pytest.approx(3.07, abs=0.01)
            assert "torque over 0.6 N m" in r["stdout"]
    ok = strict_load(runs["runs"]["inverse_feasible"]["dir"] / "summary.json")
    assert ok["limits"]["ok"] and ok["replay (open loop, RK4, 1 ms, midpoint-held torques)"]["max position deviation [m]"] < 2e-7


def test_replay_figure_shows_the_deviation(robot3):
    from omnictrl.plotting import plot_replay

    ref = oc.Lemniscate(amplitude=1.0, period=4.0)
    fig, axes = plot_replay(replay_feedforward(robot3, ref, 4.0, 1e-3))
    ax_d = axes[3]
    assert "deviation" in ax_d.get_ylabel()
    assert max(np.max(ln.get_ydata()) for ln in ax_d.get_lines()) > 1.0
    assert "SATURATED" in fig.get_suptitle() and "SATURATED" in axes[4].get_title()


def test_mpc_four_wheel_line_counts_wheel_speed_violations(runs):
    """Finding 8: the one-line summary, the JSON and the figure of `omnictrl mpc` on a
    four-wheel line that reaches the wheel-speed limit."""
    r = runs["runs"]["mpc_four_wheel_line"]
    s = strict_load(r["dir"] / "summary.json")
    n = s["wheel-speed limit violations [fine samples]"]
    assert n > 0
    assert s["limits"]["wheel speed"]["violations [samples]"] == n
    assert s["limits"]["wheel speed"]["worst ratio |value|/limit"] > 1.0
    line = [ln for ln in r["stdout"].splitlines() if ln.startswith("position RMSE")][0]
    assert "LIMITS VIOLATED" in line and f"wheel speed over 25 rad/s in {n} of" in line


def test_closed_loop_figure_has_a_wheel_speed_panel():
    from omnictrl.plotting import plot_closed_loop

    robot = oc.OmniRobot(oc.RobotParams.four_wheel())
    ref = oc.Line([0, 0, 0], [2, 1, 1.57], 2.0)
    res = oc.closed_loop(robot, oc.FeedForward(robot, dt=0.05), ref, 2.0)
    assert res.limits_report.speed.violated
    fig, axes = plot_closed_loop(res, robot.params)
    ax_w = [ax for ax in axes if ax.get_ylabel() == "wheel speed [rad/s]"]
    assert len(ax_w) == 1
    assert "OVER THE LIMIT" in ax_w[0].get_title() and ax_w[0].patches
    assert "LIMITS VIOLATED" in fig.get_suptitle()


def test_compare_and_tune_report_limits(runs):
    c = strict_load(runs["runs"]["compare"]["dir"] / "compare.json")
    for row in c["rows"]:
        assert "wheel-speed violations [fine samples]" in row and row["limits"].startswith(("limits ok", "LIMITS VIOLATED"))
    assert "limits" in (runs["runs"]["compare"]["dir"] / "compare.csv").read_text().splitlines()[0]
    big = strict_load(runs["runs"]["tune_large"]["dir"] / "summary.json")["nonlinear closed loop step (vx)"]["limits"]
    assert not big["ok"] and big["torque"]["at the limit [samples]"] > 0
    small = strict_load(runs["runs"]["tune_small"]["dir"] / "summary.json")["nonlinear closed loop step (vx)"]["limits"]
    assert small["ok"] and small["torque"]["at the limit [samples]"] == 0


def test_limit_report_of_a_trajectory_uses_the_fine_speeds(robot3):
    from omnictrl.limits import limit_report

    tr = oc.simulate(robot3, np.zeros(6), [0.5, 0.5, 0.5], T=4.0, dt=0.01)
    coarse = oc.Trajectory(t=tr.t[::100], x=tr.x[::100], u=tr.u[::100], omega=tr.omega[::100])
    rep = limit_report(coarse, robot3.params.limits, fine=tr)
    assert rep.speed.samples == tr.t.size and rep.torque.samples == coarse.K


def test_temporary_files_of_killed_writers_are_removed_on_the_next_write(tmp_path):
    """``kill -9`` cannot be caught, so a killed writer leaves its temporary file; the next
    write of the same file removes it (its process is gone), never a live writer's."""
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True)
    orphan = tmp_path / f".case1.csv.{int(dead.stdout)}.abc123.csv"
    orphan.write_text("0.1234,0.5")
    live = tmp_path / f".case1.csv.{os.getppid()}.def456.csv"
    live.write_text("being written")
    fileio.write_text(tmp_path / "case1.csv", "t\n0\n")
    assert not orphan.exists() and live.exists()
    assert (tmp_path / "case1.csv").read_text() == "t\n0\n"
