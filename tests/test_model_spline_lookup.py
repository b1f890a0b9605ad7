"""The O(1) spline interval lookup of the SIMD muscle loop equals the select loop of ``spline_packed``, bit for bit.

``spline_interval`` must find ``j(t) = #{k in 1..n-2 : x_k <= t}`` (what the select loop of
``kernels.spline_packed`` finds) for every t, and ``spline_value_lookup`` must return ``spline_packed``'s value
bit for bit: on every knot, on both sides of every knot (nextafter), on every bucket edge, at random points,
outside the knots, at +-inf and NaN; for the two shipped SIMM splines and for random knot sets.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from cyclecli.model.musculotendon.curves import HillCurves
from cyclecli.model.musculotendon.kernels import spline_packed, tendon_force_and_fiber_velocity_one
from cyclecli.model.musculotendon.parameters import (
    C_AFL_LUT,
    C_AFL_N,
    C_AFL_OFF,
    C_T_LUT,
    C_T_N,
    C_T_OFF,
    LUT_BUCKETS,
    LUT_INV_WIDTH,
    LUT_LO,
    LUT_MAX_BUCKETS,
    LUT_N_OUTLIERS,
    LUT_OUTLIERS,
    LUT_TOP,
    spline_interval_lookup_table,
)
from cyclecli.model.musculotendon.simd import (
    lookup_header,
    spline_interval,
    spline_value_lookup,
    tendon_forces_and_fiber_velocities_simd,
)
from cyclecli.model.splines import simm_spline_table


@njit(cache=False)
def _both(p, off, n, lut, t):
    """(lookup interval, lookup value, select-loop value) at every t."""
    hdr = lookup_header(p, lut)
    j = np.empty(t.size, dtype=np.int64)
    v_lut = np.empty(t.size)
    v_sel = np.empty(t.size)
    for i in range(t.size):
        j[i] = spline_interval(p, lut, hdr, t[i])
        v_lut[i] = spline_value_lookup(p, off, n, lut, hdr, t[i])
        v_sel[i] = spline_packed(p, off, n, t[i])[0]
    return j, v_lut, v_sel


def _probe_points(x, lut, rng):
    """Knots, their float neighbours, bucket edges and their neighbours, random points, far outside, inf, NaN."""
    lo, inv_w, top = lut[LUT_LO], lut[LUT_INV_WIDTH], lut[LUT_TOP]
    edges = lo + np.arange(int(top) + 2) / inv_w
    special = np.array([-np.inf, np.inf, np.nan, -1e300, 1e300, 0.0, -0.0, x[0] - 1.0, x[-1] + 1.0])
    span = x[-1] - x[0]
    pts = [x, edges, special, rng.uniform(x[0] - 0.1 * span, x[-1] + 0.1 * span, 4000)]
    for base in (x, edges):
        pts += [np.nextafter(base, -np.inf), np.nextafter(base, np.inf),
                np.nextafter(np.nextafter(base, -np.inf), -np.inf), np.nextafter(np.nextafter(base, np.inf), np.inf)]
    return np.concatenate(pts)


def _select_interval(x, t):
    """The select loop of spline_packed in numpy: interior knots <= t (NaN: 0)."""
    return np.sum(x[None, 1:-1] <= t[:, None], axis=1)


def _check(p, off, n, lut, rng):
    x = p[off:off + n]
    t = _probe_points(x, p[lut:], rng)
    j, v_lut, v_sel = _both(p, off, n, lut, t)
    np.testing.assert_array_equal(j, _select_interval(x, t))
    nan = np.isnan(v_sel)
    np.testing.assert_array_equal(np.isnan(v_lut), nan)
    assert np.array_equal(v_lut[~nan].view(np.int64), v_sel[~nan].view(np.int64))  # bit for bit, sign of 0 too


@pytest.mark.parametrize("which", ["tendon", "active_fl"])
def test_shipped_simm_splines(which):
    p = HillCurves.simm_schutte1993().as_array()
    slots = {"tendon": (C_T_OFF, C_T_N, C_T_LUT), "active_fl": (C_AFL_OFF, C_AFL_N, C_AFL_LUT)}[which]
    off, n, lut = (int(p[s]) for s in slots)
    assert lut > 0
    nb = int(p[lut + LUT_TOP]) + 1
    assert nb <= LUT_MAX_BUCKETS and p.size >= lut + LUT_BUCKETS + 2 * nb
    _check(p, off, n, lut, np.random.default_rng(1))


def test_tendon_far_knots_are_outliers():
    """The SIMM tendon's 9.2, 9.201, 9.202 (a 9.19 gap after 0.0123) are compared one by one, the buckets stay few."""
    p = HillCurves.simm_schutte1993().as_array()
    lut = int(p[C_T_LUT])
    outliers = p[lut + LUT_OUTLIERS:lut + LUT_OUTLIERS + LUT_N_OUTLIERS]
    assert {9.2, 9.201, 9.202} <= set(outliers[np.isfinite(outliers)].tolist())
    assert int(p[lut + LUT_TOP]) + 1 < 64


