"""``cyclecli process``: raw trials -> processed time series and crank cycles (docs/design.md section 2)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from cyclecli.cli._common import console, progress_bar, say_wrote
from cyclecli.processing.filters import FilterConvention

log = logging.getLogger(__name__)


@click.command("process")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", "-o", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder for <trial_id>.timeseries.parquet and <trial_id>.cycles.parquet.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              help="TOML file whose [process] table sets any ProcessConfig parameter.")
@click.option("--marker-cutoff-hz", type=float, help="Marker low-pass cutoff [default 9].")
@click.option("--encoder-cutoff-hz", type=float, help="Crank/pedal encoder low-pass cutoff [default 20].")
@click.option("--force-cutoff-hz", type=float, help="Pedal force low-pass cutoff [default 20].")
@click.option("--filter-convention", type=click.Choice([c.value for c in FilterConvention]),
              help="winter: 2nd-order forward-backward, -3 dB at the cutoff [default]; design_twice: 4th-order "
                   "design run forward and backward.")
@click.option("--n-points", type=int, help="Crank-angle grid points per revolution [default 100].")
@click.option("--max-deviation", type=float,
              help="Flag cycles whose cadence or mean power deviates from the trial mean by more than this "
                   "fraction [default 0.10].")
@click.option("--max-gap-fill-s", type=float, help="Longest marker/analog gap filled by spline, s [default 0.1].")
@click.option("--skip-invalid", is_flag=True, default=False,
              help="Skip (with a warning) trials whose metadata TOML or data files cannot be read or validated, "
                   "instead of stopping with an error; the summary table and the output metadata list them.")
def command(inputs, out_dir, config_path, marker_cutoff_hz, encoder_cutoff_hz, force_cutoff_hz, filter_convention,
            n_points, max_deviation, max_gap_fill_s, skip_invalid):
    """Filter, differentiate and cut raw trials into crank cycles.

    INPUTS are trial metadata TOML files (docs/data-formats.md) or folders of them. Every trial is read and
    processed before anything is written, so a bad trial leaves no output behind. In a folder, every *.toml
    with a [trial] table is a trial; a *.toml that is not valid TOML or whose metadata fail validation is an
    error (the file and line) unless --skip-invalid. The output metadata record the files read, ignored and
    skipped, and why.
    """
    from cyclecli.stages.process import ProcessStageConfig, run_process

    config = ProcessStageConfig(
        config_path=None if config_path is None else str(config_path), marker_cutoff_hz=marker_cutoff_hz,
        encoder_cutoff_hz=encoder_cutoff_hz, force_cutoff_hz=force_cutoff_hz,
        filter_convention=None if filter_convention is None else FilterConvention(filter_convention),
        n_points=n_points, max_deviation=max_deviation, max_gap_fill_s=max_gap_fill_s, skip_invalid=skip_invalid)
    done = run_process(inputs, out_dir=out_dir, config=config,
                       progress=lambda total: progress_bar("process", total=total))
    show(done)


def show(done, /, *, rename=None) -> None:
    """Show what :func:`cyclecli.stages.process.run_process` did: the summary table and the files written
    (``rename`` maps a written path to its final name; ``cyclecli run`` uses it).
    """
    _summary(done.trials, done.invalid)
    say_wrote(*map(rename or (lambda p: p), done.paths))


def _summary(results, invalid=()) -> None:
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="processed trials", show_lines=False)
    # rejected = outside the cadence / power tolerance (a cycle can be both)
    for col in ("trial", "cycles", "accepted", "rej. cadence", "rej. power", "rpm", "W", "hip range x/y mm"):
        table.add_column(col, justify="right" if col != "trial" else "left")
    for _, res in results:
        s = res.summary()
        table.add_row(res.info.trial_id, str(s["n_cycles"]), str(s["n_accepted"]), str(s["n_rejected_cadence"]),
                      str(s["n_rejected_power"]), f"{s['mean_cadence_rpm']:.1f}", f"{s['mean_power_W']:.1f}",
                      f"{1e3 * s['hip_joint_centre_range_m']['x']:.1f} / "
                      f"{1e3 * s['hip_joint_centre_range_m']['y']:.1f}")
    for f in invalid:
        table.add_row(f"[yellow]{escape(Path(f.path).name)}[/yellow]", "[yellow]SKIPPED[/yellow]",
                      *[""] * 6)
    if invalid:
        table.caption = f"{len(invalid)} invalid trial file(s) skipped (--skip-invalid), listed below"
    console.print(table)
    for f in invalid:
        console.print(f"[yellow]skipped[/yellow] {escape(f.path)}: {escape(f.reason)}", soft_wrap=True)
