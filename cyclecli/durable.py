"""Durable atomic file replacement: the one helper behind every output file and checkpoint.

A file is written to a temporary file in the target's folder, flushed and ``fsync``-ed, renamed onto the target
with :func:`os.replace` (atomic on POSIX and Windows), and then the folder itself is ``fsync``-ed so that the
rename survives a power loss. After a crash at any moment the target is either the complete old file or the
complete new one, never empty or truncated (POSIX rename semantics; ext4 ``data=ordered`` alone does not
guarantee this without the two fsyncs: see the ``rename`` and ``fsync`` man pages, and Pillai et al. 2014,
"All File Systems Are Not Created Equal", OSDI).

Only the standard library is used, so that the core (e.g. :mod:`cyclecli.optimize.checkpoint`) can use it
without importing the I/O layer; :mod:`cyclecli.io.atomic` re-exports it for the rest of the code.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

TEMP_SUFFIX = ".tmp"
"""Suffix of the temporary files (``.<name>.<random>.tmp`` beside the target)."""


def fsync_dir(path, /) -> None:
    """``fsync`` a folder, so that renames and new entries in it are on disk (a no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # e.g. Windows cannot open folders; there os.replace is already durable enough
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems (and /proc-like mounts) refuse fsync on a folder
        pass
    finally:
        os.close(fd)


def fsync_file(path, /) -> None:
    """``fsync`` a file's content (opened read-only, which suffices on POSIX)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path, /):
    """Yield a temporary path next to ``path``; on success it is made durable and renamed onto ``path``.

    On any exception (including KeyboardInterrupt) the temporary file is removed and ``path`` is untouched.
    The new file gets the permissions of the user's umask like any other file they write (``mkstemp`` would
    leave it 0600).

    Examples
    --------
    >>> with atomic_path(out) as tmp:          # doctest: +SKIP
    ...     table.to_parquet(tmp)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)
        fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def write_bytes_durable(path, data: bytes, /) -> Path:
    """Write ``data`` to ``path`` atomically and durably (see the module docstring)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)  # atomic_path fsyncs it before the rename
    return Path(path)


def write_text_durable(path, text: str, /) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and durably."""
    return write_bytes_durable(path, text.encode("utf-8"))


def stale_temporaries(path, /) -> list[Path]:
    """Temporary files of ``path`` left behind by a process killed while writing it (``.<name>.*.tmp``)."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.name}.*{TEMP_SUFFIX}"))
