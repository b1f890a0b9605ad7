"""Muscle geometry: exact Delp paths, the hot-path polynomials and the Neptune & Hull (1998) parameter table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cyclecli.conventions import MUSCLE_GROUPS, MUSCLE_NAMES
from cyclecli.errors import UserInputError
from cyclecli.model.musclegeometry import load_muscle_geometry, mtu_length_and_moment_arms
from cyclecli.model.musculotendon.data import DEFAULT_DATA_FILE, MuscleSet
from cyclecli.model.paths import (
    CONDITIONAL_TOLERANCE_RAD,
    COORDINATES,
    PointKind,
    path_length_and_moment_arms,
    point_active,
)

GAIT2392_ANKLE_AXIS = (-0.10501355, -0.17402245, 0.97912632)


@pytest.fixture(scope="module")
def geometry():
    return load_muscle_geometry()


def _components(geometry):
    return [(i, path) for i, comps in enumerate(geometry.paths) for path in comps]


def _random_postures(geometry, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = geometry.fit_range_rad[:, 0], geometry.fit_range_rad[:, 1]
    return lo + (hi - lo) * rng.random((n, 3))


def _near_switch(path, q, margin):
    """Postures within ``margin`` of a conditional point's switch (where a central difference straddles it)."""
    near = np.zeros(q.shape[0], dtype=bool)
    for p in path.points:
        if p.kind is PointKind.CONDITIONAL:
            v = q[:, COORDINATES.index(p.coordinate)]
            for edge in (p.active_range_rad[0] - CONDITIONAL_TOLERANCE_RAD,
                         p.active_range_rad[1] + CONDITIONAL_TOLERANCE_RAD):
                near |= np.abs(v - edge) < margin
    return near


# ---------------------------------------------------------------------------------------------- exact paths


def test_exact_moment_arms_equal_minus_dl_dq_by_central_differences(geometry):
    q = _random_postures(geometry, 60, seed=1)
    h = 1e-6
    for _, path in _components(geometry):
        _, r = path_length_and_moment_arms(path, geometry.skeleton, q)
        ok = ~_near_switch(path, q, 3 * h)
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = h
            lp, _ = path_length_and_moment_arms(path, geometry.skeleton, q + dq)
            lm, _ = path_length_and_moment_arms(path, geometry.skeleton, q - dq)
            fd = -(lp - lm) / (2 * h)
            np.testing.assert_allclose(r[ok, j], fd[ok], atol=2e-9, err_msg=f"{path.name} coordinate {j}")


def test_clamped_moving_points_at_120_deg_knee_flexion_need_one_sided_differences(geometry):
    """OpenSim freezes the quadriceps' moving points below knee_angle_r = -2.0943951 rad (120 deg flexion is
    2.4e-9 rad beyond it). At 120 deg the inside-range moment arm (the reference CSV's value) equals a one-sided
    difference from inside the range, while a central difference straddles the freeze and is badly wrong."""
    vm = geometry.paths[MUSCLE_NAMES.index("vastus_medialis")][0]
    sk = geometry.skeleton

    def clamped_length(q):
        return path_length_and_moment_arms(vm, sk, q, clamp_moving_points=True)[0]

    q = np.array([[np.deg2rad(60.0), np.deg2rad(120.0), 0.0]])
    h = 1e-6
    _, r_inside = path_length_and_moment_arms(vm, sk, q)  # splines continued, no freeze
    dk = np.array([0.0, h, 0.0])
    q_in = q - [0.0, 1e-8, 0.0]  # a stencil entirely inside the range, ending 1e-8 rad short of 120 deg
    backward = -(3 * clamped_length(q_in) - 4 * clamped_length(q_in - dk) + clamped_length(q_in - 2 * dk)) / (2 * h)
    assert abs(r_inside[0, 1] - backward[0]) < 1e-7
    central = -(clamped_length(q + dk) - clamped_length(q - dk)) / (2 * h)
    assert abs(central[0] - r_inside[0, 1]) > 1e-3
    # beyond the freeze the clamped analytic moment arm is that of the frozen point
    q2 = np.array([[np.deg2rad(60.0), np.deg2rad(125.0), 0.0]])
    _, r2 = path_length_and_moment_arms(vm, sk, q2, clamp_moving_points=True)
    fd2 = -(clamped_length(q2 + dk) - clamped_length(q2 - dk)) / (2 * h)
    assert abs(r2[0, 1] - fd2[0]) < 1e-8
    # inside the range the clamped and extrapolated (default) paths coincide
    q3 = np.array([[0.8, 1.5, 0.0], [0.8, 2.09, 0.0]])
    a = path_length_and_moment_arms(vm, sk, q3, clamp_moving_points=True)
    b = path_length_and_moment_arms(vm, sk, q3)
    np.testing.assert_allclose(a[0], b[0], atol=1e-15)
    np.testing.assert_allclose(a[1], b[1], atol=1e-15)


