"""The package's shape, read from its source with :mod:`ast`: the import graph, its cycles,
private names imported across modules, module sizes and long functions.

Used by ``tests/test_architecture.py`` (the rules) and by the documentation (the picture of
the import graph in ``docs/architecture.rst``). Nothing is imported: the source is parsed, so
the graph includes imports inside functions (lazy imports are still arrows between modules)
and excludes only those under ``if TYPE_CHECKING:``.

Run ``python tools/archgraph.py`` for a report.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "omnictrl"
#: The rules' limits (docs/architecture.rst).
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 80
#: A function may be longer when the line above its ``def`` (or a decorator) says why.
LONG_MARK = "# long:"


@dataclass
class Module:
    """One module of the package: its path, whether it is a package's ``__init__``, its imports."""

    name: str
    path: Path
    is_package: bool
    imports: set[str] = field(default_factory=set)  # modules of the package it imports
    private: list[tuple[str, str, int]] = field(default_factory=list)  # (module, name, line)


def _module_name(path: Path, root: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def _under_type_checking(parents: list[ast.AST]) -> bool:
    for node in parents:
        if isinstance(node, ast.If):
            test = node.test
            if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
                isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
            ):
                return True
    return False


def _resolve(module: Module, level: int, name: str | None) -> str:
    """The absolute module of ``from <level dots><name> import ...`` written in ``module``."""
    if level == 0:
        return name or ""
    base = module.name.split(".")
    if not module.is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _walk(tree: ast.AST):
    """Every node with the list of its ancestors."""
    stack: list[tuple[ast.AST, list[ast.AST]]] = [(tree, [])]
    while stack:
        node, parents = stack.pop()
        yield node, parents
        for child in ast.iter_child_nodes(node):
            stack.append((child, [*parents, node]))


def load(root: Path = ROOT, package: str = PACKAGE) -> dict[str, Module]:
    """Every module of ``package`` under ``root`` with its imports of the package's modules.

    ``from a.b import c`` is an arrow to ``a.b.c`` when that is a module, else to ``a.b``; an
    arrow to one's own ancestor package is kept only for names that are not submodules (Python
    imports the ancestors first anyway). Names starting with one underscore (dunders excepted)
    imported from another module of the package are recorded in :attr:`Module.private`.
    """
    modules = {}
    for path in sorted((root / package).rglob("*.py")):
        name, is_package = _module_name(path, root)
        modules[name] = Module(name, path, is_package)
    for mod in modules.values():
        for node, parents in _walk(ast.parse(mod.path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.Import, ast.ImportFrom)) or _under_type_checking(parents):
                continue
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                base = _resolve(mod, node.level, node.module)
                targets = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
                names_only_modules = len(targets) == len(node.names)
                if not names_only_modules or not f"{mod.name}.".startswith(f"{base}."):
                    targets.append(base)
                if base == package or base.startswith(f"{package}."):
                    for alias in node.names:
                        private = alias.name.startswith("_") and not alias.name.startswith("__")
                        if private and f"{base}.{alias.name}" not in modules:
                            mod.private.append((base, alias.name, node.lineno))
            mod.imports.update(t for t in targets if t in modules and t != mod.name)
    return modules


