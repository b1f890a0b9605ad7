"""Tabulated leg geometry (cyclecli.model.tabulation) against the exact routines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cyclecli.model import simulate as S
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.layout import SC_SCALE
from cyclecli.model.model import load_model
from cyclecli.model.tabulation import FIELDS, NV, Geometry, interpolate_leg, node_values

GROUPS = {"PSOAS": (200, 340, 0.3), "GMAX": (340, 130, 0.5), "VAS": (300, 110, 0.5), "HAMS": (10, 240, 0.3),
          "SOL": (350, 132, 0.4), "BFsh": (160, 300, 0.3), "GAS": (20, 260, 0.3), "RF": (240, 100, 0.3),
          "TA": (270, 80, 0.15)}

# largest interpolation error relative to the largest magnitude of each group over the pedal angles the
# simulations visit; measured with the default 2.5 deg grid (bench/tabulation_error.py): z 4.5e-6, jz 8.6e-5,
# m 2.7e-4, bv 1.4e-3, g 2.0e-5, lmt 9.6e-7, r 1.0e-5
BOUNDS = {"z": 2e-5, "jz": 3e-4, "m": 1e-3, "bv": 5e-3, "g": 1e-4, "lmt": 5e-6, "r": 5e-5}


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def cm(model):
    return S.compile_model(model)


def _exact(cm, theta, phi):
    out = np.empty((1, 1, NV))
    node_values(np.array([theta]), np.array([phi]), cm.geo, cm.tx_table, cm.ty_table, cm.com_local, cm.mass,
                cm.inertia, cm.horner_codes, cm.coefficients, float(cm.sc[SC_SCALE]), out)
    return out[0, 0]


def _interp(cm, theta, phi):
    tv = np.zeros((2, NV))
    assert interpolate_leg(cm.table_nodes, cm.table_grid, theta, phi, tv, 1)
    return tv[1]


def test_interpolant_reproduces_the_nodes(cm):
    n_t, dt, phi0, dp, n_p = cm.table_grid
    for i, j in ((0, 0), (17, 5), (100, int(n_p) - 2), (int(n_t) - 1, 11)):
        theta, phi = i * dt, phi0 + j * dp
        np.testing.assert_allclose(_interp(cm, theta, phi), _exact(cm, theta, phi), rtol=1e-11, atol=1e-11)


def test_interpolation_error_is_small(cm):
    rng = np.random.default_rng(3)
    pts = [(rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(-55.0, 9.9))) for _ in range(300)]
    exact = np.array([_exact(cm, t, p) for t, p in pts])
    approx = np.array([_interp(cm, t, p) for t, p in pts])
    for name, (i0, i1) in FIELDS.items():
        rel = np.abs(approx[:, i0:i1] - exact[:, i0:i1]).max() / np.abs(exact[:, i0:i1]).max()
        assert rel < BOUNDS[name], f"{name}: {rel:.2e}"


def test_interpolant_is_c1_across_cell_edges(cm):
    """One-sided slopes on both sides of a cell edge (in theta, in phi, and at the periodic seam) agree: the
    interpolant is C1 (C2 in fact, a tensor-product cubic spline), so RK4 keeps its order. A C0 interpolant
    (bilinear) would jump by about 1e-2 of the slope here."""
    n_t, dt, phi0, dp, n_p = cm.table_grid
    eps = 1e-6
    for theta, phi, axis in ((37 * dt, phi0 + 10.4 * dp, 0), (12.3 * dt, phi0 + 15 * dp, 1),
                             (0.0, phi0 + 20.7 * dp, 0), (2 * math.pi, phi0 + 5.5 * dp, 0)):
        d = np.array([eps, 0.0]) if axis == 0 else np.array([0.0, eps])
        x = np.array([theta, phi])
        f0 = _interp(cm, *x)
        left = (f0 - _interp(cm, *(x - d))) / eps
        right = (_interp(cm, *(x + d)) - f0) / eps
        assert np.all(np.abs(left - right) < 1e-4 * np.maximum(np.abs(left), 1.0))


def test_outside_the_pedal_range_the_exact_path_is_used(cm):
    tv = np.zeros((2, NV))
    top = cm.table_grid[2] + cm.table_grid[3] * (cm.table_grid[4] - 1)
    assert not interpolate_leg(cm.table_nodes, cm.table_grid, 1.0, top + 0.01, tv, 0)
    assert not interpolate_leg(cm.table_nodes, cm.table_grid, 1.0, cm.table_grid[2] - 0.01, tv, 0)
    assert np.all(tv == 0.0)


def test_tabulated_and_exact_simulations_agree(model, cm):
    """Two routes through the whole model: tracked quantities within 0.05 % of their RMS (measured 0.002 %),
    far below the RK4-vs-Radau error at 1 ms (docs/model.md)."""
    pattern = ExcitationPattern.from_groups(GROUPS)
    tab = S.simulate(model, pattern, compiled=cm)
    exact = S.simulate(model, pattern, geometry=Geometry.EXACT)
    assert tab.ok and exact.ok
    for key in S.TRACKED_KEYS:
        a, b = tab.last_revolution[key], exact.last_revolution[key]
        assert np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)) < 5e-4, key
