"""Issue 21 item 6: a model file names its muscle parameter set; the compiled model has one source of the muscle
parameters, and every other view is derived from it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cyclecli.errors import UserInputError
from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model
from cyclecli.model.musculotendon.parameters import MP_PEAK_FORCE, MP_THICKNESS, muscle_table_from_set
from cyclecli.model.simulate import compile_model, packed_muscle_params


def test_model_file_without_parameter_set_is_an_error_naming_file_and_key(tmp_path):
    text = DEFAULT_MODEL_FILE.read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("parameter_set")]
    assert len(lines) == len(text.splitlines()) - 1
    bad = tmp_path / "model.toml"
    bad.write_text("\n".join(lines) + "\n")
    (tmp_path / "muscles_neptune_hull_1998.json").write_bytes(
        (DEFAULT_MODEL_FILE.parent / "muscles_neptune_hull_1998.json").read_bytes())
    with pytest.raises(UserInputError) as exc:
        load_model(bad)
    msg = str(exc.value)
    assert str(bad) in msg and "muscles.parameter_set" in msg and "no default" in msg


def test_every_shipped_model_file_names_its_parameter_set():
    import tomllib

    for p in DEFAULT_MODEL_FILE.parent.glob("*.toml"):
        raw = tomllib.loads(p.read_text())
        if "muscles" in raw:
            assert "parameter_set" in raw["muscles"], p


def test_compiled_muscle_views_are_derived_from_one_source():
    model = load_model()
    cm = compile_model(model)
    m = model.muscle_set()
    np.testing.assert_array_equal(cm.muscles.peak_isometric_force_N, m.peak_isometric_force_N)
    np.testing.assert_array_equal(cm.muscle_params, muscle_table_from_set(m))
    assert cm.muscle_params.flags.f_contiguous
    # the packed table cannot be set apart from its source
    with pytest.raises(ValueError, match="muscle_params"):
        dataclasses.replace(cm, muscle_params=np.zeros_like(cm.muscle_params))
    with pytest.raises(TypeError):
        type(cm)(**{f.name: getattr(cm, f.name) for f in dataclasses.fields(cm)})
    scaled = cm.with_peak_force_scale(1.1)
    np.testing.assert_allclose(scaled.muscles.peak_isometric_force_N, 1.1 * m.peak_isometric_force_N, rtol=1e-15)
    np.testing.assert_array_equal(scaled.muscle_params, packed_muscle_params(scaled.muscles))
    np.testing.assert_allclose(scaled.muscle_params[:, MP_PEAK_FORCE], 1.1 * cm.muscle_params[:, MP_PEAK_FORCE],
                               rtol=1e-15)
    np.testing.assert_array_equal(scaled.muscle_params[:, MP_THICKNESS], cm.muscle_params[:, MP_THICKNESS])
    # the original is untouched
    np.testing.assert_array_equal(cm.muscle_params, muscle_table_from_set(m))


def test_scaling_the_source_changes_what_the_simulation_uses():
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model.batch import simulate_batch
    from cyclecli.optimize.parallel import ModelBatchSimulator

    model = load_model()
    x = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml").to_vector()
    sim = ModelBatchSimulator(revolutions=1, n_grid=50, peak_force_scale=1.1)
    cm = sim.compiled
    assert cm.muscles.peak_isometric_force_N[0] == pytest.approx(1.1 * model.muscle_set().peak_isometric_force_N[0])
    np.testing.assert_array_equal(cm.muscle_params, packed_muscle_params(cm.muscles))
    base = simulate_batch(model, x[None], revolutions=1, n_grid=50, compiled=compile_model(model))
    strong = sim(x[None])
    again = simulate_batch(model, x[None], revolutions=1, n_grid=50,
                           compiled=compile_model(model).with_peak_force_scale(1.1))
    assert base.ok[0] and strong.ok[0]
    # stronger muscles pedal faster against the same brake; the scaled source is what was simulated
    assert strong.mean_cadence_rpm[0] > base.mean_cadence_rpm[0] + 0.1
    np.testing.assert_array_equal(strong.tracked, again.tracked)
