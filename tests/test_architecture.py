"""The import direction of the package's layers (docs/design.md, "Layers"), checked on the source with ``ast``.

    cli -> pipeline -> stages -> (optimize, inverse, processing, report) -> model -> conventions

``io`` (file formats) is used by the stages and the layers below them and never imports stages, pipeline or cli
(nor the optimiser's run loop); ``api`` sits beside ``cli`` and calls the stages; only ``cli`` imports click and
rich. The base utilities import from anywhere. Nothing of the package is imported or executed here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cyclecli"

BASE = {"cyclecli", "cyclecli.errors", "cyclecli.config", "cyclecli.conventions", "cyclecli.durable",
        "cyclecli.claim", "cyclecli.signals", "cyclecli.resources", "cyclecli.io.atomic", "cyclecli.io.tables",
        "cyclecli.__main__"}
"""Modules importable from every layer (errors, strict TOML, conventions, durable writes, output-folder claims,
signals, bundled resources, atomic writes, Parquet with metadata, the version)."""

ALLOWED = {
    "cli": {"pipeline", "stages", "report", "io", "sampledata", "optimize", "processing", "inverse", "model"},
    "api": {"stages", "report", "io", "optimize", "processing", "inverse", "model"},
    "pipeline": {"stages", "report", "io", "sampledata", "optimize", "processing", "inverse", "model"},
    "stages": {"report", "io", "sampledata", "optimize", "processing", "inverse", "model"},
    "report": {"io", "optimize", "model"},
    "sampledata": {"io", "processing", "inverse", "model"},
    "io": {"optimize", "processing", "inverse", "model"},
    "optimize": {"model", "inverse"},
    "processing": set(),
    "model": {"inverse"},
    "inverse": set(),
}
"""Layer -> the layers it may import (besides itself and :data:`BASE`). The one table of the rule; docs/design.md
shows the same."""

FORBIDDEN = {"io": {"cyclecli.optimize.run"}}
"""Modules a layer may not import although their layer is allowed: io writes the optimiser's results but does not
run it."""

UI_LIBRARIES = {"click", "rich"}
"""Third-party modules only ``cli`` imports."""


def layer_of(module: str, /) -> str | None:
    """The layer of a ``cyclecli`` module, or None for a base module."""
    if module in BASE:
        return None
    parts = module.split(".")
    if parts[0] != "cyclecli" or len(parts) < 2:
        return None
    return parts[1]


def module_name(path: Path, /) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(module: str, source: str, /) -> list[tuple[int, str]]:
    """(line, module) of every import in ``source`` (also inside functions), relative imports resolved."""
    out = []
    package = module.split(".") if module.endswith("__init__") else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            if base == "cyclecli":  # from cyclecli import api, __version__
                out += [(node.lineno, f"cyclecli.{a.name}" if a.name != "__version__" else "cyclecli")
                        for a in node.names]
            else:
                out.append((node.lineno, base))
    return out


def violations(module: str, source: str, /) -> list[str]:
    """The imports of ``module`` (its source text) that break the layer rule, as ``module:line -> target``."""
    mine = layer_of(module)
    bad = []
    for line, target in imported_modules(module, source):
        top = target.split(".")[0]
        if top in UI_LIBRARIES and mine != "cli":
            bad.append(f"{module}:{line} -> {target} (only cli imports {top})")
            continue
        if top != "cyclecli" or mine is None:
            continue
        theirs = layer_of(target)
        if theirs is None or theirs == mine:
            continue
        if theirs not in ALLOWED.get(mine, set()):
            bad.append(f"{module}:{line} -> {target} ({mine} may not import {theirs})")
        elif any(target == f or target.startswith(f + ".") for f in FORBIDDEN.get(mine, ())):
            bad.append(f"{module}:{line} -> {target} (forbidden for {mine})")
    return bad


def _sources():
    return sorted(PACKAGE.rglob("*.py"))


def test_every_layer_is_in_the_table():
    layers = {layer_of(module_name(p)) for p in _sources()} - {None}
    assert layers <= set(ALLOWED), sorted(layers - set(ALLOWED))


def test_the_package_imports_one_way():
    bad = [v for p in _sources() for v in violations(module_name(p), p.read_text(encoding="utf-8"))]
    assert bad == []


@pytest.mark.parametrize("module, source", [
    ("cyclecli.io.trial", "from cyclecli.stages.process import run_process\n"),
    ("cyclecli.io.trial", "def f():\n    from cyclecli.pipeline import runner\n"),
    ("cyclecli.io.optimize_results", "from cyclecli.optimize.run import optimize\n"),
    ("cyclecli.model.simulate", "import cyclecli.optimize.criteria\n"),
    ("cyclecli.model.simulate", "import click\n"),
    ("cyclecli.stages.report", "from rich.table import Table\n"),
    ("cyclecli.stages.report", "from cyclecli.cli._common import say\n"),
    ("cyclecli.pipeline.stages", "from cyclecli import api\n"),
    ("cyclecli.stages.optimize", "from ..pipeline.schema import load_pipeline\n"),
    ("cyclecli.inverse.dynamics", "from cyclecli.model import model\n"),
])
def test_a_wrong_import_is_caught(module, source):
    assert violations(module, source)


@pytest.mark.parametrize("module, source", [
    ("cyclecli.cli.run", "from cyclecli.pipeline.stages import run_pipeline\nimport click\n"),
    ("cyclecli.stages.optimize", "from cyclecli.io.optimize_results import write_optimize_results\n"),
    ("cyclecli.model.simulate", "from cyclecli.io.atomic import write_text_atomic\nfrom . import dynamics\n"),
    ("cyclecli.optimize.run", "from cyclecli import __version__\nfrom cyclecli.errors import UserInputError\n"),
])
def test_an_allowed_import_passes(module, source):
    assert violations(module, source) == []


MAX_FILE_LINES = 600
"""No module of the package is longer (issue 15)."""
MAX_HOT_FUNCTION_LINES = 80
"""No function of the hot path is longer (issue 15)."""
HOT_PATH = ("model/layout.py", "model/rhs.py", "model/integrate.py", "model/record.py", "model/batch.py",
            "model/simulate.py", "model/tabulation.py", "model/dynamics.py", "model/kinematics.py",
            "model/excitation.py", "model/activation.py", "model/musclegeometry.py", "model/musculotendon/simd.py",
            "model/musculotendon/kernels.py", "model/musculotendon/parameters.py", "model/splines.py",
            "model/knee.py", "model/crankload.py")
"""The modules the compiled step loop reaches (and their Python drivers)."""


def test_no_module_is_longer_than_600_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_FILE_LINES}
    assert not long, long


def _function_lengths(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def test_no_hot_path_function_is_longer_than_80_lines():
    long = {}
    for rel in HOT_PATH:
        path = PACKAGE / rel
        assert path.exists(), f"{rel}: listed as hot path but missing (update HOT_PATH)"
        for name, line, n in _function_lengths(ast.parse(path.read_text())):
            if n > MAX_HOT_FUNCTION_LINES:
                long[f"{rel}:{line} {name}"] = n
    assert not long, long


def test_the_length_rule_catches_a_long_function():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_HOT_FUNCTION_LINES + 1))
    (name, _, n), = _function_lengths(ast.parse(f"def f():\n{body}\n"))
    assert name == "f" and n > MAX_HOT_FUNCTION_LINES


def test_no_test_imports_a_private_name_of_the_package():
    """No test reaches into a name starting with ``_`` of the package (``from cyclecli.x import _y`` or
    ``module._y`` on an imported cyclecli module): tests use the public interface (issue 15)."""
    hits = []
    for path in sorted((PACKAGE.parent / "tests").glob("*.py")):
        tree = ast.parse(path.read_text())
        modules = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cyclecli"):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        hits.append(f"{path.name}:{node.lineno} {node.module}.{a.name}")
                    modules.add(a.asname or a.name)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("cyclecli"):
                        modules.add(a.asname or a.name.split(".")[0])
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and isinstance(node.value, ast.Name) and node.value.id in modules):
                hits.append(f"{path.name}:{node.lineno} {node.value.id}.{node.attr}")
    assert not hits, hits
