"""The synthetic sample data set: determinism, file formats (docs/design.md section 1), realistic pedaling,
the shipped sample_data/ folder, and the CLI."""

from __future__ import annotations

import csv
import logging
import tomllib
import warnings

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.integrate import trapezoid  # numpy.trapezoid needs numpy >= 2.0

from cyclecli.cli.main import cli
from cyclecli.conventions import MARKERS, crank_torque, pedal_to_global
from cyclecli.io.tables import read_table
from cyclecli.processing.hip import hip_joint_centre_from_asis
from cyclecli.sampledata.cohort import draw_cohort
from cyclecli.sampledata.writer import DEFAULT_SEED, TRUTH_KIND, emg_timing_text, generate_sample_data

EMG_GROUPS = ("GMAX", "VAS", "RF", "HAMS", "GAS", "SOL", "TA")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A full default data set (six riders, 10 s) generated into a temporary folder."""
    out = tmp_path_factory.mktemp("sample")
    generate_sample_data(out, seed=DEFAULT_SEED)
    return out


def _analog(folder, tid):
    return pd.read_csv(folder / f"{tid}.analog.csv")


def _cycle_means(df, crank_length_m):
    """Mean cadence and right-leg power over the whole revolutions of a raw analog table (from the files only)."""
    t = df["time_s"].to_numpy()
    th = np.unwrap(np.deg2rad(df["crank_angle"].to_numpy()))
    phi = np.deg2rad(df["pedal_angle"].to_numpy())
    f = pedal_to_global(df["pedal_force_tangential"].to_numpy(), df["pedal_force_normal"].to_numpy(),
                        pedal_angle_rad=phi)
    torque = crank_torque(f, crank_angle_rad=th, crank_length_m=crank_length_m)
    n_rev = int(np.floor((th[-1] - th[0]) / (2 * np.pi)))
    keep = (th - th[0]) <= n_rev * 2 * np.pi
    idx = np.flatnonzero(keep)
    i0, i1 = idx[0], idx[-1]
    cadence = (th[i1] - th[i0]) / (t[i1] - t[i0]) * 60 / (2 * np.pi)
    work = trapezoid(torque[i0:i1 + 1], th[i0:i1 + 1])        # crank work = integral of T d(theta)
    return cadence, work / (t[i1] - t[i0])


def test_cohort_has_the_papers_demographics():
    riders = draw_cohort(np.random.default_rng(11))
    h = np.array([r.height_m for r in riders])
    m = np.array([r.mass_kg for r in riders])
    a = np.array([r.age_yr for r in riders])
    assert len(riders) == 6
    for x, mean, sd in ((h, 1.79, 0.07), (m, 68.8, 7.6), (a, 22.2, 2.7)):
        assert x.mean() == pytest.approx(mean, abs=1e-12)
        assert x.std(ddof=1) == pytest.approx(sd, abs=1e-12)
    for r in riders:
        assert r.thigh_length_m / r.height_m == pytest.approx(0.220, rel=0.07)
        assert r.shank_length_m / r.height_m == pytest.approx(0.239, rel=0.07)
        assert 0.13 < r.foot_length_m < 0.18
        assert r.crank_length_m == 0.170


def test_generator_is_deterministic_for_a_seed(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d, seed in ((a, 5), (b, 5), (c, 6)):
        generate_sample_data(d, seed=seed, n_subjects=2, duration_s=3.0)
    names = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in names:
        if rel.suffix == ".parquet":
            ta, tb = read_table(a / rel)[0], read_table(b / rel)[0]
            pd.testing.assert_frame_equal(ta, tb)
        else:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert (a / "S01_T1.video.csv").read_bytes() != (c / "S01_T1.video.csv").read_bytes()


def test_trial_files_follow_the_design_contract(generated):
    doc = tomllib.loads((generated / "S01_T1.toml").read_text())
    assert set(doc) == {"trial", "files", "markers", "analog", "units"}
    tr = doc["trial"]
    assert tr["side"] == "right" and tr["video_rate_hz"] == 60.0 and tr["analog_rate_hz"] == 100.0
    assert set(tr) == {"subject_id", "trial_id", "side", "height_m", "mass_kg", "crank_length_m",
                       "target_cadence_rpm", "target_power_W", "video_rate_hz", "analog_rate_hz"}
    assert set(doc["markers"]) == set(MARKERS)
    video = pd.read_csv(generated / doc["files"]["video"])
    analog = pd.read_csv(generated / doc["files"]["analog"])
    assert list(video.columns) == ["time_s"] + [f"{doc['markers'][m]}_{ax}" for m in MARKERS for ax in "xy"]
    assert list(analog.columns) == ["time_s", *doc["analog"].values()]
    assert len(video) == 600 and len(analog) == 1000
    np.testing.assert_allclose(np.diff(video["time_s"]), 1 / 60, atol=1e-6)
    np.testing.assert_allclose(np.diff(analog["time_s"]), 1 / 100, atol=1e-6)
    assert analog["crank_angle"].between(0.0, 360.0, inclusive="left").all()
    # encoder quantisation 0.1 deg
    np.testing.assert_allclose(analog["pedal_angle"] * 10, np.round(analog["pedal_angle"] * 10), atol=1e-6)
    c3d_doc = tomllib.loads((generated / "c3d" / "S01_T1_c3d.toml").read_text())
    assert set(c3d_doc["files"]) == {"c3d"} and c3d_doc["units"]["markers"] == "mm"
    assert c3d_doc["trial"]["trial_id"] == "S01_T1"


def test_c3d_carries_the_same_analogs_and_markers_at_100_hz(generated):
    """Neptune & Hull (1998): encoder and pedal force data at 100 Hz, in every variant; the C3D video at 100 Hz
    (an integer analog/video ratio); its markers are the same trajectories with their own 1 mm noise."""
    ezc3d = pytest.importorskip("ezc3d")
    doc = tomllib.loads((generated / "c3d" / "S01_T1_c3d.toml").read_text())
    c = ezc3d.c3d(str(generated / "c3d" / doc["files"]["c3d"]))
    labels = c["parameters"]["POINT"]["LABELS"]["value"]
    assert list(labels) == [doc["markers"][m] for m in MARKERS]
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == doc["trial"]["video_rate_hz"] == 100.0
    assert c["parameters"]["ANALOG"]["RATE"]["value"][0] == doc["trial"]["analog_rate_hz"] == 100.0
    assert list(c["parameters"]["ANALOG"]["LABELS"]["value"]) == list(doc["analog"].values())
    # the analogs are those of the CSV variant, sample for sample (the CSV rounds to 0.01, C3D stores float32)
    analog = _analog(generated, "S01_T1")
    an = c["data"]["analogs"][0]
    assert an.shape == (4, 1000) and len(analog) == 1000
    for k, ch in enumerate(doc["analog"].values()):
        np.testing.assert_allclose(an[k], analog[ch], rtol=0, atol=5.1e-3)
    # markers: the CSV's 60 Hz trajectories, interpolated to 100 Hz, within the two noises (1 mm each)
    video = pd.read_csv(generated / "S01_T1.video.csv")
    pts = c["data"]["points"]
    t100 = np.arange(pts.shape[2]) / 100.0
    inside = t100 <= video["time_s"].iloc[-1]
    for i, m in enumerate(MARKERS):
        for j, ax in enumerate("xy"):
            csv_at_100 = np.interp(t100[inside], video["time_s"], video[f"{m}_{ax}"])
            d = pts[j, i, inside] / 1000.0 - csv_at_100
            assert abs(d.mean()) < 3e-4 and 0.8e-3 < d.std() < 2.5e-3, (m, ax, d.mean(), d.std())


def test_cadence_and_power_from_the_raw_files(generated):
    for k in range(1, 7):
        tid = f"S0{k}_T1"
        meta = tomllib.loads((generated / f"{tid}.toml").read_text())["trial"]
        cadence, power = _cycle_means(_analog(generated, tid), meta["crank_length_m"])
        assert 89.0 < cadence < 91.0, (tid, cadence)
        assert 100.0 < power < 125.0, (tid, power)


def test_pedaling_looks_like_published_pedaling(generated):
    """Cohort-mean curves against the published shapes (reference/pedaling: Kautz 1991, estimates for 90 rpm)."""
    grid = np.arange(0, 360, 5.0)
    curves = {}
    for k in range(1, 7):
        tr, _ = read_table(generated / "truth" / f"S0{k}_T1.truth.parquet", kind=TRUTH_KIND)
        th = tr["crank_angle_rad"].to_numpy()
        revs = np.arange(np.ceil(th[0] / (2 * np.pi)), np.floor(th[-1] / (2 * np.pi)))
        for col in ("pedal_force_normal_N", "pedal_force_x_N", "pedal_angle_rad", "crank_torque_Nm",
                    "hip_moment_Nm", "knee_moment_Nm", "ankle_moment_Nm", "knee_flexion_rad"):
            v = tr[col].to_numpy()
            curves.setdefault(col, []).append(
                np.mean([np.interp(2 * np.pi * r + np.deg2rad(grid), th, v) for r in revs], axis=0))
    mean = {c: np.mean(v, axis=0) for c, v in curves.items()}
    fn = mean["pedal_force_normal_N"]
    assert 70 <= grid[fn.argmin()] <= 110 and -330 < fn.min() < -230
    assert fn[(grid >= 200) & (grid <= 340)].max() < 30                       # small pull or unloading
    assert mean["pedal_force_x_N"][(grid >= 30) & (grid <= 120)].min() > 0    # forward in the downstroke
    phi = np.rad2deg(mean["pedal_angle_rad"])
    assert 5 < phi[grid == 100][0] < 15 and -30 < phi[grid == 280][0] < -18
    torque = mean["crank_torque_Nm"]
    assert 35 < torque.max() < 50 and -12 < torque.min() < -3
    assert 40 < mean["hip_moment_Nm"].max() < 70 and 25 < mean["ankle_moment_Nm"].max() < 50
    assert 25 < mean["knee_moment_Nm"].max() < 40 and -40 < mean["knee_moment_Nm"].min() < -15
    knee = np.rad2deg(mean["knee_flexion_rad"])
    assert 25 < knee.min() < 40 and 100 < knee.max() < 125
    sd_fn = np.std(curves["pedal_force_normal_N"], axis=0, ddof=1)
    assert 10 < sd_fn.mean() < 60                                              # Kautz 1991 SDs: 35-97 N


def test_truth_metadata_and_hip_centre_recovery(generated):
    tr, meta = read_table(generated / "truth" / "S02_T1.truth.parquet", kind=TRUTH_KIND, schema_version=1)
    subj = meta["subject"]
    for key in ("thigh_length_m", "shank_length_m", "foot_length_m"):
        assert key in subj
    assert set(meta["segments"]) == {"thigh", "shank", "foot"}
    assert meta["segments"]["foot"]["length_m"] == pytest.approx(subj["foot_length_m"])
    assert "thigh_length_m" not in (generated / "S02_T1.toml").read_text()
    video = pd.read_csv(generated / "S02_T1.video.csv")
    asis = video[["asis_x", "asis_y"]].to_numpy()
    hjc = hip_joint_centre_from_asis(asis, height_m=subj["height_m"])
    err = hjc - tr[["hip_joint_centre_x_m", "hip_joint_centre_y_m"]].to_numpy()
    assert np.abs(err.mean(axis=0)).max() < 2e-4 and 5e-4 < err.std() < 1.5e-3     # 1 mm marker noise only
    knee = video[["lateral_epicondyle_x", "lateral_epicondyle_y"]].to_numpy()
    assert np.sqrt(np.mean((knee - tr[["knee_x_m", "knee_y_m"]].to_numpy()) ** 2)) < 1.5e-3


def test_emg_timing_table(generated):
    rows = list(csv.DictReader(emg_timing_text().splitlines()))
    assert [r["group"] for r in rows] == list(EMG_GROUPS)
    assert list(rows[0]) == ["group", "onset_deg", "onset_sd_deg", "offset_deg", "offset_sd_deg", "status", "source"]
    sol = next(r for r in rows if r["group"] == "SOL")
    assert (float(sol["onset_deg"]), float(sol["offset_deg"])) == (350.0, 132.0) and sol["status"] == "QUOTED"
    assert float(sol["onset_sd_deg"]) == 15.0 and "ESTIMATE" in sol["source"]
    assert all(r["status"] == "ESTIMATE" for r in rows if r["group"] != "SOL")
    assert (generated / "emg_timing.csv").read_text() == emg_timing_text()


def test_emg_timing_matches_the_reference_rows(reference_dir):
    ref = pd.read_csv(reference_dir / "pedaling" / "emg_timing.csv").set_index("muscle")
    source_row = {"GMAX": "GMAX", "VAS": "VM (vasti)", "RF": "RF", "HAMS": "BF long head", "GAS": "GAS (medial)",
                  "TA": "TA", "SOL": "SOL"}
    ours = pd.read_csv(__import__("io").StringIO(emg_timing_text())).set_index("group")
    for group, muscle in source_row.items():
        for col in ("onset_deg", "offset_deg") + (() if group == "SOL" else ("onset_sd_deg", "offset_sd_deg")):
            assert ours.loc[group, col] == ref.loc[muscle, col], (group, col)


def test_shipped_sample_data_is_what_the_generator_makes(sample_data_dir, generated):
    if not (sample_data_dir / "S01_T1.toml").exists():
        pytest.skip("sample_data/ not generated")
    for p in sorted(generated.rglob("*")):
        if p.is_file() and p.suffix in (".csv", ".toml"):
            rel = p.relative_to(generated)
            assert (sample_data_dir / rel).read_bytes() == p.read_bytes(), f"sample_data/{rel} is stale"


def test_sample_trials_process_without_warnings(sample_data_dir, generated, caplog):
    """Every shipped CSV trial (and one C3D trial) passes `cyclecli process` with no warning of any kind."""
    pytest.importorskip("cyclecli.cli.process")
    from cyclecli.io.trial import read_trial
    from cyclecli.processing.process import process_trial

    folder = sample_data_dir if (sample_data_dir / "S01_T1.toml").exists() else generated
    tomls = sorted(folder.glob("S0?_T1.toml")) + [folder / "c3d" / "S03_T1_c3d.toml"]
    assert len(tomls) == 7
    for toml in tomls:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with caplog.at_level(logging.WARNING, logger="cyclecli"):
                processed = process_trial(read_trial(toml))
        assert not [r for r in caplog.records if r.levelno >= logging.WARNING], caplog.text
        assert processed.accepted.all() and processed.accepted.size >= 13
        assert processed.filled_gaps == () and processed.n_frames_dropped == 0
        assert 89.0 < processed.cadence_rpm.mean() < 91.0 and 100.0 < processed.mean_power_W.mean() < 125.0


def test_cli_writes_a_data_set_and_rejects_bad_options(tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["sample-data", "--out", str(tmp_path / "d"), "--seed", "3", "--n-subjects", "1",
                              "--duration-s", "3"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "d" / "S01_T1.toml").is_file() and (tmp_path / "d" / "c3d" / "S01_T1.c3d").is_file()
    assert (tmp_path / "d" / "truth" / "S01_T1.truth.parquet").is_file()
    assert not list((tmp_path / "d").rglob("*.tmp"))
    res = runner.invoke(cli, ["sample-data", "--out", str(tmp_path / "e"), "--duration-s", "0.5"])
    assert res.exit_code == 2 and "--duration-s" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_other_seeds_give_valid_cohorts(seed):
    """Any seed gives fitted riders at 90 +- 1 rpm and in the power band (truth only, no files)."""
    from cyclecli.conventions import global_to_pedal
    from cyclecli.sampledata.motion import knee_flexion_range
    from cyclecli.sampledata.trial import SamplingSpec, synthesize_trial

    rng = np.random.default_rng(seed)
    for rider in draw_cohort(rng):
        lo, hi = np.rad2deg(knee_flexion_range(rider))
        assert 25.0 - 1e-3 <= lo <= 35.0 + 1e-3 and hi < 130.0
        trial = synthesize_trial(rider, rng=rng, sampling=SamplingSpec(duration_s=10.0))
        t = trial.truth
        th = t["crank_angle_rad"]
        assert 89.0 < (th[-1] - th[0]) / (t["time_s"][-1] - t["time_s"][0]) * 60 / (2 * np.pi) < 91.0
        assert 100.0 < np.mean(t["crank_power_W"]) < 125.0
        f_pedal = global_to_pedal(np.stack([t["pedal_force_x_N"], t["pedal_force_y_N"]], axis=-1),
                                  pedal_angle_rad=t["pedal_angle_rad"])
        np.testing.assert_allclose(f_pedal[:, 0], t["pedal_force_tangential_N"], atol=1e-9)
        np.testing.assert_allclose(f_pedal[:, 1], t["pedal_force_normal_N"], atol=1e-9)
