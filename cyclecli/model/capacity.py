r"""Moment capacity of the model's leg over a crank cycle: what the muscles can do at each joint and crank angle.

At given cycle kinematics (crank angle, cadence and the pedal angle along the cycle) the right leg's joint angles
follow from the model's closed loop (:mod:`cyclecli.model.kinematics`), its musculotendon lengths, moment arms
and lengthening velocities from the model's path polynomials (:mod:`cyclecli.model.musclegeometry`), and each
actuator's tendon force from the model's Hill model (:mod:`cyclecli.model.musculotendon`): the fibre length is
the one at which tendon and fibre forces balance at that musculotendon length
(:func:`~cyclecli.model.musculotendon.equilibrium.equilibrium_fiber_lengths`), either isometric (fibre velocity 0)
or with the whole musculotendon velocity of the cycle taken up by the fibre (force-velocity and damping at
:math:`v_M = v_{MT}\cos\alpha`), and the tendon force at that state is the model's
(:func:`~cyclecli.model.musculotendon.kernels.musculotendon_outputs`). A muscle's moment about joint j is
:math:`-r_j F_T` in the package's "positive in extension" sign (:mod:`cyclecli.conventions`), with the model's
moment arm :math:`r_j = -\partial L/\partial q_j` along hip flexion, knee flexion and ankle dorsiflexion.

Capacity (per joint, per crank angle, per route):

* **extensor capacity** ``E_j``: every muscle whose moment at joint j is extensor at full activation, every other
  muscle at zero activation (its passive force still acts);
* **flexor capacity** ``F_j`` (negative): every flexor of joint j at full activation, every other muscle passive;
* **passive moment** ``P_j``: all muscles at zero activation.

Because a muscle's tendon force at equilibrium grows with its activation (with the fibre velocity fixed), any
activation pattern in [0, 1] gives a muscle moment between ``F_j`` and ``E_j`` at every joint (the tests check
it). The three joints' bounds are not reachable together: a biarticular muscle is counted at both joints it
crosses, e.g. the hamstrings in the hip extensor and the knee flexor capacity, which the upstroke cannot use at
once (it needs hip and knee flexion).

Unweighting moments :math:`\tau_u`: the joint torques that move the leg through the cycle kinematics with zero
force on the pedal (Fx = Fy = 0): the leg carries its own weight and inertia. They are the muscular counterpart
of the "non-muscular" pedal force of Kautz & Hull (1993), the pedal force the leg's gravity and inertia produce
with zero joint moments. In the model's generalised coordinates ``z`` (hip, knee, ankle) the open chain with the
pedal's reaction gives (:func:`cyclecli.model.dynamics.pedal_force`)
:math:`\sum_s [m_s J_s^T (a_s - g) + I_s w_s^T \alpha_s] = \tau - J_P^T F`, so :math:`\tau_u` is the left side
and the joint torques that produce a pedal force F are :math:`\tau_u + J_P^T F`.

Everything is the model's generalised torque along its own joint coordinates; with the Delp knee (moving tibia
origin) the knee moment about the tibia origin that inverse dynamics reports differs from it by the knee force
times the translation rate, and the hip by the thigh's COM offset from the hip-knee line (tests/test_model_simulate.py
measures both); the ankle is exact.

References
----------
Kautz SA, Hull ML (1993) A theoretical basis for interpreting the force applied to the pedal in cycling.
J Biomech 26:155-165.
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state cycling
using a forward dynamic model. J Biomech Eng 120:334-341.
Zajac FE (1989) Muscle and tendon: properties, models, scaling, and application to biomechanics and motor
control. Crit Rev Biomed Eng 17:359-411.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from cyclecli.model.dynamics import Workspace
from cyclecli.model.kinematics import initial_guess, legs_state_at
from cyclecli.model.layout import (
    ANKLE,
    FEMUR_COM,
    FOOT_COM,
    HIP,
    KNEE,
    N_MUS_LEG,
    PEDAL,
    SC_GRAVITY,
    SC_SCALE,
    TIBIA_COM,
)
from cyclecli.model.musclegeometry import mtu_length_and_moment_arms
from cyclecli.model.musculotendon.equilibrium import equilibrium_fiber_lengths
from cyclecli.model.musculotendon.kernels import musculotendon_outputs
from cyclecli.model.musculotendon.parameters import MP_OPTIMAL_FIBER_LENGTH

JOINTS = ("hip", "knee", "ankle")
"""Joint order of every (..., 3) array here: the model's coordinates hip flexion, knee flexion, ankle
dorsiflexion; moments are reported positive in extension (hip and knee extension, ankle plantarflexion)."""

CHAIN_POINTS = (HIP, KNEE, ANKLE, PEDAL)
"""Rows of the model's point arrays in :attr:`LegCycle.point_position_m` (hip, knee, ankle, pedal spindle)."""
_SEGMENTS = (FEMUR_COM, TIBIA_COM, FOOT_COM)
_SEGMENT_ANGLE = np.array([[1.0, 0.0, 0.0], [1.0, -1.0, 0.0], [1.0, -1.0, 1.0]])
"""Angular Jacobians of femur, tibia and foot with respect to z (as in :mod:`cyclecli.model.dynamics`)."""


