"""``cyclecli run``: run a pipeline file's stages in order, skipping up-to-date ones."""

from __future__ import annotations

import importlib
from pathlib import Path

import click

from cyclecli.cli._common import say

PRESENTERS = {
    "sample_data": "cyclecli.cli.sample_data",
    "process": "cyclecli.cli.process",
    "inverse_dynamics": "cyclecli.cli.inverse_dynamics",
    "capacity": "cyclecli.cli.capacity",
    "optimize": "cyclecli.cli.optimize",
    "report": "cyclecli.cli.report",
}
"""Stage name -> the command module whose ``show(result, rename=...)`` prints what the stage did."""


def _progress(stage_name: str, config, /):
    """What a serial pipeline run shows while a stage works: the optimiser's temperatures (as `cyclecli optimize`)."""
    import contextlib

    if stage_name == "optimize":
        from cyclecli.cli.optimize import progress_view

        return progress_view(config)
    return contextlib.nullcontext()


def _renamer(output_dir):
    """Path in the stage's ``<output>.partial`` folder -> the same path under ``<output>`` (where it is now)."""
    from cyclecli.pipeline.runner import partial_dir

    out = Path(output_dir)
    partial = partial_dir(out)

    def rename(p):
        p = Path(p)
        try:
            return out / p.relative_to(partial)
        except ValueError:
            return p

    return rename


@click.command("run")
@click.argument("pipeline_file", type=click.Path(dir_okay=False, path_type=str))
@click.option("--force", is_flag=True, default=False, help="Re-run the (selected) stages even if they are up to date.")
@click.option("--only", "only", default=None, metavar="STAGE",
              help="Run only this stage (sample_data, process, inverse_dynamics, optimize, optimize.J7, report).")
@click.option("--dry-run", is_flag=True, default=False, help="Only list the stages that would run, and why.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run independent stages (each optimisation...) as tasks of a Dask cluster: tcp://HOST:8786 of a "
                   "running `dask scheduler`, or 'local' for a LocalCluster on this machine [default: serially, "
                   "in this process]. Needs pip install 'cyclecli[dask]'.")
@click.option("--local-workers", type=click.IntRange(min=1), default=None,
              help="Worker processes of --scheduler local [default: one per core].")
def command(pipeline_file, force, only, dry_run, scheduler, local_workers):
    """Run the stages of PIPELINE_FILE (see docs/pipelines.md), skipping those whose inputs and parameters have
    not changed since their last run.
    """
    import time

    from cyclecli.pipeline.schema import load_pipeline
    from cyclecli.pipeline.stages import run_pipeline

    pipeline = load_pipeline(pipeline_file)
    if not dry_run:  # claimed before anything is said or logged: a refused run adds nothing to a shared log file
        from cyclecli.claim import claim_folder

        click.get_current_context().with_resource(claim_folder(pipeline.output_dir, purpose="pipeline output folder"))
    say(f"pipeline {pipeline.info.name}: output in {pipeline.output_dir}",
        markup=f"[bold]pipeline[/bold] {pipeline.info.name}: output in {pipeline.output_dir}")
    t0 = time.perf_counter()

    current = {"key": None}
    if local_workers is not None and scheduler != "local":
        from cyclecli.errors import UserInputError

        raise UserInputError("--local-workers goes with --scheduler local", key="local_workers")

    def on_event(event, stage, index, total, detail):
        current["key"] = stage.key if event == "start" else None
        tag = f"[{index}/{total}] {stage.key}"
        if event == "skip":
            say(f"{tag}: up to date, skipped", markup=f"[dim]{tag}: up to date, skipped[/dim]")
        elif event == "start":
            say(f"{tag}: running ({detail})", markup=f"[bold cyan]{tag}[/bold cyan]: running ({detail})")
        elif event == "result" and stage.name in PRESENTERS:
            importlib.import_module(PRESENTERS[stage.name]).show(detail, rename=_renamer(stage.output_dir))
        elif event == "done":
            say(f"{tag}: done in {detail}", markup=f"[green]{tag}: done in {detail}[/green]")
        elif event == "would run":
            say(f"{tag}: would run ({detail})", markup=f"[cyan]{tag}: would run ({detail})[/cyan]")

    try:
        outcomes = run_pipeline(pipeline, force=force, only=only, on_event=on_event, dry_run=dry_run,
                                scheduler=scheduler, local_workers=local_workers, progress=_progress)
    except Exception:
        where = f" in stage '{current['key']}'" if current["key"] else ""
        say(f"pipeline stopped{where}: outputs of the finished stages are kept; fix the problem and re-run to "
            "continue", markup=f"[red]pipeline stopped{where}[/red]: outputs of the finished stages are kept; fix "
            "the problem and re-run to continue")
        raise
    if dry_run:
        n = sum(o.status == "would run" for o in outcomes)
        say(f"{pipeline.info.name} (dry run): {n} stage(s) would run, {len(outcomes) - n} up to date")
        return
    ran = sum(o.status == "ran" for o in outcomes)
    skipped = sum(o.status == "skipped" for o in outcomes)
    say(f"{pipeline.info.name}: {ran} stage(s) run, {skipped} up to date, {time.perf_counter() - t0:.1f} s; "
        f"outputs in {pipeline.output_dir}")
