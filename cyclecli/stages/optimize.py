"""The ``optimize`` stage: targets -> the excitations that minimise a criterion, and the result folder.

:func:`run_optimize` reads the targets and the configuration, decides what to do with an earlier run in the
output folder (:class:`ResumeMode`), fits the model to the bike, runs :func:`cyclecli.optimize.run.optimize` and
writes the result folder (:mod:`cyclecli.io.optimize_results`, docs/design.md section 5).

A folder that holds a checkpoint or result files of an earlier run is never reused silently
(:class:`ResumeMode`): ``never`` refuses it, ``always`` continues its checkpoint, ``auto`` continues a
checkpoint if there is one and starts otherwise; ``force`` deletes what is there (naming it in a warning) and
starts over.

Configuration file (``--config``, strict TOML; every key optional, defaults as listed)::

    revolutions = 4             # simulated revolutions per evaluation; criteria use the last
    model = ""                  # model file ("" = the shipped Neptune & Hull 1998 model)
    initial = ""                # excitations TOML of the starting point ("" = EMG timing, see below)
    emg_sd_fallback_deg = 20.0  # SD for EMG groups whose timing table gives none
    batch_size = 0              # speculative batch of trial points (0 = number of workers)
    peak_force_scale = 1.0      # factor on every actuator's peak isometric force (NH98 sensitivity: 0.9, 1.1)
    backend = "threads"         # "threads" (simulate_batch on N threads) or "processes"
    method = "anneal"           # "anneal" (Goffe et al. 1994, the paper's) or "cmaes" (pycma, IPOP restarts)
    [anneal]                    # AnnealSettings: t0, rt, ns, nt, c, eps, neps, maxevl, step0_angle_deg,
                                # step0_magnitude
    [cmaes]                     # CmaesSettings: sigma0, popsize, restarts, incpopsize, tolfun, tolx,
                                # restart_from, diagonal_generations, maxevl
    [bike_fit]                  # where the model sits on the bicycle (docs/model.md)
    source = "targets"          # "targets" (subjects' mean hip joint centre re crank spindle and crank length,
                                # recorded by inverse-dynamics) or "model" (the model file's [bicycle])
    hip_x_m, hip_y_m, crank_length_m   # optional explicit values overriding the source
    [conditions]                # the cadence to keep and the brake power (cyclecli.model.conditions)
    source = "targets"          # "targets" (recorded by inverse-dynamics: the protocol's, else the subjects'
                                # measured mean) or "model" (the model file's [crank_load])
    cadence_rpm, power_W        # optional explicit values overriding the source
    [problem]                   # ProblemSettings: onset_bounds_deg, offset_bounds_deg, magnitude_bounds,
                                # cadence_band_rpm, cadence_penalty_weight,
                                # stall_cadence_rpm, failure_penalty, steady_state_band,
                                # steady_state_penalty_weight (0 = no steady-state constraint),
                                # emg_weight_reading ("time_steps" | "all_points", what n is in J7's W)
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import json
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli.claim import claims_out_dir
from cyclecli.config import from_mapping, load_toml, to_mapping
from cyclecli.conventions import EXCITATION_GROUPS
from cyclecli.errors import UserInputError
from cyclecli.io.optimize_results import (
    RESULT_FILES,
    input_provenance,
    load_criterion,
    simulation_table,
    write_optimize_results,
)
from cyclecli.model.bikefit import BikeFitSource
from cyclecli.model.conditions import ConditionsSource
from cyclecli.optimize.cmaes import CmaesSettings
from cyclecli.optimize.criteria import EmgWeightReading, TrackingTargets, emg_arrays_from_groups
from cyclecli.optimize.parallel import Backend
from cyclecli.optimize.problem import ProblemSettings, parameter_names
from cyclecli.optimize.run import AnnealSettings, Method, OptimizationResult

logger = logging.getLogger(__name__)

PSOAS_INITIAL_DEG = (200.0, 330.0)
"""Starting onset/offset of PSOAS (no EMG): hip flexors are active in the upstroke, ~200-330 deg (Neptune &
Hull 1998, Fig. 5; Raasch et al. 1997)."""

INITIAL_MAGNITUDE = 0.3
"""Starting magnitude of every group when no initial excitations file is given."""


class ResumeMode(enum.Enum):
    """What ``cyclecli optimize`` does with an output folder that holds an earlier run (``--resume``).

    ``never`` (no ``--resume``): refuse a folder holding a checkpoint or result files (exit 2, naming
    ``--resume`` and ``--force``). ``always`` (bare ``--resume``): continue the checkpoint; refuse when there
    is none. ``auto``: continue the checkpoint when there is one, start when the folder holds no earlier run
    (for job arrays and schedulers that re-submit the same command). A checkpoint of another problem is refused
    in every mode, never overwritten.
    """

    NEVER = "never"
    ALWAYS = "always"
    AUTO = "auto"


@dataclasses.dataclass(frozen=True)
class BikeFitConfig:
    """``[bike_fit]`` of the optimize configuration (:func:`cyclecli.model.bikefit.resolve_bike_fit`)."""

    source: BikeFitSource = BikeFitSource.TARGETS
    hip_x_m: float | None = None
    hip_y_m: float | None = None
    crank_length_m: float | None = None


@dataclasses.dataclass(frozen=True)
class ConditionsConfig:
    """``[conditions]`` of the optimize configuration (:func:`cyclecli.model.conditions.resolve_conditions`)."""

    source: ConditionsSource = ConditionsSource.TARGETS
    cadence_rpm: float | None = None
    power_W: float | None = None


@dataclasses.dataclass(frozen=True)
class BestSimulation:
    """What the default ``simulate_best`` of :func:`run_optimize` returns: the muscle table and the energetics."""

    table: pd.DataFrame
    energetics: dict | None


@dataclasses.dataclass(frozen=True)
class OptimizeConfig:
    """The ``--config`` file of ``cyclecli optimize`` (see the module docstring)."""

    revolutions: int = 4
    model: str = ""
    initial: str = ""
    emg_sd_fallback_deg: float = 20.0
    batch_size: int = 0
    peak_force_scale: float = 1.0
    backend: Backend = Backend.THREADS
    method: Method = Method.ANNEAL
    anneal: AnnealSettings = AnnealSettings()
    cmaes: CmaesSettings = CmaesSettings()
    problem: ProblemSettings = ProblemSettings()
    bike_fit: BikeFitConfig = BikeFitConfig()
    conditions: ConditionsConfig = ConditionsConfig()


def load_optimize_config(path=None, /) -> OptimizeConfig:
    """Read a configuration TOML (None: all defaults). Unknown keys and bad values are UserInputErrors."""
    if path is None:
        return OptimizeConfig()
    raw = load_toml(path)
    if isinstance(raw.get("problem"), dict) and "target_cadence_rpm" in raw["problem"]:
        raise UserInputError("the cadence of a run is [conditions] cadence_rpm (default: the one the targets "
                             "record)", path=path, key="problem.target_cadence_rpm")
    try:
        cfg = from_mapping(OptimizeConfig, raw, source=path)
    except ValueError as exc:  # a dataclass's own validation
        raise UserInputError(str(exc), path=path) from None
    if cfg.revolutions < 2:
        raise UserInputError("expected at least 2 revolutions (the criteria use the last)", path=path,
                             key="revolutions")
    if cfg.batch_size < 0:
        raise UserInputError("expected 0 (= workers) or a positive number", path=path, key="batch_size")
    if not 0.5 <= cfg.peak_force_scale <= 2.0:
        raise UserInputError(f"expected a factor between 0.5 and 2, found {cfg.peak_force_scale!r}", path=path,
                             key="peak_force_scale")
    return cfg


def tracking_targets_from(targets, /, *, emg_sd_fallback_deg: float = 20.0) -> TrackingTargets:
    """Targets of :func:`cyclecli.io.targets.read_targets` in the optimiser's layout.

    EMG timing: per excitation group (HAMS for BFsh, none for PSOAS); a group whose table gives no SD gets
    ``emg_sd_fallback_deg`` (logged), so that it still counts in J7. Without ``emg_targets.parquet`` the timing
    arrays are NaN and J7 equals J6 (logged as a warning).
    """
    emg = {}
    if targets.emg is None:
        logger.warning("no emg_targets.parquet beside %s: the EMG timing term is empty", targets.path)
    else:
        for g, (on, on_sd, off, off_sd) in targets.emg.as_dict().items():
            if not (math.isfinite(on_sd) and on_sd > 0):
                logger.info("EMG %s onset has no SD; using %g deg", g, emg_sd_fallback_deg)
                on_sd = emg_sd_fallback_deg
            if not (math.isfinite(off_sd) and off_sd > 0):
                logger.info("EMG %s offset has no SD; using %g deg", g, emg_sd_fallback_deg)
                off_sd = emg_sd_fallback_deg
            emg[g] = (on, on_sd, off, off_sd)
    on, on_sd, off, off_sd = emg_arrays_from_groups(emg)
    return TrackingTargets(np.asarray(targets.crank_angle_deg, float), np.asarray(targets.mean, float),
                           np.asarray(targets.sd, float), on, on_sd, off, off_sd)


def default_initial_vector(targets: TrackingTargets, /) -> np.ndarray:
    """Starting point: EMG onset/offset where known, PSOAS at :data:`PSOAS_INITIAL_DEG`, magnitudes 0.3."""
    on = np.where(np.isfinite(targets.emg_onset_deg), targets.emg_onset_deg, np.nan)
    off = np.where(np.isfinite(targets.emg_offset_deg), targets.emg_offset_deg, np.nan)
    ip = EXCITATION_GROUPS.index("PSOAS")
    on[ip], off[ip] = PSOAS_INITIAL_DEG
    # Groups without EMG and without a default (only if the timing table lacks them): a mid-cycle block.
    on = np.where(np.isfinite(on), on, 0.0)
    off = np.where(np.isfinite(off), off, 180.0)
    return np.concatenate([on, off, np.full(len(EXCITATION_GROUPS), INITIAL_MAGNITUDE)])


def configuration_record(config: OptimizeConfig, /, **extra) -> dict:
    """The configuration as stored in ``result.json``."""
    return {**to_mapping(config), **extra}


def _check_grid(targets: TrackingTargets, path, /) -> int:
    n = targets.crank_angle_deg.size
    if not np.allclose(targets.crank_angle_deg, np.arange(n) * 360.0 / n, atol=1e-6):
        raise UserInputError(f"crank-angle grid must be 0, 360/n, ..., 360 - 360/n deg (n = {n}) to match the "
                             "simulation's last revolution", path=path, key="crank_angle_deg")
    return n


@dataclasses.dataclass(frozen=True)
class OptimizeStageConfig:
    """Settings of one optimisation (the options of ``cyclecli optimize`` and the keys of a pipeline's
    ``[optimize]`` table; the pipeline sets ``criterion``, ``resume`` and ``force`` itself).

    Attributes
    ----------
    criterion : str
        ``J1``..``J7``, ``JNEG``, ``J4EMG`` or a criterion TOML file.
    config : str, optional
        Configuration TOML (:class:`OptimizeConfig`; the module docstring lists its keys).
    seed : int
        Seed of the annealer's generator.
    workers : int, optional
        Parallel workers of the batch simulations (default: all cores); results do not depend on it.
    maxevl : int, optional
        Evaluation budget; overrides ``[anneal] maxevl`` of the configuration.
    resume : ResumeMode
        What to do with an earlier run in the output folder.
    force : bool
        Start over: delete ``checkpoint.json`` and the result files of an earlier run first (logged as a warning
        naming them). Excludes ``resume``.
    emg_weight_reading : EmgWeightReading, optional
        Overrides ``[problem] emg_weight_reading`` (what n is in the J7 weight W = n / (2 n_mus)).
    method : Method, optional
        Overrides ``method`` of the configuration (``anneal``, the default, or ``cmaes``).
    """

    criterion: str = "J7"
    config: str | None = dataclasses.field(default=None, metadata={"path": True})
    seed: int = 0
    workers: int | None = None
    maxevl: int | None = None
    resume: ResumeMode = ResumeMode.NEVER
    force: bool = False
    emg_weight_reading: EmgWeightReading | None = None
    method: Method | None = None

    def __post_init__(self):
        if self.maxevl is not None and self.maxevl < 1:
            raise UserInputError(f"expected a positive evaluation budget, found {self.maxevl}", key="maxevl")
        if self.workers is not None and self.workers < 1:
            raise UserInputError(f"expected at least 1 worker, found {self.workers}", key="workers")


@dataclasses.dataclass(frozen=True, eq=False)
class OptimizeStageResult:
    """What :func:`run_optimize` found and wrote.

    Attributes
    ----------
    result : cyclecli.optimize.run.OptimizationResult
        The optimum: ``x``, ``j``, ``status``, ``message``, ``n_eval``, ``cadence_rpm``, ``wall_time_s``...
    paths : tuple of Path
        Files written (the result files, then ``checkpoint.json``).
    out_dir : Path
    """

    result: OptimizationResult
    paths: tuple
    out_dir: Path


@claims_out_dir
def run_optimize(inputs, /, *, out_dir, config: OptimizeStageConfig, progress=None, simulator=None,
                 simulate_best=None) -> OptimizeStageResult:
    """Read the inputs, run :func:`cyclecli.optimize.run.optimize`, write the output folder.

    Parameters
    ----------
    inputs : path-like
        Output folder of ``cyclecli inverse-dynamics`` (``targets.parquet``, ``emg_targets.parquet``).
    out_dir : path-like
        Output folder (see :mod:`cyclecli.io.optimize_results`).
    config : OptimizeStageConfig
    progress : callable, optional
        ``progress(AnnealProgress)`` after every sweep.
    simulator : callable, optional
        ``simulator(X) -> batch result`` used instead of the model (tests, twin experiments with other models);
        default: :class:`~cyclecli.optimize.parallel.ModelBatchSimulator` over ``workers`` processes.
    simulate_best : callable, optional
        ``simulate_best(x) -> DataFrame`` of the last-revolution muscle table (or a :class:`BestSimulation` with
        the energetics too); default: the model's ``simulate`` and
        :func:`~cyclecli.model.energetics.revolution_energetics`.

    Returns
    -------
    OptimizeStageResult

    Raises
    ------
    UserInputError
        Bad inputs or configuration, or a checkpoint that does not match this run.
    cyclecli.optimize.run.OptimizationInterrupted
        On Ctrl-C (the checkpoint is on disk).
    """
    from cyclecli.io.targets import read_targets
    from cyclecli.optimize.checkpoint import CheckpointMismatch
    from cyclecli.optimize.parallel import ModelBatchSimulator, ParallelBatchEvaluator, default_workers
    from cyclecli.optimize.run import optimize, resume_checkpoint_path

    targets_dir = inputs
    criterion, config_path, seed, workers, maxevl = (config.criterion, config.config, config.seed, config.workers,
                                                     config.maxevl)
    resume, force, emg_weight_reading, method = config.resume, config.force, config.emg_weight_reading, config.method
    config = load_optimize_config(config_path)
    if method is not None:
        config = dataclasses.replace(config, method=Method(method))
    if emg_weight_reading is not None:
        config = dataclasses.replace(config, problem=dataclasses.replace(
            config.problem, emg_weight_reading=EmgWeightReading(emg_weight_reading)))
    crit = load_criterion(criterion)
    raw_targets = read_targets(targets_dir)
    targets = tracking_targets_from(raw_targets, emg_sd_fallback_deg=config.emg_sd_fallback_deg)
    n_grid = _check_grid(targets, raw_targets.path)
    anneal_settings = config.anneal if maxevl is None else dataclasses.replace(config.anneal, maxevl=int(maxevl))
    cmaes_settings = config.cmaes if maxevl is None else dataclasses.replace(config.cmaes, maxevl=int(maxevl))
    if anneal_settings.maxevl < 1:
        raise UserInputError("expected a positive evaluation budget", key="maxevl")
    if config.initial:
        from cyclecli.io.excitations import read_excitations

        init_path = Path(config.initial)
        if not init_path.is_absolute() and config_path is not None:
            init_path = Path(config_path).parent / init_path
        x0 = read_excitations(init_path).to_vector()
    else:
        init_path = None
        x0 = default_initial_vector(targets)
    lo, hi = config.problem.full_bounds(targets)
    names = parameter_names()
    for k in range(x0.size):
        if k < 2 * len(EXCITATION_GROUPS):  # angles may move by whole revolutions into the bound box
            for shift in (0.0, 360.0, -360.0):
                if lo[k] <= x0[k] + shift <= hi[k]:
                    x0[k] += shift
                    break
        if not lo[k] <= x0[k] <= hi[k]:
            raise UserInputError(f"starting value {x0[k]:g} outside the bounds [{lo[k]:g}, {hi[k]:g}] of the "
                                 "[problem] configuration", path=init_path or config_path, key=names[k])
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise UserInputError("expected at least 1 worker", key="workers")
    model_path = config.model or None
    if model_path is not None and config_path is not None and not Path(model_path).is_absolute():
        model_path = str(Path(config_path).parent / model_path)
    # the fit is resolved and checked before anything is written
    fit, fit_record = _bike_fit(model_path, config, raw_targets, config_path)
    conditions, conditions_record = _conditions(model_path, config, raw_targets, config_path)
    config = dataclasses.replace(config, problem=dataclasses.replace(
        config.problem, target_cadence_rpm=conditions_record["cadence_rpm"]))
    batch_size = config.batch_size or workers
    out = Path(out_dir)
    ck = resume_checkpoint_path(out)
    resume = _decide_resume(out, ck, ResumeMode(resume) if isinstance(resume, ResumeMode) else
                            (ResumeMode.ALWAYS if resume else ResumeMode.NEVER), force=force)
    out.mkdir(parents=True, exist_ok=True)
    fit_kw = {} if fit is None else {"bike_fit": fit}
    if conditions is not None:
        fit_kw["conditions"] = conditions
    extra = {}  # only what differs from the default, so that stand-ins for the simulator keep working
    if crit.negative_work_weight > 0:
        extra["muscle_work"] = True
    if config.peak_force_scale != 1.0:
        extra["peak_force_scale"] = config.peak_force_scale
    evaluator = (ParallelBatchEvaluator(ModelBatchSimulator(model_path, revolutions=config.revolutions,
                                                            n_grid=n_grid, **fit_kw, **extra), workers=workers,
                                        backend=config.backend)
                 if simulator is None else None)
    try:
        result = optimize(targets, crit, simulate_batch=evaluator if simulator is None else simulator, x0=x0,
                          anneal_settings=anneal_settings, problem_settings=config.problem, seed=seed,
                          method=config.method, cmaes_settings=cmaes_settings,
                          batch_size=batch_size, checkpoint_path=ck, resume=resume, progress=progress,
                          model_sha256=(model_digest(model_path, bike_fit=fit, peak_force_scale=config.peak_force_scale,
                                                     conditions=conditions) if simulator is None else None))
    except CheckpointMismatch as exc:
        raise UserInputError(f"{exc} (or --force to start over)", path=ck, key=exc.key) from None
    except ValueError as exc:
        if resume:
            raise UserInputError(f"cannot resume: {exc}", path=ck) from None
        raise
    finally:
        if evaluator is not None:
            evaluator.close()
    if simulate_best is None and simulator is None:
        # the model object the optimisation used (loaded once), not a re-read of a file that may have changed
        simulate_best = model_best_simulation(evaluator.func, revolutions=config.revolutions, n_grid=n_grid)
    best = simulate_best(result.x) if simulate_best is not None else None
    simulation, energetics = (best.table, best.energetics) if isinstance(best, BestSimulation) else (best, None)
    if energetics is not None and not energetics["steady_state"]:
        logger.warning("the 4th revolution of the optimum is not at steady state: delta KE %.2f J = %.1f %% of the "
                       "work per revolution (tolerance %g %%)", energetics["delta_kinetic_energy_J"],
                       100 * energetics["delta_kinetic_energy_fraction"], 100 * energetics["steady_state_tolerance"])
    configuration = configuration_record(dataclasses.replace(config, anneal=anneal_settings, cmaes=cmaes_settings),
                                         criterion=crit.to_dict(), seed=int(seed), workers=workers,
                                         batch_size=batch_size, targets=str(raw_targets.path),
                                         initial=str(init_path or ""), x0=[float(v) for v in x0])
    provenance = input_provenance(raw_targets.path, Path(raw_targets.path).parent / "emg_targets.parquet",
                                  config_path, init_path, model_path)
    paths = write_optimize_results(out, result=result, criterion=crit, targets=targets, tracked=result.tracked,
                                   simulation=simulation, configuration=configuration, provenance=provenance,
                                   bike_fit=fit_record, energetics=energetics, conditions=conditions_record)
    return OptimizeStageResult(result=result, paths=(*paths, ck), out_dir=out)


def _bike_fit(model_path, config: OptimizeConfig, raw_targets, config_path, /):
    """The fit of this run (a dict for ``with_bike_fit``, None for the model file's own) and its ``result.json``
    record with the loop check.

    Raises
    ------
    UserInputError
        When the model's leg cannot reach the pedal, or its loop cannot be closed over the targets' crank cycle
        with their mean pedal angle, at that fit.
    """
    from cyclecli.model.bikefit import loop_check, resolve_bike_fit
    from cyclecli.model.model import load_model

    b = config.bike_fit
    model = load_model(model_path)
    fit = resolve_bike_fit(model, source=b.source, targets_fit=raw_targets.bike_fit, hip_x_m=b.hip_x_m,
                           hip_y_m=b.hip_y_m, crank_length_m=b.crank_length_m)
    try:
        fitted = model.with_bike_fit(hip_x_m=fit.hip_x_m, hip_y_m=fit.hip_y_m, crank_length_m=fit.crank_length_m)
    except UserInputError as exc:
        raise UserInputError(f"the model cannot ride the bike fit {fit.to_dict()}: {exc.detail}",
                             path=config_path or raw_targets.path, key="bike_fit") from None
    check = loop_check(fitted, raw_targets.crank_angle_deg, raw_targets.curve("pedal_angle")[0])
    if not check.closes:
        raise UserInputError(f"the model's leg loop does not close at the bike fit {fit.to_dict()} with the "
                             f"targets' mean pedal angle (residual {check.max_residual_m:.2e} m)",
                             path=config_path or raw_targets.path, key="bike_fit")
    if not check.within_joint_stops:
        logger.warning("at the bike fit the joint angles reach the passive joint stops: knee %.0f..%.0f deg, ankle "
                       "%.0f..%.0f deg", *check.knee_flexion_deg, *check.ankle_dorsiflexion_deg)
    model_fit = {"hip_x_m": model.tables.bicycle.hip_x_m, "hip_y_m": model.tables.bicycle.hip_y_m,
                 "crank_length_m": model.tables.bicycle.crank_length_m}
    logger.info("bike fit: hip (%.4f, %.4f) m from the crank centre, crank %.4f m (%s); model file: hip (%.4f, "
                "%.4f) m, crank %.4f m; knee %.0f..%.0f deg, hip %.0f..%.0f deg, ankle %.0f..%.0f deg",
                fit.hip_x_m, fit.hip_y_m, fit.crank_length_m, ", ".join(f"{k} {v}" for k, v in fit.sources.items()),
                model_fit["hip_x_m"], model_fit["hip_y_m"], model_fit["crank_length_m"], *check.knee_flexion_deg,
                *check.hip_flexion_deg, *check.ankle_dorsiflexion_deg)
    record = {**fit.to_dict(), "model_file": model_fit,
              "hip_offset_from_model_file_m": math.hypot(fit.hip_x_m - model_fit["hip_x_m"],
                                                          fit.hip_y_m - model_fit["hip_y_m"]),
              "loop_check": check.to_dict()}
    values = {"hip_x_m": fit.hip_x_m, "hip_y_m": fit.hip_y_m, "crank_length_m": fit.crank_length_m}
    # None when the run rides the model file's own fit (the model and its digest are then the file's)
    return (None if values == model_fit else values), record


def _conditions(model_path, config: OptimizeConfig, raw_targets, config_path, /):
    """The cadence and brake power of this run (a dict for ``with_conditions``, None for the model file's own)
    and its ``result.json`` record (values and sources).
    """
    from cyclecli.model.conditions import model_conditions, resolve_conditions
    from cyclecli.model.model import load_model

    c = config.conditions
    model = load_model(model_path)
    cond = resolve_conditions(model, source=c.source, targets_conditions=raw_targets.conditions,
                              targets_path=raw_targets.path, cadence_rpm=c.cadence_rpm, power_W=c.power_W,
                              config_path=config_path)
    if not cond.cadence_rpm > config.problem.stall_cadence_rpm + config.problem.cadence_band_rpm:
        raise UserInputError(f"cadence_rpm = {cond.cadence_rpm:g} rpm from {cond.sources['cadence_rpm']} is within "
                             "the cadence band of the stall cadence ([problem] stall_cadence_rpm)",
                             path=config_path or raw_targets.path, key="conditions.cadence_rpm")
    logger.info("conditions: %.1f rpm (%s), %.1f W (%s)", cond.cadence_rpm, cond.sources["cadence_rpm"],
                cond.power_W, cond.sources["power_W"])
    values = cond.values()
    own = model_conditions(model).values()
    same = values == own and model.tables.initial_state.cadence_rpm == values["cadence_rpm"]
    # None when the run rides the model file's own conditions (the model and its digest are then the file's)
    return (None if same else values), cond.to_dict()


def earlier_run_files(out_dir, /) -> list[Path]:
    """Files of an earlier ``optimize`` run in ``out_dir``: ``checkpoint.json``, :data:`RESULT_FILES`, and
    temporary files a killed process left behind.
    """
    from cyclecli.durable import stale_temporaries

    out = Path(out_dir)
    names = ("checkpoint.json", *RESULT_FILES)
    found = [out / n for n in names if (out / n).exists()]
    return found + [t for n in names for t in stale_temporaries(out / n)]


def _decide_resume(out: Path, ck: Path, mode: ResumeMode, /, *, force: bool) -> bool:
    """Apply :class:`ResumeMode` and ``force`` to the output folder; True to resume from ``ck``."""
    earlier = earlier_run_files(out)
    visible = [p for p in earlier if not p.name.startswith(".")]
    if force:
        if mode is not ResumeMode.NEVER:
            raise UserInputError("--force starts over and --resume continues: give one of them", key="force")
        if visible:
            what = ""
            with contextlib.suppress(OSError, ValueError, AttributeError):
                done = json.loads((out / "result.json").read_text(encoding="utf-8"))
                what = f" (including the finished result: status {done['status']}, J = {done['J']})"
            logger.warning("--force: deleting the earlier run in %s%s: %s", out, what,
                           ", ".join(p.name for p in visible))
        for p in earlier:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        return False
    if mode is ResumeMode.ALWAYS and not ck.exists():
        raise UserInputError("no checkpoint to resume from (run without --resume first, or use --resume auto)",
                             path=ck)
    if mode is ResumeMode.NEVER and visible:
        kind = ("the checkpoint of an earlier run" if ck.exists() else
                f"the results of an earlier run ({', '.join(p.name for p in visible)})")
        raise UserInputError(f"holds {kind}: continue it with --resume, or start over with --force (deletes it)",
                             path=out)
    if mode is ResumeMode.AUTO and not ck.exists():
        if visible:
            raise UserInputError(f"holds results of an earlier run ({', '.join(p.name for p in visible)}) but no "
                                 "checkpoint to continue: use another --out, or --force to start over",
                                 path=out)
        logger.info("--resume auto: no checkpoint in %s, starting a new run", out)
    # temporaries of a process killed while writing: never read (the files beside them are complete)
    for p in earlier:
        if p.name.startswith("."):
            logger.info("removing %s, left by an interrupted write", p)
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    return ck.exists()


def model_digest(model_path=None, /, *, bike_fit: dict | None = None, peak_force_scale: float = 1.0,
                 conditions: dict | None = None) -> str:
    """SHA-256 over the bytes of the model file (None: the shipped one), of the muscle file it names, of the
    bike fit and the conditions that override the file's (so that a resume at another fit or cadence is refused)
    and of the peak-force factor when it is not 1.

    A missing or unreadable file gives the digest of what could be read; loading the model reports the error.
    """
    import hashlib

    from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model

    path = Path(DEFAULT_MODEL_FILE if model_path is None else model_path)
    h = hashlib.sha256()
    for p in (path, Path(load_model(path).muscle_file)):
        try:
            h.update(p.read_bytes())
        except OSError:
            h.update(str(p).encode())
    if bike_fit is not None:
        h.update(json.dumps({k: float(v) for k, v in sorted(bike_fit.items())}).encode())
    if peak_force_scale != 1.0:
        h.update(f"peak_force_scale={float(peak_force_scale)!r}".encode())
    if conditions is not None:
        h.update(json.dumps({"conditions": {k: float(v) for k, v in sorted(conditions.items())}}).encode())
    return h.hexdigest()


def model_best_simulation(batch_simulator, /, *, revolutions: int, n_grid: int):
    """A ``simulate_best`` running the model's ``simulate`` on the model of ``batch_simulator`` (a
    :class:`~cyclecli.optimize.parallel.ModelBatchSimulator`); None when the model offers no full simulation.
    """
    try:
        from cyclecli.model.simulate import simulate
    except ImportError:
        logger.warning("cyclecli.model.simulate not available: simulation.parquet is not written")
        return None

    def run(x):
        from cyclecli.model.energetics import revolution_energetics
        from cyclecli.model.excitation import ExcitationPattern

        sim = simulate(batch_simulator.model, ExcitationPattern.from_vector(x), revolutions=revolutions,
                       n_grid=n_grid, compiled=getattr(batch_simulator, "compiled", None))
        energetics = revolution_energetics(batch_simulator.model, sim).to_dict() if sim.ok else None
        return BestSimulation(simulation_table(sim.last_revolution), energetics)

    return run


