"""``cyclecli sample-data``: generate the synthetic six-rider data set."""

from __future__ import annotations

from pathlib import Path

import click

from cyclecli.cli._common import final_path, progress_bar, say
from cyclecli.errors import UserInputError
from cyclecli.sampledata.writer import DEFAULT_SEED, generate_sample_data


@click.command(name="sample-data")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (created if needed).")
@click.option("--seed", type=int, default=DEFAULT_SEED, show_default=True,
              help="Random seed; the output depends only on it.")
@click.option("--n-subjects", type=int, default=6, show_default=True, help="Number of riders.")
@click.option("--duration-s", type=float, default=10.0, show_default=True, help="Trial duration in seconds.")
def command(out_dir: Path, seed: int, n_subjects: int, duration_s: float):
    """Generate synthetic raw trials (CSV and C3D), ground truth and EMG timing.

    Six riders with the cohort of Neptune & Hull (1998) at 90 rpm and 225 W; see docs/sample-data.md.
    """
    if seed < 0:
        raise UserInputError(f"expected a non-negative integer, found {seed}", key="--seed")
    if not 1 <= n_subjects <= 99:
        raise UserInputError(f"expected 1 to 99 riders, found {n_subjects}", key="--n-subjects")
    if not 2.0 <= duration_s <= 600.0:
        raise UserInputError(f"expected a duration of 2 to 600 s (at least a few revolutions), found {duration_s}",
                             key="--duration-s")
    if out_dir.exists() and not out_dir.is_dir():
        raise UserInputError("exists and is not a folder", path=out_dir, key="--out")
    with progress_bar("synthesising trials", total=n_subjects) as advance:
        written = generate_sample_data(out_dir, seed=seed, n_subjects=n_subjects, duration_s=duration_s,
                                       progress=advance)
    where = final_path(out_dir)
    say(f"wrote {len(written)} files ({n_subjects} trials, CSV and C3D, truth) to {where}",
        markup=f"[green]wrote[/green] {len(written)} files ({n_subjects} trials, CSV and C3D, truth) to {where}")
