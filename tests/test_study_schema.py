"""The study's pipeline keys and optimisation variants (no optimisation runs here)."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import PROJECT_ROOT

from cyclecli.cli.main import cli
from cyclecli.errors import UserInputError
from cyclecli.optimize.criteria import TrackingTargets, emg_arrays_from_groups
from cyclecli.optimize.problem import ProblemSettings
from cyclecli.pipeline.schema import load_pipeline
from cyclecli.pipeline.stages import build_stages, optimize_runs, write_run_config
from cyclecli.stages.optimize import load_optimize_config

HEAD = '[pipeline]\nname = "t"\noutput_dir = "out"\n\n[optimize]\ncriteria = ["J6", "J7", "JNEG"]\ntargets = "tg"\n'


def _pipe(tmp_path, body):
    (tmp_path / "tg").mkdir(exist_ok=True)
    p = tmp_path / "p.toml"
    p.write_text(HEAD + body)
    return p


def test_study_runs_and_stages(tmp_path):
    start = tmp_path / "start.toml"
    start.write_text((PROJECT_ROOT / "pipelines" / "start_points" / "late.toml").read_text())
    p = _pipe(tmp_path, 'seeds = [3, 4]\n\n[study]\nstart_points = ["start.toml"]\npeak_force_scales = [0.9, 1.1]\n'
                        'emg_window_sd = 2.0\ninitial_states = [{ name = "slow", cadence_rpm = 80.0 }]\n')
    runs = optimize_runs(load_pipeline(p))
    labels = [r.label for r in runs]
    assert labels == ["J6_s3", "J6_s4", "J7_s3", "J7_s4", "JNEG_s3", "JNEG_s4", "J7_start1", "J6_fmax090",
                      "J7_fmax090", "J6_fmax110", "J7_fmax110", "J6_emgwindow"]
    # the sensitivity runs use the first seed and vary one configuration key each
    by = {r.label: r for r in runs}
    assert by["J7_fmax110"].seed == 3 and by["J7_fmax110"].overrides == {"peak_force_scale": 1.1}
    assert by["J6_emgwindow"].overrides == {"problem.emg_window_sd": 2.0}
    assert by["J7_start1"].overrides == {"initial": str(start.resolve())}
    keys = [s.key for s in build_stages(load_pipeline(p))]
    assert keys[-2:] == ["study.initial_state", "study.report"]
    # study.report depends on every optimisation
    report = build_stages(load_pipeline(p))[-1]
    assert {f"optimize.{x}" for x in labels} <= set(report.produced_by.values())


@pytest.mark.parametrize("body, key", [
    ('seed = 1\nseeds = [1, 2]\n', "optimize.seed"),
    ('\n[study]\ncolour = "red"\n', "study.colour"),
    ('\n[study]\npeak_force_scales = [1.0]\n', "study.peak_force_scales"),
    ('\n[study]\nnegative_work_criteria = ["J1"]\n', "study.negative_work_criteria"),
    ('\n[study]\ninitial_states = [{ name = "a", speed = 3 }]\n', "speed"),
])
def test_bad_study_keys_are_one_line_errors(tmp_path, body, key):
    p = _pipe(tmp_path, body)
    r = CliRunner().invoke(cli, ["run", str(p), "--dry-run"])
    assert r.exit_code == 2, r.output
    assert key in r.output and "Traceback" not in r.output


def test_run_config_applies_overrides_to_the_base(tmp_path):
    base = tmp_path / "base.toml"
    (tmp_path / "x.toml").write_text((PROJECT_ROOT / "pipelines" / "start_points" / "late.toml").read_text())
    base.write_text('revolutions = 3\ninitial = "x.toml"\n[anneal]\nns = 2\n[problem]\ncadence_band_rpm = 3.0\n')
    d = tmp_path / "run"
    d.mkdir()
    out = write_run_config(d / "run_config.toml", base=base,
                           overrides={"problem.emg_window_sd": 2.0, "peak_force_scale": 0.9})
    cfg = load_optimize_config(out)
    assert cfg.revolutions == 3 and cfg.anneal.ns == 2 and cfg.problem.cadence_band_rpm == 3.0
    assert cfg.problem.emg_window_sd == 2.0 and cfg.peak_force_scale == 0.9
    assert cfg.initial == str((tmp_path / "x.toml").resolve())
    with pytest.raises(UserInputError, match="peak_force_scale"):
        load_optimize_config(write_run_config(d / "bad.toml", base=None, overrides={"peak_force_scale": 5.0}))


def test_emg_window_bounds_are_per_group():
    n = 100
    on, on_sd, off, off_sd = emg_arrays_from_groups({"GMAX": (340.0, 15.0, 130.0, 10.0),
                                                     "HAMS": (10.0, 20.0, 240.0, 20.0)})
    t = TrackingTargets(np.arange(n) * 3.6, np.zeros((7, n)), np.ones((7, n)), on, on_sd, off, off_sd)
    lo, hi = ProblemSettings(emg_window_sd=2.0).full_bounds(t)
    lo0, hi0 = ProblemSettings().full_bounds(t)
    g = {"PSOAS": 0, "GMAX": 1, "HAMS": 3, "BFsh": 5}
    assert (lo[g["GMAX"]], hi[g["GMAX"]]) == (310.0, 370.0)          # onset 340 +- 2 x 15, across TDC
    assert (lo[9 + g["GMAX"]], hi[9 + g["GMAX"]]) == (110.0, 150.0)  # offset 130 +- 2 x 10
    assert (lo[g["BFsh"]], hi[g["BFsh"]]) == (-30.0, 50.0)          # BFsh carries the HAMS timing
    assert (lo[g["PSOAS"]], hi[g["PSOAS"]]) == (lo0[0], hi0[0])    # no EMG: the global box
    np.testing.assert_array_equal(lo[18:], lo0[18:])                 # magnitudes unchanged
    with pytest.raises(ValueError):
        ProblemSettings(emg_window_sd=2.0).full_bounds()


def test_peak_force_scale_scales_every_actuator_and_changes_the_simulation():
    from cyclecli.model.musculotendon.parameters import MP_PEAK_FORCE
    from cyclecli.optimize.parallel import ModelBatchSimulator

    base, scaled = ModelBatchSimulator(), ModelBatchSimulator(peak_force_scale=1.1)
    np.testing.assert_allclose(scaled.compiled.muscle_params[:, MP_PEAK_FORCE],
                               1.1 * base.compiled.muscle_params[:, MP_PEAK_FORCE], rtol=1e-15)
    np.testing.assert_array_equal(np.delete(scaled.compiled.muscle_params, MP_PEAK_FORCE, axis=1),
                                  np.delete(base.compiled.muscle_params, MP_PEAK_FORCE, axis=1))
