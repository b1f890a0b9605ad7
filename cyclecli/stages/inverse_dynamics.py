"""The ``inverse-dynamics`` stage: processed trials -> joint moments, subject means and the tracking targets.

:func:`run_inverse_dynamics` chains the readers of :mod:`cyclecli.io.targets`, the core computations of
:mod:`cyclecli.inverse` and the writers (docs/design.md section 3, docs/inverse-dynamics.md). Values on disk use
the on-disk units (degrees for angles, with ``_deg`` in the column name); everything handed to the core is SI.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli import __version__
from cyclecli.claim import claims_out_dir
from cyclecli.conventions import QUANTITY_UNITS, TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import file_sha256
from cyclecli.io.tables import write_table
from cyclecli.io.targets import (
    EMG_TARGETS_FILE,
    ID_FRAMES_SUFFIX,
    ID_SUFFIX,
    KIND_ID_TIMESERIES,
    POINT_COLUMNS,
    SCHEMA_VERSION,
    SUBJECT_MEANS_FILE,
    TARGETS_FILE,
    ProcessedTrial,
    default_emg_timing_path,
    read_emg_timing,
    read_processed_trial,
    resolve_processed_inputs,
    write_emg_targets,
    write_id_cycles,
    write_subject_means,
    write_targets,
)

logger = logging.getLogger(__name__)

_DEG = float(np.rad2deg(1.0))


@dataclasses.dataclass(frozen=True)
class InverseDynamicsConfig:
    """Settings of the stage (the options of ``cyclecli inverse-dynamics``, keys of a pipeline's
    ``[inverse_dynamics]`` table).

    Attributes
    ----------
    emg_timing : str, optional
        EMG onset/offset timing CSV; default the package's Neptune et al. (1997) table.
    sd_floor : tuple of str
        ``QUANTITY=VALUE`` entries: minimum target SD of a tracked quantity in its table unit (N, deg, N m),
        overriding :func:`cyclecli.inverse.ensemble.default_sd_floor`.
    """

    emg_timing: str | None = dataclasses.field(default=None, metadata={"path": True})
    sd_floor: tuple[str, ...] = ()

    def __post_init__(self):
        try:
            parse_sd_floor(self.sd_floor)
        except UserInputError as exc:
            raise UserInputError(exc.detail, key="sd_floor") from None

def _points(ts: pd.DataFrame) -> dict:
    out = {}
    for name, prefix in POINT_COLUMNS.items():
        out[name] = {
            "pos": ts[[f"{prefix}_x_m", f"{prefix}_y_m"]].to_numpy(float),
            "vel": ts[[f"{prefix}_vx_m_s", f"{prefix}_vy_m_s"]].to_numpy(float),
            "acc": ts[[f"{prefix}_ax_m_s2", f"{prefix}_ay_m_s2"]].to_numpy(float),
        }
    return out


TRACKED_SOURCE = {
    "pedal_force_x": "pedal_force_x_N",
    "pedal_force_y": "pedal_force_y_N",
    "pedal_angle": "pedal_angle_rad",
    "crank_torque": "crank_torque_Nm",
    "ankle_moment": "ankle_moment_Nm",
    "knee_moment": "knee_moment_Nm",
    "hip_moment": "hip_moment_Nm",
}
"""Tracked quantity -> per-frame column (SI) it comes from."""

EXTRA_SUBJECT_QUANTITIES = {
    "hip_flexion": ("hip_flexion_rad", "deg"),
    "knee_flexion": ("knee_flexion_rad", "deg"),
    "ankle_dorsiflexion": ("ankle_dorsiflexion_rad", "deg"),
    "hip_power": ("hip_power_W", "W"),
    "knee_power": ("knee_power_W", "W"),
    "ankle_power": ("ankle_power_W", "W"),
}
"""Further per-subject mean curves in ``subject_means.parquet``: name -> (per-frame column, on-disk unit)."""


def _to_disk(column: str, values):
    """SI per-frame column -> (on-disk name, values): angles in rad become degrees at this edge."""
    if column.endswith("_rad"):
        return column[: -len("_rad")] + "_deg", np.rad2deg(values)
    return column, values


@dataclasses.dataclass(frozen=True)
class InverseDynamicsResult:
    """What :func:`run_inverse_dynamics` computed and wrote.

    Attributes
    ----------
    outputs : tuple of Path
    crank_angle_deg : ndarray, shape (n_grid,)
    target_mean, target_sd : dict
        Quantity -> (n_grid,) in on-disk units.
    n_subjects : int
    cycles : dict
        subject_id -> (accepted cycles, all whole cycles).
    segment_lengths_m : dict
        subject_id -> {"thigh", "shank", "foot"} lengths, m.
    n_floored : dict
        Quantity -> number of grid samples raised to the SD floor.
    sd_floor : dict
        Quantity -> floor used (on-disk units).
    """

    outputs: tuple
    crank_angle_deg: np.ndarray
    target_mean: dict
    target_sd: dict
    n_subjects: int
    cycles: dict
    segment_lengths_m: dict
    n_floored: dict
    sd_floor: dict


def parse_sd_floor(items, /) -> dict[str, float]:
    """``QUANTITY=VALUE`` strings (values in on-disk units: N, deg, N m) -> dict; bad entries raise."""
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip()
        if not sep or name not in TRACKED_QUANTITIES:
            raise UserInputError(f"expected QUANTITY=VALUE with QUANTITY one of {', '.join(TRACKED_QUANTITIES)}, "
                                 f"got {item!r}", key="--sd-floor")
        try:
            v = float(value)
        except ValueError:
            raise UserInputError(f"{value!r} is not a number ({QUANTITY_UNITS[name]})", key="--sd-floor") from None
        if not (np.isfinite(v) and v > 0):
            raise UserInputError(f"SD floor of {name} must be > 0 {QUANTITY_UNITS[name]}, got {v}", key="--sd-floor")
        out[name] = v
    return out


@claims_out_dir
def run_inverse_dynamics(inputs, /, *, out_dir, config: InverseDynamicsConfig | None = None,
                         gravity_m_s2: float | None = None, on_trial=None) -> InverseDynamicsResult:
    """The ``inverse-dynamics`` stage: processed trials -> per-cycle results, subject means, targets.

    Parameters
    ----------
    inputs : sequence of path-like
        Processed-trial folders or files (see :func:`cyclecli.io.targets.resolve_processed_inputs`).
    out_dir : path-like
        Output folder.
    config : InverseDynamicsConfig, optional
        Default: ``InverseDynamicsConfig()``.
    gravity_m_s2 : float, optional
        Default :data:`cyclecli.conventions.GRAVITY_M_S2`.
    on_trial : callable, optional
        Called with the trial id after each trial (progress reporting).

    Returns
    -------
    InverseDynamicsResult

    Notes
    -----
    Everything is computed and checked before the first file is written, so a user error leaves no output.
    Per trial: the points hip joint centre, lateral epicondyle, lateral malleolus and pedal spindle with
    their processed velocities and accelerations; segment lengths per subject are the mean marker distances
    over the frames inside whole cycles of all the subject's trials; Dempster/Winter segment parameters
    scaled by body mass; Newton-Euler per frame; then every per-frame result is put on the crank-angle grid
    with :func:`cyclecli.processing.cycles.cut_cycles` (the same cutting as ``process``) and only the
    cycles that ``process`` accepted enter the subject mean.
    """
    from cyclecli.conventions import GRAVITY_M_S2
    from cyclecli.inverse.anthropometry import dempster_leg
    from cyclecli.inverse.dynamics import frame_quantities
    from cyclecli.inverse.ensemble import ensemble, group_targets, mean_segment_lengths
    from cyclecli.processing.cycles import cut_cycles

    config = InverseDynamicsConfig() if config is None else config
    emg_timing = config.emg_timing
    sd_floor = parse_sd_floor(config.sd_floor)
    g = GRAVITY_M_S2 if gravity_m_s2 is None else float(gravity_m_s2)
    out_dir = Path(out_dir)
    pairs = resolve_processed_inputs(inputs)
    trials = [read_processed_trial(ts, cyc) for ts, cyc in pairs]
    emg = read_emg_timing(emg_timing)
    emg_path = Path(emg_timing) if emg_timing is not None else default_emg_timing_path()

    # one grid for everyone
    ref = trials[0]
    for t in trials[1:]:
        if t.grid_deg.shape != ref.grid_deg.shape:
            raise UserInputError(f"mixed crank-angle grids: {t.grid_deg.size} samples per cycle here, "
                                 f"{ref.grid_deg.size} in {ref.cycles_path}; process all trials with the same grid",
                                 path=t.cycles_path, key="crank_angle_deg")
    grid = ref.grid_deg
    n_points = grid.size
    ids = [t.trial_id for t in trials]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise UserInputError(f"trial id {dup[0]!r} given more than once",
                             path=trials[ids.index(dup[0])].timeseries_path)

    by_subject: dict[str, list[ProcessedTrial]] = {}
    for t in trials:
        by_subject.setdefault(t.subject_id, []).append(t)
    for sid, ts_list in by_subject.items():
        for t in ts_list[1:]:
            for key in ("mass_kg", "crank_length_m"):
                if not np.isclose(getattr(t, key), getattr(ts_list[0], key)):
                    raise UserInputError(f"subject {sid}: {key} = {getattr(t, key)} here but "
                                         f"{getattr(ts_list[0], key)} in {ts_list[0].timeseries_path}",
                                         path=t.timeseries_path, key=f"subject.{key}")

    lengths, id_tables, subject_curves, cycles_count, fits, rides = {}, {}, {}, {}, {}, {}
    for sid, ts_list in by_subject.items():
        pos = {k: np.concatenate([_points(t.timeseries[t.timeseries["cycle_index"] >= 0])[k]["pos"] for t in ts_list])
               for k in POINT_COLUMNS}
        fits[sid] = _subject_bike_fit(ts_list)
        try:
            lengths[sid] = mean_segment_lengths(pos)
        except ValueError as exc:
            raise UserInputError(f"subject {sid}: {exc}", path=ts_list[0].timeseries_path) from None
        segs = dempster_leg(body_mass_kg=ts_list[0].mass_kg, thigh_length_m=lengths[sid]["thigh"],
                            shank_length_m=lengths[sid]["shank"], foot_length_m=lengths[sid]["foot"])
        logger.info("subject %s: thigh %.3f m, shank %.3f m, foot %.3f m, mass %.1f kg", sid,
                    lengths[sid]["thigh"], lengths[sid]["shank"], lengths[sid]["foot"], ts_list[0].mass_kg)
        accepted_curves: dict[str, list[np.ndarray]] = {}
        n_all = 0
        for t in ts_list:
            ts = t.timeseries
            frames = frame_quantities(points=_points(ts), pedal_force_xy_N=ts[["pedal_force_x_N",
                                                                               "pedal_force_y_N"]].to_numpy(float),
                                      pedal_angle_rad=ts["pedal_angle_rad"].to_numpy(float),
                                      crank_angle_rad=ts["crank_angle_rad"].to_numpy(float),
                                      crank_length_m=t.crank_length_m, segments=segs, gravity_m_s2=g)
            try:
                table = cut_cycles(ts["time_s"].to_numpy(float), ts["crank_angle_rad"].to_numpy(float), frames,
                                   n_points=n_points)
            except ValueError as exc:
                raise UserInputError(f"cannot cut crank cycles: {exc}", path=t.timeseries_path,
                                     key="crank_angle_rad") from None
            acc = _accepted_flags(t, table)
            rides.setdefault(sid, []).append((t, table.cadence_rpm[acc], _cycle_power(t, table.n_cycles)[acc]))
            n_all += table.n_cycles
            per_frame = {"time_s": ts["time_s"].to_numpy(float),
                         "crank_angle_rad": ts["crank_angle_rad"].to_numpy(float),
                         "cycle_index": table.frame_cycle_index}
            per_frame.update(frames)
            id_tables[t.trial_id] = (t, _id_frame(t, table, acc),
                                     pd.DataFrame(dict(_to_disk(k, v) for k, v in per_frame.items())))
            for col, v in table.columns.items():
                accepted_curves.setdefault(col, []).append(v[acc])
            if on_trial is not None:
                on_trial(t.trial_id)
        n_acc = int(sum(a.shape[0] for a in accepted_curves["hip_moment_Nm"]))
        cycles_count[sid] = (n_acc, n_all)
        if n_acc < 2:
            raise UserInputError(f"subject {sid} has {n_acc} accepted cycle(s); at least two are needed for a mean "
                                 "and SD (record longer or relax the acceptance limits of 'process')",
                                 path=ts_list[0].cycles_path, key="accepted")
        subject_curves[sid] = {col: ensemble(np.concatenate(v)) for col, v in accepted_curves.items()}

    subjects = sorted(by_subject)
    means = {q: np.stack([subject_curves[s][TRACKED_SOURCE[q]].mean for s in subjects]) for q in TRACKED_QUANTITIES}
    sds = {q: np.stack([subject_curves[s][TRACKED_SOURCE[q]].sd for s in subjects]) for q in TRACKED_QUANTITIES}
    floor_si = {q: (np.deg2rad(v) if QUANTITY_UNITS[q] == "deg" else v) for q, v in (sd_floor or {}).items()}
    log_units = {q: (QUANTITY_UNITS[q], _DEG if QUANTITY_UNITS[q] == "deg" else 1.0) for q in TRACKED_QUANTITIES}
    gt = group_targets(means, subject_sds=sds, sd_floor=floor_si, log_units=log_units)

    def disk(q, arr):
        return np.rad2deg(arr) if QUANTITY_UNITS[q] == "deg" else np.asarray(arr)

    t_mean = {q: disk(q, gt.mean[q]) for q in TRACKED_QUANTITIES}
    t_sd = {q: disk(q, gt.sd[q]) for q in TRACKED_QUANTITIES}
    floors_disk = {q: float(disk(q, gt.sd_floor[q])) for q in TRACKED_QUANTITIES}

    provenance = {"inputs": {str(p): file_sha256(p) for pair in pairs for p in pair},
                  "emg_timing": {str(emg_path): file_sha256(emg_path)}, "cyclecli_version": __version__}
    parameters = {"gravity_m_s2": g, "anthropometry": "dempster_winter", "inertia_model": "dempster",
                  "sd_floor": floors_disk, "sd_source": gt.sd_source, "n_grid": int(n_points)}
    subject_rows = _subject_means_frame(subjects, subject_curves, grid)

    # --- everything is computed: write
    written = []
    for trial_id, (t, df, frames_df) in id_tables.items():
        meta = dict(provenance={str(t.timeseries_path): file_sha256(t.timeseries_path),
                                str(t.cycles_path): file_sha256(t.cycles_path), "cyclecli_version": __version__},
                    parameters=parameters, subject=t.subject, segment_lengths_m=lengths[t.subject_id])
        written.append(write_id_cycles(df, out_dir / f"{trial_id}{ID_SUFFIX}", **meta))
        write_table(frames_df, out_dir / f"{trial_id}{ID_FRAMES_SUFFIX}", kind=KIND_ID_TIMESERIES,
                    schema_version=SCHEMA_VERSION, **meta)
        written.append(out_dir / f"{trial_id}{ID_FRAMES_SUFFIX}")
    written.append(write_subject_means(subject_rows, out_dir / SUBJECT_MEANS_FILE, provenance=provenance,
                                       parameters=parameters, subjects=subjects,
                                       segment_lengths_m=lengths))
    written.append(write_targets(grid, t_mean, t_sd, n_subjects=gt.n_subjects, path=out_dir / TARGETS_FILE,
                                 sd_floor=floors_disk, subjects=subjects, provenance=provenance,
                                 parameters=parameters, n_floored=gt.n_floored,
                                 cycles={s: {"accepted": a, "total": n} for s, (a, n) in cycles_count.items()},
                                 bike_fit=_group_bike_fit(fits), conditions=measured_conditions(rides)))
    written.append(write_emg_targets(emg, out_dir / EMG_TARGETS_FILE, provenance={
        str(emg_path): file_sha256(emg_path), "cyclecli_version": __version__}))
    return InverseDynamicsResult(outputs=tuple(written), crank_angle_deg=grid, target_mean=t_mean, target_sd=t_sd,
                                 n_subjects=gt.n_subjects, cycles=cycles_count, segment_lengths_m=lengths,
                                 n_floored=gt.n_floored, sd_floor=floors_disk)


BIKE_FIT_METHOD = ("hip joint centre minus crank centre, mean over the frames inside whole crank cycles of all the "
                   "subject's trials; crank centre = crank-spindle marker, or (without one) pedal spindle - r (sin "
                   "theta, cos theta) from the crank angle; crank length from the subject metadata")
"""How the bike fit in the targets' metadata is obtained (recorded beside it)."""


