"""SIGINT and SIGTERM are honoured within 5 s at any point of ``cyclecli optimize`` (issue 13, item 5).

Every test runs the process under test as a subprocess started by the ``spawn`` fixture (killed with its process
group and reaped at teardown, whatever happens). Moments are chosen from progress the process reports (a log line,
the checkpoint's temperature count) plus a random offset, never from guesses of how long a compile takes; the
only wall-clock condition is the one under test, the time from the signal to the exit.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_cli_optimize import write_twin_targets

EXIT_BUDGET_S = 5.0
"""Issue 13, item 5: the process ends within 5 s of the signal."""

HANG_GUARD_S = 1800.0
"""Only stops a hung test; never a correctness condition."""

SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}

# Short temperatures (NS = NT = 1: 27 evaluations each) so that a run passes several temperature boundaries in
# seconds; the budget ends the run a few temperatures later.
FAST_SCHEDULE = """
[anneal]
t0 = 50.0
rt = 0.5
ns = 1
nt = 1
eps = 1e-3
neps = 2
"""
BUDGET = 160


def _env(**extra) -> dict:
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "COLUMNS": "500", **extra}  # rich: no line wrapping
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])
    return env


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (Linux /proc); empty where /proc is not available."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _signal_and_wait(proc, signum) -> float:
    """Send ``signum``; seconds until the process exited (its exit is awaited up to the hang guard)."""
    t0 = time.monotonic()
    os.kill(proc.pid, signum)
    proc.popen.wait(timeout=HANG_GUARD_S)
    dt = time.monotonic() - t0
    proc.wait()  # the output of the last moments too
    return dt


def _no_stray_files(folder: Path):
    stray = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] if folder.exists() else []
    assert not stray, f"half-written files left: {stray}"


# --- cyclecli.signals on its own -------------------------------------------------------------------------------

_SCRIPT_HEAD = """
import sys, time
from cyclecli import signals
"""
# "ready" is printed inside the guard, once its handlers are installed: a signal sent on "ready" before that would
# meet the inherited disposition (ignored for SIGINT in a background job, so the child slept its 600 s)
_READY = 'print("ready", flush=True)'



@pytest.mark.parametrize("name", SIGNALS)
def test_signal_in_python_code_unwinds_and_exits_with_128_plus_signum(spawn, name):
    signum, code = SIGNALS[name]
    script = _SCRIPT_HEAD + textwrap.dedent("""
        with signals.guard():
            __READY__
            try:
                time.sleep(600)
            except signals.Interrupted as exc:
                print("unwound", exc.signum, flush=True)
                signals.exit_after_interrupt(exc.exit_code)
    """).replace("__READY__", _READY)
    proc = spawn([sys.executable, "-c", script], env=_env())
    assert proc.wait_until(lambda: "ready" in proc.output), proc.output
    dt = _signal_and_wait(proc, signum)
    assert proc.popen.returncode == code, proc.output
    assert f"unwound {int(signum)}" in proc.output
    assert dt <= EXIT_BUDGET_S


@pytest.mark.parametrize("stuck", ["hung_cleanup", "nogil_compiled_loop"])
def test_watchdog_exits_when_the_main_thread_cannot_react(spawn, tmp_path, stuck):
    """The main thread stuck (a cleanup that blocks; compiled code that never returns to bytecode): the watchdog
    runs the emergency cleanups, prints the registered message and exits 143 within the budget."""
    marker = tmp_path / "cleanup_ran"
    if stuck == "hung_cleanup":
        body = """
            try:
                time.sleep(600)
            finally:
                time.sleep(600)   # a second signal is ignored: only the watchdog can end this
        """
    else:
        body = """
            print("spinning", flush=True)
            spin(10**12)
        """
    script = textwrap.dedent("""
        import math, sys, time
        import numba
        from cyclecli import signals

        @numba.njit(nogil=True, cache=False)
        def spin(n):
            s = 0.0
            for i in range(n):
                s += math.sin(i)
            return s

        spin(10)  # compiled before the test signals
    """) + _SCRIPT_HEAD + textwrap.dedent(f"""
        with signals.guard():
            signals.on_emergency("marker", lambda: open({str(marker)!r}, "w").close())
            signals.set_exit_message("checkpoint XYZ holds 3 finished temperatures")
            {_READY}
    """) + textwrap.indent(textwrap.dedent(body), "    ")
    proc = spawn([sys.executable, "-c", script], env=_env())
    assert proc.wait_until(lambda: "ready" in proc.output), proc.output
    if stuck != "hung_cleanup":
        assert proc.wait_until(lambda: "spinning" in proc.output), proc.output
    dt = _signal_and_wait(proc, signal.SIGTERM)
    assert proc.popen.returncode == 143, proc.output
    assert dt <= EXIT_BUDGET_S
    assert marker.exists()
    assert "checkpoint XYZ holds 3 finished temperatures" in proc.output


def test_critical_block_defers_the_signal_to_its_end(spawn):
    script = _SCRIPT_HEAD + textwrap.dedent("""
        with signals.guard():
            try:
                with signals.critical():
                    print("inside", flush=True)
                    time.sleep(1.0)
                    print("block finished", flush=True)
                print("not reached", flush=True)
            except signals.Interrupted as exc:
                print("raised after the block", flush=True)
                signals.exit_after_interrupt(exc.exit_code)
    """)
    proc = spawn([sys.executable, "-c", script], env=_env())
    assert proc.wait_until(lambda: "inside" in proc.output), proc.output
    _signal_and_wait(proc, signal.SIGINT)
    assert proc.popen.returncode == 130, proc.output
    out = proc.output
    assert "block finished" in out and "raised after the block" in out and "not reached" not in out
    assert out.index("block finished") < out.index("raised after the block")


# --- cyclecli optimize on the real model ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def twin_targets(tmp_path_factory):
    pytest.importorskip("cyclecli.model.simulate")
    return write_twin_targets(tmp_path_factory.mktemp("targets"))


def _optimize_args(targets, out, *extra):
    return [sys.executable, "-m", "cyclecli", "-v", "optimize", "--targets", str(targets), "--out", str(out),
            "--criterion", "J6", *extra]


@pytest.mark.parametrize("name", SIGNALS)
def test_signal_during_the_first_compile(spawn, tmp_path, twin_targets, name):
    """An EMPTY numba cache: the signal lands while the model compiles (after the 'annealing from' line, at a
    random offset). Exit within 5 s with 130 / 143, no traceback, nothing half-written; no checkpoint if the
    starting point was not evaluated yet, else a resumable one."""
    signum, code = SIGNALS[name]
    rnd = random.Random()
    delay = rnd.uniform(0.0, 2.0)
    out = tmp_path / "o"
    proc = spawn(_optimize_args(twin_targets, out, "--workers", "1", "--maxevl", "100000"),
                 env=_env(NUMBA_CACHE_DIR=str(tmp_path / "numba_cache")))
    assert proc.wait_until(lambda: "annealing from" in proc.output), proc.output
    time.sleep(delay)
    dt = _signal_and_wait(proc, signum)
    what = f"{name} {delay:.2f} s after the anneal started:\n{proc.output}"
    assert proc.popen.returncode == code, what
    assert dt <= EXIT_BUDGET_S, what
    assert "Traceback" not in proc.output, what
    ck = out / "checkpoint.json"
    if ck.exists():
        saved = json.loads(ck.read_text())
        assert saved["final"] is None and saved["anneal_state"]["n_eval"] >= 1, what
        assert "continue with --resume" in proc.output, what
    else:
        assert "no checkpoint of this run was written" in proc.output, what
    assert not (out / "result.json").exists()
    _no_stray_files(out)


@pytest.fixture(scope="module")
def uninterrupted(twin_targets, tmp_path_factory):
    """result.json and excitations.toml of an uninterrupted run with the fast schedule (what every resumed run
    must reproduce)."""
    folder = tmp_path_factory.mktemp("uninterrupted")
    cfg = folder / "fast.toml"
    cfg.write_text(FAST_SCHEDULE)
    out = folder / "o"
    # subprocess.run kills and reaps the child on timeout (a hang guard, not a condition)
    r = subprocess.run(_optimize_args(twin_targets, out, "--workers", "1", "--maxevl", str(BUDGET), "--config",
                                      str(cfg)), env=_env(), capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "result.json").read_text()), (out / "excitations.toml").read_text()


@pytest.mark.parametrize(("name", "backend"), [("SIGINT", "threads"), ("SIGTERM", "processes")])
def test_signal_at_a_random_moment_then_resume_gives_the_uninterrupted_result(spawn, tmp_path, twin_targets,
                                                                              uninterrupted, name, backend):
    """After a random number of finished temperatures (0-2) plus a random offset (inside a batch or at a
    temperature boundary): exit within 5 s, the checkpoint holds at least those temperatures, no worker survives;
    --resume then ends exactly where the uninterrupted run ended (the other backend and worker count too)."""
    signum, code = SIGNALS[name]
    rnd = random.Random()
    k, delay = rnd.randint(0, 2), rnd.uniform(0.0, 0.5)
    cfg = tmp_path / "fast.toml"
    cfg.write_text(f'backend = "{backend}"\n' + FAST_SCHEDULE)
    workers = "2" if backend == "processes" else "1"
    out = tmp_path / "o"
    ck = out / "checkpoint.json"
    base = ["--workers", workers, "--maxevl", str(BUDGET), "--config", str(cfg)]
    proc = spawn(_optimize_args(twin_targets, out, *base), env=_env())

    def temperatures_done():
        try:
            return json.loads(ck.read_text())["anneal_state"]["n_temperatures"] >= k
        except (OSError, ValueError, KeyError):
            return False

    assert proc.wait_until(temperatures_done), proc.output
    if backend == "processes":  # the pool starts with the first batch of 2: wait for its workers
        proc.wait_until(lambda: len(_children(proc.pid)) >= 2)
    time.sleep(delay)
    kids = _children(proc.pid)
    dt = _signal_and_wait(proc, signum)
    what = f"{name} {delay:.2f} s after temperature {k} ({backend}):\n{proc.output}"
    assert proc.popen.returncode == code, what
    assert dt <= EXIT_BUDGET_S, what
    assert "Traceback" not in proc.output, what
    saved = json.loads(ck.read_text())
    assert saved["final"] is None and saved["anneal_state"]["n_temperatures"] >= k, what
    assert not (out / "result.json").exists()
    _no_stray_files(out)
    # no orphans: the workers are killed; the multiprocessing resource tracker leaves on its own when its pipe
    # closes (poll for it, the hang guard is no condition)
    end = time.monotonic() + 60
    while any(_alive(p) for p in kids) and time.monotonic() < end:
        time.sleep(0.1)
    assert not [p for p in kids if _alive(p)], what

    other = ["--workers", "1", "--maxevl", str(BUDGET), "--config", str(cfg)]
    if backend == "processes":  # resume on the other backend: the result does not depend on it
        cfg2 = tmp_path / "threads.toml"
        cfg2.write_text(FAST_SCHEDULE)
        other = ["--workers", "1", "--maxevl", str(BUDGET), "--config", str(cfg2)]
    resumed = spawn(_optimize_args(twin_targets, out, *other, "--resume"), env=_env())
    assert resumed.wait() == 0, resumed.output
    res = json.loads((out / "result.json").read_text())
    ref, ref_excitations = uninterrupted
    for key in ("status", "n_eval", "J", "objective", "n_temperatures"):
        assert res[key] == ref[key], (key, what)
    assert (out / "excitations.toml").read_text() == ref_excitations, what


_POOL_SCRIPT = """
import sys, time, types
import numpy as np
from cyclecli.optimize.parallel import ParallelBatchEvaluator


