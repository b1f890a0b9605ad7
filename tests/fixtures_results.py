"""Small but realistic targets and optimisation result folders in the on-disk formats of docs/design.md (3, 5).

Curves are smooth Fourier series shaped like seated pedaling at 90 rpm / 225 W (right leg; conventions of
cyclecli.conventions): Fy pushes down in the downstroke with a peak near 100 deg, crank torque peaks near 100 deg,
the pedal is toe-up in the downstroke. Simulated curves are the targets plus a criterion-specific smooth error,
so the RMS errors are known by construction.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli.conventions import (
    EMG_GROUP_OF,
    EXCITATION_GROUPS,
    MUSCLE_GROUPS,
    MUSCLE_NAMES,
    QUANTITY_UNITS,
    TRACKED_QUANTITIES,
)
from cyclecli.io.tables import write_table
from cyclecli.optimize.criteria import RMS_ROWS

GRID_DEG = np.arange(100) * 3.6

# (mean, [(amplitude, harmonic, phase_deg)...]) per quantity, on-disk units.
_SHAPES = {
    "pedal_force_x": (5.0, [(35.0, 1, 10.0), (10.0, 2, 40.0)]),
    "pedal_force_y": (-160.0, [(190.0, 1, 190.0), (40.0, 2, 200.0)]),
    "pedal_angle": (-6.0, [(18.0, 1, 20.0), (4.0, 2, 0.0)]),
    "crank_torque": (11.9, [(22.0, 1, 0.0), (6.0, 2, 270.0)]),
    "ankle_moment": (15.0, [(15.0, 1, -10.0)]),
    "knee_moment": (-2.0, [(25.0, 1, 80.0)]),
    "hip_moment": (20.0, [(25.0, 1, -30.0)]),
}
_SD = {"pedal_force_x": 15.0, "pedal_force_y": 30.0, "pedal_angle": 5.0, "crank_torque": 4.0,
       "ankle_moment": 5.0, "knee_moment": 7.0, "hip_moment": 8.0}

EMG_TIMING = {  # group: onset, onset_sd, offset, offset_sd, status
    "GMAX": (340.0, 15.0, 130.0, 15.0, "ESTIMATE"),
    "VAS": (300.0, 15.0, 110.0, 15.0, "ESTIMATE"),
    "RF": (240.0, 30.0, 100.0, 20.0, "ESTIMATE"),
    "HAMS": (10.0, 20.0, 240.0, 20.0, "ESTIMATE"),
    "GAS": (20.0, 20.0, 260.0, 20.0, "ESTIMATE"),
    "SOL": (350.0, float("nan"), 132.0, float("nan"), "QUOTED"),
    "TA": (270.0, 25.0, 80.0, 25.0, "ESTIMATE"),
}

MUSCLES = tuple(zip(MUSCLE_NAMES, MUSCLE_GROUPS, strict=True))


def curve(quantity: str, angle_deg=GRID_DEG) -> np.ndarray:
    """Target mean curve of ``quantity`` on ``angle_deg``."""
    mean, terms = _SHAPES[quantity]
    th = np.deg2rad(angle_deg)
    return mean + sum(a * np.sin(k * th + np.deg2rad(p)) for a, k, p in terms)


def write_targets(folder, *, with_emg=True, n_subjects=6) -> Path:
    """Write ``targets.parquet`` (+ ``emg_targets.parquet``) into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for q in TRACKED_QUANTITIES:
        m = curve(q)
        sd = _SD[q] * (1.0 + 0.3 * np.cos(np.deg2rad(GRID_DEG)))
        rows.append(pd.DataFrame({"quantity": q, "crank_angle_deg": GRID_DEG, "mean": m, "sd": sd,
                                  "n_subjects": n_subjects, "units": QUANTITY_UNITS[q]}))
    write_table(pd.concat(rows, ignore_index=True), folder / "targets.parquet", kind="targets", schema_version=1,
                sd_floor={q: 1e-3 for q in TRACKED_QUANTITIES}, subjects=[f"S{i:02d}" for i in range(n_subjects)])
    if with_emg:
        emg = pd.DataFrame([{"group": g, "onset_deg": v[0], "onset_sd_deg": v[1], "offset_deg": v[2],
                             "offset_sd_deg": v[3], "status": v[4], "source": "test fixture"}
                            for g, v in EMG_TIMING.items()])
        write_table(emg, folder / "emg_targets.parquet", kind="emg_targets", schema_version=1)
    return folder


def default_excitations(shift_deg=0.0, scale=1.0) -> dict:
    """A plausible excitation pattern (group -> onset, offset, magnitude), shifted and scaled."""
    base = {"PSOAS": (200.0, 330.0, 0.3), "GMAX": (345.0, 125.0, 0.4), "VAS": (305.0, 115.0, 0.5),
            "HAMS": (20.0, 230.0, 0.35), "SOL": (355.0, 140.0, 0.45), "BFsh": (150.0, 280.0, 0.2),
            "GAS": (25.0, 250.0, 0.3), "RF": (245.0, 95.0, 0.3), "TA": (275.0, 75.0, 0.25)}
    return {g: ((on + shift_deg) % 360.0, (off + shift_deg) % 360.0, min(1.0, mag * scale))
            for g, (on, off, mag) in base.items()}