def _subject_bike_fit(ts_list) -> dict:
    """One subject's mean hip joint centre relative to the crank centre (m) and crank length."""
    from cyclecli.conventions import pedal_spindle_position

    rel, centre_from = [], set()
    for t in ts_list:
        ts = t.timeseries[t.timeseries["cycle_index"] >= 0]
        hip = ts[["hip_joint_centre_x_m", "hip_joint_centre_y_m"]].to_numpy(float)
        if {"crank_spindle_x_m", "crank_spindle_y_m"} <= set(ts.columns):
            centre = ts[["crank_spindle_x_m", "crank_spindle_y_m"]].to_numpy(float)
            centre_from.add("crank_spindle marker")
        else:
            centre = ts[["pedal_spindle_x_m", "pedal_spindle_y_m"]].to_numpy(float) - pedal_spindle_position(
                ts["crank_angle_rad"].to_numpy(float), crank_length_m=t.crank_length_m)
            centre_from.add("pedal spindle and crank angle")
        rel.append(hip - centre)
    rel = np.concatenate(rel)
    return {"hip_x_m": float(np.mean(rel[:, 0])), "hip_y_m": float(np.mean(rel[:, 1])),
            "crank_length_m": float(ts_list[0].crank_length_m), "crank_centre_from": ", ".join(sorted(centre_from))}


