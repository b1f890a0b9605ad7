"""Hill musculotendon model: analytic limits, inversion round trips, two routes, equilibrium."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import trapezoid  # numpy.trapezoid needs numpy >= 2.0

from cyclecli.model import musculotendon as M
from cyclecli.model.musculotendon import experimental as X

CURVES = M.HillCurves.thelen2003()  # the closed forms tested here; SIMM curves: test_model_muscle_curves.py
P = CURVES.as_array()


def _params(n, rng, pennated=True):
    return M.pack_muscle_parameters(
        peak_isometric_force_N=rng.uniform(200.0, 4000.0, n),
        optimal_fiber_length_m=rng.uniform(0.03, 0.2, n),
        tendon_slack_length_m=rng.uniform(0.02, 0.4, n),
        pennation_at_optimal_rad=rng.uniform(0.0, 0.4, n) if pennated else np.zeros(n),
    )


def _one(f0, lo, lts, pen):
    return M.pack_muscle_parameters(peak_isometric_force_N=f0, optimal_fiber_length_m=lo, tendon_slack_length_m=lts,
                                    pennation_at_optimal_rad=pen)


def _run_kernel(lmt, lm, act, mp, p=P):
    f = np.empty(len(lmt))
    v = np.empty(len(lmt))
    M.tendon_force_and_fiber_velocity(np.asarray(lmt, float), np.asarray(lm, float), np.asarray(act, float),
                                      mp, p, f, v)
    return f, v


# --- curves ---------------------------------------------------------------------------------------------------

def test_isometric_force_at_optimal_length_full_activation_is_peak_force():
    assert M.fiber_force_norm(1.0, 0.0, 1.0, curves=CURVES) == pytest.approx(1.0, abs=1e-15)
    # through the MT kernel: unpennated fibre at l_o, tendon at the strain of F0 -> F_T = F0 and v = 0
    mp = _one([1500.0], [0.09], [0.25], [0.0])
    lmt = 0.09 + 0.25 * (1.0 + CURVES.tendon_strain_at_f0)
    f, v = _run_kernel([lmt], [0.09], [1.0], mp)
    assert f[0] == pytest.approx(1500.0, rel=1e-12)
    assert abs(v[0]) < 1e-12


def test_isometric_pennated_muscle_transmits_f0_cos_alpha():
    alpha0 = 0.3
    lo, lts, f0 = 0.05, 0.3, 2000.0
    mp = _one([f0], [lo], [lts], [alpha0])
    strain = M.tendon_strain_from_force(math.cos(alpha0), curves=CURVES)
    lmt = lo * math.cos(alpha0) + lts * (1.0 + strain)
    f, v = _run_kernel([lmt], [lo], [1.0], mp)
    assert f[0] == pytest.approx(f0 * math.cos(alpha0), rel=1e-12)
    assert abs(v[0]) < 1e-10
    lm_eq = M.equilibrium_fiber_lengths([lmt], [1.0], muscle_params=mp, curve_params=P)
    assert lm_eq[0] == pytest.approx(lo, rel=1e-10)


def test_force_length_curves():
    assert M.active_force_length(1.0, curves=CURVES) == 1.0
    x = np.linspace(0.3, 1.9, 161)
    fl = M.active_force_length(x, curves=CURVES)
    assert np.all(fl <= 1.0) and x[np.argmax(fl)] == pytest.approx(1.0)  # peak at l_o
    fpe = M.passive_force_length(x, curves=CURVES)
    assert np.all(fpe[x <= 1.0] == 0.0)
    assert M.passive_force_length(1.0 + CURVES.passive_fl_strain_at_f0, curves=CURVES) == pytest.approx(1.0, 1e-14)
    assert np.all(np.diff(fpe[x > 1.0]) > 0)


def test_force_velocity_limits_and_hill_hyperbola():
    A = CURVES.fv_curvature
    assert M.force_velocity(-1.0, curves=CURVES) == 0.0
    assert M.force_velocity(-1.7, curves=CURVES) == 0.0
    assert M.force_velocity(0.0, curves=CURVES) == 1.0
    # eccentric plateau
    assert M.force_velocity(1e9, curves=CURVES) == pytest.approx(CURVES.fv_eccentric_max, rel=1e-9)
    # Hill (1938): (F + a)(v + b) = (F0 + a) b, normalised: (f + A)(A - v) = A (1 + A) for shortening v < 0
    v = np.linspace(-1.0, 0.0, 51)
    f = M.force_velocity(v, curves=CURVES)
    np.testing.assert_allclose((f + A) * (A - v), A * (1.0 + A), rtol=1e-13)
    # monotone increasing over the whole range
    vv = np.linspace(-1.0, 5.0, 601)
    assert np.all(np.diff(M.force_velocity(vv, curves=CURVES)) > 0)


def test_force_velocity_slopes_at_isometric():
    h = 1e-7
    slope_c = (M.force_velocity(0.0, curves=CURVES) - M.force_velocity(-h, curves=CURVES)) / h
    slope_e = (M.force_velocity(h, curves=CURVES) - M.force_velocity(0.0, curves=CURVES)) / h
    A = CURVES.fv_curvature
    assert slope_c == pytest.approx(1.0 + 1.0 / A, rel=1e-5)
    ratio = (CURVES.fv_eccentric_max - 1.0) / CURVES.fv_eccentric_slope_k
    assert slope_e / slope_c == pytest.approx(ratio, rel=1e-5)


def test_zero_force_at_max_shortening_without_damping_and_damping_force_with_it():
    nodamp = dataclasses.replace(CURVES, damping_norm=0.0)
    assert M.fiber_force_norm(1.0, -1.0, 1.0, curves=nodamp) == 0.0
    assert M.fiber_force_norm(1.0, -1.0, 1.0, curves=CURVES) == pytest.approx(-CURVES.damping_norm, abs=1e-15)
    # isometric fibre force is independent of the damping
    assert M.fiber_force_norm(1.0, 0.0, 1.0, curves=nodamp) == M.fiber_force_norm(1.0, 0.0, 1.0, curves=CURVES)


def test_tendon_force_at_reference_strain_and_continuity():
    assert M.tendon_force_length(CURVES.tendon_strain_at_f0, curves=CURVES) == pytest.approx(1.0, abs=1e-14)
    assert M.tendon_force_length(0.0, curves=CURVES) == 0.0
    assert M.tendon_force_length(-0.01, curves=CURVES) == 0.0
    et = CURVES.tendon_toe_strain
    assert M.tendon_force_length(et, curves=CURVES) == pytest.approx(CURVES.tendon_toe_force_norm, rel=1e-14)
    h = 1e-8
    left = (M.tendon_force_length(et, curves=CURVES) - M.tendon_force_length(et - h, curves=CURVES)) / h
    right = (M.tendon_force_length(et + h, curves=CURVES) - M.tendon_force_length(et, curves=CURVES)) / h
    assert left == pytest.approx(right, rel=1e-5)
    assert right == pytest.approx(CURVES.tendon_linear_stiffness_norm, rel=1e-6)
    # a different reference strain moves the curve accordingly
    c2 = dataclasses.replace(CURVES, tendon_strain_at_f0=0.05)
    assert M.tendon_force_length(0.05, curves=c2) == pytest.approx(1.0, abs=1e-14)


def test_tendon_strain_inverse_round_trip():
    e = np.linspace(0.0, 0.06, 301)
    f = M.tendon_force_length(e, curves=CURVES)
    np.testing.assert_allclose(M.tendon_strain_from_force(f, curves=CURVES), e, atol=1e-15, rtol=1e-12)


# --- inversion ------------------------------------------------------------------------------------------------

def test_velocity_inversion_round_trip_all_branches():
    rng = np.random.default_rng(1)
    n = 4000
    ln = rng.uniform(0.4, 1.7, n)
    v = np.concatenate([rng.uniform(-3.0, -1.0, n // 4), rng.uniform(-1.0, 0.0, n // 4),
                        rng.uniform(0.0, 3.0, n // 4), rng.uniform(0.0, 1e-3, n // 8),
                        rng.uniform(-1e-3, 0.0, n - 7 * (n // 8))])
    a = rng.uniform(0.0, 1.0, n)
    a[:200] = 0.0
    fl = M.active_force_length(ln, curves=CURVES)
    g = a * fl * M.force_velocity(v, curves=CURVES) + CURVES.damping_norm * v
    v_back = np.array([M.fiber_velocity_norm(g[i], a[i] * fl[i], P) for i in range(n)])
    np.testing.assert_allclose(v_back, v, rtol=1e-10, atol=1e-10)


def test_musculotendon_round_trip_through_tendon():
    """Forward: (l_M, v_M, a) -> F_M -> F_T -> tendon length -> l_MT; the kernel must recover v_M and F_T."""
    rng = np.random.default_rng(2)
    n = 300
    mp = _params(n, rng)
    lo = mp[:, M.MP_OPTIMAL_FIBER_LENGTH]
    lts = mp[:, M.MP_TENDON_SLACK_LENGTH]
    f0 = mp[:, M.MP_PEAK_FORCE]
    ln = rng.uniform(0.6, 1.5, n)
    vn = rng.uniform(-0.9, 1.5, n)
    a = rng.uniform(0.05, 1.0, n)
    lm = ln * lo
    fm = M.fiber_force_norm(ln, vn, a, curves=CURVES)
    keep = fm > 1e-3  # a taut tendon is needed to define the velocity from the force
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, M.MP_THICKNESS], curves=CURVES)
    ft = np.where(keep, fm * cosa, 0.0)
    lt = lts * (1.0 + M.tendon_strain_from_force(ft, curves=CURVES))
    lmt = lt + lm * cosa
    f, v = _run_kernel(lmt[keep], lm[keep], a[keep], mp[keep])
    np.testing.assert_allclose(f, ft[keep] * f0[keep], rtol=1e-11)
    vmax = CURVES.max_contraction_velocity_lopt_s * lo[keep]
    np.testing.assert_allclose(v / vmax, vn[keep], rtol=1e-10, atol=1e-10)


def test_zero_activation_slack_tendon_fibre_at_rest():
    mp = _one([1000.0], [0.1], [0.2], [0.0])
    f, v = _run_kernel([0.25], [0.09], [0.0], mp)  # tendon slack, fibre shorter than l_o: no force anywhere
    assert f[0] == 0.0 and v[0] == 0.0
    f, v = _run_kernel([0.25], [0.09], [0.5], mp)  # active fibre with a slack tendon shortens
    assert f[0] == 0.0 and v[0] < 0.0


def test_numba_and_numpy_routes_agree():
    rng = np.random.default_rng(3)
    n = 200
    mp = _params(n, rng)
    lo = mp[:, M.MP_OPTIMAL_FIBER_LENGTH]
    lm = lo * rng.uniform(0.6, 1.5, n)
    lmt = lm + mp[:, M.MP_TENDON_SLACK_LENGTH] * rng.uniform(0.98, 1.04, n)
    a = rng.uniform(0.0, 1.0, n)
    out = M.musculotendon_outputs(lmt, lm, a, muscle_params=mp, curve_params=P)
    f, v = _run_kernel(lmt, lm, a, mp)
    np.testing.assert_array_equal(out["tendon_force_N"], f)
    np.testing.assert_array_equal(out["fiber_velocity_m_s"], v)
    # components add up and the numpy curve route gives the same fibre force at the kernel's velocity
    np.testing.assert_allclose(out["active_force_N"] + out["passive_force_N"] + out["damping_force_N"],
                               out["fiber_force_N"], rtol=1e-10, atol=1e-9)
    vn = v / (CURVES.max_contraction_velocity_lopt_s * lo)
    fm_np = M.fiber_force_norm(lm / lo, vn, a, curves=CURVES) * mp[:, M.MP_PEAK_FORCE]
    np.testing.assert_allclose(fm_np, out["fiber_force_N"], rtol=1e-10, atol=1e-9)
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, M.MP_THICKNESS], curves=CURVES)
    np.testing.assert_allclose(out["fiber_force_N"] * cosa, f, rtol=1e-12, atol=1e-12)
    # constant thickness: l_M sin(alpha) = l_o sin(alpha_o)
    np.testing.assert_allclose(lm * np.sin(out["pennation_rad"]), mp[:, M.MP_THICKNESS], rtol=1e-9, atol=1e-15)


def test_geometric_scaling():
    """Scaling l_o and l_Ts (and l_MT, l_M) by s leaves forces unchanged and scales velocities by s."""
    rng = np.random.default_rng(4)
    n = 50
    mp = _params(n, rng)
    lm = mp[:, 1] * rng.uniform(0.7, 1.3, n)
    lmt = lm + mp[:, 2] * rng.uniform(1.0, 1.03, n)
    a = rng.uniform(0, 1, n)
    s = 1.79 / 1.80
    mps = mp.copy()
    mps[:, 1:] *= s
    f1, v1 = _run_kernel(lmt, lm, a, mp)
    f2, v2 = _run_kernel(lmt * s, lm * s, a, mps)
    np.testing.assert_allclose(f2, f1, rtol=1e-10)
    np.testing.assert_allclose(v2, v1 * s, rtol=1e-9, atol=1e-12)


# --- equilibrium ----------------------------------------------------------------------------------------------

def test_isometric_equilibrium_gives_zero_fibre_velocity():
    rng = np.random.default_rng(5)
    n = 300
    mp = _params(n, rng)
    lmt = mp[:, 1] * rng.uniform(0.5, 1.5, n) + mp[:, 2] * rng.uniform(1.0, 1.04, n)
    a = rng.uniform(0.0, 1.0, n)
    lm = M.equilibrium_fiber_lengths(lmt, a, muscle_params=mp, curve_params=P)
    f, v = _run_kernel(lmt, lm, a, mp)
    vmax = CURVES.max_contraction_velocity_lopt_s * mp[:, 1]
    assert np.max(np.abs(v / vmax)) < 1e-9
    assert np.all(f >= 0)


def test_equilibrium_matching_mt_velocity():
    rng = np.random.default_rng(6)
    n = 200
    mp = _params(n, rng)
    lmt = mp[:, 1] * rng.uniform(0.8, 1.2, n) + mp[:, 2] * rng.uniform(1.01, 1.04, n)
    a = rng.uniform(0.1, 1.0, n)
    vmt = rng.uniform(-0.3, 0.3, n)
    lm = M.equilibrium_fiber_lengths(lmt, a, muscle_params=mp, curve_params=P, vmt_m_s=vmt)
    f, v = _run_kernel(lmt, lm, a, mp)
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, M.MP_THICKNESS], curves=CURVES)
    taut = f > 0
    assert taut.sum() > n // 2
    np.testing.assert_allclose(v[taut], vmt[taut] * cosa[taut], rtol=1e-7, atol=1e-9)


def test_equilibrium_of_slack_musculotendon_is_tendon_slack_point():
    mp = _one([800.0], [0.1], [0.3], [0.0])
    lm = M.equilibrium_fiber_lengths([0.38], [0.0], muscle_params=mp, curve_params=P)
    assert lm[0] == pytest.approx(0.08, rel=1e-12)


# --- power, validation ---------------------------------------------------------------------------------------

def test_power_sign_convention():
    assert M.fiber_power_W(100.0, -0.2) == pytest.approx(20.0)  # shortening under tension generates
    assert M.musculotendon_power_W(100.0, 0.1) == pytest.approx(-10.0)  # stretched: absorbs


@pytest.mark.parametrize("field,value", [("damping_norm", -0.1), ("fv_eccentric_max", 0.9),
                                         ("tendon_strain_at_f0", 0.0), ("max_pennation_rad", 2.0),
                                         ("fv_curvature", float("nan"))])
def test_hill_curves_validation(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CURVES, **{field: value})


def test_pack_muscle_parameters_validation():
    with pytest.raises(ValueError):
        _one([1.0, 2.0], [0.1], [0.2], [0.0])
    with pytest.raises(ValueError):
        _one([-1.0], [0.1], [0.2], [0.0])


def test_muscle_table_from_set_repeats_one_leg_for_both():
    from types import SimpleNamespace
    one = SimpleNamespace(peak_isometric_force_N=np.array([100.0, 200.0]), optimal_fiber_length_m=np.array([0.1, 0.2]),
                          tendon_slack_length_m=np.array([0.3, 0.4]), pennation_at_optimal_rad=np.array([0.0, 0.5]))
    t = M.muscle_table_from_set(one)
    assert t.shape == (4, M.N_MUSCLE_PARAMS)
    np.testing.assert_array_equal(t[:2], t[2:])
    assert t[1, M.MP_THICKNESS] == pytest.approx(0.2 * math.sin(0.5))


def test_fiber_velocity_derivatives_match_finite_differences():
    rng = np.random.default_rng(7)
    n = 400
    mp = _params(n, rng)
    lo, lts = mp[:, 1], mp[:, 2]
    lm = lo * rng.uniform(0.6, 1.5, n)
    lmt = lm + lts * rng.uniform(0.99, 1.04, n)
    a = rng.uniform(0.0, 1.0, n)
    f, v = np.empty(n), np.empty(n)
    dl, dmt = np.empty(n), np.empty(n)
    X.tendon_force_fiber_velocity_and_stiffness(lmt, lm, a, mp, P, f, v, dl, dmt)
    f_ref, v_ref = _run_kernel(lmt, lm, a, mp)
    np.testing.assert_array_equal(f, f_ref)
    np.testing.assert_array_equal(v, v_ref)
    h = 1e-7 * lo
    _, vp = _run_kernel(lmt, lm + h, a, mp)
    _, vm = _run_kernel(lmt, lm - h, a, mp)
    fd_l = (vp - vm) / (2 * h)
    _, vp = _run_kernel(lmt + h, lm, a, mp)
    _, vm = _run_kernel(lmt - h, lm, a, mp)
    fd_mt = (vp - vm) / (2 * h)
    # stay away from the kinks of the curves (v = 0, v = -v_max, l = l_o, end of the tendon toe, slack tendon)
    vn = v / (10.0 * lo)
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, 3], curves=CURVES)
    strain = (lmt - lm * cosa - lts) / lts
    smooth = ((np.abs(vn) > 1e-3) & (np.abs(vn + 1) > 1e-3) & (np.abs(lm / lo - 1) > 1e-3)
              & (np.abs(strain - CURVES.tendon_toe_strain) > 1e-4) & (np.abs(strain) > 1e-4))
    assert smooth.sum() > n // 2
    scale = np.abs(fd_l[smooth]).max()
    np.testing.assert_allclose(dl[smooth], fd_l[smooth], rtol=1e-5, atol=1e-7 * scale)
    np.testing.assert_allclose(dmt[smooth], fd_mt[smooth], rtol=1e-5, atol=1e-7 * scale)
    assert np.all(dl <= 0.0)  # the fibre state is locally stable


def _tendon_energy_J(strain, f0, lts):
    """Closed-form strain energy of the tendon curve: F0 l_Ts * integral of f_T."""
    et, ft, k = CURVES.tendon_toe_strain, CURVES.tendon_toe_force_norm, CURVES.tendon_toe_shape_factor
    e = np.clip(strain, 0.0, None)
    et_c = np.minimum(e, et)
    toe = ft / math.expm1(k) * (et / k * np.expm1(k * et_c / et) - et_c)
    d = np.maximum(e - et, 0.0)
    return f0 * lts * (toe + ft * d + 0.5 * CURVES.tendon_linear_stiffness_norm * d**2)


def test_energy_balance_of_a_driven_musculotendon():
    """Tendon strain energy change = fibre power generated + power put in at the MT ends (balance law).

    d E_T / dt = F_T v_T with v_T = v_MT - v_M / cos(alpha) and F_T = F_M cos(alpha), so
    Delta E_T = int(-F_M v_M) dt + int(F_T v_MT) dt. This ties the tendon curve, pennation and the velocity kernel.
    """
    from scipy.integrate import solve_ivp

    f0, lo, lts, pen = 1500.0, 0.09, 0.20, 0.25
    mp = _one([f0], [lo], [lts], [pen])
    amp, omega, lmt0 = 0.01, 2 * np.pi * 1.5, lo * math.cos(pen) + lts * 1.02

    def lmt(t):
        return lmt0 + amp * np.sin(omega * t)

    def vmt(t):
        return amp * omega * np.cos(omega * t)

    def act(t):
        return 0.3 + 0.3 * np.sin(3.0 * t)

    buf = {k: np.empty(1) for k in ("f", "v")}

    def rhs(t, y):
        M.tendon_force_and_fiber_velocity(np.array([lmt(t)]), y[:1].copy(), np.array([act(t)]), mp, P,
                                          buf["f"], buf["v"])
        lm = y[0]
        cosa = math.sqrt(lm * lm - mp[0, 3] ** 2) / lm
        ft = buf["f"][0]
        fm = ft / cosa
        return [buf["v"][0], -fm * buf["v"][0], ft * vmt(t)]

    sol = solve_ivp(rhs, (0.0, 1.0), [lo * 1.05, 0.0, 0.0], method="Radau", rtol=1e-11, atol=1e-13)
    assert sol.success
    lm_end = sol.y[0, -1]
    strain = lambda lm, t: (lmt(t) - math.sqrt(lm**2 - mp[0, 3] ** 2) - lts) / lts  # noqa: E731
    e0 = _tendon_energy_J(strain(lo * 1.05, 0.0), f0, lts)
    e1 = _tendon_energy_J(strain(lm_end, 1.0), f0, lts)
    w_fibre, w_ends = sol.y[1, -1], sol.y[2, -1]
    assert abs(w_fibre) > 0.1 and abs(w_ends) > 0.1  # both terms matter
    assert (e1 - e0) == pytest.approx(w_fibre + w_ends, rel=1e-6, abs=1e-7)


def _stiff_passive_muscle():
    """Biceps-femoris-short-head-like actuator at a = 0, fibre stretched to 1.4 l_o: a stiff fibre state."""
    lo, lts, pen = 0.173, 0.10, 0.4
    mp = _one([800.0], [lo], [lts], [pen])
    cosa = M.pennation_cosine(1.4 * lo, thickness_m=mp[0, 3], curves=CURVES)
    strain = M.tendon_strain_from_force(M.passive_force_length(1.4, curves=CURVES) * cosa, curves=CURVES)
    lmt = np.array([1.4 * lo * cosa + lts * (1.0 + strain)])
    return mp, lmt, lo


@pytest.mark.parametrize("max_iter", [30, 1])
def test_implicit_fibre_step_is_stable_where_explicit_rk4_is_not(max_iter):
    mp, lmt, lo = _stiff_passive_muscle()
    a = np.array([0.0])
    leq = M.equilibrium_fiber_lengths(lmt, a, muscle_params=mp, curve_params=P)[0]
    assert leq == pytest.approx(1.4 * lo, rel=1e-9)
    f, v, dl, dmt = (np.empty(1) for _ in range(4))
    X.tendon_force_fiber_velocity_and_stiffness(lmt, np.array([leq]), a, mp, P, f, v, dl, dmt)
    h = 1e-3
    assert dl[0] * h < -2.79  # outside the RK4 stability interval

    def vel(x):
        M.tendon_force_and_fiber_velocity(lmt, np.array([x]), a, mp, P, f, v)
        return v[0]

    x_rk = x_im = leq + 1e-3 * lo
    x_arr = np.array([x_im])
    for _ in range(30):
        k1 = vel(x_rk)
        k2 = vel(x_rk + 0.5 * h * k1)
        k3 = vel(x_rk + 0.5 * h * k2)
        k4 = vel(x_rk + h * k3)
        x_rk += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X.fiber_lengths_implicit_step(lmt, x_arr, a, h, mp, P, x_arr, max_iter=max_iter)
    assert abs(x_rk - leq) > 10 * 1e-3 * lo  # explicit RK4 at 1 ms drifts away
    assert abs(x_arr[0] - leq) < 1e-12 * lo  # backward Euler relaxes onto the equilibrium


def test_implicit_fibre_step_with_a_huge_step_lands_on_equilibrium():
    rng = np.random.default_rng(8)
    n = 200
    mp = _params(n, rng)
    lmt = mp[:, 1] * rng.uniform(0.6, 1.4, n) + mp[:, 2] * rng.uniform(1.0, 1.03, n)
    a = rng.uniform(0.0, 1.0, n)
    leq = M.equilibrium_fiber_lengths(lmt, a, muscle_params=mp, curve_params=P)
    x = leq * rng.uniform(0.95, 1.05, n)
    X.fiber_lengths_implicit_step(lmt, x, a, 1e6, mp, P, x)
    np.testing.assert_allclose(x, leq, rtol=1e-7)


@pytest.mark.parametrize("max_iter", [30, 1])
def test_implicit_fibre_step_converges_at_first_order(max_iter):
    from scipy.integrate import solve_ivp

    mp = _one([1500.0], [0.09], [0.2], [0.25])

    def lmt(t):
        return 0.09 * math.cos(0.25) + 0.2 * 1.015 + 0.01 * math.sin(2 * math.pi * 1.5 * t)

    def act(t):
        return 0.4 + 0.3 * math.sin(4.0 * t)

    f, v = np.empty(1), np.empty(1)

    def rhs(t, y):
        M.tendon_force_and_fiber_velocity(np.array([lmt(t)]), y.copy(), np.array([act(t)]), mp, P, f, v)
        return v.copy()

    y0 = M.equilibrium_fiber_lengths([lmt(0.0)], [act(0.0)], muscle_params=mp, curve_params=P)
    t_end = 0.4
    ref = solve_ivp(rhs, (0.0, t_end), y0, method="Radau", rtol=1e-12, atol=1e-14).y[0, -1]
    errs = []
    for n_steps in (200, 400, 800):
        dt = t_end / n_steps
        x = y0.copy()
        for k in range(1, n_steps + 1):
            X.fiber_lengths_implicit_step(np.array([lmt(k * dt)]), x, np.array([act(k * dt)]), dt, mp, P, x,
                                          max_iter=max_iter)
        errs.append(abs(x[0] - ref))
    assert errs[0] < 2e-4 * 0.09
    if max_iter > 1:  # backward Euler: first order
        assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.1)
        assert errs[1] / errs[2] == pytest.approx(2.0, rel=0.1)
    else:  # linearly implicit Euler: at least first order, pre-asymptotic here
        assert errs[0] / errs[1] > 1.8 and errs[1] / errs[2] > 1.8


def test_tendon_strain_at_f0_sets_where_the_tendon_reaches_f0():
    c = dataclasses.replace(CURVES, tendon_strain_at_f0=0.04)
    assert M.tendon_force_length(0.04, curves=c) == pytest.approx(1.0, abs=1e-14)


def test_positive_negative_work():
    # piecewise linear power: exact
    t = np.array([0.0, 1.0, 2.0, 3.0])
    p = np.array([2.0, -2.0, -1.0, 3.0])
    pos, neg = M.positive_negative_work_J(p, t)
    # triangles: [0,1]: +0.5*2*0.5=0.5, -0.5; [1,2]: -1.5; [2,3]: crossing at 2.25: -0.125, +0.5*3*0.75=1.125
    assert pos == pytest.approx(0.5 + 1.125)
    assert neg == pytest.approx(-0.5 - 1.5 - 0.125)
    assert pos + neg == pytest.approx(trapezoid(p, t))
    # sine power over one period, two muscles: +-2/omega each
    tt = np.linspace(0.0, 1.0, 2001)
    pp = np.stack([np.sin(2 * np.pi * tt), -3 * np.sin(2 * np.pi * tt)], axis=1)
    pos, neg = M.positive_negative_work_J(pp, tt)
    np.testing.assert_allclose(pos, [1 / np.pi, 3 / np.pi], rtol=1e-6)
    np.testing.assert_allclose(neg, [-1 / np.pi, -3 / np.pi], rtol=1e-6)
    with pytest.raises(ValueError):
        M.positive_negative_work_J(p, t[::-1])


def test_active_fibre_of_a_slack_musculotendon_stops_at_its_minimum_length():
    lo = 0.06
    mp = _one([1000.0], [lo], [0.39], [0.3])
    lmt = np.array([0.39])  # tendon slack at any fibre length
    stop = CURVES.min_fiber_length_norm * lo
    f, v = _run_kernel([0.39, 0.39], [1.2 * stop, stop], [1.0, 1.0], _one([1000.0] * 2, [lo] * 2, [0.39] * 2,
                                                                          [0.3] * 2))
    assert np.all(f == 0.0)
    assert v[0] < 0.0 and v[1] == 0.0  # shortens above the stop, rests on it
    leq = M.equilibrium_fiber_lengths(lmt, [1.0], muscle_params=mp, curve_params=P)
    assert leq[0] == pytest.approx(stop, rel=1e-12)
    x = np.array([0.9 * lo])
    for _ in range(50):
        X.fiber_lengths_implicit_step(lmt, x, np.array([1.0]), 0.01, mp, P, x)
        assert x[0] >= stop * (1 - 1e-12)
    assert x[0] == pytest.approx(stop, rel=1e-9)
    # lengthening away from the stop is free
    f, v = _run_kernel([0.39 + 0.05], [stop], [0.0], mp)
    assert f[0] > 0.0 and v[0] > 0.0


def test_equilibria_over_the_delp_grid_with_delp_parameters(reference_dir):
    """Delp (gait2392) parameters at OpenSim's musculotendon lengths over the whole hip/knee/ankle grid."""
    import csv
    import json

    d = json.loads((reference_dir / "geometry" / "delp_sagittal_right_leg.json").read_text())
    lmt, rows = [], []
    with open(reference_dir / "geometry" / "reference_moment_arms.csv", newline="") as fh:
        for rec in csv.DictReader(fh):
            if rec["sweep"] != "grid":
                continue
            m = d["muscles"][rec["muscle"]]
            lmt.append(float(rec["mt_length_m"]))
            rows.append((m["max_isometric_force_N"], m["optimal_fiber_length_m"], m["tendon_slack_length_m"],
                         m["pennation_at_optimal_rad"]))
    lmt = np.array(lmt)
    rows = np.array(rows)
    assert lmt.size > 20000
    mp = M.pack_muscle_parameters(peak_isometric_force_N=rows[:, 0], optimal_fiber_length_m=rows[:, 1],
                                  tendon_slack_length_m=rows[:, 2], pennation_at_optimal_rad=rows[:, 3])
    for a in (0.0, 0.3, 1.0):
        act = np.full(lmt.size, a)
        lm = M.equilibrium_fiber_lengths(lmt, act, muscle_params=mp, curve_params=P)
        out = M.musculotendon_outputs(lmt, lm, act, muscle_params=mp, curve_params=P)
        assert np.all(np.isfinite(out["tendon_force_N"])) and np.all(out["tendon_force_N"] >= 0)
        assert np.max(np.abs(out["fiber_velocity_m_s"] / (10.0 * rows[:, 1]))) < 1e-8
        ln = lm / rows[:, 1]
        assert ln.min() >= CURVES.min_fiber_length_norm * (1 - 1e-12) and ln.max() < 1.8
        # a fully active muscle never carries more than its isometric maximum plus passive force along its tendon
        if a == 1.0:
            bound = (M.active_force_length(ln, curves=CURVES) + M.passive_force_length(ln, curves=CURVES)) * rows[:, 0]
            assert np.all(out["tendon_force_N"] <= bound * (1 + 1e-9))


