r"""The right-hand side of the forward model: one compiled function over two bundles of plain arrays.

``dy/dt`` of the 66-state model (layout :mod:`cyclecli.model.layout`): loop closure
(:mod:`~cyclecli.model.kinematics`) or the tabulated leg geometry (:mod:`~cyclecli.model.tabulation`),
musculotendon lengths and moment arms (:mod:`~cyclecli.model.musclegeometry`), tendon forces and fibre
velocities (:mod:`~cyclecli.model.musculotendon`, NH98 eq. 1), activation dynamics (:mod:`~cyclecli.model.activation`,
eq. 2), block excitations (:mod:`~cyclecli.model.excitation`), the equations of motion
(:mod:`~cyclecli.model.dynamics`, eq. 3) and the crank load (:mod:`~cyclecli.model.crankload`).

The compiled kernels take two bundles (numba tuples of arrays; numba passes a tuple's members as separate
native arguments, so a bundle costs nothing at run time):

* the model bundle :meth:`cyclecli.model.simulate.CompiledModel.bundle`:
  ``(geo, tx_table, ty_table, com_local, mass, inertia, sc, horner_codes, coefficients, muscle_params,
  curve_params, group_index, table_nodes, table_grid)``;
* the work bundle :func:`new_work`: ``(z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv)``.

:class:`RightHandSide` is the public Python form (``f(t, y) -> dy``) that the Radau path and the tests use.

References
----------
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.model.activation import activation_rate_scalar
from cyclecli.model.crankload import crank_load_torque
from cyclecli.model.dynamics import legs_kinematics_q, mass_and_bias, solve3
from cyclecli.model.excitation import excitations_at
from cyclecli.model.kinematics import initial_guess
from cyclecli.model.layout import (
    ACT0,
    CLAMP_HI,
    CLAMP_LO,
    EXC_MAGNITUDE,
    EXC_OFFSET,
    EXC_ONSET,
    FIBER0,
    MUS_DVDL,
    MUS_FORCE,
    MUS_LMT,
    MUS_U,
    MUS_VM,
    MUS_VMT,
    N_MUS,
    N_MUS_LEG,
    N_MUS_ROWS,
    N_POINTS,
    N_Q,
    N_STATE,
    NV,
    Q_PHI_L,
    Q_PHI_R,
    Q_THETA,
    QD0,
    SC_ANKLE_K,
    SC_ANKLE_MAX,
    SC_ANKLE_MIN,
    SC_BEARING,
    SC_CRANK_INERTIA,
    SC_DAMP_ANKLE,
    SC_DAMP_HIP,
    SC_DAMP_KNEE,
    SC_GRAVITY,
    SC_K0,
    SC_KNEE_EXT_K,
    SC_KNEE_EXT_LIMIT,
    SC_LOAD_MODE,
    SC_MUSCLES_ON,
    SC_OMEGA_MIN,
    SC_OMEGA_REF,
    SC_POWER,
    SC_RAMP_RAD,
    SC_SCALE,
    SC_TAU_ACT,
    SC_TAU_DEACT,
    SC_Z00,
    TV_LMT,
    TV_R,
    VEC_BIAS,
    VEC_QDD,
)
from cyclecli.model.musclegeometry import mtu_length_and_moment_arms_into
from cyclecli.model.musculotendon.simd import tendon_forces_and_fiber_velocities_into
from cyclecli.model.tabulation import interpolate_legs, tabulated_kinematics, tabulated_mass_and_bias

NO_TABLE = np.zeros((1, 1, 4, NV))
"""Table nodes of the exact geometry path (never read: the empty :data:`NO_GRID` selects the exact routines)."""
NO_GRID = np.zeros(0)
"""Empty table grid: the right-hand side evaluates the exact leg geometry."""
NO_CLAMP = np.array([-np.inf, np.inf])
"""Excitation window of a variable-step integrator: no clamping, excitations at the current crank angle."""

MODEL_FIELDS = ("geo", "tx_table", "ty_table", "com_local", "mass", "inertia", "sc", "horner_codes", "coefficients",
                "muscle_params", "curve_params", "group_index", "table_nodes", "table_grid")
"""Members of the model bundle, in the order of :meth:`cyclecli.model.simulate.CompiledModel.bundle`."""
M_GEO, M_TXT, M_TYT, M_SC = (MODEL_FIELDS.index(k) for k in ("geo", "tx_table", "ty_table", "sc"))
M_HCODES, M_COEFS, M_MP, M_CP, M_GIDX = (MODEL_FIELDS.index(k) for k in ("horner_codes", "coefficients",
                                                                        "muscle_params", "curve_params",
                                                                        "group_index"))
WORK_FIELDS = ("z", "zd", "zdd_c", "jz", "pos", "jac", "acc_c", "mus", "ma", "tau", "tau_mus", "mm", "vec", "tv")
"""Members of the work bundle, in the order of :func:`new_work`."""
W_Z, W_ZD, W_MUS, W_MA = (WORK_FIELDS.index(k) for k in ("z", "zd", "mus", "ma"))
W_TAU, W_TAU_MUS, W_VEC, W_TV = (WORK_FIELDS.index(k) for k in ("tau", "tau_mus", "vec", "tv"))


def new_work():
    """Work arrays of one simulation (allocated once per simulation, reused by every right-hand side call).

    Plain numpy, not compiled: allocation in a compiled function costs compile time (one specialisation of
    ``np.zeros`` per array rank) and nothing at run time.

    Returns
    -------
    tuple of ndarray
        ``(z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv)``, the work bundle.
    """
    z = np.zeros((2, 3))
    zd = np.zeros((2, 3))
    zdd_c = np.zeros((2, 3))
    jz = np.zeros((2, 3, 2))
    pos = np.zeros((2, N_POINTS, 2))
    jac = np.zeros((2, N_POINTS, 2, 3))
    acc_c = np.zeros((2, N_POINTS, 2))
    mus = np.zeros((N_MUS_ROWS, N_MUS))  # rows MUS_* (cyclecli.model.layout)
    ma = np.zeros((2, N_MUS_LEG, 3))
    tau = np.zeros((2, 3))
    tau_mus = np.zeros((2, 3))
    mm = np.zeros((3, 3))
    vec = np.zeros((3, 3))  # rows VEC_*
    tv = np.zeros((2, NV))  # interpolated leg table values
    return z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv


def exc_array(pattern) -> np.ndarray:
    """The packed excitation array (3, 9) of a pattern: rows ``EXC_ONSET``, ``EXC_OFFSET`` (rad),
    ``EXC_MAGNITUDE``.
    """
    on, off, mag = pattern.arrays_rad()
    return np.ascontiguousarray(np.vstack([on, off, mag]))


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def passive_torques_into(sc, z, zd, tau):
    """Joint damping, optional linear springs and the passive joint stops of both legs into ``tau`` (N m)."""
    for leg in range(2):
        tau[leg, 0] = -sc[SC_DAMP_HIP] * zd[leg, 0]
        tau[leg, 1] = -sc[SC_DAMP_KNEE] * zd[leg, 1]
        tau[leg, 2] = -sc[SC_DAMP_ANKLE] * zd[leg, 2]
        for j in range(3):
            tau[leg, j] -= sc[SC_K0 + j] * (z[leg, j] - sc[SC_Z00 + j])
        # passive knee-extension stop (ligaments, posterior capsule): one-sided quadratic spring
        d = sc[SC_KNEE_EXT_LIMIT] - z[leg, 1]
        if d > 0.0:
            tau[leg, 1] += sc[SC_KNEE_EXT_K] * d * d
        # passive ankle stops at the ends of the range of motion
        d = sc[SC_ANKLE_MIN] - z[leg, 2]
        if d > 0.0:
            tau[leg, 2] += sc[SC_ANKLE_K] * d * d
        d = z[leg, 2] - sc[SC_ANKLE_MAX]
        if d > 0.0:
            tau[leg, 2] -= sc[SC_ANKLE_K] * d * d


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _muscle_rates(y, dy, fresh_u, exc, clamp, tabbed, mdl, wk):
    """Musculotendon part of :func:`rhs_into`: fibre and activation rates into ``dy``, the muscle joint torques
    into ``tau_mus`` and added to ``tau`` (work bundle ``wk``, after the kinematics).
    """
    sc, hcodes, coefs, mp, cp, gidx = mdl[M_SC], mdl[M_HCODES], mdl[M_COEFS], mdl[M_MP], mdl[M_CP], mdl[M_GIDX]
    z, zd, mus, ma, tau, tau_mus, tv = wk[W_Z], wk[W_ZD], wk[W_MUS], wk[W_MA], wk[W_TAU], wk[W_TAU_MUS], wk[W_TV]
    # no array views below (each costs an atomic reference count increment and decrement)
    for leg in range(2):
        o = leg * N_MUS_LEG
        if tabbed:
            for m in range(N_MUS_LEG):
                mus[MUS_LMT, o + m] = tv[leg, TV_LMT + m]
                for j in range(3):
                    ma[leg, m, j] = tv[leg, TV_R + 3 * m + j]
        else:
            mtu_length_and_moment_arms_into(hcodes, coefs, sc[SC_SCALE], z[leg, 0], z[leg, 1], z[leg, 2], mus,
                                            MUS_LMT, o, ma, leg)
        for m in range(N_MUS_LEG):
            mus[MUS_VMT, o + m] = -(ma[leg, m, 0] * zd[leg, 0] + ma[leg, m, 1] * zd[leg, 1]
                                    + ma[leg, m, 2] * zd[leg, 2])
    tendon_forces_and_fiber_velocities_into(N_MUS, mus, MUS_LMT, 0, y, FIBER0, ACT0, mp, cp, mus, MUS_FORCE, MUS_VM)
    for leg in range(2):
        o = leg * N_MUS_LEG
        for m in range(N_MUS_LEG):
            f = mus[MUS_FORCE, o + m]
            for j in range(3):
                tau_mus[leg, j] += ma[leg, m, j] * f
        for j in range(3):
            tau[leg, j] += tau_mus[leg, j]
    # the fixed-step integrators keep each step within one block (clamp finite, sharp blocks): u is then
    # constant over the step and computed at its first evaluation only, mid-block, never on an edge, where
    # rounding of the angle (and of theta + pi for the left leg) could select the neighbouring block
    in_block = clamp[CLAMP_LO] > -1e300 and sc[SC_RAMP_RAD] <= 0.0
    if fresh_u or not in_block:
        th_u = 0.5 * (clamp[CLAMP_LO] + clamp[CLAMP_HI]) if in_block else y[Q_THETA]
        excitations_at(th_u, exc[EXC_ONSET], exc[EXC_OFFSET], exc[EXC_MAGNITUDE], gidx, mus[MUS_U],
                       sc[SC_RAMP_RAD])
    for i in range(N_MUS):
        dy[ACT0 + i] = activation_rate_scalar(mus[MUS_U, i], y[ACT0 + i], sc[SC_TAU_ACT], sc[SC_TAU_DEACT])
        dy[FIBER0 + i] = mus[MUS_VM, i]


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def rhs_into(y, dy, fresh_u, exc, clamp, mdl, wk):
    """dy/dt of the 66-state model into ``dy``.

    The diagonal fibre Jacobian that the experimental ROS2 / ETDRK4 integrators need is not computed here
    (:func:`cyclecli.model.experimental.fiber_stiffness_into`, called after this function), so the default path
    neither compiles nor runs the stiffness kernel.

    ``mdl`` and ``wk`` are the model and work bundles (module docstring). ``fresh_u`` requests the excitations;
    otherwise those of the previous call are reused when the crank angle is clamped to one block (the later
    stages of a fixed step).

    The excitations are evaluated at the crank angle clamped to ``[clamp[CLAMP_LO], clamp[CLAMP_HI]]``: the fixed-step
    integrators keep each step between two excitation edges and clamp so that no stage sees the next block.

    With a table (``tgrid`` not empty) the leg geometry is interpolated (:mod:`~cyclecli.model.tabulation`);
    then ``pos``, ``jac``, ``acc_c`` and ``zdd_c`` are not filled (the record needs the exact kinematics).

    Returns the largest loop residual (m); NaN or > 1e-9 means the configuration is not reachable.
    """
    geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs, mp, cp, gidx, tab, tgrid = mdl
    z, zd, zdd_c, jz, pos, jac, acc_c, mus, ma, tau, tau_mus, mm, vec, tv = wk
    qd = y[QD0:QD0 + N_Q]
    tabbed = tgrid.shape[0] > 0 and interpolate_legs(tab, tgrid, y[Q_THETA], y[Q_PHI_R], y[Q_PHI_L], tv)
    if tabbed:
        res = 0.0
        tabulated_kinematics(tv, y[QD0 + Q_THETA], y[QD0 + Q_PHI_L], y[QD0 + Q_PHI_R], z, zd, jz)
    else:
        res = legs_kinematics_q(y[Q_THETA], y[Q_PHI_L], y[Q_PHI_R], y[QD0 + Q_THETA], y[QD0 + Q_PHI_L],
                                y[QD0 + Q_PHI_R], geo, txt, tyt, com, z, zd, zdd_c, jz, pos, jac, acc_c)
    for leg in range(2):
        for j in range(3):
            tau_mus[leg, j] = 0.0
    passive_torques_into(sc, z, zd, tau)
    if sc[SC_MUSCLES_ON] > 0.5:
        _muscle_rates(y, dy, fresh_u, exc, clamp, tabbed, mdl, wk)
    else:
        for i in range(2 * N_MUS):
            dy[FIBER0 + i] = 0.0
        for i in range(N_MUS):
            mus[MUS_FORCE, i] = 0.0
            mus[MUS_DVDL, i] = 0.0
    bias = vec[VEC_BIAS]
    qdd = vec[VEC_QDD]
    if tabbed:
        tabulated_mass_and_bias(tv, qd, sc[SC_CRANK_INERTIA], sc[SC_GRAVITY], tau, jz, mm, bias)
    else:
        mass_and_bias(qd, mass, inertia, sc[SC_CRANK_INERTIA], sc[SC_GRAVITY], tau, jz, zdd_c, jac, acc_c, pos, mm,
                      bias)
    bias[Q_THETA] += crank_load_torque(qd[Q_THETA], int(sc[SC_LOAD_MODE]), sc[SC_POWER], sc[SC_OMEGA_REF],
                                       sc[SC_OMEGA_MIN], sc[SC_BEARING])
    solve3(mm, bias, qdd)
    for i in range(N_Q):
        dy[i] = qd[i]
        dy[QD0 + i] = qdd[i]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def initial_guesses(y0, geo, txt, tyt, z):
    """Two-link starting points of both loop solvers at the state ``y0`` (written into ``z[leg, :2]``)."""
    for leg in range(2):
        theta = y0[Q_THETA] + (0.0 if leg == 0 else math.pi)
        ip = Q_PHI_R if leg == 0 else Q_PHI_L
        z[leg, 0], z[leg, 1] = initial_guess(theta, y0[ip], geo, txt, tyt)


class RightHandSide:
    """The model's ``dy/dt = f(t, y)`` for a given excitation pattern (the public form of :func:`rhs_into`).

    Parameters
    ----------
    compiled : CompiledModel
        From :func:`cyclecli.model.simulate.compile_model`.
    pattern : ExcitationPattern
    y0 : ndarray, shape (66,)
        The state at which the loop solvers are warm-started (the initial state of an integration).
    exact : bool
        Exact leg geometry even when the compiled model is tabulated (the Radau reference does this).

    Attributes
    ----------
    work : tuple of ndarray
        The work bundle (:func:`new_work`) the last call filled (joint angles, muscle forces, ...).
    residual_m : float
        Largest loop residual of the last call (m); NaN or > 1e-9 means an unreachable configuration.

    Notes
    -----
    Excitations are evaluated at the current crank angle (no block window; see :func:`rhs_into`). Each call
    allocates its result; the compiled integrators call :func:`rhs_into` directly.
    """

    def __init__(self, compiled, pattern, /, *, y0, exact=False):
        self.exc = exc_array(pattern)
        self.bundle = compiled.bundle(exact=exact)
        self.work = new_work()
        self.residual_m = math.nan
        initial_guesses(np.ascontiguousarray(y0, dtype=np.float64), compiled.geo, compiled.tx_table,
                        compiled.ty_table, self.work[W_Z])

    def into(self, y, dy, /):
        """Evaluate at the contiguous float64 state ``y`` into ``dy``; returns the loop residual (m)."""
        self.residual_m = rhs_into(y, dy, True, self.exc, NO_CLAMP, self.bundle, self.work)
        return self.residual_m

    def __call__(self, t, y, /):
        """``dy/dt`` (66,) at the state ``y`` (the model is autonomous: ``t`` is not used)."""
        dy = np.empty(N_STATE)
        self.into(np.ascontiguousarray(y), dy)
        return dy