def _reference_rows(reference_dir):
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(reference_dir / "geometry" / "reference_moment_arms.csv")
    q = np.deg2rad(df[["hip_flexion_deg", "knee_flexion_deg", "ankle_angle_deg"]].to_numpy())
    return df, q


def test_exact_paths_reproduce_opensim_with_the_oblique_ankle_and_sag3d_with_the_planar_ankle(geometry,
                                                                                              reference_dir):
    """Package-JSON geometry vs OpenSim 4.6 (gait2392) and vs the reference's sag3d variant, all 1153 postures.

    Tolerances: 1e-8 m in length, 1e-7 m in moment arm (the CSV has 9 significant digits and its sag3d moment arms
    are h = 1e-6 finite differences)."""
    df, q_all = _reference_rows(reference_dir)
    for i, path in _components(geometry):
        sel = (df["muscle"] == path.name).to_numpy()
        rows = df[sel]
        q = q_all[sel]
        for axis, prefix in ((GAIT2392_ANKLE_AXIS, ""), ((0.0, 0.0, 1.0), "sag3d_")):
            length, r = path_length_and_moment_arms(path, geometry.skeleton, q, ankle_axis=axis)
            # a moved origin (VAS-1, issue 21) changes the length by exactly the offset, not the moment arms
            np.testing.assert_allclose(length - geometry.path_offset_m[i], rows[prefix + "mt_length_m"], atol=1e-8,
                                       err_msg=path.name)
            np.testing.assert_allclose(r[:, 0], rows[prefix + "ma_hip_flexion_m"], atol=1e-7, err_msg=path.name)
            # OpenSim's knee moment arm is about knee_angle_r = -knee_flexion
            np.testing.assert_allclose(-r[:, 1], rows[prefix + "ma_knee_angle_m"], atol=1e-7, err_msg=path.name)
            np.testing.assert_allclose(r[:, 2], rows[prefix + "ma_ankle_angle_m"], atol=1e-7, err_msg=path.name)


# per actuator: largest |model (planar ankle) - OpenSim (oblique ankle)| over the reference postures, (length, MA) m
# (the representative's "sag3d" deviation of the reference checks.json, rounded up: medial gastrocnemius 1.21 mm /
# 2.80 mm, tibialis posterior 1.53 / 3.15 mm)
PLANAR_ANKLE_DEVIATION_M = {
    "soleus": (2.0e-3, 2.5e-3),
    "other_plantarflexors": (3.0e-3, 5.0e-3),
    "gastrocnemius": (2.0e-3, 3.0e-3),
    "tibialis_anterior": (3.0e-3, 5.0e-3),
}


