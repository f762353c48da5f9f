"""An independent check of the restructure after 47b0da2: the public API is still where it was,
the import graph is what the architecture promises, and the deprecated names are aliases.

Written without tools/archgraph.py or tests/test_architecture.py, by other means:

1. *The public API of 47b0da2, frozen as data* (the literals at the end of this file, written
   by tools/freeze_public_api.py run against 47b0da2): for every module of that commit, its
   ``__all__`` and every public class, function and constant it defined. Each is checked on
   the code here: importable from the same module path, the same kind of thing, the same
   object wherever 47b0da2 had one object under several names (``omnictrl.X is
   omnictrl.sub.X``), constants of the same value, and callables that accept what they
   accepted. The exceptions are the ones CHANGELOG.md lists under "Unreleased", each encoded
   below with its reason, each replacement checked.
2. *The import graph, at run time*: a probe imports every module in a child process of its own
   (forked from one that holds the third-party packages, not omnictrl) with ``__import__`` and
   ``importlib.import_module`` wrapped, and records what each import loads and which module's
   import statement asked for which. From that: ``import omnictrl`` is light (checked in a
   fresh interpreter), nothing outside omnictrl/cli imports omnictrl.cli, no cycle. A tokenizer
   pass over every source file (import statements anywhere, functions included) finds private
   names imported across modules and private modules used outside their package; it is
   checked on the sources of 47b0da2, where it must find what was there.
3. *The deprecated aliases* give the same objects and values as the new names, and warn with a
   DeprecationWarning that names the replacement and points at the caller.

Run one file at a time: ``MPLBACKEND=Agg python -m pytest -q tests/test_independent_api.py``.
"""

from __future__ import annotations

import ast
import collections
import importlib
import importlib.util
import inspect
import io
import json
import os
import re
import subprocess
import sys
import tarfile
import tokenize
import warnings
from pathlib import Path

import pytest

#: The checkout this file belongs to: the code under test (not whatever omnictrl is installed).
ROOT = Path(__file__).resolve().parents[1]
#: The commit whose API is frozen below.
OLD_COMMIT = "47b0da2"

# --- the exceptions CHANGELOG.md ("Unreleased") documents ------------------------------------

#: Modules that moved (CHANGELOG, Changed: "the verb modules omnictrl.export.cli_verb and
#: omnictrl.realtime.cli_verbs are now omnictrl.cli.export and omnictrl.cli.realtime"): their
#: public names are looked for in the new module instead.
MOVED_MODULES = {
    "omnictrl.export.cli_verb": ("omnictrl.cli.export", "CHANGELOG Unreleased/Changed: the export verb moved into the cli package"),
    "omnictrl.realtime.cli_verbs": ("omnictrl.cli.realtime", "CHANGELOG Unreleased/Changed: the run/serve-plant verbs moved into the cli package"),
}

#: Modules renamed, the old name kept for one release with a DeprecationWarning on import
#: (CHANGELOG, Renamed: "the module omnictrl.control -> omnictrl.controller (it shared its name
#: with python-control)"). The old path must still give every name, and the same objects.
RENAMED_MODULES = {"omnictrl.control": ("omnictrl.controller", "CHANGELOG Unreleased/Renamed: shared its name with python-control")}

#: Names renamed but still importable for one release (CHANGELOG, Renamed:
#: "omnictrl.planning.SolverOptions -> omnictrl.NLPOptions"): old path -> replacement.
RENAMED_NAMES = {
    "omnictrl.planning:SolverOptions": ("omnictrl:NLPOptions", "CHANGELOG Unreleased/Renamed; warns when made, converts to an NLPOptions"),
    "omnictrl.planning.solve:SolverOptions": ("omnictrl:NLPOptions", "the same class, re-exported by planning.solve"),
    "omnictrl:SolverOptions": ("omnictrl:NLPOptions", "the same class, re-exported by the package"),
}

#: Parameters whose signature changed as CHANGELOG.md documents: callable -> parameter -> why.
#: (That the renamed keywords are still accepted, with the old defaults, is checked in part 3.)
_DT = "CHANGELOG Unreleased/Added: EKF, MHE, Odometry take dt=None for the suite's period; SensorSuite(sensors) without a period"
_MHE = "CHANGELOG Unreleased/Renamed: MHE(max_iter=, max_solve_time=, tol=, compiled=) -> MHE(options=NLPOptions(...)); still accepted"
_IDENT = "CHANGELOG Unreleased/Renamed: identify(max_iter=, time_limit=, tol=, verbose=) -> identify(options=...); default now IDENTIFY_NLP"
_EXC = "CHANGELOG Unreleased/Renamed: excitation(max_iter=, time_limit=) -> excitation(options=...); default now EXCITATION_NLP"
_MPC = "CHANGELOG Unreleased/Renamed: MPCOptions(nlp_tol=, nlp_max_iter=, compiled_nlp=, max_solve_time=) -> nlp=NLPOptions(...), time_limit"
SIGNATURE_CHANGES = {
    "omnictrl.estimation.ekf:EKF": {"dt": _DT},
    "omnictrl.estimation.odometry:Odometry": {"dt": _DT},
    "omnictrl.sensors:SensorSuite": {"dt": _DT},
    "omnictrl.estimation.mhe:MHE": {"dt": _DT, "max_iter": _MHE, "max_solve_time": _MHE, "tol": _MHE, "compiled": _MHE},
    "omnictrl.identification.identify:identify": {"max_iter": _IDENT, "time_limit": _IDENT, "tol": _IDENT, "verbose": _IDENT,
                                                  "method": "CHANGELOG Unreleased/Changed: identify's default method is prediction-error"},
    "omnictrl.identification.excitation:excitation": {"max_iter": _EXC, "time_limit": _EXC},
    "omnictrl.mpc.base:MPCOptions": {"nlp_tol": _MPC, "nlp_max_iter": _MPC, "compiled_nlp": _MPC, "max_solve_time": _MPC},
}

#: Verbs whose help text changed, documented in CHANGELOG.md: verb -> the reason (their hash
#: must then differ from 47b0da2's; every other help text is unchanged).
HELP_CHANGED = {
    "identify": "CHANGELOG Unreleased/Changed: identify's default method is prediction-error (--method, --horizon, --folds, "
                "--channels; the slope in --estimate); and --preset",
    **{verb: "CHANGELOG Unreleased/Added: --preset robotino|mecanum|four-wheel|paper-3w on every verb with a robot"
       for verb in ("cases", "inverse", "plan", "mpc", "tune", "sweep", "montecarlo", "compare", "params", "excite", "export", "animate",
                    "serve-plant", "run")},
}

#: Positional parameters whose order changed, documented in CHANGELOG.md (Unreleased/Changed):
#: callable -> (how many leading positional parameters keep their place, the reason). Found by
#: this file: SolverOptions' order changed too (then fixed: it keeps its old fields and order).
POSITIONAL_ORDER_CHANGED = {
    "omnictrl.mpc.base:MPCOptions": (8, "CHANGELOG Unreleased/Changed: MPCOptions' fields after the 8th changed with nlp= and "
                                        "time_limit (nlp_tol, nlp_max_iter, compiled, compiled_nlp became nlp, compiled); keywords unaffected"),
}

#: Constants that grew as CHANGELOG.md documents: path -> (the old value must be a prefix of the
#: new tuple, the reason). Extended tuples keep every old entry at its index.
CONSTANTS_EXTENDED = {
    "omnictrl.identification.log:UNITS": "CHANGELOG Unreleased/Added: a log's motor voltages and currents (V, mV, A, mA)",
    "omnictrl.identification._csv:UNITS": "the same dict, defined there",
    "omnictrl.identification._model:PARAMS": "CHANGELOG Unreleased/Added: the floor's slope (slope_x, slope_y) in the model",
    "omnictrl.identification.identify:ESTIMABLE": "CHANGELOG Unreleased/Added: identify estimates the floor's slope",
    "omnictrl.identification:ESTIMABLE": "the same tuple, re-exported",
    "omnictrl:ESTIMABLE": "the same tuple, re-exported",
    "omnictrl.identification._model:UNITS": "CHANGELOG Unreleased/Added: the slope's unit (m/s^2)",
}

#: Constants whose value changed as CHANGELOG.md documents: path -> (the new value's repr, the
#: reason). Any other change still fails.
CONSTANTS_CHANGED = {
    "omnictrl.export._rti:QP_MAX_ITER": ("30", "CHANGELOG Unreleased/Changed: the exported QP is an interior point capped at 30 iterations "
                                               "(qrqp's cap was 200 active-set iterations)"),
    "omnictrl.export._rti:QP_TOL": ("1e-09", "CHANGELOG Unreleased/Changed: the interior point's KKT tolerance"),
    "omnictrl.export:EXPORT_FLAGS": ("('-O3', '-std=c99', '-fPIC')", "CHANGELOG Unreleased/Changed: the export builds with -O3 "
                                                                     "(the interior point's small kernels, 30 % faster than -O2)"),
}

#: Modules of 47b0da2 that are not imported here, with the reason (checked another way).
NOT_IMPORTED = {"omnictrl.__main__": "runs the command line when imported; checked by running python -m omnictrl"}

#: Which module may import omnictrl.cli although it is not in omnictrl/cli, and why.
CLI_IMPORTERS = {"omnictrl.__main__": "python -m omnictrl: the command line's entry point"}

#: FOUND by this file: private modules imported from outside their package (the names are
#: public, the module is not). Not "a private name across modules" in the sense of
#: ``from x import _name``, so reported and pinned here rather than failed on: a new crossing
#: fails test_private_modules_stay_in_their_package, and so does fixing this one (then drop it).
FOUND_PRIVATE_MODULE_CROSSINGS = {
    ("omnictrl.cli.export", "omnictrl.export._folder"): "cmd_export imports earlier_export from the private module "
    "omnictrl.export._folder (omnictrl.export itself imports it but does not list it in __all__)",
}

#: What ``import omnictrl`` must not load (CHANGELOG Changed: no realtime, export or
#: scipy.stats; and by the brief: no cli, plotting, matplotlib, mujoco, python-control).
HEAVY = ("omnictrl.realtime", "omnictrl.export", "omnictrl.cli", "omnictrl.plotting", "omnictrl.control", "matplotlib", "mujoco",
         "control", "scipy.stats")  # fmt: skip


# --- helpers ----------------------------------------------------------------------------------


def _env(pythonpath: Path = ROOT) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg", COLUMNS="100", PYTHONPATH=str(pythonpath))
    env.pop("PYTHONWARNINGS", None)
    return env


def _python(code: str, pythonpath: Path = ROOT, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], env=_env(pythonpath), capture_output=True, text=True, timeout=timeout,
                          cwd=str(pythonpath))  # fmt: skip


def _import(module: str):
    """The module, imported; a module kept under a deprecated name warns, which is checked in
    test_control_module_is_a_warning_alias, not here."""
    if module in RENAMED_MODULES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return importlib.import_module(module)
    return importlib.import_module(module)


def _where(module: str) -> str:
    return MOVED_MODULES[module][0] if module in MOVED_MODULES else module


def _get(path: str):
    """The object at ``module:name`` in the code under test (moved modules followed)."""
    module, name = path.split(":")
    return getattr(_import(_where(module)), name)


def _has(module, name: str) -> bool:
    try:
        getattr(module, name)  # getattr, not the namespace: module __getattr__ loads on first use
    except AttributeError:
        return False
    return True


def _kind(obj) -> str:  # as tools/freeze_public_api.py names them
    if inspect.isclass(obj):
        return "class"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "function"
    return type(obj).__name__


def _modules_on_disk(root: Path, package: str = "omnictrl") -> list[str]:
    names = []
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names.append(".".join(parts))
    return sorted(names)


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@pytest.fixture(scope="module")
def old_tree(tmp_path_factory) -> Path:
    """The package as it was at 47b0da2, from this repository's history (git archive)."""
    out = tmp_path_factory.mktemp("at_47b0da2")
    try:
        blob = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", OLD_COMMIT, "omnictrl"], capture_output=True,
                              check=True, timeout=120).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError) as exc:
        if os.environ.get("CI"):  # CI clones the whole history: there a missing commit is a failure
            raise
        pytest.skip(f"commit {OLD_COMMIT} not in this clone's history ({exc}): the checks against its sources need it")
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(out, filter="data")
    return out


def pytest_generate_tests(metafunc):
    # Parametrised from the data at the end of this file (defined after the tests).
    if "old_module" in metafunc.fixturenames:
        metafunc.parametrize("old_module", sorted(PUBLIC_API_47B0DA2))
    if "same_group" in metafunc.fixturenames:
        metafunc.parametrize("same_group", SAME_OBJECT_47B0DA2, ids=[g[0] for g in SAME_OBJECT_47B0DA2])
    if "old_callable" in metafunc.fixturenames:
        metafunc.parametrize("old_callable", sorted(SIGNATURES_47B0DA2))
    if "positional_callable" in metafunc.fixturenames:
        metafunc.parametrize("positional_callable", sorted(SIGNATURES_47B0DA2))


# === 1. the public API of 47b0da2 ============================================================


def test_the_code_under_test_is_this_checkout():
    import omnictrl

    assert Path(omnictrl.__file__).resolve().parent == ROOT / "omnictrl", "run with PYTHONPATH set to this checkout"


def test_the_frozen_api_covers_every_module_of_47b0da2(old_tree):
    frozen = set(PUBLIC_API_47B0DA2) | set(NOT_IMPORTED_47B0DA2)
    assert frozen == set(_modules_on_disk(old_tree)), "the frozen data must list every module of 47b0da2, none skipped"
    assert set(NOT_IMPORTED_47B0DA2) == set(NOT_IMPORTED)


def test_the_exceptions_are_the_documented_ones():
    changelog = (ROOT / "CHANGELOG.md").read_text()
    unreleased = changelog.split("## Unreleased", 1)[1].split("\n## ", 1)[0]
    for old, (new, _) in MOVED_MODULES.items():
        assert f"`{old}`" in unreleased and f"`{new}`" in unreleased, (old, new)
    assert "the module `omnictrl.control`" in unreleased and "`omnictrl.controller`" in unreleased
    assert "`omnictrl.planning.SolverOptions`" in unreleased and "`omnictrl.NLPOptions`" in unreleased
    for path, params in SIGNATURE_CHANGES.items():
        owner = path.split(":")[1]
        for p in params:
            if p != "dt":
                assert re.search(rf"{owner}\([^|]*\b{p}=", unreleased), (path, p)
    assert "dt=None" in unreleased and "SensorSuite(sensors)" in unreleased
    for old, (new, _) in MOVED_MODULES.items():
        assert old in PUBLIC_API_47B0DA2 and importlib.util.find_spec(new) is not None


def test_public_names_of_47b0da2_are_importable_where_they_were(old_module):
    spec = PUBLIC_API_47B0DA2[old_module]
    names = sorted(set(spec["defined"]) | set(spec["all"] or ()))
    mod = _import(_where(old_module))
    missing = [n for n in names if not _has(mod, n)]
    assert not missing, f"{old_module}: gone from {_where(old_module)}: {missing}"
    if spec["all"] is not None and old_module not in MOVED_MODULES:
        # `from module import *` still gives what it gave.
        assert set(spec["all"]) <= set(getattr(mod, "__all__", ())), f"{old_module}.__all__ lost {sorted(set(spec['all']) - set(mod.__all__))}"


def test_names_that_were_one_object_are_still_one_object(same_group):
    objects = [_get(p) for p in same_group]
    apart = [p for p, o in zip(same_group, objects) if o is not objects[0]]
    assert not apart, f"in 47b0da2 {same_group[0]} and {apart} were the same object; now they are not"


def test_every_package_export_is_the_defining_modules_object():
    # The brief's rule in its own words: omnictrl.X is omnictrl.sub.X wherever both exist in
    # 47b0da2's API (through the package and its subpackages), whatever the groups say.
    pairs = []
    for module, spec in PUBLIC_API_47B0DA2.items():
        for name in spec["defined"]:
            parts = module.split(".")
            for i in range(1, len(parts)):
                pkg = ".".join(parts[:i])
                if pkg in PUBLIC_API_47B0DA2 and name in (PUBLIC_API_47B0DA2[pkg]["all"] or ()):
                    pairs.append((f"{pkg}:{name}", f"{module}:{name}"))
    assert len(pairs) > 100
    apart = [(a, b) for a, b in pairs if _get(a) is not _get(b)]
    assert not apart


def test_names_are_still_the_same_kind_of_thing():
    changed = []
    for kind, paths in KINDS_47B0DA2.items():
        for path in paths:
            now = _kind(_get(path))
            if now != kind:
                changed.append(f"{path}: {kind} -> {now}")
    assert not changed


def test_constants_keep_their_values():
    changed = {p: (old, repr(_get(p))) for p, old in CONSTANTS_47B0DA2.items() if repr(_get(p)) != old}
    for p in list(changed):
        new = _get(p)
        old = eval(changed[p][0])  # a literal of the frozen data
        if p in CONSTANTS_EXTENDED and isinstance(new, tuple) and repr(new[:len(old)]) == changed[p][0]:
            del changed[p]  # documented extension: every old entry kept at its index
        elif p in CONSTANTS_EXTENDED and isinstance(new, dict) and all(new.get(k) == v for k, v in old.items()):
            del changed[p]  # documented extension: every old key kept with its value
        elif p in CONSTANTS_CHANGED and changed[p][1] == CONSTANTS_CHANGED[p][0]:
            del changed[p]  # documented change, to exactly the documented value
    assert not changed


def test_renamed_names_are_still_there_with_their_replacement():
    for old, (new, _) in RENAMED_NAMES.items():
        # The old options class (its own fields, in their old order) converts to the new one,
        # which is what the planner, its one user, takes (checked in the alias tests below).
        with pytest.warns(DeprecationWarning):
            converted = _get(old)().to_nlp()
        assert isinstance(converted, _get(new)), f"{old} must convert to {new}"
    for old, (new, _) in RENAMED_MODULES.items():
        new_mod = importlib.import_module(new)
        for name in PUBLIC_API_47B0DA2[old]["defined"]:
            assert getattr(new_mod, name) is _get(f"{old}:{name}"), name


def test_every_all_entry_of_the_current_code_exists():
    # Not 47b0da2's API: a stale __all__ breaks `from module import *` today.
    stale = []
    for module in _modules_on_disk(ROOT):
        if module in NOT_IMPORTED:
            continue
        mod = _import(module)
        stale += [f"{module}:{n}" for n in getattr(mod, "__all__", ()) if not _has(mod, n)]
    assert not stale


_PARAM = re.compile(r"^(pos|pk|var|kw|varkw):(\w+)(?:=(.*))?$", re.S)
_KINDS = {"pos": inspect.Parameter.POSITIONAL_ONLY, "pk": inspect.Parameter.POSITIONAL_OR_KEYWORD, "var": inspect.Parameter.VAR_POSITIONAL,
          "kw": inspect.Parameter.KEYWORD_ONLY, "varkw": inspect.Parameter.VAR_KEYWORD}  # fmt: skip


def _old_params(path: str) -> list[tuple[inspect._ParameterKind, str, str | None]]:
    out = []
    for text in SIGNATURES_47B0DA2[path]:
        kind, name, default = _PARAM.match(text).groups()
        out.append((_KINDS[kind], name, default))
    return out


def _new_signature(path: str) -> inspect.Signature:
    return inspect.signature(_get(path))


def test_callables_accept_what_they_accepted(old_callable):
    """Every parameter of 47b0da2 is still there, the same way (by keyword, by position), with
    the same default, unless CHANGELOG.md documents the change; no new required parameter."""
    P = inspect.Parameter
    new = _new_signature(old_callable).parameters
    documented = SIGNATURE_CHANGES.get(old_callable, {})
    old = _old_params(old_callable)
    problems = []
    for kind, name, default in old:
        if kind is P.VAR_POSITIONAL:
            if not any(p.kind is P.VAR_POSITIONAL for p in new.values()):
                problems.append(f"*{name} gone")
            continue
        if kind is P.VAR_KEYWORD:
            if not any(p.kind is P.VAR_KEYWORD for p in new.values()):
                problems.append(f"**{name} gone")
            continue
        if name in documented:
            continue
        if name not in new:
            problems.append(f"{name} gone")
            continue
        p = new[name]
        if kind in (P.POSITIONAL_OR_KEYWORD, P.KEYWORD_ONLY) and p.kind not in (P.POSITIONAL_OR_KEYWORD, P.KEYWORD_ONLY):
            problems.append(f"{name} no longer by keyword")
        if kind in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD) and p.kind not in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD):
            problems.append(f"{name} no longer by position")
        now = None if p.default is P.empty else repr(p.default)
        if now != default:
            problems.append(f"{name}: default {default} -> {now}")
    names = {n for _, n, _ in old}
    problems += [f"new required parameter {p.name}" for p in new.values()
                 if p.name not in names and p.default is P.empty and p.kind not in (P.VAR_POSITIONAL, P.VAR_KEYWORD)]  # fmt: skip
    assert not problems, f"{old_callable}: {problems}"
    # The documented ones that left the signature are still taken, through a **kwargs (of the
    # callable, or of a wrapper that inspect.signature looks through); what they do is part 3.
    obj = _get(old_callable)
    outer = inspect.signature(obj.__init__ if inspect.isclass(obj) else obj, follow_wrapped=False).parameters
    for name in documented:
        assert name in new or any(p.kind is P.VAR_KEYWORD for p in [*new.values(), *outer.values()]), (old_callable, name)


def test_positional_parameters_keep_their_order(positional_callable):
    P = inspect.Parameter
    old = [n for k, n, _ in _old_params(positional_callable) if k in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD)]
    new = [p.name for p in _new_signature(positional_callable).parameters.values() if p.kind in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD)]
    keep = POSITIONAL_ORDER_CHANGED.get(positional_callable, (len(old), ""))[0]
    assert new[:keep] == old[:keep]
    if keep < len(old):
        assert new[: len(old)] != old  # documented as changed: it did change (else drop the entry)


def test_solver_options_positional_call_means_what_it_meant():
    from omnictrl.planning import SolverOptions

    with pytest.warns(DeprecationWarning):
        options = SolverOptions(1e-6, 500, True)  # 47b0da2: tol, max_iter, compiled
    assert (options.tol, options.max_iter, options.compiled) == (1e-6, 500, True)


