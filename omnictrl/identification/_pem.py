"""The prediction-error method: the parameters that predict the log best a horizon ahead.

From the smoothed state at many starts (:mod:`._smoother`, every ``stride`` seconds), the model
predicts the log's channels over the next ``horizon`` seconds under the logged torques; the
residuals (measurement minus prediction, over each channel's noise std) of all these windows
are minimised over the parameters alone, by a bounded Levenberg-Marquardt on the Gauss-Newton
model (the windows' Jacobian from CasADi). No initial state is a decision variable: that is
the difference to multiple shooting, whose free segment states also absorb model error, so that
its parameters fit the log but not the prediction of the next one from a known state.

Cross-validation (:func:`cross_validate`) chooses the horizon: the log's windows fall into
``folds`` blocks of time; each candidate horizon is fitted on all blocks but one and scored on
the one held back, always by the same yardstick (the prediction error ``score_horizon`` seconds
ahead), and the horizon with the smallest held-back error wins.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import RobotParams
from ._model import PARAMS, n_params, param_vector, segment_function, state_size
from ._smoother import Smoothed
from .log import GAP_FACTOR, Log

__all__ = ["Windows", "windows", "Fit", "fit", "score", "window_predictions", "LM_TOL"]

#: The least-squares solve stops when a step lowers the cost by less than this (relative), or
#: moves the parameters by less than this (relative).
LM_TOL = 1e-8


@dataclass
class Windows:
    """One log's prediction windows of ``L`` rows.

    Attributes
    ----------
    log : Log
    L : int
        Rows per window (``horizon / period + 1``).
    starts : numpy.ndarray of int
        The windows' first rows.
    S0 : numpy.ndarray, shape (ns, W)
        The smoothed state at each start.
    TAU, H : numpy.ndarray
        Torques ``(n, W (L - 1))`` and intervals ``(1, W (L - 1))``, window after window.
    Y, Wt : numpy.ndarray, shape (ny, W L)
        Measurements (NaN made 0) and weights ``1 / std`` (0 where missing).
    channels : tuple of str
    pose : bool
    substeps : int
    """

    log: Log
    L: int
    starts: np.ndarray
    S0: np.ndarray
    TAU: np.ndarray
    H: np.ndarray
    Y: np.ndarray
    Wt: np.ndarray
    channels: tuple[str, ...]
    pose: bool
    substeps: int

    def subset(self, keep: np.ndarray) -> Windows:
        """The windows whose index is in ``keep`` (a boolean mask over the windows)."""
        keep = np.asarray(keep, bool)
        L = self.L
        rows = np.repeat(keep, L)
        steps = np.repeat(keep, L - 1)
        return Windows(self.log, L, self.starts[keep], self.S0[:, keep], self.TAU[:, steps], self.H[:, steps], self.Y[:, rows],
                       self.Wt[:, rows], self.channels, self.pose, self.substeps)

    @property
    def count(self) -> int:
        return int(self.starts.size)


def measurements(log: Log, stds: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The log's channels stacked ``(ny, K)`` (NaN made 0; the pose's heading unwrapped) and
    their weights ``1 / std`` (``stds[channel]`` where given, else the declared std)."""
    Ys, Ws = [], []
    K = log.rows
    for ch in log.channels:
        a = np.asarray(getattr(log, ch), dtype=float).reshape(K, -1).T.copy()
        if ch == "pose":
            ok = np.isfinite(a[2])
            if ok.any():
                a[2, ok] = np.unwrap(a[2, ok])
        sd = log.std(ch) if stds is None or ch not in stds else np.asarray(stds[ch], dtype=float)
        Ws.append(np.where(np.isfinite(a), 1.0 / sd[:, None], 0.0))
        Ys.append(np.where(np.isfinite(a), a, 0.0))
    return np.vstack(Ys), np.vstack(Ws)


