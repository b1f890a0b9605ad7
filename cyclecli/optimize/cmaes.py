r"""CMA-ES with IPOP restarts (Hansen & Ostermeier 2001; Auger & Hansen 2005) through pycma, a population method
beside the annealer: every generation is one batch of ``popsize`` independent candidates, so a parallel evaluator
keeps all its workers busy (the annealer's speculative batches cannot, :mod:`cyclecli.optimize.anneal`).

Search space
------------
CMA-ES runs in the normalised box ``z = (x - lower) / (upper - lower)`` in [0, 1]^n. Coordinates flagged
``periodic`` (onsets and offsets whose box is a whole revolution, 360 deg) are left unbounded and wrapped,
``x = lower + (upper - lower) (z mod 1)``, so that a step across 0/360 deg costs nothing. The others (magnitudes,
onsets/offsets in an EMG window) use pycma's ``BoundTransform`` on [0, 1] (a smooth, piecewise quadratic map into
the box: every candidate is feasible with respect to the bounds).

Algorithm
---------
::

    evaluate x0;  best = x0
    descent k = 0, 1, ...:  popsize_k = popsize_0 * incpopsize**k, mean = z of the best point so far, sigma0
        repeat:  Z = ask(popsize_k);  f = func(x(Z)) as ONE batch;  tell(Z, f);  update best
                 stop (status MAXEVL) before a generation that no longer fits the budget
        until pycma's termination (tolfun, tolx, tolfunhist, tolstagnation, tolflatfitness, tolconditioncov)
        status CONVERGED if k = restarts, or (restarts from the best point) if k >= 1 and this descent
        improved the best f by <= tolfun; else restart (IPOP: doubled population)

IPOP usually restarts from a random or the same start point; here each restart starts from the best point found
so far (a departure: the penalties of the excitation problem confine good points to a small region around the
EMG-timed start, see docs/optimize.md). CMA-ES uses only the ranks in a generation. By default
(``constraints = "lagrangian"``) they are the ranks of pycma's augmented Lagrangian of the raw criterion and the
constraint values (Atamna et al. 2016; its coefficients adapt, so that the cadence and steady-state constraints
do not dominate the ranking as the fixed exact penalties do); with ``"penalty"`` those of the penalised objective
itself (exact penalties, a large constant for failed simulations: no rescaling needed). The best point is the one
of the lowest penalised objective in either case (the annealer's objective).

Random numbers, determinism and checkpoints
-------------------------------------------
pycma's samples come from ``randn`` drawn from one ``numpy.random.Generator`` seeded with ``seed`` (pycma's own
seeding of the global numpy generator is switched off). The run is then a function of the seed and of the
objective values; those of a batch come back in the order of the batch (:mod:`cyclecli.optimize.parallel`), so
the result does not depend on the worker count. A checkpoint (:meth:`CmaesState.to_dict`) is the value of x0 and
the values of every finished generation in order, no pickled objects: a resume rebuilds pycma's state exactly by
replaying the run with those values instead of simulating (milliseconds per generation), then continues; the
replay is checked against the best value stored with it.

References
----------
Hansen N, Ostermeier A (2001) Completely derandomized self-adaptation in evolution strategies. Evol Comput
9:159-195. Auger A, Hansen N (2005) A restart CMA evolution strategy with increasing population size. IEEE CEC
2005, 1769-1776. Atamna A, Auger A, Hansen N (2016) Augmented Lagrangian constraint handling for CMA-ES: case of a
single linear constraint. PPSN XIV, LNCS 9921:181-191. Hansen N et al. pycma, https://github.com/CMA-ES/pycma
(BSD-3-Clause).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import warnings
from collections.abc import Callable

import numpy as np

from cyclecli.optimize.anneal import AnnealStatus

logger = logging.getLogger(__name__)

STATE_VERSION = 1
"""Version of the checkpoint dict layout produced by :meth:`CmaesState.to_dict`."""


@dataclasses.dataclass(frozen=True)
class CmaesSettings:
    """Settings of :func:`cmaes` (the ``[cmaes]`` table of the optimize configuration).

    Attributes
    ----------
    sigma0 : float
        Initial step size in the normalised box (fraction of each parameter's range: 0.05 = 18 deg of an onset,
        0.05 of a magnitude). Small enough that most of the first generation around the start meets the cadence
        and steady-state bands (docs/optimize.md, measurements).
    popsize : int
        Population of the first descent; 0 = pycma's default ``4 + floor(3 ln n)`` (13 for n = 27).
    restarts : int
        IPOP restarts after the first descent (each doubles the population, starting from the best point).
    incpopsize : float
        Population factor of a restart.
    tolfun : float
        pycma's ``tolfun`` and the restart improvement tolerance, in criterion units (0.1 as the annealer's EPS).
    tolx : float
        pycma's ``tolx``, in normalised units (1e-4 = 0.036 deg of an onset).
    restart_from : {"best", "start"}
        Mean of a restart: the best point so far (default, see the module docstring), or x0 (classic IPOP with
        a fixed start, for multimodal problems with a broad basin structure such as Rastrigin's).
    constraints : {"lagrangian", "penalty"}
        How pycma ranks a generation: (``lagrangian``, default) by pycma's augmented Lagrangian
        ``ConstrainedFitnessAL`` of the raw criterion and the constraint values that ``func`` then returns too
        (Atamna et al. 2016), whose coefficients adapt so that the constraints do not swamp the criterion in the
        ranking (J6, 3000 evaluations: 2967 against 4332 with ``penalty``, docs/optimize.md); or by the penalised
        objective itself (``penalty``, for a ``func`` that returns values only). The best point is always the one
        of the lowest penalised objective.
    diagonal_generations : int
        Generations of a descent with a diagonal covariance matrix (pycma's ``CMA_diagonal``; sep-CMA learns the
        n variances about n times faster, at the cost of correlations); 0 = full covariance from the start.
    maxevl : int
        Evaluation budget (counting x0).
    """

    sigma0: float = 0.05
    popsize: int = 0
    restarts: int = 4
    incpopsize: float = 2.0
    tolfun: float = 0.1
    tolx: float = 1e-4
    restart_from: str = "best"
    constraints: str = "lagrangian"
    diagonal_generations: int = 0
    maxevl: int = 20_000

    def __post_init__(self):
        if not (math.isfinite(self.sigma0) and 0.0 < self.sigma0 <= 1.0):
            raise ValueError(f"sigma0 must lie in (0, 1] (fraction of each range), got {self.sigma0!r}")
        if self.popsize != 0 and self.popsize < 2:
            raise ValueError(f"popsize must be 0 (pycma's default) or >= 2, got {self.popsize!r}")
        if self.restarts < 0 or self.diagonal_generations < 0 or self.maxevl < 1:
            raise ValueError("restarts and diagonal_generations must be >= 0 and maxevl >= 1")
        if self.restart_from not in ("best", "start"):
            raise ValueError(f"restart_from must be 'best' or 'start', got {self.restart_from!r}")
        if self.constraints not in ("penalty", "lagrangian"):
            raise ValueError(f"constraints must be 'penalty' or 'lagrangian', got {self.constraints!r}")
        if not self.incpopsize >= 1.0:
            raise ValueError(f"incpopsize must be >= 1, got {self.incpopsize!r}")
        if not (self.tolfun >= 0.0 and self.tolx >= 0.0):
            raise ValueError("tolfun and tolx must be >= 0")


@dataclasses.dataclass(frozen=True)
class CmaesProgress:
    """What a progress callback receives after every generation.

    Attributes
    ----------
    generation : int
        Finished generations over all descents (including those before a resume).
    descent : int
        0 for the first descent, k for the k-th restart.
    popsize : int
        Population of the current descent.
    sigma : float
        Current step size (normalised units).
    f_best : float
        Best value so far.
    f_generation : float
        Best value of this generation.
    n_eval : int
        Evaluations so far.
    evals_per_s, elapsed_s, remaining_s : float
        Rate and wall time of this session; remaining evaluations up to MAXEVL at that rate.
    maxevl : int
    """

    generation: int
    descent: int
    popsize: int
    sigma: float
    f_best: float
    f_generation: float
    n_eval: int
    evals_per_s: float
    elapsed_s: float
    remaining_s: float
    maxevl: int


@dataclasses.dataclass(frozen=True)
class CmaesResult:
    """Result record of :func:`cmaes` (the fields the run layer shares with :class:`AnnealResult`).

    Attributes
    ----------
    x, f : ndarray (n,), float
        Best point and its value.
    n_eval : int
        Evaluations (x0 included).
    status : AnnealStatus
        ``converged`` / ``maxevl`` / ``stopped``.
    message : str
    seed : int or None
    n_generations, n_descents : int
        Finished generations; descents started (1 + restarts used).
    sigma : float
        Step size at the end.
    popsize : int
        Population of the last descent.
    state : dict
        :meth:`CmaesState.to_dict` at the end.
    n_wasted : int
        Always 0 (every candidate of a generation is used); kept for the run layer.
    n_temperatures : int
        Always 0 (no temperatures).
    """

    x: np.ndarray
    f: float
    n_eval: int
    status: AnnealStatus
    message: str
    seed: int | None
    n_generations: int = 0
    n_descents: int = 0
    sigma: float = float("nan")
    popsize: int = 0
    state: dict = dataclasses.field(default_factory=dict, repr=False)
    n_wasted: int = 0
    n_temperatures: int = 0


@dataclasses.dataclass
class CmaesState:
    """What a checkpoint holds: the values of x0 and of every finished generation; the best point and the
    strategy's mean (normalised) and step size after the last generation, which a replay must reproduce exactly.
    """

    f0: float
    history: list  # list of lists of float, one per finished generation
    n_eval: int
    f_best: float
    x_best: list
    mean: list = dataclasses.field(default_factory=list)
    sigma: float = float("nan")
    aux: list = dataclasses.field(default_factory=list)  # per generation: [criterion, g_1..g_k] per candidate

    @property
    def n_generations(self) -> int:
        """Finished generations."""
        return len(self.history)

    def to_dict(self) -> dict:
        """Plain JSON-able dict (Python floats round-trip JSON exactly)."""
        return {"version": STATE_VERSION, "method": "cmaes", "f0": float(self.f0),
                "history": [[float(v) for v in g] for g in self.history], "n_eval": int(self.n_eval),
                "n_generations": self.n_generations, "n_temperatures": 0, "f_best": float(self.f_best),
                "x_best": [float(v) for v in self.x_best], "mean": [float(v) for v in self.mean],
                "sigma": float(self.sigma), "aux": [[[float(v) for v in row] for row in g] for g in self.aux]}

    @classmethod
    def from_dict(cls, d: dict) -> CmaesState:
        """Inverse of :meth:`to_dict`; raises ValueError for another layout."""
        if d.get("version") != STATE_VERSION or d.get("method") != "cmaes":
            raise ValueError(f"not a CMA-ES state of version {STATE_VERSION}")
        history = [[float(v) for v in g] for g in d["history"]]
        if int(d["n_eval"]) != 1 + sum(len(g) for g in history):
            raise ValueError("CMA-ES state: n_eval does not match its history")
        return cls(f0=float(d["f0"]), history=history, n_eval=int(d["n_eval"]), f_best=float(d["f_best"]),
                   x_best=[float(v) for v in d["x_best"]], mean=[float(v) for v in d["mean"]],
                   sigma=float(d["sigma"]), aux=[[[float(v) for v in row] for row in g] for g in d["aux"]])


class _Box:
    """Normalised coordinates z <-> x, with periodic coordinates wrapped."""

    def __init__(self, lower, upper, periodic):
        self.lower = np.asarray(lower, dtype=float)
        self.width = np.asarray(upper, dtype=float) - self.lower
        self.periodic = np.asarray(periodic, dtype=bool)

    def to_x(self, Z):
        Z = np.array(Z, dtype=float)
        Z[..., self.periodic] = np.mod(Z[..., self.periodic], 1.0)
        return self.lower + self.width * Z

    def to_z(self, x):
        z = (np.asarray(x, dtype=float) - self.lower) / self.width
        z[self.periodic] = np.mod(z[self.periodic], 1.0)
        return np.clip(z, 0.0, 1.0)

    def pycma_bounds(self):
        lo = [None if p else 0.0 for p in self.periodic]
        hi = [None if p else 1.0 for p in self.periodic]
        return None if self.periodic.all() else [lo, hi]


def _strategy(z0, sigma0, popsize, box: _Box, settings: CmaesSettings, rng: np.random.Generator):
    import cma

    opts = {"popsize": int(popsize), "seed": np.nan, "randn": lambda lam, n: rng.standard_normal((lam, n)),
            "verbose": -9, "verb_disp": 0, "verb_log": 0, "tolfun": settings.tolfun, "tolx": settings.tolx,
            "CMA_diagonal": int(settings.diagonal_generations), "maxfevals": np.inf, "maxiter": np.inf}
    bounds = box.pycma_bounds()
    if bounds is not None:
        opts["bounds"] = bounds
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        es = cma.CMAEvolutionStrategy(np.asarray(z0, dtype=float), float(sigma0), opts)
    _log_warnings(caught)
    return es


def _log_warnings(caught):
    for w in caught:
        logger.debug("pycma: %s", w.message)


def cmaes(func: Callable, x0, lower, upper, /, *, periodic=None, settings: CmaesSettings | None = None,
          seed: int = 0, state: dict | None = None, callback: Callable | None = None,
          on_checkpoint: Callable | None = None, checkpoint_evals: int = 100) -> CmaesResult:
    """Minimise ``func`` over a box by IPOP-CMA-ES (see the module docstring).

    Parameters
    ----------
    func : callable
        ``func(X) -> ndarray (m,)`` for a batch X of shape (m, n) (one call per generation). Non-finite values are
        treated as +inf.
    x0 : array_like, shape (n,)
        Starting point inside the bounds (the mean of the first descent).
    lower, upper : array_like, shape (n,)
        Bounds, ``lower < upper``.
    periodic : array_like of bool, shape (n,), optional
        Coordinates whose box is one period (wrapped instead of bounded); default none.
    settings : CmaesSettings, optional
    seed : int
        Seed of the generator of all samples; recorded in the result.
    state : dict, optional
        A checkpoint (:meth:`CmaesState.to_dict`) to resume from: its values are replayed, then the run continues.
    callback : callable, optional
        ``callback(CmaesProgress)`` after every generation.
    on_checkpoint : callable, optional
        ``on_checkpoint(state_dict)`` after x0 (fresh starts), after the first generation that completes
        ``checkpoint_evals`` evaluations since the last checkpoint, and at every restart; returning True stops the
        run with status STOPPED (resumable).
    checkpoint_evals : int
        Evaluations between checkpoints (does not change the result).

    Returns
    -------
    CmaesResult

    Raises
    ------
    ValueError
        Bad arguments, or a ``state`` that does not replay to its stored best value (another pycma version, or
        the state of another problem).
    """
    settings = CmaesSettings() if settings is None else settings
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    n = lower.size
    if upper.shape != lower.shape or np.any(~(upper > lower)):
        raise ValueError("bounds must have the same shape with lower < upper")
    if n < 2:
        raise ValueError("CMA-ES needs at least 2 free parameters")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != lower.shape or np.any(x0 < lower) or np.any(x0 > upper):
        raise ValueError("x0 must have the shape of the bounds and lie inside them")
    box = _Box(lower, upper, np.zeros(n, bool) if periodic is None else periodic)
    maxevl = int(settings.maxevl)
    pop0 = settings.popsize or 4 + int(3 * math.log(n))
    rng = np.random.default_rng(seed)
    replay = CmaesState.from_dict(state) if state is not None else None

    lagrangian = settings.constraints == "lagrangian"

    def evaluate(X, g):
        """Penalised values (m,) and, for the augmented Lagrangian, criterion and constraints (m, 1 + k)."""
        if replay is not None and g < replay.n_generations:
            vals = np.asarray(replay.history[g], dtype=float)
            if vals.shape != (X.shape[0],) or (lagrangian and len(replay.aux[g]) != X.shape[0]):
                raise ValueError("checkpoint does not replay: its generation sizes differ from this run's")
            return vals, (np.asarray(replay.aux[g], dtype=float) if lagrangian else None)
        out = func(X)
        if lagrangian and not isinstance(out, tuple):
            raise ValueError("constraints = 'lagrangian' needs func to return (values, criterion and constraints)")
        vals, aux = (out[0], np.asarray(out[1], dtype=float)) if lagrangian else (out, None)
        vals = np.asarray(vals, dtype=float).reshape(-1)
        session["evaluated"] += X.shape[0]
        return np.where(np.isfinite(vals), vals, np.inf), aux

    session = {"evaluated": 0}
    t_start = time.perf_counter()
    f0 = replay.f0 if replay is not None else float(evaluate(x0[None, :], -1)[0][0])
    z_best = box.to_z(x0)
    st = CmaesState(f0=f0, history=[], n_eval=1, f_best=f0, x_best=[float(v) for v in x0],
                    mean=[float(v) for v in z_best], sigma=float(settings.sigma0))
    if replay is None and on_checkpoint is not None:
        on_checkpoint(st.to_dict())

    def replaying():
        return replay is not None and st.n_generations < replay.n_generations

    def progress(es, f_gen, descent, lam):
        if callback is None or replaying():
            return
        elapsed = time.perf_counter() - t_start
        rate = session["evaluated"] / elapsed if elapsed > 0 else float("nan")
        remaining = (maxevl - st.n_eval) / rate if rate and rate > 0 else float("nan")
        callback(CmaesProgress(generation=st.n_generations, descent=descent, popsize=lam, sigma=float(es.sigma),
                               f_best=st.f_best, f_generation=f_gen, n_eval=st.n_eval, evals_per_s=rate,
                               elapsed_s=elapsed, remaining_s=remaining, maxevl=maxevl))

    status, message, descent, lam, es = None, "", 0, pop0, None
    last_ck = {"n_eval": st.n_eval}

    def checkpoint() -> bool:
        """Hand the state to ``on_checkpoint`` (not while replaying a resumed run's history); its answer."""
        last_ck["n_eval"] = st.n_eval
        if on_checkpoint is None or replaying():
            return False
        return bool(on_checkpoint(st.to_dict()))

    while status is None:
        es = _strategy(z_best, settings.sigma0, lam, box, settings, rng)
        alf = _LagrangianFitness(n) if lagrangian else None
        f_start = st.f_best
        while True:
            if st.n_eval + lam > maxevl:
                status = AnnealStatus.MAXEVL
                message = (f"evaluation budget MAXEVL={maxevl} used up (a generation of {lam} no longer fits) in "
                           f"descent {descent + 1}, sigma {es.sigma:.3g}")
                break
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                Z = np.array(es.ask())
                f, aux = evaluate(box.to_x(Z), st.n_generations)
                es.tell(list(Z), [float(v) for v in f] if aux is None else _lagrangian_fitness(alf, Z, aux))
                if aux is not None:
                    alf.update(es)
                stop = dict(es.stop())
            _log_warnings(caught)
            st.history.append([float(v) for v in f])
            if aux is not None:
                st.aux.append([[float(v) for v in row] for row in aux])
            st.n_eval += lam
            st.mean, st.sigma = [float(v) for v in es.mean], float(es.sigma)
            k = int(np.argmin(f))
            if f[k] < st.f_best:
                st.f_best, z_best = float(f[k]), Z[k].copy()
                st.x_best = [float(v) for v in box.to_x(z_best)]
            if replay is not None and st.n_generations == replay.n_generations:
                _check_replay(replay, st)
            progress(es, float(f[k]), descent, lam)
            if stop:
                reasons = ", ".join(f"{key}={val}" for key, val in stop.items())
                logger.info("CMA-ES descent %d (popsize %d) ended after %d generations: %s; best %.8g",
                            descent + 1, lam, st.n_generations, reasons, st.f_best)
                no_gain = settings.restart_from == "best" and descent >= 1 and f_start - st.f_best <= settings.tolfun
                if descent >= settings.restarts or no_gain:
                    status = AnnealStatus.CONVERGED
                    message = (f"converged: descent {descent + 1} (popsize {lam}) ended by pycma ({reasons}) "
                               + ("with all restarts used" if descent >= settings.restarts else
                                  f"improving the best J by {f_start - st.f_best:.3g} <= tolfun {settings.tolfun:g}"))
                    break
                descent += 1
                lam = int(round(lam * settings.incpopsize))
                z_best = box.to_z(st.x_best if settings.restart_from == "best" else x0)
                if checkpoint():
                    status, message = AnnealStatus.STOPPED, f"stopped after {st.n_generations} generations"
                break
            if st.n_eval - last_ck["n_eval"] >= checkpoint_evals and checkpoint():
                status, message = AnnealStatus.STOPPED, f"stopped after {st.n_generations} generations (resumable)"
                break
    if replay is not None and st.n_generations < replay.n_generations:
        raise ValueError("checkpoint does not replay: the run ended before the end of its history")
    if replay is not None and replay.n_generations == 0:
        _check_replay(replay, st)
    return CmaesResult(x=np.asarray(st.x_best, dtype=float), f=float(st.f_best), n_eval=int(st.n_eval),
                       status=status, message=message, seed=seed, n_generations=st.n_generations,
                       n_descents=descent + 1, sigma=float(es.sigma), popsize=int(lam), state=st.to_dict())


class _LagrangianFitness:
    """pycma's ``ConstrainedFitnessAL`` fed with values computed beforehand for a whole generation."""

    def __init__(self, n: int):
        import cma
        from cma.constraints_handler import AugmentedLagrangian

        class QuietAugmentedLagrangian(AugmentedLagrangian):
            """pycma's AugmentedLagrangian without its loggers, which create ``outcmaes/`` in the working
            directory when it is constructed (its ``logging`` can only be switched off after that).
            """

            def _init_(self):
                self.logging = 0
                super()._init_()
                self.logger_mu_conditions = None

        self.table: dict = {}
        self.al = cma.ConstrainedFitnessAL(lambda z: self.table[np.asarray(z).tobytes()][0],
                                           lambda z: list(self.table[np.asarray(z).tobytes()][1:]), dimension=n,
                                           archives=False, logging=0)
        self.al._al = QuietAugmentedLagrangian(n)  # pycma creates it lazily in the `al` property from `_al`

    def update(self, es):
        self.al.update(es)


def _lagrangian_fitness(alf: _LagrangianFitness, Z, aux, /) -> list:
    """Augmented-Lagrangian fitness of the candidates Z from their criterion and constraint values ``aux``."""
    alf.table = {z.tobytes(): row for z, row in zip(Z, aux, strict=True)}
    return [float(alf.al(z)) for z in Z]


def _check_replay(replay: CmaesState, st: CmaesState) -> None:
    """The replayed run must reach the stored best point exactly (else pycma or the problem changed)."""
    if (st.f_best, st.x_best, st.mean, st.sigma) != (replay.f_best, replay.x_best, replay.mean, replay.sigma):
        raise ValueError("checkpoint does not replay to its stored best point, mean and step size (another pycma "
                         "version, or the state of another problem)")
