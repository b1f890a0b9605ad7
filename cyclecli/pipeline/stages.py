"""The study's stages, built from a pipeline file, each running one ``cyclecli`` command.

The stages invoke the click commands of the other stages programmatically (``command.main(args,
standalone_mode=False)``), so the pipeline uses exactly the command-line contract of docs/design.md and none of
the stages' internals. This is the one place where the pipeline layer calls into :mod:`cyclecli.cli`; the
commands are imported only when their stage is built.

Output layout (inside the pipeline's ``output_dir``)::

    sample_data/            cyclecli sample-data --out ...
    processed/              cyclecli process TRIAL.toml... --out ...
    inverse_dynamics/       cyclecli inverse-dynamics processed/ [--emg-timing FILE] --out ...   (targets)
    optimize/<criterion>/   cyclecli optimize --targets ... --criterion C --out ...
    report/                 cyclecli report RESULT_DIR... --targets ... --out ...
    pipeline_state.json     hashes of every stage (see cyclecli.pipeline.runner)
"""

from __future__ import annotations

import glob
import logging
from pathlib import Path

from cyclecli.errors import UserInputError
from cyclecli.pipeline.runner import STATE_FILE_NAME, Stage, StageOutcome, run_stages
from cyclecli.pipeline.schema import (
    STAGE_COMMANDS,
    Pipeline,
    criterion_label,
    options_to_args,
    path_options,
    stage_command,
)

logger = logging.getLogger(__name__)

STAGE_FOLDERS = {
    "sample_data": "sample_data",
    "process": "processed",
    "inverse_dynamics": "inverse_dynamics",
    "optimize": "optimize",
    "report": "report",
}
"""Stage name -> its subfolder of the pipeline's output folder."""