def windows(params: RobotParams, log: Log, sm: Smoothed, horizon: float, stride: float, max_step: float,
            stds: dict | None = None) -> Windows:
    """The windows of ``horizon`` seconds starting every ``stride`` seconds, none across a gap.

    Parameters
    ----------
    params : RobotParams
        The prior (its geometry).
    log : Log
    sm : Smoothed
        The log's smoothed states (the windows' initial states).
    horizon, stride : float
        Seconds.
    max_step : float
        Longest RK4 step (s).
    stds : dict, optional
        Channel -> noise std overriding the declared one.

    Returns
    -------
    Windows
    """
    dt = log.period
    L = max(2, int(round(horizon / dt)) + 1)
    step = max(1, int(round(stride / dt)))
    pose = "pose" in log.channels
    edges = [0, *[k + 1 for k, _, _ in log.gaps()], log.rows]
    starts = [a for a0, a1 in zip(edges[:-1], edges[1:], strict=True) for a in range(a0, a1 - L + 1, step)]
    starts = np.array(starts, dtype=int)
    Y, Wt = measurements(log, stds)
    tau = np.asarray(log.tau).T
    h = np.diff(log.t)[None, :]
    sel = (starts[:, None] + np.arange(L)[None, :]).ravel()
    sel1 = (starts[:, None] + np.arange(L - 1)[None, :]).ravel()
    S0 = np.column_stack([sm.state(int(a), pose) for a in starts]) if starts.size else np.zeros((state_size(log.n, pose), 0))
    hh = np.diff(log.t)
    hh = hh[hh <= GAP_FACTOR * dt]
    sub = max(1, math.ceil(float(np.max(hh, initial=dt)) / max_step - 1e-9))
    return Windows(log, L, starts, S0, tau[:, sel1], h[:, sel1], Y[:, sel], Wt[:, sel], log.channels, pose, sub)


@functools.lru_cache(maxsize=32)
def _window_function(geom: RobotParams, pose: bool, channels: tuple[str, ...], L: int, substeps: int, npar: int) -> ca.Function:
    """``(s0, TAU, H, P) -> (Y[ny x L], dY/dP[ny L x npar])`` of one window."""
    seg = segment_function(geom, pose, channels, L, substeps, npar=npar)
    n = geom.n_wheels
    s0 = ca.SX.sym("s0", state_size(n, pose))
    TAU = ca.SX.sym("TAU", n, L - 1)
    H = ca.SX.sym("H", 1, L - 1)
    P = ca.SX.sym("P", npar)
    Y = seg(s0, TAU, H, P)
    return ca.Function("pem_window", [s0, TAU, H, P], [Y, ca.jacobian(ca.vec(Y), P)], ["s0", "TAU", "H", "P"], ["Y", "dY"])


def _evaluate(params: RobotParams, ws: Windows, P: np.ndarray, jac: bool = True):
    """Predictions of every window (``(ny, W L)``) and, with ``jac``, their derivative in the
    parameters ``(ny W L, npar)`` (rows in the order of ``vec`` window after window)."""
    from ._model import geometry

    f = _window_function(geometry(params), ws.pose, ws.channels, ws.L, ws.substeps, P.size)
    W = ws.count
    Fm = f.map(W) if W > 1 else f
    Yh, dY = Fm(ws.S0, ws.TAU, ws.H, P)
    Yh = np.asarray(Yh)
    if not jac:
        return Yh, None
    dY = np.asarray(dY)  # (ny L, W npar): each window's block side by side
    ny = Yh.shape[0]
    dY = dY.reshape(ny * ws.L, W, P.size).transpose(1, 0, 2).reshape(W * ny * ws.L, P.size)
    return Yh, dY


