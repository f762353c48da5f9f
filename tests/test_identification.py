"""Identification: logs, excitation design and parameter estimation on the rigid plant."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.identification import Log, excitation, identify, record
from omnictrl.identification.excitation import information
from omnictrl.plants import RigidPlant

TRUTH = oc.RobotParams(friction=0.02)
PRIOR = TRUTH.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)


@pytest.fixture(scope="module")
def multisine():
    return excitation(PRIOR, 4.0, "multisine", dt=0.01, seed=3)


def test_noise_free_logs_recover_the_truth(multisine):
    log = record(RigidPlant(TRUTH), multisine.tau, 0.01)
    assert log.channels == ("wheel_angles", "wheel_speeds", "gyro", "pose")
    ident = identify(PRIOR, log, ("m", "Iz", "J", "friction"), method="multiple-shooting")
    assert ident.converged and ident.status == "converged"
    for nm in ("m", "Iz", "J", "friction"):
        assert ident.values[nm] == pytest.approx(getattr(TRUTH, nm), rel=1e-6), nm
    # The default, prediction-error, starts each window from the smoother's state: within
    # 0.5 % on a noise-free log.
    pem = identify(PRIOR, log, ("m", "Iz", "J", "friction"))
    assert pem.method == "prediction-error" and pem.converged
    # (Not inside its intervals: on a noise-free log that declares sensor noise the smoother's
    # error is its model's lag, not noise; docs/identification.rst.)
    for nm in ("m", "Iz", "J"):
        assert pem.values[nm] == pytest.approx(getattr(TRUTH, nm), rel=5e-3), nm
    assert pem.values["friction"] == pytest.approx(TRUTH.friction, rel=1e-3)
    assert ident.params.m == ident.values["m"] and ident.params.r == TRUTH.r
    assert ident.fit["estimation"][0]["NRMSE %"] < 1e-4
    # A Coulomb friction the plant does not have is found to be zero (at its bound c >= 0,
    # where IPOPT's barrier leaves ~1e-7 N m).
    withc = identify(PRIOR, log, ("m", "Iz", "J", "friction"), coulomb=True, method="multiple-shooting")
    assert withc.converged and withc.estimate[-1] == "coulomb"
    assert 0.0 <= withc.coulomb < 1e-5 * TRUTH.limits.tau_max
    assert withc.at_bound == ["coulomb"] and ident.at_bound == []  # said, in report.md too
    assert "coulomb | 0 | " in withc.report() and "on its lower bound" in withc.report()
    for nm in ("m", "Iz", "J", "friction"):
        assert withc.values[nm] == pytest.approx(getattr(TRUTH, nm), rel=1e-4), nm
    # The simulation-error method reaches the same optimum.
    ident2 = identify(PRIOR, log, ("m", "Iz", "J", "friction"), method="simulation-error")
    for nm in ("m", "Iz", "J", "friction"):
        assert ident2.values[nm] == pytest.approx(getattr(TRUTH, nm), rel=1e-6), nm


def test_excitations_respect_limits_and_area():
    for kind in ("multisine", "prbs"):
        ex = excitation(PRIOR, 6.0, kind, dt=0.01, area=(1.0, 1.0), seed=1)
        assert ex.check["ok"], (kind, ex.check)
        assert np.max(np.abs(ex.tau)) <= PRIOR.limits.tau_max + 1e-12
        assert np.max(np.abs(ex.x[:, :2])) <= 0.5
        # The prediction is the model's own replay of the schedule (independent path: simulate).
        traj = oc.simulate(oc.OmniRobot(PRIOR), np.zeros(6), ex.tau, T=ex.T, dt=0.01)
        np.testing.assert_allclose(traj.x[-1, :3], ex.x[-1, :3], atol=1e-6)
        assert math.isfinite(ex.logdet)


def _coverage_run(seed: int, ex, plant, method="multiple-shooting", noise=None, horizon="auto", folds=3) -> dict:
    log = record(plant, ex.tau, 0.02, noise=noise or {"wheel_angles": 2e-3, "gyro": 2e-3}, seed=seed)
    # J is not estimated here, so the prior holds its true value (a wrong fixed J would bias the rest).
    ident = identify(PRIOR.replace(J=TRUTH.J), log, ("m", "Iz", "friction"), segment=1.0, method=method, horizon=horizon, folds=folds)
    assert ident.converged, ident.message
    return {nm: ident.intervals[nm][0] <= getattr(TRUTH, nm) <= ident.intervals[nm][1] for nm in ("m", "Iz", "friction")}


def test_intervals_cover_the_truth_in_90_to_99_percent_of_seeded_runs():
    ex = excitation(PRIOR, 2.0, "multisine", dt=0.02, seed=7, band=(0.5, 4.0))
    plant = RigidPlant(TRUTH)
    runs = [_coverage_run(seed, ex, plant) for seed in range(100)]
    coverage = {nm: 100.0 * sum(r[nm] for r in runs) / len(runs) for nm in ("m", "Iz", "friction")}
    print(f"95 % interval coverage over 100 seeded runs: {coverage}")
    for nm, c in coverage.items():
        assert 90.0 <= c <= 99.0, (nm, coverage)


def test_prediction_error_intervals_cover_the_truth_in_90_to_99_percent_of_seeded_runs():
    # The same 100 runs with a pose fix (the body channels fitted), 0.5 s windows, each from
    # the smoother's state corrected within its covariance: the intervals hold.
    ex = excitation(PRIOR, 2.0, "multisine", dt=0.02, seed=7, band=(0.5, 4.0))
    plant = RigidPlant(TRUTH)
    noise = {"wheel_angles": 2e-3, "gyro": 2e-3, "pose": 2e-3}
    runs = [_coverage_run(seed, ex, plant, "prediction-error", noise, horizon=0.5, folds=1) for seed in range(100)]
    coverage = {nm: 100.0 * sum(r[nm] for r in runs) / len(runs) for nm in ("m", "Iz", "friction")}
    print(f"prediction-error: 95 % interval coverage over 100 seeded runs: {coverage}")
    for nm, c in coverage.items():
        assert 90.0 <= c <= 99.0, (nm, coverage)


def test_estimated_noise_levels_recover_a_misdeclared_channel(multisine, tmp_path):
    """noise="estimate": a gyro 20x noisier than its log declares is found at its true level
    (the residual RMS, to the sampling error of 400 samples), the correctly declared encoders
    keep their level, and the whitened residual std comes out 1 (under the declared levels the
    gyro's misfit makes it several times 1)."""
    true_gyro = 2e-2
    log = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3, "gyro": true_gyro}, seed=5)
    log.meta["std"]["gyro"] = 1e-3  # misdeclared 20x too low
    est = ("m", "Iz", "J", "friction")
    dec = identify(PRIOR, log, est, segment=1.0, method="multiple-shooting")
    got = identify(PRIOR, log, est, segment=1.0, noise="estimate", method="multiple-shooting")
    assert dec.converged and got.converged and got.noise == "estimate" and dec.noise == "declared"
    assert dec.noise_std[0]["gyro"] == [1e-3] and dec.residual_std > 5.0
    assert got.noise_std[0]["gyro"][0] == pytest.approx(true_gyro, rel=0.1)
    # Never below the declared level (the encoders' fitted residual is a hair below it).
    assert got.noise_std[0]["wheel_angles"] == pytest.approx([1e-3] * 3, rel=0.05)
    assert min(got.noise_std[0]["wheel_angles"]) >= 1e-3
    assert got.residual_std == pytest.approx(1.0, abs=0.1)
    for nm in est:
        lo, hi = got.intervals[nm]
        assert lo < getattr(TRUTH, nm) < hi, nm
    # The same with the default method: its residuals (the initial states corrected) give the
    # gyro's level too.
    pem = identify(PRIOR, log, est, noise="estimate")
    assert pem.noise == "estimate" and pem.solves >= 2
    assert pem.noise_std[0]["gyro"][0] == pytest.approx(true_gyro, rel=0.15)
    for nm in est:
        assert pem.intervals[nm][0] < getattr(TRUTH, nm) < pem.intervals[nm][1], nm
    # Reported where a user reads it: report.md's table and summary.json; an earlier run's
    # files in the folder are gone (a folder never mixes two identifications).
    (tmp_path / "residuals_7_validation.png").write_bytes(b"old")
    got.write(tmp_path, figures=False)
    assert not (tmp_path / "residuals_7_validation.png").exists()
    assert "estimated std (per column)" in (tmp_path / "report.md").read_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    gyro = summary["noise std"][0]["channels"]["gyro"]
    assert summary["noise"] == "estimate" and gyro["declared"] == [1e-3] and gyro["used"][0] == pytest.approx(true_gyro, rel=0.1)
    assert summary["solves"] == got.solves >= 2 and f"{got.solves} solves" in got.message
    # A first solve that does not converge is not re-weighted, and the result says so.
    short = identify(PRIOR, log, est, segment=1.0, noise="estimate", options=oc.NLPOptions(max_iter=1))
    assert not short.converged and short.noise == "declared" and short.solves == 1 and "not estimated" in short.message
    assert short.noise_std == short.noise_declared