class Route(enum.StrEnum):
    """How a muscle's fibre length is found at the cycle's musculotendon length."""

    ISOMETRIC = "isometric"
    """Tendon/fibre equilibrium with fibre velocity 0 (force-length only)."""
    SHORTENING = "shortening"
    """Equilibrium with the cycle's musculotendon velocity taken up by the fibre (force-length and force-velocity:
    less force where the muscle shortens, more where it lengthens)."""


@dataclasses.dataclass(frozen=True)
class CycleKinematics:
    """Right-leg crank and pedal kinematics over one cycle (constant cadence).

    Attributes
    ----------
    crank_angle_rad, pedal_angle_rad : ndarray, shape (n,)
        Crank angle (0 at TDC, pedaling direction positive) and pedal angle (toe-up positive), rad.
    cadence_rad_s : float
        Crank angular velocity (the crank angular acceleration is taken as zero).
    pedal_velocity_rad_s, pedal_acceleration_rad_s2 : ndarray, shape (n,)
        Time derivatives of the pedal angle.
    """

    crank_angle_rad: np.ndarray
    pedal_angle_rad: np.ndarray
    cadence_rad_s: float
    pedal_velocity_rad_s: np.ndarray
    pedal_acceleration_rad_s2: np.ndarray


def cycle_kinematics(crank_angle_rad, pedal_angle_rad, /, *, cadence_rad_s) -> CycleKinematics:
    """Kinematics of a periodic pedal-angle curve sampled on a uniform crank-angle grid over one revolution.

    The pedal angle's crank-angle derivatives are periodic central differences (second order); with a constant
    cadence ``w``, ``phi' = w dphi/dtheta`` and ``phi'' = w^2 d2phi/dtheta2``.
    """
    th = np.asarray(crank_angle_rad, dtype=float)
    ph = np.asarray(pedal_angle_rad, dtype=float)
    n = th.size
    if th.shape != ph.shape or th.ndim != 1 or n < 8:
        raise ValueError("crank and pedal angles must be arrays of the same shape (n,), n >= 8")
    step = 2.0 * np.pi / n
    if not np.allclose(np.diff(th), step, atol=1e-9):
        raise ValueError("crank angles must be a uniform grid over one revolution")
    d1 = (np.roll(ph, -1) - np.roll(ph, 1)) / (2.0 * step)
    d2 = (np.roll(ph, -1) - 2.0 * ph + np.roll(ph, 1)) / step**2
    w = float(cadence_rad_s)
    return CycleKinematics(th, ph, w, w * d1, w * w * d2)


