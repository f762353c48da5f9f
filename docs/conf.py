"""Sphinx configuration of the omnictrl documentation (``make docs``; output in out/docs).

The API pages are written by hand only as far as their titles and prose go: each holds a line
``.. omnictrl-api:: MODULE`` that :func:`_expand_api` replaces, when the page is read, with
one autodoc entry per name in ``MODULE.__all__``. A name re-exported by the top-level package
(``omnictrl.__all__``) is documented once, as ``omnictrl.NAME``; the submodule page links to
it. New public names therefore appear in the reference without editing these pages, and never
twice (a duplicate would be a warning, and warnings are errors here).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import pkgutil
import re
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))
os.environ.setdefault("MPLBACKEND", "Agg")

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx.ext.napoleon import docstring as _napoleon_docstring
from sphinx.pycode import ModuleAnalyzer

import omnictrl

_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
project = "omnictrl"
author = "omnictrl developers"
copyright = "omnictrl developers"
release = version = omnictrl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]

root_doc = "index"
exclude_patterns = ["_build"]
templates_path: list[str] = []
html_theme = "alabaster"
html_theme_options = {"description": "CasADi toolkit for omnidirectional robots", "page_width": "1100px"}
html_static_path: list[str] = []
html_title = f"omnictrl {release}"

# numpydoc-style docstrings, read by napoleon (part of Sphinx: no extra dependency).
napoleon_google_docstring = False
napoleon_numpy_docstring = True
# "Attributes" as fields of the class, not as separate objects: a dataclass field that is
# also documented by autodoc would otherwise be described twice.
napoleon_use_ivar = True
napoleon_use_rtype = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_typehints_format = "short"
autodoc_class_signature = "mixed"
autodoc_default_options: dict[str, object] = {}
autodoc_mock_imports: list[str] = []


def _attributes_section(self, section: str) -> list[str]:
    """napoleon's Attributes section as ``:ivar:`` fields, splitting ``a, b : type`` entries
    into one field per name as the Parameters section does (stock napoleon keeps them as one
    garbled name)."""
    lines = []
    for name, typ, desc in self._consume_fields(multiple=True):
        typ = typ or self._lookup_annotation(name)
        lines.extend(self._format_block(f":ivar {name}: ", desc))
        if typ:
            lines.append(f":vartype {name}: {typ}")
    lines.append("")
    return lines


def _attribute_docstring(self) -> list[str]:
    """An attribute's or constant's docstring as prose: stock napoleon takes the text before
    the first colon of its first line for a type ("Size bound (bytes): least recently ...")."""
    return self.__class__(self._consume_to_end(), self._config).lines()


_napoleon_docstring.GoogleDocstring._parse_attributes_section = _attributes_section
_napoleon_docstring.GoogleDocstring._parse_attribute_docstring = _attribute_docstring

TOP = [n for n in omnictrl.__all__ if not n.startswith("_")]


def _kind(obj) -> str:
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if callable(obj):
        return "function"
    return "data"


def _attr_doc(modname: str, name: str, obj) -> list[str]:
    """The ``#:`` comment documenting ``name``: in ``modname`` itself, else in the submodule
    of the package ``modname`` that defines the same object (a re-exported constant)."""
    mod = importlib.import_module(modname)
    candidates = [modname] + [f"{modname}.{sub}" for sub in _submodules(mod)]
    for cand in candidates:
        try:
            docs = ModuleAnalyzer.for_module(cand).find_attr_docs()
        except Exception:  # no source (compiled, or not a module)
            continue
        if ("", name) in docs and getattr(importlib.import_module(cand), name, None) is obj:
            return [line for line in docs[("", name)] if line is not None]
    return []


def _submodules(mod) -> list[str]:
    if not hasattr(mod, "__path__"):
        return []
    # omnictrl.control is a deprecated alias of omnictrl.controller: importing it warns.
    return [m.name for m in pkgutil.iter_modules(mod.__path__) if f"{mod.__name__}.{m.name}" != "omnictrl.control"]


def _data_entry(path: str, obj) -> str:
    """A constant, written out by hand: autodoc would show the docstring of the value's type
    (``float``, ``dict``) when the comment sits in another module, and napoleon would read a
    colon in the comment's first line as a type."""
    modname, name = path.rsplit(".", 1)
    value = repr(obj)
    if len(value) > 200:
        value = value[:200] + " ..."
    lines = [f".. py:data:: {path}", f"   :value: {value}", ""]
    lines += ["   " + line if line.strip() else "" for line in _attr_doc(modname, name, obj)]
    return "\n".join(lines) + "\n"


