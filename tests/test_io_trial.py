"""Raw trial readers: CSV, Parquet and C3D agree; units are converted at the boundary; metadata is strict."""

import numpy as np
import pandas as pd
import pytest
from fixtures_trial import SyntheticTrial, write_trial

from cyclecli.conventions import MARKERS
from cyclecli.errors import UserInputError
from cyclecli.io.trial import discover_trials, read_metadata, read_trial


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    base = tmp_path_factory.mktemp("trials")
    return {fmt: read_trial(write_trial(base / fmt, fmt=fmt)) for fmt in ("csv", "parquet", "c3d")}


def test_formats_agree(trials):
    ref = trials["csv"]
    for fmt in ("parquet", "c3d"):
        other = trials[fmt]
        np.testing.assert_allclose(other.video_time_s, ref.video_time_s, atol=1e-12)
        np.testing.assert_allclose(other.analog_time_s, ref.analog_time_s, atol=1e-12)
        atol = 1e-12 if fmt == "parquet" else 2e-5  # C3D stores float32
        for m in MARKERS:
            np.testing.assert_allclose(other.markers[m], ref.markers[m], atol=atol, err_msg=m)
        for a in ref.analog:
            np.testing.assert_allclose(other.analog[a], ref.analog[a], atol=atol * 100, rtol=1e-6, err_msg=a)
        assert other.video_rate_hz == 60.0 and other.analog_rate_hz == 120.0


def test_values_are_si_and_match_truth(trials):
    raw = trials["csv"]
    tr = SyntheticTrial()
    np.testing.assert_allclose(raw.markers["pedal_spindle"], tr.points(raw.video_time_s)["pedal_spindle"],
                               atol=1e-12)
    wrapped = np.mod(tr.crank_angle(raw.analog_time_s), 2 * np.pi)
    np.testing.assert_allclose(raw.analog["crank_angle"], wrapped, atol=1e-9)
    assert raw.info.crank_length_m == 0.17 and raw.info.trial_id == "SYN_T1"
    assert len(raw.input_sha256) == 3 and all(len(h) == 64 for h in raw.input_sha256.values())


def test_units_are_converted(tmp_path):
    a = read_trial(write_trial(tmp_path / "a", marker_unit="m", angle_unit="deg"))
    b = read_trial(write_trial(tmp_path / "b", marker_unit="mm", angle_unit="rad", wrap_crank=False))
    for m in MARKERS:
        np.testing.assert_allclose(b.markers[m], a.markers[m], atol=1e-9)
    np.testing.assert_allclose(np.mod(b.analog["crank_angle"], 2 * np.pi), a.analog["crank_angle"], atol=1e-9)
    np.testing.assert_allclose(b.analog["pedal_angle"], a.analog["pedal_angle"], atol=1e-12)


def test_c3d_in_mm(tmp_path):
    raw = read_trial(write_trial(tmp_path, fmt="c3d", marker_unit="mm"))
    tr = SyntheticTrial()
    np.testing.assert_allclose(raw.markers["lateral_malleolus"], tr.points(raw.video_time_s)["lateral_malleolus"],
                               atol=1e-6)


def test_c3d_unit_disagreeing_with_metadata(tmp_path):
    toml = write_trial(tmp_path, fmt="c3d", marker_unit="mm", toml_overrides={"units": {"markers": "m"}})
    with pytest.raises(UserInputError, match="POINT:UNITS") as exc:
        read_trial(toml)
    assert exc.value.key == "units.markers"


def test_c3d_missing_label(tmp_path):
    toml = write_trial(tmp_path, fmt="c3d", toml_overrides={"markers": {"asis": "RASI"}})
    with pytest.raises(UserInputError, match="no point labelled 'RASI'") as exc:
        read_trial(toml)
    assert exc.value.path.endswith(".c3d")


