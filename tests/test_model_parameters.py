"""Musculotendon parameter sets and curve constants as model data: NH98 Table 1 on representative paths, the
delp1990 comparison set, and the compiled model reading its curve constants from the data file (not from
literature defaults)."""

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
    """59 of the 60 numbers of NH98 Table 1 (typed from the paper into tests/data/nh98_table1.csv); VAS-3's tendon
    slack length is Delp's vastus medialis value, the departure recorded in the data file (docs/model.md)."""
    rows = _table1_rows()
    assert len(rows) == 15 and sorted(r["actuator"] for r in rows) == sorted(MUSCLE_NAMES)
    ms = MuscleSet.neptune_hull_1998()
    n = 0
    for r in rows:
        i = MUSCLE_NAMES.index(r["actuator"])
        assert ms.peak_isometric_force_N[i] == float(r["peak_isometric_force_N"]), r["row"]
        assert ms.optimal_fiber_length_m[i] == float(r["optimal_fiber_length_m"]), r["row"]
        if r["row"] == "VAS-3":
            assert ms.tendon_slack_length_m[i] == 0.126 != float(r["tendon_slack_length_m"])
        else:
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


def test_each_actuator_rides_the_delp_muscle_its_table1_row_repeats(reference_dir):
    """Equivalent muscles the paper's way (NH98 Methods): one Delp (1990) muscle's line of action per actuator.
    For every row but VAS-1 and VAS-3 the representative's Delp optimal fibre length, pennation and (SIMM leg or
    gait2392) tendon slack length equal the transcribed Table 1 row; VAS-1/VAS-3 carry a path offset instead."""
    ref = json.loads((reference_dir / "geometry" / "delp_sagittal_right_leg.json").read_text())
    delp = {r["muscle"]: r for r in ref["supplementary_not_verified"]["simm_leg_model_muscles"]
            ["parameter_comparison"]}
    delp["semimem_r"] = dict(delp["semimem_r"], Lopt_simm_leg=0.080, Lts_simm_leg=0.359)  # SIMM 4.0 swap
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    acts = {a["name"]: a for a in rec["actuators"]}
    for r in _table1_rows():
        a = acts[r["actuator"]]
        rep = delp[a["representative"]]
        assert a["representative"] in a["components"] and a["representative_reason"], r["row"]
        assert float(r["optimal_fiber_length_m"]) == pytest.approx(rep["Lopt_simm_leg"], abs=3e-3), r["row"]
        assert float(r["pennation_deg"]) == pytest.approx(rep["penn_deg_simm_leg"], abs=2.0), r["row"]
        lts = float(r["tendon_slack_length_m"])
        if r["row"] == "VAS-1":
            # the offset is the difference between Table 1's and Delp's slack length: the same tendon on a path
            # extended in its femur-fixed first segment (proximal origin)
            assert a["path_offset_m"] == pytest.approx(lts - rep["Lts_simm_leg"], abs=1e-12), r["row"]
            assert a["path_offset_m"] > 0.06
        elif r["row"] == "VAS-3":  # the one Table 1 number not in force: Delp's slack length instead
            entry = rec["parameter_sets"]["neptune_hull_1998"]["muscles"][r["actuator"]]
            assert a["path_offset_m"] == 0.0 and entry["departure"]["table1_value"] == lts
            assert entry["departure"]["key"] == "tendon_slack_length_m"
            assert entry["tendon_slack_length_m"] == rep["Lts_simm_leg"] == 0.126
        elif r["row"] == "Psoas":
            assert a["path_offset_m"] == 0.0 and rep["Lts_simm_leg"] < lts < rep["Lts_gait2392"]
        elif r["row"] == "VAS-2":  # 0.157 m (Delp VL's) on vastus intermedius (0.136 m): fits, no offset
            assert a["path_offset_m"] == 0.0 and lts - rep["Lts_simm_leg"] == pytest.approx(0.021, abs=1e-9)
        else:
            assert a["path_offset_m"] == 0.0, r["row"]
            assert lts in (pytest.approx(rep["Lts_simm_leg"], abs=1e-9), pytest.approx(rep["Lts_gait2392"],
                                                                                          abs=1e-9)), r["row"]