def test_model_actuators_are_their_representatives_paths_within_stated_tolerance_of_opensim(geometry,
                                                                                          reference_dir):
    """Each actuator is its representative's gait2392 path (NH98 equivalent muscles) plus its constant offset."""
    df, q_all = _reference_rows(reference_dir)
    first = geometry.paths[0][0].name
    q = q_all[(df["muscle"] == first).to_numpy()]
    length, arm = geometry.exact_lengths_and_moment_arms(q)
    for i, (name, comps) in enumerate(zip(MUSCLE_NAMES, geometry.paths, strict=True)):
        assert len(comps) == 1, name
        ref_l = df.loc[df["muscle"] == comps[0].name, "mt_length_m"].to_numpy()
        ref_r = df.loc[df["muscle"] == comps[0].name, ["ma_hip_flexion_m", "ma_knee_angle_m",
                                                       "ma_ankle_angle_m"]].to_numpy()
        ref_r[:, 1] *= -1.0  # about knee_flexion
        tol_l, tol_r = PLANAR_ANKLE_DEVIATION_M.get(name, (1e-8, 1e-7))
        np.testing.assert_allclose(length[:, i] - geometry.path_offset_m[i], ref_l, atol=tol_l, err_msg=name)
        np.testing.assert_allclose(arm[:, i], ref_r, atol=tol_r, err_msg=name)
    offsets = dict(zip(MUSCLE_NAMES, geometry.path_offset_m, strict=True))
    assert offsets.pop("vastus_lateralis") == pytest.approx(0.064)
    assert all(v == 0.0 for v in offsets.values())


def test_conditional_points_switch_inside_their_widened_range(geometry):
    ilio = geometry.paths[MUSCLE_NAMES.index("iliacus")][0]
    brim = next(p for p in ilio.points if p.kind is PointKind.CONDITIONAL)
    hi = brim.active_range_rad[1]
    q = np.array([[hi + 0.9e-5, 1.0, 0.0], [hi + 1.1e-5, 1.0, 0.0]])
    np.testing.assert_array_equal(point_active(brim, q), [True, False])


def test_documented_discontinuities_of_the_delp_paths_at_conditional_points(geometry):
    """The gait2392 via points are not exactly on the straight line at their switch everywhere: the iliacus
    length jumps by 0.56 mm at 45 deg hip flexion; the rectus femoris moment arm jumps by up to 2.3 mm at 83.65 deg
    knee flexion (hip flexed 110 deg). These set the floors of the polynomial errors (half the jump)."""

    def jump(name, q_minus, q_plus):
        path = geometry.paths[MUSCLE_NAMES.index(name)][0]
        la, ra = path_length_and_moment_arms(path, geometry.skeleton, np.array([q_minus]))
        lb, rb = path_length_and_moment_arms(path, geometry.skeleton, np.array([q_plus]))
        return abs(lb[0] - la[0]), np.abs(rb[0] - ra[0]).max()

    edge = 0.785398 + CONDITIONAL_TOLERANCE_RAD
    dl, dr = jump("iliacus", [edge - 1e-9, 1.0, 0.0], [edge + 1e-9, 1.0, 0.0])
    assert 0.5e-3 < dl < 0.6e-3 and 1.8e-3 < dr < 2.0e-3
    dl, _ = jump("psoas", [edge - 1e-9, 1.0, 0.0], [edge + 1e-9, 1.0, 0.0])
    assert dl < 0.02e-3
    edge = 1.45997 - CONDITIONAL_TOLERANCE_RAD  # rect_fem_r-P2: knee_angle_r in [-2.61799, -1.45997] (widened)
    dl, dr = jump("rectus_femoris", [np.deg2rad(110.0), edge - 1e-9, 0.0], [np.deg2rad(110.0), edge + 1e-9, 0.0])
    assert dl < 0.1e-3 and 2.0e-3 < dr < 2.5e-3


# ---------------------------------------------------------------------------------------------- polynomials

