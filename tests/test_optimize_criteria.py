"""Criteria J1..J7 (NH98 eqs. 4-12), EMG timing, RMS errors and penalties on synthetic arrays."""

from __future__ import annotations

import types

import numpy as np
import pytest

from cyclecli.conventions import EXCITATION_GROUPS, TRACKED_QUANTITIES
from cyclecli.optimize.criteria import (
    NAMED_CRITERIA,
    RMS_ROWS,
    Criterion,
    EmgWeightReading,
    TrackingTargets,
    criterion_from_mapping,
    emg_arrays_from_groups,
    emg_timing_term,
    emg_weight_w,
    evaluate_criterion,
    rms_errors,
    rms_table,
    tracking_terms,
)
from cyclecli.optimize.problem import ExcitationProblem, ProblemSettings, to_model_vector

N_GRID = 100
GRID = np.arange(N_GRID) * 3.6
EMG = {"GMAX": (340, 15, 130, 15), "VAS": (300, 15, 110, 15), "RF": (240, 30, 100, 20), "HAMS": (10, 20, 240, 20),
       "GAS": (20, 20, 260, 20), "SOL": (350, 10, 132, 10), "TA": (270, 25, 80, 25)}


def make_targets():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(7, N_GRID)) * 50
    sd = 5 + rng.random((7, N_GRID)) * 10
    on, on_sd, off, off_sd = emg_arrays_from_groups(EMG)
    return TrackingTargets(GRID, mean, sd, on, on_sd, off, off_sd)


def test_one_sd_everywhere_gives_n_grid_per_quantity():
    t = make_targets()
    k = np.array([1.0, 2.0, 0.5, 3.0, 1.0, -2.0, 0.0])
    tracked = (t.mean + k[:, None] * t.sd)[None]
    np.testing.assert_allclose(tracking_terms(tracked, t)[0], k ** 2 * N_GRID, rtol=1e-12)
    x = np.zeros(27)
    assert evaluate_criterion(NAMED_CRITERIA["J1"], tracked, x, t)[0] == pytest.approx((1 + 4) * N_GRID)
    assert evaluate_criterion(NAMED_CRITERIA["J2"], tracked, x, t)[0] == pytest.approx(9 * N_GRID)
    assert evaluate_criterion(NAMED_CRITERIA["J3"], tracked, x, t)[0] == pytest.approx((1 + 4 + 0) * N_GRID)
    assert evaluate_criterion(NAMED_CRITERIA["J4"], tracked, x, t)[0] == pytest.approx((9 + 0.25) * N_GRID)


def test_composite_criteria_are_sums_of_their_parts():
    t = make_targets()
    rng = np.random.default_rng(1)
    tracked = t.mean[None] + rng.normal(size=(5, 7, N_GRID)) * t.sd[None] * 2
    X = np.concatenate([rng.uniform(0, 360, (5, 18)), rng.uniform(0, 1, (5, 9))], axis=1)
    neg = -rng.uniform(0.0, 20.0, (5, 30))
    J = {k: evaluate_criterion(c, tracked, X, t, negative_work_J=neg) for k, c in NAMED_CRITERIA.items()}
    np.testing.assert_allclose(J["J5"], J["J2"] + J["J3"])
    np.testing.assert_allclose(J["J6"], J["J1"] + J["J3"] + J["J4"])
    # NH98 W = n / (2 nmus), n = time steps of one quantity (100), 8 groups with EMG timing (BFsh uses HAMS,
    # PSOAS none): 6.25
    w = N_GRID / (2 * 8)
    assert w == 6.25
    assert emg_weight_w(NAMED_CRITERIA["J7"], t) == pytest.approx(w)
    np.testing.assert_allclose(J["J7"], J["J6"] + w * emg_timing_term(X, t))
    # the Discussion's criteria: J4 + EMG timing (the same W = 100 / 16), and the post-hoc negative work only
    np.testing.assert_allclose(J["J4EMG"], J["J4"] + w * emg_timing_term(X, t))
    np.testing.assert_allclose(J["JNEG"], -neg.sum(axis=1))
    # the tracking criteria ignore the muscle work; JNEG cannot be evaluated without it
    np.testing.assert_array_equal(J["J7"], evaluate_criterion(NAMED_CRITERIA["J7"], tracked, X, t))
    with pytest.raises(ValueError, match="negative muscle work"):
        evaluate_criterion(NAMED_CRITERIA["JNEG"], tracked, X, t)