def _residuals(params, wss, P, idx, pscale, jac=True):
    """Whitened residuals of all windows, and their Jacobian in the scaled estimated parameters."""
    es, Js = [], []
    for ws in wss:
        Yh, dY = _evaluate(params, ws, P, jac)
        e = ws.Wt * (ws.Y - Yh)
        es.append(e.ravel(order="F"))
        if jac:
            w = ws.Wt.ravel(order="F")
            # vec(Y) of one window is column-major (ny x L); window blocks follow each other.
            Js.append(-(w[:, None] * dY[:, idx]) * pscale[None, :])
    e = np.concatenate(es) if es else np.zeros(0)
    return e, (np.vstack(Js) if jac and Js else None)


@dataclass
class Fit:
    """A prediction-error fit: the full parameter vector and how the solve ended."""

    P: np.ndarray
    q: np.ndarray
    e: np.ndarray
    J: np.ndarray
    iterations: int
    status: str  # "converged", "max_iter", "time_limit"
    wall: float
    lb: np.ndarray
    ub: np.ndarray
    pscale: np.ndarray


class _TimeUp(Exception):
    """The fit's time limit passed inside a residual evaluation."""


def fit(params: RobotParams, wss: list[Windows], est: tuple[str, ...], P0: np.ndarray, pscale: np.ndarray, lb: np.ndarray,
        ub: np.ndarray, *, max_iter: int, time_limit: float, start: np.ndarray | None = None) -> Fit:
    """Bounded trust-region least squares (SciPy's ``trf``, Gauss-Newton steps with the
    windows' CasADi Jacobian) on the whitened residuals over the estimated parameters (scaled
    by ``pscale``), from the prior (or ``start``, scaled); at most ``max_iter`` Jacobians and
    ``time_limit`` seconds (then the best point so far)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    idx = [PARAMS.index(nm) for nm in est]
    ps = pscale[idx]
    q0 = np.clip(P0[idx] / ps if start is None else start, lb, ub)

    def full(qq):
        P = P0.copy()
        P[idx] = qq * ps
        return P

    cache: dict = {}
    best = {"cost": math.inf, "q": q0}

    def both(q):
        key = q.tobytes()
        if cache.get("key") != key:
            if time.perf_counter() - t0 > time_limit:
                raise _TimeUp
            e, J = _residuals(params, wss, full(q), idx, ps)
            cache.update(key=key, e=e, J=J)
            c = float(e @ e)
            if math.isfinite(c) and c < best["cost"]:
                best.update(cost=c, q=q.copy())
        return cache["e"], cache["J"]

    status = "converged"
    try:
        r = least_squares(lambda q: both(q)[0], q0, jac=lambda q: both(q)[1], bounds=(lb, ub), method="trf", x_scale="jac",
                          ftol=LM_TOL, xtol=LM_TOL, gtol=LM_TOL, max_nfev=max_iter)
        q, nfev = r.x, int(r.nfev)
        if r.status == 0:
            status = "max_iter"
    except _TimeUp:
        q, nfev, status = best["q"], -1, "time_limit"
    e, J = both(q) if cache.get("key") == q.tobytes() else _residuals(params, wss, full(q), idx, ps)
    return Fit(full(q), q, e, J, nfev, status, time.perf_counter() - t0, lb, ub, pscale)


def score(params: RobotParams, wss: list[Windows], P: np.ndarray) -> float:
    """The yardstick of the cross-validation: the RMS position error (m) of the windows'
    predictions at the pose fixes in them, or, for logs without a pose, the RMS whitened
    residual of all channels."""
    num = den = 0.0
    for ws in wss:
        Yh, _ = _evaluate(params, ws, P, jac=False)
        if ws.pose:
            r0 = sum(_rows(ws.log, ch) for ch in ws.channels[:ws.channels.index("pose")])
            sl = slice(r0, r0 + 2)
            ok = ws.Wt[sl] > 0
            err = np.where(ok, ws.Y[sl] - Yh[sl], 0.0)
            num += float(np.sum(err**2))
            den += float(ok[0].sum())
        else:
            e = ws.Wt * (ws.Y - Yh)
            num += float(np.sum(e**2))
            den += float(np.count_nonzero(ws.Wt))
    return math.sqrt(num / den) if den > 0 else math.nan


def _rows(log: Log, ch: str) -> int:
    return int(np.asarray(log.std(ch)).size)


def window_predictions(params: RobotParams, log: Log, sm: Smoothed, horizon: float, max_step: float, P: np.ndarray) -> dict:
    """The log predicted window after window (non-overlapping windows of ``horizon``, each from
    the smoothed state at its start): the ``predictions`` entry of an Identification."""
    ws = windows(params, log, sm, horizon, horizon, max_step)
    Y, Wt = measurements(log)
    Yhat = np.full_like(Y, np.nan)
    Yh, _ = _evaluate(params, ws, P, jac=False) if ws.count else (np.zeros((Y.shape[0], 0)), None)
    for j, a in enumerate(ws.starts):
        Yhat[:, a:a + ws.L] = Yh[:, j * ws.L:(j + 1) * ws.L]
    return {"log": log, "channels": log.channels, "t": np.asarray(log.t), "y": np.where(Wt > 0, Y, np.nan), "yhat": Yhat,
            "starts": [int(a) for a in ws.starts]}


def full_vector(params: RobotParams, est: tuple[str, ...]) -> np.ndarray:
    """The prior's parameter vector (its length from :func:`n_params`)."""
    return param_vector(params, n_params(params, est))


