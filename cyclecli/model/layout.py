r"""The packed vectors of the forward model, each defined once, with the named indices the compiled code uses.

Module-level ``int`` constants are compile-time constants in numba: ``sc[SC_TAU_ACT]`` compiles to the same
code as ``sc[10]``. Nothing here computes anything; every packed vector of the hot path is laid out here:

* the state vector ``y`` (66): :class:`StateLayout`, ``Q``/``QD``/``FIBER``/``ACT`` offsets;
* the 27-parameter excitation vector (NH98 "Optimization"): ``[onset_deg x 9, offset_deg x 9, magnitude x 9]``;
* the scalar parameter vector ``sc`` (:data:`SC_FIELDS`, ``SC_*``);
* the skeleton geometry vector ``geo`` (:data:`GEO_FIELDS`, ``GEO_*``) and the rows of the point arrays;
* the tabulated values of one leg-table node ``tv[leg, :]`` (:data:`TV_FIELDS`, ``TV_*``);
* the rows of the muscle work array ``mus`` (``MUS_*``) and of the vector work array ``vec`` (``VEC_*``);
* the columns of a history row (:data:`REC_CORE`, ``REC_*``; the muscle blocks :data:`MUS_BLOCKS` follow).

State vector, 66 entries::

    y = [theta, phi_L, phi_R,            q   (rad): crank angle (0 at TDC of the right crank, clockwise +),
                                                      left and right pedal angles (toe-up +)
         theta', phi_L', phi_R',         q'  (rad/s)
         l_M[0..29],                     fibre lengths (m): right leg muscles 0..14, left leg 15..29
         a[0..29]]                       activations
"""

from __future__ import annotations

from cyclecli.conventions import EXCITATION_GROUPS

# ----------------------------------------------------------------------------------------------------------
# muscles and excitation groups
# ----------------------------------------------------------------------------------------------------------

N_MUS_LEG = 15
"""Musculotendon actuators per leg (NH98 Table 1)."""
N_MUS = 2 * N_MUS_LEG
"""Actuators of both legs: right leg 0..14, left leg 15..29."""
N_GROUPS = len(EXCITATION_GROUPS)
"""Excitation groups (9) (NH98: muscles sharing an EMG pattern share one block excitation)."""

# ----------------------------------------------------------------------------------------------------------
# state vector
# ----------------------------------------------------------------------------------------------------------

Q_THETA, Q_PHI_L, Q_PHI_R = 0, 1, 2
"""Indices of the generalised coordinates in ``q`` (and in ``y``)."""
N_Q = 3
QD0 = N_Q
"""Offset of the generalised rates ``q'`` in ``y``: ``y[QD0 + i] = q'_i``."""
FIBER0 = 2 * N_Q
"""Offset of the fibre lengths in ``y``."""
ACT0 = FIBER0 + N_MUS
"""Offset of the activations in ``y``."""
N_STATE = ACT0 + N_MUS
"""Length of the state vector (66)."""
PEDAL_Q = (Q_PHI_R, Q_PHI_L)
"""Index in q of each leg's pedal angle: right leg (0) -> ``q[2]``, left leg (1) -> ``q[1]``."""


class StateLayout:
    """Slices of the state vector (see the module docstring)."""

    q = slice(0, N_Q)
    qd = slice(QD0, QD0 + N_Q)
    fiber_length = slice(FIBER0, FIBER0 + N_MUS)
    activation = slice(ACT0, ACT0 + N_MUS)
    size = N_STATE


# ----------------------------------------------------------------------------------------------------------
# the 27-parameter excitation vector
# ----------------------------------------------------------------------------------------------------------

P_ONSET = 0
"""Offset of the 9 onsets (deg) in the parameter vector."""
P_OFFSET = N_GROUPS
"""Offset of the 9 offsets (deg)."""
P_MAGNITUDE = 2 * N_GROUPS
"""Offset of the 9 magnitudes (0..1)."""
N_PARAMS = 3 * N_GROUPS
"""Length of the parameter vector (27)."""
PARAMETER_FIELDS = ("onset_deg", "offset_deg", "magnitude")
"""The three blocks of the parameter vector, in order (each ``N_GROUPS`` long, groups in ``EXCITATION_GROUPS``
order)."""

EXC_ONSET, EXC_OFFSET, EXC_MAGNITUDE = 0, 1, 2
"""Rows of the packed excitation array ``exc`` (3, 9) of the compiled code (onsets and offsets in rad)."""

# ----------------------------------------------------------------------------------------------------------
# scalar parameter vector sc
# ----------------------------------------------------------------------------------------------------------

