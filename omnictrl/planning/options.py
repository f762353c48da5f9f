"""How a plan's NLP is solved: the :class:`Solver` (IPOPT or FATROP) and the defaults of its
:class:`~omnictrl.ocp.NLPOptions` (:data:`PLAN_NLP`); :class:`SolverOptions` is their former,
deprecated name.

Re-exported by :mod:`omnictrl.planning.solve`, which uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from .._deprecation import renamed
from ..codegen import DEFAULT_FLAGS
from ..ocp import NLPOptions

__all__ = ["PLAN_NLP", "Solver", "SolverOptions"]


class Solver(str, Enum):
    """NLP solvers shipped with the casadi wheel."""

    IPOPT = "ipopt"
    #: Structure-exploiting interior point for optimal control (Riccati-based linear algebra).
    FATROP = "fatrop"


#: Defaults of a plan's NLP options: tolerance 1e-7, at most 1000 iterations, no time limit,
#: not compiled, quiet, ``mu_init`` 1e-2 for both interior-point solvers (instead of their 1e-1:
#: it saves about a third of the iterations on the planning problems here). ``compiled=True``
#: compiles the NLP's functions to C and keeps the solver in the disk cache
#: (:func:`omnictrl.codegen.default_cache_dir`): the first build of a problem structure takes
#: 10-30 s, later builds load in well under a second, and each solve is several times faster.
PLAN_NLP = NLPOptions(tol=1e-7, max_iter=1000, time_limit=math.inf, compiled=False, verbose=False, mu_init=1e-2, jit_flags=DEFAULT_FLAGS,
                      extra={})  # fmt: skip


@dataclass(frozen=True)
class SolverOptions:
    """Deprecated: the planner's options before :class:`~omnictrl.ocp.NLPOptions` (the same
    fields, in their old order, with the planner's defaults :data:`PLAN_NLP`); it warns when
    made, :class:`~omnictrl.planning.Planner` takes it as the NLPOptions of :meth:`to_nlp`, and it
    will be removed in the next release."""

    tol: float = 1e-7
    max_iter: int = 1000
    compiled: bool = False
    verbose: bool = False
    mu_init: float = 1e-2
    jit_flags: tuple[str, ...] = DEFAULT_FLAGS
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        renamed("SolverOptions(...)", "NLPOptions(...) (omnictrl.NLPOptions)")
        self.to_nlp()  # the same checks, the same messages

    def to_nlp(self) -> NLPOptions:
        """The same options as an :class:`~omnictrl.ocp.NLPOptions`."""
        return NLPOptions(tol=self.tol, max_iter=self.max_iter, compiled=self.compiled, verbose=self.verbose, mu_init=self.mu_init,
                          jit_flags=self.jit_flags, extra=self.extra)  # fmt: skip
