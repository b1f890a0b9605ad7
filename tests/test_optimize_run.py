"""optimize(): twin experiment on a toy block-excitation model, exact resume, Ctrl-C, worker-count invariance."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from cyclecli.conventions import EXCITATION_GROUPS
from cyclecli.optimize.checkpoint import CheckpointMismatch, load_checkpoint
from cyclecli.optimize.criteria import NAMED_CRITERIA, TrackingTargets, emg_arrays_from_groups
from cyclecli.optimize.parallel import ParallelBatchEvaluator
from cyclecli.optimize.problem import ProblemSettings
from cyclecli.optimize.run import AnnealSettings, OptimizationInterrupted, optimize

N_GRID = 100
GRID = np.arange(N_GRID) * 3.6
_GAIN = np.random.default_rng(42).normal(size=(7, 9)) * np.array([300, 300, 20, 40, 30, 40, 50])[:, None]
X_TRUE = np.r_[[200, 340, 300, 10, 350, 10, 20, 240, 270],
               [330, 130, 110, 240, 132, 240, 260, 100, 80],
               [0.3, 0.5, 0.6, 0.4, 0.5, 0.3, 0.4, 0.3, 0.2]].astype(float)


def toy_simulate(X):
    """Toy 'model': each quantity is a fixed mix of smoothed circular excitation blocks; cadence from total drive.

    Smooth in all 27 parameters (block edges are logistic with a 10 deg width), so the twin experiment has a
    unique answer, but multimodal enough in the angles to need the annealer.
    """
    X = np.atleast_2d(X)
    on, off, mag = X[:, :9, None], X[:, 9:18, None], X[:, 18:, None]
    w = 10.0
    dur = np.mod(off - on, 360.0)
    pos = np.mod(GRID[None, None, :] - on, 360.0)

    def sig(z):
        return 0.5 * (1.0 + np.tanh(z / 2.0))

    blocks = sig(pos / w) * sig((dur - pos) / w) + sig((pos - 360.0) / w) * sig((dur - pos + 360.0) / w)
    tracked = np.einsum("qg,mgi->mqi", _GAIN, mag * blocks)
    drive = np.sum(mag[..., 0] * dur[..., 0], axis=1) / 360.0
    cadence = 90.0 + 2.0 * (drive - 1.0)
    ok = np.sum(mag[..., 0], axis=1) > 0.05
    # 150 J of brake work per revolution; the rider coasts down (or speeds up) in proportion to the drive missing
    # (in excess) relative to the truth's: steady (|delta KE| <= 2 % of the work) within 0.2 of the truth's drive
    drive_true = np.sum(X_TRUE[18:] * np.mod(X_TRUE[9:18] - X_TRUE[:9], 360.0)) / 360.0
    return types.SimpleNamespace(tracked=tracked, mean_cadence_rpm=cadence, ok=ok,
                                 delta_kinetic_energy_J=150.0 * 0.1 * (drive - drive_true),
                                 brake_work_J=np.full(len(X), 150.0))


def twin_targets():
    truth = toy_simulate(X_TRUE[None]).tracked[0]
    sd = np.maximum(0.1 * np.abs(truth), 0.05 * np.abs(truth).max(axis=1, keepdims=True))
    emg = {g: (X_TRUE[i], 15.0, X_TRUE[9 + i], 15.0) for i, g in enumerate(EXCITATION_GROUPS) if g not in
           ("PSOAS", "BFsh")}
    on, on_sd, off, off_sd = emg_arrays_from_groups(emg)
    return TrackingTargets(GRID, truth, sd, on, on_sd, off, off_sd)


FREE = np.zeros(27, bool)
FREE[[1, 10, 19, 20]] = True  # GMAX onset, offset, magnitude; VAS magnitude
SMALL = AnnealSettings(t0=50.0, rt=0.5, ns=10, nt=2, eps=1e-3, neps=3, maxevl=20_000, step0_angle_deg=30.0,
                       step0_magnitude=0.2)


def start_point():
    x0 = X_TRUE.copy()
    x0[[1, 10, 19, 20]] = [60.0, 250.0, 0.9, 0.1]  # far from the truth
    return x0


def test_twin_experiment_recovers_free_parameters():
    t = twin_targets()
    r = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, x0=start_point(), anneal_settings=SMALL,
                 seed=1, free=FREE)
    assert r.status == "converged"
    assert r.j < 1e-3
    np.testing.assert_allclose(r.x[[1, 10]], X_TRUE[[1, 10]], atol=1.0)
    np.testing.assert_allclose(r.x[[19, 20]], X_TRUE[[19, 20]], atol=0.01)
    np.testing.assert_array_equal(r.x[~FREE], X_TRUE[~FREE])
    assert abs(r.cadence_rpm - toy_simulate(X_TRUE).mean_cadence_rpm[0]) < 1e-3


def test_stopped_and_resumed_run_equals_uninterrupted(tmp_path):
    t = twin_targets()
    kw = dict(simulate_batch=toy_simulate, x0=start_point(), anneal_settings=SMALL, seed=7, free=FREE)
    full = optimize(t, NAMED_CRITERIA["J7"], **kw)
    ck = tmp_path / "checkpoint.json"
    part = optimize(t, NAMED_CRITERIA["J7"], checkpoint_path=ck, stop_after_temperatures=2, **kw)
    assert part.status == "stopped"
    assert load_checkpoint(ck)["anneal_state"]["n_temperatures"] == 2
    resumed = optimize(t, NAMED_CRITERIA["J7"], checkpoint_path=ck, resume=True, batch_size=3, **kw)
    assert resumed.f == full.f and resumed.n_eval == full.n_eval and resumed.status == full.status
    np.testing.assert_array_equal(resumed.x, full.x)
    # Resuming a converged run returns its result without annealing again.
    again = optimize(t, NAMED_CRITERIA["J7"], checkpoint_path=ck, resume=True, **kw)
    assert again.f == full.f and again.n_eval == full.n_eval


def test_ctrl_c_writes_checkpoint_and_resume_is_exact(tmp_path):
    t = twin_targets()
    kw = dict(x0=start_point(), anneal_settings=SMALL, seed=3, free=FREE)
    full = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **kw)
    calls = {"n": 0}

    def interrupting(X):
        calls["n"] += 1
        if calls["n"] == 700:  # in the middle of a temperature stage
            raise KeyboardInterrupt
        return toy_simulate(X)

    ck = tmp_path / "checkpoint.json"
    with pytest.raises(OptimizationInterrupted):
        optimize(t, NAMED_CRITERIA["J6"], simulate_batch=interrupting, checkpoint_path=ck, **kw)
    saved = json.loads(ck.read_text())
    assert saved["final"] is None and saved["anneal_state"]["n_eval"] < 700
    resumed = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, checkpoint_path=ck, resume=True, **kw)
    assert resumed.f == full.f and resumed.n_eval == full.n_eval
    np.testing.assert_array_equal(resumed.x, full.x)
    # the checkpoint carries the penalty counters: the resumed run reports the uninterrupted run's totals
    assert set(saved["counters"]) == {"n_failed", "n_out_of_band", "n_not_steady"}
    assert full.n_not_steady > 0 and full.n_out_of_band > 0
    assert (resumed.n_failed, resumed.n_out_of_band, resumed.n_not_steady) == \
        (full.n_failed, full.n_out_of_band, full.n_not_steady)


def test_resume_refuses_another_problem(tmp_path):
    t = twin_targets()
    ck = tmp_path / "checkpoint.json"
    kw = dict(simulate_batch=toy_simulate, x0=start_point(), anneal_settings=SMALL, free=FREE, checkpoint_path=ck)
    optimize(t, NAMED_CRITERIA["J6"], seed=3, stop_after_temperatures=1, **kw)
    with pytest.raises(CheckpointMismatch) as exc:
        optimize(t, NAMED_CRITERIA["J6"], seed=4, resume=True, **kw)
    assert exc.value.key == "seed"
    with pytest.raises(CheckpointMismatch) as exc:
        optimize(t, NAMED_CRITERIA["J7"], seed=3, resume=True, **kw)
    assert exc.value.key == "criterion"
    with pytest.raises(CheckpointMismatch) as exc:
        optimize(t, NAMED_CRITERIA["J6"], seed=3, resume=True, model_sha256="0" * 64, **kw)
    assert exc.value.key == "model_sha256"
    # the reading of W is part of the fingerprint (it changes J7)
    assert json.loads(ck.read_text())["fingerprint"]["emg_weight_reading"] == "time_steps"
    with pytest.raises(CheckpointMismatch) as exc:
        optimize(t, NAMED_CRITERIA["J6"], seed=3, resume=True,
                 problem_settings=ProblemSettings(emg_weight_reading="all_points"), **kw)
    assert exc.value.key == "emg_weight_reading"
    # so are the steady-state settings (inside "problem")
    assert json.loads(ck.read_text())["fingerprint"]["problem"]["steady_state_band"] == 0.02
    with pytest.raises(CheckpointMismatch) as exc:
        optimize(t, NAMED_CRITERIA["J6"], seed=3, resume=True,
                 problem_settings=ProblemSettings(steady_state_penalty_weight=0.0), **kw)
    assert exc.value.key == "problem"


def test_model_digest_follows_the_model_and_muscle_files(tmp_path):
    from cyclecli.model.model import DEFAULT_MODEL_FILE
    from cyclecli.stages.optimize import model_digest

    shipped = model_digest(None)
    assert shipped == model_digest(DEFAULT_MODEL_FILE)
    text = DEFAULT_MODEL_FILE.read_text()
    muscles = DEFAULT_MODEL_FILE.parent / "muscles_neptune_hull_1998.json"
    assert "muscles_neptune_hull_1998.json" in text
    (tmp_path / "muscles_neptune_hull_1998.json").write_bytes(muscles.read_bytes())
    (tmp_path / "model.toml").write_text(text)
    assert model_digest(tmp_path / "model.toml") == shipped
    (tmp_path / "muscles_neptune_hull_1998.json").write_bytes(muscles.read_bytes() + b"\n")
    assert model_digest(tmp_path / "model.toml") != shipped


def test_two_workers_give_the_same_result_as_one():
    t = twin_targets()
    settings = AnnealSettings(t0=50.0, rt=0.5, ns=5, nt=1, eps=1e-3, neps=2, maxevl=400)
    kw = dict(x0=start_point(), anneal_settings=settings, seed=5, free=FREE)
    one = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **kw)
    with ParallelBatchEvaluator(toy_simulate, workers=2, backend="processes") as ev:
        two = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=ev, batch_size=4, **kw)
    assert one.status == two.status == "maxevl"
    assert two.f == one.f and two.n_eval == one.n_eval == 400
    np.testing.assert_array_equal(two.x, one.x)
    assert two.n_wasted > 0
