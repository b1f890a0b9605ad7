"""The paper's rule for equivalent muscles, checked: torque-angle curves of each actuator against its components.

Usage::

    python3 bench/equivalent_muscles.py [--parameter-set neptune_hull_1998] [--points 41]

Neptune & Hull (1998, Methods): "the isometric force in each equivalent muscle was adjusted so that the
torque-angle curve matched the summed torque-angle curves of the lumped muscles". For each actuator and each
joint it crosses, the joint is swept over its range in the cycle (:data:`CYCLE_RANGE_DEG`, the other joints at
the middle of theirs) and two isometric torque curves at full activation are compared (unscaled 1.80 m Delp leg,
SIMM/Schutte 1993 curves of the muscle data file, tendon and fibre in isometric equilibrium):

* the actuator: the chosen parameter set (default Table 1) on its representative's path (+ path offset);
* the sum of its components: each gait2392 muscle it stands for with its own Delp (1990) SIMM leg-model
  parameters on its own path.

Printed per actuator and joint: the RMS and the worst difference (N m), the peak of the summed curve, and the
force ``F0*`` that the paper's rule gives (the least-squares scale of the actuator's curves onto the summed
curves over all its joints, times its F0) beside the set's F0. Markdown table for docs/muscle-model.md.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from cyclecli.conventions import MUSCLE_NAMES
from cyclecli.model.musclegeometry import load_muscle_geometry
from cyclecli.model.musculotendon.data import MuscleSet, ParameterSet, load_hill_curves, load_muscle_record
from cyclecli.model.musculotendon.equilibrium import equilibrium_fiber_lengths
from cyclecli.model.musculotendon.kernels import musculotendon_outputs
from cyclecli.model.musculotendon.parameters import pack_muscle_parameters
from cyclecli.model.paths import COORDINATES, MusclePath, path_length_and_moment_arms, path_point_from_opensim

CYCLE_RANGE_DEG = {"hip_flexion": (45.0, 105.0), "knee_flexion": (30.0, 125.0), "ankle_dorsiflexion": (-10.0, 25.0)}
"""Joint ranges of the cycle (deg): the example pattern (hip 53-104, knee 38-121, ankle -5-20) and the J6/J7
optima on the sample data's bike fit (hip 49-98, knee 34-119, ankle -7-23) stay inside
(docs/muscle-model.md, operating ranges)."""


def isometric_force_N(lmt_m, params, curves, /):
    """Tendon force at full activation in isometric equilibrium; ``params`` = (F0, l_o, l_s, pennation rad)."""
    lmt = np.asarray(lmt_m, dtype=float)
    mp = np.tile(pack_muscle_parameters(peak_isometric_force_N=[params[0]], optimal_fiber_length_m=[params[1]],
                                        tendon_slack_length_m=[params[2]], pennation_at_optimal_rad=[params[3]]),
                 (lmt.size, 1))
    act = np.ones(lmt.size)
    lm = equilibrium_fiber_lengths(lmt, act, muscle_params=mp, curve_params=curves.as_array())
    return musculotendon_outputs(lmt, lm, act, muscle_params=mp, curve_params=curves.as_array())["tendon_force_N"]


def sweep(j, n_points, /):
    """Postures (n, 3) sweeping joint ``j`` over its cycle range, the others at mid-range (rad)."""
    mid = [np.deg2rad(0.5 * sum(CYCLE_RANGE_DEG[c])) for c in COORDINATES]
    q = np.tile(mid, (n_points, 1))
    q[:, j] = np.deg2rad(np.linspace(*CYCLE_RANGE_DEG[COORDINATES[j]], n_points))
    return q


def torque_angle_check(parameter_set=ParameterSet.NEPTUNE_HULL_1998, /, *, n_points=41, path=None):
    """Rows per actuator and crossed joint: RMS / worst torque difference, peak summed torque, rule force."""
    rec, _ = load_muscle_record(path)
    geo = load_muscle_geometry(path)
    ms = MuscleSet.from_parameter_set(parameter_set, path=path)
    curves = load_hill_curves(path)
    comp_params = rec["component_parameters"]
    rows = []
    for i, (name, act) in enumerate(zip(MUSCLE_NAMES, rec["actuators"], strict=True)):
        own = (ms.peak_isometric_force_N[i], ms.optimal_fiber_length_m[i], ms.tendon_slack_length_m[i],
               ms.pennation_at_optimal_rad[i])
        comps = [MusclePath(c, tuple(path_point_from_opensim(p) for p in rec["paths"][c])) for c in act["components"]]
        per_joint, num, den = [], 0.0, 0.0
        for j in geo.coordinates_crossed[i]:
            q = sweep(j, n_points)
            l_eq, r_eq = geo.exact_lengths_and_moment_arms(q)
            tau_eq = isometric_force_N(l_eq[:, i], own, curves) * r_eq[:, i, j]
            tau_sum = np.zeros(n_points)
            for c in comps:
                cp = comp_params[c.name]
                ln, r = path_length_and_moment_arms(c, geo.skeleton, q)
                tau_sum += isometric_force_N(ln, (cp["peak_isometric_force_N"], cp["optimal_fiber_length_m"],
                                                  cp["tendon_slack_length_m"],
                                                  np.deg2rad(cp["pennation_at_optimal_deg"])), curves) * r[:, j]
            d = tau_eq - tau_sum
            num += float(tau_eq @ tau_sum)
            den += float(tau_eq @ tau_eq)
            per_joint.append({"joint": COORDINATES[j], "rms_Nm": float(np.sqrt(np.mean(d ** 2))),
                              "worst_Nm": float(d[np.argmax(np.abs(d))]),
                              "peak_sum_Nm": float(tau_sum[np.argmax(np.abs(tau_sum))]),
                              "peak_actuator_Nm": float(tau_eq[np.argmax(np.abs(tau_eq))])})
        rule_f0 = own[0] * num / den if den > 0 else float("nan")
        for pj in per_joint:
            rows.append({"actuator": name, "representative": act["representative"],
                         "components": len(comps), "F0_N": float(own[0]), "rule_F0_N": rule_f0, **pj})
    return rows


def main(argv=None) -> int:
    """Command-line entry point: print the markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parameter-set", choices=[p.value for p in ParameterSet],
                        default=ParameterSet.NEPTUNE_HULL_1998.value)
    parser.add_argument("--points", type=int, default=41)
    args = parser.parse_args(argv)
    rows = torque_angle_check(ParameterSet(args.parameter_set), n_points=args.points)
    out = sys.stdout
    out.write(f"parameter set {args.parameter_set}; joint ranges (deg) {CYCLE_RANGE_DEG}, others at mid-range\n\n")
    out.write("| actuator | representative (of n) | joint | peak summed / actuator N m | RMS diff N m | worst diff "
              "N m | F0 N | rule F0* N |\n|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        out.write(f"| {r['actuator']} | {r['representative']} ({r['components']}) | {r['joint']} | "
                  f"{r['peak_sum_Nm']:.1f} / {r['peak_actuator_Nm']:.1f} | {r['rms_Nm']:.1f} | {r['worst_Nm']:+.1f} | "
                  f"{r['F0_N']:.0f} | {r['rule_F0_N']:.0f} |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
