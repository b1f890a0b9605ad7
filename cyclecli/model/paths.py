r"""Exact Delp-lineage musculotendon paths in the planar bicycle-rider leg.

A muscle path is an ordered list of points fixed in the body segments (pelvis, femur, tibia, talus, calcaneus,
toes). Three kinds of points occur in the Delp et al. (1990) / gait2392 lineage:

* fixed points (OpenSim ``PathPoint``);
* conditional via points (``ConditionalPathPoint``), part of the path only while one joint coordinate lies in
  an interval (widened by :data:`CONDITIONAL_TOLERANCE_RAD`, as OpenSim does);
* moving points (``MovingPathPoint``), whose location in the tibia frame is a SIMM spline of the knee angle (the
  quadriceps insertions: they stand in for the patella of Delp 1990, whose path is set by the knee angle).

The musculotendon length is the sum of the straight segments between consecutive active points, every point
being expressed in the pelvis frame. The leg's joints follow the model team's conventions
(:mod:`cyclecli.model`): the femur rotates about the pelvis z axis by ``hip_flexion``; the tibia origin sits at
``(tx, ty)`` of :mod:`cyclecli.model.knee` in the femur frame and the tibia is rotated *clockwise* by
``knee_flexion`` (``knee_flexion = -knee_angle_r``); the talus rotates about the tibia z axis by
``ankle_dorsiflexion`` (the oblique Delp ankle axis replaced by z, the ``sag3d`` variant of the reference data;
the oblique axis can be requested for validation against OpenSim); calcaneus and toes are rigidly attached
(subtalar and mtp held at 0). Muscle points keep their z coordinate: dropping it is wrong by up to 46 mm.

Moment arms are analytic: ``r_j = -dL/dq_j`` (m/rad) by the chain rule through every point's Jacobian, the
spline derivatives of the moving points and of the knee translations.

Everything here is for the unscaled 1.80 m Delp leg; a uniformly scaled leg has ``L(s) = s L(1)`` and
``r(s) = s r(1)``, which the ``scale`` keyword applies.

References
----------
Delp SL, Loan JP, Hoy MG, Zajac FE, Topp EL, Rosen JM (1990) An interactive graphics-based model of the lower
extremity to study orthopaedic surgical procedures. IEEE Trans Biomed Eng 37:757-767.
Delp SL et al. (2007) OpenSim: open-source software to create and analyze dynamic simulations of movement.
IEEE Trans Biomed Eng 54:1940-1950 (gait2392 model; opensim-models, Apache-2.0).
Sherman MA, Seth A, Delp SL (2013) What is a moment arm? Calculating muscle effectiveness in biomechanical
models using generalized coordinates. Proc ASME IDETC, DETC2013-13633 (r = -dL/dq).
"""

from __future__ import annotations

import dataclasses
import enum
import logging

import numpy as np

from cyclecli.model.knee import KneeKinematics, tibia_origin_in_femur
from cyclecli.model.splines import simm_spline_table, spline_values

logger = logging.getLogger(__name__)

COORDINATES = ("hip_flexion", "knee_flexion", "ankle_dorsiflexion")
"""Joint coordinates of one leg, in the order of moment-arm columns (rad)."""

BODIES = ("pelvis", "femur", "tibia", "talus", "calcn", "toes")
"""Body segments that carry muscle points, proximal to distal."""

CONDITIONAL_TOLERANCE_RAD = 1e-5
"""OpenSim's widening of a ConditionalPathPoint's active range (``range[0] - 1e-5 <= q <= range[1] + 1e-5``)."""

# Which coordinates move a body relative to the pelvis.
_BODY_COORDINATES = {
    "pelvis": (),
    "femur": (0,),
    "tibia": (0, 1),
    "talus": (0, 1, 2),
    "calcn": (0, 1, 2),
    "toes": (0, 1, 2),
}