@dataclasses.dataclass(frozen=True)
class LegCycle:
    """The model's right leg along the cycle (axis 0: crank-angle sample).

    Attributes
    ----------
    joint_angle_rad, joint_velocity_rad_s : ndarray, shape (n, 3)
        Hip flexion, knee flexion, ankle dorsiflexion and their rates.
    mt_length_m, mt_velocity_m_s : ndarray, shape (n, 15)
        Musculotendon lengths and lengthening velocities (``MUSCLE_NAMES`` order).
    moment_arm_m : ndarray, shape (n, 15, 3)
        ``r_j = -dL/dq_j`` (positive: the muscle flexes the hip or knee, dorsiflexes the ankle).
    unweighting_torque_Nm : ndarray, shape (n, 3)
        Generalised joint torques along z for zero pedal force (module docstring).
    pedal_jacobian_m : ndarray, shape (n, 2, 3)
        ``J_P = d(pedal spindle)/dz``: the torques that produce a pedal force F are ``tau_u + J_P^T F``.
    point_position_m, point_velocity_m_s, point_acceleration_m_s2 : ndarray, shape (n, 4, 2)
        Hip, knee (tibia origin), ankle and pedal spindle (:data:`CHAIN_POINTS`; global frame), for inverse dynamics.
    loop_residual_m : ndarray, shape (n,)
    """

    joint_angle_rad: np.ndarray
    joint_velocity_rad_s: np.ndarray
    mt_length_m: np.ndarray
    mt_velocity_m_s: np.ndarray
    moment_arm_m: np.ndarray
    unweighting_torque_Nm: np.ndarray
    pedal_jacobian_m: np.ndarray
    point_position_m: np.ndarray
    point_velocity_m_s: np.ndarray
    point_acceleration_m_s2: np.ndarray
    loop_residual_m: np.ndarray

    def torque_for_pedal_force(self, pedal_force_xy_N, /) -> np.ndarray:
        """Generalised joint torques (n, 3) that produce the pedal force (n, 2) (foot on pedal, global, N)."""
        f = np.asarray(pedal_force_xy_N, dtype=float)
        return self.unweighting_torque_Nm + np.einsum("nci,nc->ni", self.pedal_jacobian_m, f)


def leg_cycle(cm, kinematics: CycleKinematics, /) -> LegCycle:
    """Joint kinematics, musculotendon geometry and unweighting torques of the right leg of a compiled model.

    Parameters
    ----------
    cm : cyclecli.model.simulate.CompiledModel
        The model at the bike fit to check (geometry, segments and muscle polynomials are read from it).
    kinematics : CycleKinematics

    Returns
    -------
    LegCycle
    """
    k = kinematics
    n = k.crank_angle_rad.size
    ws = Workspace()
    z, zd, zdd_c, jz, pos, jac, acc_c = ws.arrays()
    z[0, 0], z[0, 1] = initial_guess(k.crank_angle_rad[0], k.pedal_angle_rad[0], cm.geo, cm.tx_table, cm.ty_table)
    out_z, out_zd = np.empty((n, 3)), np.empty((n, 3))
    lmt, arm = np.empty((n, N_MUS_LEG)), np.empty((n, N_MUS_LEG, 3))
    tau_u, jp, res = np.empty((n, 3)), np.empty((n, 2, 3)), np.empty(n)
    pts = np.empty((3, n, len(CHAIN_POINTS), 2))  # position, velocity, acceleration
    gravity = np.array([0.0, -float(cm.sc[SC_GRAVITY])])
    scale = float(cm.sc[SC_SCALE])
    for i in range(n):
        res[i] = legs_state_at(0, k.crank_angle_rad[i], k.pedal_angle_rad[i], k.cadence_rad_s,
                               k.pedal_velocity_rad_s[i], cm.geo, cm.tx_table, cm.ty_table, cm.com_local, z, zd,
                               zdd_c, jz, pos, jac, acc_c)
        if not res[i] < 1e-9:  # lost the branch: restart from the two-link solution (as dynamics does)
            z[0, 0], z[0, 1] = initial_guess(k.crank_angle_rad[i], k.pedal_angle_rad[i], cm.geo, cm.tx_table,
                                             cm.ty_table)
            res[i] = legs_state_at(0, k.crank_angle_rad[i], k.pedal_angle_rad[i], k.cadence_rad_s,
                                   k.pedal_velocity_rad_s[i], cm.geo, cm.tx_table, cm.ty_table, cm.com_local, z,
                                   zd, zdd_c, jz, pos, jac, acc_c)
        # z'' = J_z q'' + z''_c with q'' = (0, phi''): constant cadence
        zdd = jz[0, :, 1] * k.pedal_acceleration_rad_s2[i] + zdd_c[0]
        out_z[i], out_zd[i] = z[0], zd[0]
        mtu_length_and_moment_arms(cm.exponents, cm.coefficients, scale, z[0, 0], z[0, 1], z[0, 2], lmt[i], arm[i])
        # the open chain's inverse dynamics with zero pedal force (the left side of dynamics.pedal_force)
        t = np.zeros(3)
        for s, row in enumerate(_SEGMENTS):
            a_s = acc_c[0, row] + jac[0, row] @ zdd
            alpha = _SEGMENT_ANGLE[s] @ zdd
            t += cm.mass[s] * (jac[0, row].T @ (a_s - gravity)) + cm.inertia[s] * alpha * _SEGMENT_ANGLE[s]
        tau_u[i] = t
        jp[i] = jac[0, PEDAL]
        for p, row in enumerate(CHAIN_POINTS):
            pts[:, i, p] = pos[0, row], jac[0, row] @ zd[0], acc_c[0, row] + jac[0, row] @ zdd
    vmt = -np.einsum("nmj,nj->nm", arm, out_zd)
    return LegCycle(out_z, out_zd, lmt, vmt, arm, tau_u, jp, *pts, res)


