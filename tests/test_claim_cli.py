"""One writer per output folder, end to end (issue 23): real ``cyclecli`` processes on the real model.

Two commands "started together" pass a start barrier (a pipe the test writes to only when both have imported
cyclecli and wait at it) and race for the folder; no test waits a fixed time. Runs are tiny (``--maxevl`` 40,
one worker). The cold-cache cases give both processes a fresh, empty ``NUMBA_CACHE_DIR``: the winner compiles
the model (tens of seconds) while the loser must already be gone.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fixtures_claim import snapshot

from cyclecli.claim import claim_folder, lock_path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
HANG_GUARD_S = 1800  # only stops a hung test (a cold compile on a loaded machine takes minutes)

DRIVER = """
import os, sys
ready, go = int(sys.argv[1]), int(sys.argv[2])
from cyclecli.cli.main import cli            # imported before the start line
os.write(ready, b"r")
os.read(go, 1)                                # the start barrier: released for both at once
sys.argv = ["cyclecli", *sys.argv[3:]]
cli(sys.argv[1:], prog_name="cyclecli")
"""

SEEDS = {"J6": 1, "J7": 2}
"""Criterion -> seed of the two racing optimisations (those of issue 23)."""


def _env(numba_cache=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(PROJECT_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["NUMBA_NUM_THREADS"] = "1"
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache)
    return env


@contextlib.contextmanager
def started_together(arg_lists, /, *, env):
    """Start one ``cyclecli`` process per argument list and release them at the same moment; yields the
    ``Popen`` objects (stdout and stderr piped). Every process is killed and reaped on exit, whatever happens.
    """
    r_ready, w_ready = os.pipe()
    r_go, w_go = os.pipe()
    parent_ends, child_ends = [r_ready, w_go], [w_ready, r_go]
    procs = []
    try:
        for args in arg_lists:
            procs.append(subprocess.Popen([sys.executable, "-c", DRIVER, str(w_ready), str(r_go), *args],
                                          pass_fds=(w_ready, r_go), stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True, env=env))
        for fd in child_ends:
            os.close(fd)
        child_ends = []
        got = b""
        while len(got) < len(procs):  # every process has imported cyclecli and waits at the barrier
            chunk = os.read(r_ready, 16)
            assert chunk, "a process ended before the start line: " + repr([p.communicate() for p in procs])
            got += chunk
        os.write(w_go, b"g" * len(procs))
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
        for fd in parent_ends + child_ends:
            os.close(fd)


def start_together(arg_lists, /, *, env):
    """:func:`started_together` to the end of every process: a list of (pid, returncode, stdout, stderr)."""
    with started_together(arg_lists, env=env) as procs:
        outputs = [p.communicate(timeout=HANG_GUARD_S) for p in procs]
        return [(p.pid, p.returncode, *o) for p, o in zip(procs, outputs, strict=True)]


def first_to_end(procs, /):
    """The first of ``procs`` to exit (polled; the hang guard only stops a hung test)."""
    end = time.monotonic() + HANG_GUARD_S
    while time.monotonic() < end:
        for p in procs:
            if p.poll() is not None:
                return p
        time.sleep(0.02)
    raise AssertionError("hang guard: no process ended")


def cyclecli(*args, env):
    """Run one ``cyclecli`` command to its end (subprocess.run kills and reaps it on any exception)."""
    return subprocess.run([sys.executable, "-m", "cyclecli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=HANG_GUARD_S)


def one_error_line(stderr: str, /) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    """Tracking targets of the shipped sample data (process + inverse dynamics, in this process)."""
    from cyclecli.stages.inverse_dynamics import InverseDynamicsConfig, run_inverse_dynamics
    from cyclecli.stages.process import run_process

    root = tmp_path_factory.mktemp("claim_targets")
    sample = PROJECT_ROOT / "sample_data"
    run_process(sorted(sample.glob("*.toml")), out_dir=root / "processed")
    run_inverse_dynamics([root / "processed"], out_dir=root / "targets",
                         config=InverseDynamicsConfig(emg_timing=str(sample / "emg_timing.csv")))
    cfg = root / "anneal.toml"
    cfg.write_text("[anneal]\nns = 2\nnt = 1\n")  # a checkpoint every 54 evaluations
    return root / "targets", cfg


def optimize_args(targets, criterion, out, *, maxevl=40, log=None, extra=()):
    tdir, cfg = targets
    args = ["optimize", "--targets", tdir, "--criterion", criterion, "--seed", SEEDS[criterion], "--maxevl",
            maxevl, "--workers", 1, "--config", cfg, "--out", out, *extra]
    if log is not None:
        args += ["--log-file", log]
    return [str(a) for a in args]


@pytest.mark.parametrize("order", [("J6", "J7"), ("J7", "J6")], ids=["J6-first", "J7-first"])
def test_two_optimisations_started_together_one_runs_and_the_other_is_refused(tmp_path, targets, order):
    """Warm numba cache: both run to their end; the folder is the winner's alone."""
    out = tmp_path / "out"
    runs = start_together([optimize_args(targets, c, out, log=tmp_path / f"{c}.log") for c in order], env=_env())
    codes = [r[1] for r in runs]
    assert sorted(codes) == [0, 2], runs
    win, lose = codes.index(0), codes.index(2)
    winner, loser = order[win], order[lose]
    line = one_error_line(runs[lose][3])
    assert_refused(line, out, runs[win][0])
    assert "held by another process" in line or (
        f"`cyclecli optimize --targets {targets[0]} --criterion {winner} " in line and "since 20" in line)
    res = json.loads((out / "result.json").read_text())
    assert (res["criterion"], res["seed"], res["n_eval"], res["resumed"]) == (winner, SEEDS[winner], 40, False)
    assert res["configuration"]["seed"] == SEEDS[winner]
    assert not (tmp_path / f"{loser}.log").exists()       # the refused run logged nothing
    assert "wrote" in (tmp_path / f"{winner}.log").read_text()
    assert not lock_path(out).exists()                      # released by the winner at its end


