"""``cyclecli optimize``: find the muscle excitations that track the targets (Neptune & Hull 1998, J1..J7)."""

from __future__ import annotations

import logging
import math

import click

from cyclecli.cli._common import MIRROR_LOGGER_NAME, console, final_path, say, say_wrote
from cyclecli.optimize.criteria import EmgWeightReading
from cyclecli.optimize.run import Method
from cyclecli.stages.optimize import ResumeMode

logger = logging.getLogger(__name__)


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


class _ProgressView:
    """Progress of the annealer, fed by its callback after every sweep.

    On a terminal: a rich progress line (T, best/current J, acceptance, evals, rates, times). Elsewhere (a log
    file, a scheduler job) one plain line per finished temperature on stderr, without -v: temperature, best J,
    the acceptance ratio of that temperature, evaluations and the time estimate. Both go into --log-file.
    """

    def __init__(self, maxevl: int, *, label: str = "anneal"):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self.live = console.is_terminal
        self.maxevl = maxevl
        self.progress = Progress(TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[info]}"), console=console, transient=False,
                                 disable=not self.live)
        self.task = self.progress.add_task("anneal", total=maxevl, info="")
        self._last = None
        self._reported = None

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        if self._last is not None and self._reported != self._last.n_temperatures:
            self._report(self._last, finished=False)
        return self.progress.__exit__(*exc)

    @staticmethod
    def temperature_line(p, *, finished: bool = True) -> str:
        """One line about temperature stage ``p.n_temperatures`` (as it stood at ``p``)."""
        what = "temperature" if finished else "stopped in temperature"
        # n_temperatures counts the stages completed before this sweep's stage
        return (f"anneal {what} {p.n_temperatures + 1}: T={p.temperature:.4g} "
                f"J_best={p.f_best:.6g} acceptance={p.acceptance_ratio:.2f} evaluations={p.n_eval}/{p.maxevl} "
                f"{p.evals_per_s:.1f} eval/s elapsed {_fmt_s(p.elapsed_s)} ETA <= {_fmt_s(p.remaining_s)}")

    def _report(self, p, *, finished: bool = True) -> None:
        line = self.temperature_line(p, finished=finished)
        self._reported = p.n_temperatures
        if self.live:
            logging.getLogger(MIRROR_LOGGER_NAME).info("%s", line)  # the bar shows it; the log file keeps it
        else:
            say(line)

    def __call__(self, p):
        info = (f"T={p.temperature:.4g}  best={p.f_best:.6g}  current={p.f_current:.6g}  "
                f"acc={p.acceptance_ratio:.2f}  {p.evals_per_s:.1f} eval/s  elapsed {_fmt_s(p.elapsed_s)}  "
                f"remaining <= {_fmt_s(p.remaining_s)}")
        self.progress.update(self.task, completed=p.n_eval, info=info)
        if self._last is not None and p.n_temperatures != self._last.n_temperatures:
            # the previous sweep was the last of a temperature: report that temperature's final figures
            self._report(self._last)
        self._last = p


class _CmaesProgressView(_ProgressView):
    """Progress of CMA-ES, fed after every generation: a rich line on a terminal; elsewhere one plain line every
    :attr:`EVERY` generations (and at the end): generation, descent and population, evaluations, best J, sigma.
    """

    EVERY = 10

    def __init__(self, maxevl: int):
        super().__init__(maxevl, label="cmaes")

    def __exit__(self, *exc):
        if self._last is not None and self._reported != self._last.generation:
            self._report(self._last)
        return self.progress.__exit__(*exc)

    @staticmethod
    def generation_line(p) -> str:
        """One line about generation ``p.generation``."""
        return (f"cmaes generation {p.generation}: descent {p.descent + 1} popsize {p.popsize} "
                f"evaluations={p.n_eval}/{p.maxevl} J_best={p.f_best:.6g} J_generation={p.f_generation:.6g} "
                f"sigma={p.sigma:.3g} "
                f"{p.evals_per_s:.1f} eval/s elapsed {_fmt_s(p.elapsed_s)} ETA <= {_fmt_s(p.remaining_s)}")

    def _report(self, p, *, finished: bool = True) -> None:
        line = self.generation_line(p)
        self._reported = p.generation
        if self.live:
            logging.getLogger(MIRROR_LOGGER_NAME).info("%s", line)
        else:
            say(line)

    def __call__(self, p):
        info = (f"gen {p.generation} pop {p.popsize} best={p.f_best:.6g} sigma={p.sigma:.3g}  "
                f"{p.evals_per_s:.1f} eval/s  elapsed {_fmt_s(p.elapsed_s)}  remaining <= {_fmt_s(p.remaining_s)}")
        self.progress.update(self.task, completed=p.n_eval, info=info)
        self._last = p
        if p.generation % self.EVERY == 0:
            self._report(p)


def progress_view(config, /) -> _ProgressView:
    """The progress display of the method of an optimisation of ``config`` (an ``OptimizeStageConfig``): its
    budget is ``maxevl`` or the ``maxevl`` of the method's table in its configuration file.
    """
    from cyclecli.stages.optimize import load_optimize_config

    file_config = load_optimize_config(config.config)
    method = Method(config.method or file_config.method)
    settings = file_config.cmaes if method is Method.CMAES else file_config.anneal
    view = _CmaesProgressView if method is Method.CMAES else _ProgressView
    return view(config.maxevl if config.maxevl is not None else settings.maxevl)


