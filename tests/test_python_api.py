"""docs/python-api.md: its example runs and returns DataFrames; the API gives the same files as the CLI."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import PROJECT_ROOT

from cyclecli import api
from cyclecli.cli.main import cli
from cyclecli.errors import UserInputError


def _doc_example() -> str:
    text = (PROJECT_ROOT / "docs" / "python-api.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "docs/python-api.md should hold exactly one runnable python block"
    return blocks[0]


def test_doc_example_runs_and_returns_dataframes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the example must not write into the working directory
    namespace: dict = {}
    exec(compile(_doc_example(), "docs/python-api.md", "exec"), namespace)  # noqa: S102
    proc, ids, sim, opt, rep = (namespace[k] for k in ("proc", "ids", "sim", "opt", "rep"))
    for df in (proc.summary, ids.targets, sim.last_revolution, sim.history, opt.tracking, opt.rms_errors,
               rep.table2, rep.table2_normalised):
        assert isinstance(df, pd.DataFrame) and len(df) > 0
    assert len(proc.summary) == 6 and (proc.summary["n_accepted"] > 0).all()
    assert ids.n_subjects == 6
    assert sim.status == "ok" and len(sim.revolutions) == 2
    assert opt.n_eval >= 40 and np.isfinite(opt.j)
    assert "J7" in rep.table2.columns
    assert "total" not in rep.table2.index  # no sum across units in the physical form
    assert np.isfinite(rep.table2_normalised.loc[("pct_of_range", "total"), "J7"])
    assert list(tmp_path.iterdir()) == []


def test_process_in_memory_equals_cli_files(tmp_path, sample_data_dir):
    trial = sample_data_dir / "S01_T1.toml"
    mem = api.process(trial)
    assert mem.paths == () and mem.out_dir is None
    r = CliRunner().invoke(cli, ["process", str(trial), "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    disk = pd.read_parquet(tmp_path / "S01_T1.cycles.parquet")
    pd.testing.assert_frame_equal(mem.cycles["S01_T1"], disk, check_exact=True)
    ts = pd.read_parquet(tmp_path / "S01_T1.timeseries.parquet")
    pd.testing.assert_frame_equal(mem.timeseries["S01_T1"], ts, check_exact=True)


def test_simulate_inputs_agree(tmp_path):
    from cyclecli.io.excitations import read_excitations

    path = api.example_excitations()
    a = api.simulate(path, revolutions=1, out_dir=tmp_path / "a")
    b = api.simulate(read_excitations(path).to_vector(), revolutions=1)
    pd.testing.assert_frame_equal(a.last_revolution, b.last_revolution, check_exact=True)
    assert (tmp_path / "a" / "last_revolution.parquet").exists()


def test_user_errors(tmp_path):
    with pytest.raises(UserInputError):
        api.process(tmp_path / "missing.toml")
    with pytest.raises(UserInputError, match="not written"):
        api.inverse_dynamics(api.ProcessOutput(pd.DataFrame(), {}, {}, None, ()), out_dir=tmp_path)
    with pytest.raises(UserInputError):
        api.simulate(api.example_excitations(), revolutions=0)
