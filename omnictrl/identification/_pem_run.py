"""``identify(method="prediction-error")``: the smoothing, the cross-validation of the horizon,
the final fit (re-weighted by the estimated noise) and its statistics as an Identification."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from .._interrupt import interruptible
from ._model import PARAMS
from ._nlp import bounds, parameter_scales
from ._pem import CV_TOL, HORIZONS, LM_TOL, fit, fit_weights, folds_of, residual_levels, score, window_predictions, windows
from ._smoother import smooth
from ._statistics import combinations, determined, directions, explain_refusals, nrmse, parameter_table
from .result import WORSE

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
    f = fit(s.prior, use, s.est, P0, pscale, lb, ub, max_iter=s.opts["max_iter"], time_limit=left, start=start, tol=tol,
            huber=s.huber if s.loss == "huber" else None)
    s.iterations.append(max(f.iterations, 0))
    return f


def _longest_stretch(lg) -> float:
    """The longest stretch of a log between gaps in its time stamps (s)."""
    edges = [0, *[k + 1 for k, _, _ in lg.gaps()], lg.rows]
    return max(float(lg.t[b - 1] - lg.t[a]) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a)


def _cross_validate(s: Any, sms, stds, P0, pscale, lb, ub, horizons, start=None) -> dict:
    """Each candidate horizon fitted on all folds but one and scored on the one held back
    (prediction error ``SCORE_HORIZON`` ahead); also the prior's score on the same windows."""
    # The yardstick's horizon: at most half the shortest log and one fold of it (a fold needs
    # a scoring window that starts in it; a 3 s log in 3 folds held none of 1.5 s).
    sh = min(SCORE_HORIZON, *(min(0.5 * lg.duration, lg.duration / max(s.folds, 1), _longest_stretch(lg)) for lg in s.logs))
    score_ws = [windows(s.prior, lg, sm, sh, sh / 2, s.max_step) for lg, sm in zip(s.logs, sms, strict=True)]
    sfold = folds_of(score_ws, s.folds)
    out: dict = {"score_horizon": sh, "folds": s.folds, "candidates": {}}
    fits = {}
    warm = start
    unit = "mm" if all("pose" in lg.channels for lg in s.logs) else "(whitened)"
    for h in horizons:
        wss = [windows(s.prior, lg, sm, h, h, s.max_step, w) for lg, sm, w in zip(s.logs, sms, stds, strict=True)]
        # Loose fits (they rank the horizons), each from the last horizon's: the chosen one
        # is refined to LM_TOL after.
        full = _fit_all(s, wss, P0, pscale, lb, ub, start=warm, tol=CV_TOL if len(horizons) > 1 else LM_TOL)
        warm = full.q
        fits[h] = (full, wss)
        s.last = (full, wss, h, f"the cross-validation cut short (horizon {h:g} s fitted, not scored against the others)")
        if s.folds < 2:
            continue
        wf = folds_of(wss, s.folds)
        held, prior_held = [], []
        for k in range(s.folds):
            f = _fit_all(s, wss, P0, pscale, lb, ub, start=full.q, keep=[fo != k for fo in wf], tol=CV_TOL)
            test = [w.subset(fo == k) for w, fo in zip(score_ws, sfold, strict=True)]
            test = [w for w in test if w.count]
            if test:  # a fold without a scoring window (gaps, a short log) is not scored
                held.append(score(s.prior, test, f.P))
                prior_held.append(score(s.prior, test, P0))
        good = [i for i, v in enumerate(held) if math.isfinite(v) and math.isfinite(prior_held[i])]
        if not good:
            _progress.info("identify: horizon %g s: no block of the logs held a %g s window to score", h, sh)
            continue
        out["candidates"][h] = {"held-out": float(np.sqrt(np.mean(np.square([held[i] for i in good])))),
                                "per fold": [float(v) for v in held], "prior": float(np.sqrt(np.mean(np.square([prior_held[i] for i in good])))),
                                "folds scored": len(good)}
        k = 1e3 if unit == "mm" else 1.0
        _progress.info("identify: horizon %g s, held-out %g s-ahead error %.4g %s (prior %.4g)", h, sh,
                       k * out["candidates"][h]["held-out"], unit, k * out["candidates"][h]["prior"])
    if out["candidates"]:
        # The one-standard-error rule of cross-validation: the longest horizon whose held-out
        # error is within one standard error (over the folds) of the smallest. A longer window
        # leans less on its initial state, whose smoothed estimate's own error the fit reads as
        # dynamics (an independent check: at 0.5 s the mass of a model-exact robot came out
        # 5 std high, at 2 s within 1.3), so it wins where the shorter one is not clearly better.
        c = out["candidates"]
        low = min(c, key=lambda h: c[h]["held-out"])
        folds = [v for v in c[low]["per fold"] if math.isfinite(v)]
        se = float(np.std(folds, ddof=1) / math.sqrt(len(folds))) if len(folds) > 1 else 0.0
        best = max(h for h in c if c[h]["held-out"] <= c[low]["held-out"] + se)
        out["smallest held-out"], out["standard error"] = low, se
    else:
        best = horizons[0]
    out["chosen"] = best
    return out, fits[best]


