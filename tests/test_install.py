"""Installable as a package: a non-editable wheel in a fresh venv outside the checkout runs
``cyclecli quickstart``; the --help texts name only documents the package contains; version and citation."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from click.testing import CliRunner
from conftest import PROJECT_ROOT

import cyclecli
from cyclecli.cli.main import COMMANDS, cli
from cyclecli.resources import docs_dir, pipelines_dir, sample_data_dir


def _help_texts() -> str:
    runner = CliRunner()
    texts = [runner.invoke(cli, ["--help"]).output]
    texts += [runner.invoke(cli, [name, "--help"]).output for name in COMMANDS]
    return "\n".join(texts)


def test_help_names_only_documents_the_package_ships():
    named = set(re.findall(r"docs/([\w.-]+\.md)", _help_texts()))
    assert named, "expected the help texts to name some documents"
    for doc in named:
        assert (docs_dir() / doc).is_file(), doc


def test_bundled_files_are_the_repository_folders():
    assert (sample_data_dir() / "S01_T1.toml").is_file() and (sample_data_dir() / "c3d" / "S01_T1.c3d").is_file()
    assert (pipelines_dir() / "quickstart.toml").is_file()
    assert sample_data_dir().resolve() == (PROJECT_ROOT / "sample_data").resolve()


def test_version_and_citation():
    import tomllib

    project = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]
    assert project["version"] == cyclecli.__version__
    cff = (PROJECT_ROOT / "CITATION.cff").read_text()
    assert f"version: {cyclecli.__version__}" in cff
    assert "10.1115/1.2797999" in cff and "Neptune" in cff and "cff-version: 1.2.0" in cff
    assert (PROJECT_ROOT / "LICENSE").is_file() and project["license"] == "MIT"
    r = CliRunner().invoke(cli, ["--version"])
    assert cyclecli.__version__ in r.output


def test_quickstart_copies_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "qs"
    r = CliRunner().invoke(cli, ["quickstart", "--out", str(out), "--no-run", "--maxevl", "25"])
    assert r.exit_code == 0, r.output
    assert (out / "sample_data" / "S06_T1.analog.csv").read_bytes() == \
        (PROJECT_ROOT / "sample_data" / "S06_T1.analog.csv").read_bytes()
    assert "maxevl = 25" in (out / "pipelines" / "quickstart.toml").read_text()
    assert (out / "docs" / "data-formats.md").is_file()
    assert not list(tmp_path.glob(".*partial"))
    other = tmp_path / "other"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    r = CliRunner().invoke(cli, ["quickstart", "--out", str(other), "--no-run"])
    assert r.exit_code == 2 and "not an empty folder" in r.output and "Traceback" not in r.output
    assert sorted(p.name for p in other.iterdir()) == ["mine.txt"]
    # an earlier quickstart folder is re-used, not overwritten
    r = CliRunner().invoke(cli, ["quickstart", "--out", str(out), "--no-run"])
    assert r.exit_code == 0 and "earlier quickstart" in r.output


def _run(cmd, **kw):
    """Run a subprocess to completion; subprocess.run kills and waits for it on any exception (Ctrl-C too)."""
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def _site_dirs() -> list[str]:
    """The running interpreter's site-packages folders (a venv's or the system's, whichever runs the tests)."""
    import site

    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE and Path(site.getusersitepackages()).is_dir():
        dirs.append(site.getusersitepackages())
    return dirs


def test_wheel_in_a_fresh_venv_runs_the_quickstart(tmp_path):
    """Build the wheel from a copy of the sources (offline: ``--no-build-isolation`` with the setuptools of the test
    extra), install it (no editable link) into a new venv outside the checkout and run ``cyclecli --help`` and
    ``cyclecli quickstart`` from it.

    The venv sees the running interpreter's dependencies through a ``.pth`` file that lists that interpreter's
    site-packages folders (``--system-site-packages`` would expose the *base* interpreter's when the tests run in
    a venv). Paths in a ``.pth`` file are added without processing the ``.pth`` files inside them, so the venv's
    start-up runs no editable-install path hook: it imports what a user's would, which the test checks.
    """
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", ".*")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(PROJECT_ROOT / name, src / name)
    for name in ("cyclecli", "sample_data", "pipelines", "docs"):
        shutil.copytree(PROJECT_ROOT / name, src / name, symlinks=True, ignore=ignore)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    r = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", "-w",
              str(tmp_path / "wheel"), str(src)], env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (wheel,) = (tmp_path / "wheel").glob("cyclecli-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for member in ("cyclecli/bundled/sample_data/S01_T1.toml", "cyclecli/bundled/sample_data/c3d/S01_T1.c3d",
                   "cyclecli/bundled/sample_data/emg_timing.csv", "cyclecli/bundled/pipelines/quickstart.toml",
                   "cyclecli/bundled/docs/data-formats.md", "cyclecli/model/data/muscles_neptune_hull_1998.json",
                   "cyclecli/data/emg_timing_neptune1997.csv"):
        assert member in names, member
    assert any(n.endswith("licenses/LICENSE") for n in names)

    venv = tmp_path / "venv"
    r = _run([sys.executable, "-m", "venv", str(venv)], env=env)
    assert r.returncode == 0, r.stderr
    py, exe = venv / "bin" / "python", venv / "bin" / "cyclecli"
    r = _run([str(py), "-c", "import site; print(site.getsitepackages()[0])"], env=env)
    (Path(r.stdout.strip()) / "cyclecli_test_dependencies.pth").write_text("\n".join(_site_dirs()) + "\n")
    r = _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--force-reinstall", str(wheel)],
             env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    # a user's start-up: no editable finder on the meta path, importlib.util not imported by a path hook
    r = _run([str(py), "-c", "import sys; print([type(f).__module__ for f in sys.meta_path]); "
              "print('importlib.util' in sys.modules)"], env=env, cwd=work)
    finders, util_loaded = r.stdout.split("\n")[:2]
    assert "__editable__" not in finders and util_loaded == "False", r.stdout + r.stderr
    r = _run([str(py), "-c", "import cyclecli; print(cyclecli.__file__)"], env=env, cwd=work)
    assert Path(r.stdout.strip()).is_relative_to(venv), r.stdout  # the wheel, not the checkout
    r = _run([str(exe), "--help"], env=env, cwd=work)
    assert r.returncode == 0 and "quickstart" in r.stdout and "inverse-dynamics" in r.stdout, r.stdout + r.stderr
    r = _run([str(exe), "--version"], env=env, cwd=work)
    assert r.returncode == 0 and cyclecli.__version__ in r.stdout
    r = _run([str(exe), "quickstart", "--out", str(work / "qs"), "--maxevl", "30"], env=env, cwd=work)
    assert r.returncode == 0, r.stdout + r.stderr
    report = work / "qs" / "out" / "quickstart" / "report"
    assert (report / "table2.csv").is_file() and (report / "report.md").is_file()
    assert "J6" in (report / "table2.csv").read_text() and "J7" in (report / "table2.csv").read_text()
    assert ".partial" not in r.stderr
