"""`cyclecli run`: skipping, --force, --only and malformed pipelines through the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from fixtures_results import write_result
from test_pipeline_schema import report_pipeline

from cyclecli.cli.main import cli


def invoke(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_run_skip_force_and_rerun_on_change(tmp_path):
    p = report_pipeline(tmp_path, extra='formats = ["png"]')
    r = invoke("run", str(p))
    assert r.exit_code == 0, r.output
    report = tmp_path / "out" / "report"
    assert (report / "table2.csv").exists() and (report / "figure3_tracking.png").stat().st_size > 0
    state = json.loads((tmp_path / "out" / "pipeline_state.json").read_text())
    first = state["stages"]["report"]["finished_utc"]
    mtime = (report / "table2.csv").stat().st_mtime_ns

    r = invoke("run", str(p))
    assert r.exit_code == 0 and "up to date, skipped" in r.output
    assert (report / "table2.csv").stat().st_mtime_ns == mtime

    r = invoke("run", str(p), "--force")
    assert r.exit_code == 0 and "running (--force)" in r.output
    assert (report / "table2.csv").stat().st_mtime_ns != mtime

    # a result file changes -> the report reruns and its Table 2 follows
    write_result(tmp_path / "results" / "J7", "J7", error_scale=3.0, seed=7)
    r = invoke("run", str(p))
    assert r.exit_code == 0 and "inputs or parameters changed" in r.output
    assert json.loads((tmp_path / "out" / "pipeline_state.json").read_text())["stages"]["report"][
        "finished_utc"] >= first
    import pandas as pd
    t2 = pd.read_csv(report / "table2.csv").set_index("quantity")
    tr = pd.read_parquet(tmp_path / "results" / "J7" / "tracking.parquet")
    fy = tr[tr["quantity"] == "pedal_force_y"]
    # the RMS of eq. 4's tracking error; rel 1e-12: pandas' and numpy's reductions may sum in another order
    assert t2.loc["pedal_force_y", "J7"] == pytest.approx(
        np.sqrt(np.mean((fy["simulated"] - fy["target_mean"]) ** 2)), rel=1e-12)


def test_changed_option_reruns(tmp_path):
    p = report_pipeline(tmp_path, extra='formats = ["png"]')
    assert invoke("run", str(p)).exit_code == 0
    p.write_text(p.read_text().replace('formats = ["png"]', 'formats = ["png"]\nmuscle_criterion = "J6"'))
    r = invoke("run", str(p))
    assert r.exit_code == 0 and "running" in r.output
    assert (tmp_path / "out" / "report" / "muscles_J6_work.png").exists()
    assert not (tmp_path / "out" / "report" / "muscles_J7_work.png").exists()   # no stale files


def test_malformed_pipeline_exit_2_names_key(tmp_path):
    p = report_pipeline(tmp_path, extra="colour = 3")
    r = invoke("run", str(p))
    assert r.exit_code == 2
    assert "report.colour" in r.output and "Traceback" not in r.output
    r = invoke("run", str(tmp_path / "missing.toml"))
    assert r.exit_code == 2 and "missing.toml" in r.output


def test_only_unknown_stage_exit_2(tmp_path):
    p = report_pipeline(tmp_path)
    r = invoke("run", str(p), "--only", "optimize")
    assert r.exit_code == 2 and "matches no stage" in r.output
