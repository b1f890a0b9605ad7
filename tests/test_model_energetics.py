"""Revolution energetics: the power balance of all generalised forces closes on delta KE; two routes agree."""

from __future__ import annotations

import numpy as np
import pytest

from cyclecli.io.excitations import read_excitations
from cyclecli.model import dynamics as D
from cyclecli.model.energetics import STEADY_STATE_TOLERANCE, passive_joint_torques, revolution_energetics
from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model
from cyclecli.model.simulate import compile_model, simulate


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def sim(model):
    pattern = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml")
    return simulate(model, pattern, revolutions=4)


@pytest.fixture(scope="module")
def records(model, sim):
    return [revolution_energetics(model, sim, revolution=k) for k in range(4)]


def test_work_of_all_generalised_forces_equals_the_kinetic_energy_change(records):
    """delta KE = W_muscle + W_passive + W_gravity + W_load per revolution, to the trapezoid's error."""
    for e in records:
        w = e.period_s * (e.muscle_power_W + e.passive_power_W + e.gravity_power_W - e.brake_power_W)
        assert e.delta_kinetic_energy_J - w == pytest.approx(e.balance_residual_J, abs=1e-9)
        # the residual is the trapezoid's quadrature error of the step-sampled powers (1 ms; the SIMM tendon
        # spline's kink at slack makes them less smooth than with Thelen's curves): 3.2e-4 of the work measured
        assert abs(e.balance_residual_J) < 1e-3 * e.work_per_revolution_J
        # and far below the steady-state threshold, so integration error cannot flip the steady-state flag
        assert abs(e.balance_residual_J) < 0.05 * e.steady_state_tolerance * e.work_per_revolution_J


def test_crank_power_and_cadence_agree_with_the_simulations_own_per_revolution_means(sim, records):
    # simulate interpolates the power itself at the revolution boundaries, energetics the forces and angles:
    # the two differ in the boundary samples only (1.4e-7 relative measured)
    for k, e in enumerate(records):
        assert e.crank_power_W == pytest.approx(sim.mean_power_W_per_revolution[k], rel=1e-6)
        assert e.mean_cadence_rpm == pytest.approx(sim.cadence_rpm_per_revolution[k], rel=1e-9)
        assert e.work_per_revolution_J == pytest.approx(e.crank_power_W * e.period_s, rel=1e-12)


def test_kinetic_energy_is_half_qd_m_qd(model, sim, records):
    h = sim.history
    q = np.array([h["theta"][0], h["phi_L"][0], h["phi_R"][0]])
    qd = np.array([h["theta_d"][0], h["phi_L_d"][0], h["phi_R_d"][0]])
    ke = 0.5 * qd @ D.mass_matrix(model, q) @ qd
    assert records[0].kinetic_energy_start_J == pytest.approx(ke, rel=1e-6)
    # consecutive revolutions share their boundary state
    for a, b in zip(records[:-1], records[1:], strict=True):
        assert a.kinetic_energy_end_J == pytest.approx(b.kinetic_energy_start_J, rel=1e-12)


def test_passive_torques_are_the_kernels(model, sim):
    """Two routes: the Python law of passive_joint_torques and the right leg's torques recorded by the kernel."""
    h = sim.history
    z = np.column_stack([h["hip_R"], h["knee_R"], h["ankle_R"]])
    zd = np.column_stack([h["hip_d_R"], h["knee_d_R"], h["ankle_d_R"]])
    recorded = np.column_stack([h["tau_damp_hip_R"], h["tau_damp_knee_R"], h["tau_damp_ankle_R"]])
    np.testing.assert_allclose(passive_joint_torques(z, zd, compile_model(model).sc), recorded, atol=1e-9)
    # the stops act: a knee 5 deg past its 15 deg limit gets k d^2 = 5000 (5 deg)^2 extra flexion torque
    sc = compile_model(model).sc
    tau = passive_joint_torques(np.radians([[60.0, 10.0, 0.0]]), np.zeros((1, 3)), sc)
    assert tau[0, 1] == pytest.approx(5000.0 * np.radians(5.0) ** 2)


def test_steady_state_flag_follows_the_delta_ke_fraction(model, sim, records):
    last = records[-1]
    assert last.revolution == 4
    assert last.steady_state == (abs(last.delta_kinetic_energy_fraction) <= STEADY_STATE_TOLERANCE)
    loose = revolution_energetics(model, sim, steady_state_tolerance=abs(last.delta_kinetic_energy_fraction) * 1.01)
    tight = revolution_energetics(model, sim, steady_state_tolerance=abs(last.delta_kinetic_energy_fraction) * 0.99)
    assert loose.steady_state and not tight.steady_state
    # the start-up revolution is further from steady state than the last one
    assert abs(records[0].delta_kinetic_energy_fraction) > abs(last.delta_kinetic_energy_fraction)
    with pytest.raises(ValueError):
        revolution_energetics(model, sim, revolution=4)
