"""The README's quickstart pipeline, end to end, as CI runs it.

The pipeline file is the shipped ``pipelines/quickstart.toml``; its paths are redirected so that the test writes
into a temporary folder instead of the repository, and its evaluation budget is cut from 3000 to
:data:`TEST_MAXEVL` per criterion: the subject is the wiring of the stages (every output written, Table 2 and
the figures built from the results, a re-run skips everything), not the optimum, and the shipped budget took
10-11 of the suite's 26 minutes on a loaded machine. The shipped budget's run time is measured in README.md.
"""

from __future__ import annotations

import csv
import re

from click.testing import CliRunner
from conftest import PROJECT_ROOT

from cyclecli.cli.main import cli
from cyclecli.config import load_toml

TEST_MAXEVL = 300


def _redirected_pipeline(tmp_path):
    text = (PROJECT_ROOT / "pipelines" / "quickstart.toml").read_text()
    text, n = re.subn(r"(?m)^maxevl\s*=\s*\d+", f"maxevl = {TEST_MAXEVL}", text)
    assert n == 1, "the quickstart pipeline has no [optimize] maxevl to cut"
    sample = (PROJECT_ROOT / "sample_data").as_posix()
    text = text.replace('"../sample_data', f'"{sample}')
    text = re.sub(r'output_dir\s*=\s*"[^"]*"', f'output_dir = "{(tmp_path / "out").as_posix()}"', text)
    p = tmp_path / "quickstart.toml"
    p.write_text(text)
    return p


def test_quickstart_pipeline_end_to_end(tmp_path):
    pipeline = _redirected_pipeline(tmp_path)
    cfg = load_toml(pipeline)
    criteria = cfg["optimize"]["criteria"]

    r = CliRunner().invoke(cli, ["run", str(pipeline)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "out"

    # Table 2: one column per criterion, every row finite and positive
    with open(out / "report" / "table2.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for c in criteria:
        assert c in header
    first = header.index(criteria[0])
    body = {row[0]: row[first:] for row in rows[1:]}
    assert len(body) >= 9  # seven quantities, EMG timing, total
    for values in body.values():
        for v in values:
            if v not in ("", "nan"):
                assert float(v) >= 0.0

    # figures exist and are not empty
    for name in ("figure3_tracking.png", "figure4_emg_timing.png", "figure5_excitation_magnitudes.png"):
        matches = list((out / "report").glob(name.split(".")[0] + "*"))
        assert matches, f"{name} not written"
        assert all(m.stat().st_size > 1000 for m in matches)

    # every criterion's result folder holds the optimal excitations and its RMS table
    for c in criteria:
        d = out / "optimize" / c
        assert (d / "excitations.toml").is_file()
        assert (d / "rms_errors.csv").is_file()

    # (the README's "about 5 minutes on 2 cores" is a measurement on an idle machine, not a test condition: a
    #  loaded machine with a cold numba cache is slower and still correct)

    # a second run finds everything up to date: it skips all stages and rewrites nothing
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    r2 = CliRunner().invoke(cli, ["run", str(pipeline)])
    assert r2.exit_code == 0, r2.output
    assert "skip" in r2.output.lower() or "up to date" in r2.output.lower()
    assert {p: p.stat().st_mtime_ns for p in written} == written
