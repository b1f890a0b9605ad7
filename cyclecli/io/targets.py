"""On-disk tables of ``cyclecli inverse-dynamics``: per-cycle results, subject means, targets, EMG targets.

Tables (docs/design.md section 3), all Parquet through :mod:`cyclecli.io.tables`, schema version 1:

* ``<trial_id>.id.parquet`` (kind ``id_cycles``): one row per (cycle, crank-angle sample) of a trial.
* ``<trial_id>.id_timeseries.parquet`` (kind ``id_timeseries``): the same quantities per video frame, with
  ``time_s``, ``crank_angle_deg`` (continuous) and ``cycle_index`` (-1 outside a whole cycle).
* ``subject_means.parquet`` (kind ``subject_means``): ``subject_id``, ``quantity``, ``crank_angle_deg``,
  ``mean``, ``sd``, ``n_cycles``, ``units``.
* ``targets.parquet`` (kind ``targets``): ``quantity`` (``TRACKED_QUANTITIES``), ``crank_angle_deg``,
  ``mean``, ``sd``, ``n_subjects``, ``units`` (``QUANTITY_UNITS``: pedal angle in deg).
* ``emg_targets.parquet`` (kind ``emg_targets``): ``group``, ``onset_deg``, ``onset_sd_deg``, ``offset_deg``,
  ``offset_sd_deg``, ``status``, ``source``.

This module also reads the processed trials of ``cyclecli process`` (section 2) and the EMG timing CSV; the
stage that computes the tables is :mod:`cyclecli.stages.inverse_dynamics`. Values on disk use the on-disk units
(degrees for angles, with ``_deg`` in the column name).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli.conventions import EXCITATION_GROUPS, QUANTITY_UNITS, TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.tables import read_table, write_table

logger = logging.getLogger(__name__)

SCHEMA_VERSION = 1
KIND_ID_CYCLES = "id_cycles"
KIND_SUBJECT_MEANS = "subject_means"
KIND_TARGETS = "targets"
KIND_EMG_TARGETS = "emg_targets"
KIND_PROCESSED_TIMESERIES = "processed_timeseries"
KIND_PROCESSED_CYCLES = "processed_cycles"
PROCESSED_SCHEMA_VERSION = 1

TIMESERIES_SUFFIX = ".timeseries.parquet"
CYCLES_SUFFIX = ".cycles.parquet"
ID_SUFFIX = ".id.parquet"
ID_FRAMES_SUFFIX = ".id_timeseries.parquet"
KIND_ID_TIMESERIES = "id_timeseries"
TARGETS_FILE = "targets.parquet"
EMG_TARGETS_FILE = "emg_targets.parquet"
SUBJECT_MEANS_FILE = "subject_means.parquet"

EMG_COLUMNS = ("group", "onset_deg", "onset_sd_deg", "offset_deg", "offset_sd_deg", "status", "source")
EMG_STATUS = ("QUOTED", "QUOTED-SECONDARY", "DERIVED", "ESTIMATE", "MEASURED")
"""Allowed values of the EMG ``status`` column (QUOTED from the source, QUOTED-SECONDARY from a citing source,
DERIVED by a stated method, ESTIMATE unverified, MEASURED in the user's own laboratory)."""

DEFAULT_EMG_TIMING = "emg_timing_neptune1997.csv"
"""File name of the package's EMG timing table in ``cyclecli/data``."""

POINT_COLUMNS = {"hip": "hip_joint_centre", "knee": "lateral_epicondyle", "ankle": "lateral_malleolus",
                 "pedal": "pedal_spindle"}
"""Inverse-dynamics point -> processed point prefix (hip joint centre, knee, ankle, pedal spindle)."""

_DEG = float(np.rad2deg(1.0))


@dataclasses.dataclass(frozen=True)
class EmgTargets:
    """EMG onset/offset timing per EMG group (crank angles in deg; NaN SD where the source gives none).

    Attributes
    ----------
    groups : tuple of str
    onset_deg, onset_sd_deg, offset_deg, offset_sd_deg : ndarray, shape (n_groups,)
    status, source : tuple of str
    """

    groups: tuple
    onset_deg: np.ndarray
    onset_sd_deg: np.ndarray
    offset_deg: np.ndarray
    offset_sd_deg: np.ndarray
    status: tuple
    source: tuple

    def as_dict(self) -> dict[str, tuple[float, float, float, float]]:
        """Group -> ``(onset_deg, onset_sd_deg, offset_deg, offset_sd_deg)``."""
        return {g: (float(self.onset_deg[i]), float(self.onset_sd_deg[i]), float(self.offset_deg[i]),
                    float(self.offset_sd_deg[i])) for i, g in enumerate(self.groups)}

    def to_frame(self) -> pd.DataFrame:
        """The table in ``emg_targets`` layout."""
        return pd.DataFrame({"group": list(self.groups), "onset_deg": self.onset_deg,
                             "onset_sd_deg": self.onset_sd_deg, "offset_deg": self.offset_deg,
                             "offset_sd_deg": self.offset_sd_deg, "status": list(self.status),
                             "source": list(self.source)})


@dataclasses.dataclass(frozen=True)
class Targets:
    """The tracking targets (what every criterion compares a simulation with).

    Attributes
    ----------
    quantities : tuple of str
        ``TRACKED_QUANTITIES``, the row order of ``mean`` and ``sd``.
    crank_angle_deg : ndarray, shape (n_grid,)
        Crank-angle grid, deg (0 .. 360 - 360/n_grid).
    mean, sd : ndarray, shape (n_quantities, n_grid)
        Group mean and SD (floored, > 0) in the on-disk units of ``units`` (N, deg, N m).
    n_subjects : int
    units : dict
        Quantity -> unit string.
    sd_floor : dict
        Quantity -> SD floor used, in on-disk units.
    subjects : tuple of str
    emg : EmgTargets or None
        From ``emg_targets.parquet`` beside the targets, None when absent.
    path : Path
        The targets file read.
    bike_fit : dict or None
        The subjects' bike fit (metadata ``bike_fit`` written by ``inverse-dynamics``: mean hip joint centre
        relative to the crank spindle ``hip_x_m``, ``hip_y_m``, ``crank_length_m`` and per subject); None in
        targets written before it was recorded.
    conditions : dict or None
        The subjects' cadence and brake power (metadata ``conditions`` written by ``inverse-dynamics``: the
        default ``cadence_rpm`` and ``power_W`` of a run, their sources, the protocol's and the measured values;
        :mod:`cyclecli.model.conditions`); None in targets written before it was recorded.
    """

    quantities: tuple
    crank_angle_deg: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    n_subjects: int
    units: dict
    sd_floor: dict
    subjects: tuple
    emg: EmgTargets | None
    path: Path
    bike_fit: dict | None = None
    conditions: dict | None = None

    def curve(self, quantity: str, /) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, sd)`` arrays (n_grid,) of one quantity."""
        i = self.quantities.index(quantity)
        return self.mean[i], self.sd[i]


# ------------------------------------------------------------------------------------------------- EMG timing


def default_emg_timing_path() -> Path:
    """The package's EMG timing table (``cyclecli/data/emg_timing_neptune1997.csv``)."""
    return Path(str(importlib.resources.files("cyclecli") / "data" / DEFAULT_EMG_TIMING))


