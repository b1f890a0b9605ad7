"""Raw trial readers: metadata TOML + CSV, Parquet or C3D files -> :class:`cyclecli.processing.trial.RawTrial`.

The format is docs/design.md section 1 (details and the validation rules in docs/data-formats.md). This module
is the unit boundary: marker coordinates become metres, angles radians, forces newtons. Everything the user
can get wrong is checked here and reported as a :class:`cyclecli.errors.UserInputError` naming the file and the
column or key: missing files, tables, keys or columns; unknown keys; non-numeric or infinite values;
non-monotonic, duplicate or irregular time stamps; sample rates that disagree with the time stamps; values
implausible for the stated unit.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from pathlib import Path
from typing import Literal

import numpy as np

from cyclecli.config import from_mapping, load_toml, with_line
from cyclecli.conventions import MARKERS
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import file_sha256
from cyclecli.processing.trial import ANALOG_CHANNELS, ChannelSource, RawTrial, TrialChecks, TrialInfo

log = logging.getLogger(__name__)

TIME_COLUMN = "time_s"
_SAFE_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


@dataclasses.dataclass(frozen=True)
class FilesSpec:
    """``[files]``: ``video`` + ``analog`` (CSV or Parquet, by extension) or ``c3d``; relative to the TOML."""

    video: str | None = None
    analog: str | None = None
    c3d: str | None = None


@dataclasses.dataclass(frozen=True)
class MarkerMap:
    """``[markers]``: marker role -> column prefix (CSV/Parquet: ``<prefix>_x``, ``<prefix>_y``) or C3D point label."""

    asis: str = "asis"
    greater_trochanter: str = "greater_trochanter"
    lateral_epicondyle: str = "lateral_epicondyle"
    lateral_malleolus: str = "lateral_malleolus"
    pedal_spindle: str = "pedal_spindle"
    crank_spindle: str = "crank_spindle"


@dataclasses.dataclass(frozen=True)
class AnalogMap:
    """``[analog]``: analog role -> column name (CSV/Parquet) or C3D analog label."""

    crank_angle: str = "crank_angle"
    pedal_angle: str = "pedal_angle"
    pedal_force_normal: str = "pedal_force_normal"
    pedal_force_tangential: str = "pedal_force_tangential"


@dataclasses.dataclass(frozen=True)
class UnitsSpec:
    """``[units]``: the units of the raw channels (all three keys are required)."""

    markers: Literal["m", "mm"]
    angles: Literal["deg", "rad"]
    forces: Literal["N"]


C3D_AXES = ("x", "y", "z")
_C3D_AXIS = re.compile(r"[+-][xyz]")


@dataclasses.dataclass(frozen=True)
class C3DAxes:
    """``[c3d]``: which axis of the C3D points is the sagittal x (forward) and which is y (up), with its sign.

    Each value is a sign and an axis, ``"+x"``, ``"-y"``, ``"+z"``...: ``forward = "-y"`` means the riding
    direction is the lab's negative Y. The default (``"+x"``, ``"+y"``) is the convention of docs/design.md;
    most labs record Z up (``up = "+z"``). The third axis (lateral) is dropped.
    """

    forward: str = "+x"
    up: str = "+y"

    def index_and_sign(self) -> tuple[tuple[int, float], tuple[int, float]]:
        """``((axis index, sign) of forward, (axis index, sign) of up)``, axis index 0/1/2 for X/Y/Z."""
        return tuple((C3D_AXES.index(v[1]), -1.0 if v[0] == "-" else 1.0) for v in (self.forward, self.up))


@dataclasses.dataclass(frozen=True)
class TrialMetadata:
    """The whole metadata TOML of a raw trial."""

    trial: TrialInfo
    files: FilesSpec
    units: UnitsSpec
    markers: MarkerMap = MarkerMap()
    analog: AnalogMap = AnalogMap()
    c3d: C3DAxes = C3DAxes()


MARKER_SCALE_TO_M = {"m": 1.0, "mm": 1e-3}
ANGLE_SCALE_TO_RAD = {"rad": 1.0, "deg": np.pi / 180.0}


def read_metadata(path, /) -> TrialMetadata:
    """Read and strictly validate a raw trial's metadata TOML (unknown tables or keys are errors).

    Errors name the file, the key and, where the key is in the file, its line.
    """
    path = Path(path)
    raw = load_toml(path)
    try:
        return _validate_metadata(raw, path)
    except UserInputError as exc:
        raise with_line(exc) from None


def _validate_metadata(raw: dict, path: Path) -> TrialMetadata:
    for table in ("trial", "files", "units"):
        if table not in raw:
            raise UserInputError(f"missing table [{table}]", path=path, key=table)
    meta = from_mapping(TrialMetadata, raw, source=path)
    f = meta.files
    if f.c3d is not None:
        if f.video is not None or f.analog is not None:
            raise UserInputError("give either files.c3d or files.video + files.analog, not both", path=path,
                                 key="files.c3d")
        axes = meta.c3d
        for key in ("forward", "up"):
            v = getattr(axes, key)
            if not _C3D_AXIS.fullmatch(v):
                raise UserInputError(f"expected a sign and a C3D axis such as \"+x\", \"-y\" or \"+z\", found {v!r}",
                                     path=path, key=f"c3d.{key}")
        if axes.forward[1] == axes.up[1]:
            raise UserInputError(f"forward ({axes.forward}) and up ({axes.up}) must be different axes", path=path,
                                 key="c3d.up")
    else:
        if "c3d" in raw:
            raise UserInputError("the [c3d] table (axis mapping) applies to C3D trials only (files.c3d)",
                                 path=path, key="c3d")
        for key in ("video", "analog"):
            if getattr(f, key) is None:
                raise UserInputError("missing key (or give files.c3d)", path=path, key=f"files.{key}")
        for key in ("video_rate_hz", "analog_rate_hz"):
            if getattr(meta.trial, key) is None:
                raise UserInputError("missing key (required for CSV and Parquet trials)", path=path,
                                     key=f"trial.{key}")
    if not _SAFE_ID.fullmatch(meta.trial.trial_id):
        raise UserInputError(f"{meta.trial.trial_id!r} is used in output file names: use letters, digits, '_', '-' "
                             "and '.' only", path=path, key="trial.trial_id")
    for key in ("height_m", "mass_kg", "crank_length_m", "video_rate_hz", "analog_rate_hz"):
        v = getattr(meta.trial, key)
        if v is not None and not (np.isfinite(v) and v > 0):
            raise UserInputError(f"must be a positive number, got {v}", path=path, key=f"trial.{key}")
    if not 0.05 <= meta.trial.crank_length_m <= 0.35:
        raise UserInputError(f"{meta.trial.crank_length_m} m is not a plausible crank length (0.05-0.35 m); "
                             "crank lengths are given in metres", path=path, key="trial.crank_length_m")
    if not 0.5 <= meta.trial.height_m <= 2.5:
        raise UserInputError(f"{meta.trial.height_m} m is not a plausible height (0.5-2.5 m)", path=path,
                             key="trial.height_m")
    return meta


def read_trial(path, /, *, checks: TrialChecks | None = None) -> RawTrial:
    """Read a raw trial from its metadata TOML and data files.

    Parameters
    ----------
    path : path-like
        The trial's metadata TOML (docs/design.md section 1).
    checks : TrialChecks, optional
        Thresholds of the plausibility checks (default ``TrialChecks()``).

    Returns
    -------
    RawTrial
        Channels in SI units; NaN where samples are missing (filled or rejected by ``process_trial``).

    Raises
    ------
    UserInputError
        See the module docstring.
    """
    path = Path(path)
    checks = TrialChecks() if checks is None else checks
    meta = read_metadata(path)
    base = path.parent
    sources = {"metadata": ChannelSource(str(path), "")}
    if meta.files.c3d is not None:
        from cyclecli.io.c3d import read_c3d

        c3d_path = _existing(base / meta.files.c3d, path, "files.c3d")
        video_time, points, analog_time, channels, rates, events = read_c3d(c3d_path, meta, path)
        video_rate, analog_rate = rates
        files = [path, c3d_path]
        sources["video"] = sources["analog"] = ChannelSource(str(c3d_path), "")
        for role in MARKERS:
            sources[role] = ChannelSource(str(c3d_path), getattr(meta.markers, role))
        for role in ANALOG_CHANNELS:
            sources[role] = ChannelSource(str(c3d_path), getattr(meta.analog, role))
    else:
        events = ()
        video_path = _existing(base / meta.files.video, path, "files.video")
        analog_path = _existing(base / meta.files.analog, path, "files.analog")
        cols = {}
        for role in MARKERS:
            prefix = getattr(meta.markers, role)
            cols[role] = (f"{prefix}_x", f"{prefix}_y")
        named_by = {c: f"markers.{role} in {path.name}" for role, pair in cols.items() for c in pair}
        named_by.update({getattr(meta.analog, r): f"analog.{r} in {path.name}" for r in ANALOG_CHANNELS})
        video = _read_columns(video_path, [TIME_COLUMN] + [c for pair in cols.values() for c in pair],
                              named_by=named_by)
        analog_cols = [getattr(meta.analog, r) for r in ANALOG_CHANNELS]
        analog = _read_columns(analog_path, [TIME_COLUMN] + analog_cols, named_by=named_by)
        video_time, analog_time = video[TIME_COLUMN], analog[TIME_COLUMN]
        points = {role: np.column_stack([video[cx], video[cy]]) for role, (cx, cy) in cols.items()}
        channels = {role: analog[getattr(meta.analog, role)] for role in ANALOG_CHANNELS}
        video_rate, analog_rate = meta.trial.video_rate_hz, meta.trial.analog_rate_hz
        files = [path, video_path, analog_path]
        sources["video"] = ChannelSource(str(video_path), TIME_COLUMN)
        sources["analog"] = ChannelSource(str(analog_path), TIME_COLUMN)
        for role, (cx, cy) in cols.items():
            sources[role] = ChannelSource(str(video_path), f"{cx}/{cy}")
        for role in ANALOG_CHANNELS:
            sources[role] = ChannelSource(str(analog_path), getattr(meta.analog, role))
        _check_time(video_time, video_rate, checks, sources["video"], path, "trial.video_rate_hz")
        _check_time(analog_time, analog_rate, checks, sources["analog"], path, "trial.analog_rate_hz")

    _check_units(points, channels, meta, checks, sources, path)
    m_scale = MARKER_SCALE_TO_M[meta.units.markers]
    a_scale = ANGLE_SCALE_TO_RAD[meta.units.angles]
    markers = {role: points[role] * m_scale for role in MARKERS}
    analog_si = {"crank_angle": channels["crank_angle"] * a_scale, "pedal_angle": channels["pedal_angle"] * a_scale,
                 "pedal_force_normal": channels["pedal_force_normal"],
                 "pedal_force_tangential": channels["pedal_force_tangential"]}
    _check_crank_length(markers, meta, checks, sources, path)
    return RawTrial(info=meta.trial, video_time_s=np.asarray(video_time, dtype=float), markers=markers,
                    analog_time_s=np.asarray(analog_time, dtype=float), analog=analog_si,
                    video_rate_hz=float(video_rate), analog_rate_hz=float(analog_rate), sources=sources,
                    input_sha256={str(f): file_sha256(f) for f in files}, events=events)


@dataclasses.dataclass(frozen=True)
class SkippedFile:
    """A file of an input folder that was not read as a trial, and why."""

    path: str
    reason: str


@dataclasses.dataclass(frozen=True)
class TrialDiscovery:
    """What :func:`scan_trials` found in the inputs of ``cyclecli process``.

    Attributes
    ----------
    trials : tuple of Path
        Trial metadata files to read, in order, free of duplicates.
    ignored : tuple of SkippedFile
        Entries of input folders that are not trial metadata: valid TOML without a ``[trial]`` table (pipelines,
        excitation files), other files (data files are listed here too and then read through their trial's
        ``[files]`` table), subfolders (not searched).
    invalid : tuple of SkippedFile
        Trial metadata that could not be parsed or validated, skipped because ``skip_invalid`` was set (without
        it they are errors). The reason names the line where known.
    """

    trials: tuple[Path, ...]
    ignored: tuple[SkippedFile, ...] = ()
    invalid: tuple[SkippedFile, ...] = ()

    def with_invalid(self, path, reason: str, /) -> TrialDiscovery:
        """A copy with ``path`` moved from :attr:`trials` to :attr:`invalid`."""
        p = Path(path)
        return dataclasses.replace(self, trials=tuple(t for t in self.trials if t != p),
                                   invalid=(*self.invalid, SkippedFile(str(p), reason)))

    def to_dict(self, read: dict | None = None) -> dict:
        """JSON-ready record for the output metadata (``read``: file -> SHA-256 of every file actually read)."""
        read = dict(sorted((read or {}).items()))
        was_read = {Path(p).resolve() for p in read}
        return {"trials": [str(t) for t in self.trials], "read": read,
                "ignored": [dataclasses.asdict(f) for f in self.ignored if Path(f.path).resolve() not in was_read],
                "invalid_skipped": [dataclasses.asdict(f) for f in self.invalid]}


def discover_trials(paths, /) -> list[Path]:
    """Trial metadata files from a list of TOML files and/or folders (strict :func:`scan_trials`)."""
    return list(scan_trials(paths).trials)


def scan_trials(paths, /, *, skip_invalid: bool = False) -> TrialDiscovery:
    """Trial metadata files from a list of TOML files and/or folders, with what was left out and why.

    A folder contributes every ``*.toml`` directly in it that has a ``[trial]`` table; other valid TOML files
    (pipelines, excitation files) are ignored, and so are non-TOML files and subfolders (all recorded in
    :attr:`TrialDiscovery.ignored`). A ``*.toml`` that is not valid TOML, or whose ``[trial]`` metadata fail
    :func:`read_metadata`, is a :class:`UserInputError` naming the file and line; with ``skip_invalid`` it is
    logged as a warning and recorded in :attr:`TrialDiscovery.invalid` instead. A file named explicitly must
    be a valid trial (``skip_invalid`` applies to it too). The result is sorted per folder and free of duplicates.
    """
    paths = [Path(p) for p in paths]
    out: list[Path] = []
    ignored: list[SkippedFile] = []
    invalid: list[SkippedFile] = []

    def reject(f: Path, exc: UserInputError):
        if not skip_invalid:
            raise exc
        log.warning("skipping invalid trial metadata (--skip-invalid): %s", exc)
        invalid.append(SkippedFile(str(f), exc.detail if exc.key is None else f"[{exc.key}] {exc.detail}"))

    for p in paths:
        if p.is_dir():
            found = []
            for f in sorted(p.iterdir()):
                if f.is_dir():
                    ignored.append(SkippedFile(str(f), "subfolder (folders are not searched recursively)"))
                    continue
                if f.suffix.lower() != ".toml":
                    ignored.append(SkippedFile(str(f), "not a .toml file (data files are read through their "
                                                       "trial's [files] table)"))
                    continue
                try:
                    doc = load_toml(f)
                except UserInputError as exc:
                    reject(f, exc)
                    continue
                if "trial" not in doc:
                    ignored.append(SkippedFile(str(f), "no [trial] table: not trial metadata"))
                    continue
                try:
                    read_metadata(f)
                except UserInputError as exc:
                    reject(f, exc)
                    continue
                found.append(f)
            if not found and not invalid:
                tomls = [Path(f.path).name for f in ignored if f.path.lower().endswith(".toml")
                         and Path(f.path).parent == p]
                seen_toml = f"; its TOML files have no [trial] table: {', '.join(tomls)}" if tomls else ""
                raise UserInputError(f"no trial metadata (*.toml with a [trial] table) in this folder{seen_toml}",
                                     path=p)
            out.extend(found)
        elif p.is_file():
            if p.suffix.lower() != ".toml":
                raise UserInputError("expected a trial metadata .toml file or a folder", path=p)
            try:
                read_metadata(p)
            except UserInputError as exc:
                reject(p, exc)
                continue
            out.append(p)
        else:
            raise UserInputError("file not found", path=p)
    seen, unique = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            unique.append(p)
    if not unique:
        raise UserInputError(f"no valid trial metadata: all {len(invalid)} candidate(s) are invalid, the first: "
                             f"{invalid[0].path}: {invalid[0].reason}" if invalid else "no trial metadata",
                             path=paths[0] if len(paths) == 1 else None)
    return TrialDiscovery(trials=tuple(unique), ignored=tuple(ignored), invalid=tuple(invalid))


# --- readers ---------------------------------------------------------------------------------------------------

def _existing(p: Path, toml: Path, key: str) -> Path:
    if not p.is_file():
        raise UserInputError(f"file not found: {p}", path=toml, key=key)
    return p


def _read_columns(path: Path, columns: list[str], *, named_by: dict | None = None) -> dict:
    """Numeric columns of a CSV or Parquet file as float arrays; errors name the file and column.

    ``named_by``: column -> where the metadata named it (``"analog.crank_angle in T.toml"``), for the message
    of a missing column. A CSV row with fewer or more fields than the header (a truncated or damaged file) is
    an error, never padded with missing values.
    """
    import pandas as pd

    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            _check_csv_shape(path)
            df = pd.read_csv(path)
        elif suffix in (".parquet", ".pq"):
            df = _read_parquet_frame(path)
        else:
            raise UserInputError(f"unknown file type '{suffix}': expected .csv or .parquet", path=path)
    except UserInputError:
        raise
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError, ValueError) as exc:
        raise UserInputError(f"cannot read the file ({exc})", path=path) from None
    df.columns = [str(c).strip() for c in df.columns]
    out = {}
    for c in columns:
        if c not in df.columns:
            origin = f" (named by {named_by[c]})" if named_by and c in named_by else ""
            raise UserInputError(f"missing column{origin}; found {', '.join(map(str, df.columns)) or 'none'}",
                                 path=path, key=c)
        s = df[c]
        vals = pd.to_numeric(s, errors="coerce").to_numpy(dtype=float)
        bad = np.isnan(vals) & s.notna().to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserInputError(f"non-numeric value {s.iloc[i]!r} in data row {i + 1}", path=path, key=c)
        if np.isinf(vals).any():
            i = int(np.flatnonzero(np.isinf(vals))[0])
            raise UserInputError(f"infinite value in data row {i + 1}", path=path, key=c)
        out[c] = vals
    if len(df) == 0:
        raise UserInputError("the file has no data rows", path=path)
    return out


def _read_parquet_frame(path: Path):
    """A Parquet file as a DataFrame; a damaged file (pyarrow or pandas failing on its bytes or its pandas
    metadata, which raise ArrowException, OSError, ValueError, KeyError, TypeError...) is a UserInputError.
    """
    import pandas as pd
    import pyarrow as pa

    try:
        return pd.read_parquet(path)
    except FileNotFoundError:
        raise
    except (pa.ArrowException, OSError, ValueError, KeyError, TypeError, IndexError, UnicodeDecodeError) as exc:
        raise UserInputError(f"not a readable Parquet file ({type(exc).__name__}: {exc})", path=path) from None


def _check_csv_shape(path: Path) -> None:
    """Every non-blank line of a CSV has as many fields as the header (else pandas pads with NaN or shifts the
    columns into an index: a truncated last line would become a silent gap).
    """
    import csv

    try:
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                raise UserInputError("the file is empty", path=path)
            for row in reader:
                if row and len(row) != len(header):
                    raise UserInputError(f"line {reader.line_num} has {len(row)} field(s), the header has "
                                         f"{len(header)}: a truncated or damaged file", path=path)
    except UnicodeDecodeError as exc:
        raise UserInputError(f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})",
                             path=path) from None
    except csv.Error as exc:
        raise UserInputError(f"cannot read the file ({exc})", path=path) from None


# --- checks ----------------------------------------------------------------------------------------------------

def _check_time(t, rate_hz, checks: TrialChecks, src: ChannelSource, toml: Path, rate_key: str) -> None:
    """Strictly increasing, regular time stamps whose rate agrees with the stated one."""
    if np.isnan(t).any():
        i = int(np.flatnonzero(np.isnan(t))[0])
        raise UserInputError(f"missing time stamp in data row {i + 1}", path=src.path, key=TIME_COLUMN)
    if t.size < 2:
        raise UserInputError(f"{t.size} sample(s); a trial needs many", path=src.path, key=TIME_COLUMN)
    dt = np.diff(t)
    if (dt == 0).any():
        i = int(np.flatnonzero(dt == 0)[0])
        raise UserInputError(f"duplicate time stamp {t[i]:.6g} s in data rows {i + 1} and {i + 2}",
                             path=src.path, key=TIME_COLUMN)
    if (dt < 0).any():
        i = int(np.flatnonzero(dt < 0)[0])
        raise UserInputError(f"time stamps go backwards from {t[i]:.6g} s (data row {i + 1}) to {t[i + 1]:.6g} s "
                             f"(row {i + 2}); they must increase strictly", path=src.path, key=TIME_COLUMN)
    # regularity relative to the file's own typical interval first, so that a wrong stated rate is reported as
    # such and dropped frames as irregular sampling
    typical = float(np.median(dt))
    ratio = dt / typical
    bad = (ratio > checks.max_interval_ratio) | (ratio < 1.0 / checks.max_interval_ratio)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise UserInputError(f"irregular sampling: interval of {dt[i]:.4g} s after t = {t[i]:.6g} s (data row "
                             f"{i + 1}), typical {typical:.4g} s (dropped or repeated frames?)", path=src.path,
                             key=TIME_COLUMN)
    measured = (t.size - 1) / (t[-1] - t[0])
    if abs(measured / rate_hz - 1.0) > checks.rate_tolerance:
        raise UserInputError(f"{rate_hz:g} Hz disagrees with the time stamps of {Path(src.path).name} "
                             f"({measured:.4g} Hz, tolerance {100 * checks.rate_tolerance:g} %)", path=toml,
                             key=rate_key)


def _check_units(points, channels, meta: TrialMetadata, checks: TrialChecks, sources, toml: Path) -> None:
    """Values implausible for the stated units (thresholds in :class:`TrialChecks`)."""
    m_scale = MARKER_SCALE_TO_M[meta.units.markers]
    for role, xy in points.items():
        with np.errstate(invalid="ignore"):
            peak = np.nanmax(np.abs(xy)) if np.isfinite(xy).any() else np.nan
        if not np.isfinite(peak):
            raise UserInputError("no valid samples", path=sources[role].path, key=sources[role].label)
        if peak * m_scale > checks.max_marker_coordinate_m:
            hint = " (millimetres declared as metres?)" if meta.units.markers == "m" else ""
            raise UserInputError(
                f"|coordinate| up to {peak:.4g} {meta.units.markers}, more than "
                f"{checks.max_marker_coordinate_m:g} m from the origin: implausible for units.markers = "
                f"'{meta.units.markers}'{hint}", path=sources[role].path, key=sources[role].label)
    crank = channels["crank_angle"]
    pedal = channels["pedal_angle"]
    for role, v in (("crank_angle", crank), ("pedal_angle", pedal)):
        if not np.isfinite(v).any():
            raise UserInputError("no valid samples", path=sources[role].path, key=sources[role].label)
    if meta.units.angles == "rad" and np.nanmax(np.abs(pedal)) > 2.0 * np.pi * 1.01:
        raise UserInputError(f"pedal angle up to {np.nanmax(np.abs(pedal)):.4g}, more than a full turn in "
                             "radians: looks like degrees, but units.angles = 'rad'",
                             path=sources["pedal_angle"].path, key=sources["pedal_angle"].label)
    if meta.units.angles == "deg" and np.nanmax(crank) - np.nanmin(crank) <= 2.0 * np.pi * 1.01:
        raise UserInputError(f"the crank angle spans only {np.nanmax(crank) - np.nanmin(crank):.4g} deg: looks "
                             "like radians, but units.angles = 'deg'", path=sources["crank_angle"].path,
                             key=sources["crank_angle"].label)
    peak_all = 0.0
    for role in ("pedal_force_normal", "pedal_force_tangential"):
        v = channels[role]
        if not np.isfinite(v).any():
            raise UserInputError("no valid samples", path=sources[role].path, key=sources[role].label)
        peak = float(np.nanmax(np.abs(v)))
        peak_all = max(peak_all, peak)
        if peak > checks.max_force_N:
            raise UserInputError(f"|force| up to {peak:.4g} N, more than {checks.max_force_N:g} N: implausible for "
                                 "pedaling in newtons (wrong unit or raw amplifier output?)",
                                 path=sources[role].path, key=sources[role].label)
    if peak_all < checks.min_peak_force_N:
        src = sources["pedal_force_normal"]
        raise UserInputError(f"peak |pedal force| is only {peak_all:.4g} N (< {checks.min_peak_force_N:g} N): "
                             "looks like kilonewtons or a dead channel, but units.forces = 'N'", path=src.path,
                             key=src.label)


def _check_crank_length(markers, meta: TrialMetadata, checks: TrialChecks, sources, toml: Path) -> None:
    """The pedal-spindle to crank-spindle marker distance must match ``crank_length_m``."""
    d = np.linalg.norm(markers["pedal_spindle"] - markers["crank_spindle"], axis=1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return
    med = float(np.median(d))
    r = meta.trial.crank_length_m
    if abs(med / r - 1.0) > checks.crank_length_tolerance:
        src = sources["pedal_spindle"]
        raise UserInputError(
            f"the pedal spindle is {med:.4g} m from the crank spindle (median), but trial.crank_length_m = {r:g} m "
            f"(ratio {med / r:.3g}; tolerance {100 * checks.crank_length_tolerance:g} %): wrong units.markers, "
            "wrong marker columns, or wrong crank length", path=src.path, key=src.label)
