"""Table 2: the numbers equal the RMS errors recomputed from the result files."""

from __future__ import annotations

import importlib.resources
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from fixtures_results import EMG_TIMING, GRID_DEG, curve, study, write_result, write_targets

from cyclecli.conventions import TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.tables import read_table, write_table
from cyclecli.report.results import read_results, read_targets
from cyclecli.report.tables import (
    PAPER_TABLE2_FILE,
    PHYSICAL_ROWS,
    TABLE2_ROWS,
    build_table2,
    paper_comparison_rows,
    read_paper_table2,
    table2_csv,
    table2_markdown,
    write_table2,
)


def _rms_from_parquet(path, quantity):
    """Independent route: raw pyarrow + numpy."""
    t = pq.read_table(path).to_pandas()
    d = t[t["quantity"] == quantity]
    return float(np.sqrt(np.mean((d["simulated"].to_numpy() - d["target_mean"].to_numpy()) ** 2)))


def test_table2_equals_rms_recomputed_from_tracking(tmp_path):
    targets_dir, dirs = study(tmp_path, criteria=("J1", "J6", "J7"))
    targets = read_targets(targets_dir)
    table = build_table2(read_results(dirs), targets)
    assert table.criteria == ("J1", "J6", "J7")
    for crit, d in zip(table.criteria, dirs, strict=True):
        for q in TRACKED_QUANTITIES:
            assert table.value(q, crit) == pytest.approx(_rms_from_parquet(d / "tracking.parquet", q), rel=1e-12)
        # EMG timing: the fixture's rms_errors.csv value, computed there independently
        written = pd.read_csv(d / "rms_errors.csv").set_index("quantity")["rms"]
        assert table.value("emg_timing", crit) == pytest.approx(written["emg_timing"], abs=1e-5)
        # physical form: per-unit sub-totals, no total across units
        assert "total" not in table.values
        assert table.value("total_N", crit) == pytest.approx(table.value("pedal_force_x", crit)
                                                             + table.value("pedal_force_y", crit))
        assert table.value("total_deg", crit) == pytest.approx(table.value("pedal_angle", crit)
                                                               + table.value("emg_timing", crit))
        # normalised forms: totals are sums of the eight rows; SD units from the parquet's own SD column
        for form in ("pct_of_range", "sd_units"):
            assert table.value("total", crit, form) == pytest.approx(
                sum(table.value(r, crit, form) for r in TABLE2_ROWS[:-1]))
        t = pq.read_table(d / "tracking.parquet").to_pandas()
        for q in TRACKED_QUANTITIES:
            dq = t[t["quantity"] == q]
            z = (dq["simulated"] - dq["target_mean"]) / dq["target_sd"]
            assert table.value(q, crit, "sd_units") == pytest.approx(float(np.sqrt(np.mean(z ** 2))), rel=1e-12)
            span = dq["target_mean"].max() - dq["target_mean"].min()
            assert table.value(q, crit, "pct_of_range") == pytest.approx(100 * table.value(q, crit) / span)
        assert table.value("emg_timing", crit, "pct_of_range") == pytest.approx(
            100 * table.value("emg_timing", crit) / 360)


def test_analytic_rms_of_sinusoidal_and_constant_errors(tmp_path):
    targets_dir = write_targets(tmp_path / "t")
    folder = write_result(tmp_path / "r", "J4")
    # overwrite tracking: error A sin(theta) for pedal angle (RMS A/sqrt 2), constant c for Fy (RMS |c|)
    th = np.deg2rad(GRID_DEG)
    rows = []
    for q in TRACKED_QUANTITIES:
        m = curve(q)
        err = {"pedal_angle": 4.0 * np.sin(th), "pedal_force_y": np.full_like(th, -12.5)}.get(q, 0.0 * th)
        rows.append(pd.DataFrame({"quantity": q, "crank_angle_deg": GRID_DEG, "simulated": m + err,
                                  "target_mean": m, "target_sd": 1.0 + 0.0 * m}))
    write_table(pd.concat(rows), folder / "tracking.parquet", kind="tracking_result", schema_version=1)
    table = build_table2(read_results([folder]), read_targets(targets_dir))
    assert table.value("pedal_angle", "J4") == pytest.approx(4.0 / math.sqrt(2.0), rel=1e-12)
    assert table.value("pedal_force_y", "J4") == pytest.approx(12.5, rel=1e-12)
    assert table.value("knee_moment", "J4") == 0.0


