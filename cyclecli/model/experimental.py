r"""Experimental fixed-step integrators of the forward simulation: ROS2 and ETDRK4 (compiled only when selected).

Neither is the default nor recommended (accuracy table in ``docs/model.md``); they live here so that the default
RK4 path (:func:`cyclecli.model.integrate.integrate`) does not compile them: numba compiles a function and
everything it calls on first use, and this module is imported only when ``--integrator ros2`` or ``etdrk4`` is
selected.

* ``ros2``: the two-stage linearly implicit Rosenbrock W-method ROS2 (Verwer et al. 1999; order 2 for any
  Jacobian approximation, L-stable for the exact one) with the Jacobian approximated by its diagonal for the fibre
  lengths and activations (``d l_M'/d l_M`` from the muscle kernel; ``-(c1 u + c2)`` or ``-c2`` for activation,
  NH98 eq. 2) and zero for the mechanical states (explicit trapezoidal rule for them). Stable at large steps but
  inaccurate: 5 % error at 1 ms.
* ``etdrk4``: exponential time differencing RK4 (Cox & Matthews 2002) with the diagonal fibre stiffness and
  activation rates as the linear part (exactly RK4 for the mechanics). No better than RK4 at 1 ms, worse at 2 ms.

References
----------
Cox SM, Matthews PC (2002) Exponential time differencing for stiff systems. J Comput Phys 176:430-455.
Kassam A-K, Trefethen LN (2005) Fourth-order time-stepping for stiff PDEs. SIAM J Sci Comput 26:1214-1233.
Verwer JG, Spee EJ, Blom JG, Hundsdorfer W (1999) A second-order Rosenbrock method applied to photochemical
dispersion problems. SIAM J Sci Comput 20:1456-1480.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.model.activation import activation_decay_rate
from cyclecli.model.integrate import STATUS_OK, STATUS_STALLED, block_window, edge_step, state_status
from cyclecli.model.layout import (
    ACT0,
    FIBER0,
    MUS_DVDL,
    MUS_DVDLMT,
    MUS_LMT,
    MUS_U,
    N_MUS,
    Q_THETA,
    QD0,
    SC_MUSCLES_ON,
    SC_TAU_ACT,
    SC_TAU_DEACT,
    VEC_QDD,
)
from cyclecli.model.musculotendon.experimental import tendon_force_fiber_velocity_and_stiffness_one
from cyclecli.model.musculotendon.kernels import project_onto_hard_stop
from cyclecli.model.musculotendon.parameters import (
    MP_OPTIMAL_FIBER_LENGTH,
    MP_PEAK_FORCE,
    MP_TENDON_SLACK_LENGTH,
    MP_THICKNESS,
)
from cyclecli.model.musculotendon.simd import INV_FACTORIAL
from cyclecli.model.record import kinematics_for_record, record_row
from cyclecli.model.rhs import (
    M_CP,
    M_GEO,
    M_MP,
    M_SC,
    M_TXT,
    M_TYT,
    W_MUS,
    W_VEC,
    W_Z,
    initial_guesses,
    new_work,
    rhs_into,
)

ETD_C, ETD_E, ETD_E2, ETD_Q, ETD_F1, ETD_F2, ETD_F3, ETD_YA, N_ETD_ROWS = range(9)
"""Rows of the ETDRK4 work array ``etd`` (N_ETD_ROWS, 66): linear coefficient c, ``e^(hc)``, ``e^(hc/2)``, Q,
the three weights F1..F3 and the stage state y_a (:func:`_etdrk4_step`)."""

METHOD_ROS2, METHOD_ETDRK4 = 0, 2
METHOD_CODES = {"ros2": METHOD_ROS2, "etdrk4": METHOD_ETDRK4}
"""Codes of the experimental methods (the ``method`` argument of :func:`integrate`)."""


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def fiber_stiffness_into(y, mdl, wk):
    """Diagonal fibre Jacobian ``d v_M / d l_M`` (1/s; negative where the fibre is stable) and ``d v_M / d l_MT``
    (1/s) of the 30 muscles at the state ``y`` into ``mus[MUS_DVDL]`` and ``mus[MUS_DVDLMT]``: the linear part of
    ROS2 and ETDRK4 (``v_M`` positive in lengthening, as the fibre-length rate of the state vector).

    Called after :func:`~cyclecli.model.rhs.rhs_into` at the same state, whose musculotendon lengths
    (``mus[MUS_LMT]``) it reads; zero with the muscles switched off.
    """
    mp = mdl[M_MP]
    cp = mdl[M_CP]
    mus = wk[W_MUS]
    on = mdl[M_SC][SC_MUSCLES_ON] > 0.5
    for i in range(N_MUS):
        dv_dl = 0.0
        dv_dlmt = 0.0
        if on:
            _, _, dv_dl, dv_dlmt = tendon_force_fiber_velocity_and_stiffness_one(
                mus[MUS_LMT, i], y[FIBER0 + i], y[ACT0 + i], mp[i, MP_PEAK_FORCE], mp[i, MP_OPTIMAL_FIBER_LENGTH],
                mp[i, MP_TENDON_SLACK_LENGTH], mp[i, MP_THICKNESS], cp)
        mus[MUS_DVDL, i] = dv_dl
        mus[MUS_DVDLMT, i] = dv_dlmt


def integrate(y0, exc, edges, method, h, theta_end, t_max, hist, full, rec_from, mdl):
    """:func:`cyclecli.model.integrate.integrate` with ``method`` 0 (ROS2) or 2 (ETDRK4) instead of RK4.

    Returns
    -------
    (n_rows, status) : ints
    """
    wk = new_work()
    initial_guesses(y0, mdl[M_GEO], mdl[M_TXT], mdl[M_TYT], wk[W_Z])
    n = y0.shape[0]
    y = np.array(y0, dtype=np.float64)
    f0 = np.empty(n)
    f1 = np.empty(n)
    k1 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    ytmp = np.empty(n)
    w = np.ones(n)
    etd = np.empty((N_ETD_ROWS, n))
    clamp = np.empty(2)
    return _integrate_steps(y, (f0, f1, k1, k3, k4, ytmp, w, etd), clamp, wk, exc, edges, method, h, theta_end,
                            t_max, hist, full, rec_from, mdl)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def phi_functions(z):
    """``(exp(z), phi1(z), phi2(z), phi3(z))`` with ``phi_k(z) = sum_j z^j / (j + k)!`` (accurate for all z).

    ``|z| < 1``: Horner series of phi3 to 17 terms (truncation < 1e-17 relative), then the recurrence
    ``phi_{k-1} = z phi_k + 1/(k-1)!``; otherwise the closed forms ``phi1 = (e^z - 1)/z`` and so on, which lose at
    most a few ulps for ``|z| >= 1``.
    """
    if abs(z) < 1.0:
        p3 = INV_FACTORIAL[19]
        for j in range(18, 2, -1):
            p3 = p3 * z + INV_FACTORIAL[j]
        p2 = z * p3 + 0.5
        p1 = z * p2 + 1.0
        return z * p1 + 1.0, p1, p2, p3
    e = math.exp(z)
    p1 = (e - 1.0) / z
    p2 = (p1 - 1.0) / z
    return e, p1, p2, (p2 - 0.5) / z


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _etdrk4_step(y, f0, f1, yb, k3, k4, yc, etd, hs, clamp, exc, mdl, wk):
    """One exponential time-differencing RK4 step (Cox & Matthews 2002) with a diagonal linear part.

    ``y' = c * y + N(y)`` per state, with ``c`` frozen over the step: 0 for the six mechanical states (the step
    is then exactly classical RK4 for them), ``dv_M/dl_M`` of each fibre from the stiff kernel evaluated in
    ``f0`` (``mus[5]``), and ``-k`` for each activation (NH98 eq. 2: ``k = c1 u + c2`` when ``u >= a`` at the step
    start, ``c2`` otherwise; exact, since u is constant within a step and a does not cross u). The
    stiff fibre and activation decays are integrated by their exponentials, so the step is not limited by the
    fastest fibre (RK4 needs ``|h c| < 2.78``). ``f0`` holds ``f(y)`` on entry; ``yb``, ``k3``, ``k4``, ``yc``
    and ``f1`` are work arrays; ``etd`` rows: c, e^(hc), e^(hc/2), Q, F1, F2, F3, y_a.

    References
    ----------
    Cox SM, Matthews PC (2002) Exponential time differencing for stiff systems. J Comput Phys 176:430-455.
    Kassam A-K, Trefethen LN (2005) Fourth-order time-stepping for stiff PDEs. SIAM J Sci Comput 26:1214-1233.
    """
    sc = mdl[M_SC]
    mus = wk[W_MUS]
    n = y.shape[0]
    h6 = hs / 6.0
    for i in range(n):
        if i < FIBER0:
            c = 0.0
            etd[ETD_E, i] = 1.0
            etd[ETD_E2, i] = 1.0
            etd[ETD_Q, i] = 0.5 * hs
            etd[ETD_F1, i] = h6
            etd[ETD_F2, i] = h6
            etd[ETD_F3, i] = h6
        else:
            if i < ACT0:
                c = mus[MUS_DVDL, i - FIBER0]
            else:
                m = i - ACT0
                c = -activation_decay_rate(mus[MUS_U, m], y[i], sc[SC_TAU_ACT], sc[SC_TAU_DEACT])  # NH98 eq. 2
            zz = c * hs
            e, p1, p2, p3 = phi_functions(zz)
            e2, q1, _, _ = phi_functions(0.5 * zz)
            etd[ETD_E, i] = e
            etd[ETD_E2, i] = e2
            etd[ETD_Q, i] = 0.5 * hs * q1
            etd[ETD_F1, i] = hs * (p1 - 3.0 * p2 + 4.0 * p3)
            etd[ETD_F2, i] = hs * (p2 - 2.0 * p3)
            etd[ETD_F3, i] = hs * (4.0 * p3 - p2)
        etd[ETD_C, i] = c
        f0[i] -= c * y[i]  # N(y_n)
        etd[ETD_YA, i] = etd[ETD_E2, i] * y[i] + etd[ETD_Q, i] * f0[i]  # y_a
    rhs_into(etd[ETD_YA], f1, False, exc, clamp, mdl, wk)
    for i in range(n):
        f1[i] -= etd[ETD_C, i] * etd[ETD_YA, i]  # N(y_a)
        yb[i] = etd[ETD_E2, i] * y[i] + etd[ETD_Q, i] * f1[i]
    rhs_into(yb, k3, False, exc, clamp, mdl, wk)
    for i in range(n):
        k3[i] -= etd[ETD_C, i] * yb[i]  # N(y_b)
        yc[i] = etd[ETD_E2, i] * etd[ETD_YA, i] + etd[ETD_Q, i] * (2.0 * k3[i] - f0[i])
    rhs_into(yc, k4, False, exc, clamp, mdl, wk)
    for i in range(n):
        k4[i] -= etd[ETD_C, i] * yc[i]  # N(y_c)
        y[i] = (etd[ETD_E, i] * y[i] + etd[ETD_F1, i] * f0[i] + 2.0 * etd[ETD_F2, i] * (f1[i] + k3[i])
                + etd[ETD_F3, i] * k4[i])


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _integrate_steps(y, stages, clamp, wk, exc, edges, method, h, theta_end, t_max, hist, full, rec_from, mdl):
    """The step loop of :func:`integrate` (no allocation; same edge handling, checks and records as RK4's).

    ``stages`` is the bundle ``(f0, f1, k1, k3, k4, ytmp, w, etd)`` of stage and work arrays.
    """
    f0, f1, k1, k3, k4, ytmp, w, etd = stages
    sc = mdl[M_SC]
    mus = wk[W_MUS]
    n = y.shape[0]
    gamma = 1.0 + 1.0 / math.sqrt(2.0)
    n_max = hist.shape[0]
    t = 0.0
    row = 0
    status = STATUS_OK
    n_edges = edges.shape[0]
    while True:
        block_window(y[Q_THETA], edges, clamp)
        res = rhs_into(y, f0, True, exc, clamp, mdl, wk)
        fiber_stiffness_into(y, mdl, wk)
        status = state_status(res, y, wk)
        if status != STATUS_OK:
            break
        if y[Q_THETA] >= rec_from or y[Q_THETA] >= theta_end:
            res = kinematics_for_record(y, res, mdl, wk)
            record_row(hist[row], t, y, full, mdl, wk, res)
            row += 1
        if y[Q_THETA] >= theta_end:
            break
        if t >= t_max or row >= n_max:
            status = STATUS_STALLED
            break
        hs = edge_step(h, y[Q_THETA], y[QD0], wk[W_VEC][VEC_QDD, 0], clamp, n_edges)
        if method == METHOD_ROS2:
            # ROS2 with W = I - gamma h diag(J): fibre lengths from the muscle kernel, activations -k (NH98 eq. 2)
            for i in range(FIBER0, FIBER0 + N_MUS):
                w[i] = 1.0 / (1.0 - gamma * hs * mus[MUS_DVDL, i - FIBER0])
            for i in range(N_MUS):
                k_a = activation_decay_rate(mus[MUS_U, i], y[ACT0 + i], sc[SC_TAU_ACT], sc[SC_TAU_DEACT])  # -da'/da
                w[ACT0 + i] = 1.0 / (1.0 + gamma * hs * k_a)
            for i in range(n):
                k1[i] = w[i] * f0[i]
                ytmp[i] = y[i] + hs * k1[i]
            rhs_into(ytmp, f1, False, exc, clamp, mdl, wk)
            for i in range(n):
                k2 = w[i] * (f1[i] - 2.0 * k1[i])
                y[i] += hs * (1.5 * k1[i] + 0.5 * k2)
        else:
            _etdrk4_step(y, f0, f1, k1, k3, k4, ytmp, etd, hs, clamp, exc, mdl, wk)
        project_onto_hard_stop(N_MUS, y, FIBER0, mdl[M_MP], mdl[M_CP])
        t += hs
    return row, status
