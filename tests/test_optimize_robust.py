"""Issue 16 for ``optimize``: durable checkpoints, counters carried across resume, no silent overwrite
(``--resume never|always|auto``, ``--force``), and a SIGKILL-and-resume test."""

from __future__ import annotations

import json
import os
import types

import numpy as np
import pytest
from test_cli_optimize import CONFIG, run, toy, write_twin_targets  # noqa: F401 (toy is a fixture)
from test_optimize_run import FREE, SMALL, start_point, toy_simulate, twin_targets

from cyclecli.io.atomic import write_text_atomic
from cyclecli.io.tables import write_table
from cyclecli.optimize.checkpoint import load_checkpoint, make_checkpoint, save_checkpoint
from cyclecli.optimize.criteria import NAMED_CRITERIA
from cyclecli.optimize.run import OptimizationInterrupted, optimize


def stressed_simulate(X):
    """The toy model with a narrow cadence response and a failure region, so that both counters grow."""
    r = toy_simulate(X)
    X = np.atleast_2d(X)
    drive = (r.mean_cadence_rpm - 90.0) / 2.0
    return types.SimpleNamespace(tracked=r.tracked, mean_cadence_rpm=90.0 + 12.0 * drive,
                                 ok=r.ok & (X[:, 19] > 0.25), delta_kinetic_energy_J=r.delta_kinetic_energy_J,
                                 brake_work_J=r.brake_work_J)


# --- counters ---------------------------------------------------------------------------------------------

def test_counters_survive_stop_and_resume(tmp_path):
    """Was: n_failed / n_out_of_band counted only the evaluations after the resume (issue 16)."""
    t = twin_targets()
    kw = dict(simulate_batch=stressed_simulate, x0=start_point(), anneal_settings=SMALL, seed=11, free=FREE)
    full = optimize(t, NAMED_CRITERIA["J6"], **kw)
    assert full.n_failed > 0 and full.n_out_of_band > 0
    ck = tmp_path / "checkpoint.json"
    optimize(t, NAMED_CRITERIA["J6"], checkpoint_path=ck, stop_after_temperatures=2, **kw)
    saved = load_checkpoint(ck)["counters"]
    assert 0 < saved["n_out_of_band"] < full.n_out_of_band
    resumed = optimize(t, NAMED_CRITERIA["J6"], checkpoint_path=ck, resume=True, **kw)
    assert (resumed.n_eval, resumed.f, resumed.n_failed, resumed.n_out_of_band) == \
        (full.n_eval, full.f, full.n_failed, full.n_out_of_band)
    # resuming the converged run again returns the same totals
    again = optimize(t, NAMED_CRITERIA["J6"], checkpoint_path=ck, resume=True, **kw)
    assert (again.n_failed, again.n_out_of_band) == (full.n_failed, full.n_out_of_band)


def test_counters_after_interrupt_mid_temperature(tmp_path):
    """The checkpoint holds the counters of its own boundary, not those of evaluations done after it."""
    t = twin_targets()
    kw = dict(x0=start_point(), anneal_settings=SMALL, seed=5, free=FREE)
    full = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=stressed_simulate, **kw)
    calls = {"n": 0}

    def interrupting(X):
        calls["n"] += 1
        if calls["n"] == 500:
            raise KeyboardInterrupt
        return stressed_simulate(X)

    ck = tmp_path / "checkpoint.json"
    with pytest.raises(OptimizationInterrupted):
        optimize(t, NAMED_CRITERIA["J6"], simulate_batch=interrupting, checkpoint_path=ck, **kw)
    resumed = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=stressed_simulate, checkpoint_path=ck, resume=True,
                       **kw)
    assert (resumed.n_eval, resumed.n_failed, resumed.n_out_of_band) == \
        (full.n_eval, full.n_failed, full.n_out_of_band)


def test_checkpoint_without_counters_is_refused(tmp_path):
    ck = save_checkpoint(tmp_path / "c.json", make_checkpoint({"n_eval": 1}, fingerprint={}, wall_time_s=0.0))
    d = json.loads(ck.read_text())
    del d["counters"]
    ck.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="counters"):
        load_checkpoint(ck)


@pytest.mark.parametrize("bad", [{"n_failed": -1, "n_out_of_band": 0}, {"n_failed": "1"}, {"n_failed": True},
                                 [1, 2]])
def test_checkpoint_with_bad_counters_is_refused(tmp_path, bad):
    ck = save_checkpoint(tmp_path / "c.json", make_checkpoint({"n_eval": 1}, fingerprint={}, wall_time_s=0.0))
    d = json.loads(ck.read_text())
    d["counters"] = bad
    ck.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="counters"):
        load_checkpoint(ck)


# --- durability -------------------------------------------------------------------------------------------

@pytest.fixture()
def fsyncs(monkeypatch):
    """Record (st_dev, st_ino) of every descriptor passed to os.fsync."""
    seen = []
    real = os.fsync

    def spy(fd):
        st = os.fstat(fd)
        seen.append((st.st_dev, st.st_ino))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    return seen


def _ino(p):
    st = os.stat(p)
    return st.st_dev, st.st_ino


