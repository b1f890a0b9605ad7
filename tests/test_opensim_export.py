"""``cyclecli export-opensim``: storage files, the motion of a result, and the model cross-checked by OpenSim.

The OpenSim tests need the ``opensim`` extra (``pip install -e ".[opensim]"``) and skip without it.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from cyclecli.cli.main import cli
from cyclecli.io.opensim import component_names, leg_model_xml, read_storage, storage_text
from cyclecli.model.model import load_model
from cyclecli.model.musclegeometry import load_muscle_geometry
from cyclecli.resources import example_excitations

N_POSTURES = 50


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A 2-revolution simulate result of the example excitations and its export."""
    root = tmp_path_factory.mktemp("osim")
    runner = CliRunner()
    r = runner.invoke(cli, ["simulate", "--excitations", str(example_excitations()), "--revolutions", "2",
                            "--out", str(root / "sim")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["export-opensim", str(root / "sim"), "--out", str(root / "osim")])
    assert r.exit_code == 0, r.output
    return root


def test_storage_round_trip_and_header():
    text = storage_text({"time": [0.0, 0.5], "a": [1.0, 2.0]}, name="x", in_degrees=True)
    assert text.splitlines()[:7] == ["x", "version=1", "nRows=2", "nColumns=2", "inDegrees=yes", "endheader",
                                     "time\ta"]
    with pytest.raises(ValueError):
        storage_text({"a": [1.0]}, name="x", in_degrees=False)
    with pytest.raises(ValueError):
        storage_text({"time": [0.0, 0.0]}, name="x", in_degrees=False)


def test_exported_motion_matches_the_simulation(exported):
    hist = pd.read_parquet(exported / "sim" / "state_history.parquet")
    hdr, kin = read_storage(exported / "osim" / "kinematics.mot")
    assert hdr["inDegrees"] == "yes"
    t = hist["time_s"].to_numpy()
    keep = np.r_[True, np.diff(t) > 0]
    np.testing.assert_array_equal(kin["time"], t[keep])
    # the right leg solved again from the crank and pedal angles = the angles the simulation recorded
    np.testing.assert_allclose(np.deg2rad(kin["hip_flexion_r"]), hist["hip_flexion_right_rad"][keep], atol=1e-9)
    np.testing.assert_allclose(-np.deg2rad(kin["knee_angle_r"]), hist["knee_flexion_right_rad"][keep], atol=1e-9)
    np.testing.assert_allclose(np.deg2rad(kin["ankle_angle_r"]), hist["ankle_dorsiflexion_right_rad"][keep],
                               atol=1e-9)
    # the left leg is half a revolution behind: over the last revolution its hip angle spans the same range
    last = kin["time"] >= kin["time"][-1] - (kin["time"][-1] - kin["time"][0]) / 2
    for c in ("hip_flexion", "knee_angle"):
        r_, l_ = kin[f"{c}_r"][last], kin[f"{c}_l"][last]
        assert abs(r_.max() - l_.max()) < 3.0 and abs(r_.min() - l_.min()) < 3.0, c
    _, states = read_storage(exported / "osim" / "states.sto")
    # speeds (central differences of the angles) against the simulation's analytic loop rates
    from cyclecli.api import simulate

    raw = simulate(example_excitations(), revolutions=2).result.history
    for osim_name, key, sign in (("hip_r/hip_flexion_r", "hip_d_R", 1.0), ("knee_r/knee_angle_r", "knee_d_R", -1.0),
                                 ("ankle_r/ankle_angle_r", "ankle_d_R", 1.0)):
        speed = states[f"/jointset/{osim_name}/speed"]
        analytic = sign * np.asarray(raw[key])[keep]
        assert np.abs(speed - analytic)[5:-5].max() < 2e-3 * np.abs(analytic).max(), osim_name
    _, forces = read_storage(exported / "osim" / "muscle_forces.sto")
    geo = load_muscle_geometry(load_model().muscle_file)
    names = component_names(geo)
    i = 2  # gluteus maximus: three components whose forces add up to the actuator's
    total = sum(forces[c] for c in names[i])
    assert np.all(total >= 0) and total.max() > 10.0
    act = [c for c in hist.columns if c == "activation_gluteus_maximus_r"]
    assert act, hist.columns
    np.testing.assert_allclose(states[f"/forceset/{names[i][0]}/activation"], hist[act[0]][keep], atol=0)


def test_model_alone_and_bad_inputs(tmp_path):
    r = CliRunner().invoke(cli, ["export-opensim", "--out", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["bicycle_rider.osim"]
    (tmp_path / "notresult").mkdir()
    r = CliRunner().invoke(cli, ["export-opensim", str(tmp_path / "notresult"), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "not a result folder" in r.output and not (tmp_path / "x").exists()


# --- cross-check with OpenSim itself ------------------------------------------------------------------------

def _opensim_lengths(osim, model_file, q, names, weights, *, scale=1.0):
    """Force-weighted component lengths and moment arms (cyclecli's sign: knee about knee_flexion) in OpenSim."""
    m = osim.Model(str(model_file))
    s = m.initSystem()
    cs = m.getCoordinateSet()
    muscles = m.getMuscles()
    coords = [cs.get("hip_flexion_r"), cs.get("knee_angle_r"), cs.get("ankle_angle_r")]
    n = len(names)
    length, arm = np.zeros((q.shape[0], n)), np.zeros((q.shape[0], n, 3))
    for k in range(q.shape[0]):
        coords[0].setValue(s, float(q[k, 0]), False)
        coords[1].setValue(s, float(-q[k, 1]), False)
        coords[2].setValue(s, float(q[k, 2]), False)  # no assembly: the feet-on-pedals constraints stay open
        m.realizePosition(s)
        for i, (comps, w) in enumerate(zip(names, weights, strict=True)):
            for c, wi in zip(comps, w, strict=True):
                mu = muscles.get(c)
                length[k, i] += wi * mu.getLength(s)
                for j, sign in enumerate((1.0, -1.0, 1.0)):
                    arm[k, i, j] += sign * wi * mu.computeMomentArm(s, coords[j])
    return length / scale, arm / scale


@pytest.fixture(scope="module")
def osim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # OpenSim would write opensim.log into the working directory
    osim.Logger.setLevelString("warn")
    return osim


def test_opensim_loads_the_model_and_agrees_with_cyclecli(osim, exported):
    """50 random postures over the polynomials' fitted cycling range: OpenSim on the exported paths equals
    cyclecli's exact paths (to rounding) and the polynomial within its fit tolerance."""
    model = load_model()
    scale = float(model.tables.rider.geometry_scale)
    geo = load_muscle_geometry(model.muscle_file)
    rng = np.random.default_rng(14)
    lo, hi = geo.fit_range_rad[:, 0], geo.fit_range_rad[:, 1]
    q = lo + (hi - lo) * rng.random((N_POSTURES, 3))
    # moment arms about one coordinate are defined with the others free: on the legs alone (in the exported
    # bicycle the feet-on-pedals constraints couple the coordinates, and OpenSim's moment arm follows them)
    legs = exported / "legs.osim"
    legs.write_text(leg_model_xml(model, bicycle=False))
    L_os, R_os = _opensim_lengths(osim, legs, q, component_names(geo), geo.weights)
    L_bike, _ = _opensim_lengths(osim, exported / "osim" / "bicycle_rider.osim", q, component_names(geo),
                                 geo.weights)
    np.testing.assert_allclose(L_bike, L_os, rtol=0, atol=1e-12)
    L_ex, R_ex = geo.exact_lengths_and_moment_arms(q, scale=scale)
    L_po, R_po = geo.lengths_and_moment_arms(q, scale=scale)
    assert np.abs(L_os - L_ex).max() < 1e-9 and np.abs(R_os - R_ex).max() < 1e-9  # well inside 0.1 mm
    # the polynomial (what the simulation uses) is a fit of the same paths: within its recorded tolerance
    assert np.all(np.abs(L_os - L_po).max(axis=0) <= geo.max_length_error_m + 1e-6)
    assert np.all(np.abs(R_os - R_po).max(axis=0) <= geo.max_moment_arm_error_m + 1e-6)
    st = osim.StatesTrajectory.createFromStatesTable(
        osim.Model(str(exported / "osim" / "bicycle_rider.osim")),
        osim.TimeSeriesTable(str(exported / "osim" / "states.sto")), False, False)
    assert st.getSize() > 1000
    for f in ("controls.sto", "muscle_forces.sto", "kinematics.mot"):
        assert osim.TimeSeriesTable(str(exported / "osim" / f)).getNumRows() == st.getSize()


def test_opensim_export_reproduces_opensims_own_gait2392_numbers(osim, reference_dir, tmp_path):
    """With the oblique Delp ankle axis the exported leg is gait2392's: OpenSim on it reproduces the reference
    CSV that OpenSim 4.6 computed on gait2392 itself (../shared/reference/geometry)."""
    model = load_model()
    scale = float(model.tables.rider.geometry_scale)
    geo = load_muscle_geometry(model.muscle_file)
    axis = json.loads(geo.source.read_text())["skeleton"]["ankle_axis_gait2392"]
    f = tmp_path / "gait2392_axis.osim"
    f.write_text(leg_model_xml(model, ankle_axis=axis, bicycle=False))
    ref = pd.read_csv(reference_dir / "geometry" / "reference_moment_arms.csv")
    keys = ["hip_flexion_deg", "knee_flexion_deg", "ankle_angle_deg"]
    grid = ref[ref["sweep"] == "grid"].drop_duplicates([*keys, "muscle"]).set_index([*keys, "muscle"])
    names = sorted({c for comps in component_names(geo) for c in comps})
    postures = ref[ref["sweep"] == "grid"][keys].drop_duplicates().sample(N_POSTURES, random_state=14)
    q = np.deg2rad(postures.to_numpy())
    L_os, R_os = _opensim_lengths(osim, f, q, [[n] for n in names], [[1.0]] * len(names), scale=scale)
    # VAS-1's origin is moved proximally along its femur-fixed first segment (issue 21): +0.064 m, same moment arms
    offset = {comps[0]: float(c) for comps, c in zip(component_names(geo), geo.path_offset_m, strict=True)}
    worst_l = worst_r = 0.0
    for k, row in enumerate(postures.itertuples(index=False)):
        for i, n in enumerate(names):
            rec = grid.loc[(*row, n)]
            worst_l = max(worst_l, abs(L_os[k, i] - offset.get(n, 0.0) - rec["mt_length_m"]))
            # cyclecli's knee moment arm is about knee_flexion = -knee_angle
            r_ref = np.array([rec["ma_hip_flexion_m"], -rec["ma_knee_angle_m"], rec["ma_ankle_angle_m"]])
            worst_r = max(worst_r, float(np.abs(R_os[k, i] - r_ref).max()))
    assert worst_l < 1e-7 and worst_r < 1e-7, (worst_l, worst_r)


def test_opensim_bicycle_geometry_closes_cyclecli_loops(osim, tmp_path):
    """At cyclecli's states, the exported crank, pelvis and legs put each foot's spindle on its crank arm."""
    from cyclecli.api import simulate
    from cyclecli.io.opensim import leg_angles

    model = load_model()
    f = tmp_path / "b.osim"
    f.write_text(leg_model_xml(model))
    m = osim.Model(str(f))
    s = m.initSystem()
    cs = m.getCoordinateSet()
    h = simulate(example_excitations(), revolutions=1).result.history
    r = model.crank_length_m
    spindle = osim.Vec3(*model.tables.bicycle.pedal_spindle_in_foot_m, 0.0)
    worst = 0.0
    for k in range(0, len(h["theta"]), 53):
        th = float(h["theta"][k])
        cs.get("crank_angle").setValue(s, -th, False)
        for side, dth, phi in (("r", 0.0, h["phi_R"][k]), ("l", np.pi, h["phi_L"][k])):
            z = leg_angles(model, np.array([th + dth]), np.array([phi]))[0]
            cs.get(f"hip_flexion_{side}").setValue(s, float(z[0]), False)
            cs.get(f"knee_angle_{side}").setValue(s, float(-z[1]), False)
            cs.get(f"ankle_angle_{side}").setValue(s, float(z[2]), False)
        m.realizePosition(s)
        for side, arm in (("r", r), ("l", -r)):
            a = m.getBodySet().get(f"talus_{side}").findStationLocationInGround(s, spindle)
            b = m.getBodySet().get("crank").findStationLocationInGround(s, osim.Vec3(0.0, arm, 0.0))
            worst = max(worst, abs(a.get(0) - b.get(0)), abs(a.get(1) - b.get(1)))
        ankle = m.getBodySet().get("talus_r").getPositionInGround(s)
        assert abs(ankle.get(0) - h["ankle_pos_x"][k]) < 1e-12 and abs(ankle.get(1) - h["ankle_pos_y"][k]) < 1e-12
    assert worst < 1e-12


def test_opensim_forward_simulation_follows_cyclecli(osim):
    """OpenSim integrates the exported model through cyclecli's 4th revolution from cyclecli's state, driven by
    cyclecli's excitations. Bounds: a few times the differences measured (docs/model.md), which come from the
    polynomial vs exact paths, the lumped actuators' components and the curves sampled into splines."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.io.opensim_forward import compare_one_revolution

    c = compare_one_revolution(load_model(), read_excitations(example_excitations()), revolution=4)
    assert c.time_s[-1] > 0.6
    assert c.rms["crank_angle_deg"] < 0.1 and c.rms["cadence_rpm"] < 0.1
    for q in ("hip_flexion_deg", "knee_flexion_deg"):
        assert c.rms[q] < 3.0, (q, c.rms[q])
    assert c.rms["ankle_dorsiflexion_deg"] < 8.0
    assert c.rms["muscle_force_N"] < 80.0
    assert c.opensim_wall_s > 0 and c.cyclecli_wall_s > 0