def test_c3d_rate_disagreeing_with_metadata(tmp_path):
    toml = write_trial(tmp_path, fmt="c3d", toml_overrides={"trial": {"analog_rate_hz": 100.0}})
    with pytest.raises(UserInputError, match="ANALOG:RATE") as exc:
        read_trial(toml)
    assert exc.value.key == "trial.analog_rate_hz"


def test_metadata_is_strict(tmp_path):
    toml = write_trial(tmp_path)
    text = toml.read_text()
    toml.write_text(text.replace("[units]", "[units]\nmoments = \"N m\""))
    with pytest.raises(UserInputError, match="unknown key.*units.moments"):
        read_metadata(toml)
    toml.write_text(text + "\n[extras]\na = 1\n")
    with pytest.raises(UserInputError, match="unknown key.*extras"):
        read_metadata(toml)
    toml.write_text(text.replace('side = "right"', 'side = "left"'))
    with pytest.raises(UserInputError, match="right") as exc:
        read_metadata(toml)
    assert exc.value.key == "trial.side"
    toml.write_text(text.replace("crank_length_m = 0.17", "crank_length_m = 170.0"))
    with pytest.raises(UserInputError, match="metres"):
        read_metadata(toml)
    toml.write_text(text.replace('[files]', '[files]\nc3d = "x.c3d"'))
    with pytest.raises(UserInputError, match="not both"):
        read_metadata(toml)
    toml.write_text(text.replace('trial_id = "SYN_T1"', 'trial_id = "../x"'))
    with pytest.raises(UserInputError, match="file names"):
        read_metadata(toml)


def test_video_rate_required_for_csv(tmp_path):
    toml = write_trial(tmp_path, toml_overrides={"trial": {"video_rate_hz": None}})
    with pytest.raises(UserInputError, match="missing key") as exc:
        read_trial(toml)
    assert exc.value.key == "trial.video_rate_hz"


def test_discover_trials(tmp_path):
    write_trial(tmp_path, name="b", trial=SyntheticTrial(trial_id="B"))
    write_trial(tmp_path, name="a", trial=SyntheticTrial(trial_id="A"))
    (tmp_path / "pipeline.toml").write_text("[process]\nmarker_cutoff_hz = 8.0\n")
    found = discover_trials([tmp_path])
    assert [p.name for p in found] == ["a.toml", "b.toml"]
    assert discover_trials([tmp_path / "a.toml", tmp_path]) == [tmp_path / "a.toml", tmp_path / "b.toml"]


def test_discover_empty_folder(tmp_path):
    with pytest.raises(UserInputError, match="no trial metadata"):
        discover_trials([tmp_path])
    with pytest.raises(UserInputError, match="file not found"):
        discover_trials([tmp_path / "missing.toml"])


def test_non_numeric_value(tmp_path):
    toml = write_trial(tmp_path)
    v = tmp_path / "SYN_T1.video.csv"
    df = pd.read_csv(v)
    df["asis_x"] = df["asis_x"].astype(object)
    df.loc[7, "asis_x"] = "n/a?"
    df.to_csv(v, index=False)
    with pytest.raises(UserInputError, match="non-numeric value 'n/a\\?' in data row 8") as exc:
        read_trial(toml)
    assert exc.value.key == "asis_x"


def test_c3d_invalid_points_become_gaps(tmp_path):
    import ezc3d

    from cyclecli.processing import ProcessConfig, process_trial

    toml = write_trial(tmp_path, fmt="c3d")
    path = tmp_path / "SYN_T1.c3d"
    c = ezc3d.c3d(str(path))
    res = c["data"]["meta_points"]["residuals"]
    res[:, 2, 50:53] = -1.0  # residual -1: invalid in the C3D standard (lateral_epicondyle)
    c["data"]["meta_points"]["residuals"] = res
    pts = c["data"]["points"]
    pts[0:3, 3, 80:82] = np.nan  # NaN: missing (lateral_malleolus)
    c["data"]["points"] = pts
    c.write(str(path))
    ref = process_trial(read_trial(write_trial(tmp_path / "ref", fmt="c3d")), config=ProcessConfig())
    raw = read_trial(toml)
    assert np.isnan(raw.markers["lateral_epicondyle"][50:53]).all()
    assert np.isnan(raw.markers["lateral_malleolus"][80:82]).all()
    res = process_trial(raw, config=ProcessConfig())
    assert len(res.filled_gaps) == 2
    for col in ("lateral_epicondyle_x_m", "lateral_epicondyle_y_m", "lateral_malleolus_x_m"):
        np.testing.assert_allclose(res.timeseries[col], ref.timeseries[col], atol=5e-4, err_msg=col)


