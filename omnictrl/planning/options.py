"""How a plan's NLP is solved: the :class:`Solver` (IPOPT or FATROP) and its
:class:`SolverOptions` (tolerance, iteration limit, compilation, raw solver options).

Re-exported by :mod:`omnictrl.planning.solve`, which uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from ..codegen import DEFAULT_FLAGS
from ..errors import ConfigError

__all__ = ["Solver", "SolverOptions"]


class Solver(str, Enum):
    """NLP solvers shipped with the casadi wheel."""

    IPOPT = "ipopt"
    #: Structure-exploiting interior point for optimal control (Riccati-based linear algebra).
    FATROP = "fatrop"


@dataclass(frozen=True)
class SolverOptions:
    """Options of the NLP solve.

    Parameters
    ----------
    tol : float
        Convergence tolerance of the solver.
    max_iter : int
        Iteration limit.
    compiled : bool
        Compile the NLP's functions to C (JIT) and keep the compiled solver in the disk cache
        (:func:`omnictrl.codegen.default_cache_dir`): the first build of a problem structure
        takes 10-30 s, later builds load in well under a second, and each solve is several
        times faster.
    verbose : bool
        Print the solver's iteration log.
    mu_init : float
        Initial barrier parameter of both interior-point solvers. 1e-2 (instead of the
        solvers' 1e-1) saves about a third of the iterations on the planning problems here.
    jit_flags : tuple of str
        C compiler flags for ``compiled=True``.
    extra : dict
        Raw options for the CasADi nlpsol, passed as given (e.g. ``{"ipopt.linear_solver":
        "ma27"}``), for what the fields above do not cover.
    """

    tol: float = 1e-7
    max_iter: int = 1000
    compiled: bool = False
    verbose: bool = False
    mu_init: float = 1e-2
    jit_flags: tuple[str, ...] = DEFAULT_FLAGS
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tol) and self.tol > 0):
            raise ConfigError.field("SolverOptions.tol", self.tol, "positive")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ConfigError.field("SolverOptions.max_iter", self.max_iter, "an integer >= 1")
