r"""Frames, angle zeros and sign rules: the one place they are defined.

Everything in cyclecli uses these conventions. Signs are flipped only at the boundaries (file readers and
writers, the model's internal joint coordinates), and each flip says why in a comment.

::

                 y (up)
                 ^
                 |        Global frame, viewed from the rider's RIGHT side.
                 |        x forward (direction of travel), y up, z = x cross y points
                 |        towards the viewer (out of the page, to the rider's right).
      rear  ------+------> x (forward)
                 |
                          crank angle theta (0 = top dead centre, TDC)
                 0 deg
                  o                theta increases CLOCKWISE in this view
           270 o  C  o 90 deg      (the direction of pedaling):
                  o                pedal spindle P = C + r (sin theta, cos theta)
                180 deg (BDC)

      Pedal angle phi: platform relative to horizontal, positive toe-up, i.e. counter-clockwise in this view
      (a rotation of +x towards +y).

           toe-up phi > 0        /
                              __/__   pedal platform; tangential axis t = (cos phi, sin phi),
                                      normal axis n = (-sin phi, cos phi) (out of the platform's top face).

Rules
-----
* SI units inside the code (m, s, kg, N, N m, rad). Degrees appear only at the edges (CLI options, on-disk
  tables, figures), always with the unit in the name: ``crank_angle_deg``.
* Planar rotations are counter-clockwise positive about +z *unless a quantity is defined otherwise here*:
  the crank angle is the exception (clockwise positive, the pedaling direction).
* Pedal forces are the force of the FOOT ON THE PEDAL. Global components: Fx positive forward, Fy positive up
  (pushing down gives Fy < 0). The pedal dynamometer measures the same force in the pedal frame as a tangential
  component Ft (along t) and a normal component Fn (along n).
* Crank torque is the torque the pedal force exerts on the crank about the crank spindle, positive in the
  direction of pedaling: ``T = r (Fx cos theta - Fy sin theta)``.
* Segment angles are absolute, measured counter-clockwise from +x, of the vector from the proximal to the
  distal end (thigh: hip -> knee, shank: knee -> ankle, foot: ankle -> pedal spindle).
* Intersegmental moments are the moments exerted by the proximal segment on the distal one at a joint,
  reported POSITIVE IN EXTENSION: hip extension, knee extension, ankle plantarflexion. In this view hip
  extension and ankle plantarflexion are clockwise (-z) moments on the distal segment and knee extension is a
  counter-clockwise (+z) moment on the shank; :data:`MOMENT_SIGN_FROM_CCW` holds these factors.
* Joint angles reported in tables: hip flexion (thigh forward of the pelvis vertical, positive = flexion),
  knee flexion (0 = straight, positive = flexion) and ankle angle (positive = dorsiflexion, 0 = foot at
  90 deg to the shank), see :func:`joint_angles_from_segments`.
* Arrays: time or crank-angle sample on axis 0; planar vectors are the last axis of length 2 (x, y).

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.80665
"""Standard gravity; acts along -y."""

MOMENT_SIGN_FROM_CCW = {"hip": -1.0, "knee": +1.0, "ankle": -1.0}
"""Factor turning a counter-clockwise (+z) moment on the distal segment into the 'positive in extension' sign."""

MARKERS = (
    "asis",
    "greater_trochanter",
    "lateral_epicondyle",
    "lateral_malleolus",
    "pedal_spindle",
    "crank_spindle",
)
"""Marker roles of a raw trial (right side, sagittal plane)."""

EXCITATION_GROUPS = ("PSOAS", "GMAX", "VAS", "HAMS", "SOL", "BFsh", "GAS", "RF", "TA")
"""The nine excitation groups of Neptune & Hull (1998), Table 1, in the order of the parameter vector."""

MUSCLE_NAMES = (
    "iliacus", "psoas", "gluteus_maximus", "adductor_magnus", "vastus_medialis", "vastus_intermedius",
    "vastus_lateralis", "medial_hamstrings", "biceps_femoris_long", "soleus", "other_plantarflexors",
    "biceps_femoris_short", "gastrocnemius", "rectus_femoris", "tibialis_anterior",
)
"""The 15 musculotendon actuators of one leg, in state-vector order (right leg 0..14, left leg 15..29); the muscle
data file's ``actuators`` must list them in this order."""

MUSCLE_GROUPS = (
    "PSOAS", "PSOAS", "GMAX", "GMAX", "VAS", "VAS", "VAS", "HAMS", "HAMS", "SOL", "SOL", "BFsh", "GAS", "RF", "TA",
)
"""Excitation group (one of :data:`EXCITATION_GROUPS`) of each actuator of :data:`MUSCLE_NAMES` (NH98 Table 1)."""

EMG_GROUP_OF = {"GMAX": "GMAX", "VAS": "VAS", "HAMS": "HAMS", "SOL": "SOL", "BFsh": "HAMS", "GAS": "GAS",
                "RF": "RF", "TA": "TA"}
"""Excitation group -> EMG group whose timing it tracks (NH98: BFsh tracks the HAMS timing; PSOAS has no EMG)."""

TRACKED_QUANTITIES = (
    "pedal_force_x",
    "pedal_force_y",
    "pedal_angle",
    "crank_torque",
    "ankle_moment",
    "knee_moment",
    "hip_moment",
)
"""Names of the tracked curves in target and result tables (their on-disk units: see ``QUANTITY_UNITS``)."""

