"""The kinematic residual of the wheel encoders and the gyro, and what is built on it: the
EKF's slip test (the slip bound it appends to an encoder reading), the MHE's (the angle noise
of a slipping wheel's interval), and the adaptive wheel-rate noise (:class:`RateNoiseEstimate`,
the EKF's and the MHE's).

The residual is what no body twist explains in a reading's wheel rates and yaw rate:
``v = C^T [rates, yaw_rate]``, ``C`` a basis of the left null space of the twist rows
(:meth:`omnictrl.estimation.EKF.kinematic_residual`). It leaves out the dynamics, so an
estimator whose own velocity is off does not read its error as slip or as noise.
"""

from __future__ import annotations

import math

import numpy as np

from .. import sensors as S
from ._common import chi2

__all__ = ["EKFSlipTest", "MHESlipTest", "RateNoiseEstimate"]

_INF = math.inf

#: Memory (s) of the adaptive wheel-rate noise's averages, and its cap (relative).
_RATE_MEMORY = 1.0
_RATE_CAP = 0.1


class RateNoiseEstimate:
    """The adaptive wheel-rate noise (``wheel_rate_noise="adaptive"`` of the EKF and the MHE):
    the relative variance ``j2`` of a white error of each wheel's rate, from the kinematic
    residual of the encoder readings.

    The residual ``v`` of one reading (what no body twist and the gyro explain,
    :meth:`EKF.kinematic_residual`) has the expected square ``tr(Sv)``, of which
    ``j2 * sum_i rates_i^2 |C_i|^2`` is the rate noise; ``j2`` is the ratio of their moments,
    each averaged over the last ``memory`` seconds, and capped at ``cap`` squared. The
    residual leaves out the dynamics, so an estimator whose own velocity is off does not read
    its error as noise."""

    __slots__ = ("memory", "cap", "num", "den")

    def __init__(self, memory: float = _RATE_MEMORY, cap: float = _RATE_CAP) -> None:
        self.memory, self.cap = float(memory), float(cap)
        self.num = self.den = 0.0

    def reset(self) -> None:
        self.num = self.den = 0.0

    def update(self, v: np.ndarray, Sv: np.ndarray, Cw: np.ndarray, rates: np.ndarray, j2: float, span: float) -> float:
        """Fold one reading in (``Sv`` computed with the level ``j2`` in use, ``span`` its
        time span in s); returns the new ``j2``."""
        w = float(np.sum(rates**2 * np.sum(Cw * Cw, axis=1)))
        num = float(v @ v) - (float(np.trace(Sv)) - j2 * w)
        a = min(1.0, span / self.memory)
        self.num += a * (num - self.num)
        self.den += a * (w - self.den)
        return min(max(self.num / self.den, 0.0), self.cap**2) if self.den > 0.0 else 0.0