def test_emg_timing_error_is_circular(tmp_path):
    targets_dir = write_targets(tmp_path / "t")
    # every onset 10 deg after the target, every offset 10 deg before, across 0/360 for GMAX/VAS/RF/SOL/TA
    ex = {g: ((EMG_TIMING[eg][0] + 10.0) % 360.0, (EMG_TIMING[eg][2] - 10.0) % 360.0, 0.5)
          for g, eg in {"GMAX": "GMAX", "VAS": "VAS", "HAMS": "HAMS", "SOL": "SOL", "BFsh": "HAMS",
                        "GAS": "GAS", "RF": "RF", "TA": "TA"}.items()}
    ex["PSOAS"] = (100.0, 101.0, 0.5)  # no EMG: must not count
    folder = write_result(tmp_path / "r", "J7", excitations=ex)
    table = build_table2(read_results([folder]), read_targets(targets_dir))
    assert table.value("emg_timing", "J7") == pytest.approx(10.0, abs=1e-9)


def test_disagreement_with_rms_file_is_logged(tmp_path, caplog):
    targets_dir = write_targets(tmp_path / "t")
    folder = write_result(tmp_path / "r", "J2", rms_override={"crank_torque": 99.0})
    with caplog.at_level(logging.WARNING, logger="cyclecli.report.tables"):
        table = build_table2(read_results([folder]), read_targets(targets_dir))
    assert "crank_torque" in caplog.text and "rms_errors.csv" in caplog.text
    assert table.value("crank_torque", "J2") != 99.0


def test_markdown_and_csv_round_trip(tmp_path):
    targets_dir, dirs = study(tmp_path)
    table = build_table2(read_results(dirs), read_targets(targets_dir))
    paths = write_table2(table, tmp_path / "out", paper=read_paper_table2())
    assert [p.name for p in paths] == ["table2.md", "table2.csv", "table2_normalised.md", "table2_normalised.csv",
                                       "table2_paper.md", "table2_paper.csv"]
    back = pd.read_csv(tmp_path / "out" / "table2.csv").set_index("quantity")
    assert list(back.index) == list(PHYSICAL_ROWS)
    for row in PHYSICAL_ROWS:
        for c in table.criteria:
            assert back.loc[row, c] == pytest.approx(table.value(row, c), rel=1e-12)
    norm = pd.read_csv(tmp_path / "out" / "table2_normalised.csv")
    for form in ("pct_of_range", "sd_units"):
        sub = norm[norm["form"] == form].set_index("quantity")
        assert list(sub.index) == list(TABLE2_ROWS)
        for c in table.criteria:
            assert sub.loc["total", c] == pytest.approx(table.value("total", c, form), rel=1e-12)
    md = table2_markdown(table)
    assert "| Pedal force Fy | N |" in md and "Total" not in md.replace("Sub-total", "")
    assert table2_csv(table).splitlines()[0] == "quantity,unit,J6,J7"


def test_missing_emg_table_gives_na_without_failing(tmp_path):
    targets_dir = write_targets(tmp_path / "t", with_emg=False)
    folder = write_result(tmp_path / "r", "J6")
    table = build_table2(read_results([folder]), read_targets(targets_dir))
    # falls back to the optimiser's own value
    assert table.value("emg_timing", "J6") == pytest.approx(
        pd.read_csv(folder / "rms_errors.csv").set_index("quantity").loc["emg_timing", "rms"])


def test_user_criteria_sorted_after_paper_criteria(tmp_path):
    targets_dir = write_targets(tmp_path / "t")
    dirs = [write_result(tmp_path / c, c) for c in ("mine", "J7", "J10", "J2")]
    table = build_table2(read_results(dirs), read_targets(targets_dir))
    assert table.criteria == ("J2", "J7", "J10", "mine")


def test_duplicate_criterion_and_missing_column_are_user_errors(tmp_path):
    write_targets(tmp_path / "t")
    a = write_result(tmp_path / "a", "J7")
    b = write_result(tmp_path / "b", "J7")
    with pytest.raises(UserInputError, match="criterion"):
        read_results([a, b])
    df = pq.read_table(a / "tracking.parquet").to_pandas().drop(columns=["target_mean"])
    write_table(df, a / "tracking.parquet", kind="tracking_result", schema_version=1)
    with pytest.raises(UserInputError, match=r"tracking.parquet \[target_mean\]"):
        read_results([a])


