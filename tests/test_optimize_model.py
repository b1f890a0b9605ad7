"""The optimiser on the real muscle-driven model: batch evaluation and a small twin experiment."""

from __future__ import annotations

import numpy as np
import pytest

from cyclecli.conventions import EXCITATION_GROUPS
from cyclecli.optimize.criteria import NAMED_CRITERIA, TrackingTargets, emg_arrays_from_groups
from cyclecli.optimize.parallel import ModelBatchSimulator, ParallelBatchEvaluator
from cyclecli.optimize.problem import ExcitationProblem, ProblemSettings
from cyclecli.optimize.run import AnnealSettings, optimize

pytest.importorskip("cyclecli.model.simulate")

TRUTH = np.r_[[200.0, 345.0, 305.0, 20.0, 355.0, 150.0, 25.0, 245.0, 275.0],
              [330.0, 125.0, 115.0, 230.0, 140.0, 280.0, 250.0, 95.0, 75.0],
              [0.30, 0.40, 0.50, 0.35, 0.45, 0.20, 0.30, 0.30, 0.25]]
REVOLUTIONS = 2  # the twin's targets are made with the same setting, so fewer revolutions keep the test fast
GMAX, VAS = EXCITATION_GROUPS.index("GMAX"), EXCITATION_GROUPS.index("VAS")


def twin_settings(cadence):
    """The twin's truth is a 2-revolution run, not a steady state: the steady-state constraint is off here."""
    return ProblemSettings(target_cadence_rpm=cadence, steady_state_penalty_weight=0.0)


@pytest.fixture(scope="module")
def sim():
    return ModelBatchSimulator(None, revolutions=REVOLUTIONS, n_grid=100)


@pytest.fixture(scope="module")
def twin(sim):
    res = sim(TRUTH[None])
    assert bool(res.ok[0])
    y = np.asarray(res.tracked)[0]
    sd = np.maximum(0.05 * (y.max(axis=1, keepdims=True) - y.min(axis=1, keepdims=True)), 1e-3) * np.ones_like(y)
    emg = {g: (TRUTH[i], 15.0, TRUTH[9 + i], 15.0) for i, g in enumerate(EXCITATION_GROUPS)
           if g not in ("PSOAS", "BFsh")}
    on, on_sd, off, off_sd = emg_arrays_from_groups(emg)
    return TrackingTargets(np.arange(100) * 3.6, y, sd, on, on_sd, off, off_sd), float(res.mean_cadence_rpm[0])


def test_truth_scores_zero_and_a_perturbation_scores_more(sim, twin):
    targets, cadence = twin
    prob = ExcitationProblem(sim, NAMED_CRITERIA["J6"], targets, settings=twin_settings(cadence))
    X = np.tile(TRUTH, (3, 1))
    X[1, 18 + VAS] += 0.1
    X[2, VAS] = np.mod(X[2, VAS] + 20.0, 360.0)
    f = prob(X)
    assert f[0] == pytest.approx(0.0, abs=1e-9)
    assert f[1] > 10.0 and f[2] > 10.0


def test_threads_and_processes_give_the_same_values(sim):
    rng = np.random.default_rng(0)
    X = np.tile(TRUTH, (3, 1))
    X[:, 18:] = np.clip(X[:, 18:] + rng.normal(0, 0.05, (3, 9)), 0, 1)
    one = ParallelBatchEvaluator(sim, workers=1)(X)
    two = ParallelBatchEvaluator(sim, workers=2)(X)
    single = [ParallelBatchEvaluator(sim, workers=1)(x[None]) for x in X]
    np.testing.assert_array_equal(one.tracked, two.tracked)
    np.testing.assert_array_equal(one.tracked, np.concatenate([s.tracked for s in single]))
    np.testing.assert_array_equal(one.mean_cadence_rpm, two.mean_cadence_rpm)
    for name in ("delta_kinetic_energy_J", "brake_work_J"):  # the processes backend carries the energetics
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
        assert np.all(np.isfinite(getattr(one, name)))


def test_small_twin_experiment_recovers_vasti_and_gmax(sim, twin):
    """Onset, offset and magnitude of VAS and GMAX free (6 parameters), the other 21 at the truth."""
    targets, cadence = twin
    idx = [VAS, 9 + VAS, 18 + VAS, GMAX, 9 + GMAX, 18 + GMAX]
    free = np.zeros(27, bool)
    free[idx] = True
    x0 = TRUTH.copy()
    x0[idx] = [TRUTH[VAS] + 30.0, TRUTH[9 + VAS] - 25.0, 0.3, TRUTH[GMAX] - 20.0, TRUTH[9 + GMAX] + 30.0, 0.6]
    settings = AnnealSettings(t0=20.0, rt=0.5, ns=5, nt=1, eps=0.05, neps=2, maxevl=3000, step0_angle_deg=20.0,
                              step0_magnitude=0.1)
    with ParallelBatchEvaluator(sim, workers=2) as ev:
        r = optimize(targets, NAMED_CRITERIA["J6"], simulate_batch=ev, x0=x0, anneal_settings=settings, seed=0,
                     free=free, batch_size=2, problem_settings=twin_settings(cadence))
    assert r.status == "converged"
    err_angles = (r.x[[VAS, 9 + VAS, GMAX, 9 + GMAX]] - TRUTH[[VAS, 9 + VAS, GMAX, 9 + GMAX]] + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(err_angles) < 5.0)  # issue 6: onsets and offsets within 5 deg
    assert np.all(np.abs(r.x[[18 + VAS, 18 + GMAX]] - TRUTH[[18 + VAS, 18 + GMAX]]) < 0.05)  # magnitudes
    np.testing.assert_array_equal(r.x[~free], TRUTH[~free])
