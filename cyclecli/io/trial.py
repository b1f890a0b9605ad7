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
        c3d_path = _existing(base / meta.files.c3d, path, "files.c3d")
        video_time, points, analog_time, channels, rates, events = _read_c3d(c3d_path, meta, path)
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


def _read_c3d(path: Path, meta: TrialMetadata, toml: Path):
    import ezc3d

    _precheck_c3d(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError for unreadable files
        raise UserInputError(f"cannot read the C3D file ({exc})", path=path) from None
    params = c["parameters"]
    try:
        point_rate = float(np.ravel(params["POINT"]["RATE"]["value"])[0])
        analog_rate = float(np.ravel(params["ANALOG"]["RATE"]["value"])[0])
    except (KeyError, IndexError):
        raise UserInputError("missing POINT:RATE or ANALOG:RATE", path=path, key="RATE") from None
    for name, rate, key in (("POINT:RATE", point_rate, "trial.video_rate_hz"),
                            ("ANALOG:RATE", analog_rate, "trial.analog_rate_hz")):
        if not rate > 0:
            raise UserInputError(f"{name} is {rate}; expected a positive rate", path=path, key=name)
        stated = getattr(meta.trial, key.split(".")[1])
        if stated is not None and abs(stated / rate - 1.0) > 1e-6:
            raise UserInputError(f"{stated} Hz disagrees with {name} = {rate} Hz in {path.name}", path=toml,
                                 key=key)
    units = [str(u).strip() for u in np.ravel(params["POINT"].get("UNITS", {}).get("value", []))]
    if units and units[0] and units[0] != meta.units.markers:
        raise UserInputError(f"'{meta.units.markers}' disagrees with POINT:UNITS = '{units[0]}' in {path.name}",
                             path=toml, key="units.markers")
    point_labels = [str(s).strip() for s in params["POINT"]["LABELS"]["value"]]
    analog_labels = [str(s).strip() for s in params["ANALOG"]["LABELS"]["value"]]
    pts = np.asarray(c["data"]["points"], dtype=float)
    ana = np.asarray(c["data"]["analogs"], dtype=float)
    points = {}
    (i_fwd, s_fwd), (i_up, s_up) = meta.c3d.index_and_sign()
    for role in MARKERS:
        label = getattr(meta.markers, role)
        if label not in point_labels:
            raise UserInputError(f"no point labelled '{label}' (markers.{role}); found {', '.join(point_labels)}",
                                 path=path, key=label)
        i = point_labels.index(label)
        # C3D points are 3-D; the [c3d] table says which lab axes are the sagittal x (forward) and y (up) of
        # docs/design.md (default X, Y): the only place the lab frame is turned into ours. ezc3d returns NaN
        # for samples whose residual is negative (invalid in the C3D standard): they become gaps
        points[role] = np.column_stack([s_fwd * pts[i_fwd, i, :], s_up * pts[i_up, i, :]])
    channels = {}
    for role in ANALOG_CHANNELS:
        label = getattr(meta.analog, role)
        if label not in analog_labels:
            raise UserInputError(f"no analog channel labelled '{label}' (analog.{role}); found "
                                 f"{', '.join(analog_labels)}", path=path, key=label)
        channels[role] = ana[0, analog_labels.index(label), :].copy()
    n_frames, n_analog = pts.shape[2], ana.shape[2]
    _check_c3d_complete(path, c, n_frames, n_analog, point_rate, analog_rate)
    video_time = np.arange(n_frames) / point_rate
    analog_time = np.arange(n_analog) / analog_rate
    for role, v in list(points.items()) + list(channels.items()):
        if np.isinf(v).any():
            raise UserInputError("infinite values", path=path, key=role)
    first_frame = int(c["header"]["points"].get("first_frame", 0))
    events = _c3d_events(params, path, offset_s=first_frame / point_rate)
    return video_time, points, analog_time, channels, (point_rate, analog_rate), events


def _c3d_events(params: dict, path: Path, *, offset_s: float) -> tuple:
    """``(context, label, time_s)`` of every event of the C3D ``EVENT`` group (empty when it has none).

    ``EVENT:TIMES`` holds (minutes, seconds) from the start of the capture; ``time_s`` is on the trial's time
    axis, which starts at the first stored frame (``offset_s`` = first frame / point rate). Events are passed
    through to the processed files' metadata; cyclecli itself cuts cycles from the crank angle, not from events.
    """
    group = params.get("EVENT")
    if not group or "TIMES" not in group:
        return ()
    times = np.asarray(group["TIMES"]["value"], dtype=float)
    if times.size == 0:
        return ()
    if times.ndim != 2 or times.shape[0] != 2:
        raise UserInputError(f"EVENT:TIMES has shape {times.shape}; expected (2, n) minutes and seconds", path=path,
                             key="EVENT:TIMES")
    n = times.shape[1]
    labels = [str(v).strip() for v in np.ravel(group.get("LABELS", {}).get("value", []))]
    contexts = [str(v).strip() for v in np.ravel(group.get("CONTEXTS", {}).get("value", []))]
    used = group.get("USED", {}).get("value", [n])
    n = min(n, int(np.ravel(used)[0]) if np.size(used) else n)
    out = []
    for k in range(n):
        t = 60.0 * times[0, k] + times[1, k] - offset_s
        if not np.isfinite(t):
            raise UserInputError(f"event {k + 1} has a non-finite time", path=path, key="EVENT:TIMES")
        out.append((contexts[k] if k < len(contexts) else "", labels[k] if k < len(labels) else "", float(t)))
    return tuple(sorted(out, key=lambda e: e[2]))


C3D_BLOCK_BYTES = 512
"""C3D files are made of 512-byte blocks (C3D.org, "The C3D File Format User Guide", 2008, ch. 2)."""

_C3D_PROCESSOR_ENDIAN = {84: "<", 85: "<", 86: ">"}
"""Processor type (byte 4 of the parameter section header) -> byte order of integers: Intel, DEC, MIPS."""


def _precheck_c3d(path: Path) -> None:
    """Check the structure of a C3D file before ezc3d reads it (a damaged parameter section can make ezc3d
    allocate and loop for minutes, and a truncated data section is read without complaint).

    Checks, after the C3D User Guide (C3D.org 2008, ch. 2-4): the header key (byte 2 = 0x50), a parameter
    section of whole blocks inside the file with a known processor type, every parameter record inside the
    section, POINT:USED and ANALOG:USED agreeing with the header, and a data section that fits the file.
    """
    import struct

    data = path.read_bytes()
    bad = "a truncated or damaged C3D file"
    if len(data) < C3D_BLOCK_BYTES or data[1] != 0x50 or data[0] < 2:
        raise UserInputError(f"no C3D header (first block): {bad}", path=path)
    pstart = (data[0] - 1) * C3D_BLOCK_BYTES
    if pstart + 4 > len(data):
        raise UserInputError(f"the parameter section starts beyond the end of the file: {bad}", path=path)
    n_blocks, proc = data[pstart + 2], data[pstart + 3]
    endian = _C3D_PROCESSOR_ENDIAN.get(proc)
    pend = pstart + n_blocks * C3D_BLOCK_BYTES
    if endian is None or n_blocks == 0 or pend > len(data):
        raise UserInputError(f"parameter section header (processor type {proc}, {n_blocks} blocks): {bad}",
                             path=path)
    groups, ints = {}, {}
    i = pstart + 4
    while i + 2 <= pend:
        n_chars, gid = struct.unpack("bb", data[i:i + 2])
        if n_chars == 0:
            break
        name_end = i + 2 + abs(n_chars)
        if name_end + 2 > pend:
            raise UserInputError(f"parameter record at byte {i} runs past the parameter section: {bad}", path=path)
        name = data[i + 2:name_end].decode("ascii", "replace").strip().upper()
        offset = struct.unpack(endian + "h", data[name_end:name_end + 2])[0]
        body = name_end + 2
        if gid < 0:
            groups[-gid] = name
        else:
            if body + 2 > pend:
                raise UserInputError(f"parameter {name!r} runs past the parameter section: {bad}", path=path)
            dtype, n_dims = struct.unpack("bb", data[body:body + 2])
            if dtype not in (-1, 1, 2, 4) or n_dims < 0 or body + 2 + n_dims > pend:
                raise UserInputError(f"parameter {name!r}: data type {dtype}, {n_dims} dimensions: {bad}", path=path)
            dims = data[body + 2:body + 2 + n_dims]
            size = abs(dtype) * int(np.prod(list(dims), dtype=np.int64)) if n_dims else abs(dtype)
            value = body + 2 + n_dims
            if value + size > pend:
                raise UserInputError(f"parameter {name!r} ({size} bytes) runs past the parameter section: {bad}",
                                     path=path)
            if dtype == 2 and size == 2:
                ints[(gid, name)] = struct.unpack(endian + "h", data[value:value + 2])[0]
        if offset == 0:
            break
        nxt = name_end + offset
        if offset < 0 or nxt <= i or nxt > pend:
            raise UserInputError(f"parameter record at byte {i} points outside the parameter section: {bad}",
                                 path=path)
        i = nxt
    ids = {v: k for k, v in groups.items()}
    n_points, analog_per_frame, first, last = struct.unpack(endian + "HHHH", data[2:10])
    used = {g: ints.get((ids.get(g), "USED")) for g in ("POINT", "ANALOG")}
    if used["POINT"] is not None and used["POINT"] != n_points:
        raise UserInputError(f"POINT:USED = {used['POINT']} but the header has {n_points} points: {bad}", path=path)
    ratio = struct.unpack(endian + "H", data[18:20])[0]
    if used["ANALOG"] is not None and ratio and used["ANALOG"] * ratio != analog_per_frame:
        raise UserInputError(f"ANALOG:USED = {used['ANALOG']} x {ratio} samples per frame, but the header has "
                             f"{analog_per_frame} analog samples per frame: {bad}", path=path)
    data_block = struct.unpack(endian + "H", data[16:18])[0]
    if data_block < 2 or (data_block - 1) * C3D_BLOCK_BYTES < pend:
        raise UserInputError(f"the data section (block {data_block}) overlaps the header or parameters: {bad}",
                             path=path)
    if last != 0xFFFF:
        if last < first:
            raise UserInputError(f"frames {first}-{last} in the header: {bad}", path=path)
        # 4-byte floats when the scale factor (header words 7-8) is negative; its sign bit is the top bit of
        # byte 10 + 3 (Intel, IEEE little-endian), of byte 10 + 1 (DEC: VAX F-float) or of byte 10 (MIPS)
        sign_byte = {84: 13, 85: 11, 86: 10}[proc]
        value_bytes = 4 if data[sign_byte] & 0x80 else 2
        end = (data_block - 1) * C3D_BLOCK_BYTES + (last - first + 1) * (4 * n_points + analog_per_frame) * \
            value_bytes
        if end > len(data):
            raise UserInputError(f"{len(data)} bytes, but the header's {last - first + 1} frames need {end}: "
                                 f"{bad}", path=path)


def _check_c3d_complete(path: Path, c, n_frames: int, n_analog: int, point_rate: float,
                        analog_rate: float) -> None:
    """The C3D holds exactly the frames its header announces (ezc3d reads a truncated file without complaint,
    shrinking the frame range it reports).

    The data section starts at block ``header word 9`` and holds, per frame, 4 values per point and the analog
    samples of the frame, as 4-byte floats when POINT:SCALE < 0 and 2-byte integers otherwise (C3D User Guide,
    ch. 3-4). Missing bytes mean a truncated file; more than a block of padding beyond the end means a header
    that announces fewer frames than the file holds.
    """
    import struct

    h = c["header"]
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(C3D_BLOCK_BYTES)
        param_block = head[0] if head else 0
        fh.seek(max(param_block - 1, 0) * C3D_BLOCK_BYTES + 3)
        proc = fh.read(1)
    endian = _C3D_PROCESSOR_ENDIAN.get(proc[0] if proc else -1)
    if endian is None or len(head) < 20:
        raise UserInputError("not a C3D file: no processor type in the parameter section", path=path)
    # the header as written: ezc3d shrinks its own copy of the frame range to what it could read
    first, last = struct.unpack(endian + "HH", head[6:10])
    data_start_block = struct.unpack(endian + "h", head[16:18])[0]
    expect_frames = last - first + 1
    # more than 65535 frames do not fit the header word (POINT:FRAMES holds them): only the size check below
    if last != 0xFFFF and n_frames != expect_frames:
        raise UserInputError(f"the header announces frames {first}-{last} ({expect_frames}), the file holds "
                             f"{n_frames}: a truncated or damaged file", path=path)
    ratio = analog_rate / point_rate
    if n_analog != round(n_frames * ratio):
        raise UserInputError(f"{n_analog} analog samples for {n_frames} frames at {ratio:g} samples per frame: a "
                             "truncated or damaged file", path=path)
    try:
        scale = float(np.ravel(c["parameters"]["POINT"]["SCALE"]["value"])[0])
    except (KeyError, IndexError):
        raise UserInputError("missing POINT:SCALE", path=path, key="POINT:SCALE") from None
    value_bytes = 4 if scale < 0 else 2
    n_points = int(h["points"]["size"])
    n_channels = int(h["analogs"]["size"])
    per_frame = 4 * n_points + (n_channels * int(round(ratio)) if n_channels else 0)
    end = (data_start_block - 1) * C3D_BLOCK_BYTES + n_frames * per_frame * value_bytes
    if data_start_block < 2 or size < end:
        raise UserInputError(f"{size} bytes, but the header's {n_frames} frames of {n_points} points and "
                             f"{n_channels} analog channels need {end}: a truncated or damaged file", path=path)
    padded = -(-end // C3D_BLOCK_BYTES) * C3D_BLOCK_BYTES + C3D_BLOCK_BYTES
    if size > padded:
        raise UserInputError(f"{size - end} bytes after the {n_frames} frames the header announces: a damaged "
                             "header (frame count) or a damaged file", path=path)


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
