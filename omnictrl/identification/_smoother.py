"""The states of a log, from its readings alone: a kinematic Kalman smoother.

The prediction-error method (:mod:`._pem`) predicts the log a horizon ahead from the robot's
state at many starts; this module estimates those states without the dynamic model being
identified (so a wrong prior cannot bias them). The model is kinematic: the pose and its
rates in the world frame driven by white jerk (a constant-acceleration model), and the wheel
angles following the rigid kinematics ``thetadot = A^T R(phi)^T qdot / r`` up to white slip
noise. The readings are the log's channels (wheel angles or encoder counts, wheel speeds, the
gyro, the pose fix where it has one) with their declared noise. An extended Kalman filter runs
forward and a Rauch-Tung-Striebel pass backward over the whole log; the two noise intensities
(jerk and slip) are chosen from a small grid by the filter's innovation likelihood.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import RobotParams
from .log import Log

__all__ = ["Smoothed", "smooth", "JERK_GRID", "SLIP_GRID"]

#: Jerk intensities tried (m/s^3 per sqrt(Hz); the yaw's is this over the mean wheel distance).
JERK_GRID = (0.25, 1.0, 4.0, 16.0)
#: Memory the one-pass smoother may keep (bytes): longer logs take a second pass instead.
KEEP_BYTES = 256 * 2**20
#: Wheel-slip intensities tried (rad/s per sqrt(Hz)): how far the wheel angles may leave the
#: rigid kinematics.
SLIP_GRID = (0.05, 0.5)


@dataclass
class Smoothed:
    """A log's smoothed states, one row per log row.

    Attributes
    ----------
    twist : numpy.ndarray, shape (K, 3)
        Body twist ``[vx, vy, omega]`` (m/s, rad/s).
    pose : numpy.ndarray, shape (K, 3)
        ``[X, Y, phi]`` (m, rad; ``phi`` unwrapped). Without a pose channel, dead reckoning
        from the origin.
    wheel_angles : numpy.ndarray, shape (K, n)
        rad.
    jerk, slip : float
        The intensities the likelihood chose (m/s^3/sqrt(Hz), rad/s/sqrt(Hz)).
    cov : numpy.ndarray, shape (K, 9 + n, 9 + n), optional
        The smoothed covariance of the smoother's own state ``[X, Y, phi, Xdot, Ydot, phidot,
        Xddot, Yddot, phiddot, theta_1..n]`` (world frame; SI units squared).
    """

    twist: np.ndarray
    pose: np.ndarray
    wheel_angles: np.ndarray
    jerk: float
    slip: float
    cov: np.ndarray | None = None
    filtered: Smoothed | None = None

    def state(self, k: int, pose: bool) -> np.ndarray:
        """The identification state ``[vx, vy, omega, theta_1..n(, X, Y, phi)]`` at row ``k``."""
        parts = [self.twist[k], self.wheel_angles[k]]
        if pose:
            parts.append(self.pose[k])
        return np.concatenate(parts)

    def state_cov(self, k: int, pose: bool) -> np.ndarray:
        """The covariance of :meth:`state` at row ``k`` (the smoother's covariance carried into
        the body frame to first order)."""
        if self.cov is None:
            raise ValueError("state_cov: this Smoothed holds no covariance")
        n = self.wheel_angles.shape[1]
        phi = self.pose[k, 2]
        c, s = math.cos(phi), math.sin(phi)
        # world velocities back from the body twist (the smoother's own coordinates)
        vX = c * self.twist[k, 0] - s * self.twist[k, 1]
        vY = s * self.twist[k, 0] + c * self.twist[k, 1]
        ns = 3 + n + (3 if pose else 0)
        T = np.zeros((ns, 9 + n))
        T[0, 3], T[0, 4], T[0, 2] = c, s, -s * vX + c * vY
        T[1, 3], T[1, 4], T[1, 2] = -s, c, -c * vX - s * vY
        T[2, 5] = 1.0
        T[3:3 + n, 9:] = np.eye(n)
        if pose:
            T[3 + n:, 0:3] = np.eye(3)
        return T @ self.cov[k] @ T.T


def _readings(log: Log, stds: dict | None = None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(channel, values (K, m), variances (m,))`` of each channel the smoother uses (the std
    of ``stds[channel]`` where it is given and finite, else the declared one)."""
    out = []
    for ch in log.channels:
        a = np.asarray(getattr(log, ch), dtype=float).reshape(log.rows, -1).copy()
        if ch == "pose":
            ok = np.isfinite(a[:, 2])
            if ok.any():
                a[ok, 2] = np.unwrap(a[ok, 2])
        sd = np.asarray(log.std(ch), dtype=float)
        if stds is not None and ch in stds:
            given = np.asarray(stds[ch], dtype=float)
            sd = np.where(np.isfinite(given), given, sd)
        out.append((ch, a, sd**2))
    return out


