"""One writer per output folder: an exclusive claim held by the kernel (``fcntl.flock``) for the whole run.

Every stage that writes an output folder (:mod:`cyclecli.stages`, the pipeline runner for its output folder and
each stage folder, ``cyclecli quickstart``) holds :func:`claim_folder` on it from its first step to its last.
A second process that asks for the same folder meanwhile is refused at once with :class:`FolderBusy` (a
:class:`~cyclecli.errors.UserInputError`: one line naming the folder and the holder, exit code 2) before it has
read, written or deleted anything of the folder.

Scheme
------
The lock file is ``<parent>/.<name>.cyclecli-lock`` **beside** the folder, not inside it: the folder may not
exist yet, and the pipeline writes a stage into ``<name>.partial/`` and renames it onto ``<name>`` at the end,
which would carry a lock file inside away from under its holder. The path is resolved first (symbolic links,
``.``), so two spellings of one folder share one lock. When the parent is not writable (``--out .`` in a
read-only parent) and the folder exists, the lock file is ``<folder>/.cyclecli-lock`` instead.

The holder locks the file with ``flock(LOCK_EX | LOCK_NB)`` and then writes its details into it (JSON: pid,
host, command, claim time in UTC). The lock belongs to the open file description, so the kernel drops it when
the holder exits in any way, kill -9 included: there is never a stale claim to clean up, only, after a kill, a
lock file naming a process that is gone, which the next claimer simply takes. On a normal release the holder
removes the file (while still holding the lock; a claimer that opened the old file checks that its locked file
is still the one at the path and otherwise tries again). A refused claimer has at most opened the existing lock
file (or, if the holder released it in that instant, it is no longer refused); if the holder's details are not
written yet it says "held by another process".

Re-entrance and nesting: within one process a thread that holds a folder may claim it again (the pipeline
claims its output folder in ``cyclecli run`` and again in the runner; a stage nested in another); the claim is
released when the outermost ``with`` ends. Another thread of the same process is refused like another process.
A claim covers the one folder: a sub-folder is claimed separately (its own lock file) by whoever writes it, so
the pipeline claims its output folder (one pipeline per folder) and each stage folder it writes (so a
``cyclecli optimize`` into a stage folder of a running pipeline is refused, and vice versa), and a Dask worker
claims the stage folder it writes just as a serial run does.

``flock`` is local to a machine unless the file system shares it: Linux NFS (v3 with lockd, v4) maps it to
byte-range locks that all clients see; file systems that do not (some FUSE mounts) make the claim local. Only
the standard library is used (a base utility, importable from every layer).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import errno
import fcntl
import functools
import json
import os
import shlex
import socket
import sys
import threading
from pathlib import Path

from cyclecli.errors import UserInputError

LOCK_SUFFIX = ".cyclecli-lock"
"""Suffix of the lock file beside a claimed folder (``.<name>.cyclecli-lock``)."""

INSIDE_LOCK_NAME = ".cyclecli-lock"
"""Lock file inside an existing folder whose parent is not writable."""

_MAX_COMMAND_CHARS = 300


class FolderBusy(UserInputError):
    """The output folder is claimed by another process (or another thread of this one).

    Attributes
    ----------
    folder : str
    holder : dict
        The holder's details as read from the lock file (empty if it had not written them yet).
    """

    def __init__(self, folder, holder: dict, /):
        self.folder = str(folder)
        self.holder = dict(holder)
        super().__init__(f"is being written by another cyclecli run, {describe_holder(holder)}; wait for it to "
                         "finish or write elsewhere (the claim ends when that process ends, kill -9 included)",
                         path=folder)

    def __reduce__(self):  # across processes (a Dask task's error) with its attributes
        return (FolderBusy, (self.folder, self.holder))


def describe_holder(holder: dict, /) -> str:
    """``pid 123 on host, `cyclecli optimize ...` (stage x), since 2026-12-21T19:30:00Z`` from a lock file's JSON."""
    if not holder.get("pid"):
        return "held by another process (its details are not written yet)"
    text = f"pid {holder['pid']} on {holder.get('host', '?')}"
    if holder.get("command"):
        text += f", `{holder['command']}`"
    if holder.get("purpose"):
        text += f" ({holder['purpose']})"
    if holder.get("since_utc"):
        text += f", since {holder['since_utc']}"
    if holder.get("same_process"):
        text += " (another thread of this process)"
    return text


def lock_path(folder, /) -> Path:
    """The lock file of ``folder``: ``<parent>/.<name>.cyclecli-lock`` of the resolved path."""
    f = Path(folder).resolve()
    if f.parent == f:  # the root of the file system
        return f / INSIDE_LOCK_NAME
    return f.parent / f".{f.name}{LOCK_SUFFIX}"


