"""The inverse-dynamics stage on synthetic processed trials of an exactly known five-bar-linkage motion.

``make_trial`` writes a processed trial (docs/design.md section 2) of a rigid leg whose foot is clipped to the
pedal: crank at about 90 rpm with a speed fluctuation, pedal angle a smooth function of crank angle, knee from
the two-link closure hip -> knee -> ankle. Positions are closed-form; velocities and accelerations are central
differences of them (errors ~1e-8 m/s, 1e-5 m/s^2).
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pytest
from scipy import integrate, optimize

from cyclecli import conventions as cv
from cyclecli.errors import UserInputError
from cyclecli.inverse.anthropometry import dempster_leg
from cyclecli.inverse.dynamics import leg_inverse_dynamics
from cyclecli.io.tables import read_table, write_table
from cyclecli.io.targets import (
    read_id_cycles,
    read_id_timeseries,
    read_subject_means,
    read_targets,
)
from cyclecli.processing.cycles import cut_cycles
from cyclecli.stages.inverse_dynamics import InverseDynamicsConfig, run_inverse_dynamics

L1, L2, L3 = 0.42, 0.43, 0.12
CRANK = 0.17
HIP = np.array([-0.20, 0.70])
W = 2 * np.pi * 1.5
FOOT_OFFSET = np.deg2rad(-20.0)  # angle of ankle -> spindle relative to the pedal platform

EMG_CSV = """group,onset_deg,onset_sd_deg,offset_deg,offset_sd_deg,status,source
GMAX,340,15,130,15,ESTIMATE,test
SOL,350,,132,,QUOTED,Neptune & Hull 1998
TA,270,25,80,25,ESTIMATE,test
"""


def crank_angle(t):
    return W * t + 0.05 * np.sin(W * t) + 0.3


def crank_rate(t):
    return W + 0.05 * W * np.cos(W * t)


def pedal_angle(th):
    return 0.2 * np.sin(th + 0.5)


def positions(t):
    th = crank_angle(t)
    pedal = cv.pedal_spindle_position(th, crank_length_m=CRANK)
    phi = pedal_angle(th) + FOOT_OFFSET
    ankle = pedal - L3 * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    d = ankle - HIP
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    e = d / dist
    n = np.concatenate([-e[:, 1:], e[:, :1]], axis=-1)
    a = (L1**2 - L2**2 + dist**2) / (2 * dist)
    knee = HIP + a * e + np.sqrt(L1**2 - a**2) * n
    hip = np.broadcast_to(HIP, pedal.shape).copy()
    return {"hip": hip, "knee": knee, "ankle": ankle, "pedal": pedal}


def point_kinematics(t, h=1e-4):
    p0, pp, pm = positions(t), positions(t + h), positions(t - h)
    return {k: {"pos": p0[k], "vel": (pp[k] - pm[k]) / (2 * h), "acc": (pp[k] - 2 * p0[k] + pm[k]) / h**2}
            for k in p0}


def pedal_force(t, scale):
    th = crank_angle(t)
    return np.stack([scale * 60 * np.cos(th), -scale * (200 + 250 * np.sin(th))], axis=-1)


def crank_power(t, scale):
    f = pedal_force(np.atleast_1d(t), scale)
    return cv.crank_torque(f, crank_angle_rad=crank_angle(np.atleast_1d(t)), crank_length_m=CRANK) * crank_rate(t)


NAMES = {"hip": "hip_joint_centre", "knee": "lateral_epicondyle", "ankle": "lateral_malleolus",
         "pedal": "pedal_spindle"}


def make_trial(folder, *, subject_id="S01", trial_id=None, mass_kg=70.0, height_m=1.78, scale=1.0, seconds=4.2,
               rate_hz=240.0, n_points=100, reject=(), subject_overrides=None, schema_version=1, kind_ts=None):
    """Write <trial>.timeseries.parquet and <trial>.cycles.parquet; returns the timeseries path."""
    trial_id = trial_id or f"{subject_id}_T1"
    t = np.arange(0, seconds, 1 / rate_hz)
    pts = point_kinematics(t)
    th = crank_angle(t)
    f = pedal_force(t, scale)
    phi = pedal_angle(th)
    cols = {"time_s": t, "crank_angle_rad": th, "crank_angular_velocity_rad_s": crank_rate(t),
            "pedal_angle_rad": phi, "pedal_force_x_N": f[:, 0], "pedal_force_y_N": f[:, 1]}
    ft = cv.global_to_pedal(f, pedal_angle_rad=phi)
    cols["pedal_force_tangential_N"], cols["pedal_force_normal_N"] = ft[:, 0], ft[:, 1]
    for k, prefix in NAMES.items():
        for q, suffix in (("pos", ("x_m", "y_m")), ("vel", ("vx_m_s", "vy_m_s")), ("acc", ("ax_m_s2", "ay_m_s2"))):
            cols[f"{prefix}_{suffix[0]}"] = pts[k][q][:, 0]
            cols[f"{prefix}_{suffix[1]}"] = pts[k][q][:, 1]
    table = cut_cycles(t, th, cols, n_points=n_points)
    ts = pd.DataFrame(cols)
    ts["cycle_index"] = table.frame_cycle_index
    rows = []
    for c in range(table.n_cycles):
        t0, t1 = table.start_time_s[c], table.end_time_s[c]
        work = integrate.quad(lambda x: crank_power(x, scale)[0], t0, t1, epsabs=1e-10, limit=200)[0]
        d = {"cycle_index": c, "crank_angle_deg": table.crank_angle_deg, "accepted": c not in reject,
             "cadence_rpm": table.cadence_rpm[c], "mean_power_W": work / (t1 - t0)}
        d.update({k: v[c] for k, v in table.columns.items()})
        rows.append(pd.DataFrame(d))
    cyc = pd.concat(rows, ignore_index=True)
    subject = {"subject_id": subject_id, "trial_id": trial_id, "height_m": height_m, "mass_kg": mass_kg,
               "crank_length_m": CRANK, "side": "right"}
    subject.update(subject_overrides or {})
    subject = {k: v for k, v in subject.items() if v is not None}
    meta = {"subject": subject, "parameters": {}, "provenance": {}, "n_cycles": table.n_cycles,
            "n_accepted": table.n_cycles - len(reject)}
    ts_path = folder / f"{trial_id}.timeseries.parquet"
    write_table(ts, ts_path, kind=kind_ts or "processed_timeseries", schema_version=schema_version, **meta)
    write_table(cyc, folder / f"{trial_id}.cycles.parquet", kind="processed_cycles", schema_version=schema_version,
                **meta)
    return ts_path


def emg_file(tmp_path, text=EMG_CSV):
    p = tmp_path / "emg.csv"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """Three subjects (S02 with two trials) and the stage's outputs."""
    root = tmp_path_factory.mktemp("cohort")
    proc = root / "processed"
    proc.mkdir()
    make_trial(proc, subject_id="S01", mass_kg=65.0, scale=0.9)
    make_trial(proc, subject_id="S02", mass_kg=72.0, scale=1.0, reject=(1,))
    make_trial(proc, subject_id="S02", trial_id="S02_T2", mass_kg=72.0, scale=1.05)
    make_trial(proc, subject_id="S03", mass_kg=80.0, scale=1.2)
    out = root / "out"
    run = run_inverse_dynamics([proc], out_dir=out, config=InverseDynamicsConfig(emg_timing=emg_file(root)))
    return proc, out, run


