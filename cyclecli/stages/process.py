"""The ``process`` stage: raw trials -> processed time series and crank cycles (docs/design.md section 2).

Every trial is read and processed before anything is written, so a bad trial leaves no output behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from pathlib import Path

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.processing.filters import FilterConvention
from cyclecli.processing.process import ProcessConfig

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class ProcessStageConfig:
    """Settings of the stage (the options of ``cyclecli process``, keys of a pipeline's ``[process]`` table).

    Unset values (None) keep those of the ``[process]`` table of ``config_path``, or the defaults of
    :class:`cyclecli.processing.process.ProcessConfig`.

    Attributes
    ----------
    config_path : str, optional
        TOML file whose ``[process]`` table sets any ``ProcessConfig`` parameter.
    marker_cutoff_hz, encoder_cutoff_hz, force_cutoff_hz : float, optional
        Low-pass cutoffs of the markers, the crank/pedal encoders and the pedal forces, Hz.
    filter_convention : FilterConvention, optional
    n_points : int, optional
        Crank-angle grid points per revolution.
    max_deviation : float, optional
        Flag cycles whose cadence or mean power deviates from the trial mean by more than this fraction.
    max_gap_fill_s : float, optional
        Longest marker/analog gap filled by spline, s.
    skip_invalid : bool
        Skip (with a warning) trials whose metadata or data files cannot be read or validated.
    """

    config_path: str | None = dataclasses.field(default=None, metadata={"path": True})
    marker_cutoff_hz: float | None = None
    encoder_cutoff_hz: float | None = None
    force_cutoff_hz: float | None = None
    filter_convention: FilterConvention | None = None
    n_points: int | None = None
    max_deviation: float | None = None
    max_gap_fill_s: float | None = None
    skip_invalid: bool = False

    def processing(self) -> ProcessConfig:
        """The :class:`~cyclecli.processing.process.ProcessConfig` these settings give."""
        return build_config(
            self.config_path, marker_cutoff_hz=self.marker_cutoff_hz, encoder_cutoff_hz=self.encoder_cutoff_hz,
            force_cutoff_hz=self.force_cutoff_hz, n_points=self.n_points, max_gap_fill_s=self.max_gap_fill_s,
            filter_convention=self.filter_convention, max_cadence_deviation=self.max_deviation,
            max_power_deviation=self.max_deviation)


@dataclasses.dataclass(frozen=True, eq=False)
class ProcessResult:
    """What :func:`run_process` computed and wrote.

    Attributes
    ----------
    trials : tuple of (RawTrial, ProcessedTrialResult)
        Each trial as read and as processed, in input order.
    invalid : tuple of cyclecli.io.trial.SkippedFile
        Trial files skipped as invalid (``skip_invalid``).
    config : ProcessConfig
        The processing parameters used.
    paths : tuple of Path
        Files written (empty without ``out_dir``).
    out_dir : Path or None
    """

    trials: tuple
    invalid: tuple
    config: ProcessConfig
    paths: tuple
    out_dir: Path | None


def build_config(config_path=None, /, **overrides) -> ProcessConfig:
    """``ProcessConfig`` from the ``[process]`` table of a TOML file (if given) with non-None overrides applied.

    Other tables of the file (other stages' settings) are ignored; unknown keys inside ``[process]`` are errors.
    """
    from cyclecli.config import from_mapping, load_toml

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


def _no_progress(total: int, /):
    return contextlib.nullcontext(lambda n=1: None)


@claims_out_dir
def run_process(inputs, /, *, out_dir=None, config: ProcessStageConfig | None = None,
                processing: ProcessConfig | None = None, progress=None) -> ProcessResult:
    """Read, process and write raw trials.

    Parameters
    ----------
    inputs : sequence of path-like
        Trial metadata TOML files or folders of them (docs/data-formats.md).
    out_dir : path-like, optional
        Output folder of ``<trial_id>.timeseries.parquet`` and ``<trial_id>.cycles.parquet``; None: nothing is
        written.
    config : ProcessStageConfig, optional
        Default: ``ProcessStageConfig()``.
    processing : ProcessConfig, optional
        The processing parameters themselves, instead of those ``config`` gives.
    progress : callable, optional
        ``progress(n_trials)`` -> a context manager yielding ``advance()``, called after each trial.

    Returns
    -------
    ProcessResult

    Raises
    ------
    UserInputError
        Bad trial files or configuration; nothing is written then.
    """
    from cyclecli.io.processed import config_to_dict, write_processed
    from cyclecli.io.trial import read_trial, scan_trials
    from cyclecli.processing.process import process_trial

    config = ProcessStageConfig() if config is None else config
    skip_invalid = config.skip_invalid
    if out_dir is not None:
        out_dir = Path(out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise UserInputError("--out must be a folder", path=out_dir)
    cfg = config.processing() if processing is None else processing
    found = scan_trials([Path(p) for p in inputs], skip_invalid=skip_invalid)
    results, seen = [], {}
    with (progress or _no_progress)(len(found.trials)) as advance:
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
    written = []
    if out_dir is not None:
        params = config_to_dict(cfg)
        read = {f: h for raw, _ in results for f, h in raw.input_sha256.items()}
        inputs_record = found.to_dict(read)
        for raw, res in results:
            written += write_processed(res, out_dir, parameters=params, input_sha256=raw.input_sha256,
                                       events=raw.events, inputs=inputs_record)
    return ProcessResult(trials=tuple(results), invalid=tuple(found.invalid), config=cfg, paths=tuple(written),
                         out_dir=out_dir)
