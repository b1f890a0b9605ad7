"""Micro-benchmark of the SIMD muscle kernel alone, interleaved between source trees (issue 13).

Usage::

    git worktree add --detach /tmp/old 529c4cd      # a tree to compare with (remove it afterwards)
    python3 bench/bench_muscle_kernel.py /tmp/old . [--rounds 6] [--reps 20] [--curves simm_schutte1993]

One worker process per tree (the tree first on ``PYTHONPATH``, one numba thread, its own numba cache under
``/tmp/cyclecli_kernel_cache/<n>``) simulates the shipped example (4 revolutions, RK4) once, then calls
``musculotendon.simd.tendon_forces_and_fiber_velocities_simd`` for all 30 muscles at every recorded state of
that history (about 2,700 states) from a compiled loop, ``--reps`` times per measurement. The trees are timed in
turns (A B, then B A, ...). Prints per tree the median CPU time per 30-muscle call (us), its per-round range, the
ratio of the medians, a digest of every force and velocity the kernel returned (equal digests: bit-identical
outputs) and the load average. Workers are stopped at the end, whatever happens.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

WORKER = r"""
import hashlib, json, sys, time
import numba
import numpy as np
from cyclecli.io.excitations import read_excitations
from cyclecli.model import simulate as S
from cyclecli.model.model import load_model
from cyclecli.model.musculotendon.curves import HillCurves
from cyclecli.model.musculotendon.simd import tendon_forces_and_fiber_velocities_simd as kernel

numba.set_num_threads(1)
model = load_model()
cm = S.compile_model(model)
hist = S.simulate(model, read_excitations(sys.argv[1]), compiled=cm).history
lmt = np.ascontiguousarray(hist["mt_length_m"])
states = np.zeros((lmt.shape[0], 66))
states[:, 6:36] = hist["fiber_length_m"]
states[:, 36:66] = hist["activation"]
mp = cm.muscle_params
cp = cm.curve_params if sys.argv[2] == "model" else getattr(HillCurves, sys.argv[2])().as_array()
out = np.zeros((4, 30))


@numba.njit
def loop(lmt, states, mp, cp, out, reps, res):
    for _ in range(reps):
        for r in range(lmt.shape[0]):
            kernel(30, lmt, r, 0, states[r], 6, 36, mp, cp, out, 2, 3)
            res[r, 0] = out[2]
            res[r, 1] = out[3]


res = np.zeros((lmt.shape[0], 2, 30))
loop(lmt, states, mp, cp, out, 1, res)
print(json.dumps({"ready": True, "digest": hashlib.sha256(res.tobytes()).hexdigest()[:16]}), flush=True)
for line in sys.stdin:
    reps = int(line)
    c0 = time.process_time()
    loop(lmt, states, mp, cp, out, reps, res)
    print(json.dumps({"us": (time.process_time() - c0) / (reps * lmt.shape[0]) * 1e6}), flush=True)
"""

EXAMPLE = os.path.join("cyclecli", "model", "data", "example_excitations.toml")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trees", nargs="+", help="source trees (directories holding cyclecli/)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--reps", type=int, default=20, help="passes over the history per measurement")
    ap.add_argument("--curves", default="model", choices=["model", "simm_schutte1993", "thelen2003"],
                    help="the model's curve vector (default) or one HillCurves constructor's")
    args = ap.parse_args()
    trees = [os.path.abspath(t) for t in args.trees]
    load0 = os.getloadavg()
    procs = []
    try:
        for n, tree in enumerate(trees):
            env = dict(os.environ, PYTHONPATH=tree, NUMBA_NUM_THREADS="1",
                       NUMBA_CACHE_DIR=f"/tmp/cyclecli_kernel_cache/{n}")
            procs.append(subprocess.Popen([sys.executable, "-c", WORKER, os.path.join(tree, EXAMPLE), args.curves],
                                          cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          text=True))
        digests = [json.loads(p.stdout.readline())["digest"] for p in procs]
        times = [[] for _ in trees]
        for r in range(args.rounds):
            order = range(len(trees)) if r % 2 == 0 else reversed(range(len(trees)))
            for i in order:
                procs[i].stdin.write(f"{args.reps}\n")
                procs[i].stdin.flush()
                times[i].append(json.loads(procs[i].stdout.readline())["us"])
    finally:
        for p in procs:
            if p.stdin:
                p.stdin.close()
            p.kill()
            p.wait()
    med = [statistics.median(t) for t in times]
    for tree, m, t, d in zip(trees, med, times, digests, strict=True):
        print(f"{tree}: median {m:.3f} us per 30-muscle call (rounds {min(t):.3f}-{max(t):.3f}), digest {d}")
    for i in range(1, len(trees)):
        ratios = [a / b for a, b in zip(times[0], times[i], strict=True)]
        print(f"ratio {os.path.basename(trees[0])} / {os.path.basename(trees[i])}: {med[0] / med[i]:.2f}x "
              f"(per round {min(ratios):.2f}-{max(ratios):.2f}); outputs "
              f"{'bit-identical' if digests[i] == digests[0] else 'DIFFERENT'}")
    print(f"load average before {load0[0]:.2f}, after {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
