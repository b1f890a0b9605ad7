"""Files written by ``cyclecli simulate`` (docs/design.md section 4).

Output folder::

    state_history.parquet     kind simulation_history, schema 1: one row per integrator step: time_s,
                              crank_angle_rad, pedal_angle_left_rad, pedal_angle_right_rad, their rates (_rad_s),
                              fiber_length_<muscle>_<r|l>_m and activation_<muscle>_<r|l> (the 66 states),
                              pedal forces of both legs, right-leg joint angles, crank load torque
    last_revolution.parquet   kind simulation_last_revolution, schema 1: the last revolution on the crank-angle
                              grid: crank_angle_deg, time_s, cadence_rpm, the seven tracked quantities
                              (pedal_force_x_N, pedal_force_y_N, pedal_angle_deg, crank_torque_Nm,
                              ankle_moment_Nm, knee_moment_Nm, hip_moment_Nm; right leg), joint angles, and per
                              muscle force_<m>_N, fiber_length_<m>_m, fiber_velocity_<m>_m_s, activation_<m>,
                              excitation_<m>, power_<m>_W (musculotendon), fiber_power_<m>_W (fibre)
    muscle_work.csv           muscle,positive_work_J,negative_work_J: fibre work over the last revolution
                              (cyclecli.model.work, the package's one rule)
    revolutions.csv           revolution,cadence_rpm,mean_power_W
    energetics.json           power and steady state of the last revolution
                              (:func:`cyclecli.model.energetics.revolution_energetics`): mean cadence, crank power,
                              summed musculotendon and fibre power, brake power, passive and gravity power, delta
                              KE, steady_state flag, balance residual; plus the bike fit used

Metadata of both tables: the excitations, the model file and its sha256, the status, the last revolution's
energetics.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli import __version__
from cyclecli.io.atomic import file_sha256, write_text_atomic
from cyclecli.io.tables import write_table

HISTORY_KIND = "simulation_history"
LAST_REVOLUTION_KIND = "simulation_last_revolution"
SCHEMA_VERSION = 1

_PER_MUSCLE = (("muscle_force_N", "force_{}_N"), ("fiber_length_m", "fiber_length_{}_m"),
               ("fiber_velocity_m_s", "fiber_velocity_{}_m_s"), ("activation", "activation_{}"),
               ("excitation", "excitation_{}"), ("muscle_power_W", "power_{}_W"),
               ("fiber_power_W", "fiber_power_{}_W"))


def history_frame(result, /) -> pd.DataFrame:
    """State history table (one row per step) of a :class:`~cyclecli.model.simulate.SimulationResult`."""
    names = result.last_revolution.get("muscle_names") or _muscle_names()
    h = result.history
    cols = {"time_s": result.time_s, "crank_angle_rad": h["theta"], "pedal_angle_left_rad": h["phi_L"],
            "pedal_angle_right_rad": h["phi_R"], "crank_angular_velocity_rad_s": h["theta_d"],
            "pedal_angular_velocity_left_rad_s": h["phi_L_d"], "pedal_angular_velocity_right_rad_s": h["phi_R_d"]}
    for i, n in enumerate(names):
        cols[f"fiber_length_{n}_m"] = h["fiber_length_m"][:, i]
    for i, n in enumerate(names):
        cols[f"activation_{n}"] = h["activation"][:, i]
    cols.update({"pedal_force_x_right_N": h["fx_R"], "pedal_force_y_right_N": h["fy_R"],
                 "pedal_force_x_left_N": h["fx_L"], "pedal_force_y_left_N": h["fy_L"],
                 "hip_flexion_right_rad": h["hip_R"], "knee_flexion_right_rad": h["knee_R"],
                 "ankle_dorsiflexion_right_rad": h["ankle_R"], "crank_load_torque_Nm": h["load_torque"]})
    return pd.DataFrame(cols)


def last_revolution_frame(result, /) -> pd.DataFrame:
    """Last-revolution table on the crank-angle grid (see the module docstring)."""
    last = result.last_revolution
    names = last.get("muscle_names") or _muscle_names()
    cols = {}
    for k in ("crank_angle_deg", "time_s", "cadence_rpm", "pedal_force_x_N", "pedal_force_y_N", "pedal_angle_deg",
              "crank_torque_Nm", "ankle_moment_Nm", "knee_moment_Nm", "hip_moment_Nm", "hip_flexion_deg",
              "knee_flexion_deg", "ankle_dorsiflexion_deg", "pedal_force_x_left_N", "pedal_force_y_left_N"):
        cols[k] = np.asarray(last[k], dtype=float)
    for key, fmt in _PER_MUSCLE:
        for i, n in enumerate(names):
            cols[fmt.format(n)] = last[key][:, i]
    return pd.DataFrame(cols)


def _muscle_names():
    from cyclecli.conventions import MUSCLE_NAMES

    return tuple(f"{n}_r" for n in MUSCLE_NAMES) + tuple(f"{n}_l" for n in MUSCLE_NAMES)


def write_simulation(result, out_dir, /, *, pattern, model_path, excitations_path=None, energetics=None,
                     bike_fit=None) -> list[Path]:
    """Write the outputs of one simulation into ``out_dir`` (created if needed); returns the paths written.

    Parameters
    ----------
    result : SimulationResult
    out_dir : path-like
    pattern : ExcitationPattern
        Recorded in the metadata.
    model_path : path-like
        The model file used (its sha256 is recorded).
    excitations_path : path-like, optional
        The excitation file (its sha256 is recorded).
    energetics : RevolutionEnergetics, optional
        The last revolution's energetics, written to ``energetics.json`` and into the tables' metadata.
    bike_fit : dict, optional
        Hip position and crank length used (recorded beside the energetics).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prov = {"cyclecli_version": __version__, str(model_path): file_sha256(model_path)}
    if excitations_path is not None:
        prov[str(excitations_path)] = file_sha256(excitations_path)
    meta = {"provenance": prov, "status": result.status,
            "excitations": {"onset_deg": list(pattern.onset_deg), "offset_deg": list(pattern.offset_deg),
                            "magnitude": list(pattern.magnitude)},
            "cadence_rpm_per_revolution": [float(v) for v in result.cadence_rpm_per_revolution],
            "mean_power_W_per_revolution": [float(v) for v in result.mean_power_W_per_revolution]}
    record = None
    if energetics is not None:
        record = energetics.to_dict() if hasattr(energetics, "to_dict") else dict(energetics)
        meta["energetics"] = record
    if bike_fit is not None:
        meta["bike_fit"] = dict(bike_fit)
    paths = []
    p = out / "state_history.parquet"
    write_table(history_frame(result), p, kind=HISTORY_KIND, schema_version=SCHEMA_VERSION, **meta)
    paths.append(p)
    if result.last_revolution:
        p = out / "last_revolution.parquet"
        write_table(last_revolution_frame(result), p, kind=LAST_REVOLUTION_KIND, schema_version=SCHEMA_VERSION,
                    units={"pedal_angle_deg": "deg", "crank_angle_deg": "deg"}, **meta)
        paths.append(p)
        last = result.last_revolution
        work = pd.DataFrame({"muscle": list(last["muscle_names"]), "positive_work_J": last["positive_work_J"],
                             "negative_work_J": last["negative_work_J"]})
        p = out / "muscle_work.csv"
        write_text_atomic(p, _csv(work))
        paths.append(p)
    revs = pd.DataFrame({"revolution": np.arange(1, result.cadence_rpm_per_revolution.size + 1),
                         "cadence_rpm": result.cadence_rpm_per_revolution,
                         "mean_power_W": result.mean_power_W_per_revolution})
    p = out / "revolutions.csv"
    write_text_atomic(p, _csv(revs))
    paths.append(p)
    if record is not None:
        p = out / "energetics.json"
        doc = {"energetics": record, "bike_fit": None if bike_fit is None else dict(bike_fit)}
        write_text_atomic(p, json.dumps(_finite(doc), indent=2, allow_nan=False) + "\n")
        paths.append(p)
    return paths


def _finite(obj):
    """JSON-safe copy (NaN/inf -> None)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _csv(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.6g")
    return buf.getvalue()
