r"""OpenSim files: the rider's legs as an ``.osim`` model and results as ``.sto`` / ``.mot`` storage files.

What the model file holds (``leg_model_xml``), built from the loaded cyclecli model (:class:`MuscleGeometry`
and :class:`MuscleSet` read from the model's muscle data file, the model's ``rider.geometry_scale``), so another
parameter set or curve family in the data file is exported as it is:

* bodies ``pelvis`` (welded to ground), per side ``femur``, ``tibia``, ``talus``, ``calcn``, ``toes`` with the
  gait2392 (Delp et al. 1990) joint geometry, uniformly scaled like cyclecli's leg;
* ``hip_<s>``: pin about z, coordinate ``hip_flexion_<s>`` (+ flexion);
  ``knee_<s>``: the Delp knee as a ``CustomJoint`` (rotation about z by ``knee_angle_<s>``, negative in flexion,
  and the tibia-origin translations ``tx``, ``ty`` as SIMM splines of ``knee_angle_<s>``, as gait2392);
  ``ankle_<s>``: a rotation about **z** (cyclecli's ``sag3d`` leg: the oblique Delp ankle axis replaced by z,
  :mod:`cyclecli.model.paths`), coordinate ``ankle_angle_<s>`` (+ dorsiflexion); subtalar and mtp welded at 0;
* one ``Schutte1993Muscle_Deprecated`` per gait2392 component of each of the 15 actuators, on the exact path
  points of the data file (fixed, conditional, and the quadriceps' moving points that stand in for the patella),
  with ``max_isometric_force`` = the component's weight times the actuator's peak force and the actuator's
  optimal fibre length, tendon slack length and pennation; the normalised force-length, passive and tendon
  curves are cyclecli's (:class:`cyclecli.model.musculotendon.curves.HillCurves`) sampled into SIMM splines.

* the bicycle: the pelvis welded at the model's seated fit (hip position and pelvis tilt), cyclecli's
  Dempster/Winter femur, tibia and foot (mass, centre of mass, inertia), the crank (``crank_angle``, counter-
  clockwise positive, = -theta) with cyclecli's crank inertia (arms, load-equivalent inertia, pedal masses at
  the spindles), each foot's pedal spindle held on its crank arm's spindle axis (``PointOnLineConstraint``: the
  foot is fixed to the pedal and the pedal turns on the spindle), the constant-power crank load with bearing
  friction, the joint damping and the passive knee and ankle stops, all as ``ExpressionBasedCoordinateForce``.

The left leg is the right leg mirrored through the sagittal plane (z -> -z), which leaves every length and
moment arm unchanged.

Departures from cyclecli's model (documented in docs/model.md): a lumped actuator (gluteus maximus, adductor
magnus, medial hamstrings, other plantarflexors, gastrocnemius) is one Hill element on the force-weighted mean
path in cyclecli, and its gait2392 components as separate Hill elements here (lengths and moment arms combine to
cyclecli's exactly, forces only approximately); OpenSim uses the exact paths where cyclecli's simulation uses
polynomial fits of them (0.3 mm); Schutte's activation law equals NH98 eq. 2 only for block excitations of the
magnitudes given (:func:`schutte_activation_constants`).

Storage files (``write_storage``): OpenSim's tab-separated "Storage" format, version 1, with ``inDegrees``.

References
----------
Delp SL et al. (2007) OpenSim: open-source software to create and analyze dynamic simulations of movement.
IEEE Trans Biomed Eng 54:1940-1950.
Schutte LM, Rodgers MM, Zajac FE, Glaser RM (1993) IEEE Trans Rehabil Eng 1:109-125.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from cyclecli.io.atomic import write_text_atomic

SIDES = ("r", "l")
OPENSIM_COORDINATES = ("hip_flexion", "knee_angle", "ankle_angle")
"""OpenSim coordinate names (with ``_<side>``): knee_angle = -knee_flexion of cyclecli."""

COORDINATE_RANGES_RAD = {"hip_flexion": (-0.6981317, 2.0943951), "knee_angle": (-2.3561945, 0.17453293),
                         "ankle_angle": (-0.6981317, 0.52359878)}
"""Coordinate ranges: gait2392's, except knee flexion to 135 deg instead of 120. OpenSim clamps a moving point's
coordinate to its range; cyclecli's leg (and the polynomials fitted to it up to 130 deg of knee flexion) extends
the SIMM splines linearly beyond their last knot, as an unclamped SimmSpline does, so the wider range keeps the
two identical over the cycling range."""

_BODY_MASS_KG = {"pelvis": 11.777, "femur": 9.3014, "tibia": 3.7075, "talus": 0.1, "calcn": 1.25, "toes": 0.2166}
"""Masses of the gait2392 bodies (visual and inertial placeholders of the leg-only file; cyclecli's segment
inertias are its own, :mod:`cyclecli.model.model`)."""


def _v(x) -> str:
    return " ".join(repr(float(c)) for c in x)


def _spline(x, y) -> str:
    return f"<SimmSpline><x>{_v(x)}</x><y>{_v(y)}</y></SimmSpline>"


def _mirror(p, side: str) -> np.ndarray:
    p = np.array(p, dtype=float)
    if side == "l":
        p[2] = -p[2]
    return p


def _body(name: str, mass: float, com=(0.0, 0.0, 0.0), izz: float | None = None) -> str:
    m = max(float(mass), MASSLESS_KG)
    i = 0.01 * m if izz is None else max(float(izz), MASSLESS_KG)
    # planar motion: only Izz matters; Ixx = Iyy = Izz keeps the tensor valid
    return (f'<Body name="{name}"><mass>{m!r}</mass><mass_center>{_v(com)}</mass_center>'
            f"<inertia>{i!r} {i!r} {i!r} 0 0 0</inertia></Body>")


MASSLESS_KG = 1e-4
"""Mass (kg) and inertia (kg m^2) given to bodies that carry none in cyclecli (calcaneus and toes, which move
with the talus; the pedals, whose mass cyclecli puts at the spindles in the crank inertia): Simbody needs a
positive mass; 0.1 g changes the dynamics by < 1e-5 of the leg's."""