def _translation_only(T: float = 3.0, dt: float = 0.01) -> np.ndarray:
    robot = oc.OmniRobot(PRIOR)
    Bp = np.linalg.pinv(robot.B)
    t = np.arange(int(round(T / dt))) * dt
    F = np.stack([0.4 * np.sin(2 * np.pi * 0.7 * t), 0.4 * np.sin(2 * np.pi * 1.1 * t + 1.0), 0 * t])
    return (Bp @ F).T / np.max(np.abs(Bp @ F)) * 0.4


def test_translation_alone_determines_only_m_plus_3J_over_2r2_and_rotation_separates_them(multisine):
    tau = _translation_only()
    assert np.allclose(tau.sum(axis=1), 0.0, atol=1e-12)  # no yaw torque
    trans = record(RigidPlant(TRUTH), tau, 0.01, noise={"wheel_angles": 1e-3}, seed=1, name="translation")
    prior = PRIOR.replace(Iz=TRUTH.Iz, friction=TRUTH.friction)  # only m and J unknown
    # Multiple shooting: its free initial states hold the yaw rate at 0 here. The prediction-error
    # method starts each window from the smoother's yaw rate, whose noise (no gyro in this log)
    # puts m alone into the Coriolis term and makes a spurious separation of m and J at 1 s
    # windows (docs/identification.rst).
    ident = identify(prior, trans, ("m", "J"), method="multiple-shooting")
    assert ident.values["m"] is None and ident.values["J"] is None
    assert ident.intervals["m"] is None
    assert "rotation" in ident.refused["m"]["suggestion"]
    (combo,) = ident.combinations
    r = TRUTH.r
    assert combo["coefficients"]["m"] == 1.0
    assert combo["coefficients"]["J"] == pytest.approx(1.5 / r**2, rel=1e-3)
    assert abs(combo["value"] - (TRUTH.m + 1.5 * TRUTH.J / r**2)) < 4 * combo["std"] < 2e-3 * TRUTH.m
    assert "not identified" in ident.report() and "NOT identified" in ident.to_toml()
    rot = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=2, name="with rotation")
    both = identify(prior, [trans, rot], ("m", "J"), method="multiple-shooting")
    assert both.identifiable == {"m": True, "J": True}
    for nm in ("m", "J"):
        lo, hi = both.intervals[nm]
        assert lo < getattr(TRUTH, nm) < hi
        assert (hi - lo) / getattr(TRUTH, nm) < 0.05


