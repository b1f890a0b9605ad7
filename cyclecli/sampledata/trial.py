r"""One synthetic trial: sampled, noisy "measurements" and the noise-free ground truth.

The measurements imitate the instrumentation of Neptune & Hull (1998): sagittal markers on the right side
(video), and a crank encoder, a pedal encoder and a two-component pedal dynamometer (analog).

Sampling
    Analogs at 100 Hz in both variants: "The encoder and pedal force data were collected simultaneously with
    the video data at 100 Hz" (Neptune & Hull 1998, data collection). Video: the CSV variant at 60 Hz (an
    estimate, a common rate of the video systems of the time, kept so that the CSV trials and every number
    derived from them do not move); the C3D variant at 100 Hz, the sentence read literally, which is also an
    integer ratio (1 analog sample per frame) as a C3D file needs. The C3D variant shares the analogs of the
    CSV variant sample for sample and has its own marker samples (own noise).
Noise
    Markers: independent Gaussian, SD 1 mm per coordinate (sagittal digitisation error of the order of a
    millimetre). Pedal forces: Gaussian, SD 2 N per component. Encoders: quantised to 0.1 deg (a 3600-count
    optical encoder); the crank angle is written wrapped to [0, 360) deg.

The ground truth is sampled at the video rate without noise: exact kinematics, the pedal force in the global
and pedal frames, the crank torque and power, and the joint moments of :mod:`.truth`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cyclecli.conventions import GRAVITY_M_S2, crank_torque, joint_angles_from_segments, pedal_to_global
from cyclecli.inverse.anthropometry import LegSegments, dempster_leg
from cyclecli.processing.hip import asis_from_hip_joint_centre
from cyclecli.sampledata.cohort import Rider
from cyclecli.sampledata.motion import crank_angle as crank_angle_motion
from cyclecli.sampledata.motion import leg_kinematics, pedal_angle, pedal_force, power_scale
from cyclecli.sampledata.truth import lagrange_joint_moments, leg_mechanical_energy

MARKER_POINTS = {
    "asis": "asis",
    "greater_trochanter": "greater_trochanter",
    "lateral_epicondyle": "knee",
    "lateral_malleolus": "ankle",
    "pedal_spindle": "pedal_spindle",
    "crank_spindle": "crank_spindle",
}
"""Marker role -> the truth point it sits on (lateral epicondyle = knee centre, malleolus = ankle centre)."""

ANALOG_CHANNELS = ("crank_angle", "pedal_angle", "pedal_force_normal", "pedal_force_tangential")
"""Analog channel roles, in file order."""


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise of the synthetic instruments (see the module docstring for the choices)."""

    marker_sd_m: float = 0.001
    force_sd_N: float = 2.0
    crank_encoder_resolution_deg: float = 0.1
    pedal_encoder_resolution_deg: float = 0.1


@dataclasses.dataclass(frozen=True)
class SamplingSpec:
    """Sampling of the synthetic trial.

    Neptune & Hull (1998), data collection: "The encoder and pedal force data were collected simultaneously with
    the video data at 100 Hz". The analogs are at 100 Hz in both variants. The video rate is not stated apart
    from that sentence: the CSV variant keeps 60 Hz (an estimate, a common rate of the video systems of the time,
    kept so that the shipped CSV trials and every number derived from them stay as they were); the C3D variant
    reads the sentence literally, video at 100 Hz, which is also what C3D needs (an integer number of analog
    samples per video frame: 100 Hz analogs cannot go with 60 Hz video in one C3D file).
    """

    duration_s: float = 10.0
    video_rate_hz: float = 60.0
    analog_rate_hz: float = 100.0
    c3d_video_rate_hz: float = 100.0


@dataclasses.dataclass(frozen=True)
class SyntheticTrial:
    """A sampled trial.

    Attributes
    ----------
    rider : Rider
    trial_id : str
    segments : LegSegments
        Dempster/Winter parameters used for the ground truth.
    normal_force_scale : float
        Factor applied to the normal force shape to meet the rider's power (:func:`.motion.power_scale`).
    video : dict
        ``"time_s"`` (n,) and marker role -> noisy positions (n, 2), metres.
    analog : dict
        ``"time_s"`` and the channels of :data:`ANALOG_CHANNELS` (angles in deg, forces in N), at the analog
        rate (both variants).
    video_c3d : dict
        Like ``video``, at the C3D video rate (its own noise draws, made after all others of the trial, so the
        CSV variant does not depend on the C3D one).
    truth : dict
        Column name (with unit suffix) -> noise-free array (n,) at the video times.
    """

    rider: Rider
    trial_id: str
    segments: LegSegments
    normal_force_scale: float
    sampling: SamplingSpec
    noise: NoiseSpec
    video: dict
    analog: dict
    video_c3d: dict
    truth: dict


