"""Parameter identification: weighted least squares on the CasADi model over one or more logs.

The unknowns are the chosen physical parameters (any of ``m``, ``Iz``, ``J``, ``friction``,
``yaw_damping`` and, with ``coulomb=True``, a smoothed Coulomb wheel friction) and, for every segment of every log,
the state at the segment's first row (body twist, wheel angles, and the pose when the log has
one). ``method="multiple-shooting"`` cuts each log into segments of ``segment`` seconds, each
predicted from its own free initial state (slow drift of an unmodelled effect cannot pile up
over a long log); ``"simulation-error"`` predicts each whole log from one initial state. The
residuals are the measurements minus the predictions, each divided by its channel's noise
standard deviation (:meth:`Log.std`); the loss is their sum of squares (``"l2"``) or a smooth
Huber loss (``"huber"``, outliers count linearly beyond ``huber`` standard deviations).

A log is split at gaps in its time stamps (each part from its own initial state, as a segment).

IPOPT solves it within bounds from physics (m, Iz > 0; J, friction, coulomb, yaw_damping >= 0) and is bounded in
iterations and wall time; its Hessian is the Gauss-Newton one ``J^T J`` (exact at a zero
residual, and the Fisher information of the estimate; with the Huber loss ``J^T rho'' J``,
after at most 25 reweighted-least-squares iterations from the prior, whose steps stay sensible
where the loss's curvature vanishes). The parameters' covariance is that
information's inverse (the nuisance initial states eliminated) times the residual variance.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .. import validation as V
from ..errors import ConfigError, SolverFailed
from ..model import OmniRobot
from ..ocp import solver_options
from ..params import RobotParams
from ._model import PARAMS, n_params, param_vector, segment_function, state_size
from .log import GAP_FACTOR, Log, rate_scale
from .result import CHANNEL_UNITS as CHANNEL_UNITS  # re-exported (defined here before)
from .result import Z95, Identification

__all__ = ["identify", "Identification", "IdentificationInterrupted", "ESTIMABLE", "Z95"]

#: Long steps report here (the CLI shows this logger on stderr).
_progress = logging.getLogger("omnictrl.progress")

#: Parameters ``identify`` can estimate (``coulomb`` through ``coulomb=True``).
ESTIMABLE = ("m", "Iz", "J", "friction", "yaw_damping")

#: Scale of each parameter when its prior value is zero or tiny (its unit).
_FLOOR = {"m": 1e-3, "Iz": 1e-5, "J": 1e-5, "friction": 1e-3, "coulomb": 1e-3, "yaw_damping": 1e-3}

#: The Huber loss's first phase (reweighted least squares): its tolerance and iteration limit.
HUBER_START_TOL = 1e-3
HUBER_START_ITER = 25
#: Longest median sample period of a log (s): the dynamics change within a second, and a
#: longer period is almost always a time column in the wrong unit (milliseconds read as s).
MAX_PERIOD = 0.5
#: A log's torques, wheel speeds or wheel-angle rates beyond this many times the prior's limits
#: (``tau_max``, ``omega_max``) are refused: no robot near the prior gives them (a torque column
#: in mN m read as N m is 1000x), and the model's prediction would overflow.
PLAUSIBLE = 100.0
#: ``noise="estimate"``: at most this many re-weighted solves; they stop when no channel's
#: estimated noise std moves by more than ``NOISE_RTOL`` (relative).
NOISE_ITER = 4
NOISE_RTOL = 0.05

_SOLVERS: OrderedDict[tuple, tuple] = OrderedDict()
_MAX_SOLVERS = 8


@dataclass
class _LogData:
    log: Log
    channels: tuple[str, ...]
    pose: bool
    ns: int
    ny: int
    groups: list[tuple[int, list[int]]]  # (length L, segment start rows)
    Y: np.ndarray  # (ny, K) measured, NaN -> 0
    W: np.ndarray  # (ny, K) weights 1/std, 0 where missing
    guess: np.ndarray  # (ns, S) initial state guesses, segment order of groups
    sscale: np.ndarray  # (ns,)


def _segments(K: int, L: int | None, breaks: Sequence[int] = ()) -> list[tuple[int, int]]:
    """Segments ``(start, length)`` of ``L`` rows (None: as long as possible) covering
    ``0..K-1`` and never across a break (a row that starts a new stretch after a gap); in each
    stretch the remainder joins its last segment."""
    segs: list[tuple[int, int]] = []
    edges = [0, *breaks, K]
    for a0, a1 in zip(edges[:-1], edges[1:], strict=True):
        n = a1 - a0
        Lr = n if L is None else min(L, n)
        S = max(1, n // Lr)
        part = [(a0 + j * Lr, Lr) for j in range(S)]
        a, _ = part[-1]
        part[-1] = (a, a1 - a)
        segs += part
    return segs


def _prepare(params: RobotParams, log: Log, L: int | None, std: dict | None = None) -> _LogData:
    """A log's measurements, weights (``1 / std``: ``std[channel]`` where given, else the
    log's declared noise), segments and initial guesses."""
    channels = log.channels
    pose = "pose" in channels
    n, K = log.n, log.rows
    ns = state_size(n, pose)
    Ys, Ws = [], []
    for ch in channels:
        a = getattr(log, ch)
        a = a.reshape(K, -1).T.copy()
        if ch == "pose":
            ok = np.isfinite(a[2])
            if ok.any():
                ph = a[2, ok]
                a[2, ok] = np.unwrap(ph)
        sd = log.std(ch) if std is None or ch not in std else np.asarray(std[ch], dtype=float)
        w = np.where(np.isfinite(a), 1.0 / sd[:, None], 0.0)
        Ys.append(np.where(np.isfinite(a), a, 0.0))
        Ws.append(w)
    Y, W = np.vstack(Ys), np.vstack(Ws)
    segs = _segments(K, L, [k + 1 for k, _, _ in log.gaps()])
    by_len: dict[int, list[int]] = {}
    for a, ln in segs:
        by_len.setdefault(ln, []).append(a)
    groups = sorted(by_len.items())
    # Initial guesses: wheel angles as measured, twist from the wheel-angle differences.
    th = np.asarray(log.wheel_angles)
    thd = np.gradient(th, log.t, axis=0)
    if log.wheel_speeds is not None:
        ws = log.wheel_speeds
        thd = np.where(np.isfinite(ws), ws, thd)
    Bt = params.A.T / params.r
    nu = np.linalg.lstsq(Bt, thd.T, rcond=None)[0]  # (3, K)
    if log.gyro is not None:
        nu[2] = np.where(np.isfinite(log.gyro), log.gyro, nu[2])
    cols = []
    for _ln, starts in groups:
        for a in starts:
            s = [nu[:, a], th[a]]
            if pose:
                P = np.asarray(log.pose)
                ok = np.flatnonzero(np.isfinite(P[:, 0]))
                j = ok[np.argmin(np.abs(ok - a))] if ok.size else None
                s.append(np.zeros(3) if j is None else Y[-3:, j])
            cols.append(np.concatenate(s))
    guess = np.column_stack(cols)
    sscale = np.concatenate([[0.05, 0.05, 0.1], np.full(n, 0.01)] + ([np.full(3, 0.01)] if pose else []))
    return _LogData(log, channels, pose, ns, Y.shape[0], groups, Y, W, guess, sscale)