def test_shipped_model_rides_table1():
    assert load_model().tables.muscles.parameter_set is ParameterSet.NEPTUNE_HULL_1998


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
    MuscleSet.delp1990(path=p)  # the other table is intact
    p = _modified_data(tmp_path, lambda r: r["parameter_sets"].pop("delp1990"))
    with pytest.raises(UserInputError, match=r"parameter_sets\.delp1990"):
        MuscleSet.delp1990(path=p)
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


def test_example_pattern_keeps_every_fibre_within_half_to_1_6_optimal_length():
    """Table 1 on the representatives' paths (the shipped model) pedals the shipped example with every fibre of
    both legs within 0.5-1.6 l_o over the 4th revolution (the mean paths put the adductor magnus on its stop and
    VAS-3 at up to 1.9 l_o), except two actuators whose Table 1 lengths are exactly Delp's own on Delp's own path:
    the gastrocnemius (medial gastrocnemius, 0.045 / 0.408 m) reaches its fibre stop (0.44 l_o) with a slack
    tendon when the knee is flexed and the ankle plantarflexed, and the iliacus (0.100 / 0.090 m) shortens to
    0.47 l_o at top dead centre (hip flexed ~104 deg); both are held to their stop and 1.6 (docs/muscle-model.md
    1.1; why the upstroke flexors work so short is issue 21 item 4)."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model import simulate as S

    model = load_model()
    ms = MuscleSet.from_parameter_set(model.tables.muscles.parameter_set,
                                      geometry_scale=model.tables.rider.geometry_scale, path=model.muscle_file)
    res = S.simulate(model, read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml"))
    assert res.ok
    ln = res.last_revolution["fiber_length_m"] / np.tile(ms.optimal_fiber_length_m, 2)
    assert ln.shape[1] == 2 * len(MUSCLE_NAMES)
    stop = load_hill_curves(model.muscle_file, curve_set=model.tables.muscles.muscle_curves).min_fiber_length_norm
    lower = {name: (stop * (1 - 1e-6) if name in ("gastrocnemius", "iliacus") else 0.5) for name in MUSCLE_NAMES}
    worst = {MUSCLE_NAMES[k % 15]: (round(ln[:, k].min(), 3), round(ln[:, k].max(), 3)) for k in range(30)
             if not lower[MUSCLE_NAMES[k % 15]] <= ln[:, k].min() <= ln[:, k].max() <= 1.6}
    assert not worst, worst


def test_torque_angle_check_recovers_a_single_muscles_own_force():
    """bench/equivalent_muscles.py (NH98's rule: the equivalent muscle's force scaled until its torque-angle curves
    match the summed curves of the muscles it stands for). Where an actuator stands for one muscle with Table 1's
    lengths equal to Delp's, the curves differ by the force ratio alone, so the rule gives back Delp's force
    exactly; where it stands for several, the difference is a real one."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(
        "equivalent_muscles", Path(__file__).resolve().parents[1] / "bench" / "equivalent_muscles.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    rows = mod.torque_angle_check(n_points=9)
    rule = {r["actuator"]: r for r in rows}
    delp = {a["name"]: a for a in json.loads(DEFAULT_DATA_FILE.read_text())["actuators"]}
    for name in ("iliacus", "biceps_femoris_long", "soleus", "biceps_femoris_short", "rectus_femoris",
                 "tibialis_anterior"):
        assert rule[name]["rule_F0_N"] == pytest.approx(delp[name]["peak_isometric_force_N"], rel=1e-9), name
    for r in rows:
        if r["actuator"] in ("iliacus", "soleus", "tibialis_anterior"):  # Table 1 stronger than Delp: torque larger
            assert abs(r["peak_actuator_Nm"]) > abs(r["peak_sum_Nm"]) and r["rms_Nm"] > 0.0
    assert rule["other_plantarflexors"]["components"] == 5
