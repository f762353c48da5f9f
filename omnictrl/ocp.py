"""One stage-wise NLP assembler, shared by planning and the converged NMPC backend.

An optimal-control problem transcribed stage by stage becomes an NLP whose variables are laid
out ``s_0, v_0, s_1, v_1, ..., s_N`` (stage states and stage variables) and whose constraints
follow the same order: for each stage first the gap-closing equality, then the stage's own
constraints. FATROP's structure detection needs exactly that order (it reads the stages off
the Jacobian's sparsity, and needs to know which rows are equalities); IPOPT and CasADi's
sqpmethod take the NLP as it is. :class:`StagewiseNLP` collects the variables with their
bounds and the constraints with their bounds and names in that order, checks it, derives the
equality flags from ``lb == ub``, builds the solver through
:func:`omnictrl.codegen.build_nlpsol` (compiled or not) with options from
:func:`solver_options`, and names the constraints a point violates
(:meth:`StagewiseNLP.violations`), so that a failed solve can say what it could not meet.

Examples
--------
>>> import casadi as ca
>>> nlp = StagewiseNLP("SX")
>>> nlp.add_variables(0, "x0", 1)
>>> nlp.add_variables(1, "x1", 1, lb=0.0)
>>> p = nlp.parameters(ca.SX.sym("p"))
>>> nlp.add_constraint(nlp["x1"] - nlp["x0"], 1.0, 1.0, "step", stage=0)
>>> nlp.add_constraint(nlp["x0"] - p, 0.0, 0.0, "start", stage=0)
>>> nlp.equality
[True, True]
>>> nlp.violations([0.0, 0.5], [0.0])
[{'name': 'step', 'amount': 0.5}]
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from . import _deprecation
from . import validation as V
from ._interrupt import interruptible
from .codegen import DEFAULT_FLAGS, JIT_OPTIONS, build_nlpsol
from .errors import ConfigError

__all__ = [
    "NLPOptions",
    "nlp_options",
    "StagewiseNLP",
    "Deadline",
    "solver_options",
    "describe_violations",
    "SOLVERS",
    "QRQP_MAX_ITER",
    "VIOLATION_TOL",
    "FATROP_MU_INIT",
]

#: The nlpsol plugins :func:`solver_options` knows: two interior-point solvers and CasADi's SQP.
SOLVERS = ("ipopt", "fatrop", "sqpmethod")

#: Iteration limit of each qrqp QP inside sqpmethod. qrqp's default (1000) let one SQP
#: iteration take ~0.7 s far outside the NMPC's wheel-speed limit; with 200 the tracking
#: results are the same.
QRQP_MAX_ITER = 200

#: A constraint row counts as violated when it lies more than this beyond its bounds (in the
#: row's own units: m, rad, rad/s ...); below it is solver round-off at the tolerances used here.
VIOLATION_TOL = 1e-6

#: FATROP's initial barrier parameter where a capability does not set one: 1e-2 instead of
#: FATROP's default 1e-1. It saves about a third of the iterations on the planning problems, and
#: the NMPC's and the MHE's solves start from a shifted, nearly optimal guess. IPOPT keeps its
#: own default (0.1) in the NMPC and the MHE.
FATROP_MU_INIT = 1e-2

_KINDS = {"SX": ca.SX, "MX": ca.MX}


@dataclass(frozen=True)
class NLPOptions:
    """Options of a nonlinear-programme solve: the same for planning, the NMPC's converged
    backends, the MHE and identification.

    A field left at ``None`` takes the default of the capability it is given to (each states
    its own: :data:`omnictrl.planning.PLAN_NLP`, :data:`omnictrl.mpc.MPC_NLP`,
    :data:`omnictrl.estimation.MHE_NLP`, :data:`omnictrl.identification.IDENTIFY_NLP`), so
    ``NLPOptions(tol=1e-6)`` changes the tolerance and nothing else.

    Parameters
    ----------
    tol : float or None
        Convergence tolerance (IPOPT and FATROP ``tol``; sqpmethod ``tol_pr`` and ``tol_du``).
    max_iter : int or None
        Iteration cap of one solve.
    time_limit : float or None
        Wall-time limit of one solve (s; ``math.inf``: none). IPOPT ``max_wall_time`` and
        ``max_cpu_time``; sqpmethod through a deadline callback; FATROP has no such option and
        is bounded by ``max_iter`` (see :func:`solver_options`).
    compiled : bool or None
        Compile the NLP's functions to C and keep the solver in the disk cache
        (:func:`omnictrl.codegen.default_cache_dir`): the first build of a problem structure
        takes 10-30 s, later builds load in well under a second, each solve is several times
        faster.
    verbose : bool or None
        Print the solver's iteration log.
    mu_init : float or None
        Initial barrier parameter of the interior-point solvers (ignored by sqpmethod).
    jit_flags : tuple of str or None
        C compiler flags for ``compiled=True``.
    extra : dict or None
        Raw nlpsol options, applied last (e.g. ``{"ipopt.linear_solver": "ma27"}``), for what
        the fields above do not cover; added to the capability's own raw options, overriding
        them key by key.

    Examples
    --------
    >>> NLPOptions(tol=1e-6).with_defaults(NLPOptions(tol=1e-8, max_iter=200)).max_iter
    200
    """

    tol: float | None = None
    max_iter: int | None = None
    time_limit: float | None = None
    compiled: bool | None = None
    verbose: bool | None = None
    mu_init: float | None = None
    jit_flags: tuple[str, ...] | None = None
    extra: Mapping | None = None

    def __post_init__(self) -> None:
        name = type(self).__name__
        checks = {
            "tol": lambda f, v: V.positive(f, v),
            "max_iter": lambda f, v: V.integer(f, v, minimum=1, maximum=2**31 - 1),  # the solvers' int
            "time_limit": lambda f, v: V.positive(f, v, allow_inf=True, unit="s"),
            "compiled": V.flag,
            "verbose": V.flag,
            "mu_init": lambda f, v: V.positive(f, v),
            "jit_flags": _flags,
            "extra": _extra,
        }
        for f, check in checks.items():
            value = getattr(self, f)
            if value is not None:
                object.__setattr__(self, f, check(f"{name}.{f}", value))

    def with_defaults(self, defaults: NLPOptions) -> NLPOptions:
        """These options with every field left at None taken from ``defaults``; ``extra`` is
        added to the defaults' raw options (overriding them key by key)."""
        given = {name: value for name, value in _as_dict(self).items() if value is not None}
        if self.extra is not None and defaults.extra is not None:
            given["extra"] = {**defaults.extra, **self.extra}
        return NLPOptions(**{**_as_dict(defaults), **given})

    def nlp_keywords(self, solver: str, extra: dict | None = None) -> dict:
        """These (resolved) options as the keywords of :meth:`StagewiseNLP.options`: no time
        limit for ``math.inf``, FATROP's ``mu_init`` :data:`FATROP_MU_INIT` unless set, and
        ``extra`` (the capability's own raw options) under the user's."""
        return {
            "tol": self.tol,
            "max_iter": self.max_iter,
            "mu_init": self.mu_init if self.mu_init is not None else (FATROP_MU_INIT if solver == "fatrop" else None),
            "verbose": bool(self.verbose),
            "time_limit": None if self.time_limit is None or math.isinf(self.time_limit) else self.time_limit,
            "compiled": bool(self.compiled),
            "extra": {**(extra or {}), **(self.extra or {})},
            **({} if self.jit_flags is None else {"jit_flags": self.jit_flags}),
        }

    def solver_options(self, solver: str, **kw) -> dict:
        """The nlpsol options of ``solver`` for these options (:func:`solver_options`; ``kw``:
        its structural arguments such as ``equality`` and ``iteration_callback``). ``tol`` and
        ``max_iter`` must be set (:meth:`with_defaults` sets them); the other fields left at None
        are off: no time limit, not compiled, quiet, the solver's own ``mu_init``."""
        if self.tol is None or self.max_iter is None:
            raise ConfigError.field("NLPOptions", self, "tol and max_iter set (see NLPOptions.with_defaults)")
        time_limit = None if self.time_limit is None or math.isinf(self.time_limit) else self.time_limit
        return solver_options(
            solver,
            tol=self.tol,
            max_iter=self.max_iter,
            mu_init=self.mu_init,
            verbose=bool(self.verbose),
            time_limit=time_limit,
            compiled=bool(self.compiled),
            jit_flags=DEFAULT_FLAGS if self.jit_flags is None else self.jit_flags,
            extra=dict(self.extra or {}),
            **kw,
        )