def _left_null(rows: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of the vectors ``c`` with ``c^T rows = 0``."""
    u, sv, _ = np.linalg.svd(rows, full_matrices=True)
    rank = int(np.sum(sv > 1e-12 * max(sv.max(), 1.0)))
    return u[:, rank:]


class EKFSlipTest:
    """The EKF's kinematic slip test (a mixin of :class:`~omnictrl.estimation.EKF`, whose
    attributes it reads): see *Slip* in the EKF's notes."""

    def _init_slip_test(self) -> None:
        """The slip test's fixed parts: the twist rows, their left null spaces and the bounds."""
        robot, r = self.robot, float(self.robot.params.r)
        # Wheel rates of a body twist [vx, vy, omega] (rad/s; the kinematic slip test).
        self._twist_rows = np.asarray(robot.params.A, dtype=float).T / r
        # Left null spaces of the slip test's rows (wheels; wheels and gyro): what no twist explains.
        self._slip_null = {g: _left_null(np.vstack([self._twist_rows, [[0.0, 0.0, 1.0]]]) if g else self._twist_rows) for g in (False, True)}
        # The one-dof case as floats: the null vector (wheels, then gyro) and the sum of the wheels' squares.
        self._slip_c1 = {g: tuple(float(v) for v in C[:, 0]) if C.shape[1] == 1 else () for g, C in self._slip_null.items()}
        self._slip_c1sq = {g: float(np.sum(C[: robot.nu, 0] ** 2)) if C.shape[1] == 1 else 0.0 for g, C in self._slip_null.items()}
        self._slip_bound1 = float(chi2.ppf(chi2.cdf(self.slip_threshold**2, 1), 1)) if self.slip_threshold is not None else math.inf
        self._slip_chi2: dict[int, float] = {}

    def _with_slip_bound(self, prepared: tuple[str, np.ndarray], m: S.Measurement, gyro_now: tuple[float, float] | None) -> tuple[str, np.ndarray]:
        """An encoder reading with its slip bound appended (the kinematic test of *Slip*): the
        ``slip_threshold`` when its wheel rates and the gyro (``gyro_now``: the update's
        reading, time and value) are no one body twist, ``inf`` (no slip) when they are or the
        test cannot be made."""
        kind, y = prepared
        if self.slip_threshold is None:
            return prepared
        n = self.nu
        out = np.empty(n + 1)
        out[:n] = y
        t = float(m.t_taken)
        g_now = gyro_now[1] if gyro_now is not None and abs(gyro_now[0] - t) <= 0.5 * self.dt else None
        prev, g_prev = self._enc_prev, self._gyro_prev
        self._enc_prev, self._gyro_prev = (t, y), g_now
        if n <= 3 and self.gyro is None:
            out[n] = self.slip_threshold  # no redundancy: the innovation alone
            return kind, out
        out[n] = _INF
        if prev is None or not 0.0 < t - prev[0] <= 3.0 * self.dt:
            return kind, out
        span = t - prev[0]
        C = self._slip_null[g_now is not None]
        dof = C.shape[1]
        if dof <= 0:
            return kind, out
        if dof == 1 and not self.estimate_wheel_scale and not self.estimate_slip_compliance and not self.wheel_rate_noise:
            # The common case (three wheels and a gyro) in plain floats: a few microseconds.
            c = self._slip_c1[g_now is not None]
            v = sum(ci * (a - b) for ci, a, b in zip(c, y.tolist(), prev[1].tolist())) / span
            Sv = self._slip_c1sq[g_now is not None] * self._enc_rate_var / (span * span)
            if g_now is not None:
                ib = self.index["bias"].start
                b, vb = (float(self._z[ib]), float(self._P[ib, ib])) if self.estimate_gyro_bias else (0.0, 0.0)
                rg = float(self._R["gyro"][0, 0])
                g, vg = (g_now, rg) if g_prev is None else (0.5 * (g_now + g_prev), 0.5 * rg)
                v += c[n] * (g - b)
                Sv += c[n] * c[n] * (vg + vb)
            if v * v / Sv > self._slip_bound1:
                out[n] = self.slip_threshold
            return kind, out
        rates = (y - prev[1]) / span
        var = np.full(n, self._enc_rate_var / (span * span))
        if self.estimate_slip_compliance:
            # What the contacts' creep adds to the rates under the step's torque.
            u_last = self._buf[-1].u
            if u_last is not None:
                cc = self.index["compliance"]
                rates = rates - self._z[cc] * u_last
                var = var + u_last**2 * np.diag(self._P)[cc]
        if self.estimate_wheel_scale:
            sc = self.index["scale"]
            rates = rates / (1.0 + self._z[sc])
            var = var + rates**2 * np.diag(self._P)[sc]
        j2 = float(self._rate_var[0])
        if j2:
            var = var + j2 * rates**2
        # The weighted least-squares residual of [rates, gyro] = rows @ twist: with C a basis of
        # the left null space of the rows, chi2 = v^T (C^T diag(var) C)^-1 v, v = C^T [rates,
        # gyro] (exact, and no least-squares solve per reading).
        yaw, yaw_var = None, 0.0
        if g_now is not None:
            ib = self.index["bias"]
            b, vb = (float(self._z[ib.start]), float(self._P[ib.start, ib.start])) if self.estimate_gyro_bias else (0.0, 0.0)
            rg = self._R["gyro"][0, 0]
            g, vg = (g_now, rg) if g_prev is None else (0.5 * (g_now + g_prev), 0.5 * rg)
            yaw, yaw_var = g - b, vg + vb
        v, Sv, Cw = self.kinematic_residual(rates, var, yaw, yaw_var)
        q = float(v[0] * v[0] / Sv[0, 0]) if dof == 1 else float(v @ np.linalg.solve(Sv, v))
        if self._adaptive:
            self._adapt_rate_noise(v, Sv, Cw, rates, j2, span)
        bound = self._slip_chi2.get(dof)
        if bound is None:
            bound = self._slip_chi2[dof] = float(chi2.ppf(chi2.cdf(self.slip_threshold**2, 1), dof))
        if q > bound:
            out[n] = self.slip_threshold
        return kind, out

    def _adapt_rate_noise(self, v: np.ndarray, Sv: np.ndarray, Cw: np.ndarray, rates: np.ndarray, j2: float, span: float) -> None:
        """One reading's update of the adaptive wheel-rate noise (see :class:`RateNoiseEstimate`)."""
        self._rate_var[0] = self._rate_est.update(v, Sv, Cw, rates, j2, span)