def cycles(modules: dict[str, Module]) -> list[list[str]]:
    """The import cycles: strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(name: str) -> None:
        index[name] = low[name] = counter[0]
        counter[0] += 1
        stack.append(name)
        on_stack.add(name)
        for other in sorted(modules[name].imports):
            if other not in index:
                visit(other)
                low[name] = min(low[name], low[other])
            elif other in on_stack:
                low[name] = min(low[name], index[other])
        if low[name] == index[name]:
            component = []
            while True:
                other = stack.pop()
                on_stack.discard(other)
                component.append(other)
                if other == name:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(modules)))
    try:
        for name in sorted(modules):
            if name not in index:
                visit(name)
    finally:
        sys.setrecursionlimit(limit)
    return found


def _code_lines(func: ast.FunctionDef | ast.AsyncFunctionDef, lines: list[str]) -> int:
    """Lines of code of ``func``: its docstring, comments and blank lines not counted."""
    span = set(range(func.lineno, func.end_lineno + 1))
    body = func.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        span -= set(range(body[0].lineno, body[0].end_lineno + 1))
    return sum(1 for i in span if lines[i - 1].strip() and not lines[i - 1].strip().startswith("#"))


def long_functions(modules: dict[str, Module], limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int]]:
    """``(module:qualified name, code lines)`` of each function over ``limit`` lines of code
    whose ``def`` (or first decorator) is not preceded by a ``# long: <why>`` comment."""
    out = []
    for mod in modules.values():
        lines = mod.path.read_text(encoding="utf-8").splitlines()
        for node, parents in _walk(ast.parse("\n".join(lines))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            n = _code_lines(node, lines)
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            if n > limit and not lines[first - 2].strip().startswith(LONG_MARK):
                owners = [p.name for p in parents if isinstance(p, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
                out.append((f"{mod.name}:{'.'.join([*owners, node.name])}", n))
    return sorted(out, key=lambda item: -item[1])


def module_lines(modules: dict[str, Module]) -> list[tuple[str, int]]:
    """``(module, lines)`` of every module, largest first."""
    sizes = [(m.name, len(m.path.read_text(encoding="utf-8").splitlines())) for m in modules.values()]
    return sorted(sizes, key=lambda item: -item[1])


def group(name: str, package: str = PACKAGE) -> str:
    """The top-level part of the package a module belongs to (``omnictrl.mpc.rti`` -> ``mpc``)."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "omnictrl"


def group_graph(modules: dict[str, Module]) -> dict[str, set[str]]:
    """The import graph between the package's top-level parts (the picture's boxes)."""
    graph: dict[str, set[str]] = {}
    for mod in modules.values():
        src = group(mod.name)
        if src == "omnictrl":  # the package's __init__ only re-exports: it sits above everything
            continue
        graph.setdefault(src, set())
        for target in mod.imports:
            dst = group(target)
            if dst not in (src, "omnictrl"):
                graph[src].add(dst)
    return graph


def layers(graph: dict[str, set[str]]) -> dict[str, int]:
    """Each part's layer: 0 for parts that import no other part, else one above the highest
    part it imports (longest path; the graph must be acyclic)."""
    layer: dict[str, int] = {}

    def depth(name: str, seen: tuple[str, ...] = ()) -> int:
        if name in layer:
            return layer[name]
        if name in seen:
            raise ValueError(f"import cycle between parts: {' -> '.join([*seen, name])}")
        deps = graph.get(name, set())
        layer[name] = 0 if not deps else 1 + max(depth(d, (*seen, name)) for d in deps)
        return layer[name]

    for name in sorted(graph):
        depth(name)
    return layer


def transitive_reduction(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The arrows of the acyclic ``graph`` that no path through other parts implies (what the
    picture draws: ``a -> c`` is left out when ``a -> b -> ... -> c``)."""
    reach: dict[str, set[str]] = {}

    def below(name: str) -> set[str]:
        if name not in reach:
            reach[name] = set()
            for d in graph.get(name, set()):
                reach[name] |= {d} | below(d)
        return reach[name]

    return {a: {d for d in deps if not any(d in below(o) for o in deps if o != d)} for a, deps in graph.items()}


def draw_svg(modules: dict[str, Module] | None = None, path: str | Path | None = None) -> str:
    """The parts of the package in layers, arrows from importer to imported, as SVG text (or,
    with ``path``, saved there in the format its suffix names, and ``""`` returned)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modules = load() if modules is None else modules
    graph = group_graph(modules)
    layer = layers(graph)
    graph = transitive_reduction(graph)
    rows: dict[int, list[str]] = {}
    for name in sorted(layer, key=lambda n: (layer[n], n)):
        rows.setdefault(layer[name], []).append(name)
    width = max(len(r) for r in rows.values())
    pos = {}
    for k, row in rows.items():
        for i, name in enumerate(row):
            pos[name] = ((i + 0.5) * width / len(row), k)
    # Fewer crossings: a few sweeps of the barycentre heuristic (each row ordered by the mean
    # position of the parts it is joined to).
    joined: dict[str, set[str]] = {n: set(graph.get(n, set())) for n in layer}
    for a, deps in graph.items():
        for d in deps:
            joined[d].add(a)
    for _ in range(4):
        for k in sorted(rows, reverse=True) + sorted(rows):
            row = sorted(rows[k], key=lambda n: (sum(pos[o][0] for o in joined[n]) / len(joined[n])) if joined[n] else pos[n][0])
            rows[k] = row
            for i, name in enumerate(row):
                pos[name] = ((i + 0.5) * width / len(row), k)
    fig, ax = plt.subplots(figsize=(2.2 * width + 1, 0.75 * len(rows) + 0.8))
    for src, dsts in graph.items():
        for dst in dsts:
            (x0, y0), (x1, y1) = pos[src], pos[dst]
            # An arrow over more than one layer bends, so that it does not run through the
            # boxes on its straight line.
            bend = 0.0 if y0 - y1 <= 1 else 0.25
            ax.annotate(
                "", xy=(x1, y1 + 0.18), xytext=(x0, y0 - 0.18),
                arrowprops={"arrowstyle": "-|>", "color": "0.6", "lw": 0.6, "shrinkA": 0, "shrinkB": 0,
                            "connectionstyle": f"arc3,rad={bend}"},
            )
    for name, (x, y) in pos.items():
        ax.text(x, y, name, ha="center", va="center", fontsize=8, bbox={"boxstyle": "round", "fc": "#e8f0fa", "ec": "#3a6ea5"})
    ax.set_xlim(-0.2, width + 0.2)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_yticks(range(len(rows)), [f"layer {k}" for k in range(len(rows))], fontsize=8)
    ax.set_xticks([])
    for side in ("top", "right", "bottom"):
        ax.spines[side].set_visible(False)
    ax.set_title("omnictrl: each part imports only parts below it (arrow: imports; arrows implied by a longer path left out)", fontsize=9)
    if path is not None:
        fig.savefig(path, bbox_inches="tight", dpi=90)
        plt.close(fig)
        return ""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None})
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg"):]


def report(root: Path = ROOT) -> str:
    """A plain-text summary of the rules' state."""
    modules = load(root)
    lines = [f"{len(modules)} modules"]
    lines.append(f"cycles: {cycles(modules) or 'none'}")
    private = [(m.name, src, name, line) for m in modules.values() for src, name, line in m.private]
    lines.append(f"private names imported across modules: {len(private)}")
    lines += [f"  {m}:{line} imports {name} from {src}" for m, src, name, line in private]
    lines.append("largest modules: " + ", ".join(f"{n} {k}" for n, k in module_lines(modules)[:5]))
    long = long_functions(modules)
    lines.append(f"functions over {MAX_FUNCTION_LINES} lines of code: {len(long)}")
    lines += [f"  {name} {n}" for name, n in long]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else ROOT))
