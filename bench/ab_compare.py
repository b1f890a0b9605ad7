"""Interleaved A/B speed comparison of the forward simulation between two commits (issue 13).

Usage::

    python3 bench/ab_compare.py COMMIT_A COMMIT_B [--rounds 12] [--runs 5] [--pattern FILE]

Checks both commits out into temporary worktrees (``git worktree add --detach``), starts one worker process per
commit (its worktree first on ``PYTHONPATH``, one numba thread, its own persistent numba cache under
``/tmp/cyclecli_ab_cache/<commit>``), warms each (compile, or load from the cache, and one run), then alternates
rounds (A B, then B A, ...) of ``--runs`` integrations each of the same benchmark: the 4-revolution RK4
integration of the shipped example pattern, ``simulate._run(..., full=False)`` (what ``bench_simulate.py`` calls
"integration only": loop, right-hand sides, recording every step; no post-processing). Prints per commit the
median CPU time (``time.process_time``) and wall time per run, the ratio ``A / B`` of the medians and its range
over the rounds, the largest difference of the seven tracked quantities of ``simulate()`` between the two
commits (% of RMS), the load average before and after, and the command line. Machines here differ by about 4x
and their speed drifts: judge only the ratio, never an absolute time from another run.

The worktrees and the workers are removed at the end, whatever happens.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile

import numpy as np

WORKER = r"""
import json, math, os, sys, time
import numba
import numpy as np
from cyclecli.io.excitations import read_excitations
from cyclecli.model import simulate as S
from cyclecli.model.model import load_model

numba.set_num_threads(1)
model = load_model()
pattern = read_excitations(sys.argv[1])
cm = S.compile_model(model)
y0 = S.initial_state(model, pattern, compiled=cm)


def one():
    c0, t0 = time.process_time(), time.perf_counter()
    hist, status = S._run(cm, y0, pattern, revolutions=4, integrator="rk4", step_s=None, full=False)
    return time.process_time() - c0, time.perf_counter() - t0, int(hist.shape[0]), int(status)


one()
print(json.dumps({"ready": True}), flush=True)
for line in sys.stdin:
    cmd = line.split()
    if cmd[0] == "run":
        res = [one() for _ in range(int(cmd[1]))]
        print(json.dumps({"cpu": [r[0] for r in res], "wall": [r[1] for r in res], "rows": res[0][2],
                          "status": res[0][3]}), flush=True)
    elif cmd[0] == "tracked":
        r = S.simulate(model, pattern, compiled=cm)
        print(json.dumps({k: np.asarray(r.last_revolution[k]).tolist() for k in S.TRACKED_KEYS}), flush=True)
    elif cmd[0] == "quit":
        break
"""

EXAMPLE = os.path.join("cyclecli", "model", "data", "example_excitations.toml")


def _git(*args, cwd):
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def _ask(proc, command):
    proc.stdin.write(command + "\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"worker exited (status {proc.poll()})")
    return json.loads(line)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("commit_a")
    ap.add_argument("commit_b")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--runs", type=int, default=5, help="integrations per commit and round")
    ap.add_argument("--pattern", default=None, help=f"excitation file (default: each commit's {EXAMPLE})")
    args = ap.parse_args(argv)
    repo = _git("rev-parse", "--show-toplevel", cwd=os.path.dirname(os.path.abspath(__file__)))
    shas = [_git("rev-parse", "--verify", c + "^{commit}", cwd=repo) for c in (args.commit_a, args.commit_b)]
    tmp = tempfile.mkdtemp(prefix="cyclecli_ab_")
    trees, procs = [], []
    try:
        for label, sha in zip("AB", shas, strict=True):
            tree = os.path.join(tmp, label)
            _git("worktree", "add", "--detach", tree, sha, cwd=repo)
            trees.append(tree)
        load0 = os.getloadavg()
        for tree, sha in zip(trees, shas, strict=True):
            cache = os.path.join(tempfile.gettempdir(), "cyclecli_ab_cache", sha[:12])
            os.makedirs(cache, exist_ok=True)
            env = dict(os.environ, PYTHONPATH=tree, NUMBA_NUM_THREADS="1", NUMBA_CACHE_DIR=cache,
                       OMP_NUM_THREADS="1")
            pattern = args.pattern or os.path.join(tree, EXAMPLE)
            procs.append(subprocess.Popen([sys.executable, "-c", WORKER, pattern], cwd=tree, env=env, text=True,
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE))
        for p in procs:  # warm: compiled (or loaded from the cache) and run once
            if not _ask_ready(p):
                raise RuntimeError("worker failed to start")
        cpu = {0: [], 1: []}
        wall = {0: [], 1: []}
        round_ratio = []
        rows = {}
        for r in range(args.rounds):
            order = (0, 1) if r % 2 == 0 else (1, 0)
            med = {}
            for k in order:
                out = _ask(procs[k], f"run {args.runs}")
                cpu[k] += out["cpu"]
                wall[k] += out["wall"]
                rows[k] = (out["rows"], out["status"])
                med[k] = statistics.median(out["cpu"])
            round_ratio.append(med[0] / med[1])
        tracked = [_ask(p, "tracked") for p in procs]
        load1 = os.getloadavg()
        ma, mb = statistics.median(cpu[0]), statistics.median(cpu[1])
        print(f"command: python3 bench/ab_compare.py {' '.join(shlex.quote(a) for a in (argv or sys.argv[1:]))}")
        print(f"benchmark: 4-revolution RK4 integration of {args.pattern or EXAMPLE}, 1 thread, "
              f"{args.rounds} interleaved rounds x {args.runs} runs per commit")
        for k, (label, sha) in enumerate(zip("AB", shas, strict=True)):
            print(f"  {label} {sha[:10]}: CPU median {1e3 * statistics.median(cpu[k]):.2f} ms "
                  f"(min {1e3 * min(cpu[k]):.2f}), wall median {1e3 * statistics.median(wall[k]):.2f} ms; "
                  f"{rows[k][0]} history rows, status {rows[k][1]}")
        print(f"ratio A/B of the CPU medians: {ma / mb:.2f}x (per-round ratios {min(round_ratio):.2f}-"
              f"{max(round_ratio):.2f}); wall: {statistics.median(wall[0]) / statistics.median(wall[1]):.2f}x")
        diffs = []
        for key in tracked[0]:
            a, b = np.asarray(tracked[0][key]), np.asarray(tracked[1][key])
            rms = float(np.sqrt(np.mean(a ** 2)))
            diffs.append((key, float(np.abs(a - b).max()), 100 * float(np.sqrt(np.mean((a - b) ** 2))) / rms))
        print("simulate() tracked quantities, B vs A: " + ", ".join(f"{k} max |d| {d:.2e} ({p:.4f} % of RMS)"
                                                                  for k, d, p in diffs))
        print(f"load average: {load0[0]:.1f} before, {load1[0]:.1f} after, on {os.cpu_count()} cores")
    finally:
        for p in procs:
            try:
                if p.poll() is None:
                    p.stdin.write("quit\n")
                    p.stdin.flush()
                    p.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                pass
            finally:
                if p.poll() is None:
                    p.kill()
                p.wait()
        for tree in trees:
            subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=repo, capture_output=True)
        subprocess.run(["git", "worktree", "prune"], cwd=repo, capture_output=True)


def _ask_ready(proc):
    line = proc.stdout.readline()
    return bool(line) and json.loads(line).get("ready", False)


if __name__ == "__main__":
    main()
