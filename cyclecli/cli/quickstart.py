"""``cyclecli quickstart``: copy the shipped sample data, pipelines and documents into a folder and run the
quickstart pipeline there (works from a non-editable install: they are package data).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import click

from cyclecli.cli._common import say
from cyclecli.errors import UserInputError

PIPELINE = Path("pipelines") / "quickstart.toml"
"""The pipeline file inside the quickstart folder."""

_MAXEVL = re.compile(r"^maxevl\s*=\s*\d+\s*$", re.M)


def _copy_bundle(out_dir: Path, /) -> None:
    """Copy sample_data/, pipelines/ and docs/ into a new folder ``out_dir``, atomically (all or nothing)."""
    from cyclecli.resources import docs_dir, pipelines_dir, sample_data_dir

    tmp = out_dir.with_name(f".{out_dir.name}.quickstart-partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir(parents=True)
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")
        shutil.copytree(sample_data_dir(), tmp / "sample_data", ignore=ignore)
        shutil.copytree(pipelines_dir(), tmp / "pipelines", ignore=ignore)
        if docs_dir().is_dir():
            shutil.copytree(docs_dir(), tmp / "docs", ignore=ignore)
        if out_dir.exists():  # an empty folder made by the user
            out_dir.rmdir()
        tmp.replace(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _set_maxevl(pipeline: Path, maxevl: int, /) -> None:
    from cyclecli.io.atomic import write_text_atomic

    text = pipeline.read_text(encoding="utf-8")
    new, n = _MAXEVL.subn(f"maxevl = {int(maxevl)}", text)
    if n != 1:
        raise UserInputError("expected exactly one 'maxevl = N' line to change", path=pipeline, key="maxevl")
    if new != text:
        write_text_atomic(pipeline, new)


@click.command("quickstart")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to create (or a folder of an earlier quickstart, which is re-run: up-to-date stages are "
                   "skipped). Gets sample_data/, pipelines/, docs/ and the results in out/quickstart/.")
@click.option("--maxevl", type=click.IntRange(min=1), default=None,
              help="Evaluation budget per criterion written into the copied pipeline [default: the shipped "
                   "pipeline's, 3000: about 2.5 minutes per criterion on 2 cores].")
@click.option("--no-run", is_flag=True, default=False, help="Only copy the files; run later with `cyclecli run "
                                             "DIR/pipelines/quickstart.toml`.")
def command(out_dir, maxevl, no_run):
    """Copy the shipped sample data and the quickstart pipeline into a folder and run it.

    The six synthetic riders are processed, the tracking targets computed, J6 and J7 optimised with a small
    budget and Table 2 and Figures 3-5 written to DIR/out/quickstart/report/.
    """
    from cyclecli.claim import claim_folder
    from cyclecli.cli.run import command as run_command

    out_dir = Path(out_dir)
    # one quickstart per folder for the whole command (the pipeline then claims out/quickstart inside it as well)
    click.get_current_context().with_resource(claim_folder(out_dir, purpose="quickstart folder"))
    pipeline = out_dir / PIPELINE
    if pipeline.is_file():
        say(f"{out_dir} holds an earlier quickstart: re-using its files")
    elif out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise UserInputError("exists and is not an empty folder or an earlier quickstart folder; choose a new "
                             "folder", path=out_dir, key="--out")
    else:
        _copy_bundle(out_dir)
        say(f"copied the sample data, pipelines and documents to {out_dir}")
    if maxevl is not None:
        _set_maxevl(pipeline, maxevl)
    if no_run:
        say(f"run it with: cyclecli run {pipeline}")
        return
    ctx = click.get_current_context()
    ctx.invoke(run_command, pipeline_file=str(pipeline), force=False, only=None, dry_run=False)
    say(f"report: {out_dir / 'out' / 'quickstart' / 'report' / 'report.md'}")
