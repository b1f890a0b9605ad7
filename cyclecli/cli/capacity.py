"""``cyclecli capacity``: the model's moment capacity at the targets' mean kinematics, against the targets."""

from __future__ import annotations

from pathlib import Path

import click

from cyclecli.model.bikefit import BikeFitSource


@click.command("capacity")
@click.argument("targets_dir", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (capacity.parquet/.csv, capacity_muscles.parquet, capacity_shortfalls.csv, "
                   "capacity.png/.pdf).")
@click.option("--model", "model", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Model TOML file [default: the shipped model]; its muscle parameter set and data file are used.")
@click.option("--cadence-rpm", default=None, type=float,
              help="Cadence of the check [default: the cadence the targets record, as optimize rides it; 90 rpm for "
                   "the sample data].")
@click.option("--bike-fit", default=BikeFitSource.TARGETS.value, show_default=True,
              type=click.Choice([s.value for s in BikeFitSource]),
              help="Hip position and crank length: the targets' (what optimize rides) or the model file's.")
@click.option("--force", is_flag=True, help="Replace the files of an earlier run in the output folder.")
def command(targets_dir, out_dir, model, cadence_rpm, bike_fit, force):
    """Largest flexor and extensor moment of each joint over the crank cycle, beside the targets' joint moments
    and the moments that unweight the pedal; warns where the targets ask for more (docs/muscle-model.md).

    TARGETS_DIR is the output folder of `cyclecli inverse-dynamics`.
    """
    from cyclecli.stages.capacity import CapacityConfig, run_capacity

    config = CapacityConfig(model=model, cadence_rpm=cadence_rpm, bike_fit=BikeFitSource(bike_fit), force=force)
    show(run_capacity(targets_dir, out_dir=out_dir, config=config))


def show(result, /, *, rename=None) -> None:
    """Show what :func:`cyclecli.stages.capacity.run_capacity` found and wrote (``rename`` maps a written path to
    its final name; ``cyclecli run`` uses it).
    """
    from cyclecli.cli._common import say, say_wrote
    from cyclecli.stages.capacity import summary_lines

    for line in summary_lines(result):
        say(line)
    say_wrote(*map(rename or (lambda p: p), result.paths))