def test_all_points_reading_of_w_counts_every_tracking_point():
    t = make_targets()
    rng = np.random.default_rng(2)
    tracked = t.mean[None] + rng.normal(size=(3, 7, N_GRID)) * t.sd[None]
    X = np.concatenate([rng.uniform(0, 360, (3, 18)), rng.uniform(0, 1, (3, 9))], axis=1)
    j7 = NAMED_CRITERIA["J7"]
    assert emg_weight_w(j7, t, reading=EmgWeightReading.ALL_POINTS) == pytest.approx(43.75)  # 7 x 100 / 16
    assert emg_weight_w(j7, t, reading="time_steps") == pytest.approx(6.25)
    # a criterion tracking two quantities: n = 200 under all_points, still 100 under time_steps
    two = Criterion("two", (("pedal_force_x", 1.0), ("crank_torque", 1.0), ("emg_timing", 1.0)))
    assert emg_weight_w(two, t, reading=EmgWeightReading.ALL_POINTS) == pytest.approx(200 / 16)
    assert emg_weight_w(two, t) == pytest.approx(100 / 16)
    j6 = evaluate_criterion(NAMED_CRITERIA["J6"], tracked, X, t)
    for reading, w in ((EmgWeightReading.TIME_STEPS, 6.25), (EmgWeightReading.ALL_POINTS, 43.75)):
        np.testing.assert_allclose(evaluate_criterion(j7, tracked, X, t, emg_weight_reading=reading),
                                   j6 + w * emg_timing_term(X, t), rtol=1e-12)
    # the problem settings carry the reading to the objective
    sim = types.SimpleNamespace(tracked=tracked, mean_cadence_rpm=np.full(3, 90.0), ok=np.ones(3, bool),
                                delta_kinetic_energy_J=np.zeros(3), brake_work_J=np.full(3, 150.0))
    for reading, w in (("time_steps", 6.25), ("all_points", 43.75)):
        prob = ExcitationProblem(lambda _X: sim, j7, t, settings=ProblemSettings(emg_weight_reading=reading))
        np.testing.assert_allclose(prob.penalised(X, sim), j6 + w * emg_timing_term(X, t), rtol=1e-12)
    with pytest.raises(ValueError):
        ProblemSettings(emg_weight_reading="per_muscle")


def test_emg_timing_is_circular_and_uses_hams_for_bfsh():
    t = make_targets()
    g = {name: i for i, name in enumerate(EXCITATION_GROUPS)}
    assert np.isnan(t.emg_onset_deg[g["PSOAS"]])
    assert t.emg_onset_deg[g["BFsh"]] == t.emg_onset_deg[g["HAMS"]] == 10
    x = np.zeros(27)
    x[:9] = np.where(np.isnan(t.emg_onset_deg), 0.0, t.emg_onset_deg)
    x[9:18] = np.where(np.isnan(t.emg_offset_deg), 0.0, t.emg_offset_deg)
    assert emg_timing_term(x, t)[0] == 0.0
    x2 = x.copy()
    x2[g["GMAX"]] = 355.0  # 15 deg after the EMG onset at 340
    x2[g["HAMS"]] = 350.0  # 20 deg BEFORE the onset at 10 deg, across TDC: not 340 deg
    expected = (15 / 15) ** 2 + (20 / 20) ** 2
    assert emg_timing_term(x2, t)[0] == pytest.approx(expected)
    # PSOAS timing does not matter
    x3 = x.copy()
    x3[g["PSOAS"]] = 123.0
    assert emg_timing_term(x3, t)[0] == 0.0


def test_rms_errors_in_units_and_per_unit_subtotals():
    t = make_targets()
    offsets = np.array([3.0, -4.0, 2.0, 1.5, 10.0, 20.0, 30.0])
    tracked = t.mean + offsets[:, None]
    x = np.zeros(27)
    x[:9] = np.nan_to_num(t.emg_onset_deg) + 10.0  # every onset 10 deg late, offsets exact
    x[9:18] = np.nan_to_num(t.emg_offset_deg)
    r = rms_errors(tracked, x, t)
    assert list(r) == ["pedal_angle", "pedal_force_x", "pedal_force_y", "crank_torque", "hip_moment",
                       "knee_moment", "ankle_moment", "emg_timing", "total_deg", "total_N", "total_N_m"]
    for k, q in enumerate(TRACKED_QUANTITIES):
        assert r[q] == pytest.approx(abs(offsets[k]))
    assert r["emg_timing"] == pytest.approx(np.sqrt(100 / 2))  # 8 residuals of 10 deg and 8 of 0
    g = {q: abs(offsets[k]) for k, q in enumerate(TRACKED_QUANTITIES)}
    assert r["total_deg"] == pytest.approx(g["pedal_angle"] + np.sqrt(50))
    assert r["total_N"] == pytest.approx(g["pedal_force_x"] + g["pedal_force_y"])
    assert r["total_N_m"] == pytest.approx(g["crank_torque"] + g["hip_moment"] + g["knee_moment"]
                                           + g["ankle_moment"])
    assert "total" not in r


