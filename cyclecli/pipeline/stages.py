"""The study's stages, built from a pipeline file, each calling one ``run_<stage>`` function of
:mod:`cyclecli.stages` with its frozen configuration (the same functions the ``cyclecli`` commands call, so a
pipeline stage writes exactly what the command writes).

Each stage's ``execute`` is a module-level function bound with :func:`functools.partial` to plain data (paths,
the stage configuration), so that a Dask task pickles it by reference. It returns the stage's result record;
the runner hands it to ``on_event("result", ...)`` with the paths under their final names.

Output layout (inside the pipeline's ``output_dir``)::

    sample_data/            cyclecli sample-data --out ...
    processed/              cyclecli process TRIAL.toml... --out ...
    inverse_dynamics/       cyclecli inverse-dynamics processed/ [--emg-timing FILE] --out ...   (targets)
    capacity/               cyclecli capacity inverse_dynamics/ --out ...                        (optional)
    optimize/<criterion>/   cyclecli optimize --targets ... --criterion C --out ...
    report/                 cyclecli report RESULT_DIR... --targets ... --out ...
    pipeline_state.json     hashes of every stage (see cyclecli.pipeline.runner)
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import glob
import json
import logging
from pathlib import Path

from cyclecli.errors import UserInputError
from cyclecli.pipeline.runner import STATE_FILE_NAME, Stage, StageOutcome, run_stages
from cyclecli.pipeline.schema import Pipeline, criterion_label, path_options, stage_config

logger = logging.getLogger(__name__)

STAGE_FOLDERS = {
    "sample_data": "sample_data",
    "process": "processed",
    "inverse_dynamics": "inverse_dynamics",
    "capacity": "capacity",
    "optimize": "optimize",
    "report": "report",
}
"""Stage name -> its subfolder of the pipeline's output folder."""

STAGE_PROGRESS = contextvars.ContextVar("cyclecli_stage_progress", default=None)
"""In a serial run: ``factory(stage_name, config)`` -> a context manager yielding the stage's progress callback
(``cyclecli run`` shows the optimiser's temperatures with it), or None; a Dask task never sees it."""


def trial_files(trial_toml: Path, /) -> list[Path]:
    """A raw trial's metadata file and the data files its ``[files]`` table names (docs/design.md section 1).

    These are the content-hashed inputs of the ``process`` stage. A file that cannot be parsed contributes its
    whole folder (``cyclecli process`` will report the actual problem).
    """
    import tomllib

    try:
        with open(trial_toml, "rb") as fh:
            files = tomllib.load(fh).get("files", {})
    except (OSError, tomllib.TOMLDecodeError):
        return [trial_toml.parent]
    out = [trial_toml]
    if isinstance(files, dict):
        out += [trial_toml.parent / v for v in files.values() if isinstance(v, str)]
    return out


def _option_inputs(pipeline: Pipeline, name: str, /) -> tuple[Path, ...]:
    """Existing files named by path-valued options of a stage (a configuration file...): hashed inputs."""
    found = path_options(name, pipeline.stages[name].options, base_dir=pipeline.base_dir)
    for key, paths in found.items():
        for p in paths:
            if not p.exists():
                raise UserInputError(f"file not found: {p}", path=pipeline.path, key=f"{name}.{key}")
    return tuple(p for paths in found.values() for p in paths)


