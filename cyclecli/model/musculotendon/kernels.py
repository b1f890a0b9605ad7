r"""Compiled (numba) musculotendon kernels: the scalar route of the equations of
:mod:`cyclecli.model.musculotendon.curves`.

One compiled evaluation of the curves, per muscle and with branches (:func:`tendon_force_norm_one`,
:func:`active_fl_one`, :func:`passive_fl_one`, :func:`force_velocity_one`, the closed-form force-velocity
inversion, :func:`spline_packed` for the SIMM splines, :func:`musculotendon_one` for one muscle), and the entry
points built on it:

* :func:`tendon_force_and_fiber_velocity_one`: one muscle, scalars in and out. The default right-hand side uses
  it in the undamped limit (damping 0, where the branch-free loop of :mod:`~cyclecli.model.musculotendon.simd`
  does not apply); :func:`tendon_force_and_fiber_velocity` is the same over arrays, for tables and tests.
* :func:`musculotendon_outputs`: the full record (force components, pennation) for result tables.
* :func:`project_onto_hard_stop`: the fibre-length invariant of the fixed-step integrators.

Which compiled variants remain, and why: this scalar route (undamped limit, output records, the equilibrium of
:mod:`~cyclecli.model.musculotendon.equilibrium`, and the base of the experimental slopes) and the branch-free
SIMD loop of :mod:`~cyclecli.model.musculotendon.simd` (the default right-hand side: four muscles per AVX2
instruction, the speed the bench measures). Both are checked against the numpy reference of
:mod:`~cyclecli.model.musculotendon.curves` on every branch (tests/test_model_musculotendon_reference.py).
The analytic slopes (read only by the experimental ROS2/ETDRK4 integrators) and the backward-Euler fibre step
live apart, in :mod:`~cyclecli.model.musculotendon.experimental`.

The kernels read the per-muscle table and the curve-parameter vector of
:mod:`cyclecli.model.musculotendon.parameters` by their named slots.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
    N_MUSCLE_PARAMS,
)

FASTMATH = {"nsz", "arcp", "contract"}
"""LLVM fast-math flags of every musculotendon kernel: no 'nnan'/'ninf' (inf is a documented return value)."""

__all__ = [
    "FASTMATH",
    "spline_packed",
    "tendon_force_norm_one",
    "active_fl_one",
    "passive_fl_one",
    "force_velocity_one",
    "fiber_velocity_norm",
    "tendon_force_and_fiber_velocity",
    "tendon_force_and_fiber_velocity_one",
    "along_tendon_one",
    "musculotendon_one",
    "project_onto_hard_stop",
    "musculotendon_outputs",
]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _invert_force_velocity(g, c, p):
    """Normalised fibre velocity solving ``c f_V(v) + beta v = g`` (closed form, branch-wise).

    ``c = a f_L >= 0`` is the isometric active force, ``g = F_T/cos(alpha) - f_PE`` the force the
    velocity-dependent elements must carry. The left side is continuous and strictly increasing in v when
    beta > 0, so the solution is unique: g <= -beta -> v = g/beta (faster than v_max, damping only);
    -beta < g <= c -> concentric quadratic; g > c -> eccentric quadratic. Roots are taken in the
    cancellation-free form.
    """
    beta = p[C_DAMPING]
    A = p[C_FV_A]
    if g <= -beta:
        if beta > 0.0:
            return g / beta
        return -1.0  # no damping: the limit of the concentric branch (only g == 0 is then solvable)
    if g <= c:
        # c (1+v) + beta v (1 - v/A) = g (1 - v/A)  ->  beta v^2 - pc v + qc = 0, root in [-1, 0]
        pc = A * (c + beta) + g
        qc = A * (g - c)  # <= 0
        disc = pc * pc - 4.0 * beta * qc
        sq = math.sqrt(disc)
        if pc > 0.0:
            return 2.0 * qc / (pc + sq)
        return (pc - sq) / (2.0 * beta)
    # eccentric: c (fe v + d) + beta v (v + d) = g (v + d)  ->  beta v^2 + pe v + d (c - g) = 0, root > 0
    d = p[C_FV_ECC_D]
    fe = p[C_FV_ECC_MAX]
    pe = c * fe + beta * d - g
    qe = d * (g - c)  # > 0
    disc = pe * pe + 4.0 * beta * qe
    sq = math.sqrt(disc)
    if pe > 0.0:
        return 2.0 * qe / (pe + sq)
    if beta > 0.0:
        return (sq - pe) / (2.0 * beta)
    return math.inf  # no damping and a force above the eccentric asymptote: no solution


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def spline_packed(p, off, n, t):
    """Value and slope of the SimmSpline packed in ``p[off : off + 5 n]`` (rows x, y, b, c, d) at ``t``.

    The one compiled curve evaluator of every kernel. Branch-light: the interval is found by a select loop
    over the interior knots (no data-dependent jumps, so a loop over muscles calling it can vectorise), and the
    linear extrapolation outside the knots (OpenSim's SimmSpline) is selected, not branched to.
    """
    j = 0
    for k in range(1, n - 1):
        j = k if t >= p[off + k] else j
    x0 = p[off]
    xn = p[off + n - 1]
    h = t - p[off + j]
    b = p[off + 2 * n + j]
    c = p[off + 3 * n + j]
    d = p[off + 4 * n + j]
    val = p[off + n + j] + h * (b + h * (c + h * d))
    slope = b + h * (2.0 * c + 3.0 * d * h)
    b0 = p[off + 2 * n]
    bn = p[off + 3 * n - 1]
    val = p[off + n] + (t - x0) * b0 if t < x0 else val
    slope = b0 if t < x0 else slope
    val = p[off + 2 * n - 1] + (t - xn) * bn if t > xn else val
    slope = bn if t > xn else slope
    return val, slope


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def tendon_force_norm_one(strain, p):
    """Tendon force / F0 at ``strain`` (:func:`~cyclecli.model.musculotendon.curves.tendon_force_length`)."""
    if strain <= 0.0:
        return 0.0
    if p[C_KIND] > 0.5:
        return spline_packed(p, int(p[C_T_OFF]), int(p[C_T_N]), strain)[0]
    et = p[C_T_EPS_TOE]
    if strain <= et:
        # exp(.) - 1 rather than expm1: the absolute error (~1e-16 F0) is irrelevant and exp is faster
        return p[C_T_F_TOE] * (math.exp(p[C_T_K_TOE] * strain / et) - 1.0) * p[C_T_TOE_DENOM_INV]
    return p[C_T_F_TOE] + p[C_T_K_LIN] * (strain - et)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def active_fl_one(ln, p):
    """Active force-length multiplier at ``ln = l_M / l_o``
    (:func:`~cyclecli.model.musculotendon.curves.active_force_length`).
    """
    if p[C_KIND] > 0.5:
        v = spline_packed(p, int(p[C_AFL_OFF]), int(p[C_AFL_N]), ln)[0]
        return v if v > 0.0 else 0.0
    x = ln - 1.0
    return math.exp(-x * x * p[C_FL_INV_WIDTH])


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def passive_fl_one(ln, p):
    """``scale (exp(rate (max(l, floor) - 1)) - shift)``: Thelen (floor 1, shift 1) or SIMM (shift 0)."""
    if ln <= p[C_PE_FLOOR]:
        ln = p[C_PE_FLOOR]
    return (math.exp(p[C_PE_RATE] * (ln - 1.0)) - p[C_PE_SHIFT]) * p[C_PE_INV_DENOM]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def force_velocity_one(v, p):
    """Force-velocity multiplier at ``v / v_max`` (:func:`~cyclecli.model.musculotendon.curves.force_velocity`)."""
    if v < -1.0:
        return 0.0
    if v <= 0.0:
        return (1.0 + v) / (1.0 - v / p[C_FV_A])
    d = p[C_FV_ECC_D]
    return (p[C_FV_ECC_MAX] * v + d) / (v + d)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def along_tendon_one(lm, h, p):
    """(fibre length projected on the tendon (m), cos(alpha)) of a fibre of length ``lm`` (m) and constant
    thickness ``h = l_o sin(alpha_o)`` (m), alpha <= alpha_max (``p``: the packed curve vector).
    """
    lm_min = h * p[C_INV_SIN_MAX]
    if lm_min < 1e-9:  # unpennated fibre: keep cos(alpha) = 1 defined even for a (non-physical) zero length
        lm_min = 1e-9
    lm_eff = lm if lm > lm_min else lm_min
    x = math.sqrt(lm_eff * lm_eff - h * h)
    return x, x / lm_eff


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def musculotendon_one(lmt, lm, a, f0, lo, lts, h, p):
    """One muscle: (tendon force N, fibre velocity m/s, cos alpha, f_L, f_PE).

    Inputs: musculotendon length ``lmt``, fibre length ``lm`` (m), activation ``a`` (0..1), peak isometric force
    ``f0`` (N), optimal fibre length ``lo``, tendon slack length ``lts``, thickness ``h`` (m), packed curves ``p``.
    The fibre velocity is positive in lengthening (``d l_M / dt``); forces are tensile positive.
    """
    x, cosa = along_tendon_one(lm, h, p)
    strain = (lmt - x - lts) / lts
    ft = tendon_force_norm_one(strain, p)
    ln = lm / lo
    fl = active_fl_one(ln, p)
    fpe = passive_fl_one(ln, p)
    g = ft / cosa - fpe
    v = _invert_force_velocity(g, a * fl, p)
    if v < 0.0 and lm <= p[C_MIN_LEN] * lo:  # hard stop: the fibre cannot shorten below its minimum length
        v = 0.0
    return ft * f0, v * p[C_VMAX] * lo, cosa, fl, fpe


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def fiber_velocity_norm(force_norm_velocity_part, isometric_active_norm, curve_params):
    r"""Normalised fibre velocity from the velocity-dependent force (scalar numba kernel, closed form).

    Parameters
    ----------
    force_norm_velocity_part : float
        ``g = F_T / (F0 cos alpha) - f_PE(l)``: the force carried by the contractile and damping elements.
    isometric_active_norm : float
        ``c = a f_L(l) >= 0``.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.

    Returns
    -------
    float
        ``v / v_max`` solving ``c f_V(v) + beta v = g`` (lengthening positive).

    Notes
    -----
    Concentric branch (:math:`-\beta < g \le c`): :math:`\beta v^2 - (A(c + \beta) + g) v + A(g - c) = 0`;
    eccentric branch (:math:`g > c`): :math:`\beta v^2 + (c f_{ecc} + \beta d - g) v + d(c - g) = 0`;
    :math:`g \le -\beta`: :math:`v = g/\beta`. The same structure as Schutte's ``calcFiberVelocity``.
    """
    return _invert_force_velocity(force_norm_velocity_part, isometric_active_norm, curve_params)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def tendon_force_and_fiber_velocity(lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N, vm_out_m_s):
    r"""Tendon force and fibre velocity of n muscles: the musculotendon right-hand side (NH98 eq. 1).

    Allocation-free numba kernel; call it from compiled code with preallocated outputs.

    Parameters
    ----------
    lmt_m : ndarray, shape (n,)
        Musculotendon lengths (origin to insertion along the path), m.
    lm_m : ndarray, shape (n,)
        Fibre lengths (the muscle states), m.
    activation : ndarray, shape (n,)
        Activations in [0, 1].
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.
    force_out_N : ndarray, shape (n,)
        Filled with the tendon force F_T (N), the force the musculotendon applies along its path.
    vm_out_m_s : ndarray, shape (n,)
        Filled with the fibre velocity dl_M/dt (m/s, lengthening positive): the state derivative.

    Notes
    -----
    :math:`\varepsilon_T = (l_{MT} - l_M\cos\alpha - l_{Ts})/l_{Ts}`, :math:`F_T = F_0 f_T(\varepsilon_T)`,
    then :math:`\tilde v` solves :math:`a f_L f_V(\tilde v) + \beta\tilde v = F_T/(F_0\cos\alpha) - f_{PE}`
    in closed form (:func:`fiber_velocity_norm`) and :math:`\dot l_M = \tilde v\, v_{max}\, l_o`.
    """
    n = lmt_m.shape[0]
    for i in range(n):
        ft, v, _, _, _ = musculotendon_one(lmt_m[i], lm_m[i], activation[i], muscle_params[i, MP_PEAK_FORCE],
                                           muscle_params[i, MP_OPTIMAL_FIBER_LENGTH],
                                           muscle_params[i, MP_TENDON_SLACK_LENGTH], muscle_params[i, MP_THICKNESS],
                                           curve_params)
        force_out_N[i] = ft
        vm_out_m_s[i] = v


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def tendon_force_and_fiber_velocity_one(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                        tendon_slack_length_m, thickness_m, curve_params):
    """Scalar form of :func:`tendon_force_and_fiber_velocity` for one muscle: ``(F_T N, dl_M/dt m/s)``.

    The compiled right-hand side calls this per muscle with scalars, so that no array views (and their
    reference counting) are created per call. Same equations as the array kernel (NH98 eq. 1).
    """
    ft, v, _, _, _ = musculotendon_one(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                       tendon_slack_length_m, thickness_m, curve_params)
    return ft, v


@njit(cache=True, error_model="numpy", _nrt=False)
def project_onto_hard_stop(n, y, lm_offset, muscle_params, curve_params):
    """Raise every fibre length ``y[lm_offset + i]`` (m) below ``min_fiber_length_norm * l_o`` to that length.

    ``l_M >= l_min`` is an invariant of the model (the hard stop freezes a fibre that reaches it): a fixed-step
    integrator whose step crossed it projects back onto it, so that the overshoot of one step does not persist
    as an O(h) error.
    """
    lmin = curve_params[C_MIN_LEN]
    for i in range(n):
        lm_min = lmin * muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        if y[lm_offset + i] < lm_min:
            y[lm_offset + i] = lm_min


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _outputs_kernel(lmt, lm, act, mp, cp, out):
    n = lmt.shape[0]
    for i in range(n):
        f0 = mp[i, MP_PEAK_FORCE]
        ft, v, cosa, fl, fpe = musculotendon_one(lmt[i], lm[i], act[i], f0, mp[i, MP_OPTIMAL_FIBER_LENGTH],
                                                 mp[i, MP_TENDON_SLACK_LENGTH], mp[i, MP_THICKNESS], cp)
        vn = v / (cp[C_VMAX] * mp[i, MP_OPTIMAL_FIBER_LENGTH])
        out[i, 0] = ft
        out[i, 1] = v
        out[i, 2] = ft / cosa
        out[i, 3] = math.acos(min(1.0, cosa))
        out[i, 4] = act[i] * fl * force_velocity_one(vn, cp) * f0
        out[i, 5] = fpe * f0
        out[i, 6] = cp[C_DAMPING] * vn * f0


def musculotendon_outputs(lmt_m, lm_m, activation, /, *, muscle_params, curve_params) -> dict:
    """Full muscle record for result tables (not the hot path): forces, velocity, pennation, components.

    Parameters
    ----------
    lmt_m, lm_m, activation : array_like, shape (n,)
        Musculotendon lengths (m), fibre lengths (m), activations; any number of muscles or samples
        (each entry uses the row of ``muscle_params`` with the same index).
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.

    Returns
    -------
    dict of ndarray, shape (n,)
        ``tendon_force_N``, ``fiber_velocity_m_s``, ``fiber_force_N`` (= F_T / cos alpha),
        ``pennation_rad``, ``active_force_N``, ``passive_force_N``, ``damping_force_N``.
    """
    lmt = np.ascontiguousarray(lmt_m, dtype=float).ravel()
    lm = np.ascontiguousarray(lm_m, dtype=float).ravel()
    act = np.ascontiguousarray(activation, dtype=float).ravel()
    mp = np.ascontiguousarray(muscle_params, dtype=float)
    if not (lmt.shape == lm.shape == act.shape) or mp.shape != (lmt.size, N_MUSCLE_PARAMS):
        raise ValueError("lmt_m, lm_m, activation must have shape (n,) and muscle_params (n, 4)")
    out = np.empty((lmt.size, 7))
    _outputs_kernel(lmt, lm, act, mp, np.ascontiguousarray(curve_params, dtype=float), out)
    names = ("tendon_force_N", "fiber_velocity_m_s", "fiber_force_N", "pennation_rad", "active_force_N",
             "passive_force_N", "damping_force_N")
    return {k: out[:, j].copy() for j, k in enumerate(names)}
