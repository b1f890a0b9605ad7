"""Reference kinematics of one leg for the tests: the open chain and the loop rates, computed separately.

The hot path computes the loop closure, its rates and the chain in one fused kernel
(:func:`cyclecli.model.kinematics.legs_state_at`); these are the separate, readable routes it is checked
against (``tests/test_model_simulate.py``, ``tests/test_model_dynamics.py``). Moved here from
``cyclecli/model/kinematics.py`` unchanged (issue 15: test-only solvers out of the default path).
"""

from __future__ import annotations

import math

import numba

from cyclecli.model.kinematics import ankle_chain, legs_state_at, rotate
from cyclecli.model.knee import tibia_origin_in_femur
from cyclecli.model.layout import (
    ANKLE,
    FEMUR_COM,
    FOOT_COM,
    GEO_CRANK_LENGTH,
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
    N_POINTS,
    PEDAL,
    TIBIA_COM,
)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def leg_chain(z, zd, geo, tx_table, ty_table, com_local, pos, jac, acc_c):
    """Open-chain kinematics of one leg from its joint coordinates.

    Parameters
    ----------
    z : ndarray, shape (3,)
        hip_flexion, knee_flexion, ankle_dorsiflexion (rad).
    zd : ndarray, shape (3,)
        Their rates (rad/s).
    geo : ndarray, shape (N_GEO,)
        Packed geometry (:data:`GEO_FIELDS`).
    tx_table, ty_table : ndarray
        Knee translation splines (:class:`cyclecli.model.knee.KneeKinematics`).
    com_local : ndarray, shape (3, 2)
        Centres of mass of femur, tibia and foot in their own frames (m).
    pos : ndarray, shape (N_POINTS, 2)
        Output: positions of :data:`POINTS` (global, m).
    jac : ndarray, shape (N_POINTS, 2, 3)
        Output: d position / d z (m/rad).
    acc_c : ndarray, shape (N_POINTS, 2)
        Output: convective accelerations ``(dJ/dt) z'`` (m/s^2), i.e. the accelerations when ``z'' = 0``.
    """
    h, k, a = z[0], z[1], z[2]
    hd, kd, ad = zd[0], zd[1], zd[2]
    a1 = geo[GEO_PELVIS_ANGLE] + h
    a2 = a1 - k
    a3 = a2 + a
    w1 = hd
    w2 = hd - kd
    w3 = w2 + ad
    tx, ty, dtx, dty, ddtx, ddty = tibia_origin_in_femur(tx_table, ty_table, k, geo[GEO_SCALE])
    hx, hy = geo[GEO_HIP_X], geo[GEO_HIP_Y]
    rtx, rty = rotate(a1, tx, ty)
    rdx, rdy = rotate(a1, dtx, dty)
    rddx, rddy = rotate(a1, ddtx, ddty)
    kx, ky = hx + rtx, hy + rty
    ux, uy = rotate(a2, 0.0, -geo[GEO_TIBIA_LENGTH])
    ax_, ay_ = kx + ux, ky + uy
    sx, sy = rotate(a3, geo[GEO_SPINDLE_X], geo[GEO_SPINDLE_Y])
    px, py = ax_ + sx, ay_ + sy
    cfx, cfy = rotate(a1, com_local[0, 0], com_local[0, 1])
    ctx, cty = rotate(a2, com_local[1, 0], com_local[1, 1])
    cpx, cpy = rotate(a3, com_local[2, 0], com_local[2, 1])
    pos[HIP, 0], pos[HIP, 1] = hx, hy
    pos[KNEE, 0], pos[KNEE, 1] = kx, ky
    pos[ANKLE, 0], pos[ANKLE, 1] = ax_, ay_
    pos[PEDAL, 0], pos[PEDAL, 1] = px, py
    pos[FEMUR_COM, 0], pos[FEMUR_COM, 1] = hx + cfx, hy + cfy
    pos[TIBIA_COM, 0], pos[TIBIA_COM, 1] = kx + ctx, ky + cty
    pos[FOOT_COM, 0], pos[FOOT_COM, 1] = ax_ + cpx, ay_ + cpy
    # knee centre acceleration with z'' = 0
    kacc_x = -w1 * w1 * rtx - 2.0 * w1 * kd * rdy + rddx * kd * kd
    kacc_y = -w1 * w1 * rty + 2.0 * w1 * kd * rdx + rddy * kd * kd
    aacc_x = kacc_x - w2 * w2 * ux
    aacc_y = kacc_y - w2 * w2 * uy
    for i in range(N_POINTS):
        for c in range(2):
            for j in range(3):
                jac[i, c, j] = 0.0
        acc_c[i, 0] = 0.0
        acc_c[i, 1] = 0.0
    # femur points: knee and femur COM turn with a1 about H
    for i in (KNEE, FEMUR_COM):
        dx = pos[i, 0] - hx
        dy = pos[i, 1] - hy
        jac[i, 0, 0] = -dy
        jac[i, 1, 0] = dx
    acc_c[FEMUR_COM, 0] = -w1 * w1 * cfx
    acc_c[FEMUR_COM, 1] = -w1 * w1 * cfy
    # the knee centre also translates along t(k)
    jac[KNEE, 0, 1] = rdx
    jac[KNEE, 1, 1] = rdy
    acc_c[KNEE, 0] = kacc_x
    acc_c[KNEE, 1] = kacc_y
    # tibia and foot points
    for i in (ANKLE, TIBIA_COM, PEDAL, FOOT_COM):
        jac[i, 0, 0] = -(pos[i, 1] - hy)
        jac[i, 1, 0] = pos[i, 0] - hx
        jac[i, 0, 1] = rdx + (pos[i, 1] - ky)
        jac[i, 1, 1] = rdy - (pos[i, 0] - kx)
    acc_c[ANKLE, 0] = aacc_x
    acc_c[ANKLE, 1] = aacc_y
    acc_c[TIBIA_COM, 0] = kacc_x - w2 * w2 * ctx
    acc_c[TIBIA_COM, 1] = kacc_y - w2 * w2 * cty
    for i in (PEDAL, FOOT_COM):
        jac[i, 0, 2] = -(pos[i, 1] - ay_)
        jac[i, 1, 2] = pos[i, 0] - ax_
    acc_c[PEDAL, 0] = aacc_x - w3 * w3 * sx
    acc_c[PEDAL, 1] = aacc_y - w3 * w3 * sy
    acc_c[FOOT_COM, 0] = aacc_x - w3 * w3 * cpx
    acc_c[FOOT_COM, 1] = aacc_y - w3 * w3 * cpy


