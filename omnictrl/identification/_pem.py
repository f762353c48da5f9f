"""The prediction-error method: the parameters that predict the log best a horizon ahead.

From the smoothed state at many starts (:mod:`._smoother`, every ``stride`` seconds), the model
predicts the log's channels over the next ``horizon`` seconds under the logged torques; the
residuals (measurement minus prediction, over each channel's noise std) of all these windows
are minimised over the parameters alone, by SciPy's bounded trust-region least squares
(``trf``) on the Gauss-Newton model (the windows' Jacobian from CasADi).

The initial states are not free: that is the difference to multiple shooting, whose free
segment states also absorb model error, so that its parameters fit the log but not the
prediction of the next one from a known state. They are not fixed either: a smoothed state is
off by its uncertainty (mm/s), and a fit that takes it as exact reads that error as dynamics
(an errors-in-variables bias: 5 % in the mass on a model-exact log). Each window's initial
state gets a correction ``delta`` with the smoother's covariance ``Sigma`` as its prior; the
corrections enter the prediction linearly (their sensitivities ride along with the
parameters'), so they are eliminated in closed form per window (variable projection): the fit
sees the residual ``[r0 + Jd delta*; Sigma^(-1/2) delta*]`` and its Jacobian in the parameters
projected on the complement of the corrections' columns.

Cross-validation (in :mod:`._pem_run`) chooses the horizon: the log's windows fall into
``folds`` blocks of time; each candidate horizon is fitted on all blocks but one and scored on
the one held back, always by the same yardstick (the prediction error ``score_horizon`` seconds
ahead), and the longest horizon within one standard error of the smallest held-back error
wins.
"""

from __future__ import annotations

import functools
import math
import os
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import RobotParams
from ._model import PARAMS, n_params, output_function, param_vector, state_size, step_function
from ._nlp import measurements
from ._smoother import Smoothed
from ._statistics import column_rms
from .log import GAP_FACTOR, Log

__all__ = ["Windows", "windows", "Fit", "fit", "score", "window_predictions", "LM_TOL"]