def _group_bike_fit(fits: dict) -> dict:
    """The subjects' mean fit (what the model rides by default) and each subject's."""
    keys = ("hip_x_m", "hip_y_m", "crank_length_m")
    mean = {k: float(np.mean([f[k] for f in fits.values()])) for k in keys}
    sd = {f"{k[:-2]}_sd_m": float(np.std([f[k] for f in fits.values()], ddof=1)) if len(fits) > 1 else 0.0
          for k in keys}
    return {**mean, **sd, "subjects": {s: fits[s] for s in sorted(fits)}, "method": BIKE_FIT_METHOD}


CONDITIONS_METHOD = ("protocol = target_cadence_rpm / target_power_W of the trials' [trial] tables when every trial "
                     "states them and they agree; measured = mean over subjects of each subject's mean over its "
                     "accepted cycles (cadence of the cycle; crank power of both legs = 2 x the instrumented pedal's "
                     "mean crank power of the cycle, legs assumed equal as in the model); the default "
                     "cadence_rpm / power_W is the protocol's when there is one, else the measured mean")
"""How the conditions in the targets' metadata are obtained (recorded beside them; docs/data-formats.md)."""


def _cycle_power(t: ProcessedTrial, n_cycles: int) -> np.ndarray:
    """Mean crank power of the instrumented pedal per cycle (``mean_power_W`` of the processed cycles table, NaN
    where the table has none).
    """
    if "mean_power_W" not in t.cycles.columns:
        return np.full(n_cycles, np.nan)
    cyc = t.cycles.drop_duplicates("cycle_index").set_index("cycle_index")
    return cyc["mean_power_W"].reindex(range(n_cycles)).to_numpy(float)


