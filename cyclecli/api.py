"""The Python API: the study's stages for notebooks and scripts (docs/python-api.md).

Each function runs one stage exactly as its ``cyclecli`` command does (it calls the same ``run_<stage>`` of
:mod:`cyclecli.stages`) and returns a small frozen result record holding pandas DataFrames, so a notebook never
has to re-read the files::

    from cyclecli import api
    proc = api.process("sample_data/", out_dir="work/processed")
    proc.summary                       # one row per trial
    ids = api.inverse_dynamics(proc, out_dir="work/targets")
    ids.targets                        # the tracking targets (mean and SD per quantity and crank angle)

Inputs are paths (as on the command line) or the records returned by the previous stage. ``out_dir`` is where
the stage writes the same files as its command; stages whose outputs are read by a later stage (``process``,
``inverse_dynamics``, ``optimize``) need it only when their record is passed on. ``simulate`` works in memory
when ``out_dir`` is omitted. User errors raise :class:`cyclecli.errors.UserInputError`, as in the CLI.

Nothing here configures logging or prints: progress is reported through the optional ``progress`` callbacks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cyclecli.errors import UserInputError
from cyclecli.resources import example_excitations, sample_data_dir

__all__ = ["sample_data_dir", "example_excitations", "ProcessOutput", "InverseDynamicsOutput", "SimulateOutput",
           "OptimizeOutput", "ReportResult", "CapacityOutput", "process", "inverse_dynamics", "simulate", "capacity",
           "optimize", "report"]


@dataclasses.dataclass(frozen=True, eq=False)
class ProcessOutput:
    """What :func:`process` computed (and wrote, when ``out_dir`` was given).

    Attributes
    ----------
    summary : pandas.DataFrame
        One row per trial: ``trial_id``, ``subject_id``, ``n_cycles``, ``n_accepted``, ``n_rejected_cadence``,
        ``n_rejected_power``, ``mean_cadence_rpm``, ``mean_power_W``.
    timeseries : dict of str -> pandas.DataFrame
        Trial id -> the processed time series (the columns of ``<trial_id>.timeseries.parquet``; SI units).
    cycles : dict of str -> pandas.DataFrame
        Trial id -> the crank cycles on the crank-angle grid (the columns of ``<trial_id>.cycles.parquet``).
    out_dir : Path or None
        The folder written, or None.
    paths : tuple of Path
        The files written.
    """

    summary: pd.DataFrame
    timeseries: dict
    cycles: dict
    out_dir: Path | None
    paths: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class InverseDynamicsOutput:
    """What :func:`inverse_dynamics` computed and wrote.

    Attributes
    ----------
    targets : pandas.DataFrame
        ``targets.parquet`` (long format): ``quantity``, ``crank_angle_deg``, ``mean``, ``sd``, ``n_subjects``,
        ``units`` for the seven tracked quantities (N, deg, N m).
    subject_means : pandas.DataFrame
        ``subject_means.parquet``: each subject's mean curves.
    n_subjects : int
    out_dir : Path
        The targets folder (the ``targets`` input of :func:`optimize` and :func:`report`).
    paths : tuple of Path
    """

    targets: pd.DataFrame
    subject_means: pd.DataFrame
    n_subjects: int
    out_dir: Path
    paths: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class SimulateOutput:
    """What :func:`simulate` computed.

    Attributes
    ----------
    last_revolution : pandas.DataFrame
        The last revolution on the crank-angle grid (the columns of ``last_revolution.parquet``).
    history : pandas.DataFrame
        The state history, one row per integration step (``state_history.parquet``).
    revolutions : pandas.DataFrame
        ``revolution``, ``cadence_rpm``, ``mean_power_W`` of every revolution.
    status : str
        ``"ok"``, ``"stalled"`` or ``"failed"``.
    result : cyclecli.model.simulate.SimulationResult
        The raw arrays.
    out_dir : Path or None
    paths : tuple of Path
    """

    last_revolution: pd.DataFrame
    history: pd.DataFrame
    revolutions: pd.DataFrame
    status: str
    result: Any
    out_dir: Path | None
    paths: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class OptimizeOutput:
    """What :func:`optimize` found and wrote.

    Attributes
    ----------
    criterion : str
    j : float
        Criterion value at the optimum (without penalties).
    status : str
        ``converged``, ``maxevl`` or ``stopped``.
    n_eval : int
    cadence_rpm : float
        Mean cadence of the last simulated revolution.
    excitations : cyclecli.model.excitation.ExcitationPattern
        The optimal excitations (pass them to :func:`simulate`).
    tracking : pandas.DataFrame
        ``tracking.parquet``: quantity, crank_angle_deg, simulated, target_mean, target_sd, unit.
    rms_errors : pandas.DataFrame
        ``rms_errors.csv``: quantity, rms, unit (the rows of Table 2).
    result : cyclecli.optimize.run.OptimizationResult
    out_dir : Path
        The result folder (an input of :func:`report`).
    paths : tuple of Path
    """

    criterion: str
    j: float
    status: str
    n_eval: int
    cadence_rpm: float
    excitations: Any
    tracking: pd.DataFrame
    rms_errors: pd.DataFrame
    result: Any
    out_dir: Path
    paths: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class CapacityOutput:
    """What :func:`capacity` computed and wrote.

    Attributes
    ----------
    joints : pandas.DataFrame
        Per joint and crank angle: capacities (isometric, at the cycle's velocity), passive, unweighting and
        pedal-force moments, the subjects' mean and SD (N m, positive in extension).
    muscles : pandas.DataFrame
        Per muscle and crank angle: lengths, velocities, moment arms, fibre lengths and forces.
    pedal : pandas.DataFrame
        Per crank angle: the largest upward pedal force of any activation pattern, the subjects' Fy.
    shortfalls : pandas.DataFrame
        Where a demand lies beyond the capacity, with the limiting muscles.
    out_dir : Path
    paths : tuple of Path
    """

    joints: pd.DataFrame
    muscles: pd.DataFrame
    pedal: pd.DataFrame
    shortfalls: pd.DataFrame
    out_dir: Path
    paths: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class ReportResult:
    """What :func:`report` wrote.

    Attributes
    ----------
    table2 : pandas.DataFrame
        Table 2 of Neptune & Hull (1998) in physical units (deg, N, N m): one row per quantity and one sub-total
        per unit (index), one column per criterion; no total across units.
    table2_normalised : pandas.DataFrame
        The normalised forms, MultiIndex (form, quantity) with form ``pct_of_range`` (percent of the subjects'
        mean-curve range; EMG in percent of 360 deg) or ``sd_units`` (inter-subject SDs), each with its total.
    muscle_work_J : pandas.DataFrame
        Positive and negative work per revolution of each muscle for the muscle-level criterion (may be empty).
    out_dir : Path
    paths : tuple of Path
    """

    table2: pd.DataFrame
    table2_normalised: pd.DataFrame
    muscle_work_J: pd.DataFrame
    out_dir: Path
    paths: tuple


def _as_paths(inputs, /) -> list[Path]:
    if isinstance(inputs, (str, Path)):
        return [Path(inputs)]
    return [Path(p) for p in inputs]


def process(trials, /, *, out_dir=None, config=None, **overrides) -> ProcessOutput:
    """Filter, differentiate and cut raw trials into crank cycles (``cyclecli process``).

    Parameters
    ----------
    trials : path-like or sequence of path-like
        Trial metadata TOML files or folders of them (docs/data-formats.md).
    out_dir : path-like, optional
        Write ``<trial_id>.timeseries.parquet`` and ``<trial_id>.cycles.parquet`` here (needed to pass the result
        on to :func:`inverse_dynamics`). Without it nothing is written.
    config : path-like or cyclecli.processing.process.ProcessConfig, optional
        A TOML file with a ``[process]`` table, or the configuration itself.
    **overrides
        ``ProcessConfig`` fields, e.g. ``marker_cutoff_hz=6.0`` (None values are ignored).

    Returns
    -------
    ProcessOutput

    Raises
    ------
    UserInputError
        Bad trial files or configuration; nothing is written then.
    """
    from cyclecli.io.processed import processed_frames
    from cyclecli.processing.process import ProcessConfig
    from cyclecli.stages.process import ProcessStageConfig, build_config, run_process

    if isinstance(config, ProcessConfig):
        cfg = dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None})
    else:
        cfg = build_config(config, **overrides)
    done = run_process(_as_paths(trials), out_dir=out_dir, config=ProcessStageConfig(), processing=cfg)
    rows, timeseries, cycles = [], {}, {}
    for _raw, res in done.trials:
        s = res.summary()
        rows.append({"trial_id": res.info.trial_id, "subject_id": res.info.subject_id,
                     **{k: s[k] for k in ("n_cycles", "n_accepted", "n_rejected_cadence", "n_rejected_power",
                                          "mean_cadence_rpm", "mean_power_W")}})
        timeseries[res.info.trial_id], cycles[res.info.trial_id] = processed_frames(res)
    return ProcessOutput(summary=pd.DataFrame(rows), timeseries=timeseries, cycles=cycles,
                         out_dir=None if out_dir is None else Path(out_dir), paths=done.paths)


def inverse_dynamics(processed, /, *, out_dir, emg_timing=None, sd_floor: dict | None = None,
                     on_trial: Callable[[str], None] | None = None) -> InverseDynamicsOutput:
    """Newton-Euler joint moments and the tracking targets (``cyclecli inverse-dynamics``).

    Parameters
    ----------
    processed : ProcessOutput, path-like or sequence of path-like
        The result of :func:`process` (written with ``out_dir``) or processed folders / files.
    out_dir : path-like
        Output folder (targets.parquet, emg_targets.parquet, subject_means.parquet, per-trial tables).
    emg_timing : path-like, optional
        EMG onset/offset CSV; default the package's Neptune et al. (1997) table.
    sd_floor : dict, optional
        Quantity -> minimum target SD in N, deg or N m.
    on_trial : callable, optional
        Called with each trial id when it is done.

    Returns
    -------
    InverseDynamicsOutput
    """
    from cyclecli.io.targets import read_subject_means
    from cyclecli.stages.inverse_dynamics import InverseDynamicsConfig, run_inverse_dynamics

    if isinstance(processed, ProcessOutput):
        if processed.out_dir is None:
            raise UserInputError("the processed trials were not written: call api.process(..., out_dir=...)",
                                 key="processed")
        inputs = [processed.out_dir]
    else:
        inputs = _as_paths(processed)
    config = InverseDynamicsConfig(emg_timing=None if emg_timing is None else str(emg_timing),
                                   sd_floor=tuple(f"{q}={float(v)!r}" for q, v in (sd_floor or {}).items()))
    run = run_inverse_dynamics(inputs, out_dir=out_dir, config=config, on_trial=on_trial)
    out = Path(out_dir)
    targets = pd.read_parquet(out / "targets.parquet")
    means = read_subject_means(out / "subject_means.parquet")
    return InverseDynamicsOutput(targets=targets, subject_means=means, n_subjects=run.n_subjects, out_dir=out,
                                 paths=tuple(run.outputs))


def _pattern(excitations, /):
    from cyclecli.io.excitations import excitations_from_mapping, read_excitations
    from cyclecli.model.excitation import ExcitationPattern

    if isinstance(excitations, ExcitationPattern):
        return excitations, None
    if isinstance(excitations, OptimizeOutput):
        return excitations.excitations, excitations.out_dir / "excitations.toml"
    if isinstance(excitations, (str, Path)):
        return read_excitations(excitations), Path(excitations)
    if isinstance(excitations, dict):
        return excitations_from_mapping(excitations), None
    return ExcitationPattern.from_vector(np.asarray(excitations, dtype=float)), None


def simulate(excitations, /, *, model=None, revolutions: int = 4, integrator: str | None = None,
             out_dir=None, bike_fit_from=None, conditions_from=None) -> SimulateOutput:
    """Run the forward-dynamic bicycle-rider model (``cyclecli simulate``).

    Parameters
    ----------
    excitations : path-like, ExcitationPattern, OptimizeOutput, dict or array_like (27,)
        An excitation TOML file, a pattern, an optimisation result (its optimal excitations), the
        ``{"excitations": {GROUP: {...}}}`` mapping of the TOML format, or the optimiser's parameter vector.
    model : path-like or BicycleRiderModel, optional
        Default: the shipped Neptune & Hull (1998) model.
    revolutions : int
        Crank revolutions; the last one is reported on the crank-angle grid.
    integrator : {"rk4", "etdrk4", "ros2", "radau"}, optional
        Default: the model file's.
    out_dir : path-like, optional
        Also write the files of ``cyclecli simulate`` here.
    bike_fit_from, conditions_from : path-like, optional
        A targets folder or an optimize result folder whose bike fit / cadence and brake power the model rides
        (``--bike-fit-from``, ``--conditions-from``; default the model file's).

    Returns
    -------
    SimulateOutput
    """
    from cyclecli.io.simulation import history_frame, last_revolution_frame
    from cyclecli.model.model import BicycleRiderModel, Integrator, load_model
    from cyclecli.stages.simulate import SimulateConfig, run_simulate

    pattern, pattern_path = _pattern(excitations)
    mdl = model if isinstance(model, BicycleRiderModel) else load_model(model)
    config = SimulateConfig(revolutions=revolutions, integrator=None if integrator is None else Integrator(integrator),
                            bike_fit_from=None if bike_fit_from is None else str(bike_fit_from),
                            conditions_from=None if conditions_from is None else str(conditions_from))
    done = run_simulate(pattern if pattern_path is None else pattern_path, out_dir=out_dir, config=config, model=mdl)
    result = done.result
    revs = pd.DataFrame({"revolution": np.arange(1, result.cadence_rpm_per_revolution.size + 1),
                         "cadence_rpm": result.cadence_rpm_per_revolution,
                         "mean_power_W": result.mean_power_W_per_revolution})
    last = last_revolution_frame(result) if result.last_revolution else pd.DataFrame()
    return SimulateOutput(last_revolution=last, history=history_frame(result), revolutions=revs,
                          status=result.status, result=result, out_dir=None if out_dir is None else Path(out_dir),
                          paths=done.paths)


def _targets_dir(targets, /) -> Path:
    if isinstance(targets, InverseDynamicsOutput):
        return targets.out_dir
    return Path(targets)


def capacity(targets, /, *, out_dir, model=None, cadence_rpm: float | None = None, bike_fit: str = "targets",
             force: bool = False) -> CapacityOutput:
    """The model's moment capacity at the targets' mean kinematics (``cyclecli capacity``, docs/muscle-model.md
    section 4).

    Parameters
    ----------
    targets : InverseDynamicsOutput or path-like
    out_dir : path-like
    model : path-like, optional
        Model TOML file (default: the shipped model).
    cadence_rpm : float, optional
        Default: the optimiser's target cadence (90 rpm).
    bike_fit : {"targets", "model"}
    force : bool
        Replace the files of an earlier run in ``out_dir``.

    Returns
    -------
    CapacityOutput
    """
    from cyclecli.model.bikefit import BikeFitSource
    from cyclecli.stages.capacity import CapacityConfig, run_capacity

    try:
        source = BikeFitSource(bike_fit)
    except ValueError:
        raise UserInputError(f"expected 'targets' or 'model', found {bike_fit!r}", key="bike_fit") from None
    config = CapacityConfig(model=None if model is None else str(model), cadence_rpm=cadence_rpm, bike_fit=source,
                            force=force)
    r = run_capacity(_targets_dir(targets), out_dir=out_dir, config=config)
    return CapacityOutput(joints=r.joints, muscles=r.muscles, pedal=r.pedal, shortfalls=r.shortfalls,
                          out_dir=r.out_dir, paths=r.paths)


def optimize(targets, /, *, out_dir, criterion: str = "J7", maxevl: int | None = None, seed: int = 0,
             workers: int | None = None, config=None, resume: bool = False,
             progress: Callable[[Any], None] | None = None, method: str | None = None) -> OptimizeOutput:
    """Anneal (or CMA-ES) the 27 excitation parameters to track the targets (``cyclecli optimize``).

    Parameters
    ----------
    targets : InverseDynamicsOutput or path-like
        The targets folder of :func:`inverse_dynamics`.
    out_dir : path-like
        Result folder (excitations.toml, tracking.parquet, rms_errors.csv, result.json, simulation.parquet,
        checkpoint.json).
    criterion : str
        ``J1``..``J7`` (Neptune & Hull 1998, eqs. 5-12) or a criterion TOML file.
    maxevl : int, optional
        Evaluation budget (default: the configuration's, 20000).
    seed : int
        Seed of the annealer.
    workers : int, optional
        Parallel workers (default: all cores); the result does not depend on it.
    config : path-like, optional
        Optimisation configuration TOML (docs/optimize.md).
    resume : bool
        Continue the run whose checkpoint is in ``out_dir``.
    progress : callable, optional
        ``progress(AnnealProgress)`` after every sweep (temperature, best J, acceptance, evaluations, ETA), or
        ``progress(CmaesProgress)`` after every generation with ``method="cmaes"``.
    method : {"anneal", "cmaes"}, optional
        Optimisation method (default: the configuration's, ``anneal``; docs/optimize.md).

    Returns
    -------
    OptimizeOutput
    """
    from cyclecli.io.excitations import read_excitations
    from cyclecli.optimize.run import Method
    from cyclecli.stages.optimize import OptimizeStageConfig, ResumeMode, run_optimize

    stage_config = OptimizeStageConfig(criterion=criterion, config=None if config is None else str(config), seed=seed,
                                       workers=workers, maxevl=maxevl,
                                       resume=ResumeMode.ALWAYS if resume else ResumeMode.NEVER,
                                       method=None if method is None else Method(method))
    done = run_optimize(_targets_dir(targets), out_dir=out_dir, config=stage_config, progress=progress)
    result, paths = done.result, done.paths
    out = Path(out_dir)
    tracking = pd.read_parquet(out / "tracking.parquet")
    rms = pd.read_csv(out / "rms_errors.csv")
    import json

    record = json.loads((out / "result.json").read_text(encoding="utf-8"))
    return OptimizeOutput(criterion=record["criterion"], j=float(result.j), status=result.status,
                          n_eval=int(result.n_eval), cadence_rpm=float(result.cadence_rpm),
                          excitations=read_excitations(out / "excitations.toml"), tracking=tracking,
                          rms_errors=rms, result=result, out_dir=out, paths=tuple(paths))


def report(results: Sequence, /, *, targets, out_dir, muscle_criterion: str | None = None,
           formats: Sequence[str] = ("png", "pdf")) -> ReportResult:
    """Table 2 and Figures 3-5 of Neptune & Hull (1998) (``cyclecli report``).

    Parameters
    ----------
    results : sequence of OptimizeOutput or path-like
        One optimisation result per criterion.
    targets : InverseDynamicsOutput or path-like
        The targets folder the optimisations tracked.
    out_dir : path-like
        Output folder (table2.md/.csv, figures, report.md).
    muscle_criterion : str, optional
        Criterion of the muscle-level figures (default J7 if present, else the last).
    formats : sequence of {"png", "pdf"}

    Returns
    -------
    ReportResult
    """
    from cyclecli.report.build import FigureFormat
    from cyclecli.report.tables import PHYSICAL_ROWS, TABLE2_ROWS
    from cyclecli.stages.report import ReportConfig, run_report

    if isinstance(results, (OptimizeOutput, str, Path)):
        results = [results]
    dirs = [r.out_dir if isinstance(r, OptimizeOutput) else Path(r) for r in results]
    bad = [f for f in formats if f not in tuple(FigureFormat)]
    if bad:
        raise UserInputError(f"unknown figure format {bad[0]!r}; expected png or pdf", key="formats")
    config = ReportConfig(targets=str(_targets_dir(targets)), muscle_criterion=muscle_criterion,
                          formats=tuple(FigureFormat(f) for f in formats))
    out = run_report(dirs, out_dir=out_dir, config=config)
    t = out.table
    table2 = pd.DataFrame({c: [t.values[row][i] for row in PHYSICAL_ROWS] for i, c in enumerate(t.criteria)},
                          index=pd.Index(list(PHYSICAL_ROWS), name="quantity"))
    forms = list(t.normalised)
    index = pd.MultiIndex.from_product([forms, list(TABLE2_ROWS)], names=["form", "quantity"])
    table2_normalised = pd.DataFrame({c: [t.normalised[f][row][i] for f in forms for row in TABLE2_ROWS]
                                      for i, c in enumerate(t.criteria)}, index=index)
    work = pd.DataFrame([{"muscle": m, "positive_work_J": float(pos), "negative_work_J": float(neg)}
                         for m, (pos, neg) in out.muscle_work_J.items()],
                        columns=["muscle", "positive_work_J", "negative_work_J"])
    return ReportResult(table2=table2, table2_normalised=table2_normalised, muscle_work_J=work,
                        out_dir=Path(out_dir), paths=tuple(out.paths))