def write_result(folder, criterion, *, error_scale=1.0, excitations=None, rms_override=None,
                 with_simulation=True, seed=0, energetics=None) -> Path:
    """Write one optimisation result folder (docs/design.md section 5).

    The simulated curves are target + ``error_scale`` x a smooth, criterion-specific error. ``rms_override``
    (row -> value) writes deliberately wrong numbers into ``rms_errors.csv``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    th = np.deg2rad(GRID_DEG)
    rows = []
    for q in TRACKED_QUANTITIES:
        m = curve(q)
        err = error_scale * _SD[q] * (0.4 * np.sin(th + rng.uniform(0, 2 * np.pi))
                                      + 0.2 * np.cos(3 * th + rng.uniform(0, 2 * np.pi)))
        rows.append(pd.DataFrame({"quantity": q, "crank_angle_deg": GRID_DEG, "simulated": m + err,
                                  "target_mean": m, "target_sd": np.full_like(m, _SD[q])}))
    tracking = pd.concat(rows, ignore_index=True)
    write_table(tracking, folder / "tracking.parquet", kind="tracking_result", schema_version=1,
                units={"simulated": "see quantity", "target_mean": "see quantity"})
    ex = excitations or default_excitations(shift_deg=5.0 * error_scale)
    lines = []
    for g in EXCITATION_GROUPS:
        on, off, mag = ex[g]
        lines += [f"[excitations.{g}]", f"onset_deg = {on!r}", f"offset_deg = {off!r}", f"magnitude = {mag!r}", ""]
    (folder / "excitations.toml").write_text("\n".join(lines), encoding="utf-8")
    # rms_errors.csv as the optimiser writes it (independent computation here)
    rms = {}
    for q in TRACKED_QUANTITIES:
        d = tracking[tracking["quantity"] == q]
        rms[q] = float(np.sqrt(np.mean((d["simulated"] - d["target_mean"]) ** 2)))
    diffs = []
    for g, eg in EMG_GROUP_OF.items():
        on, off, _ = ex[g]
        diffs += [(on - EMG_TIMING[eg][0] + 180.0) % 360.0 - 180.0, (off - EMG_TIMING[eg][2] + 180.0) % 360.0 - 180.0]
    rms["emg_timing"] = float(np.sqrt(np.mean(np.square(diffs))))
    order = list(RMS_ROWS)
    rms["total"] = sum(rms[k] for k in order)
    rms.update(rms_override or {})
    units = {**QUANTITY_UNITS, "emg_timing": "deg", "total": ""}
    csv = "quantity,rms,unit\n" + "".join(f"{k},{rms[k]:.6f},{units[k]}\n" for k in [*order, "total"])
    (folder / "rms_errors.csv").write_text(csv, encoding="utf-8")
    (folder / "result.json").write_text(json.dumps({
        "criterion": criterion, "J": 100.0 * error_scale, "status": "converged", "n_eval": 1234,
        "wall_time_s": 1.0, "seed": seed, "configuration": {}, "versions": {"cyclecli": "test"},
        **({} if energetics is None else {"energetics": energetics})}), encoding="utf-8")
    if with_simulation:
        write_simulation(folder / "simulation.parquet")
    return folder


def write_simulation(path, *, cadence_rpm=90.0, amplitude_W=None) -> Path:
    """``simulation.parquet`` muscle rows: force = F0 (1 + sin), power = A_m sin(theta + phase_m) (W).

    With a constant cadence the negative work of ``A sin`` over a revolution is exactly ``-A T / pi``,
    ``T = 60 / cadence``.
    """
    period = 60.0 / cadence_rpm
    th = np.deg2rad(GRID_DEG)
    t = GRID_DEG / 360.0 * period
    rows = []
    for i, (m, g) in enumerate(MUSCLES):
        amp = (amplitude_W or {}).get(m, 20.0 + 10.0 * i)
        rows.append(pd.DataFrame({"muscle": m, "group": g, "crank_angle_deg": GRID_DEG, "time_s": t,
                                  "force_N": 300.0 * (1.0 + np.sin(th + 0.3 * i)),
                                  "power_W": amp * np.sin(th + 0.5 * i), "activation": 0.5 + 0.0 * th}))
    write_table(pd.concat(rows, ignore_index=True), path, kind="simulation_result", schema_version=1)
    return Path(path)


def study(tmp_path, criteria=("J6", "J7"), **kw):
    """A targets folder and one result folder per criterion; returns (targets_dir, [result_dirs])."""
    targets = write_targets(tmp_path / "targets")
    dirs = [write_result(tmp_path / "results" / c, c, error_scale=1.0 + 0.5 * i, seed=i, **kw)
            for i, c in enumerate(criteria)]
    return targets, dirs
