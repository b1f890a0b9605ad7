"""Issue 21 item 7: the rider's own cadence and brake power (recorded by inverse-dynamics, ridden by optimize),
and re-simulating an optimum with the bike fit and conditions it was optimised at."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from click.testing import CliRunner
from test_cli_optimize import CONFIG, write_twin_targets
from test_inverse_stage import emg_file, make_trial
from test_optimize_run import toy_simulate

import cyclecli.optimize.parallel as parallel
import cyclecli.stages.optimize as optimize_stage
from cyclecli.cli.main import cli
from cyclecli.errors import UserInputError
from cyclecli.io.tables import read_table, write_table
from cyclecli.io.targets import read_targets
from cyclecli.model.conditions import ConditionsSource, resolve_conditions
from cyclecli.model.model import load_model


def _accepted_means(proc, trial_ids):
    cad, pw = [], []
    for t in trial_ids:
        df, _ = read_table(proc / f"{t}.cycles.parquet", kind="processed_cycles")
        d = df.drop_duplicates("cycle_index")
        d = d[d["accepted"]]
        cad.append(d["cadence_rpm"].mean())
        pw.append(d["mean_power_W"].mean())
    return cad, pw


def test_inverse_dynamics_records_the_protocol_else_the_measured_conditions(tmp_path, caplog):
    from cyclecli.stages.inverse_dynamics import InverseDynamicsConfig, run_inverse_dynamics

    emg = emg_file(tmp_path)
    proc = tmp_path / "measured"
    proc.mkdir()
    make_trial(proc, subject_id="S01", scale=0.9)
    make_trial(proc, subject_id="S02", scale=1.1)
    run_inverse_dynamics([proc], out_dir=tmp_path / "a", config=InverseDynamicsConfig(emg_timing=str(emg)))
    c = read_targets(tmp_path / "a").conditions
    cad, pw = _accepted_means(proc, ["S01_T1", "S02_T1"])
    assert c["protocol"] == {"cadence_rpm": None, "power_W": None}
    assert c["cadence_rpm"] == pytest.approx(np.mean(cad), rel=1e-12)
    assert c["power_W"] == pytest.approx(2 * np.mean(pw), rel=1e-12)  # both legs: twice the instrumented pedal
    assert c["measured"]["subjects"]["S02"]["one_leg_power_W"] == pytest.approx(pw[1], rel=1e-12)
    assert c["cadence_source"] == "measured mean of the subjects"
    # a protocol every trial states is the default; the measured values stay beside it
    proto = tmp_path / "protocol"
    proto.mkdir()
    for sid, scale in (("S01", 0.9), ("S02", 1.1)):
        make_trial(proto, subject_id=sid, scale=scale,
                   subject_overrides={"target_cadence_rpm": 60.0, "target_power_W": 150.0})
    with caplog.at_level(logging.WARNING):
        run_inverse_dynamics([proto], out_dir=tmp_path / "b", config=InverseDynamicsConfig(emg_timing=str(emg)))
    c = read_targets(tmp_path / "b").conditions
    assert (c["cadence_rpm"], c["power_W"]) == (60.0, 150.0)
    assert c["protocol"] == {"cadence_rpm": 60.0, "power_W": 150.0}
    assert c["measured"]["cadence_rpm"] == pytest.approx(np.mean(cad), rel=1e-12)
    assert "differs from the protocol" in caplog.text  # the synthetic riders pedal at 90 rpm, not 60


def test_resolve_conditions_targets_model_and_explicit_values(caplog):
    model = load_model()
    tc = {"cadence_rpm": 60.0, "power_W": 150.0, "cadence_source": "measured mean of the subjects",
          "power_source": "measured mean of the subjects"}
    c = resolve_conditions(model, targets_conditions=tc, targets_path="t/targets.parquet")
    assert (c.cadence_rpm, c.power_W) == (60.0, 150.0) and "t/targets.parquet" in c.sources["cadence_rpm"]
    c = resolve_conditions(model, source=ConditionsSource.MODEL, targets_conditions=tc, power_W=180.0,
                           config_path="opt.toml")
    load = model.tables.crank_load
    assert (c.cadence_rpm, c.power_W) == (load.reference_cadence_rpm, 180.0)
    assert "reference_cadence_rpm" in c.sources["cadence_rpm"] and "opt.toml" in c.sources["power_W"]
    with caplog.at_level(logging.WARNING):  # targets of an older cyclecli: the model file's, with a warning
        c = resolve_conditions(model, targets_conditions=None, targets_path="old/targets.parquet")
    assert (c.cadence_rpm, c.power_W) == (load.reference_cadence_rpm, load.target_power_W)
    assert "record no cadence_rpm or power_W" in caplog.text
    with pytest.raises(UserInputError) as exc:  # the error names the value and where it came from
        resolve_conditions(model, targets_conditions={**tc, "power_W": 5000.0}, targets_path="t/targets.parquet")
    assert "power_W = 5000 W from targets file t/targets.parquet" in str(exc.value)


def test_with_conditions_sets_the_brake_the_reference_and_the_initial_cadence():
    from cyclecli.model.layout import SC
    from cyclecli.model.simulate import pack_scalars

    model = load_model()
    m = model.with_conditions(cadence_rpm=60.0, power_W=150.0)
    assert m.tables.crank_load.target_power_W == 150.0 and m.tables.initial_state.cadence_rpm == 60.0
    sc = pack_scalars(m, muscles_on=True, gravity_m_s2=9.81, ramp_deg=0.0)
    assert sc[SC["power"]] == 150.0 and sc[SC["omega_ref"]] == pytest.approx(2 * np.pi)
    same = model.with_conditions(cadence_rpm=model.tables.crank_load.reference_cadence_rpm,
                                 power_W=model.tables.crank_load.target_power_W)
    assert same.tables == model.tables


class ConditionsToy:
    """Stands in for ModelBatchSimulator and records the conditions it was given."""

    seen = []

    def __init__(self, model_path=None, *, revolutions=4, n_grid=100, bike_fit=None, conditions=None):
        ConditionsToy.seen.append(conditions)

    def __call__(self, X):
        return toy_simulate(X)


def _with_meta(targets, **extra):
    df, meta = read_table(targets / "targets.parquet", kind="targets")
    meta = {k: v for k, v in meta.items() if k not in ("kind", "schema_version", "units", "cyclecli_version")}
    write_table(df, targets / "targets.parquet", kind="targets", schema_version=1, **{**meta, **extra})


def test_optimize_rides_the_targets_conditions_and_an_explicit_setting_wins(tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "ModelBatchSimulator", ConditionsToy)
    monkeypatch.setattr(optimize_stage, "model_best_simulation", lambda *a, **k: None)
    targets = write_twin_targets(tmp_path / "targets")
    _with_meta(targets, conditions={"cadence_rpm": 60.0, "power_W": 150.0, "cadence_source": "measured mean",
                                    "power_source": "measured mean"})
    cfg = tmp_path / "opt.toml"
    cfg.write_text(CONFIG)
    args = ["optimize", "--targets", str(targets), "--criterion", "J6", "--maxevl", "10", "--workers", "1",
            "--config", str(cfg)]
    ConditionsToy.seen.clear()
    r = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "a")], catch_exceptions=False)
    assert r.exit_code == 0
    assert ConditionsToy.seen == [{"cadence_rpm": 60.0, "power_W": 150.0}]
    rec = json.loads((tmp_path / "a" / "result.json").read_text())
    assert rec["conditions"]["cadence_rpm"] == 60.0 and "targets" in rec["conditions"]["sources"]["power_W"]
    assert rec["configuration"]["problem"]["target_cadence_rpm"] == 60.0
    cfg.write_text(CONFIG + "\n[conditions]\ncadence_rpm = 75.0\n")
    assert CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "b")], catch_exceptions=False).exit_code == 0
    assert ConditionsToy.seen[-1] == {"cadence_rpm": 75.0, "power_W": 150.0}
    rec = json.loads((tmp_path / "b" / "result.json").read_text())
    assert "[conditions] cadence_rpm" in rec["conditions"]["sources"]["cadence_rpm"]
    # bad values: one line naming the value and its source, nothing written
    for extra, key in (("\n[conditions]\npower_W = 3.0\n", "power_W = 3 W from config file"),
                       ("\n[problem]\ntarget_cadence_rpm = 90.0\n", "problem.target_cadence_rpm")):
        cfg.write_text(CONFIG + extra)
        r = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "c")])
        assert r.exit_code == 2 and key in r.output and "Traceback" not in r.output
        assert not (tmp_path / "c").exists()


def test_resimulating_an_optimum_at_its_bike_fit_and_conditions_reproduces_it(tmp_path):
    """A real (short) optimisation at a bike fit and conditions that are not the model file's; ``simulate
    --bike-fit-from R --conditions-from R`` of its excitations gives its tracked curves and J again."""
    from fixtures_results import write_targets

    from cyclecli.conventions import TRACKED_QUANTITIES
    from cyclecli.model.record import TRACKED_KEYS
    from cyclecli.optimize.criteria import NAMED_CRITERIA, evaluate_criterion
    from cyclecli.stages.optimize import OptimizeStageConfig, run_optimize, tracking_targets_from

    model = load_model()
    b = model.tables.bicycle
    targets = write_targets(tmp_path / "targets")
    fit = {"hip_x_m": b.hip_x_m + 0.02, "hip_y_m": b.hip_y_m + 0.01, "crank_length_m": 0.172}
    _with_meta(targets, bike_fit=fit, conditions={"cadence_rpm": 85.0, "power_W": 200.0})
    cfg = tmp_path / "opt.toml"
    cfg.write_text("revolutions = 3\n")
    done = run_optimize(targets, out_dir=tmp_path / "r", config=OptimizeStageConfig(
        criterion="J6", config=str(cfg), seed=1, workers=1, maxevl=6))
    rec = json.loads((tmp_path / "r" / "result.json").read_text())
    assert rec["conditions"]["cadence_rpm"] == 85.0 and rec["bike_fit"]["crank_length_m"] == 0.172
    tr, _ = read_table(tmp_path / "r" / "tracking.parquet", kind="tracking_result")
    recorded = np.stack([tr[tr["quantity"] == q].sort_values("crank_angle_deg")["simulated"].to_numpy()
                         for q in TRACKED_QUANTITIES])

    def resimulate(out, *extra):
        r = CliRunner().invoke(cli, ["simulate", "--excitations", str(tmp_path / "r" / "excitations.toml"),
                                     "--revolutions", "3", *extra, "--out", str(out)], catch_exceptions=False)
        assert r.exit_code == 0, r.output
        last, meta = read_table(out / "last_revolution.parquet")
        return np.stack([last[k].to_numpy() for k in TRACKED_KEYS]), meta

    again, meta = resimulate(tmp_path / "s", "--bike-fit-from", str(tmp_path / "r"),
                             "--conditions-from", str(tmp_path / "r"))
    assert meta["bike_fit"]["crank_length_m"] == 0.172 and meta["bike_fit"]["conditions"]["power_W"] == 200.0
    scale = np.ptp(recorded, axis=1, keepdims=True)
    np.testing.assert_allclose(again, recorded, rtol=0, atol=1e-9 * scale.max())
    tt = tracking_targets_from(read_targets(targets))
    j = evaluate_criterion(NAMED_CRITERIA["J6"], again[None], done.result.x[None], tt)[0]
    assert j == pytest.approx(rec["J"], rel=1e-9)
    # the model file's fit and load are another ride: the curves differ
    plain, _ = resimulate(tmp_path / "p")
    assert np.max(np.abs(plain - recorded) / scale) > 1e-3
    # a folder that is neither a result nor targets is a one-line error
    r = CliRunner().invoke(cli, ["simulate", "--excitations", str(tmp_path / "r" / "excitations.toml"),
                                 "--bike-fit-from", str(tmp_path), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "bike_fit_from" in r.output and "Traceback" not in r.output