@pytest.mark.parametrize("order", [("J6", "J7"), ("J7", "J6")], ids=["J6-first", "J7-first"])
def test_started_together_on_a_cold_numba_cache_the_loser_is_refused_inside_the_compile_window(tmp_path, targets,
                                                                                               order):
    """A fresh, empty NUMBA_CACHE_DIR: the window of issue 23 (no checkpoint while the first evaluation compiles,
    tens of seconds). The loser is refused while the winner compiles, before either wrote a result or checkpoint;
    the winner is then killed (its complete run is the warm test's: here it would only add a compile)."""
    out = tmp_path / "out"
    env = _env(tmp_path / "numba-cold")
    with started_together([optimize_args(targets, c, out, log=tmp_path / f"{c}.log") for c in order],
                          env=env) as procs:
        loser = first_to_end(procs)
        (winner,) = [p for p in procs if p is not loser]
        assert loser.returncode == 2 and winner.poll() is None, loser.communicate()
        assert not (out / "checkpoint.json").exists() and not (out / "result.json").exists()  # inside the window
        line = one_error_line(loser.communicate()[1])
        assert_refused(line, out, winner.pid)
        assert json.loads(lock_path(out).read_text())["pid"] == winner.pid
        assert not (tmp_path / f"{order[procs.index(loser)]}.log").exists()
        winner.send_signal(signal.SIGKILL)
        assert winner.wait() == -signal.SIGKILL
    with claim_folder(out):  # the killed winner left no claim
        pass


def test_a_held_folder_refuses_every_mode_and_changes_nothing_then_resumes(tmp_path, targets):
    """The test process holds the claim: --resume auto, --resume, --force and a plain run are refused (exit 2,
    one line), the folder (result, checkpoint, a killed write's temporary, the shared log) is untouched; once
    released, --resume auto continues the checkpoint as before."""
    out, log = tmp_path / "out", tmp_path / "out" / "run.log"
    env = _env()
    first = cyclecli(*optimize_args(targets, "J6", out, log=log), env=env)
    assert first.returncode == 0, first.stderr
    (out / ".checkpoint.json.killed.tmp").write_text("{")   # left by a killed write: --resume auto deletes it
    with claim_folder(out):
        before = snapshot(tmp_path)
        for extra in (["--resume", "auto"], ["--resume"], ["--force"], []):
            r = cyclecli(*optimize_args(targets, "J6", out, maxevl=94, log=log, extra=extra), env=env)
            assert r.returncode == 2, (extra, r.stderr)
            line = one_error_line(r.stderr)
            assert line.startswith(f"error: {out}: is being written by another cyclecli run, pid {os.getpid()} ")
            assert snapshot(tmp_path) == before, extra
    assert not lock_path(out).exists()
    again = cyclecli(*optimize_args(targets, "J6", out, maxevl=94, log=log, extra=["--resume", "auto"]), env=env)
    assert again.returncode == 0, again.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["resumed"] and res["n_eval"] == 94 and not (out / ".checkpoint.json.killed.tmp").exists()


def test_kill_9_of_the_holder_then_resume_auto_takes_the_folder(tmp_path, targets, spawn):
    out = tmp_path / "out"
    env = _env()
    holder = spawn([sys.executable, "-m", "cyclecli", *optimize_args(targets, "J7", out, maxevl=20000)], env=env)
    ck = out / "checkpoint.json"
    assert holder.wait_until(ck.exists), holder.output              # a temperature is checkpointed
    refused = cyclecli(*optimize_args(targets, "J7", out, maxevl=20000, extra=["--resume", "auto"]), env=env)
    assert refused.returncode == 2 and holder.popen.poll() is None, refused.stderr
    assert f"pid {holder.pid} " in one_error_line(refused.stderr)   # never a second writer
    holder.kill()                                                   # SIGKILL, reaped
    assert holder.popen.returncode == -signal.SIGKILL
    assert json.loads(lock_path(out).read_text())["pid"] == holder.pid   # its lock file names a dead process
    done = json.loads(ck.read_text())["anneal_state"]["n_eval"]
    r = cyclecli(*optimize_args(targets, "J7", out, maxevl=done + 54, extra=["--resume", "auto"]), env=env)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["resumed"] and res["n_eval"] == done + 54 and res["seed"] == SEEDS["J7"]
    assert not lock_path(out).exists()


