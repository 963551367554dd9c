"""Sphinx configuration of the quadhinf documentation (built by .ci/run with warnings as errors).

The API reference is generated at build time: one page per public module of the *installed* quadhinf package,
each an ``automodule`` of that module (its ``__all__``), so modules and names added to the package appear
without editing the docs.
"""

from __future__ import annotations

import importlib
import pathlib
import pkgutil
import re

import quadhinf

project = "quadhinf"
author = "quadhinf developers"
release = version = quadhinf.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
myst_heading_anchors = 3

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"

html_theme = "furo"
html_title = f"quadhinf {release}"

#: Modules of the package not in the API reference: the command line (documented in Getting started).
PRIVATE = {"cli"}


def public_modules() -> list[str]:
    names = []
    for info in pkgutil.iter_modules(quadhinf.__path__):
        if info.name.startswith("_") or info.name in PRIVATE:
            continue
        importlib.import_module(f"quadhinf.{info.name}")  # a module that fails to import fails the build
        names.append(info.name)
    return sorted(names)


def write_api_pages(app) -> None:
    out = pathlib.Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    modules = public_modules()
    for name in modules:
        title = f"quadhinf.{name}"
        (out / f"{name}.rst").write_text(f"{title}\n{'=' * len(title)}\n\n.. automodule:: {title}\n")
    toc = "\n".join(f"   {name}" for name in modules)
    (out / "index.rst").write_text(
        "API reference\n=============\n\nGenerated from the docstrings of the installed package, one page per "
        "module.\n\n.. automodule:: quadhinf\n   :no-members:\n\n.. toctree::\n   :maxdepth: 1\n\n" + toc + "\n"
    )


_LITERAL = re.compile(r"(``.*?``)")


def escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """The docstrings write magnitudes as plain text, |G(jw)|, which reStructuredText would read as substitution
    references: escape ``|`` outside inline literals, literal blocks and doctest lines."""
    literal_indent = None  # indentation of the paragraph that opened a literal block (a line ending in "::")
    for i, line in enumerate(lines):
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if literal_indent is not None:
            if not stripped or indent > literal_indent:
                continue
            literal_indent = None
        if stripped.endswith("::"):
            literal_indent = indent
        if "|" not in line or stripped.startswith((">>>", "...")):
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def setup(app):
    app.connect("builder-inited", write_api_pages)
    # after napoleon (priority 500) has turned the numpydoc sections into reStructuredText
    app.connect("autodoc-process-docstring", escape_bars, priority=600)
