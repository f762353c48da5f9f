"""The EKF's defences against what its model does not expect: readings no drive can produce
(dropped, an encoder re-anchored), and the recoveries that re-open a belief gone wrong (a gate
lock-out of the pose fixes, a velocity error the encoders keep contradicting), with their log
messages (see *Recovery* and *Plausibility* in the :class:`~omnictrl.estimation.EKF` notes)."""

from __future__ import annotations

import logging
import math

import numpy as np

from .. import sensors as S
from ._common import wrap_angle

__all__ = ["EKFRecovery"]

#: The EKF's logger: its records keep the name they have always had.
log = logging.getLogger(__package__ + ".ekf")


class EKFRecovery:
    """Plausibility and recoveries of the EKF (a mixin of :class:`~omnictrl.estimation.EKF`,
    whose belief and counters it updates)."""

    def _plausible(self, m: S.Measurement, y: np.ndarray, t_next: float) -> bool:
        """Whether ``m`` (``y``: its value in the model's units) is a reading a drive can produce
        (see *Plausibility* in the class notes); an implausible one is counted, and an
        implausible encoder count re-anchors its wheels."""
        kind = m.kind
        if kind == "gyro":
            if abs(float(y[0])) <= self.plausible_yaw_rate:
                return True
        elif kind == "encoders":
            th = self.index["theta"]
            # The belief is at the previous step; the reading at most one step and its age later.
            span = max(t_next - self.t, 0.0) + max(t_next - float(m.t_taken), 0.0) + self.dt
            d = np.abs(y - self._z[th])
            lim = self.plausible_speed * span + 10.0 * self._resolution
            if d.max() <= lim:
                return True
            bad = d > lim
            z, P = self._z.copy(), self._P.copy()
            idx = np.arange(th.start, th.stop)[bad]
            z[idx] = y[bad]
            self._enc_prev = None
            P[idx, :] = 0.0
            P[:, idx] = 0.0
            P[idx, idx] = self.encoders.angle_variance
            self._z, self._P = z, P
            last = self._buf[-1]
            last.z_post, last.P_post = z, P
        else:
            return True
        self.implausible[kind] += 1
        self._events.append(f"implausible {kind}")
        log.debug("EKF: an implausible %s reading at %.4g s was dropped", kind, float(m.t_taken))
        return False

    def _note_encoders(self, q: float, y: np.ndarray) -> None:
        """Track the run of encoder readings that fit no slip yet are far from the belief (NIS
        beyond the 99.9 % quantile): the filter's velocity, not the floor, is then wrong."""
        slip_free = self.slip_threshold is None or not math.isfinite(float(y[-1])) or y.size == self.nu
        if slip_free and q > self._enc_bound:
            self._enc_streak += 1
        else:
            self._enc_streak = 0

    def _after_update(self) -> None:
        """Count this update's slip (an update with a slipping wheel counts once). Then a
        *velocity recovery* when the filter, not the floor, is wrong: ``max_rejections``
        slip-free encoder readings in a row far from the belief, or a wheel scale estimate
        beyond three prior standard deviations (a rim that far off is a velocity error the scale
        absorbed). The velocities are re-opened by the drives' own speed, the scales reset
        to their prior and the slip compliances' variances re-opened to theirs, so the next
        readings put the velocity where the encoders say."""
        if "slip" in self._events:
            self.slips += 1
        z = self._z
        wild = None
        if self.estimate_wheel_scale:
            sc = np.arange(self.nz)[self.index["scale"]]
            wild = sc[np.abs(z[sc]) > 3.0 * self.wheel_scale_std]
        if self._enc_streak < self.max_rejections and (wild is None or wild.size == 0):
            return
        why = "a wheel scale beyond 3 prior standard deviations" if wild is not None and wild.size else f"{self.max_rejections} slip-free encoder readings in a row far from the belief"
        self._enc_streak = 0
        self.forced += 1
        self._events.append("recovery")
        # Once per filter (not per reset): a start-up slip re-opens the velocities routinely.
        (log.info if "velocity" not in self._told else log.debug)(
            "EKF: %s at t = %.4g s; re-opening the velocities (counted in forced and as a 'recovery' event)", why, self.t,
        )
        self._told.add("velocity")
        P = self._P.copy()
        if wild is not None and wild.size:
            z = z.copy()
            z[wild] = 0.0
            P[wild, :] = 0.0
            P[:, wild] = 0.0
            self._z = z
        P[3, 3] += self._recovery_speed**2
        P[4, 4] += self._recovery_speed**2
        P[5, 5] += self._recovery_yaw**2
        if self.estimate_wheel_scale:
            sc = np.arange(self.nz)[self.index["scale"]]
            P[sc, sc] = np.maximum(P[sc, sc], self.wheel_scale_std**2)
        if self.estimate_slip_compliance:
            cc = np.arange(self.nz)[self.index["compliance"]]
            P[cc, cc] = np.maximum(P[cc, cc], self.slip_compliance_std**2)
        self._P = P
        last = self._buf[-1]
        last.z_post, last.P_post = self._z, P

    def _reopen(self, z: np.ndarray, P: np.ndarray, kind: str, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The belief ``(z, P)`` re-opened for a recovery on a ``kind`` measurement ``y`` (see
        :meth:`_step_gated`); counted in :attr:`forced` and as a ``"recovery"`` event."""
        self.forced += 1
        self._events.append("recovery")
        (log.warning if kind not in self._told else log.debug)(
            "EKF: %d %s measurements rejected in a row at t = %.4g s; re-opening the belief and fusing the next one "
            "(counted in forced and as a 'recovery' event; said once per filter)",
            self._streak[kind], kind, self.t,
        )
        self._told.add(kind)
        if kind != "pose":
            return z, P
        nu = np.asarray(y, dtype=float) - z[:3]
        nu[2] = wrap_angle(nu[2])
        gap = max(self.t - self._last_fused.get(kind, self._t0), self.dt)
        P = P.copy()
        grow = np.zeros(self.nz)
        grow[:3] = nu**2
        grow[3:5] = (nu[0] ** 2 + nu[1] ** 2) / gap**2
        grow[5] = nu[2] ** 2 / gap**2
        P[np.diag_indices(self.nz)] += grow
        return z, P
