"""The default hot-path musculotendon loop: tendon forces and fibre velocities of all muscles, branch-free.

:func:`tendon_forces_and_fiber_velocities_simd` evaluates the equations of
:mod:`cyclecli.model.musculotendon.curves` (NH98 eq. 1 with the Schutte damping) for ``n`` muscles in one loop
without data-dependent branches (every branch computed and the valid one selected) and with the polynomial
:func:`exp_poly` instead of a libm call, so that LLVM runs four muscles per AVX2 instruction.
:func:`tendon_forces_and_fiber_velocities_into` is what the right-hand side calls: this loop when the damping is
positive, the scalar kernel of :mod:`cyclecli.model.musculotendon.kernels` otherwise (the undamped limits).
Checked against the numpy reference and the scalar kernels (tests/test_model_musculotendon_reference.py).
"""

from __future__ import annotations

import math

from numba import njit

from cyclecli.model.musculotendon.kernels import FASTMATH, spline_packed, tendon_force_and_fiber_velocity_one
from cyclecli.model.musculotendon.parameters import (
    C_AFL_N,
    C_AFL_OFF,
    C_DAMPING,
    C_FL_INV_WIDTH,
    C_FV_A,
    C_FV_ECC_D,
    C_FV_ECC_MAX,
    C_INV_SIN_MAX,
    C_KIND,
    C_MIN_LEN,
    C_PE_FLOOR,
    C_PE_INV_DENOM,
    C_PE_RATE,
    C_PE_SHIFT,
    C_T_EPS_TOE,
    C_T_F_TOE,
    C_T_K_LIN,
    C_T_K_TOE,
    C_T_N,
    C_T_OFF,
    C_T_TOE_DENOM_INV,
    C_VMAX,
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
)

__all__ = [
    "INV_FACTORIAL",
    "EXP_POLY_RANGE",
    "exp_poly",
    "tendon_forces_and_fiber_velocities_simd",
    "tendon_forces_and_fiber_velocities_into",
]

