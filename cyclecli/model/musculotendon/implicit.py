r"""Experimental: the backward-Euler (L-stable) update of the fibre lengths, not used by any integrator.

Kept for the stiffness studies of docs/muscle-model.md (the fibre ODE is stiff at low activation with a taut
tendon); the default path neither imports nor compiles it. It iterates on the scalar kernel with slopes of
:mod:`cyclecli.model.musculotendon.kernels`.
"""

from __future__ import annotations

import math

from numba import njit

from cyclecli.model.musculotendon.kernels import FASTMATH, tendon_force_fiber_velocity_and_stiffness_one
from cyclecli.model.musculotendon.parameters import (
    C_MIN_LEN,
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
)

__all__ = ["fiber_lengths_implicit_step"]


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
            _, v, dv, _ = tendon_force_fiber_velocity_and_stiffness_one(lmt_m[i], x, activation[i], f0, lo, lts, h,
                                                                        curve_params)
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
