"""The pipeline file: TOML -> frozen dataclasses, strictly.

A pipeline file has a ``[pipeline]`` table and one table per stage, in any order; stages run in the fixed order
of :data:`STAGE_ORDER` and every stage is optional::

    [pipeline]
    name = "quickstart"
    output_dir = "../out/quickstart"      # relative to this file

    [process]
    trials = ["../sample_data/*.toml"]    # globs relative to this file (default: the sample_data stage's output)

    [inverse_dynamics]
    emg_timing = "../sample_data/emg_timing.csv"

    [capacity]                            # optional: cyclecli capacity on the targets (docs/muscle-model.md)

    [optimize]
    criteria = ["J6", "J7"]               # J1..J7, or paths of user-defined criterion TOML files
    maxevl = 3000                         # any option of `cyclecli optimize`, spelled as its Python name

    [report]
    muscle_criterion = "J7"

Keys of a stage table are either the structural keys of its dataclass below (its inputs) or fields of the
stage's configuration (:data:`STAGE_CONFIGS`: ``cyclecli.stages.<stage>``; the options of ``cyclecli <command>
--help`` spelled as their Python names), checked against that dataclass when the file is loaded: an unknown
stage, an unknown key or a value of the wrong type is a :class:`~cyclecli.errors.UserInputError` naming the key.
Options that the pipeline sets itself (``out``, ``targets``, ``criterion``...) are refused.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

from cyclecli.config import from_mapping, load_toml
from cyclecli.errors import UserInputError

STAGE_ORDER = ("sample_data", "process", "inverse_dynamics", "capacity", "optimize", "report", "study")
"""Stage names in execution order."""

PIPELINE_ONLY_STAGES = ("study",)
"""Stages without a configuration dataclass of their own (their keys are all structural)."""

STAGE_CONFIGS = {
    "sample_data": ("cyclecli.stages.sample_data", "SampleDataConfig"),
    "process": ("cyclecli.stages.process", "ProcessStageConfig"),
    "inverse_dynamics": ("cyclecli.stages.inverse_dynamics", "InverseDynamicsConfig"),
    "capacity": ("cyclecli.stages.capacity", "CapacityConfig"),
    "optimize": ("cyclecli.stages.optimize", "OptimizeStageConfig"),
    "report": ("cyclecli.stages.report", "ReportConfig"),
}
"""Stage name -> (module, name) of the frozen configuration dataclass of its ``run_<stage>`` function."""

STAGE_COMMANDS = {
    "sample_data": "sample-data",
    "process": "process",
    "inverse_dynamics": "inverse-dynamics",
    "capacity": "capacity",
    "optimize": "optimize",
    "report": "report",
}
"""Stage name -> the ``cyclecli`` command of the same stage (named in error messages)."""


@dataclasses.dataclass(frozen=True)
class PipelineInfo:
    """The ``[pipeline]`` table.

    Attributes
    ----------
    name : str
        Short name, shown in progress output.
    output_dir : str
        Output folder, relative to the pipeline file; each stage writes a subfolder and the state file lives here.
    description : str
        Free text.
    """

    name: str
    output_dir: str
    description: str = ""


@dataclasses.dataclass(frozen=True)
class SampleDataStage:
    """``[sample_data]``: generate the synthetic data set (all keys are options of ``cyclecli sample-data``)."""

    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ProcessStage:
    """``[process]``.

    Attributes
    ----------
    trials : tuple of str
        Trial metadata TOML files or globs, relative to the pipeline file. Empty: the ``*.toml`` files written by
        the ``sample_data`` stage.
    options : dict
        Options of ``cyclecli process``.
    """

    trials: tuple[str, ...] = ()
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class InverseDynamicsStage:
    """``[inverse_dynamics]``.

    Attributes
    ----------
    processed : str
        Folder of processed trials, relative to the pipeline file. Empty: the ``process`` stage's output.
    emg_timing : str
        EMG onset/offset timing table (CSV), relative to the pipeline file. Empty: the ``emg_timing.csv`` written
        by the ``sample_data`` stage when there is one, else the command's default table.
    options : dict
        Options of ``cyclecli inverse-dynamics``.
    """

    processed: str = ""
    emg_timing: str = ""
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class OptimizeStage:
    """``[optimize]``: one optimisation per criterion, each its own up-to-date unit.

    Attributes
    ----------
    criteria : tuple of str
        ``"J1"``..``"J7"``, ``"JNEG"``, ``"J4EMG"`` or paths (relative to the pipeline file, ending in
        ``.toml``) of user-defined criteria.
    targets : str
        Targets folder, relative to the pipeline file. Empty: the ``inverse_dynamics`` stage's output.
    seeds : tuple of int
        Empty: one run per criterion (seed from the ``seed`` option), in ``optimize/<criterion>/``. Otherwise one
        run per criterion and seed, in ``optimize/<criterion>_s<seed>/`` (the ``seed`` option is then refused).
    options : dict
        Options of ``cyclecli optimize`` (budget, workers, schedule...), shared by all criteria.
    """

    criteria: tuple[str, ...]
    targets: str = ""
    seeds: tuple[int, ...] = ()
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class CapacityStage:
    """``[capacity]``: the moment-capacity check of the model at the targets (``cyclecli capacity``).

    Attributes
    ----------
    targets : str
        Targets folder, relative to the pipeline file. Empty: the ``inverse_dynamics`` stage's output.
    options : dict
        Options of ``cyclecli capacity``.
    """

    targets: str = ""
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ReportStage:
    """``[report]``.

    Attributes
    ----------
    results : tuple of str
        Optimisation result folders, relative to the pipeline file. Empty: the ``optimize`` stage's outputs.
    targets : str
        Targets folder. Empty: the ``inverse_dynamics`` stage's output.
    options : dict
        Options of ``cyclecli report``.
    """

    results: tuple[str, ...] = ()
    targets: str = ""
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class InitialStateSpec:
    """One initial state of the initial-state sensitivity analysis (NH98, Methods: "the simulation results were
    insensitive to the initial state"); unset values are those of :func:`cyclecli.model.simulate.initial_state`.

    Attributes
    ----------
    name : str
    cadence_rpm : float, optional
        Initial crank speed (sets the initial musculotendon velocities).
    pedal_angle_offset_deg : float
        Offset of the initial pedal angles (sets the initial musculotendon lengths).
    activation : float, optional
        Initial activation of every muscle (default: the excitations at the start).
    fiber_length_scale : float
        Factor on the equilibrium initial fibre lengths (a state off the fibre-tendon equilibrium).
    """

    name: str
    cadence_rpm: float | None = None
    pedal_angle_offset_deg: float = 0.0
    activation: float | None = None
    fiber_length_scale: float = 1.0


@dataclasses.dataclass(frozen=True)
class StudyStage:
    """``[study]``: the robustness checks and post-hoc analyses of NH98 (Results and Discussion).

    Adds optimisation runs to the ``optimize`` stage (each its own up-to-date unit, with the first seed of
    ``[optimize] seeds``) and two stages of its own: ``study.initial_state`` and ``study.report``.

    Attributes
    ----------
    start_points : tuple of str
        Excitation TOML files (relative to the pipeline file): ``start_point_criterion`` re-optimised from each
        (runs ``<C>_start<k>``); NH98: "the initial controls had no influence on the resulting rms errors".
    start_point_criterion : str
    peak_force_scales : tuple of float
        Factors on every actuator's peak isometric force (NH98: 0.9 and 1.1); ``peak_force_criteria``
        re-optimised with each (runs ``<C>_fmax<100 x factor>``).
    peak_force_criteria : tuple of str
    emg_window_sd : float
        > 0: ``emg_window_criterion`` started at the mean EMG timing and confined to +- this many SD of it per
        group (NH98 Discussion: 2; run ``<C>_emgwindow``). 0: no such run.
    emg_window_criterion : str
    initial_states : tuple of InitialStateSpec
        Initial states for ``study.initial_state``: the optimum excitations of ``reference_criterion`` are
        simulated from each and from the default state; the largest difference of the 4th-revolution curves is
        reported. Empty: no such stage.
    reference_criterion : str
        Criterion whose optimum the initial-state analysis uses.
    negative_work_criteria : tuple of str
        Criteria of the negative-muscle-work table (NH98 Discussion: J6 and J7).
    negative_work_highlight : tuple of str
        Muscles singled out in that table (NH98: BFsh and PSOAS, "iliopsoas").
    figure3_criteria : tuple of str
        Criteria drawn in the study's Figure 3 (any of the runs); empty: all of ``[optimize] criteria``.
    figure45_criteria : tuple of str
        Criteria of the study's Figures 4 and 5 (NH98: J6, J7 and the post-hoc criterion).
    formats : tuple of str
        Figure formats (``png``, ``pdf``).
    """

    start_points: tuple[str, ...] = ()
    start_point_criterion: str = "J7"
    peak_force_scales: tuple[float, ...] = ()
    peak_force_criteria: tuple[str, ...] = ("J6", "J7")
    emg_window_sd: float = 0.0
    emg_window_criterion: str = "J6"
    initial_states: tuple[InitialStateSpec, ...] = ()
    reference_criterion: str = "J7"
    negative_work_criteria: tuple[str, ...] = ("J6", "J7")
    negative_work_highlight: tuple[str, ...] = ("BFsh", "PSOAS")
    figure3_criteria: tuple[str, ...] = ()
    figure45_criteria: tuple[str, ...] = ("J6", "J7", "JNEG")
    formats: tuple[str, ...] = ("png", "pdf")
    options: dict = dataclasses.field(default_factory=dict)


STAGE_TYPES = {
    "sample_data": SampleDataStage,
    "process": ProcessStage,
    "inverse_dynamics": InverseDynamicsStage,
    "capacity": CapacityStage,
    "optimize": OptimizeStage,
    "report": ReportStage,
    "study": StudyStage,
}

RESERVED_OPTIONS = {
    "sample_data": {"out"},
    "process": {"out", "trials"},
    "inverse_dynamics": {"out", "emg_timing", "processed"},
    "capacity": {"out", "targets", "force"},
    "optimize": {"out", "targets", "criterion", "resume", "force"},
    "report": {"out", "targets", "result_dirs", "results"},
    "study": set(),
}
"""Options the pipeline sets itself; a stage table may not set them."""


@dataclasses.dataclass(frozen=True)
class Pipeline:
    """A loaded, validated pipeline file.

    Attributes
    ----------
    path : Path
        The pipeline file (absolute); relative paths inside it are relative to its folder.
    info : PipelineInfo
    stages : dict
        Stage name -> stage dataclass, only the stages present, in :data:`STAGE_ORDER`.
    """

    path: Path
    info: PipelineInfo
    stages: dict

    @property
    def base_dir(self) -> Path:
        """Folder that relative paths of the pipeline file are relative to."""
        return self.path.parent

    @property
    def output_dir(self) -> Path:
        """The pipeline's output folder (absolute)."""
        return (self.base_dir / self.info.output_dir).resolve()

    def resolve(self, relative: str, /) -> Path:
        """A path of the pipeline file made absolute."""
        return (self.base_dir / relative).resolve()


def load_pipeline(path, /) -> Pipeline:
    """Read and validate a pipeline file.

    Parameters
    ----------
    path : path-like
        The pipeline TOML file.

    Returns
    -------
    Pipeline

    Raises
    ------
    UserInputError
        Missing file, TOML syntax error, missing ``[pipeline]`` table, unknown stage, unknown or reserved key,
        a value of the wrong type or one its stage configuration rejects.
    """
    path = Path(path).resolve()
    raw = load_toml(path)
    if "pipeline" not in raw:
        raise UserInputError("missing the [pipeline] table (name, output_dir)", path=path, key="pipeline")
    unknown = [k for k in raw if k != "pipeline" and k not in STAGE_TYPES]
    if unknown:
        raise UserInputError(f"unknown stage '{unknown[0]}'; stages: {', '.join(STAGE_ORDER)}", path=path,
                             key=unknown[0])
    info = from_mapping(PipelineInfo, raw["pipeline"], source=path, section="pipeline")
    if not info.output_dir.strip():
        raise UserInputError("output_dir must not be empty", path=path, key="pipeline.output_dir")
    stages = {}
    for name in STAGE_ORDER:
        if name not in raw:
            continue
        section = raw[name]
        if not isinstance(section, dict):
            raise UserInputError("expected a table", path=path, key=name)
        cls = STAGE_TYPES[name]
        structural = {f.name for f in dataclasses.fields(cls)} - {"options"}
        fixed = {k: v for k, v in section.items() if k in structural}
        options = {k: v for k, v in section.items() if k not in structural}
        if "options" in options:
            raise UserInputError("write command options directly in the stage table, not under 'options'",
                                 path=path, key=f"{name}.options")
        if name in PIPELINE_ONLY_STAGES and options:
            allowed = sorted(structural)
            raise UserInputError(f"unknown key; keys of [{name}]: {', '.join(allowed)}", path=path,
                                 key=f"{name}.{next(iter(options))}")
        stage = from_mapping(cls, fixed, source=path, section=name)
        if name not in PIPELINE_ONLY_STAGES:
            validate_options(name, options, source=path)
        stages[name] = dataclasses.replace(stage, options=dict(options))
    if "optimize" in stages:
        crits = stages["optimize"].criteria
        if not crits:
            raise UserInputError("list at least one criterion", path=path, key="optimize.criteria")
        from cyclecli.optimize.criteria import NAMED_CRITERIA

        for c in crits:
            if c not in NAMED_CRITERIA and not c.endswith(".toml"):
                raise UserInputError(f"unknown criterion {c!r}; expected one of {', '.join(NAMED_CRITERIA)} or a "
                                     "criterion .toml file", path=path, key="optimize.criteria")
        labels = [criterion_label(c) for c in crits]
        if len(set(labels)) != len(labels):
            raise UserInputError(f"criteria must be distinct, found {list(crits)}", path=path,
                                 key="optimize.criteria")
        seeds = stages["optimize"].seeds
        if seeds and "seed" in stages["optimize"].options:
            raise UserInputError("give either 'seed' or 'seeds', not both", path=path, key="optimize.seed")
        if len(set(seeds)) != len(seeds):
            raise UserInputError(f"seeds must be distinct, found {list(seeds)}", path=path, key="optimize.seeds")
    if "study" in stages:
        _check_study(stages, path)
    return Pipeline(path=path, info=info, stages=stages)


def _check_study(stages: dict, path: Path) -> None:
    from cyclecli.optimize.criteria import NAMED_CRITERIA

    st = stages["study"]
    if "optimize" not in stages:
        raise UserInputError("the [study] stage needs an [optimize] stage", path=path, key="study")
    crits = set(stages["optimize"].criteria)
    for key in ("start_point_criterion", "emg_window_criterion", "reference_criterion"):
        c = getattr(st, key)
        if c not in NAMED_CRITERIA:
            raise UserInputError(f"unknown criterion {c!r}; expected one of {', '.join(NAMED_CRITERIA)}",
                                 path=path, key=f"study.{key}")
    for key in ("peak_force_criteria",):
        for c in getattr(st, key):
            if c not in NAMED_CRITERIA:
                raise UserInputError(f"unknown criterion {c!r}", path=path, key=f"study.{key}")
    for key in ("negative_work_criteria", "figure3_criteria", "figure45_criteria"):
        for c in getattr(st, key):
            if c not in crits:
                raise UserInputError(f"criterion {c!r} is not in [optimize] criteria", path=path, key=f"study.{key}")
    if st.initial_states and st.reference_criterion not in crits:
        raise UserInputError(f"reference_criterion {st.reference_criterion!r} is not in [optimize] criteria",
                             path=path, key="study.reference_criterion")
    for f in st.peak_force_scales:
        if not 0.5 <= f <= 2.0 or f == 1.0:
            raise UserInputError(f"expected factors in [0.5, 2] other than 1, found {f!r}", path=path,
                                 key="study.peak_force_scales")
    bad = [f for f in st.formats if f not in ("png", "pdf")]
    if bad or not st.formats:
        raise UserInputError(f"expected formats among png, pdf, found {list(st.formats)}", path=path,
                             key="study.formats")
    if not st.emg_window_sd >= 0:
        raise UserInputError("expected a number >= 0", path=path, key="study.emg_window_sd")
    names = [s.name for s in st.initial_states]
    if len(set(names)) != len(names) or "default" in names:
        raise UserInputError("initial state names must be distinct and not 'default'", path=path,
                             key="study.initial_states")


def criterion_label(criterion: str, /) -> str:
    """Result subfolder name of a criterion: ``"J7"`` or the stem of a user-defined criterion file."""
    return Path(criterion).stem if criterion.endswith(".toml") else criterion


def stage_config_type(name: str, /) -> type:
    """The configuration dataclass of stage ``name`` (imported on demand)."""
    module, cls = STAGE_CONFIGS[name]
    return getattr(importlib.import_module(module), cls)


def _path_fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.metadata.get("path")}