def test_outputs_and_targets_reader(cohort):
    proc, out, run = cohort
    names = sorted(p.name for p in out.iterdir())
    trials = ("S01_T1", "S02_T1", "S02_T2", "S03_T1")
    assert names == sorted([f"{t}.id.parquet" for t in trials] + [f"{t}.id_timeseries.parquet" for t in trials]
                           + ["subject_means.parquet", "targets.parquet", "emg_targets.parquet"])
    tg = read_targets(out)
    assert tg.mean.shape == tg.sd.shape == (7, 100)
    assert tg.quantities == cv.TRACKED_QUANTITIES
    np.testing.assert_allclose(tg.crank_angle_deg, 3.6 * np.arange(100))
    assert tg.n_subjects == 3 and tg.subjects == ("S01", "S02", "S03")
    assert np.all(tg.sd > 0)
    assert tg.emg.groups == ("GMAX", "SOL", "TA") and np.isnan(tg.emg.onset_sd_deg[1])
    assert read_targets(out / "targets.parquet").mean.tobytes() == tg.mean.tobytes()
    # the bike fit: every synthetic rider sits with the hip at HIP from a crank centre at the origin (no
    # crank-spindle marker in these trials: the centre comes from the pedal spindle and the crank angle)
    fit = tg.bike_fit
    assert fit["hip_x_m"] == pytest.approx(HIP[0], abs=1e-9) and fit["hip_y_m"] == pytest.approx(HIP[1], abs=1e-9)
    assert fit["crank_length_m"] == CRANK and sorted(fit["subjects"]) == ["S01", "S02", "S03"]
    assert fit["subjects"]["S02"]["crank_centre_from"] == "pedal spindle and crank angle"
    # S02: 2 trials, one cycle rejected
    acc, total = run.cycles["S02"]
    assert total == acc + 1 and acc >= 8
    # segment lengths from markers equal the rigid lengths of the generator
    for s in ("S01", "S02", "S03"):
        np.testing.assert_allclose([run.segment_lengths_m[s][k] for k in ("thigh", "shank", "foot")], [L1, L2, L3],
                                   rtol=1e-12)


