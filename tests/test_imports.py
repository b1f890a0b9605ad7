"""No submodule is used through its parent package without being imported.

``import importlib`` followed by ``importlib.util.find_spec(...)`` works only where something else imported
``importlib.util`` first (an editable install's path hook does); in a user's plain process it is an
AttributeError (issue 22: ``cyclecli --help`` failed from a regular install). Every attribute chain rooted at an
imported module is resolved in a fresh interpreter started with ``-S`` (no site hooks, so no editable finder),
importing only the chain's root: a link that is missing there and is a submodule is a missing import.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

from conftest import PROJECT_ROOT

# Resolve each dotted name of one root module in a process that imported nothing but that root (and sys, json,
# which import no importlib submodule); print the names whose first missing link is a submodule.
_RESOLVE = """
import json, sys
names = json.loads(sys.argv[1])
try:
    obj0 = __import__(names[0].split(".")[0])
except ImportError:  # an optional dependency that is not installed (opensim): the code using it is guarded
    names = []
links = []
for dotted in names:
    parts, obj = dotted.split("."), obj0
    for i in range(1, len(parts)):
        if not hasattr(obj, parts[i]):
            links.append(".".join(parts[: i + 1]))
            break
        obj = getattr(obj, parts[i])
import importlib.util
def is_module(name):
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False
print(json.dumps([name for name in links if is_module(name)]))
"""


def _dotted(node: ast.AST) -> list[str] | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id, *reversed(parts)]


def module_attribute_chains(source: str, /) -> tuple[set[str], set[str]]:
    """(dotted names used through an imported module, dotted names imported explicitly) of one source."""
    tree = ast.parse(source)
    bound: dict[str, str] = {}
    explicit: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                explicit.update(".".join(parts[: i + 1]) for i in range(len(parts)))
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:
                    bound[parts[0]] = parts[0]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            explicit.update(f"{node.module}.{alias.name}" for alias in node.names)
    used: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and (chain := _dotted(node)) and chain[0] in bound:
            used.add(".".join([bound[chain[0]], *chain[1:]]))
    return used, explicit


def missing_submodule_imports(paths: list[Path], /) -> list[tuple[Path, str]]:
    """(file, submodule) for each submodule a file reaches through its parent package without importing it."""
    per_file = {}
    for path in paths:
        used, explicit = module_attribute_chains(path.read_text())
        covered = {e for e in explicit if "." in e}
        per_file[path] = {u for u in used if not any(u == e or u.startswith(e + ".") for e in covered)}
    by_root: dict[str, list[str]] = {}
    for name in sorted(set().union(*per_file.values())):
        by_root.setdefault(name.split(".")[0], []).append(name)
    path_list = [str(PROJECT_ROOT), *[p for p in sys.path if p and Path(p).resolve() != PROJECT_ROOT]]
    script = f"import sys; sys.path[:0] = {path_list!r}\n{_RESOLVE}"
    missing = set()
    for names in by_root.values():
        r = subprocess.run([sys.executable, "-S", "-c", script, json.dumps(names)], capture_output=True, text=True,
                           cwd=PROJECT_ROOT, timeout=600)
        assert r.returncode == 0, r.stderr
        missing.update(json.loads(r.stdout))
    return sorted((p, m) for p, uses in per_file.items() for m in missing
                  if any(u == m or u.startswith(m + ".") for u in uses))


def test_no_submodule_is_used_through_its_parent_package():
    found = missing_submodule_imports(sorted((PROJECT_ROOT / "cyclecli").rglob("*.py")))
    assert [f"{p.relative_to(PROJECT_ROOT)}: import {m}" for p, m in found] == []


def test_the_check_catches_importlib_util_through_importlib(tmp_path):
    (tmp_path / "bad.py").write_text("import importlib\n\n\ndef f(m):\n    return importlib.util.find_spec(m)\n")
    (tmp_path / "good.py").write_text("import importlib.util\n\n\ndef f(m):\n    return importlib.util.find_spec(m)\n")
    (tmp_path / "os_path.py").write_text("import os\n\n\ndef f(m):\n    return os.path.join(m, m)\n")
    found = missing_submodule_imports(sorted(tmp_path.glob("*.py")))
    assert [(p.name, m) for p, m in found] == [("bad.py", "importlib.util")]