def rider_segments(rider: Rider, /) -> LegSegments:
    """Dempster/Winter segment parameters of ``rider`` (thigh, shank, foot = ankle -> pedal spindle)."""
    return dempster_leg(body_mass_kg=rider.mass_kg, thigh_length_m=rider.thigh_length_m,
                        shank_length_m=rider.shank_length_m, foot_length_m=rider.foot_length_m)


def _quantise(x, step):
    return np.round(np.asarray(x) / step) * step


def _analog_channels(time_s, rider: Rider, scale: float, noise: NoiseSpec, rng: np.random.Generator):
    crank = crank_angle_motion(time_s, rider=rider)
    th = crank[0]
    ph = pedal_angle(time_s, crank, rider=rider)[0]
    ft, fn = pedal_force(th, time_s, rider=rider, normal_scale=scale)
    n = time_s.size
    return {
        "time_s": time_s,
        "crank_angle": np.mod(_quantise(np.rad2deg(th), noise.crank_encoder_resolution_deg), 360.0),
        "pedal_angle": _quantise(np.rad2deg(ph), noise.pedal_encoder_resolution_deg),
        "pedal_force_normal": fn + noise.force_sd_N * rng.standard_normal(n),
        "pedal_force_tangential": ft + noise.force_sd_N * rng.standard_normal(n),
    }


def truth_columns(time_s, /, *, rider: Rider, segments: LegSegments, normal_force_scale: float,
                  gravity_m_s2: float = GRAVITY_M_S2) -> dict:
    """Noise-free ground truth of ``rider`` at ``time_s`` as named columns (SI, unit suffixes).

    Returns
    -------
    dict
        ``time_s``; crank and pedal angles with rates and accelerations; for the points ``hip_joint_centre``,
        ``knee``, ``ankle``, ``pedal_spindle``, ``crank_spindle``, ``greater_trochanter`` and ``asis``: position,
        velocity and acceleration (``_x_m``, ``_vx_m_s``, ``_ax_m_s2``, ...); thigh, shank and foot angles with
        rates and accelerations; hip flexion, knee flexion, ankle dorsiflexion; pedal force (global and pedal
        frame), crank torque and crank power; hip, knee and ankle moments (extension positive) and powers;
        the leg's mechanical energy.
    """
    t = np.asarray(time_s, dtype=float)
    kin = leg_kinematics(t, rider=rider)
    th, th_t, th_tt = kin.crank
    ph, ph_t, ph_tt = kin.pedal
    ft, fn = pedal_force(th, t, rider=rider, normal_scale=normal_force_scale)
    f_xy = pedal_to_global(ft, fn, pedal_angle_rad=ph)
    torque = crank_torque(f_xy, crank_angle_rad=th, crank_length_m=rider.crank_length_m)
    names = ("thigh", "shank", "foot")
    q = np.stack([kin.segments[s][0] for s in names], axis=-1)
    qd = np.stack([kin.segments[s][1] for s in names], axis=-1)
    qdd = np.stack([kin.segments[s][2] for s in names], axis=-1)
    hip = kin.points["hip"]
    mom = lagrange_joint_moments(q, qd, qdd, segments=segments, pedal_force_xy_N=f_xy,
                                 hip_acceleration_m_s2=hip.acc, gravity_m_s2=gravity_m_s2)
    energy = leg_mechanical_energy(hip.pos, hip.vel, q, qd, segments=segments, gravity_m_s2=gravity_m_s2)
    cols = {
        "time_s": t,
        "crank_angle_rad": th, "crank_angular_velocity_rad_s": th_t, "crank_angular_acceleration_rad_s2": th_tt,
        "pedal_angle_rad": ph, "pedal_angular_velocity_rad_s": ph_t, "pedal_angular_acceleration_rad_s2": ph_tt,
    }
    asis = asis_from_hip_joint_centre(hip.pos, height_m=rider.height_m)
    pts = {"hip_joint_centre": kin.points["hip"], "knee": kin.points["knee"], "ankle": kin.points["ankle"],
           "pedal_spindle": kin.points["pedal"], "crank_spindle": kin.points["crank"],
           "greater_trochanter": kin.points["greater_trochanter"]}
    for name, p in pts.items():
        for j, ax in enumerate("xy"):
            cols[f"{name}_{ax}_m"] = p.pos[:, j]
            cols[f"{name}_v{ax}_m_s"] = p.vel[:, j]
            cols[f"{name}_a{ax}_m_s2"] = p.acc[:, j]
    for j, ax in enumerate("xy"):   # the ASIS moves with the (non-rotating) pelvis, i.e. with the hip centre
        cols[f"asis_{ax}_m"] = asis[:, j]
        cols[f"asis_v{ax}_m_s"] = hip.vel[:, j]
        cols[f"asis_a{ax}_m_s2"] = hip.acc[:, j]
    for i, s in enumerate(names):
        cols[f"{s}_angle_rad"] = q[:, i]
        cols[f"{s}_angular_velocity_rad_s"] = qd[:, i]
        cols[f"{s}_angular_acceleration_rad_s2"] = qdd[:, i]
    hip_flex, knee_flex, ankle_df = joint_angles_from_segments(q[:, 0], q[:, 1], q[:, 2])
    cols.update({
        "hip_flexion_rad": hip_flex, "knee_flexion_rad": knee_flex, "ankle_dorsiflexion_rad": ankle_df,
        "pedal_force_x_N": f_xy[:, 0], "pedal_force_y_N": f_xy[:, 1],
        "pedal_force_tangential_N": ft, "pedal_force_normal_N": fn,
        "crank_torque_Nm": torque, "crank_power_W": torque * th_t,
        "hip_moment_Nm": mom.hip_moment_Nm, "knee_moment_Nm": mom.knee_moment_Nm,
        "ankle_moment_Nm": mom.ankle_moment_Nm,
        "hip_power_W": mom.hip_power_W, "knee_power_W": mom.knee_power_W, "ankle_power_W": mom.ankle_power_W,
        "leg_energy_J": energy,
    })
    return cols