def _protocol_value(trials, key: str):
    """The trials' common ``[trial]`` value of ``key`` (None when a trial lacks it or they disagree)."""
    vals = [t.subject.get(key) for t in trials]
    if not vals or any(not isinstance(v, (int, float)) or isinstance(v, bool) for v in vals):
        return None
    if not np.allclose(vals, vals[0], rtol=1e-9, atol=0.0):
        logger.warning("the trials state different %s (%s): the measured mean is the default", key,
                       ", ".join(f"{v:g}" for v in sorted(set(vals))))
        return None
    return float(vals[0])


def measured_conditions(rides: dict, /) -> dict:
    """The ``conditions`` metadata of the targets: the protocol's and the measured cadence and brake power, and
    the default a run takes (:mod:`cyclecli.model.conditions`).

    Parameters
    ----------
    rides : dict
        Subject -> list of ``(trial, accepted cycle cadences (rpm), accepted cycle one-pedal powers (W))``.
    """
    trials = [t for v in rides.values() for t, _, _ in v]
    per_subject = {}
    for sid in sorted(rides):
        cad = np.concatenate([c for _, c, _ in rides[sid]])
        pw = np.concatenate([p for _, _, p in rides[sid]])
        per_subject[sid] = {"cadence_rpm": float(np.mean(cad)),
                            "one_leg_power_W": float(np.mean(pw)) if np.all(np.isfinite(pw)) else None}
    cads = [v["cadence_rpm"] for v in per_subject.values()]
    pws = [v["one_leg_power_W"] for v in per_subject.values()]
    have_power = all(p is not None for p in pws)
    measured = {"cadence_rpm": float(np.mean(cads)),
                "cadence_sd_rpm": float(np.std(cads, ddof=1)) if len(cads) > 1 else 0.0,
                "power_W": 2.0 * float(np.mean(pws)) if have_power else None,
                "power_sd_W": (2.0 * float(np.std(pws, ddof=1)) if len(pws) > 1 else 0.0) if have_power else None,
                "one_leg_power_W": float(np.mean(pws)) if have_power else None, "subjects": per_subject}
    protocol = {"cadence_rpm": _protocol_value(trials, "target_cadence_rpm"),
                "power_W": _protocol_value(trials, "target_power_W")}
    out = {"protocol": protocol, "measured": measured, "method": CONDITIONS_METHOD}
    for key, label in (("cadence_rpm", "cadence"), ("power_W", "power")):
        if protocol[key] is not None:
            out[key], out[f"{label}_source"] = protocol[key], "protocol (the trials' target_" + key + ")"
        else:
            out[key], out[f"{label}_source"] = measured[key], "measured mean of the subjects"
        m, p = measured[key], protocol[key]
        if m is not None and p is not None and abs(m - p) > (2.0 if label == "cadence" else 0.1 * p):
            logger.warning("the subjects' measured mean %s %.1f differs from the protocol's %.1f; the protocol's is "
                           "the default (set [conditions] %s to ride the measured one)", label, m, p, key)
    return out


