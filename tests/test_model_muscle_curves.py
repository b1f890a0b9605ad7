"""SIMM (Schutte 1993) muscle curves: OpenSim's numbers, the readable numpy route against an independent
SimmSpline, every compiled kernel against the numpy route on every branch, and the musculotendon against
OpenSim's Schutte1993Muscle_Deprecated (a table made with OpenSim 4.6, and directly when opensim is importable).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cyclecli.model import musculotendon as M
from cyclecli.model.musculotendon import experimental as X
from cyclecli.model.musculotendon.data import DEFAULT_DATA_FILE
from cyclecli.model.splines import simm_spline_table, spline_values

DATA = Path(__file__).resolve().parent / "data"
SIMM = M.HillCurves.simm_schutte1993()
P = SIMM.as_array()


def _reference_rows():
    with open(DATA / "schutte1993_opensim_reference.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    out = []
    for r in rows:
        out.append({k: (v if k in ("kind", "muscle") else float(v)) for k, v in r.items()})
    return out


def test_knots_are_opensims_defaults():
    ref = json.loads((DATA / "schutte1993_opensim_curves.json").read_text())
    assert tuple(ref["active_force_length_curve"]["x"]) == M.SIMM_ACTIVE_FL_KNOTS[0]
    assert tuple(ref["active_force_length_curve"]["y"]) == M.SIMM_ACTIVE_FL_KNOTS[1]
    assert tuple(ref["tendon_force_length_curve"]["x"]) == M.SIMM_TENDON_KNOTS[0]
    assert tuple(ref["tendon_force_length_curve"]["y"]) == M.SIMM_TENDON_KNOTS[1]
    assert tuple(ref["passive_force_length_curve"]["x"]) == M.SIMM_PASSIVE_FL_KNOTS[0]
    # OpenSim uses exp(8 (l - 1)) / e^4 while the passive spline is the default property
    assert ref["passive_force_length_curve_is_default"] is True
    assert ref["damping"] == SIMM.damping_norm
    assert 1.0 / ref["time_scale"] == SIMM.max_contraction_velocity_lopt_s
    rec = json.loads(DEFAULT_DATA_FILE.read_text())["curves"]
    assert tuple(rec["simm_schutte1993"]["active_fl_knots"]["x"]) == M.SIMM_ACTIVE_FL_KNOTS[0]
    assert tuple(rec["simm_schutte1993"]["tendon_knots"]["y"]) == M.SIMM_TENDON_KNOTS[1]


def test_tendon_strain_at_f0_is_the_root_of_the_spline():
    s, _, _ = spline_values(simm_spline_table(*M.SIMM_TENDON_KNOTS), np.array([M.SIMM_TENDON_STRAIN_AT_F0]))
    assert s[0] == pytest.approx(1.0, abs=1e-13)
    assert M.tendon_force_length(SIMM.tendon_strain_at_f0, curves=SIMM) == pytest.approx(1.0, abs=1e-13)
    # a different strain at F0 rescales the strain axis
    c = M.HillCurves.simm_schutte1993(tendon_strain_at_f0=0.05)
    assert M.tendon_force_length(0.05, curves=c) == pytest.approx(1.0, abs=1e-13)


def test_numpy_curves_equal_an_independent_simmspline_evaluation():
    ln = np.linspace(-7.0, 12.0, 3001)  # inside and outside the knots (linear extrapolation)
    ref = np.maximum(spline_values(simm_spline_table(*M.SIMM_ACTIVE_FL_KNOTS), ln)[0], 0.0)
    np.testing.assert_allclose(M.active_force_length(ln, curves=SIMM), ref, atol=1e-14)
    e = np.linspace(-0.01, 25.0, 4001)
    ref_t = np.where(e <= 0, 0.0, spline_values(simm_spline_table(*M.SIMM_TENDON_KNOTS), e)[0])
    np.testing.assert_allclose(M.tendon_force_length(e, curves=SIMM), ref_t, rtol=1e-13, atol=1e-13)
    x = np.array([0.5, 1.0, 1.5])
    np.testing.assert_allclose(M.passive_force_length(x, curves=SIMM), np.exp(8 * (x - 1)) / math.exp(4),
                               rtol=1e-14)


def test_curve_shapes():
    assert M.active_force_length(1.0, curves=SIMM) == pytest.approx(0.99, abs=0.01)
    assert M.passive_force_length(1.5, curves=SIMM) == pytest.approx(1.0, rel=1e-14)
    # the SIMM passive force is positive below optimal length too (small): 0.018 F0 at l_o
    assert 0.0 < M.passive_force_length(0.8, curves=SIMM) < M.passive_force_length(1.0, curves=SIMM) < 0.02
    e = np.linspace(1e-6, 0.06, 500)
    assert np.all(np.diff(M.tendon_force_length(e, curves=SIMM)) > 0)  # monotonic: invertible
    f = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(M.tendon_force_length(M.tendon_strain_from_force(f, curves=SIMM), curves=SIMM), f,
                               atol=1e-12)


@pytest.mark.parametrize("t", [-20.0, -10.0, -3.0, 0.0, 0.00131, 0.006, 0.0123, 1.0, 9.2, 9.2015, 15.0, 20.0, 31.0])
def test_packed_evaluator_every_branch(t):
    """The compiled evaluator (select loop, both extrapolations) against scalar SimmSpline evaluation."""
    from cyclecli.model.splines import spline_eval

    table = simm_spline_table(*M.SIMM_TENDON_KNOTS)
    packed = np.concatenate([np.zeros(3), table.ravel()])
    v, d = M.spline_packed(packed, 3, table.shape[1], t)
    v_ref, d_ref, _ = spline_eval(table, t)
    assert v == pytest.approx(v_ref, rel=1e-13, abs=1e-13)
    assert d == pytest.approx(d_ref, rel=1e-12, abs=1e-12)


def _random_muscles(n, seed=0):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0.03, 0.17, n)
    lts = rng.uniform(0.08, 0.4, n)
    pen = rng.uniform(0.0, 0.45, n)
    f0 = rng.uniform(300.0, 3500.0, n)
    mp = M.pack_muscle_parameters(peak_isometric_force_N=f0, optimal_fiber_length_m=lo, tendon_slack_length_m=lts,
                                  pennation_at_optimal_rad=pen)
    ln = rng.uniform(0.3, 1.9, n)
    lm = ln * lo
    strain = rng.uniform(-0.01, 0.07, n)
    a = rng.uniform(0.0, 1.0, n)
    a[::7] = 0.0
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, M.MP_THICKNESS], curves=SIMM)
    lmt = lm * cosa + lts * (1.0 + strain)
    return mp, lmt, lm, a


def test_compiled_kernels_agree_with_the_numpy_route():
    n = 3000
    mp, lmt, lm, a = _random_muscles(n)
    f0, lo, lts, h = (mp[:, j] for j in range(4))
    force = np.empty(n)
    vel = np.empty(n)
    M.tendon_force_and_fiber_velocity(lmt, lm, a, mp, P, force, vel)
    cosa = M.pennation_cosine(lm, thickness_m=h, curves=SIMM)
    lm_eff = np.maximum(lm, h / math.sin(SIMM.max_pennation_rad))  # pennation capped: projection frozen
    strain = (lmt - lm_eff * cosa - lts) / lts
    np.testing.assert_allclose(force / f0, M.tendon_force_length(strain, curves=SIMM), atol=1e-13)
    vn = vel / (SIMM.max_contraction_velocity_lopt_s * lo)
    free = lm > SIMM.min_fiber_length_norm * lo
    fm = M.fiber_force_norm(lm / lo, vn, a, curves=SIMM)
    np.testing.assert_allclose((fm * cosa)[free], (force / f0)[free], atol=1e-12)  # force balance holds
    assert np.all(vel[~free] >= 0.0)  # hard stop
    # every velocity branch is exercised
    g = force / f0 / cosa - M.passive_force_length(lm / lo, curves=SIMM)
    c = a * M.active_force_length(lm / lo, curves=SIMM)
    assert np.any(g <= -SIMM.damping_norm) and np.any((g > -SIMM.damping_norm) & (g <= c)) and np.any(g > c)
    # vectorised loop, scalar kernel, stiffness kernel
    y = np.concatenate([lm, a])
    out = np.empty((2, n))
    M.tendon_forces_and_fiber_velocities_simd(n, lmt[None, :], 0, 0, y, 0, n, np.asfortranarray(mp), P, out, 0, 1)
    np.testing.assert_allclose(out[0], force, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out[1], vel, rtol=1e-10, atol=1e-12)
    for i in range(0, n, 97):
        fi, vi = M.tendon_force_and_fiber_velocity_one(lmt[i], lm[i], a[i], *mp[i], P)
        fs, vs, _, _ = X.tendon_force_fiber_velocity_and_stiffness_one(lmt[i], lm[i], a[i], *mp[i], P)
        assert fi == force[i] and vi == vel[i] and fs == force[i] and vs == vel[i]


def test_stiffness_kernel_matches_finite_differences():
    n = 400
    mp, lmt, lm, a = _random_muscles(n, seed=4)
    f, v, dv, dvmt = (np.empty(n) for _ in range(4))
    X.tendon_force_fiber_velocity_and_stiffness(lmt, lm, a, mp, P, f, v, dv, dvmt)
    hstep = 1e-8
    fp, vp, fm_, vm_ = (np.empty(n) for _ in range(4))
    M.tendon_force_and_fiber_velocity(lmt, lm + hstep, a, mp, P, fp, vp)
    M.tendon_force_and_fiber_velocity(lmt, lm - hstep, a, mp, P, fm_, vm_)
    fd = (vp - vm_) / (2 * hstep)
    M.tendon_force_and_fiber_velocity(lmt + hstep, lm, a, mp, P, fp, vp)
    M.tendon_force_and_fiber_velocity(lmt - hstep, lm, a, mp, P, fm_, vm_)
    fd_mt = (vp - vm_) / (2 * hstep)
    lo, lts, h = mp[:, 1], mp[:, 2], mp[:, 3]
    cosa = M.pennation_cosine(lm, thickness_m=h, curves=SIMM)
    strain = (lmt - lm * cosa - lts) / lts
    g = f / mp[:, 0] / cosa - M.passive_force_length(lm / lo, curves=SIMM)
    c = a * M.active_force_length(lm / lo, curves=SIMM)
    smooth = ((np.abs(strain) > 1e-4) & (np.abs(g - c) > 1e-4) & (np.abs(g + SIMM.damping_norm) > 1e-4)
              & (lm > SIMM.min_fiber_length_norm * lo + 1e-6) & (lm > h / math.sin(SIMM.max_pennation_rad) + 1e-6))
    assert smooth.sum() > 200
    scale = np.maximum(np.abs(fd), 1.0)
    np.testing.assert_array_less(np.abs(dv - fd)[smooth] / scale[smooth], 2e-5)
    np.testing.assert_array_less(np.abs(dvmt - fd_mt)[smooth] / np.maximum(np.abs(fd_mt), 1.0)[smooth], 2e-5)


def test_equilibrium_balances_forces_with_simm_curves():
    n = 300
    mp, lmt, _, a = _random_muscles(n, seed=7)
    lm = M.equilibrium_fiber_lengths(lmt, a, muscle_params=mp, curve_params=P)
    f, v = np.empty(n), np.empty(n)
    M.tendon_force_and_fiber_velocity(lmt, lm, a, mp, P, f, v)
    interior = lm > SIMM.min_fiber_length_norm * mp[:, 1] * (1 + 1e-9)
    np.testing.assert_allclose(v[interior] / (10 * mp[interior, 1]), 0.0, atol=1e-9)
    assert np.all(np.isfinite(lm))


# --------------------------------------------------------------------------------------------- OpenSim


def _params(r):
    return M.pack_muscle_parameters(peak_isometric_force_N=[r["peak_isometric_force_N"]],
                                    optimal_fiber_length_m=[r["optimal_fiber_length_m"]],
                                    tendon_slack_length_m=[r["tendon_slack_length_m"]],
                                    pennation_at_optimal_rad=[math.radians(r["pennation_at_optimal_deg"])])


def _ours_state(r):
    mp = _params(r)
    f, v = M.tendon_force_and_fiber_velocity_one(r["mt_length_m"], r["fiber_length_m"], r["activation"], *mp[0], P)
    lo = r["optimal_fiber_length_m"]
    cosa = float(M.pennation_cosine(r["fiber_length_m"], thickness_m=mp[0, 3], curves=SIMM))
    g = f / r["peak_isometric_force_N"] / cosa - float(M.passive_force_length(r["fiber_length_m"] / lo,
                                                                              curves=SIMM))
    return f, v, g


def test_against_opensim_table_state_route():
    """Tendon force within 1 % of F0 (in fact ~1e-12) and fibre velocity of OpenSim's computeActuation.

    Documented difference: OpenSim clamps the velocity-dependent force ``g = F_T/cos(alpha) - f_PE`` at 0 (a
    passive force exceeding a slack tendon's is ignored); our force balance keeps it (the fibre then shortens a
    little faster). Rows with g < 0 are compared for the force only.
    """
    rows = [r for r in _reference_rows() if r["kind"] == "state"]
    assert len(rows) > 400
    n_vel = 0
    for r in rows:
        f, v, g = _ours_state(r)
        f0, lo = r["peak_isometric_force_N"], r["optimal_fiber_length_m"]
        assert abs(f - r["tendon_force_N"]) < 0.01 * f0, r
        if g >= 0.0 and r["fiber_length_m"] > SIMM.min_fiber_length_norm * lo:
            assert v / (10 * lo) == pytest.approx(r["fiber_velocity_m_s"] / (10 * lo), abs=1e-9), r
            n_vel += 1
    assert n_vel > 0.6 * len(rows)


def test_against_opensim_table_isometric():
    """OpenSim's computeIsometricForce (tolerance 0.01 N) vs our equilibrium: tendon force within 1 % of F0."""
    rows = [r for r in _reference_rows() if r["kind"] == "isometric"]
    assert len(rows) >= 50
    worst = 0.0
    for r in rows:
        mp = _params(r)
        lm = M.equilibrium_fiber_lengths([r["mt_length_m"]], [r["activation"]], muscle_params=mp, curve_params=P)
        f = np.empty(1)
        v = np.empty(1)
        M.tendon_force_and_fiber_velocity(np.array([r["mt_length_m"]]), lm, np.array([r["activation"]]), mp, P, f, v)
        err = abs(f[0] - r["tendon_force_N"]) / r["peak_isometric_force_N"]
        worst = max(worst, err)
        assert err < 0.01, (r, f[0])
    assert worst < 1e-3


