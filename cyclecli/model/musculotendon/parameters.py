"""The two packed tables the compiled musculotendon kernels read, each layout defined once here.

* the per-muscle table (one row per muscle, columns ``MP_*``): :func:`pack_muscle_parameters`,
  :func:`muscle_table_from_set`;
* the curve-parameter vector (slots ``C_*``, then the packed SimmSpline tables): filled by
  :meth:`cyclecli.model.musculotendon.curves.HillCurves.as_array` from the model's muscle data
  (:func:`cyclecli.model.musculotendon.data.model_curve_parameters`).

The compiled code indexes both with these names only, never with literals.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MP_PEAK_FORCE", "MP_OPTIMAL_FIBER_LENGTH", "MP_TENDON_SLACK_LENGTH", "MP_THICKNESS", "N_MUSCLE_PARAMS",
    "C_VMAX", "C_FL_INV_WIDTH", "C_PE_RATE", "C_PE_INV_DENOM", "C_FV_A", "C_FV_ECC_MAX", "C_FV_ECC_D", "C_DAMPING",
    "C_T_EPS_TOE", "C_T_F_TOE", "C_T_K_TOE", "C_T_K_LIN", "C_T_TOE_DENOM_INV", "C_INV_SIN_MAX", "C_MIN_LEN", "C_KIND",
    "C_PE_SHIFT", "C_PE_FLOOR", "C_AFL_OFF", "C_AFL_N", "C_T_OFF", "C_T_N", "C_AFL_LUT", "C_T_LUT", "N_CURVE",
    "LUT_LO", "LUT_INV_WIDTH", "LUT_TOP", "LUT_OUTLIERS", "LUT_N_OUTLIERS", "LUT_BUCKETS", "LUT_MAX_BUCKETS",
    "pack_muscle_parameters", "muscle_table_from_set", "spline_interval_lookup_table",
]

# --- packed per-muscle table: one row per muscle -------------------------------------------------------------
MP_PEAK_FORCE = 0
"""Column of :func:`pack_muscle_parameters`: peak isometric force F0 (N)."""
MP_OPTIMAL_FIBER_LENGTH = 1
"""Column: optimal fibre length l_o (m)."""
MP_TENDON_SLACK_LENGTH = 2
"""Column: tendon slack length l_Ts (m)."""
MP_THICKNESS = 3
"""Column: fibre 'thickness' h = l_o sin(alpha_o) (m), constant with fibre length."""
N_MUSCLE_PARAMS = 4

# --- packed curve constants (HillCurves.as_array): index of each slot of the curve-parameter vector ---------
C_VMAX = 0  # max contraction velocity, l_o / s
C_FL_INV_WIDTH = 1  # 1 / gamma
C_PE_RATE = 2  # k_PE / eps_PE
C_PE_INV_DENOM = 3  # 1 / (exp(k_PE) - 1)
C_FV_A = 4  # Hill curvature A
C_FV_ECC_MAX = 5  # eccentric asymptote
C_FV_ECC_D = 6  # d = k_ecc A / (A + 1)
C_DAMPING = 7  # beta
C_T_EPS_TOE = 8  # toe strain
C_T_F_TOE = 9  # toe force
C_T_K_TOE = 10  # toe shape factor k_toe
C_T_K_LIN = 11  # linear stiffness (F0 per unit strain)
C_T_TOE_DENOM_INV = 12  # 1 / (exp(k_toe) - 1)
C_INV_SIN_MAX = 13  # 1 / sin(max pennation)
C_MIN_LEN = 14  # shortest fibre length / l_o (hard stop)
C_KIND = 15  # 0: Thelen (2003) closed forms, 1: SIMM splines (Schutte 1993)
C_PE_SHIFT = 16  # f_PE = scale (exp(rate (max(l, floor) - 1)) - shift); scale at C_PE_INV_DENOM
C_PE_FLOOR = 17
C_AFL_OFF = 18  # offset of the packed active force-length spline (rows x, y, b, c, d of n knots)
C_AFL_N = 19
C_T_OFF = 20  # offset of the packed tendon force-strain spline
C_T_N = 21
C_AFL_LUT = 22  # offset of the interval lookup of the active force-length spline (LUT_* layout; 0: none, the
#               SIMD entry point then uses the scalar kernel)
C_T_LUT = 23  # offset of the interval lookup of the tendon spline
N_CURVE = 24
"""Number of fixed slots of :meth:`HillCurves.as_array`; the spline tables, then their lookups, follow them."""

# --- interval lookup of a packed SimmSpline (spline_interval_lookup_table): offsets inside its block ---------
LUT_LO = 0  # left edge of bucket 0 (the first knot the buckets cover)
LUT_INV_WIDTH = 1  # 1 / bucket width
LUT_TOP = 2  # index of the last bucket (float); bucket indices are clamped to [0, top]
LUT_N_OUTLIERS = 4
"""Interior knots outside the buckets, compared one by one (unused slots NaN: ``t >= NaN`` is false)."""
LUT_OUTLIERS = 3  # LUT_N_OUTLIERS slots
LUT_BUCKETS = LUT_OUTLIERS + LUT_N_OUTLIERS
"""Offset of the bucket pairs: bucket b at ``LUT_BUCKETS + 2 b`` (interior knots before it, as a float) and
``LUT_BUCKETS + 2 b + 1`` (the one knot inside it, or NaN)."""
LUT_MAX_BUCKETS = 512
"""Largest bucket table :func:`spline_interval_lookup_table` builds (1024 floats, 8 KiB)."""


def pack_muscle_parameters(*, peak_isometric_force_N, optimal_fiber_length_m, tendon_slack_length_m,
                           pennation_at_optimal_rad) -> np.ndarray:
    """Per-muscle table read by the numba kernels.

    Parameters
    ----------
    peak_isometric_force_N, optimal_fiber_length_m, tendon_slack_length_m, pennation_at_optimal_rad : array_like
        Musculotendon parameters of n muscles, shape (n,) each (lengths already scaled to the rider).

    Returns
    -------
    ndarray, shape (n, 4)
        Columns ``MP_PEAK_FORCE`` (N), ``MP_OPTIMAL_FIBER_LENGTH`` (m), ``MP_TENDON_SLACK_LENGTH`` (m),
        ``MP_THICKNESS`` = l_o sin(alpha_o) (m).

    Raises
    ------
    ValueError
        On non-positive forces or lengths, pennation outside [0, pi/2) or mismatched shapes.
    """
    f0 = np.atleast_1d(np.asarray(peak_isometric_force_N, dtype=float))
    lo = np.atleast_1d(np.asarray(optimal_fiber_length_m, dtype=float))
    lts = np.atleast_1d(np.asarray(tendon_slack_length_m, dtype=float))
    pen = np.atleast_1d(np.asarray(pennation_at_optimal_rad, dtype=float))
    if not (f0.shape == lo.shape == lts.shape == pen.shape) or f0.ndim != 1:
        raise ValueError("muscle parameter arrays must share one shape (n,)")
    if not (np.all(f0 > 0) and np.all(lo > 0) and np.all(lts > 0)):
        raise ValueError("peak force, optimal fibre length and tendon slack length must be > 0")
    if not np.all((pen >= 0) & (pen < np.pi / 2)):
        raise ValueError("pennation at optimal length must be in [0, pi/2) rad")
    out = np.empty((f0.size, N_MUSCLE_PARAMS))
    out[:, MP_PEAK_FORCE] = f0
    out[:, MP_OPTIMAL_FIBER_LENGTH] = lo
    out[:, MP_TENDON_SLACK_LENGTH] = lts
    out[:, MP_THICKNESS] = lo * np.sin(pen)
    return out


def muscle_table_from_set(muscle_set, /, *, legs: int = 2) -> np.ndarray:
    """Packed table of a one-leg muscle set repeated for ``legs`` legs (right leg rows first).

    Parameters
    ----------
    muscle_set : MuscleSet
        Any object with arrays ``peak_isometric_force_N``, ``optimal_fiber_length_m``, ``tendon_slack_length_m``
        and ``pennation_at_optimal_rad`` of shape (m,), e.g. ``cyclecli.model.musculotendon.data.MuscleSet``.
    legs : int
        Number of legs; 2 gives the (30, 4) table of the state layout (right 0..14, left 15..29).

    Returns
    -------
    ndarray, shape (legs * m, 4)
        :func:`pack_muscle_parameters` of the repeated set.
    """
    one = pack_muscle_parameters(peak_isometric_force_N=muscle_set.peak_isometric_force_N,
                                 optimal_fiber_length_m=muscle_set.optimal_fiber_length_m,
                                 tendon_slack_length_m=muscle_set.tendon_slack_length_m,
                                 pennation_at_optimal_rad=muscle_set.pennation_at_optimal_rad)
    return np.tile(one, (int(legs), 1))


def _bucket_index(t, lo, inv_width, top):
    """Bucket of ``t``: the arithmetic of the compiled lookup (``simd.spline_interval``), in numpy float64."""
    u = (np.asarray(t, dtype=float) - lo) * inv_width
    u = np.where(u > 0.0, u, 0.0)
    u = np.where(u < top, u, top)
    return u.astype(np.int64)


def spline_interval_lookup_table(x, /) -> np.ndarray | None:
    """O(1) interval lookup of a packed SimmSpline with knots ``x``: the block the SIMD muscle loop reads.

    The evaluator :func:`cyclecli.model.musculotendon.kernels.spline_packed` takes interval
    ``j(t) = #{k in 1..n-2 : x_k <= t}`` (a select over every interior knot). Here a run of interior knots is
    covered by uniform buckets of width at most their smallest spacing, so that each bucket holds at most one
    of them; bucket b stores how many run knots lie below it and that one knot (or NaN). Interior knots outside
    the run (at most :data:`LUT_N_OUTLIERS`, e.g. the SIMM tendon's 9.2, 9.201, 9.202 far from its dense knots
    near 0) are compared one by one. Then, with ``b(t) = int(clamp((t - lo) / width, 0, top))``,

    ``j(t) = below[b(t)] + (t >= knot[b(t)]) + sum_m (t >= outlier_m)``

    exactly, for every t (NaN and infinities included): ``b`` is monotone in t, so a run knot in a lower bucket
    is below t and one in a higher bucket above it. This needs the bucket of each knot found here to be the one
    the compiled loop finds: both use the same float64 operations (tested on both sides of every knot and
    bucket edge, tests/test_model_spline_lookup.py). Of the runs that qualify, the one with the fewest buckets.

    Parameters
    ----------
    x : array_like, shape (n,)
        Strictly increasing knots, n >= 3 (the x row of the packed spline).

    Returns
    -------
    ndarray or None
        The block, layout ``LUT_*``: ``LUT_BUCKETS + 2 (top + 1)`` floats; None if no run of the interior knots
        leaves at most :data:`LUT_N_OUTLIERS` outside and fits in :data:`LUT_MAX_BUCKETS` buckets (spacings
        varying by more than ~500x throughout): the SIMD entry point then hands the muscles to the scalar kernel
        (equal to 1e-12, slower).

    Raises
    ------
    ValueError
        If the knots are not strictly increasing or fewer than 3.
    """
    x = np.asarray(x, dtype=float)
    interior = x[1:-1]
    m = interior.size
    if m < 1 or not np.all(np.diff(x) > 0.0):
        raise ValueError("spline knots must be strictly increasing, at least 3")
    best = None
    for a in range(m):
        for c in range(a, m):
            if m - (c - a + 1) > LUT_N_OUTLIERS:
                continue
            run = interior[a:c + 1]
            lo = float(run[0])
            inv_width = 1.0 / float(np.min(np.diff(run))) if run.size > 1 else 1.0
            for _ in range(8):  # shrink the width until rounding puts no two knots in one bucket
                top = float(int((run[-1] - lo) * inv_width))
                if top + 1 > LUT_MAX_BUCKETS:
                    break
                b = _bucket_index(run, lo, inv_width, top)
                if np.all(np.diff(b) > 0):
                    if best is None or top < best[2]:
                        best = (a, c, top, lo, inv_width, b)
                    break
                inv_width *= 1.0 + 2.0 ** -20
    if best is None:
        return None
    a, c, top, lo, inv_width, b = best
    nb = int(top) + 1
    out = np.empty(LUT_BUCKETS + 2 * nb)
    out[LUT_LO] = lo
    out[LUT_INV_WIDTH] = inv_width
    out[LUT_TOP] = top
    outliers = np.concatenate([interior[:a], interior[c + 1:]])
    out[LUT_OUTLIERS:LUT_OUTLIERS + LUT_N_OUTLIERS] = np.nan
    out[LUT_OUTLIERS:LUT_OUTLIERS + outliers.size] = outliers
    pairs = out[LUT_BUCKETS:].reshape(nb, 2)
    pairs[:, 0] = np.searchsorted(b, np.arange(nb), side="left")  # run knots in lower buckets
    pairs[:, 1] = np.nan
    pairs[b, 1] = interior[a:c + 1]
    return out
