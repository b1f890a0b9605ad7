r"""Equations of motion of the two-legged bicycle-rider model (NH98 eq. 3), compiled.

Generalised coordinates ``q = (theta, phi_L, phi_R)``: crank angle (0 at TDC of the RIGHT crank, clockwise
positive, the conventions of :mod:`cyclecli.conventions`), left and right pedal angles (toe-up positive). The
left crank arm is at ``theta + pi``. Each leg's joint coordinates ``z = (hip_flexion, knee_flexion,
ankle_dorsiflexion)`` follow from the closed loop (:mod:`cyclecli.model.kinematics`) with
``z' = J_z(q) q'`` and ``z'' = J_z q'' + z''_c(q, q')``.

Notes
-----
Kinetic energy of segment s (mass ``m_s``, inertia ``I_s`` about its COM, COM Jacobian ``J_s = dp_s/dq`` and
angular Jacobian ``w_s = da_s/dq``) plus the crank (inertia ``I_c``, which carries the equivalent inertia of the
crank load and the pedal masses at the spindles)::

    T = 1/2 q'^T M q',   M = I_c e1 e1^T + sum_s (m_s J_s^T J_s + I_s w_s^T w_s)

Lagrange's equations in the form of NH98 eq. 3, ``M(q) q'' = V(q, q') + G(q) + D F + T(q, q')``::

    V = -sum_s (m_s J_s^T a_s,c + I_s w_s^T alpha_s,c)      (convective: a_s,c = accelerations for q'' = 0)
    G = sum_s m_s J_s^T g
    D F = sum_legs J_z^T (r F)                              (muscle joint torques, r = -dL/dz)
    T = sum_legs J_z^T tau_friction + e1 tau_crank          (joint damping, crank load and bearing friction)

Joint torques enter as generalised forces along z, so any joint-torque vector ``tau`` (N m, along hip flexion,
knee flexion, ankle dorsiflexion) maps to q as ``J_z^T tau``, the principle of virtual work.

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341.
Kane TR, Levinson DA (1985) Dynamics: Theory and Applications. McGraw-Hill (generalised forces).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.model.kinematics import initial_guess, legs_state_at
from cyclecli.model.layout import FEMUR_COM, FOOT_COM, N_POINTS, PEDAL, PEDAL_Q, Q_PHI_L, Q_PHI_R, Q_THETA, TIBIA_COM

LOOP_TOLERANCE_M = 1e-9
"""Largest accepted loop residual (m)."""

PEDAL_INDEX = PEDAL_Q
"""Index in q of each leg's pedal angle: right leg -> q[2], left leg -> q[1] (layout ``PEDAL_Q``)."""

# segment order in the mass arrays: femur, tibia, foot -> rows of the point arrays
_SEG_POINTS = (FEMUR_COM, TIBIA_COM, FOOT_COM)
# angular Jacobian of femur, tibia, foot w.r.t. z = (h, k, a)
_SEG_ANG = ((1.0, 0.0, 0.0), (1.0, -1.0, 0.0), (1.0, -1.0, 1.0))


class Workspace:
    """Preallocated per-leg work arrays of the compiled dynamics (one per concurrent simulation).

    Attributes
    ----------
    z : ndarray, shape (2, 3)
        Joint coordinates of right and left leg (warm start of the loop solver).
    zd, zdd_c : ndarray, shape (2, 3)
        Joint rates and convective accelerations.
    jz : ndarray, shape (2, 3, 2)
        dz/d(theta_leg, phi_leg).
    pos, acc_c : ndarray, shape (2, N_POINTS, 2)
    jac : ndarray, shape (2, N_POINTS, 2, 3)
    """

    def __init__(self):
        self.z = np.zeros((2, 3))
        self.zd = np.zeros((2, 3))
        self.zdd_c = np.zeros((2, 3))
        self.jz = np.zeros((2, 3, 2))
        self.pos = np.zeros((2, N_POINTS, 2))
        self.jac = np.zeros((2, N_POINTS, 2, 3))
        self.acc_c = np.zeros((2, N_POINTS, 2))

    def arrays(self):
        """The arrays as a tuple, in the argument order of the compiled functions."""
        return self.z, self.zd, self.zdd_c, self.jz, self.pos, self.jac, self.acc_c


