"""Convergence curves of the optimisers (issue 24, item 1): best J and the Table 2 percent-of-range total against
evaluations and wall time, for the annealer at the default schedule, the annealer at Corana's schedule
(NT = max(100, 5 n), RT = 0.85) and CMA-ES, on the sample data (J6, J7, J4 by default) and on the twin experiment.

    python3 bench/convergence.py --out /tmp/conv [--targets DIR] [--criteria J6,J7,J4] [--seeds 1,2,3]
                                 [--methods anneal,corana,cmaes] [--maxevl 20000] [--workers 1] [--no-twin]

``--targets`` is an inverse-dynamics folder (default: made from the shipped sample data into ``--out/targets``
with ``cyclecli process`` and ``inverse-dynamics``). The twin's targets are the curves of the known pattern of
bench/twin_experiment.py with the sample subjects' SDs (``--twin-sd subjects``; ``fraction`` = 5 % of each curve's
range, as twin_experiment.py), its start that script's perturbed pattern, its criterion J6, its cadence band
around the truth's cadence.

Every batch the optimiser simulates passes through a recorder that scores it with the same penalised objective;
at log-spaced milestones (and at the end) it writes the best value so far, the percent-of-range total (Table 2,
``rms_table``) of that best point and the wall time. The x axis is simulations: with one worker they are the
evaluations; with more the annealer's discarded speculative candidates count too (the machine's cost).

Writes ``convergence.csv`` (case, method, seed, n_sim, wall_s, J_best, pct_range_total), ``summary.csv`` (final
values, status, and where each curve flattens: the first milestone within 1 % of its final J) and
``convergence.png``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cyclecli.optimize.cmaes import CmaesSettings
from cyclecli.optimize.criteria import NAMED_CRITERIA, TrackingTargets, rms_table
from cyclecli.optimize.parallel import ModelBatchSimulator, ParallelBatchEvaluator
from cyclecli.optimize.problem import ExcitationProblem, ProblemSettings
from cyclecli.optimize.run import AnnealSettings, Method, optimize

ROOT = Path(__file__).resolve().parents[1]
METHODS = {
    "anneal": (Method.ANNEAL, AnnealSettings()),
    # Corana et al. (1987) / Goffe et al. (1994): NT = max(100, 5 n) = 135 for n = 27, RT = 0.85
    "corana": (Method.ANNEAL, AnnealSettings(nt=135, rt=0.85)),
    "cmaes": (Method.CMAES, CmaesSettings()),
}
FIELDS = ("case", "method", "seed", "n_sim", "wall_s", "J_best", "pct_range_total")


class Recorder:
    """Pass batches to ``evaluator`` and keep the best penalised value seen, at log-spaced milestones."""

    def __init__(self, evaluator, scorer: ExcitationProblem, targets: TrackingTargets, *, ratio: float = 1.15):
        self.evaluator, self.scorer, self.targets = evaluator, scorer, targets
        self.n_sim, self.best, self.best_pct = 0, np.inf, np.nan
        self.next_milestone, self.ratio = 1, ratio
        self.rows: list[tuple[int, float, float, float]] = []
        self.t0 = time.perf_counter()

    def __call__(self, X, /):
        res = self.evaluator(X)
        f = self.scorer.penalised(X, res)
        k = int(np.argmin(f))
        if f[k] < self.best:
            self.best = float(f[k])
            self.best_pct = rms_table(np.asarray(res.tracked)[k], X[k], self.targets)["pct_of_range"]["total"]
        self.n_sim += X.shape[0]
        if self.n_sim >= self.next_milestone:
            self.mark()
            while self.next_milestone <= self.n_sim:
                self.next_milestone = max(self.next_milestone + 1, int(self.next_milestone * self.ratio))
        return res

    def mark(self):
        row = (self.n_sim, time.perf_counter() - self.t0, self.best, float(self.best_pct))
        if not self.rows or self.rows[-1][0] != row[0]:
            self.rows.append(row)


def sample_case(targets_dir: Path, criterion: str):
    """Targets, start and simulator of the sample data, fitted to the targets' bike as `cyclecli optimize` does."""
    from cyclecli.io.targets import read_targets
    from cyclecli.model.bikefit import resolve_bike_fit
    from cyclecli.model.model import load_model
    from cyclecli.stages.optimize import default_initial_vector, tracking_targets_from

    raw = read_targets(targets_dir)
    targets = tracking_targets_from(raw)
    fit = resolve_bike_fit(load_model(None), targets_fit=raw.bike_fit).to_dict()
    sim = ModelBatchSimulator(None, revolutions=4, n_grid=targets.crank_angle_deg.size,
                              bike_fit={k: fit[k] for k in ("hip_x_m", "hip_y_m", "crank_length_m")})
    return targets, default_initial_vector(targets), sim, ProblemSettings(), NAMED_CRITERIA[criterion]


def twin_case(sample_targets: TrackingTargets | None, *, seed: int):
    """The twin of bench/twin_experiment.py (its truth, targets and perturbed start), J6."""
    sys.path.insert(0, str(Path(__file__).parent))
    from twin_experiment import truth_vector, twin_targets

    x_true = truth_vector()
    sim = ModelBatchSimulator(None, revolutions=4, n_grid=100)
    targets, cadence = twin_targets(sim, x_true)
    if sample_targets is not None:  # the subjects' SDs instead of 5 % of each curve's range
        targets = dataclasses.replace(targets, sd=np.asarray(sample_targets.sd, float))
    rng = np.random.default_rng(seed + 1000)
    x0 = x_true.copy()
    x0[:18] = np.mod(x0[:18] + rng.choice([-1, 1], 18) * 25.0, 360.0)
    x0[18:] = np.clip(x0[18:] + rng.choice([-1, 1], 9) * 0.1, 0.0, 1.0)
    return targets, x0, sim, ProblemSettings(target_cadence_rpm=cadence), NAMED_CRITERIA["J6"]


