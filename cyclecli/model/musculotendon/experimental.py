r"""Experimental musculotendon kernels: the analytic fibre-velocity slopes and the implicit fibre step.

Used by no default path (the default right-hand side, Radau, the equilibrium and the records do not need them):

* :func:`tendon_force_fiber_velocity_and_stiffness_one` (and its array form): the scalar kernel of
  :mod:`cyclecli.model.musculotendon.kernels` plus the analytic partial derivatives ``d(dl_M/dt)/dl_M`` and
  ``d(dl_M/dt)/dl_MT`` (implicit function theorem), read by the stiff branch of the right-hand side that only the
  experimental integrators (ROS2, ETDRK4, :mod:`cyclecli.model.experimental`) request;
* :func:`fiber_lengths_implicit_step`: the backward-Euler (L-stable) update of the fibre lengths, used by no
  integrator; kept for the stiffness studies of docs/muscle-model.md (the fibre ODE is stiff at low activation
  with a taut tendon).

Both are tested against finite differences and Radau (tests/test_model_muscle.py, test_model_muscle_curves.py).
"""

from __future__ import annotations

import math

from numba import njit

from cyclecli.model.musculotendon.kernels import (
    FASTMATH,
    along_tendon_one,
    force_velocity_one,
    musculotendon_one,
    spline_packed,
)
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
    "tendon_force_fiber_velocity_and_stiffness",
    "tendon_force_fiber_velocity_and_stiffness_one",
    "fiber_lengths_implicit_step",
]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _active_fl_slope(ln, p):
    """Slope d f_L / d l of the active force-length curve; 0 where the SIMM spline is clipped at 0."""
    if p[C_KIND] > 0.5:
        v, dv = spline_packed(p, int(p[C_AFL_OFF]), int(p[C_AFL_N]), ln)
        return dv if v > 0.0 else 0.0
    x = ln - 1.0
    return -2.0 * x * p[C_FL_INV_WIDTH] * math.exp(-x * x * p[C_FL_INV_WIDTH])


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _tendon_slope_norm(strain, p):
    """Slope of the tendon curve, d f_T / d strain."""
    if strain <= 0.0:
        return 0.0
    if p[C_KIND] > 0.5:
        return spline_packed(p, int(p[C_T_OFF]), int(p[C_T_N]), strain)[1]
    et = p[C_T_EPS_TOE]
    if strain <= et:
        k = p[C_T_K_TOE]
        return p[C_T_F_TOE] * k / et * math.exp(k * strain / et) * p[C_T_TOE_DENOM_INV]
    return p[C_T_K_LIN]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _force_velocity_slope(v, p):
    """Slope of the force-velocity curve, d f_V / d v (normalised velocity)."""
    if v < -1.0:
        return 0.0
    if v <= 0.0:
        A = p[C_FV_A]
        q = 1.0 - v / A
        return (1.0 + 1.0 / A) / (q * q)
    d = p[C_FV_ECC_D]
    w = v + d
    return d * (p[C_FV_ECC_MAX] - 1.0) / (w * w)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def tendon_force_fiber_velocity_and_stiffness(lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N,
                                              vm_out_m_s, dvm_dlm_out_per_s, dvm_dlmt_out_per_s):
    r"""As :func:`tendon_force_and_fiber_velocity`, plus the partial derivatives of the fibre velocity.

    For implicit or linearly implicit (Rosenbrock) integration of the fibre states and for choosing explicit
    step sizes: each fibre velocity depends on its own fibre length only, so :math:`\partial\dot l_M/\partial
    l_M` is the (diagonal) muscle block of the Jacobian, and :math:`\partial\dot l_M/\partial l_{MT}` couples it
    to the joint angles through the moment arms.

    Parameters
    ----------
    lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N, vm_out_m_s
        As :func:`tendon_force_and_fiber_velocity`.
    dvm_dlm_out_per_s : ndarray, shape (n,)
        Filled with :math:`\partial\dot l_M/\partial l_M` (1/s, negative: the fibre state is stable).
    dvm_dlmt_out_per_s : ndarray, shape (n,)
        Filled with :math:`\partial\dot l_M/\partial l_{MT}` (1/s).

    Notes
    -----
    Implicit function theorem on :math:`H(\tilde v, l_M) = c f_V(\tilde v) + \beta\tilde v - g = 0` with
    :math:`c = a f_L`, :math:`g = f_T/\cos\alpha - f_{PE}`:
    :math:`\partial\tilde v/\partial l = (g_l - c_l f_V)/(c f_V' + \beta)`, where with constant thickness
    :math:`\partial(l_M\cos\alpha)/\partial l_M = 1/\cos\alpha` and
    :math:`\partial\cos\alpha/\partial l_M = h^2/(l_M^3\cos\alpha)`. Below the pennation limit the projected
    length is frozen, so only the fibre-length dependence of the curves remains. Where the damping is zero and
    the velocity lies below -v_max the derivative is undefined and 0 is returned.
    """
    n = lmt_m.shape[0]
    for i in range(n):
        ft, v, dv_dl, dv_dlmt = _mt_kernel_with_slopes(
            lmt_m[i], lm_m[i], activation[i], muscle_params[i, MP_PEAK_FORCE],
            muscle_params[i, MP_OPTIMAL_FIBER_LENGTH], muscle_params[i, MP_TENDON_SLACK_LENGTH],
            muscle_params[i, MP_THICKNESS], curve_params)
        force_out_N[i] = ft
        vm_out_m_s[i] = v
        dvm_dlm_out_per_s[i] = dv_dl
        dvm_dlmt_out_per_s[i] = dv_dlmt


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _mt_kernel_with_slopes(lmt, lm, a, f0, lo, lts, h, p):
    """One muscle: (F_T N, v_M m/s, d v_M / d l_M 1/s, d v_M / d l_MT 1/s)."""
    vmax = p[C_VMAX]
    beta = p[C_DAMPING]
    ft, v, cosa, fl, fpe = musculotendon_one(lmt, lm, a, f0, lo, lts, h, p)
    if v == 0.0 and lm <= p[C_MIN_LEN] * lo:  # at the hard stop (or exactly isometric there): frozen
        return ft, v, 0.0, 0.0
    ftn = ft / f0
    vn = v / (vmax * lo)
    # tendon slope from the force already computed (no second exp): in the toe, f' = k/eps_t (f + F_t/(e^k - 1))
    et = p[C_T_EPS_TOE]
    if ftn <= 0.0:
        kt = 0.0
    elif p[C_KIND] > 0.5:
        xt, _ = along_tendon_one(lm, h, p)
        kt = _tendon_slope_norm((lmt - xt - lts) / lts, p)
    elif ftn <= p[C_T_F_TOE]:
        kt = p[C_T_K_TOE] / et * (ftn + p[C_T_F_TOE] * p[C_T_TOE_DENOM_INV])
    else:
        kt = p[C_T_K_LIN]
    if lm > h * p[C_INV_SIN_MAX]:
        dx_dl = 1.0 / cosa
        dcos_dl = h * h / (lm * lm * lm * cosa)
    else:  # below the pennation limit the projected length and the angle are frozen
        dx_dl = 0.0
        dcos_dl = 0.0
    dft_dl = -kt * dx_dl / lts
    ln = lm / lo
    dfpe_dl = 0.0
    if ln > p[C_PE_FLOOR]:  # f_PE' = rate (f_PE + shift scale) / l_o, from the value already computed
        dfpe_dl = p[C_PE_RATE] * (fpe + p[C_PE_SHIFT] * p[C_PE_INV_DENOM]) / lo
    dg_dl = dft_dl / cosa - ftn * dcos_dl / (cosa * cosa) - dfpe_dl
    if p[C_KIND] > 0.5:
        dc_dl = a * _active_fl_slope(ln, p) / lo
    else:  # from the value already computed (no second exp)
        dc_dl = -2.0 * (ln - 1.0) * p[C_FL_INV_WIDTH] * a * fl / lo
    dh_dv = a * fl * _force_velocity_slope(vn, p) + beta
    if dh_dv > 0.0:
        dvn_dl = (dg_dl - dc_dl * force_velocity_one(vn, p)) / dh_dv
        dvn_dlmt = kt / (lts * cosa) / dh_dv
    else:
        dvn_dl = 0.0
        dvn_dlmt = 0.0
    return ft, v, vmax * lo * dvn_dl, vmax * lo * dvn_dlmt


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, _nrt=False)
def tendon_force_fiber_velocity_and_stiffness_one(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                                  tendon_slack_length_m, thickness_m, curve_params):
    """Scalar form of :func:`tendon_force_fiber_velocity_and_stiffness`: ``(F_T, dl_M/dt, d/dl_M, d/dl_MT)``."""
    return _mt_kernel_with_slopes(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                  tendon_slack_length_m, thickness_m, curve_params)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def fiber_lengths_implicit_step(lmt_m, lm_m, activation, dt_s, muscle_params, curve_params, lm_out_m,
                                tol_m=1e-12, max_iter=30):
    r"""Backward-Euler update of the fibre lengths over one step (L-stable; for stiff fibre states).

    Solves :math:`l_M^+ = l_M + \Delta t\, \dot l_M(l_{MT}^+, l_M^+, a^+)` per muscle with a Newton iteration
    on the analytic slope of :func:`tendon_force_fiber_velocity_and_stiffness`. The fibre ODE becomes stiff at
    low activation with a taut tendon (eigenvalue :math:`\partial\dot l_M/\partial l_M` down to about
    :math:`-10^4` 1/s, see docs/muscle-model.md), where explicit RK4 with a 1 ms step is unstable; this update
    is stable for any step and lands on the force equilibrium for large steps. First-order accurate.

    Parameters
    ----------
    lmt_m : ndarray, shape (n,)
        Musculotendon lengths at the END of the step, m.
    lm_m : ndarray, shape (n,)
        Fibre lengths at the start of the step, m.
    activation : ndarray, shape (n,)
        Activations at the end of the step.
    dt_s : float
        Step, s.
    muscle_params, curve_params : ndarray
        :func:`pack_muscle_parameters`, :meth:`HillCurves.as_array`.
    lm_out_m : ndarray, shape (n,)
        Filled with the fibre lengths at the end of the step (may be ``lm_m`` itself).
    tol_m : float
        Residual at which the Newton iteration stops, m (the error in l is at most the residual, since the
        residual's slope is >= 1).
    max_iter : int
        Iteration cap per muscle (typically 2-4 are used). ``max_iter=1`` gives the linearly implicit
        (Rosenbrock-Euler) step :math:`l^+ = l + \Delta t\,\dot l_M / (1 - \Delta t\,\partial\dot l_M/\partial
        l)` with one evaluation per muscle: the cheap choice for a hot path (stable for the linearised fibre
        dynamics, first order).

    Returns
    -------
    float
        Largest residual :math:`|l - l_M - \Delta t\,\dot l_M(l)|` at the last evaluated iterate (m), for
        checking convergence (with ``max_iter=1``: at the start point, i.e. :math:`\Delta t |\dot l_M|`).

    Notes
    -----
    The residual :math:`r(l) = l - l_M - \Delta t\,\dot l_M(l)` has slope :math:`1 - \Delta t\,\partial\dot
    l_M/\partial l \ge 1` wherever the fibre state is stable, so Newton's method is well conditioned; it is
    safeguarded by a bracket (bisection when a Newton step leaves it) between the fibre's stop
    (``min_fiber_length_norm``) and the length at which the tendon would vanish. A fibre that reaches its
    stop rests there (the root is then the jump of the velocity at the stop).
    """
    n = lmt_m.shape[0]
    worst = 0.0
    for i in range(n):
        f0 = muscle_params[i, MP_PEAK_FORCE]
        lo = muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = muscle_params[i, MP_TENDON_SLACK_LENGTH]
        h = muscle_params[i, MP_THICKNESS]
        l0 = lm_m[i]
        # the fibre stops at its minimum length (or where it starts, if it starts below it)
        lmin = min(l0, curve_params[C_MIN_LEN] * lo)
        lmax = max(l0, math.sqrt(lmt_m[i] * lmt_m[i] + h * h))  # beyond this the tendon would be inverted
        x = l0
        a_br = lmin  # bracket of the root of r(x) = x - l0 - dt v(x), which increases with x
        b_br = lmax
        r = 0.0
        for _ in range(max_iter):
            _, v, dv, _ = _mt_kernel_with_slopes(lmt_m[i], x, activation[i], f0, lo, lts, h, curve_params)
            r = x - l0 - dt_s * v
            if abs(r) <= tol_m:
                break
            if r > 0.0:
                b_br = x
            else:
                a_br = x
            slope = 1.0 - dt_s * dv
            x_new = x - r / slope if slope > 0.0 else 0.5 * (a_br + b_br)
            if not (a_br < x_new < b_br):  # Newton left the bracket: bisect
                x_new = 0.5 * (a_br + b_br)
            x = x_new
            if b_br - a_br <= tol_m:  # the root is a jump of v (the fibre resting on its stop)
                break
        r = abs(r)
        if r > worst:
            worst = r
        lm_out_m[i] = x
    return worst
