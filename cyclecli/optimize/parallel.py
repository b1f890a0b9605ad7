"""Parallel batch evaluation of candidates, results in the order of the batch.

The annealer asks for a batch of trial points at a time (speculative evaluation, see
:mod:`cyclecli.optimize.anneal`). :class:`ParallelBatchEvaluator` either hands the whole batch to the batch
simulation in this process with numba's thread pool limited to ``workers`` (``backend="threads"``, the default:
``cyclecli.model.simulate_batch`` integrates candidates on that many threads), or splits it into contiguous chunks
over ``workers`` spawned processes (``backend="processes"``) and concatenates the results in the original order.
Every candidate is simulated independently from the same fixed initial state, so the values do not depend on
the worker count, the backend or the chunking, and the run stays reproducible for a seed.

Worker processes ignore SIGINT and SIGTERM (a Ctrl-C goes to the whole process group): only the main process
reacts, and on a signal it kills its workers instead of waiting for their chunks (:meth:`ParallelBatchEvaluator.close`,
and :func:`cyclecli.signals.on_emergency` if its main thread cannot react in time). On Linux each worker also asks
the kernel to kill it when the main process dies (``PR_SET_PDEATHSIG``), so not even a SIGKILL of the main process
leaves orphan workers.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import dataclasses
import enum
import logging
import multiprocessing
import os
import signal
import sys

import numpy as np

from cyclecli import signals

logger = logging.getLogger(__name__)


class Backend(enum.StrEnum):
    """Where :class:`ParallelBatchEvaluator` runs a batch (``backend`` of the optimize configuration)."""

    THREADS = "threads"  # the whole batch in this process, numba's thread pool limited to the workers
    PROCESSES = "processes"  # contiguous chunks on spawned worker processes


@dataclasses.dataclass(frozen=True)
class BatchOutcome:
    """What the optimiser needs of a batch simulation; arrays with the batch on axis 0.

    Attributes
    ----------
    tracked : ndarray, shape (m, 7, n_grid)
    mean_cadence_rpm : ndarray, shape (m,)
    ok : ndarray of bool, shape (m,)
    delta_kinetic_energy_J, brake_work_J : ndarray, shape (m,), optional
        Last revolution's energetics (the steady-state constraint); None when the simulator gives none.
    negative_work_J : ndarray, shape (m, 30), optional
        Negative fibre work per actuator (only when the simulation was asked for it; the post-hoc criterion).
    """

    tracked: np.ndarray
    mean_cadence_rpm: np.ndarray
    ok: np.ndarray
    delta_kinetic_energy_J: np.ndarray | None = None
    brake_work_J: np.ndarray | None = None
    negative_work_J: np.ndarray | None = None

    @classmethod
    def of(cls, result) -> BatchOutcome:
        """Keep only the arrays the optimiser reads of a batch result (what crosses the process boundary)."""
        def opt(name):
            v = getattr(result, name, None)
            return None if v is None else np.asarray(v, dtype=float)

        return cls(np.asarray(result.tracked, dtype=float), np.asarray(result.mean_cadence_rpm, dtype=float),
                   np.asarray(result.ok, dtype=bool), opt("delta_kinetic_energy_J"), opt("brake_work_J"),
                   opt("negative_work_J"))

    @classmethod
    def concatenate(cls, parts) -> BatchOutcome:
        """Join outcomes along the batch axis."""
        parts = list(parts)

        def opt(name):
            vals = [getattr(p, name) for p in parts]
            return None if any(v is None for v in vals) else np.concatenate(vals)

        return cls(np.concatenate([p.tracked for p in parts]), np.concatenate([p.mean_cadence_rpm for p in parts]),
                   np.concatenate([p.ok for p in parts]), opt("delta_kinetic_energy_J"), opt("brake_work_J"),
                   opt("negative_work_J"))


_WORKER_FUNC = None


PR_SET_PDEATHSIG = 1
"""``prctl`` option (linux/prctl.h): signal sent to this process when its parent thread exits."""


def _die_with_parent(parent_pid: int) -> None:
    """Linux: have the kernel SIGKILL this worker when the main process ends, however it ends.

    ``PR_SET_PDEATHSIG`` fires when the *thread* that started the worker exits; ``ProcessPoolExecutor`` starts
    workers from the thread that submits work, here the main thread, which lives as long as the process.
    """
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: the main process still kills its workers
        return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _init_worker(func, parent_pid=None):
    global _WORKER_FUNC
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    _set_numba_threads(1)  # one candidate per process call: no nested thread pools
    _WORKER_FUNC = func


def _set_numba_threads(n: int) -> None:
    import numba

    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def _run_chunk(X):
    return BatchOutcome.of(_WORKER_FUNC(X))


def default_workers() -> int:
    """All cores available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class ModelBatchSimulator:
    """Picklable ``X -> cyclecli.model.simulate_batch(model, X, ...)`` that loads the model lazily per process.

    Parameters
    ----------
    model_path : str or None
        Model file (None: the shipped model), loaded on first call in each process.
    revolutions : int
        Simulated revolutions per candidate (NH98: 4; criteria use the last).
    n_grid : int
        Crank-angle samples of the last revolution (the targets' grid).
    bike_fit : dict, optional
        ``hip_x_m``, ``hip_y_m``, ``crank_length_m`` overriding the model file's (``BicycleRiderModel.with_bike_fit``).
    conditions : dict, optional
        ``cadence_rpm``, ``power_W`` overriding the model file's (``BicycleRiderModel.with_conditions``).
    muscle_work : bool
        Also return the negative fibre work per actuator (``simulate_batch(..., muscle_work=True)``).
    peak_force_scale : float
        Factor on the peak isometric force of every actuator (NH98 sensitivity analysis: +-10 %, all scaled
        together); 1 = the model file's.
    """

    def __init__(self, model_path=None, *, revolutions: int = 4, n_grid: int = 100, bike_fit: dict | None = None,
                 muscle_work: bool = False, peak_force_scale: float = 1.0, conditions: dict | None = None):
        self.model_path = None if model_path is None else str(model_path)
        self.revolutions = int(revolutions)
        self.n_grid = int(n_grid)
        self.bike_fit = None if bike_fit is None else {k: float(v) for k, v in bike_fit.items()}
        self.conditions = None if conditions is None else {k: float(v) for k, v in conditions.items()}
        self.muscle_work = bool(muscle_work)
        self.peak_force_scale = float(peak_force_scale)
        self._model = None
        self._compiled = None

    def __getstate__(self):
        return {"model_path": self.model_path, "revolutions": self.revolutions, "n_grid": self.n_grid,
                "bike_fit": self.bike_fit, "conditions": self.conditions,
                "muscle_work": self.muscle_work, "peak_force_scale": self.peak_force_scale}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._model = None
        self._compiled = None

    @property
    def compiled(self):
        """The packed model, with the peak isometric forces scaled by ``peak_force_scale``."""
        if self._compiled is None:
            from cyclecli.model.simulate import compile_model

            cm = compile_model(self.model)
            if self.peak_force_scale != 1.0:  # scale the muscle set; the packed table is derived from it
                cm = cm.with_peak_force_scale(self.peak_force_scale)
            self._compiled = cm
        return self._compiled

    @property
    def model(self):
        """The loaded model (loaded on first use)."""
        if self._model is None:
            try:
                from cyclecli.model import load_model
            except ImportError:  # the package root does not re-export it yet
                from cyclecli.model.model import load_model

            model = load_model(self.model_path)
            model = model.with_bike_fit(**self.bike_fit) if self.bike_fit else model
            self._model = model.with_conditions(**self.conditions) if self.conditions else model
        return self._model

    def __call__(self, X, /):
        """``simulate_batch`` of the full, wrapped parameter vectors X (m, 27)."""
        try:
            from cyclecli.model import simulate_batch
        except ImportError:  # the package root does not re-export it yet
            from cyclecli.model.batch import simulate_batch

        return simulate_batch(self.model, np.atleast_2d(X), revolutions=self.revolutions, n_grid=self.n_grid,
                              compiled=self.compiled, muscle_work=self.muscle_work)


