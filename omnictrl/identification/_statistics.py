"""What a finished identification solve says: the parameters' information and its
eigen-directions, which parameters the data determine, their covariance and 95 % intervals, the
combinations the data determine instead of refused parameters, the fit (NRMSE) and the residual
noise levels (``noise="estimate"``).

The information is the Gauss-Newton one ``J^T J`` of the whitened residuals, the nuisance
initial states eliminated; the covariance is its inverse on the determined directions times the
residual variance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..params import RobotParams
from .log import Log
from .result import Z95

__all__ = ["Directions", "directions", "determined", "parameter_table", "combinations", "explain_refusals", "suggestion",
           "channel_stds", "column_labels", "nrmse"]


@dataclass
class Directions:
    """The estimated parameters' Fisher information in relative units and its eigen-directions.

    Attributes
    ----------
    scale : numpy.ndarray, shape (p,)
        Each parameter's scale (its prior value, or a floor when that is zero or tiny; SI units).
    fim : numpy.ndarray, shape (p, p)
        The information in relative units (``d theta / scale``), the initial states
        eliminated, at the noise levels that weighted the fit.
    lam : numpy.ndarray, shape (p,)
        Its eigenvalues (clipped at 0), increasing.
    vec : numpy.ndarray, shape (p, p)
        Its eigenvectors (columns).
    rel_std : numpy.ndarray, shape (p,)
        The relative std ``1 / sqrt(lambda)`` along each (inf where lambda is 0).
    inflate : float
        ``max(1, residual std)``: the intervals' std over the weighting noise's, never below it.
    good : numpy.ndarray of bool, shape (p,)
        The directions the data determine (relative std times ``inflate`` at most the limit).
    s2 : float
        The whitened residuals' variance ``SSR / (N - n_unknowns)``.
    """

    scale: np.ndarray
    fim: np.ndarray
    lam: np.ndarray
    vec: np.ndarray
    rel_std: np.ndarray
    inflate: float
    good: np.ndarray
    s2: float


def _residual_variance(raw: dict) -> float:
    """The whitened residuals' variance of a solve, over the measured samples less the unknowns."""
    e = raw["e"]
    nres = int(sum(np.count_nonzero(d.W) for d in raw["data"]))
    dof = max(nres - raw["x"].size, 1)
    return float(e @ e) / dof


def _reduced_information(raw: dict, ne: int) -> np.ndarray:
    """The information ``J^T J`` of the first ``ne`` unknowns (the parameters), the initial
    states eliminated (its Schur complement), symmetrised."""
    Jm = raw["J"]
    F = Jm.T @ Jm
    Fpp, Fps, Fss = F[:ne, :ne], F[:ne, ne:], F[ne:, ne:]
    if Fss.size:
        Feff = Fpp - Fps @ np.linalg.lstsq(Fss, Fps.T, rcond=None)[0]
    else:
        Feff = Fpp
    return 0.5 * (Feff + Feff.T)


def directions(raw: dict, idx: Sequence[int], max_relative_std: float) -> Directions:
    """The information of a solve's estimated parameters in relative units, its
    eigen-decomposition and which directions the data determine.

    Parameters
    ----------
    raw : dict
        A solve's numbers (``x``, ``e``, ``J``, ``data``, ``pscale``).
    idx : sequence of int
        The estimated entries of the parameter vector.
    max_relative_std : float
        A direction counts as determined when its relative std, times ``max(1, residual std)``,
        is at most this.

    Returns
    -------
    Directions
    """
    s2 = _residual_variance(raw)
    Feff = _reduced_information(raw, len(idx))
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
    return Directions(D, Frel, lam, Vec, rel_std, inflate, good, s2)