#: Horizons ``horizon="auto"`` chooses from by cross-validation (s).
HORIZONS = (0.5, 1.0, 2.0)
#: The channels a prediction-error fit scores when the log has a pose: the body's motion. The
#: wheel angles and speeds follow the wheels, which slip: a model without slip fitted to them
#: learns the slip as friction and inertia (measured: docs/identification.rst). Their
#: information is in the smoothed initial states.
BODY_CHANNELS = ("pose", "gyro")


def fit_weights(log: Log, stds: dict | None, channels: str) -> dict:
    """The noise stds that weight the fit: ``stds`` (or the declared ones), with the wheel
    channels given no weight (an infinite std) when ``channels == "body"`` and the log has a
    pose."""
    out = {ch: (np.asarray(stds[ch], float) if stds is not None and ch in stds else np.asarray(log.std(ch), float)) for ch in log.channels}
    if channels == "body" and "pose" in log.channels:
        for ch in log.channels:
            if ch not in BODY_CHANNELS:
                out[ch] = np.full_like(out[ch], np.inf)
    return out


def folds_of(wss: list[Windows], folds: int) -> list[np.ndarray]:
    """Per log, each window's fold: contiguous blocks of time, ``folds`` of them per log."""
    out = []
    for ws in wss:
        T = ws.log.t[-1] - ws.log.t[0]
        t0 = np.asarray(ws.log.t)[ws.starts] - ws.log.t[0]
        out.append(np.minimum((t0 / max(T, 1e-12) * folds).astype(int), folds - 1))
    return out


def residual_levels(params: RobotParams, wss: list[Windows], P: np.ndarray, floor: list[dict]) -> list[dict]:
    """Per log, channel -> the fit's residual RMS per column (never below ``floor``): the
    maximum-likelihood noise levels (``noise="estimate"``)."""
    out = []
    for ws, fl in zip(wss, floor, strict=True):
        Yh, _ = _evaluate(params, ws, P, jac=False)
        r = ws.Y - Yh
        ok = ws.Wt > 0
        rms = np.sqrt(np.where(ok, r, 0.0) ** 2 @ np.ones(r.shape[1]) / np.maximum(ok.sum(axis=1), 1))
        row, mine = 0, {}
        for ch in ws.channels:
            k = int(np.asarray(ws.log.std(ch)).size)
            mine[ch] = np.maximum(np.asarray(ws.log.std(ch), float), np.where(np.isfinite(fl[ch]), rms[row:row + k], np.inf))
            row += k
        out.append(mine)
    return out
