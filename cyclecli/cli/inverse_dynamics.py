"""``cyclecli inverse-dynamics``: joint moments of processed trials and the tracking targets."""

from __future__ import annotations

import click

from cyclecli.conventions import QUANTITY_UNITS, TRACKED_QUANTITIES


@click.command("inverse-dynamics")
@click.argument("processed", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Output folder (targets.parquet, emg_targets.parquet, subject_means.parquet, "
                   "<trial>.id.parquet per cycle, <trial>.id_timeseries.parquet per frame).")
@click.option("--emg-timing", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="EMG onset/offset CSV (group,onset_deg,onset_sd_deg,offset_deg,offset_sd_deg,status,source); "
                   "default: the package's Neptune et al. (1997) table.")
@click.option("--sd-floor", multiple=True, default=(), metavar="QUANTITY=VALUE",
              help="Minimum target SD of a quantity in its table unit (N, deg, N m), e.g. pedal_angle=1.0; "
                   "repeatable. Defaults: 1 N, 0.5 deg, 0.5 N m.")
def command(processed, out_dir, emg_timing, sd_floor):
    """Newton-Euler joint moments of PROCESSED trials (folders or *.timeseries.parquet / *.cycles.parquet files
    written by `cyclecli process`), per-subject mean curves and the group targets (mean and SD) that the
    optimiser tracks.
    """
    from cyclecli.cli._common import progress_bar
    from cyclecli.io.targets import resolve_processed_inputs
    from cyclecli.stages.inverse_dynamics import InverseDynamicsConfig, parse_sd_floor, run_inverse_dynamics

    parse_sd_floor(sd_floor)  # a bad entry is an error naming --sd-floor
    config = InverseDynamicsConfig(emg_timing=emg_timing, sd_floor=tuple(sd_floor))
    n_trials = len(resolve_processed_inputs(processed))
    with progress_bar("inverse dynamics", n_trials) as advance:
        run = run_inverse_dynamics(processed, out_dir=out_dir, config=config, on_trial=lambda _tid: advance())

    show(run)


def show(run, /, *, rename=None) -> None:
    """Show what :func:`cyclecli.stages.inverse_dynamics.run_inverse_dynamics` computed and wrote (``rename`` maps
    a written path to its final name; ``cyclecli run`` uses it).
    """
    from rich.table import Table

    from cyclecli.cli._common import console, say_wrote
    from cyclecli.inverse.ensemble import peak

    table = Table(title=f"targets: {run.n_subjects} subject(s), grid {run.crank_angle_deg.size} samples")
    for col in ("quantity", "peak", "at crank angle", "max SD", "floored"):
        table.add_column(col, justify="left" if col == "quantity" else "right")
    for q in TRACKED_QUANTITIES:
        value, angle = peak(run.target_mean[q], run.crank_angle_deg)
        unit = QUANTITY_UNITS[q]
        table.add_row(q, f"{value:.1f} {unit}", f"{angle:.1f} deg", f"{run.target_sd[q].max():.1f} {unit}",
                      str(run.n_floored[q]))
    console.print(table)
    cyc = Table(title="cycles per subject")
    for col in ("subject", "accepted", "whole cycles", "thigh m", "shank m", "foot m"):
        cyc.add_column(col, justify="left" if col == "subject" else "right")
    for sid, (acc, n) in run.cycles.items():
        seg = run.segment_lengths_m[sid]
        cyc.add_row(sid, str(acc), str(n), f"{seg['thigh']:.3f}", f"{seg['shank']:.3f}", f"{seg['foot']:.3f}")
    console.print(cyc)
    say_wrote(*map(rename or (lambda p: p), run.outputs))