def build_stages(pipeline: Pipeline, /) -> list[Stage]:
    """The runnable stages of a pipeline, in order.

    Parameters
    ----------
    pipeline : Pipeline
        From :func:`cyclecli.pipeline.schema.load_pipeline`.

    Returns
    -------
    list of Stage

    Raises
    ------
    UserInputError
        If an input named in the pipeline file does not exist, a glob matches nothing, or a stage has no input
        (neither an explicit key nor the upstream stage).
    """
    out = pipeline.output_dir
    src = pipeline.path
    st = pipeline.stages
    folder = {name: out / sub for name, sub in STAGE_FOLDERS.items()}
    stages: list[Stage] = []

    def existing(rel: str, key: str) -> Path:
        p = pipeline.resolve(rel)
        if not p.exists():
            raise UserInputError(f"input not found: {p}", path=src, key=key)
        return p

    if "sample_data" in st:
        cfg = st["sample_data"]
        config = stage_config("sample_data", cfg.options, source=src, base_dir=pipeline.base_dir)
        stages.append(Stage(
            key="sample_data", inputs=_option_inputs(pipeline, "sample_data"), parameters={"options": cfg.options},
            output_dir=folder["sample_data"], execute=functools.partial(_run_sample_data, config)))

    if "process" in st:
        cfg = st["process"]
        if cfg.trials:
            trials = []
            for pattern in cfg.trials:
                matches = sorted(glob.glob(str(pipeline.resolve(pattern))))
                if not matches:
                    raise UserInputError(f"no trial file matches {pattern!r}", path=src, key="process.trials")
                trials.extend(Path(m) for m in matches)
            trial_inputs, sample_dir = tuple(trials), None
            produced = {}
            inputs = tuple(f for t in trial_inputs for f in trial_files(t))
        elif "sample_data" in st:
            # the trials the sample_data stage writes, listed when the stage runs
            trial_inputs, sample_dir = None, folder["sample_data"]
            inputs = (sample_dir,)
            produced = {sample_dir: "sample_data"}
        else:
            raise UserInputError("no input: set 'trials' or add a [sample_data] stage", path=src,
                                 key="process.trials")
        config = stage_config("process", cfg.options, source=src, base_dir=pipeline.base_dir)
        params = {"options": cfg.options,
                  "trials": [str(t) for t in trial_inputs] if trial_inputs is not None else "sample_data"}
        stages.append(Stage(key="process", inputs=(*inputs, *_option_inputs(pipeline, "process")), parameters=params,
                            output_dir=folder["process"], produced_by=produced,
                            execute=functools.partial(_run_process, src, config, trial_inputs, sample_dir)))

    if "inverse_dynamics" in st:
        cfg = st["inverse_dynamics"]
        if cfg.processed:
            proc = existing(cfg.processed, "inverse_dynamics.processed")
            produced = {}
        elif "process" in st:
            proc = folder["process"]
            produced = {proc: "process"}
        else:
            raise UserInputError("no input: set 'processed' or add a [process] stage", path=src,
                                 key="inverse_dynamics.processed")
        inputs = [proc]
        emg = None
        if cfg.emg_timing:
            emg = existing(cfg.emg_timing, "inverse_dynamics.emg_timing")
            inputs.append(emg)
        elif "sample_data" in st and not cfg.processed:
            # the generator writes the EMG timing table beside its trials
            emg = folder["sample_data"] / "emg_timing.csv"
            inputs.append(emg)
            produced[emg] = "sample_data"
        config = stage_config("inverse_dynamics", cfg.options, source=src, base_dir=pipeline.base_dir,
                              emg_timing=None if emg is None else str(emg))
        stages.append(Stage(key="inverse_dynamics", inputs=(*inputs, *_option_inputs(pipeline, "inverse_dynamics")),
                            parameters={"options": cfg.options}, output_dir=folder["inverse_dynamics"],
                            execute=functools.partial(_run_inverse_dynamics, config, proc), produced_by=produced))

    targets_dir = None
    if "inverse_dynamics" in st:
        targets_dir = folder["inverse_dynamics"]

    def stage_targets(name: str, cfg) -> tuple[Path, dict]:
        """The targets folder of stage ``name`` (its ``targets`` key, else the inverse_dynamics stage's) and what
        produces it.
        """
        if cfg.targets:
            return existing(cfg.targets, f"{name}.targets"), {}
        if targets_dir is not None:
            return targets_dir, {targets_dir: "inverse_dynamics"}
        raise UserInputError("no input: set 'targets' or add an [inverse_dynamics] stage", path=src,
                             key=f"{name}.targets")

    if "capacity" in st:
        cfg = st["capacity"]
        tdir, produced = stage_targets("capacity", cfg)
        # the runner owns the stage's (partial) folder: an interrupted run's files are replaced
        config = stage_config("capacity", cfg.options, source=src, base_dir=pipeline.base_dir, force=True)
        stages.append(Stage(key="capacity", inputs=(tdir, *_option_inputs(pipeline, "capacity")),
                            parameters={"options": cfg.options}, output_dir=folder["capacity"],
                            execute=functools.partial(_run_capacity, config, tdir), produced_by=produced))

    result_dirs = []
    runs: list[OptimizeRun] = []
    opt_targets, opt_produced = None, {}
    if "optimize" in st:
        cfg = st["optimize"]
        tdir, produced = stage_targets("optimize", cfg)
        runs = optimize_runs(pipeline)
        opt_targets, opt_produced = tdir, dict(produced)
        base_options = {k: v for k, v in cfg.options.items() if k != "config"}
        base_config = _option_inputs(pipeline, "optimize")
        for run in runs:
            inputs = [tdir, *base_config]
            crit_arg = run.criterion
            if run.criterion.endswith(".toml"):
                crit_path = existing(run.criterion, "optimize.criteria")
                inputs.append(crit_path)
                crit_arg = str(crit_path)
            if "initial" in run.overrides:
                inputs.append(Path(run.overrides["initial"]))
            fixed = {"criterion": crit_arg} if run.seed is None else {"criterion": crit_arg, "seed": run.seed}
            config = stage_config("optimize", base_options, source=src, base_dir=pipeline.base_dir, **fixed)
            config_file = base_config[0] if base_config else None

            run_optimize = functools.partial(_run_optimize, config, tdir, dict(run.overrides), config_file)

            odir = folder["optimize"] / run.label
            result_dirs.append(odir)
            stages.append(Stage(key=f"optimize.{run.label}", inputs=tuple(inputs),
                                parameters={"criterion": run.criterion, "options": cfg.options, "seed": run.seed,
                                            "overrides": run.overrides},
                                output_dir=odir, execute=run_optimize, produced_by=produced))

    if "report" in st:
        cfg = st["report"]
        produced = {}
        if cfg.results:
            rdirs = [existing(r, "report.results") for r in cfg.results]
        elif result_dirs:
            # one folder per criterion (the report keys its columns by criterion): the first seed's
            rdirs = [folder["optimize"] / r.label for r in runs if r.role == "main" and r.first_seed]
            produced.update({r: f"optimize.{r.name}" for r in rdirs})
        else:
            raise UserInputError("no input: set 'results' or add an [optimize] stage", path=src,
                                 key="report.results")
        if cfg.targets:
            tdir = existing(cfg.targets, "report.targets")
        elif targets_dir is not None:
            tdir = targets_dir
            produced[tdir] = "inverse_dynamics"
        else:
            raise UserInputError("no input: set 'targets' or add an [inverse_dynamics] stage", path=src,
                                 key="report.targets")
        config = stage_config("report", cfg.options, source=src, base_dir=pipeline.base_dir, targets=str(tdir))
        stages.append(Stage(key="report", inputs=(*rdirs, tdir, *_option_inputs(pipeline, "report")),
                            parameters={"options": cfg.options}, output_dir=folder["report"],
                            execute=functools.partial(_run_report, config, tuple(rdirs)), produced_by=produced))

    if "study" in st:
        stages += _study_stages(pipeline, runs, folder, opt_targets, opt_produced)
    return stages