# --- issue 16: damaged files found by tests/test_reader_fuzz.py, each an error naming the file ---------------

def test_toml_that_is_not_utf8(tmp_path):
    toml = write_trial(tmp_path)
    toml.write_bytes(b"\x80" + toml.read_bytes())
    with pytest.raises(UserInputError, match="not UTF-8") as exc:
        read_trial(toml)
    assert exc.value.path == str(toml) and "line 1" in str(exc.value)


def test_csv_with_a_truncated_last_line(tmp_path):
    """Was: pandas padded the missing fields with NaN, which became a silent gap."""
    toml = write_trial(tmp_path)
    v = tmp_path / "SYN_T1.video.csv"
    text = v.read_text().rstrip("\n")
    v.write_text(text[:text.rindex(",")] + "\n")
    n_lines = len(text.splitlines())
    with pytest.raises(UserInputError, match=f"line {n_lines} has .* field") as exc:
        read_trial(toml)
    assert exc.value.path == str(v)


def test_missing_column_names_the_toml_key(tmp_path):
    toml = write_trial(tmp_path, toml_overrides={"analog": {"crank_angle": "crank_angl"}})
    with pytest.raises(UserInputError, match="named by analog.crank_angle in SYN_T1.toml"):
        read_trial(toml)


def test_truncated_c3d(tmp_path):
    """Was: ezc3d read the frames that were there and shrank its header to match, without complaint."""
    toml = write_trial(tmp_path, fmt="c3d")
    c3d = next(tmp_path.glob("*.c3d"))
    full = read_trial(toml)
    c3d.write_bytes(c3d.read_bytes()[:c3d.stat().st_size // 2])
    with pytest.raises(UserInputError, match="truncated or damaged") as exc:
        read_trial(toml)
    assert exc.value.path == str(c3d) and full.video_time_s.size > 0


def test_c3d_with_damaged_parameter_section(tmp_path):
    """Was: a damaged parameter record made ezc3d allocate and loop for 85 s before failing."""
    toml = write_trial(tmp_path, fmt="c3d")
    c3d = next(tmp_path.glob("*.c3d"))
    b = bytearray(c3d.read_bytes())
    b[0] = 0x7F  # parameter section beyond the end of the file
    c3d.write_bytes(bytes(b))
    with pytest.raises(UserInputError, match="C3D") as exc:
        read_trial(toml)
    assert exc.value.path == str(c3d)


def test_parquet_with_damaged_pandas_metadata(tmp_path):
    import pyarrow.parquet as pq

    toml = write_trial(tmp_path, fmt="parquet")
    v = tmp_path / "SYN_T1.video.parquet"
    t = pq.read_table(v)
    meta = dict(t.schema.metadata)
    meta[b"pandas"] = meta[b"pandas"].replace(b'"numpy_type"', b'"numpy_typo"')
    pq.write_table(t.replace_schema_metadata(meta), v)
    with pytest.raises(UserInputError, match="not a readable Parquet") as exc:
        read_trial(toml)
    assert exc.value.path == str(v)


def test_user_input_error_is_one_line():
    exc = UserInputError("pyarrow says:\nline two\n", path="f.parquet")
    assert str(exc) == "f.parquet: pyarrow says: line two"