def _offset_frames(parent: str, child: str, translation) -> str:
    return (f'<frames><PhysicalOffsetFrame name="{parent}_offset"><socket_parent>/bodyset/{parent}</socket_parent>'
            f"<translation>{_v(translation)}</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
            f'<PhysicalOffsetFrame name="{child}_offset"><socket_parent>/bodyset/{child}</socket_parent>'
            "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>")


def _coordinate(name: str, kind: str) -> str:
    lo, hi = COORDINATE_RANGES_RAD[kind]
    return (f'<Coordinate name="{name}"><default_value>0</default_value><range>{lo!r} {hi!r}</range>'
            "<clamped>false</clamped><locked>false</locked></Coordinate>")


def _pin(name: str, parent: str, child: str, translation, coordinate: str, kind: str) -> str:
    return (f'<PinJoint name="{name}"><socket_parent_frame>{parent}_offset</socket_parent_frame>'
            f"<socket_child_frame>{child}_offset</socket_child_frame>"
            f"<coordinates>{_coordinate(coordinate, kind)}</coordinates>"
            f"{_offset_frames(parent, child, translation)}</PinJoint>")


def _weld(name: str, parent: str, child: str, translation) -> str:
    return (f'<WeldJoint name="{name}"><socket_parent_frame>{parent}_offset</socket_parent_frame>'
            f"<socket_child_frame>{child}_offset</socket_child_frame>"
            f"{_offset_frames(parent, child, translation)}</WeldJoint>")


def _knee(side: str, skeleton, scale: float) -> str:
    coord = f"knee_angle_{side}"
    tx, ty = skeleton.knee.tx_table, skeleton.knee.ty_table

    def axis(name, vec, fn):
        return (f'<TransformAxis name="{name}"><coordinates>{fn[0]}</coordinates><axis>{_v(vec)}</axis>'
                f"<function>{fn[1]}</function></TransformAxis>")

    ident = (coord, "<LinearFunction><coefficients>1 0</coefficients></LinearFunction>")
    zero = ("", "<Constant><value>0</value></Constant>")
    st = "".join([
        axis("rotation1", (0, 0, 1), ident), axis("rotation2", (0, 1, 0), zero), axis("rotation3", (1, 0, 0), zero),
        axis("translation1", (1, 0, 0), (coord, _spline(tx[0], scale * tx[1]))),
        axis("translation2", (0, 1, 0), (coord, _spline(ty[0], scale * ty[1]))),
        axis("translation3", (0, 0, 1), zero)])
    return (f'<CustomJoint name="knee_{side}"><socket_parent_frame>femur_{side}_offset</socket_parent_frame>'
            f"<socket_child_frame>tibia_{side}_offset</socket_child_frame>"
            f"<coordinates>{_coordinate(coord, 'knee_angle')}</coordinates>"
            f"<SpatialTransform>{st}</SpatialTransform>"
            f"{_offset_frames(f'femur_{side}', f'tibia_{side}', (0, 0, 0))}</CustomJoint>")


def _body_name(body: str, side: str) -> str:
    return body if body == "pelvis" else f"{body}_{side}"


