r"""Initial fibre lengths: the fibre length at which tendon and fibre forces balance.

:func:`equilibrium_fiber_lengths` solves the force balance of :mod:`cyclecli.model.musculotendon.curves` for
the fibre length with a safeguarded regula falsi over the compiled curves of
:mod:`cyclecli.model.musculotendon.kernels` (the initial state of every simulation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cyclecli.model.musculotendon.kernels import (
    FASTMATH,
    active_fl_one,
    force_velocity_one,
    passive_fl_one,
    tendon_force_norm_one,
)
from cyclecli.model.musculotendon.parameters import (
    C_DAMPING,
    C_INV_SIN_MAX,
    C_MIN_LEN,
    C_VMAX,
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
    N_MUSCLE_PARAMS,
)

__all__ = ["equilibrium_fiber_lengths"]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _equilibrium_residual(x, lmt, vmt, a, f0, lo, lts, h, p):
    """Normalised force mismatch F_T/F0 - cos(alpha) F_M/F0 at along-tendon fibre length ``x`` (m), for
    musculotendon length ``lmt`` (m) and velocity ``vmt`` (m/s, positive in lengthening), activation ``a``,
    ``f0`` (N), ``lo``, ``lts``, ``h`` (m) and the packed curves ``p``.
    """
    lm = math.sqrt(x * x + h * h)
    cosa = x / lm
    ft = tendon_force_norm_one((lmt - x - lts) / lts, p)
    ln = lm / lo
    # rigid-tendon velocity split: d(l_M cos alpha)/dt = v_M / cos(alpha) = v_MT
    vn = vmt * cosa / (p[C_VMAX] * lo)
    fm = a * active_fl_one(ln, p) * force_velocity_one(vn, p) + passive_fl_one(ln, p) + p[C_DAMPING] * vn
    return ft - cosa * fm


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _equilibrium_kernel(lmt, vmt, act, mp, cp, tol_m, max_iter, out):
    n = lmt.shape[0]
    for i in range(n):
        lo = mp[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = mp[i, MP_TENDON_SLACK_LENGTH]
        h = mp[i, MP_THICKNESS]
        f0 = mp[i, MP_PEAK_FORCE]
        lm_min = max(h * cp[C_INV_SIN_MAX], cp[C_MIN_LEN] * lo)
        x_lo = math.sqrt(lm_min * lm_min - h * h)
        x_hi = lmt[i] - lts  # tendon exactly slack
        if x_hi <= x_lo:  # slack even with the fibre on its stop
            out[i] = lm_min
            continue
        r_hi = _equilibrium_residual(x_hi, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
        if r_hi >= 0.0:  # the fibre carries no tension at tendon slack: tendon stays slack
            out[i] = math.sqrt(x_hi * x_hi + h * h)
            continue
        r_lo = _equilibrium_residual(x_lo, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
        if r_lo <= 0.0:  # cannot balance even at the shortest fibre: it rests on its stop
            out[i] = lm_min
            continue
        # Illinois regula falsi on [x_lo, x_hi] with r_lo > 0 > r_hi, falling back to bisection
        a_, b_ = x_lo, x_hi
        fa, fb = r_lo, r_hi
        side = 0
        c_ = 0.5 * (a_ + b_)
        fc = 1.0
        for _ in range(max_iter):
            c_ = (a_ * fb - b_ * fa) / (fb - fa)
            if not (a_ < c_ < b_):
                c_ = 0.5 * (a_ + b_)
            fc = _equilibrium_residual(c_, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
            if fc > 0.0:
                a_, fa = c_, fc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b_, fb = c_, fc
                if side == 1:
                    fa *= 0.5
                side = 1
            if b_ - a_ < tol_m or fc == 0.0:
                break
        x = 0.5 * (a_ + b_) if fc != 0.0 else c_
        out[i] = math.sqrt(x * x + h * h)


def equilibrium_fiber_lengths(lmt_m, activation, /, *, muscle_params, curve_params, vmt_m_s=None,
                              tol_m=1e-13, max_iter=200):
    r"""Fibre lengths at which tendon and fibre forces balance (initial states).

    Parameters
    ----------
    lmt_m : array_like, shape (n,)
        Musculotendon lengths, m.
    activation : array_like, shape (n,)
        Activations.
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.
    vmt_m_s : array_like, shape (n,), optional
        Musculotendon lengthening velocities (m/s). None: isometric equilibrium (fibre velocity zero).
    tol_m : float
        Bracket width at which the root search stops, m.
    max_iter : int
        Iteration cap of the safeguarded regula falsi.

    Returns
    -------
    ndarray, shape (n,)
        Fibre lengths l_M (m).

    Notes
    -----
    Solves :math:`f_T(\varepsilon_T(l_M)) = \cos\alpha\,(a f_L f_V(\tilde v) + f_{PE} + \beta\tilde v)` for
    :math:`l_M`, with :math:`\tilde v = v_{MT}\cos\alpha / v_{max}`: the whole MT velocity is taken up by the
    fibre, so the tendon length and force are momentarily stationary (:math:`dF_T/dt = 0`); with
    :math:`v_{MT} = 0` the fibre velocity is exactly zero. The root is bracketed between the shortest fibre
    (pennation at ``max_pennation_rad``) and the fibre length at which the tendon is exactly slack; a slack
    musculotendon returns the latter. On the descending limb several equilibria can exist; the one found lies
    in that bracket.
    """
    lmt = np.ascontiguousarray(lmt_m, dtype=float).ravel()
    act = np.ascontiguousarray(activation, dtype=float).ravel()
    vmt = np.zeros_like(lmt) if vmt_m_s is None else np.ascontiguousarray(vmt_m_s, dtype=float).ravel()
    mp = np.ascontiguousarray(muscle_params, dtype=float)
    if not (lmt.shape == act.shape == vmt.shape) or mp.shape != (lmt.size, N_MUSCLE_PARAMS):
        raise ValueError("lmt_m, activation, vmt_m_s must have shape (n,) and muscle_params (n, 4)")
    out = np.empty_like(lmt)
    _equilibrium_kernel(lmt, vmt, act, mp, np.ascontiguousarray(curve_params, dtype=float), float(tol_m),
                        int(max_iter), out)
    return out
