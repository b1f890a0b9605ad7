"""Bike fit: the model rides the subjects' hip position and crank length; loop check and joint ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cyclecli.errors import UserInputError
from cyclecli.model import kinematics as K
from cyclecli.model.bikefit import BikeFit, BikeFitSource, loop_check, resolve_bike_fit
from cyclecli.model.model import load_model

GRID = np.arange(100) * 3.6
PEDAL = 10.0 * np.sin(np.radians(GRID) - 0.5) - 5.0  # a plausible mean pedal angle (deg, toe-up +)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_with_bike_fit_moves_the_hip_and_the_crank(model):
    m2 = model.with_bike_fit(hip_x_m=-0.22, hip_y_m=0.70, crank_length_m=0.175)
    b = m2.tables.bicycle
    assert (b.hip_x_m, b.hip_y_m, b.crank_length_m) == (-0.22, 0.70, 0.175)
    assert (m2.geo[0], m2.geo[1], m2.geo[3]) == (-0.22, 0.70, 0.175)
    # pedal masses ride at the spindles: the crank inertia follows r^2
    m_p = model.tables.bicycle.pedal_mass_kg
    assert m2.crank_inertia_kgm2 - model.crank_inertia_kgm2 == pytest.approx(2 * m_p * (0.175 ** 2 - 0.17 ** 2))
    assert model.with_bike_fit().tables.bicycle == model.tables.bicycle
    # the pedal spindle of the solved loop is where the crank puts it (the loop really closes at the new fit)
    z = np.zeros(3)
    th, ph = math.radians(100.0), math.radians(-10.0)
    z[0], z[1] = K.initial_guess(th, ph, m2.geo, m2.knee.tx_table, m2.knee.ty_table)
    assert K.solve_loop(th, ph, m2.geo, m2.knee.tx_table, m2.knee.ty_table, z) < 1e-9
    with pytest.raises(UserInputError, match="cannot reach"):
        model.with_bike_fit(hip_x_m=-0.40, hip_y_m=0.80)


def test_resolve_takes_targets_then_explicit_values(model, caplog):
    t_fit = {"hip_x_m": -0.2215, "hip_y_m": 0.7026, "crank_length_m": 0.17}
    fit = resolve_bike_fit(model, source="targets", targets_fit=t_fit)
    assert (fit.hip_x_m, fit.hip_y_m, fit.crank_length_m) == (-0.2215, 0.7026, 0.17)
    assert set(fit.sources.values()) == {"targets"}
    fit = resolve_bike_fit(model, source=BikeFitSource.MODEL, targets_fit=t_fit, crank_length_m=0.1725)
    assert (fit.hip_x_m, fit.hip_y_m) == (model.tables.bicycle.hip_x_m, model.tables.bicycle.hip_y_m)
    assert fit.crank_length_m == 0.1725 and fit.sources["crank_length_m"] == "config"
    with caplog.at_level("WARNING"):
        fit = resolve_bike_fit(model, source="targets", targets_fit=None)
    assert "no bike fit" in caplog.text
    assert fit == BikeFit(model.tables.bicycle.hip_x_m, model.tables.bicycle.hip_y_m, 0.17, fit.sources)
    assert fit.sources["hip_x_m"].startswith("model")
    with pytest.raises(ValueError):
        resolve_bike_fit(model, source="saddle")


def test_loop_check_ranges_and_joint_stops(model):
    c = loop_check(model, GRID, PEDAL)
    assert c.closes and c.max_residual_m < 1e-9 and c.within_joint_stops
    lo, hi = c.knee_flexion_deg
    assert 15.0 < lo < hi < 130.0
    # moving the hip up and back towards the reach limit extends the knee past its 15 deg stop
    far = model.with_bike_fit(hip_x_m=-0.27, hip_y_m=0.715)
    c_far = loop_check(far, GRID, PEDAL)
    assert c_far.closes
    assert c_far.knee_flexion_deg[0] < c.knee_flexion_deg[0]
    assert c_far.knee_flexion_deg[0] < model.tables.joint_limits.knee_extension_limit_deg
    assert not c_far.within_joint_stops
    # 2.5 cm higher the leg (foot at this pedal angle) no longer reaches the pedal near BDC: reported, not hidden
    assert not loop_check(model.with_bike_fit(hip_x_m=-0.27, hip_y_m=0.74), GRID, PEDAL).closes