def invoke_command(name: str, args: list[str], /, *, source=None) -> None:
    """Run the command of stage ``name`` with ``args`` as if typed after ``cyclecli <command>``.

    Raises
    ------
    UserInputError
        The command's own user errors propagate unchanged; a click usage error (an option the command rejects)
        or a non-zero exit becomes one naming the stage.
    """
    import click

    command = stage_command(name, source=source)
    prog = f"cyclecli {STAGE_COMMANDS[name]}"
    logger.info("running: %s %s", prog, " ".join(args))
    try:
        rv = command.main(args=list(args), prog_name=prog, standalone_mode=False, obj={"verbose": 0})
    except click.UsageError as exc:
        raise UserInputError(f"'{prog}' rejected its arguments: {exc.format_message()}", path=source,
                             key=name) from None
    except click.Abort:
        raise KeyboardInterrupt from None
    if rv in (130, 143) and not isinstance(rv, bool):  # the command's own SIGINT / SIGTERM exit status
        raise KeyboardInterrupt
    if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
        raise UserInputError(f"'{prog}' exited with status {rv}", path=source, key=name)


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
        args = options_to_args("sample_data", cfg.options, base_dir=pipeline.base_dir)
        stages.append(Stage(
            key="sample_data", inputs=_option_inputs(pipeline, "sample_data"), parameters={"options": cfg.options},
            output_dir=folder["sample_data"],
            execute=lambda d, resume, a=args: invoke_command("sample_data", [*a, "--out", str(d)], source=src)))

    if "process" in st:
        cfg = st["process"]
        if cfg.trials:
            trials = []
            for pattern in cfg.trials:
                matches = sorted(glob.glob(str(pipeline.resolve(pattern))))
                if not matches:
                    raise UserInputError(f"no trial file matches {pattern!r}", path=src, key="process.trials")
                trials.extend(Path(m) for m in matches)
            trial_inputs = tuple(trials)
            produced = {}
            get_trials = lambda: list(trial_inputs)  # noqa: E731
            inputs = tuple(f for t in trial_inputs for f in trial_files(t))
        elif "sample_data" in st:
            sd = folder["sample_data"]
            inputs = (sd,)
            produced = {sd: "sample_data"}
            get_trials = lambda sd=sd: sorted(sd.glob("*.toml"))  # noqa: E731
        else:
            raise UserInputError("no input: set 'trials' or add a [sample_data] stage", path=src,
                                 key="process.trials")
        args = options_to_args("process", cfg.options, base_dir=pipeline.base_dir)

        def run_process(d, resume, a=args, get=get_trials):
            trials = get()
            if not trials:
                raise UserInputError("no trial metadata files (*.toml) to process", path=src, key="process")
            invoke_command("process", [*map(str, trials), *a, "--out", str(d)], source=src)

        params = {"options": cfg.options,
                  "trials": [str(t) for t in get_trials()] if cfg.trials else "sample_data"}
        stages.append(Stage(key="process", inputs=(*inputs, *_option_inputs(pipeline, "process")), parameters=params,
                            output_dir=folder["process"], execute=run_process, produced_by=produced))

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
        extra = []
        if cfg.emg_timing:
            emg = existing(cfg.emg_timing, "inverse_dynamics.emg_timing")
            inputs.append(emg)
            extra = ["--emg-timing", str(emg)]
        elif "sample_data" in st and not cfg.processed:
            # the generator writes the EMG timing table beside its trials
            emg = folder["sample_data"] / "emg_timing.csv"
            inputs.append(emg)
            produced[emg] = "sample_data"
            extra = ["--emg-timing", str(emg)]
        args = options_to_args("inverse_dynamics", cfg.options, base_dir=pipeline.base_dir) + extra

        def run_inverse(d, resume, a=args, proc=proc):
            invoke_command("inverse_dynamics", [str(proc), *a, "--out", str(d)], source=src)

        stages.append(Stage(key="inverse_dynamics", inputs=(*inputs, *_option_inputs(pipeline, "inverse_dynamics")),
                            parameters={"options": cfg.options},
                            output_dir=folder["inverse_dynamics"], execute=run_inverse, produced_by=produced))

    targets_dir = None
    if "inverse_dynamics" in st:
        targets_dir = folder["inverse_dynamics"]

    result_dirs = []
    if "optimize" in st:
        cfg = st["optimize"]
        if cfg.targets:
            tdir = existing(cfg.targets, "optimize.targets")
            produced = {}
        elif targets_dir is not None:
            tdir = targets_dir
            produced = {tdir: "inverse_dynamics"}
        else:
            raise UserInputError("no input: set 'targets' or add an [inverse_dynamics] stage", path=src,
                                 key="optimize.targets")
        args = options_to_args("optimize", cfg.options, base_dir=pipeline.base_dir)
        for crit in cfg.criteria:
            label = criterion_label(crit)
            inputs = [tdir, *_option_inputs(pipeline, "optimize")]
            crit_arg = crit
            if crit.endswith(".toml"):
                crit_path = existing(crit, "optimize.criteria")
                inputs.append(crit_path)
                crit_arg = str(crit_path)

            def run_optimize(d, resume, a=args, c=crit_arg, t=tdir):
                # an interrupted stage's folder is continued if it holds a checkpoint (a fresh one is empty)
                res = ["--resume", "auto"] if resume else []
                invoke_command("optimize", ["--targets", str(t), "--criterion", c, *a, *res, "--out", str(d)],
                               source=src)

            odir = folder["optimize"] / label
            result_dirs.append(odir)
            stages.append(Stage(key=f"optimize.{label}", inputs=tuple(inputs),
                                parameters={"criterion": crit, "options": cfg.options}, output_dir=odir,
                                execute=run_optimize, produced_by=produced))

    if "report" in st:
        cfg = st["report"]
        produced = {}
        if cfg.results:
            rdirs = [existing(r, "report.results") for r in cfg.results]
        elif result_dirs:
            rdirs = result_dirs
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
        args = options_to_args("report", cfg.options, base_dir=pipeline.base_dir)

        def run_report(d, resume, a=args, r=tuple(rdirs), t=tdir):
            invoke_command("report", [*map(str, r), "--targets", str(t), *a, "--out", str(d)], source=src)

        stages.append(Stage(key="report", inputs=(*rdirs, tdir, *_option_inputs(pipeline, "report")),
                            parameters={"options": cfg.options},
                            output_dir=folder["report"], execute=run_report, produced_by=produced))
    return stages


def run_pipeline(pipeline: Pipeline, /, *, force: bool = False, only: str | None = None,
                 on_event=None, dry_run: bool = False) -> list[StageOutcome]:
    """Run a loaded pipeline (see :func:`cyclecli.pipeline.runner.run_stages` for ``force``, ``only``,
    ``on_event``, ``dry_run``); the state file is ``<output_dir>/pipeline_state.json``.
    """
    stages = build_stages(pipeline)
    if not dry_run:
        pipeline.output_dir.mkdir(parents=True, exist_ok=True)
    return run_stages(stages, state_path=pipeline.output_dir / STATE_FILE_NAME, force=force, only=only,
                      on_event=on_event, dry_run=dry_run)