def test_normalised_rms_forms_are_the_criterion_terms_and_percentages_of_the_range():
    t = make_targets()
    rng = np.random.default_rng(5)
    tracked = t.mean + rng.normal(size=(7, N_GRID)) * t.sd
    x = np.concatenate([rng.uniform(0, 360, 18), rng.uniform(0, 1, 9)])
    tab = rms_table(tracked, x, t)
    phys, pct, sdu = tab["physical"], tab["pct_of_range"], tab["sd_units"]
    terms = tracking_terms(tracked[None], t)[0]
    for k, q in enumerate(TRACKED_QUANTITIES):
        # second route: the SD form squared times n is the criterion's term J_q (NH98 eq. 4)
        assert sdu[q] ** 2 * N_GRID == pytest.approx(terms[k], rel=1e-12)
        assert pct[q] == pytest.approx(100 * phys[q] / (t.mean[k].max() - t.mean[k].min()), rel=1e-12)
    n_mus = int(t.emg_mask.sum())
    assert sdu["emg_timing"] ** 2 * 2 * n_mus == pytest.approx(emg_timing_term(x, t)[0], rel=1e-12)
    assert pct["emg_timing"] == pytest.approx(100 * phys["emg_timing"] / 360)
    for form in (pct, sdu):
        assert form["total"] == pytest.approx(sum(form[q] for q in RMS_ROWS))
    assert "total" not in phys


def test_user_criterion_from_mapping_and_errors():
    c = criterion_from_mapping({"name": "mine", "terms": [["crank_torque", 2.0], ["emg_timing", 1]]})
    assert c.quantity_weights[TRACKED_QUANTITIES.index("crank_torque")] == 2.0 and c.emg_weight == 1.0
    for bad in ({"terms": [["torque", 1.0]]}, {"terms": []}, {"terms": [["crank_torque", -1.0]]},
                {"terms": [["crank_torque", 1.0], ["crank_torque", 2.0]]}, {"terms": [["crank_torque"]]}):
        with pytest.raises(ValueError):
            criterion_from_mapping(bad)
    with pytest.raises(ValueError):
        Criterion("zero", (("crank_torque", 0.0),))


def test_targets_must_have_positive_sd():
    t = make_targets()
    sd = t.sd.copy()
    sd[2, 5] = 0.0
    with pytest.raises(ValueError, match="SD"):
        TrackingTargets(GRID, t.mean, sd, t.emg_onset_deg, t.emg_onset_sd_deg, t.emg_offset_deg,
                        t.emg_offset_sd_deg)


def _fake_result(tracked, cadence, ok, delta_ke=None, brake_work=None):
    m = len(cadence)
    return types.SimpleNamespace(tracked=np.asarray(tracked), mean_cadence_rpm=np.asarray(cadence),
                                 ok=np.asarray(ok),
                                 delta_kinetic_energy_J=np.zeros(m) if delta_ke is None else np.asarray(delta_ke),
                                 brake_work_J=np.full(m, 150.0) if brake_work is None else np.asarray(brake_work))


def test_penalties_failed_stalled_and_cadence_band():
    t = make_targets()
    settings = ProblemSettings()
    crit = NAMED_CRITERIA["J6"]
    prob = ExcitationProblem(lambda X: None, crit, t, settings=settings)
    X = np.tile(np.r_[np.full(18, 100.0), np.full(9, 0.5)], (6, 1))
    tracked = np.repeat((t.mean + t.sd)[None], 6, axis=0)
    tracked[3, 0, 0] = np.nan
    cadence = np.array([90.0, 92.0, 93.0, 86.0, 5.0, 91.0])
    ok = np.array([True, True, True, True, True, False])
    f = prob.penalised(X, _fake_result(tracked, cadence, ok))
    j = 7 * N_GRID
    assert f[0] == pytest.approx(j) and f[1] == pytest.approx(j)  # inside the band (edge included)
    n = prob.n_points
    assert f[2] == pytest.approx(j + settings.cadence_penalty_weight * n * (1 / 2 + (1 / 2) ** 2))
    assert f[3] == settings.failure_penalty  # non-finite output
    assert f[4] == settings.failure_penalty  # stalled
    assert f[5] == settings.failure_penalty  # failed
    assert prob.n_failed == 3 and prob.n_out_of_band == 1
    # Continuity at the band edge
    f_edge = prob.penalised(X[:2], _fake_result(tracked[:2], [92.0, 92.0 + 1e-11], [True, True]))
    assert f_edge[1] - f_edge[0] < 1e-6