def _accepted_flags(t: ProcessedTrial, table) -> np.ndarray:
    """Accepted flag of each cycle of ``table`` from the processed cycles table.

    Checks first that both cuts found the same cycles (same count, frames assigned alike).
    """
    n = table.n_cycles
    if set(t.accepted) != set(range(n)):
        raise UserInputError(f"the crank angle has {n} whole cycles but the cycles table lists cycle_index "
                             f"{sorted(t.accepted)[:5]}...; the files do not belong together or were edited",
                             path=t.cycles_path, key="cycle_index")
    frame_idx = t.timeseries["cycle_index"].to_numpy(int)
    agree = np.mean(frame_idx == table.frame_cycle_index)
    if agree < 0.99:
        raise UserInputError(f"cycle_index of only {agree:.0%} of the frames matches the crank-angle cycles",
                             path=t.timeseries_path, key="cycle_index")
    return np.array([t.accepted[i] for i in range(n)], dtype=bool)


def _id_frame(t: ProcessedTrial, table, accepted) -> pd.DataFrame:
    """Long per-(cycle, sample) table of one trial for ``<trial_id>.id.parquet``."""
    n_c, n_p = table.n_cycles, table.n_points
    cyc = t.cycles.drop_duplicates("cycle_index").set_index("cycle_index")
    cols = {
        "subject_id": np.full(n_c * n_p, t.subject_id),
        "trial_id": np.full(n_c * n_p, t.trial_id),
        "cycle_index": np.repeat(np.arange(n_c), n_p),
        "crank_angle_deg": np.tile(table.crank_angle_deg, n_c),
        "accepted": np.repeat(accepted, n_p),
        "cadence_rpm": np.repeat(table.cadence_rpm, n_p),
        "cycle_start_time_s": np.repeat(table.start_time_s, n_p),
    }
    if "mean_power_W" in cyc.columns:
        cols["mean_power_W"] = np.repeat(cyc["mean_power_W"].reindex(range(n_c)).to_numpy(float), n_p)
    for name, v in table.columns.items():
        disk_name, vals = _to_disk(name, v)
        cols[disk_name] = np.asarray(vals).reshape(-1)
    return pd.DataFrame(cols)


def _subject_means_frame(subjects, curves, grid) -> pd.DataFrame:
    rows = []
    spec = {q: (TRACKED_SOURCE[q], QUANTITY_UNITS[q]) for q in TRACKED_QUANTITIES} | EXTRA_SUBJECT_QUANTITIES
    for s in subjects:
        for q, (col, unit) in spec.items():
            e = curves[s][col]
            m, sd = (np.rad2deg(e.mean), np.rad2deg(e.sd)) if unit == "deg" else (e.mean, e.sd)
            rows.append(pd.DataFrame({"subject_id": s, "quantity": q, "crank_angle_deg": grid, "mean": m, "sd": sd,
                                      "n_cycles": int(e.n), "units": unit}))
    return pd.concat(rows, ignore_index=True)


