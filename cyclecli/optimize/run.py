"""The core entry point of ``cyclecli optimize``: anneal (or CMA-ES) the excitation parameters against a criterion.

:func:`optimize` builds the :class:`~cyclecli.optimize.problem.ExcitationProblem`, runs
:func:`~cyclecli.optimize.anneal.anneal` with a generator seeded from ``seed`` (``method="anneal"``, the paper's)
or :func:`~cyclecli.optimize.cmaes.cmaes` (``method="cmaes"``) on the same problem, writes a checkpoint after
every temperature (CMA-ES: about every 100 evaluations and at every restart; and on Ctrl-C) and resumes from one.
It knows no file formats beyond the JSON checkpoint and no model internals: the batch simulation is passed in.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import signal
import time
from pathlib import Path

import numpy as np

from cyclecli import signals
from cyclecli.optimize.anneal import AnnealResult, AnnealStatus, anneal
from cyclecli.optimize.checkpoint import (
    CheckpointMismatch,
    array_digest,
    check_fingerprint,
    load_checkpoint,
    make_checkpoint,
    save_checkpoint,
)
from cyclecli.optimize.cmaes import CmaesResult, CmaesSettings, cmaes
from cyclecli.optimize.criteria import Criterion, TrackingTargets
from cyclecli.optimize.problem import (
    N_GROUPS,
    N_PARAMS,
    P_MAGNITUDE,
    ExcitationProblem,
    ProblemSettings,
    parameter_names,
    to_model_vector,
)

logger = logging.getLogger(__name__)


class Method(enum.StrEnum):
    """Optimisation method (``--method``): the paper's annealer, or CMA-ES with IPOP restarts."""

    ANNEAL = "anneal"  # Goffe et al. (1994) simulated annealing, NH98's method (cyclecli.optimize.anneal)
    CMAES = "cmaes"  # pycma CMA-ES, one batch per generation (cyclecli.optimize.cmaes)


@dataclasses.dataclass(frozen=True)
class AnnealSettings:
    """Schedule of the annealer for the excitation problem (names as in Goffe et al. 1994).

    Attributes
    ----------
    t0 : float
        Initial temperature, in units of the criterion. Default 100: J6/J7 are O(1e3-1e4) at the start and
        O(1e2-1e3) near a solution, so moves costing up to ~10 % of J are often accepted at first (Goffe et al.
        recommend a T0 with a high initial acceptance; the step control then holds acceptance at 0.4-0.6).
    rt : float
        Temperature reduction factor. Corana and Goffe recommend 0.85; the default 0.75 brings T from 100 to
        about 0.5 within the default budget (18 temperatures of 1080 evaluations).
    ns : int
        Sweeps between step adjustments (recommended 20).
    nt : int
        Step adjustments per temperature. Corana recommend max(100, 5 n); the default 2 keeps one temperature at
        2 NS n = 1080 evaluations for n = 27 so that a run fits about 20 minutes on two cores.
    c : float
        Step variation factor (recommended 2).
    eps : float
        Termination tolerance on the criterion (criterion units; 0.1 is ~1e-4 of a J6/J7 value).
    neps : int
        Temperature-final values compared for termination (recommended 4).
    maxevl : int
        Evaluation budget.
    step0_angle_deg : float
        Initial step length of onsets and offsets.
    step0_magnitude : float
        Initial step length of magnitudes.
    """

    t0: float = 100.0
    rt: float = 0.75
    ns: int = 20
    nt: int = 2
    c: float = 2.0
    eps: float = 0.1
    neps: int = 4
    maxevl: int = 20_000
    step0_angle_deg: float = 30.0
    step0_magnitude: float = 0.2


