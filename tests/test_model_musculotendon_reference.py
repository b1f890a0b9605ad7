"""Every compiled musculotendon kernel against the numpy reference curves, over the operating range.

The reference is :mod:`cyclecli.model.musculotendon.curves` (plain numpy, the equations as written). Each compiled
route (the scalar curve kernels, the per-muscle scalar kernels, the array kernels, the branch-free SIMD loop of
the default right-hand side, the undamped dispatch, the output record) must reproduce it, for both curve sets:

* the tendon force ``F0 f_T(strain)`` and every force component to 1e-12 relative (with a floor of 1e-12 F0 for
  forces near zero, where a relative error is meaningless);
* the fibre velocity through the force balance it solves: the numpy forward relation
  ``cos(alpha) (a f_L f_V(v) + f_PE + beta v)`` evaluated at the compiled velocity must give the compiled tendon
  force to 1e-12 F0. (The velocity itself is not compared to 1e-12 relative: near the branch points of the
  force-velocity inversion its sensitivity to a force error is large, and the SIMD loop's polynomial exp differs
  from libm's exp by up to 1e-13 relative; the balance is what the velocity is defined by.)

Operating range: fibre lengths 0.45-1.6 l_o (above the 0.4441 l_o stop, to the longest fibres of a simulation),
tendon strains from slack to the linear region, activations 0-1, pennation 0-0.4 rad.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cyclecli.model import musculotendon as M
from cyclecli.model.musculotendon import experimental as X
from cyclecli.model.musculotendon.kernels import (
    active_fl_one,
    force_velocity_one,
    passive_fl_one,
    tendon_force_norm_one,
)

CURVE_SETS = {"simm_schutte1993": M.HillCurves.simm_schutte1993(), "thelen2003": M.HillCurves.thelen2003()}
REL = 1e-12
"""Relative tolerance of the compiled kernels against the reference."""
FLOOR_F0 = 1e-12
"""Absolute floor of the comparisons of normalised forces (F0 units)."""


def _muscles(n, seed, curves):
    rng = np.random.default_rng(seed)
    mp = M.pack_muscle_parameters(peak_isometric_force_N=rng.uniform(200.0, 4000.0, n),
                                  optimal_fiber_length_m=rng.uniform(0.03, 0.2, n),
                                  tendon_slack_length_m=rng.uniform(0.02, 0.4, n),
                                  pennation_at_optimal_rad=rng.uniform(0.0, 0.4, n))
    lo, lts, h = mp[:, M.MP_OPTIMAL_FIBER_LENGTH], mp[:, M.MP_TENDON_SLACK_LENGTH], mp[:, M.MP_THICKNESS]
    lm = lo * rng.uniform(0.45, 1.6, n)
    cosa = M.pennation_cosine(lm, thickness_m=h, curves=curves)
    strain = rng.uniform(-0.01, 2.0 * curves.tendon_strain_at_f0, n)
    lmt = lm * cosa + lts * (1.0 + strain)
    act = rng.uniform(0.0, 1.0, n)
    act[::5] = 0.0
    act[1::5] = 1.0
    return mp, lmt, lm, act


def _reference_tendon_force_N(mp, lmt, lm, curves):
    cosa = M.pennation_cosine(lm, thickness_m=mp[:, M.MP_THICKNESS], curves=curves)
    strain = (lmt - lm * cosa - mp[:, M.MP_TENDON_SLACK_LENGTH]) / mp[:, M.MP_TENDON_SLACK_LENGTH]
    return mp[:, M.MP_PEAK_FORCE] * M.tendon_force_length(strain, curves=curves), cosa


def _balance_residual_f0(mp, lm, act, force_N, velocity_m_s, cosa, curves):
    """|F_T/F0 - cos(alpha) (a f_L f_V + f_PE + beta v)| with the numpy forward relation, at the compiled v."""
    lo = mp[:, M.MP_OPTIMAL_FIBER_LENGTH]
    vn = velocity_m_s / (curves.max_contraction_velocity_lopt_s * lo)
    fm = M.fiber_force_norm(lm / lo, vn, act, curves=curves)
    return np.abs(force_N / mp[:, M.MP_PEAK_FORCE] - cosa * fm)


def _close(ours, ref, scale):
    """Largest error in units of max(REL |ref|, FLOOR * scale)."""
    return float(np.max(np.abs(ours - ref) / np.maximum(REL * np.abs(ref), FLOOR_F0 * scale)))


def _at_stop(mp, lm, curves):
    return lm <= curves.min_fiber_length_norm * mp[:, M.MP_OPTIMAL_FIBER_LENGTH]


# --- the scalar curve kernels -----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(CURVE_SETS))
def test_scalar_curve_kernels_equal_the_reference_curves(name):
    curves = CURVE_SETS[name]
    p = curves.as_array()
    ln = np.linspace(0.45, 1.6, 1151)
    strain = np.linspace(-0.01, 2.0 * curves.tendon_strain_at_f0, 1001)
    v = np.linspace(-1.5, 1.5, 1201)
    pairs = [
        (np.array([tendon_force_norm_one(e, p) for e in strain]), M.tendon_force_length(strain, curves=curves)),
        (np.array([active_fl_one(x, p) for x in ln]), M.active_force_length(ln, curves=curves)),
        (np.array([passive_fl_one(x, p) for x in ln]), M.passive_force_length(ln, curves=curves)),
        (np.array([force_velocity_one(x, p) for x in v]), M.force_velocity(v, curves=curves)),
    ]
    for ours, ref in pairs:
        assert _close(ours, ref, 1.0) <= 1.0


# --- the musculotendon kernels ------------------------------------------------------------------------------

def _all_routes(mp, lmt, lm, act, p):
    """(name, tendon force N, fibre velocity m/s) of every compiled route that computes them."""
    n = lmt.size
    routes = []
    f, v = np.empty(n), np.empty(n)
    M.tendon_force_and_fiber_velocity(lmt, lm, act, mp, p, f, v)
    routes.append(("tendon_force_and_fiber_velocity", f, v))
    one = np.array([M.tendon_force_and_fiber_velocity_one(lmt[i], lm[i], act[i], *mp[i], p) for i in range(n)])
    routes.append(("tendon_force_and_fiber_velocity_one", one[:, 0], one[:, 1]))
    stiff = np.array([X.tendon_force_fiber_velocity_and_stiffness_one(lmt[i], lm[i], act[i], *mp[i], p)
                      for i in range(n)])
    routes.append(("tendon_force_fiber_velocity_and_stiffness_one", stiff[:, 0], stiff[:, 1]))
    fa, va, d1, d2 = (np.empty(n) for _ in range(4))
    X.tendon_force_fiber_velocity_and_stiffness(lmt, lm, act, mp, p, fa, va, d1, d2)
    routes.append(("tendon_force_fiber_velocity_and_stiffness", fa, va))
    y = np.concatenate([lm, act])
    out = np.zeros((2, n))
    M.tendon_forces_and_fiber_velocities_into(n, lmt[None, :], 0, 0, y, 0, n, np.asfortranarray(mp), p, out, 0, 1)
    routes.append(("tendon_forces_and_fiber_velocities_into", out[0].copy(), out[1].copy()))
    rec = M.musculotendon_outputs(lmt, lm, act, muscle_params=mp, curve_params=p)
    routes.append(("musculotendon_outputs", rec["tendon_force_N"], rec["fiber_velocity_m_s"]))
    return routes


@pytest.mark.parametrize("damped", [True, False])
@pytest.mark.parametrize("name", sorted(CURVE_SETS))
def test_every_compiled_route_reproduces_the_reference_force_and_balance(name, damped):
    """Damped: every route, the SIMD loop included. Undamped (beta = 0, where the dispatch takes the scalar
    kernel): the balance has a solution only for -v_max < v < inf, which is where it is checked."""
    curves = CURVE_SETS[name] if damped else dataclasses.replace(CURVE_SETS[name], damping_norm=0.0)
    p = curves.as_array()
    mp, lmt, lm, act = _muscles(1500, seed=3 if damped else 4, curves=curves)
    f_ref, cosa = _reference_tendon_force_N(mp, lmt, lm, curves)
    f0, lo = mp[:, M.MP_PEAK_FORCE], mp[:, M.MP_OPTIMAL_FIBER_LENGTH]
    assert not _at_stop(mp, lm, curves).any()  # the operating range lies above the stop
    routes = _all_routes(mp, lmt, lm, act, p)
    if damped:
        y = np.concatenate([lm, act])
        out = np.zeros((2, lm.size))
        M.tendon_forces_and_fiber_velocities_simd(lm.size, lmt[None, :], 0, 0, y, 0, lm.size, np.asfortranarray(mp),
                                                  p, out, 0, 1)
        routes.append(("tendon_forces_and_fiber_velocities_simd", out[0], out[1]))
    bound = FLOOR_F0 * max(1.0, float(np.max(f_ref / f0)))
    for route, f, v in routes:
        assert _close(f, f_ref, f0) <= 1.0, route
        vn = v / (curves.max_contraction_velocity_lopt_s * lo)
        ok = np.isfinite(vn) if damped else (np.isfinite(vn) & (vn > -1.0))
        assert ok.mean() > (0.99 if damped else 0.15), route
        res = _balance_residual_f0(mp[ok], lm[ok], act[ok], f[ok], v[ok], cosa[ok], curves)
        assert np.max(res) <= bound, (route, float(np.max(res)))


@pytest.mark.parametrize("name", sorted(CURVE_SETS))
def test_output_record_components_equal_the_reference_curves(name):
    curves = CURVE_SETS[name]
    p = curves.as_array()
    mp, lmt, lm, act = _muscles(1000, seed=5, curves=curves)
    rec = M.musculotendon_outputs(lmt, lm, act, muscle_params=mp, curve_params=p)
    f0, lo, h = mp[:, M.MP_PEAK_FORCE], mp[:, M.MP_OPTIMAL_FIBER_LENGTH], mp[:, M.MP_THICKNESS]
    vn = rec["fiber_velocity_m_s"] / (curves.max_contraction_velocity_lopt_s * lo)
    ln = lm / lo
    cosa = M.pennation_cosine(lm, thickness_m=h, curves=curves)
    expected = {
        "active_force_N": act * M.active_force_length(ln, curves=curves) * M.force_velocity(vn, curves=curves) * f0,
        "passive_force_N": M.passive_force_length(ln, curves=curves) * f0,
        "damping_force_N": curves.damping_norm * vn * f0,
        "fiber_force_N": rec["tendon_force_N"] / cosa,
        "pennation_rad": np.arccos(np.minimum(cosa, 1.0)),
    }
    for key, ref in expected.items():
        assert _close(rec[key], ref, f0 if key.endswith("_N") else 1.0) <= 1.0, key


@pytest.mark.parametrize("name", sorted(CURVE_SETS))
def test_equilibrium_fiber_lengths_satisfy_the_reference_balance(name):
    """Within the root tolerance: the bracket closes to 1e-13 m in the along-tendon length, and the tendon's
    stiffness (up to ~50 F0 per unit strain over a slack length of 2 cm, 2.5e3 F0/m) turns that into up to
    ~3e-10 F0, so this one is checked to 1e-9 F0, not 1e-12."""
    curves = CURVE_SETS[name]
    p = curves.as_array()
    mp, lmt, _, act = _muscles(600, seed=6, curves=curves)
    lm = M.equilibrium_fiber_lengths(lmt, act, muscle_params=mp, curve_params=p)
    f_ref, cosa = _reference_tendon_force_N(mp, lmt, lm, curves)
    free = ~_at_stop(mp, lm, curves) & (f_ref > 0.0)
    assert free.sum() > 300
    res = _balance_residual_f0(mp, lm, act, f_ref, np.zeros_like(lm), cosa, curves)
    assert np.max(res[free]) <= 1e-9
