"""Forward simulation: energy conservation, integration accuracy, steady state, inverse-dynamics agreement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import reference_kinematics as R
from scipy.integrate import solve_ivp, trapezoid

from cyclecli.model import dynamics as D
from cyclecli.model import experimental as E
from cyclecli.model import kinematics as K
from cyclecli.model import layout as LY
from cyclecli.model import simulate as S
from cyclecli.model.batch import simulate_batch
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.model import CrankLoadMode, FrictionTable, KneeModel, KneeTable, load_model
from cyclecli.model.rhs import RightHandSide
from cyclecli.model.tabulation import Geometry

GROUPS = {"PSOAS": (200, 340, 0.3), "GMAX": (340, 130, 0.5), "VAS": (300, 110, 0.5), "HAMS": (10, 240, 0.3),
          "SOL": (350, 132, 0.4), "BFsh": (160, 300, 0.3), "GAS": (20, 260, 0.3), "RF": (240, 100, 0.3),
          "TA": (270, 80, 0.15)}


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def pattern():
    return ExcitationPattern.from_groups(GROUPS)


@pytest.fixture(scope="module")
def reference(model, pattern):
    return S.simulate(model, pattern, integrator="rk4")


def _rms_rel(a, b):
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2))


def test_fused_leg_kernel_equals_the_separate_routes(model):
    args = (model.geo, model.knee.tx_table, model.knee.ty_table)
    for th, ph, thd, phd in [(0.3, -0.2, 9.4, 1.0), (2.5, 0.1, 8.0, -2.0), (4.9, -0.4, 10.0, 3.0)]:
        z1 = np.zeros(3)
        z1[:2] = K.initial_guess(th, ph, *args)
        K.solve_loop(th, ph, *args, z1)
        jz1, zd1, zc1 = np.zeros((3, 2)), np.zeros(3), np.zeros(3)
        R.loop_rates(th, ph, thd, phd, z1, *args, jz1, zd1, zc1)
        pos1, jac1, acc1 = np.zeros((7, 2)), np.zeros((7, 2, 3)), np.zeros((7, 2))
        R.leg_chain(z1, zd1, *args, model.com_local, pos1, jac1, acc1)
        z2 = np.zeros(3)
        z2[:2] = K.initial_guess(th, ph, *args)
        jz2, zd2, zc2 = np.zeros((3, 2)), np.zeros(3), np.zeros(3)
        pos2, jac2, acc2 = np.zeros((7, 2)), np.zeros((7, 2, 3)), np.zeros((7, 2))
        res = R.leg_state(th, ph, thd, phd, *args, model.com_local, z2, zd2, zc2, jz2, pos2, jac2, acc2)
        assert res < 1e-12
        for a, b in [(z1, z2), (jz1, jz2), (zd1, zd2), (zc1, zc2), (pos1, pos2), (jac1, jac2), (acc1, acc2)]:
            np.testing.assert_allclose(a, b, atol=1e-10)


@pytest.mark.parametrize(("geometry", "bound"), [(Geometry.EXACT, 1e-6), (Geometry.TABULATED, 3e-5)])
def test_energy_is_conserved_without_muscles_damping_and_load(model, geometry, bound):
    """Muscles off, no damping, no load, no friction: total energy constant (rtol 1e-10 reference solver).

    Linear joint springs (a conservative potential, included in the energy) keep the passive linkage away from
    the straight-knee singularity; the crank carries only its own and the pedals' inertia, so the legs exchange
    a large fraction of their energy with the crank. The energy is computed with the exact geometry; the
    tabulated equations of motion (interpolated mass matrix and velocity terms) conserve it to 1.0e-5 of the
    largest kinetic energy over the 2 s (measured), the exact ones to better than 1e-6.
    """
    t = model.tables
    m0 = model.replace(friction=FrictionTable(0.0, 0.0, 0.0),
                       crank_load=dataclasses.replace(t.crank_load, mode=CrankLoadMode.NONE,
                                                      bearing_damping_Nms_per_rad=0.0, equivalent_inertia_kgm2=0.0))
    cm = S.compile_model(m0, muscles_on=False, geometry=geometry)
    k, zr = 30.0, np.radians([75.0, 80.0, 5.0])
    cm.sc[LY.SC_K0:LY.SC_K0 + 3] = k
    cm.sc[LY.SC_Z00:LY.SC_Z00 + 3] = zr
    cm.sc[LY.SC_KNEE_EXT_K] = 0.0  # the joint stops are not in the energy below
    cm.sc[LY.SC_ANKLE_K] = 0.0
    pat = ExcitationPattern.silent()
    y0 = S.initial_state(m0, pat, compiled=cm)
    f = RightHandSide(cm, pat, y0=y0)

    sol = solve_ivp(f, (0.0, 2.0), y0, method="DOP853", rtol=1e-10, atol=1e-10)
    assert sol.status == 0
    energy = []
    ws = D.Workspace()
    for y in sol.y.T:
        kin, pot = D.energy(m0, y[:3], y[3:6])
        _, ws = D.accelerations(m0, y[:3], y[3:6])
        energy.append((kin, pot + 0.5 * k * np.sum((ws.z - zr) ** 2)))
    energy = np.array(energy)
    total = energy.sum(axis=1)
    assert np.ptp(energy[:, 0]) > 5.0  # energy is really exchanged
    assert np.ptp(total) / energy[:, 0].max() < bound


def test_power_balance_with_muscles_and_load(model, reference):
    """Over the last revolution: muscle work + damping work + load work = change of mechanical energy."""
    h = reference.history
    t = reference.time_s
    th = h["theta"]
    sel = th >= th[-1] - 2 * math.pi - 1e-12
    # power delivered by the musculotendons of both legs: tendon force times shortening velocity
    p_mus = -(h["force_N"] * h["mt_velocity_m_s"]).sum(axis=1)
    p_load = h["load_torque"] * h["theta_d"]
    # joint damping: recorded for the right leg; over a whole revolution the left leg does the same work
    p_damp = 2.0 * sum(h[f"tau_damp_{j}_R"] * h[f"{j}_d_R"] for j in ("hip", "knee", "ankle"))
    ts = t[sel]
    w_mus, w_load, w_damp = (trapezoid(p[sel], ts) for p in (p_mus, p_load, p_damp))
    e0 = sum(D.energy(model, reference.state[sel][0, :3], reference.state[sel][0, 3:6]))
    e1 = sum(D.energy(model, reference.state[sel][-1, :3], reference.state[sel][-1, 3:6]))
    assert w_mus > 30.0 and w_damp < 0.0  # the muscles do real work (48 J with SIMM curves and eq. 2)
    assert abs(w_mus + w_damp + w_load - (e1 - e0)) < 0.005 * abs(w_load)


RK4_1MS_TOLERANCE = {"hip_moment_Nm": 0.012}
"""The hip moment at the 1 ms RK4 step (issue 21's rider): measured 0.93 % of RMS against Radau on the test pattern
(0.38 % on the example; every other tracked quantity <= 0.15 %). Table 1's gluteus maximus on gluteus maximus 3's
path works at 1.04-1.30 l_o with passive force, with a 0.145 m tendon for 0.144 m fibres: a fibre state whose time
constant is near RK4's stability limit at 1 ms (its force is 7 N RMS, 49 N at worst, off the 0.25 ms solution),
so the error is not of 4th order (halving the step cuts it 280-fold) and ETDRK4 (0.01 %) does not have it."""


def test_fast_path_agrees_with_radau(model, pattern, reference):
    ref = S.simulate(model, pattern, integrator="radau", rtol=1e-8, atol=1e-10)
    etd = S.simulate(model, pattern, integrator="etdrk4", step_s=0.001)
    assert ref.ok and reference.ok and etd.ok
    for key in S.TRACKED_KEYS:
        err = _rms_rel(reference.last_revolution[key], ref.last_revolution[key])
        assert err < RK4_1MS_TOLERANCE.get(key, 0.005), f"{key}: {100 * err:.3f} % of RMS"
        err = _rms_rel(etd.last_revolution[key], ref.last_revolution[key])
        assert err < 0.005, f"etdrk4 {key}: {100 * err:.3f} % of RMS"


def test_fast_path_agrees_with_radau_on_the_shipped_example(model):
    """The example excitations have more, and closer, block edges than the test pattern (it was 0.8 % off before
    the excitations were evaluated mid-block)."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model.model import DEFAULT_MODEL_FILE

    pat = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml")
    ref = S.simulate(model, pat, integrator="radau", rtol=1e-8, atol=1e-10)
    fast = S.simulate(model, pat)
    assert ref.ok and fast.ok
    for key in S.TRACKED_KEYS:
        err = _rms_rel(fast.last_revolution[key], ref.last_revolution[key])
        assert err < 0.005, f"{key}: {100 * err:.3f} % of RMS"


def test_rk4_converges_at_fourth_order(model):
    """Halving the step cuts the error 16-fold for a smooth problem (> 3.5 is asked: the kinks of the tendon and
    passive curves cost some order locally: the SIMM tendon spline starts with slope 3.4 F0 per unit strain at
    slack, a kink in the right-hand side). The block excitations jump, and the hard
    stop of the fibre length is a discontinuity of the right-hand side: handled wrongly (an edge evaluated on the
    wrong side, a stop overshoot that persists), either leaves an O(h) error and a ratio near 2."""
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model.model import DEFAULT_MODEL_FILE

    pat = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml")
    runs = {h: S.simulate(model, pat, integrator="rk4", step_s=h) for h in (0.001, 0.0005, 0.00025)}
    assert all(r.ok for r in runs.values())
    fine = runs[0.00025].last_revolution
    for key in S.TRACKED_KEYS:
        e1 = _rms_rel(runs[0.001].last_revolution[key], fine[key])
        e2 = _rms_rel(runs[0.0005].last_revolution[key], fine[key])
        # measured up to 0.13 % (knee moment), hip moment 0.38 % (RK4_1MS_TOLERANCE)
        assert e1 < (5e-3 if key in RK4_1MS_TOLERANCE else 1.5e-3), f"{key}: {100 * e1:.4f} % at 1 ms"
        assert e1 / e2 > 3.5, f"{key}: error ratio {e1 / e2:.1f} for halving the step"


def test_etdrk4_is_rk4_for_the_mechanics(model):
    """With the muscles off the diagonal linear part is zero for the mechanics, so ETDRK4 is classical RK4."""
    cm = S.compile_model(model, muscles_on=False)
    pat = ExcitationPattern.silent()
    y0 = S.initial_state(model, pat, compiled=cm)
    a = S.simulate(model, pat, integrator="rk4", compiled=cm, initial=y0, revolutions=1)
    b = S.simulate(model, pat, integrator="etdrk4", compiled=cm, initial=y0, revolutions=1)
    # the passive model falls over later (rounding differences then grow): compare the first 0.2 s
    np.testing.assert_allclose(b.state[:200, :6], a.state[:200, :6], rtol=0, atol=1e-10)


def test_phi_functions_match_their_closed_forms():
    for z in (-700.0, -30.0, -2.0, -1.0000001, -0.9999999, -0.3, -1e-6, 0.0, 1e-6, 0.5, 0.9999999, 1.0000001, 3.0):
        e, p1, p2, p3 = E.phi_functions(z)
        assert e == pytest.approx(math.exp(z), rel=1e-14, abs=1e-300)
        if abs(z) > 0.1:
            assert p1 == pytest.approx(math.expm1(z) / z, rel=1e-13)
            assert p2 == pytest.approx((math.expm1(z) - z) / z ** 2, rel=1e-12)
            assert p3 == pytest.approx((math.expm1(z) - z - z * z / 2) / z ** 3, rel=1e-10)
        else:  # series: phi_k(0) = 1/k!
            assert (p1, p2, p3) == pytest.approx((1.0, 0.5, 1 / 6), rel=1e-6)


def test_last_revolution_independent_of_initial_state(model, pattern, reference):
    y_alt = S.initial_state(model, pattern, pedal_angle_offset_deg=4.0, activation=0.0)
    alt = S.simulate(model, pattern, initial=y_alt)
    assert alt.ok
    for key in S.TRACKED_KEYS:
        err = _rms_rel(alt.last_revolution[key], reference.last_revolution[key])
        assert err < 0.01, f"{key}: {100 * err:.2f} %"


def test_batch_equals_simulate(model, pattern, reference):
    x = pattern.to_vector()
    silent = ExcitationPattern.silent().to_vector()
    res = simulate_batch(model, np.stack([x, silent, x]))
    assert res.tracked.shape == (3, 7, 100)
    assert res.ok[0] and res.ok[2]
    for i, key in enumerate(S.TRACKED_KEYS):
        np.testing.assert_allclose(res.tracked[0, i], reference.last_revolution[key], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(res.tracked[0], res.tracked[2])
    assert res.mean_cadence_rpm[0] == pytest.approx(reference.cadence_rpm_per_revolution[-1], rel=2e-3)
    # no muscles against a 225 W brake: the flywheel (84 kg m^2) slows down
    assert (not res.ok[1]) or res.mean_cadence_rpm[1] < reference.cadence_rpm_per_revolution[-1] - 2.0


def test_inverse_dynamics_recovers_the_models_joint_moments(model, pattern, reference):
    """Route 1: leg_inverse_dynamics on the model's kinematics and pedal forces (what `simulate` reports).
    Route 2: the model's own joint torques (muscles + damping) along hip, knee, ankle.

    Ankle: both are the moment about the ankle pin. Knee: the Delp knee translates, so the moment about the
    tibia origin is the generalised knee torque plus the knee force times the translation rate,
    ``M = F . R(a1) t'(knee) - tau_knee``. Hip: exact with a pin knee (the thigh then is a rigid body with the
    inverse-dynamics thigh's COM), within 5 % of the peak with the moving knee centre.
    """
    from cyclecli.inverse.dynamics import leg_inverse_dynamics

    def routes(sim, m):
        h = sim.history
        points = {p: {k: np.stack([h[f"{p}_{k}_x"], h[f"{p}_{k}_y"]], axis=-1) for k in ("pos", "vel", "acc")}
                  for p in ("hip", "knee", "ankle", "pedal")}
        idr = leg_inverse_dynamics(points=points, pedal_force_xy_N=np.stack([h["fx_R"], h["fy_R"]], axis=-1),
                                   segments=m.segments, gravity_m_s2=9.80665)
        tau = np.stack([h[f"tau_mus_{j}_R"] + h[f"tau_damp_{j}_R"] for j in ("hip", "knee", "ankle")], axis=-1)
        return idr, tau, h

    idr, tau, _ = routes(reference, model)  # tabulated geometry (the default): consistent to 2e-3 of the peak
    assert np.abs(idr.ankle_moment_Nm + tau[:, 2]).max() < 2e-3 * np.abs(tau[:, 2]).max()
    reference = S.simulate(model, pattern, integrator="rk4", geometry=Geometry.EXACT)
    idr, tau, h = routes(reference, model)
    np.testing.assert_allclose(idr.ankle_moment_Nm, -tau[:, 2], atol=1e-8)
    a1 = model.geo[2] + h["hip_R"]
    _, _, dtx, dty, _, _ = model.knee.tibia_origin(h["knee_R"], scale=model.geo[8])
    rt = np.stack([np.cos(a1) * dtx - np.sin(a1) * dty, np.sin(a1) * dtx + np.cos(a1) * dty], axis=-1)
    np.testing.assert_allclose(idr.knee_moment_Nm, np.sum(idr.knee_force_N * rt, axis=-1) - tau[:, 1], atol=1e-8)
    # hip: the inverse-dynamics thigh puts its COM on the moving hip-knee line (up to ~1 cm from the femur's)
    last_rev = h["theta"] >= h["theta"][-1] - 2 * math.pi
    dev = np.abs(idr.hip_moment_Nm + tau[:, 0])[last_rev]
    assert dev.max() < 0.05 * np.abs(tau[last_rev, 0]).max()
    # the reported last-revolution curves are this inverse dynamics on the crank-angle grid
    last = reference.last_revolution
    np.testing.assert_allclose(last["ankle_moment_Nm"], np.interp(np.radians(last["crank_angle_deg"]) + h["theta"][0]
                                                                  + 2 * math.pi * 3, h["theta"], idr.ankle_moment_Nm),
                               atol=2e-3)

    pin = model.replace(knee=KneeTable(kinematics=KneeModel.PIN))
    sim = S.simulate(pin, pattern, revolutions=2, geometry=Geometry.EXACT)
    assert sim.ok
    idr, tau, _ = routes(sim, pin)
    for name, j in (("hip_moment_Nm", 0), ("knee_moment_Nm", 1), ("ankle_moment_Nm", 2)):
        np.testing.assert_allclose(getattr(idr, name), -tau[:, j], atol=1e-8)
    # tabulated equations of motion: the recorded pedal force is solved from the exact leg equations with the
    # interpolated accelerations, consistent to the interpolation error (measured 4e-4 of the peak moment)
    sim = S.simulate(pin, pattern, revolutions=2)
    idr, tau, _ = routes(sim, pin)
    for name, j in (("hip_moment_Nm", 0), ("knee_moment_Nm", 1), ("ankle_moment_Nm", 2)):
        assert np.abs(getattr(idr, name) + tau[:, j]).max() < 2e-3 * np.abs(tau[:, j]).max(), name


def test_reported_curves_are_plausible(reference):
    last = reference.last_revolution
    assert last["crank_angle_deg"][0] == 0.0 and last["crank_angle_deg"][-1] == pytest.approx(356.4)
    assert 80.0 < reference.cadence_rpm_per_revolution[-1] < 100.0
    # pushing down in the downstroke
    down = (last["crank_angle_deg"] > 60) & (last["crank_angle_deg"] < 150)
    assert np.all(last["pedal_force_y_N"][down] < 0)
    assert last["crank_torque_Nm"][down].mean() > 10.0
    assert last["muscle_force_N"].shape == (100, 30)
    assert np.all(last["positive_work_J"] >= 0) and np.all(last["negative_work_J"] <= 0)