# --- the vectorised hot-path kernel ---------------------------------------------------------------------------

def test_exp_poly_matches_exp():
    for x in np.concatenate([np.linspace(-32.0, 32.0, 2001), [-1e-300, 0.0, 1e-12]]):
        assert M.exp_poly(x) == pytest.approx(math.exp(x), rel=1.5e-13)
    assert M.exp_poly(-100.0) == pytest.approx(math.exp(-M.EXP_POLY_RANGE), rel=1.5e-13)


def test_vectorised_kernel_equals_the_scalar_kernel_on_every_branch():
    """Slack and stretched tendons (toe and linear region), fibres shorter and longer than optimal, the
    damping-only, concentric and eccentric branches of the force-velocity inversion and the hard stop."""
    rng = np.random.default_rng(11)
    n = 4000
    mp = _params(n, rng)
    lo, lts = mp[:, M.MP_OPTIMAL_FIBER_LENGTH], mp[:, M.MP_TENDON_SLACK_LENGTH]
    lm = lo * rng.uniform(0.3, 1.8, n)
    lmt = lm + lts * rng.uniform(0.97, 1.06, n)
    act = rng.uniform(0.0, 1.0, n)
    act[::7] = 0.0
    f_ref, v_ref = _run_kernel(lmt, lm, act, mp)
    y = np.concatenate([lm, act])
    out = np.zeros((2, n))
    M.tendon_forces_and_fiber_velocities_simd(n, lmt[None, :], 0, 0, y, 0, n, np.asfortranarray(mp), P, out, 0, 1)
    np.testing.assert_allclose(out[0], f_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out[1], v_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(v_ref)))
    strain = (lmt - np.sqrt(np.maximum(lm, mp[:, M.MP_THICKNESS]) ** 2 - mp[:, M.MP_THICKNESS] ** 2) - lts) / lts
    vn = v_ref / (P[M.C_VMAX] * lo)
    # every branch was visited
    assert (strain <= 0).any() and ((strain > 0) & (strain <= CURVES.tendon_toe_strain)).any()
    assert (strain > CURVES.tendon_toe_strain).any()
    assert (vn < -1).any() and ((vn > -1) & (vn < 0)).any() and (vn > 0).any() and (v_ref == 0).any()
