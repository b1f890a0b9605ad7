"""CMA-ES (pycma, IPOP restarts): golden tests, determinism, worker-count invariance, exact resume, Ctrl-C."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from test_optimize_anneal import judge_batch
from test_optimize_run import FREE, X_TRUE, start_point, toy_simulate, twin_targets

from cyclecli.optimize.anneal import AnnealStatus
from cyclecli.optimize.checkpoint import CheckpointMismatch, load_checkpoint
from cyclecli.optimize.cmaes import CmaesSettings, CmaesState, cmaes
from cyclecli.optimize.criteria import NAMED_CRITERIA
from cyclecli.optimize.parallel import ParallelBatchEvaluator
from cyclecli.optimize.run import Method, OptimizationInterrupted, optimize


def rastrigin(X):
    """Rastrigin's function: 10^n local minima on the integer lattice, the global one f(0) = 0."""
    X = np.atleast_2d(X)
    return 10.0 * X.shape[1] + np.sum(X ** 2 - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


RASTRIGIN_BOX = 5.12


def plain(**kw):
    """Settings for a plain objective (values only): ranked by the values, no augmented Lagrangian."""
    return CmaesSettings(constraints="penalty", **kw)


@pytest.mark.parametrize("seed", [0, 2])
def test_golden_rastrigin_ipop_finds_the_global_minimum(seed):
    # Auger & Hansen (2005): IPOP restarts with a growing population solve Rastrigin where one descent stops in a
    # local minimum. From (3, 3, 3), a local minimum far from 0, with restarts from that start.
    n = 3
    settings = plain(sigma0=0.3, restarts=4, restart_from="start", tolfun=1e-10, tolx=1e-10,
                             maxevl=100_000)
    one = cmaes(rastrigin, np.full(n, 3.0), np.full(n, -RASTRIGIN_BOX), np.full(n, RASTRIGIN_BOX),
                settings=dataclasses.replace(settings, restarts=0), seed=seed)
    r = cmaes(rastrigin, np.full(n, 3.0), np.full(n, -RASTRIGIN_BOX), np.full(n, RASTRIGIN_BOX), settings=settings,
              seed=seed)
    assert r.status is AnnealStatus.CONVERGED and "all restarts used" in r.message
    assert r.f < 1e-8 and np.all(np.abs(r.x) < 1e-4)
    assert r.n_descents == 5 and r.popsize == (4 + int(3 * np.log(n))) * 2 ** 4
    assert one.f > 0.5  # a single descent of the default population does not get there
    assert r.n_eval <= 100_000 and r.seed == seed


def test_golden_judge_from_the_local_minimum():
    # Goffe et al. (1994): Judge's function has its global minimum 16.0817 at (0.864, 1.23) and a local one
    # 20.9805 at (2.354, -0.319), where a local method started there stays; restarts from the best point with a
    # larger population and a step of 2 (10 % of the box) leave it.
    settings = plain(sigma0=0.1, restarts=3, tolfun=1e-9, tolx=1e-9, maxevl=20_000)
    r = cmaes(judge_batch, [2.354471, -0.319186], [-10.0, -10.0], [10.0, 10.0], settings=settings, seed=2)
    assert r.status is AnnealStatus.CONVERGED
    assert r.f == pytest.approx(16.0817, abs=1e-4)
    np.testing.assert_allclose(r.x, [0.864, 1.23], atol=0.01)


def test_periodic_coordinates_wrap_across_the_bound():
    # minimum at 355 deg of an angle on [0, 360), start at 20 deg: the short way is through 0 / 360
    def f(X):
        d = np.mod(X[:, 0] - 355.0 + 180.0, 360.0) - 180.0
        return d ** 2 + (X[:, 1] - 0.3) ** 2 * 1e4

    seen = []

    def rec(X):
        seen.append(X.copy())
        return f(X)

    r = cmaes(rec, [20.0, 0.5], [0.0, 0.0], [360.0, 1.0], periodic=[True, False],
              settings=plain(sigma0=0.05, restarts=0, tolx=1e-9, tolfun=1e-12, maxevl=3000), seed=1)
    assert r.f < 1e-6 and r.x[0] == pytest.approx(355.0, abs=1e-3) and r.x[1] == pytest.approx(0.3, abs=1e-4)
    X = np.concatenate(seen)
    assert np.all((X[:, 0] >= 0.0) & (X[:, 0] < 360.0)) and np.all((X[:, 1] >= 0.0) & (X[:, 1] <= 1.0))
    # the mean went down through 0 deg, never through the middle of the circle
    assert not np.any((X[:, 0] > 120.0) & (X[:, 0] < 240.0))


def test_same_seed_same_run_whatever_the_global_generator():
    kw = dict(settings=plain(sigma0=0.2, restarts=2, maxevl=1500), seed=11)
    a = cmaes(rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0), **kw)
    np.random.seed(123)  # noqa: NPY002 (pycma's seeding of numpy's global generator is off: no effect)
    np.random.random(17)  # noqa: NPY002
    b = cmaes(rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0), **kw)
    assert a.f == b.f and a.n_eval == b.n_eval and a.state == b.state
    np.testing.assert_array_equal(a.x, b.x)
    c = cmaes(rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0), **{**kw, "seed": 12})
    assert c.state["history"] != a.state["history"]


