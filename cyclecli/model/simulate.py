r"""Forward simulation of the bicycle-rider model: the compiled hot path, `simulate` and `simulate_batch`.

State vector (one documented layout, :class:`StateLayout`), 66 entries::

    y = [theta, phi_L, phi_R,            q   (rad): crank angle (0 at TDC of the right crank, clockwise +),
                                                      left and right pedal angles (toe-up +)
         theta', phi_L', phi_R',         q'  (rad/s)
         l_M[0..29],                     fibre lengths (m): right leg muscles 0..14, left leg 15..29
         a[0..29]]                       activations

The right-hand side :func:`_rhs` is one numba function over plain arrays with preallocated work arrays: loop
closure (:mod:`~cyclecli.model.kinematics`), musculotendon lengths and moment arms (polynomials of
:mod:`~cyclecli.model.musclegeometry`), tendon forces and fibre velocities (:mod:`~cyclecli.model.musculotendon`,
NH98 eq. 1), activation dynamics (:mod:`~cyclecli.model.activation`, eq. 2), block excitations
(:mod:`~cyclecli.model.excitation`), the equations of motion (:mod:`~cyclecli.model.dynamics`, eq. 3) and the
crank load (:mod:`~cyclecli.model.crankload`).

Integrators (:class:`cyclecli.model.model.Integrator`):

* ``rk4`` (default): classical fixed-step Runge-Kutta at 1 ms. Each step is shortened to end on the next
  excitation edge, all its stages see the block it started in (u evaluated mid-block, never on an edge), and a
  fibre that crossed its hard stop is projected back onto it, so the jumps of the block excitations cost no
  accuracy. Measured (``bench/integrator_accuracy.py``) against Radau (rtol 1e-8): 0.01 % of each tracked
  quantity's RMS at 1 ms on the test and example patterns, at most 0.44 % over 17 random patterns around the
  example; the error falls 4.6-16 fold per halving of the step. The fibres are stiff (``d l_M'/d l_M`` down to
  -2200 1/s), which caps RK4 at about 1.25 ms (stability) and makes 1.5 ms inaccurate (up to 4.8 %).
* ``etdrk4``, ``ros2`` (experimental, :mod:`cyclecli.model.experimental`, compiled only when selected):
  exponential time differencing RK4 (no better than RK4 at 1 ms, up to 7.9 % at 2 ms) and the linearly implicit
  Rosenbrock ROS2 (stable at large steps, 5 % error at 1 ms).
* ``radau``: scipy ``solve_ivp(method="Radau")`` at tight tolerance on the same compiled right-hand side: the
  reference integrator.

References
----------
Cox SM, Matthews PC (2002) Exponential time differencing for stiff systems. J Comput Phys 176:430-455.
Verwer JG, Spee EJ, Blom JG, Hundsdorfer W (1999) A second-order Rosenbrock method applied to photochemical
dispersion problems. SIAM J Sci Comput 20:1456-1480.
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import logging
import math
import time

import numba
import numpy as np

from cyclecli.conventions import GRAVITY_M_S2, MUSCLE_NAMES, TRACKED_QUANTITIES, crank_torque
from cyclecli.model.activation import activation_rate_scalar
from cyclecli.model.crankload import MODE_CODES, crank_load_torque, rpm_to_rad_s
from cyclecli.model.dynamics import legs_kinematics_q, mass_and_bias, pedal_force, solve3
from cyclecli.model.excitation import ExcitationPattern, excitations_at, muscle_group_index
from cyclecli.model.kinematics import ANKLE, HIP, KNEE, N_POINTS, PEDAL, initial_guess
from cyclecli.model.musclegeometry import horner_codes, load_muscle_geometry, mtu_length_and_moment_arms_into
from cyclecli.model.musculotendon.data import MuscleSet, model_curve_parameters
from cyclecli.model.musculotendon.equilibrium import equilibrium_fiber_lengths
from cyclecli.model.musculotendon.experimental import tendon_force_fiber_velocity_and_stiffness_one
from cyclecli.model.musculotendon.kernels import project_onto_hard_stop
from cyclecli.model.musculotendon.parameters import MP_THICKNESS, pack_muscle_parameters
from cyclecli.model.musculotendon.simd import tendon_forces_and_fiber_velocities_into
from cyclecli.model.tabulation import (
    DEFAULT_GRID,
    NV,
    Geometry,
    build_leg_table,
    interpolate_legs,
    tabulated_kinematics,
    tabulated_mass_and_bias,
)
from cyclecli.model.work import fiber_power_W, muscle_work_J, revolution_period_s

logger = logging.getLogger(__name__)

N_MUS_LEG = 15
N_MUS = 2 * N_MUS_LEG
N_STATE = 6 + 2 * N_MUS


class StateLayout:
    """Slices of the state vector (see the module docstring)."""

    q = slice(0, 3)
    qd = slice(3, 6)
    fiber_length = slice(6, 6 + N_MUS)
    activation = slice(6 + N_MUS, 6 + 2 * N_MUS)
    size = N_STATE


# scalar parameter array layout
_SC = ("crank_inertia", "gravity", "damp_hip", "damp_knee", "damp_ankle", "bearing", "load_mode", "power",
       "omega_ref", "omega_min", "tau_act", "tau_deact", "muscles_on", "scale", "ramp_rad", "k_hip", "k_knee",
       "k_ankle", "z0_hip", "z0_knee", "z0_ankle", "knee_ext_limit", "knee_ext_k",
       "ankle_min", "ankle_max", "ankle_k")
"""Layout of the scalar parameter array. ``k_*`` (N m/rad) and ``z0_*`` (rad): optional linear joint springs
``tau = -k (z - z0)``, zero in the shipped model; they make the passive mechanics a bounded conservative system
for the energy test."""
SC = {k: i for i, k in enumerate(_SC)}

# recorded columns per step (core); muscle columns follow when requested
REC_CORE = (
    ["t_s", "theta", "phi_L", "phi_R", "theta_d", "phi_L_d", "phi_R_d", "theta_dd", "phi_L_dd", "phi_R_dd",
     "fx_R", "fy_R", "fx_L", "fy_L"]
    + [f"{p}_{k}_{c}" for k in ("pos", "vel", "acc") for p in ("hip", "knee", "ankle", "pedal") for c in "xy"]
    + ["hip_R", "knee_R", "ankle_R", "hip_d_R", "knee_d_R", "ankle_d_R", "tau_mus_hip_R", "tau_mus_knee_R",
       "tau_mus_ankle_R", "tau_damp_hip_R", "tau_damp_knee_R", "tau_damp_ankle_R", "load_torque", "residual"]
)
NREC_CORE = len(REC_CORE)
REC = {k: i for i, k in enumerate(REC_CORE)}
MUS_BLOCKS = ("force", "fiber_length", "fiber_velocity", "activation", "excitation", "mt_length", "mt_velocity")
NREC_FULL = NREC_CORE + len(MUS_BLOCKS) * N_MUS

STATUS_OK, STATUS_STALLED, STATUS_FAILED = 0, 1, 2

MAX_CRANK_SPEED_RAD_S = 40.0
"""Crank speed (382 rpm) beyond which a run is declared failed (a numerical blow-up, not pedaling)."""
MAX_PEDAL_SPEED_RAD_S = 150.0
"""Pedal angular speed beyond which a run is declared failed."""
MAX_ANKLE_ANGLE_RAD = math.radians(80.0)
"""Ankle angle beyond which a run is declared failed (the foot has turned over the pedal)."""
STATUS_NAMES = {STATUS_OK: "ok", STATUS_STALLED: "stalled", STATUS_FAILED: "failed"}


@dataclasses.dataclass(frozen=True, eq=False)
class CompiledModel:
    """All arrays the compiled right-hand side reads (built once per model by :func:`compile_model`).

    Attributes
    ----------
    geo, tx_table, ty_table, com_local, mass, inertia : ndarray
        Skeleton (see :mod:`cyclecli.model.dynamics`).
    sc : ndarray
        Scalar parameters (layout ``SC``).
    exponents, coefficients : ndarray
        Musculotendon length polynomials.
    horner_codes : ndarray of int8
        :func:`~cyclecli.model.musclegeometry.horner_codes` of the exponents (what the hot path reads).
    muscle_params : ndarray, shape (30, 4)
        Packed Hill parameters of both legs.
    curve_params : ndarray
        Packed Hill curve constants.
    group_index : ndarray of int64, shape (15,)
        Excitation group of each muscle.
    table_nodes, table_grid : ndarray
        Tabulated leg geometry (:class:`~cyclecli.model.tabulation.LegTable`); empty arrays for the exact path.
    geometry : Geometry
        How the right-hand side evaluates the leg geometry.
    muscles : MuscleSet
    model : BicycleRiderModel
    hill_curves : HillCurves
        The curves packed in ``curve_params`` (for the fibre power of :mod:`cyclecli.model.work`).
    """

    geo: np.ndarray
    tx_table: np.ndarray
    ty_table: np.ndarray
    com_local: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    sc: np.ndarray
    exponents: np.ndarray
    coefficients: np.ndarray
    horner_codes: np.ndarray
    muscle_params: np.ndarray
    curve_params: np.ndarray
    group_index: np.ndarray
    table_nodes: np.ndarray
    table_grid: np.ndarray
    geometry: Geometry
    muscles: object
    model: object
    hill_curves: object = None

    def args(self, *, exact=False):
        """Positional arguments of the compiled functions (the Horner codes in place of the exponents); with
        ``exact`` the empty table, so that the right-hand side uses the exact geometry.
        """
        tab = (_NO_TABLE, _NO_GRID) if exact else (self.table_nodes, self.table_grid)
        return (self.geo, self.tx_table, self.ty_table, self.com_local, self.mass, self.inertia, self.sc,
                self.horner_codes, self.coefficients, self.muscle_params, self.curve_params, self.group_index, *tab)


_NO_TABLE = np.zeros((1, 1, 4, NV))
_NO_GRID = np.zeros(0)


_COMPILED_CACHE: dict = {}


def compile_model(model, /, *, muscles_on=True, gravity_m_s2=GRAVITY_M_S2, ramp_deg=0.0,
                  geometry=Geometry.TABULATED, table_grid=DEFAULT_GRID) -> CompiledModel:
    """Pack a :class:`~cyclecli.model.model.BicycleRiderModel` into the arrays of the compiled hot path.

    Parameters
    ----------
    model : BicycleRiderModel
    muscles_on : bool
        False switches all musculotendon forces off (passive mechanics tests).
    gravity_m_s2 : float
        Gravitational acceleration (0 for gravity-free tests).
    ramp_deg : float
        Width of the excitation edge ramp (deg); 0 = sharp blocks as in NH98.
    geometry : Geometry
        ``TABULATED`` (default): the leg geometry is tabulated once here (:mod:`~cyclecli.model.tabulation`)
        and interpolated in the right-hand side; ``EXACT``: loop closure and polynomials at every evaluation.
    table_grid : TableGrid
        Grid of the table.
    """
    geometry = Geometry(geometry)
    key = (id(model), muscles_on, gravity_m_s2, ramp_deg, geometry, table_grid)
    hit = _COMPILED_CACHE.get(key)
    if hit is not None and hit.model is model:
        return hit
    t = model.tables
    if muscles_on:
        muscles = MuscleSet.from_parameter_set(t.muscles.parameter_set, geometry_scale=t.rider.geometry_scale,
                                               path=model.muscle_file)
        mgeo = load_muscle_geometry(model.muscle_file)
        exponents, coefficients = mgeo.exponents, mgeo.coefficients
        mp15 = pack_muscle_parameters(peak_isometric_force_N=muscles.peak_isometric_force_N,
                                      optimal_fiber_length_m=muscles.optimal_fiber_length_m,
                                      tendon_slack_length_m=muscles.tendon_slack_length_m,
                                      pennation_at_optimal_rad=muscles.pennation_at_optimal_rad)
        groups = muscles.groups
    else:  # passive mechanics: no muscle data needed
        muscles = None
        exponents = np.full((N_MUS_LEG, 1, 3), -1, dtype=np.int64)
        coefficients = np.zeros((N_MUS_LEG, 1))
        mp15 = np.ones((N_MUS_LEG, 4))
        from cyclecli.conventions import MUSCLE_GROUPS as groups
    mp = np.ascontiguousarray(np.vstack([mp15, mp15]))
    # curve constants from the model data and config (not the literature defaults): a changed v_max, damping or
    # curve knot in the data file changes the simulation
    hill_curves, curves = model_curve_parameters(model.muscle_file, curve_set=t.muscles.muscle_curves,
                                                 muscles_on=muscles_on)
    sc = np.zeros(len(_SC))
    c, f = t.crank_load, t.friction
    sc[SC["crank_inertia"]] = model.crank_inertia_kgm2
    sc[SC["gravity"]] = gravity_m_s2
    sc[SC["damp_hip"]] = f.hip_damping_Nms_per_rad
    sc[SC["damp_knee"]] = f.knee_damping_Nms_per_rad
    sc[SC["damp_ankle"]] = f.ankle_damping_Nms_per_rad
    sc[SC["bearing"]] = c.bearing_damping_Nms_per_rad
    sc[SC["load_mode"]] = MODE_CODES[c.mode.value]
    sc[SC["power"]] = c.target_power_W
    sc[SC["omega_ref"]] = rpm_to_rad_s(c.reference_cadence_rpm)
    sc[SC["omega_min"]] = rpm_to_rad_s(c.min_cadence_rpm)
    sc[SC["tau_act"]] = t.activation.tau_act_s
    sc[SC["tau_deact"]] = t.activation.tau_deact_s
    sc[SC["muscles_on"]] = 1.0 if muscles_on else 0.0
    sc[SC["scale"]] = t.rider.geometry_scale
    sc[SC["ramp_rad"]] = math.radians(ramp_deg)
    jl = t.joint_limits
    sc[SC["knee_ext_limit"]] = math.radians(jl.knee_extension_limit_deg)
    sc[SC["knee_ext_k"]] = jl.knee_extension_stiffness_Nm_per_rad2
    sc[SC["ankle_min"]] = math.radians(jl.ankle_plantarflexion_limit_deg)
    sc[SC["ankle_max"]] = math.radians(jl.ankle_dorsiflexion_limit_deg)
    sc[SC["ankle_k"]] = jl.ankle_stiffness_Nm_per_rad2
    hcodes = horner_codes(np.ascontiguousarray(exponents))
    coefficients = np.ascontiguousarray(coefficients)
    nodes, grid = _NO_TABLE, _NO_GRID
    if geometry is Geometry.TABULATED:
        try:
            table = build_leg_table((model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local,
                                     model.mass_kg, model.inertia_kgm2, sc, hcodes, coefficients), grid=table_grid)
            nodes, grid = table.nodes, table.grid
        except ValueError as exc:  # a rider whose leg cannot reach over the table's range: exact geometry
            logger.warning("leg geometry not tabulated (%s); using the exact routines", exc)
            geometry = Geometry.EXACT
    cm = CompiledModel(geo=model.geo, tx_table=model.knee.tx_table, ty_table=model.knee.ty_table,
                       com_local=model.com_local, mass=model.mass_kg, inertia=model.inertia_kgm2, sc=sc,
                       exponents=np.ascontiguousarray(exponents), coefficients=coefficients, horner_codes=hcodes,
                       muscle_params=np.asfortranarray(mp),  # columns contiguous: the muscle loop vectorises
                       curve_params=curves, group_index=muscle_group_index(groups), table_nodes=nodes,
                       table_grid=grid, geometry=geometry, muscles=muscles, model=model, hill_curves=hill_curves)
    if len(_COMPILED_CACHE) > 16:
        _COMPILED_CACHE.clear()
    _COMPILED_CACHE[key] = cm
    return cm


# ----------------------------------------------------------------------------------------------------------
# compiled hot path
# ----------------------------------------------------------------------------------------------------------

def _new_work():
    """Work arrays of one simulation (allocated once per simulation, reused by every right-hand side call).

    Plain numpy, not compiled: allocation in a compiled function costs compile time (one specialisation of
    ``np.zeros`` per array rank) and nothing at run time.
    """
    z = np.zeros((2, 3))
    zd = np.zeros((2, 3))
    zdd_c = np.zeros((2, 3))
    jz = np.zeros((2, 3, 2))
    pos = np.zeros((2, N_POINTS, 2))
    jac = np.zeros((2, N_POINTS, 2, 3))
    acc_c = np.zeros((2, N_POINTS, 2))
    mus = np.zeros((9, N_MUS))  # rows: lmt, vmt, force, vm, u, dvdl, dvdlmt, spare, spare
    ma = np.zeros((2, N_MUS_LEG, 3))
    tau = np.zeros((2, 3))
    tau_mus = np.zeros((2, 3))
    mm = np.zeros((3, 3))
    vec = np.zeros((3, 3))  # rows: bias, qdd, spare
    tv = np.zeros((2, NV))  # interpolated leg table values
    return z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _passive_torques_into(sc, z, zd, tau):
    """Joint damping, optional linear springs and the passive joint stops of both legs into ``tau`` (N m)."""
    for leg in range(2):
        tau[leg, 0] = -sc[2] * zd[leg, 0]
        tau[leg, 1] = -sc[3] * zd[leg, 1]
        tau[leg, 2] = -sc[4] * zd[leg, 2]
        for j in range(3):
            tau[leg, j] -= sc[15 + j] * (z[leg, j] - sc[18 + j])
        # passive knee-extension stop (ligaments, posterior capsule): one-sided quadratic spring
        d = sc[21] - z[leg, 1]
        if d > 0.0:
            tau[leg, 1] += sc[22] * d * d
        # passive ankle stops at the ends of the range of motion
        d = sc[23] - z[leg, 2]
        if d > 0.0:
            tau[leg, 2] += sc[25] * d * d
        d = z[leg, 2] - sc[24]
        if d > 0.0:
            tau[leg, 2] -= sc[25] * d * d


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _rhs(y, dy, stiff, fresh_u, exc, clamp, geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs, mp, cp, gidx,
         tab, tgrid, z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv):
    """dy/dt of the 66-state model; with ``stiff`` also the diagonal fibre Jacobian in ``mus[5]``.

    ``fresh_u`` requests the excitations; otherwise those of the previous call are reused when the crank angle
    is clamped to one block (the later stages of a fixed step).

    The excitations are evaluated at the crank angle clamped to ``[clamp[0], clamp[1]]``: the fixed-step
    integrators keep each step between two excitation edges and clamp so that no stage sees the next block.

    With a table (``tgrid`` not empty) the leg geometry is interpolated (:mod:`~cyclecli.model.tabulation`);
    then ``pos``, ``jac``, ``acc_c`` and ``zdd_c`` are not filled (:func:`_record` needs the exact kinematics).

    Returns the largest loop residual (m); NaN or > 1e-9 means the configuration is not reachable.
    """
    qd = y[3:6]
    tabbed = tgrid.shape[0] > 0 and interpolate_legs(tab, tgrid, y[0], y[2], y[1], tv)
    if tabbed:
        res = 0.0
        tabulated_kinematics(tv, y[3], y[4], y[5], z, zd, jz)
    else:
        res = legs_kinematics_q(y[0], y[1], y[2], y[3], y[4], y[5], geo, txt, tyt, com, z, zd, zdd_c, jz, pos, jac,
                                acc_c)
    for leg in range(2):
        for j in range(3):
            tau_mus[leg, j] = 0.0
    _passive_torques_into(sc, z, zd, tau)
    if sc[12] > 0.5:
        # no array views below (each costs an atomic reference count increment and decrement)
        for leg in range(2):
            o = leg * N_MUS_LEG
            if tabbed:
                for m in range(N_MUS_LEG):
                    mus[0, o + m] = tv[leg, 20 + m]
                    for j in range(3):
                        ma[leg, m, j] = tv[leg, 35 + 3 * m + j]
            else:
                mtu_length_and_moment_arms_into(hcodes, coefs, sc[13], z[leg, 0], z[leg, 1], z[leg, 2], mus, 0, o, ma,
                                                leg)
            for m in range(N_MUS_LEG):
                mus[1, o + m] = -(ma[leg, m, 0] * zd[leg, 0] + ma[leg, m, 1] * zd[leg, 1]
                                  + ma[leg, m, 2] * zd[leg, 2])
        if stiff:
            for i in range(N_MUS):
                f, v, dv_dl, dv_dlmt = tendon_force_fiber_velocity_and_stiffness_one(
                    mus[0, i], y[6 + i], y[6 + N_MUS + i], mp[i, 0], mp[i, 1], mp[i, 2], mp[i, 3], cp)
                mus[5, i] = dv_dl
                mus[6, i] = dv_dlmt
                mus[2, i] = f
                mus[3, i] = v
        else:
            tendon_forces_and_fiber_velocities_into(N_MUS, mus, 0, 0, y, 6, 6 + N_MUS, mp, cp, mus, 2, 3)
        for leg in range(2):
            o = leg * N_MUS_LEG
            for m in range(N_MUS_LEG):
                f = mus[2, o + m]
                for j in range(3):
                    tau_mus[leg, j] += ma[leg, m, j] * f
            for j in range(3):
                tau[leg, j] += tau_mus[leg, j]
        # the fixed-step integrators keep each step within one block (clamp finite, sharp blocks): u is then
        # constant over the step and computed at its first evaluation only, mid-block, never on an edge, where
        # rounding of the angle (and of theta + pi for the left leg) could select the neighbouring block
        in_block = clamp[0] > -1e300 and sc[14] <= 0.0
        if fresh_u or not in_block:
            th_u = 0.5 * (clamp[0] + clamp[1]) if in_block else y[0]
            excitations_at(th_u, exc[0], exc[1], exc[2], gidx, mus[4], sc[14])
        for i in range(N_MUS):
            dy[6 + N_MUS + i] = activation_rate_scalar(mus[4, i], y[6 + N_MUS + i], sc[10], sc[11])
            dy[6 + i] = mus[3, i]
    else:
        for i in range(2 * N_MUS):
            dy[6 + i] = 0.0
        for i in range(N_MUS):
            mus[2, i] = 0.0
            mus[5, i] = 0.0
    bias = vec[0]
    qdd = vec[1]
    if tabbed:
        tabulated_mass_and_bias(tv, qd, sc[0], sc[1], tau, jz, mm, bias)
    else:
        mass_and_bias(qd, mass, inertia, sc[0], sc[1], tau, jz, zdd_c, jac, acc_c, pos, mm, bias)
    bias[0] += crank_load_torque(qd[0], int(sc[6]), sc[7], sc[8], sc[9], sc[5])
    solve3(mm, bias, qdd)
    for i in range(3):
        dy[i] = qd[i]
        dy[3 + i] = qdd[i]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _kinematics_for_record(y, res, geo, txt, tyt, com, tgrid, sc, z, zd, zdd_c, jz, pos, jac, acc_c, tau, tau_mus):
    """Exact kinematics at ``y`` for :func:`_record` after a tabulated right-hand side (which leaves the point
    kinematics unfilled), warm-started from the interpolated joint angles, and the passive joint torques at the
    exact joint angles and rates (so the record is consistent: recorded angles, passive torques and pedal forces
    from one geometry; the muscle torques keep the interpolated moment arms). Returns the loop residual.
    """
    if tgrid.shape[0] == 0:
        return res
    res = legs_kinematics_q(y[0], y[1], y[2], y[3], y[4], y[5], geo, txt, tyt, com, z, zd, zdd_c, jz, pos, jac,
                            acc_c)
    _passive_torques_into(sc, z, zd, tau)
    for leg in range(2):
        for j in range(3):
            tau[leg, j] += tau_mus[leg, j]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _record(row, t, y, full, sc, mass, inertia, z, zd, zdd_c, jz, pos, jac, acc_c, mus, tau, tau_mus, vec, res):
    """Write one history row from the work arrays of the right-hand side just evaluated at ``(t, y)``."""
    qdd = vec[1]
    row[0] = t
    for i in range(6):
        row[1 + i] = y[i]
    for i in range(3):
        row[7 + i] = qdd[i]
    for leg in range(2):
        fx, fy = pedal_force(leg, qdd, mass, inertia, sc[1], tau, jz, zdd_c, jac, acc_c)
        row[10 + 2 * leg] = fx
        row[11 + 2 * leg] = fy
    # right leg points: pos, vel, acc of hip, knee, ankle, pedal
    zdd0 = jz[0, 0, 0] * qdd[0] + jz[0, 0, 1] * qdd[2] + zdd_c[0, 0]
    zdd1 = jz[0, 1, 0] * qdd[0] + jz[0, 1, 1] * qdd[2] + zdd_c[0, 1]
    zdd2 = jz[0, 2, 0] * qdd[0] + jz[0, 2, 1] * qdd[2] + zdd_c[0, 2]
    pts = (HIP, KNEE, ANKLE, PEDAL)
    for k in range(4):
        p = pts[k]
        for c in range(2):
            v = 0.0
            a = acc_c[0, p, c]
            for i in range(3):
                v += jac[0, p, c, i] * zd[0, i]
            a += jac[0, p, c, 0] * zdd0 + jac[0, p, c, 1] * zdd1 + jac[0, p, c, 2] * zdd2
            row[14 + 2 * k + c] = pos[0, p, c]
            row[22 + 2 * k + c] = v
            row[30 + 2 * k + c] = a
    for j in range(3):
        row[38 + j] = z[0, j]
        row[41 + j] = zd[0, j]
        row[44 + j] = tau_mus[0, j]
        row[47 + j] = tau[0, j] - tau_mus[0, j]
    row[50] = crank_load_torque(y[3], int(sc[6]), sc[7], sc[8], sc[9], sc[5])
    row[51] = res
    if full:
        o = NREC_CORE
        for i in range(N_MUS):
            row[o + i] = mus[2, i]
            row[o + N_MUS + i] = y[6 + i]
            row[o + 2 * N_MUS + i] = mus[3, i]
            row[o + 3 * N_MUS + i] = y[6 + N_MUS + i]
            row[o + 4 * N_MUS + i] = mus[4, i]
            row[o + 5 * N_MUS + i] = mus[0, i]
            row[o + 6 * N_MUS + i] = mus[1, i]


def _integrate(y0, exc, edges, h, theta_end, t_max, hist, full, rec_from, geo, txt, tyt, com, mass, inertia, sc,
               hcodes, coefs, mp, cp, gidx, tab, tgrid):
    """Fixed-step RK4 integration from ``y0`` until the crank angle reaches ``theta_end``.

    Parameters
    ----------
    edges : ndarray, shape (k,)
        Sorted right-crank angles in [0, 2 pi) where an excitation jumps (:meth:`ExcitationPattern.edges_rad`).
        Steps are shortened to end on the next edge (predicted from the crank velocity and acceleration), and
        all stages of a step see the excitations of the block the step started in, so the discontinuities of
        u cost no accuracy.
    hist : ndarray, shape (n_max, n_cols)
        History rows (one per step start and one at the end).
    rec_from : float
        Record only steps whose crank angle is at least this (rad); ``-inf`` records every step.

    Returns
    -------
    (n_rows, status) : ints

    Notes
    -----
    The experimental integrators (ROS2, ETDRK4) live in :mod:`cyclecli.model.experimental` and are compiled
    only when selected, so the default path compiles one step loop with two right-hand side call sites. This
    function allocates (numpy) and calls the compiled step loop, which releases the GIL.
    """
    z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv = _new_work()
    _initial_guesses(y0, geo, txt, tyt, z)
    n = y0.shape[0]
    y = np.array(y0, dtype=np.float64)
    stages = np.empty((5, n))  # rows: k1 .. k4, stage state
    clamp = np.empty(2)
    return _integrate_steps(y, stages, clamp, z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec,
                            tv, exc, edges, h, theta_end, t_max, hist, full, rec_from, geo, txt, tyt, com, mass,
                            inertia, sc, hcodes, coefs, mp, cp, gidx, tab, tgrid)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _initial_guesses(y0, geo, txt, tyt, z):
    """Two-link starting points of both loop solvers at the state ``y0`` (written into ``z[leg, :2]``)."""
    for leg in range(2):
        theta = y0[0] + (0.0 if leg == 0 else math.pi)
        ip = 2 if leg == 0 else 1
        z[leg, 0], z[leg, 1] = initial_guess(theta, y0[ip], geo, txt, tyt)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _block_window(theta, edges, clamp):
    """Write into ``clamp`` the excitation edges (absolute crank angles) before and after ``theta``."""
    n_edges = edges.shape[0]
    if n_edges == 0:
        clamp[0] = -np.inf
        clamp[1] = np.inf
        return
    two_pi = 2.0 * math.pi
    base = two_pi * math.floor(theta / two_pi)
    tm = theta - base
    j = 0
    while j < n_edges and edges[j] <= tm + 1e-7:
        j += 1
    e_next = edges[j] if j < n_edges else edges[0] + two_pi
    e_prev = edges[j - 1] if j > 0 else edges[n_edges - 1] - two_pi
    clamp[0] = base + e_prev
    clamp[1] = base + e_next


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _state_status(res, y, z, vec):
    """STATUS_FAILED for an unclosable loop, a non-finite acceleration or a blow-up; else STATUS_OK."""
    if not res < 1e-9 or not math.isfinite(vec[1, 0] + vec[1, 1] + vec[1, 2]):
        return STATUS_FAILED
    if abs(y[3]) > MAX_CRANK_SPEED_RAD_S or abs(y[4]) > MAX_PEDAL_SPEED_RAD_S or abs(y[5]) > MAX_PEDAL_SPEED_RAD_S:
        return STATUS_FAILED  # numerical blow-up: no rider pedals like this
    if abs(z[0, 2]) > MAX_ANKLE_ANGLE_RAD or abs(z[1, 2]) > MAX_ANKLE_ANGLE_RAD:
        return STATUS_FAILED  # the foot turned over the pedal
    return STATUS_OK


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _edge_step(h, theta, omega, alpha, clamp, n_edges):
    """The step: ``h``, shortened to end on the next excitation edge ``clamp[1]`` if it comes within the step
    (predicted from the crank speed ``omega`` and acceleration ``alpha``).
    """
    if n_edges == 0:
        return h
    dth = clamp[1] - theta
    if omega > 0.0 and omega * h + 0.5 * alpha * h * h > dth:
        disc = omega * omega + 2.0 * alpha * dth
        hs = 2.0 * dth / (omega + math.sqrt(disc)) if disc > 0.0 else dth / omega
        if hs > h:
            hs = h
        if hs < 1e-9:
            hs = 1e-9
        return hs
    return h


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _integrate_steps(y, stages, clamp, z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv, exc,
                     edges, h, theta_end, t_max, hist, full, rec_from, geo, txt, tyt, com, mass, inertia, sc, hcodes,
                     coefs, mp, cp, gidx, tab, tgrid):
    """The RK4 step loop of :func:`_integrate` on preallocated state, stage and work arrays (updated in place).

    Compiled without numba's reference-counting runtime: nothing here allocates, so the array views and the
    array arguments of the right-hand side calls cost no atomic reference count updates. The three later
    stages share one call site of the right-hand side (one inlined copy to compile, not three).
    """
    n = y.shape[0]
    n_max = hist.shape[0]
    t = 0.0
    row = 0
    status = STATUS_OK
    n_edges = edges.shape[0]
    # runtime booleans, not literals: a literal True/False argument makes numba compile (and cache) a separate
    # specialisation of _rhs, about 3 s each from an empty cache; this way the step loop reuses the one that
    # initial_state compiled
    yes = n_max > 0
    no = not yes
    f0 = stages[0]
    ytmp = stages[4]
    while True:
        _block_window(y[0], edges, clamp)
        res = _rhs(y, f0, no, yes, exc, clamp, geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs, mp, cp,
                   gidx, tab, tgrid, z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv)
        status = _state_status(res, y, z, vec)
        if status != STATUS_OK:
            break
        if y[0] >= rec_from or y[0] >= theta_end:
            res = _kinematics_for_record(y, res, geo, txt, tyt, com, tgrid, sc, z, zd, zdd_c, jz, pos, jac, acc_c, tau,
                                         tau_mus)
            _record(hist[row], t, y, full, sc, mass, inertia, z, zd, zdd_c, jz, pos, jac, acc_c, mus, tau, tau_mus,
                    vec, res)
            row += 1
        if y[0] >= theta_end:
            break
        if t >= t_max or row >= n_max:
            status = STATUS_STALLED
            break
        hs = _edge_step(h, y[0], y[3], vec[1, 0], clamp, n_edges)
        # classical RK4: stage s (1..3) evaluates at y + c_s hs k_s-1, c = (1/2, 1/2, 1)
        for s in range(1, 4):
            c = hs if s == 3 else 0.5 * hs
            prev = stages[s - 1]
            for i in range(n):
                ytmp[i] = y[i] + c * prev[i]
            _rhs(ytmp, stages[s], no, no, exc, clamp, geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs,
                 mp, cp, gidx, tab, tgrid, z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv)
        k2 = stages[1]
        k3 = stages[2]
        k4 = stages[3]
        for i in range(n):
            y[i] += hs / 6.0 * (f0[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        project_onto_hard_stop(N_MUS, y, 6, mp, cp)
        t += hs
    return row, status


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _resample_last_revolution(hist, n_rows, theta_start, n_grid, cols, out):
    """Linear interpolation of history columns ``cols`` at ``theta_start + 2 pi k / n_grid`` (k < n_grid).

    Returns False if the crank angle is not increasing over the last revolution (a stall).
    """
    j = 0
    for k in range(n_grid):
        th = theta_start + 2.0 * math.pi * k / n_grid
        while j < n_rows - 2 and hist[j + 1, 1] < th:
            j += 1
        t0 = hist[j, 1]
        t1 = hist[j + 1, 1]
        if not t1 > t0 or th < t0 - 1e-12:
            return False
        s = (th - t0) / (t1 - t0)
        for c in range(cols.shape[0]):
            out[c, k] = (1.0 - s) * hist[j, cols[c]] + s * hist[j + 1, cols[c]]
    return True


# ----------------------------------------------------------------------------------------------------------
# initial state
# ----------------------------------------------------------------------------------------------------------

def initial_state(model, pattern, /, *, compiled=None, crank_angle_deg=None, cadence_rpm=None,
                  pedal_angle_offset_deg=0.0, activation=None) -> np.ndarray:
    """The fixed initial state: crank angle and cadence of the model file, pedal angles and rates on the nominal
    pedal-angle profile, activations equal to the excitations at the start (or ``activation``), and fibre
    lengths at equilibrium with the musculotendon lengths and velocities (muscle engineer's
    :func:`~cyclecli.model.musculotendon.equilibrium.equilibrium_fiber_lengths`).

    Parameters
    ----------
    model : BicycleRiderModel
    pattern : ExcitationPattern
    compiled : CompiledModel, optional
    crank_angle_deg, cadence_rpm : float, optional
        Override the model file's initial crank angle and cadence.
    pedal_angle_offset_deg : float
        Added to both initial pedal angles (for tests of independence from the initial state).
    activation : float or array_like, optional
        Initial activations instead of the excitations at the start.

    Returns
    -------
    ndarray, shape (66,)
    """
    cm = compiled if compiled is not None else compile_model(model)
    s = model.tables.initial_state
    th0 = math.radians(s.crank_angle_deg if crank_angle_deg is None else crank_angle_deg)
    w0 = rpm_to_rad_s(s.cadence_rpm if cadence_rpm is None else cadence_rpm)
    y = np.zeros(N_STATE)
    y[0] = th0
    y[3] = w0
    mean, amp, ph = (math.radians(v) for v in (s.pedal_angle_mean_deg + pedal_angle_offset_deg,
                                               s.pedal_angle_amplitude_deg, s.pedal_angle_phase_deg))
    for ip, th in ((2, th0), (1, th0 + math.pi)):
        y[ip] = mean + amp * math.cos(th - ph)
        y[3 + ip] = -amp * math.sin(th - ph) * w0
    exc = _exc_array(pattern)
    u = np.zeros(N_MUS)
    excitations_at(th0, exc[0], exc[1], exc[2], cm.group_index, u, cm.sc[SC["ramp_rad"]])
    a = u.copy() if activation is None else np.broadcast_to(np.asarray(activation, dtype=float), (N_MUS,)).copy()
    y[StateLayout.activation] = a
    # musculotendon lengths and velocities at the initial posture
    work = _new_work()
    dy = np.zeros(N_STATE)
    for leg in range(2):
        theta = th0 + (0.0 if leg == 0 else math.pi)
        work[0][leg, 0], work[0][leg, 1] = initial_guess(theta, y[2 if leg == 0 else 1], cm.geo, cm.tx_table,
                                                         cm.ty_table)
    y[StateLayout.fiber_length] = cm.muscle_params[:, 1]  # placeholder for the kinematics pass
    _rhs(y, dy, False, True, exc, _NO_CLAMP, *cm.args(), *work)
    mus = work[7]
    lmt, vmt = mus[0].copy(), mus[1].copy()
    y[StateLayout.fiber_length] = equilibrium_fiber_lengths(lmt, a, muscle_params=cm.muscle_params,
                                                            curve_params=cm.curve_params, vmt_m_s=vmt)
    return y


_NO_CLAMP = np.array([-np.inf, np.inf])


def _edges(pattern, cm) -> np.ndarray:
    """Excitation edges for the fixed-step integrators (none with a ramp: u is then continuous)."""
    if cm.sc[SC["ramp_rad"]] > 0 or cm.sc[SC["muscles_on"]] < 0.5:
        return np.zeros(0)
    return np.ascontiguousarray(pattern.edges_rad(), dtype=float)


def _exc_array(pattern) -> np.ndarray:
    on, off, mag = pattern.arrays_rad()
    return np.ascontiguousarray(np.vstack([on, off, mag]))


# ----------------------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class SimulationResult:
    """Result of :func:`simulate`.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
        Times of the history rows.
    state : ndarray, shape (n, 66)
        State history (layout :class:`StateLayout`); angles in rad.
    history : dict of str -> ndarray
        Per-row outputs: the core columns ``REC_CORE`` and muscle blocks (n, 30) ``force_N``,
        ``fiber_length_m``, ``fiber_velocity_m_s``, ``activation``, ``excitation``, ``mt_length_m``,
        ``mt_velocity_m_s``.
    last_revolution : dict of str -> ndarray
        On the crank-angle grid ``crank_angle_deg`` (0..356.4 for 100 points): the seven tracked quantities
        (``pedal_force_x_N``, ``pedal_force_y_N``, ``pedal_angle_deg``, ``crank_torque_Nm``,
        ``ankle_moment_Nm``, ``knee_moment_Nm``, ``hip_moment_Nm``; right leg), joint angles, muscle arrays
        (n_grid, 30): ``muscle_force_N``, ``fiber_length_m``, ``fiber_velocity_m_s``, ``activation``,
        ``excitation``, ``muscle_power_W`` (musculotendon power, positive when generating), ``fiber_power_W``
        (fibre power -F_M v_M, :mod:`cyclecli.model.work`); ``positive_work_J``, ``negative_work_J`` (30,): fibre
        work over the last revolution (:func:`cyclecli.model.work.muscle_work_J` of the grid, periodic).
    cadence_rpm_per_revolution, mean_power_W_per_revolution : ndarray, shape (revolutions,)
        Mean cadence and mean crank power (both pedals' crank torques times crank speed) of each revolution.
    status : str
        ``"ok"``, ``"stalled"`` (time cap reached) or ``"failed"`` (loop not closable or non-finite state).
    wall_time_s : float
    """

    time_s: np.ndarray
    state: np.ndarray
    history: dict
    last_revolution: dict
    cadence_rpm_per_revolution: np.ndarray
    mean_power_W_per_revolution: np.ndarray
    status: str
    wall_time_s: float

    @property
    def ok(self) -> bool:
        """True when the requested revolutions were completed."""
        return self.status == "ok"


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """Result of :func:`simulate_batch`.

    Attributes
    ----------
    tracked : ndarray, shape (m, 7, n_grid)
        Tracked quantities in ``TRACKED_QUANTITIES`` order and ``QUANTITY_UNITS`` (pedal angle in deg).
    mean_cadence_rpm : ndarray, shape (m,)
        Mean cadence over the last revolution.
    ok : ndarray of bool, shape (m,)
    crank_angle_deg : ndarray, shape (n_grid,)
    delta_kinetic_energy_J : ndarray, shape (m,)
        Change of the system kinetic energy ``1/2 q'^T M(q) q'`` over the last revolution (NaN where not ok);
        see :func:`_last_revolution_energy` for how it is obtained from the resampled rows.
    brake_work_J : ndarray, shape (m,)
        Work absorbed by the crank load and bearing over the last revolution, ``-integral tau_load theta' dt``
        (positive; 225 W x period for NH98's constant-power ergometer at steady state).
    negative_work_J : ndarray, shape (m, 30), optional
        Negative fibre work of each actuator over the last revolution (J, <= 0; NaN for failed candidates), by
        the same rule as ``simulate`` (:func:`cyclecli.model.work.muscle_work_J` on the grid); only with
        ``simulate_batch(..., muscle_work=True)``, else None.
    """

    tracked: np.ndarray
    mean_cadence_rpm: np.ndarray
    ok: np.ndarray
    crank_angle_deg: np.ndarray
    delta_kinetic_energy_J: np.ndarray | None = None
    brake_work_J: np.ndarray | None = None
    negative_work_J: np.ndarray | None = None


# ----------------------------------------------------------------------------------------------------------
# entry points
# ----------------------------------------------------------------------------------------------------------

FIXED_STEP_METHODS = ("rk4", "ros2", "etdrk4")
"""Fixed-step integrators; all but rk4 are experimental (:mod:`cyclecli.model.experimental`)."""


def _method_name(model, integrator):
    name = model.tables.integrator.method.value if integrator is None else str(getattr(integrator, "value",
                                                                                       integrator))
    if name not in ("ros2", "rk4", "etdrk4", "radau"):
        raise ValueError(f"unknown integrator {name!r}; expected etdrk4, rk4, ros2 or radau")
    return name


def _fixed_step(name):
    """``f(y0, exc, edges, h, theta_end, t_max, hist, full, rec_from, *cm.args()) -> (rows, status)`` of a
    fixed-step method; the experimental ones are imported (and compiled) only here, when selected.
    """
    if name == "rk4":
        return _integrate
    from cyclecli.model import experimental

    code = experimental.METHOD_CODES[name]

    def run(y0, exc, edges, h, *rest):
        return experimental.integrate(y0, exc, edges, code, h, *rest)

    return run


def _run(cm, y0, pattern, *, revolutions, integrator, step_s, full, rtol=None, atol=None):
    """Integrate; returns (history array, status code)."""
    model = cm.model
    it = model.tables.integrator
    h = it.step_s if step_s is None else float(step_s)
    theta_end = y0[0] + 2.0 * math.pi * revolutions
    omega0 = max(y0[3], 1e-3)
    t_max = it.max_time_factor * 2.0 * math.pi * revolutions / omega0
    exc = _exc_array(pattern)
    ncol = NREC_FULL if full else NREC_CORE
    if integrator == "radau":
        return _run_radau(cm, y0, exc, theta_end=theta_end, t_max=t_max, full=full, ncol=ncol,
                          rtol=it.radau_rtol if rtol is None else rtol, atol=it.radau_atol if atol is None else atol)
    n_max = int(t_max / h) + 3
    hist = np.empty((n_max, ncol))
    n, status = _fixed_step(integrator)(y0, exc, _edges(pattern, cm), h, theta_end, t_max, hist, full, -np.inf,
                                        *cm.args())
    return hist[:n], status


def _run_radau(cm, y0, exc, *, theta_end, t_max, full, ncol, rtol, atol):
    from scipy.integrate import solve_ivp

    work = _new_work()
    for leg in range(2):
        theta = y0[0] + (0.0 if leg == 0 else math.pi)
        work[0][leg, 0], work[0][leg, 1] = initial_guess(theta, y0[2 if leg == 0 else 1], cm.geo, cm.tx_table,
                                                         cm.ty_table)
    args = cm.args(exact=True)  # the reference integrator uses the exact geometry, never the table
    failed = [False]

    def f(t, y):
        dy = np.empty(N_STATE)
        res = _rhs(np.ascontiguousarray(y), dy, False, True, exc, _NO_CLAMP, *args, *work)
        if not res < 1e-9:
            failed[0] = True
        return dy

    def done(t, y):
        return y[0] - theta_end

    done.terminal = True
    done.direction = 1
    sol = solve_ivp(f, (0.0, t_max), y0, method="Radau", rtol=rtol, atol=atol, events=done, dense_output=True)
    if sol.status == 1 and sol.t_events[0].size:
        t_end = float(sol.t_events[0][0])
        status = STATUS_OK
    else:
        t_end = float(sol.t[-1])
        status = STATUS_FAILED if (sol.status < 0 or failed[0]) else STATUS_STALLED
    # record on a fine, uniform time grid from the dense output
    n = max(int(t_end / 2.5e-4) + 1, 2)
    ts = np.linspace(0.0, t_end, n)
    hist = np.empty((n, ncol))
    dy = np.empty(N_STATE)
    for i, t in enumerate(ts):
        y = np.ascontiguousarray(sol.sol(t))
        res = _rhs(y, dy, False, True, exc, _NO_CLAMP, *args, *work)
        _record(hist[i], t, y, full, cm.sc, cm.mass, cm.inertia, work[0], work[1], work[2], work[3], work[4],
                work[5], work[6], work[7], work[9], work[10], work[12], res)
    return hist, status


def _tracked_from_grid(cm, grid, *, n_grid):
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


TRACKED_KEYS = ("pedal_force_x_N", "pedal_force_y_N", "pedal_angle_deg", "crank_torque_Nm", "ankle_moment_Nm",
                "knee_moment_Nm", "hip_moment_Nm")
"""Keys of the tracked quantities in ``last_revolution``, in ``TRACKED_QUANTITIES`` order."""
assert len(TRACKED_KEYS) == len(TRACKED_QUANTITIES)


def simulate(model, pattern, /, *, revolutions=4, n_grid=100, integrator=None, step_s=None, initial=None,
             compiled=None, rtol=None, atol=None, geometry=Geometry.TABULATED) -> SimulationResult:
    """Simulate the model driven by a block excitation pattern for a number of crank revolutions.

    Parameters
    ----------
    model : BicycleRiderModel
    pattern : ExcitationPattern or array_like, shape (27,)
        Excitations (right leg; left leg shifted by 180 deg) or the optimiser's parameter vector.
    revolutions : int
        Crank revolutions to simulate (the last one is reported on the crank-angle grid).
    n_grid : int
        Samples of the last revolution (100: 0, 3.6, ..., 356.4 deg).
    integrator : {"ros2", "rk4", "radau"}, optional
        Default: the model file's ``integrator.method``.
    step_s : float, optional
        Fixed step of ros2/rk4 (default: the model file's).
    initial : ndarray, shape (66,), optional
        Initial state (default :func:`initial_state`).
    compiled : CompiledModel, optional
        Reuse packed arrays (e.g. muscles off).
    rtol, atol : float, optional
        Radau tolerances (default: the model file's).
    geometry : Geometry
        Tabulated (default) or exact leg geometry in the fixed-step integrators (ignored with ``compiled``;
        Radau always uses the exact geometry).

    Returns
    -------
    SimulationResult
    """
    t0 = time.perf_counter()
    _note_first_compile()
    if not isinstance(pattern, ExcitationPattern):
        pattern = ExcitationPattern.from_vector(np.asarray(pattern, dtype=float))
    cm = compiled if compiled is not None else compile_model(model, geometry=geometry)
    name = _method_name(model, integrator)
    y0 = initial_state(model, pattern, compiled=cm) if initial is None else np.asarray(initial, dtype=float)
    hist, status = _run(cm, y0, pattern, revolutions=revolutions, integrator=name, step_s=step_s, full=True,
                        rtol=rtol, atol=atol)
    history = {k: hist[:, i].copy() for i, k in enumerate(REC_CORE)}
    for b, block in enumerate(MUS_BLOCKS):
        unit = {"force": "_N", "fiber_length": "_m", "fiber_velocity": "_m_s", "mt_length": "_m",
                "mt_velocity": "_m_s"}.get(block, "")
        history[block + unit] = hist[:, NREC_CORE + b * N_MUS:NREC_CORE + (b + 1) * N_MUS].copy()
    state = np.zeros((hist.shape[0], N_STATE))
    state[:, 0:6] = hist[:, 1:7]
    state[:, StateLayout.fiber_length] = history["fiber_length_m"]
    state[:, StateLayout.activation] = history["activation"]
    theta = hist[:, 1]
    cad, powr = _per_revolution(hist, y0[0], revolutions, crank_length_m=model.crank_length_m)
    last = {}
    if status == STATUS_OK:
        last = _last_revolution(cm, hist, y0[0] + 2 * math.pi * (revolutions - 1), n_grid=n_grid)
        if last is None:
            status, last = STATUS_STALLED, {}
    elif theta.size:
        logger.warning("simulation %s after %.3f s at crank angle %.1f deg", STATUS_NAMES[status], hist[-1, 0],
                       math.degrees(theta[-1]))
    return SimulationResult(time_s=hist[:, 0].copy(), state=state, history=history, last_revolution=last,
                            cadence_rpm_per_revolution=cad, mean_power_W_per_revolution=powr,
                            status=STATUS_NAMES[status], wall_time_s=time.perf_counter() - t0)


def hot_path_cached():
    """Whether numba's on-disk cache holds the compiled step loop (True / False; None if it cannot tell).

    Reads the index file of the cache of :func:`_integrate_steps` (numba's private ``_cache`` API, guarded): an
    empty or stale index means the first simulation compiles the model.
    """
    try:
        return bool(_integrate_steps._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals may change; then we simply do not know
        return None


def warm_up(model, /) -> float:
    """Compile (or load from numba's cache) everything a default ``simulate`` and ``simulate_batch`` run uses.

    Parameters
    ----------
    model : BicycleRiderModel

    Returns
    -------
    float
        Wall time (s).
    """
    t0 = time.perf_counter()
    pattern = ExcitationPattern.silent()
    simulate(model, pattern, revolutions=1)
    simulate_batch(model, pattern.to_vector()[None, :], revolutions=1)
    return time.perf_counter() - t0


def _note_first_compile():
    if hot_path_cached() is False:
        logger.warning("compiling the model (first run only; about 30 s on an idle 2-core machine, "
                       "`cyclecli warmup` does it ahead)...")


def _per_revolution(hist, theta0, revolutions, *, crank_length_m):
    """Mean cadence and mean crank power of each completed revolution (trapezoid in time).

    The crank power is what the rider delivers through both pedals (what a pedal or crank power meter
    measures): ``(T_R + T_L) omega`` with the crank torques of the two pedal forces (the left crank at
    ``theta + pi``). In a steady state it equals the brake power plus the bearing losses.
    """
    t, theta, omega = hist[:, 0], hist[:, 1], hist[:, 4]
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


def _grid_fiber_power_W(cm, tendon_force_N, fiber_length_m, fiber_velocity_m_s):
    """Fibre power (n_grid, 30) of the recorded tendon forces and fibre states (:func:`cyclecli.model.work`)."""
    return fiber_power_W(tendon_force_N, fiber_length_m, fiber_velocity_m_s,
                         thickness_m=np.asarray(cm.muscle_params)[:, MP_THICKNESS], curves=cm.hill_curves)


def _last_revolution(cm, hist, theta_start, *, n_grid):
    cols = np.arange(hist.shape[1])
    out = np.empty((hist.shape[1], n_grid))
    if not _resample_last_revolution(hist, hist.shape[0], theta_start, n_grid, cols, out):
        return None
    grid = {k: out[i] for i, k in enumerate(REC_CORE)}
    tracked, idr = _tracked_from_grid(cm, grid, n_grid=n_grid)
    last = {"crank_angle_deg": np.arange(n_grid) * 360.0 / n_grid, **tracked}
    last["time_s"] = out[0] - out[0, 0]
    last["cadence_rpm"] = grid["theta_d"] * 60.0 / (2 * math.pi)
    last["hip_flexion_deg"] = np.degrees(grid["hip_R"])
    last["knee_flexion_deg"] = np.degrees(grid["knee_R"])
    last["ankle_dorsiflexion_deg"] = np.degrees(grid["ankle_R"])
    last["pedal_force_x_left_N"] = grid["fx_L"]
    last["pedal_force_y_left_N"] = grid["fy_L"]
    for b, block in enumerate(MUS_BLOCKS):
        last[{"force": "muscle_force_N", "fiber_length": "fiber_length_m", "fiber_velocity": "fiber_velocity_m_s",
              "activation": "activation", "excitation": "excitation", "mt_length": "mt_length_m",
              "mt_velocity": "mt_velocity_m_s"}[block]] = out[NREC_CORE + b * N_MUS:NREC_CORE + (b + 1) * N_MUS].T
    # musculotendon power, positive when the muscle generates (shortens under tension)
    power = -last["muscle_force_N"] * last["mt_velocity_m_s"]
    last["muscle_power_W"] = power
    # fibre power and work over the revolution: the package's one rule (cyclecli.model.work), on the crank-angle
    # grid, so that simulate, the optimiser's batch path and the report give the same numbers
    last["fiber_power_W"] = _grid_fiber_power_W(cm, last["muscle_force_N"], last["fiber_length_m"],
                                                last["fiber_velocity_m_s"])
    last["positive_work_J"], last["negative_work_J"] = muscle_work_J(
        last["fiber_power_W"], last["time_s"], period_s=revolution_period_s(last["time_s"]))
    last["muscle_names"] = tuple(f"{n}_r" for n in MUSCLE_NAMES) + tuple(f"{n}_l" for n in MUSCLE_NAMES)
    last["hip_force_N"] = idr.hip_force_N
    last["knee_force_N"] = idr.knee_force_N
    last["tau_mus_R"] = np.stack([grid["tau_mus_hip_R"], grid["tau_mus_knee_R"], grid["tau_mus_ankle_R"]], -1)
    last["tau_damp_R"] = np.stack([grid["tau_damp_hip_R"], grid["tau_damp_knee_R"], grid["tau_damp_ankle_R"]], -1)
    return last


def _batch_one(integrate, i, y0s, excs, edges, n_edges, h, theta_ends, t_max, n_max, n_grid, theta_starts, cols,
               out, status, ok, args, full=False):
    """Integrate candidate ``i`` of a batch and resample its last revolution into ``out[i]`` (releases the GIL)."""
    hist = np.empty((n_max, NREC_FULL if full else NREC_CORE))
    # only the last revolution is resampled: record from just before its start
    n, st = integrate(y0s[i], excs[i], np.ascontiguousarray(edges[i, :n_edges[i]]), h, theta_ends[i], t_max, hist,
                      full, theta_starts[i] - 0.05, *args)
    status[i] = st
    ok[i] = st == STATUS_OK and _resample_last_revolution(hist, n, theta_starts[i], n_grid, cols, out[i])


def simulate_batch(model, X, /, *, revolutions=4, n_grid=100, integrator=None, step_s=None,
                   compiled=None, geometry=Geometry.TABULATED, muscle_work=False) -> BatchResult:
    """Simulate many excitation parameter vectors at once (the optimiser's entry point), in parallel.

    Parameters
    ----------
    model : BicycleRiderModel
    X : array_like, shape (m, 27)
        Parameter vectors ``[onset_deg x 9, offset_deg x 9, magnitude x 9]``.
    revolutions, n_grid : int
        As :func:`simulate`.
    integrator : {"ros2", "rk4"}, optional
        Fixed-step method (default: the model file's; "radau" is not available in batch).
    step_s : float, optional
    compiled : CompiledModel, optional
    geometry : Geometry
        As :func:`simulate`.
    muscle_work : bool
        Also record the muscle states and return ``negative_work_J`` (m, 30) (the post-hoc criterion). Recording
        does not change the integration: the other outputs are bit-identical either way.

    Returns
    -------
    BatchResult
        ``tracked`` (m, 7, n_grid) in ``QUANTITY_UNITS`` (pedal angle in deg), ``mean_cadence_rpm`` (m,) over
        the last revolution, ``ok`` (m,), ``negative_work_J`` (m, 30) or None. Failed or stalled candidates have
        ``ok = False`` and NaN curves.

    Notes
    -----
    The integrations run on ``numba.get_num_threads()`` Python threads (the compiled integration releases the
    GIL; a numba ``prange`` kernel would compile the whole integrator a second time, about 25 s from an empty
    cache, and would hold off signals until the batch ends); the inverse dynamics of each
    candidate's last revolution (100 samples) is vectorised numpy afterwards.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    _note_first_compile()
    if X.ndim != 2 or X.shape[1] != 27:
        raise ValueError(f"X must have shape (m, 27), got {X.shape}")
    cm = compiled if compiled is not None else compile_model(model, geometry=geometry)
    name = _method_name(model, integrator)
    if name == "radau":
        if integrator is not None:
            raise ValueError("simulate_batch runs the fixed-step integrators only (rk4 or ros2)")
        name = "rk4"  # a model file asking for the reference integrator still gets the fast path in batch
    it = model.tables.integrator
    h = it.step_s if step_s is None else float(step_s)
    m = X.shape[0]
    pats = [ExcitationPattern.from_vector(x) for x in X]
    y0s = np.stack([initial_state(model, p, compiled=cm) for p in pats])
    excs = np.stack([_exc_array(p) for p in pats])
    edge_list = [_edges(p, cm) for p in pats]
    n_edges = np.array([e.size for e in edge_list], dtype=np.int64)
    edges = np.zeros((m, max(1, int(n_edges.max()))))
    for i, e in enumerate(edge_list):
        edges[i, :e.size] = e
    theta_ends = y0s[:, 0] + 2 * math.pi * revolutions
    theta_starts = y0s[:, 0] + 2 * math.pi * (revolutions - 1)
    t_max = it.max_time_factor * 2 * math.pi * revolutions / max(float(np.min(y0s[:, 3])), 1e-3)
    n_max = int(t_max / h) + 3
    ncol = NREC_FULL if muscle_work else NREC_CORE
    cols = np.arange(ncol)
    out = np.full((m, ncol, n_grid), np.nan)
    status = np.zeros(m, dtype=np.int64)
    ok = np.zeros(m, dtype=np.bool_)
    integrate = _fixed_step(name)
    args = cm.args()
    n_threads = min(m, numba.get_num_threads())
    job = functools.partial(_batch_one, integrate, y0s=y0s, excs=excs, edges=edges, n_edges=n_edges, h=h,
                            theta_ends=theta_ends, t_max=t_max, n_max=n_max, n_grid=n_grid, theta_starts=theta_starts,
                            cols=cols, out=out, status=status, ok=ok, args=args,
                            full=bool(muscle_work))
    if n_threads <= 1:
        for i in range(m):
            job(i)
    else:  # the compiled integration releases the GIL: plain threads run the candidates in parallel
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=n_threads)
        try:
            for f in [pool.submit(job, i) for i in range(m)]:
                f.result()
        finally:  # on an interrupt, neither wait for the running candidates nor start the queued ones
            pool.shutdown(wait=False, cancel_futures=True)
    tracked = np.full((m, len(TRACKED_QUANTITIES), n_grid), np.nan)
    cadence = np.full(m, np.nan)
    d_kin = np.full(m, np.nan)
    w_brake = np.full(m, np.nan)
    neg_work = np.full((m, 2 * N_MUS_LEG), np.nan) if muscle_work else None
    for i in range(m):
        if not ok[i]:
            continue
        grid = {k: out[i, j] for j, k in enumerate(REC_CORE)}
        tr, _ = _tracked_from_grid(cm, grid, n_grid=n_grid)
        tracked[i] = np.stack([tr[k] for k in TRACKED_KEYS])
        # mean cadence over the revolution: 1 revolution / elapsed time
        t = grid["t_s"]
        dt_last = (t[-1] - t[0]) + (t[-1] - t[-2])
        if not dt_last > 0.0:  # a degenerate record (no time elapsed) is a failed run, not a division by zero
            ok[i] = False
            continue
        cadence[i] = 60.0 / dt_last
        if not np.all(np.isfinite(tracked[i])):
            ok[i] = False
            continue
        d_kin[i], w_brake[i] = _last_revolution_energy(cm, grid)
        if muscle_work:
            blk = {b: out[i, NREC_CORE + k * N_MUS:NREC_CORE + (k + 1) * N_MUS].T for k, b in enumerate(MUS_BLOCKS)}
            p = _grid_fiber_power_W(cm, blk["force"], blk["fiber_length"], blk["fiber_velocity"])
            t_rev = t - t[0]
            neg_work[i] = muscle_work_J(p, t_rev, period_s=revolution_period_s(t_rev))[1]
    return BatchResult(tracked=tracked, mean_cadence_rpm=cadence, ok=ok,
                       crank_angle_deg=np.arange(n_grid) * 360.0 / n_grid, delta_kinetic_energy_J=d_kin,
                       brake_work_J=w_brake, negative_work_J=neg_work)


def _last_revolution_energy(cm, grid, /):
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
