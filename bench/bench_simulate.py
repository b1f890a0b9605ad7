"""Benchmark of the forward simulation (issue 5): one 4-revolution run, batch throughput, Radau reference.

Usage::

    python3 bench/bench_simulate.py [--repeats 15] [--batch 16]

Prints the median wall time of one 4-revolution simulation with all 30 muscles on one thread (integration only
and the whole `simulate` call), the batch throughput of `simulate_batch` on all numba threads, and the time of
the scipy `solve_ivp(method="Radau")` reference path on the same compiled right-hand side.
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
from cyclecli.model.batch import simulate_batch
from cyclecli.model.layout import NREC_CORE
from cyclecli.model.model import load_model
from cyclecli.model.rhs import exc_array

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "cyclecli", "model", "data", "example_excitations.toml")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--batch", type=int, default=16)
    args = ap.parse_args()
    model = load_model()
    pattern = read_excitations(EXAMPLE)
    cm = S.compile_model(model)
    y0 = S.initial_state(model, pattern, compiled=cm)
    exc = exc_array(pattern)
    edges = I.excitation_edges(pattern, cm)
    theta_end = y0[0] + 8 * math.pi
    hist = np.empty((20000, NREC_CORE))
    h = model.tables.integrator.step_s
    I.integrate(y0, exc, edges, h, theta_end, 10.0, hist, False, -np.inf, cm.bundle())  # compile
    numba.set_num_threads(1)
    t_int, t_cpu, t_sim = [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        n, status = I.integrate(y0, exc, edges, h, theta_end, 10.0, hist, False, -np.inf, cm.bundle())
        t_cpu.append(time.process_time() - c0)
        t_int.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        S.simulate(model, pattern, compiled=cm)
        t_sim.append(time.perf_counter() - t0)
    print(f"one 4-rev simulation, RK4 {h * 1e3:.1f} ms, {n} steps, 30 muscles, 1 thread:")
    print(f"  integration only     median {1e3 * statistics.median(t_int):7.1f} ms  (min {1e3 * min(t_int):.1f}); "
          f"CPU time median {1e3 * statistics.median(t_cpu):.1f} ms, {1e6 * statistics.median(t_cpu) / (4 * n):.2f} us "
          f"per right-hand side")
    print(f"  whole simulate()     median {1e3 * statistics.median(t_sim):7.1f} ms  (min {1e3 * min(t_sim):.1f})")
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    X = np.tile(pattern.to_vector(), (args.batch, 1))
    X[:, 18:] *= np.linspace(0.9, 1.0, args.batch)[:, None]
    simulate_batch(model, X[:2], compiled=cm)
    t0 = time.perf_counter()
    res = simulate_batch(model, X, compiled=cm)
    dt = time.perf_counter() - t0
    print(f"simulate_batch, {args.batch} candidates, {numba.get_num_threads()} threads: {dt:.2f} s, "
          f"{args.batch / dt:.1f} simulations/s, {int(res.ok.sum())} ok")
    t0 = time.perf_counter()
    ref = S.simulate(model, pattern, integrator="radau", compiled=cm)
    dt_ref = time.perf_counter() - t0
    print(f"solve_ivp Radau (rtol {model.tables.integrator.radau_rtol:g}), same compiled RHS: {dt_ref:.2f} s "
          f"({ref.status}); speed-up of the fast path: {dt_ref / statistics.median(t_sim):.0f}x")
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


# Profiling the compiled code: `perf record -g python3 bench/bench_simulate.py --repeats 200` attributes samples
# to libm and to NRT_incref/NRT_decref (numba's atomic reference counts); the JIT frames have no perf symbols,
# but `gdb -p PID -batch -ex "bt 3"` a few dozen times on a long run names the numba functions.


if __name__ == "__main__":
    main()
