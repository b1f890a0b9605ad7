"""The ``sample-data`` stage: the synthetic six-rider data set (docs/sample-data.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.sampledata.writer import DEFAULT_SEED


@dataclasses.dataclass(frozen=True)
class SampleDataConfig:
    """Settings of the stage (the options of ``cyclecli sample-data``, keys of a pipeline's ``[sample_data]``).

    Attributes
    ----------
    seed : int
        Random seed (>= 0); the output depends only on it.
    n_subjects : int
        Number of riders, 1 to 99.
    duration_s : float
        Trial duration, 2 to 600 s.
    """

    seed: int = DEFAULT_SEED
    n_subjects: int = 6
    duration_s: float = 10.0

    def __post_init__(self):
        if self.seed < 0:
            raise UserInputError(f"expected a non-negative integer, found {self.seed}", key="--seed")
        if not 1 <= self.n_subjects <= 99:
            raise UserInputError(f"expected 1 to 99 riders, found {self.n_subjects}", key="--n-subjects")
        if not 2.0 <= self.duration_s <= 600.0:
            raise UserInputError(f"expected a duration of 2 to 600 s (at least a few revolutions), found "
                                 f"{self.duration_s}", key="--duration-s")


@dataclasses.dataclass(frozen=True)
class SampleDataResult:
    """What :func:`run_sample_data` wrote.

    Attributes
    ----------
    paths : tuple of Path
    n_subjects : int
    out_dir : Path
    """

    paths: tuple
    n_subjects: int
    out_dir: Path


@claims_out_dir
def run_sample_data(inputs=None, /, *, out_dir, config: SampleDataConfig | None = None,
                    progress=None) -> SampleDataResult:
    """Generate synthetic raw trials (CSV and C3D), ground truth and EMG timing into ``out_dir``.

    Parameters
    ----------
    inputs : None
        The stage has no inputs (the signature is that of every stage).
    out_dir : path-like
        Output folder (created if needed).
    config : SampleDataConfig, optional
    progress : callable, optional
        Called after each rider.

    Returns
    -------
    SampleDataResult
    """
    from cyclecli.sampledata.writer import generate_sample_data

    config = SampleDataConfig() if config is None else config
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserInputError("exists and is not a folder", path=out_dir, key="--out")
    written = generate_sample_data(out_dir, seed=config.seed, n_subjects=config.n_subjects,
                                   duration_s=config.duration_s, progress=progress)
    return SampleDataResult(paths=tuple(written), n_subjects=config.n_subjects, out_dir=out_dir)