def test_results_against_other_targets_are_flagged(tmp_path, caplog):
    from cyclecli.report.build import check_same_targets

    targets_dir, dirs = study(tmp_path, criteria=("J7",))
    targets = read_targets(targets_dir)
    res = read_results(dirs)[0]
    assert check_same_targets(res, targets)
    other = write_targets(tmp_path / "other")
    df, meta = read_table(other / "targets.parquet")
    df.loc[df["quantity"] == "hip_moment", "mean"] += 5.0
    write_table(df, other / "targets.parquet", kind="targets", schema_version=1, sd_floor=meta["sd_floor"])
    with caplog.at_level(logging.WARNING):
        assert not check_same_targets(res, read_targets(other))
    assert "hip_moment" in caplog.text


SEED = Path(__file__).resolve().parents[2] / "shared" / "seed" / "000_fcfd1c8826647193.txt"


def test_paper_table2_transcription_is_consistent():
    """The typed transcription: totals are the column sums (to the paper's rounding), 7 criteria, 9 rows."""
    paper = read_paper_table2()
    assert paper.criteria == ("J1", "J2", "J3", "J4", "J5", "J6", "J7")
    transcribed = (importlib.resources.files("cyclecli") / "data" / PAPER_TABLE2_FILE).read_text().splitlines()
    assert tuple(line.split(",")[0] for line in transcribed[1:]) == TABLE2_ROWS  # one row list, the paper's order
    for c in paper.criteria:
        rows = sum(paper.value(r, c) for r in TABLE2_ROWS[:-1])
        assert rows == pytest.approx(paper.value("total", c), abs=0.15)
    assert paper.value("pedal_angle", "J1") == 22.5 and paper.value("total", "J7") == 66.3
    # why the paper's rows cannot all be N and N m: the crank torque error of the force rows is at most
    # r |dF| (0.17 m crank), far below the printed crank torque row for most criteria
    over = [c for c in paper.criteria
            if paper.value("crank_torque", c) > 0.17 * math.hypot(paper.value("pedal_force_x", c),
                                                                   paper.value("pedal_force_y", c))]
    assert over == ["J1", "J3", "J4", "J5", "J6", "J7"]


@pytest.mark.skipif(not SEED.exists(), reason="../shared not present")
def test_paper_table2_transcription_matches_the_seed_text():
    lines = SEED.read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Quantity\tJ1"))
    paper = read_paper_table2()
    for line, row in zip(lines[start + 1:start + 10], TABLE2_ROWS, strict=True):
        label, *nums = line.split("\t")
        assert label == paper.labels[row]
        assert tuple(float(v) for v in nums) == paper.values[row]


def test_paper_comparison_sets_the_paper_beside_our_percentage_form(tmp_path):
    targets_dir, dirs = study(tmp_path, criteria=("J6", "J7", "J9"))
    table = build_table2(read_results(dirs), read_targets(targets_dir))
    paper = read_paper_table2()
    rows = dict(paper_comparison_rows(table, paper))
    for row in TABLE2_ROWS:
        (c6, p6, _), (c7, p7, o7), (c9, p9, _) = rows[row]
        assert (c6, c7, c9) == ("J6", "J7", "J9")
        assert p6 == paper.value(row, "J6") and p7 == paper.value(row, "J7") and math.isnan(p9)
        assert o7 == table.value(row, "J7", "pct_of_range")


def test_without_emg_targets_the_optimisers_normalised_emg_rows_are_used(tmp_path):
    targets_dir = write_targets(tmp_path / "t", with_emg=False)
    folder = write_result(tmp_path / "r", "J7")
    rms = pd.read_csv(folder / "rms_errors.csv")
    rms["rms_pct_of_range"] = 1.5
    rms["rms_sd_units"] = 0.25
    rms.to_csv(folder / "rms_errors.csv", index=False)
    table = build_table2(read_results([folder]), read_targets(targets_dir))
    assert table.value("emg_timing", "J7", "pct_of_range") == 1.5
    assert table.value("emg_timing", "J7", "sd_units") == 0.25
    assert table.value("emg_timing", "J7") == pytest.approx(rms.set_index("quantity").loc["emg_timing", "rms"])