@dataclasses.dataclass(frozen=True)
class OptimizationResult:
    """Outcome of :func:`optimize`.

    Attributes
    ----------
    x : ndarray, shape (27,)
        Best full parameter vector, angles wrapped to [0, 360) deg.
    f : float
        Penalised objective at ``x``.
    j : float
        Criterion value at ``x`` without penalties (NaN if that simulation failed).
    cadence_rpm : float
        Mean cadence of the last revolution at ``x``.
    status : str
        ``converged`` / ``maxevl`` / ``stopped`` (the :class:`AnnealStatus` values).
    message : str
    n_eval, n_wasted, n_temperatures : int
        Sequential evaluations, discarded speculative evaluations, completed temperatures.
    n_failed, n_out_of_band, n_not_steady : int
        Penalised candidates (failed, cadence outside its band, not at steady state), over all sessions of a
        resumed run (the checkpoint carries the counters).
    seed : int
    wall_time_s : float
        Over all sessions of a resumed run.
    resumed : bool
    tracked : ndarray, shape (7, n_grid)
        Tracked curves of the last revolution at ``x`` (what the criterion compared with the targets).
    anneal : AnnealResult or CmaesResult
        The optimiser's own result record.
    method : str
        ``anneal`` or ``cmaes``.
    n_generations : int
        Finished CMA-ES generations (0 for the annealer).
    """

    x: np.ndarray
    f: float
    j: float
    cadence_rpm: float
    status: str
    message: str
    n_eval: int
    n_wasted: int
    n_temperatures: int
    n_failed: int
    n_out_of_band: int
    n_not_steady: int
    seed: int
    wall_time_s: float
    resumed: bool
    tracked: np.ndarray | None = dataclasses.field(default=None, repr=False)
    anneal: AnnealResult | CmaesResult | None = dataclasses.field(default=None, repr=False)
    method: str = "anneal"
    n_generations: int = 0


class OptimizationInterrupted(Exception):
    """The run was interrupted (Ctrl-C, SIGINT or SIGTERM); the checkpoint at ``checkpoint_path`` resumes it.

    Attributes
    ----------
    checkpoint_path : Path or None
        The checkpoint of this run on disk (None: interrupted before the starting point was evaluated, nothing
        of this run was written).
    n_eval, n_temperatures : int
        Evaluations and completed temperatures held by that checkpoint.
    n_generations : int or None
        Completed CMA-ES generations held by it (None for the annealer).
    signum : int
        The signal (``signal.SIGINT`` for a plain KeyboardInterrupt).
    """

    def __init__(self, checkpoint_path, n_eval, *, n_temperatures: int = 0, signum: int = signal.SIGINT,
                 n_generations: int | None = None):
        where = (f"checkpoint {checkpoint_path}" if checkpoint_path is not None
                 else "before the first evaluation finished, no checkpoint written")
        super().__init__(f"interrupted after {n_eval} evaluations; {where}")
        self.checkpoint_path = checkpoint_path
        self.n_eval = int(n_eval)
        self.n_temperatures = int(n_temperatures)
        self.n_generations = n_generations
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum

    @property
    def done(self) -> str:
        """What the checkpoint holds, e.g. ``3 finished temperatures`` or ``40 finished generations``."""
        if self.n_generations is None:
            return _done_words({"n_temperatures": self.n_temperatures})
        return _done_words({"n_generations": self.n_generations})


def _done_words(st: dict, /) -> str:
    """``N finished temperatures`` of an annealer's state, ``N finished generations`` of a CMA-ES state."""
    if "n_generations" in st:
        return f"{st['n_generations']} finished generations"
    return f"{st['n_temperatures']} finished temperatures"


def fingerprint(criterion: Criterion, targets: TrackingTargets, x0, /, *, anneal_settings: AnnealSettings,
                problem_settings: ProblemSettings, free, seed: int, model_sha256: str | None = None,
                cmaes_settings: CmaesSettings | None = None) -> dict:
    """What a checkpoint must match to be resumed (everything but the evaluation budget and the worker count).

    ``model_sha256`` (:func:`cyclecli.io.optimize_results.model_digest`: the model and muscle files) makes a
    resume with an edited model file fail with a clear message instead of silently mixing two models. With
    ``cmaes_settings`` (method ``cmaes``) the CMA-ES settings and the pycma version take the place of the
    annealer's schedule (the annealer's fingerprint is unchanged, so its earlier checkpoints still resume).
    """
    if cmaes_settings is None:
        method = {"anneal": dataclasses.asdict(anneal_settings)}
        method["anneal"].pop("maxevl")
    else:
        import cma

        method = {"method": Method.CMAES.value, "cmaes": dataclasses.asdict(cmaes_settings),
                  "pycma_version": cma.__version__}
        method["cmaes"].pop("maxevl")
    # the EMG weight reading is also inside "problem"; on its own it is named first in a mismatch message
    return {"criterion": criterion.to_dict(), **method, "problem": dataclasses.asdict(problem_settings),
            "emg_weight_reading": str(problem_settings.emg_weight_reading),
            "model_sha256": model_sha256,
            "free": [bool(v) for v in np.asarray(free)], "x0": [float(v) for v in np.asarray(x0)],
            "seed": int(seed),
            "targets_sha256": array_digest(targets.crank_angle_deg, targets.mean, targets.sd, targets.emg_onset_deg,
                                           targets.emg_onset_sd_deg, targets.emg_offset_deg,
                                           targets.emg_offset_sd_deg)}


