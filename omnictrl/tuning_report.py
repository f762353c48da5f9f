"""What the wheel-velocity loop's analysis reports: :class:`LoopReport` (margins, peak
sensitivity, modal coupling and step figures of the coupled loop) and, for the digital loop at
its control period, :class:`SampledMargins`.

:func:`omnictrl.tuning.analyse_loop` computes them; they are re-exported there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from . import _display as _d
from .velocity_loop import PIGains

__all__ = ["LoopReport", "SampledMargins"]


@dataclass(frozen=True)
class SampledMargins:
    """Margins of the digital loop: the PI as it runs, on the zero-order-hold plant at ``dt``.

    Attributes
    ----------
    dt : float
        Control period (s); the frequencies reach the Nyquist frequency ``pi / dt``.
    delay : int
        Samples of computation delay in the loop.
    gain_margins, phase_margins, crossovers : numpy.ndarray
        Per mode, as in :class:`LoopReport` (gain margin a factor, finite now: the hold and the
        delay make the phase reach -180 deg; phase margin in deg; gain crossover in rad/s).
    phase_crossovers : numpy.ndarray
        Per mode, the frequency of the gain margin (rad/s), nan if there is none.
    Ms : float
        Peak sensitivity of the sampled MIMO loop over ``0 < omega <= pi / dt``.
    stable : bool
        All poles of the sampled closed loop inside the unit circle (from its eigenvalues, not
        from the margins).
    step : dict
        ``control.step_info`` of the sampled loop's body-velocity step (vx to vx); nan when
        the loop is unstable.
    loop : control.StateSpace
        The discrete MIMO loop ``L(z) = P_zoh(z) z^-delay K(z)``.
    """

    dt: float
    delay: int
    gain_margins: np.ndarray
    phase_margins: np.ndarray
    crossovers: np.ndarray
    phase_crossovers: np.ndarray
    Ms: float
    stable: bool
    step: dict
    loop: ct.StateSpace = field(repr=False)

    @property
    def nyquist(self) -> float:
        """The Nyquist frequency pi / dt (rad/s)."""
        return math.pi / self.dt

    def summary(self) -> dict:
        """Plain data; an infinite gain margin is null."""
        return {
            "dt [s]": self.dt,
            "delay [samples]": self.delay,
            "hold": "zero-order",
            "Nyquist frequency [rad/s]": self.nyquist,
            "gain margins": [None if not np.isfinite(g) else float(g) for g in self.gain_margins],
            "gain margins [dB]": [None if not np.isfinite(g) else float(20 * np.log10(g)) for g in self.gain_margins],
            "phase crossovers [rad/s]": [None if not np.isfinite(w) else float(w) for w in self.phase_crossovers],
            "phase margins [deg]": self.phase_margins.tolist(),
            "crossovers [rad/s]": self.crossovers.tolist(),
            "Ms": self.Ms,
            "closed loop stable": self.stable,
            "step (vx)": {k: float(v) for k, v in self.step.items()},
        }


@dataclass(frozen=True)
class LoopReport:
    """Stability margins and step-response figures of the coupled wheel-speed loop.

    Attributes
    ----------
    gains : PIGains
    mode_gains : numpy.ndarray
        Eigenvalues of ``G`` (the plant's high-frequency gain per mode).
    modes : numpy.ndarray
        Eigenvectors (columns): wheel-speed directions of the modes.
    gain_margins, phase_margins, crossovers : numpy.ndarray
        Per mode, from ``control.margin`` (gain margin as a factor, inf when the phase never
        reaches -180 deg; phase margin in deg; crossover in rad/s).
    Ms : float
        Peak sensitivity, max over frequency of the largest singular value of (I + L)^-1.
    coupling : float
        Largest off-diagonal magnitude of the loop in modal coordinates, relative to the
        diagonal (0 when the modes decouple exactly).
    step : dict
        ``control.step_info`` of the body-velocity step response (vx set-point to vx), linear.
    loop : control.StateSpace
        The MIMO loop transfer ``L = P K``.
    discrete : SampledMargins or None
        The same figures for the digital loop at the control period (None if not asked for).
    mode_names : tuple of str
        ``"translation"``, ``"rotation"`` or ``"mixed"`` per mode (the body twist it moves).
    internal_modes : numpy.ndarray
        Wheel-speed directions (columns, ``n - 3`` of them for n wheels) that no torque
        changes and the body does not show (wheels working against each other): they carry
        no loop and have no margins.

    The continuous figures describe the design (``P(s) K(s)``); the loop runs sampled, and
    ``discrete`` is what it has.
    """

    gains: PIGains
    mode_gains: np.ndarray
    modes: np.ndarray
    gain_margins: np.ndarray
    phase_margins: np.ndarray
    crossovers: np.ndarray
    Ms: float
    coupling: float
    step: dict
    loop: ct.StateSpace = field(repr=False)
    discrete: SampledMargins | None = None
    mode_names: tuple = ()
    internal_modes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    def __repr__(self) -> str:
        """Gains, margins per mode (continuous and, when analysed, sampled), Ms and the step."""
        names = list(self.mode_names) or [f"mode {i + 1}" for i in range(len(self.phase_margins))]

        def margins(pm, wc, gm) -> str:
            # Modes with the same name and figures (the two translations) are shown once.
            rows: list[str] = []
            for n, p, w, g in zip(names, pm, wc, gm):
                text = f"{n} PM {p:.1f} deg at {w:.3g} rad/s, GM {g:.3g}"
                if text not in rows:
                    rows.append(text)
            return "; ".join(rows)

        head = f"LoopReport: kp {_d.num(self.gains.kp, 'N m s/rad')}, ki {_d.num(self.gains.ki, 'N m/rad')}"
        lines = [f"continuous: {margins(self.phase_margins, self.crossovers, self.gain_margins)}; Ms {self.Ms:.3f}"]
        dm = self.discrete
        if dm is not None:
            lines.append(
                f"sampled (dt {_d.num(dm.dt * 1e3, 'ms')}, delay {dm.delay}{'' if dm.stable else ', UNSTABLE'}): "
                f"{margins(dm.phase_margins, dm.crossovers, dm.gain_margins)}; Ms {dm.Ms:.3f}"
            )
        st = self.step
        if st:
            lines.append(
                f"step (vx): rise {_d.num(st.get('RiseTime', math.nan) * 1e3, 'ms', 3)}, overshoot {_d.num(st.get('Overshoot', math.nan), '%', 3)}, "
                f"settling {_d.num(st.get('SettlingTime', math.nan) * 1e3, 'ms', 3)}"
            )
        return _d.block(head, lines)

    def summary(self) -> dict:
        """The margins and step figures as plain data (strict-JSON-ready: an infinite gain
        margin is null, and ``"gain margins note"`` says why); the sampled loop's under
        ``"sampled loop"``."""
        notes = {}
        if not np.all(np.isfinite(self.gain_margins)):
            notes["gain margins note"] = "null = infinite: the loop's phase never crosses -180 deg at a positive frequency"
        return {
            "kp [N m s/rad]": self.gains.kp,
            "ki [N m/rad]": self.gains.ki,
            "mode gains": self.mode_gains.tolist(),
            "gain margins": [None if not np.isfinite(g) else float(g) for g in self.gain_margins],
            **notes,
            "phase margins [deg]": self.phase_margins.tolist(),
            "crossovers [rad/s]": self.crossovers.tolist(),
            "Ms": self.Ms,
            "modal coupling": self.coupling,
            "step (vx)": {k: float(v) for k, v in self.step.items()},
            "mode names": list(self.mode_names),
            "internal modes (no loop)": int(self.internal_modes.shape[1]) if self.internal_modes.ndim == 2 else 0,
            "sampled loop": None if self.discrete is None else self.discrete.summary(),
        }
