"""`cyclecli warmup`: compiles (or loads) the hot path; afterwards numba's cache holds the step loop."""

from __future__ import annotations

from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.model import simulate as S
from cyclecli.model.integrate import integrate_steps


def test_warmup_compiles_the_hot_path_into_the_cache():
    res = CliRunner().invoke(cli, ["warmup"])
    assert res.exit_code == 0, res.output
    assert "model ready in" in res.output
    assert S.hot_path_cached() is True
    assert integrate_steps.signatures  # compiled or loaded in this process


def test_warmup_is_listed_in_the_help():
    res = CliRunner().invoke(cli, ["--help"])
    assert res.exit_code == 0 and "warmup" in res.output