class ParallelBatchEvaluator:
    """Evaluate ``func(X)`` for batches X of shape (m, 27) with ``workers`` threads or processes.

    Parameters
    ----------
    func : callable
        Picklable ``func(X) -> result`` with ``tracked``, ``mean_cadence_rpm``, ``ok`` (e.g.
        :class:`ModelBatchSimulator`).
    workers : int
        Parallel workers.
    backend : Backend or {"threads", "processes"}
        ``"threads"``: the whole batch goes to ``func`` in this process with numba's thread pool limited to
        ``workers`` (``cyclecli.model.simulate_batch`` integrates the candidates on that many threads): no
        start-up or transfer cost. ``"processes"``: contiguous chunks go to ``workers`` spawned processes (each
        with one numba thread); for functions that do not parallelise themselves.
    start_method : str
        ``multiprocessing`` start method of the process pool ("spawn": safe with numba and threads).

    Notes
    -----
    Use as a context manager (or call :meth:`close`) so that a process pool is shut down.
    """

    def __init__(self, func, *, workers: int = 1, backend: Backend | str = Backend.THREADS,
                 start_method: str = "spawn"):
        if workers < 1:
            raise ValueError("workers must be >= 1")
        if backend not in tuple(Backend):
            raise ValueError(f"backend must be 'threads' or 'processes', got {backend!r}")
        backend = Backend(backend)
        self.func = func
        self.workers = int(workers)
        self.backend = backend
        self._pool = None
        if backend == "threads":
            _set_numba_threads(self.workers)
        elif self.workers > 1:
            ctx = multiprocessing.get_context(start_method)
            self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                                                initializer=_init_worker,
                                                                initargs=(func, os.getpid()))
            signals.on_emergency(id(self), self.kill)

    def __call__(self, X, /) -> BatchOutcome:
        """Simulate the batch X (m, 27); results in the order of X."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self._pool is None or X.shape[0] == 1:
            return BatchOutcome.of(self.func(X))
        chunks = [c for c in np.array_split(X, min(self.workers, X.shape[0])) if c.shape[0]]
        return BatchOutcome.concatenate(self._pool.map(_run_chunk, chunks))

    def worker_pids(self) -> tuple[int, ...]:
        """Process ids of the worker processes started so far (none with the threads backend)."""
        pool = self._pool
        # ProcessPoolExecutor offers no public handle on its processes; _processes is the dict pid -> Process
        return tuple((getattr(pool, "_processes", None) or {}).keys()) if pool is not None else ()

    def kill(self):
        """Kill the worker processes at once (SIGKILL) and reap them; for an interrupt, where a worker may be
        busy for a minute (numba compiling) and its chunk is not wanted any more.
        """
        pool = self._pool
        if pool is None:
            return
        # ProcessPoolExecutor offers no public handle on its processes (Python 3.14 adds kill()); _processes is
        # the dict pid -> Process it keeps.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for p in procs:
            with contextlib.suppress(Exception):
                p.kill()
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(timeout=1.0)
        with contextlib.suppress(Exception):
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self):
        """Shut the worker pool down: wait for the running chunks, or kill the workers after SIGINT / SIGTERM."""
        if self._pool is not None:
            signals.on_emergency(id(self), None)
            if signals.received() is not None:
                self.kill()
            else:
                self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
