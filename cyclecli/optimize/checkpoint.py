"""Checkpoints of an optimisation run: one plain JSON file, written atomically, never pickled.

Layout (``format`` = ``"cyclecli-optimize-checkpoint"``, ``version`` = 1)::

    {"format": ..., "version": 1,
     "fingerprint": {...},        # everything that must match to resume: criterion, settings, targets hash, seed...
     "anneal_state": {...},       # AnnealState.to_dict() at the last temperature boundary (incl. the RNG state)
                                  # or, for --method cmaes, "cmaes_state": CmaesState.to_dict() (the values of
                                  # x0 and of every finished generation, replayed on resume)
     "wall_time_s": float,        # wall time spent before this checkpoint, over all sessions
     "counters": {...},           # penalty counters so far, over all sessions: n_failed, n_out_of_band,
                                  # n_not_steady (ExcitationProblem.counters())
     "final": null | {...}}       # set when the run ended: status, message, x, f, n_eval

The evaluation budget MAXEVL is not part of the fingerprint: a run stopped by MAXEVL can be resumed with a larger
budget and then continues exactly as an uninterrupted run with that budget would have.

``counters`` are the objective's counts at the moment of ``anneal_state``, so that a resumed run reports the
same totals as an uninterrupted one (a damaged entry is refused).

The write is :func:`cyclecli.durable.write_text_durable` (temporary file, fsync, rename, fsync of the folder):
the same helper as every other output, in a standard-library module because the core may not import the I/O
layer. A kill or a power loss during a write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from cyclecli.durable import write_text_durable

FORMAT = "cyclecli-optimize-checkpoint"
VERSION = 1


class CheckpointMismatch(ValueError):
    """A checkpoint belongs to another problem; ``key`` names the first differing entry."""

    def __init__(self, message, *, key):
        super().__init__(message)
        self.key = key


def array_digest(*arrays) -> str:
    """SHA-256 of the float64 bytes of arrays (to recognise the same targets on resume)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


STATE_KEYS = ("anneal_state", "cmaes_state")
"""Where a checkpoint holds the optimiser's state: the annealer's, or CMA-ES's."""


def make_checkpoint(anneal_state: dict, /, *, fingerprint: dict, wall_time_s: float, final: dict | None = None,
                    counters: dict | None = None, state_key: str = "anneal_state") -> dict:
    """Assemble the checkpoint dict (``counters``: the problem's penalty counters, default none counted;
    ``state_key``: one of :data:`STATE_KEYS`).
    """
    if state_key not in STATE_KEYS:
        raise ValueError(f"state_key must be one of {STATE_KEYS}")
    counters = {"n_failed": 0, "n_out_of_band": 0, "n_not_steady": 0} if counters is None else counters
    return {"format": FORMAT, "version": VERSION, "fingerprint": fingerprint, state_key: anneal_state,
            "wall_time_s": float(wall_time_s), "counters": {k: int(v) for k, v in counters.items()}, "final": final}


def save_checkpoint(path, checkpoint: dict, /) -> Path:
    """Write ``checkpoint`` as JSON to ``path`` atomically and durably (see the module docstring)."""
    return write_text_durable(path, json.dumps(checkpoint, indent=1, allow_nan=True))


def load_checkpoint(path, /) -> dict:
    """Read and check a checkpoint file.

    Raises
    ------
    FileNotFoundError
        If it does not exist.
    ValueError
        If it is not valid JSON or not a cyclecli optimisation checkpoint of this version.
    """
    text = Path(path).read_text(encoding="utf-8")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ValueError("not a cyclecli optimisation checkpoint")
    if d.get("version") != VERSION:
        raise ValueError(f"checkpoint version {d.get('version')!r}, this cyclecli reads version {VERSION}")
    for key in ("fingerprint", "wall_time_s", "counters"):
        if key not in d:
            raise ValueError(f"checkpoint lacks '{key}'")
    held = [k for k in STATE_KEYS if k in d]
    if len(held) != 1:
        raise ValueError("checkpoint must hold exactly one of 'anneal_state' and 'cmaes_state'")
    if not isinstance(d["fingerprint"], dict) or not isinstance(d[held[0]], dict):
        raise ValueError(f"checkpoint's fingerprint and {held[0]} must be objects")
    counters = d["counters"]
    if not (isinstance(counters, dict) and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                                               for v in counters.values())):
        raise ValueError("checkpoint's counters must be non-negative integers")
    return d


def check_fingerprint(stored: dict, current: dict, /) -> None:
    """Raise :class:`CheckpointMismatch` naming the first entry where ``stored`` and ``current`` differ."""
    for key in sorted(set(stored) | set(current)):
        a, b = stored.get(key), current.get(key)
        if not _same(a, b):
            raise CheckpointMismatch(f"checkpoint was made with {key} = {_short(a)}, this run has {_short(b)}; "
                                     "use the same settings or a new output folder", key=key)


def _same(a, b):
    # Compare after a JSON round trip so tuples/lists and ints/floats compare like the stored file.
    a = json.loads(json.dumps(a))
    b = json.loads(json.dumps(b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _short(v):
    s = json.dumps(v)
    return s if len(s) <= 80 else s[:77] + "..."