class MHESlipTest:
    """The MHE's reading of the kinematic residual (a mixin of :class:`~omnictrl.estimation.MHE`,
    whose window it reads): the adaptive wheel-rate noise and the slips of the window's nodes."""

    def _check_encoders(self, ms: list[S.Measurement]) -> None:
        """This update's encoder reading, as the EKF's slip test sees it: its count increments
        since the last reading, with the gyro's reading of the same time (less the present
        node's bias; scale and creep removed at the present node's estimates). Folded into the
        adaptive wheel-rate noise, and, beyond ``slip_threshold``, a slip: each wheel whose rate
        misses the least-squares twist by more than the threshold gets its miss as the angle
        noise of the interval."""
        ekf, ix = self._ekf, self.index
        enc = next((m for m in ms if m.kind == "encoders"), None)
        if enc is None:
            return
        t, y = float(enc.t_taken), ekf.encoders.angles(enc.value)
        prev, self._enc_prev = self._enc_prev, (t, y)
        if prev is None or not 0.0 < t - prev[0] <= 3.0 * self.dt:
            g = next((m for m in ms if m.kind == "gyro"), None)
            self._gyro_prev = None if g is None else float(np.asarray(g.value).ravel()[0])
            return
        span = t - prev[0]
        z = self._w[self._zb[self._k - self._start]]
        rates = (y - prev[1]) / span
        if ekf.estimate_slip_compliance:
            rates = rates - z[ix["compliance"]] * self._U[:, max(self._k - self._start - 1, 0)]
        if ekf.estimate_wheel_scale:
            rates = rates / (1.0 + z[ix["scale"]])
        var = 2.0 * ekf.encoders.angle_variance / span**2 + self._j2 * rates**2
        g = next((m for m in ms if m.kind == "gyro" and abs(float(m.t_taken) - t) <= 0.5 * self.dt), None)
        g_now = None if g is None else float(np.asarray(g.value).ravel()[0])
        g_prev, self._gyro_prev = self._gyro_prev, g_now
        yaw, yaw_var = None, 0.0
        if g_now is not None:
            # The yaw rate over the increment: the mean of the readings at both ends (as the EKF).
            rg = float(self._R["gyro"][0, 0])
            yaw, yaw_var = (g_now, rg) if g_prev is None else (0.5 * (g_now + g_prev), 0.5 * rg)
            yaw -= float(z[ix["bias"]][0]) if self.estimate_gyro_bias else 0.0
        if yaw is None and self.nu <= 3:
            return
        v, Sv, Cw = ekf.kinematic_residual(rates, var, yaw, yaw_var)
        if self._adaptive:
            self._j2 = self._rate_est.update(v, Sv, Cw, rates, self._j2, span)
        if self.slip_threshold is None or v.size == 0:
            return
        q = float(v @ np.linalg.solve(Sv, v))
        if q <= float(chi2.ppf(chi2.cdf(self.slip_threshold**2, 1), v.size)):
            return
        # Each wheel's miss against the prior (the warm start's wheel speeds at the present
        # node), as the EKF's innovation: the wheel that slipped, not all that the residual
        # touches.
        i = self._k - self._start
        miss = rates - self._wheel_speeds(self._guess[self._zb[i]][:6])
        big = np.abs(miss) > self.slip_threshold * np.sqrt(var)
        if np.any(big):
            self.slips += 1
            self._events.append("slip")
            self._slipvar[big, i] = np.maximum(self._slipvar[big, i], (miss[big] * span) ** 2)