def step0_vector(settings: AnnealSettings, /) -> np.ndarray:
    """Initial step lengths of the full 27-vector."""
    return np.concatenate([np.full(2 * N_GROUPS, settings.step0_angle_deg), np.full(N_GROUPS,
                                                                                     settings.step0_magnitude)])


def optimize(targets: TrackingTargets, criterion: Criterion, /, *, simulate_batch, x0,
             anneal_settings: AnnealSettings | None = None, problem_settings: ProblemSettings | None = None,
             seed: int = 0, free=None, batch_size: int = 1, checkpoint_path=None, resume: bool = False,
             progress=None, stop_after_temperatures: int | None = None,
             model_sha256: str | None = None, method: Method | str = Method.ANNEAL,
             cmaes_settings: CmaesSettings | None = None) -> OptimizationResult:
    """Find the excitation parameters that minimise ``criterion`` against ``targets``.

    Parameters
    ----------
    targets : TrackingTargets
        Tracking targets on the simulation's crank-angle grid.
    criterion : Criterion
        J1..J7 (:data:`~cyclecli.optimize.criteria.NAMED_CRITERIA`) or a user criterion.
    simulate_batch : callable
        ``simulate_batch(X) -> result`` for X (m, 27) with ``tracked``, ``mean_cadence_rpm``, ``ok`` (e.g. a
        :class:`~cyclecli.optimize.parallel.ParallelBatchEvaluator`).
    x0 : array_like, shape (27,)
        Starting point (and the values of fixed parameters).
    anneal_settings : AnnealSettings, optional
        Default ``AnnealSettings()``.
    problem_settings : ProblemSettings, optional
        Bounds and penalties; default ``ProblemSettings()``.
    seed : int
        Seed of ``numpy.random.default_rng``; the whole run is a function of it.
    free : array_like of bool, shape (27,), optional
        Parameters to optimise; default all.
    batch_size : int
        Trial points evaluated together (speculatively); does not change the result.
    checkpoint_path : path-like, optional
        JSON checkpoint written after the first evaluation and every temperature, and at the end.
    resume : bool
        Continue from ``checkpoint_path`` (which must match this problem, see :func:`fingerprint`).
    progress : callable, optional
        ``progress(AnnealProgress)`` after every sweep (``progress(CmaesProgress)`` after every generation).
    stop_after_temperatures : int, optional
        Stop (status ``stopped``, resumable) once this many temperatures (CMA-ES: generations, at a checkpoint)
        are complete.
    model_sha256 : str, optional
        Digest of the model behind ``simulate_batch``; part of the checkpoint fingerprint.
    method : Method
        ``anneal`` (default) or ``cmaes``; the budget of CMA-ES is ``cmaes_settings.maxevl``.
    cmaes_settings : CmaesSettings, optional
        Default ``CmaesSettings()``; only for ``method="cmaes"``.

    Returns
    -------
    OptimizationResult

    Raises
    ------
    OptimizationInterrupted
        On KeyboardInterrupt, after making sure the last checkpoint is on disk.
    FileNotFoundError, ValueError, CheckpointMismatch
        For ``resume`` without a usable matching checkpoint.
    """
    method = Method(method)
    anneal_settings = AnnealSettings() if anneal_settings is None else anneal_settings
    if method is Method.CMAES:
        cmaes_settings = CmaesSettings() if cmaes_settings is None else cmaes_settings
    state_key = "cmaes_state" if method is Method.CMAES else "anneal_state"
    problem_settings = ProblemSettings() if problem_settings is None else problem_settings
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (N_PARAMS,):
        raise ValueError(f"x0 must have shape ({N_PARAMS},), got {x0.shape}")
    problem = ExcitationProblem(simulate_batch, criterion, targets, settings=problem_settings, free=free, x_fixed=x0)
    lo, hi = problem_settings.full_bounds(targets)
    if np.any(x0[problem.free] < lo[problem.free]) or np.any(x0[problem.free] > hi[problem.free]):
        bad = [n for n, v, a, b, f in zip(parameter_names(), x0, lo, hi, problem.free, strict=True)
               if f and not a <= v <= b]
        raise ValueError(f"starting point outside the bounds at {', '.join(bad)}")
    fp = fingerprint(criterion, targets, x0, anneal_settings=anneal_settings, problem_settings=problem_settings,
                     free=problem.free, seed=seed, model_sha256=model_sha256,
                     cmaes_settings=cmaes_settings if method is Method.CMAES else None)
    state = None
    wall_before = 0.0
    if resume:
        if checkpoint_path is None:
            raise ValueError("resume needs a checkpoint_path")
        ck = load_checkpoint(checkpoint_path)
        stored_method = ck["fingerprint"].get("method", Method.ANNEAL.value)
        if stored_method != method.value:
            raise CheckpointMismatch(f"checkpoint was made with method = {stored_method}, this run has "
                                     f"{method.value}; use the same method or a new output folder", key="method")
        check_fingerprint(ck["fingerprint"], fp)
        state = ck[state_key]
        problem.set_counters(ck["counters"])
        wall_before = float(ck["wall_time_s"])
        logger.info("resuming from %s: %d evaluations, %s", checkpoint_path, state["n_eval"], _done_words(state))
    rng = np.random.default_rng(seed)
    t_start = time.perf_counter()
    last = {"state": state, "saved": state is not None,
            "counters": problem.counters()}  # counters as of the last boundary state

    def save(st: dict, *, counters: dict, **kw):
        # a signal arriving during the write is raised after it (signals.critical): the file is never abandoned
        with signals.critical():
            last["state"], last["counters"], last["saved"] = st, counters, False
            save_checkpoint(checkpoint_path, make_checkpoint(
                st, fingerprint=fp, counters=counters, wall_time_s=wall_before + time.perf_counter() - t_start,
                state_key=state_key, **kw))
            last["saved"] = True
        signals.set_exit_message(f"checkpoint {checkpoint_path} holds {_done_words(st)} ({st['n_eval']} "
                                 "evaluations); continue with --resume")

    def on_checkpoint(st: dict):
        if checkpoint_path is not None:
            save(st, counters=problem.counters())
        else:
            last["state"], last["counters"] = st, problem.counters()
        done = st["n_generations"] if method is Method.CMAES else st["n_temperatures"]
        return stop_after_temperatures is not None and done >= stop_after_temperatures

    if state is not None and checkpoint_path is not None:
        signals.set_exit_message(f"checkpoint {checkpoint_path} holds {_done_words(state)} ({state['n_eval']} "
                                 "evaluations); continue with --resume")

    s = anneal_settings
    final = ck.get("final") if resume else None
    try:
        if final and final.get("status") == AnnealStatus.CONVERGED.value:
            # A converged run is finished: resuming it returns its result (its best point is re-simulated below).
            done = dict(x=np.asarray(final["x_free"], dtype=float), f=float(final["f"]), n_eval=int(final["n_eval"]),
                        status=AnnealStatus.CONVERGED, message=final["message"], seed=seed, state=state)
            res = (CmaesResult(**done, n_generations=int(final["n_generations"])) if method is Method.CMAES else
                   AnnealResult(**done, n_temperatures=int(final["n_temperatures"]),
                                n_wasted=int(final["n_wasted"])))
        elif method is Method.CMAES:
            logger.info("CMA-ES from %s (the first batch compiles the model on a cold numba cache)",
                        "the checkpoint" if state is not None else "the starting point")
            angle = np.arange(N_PARAMS) < P_MAGNITUDE
            periodic = problem.restrict(angle & (hi - lo >= 360.0))
            func = problem if cmaes_settings.constraints == "penalty" else _LagrangianTerms(problem)
            res = cmaes(func, problem.restrict(x0), problem.lower, problem.upper, periodic=periodic,
                        settings=cmaes_settings, seed=seed, state=state, callback=progress,
                        on_checkpoint=on_checkpoint)
        else:
            logger.info("annealing from %s (the first batch compiles the model on a cold numba cache)",
                        "the checkpoint" if state is not None else "the starting point")
            res = anneal(problem, problem.restrict(x0), problem.lower, problem.upper, rng=rng, t0=s.t0, rt=s.rt,
                         ns=s.ns, nt=s.nt, c=s.c, eps=s.eps, neps=s.neps, maxevl=s.maxevl,
                         step0=problem.restrict(step0_vector(s)), batch=True, batch_size=batch_size, seed=seed,
                         state=state, callback=progress, on_checkpoint=on_checkpoint)
        wall = wall_before + time.perf_counter() - t_start
        counters = problem.counters()
        # Re-evaluate the best point once for its raw criterion and cadence (deterministic, not counted in n_eval).
        x_best = problem.expand(res.x)
        best_sim = simulate_batch(to_model_vector(x_best[None, :]))
        problem.penalised(x_best[None, :], best_sim)
        info = problem.last_info
        if checkpoint_path is not None:
            # every CMA-ES generation is a boundary: its final state resumes exactly, whatever the status
            converged = res.status is AnnealStatus.CONVERGED or method is Method.CMAES
            boundary = res.state if converged else last["state"]
            final = {"status": res.status.value, "message": res.message, "x_free": [float(v) for v in res.x],
                     "f": float(res.f), "n_eval": int(res.n_eval), "n_wasted": int(res.n_wasted),
                     "n_temperatures": int(res.n_temperatures),
                     "n_generations": int(getattr(res, "n_generations", 0))}
            with signals.critical():
                save_checkpoint(checkpoint_path, make_checkpoint(
                    boundary, fingerprint=fp, wall_time_s=wall, final=final, state_key=state_key,
                    counters=counters if converged else last["counters"]))
    except Exception:
        if signals.received() is None:
            raise
        # After SIGINT/SIGTERM any error is its consequence: the signal's exception can be raised inside code that
        # swallows it (a __del__, numba's compiler) and leave that code in a broken state (seen: numba's cache
        # "no compiled object yet" after an interrupted compile). Treat it as the interruption it is.
        logger.debug("error after %s, treated as the interruption", signal.Signals(signals.received()).name,
                     exc_info=True)
        raise _interrupted(last, checkpoint_path, signals.received()) from None
    except KeyboardInterrupt as exc:
        # The checkpoint of the last finished temperature is on disk already (written atomically, never cut by a
        # signal); write it only if that write had not completed. The final checkpoint is all or nothing too.
        if checkpoint_path is not None and last["state"] is not None and not last["saved"]:
            save(last["state"], counters=last["counters"])
        raise _interrupted(last, checkpoint_path, getattr(exc, "signum", signal.SIGINT)) from None
    return OptimizationResult(x=to_model_vector(x_best), f=float(res.f), j=float(info.j[0]),
                              cadence_rpm=float(info.cadence_rpm[0]), status=res.status.value, message=res.message,
                              n_eval=int(res.n_eval), n_wasted=int(res.n_wasted),
                              n_temperatures=int(res.n_temperatures), n_failed=counters["n_failed"],
                              n_out_of_band=counters["n_out_of_band"], n_not_steady=counters["n_not_steady"],
                              seed=int(seed), wall_time_s=float(wall), resumed=bool(resume),
                              tracked=np.asarray(best_sim.tracked, dtype=float)[0], anneal=res,
                              method=method.value, n_generations=int(getattr(res, "n_generations", 0)))