def _path_point(point, name: str, side: str, scale: float) -> str:
    from cyclecli.model.paths import PointKind

    frame = f"/bodyset/{_body_name(point.body, side)}"
    if point.kind is PointKind.MOVING:
        fns = []
        for axis_name, table, sign in zip("xyz", point.location_tables, (1.0, 1.0, -1.0 if side == "l" else 1.0),
                                          strict=True):
            fns.append(f"<{axis_name}_location>{_spline(table[0], sign * scale * table[1])}</{axis_name}_location>")
        coord = f"/jointset/knee_{side}/knee_angle_{side}"
        return (f'<MovingPathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
                f"{''.join(fns)}<socket_x_coordinate>{coord}</socket_x_coordinate>"
                f"<socket_y_coordinate>{coord}</socket_y_coordinate>"
                f"<socket_z_coordinate>{coord}</socket_z_coordinate></MovingPathPoint>")
    loc = _v(scale * _mirror(point.location_m, side))
    if point.kind is PointKind.CONDITIONAL:
        kind = {"hip_flexion": "hip_flexion", "knee_flexion": "knee_angle", "ankle_dorsiflexion": "ankle_angle"}
        osim = kind[point.coordinate]
        lo, hi = point.active_range_rad
        if point.coordinate == "knee_flexion":  # model sign -> OpenSim sign (knee_angle = -knee_flexion)
            lo, hi = -hi, -lo
        joint = {"hip_flexion": "hip", "knee_angle": "knee", "ankle_angle": "ankle"}[osim]
        return (f'<ConditionalPathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
                f"<location>{loc}</location><range>{lo!r} {hi!r}</range>"
                f"<socket_coordinate>/jointset/{joint}_{side}/{osim}_{side}</socket_coordinate>"
                "</ConditionalPathPoint>")
    return (f'<PathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
            f"<location>{loc}</location></PathPoint>")


def _curves_xml(curves) -> str:
    from cyclecli.model.musculotendon.curves import active_force_length, passive_force_length, tendon_force_length

    lm = np.linspace(0.3, 1.9, 33)
    fl = np.maximum(active_force_length(lm, curves=curves), 0.0)
    pe = passive_force_length(np.linspace(0.5, 2.0, 31), curves=curves)
    eps = np.linspace(-0.01, 0.1, 45)
    ft = tendon_force_length(eps, curves=curves)
    return (f"<tendon_force_length_curve>{_spline(eps, ft)}</tendon_force_length_curve>"
            f"<active_force_length_curve>{_spline(lm, fl)}</active_force_length_curve>"
            f"<passive_force_length_curve>{_spline(np.linspace(0.5, 2.0, 31), pe)}</passive_force_length_curve>")


def component_names(geometry, /, *, side: str = "r") -> list[list[str]]:
    """OpenSim muscle names of every actuator's components (gait2392 names with the side suffix)."""
    return [[_side_name(p.name, side) for p in comps] for comps in geometry.paths]


def _side_name(name: str, side: str) -> str:
    return name[:-2] + f"_{side}" if name.endswith("_r") else f"{name}_{side}"


def _ankle(side: str, skeleton, scale: float, axis) -> str:
    coord = f"ankle_angle_{side}"
    ax = _mirror(axis, side)
    ax = ax / np.linalg.norm(ax)
    # a reflection z -> -z turns a rotation about (ax, ay, az) into one about (-ax, -ay, az)
    if side == "l":
        ax = -ax

    def axis_xml(name, vec, coordinate, fn):
        return (f'<TransformAxis name="{name}"><coordinates>{coordinate}</coordinates><axis>{_v(vec)}</axis>'
                f"<function>{fn}</function></TransformAxis>")

    ident = "<LinearFunction><coefficients>1 0</coefficients></LinearFunction>"
    zero = "<Constant><value>0</value></Constant>"
    # two further rotation axes orthogonal to the first (OpenSim needs three independent rotation axes)
    e2 = np.cross(ax, [1.0, 0.0, 0.0]) if abs(ax[0]) < 0.9 else np.cross(ax, [0.0, 1.0, 0.0])
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(ax, e2)
    st = "".join([axis_xml("rotation1", ax, coord, ident), axis_xml("rotation2", e2, "", zero),
                  axis_xml("rotation3", e3, "", zero), axis_xml("translation1", (1, 0, 0), "", zero),
                  axis_xml("translation2", (0, 1, 0), "", zero), axis_xml("translation3", (0, 0, 1), "", zero)])
    return (f'<CustomJoint name="ankle_{side}"><socket_parent_frame>tibia_{side}_offset</socket_parent_frame>'
            f"<socket_child_frame>talus_{side}_offset</socket_child_frame>"
            f"<coordinates>{_coordinate(coord, 'ankle_angle')}</coordinates>"
            f"<SpatialTransform>{st}</SpatialTransform>"
            f"{_offset_frames(f'tibia_{side}', f'talus_{side}', scale * _mirror(skeleton.ankle_in_tibia_m, side))}"
            "</CustomJoint>")


