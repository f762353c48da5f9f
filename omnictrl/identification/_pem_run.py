"""``identify(method="prediction-error")``: the smoothing, the cross-validation of the horizon,
the final fit (re-weighted by the estimated noise) and its statistics as an Identification."""

from __future__ import annotations

import logging
import math
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from ._model import PARAMS
from ._nlp import bounds, parameter_scales
from ._pem import CV_TOL, HORIZONS, LM_TOL, fit, fit_weights, folds_of, residual_levels, score, window_predictions, windows
from ._smoother import smooth
from ._statistics import combinations, determined, directions, explain_refusals, nrmse, parameter_table

__all__ = ["run_pem", "SCORE_HORIZON"]

_progress = logging.getLogger("omnictrl.progress")

#: The yardstick of the cross-validation and of the reported out-of-sample error: the
#: prediction error this many seconds ahead (s; at most half of the shortest log).
SCORE_HORIZON = 2.0


def _fit_all(s: Any, wss, P0, pscale, lb, ub, start=None, keep=None, tol=LM_TOL):
    """One fit on all windows (or on those where ``keep`` per log is True)."""
    use = wss if keep is None else [w.subset(k) for w, k in zip(wss, keep, strict=True)]
    use = [w for w in use if w.count]
    left = s.deadline - time.perf_counter()  # one time limit for all the fits together
    f = fit(s.prior, use, s.est, P0, pscale, lb, ub, max_iter=s.opts["max_iter"], time_limit=left, start=start, tol=tol)
    s.iterations.append(max(f.iterations, 0))
    return f


def _cross_validate(s: Any, sms, stds, P0, pscale, lb, ub, horizons) -> dict:
    """Each candidate horizon fitted on all folds but one and scored on the one held back
    (prediction error ``SCORE_HORIZON`` ahead); also the prior's score on the same windows."""
    shortest = min(lg.duration for lg in s.logs)
    sh = min(SCORE_HORIZON, 0.5 * shortest)
    score_ws = [windows(s.prior, lg, sm, sh, sh / 2, s.max_step) for lg, sm in zip(s.logs, sms, strict=True)]
    sfold = folds_of(score_ws, s.folds)
    out: dict = {"score_horizon": sh, "folds": s.folds, "candidates": {}}
    fits = {}
    warm = None
    for h in horizons:
        wss = [windows(s.prior, lg, sm, h, h, s.max_step, w) for lg, sm, w in zip(s.logs, sms, stds, strict=True)]
        # Loose fits (they rank the horizons), each from the last horizon's: the chosen one
        # is refined to LM_TOL after.
        full = _fit_all(s, wss, P0, pscale, lb, ub, start=warm, tol=CV_TOL if len(horizons) > 1 else LM_TOL)
        warm = full.q
        fits[h] = (full, wss)
        if s.folds < 2:
            continue
        wf = folds_of(wss, s.folds)
        held, prior_held = [], []
        for k in range(s.folds):
            f = _fit_all(s, wss, P0, pscale, lb, ub, start=full.q, keep=[fo != k for fo in wf], tol=CV_TOL)
            test = [w.subset(fo == k) for w, fo in zip(score_ws, sfold, strict=True)]
            test = [w for w in test if w.count]
            held.append(score(s.prior, test, f.P))
            prior_held.append(score(s.prior, test, P0))
        out["candidates"][h] = {"held-out": float(np.sqrt(np.mean(np.square(held)))), "per fold": [float(v) for v in held],
                                "prior": float(np.sqrt(np.mean(np.square(prior_held))))}
        _progress.info("identify: horizon %g s, held-out %g s-ahead error %.4g (prior %.4g)", h, sh, out["candidates"][h]["held-out"],
                       out["candidates"][h]["prior"])
    if out["candidates"]:
        best = min(out["candidates"], key=lambda h: out["candidates"][h]["held-out"])
    else:
        best = horizons[0]
    out["chosen"] = best
    return out, fits[best]