def test_group_mean_and_sd_from_subject_means(cohort):
    """targets = mean and SD (ddof=1) over subjects of the per-subject cycle means (checked with pandas)."""
    _, out, _ = cohort
    sm = read_subject_means(out)
    tg = read_targets(out)
    for i, q in enumerate(cv.TRACKED_QUANTITIES):
        piv = sm[sm.quantity == q].pivot(index="crank_angle_deg", columns="subject_id", values="mean")
        np.testing.assert_allclose(tg.mean[i], piv.mean(axis=1).to_numpy(), rtol=1e-12, atol=1e-12)
        sd = np.maximum(piv.std(axis=1, ddof=1).to_numpy(), tg.sd_floor[q])
        np.testing.assert_allclose(tg.sd[i], sd, rtol=1e-12, atol=1e-12)
    # subject mean = mean of that subject's accepted cycles in the id tables
    frames = pd.concat([read_id_cycles(p)[0] for p in sorted(out.glob("S02_*.id.parquet"))])
    acc = frames[frames.accepted]
    by = acc.groupby("crank_angle_deg")["knee_moment_Nm"].mean().to_numpy()
    s02 = sm[(sm.subject_id == "S02") & (sm.quantity == "knee_moment")].sort_values("crank_angle_deg")
    np.testing.assert_allclose(s02["mean"].to_numpy(), by, rtol=1e-12)
    assert int(s02["n_cycles"].iloc[0]) == acc["cycle_index"].groupby(acc["trial_id"]).nunique().sum()


def test_crank_torque_cycle_mean_equals_mean_power_over_mean_angular_velocity(cohort):
    """Crank-angle average of the torque = (time-mean power) / (time-mean angular velocity), per cycle; the
    mean power is a time integral of T * omega (scipy quad) made by the generator, an independent route."""
    _, out, _ = cohort
    df, _ = read_id_cycles(out / "S03_T1.id.parquet")
    for _c, g in df.groupby("cycle_index"):
        omega_mean = 2 * np.pi * g["cadence_rpm"].iloc[0] / 60.0
        expected = g["mean_power_W"].iloc[0] / omega_mean
        assert g["crank_torque_Nm"].mean() == pytest.approx(expected, rel=1e-6)
        assert expected > 20  # a real load: ~ 250 W at 90 rpm


