"""Revolution energetics: the power balance of all generalised forces closes on delta KE; two routes agree."""

from __future__ import annotations

import dataclasses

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
        # with the delp1990 rider; with Table 1 on the representatives' paths 1.4-2.1e-3 (0.2-0.35 J), from the
        # gluteus maximus fibre state near RK4's stability limit at 1 ms (tests/test_model_simulate.py,
        # RK4_1MS_TOLERANCE); 1e-3 J at 0.25 ms
        assert abs(e.balance_residual_J) < 3e-3 * e.work_per_revolution_J
        # and well below the steady-state threshold (under a sixth of it), so integration error cannot flip the
        # steady-state flag
        assert abs(e.balance_residual_J) < 0.15 * e.steady_state_tolerance * e.work_per_revolution_J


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


@pytest.fixture(scope="module")
def batch_pair(model, sim):
    """The example pattern and a coasting one (magnitudes x 0.8), by simulate_batch and by the full simulate."""
    from cyclecli.model.batch import simulate_batch

    x = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml").to_vector()
    coast = x.copy()
    coast[18:] *= 0.8
    batch = simulate_batch(model, np.stack([x, coast]), revolutions=4)
    full = [revolution_energetics(model, sim),
            revolution_energetics(model, simulate(model, coast, revolutions=4, integrator="rk4"))]
    return batch, full


def test_batch_delta_ke_and_brake_work_agree_with_the_full_simulation(batch_pair):
    """simulate_batch's last-revolution energetics (100 resampled rows, end extrapolated) vs the full history.

    Measured (example, x0.8, x0.5, x1.2 and 4 random neighbours): |delta KE error| <= 0.11 J = 0.075 % of the brake
    work, brake work within 2.5e-6 relative. Tolerance: 0.5 % of the brake work (a quarter of the 2 % band).
    """
    batch, full = batch_pair
    assert batch.ok.all()
    for i, e in enumerate(full):
        w_brake = e.brake_power_W * e.period_s
        assert batch.brake_work_J[i] == pytest.approx(w_brake, rel=1e-4)
        assert abs(batch.delta_kinetic_energy_J[i] - e.delta_kinetic_energy_J) < 5e-3 * w_brake


def test_steady_state_penalty_spares_the_example_and_penalises_a_coasting_pattern(batch_pair):
    from cyclecli.optimize.criteria import NAMED_CRITERIA, TrackingTargets, emg_arrays_from_groups
    from cyclecli.optimize.problem import ExcitationProblem, ProblemSettings

    batch, full = batch_pair
    assert abs(full[0].delta_kinetic_energy_fraction) < STEADY_STATE_TOLERANCE  # example: -1.2 %
    assert full[1].delta_kinetic_energy_fraction < -10 * STEADY_STATE_TOLERANCE  # x 0.8: coasts down (-35 %)
    y = batch.tracked[0]
    sd = np.ones_like(y)
    on, on_sd, off, off_sd = emg_arrays_from_groups({})
    targets = TrackingTargets(np.arange(100) * 3.6, y, sd, on, on_sd, off, off_sd)
    settings = ProblemSettings(target_cadence_rpm=float(batch.mean_cadence_rpm[0]), cadence_band_rpm=50.0)
    prob = ExcitationProblem(lambda X: batch, NAMED_CRITERIA["J6"], targets, settings=settings)
    X = np.stack([read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml").to_vector()] * 2)
    f = prob.penalised(X, batch)
    info = prob.last_info
    assert not info.out_of_band.any() and not info.failed.any()
    assert f[0] == pytest.approx(0.0, abs=1e-9) and not info.not_steady[0]
    assert info.not_steady[1] and prob.n_not_steady == 1
    frac = batch.delta_kinetic_energy_J[1] / batch.brake_work_J[1]
    e = (abs(frac) - settings.steady_state_band) / settings.steady_state_band
    assert f[1] - info.j[1] == pytest.approx(settings.steady_state_penalty_weight * prob.n_points * (e + e ** 2))
    # the same candidate without the constraint costs its criterion only
    off_prob = ExcitationProblem(lambda X: batch, NAMED_CRITERIA["J6"], targets,
                                 settings=dataclasses.replace(settings, steady_state_penalty_weight=0.0))
    assert off_prob.penalised(X, batch)[1] == pytest.approx(info.j[1])
