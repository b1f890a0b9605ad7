"""`cyclecli simulate`: outputs, and one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.io.tables import read_table

EXAMPLE = Path(__file__).resolve().parents[1] / "cyclecli" / "model" / "data" / "example_excitations.toml"


def test_simulate_writes_history_and_last_revolution(tmp_path):
    out = tmp_path / "sim"
    res = CliRunner().invoke(cli, ["simulate", "--excitations", str(EXAMPLE), "--revolutions", "2", "--out",
                                   str(out)])
    assert res.exit_code == 0, res.output
    last, meta = read_table(out / "last_revolution.parquet", kind="simulation_last_revolution", schema_version=1)
    assert len(last) == 100
    for col in ("pedal_force_x_N", "pedal_force_y_N", "pedal_angle_deg", "crank_torque_Nm", "ankle_moment_Nm",
                "knee_moment_Nm", "hip_moment_Nm", "force_vastus_lateralis_r_N", "power_soleus_l_W"):
        assert col in last.columns and np.all(np.isfinite(last[col]))
    assert meta["status"] == "ok"
    hist, _ = read_table(out / "state_history.parquet", kind="simulation_history", schema_version=1)
    assert hist["crank_angle_rad"].iloc[-1] >= 4 * np.pi - 1e-9
    revs = (out / "revolutions.csv").read_text().splitlines()
    assert revs[0] == "revolution,cadence_rpm,mean_power_W" and len(revs) == 3
    work = (out / "muscle_work.csv").read_text().splitlines()
    assert len(work) == 31
    # energetics of the last revolution: recorded in energetics.json and the metadata, consistent with revolutions
    doc = json.loads((out / "energetics.json").read_text())
    e = doc["energetics"]
    assert e["revolution"] == 2 and meta["energetics"] == e
    assert e["crank_power_W"] == pytest.approx(float(revs[2].split(",")[2]), rel=1e-5)
    # 1.4e-3 of the work measured with Table 1's gluteus maximus at the 1 ms RK4 step (test_model_energetics)
    assert abs(e["balance_residual_J"]) < 3e-3 * e["work_per_revolution_J"]
    assert isinstance(e["steady_state"], bool) and "delta KE" in res.output
    assert doc["bike_fit"]["source"] == "model" and doc["bike_fit"]["crank_length_m"] == pytest.approx(0.17)


def test_bad_excitation_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace("magnitude = 0.405", "magnitude = 1.405"))
    out = tmp_path / "sim"
    res = CliRunner().invoke(cli, ["simulate", "--excitations", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert "excitations.PSOAS.magnitude" in res.output
    assert "Traceback" not in res.output
    assert not out.exists()


def test_bad_model_file_is_a_one_line_error(tmp_path):
    from cyclecli.model.model import DEFAULT_MODEL_FILE

    bad = tmp_path / "model.toml"
    bad.write_text(DEFAULT_MODEL_FILE.read_text().replace("[friction]", "[friction]\nwind_N = 3.0"))
    res = CliRunner().invoke(cli, ["simulate", "--excitations", str(EXAMPLE), "--model", str(bad), "--out",
                                   str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "friction.wind_N" in res.output