def test_grid_moments_equal_direct_evaluation_at_grid_times(cohort):
    """Per-frame ID then resampling on the crank-angle grid = ID evaluated at the exact grid times."""
    _, out, run = cohort
    df, _ = read_id_cycles(out / "S01_T1.id.parquet")
    seg = dempster_leg(body_mass_kg=65.0, thigh_length_m=L1, shank_length_m=L2, foot_length_m=L3)
    g = df[df.cycle_index == 2]
    th0 = crank_angle(np.array([0.0]))[0]
    rev = np.ceil(th0 / (2 * np.pi)) + 2
    targets = 2 * np.pi * rev + np.deg2rad(g["crank_angle_deg"].to_numpy())
    tg = np.array([optimize.brentq(lambda x, a=a: crank_angle(np.array([x]))[0] - a, 0, 10, xtol=1e-14)
                   for a in targets])
    r = leg_inverse_dynamics(points=point_kinematics(tg), pedal_force_xy_N=pedal_force(tg, 0.9), segments=seg)
    for j in ("hip", "knee", "ankle"):
        direct = getattr(r, f"{j}_moment_Nm")
        np.testing.assert_allclose(g[f"{j}_moment_Nm"].to_numpy(), direct, atol=2e-3)
        assert np.ptp(direct) > 10
    np.testing.assert_allclose(g["knee_flexion_deg"].to_numpy(), np.rad2deg(r.knee_flexion_rad), atol=1e-4)
    np.testing.assert_allclose(g["pedal_angle_deg"].to_numpy(), np.rad2deg(pedal_angle(targets)), atol=1e-4)


def test_power_balance_on_the_grid(cohort):
    """Joint powers = pedal power + dE/dt on every grid sample (the pelvis is fixed: no hip-force power)."""
    _, out, _ = cohort
    df, _ = read_id_cycles(out / "S02_T2.id.parquet")
    lhs = df["joint_power_W"] + df["hip_force_power_W"]
    rhs = df["pedal_power_W"] + df["leg_energy_rate_W"]
    assert np.max(np.abs(df["joint_power_W"])) > 100
    np.testing.assert_allclose(lhs, rhs, atol=1e-3)
    np.testing.assert_allclose(df["hip_force_power_W"], 0.0, atol=1e-9)


def test_per_frame_table_power_balance_and_angles(cohort):
    """Per frame: joint powers = pedal power + dE/dt, with dE/dt a finite difference of the stored segment
    energies (independent of the analytic rate); joint angles from the generator's closed-form geometry."""
    _, out, _ = cohort
    df, _ = read_id_timeseries(out / "S01_T1.id_timeseries.parquet")
    t = df["time_s"].to_numpy()
    energy = df[["thigh_energy_J", "shank_energy_J", "foot_energy_J"]].sum(axis=1).to_numpy()
    de = np.gradient(energy, t)
    lhs = df["joint_power_W"].to_numpy()
    rhs = df["pedal_power_W"].to_numpy() + de
    peak = np.max(np.abs(lhs))
    # second-order central difference at 240 Hz: error ~ dt^2/6 d3E/dt3, well under 1 % of the peak power
    np.testing.assert_allclose(lhs[2:-2], rhs[2:-2], atol=0.01 * peak)
    p = positions(t)
    knee = np.arctan2(*(p["knee"] - p["hip"]).T[::-1]) - np.arctan2(*(p["ankle"] - p["knee"]).T[::-1])
    np.testing.assert_allclose(np.deg2rad(df["knee_flexion_deg"]), np.mod(knee + np.pi, 2 * np.pi) - np.pi,
                               atol=1e-12)
    assert set(df["cycle_index"]) >= {-1, 0, 1}


