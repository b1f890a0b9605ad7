"""Twin experiment: can the optimiser recover known excitations from the curves they produce?

Targets are made by simulating a known 27-parameter excitation pattern with the model; the target SD is a
fraction of each curve's range (floored). The optimisation starts from a perturbed pattern and must recover the
truth: onsets and offsets within 5 deg, magnitudes within 0.05 (issue 6). The criterion defaults to J6 (no EMG
timing), so the timing is recovered from the mechanics alone, not copied from EMG targets equal to the truth.

    python3 bench/twin_experiment.py --out /tmp/twin [--maxevl 200000] [--workers 2] [--free all|timing|magnitude]
                                     [--rt 0.85] [--nt 5] [--resume]

The default schedule here is slower than `cyclecli optimize`'s (RT 0.85 and NT 5 against 0.75 and 2; Corana and
Goffe recommend 0.85): with the optimiser's default the twin ends in a local minimum.

Writes ``twin.json`` (truth, start, result, errors, pass/fail) and the usual optimize output into --out.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from cyclecli.conventions import EXCITATION_GROUPS, circular_difference_deg
from cyclecli.optimize.criteria import NAMED_CRITERIA, TrackingTargets, emg_arrays_from_groups
from cyclecli.optimize.parallel import ModelBatchSimulator, ParallelBatchEvaluator, default_workers
from cyclecli.optimize.problem import ProblemSettings
from cyclecli.optimize.run import AnnealSettings, optimize

TRUTH = {"PSOAS": (200.0, 330.0, 0.30), "GMAX": (345.0, 125.0, 0.40), "VAS": (305.0, 115.0, 0.50),
         "HAMS": (20.0, 230.0, 0.35), "SOL": (355.0, 140.0, 0.45), "BFsh": (150.0, 280.0, 0.20),
         "GAS": (25.0, 250.0, 0.30), "RF": (245.0, 95.0, 0.30), "TA": (275.0, 75.0, 0.25)}


def truth_vector():
    on = [TRUTH[g][0] for g in EXCITATION_GROUPS]
    off = [TRUTH[g][1] for g in EXCITATION_GROUPS]
    mag = [TRUTH[g][2] for g in EXCITATION_GROUPS]
    return np.array(on + off + mag, dtype=float)


def twin_targets(sim, x_true, *, sd_fraction=0.05):
    res = sim(x_true[None])
    if not bool(np.asarray(res.ok)[0]):
        raise SystemExit("the truth pattern does not simulate")
    y = np.asarray(res.tracked, float)[0]
    rng_q = y.max(axis=1, keepdims=True) - y.min(axis=1, keepdims=True)
    sd = np.maximum(sd_fraction * rng_q, 1e-3) * np.ones_like(y)
    n = y.shape[1]
    emg = {g: (x_true[i], 15.0, x_true[9 + i], 15.0) for i, g in enumerate(EXCITATION_GROUPS)
           if g not in ("PSOAS", "BFsh")}
    on, on_sd, off, off_sd = emg_arrays_from_groups(emg)
    return TrackingTargets(np.arange(n) * 360.0 / n, y, sd, on, on_sd, off, off_sd), float(
        np.asarray(res.mean_cadence_rpm)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--maxevl", type=int, default=200_000)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--criterion", default="J6", choices=sorted(NAMED_CRITERIA))
    ap.add_argument("--free", default="all", choices=["all", "timing", "magnitude"])
    ap.add_argument("--perturb-deg", type=float, default=25.0)
    ap.add_argument("--perturb-magnitude", type=float, default=0.1)
    ap.add_argument("--t0", type=float, default=AnnealSettings().t0)
    # slower than the optimize default (RT 0.75, NT 2), with which the twin ends in a local minimum (J 80)
    ap.add_argument("--rt", type=float, default=0.85)
    ap.add_argument("--nt", type=int, default=5)
    ap.add_argument("--resume", action="store_true", help="continue the run whose checkpoint is in --out "
                    "(same settings; a larger --maxevl extends it)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    args.out.mkdir(parents=True, exist_ok=True)

    x_true = truth_vector()
    rng = np.random.default_rng(args.seed + 1000)
    x0 = x_true.copy()
    x0[:18] = np.mod(x0[:18] + rng.choice([-1, 1], 18) * args.perturb_deg, 360.0)
    x0[18:] = np.clip(x0[18:] + rng.choice([-1, 1], 9) * args.perturb_magnitude, 0.0, 1.0)
    free = np.ones(27, bool)
    if args.free == "timing":
        free[18:] = False
        x0[18:] = x_true[18:]
    elif args.free == "magnitude":
        free[:18] = False
        x0[:18] = x_true[:18]

    sim = ModelBatchSimulator(None, revolutions=4, n_grid=100)
    targets, cadence_true = twin_targets(sim, x_true)
    settings = AnnealSettings(maxevl=args.maxevl, t0=args.t0, rt=args.rt, nt=args.nt)
    problem = ProblemSettings(target_cadence_rpm=cadence_true)  # the twin's own cadence is the constraint
    t = time.perf_counter()

    last = {"t": 0.0}

    def progress(p):
        if p.elapsed_s - last["t"] > 30:
            last["t"] = p.elapsed_s
            logging.info("T=%.4g best=%.6g cur=%.6g acc=%.2f n_eval=%d %.1f eval/s", p.temperature, p.f_best,
                         p.f_current, p.acceptance_ratio, p.n_eval, p.evals_per_s)

    with ParallelBatchEvaluator(sim, workers=args.workers) as ev:
        res = optimize(targets, NAMED_CRITERIA[args.criterion], simulate_batch=ev, x0=x0, anneal_settings=settings,
                       problem_settings=problem, seed=args.seed, free=free, batch_size=args.workers,
                       checkpoint_path=args.out / "checkpoint.json", progress=progress, resume=args.resume)
    wall = time.perf_counter() - t
    d_on = circular_difference_deg(res.x[:9], x_true[:9])
    d_off = circular_difference_deg(res.x[9:18], x_true[9:18])
    d_mag = res.x[18:] - x_true[18:]
    ok = bool(np.all(np.abs(d_on[free[:9]]) <= 5) and np.all(np.abs(d_off[free[9:18]]) <= 5)
              and np.all(np.abs(d_mag[free[18:]]) <= 0.05))
    report = {"criterion": args.criterion, "free": args.free, "J": res.j, "status": res.status,
              "n_eval": res.n_eval, "wall_time_s": wall, "workers": args.workers, "seed": args.seed,
              "cadence_true_rpm": cadence_true, "cadence_rpm": res.cadence_rpm,
              "max_abs_onset_error_deg": float(np.max(np.abs(d_on[free[:9]]), initial=0)),
              "max_abs_offset_error_deg": float(np.max(np.abs(d_off[free[9:18]]), initial=0)),
              "max_abs_magnitude_error": float(np.max(np.abs(d_mag[free[18:]]), initial=0)),
              "recovered": ok,
              "per_group": {g: {"onset_error_deg": float(d_on[i]), "offset_error_deg": float(d_off[i]),
                                "magnitude_error": float(d_mag[i])} for i, g in enumerate(EXCITATION_GROUPS)},
              "truth": x_true.tolist(), "start": x0.tolist(), "result": res.x.tolist()}
    (args.out / "twin.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: v for k, v in report.items() if k not in ("per_group", "truth", "start", "result")},
                     indent=2))
    for g, e in report["per_group"].items():
        print(f"{g:6s} onset {e['onset_error_deg']:+7.2f} deg  offset {e['offset_error_deg']:+7.2f} deg  "
              f"magnitude {e['magnitude_error']:+.3f}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