@dataclass
class _Run:
    """Where the fits ended: the last finished one, its windows and smoothed states, the noise
    levels that weighted it, and how it got there."""

    f: Any
    wss: list
    sms: list
    stds: list
    h: float
    cv: dict
    horizons: tuple
    solves: int = 1  # fits at the chosen horizon (1 at the declared noise, then re-weighted ones)
    levels_done: bool = False  # the levels that weighted the last fit are its own residuals'
    interrupted: str | None = None


def _fits(s: Any, sms, P0, pscale, lb, ub) -> _Run:
    """The cross-validation, the chosen horizon's refinement and (``noise="estimate"``) the
    re-weighting; a Ctrl-C after the first finished fit keeps the last finished one."""
    hub = s.huber if s.loss == "huber" else None
    stds = [fit_weights(lg, None, s.channels) for lg in s.logs]
    horizons = HORIZONS if s.horizon == "auto" else (s.horizon,)
    # "auto" tries only the horizons every log holds two windows of, one in each fold (the
    # smallest always fits: identify checked it).
    horizons = tuple(h for h in horizons if all(lg.duration >= h * max(s.folds, 2) - 0.5 * lg.period for lg in s.logs)) or horizons[:1]
    s.last = None
    run = None
    try:
        with interruptible():
            cv, (f, wss) = _cross_validate(s, sms, stds, P0, pscale, lb, ub, horizons)
            run = _Run(f, wss, sms, stds, cv["chosen"], cv, horizons)
            s.last = (f, wss, run.h, "the chosen horizon's fit not refined")
            if len(horizons) > 1:
                run.f = _fit_all(s, wss, P0, pscale, lb, ub, start=f.q)
            s.last = (run.f, wss, run.h, "no re-weighting by the estimated noise")
            if s.noise == "estimate" and run.f.status == "converged":
                for _ in range(4):
                    new = residual_levels(s.prior, run.wss, run.f.P, run.stds)
                    if all(np.allclose(a[ch], b[ch], rtol=0.05, atol=0.0) for a, b in zip(new, run.stds, strict=True) for ch in a):
                        run.levels_done = True
                        break
                    # The smoother too reads the channels at the estimated levels: a gyro 20x
                    # noisier than declared, trusted at its declared level, biased the states.
                    sm_new = [smooth(s.prior, lg, hub, w, (sm.jerk, sm.slip)) for lg, w, sm in zip(s.logs, new, run.sms, strict=True)]
                    w_new = [windows(s.prior, lg, sm, run.h, run.h, s.max_step, w) for lg, sm, w in zip(s.logs, sm_new, new, strict=True)]
                    f_new = _fit_all(s, w_new, P0, pscale, lb, ub, start=run.f.q)
                    run.stds, run.sms, run.wss, run.f, run.solves, run.levels_done = new, sm_new, w_new, f_new, run.solves + 1, True
                    s.last = (run.f, run.wss, run.h, "the re-weighting by the estimated noise not settled")
    except KeyboardInterrupt:
        if s.last is None:  # no fit finished: nothing to give
            raise
        f, wss, h, missing = s.last
        if run is None:
            run = _Run(f, wss, sms, stds, h, {"score_horizon": SCORE_HORIZON, "folds": s.folds, "candidates": {}, "chosen": h}, horizons)
        elif run.wss is not wss:  # cut inside a re-weighted fit: the one before, at its levels
            run.f, run.wss, run.h = f, wss, h
        run.interrupted = f"interrupted: partial result after {len(s.iterations)} fit(s): {missing}" + (", no validation" if s.vlogs else "")
        _progress.info("identify: %s", run.interrupted)
    return run