def test_optimal_excitation_gives_smaller_intervals_than_a_multisine():
    est = ("m", "Iz", "J", "friction")
    ms = excitation(PRIOR, 3.0, "multisine", dt=0.02, seed=0)
    opt = excitation(PRIOR, 3.0, "optimal", dt=0.02, seed=0, estimate=est, options=oc.NLPOptions(max_iter=60))
    assert opt.status == "ok", opt.message
    assert opt.check["ok"] and opt.logdet > ms.logdet
    widths = {}
    for name, ex in (("multisine", ms), ("optimal", opt)):
        log = record(RigidPlant(TRUTH), ex.tau, 0.02, noise={"wheel_angles": 1e-3}, seed=5)
        ident = identify(PRIOR, log, est, method="simulation-error")
        widths[name] = np.array([ident.std[nm] / getattr(TRUTH, nm) for nm in est])
    print(f"relative std: multisine {widths['multisine']}, optimal {widths['optimal']}")
    assert np.exp(np.mean(np.log(widths["optimal"]))) < np.exp(np.mean(np.log(widths["multisine"])))


def test_huber_loss_ignores_outliers_that_pull_least_squares(multisine):
    """Eight 0.1 rad spikes (100 noise std) in the wheel angles: the Huber estimate stays at
    the clean log's least-squares estimate; least squares on the spiked log moves away."""
    est = ("m", "Iz", "J", "friction")
    clean = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=11)
    rng = np.random.default_rng(0)
    th = np.array(clean.wheel_angles)
    th[rng.choice(clean.rows, 8, replace=False), rng.integers(0, 3, 8)] += 0.1
    spiked = Log(clean.t, clean.tau, th, meta=clean.meta)
    # One horizon for all three (cross-validation may choose another one on the spiked log,
    # and estimates at two horizons differ by their own noise).
    kw = dict(horizon=1.0, folds=1)
    ref = identify(PRIOR, clean, est, **kw)
    hub = identify(PRIOR, spiked, est, loss="huber", **kw)
    l2 = identify(PRIOR, spiked, est, **kw)
    for nm in est:
        assert abs(hub.values[nm] - ref.values[nm]) < 0.3 * ref.std[nm], nm
    assert max(abs(l2.values[nm] - ref.values[nm]) / ref.std[nm] for nm in est) > 1.0


def test_information_matches_finite_differences(multisine):
    """The design's Fisher information from sensitivities equals one from finite differences
    of the wheel angles simulated with perturbed parameters."""
    est = ("m", "Iz")
    tau = multisine.tau[:150]
    F = information(PRIOR, tau, 0.01, est, sigma=1e-3)

    def angles(params):
        log = record(RigidPlant(params, max_step=0.01), tau, 0.01)
        return np.asarray(log.wheel_angles)[1:]

    S = []
    for nm in est:
        h = 1e-6 * getattr(PRIOR, nm)
        up = angles(PRIOR.replace(**{nm: getattr(PRIOR, nm) + h}))
        dn = angles(PRIOR.replace(**{nm: getattr(PRIOR, nm) - h}))
        S.append(((up - dn) / (2 * h) * getattr(PRIOR, nm)).ravel())
    S = np.array(S).T
    np.testing.assert_allclose(F, S.T @ S / 1e-6, rtol=1e-4)