def test_python_m_omnictrl_and_the_help_texts_are_those_of_47b0da2():
    # omnictrl.__main__ is not imported (it runs the command line): run it, and compare every
    # help text with 47b0da2's (CHANGELOG: command-line help unchanged), at 100 columns.
    import hashlib

    out = subprocess.run([sys.executable, "-m", "omnictrl", "--help"], env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert hashlib.sha256(out.stdout.encode()).hexdigest()[:16] == HELP_47B0DA2["python -m omnictrl --help"]
    code = (
        "import argparse, hashlib, json\n"
        "from omnictrl.cli import build_parser\n"
        "p = build_parser()\n"
        "sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))\n"
        "h = lambda q: hashlib.sha256(q.format_help().encode()).hexdigest()[:16]\n"
        "print(json.dumps({'': h(p), **{n: h(s) for n, s in sub.choices.items()}}))\n"
    )
    res = _python(code)
    assert res.returncode == 0, res.stderr
    now = json.loads(res.stdout)
    for verb in HELP_CHANGED:  # documented as changed: it did change (else drop the entry)
        assert now.pop(verb) != HELP_47B0DA2["verbs"][verb], verb
    old = {k: v for k, v in HELP_47B0DA2["verbs"].items() if k not in HELP_CHANGED}
    assert now == old, sorted(k for k in now.keys() | old.keys() if now.get(k) != old.get(k))


# === 2. the import graph, recorded at run time =================================================

_PROBE = r'''
import builtins, importlib, importlib.util, json, os, sys, warnings
from pathlib import Path

root, package, out_path = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
sys.path.insert(0, str(root))


def ours(name):
    return name == package or name.startswith(package + ".")


modules = []
for path in sorted((root / package).rglob("*.py")):
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    name = ".".join(parts)
    if name != package + ".__main__":  # runs the command line
        modules.append(name)


def one_import(target):
    """Import target in this (fresh) process; what it loaded, who asked for what."""
    edges, private = set(), set()
    orig_import, orig_import_module = builtins.__import__, importlib.import_module

    def record(importer, base, fromlist):
        if not (importer and ours(importer) and ours(base)):
            return
        subs = [f"{base}.{i}" for i in fromlist if f"{base}.{i}" in sys.modules]
        attrs = [i for i in fromlist if f"{base}.{i}" not in sys.modules]
        if not fromlist or attrs:  # the module itself (not only its submodules) was needed
            if base != importer:
                edges.add((importer, base))
        for s in subs:
            if s != importer:
                edges.add((importer, s))
        for a in attrs:
            if a.startswith("_") and not a.startswith("__") and base != importer:
                private.add((importer, base, a))

    def hook(name, globals=None, locals=None, fromlist=(), level=0):
        module = orig_import(name, globals, locals, fromlist, level)
        g = globals or {}
        importer = g.get("__name__")
        try:
            if level:
                pkg = g.get("__package__") or (importer if "__path__" in g else importer.rpartition(".")[0])
                base = importlib.util.resolve_name("." * level + name, pkg)
            else:
                base = name
        except Exception:
            return module
        record(importer, base, tuple(i for i in (fromlist or ()) if i != "*"))
        return module

    def import_module(name, package=None):
        module = orig_import_module(name, package)
        record(sys._getframe(1).f_globals.get("__name__"), module.__name__, ())
        return module

    before = set(sys.modules)
    error = None
    builtins.__import__, importlib.import_module = hook, import_module
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            orig_import_module(target)
    except BaseException as exc:  # noqa: BLE001 -- reported
        error, caught = f"{type(exc).__name__}: {exc}", []
    finally:
        builtins.__import__, importlib.import_module = orig_import, orig_import_module
    return {
        "loaded": sorted(m for m in set(sys.modules) - before if ours(m) and m != target),
        "others": sorted(m for m in set(sys.modules) - before if not ours(m)),
        "edges": sorted(edges),
        "private": sorted(private),
        "error": error,
        "warnings": [f"{w.category.__name__}: {w.message}" for w in caught],
    }


def in_child(work):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            data = json.dumps(work())
        except BaseException as exc:  # noqa: BLE001
            data = json.dumps({"error": f"probe failed: {exc!r}"})
        with os.fdopen(w, "w") as f:
            f.write(data)
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        data = f.read()
    os.waitpid(pid, 0)
    return json.loads(data)


def everything():
    for m in modules:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                importlib.import_module(m)
        except BaseException:  # noqa: BLE001 -- one_import reports it
            pass
    return sorted((n for n in sys.modules if not ours(n)), key=lambda n: n.count("."))


# The third-party modules the package uses, loaded once here so that each child only loads
# the package's own modules (forking is cheap, importing casadi is not); never the package.
for name in in_child(everything):
    if name not in sys.modules:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                importlib.import_module(name)
        except BaseException:  # noqa: BLE001
            pass
assert not any(ours(n) for n in sys.modules), "the probe's parent must not hold the package"
result = {m: in_child(lambda m=m: one_import(m)) for m in modules}
Path(out_path).write_text(json.dumps(result))
'''


def _probe(root: Path, package: str, out: Path) -> dict:
    script = out.with_suffix(".py")
    script.write_text(_PROBE)
    # One thread per numerical library: the probe forks after loading them.
    env = dict(_env(root), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    res = subprocess.run([sys.executable, str(script), str(root), package, str(out)], env=env, capture_output=True, text=True,
                         timeout=900, cwd=str(root))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> dict:
    """Per module of the code under test: what importing it loads, the import-time edges
    (importer -> module it asked for), private names it imported, errors, warnings."""
    return _probe(ROOT, "omnictrl", tmp_path_factory.mktemp("probe") / "probe.json")


#: The tests that read the probe: slow (one child process per module), and kept on one xdist
#: worker (``make test`` runs ``--dist loadgroup``) so that the probe runs once.
def PROBED(test):
    return pytest.mark.slow(pytest.mark.xdist_group("test_independent_api_probe")(test))


def _edges(probe: dict) -> set[tuple[str, str]]:
    return {tuple(e) for data in probe.values() for e in data["edges"]}


def _cycles(edges: set[tuple[str, str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), and self-loops."""
    graph = collections.defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _with_parent_packages(edges: set[tuple[str, str]]) -> set[tuple[str, str]]:
    """Also an edge to every package that must be initialised to reach the target (importing
    a.b.c runs a/__init__ and a/b/__init__), except the importer's own parents."""
    def parents(m):
        parts = m.split(".")
        return {".".join(parts[:i]) for i in range(1, len(parts))}

    out = set(edges)
    for a, b in edges:
        out |= {(a, p) for p in parents(b) - parents(a) - {a}}
    return out


@PROBED
def test_the_probe_imported_every_module_cleanly(probe):
    expected = set(_modules_on_disk(ROOT)) - set(NOT_IMPORTED)
    assert set(probe) == expected
    assert not {m: d["error"] for m, d in probe.items() if d["error"]}
    # The parent held the third-party packages, so a child loading one means the probe did
    # not see it all (the checks on what loads would be blind there).
    assert not {m: d["others"] for m, d in probe.items() if d["others"]}
    # Only the deprecated module warns when imported (the library itself uses no deprecated name).
    warned = {m: d["warnings"] for m, d in probe.items() if d["warnings"]}
    assert set(warned) == set(RENAMED_MODULES), warned
    for old, (new, _) in RENAMED_MODULES.items():
        assert len(warned[old]) == 1 and warned[old][0].startswith("DeprecationWarning: omnictrl:") and f"use {new}" in warned[old][0]


def _light_import(pythonpath: Path) -> tuple[list[str], dict]:
    code = (
        "import json, sys\n"
        "import omnictrl\n"
        "loaded = sorted(sys.modules)\n"
        "lazy = {}\n"
        "for name, (module, attribute) in {'realtime': ('omnictrl.realtime', None), 'CController': ('omnictrl.export', 'CController'),\n"
        "        'export_c': ('omnictrl.export', 'export_c'), 'load_c': ('omnictrl.export', 'load_c')}.items():\n"
        "    import importlib\n"
        "    value = getattr(omnictrl, name)\n"
        "    target = importlib.import_module(module)\n"
        "    lazy[name] = value is (target if attribute is None else getattr(target, attribute))\n"
        "print(json.dumps([loaded, lazy]))\n"
    )
    res = _python(code, pythonpath)
    assert res.returncode == 0, res.stderr
    loaded, lazy = json.loads(res.stdout)
    return loaded, lazy


def _heavy(loaded: list[str]) -> list[str]:
    return sorted({h for h in HEAVY for m in loaded if _in(m, h)})


def test_import_omnictrl_is_light():
    loaded, lazy = _light_import(ROOT)
    assert _heavy(loaded) == []
    assert lazy == {"realtime": True, "CController": True, "export_c": True, "load_c": True}  # and they load on first use


def test_the_light_import_check_sees_what_47b0da2_loaded(old_tree):
    # The same check on the old package: it loaded the real-time and export packages.
    loaded, _ = _light_import(old_tree)
    assert {"omnictrl.realtime", "omnictrl.export"} <= set(_heavy(loaded))


@PROBED
def test_nothing_outside_the_cli_imports_the_cli(probe):
    outside = {m: d for m, d in probe.items() if not _in(m, "omnictrl.cli")}
    loads = {m: [x for x in d["loaded"] if _in(x, "omnictrl.cli")] for m, d in outside.items()}
    assert not {m: v for m, v in loads.items() if v}, "importing these loads the command line"
    asks = sorted((a, b) for a, b in _edges(probe) if _in(b, "omnictrl.cli") and not _in(a, "omnictrl.cli"))
    assert not asks
    # The same in the sources, imports inside functions included (they run later, not at import).
    static = sorted({(m, t) for m, _, t, _ in _static_imports(ROOT) if _in(t, "omnictrl.cli") and not _in(m, "omnictrl.cli")})
    assert static == sorted((m, "omnictrl.cli") for m in CLI_IMPORTERS)


@PROBED
def test_no_import_cycle(probe):
    edges = _edges(probe)
    assert len(edges) > 300  # the probe saw the graph
    assert _cycles(edges) == []
    assert _cycles(_with_parent_packages(edges)) == []


@PROBED
def test_no_private_name_imported_at_run_time(probe):
    assert not {m: d["private"] for m, d in probe.items() if d["private"]}


@PROBED
def test_what_importing_each_module_loads_is_what_its_imports_lead_to(probe):
    # Two readings of one graph: the modules a fresh import loaded (sys.modules), and the
    # closure of the import-time edges with the packages on the way; they must agree.
    edges = _with_parent_packages(_edges(probe))
    graph = collections.defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    differ = {}
    for m, d in probe.items():
        parts = m.split(".")
        todo = [m] + [".".join(parts[:i]) for i in range(1, len(parts))]
        seen = set()
        while todo:
            v = todo.pop()
            if v not in seen:
                seen.add(v)
                todo.extend(graph[v])
        if seen - {m} != set(d["loaded"]):
            differ[m] = (sorted(seen - {m} - set(d["loaded"])), sorted(set(d["loaded"]) - seen))
    assert not differ


def test_the_probe_finds_a_cycle_and_a_private_import(tmp_path):
    pkg = tmp_path / "toypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .a import A\n")
    (pkg / "a.py").write_text("from .b import B, _hidden\nA = 1\n")
    (pkg / "b.py").write_text("B = 2\n_hidden = 3\nfrom . import a  # the cycle\n")
    (pkg / "c.py").write_text("import importlib\nimportlib.import_module('toypkg.b')\n")
    data = _probe(tmp_path, "toypkg", tmp_path / "probe.json")
    edges = _edges(data)
    assert {("toypkg", "toypkg.a"), ("toypkg.a", "toypkg.b"), ("toypkg.b", "toypkg.a"), ("toypkg.c", "toypkg.b")} <= edges
    assert _cycles(edges) == [["toypkg.a", "toypkg.b"]]
    assert all(d["private"] == [["toypkg.a", "toypkg.b", "_hidden"]] for d in data.values())  # every import runs toypkg/__init__
    assert data["toypkg.c"]["loaded"] == ["toypkg", "toypkg.a", "toypkg.b"]


# --- the same rules, read from the sources ------------------------------------------------


def _imports(source: str) -> list[tuple[int, int, str, str, int, list[str]]]:
    """Every import statement, anywhere (functions, TYPE_CHECKING blocks, try blocks):
    (line, depth, "from" or "import", module as written, dots, names)."""
    toks = [t for t in tokenize.generate_tokens(io.StringIO(source).readline) if t.type not in (tokenize.COMMENT, tokenize.NL)]
    out, depth, start, i = [], 0, True, 0
    while i < len(toks):
        t = toks[i]
        if t.type == tokenize.INDENT:
            depth += 1
        elif t.type == tokenize.DEDENT:
            depth -= 1
        if t.type in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT) or (t.type == tokenize.OP and t.string == ";"):
            start, i = True, i + 1
            continue
        if t.type == tokenize.OP and t.string == ":":  # `if x: import y` on one line
            start, i = True, i + 1
            continue
        if not (start and t.type == tokenize.NAME and t.string in ("from", "import")):
            start, i = False, i + 1
            continue
        j = i + 1
        while j < len(toks) and toks[j].type != tokenize.NEWLINE and not (toks[j].type == tokenize.OP and toks[j].string == ";"):
            j += 1
        words = [x.string for x in toks[i + 1 : j] if x.string not in ("(", ")")]
        if t.string == "from":
            k = level = 0
            while words[k] in (".", "..."):
                level, k = level + len(words[k]), k + 1
            base = []
            while words[k] != "import":
                base.append(words[k])
                k += 1
            names = [n for n in " ".join(words[k + 1 :]).split(",")]
            out.append((t.start[0], depth, "from", "".join(base), level, [n.split()[0] for n in names if n.strip()]))
        else:
            for item in " ".join(words).replace(" . ", ".").split(","):
                out.append((t.start[0], depth, "import", item.split()[0].replace(" ", ""), 0, []))
        start, i = False, j
    return out


def _static_imports(root: Path, package: str = "omnictrl") -> list[tuple[str, int, str, list[str]]]:
    """(module, line, target module, names imported from it) for every import of the package's
    own modules; ``from pkg import sub`` counts as an import of ``pkg.sub`` when it is a module."""
    modules = set(_modules_on_disk(root, package))
    out = []
    for module in sorted(modules):
        path = root / (module.replace(".", "/") + ("/__init__.py" if (root / module.replace(".", "/")).is_dir() else ".py"))
        pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for line, _, kind, base, level, names in _imports(path.read_text()):
            target = importlib.util.resolve_name("." * level + base, pkg) if level else base
            if not _in(target, package):
                continue
            subs = [n for n in names if f"{target}.{n}" in modules]
            attrs = [n for n in names if f"{target}.{n}" not in modules]
            if kind == "import" or attrs or not names:
                out.append((module, line, target, attrs))
            out += [(module, line, f"{target}.{n}", []) for n in subs]
    return out


def _private_names(root: Path) -> set[tuple[str, str, str]]:
    """(importer, module, name): ``from module import _name`` across modules."""
    return {(m, t, n) for m, _, t, names in _static_imports(root) for n in names if n.startswith("_") and not n.startswith("__") and t != m}


def _private_module_crossings(root: Path) -> set[tuple[str, str]]:
    """(importer, private module) where the importer is outside the private module's package."""
    out = set()
    for m, _, t, _ in _static_imports(root):
        parts = t.split(".")
        for i, part in enumerate(parts):
            if part.startswith("_") and not part.startswith("__"):
                owner = ".".join(parts[:i])
                if not _in(m, owner):
                    out.add((m, ".".join(parts[: i + 1])))
                break
    return out


def test_no_private_name_imported_across_modules():
    assert _private_names(ROOT) == set()


def test_private_modules_stay_in_their_package():
    assert _private_module_crossings(ROOT) == set(FOUND_PRIVATE_MODULE_CROSSINGS)


def test_the_source_scan_finds_what_47b0da2_had(old_tree):
    # The scanner is not blind: on 47b0da2 it finds the private imports that commit had
    # (listed from reading its sources), and the imports of the cli outside it.
    assert _private_names(old_tree) == PRIVATE_IMPORTS_47B0DA2
    cli = sorted({m for m, _, t, _ in _static_imports(old_tree) if _in(t, "omnictrl.cli") and not _in(m, "omnictrl.cli")})
    assert cli == ["omnictrl.__main__", "omnictrl.export.cli_verb", "omnictrl.realtime.cli_verbs"]


def test_the_source_scan_reads_every_form_of_import():
    source = (
        "from __future__ import annotations\n"
        "import os, omnictrl.model as m\n"
        "from . import fileio, _x\n"
        "from ..planning.solve import (\n    Planner,\n    _hidden as h,  # comment\n)\n"
        "if True: from .a import b\n"
        "def f():\n    from ...q import _z; import r.s\n"
    )
    found = [(depth, kind, base, level, names) for _, depth, kind, base, level, names in _imports(source)]
    assert found == [
        (0, "from", "__future__", 0, ["annotations"]), (0, "import", "os", 0, []), (0, "import", "omnictrl.model", 0, []),
        (0, "from", "", 1, ["fileio", "_x"]), (0, "from", "planning.solve", 2, ["Planner", "_hidden"]), (0, "from", "a", 1, ["b"]),
        (1, "from", "q", 3, ["_z"]), (1, "import", "r.s", 0, []),
    ]  # fmt: skip


@PROBED
def test_static_and_runtime_graphs_agree(probe):
    # Every module-level import in the sources (outside `if TYPE_CHECKING:`, which never runs)
    # shows as a run-time edge, and every run-time edge is an import in the sources.
    runtime = _edges(probe)
    static = [(m, line, t) for m, line, t, _ in _static_imports(ROOT) if m != t and m not in NOT_IMPORTED]
    assert not sorted(runtime - {(m, t) for m, _, t in static}), "run-time imports no source line explains"
    top_lines = {}
    for m in probe:
        path = ROOT / (m.replace(".", "/") + ("/__init__.py" if (ROOT / m.replace(".", "/")).is_dir() else ".py"))
        top_lines[m] = {n.lineno for n in ast.parse(path.read_text()).body if isinstance(n, (ast.Import, ast.ImportFrom))}
    module_level = {(m, t) for m, line, t in static if line in top_lines[m]}
    assert len(module_level) > 300
    assert sorted(module_level - runtime) == [], "module-level imports the probe did not see"


# === 3. the deprecated aliases ================================================================


def _caught(warned, replacement: str) -> list[str]:
    """The messages, each checked: a DeprecationWarning from omnictrl, naming the replacement,
    attributed to the caller (this file), not to the library."""
    messages = [str(w.message) for w in warned]
    for w in warned:
        assert issubclass(w.category, DeprecationWarning)
        assert str(w.message).startswith("omnictrl:") and "deprecated" in str(w.message)
        assert Path(w.filename).resolve() == Path(__file__).resolve(), f"{w.message!s} points at {w.filename}:{w.lineno}"
    assert all(replacement in m for m in messages) if replacement else True
    return messages


def _old_default(path: str, name: str):
    for _, n, default in _old_params(path):
        if n == name:
            return ast.literal_eval(default)
    raise KeyError(name)


@pytest.fixture(scope="module")
def robot():
    import omnictrl as oc

    return oc.OmniRobot(oc.RobotParams())


@pytest.mark.parametrize(("old", "value", "new"), [
    ("nlp_tol", 1e-5, "nlp=NLPOptions(tol=...)"), ("nlp_max_iter", 77, "nlp=NLPOptions(max_iter=...)"),
    ("compiled_nlp", True, "nlp=NLPOptions(compiled=...)"), ("max_solve_time", 0.3, "time_limit=..."),
])  # fmt: skip
def test_mpc_options_renamed_keywords(old, value, new):
    from omnictrl import MPCOptions, NLPOptions

    replacement = {"nlp_tol": lambda: MPCOptions(nlp=NLPOptions(tol=value)), "nlp_max_iter": lambda: MPCOptions(nlp=NLPOptions(max_iter=value)),
                   "compiled_nlp": lambda: MPCOptions(nlp=NLPOptions(compiled=value)), "max_solve_time": lambda: MPCOptions(time_limit=value)}[old]()  # fmt: skip
    with pytest.warns(DeprecationWarning) as warned:
        given = MPCOptions(**{old: value})
    assert _caught(warned, f"use MPCOptions({new})") and len(warned) == 1
    assert given == replacement
    assert given.nlp_options() == replacement.nlp_options()
    with pytest.warns(DeprecationWarning) as warned:
        assert getattr(given, old) == value  # the old attribute, read
    _caught(warned, "use MPCOptions.")
    # The default of the old name is what 47b0da2 had, read through the new one.
    with pytest.warns(DeprecationWarning):
        assert getattr(MPCOptions(), old) == _old_default("omnictrl.mpc.base:MPCOptions", old)


def test_mpc_options_all_renamed_keywords_together():
    from omnictrl import MPCOptions, NLPOptions

    with pytest.warns(DeprecationWarning) as warned:
        old = MPCOptions(nlp_tol=1e-5, nlp_max_iter=77, compiled_nlp=True, max_solve_time=0.3, substeps=2)
    assert len(_caught(warned, "use MPCOptions(")) == 4
    assert old == MPCOptions(nlp=NLPOptions(tol=1e-5, max_iter=77, compiled=True), time_limit=0.3, substeps=2)
    # The converged backends' options with nothing given are 47b0da2's defaults.
    resolved = MPCOptions().nlp_options()
    old_defaults = {f: _old_default("omnictrl.mpc.base:MPCOptions", o) for f, o in
                    (("tol", "nlp_tol"), ("max_iter", "nlp_max_iter"), ("compiled", "compiled_nlp"), ("time_limit", "max_solve_time"))}  # fmt: skip
    assert {f: getattr(resolved, f) for f in old_defaults} == old_defaults


def test_nmpc_N_is_horizon(robot):
    from omnictrl import NMPC, MPCOptions

    nmpc = NMPC(robot, horizon=7, options=MPCOptions(compiled=False))
    with pytest.warns(DeprecationWarning) as warned:
        assert nmpc.N == nmpc.horizon == 7
    _caught(warned, "use NMPC.horizon")


def _suite():
    from omnictrl import sensors as S

    return S.SensorSuite([S.Encoders(2048), S.Gyro(), S.PoseFix(rate=10.0, latency=0.05)], 0.01, seed=1)


def test_mhe_renamed_keywords_and_attributes(robot):
    from omnictrl import MHE, NLPOptions
    from omnictrl.estimation import MHE_NLP

    with pytest.warns(DeprecationWarning) as warned:
        old = MHE(robot, _suite(), 0.01, max_iter=7, max_solve_time=0.2, tol=1e-5, compiled=False)
    messages = _caught(warned, "use MHE(options=NLPOptions(")
    assert [m.split(" is deprecated")[0] for m in messages] == [f"omnictrl: MHE({k}=...)" for k in ("max_iter", "max_solve_time", "tol", "compiled")]
    assert "NLPOptions(time_limit=...)" in messages[1]
    new = MHE(robot, _suite(), 0.01, options=NLPOptions(max_iter=7, time_limit=0.2, tol=1e-5, compiled=False))
    assert old.options == new.options
    for attr, field in (("max_iter", "max_iter"), ("max_solve_time", "time_limit"), ("tol", "tol"), ("compiled", "compiled")):
        with pytest.warns(DeprecationWarning) as warned:
            assert getattr(old, attr) == getattr(new.options, field)
        _caught(warned, f"use MHE.options.{field}")
    # The defaults are 47b0da2's.
    defaults = MHE(robot, _suite(), 0.01).options
    assert defaults == MHE_NLP
    assert {a: getattr(defaults, f) for a, f in (("max_iter", "max_iter"), ("max_solve_time", "time_limit"), ("tol", "tol"), ("compiled", "compiled"))} == {
        a: _old_default("omnictrl.estimation.mhe:MHE", a) for a in ("max_iter", "max_solve_time", "tol", "compiled")}  # fmt: skip


@pytest.fixture(scope="module")
def short_log():
    import omnictrl as oc
    from omnictrl.identification import record

    truth = oc.RobotParams(friction=0.02)
    prior = truth.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)
    ex = oc.excitation(prior, 1.0, "multisine", dt=0.01, seed=3)
    return prior, record(oc.RigidPlant(truth), ex.tau, 0.01, noise={"wheel_angles": 1e-3}, seed=0)


def test_identify_renamed_keywords(short_log):
    from omnictrl import NLPOptions, identify
    from omnictrl.identification import IDENTIFY_NLP

    prior, log = short_log
    with pytest.warns(DeprecationWarning) as warned:
        # The 1 s log is too short for the default method since it became prediction-error
        # (HELP_CHANGED, SIGNATURE_CHANGES): the renamed keywords are those of both.
        old = identify(prior, log, ("m", "Iz"), max_iter=3, time_limit=30.0, tol=1e-9, verbose=False, method="multiple-shooting")
    messages = _caught(warned, "use identify(options=NLPOptions(")
    assert [m.split(" is deprecated")[0] for m in messages] == [f"omnictrl: identify({k}=...)" for k in ("max_iter", "time_limit", "tol", "verbose")]
    new = identify(prior, log, ("m", "Iz"), options=NLPOptions(max_iter=3, time_limit=30.0, tol=1e-9, verbose=False), method="multiple-shooting")
    assert old.values == new.values and old.message == new.message and old.status == new.status
    assert {k: getattr(IDENTIFY_NLP, k) for k in ("max_iter", "time_limit", "tol", "verbose")} == {
        k: _old_default("omnictrl.identification.identify:identify", k) for k in ("max_iter", "time_limit", "tol", "verbose")}  # fmt: skip


def test_excitation_renamed_keywords():
    import numpy as np

    import omnictrl as oc
    from omnictrl.identification import EXCITATION_NLP

    prior = oc.RobotParams()
    with pytest.warns(DeprecationWarning) as warned:
        old = oc.excitation(prior, 1.0, "optimal", dt=0.01, seed=3, max_iter=3, time_limit=30.0)
    messages = _caught(warned, "use excitation(options=NLPOptions(")
    assert [m.split(" is deprecated")[0] for m in messages] == ["omnictrl: excitation(max_iter=...)", "omnictrl: excitation(time_limit=...)"]
    new = oc.excitation(prior, 1.0, "optimal", dt=0.01, seed=3, options=oc.NLPOptions(max_iter=3, time_limit=30.0))
    assert np.array_equal(old.tau, new.tau)
    assert {k: getattr(EXCITATION_NLP, k) for k in ("max_iter", "time_limit")} == {
        k: _old_default("omnictrl.identification.excitation:excitation", k) for k in ("max_iter", "time_limit")}  # fmt: skip


def test_solver_options_is_nlp_options_for_the_planner(robot):
    import omnictrl as oc
    from omnictrl.planning import PLAN_NLP, SolverOptions

    problem = oc.PlanProblem(start=[0, 0, 0], goal=[0.5, 0.2, 0.0], objective="time", N=10)
    given = dict(tol=1e-6, max_iter=50, compiled=False, verbose=False, mu_init=0.02, jit_flags=("-O0",), extra={"ipopt.print_level": 0})
    with pytest.warns(DeprecationWarning) as warned:
        old = SolverOptions(**given)
    _caught(warned, "use NLPOptions(")
    assert "omnictrl.NLPOptions" in str(warned[0].message)
    assert isinstance(old.to_nlp(), oc.NLPOptions)
    by_old = oc.Planner(robot, problem, options=old).options
    by_new = oc.Planner(robot, problem, options=oc.NLPOptions(**given)).options
    assert by_old == by_new
    assert by_old.solver_options("ipopt") == by_new.solver_options("ipopt")
    # With nothing given: the planner's defaults, which are 47b0da2's SolverOptions defaults.
    with pytest.warns(DeprecationWarning):
        default_old = oc.Planner(robot, problem, options=SolverOptions()).options
    assert default_old == oc.Planner(robot, problem).options == PLAN_NLP
    old_fields = {n: d for _, n, d in _old_params("omnictrl.planning.solve:SolverOptions")}
    for name, default in old_fields.items():
        assert getattr(PLAN_NLP, name) == ({} if default == "<factory>" else ast.literal_eval(default)), name
    assert PLAN_NLP.time_limit == float("inf")  # new, none by default (CHANGELOG Added)


def test_control_module_is_a_warning_alias(monkeypatch):
    import omnictrl
    import omnictrl.controller as controller

    monkeypatch.delitem(sys.modules, "omnictrl.control", raising=False)
    monkeypatch.delattr(omnictrl, "control", raising=False)
    with pytest.warns(DeprecationWarning) as warned:
        control = importlib.import_module("omnictrl.control")
    assert len(warned) == 1 and "the module omnictrl.control is deprecated" in str(warned[0].message)
    assert "use omnictrl.controller" in str(warned[0].message)
    for name in PUBLIC_API_47B0DA2["omnictrl.control"]["all"]:
        assert getattr(control, name) is getattr(controller, name), name
    assert set(control.__all__) == set(PUBLIC_API_47B0DA2["omnictrl.control"]["all"])
    # In a fresh interpreter, warnings as errors: the import fails, naming the replacement.
    res = _python("import omnictrl.control")
    assert res.returncode == 0  # warnings are not errors by default
    res = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-c", "import omnictrl.control"], env=_env(),
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 1 and "use omnictrl.controller" in res.stderr
    # python-control is still what `import control` gives next to omnictrl.
    res = _python("import omnictrl, control, sys; print(control.__name__, hasattr(control, 'tf'), 'omnictrl.control' in sys.modules)")
    assert res.stdout.split() == ["control", "True", "False"], res.stderr


# === the frozen data ==========================================================================
# Generated once by tools/freeze_public_api.py with PYTHONPATH at a checkout of 47b0da2.
PUBLIC_API_47B0DA2 = \
{'omnictrl': {'all': ['CController', 'Circle', 'ClosedLoopResult', 'ConfigError', 'ConstantAcceleration', 'ControlStep',
                      'Disturbances', 'EKF', 'Encoders', 'Excitation', 'FeasibilityReport', 'FeedForward', 'Gyro', 'Hold',
                      'Identification', 'Lemniscate', 'LimitCheck', 'LimitReport', 'Limits', 'Line', 'Log', 'MHE', 'MPCOptions',
                      'MPCWeights', 'Measurement', 'Method', 'NMPC', 'Objective', 'Obstacle', 'Odometry', 'OmniCtrlError',
                      'OmniRobot', 'PIGains', 'PaperCase', 'PlanProblem', 'PlanResult', 'PlanStatus', 'Planner', 'Plant',
                      'PointToPoint', 'PoseFix', 'RefSample', 'Reference', 'ReplayResult', 'RigidPlant', 'RobotParams',
                      'SensorSuite', 'SolverFailed', 'SolverOptions', 'Spline', 'TimingLaw', 'Trajectory', 'TrajectoryReference',
                      'VelocityLoop', 'Verification', 'VerifyOptions', 'Waypoint', 'Wheel', '__version__', 'check_feasibility',
                      'closed_loop', 'excitation', 'export_c', 'feedforward_torques', 'force_analysis', 'identify',
                      'inverse_torques', 'limit_report', 'load_c', 'paper_case', 'plan', 'replay_feedforward', 'simulate',
                      'symmetric_layout', 'verify_plan'],
              'defined': []},
 'omnictrl._display': {'all': None,
                       'defined': ['MESSAGE_CHARS', 'block', 'clip', 'fixed', 'limits_line', 'num', 'nums', 'title']},
 'omnictrl.animation': {'all': ['DEFAULT_FPS', 'FORMATS', 'MAX_FRAMES', 'animate', 'frame_count', 'load_result', 'output_format'],
                        'defined': ['DEFAULT_FPS', 'FORMATS', 'MAX_FRAMES', 'animate', 'frame_count', 'load_result', 'log',
                                    'output_format']},
 'omnictrl.cases': {'all': ['PaperCase', 'paper_case'],
                    'defined': ['PAPER_LIMITS_NOTE', 'PaperCase', 'case_invariants', 'paper_case', 'write_case_report']},
 'omnictrl.cli': {'all': None,
                  'defined': ['DEFAULT_SENSORS', 'ENCODER_MODELS', 'ESTIMATORS', 'EXCITE_LOG_NOISE', 'REFERENCE_KINDS',
                              'build_parser', 'cmd_animate', 'cmd_cache', 'cmd_cases', 'cmd_compare', 'cmd_demo', 'cmd_excite',
                              'cmd_identify', 'cmd_inverse', 'cmd_montecarlo', 'cmd_mpc', 'cmd_params', 'cmd_plan', 'cmd_sweep',
                              'cmd_tune', 'log', 'main']},
 'omnictrl.closedloop': {'all': ['ClosedLoopResult', 'Disturbances', 'closed_loop'],
                         'defined': ['ClosedLoopResult', 'DEFAULT_PLANT_SUBSTEPS', 'Disturbances', 'closed_loop', 'log']},
 'omnictrl.codegen': {'all': ['CacheEntry', 'CacheError', 'DEFAULT_FLAGS', 'DEFAULT_MAX_BYTES', 'JIT_OPTIONS', 'build_nlpsol',
                              'cache_dir', 'cache_entries', 'clear_cache', 'compile_function', 'default_cache_dir',
                              'prune_cache'],
                      'defined': ['CacheEntry', 'CacheError', 'DEFAULT_FLAGS', 'DEFAULT_MAX_BYTES', 'JIT_OPTIONS', 'build_nlpsol',
                                  'cache_dir', 'cache_entries', 'clear_cache', 'compile_function', 'default_cache_dir', 'log',
                                  'progress', 'prune_cache', 'stray_items']},
 'omnictrl.compare': {'all': ['compare_controllers', 'write_comparison'], 'defined': ['compare_controllers', 'write_comparison']},
 'omnictrl.control': {'all': ['ControlStep', 'Controller', 'DisturbanceAware', 'ReferenceWindow', 'TrackingController',
                              'check_measurement'],
                      'defined': ['ControlStep', 'Controller', 'DisturbanceAware', 'ReferenceWindow', 'TrackingController',
                                  'check_measurement']},
 'omnictrl.errors': {'all': ['ConfigError', 'OmniCtrlError', 'SolverFailed'],
                     'defined': ['ConfigError', 'OmniCtrlError', 'SolverFailed']},
 'omnictrl.estimation': {'all': ['CONTACT_ENCODERS', 'EKF', 'Estimate', 'EstimationRecord', 'Estimator', 'MHE', 'Odometry'],
                         'defined': ['CONTACT_ENCODERS']},
 'omnictrl.estimation.base': {'all': ['Estimate', 'EstimationRecord', 'Estimator'],
                              'defined': ['Estimate', 'EstimationRecord', 'Estimator']},
 'omnictrl.estimation.ekf': {'all': ['EKF', 'RateNoiseEstimate', 'check_measurements', 'wrap_angle'],
                             'defined': ['EKF', 'RateNoiseEstimate', 'check_measurements', 'log', 'wrap_angle']},
 'omnictrl.estimation.mhe': {'all': ['ArrivalUpdate', 'MHE', 'MHESolver'],
                             'defined': ['ArrivalUpdate', 'MHE', 'MHESolver', 'log']},
 'omnictrl.estimation.odometry': {'all': ['Odometry'], 'defined': ['EXTRAPOLATION_VARIANCE', 'Odometry']},
 'omnictrl.export': {'all': ['CController', 'EXPORT_FLAGS', 'ExportResult', 'export_c', 'load_c'],
                     'defined': ['CController', 'EXPORT_FLAGS', 'ExportResult', 'MANIFEST_VERSION', 'export_c', 'load_c']},
 'omnictrl.export._rti': {'all': None, 'defined': ['QP_MAX_ITER', 'QP_TOL', 'Sources', 'build']},
 'omnictrl.export._velocity': {'all': None, 'defined': ['build']},
 'omnictrl.export.cli_verb': {'all': None, 'defined': ['add_export_command', 'cmd_export']},
 'omnictrl.fileio': {'all': ['NONFINITE_KEY', 'TEMP_MARKER', 'atomic_path', 'column', 'dumps', 'nonfinite_paths', 'replaced_dir',
                             'savefig', 'savez', 'strict', 'write_bytes', 'write_csv', 'write_json', 'write_text', 'write_with'],
                     'defined': ['MAX_CARRIED', 'NONFINITE_KEY', 'TEMP_MARKER', 'atomic_path', 'column', 'dumps',
                                 'holds_working_folder', 'nonfinite_paths', 'pid_alive', 'replaced_dir', 'savefig', 'savez',
                                 'strict', 'write_bytes', 'write_csv', 'write_json', 'write_text', 'write_with']},
 'omnictrl.geometry': {'all': ['FOOTPRINT_FACTOR', 'RANK_RTOL', 'footprint_radius', 'matrix_rank', 'wheel_column',
                               'wheel_matrix'],
                       'defined': ['FOOTPRINT_FACTOR', 'RANK_RTOL', 'footprint_radius', 'matrix_rank', 'wheel_column',
                                   'wheel_matrix']},
 'omnictrl.identification': {'all': ['CHANNELS', 'ESTIMABLE', 'Excitation', 'Identification', 'IdentificationInterrupted', 'Log',
                                     'excitation', 'identify', 'record'],
                             'defined': []},
 'omnictrl.identification._model': {'all': ['COULOMB_EPS', 'PARAMS', 'UNITS', 'geometry', 'n_params', 'output_function',
                                            'param_vector', 'segment_function', 'step_function', 'twist_rates'],
                                    'defined': ['EXPAND_STEPS', 'PARAMS', 'UNITS', 'geometry', 'n_params', 'output_function',
                                                'param_vector', 'segment_function', 'state_size', 'step_function',
                                                'twist_rates']},
 'omnictrl.identification.excitation': {'all': ['Excitation', 'KINDS', 'excitation', 'information'],
                                        'defined': ['DESIGN_STEP', 'Excitation', 'KINDS', 'excitation', 'information']},
 'omnictrl.identification.identify': {'all': ['ESTIMABLE', 'Identification', 'IdentificationInterrupted', 'Z95', 'identify'],
                                      'defined': ['CHANNEL_UNITS', 'ESTIMABLE', 'HUBER_START_ITER', 'HUBER_START_TOL',
                                                  'Identification', 'IdentificationInterrupted', 'MAX_PERIOD', 'NOISE_ITER',
                                                  'NOISE_RTOL', 'PLAUSIBLE', 'Z95', 'identify']},
 'omnictrl.identification.log': {'all': ['CHANNELS', 'DEFAULT_STD', 'GAP_FACTOR', 'Log', 'PERIOD_RTOL', 'RATE_FACTOR', 'UNITS',
                                         'record'],
                                 'defined': ['CHANNELS', 'DEFAULT_STD', 'GAP_FACTOR', 'HEADER_SHOWN', 'Log', 'PERIOD_RTOL',
                                             'RATE_FACTOR', 'UNITS', 'record']},
 'omnictrl.identification.plots': {'all': ['plot_excitation', 'plot_residuals', 'save'],
                                   'defined': ['plot_excitation', 'plot_residuals', 'save']},
 'omnictrl.integrators': {'all': ['Method', 'build_discrete', 'rk4_states'],
                          'defined': ['Method', 'build_discrete', 'rk4', 'rk4_states']},
 'omnictrl.inverse': {'all': ['FeasibilityReport', 'ReplayResult', 'check_feasibility', 'feedforward_torques', 'force_analysis',
                              'inverse_torques', 'replay_feedforward'],
                      'defined': ['FeasibilityReport', 'ReplayResult', 'check_feasibility', 'feedforward_torques',
                                  'force_analysis', 'inverse_torques', 'replay_feedforward']},
 'omnictrl.limits': {'all': ['LimitCheck', 'LimitReport', 'check_limit', 'limit_report', 'violation_intervals'],
                     'defined': ['LimitCheck', 'LimitReport', 'RTOL', 'check_limit', 'limit_report', 'violation_intervals']},
 'omnictrl.model': {'all': ['OmniRobot', 'body_twist_rates', 'mass_matrix', 'wheel_friction'],
                    'defined': ['CACHE_SIZE', 'OmniRobot', 'body_twist_rates', 'mass_matrix', 'wheel_friction']},
 'omnictrl.mpc': {'all': ['Backend', 'ControlStep', 'Controller', 'MPCOptions', 'MPCWeights', 'NMPC', 'ReferenceWindow',
                          'TrackingController', 'check_measurement'],
                  'defined': []},
 'omnictrl.mpc.base': {'all': ['Backend', 'BackendSolution', 'ControlStep', 'Controller', 'MPCBackend', 'MPCOptions',
                               'MPCWeights', 'ReferenceWindow', 'StateValidity', 'TrackingController', 'check_measurement'],
                       'defined': ['Backend', 'BackendSolution', 'MPCBackend', 'MPCOptions', 'MPCWeights', 'StateValidity']},
 'omnictrl.mpc.nlp': {'all': ['FATROP_MU_INIT', 'NLPSolver'], 'defined': ['FATROP_MU_INIT', 'NLPSolver', 'VIOLATIONS_NAMED']},
 'omnictrl.mpc.nmpc': {'all': ['NMPC', 'ReferenceWindow', 'check_measurement'], 'defined': ['NMPC', 'log']},
 'omnictrl.mpc.rti': {'all': ['RTISolver'], 'defined': ['RTISolver']},
 'omnictrl.ocp': {'all': ['Deadline', 'QRQP_MAX_ITER', 'SOLVERS', 'StagewiseNLP', 'VIOLATION_TOL', 'describe_violations',
                          'solver_options'],
                  'defined': ['Deadline', 'QRQP_MAX_ITER', 'SOLVERS', 'StagewiseNLP', 'VIOLATION_TOL', 'describe_violations',
                              'solver_options']},
 'omnictrl.params': {'all': ['COULOMB_EPS', 'Limits', 'PAPER_LAYOUT', 'RobotParams', 'Wheel', 'symmetric_layout'],
                     'defined': ['COULOMB_EPS', 'Limits', 'PAPER_LAYOUT', 'RobotParams', 'Wheel', 'symmetric_layout']},
 'omnictrl.planning': {'all': ['DEFAULT_COPPER_LOSS', 'DirectCollocation', 'MultipleShooting', 'Objective', 'Obstacle',
                               'PlanProblem', 'PlanResult', 'PlanStatus', 'Planner', 'Solver', 'SolverOptions', 'Transcription',
                               'Verification', 'VerifyOptions', 'Waypoint', 'plan', 'verify_plan'],
                       'defined': []},
 'omnictrl.planning.freespace': {'all': ['FreeSpacePath', 'MotionBounds', 'free_space_path'],
                                 'defined': ['FreeSpacePath', 'MotionBounds', 'free_space_path']},
 'omnictrl.planning.problem': {'all': ['DEFAULT_COPPER_LOSS', 'MAX_INTERVALS', 'Objective', 'Obstacle', 'PlanProblem',
                                       'Waypoint'],
                               'defined': ['DEFAULT_COPPER_LOSS', 'MAX_INTERVALS', 'Objective', 'Obstacle', 'PlanProblem',
                                           'Waypoint']},
 'omnictrl.planning.solve': {'all': ['PlanResult', 'PlanStatus', 'Planner', 'Solver', 'SolverOptions', 'Verification',
                                     'VerifyOptions', 'plan'],
                             'defined': ['CLEARANCE_BUFFER', 'DURATION_CAUSE_FACTOR', 'GUESS_DIRECTIONS', 'GUESS_FORCE_DIVISOR',
                                         'GUESS_MIN_DISTANCE', 'GUESS_SPEED_FACTOR', 'INTERVAL_SPEED_SLACK', 'PATH_CACHE_SIZE',
                                         'PRECHECK_REL_TOL', 'PlanResult', 'PlanStatus', 'Planner', 'SOLVED_VIOLATION_TOL',
                                         'Solver', 'SolverOptions', 'T_ESTIMATE_FACTOR', 'T_PRESSED_FRACTION',
                                         'VIOLATION_REPORT_TOL', 'log', 'plan']},
 'omnictrl.planning.transcription': {'all': ['DirectCollocation', 'MultipleShooting', 'Stage', 'Transcription',
                                             'collocation_coefficients'],
                                     'defined': ['DirectCollocation', 'MultipleShooting', 'Stage', 'Transcription',
                                                 'collocation_coefficients']},
 'omnictrl.planning.verify': {'all': ['Verification', 'VerifyOptions', 'verify_plan'],
                              'defined': ['Verification', 'VerifyOptions', 'verify_plan']},
 'omnictrl.plants': {'all': ['ActuatorEffects', 'FamilyMember', 'FamilyRanges', 'MujocoPlant', 'Plant', 'PlantFamily',
                             'RigidPlant', 'SteppedPlant', 'as_plant'],
                     'defined': []},
 'omnictrl.plants.base': {'all': ['Plant', 'SteppedPlant', 'as_plant', 'uses_advance'],
                          'defined': ['Plant', 'SteppedPlant', 'as_plant', 'uses_advance']},
 'omnictrl.plants.family': {'all': ['ActuatorEffects', 'FamilyMember', 'FamilyRanges', 'PlantFamily'],
                            'defined': ['ActuatorEffects', 'FamilyMember', 'FamilyRanges', 'PlantFamily']},
 'omnictrl.plants.mujoco': {'all': ['MujocoGeometry', 'MujocoPlant', 'RollerShape', 'build_mjcf', 'rim_envelope'],
                            'defined': ['INSTALL_HINT', 'MujocoGeometry', 'MujocoPlant', 'RollerShape', 'build_mjcf',
                                        'plant_params', 'rim_envelope']},
 'omnictrl.plants.rigid': {'all': ['RigidPlant'], 'defined': ['MAX_CACHED_STEPS', 'RigidPlant']},
 'omnictrl.plotting': {'all': ['animate', 'annotate_limit_check', 'draw_limit', 'draw_robot', 'draw_wheel_signals',
                               'footprint_radius', 'plot_case', 'plot_closed_loop', 'plot_comparison', 'plot_estimation',
                               'plot_family_spread', 'plot_feasibility', 'plot_loop_bode', 'plot_monte_carlo', 'plot_path',
                               'plot_plan', 'plot_replay', 'plot_states', 'plot_step_comparison', 'plot_sweep',
                               'plot_wheel_signals', 'plot_wheels', 'plot_xy', 'plot_xy_time', 'run_conditions'],
                       'defined': ['POSE_FONT', 'SMALL', 'TITLE_CHARS', 'annotate_limit_check', 'draw_limit', 'draw_robot',
                                   'draw_wheel_signals', 'plot_case', 'plot_closed_loop', 'plot_comparison', 'plot_estimation',
                                   'plot_family_spread', 'plot_feasibility', 'plot_loop_bode', 'plot_monte_carlo', 'plot_path',
                                   'plot_plan', 'plot_replay', 'plot_states', 'plot_step_comparison', 'plot_sweep',
                                   'plot_wheel_signals', 'plot_wheels', 'plot_xy', 'plot_xy_time', 'run_conditions']},
 'omnictrl.realtime': {'all': ['DROP_REASONS', 'IO', 'LocalIO', 'PacketError', 'PlantInfo', 'PlantMeasurement', 'PlantServer',
                               'RealtimeResult', 'RealtimeStats', 'Receiver', 'ServerStats', 'UDPIO', 'check_host', 'check_plant',
                               'format_url', 'parse_url', 'plot_run', 'plot_timing', 'run'],
                       'defined': []},
 'omnictrl.realtime._tape': {'all': None,
                             'defined': ['BINS_PER_DECADE', 'CsvRecord', 'PlantFold', 'Quantiles', 'ReferenceChunks', 'log',
                                         'new_records']},
 'omnictrl.realtime.cli_verbs': {'all': None,
                                 'defined': ['MAX_RATE', 'PARTIAL_CSV', 'add_run_command', 'add_serve_plant_command', 'cmd_run',
                                             'cmd_serve_plant', 'parse_delay']},
 'omnictrl.realtime.io': {'all': ['IO', 'LocalIO', 'PlantInfo', 'PlantMeasurement', 'UDPIO', 'check_host', 'format_url',
                                  'parse_url'],
                          'defined': ['DEFAULT_LOG_SIZE', 'DEFAULT_PORT', 'IO', 'LocalIO', 'MAX_DRAIN', 'PlantInfo',
                                      'PlantMeasurement', 'UDPIO', 'check_host', 'format_url', 'parse_url', 'send_bounded']},
 'omnictrl.realtime.loop': {'all': ['RealtimeResult', 'RealtimeStats', 'check_plant', 'plot_run', 'plot_timing', 'run'],
                            'defined': ['OUTCOMES', 'RealtimeResult', 'RealtimeStats', 'check_plant', 'log', 'plot_run',
                                        'plot_timing', 'run']},
 'omnictrl.realtime.packet': {'all': ['BYE', 'COMMAND', 'DROP_REASONS', 'HELLO', 'MAGIC', 'MAX_PACKET', 'MAX_WHEELS',
                                      'MEASUREMENT', 'Packet', 'PacketError', 'REFUSE', 'Receiver', 'SensorBlock', 'VERSION',
                                      'decode', 'encode', 'encode_command', 'encode_hello', 'encode_measurement',
                                      'encode_plant_hello', 'encode_refuse', 'parse_command', 'parse_hello', 'parse_measurement',
                                      'parse_plant_hello', 'parse_refuse'],
                              'defined': ['BYE', 'COMMAND', 'DROP_REASONS', 'FUTURE_TOLERANCE', 'HELLO', 'KIND_NAMES', 'MAGIC',
                                          'MAX_FIRST_SEQ', 'MAX_PACKET', 'MAX_SEQ_JUMP', 'MAX_SEQ_RATE', 'MAX_WHEELS',
                                          'MEASUREMENT', 'Packet', 'PacketError', 'REFUSE', 'Receiver', 'SENSOR_CODES',
                                          'SENSOR_KINDS', 'SensorBlock', 'VERSION', 'decode', 'encode', 'encode_command',
                                          'encode_hello', 'encode_measurement', 'encode_plant_hello', 'encode_refuse',
                                          'parse_command', 'parse_hello', 'parse_measurement', 'parse_plant_hello',
                                          'parse_refuse']},
 'omnictrl.realtime.server': {'all': ['PlantServer', 'ServerStats'],
                              'defined': ['MAX_DRAIN', 'MAX_START_POSITION', 'MAX_START_WHEEL_SPEED', 'PlantServer',
                                          'START_SPEED_FACTOR', 'ServerStats']},
 'omnictrl.references': {'all': ['Circle', 'ConstantAcceleration', 'Hold', 'Lemniscate', 'Line', 'PointToPoint', 'RefSample',
                                 'Reference', 'Spline', 'TimingLaw', 'TrajectoryReference'],
                         'defined': ['Circle', 'ConstantAcceleration', 'Hold', 'Lemniscate', 'Line', 'MIN_KNOT_SPACING',
                                     'PointToPoint', 'RefSample', 'Reference', 'Spline', 'TimingLaw', 'TrajectoryReference',
                                     'quintic_progress', 'trapezoid_progress']},
 'omnictrl.robustness': {'all': ['CONTROLLERS', 'DIVERGED', 'FamilyRun', 'PIPELINES', 'REFERENCES', 'SETTLE', 'default_sensors',
                                 'family_run', 'make_controller', 'make_estimator', 'make_reference'],
                         'defined': ['CONTROLLERS', 'DIVERGED', 'FamilyRun', 'PIPELINES', 'REFERENCES', 'SETTLE',
                                     'default_sensors', 'family_run', 'make_controller', 'make_estimator', 'make_reference']},
 'omnictrl.sensors': {'all': ['Encoders', 'Gyro', 'Measurement', 'PoseFix', 'SensorSuite', 'describe', 'parse_sensors'],
                      'defined': ['Encoders', 'Gyro', 'Measurement', 'PoseFix', 'SensorSuite', 'describe', 'parse_sensors']},
 'omnictrl.simulate': {'all': ['check_state', 'simulate'], 'defined': ['TorqueInput', 'check_state', 'log', 'simulate']},
 'omnictrl.sweep': {'all': ['COLUMNS', 'SweepInterrupted', 'SweepMismatch', 'SweepPoint', 'SweepTask', 'count_saved',
                            'evaluate_point', 'grid_points', 'kill_pool', 'monte_carlo_points', 'point_fingerprint', 'read_table',
                            'run_sweep', 'task_fingerprint', 'worker_init'],
                    'defined': ['COLUMNS', 'FORMAT', 'SweepInterrupted', 'SweepMismatch', 'SweepPoint', 'SweepTask',
                                'count_saved', 'evaluate_point', 'grid_points', 'kill_pool', 'log', 'monte_carlo_points',
                                'point_fingerprint', 'read_table', 'run_sweep', 'task_description', 'task_fingerprint',
                                'worker_init']},
 'omnictrl.traction': {'all': ['GRAVITY', 'effective_limits', 'traction_matrix', 'traction_torque_limit', 'wheel_loads'],
                       'defined': ['GRAVITY', 'effective_limits', 'traction_matrix', 'traction_torque_limit', 'wheel_loads']},
 'omnictrl.trajectory': {'all': ['RESULT_KIND_KEY', 'STATE_NAMES', 'STATE_UNITS', 'Trajectory', 'read_npz'],
                         'defined': ['RESULT_KIND_KEY', 'STATE_NAMES', 'STATE_UNITS', 'Trajectory', 'read_npz']},
 'omnictrl.tuning': {'all': ['LoopReport', 'SampledMargins', 'analyse_loop', 'body_step_response', 'design_pi', 'linearize',
                             'robot_nlsys', 'sampled_plant'],
                     'defined': ['DEFAULT_DT', 'INTERNAL_MODE_TOL', 'LOW_PHASE_CROSSOVER', 'LoopReport', 'MIN_INTEGRAL_RATIO',
                                 'MODE_PURITY_TOL', 'NYQUIST_REAL_TOL', 'OMEGA_GRID_DECADES', 'OMEGA_GRID_POINTS',
                                 'SampledMargins', 'analyse_loop', 'body_step_response', 'design_pi', 'linearize',
                                 'nonlinear_step_response', 'robot_nlsys', 'sampled_plant']},
 'omnictrl.validation': {'all': ['MAX_SAMPLES', 'callable_or_none', 'choice', 'finite', 'flag', 'in_range', 'input_file',
                                 'integer', 'nonnegative', 'output_dir', 'output_file', 'positive', 'real', 'sample_count',
                                 'seed', 'shown', 'text', 'vector'],
                         'defined': ['E', 'MAX_SAMPLES', 'callable_or_none', 'choice', 'finite', 'flag', 'in_range', 'input_file',
                                     'integer', 'nonnegative', 'output_dir', 'output_file', 'positive', 'real', 'sample_count',
                                     'seed', 'shown', 'text', 'vector']},
 'omnictrl.velocity_loop': {'all': ['DEFAULT_DT', 'DEFAULT_POSE_GAIN', 'FeedForward', 'PIGains', 'VelocityLoop'],
                            'defined': ['DEFAULT_DT', 'DEFAULT_POSE_GAIN', 'FeedForward', 'PIGains', 'VelocityLoop']}}
SAME_OBJECT_47B0DA2 = \
[['omnictrl.animation:animate', 'omnictrl.plotting:animate'], ['omnictrl.cases:PaperCase', 'omnictrl:PaperCase'],
 ['omnictrl.cases:paper_case', 'omnictrl:paper_case'], ['omnictrl.closedloop:ClosedLoopResult', 'omnictrl:ClosedLoopResult'],
 ['omnictrl.closedloop:Disturbances', 'omnictrl:Disturbances'], ['omnictrl.closedloop:closed_loop', 'omnictrl:closed_loop'],
 ['omnictrl.control:ControlStep', 'omnictrl.mpc.base:ControlStep', 'omnictrl.mpc:ControlStep', 'omnictrl:ControlStep'],
 ['omnictrl.control:Controller', 'omnictrl.mpc.base:Controller', 'omnictrl.mpc:Controller'],
 ['omnictrl.control:ReferenceWindow', 'omnictrl.mpc.base:ReferenceWindow', 'omnictrl.mpc.nmpc:ReferenceWindow',
  'omnictrl.mpc:ReferenceWindow'],
 ['omnictrl.control:TrackingController', 'omnictrl.mpc.base:TrackingController', 'omnictrl.mpc:TrackingController'],
 ['omnictrl.control:check_measurement', 'omnictrl.mpc.base:check_measurement', 'omnictrl.mpc.nmpc:check_measurement',
  'omnictrl.mpc:check_measurement'],
 ['omnictrl.errors:ConfigError', 'omnictrl:ConfigError'], ['omnictrl.errors:OmniCtrlError', 'omnictrl:OmniCtrlError'],
 ['omnictrl.errors:SolverFailed', 'omnictrl:SolverFailed'], ['omnictrl.estimation.base:Estimate', 'omnictrl.estimation:Estimate'],
 ['omnictrl.estimation.base:EstimationRecord', 'omnictrl.estimation:EstimationRecord'],
 ['omnictrl.estimation.base:Estimator', 'omnictrl.estimation:Estimator'],
 ['omnictrl.estimation.ekf:EKF', 'omnictrl.estimation:EKF', 'omnictrl:EKF'],
 ['omnictrl.estimation.mhe:MHE', 'omnictrl.estimation:MHE', 'omnictrl:MHE'],
 ['omnictrl.estimation.odometry:Odometry', 'omnictrl.estimation:Odometry', 'omnictrl:Odometry'],
 ['omnictrl.export:CController', 'omnictrl:CController'], ['omnictrl.export:export_c', 'omnictrl:export_c'],
 ['omnictrl.export:load_c', 'omnictrl:load_c'], ['omnictrl.geometry:footprint_radius', 'omnictrl.plotting:footprint_radius'],
 ['omnictrl.identification.excitation:Excitation', 'omnictrl.identification:Excitation', 'omnictrl:Excitation'],
 ['omnictrl.identification.excitation:excitation', 'omnictrl.identification:excitation', 'omnictrl:excitation'],
 ['omnictrl.identification.identify:Identification', 'omnictrl.identification:Identification', 'omnictrl:Identification'],
 ['omnictrl.identification.identify:IdentificationInterrupted', 'omnictrl.identification:IdentificationInterrupted'],
 ['omnictrl.identification.identify:identify', 'omnictrl.identification:identify', 'omnictrl:identify'],
 ['omnictrl.identification.log:Log', 'omnictrl.identification:Log', 'omnictrl:Log'],
 ['omnictrl.identification.log:record', 'omnictrl.identification:record'], ['omnictrl.integrators:Method', 'omnictrl:Method'],
 ['omnictrl.inverse:FeasibilityReport', 'omnictrl:FeasibilityReport'], ['omnictrl.inverse:ReplayResult', 'omnictrl:ReplayResult'],
 ['omnictrl.inverse:check_feasibility', 'omnictrl:check_feasibility'],
 ['omnictrl.inverse:feedforward_torques', 'omnictrl:feedforward_torques'],
 ['omnictrl.inverse:force_analysis', 'omnictrl:force_analysis'], ['omnictrl.inverse:inverse_torques', 'omnictrl:inverse_torques'],
 ['omnictrl.inverse:replay_feedforward', 'omnictrl:replay_feedforward'], ['omnictrl.limits:LimitCheck', 'omnictrl:LimitCheck'],
 ['omnictrl.limits:LimitReport', 'omnictrl:LimitReport'], ['omnictrl.limits:limit_report', 'omnictrl:limit_report'],
 ['omnictrl.model:OmniRobot', 'omnictrl:OmniRobot'], ['omnictrl.mpc.base:Backend', 'omnictrl.mpc:Backend'],
 ['omnictrl.mpc.base:MPCOptions', 'omnictrl.mpc:MPCOptions', 'omnictrl:MPCOptions'],
 ['omnictrl.mpc.base:MPCWeights', 'omnictrl.mpc:MPCWeights', 'omnictrl:MPCWeights'],
 ['omnictrl.mpc.nmpc:NMPC', 'omnictrl.mpc:NMPC', 'omnictrl:NMPC'], ['omnictrl.params:Limits', 'omnictrl:Limits'],
 ['omnictrl.params:RobotParams', 'omnictrl:RobotParams'], ['omnictrl.params:Wheel', 'omnictrl:Wheel'],
 ['omnictrl.params:symmetric_layout', 'omnictrl:symmetric_layout'],
 ['omnictrl.planning.problem:Objective', 'omnictrl.planning:Objective', 'omnictrl:Objective'],
 ['omnictrl.planning.problem:Obstacle', 'omnictrl.planning:Obstacle', 'omnictrl:Obstacle'],
 ['omnictrl.planning.problem:PlanProblem', 'omnictrl.planning:PlanProblem', 'omnictrl:PlanProblem'],
 ['omnictrl.planning.problem:Waypoint', 'omnictrl.planning:Waypoint', 'omnictrl:Waypoint'],
 ['omnictrl.planning.solve:PlanResult', 'omnictrl.planning:PlanResult', 'omnictrl:PlanResult'],
 ['omnictrl.planning.solve:PlanStatus', 'omnictrl.planning:PlanStatus', 'omnictrl:PlanStatus'],
 ['omnictrl.planning.solve:Planner', 'omnictrl.planning:Planner', 'omnictrl:Planner'],
 ['omnictrl.planning.solve:Solver', 'omnictrl.planning:Solver'],
 ['omnictrl.planning.solve:SolverOptions', 'omnictrl.planning:SolverOptions', 'omnictrl:SolverOptions'],
 ['omnictrl.planning.solve:Verification', 'omnictrl.planning.verify:Verification', 'omnictrl.planning:Verification',
  'omnictrl:Verification'],
 ['omnictrl.planning.solve:VerifyOptions', 'omnictrl.planning.verify:VerifyOptions', 'omnictrl.planning:VerifyOptions',
  'omnictrl:VerifyOptions'],
 ['omnictrl.planning.solve:plan', 'omnictrl.planning:plan', 'omnictrl:plan'],
 ['omnictrl.planning.transcription:DirectCollocation', 'omnictrl.planning:DirectCollocation'],
 ['omnictrl.planning.transcription:MultipleShooting', 'omnictrl.planning:MultipleShooting'],
 ['omnictrl.planning.transcription:Transcription', 'omnictrl.planning:Transcription'],
 ['omnictrl.planning.verify:verify_plan', 'omnictrl.planning:verify_plan', 'omnictrl:verify_plan'],
 ['omnictrl.plants.base:Plant', 'omnictrl.plants:Plant', 'omnictrl:Plant'],
 ['omnictrl.plants.base:SteppedPlant', 'omnictrl.plants:SteppedPlant'],
 ['omnictrl.plants.base:as_plant', 'omnictrl.plants:as_plant'],
 ['omnictrl.plants.family:ActuatorEffects', 'omnictrl.plants:ActuatorEffects'],
 ['omnictrl.plants.family:FamilyMember', 'omnictrl.plants:FamilyMember'],
 ['omnictrl.plants.family:FamilyRanges', 'omnictrl.plants:FamilyRanges'],
 ['omnictrl.plants.family:PlantFamily', 'omnictrl.plants:PlantFamily'],
 ['omnictrl.plants.mujoco:MujocoPlant', 'omnictrl.plants:MujocoPlant'],
 ['omnictrl.plants.rigid:RigidPlant', 'omnictrl.plants:RigidPlant', 'omnictrl:RigidPlant'],
 ['omnictrl.realtime.io:IO', 'omnictrl.realtime:IO'], ['omnictrl.realtime.io:LocalIO', 'omnictrl.realtime:LocalIO'],
 ['omnictrl.realtime.io:PlantInfo', 'omnictrl.realtime:PlantInfo'],
 ['omnictrl.realtime.io:PlantMeasurement', 'omnictrl.realtime:PlantMeasurement'],
 ['omnictrl.realtime.io:UDPIO', 'omnictrl.realtime:UDPIO'], ['omnictrl.realtime.io:check_host', 'omnictrl.realtime:check_host'],
 ['omnictrl.realtime.io:format_url', 'omnictrl.realtime:format_url'],
 ['omnictrl.realtime.io:parse_url', 'omnictrl.realtime:parse_url'],
 ['omnictrl.realtime.loop:RealtimeResult', 'omnictrl.realtime:RealtimeResult'],
 ['omnictrl.realtime.loop:RealtimeStats', 'omnictrl.realtime:RealtimeStats'],
 ['omnictrl.realtime.loop:check_plant', 'omnictrl.realtime:check_plant'],
 ['omnictrl.realtime.loop:plot_run', 'omnictrl.realtime:plot_run'],
 ['omnictrl.realtime.loop:plot_timing', 'omnictrl.realtime:plot_timing'], ['omnictrl.realtime.loop:run', 'omnictrl.realtime:run'],
 ['omnictrl.realtime.packet:PacketError', 'omnictrl.realtime:PacketError'],
 ['omnictrl.realtime.packet:Receiver', 'omnictrl.realtime:Receiver'],
 ['omnictrl.realtime.server:PlantServer', 'omnictrl.realtime:PlantServer'],
 ['omnictrl.realtime.server:ServerStats', 'omnictrl.realtime:ServerStats'], ['omnictrl.references:Circle', 'omnictrl:Circle'],
 ['omnictrl.references:ConstantAcceleration', 'omnictrl:ConstantAcceleration'], ['omnictrl.references:Hold', 'omnictrl:Hold'],
 ['omnictrl.references:Lemniscate', 'omnictrl:Lemniscate'], ['omnictrl.references:Line', 'omnictrl:Line'],
 ['omnictrl.references:PointToPoint', 'omnictrl:PointToPoint'], ['omnictrl.references:RefSample', 'omnictrl:RefSample'],
 ['omnictrl.references:Reference', 'omnictrl:Reference'], ['omnictrl.references:Spline', 'omnictrl:Spline'],
 ['omnictrl.references:TimingLaw', 'omnictrl:TimingLaw'],
 ['omnictrl.references:TrajectoryReference', 'omnictrl:TrajectoryReference'], ['omnictrl.sensors:Encoders', 'omnictrl:Encoders'],
 ['omnictrl.sensors:Gyro', 'omnictrl:Gyro'], ['omnictrl.sensors:Measurement', 'omnictrl:Measurement'],
 ['omnictrl.sensors:PoseFix', 'omnictrl:PoseFix'], ['omnictrl.sensors:SensorSuite', 'omnictrl:SensorSuite'],
 ['omnictrl.simulate:simulate', 'omnictrl:simulate'], ['omnictrl.trajectory:Trajectory', 'omnictrl:Trajectory'],
 ['omnictrl.velocity_loop:FeedForward', 'omnictrl:FeedForward'], ['omnictrl.velocity_loop:PIGains', 'omnictrl:PIGains'],
 ['omnictrl.velocity_loop:VelocityLoop', 'omnictrl:VelocityLoop']]
CONSTANTS_47B0DA2 = \
{'omnictrl._display:MESSAGE_CHARS': '160',
 'omnictrl.animation:DEFAULT_FPS': '12.5',
 'omnictrl.animation:FORMATS': "('.gif', '.mp4')",
 'omnictrl.animation:MAX_FRAMES': '5000',
 'omnictrl.cases:PAPER_LIMITS_NOTE': '"as the paper publishes it: the paper applies constant torques for the whole case with no '
                                     "wheel-speed limit, so this excess is the paper's open-loop result reproduced, not a fault "
                                     'of the run; a drive held to the limit saturates instead, and the planner, the NMPC and the '
                                     'velocity loop keep within it"',
 'omnictrl.cli:DEFAULT_SENSORS': "'encoders,gyro,pose@10Hz+50ms'",
 'omnictrl.cli:ENCODER_MODELS': "('rigid', 'contact')",
 'omnictrl.cli:ESTIMATORS': "('truth', 'ekf', 'mhe', 'odometry')",
 'omnictrl.cli:EXCITE_LOG_NOISE': "{'wheel_angles': 0.0001, 'wheel_speeds': 0.01, 'gyro': 0.001, 'pose': 0.001}",
 'omnictrl.cli:REFERENCE_KINDS': "('lemniscate', 'circle', 'line', 'point', 'spline', 'hold', 'case1', 'case2', 'case3')",
 'omnictrl.closedloop:DEFAULT_PLANT_SUBSTEPS': '10',
 'omnictrl.codegen:DEFAULT_FLAGS': "('-O1',)",
 'omnictrl.codegen:DEFAULT_MAX_BYTES': '1073741824',
 'omnictrl.estimation.odometry:EXTRAPOLATION_VARIANCE': '3.25',
 'omnictrl.estimation:CONTACT_ENCODERS': "mappingproxy({'EKF': mappingproxy({'estimate_wheel_scale': 'per-wheel', "
                                         "'estimate_slip_compliance': 'common', 'wheel_rate_noise': 'adaptive'}), 'MHE': "
                                         "mappingproxy({'estimate_wheel_scale': 'per-wheel', 'estimate_slip_compliance': "
                                         "'common', 'wheel_rate_noise': 'adaptive', 'slip_threshold': 4.0})})",
 'omnictrl.export._rti:QP_MAX_ITER': '200',
 'omnictrl.export._rti:QP_TOL': '1e-10',
 'omnictrl.export:EXPORT_FLAGS': "('-O2', '-std=c99', '-fPIC')",
 'omnictrl.export:MANIFEST_VERSION': '2',
 'omnictrl.fileio:MAX_CARRIED': '1000',
 'omnictrl.fileio:NONFINITE_KEY': "'non-finite values written as null'",
 'omnictrl.fileio:TEMP_MARKER': "'.omnictrl-temporary'",
 'omnictrl.geometry:FOOTPRINT_FACTOR': '1.2',
 'omnictrl.geometry:RANK_RTOL': '1e-09',
 'omnictrl.identification._model:COULOMB_EPS': '0.05',
 'omnictrl.identification._model:EXPAND_STEPS': '1000',
 'omnictrl.identification._model:PARAMS': "('m', 'Iz', 'J', 'friction', 'coulomb', 'yaw_damping')",
 'omnictrl.identification._model:UNITS': "{'m': 'kg', 'Iz': 'kg m^2', 'J': 'kg m^2', 'friction': 'N m s/rad', 'coulomb': 'N m', "
                                         "'yaw_damping': 'N m s/rad'}",
 'omnictrl.identification.excitation:DESIGN_STEP': '0.05',
 'omnictrl.identification.excitation:KINDS': "('multisine', 'prbs', 'optimal')",
 'omnictrl.identification.identify:CHANNEL_UNITS': "{'wheel_angles': 'rad', 'wheel_speeds': 'rad/s', 'gyro': 'rad/s', 'pose': "
                                                   "'m, m, rad'}",
 'omnictrl.identification.identify:ESTIMABLE': "('m', 'Iz', 'J', 'friction', 'yaw_damping')",
 'omnictrl.identification.identify:HUBER_START_ITER': '25',
 'omnictrl.identification.identify:HUBER_START_TOL': '0.001',
 'omnictrl.identification.identify:MAX_PERIOD': '0.5',
 'omnictrl.identification.identify:NOISE_ITER': '4',
 'omnictrl.identification.identify:NOISE_RTOL': '0.05',
 'omnictrl.identification.identify:PLAUSIBLE': '100.0',
 'omnictrl.identification.identify:Z95': '1.959963984540054',
 'omnictrl.identification.log:CHANNELS': "('wheel_angles', 'wheel_speeds', 'gyro', 'pose')",
 'omnictrl.identification.log:DEFAULT_STD': "{'wheel_angles': 0.00089, 'wheel_speeds': 0.01, 'gyro': 0.001, 'pose': 0.001}",
 'omnictrl.identification.log:GAP_FACTOR': '2.5',
 'omnictrl.identification.log:HEADER_SHOWN': '24',
 'omnictrl.identification.log:PERIOD_RTOL': '0.1',
 'omnictrl.identification.log:RATE_FACTOR': '3.0',
 'omnictrl.identification.log:UNITS': "{'s': 1.0, 'ms': 0.001, 'us': 1e-06, 'rad': 1.0, 'deg': 0.017453292519943295, 'rev': "
                                      "6.283185307179586, 'N m': 1.0, 'Nm': 1.0, 'mN m': 0.001, 'mNm': 0.001, 'rad/s': 1.0, "
                                      "'deg/s': 0.017453292519943295, 'rpm': 0.10471975511965977, 'rev/s': 6.283185307179586, "
                                      "'m': 1.0, 'mm': 0.001, 'cm': 0.01, '1': 1.0}",
 'omnictrl.identification:CHANNELS': "('wheel_angles', 'wheel_speeds', 'gyro', 'pose')",
 'omnictrl.identification:ESTIMABLE': "('m', 'Iz', 'J', 'friction', 'yaw_damping')",
 'omnictrl.limits:RTOL': '1e-09',
 'omnictrl.model:CACHE_SIZE': '64',
 'omnictrl.mpc.nlp:FATROP_MU_INIT': '0.01',
 'omnictrl.mpc.nlp:VIOLATIONS_NAMED': '3',
 'omnictrl.ocp:QRQP_MAX_ITER': '200',
 'omnictrl.ocp:SOLVERS': "('ipopt', 'fatrop', 'sqpmethod')",
 'omnictrl.ocp:VIOLATION_TOL': '1e-06',
 'omnictrl.params:COULOMB_EPS': '0.05',
 'omnictrl.planning.problem:DEFAULT_COPPER_LOSS': '7.971938775510203',
 'omnictrl.planning.problem:MAX_INTERVALS': '2000',
 'omnictrl.planning.solve:CLEARANCE_BUFFER': '0.002',
 'omnictrl.planning.solve:DURATION_CAUSE_FACTOR': '2.0',
 'omnictrl.planning.solve:GUESS_DIRECTIONS': '37',
 'omnictrl.planning.solve:GUESS_FORCE_DIVISOR': '3.0',
 'omnictrl.planning.solve:GUESS_MIN_DISTANCE': '0.001',
 'omnictrl.planning.solve:GUESS_SPEED_FACTOR': '1.9',
 'omnictrl.planning.solve:INTERVAL_SPEED_SLACK': '0.5',
 'omnictrl.planning.solve:PATH_CACHE_SIZE': '32',
 'omnictrl.planning.solve:PRECHECK_REL_TOL': '1e-09',
 'omnictrl.planning.solve:SOLVED_VIOLATION_TOL': '1e-05',
 'omnictrl.planning.solve:T_ESTIMATE_FACTOR': '1.25',
 'omnictrl.planning.solve:T_PRESSED_FRACTION': '0.99',
 'omnictrl.planning.solve:VIOLATION_REPORT_TOL': '1e-06',
 'omnictrl.planning:DEFAULT_COPPER_LOSS': '7.971938775510203',
 'omnictrl.plants.mujoco:INSTALL_HINT': '"pip install \'omnictrl[mujoco]\'"',
 'omnictrl.plants.rigid:MAX_CACHED_STEPS': '16',
 'omnictrl.plotting:POSE_FONT': '7',
 'omnictrl.plotting:SMALL': '8',
 'omnictrl.plotting:TITLE_CHARS': '110',
 'omnictrl.realtime._tape:BINS_PER_DECADE': '200',
 'omnictrl.realtime.cli_verbs:MAX_RATE': '10000.0',
 'omnictrl.realtime.cli_verbs:PARTIAL_CSV': "'closed_loop.partial.csv'",
 'omnictrl.realtime.io:DEFAULT_LOG_SIZE': '30000',
 'omnictrl.realtime.io:DEFAULT_PORT': '5600',
 'omnictrl.realtime.io:MAX_DRAIN': '1000',
 'omnictrl.realtime.loop:OUTCOMES': "('completed', 'watchdog', 'interrupted')",
 'omnictrl.realtime.packet:BYE': '4',
 'omnictrl.realtime.packet:COMMAND': '3',
 'omnictrl.realtime.packet:DROP_REASONS': "('unexpected_peer', 'bad_size', 'bad_magic', 'bad_version', 'bad_length', 'bad_crc', "
                                          "'bad_kind', 'bad_payload', 'duplicate', 'out_of_order', 'stale', 'bad_sequence', "
                                          "'future', 'bad_time', 'bad_state', 'bad_hello')",
 'omnictrl.realtime.packet:FUTURE_TOLERANCE': '0.001',
 'omnictrl.realtime.packet:HELLO': '1',
 'omnictrl.realtime.packet:KIND_NAMES': "{1: 'hello', 2: 'measurement', 3: 'command', 4: 'bye', 5: 'refuse'}",
 'omnictrl.realtime.packet:MAGIC': "b'OCRT'",
 'omnictrl.realtime.packet:MAX_FIRST_SEQ': '281474976710656',
 'omnictrl.realtime.packet:MAX_PACKET': '2048',
 'omnictrl.realtime.packet:MAX_SEQ_JUMP': '1000',
 'omnictrl.realtime.packet:MAX_SEQ_RATE': '50000.0',
 'omnictrl.realtime.packet:MAX_WHEELS': '16',
 'omnictrl.realtime.packet:MEASUREMENT': '2',
 'omnictrl.realtime.packet:REFUSE': '5',
 'omnictrl.realtime.packet:SENSOR_CODES': "{'encoders': 1, 'gyro': 2, 'pose': 3}",
 'omnictrl.realtime.packet:SENSOR_KINDS': "{1: 'encoders', 2: 'gyro', 3: 'pose'}",
 'omnictrl.realtime.packet:VERSION': '1',
 'omnictrl.realtime.server:MAX_DRAIN': '1000',
 'omnictrl.realtime.server:MAX_START_POSITION': '10000.0',
 'omnictrl.realtime.server:MAX_START_WHEEL_SPEED': '10000.0',
 'omnictrl.realtime.server:START_SPEED_FACTOR': '1.5',
 'omnictrl.realtime:DROP_REASONS': "('unexpected_peer', 'bad_size', 'bad_magic', 'bad_version', 'bad_length', 'bad_crc', "
                                   "'bad_kind', 'bad_payload', 'duplicate', 'out_of_order', 'stale', 'bad_sequence', 'future', "
                                   "'bad_time', 'bad_state', 'bad_hello')",
 'omnictrl.references:MIN_KNOT_SPACING': '1e-06',
 'omnictrl.robustness:CONTROLLERS': "('rti', 'rti-of', 'vloop')",
 'omnictrl.robustness:DIVERGED': '0.05',
 'omnictrl.robustness:PIPELINES': "('truth', 'ekf', 'mhe', 'odometry')",
 'omnictrl.robustness:REFERENCES': "{'lem20': ('Lemniscate, amplitude 1 m, period 20 s', 20.0), 'lem8': ('Lemniscate, amplitude "
                                   "1 m, period 8 s', 20.0), 'p2p': ('2 m point-to-point in 4 s', 6.0)}",
 'omnictrl.robustness:SETTLE': '4.0',
 'omnictrl.sweep:COLUMNS': "['id', 'bandwidth', 'phase_margin', 'mass', 'Iz', 'friction', 'kp', 'ki', 'min_phase_margin_deg', "
                           "'min_gain_margin', 'Ms', 'rmse_position_m', 'max_position_error_m', 'rmse_heading_rad', "
                           "'peak_torque_Nm', 'saturated_fraction', 'task_fingerprint', 'point_fingerprint', 'status']",
 'omnictrl.sweep:FORMAT': '2',
 'omnictrl.traction:GRAVITY': '9.81',
 'omnictrl.trajectory:RESULT_KIND_KEY': "'omnictrl_result'",
 'omnictrl.trajectory:STATE_NAMES': "('X', 'Y', 'phi', 'Xdot', 'Ydot', 'phidot')",
 'omnictrl.trajectory:STATE_UNITS': "('m', 'm', 'rad', 'm/s', 'm/s', 'rad/s')",
 'omnictrl.tuning:DEFAULT_DT': '0.005',
 'omnictrl.tuning:INTERNAL_MODE_TOL': '1e-09',
 'omnictrl.tuning:LOW_PHASE_CROSSOVER': '0.001',
 'omnictrl.tuning:MIN_INTEGRAL_RATIO': '0.01',
 'omnictrl.tuning:MODE_PURITY_TOL': '1e-06',
 'omnictrl.tuning:NYQUIST_REAL_TOL': '1e-09',
 'omnictrl.tuning:OMEGA_GRID_DECADES': '(-2.0, 4.0)',
 'omnictrl.tuning:OMEGA_GRID_POINTS': '2000',
 'omnictrl.validation:MAX_SAMPLES': '10000000',
 'omnictrl.velocity_loop:DEFAULT_DT': '0.005',
 'omnictrl.velocity_loop:DEFAULT_POSE_GAIN': '2.0',
 'omnictrl:__version__': "'0.1.0'"}
KINDS_47B0DA2 = \
{'Logger': ['omnictrl.animation:log', 'omnictrl.cli:log', 'omnictrl.closedloop:log', 'omnictrl.codegen:log',
            'omnictrl.codegen:progress', 'omnictrl.estimation.ekf:log', 'omnictrl.estimation.mhe:log', 'omnictrl.mpc.nmpc:log',
            'omnictrl.planning.solve:log', 'omnictrl.realtime._tape:log', 'omnictrl.realtime.loop:log', 'omnictrl.simulate:log',
            'omnictrl.sweep:log'],
 'TypeVar': ['omnictrl.validation:E'],
 'UnionType': ['omnictrl.simulate:TorqueInput'],
 'bytes': ['omnictrl.realtime.packet:MAGIC'],
 'class': ['omnictrl.cases:PaperCase', 'omnictrl.closedloop:ClosedLoopResult', 'omnictrl.closedloop:Disturbances',
           'omnictrl.codegen:CacheEntry', 'omnictrl.codegen:CacheError', 'omnictrl.control:ControlStep',
           'omnictrl.control:Controller', 'omnictrl.control:DisturbanceAware', 'omnictrl.control:ReferenceWindow',
           'omnictrl.control:TrackingController', 'omnictrl.errors:ConfigError', 'omnictrl.errors:OmniCtrlError',
           'omnictrl.errors:SolverFailed', 'omnictrl.estimation.base:Estimate', 'omnictrl.estimation.base:EstimationRecord',
           'omnictrl.estimation.base:Estimator', 'omnictrl.estimation.ekf:EKF', 'omnictrl.estimation.ekf:RateNoiseEstimate',
           'omnictrl.estimation.mhe:ArrivalUpdate', 'omnictrl.estimation.mhe:MHE', 'omnictrl.estimation.mhe:MHESolver',
           'omnictrl.estimation.odometry:Odometry', 'omnictrl.estimation:EKF', 'omnictrl.estimation:Estimate',
           'omnictrl.estimation:EstimationRecord', 'omnictrl.estimation:Estimator', 'omnictrl.estimation:MHE',
           'omnictrl.estimation:Odometry', 'omnictrl.export._rti:Sources', 'omnictrl.export:CController',
           'omnictrl.export:ExportResult', 'omnictrl.identification.excitation:Excitation',
           'omnictrl.identification.identify:Identification', 'omnictrl.identification.identify:IdentificationInterrupted',
           'omnictrl.identification.log:Log', 'omnictrl.identification:Excitation', 'omnictrl.identification:Identification',
           'omnictrl.identification:IdentificationInterrupted', 'omnictrl.identification:Log', 'omnictrl.integrators:Method',
           'omnictrl.inverse:FeasibilityReport', 'omnictrl.inverse:ReplayResult', 'omnictrl.limits:LimitCheck',
           'omnictrl.limits:LimitReport', 'omnictrl.model:OmniRobot', 'omnictrl.mpc.base:Backend',
           'omnictrl.mpc.base:BackendSolution', 'omnictrl.mpc.base:ControlStep', 'omnictrl.mpc.base:Controller',
           'omnictrl.mpc.base:MPCBackend', 'omnictrl.mpc.base:MPCOptions', 'omnictrl.mpc.base:MPCWeights',
           'omnictrl.mpc.base:ReferenceWindow', 'omnictrl.mpc.base:StateValidity', 'omnictrl.mpc.base:TrackingController',
           'omnictrl.mpc.nlp:NLPSolver', 'omnictrl.mpc.nmpc:NMPC', 'omnictrl.mpc.nmpc:ReferenceWindow',
           'omnictrl.mpc.rti:RTISolver', 'omnictrl.mpc:Backend', 'omnictrl.mpc:ControlStep', 'omnictrl.mpc:Controller',
           'omnictrl.mpc:MPCOptions', 'omnictrl.mpc:MPCWeights', 'omnictrl.mpc:NMPC', 'omnictrl.mpc:ReferenceWindow',
           'omnictrl.mpc:TrackingController', 'omnictrl.ocp:Deadline', 'omnictrl.ocp:StagewiseNLP', 'omnictrl.params:Limits',
           'omnictrl.params:RobotParams', 'omnictrl.params:Wheel', 'omnictrl.planning.freespace:FreeSpacePath',
           'omnictrl.planning.freespace:MotionBounds', 'omnictrl.planning.problem:Objective',
           'omnictrl.planning.problem:Obstacle', 'omnictrl.planning.problem:PlanProblem', 'omnictrl.planning.problem:Waypoint',
           'omnictrl.planning.solve:PlanResult', 'omnictrl.planning.solve:PlanStatus', 'omnictrl.planning.solve:Planner',
           'omnictrl.planning.solve:Solver', 'omnictrl.planning.solve:SolverOptions', 'omnictrl.planning.solve:Verification',
           'omnictrl.planning.solve:VerifyOptions', 'omnictrl.planning.transcription:DirectCollocation',
           'omnictrl.planning.transcription:MultipleShooting', 'omnictrl.planning.transcription:Stage',
           'omnictrl.planning.transcription:Transcription', 'omnictrl.planning.verify:Verification',
           'omnictrl.planning.verify:VerifyOptions', 'omnictrl.planning:DirectCollocation', 'omnictrl.planning:MultipleShooting',
           'omnictrl.planning:Objective', 'omnictrl.planning:Obstacle', 'omnictrl.planning:PlanProblem',
           'omnictrl.planning:PlanResult', 'omnictrl.planning:PlanStatus', 'omnictrl.planning:Planner',
           'omnictrl.planning:Solver', 'omnictrl.planning:SolverOptions', 'omnictrl.planning:Transcription',
           'omnictrl.planning:Verification', 'omnictrl.planning:VerifyOptions', 'omnictrl.planning:Waypoint',
           'omnictrl.plants.base:Plant', 'omnictrl.plants.base:SteppedPlant', 'omnictrl.plants.family:ActuatorEffects',
           'omnictrl.plants.family:FamilyMember', 'omnictrl.plants.family:FamilyRanges', 'omnictrl.plants.family:PlantFamily',
           'omnictrl.plants.mujoco:MujocoGeometry', 'omnictrl.plants.mujoco:MujocoPlant', 'omnictrl.plants.mujoco:RollerShape',
           'omnictrl.plants.rigid:RigidPlant', 'omnictrl.plants:ActuatorEffects', 'omnictrl.plants:FamilyMember',
           'omnictrl.plants:FamilyRanges', 'omnictrl.plants:MujocoPlant', 'omnictrl.plants:Plant', 'omnictrl.plants:PlantFamily',
           'omnictrl.plants:RigidPlant', 'omnictrl.plants:SteppedPlant', 'omnictrl.realtime._tape:CsvRecord',
           'omnictrl.realtime._tape:PlantFold', 'omnictrl.realtime._tape:Quantiles', 'omnictrl.realtime._tape:ReferenceChunks',
           'omnictrl.realtime.io:IO', 'omnictrl.realtime.io:LocalIO', 'omnictrl.realtime.io:PlantInfo',
           'omnictrl.realtime.io:PlantMeasurement', 'omnictrl.realtime.io:UDPIO', 'omnictrl.realtime.loop:RealtimeResult',
           'omnictrl.realtime.loop:RealtimeStats', 'omnictrl.realtime.packet:Packet', 'omnictrl.realtime.packet:PacketError',
           'omnictrl.realtime.packet:Receiver', 'omnictrl.realtime.packet:SensorBlock', 'omnictrl.realtime.server:PlantServer',
           'omnictrl.realtime.server:ServerStats', 'omnictrl.realtime:IO', 'omnictrl.realtime:LocalIO',
           'omnictrl.realtime:PacketError', 'omnictrl.realtime:PlantInfo', 'omnictrl.realtime:PlantMeasurement',
           'omnictrl.realtime:PlantServer', 'omnictrl.realtime:RealtimeResult', 'omnictrl.realtime:RealtimeStats',
           'omnictrl.realtime:Receiver', 'omnictrl.realtime:ServerStats', 'omnictrl.realtime:UDPIO', 'omnictrl.references:Circle',
           'omnictrl.references:ConstantAcceleration', 'omnictrl.references:Hold', 'omnictrl.references:Lemniscate',
           'omnictrl.references:Line', 'omnictrl.references:PointToPoint', 'omnictrl.references:RefSample',
           'omnictrl.references:Reference', 'omnictrl.references:Spline', 'omnictrl.references:TimingLaw',
           'omnictrl.references:TrajectoryReference', 'omnictrl.robustness:FamilyRun', 'omnictrl.sensors:Encoders',
           'omnictrl.sensors:Gyro', 'omnictrl.sensors:Measurement', 'omnictrl.sensors:PoseFix', 'omnictrl.sensors:SensorSuite',
           'omnictrl.sweep:SweepInterrupted', 'omnictrl.sweep:SweepMismatch', 'omnictrl.sweep:SweepPoint',
           'omnictrl.sweep:SweepTask', 'omnictrl.trajectory:Trajectory', 'omnictrl.tuning:LoopReport',
           'omnictrl.tuning:SampledMargins', 'omnictrl.velocity_loop:FeedForward', 'omnictrl.velocity_loop:PIGains',
           'omnictrl.velocity_loop:VelocityLoop', 'omnictrl:CController', 'omnictrl:Circle', 'omnictrl:ClosedLoopResult',
           'omnictrl:ConfigError', 'omnictrl:ConstantAcceleration', 'omnictrl:ControlStep', 'omnictrl:Disturbances',
           'omnictrl:EKF', 'omnictrl:Encoders', 'omnictrl:Excitation', 'omnictrl:FeasibilityReport', 'omnictrl:FeedForward',
           'omnictrl:Gyro', 'omnictrl:Hold', 'omnictrl:Identification', 'omnictrl:Lemniscate', 'omnictrl:LimitCheck',
           'omnictrl:LimitReport', 'omnictrl:Limits', 'omnictrl:Line', 'omnictrl:Log', 'omnictrl:MHE', 'omnictrl:MPCOptions',
           'omnictrl:MPCWeights', 'omnictrl:Measurement', 'omnictrl:Method', 'omnictrl:NMPC', 'omnictrl:Objective',
           'omnictrl:Obstacle', 'omnictrl:Odometry', 'omnictrl:OmniCtrlError', 'omnictrl:OmniRobot', 'omnictrl:PIGains',
           'omnictrl:PaperCase', 'omnictrl:PlanProblem', 'omnictrl:PlanResult', 'omnictrl:PlanStatus', 'omnictrl:Planner',
           'omnictrl:Plant', 'omnictrl:PointToPoint', 'omnictrl:PoseFix', 'omnictrl:RefSample', 'omnictrl:Reference',
           'omnictrl:ReplayResult', 'omnictrl:RigidPlant', 'omnictrl:RobotParams', 'omnictrl:SensorSuite',
           'omnictrl:SolverFailed', 'omnictrl:SolverOptions', 'omnictrl:Spline', 'omnictrl:TimingLaw', 'omnictrl:Trajectory',
           'omnictrl:TrajectoryReference', 'omnictrl:VelocityLoop', 'omnictrl:Verification', 'omnictrl:VerifyOptions',
           'omnictrl:Waypoint', 'omnictrl:Wheel'],
 'dict': ['omnictrl.cli:EXCITE_LOG_NOISE', 'omnictrl.identification._model:UNITS',
          'omnictrl.identification.identify:CHANNEL_UNITS', 'omnictrl.identification.log:DEFAULT_STD',
          'omnictrl.identification.log:UNITS', 'omnictrl.realtime.packet:KIND_NAMES', 'omnictrl.realtime.packet:SENSOR_CODES',
          'omnictrl.realtime.packet:SENSOR_KINDS', 'omnictrl.robustness:REFERENCES'],
 'float': ['omnictrl.animation:DEFAULT_FPS', 'omnictrl.estimation.odometry:EXTRAPOLATION_VARIANCE', 'omnictrl.export._rti:QP_TOL',
           'omnictrl.geometry:FOOTPRINT_FACTOR', 'omnictrl.geometry:RANK_RTOL', 'omnictrl.identification._model:COULOMB_EPS',
           'omnictrl.identification.excitation:DESIGN_STEP', 'omnictrl.identification.identify:HUBER_START_TOL',
           'omnictrl.identification.identify:MAX_PERIOD', 'omnictrl.identification.identify:NOISE_RTOL',
           'omnictrl.identification.identify:PLAUSIBLE', 'omnictrl.identification.identify:Z95',
           'omnictrl.identification.log:GAP_FACTOR', 'omnictrl.identification.log:PERIOD_RTOL',
           'omnictrl.identification.log:RATE_FACTOR', 'omnictrl.limits:RTOL', 'omnictrl.mpc.nlp:FATROP_MU_INIT',
           'omnictrl.ocp:VIOLATION_TOL', 'omnictrl.params:COULOMB_EPS', 'omnictrl.planning.problem:DEFAULT_COPPER_LOSS',
           'omnictrl.planning.solve:CLEARANCE_BUFFER', 'omnictrl.planning.solve:DURATION_CAUSE_FACTOR',
           'omnictrl.planning.solve:GUESS_FORCE_DIVISOR', 'omnictrl.planning.solve:GUESS_MIN_DISTANCE',
           'omnictrl.planning.solve:GUESS_SPEED_FACTOR', 'omnictrl.planning.solve:INTERVAL_SPEED_SLACK',
           'omnictrl.planning.solve:PRECHECK_REL_TOL', 'omnictrl.planning.solve:SOLVED_VIOLATION_TOL',
           'omnictrl.planning.solve:T_ESTIMATE_FACTOR', 'omnictrl.planning.solve:T_PRESSED_FRACTION',
           'omnictrl.planning.solve:VIOLATION_REPORT_TOL', 'omnictrl.planning:DEFAULT_COPPER_LOSS',
           'omnictrl.realtime.cli_verbs:MAX_RATE', 'omnictrl.realtime.packet:FUTURE_TOLERANCE',
           'omnictrl.realtime.packet:MAX_SEQ_RATE', 'omnictrl.realtime.server:MAX_START_POSITION',
           'omnictrl.realtime.server:MAX_START_WHEEL_SPEED', 'omnictrl.realtime.server:START_SPEED_FACTOR',
           'omnictrl.references:MIN_KNOT_SPACING', 'omnictrl.robustness:DIVERGED', 'omnictrl.robustness:SETTLE',
           'omnictrl.traction:GRAVITY', 'omnictrl.tuning:DEFAULT_DT', 'omnictrl.tuning:INTERNAL_MODE_TOL',
           'omnictrl.tuning:LOW_PHASE_CROSSOVER', 'omnictrl.tuning:MIN_INTEGRAL_RATIO', 'omnictrl.tuning:MODE_PURITY_TOL',
           'omnictrl.tuning:NYQUIST_REAL_TOL', 'omnictrl.velocity_loop:DEFAULT_DT', 'omnictrl.velocity_loop:DEFAULT_POSE_GAIN'],
 'function': ['omnictrl._display:block', 'omnictrl._display:clip', 'omnictrl._display:fixed', 'omnictrl._display:limits_line',
              'omnictrl._display:num', 'omnictrl._display:nums', 'omnictrl._display:title', 'omnictrl.animation:animate',
              'omnictrl.animation:frame_count', 'omnictrl.animation:load_result', 'omnictrl.animation:output_format',
              'omnictrl.cases:case_invariants', 'omnictrl.cases:paper_case', 'omnictrl.cases:write_case_report',
              'omnictrl.cli:build_parser', 'omnictrl.cli:cmd_animate', 'omnictrl.cli:cmd_cache', 'omnictrl.cli:cmd_cases',
              'omnictrl.cli:cmd_compare', 'omnictrl.cli:cmd_demo', 'omnictrl.cli:cmd_excite', 'omnictrl.cli:cmd_identify',
              'omnictrl.cli:cmd_inverse', 'omnictrl.cli:cmd_montecarlo', 'omnictrl.cli:cmd_mpc', 'omnictrl.cli:cmd_params',
              'omnictrl.cli:cmd_plan', 'omnictrl.cli:cmd_sweep', 'omnictrl.cli:cmd_tune', 'omnictrl.cli:main',
              'omnictrl.closedloop:closed_loop', 'omnictrl.codegen:JIT_OPTIONS', 'omnictrl.codegen:build_nlpsol',
              'omnictrl.codegen:cache_dir', 'omnictrl.codegen:cache_entries', 'omnictrl.codegen:clear_cache',
              'omnictrl.codegen:compile_function', 'omnictrl.codegen:default_cache_dir', 'omnictrl.codegen:prune_cache',
              'omnictrl.codegen:stray_items', 'omnictrl.compare:compare_controllers', 'omnictrl.compare:write_comparison',
              'omnictrl.control:check_measurement', 'omnictrl.estimation.ekf:check_measurements',
              'omnictrl.estimation.ekf:wrap_angle', 'omnictrl.export._rti:build', 'omnictrl.export._velocity:build',
              'omnictrl.export.cli_verb:add_export_command', 'omnictrl.export.cli_verb:cmd_export', 'omnictrl.export:export_c',
              'omnictrl.export:load_c', 'omnictrl.fileio:atomic_path', 'omnictrl.fileio:column', 'omnictrl.fileio:dumps',
              'omnictrl.fileio:holds_working_folder', 'omnictrl.fileio:nonfinite_paths', 'omnictrl.fileio:pid_alive',
              'omnictrl.fileio:replaced_dir', 'omnictrl.fileio:savefig', 'omnictrl.fileio:savez', 'omnictrl.fileio:strict',
              'omnictrl.fileio:write_bytes', 'omnictrl.fileio:write_csv', 'omnictrl.fileio:write_json',
              'omnictrl.fileio:write_text', 'omnictrl.fileio:write_with', 'omnictrl.geometry:footprint_radius',
              'omnictrl.geometry:matrix_rank', 'omnictrl.geometry:wheel_column', 'omnictrl.geometry:wheel_matrix',
              'omnictrl.identification._model:geometry', 'omnictrl.identification._model:n_params',
              'omnictrl.identification._model:output_function', 'omnictrl.identification._model:param_vector',
              'omnictrl.identification._model:segment_function', 'omnictrl.identification._model:state_size',
              'omnictrl.identification._model:step_function', 'omnictrl.identification._model:twist_rates',
              'omnictrl.identification.excitation:excitation', 'omnictrl.identification.excitation:information',
              'omnictrl.identification.identify:identify', 'omnictrl.identification.log:record',
              'omnictrl.identification.plots:plot_excitation', 'omnictrl.identification.plots:plot_residuals',
              'omnictrl.identification.plots:save', 'omnictrl.identification:excitation', 'omnictrl.identification:identify',
              'omnictrl.identification:record', 'omnictrl.integrators:build_discrete', 'omnictrl.integrators:rk4',
              'omnictrl.integrators:rk4_states', 'omnictrl.inverse:check_feasibility', 'omnictrl.inverse:feedforward_torques',
              'omnictrl.inverse:force_analysis', 'omnictrl.inverse:inverse_torques', 'omnictrl.inverse:replay_feedforward',
              'omnictrl.limits:check_limit', 'omnictrl.limits:limit_report', 'omnictrl.limits:violation_intervals',
              'omnictrl.model:body_twist_rates', 'omnictrl.model:mass_matrix', 'omnictrl.model:wheel_friction',
              'omnictrl.mpc.base:check_measurement', 'omnictrl.mpc.nmpc:check_measurement', 'omnictrl.mpc:check_measurement',
              'omnictrl.ocp:describe_violations', 'omnictrl.ocp:solver_options', 'omnictrl.params:symmetric_layout',
              'omnictrl.planning.freespace:free_space_path', 'omnictrl.planning.solve:plan',
              'omnictrl.planning.transcription:collocation_coefficients', 'omnictrl.planning.verify:verify_plan',
              'omnictrl.planning:plan', 'omnictrl.planning:verify_plan', 'omnictrl.plants.base:as_plant',
              'omnictrl.plants.base:uses_advance', 'omnictrl.plants.mujoco:build_mjcf', 'omnictrl.plants.mujoco:plant_params',
              'omnictrl.plants.mujoco:rim_envelope', 'omnictrl.plants:as_plant', 'omnictrl.plotting:animate',
              'omnictrl.plotting:annotate_limit_check', 'omnictrl.plotting:draw_limit', 'omnictrl.plotting:draw_robot',
              'omnictrl.plotting:draw_wheel_signals', 'omnictrl.plotting:footprint_radius', 'omnictrl.plotting:plot_case',
              'omnictrl.plotting:plot_closed_loop', 'omnictrl.plotting:plot_comparison', 'omnictrl.plotting:plot_estimation',
              'omnictrl.plotting:plot_family_spread', 'omnictrl.plotting:plot_feasibility', 'omnictrl.plotting:plot_loop_bode',
              'omnictrl.plotting:plot_monte_carlo', 'omnictrl.plotting:plot_path', 'omnictrl.plotting:plot_plan',
              'omnictrl.plotting:plot_replay', 'omnictrl.plotting:plot_states', 'omnictrl.plotting:plot_step_comparison',
              'omnictrl.plotting:plot_sweep', 'omnictrl.plotting:plot_wheel_signals', 'omnictrl.plotting:plot_wheels',
              'omnictrl.plotting:plot_xy', 'omnictrl.plotting:plot_xy_time', 'omnictrl.plotting:run_conditions',
              'omnictrl.realtime._tape:new_records', 'omnictrl.realtime.cli_verbs:add_run_command',
              'omnictrl.realtime.cli_verbs:add_serve_plant_command', 'omnictrl.realtime.cli_verbs:cmd_run',
              'omnictrl.realtime.cli_verbs:cmd_serve_plant', 'omnictrl.realtime.cli_verbs:parse_delay',
              'omnictrl.realtime.io:check_host', 'omnictrl.realtime.io:format_url', 'omnictrl.realtime.io:parse_url',
              'omnictrl.realtime.io:send_bounded', 'omnictrl.realtime.loop:check_plant', 'omnictrl.realtime.loop:plot_run',
              'omnictrl.realtime.loop:plot_timing', 'omnictrl.realtime.loop:run', 'omnictrl.realtime.packet:decode',
              'omnictrl.realtime.packet:encode', 'omnictrl.realtime.packet:encode_command',
              'omnictrl.realtime.packet:encode_hello', 'omnictrl.realtime.packet:encode_measurement',
              'omnictrl.realtime.packet:encode_plant_hello', 'omnictrl.realtime.packet:encode_refuse',
              'omnictrl.realtime.packet:parse_command', 'omnictrl.realtime.packet:parse_hello',
              'omnictrl.realtime.packet:parse_measurement', 'omnictrl.realtime.packet:parse_plant_hello',
              'omnictrl.realtime.packet:parse_refuse', 'omnictrl.realtime:check_host', 'omnictrl.realtime:check_plant',
              'omnictrl.realtime:format_url', 'omnictrl.realtime:parse_url', 'omnictrl.realtime:plot_run',
              'omnictrl.realtime:plot_timing', 'omnictrl.realtime:run', 'omnictrl.references:quintic_progress',
              'omnictrl.references:trapezoid_progress', 'omnictrl.robustness:default_sensors', 'omnictrl.robustness:family_run',
              'omnictrl.robustness:make_controller', 'omnictrl.robustness:make_estimator', 'omnictrl.robustness:make_reference',
              'omnictrl.sensors:describe', 'omnictrl.sensors:parse_sensors', 'omnictrl.simulate:check_state',
              'omnictrl.simulate:simulate', 'omnictrl.sweep:count_saved', 'omnictrl.sweep:evaluate_point',
              'omnictrl.sweep:grid_points', 'omnictrl.sweep:kill_pool', 'omnictrl.sweep:monte_carlo_points',
              'omnictrl.sweep:point_fingerprint', 'omnictrl.sweep:read_table', 'omnictrl.sweep:run_sweep',
              'omnictrl.sweep:task_description', 'omnictrl.sweep:task_fingerprint', 'omnictrl.sweep:worker_init',
              'omnictrl.traction:effective_limits', 'omnictrl.traction:traction_matrix',
              'omnictrl.traction:traction_torque_limit', 'omnictrl.traction:wheel_loads', 'omnictrl.trajectory:read_npz',
              'omnictrl.tuning:analyse_loop', 'omnictrl.tuning:body_step_response', 'omnictrl.tuning:design_pi',
              'omnictrl.tuning:linearize', 'omnictrl.tuning:nonlinear_step_response', 'omnictrl.tuning:robot_nlsys',
              'omnictrl.tuning:sampled_plant', 'omnictrl.validation:callable_or_none', 'omnictrl.validation:choice',
              'omnictrl.validation:finite', 'omnictrl.validation:flag', 'omnictrl.validation:in_range',
              'omnictrl.validation:input_file', 'omnictrl.validation:integer', 'omnictrl.validation:nonnegative',
              'omnictrl.validation:output_dir', 'omnictrl.validation:output_file', 'omnictrl.validation:positive',
              'omnictrl.validation:real', 'omnictrl.validation:sample_count', 'omnictrl.validation:seed',
              'omnictrl.validation:shown', 'omnictrl.validation:text', 'omnictrl.validation:vector', 'omnictrl:check_feasibility',
              'omnictrl:closed_loop', 'omnictrl:excitation', 'omnictrl:export_c', 'omnictrl:feedforward_torques',
              'omnictrl:force_analysis', 'omnictrl:identify', 'omnictrl:inverse_torques', 'omnictrl:limit_report',
              'omnictrl:load_c', 'omnictrl:paper_case', 'omnictrl:plan', 'omnictrl:replay_feedforward', 'omnictrl:simulate',
              'omnictrl:symmetric_layout', 'omnictrl:verify_plan'],
 'int': ['omnictrl._display:MESSAGE_CHARS', 'omnictrl.animation:MAX_FRAMES', 'omnictrl.closedloop:DEFAULT_PLANT_SUBSTEPS',
         'omnictrl.codegen:DEFAULT_MAX_BYTES', 'omnictrl.export._rti:QP_MAX_ITER', 'omnictrl.export:MANIFEST_VERSION',
         'omnictrl.fileio:MAX_CARRIED', 'omnictrl.identification._model:EXPAND_STEPS',
         'omnictrl.identification.identify:HUBER_START_ITER', 'omnictrl.identification.identify:NOISE_ITER',
         'omnictrl.identification.log:HEADER_SHOWN', 'omnictrl.model:CACHE_SIZE', 'omnictrl.mpc.nlp:VIOLATIONS_NAMED',
         'omnictrl.ocp:QRQP_MAX_ITER', 'omnictrl.planning.problem:MAX_INTERVALS', 'omnictrl.planning.solve:GUESS_DIRECTIONS',
         'omnictrl.planning.solve:PATH_CACHE_SIZE', 'omnictrl.plants.rigid:MAX_CACHED_STEPS', 'omnictrl.plotting:POSE_FONT',
         'omnictrl.plotting:SMALL', 'omnictrl.plotting:TITLE_CHARS', 'omnictrl.realtime._tape:BINS_PER_DECADE',
         'omnictrl.realtime.io:DEFAULT_LOG_SIZE', 'omnictrl.realtime.io:DEFAULT_PORT', 'omnictrl.realtime.io:MAX_DRAIN',
         'omnictrl.realtime.packet:BYE', 'omnictrl.realtime.packet:COMMAND', 'omnictrl.realtime.packet:HELLO',
         'omnictrl.realtime.packet:MAX_FIRST_SEQ', 'omnictrl.realtime.packet:MAX_PACKET', 'omnictrl.realtime.packet:MAX_SEQ_JUMP',
         'omnictrl.realtime.packet:MAX_WHEELS', 'omnictrl.realtime.packet:MEASUREMENT', 'omnictrl.realtime.packet:REFUSE',
         'omnictrl.realtime.packet:VERSION', 'omnictrl.realtime.server:MAX_DRAIN', 'omnictrl.sweep:FORMAT',
         'omnictrl.tuning:OMEGA_GRID_POINTS', 'omnictrl.validation:MAX_SAMPLES'],
 'list': ['omnictrl.sweep:COLUMNS'],
 'mappingproxy': ['omnictrl.estimation:CONTACT_ENCODERS'],
 'str': ['omnictrl.cases:PAPER_LIMITS_NOTE', 'omnictrl.cli:DEFAULT_SENSORS', 'omnictrl.fileio:NONFINITE_KEY',
         'omnictrl.fileio:TEMP_MARKER', 'omnictrl.plants.mujoco:INSTALL_HINT', 'omnictrl.realtime.cli_verbs:PARTIAL_CSV',
         'omnictrl.trajectory:RESULT_KIND_KEY', 'omnictrl:__version__'],
 'tuple': ['omnictrl.animation:FORMATS', 'omnictrl.cli:ENCODER_MODELS', 'omnictrl.cli:ESTIMATORS', 'omnictrl.cli:REFERENCE_KINDS',
           'omnictrl.codegen:DEFAULT_FLAGS', 'omnictrl.export:EXPORT_FLAGS', 'omnictrl.identification._model:PARAMS',
           'omnictrl.identification.excitation:KINDS', 'omnictrl.identification.identify:ESTIMABLE',
           'omnictrl.identification.log:CHANNELS', 'omnictrl.identification:CHANNELS', 'omnictrl.identification:ESTIMABLE',
           'omnictrl.ocp:SOLVERS', 'omnictrl.params:PAPER_LAYOUT', 'omnictrl.realtime.loop:OUTCOMES',
           'omnictrl.realtime.packet:DROP_REASONS', 'omnictrl.realtime:DROP_REASONS', 'omnictrl.robustness:CONTROLLERS',
           'omnictrl.robustness:PIPELINES', 'omnictrl.trajectory:STATE_NAMES', 'omnictrl.trajectory:STATE_UNITS',
           'omnictrl.tuning:OMEGA_GRID_DECADES']}
SIGNATURES_47B0DA2 = \
{'omnictrl._display:block': ['pk:head', 'pk:lines'],
 'omnictrl._display:clip': ['pk:text', 'pk:most=160'],
 'omnictrl._display:fixed': ['pk:value', "pk:unit=''", 'pk:decimals=4'],
 'omnictrl._display:limits_line': ['pk:report'],
 'omnictrl._display:num': ['pk:value', "pk:unit=''", 'pk:digits=4'],
 'omnictrl._display:nums': ['pk:values', "pk:unit=''", 'pk:digits=4', 'pk:most=6'],
 'omnictrl._display:title': ['pk:kind', 'pk:name'],
 'omnictrl.animation:animate': ['pk:result', 'pk:path', 'kw:params=None', 'kw:fps=12.5', 'kw:speed=1.0'],
 'omnictrl.animation:frame_count': ['pk:duration', 'kw:fps=12.5', 'kw:speed=1.0'],
 'omnictrl.animation:load_result': ['pk:path', "kw:name='path'"],
 'omnictrl.animation:output_format': ['pk:path', "kw:name='path'"],
 'omnictrl.cases:PaperCase': ['pk:k', 'pk:title', 'pk:expected', 'pk:x0', 'pk:tau', 'pk:T', 'pk:F_w'],
 'omnictrl.cases:case_invariants': ['pk:case', 'pk:traj'],
 'omnictrl.cases:paper_case': ['pk:k', 'pk:robot=None', 'kw:phi0=0.7853981633974483', 'kw:T=10.0'],
 'omnictrl.cases:write_case_report': ['pk:robot', 'pk:out_dir', 'kw:phi0=0.7853981633974483', 'kw:dt=0.001'],
 'omnictrl.cli:build_parser': [],
 'omnictrl.cli:cmd_animate': ['pk:args'],
 'omnictrl.cli:cmd_cache': ['pk:args'],
 'omnictrl.cli:cmd_cases': ['pk:args'],
 'omnictrl.cli:cmd_compare': ['pk:args'],
 'omnictrl.cli:cmd_demo': ['pk:args'],
 'omnictrl.cli:cmd_excite': ['pk:args'],
 'omnictrl.cli:cmd_identify': ['pk:args'],
 'omnictrl.cli:cmd_inverse': ['pk:args'],
 'omnictrl.cli:cmd_montecarlo': ['pk:args'],
 'omnictrl.cli:cmd_mpc': ['pk:args'],
 'omnictrl.cli:cmd_params': ['pk:args'],
 'omnictrl.cli:cmd_plan': ['pk:args'],
 'omnictrl.cli:cmd_sweep': ['pk:args'],
 'omnictrl.cli:cmd_tune': ['pk:args'],
 'omnictrl.cli:main': ['pk:argv=None'],
 'omnictrl.closedloop:ClosedLoopResult': ['pk:trajectory', 'pk:reference', 'pk:measured', 'pk:commanded', 'pk:status',
                                          'pk:solve_times', 'pk:fine', 'pk:limits_tau', 'pk:limits_omega', "pk:name=''",
                                          'pk:messages=<factory>', 'pk:estimation=None'],
 'omnictrl.closedloop:Disturbances': ['pk:noise_std=0.0', 'pk:seed=0', 'pk:input_delay=False', 'pk:saturate=True'],
 'omnictrl.closedloop:closed_loop': ['pk:plant', 'pk:controller', 'pk:reference', 'pk:T', 'kw:x0=None', 'kw:dt_plant=None',
                                     'kw:disturbances=None', 'kw:sensors=None', 'kw:estimator=None', 'kw:x0_estimate=None',
                                     "kw:observe='estimate'", 'kw:progress=None', "kw:name=''"],
 'omnictrl.codegen:CacheEntry': ['pk:path', 'pk:name', 'pk:kind', 'pk:size', 'pk:built', 'pk:last_used', 'pk:build_seconds',
                                 'pk:casadi', 'pk:compiler', 'pk:flags', 'pk:valid', 'pk:problem'],
 'omnictrl.codegen:JIT_OPTIONS': ["pk:flags=('-O1',)"],
 'omnictrl.codegen:build_nlpsol': ['pk:name', 'pk:solver', 'pk:nlp', 'pk:opts', 'kw:compiled', 'kw:cache_dir=None',
                                   'kw:what=None'],
 'omnictrl.codegen:cache_dir': ['pk:path=None', 'kw:create=True'],
 'omnictrl.codegen:cache_entries': ['pk:path=None'],
 'omnictrl.codegen:clear_cache': ['pk:path=None'],
 'omnictrl.codegen:compile_function': ['pk:fn', 'kw:cache_dir=None', "kw:flags=('-O1',)"],
 'omnictrl.codegen:default_cache_dir': [],
 'omnictrl.codegen:prune_cache': ['pk:max_bytes=1073741824', 'pk:path=None'],
 'omnictrl.codegen:stray_items': ['pk:path=None'],
 'omnictrl.compare:compare_controllers': ['pk:model', 'pk:plant', 'pk:reference', 'pk:T', 'kw:gains', 'kw:x0=None',
                                          'kw:disturbances=None', 'kw:velocity_dt=0.005', 'kw:mpc_dt=0.05', 'kw:horizon=20',
                                          'kw:estimation=None'],
 'omnictrl.compare:write_comparison': ['pk:results', 'pk:params', 'pk:out_dir', "kw:title=''"],
 'omnictrl.control:ControlStep': ['pk:u', "pk:status='ok'", 'pk:solve_time=0.0', 'pk:x_pred=None', 'pk:u_pred=None',
                                  'pk:iterations=0', "pk:message=''"],
 'omnictrl.control:Controller': ['var:args', 'varkw:kwargs'],
 'omnictrl.control:DisturbanceAware': ['var:args', 'varkw:kwargs'],
 'omnictrl.control:ReferenceWindow': ['pk:robot', 'pk:reference', 'pk:dt', 'pk:N', 'pk:T=None'],
 'omnictrl.control:TrackingController': [],
 'omnictrl.control:check_measurement': ['pk:x', 'pk:nx=6'],
 'omnictrl.estimation.base:Estimate': ['pk:t', 'pk:x', 'pk:P', 'pk:d=None', 'pk:gyro_bias=None', 'pk:nis=<factory>',
                                       'pk:rejected=<factory>', 'pk:events=<factory>'],
 'omnictrl.estimation.base:EstimationRecord': ['pk:estimator', 'pk:t', 'pk:x', 'pk:P', 'pk:truth', 'pk:d=None',
                                               'pk:nis_t=<factory>', 'pk:nis_value=<factory>', 'pk:nis_kind=<factory>',
                                               'pk:nis_dof=<factory>', 'pk:rejected=<factory>', "pk:sensors=''",
                                               'pk:events=<factory>'],
 'omnictrl.estimation.base:Estimator': ['var:args', 'varkw:kwargs'],
 'omnictrl.estimation.ekf:EKF': ['pk:robot', 'pk:sensors', 'pk:dt', 'kw:process_noise=0.02', 'kw:estimate_disturbance=True',
                                 'kw:disturbance_noise=0.05', 'kw:disturbance_std=0.1', 'kw:estimate_gyro_bias=True',
                                 'kw:gate=0.999', "kw:gate_kinds=('pose',)", 'kw:max_rejections=5', 'kw:P0=None', 'kw:substeps=1',
                                 'kw:assume_no_latency=False', 'kw:compiled=False', 'kw:slip_threshold=4.0',
                                 'kw:plausible_speed=None', 'kw:estimate_wheel_scale=False', 'kw:wheel_scale_std=0.03',
                                 'kw:wheel_scale_noise=0.001', 'kw:estimate_slip_compliance=False', 'kw:slip_compliance_std=1.0',
                                 'kw:slip_compliance_noise=0.01', 'kw:wheel_rate_noise=0.0'],
 'omnictrl.estimation.ekf:RateNoiseEstimate': ['pk:memory=1.0', 'pk:cap=0.1'],
 'omnictrl.estimation.ekf:check_measurements': ['pk:measurements', 'pk:suite', 'pk:n', 'pk:t_now', 'pk:dt'],
 'omnictrl.estimation.ekf:wrap_angle': ['pk:a'],
 'omnictrl.estimation.mhe:ArrivalUpdate': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                           'kw:start=1', 'kw:boundary=None'],
 'omnictrl.estimation.mhe:MHE': ['pk:robot', 'pk:sensors', 'pk:dt', 'pk:horizon=20', "kw:solver=<MHESolver.SQP_RTI: 'sqp-rti'>",
                                 'kw:estimate_disturbance=True', 'kw:estimate_gyro_bias=True', 'kw:process_noise=0.02',
                                 'kw:disturbance_noise=0.05', 'kw:disturbance_std=0.1', 'kw:estimate_wheel_scale=False',
                                 'kw:estimate_slip_compliance=False', 'kw:wheel_rate_noise=0.0', 'kw:slip_threshold=None',
                                 'kw:P0=None', 'kw:max_speed=10.0', 'kw:max_yaw_rate=50.0', 'kw:max_disturbance=5.0',
                                 'kw:max_iter=50', 'kw:max_solve_time=0.1', 'kw:tol=1e-06', 'kw:gate=0.999',
                                 "kw:gate_kinds=('pose',)", 'kw:max_rejections=5',
                                 "kw:arrival=<ArrivalUpdate.FILTERED: 'filtered'>", 'kw:assume_no_latency=False',
                                 'kw:compiled=False'],
 'omnictrl.estimation.mhe:MHESolver': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                       'kw:start=1', 'kw:boundary=None'],
 'omnictrl.estimation.odometry:Odometry': ['pk:robot', 'pk:sensors', 'pk:dt', 'kw:use_gyro=True'],
 'omnictrl.export._rti:Sources': ['pk:functions', 'pk:defines', 'pk:tables', 'pk:summary'],
 'omnictrl.export._rti:build': ['pk:ctrl'],
 'omnictrl.export._velocity:build': ['pk:ctrl'],
 'omnictrl.export.cli_verb:add_export_command': ['pk:sub'],
 'omnictrl.export.cli_verb:cmd_export': ['pk:args'],
 'omnictrl.export:CController': ['pk:manifest', 'pk:library', 'kw:reference=None'],
 'omnictrl.export:ExportResult': ['pk:out_dir', 'pk:kind', 'pk:files', 'pk:library', 'pk:harness', 'pk:build_time'],
 'omnictrl.export:export_c': ['pk:controller', 'pk:out_dir', "kw:precision='double'", 'kw:build=True', 'kw:T=20.0'],
 'omnictrl.export:load_c': ['pk:path', 'kw:reference=None', 'kw:library=None'],
 'omnictrl.fileio:atomic_path': ['pk:path', 'pk:suffix=None'],
 'omnictrl.fileio:column': ['pk:name', 'pk:unit=None'],
 'omnictrl.fileio:dumps': ['pk:obj', 'pk:indent=2'],
 'omnictrl.fileio:holds_working_folder': ['pk:path'],
 'omnictrl.fileio:nonfinite_paths': ['pk:obj', "pk:prefix=''"],
 'omnictrl.fileio:pid_alive': ['pk:pid'],
 'omnictrl.fileio:replaced_dir': ['pk:path', 'kw:owned', "kw:last='robot.toml'"],
 'omnictrl.fileio:savefig': ['pk:fig', 'pk:path', 'varkw:kwargs'],
 'omnictrl.fileio:savez': ['pk:path', 'varkw:arrays'],
 'omnictrl.fileio:strict': ['pk:obj'],
 'omnictrl.fileio:write_bytes': ['pk:path', 'pk:data'],
 'omnictrl.fileio:write_csv': ['pk:path', 'pk:header', 'pk:rows', 'kw:float_format=None', "kw:lineterminator='\\n'"],
 'omnictrl.fileio:write_json': ['pk:path', 'pk:obj'],
 'omnictrl.fileio:write_text': ['pk:path', 'pk:text'],
 'omnictrl.fileio:write_with': ['pk:path', 'pk:writer'],
 'omnictrl.geometry:footprint_radius': ['pk:params'],
 'omnictrl.geometry:matrix_rank': ['pk:A'],
 'omnictrl.geometry:wheel_column': ['pk:position', 'pk:distance', 'pk:drive'],
 'omnictrl.geometry:wheel_matrix': ['pk:wheels'],
 'omnictrl.identification._model:geometry': ['pk:params'],
 'omnictrl.identification._model:n_params': ['pk:params', 'pk:estimate=()'],
 'omnictrl.identification._model:output_function': ['pk:params', 'pk:pose', 'pk:channels'],
 'omnictrl.identification._model:param_vector': ['pk:params', 'pk:npar=None'],
 'omnictrl.identification._model:segment_function': ['pk:params', 'pk:pose', 'pk:channels', 'pk:L', 'pk:substeps', 'pk:eps=0.05',
                                                     'pk:npar=5'],
 'omnictrl.identification._model:state_size': ['pk:n', 'pk:pose'],
 'omnictrl.identification._model:step_function': ['pk:params', 'pk:pose', 'pk:substeps', 'pk:eps=0.05', 'pk:npar=5'],
 'omnictrl.identification._model:twist_rates': ['pk:params', 'pk:nu', 'pk:tau', 'pk:P', 'pk:eps=0.05'],
 'omnictrl.identification.excitation:Excitation': ['pk:t', 'pk:tau', 'pk:dt', 'pk:kind', 'pk:status', 'pk:message', 'pk:x',
                                                   'pk:omega', 'pk:check', 'pk:logdet', 'pk:estimate', 'pk:area',
                                                   'pk:params=None', 'pk:limits=None'],
 'omnictrl.identification.excitation:excitation': ['pk:robot', 'pk:T', "pk:kind='multisine'", 'kw:limits=None',
                                                   'kw:area=(2.0, 2.0)', 'kw:dt=0.01', 'kw:seed=0',
                                                   "kw:estimate=('m', 'Iz', 'J', 'friction')", 'kw:margin=0.8',
                                                   'kw:band=(0.2, 2.0)', 'kw:clock=0.3', 'kw:interval=0.25', 'kw:max_iter=150',
                                                   'kw:time_limit=60.0'],
 'omnictrl.identification.excitation:information': ['pk:robot', 'pk:tau', 'pk:dt', "pk:estimate=('m', 'Iz', 'J', 'friction')",
                                                    'kw:sigma=0.001'],
 'omnictrl.identification.identify:Identification': ['pk:params', 'pk:estimate', 'pk:values', 'pk:std', 'pk:intervals',
                                                     'pk:covariance', 'pk:correlation', 'pk:identifiable', 'pk:refused',
                                                     'pk:combinations', 'pk:fim', 'pk:eigen', 'pk:fit', 'pk:status',
                                                     'pk:converged', 'pk:message', 'pk:iterations', 'pk:solve_time',
                                                     'pk:residual_std', 'pk:method', 'pk:loss', 'pk:coulomb=None',
                                                     'pk:prior=None', 'pk:predictions=<factory>', 'pk:scales=<factory>',
                                                     'pk:max_relative_std=0.5', 'pk:segment=None', "pk:noise='declared'",
                                                     'pk:noise_std=<factory>', 'pk:noise_declared=<factory>', 'pk:solves=1',
                                                     'pk:at_bound=<factory>', 'pk:interrupted=None', 'pk:gaps=<factory>'],
 'omnictrl.identification.identify:IdentificationInterrupted': ['pk:partial'],
 'omnictrl.identification.identify:identify': ['pk:robot', 'pk:logs', "pk:estimate=('m', 'Iz', 'J', 'friction')",
                                               "kw:method='multiple-shooting'", 'kw:segment=0.5', "kw:loss='l2'", 'kw:huber=3.0',
                                               'kw:coulomb=False', "kw:noise='declared'", 'kw:validate=None', 'kw:max_iter=100',
                                               'kw:time_limit=60.0', 'kw:tol=1e-10', 'kw:max_step=0.005',
                                               'kw:max_relative_std=0.5', 'kw:verbose=False'],
 'omnictrl.identification.log:Log': ['pk:t', 'pk:tau', 'pk:wheel_angles=None', 'kw:counts=None', 'kw:counts_per_rev=None',
                                     'kw:wheel_speeds=None', 'kw:gyro=None', 'kw:pose=None', 'kw:meta=None'],
 'omnictrl.identification.log:record': ['pk:plant', 'pk:torques', 'pk:dt', 'pk:sensors=None', 'kw:x0=None', 'kw:noise=None',
                                        'kw:seed=0', "kw:name='record'"],
 'omnictrl.identification.plots:plot_excitation': ['pk:ex', "kw:title=''"],
 'omnictrl.identification.plots:plot_residuals': ['pk:pred', "kw:title=''"],
 'omnictrl.identification.plots:save': ['pk:fig', 'pk:path'],
 'omnictrl.integrators:Method': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None', 'kw:start=1',
                                 'kw:boundary=None'],
 'omnictrl.integrators:build_discrete': ['pk:ode', 'pk:dt', "pk:method=<Method.RK4: 'rk4'>", 'pk:substeps=1'],
 'omnictrl.integrators:rk4': ['pk:f', 'pk:z', 'pk:h', 'pk:steps=1'],
 'omnictrl.integrators:rk4_states': ['pk:ode', 'pk:x', 'pk:u', 'pk:h', 'pk:substeps=1'],
 'omnictrl.inverse:FeasibilityReport': ['pk:t', 'pk:x', 'pk:qdd', 'pk:tau', 'pk:omega', 'pk:limits', 'pk:peak_torque',
                                        'pk:peak_speed', 'pk:torque_violations', 'pk:speed_violations', "pk:name=''"],
 'omnictrl.inverse:ReplayResult': ['pk:trajectory', 'pk:reference', 'pk:requested', 'pk:saturated', 'pk:limits',
                                   'pk:limits_report'],
 'omnictrl.inverse:check_feasibility': ['pk:robot', 'pk:reference', 'pk:t', 'pk:limits=None'],
 'omnictrl.inverse:feedforward_torques': ['pk:robot', 'pk:reference', 'pk:T', 'pk:dt'],
 'omnictrl.inverse:force_analysis': ['pk:robot', 'pk:phi', 'pk:F_w'],
 'omnictrl.inverse:inverse_torques': ['pk:robot', 'pk:reference', 'pk:t'],
 'omnictrl.inverse:replay_feedforward': ['pk:robot', 'pk:reference', 'pk:T', 'pk:dt=0.001', 'kw:saturate=True', 'kw:limits=None',
                                         "kw:name='feed-forward replay'"],
 'omnictrl.limits:LimitCheck': ['pk:quantity', 'pk:unit', 'pk:limit', 'pk:samples', 'pk:violations', 'pk:worst_ratio', 'pk:peak',
                                'pk:t_worst', 'pk:wheel_worst', 'pk:t_first', 'pk:intervals=<factory>', "pk:kind='limit'",
                                'pk:worst_value=None', 'pk:at_limit=0'],
 'omnictrl.limits:LimitReport': ['pk:checks'],
 'omnictrl.limits:check_limit': ['pk:quantity', 'pk:unit', 'pk:t', 'pk:values', 'pk:limit', "kw:kind='limit'"],
 'omnictrl.limits:limit_report': ['pk:traj', 'pk:limits', 'kw:fine=None', 'kw:requested=None'],
 'omnictrl.limits:violation_intervals': ['pk:t', 'pk:mask'],
 'omnictrl.model:OmniRobot': ['pk:params=None'],
 'omnictrl.model:body_twist_rates': ['pk:params', 'pk:twist', 'pk:tau', 'pk:P=None', 'pk:eps=0.05'],
 'omnictrl.model:mass_matrix': ['pk:p'],
 'omnictrl.model:wheel_friction': ['pk:thetadot', 'pk:b', 'pk:c', 'pk:eps=0.05'],
 'omnictrl.mpc.base:Backend': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None', 'kw:start=1',
                               'kw:boundary=None'],
 'omnictrl.mpc.base:BackendSolution': ['pk:x', 'pk:u', 'pk:ok', 'pk:message', 'pk:iterations'],
 'omnictrl.mpc.base:MPCBackend': ['var:args', 'varkw:kwargs'],
 'omnictrl.mpc.base:MPCOptions': ['pk:substeps=1', 'pk:rti_iterations=1', 'pk:rti_tol=1e-08', 'pk:osqp_eps=0.001',
                                  'pk:osqp_check_termination=5', 'pk:osqp_max_iter=4000', 'pk:osqp_polishing=True',
                                  'pk:rti_riccati=True', 'pk:nlp_tol=1e-08', 'pk:nlp_max_iter=200', 'pk:compiled=True',
                                  'pk:compiled_nlp=False', 'pk:time_budget=None', 'pk:offset_free=0.0',
                                  'pk:fallback_samples=None', 'pk:safe_stop_after=None', 'pk:max_solve_time=1.0',
                                  'pk:valid_position=1000000.0', 'pk:valid_heading=1000000.0', 'pk:valid_speed_factor=10.0',
                                  'pk:valid_wheel_speed=1000.0', 'pk:extra=<factory>'],
 'omnictrl.mpc.base:MPCWeights': ['pk:Q=(400.0, 400.0, 200.0, 4.0, 4.0, 2.0)', 'pk:R=20.0', 'pk:terminal=10.0'],
 'omnictrl.mpc.base:StateValidity': ['pk:robot', 'pk:limits', 'pk:options'],
 'omnictrl.mpc.nlp:NLPSolver': ['pk:robot', 'pk:N', 'pk:dt', 'pk:weights', 'pk:limits', 'pk:options', 'pk:backend'],
 'omnictrl.mpc.nmpc:NMPC': ['pk:robot', 'kw:horizon=20', 'kw:dt=0.05', 'kw:weights=None', 'kw:limits=None',
                            "kw:backend=<Backend.RTI: 'rti'>", 'kw:reference=None', 'kw:options=None'],
 'omnictrl.mpc.rti:RTISolver': ['pk:robot', 'pk:N', 'pk:dt', 'pk:weights', 'pk:limits', 'pk:options'],
 'omnictrl.ocp:Deadline': ['pk:nx', 'pk:ng', 'pk:npar', "pk:name='deadline'"],
 'omnictrl.ocp:StagewiseNLP': ["pk:kind='SX'", 'kw:vector=None'],
 'omnictrl.ocp:describe_violations': ['pk:violations', 'pk:top=3'],
 'omnictrl.ocp:solver_options': ['pk:solver', 'kw:tol', 'kw:max_iter', 'kw:mu_init=None', 'kw:verbose=False',
                                 'kw:time_limit=None', 'kw:equality=None', 'kw:iteration_callback=None', 'kw:compiled=False',
                                 "kw:jit_flags=('-O1',)", 'kw:expand=None', 'kw:extra=None'],
 'omnictrl.params:Limits': ['pk:tau_max=0.6', 'pk:omega_max=25.0', 'pk:traction=inf'],
 'omnictrl.params:RobotParams': ['pk:m=11.0', 'pk:Iz=0.2', 'pk:r=0.04', 'pk:J=0.0032',
                                 'pk:wheels=(Wheel(position=-2.0943951023931953, distance=0.13, drive=-0.5235987755982987), '
                                 'Wheel(position=0.0, distance=0.13, drive=1.5707963267948966), '
                                 'Wheel(position=2.0943951023931953, distance=0.13, drive=3.665191429188092))',
                                 'pk:limits=<factory>', 'pk:friction=0.0', 'pk:coulomb=0.0', 'pk:yaw_damping=0.0',
                                 "pk:name='paper-3w (Robotino-like numbers, assumed)'"],
 'omnictrl.params:Wheel': ['pk:position', 'pk:distance', 'pk:drive'],
 'omnictrl.params:symmetric_layout': ['pk:n', 'pk:distance', 'pk:offset=0.0'],
 'omnictrl.planning.freespace:FreeSpacePath': ['pk:points', 'pk:length', 'pk:blocked', 'pk:barrier=()', 'pk:narrow=False'],
 'omnictrl.planning.freespace:MotionBounds': ['pk:v_max', 'pk:w_max', 'pk:a_max', 'pk:alpha_max'],
 'omnictrl.planning.freespace:free_space_path': ['pk:start', 'pk:goal', 'pk:centres', 'pk:radii', 'kw:guess_factor=1.02',
                                                 'kw:max_cells=320'],
 'omnictrl.planning.problem:Objective': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                         'kw:start=1', 'kw:boundary=None'],
 'omnictrl.planning.problem:Obstacle': ['pk:x', 'pk:y', 'pk:radius'],
 'omnictrl.planning.problem:PlanProblem': ['pk:start', 'pk:goal', "pk:objective=<Objective.EFFORT: 'effort'>", 'pk:T=None',
                                           'pk:N=50', 'pk:T_bounds=(0.05, 120.0)', 'pk:limits=None', 'pk:obstacles=()',
                                           'pk:robot_radius=None', 'pk:margin=0.05', 'pk:waypoints=()', 'pk:fixed_heading=None',
                                           'pk:weights=<factory>', 'pk:copper_loss=7.971938775510203'],
 'omnictrl.planning.problem:Waypoint': ['pk:x', 'pk:y', 'pk:phi=None', 'pk:at=0.5'],
 'omnictrl.planning.solve:PlanResult': ['pk:trajectory', 'pk:status', 'pk:message', 'pk:iterations', 'pk:solve_time',
                                        'pk:build_time', 'pk:cost', 'pk:T', 'pk:violations', 'pk:solver', 'pk:method',
                                        'pk:problem', 'pk:raw=None', 'pk:verification=None', 'pk:refinements=0',
                                        'pk:substeps=None'],
 'omnictrl.planning.solve:PlanStatus': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                        'kw:start=1', 'kw:boundary=None'],
 'omnictrl.planning.solve:Planner': ['pk:robot', 'pk:problem', "kw:method='multiple-shooting'",
                                     "kw:solver=<Solver.IPOPT: 'ipopt'>", 'kw:options=None', 'kw:verify=None'],
 'omnictrl.planning.solve:Solver': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                    'kw:start=1', 'kw:boundary=None'],
 'omnictrl.planning.solve:SolverOptions': ['pk:tol=1e-07', 'pk:max_iter=1000', 'pk:compiled=False', 'pk:verbose=False',
                                           'pk:mu_init=0.01', "pk:jit_flags=('-O1',)", 'pk:extra=<factory>'],
 'omnictrl.planning.solve:plan': ['pk:robot', 'pk:problem', "kw:method='multiple-shooting'", "kw:solver=<Solver.IPOPT: 'ipopt'>",
                                  'kw:options=None', 'kw:guess=None', 'kw:strict=False', 'kw:verify=None'],
 'omnictrl.planning.transcription:DirectCollocation': ['pk:degree=3'],
 'omnictrl.planning.transcription:MultipleShooting': ['pk:substeps=None', 'pk:check_midpoints=True', 'pk:step_max=None'],
 'omnictrl.planning.transcription:Stage': ['pk:ns', 'pk:nv', 'pk:gap', 'pk:eq', 'pk:points', 'pk:integrals', 'pk:n_tau'],
 'omnictrl.planning.transcription:Transcription': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None',
                                                   'kw:type=None', 'kw:start=1', 'kw:boundary=None'],
 'omnictrl.planning.transcription:collocation_coefficients': ['pk:degree', "pk:scheme='legendre'"],
 'omnictrl.planning.verify:Verification': ['pk:passed', 'pk:max_deviation', 'pk:max_heading_deviation', 'pk:deviation_time',
                                           'pk:min_clearance', 'pk:clearance_obstacle', 'pk:clearance_time', 'pk:clearance_point',
                                           'pk:worst_limit_ratio', 'pk:worst_limit', 'pk:worst_limit_time',
                                           'pk:failures=<factory>', 'pk:dt=0.001', 'pk:limit_tol=0.0',
                                           'pk:max_state_deviation=nan', 'pk:replay=None'],
 'omnictrl.planning.verify:VerifyOptions': ['pk:dt=0.001', 'pk:position_tol=0.001', 'pk:heading_tol=0.001', 'pk:limit_tol=0.001',
                                            'pk:clearance_tol=0.0', 'pk:max_refinements=2', 'pk:max_N=400',
                                            'pk:max_substeps=16'],
 'omnictrl.planning.verify:verify_plan': ['pk:robot', 'pk:trajectory', 'pk:problem', 'pk:limits', 'pk:robot_radius',
                                          'pk:options'],
 'omnictrl.plants.base:Plant': ['var:args', 'varkw:kwargs'],
 'omnictrl.plants.base:SteppedPlant': ['var:args', 'varkw:kwargs'],
 'omnictrl.plants.base:as_plant': ['pk:plant', "pk:name='plant'"],
 'omnictrl.plants.base:uses_advance': ['pk:plant'],
 'omnictrl.plants.family:ActuatorEffects': ['pk:plant', 'kw:delay=0.0', 'kw:dead_band=0.0'],
 'omnictrl.plants.family:FamilyMember': ['pk:seed', 'pk:rollers', 'pk:rows', 'pk:roller_shape', 'pk:contact_friction',
                                         'pk:solref', 'pk:solimp_width', 'pk:roller_mass', 'pk:roller_damping', 'pk:payload',
                                         'pk:com_offset', 'pk:radius_error', 'pk:floor_tilt', 'pk:tilt_direction',
                                         'pk:torque_delay', 'pk:dead_band'],
 'omnictrl.plants.family:FamilyRanges': ['pk:rollers=(4, 8)', 'pk:rows=(1, 2)', "pk:roller_shapes=('ellipsoid', 'sphere')",
                                         'pk:max_rim_error=0.0006', 'pk:contact_friction=(0.3, 1.2)',
                                         'pk:solref_time=(0.004, 0.04)', 'pk:solref_damping=(0.5, 2.0)',
                                         'pk:solimp_width=(0.0005, 0.005)', 'pk:roller_mass=(0.002, 0.01)',
                                         'pk:roller_damping=(0.0, 2e-05)', 'pk:payload=(-0.3, 0.3)', 'pk:payload_offset=0.03',
                                         'pk:radius_error=0.02', 'pk:floor_tilt=0.03490658503988659',
                                         'pk:torque_delay=(0.0, 0.01)', 'pk:dead_band=(0.0, 0.05)'],
 'omnictrl.plants.family:PlantFamily': ['pk:nominal=<factory>', 'pk:ranges=<factory>', 'pk:seed=0'],
 'omnictrl.plants.mujoco:MujocoGeometry': ['pk:chassis_mass', 'pk:chassis_com', 'pk:chassis_inertia', 'pk:hub_mass',
                                           'pk:hub_inertia', 'pk:roller_mass', 'pk:roller_inertia', 'pk:armature',
                                           'pk:roller_centre', 'pk:roller_radius', 'pk:roller_half_length', 'pk:rim_error'],
 'omnictrl.plants.mujoco:MujocoPlant': ['pk:params', 'kw:friction=None', 'kw:rollers=6', 'kw:rows=2',
                                        "kw:roller_shape=<RollerShape.ELLIPSOID: 'ellipsoid'>", 'kw:roller_radius=None',
                                        'kw:row_spacing=None', 'kw:wheel_mass=0.2', 'kw:roller_mass=0.005',
                                        'kw:contact_friction=1.0', 'kw:solref=(0.005, 1.0)',
                                        'kw:solimp=(0.9, 0.95, 0.001, 0.5, 2.0)', "kw:cone='elliptic'", 'kw:impratio=10.0',
                                        'kw:timestep=0.001', 'kw:settle=0.3', 'kw:noslip_iterations=0', 'kw:roller_damping=0.0',
                                        'kw:com_offset=(0.0, 0.0)', 'kw:floor_tilt=0.0', 'kw:tilt_direction=0.0'],
 'omnictrl.plants.mujoco:RollerShape': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                        'kw:start=1', 'kw:boundary=None'],
 'omnictrl.plants.mujoco:build_mjcf': ['pk:p', 'pk:geo', 'pk:placements', 'kw:shape', 'kw:contact_friction', 'kw:solref',
                                       'kw:solimp', 'kw:timestep', 'kw:cone', 'kw:impratio', 'kw:friction', 'kw:noslip',
                                       'kw:coulomb=0.0', 'kw:roller_damping=0.0', 'kw:gravity=(0.0, 0.0, -9.81)'],
 'omnictrl.plants.mujoco:plant_params': ['pk:params'],
 'omnictrl.plants.mujoco:rim_envelope': ['pk:shape', 'pk:n', 'pk:d', 'pk:b', 'pk:a', 'pk:samples=2001'],
 'omnictrl.plants.rigid:RigidPlant': ['pk:robot', 'kw:friction=None', 'kw:max_step=0.001'],
 'omnictrl.plotting:annotate_limit_check': ['pk:ax', 'pk:check', 'kw:scale=1.0', 'kw:pad=0.0'],
 'omnictrl.plotting:draw_limit': ['pk:ax', 'pk:limit', 'kw:label=None', "kw:unit=''", "kw:color='r'"],
 'omnictrl.plotting:draw_robot': ['pk:ax', 'pk:params', 'pk:pose', "kw:color='C0'", 'kw:alpha=0.8'],
 'omnictrl.plotting:draw_wheel_signals': ['pk:ax_t', 'pk:ax_w', 'pk:t', 'pk:tau', 'pk:omega', 'pk:limits', 'kw:hold=False',
                                          'kw:torque_violations=()', 'kw:speed_violations=()', 'kw:report=None',
                                          'kw:legend=True'],
 'omnictrl.plotting:plot_case': ['pk:traj', 'pk:params', "kw:title=''"],
 'omnictrl.plotting:plot_closed_loop': ['pk:result', 'pk:params', "kw:title=''", 'kw:scaled=None', "kw:excluded='samples'",
                                        'kw:metrics=None', 'kw:plant_error=None'],
 'omnictrl.plotting:plot_comparison': ['pk:results', "kw:title=''"],
 'omnictrl.plotting:plot_estimation': ['pk:result', "kw:title=''"],
 'omnictrl.plotting:plot_family_spread': ['pk:runs', "kw:title=''"],
 'omnictrl.plotting:plot_feasibility': ['pk:report', 'pk:params'],
 'omnictrl.plotting:plot_loop_bode': ['pk:report', 'kw:omega=None', 'kw:dt=None', 'kw:bandwidth=None', 'kw:phase_margin=None'],
 'omnictrl.plotting:plot_monte_carlo': ['pk:rows', 'kw:task=None'],
 'omnictrl.plotting:plot_path': ['pk:traj', 'pk:params', 'kw:ax=None', 'kw:n_poses=5', 'kw:label=None', "kw:color='C0'"],
 'omnictrl.plotting:plot_plan': ['pk:result', 'pk:params', 'kw:limits=None', 'kw:replay=None'],
 'omnictrl.plotting:plot_replay': ['pk:replay', "kw:title=''"],
 'omnictrl.plotting:plot_states': ['pk:traj', 'kw:axes=None', 'kw:label=None', 'kw:min_span=0.1', 'varkw:style'],
 'omnictrl.plotting:plot_step_comparison': ['pk:t_lin', 'pk:y_lin', 'pk:t_nl', 'pk:y_nl', 'pk:info_lin', 'pk:info_nl',
                                            "kw:title=''", 'kw:limits_report=None', 'kw:rotation=None'],
 'omnictrl.plotting:plot_sweep': ['pk:rows', 'kw:task=None'],
 'omnictrl.plotting:plot_wheel_signals': ['pk:t', 'pk:tau', 'pk:omega', 'pk:limits=None', "kw:title=''", 'kw:hold=False',
                                          'kw:report=None'],
 'omnictrl.plotting:plot_wheels': ['pk:traj', 'pk:limits=None', "kw:title=''", 'kw:report=None'],
 'omnictrl.plotting:plot_xy': ['pk:t', 'pk:x', 'pk:params', 'kw:ax=None', 'kw:n_poses=5', "kw:label='path'", "kw:color='C0'",
                               "kw:style='-'"],
 'omnictrl.plotting:plot_xy_time': ['pk:traj', "kw:title=''"],
 'omnictrl.plotting:run_conditions': ['pk:model', 'pk:plant', 'pk:disturbances=None'],
 'omnictrl.realtime._tape:CsvRecord': ['pk:path', 'pk:n', 'pk:rate'],
 'omnictrl.realtime._tape:PlantFold': ['pk:refs', 'pk:period'],
 'omnictrl.realtime._tape:Quantiles': [],
 'omnictrl.realtime._tape:ReferenceChunks': ['pk:reference', 'pk:period', 'pk:chunk=2048'],
 'omnictrl.realtime._tape:new_records': ['pk:io_log', 'pk:seen_seq'],
 'omnictrl.realtime.cli_verbs:add_run_command': ['pk:sub'],
 'omnictrl.realtime.cli_verbs:add_serve_plant_command': ['pk:sub'],
 'omnictrl.realtime.cli_verbs:cmd_run': ['pk:args'],
 'omnictrl.realtime.cli_verbs:cmd_serve_plant': ['pk:args'],
 'omnictrl.realtime.cli_verbs:parse_delay': ['pk:text'],
 'omnictrl.realtime.io:IO': ['var:args', 'varkw:kwargs'],
 'omnictrl.realtime.io:LocalIO': ['pk:plant', 'kw:x0=None', 'kw:dt_plant=0.001', 'kw:fail_after=None', 'kw:log_size=30000'],
 'omnictrl.realtime.io:PlantInfo': ['pk:n_wheels', 'pk:tau_max', 'pk:rate_hz'],
 'omnictrl.realtime.io:PlantMeasurement': ['pk:seq', 'pk:stamp', 'pk:received', 'pk:t', 'pk:x', 'pk:omega', 'pk:u_applied',
                                           'pk:sensors=()'],
 'omnictrl.realtime.io:UDPIO': ["pk:host='127.0.0.1'", 'pk:port=5600', 'kw:x0=None', 'kw:max_age=0.1', 'kw:allow_remote=False',
                                'kw:hello_interval=0.2', 'kw:keep_log=True'],
 'omnictrl.realtime.io:check_host': ['pk:name', 'pk:host', 'kw:allow_remote=False'],
 'omnictrl.realtime.io:format_url': ['pk:host', 'pk:port'],
 'omnictrl.realtime.io:parse_url': ['pk:url', 'kw:allow_remote=False', "kw:name='--connect'"],
 'omnictrl.realtime.io:send_bounded': ['pk:sock', 'pk:data', 'pk:addr', 'pk:timeout=0.005'],
 'omnictrl.realtime.loop:RealtimeResult': ['pk:trajectory', 'pk:reference', 'pk:measured', 'pk:commanded', 'pk:status',
                                           'pk:solve_times', 'pk:fine', 'pk:limits_tau', 'pk:limits_omega', "pk:name=''",
                                           'pk:messages=<factory>', 'pk:estimation=None', 'pk:realtime=None'],
 'omnictrl.realtime.loop:RealtimeStats': ['pk:rate_hz', 'pk:outcome', 'pk:watchdog_periods', 'pk:stop_time', 'pk:safe_torque',
                                          'pk:jitter', 'pk:compute', 'pk:cycle', 'pk:age', 'pk:fresh', 'pk:late',
                                          'pk:dropped=<factory>', 'pk:received=0', 'pk:missing=0', 'pk:plant_rmse=nan',
                                          'pk:plant_max_error=nan', 'pk:tracked=None', 'pk:last_measurement_time=None',
                                          'pk:whole=None', 'pk:measured_rmse=nan', 'pk:measured_max_error=nan',
                                          'pk:heading_rmse=nan', 'pk:measured_states=0'],
 'omnictrl.realtime.loop:check_plant': ['pk:io', 'pk:first', 'pk:n_wheels', 'pk:tau_max'],
 'omnictrl.realtime.loop:plot_run': ['pk:result', 'pk:params', "kw:title=''"],
 'omnictrl.realtime.loop:plot_timing': ['pk:result', "kw:title=''"],
 'omnictrl.realtime.loop:run': ['pk:controller', 'pk:io', 'pk:rate_hz', 'pk:T', 'kw:reference=None', 'kw:watchdog_periods=3',
                                'kw:startup_timeout=5.0', 'kw:limits=None', 'kw:brake=True', "kw:name=''", 'kw:on_sample=None',
                                'kw:keep=60.0', 'kw:record=None'],
 'omnictrl.realtime.packet:Packet': ['pk:kind', 'pk:seq', 'pk:stamp', 'pk:payload'],
 'omnictrl.realtime.packet:PacketError': ['pk:reason', "pk:detail=''"],
 'omnictrl.realtime.packet:Receiver': ['pk:peer=None', 'pk:kinds=(2,)', 'pk:max_age=0.1', 'pk:shared_clock=True',
                                       'pk:dropped=<factory>', 'pk:accepted=0', 'pk:missing=0', 'pk:last_seq=0',
                                       'pk:_min_delay=inf', 'pk:_last_at=-inf', 'pk:_last_stamp=-inf'],
 'omnictrl.realtime.packet:SensorBlock': ['pk:kind', 'pk:t_taken', 'pk:value'],
 'omnictrl.realtime.packet:decode': ['pk:data'],
 'omnictrl.realtime.packet:encode': ['pk:kind', 'pk:seq', 'pk:stamp', "pk:payload=b''"],
 'omnictrl.realtime.packet:encode_command': ['pk:seq', 'pk:stamp', 'pk:u'],
 'omnictrl.realtime.packet:encode_hello': ['pk:seq', 'pk:stamp', 'pk:x0=None'],
 'omnictrl.realtime.packet:encode_measurement': ['pk:seq', 'pk:stamp', 'pk:t', 'pk:x', 'pk:omega', 'pk:u', 'pk:sensors=()'],
 'omnictrl.realtime.packet:encode_plant_hello': ['pk:seq', 'pk:stamp', 'pk:n_wheels', 'pk:tau_max', 'pk:rate_hz'],
 'omnictrl.realtime.packet:encode_refuse': ['pk:seq', 'pk:stamp', 'pk:reason'],
 'omnictrl.realtime.packet:parse_command': ['pk:p', 'pk:n=None'],
 'omnictrl.realtime.packet:parse_hello': ['pk:p'],
 'omnictrl.realtime.packet:parse_measurement': ['pk:p', 'pk:n=None'],
 'omnictrl.realtime.packet:parse_plant_hello': ['pk:p'],
 'omnictrl.realtime.packet:parse_refuse': ['pk:p'],
 'omnictrl.realtime.server:PlantServer': ['pk:plant', "kw:host='127.0.0.1'", 'kw:port=0', 'kw:rate_hz=500.0', 'kw:loss=0.0',
                                          'kw:delay=0.0', 'kw:seed=0', 'kw:sensors=None', 'kw:command_timeout=0.2',
                                          'kw:client_timeout=2.0', 'kw:max_age=0.1', 'kw:allow_remote=False'],
 'omnictrl.realtime.server:ServerStats': ['pk:sessions=0', 'pk:ticks=0', 'pk:late_ticks=0', 'pk:sent=0', 'pk:send_failed=0',
                                          'pk:lost_out=0', 'pk:lost_in=0', 'pk:commands=0', 'pk:command_timeouts=0',
                                          'pk:refused_hellos=0', 'pk:restarts=0', 'pk:plant_faults=0', 'pk:dropped=<factory>'],
 'omnictrl.references:Circle': ['kw:center=(0.0, 0.0)', 'kw:radius=1.0', 'kw:period=20.0', 'kw:clockwise=False', 'kw:phase=0.0',
                                'kw:phi0=0.0', 'kw:spin=0.0', "kw:name='circle'"],
 'omnictrl.references:ConstantAcceleration': ['pk:q0', 'pk:qd0', 'pk:qdd', 'kw:duration=10.0', "kw:name='constant acceleration'"],
 'omnictrl.references:Hold': ['pk:pose', 'kw:duration=1.0', "kw:name='hold'"],
 'omnictrl.references:Lemniscate': ['kw:center=(0.0, 0.0)', 'kw:amplitude=1.0', 'kw:period=20.0', 'kw:phi0=0.0', 'kw:spin=0.0',
                                    "kw:name='lemniscate'"],
 'omnictrl.references:Line': ['pk:start', 'pk:goal', 'pk:duration', "kw:profile=<TimingLaw.QUINTIC: 'quintic'>",
                              'kw:accel_fraction=0.25', "kw:name='line'"],
 'omnictrl.references:PointToPoint': ['pk:start', 'pk:goal', 'pk:duration', 'kw:v0=(0, 0, 0)', 'kw:v1=(0, 0, 0)',
                                      'kw:a0=(0, 0, 0)', 'kw:a1=(0, 0, 0)', "kw:name='point-to-point'"],
 'omnictrl.references:RefSample': ['pk:q', 'pk:qd', 'pk:qdd'],
 'omnictrl.references:Reference': [],
 'omnictrl.references:Spline': ['pk:waypoints', 'pk:times', 'kw:v0=(0, 0, 0)', 'kw:v1=(0, 0, 0)', "kw:name='spline'"],
 'omnictrl.references:TimingLaw': ['pk:value', 'pk:names=None', 'kw:module=None', 'kw:qualname=None', 'kw:type=None',
                                   'kw:start=1', 'kw:boundary=None'],
 'omnictrl.references:TrajectoryReference': ['pk:traj', 'kw:name=None'],
 'omnictrl.references:quintic_progress': ['pk:t', 'pk:T'],
 'omnictrl.references:trapezoid_progress': ['pk:t', 'pk:T', 'pk:accel_fraction'],
 'omnictrl.robustness:FamilyRun': ['pk:member', 'pk:pipeline', 'pk:controller', 'pk:reference', 'pk:traction=None', 'pk:rmse=nan',
                                   'pk:rmse_all=nan', 'pk:fallbacks=0', 'pk:faults=0', 'pk:est_rmse=None', 'pk:est_max=None',
                                   'pk:diverged=None', 'pk:nees=None', 'pk:events=<factory>', 'pk:raised=None', 'pk:wall=0.0'],
 'omnictrl.robustness:default_sensors': ['pk:dt', 'pk:seed=None'],
 'omnictrl.robustness:family_run': ['pk:family', 'pk:member', "pk:pipeline='ekf'", "pk:controller='rti-of'",
                                    "pk:reference='lem20'", 'kw:traction=None', 'kw:keep=False'],
 'omnictrl.robustness:make_controller': ['pk:name', 'pk:robot'],
 'omnictrl.robustness:make_estimator': ['pk:name', 'pk:robot', 'pk:dt', 'pk:seed=None'],
 'omnictrl.robustness:make_reference': ['pk:name'],
 'omnictrl.sensors:Encoders': ['pk:counts_per_rev=2048', 'pk:rate=None'],
 'omnictrl.sensors:Gyro': ['pk:noise_density=8.726646259971648e-05', 'pk:bias_random_walk=4e-05', 'pk:initial_bias=0.0',
                           'pk:scale_error=0.0', 'pk:rate=None'],
 'omnictrl.sensors:Measurement': ['pk:t_taken', 'pk:t_arrived', 'pk:kind', 'pk:value'],
 'omnictrl.sensors:PoseFix': ['pk:rate=10.0', 'pk:std=(0.01, 0.01, 0.01)', 'pk:latency=0.05', 'pk:outlier_rate=0.0',
                              'pk:outlier_scale=20.0'],
 'omnictrl.sensors:SensorSuite': ['pk:sensors', 'pk:dt', 'pk:seed=0'],
 'omnictrl.sensors:describe': ['pk:sensors'],
 'omnictrl.sensors:parse_sensors': ['pk:spec'],
 'omnictrl.simulate:check_state': ['pk:x', "pk:name='x0'", 'pk:nx=6'],
 'omnictrl.simulate:simulate': ['pk:robot', 'pk:x0', 'pk:u', 'pk:T=10.0', 'pk:dt=0.001', "kw:method='rk4'", 'kw:substeps=1',
                                'kw:compiled=False', "kw:name=''"],
 'omnictrl.sweep:SweepInterrupted': ['pk:saved', 'pk:total', 'pk:path'],
 'omnictrl.sweep:SweepMismatch': ['pk:path', 'pk:reason'],
 'omnictrl.sweep:SweepPoint': ['pk:id', 'pk:bandwidth', 'pk:phase_margin', 'pk:mass=1.0', 'pk:Iz=1.0', 'pk:friction=0.0'],
 'omnictrl.sweep:SweepTask': ['pk:params=<factory>', 'pk:T=20.0', 'pk:dt=0.005', 'pk:amplitude=1.0', 'pk:period=20.0',
                              'pk:pose_gain=2.0', 'pk:feedforward=True', 'pk:noise=0.0'],
 'omnictrl.sweep:count_saved': ['pk:points', 'pk:task', 'pk:out_csv'],
 'omnictrl.sweep:evaluate_point': ['pk:point', 'pk:task'],
 'omnictrl.sweep:grid_points': ['pk:bandwidths', 'pk:phase_margins', 'kw:mass=1.0', 'kw:Iz=1.0', 'kw:friction=0.0'],
 'omnictrl.sweep:kill_pool': ['pk:executor'],
 'omnictrl.sweep:monte_carlo_points': ['pk:n', 'kw:bandwidth', 'kw:phase_margin', 'kw:mass_std=0.1', 'kw:Iz_std=0.1',
                                       'kw:friction_max=0.005', 'kw:seed=0'],
 'omnictrl.sweep:point_fingerprint': ['pk:point', 'pk:task_fp'],
 'omnictrl.sweep:read_table': ['pk:path'],
 'omnictrl.sweep:run_sweep': ['pk:points', 'pk:task', 'pk:out_csv', 'kw:executor=None', 'kw:max_workers=None', 'kw:progress=None',
                              'kw:fresh=False'],
 'omnictrl.sweep:task_description': ['pk:task'],
 'omnictrl.sweep:task_fingerprint': ['pk:task'],
 'omnictrl.sweep:worker_init': ['pk:parent_pid'],
 'omnictrl.traction:effective_limits': ['pk:params', 'pk:limits=None'],
 'omnictrl.traction:traction_matrix': ['pk:params'],
 'omnictrl.traction:traction_torque_limit': ['pk:params', 'pk:mu=None'],
 'omnictrl.traction:wheel_loads': ['pk:params', 'kw:g=9.81'],
 'omnictrl.trajectory:Trajectory': ['pk:t', 'pk:x', 'pk:u', 'pk:omega', "pk:name=''"],
 'omnictrl.trajectory:read_npz': ['pk:path', "kw:name='path'"],
 'omnictrl.tuning:LoopReport': ['pk:gains', 'pk:mode_gains', 'pk:modes', 'pk:gain_margins', 'pk:phase_margins', 'pk:crossovers',
                                'pk:Ms', 'pk:coupling', 'pk:step', 'pk:loop', 'pk:discrete=None', 'pk:mode_names=()',
                                'pk:internal_modes=<factory>'],
 'omnictrl.tuning:SampledMargins': ['pk:dt', 'pk:delay', 'pk:gain_margins', 'pk:phase_margins', 'pk:crossovers',
                                    'pk:phase_crossovers', 'pk:Ms', 'pk:stable', 'pk:step', 'pk:loop'],
 'omnictrl.tuning:analyse_loop': ['pk:robot', 'pk:gains', 'kw:nu_op=None', 'kw:omega_grid=None', 'kw:dt=0.005', 'kw:delay=0'],
 'omnictrl.tuning:body_step_response': ['pk:robot', 'pk:gains', 'kw:direction=0', 'kw:T=None', 'kw:nu_op=None', 'kw:dt=None',
                                        'kw:delay=0'],
 'omnictrl.tuning:design_pi': ['pk:robot', 'pk:bandwidth', 'pk:phase_margin', 'kw:nu_op=None', 'kw:discrete=False', 'kw:dt=0.005',
                               'kw:delay=0'],
 'omnictrl.tuning:linearize': ['pk:robot', 'pk:nu_op=None', 'pk:u_op=None'],
 'omnictrl.tuning:nonlinear_step_response': ['pk:robot', 'pk:gains', 'kw:v=0.05', 'kw:dt=0.001', 'kw:T=None', 'kw:plant=None',
                                             'kw:direction=0'],
 'omnictrl.tuning:robot_nlsys': ['pk:robot', "kw:name='omnirobot'"],
 'omnictrl.tuning:sampled_plant': ['pk:robot', 'pk:dt=0.005', 'kw:delay=0', 'kw:nu_op=None'],
 'omnictrl.validation:callable_or_none': ['pk:name', 'pk:value', "pk:allowed='a callable or None'"],
 'omnictrl.validation:choice': ['pk:name', 'pk:value', 'pk:options'],
 'omnictrl.validation:finite': ['pk:name', 'pk:value'],
 'omnictrl.validation:flag': ['pk:name', 'pk:value'],
 'omnictrl.validation:in_range': ['pk:name', 'pk:value', 'pk:lo', 'pk:hi', 'kw:lo_open=False', 'kw:hi_open=False', "kw:unit=''"],
 'omnictrl.validation:input_file': ['pk:name', 'pk:path', "kw:what='file'"],
 'omnictrl.validation:integer': ['pk:name', 'pk:value', 'kw:minimum=None', 'kw:maximum=None'],
 'omnictrl.validation:nonnegative': ['pk:name', 'pk:value', 'kw:allow_inf=False', "kw:unit=''"],
 'omnictrl.validation:output_dir': ['pk:name', 'pk:path'],
 'omnictrl.validation:output_file': ['pk:name', 'pk:path'],
 'omnictrl.validation:positive': ['pk:name', 'pk:value', 'kw:allow_inf=False', "kw:unit=''"],
 'omnictrl.validation:real': ['pk:name', 'pk:value', "pk:allowed='a real number'"],
 'omnictrl.validation:sample_count': ['pk:name', 'pk:T', 'pk:dt', 'kw:width=6', 'kw:limit=10000000'],
 'omnictrl.validation:seed': ['pk:name', 'pk:value'],
 'omnictrl.validation:shown': ['pk:value'],
 'omnictrl.validation:text': ['pk:name', 'pk:value', "pk:allowed='a str'"],
 'omnictrl.validation:vector': ['pk:name', 'pk:value', 'pk:n=None', "kw:unit=''"],
 'omnictrl.velocity_loop:FeedForward': ['pk:robot', 'kw:dt=0.005', 'kw:limits=None', 'kw:reference=None'],
 'omnictrl.velocity_loop:PIGains': ['pk:kp', 'pk:ki'],
 'omnictrl.velocity_loop:VelocityLoop': ['pk:robot', 'pk:gains', 'kw:dt=0.005', 'kw:pose_gain=2.0', 'kw:feedforward=True',
                                         'kw:limits=None', 'kw:reference=None', 'kw:antiwindup=True']}
