"""``cyclecli process`` end to end with click's CliRunner, and one test per kind of bad input (issue 2)."""

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from fixtures_trial import SyntheticTrial, write_trial

from cyclecli.cli.main import cli
from cyclecli.io.processed import read_processed_cycles, read_processed_timeseries, timeseries_columns


def _run(*args):
    return CliRunner().invoke(cli, ["process", *map(str, args)])


@pytest.mark.parametrize("fmt", ["csv", "parquet", "c3d"])
def test_end_to_end(tmp_path, fmt):
    toml = write_trial(tmp_path / "in", fmt=fmt)
    out = tmp_path / "out"
    r = _run(toml, "--out", out)
    assert r.exit_code == 0, r.output
    flat = "".join(r.stderr.split())  # rich wraps long paths
    assert "wrote" in flat and "out/SYN_T1.cycles.parquet" in flat and "out/SYN_T1.timeseries.parquet" in flat
    ts, meta = read_processed_timeseries(out / "SYN_T1.timeseries.parquet")
    assert list(ts.columns) == timeseries_columns()
    assert meta["n_cycles"] == 5 and meta["n_accepted"] == 5
    assert meta["subject"]["subject_id"] == "SYN" and meta["parameters"]["marker_cutoff_hz"] == 9.0
    assert meta["parameters"]["filter_convention"] == "winter"
    assert str(toml) in meta["provenance"]["input_sha256"] and meta["provenance"]["cyclecli_version"]
    assert meta["units"]["crank_angular_velocity_rad_s"] == "rad/s"
    tr = SyntheticTrial()
    t = ts["time_s"].to_numpy()
    inner = slice(15, -15)
    np.testing.assert_allclose(ts["crank_angular_velocity_rad_s"].to_numpy()[inner], tr.crank_velocity(t)[inner],
                               atol=2e-3)
    np.testing.assert_allclose(ts["pedal_force_y_N"].to_numpy()[inner], tr.force_xy(t)[inner, 1], atol=0.05)

    cyc, cmeta = read_processed_cycles(out / "SYN_T1.cycles.parquet")
    assert len(cyc) == 5 * 100 and cmeta["n_cycles"] == 5
    assert list(cyc.columns[:5]) == ["cycle_index", "crank_angle_deg", "accepted", "cadence_rpm", "mean_power_W"]
    assert set(timeseries_columns()) - {"cycle_index"} <= set(cyc.columns)
    first = cyc[cyc.cycle_index == 0]
    np.testing.assert_allclose(first["crank_angle_deg"], np.arange(100) * 3.6)
    # resampled crank angle = grid angle (+ whole revolutions)
    np.testing.assert_allclose(np.mod(np.degrees(first["crank_angle_rad"]), 360.0), np.arange(100) * 3.6,
                               atol=1e-3)
    assert cyc["accepted"].all()
    np.testing.assert_allclose(cyc["cadence_rpm"], 90.0, rtol=1e-4)
    assert cyc["mean_power_W"].iloc[0] == pytest.approx(224.3, abs=0.1)
    assert cmeta["hip_joint_centre_range_m"]["x"] == pytest.approx(0.004, abs=2e-4)


def test_folder_of_trials_with_config_and_options(tmp_path):
    src = tmp_path / "in"
    write_trial(src, name="t1", trial=SyntheticTrial(trial_id="T1"))
    write_trial(src, name="t2", fmt="c3d", trial=SyntheticTrial(trial_id="T2", subject_id="S2"))
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[process]\nmarker_cutoff_hz = 7.0\nn_points = 50\n[hip]\nignored = 1\n".replace(
        "[hip]\nignored = 1\n", "[other_stage]\nx = 1\n"))
    out = tmp_path / "out"
    r = _run(src, "--out", out, "--config", cfg, "--max-deviation", "0.05", "--filter-convention", "design_twice")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["T1.cycles.parquet", "T1.timeseries.parquet",
                                                      "T2.cycles.parquet", "T2.timeseries.parquet"]
    cyc, meta = read_processed_cycles(out / "T2.cycles.parquet")
    p = meta["parameters"]
    assert p["marker_cutoff_hz"] == 7.0 and p["n_points"] == 50 and p["max_power_deviation"] == 0.05
    assert p["filter_convention"] == "design_twice"
    assert cyc["crank_angle_deg"].nunique() == 50