SC_FIELDS = ("crank_inertia", "gravity", "damp_hip", "damp_knee", "damp_ankle", "bearing", "load_mode", "power",
             "omega_ref", "omega_min", "tau_act", "tau_deact", "muscles_on", "scale", "ramp_rad", "k_hip", "k_knee",
             "k_ankle", "z0_hip", "z0_knee", "z0_ankle", "knee_ext_limit", "knee_ext_k",
             "ankle_min", "ankle_max", "ankle_k")
"""Layout of the scalar parameter array. ``k_*`` (N m/rad) and ``z0_*`` (rad): optional linear joint springs
``tau = -k (z - z0)``, zero in the shipped model; they make the passive mechanics a bounded conservative system
for the energy test."""
SC = {k: i for i, k in enumerate(SC_FIELDS)}
"""Name -> index in ``sc``."""
N_SC = len(SC_FIELDS)
SC_CRANK_INERTIA = SC["crank_inertia"]
SC_GRAVITY = SC["gravity"]
SC_DAMP_HIP, SC_DAMP_KNEE, SC_DAMP_ANKLE = SC["damp_hip"], SC["damp_knee"], SC["damp_ankle"]
SC_BEARING = SC["bearing"]
SC_LOAD_MODE, SC_POWER, SC_OMEGA_REF, SC_OMEGA_MIN = SC["load_mode"], SC["power"], SC["omega_ref"], SC["omega_min"]
SC_TAU_ACT, SC_TAU_DEACT = SC["tau_act"], SC["tau_deact"]
SC_MUSCLES_ON = SC["muscles_on"]
SC_SCALE = SC["scale"]
SC_RAMP_RAD = SC["ramp_rad"]
SC_K0 = SC["k_hip"]
"""``sc[SC_K0 + j]``: linear spring stiffness of joint j (hip, knee, ankle)."""
SC_Z00 = SC["z0_hip"]
"""``sc[SC_Z00 + j]``: rest angle of the linear spring of joint j."""
SC_KNEE_EXT_LIMIT, SC_KNEE_EXT_K = SC["knee_ext_limit"], SC["knee_ext_k"]
SC_ANKLE_MIN, SC_ANKLE_MAX, SC_ANKLE_K = SC["ankle_min"], SC["ankle_max"], SC["ankle_k"]

# ----------------------------------------------------------------------------------------------------------
# skeleton geometry vector geo and the point arrays
# ----------------------------------------------------------------------------------------------------------

GEO_FIELDS = ("hip_x_m", "hip_y_m", "pelvis_angle_rad", "crank_length_m", "tibia_length_m", "spindle_x_m",
              "spindle_y_m", "pedal_to_foot_angle_rad", "geometry_scale")
"""Layout of the packed geometry array ``geo`` (hip relative to the crank centre, global frame)."""
N_GEO = len(GEO_FIELDS)
(GEO_HIP_X, GEO_HIP_Y, GEO_PELVIS_ANGLE, GEO_CRANK_LENGTH, GEO_TIBIA_LENGTH, GEO_SPINDLE_X, GEO_SPINDLE_Y,
 GEO_PEDAL_TO_FOOT, GEO_SCALE) = range(N_GEO)

POINTS = ("hip", "knee", "ankle", "pedal", "femur_com", "tibia_com", "foot_com")
"""Rows of the point arrays (``pos``, ``jac``, ``acc_c``) of :func:`cyclecli.model.kinematics.leg_chain`."""
N_POINTS = len(POINTS)
HIP, KNEE, ANKLE, PEDAL, FEMUR_COM, TIBIA_COM, FOOT_COM = range(N_POINTS)

# ----------------------------------------------------------------------------------------------------------
# tabulated values of one leg-table node (cyclecli.model.tabulation)
# ----------------------------------------------------------------------------------------------------------

TV_Z = 0
"""``tv[leg, TV_Z + k]``: joint angle k (hip, knee, ankle; rad)."""
TV_JZ = 3
"""``tv[leg, TV_JZ + 2 k + c]``: ``dz_k/dtheta`` (c = 0) and ``dz_k/dphi`` (c = 1)."""
TV_M = 9
"""``tv[leg, TV_M + (0, 1, 2)]``: the leg's mass-matrix terms ``M_tt, M_tp, M_pp``."""
TV_BV = 12
"""``tv[leg, TV_BV + 3 c + (0, 1, 2)]``: velocity-term coefficients of ``b_t`` (c = 0) and ``b_p`` (c = 1)."""
TV_G = 18
"""``tv[leg, TV_G + c]``: gravity terms of ``b_t``, ``b_p`` per unit gravitational acceleration."""
TV_LMT = 20
"""``tv[leg, TV_LMT + m]``: musculotendon length of muscle m (m)."""
TV_R = TV_LMT + N_MUS_LEG
"""``tv[leg, TV_R + 3 m + j]``: moment arm of muscle m about joint j (m/rad), muscle-major."""
NV = TV_R + 3 * N_MUS_LEG
"""Values per node (80)."""
TV_FIELDS = {"z": (TV_Z, TV_JZ), "jz": (TV_JZ, TV_M), "m": (TV_M, TV_BV), "bv": (TV_BV, TV_G), "g": (TV_G, TV_LMT),
             "lmt": (TV_LMT, TV_R), "r": (TV_R, NV)}