@pytest.mark.parametrize("writer", ["checkpoint", "text", "table"])
def test_writes_fsync_the_file_and_its_folder(tmp_path, fsyncs, writer):
    """Was: io/atomic.py never fsynced, the checkpoint fsynced the file but not the folder (issue 16)."""
    import pandas as pd

    target = tmp_path / "sub" / "f.out"
    if writer == "checkpoint":
        save_checkpoint(target, make_checkpoint({"n_eval": 1}, fingerprint={}, wall_time_s=0.0))
    elif writer == "text":
        write_text_atomic(target, "hello\n")
    else:
        write_table(pd.DataFrame({"a_m": [1.0, 2.0]}), target, kind="test_kind", schema_version=1, units={"a_m": "m"})
    assert _ino(target) in fsyncs, "the file's content was not fsynced before the rename"
    assert _ino(target.parent) in fsyncs, "the folder was not fsynced after the rename"
    assert not [p for p in target.parent.iterdir() if p.name.endswith(".tmp")]


def test_failed_write_leaves_the_old_file(tmp_path):
    from cyclecli.durable import atomic_path

    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]


def test_sigkill_during_a_write_leaves_the_old_file(tmp_path):
    """A process killed while its atomic write is under way: the target is the complete old file."""
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "big.bin"
    target.write_bytes(b"old content")
    # a slow disk: every fsync of a file content takes a while, so the kill lands inside the write
    code = ("import os, time, cyclecli.durable as d\n"
            "real = d.fsync_file\n"
            "def slow(p):\n    time.sleep(30)\n    real(p)\n"
            "d.fsync_file = slow\n"
            f"d.write_bytes_durable({str(target)!r}, b'x' * (1 << 22))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        while proc.poll() is None:
            tmps = list(tmp_path.glob(".big.bin.*.tmp"))
            if tmps and tmps[0].stat().st_size == 1 << 22:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()
    assert target.read_bytes() == b"old content"


# --- no silent overwrite: --resume never|always|auto, --force ---------------------------------------------

def _base(tmp_path, out):
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    return ["--targets", str(targets), "--out", str(out), "--workers", "1", "--config", str(cfg), "--seed", "3"]


def test_rerun_without_resume_is_refused(tmp_path, toy):  # noqa: F811
    """Was: the same command again without --resume started from scratch over the checkpoint (issue 16)."""
    out = tmp_path / "o"
    base = _base(tmp_path, out)
    assert run([*base, "--maxevl", "200"]).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    r = run([*base, "--maxevl", "400"])
    assert r.exit_code == 2 and "--resume" in r.output and "--force" in r.output and "Traceback" not in r.output
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # results without a checkpoint (deleted by hand) are not overwritten either
    (out / "checkpoint.json").unlink()
    r = run([*base, "--maxevl", "400"])
    assert r.exit_code == 2 and "result.json" in r.output
    r = run([*base, "--maxevl", "400", "--resume", "auto"])
    assert r.exit_code == 2 and "result.json" in r.output and "--force" in r.output


def test_resume_auto_starts_then_continues(tmp_path, toy):  # noqa: F811
    out, single = tmp_path / "o", tmp_path / "single"
    base = _base(tmp_path, out)
    r = run([*base, "--maxevl", "200", "--resume", "auto"])  # nothing there yet: starts
    assert r.exit_code == 0, r.output
    assert not json.loads((out / "result.json").read_text())["resumed"]
    r = run([*base, "--maxevl", "500", "--resume", "auto"])  # continues with a larger budget
    assert r.exit_code == 0, r.output
    a = json.loads((out / "result.json").read_text())
    assert a["resumed"] and a["n_eval"] == 500
    assert run([*_base(tmp_path, single), "--maxevl", "500"]).exit_code == 0
    b = json.loads((single / "result.json").read_text())
    for k in ("J", "n_eval", "n_failed", "n_out_of_band", "n_wasted_speculative", "n_temperatures"):
        assert a[k] == b[k], k
    # a checkpoint of other settings is refused in auto mode too, never overwritten
    ck = (out / "checkpoint.json").read_bytes()
    r = run([*base[:-1], "4", "--maxevl", "500", "--resume", "auto"])
    assert r.exit_code == 2 and "seed" in r.output and "--force" in r.output
    assert (out / "checkpoint.json").read_bytes() == ck


def test_force_starts_over_and_says_what_it_deleted(tmp_path, toy, caplog):  # noqa: F811
    out = tmp_path / "o"
    base = _base(tmp_path, out)
    assert run([*base, "--maxevl", "200"]).exit_code == 0
    (out / ".checkpoint.json.abc.tmp").write_text("{")  # left by a killed process
    r = run([*base, "--force", "--resume"])
    assert r.exit_code == 2 and "--force" in r.output
    with caplog.at_level("WARNING", logger="cyclecli"):
        r = run([*base, "--maxevl", "100", "--force"])
    assert r.exit_code == 0, r.output
    assert "deleting the earlier run" in caplog.text and "finished result" in caplog.text
    assert "checkpoint.json" in caplog.text and "result.json" in caplog.text
    res = json.loads((out / "result.json").read_text())
    assert res["n_eval"] == 100 and not res["resumed"]
    assert not list(out.glob(".*.tmp"))


def test_help_explains_resume_and_force():
    r = run(["--help"])
    flat = " ".join(r.output.split())
    assert "[never|always|auto]" in flat and "--resume auto" in flat and "DELETES" in flat


# --- kill -9 at random moments, resume each time ----------------------------------------------------------

_DRIVER = """
import sys, time
sys.path.insert(0, {tests!r})
import cyclecli.durable as durable
import cyclecli.stages.optimize as optimize_stage
import cyclecli.optimize.parallel as parallel
from test_optimize_robust import stressed_simulate


class SlowToy:
    # the toy model at a few ms per simulation, so that a kill lands inside the run
    def __init__(self, model_path=None, *, revolutions=4, n_grid=100):
        pass

    def __call__(self, X):
        time.sleep(0.002 * len(X))
        return stressed_simulate(X)


real_fsync = durable.fsync_file


def slow_disk(path):
    # a slow disk for checkpoint writes: the temporary file lives long enough to be killed during the write
    if ".checkpoint.json." in str(path):
        time.sleep(0.05)
    real_fsync(path)


parallel.ModelBatchSimulator = SlowToy
optimize_stage.model_best_simulation = lambda *a, **k: None
durable.fsync_file = slow_disk
from cyclecli.cli.main import cli

cli(sys.argv[1:], prog_name="cyclecli")
"""

_VOLATILE = {"wall_time_s", "resumed", "written_at_utc"}


def _session(driver, args, *, until, ck, rng):
    """Run one `optimize` session; SIGKILL it when ``until`` is met. Returns (returncode, killed, during_write)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, str(driver), *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    killed = during_write = False
    try:
        seen, last = 0, None
        while proc.poll() is None:
            stamp = ck.stat().st_mtime_ns if ck.exists() else None
            if stamp != last and stamp is not None:
                seen, last = seen + 1, stamp
            tmps = list(ck.parent.glob(f".{ck.name}.*.tmp")) if ck.parent.is_dir() else []
            if (until[0] == "write" and tmps) or (until[0] == "changes" and seen >= until[1]):
                if until[0] == "changes":
                    time.sleep(rng.uniform(0.0, 0.1))  # somewhere inside the next temperature
                during_write = bool(list(ck.parent.glob(f".{ck.name}.*.tmp")))
                proc.send_signal(signal.SIGKILL)
                killed = proc.wait() == -signal.SIGKILL
                break
            time.sleep(0.005)
        proc.wait()
        err = proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()
    assert "Traceback" not in err, err
    return proc.returncode, killed, during_write, err


def test_sigkill_at_random_moments_and_resume_is_bit_identical(tmp_path):
    """kill -9 three times (once during a checkpoint write), `--resume auto` each time: the same folder as an
    uninterrupted run, counters included (issue 16)."""
    from pathlib import Path

    rng = np.random.default_rng(16)
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    common = ["--targets", str(targets), "--workers", "1", "--config", str(cfg), "--seed", "9", "--maxevl", "600",
              "--criterion", "J7"]
    ref, out = tmp_path / "ref", tmp_path / "killed"
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER.format(tests=str(Path(__file__).parent)))
    code, _, _, err = _session(driver, ["optimize", *common, "--out", str(ref)], until=("never", 0),
                               ck=ref / "checkpoint.json", rng=rng)
    assert code == 0, err
    ck = out / "checkpoint.json"
    plans = [("changes", int(rng.integers(1, 3))), ("write", 0), ("changes", int(rng.integers(1, 3)))]
    kills = writes = 0
    for plan in plans:
        code, killed, during_write, err = _session(driver, ["optimize", *common, "--out", str(out), "--resume",
                                                            "auto"], until=plan, ck=ck, rng=rng)
        assert killed or code == 0, err
        kills += killed
        writes += during_write
        if not killed:
            break
    assert kills == 3 and writes >= 1, (kills, writes)
    code, killed, _, err = _session(driver, ["optimize", *common, "--out", str(out), "--resume", "auto"],
                                    until=("never", 0), ck=ck, rng=rng)
    assert code == 0, err
    a = json.loads((ref / "result.json").read_text())
    b = json.loads((out / "result.json").read_text())
    assert b["resumed"] and b["n_eval"] == a["n_eval"] > 0
    assert a["n_failed"] > 0 and a["n_out_of_band"] > 0  # the counters are exercised
    assert {k: v for k, v in a.items() if k not in _VOLATILE} == {k: v for k, v in b.items() if k not in _VOLATILE}
    for f in ("excitations.toml", "rms_errors.csv"):
        assert (ref / f).read_bytes() == (out / f).read_bytes(), f
    ca, cb = load_checkpoint(ref / "checkpoint.json"), load_checkpoint(ck)
    for k in ("fingerprint", "anneal_state", "counters", "final"):
        assert ca[k] == cb[k], k
    assert not list(out.glob(".*.tmp"))