QUANTITY_UNITS = {
    "pedal_force_x": "N",
    "pedal_force_y": "N",
    "pedal_angle": "deg",
    "crank_torque": "N m",
    "ankle_moment": "N m",
    "knee_moment": "N m",
    "hip_moment": "N m",
}
"""Units of the tracked quantities in on-disk tables and reports (pedal angle in degrees at the edge)."""


def pedal_spindle_position(crank_angle_rad, /, *, crank_length_m, crank_centre_xy=(0.0, 0.0)):
    """Pedal spindle position from the crank angle.

    Parameters
    ----------
    crank_angle_rad : array_like, shape (n,)
        Crank angle, 0 at top dead centre, positive in the pedaling direction (clockwise seen from the right).
    crank_length_m : float
        Crank arm length r.
    crank_centre_xy : array_like, shape (2,)
        Crank spindle position in the global frame.

    Returns
    -------
    ndarray, shape (n, 2)
        ``C + r (sin theta, cos theta)``.
    """
    th = np.asarray(crank_angle_rad, dtype=float)
    c = np.asarray(crank_centre_xy, dtype=float)
    return np.stack([c[0] + crank_length_m * np.sin(th), c[1] + crank_length_m * np.cos(th)], axis=-1)


def pedal_to_global(force_tangential_N, force_normal_N, /, *, pedal_angle_rad):
    """Rotate a pedal-frame force (tangential, normal) to global (Fx, Fy).

    Parameters
    ----------
    force_tangential_N, force_normal_N : array_like, shape (n,)
        Force of the foot on the pedal along the platform (towards the toe) and normal to it (out of the top face).
    pedal_angle_rad : array_like, shape (n,)
        Platform angle relative to horizontal, positive toe-up (counter-clockwise seen from the right).

    Returns
    -------
    ndarray, shape (n, 2)
        Global (Fx forward, Fy up).

    Notes
    -----
    ``Fx = Ft cos phi - Fn sin phi``, ``Fy = Ft sin phi + Fn cos phi``.
    """
    ft = np.asarray(force_tangential_N, dtype=float)
    fn = np.asarray(force_normal_N, dtype=float)
    c, s = np.cos(pedal_angle_rad), np.sin(pedal_angle_rad)
    return np.stack([ft * c - fn * s, ft * s + fn * c], axis=-1)


def global_to_pedal(force_xy_N, /, *, pedal_angle_rad):
    """Inverse of :func:`pedal_to_global`: returns ``(Ft, Fn)`` as an array of shape (n, 2)."""
    f = np.asarray(force_xy_N, dtype=float)
    c, s = np.cos(pedal_angle_rad), np.sin(pedal_angle_rad)
    return np.stack([f[..., 0] * c + f[..., 1] * s, -f[..., 0] * s + f[..., 1] * c], axis=-1)


def crank_torque(force_xy_N, /, *, crank_angle_rad, crank_length_m):
    """Crank torque of a pedal force, positive in the pedaling direction.

    Parameters
    ----------
    force_xy_N : array_like, shape (n, 2)
        Force of the foot on the pedal, global frame.
    crank_angle_rad : array_like, shape (n,)
        Crank angle (0 at TDC, clockwise positive seen from the right).
    crank_length_m : float
        Crank arm length r.

    Returns
    -------
    ndarray, shape (n,)
        ``T = r (Fx cos theta - Fy sin theta)`` in N m: minus the z-component of ``(P - C) x F``, because the
        pedaling direction is clockwise (-z) in the global frame.
    """
    f = np.asarray(force_xy_N, dtype=float)
    th = np.asarray(crank_angle_rad, dtype=float)
    return crank_length_m * (f[..., 0] * np.cos(th) - f[..., 1] * np.sin(th))


def joint_angles_from_segments(thigh_rad, shank_rad, foot_rad, /):
    """Reported joint angles from absolute segment angles.

    Parameters
    ----------
    thigh_rad, shank_rad, foot_rad : array_like
        Absolute angles of hip->knee, knee->ankle and ankle->pedal-spindle vectors (CCW from +x).

    Returns
    -------
    hip_flexion_rad, knee_flexion_rad, ankle_dorsiflexion_rad : ndarray
        Hip flexion = thigh angle + 90 deg (0 with the thigh pointing straight down, positive forward/up);
        knee flexion = thigh angle - shank angle (0 straight); ankle dorsiflexion = foot angle - shank angle -
        90 deg (0 with the ankle->pedal line at right angles to the shank, positive toe-up relative to the shank).
    """
    thigh = np.asarray(thigh_rad, dtype=float)
    shank = np.asarray(shank_rad, dtype=float)
    foot = np.asarray(foot_rad, dtype=float)
    hip = thigh + np.pi / 2.0
    knee = np.mod(thigh - shank + np.pi, 2 * np.pi) - np.pi
    ankle = np.mod(foot - shank - np.pi / 2.0 + np.pi, 2 * np.pi) - np.pi
    return hip, knee, ankle


def circular_difference_deg(a_deg, b_deg, /):
    """Signed circular difference ``a - b`` of crank angles, in degrees, in [-180, 180)."""
    return np.mod(np.asarray(a_deg, dtype=float) - np.asarray(b_deg, dtype=float) + 180.0, 360.0) - 180.0