def _expression_force(name: str, coordinate: str, expression: str) -> str:
    return (f'<ExpressionBasedCoordinateForce name="{name}"><coordinate>{coordinate}</coordinate>'
            f"<expression>{escape(expression)}</expression></ExpressionBasedCoordinateForce>")


def _bicycle_parts(model, side_offsets):
    """Crank, pedals, foot-pedal welds, crank load, joint damping and stops (cyclecli's, see module docstring)."""
    from cyclecli.model.crankload import rpm_to_rad_s

    t = model.tables
    b, c, f, jl = t.bicycle, t.crank_load, t.friction, t.joint_limits
    r = float(b.crank_length_m)
    bodies = [_body("crank", 0.0, izz=model.crank_inertia_kgm2)]
    joints = [('<PinJoint name="crank"><socket_parent_frame>ground_offset</socket_parent_frame>'
               "<socket_child_frame>crank_offset</socket_child_frame>"
               '<coordinates><Coordinate name="crank_angle"><default_value>0</default_value>'
               "<range>-1000 1000</range><clamped>false</clamped></Coordinate></coordinates><frames>"
               '<PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent>'
               "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
               '<PhysicalOffsetFrame name="crank_offset"><socket_parent>/bodyset/crank</socket_parent>'
               "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
               "</frames></PinJoint>")]
    constraints, forces = [], []
    sx, sy = (float(v) for v in b.pedal_spindle_in_foot_m)
    for side, arm in (("r", r), ("l", -r)):
        z = float(side_offsets[side])
        # the foot is fixed to the pedal and the pedal (massless; its mass is at the spindle in the crank
        # inertia, as cyclecli) turns on the spindle: the spindle point of the foot lies on the spindle axis of
        # the crank arm. A point-on-line constraint is exactly the two planar equations (a weld or point
        # constraint would add redundant out-of-plane equations that OpenSim's assembler rejects); the pedal
        # angle is the foot angle plus pedal_to_foot_angle
        constraints.append(
            f'<PointOnLineConstraint name="foot_on_pedal_{side}"><socket_line_body>/bodyset/crank</socket_line_body>'
            f"<socket_follower_body>/bodyset/talus_{side}</socket_follower_body>"
            f"<line_direction_vec>0 0 1</line_direction_vec><point_on_line>0 {arm!r} {z!r}</point_on_line>"
            f"<point_on_follower>{sx!r} {sy!r} 0</point_on_follower></PointOnLineConstraint>")
        for _joint, coord, damping in (("hip", "hip_flexion", f.hip_damping_Nms_per_rad),
                                      ("knee", "knee_angle", f.knee_damping_Nms_per_rad),
                                      ("ankle", "ankle_angle", f.ankle_damping_Nms_per_rad)):
            forces.append(_expression_force(f"damping_{coord}_{side}", f"{coord}_{side}", f"-{damping!r}*qdot"))
        lim, k = math.radians(jl.knee_extension_limit_deg), jl.knee_extension_stiffness_Nm_per_rad2
        # knee_angle = -knee_flexion: the stop acts above -limit and pushes towards flexion (negative)
        forces.append(_expression_force(f"knee_extension_stop_{side}", f"knee_angle_{side}",
                                        f"-{k!r}*step(q+{lim!r})*(q+{lim!r})^2"))
        lo, hi = math.radians(jl.ankle_plantarflexion_limit_deg), math.radians(jl.ankle_dorsiflexion_limit_deg)
        ka = jl.ankle_stiffness_Nm_per_rad2
        forces.append(_expression_force(f"ankle_stops_{side}", f"ankle_angle_{side}",
                                        f"{ka!r}*step({lo!r}-q)*({lo!r}-q)^2-{ka!r}*step(q-{hi!r})*(q-{hi!r})^2"))
    # crank load: crank_angle = -theta (OpenSim counter-clockwise), omega = -qdot; the brake resists pedaling
    w_min = rpm_to_rad_s(c.min_cadence_rpm)
    power = float(c.target_power_W) if c.mode.value == "constant_power" else None
    if power is None:
        raise ValueError(f"crank load mode {c.mode.value!r} is not exported (only constant_power)")
    load = (f"{c.bearing_damping_Nms_per_rad!r}*(-qdot)+step(-qdot-{w_min!r})*{power!r}/max(-qdot,{w_min!r})"
            f"+step({w_min!r}+qdot)*{power!r}*(-qdot)/{w_min * w_min!r}")
    forces.append(_expression_force("crank_load", "crank_angle", load))
    return bodies, joints, constraints, forces


