"""Package-level promises: importing omnictrl is light and writes nothing."""

from __future__ import annotations

import os
import subprocess
import sys


def test_import_loads_no_matplotlib_and_writes_nothing(tmp_path):
    code = "import sys, omnictrl; print('matplotlib' in sys.modules)"
    env = dict(os.environ, OMNICTRL_CACHE=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, check=True)
    assert out.stdout.split() == ["False"]
    assert list(tmp_path.iterdir()) == []  # not even the cache folder


def _imports(path):
    import ast

    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out.append(("." * node.level) + (node.module or ""))
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


def test_layering():
    """Arrows point down: the loop and the closed-loop driver use the neutral controller
    protocol, not the MPC package; only plotting code imports matplotlib."""
    from pathlib import Path

    pkg = Path(__file__).resolve().parents[1] / "omnictrl"
    for name in ("closedloop.py", "velocity_loop.py", "control.py"):
        assert not [m for m in _imports(pkg / name) if m.startswith(".mpc") or m.startswith("omnictrl.mpc")], name
    for path in pkg.rglob("*.py"):
        if path.name == "animation.py" or path.relative_to(pkg).parts[0] == "plotting":
            continue
        top = [m for m in _imports(path) if m.split(".")[0] == "matplotlib"]
        if top:  # allowed only inside functions that draw (cases, compare, cli)
            import ast

            tree = ast.parse(path.read_text())
            module_level = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
            assert not [n for n in module_level if "matplotlib" in ast.dump(n)], path