def read_emg_timing(path=None, /) -> EmgTargets:
    """Read an EMG timing CSV (columns ``group,onset_deg,onset_sd_deg,offset_deg,offset_sd_deg,status,source``).

    Parameters
    ----------
    path : path-like, optional
        The CSV; default :func:`default_emg_timing_path`. Extra columns are ignored.

    Raises
    ------
    UserInputError
        Missing file or column, an unknown or repeated group, a non-numeric or out-of-range angle
        (onset/offset must lie in [0, 360] deg; SDs, when given, must be > 0), an unknown status.
    """
    if path is None:
        path = default_emg_timing_path()
        if not path.is_file():
            raise UserInputError("the package's default EMG timing table is not installed; pass --emg-timing FILE",
                                 path=path)
    path = Path(path)
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
    except FileNotFoundError:
        raise UserInputError("file not found", path=path) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise UserInputError(f"not a readable CSV ({exc})", path=path) from None
    for c in EMG_COLUMNS:
        if c not in df.columns:
            raise UserInputError(f"missing column; expected columns {','.join(EMG_COLUMNS)}", path=path, key=c)
    if df.empty:
        raise UserInputError("no rows", path=path)
    groups = [g.strip() for g in df["group"]]
    for i, g in enumerate(groups):
        if g not in EXCITATION_GROUPS:
            raise UserInputError(f"row {i + 2}: unknown group {g!r}; expected one of {', '.join(EXCITATION_GROUPS)}",
                                 path=path, key="group")
        if groups.index(g) != i:
            raise UserInputError(f"row {i + 2}: group {g!r} appears more than once", path=path, key="group")

    def numbers(col, *, required, sd):
        out = np.empty(len(df))
        for i, raw in enumerate(df[col]):
            raw = raw.strip()
            if raw == "":
                if required:
                    raise UserInputError(f"row {i + 2} ({groups[i]}): value missing, expected a crank angle in deg",
                                         path=path, key=col)
                out[i] = np.nan
                continue
            try:
                v = float(raw)
            except ValueError:
                raise UserInputError(f"row {i + 2} ({groups[i]}): {raw!r} is not a number", path=path,
                                     key=col) from None
            if sd and not (np.isfinite(v) and v > 0):
                raise UserInputError(f"row {i + 2} ({groups[i]}): SD must be > 0 deg (or empty), got {raw}",
                                     path=path, key=col)
            if not sd and not (0.0 <= v <= 360.0):
                raise UserInputError(f"row {i + 2} ({groups[i]}): crank angle must lie in [0, 360] deg, got {raw}",
                                     path=path, key=col)
            out[i] = v
        return out

    status = tuple(s.strip().upper() for s in df["status"])
    for i, s in enumerate(status):
        if s not in EMG_STATUS:
            raise UserInputError(f"row {i + 2} ({groups[i]}): status {s!r}, expected one of {', '.join(EMG_STATUS)}",
                                 path=path, key="status")
    return EmgTargets(
        groups=tuple(groups),
        onset_deg=numbers("onset_deg", required=True, sd=False),
        onset_sd_deg=numbers("onset_sd_deg", required=False, sd=True),
        offset_deg=numbers("offset_deg", required=True, sd=False),
        offset_sd_deg=numbers("offset_sd_deg", required=False, sd=True),
        status=status,
        source=tuple(s.strip() for s in df["source"]),
    )