@dataclasses.dataclass(frozen=True)
class MuscleForces:
    """Right-leg actuators at given activations along the cycle (axis 0 sample, axis 1 ``MUSCLE_NAMES``).

    Attributes
    ----------
    activation : ndarray, shape (n, 15)
    fiber_length_m, fiber_length_norm : ndarray, shape (n, 15)
        Equilibrium fibre length and l_M / l_o.
    fiber_velocity_m_s : ndarray, shape (n, 15)
        The model's fibre velocity at that state (0 for the isometric route).
    tendon_force_N, active_force_N, passive_force_N : ndarray, shape (n, 15)
        Tendon force and the fibre's active and passive parts (model's :func:`musculotendon_outputs`).
    moment_Nm : ndarray, shape (n, 15, 3)
        Each muscle's moment at hip, knee, ankle, positive in extension (``-r F_T``).
    """

    activation: np.ndarray
    fiber_length_m: np.ndarray
    fiber_length_norm: np.ndarray
    fiber_velocity_m_s: np.ndarray
    tendon_force_N: np.ndarray
    active_force_N: np.ndarray
    passive_force_N: np.ndarray
    moment_Nm: np.ndarray


def muscle_forces(cm, leg: LegCycle, activation, /, *, route: Route) -> MuscleForces:
    """Tendon forces and moments of the right leg's actuators at ``activation`` (scalar or (n, 15)).

    The fibre length solves the model's tendon/fibre equilibrium at each sample's musculotendon length, with
    fibre velocity 0 (``ISOMETRIC``) or the musculotendon velocity (``SHORTENING``); the force is the model's
    tendon force at that state, with the model's parameters (``cm.muscle_params``, right-leg rows) and curves.
    """
    route = Route(route)
    n = leg.mt_length_m.shape[0]
    act = np.broadcast_to(np.asarray(activation, dtype=float), (n, N_MUS_LEG))
    mp = np.tile(np.asarray(cm.muscle_params)[:N_MUS_LEG], (n, 1))
    lmt = leg.mt_length_m.ravel()
    vmt = leg.mt_velocity_m_s.ravel() if route is Route.SHORTENING else None
    lm = equilibrium_fiber_lengths(lmt, act.ravel(), muscle_params=mp, curve_params=cm.curve_params, vmt_m_s=vmt)
    out = musculotendon_outputs(lmt, lm, act.ravel(), muscle_params=mp, curve_params=cm.curve_params)
    shape = (n, N_MUS_LEG)
    force = out["tendon_force_N"].reshape(shape)
    lm = lm.reshape(shape)
    return MuscleForces(activation=np.array(act), fiber_length_m=lm,
                        fiber_length_norm=lm / np.asarray(cm.muscle_params)[:N_MUS_LEG, MP_OPTIMAL_FIBER_LENGTH],
                        fiber_velocity_m_s=out["fiber_velocity_m_s"].reshape(shape), tendon_force_N=force,
                        active_force_N=out["active_force_N"].reshape(shape),
                        passive_force_N=out["passive_force_N"].reshape(shape),
                        moment_Nm=-leg.moment_arm_m * force[:, :, None])


