r"""History rows of a simulation and what is derived from them: the compiled row writer, the resampling of the
last revolution onto the crank-angle grid, and the per-revolution, tracked, work and energy summaries.

Columns of a history row: :data:`cyclecli.model.layout.REC_CORE`, then (full records) the muscle blocks
:data:`cyclecli.model.layout.MUS_BLOCKS` of 30 columns each.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.conventions import MUSCLE_NAMES, TRACKED_QUANTITIES, crank_torque
from cyclecli.model.crankload import crank_load_torque
from cyclecli.model.dynamics import legs_kinematics_q, pedal_force
from cyclecli.model.layout import (
    ACT0,
    ANKLE,
    FIBER0,
    HIP,
    KNEE,
    MUS_BLOCKS,
    MUS_FORCE,
    MUS_LMT,
    MUS_U,
    MUS_VM,
    MUS_VMT,
    N_MUS,
    NREC_CORE,
    PEDAL,
    Q_PHI_L,
    Q_PHI_R,
    Q_THETA,
    QD0,
    REC,
    REC_ACC,
    REC_CORE,
    REC_FORCE,
    REC_JOINT,
    REC_JOINT_D,
    REC_LOAD,
    REC_MUS_ACTIVATION,
    REC_MUS_EXCITATION,
    REC_MUS_FIBER_LENGTH,
    REC_MUS_FIBER_VELOCITY,
    REC_MUS_FORCE,
    REC_MUS_MT_LENGTH,
    REC_MUS_MT_VELOCITY,
    REC_POS,
    REC_QDD,
    REC_RESIDUAL,
    REC_T,
    REC_TAU_DAMP,
    REC_TAU_MUS,
    REC_VEL,
    REC_Y,
    SC,
    SC_BEARING,
    SC_GRAVITY,
    SC_LOAD_MODE,
    SC_OMEGA_MIN,
    SC_OMEGA_REF,
    SC_POWER,
    VEC_QDD,
)
from cyclecli.model.musculotendon.parameters import MP_THICKNESS
from cyclecli.model.rhs import passive_torques_into
from cyclecli.model.work import fiber_power_W, muscle_work_J, revolution_period_s

TRACKED_KEYS = ("pedal_force_x_N", "pedal_force_y_N", "pedal_angle_deg", "crank_torque_Nm", "ankle_moment_Nm",
                "knee_moment_Nm", "hip_moment_Nm")
"""Keys of the tracked quantities in ``last_revolution``, in ``TRACKED_QUANTITIES`` order."""
assert len(TRACKED_KEYS) == len(TRACKED_QUANTITIES)

_BLOCK_KEYS = {"force": "muscle_force_N", "fiber_length": "fiber_length_m", "fiber_velocity": "fiber_velocity_m_s",
               "activation": "activation", "excitation": "excitation", "mt_length": "mt_length_m",
               "mt_velocity": "mt_velocity_m_s"}


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def kinematics_for_record(y, res, mdl, wk):
    """Exact kinematics at ``y`` for :func:`record_row` after a tabulated right-hand side (which leaves the point
    kinematics unfilled), warm-started from the interpolated joint angles, and the passive joint torques at the
    exact joint angles and rates (so the record is consistent: recorded angles, passive torques and pedal forces
    from one geometry; the muscle torques keep the interpolated moment arms). Returns the loop residual.
    """
    geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs, mp, cp, gidx, tab, tgrid = mdl
    z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv = wk
    if tgrid.shape[0] == 0:
        return res
    res = legs_kinematics_q(y[Q_THETA], y[Q_PHI_L], y[Q_PHI_R], y[QD0 + Q_THETA], y[QD0 + Q_PHI_L],
                            y[QD0 + Q_PHI_R], geo, txt, tyt, com, z, zd, zdd_c, jz, pos, jac, acc_c)
    passive_torques_into(sc, z, zd, tau)
    for leg in range(2):
        for j in range(3):
            tau[leg, j] += tau_mus[leg, j]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def record_row(row, t, y, full, mdl, wk, res):
    """Write one history row from the work arrays of the right-hand side just evaluated at ``(t, y)``."""
    geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs, mp, cp, gidx, tab, tgrid = mdl
    z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv = wk
    qdd = vec[VEC_QDD]
    row[REC_T] = t
    for i in range(6):
        row[REC_Y + i] = y[i]
    for i in range(3):
        row[REC_QDD + i] = qdd[i]
    for leg in range(2):
        fx, fy = pedal_force(leg, qdd, mass, inertia, sc[SC_GRAVITY], tau, jz, zdd_c, jac, acc_c)
        row[REC_FORCE + 2 * leg] = fx
        row[REC_FORCE + 1 + 2 * leg] = fy
    # right leg points: pos, vel, acc of hip, knee, ankle, pedal
    zdd0 = jz[0, 0, 0] * qdd[Q_THETA] + jz[0, 0, 1] * qdd[Q_PHI_R] + zdd_c[0, 0]
    zdd1 = jz[0, 1, 0] * qdd[Q_THETA] + jz[0, 1, 1] * qdd[Q_PHI_R] + zdd_c[0, 1]
    zdd2 = jz[0, 2, 0] * qdd[Q_THETA] + jz[0, 2, 1] * qdd[Q_PHI_R] + zdd_c[0, 2]
    pts = (HIP, KNEE, ANKLE, PEDAL)
    for k in range(4):
        p = pts[k]
        for c in range(2):
            v = 0.0
            a = acc_c[0, p, c]
            for i in range(3):
                v += jac[0, p, c, i] * zd[0, i]
            a += jac[0, p, c, 0] * zdd0 + jac[0, p, c, 1] * zdd1 + jac[0, p, c, 2] * zdd2
            row[REC_POS + 2 * k + c] = pos[0, p, c]
            row[REC_VEL + 2 * k + c] = v
            row[REC_ACC + 2 * k + c] = a
    for j in range(3):
        row[REC_JOINT + j] = z[0, j]
        row[REC_JOINT_D + j] = zd[0, j]
        row[REC_TAU_MUS + j] = tau_mus[0, j]
        row[REC_TAU_DAMP + j] = tau[0, j] - tau_mus[0, j]
    row[REC_LOAD] = crank_load_torque(y[QD0], int(sc[SC_LOAD_MODE]), sc[SC_POWER], sc[SC_OMEGA_REF], sc[SC_OMEGA_MIN],
                                      sc[SC_BEARING])
    row[REC_RESIDUAL] = res
    if full:
        for i in range(N_MUS):
            row[REC_MUS_FORCE + i] = mus[MUS_FORCE, i]
            row[REC_MUS_FIBER_LENGTH + i] = y[FIBER0 + i]
            row[REC_MUS_FIBER_VELOCITY + i] = mus[MUS_VM, i]
            row[REC_MUS_ACTIVATION + i] = y[ACT0 + i]
            row[REC_MUS_EXCITATION + i] = mus[MUS_U, i]
            row[REC_MUS_MT_LENGTH + i] = mus[MUS_LMT, i]
            row[REC_MUS_MT_VELOCITY + i] = mus[MUS_VMT, i]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def resample_last_revolution(hist, n_rows, theta_start, n_grid, cols, out):
    """Linear interpolation of history columns ``cols`` at ``theta_start + 2 pi k / n_grid`` (k < n_grid).

    Returns False if the crank angle is not increasing over the last revolution (a stall).
    """
    j = 0
    for k in range(n_grid):
        th = theta_start + 2.0 * math.pi * k / n_grid
        while j < n_rows - 2 and hist[j + 1, REC_Y] < th:
            j += 1
        t0 = hist[j, REC_Y]
        t1 = hist[j + 1, REC_Y]
        if not t1 > t0 or th < t0 - 1e-12:
            return False
        s = (th - t0) / (t1 - t0)
        for c in range(cols.shape[0]):
            out[c, k] = (1.0 - s) * hist[j, cols[c]] + s * hist[j + 1, cols[c]]
    return True


def per_revolution(hist, theta0, revolutions, *, crank_length_m):
    """Mean cadence and mean crank power of each completed revolution (trapezoid in time).

    The crank power is what the rider delivers through both pedals (what a pedal or crank power meter
    measures): ``(T_R + T_L) omega`` with the crank torques of the two pedal forces (the left crank at
    ``theta + pi``). In a steady state it equals the brake power plus the bearing losses.
    """
    t, theta, omega = hist[:, REC_T], hist[:, REC["theta"]], hist[:, REC["theta_d"]]
    f_r = hist[:, REC["fx_R"]:REC["fy_R"] + 1]
    f_l = hist[:, REC["fx_L"]:REC["fy_L"] + 1]
    torque = (crank_torque(f_r, crank_angle_rad=theta, crank_length_m=crank_length_m)
              + crank_torque(f_l, crank_angle_rad=theta + math.pi, crank_length_m=crank_length_m))
    cad, powr = np.full(revolutions, np.nan), np.full(revolutions, np.nan)
    for r in range(revolutions):
        a, b = theta0 + 2 * math.pi * r, theta0 + 2 * math.pi * (r + 1)
        if theta.size < 2 or theta[-1] < b - 1e-9:
            break
        ta, tb = np.interp([a, b], theta, t)
        cad[r] = 60.0 / (tb - ta)
        sel = (t > ta) & (t < tb)
        ts = np.r_[ta, t[sel], tb]
        p = torque * omega
        ps = np.r_[np.interp(ta, t, p), p[sel], np.interp(tb, t, p)]
        powr[r] = np.sum(0.5 * (ps[1:] + ps[:-1]) * np.diff(ts)) / (tb - ta)
    return cad, powr


def grid_fiber_power_W(cm, tendon_force_N, fiber_length_m, fiber_velocity_m_s):
    """Fibre power (n_grid, 30) of the recorded tendon forces and fibre states (:func:`cyclecli.model.work`)."""
    return fiber_power_W(tendon_force_N, fiber_length_m, fiber_velocity_m_s,
                         thickness_m=np.asarray(cm.muscle_params)[:, MP_THICKNESS], curves=cm.hill_curves)


def last_revolution(cm, hist, theta_start, *, n_grid):
    """The last revolution of a full history on the crank-angle grid (``SimulationResult.last_revolution``), or
    None if the crank stalled in it.
    """
    cols = np.arange(hist.shape[1])
    out = np.empty((hist.shape[1], n_grid))
    if not resample_last_revolution(hist, hist.shape[0], theta_start, n_grid, cols, out):
        return None
    grid = {k: out[i] for i, k in enumerate(REC_CORE)}
    tracked, idr = tracked_from_grid(cm, grid, n_grid=n_grid)
    last = {"crank_angle_deg": np.arange(n_grid) * 360.0 / n_grid, **tracked}
    last["time_s"] = out[0] - out[0, 0]
    last["cadence_rpm"] = grid["theta_d"] * 60.0 / (2 * math.pi)
    last["hip_flexion_deg"] = np.degrees(grid["hip_R"])
    last["knee_flexion_deg"] = np.degrees(grid["knee_R"])
    last["ankle_dorsiflexion_deg"] = np.degrees(grid["ankle_R"])
    last["pedal_force_x_left_N"] = grid["fx_L"]
    last["pedal_force_y_left_N"] = grid["fy_L"]
    for b, block in enumerate(MUS_BLOCKS):
        last[_BLOCK_KEYS[block]] = out[NREC_CORE + b * N_MUS:NREC_CORE + (b + 1) * N_MUS].T
    # musculotendon power, positive when the muscle generates (shortens under tension)
    power = -last["muscle_force_N"] * last["mt_velocity_m_s"]
    last["muscle_power_W"] = power
    # fibre power and work over the revolution: the package's one rule (cyclecli.model.work), on the crank-angle
    # grid, so that simulate, the optimiser's batch path and the report give the same numbers
    last["fiber_power_W"] = grid_fiber_power_W(cm, last["muscle_force_N"], last["fiber_length_m"],
                                               last["fiber_velocity_m_s"])
    last["positive_work_J"], last["negative_work_J"] = muscle_work_J(
        last["fiber_power_W"], last["time_s"], period_s=revolution_period_s(last["time_s"]))
    last["muscle_names"] = tuple(f"{n}_r" for n in MUSCLE_NAMES) + tuple(f"{n}_l" for n in MUSCLE_NAMES)
    last["hip_force_N"] = idr.hip_force_N
    last["knee_force_N"] = idr.knee_force_N
    last["tau_mus_R"] = np.stack([grid["tau_mus_hip_R"], grid["tau_mus_knee_R"], grid["tau_mus_ankle_R"]], -1)
    last["tau_damp_R"] = np.stack([grid["tau_damp_hip_R"], grid["tau_damp_knee_R"], grid["tau_damp_ankle_R"]], -1)
    return last


def tracked_from_grid(cm, grid, *, n_grid):
    """The seven tracked quantities (right leg) from resampled core columns (dict name -> (n_grid,) array)."""
    from cyclecli.inverse.dynamics import leg_inverse_dynamics

    model = cm.model
    points = {}
    for p in ("hip", "knee", "ankle", "pedal"):
        points[p] = {k: np.stack([grid[f"{p}_{k}_x"], grid[f"{p}_{k}_y"]], axis=-1) for k in ("pos", "vel", "acc")}
    force = np.stack([grid["fx_R"], grid["fy_R"]], axis=-1)
    idr = leg_inverse_dynamics(points=points, pedal_force_xy_N=force, segments=model.segments,
                               gravity_m_s2=float(cm.sc[SC["gravity"]]))
    theta = grid["theta"]
    out = {
        "pedal_force_x_N": force[:, 0],
        "pedal_force_y_N": force[:, 1],
        "pedal_angle_deg": np.degrees(grid["phi_R"]),
        "crank_torque_Nm": crank_torque(force, crank_angle_rad=theta, crank_length_m=model.crank_length_m),
        "ankle_moment_Nm": idr.ankle_moment_Nm,
        "knee_moment_Nm": idr.knee_moment_Nm,
        "hip_moment_Nm": idr.hip_moment_Nm,
    }
    return out, idr


def last_revolution_energy(cm, grid, /):
    """Change of the system kinetic energy and the brake work over the last revolution, from its resampled rows.

    ``grid`` holds the core columns at crank angles ``theta_start + 2 pi k / n`` (k < n; linear interpolation of
    the integrator's rows). The exact kinetic energy ``1/2 q'^T M(q) q'``
    (:func:`~cyclecli.model.dynamics.mechanical_energy`, the same as
    :func:`~cyclecli.model.energetics.revolution_energetics`) is evaluated at the revolution's start (row 0) and
    at its end, 360 deg later, which is not a grid row: there it is extrapolated quadratically in crank angle from
    the last three rows (the period is extrapolated linearly, as the mean cadence). The brake work is the
    trapezoid in time of ``-tau_load theta'`` over the rows, closed to the extrapolated end. Measured against
    ``revolution_energetics`` of the full simulation in ``tests/test_model_energetics.py``.

    Returns
    -------
    tuple of float
        ``(delta_kinetic_energy_J, brake_work_J)``.
    """
    from cyclecli.model import dynamics as D

    n = grid["t_s"].size
    ws = D.Workspace()
    crank_inertia = float(cm.sc[SC["crank_inertia"]])
    gravity = float(cm.sc[SC["gravity"]])
    kin = {}
    for k in (0, n - 3, n - 2, n - 1):
        q = np.array([grid["theta"][k], grid["phi_L"][k], grid["phi_R"][k]])
        qd = np.array([grid["theta_d"][k], grid["phi_L_d"][k], grid["phi_R_d"][k]])
        D._init_guess(cm.model, q, ws)
        res = D.legs_kinematics(q, qd, cm.geo, cm.tx_table, cm.ty_table, cm.com_local, *ws.arrays())
        if not res < 1e-6:
            return math.nan, math.nan
        kin[k], _ = D.mechanical_energy(qd, cm.mass, cm.inertia, crank_inertia, gravity, ws.jz, ws.jac, ws.pos)
    kin_end = 3.0 * kin[n - 1] - 3.0 * kin[n - 2] + kin[n - 3]
    t = grid["t_s"]
    p = -grid["load_torque"] * grid["theta_d"]
    t_all = np.r_[t, 2.0 * t[-1] - t[-2]]
    p_all = np.r_[p, 2.0 * p[-1] - p[-2]]
    brake = float(np.sum(0.5 * (p_all[1:] + p_all[:-1]) * np.diff(t_all)))
    return float(kin_end - kin[0]), brake