def write_emg_targets(emg: EmgTargets, path, /, **metadata) -> Path:
    """Write ``emg_targets.parquet``."""
    write_table(emg.to_frame(), path, kind=KIND_EMG_TARGETS, schema_version=SCHEMA_VERSION,
                units={"onset_deg": "deg", "onset_sd_deg": "deg", "offset_deg": "deg", "offset_sd_deg": "deg"},
                **metadata)
    return Path(path)


def read_emg_targets(path, /) -> EmgTargets:
    """Read ``emg_targets.parquet`` written by :func:`write_emg_targets`."""
    df, _ = read_table(path, kind=KIND_EMG_TARGETS, schema_version=SCHEMA_VERSION)
    for c in EMG_COLUMNS:
        if c not in df.columns:
            raise UserInputError("missing column", path=path, key=c)
    return EmgTargets(groups=tuple(df["group"]), onset_deg=df["onset_deg"].to_numpy(float),
                      onset_sd_deg=df["onset_sd_deg"].to_numpy(float), offset_deg=df["offset_deg"].to_numpy(float),
                      offset_sd_deg=df["offset_sd_deg"].to_numpy(float), status=tuple(df["status"]),
                      source=tuple(df["source"]))


# ---------------------------------------------------------------------------------------------------- targets

TARGET_COLUMNS = ("quantity", "crank_angle_deg", "mean", "sd", "n_subjects", "units")


def write_targets(crank_angle_deg, mean, sd, /, *, n_subjects: int, path, sd_floor: dict, **metadata) -> Path:
    """Write ``targets.parquet``.

    Parameters
    ----------
    crank_angle_deg : array_like, shape (n_grid,)
    mean, sd : dict
        Quantity (every one of ``TRACKED_QUANTITIES``) -> array (n_grid,) in on-disk units (``QUANTITY_UNITS``).
    n_subjects : int
    path : path-like
    sd_floor : dict
        Quantity -> SD floor used (on-disk units), stored in the metadata.
    **metadata
        Further metadata (subjects, provenance).
    """
    grid = np.asarray(crank_angle_deg, dtype=float)
    rows = []
    for q in TRACKED_QUANTITIES:
        rows.append(pd.DataFrame({"quantity": q, "crank_angle_deg": grid, "mean": np.asarray(mean[q], float),
                                  "sd": np.asarray(sd[q], float), "n_subjects": int(n_subjects),
                                  "units": QUANTITY_UNITS[q]}))
    df = pd.concat(rows, ignore_index=True)
    write_table(df, path, kind=KIND_TARGETS, schema_version=SCHEMA_VERSION, units={"crank_angle_deg": "deg"},
                sd_floor={q: float(sd_floor[q]) for q in TRACKED_QUANTITIES},
                sd_floor_units={q: QUANTITY_UNITS[q] for q in TRACKED_QUANTITIES}, **metadata)
    return Path(path)