@dataclasses.dataclass(frozen=True)
class RouteCapacity:
    """Capacity of one :class:`Route` (moments positive in extension, shape (n, 3) over hip, knee, ankle).

    Attributes
    ----------
    extensor_Nm, flexor_Nm : ndarray, shape (n, 3)
        Net moment with the joint's extensors (flexors) at full activation and the other muscles passive.
    passive_Nm : ndarray, shape (n, 3)
        All muscles at zero activation.
    full : MuscleForces
        Every muscle at full activation.
    passive : MuscleForces
        Every muscle at zero activation.
    """

    extensor_Nm: np.ndarray
    flexor_Nm: np.ndarray
    passive_Nm: np.ndarray
    full: MuscleForces
    passive: MuscleForces


def route_capacity(cm, leg: LegCycle, /, *, route: Route) -> RouteCapacity:
    """:class:`RouteCapacity` of one route (module docstring)."""
    full = muscle_forces(cm, leg, 1.0, route=route)
    passive = muscle_forces(cm, leg, 0.0, route=route)
    # a muscle recruits for the extensor side of joint j where its full-activation moment there is extensor
    ext_side = full.moment_Nm > 0.0
    extensor = np.where(ext_side, full.moment_Nm, passive.moment_Nm).sum(axis=1)
    flexor = np.where(full.moment_Nm < 0.0, full.moment_Nm, passive.moment_Nm).sum(axis=1)
    return RouteCapacity(extensor_Nm=extensor, flexor_Nm=flexor, passive_Nm=passive.moment_Nm.sum(axis=1),
                         full=full, passive=passive)


@dataclasses.dataclass(frozen=True)
class MomentCapacity:
    """What :func:`moment_capacity` computed (moments positive in extension; axis 0 the crank-angle sample).

    Attributes
    ----------
    kinematics : CycleKinematics
    leg : LegCycle
    routes : dict
        :class:`Route` -> :class:`RouteCapacity`.
    unweighting_Nm : ndarray, shape (n, 3)
        Joint moments for zero pedal force (``-tau_u``).
    lifts : dict
        :class:`Route` -> :class:`PedalLift`.
    """

    kinematics: CycleKinematics
    leg: LegCycle
    routes: dict
    unweighting_Nm: np.ndarray
    lifts: dict

    def moment_for_pedal_force(self, pedal_force_xy_N, /) -> np.ndarray:
        """Joint moments (n, 3), positive in extension, that produce the pedal force (n, 2) at these kinematics."""
        return -self.leg.torque_for_pedal_force(pedal_force_xy_N)