@numba.njit(cache=True, nogil=True, error_model="numpy")
def legs_kinematics(q, qd, geo, tx_table, ty_table, com_local, z, zd, zdd_c, jz, pos, jac, acc_c):
    """Solve both loops and fill the kinematic work arrays; returns the largest loop residual (m)."""
    return legs_kinematics_q(q[Q_THETA], q[Q_PHI_L], q[Q_PHI_R], qd[Q_THETA], qd[Q_PHI_L], qd[Q_PHI_R], geo,
                             tx_table, ty_table, com_local, z, zd, zdd_c, jz, pos, jac, acc_c)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def legs_kinematics_q(theta, phi_l, phi_r, theta_d, phi_l_d, phi_r_d, geo, tx_table, ty_table, com_local, z, zd,
                      zdd_c, jz, pos, jac, acc_c):
    """:func:`legs_kinematics` with the generalised coordinates and rates as scalars (the hot-path form: no
    array views, hence no reference counting per call).
    """
    worst = 0.0
    for leg in range(2):
        th = theta + (0.0 if leg == 0 else math.pi)
        ph = phi_r if leg == 0 else phi_l
        phd = phi_r_d if leg == 0 else phi_l_d
        res = legs_state_at(leg, th, ph, theta_d, phd, geo, tx_table, ty_table, com_local, z, zd, zdd_c, jz, pos,
                            jac, acc_c)
        if not res < 1e-9:
            # lost the branch (e.g. a large trial step): restart from the two-link solution
            z[leg, 0], z[leg, 1] = initial_guess(th, ph, geo, tx_table, ty_table)
            res = legs_state_at(leg, th, ph, theta_d, phd, geo, tx_table, ty_table, com_local, z, zd, zdd_c, jz,
                                pos, jac, acc_c)
        if not res <= worst:
            worst = res
    return worst


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def mass_and_bias(qd, mass, inertia, crank_inertia, gravity, tau, jz, zdd_c, jac, acc_c, pos, mm, bias):
    """Mass matrix and right-hand side of ``M q'' = bias`` after :func:`legs_kinematics`.

    Parameters
    ----------
    qd : ndarray, shape (3,)
        Generalised velocities.
    mass, inertia : ndarray, shape (3,)
        Femur, tibia, foot masses (kg) and inertias about their COMs (kg m^2).
    crank_inertia : float
        Total crank-side inertia about the crank centre (kg m^2).
    gravity : float
        Gravitational acceleration magnitude (m/s^2), acting along -y.
    tau : ndarray, shape (2, 3)
        Joint torques along z of each leg (N m; muscles + friction), already known.
    jz, zdd_c, jac, acc_c, pos : ndarray
        Work arrays from :func:`legs_kinematics`.
    mm : ndarray, shape (3, 3)
        Output mass matrix.
    bias : ndarray, shape (3,)
        Output: ``V + G + D F + T`` without the crank-load torque (add it to ``bias[Q_THETA]``).
    """
    for i in range(3):
        bias[i] = 0.0
        for j in range(3):
            mm[i, j] = 0.0
    mm[Q_THETA, Q_THETA] = crank_inertia
    for leg in range(2):
        leg_mass_and_bias_into(leg, Q_PHI_R if leg == 0 else Q_PHI_L, mass, inertia, gravity, tau, jz, zdd_c, jac,
                               acc_c, mm, bias)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def leg_mass_and_bias_into(leg, ip, mass, inertia, gravity, tau, jz, zdd_c, jac, acc_c, mm, bias):
    """Add one leg's terms to the mass matrix ``mm`` and right-hand side ``bias`` of :func:`mass_and_bias`.

    ``ip`` is the index of this leg's pedal angle in q (2 right, 1 left). With ``mm``, ``bias`` zeroed, ``tau``
    zero and unit rates this gives the leg's own terms, which :mod:`cyclecli.model.tabulation` tabulates.
    """
    # generalised joint torques -> q
    for i in range(3):
        bias[Q_THETA] += jz[leg, i, 0] * tau[leg, i]
        bias[ip] += jz[leg, i, 1] * tau[leg, i]
    for s in range(3):
        row = _SEG_POINTS[s]
        # COM Jacobian with respect to q: non-zero columns theta (t) and this leg's pedal angle (p)
        jtx = jpx = jty = jpy = 0.0
        ac_x = acc_c[leg, row, 0]
        ac_y = acc_c[leg, row, 1]
        for i in range(3):
            jtx += jac[leg, row, 0, i] * jz[leg, i, 0]
            jpx += jac[leg, row, 0, i] * jz[leg, i, 1]
            jty += jac[leg, row, 1, i] * jz[leg, i, 0]
            jpy += jac[leg, row, 1, i] * jz[leg, i, 1]
            ac_x += jac[leg, row, 0, i] * zdd_c[leg, i]
            ac_y += jac[leg, row, 1, i] * zdd_c[leg, i]
        # angular Jacobian: femur (1, 0, 0), tibia (1, -1, 0), foot (1, -1, 1) in z
        w_t = jz[leg, 0, 0]
        w_p = jz[leg, 0, 1]
        alpha_c = zdd_c[leg, 0]
        if s >= 1:
            w_t -= jz[leg, 1, 0]
            w_p -= jz[leg, 1, 1]
            alpha_c -= zdd_c[leg, 1]
        if s == 2:
            w_t += jz[leg, 2, 0]
            w_p += jz[leg, 2, 1]
            alpha_c += zdd_c[leg, 2]
        m = mass[s]
        ii = inertia[s]
        gy = ac_y + gravity
        bias[Q_THETA] -= m * (jtx * ac_x + jty * gy) + ii * w_t * alpha_c
        bias[ip] -= m * (jpx * ac_x + jpy * gy) + ii * w_p * alpha_c
        mtt = m * (jtx * jtx + jty * jty) + ii * w_t * w_t
        mtp = m * (jtx * jpx + jty * jpy) + ii * w_t * w_p
        mpp = m * (jpx * jpx + jpy * jpy) + ii * w_p * w_p
        mm[Q_THETA, Q_THETA] += mtt
        mm[Q_THETA, ip] += mtp
        mm[ip, Q_THETA] += mtp
        mm[ip, ip] += mpp