def read_targets(dir_or_file, /) -> Targets:
    """Read the tracking targets: ``targets.parquet`` and, when present beside it, ``emg_targets.parquet``.

    Parameters
    ----------
    dir_or_file : path-like
        The output folder of ``cyclecli inverse-dynamics`` or the targets file itself.

    Returns
    -------
    Targets
        ``mean``/``sd`` of shape (7, n_grid) in ``TRACKED_QUANTITIES`` order, on-disk units.

    Raises
    ------
    UserInputError
        Not a targets table (or an older schema), a missing quantity or column, grids that differ between
        quantities, or non-finite values. A zero or negative SD is raised to the floor recorded in the file
        (or the default floor) with a logged warning, since it would divide by zero in every criterion.
    """
    from cyclecli.inverse.ensemble import apply_sd_floor, default_sd_floor

    p = Path(dir_or_file)
    path = p / TARGETS_FILE if p.is_dir() else p
    df, meta = read_table(path, kind=KIND_TARGETS, schema_version=SCHEMA_VERSION)
    for c in TARGET_COLUMNS:
        if c not in df.columns:
            raise UserInputError(f"missing column; expected {', '.join(TARGET_COLUMNS)}", path=path, key=c)
    floors_si = default_sd_floor()
    floors = {q: floors_si[q] * (_DEG if QUANTITY_UNITS[q] == "deg" else 1.0) for q in TRACKED_QUANTITIES}
    floors.update({q: float(v) for q, v in (meta.get("sd_floor") or {}).items() if q in floors})
    grid = None
    means, sds, units = [], [], {}
    for q in TRACKED_QUANTITIES:
        sub = df[df["quantity"] == q].sort_values("crank_angle_deg")
        if sub.empty:
            raise UserInputError(f"no rows for quantity {q!r}", path=path, key="quantity")
        g = sub["crank_angle_deg"].to_numpy(float)
        if grid is None:
            grid = g
        elif g.shape != grid.shape or not np.allclose(g, grid, atol=1e-9):
            raise UserInputError(f"quantity {q!r} is on another crank-angle grid than {TRACKED_QUANTITIES[0]!r}",
                                 path=path, key="crank_angle_deg")
        m, s = sub["mean"].to_numpy(float), sub["sd"].to_numpy(float)
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(s))):
            raise UserInputError(f"non-finite mean or sd for {q!r}", path=path, key=q)
        u = str(sub["units"].iloc[0])
        if u != QUANTITY_UNITS[q]:
            raise UserInputError(f"units {u!r} for {q!r}, expected {QUANTITY_UNITS[q]!r}", path=path, key="units")
        units[q] = u
        s, _ = apply_sd_floor(s, floor=floors[q], name=f"{q} in {path}", unit=u)
        means.append(m)
        sds.append(s)
    emg_path = path.parent / EMG_TARGETS_FILE
    emg = read_emg_targets(emg_path) if emg_path.exists() else None
    return Targets(quantities=TRACKED_QUANTITIES, crank_angle_deg=grid, mean=np.vstack(means), sd=np.vstack(sds),
                   n_subjects=int(df["n_subjects"].iloc[0]), units=units, sd_floor=floors,
                   subjects=tuple(meta.get("subjects", ())), emg=emg, path=path,
                   bike_fit=meta.get("bike_fit") if isinstance(meta.get("bike_fit"), dict) else None,
                   conditions=meta.get("conditions") if isinstance(meta.get("conditions"), dict) else None)


def write_subject_means(df: pd.DataFrame, path, /, **metadata) -> Path:
    """Write ``subject_means.parquet``.

    Columns ``subject_id, quantity, crank_angle_deg, mean, sd, n_cycles, units``.
    """
    write_table(df, path, kind=KIND_SUBJECT_MEANS, schema_version=SCHEMA_VERSION, units={"crank_angle_deg": "deg"},
                **metadata)
    return Path(path)


