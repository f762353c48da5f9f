"""Figures of identification: residuals of a fit, and an excitation's predicted motion.

They live in :mod:`omnictrl.plotting.identification` with the other figures; this module
keeps them importable from here.
"""

from __future__ import annotations

from ..plotting.identification import plot_excitation, plot_residuals, save

__all__ = ["plot_residuals", "plot_excitation", "save"]