def component_fibres(muscles, i: int, comps, component_params: dict, /) -> list[tuple[float, float, float]]:
    """Optimal fibre length, tendon slack length (m) and pennation (rad) of each gait2392 component of actuator i.

    A single-component actuator keeps the actuator's values (:class:`MuscleSet`). The components of a lumped
    actuator keep their own (Delp 1990) proportions, rescaled so that their force-weighted means are the
    actuator's values: with the shipped data (actuators lumped from those components) this is exactly Delp's
    component values, and a replaced parameter set (e.g. NH98 Table 1) moves all components with it. Each
    component then has its own tendon slack length for its own path, so its tendon is not left stretched or
    slack by the difference between its path and the weighted mean path.
    """
    lopt_a = float(muscles.optimal_fiber_length_m[i])
    lts_a = float(muscles.tendon_slack_length_m[i])
    penn_a = float(muscles.pennation_at_optimal_rad[i])
    if len(comps) == 1 or not all(p.name in component_params for p in comps):
        return [(lopt_a, lts_a, penn_a)] * len(comps)
    rec = [component_params[p.name] for p in comps]
    f = np.array([r["peak_isometric_force_N"] for r in rec], dtype=float)
    w = f / f.sum()
    lo = np.array([r["optimal_fiber_length_m"] for r in rec], dtype=float)
    ls = np.array([r["tendon_slack_length_m"] for r in rec], dtype=float)
    pe = np.radians([r["pennation_at_optimal_deg"] for r in rec])
    lo *= lopt_a / float(w @ lo)
    ls *= lts_a / float(w @ ls)
    pe = pe * (penn_a / float(w @ pe)) if float(w @ pe) > 0 else np.full(len(rec), penn_a)
    return [(float(a), float(b), float(c)) for a, b, c in zip(lo, ls, pe, strict=True)]


SCHUTTE_TIME_SCALE_S = 0.1
"""``time_scale`` of the exported Schutte muscles. In OpenSim's ``Schutte1993Muscle_Deprecated`` it normalises
both the activation rate and the fibre velocity; with ``max_contraction_velocity`` = 10 l_o/s, 0.1 s makes
OpenSim's fibre velocity equal cyclecli's at the same state (checked numerically against OpenSim 4.6: 1 s gives a
tenth of it)."""


def schutte_activation_constants(tau_act_s: float, tau_deact_s: float, magnitude: float, /) -> tuple:
    """``(time_scale, activation1, activation2)`` of OpenSim's Schutte muscle for NH98 eq. 2.

    OpenSim's ``Schutte1993Muscle_Deprecated`` integrates ``da/dt = (u - a)(activation1 u + activation2) /
    time_scale`` (checked numerically against OpenSim 4.6); NH98 eq. 2 is ``da/dt = (u - a)/tau`` with
    ``tau_act`` while ``u > a`` and ``tau_deact`` otherwise. With ``activation2 = time_scale/tau_deact`` and
    ``activation1 = time_scale (1/tau_act - 1/tau_deact) / magnitude`` the two are identical for a block
    excitation that switches between 0 and ``magnitude`` (cyclecli's excitations): deactivation at ``u = 0``,
    activation at ``u = magnitude > a``. For other excitations they differ in between.
    """
    ts = SCHUTTE_TIME_SCALE_S
    m = max(float(magnitude), 1e-3)
    return ts, ts * (1.0 / tau_act_s - 1.0 / tau_deact_s) / m, ts / tau_deact_s


