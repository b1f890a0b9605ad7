"""Per-actuator operating range over the last simulated revolution (fibre length, force, tendon strain).

Usage::

    python3 bench/operating_ranges.py [EXCITATIONS.toml] [--model MODEL.toml] [--parameter-set delp1990]
                                      [--curves simm_schutte1993] [--revolutions 4] [--kinematics-from delp1990]

Simulates the excitation pattern (default: the shipped example; an optimum's ``best_excitations.toml`` works
too, with its model file) with the model file (default: the shipped one) and the chosen parameter set and
curves, and prints for each actuator of both legs over the last revolution: the normalised fibre length
``l_M / l_o`` (min-max), the tendon force (min-max, N and peak in F0), the peak passive fibre force (N and F0),
the tendon strain (min-max) and flags (``slack``: tendon slack all cycle; ``>1.5 l_o``: fibres beyond 1.5 l_o;
``stop``: fibre on its hard stop). The cadence and crank power per revolution head the table.

A parameter set whose simulation fails can still be inspected on the motion of
another set: ``--kinematics-from delp1990`` simulates with that set and evaluates the requested set's fibres at
the recorded musculotendon lengths, velocities and activations (force equilibrium with the whole MT velocity
taken up by the fibre, :func:`cyclecli.model.musculotendon.equilibrium.equilibrium_fiber_lengths`). That is a
quasi-static estimate of where those fibres would operate on that motion, not a simulation.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys

import numpy as np

from cyclecli.conventions import MUSCLE_NAMES
from cyclecli.io.excitations import read_excitations
from cyclecli.model import musculotendon as M
from cyclecli.model import simulate as S
from cyclecli.model.model import load_model
from cyclecli.model.musculotendon.curves import CurveSet
from cyclecli.model.musculotendon.data import ParameterSet, load_hill_curves

logger = logging.getLogger(__name__)

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "cyclecli", "model", "data", "example_excitations.toml")


def operating_ranges(model, pattern, /, *, revolutions=4, kinematics_from=None):
    """Rows of per-actuator ranges (dicts) and a note on how they were obtained."""
    t = model.tables
    muscles = model.muscle_set()  # the one reader of [muscles] parameter_set
    curves = load_hill_curves(model.muscle_file, curve_set=t.muscles.muscle_curves)
    mp = M.pack_muscle_parameters(peak_isometric_force_N=muscles.peak_isometric_force_N,
                                  optimal_fiber_length_m=muscles.optimal_fiber_length_m,
                                  tendon_slack_length_m=muscles.tendon_slack_length_m,
                                  pennation_at_optimal_rad=muscles.pennation_at_optimal_rad)
    if kinematics_from is None:
        res = S.simulate(model, pattern, revolutions=revolutions)
        if not res.ok:
            raise RuntimeError(f"simulation failed ({res.status}); try --kinematics-from delp1990")
        last = res.last_revolution
        lm = last["fiber_length_m"]
        force = last["muscle_force_N"]
        note = (f"simulated; cadence per revolution {np.round(res.cadence_rpm_per_revolution, 2).tolist()} rpm, "
                f"mean crank power {np.round(res.mean_power_W_per_revolution, 1).tolist()} W")
    else:
        ref_model = model.replace(muscles=dataclasses.replace(t.muscles, parameter_set=ParameterSet(kinematics_from)))
        res = S.simulate(ref_model, pattern, revolutions=revolutions)
        if not res.ok:
            raise RuntimeError(f"reference simulation with {kinematics_from} failed ({res.status})")
        last = res.last_revolution
        lmt, vmt, act = (last[k] for k in ("mt_length_m", "mt_velocity_m_s", "activation"))
        n = lmt.shape[0]
        mp2 = np.tile(np.vstack([mp, mp]), (n, 1))
        lm = M.equilibrium_fiber_lengths(lmt.ravel(), act.ravel(), muscle_params=mp2,
                                         curve_params=curves.as_array(), vmt_m_s=vmt.ravel()).reshape(lmt.shape)
        force = M.musculotendon_outputs(lmt.ravel(), lm.ravel(), act.ravel(), muscle_params=mp2,
                                        curve_params=curves.as_array())["tendon_force_N"].reshape(lmt.shape)
        note = (f"quasi-static on the motion of {kinematics_from} (cadence "
                f"{np.round(res.cadence_rpm_per_revolution, 2).tolist()} rpm)")
    lmt = last["mt_length_m"]
    rows = []
    for k in range(2 * len(MUSCLE_NAMES)):
        i = k % len(MUSCLE_NAMES)
        name = MUSCLE_NAMES[i]
        f0, lo, lts, h = mp[i]
        ln = lm[:, k] / lo
        cosa = M.pennation_cosine(lm[:, k], thickness_m=h, curves=curves)
        strain = (lmt[:, k] - np.maximum(lm[:, k], h / np.sin(curves.max_pennation_rad)) * cosa - lts) / lts
        fpe = M.passive_force_length(ln, curves=curves)
        flags = []
        if np.all(strain <= 0.0):
            flags.append("slack")
        if ln.max() > 1.5:
            flags.append(">1.5 l_o")
        if ln.min() <= curves.min_fiber_length_norm * (1 + 1e-6):
            flags.append("stop")
        rows.append({"actuator": name, "leg": "right" if k < len(MUSCLE_NAMES) else "left",
                     "fiber_length_norm_min": ln.min(), "fiber_length_norm_max": ln.max(),
                     "force_N_min": force[:, k].min(), "force_N_max": force[:, k].max(),
                     "force_F0_max": force[:, k].max() / f0,
                     "peak_passive_force_N": fpe.max() * f0, "peak_passive_force_F0": fpe.max(),
                     "tendon_strain_min": strain.min(), "tendon_strain_max": strain.max(), "flags": flags})
    return rows, note


def main(argv=None) -> int:
    """Command-line entry point: print a markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("excitations", nargs="?", default=EXAMPLE)
    parser.add_argument("--model", default=None, help="model TOML (default: the shipped one)")
    parser.add_argument("--parameter-set", choices=[p.value for p in ParameterSet], default=None)
    parser.add_argument("--curves", choices=[c.value for c in CurveSet], default=None)
    parser.add_argument("--revolutions", type=int, default=4)
    parser.add_argument("--kinematics-from", choices=[p.value for p in ParameterSet], default=None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    model = load_model(args.model)
    mt = model.tables.muscles
    if args.parameter_set:
        mt = dataclasses.replace(mt, parameter_set=ParameterSet(args.parameter_set))
    if args.curves:
        mt = dataclasses.replace(mt, muscle_curves=CurveSet(args.curves))
    model = model.replace(muscles=mt)
    rows, note = operating_ranges(model, read_excitations(args.excitations), revolutions=args.revolutions,
                                  kinematics_from=args.kinematics_from)
    out = sys.stdout
    out.write(f"parameter set {mt.parameter_set.value}, curves {mt.muscle_curves.value}, revolution "
              f"{args.revolutions}: {note}\n\n")
    out.write("| actuator | leg | l_M/l_o min-max | force N min-max (peak F0) | peak passive N (F0) | "
              "tendon strain min-max | flags |\n")
    out.write("|---|---|---|---|---|---|---|\n")
    for r in rows:
        out.write(f"| {r['actuator']} | {r['leg']} | {r['fiber_length_norm_min']:.2f}-"
                  f"{r['fiber_length_norm_max']:.2f} | {r['force_N_min']:.0f}-{r['force_N_max']:.0f} "
                  f"({r['force_F0_max']:.2f}) | "
                  f"{r['peak_passive_force_N']:.0f} ({r['peak_passive_force_F0']:.2f}) | "
                  f"{r['tendon_strain_min']:.4f}-{r['tendon_strain_max']:.4f} | {', '.join(r['flags'])} |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
