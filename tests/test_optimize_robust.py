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
                                 ok=r.ok & (X[:, 19] > 0.25))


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


def test_checkpoint_without_counters_resumes_with_a_warning(tmp_path, caplog):
    t = twin_targets()
    kw = dict(simulate_batch=stressed_simulate, x0=start_point(), anneal_settings=SMALL, seed=11, free=FREE)
    ck = tmp_path / "checkpoint.json"
    optimize(t, NAMED_CRITERIA["J6"], checkpoint_path=ck, stop_after_temperatures=1, **kw)
    d = json.loads(ck.read_text())
    del d["counters"]
    ck.write_text(json.dumps(d))
    with caplog.at_level("WARNING", logger="cyclecli"):
        optimize(t, NAMED_CRITERIA["J6"], checkpoint_path=ck, resume=True, **kw)
    assert "predates counters" in caplog.text


@pytest.mark.parametrize("bad", [{"n_failed": -1, "n_out_of_band": 0}, {"n_failed": 1}, [1, 2]])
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
