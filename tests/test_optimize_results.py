"""The optimiser's I/O helpers: targets adapter, muscle table, RMS CSV, criterion files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cyclecli.conventions import EXCITATION_GROUPS, TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.optimize_results import load_criterion, rms_csv, simulation_table
from cyclecli.io.targets import EmgTargets, Targets
from cyclecli.stages.optimize import default_initial_vector, tracking_targets_from


def _targets(emg):
    grid = np.arange(100) * 3.6
    return Targets(quantities=TRACKED_QUANTITIES, crank_angle_deg=grid, mean=np.zeros((7, 100)),
                   sd=np.ones((7, 100)), n_subjects=6, units={}, sd_floor={}, subjects=(), emg=emg, path="t")


def test_emg_adapter_maps_hams_to_bfsh_and_fills_missing_sd():
    emg = EmgTargets(groups=("GMAX", "HAMS", "SOL"), onset_deg=np.array([340.0, 10.0, 350.0]),
                     onset_sd_deg=np.array([15.0, 20.0, np.nan]), offset_deg=np.array([130.0, 240.0, 132.0]),
                     offset_sd_deg=np.array([15.0, 20.0, np.nan]), status=("ESTIMATE",) * 3, source=("",) * 3)
    t = tracking_targets_from(_targets(emg), emg_sd_fallback_deg=12.5)
    g = {name: i for i, name in enumerate(EXCITATION_GROUPS)}
    assert t.emg_onset_deg[g["BFsh"]] == 10.0 and t.emg_offset_sd_deg[g["BFsh"]] == 20.0
    assert t.emg_onset_sd_deg[g["SOL"]] == 12.5 and t.emg_offset_sd_deg[g["SOL"]] == 12.5
    assert math.isnan(t.emg_onset_deg[g["PSOAS"]]) and math.isnan(t.emg_onset_deg[g["VAS"]])
    assert t.emg_mask.sum() == 4  # GMAX, HAMS, BFsh, SOL
    x0 = default_initial_vector(t)
    assert x0[g["GMAX"]] == 340.0 and x0[9 + g["BFsh"]] == 240.0 and np.all(x0[18:] == 0.3)
    no_emg = tracking_targets_from(_targets(None))
    assert not no_emg.emg_mask.any()


def test_simulation_table_layout():
    n = 100
    rec = {"crank_angle_deg": np.arange(n) * 3.6, "time_s": np.linspace(0, 0.66, n),
           "crank_torque_Nm": np.ones(n), "muscle_force_N": np.arange(n * 30, dtype=float).reshape(n, 30),
           "muscle_power_W": np.ones((n, 30)), "activation": np.full((n, 30), 0.5),
           "positive_work_J": np.ones(30), "muscle_names": tuple(f"m{i}" for i in range(30)),
           "tau_mus_R": np.zeros((n, 3))}
    df = simulation_table(rec)
    assert len(df) == 15 * n
    for c in ("muscle", "group", "crank_angle_deg", "time_s", "force_N", "power_W", "activation", "crank_torque_Nm"):
        assert c in df.columns
    assert set(df["group"]) <= set(EXCITATION_GROUPS)
    second = df[df["muscle"] == df["muscle"].unique()[1]]
    np.testing.assert_array_equal(second["force_N"].to_numpy(), rec["muscle_force_N"][:, 1])


def test_rms_csv_rows():
    rows = ("pedal_angle", "pedal_force_x", "pedal_force_y", "crank_torque", "hip_moment", "knee_moment",
            "ankle_moment", "emg_timing")
    phys = {q: 1.0 for q in rows}
    phys["emg_timing"] = float("nan")
    pct = {**{q: 2.0 for q in rows}, "total": 16.0}
    sdu = {**{q: 0.5 for q in rows}, "total": 4.0}
    lines = rms_csv({"physical": phys, "pct_of_range": pct, "sd_units": sdu}).splitlines()
    assert lines[0] == "quantity,rms,unit,rms_pct_of_range,rms_sd_units"
    assert lines[1] == "pedal_angle,1.0,deg,2.0,0.5"
    assert lines[8] == "emg_timing,nan,deg,2.0,0.5"
    assert lines[9] == "total,nan,,16.0,4.0"  # no physical total across units


def test_criterion_files(tmp_path):
    assert load_criterion("J3").name == "J3"
    p = tmp_path / "mine.toml"
    p.write_text('[criterion]\nterms = [["crank_torque", 1.0], ["emg_timing", 0.5]]\n')
    c = load_criterion(str(p))
    assert c.name == "mine" and c.emg_weight == 0.5
    p.write_text('[criterion]\nterms = [["crank_torque", 1.0]]\nextra = 1\n')
    with pytest.raises(UserInputError, match="extra"):
        load_criterion(str(p))
    with pytest.raises(UserInputError, match="J1"):
        load_criterion("best")