def test_against_opensim_directly():
    """The same comparisons on fresh random cases, when opensim is importable (extra ``opensim``)."""
    pytest.importorskip("opensim")
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(
        "opensim_schutte1993_reference",
        Path(__file__).resolve().parents[1] / "bench" / "opensim_schutte1993_reference.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    mod.MUSCLES = {"tibialis_anterior": (1375.0, 0.098, 0.223, 5.0), "gastrocnemius": (2225.0, 0.045, 0.408, 17.0)}
    mod.FIBER_LENGTHS_NORM = (0.55, 0.9, 1.2, 1.6)
    mod.TENDON_STRAINS = (0.003, 0.015, 0.035)
    mod.ACTIVATIONS = (0.2, 0.8)
    mod.ISOMETRIC_FIBER_LENGTHS_NORM = (0.8, 1.2)
    _, rows = mod.generate()
    for r in rows:
        f0 = r["peak_isometric_force_N"]
        if r["kind"] == "state":
            f, v, g = _ours_state(r)
            assert abs(f - r["tendon_force_N"]) < 0.01 * f0
            if g >= 0.0:
                assert v == pytest.approx(r["fiber_velocity_m_s"], abs=1e-9 * r["optimal_fiber_length_m"])
        else:
            mp = _params(r)
            lm = M.equilibrium_fiber_lengths([r["mt_length_m"]], [r["activation"]], muscle_params=mp,
                                             curve_params=P)
            f = np.empty(1)
            v = np.empty(1)
            M.tendon_force_and_fiber_velocity(np.array([r["mt_length_m"]]), lm, np.array([r["activation"]]), mp, P,
                                              f, v)
            assert abs(f[0] - r["tendon_force_N"]) < 0.01 * f0
