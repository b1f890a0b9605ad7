"""Files of ``cyclecli capacity``: the joint table (Parquet + CSV), the muscle table (Parquet) and the shortfalls
(CSV). Formats only: the stage builds the tables (:mod:`cyclecli.stages.capacity`).

* ``capacity.parquet`` (kind ``capacity_joints``, schema 1) and ``capacity.csv``: one row per (joint,
  crank-angle sample); moments in N m, positive in extension, units in the column names.
* ``capacity_muscles.parquet`` (kind ``capacity_muscles``, schema 1): one row per (right-leg muscle, crank-angle
  sample): musculotendon length and velocity, moment arms, fibre length / l_o and tendon force of each route at
  full and zero activation.
* ``capacity_pedal.csv``: per crank-angle sample, the largest upward pedal force Fy the muscles can produce (all
  joints at once, per route), the Fx of that optimum and the subjects' mean +- SD Fy.
* ``capacity_shortfalls.csv``: one row per (route, demand, joint, side, crank-angle range) where a demanded
  moment lies beyond the capacity, with the muscles that set the limit.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from cyclecli.io.atomic import write_text_atomic
from cyclecli.io.tables import write_table

JOINTS_FILE = "capacity.parquet"
JOINTS_CSV = "capacity.csv"
MUSCLES_FILE = "capacity_muscles.parquet"
PEDAL_FILE = "capacity_pedal.csv"
SHORTFALLS_FILE = "capacity_shortfalls.csv"
FIGURE_STEM = "capacity"
FILES = (JOINTS_FILE, JOINTS_CSV, MUSCLES_FILE, PEDAL_FILE, SHORTFALLS_FILE, f"{FIGURE_STEM}.png", f"{FIGURE_STEM}.pdf")
"""Every file the command writes (the figure's two formats included)."""

KIND_JOINTS = "capacity_joints"
KIND_MUSCLES = "capacity_muscles"
SCHEMA_VERSION = 1


def existing_capacity_files(out_dir, /) -> list[Path]:
    """The files of an earlier ``capacity`` run in ``out_dir``."""
    out = Path(out_dir)
    return [out / n for n in FILES if (out / n).exists()]


def write_capacity_tables(out_dir, /, *, joints: pd.DataFrame, muscles: pd.DataFrame, pedal: pd.DataFrame,
                          shortfalls: pd.DataFrame, **metadata) -> list[Path]:
    """Write the joint table (Parquet and CSV), the muscle table, the pedal table and the shortfalls, each
    atomically.

    ``metadata`` (JSON-serialisable: model, bike fit, cadence, provenance) goes into both Parquet files.
    Returns the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / JOINTS_FILE, out / JOINTS_CSV, out / MUSCLES_FILE, out / PEDAL_FILE, out / SHORTFALLS_FILE]
    write_table(joints, paths[0], kind=KIND_JOINTS, schema_version=SCHEMA_VERSION, **metadata)
    write_text_atomic(paths[1], joints.to_csv(index=False, float_format="%.6g"))
    write_table(muscles, paths[2], kind=KIND_MUSCLES, schema_version=SCHEMA_VERSION, **metadata)
    write_text_atomic(paths[3], pedal.to_csv(index=False, float_format="%.6g"))
    write_text_atomic(paths[4], shortfalls.to_csv(index=False, float_format="%.4g"))
    return paths