@numba.njit(cache=True, nogil=True, error_model="numpy")
def mechanical_energy(qd, mass, inertia, crank_inertia, gravity, jz, jac, pos):
    """Kinetic and potential energy (J) after :func:`legs_kinematics`; potential zero at the crank centre."""
    kin = 0.5 * crank_inertia * qd[Q_THETA] * qd[Q_THETA]
    pot = 0.0
    for leg in range(2):
        ip = Q_PHI_R if leg == 0 else Q_PHI_L
        for s in range(3):
            row = _SEG_POINTS[s]
            v = np.zeros(2)
            for c in range(2):
                for i in range(3):
                    v[c] += jac[leg, row, c, i] * (jz[leg, i, 0] * qd[Q_THETA] + jz[leg, i, 1] * qd[ip])
            w = 0.0
            for i in range(3):
                w += _SEG_ANG[s][i] * (jz[leg, i, 0] * qd[Q_THETA] + jz[leg, i, 1] * qd[ip])
            kin += 0.5 * mass[s] * (v[0] * v[0] + v[1] * v[1]) + 0.5 * inertia[s] * w * w
            pot += mass[s] * gravity * pos[leg, row, 1]
    return kin, pot


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def solve3(mm, rhs, out):
    """Solve the symmetric positive-definite 3x3 system ``mm out = rhs`` (Cholesky, no allocation)."""
    l00 = math.sqrt(mm[0, 0])
    l10 = mm[1, 0] / l00
    l20 = mm[2, 0] / l00
    l11 = math.sqrt(mm[1, 1] - l10 * l10)
    l21 = (mm[2, 1] - l20 * l10) / l11
    l22 = math.sqrt(mm[2, 2] - l20 * l20 - l21 * l21)
    y0 = rhs[0] / l00
    y1 = (rhs[1] - l10 * y0) / l11
    y2 = (rhs[2] - l20 * y0 - l21 * y1) / l22
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pedal_force(leg, qdd, mass, inertia, gravity, tau, jz, zdd_c, jac, acc_c):
    """Force of the foot on the pedal at the spindle (global, N) from the leg's open-chain equations.

    Parameters
    ----------
    leg : int
        0 right, 1 left.
    qdd : ndarray, shape (3,)
        Generalised accelerations (from the equations of motion).
    mass, inertia, gravity, tau, jz, zdd_c, jac, acc_c
        As in :func:`mass_and_bias`.

    Returns
    -------
    (fx, fy) : floats

    Notes
    -----
    The leg is a chain fixed at the hip with the pedal's reaction ``-F`` acting on the foot at the spindle:
    ``sum_s [m_s J_s^T (a_s - g) + I_s w_s^T alpha_s] = tau - J_P^T F`` (3 equations, J with respect to z).
    The system is consistent (``-F`` is the loop's constraint force); it is solved in the least-squares
    sense, ``F = (J_P J_P^T)^-1 J_P (tau - lhs)``.
    """
    ip = Q_PHI_R if leg == 0 else Q_PHI_L
    # scalars, no arrays: this is called from the step loop, which is compiled without the allocating runtime
    zdd0 = jz[leg, 0, 0] * qdd[Q_THETA] + jz[leg, 0, 1] * qdd[ip] + zdd_c[leg, 0]
    zdd1 = jz[leg, 1, 0] * qdd[Q_THETA] + jz[leg, 1, 1] * qdd[ip] + zdd_c[leg, 1]
    zdd2 = jz[leg, 2, 0] * qdd[Q_THETA] + jz[leg, 2, 1] * qdd[ip] + zdd_c[leg, 2]
    e0 = tau[leg, 0]
    e1 = tau[leg, 1]
    e2 = tau[leg, 2]
    for s in range(3):
        row = _SEG_POINTS[s]
        ax_ = acc_c[leg, row, 0] + (jac[leg, row, 0, 0] * zdd0 + jac[leg, row, 0, 1] * zdd1
                                    + jac[leg, row, 0, 2] * zdd2)
        ay_ = acc_c[leg, row, 1] + gravity + (jac[leg, row, 1, 0] * zdd0 + jac[leg, row, 1, 1] * zdd1
                                              + jac[leg, row, 1, 2] * zdd2)
        # angular Jacobians (_SEG_ANG): femur (1, 0, 0), tibia (1, -1, 0), foot (1, -1, 1)
        g1 = -1.0 if s >= 1 else 0.0
        g2 = 1.0 if s == 2 else 0.0
        alpha = zdd0 + g1 * zdd1 + g2 * zdd2
        ia = inertia[s] * alpha
        e0 -= mass[s] * (jac[leg, row, 0, 0] * ax_ + jac[leg, row, 1, 0] * ay_) + ia
        e1 -= mass[s] * (jac[leg, row, 0, 1] * ax_ + jac[leg, row, 1, 1] * ay_) + g1 * ia
        e2 -= mass[s] * (jac[leg, row, 0, 2] * ax_ + jac[leg, row, 1, 2] * ay_) + g2 * ia
    # normal equations with J_P^T (3 x 2): (J_P J_P^T) F = J_P e
    a00 = 0.0
    a01 = 0.0
    a11 = 0.0
    b0 = 0.0
    b1 = 0.0
    for i in range(3):
        px = jac[leg, PEDAL, 0, i]
        py = jac[leg, PEDAL, 1, i]
        ei = e0 if i == 0 else (e1 if i == 1 else e2)
        a00 += px * px
        a01 += px * py
        a11 += py * py
        b0 += px * ei
        b1 += py * ei
    det = a00 * a11 - a01 * a01
    return (a11 * b0 - a01 * b1) / det, (-a01 * b0 + a00 * b1) / det