NOT_IMPORTED_47B0DA2 = {'omnictrl.__main__': 'runs the command line (raise SystemExit(main())) when imported'}
#: sha256 (first 16 hex digits) of 47b0da2's help texts at COLUMNS=100: `python -m omnictrl --help`, and
#: build_parser()'s own and each verb's format_help().
HELP_47B0DA2 = \
{'python -m omnictrl --help': '377fff90367e09d2',
 'verbs': {'': '377fff90367e09d2',
           'animate': 'f038828df54eebd7',
           'cache': '45d356cdad0a7dc9',
           'cases': 'b8e9556cc5097430',
           'compare': '4353e8457f36f457',
           'demo': '1bd92f27c657ceaf',
           'excite': 'bd3391f3efc94197',
           'export': '7baa8daf2243705e',
           'identify': '1a4fded65f6eb75b',
           'inverse': '650e51ac76355dcc',
           'montecarlo': '64229f5a954ab0b4',
           'mpc': '860c86cbce322b69',
           'params': '8b7d8b8b25a158fa',
           'plan': '9102cd50918a715a',
           'run': '15085b9808de0435',
           'serve-plant': 'f928bb80accf5a54',
           'sweep': 'd5e531268bd8a343',
           'tune': '8c4be93fdd760e4e'}}