def make_targets(out: Path) -> Path:
    """Sample data -> process -> inverse-dynamics into ``out/targets`` (skipped when already there)."""
    tdir = out / "targets"
    if (tdir / "targets.parquet").exists():
        return tdir
    cli = [sys.executable, "-m", "cyclecli"]
    subprocess.run([*cli, "process", str(ROOT / "sample_data"), "--out", str(out / "processed")], check=True)
    subprocess.run([*cli, "inverse-dynamics", str(out / "processed"), "--out", str(tdir), "--emg-timing",
                    str(ROOT / "sample_data" / "emg_timing.csv")], check=True)
    return tdir


def run_one(case, method_name, seed, *, maxevl, workers):
    targets, x0, sim, problem_settings, criterion = case
    method, settings = METHODS[method_name]
    settings = dataclasses.replace(settings, maxevl=maxevl)
    kw = ({"cmaes_settings": settings} if method is Method.CMAES else {"anneal_settings": settings,
                                                                       "batch_size": workers})
    scorer = ExcitationProblem(None, criterion, targets, settings=problem_settings, x_fixed=x0)
    with ParallelBatchEvaluator(sim, workers=workers) as ev:
        rec = Recorder(ev, scorer, targets)
        res = optimize(targets, criterion, simulate_batch=rec, x0=x0, problem_settings=problem_settings, seed=seed,
                       method=method, **kw)
    rec.n_sim -= 1  # optimize() re-simulated its best point once at the end: not an evaluation
    rec.mark()
    return rec.rows, res


def flattens_at(rows, *, tol: float = 0.01) -> int:
    """First milestone whose best J is within ``tol`` of the final best J."""
    final = rows[-1][2]
    return next(n for n, _, j, _ in rows if j <= final + tol * abs(final))


def plot(rows, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({r["case"] for r in rows})
    colours = {"anneal": "tab:blue", "corana": "tab:green", "cmaes": "tab:red"}
    fig, axes = plt.subplots(len(cases), 3, figsize=(15, 3.6 * len(cases)), squeeze=False)
    for i, case in enumerate(cases):
        for (method, seed) in sorted({(r["method"], r["seed"]) for r in rows if r["case"] == case}):
            rr = [r for r in rows if r["case"] == case and r["method"] == method and r["seed"] == seed]
            n = [r["n_sim"] for r in rr]
            kw = dict(color=colours.get(method, "k"), alpha=0.8, lw=1.2,
                      label=method if seed == min(r["seed"] for r in rows if r["method"] == method) else None)
            axes[i, 0].loglog(n, [r["J_best"] for r in rr], **kw)
            axes[i, 1].semilogx(n, [r["pct_range_total"] for r in rr], **kw)
            axes[i, 2].loglog([max(r["wall_s"], 1e-3) for r in rr], [r["J_best"] for r in rr], **kw)
        axes[i, 0].set_ylabel(f"{case}\nbest penalised J")
        axes[i, 1].set_ylabel("Table 2 total, % of range")
        axes[i, 2].set_ylabel("best penalised J")
        for ax, xl in zip(axes[i], ("simulations", "simulations", "wall time (s)"), strict=True):
            ax.set_xlabel(xl)
            ax.grid(True, which="both", alpha=0.3)
        axes[i, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--targets", type=Path, default=None, help="inverse-dynamics folder of the sample data")
    ap.add_argument("--criteria", default="J6,J7,J4")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--methods", default="anneal,corana,cmaes")
    ap.add_argument("--maxevl", type=int, default=20_000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--twin-sd", choices=["subjects", "fraction"], default="subjects")
    ap.add_argument("--no-twin", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    tdir = args.targets or make_targets(args.out)
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise SystemExit(f"--methods: unknown {bad}, expected some of {sorted(METHODS)}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    cases = [(c, lambda seed, c=c: sample_case(tdir, c)) for c in args.criteria.split(",") if c]
    if not args.no_twin:
        sample_sd = sample_case(tdir, "J6")[0] if args.twin_sd == "subjects" else None
        cases.append(("twin_J6", lambda seed: twin_case(sample_sd, seed=seed)))
    rows, summary = [], []
    for name, make in cases:
        for method in methods:
            for seed in seeds:
                t = time.perf_counter()
                curve, res = run_one(make(seed), method, seed, maxevl=args.maxevl, workers=args.workers)
                rows += [dict(zip(FIELDS, (name, method, seed, *r), strict=True)) for r in curve]
                summary.append({"case": name, "method": method, "seed": seed, "status": res.status,
                                "n_eval": res.n_eval, "n_sim": curve[-1][0], "wall_s": time.perf_counter() - t,
                                "J_best": curve[-1][2], "J_raw": res.j, "pct_range_total": curve[-1][3],
                                "flattens_at_1pct": flattens_at(curve), "n_not_steady": res.n_not_steady,
                                "n_out_of_band": res.n_out_of_band})
                print(", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in summary[-1].items()), flush=True)
    for fname, data in (("convergence.csv", rows), ("summary.csv", summary)):
        with open(args.out / fname, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(data[0]))
            w.writeheader()
            w.writerows(data)
    plot(rows, args.out / "convergence.png")
    print(f"wrote {args.out / 'convergence.csv'}, {args.out / 'summary.csv'}, {args.out / 'convergence.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