__all__ = ["FOOT_COM", "LOOP_TOLERANCE_M", "Workspace", "leg_mass_and_bias_into", "legs_kinematics", "mass_and_bias",
           "mechanical_energy", "pedal_force", "solve3"]


def _args(model):
    return model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local


def accelerations(model, q, qd, /, *, joint_torque_Nm=None, crank_torque_Nm=0.0, gravity_m_s2=9.80665,
                  workspace=None):
    """Generalised accelerations ``q''`` for given joint torques (convenience route, not the hot path).

    Parameters
    ----------
    model : BicycleRiderModel
    q, qd : array_like, shape (3,)
        (crank angle, left pedal angle, right pedal angle) in rad and their rates in rad/s.
    joint_torque_Nm : array_like, shape (2, 3), optional
        Torques along (hip flexion, knee flexion, ankle dorsiflexion) of the right and left leg (default 0).
    crank_torque_Nm : float
        External torque on the crank along theta (N m; pedaling direction positive).
    gravity_m_s2 : float
        Gravitational acceleration.
    workspace : Workspace, optional
        Reused work arrays (warm start of the loop solver).

    Returns
    -------
    qdd : ndarray, shape (3,)
    workspace : Workspace
    """
    ws = Workspace() if workspace is None else workspace
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if workspace is None:
        _init_guess(model, q, ws)
    tau = np.zeros((2, 3)) if joint_torque_Nm is None else np.asarray(joint_torque_Nm, dtype=float)
    res = legs_kinematics(q, qd, *_args(model), *ws.arrays())
    if res > LOOP_TOLERANCE_M:
        raise RuntimeError(f"closed loop not solved (residual {res:.2e} m)")
    mm = np.zeros((3, 3))
    bias = np.zeros(3)
    mass_and_bias(qd, model.mass_kg, model.inertia_kgm2, model.crank_inertia_kgm2, gravity_m_s2, tau, ws.jz,
                  ws.zdd_c, ws.jac, ws.acc_c, ws.pos, mm, bias)
    bias[0] += crank_torque_Nm
    qdd = np.zeros(3)
    solve3(mm, bias, qdd)
    return qdd, ws