RUN_CONFIG_NAME = "run_config.toml"
"""Configuration written into a run's folder when the pipeline varies it (start point, peak force, bounds)."""


@dataclasses.dataclass(frozen=True)
class OptimizeRun:
    """One optimisation of the pipeline: folder ``optimize/<label>/``.

    Attributes
    ----------
    label : str
    criterion : str
    seed : int or None
        None: the ``seed`` option (or the command's default).
    role : str
        ``main`` (criteria x seeds), ``start_point``, ``peak_force`` or ``emg_window``.
    overrides : dict
        Keys of the optimize configuration set for this run (``initial``, ``peak_force_scale``,
        ``problem.emg_window_sd``).
    first_seed : bool
        A main run with the first seed (the one the report and the sensitivity analyses compare with).
    detail : object
        The varied value (start-point file, force factor, SD window).
    """

    label: str
    criterion: str
    seed: int | None
    role: str = "main"
    overrides: dict = dataclasses.field(default_factory=dict)
    first_seed: bool = True
    detail: object = None


def optimize_runs(pipeline: Pipeline, /) -> list[OptimizeRun]:
    """Every optimisation of the pipeline: ``[optimize] criteria x seeds``, then the ``[study]`` runs."""
    cfg = pipeline.stages["optimize"]
    runs = []
    seeds = list(cfg.seeds) or [None]
    for crit in cfg.criteria:
        label = criterion_label(crit)
        for k, seed in enumerate(seeds):
            runs.append(OptimizeRun(label if not cfg.seeds else f"{label}_s{seed}", crit, seed, first_seed=k == 0))
    study = pipeline.stages.get("study")
    if study is None:
        return runs
    s0 = seeds[0]
    for k, sp in enumerate(study.start_points, start=1):
        path = pipeline.resolve(sp)
        if not path.is_file():
            raise UserInputError(f"start-point excitations not found: {path}", path=pipeline.path,
                                 key="study.start_points")
        runs.append(OptimizeRun(f"{study.start_point_criterion}_start{k}", study.start_point_criterion, s0,
                                "start_point", {"initial": str(path)}, detail=sp))
    for f in study.peak_force_scales:
        for c in study.peak_force_criteria:
            runs.append(OptimizeRun(f"{c}_fmax{round(100 * f):03d}", c, s0, "peak_force",
                                    {"peak_force_scale": float(f)}, detail=float(f)))
    if study.emg_window_sd > 0:
        c = study.emg_window_criterion
        runs.append(OptimizeRun(f"{c}_emgwindow", c, s0, "emg_window",
                                {"problem.emg_window_sd": float(study.emg_window_sd)},
                                detail=float(study.emg_window_sd)))
    labels = [r.label for r in runs]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise UserInputError(f"two optimisations would write optimize/{dup[0]}/", path=pipeline.path, key="study")
    return runs