PIPELINE = """
[pipeline]
name = "claim"
output_dir = "{out}"

[process]
trials = ["{sample}/*.toml"]

[inverse_dynamics]
emg_timing = "{sample}/emg_timing.csv"
"""



def assert_refused(line, out, pid, /, *, purpose=None):
    """The loser's one line: the folder and the holder's pid (and purpose), or, when it read the lock file in the
    instant between the holder's flock and its writing the details, "held by another process"."""
    if "held by another process" in line:
        assert line.startswith(f"error: {out}: is being written by another cyclecli run, held by another process"), line
        return
    assert line.startswith(f"error: {out}: is being written by another cyclecli run, pid {pid} "), line
    assert purpose is None or f"({purpose})" in line, line


def test_the_pipeline_twice_at_once(tmp_path):
    out = tmp_path / "out"
    pipe = tmp_path / "claim.toml"
    pipe.write_text(PIPELINE.format(out=out, sample=PROJECT_ROOT / "sample_data"))
    runs = start_together([["run", str(pipe), "--log-file", str(tmp_path / f"{k}.log")] for k in (0, 1)],
                          env=_env())
    codes = [r[1] for r in runs]
    assert sorted(codes) == [0, 2], runs
    win, lose = codes.index(0), codes.index(2)
    line = one_error_line(runs[lose][3])
    assert_refused(line, out, runs[win][0], purpose="pipeline output folder")
    assert not (tmp_path / f"{lose}.log").exists()
    state = json.loads((out / "pipeline_state.json").read_text())
    assert set(state["stages"]) == {"process", "inverse_dynamics"}
    assert (out / "inverse_dynamics" / "targets.parquet").is_file()
    assert sorted(p.name for p in tmp_path.iterdir() if "cyclecli-lock" in p.name) == []


def test_a_dask_worker_claims_the_stage_folder_it_writes(tmp_path):
    """--scheduler: the stage runs on a worker process, which is refused a stage folder this process holds,
    and writes it once released."""
    distributed = pytest.importorskip("distributed")
    from cyclecli.claim import FolderBusy
    from cyclecli.pipeline.schema import load_pipeline
    from cyclecli.pipeline.stages import run_pipeline

    out = tmp_path / "out"
    pipe = tmp_path / "claim.toml"
    pipe.write_text(PIPELINE.format(out=out, sample=PROJECT_ROOT / "sample_data"))
    pipeline = load_pipeline(pipe)
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       env={"NUMBA_NUM_THREADS": "1"})
    try:
        with distributed.Client(cluster) as client:
            (worker_pid,) = client.run(os.getpid).values()
            assert worker_pid != os.getpid()
            with claim_folder(out / "processed"):
                with pytest.raises(FolderBusy, match=f"pid {os.getpid()} ") as err:
                    run_pipeline(pipeline, scheduler=cluster.scheduler_address)
                # the worker's claim of the stage folder (the client claims only the output folder)
                assert Path(err.value.folder).resolve() == (out / "processed").resolve()
                assert not (out / "processed").exists() and not (out / "processed.partial").exists()
            outcomes = run_pipeline(pipeline, scheduler=cluster.scheduler_address)
            assert [o.status for o in outcomes] == ["ran", "ran"]
    finally:
        cluster.close()


@pytest.mark.parametrize("command", ["sample-data", "process", "inverse-dynamics", "simulate", "report",
                                     "export-opensim", "capacity", "quickstart", "run"])
def test_every_command_refuses_a_folder_another_process_holds(tmp_path, targets, command):
    """The test process holds the output folder: the command exits 2 with one line naming it and this process,
    and the folder, its parent and the shared log file are as they were."""
    tdir = targets[0]
    out = tmp_path / "out"
    pipe = tmp_path / "claim.toml"
    pipe.write_text(PIPELINE.format(out=out, sample=PROJECT_ROOT / "sample_data"))
    args = {"sample-data": ["--n-subjects", "1", "--duration-s", "2"],
            "process": [PROJECT_ROOT / "sample_data"],
            "inverse-dynamics": [tdir.parent / "processed"],
            "simulate": ["--excitations", PROJECT_ROOT / "cyclecli" / "model" / "data" / "example_excitations.toml"],
            "report": [tdir, "--targets", tdir],
            "export-opensim": [],
            "capacity": [tdir],
            "quickstart": ["--no-run"],
            "run": [pipe]}[command]
    argv = [command, *args] if command == "run" else [command, *args, "--out", out]
    log = tmp_path / "shared.log"
    log.write_text("earlier lines\n")
    with claim_folder(out):
        before = snapshot(tmp_path)
        r = cyclecli("--log-file", log, *argv, env=_env())
        assert snapshot(tmp_path) == before
    assert r.returncode == 2, r.stderr
    line = one_error_line(r.stderr)
    assert line.startswith(f"error: {out}: is being written by another cyclecli run, pid {os.getpid()} "), line