def test_budget_counts_x0_and_whole_generations():
    r = cmaes(rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0),
              settings=plain(popsize=10, maxevl=95), seed=0)
    assert r.status is AnnealStatus.MAXEVL and r.n_eval == 91 and r.n_generations == 9
    only_x0 = cmaes(rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0),
                    settings=plain(popsize=10, maxevl=5), seed=0)
    assert only_x0.n_eval == 1 and only_x0.f == rastrigin(np.full(4, 2.0))[0]


def test_resume_replays_the_history_exactly():
    kw = dict(settings=plain(sigma0=0.2, restarts=3, maxevl=3000), seed=4)
    args = (rastrigin, np.full(4, 2.0), np.full(4, -5.0), np.full(4, 5.0))
    full = cmaes(*args, **kw)
    saved = []

    def stop_at_third(st):
        saved.append(json.loads(json.dumps(st)))
        return len(saved) == 3

    part = cmaes(*args, on_checkpoint=stop_at_third, **kw)
    assert part.status is AnnealStatus.STOPPED and part.n_eval < full.n_eval
    calls = {"n": 0}

    def counting(X):
        calls["n"] += X.shape[0]
        return rastrigin(X)

    resumed = cmaes(counting, *args[1:], state=saved[-1], **kw)
    assert resumed.f == full.f and resumed.n_eval == full.n_eval and resumed.state == full.state
    assert calls["n"] == full.n_eval - saved[-1]["n_eval"]  # the replayed generations were not evaluated again
    # a history that does not belong to this run is refused
    bad = json.loads(json.dumps(saved[-1]))
    bad["history"][1] = bad["history"][1][::-1]  # other ranks: another walk
    with pytest.raises(ValueError, match="does not replay"):
        cmaes(*args, state=bad, **kw)
    with pytest.raises(ValueError, match="n_eval does not match"):
        CmaesState.from_dict({**saved[-1], "n_eval": 3})


def test_bad_settings_raise():
    for bad in (dict(sigma0=0.0), dict(sigma0=2.0), dict(popsize=1), dict(restarts=-1), dict(incpopsize=0.5),
                dict(restart_from="random"), dict(tolfun=-1.0)):
        with pytest.raises(ValueError):
            CmaesSettings(**bad)


# --- the excitation problem (toy model of test_optimize_run) ----------------------------------------------------

TOY = CmaesSettings(sigma0=0.1, restarts=2, maxevl=600)


def test_twin_experiment_with_cmaes():
    t = twin_targets()
    r = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, x0=start_point(), seed=1, free=FREE,
                 method="cmaes", cmaes_settings=CmaesSettings(sigma0=0.1, maxevl=3000))
    assert r.method == "cmaes" and r.n_generations > 0 and r.n_wasted == 0
    assert r.j < 1e-2
    np.testing.assert_allclose(r.x[[1, 10]], X_TRUE[[1, 10]], atol=1.0)
    np.testing.assert_allclose(r.x[[19, 20]], X_TRUE[[19, 20]], atol=0.01)
    np.testing.assert_array_equal(r.x[~FREE], X_TRUE[~FREE])


def test_one_and_two_process_workers_give_the_same_result():
    t = twin_targets()
    kw = dict(x0=start_point(), seed=5, free=FREE, method=Method.CMAES, cmaes_settings=TOY)
    one = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **kw)
    with ParallelBatchEvaluator(toy_simulate, workers=2, backend="processes") as ev:
        two = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=ev, **kw)
    assert one.status == two.status == "maxevl"
    assert two.f == one.f and two.n_eval == one.n_eval and two.anneal.state == one.anneal.state
    np.testing.assert_array_equal(two.x, one.x)