def test_log_files_round_trip(tmp_path, multisine):
    log = record(RigidPlant(TRUTH), multisine.tau[:50], 0.01, noise={"wheel_angles": 1e-3, "gyro": 2e-3}, seed=4, name="rt on a 2 x 2 m floor")
    log.to_csv(tmp_path / "log.csv")
    back = Log.from_csv(tmp_path / "log.csv")
    np.testing.assert_array_equal(back.t, log.t)
    np.testing.assert_array_equal(back.wheel_angles, log.wheel_angles)
    np.testing.assert_array_equal(back.gyro, log.gyro)
    assert back.std("gyro")[0] == 2e-3 and back.name == "rt on a 2 x 2 m floor"
    log.to_npz(tmp_path / "log.npz")
    z = Log.from_npz(tmp_path / "log.npz")
    np.testing.assert_array_equal(z.tau, log.tau)
    assert z.meta["std"] == log.meta["std"]


def test_from_csv_with_a_robots_own_columns_and_units(tmp_path):
    t = np.arange(5) * 10.0  # ms
    lines = ["stamp_ms,m1,m2,m3,e1,e2,e3,yaw_dps"]
    for k in range(5):
        lines.append(f"{t[k]},{0.1 * k},0.2,0.3,{10 * k},{20 * k},{30 * k},{45.0}")
    (tmp_path / "robot.csv").write_text("\n".join(lines) + "\n")
    cols = {"t": ("stamp_ms", "ms"), "tau1": "m1", "tau2": "m2", "tau3": "m3", "counts1": "e1", "counts2": "e2", "counts3": "e3", "gyro": ("yaw_dps", "deg/s")}
    log = Log.from_csv(tmp_path / "robot.csv", cols, counts_per_rev=4096)
    np.testing.assert_allclose(log.t, t * 1e-3)
    np.testing.assert_allclose(log.wheel_angles[2, 1], (40 + 0.5) * 2 * np.pi / 4096)
    np.testing.assert_allclose(log.gyro, np.pi / 4)
    assert log.std("wheel_angles")[0] == pytest.approx(2 * np.pi / 4096 / np.sqrt(12))


def test_record_with_sensor_models():
    ex = excitation(PRIOR, 1.0, "multisine", dt=0.01)
    sensors = [oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05)]
    log = record(RigidPlant(TRUTH), ex.tau, 0.01, sensors, seed=3)
    assert log.counts is not None and log.counts_per_rev == 2048
    # 10 Hz over 1 s, taken at rows 0, 10, ..., 100; the last arrives 50 ms after the log ends.
    assert np.isfinite(log.pose[:, 0]).sum() == 10 and np.isfinite(log.pose[90, 0])
    assert np.isfinite(log.gyro).all()


def _base_log(**changes):
    t = np.arange(6) * 0.01
    kw = dict(t=t, tau=np.ones((6, 3)) * 0.1, wheel_angles=np.outer(t, [1.0, 2.0, 3.0]))
    kw.update(changes)
    return kw


BAD_LOGS = [
    ("time not increasing", dict(t=np.array([0, 0.01, 0.02, 0.02, 0.04, 0.05])), "column t row 3"),
    ("NaN torque", dict(tau=np.where(np.arange(18).reshape(6, 3) == 7, np.nan, 0.1)), "column tau[1] row 2"),
    ("NaN angle", dict(wheel_angles=np.where(np.arange(18).reshape(6, 3) == 17, np.nan, 0.0)), "column wheel_angles[2] row 5"),
    ("wrong size", dict(wheel_angles=np.zeros((5, 3))), "wheel_angles shape"),
    ("two wheels", dict(tau=np.zeros((6, 2))), "tau shape"),
]


@pytest.mark.parametrize("label, changes, field", BAD_LOGS, ids=[b[0] for b in BAD_LOGS])
def test_bad_logs_name_column_and_row(label, changes, field):
    with pytest.raises(ConfigError) as info:
        kw = _base_log(**changes)
        Log(kw.pop("t"), kw.pop("tau"), kw.pop("wheel_angles"))
    assert field in str(info.value) and "\n" not in str(info.value)