def moment_capacity(cm, kinematics: CycleKinematics, /) -> MomentCapacity:
    """Capacity of both routes, passive moments and unweighting moments of the right leg over the cycle.

    Raises
    ------
    ValueError
        When the leg's loop does not close at some sample (the model cannot reach the pedal there).
    """
    leg = leg_cycle(cm, kinematics)
    if not np.all(leg.loop_residual_m < 1e-9):
        bad = int(np.argmax(~(leg.loop_residual_m < 1e-9)))
        raise ValueError(f"the leg's loop does not close at crank angle "
                         f"{np.degrees(kinematics.crank_angle_rad[bad]):.1f} deg "
                         f"(residual {leg.loop_residual_m[bad]:.2e} m)")
    routes = {r: route_capacity(cm, leg, route=r) for r in Route}
    lifts = {r: pedal_lift(cm, leg, routes[r], route=r) for r in Route}
    return MomentCapacity(kinematics=kinematics, leg=leg, routes=routes, unweighting_Nm=-leg.unweighting_torque_Nm,
                          lifts=lifts)


@dataclasses.dataclass(frozen=True)
class PedalLift:
    """The most upward pedal force the leg's muscles can produce at each sample, all joints at once.

    Attributes
    ----------
    pedal_force_y_N : ndarray, shape (n,)
        Largest Fy (foot on pedal, up positive) of any activation pattern in [0, 1], with the moments linear in
        activation between the passive and the full-activation moment of each muscle (rigid-tendon reading); NaN
        where no pattern can hold the pedal angle's equation.
    pedal_force_x_N : ndarray, shape (n,)
        Fx of that optimum.
    activation : ndarray, shape (n, 15)
        The optimal pattern (right-leg muscles, ``MUSCLE_NAMES`` order).
    exact_pedal_force_N : ndarray, shape (n, 2)
        The pedal force of that pattern with the model's equilibrium forces (not linearised): the least-squares
        pedal force of :func:`cyclecli.model.dynamics.pedal_force` for the exact muscle torques.
    strength_gain_N : ndarray, shape (n, 15)
        dFy_max / d(upper activation bound) of each muscle (the programme's bound marginals): the Fy gained per
        one more full-activation active moment of that muscle (e.g. doubling its active force), locally.
    passive_gain_N : ndarray, shape (n, 15)
        Change of Fy_max if that muscle's passive moment were removed (equality marginals times the passive
        moment), locally.
    """

    pedal_force_y_N: np.ndarray
    pedal_force_x_N: np.ndarray
    activation: np.ndarray
    exact_pedal_force_N: np.ndarray
    strength_gain_N: np.ndarray
    passive_gain_N: np.ndarray


def pedal_lift(cm, leg: LegCycle, capacity: RouteCapacity, /, *, route: Route) -> PedalLift:
    r"""Largest upward pedal force at each sample: a linear programme over the activations.

    Notes
    -----
    Joint moments (positive in extension) of a pattern ``a``: :math:`M(a) = P + \sum_m a_m (M^{full}_m -
    M^{pas}_m)`; the pedal force F they produce at these kinematics satisfies
    :math:`-M(a) = \tau_u + J_P^T F` (three equations: two fix F, the third is the foot's rotation about the
    pedal spindle). Maximise :math:`F_y` over :math:`a \in [0, 1]^{15}` and free F. All three joints are served
    by one pattern, so a biarticular muscle cannot count at both joints where its two moments conflict.
    """
    from scipy.optimize import linprog

    n = leg.mt_length_m.shape[0]
    delta = capacity.full.moment_Nm - capacity.passive.moment_Nm  # (n, 15, 3)
    fy, fx = np.full(n, np.nan), np.full(n, np.nan)
    act = np.full((n, N_MUS_LEG), np.nan)
    strength, passive = np.full((n, N_MUS_LEG), np.nan), np.full((n, N_MUS_LEG), np.nan)
    cost = np.zeros(N_MUS_LEG + 2)
    cost[-1] = -1.0  # maximise Fy
    bounds = [(0.0, 1.0)] * N_MUS_LEG + [(None, None), (None, None)]
    for i in range(n):
        a_eq = np.hstack([delta[i].T, leg.pedal_jacobian_m[i].T])  # (3, 17): M(a) + J_P^T F = -tau_u - P
        b_eq = -leg.unweighting_torque_Nm[i] - capacity.passive_Nm[i]
        sol = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
        if sol.status == 0:
            act[i] = np.clip(sol.x[:N_MUS_LEG], 0.0, 1.0)
            fx[i], fy[i] = sol.x[N_MUS_LEG], sol.x[N_MUS_LEG + 1]
            # the objective is -Fy: marginals are d(-Fy)/d(bound) and d(-Fy)/d(b_eq)
            strength[i] = -sol.upper.marginals[:N_MUS_LEG]
            # removing muscle m's passive moment p_m raises b_eq by p_m
            passive[i] = -capacity.passive.moment_Nm[i] @ sol.eqlin.marginals
    ok = np.isfinite(fy)
    exact = np.full((n, 2), np.nan)
    if ok.any():
        m = muscle_forces(cm, leg, np.where(ok[:, None], act, 0.0), route=route).moment_Nm.sum(axis=1)
        jp = leg.pedal_jacobian_m
        rhs = np.einsum("nci,ni->nc", jp, -m - leg.unweighting_torque_Nm)
        f = np.linalg.solve(np.einsum("nci,ndi->ncd", jp, jp), rhs[:, :, None])[:, :, 0]
        exact[ok] = f[ok]
    return PedalLift(pedal_force_y_N=fy, pedal_force_x_N=fx, activation=act, exact_pedal_force_N=exact,
                     strength_gain_N=strength, passive_gain_N=passive)


