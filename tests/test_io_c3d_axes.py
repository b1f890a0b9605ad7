"""Lab-ready C3D: the ``[c3d]`` axis mapping (Z up, signed axes), events passed through, clear label errors.

A Z-up C3D is written here with ezc3d from the shipped Y-up one (same samples, lab axes turned); both must
process to identical results.
"""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.errors import UserInputError
from cyclecli.io.processed import read_processed_cycles, read_processed_timeseries
from cyclecli.io.trial import read_trial

ezc3d = pytest.importorskip("ezc3d")

# a lab frame with Z up, Y forward in the negative direction (riding towards -Y), X lateral
FORWARD, UP = "-y", "+z"
EVENTS = (("Right", "Foot Strike", 1.25), ("General", "TDC", 0.5))


def _rotated_copy(src_toml, dst_dir, *, events=()):
    """Write the trial of ``src_toml`` (a Y-up C3D) as a Z-up C3D (lab Y = -forward, Z = up) with a TOML
    that declares it."""
    src = ezc3d.c3d(str(src_toml.parent / "S01_T1.c3d"))
    pts = np.asarray(src["data"]["points"], dtype=float)
    out = np.zeros_like(pts)
    out[0] = 0.123  # lateral: any value, it is dropped
    out[1] = -pts[0]  # forward along -Y
    out[2] = pts[1]  # up along +Z
    out[3] = pts[3]
    c = ezc3d.c3d()
    p = src["parameters"]
    c["parameters"]["POINT"]["RATE"]["value"] = [float(np.ravel(p["POINT"]["RATE"]["value"])[0])]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(p["POINT"]["LABELS"]["value"])
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c["parameters"]["ANALOG"]["RATE"]["value"] = [float(np.ravel(p["ANALOG"]["RATE"]["value"])[0])]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(p["ANALOG"]["LABELS"]["value"])
    c["parameters"]["ANALOG"]["UNITS"]["value"] = list(p["ANALOG"]["UNITS"]["value"])
    c["data"]["points"] = out
    c["data"]["analogs"] = np.asarray(src["data"]["analogs"], dtype=float)
    if events:
        c.add_parameter("EVENT", "USED", [len(events)])
        c.add_parameter("EVENT", "CONTEXTS", [e[0] for e in events])
        c.add_parameter("EVENT", "LABELS", [e[1] for e in events])
        times = np.array([[0.0] * len(events), [e[2] for e in events]])
        c.add_parameter("EVENT", "TIMES", times)
    dst_dir.mkdir(parents=True, exist_ok=True)
    c.write(str(dst_dir / "S01_T1.c3d"))
    text = src_toml.read_text()
    assert "[c3d]" not in text
    (dst_dir / "S01_T1_c3d.toml").write_text(text + f'\n[c3d]\nforward = "{FORWARD}"\nup = "{UP}"\n')
    return dst_dir / "S01_T1_c3d.toml"


@pytest.fixture()
def zup(tmp_path, sample_data_dir):
    return _rotated_copy(sample_data_dir / "c3d" / "S01_T1_c3d.toml", tmp_path / "zup", events=EVENTS)


def test_z_up_c3d_reads_as_the_y_up_one(zup, sample_data_dir):
    a = read_trial(sample_data_dir / "c3d" / "S01_T1_c3d.toml")
    b = read_trial(zup)
    for role in a.markers:
        np.testing.assert_array_equal(a.markers[role], b.markers[role])
    for ch in a.analog:
        np.testing.assert_array_equal(a.analog[ch], b.analog[ch])
    assert a.events == ()
    assert b.events == (("General", "TDC", 0.5), ("Right", "Foot Strike", 1.25))


def test_z_up_c3d_processes_to_the_same_results(zup, sample_data_dir, tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["process", str(sample_data_dir / "c3d" / "S01_T1_c3d.toml"), "--out",
                            str(tmp_path / "y")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["process", str(zup), "--out", str(tmp_path / "z")])
    assert r.exit_code == 0, r.output
    for reader, name in ((read_processed_cycles, "cycles"), (read_processed_timeseries, "timeseries")):
        dy, my = reader(tmp_path / "y" / f"S01_T1.{name}.parquet")
        dz, mz = reader(tmp_path / "z" / f"S01_T1.{name}.parquet")
        pd.testing.assert_frame_equal(dy, dz, check_exact=True)
        assert my["events"] == []
        assert mz["events"] == [{"context": "General", "label": "TDC", "time_s": 0.5},
                                {"context": "Right", "label": "Foot Strike", "time_s": 1.25}]
        assert my["n_accepted"] == mz["n_accepted"] > 10


def test_without_the_mapping_a_z_up_file_is_caught(zup):
    # with the default X forward / Y up the lab's Y (here -forward) would be read as up: the crank-length
    # check or the processing rejects the trial rather than producing nonsense
    text = zup.read_text().split("[c3d]")[0]
    zup.write_text(text)
    with pytest.raises(UserInputError):
        from cyclecli.processing.process import process_trial

        process_trial(read_trial(zup))


@pytest.mark.parametrize("table, key, match", [
    ('forward = "x"\nup = "+z"', "c3d.forward", "sign and a C3D axis"),
    ('forward = "+z"\nup = "-z"', "c3d.up", "different axes"),
    ('forward = "+x"\nup = "+z"\nlateral = "+y"', "c3d.lateral", "unknown key"),
])
def test_bad_axis_mappings(zup, table, key, match):
    text = zup.read_text().split("[c3d]")[0]
    zup.write_text(text + "[c3d]\n" + table + "\n")
    with pytest.raises(UserInputError, match=match) as exc:
        read_trial(zup)
    assert exc.value.key == key


def test_axis_mapping_on_a_csv_trial_is_an_error(tmp_path, sample_data_dir):
    for f in ("S01_T1.toml", "S01_T1.video.csv", "S01_T1.analog.csv"):
        shutil.copy(sample_data_dir / f, tmp_path / f)
    (tmp_path / "S01_T1.toml").write_text((tmp_path / "S01_T1.toml").read_text() + '\n[c3d]\nup = "+z"\n')
    with pytest.raises(UserInputError, match="C3D trials only") as exc:
        read_trial(tmp_path / "S01_T1.toml")
    assert exc.value.key == "c3d"


def test_missing_label_still_named(zup):
    text = zup.read_text().replace('asis = "asis"', 'asis = "RASI"')
    zup.write_text(text)
    r = CliRunner().invoke(cli, ["process", str(zup), "--out", str(zup.parent / "out")])
    assert r.exit_code == 2
    assert "no point labelled 'RASI' (markers.asis)" in r.output and "Traceback" not in r.output
    assert not (zup.parent / "out").exists()