class _LagrangianTerms:
    """The problem's penalised values and, per candidate, what CMA-ES's augmented Lagrangian ranks: the raw
    criterion and the constraints in band widths (cadence; steady state when it is on), <= 0 inside the bands.

    A failed simulation has no criterion: it gets the largest criterion of its batch (the failure penalty if all
    failed) and constraint values of 10 band widths.
    """

    FAILED_EXCESS = 10.0

    def __init__(self, problem: ExcitationProblem):
        self.problem = problem

    def __call__(self, Z, /):
        f = self.problem(Z)
        info, s = self.problem.last_info, self.problem.settings
        failed = np.asarray(info.failed, dtype=bool)
        j = np.asarray(info.j, dtype=float)
        worst = np.nanmax(j[~failed]) if np.any(~failed) else s.failure_penalty
        g = [(np.abs(info.cadence_rpm - s.target_cadence_rpm) - s.cadence_band_rpm) / s.cadence_band_rpm]
        if s.steady_state_penalty_weight > 0:
            g.append((np.abs(info.delta_ke_fraction) - s.steady_state_band) / s.steady_state_band)
        aux = np.column_stack([np.where(failed, worst, j), *g])
        aux[failed, 1:] = self.FAILED_EXCESS
        return f, aux


def _interrupted(last: dict, checkpoint_path, signum: int) -> OptimizationInterrupted:
    """The exception naming the checkpoint on disk (None if this run wrote none yet)."""
    st = last["state"]
    on_disk = checkpoint_path is not None and st is not None and last["saved"]
    return OptimizationInterrupted(checkpoint_path if on_disk else None, st["n_eval"] if st else 0,
                                   n_temperatures=st["n_temperatures"] if st else 0, signum=signum,
                                   n_generations=st.get("n_generations") if st else None)


def resume_checkpoint_path(out_dir, /) -> Path:
    """The checkpoint file of an output folder."""
    return Path(out_dir) / "checkpoint.json"
