r"""The bicycle-rider model as data: a TOML file loaded into frozen, typed tables.

:func:`load_model` reads ``cyclecli/model/data/neptune_hull_1998.toml`` (or a user's file with the same keys)
strictly (unknown keys and missing values are errors naming the file and key) into a
:class:`BicycleRiderModel`, which also carries the packed arrays that the compiled equations of motion use.

Choices where Neptune & Hull (1998) are silent (all named keys of the model file):

* Segment inertial parameters: Dempster (1955) fractions as tabulated by Winter (2009), applied to the model's
  own segment lengths for the paper's mean rider (1.79 m, 68.8 kg): thigh = hip centre to tibia origin at full
  extension, shank = tibia origin to ankle centre, foot = ankle centre to pedal spindle (the segment definitions
  of :mod:`cyclecli.inverse.anthropometry`, so that inverse dynamics of the model's motion uses the same
  bodies). NH98 used Whitsett/Dapena inertias, which were not available.
* Crank load: equivalent crank inertia and resistive torque about the crank centre (Fregly 1993, as NH98); the
  values of Fregly's thesis were not retrievable, so the inertia is the measured crank-equivalent inertia of a
  road bicycle on an ergometer in a medium gear (Duc et al. 2005: 84 +- 6.5 kg m^2) and the brake is a
  constant-power ergometer (225 W, NH98's condition); see :mod:`cyclecli.model.crankload`.
* Friction ``T(q, q')``: small viscous damping at hip, knee and ankle (0.1 N m s/rad each; at 9 rad/s this is
  under 1 N m, a few per cent of the joint moments) and at the crank bearing (0.005 N m s/rad, < 0.5 W).
* Seated fit (hip position, pelvis tilt, pedal spindle in the foot): chosen for the scaled Delp leg so that the
  knee stays within 35..121 deg flexion (see the model file comments).

References
----------
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341.
Fregly BJ (1993) The significance of crank load dynamics to steady-state pedaling biomechanics: an
experimental and computer modeling study. PhD thesis, Stanford University.
Duc S et al. (2005) Eur J Appl Physiol 95:260 (crank-equivalent inertia of a road bicycle on an ergometer).
Winter DA (2009) Biomechanics and Motor Control of Human Movement, 4th ed., Table 4.1. Wiley.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import Path

import numpy as np

from cyclecli.config import from_mapping, load_toml
from cyclecli.errors import UserInputError
from cyclecli.inverse.anthropometry import LegSegments, dempster_leg
from cyclecli.model.knee import KneeKinematics, tibia_origin_in_femur
from cyclecli.model.layout import N_GEO
from cyclecli.model.musculotendon.curves import CurveSet
from cyclecli.model.musculotendon.data import ParameterSet

DEFAULT_MODEL_FILE = Path(__file__).resolve().parent / "data" / "neptune_hull_1998.toml"
"""The shipped model file."""


class InertiaModel(enum.Enum):
    """How segment inertial parameters are obtained."""

    DEMPSTER = "dempster"


class KneeModel(enum.Enum):
    """Knee kinematics."""

    YAMAGUCHI_ZAJAC_1989 = "yamaguchi_zajac_1989"
    PIN = "pin"  # fixed tibia origin (the value at full extension): for tests and comparisons


class CrankLoadMode(enum.Enum):
    """Resistive torque law of the crank load (see :mod:`cyclecli.model.crankload`)."""

    CONSTANT_POWER = "constant_power"
    VISCOUS = "viscous"
    NONE = "none"


class Integrator(enum.Enum):
    """Time integrators of :func:`cyclecli.model.simulate.simulate`."""

    RK4 = "rk4"
    ETDRK4 = "etdrk4"
    ROS2 = "ros2"
    RADAU = "radau"


@dataclasses.dataclass(frozen=True)
class RiderTable:
    """Rider anthropometry."""

    height_m: float
    mass_kg: float
    geometry_scale: float


@dataclasses.dataclass(frozen=True)
class BicycleTable:
    """Bicycle geometry and the foot-pedal attachment."""

    crank_length_m: float
    hip_x_m: float
    hip_y_m: float
    pelvis_angle_deg: float
    pedal_spindle_in_foot_m: tuple[float, ...]
    pedal_to_foot_angle_deg: float
    pedal_mass_kg: float
    crank_arm_inertia_kgm2: float


@dataclasses.dataclass(frozen=True)
class SegmentsTable:
    """Segment inertial parameter source."""

    inertia_model: InertiaModel


@dataclasses.dataclass(frozen=True)
class KneeTable:
    """Knee kinematics choice."""

    kinematics: KneeModel


@dataclasses.dataclass(frozen=True)
class CrankLoadTable:
    """Crank load (Fregly 1993): equivalent inertia and resistive torque."""

    mode: CrankLoadMode
    target_power_W: float
    reference_cadence_rpm: float
    equivalent_inertia_kgm2: float
    min_cadence_rpm: float
    bearing_damping_Nms_per_rad: float


@dataclasses.dataclass(frozen=True)
class FrictionTable:
    """Viscous joint damping (the friction terms T of NH98 eq. 3)."""

    hip_damping_Nms_per_rad: float
    knee_damping_Nms_per_rad: float
    ankle_damping_Nms_per_rad: float


@dataclasses.dataclass(frozen=True)
class JointLimitsTable:
    """Passive joint stops: ``tau = k (limit - q)^2`` beyond a limit, pushing back into the range (N m).

    The loop of a leg is singular at full knee extension; without the passive structures that stop a real knee
    (ligaments, posterior capsule; cf. the passive joint moments of Davy & Audu 1987) strong extensor excitations
    drive the model there. Defaults: limit 15 deg, k = 5000 N m/rad^2 (38 N m at 5 deg past the limit, 150 N m at
    10 deg); k = 0 switches the stop off. The ankle (no structure of the loop stops the foot from turning over
    the pedal) has stops at -40 (plantarflexion) and +30 deg (dorsiflexion), the ends of its usual range and of
    the muscle-geometry fit.
    """

    knee_extension_limit_deg: float = 15.0
    knee_extension_stiffness_Nm_per_rad2: float = 5000.0
    ankle_plantarflexion_limit_deg: float = -40.0
    ankle_dorsiflexion_limit_deg: float = 30.0
    ankle_stiffness_Nm_per_rad2: float = 5000.0


@dataclasses.dataclass(frozen=True)
class ActivationTable:
    """Activation dynamics time constants (NH98 eq. 2)."""

    tau_act_s: float
    tau_deact_s: float


@dataclasses.dataclass(frozen=True)
class MusclesTable:
    """Where the musculotendon data live, and which of its parameter tables and curves the model uses.

    ``parameter_set`` (required: no code default, since the sets ride very differently and a silent fallback
    would hide which one a model file uses): ``neptune_hull_1998`` (NH98 Table 1 on one representative Delp
    muscle's path per actuator) or ``delp1990`` (Delp et al. 1990 lumped, for comparison);
    ``muscle_curves``: ``simm_schutte1993`` (SIMM's splines as in OpenSim's Schutte1993 muscle, the default) or
    ``thelen2003``. Curve constants (v_max, force-velocity, damping, knots) come from the data file.
    """

    file: str
    parameter_set: ParameterSet
    muscle_curves: CurveSet = CurveSet.SIMM_SCHUTTE1993


@dataclasses.dataclass(frozen=True)
class InitialStateTable:
    """Fixed initial state of a simulation."""

    crank_angle_deg: float
    cadence_rpm: float
    pedal_angle_mean_deg: float
    pedal_angle_amplitude_deg: float
    pedal_angle_phase_deg: float


@dataclasses.dataclass(frozen=True)
class IntegratorTable:
    """Integrator settings."""

    method: Integrator
    step_s: float
    radau_rtol: float
    radau_atol: float
    max_time_factor: float


@dataclasses.dataclass(frozen=True)
class ModelFile:
    """The tables of a model file, as read."""

    rider: RiderTable
    bicycle: BicycleTable
    segments: SegmentsTable
    knee: KneeTable
    crank_load: CrankLoadTable
    friction: FrictionTable
    activation: ActivationTable
    muscles: MusclesTable
    initial_state: InitialStateTable
    integrator: IntegratorTable
    joint_limits: JointLimitsTable = JointLimitsTable()


@dataclasses.dataclass(frozen=True, eq=False)
class BicycleRiderModel:
    """A loaded bicycle-rider model: the file's tables plus derived, packed arrays.

    Attributes
    ----------
    tables : ModelFile
        The validated contents of the model file.
    source : Path or None
        The model file.
    knee : KneeKinematics
        Knee translation splines (unscaled; the scale is applied in the kernels).
    segments : LegSegments
        Thigh, shank, foot inertial parameters (identical for both legs).
    geo : ndarray, shape (N_GEO,)
        Packed geometry of :mod:`cyclecli.model.kinematics`.
    com_local : ndarray, shape (3, 2)
        COM of femur, tibia, foot in their body frames (m).
    mass_kg, inertia_kgm2 : ndarray, shape (3,)
        Femur, tibia, foot.
    crank_inertia_kgm2 : float
        Crank arms + load-equivalent inertia + both pedal masses at the spindles.
    muscle_file : Path
        Resolved path of the musculotendon data.
    """

    tables: ModelFile
    source: Path | None
    knee: KneeKinematics
    segments: LegSegments
    geo: np.ndarray
    com_local: np.ndarray
    mass_kg: np.ndarray
    inertia_kgm2: np.ndarray
    crank_inertia_kgm2: float
    muscle_file: Path

    @property
    def crank_length_m(self) -> float:
        """Crank arm length."""
        return self.tables.bicycle.crank_length_m

    def muscle_set(self):
        """The musculotendon parameters the model rides (one leg): the ``[muscles] parameter_set`` table of its
        muscle data file, lengths scaled by ``[rider] geometry_scale``. The one reader of that choice
        (:func:`cyclecli.model.simulate.compile_model`, the OpenSim export).
        """
        from cyclecli.model.musculotendon.data import MuscleSet

        m = self.tables.muscles
        return MuscleSet.from_parameter_set(m.parameter_set, geometry_scale=self.tables.rider.geometry_scale,
                                            path=self.muscle_file)

    def with_bike_fit(self, *, hip_x_m: float | None = None, hip_y_m: float | None = None,
                      crank_length_m: float | None = None) -> "BicycleRiderModel":
        """A copy riding another bicycle fit: hip joint centre relative to the crank centre and crank length.

        None keeps the model file's value. The copy is validated like a loaded model (the leg must reach the
        pedal at bottom dead centre); the crank inertia follows the crank length (pedal masses at the spindles).
        See :mod:`cyclecli.model.bikefit` and docs/model.md.
        """
        b = self.tables.bicycle
        changes = {k: float(v) for k, v in (("hip_x_m", hip_x_m), ("hip_y_m", hip_y_m),
                                            ("crank_length_m", crank_length_m)) if v is not None}
        return self.replace(bicycle=dataclasses.replace(b, **changes))

    def with_conditions(self, *, cadence_rpm: float | None = None, power_W: float | None = None) -> "BicycleRiderModel":
        """A copy riding another cadence and brake power (:mod:`cyclecli.model.conditions`).

        ``power_W`` is the brake power of both legs (``[crank_load] target_power_W``); ``cadence_rpm`` sets the
        load's reference cadence and the initial cadence (the rider starts at the cadence it is to keep). None
        keeps the model file's value; equal values give an equal model.
        """
        t = self.tables
        load, init = {}, {}
        if power_W is not None:
            load["target_power_W"] = float(power_W)
        if cadence_rpm is not None:
            load["reference_cadence_rpm"] = float(cadence_rpm)
            init["cadence_rpm"] = float(cadence_rpm)
        return self.replace(crank_load=dataclasses.replace(t.crank_load, **load),
                            initial_state=dataclasses.replace(t.initial_state, **init))

    def replace(self, **changes) -> "BicycleRiderModel":
        """A copy with some tables replaced, e.g. ``model.replace(friction=FrictionTable(0, 0, 0))``."""
        return build_model(dataclasses.replace(self.tables, **changes), source=self.source,
                           muscle_file=self.muscle_file)


def load_model(path=None, /) -> BicycleRiderModel:
    """Load a model file (default: the shipped Neptune & Hull 1998 model).

    Parameters
    ----------
    path : path-like, optional
        A TOML model file with the keys of ``cyclecli/model/data/neptune_hull_1998.toml``.

    Returns
    -------
    BicycleRiderModel

    Raises
    ------
    UserInputError
        Missing file, TOML syntax error, unknown or missing key, wrong type or implausible value.
    """
    path = DEFAULT_MODEL_FILE if path is None else Path(path)
    raw = load_toml(path)
    if isinstance(raw.get("muscles"), dict) and "parameter_set" not in raw["muscles"]:
        raise UserInputError("missing required key: name the musculotendon parameter table, one of "
                             f"{', '.join(repr(p.value) for p in ParameterSet)} (there is no default)",
                             path=path, key="muscles.parameter_set")
    tables = from_mapping(ModelFile, raw, source=path)
    muscle_file = Path(tables.muscles.file)
    if not muscle_file.is_absolute():
        # relative to the model file; a user's copy of the model file may name the shipped data file
        beside = path.resolve().parent / muscle_file
        shipped = DEFAULT_MODEL_FILE.parent / muscle_file
        muscle_file = beside if beside.exists() or not shipped.exists() else shipped
    if not muscle_file.exists():
        raise UserInputError(f"muscle data file {muscle_file} not found", path=path, key="muscles.file")
    return build_model(tables, source=path, muscle_file=muscle_file)


def _check(cond, path, key, msg):
    if not cond:
        raise UserInputError(msg, path=path, key=key)


def build_model(tables: ModelFile, /, *, source=None, muscle_file=None) -> BicycleRiderModel:
    """Validate the tables and derive the packed arrays (see :func:`load_model`)."""
    r, b, c = tables.rider, tables.bicycle, tables.crank_load
    _check(r.mass_kg > 0, source, "rider.mass_kg", "expected a positive mass in kg")
    _check(0.5 < r.geometry_scale < 1.5, source, "rider.geometry_scale", "expected a scale near 1 (0.5..1.5)")
    _check(0.1 <= b.crank_length_m <= 0.25, source, "bicycle.crank_length_m", "expected 0.10..0.25 m")
    _check(len(b.pedal_spindle_in_foot_m) == 2, source, "bicycle.pedal_spindle_in_foot_m",
           "expected two numbers [x, y] in m")
    _check(b.pedal_mass_kg >= 0 and b.crank_arm_inertia_kgm2 >= 0, source, "bicycle",
           "pedal_mass_kg and crank_arm_inertia_kgm2 must be >= 0")
    _check(c.equivalent_inertia_kgm2 >= 0, source, "crank_load.equivalent_inertia_kgm2", "expected >= 0")
    _check(c.target_power_W >= 0 and c.reference_cadence_rpm > 0 and c.min_cadence_rpm > 0, source,
           "crank_load", "expected target_power_W >= 0 and positive cadences")
    f = tables.friction
    _check(min(f.hip_damping_Nms_per_rad, f.knee_damping_Nms_per_rad, f.ankle_damping_Nms_per_rad,
               c.bearing_damping_Nms_per_rad) >= 0, source, "friction", "damping coefficients must be >= 0")
    jl = tables.joint_limits
    _check(jl.knee_extension_stiffness_Nm_per_rad2 >= 0 and 0 <= jl.knee_extension_limit_deg < 60
           and jl.ankle_stiffness_Nm_per_rad2 >= 0
           and -80 < jl.ankle_plantarflexion_limit_deg < jl.ankle_dorsiflexion_limit_deg < 80, source,
           "joint_limits", "expected stiffnesses >= 0, a knee limit in [0, 60) deg, ankle limits -80 < min < max < 80")
    a = tables.activation
    _check(a.tau_act_s > 0 and a.tau_deact_s > 0, source, "activation", "time constants must be > 0")
    it = tables.integrator
    _check(0 < it.step_s <= 0.01, source, "integrator.step_s", "expected a step in (0, 0.01] s")
    _check(it.max_time_factor > 1, source, "integrator.max_time_factor", "expected > 1")
    _check(tables.initial_state.cadence_rpm > 0, source, "initial_state.cadence_rpm", "expected > 0 rpm")

    s = r.geometry_scale
    if tables.knee.kinematics is KneeModel.YAMAGUCHI_ZAJAC_1989:
        knee = KneeKinematics.delp_1990()
    else:
        d = KneeKinematics.delp_1990()
        tx0, ty0 = (float(v) for v in d.tibia_origin(0.0, scale=1.0)[:2])
        from cyclecli.model.splines import simm_spline_table

        knee = KneeKinematics(tx_table=simm_spline_table([-1.0, 1.0], [tx0, tx0]),
                              ty_table=simm_spline_table([-1.0, 1.0], [ty0, ty0]))
    tibia_length = 0.43 * s  # ankle_r location in the tibia frame (Delp 1990 / gait2392), scaled
    sx, sy = (float(v) for v in b.pedal_spindle_in_foot_m)
    geo = np.zeros(N_GEO)
    geo[:] = (b.hip_x_m, b.hip_y_m, math.radians(b.pelvis_angle_deg), b.crank_length_m, tibia_length, sx, sy,
              math.radians(b.pedal_to_foot_angle_deg), s)
    # reach check: the leg must be able to reach the pedal over the whole cycle
    tx0, ty0, *_ = tibia_origin_in_femur(knee.tx_table, knee.ty_table, 0.0, s)
    thigh_length = math.hypot(tx0, ty0)
    foot_length = math.hypot(sx, sy)
    reach = thigh_length + tibia_length + foot_length
    hip_dist = math.hypot(b.hip_x_m, b.hip_y_m)
    _check(hip_dist + b.crank_length_m < reach, source, "bicycle.hip_x_m",
           f"hip is {hip_dist:.3f} m from the crank centre: the leg ({reach:.3f} m) cannot reach the pedal at BDC")

    segs = dempster_leg(body_mass_kg=r.mass_kg, thigh_length_m=thigh_length, shank_length_m=tibia_length,
                        foot_length_m=foot_length)
    # COMs along the proximal->distal lines, in the body frames
    fc = segs.thigh.com_from_proximal_m / thigh_length
    tc = segs.shank.com_from_proximal_m / tibia_length
    pc = segs.foot.com_from_proximal_m / foot_length
    com_local = np.array([[fc * tx0, fc * ty0], [0.0, -tc * tibia_length], [pc * sx, pc * sy]])
    mass = np.array([segs.thigh.mass_kg, segs.shank.mass_kg, segs.foot.mass_kg])
    inertia = np.array([segs.thigh.inertia_about_com_kgm2, segs.shank.inertia_about_com_kgm2,
                        segs.foot.inertia_about_com_kgm2])
    crank_inertia = (b.crank_arm_inertia_kgm2 + c.equivalent_inertia_kgm2
                     + 2.0 * b.pedal_mass_kg * b.crank_length_m ** 2)
    if muscle_file is None:
        muscle_file = DEFAULT_MODEL_FILE.parent / tables.muscles.file
    return BicycleRiderModel(tables=tables, source=None if source is None else Path(source), knee=knee,
                             segments=segs, geo=geo, com_local=com_local, mass_kg=mass, inertia_kgm2=inertia,
                             crank_inertia_kgm2=float(crank_inertia), muscle_file=Path(muscle_file))
