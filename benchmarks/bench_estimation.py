"""State-estimation benchmark (issue 11): EKF and MHE steps, MHE against do-mpc's MHE, and the
odometry drift.

The robot follows the lemniscate (amplitude 1 m, period 20 s) open loop under its feed-forward
torques on the project's rigid plant, sampled at dt = 10 ms by encoders (2048 counts/rev), a
gyro (the defaults) and a 10 Hz pose fix (1 cm, 0.01 rad) arriving 50 ms late. The sensor
readings are recorded once and every estimator is fed the same list of measurements.

do-mpc's MHE (``do_mpc.estimator.MHE``, the `bench` extra) solves the same problem: the
same discrete model (the EKF's RK4 step of the augmented state ``[x, theta, b, d]``), the
same process noise (the measured torque is a measurement of do-mpc's input with the torque
noise's variance; the bias and the disturbance walk with do-mpc's process noise ``w``), the
same measurement weights with a 0/1 mask per node and sensor as time-varying parameters (so
the late fix sits at the node where it was taken), the same state bounds, and the same arrival
weight (the omnictrl MHE's ``P_a^-1``, passed as a parameter each step). do-mpc takes the
arrival mean from its previous solution (node 1), the "smoothed" update, so the peer row of
omnictrl runs with ``arrival="smoothed"``, IPOPT, on the same formulation; the rows below it
are omnictrl's own choices. do-mpc starts once the window is full (it needs a full window),
warm-started with omnictrl's window; all rows are timed and scored over the same samples.

Run: ``python benchmarks/bench_estimation.py`` (``--T 3 --drift-T 10`` for a short run,
``--only ekf`` for the EKF rows alone).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

# One thread per process: a shared machine, and multithreaded BLAS under load only adds waits.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fmt_time, machine, table  # noqa: E402

import omnictrl as oc  # noqa: E402
from omnictrl import sensors as S  # noqa: E402
from omnictrl.estimation.mhe import MHE  # noqa: E402
from omnictrl.ocp import NLPOptions  # noqa: E402
from omnictrl.plants import RigidPlant  # noqa: E402

DT, N = 0.01, 20


def record(robot: oc.OmniRobot, T: float, seed: int = 1):
    """One open-loop run: the torques, the true states and the measurements of each sample."""
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    K = int(round(T / DT))
    U = oc.inverse_torques(robot, ref, np.arange(K) * DT + DT / 2)
    suite = S.SensorSuite([S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=0.05)], DT, seed=seed)
    plant = RigidPlant(robot)
    x0 = np.asarray(ref.state(0.0), float)
    plant.reset(x0)
    suite.reset(plant)
    meas, X = [suite.poll(plant)], [plant.state.copy()]
    for k in range(K):
        plant.step(U[k], DT)
        meas.append(suite.poll(plant))
        X.append(plant.state.copy())
    return suite, x0, U, meas, np.array(X)


def run(est, x0, U, meas, each=None):
    """Feed ``est`` the recorded run; returns its estimates (K+1, 6) and step times (K,)."""
    est.reset(x0)
    xs, times = [est.update(meas[0], None).x], []
    for k in range(len(U)):
        t = time.perf_counter()
        e = est.update(meas[k + 1], U[k])
        times.append(time.perf_counter() - t)
        xs.append(e.x)
        if each is not None:
            each(k + 1, e)
    return np.array(xs), np.array(times)


def pos_rmse(xs, X, sel):
    e = xs[sel] - X[sel]
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))


class DoMPCMHE:
    """do-mpc's MHE on the omnictrl MHE's formulation (see the module docstring)."""

    def __init__(self, ref_mhe: MHE, max_iter: int) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        import casadi as ca

        self.ref = ref_mhe
        ekf, n, nz, ix = ref_mhe._ekf, ref_mhe.nu, ref_mhe.nz, ref_mhe.index
        model = do_mpc.model.Model("discrete")
        q = model.set_variable("_x", "q", (6 + n, 1))
        b = model.set_variable("_x", "b", (1, 1))
        d = model.set_variable("_x", "d", (n, 1))
        tau = model.set_variable("_u", "tau", (n, 1))
        model.set_variable("_tvp", "m", (3, 1))
        model.set_variable("_p", "Pa_inv", (nz * nz, 1))  # do-mpc takes vector parameters only
        zn = ekf.transition(ca.vertcat(q, b, d), tau)
        model.set_rhs("q", zn[: 6 + n])
        model.set_rhs("b", zn[ix["bias"]], process_noise=True)
        model.set_rhs("d", zn[ix["d"]], process_noise=True)
        model.set_meas("enc", q[6 : 6 + n], meas_noise=True)
        model.set_meas("gyro", q[5] + b, meas_noise=True)
        model.set_meas("pose", q[:3], meas_noise=True)
        model.set_meas("tau_meas", tau, meas_noise=True)
        model.setup()
        m, Pa_inv = model.tvp["m"], ca.reshape(model.p["Pa_inv"], nz, nz)  # the symbols after setup
        mhe = do_mpc.estimator.MHE(model, [])
        mhe.settings.n_horizon = ref_mhe.horizon
        mhe.settings.t_step = DT
        mhe.settings.store_full_solution = False
        mhe.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "ipopt.max_iter": max_iter, "ipopt.tol": ref_mhe.options.tol}
        R = ref_mhe._R
        pv = ca.vertcat(
            m[0] * ca.DM(1.0 / np.diag(R["encoders"])),
            m[1] / R["gyro"][0, 0],
            m[2] * ca.DM(1.0 / np.diag(R["pose"])),
            ca.DM.ones(n) / ref_mhe.process_noise**2,
        )
        w_var = ref_mhe._w_var[n:]  # bias walk, then the disturbance walk
        mhe.set_default_objective(Pa_inv, ca.diag(pv), None, np.diag(1.0 / w_var))
        lb, ub = ref_mhe._lbz, ref_mhe._ubz
        mhe.bounds["lower", "_x", "q"] = lb[: 6 + n]
        mhe.bounds["upper", "_x", "q"] = ub[: 6 + n]
        mhe.bounds["lower", "_x", "d"] = lb[ix["d"]]
        mhe.bounds["upper", "_x", "d"] = ub[ix["d"]]
        self._tvp, self._y, self._p = mhe.get_tvp_template(), mhe.get_y_template(), mhe.get_p_template()
        mhe.set_tvp_fun(lambda t: self._tvp)
        mhe.set_y_fun(lambda t: self._y)
        mhe.set_p_fun(lambda t: self._p)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mhe.setup()
        self.mhe, self.n, self.N = mhe, n, ref_mhe.horizon

    def start(self, window: np.ndarray, U: np.ndarray) -> None:
        """Warm start from omnictrl's window (nodes 0..N) and its torques."""
        mhe = self.mhe
        mhe.x0 = window[-1]
        mhe.set_initial_guess()
        for k in range(self.N + 1):
            mhe.opt_x_num["_x", k, -1] = window[k]
        for k in range(self.N):
            mhe.opt_x_num["_u", k] = U[k]

    def step(self, Yabs: dict, Mabs: np.ndarray, U: np.ndarray, k: int) -> np.ndarray:
        """The estimate at sample ``k`` from the measurements arrived so far (window k-N..k)."""
        N = self.N
        for j in range(N):
            node = k - N + 1 + j
            self._tvp["_tvp", j, "m"] = Mabs[:, node]
            self._y["y_meas", j, "enc"] = Yabs["encoders"][:, node]
            self._y["y_meas", j, "gyro"] = Yabs["gyro"][:, node]
            self._y["y_meas", j, "pose"] = Yabs["pose"][:, node]
            self._y["y_meas", j, "tau_meas"] = U[node - 1]
        self._p["Pa_inv"] = np.linalg.inv(self.ref._Pa).ravel(order="F")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x = self.mhe.make_step(np.zeros(self.mhe.model.n_y))
        st = self.mhe.solver_stats
        self.ok = bool(st.get("success", False))
        return np.asarray(x).ravel()