def _pass(params: RobotParams, t: np.ndarray, channels: tuple[str, ...], reads, jerk: np.ndarray, slip: np.ndarray, backward: bool,
          huber: float | None = None):
    """One filter pass for each of ``G`` intensity pairs at once (arrays with a leading ``G``
    axis), and with ``backward`` the smoother's backward pass for the pair of the largest
    likelihood: ``(log-likelihoods (G,), (states, covariances) or None)``."""
    n, K = params.n_wheels, t.size
    G = jerk.size
    Bt = params.A.T / params.r
    L = float(np.mean([w.distance for w in params.wheels]))
    nx = 9 + n
    # Initial state: at rest where the first readings say; wide uncertainty on the rates.
    x0 = np.zeros(nx)
    P0 = np.diag(np.concatenate([[1.0, 1.0, 10.0], [1.0, 1.0, 4.0], [25.0, 25.0, 100.0], np.full(n, 1e-2)]))
    for ch, a, _ in reads:
        if ch == "wheel_angles" and np.isfinite(a[0]).all():
            x0[9:] = a[0]
        if ch == "pose" and np.isfinite(a[0]).all():
            x0[0:3] = a[0]
            P0[0:3, 0:3] = np.diag([1e-2, 1e-2, 1e-2])
    if "pose" not in channels:
        P0[0:3, 0:3] = np.diag([1e-12, 1e-12, 1e-12])  # dead reckoning from the origin
    x = np.repeat(x0[None], G, axis=0)
    P = np.repeat(P0[None], G, axis=0)
    qj = np.stack([jerk**2, jerk**2, (jerk / L) ** 2], axis=1)  # (G, 3)
    loglik = np.zeros(G)
    xs_f, Ps_f, xs_p, Ps_p, Fs = [], [], [], [], []
    eye_n = np.eye(n)
    for k in range(K):
        if k > 0:
            h = float(t[k] - t[k - 1])
            c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
            vb = np.stack([c * x[:, 3] + s * x[:, 4], -s * x[:, 3] + c * x[:, 4], x[:, 5]], axis=1)
            dvb_dv = np.zeros((G, 3, 3))
            dvb_dv[:, 0, 0], dvb_dv[:, 0, 1], dvb_dv[:, 1, 0], dvb_dv[:, 1, 1], dvb_dv[:, 2, 2] = c, s, -s, c, 1.0
            dvb_dphi = np.stack([-s * x[:, 3] + c * x[:, 4], -c * x[:, 3] - s * x[:, 4], np.zeros(G)], axis=1)
            F = np.repeat(np.eye(nx)[None], G, axis=0)
            for i in range(3):
                F[:, i, 3 + i], F[:, i, 6 + i], F[:, 3 + i, 6 + i] = h, 0.5 * h * h, h
            xn = np.einsum("gij,gj->gi", F, x)
            xn[:, 9:] = x[:, 9:] + h * vb @ Bt.T
            F[:, 9:, 3:6] = h * np.einsum("ij,gjk->gik", Bt, dvb_dv)
            F[:, 9:, 2] = h * dvb_dphi @ Bt.T
            Q = np.zeros((G, nx, nx))
            blk = np.array([[h**5 / 20, h**4 / 8, h**3 / 6], [h**4 / 8, h**3 / 3, h**2 / 2], [h**3 / 6, h**2 / 2, h]])
            for i in range(3):
                ix = np.array([i, 3 + i, 6 + i])
                Q[:, ix[:, None], ix[None, :]] = qj[:, i, None, None] * blk
            Q[:, 9:, 9:] += eye_n[None] * (slip**2 * h)[:, None, None]
            x, P = xn, F @ P @ F.transpose(0, 2, 1) + Q
            if backward:
                Fs.append(F.copy())
        if backward:
            xs_p.append(x.copy())
            Ps_p.append(P.copy())
        x, P, ll = _update(x, P, reads, k, Bt, n, huber)
        loglik += ll
        if backward:
            xs_f.append(x.copy())
            Ps_f.append(P.copy())
    if not backward:
        return loglik, None
    g = int(np.argmax(np.where(np.isfinite(loglik), loglik, -np.inf)))
    xs, Ps = np.array([v[g] for v in xs_f]), np.array([v[g] for v in Ps_f])
    for k in range(K - 2, -1, -1):
        C = np.linalg.solve(Ps_p[k + 1][g].T, (Ps_f[k][g] @ Fs[k][g].T).T).T
        xs[k] = xs_f[k][g] + C @ (xs[k + 1] - xs_p[k + 1][g])
        Ps[k] = Ps_f[k][g] + C @ (Ps[k + 1] - Ps_p[k + 1][g]) @ C.T
    xf, Pf = np.array([v[g] for v in xs_f]), np.array([v[g] for v in Ps_f])
    return loglik, (xs, 0.5 * (Ps + Ps.transpose(0, 2, 1)), xf, Pf)


