"""Parquet tables with units and provenance in the file metadata.

Every on-disk table of cyclecli is a Parquet file whose column names carry their unit (``time_s``,
``knee_moment_Nm``) and whose schema metadata holds, under the key ``cyclecli``, a JSON object::

    {"kind": "...", "schema_version": 1, "cyclecli_version": "...", "units": {column: unit},
     "provenance": {...}, ...}

``kind`` names the table type (e.g. ``processed_timeseries``); readers check it and the schema version so
that a file from the wrong stage or an older cyclecli gets a clear error.
"""

from __future__ import annotations

import json

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cyclecli import __version__
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import atomic_path

META_KEY = b"cyclecli"


def write_table(df: pd.DataFrame, path, /, *, kind: str, schema_version: int, units: dict | None = None,
                **metadata) -> None:
    """Write ``df`` to Parquet atomically with cyclecli metadata.

    Parameters
    ----------
    df : pandas.DataFrame
        The table; its index is not stored.
    path : path-like
        Output file.
    kind : str
        Table type, checked by :func:`read_table`.
    schema_version : int
        Version of that table type's schema.
    units : dict, optional
        Column -> unit string. Columns whose name ends with a unit suffix need no entry but may have one.
    **metadata
        Further JSON-serialisable entries (provenance, parameters, subject data).
    """
    meta = {"kind": kind, "schema_version": int(schema_version), "cyclecli_version": __version__,
            "units": dict(units or {})}
    meta.update(metadata)
    table = pa.Table.from_pandas(df, preserve_index=False)
    existing = table.schema.metadata or {}
    table = table.replace_schema_metadata({**existing, META_KEY: json.dumps(meta, default=_json_default)})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_table(path, /, *, kind: str | None = None, schema_version: int | None = None):
    """Read a cyclecli Parquet table; returns ``(DataFrame, metadata dict)``.

    Raises
    ------
    UserInputError
        If the file is missing, unreadable, not a cyclecli table, of another kind, or of another schema version.
    """
    try:
        table = pq.read_table(path)
        frame = table.to_pandas()
    except FileNotFoundError:
        raise UserInputError("file not found", path=path) from None
    except (pa.ArrowException, OSError, ValueError, KeyError, TypeError, IndexError, UnicodeDecodeError) as exc:
        # a damaged file or damaged pandas metadata: pyarrow raises ArrowException (Invalid, IOError,
        # NotImplemented...), pandas' metadata reader KeyError/TypeError
        raise UserInputError(f"not a readable Parquet file ({type(exc).__name__}: {exc})", path=path) from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise UserInputError("not a cyclecli table (no 'cyclecli' metadata); was it written by cyclecli?",
                             path=path)
    try:
        meta = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserInputError(f"damaged 'cyclecli' metadata (not JSON: {exc})", path=path) from None
    if not isinstance(meta, dict):
        raise UserInputError("damaged 'cyclecli' metadata (not a JSON object)", path=path)
    if kind is not None and meta.get("kind") != kind:
        raise UserInputError(f"expected a '{kind}' table, found '{meta.get('kind')}'", path=path)
    if schema_version is not None and meta.get("schema_version") != schema_version:
        raise UserInputError(
            f"schema version {meta.get('schema_version')} of '{meta.get('kind')}', this cyclecli reads version "
            f"{schema_version}: re-run the stage that made it", path=path)
    return frame, meta


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