def write_run_config(path: Path, /, *, base, overrides: dict) -> Path:
    """The optimize configuration of one run: ``base`` (a config TOML or None) with ``overrides`` applied.

    Relative file paths of ``base`` (``model``, ``initial``) are made absolute, so the written file works from
    the run's folder. Dotted override keys address a table (``problem.emg_window_sd``).
    """
    from cyclecli.config import load_toml
    from cyclecli.io.atomic import write_text_atomic

    raw = load_toml(base) if base is not None else {}
    for key in ("model", "initial"):
        if raw.get(key):
            p = Path(raw[key])
            raw[key] = str(p if p.is_absolute() else (Path(base).parent / p).resolve())
    for key, value in overrides.items():
        *tables, leaf = key.split(".")
        d = raw
        for t in tables:
            d = d.setdefault(t, {})
        d[leaf] = value
    return write_text_atomic(path, "# written by cyclecli run: the optimize configuration of this run\n"
                                   + _toml_text(raw))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _toml_text(raw: dict) -> str:
    flat = [f"{k} = {_toml_value(v)}" for k, v in raw.items() if not isinstance(v, dict)]
    out = "\n".join(flat) + ("\n" if flat else "")
    for k, v in raw.items():
        if isinstance(v, dict):
            out += f"\n[{k}]\n" + "".join(f"{kk} = {_toml_value(vv)}\n" for kk, vv in v.items())
    return out


def _study_stages(pipeline: Pipeline, runs, folder, targets_dir, targets_produced) -> list[Stage]:
    """``study.initial_state`` and ``study.report`` (see :mod:`cyclecli.stages.study`)."""
    from cyclecli.stages import study as analyses

    study = pipeline.stages["study"]
    out = pipeline.output_dir / "study"
    stages = []
    run_dir = {r.label: folder["optimize"] / r.label for r in runs}
    main = {r.criterion: run_dir[r.label] for r in runs if r.role == "main" and r.first_seed}
    produced = {d: f"optimize.{label}" for label, d in run_dir.items()}
    init_dir = None
    if study.initial_states:
        ref = main[study.reference_criterion]
        specs = tuple(dataclasses.asdict(s) for s in study.initial_states)
        init_dir = out / "initial_state"
        stages.append(Stage(key="study.initial_state", inputs=(ref,), parameters={"initial_states": list(specs)},
                            output_dir=init_dir, produced_by={ref: produced[ref]},
                            execute=functools.partial(_initial_state, ref, specs)))
    plan = analyses.StudyPlan(
        main={r.label: (r.criterion, r.seed, str(run_dir[r.label])) for r in runs if r.role == "main"},
        start_points={r.label: (str(r.detail), str(run_dir[r.label])) for r in runs if r.role == "start_point"},
        start_point_criterion=study.start_point_criterion,
        peak_force={r.label: (r.criterion, float(r.detail), str(run_dir[r.label])) for r in runs
                    if r.role == "peak_force"},
        emg_window={r.label: (r.criterion, float(r.detail), str(run_dir[r.label])) for r in runs
                    if r.role == "emg_window"},
        initial_state=str(init_dir) if init_dir is not None else "",
        negative_work_criteria=tuple(study.negative_work_criteria),
        negative_work_highlight=tuple(study.negative_work_highlight),
        figure3_criteria=tuple(study.figure3_criteria or pipeline.stages["optimize"].criteria),
        figure45_criteria=tuple(study.figure45_criteria), formats=tuple(study.formats))
    inputs = (*run_dir.values(), targets_dir, *((init_dir,) if init_dir is not None else ()))
    prod = {**produced, **targets_produced}
    if init_dir is not None:
        prod[init_dir] = "study.initial_state"
    stages.append(Stage(key="study.report", inputs=inputs, parameters={"plan": dataclasses.asdict(plan)},
                        output_dir=out / "report", produced_by=prod,
                        execute=functools.partial(_study_report, plan, targets_dir)))
    return stages