class PointKind(enum.Enum):
    """Kind of a path point (OpenSim class in brackets)."""

    FIXED = "fixed"  # PathPoint
    CONDITIONAL = "conditional"  # ConditionalPathPoint
    MOVING = "moving"  # MovingPathPoint


@dataclasses.dataclass(frozen=True, eq=False)
class PathPoint:
    """One point of a musculotendon path.

    Attributes
    ----------
    body : str
        One of :data:`BODIES`.
    kind : PointKind
        Fixed, conditional or moving.
    location_m : tuple of 3 floats
        Location in the body frame (fixed and conditional points; unused for moving points).
    coordinate : str or None
        Conditional and moving points: the model coordinate (one of :data:`COORDINATES`) that controls them.
    active_range_rad : tuple of 2 floats or None
        Conditional points: the interval of ``coordinate`` (model sign, rad) in which the point is in the path.
    location_tables : tuple of 3 ndarrays or None
        Moving points: SIMM spline tables (shape (5, n), :mod:`cyclecli.model.splines`) of x, y and z in the
        body frame as functions of the OpenSim coordinate ``knee_angle_r = -knee_flexion`` (rad).
    """

    body: str
    kind: PointKind
    location_m: tuple = (0.0, 0.0, 0.0)
    coordinate: str | None = None
    active_range_rad: tuple | None = None
    location_tables: tuple | None = None

    def __post_init__(self):
        if self.body not in BODIES:
            raise ValueError(f"unknown body {self.body!r}; expected one of {BODIES}")
        if self.kind is not PointKind.FIXED and self.coordinate not in COORDINATES:
            raise ValueError(f"{self.kind.value} point needs a coordinate in {COORDINATES}, got {self.coordinate!r}")
        if self.kind is PointKind.MOVING and (self.coordinate != "knee_flexion" or self.location_tables is None):
            raise ValueError("moving points are driven by knee_flexion and need three spline tables")
        if self.kind is PointKind.CONDITIONAL and self.active_range_rad is None:
            raise ValueError("conditional points need an active range")


@dataclasses.dataclass(frozen=True, eq=False)
class MusclePath:
    """An ordered musculotendon path (origin first, insertion last).

    Attributes
    ----------
    name : str
        gait2392 muscle name (e.g. ``"vas_med_r"``).
    points : tuple of PathPoint
    """

    name: str
    points: tuple

    def __post_init__(self):
        if len(self.points) < 2:
            raise ValueError(f"{self.name}: a path needs at least two points")
        for end in (self.points[0], self.points[-1]):
            if end.kind is PointKind.CONDITIONAL:
                raise ValueError(f"{self.name}: origin and insertion cannot be conditional")

    @property
    def coordinates_crossed(self) -> tuple:
        """Indices into :data:`COORDINATES` of the joints the muscle's length depends on."""
        bodies = [BODIES.index(p.body) for p in self.points]
        moved = set()
        lo, hi = min(bodies), max(bodies)
        for j in range(3):
            # joint j connects body j (pelvis/femur/tibia) to body j + 1
            if lo <= j < hi:
                moved.add(j)
        for p in self.points:
            if p.kind is PointKind.MOVING and p.coordinate is not None:
                moved.add(COORDINATES.index(p.coordinate))
        return tuple(sorted(moved))

    def with_origin_moved(self, length_change_m: float, /) -> "MusclePath":
        """The same path with its origin moved along the first segment, lengthening it by ``length_change_m``.

        The first two points must be fixed in the same body, so the first segment has a constant length and the
        move changes the musculotendon length by exactly ``length_change_m`` at every posture and leaves the
        moment arms unchanged (positive: the origin moves away from the second point, i.e. proximally).
        """
        p1, p2 = self.points[0], self.points[1]
        if p1.kind is not PointKind.FIXED or p2.kind is not PointKind.FIXED or p1.body != p2.body:
            raise ValueError(f"{self.name}: the first two points must be fixed in one body to move the origin")
        a, b = np.asarray(p1.location_m, dtype=float), np.asarray(p2.location_m, dtype=float)
        seg = float(np.linalg.norm(a - b))
        if not seg + length_change_m > 0.0:
            raise ValueError(f"{self.name}: cannot shorten a {seg:.4f} m first segment by {-length_change_m:.4f} m")
        moved = dataclasses.replace(p1, location_m=tuple(float(x) for x in a + length_change_m * (a - b) / seg))
        return MusclePath(self.name, (moved,) + tuple(self.points[1:]))