def _entry(path: str, obj) -> str:
    kind = _kind(obj)
    if kind == "data":
        return _data_entry(path, obj)
    lines = [f".. auto{kind}:: {path}"]
    if kind in ("class", "exception"):
        lines.append("   :members:")
        if obj.__bases__ != (object,):  # "Bases: object" says nothing
            lines.append("   :show-inheritance:")
    return "\n".join(lines) + "\n"


def _public(mod) -> list[str]:
    names = getattr(mod, "__all__", None)
    if names is None:
        names = [n for n, v in vars(mod).items() if not n.startswith("_") and getattr(v, "__module__", None) == mod.__name__]
    return list(names)


def _api_block(modname: str) -> str:
    """The reST that documents ``modname``: its docstring, then every public name once."""
    if modname == "omnictrl":
        groups: dict[str, list[str]] = {}
        for name in TOP:
            obj = getattr(omnictrl, name)
            home = getattr(obj, "__module__", "omnictrl") or "omnictrl"
            groups.setdefault(home.replace("omnictrl.", "", 1), []).append(name)
        out = []
        for home in sorted(groups):
            title = f"From ``omnictrl.{home}``" if home != "omnictrl" else "Package"
            out += [title, "-" * len(title), ""]
            for name in groups[home]:
                out.append(_entry(f"omnictrl.{name}", getattr(omnictrl, name)))
        return "\n".join(out)
    mod = importlib.import_module(modname)
    out = [f".. automodule:: {modname}", "   :no-members:", ""]
    elsewhere, own = [], []
    for name in _public(mod):
        obj = getattr(mod, name)
        if name in TOP and getattr(omnictrl, name) is obj:
            elsewhere.append((f"omnictrl.{name}", obj))
        elif _kind(obj) != "data" and id(obj) in _DOCUMENTED:  # re-exported by two pages
            elsewhere.append((_DOCUMENTED[id(obj)][0], obj))
        else:
            own.append(name)
            if _kind(obj) != "data":
                _DOCUMENTED[id(obj)] = (f"{modname}.{name}", obj)
    if elsewhere:
        out.append("Also part of this module, documented elsewhere: "
                   + ", ".join(f":{'func' if _kind(obj) == 'function' else 'class'}:`{path}`" for path, obj in elsewhere)
                   + ".")
        out.append("")
    for name in own:
        out.append(_entry(f"{modname}.{name}", getattr(mod, name)))
    return "\n".join(out)


#: id -> (documented path, object) of every class and function a submodule page documents, so
#: that an object two pages export is described once (the object is kept alive for its id).
_DOCUMENTED: dict[int, tuple[str, object]] = {}


_DIRECTIVE = re.compile(r"^\.\. omnictrl-api:: (\S+)\s*$", re.M)


def _expand_api(app, docname, source) -> None:
    source[0] = _DIRECTIVE.sub(lambda m: _api_block(m.group(1)), source[0])


class _ImportGraph(Directive):
    """``.. omnictrl-import-graph::``: the package's parts in layers, drawn from the source at
    build time (tools/archgraph.py), as inline SVG, followed by the list of each layer's parts."""

    def run(self):
        spec = importlib.util.spec_from_file_location("archgraph", os.path.join(_ROOT, "tools", "archgraph.py"))
        archgraph = sys.modules.setdefault("archgraph", importlib.util.module_from_spec(spec))
        spec.loader.exec_module(archgraph)
        modules = archgraph.load()
        layer = archgraph.layers(archgraph.group_graph(modules))
        rows = {}
        for name in sorted(layer):
            rows.setdefault(layer[name], []).append(f"``{name}``")
        listing = nodes.bullet_list()
        for k in sorted(rows):
            item = nodes.list_item()
            item += nodes.paragraph(text="")
            item[0] += nodes.strong(text=f"layer {k}: ")
            item[0] += nodes.Text(", ".join(n.strip("`") for n in rows[k]))
            listing += item
        return [nodes.raw("", archgraph.draw_svg(modules), format="html"), listing]


def setup(app):
    app.add_directive("omnictrl-import-graph", _ImportGraph)
    app.connect("source-read", _expand_api)
    # _DOCUMENTED is shared between pages: read them in one process.
    return {"parallel_read_safe": False}