def batch(X):
    m = X.shape[0]
    return types.SimpleNamespace(tracked=np.zeros((m, 7, 3)), mean_cadence_rpm=np.full(m, 90.0),
                                 ok=np.ones(m, dtype=bool))


if __name__ == "__main__":
    ev = ParallelBatchEvaluator(batch, workers=2, backend="processes")
    ev(np.zeros((4, 27)))
    print("workers", *ev.worker_pids(), flush=True)
    time.sleep(600)
"""


def test_process_workers_die_with_a_sigkilled_main_process(spawn, tmp_path):
    """SIGKILL cannot be handled: the workers go anyway (PR_SET_PDEATHSIG), no orphan keeps a core busy."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux only")
    script = tmp_path / "pool.py"
    script.write_text(_POOL_SCRIPT)
    proc = spawn([sys.executable, str(script)], env=_env())
    assert proc.wait_until(lambda: "workers" in proc.output), proc.output
    workers = [int(p) for line in proc.output.splitlines() if line.startswith("workers") for p in line.split()[1:]]
    assert len(workers) == 2 and all(_alive(p) for p in workers)
    os.kill(proc.pid, signal.SIGKILL)
    proc.popen.wait()
    end = time.monotonic() + HANG_GUARD_S  # the kernel acts at once; the guard only stops a hung test
    while any(_alive(p) for p in workers) and time.monotonic() < end:
        time.sleep(0.05)
    assert not [p for p in workers if _alive(p)]


