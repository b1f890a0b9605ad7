"""Musculotendon parameter sets and curve constants as model data: NH98 Table 1, the delp1990 alternative, and
the compiled model reading its curve constants from the data file (not from literature defaults)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cyclecli.conventions import MUSCLE_NAMES
from cyclecli.errors import UserInputError
from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model
from cyclecli.model.musculotendon.curves import CurveSet, HillCurves
from cyclecli.model.musculotendon.data import DEFAULT_DATA_FILE, MuscleSet, ParameterSet, load_hill_curves

TABLE1 = Path(__file__).resolve().parent / "data" / "nh98_table1.csv"


def _table1_rows():
    with open(TABLE1, encoding="utf-8") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def test_default_parameter_set_is_table1_exactly():
    """All 60 numbers of NH98 Table 1 (typed from the paper into tests/data/nh98_table1.csv)."""
    rows = _table1_rows()
    assert len(rows) == 15 and sorted(r["actuator"] for r in rows) == sorted(MUSCLE_NAMES)
    ms = MuscleSet.neptune_hull_1998()
    n = 0
    for r in rows:
        i = MUSCLE_NAMES.index(r["actuator"])
        assert ms.peak_isometric_force_N[i] == float(r["peak_isometric_force_N"]), r["row"]
        assert ms.optimal_fiber_length_m[i] == float(r["optimal_fiber_length_m"]), r["row"]
        assert ms.tendon_slack_length_m[i] == float(r["tendon_slack_length_m"]), r["row"]
        assert np.degrees(ms.pennation_at_optimal_rad[i]) == pytest.approx(float(r["pennation_deg"]), abs=1e-12)
        n += 4
    assert n == 60
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    assert rec["parameter_sets"]["default"] == "neptune_hull_1998"
    assert "Table 1" in rec["parameter_sets"]["neptune_hull_1998"]["source"]
    for r in rows:
        assert rec["parameter_sets"]["neptune_hull_1998"]["muscles"][r["actuator"]]["table1_row"] == r["row"]


def test_delp1990_set_is_the_lumped_actuator_table_and_differs_from_table1():
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    delp = MuscleSet.delp1990()
    for i, a in enumerate(rec["actuators"]):
        assert delp.peak_isometric_force_N[i] == a["peak_isometric_force_N"]
        assert delp.tendon_slack_length_m[i] == a["tendon_slack_length_m"]
        assert delp.pennation_at_optimal_rad[i] == pytest.approx(a["pennation_at_optimal_rad"], rel=1e-14)
    nh = MuscleSet.neptune_hull_1998()
    assert MuscleSet.from_parameter_set("delp1990").peak_isometric_force_N.tolist() == \
        delp.peak_isometric_force_N.tolist()
    assert not np.array_equal(nh.peak_isometric_force_N, delp.peak_isometric_force_N)
    assert nh.components == delp.components  # geometry is shared


def test_nh98_forces_delp_lengths_set_follows_its_rule():
    """Forces and pennation read from the transcribed Table 1 CSV; lengths equal delp1990's; geometry shared."""
    rows = _table1_rows()
    mixed = MuscleSet.nh98_forces_delp_lengths()
    delp = MuscleSet.delp1990()
    nh = MuscleSet.neptune_hull_1998()
    assert MuscleSet.from_parameter_set(ParameterSet.NH98_FORCES_DELP_LENGTHS).peak_isometric_force_N.tolist() == \
        mixed.peak_isometric_force_N.tolist()
    for r in rows:
        i = MUSCLE_NAMES.index(r["actuator"])
        assert mixed.peak_isometric_force_N[i] == float(r["peak_isometric_force_N"]), r["row"]
        assert np.degrees(mixed.pennation_at_optimal_rad[i]) == pytest.approx(float(r["pennation_deg"]), abs=1e-12)
    assert mixed.optimal_fiber_length_m.tolist() == delp.optimal_fiber_length_m.tolist()
    assert mixed.tendon_slack_length_m.tolist() == delp.tendon_slack_length_m.tolist()
    assert mixed.components == delp.components
    # the rule makes a set distinct from both parents (24,757 N of Table 1, not Delp's 19,031 N)
    assert mixed.peak_isometric_force_N.sum() == pytest.approx(24757.0, abs=1e-9)
    assert delp.peak_isometric_force_N.sum() == pytest.approx(19031.0, abs=1e-6)
    assert not np.array_equal(mixed.tendon_slack_length_m, nh.tendon_slack_length_m)
    # lengths scale with the rider, forces and angles do not
    s = 1.79 / 1.80
    scaled = MuscleSet.nh98_forces_delp_lengths(geometry_scale=s)
    np.testing.assert_allclose(scaled.tendon_slack_length_m, s * delp.tendon_slack_length_m, rtol=1e-15)
    assert scaled.peak_isometric_force_N.tolist() == mixed.peak_isometric_force_N.tolist()
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    entry = rec["parameter_sets"]["nh98_forces_delp_lengths"]
    assert "Table 1" in entry["source"] and "delp1990" in entry["source"]
    for r in rows:
        assert entry["muscles"][r["actuator"]]["table1_row"] == r["row"]


