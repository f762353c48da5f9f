"""Freeze omnictrl's public API as data (used once, against commit 47b0da2, to write the
literal in tests/test_independent_api.py).

    git worktree add /tmp/at-47b0da2 47b0da2
    PYTHONPATH=/tmp/at-47b0da2 python tools/freeze_public_api.py > api_47b0da2.py

For every module found on disk under omnictrl/ (every ``*.py`` and package), it imports the
module and records:

* ``__all__`` if the module has one;
* every public name (no leading underscore) the module DEFINES: top-level ``def``, ``class``
  and assignments in its source (also inside top-level ``if``/``try``/``with`` blocks), plus
  any class or function in its namespace whose ``__module__`` is the module;
* groups of (module, name) that are the very same object (re-exports), for objects whose
  identity means something (not ints, floats, strings, tuples, ... which the interpreter may
  share by coincidence);
* the value (repr) of public constants whose repr is their content (numbers, strings, and
  tuples, lists and dicts of those);
* what each name is (``class``, ``function`` or the type of the value);
* the call signature of every public class and function the module defines: each parameter
  as ``kind:name[=repr(default)]``, kind one of ``pos`` (positional-only), ``pk``
  (positional or keyword), ``var`` (``*args``), ``kw`` (keyword-only), ``varkw`` (``**kw``).

A module that cannot be imported is an error here (none is skipped silently); the only
module not imported is ``omnictrl.__main__``, which runs the command line when imported.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pprint
import sys
import types
import warnings
from pathlib import Path

#: Modules that are not imported, each with the reason (they are recorded, not dropped).
NOT_IMPORTED = {"omnictrl.__main__": "runs the command line (raise SystemExit(main())) when imported"}

PLAIN = (int, float, complex, str, bytes, bool, type(None))

_KIND = {"POSITIONAL_ONLY": "pos", "POSITIONAL_OR_KEYWORD": "pk", "VAR_POSITIONAL": "var", "KEYWORD_ONLY": "kw", "VAR_KEYWORD": "varkw"}


def kind_of(obj: object) -> str:
    if inspect.isclass(obj):
        return "class"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "function"
    return type(obj).__name__


def signature_of(obj: object) -> list[str] | None:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    return [f"{_KIND[p.kind.name]}:{p.name}" + ("" if p.default is p.empty else "=" + repr(p.default)) for p in sig.parameters.values()]


def module_names(root: Path) -> list[str]:
    names = []
    for path in sorted((root / "omnictrl").rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names.append(".".join(parts))
    return sorted(names)


def _targets(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Name):
        return [node.id]
    if isinstance(node, (ast.Tuple, ast.List)):
        return [n for elt in node.elts for n in _targets(elt)]
    if isinstance(node, ast.Starred):
        return _targets(node.value)
    return []


def defined_in_source(source: str) -> set[str]:
    """Names bound at module level by def, class or assignment (not by import)."""
    names: set[str] = set()

    def visit(body: list[ast.stmt]) -> None:
        for stmt in body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(stmt.name)
            elif isinstance(stmt, ast.Assign):
                for t in stmt.targets:
                    names.update(_targets(t))
            elif isinstance(stmt, (ast.AnnAssign, ast.AugAssign)):
                names.update(_targets(stmt.target))
            elif isinstance(stmt, ast.If):
                visit(stmt.body)
                visit(stmt.orelse)
            elif isinstance(stmt, ast.Try):
                visit(stmt.body)
                visit(stmt.orelse)
                visit(stmt.finalbody)
                for h in stmt.handlers:
                    visit(h.body)
            elif isinstance(stmt, ast.With):
                visit(stmt.body)

    visit(ast.parse(source).body)
    return names


def plain_value(obj: object) -> bool:
    """Numbers, strings and tuples of those: the interpreter may share equal ones by chance."""
    if isinstance(obj, PLAIN):
        return True
    if type(obj) in (tuple, frozenset):
        return all(plain_value(o) for o in obj)
    return False


def plain_content(obj: object) -> bool:
    """A value whose repr is its content: plain values, and lists and dicts of them."""
    if plain_value(obj):
        return True
    if type(obj) in (list, tuple, frozenset):
        return all(plain_content(o) for o in obj)
    if type(obj) in (dict, types.MappingProxyType):
        return all(plain_value(k) and plain_content(v) for k, v in obj.items())
    return False


def main() -> None:
    root = Path(importlib.import_module("omnictrl").__file__).resolve().parent.parent
    api: dict[str, dict] = {}
    objects: dict[int, tuple[object, list[str]]] = {}
    constants: dict[str, str] = {}
    kinds: dict[str, str] = {}
    signatures: dict[str, list[str]] = {}
    failures = []
    for modname in module_names(root):
        if modname in NOT_IMPORTED:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mod = importlib.import_module(modname)
        except Exception as exc:  # reported, and fatal, below
            failures.append(f"{modname}: {type(exc).__name__}: {exc}")
            continue
        ns = vars(mod)
        source = Path(mod.__file__).read_text()
        defined = {n for n in defined_in_source(source) if not n.startswith("_") and n in ns}
        for n, obj in ns.items():
            if n.startswith("_") or inspect.ismodule(obj):
                continue
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and getattr(obj, "__module__", None) == modname:
                defined.add(n)
        all_ = ns.get("__all__")
        api[modname] = {"all": None if all_ is None else sorted(all_), "defined": sorted(defined)}
        for n in sorted(set(defined) | set(all_ or ())):
            try:  # getattr, not the namespace: a module's __getattr__ may load a name on first use
                obj = getattr(mod, n)
            except AttributeError:
                failures.append(f"{modname}: __all__ lists {n!r}, which the module does not have")
                continue
            if inspect.ismodule(obj):
                continue
            kinds[f"{modname}:{n}"] = kind_of(obj)
            if n in defined and (inspect.isclass(obj) or inspect.isfunction(obj)):
                sig = signature_of(obj)
                if sig is not None:
                    signatures[f"{modname}:{n}"] = sig
            if plain_content(obj):
                constants[f"{modname}:{n}"] = repr(obj)
            if plain_value(obj):
                continue
            objects.setdefault(id(obj), (obj, []))[1].append(f"{modname}:{n}")
    if failures:
        sys.exit("cannot freeze:\n" + "\n".join(failures))
    groups = sorted(sorted(names) for _, names in objects.values() if len(names) > 1)
    print("# generated by tools/freeze_public_api.py against", root)
    print("PUBLIC_API_47B0DA2 = \\")
    pprint.pprint(api, width=130, compact=True)
    print("SAME_OBJECT_47B0DA2 = \\")
    pprint.pprint(groups, width=130, compact=True)
    print("CONSTANTS_47B0DA2 = \\")
    pprint.pprint(constants, width=130, compact=True)
    by_kind: dict[str, list[str]] = {}
    for path, kind in kinds.items():
        by_kind.setdefault(kind, []).append(path)
    print("KINDS_47B0DA2 = \\")
    pprint.pprint({k: sorted(v) for k, v in by_kind.items()}, width=130, compact=True)
    print("SIGNATURES_47B0DA2 = \\")
    pprint.pprint(signatures, width=130, compact=True)
    print("NOT_IMPORTED_47B0DA2 =", repr(NOT_IMPORTED))


if __name__ == "__main__":
    main()