def nlp_options(owner: str, options: object, defaults: NLPOptions, renamed: dict[str, tuple[str, object]] | None = None, *,
                uses: Sequence[str] | None = None) -> NLPOptions:
    """The NLP options a capability solves with: ``options`` over its ``defaults``.

    Parameters
    ----------
    owner : str
        The capability, as the user calls it (``"identify"``, ``"MHE"``), named in messages.
    options : NLPOptions or None
        What the user gave.
    defaults : NLPOptions
        The capability's defaults (every field set).
    renamed : dict, optional
        Deprecated keywords the user gave: old name -> (NLPOptions field, value); each warns
        and is mapped in (a value of None counts as not given).
    uses : sequence of str, optional
        The fields the capability applies (default: all); one set that it would ignore is
        refused, naming the fields it does apply.
    """
    if options is not None and not isinstance(options, NLPOptions):
        raise ConfigError.field("options", V.shown(options), "an NLPOptions (omnictrl.NLPOptions) or None")
    if options is not None and uses is not None:
        for name, value in _as_dict(options).items():
            if value is not None and name not in uses:
                raise ConfigError.field(f"NLPOptions.{name}", V.shown(value), f"left unset for {owner} (it applies {', '.join(uses)})")
    mapped = {}
    for old, (new, value) in (renamed or {}).items():
        if value is not None and options is not None and getattr(options, new) is not None:
            raise ConfigError.field(old, V.shown(value), f"left out when options sets {new} (it is that field's old name)")
        if value is not None:
            _deprecation.renamed(f"{owner}({old}=...)", f"{owner}(options=NLPOptions({new}=...))")
            mapped[new] = value
    given = options or NLPOptions()
    return (NLPOptions(**{**_as_dict(given), **mapped}) if mapped else given).with_defaults(defaults)