def test_nh98_forces_delp_lengths_pedals_the_example_with_more_power():
    """Selectable in the model; on the shipped example (tuned for delp1990) the stronger set (24,757 vs 19,031 N,
    same lengths) pedals and delivers more crank power from the same excitations."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model import simulate as S

    base = load_model()
    pat = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml")
    res = {}
    for ps in (ParameterSet.DELP1990, ParameterSet.NH98_FORCES_DELP_LENGTHS):
        m = base.replace(muscles=dataclasses.replace(base.tables.muscles, parameter_set=ps))
        res[ps] = S.simulate(m, pat, revolutions=2)
        assert res[ps].ok, ps
    delp, mixed = res[ParameterSet.DELP1990], res[ParameterSet.NH98_FORCES_DELP_LENGTHS]
    assert mixed.mean_power_W_per_revolution[-1] > 1.1 * delp.mean_power_W_per_revolution[-1]
    # the surplus over the brake accelerates the flywheel
    assert np.diff(mixed.cadence_rpm_per_revolution)[0] > np.diff(delp.cadence_rpm_per_revolution)[0] + 0.1


def test_shipped_parameter_sets_are_what_the_builder_writes():
    """The data file's tables are regenerated by build_muscle_data (no hand edits drifting from the rule)."""
    from cyclecli.model.build_muscle_data import parameter_sets_record

    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    assert rec["parameter_sets"] == parameter_sets_record(rec["actuators"])
    assert set(rec["parameter_sets"]) - {"default"} == {p.value for p in ParameterSet}


def test_parameter_set_and_curves_are_model_config_choices(tmp_path):
    m = load_model()
    assert m.tables.muscles.parameter_set in tuple(ParameterSet)
    assert m.tables.muscles.muscle_curves is CurveSet.SIMM_SCHUTTE1993
    text = DEFAULT_MODEL_FILE.read_text().replace('muscle_curves = "simm_schutte1993"', 'muscle_curves = "thelen"')
    bad = tmp_path / "model.toml"
    bad.write_text(text)
    with pytest.raises(UserInputError, match="muscle_curves"):
        load_model(bad)


def test_curves_of_the_data_file():
    simm = load_hill_curves(curve_set="simm_schutte1993")
    assert simm == HillCurves.simm_schutte1993()
    thelen = load_hill_curves(curve_set="thelen2003")
    assert thelen == HillCurves.thelen2003()
    assert HillCurves.neptune_hull_1998() == simm


def _modified_data(tmp_path, edit):
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    edit(rec)
    p = tmp_path / "muscles.json"
    p.write_text(json.dumps(rec))
    return p