# Stated per-actuator maximum errors of the polynomials over the cycling range (length m, moment arm m).
# All meet 0.3 mm / 1 mm except where the Delp path itself jumps at a via-point switch (no smooth fit can be
# closer than half the jump): iliacus 0.564 mm / 1.889 mm at 45 deg hip flexion, rectus femoris 2.27 mm in
# moment arm at 83.65 deg knee flexion (test_documented_discontinuities...; build_muscle_data.TOLERANCE_OVERRIDES_M).
POLY_TOLERANCE_M = {name: (0.3e-3, 1.0e-3) for name in MUSCLE_NAMES}
POLY_TOLERANCE_M["iliacus"] = (0.33e-3, 1.1e-3)
POLY_TOLERANCE_M["rectus_femoris"] = (0.3e-3, 1.3e-3)


def _dense_postures(geometry, i, n1=801, n2=81):
    """Dense grid over the fit range in the coordinates actuator ``i`` crosses (others at random values), plus
    both sides (1e-6 rad) of every via-point switch, where the exact path jumps."""
    crossed = geometry.coordinates_crossed[i]
    rng = np.random.default_rng(i)
    edges = {}
    for path in geometry.paths[i]:
        for p in path.points:
            if p.kind is PointKind.CONDITIONAL:
                j = COORDINATES.index(p.coordinate)
                lo, hi = p.active_range_rad
                for e in (lo - CONDITIONAL_TOLERANCE_RAD, hi + CONDITIONAL_TOLERANCE_RAD):
                    edges.setdefault(j, []).extend([e - 1e-6, e + 1e-6])
    axes = []
    for j in range(3):
        lo, hi = geometry.fit_range_rad[j]
        if j in crossed:
            ax = np.linspace(lo, hi, n1 if len(crossed) == 1 else n2)
            extra = [v for v in edges.get(j, ()) if lo <= v <= hi]
            axes.append(np.concatenate([ax, extra]))
        else:
            axes.append(np.array([lo + (hi - lo) * rng.random()]))
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def test_polynomials_agree_with_exact_paths_over_the_cycling_range(geometry):
    for i, name in enumerate(MUSCLE_NAMES):
        q = _dense_postures(geometry, i)
        exact_l, exact_r = geometry.exact_lengths_and_moment_arms(q)
        poly_l, poly_r = geometry.lengths_and_moment_arms(q)
        err_l = np.abs(poly_l[:, i] - exact_l[:, i]).max()
        err_r = np.abs(poly_r[:, i] - exact_r[:, i]).max()
        tol_l, tol_r = POLY_TOLERANCE_M[name]
        assert err_l < tol_l, f"{name}: length error {err_l * 1e3:.3f} mm"
        assert err_r < tol_r, f"{name}: moment-arm error {err_r * 1e3:.3f} mm"


def test_polynomial_moment_arms_are_minus_dl_dq_and_scale_uniformly(geometry):
    q = _random_postures(geometry, 20, seed=3)
    h = 1e-6
    length, arm = geometry.lengths_and_moment_arms(q)
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = h
        lp, _ = geometry.lengths_and_moment_arms(q + dq)
        lm, _ = geometry.lengths_and_moment_arms(q - dq)
        np.testing.assert_allclose(arm[:, :, j], -(lp - lm) / (2 * h), atol=1e-9)
    s = 1.79 / 1.80
    ls, arms = geometry.lengths_and_moment_arms(q, scale=s)
    np.testing.assert_allclose(ls, s * length, rtol=1e-14)
    np.testing.assert_allclose(arms, s * arm, rtol=1e-14, atol=1e-18)
    exact_l, exact_r = geometry.exact_lengths_and_moment_arms(q[:3])
    exact_ls, exact_rs = geometry.exact_lengths_and_moment_arms(q[:3], scale=s)
    np.testing.assert_allclose(exact_ls, s * exact_l, rtol=1e-14)
    np.testing.assert_allclose(exact_rs, s * exact_r, rtol=1e-14, atol=1e-18)