@numba.njit(cache=True, nogil=True, error_model="numpy")
def loop_rates(theta, phi, thetad, phid, z, geo, tx_table, ty_table, jz, zd, zdd_c):
    """Joint-coordinate Jacobian, rates and convective accelerations of one leg on its closed loop.

    Parameters
    ----------
    theta, phi : float
        This leg's crank angle and pedal angle (rad), with ``z`` already solved by
        :func:`cyclecli.model.kinematics.solve_loop`.
    thetad, phid : float
        Their rates (rad/s).
    z : ndarray, shape (3,)
        Joint coordinates (rad).
    geo, tx_table, ty_table : ndarray
        Packed geometry and knee splines.
    jz : ndarray, shape (3, 2)
        Output: dz/d(theta, phi).
    zd : ndarray, shape (3,)
        Output: joint rates (rad/s).
    zdd_c : ndarray, shape (3,)
        Output: joint accelerations for zero crank and pedal accelerations (rad/s^2).
    """
    h, k = z[0], z[1]
    _, _, j00, j01, j10, j11 = ankle_chain(h, k, geo, tx_table, ty_table)
    det = j00 * j11 - j01 * j10
    r = geo[GEO_CRANK_LENGTH]
    a3 = phi - geo[GEO_PEDAL_TO_FOOT]
    sx, sy = rotate(a3, geo[GEO_SPINDLE_X], geo[GEO_SPINDLE_Y])
    # dA_pedal/dtheta and dA_pedal/dphi
    bt_x = r * math.cos(theta)
    bt_y = -r * math.sin(theta)
    bp_x = sy
    bp_y = -sx
    jz[0, 0] = (j11 * bt_x - j01 * bt_y) / det
    jz[1, 0] = (-j10 * bt_x + j00 * bt_y) / det
    jz[0, 1] = (j11 * bp_x - j01 * bp_y) / det
    jz[1, 1] = (-j10 * bp_x + j00 * bp_y) / det
    jz[2, 0] = -jz[0, 0] + jz[1, 0]
    jz[2, 1] = 1.0 - jz[0, 1] + jz[1, 1]
    for i in range(3):
        zd[i] = jz[i, 0] * thetad + jz[i, 1] * phid
    # convective accelerations
    hd, kd = zd[0], zd[1]
    a1 = geo[GEO_PELVIS_ANGLE] + h
    a2 = a1 - k
    tx, ty, dtx, dty, ddtx, ddty = tibia_origin_in_femur(tx_table, ty_table, k, geo[GEO_SCALE])
    rtx, rty = rotate(a1, tx, ty)
    rdx, rdy = rotate(a1, dtx, dty)
    rddx, rddy = rotate(a1, ddtx, ddty)
    ux, uy = rotate(a2, 0.0, -geo[GEO_TIBIA_LENGTH])
    w1 = hd
    w2 = hd - kd
    cx = -w1 * w1 * rtx - 2.0 * w1 * kd * rdy + rddx * kd * kd - w2 * w2 * ux
    cy = -w1 * w1 * rty + 2.0 * w1 * kd * rdx + rddy * kd * kd - w2 * w2 * uy
    px = -r * math.sin(theta) * thetad * thetad + phid * phid * sx
    py = -r * math.cos(theta) * thetad * thetad + phid * phid * sy
    ex = px - cx
    ey = py - cy
    zdd_c[0] = (j11 * ex - j01 * ey) / det
    zdd_c[1] = (-j10 * ex + j00 * ey) / det
    zdd_c[2] = -zdd_c[0] + zdd_c[1]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def leg_state(theta, phi, thetad, phid, geo, tx_table, ty_table, com_local, z, zd, zdd_c, jz, pos, jac, acc_c,
              tol_m=1e-12, max_iter=50):
    """Everything about one leg for the right-hand side, fused: loop solve, rates, chain kinematics.

    Equivalent to :func:`cyclecli.model.kinematics.solve_loop` + :func:`loop_rates` + :func:`leg_chain` (the test
    suite checks that the two routes agree) but computes each rotation and the knee splines once.

    Parameters
    ----------
    theta, phi, thetad, phid : float
        This leg's crank angle, pedal angle and their rates.
    geo, tx_table, ty_table, com_local : ndarray
        Packed geometry, knee splines, body-frame COMs.
    z : ndarray, shape (3,)
        In: warm start (hip, knee flexion); out: joint coordinates.
    zd, zdd_c, jz, pos, jac, acc_c : ndarray
        Outputs as in :func:`loop_rates` and :func:`leg_chain` (``leg_chain`` with ``zd`` the loop rates).

    Returns
    -------
    float
        Loop residual (m).
    """
    return legs_state_at(0, theta, phi, thetad, phid, geo, tx_table, ty_table, com_local, z.reshape((1, 3)),
                         zd.reshape((1, 3)), zdd_c.reshape((1, 3)), jz.reshape((1, 3, 2)),
                         pos.reshape((1, N_POINTS, 2)), jac.reshape((1, N_POINTS, 2, 3)),
                         acc_c.reshape((1, N_POINTS, 2)), tol_m, max_iter)
