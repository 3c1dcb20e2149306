"""The architecture holds: imports go one way down the layers; private names stay private.

Layers, lowest first: ``rbc`` (rigid-body core) < ``controllers`` (robot-agnostic laws) <
``app`` (experiments from specifications, commands, outputs; never ``robots``) <
``robots`` (the concrete machines); ``viz`` and ``estimators`` use ``rbc`` only;
``realtime`` (the real-time loop, devices, safety, flight log) uses ``rbc`` and ``estimators``;
``urdf`` (the shipped descriptions) uses ``rbc`` only; ``tests`` and ``bench`` may use
anything. Every import counts: at module level, inside functions, under
``TYPE_CHECKING``. A private name (``_x``) is never taken from another module: not
imported, not read as ``module._x``, not patched by name.
And sizes: no module over 700 lines and no function over 100 lines outside ``tests``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Project package → the project packages it may import (besides itself).
MAY_IMPORT = {
    "rbc": set(),
    "controllers": {"rbc"},
    "estimators": {"rbc"},
    "viz": {"rbc"},
    "urdf": {"rbc"},
    "realtime": {"rbc", "estimators"},
    "app": {"rbc", "controllers", "estimators", "viz", "urdf", "realtime"},
    "robots": {"app", "rbc", "controllers", "estimators", "viz", "urdf", "realtime"},
}

#: Folders whose files are checked for private imports (all Python files of the tree).
CHECKED = (
    "rbc",
    "controllers",
    "estimators",
    "viz",
    "urdf",
    "realtime",
    "app",
    "robots",
    "tests",
    "bench",
    "examples",
)

PROJECT = set(MAY_IMPORT) | {"tests", "bench"}


def _files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py")) if (ROOT / folder).is_dir() else []


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _module_of(path: Path) -> str:
    """Dotted module name of a file of the tree (``app/track.py`` → ``app.track``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _absolute(path: Path, node: ast.ImportFrom) -> str:
    """The module an ``ImportFrom`` names, relative imports resolved against ``path``."""
    if node.level == 0:
        return node.module or ""
    package = _module_of(path).split(".")
    if path.name != "__init__.py":
        package.pop()
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, anywhere in it."""
    out = []
    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, _absolute(path, node)))
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _foreign_private_module(dotted: str, path: Path) -> bool:
    """``dotted`` has a private part (``pkg._mod``) and ``path`` is outside ``pkg``.

    A package's private module is for its own modules (``viz.server`` runs
    ``viz._meshcat_server``); anyone else importing it takes a private name.
    """
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        if _private(part):
            owner = ".".join(parts[:i])
            return not (owner and _module_of(path).startswith(owner + "."))
    return False


def _is_project_module(dotted: str) -> bool:
    path = ROOT.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def private_uses(path: Path) -> list[str]:
    """Every place the file takes a private name from another module, as 'line: what'."""
    tree = _parse(path)
    modules: set[str] = set()  # local names bound to imported modules
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _foreign_private_module(alias.name, path):
                    found.append(f"{node.lineno}: import {alias.name}")
                modules.add(alias.asname or alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(path, node)
            if _foreign_private_module(source, path):
                found.append(f"{node.lineno}: from {source} import ...")
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"{node.lineno}: from {source} import {alias.name}")
                elif _is_project_module(f"{source}.{alias.name}"):
                    modules.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in modules
            and _private(node.attr)
        ):
            found.append(f"{node.lineno}: {node.value.id}.{node.attr}")
        elif (  # setattr / getattr / monkeypatch.setattr(module, "_name", ...)
            isinstance(node, ast.Call)
            and len(node.args) >= 2
            and isinstance(node.args[0], ast.Name)
            and node.args[0].id in modules
            and isinstance(node.args[1], ast.Constant)
            and isinstance(node.args[1].value, str)
            and _private(node.args[1].value)
        ):
            found.append(f"{node.lineno}: {node.args[0].id}.{node.args[1].value} (by name)")
    return found


@pytest.mark.parametrize("package", sorted(MAY_IMPORT))
def test_layers_import_only_downward(package):
    """No file of a layer imports a project package above it (or beside it, for viz)."""
    allowed = MAY_IMPORT[package] | {package}
    offenders = [
        f"{path.relative_to(ROOT)}:{line}: {module}"
        for path in _files(package)
        for line, module in imported_modules(path)
        if module.split(".")[0] in PROJECT and module.split(".")[0] not in allowed
    ]
    assert not offenders, "\n".join(offenders)


@pytest.mark.parametrize("folder", CHECKED)
def test_no_private_name_is_taken_from_another_module(folder):
    """No file imports, reads or patches another module's ``_name`` (nor another's ``_module``)."""
    offenders = [
        f"{path.relative_to(ROOT)}:{use}" for path in _files(folder) for use in private_uses(path)
    ]
    assert not offenders, "\n".join(offenders)


def test_the_checks_see_what_they_should(tmp_path, monkeypatch):
    """The detectors find imports in functions and under TYPE_CHECKING, and every private use."""
    text = (
        "from typing import TYPE_CHECKING\n"
        "import app.track as track\n"
        "from app import tasks\n"
        "if TYPE_CHECKING:\n"
        "    from controllers.sdre import Sdre\n"
        "def f(monkeypatch):\n"
        "    from app.track import _hidden\n"
        "    import numpy._core\n"
        "    from rbc._own import ok\n"
        "    monkeypatch.setattr(tasks, '_x', 1)\n"
        "    return track._y, tasks.__name__\n"
    )
    fake = ROOT / "rbc" / "_architecture_probe.py"
    monkeypatch.setattr(Path, "read_text", lambda self, encoding=None: text)
    modules = [m for _, m in imported_modules(fake)]
    assert "controllers.sdre" in modules and "app.track" in modules
    uses = private_uses(fake)
    assert len(uses) == 4, uses
    assert any("_hidden" in u for u in uses) and any("numpy._core" in u for u in uses)
    assert not any("rbc._own" in u for u in uses)  # its own package's private module
    assert any("tasks._x (by name)" in u for u in uses) and any("track._y" in u for u in uses)


#: Largest module outside the tests [lines] and largest function or method [lines].
MODULE_LINES = 700
FUNCTION_LINES = 100

#: Folders whose modules and functions are held to the sizes above (all but the tests).
SIZED = tuple(folder for folder in CHECKED if folder != "tests")


def oversized(path: Path) -> list[str]:
    """The module (if over :data:`MODULE_LINES`) and functions over :data:`FUNCTION_LINES`."""
    text = path.read_text(encoding="utf-8")
    found = []
    lines = text.count("\n")
    if lines > MODULE_LINES:
        found.append(f"module: {lines} lines")
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > FUNCTION_LINES:
                found.append(f"{node.name} (line {node.lineno}): {length} lines")
    return found


@pytest.mark.parametrize("folder", SIZED)
def test_modules_and_functions_stay_small(folder):
    """No module over 700 lines and no function over 100 lines (decorators excluded)."""
    offenders = [
        f"{path.relative_to(ROOT)}: {what}" for path in _files(folder) for what in oversized(path)
    ]
    assert not offenders, "\n".join(offenders)
