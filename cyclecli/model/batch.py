r"""Many excitation parameter vectors at once (the optimiser's entry point): :func:`simulate_batch`.

Each candidate is one RK4 integration (:mod:`cyclecli.model.integrate`) recording only its last revolution,
resampled onto the crank-angle grid (:mod:`cyclecli.model.record`); the compiled integrations run on plain
Python threads (they release the GIL).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math

import numba
import numpy as np

from cyclecli.conventions import TRACKED_QUANTITIES
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.integrate import STATUS_OK, excitation_edges, fixed_step
from cyclecli.model.layout import MUS_BLOCKS, N_MUS, N_MUS_LEG, N_PARAMS, NREC_CORE, NREC_FULL, Q_THETA, QD0, REC_CORE
from cyclecli.model.record import (
    TRACKED_KEYS,
    grid_fiber_power_W,
    last_revolution_energy,
    resample_last_revolution,
    tracked_from_grid,
)
from cyclecli.model.rhs import exc_array
from cyclecli.model.simulate import compile_model, initial_state, method_name, note_first_compile
from cyclecli.model.tabulation import Geometry
from cyclecli.model.work import muscle_work_J, revolution_period_s


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """Result of :func:`simulate_batch`.

    Attributes
    ----------
    tracked : ndarray, shape (m, 7, n_grid)
        Tracked quantities in ``TRACKED_QUANTITIES`` order and ``QUANTITY_UNITS`` (pedal angle in deg).
    mean_cadence_rpm : ndarray, shape (m,)
        Mean cadence over the last revolution.
    ok : ndarray of bool, shape (m,)
    crank_angle_deg : ndarray, shape (n_grid,)
    delta_kinetic_energy_J : ndarray, shape (m,)
        Change of the system kinetic energy ``1/2 q'^T M(q) q'`` over the last revolution (NaN where not ok);
        see :func:`~cyclecli.model.record.last_revolution_energy` for how it is obtained from the resampled rows.
    brake_work_J : ndarray, shape (m,)
        Work absorbed by the crank load and bearing over the last revolution, ``-integral tau_load theta' dt``
        (positive; 225 W x period for NH98's constant-power ergometer at steady state).
    negative_work_J : ndarray, shape (m, 30), optional
        Negative fibre work of each actuator over the last revolution (J, <= 0; NaN for failed candidates), by
        the same rule as ``simulate`` (:func:`cyclecli.model.work.muscle_work_J` on the grid); only with
        ``simulate_batch(..., muscle_work=True)``, else None.
    """

    tracked: np.ndarray
    mean_cadence_rpm: np.ndarray
    ok: np.ndarray
    crank_angle_deg: np.ndarray
    delta_kinetic_energy_J: np.ndarray | None = None
    brake_work_J: np.ndarray | None = None
    negative_work_J: np.ndarray | None = None



def _batch_one(integrate, i, y0s, excs, edges, n_edges, h, theta_ends, t_max, n_max, n_grid, theta_starts, cols,
               out, status, ok, mdl, full=False):
    """Integrate candidate ``i`` of a batch and resample its last revolution into ``out[i]`` (releases the GIL)."""
    hist = np.empty((n_max, NREC_FULL if full else NREC_CORE))
    # only the last revolution is resampled: record from just before its start
    n, st = integrate(y0s[i], excs[i], np.ascontiguousarray(edges[i, :n_edges[i]]), h, theta_ends[i], t_max, hist,
                      full, theta_starts[i] - 0.05, mdl)
    status[i] = st
    ok[i] = st == STATUS_OK and resample_last_revolution(hist, n, theta_starts[i], n_grid, cols, out[i])


def simulate_batch(model, X, /, *, revolutions=4, n_grid=100, integrator=None, step_s=None,
                   compiled=None, geometry=Geometry.TABULATED, muscle_work=False) -> BatchResult:
    """Simulate many excitation parameter vectors at once (the optimiser's entry point), in parallel.

    Parameters
    ----------
    model : BicycleRiderModel
    X : array_like, shape (m, 27)
        Parameter vectors ``[onset_deg x 9, offset_deg x 9, magnitude x 9]``.
    revolutions, n_grid : int
        As :func:`simulate`.
    integrator : {"ros2", "rk4"}, optional
        Fixed-step method (default: the model file's; "radau" is not available in batch).
    step_s : float, optional
    compiled : CompiledModel, optional
    geometry : Geometry
        As :func:`simulate`.
    muscle_work : bool
        Also record the muscle states and return ``negative_work_J`` (m, 30) (the post-hoc criterion). Recording
        does not change the integration: the other outputs are bit-identical either way.

    Returns
    -------
    BatchResult
        ``tracked`` (m, 7, n_grid) in ``QUANTITY_UNITS`` (pedal angle in deg), ``mean_cadence_rpm`` (m,) over
        the last revolution, ``ok`` (m,), ``negative_work_J`` (m, 30) or None. Failed or stalled candidates have
        ``ok = False`` and NaN curves.

    Notes
    -----
    The integrations run on ``numba.get_num_threads()`` Python threads (the compiled integration releases the
    GIL; a numba ``prange`` kernel would compile the whole integrator a second time, about 25 s from an empty
    cache, and would hold off signals until the batch ends); the inverse dynamics of each
    candidate's last revolution (100 samples) is vectorised numpy afterwards.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    note_first_compile()
    if X.ndim != 2 or X.shape[1] != N_PARAMS:
        raise ValueError(f"X must have shape (m, {N_PARAMS}), got {X.shape}")
    cm = compiled if compiled is not None else compile_model(model, geometry=geometry)
    name = method_name(model, integrator)
    if name == "radau":
        if integrator is not None:
            raise ValueError("simulate_batch runs the fixed-step integrators only (rk4 or ros2)")
        name = "rk4"  # a model file asking for the reference integrator still gets the fast path in batch
    it = model.tables.integrator
    h = it.step_s if step_s is None else float(step_s)
    m = X.shape[0]
    pats = [ExcitationPattern.from_vector(x) for x in X]
    y0s = np.stack([initial_state(model, p, compiled=cm) for p in pats])
    excs = np.stack([exc_array(p) for p in pats])
    edge_list = [excitation_edges(p, cm) for p in pats]
    n_edges = np.array([e.size for e in edge_list], dtype=np.int64)
    edges = np.zeros((m, max(1, int(n_edges.max()))))
    for i, e in enumerate(edge_list):
        edges[i, :e.size] = e
    theta_ends = y0s[:, Q_THETA] + 2 * math.pi * revolutions
    theta_starts = y0s[:, Q_THETA] + 2 * math.pi * (revolutions - 1)
    t_max = it.max_time_factor * 2 * math.pi * revolutions / max(float(np.min(y0s[:, QD0])), 1e-3)
    n_max = int(t_max / h) + 3
    ncol = NREC_FULL if muscle_work else NREC_CORE
    cols = np.arange(ncol)
    out = np.full((m, ncol, n_grid), np.nan)
    status = np.zeros(m, dtype=np.int64)
    ok = np.zeros(m, dtype=np.bool_)
    integrate = fixed_step(name)
    mdl = cm.bundle()
    job = functools.partial(_batch_one, integrate, y0s=y0s, excs=excs, edges=edges, n_edges=n_edges, h=h,
                            theta_ends=theta_ends, t_max=t_max, n_max=n_max, n_grid=n_grid, theta_starts=theta_starts,
                            cols=cols, out=out, status=status, ok=ok, mdl=mdl,
                            full=bool(muscle_work))
    _run_candidates(job, m)
    return _summarise(cm, out, ok, n_grid=n_grid, muscle_work=muscle_work)


def _summarise(cm, out, ok, /, *, n_grid, muscle_work):
    """The :class:`BatchResult` of the resampled last revolutions ``out`` (m, n_cols, n_grid) (``ok`` is updated:
    a degenerate or non-finite candidate becomes not ok).
    """
    m = out.shape[0]
    tracked = np.full((m, len(TRACKED_QUANTITIES), n_grid), np.nan)
    cadence = np.full(m, np.nan)
    d_kin = np.full(m, np.nan)
    w_brake = np.full(m, np.nan)
    neg_work = np.full((m, 2 * N_MUS_LEG), np.nan) if muscle_work else None
    for i in range(m):
        if not ok[i]:
            continue
        grid = {k: out[i, j] for j, k in enumerate(REC_CORE)}
        tr, _ = tracked_from_grid(cm, grid, n_grid=n_grid)
        tracked[i] = np.stack([tr[k] for k in TRACKED_KEYS])
        # mean cadence over the revolution: 1 revolution / elapsed time
        t = grid["t_s"]
        dt_last = (t[-1] - t[0]) + (t[-1] - t[-2])
        if not dt_last > 0.0:  # a degenerate record (no time elapsed) is a failed run, not a division by zero
            ok[i] = False
            continue
        cadence[i] = 60.0 / dt_last
        if not np.all(np.isfinite(tracked[i])):
            ok[i] = False
            continue
        d_kin[i], w_brake[i] = last_revolution_energy(cm, grid)
        if muscle_work:
            blk = {b: out[i, NREC_CORE + k * N_MUS:NREC_CORE + (k + 1) * N_MUS].T for k, b in enumerate(MUS_BLOCKS)}
            p = grid_fiber_power_W(cm, blk["force"], blk["fiber_length"], blk["fiber_velocity"])
            t_rev = t - t[0]
            neg_work[i] = muscle_work_J(p, t_rev, period_s=revolution_period_s(t_rev))[1]
    return BatchResult(tracked=tracked, mean_cadence_rpm=cadence, ok=ok,
                       crank_angle_deg=np.arange(n_grid) * 360.0 / n_grid, delta_kinetic_energy_J=d_kin,
                       brake_work_J=w_brake, negative_work_J=neg_work)


def _run_candidates(job, m, /):
    """``job(i)`` for the m candidates, on ``numba.get_num_threads()`` Python threads (the compiled integration
    releases the GIL).
    """
    n_threads = min(m, numba.get_num_threads())
    if n_threads <= 1:
        for i in range(m):
            job(i)
    else:  # the compiled integration releases the GIL: plain threads run the candidates in parallel
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=n_threads)
        try:
            for f in [pool.submit(job, i) for i in range(m)]:
                f.result()
        finally:  # on an interrupt, neither wait for the running candidates nor start the queued ones
            pool.shutdown(wait=False, cancel_futures=True)