def test_steady_state_penalty_zero_inside_the_band_exact_outside_and_continuous_at_the_edge():
    t = make_targets()
    settings = ProblemSettings()
    band, w = settings.steady_state_band, settings.steady_state_penalty_weight
    assert band == 0.02 and w > 0  # on by default
    prob = ExcitationProblem(lambda X: None, NAMED_CRITERIA["J6"], t, settings=settings)
    n = prob.n_points
    X = np.tile(np.r_[np.full(18, 100.0), np.full(9, 0.5)], (7, 1))
    tracked = np.repeat((t.mean + t.sd)[None], 7, axis=0)
    work = 150.0
    # delta KE as fractions of the brake work: inside, on the edge (both signs), outside by 1 and 3 band-widths,
    # coasting like the unconstrained J6 optimum (-34 %), and a run whose brake absorbed nothing
    frac = np.array([0.0, 0.01, -band, band, -2 * band, 4 * band, -0.34])
    brake = np.full(7, work)
    brake[6] = 0.0
    f = prob.penalised(X, _fake_result(tracked, np.full(7, 90.0), np.ones(7, bool), frac * work, brake))
    j = 7 * N_GRID
    np.testing.assert_allclose(f[:4], j, rtol=1e-12)
    assert f[4] == pytest.approx(j + w * n * (1 + 1))
    assert f[5] == pytest.approx(j + w * n * (3 + 9))
    assert f[6] == settings.failure_penalty  # no brake work: failed
    assert prob.n_not_steady == 2 and prob.n_failed == 1 and prob.n_out_of_band == 0
    np.testing.assert_allclose(prob.last_info.delta_ke_fraction[:6], frac[:6], rtol=1e-12)
    # continuity at the edge (a step of 1e-12 in the fraction moves the objective by ~ w n 1e-12 / band)
    eps = 1e-12
    fe = prob.penalised(X[:2], _fake_result(tracked[:2], [90.0, 90.0], [True, True],
                                            np.array([-band, -band - eps]) * work, [work, work]))
    assert 0 <= fe[1] - fe[0] < 1e-6
    # 0 switches the constraint off: the coasting candidate costs its criterion only, and no fields are needed
    off = ExcitationProblem(lambda X: None, NAMED_CRITERIA["J6"], t,
                            settings=ProblemSettings(steady_state_penalty_weight=0.0))
    f_off = off.penalised(X[:1], types.SimpleNamespace(tracked=tracked[:1], mean_cadence_rpm=np.array([90.0]),
                                                       ok=np.array([True])))
    assert f_off[0] == pytest.approx(j) and off.n_not_steady == 0
    with pytest.raises(ValueError, match="steady_state_penalty_weight"):
        prob.penalised(X[:1], types.SimpleNamespace(tracked=tracked[:1], mean_cadence_rpm=np.array([90.0]),
                                                    ok=np.array([True])))
    with pytest.raises(ValueError, match="steady_state_band"):
        ProblemSettings(steady_state_band=0.0)


def test_angles_wrapped_for_the_model_and_fixed_parameters():
    t = make_targets()
    x_fixed = np.r_[np.full(18, 100.0), np.full(9, 0.5)]
    free = np.zeros(27, bool)
    free[[0, 9, 18]] = True
    prob = ExcitationProblem(lambda X: None, NAMED_CRITERIA["J1"], t, free=free, x_fixed=x_fixed,
                             settings=ProblemSettings(onset_bounds_deg=(-60.0, 120.0)))
    assert prob.lower[0] == -60.0 and prob.upper[0] == 120.0
    X = prob.expand(np.array([[-30.0, 200.0, 0.9]]))
    assert X[0, 0] == -30.0 and X[0, 1] == 100.0 and X[0, 18] == 0.9
    assert to_model_vector(X)[0, 0] == 330.0
    with pytest.raises(ValueError):
        ProblemSettings(onset_bounds_deg=(-200.0, 200.0))