def read_subject_means(path, /) -> pd.DataFrame:
    """Read ``subject_means.parquet`` (a folder is accepted: its ``subject_means.parquet``)."""
    p = Path(path)
    df, _ = read_table(p / SUBJECT_MEANS_FILE if p.is_dir() else p, kind=KIND_SUBJECT_MEANS,
                       schema_version=SCHEMA_VERSION)
    return df


def write_id_cycles(df: pd.DataFrame, path, /, **metadata) -> Path:
    """Write ``<trial_id>.id.parquet`` (one row per cycle and crank-angle sample)."""
    write_table(df, path, kind=KIND_ID_CYCLES, schema_version=SCHEMA_VERSION, **metadata)
    return Path(path)


def read_id_cycles(path, /) -> tuple[pd.DataFrame, dict]:
    """Read ``<trial_id>.id.parquet``; returns ``(DataFrame, metadata)``."""
    return read_table(path, kind=KIND_ID_CYCLES, schema_version=SCHEMA_VERSION)


# ------------------------------------------------------------------------------------------ processed trials


@dataclasses.dataclass(frozen=True)
class ProcessedTrial:
    """One processed trial (docs/design.md section 2) as read from its two files.

    Attributes
    ----------
    trial_id, subject_id : str
    mass_kg, height_m, crank_length_m : float
    timeseries : pandas.DataFrame
        Per-frame table (kind ``processed_timeseries``).
    cycles : pandas.DataFrame
        Per (cycle, grid sample) table (kind ``processed_cycles``).
    grid_deg : ndarray, shape (n_grid,)
        Crank-angle grid of the cycles table.
    accepted : dict
        cycle_index -> accepted flag.
    subject : dict
        The ``subject`` metadata (the raw trial's ``[trial]`` table).
    timeseries_path, cycles_path : Path
    """

    trial_id: str
    subject_id: str
    mass_kg: float
    height_m: float
    crank_length_m: float
    timeseries: pd.DataFrame
    cycles: pd.DataFrame
    grid_deg: np.ndarray
    accepted: dict
    subject: dict
    timeseries_path: Path
    cycles_path: Path


def resolve_processed_inputs(inputs, /) -> list[tuple[Path, Path]]:
    """Pairs ``(<trial>.timeseries.parquet, <trial>.cycles.parquet)`` from folders and files.

    A folder contributes every ``*.timeseries.parquet`` in it; a file may be either member of a pair (the
    other must sit beside it). Duplicates are removed, order is kept.
    """
    pairs, seen = [], set()
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.glob("*" + TIMESERIES_SUFFIX))
            if not found:
                raise UserInputError(f"no processed trials (*{TIMESERIES_SUFFIX}) in this folder; run "
                                     "'cyclecli process' first", path=p)
        elif p.name.endswith(TIMESERIES_SUFFIX):
            found = [p]
        elif p.name.endswith(CYCLES_SUFFIX):
            found = [p.with_name(p.name[: -len(CYCLES_SUFFIX)] + TIMESERIES_SUFFIX)]
        elif not p.exists():
            raise UserInputError("file not found", path=p)
        else:
            raise UserInputError(f"not a processed trial: expected a folder, *{TIMESERIES_SUFFIX} or "
                                 f"*{CYCLES_SUFFIX} (output of 'cyclecli process')", path=p)
        for ts in found:
            cyc = ts.with_name(ts.name[: -len(TIMESERIES_SUFFIX)] + CYCLES_SUFFIX)
            for f in (ts, cyc):
                if not f.is_file():
                    raise UserInputError("file not found (a processed trial needs both its .timeseries and "
                                         ".cycles files)", path=f)
            key = ts.resolve()
            if key not in seen:
                seen.add(key)
                pairs.append((ts, cyc))
    if not pairs:
        raise UserInputError("no processed trials given")
    return pairs


def _timeseries_columns():
    cols = ["time_s", "crank_angle_rad", "pedal_angle_rad", "pedal_force_x_N", "pedal_force_y_N", "cycle_index"]
    for prefix in POINT_COLUMNS.values():
        cols += [f"{prefix}_{c}" for c in ("x_m", "y_m", "vx_m_s", "vy_m_s", "ax_m_s2", "ay_m_s2")]
    return cols