def _pack(x, rng):
    table = simm_spline_table(x, rng.normal(size=x.size))
    lut = spline_interval_lookup_table(table[0])
    assert lut is not None
    p = np.concatenate([np.zeros(3), table.ravel(), lut])
    return p, 3, x.size, 3 + table.size


@pytest.mark.parametrize("seed", range(12))
def test_random_knot_sets(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 30))
    gaps = rng.uniform(0.2, 1.0, n - 1) * 10.0 ** rng.uniform(-3, 1)
    if seed % 3 == 0:  # a far tail of a few knots, as the SIMM tendon's
        gaps[-min(3, n - 2):] *= 1e4
    if seed % 3 == 1:  # one close pair
        gaps[int(rng.integers(0, n - 1))] *= 0.05
    x = np.cumsum(np.concatenate([[rng.uniform(-5, 5)], gaps]))
    _check(*_pack(x, rng), rng)


def test_tiny_spline_and_scaled_tendon():
    """Three knots (one interior knot) and the tendon curve stretched to another strain at F0."""
    rng = np.random.default_rng(7)
    _check(*_pack(np.array([-1.0, 0.3, 2.0]), rng), rng)
    p = HillCurves.simm_schutte1993(tendon_strain_at_f0=0.045).as_array()
    _check(p, int(p[C_T_OFF]), int(p[C_T_N]), int(p[C_T_LUT]), rng)


def test_irregular_knots_fall_back_to_the_scalar_kernel():
    """Spacings that no run of LUT_MAX_BUCKETS buckets covers with at most LUT_N_OUTLIERS knots outside: no
    lookup table, and the SIMD entry point then gives the scalar kernel's results exactly."""
    x = np.cumsum(np.tile([1e-4, 1.0], 8))
    assert spline_interval_lookup_table(x) is None
    base = HillCurves.simm_schutte1993()
    afl_x, afl_y = base.active_fl_knots
    odd_x = np.concatenate([afl_x[:4], afl_x[4] + np.cumsum(np.tile([1e-5, 0.05], 4)), afl_x[5:]])
    odd_y = np.interp(odd_x, afl_x, afl_y)
    curves = HillCurves.simm_schutte1993(active_fl_knots=(tuple(odd_x), tuple(odd_y)))
    p = curves.as_array()
    assert p[C_AFL_LUT] == 0.0 and p[C_T_LUT] > 0.0
    rng = np.random.default_rng(3)
    n = 30
    mp = np.asfortranarray(np.column_stack([rng.uniform(500, 3000, n), rng.uniform(0.05, 0.2, n),
                                            rng.uniform(0.05, 0.3, n), rng.uniform(0.0, 0.02, n)]))
    lm = mp[:, 1] * rng.uniform(0.6, 1.5, n)
    lmt = lm + mp[:, 2] * rng.uniform(1.0, 1.04, n)
    y = np.concatenate([lm, rng.uniform(0.01, 1.0, n)])
    out = np.zeros((2, n))
    tendon_forces_and_fiber_velocities_simd(n, lmt[None, :], 0, 0, y, 0, n, mp, p, out, 0, 1)
    for i in range(n):
        f, v = tendon_force_and_fiber_velocity_one(lmt[i], lm[i], y[n + i], *mp[i], p)
        assert out[0, i] == f and out[1, i] == v