def determined(d: Directions, est: tuple[str, ...]) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """Which parameters the data determine, and the estimates' covariance on the determined
    directions.

    Parameters
    ----------
    d : Directions
    est : tuple of str
        The estimated parameters.

    Returns
    -------
    identifiable : dict
        ``name -> bool``: whether it has less than 5 % of its weight in undetermined directions.
    cov : numpy.ndarray, shape (p, p)
        Covariance (SI units, times the residual variance; rows and columns of the parameters
        not determined NaN).
    sd : numpy.ndarray, shape (p,)
        Its standard deviations.
    corr : numpy.ndarray, shape (p, p)
        Its correlation matrix.
    """
    poor_weight = (d.vec[:, ~d.good] ** 2).sum(axis=1)
    ident = {nm: bool(poor_weight[j] < 0.05) for j, nm in enumerate(est)}
    # Covariance in relative units on the determined subspace, then absolute.
    inv_l = np.where(d.good, 1.0 / np.where(d.lam > 0, d.lam, 1.0), 0.0)
    cov_rel = (d.vec * inv_l) @ d.vec.T * d.s2
    cov = d.scale[:, None] * cov_rel * d.scale[None, :]
    for j in [j for j, nm in enumerate(est) if not ident[nm]]:
        cov[j, :] = np.nan
        cov[:, j] = np.nan
    sd = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return ident, cov, sd, corr


def parameter_table(d: Directions, est: tuple[str, ...], theta: np.ndarray, ident: dict, sd: np.ndarray, max_relative_std: float,
                    logs: Sequence[Log], prior: RobotParams) -> tuple[dict, dict, dict, dict]:
    """Each parameter's value, std and 95 % interval, or (not determined) None and why.

    Parameters
    ----------
    d : Directions
    est : tuple of str
    theta : numpy.ndarray, shape (p,)
        The estimates (SI units).
    ident : dict
        ``name -> bool`` (:func:`determined`).
    sd : numpy.ndarray, shape (p,)
        Their standard deviations (:func:`determined`).
    max_relative_std : float
        The limit the refusal quotes.
    logs : sequence of Log
        The estimation logs (what motion they lack: :func:`suggestion`).
    prior : RobotParams

    Returns
    -------
    values, stds, intervals, refused : dict
        ``name -> value``, ``-> std``, ``-> (low, high)`` (None where refused), and
        ``name -> {"reason", "suggestion"}`` for each parameter not determined.
    """
    ne = len(est)
    values, stds, intervals, refused = {}, {}, {}, {}
    for j, nm in enumerate(est):
        if ident[nm]:
            values[nm] = float(theta[j])
            stds[nm] = float(sd[j])
            intervals[nm] = (float(theta[j] - Z95 * sd[j]), float(theta[j] + Z95 * sd[j]))
        else:
            values[nm] = stds[nm] = intervals[nm] = None
            worst = max((float(d.rel_std[k]) * d.inflate for k in np.flatnonzero(~d.good) if d.vec[j, k] ** 2 >= 0.05 / ne), default=math.inf)
            refused[nm] = {"reason": f"the data do not determine it (relative std {worst:.3g} along a direction it lies in; at most {max_relative_std:g} needed)",
                           "suggestion": suggestion(nm, logs, prior)}
    return values, stds, intervals, refused


def combinations(d: Directions, est: tuple[str, ...], theta: np.ndarray, ident: dict) -> list[dict]:
    """What the data determine about the refused parameters: each determined direction with
    weight on them, as a combination led by the refused parameter it leans on most.

    Parameters
    ----------
    d : Directions
    est : tuple of str
    theta : numpy.ndarray, shape (p,)
        The estimates (SI units).
    ident : dict
        ``name -> bool`` (:func:`determined`).

    Returns
    -------
    list of dict
        ``{"text", "coefficients", "value", "std"}`` (e.g. ``m + 937.5 J``; SI units).
    """
    ne = len(est)
    refused_ix = [j for j, nm in enumerate(est) if not ident[nm]]
    combos = []
    for k in np.flatnonzero(d.good):
        v = d.vec[:, k]
        if sum(v[j] ** 2 for j in refused_ix) < 0.05:
            continue
        coef = v / d.scale
        lead = max(refused_ix, key=lambda j: abs(v[j]))
        alpha = 1.0 / coef[lead]
        coef = coef * alpha
        keep = [j for j in range(ne) if abs(v[j]) > 0.05]
        text = " + ".join(f"{coef[j]:.6g} {est[j]}" if j != lead else est[j] for j in sorted(keep, key=lambda j: j != lead)).replace("+ -", "- ")
        combos.append({"text": text, "coefficients": {est[j]: float(coef[j]) for j in keep},
                       "value": float(sum(coef[j] * theta[j] for j in keep)), "std": float(abs(alpha) * math.sqrt(d.s2 / d.lam[k]))})
    return combos