def leg_model_xml(model, /, *, name: str = "cyclecli_bicycle_rider", ankle_axis=(0.0, 0.0, 1.0),
                  bicycle: bool = True, excitation_magnitudes=None) -> str:
    """The ``.osim`` XML of the rider's two legs and their 30 actuators (see the module docstring).

    Parameters
    ----------
    model : cyclecli.model.model.BicycleRiderModel
        The loaded model; muscle parameters, paths and the geometric scale are read from it.
    name : str
        Model name.
    ankle_axis : array_like, shape (3,)
        Ankle axis in the tibia frame (right leg). Default z, as cyclecli's leg; the oblique Delp axis
        (``skeleton.ankle_axis_gait2392`` of the data file) gives gait2392's leg, for validation against OpenSim's
        own reference numbers.
    bicycle : bool
        Place the pelvis at the model's seated fit and add cyclecli's segment inertias, the crank, the pedals,
        the foot-pedal welds, the crank load, the joint damping and stops (default); False gives the legs
        alone with the pelvis at the origin and gait2392 masses.
    excitation_magnitudes : array_like, shape (15,), optional
        Block-excitation magnitude of each actuator (right leg order; the left leg is the same): sets the
        Schutte activation constants so that OpenSim's activation dynamics equal NH98 eq. 2 for that pattern
        (:func:`schutte_activation_constants`). Default 1 (exact for full excitation).

    Returns
    -------
    str
    """
    from cyclecli.model.musclegeometry import load_muscle_geometry
    from cyclecli.model.musculotendon.data import load_hill_curves

    scale = float(model.tables.rider.geometry_scale)
    geometry = load_muscle_geometry(model.muscle_file)
    # the parameter set and curve family the model file selects, exactly as compile_model uses them
    mt = model.tables.muscles
    muscles = model.muscle_set()
    hill = load_hill_curves(model.muscle_file, curve_set=mt.muscle_curves)
    curves = f"<damping>{float(hill.damping_norm)!r}</damping>" + _curves_xml(hill)
    sk = geometry.skeleton
    hip = scale * np.asarray(sk.hip_in_pelvis_m, dtype=float)
    if bicycle:
        # hip joint centre at (hip_x, hip_y) from the crank centre, pelvis turned by pelvis_angle (kinematics.py);
        # each leg's crank arm and pedal in the plane of its hip (z of the femoral head)
        b = model.tables.bicycle
        pa = math.radians(b.pelvis_angle_deg)
        rot = np.array([[math.cos(pa), -math.sin(pa)], [math.sin(pa), math.cos(pa)]])
        origin = np.array([b.hip_x_m, b.hip_y_m]) - rot @ hip[:2]
        pelvis_pose = (f"<translation>{float(origin[0])!r} {float(origin[1])!r} 0</translation>"
                       f"<orientation>0 0 {pa!r}</orientation>")
        extra = _bicycle_parts(model, {"r": float(hip[2]), "l": -float(hip[2])})
    else:
        pelvis_pose = "<translation>0 0 0</translation><orientation>0 0 0</orientation>"
        extra = ([], [], [], [])
    bodies = [_body("pelvis", _BODY_MASS_KG["pelvis"])]
    joints = ['<WeldJoint name="ground_pelvis"><socket_parent_frame>ground_offset</socket_parent_frame>'
              "<socket_child_frame>pelvis_offset</socket_child_frame><frames>"
              '<PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent>'
              f"{pelvis_pose}</PhysicalOffsetFrame>"
              '<PhysicalOffsetFrame name="pelvis_offset"><socket_parent>/bodyset/pelvis</socket_parent>'
              "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
              "</frames></WeldJoint>"]
    forces = []
    component_params = json.loads(Path(geometry.source).read_text(encoding="utf-8")).get("component_parameters", {})
    act = model.tables.activation
    mags = np.ones(len(geometry.paths)) if excitation_magnitudes is None else np.asarray(excitation_magnitudes, float)
    for side in SIDES:
        for k, seg in enumerate(("femur", "tibia", "talus", "calcn", "toes")):
            if not bicycle:
                bodies.append(_body(f"{seg}_{side}", _BODY_MASS_KG[seg]))
            elif k < 3:  # cyclecli's femur, tibia and foot (the foot is the talus frame, kinematics.py)
                com = (*model.com_local[k], 0.0)
                bodies.append(_body(f"{seg}_{side}", model.mass_kg[k], com, model.inertia_kgm2[k]))
            else:
                bodies.append(_body(f"{seg}_{side}", 0.0))
        joints.append(_pin(f"hip_{side}", "pelvis", f"femur_{side}", scale * _mirror(sk.hip_in_pelvis_m, side),
                           f"hip_flexion_{side}", "hip_flexion"))
        joints.append(_knee(side, sk, scale))
        joints.append(_ankle(side, sk, scale, np.asarray(ankle_axis, dtype=float)))
        joints.append(_weld(f"subtalar_{side}", f"talus_{side}", f"calcn_{side}",
                            scale * _mirror(sk.calcn_in_talus_m, side)))
        joints.append(_weld(f"mtp_{side}", f"calcn_{side}", f"toes_{side}", scale * _mirror(sk.toes_in_calcn_m, side)))
        for i, (comps, weights) in enumerate(zip(geometry.paths, geometry.weights, strict=True)):
            f0 = float(muscles.peak_isometric_force_N[i])
            ts, a1, a2 = schutte_activation_constants(act.tau_act_s, act.tau_deact_s, mags[i])
            dyn = (f"<time_scale>{ts!r}</time_scale><activation1>{a1!r}</activation1>"
                   f"<activation2>{a2!r}</activation2>"
                   f"<max_contraction_velocity>{float(hill.max_contraction_velocity_lopt_s)!r}"
                   "</max_contraction_velocity>")
            for path, w, (lopt, lts, penn) in zip(comps, weights, component_fibres(muscles, i, comps, component_params),
                                                  strict=True):
                mname = _side_name(path.name, side)
                pts = "".join(_path_point(p, f"{mname}-P{k + 1}", side, scale) for k, p in enumerate(path.points))
                forces.append(
                    f'<Schutte1993Muscle_Deprecated name="{mname}">'
                    f'<GeometryPath name="path"><PathPointSet><objects>{pts}</objects></PathPointSet></GeometryPath>'
                    f"<max_isometric_force>{float(w) * f0!r}</max_isometric_force>"
                    f"<optimal_fiber_length>{lopt!r}</optimal_fiber_length>"
                    f"<tendon_slack_length>{lts!r}</tendon_slack_length>"
                    f"<pennation_angle_at_optimal>{penn!r}"
                    f"</pennation_angle_at_optimal>{dyn}{curves}</Schutte1993Muscle_Deprecated>")
    bodies += extra[0]
    joints += extra[1]
    forces += extra[3]
    notes = escape(
        f"Exported by cyclecli from {model.source or 'the shipped model'}: Neptune & Hull (1998) bicycle-rider, "
        f"gait2392 (Delp et al. 1990) leg geometry scaled by {scale:.6g}, ankle about z as cyclecli. Each cyclecli "
        "actuator is the force-weighted sum of the listed gait2392 components."
        + ("" if bicycle else " Legs only: no crank, pedals, foot-pedal constraints or crank load."))
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40600">\n'
            f'<Model name="{escape(name)}"><notes>{notes}</notes><Ground name="ground"/>'
            "<gravity>0 -9.80665 0</gravity>"
            f'<BodySet name="bodyset"><objects>{"".join(bodies)}</objects></BodySet>'
            f'<JointSet name="jointset"><objects>{"".join(joints)}</objects></JointSet>'
            f'<ConstraintSet name="constraintset"><objects>{"".join(extra[2])}</objects></ConstraintSet>'
            f'<ForceSet name="forceset"><objects>{"".join(forces)}</objects></ForceSet>'
            "</Model>\n</OpenSimDocument>\n")


