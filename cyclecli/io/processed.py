"""Processed-trial files (docs/design.md section 2): writers and readers.

* ``<trial_id>.timeseries.parquet`` (kind ``processed_timeseries``, schema 1): one row per video frame.
* ``<trial_id>.cycles.parquet`` (kind ``processed_cycles``, schema 1): one row per (cycle, crank-angle sample).

Both carry in their metadata ``subject`` (the raw ``[trial]`` table), ``parameters`` (the processing
configuration), ``provenance`` (input file SHA-256s and the cyclecli version), ``n_cycles``, ``n_accepted`` and
the processing summary (rejections by cadence and power, hip joint centre motion, filled gaps), and ``inputs``
(written by ``cyclecli process``: the trials, every file read with its SHA-256, the entries of the input folders
that were ignored and the trials skipped as invalid with ``--skip-invalid``, each with the reason).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
from pathlib import Path

import numpy as np

from cyclecli import __version__
from cyclecli.io.tables import read_table, write_table
from cyclecli.processing.process import POINTS, ProcessedTrial

TIMESERIES_KIND = "processed_timeseries"
CYCLES_KIND = "processed_cycles"
SCHEMA_VERSION = 1

# longest suffix first, so that "_m_s2" wins over "_m"
_UNIT_SUFFIXES = (("_rad_s2", "rad/s^2"), ("_m_s2", "m/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"),
                  ("_rad", "rad"), ("_deg", "deg"), ("_rpm", "rev/min"), ("_W", "W"), ("_N", "N"), ("_m", "m"),
                  ("_s", "s"))


def timeseries_columns() -> list[str]:
    """Column names of the processed time series, in file order."""
    cols = ["time_s", "crank_angle_rad", "crank_angular_velocity_rad_s", "crank_angular_acceleration_rad_s2",
            "pedal_angle_rad", "pedal_angular_velocity_rad_s", "pedal_angular_acceleration_rad_s2",
            "pedal_force_tangential_N", "pedal_force_normal_N", "pedal_force_x_N", "pedal_force_y_N"]
    for p in POINTS:
        cols += [f"{p}_x_m", f"{p}_y_m", f"{p}_vx_m_s", f"{p}_vy_m_s", f"{p}_ax_m_s2", f"{p}_ay_m_s2"]
    return cols + ["cycle_index"]


def unit_of(column: str) -> str:
    """Unit of a column from its suffix ("" for dimensionless columns such as ``cycle_index``)."""
    for suffix, unit in _UNIT_SUFFIXES:
        if column.endswith(suffix):
            return unit
    return ""


def config_to_dict(obj) -> dict:
    """A (nested) frozen dataclass as a JSON-ready dict, enums as their values."""

    def conv(v):
        if isinstance(v, enum.Enum):
            return v.value
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        return v

    return conv(dataclasses.asdict(obj))


def output_paths(out_dir, trial_id: str) -> tuple[Path, Path]:
    """``(<out>/<trial_id>.timeseries.parquet, <out>/<trial_id>.cycles.parquet)``."""
    out = Path(out_dir)
    return out / f"{trial_id}.timeseries.parquet", out / f"{trial_id}.cycles.parquet"


def processed_frames(result: ProcessedTrial, /):
    """The two tables of a processed trial, as written to disk: ``(timeseries, cycles)`` DataFrames.

    ``timeseries`` has one row per video frame (:func:`timeseries_columns`); ``cycles`` one row per (cycle,
    crank-angle sample) with ``cycle_index``, ``crank_angle_deg``, ``accepted``, ``cadence_rpm``,
    ``mean_power_W`` and the time-series columns.
    """
    import pandas as pd

    cols = timeseries_columns()
    ts = pd.DataFrame({c: result.timeseries[c] for c in cols})
    ts["cycle_index"] = ts["cycle_index"].astype(np.int64)

    cyc = result.cycles
    n_c, n_p = cyc.n_cycles, cyc.n_points
    long = {"cycle_index": np.repeat(np.arange(n_c, dtype=np.int64), n_p),
            "crank_angle_deg": np.tile(cyc.crank_angle_deg, n_c),
            "accepted": np.repeat(result.accepted, n_p),
            "cadence_rpm": np.repeat(result.cadence_rpm, n_p),
            "mean_power_W": np.repeat(result.mean_power_W, n_p)}
    for c in cols:
        if c != "cycle_index":
            long[c] = cyc.columns[c].reshape(-1)
    cycles = pd.DataFrame(long)
    return ts, cycles


def write_processed(result: ProcessedTrial, out_dir, /, *, parameters: dict, input_sha256: dict,
                    events=(), inputs: dict | None = None) -> tuple[Path, Path]:
    """Write the two processed files of a trial atomically; returns their paths.

    Parameters
    ----------
    result : ProcessedTrial
        From :func:`cyclecli.processing.process_trial`.
    out_dir : path-like
        Output folder (created).
    parameters : dict
        The processing configuration (``config_to_dict(ProcessConfig)``).
    input_sha256 : dict
        Input file -> SHA-256.
    events : sequence of (context, label, time_s), optional
        The raw trial's events (``RawTrial.events``), stored in the metadata as ``events``.
    inputs : dict, optional
        What the ``process`` run read, ignored and skipped, and why
        (:meth:`cyclecli.io.trial.TrialDiscovery.to_dict`); stored as ``inputs`` in the metadata.
    """
    ts_path, cyc_path = output_paths(out_dir, result.info.trial_id)
    ts, cycles = processed_frames(result)
    cyc = result.cycles
    meta = {"subject": dataclasses.asdict(result.info), "parameters": parameters,
            "events": [{"context": c, "label": lab, "time_s": float(t)} for c, lab, t in events],
            "provenance": {"input_sha256": dict(input_sha256), "cyclecli_version": __version__},
            **({} if inputs is None else {"inputs": inputs}),
            **result.summary(),
            "cycles": {"start_time_s": cyc.start_time_s.tolist(), "end_time_s": cyc.end_time_s.tolist(),
                       "cadence_rpm": result.cadence_rpm.tolist(), "mean_power_W": result.mean_power_W.tolist(),
                       "cadence_ok": result.cadence_ok.tolist(), "power_ok": result.power_ok.tolist()}}
    write_table(ts, ts_path, kind=TIMESERIES_KIND, schema_version=SCHEMA_VERSION,
                units={c: unit_of(c) for c in ts.columns}, **meta)
    try:
        write_table(cycles, cyc_path, kind=CYCLES_KIND, schema_version=SCHEMA_VERSION,
                    units={c: unit_of(c) for c in cycles.columns}, **meta)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            ts_path.unlink()
        raise
    return ts_path, cyc_path


def read_processed_timeseries(path, /):
    """Read ``<trial_id>.timeseries.parquet``; returns ``(DataFrame, metadata)`` (kind and schema checked)."""
    return read_table(path, kind=TIMESERIES_KIND, schema_version=SCHEMA_VERSION)


def read_processed_cycles(path, /):
    """Read ``<trial_id>.cycles.parquet``; returns ``(DataFrame, metadata)`` (kind and schema checked)."""
    return read_table(path, kind=CYCLES_KIND, schema_version=SCHEMA_VERSION)
