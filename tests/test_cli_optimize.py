"""``cyclecli optimize`` end to end: output folder contract, resume, bad input (toy model injected)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from test_optimize_run import X_TRUE, toy_simulate

import cyclecli.optimize.parallel as parallel
import cyclecli.stages.optimize as optimize_stage
from cyclecli.cli.main import cli
from cyclecli.conventions import EXCITATION_GROUPS, TRACKED_QUANTITIES
from cyclecli.io.tables import read_table, write_table
from cyclecli.io.targets import EmgTargets, write_emg_targets, write_targets


class ToySimulator:
    """Stands in for ModelBatchSimulator (same constructor), so the CLI runs without the muscle model."""

    fits = []

    def __init__(self, model_path=None, *, revolutions=4, n_grid=100, bike_fit=None):
        self.n_grid = n_grid
        ToySimulator.fits.append(bike_fit)

    def __call__(self, X):
        return toy_simulate(X)


@pytest.fixture()
def toy(monkeypatch):
    monkeypatch.setattr(parallel, "ModelBatchSimulator", ToySimulator)
    monkeypatch.setattr(optimize_stage, "model_best_simulation", lambda *a, **k: None)


def write_twin_targets(folder):
    grid = np.arange(100) * 3.6
    truth = toy_simulate(X_TRUE[None]).tracked[0]
    sd = np.maximum(0.1 * np.abs(truth), 0.05 * np.abs(truth).max(axis=1, keepdims=True))
    write_targets(grid, {q: truth[k] for k, q in enumerate(TRACKED_QUANTITIES)},
                  {q: sd[k] for k, q in enumerate(TRACKED_QUANTITIES)}, n_subjects=6,
                  path=folder / "targets.parquet", sd_floor={q: 1e-6 for q in TRACKED_QUANTITIES})
    groups = [g for g in EXCITATION_GROUPS if g not in ("PSOAS", "BFsh")]
    idx = [EXCITATION_GROUPS.index(g) for g in groups]
    emg = EmgTargets(groups=tuple(groups), onset_deg=X_TRUE[idx], onset_sd_deg=np.full(len(groups), 15.0),
                     offset_deg=X_TRUE[[9 + i for i in idx]], offset_sd_deg=np.r_[np.full(len(groups) - 1, 15.0),
                                                                                np.nan],
                     status=("ESTIMATE",) * len(groups), source=("twin",) * len(groups))
    write_emg_targets(emg, folder / "emg_targets.parquet")
    return folder


CONFIG = """
[anneal]
t0 = 50.0
rt = 0.5
ns = 2
nt = 1
eps = 1e-3
neps = 2
step0_angle_deg = 20.0
"""


def run(args):
    return CliRunner().invoke(cli, ["optimize", *args], catch_exceptions=False)


def test_cli_writes_the_result_folder_and_resumes(tmp_path, toy):
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "J7"
    r = run(["--targets", str(targets), "--criterion", "J7", "--out", str(out), "--maxevl", "300", "--seed", "2",
             "--workers", "1", "--config", str(cfg)])
    assert r.exit_code == 0, r.output
    for f in ("excitations.toml", "tracking.parquet", "rms_errors.csv", "result.json", "checkpoint.json"):
        assert (out / f).is_file(), f
    res = json.loads((out / "result.json").read_text())
    assert res["criterion"] == "J7" and res["status"] == "maxevl" and res["n_eval"] == 300 and res["seed"] == 2
    assert res["configuration"]["anneal"]["t0"] == 50.0 and res["configuration"]["anneal"]["maxevl"] == 300
    assert "cyclecli" in res["versions"]
    # the steady-state constraint is on by default; its counter is recorded beside the others, and the
    # checkpoint carries the same counters
    assert res["configuration"]["problem"]["steady_state_band"] == 0.02
    assert res["configuration"]["problem"]["steady_state_penalty_weight"] > 0
    ck = json.loads((out / "checkpoint.json").read_text())
    assert isinstance(res["n_not_steady"], int) and set(ck["counters"]) == {"n_failed", "n_out_of_band",
                                                                             "n_not_steady"}
    df, meta = read_table(out / "tracking.parquet", kind="tracking_result")
    assert set(df["quantity"]) == set(TRACKED_QUANTITIES) and len(df) == 700
    rms = pd.read_csv(out / "rms_errors.csv")
    assert list(rms["quantity"]) == ["pedal_angle", "pedal_force_x", "pedal_force_y", "crank_torque", "hip_moment",
                                     "knee_moment", "ankle_moment", "emg_timing", "total"]
    # RMS recomputed from the tracking table (an independent route through the files)
    for q in TRACKED_QUANTITIES:
        d = df[df["quantity"] == q]
        expect = np.sqrt(np.mean((d["simulated"] - d["target_mean"]) ** 2))
        assert rms.set_index("quantity").loc[q, "rms"] == pytest.approx(expect, rel=1e-9)
    # A larger budget with --resume continues exactly like a single run with that budget.
    r2 = run(["--targets", str(targets), "--criterion", "J7", "--out", str(out), "--maxevl", "900", "--seed", "2",
              "--workers", "1", "--config", str(cfg), "--resume"])
    assert r2.exit_code == 0, r2.output
    single = tmp_path / "single"
    r3 = run(["--targets", str(targets), "--criterion", "J7", "--out", str(single), "--maxevl", "900", "--seed",
              "2", "--workers", "1", "--config", str(cfg)])
    assert r3.exit_code == 0, r3.output
    a, b = json.loads((out / "result.json").read_text()), json.loads((single / "result.json").read_text())
    assert a["J"] == b["J"] and a["n_eval"] == b["n_eval"] == 900 and a["resumed"] and not b["resumed"]
    assert (out / "excitations.toml").read_text() == (single / "excitations.toml").read_text()


def test_cli_user_errors_are_one_line(tmp_path, toy):
    targets = write_twin_targets(tmp_path / "targets")
    out = tmp_path / "o"
    base = ["--targets", str(targets), "--out", str(out), "--workers", "1", "--maxevl", "50"]
    r = run([*base, "--criterion", "J9"])
    assert r.exit_code == 2 and "criterion" in r.output and "Traceback" not in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text('[criterion]\nname = "x"\nterms = [["knee_angle", 1.0]]\n')
    r = run([*base, "--criterion", str(bad)])
    assert r.exit_code == 2 and "bad.toml" in r.output and "knee_angle" in r.output
    cfg = tmp_path / "c.toml"
    cfg.write_text("[anneal]\ntemperature = 3.0\n")
    r = run([*base, "--config", str(cfg)])
    assert r.exit_code == 2 and "anneal.temperature" in r.output
    r = run([*base, "--resume"])
    assert r.exit_code == 2 and "checkpoint.json" in r.output
    cfg.write_text("[problem]\nmagnitude_bounds = [0.0, 0.2]\n")  # the default start has magnitudes 0.3
    r = run([*base, "--config", str(cfg)])
    assert r.exit_code == 2 and "PSOAS.magnitude" in r.output and "c.toml" in r.output
    cfg.write_text("[problem]\ncadence_band_rpm = -1.0\n")
    r = run([*base, "--config", str(cfg)])
    assert r.exit_code == 2 and "cadence_band_rpm" in r.output
    r = run(["--targets", str(tmp_path / "nowhere"), "--out", str(out), "--workers", "1"])
    assert r.exit_code == 2 and "nowhere" in r.output
    assert not (out / "result.json").exists()


def test_cli_angle_bounds_across_tdc(tmp_path, toy):
    """Onset bounds [-60, 120] deg: a starting onset of 340 deg is the same crank angle as -20 deg."""
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG + "[problem]\nonset_bounds_deg = [-60.0, 300.0]\n")
    out = tmp_path / "o"
    r = run(["--targets", str(targets), "--out", str(out), "--workers", "1", "--maxevl", "60", "--config", str(cfg)])
    assert r.exit_code == 0, r.output
    res = json.loads((out / "result.json").read_text())
    x0 = res["configuration"]["x0"]
    gmax = EXCITATION_GROUPS.index("GMAX")
    assert x0[gmax] == 340.0 - 360.0
    ex = (out / "excitations.toml").read_text()
    assert "[excitations.GMAX]" in ex


def test_cli_resume_with_other_seed_is_refused(tmp_path, toy):
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "o"
    base = ["--targets", str(targets), "--out", str(out), "--workers", "1", "--maxevl", "100", "--config", str(cfg)]
    assert run([*base, "--seed", "1"]).exit_code == 0
    r = run([*base, "--seed", "5", "--resume"])
    assert r.exit_code == 2 and "seed" in r.output


# Real SIGINT / SIGTERM to a running `cyclecli optimize` (real model, cold and warm numba cache): test_signals.py.


def test_the_model_rides_the_targets_bike_fit_and_records_it(tmp_path, toy):
    from cyclecli.model.model import load_model

    targets = write_twin_targets(tmp_path / "targets")
    df, meta = read_table(targets / "targets.parquet", kind="targets")
    fit = {"hip_x_m": -0.2215, "hip_y_m": 0.7026, "crank_length_m": 0.172}
    meta = {k: v for k, v in meta.items() if k not in ("kind", "schema_version", "units", "cyclecli_version")}
    write_table(df, targets / "targets.parquet", kind="targets", schema_version=1, bike_fit=fit, **meta)
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    ToySimulator.fits.clear()
    args = ["--targets", str(targets), "--criterion", "J6", "--maxevl", "20", "--workers", "1", "--config"]
    assert run([*args, str(cfg), "--out", str(tmp_path / "a")]).exit_code == 0
    assert ToySimulator.fits == [fit]  # the batch simulator got the subjects' fit
    rec = json.loads((tmp_path / "a" / "result.json").read_text())["bike_fit"]
    assert {k: rec[k] for k in fit} == fit and set(rec["sources"].values()) == {"targets"}
    b = load_model().tables.bicycle
    assert rec["model_file"] == {"hip_x_m": b.hip_x_m, "hip_y_m": b.hip_y_m, "crank_length_m": b.crank_length_m}
    assert rec["hip_offset_from_model_file_m"] == pytest.approx(np.hypot(-0.2215 - b.hip_x_m, 0.7026 - b.hip_y_m))
    assert rec["loop_check"]["closes"] and rec["loop_check"]["knee_flexion_deg"][0] > 0
    # [bike_fit] source = "model" with an explicit crank length
    cfg2 = tmp_path / "opt2.toml"
    cfg2.write_text(CONFIG + '\n[bike_fit]\nsource = "model"\ncrank_length_m = 0.175\n')
    assert run([*args, str(cfg2), "--out", str(tmp_path / "b")]).exit_code == 0
    assert ToySimulator.fits[-1] == {"hip_x_m": b.hip_x_m, "hip_y_m": b.hip_y_m, "crank_length_m": 0.175}
    rec = json.loads((tmp_path / "b" / "result.json").read_text())["bike_fit"]
    assert rec["sources"] == {"hip_x_m": "model", "hip_y_m": "model", "crank_length_m": "config"}
    # a fit the leg cannot reach is a one-line user error naming bike_fit
    cfg3 = tmp_path / "opt3.toml"
    cfg3.write_text(CONFIG + '\n[bike_fit]\nhip_y_m = 0.9\n')
    r = CliRunner().invoke(cli, ["optimize", *args, str(cfg3), "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "bike_fit" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "c").exists()


def test_cli_emg_weight_reading_option_reaches_the_problem(tmp_path, toy):
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    args = ["--targets", str(targets), "--criterion", "J7", "--maxevl", "10", "--workers", "1", "--config", str(cfg)]
    assert run([*args, "--out", str(tmp_path / "a")]).exit_code == 0
    assert run([*args, "--out", str(tmp_path / "b"), "--emg-weight-reading", "all_points"]).exit_code == 0
    a, b = (json.loads((tmp_path / d / "result.json").read_text()) for d in ("a", "b"))
    assert a["configuration"]["problem"]["emg_weight_reading"] == "time_steps"
    assert b["configuration"]["problem"]["emg_weight_reading"] == "all_points"
    ck = json.loads((tmp_path / "b" / "checkpoint.json").read_text())
    assert ck["fingerprint"]["emg_weight_reading"] == "all_points"
    r = CliRunner().invoke(cli, ["optimize", *args, "--out", str(tmp_path / "c"), "--emg-weight-reading", "x"])
    assert r.exit_code == 2 and "time_steps" in r.output


def test_cli_method_cmaes_writes_its_result_and_resumes(tmp_path, toy):
    targets = write_twin_targets(tmp_path / "targets")
    cfg = tmp_path / "opt.toml"
    cfg.write_text('[cmaes]\nsigma0 = 0.1\npopsize = 8\n')
    out = tmp_path / "J6"
    base = ["--targets", str(targets), "--criterion", "J6", "--seed", "2", "--workers", "1", "--config", str(cfg)]
    r = run([*base, "--out", str(out), "--maxevl", "250", "--method", "cmaes"])
    assert r.exit_code == 0, r.output
    assert "cmaes generation 10: descent 1 popsize 8 evaluations=81/250 J_best=" in r.output
    res = json.loads((out / "result.json").read_text())
    assert res["method"] == "cmaes" and res["configuration"]["method"] == "cmaes"
    assert res["configuration"]["cmaes"]["sigma0"] == 0.1 and res["configuration"]["cmaes"]["maxevl"] == 250
    assert res["status"] == "maxevl" and res["n_eval"] == 249 and res["n_generations"] == 31
    assert "cma" in res["versions"]
    assert json.loads((out / "checkpoint.json").read_text())["cmaes_state"]["n_generations"] == 31
    # the method comes from the configuration file too; --resume auto continues with a larger budget exactly
    cfg.write_text('method = "cmaes"\n[cmaes]\nsigma0 = 0.1\npopsize = 8\n')
    r2 = run([*base, "--out", str(out), "--maxevl", "500", "--resume", "auto"])
    assert r2.exit_code == 0, r2.output
    single = tmp_path / "single"
    r3 = run([*base, "--out", str(single), "--maxevl", "500"])
    assert r3.exit_code == 0, r3.output
    a, b = json.loads((out / "result.json").read_text()), json.loads((single / "result.json").read_text())
    assert a["J"] == b["J"] and a["n_eval"] == b["n_eval"] == 497 and a["resumed"] and not b["resumed"]
    # an annealer's run may not continue this checkpoint
    r4 = run([*base, "--out", str(out), "--maxevl", "900", "--resume", "--method", "anneal"])
    assert r4.exit_code == 2 and "method = cmaes" in r4.output and "Traceback" not in r4.output
