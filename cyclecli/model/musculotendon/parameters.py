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
    "C_PE_SHIFT", "C_PE_FLOOR", "C_AFL_OFF", "C_AFL_N", "C_T_OFF", "C_T_N", "N_CURVE",
    "pack_muscle_parameters", "muscle_table_from_set",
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
N_CURVE = 22
"""Number of fixed slots of :meth:`HillCurves.as_array`; the spline tables follow them."""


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