def _structure_key(params: RobotParams, data: Sequence[_LogData], est: tuple[str, ...], loss: str, delta: float, substeps: Sequence[int], opts: tuple) -> tuple:
    wl = tuple((w.position, w.distance, w.drive) for w in params.wheels)
    logs = tuple((d.channels, d.pose, tuple((ln, len(st)) for ln, st in d.groups)) for d in data)
    return (params.r, wl, est, loss, delta, logs, tuple(substeps), opts, n_params(params, est))


def _build(params: RobotParams, data: Sequence[_LogData], est: tuple[str, ...], loss: str, delta: float, substeps: Sequence[int], opts: dict):
    """The NLP (decision variables, parameter vector layout) and its IPOPT solver."""
    n = params.n_wheels
    ne = len(est)
    npar = n_params(params, est)
    q = ca.MX.sym("q", ne)
    P0 = ca.MX.sym("P0", npar)
    pscale = ca.MX.sym("pscale", npar)
    Pl = [P0[i] for i in range(npar)]
    for j, nm in enumerate(est):
        i = PARAMS.index(nm)
        Pl[i] = pscale[i] * q[j]
    Pv = ca.vertcat(*Pl)
    xs, ps = [q], [P0, pscale]
    res = []
    for d, sub in zip(data, substeps, strict=True):
        S = sum(len(st) for _, st in d.groups)
        z = ca.MX.sym("z", d.ns, S)
        guess = ca.MX.sym("guess", d.ns, S)
        sc = ca.MX.sym("sscale", d.ns)
        xs.append(ca.vec(z))
        ps += [ca.vec(guess), sc]
        S0 = guess + ca.repmat(sc, 1, S) * z
        col = 0
        for ln, starts in d.groups:
            m = len(starts)
            seg = segment_function(params, d.pose, d.channels, ln, sub, npar=npar)
            TAU = ca.MX.sym("TAU", n, max(ln - 1, 1) * m)
            H = ca.MX.sym("H", 1, max(ln - 1, 1) * m)
            Y = ca.MX.sym("Y", d.ny, ln * m)
            Wm = ca.MX.sym("W", d.ny, ln * m)
            ps += [ca.vec(TAU), ca.vec(H), ca.vec(Y), ca.vec(Wm)]
            Yhat = seg.map(m)(S0[:, col:col + m], TAU, H, Pv)
            res.append(ca.vec(Wm * (Y - Yhat)))
            col += m
    x = ca.vertcat(*xs)
    p = ca.vertcat(*ps)
    e = ca.vertcat(*res)
    if loss == "l2":
        f = 0.5 * ca.sumsqr(e)
        w2 = None
    else:
        u = 1.0 + (e / delta) ** 2
        f = delta**2 * ca.sum1(ca.sqrt(u) - 1.0)
        w2 = u ** (-1.5)
    Jm = ca.jacobian(e, x)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", 0)

    def gn_solver(w, name: str, **kw) -> ca.Function:
        JW = Jm if w is None else Jm * ca.repmat(ca.sqrt(w), 1, x.numel())
        hess = ca.Function(f"{name}_gn_hessian", [x, p, lam_f, lam_g], [ca.triu(lam_f * (JW.T @ JW))], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        so = solver_options("ipopt", verbose=opts["verbose"], **kw)
        so["hess_lag"] = hess
        return ca.nlpsol(name, "ipopt", {"x": x, "p": p, "f": f}, so)

    solver = gn_solver(w2, "identify", tol=opts["tol"], max_iter=opts["max_iter"], time_limit=opts["time_limit"])
    start = None
    if w2 is not None:
        # The Huber loss's curvature rho''(e) = u^-3/2 vanishes far beyond delta (a rigid model
        # on a contact plant leaves residuals of hundreds of noise stds): from the prior the
        # Gauss-Newton model is flat, IPOPT's steps grew to 1e43, into parameters whose RK4
        # prediction overflows ("nlp_f failed: NaN detected", hundreds of line-search cuts).
        # So first a few iterations with the reweighted-least-squares weight rho'(e) / e = u^-1/2,
        # which majorises the loss (full, descent steps of sensible size, but only linear
        # convergence), then the curvature's fast convergence from there; same minimiser.
        start = gn_solver(u ** (-0.5), "identify_irls", tol=HUBER_START_TOL, max_iter=min(opts["max_iter"], HUBER_START_ITER),
                          time_limit=0.5 * opts["time_limit"])
    evaluate = ca.Function("ident_residuals", [x, p], [e, Jm])
    return (solver, start), evaluate, x.numel(), p.numel()


def _pvec(params: RobotParams, data: Sequence[_LogData], P0: np.ndarray, pscale: np.ndarray) -> np.ndarray:
    parts = [P0, pscale]
    for d in data:
        parts += [d.guess.ravel(order="F"), d.sscale]
        tau = np.asarray(d.log.tau).T
        h = np.diff(d.log.t)[None, :]
        for ln, starts in d.groups:
            T_, H_, Y_, W_ = [], [], [], []
            for a in starts:
                if ln > 1:
                    T_.append(tau[:, a:a + ln - 1])
                    H_.append(h[:, a:a + ln - 1])
                else:
                    T_.append(np.zeros((d.log.n, 1)))
                    H_.append(np.ones((1, 1)))
                Y_.append(d.Y[:, a:a + ln])
                W_.append(d.W[:, a:a + ln])
            for blk in (T_, H_, Y_, W_):
                parts.append(np.hstack(blk).ravel(order="F"))
    return np.concatenate(parts)


def _status(stats: dict, max_iter: int, time_limit: float) -> tuple[str, bool, str]:
    rs = str(stats.get("return_status", "unknown"))
    it = int(stats.get("iter_count", -1))
    if stats.get("success") or rs in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        return "converged", True, f"IPOPT converged in {it} iterations ({rs})"
    if rs == "Maximum_Iterations_Exceeded":
        return "max_iter", False, f"IPOPT stopped at its iteration limit ({max_iter}) before converging ({rs}): raise max_iter, start from better prior parameters or add informative logs"
    if rs in ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"):
        return "time_limit", False, f"IPOPT stopped at its time limit ({time_limit:g} s) after {it} iterations ({rs}): raise time_limit or shorten the logs"
    return "failed", False, f"IPOPT failed after {it} iterations ({rs}): check the logs' units and the prior parameters"


def _solve(params: RobotParams, logs: list[Log], est: tuple[str, ...], *, segment: float | None, loss: str, delta: float,
           max_step: float, opts: dict, stds: Sequence[dict] | None = None) -> dict:
    """One bounded solve; returns the raw numbers (decision vector, residuals, Jacobian, stats).
    ``stds``: per log, channel -> noise std overriding the declared one (the weights are NLP
    parameters, so a re-weighted solve reuses the built solver)."""
    data, subs = [], []
    for i, lg in enumerate(logs):
        dt = lg.period
        L = None if segment is None else max(3, int(round(segment / dt)))
        data.append(_prepare(params, lg, L, None if stds is None else stds[i]))
        # RK4 steps per interval, from the longest interval a segment integrates over (a gap
        # is not integrated: the log is split there).
        h = np.diff(lg.t)
        h = h[h <= GAP_FACTOR * dt]
        subs.append(max(1, math.ceil(float(np.max(h, initial=dt)) / max_step - 1e-9)))
    P0 = param_vector(params, n_params(params, est))
    pscale = np.array([max(abs(P0[i]), _FLOOR[nm] * 10) for i, nm in enumerate(PARAMS[:P0.size])])
    key = _structure_key(params, data, est, loss, delta, subs, tuple(sorted(opts.items())))
    hit = _SOLVERS.get(key)
    if hit is None:
        hit = _build(params, data, est, loss, delta, subs, opts)
        _SOLVERS[key] = hit
        while len(_SOLVERS) > _MAX_SOLVERS:
            _SOLVERS.popitem(last=False)
    else:
        _SOLVERS.move_to_end(key)
    (solver, start), evaluate, nx, npar = hit
    p = _pvec(params, data, P0, pscale)
    assert p.size == npar
    lb = np.full(nx, -np.inf)
    ub = np.full(nx, np.inf)
    x0 = np.zeros(nx)
    for j, nm in enumerate(est):
        i = PARAMS.index(nm)
        lo = {"m": 1e-3 * P0[0], "Iz": 1e-3 * P0[1]}.get(nm, 0.0) / pscale[i]
        lb[j] = lo
        ub[j] = 1e3 * max(P0[i], _FLOOR[nm] * 10) / pscale[i]
        x0[j] = max(P0[i] / pscale[i], lo)
    t0 = time.perf_counter()
    it0, sol, stats = 0, None, None
    with _interruptible():
        if start is not None:
            sol = start(x0=x0, p=p, lbx=lb, ubx=ub)
            st = start.stats()
            inf_du = st.get("iterations", {}).get("inf_du") or [math.inf]
            if st.get("success") and float(inf_du[-1]) <= opts["tol"]:
                stats = dict(st)  # the first phase already met the final tolerance
            else:
                it0 = int(st.get("iter_count", 0))
                x0 = np.clip(np.asarray(sol["x"]).ravel(), lb, ub)
        if stats is None:
            sol = solver(x0=x0, p=p, lbx=lb, ubx=ub)
            stats = dict(solver.stats())
    stats["iter_count"] = int(stats.get("iter_count", 0)) + it0
    wall = time.perf_counter() - t0
    x = np.asarray(sol["x"]).ravel()
    e, Jm = evaluate(x, p)
    e, Jm = np.asarray(e).ravel(), np.asarray(ca.DM(Jm).full())
    if not (np.isfinite(x).all() and np.isfinite(e).all() and np.isfinite(Jm).all()):
        # An overflowing prediction (a log or prior far off in its units): no statistics exist.
        why = _status(stats, opts["max_iter"], opts["time_limit"])[2]
        raise SolverFailed(
            f"identify: the model's prediction of the log(s) {[lg.name for lg in logs]} is not finite (NaN or an overflow) where "
            f"IPOPT ended ({why.split(':')[0]}): check the logs' units (t in s, torques in N m, angles in rad) against the "
            "prior parameters (verbose=True or -v shows IPOPT's iterations)")
    return {"x": x, "e": e, "J": Jm, "stats": stats, "wall": wall,
            "data": data, "P0": P0, "pscale": pscale, "p": p, "subs": subs, "lb": lb, "ub": ub}


#: Signals received during the outermost :func:`_interruptible` (main thread only).
_HIT: list[int] = []
_DEPTH = [0]


@contextlib.contextmanager
def _interruptible() -> Iterator[None]:
    """Ctrl-C (and SIGTERM where the caller made it raise, as the CLI does) inside the block
    leaves it as KeyboardInterrupt, whatever CasADi made of it.

    CasADi turns a KeyboardInterrupt raised inside IPOPT into a failed solve
    ("NonIpopt_Exception_Thrown") and returns normally, and one raised while SWIG converts a
    Function's arguments into a ``NotImplementedError`` ("Wrong number or type of arguments"):
    the outermost block records every such signal, and on leaving any block, normally or with
    another exception, a recorded signal is raised as KeyboardInterrupt, so that an interrupted
    solve is never taken for a failed one and a run is not carried on. Off the main thread,
    nothing changes.
    """
    main = threading.current_thread() is threading.main_thread()
    olds: dict[int, Any] = {}
    if main and _DEPTH[0] == 0:
        _HIT.clear()
        for sig in (signal.SIGINT, signal.SIGTERM):
            old = signal.getsignal(sig)
            if callable(old):
                def handler(signum, frame, _old=old):
                    _HIT.append(signum)
                    _old(signum, frame)

                olds[sig] = old
                signal.signal(sig, handler)
    if main:
        _DEPTH[0] += 1
    try:
        yield
    except KeyboardInterrupt:
        raise
    except Exception:
        if main and _HIT:
            raise KeyboardInterrupt from None
        raise
    finally:
        if main:
            _DEPTH[0] -= 1
        for sig, old in olds.items():
            signal.signal(sig, old)
    if main and _HIT:
        raise KeyboardInterrupt


def _predictions(params: RobotParams, raw: dict, Pest: np.ndarray) -> list[dict]:
    """Per log: times, measured and predicted channels (missing samples NaN)."""
    out = []
    ne = raw["x"].size - sum(d.ns * d.guess.shape[1] for d in raw["data"])
    off = ne
    for d, sub in zip(raw["data"], raw["subs"], strict=True):
        S = d.guess.shape[1]
        z = raw["x"][off:off + d.ns * S].reshape(d.ns, S, order="F")
        off += d.ns * S
        S0 = d.guess + d.sscale[:, None] * z
        Yhat = np.full_like(d.Y, np.nan)
        col = 0
        tau = np.asarray(d.log.tau).T
        h = np.diff(d.log.t)[None, :]
        for ln, starts in d.groups:
            seg = segment_function(params, d.pose, d.channels, ln, sub, npar=len(Pest))
            for a in starts:
                T_ = tau[:, a:a + ln - 1] if ln > 1 else np.zeros((d.log.n, 1))
                H_ = h[:, a:a + ln - 1] if ln > 1 else np.ones((1, 1))
                Yhat[:, a:a + ln] = np.asarray(seg(S0[:, col], T_, H_, Pest))
                col += 1
        Ymeas = np.where(d.W > 0, d.Y, np.nan)
        out.append({"log": d.log, "channels": d.channels, "t": np.asarray(d.log.t), "y": Ymeas, "yhat": Yhat, "starts": [a for _, st in d.groups for a in st]})
    return out


def _estimates(raw: dict, idx: Sequence[int]) -> np.ndarray:
    """The full parameter vector of a solve: the prior's, with the estimated entries replaced.

    IPOPT may end a hair outside its bounds (its bound_relax_factor, 1e-8): the estimates are
    clipped, so that one at a bound (e.g. J = 0) is a valid RobotParams value (J = -3e-11 is not).
    """
    ne = len(idx)
    q = np.clip(raw["x"][:ne], raw["lb"][:ne], raw["ub"][:ne])
    Pest = raw["P0"].copy()
    Pest[list(idx)] = raw["pscale"][list(idx)] * q
    return Pest


def _channel_stds(preds: Sequence[dict], logs: Sequence[Log]) -> list[dict]:
    """Per log, channel -> the residuals' RMS per column (channel units), never below the
    declared noise: the maximum-likelihood noise levels of a fit whose misfit is model error."""
    out = []
    for pr, lg in zip(preds, logs, strict=True):
        res = pr["y"] - pr["yhat"]
        row, mine = 0, {}
        for ch in pr["channels"]:
            decl = lg.std(ch)
            r = res[row:row + decl.size]
            row += decl.size
            ok = np.isfinite(r)
            rms = np.sqrt(np.where(ok, r, 0.0) ** 2 @ np.ones(r.shape[1]) / np.maximum(ok.sum(axis=1), 1))
            mine[ch] = np.maximum(decl, rms)
        out.append(mine)
    return out


def _labels(log: Log, channels: Sequence[str]) -> list[str]:
    n = log.n
    lab = []
    for ch in channels:
        if ch == "wheel_angles":
            lab += [f"theta{i + 1}" for i in range(n)]
        elif ch == "wheel_speeds":
            lab += [f"omega{i + 1}" for i in range(n)]
        elif ch == "gyro":
            lab += ["gyro"]
        else:
            lab += ["X", "Y", "phi"]
    return lab


def _nrmse(pred: dict) -> dict:
    """Fit per channel and overall: ``100 * ||y - yhat|| / ||y - mean(y)||`` (NRMSE, %)."""
    y, yh = pred["y"], pred["yhat"]
    out: dict[str, float] = {}
    labels = _labels(pred["log"], pred["channels"])
    vals = []
    for i, lab in enumerate(labels):
        ok = np.isfinite(y[i]) & np.isfinite(yh[i])
        if ok.sum() < 2:
            continue
        den = float(np.linalg.norm(y[i, ok] - y[i, ok].mean()))
        v = 100.0 * float(np.linalg.norm(y[i, ok] - yh[i, ok])) / den if den > 0 else math.nan
        out[lab] = v
        vals.append(v)
    finite = [v for v in vals if math.isfinite(v)]
    return {"log": pred["log"].name, "NRMSE %": float(np.mean(finite)) if finite else math.nan, "channels": out}


def _identified_name(logs: Sequence[Log], prior: RobotParams) -> str:
    """``identified from <logs> (prior: <name>)``: short (the first two log names, then how many
    more; the prior's name up to its first parenthesis)."""
    names = [lg.name for lg in logs]
    shown = ", ".join(names[:2]) + (f" and {len(names) - 2} more" if len(names) > 2 else "")
    base = prior.name.split(" (")[0].strip() or prior.name
    return f"identified from {shown} (prior: {base})"


def _suggest(name: str, logs: list[Log], params: RobotParams, raw: dict, Pest: np.ndarray) -> str:
    wmax = vmax = 0.0
    Bt = params.A.T / params.r
    for lg in logs:
        thd = np.gradient(np.asarray(lg.wheel_angles), lg.t, axis=0)
        nu = np.linalg.lstsq(Bt, thd.T, rcond=None)[0]
        wmax = max(wmax, float(np.max(np.abs(nu[2]))))
        vmax = max(vmax, float(np.max(np.hypot(nu[0], nu[1]))))
    if name == "Iz" and wmax < 0.05:
        return "add rotation (yaw motion): the logs barely turn the robot"
    if name in ("m", "J", "Iz") and wmax < 0.05:
        return "add rotation while translating: translation alone only sees m + (J / r^2) times the layout's A A^T"
    if name in ("m", "J", "Iz") and vmax < 0.02:
        return "add translation while rotating"
    if name in ("m", "J", "Iz"):
        return "add motion that rotates and translates at once (the centripetal term m omega v separates m from J), or longer logs"
    if name == "friction":
        return "add longer motion at several steady wheel speeds"
    if name == "yaw_damping":
        return "add sustained rotation at several yaw rates (the damping torque is d omega)"
    return "add slow motion with wheel-speed reversals"


def identify(
    robot: OmniRobot | RobotParams,
    logs: Log | Sequence[Log],
    estimate: Sequence[str] = ("m", "Iz", "J", "friction"),
    *,
    method: str = "multiple-shooting",
    segment: float = 0.5,
    loss: str = "l2",
    huber: float = 3.0,
    coulomb: bool = False,
    noise: str = "declared",
    validate: Log | Sequence[Log] | None = None,
    max_iter: int = 100,
    time_limit: float = 60.0,
    tol: float = 1e-10,
    max_step: float = 5e-3,
    max_relative_std: float = 0.5,
    verbose: bool = False,
) -> Identification:
    """Identify a robot's inertial and friction parameters from logs.

    Parameters
    ----------
    robot : OmniRobot or RobotParams
        The prior model: its geometry (wheel layout, radius) is taken as known; its ``m``,
        ``Iz``, ``J``, ``friction``, ``coulomb``, ``yaw_damping`` are the initial guess and the values of the
        parameters not estimated.
    logs : Log or sequence of Log
        The estimation experiments (:func:`omnictrl.identification.record`, :meth:`Log.from_csv`).
    estimate : sequence of str
        Among ``"m"``, ``"Iz"``, ``"J"``, ``"friction"`` (viscous wheel friction) and
        ``"yaw_damping"`` (``RobotParams.yaw_damping``, N m s/rad: a viscous torque ``-d omega``
        on the body's yaw, e.g. the scrub of omni-wheel rollers; bounded below by 0).
    method : {"multiple-shooting", "simulation-error"}
        Segments of ``segment`` seconds each from a free initial state, or each whole log from
        one initial state.
    segment : float
        Segment length of multiple shooting (s).
    loss : {"l2", "huber"}
        Least squares, or a smooth Huber loss that counts residuals beyond ``huber`` noise
        standard deviations linearly (robust to outliers).
    huber : float
        The Huber threshold (in noise standard deviations).
    coulomb : bool
        Also estimate the Coulomb wheel friction torque ``RobotParams.coulomb`` (N m), smoothed
        as ``c tanh(thetadot / COULOMB_EPS)`` (0.05 rad/s); without it the prior's ``coulomb`` is
        held fixed, like every parameter not estimated.
    noise : {"declared", "estimate"}
        How the channels are weighted. ``"declared"``: by the noise std each log declares
        (``meta["std"]``), right when the model fits to within the sensor noise (a rigid
        plant, a well-modelled robot). ``"estimate"``: after the first solve each channel of
        each log (per column) is re-weighted by its own residual RMS (never below the declared
        std) and the fit solved again, up to 4 times until no level moves by 5 %: the
        maximum-likelihood fit with unknown per-channel noise. Use it on a real robot or a
        contact plant, where the misfit is model error hundreds of times the sensor noise and
        the declared levels would let the most precise sensor (the encoders, which also see
        the wheels' slip) decide the fit alone; the intervals are then on the estimated levels
        (``residual_std`` near 1) and ``noise_std`` holds them.
    validate : Log or sequence of Log, optional
        Logs not used for estimation, on which the fit (NRMSE %) is reported (each predicted
        the same way, with the identified parameters and its own free initial states).
    max_iter : int
        IPOPT iteration limit of each solve.
    time_limit : float
        IPOPT wall-time (and CPU-time) limit of each solve (s); with ``loss="huber"`` its
        first, reweighted phase has half of it on top. ``identify`` runs at most 1 solve
        (``noise="declared"``) or 5 (``"estimate"``), plus 2 with validation logs, so it ends
        within that many time limits plus building the model and the predictions.
    tol : float
        IPOPT tolerance.
    max_step : float
        Longest RK4 step of the prediction (s); a log's sample period is split into as many
        equal steps as needed (default 5 ms: 2 steps at 100 Hz).
    max_relative_std : float
        A direction of the (relative) parameter space counts as determined when its relative
        standard deviation, at the noise levels that weighted the fit times
        ``max(1, residual_std)`` (the std the intervals use), is at most this.
    verbose : bool
        Print IPOPT's iteration log.

    Returns
    -------
    Identification

    Raises
    ------
    ConfigError
        Bad arguments, logs that do not match the robot's wheels, a log without excitation, a
        time column in another unit than seconds (:meth:`Log.check_timing`; also the yaw rate
        of the wheel angles against the gyro, the wheel layout taken as known), a sample period
        beyond :data:`MAX_PERIOD`, torques, wheel speeds or wheel-angle rates beyond
        :data:`PLAUSIBLE` times the prior's limits: one line naming the log, the column and the
        row (and the file line of a CSV log).
    SolverFailed
        The model's prediction is not finite where IPOPT ended (NaN, an overflow), or the
        linear algebra of the statistics fails: one line saying what to check.
    IdentificationInterrupted
        Ctrl-C (a KeyboardInterrupt) after a solve had converged: it carries that solve's
        result as ``partial`` (marked ``interrupted``). Before that, a plain KeyboardInterrupt.

    Notes
    -----
    A log with gaps in its time stamps (an interval longer than
    :data:`~omnictrl.identification.log.GAP_FACTOR` = 2.5 median periods: a logger drop-out)
    is split there: what the robot did during a gap is not in the log, so the part after it is
    predicted from its own fitted initial state, as a multiple-shooting segment is (with either
    method), and no RK4 step spans the gap. ``Identification.gaps`` lists them.
    """
    prior = robot.params if isinstance(robot, OmniRobot) else robot
    if not isinstance(prior, RobotParams):
        raise ConfigError.field("robot", type(robot).__name__, "an OmniRobot or RobotParams (the prior model)")
    if isinstance(estimate, str) or not isinstance(estimate, Sequence):
        raise ConfigError.field("estimate", V.shown(estimate), f"a sequence of names among {list(ESTIMABLE)}")
    est = tuple(estimate)
    bad = [e for e in est if e not in ESTIMABLE]
    if bad:
        hint = " (Coulomb friction is coulomb=True)" if str(bad[0]).lower() == "coulomb" else ""
        raise ConfigError.field("estimate", V.shown(list(estimate)), f"names among {list(ESTIMABLE)} ({bad[0]!r} is not one){hint}")
    if not est or len(set(est)) != len(est):
        twice = [e for e in est if est.count(e) > 1]
        raise ConfigError.field("estimate", V.shown(list(estimate)), "distinct names, at least one" + (f" ({twice[0]!r} given twice)" if twice else ""))
    coulomb = V.flag("coulomb", coulomb)
    if coulomb:
        est = est + ("coulomb",)
    method = V.choice("method", method, ("multiple-shooting", "simulation-error"))
    noise = V.choice("noise", noise, ("declared", "estimate"))
    loss = V.choice("loss", loss, ("l2", "huber"))
    huber = V.positive("huber", huber, unit="noise standard deviations")
    segment = V.positive("segment", segment, unit="s")
    max_iter = V.integer("max_iter", max_iter, minimum=0, maximum=100000)
    time_limit = V.positive("time_limit", time_limit, unit="s")
    tol = V.positive("tol", tol)
    max_step = V.positive("max_step", max_step, unit="s")
    max_relative_std = V.positive("max_relative_std", max_relative_std)
    verbose = V.flag("verbose", verbose)
    logs = _as_logs(logs)
    vlogs = [] if validate is None else _as_logs(validate, "validate")
    for nm, group in (("logs", logs), ("validate", vlogs)):
        for i, lg in enumerate(group):
            _check_log(lg, prior, f"{nm}[{i}]")
            if segment is not None and method == "multiple-shooting" and lg.duration < 2 * lg.period:
                raise ConfigError.field(f"{nm}[{i}] duration", lg.duration, "at least 2 sample periods")
    seg = segment if method == "multiple-shooting" else None
    opts = {"tol": tol, "max_iter": max_iter, "time_limit": time_limit, "verbose": verbose}
    planned = (1 + (NOISE_ITER if noise == "estimate" else 0), 2 if vlogs else 0)  # estimation, validation solves
    gaps = [{"log": lg.name, "use": use, "row": k, "t [s]": t, "gap [s]": gap}
            for use, group in (("estimation", logs), ("validation", vlogs)) for lg in group for k, t, gap in lg.gaps()]
    for g in gaps:
        _progress.info("identify: log %r has a %.3g s gap in its time stamps after t = %.6g s (row %d): split there",
                       g["log"], g["gap [s]"], g["t [s]"], g["row"])
    _progress.info("identify %s from %d log(s), %d samples (%s%s): building and solving at the declared noise", ",".join(est),
                   len(logs), sum(lg.rows for lg in logs), method, "" if seg is None else f", {seg:g} s segments")
    with _interruptible():
        return _identify(prior, logs, vlogs, est, seg, loss, huber, max_step, opts, noise, planned, gaps, method, coulomb, max_relative_std)


def _identify(prior, logs, vlogs, est, seg, loss, huber, max_step, opts, noise, planned, gaps, method, coulomb, max_relative_std):
    """The solves of :func:`identify` (its arguments checked) and the result."""
    idx = [PARAMS.index(nm) for nm in est]
    max_iter, time_limit = opts["max_iter"], opts["time_limit"]
    try:
        raw = _solve(prior, logs, est, segment=seg, loss=loss, delta=huber, max_step=max_step, opts=opts)
        wall, levels, solves = raw["wall"], None, 1
        iters = int(raw["stats"].get("iter_count", 0))
        _progress.info("identify: solve 1 %s, %d iterations, %.1f s", _status(raw["stats"], max_iter, time_limit)[0], iters, raw["wall"])
        interrupted = None
        try:
            with _interruptible():
                if noise == "estimate":
                    # Iteratively re-weighted: each channel weighted by its own residual level (the
                    # maximum-likelihood estimate with unknown per-channel noise), until the levels settle.
                    for _ in range(NOISE_ITER):
                        if not _status(raw["stats"], max_iter, time_limit)[1]:
                            break
                        new = _channel_stds(_predictions(prior, raw, _estimates(raw, idx)), logs)
                        if levels is not None and all(np.allclose(a[ch], b[ch], rtol=NOISE_RTOL, atol=0.0)
                                                      for a, b in zip(new, levels, strict=True) for ch in a):
                            break
                        worst = max(float(np.max(a[ch] / lg.std(ch))) for a, lg in zip(new, logs, strict=True) for ch in a)
                        _progress.info("identify: re-weighting by the estimated noise (up to %.3gx the declared)", worst)
                        nxt = _solve(prior, logs, est, segment=seg, loss=loss, delta=huber, max_step=max_step, opts=opts, stds=new)
                        raw, levels = nxt, new  # only a finished solve replaces the last one
                        wall, solves = wall + raw["wall"], solves + 1
                        iters += int(raw["stats"].get("iter_count", 0))
                        _progress.info("identify: solve %d %s, %d iterations, %.1f s", solves, _status(raw["stats"], max_iter, time_limit)[0],
                                       int(raw["stats"].get("iter_count", 0)), raw["wall"])
        except KeyboardInterrupt:
            if not _status(raw["stats"], max_iter, time_limit)[1]:
                raise
            interrupted = _interrupted_text(solves, planned, "no further re-weighting by the estimated noise" + (", no validation" if vlogs else ""))
        result = _result(prior, logs, est, raw, levels, noise, solves, iters, wall, max_iter, time_limit, max_relative_std,
                         method, loss, coulomb, seg, interrupted, gaps)
        if vlogs and interrupted is None:
            try:
                with _interruptible():
                    _validate(result, prior, raw, idx, vlogs, seg, huber, max_step, opts)
            except KeyboardInterrupt:
                done = solves + ("validation" in result.fit and bool(result.fit["validation"])) + ("validation, prior" in result.fit)
                result.interrupted = _interrupted_text(done, planned, "the validation logs not predicted"
                                                       + (" with the prior" if result.fit["validation"] else ""))
    except np.linalg.LinAlgError as exc:
        raise SolverFailed(f"identify: linear algebra on the fit failed ({_one_line(exc)}): the logs or the prior are far off in their "
                           "units (t in s, torques in N m, angles in rad), or the logs do not excite the robot") from None
    if result.interrupted is not None:
        result.message += f"; {result.interrupted}"
        raise IdentificationInterrupted(result)
    return result


def _validate(result: Identification, prior: RobotParams, raw: dict, idx: list[int], vlogs: list[Log], seg: float | None,
              huber: float, max_step: float, opts: dict) -> None:
    """Predict the validation logs with the identified and with the prior parameters (two
    solves, each with its own free initial states): ``result.fit``, ``result.predictions``."""
    _progress.info("identify: predicting %d validation log(s)", len(vlogs))
    Pest = _estimates(raw, idx)
    est_fixed = prior.replace(**{nm: float(Pest[i]) for i, nm in enumerate(PARAMS[:Pest.size])})
    vraw = _solve(est_fixed, vlogs, (), segment=seg, loss="l2", delta=huber, max_step=max_step, opts=opts)
    vp = _predictions(est_fixed, vraw, vraw["P0"])
    for pr in vp:
        pr["use"] = "validation"
    result.fit["validation"] = [_nrmse(pr) for pr in vp]
    result.predictions += vp
    # The same validation with the prior's parameters: what the identification changed.
    praw = _solve(prior, vlogs, (), segment=seg, loss="l2", delta=huber, max_step=max_step, opts=opts)
    result.fit["validation, prior"] = [_nrmse(pr) for pr in _predictions(prior, praw, praw["P0"])]


def _interrupted_text(done: int, planned: tuple[int, int], missing: str) -> str:
    """``"interrupted: partial result of solve k of K: <what is missing>"`` (``planned``: the
    estimation solves at most, the validation solves)."""
    est_n, val_n = planned
    up = "up to " if est_n > 1 else ""
    return f"interrupted: partial result of solve {done} of {up}{est_n + val_n}: {missing}"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


class IdentificationInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM in the CLI) during :func:`identify` after a solve had converged.

    Attributes
    ----------
    partial : Identification
        The result of the last converged solve, complete in itself (estimates, intervals, fit
        on the estimation logs), marked ``interrupted`` (``"interrupted: partial result of solve
        k of K (...)"``, also in its message, report and summary): what a re-weighted solve or
        the validation would have added is missing. :meth:`Identification.write` saves it.
    """

    def __init__(self, partial: Identification) -> None:
        self.partial = partial
        super().__init__(partial.interrupted)


def _check_log(lg: Log, prior: RobotParams, where: str) -> None:
    """Refuse a log that cannot be identified on: wheels that are not the robot's, no
    excitation, a time column in another unit (:meth:`Log.check_timing`), a sample period
    beyond :data:`MAX_PERIOD`, magnitudes no robot near the prior gives (:data:`PLAUSIBLE`)."""
    if lg.n != prior.n_wheels:
        raise ConfigError.field(f"{where} wheels", lg.n, f"{prior.n_wheels} (the robot's wheels)")
    lg.check_excitation(where)
    period = lg.period
    if period > MAX_PERIOD:
        raise ConfigError.field(f"{where} ({lg.name!r}) sample period (s)", float(f"{period:.4g}"),
                                f"at most {MAX_PERIOD:g} s (a robot log is sampled faster; a time column in milliseconds "
                                "needs its unit: columns={'t': [name, 'ms']}, --columns '{\"t\": [name, \"ms\"]}')")
    lim = prior.limits
    ok = np.diff(lg.t) <= GAP_FACTOR * period
    rate = (np.diff(lg.wheel_angles, axis=0) / np.diff(lg.t)[:, None])[ok]
    rows = np.flatnonzero(ok)
    checks = [("tau", "N m", lg.tau, np.arange(lg.rows), lim.tau_max, "the robot's torque limit tau_max", "'mN m'"),
              ("theta", "rad/s", rate, rows, lim.omega_max, "the robot's wheel-speed limit omega_max (the wheel angles' rate from "
               "row k to k + 1: a jump, e.g. an encoder counter that wrapped?)", "'deg'")]
    if lg.wheel_speeds is not None:
        checks.append(("omega", "rad/s", lg.wheel_speeds, np.arange(lg.rows), lim.omega_max, "the robot's wheel-speed limit omega_max",
                       "'rpm'"))
    for col, unit, a, rws, limit, what, hint in checks:
        if not math.isfinite(limit):
            continue
        big = np.abs(np.nan_to_num(a)) > PLAUSIBLE * limit
        if big.any():
            r, j = np.argwhere(big)[0]
            k = int(rws[r])
            raise ConfigError(
                f"{where} ({lg.name!r}): column {col}{j + 1} {lg.row_text(k)} = {float(a[r, j]):.6g} {unit}: must be at most "
                f"{PLAUSIBLE:g}x {what} = {limit:g} {unit}, more than such a robot gives: a column in another unit? "
                f"(give it: columns={{'{col}{j + 1}': [name, {hint}]}}) or the prior's limits")
    # Model-free timing checks, then the yaw rate of the wheels' kinematics (the geometry is
    # taken as known) against the gyro.
    lg.check_timing(where)
    if lg.gyro is not None:
        Bt = prior.A.T / prior.r
        yaw = np.linalg.lstsq(Bt, rate.T, rcond=None)[0][2]
        g = 0.5 * (lg.gyro[1:] + lg.gyro[:-1])[ok]
        scale = rate_scale(yaw, g, float(lg.std("gyro")[0]))
        if scale is not None:
            raise ConfigError.field(
                f"{where} ({lg.name!r}): column t: sample period (s)", float(f"{period:.4g}"),
                f"about {period * scale:.3g} s, the period at which the yaw rate of the wheel angles (the robot's wheel layout) "
                f"matches the gyro (it is {scale:.3g}x the gyro): the time column or the gyro column is in another unit (give it: "
                "columns={'t': [name, 'ms']} or {'gyro': [name, 'deg/s']}), or the wheel layout is not the robot's")


def _result(prior: RobotParams, logs: list[Log], est: tuple[str, ...], raw: dict, levels: list | None, noise: str, solves: int,
            iters: int, wall: float, max_iter: int, time_limit: float, max_relative_std: float, method: str, loss: str,
            coulomb: bool, seg: float | None, interrupted: str | None, gaps: list[dict]) -> Identification:
    """The Identification of a finished estimation solve ``raw`` (statistics, refusals, fit on
    the estimation logs; no validation)."""
    ne = len(est)
    idx = [PARAMS.index(nm) for nm in est]
    status, converged, message = _status(raw["stats"], max_iter, time_limit)
    if noise == "estimate" and levels is None:
        noise = "declared"
        message += (" (noise levels not estimated: the declared levels weighted it)" if interrupted is not None else
                    " (noise levels not estimated: the first solve did not converge, so the declared levels weighted it)")
    elif solves > 1:
        message += f" (the last of {solves} solves: 1 at the declared noise, {solves - 1} re-weighted by the estimated noise)"
    if gaps:
        message += (f" ({len(gaps)} gap{'s' if len(gaps) > 1 else ''} in the time stamps, the longest "
                    f"{max(g['gap [s]'] for g in gaps):.3g} s: each log split there, each part predicted from its own fitted state)")
    Pest = _estimates(raw, idx)
    theta = Pest[idx]
    # An estimate on its physical lower bound (e.g. J = 0, friction = 0): the data push it
    # beyond, and its symmetric interval is not a statement about it.
    at_bound = [nm for j, nm in enumerate(est) if raw["x"][j] <= raw["lb"][j] + 1e-4 * max(1.0, abs(raw["lb"][j]))]
    e, Jm = raw["e"], raw["J"]
    nres = int(sum(np.count_nonzero(d.W) for d in raw["data"]))
    dof = max(nres - raw["x"].size, 1)
    s2 = float(e @ e) / dof
    F = Jm.T @ Jm
    Fpp, Fps, Fss = F[:ne, :ne], F[:ne, ne:], F[ne:, ne:]
    if Fss.size:
        Feff = Fpp - Fps @ np.linalg.lstsq(Fss, Fps.T, rcond=None)[0]
    else:
        Feff = Fpp
    Feff = 0.5 * (Feff + Feff.T)
    ps = raw["pscale"][idx]
    # Relative units on the prior's scale (not the estimate's: an estimate at a bound, e.g. J = 0
    # along an undetermined direction, must not shrink its own axis).
    D = ps.copy()
    Frel = (D / ps)[:, None] * Feff * (D / ps)[None, :]
    lam, Vec = np.linalg.eigh(Frel)
    lam = np.maximum(lam, 0.0)
    lmax = float(lam.max()) if lam.size else 0.0
    rel_std = np.where(lam > 0, 1.0 / np.sqrt(np.where(lam > 0, lam, 1.0)), np.inf)
    # Judged at the std the intervals use (a model-error misfit widens it), never below the noise.
    inflate = max(1.0, math.sqrt(s2))
    good = (rel_std * inflate <= max_relative_std) & (lam > 1e-12 * max(lmax, 1e-300))
    poor_weight = (Vec[:, ~good] ** 2).sum(axis=1)
    ident = {nm: bool(poor_weight[j] < 0.05) for j, nm in enumerate(est)}
    # Covariance in relative units on the determined subspace, then absolute.
    inv_l = np.where(good, 1.0 / np.where(lam > 0, lam, 1.0), 0.0)
    cov_rel = (Vec * inv_l) @ Vec.T * s2
    cov = D[:, None] * cov_rel * D[None, :]
    refused_ix = [j for j, nm in enumerate(est) if not ident[nm]]
    for j in refused_ix:
        cov[j, :] = np.nan
        cov[:, j] = np.nan
    sd = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    values, stds, intervals, refused = {}, {}, {}, {}
    for j, nm in enumerate(est):
        if ident[nm]:
            values[nm] = float(theta[j])
            stds[nm] = float(sd[j])
            intervals[nm] = (float(theta[j] - Z95 * sd[j]), float(theta[j] + Z95 * sd[j]))
        else:
            values[nm] = stds[nm] = intervals[nm] = None
            worst = max((float(rel_std[k]) * inflate for k in np.flatnonzero(~good) if Vec[j, k] ** 2 >= 0.05 / ne), default=math.inf)
            refused[nm] = {"reason": f"the data do not determine it (relative std {worst:.3g} along a direction it lies in; at most {max_relative_std:g} needed)",
                           "suggestion": _suggest(nm, logs, prior, raw, Pest)}
    combos = []
    for k in np.flatnonzero(good):
        v = Vec[:, k]
        if sum(v[j] ** 2 for j in refused_ix) < 0.05:
            continue
        coef = v / D
        lead = max(refused_ix, key=lambda j: abs(v[j]))
        alpha = 1.0 / coef[lead]
        coef = coef * alpha
        keep = [j for j in range(ne) if abs(v[j]) > 0.05]
        text = " + ".join(f"{coef[j]:.6g} {est[j]}" if j != lead else est[j] for j in sorted(keep, key=lambda j: j != lead)).replace("+ -", "- ")
        combos.append({"text": text, "coefficients": {est[j]: float(coef[j]) for j in keep},
                       "value": float(sum(coef[j] * theta[j] for j in keep)), "std": float(abs(alpha) * math.sqrt(s2 / lam[k]))})
    for nm in refused:
        mine = [c["text"] for c in combos if nm in c["coefficients"]]
        if mine:
            refused[nm]["reason"] = "the data determine only the combination " + "; ".join(mine) + ", not its terms"
    changes = {nm: values[nm] for nm in est if values[nm] is not None}
    ident_params = prior.replace(**changes, name=_identified_name(logs, prior)) if changes else prior
    eig = [{"value": float(lam[k]), "relative std": float(rel_std[k]), "vector": Vec[:, k].tolist(), "determined": bool(good[k])} for k in range(ne)]
    preds = _predictions(prior, raw, Pest)
    for pr in preds:
        pr["use"] = "estimation"
    fit = {"estimation": [_nrmse(pr) for pr in preds], "validation": []}
    return Identification(
        params=ident_params, estimate=est, values=values, std=stds, intervals=intervals, covariance=cov, correlation=corr,
        identifiable=ident, refused=refused, combinations=combos, fim=Frel, eigen=eig, fit=fit, status=status, converged=converged,
        message=message, iterations=iters, solve_time=wall, residual_std=math.sqrt(s2), solves=solves,
        method=method, loss=loss, coulomb=float(Pest[4]) if coulomb else None, prior=prior, predictions=preds,
        scales={nm: float(ps[j]) for j, nm in enumerate(est)}, max_relative_std=max_relative_std, segment=seg,
        noise=noise, noise_std=[{ch: (lg.std(ch) if levels is None else levels[i][ch]).tolist() for ch in lg.channels} for i, lg in enumerate(logs)],
        noise_declared=[{ch: lg.std(ch).tolist() for ch in lg.channels} for lg in logs], at_bound=at_bound,
        interrupted=interrupted, gaps=gaps,
    )


def _as_logs(logs: Any, name: str = "logs") -> list[Log]:
    """One Log or a sequence of them, as a non-empty list."""
    if isinstance(logs, Log):
        return [logs]
    if isinstance(logs, (str, bytes)) or not isinstance(logs, Sequence) or not logs:
        raise ConfigError.field(name, V.shown(logs), "a Log or a non-empty list of Log")
    for i, lg in enumerate(logs):
        if not isinstance(lg, Log):
            raise ConfigError.field(f"{name}[{i}]", type(lg).__name__, "a Log (Log.from_csv, record)")
    return list(logs)