def test_moment_arms_of_joints_not_crossed_are_exactly_zero_and_signs_follow_the_conventions(geometry):
    q = _random_postures(geometry, 50, seed=4)
    _, arm = geometry.lengths_and_moment_arms(q)
    for i, crossed in enumerate(geometry.coordinates_crossed):
        for j in range(3):
            if j not in crossed:
                assert np.all(arm[:, i, j] == 0.0), (MUSCLE_NAMES[i], j)
    idx = MUSCLE_NAMES.index
    for vas in ("vastus_medialis", "vastus_intermedius", "vastus_lateralis", "rectus_femoris"):
        assert np.all(arm[:, idx(vas), 1] < 0)  # knee extensors shorten in extension: r < 0 about knee_flexion
    assert np.all(arm[:, idx("gluteus_maximus"), 0] < 0)
    assert np.all(arm[:, idx("soleus"), 2] < 0)
    assert np.all(arm[:, idx("gastrocnemius"), 2] < 0)
    assert np.all(arm[:, idx("tibialis_anterior"), 2] > 0)
    flexed_below_120 = q[:, 1] < np.deg2rad(120.0)  # BFsh's knee moment arm nears 0 at 120 deg (4 mm)
    assert np.all(arm[flexed_below_120, idx("biceps_femoris_short"), 1] > 0)
    assert np.all(arm[:, idx("rectus_femoris"), 0] > 0)


def test_horner_kernel_equals_direct_monomial_sums_of_the_file_terms(geometry, tmp_path):
    """Two routes: the kernel's nested Horner scheme vs plain sums of c * prod(q - origin)^e over the JSON terms,
    also for a sparse, unsorted term set (the loader completes it downwards with zero coefficients)."""
    from cyclecli.model.musclegeometry import POLYNOMIAL_ORIGIN_RAD

    def direct(terms, coefs, q):
        x = q - np.asarray(POLYNOMIAL_ORIGIN_RAD)
        e = np.asarray(terms)
        val = np.prod(x[:, None, :] ** e[None], axis=2) @ np.asarray(coefs)
        der = []
        for j in range(3):
            ej = e.copy()
            ej[:, j] = np.maximum(ej[:, j] - 1, 0)
            der.append((e[:, j] * np.prod(x[:, None, :] ** ej[None], axis=2)) @ np.asarray(coefs))
        return val, -np.stack(der, axis=1)

    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    q = _random_postures(geometry, 25, seed=5)
    length, arm = geometry.lengths_and_moment_arms(q)
    for i, name in enumerate(MUSCLE_NAMES):
        p = rec["polynomials"][name]
        val, der = direct(p["exponents"], p["coefficients"], q)
        np.testing.assert_allclose(length[:, i], val, rtol=1e-13, err_msg=name)
        np.testing.assert_allclose(arm[:, i], der, atol=1e-13, err_msg=name)
    sparse_terms = [[0, 3, 2], [2, 0, 0], [1, 1, 0], [0, 0, 0], [0, 0, 5]]
    sparse_coefs = [0.01, -0.02, 0.03, 0.3, 0.004]
    rec["polynomials"]["soleus"]["exponents"] = sparse_terms
    rec["polynomials"]["soleus"]["coefficients"] = sparse_coefs
    path = tmp_path / "sparse.json"
    path.write_text(json.dumps(rec))
    sparse = load_muscle_geometry(path)
    length, arm = sparse.lengths_and_moment_arms(q)
    val, der = direct(sparse_terms, sparse_coefs, q)
    k = MUSCLE_NAMES.index("soleus")
    np.testing.assert_allclose(length[:, k], val, rtol=1e-13)
    np.testing.assert_allclose(arm[:, k], der, atol=1e-13)


def test_kernel_fills_outputs_in_place_without_python_objects(geometry):
    length = np.full(15, np.nan)
    arm = np.full((15, 3), np.nan)
    mtu_length_and_moment_arms(geometry.exponents, geometry.coefficients, 1.0, 0.7, 1.2, -0.1, length, arm)
    ref_l, ref_r = geometry.lengths_and_moment_arms(np.array([[0.7, 1.2, -0.1]]))
    np.testing.assert_array_equal(length, ref_l[0])
    np.testing.assert_array_equal(arm, ref_r[0])
    assert geometry.exponents.dtype == np.int64 and geometry.exponents.shape[0] == 15


