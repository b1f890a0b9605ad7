"""The output-folder claim itself (``cyclecli.claim``, issue 23): exclusive across processes, released by the
kernel when the holder dies, re-entrant within a thread, a refused claimer changes nothing."""

from __future__ import annotations

import json
import os
import pickle
import signal
import socket
import threading

import pytest
from fixtures_claim import BARE_FLOCK, held_by_another_process, snapshot

from cyclecli.claim import FolderBusy, claim_folder, lock_path
from cyclecli.errors import UserInputError


def test_a_second_process_is_refused_with_one_line_naming_the_folder_and_holder(tmp_path):
    out = tmp_path / "runs" / "J7"
    with held_by_another_process(out) as holder:
        before = snapshot(tmp_path)
        with pytest.raises(FolderBusy) as err:
            with claim_folder(out):
                pytest.fail("claimed a folder another process holds")
        assert snapshot(tmp_path) == before      # the refused claimer made, wrote and removed nothing
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(out.resolve()) + ": is being written by another cyclecli run")
    assert f"pid {holder.pid} on {socket.gethostname()}" in msg and "(test holder)" in msg and "since 20" in msg
    assert isinstance(err.value, UserInputError) and err.value.exit_code == 2
    assert err.value.holder["pid"] == holder.pid
    # and once the holder has released it (normal exit): the lock file is gone, the folder is free
    assert not lock_path(out).exists()
    with claim_folder(out) as me:
        assert me["pid"] == os.getpid()
        assert json.loads(lock_path(out).read_text())["pid"] == os.getpid()
    assert not lock_path(out).exists() and not (tmp_path / "runs").exists()  # parent made for the lock: removed


def test_kill_9_of_the_holder_leaves_no_claim(tmp_path):
    out = tmp_path / "out"
    with held_by_another_process(out) as holder:
        holder.send_signal(signal.SIGKILL)
        assert holder.wait() == -signal.SIGKILL
        stale = json.loads(lock_path(out).read_text())
        assert stale["pid"] == holder.pid          # its file is still there, naming a dead process
        with claim_folder(out) as me:             # ...but the kernel dropped its lock: taken at once
            assert me["pid"] == os.getpid()
            assert json.loads(lock_path(out).read_text())["pid"] == os.getpid()


def test_a_holder_that_has_not_written_its_details_yet_still_refuses(tmp_path):
    out = tmp_path / "out"
    with held_by_another_process(out, script=BARE_FLOCK, target=lock_path(out)):
        with pytest.raises(FolderBusy, match="held by another process"):
            with claim_folder(out):
                pass


def test_reentrant_in_one_thread_refused_in_another(tmp_path):
    out = tmp_path / "out"
    refused = []

    def other():
        try:
            with claim_folder(out):
                pass
        except FolderBusy as exc:
            refused.append(str(exc))

    with claim_folder(out) as outer:
        with claim_folder(tmp_path / "x" / ".." / "out") as inner:   # the same folder, spelled otherwise
            assert inner is outer
            with claim_folder(out / "sub"):                 # a sub-folder: its own claim, no deadlock
                assert lock_path(out / "sub") == out / ".sub.cyclecli-lock"
        assert lock_path(out).exists()                       # the nested exit did not release it
        t = threading.Thread(target=other)
        t.start()
        t.join()
        assert len(refused) == 1 and "another thread of this process" in refused[0]
    assert not lock_path(out).exists()


def test_a_symbolic_link_shares_the_claim_of_its_target(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    with held_by_another_process(tmp_path / "link"):
        with pytest.raises(FolderBusy):
            with claim_folder(real):
                pass


def test_folder_busy_crosses_processes_with_its_details():
    """A Dask task's error comes back pickled."""
    exc = FolderBusy("/x/y", {"pid": 12, "host": "h", "command": "cyclecli optimize", "since_utc": "T"})
    back = pickle.loads(pickle.dumps(exc))
    assert isinstance(back, FolderBusy) and str(back) == str(exc) and back.holder["pid"] == 12


def test_a_folder_in_a_read_only_parent_is_claimed_by_a_lock_file_inside_it(tmp_path, monkeypatch):
    """``--out .`` in a parent the user cannot write: the lock file is ``<folder>/.cyclecli-lock`` (the tests
    run as any user, so the parent's refusal is simulated)."""
    import errno

    import cyclecli.claim as claim

    out = tmp_path / "out"
    out.mkdir()
    real_open = os.open

    def refusing_open(path, flags, *args):
        if str(path) in (str(lock_path(out)), str(lock_path(tmp_path / "missing"))):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(claim.os, "open", refusing_open)
    refused = []

    def other():
        try:
            with claim_folder(out):
                pass
        except FolderBusy as exc:
            refused.append(exc)

    with claim_folder(out) as me:
        assert json.loads((out / ".cyclecli-lock").read_text())["pid"] == me["pid"]
        assert not lock_path(out).exists()
        with claim_folder(out):                 # re-entrant here too
            pass
        t = threading.Thread(target=other)
        t.start()
        t.join()
        assert len(refused) == 1
    assert not (out / ".cyclecli-lock").exists() and out.is_dir()
    with pytest.raises(UserInputError, match="cannot create the lock file"):   # and no folder to fall back on
        with claim_folder(tmp_path / "missing"):
            pass
