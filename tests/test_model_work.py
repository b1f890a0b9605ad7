"""The one muscle-work function (cyclecli.model.work): independent integrals, fibre vs tendon power, and the same
numbers from simulate, the optimiser's batch path and the report."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from cyclecli.model import simulate as S
from cyclecli.model import work as W
from cyclecli.model.batch import simulate_batch
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.model import load_model
from cyclecli.model.musculotendon.curves import HillCurves, pennation_cosine
from cyclecli.model.musculotendon.parameters import MP_THICKNESS


def _power(t, period):
    # a smooth periodic power with unequal positive and negative lobes (W)
    w = 2 * math.pi / period
    return 40.0 * math.sin(w * t + 0.3) + 15.0 * math.cos(2 * w * t) + 5.0


def test_work_of_a_smooth_periodic_power_agrees_with_quad():
    period, n = 0.667, 100
    t = 3.0 + np.arange(n) / n * period
    p = np.array([_power(v, period) for v in t])
    pos, neg = W.muscle_work_J(p, t, period_s=W.revolution_period_s(t))
    # independent integral of each sign of the smooth function (adaptive quadrature, zero crossings as points)
    grid = np.linspace(3.0, 3.0 + period, 20001)
    vals = np.array([_power(v, period) for v in grid])
    roots = grid[:-1][np.sign(vals[:-1]) != np.sign(vals[1:])]
    q_pos = quad(lambda v: max(_power(v, period), 0.0), 3.0, 3.0 + period, points=roots, limit=200)[0]
    q_neg = quad(lambda v: min(_power(v, period), 0.0), 3.0, 3.0 + period, points=roots, limit=200)[0]
    assert neg < 0 < pos
    # piecewise-linear interpolation of 100 samples: O(h^2) error, well under 0.1 % here
    assert pos == pytest.approx(q_pos, rel=1e-3)
    assert neg == pytest.approx(q_neg, rel=1e-3)
    # the net work is the trapezoid of the closed cycle = 5 W x period up to the same order
    assert pos + neg == pytest.approx(5.0 * period, rel=1e-3)


def test_work_of_several_muscles_and_open_interval():
    t = np.linspace(0.0, 1.0, 4001)
    p = np.stack([np.sin(2 * np.pi * t), -3.0 * np.sin(2 * np.pi * t)], axis=1)
    pos, neg = W.muscle_work_J(p, t)
    np.testing.assert_allclose(pos, [1 / np.pi, 3 / np.pi], rtol=1e-6)
    np.testing.assert_allclose(neg, [-1 / np.pi, -3 / np.pi], rtol=1e-6)
    with pytest.raises(ValueError):
        W.muscle_work_J(p[:10], t[:10], period_s=1e-6)


def test_fibre_power_is_tendon_power_along_the_fibre():
    curves = HillCurves.neptune_hull_1998()
    # no pennation: fibre force = tendon force
    assert W.fiber_power_W(np.array([[100.0]]), np.array([[0.1]]), np.array([[-0.2]]), thickness_m=np.array([0.0]),
                           curves=curves)[0, 0] == pytest.approx(20.0)
    # pennated: F_M = F_T / cos(alpha), cos(alpha) = sqrt(l^2 - h^2) / l (constant thickness)
    lm, h = 0.08, 0.02
    cos_a = math.sqrt(lm**2 - h**2) / lm
    got = W.fiber_power_W(np.array([[300.0]]), np.array([[lm]]), np.array([[0.5]]), thickness_m=np.array([h]),
                          curves=curves)[0, 0]
    assert got == pytest.approx(-300.0 / cos_a * 0.5, rel=1e-12)
    assert float(pennation_cosine(lm, thickness_m=h, curves=curves)) == pytest.approx(cos_a, rel=1e-12)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_simulate_batch_and_report_give_the_same_muscle_work(model):
    from cyclecli.io.excitations import read_excitations
    from cyclecli.io.optimize_results import simulation_table
    from cyclecli.model.model import DEFAULT_MODEL_FILE
    from cyclecli.report.figures import negative_work_J

    x = read_excitations(DEFAULT_MODEL_FILE.parent / "example_excitations.toml").to_vector()
    sim = S.simulate(model, ExcitationPattern.from_vector(x), integrator="rk4")
    last = sim.last_revolution
    plain = simulate_batch(model, x[None, :], integrator="rk4")
    batch = simulate_batch(model, x[None, :], integrator="rk4", muscle_work=True)
    # the new output leaves the existing ones bit-identical
    np.testing.assert_array_equal(plain.tracked, batch.tracked)
    np.testing.assert_array_equal(plain.mean_cadence_rpm, batch.mean_cadence_rpm)
    assert plain.negative_work_J is None
    # simulate and the batch path: the same rule on the same samples
    np.testing.assert_allclose(batch.negative_work_J[0], last["negative_work_J"], rtol=1e-9, atol=1e-9)
    assert np.all(last["negative_work_J"] <= 0) and np.all(last["positive_work_J"] >= 0)
    # the report integrates the fibre power of simulation.parquet with the same function
    table = simulation_table(last)
    for k, m in enumerate(dict.fromkeys(table["muscle"])):  # muscles in file order, samples by crank angle
        d = table[table["muscle"] == m].sort_values("crank_angle_deg")
        got = negative_work_J(d["time_s"].to_numpy(float), d["fiber_power_W"].to_numpy(float))
        assert got == pytest.approx(float(last["negative_work_J"][k]), rel=1e-9, abs=1e-9)
    # independent route: the full-resolution history (every integration step) of the last revolution
    hist = sim.history
    cm = S.compile_model(model)
    th = sim.state[:, 0]
    sel = th >= th[-1] - 2 * math.pi - 1e-12
    p_full = W.fiber_power_W(hist["force_N"][sel], hist["fiber_length_m"][sel], hist["fiber_velocity_m_s"][sel],
                             thickness_m=np.asarray(cm.muscle_params)[:, MP_THICKNESS], curves=cm.hill_curves)
    pos_full, neg_full = W.muscle_work_J(p_full, sim.time_s[sel])
    big = np.abs(neg_full) > 1.0
    assert big.any()
    np.testing.assert_allclose(last["negative_work_J"][big], neg_full[big], rtol=0.05)
    np.testing.assert_allclose(last["positive_work_J"], pos_full, rtol=0.05, atol=0.5)
    # a periodic cycle: fibre net work ~ musculotendon net work (the tendon returns what it stores)
    mt_net = W.muscle_work_J(last["muscle_power_W"], last["time_s"], period_s=W.revolution_period_s(last["time_s"]))
    fib_net = last["positive_work_J"] + last["negative_work_J"]
    assert np.sum(fib_net) == pytest.approx(float(np.sum(mt_net[0] + mt_net[1])), rel=0.1)