# ------------------------------------------------------------------------------------------------ bad input


def test_non_finite_processed_values(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    ts = make_trial(p, seconds=2.5)
    df, meta = read_table(ts)
    df.loc[20, "lateral_malleolus_ax_m_s2"] = np.nan
    write_table(df, ts, kind="processed_timeseries", schema_version=1,
                **{k: v for k, v in meta.items() if k not in ("kind", "schema_version", "cyclecli_version", "units")})
    with pytest.raises(UserInputError, match="non-finite") as exc:
        _run(p, tmp_path)
    assert exc.value.key == "lateral_malleolus_ax_m_s2"
    assert _no_output(tmp_path)


def _run(folder, tmp_path, *, sd_floor=None):
    floors = tuple(f"{q}={v!r}" for q, v in (sd_floor or {}).items())
    return run_inverse_dynamics([folder], out_dir=tmp_path / "out",
                                config=InverseDynamicsConfig(emg_timing=emg_file(tmp_path), sd_floor=floors))


def _no_output(tmp_path):
    out = tmp_path / "out"
    return not out.exists() or not any(out.iterdir())


def test_not_a_processed_file(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, seconds=2.5, kind_ts="targets")
    with pytest.raises(UserInputError, match="expected a 'processed_timeseries' table"):
        _run(p, tmp_path)
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(UserInputError, match="not a processed trial"):
        run_inverse_dynamics([tmp_path / "x.csv"], out_dir=tmp_path / "out",
                             config=InverseDynamicsConfig(emg_timing=emg_file(tmp_path)))
    assert _no_output(tmp_path)


def test_older_schema_version(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, seconds=2.5, schema_version=0)
    with pytest.raises(UserInputError, match="schema version 0"):
        _run(p, tmp_path)
    assert _no_output(tmp_path)


@pytest.mark.parametrize("key", ["mass_kg", "height_m"])
def test_subject_missing_mass_or_height(tmp_path, key):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, seconds=2.5, subject_overrides={key: None})
    with pytest.raises(UserInputError) as exc:
        _run(p, tmp_path)
    assert exc.value.key == f"subject.{key}" and "timeseries.parquet" in str(exc.value)
    assert _no_output(tmp_path)


def test_fewer_than_two_accepted_cycles(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, subject_id="S01", seconds=2.5)
    make_trial(p, subject_id="S02", seconds=2.5, reject=(0,))  # 2 whole cycles, 1 rejected
    with pytest.raises(UserInputError, match="subject S02 has 1 accepted cycle"):
        _run(p, tmp_path)
    assert _no_output(tmp_path)


def test_mixed_crank_angle_grids(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, subject_id="S01", seconds=2.5)
    make_trial(p, subject_id="S02", seconds=2.5, n_points=72)
    with pytest.raises(UserInputError, match="mixed crank-angle grids"):
        _run(p, tmp_path)
    assert _no_output(tmp_path)


def test_zero_sd_is_floored_with_a_warning(tmp_path, caplog):
    """Two identical subjects: zero between-subject SD -> floored to the documented minimum, warned."""
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, subject_id="S01", seconds=2.5)
    make_trial(p, subject_id="S02", seconds=2.5)
    with caplog.at_level(logging.WARNING, logger="cyclecli"):
        run = _run(p, tmp_path, sd_floor={"pedal_angle": 0.8})
    assert "SD of pedal_force_x is below its floor" in caplog.text
    tg = read_targets(tmp_path / "out")
    np.testing.assert_allclose(tg.sd[0], 1.0)          # 1 N
    np.testing.assert_allclose(tg.sd[2], 0.8)          # user floor, deg
    np.testing.assert_allclose(tg.sd[4:], 0.5)         # 0.5 N m
    assert run.n_floored["hip_moment"] == 100
    _, meta = read_table(tmp_path / "out" / "targets.parquet", kind="targets")
    assert meta["sd_floor"]["pedal_angle"] == pytest.approx(0.8)
    assert meta["sd_floor"]["crank_torque"] == pytest.approx(0.5)