def _subject_value(subject: dict, key: str, path) -> float:
    if key not in subject:
        raise UserInputError("subject metadata lacks this key (needed for the segment parameters); re-run "
                             "'cyclecli process' with it in the trial's [trial] table", path=path, key=f"subject.{key}")
    try:
        v = float(subject[key])
    except (TypeError, ValueError):
        raise UserInputError(f"expected a number, got {subject[key]!r}", path=path, key=f"subject.{key}") from None
    if not (np.isfinite(v) and v > 0):
        raise UserInputError(f"expected a positive number, got {v}", path=path, key=f"subject.{key}")
    return v


def read_processed_trial(timeseries_path, cycles_path, /) -> ProcessedTrial:
    """Read and check one processed trial.

    Raises
    ------
    UserInputError
        Files not written by ``cyclecli process`` or of another schema version, missing columns, a subject
        without ``subject_id``, ``mass_kg``, ``height_m`` or ``crank_length_m``, files of different trials, a
        crank-angle grid that is not ``360 i / n`` deg.
    """
    ts, ts_meta = read_table(timeseries_path, kind=KIND_PROCESSED_TIMESERIES, schema_version=PROCESSED_SCHEMA_VERSION)
    cyc, cyc_meta = read_table(cycles_path, kind=KIND_PROCESSED_CYCLES, schema_version=PROCESSED_SCHEMA_VERSION)
    subject = ts_meta.get("subject")
    if not isinstance(subject, dict):
        raise UserInputError("no 'subject' metadata (the [trial] table of the raw trial)", path=timeseries_path,
                             key="subject")
    if "subject_id" not in subject or not str(subject["subject_id"]).strip():
        raise UserInputError("subject metadata lacks subject_id", path=timeseries_path, key="subject.subject_id")
    mass = _subject_value(subject, "mass_kg", timeseries_path)
    height = _subject_value(subject, "height_m", timeseries_path)
    crank = _subject_value(subject, "crank_length_m", timeseries_path)
    trial_id = str(subject.get("trial_id") or Path(timeseries_path).name[: -len(TIMESERIES_SUFFIX)])
    other = cyc_meta.get("subject") or {}
    mine = (trial_id, str(subject["subject_id"]))
    theirs = (str(other.get("trial_id", trial_id)), str(other.get("subject_id", subject["subject_id"])))
    if theirs != mine:
        raise UserInputError(f"cycles file belongs to trial {theirs[0]!r} of subject {theirs[1]!r}, the timeseries "
                             f"{timeseries_path} to trial {mine[0]!r} of subject {mine[1]!r}", path=cycles_path,
                             key="subject")
    for c in _timeseries_columns():
        if c not in ts.columns:
            raise UserInputError("missing column of a processed timeseries", path=timeseries_path, key=c)
        bad = ~np.isfinite(ts[c].to_numpy(float))
        if bad.any():
            raise UserInputError(f"{int(bad.sum())} non-finite value(s), first at time "
                                 f"{float(ts['time_s'].iloc[int(np.argmax(bad))]):.3f} s; inverse dynamics needs "
                                 "gap-free processed data", path=timeseries_path, key=c)
    for c in ("cycle_index", "crank_angle_deg", "accepted"):
        if c not in cyc.columns:
            raise UserInputError("missing column of a processed cycles table", path=cycles_path, key=c)
    grid = np.sort(cyc["crank_angle_deg"].unique().astype(float))
    n = grid.size
    if n < 4 or not np.allclose(grid, 360.0 * np.arange(n) / n, atol=1e-6):
        raise UserInputError(f"crank-angle grid is not 360 i / n deg (n = {n}, from {grid[:1]} to {grid[-1:]})",
                             path=cycles_path, key="crank_angle_deg")
    accepted = {int(k): bool(v) for k, v in cyc.groupby("cycle_index")["accepted"].all().items()}
    return ProcessedTrial(trial_id=trial_id, subject_id=str(subject["subject_id"]), mass_kg=mass, height_m=height,
                          crank_length_m=crank, timeseries=ts, cycles=cyc, grid_deg=grid, accepted=accepted,
                          subject=dict(subject), timeseries_path=Path(timeseries_path), cycles_path=Path(cycles_path))


def read_id_timeseries(path, /) -> tuple[pd.DataFrame, dict]:
    """Read ``<trial_id>.id_timeseries.parquet`` (per-frame results); returns ``(DataFrame, metadata)``."""
    return read_table(path, kind=KIND_ID_TIMESERIES, schema_version=SCHEMA_VERSION)
