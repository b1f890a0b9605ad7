r"""Time integration of the forward model: the compiled RK4 step loop with its excitation-edge handling, and the
Radau reference on the public right-hand side.

* ``rk4`` (default): classical fixed-step Runge-Kutta at 1 ms. Each step is shortened to end on the next
  excitation edge (:func:`edge_step`), all its stages see the block it started in (:func:`block_window`; u
  evaluated mid-block, never on an edge), and a fibre that crossed its hard stop is projected back onto it, so
  the jumps of the block excitations cost no accuracy.
* ``etdrk4``, ``ros2``: experimental, :mod:`cyclecli.model.experimental`, imported and compiled only when
  selected (:func:`fixed_step`).
* ``radau``: scipy ``solve_ivp(method="Radau")`` on :class:`~cyclecli.model.rhs.RightHandSide` with the exact
  geometry (:func:`run_radau`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cyclecli.model.layout import CLAMP_HI, CLAMP_LO, FIBER0, N_MUS, N_STATE, Q_THETA, QD0, SC, VEC_QDD
from cyclecli.model.musculotendon.kernels import project_onto_hard_stop
from cyclecli.model.record import kinematics_for_record, record_row
from cyclecli.model.rhs import (
    M_CP,
    M_GEO,
    M_MP,
    M_TXT,
    M_TYT,
    W_VEC,
    W_Z,
    RightHandSide,
    initial_guesses,
    new_work,
    rhs_into,
)

STATUS_OK, STATUS_STALLED, STATUS_FAILED = 0, 1, 2
STATUS_NAMES = {STATUS_OK: "ok", STATUS_STALLED: "stalled", STATUS_FAILED: "failed"}

MAX_CRANK_SPEED_RAD_S = 40.0
"""Crank speed (382 rpm) beyond which a run is declared failed (a numerical blow-up, not pedaling)."""
MAX_PEDAL_SPEED_RAD_S = 150.0
"""Pedal angular speed beyond which a run is declared failed."""
MAX_ANKLE_ANGLE_RAD = math.radians(80.0)
"""Ankle angle beyond which a run is declared failed (the foot has turned over the pedal)."""

STAGE_K1, STAGE_Y, N_STAGE_ROWS = 0, 4, 5
"""Rows of the RK4 stage array: ``k1 .. k4`` from ``STAGE_K1``, the stage state at ``STAGE_Y``."""


def excitation_edges(pattern, cm) -> np.ndarray:
    """Excitation edges for the fixed-step integrators (none with a ramp: u is then continuous)."""
    if cm.sc[SC["ramp_rad"]] > 0 or cm.sc[SC["muscles_on"]] < 0.5:
        return np.zeros(0)
    return np.ascontiguousarray(pattern.edges_rad(), dtype=float)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def block_window(theta, edges, clamp):
    """Write into ``clamp`` the excitation edges (absolute crank angles) before and after ``theta``."""
    n_edges = edges.shape[0]
    if n_edges == 0:
        clamp[CLAMP_LO] = -np.inf
        clamp[CLAMP_HI] = np.inf
        return
    two_pi = 2.0 * math.pi
    base = two_pi * math.floor(theta / two_pi)
    tm = theta - base
    j = 0
    while j < n_edges and edges[j] <= tm + 1e-7:
        j += 1
    e_next = edges[j] if j < n_edges else edges[0] + two_pi
    e_prev = edges[j - 1] if j > 0 else edges[n_edges - 1] - two_pi
    clamp[CLAMP_LO] = base + e_prev
    clamp[CLAMP_HI] = base + e_next


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def state_status(res, y, wk):
    """STATUS_FAILED for an unclosable loop, a non-finite acceleration or a blow-up; else STATUS_OK."""
    z = wk[W_Z]
    vec = wk[W_VEC]
    if not res < 1e-9 or not math.isfinite(vec[VEC_QDD, 0] + vec[VEC_QDD, 1] + vec[VEC_QDD, 2]):
        return STATUS_FAILED
    if (abs(y[QD0]) > MAX_CRANK_SPEED_RAD_S or abs(y[QD0 + 1]) > MAX_PEDAL_SPEED_RAD_S
            or abs(y[QD0 + 2]) > MAX_PEDAL_SPEED_RAD_S):
        return STATUS_FAILED  # numerical blow-up: no rider pedals like this
    if abs(z[0, 2]) > MAX_ANKLE_ANGLE_RAD or abs(z[1, 2]) > MAX_ANKLE_ANGLE_RAD:
        return STATUS_FAILED  # the foot turned over the pedal
    return STATUS_OK


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def edge_step(h, theta, omega, alpha, clamp, n_edges):
    """The step: ``h``, shortened to end on the next excitation edge ``clamp[CLAMP_HI]`` if it comes within the step
    (predicted from the crank speed ``omega`` and acceleration ``alpha``).
    """
    if n_edges == 0:
        return h
    dth = clamp[CLAMP_HI] - theta
    if omega > 0.0 and omega * h + 0.5 * alpha * h * h > dth:
        disc = omega * omega + 2.0 * alpha * dth
        hs = 2.0 * dth / (omega + math.sqrt(disc)) if disc > 0.0 else dth / omega
        if hs > h:
            hs = h
        if hs < 1e-9:
            hs = 1e-9
        return hs
    return h


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def integrate_steps(y, stages, clamp, wk, exc, edges, h, theta_end, t_max, hist, full, rec_from, mdl):
    """The RK4 step loop of :func:`integrate` on preallocated state, stage and work arrays (updated in place).

    Compiled without numba's reference-counting runtime: nothing here allocates, so the array views and the
    array arguments of the right-hand side calls cost no atomic reference count updates. The three later
    stages share one call site of the right-hand side (one inlined copy to compile, not three).
    """
    n = y.shape[0]
    n_max = hist.shape[0]
    t = 0.0
    row = 0
    status = STATUS_OK
    n_edges = edges.shape[0]
    # runtime booleans, not literals: a literal True/False argument makes numba compile (and cache) a separate
    # specialisation of rhs_into, about 3 s each from an empty cache; this way the step loop reuses the one that
    # initial_state compiled
    yes = n_max > 0
    no = not yes
    f0 = stages[STAGE_K1]
    ytmp = stages[STAGE_Y]
    while True:
        block_window(y[Q_THETA], edges, clamp)
        res = rhs_into(y, f0, yes, exc, clamp, mdl, wk)
        status = state_status(res, y, wk)
        if status != STATUS_OK:
            break
        if y[Q_THETA] >= rec_from or y[Q_THETA] >= theta_end:
            res = kinematics_for_record(y, res, mdl, wk)
            record_row(hist[row], t, y, full, mdl, wk, res)
            row += 1
        if y[Q_THETA] >= theta_end:
            break
        if t >= t_max or row >= n_max:
            status = STATUS_STALLED
            break
        hs = edge_step(h, y[Q_THETA], y[QD0], wk[W_VEC][VEC_QDD, 0], clamp, n_edges)
        # classical RK4: stage s (1..3) evaluates at y + c_s hs k_s-1, c = (1/2, 1/2, 1)
        for s in range(1, 4):
            c = hs if s == 3 else 0.5 * hs
            prev = stages[STAGE_K1 + s - 1]
            for i in range(n):
                ytmp[i] = y[i] + c * prev[i]
            rhs_into(ytmp, stages[STAGE_K1 + s], no, exc, clamp, mdl, wk)
        k2 = stages[STAGE_K1 + 1]
        k3 = stages[STAGE_K1 + 2]
        k4 = stages[STAGE_K1 + 3]
        for i in range(n):
            y[i] += hs / 6.0 * (f0[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        project_onto_hard_stop(N_MUS, y, FIBER0, mdl[M_MP], mdl[M_CP])
        t += hs
    return row, status


def integrate(y0, exc, edges, h, theta_end, t_max, hist, full, rec_from, mdl):
    """Fixed-step RK4 integration from ``y0`` until the crank angle reaches ``theta_end``.

    Parameters
    ----------
    edges : ndarray, shape (k,)
        Sorted right-crank angles in [0, 2 pi) where an excitation jumps (:meth:`ExcitationPattern.edges_rad`).
        Steps are shortened to end on the next edge (predicted from the crank velocity and acceleration), and
        all stages of a step see the excitations of the block the step started in, so the discontinuities of
        u cost no accuracy.
    hist : ndarray, shape (n_max, n_cols)
        History rows (one per step start and one at the end).
    rec_from : float
        Record only steps whose crank angle is at least this (rad); ``-inf`` records every step.
    mdl : tuple
        The model bundle (:meth:`cyclecli.model.simulate.CompiledModel.bundle`).

    Returns
    -------
    (n_rows, status) : ints

    Notes
    -----
    The experimental integrators (ROS2, ETDRK4) live in :mod:`cyclecli.model.experimental` and are compiled
    only when selected, so the default path compiles one step loop with two right-hand side call sites. This
    function allocates (numpy) and calls the compiled step loop, which releases the GIL.
    """
    wk = new_work()
    initial_guesses(y0, mdl[M_GEO], mdl[M_TXT], mdl[M_TYT], wk[W_Z])
    n = y0.shape[0]
    y = np.array(y0, dtype=np.float64)
    stages = np.empty((N_STAGE_ROWS, n))  # rows STAGE_K1 .. STAGE_K1 + 3: k1 .. k4; STAGE_Y: stage state
    clamp = np.empty(2)
    return integrate_steps(y, stages, clamp, wk, exc, edges, h, theta_end, t_max, hist, full, rec_from, mdl)


def fixed_step(name):
    """``f(y0, exc, edges, h, theta_end, t_max, hist, full, rec_from, mdl) -> (rows, status)`` of a fixed-step
    method; the experimental ones are imported (and compiled) only here, when selected.
    """
    if name == "rk4":
        return integrate
    from cyclecli.model import experimental

    code = experimental.METHOD_CODES[name]

    def run(y0, exc, edges, h, *rest):
        return experimental.integrate(y0, exc, edges, code, h, *rest)

    return run


def run_radau(cm, y0, pattern, *, theta_end, t_max, full, ncol, rtol, atol):
    """Radau integration (scipy) on the exact geometry; history rows on a uniform 0.25 ms grid of the dense
    output. Returns ``(hist, status)``.
    """
    from scipy.integrate import solve_ivp

    f = RightHandSide(cm, pattern, y0=y0, exact=True)  # the reference integrator never uses the table
    failed = [False]

    def fun(t, y):
        dy = f(t, y)
        if not f.residual_m < 1e-9:
            failed[0] = True
        return dy

    def done(t, y):
        return y[Q_THETA] - theta_end

    done.terminal = True
    done.direction = 1
    sol = solve_ivp(fun, (0.0, t_max), y0, method="Radau", rtol=rtol, atol=atol, events=done, dense_output=True)
    if sol.status == 1 and sol.t_events[0].size:
        t_end = float(sol.t_events[0][0])
        status = STATUS_OK
    else:
        t_end = float(sol.t[-1])
        status = STATUS_FAILED if (sol.status < 0 or failed[0]) else STATUS_STALLED
    # record on a fine, uniform time grid from the dense output
    n = max(int(t_end / 2.5e-4) + 1, 2)
    ts = np.linspace(0.0, t_end, n)
    hist = np.empty((n, ncol))
    dy = np.empty(N_STATE)
    for i, t in enumerate(ts):
        y = np.ascontiguousarray(sol.sol(t))
        res = f.into(y, dy)
        record_row(hist[i], t, y, full, f.bundle, f.work, res)
    return hist, status
