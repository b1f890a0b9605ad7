"""Inverse dynamics against the sample-data generator's independent ground truth.

The generator (cyclecli.sampledata) computes its moments from Lagrange's equations on analytic kinematics, an
independent route from this package's Newton-Euler solution. Two checks:

* the core on the TRUE kinematics and pedal force reproduces the true moments to round-off;
* the whole chain ``process`` -> ``inverse-dynamics`` on the noisy raw trials (1 mm marker noise, 2 N force
  noise, 0.1 deg encoder steps) reaches, on the crank-angle grid, per-cycle RMS errors of about 2.5 (hip),
  1.0 (knee), 0.25 (ankle) N m and subject-mean RMS errors of about 1.0, 0.3, 0.07 N m (seed 1998, default
  processing: 9 Hz marker cutoff). The bounds below are those numbers plus ~20 %.

Uses ``sample_data/`` when it holds the truth, else generates the same data set into a temporary folder.
"""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.inverse.anthropometry import LegSegments, SegmentParameters
from cyclecli.inverse.dynamics import leg_inverse_dynamics
from cyclecli.io.tables import read_table
from cyclecli.io.targets import read_id_cycles, read_subject_means, read_targets
from cyclecli.stages.inverse_dynamics import run_inverse_dynamics

TRUTH_POINTS = {"hip": "hip_joint_centre", "knee": "knee", "ankle": "ankle", "pedal": "pedal_spindle"}


@pytest.fixture(scope="module")
def sample(sample_data_dir, tmp_path_factory):
    d = Path(sample_data_dir)
    if not sorted(d.glob("truth/*.truth.parquet")):
        pytest.importorskip("cyclecli.cli.sample_data")
        d = tmp_path_factory.mktemp("sample_data")
        r = CliRunner().invoke(cli, ["sample-data", "--out", str(d)])
        if r.exit_code != 0:
            pytest.skip(f"sample-data failed: {r.output}")
    return d


@pytest.fixture(scope="module")
def pipeline(sample, tmp_path_factory):
    pytest.importorskip("cyclecli.cli.process")
    root = tmp_path_factory.mktemp("sample_pipeline")
    tomls = sorted(p for p in glob.glob(str(sample / "*.toml")) if not p.endswith("_c3d.toml"))
    r = CliRunner().invoke(cli, ["process", *tomls, "--out", str(root / "processed")])
    assert r.exit_code == 0, r.output
    run = run_inverse_dynamics([root / "processed"], out_dir=root / "id")
    return root / "id", run


def _truth_files(sample):
    return sorted(sample.glob("truth/*.truth.parquet"))


def test_core_reproduces_lagrange_truth_on_true_kinematics(sample):
    for f in _truth_files(sample):
        tr, meta = read_table(f, kind="sample_truth")
        seg = LegSegments(**{k: SegmentParameters(**v) for k, v in meta["segments"].items()})
        pts = {k: {"pos": tr[[f"{p}_x_m", f"{p}_y_m"]].to_numpy(), "vel": tr[[f"{p}_vx_m_s", f"{p}_vy_m_s"]].to_numpy(),
                   "acc": tr[[f"{p}_ax_m_s2", f"{p}_ay_m_s2"]].to_numpy()} for k, p in TRUTH_POINTS.items()}
        r = leg_inverse_dynamics(points=pts, pedal_force_xy_N=tr[["pedal_force_x_N", "pedal_force_y_N"]].to_numpy(),
                                 segments=seg)
        for j in ("hip", "knee", "ankle"):
            truth = tr[f"{j}_moment_Nm"].to_numpy()
            assert np.ptp(truth) > 10
            np.testing.assert_allclose(getattr(r, f"{j}_moment_Nm"), truth, atol=1e-9)
            np.testing.assert_allclose(getattr(r, f"{j}_power_W"), tr[f"{j}_power_W"].to_numpy(), atol=1e-8)
        for a in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"):
            np.testing.assert_allclose(getattr(r, f"{a}_rad"), tr[f"{a}_rad"].to_numpy(), atol=1e-12)
        np.testing.assert_allclose(r.segment_energy_J.sum(axis=1), tr["leg_energy_J"].to_numpy(), atol=1e-9)


