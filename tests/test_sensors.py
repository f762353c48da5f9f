"""Sensor models: quantisation, gyro noise statistics, pose-fix timing and outliers, seeding, the
plant protocol and bad input. Statistical tolerances come from the sampling distributions
(chi-square, binomial, normal) at a two-sided level of 1e-6, with fixed seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.plants import RigidPlant
from omnictrl.sensors import Encoders, Gyro, Measurement, PoseFix, SensorSuite, parse_sensors

ALPHA = 1e-6


class KinematicPlant:
    """A plant that is not a RigidPlant: constant body velocities and wheel speeds chosen freely
    (its wheels need not match any rigid kinematics), numpy only."""

    def __init__(self, qdot=(0.3, -0.2, 0.7), omega=(1.2345, -2.7183, 0.5772)) -> None:
        self.nu = len(omega)
        self.limits = None
        self._qdot = np.asarray(qdot, float)
        self._omega = np.asarray(omega, float)
        self.reset(np.zeros(6))

    def reset(self, x0, t0=0.0) -> None:
        self._x = np.asarray(x0, float).copy()
        self._x[3:] = self._qdot
        self._theta = np.zeros(self.nu)
        self._t0 = float(t0)
        self._k = 0
        self._dt = 0.0

    def step(self, u, dt) -> None:
        self._x[:3] += self._qdot * dt
        self._theta += self._omega * dt
        self._k += 1
        self._dt = dt

    @property
    def t(self) -> float:
        return self._t0 + self._k * self._dt

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    @property
    def wheel_angles(self) -> np.ndarray:
        return self._theta.copy()

    @property
    def wheel_speeds(self) -> np.ndarray:
        return self._omega.copy()


def run(suite, plant, K, dt, u=None):
    """Poll ``K + 1`` times (at t0, t0 + dt, ... t0 + K dt); returns [(plant.t, state, angles, measurements)]."""
    suite.reset(plant)
    out = []
    for k in range(K + 1):
        out.append((plant.t, plant.state, plant.wheel_angles, suite.poll(plant)))
        if k < K:
            plant.step(np.zeros(plant.nu) if u is None else u, dt)
    return out


def values(rows, kind):
    return [(m, t) for t, _, _, ms in rows for m in ms if m.kind == kind]


def chi2_bounds(dof):
    return stats.chi2.ppf(ALPHA / 2, dof), stats.chi2.ppf(1 - ALPHA / 2, dof)


# --- encoders --------------------------------------------------------------------------------


def test_encoder_counts_on_rigid_plant_are_floor_of_true_angles():
    robot = oc.OmniRobot(oc.RobotParams())
    plant = RigidPlant(robot)
    plant.reset(np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]))
    enc = Encoders(2048)
    dt = 0.01
    u = np.linspace(0.4, -0.3, robot.nu)
    rows = run(SensorSuite([enc], dt), plant, 150, dt, u)
    res = 2 * math.pi / 2048
    assert enc.resolution == pytest.approx(res, rel=1e-15)
    for _, _, theta, ms in rows:
        (m,) = ms
        assert m.kind == "encoders" and m.value.dtype == np.int64
        np.testing.assert_array_equal(m.value, np.floor(theta * 2048 / (2 * math.pi)).astype(np.int64))
        # the bin bracket, with a margin for the rounding of theta / res
        assert np.all(m.value * res <= theta + 1e-12) and np.all(theta < (m.value + 1) * res + 1e-12)
    # not vacuous: the wheels turned through many counts, both ways
    last = rows[-1][3][0].value
    assert np.max(np.abs(last)) > 100 and np.unique(np.sign(last)).size == 2


def test_mid_bin_error_is_uniform_with_variance_res2_over_12():
    enc = Encoders(2048)
    dt = 0.01
    rows = run(SensorSuite([enc], dt), KinematicPlant(), 20000, dt)
    err = np.concatenate([enc.angles(ms[0].value) - theta for _, _, theta, ms in rows[1:]])
    assert np.max(np.abs(err)) <= enc.resolution / 2 + 1e-12
    # E[e^2] of U(-a, a) is a^2/3 with Var(e^2) = 4 a^4 / 45: a normal bound on the mean square
    a = enc.resolution / 2
    tol = stats.norm.ppf(1 - ALPHA / 2) * math.sqrt(4 * a**4 / 45 / err.size)
    assert abs(np.mean(err**2) - enc.angle_variance) < tol
    assert enc.angle_variance == pytest.approx(enc.resolution**2 / 12)
    assert abs(np.mean(err)) < 6 * a / math.sqrt(3 * err.size)


def test_encoder_speeds_by_differencing_within_one_count():
    enc = Encoders(4096, rate=20.0)
    dt = 0.01
    plant = KinematicPlant()
    rows = run(SensorSuite([enc], dt), plant, 200, dt)
    ms = [m for m, _ in values(rows, "encoders")]
    assert len(ms) == 41  # every 0.05 s from 0 to 2 s
    for a, b in zip(ms[:-1], ms[1:], strict=True):
        T = b.t_taken - a.t_taken
        assert T == pytest.approx(0.05)
        w = enc.speeds(b.value, a.value, T)
        assert np.all(np.abs(w - plant.wheel_speeds) <= enc.resolution / T + 1e-9)


# --- gyro ------------------------------------------------------------------------------------


def test_gyro_white_noise_std_and_scale_against_theory():
    nd, b0, se = 2e-3, 0.01, 0.02
    gyro = Gyro(noise_density=nd, bias_random_walk=0.0, initial_bias=b0, scale_error=se, rate=50.0)
    dt = 0.01
    plant = KinematicPlant(qdot=(0.0, 0.0, 0.7))
    rows = run(SensorSuite([gyro], dt, seed=3), plant, 20000, dt)
    ms = [m for m, _ in values(rows, "gyro")]
    assert len(ms) == 10001  # T_s = 0.02 s
    n = np.array([m.value[0] for m in ms]) - (1 + se) * 0.7 - b0
    var = nd**2 / 0.02
    assert gyro.variance(0.02) == pytest.approx(var)
    lo, hi = chi2_bounds(n.size)
    assert lo < np.sum(n**2) / var < hi  # mean known (zero): chi-square with n dof
    assert abs(np.mean(n)) < stats.norm.ppf(1 - ALPHA / 2) * math.sqrt(var / n.size)
    # white: the lag-1 correlation is within its sampling error
    r1 = np.sum(n[1:] * n[:-1]) / np.sum(n**2)
    assert abs(r1) < stats.norm.ppf(1 - ALPHA / 2) / math.sqrt(n.size)


def test_gyro_bias_random_walk_increments_and_growth():
    brw, dt = 1e-3, 0.01
    gyro = Gyro(noise_density=0.0, bias_random_walk=brw, initial_bias=0.05)
    plant = KinematicPlant(qdot=(0.0, 0.0, 0.0))
    # one long run: the increments are independent N(0, brw^2 T_s)
    rows = run(SensorSuite([gyro], dt, seed=5), plant, 20000, dt)
    b = np.array([m.value[0] for m, _ in values(rows, "gyro")])
    assert b[0] == 0.05
    step_var = gyro.bias_step_variance(dt)
    assert step_var == pytest.approx(brw**2 * dt)
    d = np.diff(b)
    lo, hi = chi2_bounds(d.size)
    assert lo < np.sum(d**2) / step_var < hi
    # many runs: Var(b_k - b_0) grows as brw^2 T_s k
    M, K = 400, 60
    ends = np.empty((M, 2))
    for seed in range(M):
        r = run(SensorSuite([gyro], dt, seed=seed), plant, K, dt)
        bk = np.array([m.value[0] for m, _ in values(r, "gyro")])
        ends[seed] = bk[[15, K]] - 0.05
    lo, hi = chi2_bounds(M)
    for j, k in enumerate((15, K)):
        assert lo < np.sum(ends[:, j] ** 2) / (brw**2 * dt * k) < hi


# --- pose fix --------------------------------------------------------------------------------


@pytest.mark.parametrize("t0", [0.0, 2.5])
def test_pose_fix_rate_and_latency(t0):
    dt = 0.01
    plant = KinematicPlant(qdot=(0.5, -0.25, 0.4))
    plant.reset(np.array([1.0, 2.0, 0.0, 0, 0, 0]), t0)
    sensors = [Encoders(), PoseFix(rate=10.0, std=0.0, latency=0.05)]
    rows = run(SensorSuite(sensors, dt), plant, 100, dt)
    states = {round((t - t0) / dt): x for t, x, _, _ in rows}
    fixes = values(rows, "pose")
    # taken at t0, t0 + 0.1, ..., t0 + 0.9 (the one of t0 + 1.0 has not arrived by t0 + 1.0)
    assert len(fixes) == 10
    for i, (m, t_poll) in enumerate(fixes):
        assert m.t_taken == pytest.approx(t0 + 0.1 * i, abs=1e-9)
        assert m.t_arrived - m.t_taken == pytest.approx(0.05, abs=1e-12)
        assert t_poll == pytest.approx(m.t_arrived, abs=1e-9)  # delivered at the poll it arrives at
        # with std 0 it is the true pose when taken, not when delivered (the plant has moved)
        np.testing.assert_allclose(m.value, states[10 * i][:3], atol=1e-12)
        assert np.linalg.norm(m.value[:2] - states[10 * i + 5][:2]) > 0.02
    # every poll returns its encoders reading, in arrival order
    for _, _, _, ms in rows:
        assert [m.kind for m in ms if m.kind == "encoders"] == ["encoders"]
        arr = [m.t_arrived for m in ms]
        assert arr == sorted(arr)


def test_pose_noise_wrapped_and_variance():
    dt = 0.01
    std = (0.02, 0.03, 0.2)
    pf = PoseFix(rate=100.0, std=std, latency=0.0)
    np.testing.assert_allclose(pf.variance, np.diag(np.square(std)))
    plant = KinematicPlant(qdot=(0.0, 0.0, 0.0))
    plant.reset(np.array([0.0, 0.0, math.pi - 0.05, 0, 0, 0]))
    rows = run(SensorSuite([pf], dt, seed=2), plant, 5000, dt)
    v = np.array([m.value for m, _ in values(rows, "pose")])
    assert np.all(v[:, 2] > -math.pi) and np.all(v[:, 2] <= math.pi)
    assert np.any(v[:, 2] < 0)  # some wrapped past pi
    e = v - np.array([0.0, 0.0, math.pi - 0.05])
    e[:, 2] = np.mod(e[:, 2] + math.pi, 2 * math.pi) - math.pi
    lo, hi = chi2_bounds(len(e))
    for j in range(3):
        assert lo < np.sum(e[:, j] ** 2) / std[j] ** 2 < hi


def test_pose_outlier_rate_within_binomial_bounds():
    dt, p, scale, std = 0.01, 0.1, 1e4, 1e-3
    pf = PoseFix(rate=100.0, std=std, latency=0.0, outlier_rate=p, outlier_scale=scale)
    plant = KinematicPlant(qdot=(0.1, 0.0, 0.0))
    rows = run(SensorSuite([pf], dt, seed=11), plant, 20000, dt)
    fixes = values(rows, "pose")
    n = len(fixes)
    x_true = {round(t / dt): x for t, x, _, _ in rows}
    ex = np.array([m.value[:2] - x_true[round(m.t_taken / dt)][:2] for m, _ in fixes])
    # an inlier is within 8 std; an outlier (std 10 m) lands inside 0.05 m with probability ~1e-5
    r = np.linalg.norm(ex, axis=1)
    outlier = r > 0.05
    assert np.all((r < 8 * std * math.sqrt(2)) | outlier)
    count = int(np.sum(outlier))
    assert stats.binom.ppf(ALPHA / 2, n, p) <= count <= stats.binom.ppf(1 - ALPHA / 2, n, p)
    # outliers carry outlier_scale times the noise
    lo, hi = chi2_bounds(2 * count)
    assert lo < np.sum(ex[outlier] ** 2) / (std * scale) ** 2 < hi


# --- seeding ---------------------------------------------------------------------------------


def _stream(sensors, seed, K=300):
    rows = run(SensorSuite(sensors, 0.01, seed=seed), KinematicPlant(), K, 0.01)
    return [(m.kind, m.t_taken, m.t_arrived, m.value.tolist()) for _, _, _, ms in rows for m in ms]


def test_reproducible_by_seed_and_reset():
    sensors = [Encoders(), Gyro(initial_bias=0.01), PoseFix(outlier_rate=0.2)]
    a, b, c = _stream(sensors, 7), _stream(sensors, 7), _stream(sensors, 8)
    assert a == b
    assert a != c
    # reset replays: a second run on the same suite gives the same measurements
    suite = SensorSuite(sensors, 0.01, seed=7)
    r1 = run(suite, KinematicPlant(), 300, 0.01)
    r2 = run(suite, KinematicPlant(), 300, 0.01)
    assert [[m.value.tolist() for m in ms] for *_, ms in r1] == [[m.value.tolist() for m in ms] for *_, ms in r2]
    # each kind has its own stream: adding a pose fix leaves the gyro's noise as it was
    g1 = [v for v in _stream([Gyro()], 7) if v[0] == "gyro"]
    g2 = [v for v in _stream([PoseFix(), Gyro()], 7) if v[0] == "gyro"]
    assert g1 == g2


def test_suite_get_period_and_values_read_only():
    suite = SensorSuite(parse_sensors("encoders:4096,gyro@50Hz,pose@10Hz+50ms~0.02"), dt=0.01)
    assert suite.get("encoders").counts_per_rev == 4096
    assert suite.period("gyro") == pytest.approx(0.02) and suite.period("encoders") == pytest.approx(0.01)
    pf = suite.get("pose")
    assert (pf.rate, pf.latency, pf.std) == (10.0, 0.05, (0.02, 0.02, 0.02))
    assert SensorSuite([Gyro()], 0.01).get("pose") is None
    suite.reset(KinematicPlant())
    (m, *_) = suite.poll(KinematicPlant())
    assert isinstance(m, Measurement)
    with pytest.raises(ValueError):
        m.value[0] = 1


def test_parse_sensors_forms():
    assert parse_sensors("") == [] and parse_sensors(" truth ") == []
    (e,) = parse_sensors("encoders:4096")
    assert isinstance(e, Encoders) and e.counts_per_rev == 4096 and e.rate is None
    (p,) = parse_sensors("pose@5Hz")
    assert (p.rate, p.latency, p.std) == (5.0, PoseFix().latency, PoseFix().std)
    e, g, p = parse_sensors("Encoders, gyro@100Hz, pose@20Hz+0.1s")
    assert isinstance(g, Gyro) and g.rate == 100.0 and (p.rate, p.latency) == (20.0, 0.1)
    kinds = [s.kind for s in parse_sensors("encoders,gyro,pose@10Hz+50ms")]
    assert kinds == ["encoders", "gyro", "pose"]


# --- bad input -------------------------------------------------------------------------------


def _polled_off_grid():
    plant = KinematicPlant()
    suite = SensorSuite([Gyro()], 0.01)
    suite.reset(plant)
    plant.step(None, 0.004)
    suite.poll(plant)


def _poll_before_reset():
    SensorSuite([Gyro()], 0.01).poll(KinematicPlant())


def _nan_plant():
    plant = KinematicPlant()
    suite = SensorSuite([Gyro()], 0.01)
    suite.reset(plant)
    plant._x[5] = np.nan
    suite.poll(plant)


BAD = [
    (lambda: Encoders(0), "counts_per_rev"),
    (lambda: Encoders(2048.0), "counts_per_rev"),
    (lambda: Encoders(True), "counts_per_rev"),
    (lambda: Encoders(rate=-5.0), "Encoders.rate"),
    (lambda: Encoders().angles([1.5, 2.0]), "counts"),
    (lambda: Encoders().speeds([1, 2], [1, 2], 0.0), "dt"),
    (lambda: Encoders().speeds([1, 2], [1, 2, 3], 0.01), "counts_prev"),
    (lambda: Gyro(noise_density=-1e-4), "noise_density"),
    (lambda: Gyro(bias_random_walk=float("nan")), "bias_random_walk"),
    (lambda: Gyro(initial_bias=float("inf")), "initial_bias"),
    (lambda: Gyro(scale_error=1.5), "scale_error"),
    (lambda: Gyro().variance(0.0), "period"),
    (lambda: PoseFix(std=(-0.01, 0.01, 0.01)), "std"),
    (lambda: PoseFix(std=(0.01, 0.01)), "std"),
    (lambda: PoseFix(std="0.01"), "std"),
    (lambda: PoseFix(rate=0.0), "PoseFix.rate"),
    (lambda: PoseFix(latency=-0.05), "latency"),
    (lambda: PoseFix(outlier_rate=1.5), "outlier_rate"),
    (lambda: PoseFix(outlier_scale=0.5), "outlier_scale"),
    (lambda: SensorSuite([PoseFix(rate=7.0)], 0.01), "PoseFix.rate"),
    (lambda: SensorSuite([Gyro(rate=300.0)], 0.01), "Gyro.rate"),
    (lambda: SensorSuite([PoseFix(latency=0.055)], 0.01), "PoseFix.latency"),
    (lambda: SensorSuite([Gyro(), Gyro()], 0.01), "one sensor per kind"),
    (lambda: SensorSuite(["gyro"], 0.01), "sensors[0]"),
    (lambda: SensorSuite("gyro", 0.01), "SensorSuite.sensors"),
    (lambda: SensorSuite([], 0.0), "dt"),
    (lambda: SensorSuite([], 0.01, seed=-1), "seed"),
    (lambda: SensorSuite([], 0.01).get("lidar"), "kind"),
    (lambda: SensorSuite([Gyro()], 0.01).reset(object()), "plant"),
    (_polled_off_grid, "plant.t"),
    (_poll_before_reset, "reset"),
    (_nan_plant, "plant.state"),
    (lambda: parse_sensors("lidar"), "'lidar'"),
    (lambda: parse_sensors("pose@10"), "'pose@10'"),
    (lambda: parse_sensors("encoders:0"), "counts_per_rev"),
    (lambda: parse_sensors("pose@0Hz"), "rate"),
    (lambda: parse_sensors("gyro,gyro"), "one gyro"),
    (lambda: parse_sensors(3), "sensors"),
]


@pytest.mark.parametrize(("call", "names"), BAD, ids=[f"{i}-{b[1]}" for i, b in enumerate(BAD)])
def test_bad_input_is_one_line_config_error(call, names):
    with pytest.raises(oc.ConfigError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and names in msg and "must be" in msg


def test_a_suite_without_a_period_takes_its_owners_once():
    # The period has one owner: a suite given no dt takes the poller's; afterwards the two must
    # agree, and a period the sensors do not fit leaves the suite as it was.
    suite = SensorSuite([Encoders(2048), PoseFix(rate=10.0, latency=0.05)])
    assert suite.dt is None and "dt=None" in repr(suite)
    with pytest.raises(ConfigError, match="no poll period yet"):
        suite.period("pose")
    with pytest.raises(ConfigError, match=r"PoseFix.rate = 10.0: must be a rate whose period is a whole multiple of dt = 0.03 s"):
        suite.bind(0.03)
    assert suite.dt is None
    assert suite.bind(0.01, "estimator.dt") is suite
    assert suite.dt == 0.01 and suite.period("pose") == pytest.approx(0.1)
    suite.bind(0.01 * (1 + 1e-12))  # the same period up to round-off
    with pytest.raises(ConfigError, match=r"^estimator.dt = 0.02: must be the sensor suite's poll period, 0.01 s"):
        suite.bind(0.02, "estimator.dt")
    bound = SensorSuite([Encoders(2048), PoseFix(rate=10.0, latency=0.05)], 0.01)
    assert bound._m == suite._m and bound._lat == suite._lat