#: The least-squares solve stops when a step lowers the cost by less than this (relative), or
#: moves the parameters by less than this (relative).
LM_TOL = 1e-8
#: The same for the cross-validation's fits, which only rank the horizons: a relative change
#: of 1e-4 in the cost moves the held-out error by far less than the horizons differ.
CV_TOL = 1e-4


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
    compiled : bool
        Whether the window's step functions run compiled (C) or in the CasADi VM.
    Lam : numpy.ndarray, shape (W, ns, ns), optional
        Per window, ``Lam^T Lam`` is the inverse covariance of its initial state (the
        corrections' prior); None: the initial states are taken as exact.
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
    compiled: bool = False
    Lam: np.ndarray | None = None

    def subset(self, keep: np.ndarray) -> Windows:
        """The windows whose index is in ``keep`` (a boolean mask over the windows)."""
        keep = np.asarray(keep, bool)
        L = self.L
        rows = np.repeat(keep, L)
        steps = np.repeat(keep, L - 1)
        return Windows(self.log, L, self.starts[keep], self.S0[:, keep], self.TAU[:, steps], self.H[:, steps], self.Y[:, rows],
                       self.Wt[:, rows], self.channels, self.pose, self.substeps, self.compiled,
                       None if self.Lam is None else self.Lam[keep])

    @property
    def count(self) -> int:
        return int(self.starts.size)


def windows(params: RobotParams, log: Log, sm: Smoothed, horizon: float, stride: float, max_step: float,
            stds: dict | None = None, compiled: bool | None = None, correct: bool = True) -> Windows:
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
    compiled : bool, optional
        Run the predictions compiled to C; by default when a C compiler is found.
    correct : bool
        Give each window's initial state a correction with the smoother's covariance as its
        prior (when the smoother has one).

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
    # Only the channels with a weight are predicted (a channel of infinite std, the wheels'
    # with channels="body", adds nothing to the fit but its sensitivities' cost).
    channels, rows, r0 = [], [], 0
    for ch in log.channels:
        k = _rows(log, ch)
        if stds is None or ch not in stds or np.isfinite(np.asarray(stds[ch], dtype=float)).any():
            channels.append(ch)
            rows.extend(range(r0, r0 + k))
        r0 += k
    Y, Wt = Y[rows], Wt[rows]
    tau = np.asarray(log.tau).T
    h = np.diff(log.t)[None, :]
    sel = (starts[:, None] + np.arange(L)[None, :]).ravel()
    sel1 = (starts[:, None] + np.arange(L - 1)[None, :]).ravel()
    src = sm.filtered if (START == "filtered" and sm.filtered is not None) else sm
    S0 = np.column_stack([src.state(int(a), pose) for a in starts]) if starts.size else np.zeros((state_size(log.n, pose), 0))
    hh = np.diff(log.t)
    hh = hh[hh <= GAP_FACTOR * dt]
    sub = max(1, math.ceil(float(np.max(hh, initial=dt)) / max_step - 1e-9))
    cc = _compiler() if compiled is None else compiled
    Lam = None
    if correct and sm.cov is not None:
        Lam = np.array([_root_information(src.state_cov(int(a), pose)) for a in starts]).reshape(starts.size, S0.shape[0], S0.shape[0])
    return Windows(log, L, starts, S0, tau[:, sel1], h[:, sel1], Y[:, sel], Wt[:, sel], tuple(channels), pose, sub, cc, Lam)


def _root_information(cov: np.ndarray) -> np.ndarray:
    """``Lam`` with ``Lam^T Lam = cov^-1`` (the covariance regularised by 1e-12 of its scale)."""
    c = 0.5 * (cov + cov.T) + np.eye(cov.shape[0]) * (1e-12 * max(float(np.max(np.diag(cov))), 1e-30))
    return np.linalg.cholesky(np.linalg.inv(c)).T


@functools.lru_cache(maxsize=16)
def _step_functions(geom: RobotParams, pose: bool, channels: tuple[str, ...], substeps: int, npar: int, jac: bool,
                    compiled: bool) -> tuple[ca.Function, ca.Function]:
    """One step of a window and its outputs, with ``jac`` carrying the forward sensitivities.

    ``(z, tau, h, P) -> z_next`` and ``(z) -> y``, where ``z`` is the state ``s`` or, with
    ``jac``, ``[s; vec(S)]``, ``S = ds/d(s0, P)`` (``ns x (ns + npar)``, propagated by the
    step's Jacobians: ``S' = ds'/ds S + [0, ds'/dP]``) and ``y`` is ``[y; vec(dy/ds S)]``. Compiled to C (the
    verified disk cache of :mod:`omnictrl.codegen`) when ``compiled``: about 7x faster than
    the CasADi VM here.
    """
    F = step_function(geom, pose, substeps, npar=npar)
    g = output_function(geom, pose, channels)
    ns = state_size(geom.n_wheels, pose)
    st = ca.SX.sym("s", ns)
    tau = ca.SX.sym("tau", geom.n_wheels)
    h = ca.SX.sym("h")
    P = ca.SX.sym("P", npar)
    sn, y = F(st, tau, h, P), g(st)
    tag = "sens" if jac else "value"  # the cache's key is the Function itself, not its name
    if jac:
        Sd = ca.SX.sym("Sd", ns, ns + npar)
        z = ca.vertcat(st, ca.vec(Sd))
        dP = ca.horzcat(ca.SX.zeros(ns, ns), ca.jacobian(sn, P))
        step = ca.Function(f"pem_step_{tag}", [z, tau, h, P], [ca.vertcat(sn, ca.vec(ca.jacobian(sn, st) @ Sd + dP))])
        out = ca.Function(f"pem_out_{tag}", [z], [ca.vertcat(y, ca.vec(ca.jacobian(y, st) @ Sd))])
    else:
        step = ca.Function(f"pem_step_{tag}", [st, tau, h, P], [sn])
        out = ca.Function(f"pem_out_{tag}", [st], [y])
    if compiled:
        from ..codegen import compile_function

        step, out = compile_function(step), compile_function(out)
    return step, out


def _compiler() -> bool:
    """Whether a C compiler is there to compile the step functions."""
    from ..codegen import find_compiler

    return find_compiler()[0] is not None


@functools.lru_cache(maxsize=128)
def _mapped(geom: RobotParams, pose: bool, channels: tuple[str, ...], L: int, substeps: int, npar: int, jac: bool, W: int,
            compiled: bool) -> ca.Function:
    """``(S0[ns x W], TAU[n x W (L-1)], H[1 x W (L-1)], P) -> Z[(ny (1 + ns + npar)) x W L]``:
    the outputs of ``W`` windows of ``L`` rows (with ``jac`` their sensitivities to the initial
    state and the parameters below them), on
    :data:`THREADS` threads."""
    step, out = _step_functions(geom, pose, channels, substeps, npar, jac, compiled)
    ns = state_size(geom.n_wheels, pose)
    s0 = ca.MX.sym("s0", ns)
    TAU = ca.MX.sym("TAU", geom.n_wheels, L - 1)
    H = ca.MX.sym("H", 1, L - 1)
    P = ca.MX.sym("P", npar)
    z0 = ca.vertcat(s0, ca.vec(ca.horzcat(ca.DM.eye(ns), ca.DM.zeros(ns, npar)))) if jac else s0
    Z = ca.horzcat(z0, step.mapaccum("pem_roll", L - 1)(z0, TAU, H, P))
    f = ca.Function("pem_window", [s0, TAU, H, P], [out.map(L)(Z)], ["s0", "TAU", "H", "P"], ["Y"])
    return f.map(W, "thread", min(THREADS, W)) if W > 1 else f


#: Threads a map over the windows runs on (the machine's cores, at most 4).
THREADS = max(1, min(4, os.cpu_count() or 1))


def _evaluate(params: RobotParams, ws: Windows, P: np.ndarray, jac: bool = True):
    """Predictions of every window (``(ny, W L)``) and, with ``jac``, their derivatives
    ``(W, L ny, ns + npar)`` in the initial state and the parameters (rows in the order of
    ``vec`` of a window's ``ny x L`` block)."""
    from ._model import geometry

    W, npar, ns = ws.count, P.size, ws.S0.shape[0]
    Fm = _mapped(geometry(params), ws.pose, ws.channels, ws.L, ws.substeps, npar, jac, W, ws.compiled)
    Z = Fm(ws.S0, ws.TAU, ws.H, P).full()
    if not jac:
        return Z, None
    nd = ns + npar
    ny = Z.shape[0] // (1 + nd)
    # Z[ny:] holds vec(dy/dd) per column (ny x nd, column-major): row j ny + i is dy_i/dd_j.
    D = Z[ny:].reshape(nd, ny, W, ws.L).transpose(2, 3, 1, 0).reshape(W, ws.L * ny, nd)
    return Z[:ny], D


def _per_window(ws: Windows, a: np.ndarray) -> np.ndarray:
    """``(ny, W L)`` -> ``(W, L ny)``: each window's block as ``vec`` (column-major)."""
    ny = a.shape[0]
    return a.reshape(ny, ws.count, ws.L).transpose(1, 2, 0).reshape(ws.count, ws.L * ny)


def _projected(params: RobotParams, ws: Windows, P: np.ndarray, idx, pscale):
    """The whitened residuals of one log's windows with their initial states corrected
    (eliminated in closed form; none without ``ws.Lam``), their Jacobian in the scaled
    estimated parameters, and the corrected measurement residuals ``(W, L ny)`` (unwhitened).

    Per window, with ``r0`` the residual from the smoothed state, ``Jd`` and ``Jp`` its
    derivatives in the state correction and the parameters: ``A = [Jd; Lam]``, ``b = [r0; 0]``;
    the correction ``delta* = -(A^T A)^-1 A^T b`` and the residual ``(I - Q Q^T) b`` with ``Q``
    an orthonormal basis of ``A``'s columns; the Jacobian ``(I - Q Q^T) [Jp; 0]``.
    """
    Yh, D = _evaluate(params, ws, P)
    ns = ws.S0.shape[0]
    w = _per_window(ws, ws.Wt)
    r0 = w * _per_window(ws, ws.Y - Yh)
    Jp = -(w[:, :, None] * D[:, :, ns:][:, :, idx]) * pscale[None, None, :]
    if ws.Lam is None:
        return r0.ravel(), Jp.reshape(-1, len(idx)), np.where(w > 0, r0 / np.where(w > 0, w, 1.0), 0.0)
    Jd = -(w[:, :, None] * D[:, :, :ns])
    A = np.concatenate([Jd, ws.Lam], axis=1)
    b = np.concatenate([r0, np.zeros((ws.count, ns))], axis=1)
    Jb = np.concatenate([Jp, np.zeros((ws.count, ns, len(idx)))], axis=1)
    Q, _ = np.linalg.qr(A)
    rr = b - np.einsum("wij,wj->wi", Q, np.einsum("wij,wi->wj", Q, b))
    JJ = Jb - Q @ (Q.transpose(0, 2, 1) @ Jb)
    m = r0.shape[1]
    corrected = np.where(w > 0, rr[:, :m] / np.where(w > 0, w, 1.0), 0.0)
    return rr.ravel(), JJ.reshape(-1, len(idx)), corrected


def _residuals(params, wss, P, idx, pscale):
    """Whitened residuals of all windows (their initial states corrected) and their Jacobian
    in the scaled estimated parameters."""
    es, Js = [], []
    for ws in wss:
        e, J, _ = _projected(params, ws, P, idx, pscale)
        es.append(e)
        Js.append(J)
    return (np.concatenate(es) if es else np.zeros(0)), (np.vstack(Js) if Js else np.zeros((0, len(idx))))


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


class NotFinite(ArithmeticError):
    """The model's prediction is not finite where a fit starts (NaN, an overflow)."""


class _TimeUp(Exception):
    """The fit's time limit passed inside a residual evaluation."""


#: Re-weighting rounds of the Huber loss at most (each a least-squares fit, warm-started).
HUBER_ROUNDS = 5


def fit(params: RobotParams, wss: list[Windows], est: tuple[str, ...], P0: np.ndarray, pscale: np.ndarray, lb: np.ndarray,
        ub: np.ndarray, *, max_iter: int, time_limit: float, start: np.ndarray | None = None, tol: float = LM_TOL,
        huber: float | None = None) -> Fit:
    """Bounded trust-region least squares (SciPy's ``trf``, Gauss-Newton steps with the
    windows' CasADi Jacobian) on the whitened residuals over the estimated parameters (scaled
    by ``pscale``), from the prior (or ``start``, scaled); at most ``max_iter`` residual
    evaluations per least-squares solve and ``time_limit`` seconds in all (then the best point
    so far); ``tol``: SciPy's ``ftol``, ``xtol`` and ``gtol``.

    ``huber``: Huber's loss with this threshold (noise stds) by iteratively re-weighted least
    squares: each sample's weight ``min(1, huber / |z|)`` from its residual ``z`` with the
    initial states corrected, up to :data:`HUBER_ROUNDS` solves until no weight moves by 1e-3.
    (Re-weighting, not SciPy's robust loss: the corrections are eliminated by least squares, so
    a loss applied after the elimination would let an outlier pull its window's correction.)
    """
    t0 = time.perf_counter()
    idx = [PARAMS.index(nm) for nm in est]
    ps = pscale[idx]
    q = np.clip(P0[idx] / ps if start is None else start, lb, ub)
    use, weights, total = wss, None, 0
    for _ in range(HUBER_ROUNDS if huber is not None else 1):
        f = _solve(params, use, idx, P0, ps, lb, ub, q, max_iter, time_limit - (time.perf_counter() - t0), tol)
        q, total = f.q, total + max(f.iterations, 0)
        if huber is None or f.status == "time_limit":
            break
        new = [_huber_weights(params, ws, f.P, idx, ps, huber) for ws in wss]
        if weights is not None and all(np.max(np.abs(a - b), initial=0.0) < 1e-3 for a, b in zip(new, weights, strict=True)):
            break
        weights = new
        use = [Windows(**{**ws.__dict__, "Wt": ws.Wt * np.sqrt(w)}) for ws, w in zip(wss, weights, strict=True)]
    f.iterations, f.wall, f.pscale = (total if f.iterations >= 0 else -1), time.perf_counter() - t0, pscale
    return f


def _huber_weights(params: RobotParams, ws: Windows, P: np.ndarray, idx, ps, huber: float) -> np.ndarray:
    """Per sample ``(ny, W L)``: Huber's weight ``min(1, huber / |z|)`` at the whitened residual
    ``z`` with the initial states corrected (1 where nothing is measured)."""
    _, _, r = _projected(params, ws, P, idx, ps)
    ny = ws.Y.shape[0]
    z = np.abs(r.reshape(ws.count, ws.L, ny).transpose(2, 0, 1).reshape(ny, ws.count * ws.L) * ws.Wt)
    return np.where(z > huber, huber / np.maximum(z, 1e-300), 1.0)


def _solve(params, wss, idx, P0, ps, lb, ub, q0, max_iter, time_limit, tol) -> Fit:
    """One bounded least-squares solve of :func:`fit`."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()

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

    if not np.isfinite(both(q0)[0]).all():
        raise NotFinite
    status = "converged"
    try:
        r = least_squares(lambda q: both(q)[0], q0, jac=lambda q: both(q)[1], bounds=(lb, ub), method="trf", x_scale="jac",
                          ftol=tol, xtol=tol, gtol=tol, max_nfev=max_iter)
        q, nfev = r.x, int(r.njev)
        if r.status == 0:
            status = "max_iter"
    except _TimeUp:
        q, nfev, status = best["q"], -1, "time_limit"
    e, J = both(q) if cache.get("key") == q.tobytes() else _residuals(params, wss, full(q), idx, ps)
    return Fit(full(q), q, e, J, nfev, status, time.perf_counter() - t0, lb, ub, np.array(ps))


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


#: Where the windows' initial states and their prior come from: "smoothed" (all the log's
#: readings) or "filtered" (the readings up to the window's start only).
START = "smoothed"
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
        ny = ws.Y.shape[0]
        _, _, r = _projected(params, ws, P, [0], np.ones(1))  # the corrected residuals
        r = r.reshape(ws.count * ws.L, ny).T
        ok = _per_window(ws, (ws.Wt > 0).astype(float)).reshape(ws.count * ws.L, ny).T > 0
        rms = column_rms(np.where(ok, r, np.nan))
        row, mine = 0, {ch: np.asarray(fl[ch], dtype=float) for ch in ws.log.channels if ch not in ws.channels}
        for ch in ws.channels:
            k = int(np.asarray(ws.log.std(ch)).size)
            mine[ch] = np.maximum(np.asarray(ws.log.std(ch), float), np.where(np.isfinite(fl[ch]), rms[row:row + k], np.inf))
            row += k
        out.append(mine)
    return out