"""Slices ``(start, stop)`` of the tabulated values of one node."""

# table grid vector (LegTable.grid)
TG_N_THETA, TG_DTHETA, TG_PHI0, TG_DPHI, TG_N_PHI = range(5)
"""Entries of the table grid vector ``(n_theta, dtheta_rad, phi0_rad, dphi_rad, n_phi)``."""

# ----------------------------------------------------------------------------------------------------------
# work arrays of the right-hand side
# ----------------------------------------------------------------------------------------------------------

CLAMP_LO, CLAMP_HI = 0, 1
"""Entries of the excitation window ``clamp`` (2,): the excitation edges (absolute crank angles, rad) before and
after the current step; ``(-inf, inf)`` for no window."""

MUS_LMT, MUS_VMT, MUS_FORCE, MUS_VM, MUS_U, MUS_DVDL, MUS_DVDLMT = range(7)
"""Rows of the muscle work array ``mus`` (9, 30): musculotendon length and velocity, tendon force, fibre
velocity, excitation, ``d v_M / d l_M``, ``d v_M / d l_MT`` (two spare rows)."""
N_MUS_ROWS = 9
VEC_BIAS, VEC_QDD = 0, 1
"""Rows of the vector work array ``vec`` (3, 3): right-hand side of the equations of motion, ``q''``."""

# ----------------------------------------------------------------------------------------------------------
# history row
# ----------------------------------------------------------------------------------------------------------

REC_CORE = (
    ["t_s", "theta", "phi_L", "phi_R", "theta_d", "phi_L_d", "phi_R_d", "theta_dd", "phi_L_dd", "phi_R_dd",
     "fx_R", "fy_R", "fx_L", "fy_L"]
    + [f"{p}_{k}_{c}" for k in ("pos", "vel", "acc") for p in ("hip", "knee", "ankle", "pedal") for c in "xy"]
    + ["hip_R", "knee_R", "ankle_R", "hip_d_R", "knee_d_R", "ankle_d_R", "tau_mus_hip_R", "tau_mus_knee_R",
       "tau_mus_ankle_R", "tau_damp_hip_R", "tau_damp_knee_R", "tau_damp_ankle_R", "load_torque", "residual"]
)
"""Core columns of a history row (one per recorded step)."""
NREC_CORE = len(REC_CORE)
REC = {k: i for i, k in enumerate(REC_CORE)}
"""Name -> column of a history row."""
REC_T = REC["t_s"]
REC_Y = REC["theta"]
"""``row[REC_Y + i] = y[i]`` for the six mechanical states."""
REC_QDD = REC["theta_dd"]
REC_FORCE = REC["fx_R"]
"""``row[REC_FORCE + 2 leg + c]``: pedal force of leg (0 right, 1 left), component c (x, y)."""
REC_POS = REC["hip_pos_x"]
REC_VEL = REC["hip_vel_x"]
REC_ACC = REC["hip_acc_x"]
"""``row[REC_POS + 2 k + c]`` (and VEL, ACC): point k (hip, knee, ankle, pedal) of the right leg, component c."""
REC_JOINT = REC["hip_R"]
REC_JOINT_D = REC["hip_d_R"]
REC_TAU_MUS = REC["tau_mus_hip_R"]
REC_TAU_DAMP = REC["tau_damp_hip_R"]
"""``row[REC_JOINT + j]`` (and _D, TAU_MUS, TAU_DAMP): right-leg joint j angle, rate, muscle and passive torque."""
REC_LOAD = REC["load_torque"]
REC_RESIDUAL = REC["residual"]
MUS_BLOCKS = ("force", "fiber_length", "fiber_velocity", "activation", "excitation", "mt_length", "mt_velocity")
"""Muscle blocks (30 columns each) that follow the core columns in a full record."""
(REC_MUS_FORCE, REC_MUS_FIBER_LENGTH, REC_MUS_FIBER_VELOCITY, REC_MUS_ACTIVATION, REC_MUS_EXCITATION,
 REC_MUS_MT_LENGTH, REC_MUS_MT_VELOCITY) = (NREC_CORE + b * N_MUS for b in range(len(MUS_BLOCKS)))
"""First column of each muscle block."""
NREC_FULL = NREC_CORE + len(MUS_BLOCKS) * N_MUS