def _slope_check(s: Any, run: _Run, P0_of) -> dict | None:
    """With a pose in every log and the floor's slope neither estimated nor in the prior: the
    held-out error at the chosen horizon with the slope estimated too (the message suggests it
    when it is under 0.8x this fit's). A tilted floor is a world force no inertia or friction
    imitates: on the plant family, a fit without it predicted worse than the lumped model."""
    cand = run.cv.get("final") or run.cv["candidates"].get(run.h)  # at the same noise levels and states as below
    if (cand is None or run.interrupted is not None or s.prior.has_slope or "slope_x" in s.est or "slope_y" in s.est
            or not all("pose" in lg.channels for lg in s.logs)):
        return None
    est2 = (*s.est, "slope_x", "slope_y")
    s2 = replace(s, est=est2, iterations=[], last=None)
    P0, pscale = P0_of(est2)
    lb, ub, _ = bounds(est2, P0, pscale, len(est2))
    cv2, _ = _cross_validate(s2, run.sms, run.stds, P0, pscale, lb, ub, (run.h,))
    held = cv2["candidates"][run.h]["held-out"]
    return {"held-out": held, "ratio": held / cand["held-out"]}


def run_pem(s: Any) -> dict:
    """The prediction-error identification of the checked arguments ``s`` (identify's
    ``_Setup``): the Identification's fields (and ``Pest``, the full parameter vector)."""
    t0 = time.perf_counter()
    s.deadline, s.iterations = t0 + s.opts["time_limit"], []
    hub = s.huber if s.loss == "huber" else None
    sms = [smooth(s.prior, lg, hub) for lg in s.logs]
    _progress.info("identify: smoothed the states of %d log(s) in %.1f s", len(s.logs), time.perf_counter() - t0)
    P0, pscale = parameter_scales(s.prior, s.est)
    lb, ub, _ = bounds(s.est, P0, pscale, len(s.est))
    run = _fits(s, sms, P0, pscale, lb, ub)
    f, h = run.f, run.h
    if run.solves > 1 and run.interrupted is None and run.h in run.cv["candidates"]:
        # The reported model is the re-weighted one: its own held-out error (the ranking of the
        # horizons was at the declared levels).
        try:
            with interruptible():
                cvf, _ = _cross_validate(replace(s, iterations=[], last=None), run.sms, run.stds, P0, pscale, lb, ub, (run.h,), start=f.q)
            if run.h in cvf["candidates"]:
                run.cv["final"] = cvf["candidates"][run.h]
        except KeyboardInterrupt:
            run.interrupted = (f"interrupted: partial result after {len(s.iterations)} fit(s): the held-out error of the re-weighted fit "
                               "not measured" + (", no validation" if s.vlogs else ""))
    try:
        with interruptible():  # after the re-weighted fit's own held-out error: it compares with that
            hint = _slope_check(s, run, lambda est: parameter_scales(s.prior, est))
    except KeyboardInterrupt:
        hint = None
        run.interrupted = f"interrupted: partial result after {len(s.iterations)} fit(s): the check of the floor's slope cut short" + (
            ", no validation" if s.vlogs else "")
    if hint is not None:
        run.cv["with slope"] = hint
    fields = _statistics(s, run, pscale, lb)
    preds = [window_predictions(s.prior, lg, sm, h, s.max_step, f.P) for lg, sm in zip(s.logs, run.sms, strict=True)]
    for pr in preds:
        pr["use"] = "estimation"
    fitd = {"estimation": [nrmse(pr) for pr in preds], "validation": []}
    if s.vlogs and run.interrupted is None:
        vs = [smooth(s.prior, lg, hub) for lg in s.vlogs]
        vp = [window_predictions(s.prior, lg, sm, h, s.max_step, f.P) for lg, sm in zip(s.vlogs, vs, strict=True)]
        for pr in vp:
            pr["use"] = "validation"
        fitd["validation"] = [nrmse(pr) for pr in vp]
        fitd["validation, prior"] = [nrmse(window_predictions(s.prior, lg, sm, h, s.max_step, P0)) for lg, sm in zip(s.vlogs, vs, strict=True)]
        preds += vp
    fields.update(noise=s.noise if (run.levels_done or s.noise == "declared") else "declared", fit=fitd, status=f.status,
                  converged=f.status == "converged", message=_message(s, run), iterations=sum(s.iterations),
                  solve_time=time.perf_counter() - t0, solves=run.solves, predictions=preds, horizon=h, cv=run.cv,
                  noise_std=[{ch: v.tolist() for ch, v in w.items() if np.isfinite(v).all()} for w in run.stds], Pest=f.P,
                  interrupted=run.interrupted)
    return fields