#: `from module import _name` across modules in 47b0da2's sources (importer, module, name), read off them.
PRIVATE_IMPORTS_47B0DA2 = \
{('omnictrl.cli', 'omnictrl.codegen', '_compiler'), ('omnictrl.estimation.odometry', 'omnictrl.estimation.ekf', '_STD0'),
 ('omnictrl.estimation.odometry', 'omnictrl.model', '_rotation'), ('omnictrl.export', 'omnictrl.codegen', '_compiler'),
 ('omnictrl.export', 'omnictrl.codegen', '_safe_file'), ('omnictrl.export', 'omnictrl.codegen', '_sha256'),
 ('omnictrl.export.cli_verb', 'omnictrl.cli', '_add_robot_args'), ('omnictrl.export.cli_verb', 'omnictrl.cli', '_design_pi'),
 ('omnictrl.export.cli_verb', 'omnictrl.cli', '_robot'), ('omnictrl.export.cli_verb', 'omnictrl.export', '_earlier_export'),
 ('omnictrl.identification.identify', 'omnictrl.identification.log', '_as_logs'),
 ('omnictrl.identification.identify', 'omnictrl.identification.log', '_rate_scale'),
 ('omnictrl.identification.plots', 'omnictrl.plotting', '_legend_below'),
 ('omnictrl.identification.plots', 'omnictrl.plotting', '_legend_right'),
 ('omnictrl.identification.plots', 'omnictrl.plotting', '_suptitle'),
 ('omnictrl.plants.family', 'omnictrl.plants.mujoco', '_design'), ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_PM'),
 ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_POS'), ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_Progress'),
 ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_SEED'), ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_add_reference_args'),
 ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_add_robot_args'), ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_checked'),
 ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_design_pi'), ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_reference'),
 ('omnictrl.realtime.cli_verbs', 'omnictrl.cli', '_robot'), ('omnictrl.realtime.loop', 'omnictrl.plotting', '_legend_right')}
