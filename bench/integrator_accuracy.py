"""Accuracy of the fixed-step integrators against the stiff reference, over many excitation patterns (issue 5).

Usage::

    python3 bench/integrator_accuracy.py [--random 24] [--seed 5] [--methods rk4:0.001,etdrk4:0.002]
                                         [--cache /tmp/radau_refs.npz]

For the test pattern of ``tests/test_model_simulate.py``, the shipped ``example_excitations.toml`` and ``--random``
patterns drawn around the example (onsets/offsets +-40 deg, magnitudes +-0.2, the neighbourhood an optimiser
explores), it simulates 4 revolutions with ``solve_ivp(Radau, rtol 1e-8, atol 1e-10)`` (cached in ``--cache``)
and with each ``method:step``, and prints per method the error of each tracked quantity of the last revolution
as a percentage of the reference's RMS: median, 90th percentile and maximum over the patterns (over the
patterns that the reference completes), the number of runs that failed where Radau did not, and the median
integration time of one run on one thread.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numba
import numpy as np

from cyclecli.io.excitations import read_excitations
from cyclecli.model import integrate as I
from cyclecli.model import simulate as S
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.layout import NREC_CORE
from cyclecli.model.model import load_model
from cyclecli.model.rhs import exc_array
from cyclecli.model.tabulation import Geometry

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "cyclecli", "model", "data", "example_excitations.toml")
TEST_GROUPS = {"PSOAS": (200, 340, 0.3), "GMAX": (340, 130, 0.5), "VAS": (300, 110, 0.5), "HAMS": (10, 240, 0.3),
               "SOL": (350, 132, 0.4), "BFsh": (160, 300, 0.3), "GAS": (20, 260, 0.3), "RF": (240, 100, 0.3),
               "TA": (270, 80, 0.15)}


def patterns(n_random, seed):
    example = read_excitations(EXAMPLE)
    out = [("test", ExcitationPattern.from_groups(TEST_GROUPS)), ("example", example)]
    rng = np.random.default_rng(seed)
    x0 = example.to_vector()
    for k in range(n_random):
        x = x0.copy()
        x[:18] = np.mod(x[:18] + rng.uniform(-40.0, 40.0, 18), 360.0)
        x[18:] = np.clip(x[18:] + rng.uniform(-0.2, 0.2, 9), 0.0, 1.0)
        out.append((f"random{k}", ExcitationPattern.from_vector(x)))
    return out


def rel_errors(res, ref):
    return np.array([np.sqrt(np.mean((res.last_revolution[k] - ref[k]) ** 2)) / np.sqrt(np.mean(ref[k] ** 2))
                     for k in S.TRACKED_KEYS])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--random", type=int, default=24)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--methods", default="rk4:0.001,rk4:0.002,etdrk4:0.002,etdrk4:0.0025")
    ap.add_argument("--cache", default="/tmp/cyclecli_radau_refs.npz")
    ap.add_argument("--geometry", default="tabulated", choices=[g.value for g in Geometry],
                    help="leg geometry of the fixed-step runs (Radau always uses the exact one)")
    args = ap.parse_args()
    model = load_model()
    cm = S.compile_model(model, geometry=Geometry(args.geometry))
    pats = patterns(args.random, args.seed)
    cache = dict(np.load(args.cache)) if os.path.exists(args.cache) else {}
    refs = {}
    for name, p in pats:
        key = f"{args.seed}_{name}"
        if key + "_pedal_angle_deg" not in cache and key + "_failed" not in cache:
            r = S.simulate(model, p, integrator="radau", rtol=1e-8, atol=1e-10, compiled=cm)
            if r.ok:
                for k in S.TRACKED_KEYS:
                    cache[f"{key}_{k}"] = r.last_revolution[k]
            else:
                cache[key + "_failed"] = np.zeros(1)
            np.savez(args.cache, **cache)
        if key + "_failed" not in cache:
            refs[name] = {k: cache[f"{key}_{k}"] for k in S.TRACKED_KEYS}
    print(f"{len(refs)} of {len(pats)} patterns complete with Radau (rtol 1e-8); fixed-step geometry {args.geometry}")
    numba.set_num_threads(1)
    for spec in args.methods.split(","):
        method, step = spec.split(":")
        step = float(step)
        errs, fails, times = [], [], []
        for name, p in pats:
            if name not in refs:
                continue
            r = S.simulate(model, p, integrator=method, step_s=step, compiled=cm)
            if not r.ok:
                fails.append(name)
                continue
            errs.append(rel_errors(r, refs[name]))
            if name in ("test", "example"):
                print(f"  {spec:16s} {name:8s} worst {100 * errs[-1].max():.3f} % "
                      f"({S.TRACKED_KEYS[int(np.argmax(errs[-1]))]})")
        y0 = S.initial_state(model, pats[1][1], compiled=cm)
        hist = np.empty((20000, NREC_CORE))
        args_i = (y0, exc_array(pats[1][1]), I.excitation_edges(pats[1][1], cm), step,
                  y0[0] + 8 * math.pi, 10.0, hist, False, -np.inf, cm.bundle())
        integrate = I.fixed_step(method)
        integrate(*args_i)
        for _ in range(9):
            c0 = time.process_time()
            integrate(*args_i)
            times.append(time.process_time() - c0)
        e = 100 * np.array(errs)
        worst = e.max(axis=1)
        print(f"{spec:16s} worst-quantity error % of RMS: median {np.median(worst):.3f}, 90th pct "
              f"{np.percentile(worst, 90):.3f}, max {worst.max():.3f}; per quantity max "
              + " ".join(f"{k.split('_')[0]}{k.split('_')[2] if k.startswith('pedal_force') else ''} {v:.2f}"
                         for k, v in zip(S.TRACKED_KEYS, e.max(axis=0), strict=True))
              + f"; failed {len(fails)} {fails[:4]}; integration median {1e3 * statistics.median(times):.1f} ms")


if __name__ == "__main__":
    main()