def command_line(argv=None, /) -> str:
    """The running command as the user typed it (``cyclecli ...`` for ``python -m cyclecli``), shortened."""
    argv = list(sys.argv if argv is None else argv)
    if not argv:
        return ""
    prog = Path(argv[0]).name
    if prog in ("__main__.py", "cyclecli"):
        prog = "cyclecli"
    text = shlex.join([prog, *argv[1:]])
    return text if len(text) <= _MAX_COMMAND_CHARS else text[: _MAX_COMMAND_CHARS - 3] + "..."


@dataclasses.dataclass
class _Held:
    fd: int
    path: Path
    thread: int
    holder: dict
    made: list = dataclasses.field(default_factory=list)


_registry: dict[str, _Held] = {}
_registry_lock = threading.Lock()


@contextlib.contextmanager
def claim_folder(folder, /, *, purpose: str | None = None):
    """Hold the exclusive claim on the output folder ``folder`` for the ``with`` block (see the module docstring).

    Parameters
    ----------
    folder : path-like
        The output folder (it need not exist; missing parent folders are created for the lock file and removed
        again, when still empty, on release).
    purpose : str, optional
        What the claim is for, written into the lock file beside the command (e.g. ``"stage optimize.J7"``).

    Yields
    ------
    dict
        The holder's details written into the lock file.

    Raises
    ------
    FolderBusy
        Another process, or another thread of this one, holds the folder.
    """
    path = lock_path(folder)
    me = threading.get_ident()
    with _registry_lock:
        held = _registry.get(str(path))
    if held is not None:
        if held.thread != me:
            raise FolderBusy(folder, {**held.holder, "same_process": True})
        yield held.holder  # a nested claim: the outermost one releases it
        return
    held = _acquire(Path(folder), path, purpose, me)
    with _registry_lock:  # by the sibling path, also when the lock file is the one inside the folder
        _registry[str(path)] = held
    try:
        yield held.holder
    finally:
        with _registry_lock:
            _registry.pop(str(path), None)
        _release(held)


def _open_lock_file(folder: Path, path: Path, made: list) -> tuple[int, Path]:
    missing = []
    p = path.parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    try:
        for d in reversed(missing):
            d.mkdir()
            made.append(d)
    except FileExistsError:  # made by a concurrent claimer: fine
        pass
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666), path
    except FileNotFoundError:
        raise
    except OSError as exc:
        inside = folder.resolve() / INSIDE_LOCK_NAME
        if exc.errno not in (errno.EACCES, errno.EPERM, errno.EROFS) or not inside.parent.is_dir():
            raise UserInputError(f"cannot create the lock file that claims this output folder ({exc.strerror}: "
                                 f"{path})", path=folder) from None
        return os.open(inside, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666), inside


def _read_holder(fd: int) -> dict:
    try:
        data = json.loads(os.pread(fd, 1 << 16, 0).decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _acquire(folder: Path, path: Path, purpose, thread: int) -> _Held:
    made: list = []
    for _ in range(1000):  # only a claimer racing many releases in a row goes round more than twice
        try:
            fd, where = _open_lock_file(folder, path, made)
        except FileNotFoundError:  # a parent folder made for another claim was removed in between: again
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise FolderBusy(folder, holder) from None
        try:
            current = os.stat(where)
        except FileNotFoundError:
            current = None
        mine = os.fstat(fd)
        if current is None or (current.st_ino, current.st_dev) != (mine.st_ino, mine.st_dev):
            os.close(fd)  # the holder released and removed the file between our open and our lock: again
            continue
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "command": command_line(),
                  "since_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                  "folder": str(folder.resolve())}
        if purpose:
            holder["purpose"] = purpose
        data = (json.dumps(holder, sort_keys=True) + "\n").encode("utf-8")
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        return _Held(fd=fd, path=where, thread=thread, holder=holder, made=made)
    raise UserInputError("could not take the lock file that claims this output folder", path=folder)


def _release(held: _Held) -> None:
    try:
        with contextlib.suppress(OSError):
            st, mine = os.stat(held.path), os.fstat(held.fd)
            if (st.st_ino, st.st_dev) == (mine.st_ino, mine.st_dev):
                os.unlink(held.path)  # while still locked: see the module docstring
    finally:
        os.close(held.fd)
    for d in reversed(held.made):  # parent folders made only for the lock file, if nothing else went there
        with contextlib.suppress(OSError):
            d.rmdir()


def claims_out_dir(func, /):
    """Decorator of a stage function ``run_<stage>(inputs, *, out_dir, ...)``: the whole call holds
    :func:`claim_folder` on ``out_dir`` (no claim when ``out_dir`` is None: nothing is written).
    """

    @functools.wraps(func)
    def run(*args, **kwargs):
        out_dir = kwargs.get("out_dir")
        if out_dir is None:
            return func(*args, **kwargs)
        with claim_folder(out_dir):
            return func(*args, **kwargs)

    return run
