"""Closed-loop kinematics and equations of motion of the bicycle-rider model: physics checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import reference_kinematics as R

from cyclecli.errors import UserInputError
from cyclecli.model import dynamics as D
from cyclecli.model import kinematics as K
from cyclecli.model.model import load_model

G = 9.80665


@pytest.fixture(scope="module")
def model():
    return load_model()


def _solve(model, th, ph):
    z = np.zeros(3)
    z[:2] = K.initial_guess(th, ph, model.geo, model.knee.tx_table, model.knee.ty_table)
    res = K.solve_loop(th, ph, model.geo, model.knee.tx_table, model.knee.ty_table, z)
    return z, res


POSTURES = [(0.0, -0.2), (0.7, -0.3), (1.6, 0.15), (3.1, -0.05), (4.4, -0.45), (5.6, -0.3)]


@pytest.mark.parametrize("th,ph", POSTURES)
def test_loop_closes_and_pedal_is_on_the_crank(model, th, ph):
    z, res = _solve(model, th, ph)
    assert res < 1e-12
    pos = np.zeros((K.N_POINTS, 2))
    R.leg_chain(z, np.zeros(3), model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local, pos,
                np.zeros((K.N_POINTS, 2, 3)), np.zeros((K.N_POINTS, 2)))
    r = model.crank_length_m
    np.testing.assert_allclose(pos[K.PEDAL], [r * math.sin(th), r * math.cos(th)], atol=1e-11)
    # the foot angle is the pedal angle (pedal_to_foot_angle = 0 in the shipped model)
    foot = model.geo[2] + z[0] - z[1] + z[2]
    assert foot == pytest.approx(ph - model.geo[7], abs=1e-12)


@pytest.mark.parametrize("th,ph", POSTURES)
def test_loop_jacobian_and_convective_terms_match_finite_differences(model, th, ph):
    z, _ = _solve(model, th, ph)
    jz, zd, zc = np.zeros((3, 2)), np.zeros(3), np.zeros(3)
    thd, phd = 9.4, -3.0
    R.loop_rates(th, ph, thd, phd, z, model.geo, model.knee.tx_table, model.knee.ty_table, jz, zd, zc)
    h = 1e-6
    fd = np.c_[(_solve(model, th + h, ph)[0] - _solve(model, th - h, ph)[0]) / (2 * h),
               (_solve(model, th, ph + h)[0] - _solve(model, th, ph - h)[0]) / (2 * h)]
    np.testing.assert_allclose(jz, fd, atol=1e-8)
    np.testing.assert_allclose(zd, jz @ [thd, phd], atol=1e-12)
    hh = 1e-4  # second difference along the path (theta + thd t, phi + phd t): z'' with zero q''
    zpp = (_solve(model, th + thd * hh, ph + phd * hh)[0] - 2 * z + _solve(model, th - thd * hh, ph - phd * hh)[0])
    np.testing.assert_allclose(zc, zpp / hh ** 2, rtol=1e-5, atol=1e-3)


def test_chain_jacobian_and_convective_accelerations_match_finite_differences(model):
    z = np.radians([80.0, 95.0, 12.0])
    zd = np.array([1.5, -4.0, 3.0])
    args = (model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local)

    def chain(zz):
        pos, jac, acc = np.zeros((K.N_POINTS, 2)), np.zeros((K.N_POINTS, 2, 3)), np.zeros((K.N_POINTS, 2))
        R.leg_chain(zz, zd, *args, pos, jac, acc)
        return pos, jac, acc

    pos, jac, acc = chain(z)
    h = 1e-6
    fd = np.stack([(chain(z + h * e)[0] - chain(z - h * e)[0]) / (2 * h) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(jac, fd, atol=1e-9)
    hh = 1e-4
    fdd = (chain(z + zd * hh)[0] - 2 * pos + chain(z - zd * hh)[0]) / hh ** 2
    np.testing.assert_allclose(acc, fdd, atol=2e-6)


def test_equations_of_motion_are_lagranges_equations(model):
    """M q'' = -M' q' + dT/dq - dV/dq, with M and V differentiated numerically (an independent route)."""
    q = np.array([0.7, -0.3, -0.2])
    qd = np.array([9.0, 2.0, -3.0])
    qdd, ws = D.accelerations(model, q, qd)
    h = 1e-6
    dm = [(D.mass_matrix(model, q + h * e, workspace=ws) - D.mass_matrix(model, q - h * e, workspace=ws)) / (2 * h)
          for e in np.eye(3)]
    mdot = sum(dm[i] * qd[i] for i in range(3))
    dt = np.array([0.5 * qd @ dm[i] @ qd for i in range(3)])

    def pot(qq):
        return D.energy(model, qq, np.zeros(3), workspace=ws)[1]

    dv = np.array([(pot(q + h * e) - pot(q - h * e)) / (2 * h) for e in np.eye(3)])
    rhs = -mdot @ qd + dt - dv
    np.testing.assert_allclose(qdd, np.linalg.solve(D.mass_matrix(model, q, workspace=ws), rhs), rtol=1e-6,
                               atol=1e-6)


def test_mass_matrix_is_kinetic_energy_and_positive_definite(model):
    q = np.array([2.0, 0.1, -0.4])
    qd = np.array([8.0, -1.0, 2.5])
    mm = D.mass_matrix(model, q)
    assert np.all(np.linalg.eigvalsh(mm) > 0)
    np.testing.assert_allclose(mm, mm.T, atol=1e-14)
    kin, _ = D.energy(model, q, qd)
    assert kin == pytest.approx(0.5 * qd @ mm @ qd, rel=1e-12)


def _gravity_torques(model, ws):
    """Joint torques that hold each open-chain leg against gravity: tau = -sum_s m_s J_s^T g."""
    tau = np.zeros((2, 3))
    for leg in range(2):
        for s, row in enumerate((K.FEMUR_COM, K.TIBIA_COM, K.FOOT_COM)):
            tau[leg] += model.mass_kg[s] * G * ws.jac[leg, row, 1, :]
    return tau


@pytest.mark.parametrize("theta", [0.3, 2.0, 4.0])
def test_static_equilibrium_under_gravity(model, theta):
    """Joint torques balancing gravity leave the model at rest with zero pedal forces."""
    q = np.array([theta, -0.25, 0.05])
    _, ws = D.accelerations(model, q, np.zeros(3))
    tau = _gravity_torques(model, ws)
    qdd, ws = D.accelerations(model, q, np.zeros(3), joint_torque_Nm=tau, workspace=ws)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-10)
    for leg in range(2):
        fx, fy = D.pedal_force(leg, qdd, model.mass_kg, model.inertia_kgm2, G, tau, ws.jz, ws.zdd_c, ws.jac,
                               ws.acc_c)
        assert abs(fx) < 1e-8 and abs(fy) < 1e-8
    # without them the legs push on the pedals with their weight: the vertical pedal force of a leg at rest with
    # the crank held is between zero and minus the leg's weight
    tau0 = np.zeros((2, 3))
    ddq = np.zeros(3)
    _, ws = D.accelerations(model, q, np.zeros(3), workspace=ws)
    fx, fy = D.pedal_force(0, ddq, model.mass_kg, model.inertia_kgm2, G, tau0, ws.jz, ws.zdd_c, ws.jac, ws.acc_c)
    assert -model.mass_kg.sum() * G < fy < 0


def test_generalised_gravity_is_minus_the_potential_gradient(model):
    q = np.array([1.1, -0.2, 0.1])
    qdd, ws = D.accelerations(model, q, np.zeros(3))
    mm = D.mass_matrix(model, q, workspace=ws)
    h = 1e-4  # the loop is solved to 1e-12 m: a larger step keeps the difference above that noise
    dv = np.array([(D.energy(model, q + h * e, np.zeros(3), workspace=ws)[1]
                    - D.energy(model, q - h * e, np.zeros(3), workspace=ws)[1]) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(mm @ qdd, -dv, rtol=1e-7, atol=1e-6)


def test_seated_fit_keeps_knee_and_ankle_in_range(model):
    th = np.radians(np.arange(0.0, 360.0, 5.0))
    s = model.tables.initial_state
    phi = np.radians(s.pedal_angle_mean_deg + s.pedal_angle_amplitude_deg
                     * np.cos(th - np.radians(s.pedal_angle_phase_deg)))
    z, res = K.leg_configuration(th, phi, geo=model.geo, tx_table=model.knee.tx_table,
                                 ty_table=model.knee.ty_table)
    assert res.max() < 1e-9
    knee = np.degrees(z[:, 1])
    assert knee.min() > 30.0 and knee.max() < 130.0
    assert np.all(np.abs(np.degrees(z[:, 2])) < 45.0)


def test_model_file_is_strict(tmp_path):
    from cyclecli.model.model import DEFAULT_MODEL_FILE

    text = DEFAULT_MODEL_FILE.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("crank_length_m = 0.170", "crank_length_mm = 170"))
    with pytest.raises(UserInputError, match="crank_length"):
        load_model(bad)
    far = tmp_path / "far.toml"
    far.write_text(text.replace("hip_y_m = 0.68", "hip_y_m = 0.95"))
    with pytest.raises(UserInputError, match="hip_x_m"):
        load_model(far)


def test_pin_knee_variant(model):
    from cyclecli.model.model import KneeModel, KneeTable

    pin = model.replace(knee=KneeTable(kinematics=KneeModel.PIN))
    z, res = _solve(pin, 1.0, -0.2)
    assert res < 1e-12
    t = pin.knee.tibia_origin(np.array([0.2, 1.5]))
    assert np.ptp(t[0]) == 0 and np.ptp(t[1]) == 0
    assert dataclasses.is_dataclass(pin.tables)


def test_crank_load_laws():
    from cyclecli.model.crankload import MODE_CONSTANT_POWER, MODE_NONE, MODE_VISCOUS, crank_load_torque, rpm_to_rad_s

    w90 = rpm_to_rad_s(90.0)
    wmin = rpm_to_rad_s(20.0)
    # constant power: 225 W at any cadence above the floor, continuous at the floor, zero at rest
    for rpm in (60.0, 90.0, 120.0):
        w = rpm_to_rad_s(rpm)
        assert -crank_load_torque(w, MODE_CONSTANT_POWER, 225.0, w90, wmin, 0.0) * w == pytest.approx(225.0)
    lo = crank_load_torque(wmin * (1 - 1e-12), MODE_CONSTANT_POWER, 225.0, w90, wmin, 0.0)
    hi = crank_load_torque(wmin * (1 + 1e-12), MODE_CONSTANT_POWER, 225.0, w90, wmin, 0.0)
    assert lo == pytest.approx(hi, rel=1e-9)
    assert crank_load_torque(0.0, MODE_CONSTANT_POWER, 225.0, w90, wmin, 0.0) == 0.0
    # viscous brake: 225 W at 90 rpm, torque proportional to speed; bearing friction adds -b omega
    assert -crank_load_torque(w90, MODE_VISCOUS, 225.0, w90, wmin, 0.0) * w90 == pytest.approx(225.0)
    assert crank_load_torque(2 * w90, MODE_VISCOUS, 225.0, w90, wmin, 0.0) == pytest.approx(
        2 * crank_load_torque(w90, MODE_VISCOUS, 225.0, w90, wmin, 0.0))
    assert crank_load_torque(w90, MODE_NONE, 225.0, w90, wmin, 0.01) == pytest.approx(-0.01 * w90)
    assert 225.0 / w90 == pytest.approx(23.87, abs=0.01)  # the mean crank torque of the NH98 condition