def test_targets_file_with_zero_sd_is_floored_on_read(tmp_path, caplog):
    grid = 3.6 * np.arange(100)
    rows = [pd.DataFrame({"quantity": q, "crank_angle_deg": grid, "mean": 1.0, "sd": 0.0, "n_subjects": 6,
                          "units": cv.QUANTITY_UNITS[q]}) for q in cv.TRACKED_QUANTITIES]
    write_table(pd.concat(rows), tmp_path / "targets.parquet", kind="targets", schema_version=1)
    with caplog.at_level(logging.WARNING, logger="cyclecli"):
        tg = read_targets(tmp_path)
    assert "below its floor" in caplog.text
    assert np.all(tg.sd[2] == 0.5) and np.all(tg.sd[0] == 1.0) and tg.emg is None


def test_bad_emg_timing(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    make_trial(p, seconds=2.5)
    bad = EMG_CSV.replace("TA,270", "XYZ,270")
    with pytest.raises(UserInputError, match="unknown group 'XYZ'") as exc:
        run_inverse_dynamics([p], out_dir=tmp_path / "out",
                             config=InverseDynamicsConfig(emg_timing=emg_file(tmp_path, bad)))
    assert exc.value.key == "group"
    with pytest.raises(UserInputError, match="crank angle must lie in") as exc:
        run_inverse_dynamics([p], out_dir=tmp_path / "out", config=InverseDynamicsConfig(
            emg_timing=emg_file(tmp_path, EMG_CSV.replace("340,15", "400,15"))))
    assert exc.value.key == "onset_deg"
    with pytest.raises(UserInputError) as exc:
        run_inverse_dynamics([p], out_dir=tmp_path / "out", config=InverseDynamicsConfig(
            emg_timing=emg_file(tmp_path, EMG_CSV.replace("status", "state"))))
    assert exc.value.key == "status"
    assert _no_output(tmp_path)


def test_missing_partner_inconsistent_subject_and_edited_cycles(tmp_path):
    p = tmp_path / "proc"
    p.mkdir()
    ts = make_trial(p, subject_id="S01", seconds=2.5)
    (p / "S01_T1.cycles.parquet").rename(tmp_path / "moved.parquet")
    with pytest.raises(UserInputError, match="needs both") as exc:
        _run(p, tmp_path)
    assert exc.value.path.endswith("S01_T1.cycles.parquet")
    (tmp_path / "moved.parquet").rename(p / "S01_T1.cycles.parquet")

    make_trial(p, subject_id="S01", trial_id="S01_T2", seconds=2.5, mass_kg=75.0)
    with pytest.raises(UserInputError, match="subject S01: mass_kg") as exc:
        _run(p, tmp_path)
    assert exc.value.key == "subject.mass_kg"
    (p / "S01_T2.timeseries.parquet").unlink()
    (p / "S01_T2.cycles.parquet").unlink()

    df, meta = read_table(ts)
    df["cycle_index"] = np.where(df["cycle_index"] >= 0, df["cycle_index"] + 1, -1)
    write_table(df, ts, kind="processed_timeseries", schema_version=1,
                **{k: v for k, v in meta.items() if k not in ("kind", "schema_version", "cyclecli_version", "units")})
    with pytest.raises(UserInputError, match="cycle_index") as exc:
        _run(p, tmp_path)
    assert _no_output(tmp_path)


def test_cycles_file_of_another_trial(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    make_trial(a, subject_id="S01", seconds=2.5)
    make_trial(b, subject_id="S02", trial_id="S01_T1", seconds=2.5)  # same file names, another subject
    (b / "S01_T1.cycles.parquet").replace(a / "S01_T1.cycles.parquet")
    with pytest.raises(UserInputError, match="cycles file belongs to"):
        _run(a, tmp_path)
