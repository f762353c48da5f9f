"""The package's shape (docs/architecture.rst): no import cycle, no arrow from the library into
the command line, no private name imported across modules, no module over 800 lines, no
function over 80 lines of code without a stated reason, and a light ``import omnictrl``.

The graph is read from the source with ast (tools/archgraph.py), imports inside functions
included, ``if TYPE_CHECKING:`` imports excepted.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("archgraph", ROOT / "tools" / "archgraph.py")
archgraph = sys.modules.setdefault("archgraph", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(archgraph)


@pytest.fixture(scope="module")
def modules():
    return archgraph.load(ROOT)


def test_the_graph_sees_what_python_imports(modules):
    # The reader of the graph is itself checked: arrows it must find, and ones it must not.
    assert "omnictrl.model" in modules["omnictrl.simulate"].imports
    assert "omnictrl.validation" in modules["omnictrl.model"].imports
    assert "omnictrl" not in modules["omnictrl.model"].imports  # `from . import validation` is not an arrow to the package
    assert "omnictrl.trajectory" not in modules["omnictrl.limits"].imports  # only under TYPE_CHECKING
    assert "omnictrl.limits" in modules["omnictrl.trajectory"].imports  # inside a method: still an arrow


def test_the_cycle_finder_finds_a_planted_cycle(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import f\n")
    (pkg / "b.py").write_text("def f():\n    from .c import g\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nfrom . import a\nif TYPE_CHECKING:\n    from .d import h\n")
    (pkg / "d.py").write_text("from ._e import _hidden\nfrom .c import x\n")
    (pkg / "_e.py").write_text("_hidden = 1\n")
    found = archgraph.load(tmp_path, "pkg")
    assert archgraph.cycles(found) == [["pkg.a", "pkg.b", "pkg.c"]]
    assert found["pkg.d"].private == [("pkg._e", "_hidden", 1)]


def test_no_import_cycle(modules):
    assert archgraph.cycles(modules) == []


def test_the_parts_form_layers(modules):
    # The top-level parts (subpackages and modules) are acyclic too: the picture's layers exist.
    layer = archgraph.layers(archgraph.group_graph(modules))
    assert layer["errors"] == 0 and layer["cli"] == max(v for k, v in layer.items() if k != "__main__")


def test_nothing_in_the_library_imports_the_command_line(modules):
    arrows = [
        (name, target)
        for name, mod in modules.items()
        if not (name == "omnictrl.cli" or name.startswith("omnictrl.cli.") or name == "omnictrl.__main__")
        for target in mod.imports
        if target == "omnictrl.cli" or target.startswith("omnictrl.cli.")
    ]
    assert arrows == []


def test_no_private_name_is_imported_across_modules(modules):
    found = [f"{name}:{line} imports {what} from {src}" for name, mod in modules.items() for src, what, line in mod.private]
    assert found == []


def test_no_module_over_800_lines(modules):
    assert [(name, n) for name, n in archgraph.module_lines(modules) if n > archgraph.MAX_MODULE_LINES] == []


def test_no_function_over_80_lines_of_code_without_a_reason(modules):
    assert archgraph.long_functions(modules) == []


def test_import_omnictrl_stays_light():
    # The heavy or optional parts load when first used, not on `import omnictrl`.
    code = textwrap.dedent(
        """
        import json, sys
        import omnictrl as oc
        before = sorted(sys.modules)
        oc.realtime, oc.CController  # first use loads them
        print(json.dumps([before, sorted(sys.modules)]))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    before, after = map(set, json.loads(out.stdout))
    heavy = ["omnictrl.realtime", "omnictrl.export", "omnictrl.plants.mujoco", "omnictrl.cli", "omnictrl.plotting",
             "mujoco", "matplotlib", "control", "scipy.stats"]  # fmt: skip
    assert [m for m in heavy if m in before] == []
    assert {"omnictrl.realtime", "omnictrl.export"} <= after


def test_lazy_names_are_the_real_ones():
    import omnictrl as oc
    from omnictrl.export import CController, export_c, load_c

    assert (oc.CController, oc.export_c, oc.load_c) == (CController, export_c, load_c)
    assert oc.realtime.run is importlib.import_module("omnictrl.realtime").run
    assert {"realtime", "CController", "export_c", "load_c"} <= set(dir(oc))
    with pytest.raises(AttributeError, match="no_such_name"):
        oc.no_such_name  # noqa: B018


def test_the_renamed_controller_module_still_imports_for_one_release():
    # omnictrl.control shared its name with python-control; it is omnictrl.controller now.
    code = "import warnings; warnings.simplefilter('error'); import omnictrl.control"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 1 and "DeprecationWarning: omnictrl: the module omnictrl.control is deprecated" in out.stderr
    with pytest.warns(DeprecationWarning, match="use omnictrl.controller"):
        sys.modules.pop("omnictrl.control", None)
        legacy = importlib.import_module("omnictrl.control")
    from omnictrl import controller

    assert legacy.ControlStep is controller.ControlStep and set(legacy.__all__) <= set(controller.__all__)


def test_the_picture_leaves_out_only_implied_arrows():
    graph = {"a": {"b", "c", "d"}, "b": {"c"}, "c": {"d"}, "d": set(), "e": {"d"}}
    assert archgraph.transitive_reduction(graph) == {"a": {"b"}, "b": {"c"}, "c": {"d"}, "d": set(), "e": {"d"}}
    assert archgraph.layers(graph) == {"a": 3, "b": 2, "c": 1, "d": 0, "e": 1}
    with pytest.raises(ValueError, match="import cycle between parts"):
        archgraph.layers({"a": {"b"}, "b": {"a"}})