def test_ctrl_c_then_resume_equals_the_uninterrupted_run(tmp_path):
    t = twin_targets()
    kw = dict(x0=start_point(), seed=3, free=FREE, method="cmaes", cmaes_settings=TOY)
    full = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **kw)
    calls = {"n": 0}

    def interrupting(X):
        calls["n"] += 1
        if calls["n"] == 30:  # in the middle of the run, between checkpoints
            raise KeyboardInterrupt
        return toy_simulate(X)

    ck = tmp_path / "checkpoint.json"
    with pytest.raises(OptimizationInterrupted) as info:
        optimize(t, NAMED_CRITERIA["J6"], simulate_batch=interrupting, checkpoint_path=ck, **kw)
    assert "finished generations" in info.value.done
    saved = json.loads(ck.read_text())
    assert saved["final"] is None and "anneal_state" not in saved
    assert 1 < saved["cmaes_state"]["n_eval"] < full.n_eval
    assert saved["fingerprint"]["method"] == "cmaes"
    aux = saved["cmaes_state"]["aux"]  # the default ranking, the augmented Lagrangian, replays these too
    assert len(aux) == saved["cmaes_state"]["n_generations"] and len(aux[0][0]) == 3  # J, cadence, steady state
    resumed = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, checkpoint_path=ck, resume=True, **kw)
    assert resumed.f == full.f and resumed.n_eval == full.n_eval and resumed.status == full.status
    np.testing.assert_array_equal(resumed.x, full.x)
    assert (resumed.n_failed, resumed.n_out_of_band, resumed.n_not_steady) == \
        (full.n_failed, full.n_out_of_band, full.n_not_steady)
    # the budget is not part of the fingerprint: a maxevl run continues with a larger budget like one run would
    more = dict(kw, cmaes_settings=dataclasses.replace(TOY, maxevl=900))
    longer = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, checkpoint_path=ck, resume=True, **more)
    direct = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **more)
    assert longer.f == direct.f and longer.n_eval == direct.n_eval


def test_checkpoint_of_the_other_method_is_refused(tmp_path):
    t = twin_targets()
    ck = tmp_path / "checkpoint.json"
    kw = dict(simulate_batch=toy_simulate, x0=start_point(), seed=3, free=FREE, checkpoint_path=ck)
    optimize(t, NAMED_CRITERIA["J6"], method="cmaes", cmaes_settings=dataclasses.replace(TOY, maxevl=50), **kw)
    assert "cmaes_state" in load_checkpoint(ck)
    with pytest.raises(CheckpointMismatch, match="method = cmaes") as info:
        optimize(t, NAMED_CRITERIA["J6"], resume=True, **kw)
    assert info.value.key == "method"
    with pytest.raises(CheckpointMismatch) as info:
        optimize(t, NAMED_CRITERIA["J6"], method="cmaes", resume=True,
                 cmaes_settings=dataclasses.replace(TOY, maxevl=50, sigma0=0.2), **kw)
    assert info.value.key == "cmaes"


def constrained_sphere(X):
    """min |x|^2 subject to x_0 >= 1 (optimum 1 at (1, 0, ...)); penalised value and (criterion, constraint)."""
    X = np.atleast_2d(X)
    f = np.sum(X ** 2, axis=1)
    g = 1.0 - X[:, 0]
    return f + 1e6 * np.maximum(g, 0.0) ** 2 * (1 + 1e3 * (g > 0)), np.column_stack([f, g])


def test_augmented_lagrangian_ranks_by_criterion_and_constraint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # pycma writes outcmaes/ log files into the working directory unless told not to
    settings = CmaesSettings(sigma0=0.1, restarts=0, constraints="lagrangian", tolx=1e-9, tolfun=1e-9, maxevl=4000)
    args = (constrained_sphere, np.full(5, 0.5), np.full(5, -3.0), np.full(5, 3.0))
    r = cmaes(*args, settings=settings, seed=3)
    assert r.f == pytest.approx(1.0, abs=1e-3) and r.x[0] >= 1.0 - 1e-6
    np.testing.assert_allclose(r.x[1:], 0.0, atol=0.02)
    assert len(r.state["aux"]) == r.n_generations and len(r.state["aux"][0][0]) == 2
    # the checkpoint holds the criterion and constraint values too: a resume replays the Lagrangian exactly
    saved = []
    part = cmaes(*args, settings=settings, seed=3, on_checkpoint=lambda st: saved.append(st) or len(saved) == 4)
    assert part.status is AnnealStatus.STOPPED
    resumed = cmaes(*args, settings=settings, seed=3, state=json.loads(json.dumps(saved[-1])))
    assert resumed.f == r.f and resumed.state == r.state
    assert list(tmp_path.iterdir()) == []


def test_penalty_ranking_on_the_excitation_problem_resumes_exactly(tmp_path):
    t = twin_targets()
    settings = dataclasses.replace(TOY, constraints="penalty")
    kw = dict(x0=start_point(), seed=3, free=FREE, method="cmaes", cmaes_settings=settings)
    full = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, **kw)
    ck = tmp_path / "checkpoint.json"
    part = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, checkpoint_path=ck,
                    stop_after_temperatures=20, **kw)
    assert part.status == "stopped"
    assert load_checkpoint(ck)["cmaes_state"]["aux"] == []  # the values alone are replayed
    resumed = optimize(t, NAMED_CRITERIA["J6"], simulate_batch=toy_simulate, checkpoint_path=ck, resume=True, **kw)
    assert resumed.f == full.f and resumed.n_eval == full.n_eval
    np.testing.assert_array_equal(resumed.x, full.x)
