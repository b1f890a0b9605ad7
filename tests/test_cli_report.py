"""`cyclecli report` through the command line."""

from __future__ import annotations

import pandas as pd
import pytest
from click.testing import CliRunner
from fixtures_results import study

from cyclecli.cli.main import cli


def invoke(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_report_command_writes_table_and_figures(tmp_path):
    targets, dirs = study(tmp_path)
    out = tmp_path / "rep"
    r = invoke("report", *map(str, dirs), "--targets", str(targets), "--out", str(out), "--format", "png")
    assert r.exit_code == 0, r.output
    assert "Table 2" in r.output and "Pedal force Fy" in r.output and "wrote" in r.output
    assert "Neptune & Hull" in r.output and "pct_of_range" in r.output
    for f in ("table2_normalised.csv", "table2_paper.csv", "table2_paper.md"):
        assert (out / f).is_file()
    paper = pd.read_csv(out / "table2_paper.csv").set_index("quantity")
    assert paper.loc["pedal_angle", "J6_paper"] == 5.2 and paper.loc["total", "J7_paper"] == 66.3
    t2 = pd.read_csv(out / "table2.csv").set_index("quantity")
    assert list(t2.columns) == ["unit", "J6", "J7"]
    tr = pd.read_parquet(dirs[0] / "tracking.parquet")
    ka = tr[tr["quantity"] == "knee_moment"]
    assert t2.loc["knee_moment", "J6"] == pytest.approx(((ka["simulated"] - ka["target_mean"]) ** 2).mean() ** 0.5,
                                                        rel=1e-12)
    for stem in ("figure3_tracking", "figure4_emg_timing", "figure5_excitation_magnitudes", "muscles_J7_work"):
        assert (out / f"{stem}.png").stat().st_size > 0
        assert not (out / f"{stem}.pdf").exists()


def test_report_user_errors_exit_2_without_outputs(tmp_path):
    targets, dirs = study(tmp_path, criteria=("J7",))
    out = tmp_path / "rep"
    r = invoke("report", str(dirs[0]), "--targets", str(tmp_path / "nowhere"), "--out", str(out))
    assert r.exit_code == 2 and "nowhere" in r.output and "Traceback" not in r.output
    (dirs[0] / "excitations.toml").write_text("[excitations.GMAX]\nonset_deg = 1.0\n")
    r = invoke("report", str(dirs[0]), "--targets", str(targets), "--out", str(out))
    assert r.exit_code == 2 and "excitations.toml" in r.output and "excitations.PSOAS" in r.output
    assert not out.exists() or not any(out.iterdir())


def test_report_flags_a_solution_not_at_steady_state(tmp_path):
    from fixtures_results import write_result, write_targets

    targets = write_targets(tmp_path / "t")
    base = {"revolution": 4, "period_s": 0.6667, "mean_cadence_rpm": 90.0, "crank_power_W": 225.0,
            "muscle_power_W": 231.0, "fiber_power_W": 231.5, "brake_power_W": 225.4, "passive_power_W": -6.0,
            "gravity_power_W": 0.0, "delta_kinetic_energy_J": 0.5, "work_per_revolution_J": 150.0,
            "delta_kinetic_energy_fraction": 0.5 / 150.0, "steady_state": True, "steady_state_tolerance": 0.02}
    bad = {**base, "crank_power_W": 200.0, "delta_kinetic_energy_J": -8.0, "work_per_revolution_J": 133.3,
           "delta_kinetic_energy_fraction": -8.0 / 133.3, "steady_state": False}
    dirs = [write_result(tmp_path / "J6", "J6", energetics=base), write_result(tmp_path / "J7", "J7", energetics=bad),
            write_result(tmp_path / "J1", "J1")]
    out = tmp_path / "rep"
    r = invoke("report", *map(str, dirs), "--targets", str(targets), "--out", str(out), "--format", "png")
    assert r.exit_code == 0, r.output
    assert "J7: 4th revolution NOT at steady state" in r.output and "-6.0 %" in r.output
    md = (out / "report.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| J7 |") and "NO" in x)
    assert "200.0" in line and "-8.00" in line
    assert any(x.startswith("| J6 |") and x.endswith("| yes |") for x in md.splitlines())
    assert any(x.startswith("| J1 |") and "not recorded" in x for x in md.splitlines())
