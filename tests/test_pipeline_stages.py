"""A tiny pipeline of real stages (process + inverse dynamics on three sample trials): skipping and --force."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.pipeline.schema import load_pipeline
from cyclecli.pipeline.stages import build_stages, trial_files


@pytest.fixture()
def tiny(tmp_path, sample_data_dir):
    trials = sorted(sample_data_dir.glob("S0[1-3]_T1.toml"))
    if len(trials) < 3:
        pytest.skip("sample_data/ not present")
    data = tmp_path / "data"
    data.mkdir()
    for t in trials:
        for f in trial_files(t):
            shutil.copy(f, data / f.name)
    shutil.copy(sample_data_dir / "emg_timing.csv", data / "emg_timing.csv")
    p = tmp_path / "tiny.toml"
    p.write_text('[pipeline]\nname = "tiny"\noutput_dir = "out"\n\n[process]\ntrials = ["data/*.toml"]\n\n'
                 '[inverse_dynamics]\nemg_timing = "data/emg_timing.csv"\n')
    return p


def run(*args):
    r = CliRunner().invoke(cli, ["run", *map(str, args)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r.output


def state(p):
    return json.loads((p.parent / "out" / "pipeline_state.json").read_text())["stages"]


def test_trial_inputs_are_the_toml_and_its_data_files(tiny):
    stages = build_stages(load_pipeline(tiny))
    names = sorted(p.name for p in stages[0].inputs)
    assert names == sorted(f"S0{i}_T1.{ext}" for i in (1, 2, 3) for ext in ("toml", "video.csv", "analog.csv"))


def test_real_stages_skip_rerun_and_force(tiny):
    out = run(tiny)
    assert "[1/2] process: done" in out and "[2/2] inverse_dynamics: done" in out
    targets = tiny.parent / "out" / "inverse_dynamics" / "targets.parquet"
    assert targets.exists() and (tiny.parent / "out" / "processed").is_dir()
    first = state(tiny)

    out = run(tiny)
    assert out.count("up to date, skipped") == 2
    assert state(tiny) == first

    # a new cutoff changes the processed output -> both stages rerun
    tiny.write_text(tiny.read_text().replace('trials = ["data/*.toml"]',
                                             'trials = ["data/*.toml"]\nmarker_cutoff_hz = 7.0'))
    out = run(tiny)
    assert "process: running (inputs or parameters changed)" in out and "inverse_dynamics: running" in out
    second = state(tiny)
    assert second["process"]["input_hash"] != first["process"]["input_hash"]
    assert second["inverse_dynamics"]["input_hash"] != first["inverse_dynamics"]["input_hash"]

    out = run(tiny, "--only", "inverse_dynamics", "--force")
    assert "process" not in out.split("inverse_dynamics: running")[0].split("output in")[-1]
    assert state(tiny)["process"] == second["process"]
    assert state(tiny)["inverse_dynamics"]["finished_utc"] >= second["inverse_dynamics"]["finished_utc"]


def test_missing_trial_data_file_is_a_user_error(tiny):
    (tiny.parent / "data" / "S02_T1.analog.csv").unlink()
    r = CliRunner().invoke(cli, ["run", str(tiny)])
    assert r.exit_code == 2 and "S02_T1.analog.csv" in r.output


def test_sample_data_stage_feeds_process_and_inverse(tmp_path):
    p = tmp_path / "gen.toml"
    p.write_text('[pipeline]\nname = "gen"\noutput_dir = "out"\n\n[sample_data]\nn_subjects = 2\nduration_s = 4.0\n'
                 '\n[process]\n\n[inverse_dynamics]\n')
    out = run(p)
    assert "[3/3] inverse_dynamics: done" in out
    assert (tmp_path / "out" / "inverse_dynamics" / "emg_targets.parquet").exists()
    assert run(p).count("up to date, skipped") == 3


def test_whole_pipeline_with_a_stand_in_optimizer(tiny, monkeypatch):
    """process -> inverse dynamics -> optimize (stand-in writing result files) -> report; an interrupted
    optimisation is resumed from its partial folder."""
    from fixtures_results import write_result

    import cyclecli.pipeline.stages as stages_mod
    import cyclecli.stages.optimize as optimize_stage
    from cyclecli.stages.optimize import ResumeMode

    calls = []
    interrupt = {"J7": True}

    def fake(targets, /, *, out_dir, config, progress=None):
        crit, out = config.criterion, Path(out_dir)
        calls.append((crit, config.resume is ResumeMode.AUTO))
        assert Path(targets).name == "inverse_dynamics" and config.maxevl == 10
        if interrupt.get(crit):
            interrupt[crit] = False
            (out / "checkpoint.json").write_text("{}")
            raise KeyboardInterrupt
        write_result(out, crit, error_scale=2.0 if crit == "J7" else 1.0)

    monkeypatch.setattr(optimize_stage, "run_optimize", fake)
    tiny.write_text(tiny.read_text() + '\n[optimize]\ncriteria = ["J6", "J7"]\nmaxevl = 10\n\n'
                    '[report]\nformats = ["png"]\n')
    pipe = load_pipeline(tiny)
    with pytest.raises(KeyboardInterrupt):
        stages_mod.run_pipeline(pipe)
    assert (tiny.parent / "out" / "optimize" / "J7.partial" / "checkpoint.json").exists()
    res = {o.key: o.status for o in stages_mod.run_pipeline(pipe)}
    assert res == {"process": "skipped", "inverse_dynamics": "skipped", "optimize.J6": "skipped",
                   "optimize.J7": "ran", "report": "ran"}
    assert calls == [("J6", False), ("J7", False), ("J7", True)]
    t2 = (tiny.parent / "out" / "report" / "table2.csv").read_text().splitlines()[0]
    assert t2 == "quantity,unit,J6,J7"
