"""Logs and progress in batch jobs: -q and --log-file on every command, one line per temperature without a
terminal, final (not ``*.partial``) paths in what the commands print."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner
from test_cli_optimize import CONFIG, ToySimulator, write_twin_targets  # noqa: F401

import cyclecli.optimize.parallel as parallel
import cyclecli.stages.optimize as optimize_stage
from cyclecli.cli.main import COMMANDS, cli


@pytest.fixture()
def toy(monkeypatch):
    monkeypatch.setattr(parallel, "ModelBatchSimulator", ToySimulator)
    monkeypatch.setattr(optimize_stage, "model_best_simulation", lambda *a, **k: None)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_has_the_logging_options(name):
    r = CliRunner().invoke(cli, [name, "--help"])
    assert r.exit_code == 0, r.output
    for opt in ("--quiet", "--log-file", "--verbose"):
        assert opt in r.output


def test_process_quiet_and_log_file(tmp_path, sample_data_dir):
    trial = sample_data_dir / "S01_T1.toml"
    log = tmp_path / "logs" / "process.log"
    r = CliRunner().invoke(cli, ["process", str(trial), "--out", str(tmp_path / "p"), "-q", "--log-file", str(log)])
    assert r.exit_code == 0, r.output
    assert r.stderr == "" and r.stdout == ""
    text = log.read_text()
    assert f"wrote {tmp_path / 'p' / 'S01_T1.cycles.parquet'}" in text
    assert re.match(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d", text)
    # group-level options work too, and a second command appends
    r = CliRunner().invoke(cli, ["--log-file", str(log), "process", str(trial), "--out", str(tmp_path / "q")])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.stderr
    assert log.read_text().count("wrote ") == 4


def test_optimize_prints_one_line_per_temperature_without_a_terminal(tmp_path, toy):
    targets = write_twin_targets(tmp_path)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG)
    log = tmp_path / "opt.log"
    r = CliRunner().invoke(cli, ["optimize", "--targets", str(targets), "--criterion", "J1", "--out",
                                 str(tmp_path / "o"), "--maxevl", "300", "--workers", "1", "--config", str(cfg),
                                 "--log-file", str(log)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("anneal ")]
    # ns = 2, nt = 1: 2 sweeps of 27 evaluations per temperature -> about 300 / 54 = 5 temperatures
    assert 4 <= len(lines) <= 7, r.stderr
    numbers = [int(m.group(1)) for m in (re.search(r"temperature (\d+):", ln) for ln in lines)]
    assert numbers == list(range(1, len(lines) + 1))
    for ln in lines:
        for field in ("T=", "J_best=", "acceptance=", "evaluations=", "ETA"):
            assert field in ln
    assert sum("anneal " in ln for ln in log.read_text().splitlines()) == len(lines)


def test_run_prints_final_paths(tmp_path, sample_data_dir):
    pipe = tmp_path / "p.toml"
    trial = (sample_data_dir / "S01_T1.toml").as_posix()
    pipe.write_text(f'[pipeline]\nname = "t"\noutput_dir = "{(tmp_path / "out").as_posix()}"\n'
                    f'[process]\ntrials = ["{trial}"]\n')
    r = CliRunner().invoke(cli, ["run", str(pipe)])
    assert r.exit_code == 0, r.output
    wrote = [ln for ln in r.stderr.splitlines() if ln.startswith("wrote ")]
    assert wrote and all(".partial" not in ln for ln in wrote)
    for ln in wrote:
        assert (tmp_path / "out" / "processed" / ln.split("/")[-1]).exists()