def test_compiled_model_takes_curve_constants_from_the_model_data(tmp_path):
    """The trap: a changed v_max (or damping) in the data file must change the compiled model and the motion."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model import simulate as S
    from cyclecli.model.musculotendon.parameters import C_DAMPING, C_VMAX

    base = load_model()
    p = _modified_data(tmp_path, lambda r: r["curves"]["common"].update(max_contraction_velocity_lopt_s=6.0,
                                                                         damping_norm=0.05))
    changed = dataclasses.replace(base, muscle_file=p)
    cm0 = S.compile_model(base)
    cm1 = S.compile_model(changed)
    assert cm0.curve_params[C_VMAX] == 10.0 and cm1.curve_params[C_VMAX] == 6.0
    assert cm1.curve_params[C_DAMPING] == 0.05
    pat = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml")
    r0 = S.simulate(base, pat, revolutions=1)
    r1 = S.simulate(changed, pat, revolutions=1)
    assert r0.ok and r1.ok
    diff = np.max(np.abs(r0.last_revolution["crank_torque_Nm"] - r1.last_revolution["crank_torque_Nm"]))
    assert diff > 1.0


def test_every_curve_constant_of_the_model_data_reaches_the_compiled_model(tmp_path):
    """compile_model takes the whole curve vector from the data file (model_curve_parameters): a changed
    force-velocity, passive or tendon-knot constant appears in the compiled slots, nothing else changes."""
    from cyclecli.model import simulate as S
    from cyclecli.model.musculotendon.data import model_curve_parameters
    from cyclecli.model.musculotendon.parameters import C_FV_A, C_FV_ECC_D, C_FV_ECC_MAX, C_PE_RATE, C_T_N, C_T_OFF

    def edit(r):
        r["curves"]["common"].update(fv_curvature=0.2, fv_eccentric_max=1.5)
        r["curves"]["simm_schutte1993"]["passive_fl_exp_rate"] = 7.0
        r["curves"]["simm_schutte1993"]["tendon_knots"]["y"][-5] *= 1.01

    base = load_model()
    changed = dataclasses.replace(base, muscle_file=_modified_data(tmp_path, edit))
    p0, p1 = S.compile_model(base).curve_params, S.compile_model(changed).curve_params
    _, expected = model_curve_parameters(changed.muscle_file, curve_set=CurveSet.SIMM_SCHUTTE1993)
    np.testing.assert_array_equal(p1, expected)
    assert (p1[C_FV_A], p1[C_FV_ECC_MAX], p1[C_PE_RATE]) == (0.2, 1.5, 7.0)
    tendon = slice(int(p1[C_T_OFF]), int(p1[C_T_OFF]) + 5 * int(p1[C_T_N]))
    assert not np.array_equal(p0[tendon], p1[tendon])
    other = np.ones(p0.size, dtype=bool)
    other[[C_FV_A, C_FV_ECC_MAX, C_PE_RATE, C_FV_ECC_D]] = False  # d = k_ecc A / (A + 1) follows from A
    other[tendon] = False
    np.testing.assert_array_equal(p0[other], p1[other])


def test_thelen_curves_selectable_change_the_compiled_curves():
    from cyclecli.model import simulate as S
    from cyclecli.model.musculotendon.parameters import C_KIND

    base = load_model()
    thelen = base.replace(muscles=dataclasses.replace(base.tables.muscles, muscle_curves=CurveSet.THELEN2003))
    assert S.compile_model(base).curve_params[C_KIND] == 1.0
    assert S.compile_model(thelen).curve_params[C_KIND] == 0.0


def test_bad_parameter_and_curve_records_are_one_line_errors(tmp_path):
    p = _modified_data(tmp_path, lambda r: r["parameter_sets"]["neptune_hull_1998"]["muscles"].pop("soleus"))
    with pytest.raises(UserInputError, match=r"parameter_sets\.neptune_hull_1998\.muscles\.soleus"):
        MuscleSet.neptune_hull_1998(path=p)
    MuscleSet.delp1990(path=p)  # the other tables are intact
    MuscleSet.nh98_forces_delp_lengths(path=p)
    p = _modified_data(tmp_path, lambda r: r["parameter_sets"].pop("nh98_forces_delp_lengths"))
    with pytest.raises(UserInputError, match=r"parameter_sets\.nh98_forces_delp_lengths"):
        MuscleSet.nh98_forces_delp_lengths(path=p)
    p = _modified_data(tmp_path, lambda r: r["curves"]["simm_schutte1993"].update(active_fl_knots={"x": [1, 0],
                                                                                                   "y": [0, 1]}))
    with pytest.raises(UserInputError, match="curves"):
        load_hill_curves(p, curve_set="simm_schutte1993")
    p = _modified_data(tmp_path, lambda r: r["curves"]["common"].update(no_such_constant=1.0))
    with pytest.raises(UserInputError, match="curves"):
        load_hill_curves(p)


def test_muscle_tables_are_defined_once():
    """Actuator names, groups and the EMG group map live in conventions.py only (others import them), and the
    compiled model's curve constants have one packing (HillCurves.as_array) and one entry (model_curve_parameters)."""
    import ast

    import cyclecli

    root = Path(cyclecli.__file__).resolve().parent
    single = {"MUSCLE_NAMES": "conventions.py", "MUSCLE_GROUPS": "conventions.py", "EMG_GROUP_OF": "conventions.py",
              "EXCITATION_GROUPS": "conventions.py", "RMS_ROWS": "optimize/criteria.py"}
    found = {name: [] for name in single}
    calls = []
    for path in root.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    if isinstance(t, ast.Name) and t.id in found:
                        found[t.id].append(path.relative_to(root).as_posix())
            if isinstance(node, ast.Attribute) and node.attr == "as_array" and path.name != "data.py":
                calls.append(path.relative_to(root).as_posix())
    assert found == {name: [where] for name, where in single.items()}
    assert calls == []  # the model's curve vector is built in musculotendon/data.py only