def _truth_on_grid(tr, starts, n_points):
    from cyclecli.processing.cycles import cut_cycles

    cols = {q: tr[f"{q}_Nm"].to_numpy() for q in ("hip_moment", "knee_moment", "ankle_moment", "crank_torque")}
    tt = cut_cycles(tr["time_s"].to_numpy(), tr["crank_angle_rad"].to_numpy(), cols, n_points=n_points)
    k = np.array([int(np.argmin(np.abs(tt.start_time_s - t0))) for t0 in starts])
    assert np.all(np.abs(tt.start_time_s[k] - starts) < 0.01)  # the same revolutions
    return {q: v[k] for q, v in tt.columns.items()}


PER_CYCLE_RMS_BOUND_NM = {"hip_moment": 3.0, "knee_moment": 1.2, "ankle_moment": 0.30, "crank_torque": 0.25}
SUBJECT_MEAN_RMS_BOUND_NM = {"hip_moment": 1.25, "knee_moment": 0.38, "ankle_moment": 0.09, "crank_torque": 0.075}


def test_process_and_inverse_dynamics_recover_the_true_moments(sample, pipeline):
    out, run = pipeline
    sm = read_subject_means(out)
    err_cycle = {q: [] for q in PER_CYCLE_RMS_BOUND_NM}
    err_mean = {q: [] for q in PER_CYCLE_RMS_BOUND_NM}
    for f in _truth_files(sample):
        tr, meta = read_table(f, kind="sample_truth")
        sid = meta["subject"]["subject_id"]
        df, _ = read_id_cycles(out / f"{meta['trial_id']}.id.parquet")
        acc = df[df.accepted]
        starts = acc.groupby("cycle_index")["cycle_start_time_s"].first().to_numpy()
        truth = _truth_on_grid(tr, starts, run.crank_angle_deg.size)
        for q in err_cycle:
            mine = np.stack([g.sort_values("crank_angle_deg")[f"{q}_Nm"].to_numpy()
                             for _, g in acc.groupby("cycle_index")])
            err_cycle[q].append(mine - truth[q])
            s = sm[(sm.subject_id == sid) & (sm.quantity == q)].sort_values("crank_angle_deg")["mean"].to_numpy()
            err_mean[q].append(s - truth[q].mean(axis=0))
    for q in err_cycle:
        rms_c = float(np.sqrt(np.mean(np.concatenate(err_cycle[q]) ** 2)))
        rms_m = float(np.sqrt(np.mean(np.stack(err_mean[q]) ** 2)))
        assert rms_c < PER_CYCLE_RMS_BOUND_NM[q], (q, rms_c)
        assert rms_m < SUBJECT_MEAN_RMS_BOUND_NM[q], (q, rms_m)


def test_sample_targets_are_complete(pipeline):
    out, run = pipeline
    tg = read_targets(out)
    assert tg.n_subjects == 6 and tg.mean.shape == (7, 100)
    assert tg.emg is not None and "SOL" in tg.emg.groups
    # downstroke: the crank torque peaks in the first half of the revolution and is positive on average
    i = tg.quantities.index("crank_torque")
    assert 45 < tg.crank_angle_deg[np.argmax(tg.mean[i])] < 135 and tg.mean[i].mean() > 5
    assert all(acc >= 10 for acc, _ in run.cycles.values())


def test_bike_fit_in_the_targets_is_the_riders_true_fit(sample, pipeline):
    """targets.parquet's bike_fit (hip joint centre from the ASIS marker, crank-spindle marker) against the
    generator's true hip joint centre and crank spindle: within 0.5 mm for every rider."""
    out, _ = pipeline
    fit = read_targets(out).bike_fit
    assert fit is not None and len(fit["subjects"]) == len(_truth_files(sample))
    for p in _truth_files(sample):
        df, _ = read_table(p)
        sid = p.name.split("_")[0]
        true_x = float(np.mean(df["hip_joint_centre_x_m"] - df["crank_spindle_x_m"]))
        true_y = float(np.mean(df["hip_joint_centre_y_m"] - df["crank_spindle_y_m"]))
        got = fit["subjects"][sid]
        assert got["crank_centre_from"] == "crank_spindle marker"
        assert abs(got["hip_x_m"] - true_x) < 5e-4 and abs(got["hip_y_m"] - true_y) < 5e-4
    assert fit["hip_x_m"] == pytest.approx(np.mean([s["hip_x_m"] for s in fit["subjects"].values()]))