def storage_text(columns: dict, /, *, name: str, in_degrees: bool) -> str:
    """OpenSim Storage (``.sto`` / ``.mot``) text: header, ``endheader``, tab-separated ``time`` and columns.

    Parameters
    ----------
    columns : dict of str -> array_like, shape (n,)
        Must start with ``"time"`` (s, strictly increasing).
    name : str
        First header line.
    in_degrees : bool
        The ``inDegrees`` flag (angles of the coordinate columns in degrees).
    """
    keys = list(columns)
    if not keys or keys[0] != "time":
        raise ValueError("the first column must be 'time'")
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in keys])
    if data.shape[0] > 1 and not np.all(np.diff(data[:, 0]) > 0):
        raise ValueError("time must be strictly increasing")
    lines = [name, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(keys)]
    # time exactly (17 digits), values to 12 significant digits (well below any physical resolution)
    lines += [f"{row[0]:.17g}\t" + "\t".join(f"{v:.12g}" for v in row[1:]) if row.size > 1 else f"{row[0]:.17g}"
              for row in data]
    return "\n".join(lines) + "\n"


def write_storage(path, columns: dict, /, *, name: str, in_degrees: bool) -> Path:
    """Write :func:`storage_text` atomically; returns the path."""
    return write_text_atomic(Path(path), storage_text(columns, name=name, in_degrees=in_degrees))


def read_storage(path, /) -> tuple[dict, dict]:
    """Read a Storage file written by :func:`write_storage`: ``(header, columns)``."""
    header, columns = {}, {}
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    k = lines.index("endheader")
    for ln in lines[1:k]:
        key, _, value = ln.partition("=")
        header[key] = value
    names = lines[k + 1].split("\t")
    data = np.array([[float(v) for v in ln.split("\t")] for ln in lines[k + 2:] if ln], dtype=float)
    for j, n in enumerate(names):
        columns[n] = data[:, j] if data.size else np.empty(0)
    return header, columns


