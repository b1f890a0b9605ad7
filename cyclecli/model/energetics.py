r"""Power and steady state of one simulated crank revolution: the ONE place these numbers are computed.

:func:`revolution_energetics` reads the full-resolution history of a :func:`cyclecli.model.simulate.simulate`
result and returns, for one revolution (default the last, the 4th of NH98's four), a
:class:`RevolutionEnergetics` record: mean cadence, mean crank power, summed musculotendon and fibre power, brake
power, the powers of gravity and of the passive joint structures, and the change in the system's kinetic energy.

Power balance (exact in this model, Lagrange's equations of NH98 eq. 3 dotted with q')
--------------------------------------------------------------------------------------
With ``T = 1/2 q'^T M(q) q'`` (segments of both legs + crank, which carries the load-equivalent inertia and the
pedal masses, :mod:`cyclecli.model.dynamics`) and ``V`` the gravitational potential,

.. math:: \frac{d(T + V)}{dt} = P_{mus} + P_{pass} + P_{load},

* :math:`P_{mus} = \sum_{30} -F_T v_{MT}` (tendon force times musculotendon shortening velocity, both legs): the
  muscles' joint torques dotted with the joint rates, since :math:`v_{MT} = -r^T \dot z`;
* :math:`P_{pass} = \sum_{legs} \tau_{pass}^T \dot z`: viscous joint damping and the passive joint stops
  (:class:`cyclecli.model.model.JointLimitsTable`), both legs;
* :math:`P_{load} = \tau_{load}\,\dot\theta`: crank-load (brake) torque plus bearing friction
  (:mod:`cyclecli.model.crankload`), negative.

Over a revolution, :math:`\Delta T = W_{mus} + W_{pass} + W_{grav} + W_{load}` with :math:`W_{grav} = -\Delta V`.
The powers are integrated with the trapezoid rule over the integrator's history rows, so the balance closes to
the integration error (``balance_residual_J``; tested in ``tests/test_model_energetics.py``).

The crank power :math:`(T_R + T_L)\,\dot\theta` (the crank torques of both pedal forces, what a crank power meter
reads) is what the legs deliver to the crank; the brake power is :math:`-\overline{\tau_{load}\dot\theta}`
(positive, absorbed by the ergometer and the bearing). Fibre power is :math:`\sum -F_T v_M / \cos\alpha` (fibre
force along the fibre times fibre shortening velocity); it differs from the musculotendon power by the rate of
change of the tendons' elastic energy.

Steady state: NH98 simulated four revolutions "to assure that initial start-up transients had decayed" and
enforced the cadence constraint on the fourth "when the simulation had reached its steady state". We call a
revolution steady when :math:`|\Delta T|` is at most :data:`STEADY_STATE_TOLERANCE` (2 %) of the work the legs
deliver per revolution (mean crank power x period); the criterion is ours, the paper gives none.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from cyclecli.conventions import crank_torque

STEADY_STATE_TOLERANCE = 0.02
"""Largest |delta KE| over a revolution, as a fraction of the work per revolution, for a steady state."""


@dataclasses.dataclass(frozen=True)
class RevolutionEnergetics:
    """Power and energy record of one crank revolution (SI units; means over the revolution's period).

    Attributes
    ----------
    revolution : int
        1-based index of the revolution.
    period_s : float
    mean_cadence_rpm : float
        60 / period.
    crank_power_W : float
        Mean of ``(T_R + T_L) theta'``: both pedals' crank torques times crank speed.
    muscle_power_W : float
        Mean of the sum over the 30 musculotendons of ``-F_T v_MT`` (positive when generating).
    fiber_power_W : float
        Mean of the sum over the 30 fibres of ``-F_T v_M / cos(alpha)``.
    brake_power_W : float
        Mean power absorbed by the crank load and bearing, ``-mean(tau_load theta')`` (positive).
    passive_power_W : float
        Mean power of joint damping and passive joint stops, both legs (negative: dissipated).
    gravity_power_W : float
        ``-delta V / period``.
    kinetic_energy_start_J, kinetic_energy_end_J, delta_kinetic_energy_J : float
        System kinetic energy ``1/2 q'^T M(q) q'`` at the start and end of the revolution and its change.
    potential_energy_start_J, potential_energy_end_J : float
        Gravitational potential energy (zero at the crank centre).
    work_per_revolution_J : float
        ``crank_power_W * period_s``.
    delta_kinetic_energy_fraction : float
        ``delta_kinetic_energy_J / work_per_revolution_J``.
    steady_state : bool
        ``|delta_kinetic_energy_fraction| <= steady_state_tolerance``.
    steady_state_tolerance : float
    balance_residual_J : float
        ``delta KE - (W_mus + W_pass + W_grav + W_load)``: integration error of the power balance.
    """

    revolution: int
    period_s: float
    mean_cadence_rpm: float
    crank_power_W: float
    muscle_power_W: float
    fiber_power_W: float
    brake_power_W: float
    passive_power_W: float
    gravity_power_W: float
    kinetic_energy_start_J: float
    kinetic_energy_end_J: float
    delta_kinetic_energy_J: float
    potential_energy_start_J: float
    potential_energy_end_J: float
    work_per_revolution_J: float
    delta_kinetic_energy_fraction: float
    steady_state: bool
    steady_state_tolerance: float
    balance_residual_J: float

    def to_dict(self) -> dict:
        """JSON-ready mapping of the fields."""
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else (int(v) if k == "revolution" else float(v)))
                for k, v in dataclasses.asdict(self).items()}


def passive_joint_torques(z, zd, sc, /) -> np.ndarray:
    """Passive joint torques of the compiled right-hand side (damping, linear springs, joint stops).

    Parameters
    ----------
    z, zd : ndarray, shape (..., 3)
        Joint angles (hip flexion, knee flexion, ankle dorsiflexion; rad) and rates (rad/s).
    sc : ndarray
        Scalar parameters of :class:`cyclecli.model.simulate.CompiledModel` (layout ``SC``,
        :mod:`cyclecli.model.layout`).

    Returns
    -------
    ndarray, shape (..., 3)
        N m along (hip flexion, knee flexion, ankle dorsiflexion), the same law as
        :func:`cyclecli.model.rhs.passive_torques_into`.
    """
    from cyclecli.model.layout import SC

    z = np.asarray(z, dtype=float)
    zd = np.asarray(zd, dtype=float)
    damp = np.array([sc[SC["damp_hip"]], sc[SC["damp_knee"]], sc[SC["damp_ankle"]]])
    k = np.array([sc[SC["k_hip"]], sc[SC["k_knee"]], sc[SC["k_ankle"]]])
    z0 = np.array([sc[SC["z0_hip"]], sc[SC["z0_knee"]], sc[SC["z0_ankle"]]])
    tau = -damp * zd - k * (z - z0)
    d_knee = np.maximum(sc[SC["knee_ext_limit"]] - z[..., 1], 0.0)
    tau[..., 1] += sc[SC["knee_ext_k"]] * d_knee ** 2
    d_pf = np.maximum(sc[SC["ankle_min"]] - z[..., 2], 0.0)
    d_df = np.maximum(z[..., 2] - sc[SC["ankle_max"]], 0.0)
    tau[..., 2] += sc[SC["ankle_k"]] * (d_pf ** 2 - d_df ** 2)
    return tau


def _trapezoid(t, y):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def revolution_energetics(model, result, /, *, revolution: int = -1, compiled=None,
                          steady_state_tolerance: float = STEADY_STATE_TOLERANCE) -> RevolutionEnergetics:
    """Powers and kinetic-energy change of one revolution of a simulation (see the module docstring).

    Parameters
    ----------
    model : BicycleRiderModel
        The model that was simulated.
    result : cyclecli.model.simulate.SimulationResult
        A full simulation (its ``history`` holds the muscle blocks).
    revolution : int
        0-based index of the revolution (negative counts from the end; default the last completed one).
    compiled : CompiledModel, optional
        The packed model the simulation used (default ``compile_model(model)``, what ``simulate`` uses).
    steady_state_tolerance : float
        Fraction of the work per revolution that |delta KE| may reach in a steady state.

    Returns
    -------
    RevolutionEnergetics

    Raises
    ------
    ValueError
        If the requested revolution was not completed.
    """
    from cyclecli.model import dynamics as D
    from cyclecli.model.layout import SC_GRAVITY
    from cyclecli.model.musculotendon.curves import pennation_cosine
    from cyclecli.model.musculotendon.parameters import MP_THICKNESS
    from cyclecli.model.simulate import compile_model

    cm = compile_model(model) if compiled is None else compiled
    sc = cm.sc
    h = result.history
    t = np.asarray(result.time_s, dtype=float)
    theta = np.asarray(h["theta"], dtype=float)
    n_done = int(np.floor((theta[-1] - theta[0]) / (2 * math.pi) + 1e-9)) if theta.size > 1 else 0
    r = revolution + n_done if revolution < 0 else revolution
    if not 0 <= r < n_done:
        raise ValueError(f"revolution {revolution} was not completed ({n_done} revolutions simulated)")
    a, b = theta[0] + 2 * math.pi * r, theta[0] + 2 * math.pi * (r + 1)
    ta, tb = (float(v) for v in np.interp([a, b], theta, t))
    inside = (t > ta) & (t < tb)
    ts = np.r_[ta, t[inside], tb]

    def on_span(v):
        """Values at the revolution's start, its interior history rows and its end (linear in time)."""
        v = np.asarray(v, dtype=float)
        if v.ndim == 1:
            return np.r_[np.interp(ta, t, v), v[inside], np.interp(tb, t, v)]
        return np.vstack([[np.interp(ta, t, c) for c in v.T], v[inside], [np.interp(tb, t, c) for c in v.T]])

    q = on_span(np.column_stack([h["theta"], h["phi_L"], h["phi_R"]]))
    qd = on_span(np.column_stack([h["theta_d"], h["phi_L_d"], h["phi_R_d"]]))
    omega = qd[:, 0]
    # joint angles and rates of both legs from the loop closure at every row
    ws = D.Workspace()
    D._init_guess(model, q[0], ws)
    z = np.empty((ts.size, 2, 3))
    zd = np.empty((ts.size, 2, 3))
    geo = (model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local)
    kin = np.empty(ts.size)
    pot = np.empty(ts.size)
    gravity = float(sc[SC_GRAVITY])
    for i in range(ts.size):
        res = D.legs_kinematics(q[i], qd[i], *geo, *ws.arrays())
        if not res < 1e-6:
            raise ValueError(f"loop not closable at t = {ts[i]:.4f} s (residual {res:.2e} m)")
        z[i], zd[i] = ws.z, ws.zd
        kin[i], pot[i] = D.mechanical_energy(qd[i], model.mass_kg, model.inertia_kgm2, model.crank_inertia_kgm2,
                                             gravity, ws.jz, ws.jac, ws.pos)
    p_pass = np.sum(passive_joint_torques(z, zd, sc) * zd, axis=(1, 2))
    force = on_span(h["force_N"])
    p_mus = np.sum(-force * on_span(h["mt_velocity_m_s"]), axis=1)
    if cm.muscles is not None:
        # the thickness and curves the simulation ran with (not the literature defaults)
        cosa = pennation_cosine(on_span(h["fiber_length_m"]), thickness_m=np.asarray(cm.muscle_params)[:, MP_THICKNESS],
                                curves=cm.hill_curves)
        p_fib = np.sum(-force * on_span(h["fiber_velocity_m_s"]) / cosa, axis=1)
    else:
        p_fib = np.zeros(ts.size)
    p_load = on_span(h["load_torque"]) * omega
    f_r = on_span(np.column_stack([h["fx_R"], h["fy_R"]]))
    f_l = on_span(np.column_stack([h["fx_L"], h["fy_L"]]))
    torque = (crank_torque(f_r, crank_angle_rad=q[:, 0], crank_length_m=model.crank_length_m)
              + crank_torque(f_l, crank_angle_rad=q[:, 0] + math.pi, crank_length_m=model.crank_length_m))
    p_crank = torque * omega
    period = tb - ta
    w_mus, w_pass, w_load = _trapezoid(ts, p_mus), _trapezoid(ts, p_pass), _trapezoid(ts, p_load)
    w_grav = -(pot[-1] - pot[0])
    d_kin = float(kin[-1] - kin[0])
    crank_power = _trapezoid(ts, p_crank) / period
    work = crank_power * period
    frac = d_kin / work if work != 0 else math.inf
    return RevolutionEnergetics(
        revolution=r + 1, period_s=period, mean_cadence_rpm=60.0 / period, crank_power_W=crank_power,
        muscle_power_W=w_mus / period, fiber_power_W=_trapezoid(ts, p_fib) / period, brake_power_W=-w_load / period,
        passive_power_W=w_pass / period, gravity_power_W=w_grav / period, kinetic_energy_start_J=float(kin[0]),
        kinetic_energy_end_J=float(kin[-1]), delta_kinetic_energy_J=d_kin, potential_energy_start_J=float(pot[0]),
        potential_energy_end_J=float(pot[-1]), work_per_revolution_J=work, delta_kinetic_energy_fraction=frac,
        steady_state=bool(abs(frac) <= steady_state_tolerance), steady_state_tolerance=float(steady_state_tolerance),
        balance_residual_J=d_kin - (w_mus + w_pass + w_grav + w_load))


__all__ = ["STEADY_STATE_TOLERANCE", "RevolutionEnergetics", "passive_joint_torques",
           "revolution_energetics"]