def test_bad_csv_and_no_excitation(tmp_path):
    kw = _base_log()
    Log(kw["t"], kw["tau"], kw["wheel_angles"]).to_csv(tmp_path / "ok.csv")
    text = (tmp_path / "ok.csv").read_text().splitlines()
    bad = text[:3] + [text[3].replace(text[3].split(",")[1], "nan", 1)] + text[4:]
    (tmp_path / "nan.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(ConfigError, match=r"column 'tau1\[N m\]' row 2"):
        Log.from_csv(tmp_path / "nan.csv")
    with pytest.raises(ConfigError, match=r"column 'torque_a' \(tau1\)"):
        Log.from_csv(tmp_path / "ok.csv", {"tau1": "torque_a"})
    with pytest.raises(ConfigError, match="unit"):
        Log.from_csv(tmp_path / "ok.csv", {"t": ("t[s]", "fortnights")})
    idle = Log(kw["t"], np.zeros((6, 3)), np.zeros((6, 3)), meta={"name": "idle"})
    with pytest.raises(ConfigError, match=r"column tau rows 0-4: every torque is 0"):
        identify(PRIOR, idle)
    still = Log(kw["t"], np.ones((6, 3)), np.zeros((6, 3)))
    with pytest.raises(ConfigError, match="column wheel_angles rows 0-5"):
        identify(PRIOR, still)


def test_non_converging_identification_returns_a_status(multisine):
    log = record(RigidPlant(TRUTH), multisine.tau[:100], 0.01, noise={"wheel_angles": 1e-3}, seed=0)
    ident = identify(PRIOR, log, ("m", "Iz"), options=oc.NLPOptions(max_iter=1), method="multiple-shooting")
    assert not ident.converged and ident.status == "max_iter"
    assert "iteration limit (1)" in ident.message and "max_iter" in ident.message
    assert "max_iter" in ident.report()
    # The former keywords, deprecated for one release, give the same fit (and warn).
    with pytest.warns(DeprecationWarning, match=r"^omnictrl: identify\(max_iter=\.\.\.\) is deprecated .*use identify\(options=NLPOptions\(max_iter=\.\.\.\)\)"):
        old = identify(PRIOR, log, ("m", "Iz"), max_iter=1, method="multiple-shooting")
    assert old.values == ident.values and old.message == ident.message
    # prediction-error: max_iter caps each least-squares fit's residual evaluations.
    longer = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=0)
    pem = identify(PRIOR, longer, ("m", "Iz"), options=oc.NLPOptions(max_iter=1), horizon=0.5, folds=1)
    assert not pem.converged and pem.status == "max_iter" and "max_iter" in pem.message, pem.message


def test_validation_fit_and_outputs(tmp_path, multisine):
    est_log = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=8, name="est")
    other = excitation(PRIOR, 2.0, "prbs", dt=0.01, seed=9)
    val_log = record(RigidPlant(TRUTH), other.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=9, name="val")
    ident = identify(PRIOR, est_log, ("m", "Iz", "J", "friction"), validate=val_log, loss="huber", method="multiple-shooting")
    assert ident.converged
    (v,) = ident.fit["validation"]
    assert v["log"] == "val" and v["NRMSE %"] < 1.0
    # The prior (20 % heavy, half the friction) predicts the validation log worse: the report
    # shows what the identification changed.
    (vp,) = ident.fit["validation, prior"]
    assert vp["log"] == "val" and vp["NRMSE %"] > 3 * v["NRMSE %"]
    assert "| val | validation, the prior model |" in ident.report()
    paths = ident.write(tmp_path)
    names = {p.name for p in paths}
    assert {"robot.toml", "report.md", "summary.json", "residuals_0_estimation.png", "residuals_1_validation.png"} <= names
    from omnictrl.identification.plots import plot_residuals

    fig = plot_residuals(ident.predictions[0])  # each multi-column panel says which line is which
    legends = [[tx.get_text() for tx in ax.get_legend().get_texts()] for ax in fig.axes if ax.get_legend() is not None]
    assert legends == [["wheel 1", "wheel 2", "wheel 3"]], legends  # this log: wheel angles (one column: no legend)
    back = oc.RobotParams.from_toml(tmp_path / "robot.toml")
    assert back.m == ident.values["m"]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "converged" and s["values"]["J"] == ident.values["J"]


def test_cli_excite_and_identify(tmp_path, capsys):
    from omnictrl.cli import main

    assert main(["excite", "--T", "3", "--area", "1.5x1.5", "--kind", "multisine", "--out", str(tmp_path / "ex")]) == 0
    sched = np.genfromtxt(tmp_path / "ex" / "schedule.csv", delimiter=",", skip_header=1)
    assert sched.shape == (300, 4) and np.max(np.abs(sched[:, 1:])) <= TRUTH.limits.tau_max
    assert (tmp_path / "ex" / "excitation.png").stat().st_size > 10_000
    log = record(RigidPlant(oc.RobotParams()), sched[:, 1:], 0.01, noise={"wheel_angles": 1e-3}, seed=1)
    log.to_csv(tmp_path / "log.csv")
    out = tmp_path / "id"
    assert main(["identify", str(tmp_path / "log.csv"), "--estimate", "m,Iz", "--validate", str(tmp_path / "log.csv"), "--out", str(out)]) == 0
    assert oc.RobotParams.from_toml(out / "robot.toml").m == pytest.approx(oc.RobotParams().m, rel=0.02)
    assert (out / "report.md").exists() and (out / "summary.json").exists()
    assert "identified" in capsys.readouterr().out


