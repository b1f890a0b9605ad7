"""The study pipeline (issue 12) end to end: the CI variant serially and on a Dask LocalCluster (identical result
values), and an optimisation whose Dask worker is killed mid-run resuming from its checkpoint. The Dask tests
need ``pip install 'cyclecli[dask]'`` (CI installs it) and are skipped without it.

The shipped ``pipelines/neptune_hull_1998_ci.toml`` is used with its paths redirected into a temporary folder.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time

import pytest
from click.testing import CliRunner
from conftest import PROJECT_ROOT

from cyclecli.cli.main import cli

PIPELINES = PROJECT_ROOT / "pipelines"


def _redirect(name: str, out, dest):
    text = (PIPELINES / name).read_text()
    text = text.replace('"../sample_data', f'"{(PROJECT_ROOT / "sample_data").as_posix()}')
    text = text.replace('"start_points/', f'"{(PIPELINES / "start_points").as_posix()}/')
    text = text.replace('config = "optimize_', f'config = "{PIPELINES.as_posix()}/optimize_')
    text = re.sub(r'output_dir\s*=\s*"[^"]*"', f'output_dir = "{out.as_posix()}"', text)
    dest.write_text(text)
    return dest


def _run(*args):
    r = CliRunner().invoke(cli, ["run", *map(str, args)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r.output


def _values(out):
    """Result files whose values must not depend on how the stages were scheduled."""
    files = {}
    for d in sorted((out / "optimize").iterdir()):
        for name in ("rms_errors.csv", "excitations.toml"):
            files[f"{d.name}/{name}"] = (d / name).read_text()
        files[f"{d.name}/J"] = json.loads((d / "result.json").read_text())["J"]
    for name in ("table2_seeds.csv", "negative_work.csv"):
        files[f"study/{name}"] = (out / "study" / "report" / name).read_text()
    files["study/initial_state.csv"] = (out / "study" / "initial_state" / "initial_state.csv").read_text()
    return files


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    if not (PROJECT_ROOT / "sample_data" / "S01_T1.toml").exists():
        pytest.skip("sample_data/ not present")
    base = tmp_path_factory.mktemp("study_serial")
    p = _redirect("neptune_hull_1998_ci.toml", base / "out", base / "ci.toml")
    output = _run(p)
    return p, base / "out", output


def test_ci_study_runs_every_analysis_serially(serial):
    p, out, output = serial
    assert "18 stage(s) run" in output
    rep = out / "study" / "report"
    for name in ("report.md", "table2_seeds.csv", "negative_work.csv", "study.json", "figure3_tracking.png",
                 "figure4_emg_timing.png", "figure5_excitation_magnitudes.png"):
        assert (rep / name).stat().st_size > 0, name
    record = json.loads((rep / "study.json").read_text())
    # two seeds per criterion; the paper's Table 2 beside J1..J7 only
    assert record["table2_pct_of_range"]["J7"]["total"]["n_seeds"] == 2
    t2 = record["table2_pct_of_range"]
    assert t2["J7"]["total"]["paper"] == 66.3 and t2["JNEG"]["total"]["paper"] is None
    assert set(record["ranking"]["measured"]) == {"J4", "J6", "J7"}
    # negative work: fibre work <= 0 for every actuator of J6 and J7, BFsh among them
    for c in ("J6", "J7"):
        w = record["negative_work_J"][c]
        assert "biceps_femoris_short" in w and all(v <= 0 for v in w.values())
    assert set(record["start_points"]["totals"]) == {"J7_s1", "J7_start1"}
    assert "J7x1.1" in record["peak_force"] and record["emg_window"]["sd"] == 2.0
    text = (rep / "report.md").read_text()
    for heading in ("Ranking of the criteria", "Start-point insensitivity", "Peak isometric force",
                    "confined to ±2 SD", "Negative muscle work", "Discussion's criteria", "Initial-state"):
        assert heading.lower() in text.lower(), heading
    # the sensitivity runs were optimised with what they vary
    cfg = json.loads((out / "optimize" / "J6_emgwindow" / "result.json").read_text())["configuration"]
    assert cfg["problem"]["emg_window_sd"] == 2.0
    assert json.loads((out / "optimize" / "J7_fmax110" / "result.json").read_text())["configuration"][
        "peak_force_scale"] == 1.1
    # a second run skips everything
    assert _run(p).count("up to date, skipped") == 18


def test_local_cluster_gives_the_serial_results(serial, tmp_path):
    pytest.importorskip("distributed")
    _p, out_serial, _ = serial
    p = _redirect("neptune_hull_1998_ci.toml", tmp_path / "out", tmp_path / "ci.toml")
    output = _run(p, "--scheduler", "local", "--local-workers", "2")
    assert "18 stage(s) run" in output
    assert _values(tmp_path / "out") == _values(out_serial)
    # the same folder layout, no partial folders left
    names = lambda o: sorted(x.relative_to(o).as_posix() for x in o.rglob("*") if x.is_dir())  # noqa: E731
    assert names(tmp_path / "out") == names(out_serial)
    assert not list((tmp_path / "out").rglob("*.partial"))
    # and the up-to-date checks hold across runners: a serial re-run skips everything
    assert _run(p).count("up to date, skipped") == 18


def _single_run_pipeline(path, out, targets, maxevl):
    path.write_text(f'[pipeline]\nname = "kill"\noutput_dir = "{out.as_posix()}"\n\n[optimize]\ncriteria = ["J6"]\n'
                    f'targets = "{targets.as_posix()}"\nseed = 5\nmaxevl = {maxevl}\n'
                    f'config = "{(PIPELINES / "optimize_quick.toml").as_posix()}"\n')
    return path


def test_killed_worker_resumes_from_the_checkpoint(serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    from cyclecli.pipeline.schema import load_pipeline
    from cyclecli.pipeline.stages import run_pipeline

    _p, out_serial, _ = serial
    targets = out_serial / "inverse_dynamics"
    maxevl = 300  # 5 temperatures of 54 evaluations: most of the run is left after the first checkpoint
    ref = _single_run_pipeline(tmp_path / "ref.toml", tmp_path / "ref", targets, maxevl)
    _run(ref)
    pipe = load_pipeline(_single_run_pipeline(tmp_path / "kill.toml", tmp_path / "kill", targets, maxevl))
    checkpoint = tmp_path / "kill" / "optimize" / "J6.partial" / "checkpoint.json"

    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       env={"NUMBA_NUM_THREADS": "1"})
    client = distributed.Client(cluster)
    errors, killed = [], []

    def run():
        try:
            run_pipeline(pipe, scheduler=cluster.scheduler_address)
        except BaseException as exc:  # reported by the test thread
            errors.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    try:
        worker.start()
        # kill the worker running the optimisation once a temperature is checkpointed
        while worker.is_alive() and not killed:
            try:
                done = json.loads(checkpoint.read_text())["anneal_state"]["n_temperatures"]
            except (OSError, ValueError, KeyError):
                done = 0
            if done >= 1:
                busy = [addr for addr, keys in client.processing().items() if keys]
                pids = client.run(os.getpid, workers=busy)
                for pid in pids.values():
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.2)
        worker.join(timeout=900)
        assert not worker.is_alive(), "the pipeline did not finish"
    finally:
        client.close()
        cluster.close()
    assert not errors, errors
    assert killed, "the optimisation finished before a worker could be killed"
    got = tmp_path / "kill" / "optimize" / "J6"
    exp = tmp_path / "ref" / "optimize" / "J6"
    result = json.loads((got / "result.json").read_text())
    assert result["resumed"] is True  # continued from the checkpoint, not from scratch
    assert result["n_eval"] == json.loads((exp / "result.json").read_text())["n_eval"]
    for name in ("rms_errors.csv", "excitations.toml"):
        assert (got / name).read_text() == (exp / name).read_text()
