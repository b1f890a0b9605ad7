"""Helpers of the one-writer-per-folder tests (issue 23): a claim held by another process, folder snapshots."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

HOLDER = """
import sys
from cyclecli.claim import claim_folder

with claim_folder(sys.argv[1], purpose="test holder"):
    print("held", flush=True)
    sys.stdin.read()          # until the test closes stdin (or kills this process)
"""

BARE_FLOCK = """
import fcntl, os, sys

fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o666)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)   # locked, holder's details not written (yet)
print("held", flush=True)
sys.stdin.read()
"""


@contextlib.contextmanager
def held_by_another_process(folder, /, *, script: str = HOLDER, target=None):
    """Yield a ``Popen`` that holds the claim of ``folder`` (``script`` run with ``target`` or ``folder``);
    it has claimed when this yields (it says so on stdout). On exit its stdin is closed (it releases and ends);
    on an error it is killed; reaped whatever happens.
    """
    proc = subprocess.Popen([sys.executable, "-c", script, str(target or folder)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "held", (line, proc.stderr.read() if proc.poll() is not None else "")
        yield proc
        if proc.poll() is None:  # a normal end: the holder releases its claim itself
            proc.stdin.close()
            proc.wait(timeout=120)  # hang guard only
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for f in (proc.stdin, proc.stdout, proc.stderr):
            with contextlib.suppress(OSError, BrokenPipeError):
                f.close()


def snapshot(folder, /) -> dict:
    """Every entry below ``folder`` (hidden ones too) -> (size, mtime_ns, bytes of files): to show nothing
    changed."""
    out = {}
    folder = Path(folder)
    if not folder.exists():
        return out
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        out[p.relative_to(folder).as_posix()] = (p.is_dir(), st.st_size, st.st_mtime_ns,
                                                 None if p.is_dir() else p.read_bytes())
    return out
