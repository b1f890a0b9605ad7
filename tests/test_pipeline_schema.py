"""Pipeline files: strict schema, errors name the key; the shipped pipelines load."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from fixtures_results import study

from cyclecli.errors import UserInputError
from cyclecli.pipeline.schema import load_pipeline, stage_config
from cyclecli.pipeline.stages import build_stages

PIPELINES = Path(__file__).resolve().parents[1] / "pipelines"


def write(tmp_path, text, name="p.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def report_pipeline(tmp_path, extra=""):
    targets, dirs = study(tmp_path)
    results = ", ".join(f'"{d.relative_to(tmp_path).as_posix()}"' for d in dirs)
    return write(tmp_path, f"""
        [pipeline]
        name = "tiny"
        output_dir = "out"

        [report]
        results = [{results}]
        targets = "targets"
        {extra}
        """)


@pytest.mark.parametrize("body, key", [
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimise]\ncriteria = ["J7"]\n', "[optimise]"),
    ('[pipeline]\nname = "x"\n', "[pipeline.output_dir]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\ncolour = 1\n', "[pipeline.colour]"),
    ('[report]\nresults = ["r"]\n', "[pipeline]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nresults = "r"\n', "[report.results]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nmuscle_criteria = "J7"\n', "[report.muscle_criteria]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nout = "elsewhere"\n', "[report.out]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nformats = "png"\n', "[report.formats]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nformats = ["svg"]\n', "[report.formats]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\noptions = {a = 1}\n', "[report.options]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\nbroken', "invalid TOML"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J8"]\n', "[optimize.criteria]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J7", "J7"]\n', "[optimize.criteria]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J7"]\nmaxevl = 0\n', "[optimize.maxevl]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J7"]\nresume = true\n',
     "[optimize.resume]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J7"]\nresume = "auto"\n',
     "[optimize.resume]"),
    ('[pipeline]\nname = "x"\noutput_dir = "o"\n[optimize]\ncriteria = ["J7"]\nforce = true\n',
     "[optimize.force]"),
])
def test_malformed_pipelines_name_the_key(tmp_path, body, key):
    p = write(tmp_path, body)
    with pytest.raises(UserInputError) as exc:
        load_pipeline(p)
    assert key in str(exc.value) and str(p) in str(exc.value)


def test_missing_input_names_the_key(tmp_path):
    p = write(tmp_path, '[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\nresults = ["nowhere"]\n'
                        'targets = "t"\n')
    with pytest.raises(UserInputError, match=r"\[report.results\].*input not found"):
        build_stages(load_pipeline(p))
    p = write(tmp_path, '[pipeline]\nname = "x"\noutput_dir = "o"\n[report]\n')
    with pytest.raises(UserInputError, match=r"\[report.results\].*no input"):
        build_stages(load_pipeline(p))


def test_report_pipeline_builds_one_stage_with_its_options(tmp_path):
    p = report_pipeline(tmp_path, extra='muscle_criterion = "J6"\nformats = ["png"]')
    pipe = load_pipeline(p)
    assert pipe.output_dir == (tmp_path / "out").resolve()
    stages = build_stages(pipe)
    assert [s.key for s in stages] == ["report"]
    from cyclecli.report.build import FigureFormat
    from cyclecli.stages.report import ReportConfig

    assert stage_config("report", pipe.stages["report"].options) == ReportConfig(muscle_criterion="J6",
                                                                                formats=(FigureFormat.PNG,))


@pytest.mark.parametrize("name", ["quickstart.toml", "neptune_hull_1998.toml"])
def test_shipped_pipelines_load(name):
    path = PIPELINES / name
    if not path.exists():
        pytest.skip(f"{path} not written yet")
    try:
        pipe = load_pipeline(path)
    except UserInputError as exc:
        if "not installed" in str(exc):
            pytest.skip(str(exc))
        raise
    assert "report" in pipe.stages and "optimize" in pipe.stages


@pytest.mark.parametrize("name", ["sample_data", "process", "inverse_dynamics", "optimize", "report"])
def test_stage_config_is_the_command_s_options(name):
    """A pipeline stage table is checked against the stage's configuration dataclass; that dataclass has the
    command's options (names, defaults, enum choices), so a pipeline key and a command-line option are one thing.
    """
    import dataclasses
    import enum
    import importlib
    import typing

    import click

    from cyclecli.cli.main import COMMANDS
    from cyclecli.pipeline.schema import STAGE_COMMANDS, stage_config_type

    cls = stage_config_type(name)
    command = importlib.import_module(COMMANDS[STAGE_COMMANDS[name]][0]).command
    # the logging options (-v, -q, --log-file; expose_value False) are added to every command when the group
    # loads it, and are not stage settings
    options = {p.name: p for p in command.params if isinstance(p, click.Option) and p.expose_value}
    inputs = {"out", "out_dir"} | ({"targets"} if name == "optimize" else set())
    fields = {f.name: f for f in dataclasses.fields(cls)}
    assert set(fields) == set(options) - inputs
    hints = typing.get_type_hints(cls)
    for key, f in fields.items():
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = lambda v: v.value if isinstance(v, enum.Enum) else v  # noqa: E731
        expected = options[key].default
        if options[key].is_flag:  # explicit, so every click version reports it (8.5 gives UNSET for none)
            assert isinstance(expected, bool), key
        if options[key].required:  # set by the pipeline (targets of the report)
            continue
        if not isinstance(expected, (str, int, float, bool, list, tuple, type(None))):  # click's "no default"
            expected = () if options[key].multiple else None
        expected = tuple(expected) if isinstance(expected, (list, tuple)) else expected
        got = tuple(value(v) for v in default) if isinstance(default, tuple) else value(default)
        assert got == expected, key
        if isinstance(options[key].type, click.Choice):
            enums = [a for a in typing.get_args(hints[key]) or (hints[key],) if isinstance(a, type)]
            enums += [b for a in typing.get_args(hints[key]) for b in typing.get_args(a) if isinstance(b, type)]
            choices = [[m.value for m in e] for e in enums if issubclass(e, enum.Enum)]
            assert choices == [list(options[key].type.choices)], key


def test_stage_config_resolves_its_paths_against_the_pipeline_folder(tmp_path):
    cfg = stage_config("optimize", {"config": "sub/opt.toml", "maxevl": 7}, base_dir=tmp_path, criterion="J6")
    assert cfg.config == str((tmp_path / "sub" / "opt.toml").resolve())
    assert (cfg.maxevl, cfg.criterion, cfg.seed) == (7, "J6", 0)
    with pytest.raises(UserInputError, match=r"\[optimize.workers\]"):
        stage_config("optimize", {"workers": 0}, source=tmp_path / "p.toml")


def test_optimize_method_is_a_pipeline_key():
    from cyclecli.optimize.run import Method

    assert stage_config("optimize", {"method": "cmaes"}, criterion="J6").method is Method.CMAES
    assert stage_config("optimize", {}, criterion="J6").method is None  # the configuration's (anneal)
    with pytest.raises(UserInputError, match="optimize.method"):
        stage_config("optimize", {"method": "simplex"}, criterion="J6")