@dataclasses.dataclass(frozen=True, eq=False)
class LegSkeleton:
    """Joint geometry of the unscaled Delp leg that carries the muscle points.

    Attributes
    ----------
    hip_in_pelvis_m : ndarray, shape (3,)
        Femoral head centre in the pelvis frame (gait2392 hip_r parent offset).
    knee : KneeKinematics
        Tibia-origin translations in the femur frame (Yamaguchi & Zajac 1989, as Delp 1990).
    ankle_in_tibia_m : ndarray, shape (3,)
        Talus origin (ankle centre) in the tibia frame.
    calcn_in_talus_m : ndarray, shape (3,)
        Calcaneus origin in the talus frame (subtalar joint held at 0).
    toes_in_calcn_m : ndarray, shape (3,)
        Toes origin in the calcaneus frame (mtp joint held at 0).
    """

    hip_in_pelvis_m: np.ndarray
    knee: KneeKinematics
    ankle_in_tibia_m: np.ndarray
    calcn_in_talus_m: np.ndarray
    toes_in_calcn_m: np.ndarray


def path_point_from_opensim(record: dict, /) -> PathPoint:
    """Build a :class:`PathPoint` from a gait2392 path-point record (reference/package JSON layout).

    Converts OpenSim names and signs to the model's: bodies lose their ``_r`` suffix, ``knee_angle_r`` ranges
    become ``knee_flexion`` ranges (negated and swapped), moving-point splines stay functions of knee_angle_r.

    Parameters
    ----------
    record : dict
        Keys ``type`` (PathPoint, ConditionalPathPoint or MovingPathPoint), ``body``, ``x``, ``y``, ``z`` (fixed
        and conditional), ``coordinate`` and ``active_range_rad`` (conditional), ``x_function`` ... with
        ``knots_x_rad`` and ``knots_y_m`` (moving).

    Returns
    -------
    PathPoint
    """
    body = record["body"].removesuffix("_r")
    kind = {"PathPoint": PointKind.FIXED, "ConditionalPathPoint": PointKind.CONDITIONAL,
            "MovingPathPoint": PointKind.MOVING}[record["type"]]
    if kind is PointKind.FIXED:
        return PathPoint(body=body, kind=kind, location_m=(record["x"], record["y"], record["z"]))
    coordinate, sign = _model_coordinate(record["coordinate"])
    if kind is PointKind.CONDITIONAL:
        lo, hi = (sign * v for v in record["active_range_rad"])
        return PathPoint(body=body, kind=kind, location_m=(record["x"], record["y"], record["z"]),
                         coordinate=coordinate, active_range_rad=(min(lo, hi), max(lo, hi)))
    tables = tuple(simm_spline_table(record[f"{ax}_function"]["knots_x_rad"], record[f"{ax}_function"]["knots_y_m"])
                   for ax in "xyz")
    return PathPoint(body=body, kind=kind, coordinate=coordinate, location_tables=tables)


def _model_coordinate(opensim_name: str):
    """Model coordinate name and the sign relating it to the OpenSim coordinate."""
    if opensim_name == "hip_flexion_r":
        return "hip_flexion", 1.0
    if opensim_name == "knee_angle_r":
        return "knee_flexion", -1.0  # knee_flexion = -knee_angle_r
    if opensim_name == "ankle_angle_r":
        return "ankle_dorsiflexion", 1.0
    raise ValueError(f"unsupported path coordinate {opensim_name!r}")