def run_pem(s: Any):
    """The prediction-error identification of the checked arguments ``s`` (identify's
    ``_Setup``): ``(Identification fields as a dict, the final fit)``."""
    t0 = time.perf_counter()
    s.deadline, s.iterations = t0 + s.opts["time_limit"], []
    sms = [smooth(s.prior, lg) for lg in s.logs]
    _progress.info("identify: smoothed the states of %d log(s) in %.1f s", len(s.logs), time.perf_counter() - t0)
    P0, pscale = parameter_scales(s.prior, s.est)
    lb, ub, _ = bounds(s.est, P0, pscale, len(s.est))
    stds = [fit_weights(lg, None, s.channels) for lg in s.logs]
    horizons = HORIZONS if s.horizon == "auto" else (s.horizon,)
    # "auto" tries only the horizons every log holds a window of in each fold (the smallest
    # always fits: identify checked it).
    fits_in = [h for h in horizons if all(lg.duration >= h * s.folds + lg.period for lg in s.logs)]
    horizons = tuple(fits_in) or horizons[:1]
    cv, (f, wss) = _cross_validate(s, sms, stds, P0, pscale, lb, ub, horizons)
    h = cv["chosen"]
    if len(horizons) > 1:
        f = _fit_all(s, wss, P0, pscale, lb, ub, start=f.q)
    solves = 1
    if s.noise == "estimate":
        for _ in range(4):
            new = residual_levels(s.prior, wss, f.P, stds)
            if all(np.allclose(a[ch], b[ch], rtol=0.05, atol=0.0) for a, b in zip(new, stds, strict=True) for ch in a):
                break
            stds = new
            wss = [windows(s.prior, lg, sm, h, h, s.max_step, w) for lg, sm, w in zip(s.logs, sms, stds, strict=True)]
            f = _fit_all(s, wss, P0, pscale, lb, ub, start=f.q)
            solves += 1
    idx = [PARAMS.index(nm) for nm in s.est]
    # Relative units: the prior's scale, or the estimate's magnitude where that is larger (a
    # yaw damping or slope from a prior of 0 has only a floor of 0.01 as its scale, on which a
    # well-determined 0.4 +- 0.05 would count as undetermined). Never smaller than the prior's.
    big = np.maximum(pscale[idx], np.abs(f.P[idx]))
    sc = pscale.copy()
    sc[idx] = big
    raw = {"e": f.e, "J": f.J * (big / pscale[idx])[None, :], "x": f.q, "pscale": sc, "data": [SimpleNamespace(W=w.Wt) for w in wss]}
    d = directions(raw, idx, s.max_relative_std)
    ident, cov, sd, corr = determined(d, s.est)
    theta = f.P[idx]
    values, stds_out, intervals, refused = parameter_table(d, s.est, theta, ident, sd, s.max_relative_std, s.logs, s.prior)
    combos = combinations(d, s.est, theta, ident)
    explain_refusals(refused, combos)
    at_bound = [nm for j, nm in enumerate(s.est) if f.q[j] <= lb[j] + 1e-4 * max(1.0, abs(lb[j]))]
    preds = [window_predictions(s.prior, lg, sm, h, s.max_step, f.P) for lg, sm in zip(s.logs, sms, strict=True)]
    for pr in preds:
        pr["use"] = "estimation"
    fitd = {"estimation": [nrmse(pr) for pr in preds], "validation": []}
    if s.vlogs:
        vs = [smooth(s.prior, lg) for lg in s.vlogs]
        vp = [window_predictions(s.prior, lg, sm, h, s.max_step, f.P) for lg, sm in zip(s.vlogs, vs, strict=True)]
        for pr in vp:
            pr["use"] = "validation"
        fitd["validation"] = [nrmse(pr) for pr in vp]
        fitd["validation, prior"] = [nrmse(window_predictions(s.prior, lg, sm, h, s.max_step, P0)) for lg, sm in zip(s.vlogs, vs, strict=True)]
        preds += vp
    eig = [{"value": float(d.lam[k]), "relative std": float(d.rel_std[k]), "vector": d.vec[:, k].tolist(), "determined": bool(d.good[k])}
           for k in range(len(s.est))]
    converged = f.status == "converged"
    cand = cv["candidates"].get(h)
    msg = (f"prediction-error fit {f.status} ({f.iterations} Gauss-Newton iterations) at a {h:g} s horizon"
           + (f", chosen by {s.folds}-fold cross-validation among {', '.join(f'{x:g}' for x in horizons)} s" if len(horizons) > 1 and cand else "")
           + (f"; held-out {cv['score_horizon']:g} s-ahead position error {cand['held-out'] * 1e3:.3g} mm against the prior's "
              f"{cand['prior'] * 1e3:.3g} mm ({cand['held-out'] / cand['prior']:.3g}x)" if cand and "pose" in s.logs[0].channels else ""))
    fields = dict(values=values, std=stds_out, intervals=intervals, covariance=cov, correlation=corr, identifiable=ident, refused=refused,
                  combinations=combos, fim=d.fim, eigen=eig, fit=fitd, status=f.status, converged=converged, message=msg, iterations=sum(s.iterations),
                  solve_time=time.perf_counter() - t0, residual_std=math.sqrt(d.s2), solves=solves, predictions=preds,
                  scales={nm: float(d.scale[j]) for j, nm in enumerate(s.est)}, at_bound=at_bound, horizon=h, cv=cv,
                  noise_std=[{ch: v.tolist() for ch, v in w.items() if np.isfinite(v).all()} for w in stds], Pest=f.P)
    return fields