def test_bad_config_key(tmp_path):
    toml = write_trial(tmp_path / "in")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[process]\nmarker_cuttoff_hz = 7.0\n")
    r = _run(toml, "--out", tmp_path / "out", "--config", cfg)
    assert r.exit_code == 2 and "cfg.toml" in r.stderr and "process.marker_cuttoff_hz" in r.stderr
    assert not (tmp_path / "out").exists()


def test_short_gap_warns_and_succeeds(tmp_path):
    toml = write_trial(tmp_path / "in")
    v = tmp_path / "in" / "SYN_T1.video.csv"
    df = pd.read_csv(v)
    df.loc[100:103, ["lateral_epicondyle_x", "lateral_epicondyle_y"]] = np.nan
    df.to_csv(v, index=False)
    r = _run(toml, "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert "filled 4 missing sample(s) of 'lateral_epicondyle'" in " ".join(r.stderr.split())
    _, meta = read_processed_timeseries(tmp_path / "out" / "SYN_T1.timeseries.parquet")
    assert len(meta["filled_gaps"]) == 1


# --- bad input: one line, exit code 2, names the file and the column/key, nothing written ----------------------

def _edit_csv(path, fn):
    df = pd.read_csv(path)
    df = fn(df)
    df.to_csv(path, index=False)


def _video(toml):
    return toml.parent / "SYN_T1.video.csv"


def _analog(toml):
    return toml.parent / "SYN_T1.analog.csv"


def _swap_rows(df):
    df.loc[[10, 11], "time_s"] = df.loc[[11, 10], "time_s"].to_numpy()
    return df


def _duplicate_time(df):
    df.loc[20, "time_s"] = df.loc[19, "time_s"]
    return df


def _long_gap(df):
    df.loc[60:80, ["lateral_malleolus_x", "lateral_malleolus_y"]] = np.nan
    return df


def _backwards(df):
    df["crank_angle"] = np.mod(360.0 - df["crank_angle"], 360.0)
    return df


def _scale(cols, k):
    def f(df):
        for c in cols:
            df[c] = df[c] * k
        return df
    return f


_MARKER_COLS = [f"{m}_{c}" for m in ("asis", "greater_trochanter", "lateral_epicondyle", "lateral_malleolus",
                                     "pedal_spindle", "crank_spindle") for c in "xy"]
_FORCES = ["pedal_force_normal", "pedal_force_tangential"]

BAD = {
    "missing_metadata": (lambda toml: toml.unlink(), "SYN_T1.toml", "file not found"),
    "missing_file": (lambda toml: _video(toml).unlink(), "[files.video]", "file not found"),
    "missing_channel": (lambda toml: _edit_csv(_analog(toml), lambda d: d.drop(columns="pedal_angle")),
                        "SYN_T1.analog.csv [pedal_angle]", "missing column"),
    "non_monotonic_time": (lambda toml: _edit_csv(_video(toml), _swap_rows), "SYN_T1.video.csv [time_s]",
                           "backwards"),
    "duplicate_time": (lambda toml: _edit_csv(_analog(toml), _duplicate_time), "SYN_T1.analog.csv [time_s]",
                       "duplicate time stamp"),
    "rate_disagrees": (lambda toml: toml.write_text(toml.read_text().replace("video_rate_hz = 60.0",
                                                                             "video_rate_hz = 50.0")),
                       "SYN_T1.toml [trial.video_rate_hz]", "disagrees with the time stamps"),
    "long_gap": (lambda toml: _edit_csv(_video(toml), _long_gap),
                 "SYN_T1.video.csv [lateral_malleolus_x/lateral_malleolus_y]", "from t = 1.000 to 1.333 s"),
    "backwards": (lambda toml: _edit_csv(_analog(toml), _backwards), "SYN_T1.analog.csv [crank_angle]",
                  "turns backwards"),
    "markers_mm_declared_m": (lambda toml: _edit_csv(_video(toml), _scale(_MARKER_COLS, 1000.0)),
                              "SYN_T1.video.csv [asis_x/asis_y]", "millimetres declared as metres"),
    "markers_m_declared_mm": (lambda toml: toml.write_text(toml.read_text().replace('markers = "m"',
                                                                                    'markers = "mm"')),
                              "[pedal_spindle_x/pedal_spindle_y]", "ratio 0.001"),
    "forces_in_kN": (lambda toml: _edit_csv(_analog(toml), _scale(_FORCES, 1e-3)),
                     "SYN_T1.analog.csv [pedal_force_normal]", "kilonewtons"),
    "forces_implausible": (lambda toml: _edit_csv(_analog(toml), _scale(_FORCES, 100.0)),
                           "SYN_T1.analog.csv [pedal_force_normal]", "implausible"),
    "angles_rad_declared_deg": (lambda toml: _edit_csv(_analog(toml), _scale(["crank_angle", "pedal_angle"],
                                                                             np.pi / 180)),
                                "SYN_T1.analog.csv [crank_angle]", "looks like radians"),
    "angles_deg_declared_rad": (lambda toml: toml.write_text(toml.read_text().replace('angles = "deg"',
                                                                                      'angles = "rad"')),
                                "SYN_T1.analog.csv [pedal_angle]", "looks like degrees"),
    "unknown_key": (lambda toml: toml.write_text(toml.read_text().replace("[trial]", "[trial]\nweight_kg = 70")),
                    "SYN_T1.toml [trial.weight_kg]", "unknown key"),
    "encoder_zero_offset": (lambda toml: _edit_csv(_analog(toml), lambda d: d.assign(
        crank_angle=np.mod(d["crank_angle"] + 45.0, 360.0))), "SYN_T1.analog.csv [crank_angle]",
        "differs from the crank angle of the pedal-spindle marker"),
    "irregular_sampling": (lambda toml: _edit_csv(_video(toml), lambda d: d.drop(index=[50, 51, 52])),
                           "SYN_T1.video.csv [time_s]", "irregular sampling"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input(tmp_path, case):
    mutate, where, what = BAD[case]
    toml = write_trial(tmp_path / "in")
    mutate(toml)
    out = tmp_path / "out"
    r = _run(toml, "--out", out)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    assert where in lines[0] and what in lines[0], lines[0]
    assert "Traceback" not in r.output
    assert not out.exists() or not any(out.iterdir())


def test_trial_too_short(tmp_path):
    toml = write_trial(tmp_path / "in", trial=SyntheticTrial(duration_s=1.2))
    r = _run(toml, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "SYN_T1.analog.csv [crank_angle]" in r.stderr and "revolutions" in r.stderr


def test_one_bad_trial_writes_nothing(tmp_path):
    src = tmp_path / "in"
    write_trial(src, name="good", trial=SyntheticTrial(trial_id="GOOD"))
    bad = write_trial(src, name="zbad", trial=SyntheticTrial(trial_id="ZBAD"))
    bad.write_text(bad.read_text().replace("[units]", "[units]\ncolour = \"red\""))
    out = tmp_path / "out"
    r = _run(src, "--out", out)
    assert r.exit_code == 2 and "zbad.toml" in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_duplicate_trial_ids(tmp_path):
    src = tmp_path / "in"
    write_trial(src, name="a")
    write_trial(src, name="b")
    r = _run(src, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "trial.trial_id" in r.stderr and "collide" in r.stderr


def test_documented_config_is_the_default(tmp_path):
    import re
    from pathlib import Path

    from cyclecli.processing import ProcessConfig
    from cyclecli.stages.process import build_config

    doc = (Path(__file__).resolve().parents[1] / "docs" / "data-formats.md").read_text()
    block = next(b for b in re.findall(r"```toml\n(.*?)```", doc, re.S) if b.startswith("[process]"))
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(block)
    assert build_config(cfg) == ProcessConfig()


# --- issue 16: nothing skipped silently ----------------------------------------------------------------------

def _folder_with_three_riders(tmp_path):
    src = tmp_path / "in"
    for k in (1, 2, 3):
        write_trial(src, name=f"r{k}", trial=SyntheticTrial(trial_id=f"R{k}", subject_id=f"S{k}"))
    (src / "notes.txt").write_text("lab notes\n")
    (src / "pipeline.toml").write_text("[process]\nmarker_cutoff_hz = 8.0\n")
    return src


def test_toml_syntax_error_in_folder_is_an_error_with_file_and_line(tmp_path):
    """Was: skipped with an INFO log only -v showed, exit 0 with the other riders (issue 16)."""
    src = _folder_with_three_riders(tmp_path)
    bad = src / "r2.toml"
    text = bad.read_text()
    line = text.splitlines().index("[files]") + 1
    bad.write_text(text.replace("[files]", "[files"))
    out = tmp_path / "out"
    r = _run(src, "--out", out)
    assert r.exit_code == 2, r.output
    assert "r2.toml" in r.stderr and f"line {line}" in r.stderr and "Traceback" not in r.output
    assert not out.exists() or not any(out.iterdir())


def test_invalid_trial_table_in_folder_is_an_error_with_line(tmp_path):
    src = _folder_with_three_riders(tmp_path)
    bad = src / "r3.toml"
    text = bad.read_text()
    line = next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith("height_m"))
    bad.write_text("\n".join("height_m = 17.5" if i == line else s
                             for i, s in enumerate(text.splitlines(), 1)) + "\n")
    r = _run(src, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "r3.toml" in r.stderr and "trial.height_m" in r.stderr
    assert f"line {line}" in r.stderr


def test_skip_invalid_warns_and_records_everything(tmp_path):
    src = _folder_with_three_riders(tmp_path)
    bad = src / "r2.toml"
    bad.write_text(bad.read_text().replace("[files]", "[files"))
    out = tmp_path / "out"
    r = _run(src, "--out", out, "--skip-invalid")
    assert r.exit_code == 0, r.output
    flat = "".join(r.output.split())
    assert "r2.toml" in flat and "SKIPPED" in flat and "skipped(--skip-invalid)" in flat
    assert "skippinginvalidtrialmetadata" in flat  # the warning, shown without -v
    assert sorted(p.name for p in out.iterdir()) == ["R1.cycles.parquet", "R1.timeseries.parquet",
                                                      "R3.cycles.parquet", "R3.timeseries.parquet"]
    for f in ("R1.timeseries.parquet", "R3.cycles.parquet"):
        _, meta = read_processed_cycles(out / f) if "cycles" in f else read_processed_timeseries(out / f)
        inputs = meta["inputs"]
        assert [s["path"] for s in inputs["invalid_skipped"]] == [str(bad)]
        assert "line" in inputs["invalid_skipped"][0]["reason"]
        ignored = {s["path"]: s["reason"] for s in inputs["ignored"]}
        assert "[trial]" in ignored[str(src / "pipeline.toml")] and str(src / "notes.txt") in ignored
        read = set(inputs["read"])
        assert {str(src / "r1.toml"), str(src / "r1.video.csv"), str(src / "r1.analog.csv"),
                str(src / "r3.analog.csv")} <= read
        # every entry of the folder is accounted for exactly once: read, ignored or skipped (r2's data files,
        # never read, are ignored)
        entries = {str(p) for p in src.iterdir()}
        assert entries == read | set(ignored) | {str(bad)} and not read & set(ignored)


def test_skip_invalid_also_skips_unreadable_data_files(tmp_path):
    src = _folder_with_three_riders(tmp_path)
    (src / "r1.video.csv").write_text("time_s,asis_x\n0.0,1.0\n")
    out = tmp_path / "out"
    assert _run(src, "--out", out).exit_code == 2
    r = _run(src, "--out", out, "--skip-invalid")
    assert r.exit_code == 0, r.output
    _, meta = read_processed_timeseries(out / "R2.timeseries.parquet")
    assert [s["path"] for s in meta["inputs"]["invalid_skipped"]] == [str(src / "r1.toml")]
    assert "r1.video.csv" in meta["inputs"]["invalid_skipped"][0]["reason"]


def test_skip_invalid_with_nothing_valid_is_an_error(tmp_path):
    src = tmp_path / "in"
    t = write_trial(src, name="only")
    t.write_text(t.read_text().replace("[files]", "[files"))
    r = _run(src, "--out", tmp_path / "out", "--skip-invalid")
    assert r.exit_code == 2 and "only.toml" in r.stderr and "invalid" in r.stderr