# module-level defaults (frozen), not calls in a signature
DEFAULT_SAMPLING = SamplingSpec()
DEFAULT_NOISE = NoiseSpec()


def synthesize_trial(rider: Rider, /, *, rng: np.random.Generator, trial_id: str | None = None,
                     sampling: SamplingSpec = DEFAULT_SAMPLING, noise: NoiseSpec = DEFAULT_NOISE) -> SyntheticTrial:
    """Sample one trial of ``rider``: noisy markers and analogs, and the noise-free truth.

    Parameters
    ----------
    rider : Rider
    rng : numpy.random.Generator
        Source of the measurement noise.
    trial_id : str, optional
        Default ``"<subject_id>_T1"``.
    sampling : SamplingSpec
    noise : NoiseSpec

    Returns
    -------
    SyntheticTrial
    """
    trial_id = trial_id or f"{rider.subject_id}_T1"
    segments = rider_segments(rider)
    scale = power_scale(rider, duration_s=sampling.duration_s)
    t_video = np.arange(int(round(sampling.duration_s * sampling.video_rate_hz))) / sampling.video_rate_hz
    truth = truth_columns(t_video, rider=rider, segments=segments, normal_force_scale=scale)
    n = t_video.size
    video = {"time_s": t_video}
    for role, point in MARKER_POINTS.items():
        xy = np.stack([truth[f"{point}_x_m"], truth[f"{point}_y_m"]], axis=-1)
        video[role] = xy + noise.marker_sd_m * rng.standard_normal((n, 2))
    t_an = np.arange(int(round(sampling.duration_s * sampling.analog_rate_hz))) / sampling.analog_rate_hz
    analog = _analog_channels(t_an, rider, scale, noise, rng)
    t_c3d = np.arange(int(round(sampling.duration_s * sampling.c3d_video_rate_hz))) / sampling.c3d_video_rate_hz
    truth_c3d = truth_columns(t_c3d, rider=rider, segments=segments, normal_force_scale=scale)
    video_c3d = {"time_s": t_c3d}
    for role, point in MARKER_POINTS.items():
        xy = np.stack([truth_c3d[f"{point}_x_m"], truth_c3d[f"{point}_y_m"]], axis=-1)
        video_c3d[role] = xy + noise.marker_sd_m * rng.standard_normal((t_c3d.size, 2))
    return SyntheticTrial(rider=rider, trial_id=trial_id, segments=segments, normal_force_scale=scale,
                          sampling=sampling,
                          noise=noise, video=video, analog=analog, video_c3d=video_c3d, truth=truth)