def _init_guess(model, q, ws):
    for leg in range(2):
        theta = q[0] + (0.0 if leg == 0 else math.pi)
        ws.z[leg, 0], ws.z[leg, 1] = initial_guess(theta, q[PEDAL_INDEX[leg]], model.geo, model.knee.tx_table,
                                                   model.knee.ty_table)


def energy(model, q, qd, /, *, gravity_m_s2=9.80665, workspace=None):
    """Kinetic and potential energy (J) of the model's segments and crank (potential zero at the crank centre)."""
    ws = Workspace() if workspace is None else workspace
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if workspace is None:
        _init_guess(model, q, ws)
    legs_kinematics(q, qd, *_args(model), *ws.arrays())
    return mechanical_energy(qd, model.mass_kg, model.inertia_kgm2, model.crank_inertia_kgm2, gravity_m_s2,
                             ws.jz, ws.jac, ws.pos)


def mass_matrix(model, q, /, *, workspace=None):
    """Mass matrix M(q) (3x3)."""
    ws = Workspace() if workspace is None else workspace
    q = np.asarray(q, dtype=float)
    if workspace is None:
        _init_guess(model, q, ws)
    legs_kinematics(q, np.zeros(3), *_args(model), *ws.arrays())
    mm = np.zeros((3, 3))
    bias = np.zeros(3)
    mass_and_bias(np.zeros(3), model.mass_kg, model.inertia_kgm2, model.crank_inertia_kgm2, 0.0, np.zeros((2, 3)),
                  ws.jz, ws.zdd_c, ws.jac, ws.acc_c, ws.pos, mm, bias)
    return mm