def _update(x, P, reads, k, Bt, n, huber=None):
    """The measurement update at row ``k`` with every reading it has (batched over the
    leading axis)."""
    G, nx = x.shape
    rows_H, res, var = [], [], []
    for ch, a, v in reads:
        y = a[k]
        ok = np.isfinite(y)
        if not ok.any():
            continue
        if ch == "wheel_angles":
            Hm = np.zeros((G, n, nx))
            Hm[:, :, 9:] = np.eye(n)
            e = y[None] - x[:, 9:]
        elif ch == "gyro":
            Hm = np.zeros((G, 1, nx))
            Hm[:, 0, 5] = 1.0
            e = y[None] - x[:, 5:6]
        elif ch == "pose":
            Hm = np.zeros((G, 3, nx))
            Hm[:, :, 0:3] = np.eye(3)
            e = y[None] - x[:, 0:3]
            e[:, 2] = np.remainder(e[:, 2] + math.pi, 2 * math.pi) - math.pi
        elif ch == "wheel_speeds":
            c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
            R = np.zeros((G, 3, 3))
            R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, s, -s, c, 1.0
            Hm = np.zeros((G, n, nx))
            Hm[:, :, 3:6] = np.einsum("ij,gjk->gik", Bt, R)
            e = y[None] - np.einsum("gij,gj->gi", Hm[:, :, 3:6], x[:, 3:6])
        else:
            continue
        rows_H.append(Hm[:, ok])
        res.append(e[:, ok])
        var.append(np.broadcast_to(v, ok.shape)[ok])
    if not rows_H:
        return x, P, np.zeros(G)
    Hm = np.concatenate(rows_H, axis=1)
    e = np.concatenate(res, axis=1)
    HP = Hm @ P
    R = np.broadcast_to(np.maximum(np.concatenate(var), 1e-18), e.shape)
    HPH = HP @ Hm.transpose(0, 2, 1)
    if huber is not None:
        # Huber's M-estimate: a reading whose innovation is beyond ``huber`` of its std counts
        # with its variance inflated by |z| / huber (its pull on the state bounded).
        R0 = R
        R = R0 * np.maximum(1.0, np.abs(e) / np.sqrt(np.diagonal(HPH, axis1=1, axis2=2) + R0) / huber)
    S = HPH + R[:, :, None] * np.eye(e.shape[1])[None]
    cf = np.linalg.cholesky(S)
    z = np.linalg.solve(cf, e[:, :, None])[:, :, 0]
    if huber is None:
        ll = -0.5 * np.sum(z * z, axis=1) - np.log(np.diagonal(cf, axis1=1, axis2=2)).sum(axis=1)
    else:  # the Huber likelihood at the nominal variances: the outliers do not choose the intensities
        zn = e / np.sqrt(np.diagonal(HPH, axis1=1, axis2=2) + R0)
        a = np.abs(zn)
        rho = np.where(a <= huber, 0.5 * zn * zn, huber * a - 0.5 * huber * huber)
        ll = -np.sum(rho, axis=1) - 0.5 * np.log(np.diagonal(HPH, axis1=1, axis2=2) + R0).sum(axis=1)
    Kg = np.linalg.solve(S, HP).transpose(0, 2, 1)
    x = x + np.einsum("gij,gj->gi", Kg, e)
    P = P - Kg @ HP
    return x, 0.5 * (P + P.transpose(0, 2, 1)), ll


