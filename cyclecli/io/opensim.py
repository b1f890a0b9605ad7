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
  curves are cyclecli's (:class:`cyclecli.model.muscle.HillCurves`) sampled into SIMM splines.

The left leg is the right leg mirrored through the sagittal plane (z -> -z), which leaves every length and
moment arm unchanged.

Departures from cyclecli's model (documented in docs/model.md): an actuator made of several gait2392 components
is one Hill element on the force-weighted mean length in cyclecli, several Hill elements here (lengths and
moment arms combine to cyclecli's exactly, forces only approximately); Schutte's activation dynamics and
force-velocity curve are OpenSim's, not eq. 2 of Neptune & Hull (1998). Not (yet) in the file: the crank, the
pedals, the foot-pedal constraints and the crank load (``export-opensim`` says so).

Storage files (``write_storage``): OpenSim's tab-separated "Storage" format, version 1, with ``inDegrees``.

References
----------
Delp SL et al. (2007) OpenSim: open-source software to create and analyze dynamic simulations of movement.
IEEE Trans Biomed Eng 54:1940-1950.
Schutte LM, Rodgers MM, Zajac FE, Glaser RM (1993) IEEE Trans Rehabil Eng 1:109-125.
"""

from __future__ import annotations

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


def _body(name: str, mass: float) -> str:
    m = max(mass, 1e-3)
    i = 0.01 * m
    return (f'<Body name="{name}"><mass>{m!r}</mass><mass_center>0 0 0</mass_center>'
            f"<inertia>{i!r} {i!r} {i!r} 0 0 0</inertia></Body>")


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
    from cyclecli.model.muscle import active_force_length, passive_force_length, tendon_force_length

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


def leg_model_xml(model, /, *, name: str = "cyclecli_bicycle_rider", ankle_axis=(0.0, 0.0, 1.0)) -> str:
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

    Returns
    -------
    str
    """
    from cyclecli.model.musclegeometry import MuscleSet, load_muscle_geometry
    from cyclecli.model.simulate import HillCurves

    scale = float(model.tables.rider.geometry_scale)
    geometry = load_muscle_geometry(model.muscle_file)
    muscles = MuscleSet.neptune_hull_1998(geometry_scale=scale, path=model.muscle_file)
    curves = _curves_xml(HillCurves.neptune_hull_1998())
    sk = geometry.skeleton
    bodies = [_body("pelvis", _BODY_MASS_KG["pelvis"])]
    joints = ['<WeldJoint name="ground_pelvis"><socket_parent_frame>ground_offset</socket_parent_frame>'
              "<socket_child_frame>pelvis_offset</socket_child_frame><frames>"
              '<PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent>'
              "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
              '<PhysicalOffsetFrame name="pelvis_offset"><socket_parent>/bodyset/pelvis</socket_parent>'
              "<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>"
              "</frames></WeldJoint>"]
    forces = []
    for side in SIDES:
        for b in ("femur", "tibia", "talus", "calcn", "toes"):
            bodies.append(_body(f"{b}_{side}", _BODY_MASS_KG[b]))
        joints.append(_pin(f"hip_{side}", "pelvis", f"femur_{side}", scale * _mirror(sk.hip_in_pelvis_m, side),
                           f"hip_flexion_{side}", "hip_flexion"))
        joints.append(_knee(side, sk, scale))
        joints.append(_ankle(side, sk, scale, np.asarray(ankle_axis, dtype=float)))
        joints.append(_weld(f"subtalar_{side}", f"talus_{side}", f"calcn_{side}",
                            scale * _mirror(sk.calcn_in_talus_m, side)))
        joints.append(_weld(f"mtp_{side}", f"calcn_{side}", f"toes_{side}", scale * _mirror(sk.toes_in_calcn_m, side)))
        for i, (comps, weights) in enumerate(zip(geometry.paths, geometry.weights, strict=True)):
            f0 = float(muscles.peak_isometric_force_N[i])
            for path, w in zip(comps, weights, strict=True):
                mname = _side_name(path.name, side)
                pts = "".join(_path_point(p, f"{mname}-P{k + 1}", side, scale) for k, p in enumerate(path.points))
                forces.append(
                    f'<Schutte1993Muscle_Deprecated name="{mname}">'
                    f'<GeometryPath name="path"><PathPointSet><objects>{pts}</objects></PathPointSet></GeometryPath>'
                    f"<max_isometric_force>{float(w) * f0!r}</max_isometric_force>"
                    f"<optimal_fiber_length>{float(muscles.optimal_fiber_length_m[i])!r}</optimal_fiber_length>"
                    f"<tendon_slack_length>{float(muscles.tendon_slack_length_m[i])!r}</tendon_slack_length>"
                    f"<pennation_angle_at_optimal>{float(muscles.pennation_at_optimal_rad[i])!r}"
                    f"</pennation_angle_at_optimal>{curves}</Schutte1993Muscle_Deprecated>")
    notes = escape(
        f"Exported by cyclecli from {model.source}: Neptune & Hull (1998) rider legs, gait2392 (Delp et al. 1990) "
        f"geometry scaled by {scale:.6g}, ankle about z as cyclecli. Each cyclecli actuator is the force-weighted "
        "sum of the listed gait2392 components. Not included: crank, pedals, foot-pedal constraints, crank load.")
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40600">\n'
            f'<Model name="{escape(name)}"><notes>{notes}</notes><Ground name="ground"/>'
            "<gravity>0 -9.80665 0</gravity>"
            f'<BodySet name="bodyset"><objects>{"".join(bodies)}</objects></BodySet>'
            f'<JointSet name="jointset"><objects>{"".join(joints)}</objects></JointSet>'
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


def _leg_angles(model, theta, phi, /):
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
    angles = {"r": _leg_angles(model, theta, np.asarray(h["phi_R"], dtype=float)[keep]),
              "l": _leg_angles(model, theta + math.pi, np.asarray(h["phi_L"], dtype=float)[keep])}
    states, kin = {"time": t}, {"time": t}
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
