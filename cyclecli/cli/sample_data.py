"""``cyclecli sample-data``: generate the synthetic six-rider data set."""

from __future__ import annotations

from pathlib import Path

import click

from cyclecli.cli._common import final_path, progress_bar, say
from cyclecli.sampledata.writer import DEFAULT_SEED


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
    from cyclecli.stages.sample_data import SampleDataConfig, run_sample_data

    config = SampleDataConfig(seed=seed, n_subjects=n_subjects, duration_s=duration_s)
    with progress_bar("synthesising trials", total=n_subjects) as advance:
        done = run_sample_data(out_dir=out_dir, config=config, progress=advance)
    show(done)


def show(done, /, *, rename=None) -> None:
    """Say what :func:`cyclecli.stages.sample_data.run_sample_data` wrote (``rename`` maps a written path to its
    final name; ``cyclecli run`` uses it).
    """
    where = (rename or final_path)(done.out_dir)
    n, k = len(done.paths), done.n_subjects
    say(f"wrote {n} files ({k} trials, CSV and C3D, truth) to {where}",
        markup=f"[green]wrote[/green] {n} files ({k} trials, CSV and C3D, truth) to {where}")