def smooth(params: RobotParams, log: Log, huber: float | None = None, stds: dict | None = None,
           intensities: tuple[float, float] | None = None) -> Smoothed:
    """The smoothed states of ``log`` (kinematic model, the intensities by likelihood).

    Parameters
    ----------
    params : RobotParams
        The robot's geometry (wheel layout, radius); nothing else of it is used.
    log : Log
    huber : float, optional
        Robust to outliers: each reading's innovation beyond this many stds is down-weighted
        (Huber's M-estimate) and the intensities are chosen by the Huber likelihood.
    stds : dict, optional
        Channel -> noise std (per column) instead of the declared one (where finite): the
        levels ``noise="estimate"`` found.
    intensities : (float, float), optional
        ``(jerk, slip)`` to use instead of choosing them (one pass instead of the grid's).

    Returns
    -------
    Smoothed
    """
    reads = _readings(log, stds)
    if intensities is None:
        jj, ss = (a.ravel() for a in np.meshgrid(np.array(JERK_GRID), np.array(SLIP_GRID), indexing="ij"))
    else:
        jj, ss = np.array([float(intensities[0])]), np.array([float(intensities[1])])
    t = np.asarray(log.t, dtype=float)
    # A gap in the time stamps ends the motion the smoother can follow: what the robot did
    # during it is not in the log, so each part is smoothed on its own.
    edges = [0, *[k + 1 for k, _, _ in log.gaps()], log.rows]
    parts = [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]

    def part(a, b):
        return t[a:b], [(ch, v[a:b], var) for ch, v, var in reads]

    nx = 9 + params.n_wheels
    if len(parts) == 1 and log.rows * jj.size * nx * nx * 8 * 3 <= KEEP_BYTES:
        # One pass: every pair's filter kept, the backward pass on the likeliest.
        ll, (xs, Ps, xf, Pf) = _pass(params, t, log.channels, reads, jj, ss, backward=True, huber=huber)
    else:
        if jj.size > 1:
            ll = sum(_pass(params, *part(a, b)[:1], log.channels, part(a, b)[1], jj, ss, backward=False, huber=huber)[0] for a, b in parts)
            g = int(np.argmax(np.where(np.isfinite(ll), ll, -np.inf)))
            jj, ss, ll = jj[g:g + 1], ss[g:g + 1], ll[g:g + 1]
        else:
            ll = np.zeros(1)
        out = [_pass(params, *part(a, b)[:1], log.channels, part(a, b)[1], jj, ss, backward=True, huber=huber)[1] for a, b in parts]
        xs, Ps, xf, Pf = (np.concatenate([o[i] for o in out]) for i in range(4))
    b = int(np.argmax(np.where(np.isfinite(ll), ll, -np.inf)))
    j, s = float(jj[b]), float(ss[b])
    c, si = np.cos(xs[:, 2]), np.sin(xs[:, 2])
    twist = np.column_stack([c * xs[:, 3] + si * xs[:, 4], -si * xs[:, 3] + c * xs[:, 4], xs[:, 5]])
    out = Smoothed(twist=twist, pose=xs[:, 0:3].copy(), wheel_angles=xs[:, 9:].copy(), jerk=j, slip=s, cov=Ps)
    cf, sf = np.cos(xf[:, 2]), np.sin(xf[:, 2])
    out.filtered = Smoothed(twist=np.column_stack([cf * xf[:, 3] + sf * xf[:, 4], -sf * xf[:, 3] + cf * xf[:, 4], xf[:, 5]]),
                            pose=xf[:, 0:3].copy(), wheel_angles=xf[:, 9:].copy(), jerk=j, slip=s, cov=Pf)
    return out
