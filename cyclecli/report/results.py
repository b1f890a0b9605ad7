"""Read what the report needs: optimisation result folders and the targets folder (docs/design.md sections 3, 5).

The report never recomputes physics: everything here is read from files written by ``cyclecli optimize`` and
``cyclecli inverse-dynamics``. Missing files or columns are :class:`~cyclecli.errors.UserInputError` naming the
file and the column.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import re
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli.conventions import TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.tables import read_table

logger = logging.getLogger(__name__)

TRACKING_COLUMNS = ("quantity", "crank_angle_deg", "simulated", "target_mean", "target_sd")
EMG_COLUMNS = ("group", "onset_deg", "onset_sd_deg", "offset_deg", "offset_sd_deg", "status")
SIMULATION_COLUMNS = ("muscle", "group", "crank_angle_deg", "time_s", "force_N", "power_W")

@dataclasses.dataclass(frozen=True)
class Targets:
    """The targets folder.

    Attributes
    ----------
    folder : Path
    curves : dict
        Quantity -> DataFrame with ``crank_angle_deg``, ``mean``, ``sd`` (sorted by angle), on-disk units.
    emg : pandas.DataFrame or None
        ``emg_targets.parquet`` indexed by group, or None when absent.
    units : dict
        Quantity -> unit string.
    n_subjects : int or None
        Number of subjects behind the mean curves (column ``n_subjects``), when given.
    """

    folder: Path
    curves: dict
    emg: pd.DataFrame | None
    units: dict
    n_subjects: int | None = None


@dataclasses.dataclass(frozen=True)
class CriterionResult:
    """One optimisation result folder.

    Attributes
    ----------
    criterion : str
        From ``result.json`` (``criterion``), else the folder name.
    folder : Path
    tracking : dict
        Quantity -> DataFrame (``crank_angle_deg``, ``simulated``, ``target_mean``, ``target_sd``), sorted.
    excitations : dict
        Group -> dict with ``onset_deg``, ``offset_deg``, ``magnitude``.
    rms_file : dict
        Row of ``rms_errors.csv`` -> value, as written by the optimiser.
    result : dict
        ``result.json``.
    simulation : pandas.DataFrame or None
        ``simulation.parquet`` when present.
    """

    criterion: str
    folder: Path
    tracking: dict
    excitations: dict
    rms_file: dict
    result: dict
    simulation: pd.DataFrame | None


def _require_columns(df, columns, path):
    for c in columns:
        if c not in df.columns:
            raise UserInputError(f"missing column; expected columns {', '.join(columns)}", path=path, key=c)


def read_targets(folder, /) -> Targets:
    """Read ``targets.parquet`` (required) and ``emg_targets.parquet`` (optional) of a targets folder.

    Uses the inverse-dynamics stage's reader :func:`cyclecli.io.targets.read_targets` (which checks the kind,
    schema, grid and units, and floors a zero SD with a warning) and arranges its content for plotting.

    Parameters
    ----------
    folder : path-like
        Output folder of ``cyclecli inverse-dynamics``; a path to ``targets.parquet`` itself is accepted too.
    """
    from cyclecli.io.targets import read_targets as _read

    folder = Path(folder)
    if not folder.exists():
        raise UserInputError("targets folder not found", path=folder)
    t = _read(folder)
    curves = {q: pd.DataFrame({"crank_angle_deg": t.crank_angle_deg, "mean": t.curve(q)[0], "sd": t.curve(q)[1]})
              for q in TRACKED_QUANTITIES}
    emg = None
    if t.emg is not None:
        emg_df = t.emg.to_frame()
        emg_path = t.path.parent / "emg_targets.parquet"
        # optional extra columns (e.g. normalised peak EMG) are not part of EmgTargets: read them directly
        raw, _ = read_table(emg_path, kind="emg_targets")
        extra = [c for c in raw.columns if c not in emg_df.columns]
        if extra:
            emg_df = emg_df.merge(raw[["group", *extra]], on="group", how="left")
        if emg_df["group"].duplicated().any():
            dup = emg_df.loc[emg_df["group"].duplicated(), "group"].iloc[0]
            raise UserInputError(f"group '{dup}' appears more than once", path=emg_path, key="group")
        emg = emg_df.set_index("group")
    return Targets(folder=t.path.parent, curves=curves, emg=emg, units=dict(t.units), n_subjects=t.n_subjects)


def read_excitations(path, /) -> dict:
    """Read ``excitations.toml`` with :func:`cyclecli.io.excitations.read_excitations` (strict, errors name the
    group and key): group -> {onset_deg, offset_deg, magnitude}.
    """
    from cyclecli.io.excitations import read_excitations as _read

    pattern = _read(path)
    return {g: {"onset_deg": float(b.onset_deg), "offset_deg": float(b.offset_deg),
                "magnitude": float(b.magnitude)} for g, b in pattern.groups().items()}


def read_rms_file(path, /) -> dict:
    """Read ``rms_errors.csv`` (``quantity,rms,unit[,rms_pct_of_range,rms_sd_units]``): quantity -> rms, and
    ``"<quantity>:pct_of_range"`` / ``"<quantity>:sd_units"`` -> the normalised forms when the file has them.
    """
    path = Path(path)
    if not path.exists():
        raise UserInputError("file not found", path=path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or "quantity" not in reader.fieldnames or "rms" not in reader.fieldnames:
            raise UserInputError("expected columns quantity,rms,unit", path=path, key="rms")
        out = {}
        extra = [(c, c.removeprefix("rms_")) for c in ("rms_pct_of_range", "rms_sd_units") if c in reader.fieldnames]
        for row in reader:
            try:
                out[row["quantity"]] = float(row["rms"])
                for col, form in extra:  # normalised forms, when written: "<quantity>:<form>"
                    out[f"{row['quantity']}:{form}"] = float(row[col])
            except (TypeError, ValueError):
                raise UserInputError(f"not a number: {row['rms']!r}", path=path, key="rms") from None
    return out


def read_result(folder, /) -> CriterionResult:
    """Read one optimisation result folder (docs/design.md section 5)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError("result folder not found", path=folder)
    res_path = folder / "result.json"
    try:
        result = json.loads(res_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserInputError("file not found", path=res_path) from None
    except json.JSONDecodeError as exc:
        raise UserInputError(f"invalid JSON: {exc}", path=res_path) from None
    criterion = str(result.get("criterion") or folder.name)
    tpath = folder / "tracking.parquet"
    df, _ = read_table(tpath, kind="tracking_result")
    _require_columns(df, TRACKING_COLUMNS, tpath)
    tracking = {}
    for q in TRACKED_QUANTITIES:
        sub = df[df["quantity"] == q]
        if sub.empty:
            raise UserInputError(f"no rows for quantity '{q}'", path=tpath, key="quantity")
        tracking[q] = sub.sort_values("crank_angle_deg")[list(TRACKING_COLUMNS[1:])].reset_index(drop=True)
    excitations = read_excitations(folder / "excitations.toml")
    rms_file = read_rms_file(folder / "rms_errors.csv")
    simulation = None
    spath = folder / "simulation.parquet"
    if spath.exists():
        simulation, _ = read_table(spath)
    return CriterionResult(criterion=criterion, folder=folder, tracking=tracking, excitations=excitations,
                           rms_file=rms_file, result=result, simulation=simulation)


def criterion_sort_key(name: str, /):
    """Order J1..J7 numerically first, then user-defined criteria alphabetically."""
    m = re.fullmatch(r"J(\d+)", name)
    return (0, int(m.group(1)), "") if m else (1, 0, name)


def read_results(folders, /) -> list[CriterionResult]:
    """Read several result folders, sorted by criterion; two folders of the same criterion are an error."""
    results = [read_result(f) for f in folders]
    seen = {}
    for r in results:
        if r.criterion in seen:
            raise UserInputError(f"criterion '{r.criterion}' also in {seen[r.criterion]}: give one folder per "
                                 "criterion", path=r.folder / "result.json", key="criterion")
        seen[r.criterion] = r.folder
    return sorted(results, key=lambda r: criterion_sort_key(r.criterion))


def muscle_table(result: CriterionResult, /) -> pd.DataFrame:
    """The muscle rows of ``simulation.parquet`` (columns :data:`SIMULATION_COLUMNS` at least), validated."""
    path = result.folder / "simulation.parquet"
    if result.simulation is None:
        raise UserInputError("file not found (needed for the muscle-level figures)", path=path)
    df = result.simulation
    _require_columns(df, SIMULATION_COLUMNS, path)
    for c in ("crank_angle_deg", "time_s", "force_N", "power_W"):
        if not np.all(np.isfinite(df[c].to_numpy(dtype=float))):
            raise UserInputError("non-finite values", path=path, key=c)
    return df