def validate_options(name: str, options: dict, /, *, source=None) -> None:
    """Check the options of stage ``name`` against its configuration dataclass (names, types, enum values and the
    dataclass's own checks).

    Raises
    ------
    UserInputError
        Naming ``<stage>.<key>`` for an unknown, reserved or ill-typed option.
    """
    stage_config(name, options, source=source)


def stage_config(name: str, options: dict, /, *, source=None, base_dir=None, **fixed):
    """The configuration of stage ``name`` from its (pipeline-table) ``options`` and the values the pipeline sets
    itself (``fixed``: ``targets``, ``criterion``, ``resume``...).

    Path-valued fields (``metadata={"path": True}``) given in ``options`` are resolved against ``base_dir`` (the
    pipeline file's folder) when it is given, so a pipeline runs the same from any working directory.

    Raises
    ------
    UserInputError
        Naming ``<stage>.<key>`` for an unknown, reserved or ill-typed option.
    """
    cls = stage_config_type(name)
    fields = {f.name for f in dataclasses.fields(cls)}
    reserved = RESERVED_OPTIONS[name]
    for key, value in options.items():
        where = f"{name}.{key}"
        if key in reserved:
            raise UserInputError("is set by the pipeline itself and may not be given", path=source, key=where)
        if key not in fields:
            allowed = sorted(fields - reserved)
            raise UserInputError(f"unknown key; options of 'cyclecli {STAGE_COMMANDS[name]}': "
                                 f"{', '.join(allowed) or '(none)'}", path=source, key=where)
        if isinstance(value, dict):
            raise UserInputError("expected a value, found a table", path=source, key=where)
    values = dict(options)
    if base_dir is not None:
        for key, paths in path_options(name, options, base_dir=base_dir).items():
            values[key] = str(paths[0])
    values.update(fixed)
    try:
        return from_mapping(cls, values, source=source, section=name)
    except UserInputError as exc:
        if exc.path is not None:
            raise
        # a check of the dataclass itself: its key is the field (or the command's option) name
        key = exc.key.lstrip("-").replace("-", "_") if exc.key else None
        raise UserInputError(exc.detail, path=source, key=f"{name}.{key}" if key else name) from None


def path_options(name: str, options: dict, /, *, base_dir) -> dict:
    """Options of stage ``name`` that name a file (path-valued fields of its configuration), resolved against
    ``base_dir`` (the pipeline file's folder): option -> list of absolute paths.
    """
    paths = _path_fields(stage_config_type(name))
    return {key: [(Path(base_dir) / str(value)).resolve()] for key, value in options.items()
            if key in paths and value is not None}