def explain_refusals(refused: dict, combos: Sequence[dict]) -> None:
    """Give each refused parameter that lies in a determined combination that as its reason.

    Parameters
    ----------
    refused : dict
        ``name -> {"reason", "suggestion"}`` (:func:`parameter_table`), updated in place.
    combos : sequence of dict
        :func:`combinations`.
    """
    for nm in refused:
        mine = [c["text"] for c in combos if nm in c["coefficients"]]
        if mine:
            refused[nm]["reason"] = "the data determine only the combination " + "; ".join(mine) + ", not its terms"


def suggestion(name: str, logs: Sequence[Log], params: RobotParams) -> str:
    """What motion would determine a refused parameter, from how much the logs turn and
    translate the robot (its twist from the wheel angles).

    Parameters
    ----------
    name : str
        The parameter.
    logs : sequence of Log
    params : RobotParams
        The prior (its geometry).

    Returns
    -------
    str
        E.g. ``"add rotation while translating: ..."``.
    """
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


def column_rms(r: np.ndarray) -> np.ndarray:
    """The RMS of each row of ``r`` over its finite entries (NaN: not measured; 0 for a row with
    none)."""
    ok = np.isfinite(r)
    return np.sqrt(np.where(ok, r, 0.0) ** 2 @ np.ones(r.shape[1]) / np.maximum(ok.sum(axis=1), 1))


def channel_stds(preds: Sequence[dict], logs: Sequence[Log]) -> list[dict]:
    """Per log, channel -> the residuals' RMS per column (channel units), never below the
    declared noise: the maximum-likelihood noise levels of a fit whose misfit is model error.

    Parameters
    ----------
    preds : sequence of dict
        The logs' predictions (:func:`~omnictrl.identification._nlp.predictions`).
    logs : sequence of Log
        The same logs (their declared noise).

    Returns
    -------
    list of dict
        Per log, channel -> numpy.ndarray of the levels per column.
    """
    out = []
    for pr, lg in zip(preds, logs, strict=True):
        res = pr["y"] - pr["yhat"]
        row, mine = 0, {}
        for ch in pr["channels"]:
            decl = lg.std(ch)
            r = res[row:row + decl.size]
            row += decl.size
            mine[ch] = np.maximum(decl, column_rms(r))
        out.append(mine)
    return out


def column_labels(log: Log, channels: Sequence[str]) -> list[str]:
    """The names of the channels' columns (``theta1`` ..., ``omega1`` ..., ``gyro``, ``X``,
    ``Y``, ``phi``), in the order of a prediction's rows.

    Parameters
    ----------
    log : Log
        The log (its number of wheels).
    channels : sequence of str

    Returns
    -------
    list of str
    """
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


def nrmse(pred: dict) -> dict:
    """Fit per channel and overall: ``100 * ||y - yhat|| / ||y - mean(y)||`` (NRMSE, %).

    Parameters
    ----------
    pred : dict
        One log's prediction (:func:`~omnictrl.identification._nlp.predictions`).

    Returns
    -------
    dict
        ``{"log": name, "NRMSE %": mean over the columns, "channels": column -> NRMSE %}``.
    """
    y, yh = pred["y"], pred["yhat"]
    out: dict[str, float] = {}
    labels = column_labels(pred["log"], pred["channels"])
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
