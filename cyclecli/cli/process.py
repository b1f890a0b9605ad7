"""``cyclecli process``: raw trials -> processed time series and crank cycles (docs/design.md section 2)."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import click

from cyclecli.cli._common import console, progress_bar, say_wrote
from cyclecli.errors import UserInputError
from cyclecli.processing.filters import FilterConvention

log = logging.getLogger(__name__)


def build_config(config_path=None, /, **overrides):
    """``ProcessConfig`` from the ``[process]`` table of a TOML file (if given) with non-None overrides applied.

    Other tables of the file (other stages' settings) are ignored; unknown keys inside ``[process]`` are errors.
    """
    from cyclecli.config import from_mapping, load_toml
    from cyclecli.processing.process import ProcessConfig

    table = {}
    if config_path is not None:
        doc = load_toml(config_path)
        if "process" not in doc:
            raise UserInputError("no [process] table", path=config_path, key="process")
        table = doc["process"]
    try:
        cfg = from_mapping(ProcessConfig, table, source=config_path, section="process")
        changes = {k: v for k, v in overrides.items() if v is not None}
        return dataclasses.replace(cfg, **changes) if changes else cfg
    except UserInputError as exc:
        if exc.path is None and config_path is not None:
            raise UserInputError(exc.detail, path=config_path, key=exc.key) from None
        raise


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
@click.option("--skip-invalid", is_flag=True,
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
    from cyclecli.io.processed import config_to_dict, write_processed
    from cyclecli.io.trial import read_trial, scan_trials
    from cyclecli.processing.process import process_trial

    if out_dir.exists() and not out_dir.is_dir():
        raise UserInputError("--out must be a folder", path=out_dir)
    cfg = build_config(
        config_path, marker_cutoff_hz=marker_cutoff_hz, encoder_cutoff_hz=encoder_cutoff_hz,
        force_cutoff_hz=force_cutoff_hz, n_points=n_points, max_gap_fill_s=max_gap_fill_s,
        filter_convention=None if filter_convention is None else FilterConvention(filter_convention),
        max_cadence_deviation=max_deviation, max_power_deviation=max_deviation)
    found = scan_trials(inputs, skip_invalid=skip_invalid)
    results, seen = [], {}
    with progress_bar("process", total=len(found.trials)) as advance:
        for path in found.trials:
            try:
                raw = read_trial(path, checks=cfg.checks)
            except UserInputError as exc:
                if not skip_invalid:
                    raise
                log.warning("skipping trial that cannot be read (--skip-invalid): %s", exc)
                found = found.with_invalid(path, str(exc))
                advance()
                continue
            tid = raw.info.trial_id
            if tid in seen:
                raise UserInputError(f"trial_id '{tid}' also used by {seen[tid]}; output names would collide",
                                     path=path, key="trial.trial_id")
            seen[tid] = path
            results.append((raw, process_trial(raw, config=cfg)))
            advance()
    if not results:
        first = found.invalid[0]
        raise UserInputError(f"no trial could be read; {len(found.invalid)} skipped as invalid, the first: "
                             f"{first.reason}", path=first.path)
    params = config_to_dict(cfg)
    read = {f: h for raw, _ in results for f, h in raw.input_sha256.items()}
    inputs_record = found.to_dict(read)
    written = []
    for raw, res in results:
        written += write_processed(res, out_dir, parameters=params, input_sha256=raw.input_sha256,
                                   events=raw.events, inputs=inputs_record)
    _summary(results, found.invalid)
    say_wrote(*written)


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