def _run_sample_data(config, out_dir, resume):
    from cyclecli.stages.sample_data import run_sample_data

    return run_sample_data(out_dir=out_dir, config=config)


def _run_process(src, config, trials, sample_data_dir, out_dir, resume):
    from cyclecli.stages.process import run_process

    trials = list(trials) if trials is not None else sorted(Path(sample_data_dir).glob("*.toml"))
    if not trials:
        raise UserInputError("no trial metadata files (*.toml) to process", path=src, key="process")
    return run_process(trials, out_dir=out_dir, config=config)


def _run_inverse_dynamics(config, processed, out_dir, resume):
    from cyclecli.stages.inverse_dynamics import run_inverse_dynamics

    return run_inverse_dynamics([processed], out_dir=out_dir, config=config)


def _run_capacity(config, targets_dir, out_dir, resume):
    from cyclecli.stages.capacity import run_capacity

    return run_capacity(targets_dir, out_dir=out_dir, config=config)


def _run_optimize(config, targets_dir, overrides, config_file, d, resume):
    """Execute one optimisation stage; an interruption (SIGINT, SIGTERM) becomes a KeyboardInterrupt."""
    from cyclecli.optimize.run import OptimizationInterrupted
    from cyclecli.stages import optimize as stage

    if overrides:
        config_file = write_run_config(d / RUN_CONFIG_NAME, base=config_file, overrides=overrides)
    # an interrupted stage's folder is continued if it holds a checkpoint (a fresh one is empty)
    config = dataclasses.replace(config, config=None if config_file is None else str(config_file),
                                 resume=stage.ResumeMode.AUTO if resume else stage.ResumeMode.NEVER)
    logger.info("running: optimize %s into %s", config.criterion, d)
    factory = STAGE_PROGRESS.get()
    try:
        with factory("optimize", config) if factory is not None else contextlib.nullcontext() as progress:
            return stage.run_optimize(str(targets_dir), out_dir=str(d), config=config, progress=progress)
    except OptimizationInterrupted as exc:
        logger.info("optimize %s interrupted (%s evaluations); the stage resumes from its checkpoint",
                    config.criterion, exc.n_eval)
        raise KeyboardInterrupt from None


def _run_report(config, result_dirs, out_dir, resume):
    from cyclecli.stages.report import run_report

    return run_report([str(r) for r in result_dirs], out_dir=str(out_dir), config=config)


def _initial_state(result_dir, specs, out_dir, resume):
    from cyclecli.stages.study import InitialStateConfig, run_initial_state

    run_initial_state(result_dir, out_dir=out_dir, config=InitialStateConfig(states=tuple(specs)))


def _study_report(plan, targets_dir, out_dir, resume):
    from cyclecli.stages.study import run_study_report

    run_study_report(targets_dir, out_dir=out_dir, config=plan)


def run_pipeline(pipeline: Pipeline, /, *, force: bool = False, only: str | None = None,
                 on_event=None, dry_run: bool = False, scheduler: str | None = None,
                 local_workers: int | None = None, progress=None) -> list[StageOutcome]:
    """Run a loaded pipeline (see :func:`cyclecli.pipeline.runner.run_stages` for ``force``, ``only``,
    ``on_event``, ``dry_run``, ``scheduler``, ``local_workers``); the state file is
    ``<output_dir>/pipeline_state.json``. ``progress``: see :data:`STAGE_PROGRESS` (serial runs).
    """
    stages = build_stages(pipeline)
    if not dry_run:
        pipeline.output_dir.mkdir(parents=True, exist_ok=True)
    token = STAGE_PROGRESS.set(progress)
    try:
        return run_stages(stages, state_path=pipeline.output_dir / STATE_FILE_NAME, force=force, only=only,
                          on_event=on_event, dry_run=dry_run, scheduler=scheduler, local_workers=local_workers)
    finally:
        STAGE_PROGRESS.reset(token)