@click.command("optimize")
@click.option("--targets", "targets", required=True, type=click.Path(path_type=str),
              help="Targets folder of `cyclecli inverse-dynamics` (targets.parquet, emg_targets.parquet).")
@click.option("--criterion", default="J7", show_default=True,
              help="J1..J7 (Neptune & Hull 1998, eqs. 5-12) or a criterion TOML file ([criterion] name, terms).")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Output folder (excitations.toml, tracking.parquet, rms_errors.csv, result.json, "
                   "simulation.parquet, checkpoint.json).")
@click.option("--maxevl", type=click.IntRange(min=1), default=None,
              help="Evaluation budget MAXEVL [default: [anneal] maxevl of the configuration, 20000].")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the annealer's random numbers.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Parallel workers of the batch simulations (numba threads, or processes with backend = "
                   "\"processes\" in the config) [default: all cores]. Results do not depend on it.")
@click.option("--resume", "resume", type=click.Choice([m.value for m in ResumeMode]), is_flag=False,
              flag_value=ResumeMode.ALWAYS.value, default=ResumeMode.NEVER.value, show_default=True,
              help="What to do with an earlier run in --out. never (option absent): refuse a folder holding a "
                   "checkpoint or results; --resume (= always): continue its checkpoint.json, an error if there "
                   "is none; --resume auto: continue a checkpoint if there is one, else start (for job arrays "
                   "and schedulers). A checkpoint of other settings is always refused.")
@click.option("--force", is_flag=True, default=False,
              help="Start over in --out: DELETES its checkpoint.json and the result files of an earlier run, "
                   "finished or not (a warning names them). Cannot be combined with --resume.")
@click.option("--emg-weight-reading", type=click.Choice([r.value for r in EmgWeightReading]), default=None,
              help="What n is in the J7 EMG weight W = n/(2 nmus) of NH98: time_steps (n = grid points of one "
                   "quantity, W = 6.25) or all_points (n = quantities x grid points, W = 43.75 for J7) "
                   "[default: [problem] emg_weight_reading of the configuration, time_steps].")
@click.option("--method", type=click.Choice([m.value for m in Method]), default=None,
              help="anneal: Goffe et al. (1994) simulated annealing, the paper's method; cmaes: CMA-ES (pycma) "
                   "with IPOP restarts, one batch of candidates per generation (docs/optimize.md) [default: "
                   "method of the configuration, anneal].")
@click.option("--config", "config", type=click.Path(dir_okay=False, path_type=str), default=None,
              help="Configuration TOML: schedule [anneal], bounds and penalties [problem], revolutions, model, "
                   "initial excitations (see docs/optimize.md).")
def command(targets, criterion, out, maxevl, seed, workers, resume, force, emg_weight_reading, method, config):
    """Anneal the 27 excitation parameters (onset, offset, magnitude of 9 groups) to track the targets.

    Goffe et al. (1994) simulated annealing (or CMA-ES with --method cmaes); a checkpoint is written (durably)
    after every temperature (CMA-ES: about every 100 evaluations),
    Ctrl-C (SIGINT) or SIGTERM stops within seconds at any point (exit code 130 / 143) and --resume continues to
    exactly the result of an uninterrupted run with the same seed, counters included, even after a kill -9.
    """
    from cyclecli.optimize.run import OptimizationInterrupted
    from cyclecli.stages.optimize import OptimizeStageConfig, run_optimize

    stage_config = OptimizeStageConfig(
        criterion=criterion, config=config, seed=seed, workers=workers, maxevl=maxevl, resume=ResumeMode(resume),
        force=force, emg_weight_reading=None if emg_weight_reading is None else EmgWeightReading(emg_weight_reading),
        method=None if method is None else Method(method))
    try:
        with progress_view(stage_config) as view:
            done = run_optimize(targets, out_dir=out, config=stage_config, progress=view)
    except OptimizationInterrupted as exc:
        if exc.checkpoint_path is None:
            say("interrupted before the starting point was evaluated: no checkpoint of this run was written, "
                "nothing to resume")
        else:
            say(f"interrupted; checkpoint {final_path(exc.checkpoint_path)} holds {exc.done} ({exc.n_eval} "
                "evaluations); continue with --resume")
        click.get_current_context().exit(exc.exit_code)  # 130 (SIGINT) or 143 (SIGTERM)
    show(done)


def show(done, /, *, rename=None) -> None:
    """Show what :func:`cyclecli.stages.optimize.run_optimize` found and wrote (``rename`` maps a written path to
    its final name; ``cyclecli run`` uses it).
    """
    result = done.result
    say(f"{result.status}: J = {result.j:.6g} ({result.message}); {result.n_eval} evaluations, "
        f"{result.wall_time_s:.1f} s, cadence {result.cadence_rpm:.2f} rpm")
    say_wrote(*map(rename or (lambda p: p), done.paths))