@dataclasses.dataclass(frozen=True)
class Shortfall:
    """A crank-angle range where a demanded moment lies beyond the capacity of one side of a joint.

    Attributes
    ----------
    joint : str
        One of :data:`JOINTS`.
    side : str
        ``"extensor"`` or ``"flexor"``.
    demand : str
        Name of the demanded moment (e.g. ``"target"``, ``"unweighting"``).
    start_deg, end_deg : float
        First and last crank angle of the range (grid samples, deg; may wrap through 0).
    worst_Nm : float
        Largest excess of the demand over the capacity in the range (N m, > 0).
    worst_at_deg : float
    demand_Nm, capacity_Nm : float
        Demand and capacity at the worst sample.
    """

    joint: str
    side: str
    demand: str
    start_deg: float
    end_deg: float
    worst_Nm: float
    worst_at_deg: float
    demand_Nm: float
    capacity_Nm: float


def shortfalls(crank_angle_deg, demand_Nm, extensor_Nm, flexor_Nm, /, *, demand: str) -> list[Shortfall]:
    """The ranges where ``demand_Nm`` (n, 3) exceeds ``extensor_Nm`` or falls below ``flexor_Nm`` (n, 3).

    Contiguous runs of samples on the periodic grid (a run through 360/0 deg is one range).
    """
    deg = np.asarray(crank_angle_deg, dtype=float)
    d, e, f = (np.asarray(a, dtype=float) for a in (demand_Nm, extensor_Nm, flexor_Nm))
    found = []
    for j, joint in enumerate(JOINTS):
        for side, excess in (("extensor", d[:, j] - e[:, j]), ("flexor", f[:, j] - d[:, j])):
            cap = e[:, j] if side == "extensor" else f[:, j]
            for run in periodic_runs(excess > 0.0):
                k = run[int(np.argmax(excess[run]))]
                found.append(Shortfall(joint=joint, side=side, demand=demand, start_deg=float(deg[run[0]]),
                                       end_deg=float(deg[run[-1]]), worst_Nm=float(excess[k]),
                                       worst_at_deg=float(deg[k]), demand_Nm=float(d[k, j]),
                                       capacity_Nm=float(cap[k])))
    return found


def periodic_runs(mask, /) -> list[np.ndarray]:
    """Index arrays of the runs of True in a periodic boolean array."""
    mask = np.asarray(mask, dtype=bool)
    n = mask.size
    if mask.all():
        return [np.arange(n)]
    if not mask.any():
        return []
    start = int(np.argmin(mask))  # a False sample: runs cannot wrap past it
    order = (np.arange(n) + start) % n
    runs, cur = [], []
    for i in order:
        if mask[i]:
            cur.append(i)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return runs
