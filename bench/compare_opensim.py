"""cyclecli vs OpenSim on the exported model: musculotendon lengths and moment arms, agreement and speed.

    python3 bench/compare_opensim.py [--postures 50] [--seed 14]

Needs the ``opensim`` extra. Exports the shipped model (``leg_model_xml``), evaluates the 15 right-leg actuators
(force-weighted gait2392 components) at random postures over the polynomials' fitted cycling range in OpenSim,
with cyclecli's exact path code and with cyclecli's compiled polynomials (what the simulation uses), and prints
the largest differences and the wall time of each route in the same run. Forward
simulation: then ``--forward`` runs cyclecli's 4 revolutions of the example excitations and OpenSim's
integration of the 4th from cyclecli's state and excitations, and prints the RMS differences and both wall times
(same process, one after the other).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--postures", type=int, default=50)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--forward", action="store_true", help="also compare a forward simulation of one revolution")
    ap.add_argument("--accuracy", type=float, default=1e-6, help="OpenSim integrator accuracy (--forward)")
    args = ap.parse_args()
    import opensim as osim

    osim.Logger.removeFileSink()  # no opensim.log in the working directory

    from cyclecli.io.opensim import component_names, leg_model_xml
    from cyclecli.model.model import load_model
    from cyclecli.model.musclegeometry import load_muscle_geometry

    model = load_model()
    scale = float(model.tables.rider.geometry_scale)
    geo = load_muscle_geometry(model.muscle_file)
    rng = np.random.default_rng(args.seed)
    lo, hi = geo.fit_range_rad[:, 0], geo.fit_range_rad[:, 1]
    q = lo + (hi - lo) * rng.random((args.postures, 3))
    names, weights = component_names(geo), geo.weights
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bicycle_rider.osim"
        f.write_text(leg_model_xml(model, bicycle=False))  # moment arms with the other coordinates free
        m = osim.Model(str(f))
        s = m.initSystem()
    cs, muscles = m.getCoordinateSet(), m.getMuscles()
    coords = [cs.get("hip_flexion_r"), cs.get("knee_angle_r"), cs.get("ankle_angle_r")]
    L_os, R_os = np.zeros((q.shape[0], 15)), np.zeros((q.shape[0], 15, 3))
    t0 = time.perf_counter()
    for k in range(q.shape[0]):
        coords[0].setValue(s, float(q[k, 0]), False)
        coords[1].setValue(s, float(-q[k, 1]), False)
        coords[2].setValue(s, float(q[k, 2]), True)
        m.realizePosition(s)
        for i, (comps, w) in enumerate(zip(names, weights, strict=True)):
            for c, wi in zip(comps, w, strict=True):
                mu = muscles.get(c)
                L_os[k, i] += wi * mu.getLength(s)
                for j, sign in enumerate((1.0, -1.0, 1.0)):
                    R_os[k, i, j] += sign * wi * mu.computeMomentArm(s, coords[j])
    t_os = time.perf_counter() - t0
    t0 = time.perf_counter()
    L_ex, R_ex = geo.exact_lengths_and_moment_arms(q, scale=scale)
    t_ex = time.perf_counter() - t0
    geo.lengths_and_moment_arms(q[:1], scale=scale)  # compile
    t0 = time.perf_counter()
    L_po, R_po = geo.lengths_and_moment_arms(q, scale=scale)
    t_po = time.perf_counter() - t0
    rng_deg = np.round(np.rad2deg(geo.fit_range_rad), 6).tolist()
    print(f"{args.postures} postures, 15 actuators (right leg), fitted range {rng_deg} deg")
    print(f"OpenSim vs cyclecli exact paths:  length {np.abs(L_os - L_ex).max():.2e} m, "
          f"moment arm {np.abs(R_os - R_ex).max():.2e} m")
    print(f"OpenSim vs cyclecli polynomial:   length {np.abs(L_os - L_po).max():.2e} m, "
          f"moment arm {np.abs(R_os - R_po).max():.2e} m (fit tolerance {geo.max_length_error_m.max():.2e} / "
          f"{geo.max_moment_arm_error_m.max():.2e} m)")
    print(f"wall time: OpenSim {t_os * 1e3:.1f} ms (length + 3 moment arms of 25 components), cyclecli exact paths "
          f"(numpy) {t_ex * 1e3:.1f} ms, cyclecli polynomial (numba) {t_po * 1e3:.3f} ms; "
          f"OpenSim / polynomial = {t_os / t_po:.0f}x")
    if args.forward:
        from cyclecli.io.excitations import read_excitations
        from cyclecli.io.opensim_forward import compare_one_revolution
        from cyclecli.resources import example_excitations

        c = compare_one_revolution(model, read_excitations(example_excitations()), revolution=4,
                                   accuracy=args.accuracy)
        print(f"forward, 4th revolution of the example excitations ({c.time_s[-1]:.3f} s, OpenSim accuracy "
              f"{args.accuracy:g}), RMS differences OpenSim - cyclecli:")
        for k, v in c.rms.items():
            if k != "muscle_force_N_by_actuator":
                print(f"  {k:24s} {v:.4g}")
        worst = sorted(c.rms["muscle_force_N_by_actuator"].items(), key=lambda kv: -kv[1])[:6]
        print("  largest muscle-force RMS (N): " + ", ".join(f"{n} {v:.1f}" for n, v in worst))
        print(f"wall time of the revolution: OpenSim {c.opensim_wall_s:.2f} s, cyclecli {c.cyclecli_wall_s * 1e3:.1f} "
              f"ms; ratio {c.opensim_wall_s / c.cyclecli_wall_s:.0f}x")


if __name__ == "__main__":
    main()
