"""The default hot-path musculotendon loop: tendon forces and fibre velocities of all muscles, branch-free.

:func:`tendon_forces_and_fiber_velocities_simd` evaluates the equations of
:mod:`cyclecli.model.musculotendon.curves` (NH98 eq. 1 with the Schutte damping) for ``n`` muscles in one loop
without data-dependent branches (every branch computed and the valid one selected) and with the polynomial
:func:`exp_poly` instead of a libm call, so that LLVM runs four muscles per AVX2 instruction. The SIMM splines
find their interval in O(1) (:func:`spline_interval`, the bucket tables of
:func:`cyclecli.model.musculotendon.parameters.spline_interval_lookup_table`: the interval of
:func:`~cyclecli.model.musculotendon.kernels.spline_packed`'s select loop, the same value bit for bit, tested in
tests/test_model_spline_lookup.py), and the results pass through two stack buffers, so that their loop vectorises
too (issue 13; docs/muscle-model.md).
:func:`tendon_forces_and_fiber_velocities_into` is what the right-hand side calls: this loop when the damping is
positive, the scalar kernel of :mod:`cyclecli.model.musculotendon.kernels` otherwise (the undamped limits).
Checked against the numpy reference and the scalar kernels (tests/test_model_musculotendon_reference.py).
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from cyclecli.model.musculotendon.kernels import FASTMATH, tendon_force_and_fiber_velocity_one
from cyclecli.model.musculotendon.parameters import (
    C_AFL_LUT,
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
    C_T_LUT,
    C_T_N,
    C_T_OFF,
    C_T_TOE_DENOM_INV,
    C_VMAX,
    LUT_BUCKETS,
    LUT_INV_WIDTH,
    LUT_LO,
    LUT_OUTLIERS,
    LUT_TOP,
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
)

__all__ = [
    "INV_FACTORIAL",
    "EXP_POLY_RANGE",
    "exp_poly",
    "lookup_header",
    "spline_interval",
    "spline_value_lookup",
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


CHUNK = 64
"""Muscles per pass of :func:`tendon_forces_and_fiber_velocities_simd` (the size of its two stack buffers)."""


@intrinsic
def _stack_doubles(_typingctx, size):
    """Pointer to ``size`` (a literal int) float64 on the stack frame of the calling function (entry block)."""
    if not isinstance(size, types.IntegerLiteral):
        return None

    def codegen(_context, builder, _signature, _args):
        return cgutils.alloca_once(builder, ir.DoubleType(), size=size.literal_value)

    return types.CPointer(types.float64)(size), codegen


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def lookup_header(p, lut):
    """The loop-invariant part of an interval lookup block at ``p[lut:]``: (lo, 1/width, top, 4 outliers)."""
    return (p[lut + LUT_LO], p[lut + LUT_INV_WIDTH], p[lut + LUT_TOP], p[lut + LUT_OUTLIERS],
            p[lut + LUT_OUTLIERS + 1], p[lut + LUT_OUTLIERS + 2], p[lut + LUT_OUTLIERS + 3])


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def spline_interval(p, lut, header, t):
    """Interval ``j`` of ``t`` in O(1): the index :func:`~cyclecli.model.musculotendon.kernels.spline_packed`'s
    select loop finds (``#{k in 1..n-2 : x_k <= t}``), from the bucket table at ``p[lut:]``
    (:func:`cyclecli.model.musculotendon.parameters.spline_interval_lookup_table`; ``header`` =
    :func:`lookup_header`). Straight-line code: clamp, two table reads, five compares.
    """
    lo, inv_width, top, o0, o1, o2, o3 = header
    u = (t - lo) * inv_width  # the arithmetic the table was built with: keep it as is
    u = u if u > 0.0 else 0.0  # NaN and -inf -> bucket 0
    u = u if u < top else top
    k = lut + LUT_BUCKETS + 2 * int(u)
    j = int(p[k]) + (1 if t >= p[k + 1] else 0)  # NaN slots compare false
    j += (1 if t >= o0 else 0) + (1 if t >= o1 else 0) + (1 if t >= o2 else 0) + (1 if t >= o3 else 0)
    return j


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def spline_value_lookup(p, off, n, lut, header, t):
    """Value of the SimmSpline packed at ``p[off:]`` at ``t``: the value of
    :func:`~cyclecli.model.musculotendon.kernels.spline_packed`, bit for bit, with
    the interval from :func:`spline_interval` (the same arithmetic and order after the interval is known).
    """
    j = spline_interval(p, lut, header, t)
    x0 = p[off]
    xn = p[off + n - 1]
    h = t - p[off + j]
    b = p[off + 2 * n + j]
    c = p[off + 3 * n + j]
    d = p[off + 4 * n + j]
    val = p[off + n + j] + h * (b + h * (c + h * d))
    b0 = p[off + 2 * n]
    bn = p[off + 3 * n - 1]
    val = p[off + n] + (t - x0) * b0 if t < x0 else val
    val = p[off + 2 * n - 1] + (t - xn) * bn if t > xn else val
    return val


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _loop_constants(p):
    """The loop-invariant constants of :func:`_muscle_branch_free`, read once per call from the curve vector."""
    beta = p[C_DAMPING]
    et = p[C_T_EPS_TOE]
    return (beta, p[C_FV_A], p[C_FV_ECC_D], p[C_FV_ECC_MAX], et, p[C_T_K_TOE] / et, p[C_T_F_TOE], p[C_T_K_LIN],
            p[C_T_TOE_DENOM_INV], p[C_FL_INV_WIDTH], p[C_PE_RATE], p[C_PE_INV_DENOM], p[C_INV_SIN_MAX],
            p[C_MIN_LEN], p[C_VMAX], p[C_PE_SHIFT], p[C_PE_FLOOR], 0.5 / beta)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _muscle_branch_free(lmt, lm, act, f0, lo, lts, h, k, simm, p, splines):
    """One muscle without branches: (tendon force N, fibre velocity m/s); ``k`` = :func:`_loop_constants`,
    ``splines`` = (offset, number of knots, lookup offset, :func:`lookup_header`) of the tendon spline, then the
    same of the active force-length spline.
    """
    (beta, A, d, fe, et, k_toe_et, f_toe, k_lin, toe_den, inv_w, pe_rate, pe_den, inv_sin, min_len, vmax,
     pe_shift, pe_floor, half_inv_beta) = k
    # fibre projected on the tendon (constant thickness, pennation capped)
    lm_eff = max(lm, max(h * inv_sin, 1e-9))
    x = math.sqrt(lm_eff * lm_eff - h * h)
    cosa = x / lm_eff
    strain = (lmt - x - lts) / lts
    ln = lm / lo
    if simm:  # loop-invariant: LLVM unswitches the loop
        t_off, t_n, t_lut, t_hdr, afl_off, afl_n, afl_lut, afl_hdr = splines
        ft = spline_value_lookup(p, t_off, t_n, t_lut, t_hdr, max(strain, 0.0))
        fl = max(spline_value_lookup(p, afl_off, afl_n, afl_lut, afl_hdr, ln), 0.0)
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
    return ft * f0, v * vmax * lo


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def tendon_forces_and_fiber_velocities_simd(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                             curve_params, out, force_row, velocity_row):
    """Tendon force (N) and fibre velocity (m/s) of ``n`` muscles in one loop that LLVM vectorises.

    The same equations as the scalar kernels of
    :mod:`cyclecli.model.musculotendon.kernels` (NH98 eq. 1 with the Schutte damping), written without branches
    (every branch is computed and the valid one selected) and with :func:`exp_poly`, so that the loop runs
    four muscles per AVX2 instruction, with the SIMM splines too (their intervals found in O(1) by
    :func:`spline_interval`). Checked against the scalar kernels and the numpy reference (force to
    1e-12 relative, force balance to 1e-12 F0: tests/test_model_musculotendon_reference.py).
    Arguments as :func:`tendon_forces_and_fiber_velocities_into`; the damping must be > 0. SIMM knots without
    lookup tables (:func:`~cyclecli.model.musculotendon.parameters.spline_interval_lookup_table` returned None)
    take the scalar kernel instead (equal to 1e-12, slower).
    """
    p = curve_params
    simm = p[C_KIND] > 0.5
    t_lut = int(p[C_T_LUT])
    afl_lut = int(p[C_AFL_LUT])
    if simm and (t_lut <= 0 or afl_lut <= 0):  # knots too irregular for a lookup table (never the shipped ones)
        _scalar_route(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params, curve_params, out,
                      force_row, velocity_row)
        return
    k = _loop_constants(p)
    splines = (int(p[C_T_OFF]), int(p[C_T_N]), t_lut, lookup_header(p, t_lut),
               int(p[C_AFL_OFF]), int(p[C_AFL_N]), afl_lut, lookup_header(p, afl_lut))
    # results go to two stack buffers first, copied to ``out`` after each pass: a store to ``out`` could alias
    # ``curve_params``, which LLVM cannot rule out at run time for the spline reads (gathers), so it would not
    # vectorise the pass; a buffer on the stack aliases no argument
    f_buf = _stack_doubles(CHUNK)
    v_buf = _stack_doubles(CHUNK)
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        for j in range(m):
            i = start + j
            f_buf[j], v_buf[j] = _muscle_branch_free(
                lmt_m[lmt_row, lmt_offset + i], y[lm_offset + i], y[a_offset + i], muscle_params[i, MP_PEAK_FORCE],
                muscle_params[i, MP_OPTIMAL_FIBER_LENGTH], muscle_params[i, MP_TENDON_SLACK_LENGTH],
                muscle_params[i, MP_THICKNESS], k, simm, p, splines)
        for j in range(m):
            out[force_row, start + j] = f_buf[j]
            out[velocity_row, start + j] = v_buf[j]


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
    _scalar_route(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params, curve_params, out, force_row,
                  velocity_row)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def _scalar_route(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params, curve_params, out, force_row,
                  velocity_row):
    """The scalar kernel per muscle (undamped limits; SIMM knots without interval lookups)."""
    for i in range(n):
        f, v = tendon_force_and_fiber_velocity_one(lmt_m[lmt_row, lmt_offset + i], y[lm_offset + i],
                                                   y[a_offset + i], muscle_params[i, MP_PEAK_FORCE],
                                                   muscle_params[i, MP_OPTIMAL_FIBER_LENGTH],
                                                   muscle_params[i, MP_TENDON_SLACK_LENGTH],
                                                   muscle_params[i, MP_THICKNESS], curve_params)
        out[force_row, i] = f
        out[velocity_row, i] = v
