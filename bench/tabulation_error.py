"""Interpolation error of the tabulated leg geometry against the exact routines (issue 13).

Usage::

    python3 bench/tabulation_error.py [--points 4000] [--seed 1] [--theta-step 2.5] [--phi-step 2.5]

Draws random (crank angle, pedal angle) points over the table's pedal-angle range restricted to the pedal
angles the simulations visit (-55..+10 deg), evaluates every tabulated quantity exactly (loop closure, Jacobians,
mass-matrix, velocity and gravity terms, musculotendon lengths and moment arms) and by interpolation, and prints
per group the largest absolute error and that error relative to the group's largest magnitude over the points.
Then simulates the shipped example with both routes (RK4, 1 ms) and prints the difference of each tracked
quantity of the last revolution as % of its RMS.
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

from cyclecli.io.excitations import read_excitations
from cyclecli.model import simulate as S
from cyclecli.model.layout import SC_SCALE
from cyclecli.model.model import load_model
from cyclecli.model.tabulation import FIELDS, NV, Geometry, TableGrid, interpolate_leg, node_values

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "cyclecli", "model", "data", "example_excitations.toml")


def interpolation_errors(cm, *, points, seed, phi_range_deg=(-55.0, 9.9)):
    """Per field group: (max abs error, max abs error / max |exact value|) over random points."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, 2 * math.pi, points)
    phi = np.radians(rng.uniform(*phi_range_deg, points))
    exact = np.empty((points, 1, NV))
    for k in range(points):
        node_values(theta[k:k + 1], phi[k:k + 1], cm.geo, cm.tx_table, cm.ty_table, cm.com_local, cm.mass,
                    cm.inertia, cm.horner_codes, cm.coefficients, float(cm.sc[SC_SCALE]), exact[k:k + 1])
    exact = exact[:, 0]
    interp = np.empty((2, NV))
    approx = np.empty((points, NV))
    for k in range(points):
        if not interpolate_leg(cm.table_nodes, cm.table_grid, theta[k], phi[k], interp, 0):
            raise RuntimeError("point outside the table")
        approx[k] = interp[0]
    out = {}
    for name, (i0, i1) in FIELDS.items():
        err = np.abs(approx[:, i0:i1] - exact[:, i0:i1]).max()
        out[name] = (err, err / np.abs(exact[:, i0:i1]).max())
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--theta-step", type=float, default=2.5)
    ap.add_argument("--phi-step", type=float, default=2.5)
    args = ap.parse_args()
    model = load_model()
    grid = TableGrid(theta_step_deg=args.theta_step, phi_step_deg=args.phi_step)
    cm = S.compile_model(model, table_grid=grid)
    g = cm.table_grid
    print(f"table {cm.table_nodes.shape} ({cm.table_nodes.nbytes / 1e6:.1f} MB), pedal angle "
          f"{math.degrees(g[2]):.1f}..{math.degrees(g[2] + g[3] * (g[4] - 1)):.1f} deg")
    for name, (err, rel) in interpolation_errors(cm, points=args.points, seed=args.seed).items():
        print(f"  {name:4s} max abs error {err:.3e}  relative to max |value| {rel:.2e}")
    pattern = read_excitations(EXAMPLE)
    exact = S.simulate(model, pattern, compiled=S.compile_model(model, geometry=Geometry.EXACT))
    tab = S.simulate(model, pattern, compiled=cm)
    def rms(x):
        return np.sqrt(np.mean(x ** 2))

    diffs = {k: 100 * rms(tab.last_revolution[k] - exact.last_revolution[k]) / rms(exact.last_revolution[k])
             for k in S.TRACKED_KEYS}
    print("example, RK4 1 ms, tabulated vs exact geometry, tracked quantities (% of RMS): "
          + ", ".join(f"{k} {v:.4f}" for k, v in diffs.items()))


if __name__ == "__main__":
    main()