INV_FACTORIAL = tuple(1.0 / math.factorial(j) for j in range(20))
"""1/j! for j < 20 (polynomial exp here, phi functions of the ETDRK4 integrator)."""
EXP_POLY_RANGE = 32.0
"""Arguments of :func:`exp_poly` are clamped to +-32 (e^-32 = 1.3e-14; e^32 is a passive force at 4.9 l_o)."""


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def exp_poly(x):
    """``exp(x)`` as straight-line arithmetic, so that loops calling it vectorise (no libm call).

    ``exp(x) = (exp(x / 64))^64``: Taylor polynomial of degree 13 on ``|x / 64| <= 0.5`` (truncation 7e-16
    relative), then six squarings (the rounding grows to at most 8e-14 relative, 1.3e-14 for ``|x| < 10``;
    tested against ``math.exp``). The argument is clamped to ``[-EXP_POLY_RANGE, EXP_POLY_RANGE]``, far outside
    the range any curve of the model reaches in a simulation (|x| < 10).
    """
    x = min(max(x, -EXP_POLY_RANGE), EXP_POLY_RANGE) * (1.0 / 64.0)
    p = INV_FACTORIAL[13]
    p = p * x + INV_FACTORIAL[12]
    p = p * x + INV_FACTORIAL[11]
    p = p * x + INV_FACTORIAL[10]
    p = p * x + INV_FACTORIAL[9]
    p = p * x + INV_FACTORIAL[8]
    p = p * x + INV_FACTORIAL[7]
    p = p * x + INV_FACTORIAL[6]
    p = p * x + INV_FACTORIAL[5]
    p = p * x + INV_FACTORIAL[4]
    p = p * x + INV_FACTORIAL[3]
    p = p * x + 0.5
    p = p * x + 1.0
    p = p * x + 1.0
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def tendon_forces_and_fiber_velocities_simd(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                             curve_params, out, force_row, velocity_row):
    """Tendon force (N) and fibre velocity (m/s) of ``n`` muscles in one loop that LLVM vectorises.

    The same equations as the scalar kernels of
    :mod:`cyclecli.model.musculotendon.kernels` (NH98 eq. 1 with the Schutte damping), written without branches
    (every branch is computed and the valid one selected) and with :func:`exp_poly`, so that the loop runs
    four muscles per AVX2 instruction. Checked against the scalar kernels and the numpy reference (force to
    1e-12 relative, force balance to 1e-12 F0: tests/test_model_musculotendon_reference.py).
    Arguments as :func:`tendon_forces_and_fiber_velocities_into`; the damping must be > 0.
    """
    p = curve_params
    beta = p[C_DAMPING]
    A = p[C_FV_A]
    d = p[C_FV_ECC_D]
    fe = p[C_FV_ECC_MAX]
    et = p[C_T_EPS_TOE]
    k_toe_et = p[C_T_K_TOE] / et
    f_toe = p[C_T_F_TOE]
    k_lin = p[C_T_K_LIN]
    toe_den = p[C_T_TOE_DENOM_INV]
    inv_w = p[C_FL_INV_WIDTH]
    pe_rate = p[C_PE_RATE]
    pe_den = p[C_PE_INV_DENOM]
    inv_sin = p[C_INV_SIN_MAX]
    min_len = p[C_MIN_LEN]
    vmax = p[C_VMAX]
    pe_shift = p[C_PE_SHIFT]
    pe_floor = p[C_PE_FLOOR]
    simm = p[C_KIND] > 0.5
    afl_off = int(p[C_AFL_OFF])
    afl_n = int(p[C_AFL_N])
    t_off = int(p[C_T_OFF])
    t_n = int(p[C_T_N])
    half_inv_beta = 0.5 / beta
    for i in range(n):
        f0 = muscle_params[i, MP_PEAK_FORCE]
        lo = muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = muscle_params[i, MP_TENDON_SLACK_LENGTH]
        h = muscle_params[i, MP_THICKNESS]
        lm = y[lm_offset + i]
        act = y[a_offset + i]
        # fibre projected on the tendon (constant thickness, pennation capped)
        lm_eff = max(lm, max(h * inv_sin, 1e-9))
        x = math.sqrt(lm_eff * lm_eff - h * h)
        cosa = x / lm_eff
        strain = (lmt_m[lmt_row, lmt_offset + i] - x - lts) / lts
        ln = lm / lo
        if simm:  # loop-invariant: LLVM unswitches the loop
            ft = spline_packed(p, t_off, t_n, max(strain, 0.0))[0]
            fl = max(spline_packed(p, afl_off, afl_n, ln)[0], 0.0)
        else:
            toe = f_toe * (exp_poly(k_toe_et * min(max(strain, 0.0), et)) - 1.0) * toe_den
            lin = f_toe + k_lin * (strain - et)
            ft = toe if strain <= et else lin
            xx = ln - 1.0
            fl = exp_poly(-xx * xx * inv_w)
        ft = 0.0 if strain <= 0.0 else ft
        c = act * fl  # a f_L
        g = ft / cosa - (exp_poly(pe_rate * (max(ln, pe_floor) - 1.0)) - pe_shift) * pe_den  # F_T/cos(alpha) - f_PE
        # the three branches of _invert_force_velocity, cancellation-free roots
        pc = A * (c + beta) + g
        qc = A * (g - c)
        sq = math.sqrt(max(pc * pc - 4.0 * beta * qc, 0.0))
        v_con = 2.0 * qc / (pc + sq) if pc > 0.0 else (pc - sq) * half_inv_beta
        pe = c * fe + beta * d - g
        qe = d * (g - c)
        sq = math.sqrt(max(pe * pe + 4.0 * beta * qe, 0.0))
        v_ecc = 2.0 * qe / (pe + sq) if pe > 0.0 else (sq - pe) * half_inv_beta
        v = 2.0 * g * half_inv_beta if g <= -beta else (v_con if g <= c else v_ecc)
        if v < 0.0 and lm <= min_len * lo:  # hard stop
            v = 0.0
        out[force_row, i] = ft * f0
        out[velocity_row, i] = v * vmax * lo


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def tendon_forces_and_fiber_velocities_into(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                            curve_params, out, force_row, velocity_row):
    """Tendon force (N) and fibre velocity (m/s) of ``n`` muscles: the musculotendon step of the right-hand side.

    The vectorised loop :func:`tendon_forces_and_fiber_velocities_simd` when the damping is positive, otherwise
    the scalar kernel (whose force-velocity inversion handles the undamped limits).

    Parameters
    ----------
    n : int
        Number of muscles.
    lmt_m : ndarray, 2-D
        Musculotendon lengths at ``lmt_m[lmt_row, lmt_offset + i]``.
    y : ndarray
        State vector: fibre length of muscle i at ``y[lm_offset + i]``, activation at ``y[a_offset + i]``.
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters` table, best in Fortran order (each column contiguous).
    curve_params : ndarray
        :meth:`HillCurves.as_array`.
    out : ndarray, 2-D
        ``out[force_row, i]`` = tendon force, ``out[velocity_row, i]`` = fibre velocity.
    """
    if curve_params[C_DAMPING] > 0.0:
        tendon_forces_and_fiber_velocities_simd(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                                curve_params, out, force_row, velocity_row)
        return
    for i in range(n):
        f, v = tendon_force_and_fiber_velocity_one(lmt_m[lmt_row, lmt_offset + i], y[lm_offset + i],
                                                   y[a_offset + i], muscle_params[i, MP_PEAK_FORCE],
                                                   muscle_params[i, MP_OPTIMAL_FIBER_LENGTH],
                                                   muscle_params[i, MP_TENDON_SLACK_LENGTH],
                                                   muscle_params[i, MP_THICKNESS], curve_params)
        out[force_row, i] = f
        out[velocity_row, i] = v