def _as_dict(options: NLPOptions) -> dict:
    return {f.name: getattr(options, f.name) for f in fields(NLPOptions)}


def _flags(name: str, value) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence) or not all(isinstance(v, str) for v in value):
        raise ConfigError.field(name, V.shown(value), "a sequence of compiler flags (str)")
    return tuple(value)


def _extra(name: str, value) -> dict:
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise ConfigError.field(name, V.shown(value), "a dict of nlpsol options (str keys)")
    return dict(value)


class Deadline(ca.Callback):
    """An nlpsol ``iteration_callback`` that asks the solver to stop once a wall-clock deadline
    has passed: the time limit of solvers that have none of their own (sqpmethod).

    It is checked between iterations, so a solve ends at most one iteration after the deadline.
    Its repr names only its signature, so compiled solvers keep a stable cache key.

    Parameters
    ----------
    nx, ng, npar : int
        Numbers of variables, constraints and parameters of the NLP.
    name : str
        Name of the callback Function (part of the compiled solver's cache key).

    Attributes
    ----------
    t_end : float
        The deadline, in :func:`time.perf_counter` seconds (inf: none); set before each solve.
    """

    def __init__(self, nx: int, ng: int, npar: int, name: str = "deadline") -> None:
        ca.Callback.__init__(self)
        self._dims = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": npar, "f": 1}
        self.t_end = math.inf
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._dims[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        return [1 if time.perf_counter() > self.t_end else 0]


def solver_options(
    solver: str,
    *,
    tol: float,
    max_iter: int,
    mu_init: float | None = None,
    verbose: bool = False,
    time_limit: float | None = None,
    equality: Sequence[bool] | None = None,
    iteration_callback: ca.Function | None = None,
    compiled: bool = False,
    jit_flags: Sequence[str] = DEFAULT_FLAGS,
    expand: bool | None = None,
    extra: dict | None = None,
) -> dict:
    """The nlpsol options of an IPOPT, FATROP or sqpmethod solve.

    Parameters
    ----------
    solver : {"ipopt", "fatrop", "sqpmethod"}
    tol : float
        Convergence tolerance (IPOPT and FATROP ``tol``; sqpmethod ``tol_pr`` and ``tol_du``).
    max_iter : int
        Iteration limit (for sqpmethod: SQP iterations; each QP is limited to
        :data:`QRQP_MAX_ITER` qrqp iterations).
    mu_init : float, optional
        Initial barrier parameter of the interior-point solvers (None: the solver's own
        default, 0.1 for both); sqpmethod has none and ignores it.
    verbose : bool
        Print the solver's iteration log.
    time_limit : float, optional
        Wall-time limit of one solve (s). IPOPT: ``max_wall_time`` and ``max_cpu_time``.
        FATROP has no such option ("Fatrop option not supported: max_wall_time"): its
        iterations, main loop and line search, are bounded by ``max_iter`` only, and the value
        is ignored. sqpmethod has none either: pass a :class:`Deadline` as
        ``iteration_callback`` (:meth:`StagewiseNLP.options` does).
    equality : sequence of bool, optional
        Which constraint rows are equalities; required by FATROP.
    iteration_callback : casadi.Function, optional
        sqpmethod's ``iteration_callback`` (a :class:`Deadline` for its time limit).
    compiled : bool
        Mark the solver for compilation by :func:`~omnictrl.codegen.build_nlpsol`
        (:func:`~omnictrl.codegen.JIT_OPTIONS` with ``jit_flags``).
    jit_flags : sequence of str
        C compiler flags for ``compiled=True``.
    expand : bool, optional
        nlpsol ``expand`` (MX to SX before solving); None leaves the option out.
    extra : dict, optional
        Raw nlpsol options, applied last (they override the ones above).

    Returns
    -------
    dict

    Raises
    ------
    ConfigError
        An unknown solver, or FATROP without ``equality``.
    """
    opts: dict = {"print_time": False}
    if expand is not None:
        opts["expand"] = bool(expand)
    if compiled:
        opts.update(JIT_OPTIONS(jit_flags))
    if solver == "ipopt":
        opts.update({"ipopt.print_level": 5 if verbose else 0, "ipopt.sb": "yes", "ipopt.tol": tol, "ipopt.max_iter": max_iter})
        if mu_init is not None:
            opts["ipopt.mu_init"] = mu_init
        if time_limit is not None:
            opts.update({"ipopt.max_wall_time": time_limit, "ipopt.max_cpu_time": time_limit})
    elif solver == "fatrop":
        if equality is None:
            raise ConfigError.field("equality", None, "the constraints' equality flags (FATROP needs them)")
        opts.update(
            {
                "structure_detection": "auto",
                "equality": list(equality),
                "fatrop.print_level": 10 if verbose else -1,
                "fatrop.tol": tol,
                "fatrop.max_iter": max_iter,
            }
        )
        if mu_init is not None:
            opts["fatrop.mu_init"] = mu_init
    elif solver == "sqpmethod":
        opts.update(
            {
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": QRQP_MAX_ITER},
                "print_iteration": bool(verbose),
                "print_header": bool(verbose),
                "print_status": bool(verbose),
                "tol_du": tol,
                "tol_pr": tol,
                "max_iter": max_iter,
            }
        )
        if iteration_callback is not None:
            opts["iteration_callback"] = iteration_callback
    else:
        raise ConfigError.field("solver", solver, f"one of {', '.join(SOLVERS)}")
    opts.update(extra or {})
    return opts


def describe_violations(violations: Sequence[dict], top: int = 3) -> str:
    """The worst violations in words: ``"wheel speed (node 3) by 0.41, goal by 0.02"``.

    Parameters
    ----------
    violations : sequence of dict
        As :meth:`StagewiseNLP.violations` returns them (``name``, ``amount``), worst first.
    top : int
        How many to name.
    """
    return ", ".join(f"{v['name']} by {v['amount']:.3g}" for v in list(violations)[:top])


class StagewiseNLP:
    """An NLP assembled stage by stage: variables, bounds, named constraints, solver.

    Declare the variables in stage order with :meth:`add_variables`, then take their symbols
    (``nlp[name]``, :attr:`w`), set the parameters (:meth:`parameters`), add the constraints
    in stage order with :meth:`add_constraint`, and build the solver with :meth:`build`.

    Parameters
    ----------
    kind : {"SX", "MX"}
        Symbol type of the variables.
    vector : str, optional
        With a name, the variables are one symbol of that name (the blocks are its slices);
        without, each block is a symbol of its own, named as the block.

    Attributes
    ----------
    names : list of (str, int)
        Each constraint block's name and number of rows, in order.
    solver : casadi.Function or None
        The nlpsol, after :meth:`build`.
    deadline : Deadline or None
        sqpmethod's time limit, after :meth:`options` with a ``time_limit``.
    """

    def __init__(self, kind: str = "SX", *, vector: str | None = None) -> None:
        if kind not in _KINDS:
            raise ConfigError.field("StagewiseNLP(kind)", kind, "'SX' or 'MX'")
        self._sym, self._vector = _KINDS[kind], vector
        self._blocks: dict[str, tuple[int, int, int]] = {}  # name -> (stage, offset, size)
        self._labels: dict[str, str] = {}
        self._lbw: list[float] = []
        self._ubw: list[float] = []
        self._arrays: dict[str, np.ndarray] = {}
        self._w = None
        self._vars: dict[str, object] = {}
        self._p = None
        self._g: list = []
        self._lbg: list[float] = []
        self._ubg: list[float] = []
        self.names: list[tuple[str, int]] = []
        self._g_stage = 0
        self._w_stage = 0
        self._g_fn: ca.Function | None = None
        self.solver: ca.Function | None = None
        self.deadline: Deadline | None = None
        self.time_limit: float | None = None

    # ---------------------------------------------------------------- variables
    def add_variables(self, stage: int, name: str, size: int, lb=-math.inf, ub=math.inf, *, label: str | None = None) -> None:
        """Declare a block of ``size`` variables of ``stage``, with bounds.

        Parameters
        ----------
        stage : int
            Stage index; blocks must come in non-decreasing stage order.
        name : str
            Unique name of the block (also the symbol's name without ``vector``).
        lb, ub : float or sequence of float
            Bounds, one value for the whole block or one per variable.
        label : str, optional
            How :meth:`violations` names the block's bounds (default ``name``), e.g.
            ``"torque (interval 3)"``.
        """
        if self._w is not None:
            raise RuntimeError(f"StagewiseNLP: variables {name!r} declared after the symbols were made")
        if name in self._blocks:
            raise ConfigError.field("StagewiseNLP.add_variables(name)", name, "a name not declared before")
        if stage < self._w_stage:
            raise ConfigError.field(f"stage of variables {name!r}", stage, f">= {self._w_stage}, the stage declared before (stage-wise order)")
        self._w_stage = int(stage)
        self._blocks[name] = (int(stage), len(self._lbw), int(size))
        self._labels[name] = name if label is None else label
        self._arrays.clear()
        self._lbw += _row_bounds(lb, size, f"lower bound of {name!r}")
        self._ubw += _row_bounds(ub, size, f"upper bound of {name!r}")

    def _make_symbols(self) -> None:
        if self._vector is not None:
            self._w = self._sym.sym(self._vector, len(self._lbw))
            self._vars = {name: self._w[o : o + n] for name, (_, o, n) in self._blocks.items()}
        else:
            self._vars = {name: self._sym.sym(name, n) for name, (_, _, n) in self._blocks.items()}
            self._w = ca.vertcat(*self._vars.values())

    @property
    def w(self):
        """All variables as one column (no more variables can be declared after this)."""
        if self._w is None:
            self._make_symbols()
        return self._w

    def __getitem__(self, name: str):
        """The symbol (or slice of :attr:`w`) of the block ``name``."""
        if self._w is None:
            self._make_symbols()
        return self._vars[name]

    def block(self, name: str) -> slice:
        """Where the block ``name`` lies in a value of :attr:`w`."""
        _, o, n = self._blocks[name]
        return slice(o, o + n)

    @property
    def nw(self) -> int:
        """Number of variables."""
        return len(self._lbw)

    @property
    def lbw(self) -> np.ndarray:
        """Lower bounds of the variables."""
        return self._array("lbw", self._lbw)

    @property
    def ubw(self) -> np.ndarray:
        """Upper bounds of the variables."""
        return self._array("ubw", self._ubw)

    def _array(self, key: str, values: list[float]) -> np.ndarray:
        """``values`` as a read-only array, kept until a variable or constraint is added."""
        a = self._arrays.get(key)
        if a is None:
            a = self._arrays[key] = np.array(values, float)
            a.setflags(write=False)
        return a

    def parameters(self, *syms):
        """Set the NLP's parameters (symbols, stacked in the order given); returns the vector."""
        self._p = syms[0] if len(syms) == 1 else ca.vertcat(*syms)
        return self._p

    @property
    def p(self):
        """The parameter vector set by :meth:`parameters`."""
        if self._p is None:
            raise RuntimeError("StagewiseNLP: parameters() was not called")
        return self._p

    # ---------------------------------------------------------------- constraints
    def add_constraint(self, expr, lb, ub, name: str, *, stage: int) -> None:
        """Add the constraint rows ``lb <= expr <= ub`` of ``stage`` (an empty ``expr`` adds none).

        Parameters
        ----------
        expr : casadi expression
            A column of rows.
        lb, ub : float or sequence of float
            Bounds, one value for all rows or one per row; rows with ``lb == ub`` are
            equalities (:attr:`equality`).
        name : str
            How :meth:`violations` names the rows, e.g. ``"wheel speed (node 3)"``.
        stage : int
            Stage index; constraints must come in non-decreasing stage order.
        """
        if stage < self._g_stage:
            raise ConfigError.field(f"stage of constraint {name!r}", stage, f">= {self._g_stage}, the stage added before (stage-wise order)")
        self._g_stage = int(stage)
        size = expr.size1()
        if size == 0:
            return
        if self._g_fn is not None or self.solver is not None:
            raise RuntimeError(f"StagewiseNLP: constraint {name!r} added after the NLP was used")
        self._arrays.clear()
        self._g.append(expr)
        self._lbg += _row_bounds(lb, size, f"lower bound of {name!r}")
        self._ubg += _row_bounds(ub, size, f"upper bound of {name!r}")
        self.names.append((name, size))

    @property
    def g(self):
        """All constraint rows as one column."""
        return ca.vertcat(*self._g)

    @property
    def ng(self) -> int:
        """Number of constraint rows."""
        return len(self._lbg)

    @property
    def lbg(self) -> np.ndarray:
        """Lower bounds of the constraint rows."""
        return self._array("lbg", self._lbg)

    @property
    def ubg(self) -> np.ndarray:
        """Upper bounds of the constraint rows."""
        return self._array("ubg", self._ubg)

    @property
    def equality(self) -> list[bool]:
        """Per constraint row: is it an equality (``lb == ub``)."""
        return [a == b for a, b in zip(self._lbg, self._ubg)]

    def function(self, name: str, *exprs) -> ca.Function:
        """A Function ``(w, p) -> exprs`` of the variables and parameters."""
        return ca.Function(name, [self.w, self.p], list(exprs))

    def violations(self, w, p, top: int = 5, tol: float = VIOLATION_TOL, *, bounds: bool = True) -> list[dict]:
        """The constraint blocks (and variable bounds) violated at ``(w, p)``, worst first.

        Parameters
        ----------
        w, p : array_like
            Values of the variables and the parameters.
        top : int
            At most this many blocks.
        tol : float
            A row counts as violated when it lies more than ``tol`` beyond its bounds.
        bounds : bool
            Check the variables' bounds too, named ``"<label> bounds"`` (a solver that failed
            may return an iterate outside them: sqpmethod's QPs do).

        Returns
        -------
        list of dict
            ``{"name": block name, "amount": its largest violation}`` (a row that is not
            finite counts as violated by inf).
        """
        if self._g_fn is None:
            self._g_fn = self.function("g", self.g)
        w = np.asarray(w, float).ravel()
        g = np.asarray(self._g_fn(w, np.asarray(p, float))).ravel()
        vg = _excess(g, self.lbg, self.ubg)
        ends = np.cumsum([0] + [size for _, size in self.names])
        blocks = [(name, vg[ends[j] : ends[j + 1]]) for j, (name, _) in enumerate(self.names)]
        if bounds:
            vw = _excess(w, self.lbw, self.ubw)
            blocks += [(f"{self._labels[b]} bounds", vw[o : o + n]) for b, (_, o, n) in self._blocks.items()]
        out = [{"name": name, "amount": float(v.max())} for name, v in blocks if v.size and v.max() > tol]
        out.sort(key=lambda d: -d["amount"])
        return out[:top]

    # ---------------------------------------------------------------- solver
    def options(self, solver: str, *, deadline_name: str = "deadline", **kw) -> dict:
        """:func:`solver_options` for this NLP: FATROP gets its equality flags, sqpmethod with
        a ``time_limit`` a :class:`Deadline` (:attr:`deadline`, armed by :meth:`solve`;
        dropped when ``extra`` brings its own ``iteration_callback``).

        Parameters
        ----------
        solver : {"ipopt", "fatrop", "sqpmethod"}
        deadline_name : str
            Name of the Deadline Function (part of a compiled solver's cache key).
        **kw
            The keywords of :func:`solver_options` but ``equality`` and ``iteration_callback``.
        """
        self.time_limit = kw.get("time_limit")
        self.deadline = None
        if solver == "sqpmethod" and self.time_limit is not None:
            self.deadline = Deadline(self.nw, self.ng, int(self.p.numel()), deadline_name)
            kw["iteration_callback"] = self.deadline
        opts = solver_options(solver, equality=self.equality if solver == "fatrop" else None, **kw)
        if opts.get("iteration_callback") is not self.deadline:
            self.deadline = None  # the caller's own callback replaced it
        return opts

    def build(self, name: str, solver: str, f, opts: dict, *, compiled: bool) -> ca.Function:
        """Build the nlpsol ``min f s.t. bounds`` through :func:`omnictrl.codegen.build_nlpsol`.

        Parameters
        ----------
        name : str
            nlpsol name (part of a compiled solver's cache key).
        solver : str
            nlpsol plugin.
        f : casadi expression
            The objective.
        opts : dict
            Its options (:meth:`options`).
        compiled : bool
            Compiled C from the cache (see :func:`~omnictrl.codegen.build_nlpsol`).
        """
        nlp = {"x": self.w, "p": self.p, "f": f, "g": self.g}
        try:
            self.solver = build_nlpsol(name, solver, nlp, opts, compiled=compiled)
        except RuntimeError as exc:  # an option the solver does not know (NLPOptions.extra): one line
            lines = [ln.split(".cpp:", 1)[-1].split(": ", 1)[-1] for ln in str(exc).splitlines()]
            known = ("no such", "unknown option", "not a valid", "type mismatch")
            why = next((ln.strip() for ln in lines if any(k in ln.lower() for k in known)), "")
            if not why:
                raise
            raise ConfigError.field("solver options", why, f"options {solver} knows (NLPOptions.extra and the fields above)") from None
        return self.solver

    def solve(self, w0, p) -> tuple[np.ndarray, dict]:
        """Solve from the guess ``w0`` with parameters ``p`` within the bounds.

        Returns
        -------
        (numpy.ndarray, dict)
            The solver's last iterate and its ``stats()``.
        """
        if self.solver is None:
            raise RuntimeError("StagewiseNLP: build() was not called")
        if self.deadline is not None:
            self.deadline.t_end = time.perf_counter() + self.time_limit
        # Ctrl-C inside the solver leaves as a KeyboardInterrupt, never as a failed solve.
        with interruptible():
            sol = self.solver(x0=w0, p=p, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        return np.asarray(sol["x"]).ravel(), self.solver.stats()


def _excess(value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How far each entry of ``value`` lies outside ``[lo, hi]`` (0 inside, inf when not finite)."""
    v = np.maximum(np.maximum(lo - value, value - hi), 0.0)
    return np.where(np.isfinite(value), v, math.inf)


def _row_bounds(value, size: int, what: str) -> list[float]:
    if np.ndim(value) == 0:
        return [float(value)] * size
    rows = [float(v) for v in np.asarray(value, float).ravel()]
    if len(rows) != size:
        raise ConfigError.field(what, f"{len(rows)} values", f"one value or {size} (one per row)")
    return rows