def _rotate(axis, theta, p):
    """Rotate points ``p`` (n, 3) about unit ``axis`` by angles ``theta`` (n,); also return dR/dtheta p."""
    c = np.cos(theta)[:, None]
    s = np.sin(theta)[:, None]
    n = np.asarray(axis, dtype=float)
    cross = np.cross(n, p)
    dot = (p @ n)[:, None]
    rp = p * c + cross * s + n * dot * (1.0 - c)
    drp = -p * s + cross * c + n * dot * s
    return rp, drp


def _rotate_jacobian(axis, theta, jac):
    """Apply the rotation about ``axis`` by ``theta`` (n,) to each column of ``jac`` (n, 3, 3)."""
    out = np.empty_like(jac)
    for j in range(jac.shape[2]):
        out[:, :, j], _ = _rotate(axis, theta, jac[:, :, j])
    return out


_Z = (0.0, 0.0, 1.0)


def points_in_pelvis(point: PathPoint, skeleton: LegSkeleton, q, /, *, ankle_axis=_Z, clamp_moving_points=False):
    """Position of a path point in the pelvis frame and its Jacobian with respect to the joint coordinates.

    Parameters
    ----------
    point : PathPoint
    skeleton : LegSkeleton
    q : ndarray, shape (n, 3)
        ``(hip_flexion, knee_flexion, ankle_dorsiflexion)`` in rad (model signs).
    ankle_axis : 3 floats, keyword-only
        Ankle rotation axis in the tibia frame; z (default) is the model's planar ankle, the gait2392 oblique axis
        ``(-0.10501, -0.17402, 0.97913)`` reproduces OpenSim.
    clamp_moving_points : bool, keyword-only
        Freeze moving points outside the knee range of the Delp model (knee_angle_r in [-2.0943951, 0.17453293])
        as OpenSim does. False (default) continues the splines linearly, which keeps moment arms continuous at
        knee flexion beyond 120 deg (reached in cycling with a low saddle); both agree inside the range.

    Returns
    -------
    pos : ndarray, shape (n, 3)
        Position (m, unscaled leg).
    jac : ndarray, shape (n, 3, 3)
        ``jac[:, i, j] = d pos_i / d q_j`` (m/rad).

    Notes
    -----
    Each joint maps a child point to its parent as ``p_parent = o(q) + R(theta(q)) p_child``, hence
    ``dp_parent/dq_j = do/dq_j + R'(theta) p_child dtheta/dq_j + R dp_child/dq_j``. Hip: ``o = hip_in_pelvis``,
    ``theta = hip_flexion``; knee: ``o = (tx, ty, 0)``, ``theta = -knee_flexion``; ankle: ``o =
    ankle_in_tibia``, ``theta = ankle_dorsiflexion`` about ``ankle_axis``.
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    knee_angle = -q[:, 1]
    if point.kind is PointKind.MOVING:
        qk = knee_angle
        if clamp_moving_points:
            qk = np.clip(qk, -2.0943951, 0.17453293)
        pos = np.empty((n, 3))
        jac = np.zeros((n, 3, 3))
        for i, table in enumerate(point.location_tables):
            v, dv, _ = spline_values(table, qk)
            pos[:, i] = v
            inside = (knee_angle >= -2.0943951) & (knee_angle <= 0.17453293) if clamp_moving_points else True
            jac[:, i, 1] = np.where(inside, -dv, 0.0)  # d/d(knee_flexion) = -d/d(knee_angle_r)
    else:
        pos = np.broadcast_to(np.asarray(point.location_m, dtype=float), (n, 3)).copy()
        jac = np.zeros((n, 3, 3))
    body = point.body
    # toes -> calcn -> talus: rigid offsets (subtalar and mtp held at 0)
    if body == "toes":
        pos = pos + skeleton.toes_in_calcn_m
        body = "calcn"
    if body == "calcn":
        pos = pos + skeleton.calcn_in_talus_m
        body = "talus"
    if body == "talus":
        rp, drp = _rotate(ankle_axis, q[:, 2], pos)
        jac = _rotate_jacobian(ankle_axis, q[:, 2], jac)
        jac[:, :, 2] += drp
        pos = skeleton.ankle_in_tibia_m + rp
        body = "tibia"
    if body == "tibia":
        t = np.array([tibia_origin_in_femur(skeleton.knee.tx_table, skeleton.knee.ty_table, float(kf), 1.0)
                      for kf in q[:, 1]])
        rp, drp = _rotate(_Z, knee_angle, pos)
        jac = _rotate_jacobian(_Z, knee_angle, jac)
        jac[:, :, 1] += -drp  # theta = -knee_flexion
        jac[:, 0, 1] += t[:, 2]
        jac[:, 1, 1] += t[:, 3]
        pos = rp + np.stack([t[:, 0], t[:, 1], np.zeros(n)], axis=1)
        body = "femur"
    if body == "femur":
        rp, drp = _rotate(_Z, q[:, 0], pos)
        jac = _rotate_jacobian(_Z, q[:, 0], jac)
        jac[:, :, 0] += drp
        pos = skeleton.hip_in_pelvis_m + rp
    return pos, jac


def point_active(point: PathPoint, q, /):
    """Boolean (n,): whether the point is part of the path at postures ``q`` (n, 3)."""
    q = np.asarray(q, dtype=float)
    if point.kind is not PointKind.CONDITIONAL:
        return np.ones(q.shape[0], dtype=bool)
    v = q[:, COORDINATES.index(point.coordinate)]
    lo, hi = point.active_range_rad
    return (v >= lo - CONDITIONAL_TOLERANCE_RAD) & (v <= hi + CONDITIONAL_TOLERANCE_RAD)


def path_length_and_moment_arms(path: MusclePath, skeleton: LegSkeleton, q, /, *, scale=1.0, ankle_axis=_Z,
                                clamp_moving_points=False):
    """Exact musculotendon length and moment arms of one path at many postures.

    Parameters
    ----------
    path : MusclePath
    skeleton : LegSkeleton
    q : array_like, shape (n, 3)
        ``(hip_flexion, knee_flexion, ankle_dorsiflexion)`` in rad.
    scale : float, keyword-only
        Uniform geometric scale of the leg (lengths and moment arms scale by it).
    ankle_axis, clamp_moving_points
        See :func:`points_in_pelvis`.

    Returns
    -------
    length_m : ndarray, shape (n,)
    moment_arm_m : ndarray, shape (n, 3)
        ``r_j = -dL/dq_j`` (m/rad), columns in :data:`COORDINATES` order.

    Notes
    -----
    ``L = sum_k |p_{k+1} - p_k|`` over consecutive active points, and
    ``dL/dq_j = sum_k u_k . (dp_{k+1}/dq_j - dp_k/dq_j)`` with ``u_k`` the unit vector of segment k.
    Conditional points are frozen in or out (their switching is not differentiated: the length is continuous
    at a switch because the via points lie on the straight line there).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    length = np.zeros(n)
    dl = np.zeros((n, 3))
    prev_pos = prev_jac = None
    for point in path.points:
        pos, jac = points_in_pelvis(point, skeleton, q, ankle_axis=ankle_axis,
                                    clamp_moving_points=clamp_moving_points)
        active = point_active(point, q)
        if prev_pos is not None:
            seg = pos - prev_pos
            norm = np.linalg.norm(seg, axis=1)
            u = seg / np.maximum(norm, 1e-300)[:, None]  # guards inactive coincident points only
            dseg = np.einsum("ni,nij->nj", u, jac - prev_jac)
            length += np.where(active, norm, 0.0)
            dl += np.where(active[:, None], dseg, 0.0)
            prev_pos = np.where(active[:, None], pos, prev_pos)
            prev_jac = np.where(active[:, None, None], jac, prev_jac)
        else:
            prev_pos, prev_jac = pos, jac
    return scale * length, -scale * dl
