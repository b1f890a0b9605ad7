"""The moment-capacity check (cyclecli.model.capacity, cyclecli capacity): physics against the model's own routes.

* the capacity routine's muscle moments equal the model's right-hand side's muscle torques at the same state
  (fibre lengths from the capacity routine, activation 1 or any other pattern);
* its fibre lengths are equilibria: fibre velocity 0 (isometric) or the musculotendon velocity times cos(alpha);
* the extensor and flexor capacities bound the muscle moment of any activation pattern in [0, 1];
* the unweighting torques give zero pedal force through the model's forward pedal-force routine, and torques for
  a pedal force give that force back; the ankle agrees with the package's Newton-Euler inverse dynamics;
* the command: figure and tables written; bad input is one line and exit code 2, nothing written.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cyclecli.conventions import MUSCLE_NAMES
from cyclecli.errors import UserInputError
from cyclecli.model.capacity import (
    JOINTS,
    Route,
    cycle_kinematics,
    leg_cycle,
    moment_capacity,
    muscle_forces,
    shortfalls,
)
from cyclecli.model.model import load_model
from cyclecli.model.simulate import compile_model
from cyclecli.model.tabulation import Geometry

N = 36
CADENCE_RAD_S = 90.0 * 2.0 * math.pi / 60.0


@pytest.fixture(scope="module")
def compiled():
    return compile_model(load_model(), geometry=Geometry.EXACT)


@pytest.fixture(scope="module")
def kin():
    th = np.arange(N) * 2.0 * math.pi / N
    # the model file's nominal pedal-angle profile: mean + amplitude cos(theta - phase)
    s = load_model().tables.initial_state
    ph = np.radians(s.pedal_angle_mean_deg + s.pedal_angle_amplitude_deg
                    * np.cos(th - math.radians(s.pedal_angle_phase_deg)))
    return cycle_kinematics(th, ph, cadence_rad_s=CADENCE_RAD_S)


@pytest.fixture(scope="module")
def cap(compiled, kin):
    return moment_capacity(compiled, kin)


def _rhs_muscle_torque(compiled, kin, i, fiber_lengths, activation):
    """The model's own right-leg muscle torques (N m, along hip flexion, knee flexion, ankle dorsiflexion) at
    sample ``i`` with the given right-leg fibre lengths and activations (exact geometry)."""
    from cyclecli.model.excitation import ExcitationPattern
    from cyclecli.model.layout import ACT0, FIBER0, N_MUS_LEG, N_STATE, Q_PHI_L, Q_PHI_R, Q_THETA, QD0
    from cyclecli.model.rhs import W_TAU_MUS, RightHandSide

    y = np.zeros(N_STATE)
    y[Q_THETA] = kin.crank_angle_rad[i]
    y[Q_PHI_R] = kin.pedal_angle_rad[i]
    y[Q_PHI_L] = kin.pedal_angle_rad[(i + N // 2) % N]
    y[QD0 + Q_THETA] = kin.cadence_rad_s
    y[QD0 + Q_PHI_R] = kin.pedal_velocity_rad_s[i]
    y[QD0 + Q_PHI_L] = kin.pedal_velocity_rad_s[(i + N // 2) % N]
    y[FIBER0:FIBER0 + N_MUS_LEG] = fiber_lengths
    y[FIBER0 + N_MUS_LEG:FIBER0 + 2 * N_MUS_LEG] = fiber_lengths  # left leg: any valid length
    y[ACT0:ACT0 + N_MUS_LEG] = activation
    rhs = RightHandSide(compiled, ExcitationPattern.from_vector(np.r_[np.zeros(18), np.zeros(9)]), y0=y, exact=True)
    rhs(0.0, y)
    assert rhs.residual_m < 1e-9
    return np.array(rhs.work[W_TAU_MUS][0])


@pytest.mark.parametrize("route", list(Route))
def test_capacity_moments_are_the_models_own_muscle_torques(compiled, kin, route):
    leg = leg_cycle(compiled, kin)
    rng = np.random.default_rng(3)
    for act in (np.ones(len(MUSCLE_NAMES)), rng.uniform(0.0, 1.0, len(MUSCLE_NAMES))):
        mf = muscle_forces(compiled, leg, np.broadcast_to(act, (N, len(MUSCLE_NAMES))), route=route)
        for i in (0, 9, 20, 31):
            tau = _rhs_muscle_torque(compiled, kin, i, mf.fiber_length_m[i], act)
            # capacity moments are positive in extension: minus the torque along flexion / dorsiflexion
            np.testing.assert_allclose(mf.moment_Nm[i].sum(axis=0), -tau, rtol=1e-9, atol=1e-7)


def test_fiber_lengths_are_tendon_fibre_equilibria(compiled, kin):
    from cyclecli.model.musculotendon.parameters import (
        C_INV_SIN_MAX,
        C_MIN_LEN,
        MP_OPTIMAL_FIBER_LENGTH,
        MP_THICKNESS,
    )

    leg = leg_cycle(compiled, kin)
    iso = muscle_forces(compiled, leg, 1.0, route=Route.ISOMETRIC)
    assert np.abs(iso.fiber_velocity_m_s).max() < 1e-6
    sh = muscle_forces(compiled, leg, 1.0, route=Route.SHORTENING)
    h = np.asarray(compiled.muscle_params)[:len(MUSCLE_NAMES), MP_THICKNESS]
    cos_alpha = np.sqrt(sh.fiber_length_m**2 - h**2) / sh.fiber_length_m
    # a slack tendon leaves the fibre free; a fibre on its stop (the shortest length of the model, Millard et al.
    # 2013; the paper's rider's gastrocnemius rests there in the upstroke) does not shorten further
    cp = np.asarray(compiled.curve_params)
    lo = np.asarray(compiled.muscle_params)[:len(MUSCLE_NAMES), MP_OPTIMAL_FIBER_LENGTH]
    on_stop = sh.fiber_length_m <= np.maximum(h * cp[C_INV_SIN_MAX], cp[C_MIN_LEN] * lo) * (1.0 + 1e-9)
    taut = (sh.tendon_force_N > 1.0) & ~on_stop
    assert taut.mean() > 0.8
    np.testing.assert_allclose(sh.fiber_velocity_m_s[taut], (leg.mt_velocity_m_s * cos_alpha)[taut], atol=1e-6)
    # the musculotendon velocity is the path's: -r . z'
    assert np.abs(leg.mt_velocity_m_s).max() > 0.05


def test_mt_velocity_is_the_time_derivative_of_the_mt_length(compiled):
    n = 720  # fine grid: the central difference's error falls with the square of the step
    s = load_model().tables.initial_state
    th = np.arange(n) * 2.0 * math.pi / n
    ph = np.radians(s.pedal_angle_mean_deg + s.pedal_angle_amplitude_deg
                    * np.cos(th - math.radians(s.pedal_angle_phase_deg)))
    kin = cycle_kinematics(th, ph, cadence_rad_s=CADENCE_RAD_S)
    leg = leg_cycle(compiled, kin)
    dt = 2.0 * math.pi / n / kin.cadence_rad_s
    fd = (np.roll(leg.mt_length_m, -1, axis=0) - np.roll(leg.mt_length_m, 1, axis=0)) / (2.0 * dt)
    scale = np.abs(leg.mt_velocity_m_s).max(axis=0)
    assert np.all(np.abs(fd - leg.mt_velocity_m_s).max(axis=0) < 2e-3 * scale)


@pytest.mark.parametrize("route", list(Route))
def test_capacity_bounds_every_activation_pattern(compiled, kin, cap, route):
    rc = cap.routes[route]
    assert np.all(rc.flexor_Nm <= rc.passive_Nm + 1e-9) and np.all(rc.passive_Nm <= rc.extensor_Nm + 1e-9)
    rng = np.random.default_rng(11)
    for _ in range(6):
        act = rng.uniform(0.0, 1.0, (N, len(MUSCLE_NAMES)))
        act[rng.uniform(size=act.shape) < 0.3] = 1.0  # corners of the box too
        act[rng.uniform(size=act.shape) < 0.3] = 0.0
        m = muscle_forces(compiled, cap.leg, act, route=route).moment_Nm.sum(axis=1)
        tol = 1e-6 * np.abs(rc.extensor_Nm).max()
        assert np.all(m <= rc.extensor_Nm + tol) and np.all(m >= rc.flexor_Nm - tol)
    # the bounds are reached: the extensor pattern of each joint gives its extensor capacity
    full = rc.full.moment_Nm
    for j in range(3):
        act = np.where(full[:, :, j] > 0.0, 1.0, 0.0)
        m = muscle_forces(compiled, cap.leg, act, route=route).moment_Nm.sum(axis=1)[:, j]
        np.testing.assert_allclose(m, rc.extensor_Nm[:, j], rtol=1e-9, atol=1e-9)


def test_unweighting_torques_give_zero_pedal_force_in_the_forward_model(compiled, kin, cap):
    from cyclecli.model.dynamics import Workspace, pedal_force
    from cyclecli.model.kinematics import initial_guess, legs_state_at
    from cyclecli.model.layout import Q_PHI_R

    ws = Workspace()
    z, zd, zdd_c, jz, pos, jac, acc_c = ws.arrays()
    z[0, 0], z[0, 1] = initial_guess(kin.crank_angle_rad[0], kin.pedal_angle_rad[0], compiled.geo,
                                     compiled.tx_table, compiled.ty_table)
    rng = np.random.default_rng(5)
    for i in range(N):
        legs_state_at(0, kin.crank_angle_rad[i], kin.pedal_angle_rad[i], kin.cadence_rad_s,
                      kin.pedal_velocity_rad_s[i], compiled.geo, compiled.tx_table, compiled.ty_table,
                      compiled.com_local, z, zd, zdd_c, jz, pos, jac, acc_c)
        qdd = np.zeros(3)
        qdd[Q_PHI_R] = kin.pedal_acceleration_rad_s2[i]
        tau = np.zeros((2, 3))
        tau[0] = cap.leg.unweighting_torque_Nm[i]
        f = pedal_force(0, qdd, compiled.mass, compiled.inertia, 9.80665, tau, jz, zdd_c, jac, acc_c)
        assert np.hypot(*f) < 1e-8 * (1.0 + np.abs(tau).max())
        want = rng.normal(0.0, 150.0, 2)
        tau[0] = cap.leg.torque_for_pedal_force(np.tile(want, (N, 1)))[i]
        np.testing.assert_allclose(pedal_force(0, qdd, compiled.mass, compiled.inertia, 9.80665, tau, jz, zdd_c,
                                               jac, acc_c), want, atol=1e-8)
    # the leg's weight: the unweighting moments are not small (the hip flexes the leg up in the upstroke)
    assert cap.unweighting_Nm[:, 0].min() < -10.0


def test_unweighting_ankle_moment_equals_newton_euler_inverse_dynamics(compiled, cap):
    from cyclecli.inverse.dynamics import leg_inverse_dynamics

    leg = cap.leg
    points = {p: {"pos": leg.point_position_m[:, k], "vel": leg.point_velocity_m_s[:, k],
                  "acc": leg.point_acceleration_m_s2[:, k]} for k, p in enumerate(("hip", "knee", "ankle", "pedal"))}
    idr = leg_inverse_dynamics(points=points, pedal_force_xy_N=np.zeros((N, 2)), segments=compiled.model.segments,
                               gravity_m_s2=9.80665)
    np.testing.assert_allclose(idr.ankle_moment_Nm, cap.unweighting_Nm[:, 2], atol=1e-8)
    # hip: the inverse-dynamics thigh's COM sits on the hip-knee line (~1 cm from the femur's, see
    # tests/test_model_simulate.py); the two routes agree to a few per cent of the peak
    assert np.abs(idr.hip_moment_Nm - cap.unweighting_Nm[:, 0]).max() < 0.1 * np.abs(cap.unweighting_Nm[:, 0]).max()


@pytest.mark.parametrize("route", list(Route))
def test_pedal_lift_is_consistent_and_its_sensitivities_match_finite_differences(compiled, cap, route):
    import dataclasses

    from cyclecli.model.capacity import pedal_lift

    lift = cap.lifts[route]
    rc = cap.routes[route]
    ok = np.isfinite(lift.pedal_force_y_N)
    assert ok.all()
    # the optimum pattern's joint moments produce the optimum pedal force: -M(a) = tau_u + J_P^T F (linear model)
    m = rc.passive_Nm + np.einsum("nm,nmj->nj", lift.activation, rc.full.moment_Nm - rc.passive.moment_Nm)
    f = np.stack([lift.pedal_force_x_N, lift.pedal_force_y_N], axis=-1)
    np.testing.assert_allclose(-m, cap.leg.torque_for_pedal_force(f), atol=1e-6)
    # with the model's nonlinear equilibrium forces the same pattern gives nearly the same Fy
    span = np.ptp(lift.pedal_force_y_N)
    assert np.abs(lift.exact_pedal_force_N[:, 1] - lift.pedal_force_y_N).max() < 0.05 * span
    # finite differences of the bound and passive sensitivities at the late upstroke (samples 27..32 of 36)
    idx = slice(27, 33)
    eps = 1e-3
    for i in (1, 6, 9, 14):  # psoas, vastus lateralis, soleus, tibialis anterior
        full = rc.full.moment_Nm.copy()
        full[:, i] = rc.passive.moment_Nm[:, i] + (1.0 + eps) * (full[:, i] - rc.passive.moment_Nm[:, i])
        stronger = dataclasses.replace(rc, full=dataclasses.replace(rc.full, moment_Nm=full))
        fd = (pedal_lift(compiled, cap.leg, stronger, route=route).pedal_force_y_N - lift.pedal_force_y_N) / eps
        np.testing.assert_allclose(fd[idx], lift.strength_gain_N[idx, i], rtol=1e-3, atol=1e-3)
        pas = rc.passive.moment_Nm.copy()
        pas[:, i] *= 1.0 - eps
        full = rc.full.moment_Nm.copy()
        full[:, i] -= eps * rc.passive.moment_Nm[:, i]  # the active part stays
        weaker = dataclasses.replace(rc, passive_Nm=pas.sum(axis=1),
                                     passive=dataclasses.replace(rc.passive, moment_Nm=pas),
                                     full=dataclasses.replace(rc.full, moment_Nm=full))
        fd = (pedal_lift(compiled, cap.leg, weaker, route=route).pedal_force_y_N - lift.pedal_force_y_N) / eps
        np.testing.assert_allclose(fd[idx], lift.passive_gain_N[idx, i], rtol=1e-3, atol=1e-3)


def test_cycle_kinematics_derivatives():
    th = np.arange(100) * 2.0 * math.pi / 100
    k = cycle_kinematics(th, 0.3 * np.sin(th), cadence_rad_s=2.0)
    np.testing.assert_allclose(k.pedal_velocity_rad_s, 0.6 * np.cos(th), atol=2e-3)
    np.testing.assert_allclose(k.pedal_acceleration_rad_s2, -1.2 * np.sin(th), atol=2e-3)
    with pytest.raises(ValueError):
        cycle_kinematics(th[:-1] ** 2, th[:-1], cadence_rad_s=2.0)


def test_shortfall_ranges_wrap_through_zero():
    deg = np.arange(10) * 36.0
    demand = np.zeros((10, 3))
    ext = np.full((10, 3), 5.0)
    flx = np.full((10, 3), -5.0)
    demand[[0, 1, 9], 0] = [7.0, 6.0, 9.0]  # hip extensor short at 324..36 deg, worst 4 N m at 324
    demand[4, 2] = -6.0  # ankle flexor short at 144
    found = shortfalls(deg, demand, ext, flx, demand="target")
    assert [(s.joint, s.side, s.start_deg, s.end_deg) for s in found] == [("hip", "extensor", 324.0, 36.0),
                                                                           ("ankle", "flexor", 144.0, 144.0)]
    assert found[0].worst_Nm == pytest.approx(4.0) and found[0].worst_at_deg == 324.0
    assert found[1].capacity_Nm == -5.0 and found[1].demand_Nm == -6.0
    assert shortfalls(deg, np.zeros((10, 3)), ext, flx, demand="target") == []


def _targets_asking_too_much(folder):
    """The fixture's targets with the hip moment ten times larger: beyond any rider's capacity somewhere."""
    from fixtures_results import write_targets

    from cyclecli.io.tables import read_table, write_table

    path = write_targets(folder) / "targets.parquet"
    df, meta = read_table(path, kind="targets")
    hip = df["quantity"] == "hip_moment"
    df.loc[hip, "mean"] *= 10.0
    write_table(df, path, **meta)
    return folder


def test_the_stage_writes_tables_figure_and_warns(tmp_path, caplog):
    from cyclecli.io.tables import read_table
    from cyclecli.io.targets import read_targets
    from cyclecli.model.bikefit import BikeFitSource
    from cyclecli.stages.capacity import CapacityConfig, run_capacity, summary_lines

    targets = _targets_asking_too_much(tmp_path / "targets")
    out = tmp_path / "cap"
    with caplog.at_level("WARNING", logger="cyclecli.stages.capacity"):
        result = run_capacity(targets, out_dir=out, config=CapacityConfig(bike_fit=BikeFitSource.MODEL))
    assert sorted(p.name for p in result.paths) == sorted(
        ["capacity.parquet", "capacity.csv", "capacity_muscles.parquet", "capacity_pedal.csv",
         "capacity_shortfalls.csv", "capacity.png", "capacity.pdf"])
    assert all(p.stat().st_size > 0 for p in result.paths)
    t = read_targets(targets)
    np.testing.assert_allclose(result.target_mean_Nm[:, 0], t.curve("hip_moment")[0])
    np.testing.assert_allclose(result.target_sd_Nm[:, 1], t.curve("knee_moment")[1])
    force = np.stack([t.curve("pedal_force_x")[0], t.curve("pedal_force_y")[0]], axis=-1)
    np.testing.assert_allclose(result.pedal_force_moment_Nm, result.capacity.moment_for_pedal_force(force))
    # the tenfold hip moment is beyond the hip capacity: one warning line per range, and a table row
    hip_rows = result.shortfalls[(result.shortfalls["joint"] == "hip") & (result.shortfalls["demand"] == "target")]
    assert len(hip_rows) >= 1 and (hip_rows["worst_Nm"] > 0).all()
    warned = [m for m in (r.getMessage() for r in caplog.records) if m.startswith("hip ") and "target moment" in m]
    assert len(warned) == (hip_rows["route"] == "shortening").sum() >= 1
    lines = summary_lines(result)
    assert any(line.startswith("hip") for line in lines)
    assert any(line.startswith("pedal Fy") for line in lines) == (result.shortfalls["joint"] == "pedal").any()
    df, meta = read_table(out / "capacity.parquet", kind="capacity_joints", schema_version=1)
    assert set(df["joint"]) == set(JOINTS) and len(df) == 3 * 100
    assert meta["parameter_set"] == load_model().tables.muscles.parameter_set.value
    assert np.all(df["flexor_capacity_isometric_Nm"] <= df["extensor_capacity_isometric_Nm"])
    muscles, _ = read_table(out / "capacity_muscles.parquet", kind="capacity_muscles", schema_version=1)
    assert set(muscles["muscle"]) == set(MUSCLE_NAMES)


def test_the_command_does_not_overwrite_finished_work(tmp_path):
    from fixtures_results import write_targets

    from cyclecli.cli.main import cli

    targets = write_targets(tmp_path / "targets")
    out = tmp_path / "cap"
    res = CliRunner().invoke(cli, ["capacity", str(targets), "--out", str(out), "--bike-fit", "model"])
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and (out / "capacity.png").exists()
    before = (out / "capacity.csv").read_bytes()
    again = CliRunner().invoke(cli, ["capacity", str(targets), "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output and len(again.output.strip().splitlines()) == 1
    assert (out / "capacity.csv").read_bytes() == before


@pytest.mark.parametrize("case", ["no_folder", "no_targets_file", "bad_model", "bad_cadence"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, case):
    from fixtures_results import write_targets

    from cyclecli.cli.main import cli

    args = {"no_folder": [str(tmp_path / "nowhere")],
            "no_targets_file": [str(tmp_path)],
            "bad_model": [str(write_targets(tmp_path / "t")), "--model", str(tmp_path / "missing.toml")],
            "bad_cadence": [str(write_targets(tmp_path / "t")), "--cadence-rpm", "0"]}[case]
    out = tmp_path / "cap"
    res = CliRunner().invoke(cli, ["capacity", *args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    assert "Traceback" not in res.output
    assert not out.exists()


def test_the_pipeline_runs_the_capacity_stage_and_skips_it_when_up_to_date(tmp_path):
    from fixtures_results import write_targets

    from cyclecli.cli.main import cli

    write_targets(tmp_path / "targets")
    p = tmp_path / "cap.toml"
    p.write_text('[pipeline]\nname = "cap"\noutput_dir = "out"\n\n[capacity]\ntargets = "targets"\n'
                 'bike_fit = "model"\n')
    first = CliRunner().invoke(cli, ["run", str(p)])
    assert first.exit_code == 0, first.output
    assert "[1/1] capacity: done" in first.output and "moment capacity at 90 rpm" in first.output
    assert (tmp_path / "out" / "capacity" / "capacity.png").exists()
    again = CliRunner().invoke(cli, ["run", str(p)])
    assert again.exit_code == 0 and "up to date, skipped" in again.output
    p.write_text(p.read_text() + "force = true\n")  # set by the pipeline itself
    bad = CliRunner().invoke(cli, ["run", str(p)])
    assert bad.exit_code == 2 and "capacity.force" in bad.output and len(bad.output.strip().splitlines()) == 1


def test_the_python_api_returns_the_written_tables(tmp_path):
    from fixtures_results import write_targets

    from cyclecli import api
    from cyclecli.io.tables import read_table

    out = api.capacity(write_targets(tmp_path / "targets"), out_dir=tmp_path / "cap", bike_fit="model")
    joints, _ = read_table(out.out_dir / "capacity.parquet", kind="capacity_joints")
    muscles, _ = read_table(out.out_dir / "capacity_muscles.parquet", kind="capacity_muscles")
    pd.testing.assert_frame_equal(out.joints, joints, check_dtype=False)
    pd.testing.assert_frame_equal(out.muscles, muscles, check_dtype=False)
    pedal = pd.read_csv(out.out_dir / "capacity_pedal.csv")
    np.testing.assert_allclose(out.pedal.to_numpy(float), pedal.to_numpy(float), rtol=1e-5, atol=1e-9)
    assert len(out.shortfalls) == len(pd.read_csv(out.out_dir / "capacity_shortfalls.csv"))
    with pytest.raises(UserInputError, match="bike_fit"):
        api.capacity(tmp_path / "targets", out_dir=tmp_path / "cap2", bike_fit="saddle")