CMAES_CONFIG = 'method = "cmaes"\n[cmaes]\npopsize = 6\n'
CMAES_BUDGET = 250


def test_cmaes_signal_then_resume_gives_the_uninterrupted_result(spawn, tmp_path, twin_targets):
    """--method cmaes: SIGINT after its first checkpoint past x0 (about 100 evaluations) plus a random offset:
    exit 130 within 5 s with the checkpoint on disk; --resume replays it and ends exactly where the uninterrupted
    run ends."""
    cfg = tmp_path / "cmaes.toml"
    cfg.write_text(CMAES_CONFIG)
    base = ["--workers", "1", "--maxevl", str(CMAES_BUDGET), "--config", str(cfg)]
    ref_out = tmp_path / "ref"
    r = subprocess.run(_optimize_args(twin_targets, ref_out, *base), env=_env(), capture_output=True, text=True,
                       timeout=HANG_GUARD_S)
    assert r.returncode == 0, r.stdout + r.stderr
    ref = json.loads((ref_out / "result.json").read_text())
    out = tmp_path / "o"
    ck = out / "checkpoint.json"
    proc = spawn(_optimize_args(twin_targets, out, *base), env=_env())

    def generations_done():
        try:
            return json.loads(ck.read_text())["cmaes_state"]["n_generations"] >= 1
        except (OSError, ValueError, KeyError):
            return False

    assert proc.wait_until(generations_done), proc.output
    time.sleep(random.uniform(0.0, 0.5))
    dt = _signal_and_wait(proc, signal.SIGINT)
    assert proc.popen.returncode == 130, proc.output
    assert dt <= EXIT_BUDGET_S, proc.output
    assert "Traceback" not in proc.output and "finished generations" in proc.output, proc.output
    saved = json.loads(ck.read_text())
    assert saved["final"] is None and saved["cmaes_state"]["n_generations"] >= 1
    assert not (out / "result.json").exists()
    _no_stray_files(out)
    resumed = spawn(_optimize_args(twin_targets, out, *base, "--resume"), env=_env())
    assert resumed.wait() == 0, resumed.output
    res = json.loads((out / "result.json").read_text())
    for key in ("status", "n_eval", "J", "objective", "n_generations", "method"):
        assert res[key] == ref[key], key
    assert (out / "excitations.toml").read_text() == (ref_out / "excitations.toml").read_text()
