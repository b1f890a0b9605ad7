"""Atomic, durable file output: write to a temporary file in the target folder, fsync, rename, fsync the folder.

A crash, a power loss or a user error never leaves a half-written or empty output behind. The mechanism lives in
:mod:`cyclecli.durable` (standard library only, shared with the optimiser's checkpoints); this module is the
I/O layer's entry point to it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from cyclecli.durable import atomic_path, write_bytes_durable, write_text_durable

__all__ = ["atomic_path", "file_sha256", "write_bytes_atomic", "write_text_atomic"]


def write_text_atomic(path, text: str, /) -> Path:
    """Write ``text`` to ``path`` atomically and durably (UTF-8)."""
    return write_text_durable(path, text)


def write_bytes_atomic(path, data: bytes, /) -> Path:
    """Write ``data`` to ``path`` atomically and durably."""
    return write_bytes_durable(path, data)


def file_sha256(path, /) -> str:
    """Hex SHA-256 of a file's content."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