def rad_to_deg(x, /):
    """Radians -> degrees (the ``.mot`` boundary)."""
    return np.asarray(x, dtype=float) * (180.0 / math.pi)


def leg_angles(model, theta, phi, /):
    """Joint angles ``z`` of the leg (as :func:`cyclecli.model.kinematics.leg_configuration`) at crank angles
    ``theta`` and pedal angles ``phi`` (rad, arrays of one shape): what the exported coordinates are set to.

    Returns ``z`` of shape ``(n, 3)``: hip flexion, knee flexion, ankle dorsiflexion (rad), each positive in
    flexion / dorsiflexion as in :mod:`cyclecli.model.kinematics` (OpenSim's ``knee_angle`` is negative in
    flexion, hence the sign change where the storages are written).
    """
    from cyclecli.model.kinematics import leg_configuration

    z, _ = leg_configuration(theta, phi, geo=model.geo, tx_table=model.knee.tx_table, ty_table=model.knee.ty_table)
    return z


def result_storages(result, model, /) -> dict:
    """The four OpenSim storage tables of a simulation, in the names of :func:`leg_model_xml`'s model.

    Parameters
    ----------
    result : cyclecli.model.simulate.SimulationResult
        A full-history simulation (``history`` with the muscle blocks).
    model : cyclecli.model.model.BicycleRiderModel
        The model that produced it.

    Returns
    -------
    dict
        File name -> ``(columns, header name, in_degrees)`` for ``states.sto`` (coordinate values and speeds in
        rad and rad/s, each component muscle's activation and fibre length: those of its cyclecli actuator),
        ``controls.sto`` (excitations), ``kinematics.mot`` (coordinates in degrees) and ``muscle_forces.sto``
        (component forces: weight times the actuator's tendon force, N).

    Notes
    -----
    Joint angles of both legs are solved from the crank and pedal angles of the state (the right leg at the
    crank angle, the left at crank angle + pi), so they close the loop exactly as cyclecli's state does;
    speeds are their time derivatives (``numpy.gradient``).
    """
    from cyclecli.model.musclegeometry import load_muscle_geometry

    geometry = load_muscle_geometry(model.muscle_file)
    h = result.history
    t = np.asarray(result.time_s, dtype=float)
    keep = np.r_[True, np.diff(t) > 0]  # a repeated time stamp (a recorded edge) is not valid in a storage file
    t = t[keep]
    theta = np.asarray(h["theta"], dtype=float)[keep]
    angles = {"r": leg_angles(model, theta, np.asarray(h["phi_R"], dtype=float)[keep]),
              "l": leg_angles(model, theta + math.pi, np.asarray(h["phi_L"], dtype=float)[keep])}
    # the crank turns counter-clockwise positive in OpenSim: crank_angle = -theta (conventions: clockwise, seen
    # from the right, is the pedaling direction)
    crank = -theta
    states = {"time": t, "/jointset/crank/crank_angle/value": crank,
              "/jointset/crank/crank_angle/speed": -np.asarray(h["theta_d"], dtype=float)[keep]}
    kin = {"time": t, "crank_angle": rad_to_deg(crank)}
    for side in SIDES:
        z = angles[side]
        values = {"hip_flexion": z[:, 0], "knee_angle": -z[:, 1], "ankle_angle": z[:, 2]}
        joint = {"hip_flexion": "hip", "knee_angle": "knee", "ankle_angle": "ankle"}
        for c in OPENSIM_COORDINATES:
            name = f"{c}_{side}"
            states[f"/jointset/{joint[c]}_{side}/{name}/value"] = values[c]
            states[f"/jointset/{joint[c]}_{side}/{name}/speed"] = np.gradient(values[c], t)
            kin[name] = rad_to_deg(values[c])
    controls, forces = {"time": t}, {"time": t}
    n_leg = len(geometry.paths)
    for s_idx, side in enumerate(SIDES):
        for i, (comps, weights) in enumerate(zip(geometry.paths, geometry.weights, strict=True)):
            col = s_idx * n_leg + i  # right leg 0..14, left leg 15..29
            for path, w in zip(comps, weights, strict=True):
                mname = _side_name(path.name, side)
                states[f"/forceset/{mname}/activation"] = h["activation"][keep, col]
                states[f"/forceset/{mname}/fiber_length"] = h["fiber_length_m"][keep, col]
                controls[mname] = h["excitation"][keep, col]
                forces[mname] = float(w) * h["force_N"][keep, col]
    return {"states.sto": (states, "states", False), "controls.sto": (controls, "controls", False),
            "kinematics.mot": (kin, "kinematics", True), "muscle_forces.sto": (forces, "muscle_forces", False)}
