r"""Forward simulation of the bicycle-rider model: the Python API (`compile_model`, `initial_state`, `simulate`,
`warm_up`).

The hot path is split by job:

* :mod:`cyclecli.model.layout`: the state vector (:class:`~cyclecli.model.layout.StateLayout`, 66 entries), the
  packed scalar, geometry and table vectors, the record columns and the 27-parameter vector, each defined once;
* :mod:`cyclecli.model.rhs`: the compiled right-hand side over two bundles of arrays (the model bundle
  :meth:`CompiledModel.bundle` and the work bundle), and its public form
  :class:`~cyclecli.model.rhs.RightHandSide`;
* :mod:`cyclecli.model.integrate`: the RK4 step loop, its excitation-edge handling, and the Radau reference;
* :mod:`cyclecli.model.record`: history rows, resampling of the last revolution, derived summaries;
* :mod:`cyclecli.model.batch`: :func:`~cyclecli.model.batch.simulate_batch` (the optimiser's entry point);
* :mod:`cyclecli.model.experimental`: ETDRK4 and ROS2, imported and compiled only when selected.

Integrators (:class:`cyclecli.model.model.Integrator`):

* ``rk4`` (default): classical fixed-step Runge-Kutta at 1 ms. Each step is shortened to end on the next
  excitation edge, all its stages see the block it started in (u evaluated mid-block, never on an edge), and a
  fibre that crossed its hard stop is projected back onto it, so the jumps of the block excitations cost no
  accuracy. Measured (``bench/integrator_accuracy.py``) against Radau (rtol 1e-8): 0.01 % of each tracked
  quantity's RMS at 1 ms on the test and example patterns, at most 0.44 % over 17 random patterns around the
  example; the error falls 4.6-16 fold per halving of the step. The fibres are stiff (``d l_M'/d l_M`` down to
  -2200 1/s), which caps RK4 at about 1.25 ms (stability) and makes 1.5 ms inaccurate (up to 4.8 %).
* ``etdrk4``, ``ros2`` (experimental, :mod:`cyclecli.model.experimental`, compiled only when selected):
  exponential time differencing RK4 (no better than RK4 at 1 ms, up to 7.9 % at 2 ms) and the linearly implicit
  Rosenbrock ROS2 (stable at large steps, 5 % error at 1 ms).
* ``radau``: scipy ``solve_ivp(method="Radau")`` at tight tolerance on the same compiled right-hand side: the
  reference integrator.

References
----------
Cox SM, Matthews PC (2002) Exponential time differencing for stiff systems. J Comput Phys 176:430-455.
Verwer JG, Spee EJ, Blom JG, Hundsdorfer W (1999) A second-order Rosenbrock method applied to photochemical
dispersion problems. SIAM J Sci Comput 20:1456-1480.
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from cyclecli.conventions import GRAVITY_M_S2
from cyclecli.model.crankload import MODE_CODES, rpm_to_rad_s
from cyclecli.model.excitation import ExcitationPattern, excitations_at, muscle_group_index
from cyclecli.model.integrate import (
    STATUS_NAMES,
    STATUS_OK,
    STATUS_STALLED,
    excitation_edges,
    fixed_step,
    integrate_steps,
    run_radau,
)
from cyclecli.model.layout import (
    EXC_MAGNITUDE,
    EXC_OFFSET,
    EXC_ONSET,
    MUS_BLOCKS,
    MUS_LMT,
    MUS_VMT,
    N_MUS,
    N_MUS_LEG,
    N_SC,
    N_STATE,
    NREC_CORE,
    NREC_FULL,
    PEDAL_Q,
    Q_THETA,
    QD0,
    REC_CORE,
    REC_T,
    REC_Y,
    SC,
    StateLayout,
)
from cyclecli.model.musclegeometry import horner_codes, load_muscle_geometry
from cyclecli.model.musculotendon.data import model_curve_parameters
from cyclecli.model.musculotendon.equilibrium import equilibrium_fiber_lengths
from cyclecli.model.musculotendon.parameters import MP_OPTIMAL_FIBER_LENGTH, muscle_table_from_set
from cyclecli.model.record import TRACKED_KEYS, last_revolution, per_revolution
from cyclecli.model.rhs import NO_GRID, NO_TABLE, W_MUS, RightHandSide, exc_array
from cyclecli.model.tabulation import DEFAULT_GRID, Geometry, build_leg_table

logger = logging.getLogger(__name__)

__all__ = ["TRACKED_KEYS", "CompiledModel", "SimulationResult", "StateLayout", "compile_model", "hot_path_cached",
           "initial_state", "pack_scalars", "simulate", "warm_up"]


@dataclasses.dataclass(frozen=True, eq=False)
class CompiledModel:
    """All arrays the compiled right-hand side reads (built once per model by :func:`compile_model`).

    Attributes
    ----------
    geo, tx_table, ty_table, com_local, mass, inertia : ndarray
        Skeleton (see :mod:`cyclecli.model.dynamics`).
    sc : ndarray
        Scalar parameters (layout ``SC``).
    exponents, coefficients : ndarray
        Musculotendon length polynomials.
    horner_codes : ndarray of int8
        :func:`~cyclecli.model.musclegeometry.horner_codes` of the exponents (what the hot path reads).
    muscle_params : ndarray, shape (30, 4)
        Packed Hill parameters of both legs, derived from ``muscles`` when the object is made (not an argument:
        :meth:`with_muscles` or ``dataclasses.replace(cm, muscles=...)`` re-derive it, and
        ``dataclasses.replace(cm, muscle_params=...)`` is refused, so the two views cannot disagree).
    curve_params : ndarray
        Packed Hill curve constants (:func:`~cyclecli.model.musculotendon.data.model_curve_parameters`, with
        ``hill_curves``).
    group_index : ndarray of int64, shape (15,)
        Excitation group of each muscle.
    table_nodes, table_grid : ndarray
        Tabulated leg geometry (:class:`~cyclecli.model.tabulation.LegTable`); empty arrays for the exact path.
    geometry : Geometry
        How the right-hand side evaluates the leg geometry.
    muscles : MuscleSet or None
        The one source of the musculotendon parameters (one leg; None with the muscles off).
    model : BicycleRiderModel
    hill_curves : HillCurves
        The one source of the curves packed in ``curve_params`` (also read by the fibre power of
        :mod:`cyclecli.model.work`).
    """

    geo: np.ndarray
    tx_table: np.ndarray
    ty_table: np.ndarray
    com_local: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    sc: np.ndarray
    exponents: np.ndarray
    coefficients: np.ndarray
    horner_codes: np.ndarray
    curve_params: np.ndarray
    group_index: np.ndarray
    table_nodes: np.ndarray
    table_grid: np.ndarray
    geometry: Geometry
    muscles: object
    model: object
    hill_curves: object
    muscle_params: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "muscle_params", packed_muscle_params(self.muscles))

    def with_muscles(self, muscles, /) -> "CompiledModel":
        """A copy simulating the muscle set ``muscles`` (same geometry, curves and skeleton); its packed
        parameters are re-derived from it.
        """
        return dataclasses.replace(self, muscles=muscles)

    def with_peak_force_scale(self, factor: float, /) -> "CompiledModel":
        """A copy with every actuator's peak isometric force times ``factor`` (NH98's sensitivity analysis,
        all forces scaled together): the muscle set is scaled and the packed table re-derived from it.
        """
        from cyclecli.model.musculotendon.data import readonly_array

        m = self.muscles
        if m is None:
            raise ValueError("a model with the muscles off has no peak forces to scale")
        return self.with_muscles(dataclasses.replace(
            m, peak_isometric_force_N=readonly_array(np.asarray(m.peak_isometric_force_N) * float(factor))))

    def bundle(self, *, exact=False):
        """The model bundle of the compiled functions (:mod:`cyclecli.model.rhs`; the Horner codes in place of
        the exponents); with ``exact`` the empty table, so that the right-hand side uses the exact geometry.

        Returns
        -------
        tuple of ndarray
            ``(geo, tx_table, ty_table, com_local, mass, inertia, sc, horner_codes, coefficients,
            muscle_params, curve_params, group_index, table_nodes, table_grid)``.
        """
        tab = (NO_TABLE, NO_GRID) if exact else (self.table_nodes, self.table_grid)
        return (self.geo, self.tx_table, self.ty_table, self.com_local, self.mass, self.inertia, self.sc,
                self.horner_codes, self.coefficients, self.muscle_params, self.curve_params, self.group_index, *tab)


_COMPILED_CACHE: dict = {}


def packed_muscle_params(muscles, /) -> np.ndarray:
    """The (30, 4) Hill-parameter table of the hot path from a one-leg muscle set (right leg rows first, then
    the same rows for the left), Fortran order so that each column is contiguous (the muscle loop vectorises);
    ``None`` (muscles off) gives a table of ones that no kernel reads.
    """
    mp = np.ones((2 * N_MUS_LEG, 4)) if muscles is None else muscle_table_from_set(muscles)
    return np.asfortranarray(np.ascontiguousarray(mp))


def pack_scalars(model, /, *, muscles_on, gravity_m_s2, ramp_deg) -> np.ndarray:
    """The scalar parameter vector ``sc`` of the compiled model (layout :data:`cyclecli.model.layout.SC_FIELDS`).

    Parameters
    ----------
    model : BicycleRiderModel
    muscles_on : bool
    gravity_m_s2 : float
    ramp_deg : float
        As :func:`compile_model`.

    Returns
    -------
    ndarray, shape (N_SC,)
        Crank inertia, gravity, joint damping, crank load, activation time constants (NH98 eq. 2), muscle switch,
        geometry scale, excitation ramp, joint springs (zero) and joint stops, in SI units.
    """
    t = model.tables
    sc = np.zeros(N_SC)
    c, f = t.crank_load, t.friction
    sc[SC["crank_inertia"]] = model.crank_inertia_kgm2
    sc[SC["gravity"]] = gravity_m_s2
    sc[SC["damp_hip"]] = f.hip_damping_Nms_per_rad
    sc[SC["damp_knee"]] = f.knee_damping_Nms_per_rad
    sc[SC["damp_ankle"]] = f.ankle_damping_Nms_per_rad
    sc[SC["bearing"]] = c.bearing_damping_Nms_per_rad
    sc[SC["load_mode"]] = MODE_CODES[c.mode.value]
    sc[SC["power"]] = c.target_power_W
    sc[SC["omega_ref"]] = rpm_to_rad_s(c.reference_cadence_rpm)
    sc[SC["omega_min"]] = rpm_to_rad_s(c.min_cadence_rpm)
    sc[SC["tau_act"]] = t.activation.tau_act_s
    sc[SC["tau_deact"]] = t.activation.tau_deact_s
    sc[SC["muscles_on"]] = 1.0 if muscles_on else 0.0
    sc[SC["scale"]] = t.rider.geometry_scale
    sc[SC["ramp_rad"]] = math.radians(ramp_deg)
    jl = t.joint_limits
    sc[SC["knee_ext_limit"]] = math.radians(jl.knee_extension_limit_deg)
    sc[SC["knee_ext_k"]] = jl.knee_extension_stiffness_Nm_per_rad2
    sc[SC["ankle_min"]] = math.radians(jl.ankle_plantarflexion_limit_deg)
    sc[SC["ankle_max"]] = math.radians(jl.ankle_dorsiflexion_limit_deg)
    sc[SC["ankle_k"]] = jl.ankle_stiffness_Nm_per_rad2
    return sc


def compile_model(model, /, *, muscles_on=True, gravity_m_s2=GRAVITY_M_S2, ramp_deg=0.0,
                  geometry=Geometry.TABULATED, table_grid=DEFAULT_GRID) -> CompiledModel:
    """Pack a :class:`~cyclecli.model.model.BicycleRiderModel` into the arrays of the compiled hot path.

    Parameters
    ----------
    model : BicycleRiderModel
    muscles_on : bool
        False switches all musculotendon forces off (passive mechanics tests).
    gravity_m_s2 : float
        Gravitational acceleration (0 for gravity-free tests).
    ramp_deg : float
        Width of the excitation edge ramp (deg); 0 = sharp blocks as in NH98.
    geometry : Geometry
        ``TABULATED`` (default): the leg geometry is tabulated once here (:mod:`~cyclecli.model.tabulation`)
        and interpolated in the right-hand side; ``EXACT``: loop closure and polynomials at every evaluation.
    table_grid : TableGrid
        Grid of the table.
    """
    geometry = Geometry(geometry)
    key = (id(model), muscles_on, gravity_m_s2, ramp_deg, geometry, table_grid)
    hit = _COMPILED_CACHE.get(key)
    if hit is not None and hit.model is model:
        return hit
    t = model.tables
    if muscles_on:
        muscles = model.muscle_set()
        mgeo = load_muscle_geometry(model.muscle_file)
        exponents, coefficients = mgeo.exponents, mgeo.coefficients
        groups = muscles.groups
    else:  # passive mechanics: no muscle data needed
        muscles = None
        exponents = np.full((N_MUS_LEG, 1, 3), -1, dtype=np.int64)
        coefficients = np.zeros((N_MUS_LEG, 1))
        from cyclecli.conventions import MUSCLE_GROUPS as groups
    # curve constants from the model data and config (not the literature defaults): a changed v_max, damping or
    # curve knot in the data file changes the simulation
    hill_curves, curves = model_curve_parameters(model.muscle_file, curve_set=t.muscles.muscle_curves,
                                                 muscles_on=muscles_on)
    sc = pack_scalars(model, muscles_on=muscles_on, gravity_m_s2=gravity_m_s2, ramp_deg=ramp_deg)
    hcodes = horner_codes(np.ascontiguousarray(exponents))
    coefficients = np.ascontiguousarray(coefficients)
    nodes, grid = NO_TABLE, NO_GRID
    if geometry is Geometry.TABULATED:
        try:
            table = build_leg_table((model.geo, model.knee.tx_table, model.knee.ty_table, model.com_local,
                                     model.mass_kg, model.inertia_kgm2, sc, hcodes, coefficients), grid=table_grid)
            nodes, grid = table.nodes, table.grid
        except ValueError as exc:  # a rider whose leg cannot reach over the table's range: exact geometry
            logger.warning("leg geometry not tabulated (%s); using the exact routines", exc)
            geometry = Geometry.EXACT
    cm = CompiledModel(geo=model.geo, tx_table=model.knee.tx_table, ty_table=model.knee.ty_table,
                       com_local=model.com_local, mass=model.mass_kg, inertia=model.inertia_kgm2, sc=sc,
                       exponents=np.ascontiguousarray(exponents), coefficients=coefficients, horner_codes=hcodes,
                       curve_params=curves, group_index=muscle_group_index(groups), table_nodes=nodes,
                       table_grid=grid, geometry=geometry, muscles=muscles, model=model, hill_curves=hill_curves)
    if len(_COMPILED_CACHE) > 16:
        _COMPILED_CACHE.clear()
    _COMPILED_CACHE[key] = cm
    return cm



def initial_state(model, pattern, /, *, compiled=None, crank_angle_deg=None, cadence_rpm=None,
                  pedal_angle_offset_deg=0.0, activation=None) -> np.ndarray:
    """The fixed initial state: crank angle and cadence of the model file, pedal angles and rates on the nominal
    pedal-angle profile, activations equal to the excitations at the start (or ``activation``), and fibre
    lengths at equilibrium with the musculotendon lengths and velocities (muscle engineer's
    :func:`~cyclecli.model.musculotendon.equilibrium.equilibrium_fiber_lengths`).

    Parameters
    ----------
    model : BicycleRiderModel
    pattern : ExcitationPattern
    compiled : CompiledModel, optional
    crank_angle_deg, cadence_rpm : float, optional
        Override the model file's initial crank angle and cadence.
    pedal_angle_offset_deg : float
        Added to both initial pedal angles (for tests of independence from the initial state).
    activation : float or array_like, optional
        Initial activations instead of the excitations at the start.

    Returns
    -------
    ndarray, shape (66,)
    """
    cm = compiled if compiled is not None else compile_model(model)
    s = model.tables.initial_state
    th0 = math.radians(s.crank_angle_deg if crank_angle_deg is None else crank_angle_deg)
    w0 = rpm_to_rad_s(s.cadence_rpm if cadence_rpm is None else cadence_rpm)
    y = np.zeros(N_STATE)
    y[Q_THETA] = th0
    y[QD0] = w0
    mean, amp, ph = (math.radians(v) for v in (s.pedal_angle_mean_deg + pedal_angle_offset_deg,
                                               s.pedal_angle_amplitude_deg, s.pedal_angle_phase_deg))
    for ip, th in ((PEDAL_Q[0], th0), (PEDAL_Q[1], th0 + math.pi)):
        y[ip] = mean + amp * math.cos(th - ph)
        y[QD0 + ip] = -amp * math.sin(th - ph) * w0
    exc = exc_array(pattern)
    u = np.zeros(N_MUS)
    excitations_at(th0, exc[EXC_ONSET], exc[EXC_OFFSET], exc[EXC_MAGNITUDE], cm.group_index, u,
                   cm.sc[SC["ramp_rad"]])
    a = u.copy() if activation is None else np.broadcast_to(np.asarray(activation, dtype=float), (N_MUS,)).copy()
    y[StateLayout.activation] = a
    # musculotendon lengths and velocities at the initial posture
    f = RightHandSide(cm, pattern, y0=y)
    dy = np.zeros(N_STATE)
    y[StateLayout.fiber_length] = cm.muscle_params[:, MP_OPTIMAL_FIBER_LENGTH]  # placeholder for the kinematics pass
    f.into(y, dy)
    mus = f.work[W_MUS]
    lmt, vmt = mus[MUS_LMT].copy(), mus[MUS_VMT].copy()
    y[StateLayout.fiber_length] = equilibrium_fiber_lengths(lmt, a, muscle_params=cm.muscle_params,
                                                            curve_params=cm.curve_params, vmt_m_s=vmt)
    return y



@dataclasses.dataclass(frozen=True, eq=False)
class SimulationResult:
    """Result of :func:`simulate`.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
        Times of the history rows.
    state : ndarray, shape (n, 66)
        State history (layout :class:`StateLayout`); angles in rad.
    history : dict of str -> ndarray
        Per-row outputs: the core columns ``REC_CORE`` and muscle blocks (n, 30) ``force_N``,
        ``fiber_length_m``, ``fiber_velocity_m_s``, ``activation``, ``excitation``, ``mt_length_m``,
        ``mt_velocity_m_s``.
    last_revolution : dict of str -> ndarray
        On the crank-angle grid ``crank_angle_deg`` (0..356.4 for 100 points): the seven tracked quantities
        (``pedal_force_x_N``, ``pedal_force_y_N``, ``pedal_angle_deg``, ``crank_torque_Nm``,
        ``ankle_moment_Nm``, ``knee_moment_Nm``, ``hip_moment_Nm``; right leg), joint angles, muscle arrays
        (n_grid, 30): ``muscle_force_N``, ``fiber_length_m``, ``fiber_velocity_m_s``, ``activation``,
        ``excitation``, ``muscle_power_W`` (musculotendon power, positive when generating), ``fiber_power_W``
        (fibre power -F_M v_M, :mod:`cyclecli.model.work`); ``positive_work_J``, ``negative_work_J`` (30,): fibre
        work over the last revolution (:func:`cyclecli.model.work.muscle_work_J` of the grid, periodic).
    cadence_rpm_per_revolution, mean_power_W_per_revolution : ndarray, shape (revolutions,)
        Mean cadence and mean crank power (both pedals' crank torques times crank speed) of each revolution.
    status : str
        ``"ok"``, ``"stalled"`` (time cap reached) or ``"failed"`` (loop not closable or non-finite state).
    wall_time_s : float
    """

    time_s: np.ndarray
    state: np.ndarray
    history: dict
    last_revolution: dict
    cadence_rpm_per_revolution: np.ndarray
    mean_power_W_per_revolution: np.ndarray
    status: str
    wall_time_s: float

    @property
    def ok(self) -> bool:
        """True when the requested revolutions were completed."""
        return self.status == "ok"



def method_name(model, integrator):
    """The integrator's name (``integrator`` or the model file's); ValueError if unknown."""
    name = model.tables.integrator.method.value if integrator is None else str(getattr(integrator, "value",
                                                                                       integrator))
    if name not in ("ros2", "rk4", "etdrk4", "radau"):
        raise ValueError(f"unknown integrator {name!r}; expected etdrk4, rk4, ros2 or radau")
    return name



def _run(cm, y0, pattern, *, revolutions, integrator, step_s, full, rtol=None, atol=None):
    """Integrate; returns (history array, status code)."""
    model = cm.model
    it = model.tables.integrator
    h = it.step_s if step_s is None else float(step_s)
    theta_end = y0[Q_THETA] + 2.0 * math.pi * revolutions
    omega0 = max(y0[QD0], 1e-3)
    t_max = it.max_time_factor * 2.0 * math.pi * revolutions / omega0
    ncol = NREC_FULL if full else NREC_CORE
    if integrator == "radau":
        return run_radau(cm, y0, pattern, theta_end=theta_end, t_max=t_max, full=full, ncol=ncol,
                          rtol=it.radau_rtol if rtol is None else rtol, atol=it.radau_atol if atol is None else atol)
    n_max = int(t_max / h) + 3
    hist = np.empty((n_max, ncol))
    n, status = fixed_step(integrator)(y0, exc_array(pattern), excitation_edges(pattern, cm), h, theta_end, t_max,
                                       hist, full, -np.inf, cm.bundle())
    return hist[:n], status



def simulate(model, pattern, /, *, revolutions=4, n_grid=100, integrator=None, step_s=None, initial=None,
             compiled=None, rtol=None, atol=None, geometry=Geometry.TABULATED) -> SimulationResult:
    """Simulate the model driven by a block excitation pattern for a number of crank revolutions.

    Parameters
    ----------
    model : BicycleRiderModel
    pattern : ExcitationPattern or array_like, shape (27,)
        Excitations (right leg; left leg shifted by 180 deg) or the optimiser's parameter vector.
    revolutions : int
        Crank revolutions to simulate (the last one is reported on the crank-angle grid).
    n_grid : int
        Samples of the last revolution (100: 0, 3.6, ..., 356.4 deg).
    integrator : {"ros2", "rk4", "radau"}, optional
        Default: the model file's ``integrator.method``.
    step_s : float, optional
        Fixed step of ros2/rk4 (default: the model file's).
    initial : ndarray, shape (66,), optional
        Initial state (default :func:`initial_state`).
    compiled : CompiledModel, optional
        Reuse packed arrays (e.g. muscles off).
    rtol, atol : float, optional
        Radau tolerances (default: the model file's).
    geometry : Geometry
        Tabulated (default) or exact leg geometry in the fixed-step integrators (ignored with ``compiled``;
        Radau always uses the exact geometry).

    Returns
    -------
    SimulationResult
    """
    t0 = time.perf_counter()
    note_first_compile()
    if not isinstance(pattern, ExcitationPattern):
        pattern = ExcitationPattern.from_vector(np.asarray(pattern, dtype=float))
    cm = compiled if compiled is not None else compile_model(model, geometry=geometry)
    name = method_name(model, integrator)
    y0 = initial_state(model, pattern, compiled=cm) if initial is None else np.asarray(initial, dtype=float)
    hist, status = _run(cm, y0, pattern, revolutions=revolutions, integrator=name, step_s=step_s, full=True,
                        rtol=rtol, atol=atol)
    history = {k: hist[:, i].copy() for i, k in enumerate(REC_CORE)}
    for b, block in enumerate(MUS_BLOCKS):
        unit = {"force": "_N", "fiber_length": "_m", "fiber_velocity": "_m_s", "mt_length": "_m",
                "mt_velocity": "_m_s"}.get(block, "")
        history[block + unit] = hist[:, NREC_CORE + b * N_MUS:NREC_CORE + (b + 1) * N_MUS].copy()
    state = np.zeros((hist.shape[0], N_STATE))
    state[:, StateLayout.q.start:StateLayout.qd.stop] = hist[:, REC_Y:REC_Y + 6]
    state[:, StateLayout.fiber_length] = history["fiber_length_m"]
    state[:, StateLayout.activation] = history["activation"]
    theta = hist[:, REC_Y]
    cad, powr = per_revolution(hist, y0[Q_THETA], revolutions, crank_length_m=model.crank_length_m)
    last = {}
    if status == STATUS_OK:
        last = last_revolution(cm, hist, y0[Q_THETA] + 2 * math.pi * (revolutions - 1), n_grid=n_grid)
        if last is None:
            status, last = STATUS_STALLED, {}
    elif theta.size:
        logger.warning("simulation %s after %.3f s at crank angle %.1f deg", STATUS_NAMES[status], hist[-1, REC_T],
                       math.degrees(theta[-1]))
    return SimulationResult(time_s=hist[:, REC_T].copy(), state=state, history=history, last_revolution=last,
                            cadence_rpm_per_revolution=cad, mean_power_W_per_revolution=powr,
                            status=STATUS_NAMES[status], wall_time_s=time.perf_counter() - t0)


def hot_path_cached():
    """Whether numba's on-disk cache holds the compiled step loop (True / False; None if it cannot tell).

    Reads the index file of the cache of :func:`~cyclecli.model.integrate.integrate_steps` (numba's private
    ``_cache`` API, guarded): an empty or stale index means the first simulation compiles the model.
    """
    try:
        return bool(integrate_steps._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals may change; then we simply do not know
        return None


def warm_up(model, /) -> float:
    """Compile (or load from numba's cache) everything a default ``simulate`` and ``simulate_batch`` run uses.

    Parameters
    ----------
    model : BicycleRiderModel

    Returns
    -------
    float
        Wall time (s).
    """
    from cyclecli.model.batch import simulate_batch  # batch builds on this module

    t0 = time.perf_counter()
    pattern = ExcitationPattern.silent()
    simulate(model, pattern, revolutions=1)
    simulate_batch(model, pattern.to_vector()[None, :], revolutions=1)
    return time.perf_counter() - t0


def note_first_compile():
    """Warn once per process when numba's cache does not hold the step loop (the next run compiles it)."""
    if hot_path_cached() is False:
        logger.warning("compiling the model (first run only; about 30 s on an idle 2-core machine, "
                       "`cyclecli warmup` does it ahead)...")

