r"""Closed-loop kinematics of one leg of the bicycle-rider model (compiled, plain arrays).

Each leg is an open chain pelvis -> femur -> tibia -> foot (talus/calcaneus), the foot rigidly fixed to the
pedal, whose spindle turns on the crank. With the crank angle and the pedal angle known, the foot's pose is
known, and the two loop equations (the ankle centre reached by the chain equals the ankle centre implied by the
pedal) fix hip flexion and knee flexion; ankle dorsiflexion then follows from the foot angle.

Coordinates and signs (the model team's shared conventions, :mod:`cyclecli.model`)::

    femur angle  a1 = pelvis_angle + hip_flexion          (CCW, global)
    tibia angle  a2 = a1 - knee_flexion
    foot angle   a3 = a2 + ankle_dorsiflexion = pedal_angle - pedal_to_foot_angle
    knee centre  K  = H + R(a1) t(knee_flexion)           t = (tx, ty) of :mod:`cyclecli.model.knee`
    ankle centre A  = K + R(a2) (0, -L_tibia)
    spindle      P  = A + R(a3) s                          s = pedal spindle in the talus frame
    crank        P  = C + r (sin theta, cos theta)        theta: 0 at TDC, clockwise positive (conventions)

The geometric parameters are packed in a float array ``geo`` (layout :data:`GEO_FIELDS`), so that everything
here is a numba function over plain arrays usable inside the compiled right-hand side.

Notes
-----
Loop: ``f(h, k) = A_chain(h, k) - A_pedal(theta, phi) = 0`` is solved by Newton's method (2x2), warm-started
from the previous solution. Velocities: ``J_f dz = dA_pedal/dq dq`` gives ``dz/dq`` (``J_f`` = df/d(h, k)).
Convective terms (``q'' = 0``): ``J_f z''_c = A''_pedal,c - A''_chain,c(z')``, where for a point X of a body
turning at rate ``w`` about a point O of its parent, ``X'' = O'' - w^2 (X - O)`` plus, at the knee, the
translation terms ``2 w1 k' perp(R t') + R t'' k'^2``. All derivatives are analytic; the test suite checks them
against finite differences.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.model.knee import tibia_origin_in_femur
from cyclecli.model.layout import (  # noqa: F401 - GEO_FIELDS, N_GEO, POINTS: the layouts documented here
    ANKLE,
    FEMUR_COM,
    FOOT_COM,
    GEO_CRANK_LENGTH,
    GEO_FIELDS,
    GEO_HIP_X,
    GEO_HIP_Y,
    GEO_PEDAL_TO_FOOT,
    GEO_PELVIS_ANGLE,
    GEO_SCALE,
    GEO_SPINDLE_X,
    GEO_SPINDLE_Y,
    GEO_TIBIA_LENGTH,
    HIP,
    KNEE,
    N_GEO,
    N_POINTS,
    PEDAL,
    POINTS,
    TIBIA_COM,
)


@numba.njit(cache=True, nogil=True, inline="always")
def rotate(a, x, y):
    """``R(a) (x, y)``: the vector (x, y) turned by the angle ``a`` (rad, CCW)."""
    c = math.cos(a)
    s = math.sin(a)
    return c * x - s * y, s * x + c * y


@numba.njit(cache=True, nogil=True, error_model="numpy")
def ankle_chain(h, k, geo, tx_table, ty_table):
    """Ankle centre of the chain and its 2x2 Jacobian d(A)/d(h, k)."""
    a1 = geo[GEO_PELVIS_ANGLE] + h
    a2 = a1 - k
    tx, ty, dtx, dty, _, _ = tibia_origin_in_femur(tx_table, ty_table, k, geo[GEO_SCALE])
    rtx, rty = rotate(a1, tx, ty)
    rdx, rdy = rotate(a1, dtx, dty)
    ux, uy = rotate(a2, 0.0, -geo[GEO_TIBIA_LENGTH])
    ax_ = geo[GEO_HIP_X] + rtx + ux
    ay_ = geo[GEO_HIP_Y] + rty + uy
    # dA/dh = perp(A - H); dA/dk = R t' - perp(A - K)
    j00 = -(rty + uy)
    j10 = rtx + ux
    j01 = rdx + uy
    j11 = rdy - ux
    return ax_, ay_, j00, j01, j10, j11


@numba.njit(cache=True, nogil=True, error_model="numpy")
def ankle_from_pedal(theta, phi, geo):
    """Ankle centre implied by the crank and pedal angles.

    Parameters
    ----------
    theta : float
        Crank angle of this leg's crank arm (rad; 0 at TDC, clockwise positive).
    phi : float
        Pedal angle (rad, toe-up positive).
    geo : ndarray
        Packed geometry.

    Returns
    -------
    (ax, ay, a3) : floats
        Ankle centre (global, m) and the foot frame angle (rad).
    """
    r = geo[GEO_CRANK_LENGTH]
    a3 = phi - geo[GEO_PEDAL_TO_FOOT]
    sx, sy = rotate(a3, geo[GEO_SPINDLE_X], geo[GEO_SPINDLE_Y])
    return r * math.sin(theta) - sx, r * math.cos(theta) - sy, a3


@numba.njit(cache=True, nogil=True, error_model="numpy")
def initial_guess(theta, phi, geo, tx_table, ty_table):
    """Hip and knee flexion from a two-link (pin-knee) solution with the knee forward of the hip-ankle line."""
    ax_, ay_, _ = ankle_from_pedal(theta, phi, geo)
    tx, ty, _, _, _, _ = tibia_origin_in_femur(tx_table, ty_table, 1.0, geo[GEO_SCALE])
    l1 = math.hypot(tx, ty)
    l2 = geo[GEO_TIBIA_LENGTH]
    dx = ax_ - geo[GEO_HIP_X]
    dy = ay_ - geo[GEO_HIP_Y]
    d = min(math.hypot(dx, dy), 0.999 * (l1 + l2))
    cos_knee = (l1 * l1 + l2 * l2 - d * d) / (2.0 * l1 * l2)
    cos_knee = min(1.0, max(-1.0, cos_knee))
    knee = math.pi - math.acos(cos_knee)
    # angle at the hip between the hip->ankle line and the thigh
    cos_b = (l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)
    cos_b = min(1.0, max(-1.0, cos_b))
    beta = math.acos(cos_b)
    line = math.atan2(dy, dx)
    thigh_dir = line + beta  # knee above/forward of the hip-ankle line (CCW from it)
    thigh_frame = thigh_dir + 0.5 * math.pi - math.atan2(tx, -ty)
    return thigh_frame - geo[GEO_PELVIS_ANGLE], knee


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _damped_newton_step(fx, fy, j00, j01, j10, j11):
    """Newton correction (dh, dk) of the 2x2 loop equations, its largest component limited to 0.3 rad.

    The limit keeps Newton in the basin of the knee-forward branch. Returns ``ok = False`` for a singular
    Jacobian (straight knee), in which case the caller stops iterating.
    """
    det = j00 * j11 - j01 * j10
    if det == 0.0:
        return 0.0, 0.0, False
    dh = (j11 * fx - j01 * fy) / det
    dk = (-j10 * fx + j00 * fy) / det
    step = max(abs(dh), abs(dk))
    if step > 0.3:
        dh *= 0.3 / step
        dk *= 0.3 / step
    return dh, dk, True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def solve_loop(theta, phi, geo, tx_table, ty_table, z, tol_m=1e-12, max_iter=50):
    """Solve the loop equations of one leg by Newton's method, in place.

    Parameters
    ----------
    theta, phi : float
        This leg's crank angle and pedal angle (rad).
    geo, tx_table, ty_table : ndarray
        Packed geometry and knee splines.
    z : ndarray, shape (3,)
        In: hip and knee flexion guesses in ``z[0], z[1]``; out: the solution (hip, knee, ankle) in rad.
    tol_m : float
        Convergence on the ankle residual (m).
    max_iter : int
        Iteration cap.

    Returns
    -------
    float
        The final loop residual (m); ``> 1e-9`` means no solution was found (leg too short, for example).
    """
    ax_t, ay_t, a3 = ankle_from_pedal(theta, phi, geo)
    h = z[0]
    k = z[1]
    res = 1.0
    for _ in range(max_iter):
        ax_, ay_, j00, j01, j10, j11 = ankle_chain(h, k, geo, tx_table, ty_table)
        fx = ax_ - ax_t
        fy = ay_ - ay_t
        res = math.hypot(fx, fy)
        if res < tol_m:
            break
        dh, dk, ok = _damped_newton_step(fx, fy, j00, j01, j10, j11)
        if not ok:
            break
        h -= dh
        k -= dk
    z[0] = h
    z[1] = k
    z[2] = a3 - (geo[GEO_PELVIS_ANGLE] + h - k)
    return res


def leg_configuration(theta, phi, /, *, geo, tx_table, ty_table, guess=None):
    """Joint coordinates of one leg for arrays of crank and pedal angles (convenience, not the hot path).

    Parameters
    ----------
    theta, phi : array_like, shape (n,)
        This leg's crank angle and pedal angle (rad).
    geo, tx_table, ty_table : ndarray
        Packed geometry and knee splines.
    guess : array_like, shape (2,), optional
        Starting hip and knee flexion for the first sample (default: two-link solution).

    Returns
    -------
    z : ndarray, shape (n, 3)
        hip_flexion, knee_flexion, ankle_dorsiflexion (rad).
    residual_m : ndarray, shape (n,)
        Loop residuals.
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    phi = np.broadcast_to(np.asarray(phi, dtype=float), theta.shape)
    out = np.empty((theta.size, 3))
    res = np.empty(theta.size)
    z = np.zeros(3)
    if guess is None:
        z[0], z[1] = initial_guess(theta[0], phi[0], geo, tx_table, ty_table)
    else:
        z[0], z[1] = guess
    for i in range(theta.size):
        res[i] = solve_loop(theta[i], phi[i], geo, tx_table, ty_table, z)
        out[i] = z
    return out, res


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _solve_leg_loop(leg, theta, phi, geo, tx_table, ty_table, z, tol_m, max_iter):
    """Newton solve of the loop of leg ``leg`` from the warm start ``z[leg, :2]``, written into ``z[leg]``.

    Returns the loop residual (m) and, at the solution, the bundles the rates and the chain reuse:
    ``crank = (r sin theta, r cos theta)``, ``rot = (c1, s1, c2, s2, c3, s3)`` (femur, tibia, foot angles),
    ``knee = (rtx, rty, rdx, rdy, ddtx, ddty)`` (knee translation and its k-derivatives, femur-rotated except the
    second derivatives), ``foot = (sx, sy, ux, uy)`` (spindle in the foot frame and ankle from knee, global) and
    the chain Jacobian ``jf = (j00, j01, j10, j11)``.
    """
    hx, hy, pel, r, lt = (geo[GEO_HIP_X], geo[GEO_HIP_Y], geo[GEO_PELVIS_ANGLE], geo[GEO_CRANK_LENGTH],
                          geo[GEO_TIBIA_LENGTH])
    st = math.sin(theta)
    ct = math.cos(theta)
    a3 = phi - geo[GEO_PEDAL_TO_FOOT]
    c3 = math.cos(a3)
    s3 = math.sin(a3)
    sx = c3 * geo[GEO_SPINDLE_X] - s3 * geo[GEO_SPINDLE_Y]
    sy = s3 * geo[GEO_SPINDLE_X] + c3 * geo[GEO_SPINDLE_Y]
    ax_t = r * st - sx
    ay_t = r * ct - sy
    h = z[leg, 0]
    k = z[leg, 1]
    res = 1.0
    c1 = s1 = c2 = s2 = 0.0
    tx = ty = dtx = dty = ddtx = ddty = 0.0
    rtx = rty = rdx = rdy = ux = uy = 0.0
    j00 = j01 = j10 = j11 = 0.0
    for _ in range(max_iter):
        a1 = pel + h
        a2 = a1 - k
        c1 = math.cos(a1)
        s1 = math.sin(a1)
        c2 = math.cos(a2)
        s2 = math.sin(a2)
        tx, ty, dtx, dty, ddtx, ddty = tibia_origin_in_femur(tx_table, ty_table, k, geo[GEO_SCALE])
        rtx = c1 * tx - s1 * ty
        rty = s1 * tx + c1 * ty
        rdx = c1 * dtx - s1 * dty
        rdy = s1 * dtx + c1 * dty
        ux = s2 * lt
        uy = -c2 * lt
        fx = hx + rtx + ux - ax_t
        fy = hy + rty + uy - ay_t
        j00 = -(rty + uy)
        j10 = rtx + ux
        j01 = rdx + uy
        j11 = rdy - ux
        res = math.hypot(fx, fy)
        if res < tol_m:
            break
        dh, dk, ok = _damped_newton_step(fx, fy, j00, j01, j10, j11)
        if not ok:
            break
        h -= dh
        k -= dk
    a2 = pel + h - k
    z[leg, 0] = h
    z[leg, 1] = k
    z[leg, 2] = a3 - a2
    return (res, (r * st, r * ct), (c1, s1, c2, s2, c3, s3), (rtx, rty, rdx, rdy, ddtx, ddty), (sx, sy, ux, uy),
            (j00, j01, j10, j11))


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _leg_rates_into(leg, thetad, phid, crank, rot, knee, foot, jf, zd, zdd_c, jz):
    """Loop Jacobian ``dz/d(theta, phi)``, joint rates and convective joint accelerations of leg ``leg`` from
    the bundles of :func:`_solve_leg_loop`. Returns the knee and ankle accelerations of the chain with
    ``z'' = 0`` and the segment rates: ``(kacc_x, kacc_y, aacc_x, aacc_y, w1, w2, w3)``.
    """
    rst, rct = crank
    c1, s1, _, _, _, _ = rot
    rtx, rty, rdx, rdy, ddtx, ddty = knee
    sx, sy, ux, uy = foot
    j00, j01, j10, j11 = jf
    det = j00 * j11 - j01 * j10
    bt_x = rct
    bt_y = -rst
    bp_x = sy
    bp_y = -sx
    jz[leg, 0, 0] = (j11 * bt_x - j01 * bt_y) / det
    jz[leg, 1, 0] = (-j10 * bt_x + j00 * bt_y) / det
    jz[leg, 0, 1] = (j11 * bp_x - j01 * bp_y) / det
    jz[leg, 1, 1] = (-j10 * bp_x + j00 * bp_y) / det
    jz[leg, 2, 0] = -jz[leg, 0, 0] + jz[leg, 1, 0]
    jz[leg, 2, 1] = 1.0 - jz[leg, 0, 1] + jz[leg, 1, 1]
    for i in range(3):
        zd[leg, i] = jz[leg, i, 0] * thetad + jz[leg, i, 1] * phid
    hd, kd, ad = zd[leg, 0], zd[leg, 1], zd[leg, 2]
    w1 = hd
    w2 = hd - kd
    w3 = w2 + ad
    rddx = c1 * ddtx - s1 * ddty
    rddy = s1 * ddtx + c1 * ddty
    # knee and ankle accelerations of the chain with z'' = 0
    kacc_x = -w1 * w1 * rtx - 2.0 * w1 * kd * rdy + rddx * kd * kd
    kacc_y = -w1 * w1 * rty + 2.0 * w1 * kd * rdx + rddy * kd * kd
    aacc_x = kacc_x - w2 * w2 * ux
    aacc_y = kacc_y - w2 * w2 * uy
    ex = -rst * thetad * thetad + phid * phid * sx - aacc_x
    ey = -rct * thetad * thetad + phid * phid * sy - aacc_y
    zdd_c[leg, 0] = (j11 * ex - j01 * ey) / det
    zdd_c[leg, 1] = (-j10 * ex + j00 * ey) / det
    zdd_c[leg, 2] = -zdd_c[leg, 0] + zdd_c[leg, 1]
    return kacc_x, kacc_y, aacc_x, aacc_y, w1, w2, w3


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _leg_points_into(leg, geo, com_local, rot, knee, foot, acc, pos, jac, acc_c):
    """Positions, Jacobians ``d/dz`` and convective accelerations of the :data:`POINTS` of leg ``leg`` from the
    bundles of :func:`_solve_leg_loop` and ``acc`` of :func:`_leg_rates_into`.
    """
    hx, hy = geo[GEO_HIP_X], geo[GEO_HIP_Y]
    c1, s1, c2, s2, c3, s3 = rot
    rtx, rty, rdx, rdy, _, _ = knee
    sx, sy, ux, uy = foot
    kacc_x, kacc_y, aacc_x, aacc_y, w1, w2, w3 = acc
    # chain positions
    kx, ky = hx + rtx, hy + rty
    ax_, ay_ = kx + ux, ky + uy
    px, py = ax_ + sx, ay_ + sy
    cfx = c1 * com_local[0, 0] - s1 * com_local[0, 1]
    cfy = s1 * com_local[0, 0] + c1 * com_local[0, 1]
    ctx = c2 * com_local[1, 0] - s2 * com_local[1, 1]
    cty = s2 * com_local[1, 0] + c2 * com_local[1, 1]
    cpx = c3 * com_local[2, 0] - s3 * com_local[2, 1]
    cpy = s3 * com_local[2, 0] + c3 * com_local[2, 1]
    pos[leg, HIP, 0], pos[leg, HIP, 1] = hx, hy
    pos[leg, KNEE, 0], pos[leg, KNEE, 1] = kx, ky
    pos[leg, ANKLE, 0], pos[leg, ANKLE, 1] = ax_, ay_
    pos[leg, PEDAL, 0], pos[leg, PEDAL, 1] = px, py
    pos[leg, FEMUR_COM, 0], pos[leg, FEMUR_COM, 1] = hx + cfx, hy + cfy
    pos[leg, TIBIA_COM, 0], pos[leg, TIBIA_COM, 1] = kx + ctx, ky + cty
    pos[leg, FOOT_COM, 0], pos[leg, FOOT_COM, 1] = ax_ + cpx, ay_ + cpy
    # Jacobians (columns h, k, a) and convective accelerations
    for i in range(N_POINTS):
        for c in range(2):
            jac[leg, i, c, 2] = 0.0
    jac[leg, HIP, 0, 0] = jac[leg, HIP, 1, 0] = jac[leg, HIP, 0, 1] = jac[leg, HIP, 1, 1] = 0.0
    acc_c[leg, HIP, 0] = acc_c[leg, HIP, 1] = 0.0
    jac[leg, KNEE, 0, 0] = -rty
    jac[leg, KNEE, 1, 0] = rtx
    jac[leg, KNEE, 0, 1] = rdx
    jac[leg, KNEE, 1, 1] = rdy
    acc_c[leg, KNEE, 0] = kacc_x
    acc_c[leg, KNEE, 1] = kacc_y
    jac[leg, FEMUR_COM, 0, 0] = -cfy
    jac[leg, FEMUR_COM, 1, 0] = cfx
    jac[leg, FEMUR_COM, 0, 1] = 0.0
    jac[leg, FEMUR_COM, 1, 1] = 0.0
    acc_c[leg, FEMUR_COM, 0] = -w1 * w1 * cfx
    acc_c[leg, FEMUR_COM, 1] = -w1 * w1 * cfy
    for i in (ANKLE, TIBIA_COM, PEDAL, FOOT_COM):
        jac[leg, i, 0, 0] = -(pos[leg, i, 1] - hy)
        jac[leg, i, 1, 0] = pos[leg, i, 0] - hx
        jac[leg, i, 0, 1] = rdx + (pos[leg, i, 1] - ky)
        jac[leg, i, 1, 1] = rdy - (pos[leg, i, 0] - kx)
    acc_c[leg, ANKLE, 0] = aacc_x
    acc_c[leg, ANKLE, 1] = aacc_y
    acc_c[leg, TIBIA_COM, 0] = kacc_x - w2 * w2 * ctx
    acc_c[leg, TIBIA_COM, 1] = kacc_y - w2 * w2 * cty
    jac[leg, PEDAL, 0, 2] = -sy
    jac[leg, PEDAL, 1, 2] = sx
    jac[leg, FOOT_COM, 0, 2] = -cpy
    jac[leg, FOOT_COM, 1, 2] = cpx
    acc_c[leg, PEDAL, 0] = aacc_x - w3 * w3 * sx
    acc_c[leg, PEDAL, 1] = aacc_y - w3 * w3 * sy
    acc_c[leg, FOOT_COM, 0] = aacc_x - w3 * w3 * cpx
    acc_c[leg, FOOT_COM, 1] = aacc_y - w3 * w3 * cpy


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def legs_state_at(leg, theta, phi, thetad, phid, geo, tx_table, ty_table, com_local, z, zd, zdd_c, jz, pos, jac,
                  acc_c, tol_m=1e-12, max_iter=50):
    """Everything about leg ``leg`` for the right-hand side, fused, into the two-leg work arrays (``z[leg]``,
    ``jac[leg]``, ...): loop solve, rates, chain kinematics. Returns the loop residual (m).

    Equivalent to solving the loop (:func:`solve_loop`), then its rates and the open chain (the reference routines
    ``loop_rates`` and ``leg_chain`` of ``tests/reference_kinematics.py``; the test suite checks that the two
    routes agree) but computes each rotation and the knee splines once. The hot path calls this form: indexing the
    two-leg arrays directly instead of passing per-leg views avoids creating array views, whose reference
    counting (atomic increments and decrements) cost about a third of the right-hand side.

    Parameters
    ----------
    leg : int
        0 right, 1 left.
    theta, phi, thetad, phid : float
        This leg's crank angle, pedal angle and their rates.
    geo, tx_table, ty_table, com_local : ndarray
        Packed geometry (:data:`GEO_FIELDS`), knee splines, body-frame COMs.
    z : ndarray, shape (2, 3)
        In: warm start (hip, knee flexion); out: joint coordinates.
    zd, zdd_c : ndarray, shape (2, 3)
        Out: joint rates and convective joint accelerations.
    jz : ndarray, shape (2, 3, 2)
        Out: ``dz/d(theta, phi)``.
    pos, jac, acc_c : ndarray, shapes (2, N_POINTS, 2), (2, N_POINTS, 2, 3), (2, N_POINTS, 2)
        Out: point positions, ``d/dz`` Jacobians and convective accelerations.
    """
    res, crank, rot, knee, foot, jf = _solve_leg_loop(leg, theta, phi, geo, tx_table, ty_table, z, tol_m, max_iter)
    acc = _leg_rates_into(leg, thetad, phid, crank, rot, knee, foot, jf, zd, zdd_c, jz)
    _leg_points_into(leg, geo, com_local, rot, knee, foot, acc, pos, jac, acc_c)
    return res