def mhe_vs_dompc(robot, T: float, max_iter: int) -> str:
    suite, x0, U, meas, X = record(robot, T)
    K = len(U)
    sel = slice(N + 1, K + 1)  # samples scored: once the window is full (do-mpc needs it)
    rows = []
    # The peer: do-mpc fed alongside omnictrl's smoothed-arrival MHE (whose P_a it takes).
    peer = MHE(robot, suite, DT, N, solver="ipopt", arrival="smoothed", options=NLPOptions(max_iter=max_iter))
    dom = DoMPCMHE(peer, max_iter)
    n = robot.nu
    Yabs = {"encoders": np.zeros((n, K + 1)), "gyro": np.zeros((1, K + 1)), "pose": np.zeros((3, K + 1))}
    Mabs = np.zeros((3, K + 1))
    kinds = ("encoders", "gyro", "pose")
    last_phi = [x0[2]]

    def file(k_now):
        for m in meas[k_now]:
            j = int(round(m.t_taken / DT))
            y = peer._ekf.encoders.angles(m.value) if m.kind == "encoders" else np.asarray(m.value, float).ravel().copy()
            if m.kind == "pose":  # continuous heading for do-mpc's unwrapped residual
                y[2] = last_phi[0] + oc.estimation.ekf.wrap_angle(y[2] - last_phi[0])
                last_phi[0] = y[2]
            Yabs[m.kind][:, j] = y
            Mabs[kinds.index(m.kind), j] = 1.0

    xd, td, fails = np.zeros((K + 1, 6)), [], [0]

    def each(k, e):
        file(k)
        if k < N + 1:
            xd[k] = e.x
            if k == N:  # samples 0..N: do-mpc's "previous solution" at its first step
                dom.start(peer.window, U[0:N])
            return
        t = time.perf_counter()
        z = dom.step(Yabs, Mabs, U, k)
        td.append(time.perf_counter() - t)
        fails[0] += 0 if dom.ok else 1
        xd[k] = z[:6]

    file(0)
    xp, tp = run(peer, x0, U, meas, each)
    td = np.array(td)
    base_t = float(np.median(td))
    base_r = pos_rmse(xd, X, sel)
    rows.append(["do-mpc MHE (IPOPT, smoothed arrival)", td, base_r, fails[0]])
    rows.append(["omnictrl MHE, IPOPT, smoothed arrival (the same formulation)", tp[N:], pos_rmse(xp, X, sel), peer.failures])
    for name, kw in (
        ("omnictrl MHE, sqp-rti, smoothed arrival (the same formulation)", dict(solver="sqp-rti", arrival="smoothed")),
        ("omnictrl MHE, IPOPT, filtered arrival", dict(solver="ipopt")),
        ("omnictrl MHE, FATROP, filtered arrival", dict(solver="fatrop")),
        ("omnictrl MHE, sqp-rti, filtered arrival (the defaults)", dict(solver="sqp-rti")),
    ):
        est = MHE(robot, suite, DT, N, options=NLPOptions(max_iter=max_iter), **kw)
        xe, te = run(est, x0, U, meas)
        rows.append([name, te[N:], pos_rmse(xe, X, sel), est.failures])
    for name, kw in (("omnictrl EKF (predict + update)", {}), ("omnictrl EKF, compiled (predict + update)", {"compiled": True})):
        ekf = oc.EKF(robot, suite, DT, **kw)
        xe, te = run(ekf, x0, U, meas)
        rows.append([name, te[N:], pos_rmse(xe, X, sel), ekf.covariance_resets])
    out = []
    for name, t, r, f in rows:
        med = float(np.median(t))
        out.append([name, fmt_time(med), fmt_time(float(np.percentile(t, 95))), f"{base_t / med:.1f}x", f"{r * 1e3:.3f}", f"{r / base_r:.3f}x", f])
    head = f"MHE step, horizon N = {N} samples ({N * DT * 1e3:.0f} ms), {T:g} s at dt = {DT * 1e3:.0f} ms, {K - N} steps scored\n\n"
    return head + table(["estimator", "median / step", "p95 / step", "speed-up vs do-mpc", "position RMSE [mm]", "RMSE vs do-mpc", "failures"], out)