# ---------------------------------------------------------------------------------------------- parameters

# name: (F0 N, Lopt m, Lts m, pennation deg), lumped from Delp (1990) SIMM values (docs/muscle-geometry.md)
DOCUMENTED_PARAMETERS = {
    "iliacus": (429.0, 0.10000, 0.09000, 7.0000),
    "psoas": (371.0, 0.10400, 0.11300, 8.0000),
    "gluteus_maximus": (1296.0, 0.14467, 0.12272, 2.8935),
    "adductor_magnus": (1102.0, 0.11435, 0.16040, 4.4338),
    "vastus_medialis": (1294.0, 0.08900, 0.12600, 5.0000),
    "vastus_intermedius": (1365.0, 0.08700, 0.13600, 3.0000),
    "vastus_lateralis": (1871.0, 0.08400, 0.15700, 5.0000),
    "medial_hamstrings": (1358.0, 0.10923, 0.33557, 12.5847),
    "biceps_femoris_long": (717.0, 0.10900, 0.34100, 0.0000),
    "soleus": (2839.0, 0.03000, 0.26800, 25.0000),
    "other_plantarflexors": (3004.0, 0.03931, 0.31831, 9.9567),
    "biceps_femoris_short": (402.0, 0.17300, 0.10000, 23.0000),
    "gastrocnemius": (1601.0, 0.05079, 0.40099, 14.2567),
    "rectus_femoris": (779.0, 0.08400, 0.34600, 5.0000),
    "tibialis_anterior": (603.0, 0.09800, 0.22300, 5.0000),
}


def test_delp1990_parameters_are_the_documented_numbers():
    ms = MuscleSet.delp1990()
    assert ms.names == MUSCLE_NAMES and ms.groups == MUSCLE_GROUPS
    for i, name in enumerate(MUSCLE_NAMES):
        f0, lopt, lts, penn = DOCUMENTED_PARAMETERS[name]
        assert ms.peak_isometric_force_N[i] == pytest.approx(f0, abs=1e-9), name
        assert ms.optimal_fiber_length_m[i] == pytest.approx(lopt, abs=5e-6), name
        assert ms.tendon_slack_length_m[i] == pytest.approx(lts, abs=5e-6), name
        assert np.rad2deg(ms.pennation_at_optimal_rad[i]) == pytest.approx(penn, abs=5e-5), name
    s = 1.79 / 1.80
    scaled = MuscleSet.delp1990(geometry_scale=s)
    np.testing.assert_allclose(scaled.optimal_fiber_length_m, s * ms.optimal_fiber_length_m, rtol=1e-15)
    np.testing.assert_allclose(scaled.tendon_slack_length_m, s * ms.tendon_slack_length_m, rtol=1e-15)
    np.testing.assert_array_equal(scaled.peak_isometric_force_N, ms.peak_isometric_force_N)
    with pytest.raises(ValueError):
        ms.peak_isometric_force_N[0] = 1.0  # read-only table


def test_lumped_parameters_are_sums_and_force_weighted_means_of_the_delp_components(reference_dir):
    ref = json.loads((reference_dir / "geometry" / "delp_sagittal_right_leg.json").read_text())
    rows = {r["muscle"]: r for r in ref["supplementary_not_verified"]["simm_leg_model_muscles"]
            ["parameter_comparison"]}
    ms = MuscleSet.delp1990()
    for i, comps in enumerate(ms.components):
        f = np.array([rows[c]["Fmax_simm_leg"] for c in comps])
        assert ms.peak_isometric_force_N[i] == pytest.approx(f.sum())
        w = f / f.sum()
        lopt = [rows[c]["Lopt_simm_leg"] for c in comps]
        lts = [rows[c]["Lts_simm_leg"] for c in comps]
        if "semimem_r" in comps:  # SIMM 4.0 swap of semimembranosus Lopt/Lts, corrected as in gait2392
            k = comps.index("semimem_r")
            lopt[k], lts[k] = 0.080, 0.359
        assert ms.optimal_fiber_length_m[i] == pytest.approx(np.dot(w, lopt), rel=1e-12)
        assert ms.tendon_slack_length_m[i] == pytest.approx(np.dot(w, lts), rel=1e-12)
        assert ms.pennation_at_optimal_rad[i] == pytest.approx(
            np.deg2rad(np.dot(w, [rows[c]["penn_deg_simm_leg"] for c in comps])), rel=1e-12)