def test_the_identification_model_is_the_robots_model():
    """identification/_model.py takes the dynamics from omnictrl.model.body_twist_rates with the
    parameters as symbols (Mbar solved symbolically); at the robot's own parameters it must give
    OmniRobot.body_dynamics' accelerations (Mbar inverted in numpy) and wheel speeds, for three
    and four wheels, with viscous and with Coulomb friction and with yaw damping (P of 6)."""
    import casadi as ca

    from omnictrl.identification._model import param_vector, twist_rates

    rng = np.random.default_rng(4)
    for params in (oc.RobotParams().scaled(friction=3e-3), oc.RobotParams.four_wheel(), oc.RobotParams(friction=1e-3, coulomb=0.04),
                   oc.RobotParams.four_wheel(friction=1e-3, yaw_damping=0.09)):
        robot = oc.OmniRobot(params)
        for _ in range(5):
            z = np.r_[rng.normal(size=3), rng.normal(scale=0.5 if _ % 2 else 2e-3, size=3)]
            tau = rng.normal(scale=0.2, size=robot.nu)
            nudot, thd = twist_rates(params, ca.DM(z[3:]), ca.DM(tau), ca.DM(param_vector(params)))
            ref = np.asarray(robot.body_dynamics(z, tau)).ravel()[3:]
            np.testing.assert_allclose(np.asarray(nudot).ravel(), ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(np.asarray(thd).ravel(), np.asarray(robot.wheel_speeds_body(z[3:])).ravel(), rtol=1e-12, atol=1e-12)


def test_coulomb_friction_is_recovered_and_written_to_the_params(tmp_path):
    """A rigid plant with Coulomb wheel friction (RobotParams.coulomb, in the plant's own model):
    noise-free, identify(coulomb=True) recovers c, b, m, Iz, J tightly and puts c into
    Identification.params, hence into robot.toml; without coulomb=True the prior's c is held."""
    truth = TRUTH.replace(coulomb=0.03)
    ex = excitation(PRIOR, 4.0, "multisine", dt=0.01, seed=3)
    # The plant integrates with identify's own RK4 step (5 ms): the smoothed Coulomb term is
    # stiff at wheel reversals, and a plant at 1 ms would leave a ~1e-4 discretisation bias.
    log = record(RigidPlant(truth, max_step=5e-3), ex.tau, 0.01)
    ident = identify(PRIOR, log, ("m", "Iz", "J", "friction"), coulomb=True, method="multiple-shooting")
    assert ident.converged, ident.message
    assert ident.estimate[-1] == "coulomb"
    assert ident.values["coulomb"] == pytest.approx(0.03, rel=1e-6)
    assert ident.coulomb == pytest.approx(0.03, rel=1e-6)
    assert ident.params.coulomb == ident.values["coulomb"]
    for nm in ("m", "Iz", "J", "friction"):
        assert ident.values[nm] == pytest.approx(getattr(truth, nm), rel=1e-6), nm
    ident.write(tmp_path, figures=False)
    back = oc.RobotParams.from_toml(tmp_path / "robot.toml")
    assert back.coulomb == ident.params.coulomb and back.m == ident.params.m
    assert "| coulomb | 0 |" in (tmp_path / "report.md").read_text()
    # Not estimated: the prior's Coulomb friction is part of the fixed model (here the truth's),
    # so the other parameters still come out right.
    fixed = identify(PRIOR.replace(coulomb=0.03), log, ("m", "Iz", "J", "friction"), method="multiple-shooting")
    assert fixed.params.coulomb == 0.03 and fixed.coulomb is None
    for nm in ("m", "Iz", "J", "friction"):
        assert fixed.values[nm] == pytest.approx(getattr(truth, nm), rel=1e-6), nm


def test_cli_excite_plays_on_a_plant_and_identify_takes_segment(tmp_path, capsys):
    """``excite --plant rigid`` writes the plant's log (the schedule's torques, the stated noise
    levels); ``identify --segment`` on it recovers the robot (rigid plant = the model)."""
    from omnictrl.cli import EXCITE_LOG_NOISE, main

    ex = tmp_path / "ex"
    assert main(["excite", "--T", "4", "--plant", "rigid", "--seed", "2", "--out", str(ex)]) == 0
    log = Log.from_csv(ex / "log.csv")
    sched = np.genfromtxt(ex / "schedule.csv", delimiter=",", skip_header=1)
    assert log.rows == sched.shape[0] + 1
    np.testing.assert_allclose(log.tau[:-1], sched[:, 1:], rtol=0, atol=1e-12)
    assert log.std("pose")[0] == EXCITE_LOG_NOISE["pose"] and log.std("wheel_speeds")[0] == EXCITE_LOG_NOISE["wheel_speeds"]
    # the log is what RigidPlant does under the schedule, plus that noise
    truth = record(RigidPlant(oc.RobotParams()), sched[:, 1:], 0.01)
    assert np.abs(log.wheel_angles - truth.wheel_angles).max() < 6 * EXCITE_LOG_NOISE["wheel_angles"]
    out = tmp_path / "id"
    assert main(["identify", str(ex / "log.csv"), "--method", "multiple-shooting", "--segment", "1", "--out", str(out)]) == 0
    got = oc.RobotParams.from_toml(out / "robot.toml")
    assert got.m == pytest.approx(oc.RobotParams().m, rel=0.02) and got.Iz == pytest.approx(oc.RobotParams().Iz, rel=0.05)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "multiple-shooting"


def test_demo_identification_section_skips_without_mujoco(tmp_path, capsys, monkeypatch):
    import sys

    from omnictrl.cli import main
    from omnictrl.cli.demo import _demo_identification

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    assert _demo_identification(tmp_path / "identify", main) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("skipped:") and "omnictrl[mujoco]" in out[0]
    assert not (tmp_path / "identify").exists()


def test_yaw_damping_is_recovered_and_written_to_the_params(tmp_path, multisine, capsys):
    """A rigid plant with yaw damping (RobotParams.yaw_damping, a torque -d omega on the body):
    noise-free, identify(estimate=(m, Iz, J, friction, yaw_damping)) recovers d with m, Iz, J, b
    (relative 1e-6), determined by its Fisher information, and writes it into
    Identification.params, robot.toml and the report (with its unit); without it in the
    estimate, the prior's d is held (here the truth's, so the rest is still exact)."""
    from omnictrl.cli import build_parser, main

    truth = TRUTH.replace(yaw_damping=0.08)
    log = record(RigidPlant(truth), multisine.tau, 0.01)
    est = ("m", "Iz", "J", "friction", "yaw_damping")
    ident = identify(PRIOR, log, est, method="multiple-shooting")
    assert ident.converged, ident.message
    assert ident.estimate == est and all(ident.identifiable.values()) and not ident.refused
    for nm in est:
        assert ident.values[nm] == pytest.approx(getattr(truth, nm), rel=1e-6), nm
    assert ident.params.yaw_damping == ident.values["yaw_damping"]
    assert ident.std["yaw_damping"] < 1e-6  # noise-free: a tiny (residual-scaled) spread
    ident.write(tmp_path, figures=False)
    back = oc.RobotParams.from_toml(tmp_path / "robot.toml")
    assert back.yaw_damping == ident.params.yaw_damping and back.friction == ident.params.friction
    report = (tmp_path / "report.md").read_text()
    assert "| yaw_damping | 0 |" in report and "N m s/rad |" in report.split("| yaw_damping |")[1].splitlines()[0]
    assert "# yaw_damping = 0.08 N m s/rad" in (tmp_path / "robot.toml").read_text()
    # Without d in the model the fit is biased (the damping is real): m, Iz, J, b cannot all match.
    plain = identify(PRIOR, log, est[:4], method="multiple-shooting")
    assert max(abs(plain.values[nm] / getattr(truth, nm) - 1) for nm in est[:4]) > 1e-3
    fixed = identify(PRIOR.replace(yaw_damping=0.08), log, est[:4], method="multiple-shooting")
    assert fixed.params.yaw_damping == 0.08
    for nm in est[:4]:
        assert fixed.values[nm] == pytest.approx(getattr(truth, nm), rel=1e-6), nm
    # The CLI's --estimate takes the name (and still refuses unknown ones).
    parser = build_parser()
    args = parser.parse_args(["identify", "log.csv", "--estimate", "m,Iz,J,friction,yaw_damping", "--out", str(tmp_path)])
    assert args.estimate == est
    assert main(["identify", str(tmp_path / "missing.csv"), "--estimate", "m,yaw", "--out", str(tmp_path / "x")]) == 2
    assert "'yaw' is not one of m, Iz, J, friction, yaw_damping, slope_x, slope_y, slope" in capsys.readouterr().err


def test_csv_messages_name_the_missing_torque_column_and_show_plain_numbers(tmp_path):
    kw = _base_log()
    Log(kw["t"], kw["tau"], kw["wheel_angles"], wheel_speeds=kw["wheel_angles"], gyro=kw["t"], pose=np.zeros((6, 3))).to_csv(tmp_path / "ok.csv")
    lines = (tmp_path / "ok.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert len(header) == 14
    drop = header.index("tau2[N m]")
    (tmp_path / "no_tau2.csv").write_text("\n".join(",".join(c for i, c in enumerate(ln.split(",")) if i != drop) for ln in lines) + "\n")
    with pytest.raises(ConfigError) as info:
        Log.from_csv(tmp_path / "no_tau2.csv")
    msg = str(info.value)
    assert "'tau2[N m]' (tau2) not found" in msg and "\n" not in msg
    assert "'phi[rad]'" in msg and "'Y[m]'" in msg  # the header in full (13 columns), last ones too
    assert "columns={'tau2': NAME" in msg  # how to map the user's own name
    # A long header is cut with a count of what was left out.
    wide = [f"extra{i}" for i in range(30)]
    (tmp_path / "wide.csv").write_text(",".join(["t[s]", "tau1[N m]", *wide]) + "\n" + "\n".join(",".join(["0"] * 32) for _ in range(3)) + "\n")
    with pytest.raises(ConfigError, match=r"'extra21', \.\.\. and 8 more\]"):
        Log.from_csv(tmp_path / "wide.csv")
    # Time that does not increase: plain numbers, no numpy repr.
    rows = lines[:4] + [lines[4].replace(lines[4].split(",")[0], "0.01", 1)] + lines[5:]
    (tmp_path / "back.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(ConfigError) as info:
        Log.from_csv(tmp_path / "back.csv")
    assert "previous time stamp 0.02 s" in str(info.value) and "np." not in str(info.value)
    with pytest.raises(ConfigError) as info:
        Log(np.array([0.0, 1.01, 1.01]), np.ones((3, 3)), np.zeros((3, 3)))
    assert "previous time stamp 1.01 s" in str(info.value) and "np." not in str(info.value)


def test_reprs_are_short_and_state_intervals_fit_and_limits(multisine):
    text = repr(multisine)
    assert len(text) < 800 and "array" not in text
    assert f"{multisine.tau.shape[0]} rows x 3 wheels" in text
    assert f"[{np.min(multisine.tau):.4g}, {np.max(multisine.tau):.4g}] N m (limit +-{PRIOR.limits.tau_max:.4g} N m)" in text
    assert f"wheel speed peak {np.max(np.abs(multisine.omega)):.4g} rad/s" in text
    used = 100 * max(np.max(np.abs(multisine.x[:, 0])), np.max(np.abs(multisine.x[:, 1]))) / (multisine.area[0] / 2)
    assert f"uses {used:.0f} % of its half-sizes" in text
    log = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=4, name="est4")
    ident = identify(PRIOR, log, ("m", "Iz", "J", "friction"), validate=log)
    text = repr(ident)
    for nm in ("m", "Iz", "J", "friction"):
        lo, hi = ident.intervals[nm]
        assert f"95 % [{lo:.6g}, {hi:.6g}]" in text
    assert f"'est4' {ident.fit['estimation'][0]['NRMSE %']:.3g} %" in text and "fit NRMSE (validation)" in text
    assert f"residual std {ident.residual_std:.3g}" in text and "scaled by it" in text
    assert ident.params.name == "identified from est4 (prior: paper-3w)"


def test_report_says_what_the_stds_are(multisine):
    """The intervals are scaled by the residual std (here made large by understating the noise
    10x); the Information table's second std column is the interval's std over the scale."""
    log = record(RigidPlant(TRUTH), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=5, name="est5")
    log.meta["std"] = {"wheel_angles": 1e-4}  # declared 10x below the true noise
    ident = identify(TRUTH, log, ("friction",), method="multiple-shooting")
    assert ident.residual_std == pytest.approx(10.0, rel=0.1)
    (ev,) = ident.eigen
    scale = ident.scales["friction"]
    assert scale == TRUTH.friction
    # std = scale x relative std (at the weighting noise) x residual std.
    assert ident.std["friction"] == pytest.approx(scale * ev["relative std"] * ident.residual_std, rel=1e-9)
    report = ident.report()
    assert "the std and 95 % intervals are scaled by it" in report and "model error" in report
    assert f"| {ev['relative std']:.3g} | {ev['relative std'] * ident.residual_std:.3g} | yes |" in report
    assert "std / scale, weighting noise" in report
    assert "each 0.5 s segment of every log, validation logs too, starts from its own fitted state" in report
    assert "model error" in repr(ident)


def test_cli_identify_reads_a_robots_own_columns(tmp_path, multisine, capsys):
    from omnictrl.cli import main

    robot = oc.RobotParams()  # the CLI's prior without --params
    log = record(RigidPlant(robot), multisine.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=6, name="own")
    deg = np.degrees(log.wheel_angles)
    rows = [",".join(repr(float(v)) for v in (1000 * t, *u, *a)) for t, u, a in zip(log.t, log.tau, deg, strict=True)]
    (tmp_path / "own.csv").write_text("time_ms,cmd_a,cmd_b,cmd_c,enc_a,enc_b,enc_c\n" + "\n".join(rows) + "\n")
    cols = {"t": ["time_ms", "ms"], "tau1": "cmd_a", "tau2": "cmd_b", "tau3": "cmd_c",
            "theta1": ["enc_a", "deg"], "theta2": ["enc_b", "deg"], "theta3": ["enc_c", "deg"]}
    out = tmp_path / "id"
    assert main(["identify", str(tmp_path / "own.csv"), "--estimate", "m,Iz", "--columns", json.dumps(cols), "--out", str(out)]) == 0
    capsys.readouterr()
    got = oc.RobotParams.from_toml(out / "robot.toml")
    ref = identify(robot, Log.from_csv(tmp_path / "own.csv", cols), ("m", "Iz"))
    assert got.m == pytest.approx(ref.values["m"], rel=1e-9) and got.Iz == pytest.approx(ref.values["Iz"], rel=1e-9)
    assert got.m == pytest.approx(robot.m, rel=0.02) and got.Iz == pytest.approx(robot.Iz, rel=0.05)
    # A mapping naming a column the file does not have: one line, exit 2, no folder left.
    bad = dict(cols, tau2="cmd_x")
    capsys.readouterr()  # the Python identify above reports its progress too (the CLI showed that logger)
    assert main(["identify", str(tmp_path / "own.csv"), "--columns", json.dumps(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'cmd_x' (tau2)" in err[0]
    assert not (tmp_path / "bad").exists()


def test_a_segment_longer_than_the_logs_is_reported_as_one_segment_per_log(multisine):
    log = record(RigidPlant(TRUTH), multisine.tau, 0.01)
    ident = identify(PRIOR, log, ("m", "Iz"), segment=100.0, method="multiple-shooting")
    assert ident.converged and "each log is one segment" in ident.segments_note()
    assert "each 100 s segment" not in ident.report()
