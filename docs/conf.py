"""Sphinx configuration of the rbc-prosthesis documentation.

Why this stack: Sphinx + MyST + sphinx-gallery is scientific Python's convention — pages in
Markdown, the API reference from the docstrings, and example scripts that run at build time
so that every figure comes from a real run.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# One BLAS thread, as the benchmarks and tests run (the examples time nothing, but a 2-core
# machine shared with other jobs is faster this way).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import importlib.util  # noqa: E402
import re  # noqa: E402

import sphinx.ext.autosummary as autosummary  # noqa: E402

import rbc  # noqa: E402

#: The packages of the API reference, in order: the one list to extend (``docs/api.md``
#: is generated from it at build time).
API_PACKAGES = [
    ("rbc", "rigid-body core: model, contact, trajectories, simulation, device, metrics"),
    ("controllers", "the control laws, the CARE solver, the error-driven ILC"),
    ("estimators", "state estimators: pass-through, filtered difference, EKF, SDRE filter"),
    ("realtime", "the soft real-time loop, device interface, safety supervisor, flight log"),
    ("viz", "Meshcat views of any URDF robot"),
    ("app", "the application layer: experiment specs, build and run, results, the commands"),
    ("robots", "the concrete robots: the prosthesis (Tables 1 and 2, gaits, commands), the arms"),
]

project = "rbc-prosthesis"
author = "rbc-prosthesis authors"
copyright = "2026, rbc-prosthesis authors"
release = rbc.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "**.zip"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"rbc-prosthesis {release}"

# API reference: autosummary writes one page per module from the docstrings (Google style,
# read by napoleon).
autosummary_generate = True
autosummary_imported_members = False
# A package's page documents what it defines; what it re-exports is documented where it is
# defined (one target per name).
autosummary_ignore_module_all = True
templates_path = ["_templates"]
# The Open Source Leg SDK lives in its own environment (NumPy < 2); its bridge's page is
# generated with the SDK mocked.
autodoc_mock_imports = ["opensourceleg"]
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# "Attributes:" as field lists: a NamedTuple's fields are then documented once, by autodoc.
napoleon_use_ivar = True

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "abort_on_example_error": True,
    "show_memory": False,
    "write_computation_times": False,  # its page loads scripts from CDNs; the site is offline
}


def _write_api_page(srcdir: Path) -> None:
    """Write ``api.md`` from :data:`API_PACKAGES` (one autosummary table, recursive)."""
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings of the public packages (Google style). Each package",
        "lists its modules; each module page lists its classes and functions.",
        "",
        "| package | what |",
        "| --- | --- |",
    ]
    lines += [f"| {{mod}}`{name}` | {what} |" for name, what in API_PACKAGES]
    lines += ["", "```{eval-rst}", ".. autosummary::", "   :toctree: api", "   :recursive:", ""]
    lines += [f"   {name}" for name, _ in API_PACKAGES]
    lines += ["```", ""]
    text = "\n".join(lines)
    page = srcdir / "api.md"
    if not page.is_file() or page.read_text() != text:
        page.write_text(text)


#: ``literal`` text in a docstring line.
_LITERAL = re.compile(r"(``.+?``)")

#: A field list entry naming several attributes or arguments at once (``q, v: ...``).
_SHARED_FIELD = re.compile(r"^(\s*:(?:ivar|param|var) )([^:]+,[^:]+)(:.*)$")


def _escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """Docstrings as reST: ``|`` escaped and ``q, v:`` fields kept as one entry.

    The project writes |x| for norms, never substitutions, and ``q, v: ...`` for attributes
    described together (which reST would read as the type ``q,`` of ``v``).

    Table rows (a line that starts and ends with ``|``) and ````literal```` spans are kept.
    """
    for i, line in enumerate(lines):
        shared = _SHARED_FIELD.match(line)
        if shared:  # "q, v" would read as the type "q," of "v"
            head, names, rest = shared.groups()
            lines[i] = line = head + names.replace(", ", ",") + rest
        text = line.strip()
        if "|" not in line or (text.startswith("|") and text.endswith("|")):
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(
            part if k % 2 else part.replace("|", "\\|") for k, part in enumerate(parts)
        )


_import_by_name = autosummary._import_by_name


def _modules_first(name: str, grouped_exception: bool = True):
    """Autosummary's import, a module's name taken as the module.

    A package that re-exports a function under its module's name (``rbc.auto_reference``,
    ``app.build``) would otherwise be read as that function, and the module's page lost.
    """
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is not None:
        return importlib.import_module(name), None, name
    return _import_by_name(name, grouped_exception)


autosummary._import_by_name = _modules_first


def setup(app) -> None:
    """Connect the docstring filter."""
    app.connect("autodoc-process-docstring", _escape_bars, priority=600)  # after napoleon


# Before Sphinx looks for the sources (autosummary reads this page when the builder starts).
_write_api_page(Path(__file__).resolve().parent)