# ---------------------------------------------------------------------------------------------- loader


def test_package_json_carries_geometry_and_attribution_and_matches_the_knee_module():
    from cyclecli.model import knee

    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    attribution = rec["attribution"]["paths_and_skeleton"]
    assert "Apache" in attribution and "gait2392" in attribution
    sk = rec["skeleton"]
    assert tuple(sk["knee_tx_knots_knee_angle_rad"]) == knee.TX_KNOTS_KNEE_ANGLE_RAD
    assert tuple(sk["knee_tx_knots_m"]) == knee.TX_KNOTS_M
    assert tuple(sk["knee_ty_knots_knee_angle_rad"]) == knee.TY_KNOTS_KNEE_ANGLE_RAD
    assert tuple(sk["knee_ty_knots_m"]) == knee.TY_KNOTS_M


def _write_modified(tmp_path, edit):
    rec = json.loads(DEFAULT_DATA_FILE.read_text())
    edit(rec)
    p = tmp_path / "muscles.json"
    p.write_text(json.dumps(rec))
    return p


def test_loader_reports_file_and_key_for_bad_input(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        load_muscle_geometry(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(UserInputError, match="invalid JSON"):
        load_muscle_geometry(bad)
    p = _write_modified(tmp_path, lambda r: r["polynomials"]["soleus"].pop("coefficients"))
    with pytest.raises(UserInputError, match=r"polynomials\.soleus\.coefficients"):
        load_muscle_geometry(p)
    p = _write_modified(tmp_path, lambda r: r["actuators"].reverse())
    with pytest.raises(UserInputError, match=r"\[actuators\]"):
        load_muscle_geometry(p)
    with pytest.raises(UserInputError, match=r"\[actuators\]"):
        MuscleSet.neptune_hull_1998(path=p)

    def shorten(r):
        r["polynomials"]["psoas"]["coefficients"] = r["polynomials"]["psoas"]["coefficients"][:-1]

    p = _write_modified(tmp_path, shorten)
    with pytest.raises(UserInputError, match=r"polynomials\.psoas\.exponents") as exc:
        load_muscle_geometry(p)
    assert str(p) in str(exc.value)


_ALLOCATION_SCRIPT = """
import numba, numpy as np
from numba.core.runtime import rtsys
from cyclecli.model.musclegeometry import load_muscle_geometry, mtu_length_and_moment_arms
g = load_muscle_geometry()
L = np.empty(15); R = np.empty((15, 3))
@numba.njit
def loop(E, C, L, R, n):
    for i in range(n):
        mtu_length_and_moment_arms(E, C, 1.0, 0.5 + 1e-6 * i, 1.0, 0.0, L, R)
loop(g.exponents, g.coefficients, L, R, 1)
a = rtsys.get_allocation_stats().alloc
loop(g.exponents, g.coefficients, L, R, 1)
b = rtsys.get_allocation_stats().alloc
loop(g.exponents, g.coefficients, L, R, 2000)
c = rtsys.get_allocation_stats().alloc
print(b - a, c - b)
"""


def test_kernel_does_not_allocate_inside_compiled_code():
    """numba's runtime allocation counter: 2000 kernel calls from compiled code cost no more allocations than one
    (the only ones are the boxing of the outer call's arguments)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", _ALLOCATION_SCRIPT], env=env, capture_output=True, text=True,
                         timeout=1800, check=True)  # a hang guard only: a cold compile under load takes minutes
    one, many = map(int, out.stdout.split())
    assert many == one