def ekf_steps(robot, T: float) -> str:
    """The EKF rows alone (``--only ekf``): the same run, the same samples scored."""
    suite, x0, U, meas = record(robot, T)[:4]
    out = []
    for name, kw in (("omnictrl EKF (predict + update)", {}), ("omnictrl EKF, compiled (predict + update)", {"compiled": True})):
        ekf = oc.EKF(robot, suite, DT, **kw)
        _, te = run(ekf, x0, U, meas)
        out.append([name, fmt_time(float(np.median(te[N:]))), fmt_time(float(np.percentile(te[N:], 95))), f"{len(te) - N}"])
    head = f"EKF step, {T:g} s at dt = {DT * 1e3:.0f} ms (encoders, gyro, 10 Hz fix 50 ms late)\n\n"
    return head + table(["estimator", "median / step", "p95 / step", "steps scored"], out)


def drift(robot, T: float) -> str:
    suite, x0, U, meas, X = record(robot, T, seed=2)
    rows = []
    for name, est in (
        ("odometry (encoders + gyro, dead reckoning)", oc.Odometry(robot, suite, DT)),
        ("EKF (encoders, gyro, 10 Hz fix)", oc.EKF(robot, suite, DT)),
        ("MHE sqp-rti (encoders, gyro, 10 Hz fix)", MHE(robot, suite, DT, N, solver="sqp-rti")),
    ):
        xe, te = run(est, x0, U, meas)
        e = xe - X
        pos = np.hypot(e[:, 0], e[:, 1])
        hd = np.abs(oc.estimation.ekf.wrap_angle(e[:, 2]))
        rows.append([name, f"{pos[-1] * 1e3:.2f}", f"{pos.max() * 1e3:.2f}", f"{np.sqrt(np.mean(pos**2)) * 1e3:.2f}", f"{hd[-1]:.2e}", fmt_time(float(np.median(te)))])
    head = f"Drift over {T:g} s (final / max / RMS position error; final heading error)\n\n"
    return head + table(["estimator", "final [mm]", "max [mm]", "RMS [mm]", "final heading [rad]", "median step"], rows)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=10.0, help="length of the MHE comparison run (s)")
    ap.add_argument("--drift-T", type=float, default=60.0, help="length of the drift run (s)")
    ap.add_argument("--max-iter", type=int, default=50, help="iteration limit of the IPOPT and FATROP solves (both codes)")
    ap.add_argument("--only", choices=["all", "ekf"], default="all", help="'ekf': only the EKF step rows (no MHE, do-mpc or drift runs)")
    a = ap.parse_args(argv)
    robot = oc.OmniRobot(oc.RobotParams())
    load0 = os.getloadavg()
    parts = [ekf_steps(robot, a.T)] if a.only == "ekf" else [mhe_vs_dompc(robot, a.T, a.max_iter), drift(robot, a.drift_T)]
    load1 = os.getloadavg()
    return (
        f"State estimation ({machine()}; load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end; "
        f"one BLAS thread; times are noisy on a shared machine)\n\n" + "\n\n".join(parts) + "\n"
    )


if __name__ == "__main__":
    print(main())