def _statistics(s: Any, run: _Run, pscale, lb) -> dict:
    """The estimates' intervals, identifiability and information (``_statistics``) of the last fit."""
    f = run.f
    idx = [PARAMS.index(nm) for nm in s.est]
    # Relative units: the prior's scale, or the estimate's magnitude where that is larger (a
    # yaw damping or slope from a prior of 0 has only a floor of 0.01 as its scale, on which a
    # well-determined 0.4 +- 0.05 would count as undetermined). Never smaller than the prior's.
    big = np.maximum(pscale[idx], np.abs(f.P[idx]))
    sc = pscale.copy()
    sc[idx] = big
    raw = {"e": f.e, "J": f.J * (big / pscale[idx])[None, :], "x": f.q, "pscale": sc, "data": [SimpleNamespace(W=w.Wt) for w in run.wss]}
    d = directions(raw, idx, s.max_relative_std)
    ident, cov, sd, corr = determined(d, s.est)
    theta = f.P[idx]
    values, stds_out, intervals, refused = parameter_table(d, s.est, theta, ident, sd, s.max_relative_std, s.logs, s.prior)
    combos = combinations(d, s.est, theta, ident)
    explain_refusals(refused, combos)
    eig = [{"value": float(d.lam[k]), "relative std": float(d.rel_std[k]), "vector": d.vec[:, k].tolist(), "determined": bool(d.good[k])}
           for k in range(len(s.est))]
    return dict(values=values, std=stds_out, intervals=intervals, covariance=cov, correlation=corr, identifiable=ident, refused=refused,
                combinations=combos, fim=d.fim, eigen=eig, residual_std=math.sqrt(d.s2), scales={nm: float(d.scale[j]) for j, nm in enumerate(s.est)},
                at_bound=[nm for j, nm in enumerate(s.est) if f.q[j] <= lb[j] + 1e-4 * max(1.0, abs(lb[j]))])


def _message(s: Any, run: _Run) -> str:
    """What the fit did: its status, the horizon and how it was chosen, the held-out error, the
    noise levels."""
    f, h, cv = run.f, run.h, run.cv
    cand = cv.get("final") or cv["candidates"].get(h)
    pose = all("pose" in lg.channels for lg in s.logs)
    msg = (f"prediction-error fit {f.status} ({f.iterations} Gauss-Newton iteration{'s' if f.iterations != 1 else ''} in the last fit, "
           f"{sum(s.iterations)} in all) at a {h:g} s horizon"
           + (f", chosen by {s.folds}-fold cross-validation among {', '.join(f'{x:g}' for x in run.horizons)} s"
              if len(run.horizons) > 1 and cv["candidates"].get(h) else "")
           + ("" if cand or s.folds < 2 else f" (not cross-validated: no block of the logs held a {cv['score_horizon']:g} s window to score)")
           + (f"; held-out {cv['score_horizon']:g} s-ahead position error {cand['held-out'] * 1e3:.3g} mm against the prior's "
              f"{cand['prior'] * 1e3:.3g} mm ({cand['held-out'] / cand['prior']:.3g}x)" if cand and pose else ""))
    if cand and cand["held-out"] > WORSE * cand["prior"]:
        msg += ("; the identified model predicts the held-out blocks worse than the prior: keep the prior, or find why (a term "
                "the model lacks: a slope, a drive's dead band, slip; too little excitation)")
    hint = cv.get("with slope")
    if hint is not None and hint["ratio"] < 0.8:
        msg += (f"; estimating the floor's slope too would cut the held-out error to {hint['held-out'] * 1e3:.3g} mm "
                f"({hint['ratio']:.2g}x): add 'slope' to estimate")
    if s.noise == "estimate" and not run.levels_done:
        msg += (" (noise levels not estimated: the declared levels weighted it)" if run.interrupted is not None else
                " (noise levels not estimated: the fit did not converge, so the declared levels weighted it)")
    elif run.solves > 1:
        msg += f" (the last of {run.solves} fits at that horizon: 1 at the declared noise, {run.solves - 1} re-weighted by the estimated noise)"
    return msg
