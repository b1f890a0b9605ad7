"""``process_trial``: a raw trial in, filtered and differentiated frames and crank cycles out.

The processing of Neptune & Hull (1998), each step a named parameter of :class:`ProcessConfig`:

1. Short gaps (NaN runs up to ``max_gap_fill_s``) are filled by the quintic spline through the valid samples;
   longer gaps, and gaps at either end, are errors.
2. Markers are low-pass filtered at ``marker_cutoff_hz`` (9 Hz), encoders at ``encoder_cutoff_hz`` and pedal
   forces at ``force_cutoff_hz`` (20 Hz), each at its own sample rate, zero-phase
   (:func:`cyclecli.processing.filters.lowpass`).
3. Velocities and accelerations are derivatives of a quintic spline through the filtered samples: markers at the
   video rate, encoder angles at the analog rate (differentiating before resampling keeps the interpolation
   kinks of step 5 out of the accelerations).
4. Pedal forces are rotated from the pedal frame to the global frame with the filtered pedal angle
   (:func:`cyclecli.conventions.pedal_to_global`); the hip joint centre is placed from the ASIS marker
   (:mod:`cyclecli.processing.hip`).
5. Analog quantities are linearly interpolated onto the video frame times (frames outside the analog record
   are dropped).
6. The crank angle is unwrapped, the record is cut at TDC into whole revolutions and resampled on the
   crank-angle grid (:func:`cyclecli.processing.cycles.cut_cycles`); cycles whose cadence or mean crank power
   deviates from the trial mean by more than a fraction are flagged (not accepted).

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Literal

import numpy as np

from cyclecli.conventions import MARKERS, crank_torque, pedal_to_global
from cyclecli.errors import UserInputError
from cyclecli.processing.cycles import TWO_PI, CycleTable, cut_cycles, unwrap_crank_angle
from cyclecli.processing.filters import FilterConvention, butterworth_sos, lowpass
from cyclecli.processing.hip import HipCentreModel, hip_joint_centre_from_asis
from cyclecli.processing.resample import linear_to_times, overlap_mask
from cyclecli.processing.splines import fill_gaps, find_gaps, spline_derivatives
from cyclecli.processing.trial import RawTrial, TrialChecks, TrialInfo

log = logging.getLogger(__name__)

POINTS = MARKERS + ("hip_joint_centre",)
"""Points of the processed time series: the six markers and the hip joint centre."""


@dataclasses.dataclass(frozen=True)
class ProcessConfig:
    """Parameters of :func:`process_trial` (the ``[process]`` table of a config TOML).

    Attributes
    ----------
    marker_cutoff_hz : float
        Low-pass cutoff of marker trajectories (9 Hz, Neptune & Hull 1998).
    encoder_cutoff_hz : float
        Low-pass cutoff of the crank and pedal angle encoders (20 Hz, ibid.).
    force_cutoff_hz : float
        Low-pass cutoff of the pedal forces (20 Hz, ibid.).
    filter_order : int
        Stated order of the zero-phase Butterworth (4, ibid.).
    filter_convention : FilterConvention
        How that order is realised (see :mod:`cyclecli.processing.filters`); default Winter's corrected
        2nd-order forward-backward filter.
    spline_degree : int
        Degree of the differentiating and gap-filling spline (5, quintic, ibid.).
    max_gap_fill_s : float
        Longest run of missing samples (number of samples / rate) that is filled, s.
    n_points : int
        Crank-angle grid points per revolution (100 -> 0, 3.6, ..., 356.4 deg).
    cycle_interpolation : {"cubic", "linear"}
        Interpolation used to resample cycles on the crank-angle grid.
    max_cadence_deviation : float
        Largest relative deviation of a cycle's cadence from the trial mean for the cycle to be accepted.
    max_power_deviation : float
        Same for the cycle's mean crank power.
    min_revolutions : float
        Shortest trial accepted, in crank revolutions.
    hip : HipCentreModel
        ASIS-offset hip joint centre model (Neptune & Hull 1995; Delp et al. 1990 offset).
    checks : TrialChecks
        Thresholds of the raw-data plausibility checks (applied by the reader).
    """

    marker_cutoff_hz: float = 9.0
    encoder_cutoff_hz: float = 20.0
    force_cutoff_hz: float = 20.0
    filter_order: int = 4
    filter_convention: FilterConvention = FilterConvention.WINTER
    spline_degree: int = 5
    max_gap_fill_s: float = 0.1
    n_points: int = 100
    cycle_interpolation: Literal["cubic", "linear"] = "cubic"
    max_cadence_deviation: float = 0.10
    max_power_deviation: float = 0.10
    min_revolutions: float = 2.0
    hip: HipCentreModel = HipCentreModel()
    checks: TrialChecks = TrialChecks()

    def __post_init__(self):
        for name in ("marker_cutoff_hz", "encoder_cutoff_hz", "force_cutoff_hz", "max_cadence_deviation",
                     "max_power_deviation", "min_revolutions"):
            if not getattr(self, name) > 0:
                raise UserInputError(f"must be > 0, got {getattr(self, name)}", key=f"process.{name}")
        if self.max_gap_fill_s < 0:
            raise UserInputError(f"must be >= 0, got {self.max_gap_fill_s}", key="process.max_gap_fill_s")
        if self.n_points < 4:
            raise UserInputError(f"must be >= 4, got {self.n_points}", key="process.n_points")
        if self.spline_degree not in (3, 5):
            raise UserInputError(f"must be 3 or 5, got {self.spline_degree}", key="process.spline_degree")
        if self.filter_order < 1 or (self.filter_convention is FilterConvention.WINTER and self.filter_order % 2):
            raise UserInputError(f"must be a positive (even, for the winter convention) integer, got "
                                 f"{self.filter_order}", key="process.filter_order")


@dataclasses.dataclass(frozen=True)
class ProcessedTrial:
    """Result of :func:`process_trial`.

    Attributes
    ----------
    info : TrialInfo
        The raw trial's metadata.
    timeseries : dict of str -> ndarray, shape (n_frames,)
        The columns of the processed time series (docs/design.md section 2), SI, in file order.
    cycles : CycleTable
        Every time-series column except ``cycle_index`` on the crank-angle grid, per whole cycle.
    cadence_rpm, mean_power_W : ndarray, shape (n_cycles,)
        Per cycle: cadence and mean right-crank power ``(1 / T) int tau omega dt``.
    cadence_ok, power_ok : ndarray of bool, shape (n_cycles,)
        Within ``max_cadence_deviation`` / ``max_power_deviation`` of the trial mean.
    hip_range_m : ndarray, shape (2,)
        Peak-to-peak motion (x, y) of the hip joint centre over the trial, m (the model fixes the hip).
    hip_mean_m : ndarray, shape (2,)
        Mean hip joint centre position, m.
    n_frames_dropped : int
        Video frames outside the analog record, dropped.
    filled_gaps : tuple of str
        Descriptions of the gaps filled by spline.
    """

    info: TrialInfo
    timeseries: dict
    cycles: CycleTable
    cadence_rpm: np.ndarray
    mean_power_W: np.ndarray
    cadence_ok: np.ndarray
    power_ok: np.ndarray
    hip_range_m: np.ndarray
    hip_mean_m: np.ndarray
    n_frames_dropped: int = 0
    filled_gaps: tuple = ()

    @property
    def accepted(self) -> np.ndarray:
        """Cycles within both the cadence and the power tolerance, bool (n_cycles,)."""
        return self.cadence_ok & self.power_ok

    @property
    def n_cycles(self) -> int:
        """Number of whole cycles."""
        return self.cycles.n_cycles

    @property
    def n_accepted(self) -> int:
        """Number of accepted cycles."""
        return int(np.count_nonzero(self.accepted))

    def summary(self) -> dict:
        """Counts and hip motion, JSON-ready (written into the processed files' metadata)."""
        return {
            "n_cycles": self.n_cycles,
            "n_accepted": self.n_accepted,
            "n_rejected_cadence": int(np.count_nonzero(~self.cadence_ok)),
            "n_rejected_power": int(np.count_nonzero(~self.power_ok)),
            "mean_cadence_rpm": float(np.mean(self.cadence_rpm)),
            "mean_power_W": float(np.mean(self.mean_power_W)),
            "hip_joint_centre_range_m": {"x": float(self.hip_range_m[0]), "y": float(self.hip_range_m[1])},
            "hip_joint_centre_mean_m": {"x": float(self.hip_mean_m[0]), "y": float(self.hip_mean_m[1])},
            "n_frames_dropped": int(self.n_frames_dropped),
            "filled_gaps": list(self.filled_gaps),
        }


DEFAULT_PROCESS_CONFIG = ProcessConfig()  # a module-level default (frozen), not a call in a signature


def process_trial(raw: RawTrial, /, *, config: ProcessConfig = DEFAULT_PROCESS_CONFIG) -> ProcessedTrial:
    """Filter, differentiate, resample and cut a raw trial into crank cycles (see the module docstring).

    Parameters
    ----------
    raw : RawTrial
        Raw trial in SI units (from :func:`cyclecli.io.trial.read_trial`).
    config : ProcessConfig
        Processing parameters.

    Returns
    -------
    ProcessedTrial

    Raises
    ------
    UserInputError
        For gaps too long to fill or at the ends, a crank turning backwards or stopping, a trial shorter than
        ``min_revolutions``, or no whole cycle; the message names the file and the column.
    """
    cfg = config
    filled: list[str] = []
    tv = np.asarray(raw.video_time_s, dtype=float)
    ta = np.asarray(raw.analog_time_s, dtype=float)
    fs_v, fs_a = float(raw.video_rate_hz), float(raw.analog_rate_hz)
    filt = {"order": cfg.filter_order, "convention": cfg.filter_convention}
    for key, fc, fs, rate_key in (("marker_cutoff_hz", cfg.marker_cutoff_hz, fs_v, "video_rate_hz"),
                                  ("encoder_cutoff_hz", cfg.encoder_cutoff_hz, fs_a, "analog_rate_hz"),
                                  ("force_cutoff_hz", cfg.force_cutoff_hz, fs_a, "analog_rate_hz")):
        try:
            butterworth_sos(cutoff_hz=fc, fs_hz=fs, **filt)
        except ValueError as exc:
            raise UserInputError(f"{fc:g} Hz cannot be used with the {rate_key} of {raw.info.trial_id} "
                                 f"({fs:g} Hz): {exc}", key=f"process.{key}") from None

    # --- markers at the video rate
    marker_pos = {}
    for role in MARKERS:
        xy = _filled(raw, role, tv, np.asarray(raw.markers[role], dtype=float), fs_v, cfg, filled)
        marker_pos[role] = lowpass(xy, cutoff_hz=cfg.marker_cutoff_hz, fs_hz=fs_v, **filt)
    marker_pos["hip_joint_centre"] = hip_joint_centre_from_asis(marker_pos["asis"], height_m=raw.info.height_m,
                                                                model=cfg.hip)
    marker_der = {p: spline_derivatives(tv, marker_pos[p], degree=cfg.spline_degree) for p in POINTS}

    # --- analog channels at the analog rate
    crank_src = raw.source("crank_angle")
    theta_raw = np.asarray(raw.analog["crank_angle"], dtype=float).copy()
    ok = np.isfinite(theta_raw)
    theta_raw[ok] = unwrap_crank_angle(theta_raw[ok])
    theta = _filled(raw, "crank_angle", ta, theta_raw, fs_a, cfg, filled)
    if theta[-1] < theta[0]:
        raise UserInputError(
            f"the crank turns backwards (angle falls by {np.degrees(theta[0] - theta[-1]):.0f} deg over the "
            "trial); the crank angle must increase in the pedaling direction (clockwise seen from the right)",
            path=crank_src.path, key=crank_src.label)
    theta = lowpass(theta, cutoff_hz=cfg.encoder_cutoff_hz, fs_hz=fs_a, **filt)
    crank = spline_derivatives(ta, theta, degree=cfg.spline_degree)
    _check_forward(crank.velocity, ta, crank_src)

    phi = np.asarray(raw.analog["pedal_angle"], dtype=float).copy()
    ok = np.isfinite(phi)
    phi[ok] = np.unwrap(phi[ok])
    phi = _filled(raw, "pedal_angle", ta, phi, fs_a, cfg, filled)
    phi = phi - TWO_PI * np.round(np.median(phi) / TWO_PI)  # pedal angle relative to horizontal, near 0
    phi = lowpass(phi, cutoff_hz=cfg.encoder_cutoff_hz, fs_hz=fs_a, **filt)
    pedal = spline_derivatives(ta, phi, degree=cfg.spline_degree)

    forces = {}
    for role in ("pedal_force_tangential", "pedal_force_normal"):
        f = _filled(raw, role, ta, np.asarray(raw.analog[role], dtype=float), fs_a, cfg, filled)
        forces[role] = lowpass(f, cutoff_hz=cfg.force_cutoff_hz, fs_hz=fs_a, **filt)
    f_xy = pedal_to_global(forces["pedal_force_tangential"], forces["pedal_force_normal"],
                           pedal_angle_rad=pedal.value)

    # --- onto the video frames inside the analog record
    keep = overlap_mask(tv, ta)
    n_dropped = int(np.count_nonzero(~keep))
    if n_dropped:
        log.info("%s: %d video frame(s) outside the analog record [%.3f, %.3f] s dropped",
                 raw.info.trial_id, n_dropped, ta[0], ta[-1])
    t = tv[keep]
    if t.size < 2 * cfg.spline_degree:
        src = raw.source("video")
        raise UserInputError(f"only {t.size} video frames overlap the analog record "
                             f"[{ta[0]:.3f}, {ta[-1]:.3f}] s; check the time stamps of both files",
                             path=src.path, key="time_s")
    analog = np.column_stack([crank.value, crank.velocity, crank.acceleration, pedal.value, pedal.velocity,
                              pedal.acceleration, forces["pedal_force_tangential"], forces["pedal_force_normal"],
                              f_xy[:, 0], f_xy[:, 1]])
    av = linear_to_times(ta, analog, t)

    revolutions = (av[-1, 0] - av[0, 0]) / TWO_PI
    if revolutions < cfg.min_revolutions:
        raise UserInputError(
            f"the trial covers {revolutions:.2f} crank revolutions; at least process.min_revolutions = "
            f"{cfg.min_revolutions:g} are needed (is the crank angle in the stated unit?)",
            path=crank_src.path, key=crank_src.label)

    _check_encoder_against_markers(av[:, 0], marker_pos, keep, crank_src, cfg)

    ts = {"time_s": t,
          "crank_angle_rad": av[:, 0], "crank_angular_velocity_rad_s": av[:, 1],
          "crank_angular_acceleration_rad_s2": av[:, 2],
          "pedal_angle_rad": av[:, 3], "pedal_angular_velocity_rad_s": av[:, 4],
          "pedal_angular_acceleration_rad_s2": av[:, 5],
          "pedal_force_tangential_N": av[:, 6], "pedal_force_normal_N": av[:, 7],
          "pedal_force_x_N": av[:, 8], "pedal_force_y_N": av[:, 9]}
    for p in POINTS:
        d = marker_der[p]
        for comp, j in (("x", 0), ("y", 1)):
            ts[f"{p}_{comp}_m"] = d.value[keep, j]
        for comp, j in (("vx", 0), ("vy", 1)):
            ts[f"{p}_{comp}_m_s"] = d.velocity[keep, j]
        for comp, j in (("ax", 0), ("ay", 1)):
            ts[f"{p}_{comp}_m_s2"] = d.acceleration[keep, j]

    torque = crank_torque(av[:, 8:10], crank_angle_rad=av[:, 0], crank_length_m=raw.info.crank_length_m)
    cyc = cut_cycles(t, ts["crank_angle_rad"], {**ts, "_crank_torque_Nm": torque}, n_points=cfg.n_points,
                     kind=cfg.cycle_interpolation)
    if cyc.n_cycles == 0:
        raise UserInputError("no whole crank revolution (TDC to TDC) in the trial", path=crank_src.path,
                             key=crank_src.label)
    torque_grid = cyc.columns.pop("_crank_torque_Nm")
    ts["cycle_index"] = cyc.frame_cycle_index.astype(np.int64)

    # mean power = (1/T) int tau omega dt = (1/T) int tau dtheta; the periodic rectangle rule on the uniform
    # angle grid is spectrally accurate for a smooth periodic tau(theta)
    duration = cyc.end_time_s - cyc.start_time_s
    power = torque_grid.sum(axis=1) * (TWO_PI / cfg.n_points) / duration
    cadence = cyc.cadence_rpm
    cadence_ok = np.abs(cadence / np.mean(cadence) - 1.0) <= cfg.max_cadence_deviation
    mean_p = np.mean(power)
    power_ok = (np.abs(power / mean_p - 1.0) <= cfg.max_power_deviation if mean_p > 0
                else np.zeros(power.shape, dtype=bool))
    if mean_p <= 0:
        log.warning("%s: mean crank power %.1f W is not positive; no cycle is accepted", raw.info.trial_id,
                    mean_p)

    hjc = np.column_stack([ts["hip_joint_centre_x_m"], ts["hip_joint_centre_y_m"]])
    hip_range = np.ptp(hjc, axis=0)
    result = ProcessedTrial(info=raw.info, timeseries=ts, cycles=cyc, cadence_rpm=cadence, mean_power_W=power,
                            cadence_ok=cadence_ok, power_ok=power_ok, hip_range_m=hip_range,
                            hip_mean_m=hjc.mean(axis=0), n_frames_dropped=n_dropped, filled_gaps=tuple(filled))
    log.info("%s: %d whole cycles, %d accepted (%d off in cadence, %d off in power, tolerance %g / %g); "
             "mean %.1f rpm, %.1f W; hip joint centre moved %.1f mm in x and %.1f mm in y",
             raw.info.trial_id, result.n_cycles, result.n_accepted, np.count_nonzero(~cadence_ok),
             np.count_nonzero(~power_ok), cfg.max_cadence_deviation, cfg.max_power_deviation, np.mean(cadence),
             mean_p, 1e3 * hip_range[0], 1e3 * hip_range[1])
    return result


def _filled(raw: RawTrial, role: str, t, x, fs_hz: float, cfg: ProcessConfig, filled: list) -> np.ndarray:
    """``x`` with short interior NaN gaps filled by spline; UserInputError for long or edge gaps."""
    rows = x.reshape(x.shape[0], -1)
    missing = ~np.all(np.isfinite(rows), axis=1)
    if not missing.any():
        return x
    src = raw.source(role)
    gaps = find_gaps(missing, time_s=t)
    period = 1.0 / fs_hz
    n = t.size
    for g in gaps:
        dur = g.duration_s(sample_period_s=period)
        where = f"{g.stop - g.start} missing sample(s) of '{role}' from t = {g.start_time_s:.3f} to " \
                f"{g.end_time_s:.3f} s"
        if g.start == 0 or g.stop == n:
            end = "start" if g.start == 0 else "end"
            raise UserInputError(f"{where}, at the {end} of the record: a gap at an end cannot be filled without "
                                 "extrapolating; trim the trial", path=src.path, key=src.label)
        if dur > cfg.max_gap_fill_s + 1e-9:
            raise UserInputError(f"{where} ({dur:.3f} s); gaps up to process.max_gap_fill_s = "
                                 f"{cfg.max_gap_fill_s:g} s are filled, longer ones are errors",
                                 path=src.path, key=src.label)
    if np.count_nonzero(~missing) <= cfg.spline_degree:
        raise UserInputError("too few valid samples to fill gaps", path=src.path, key=src.label)
    out = fill_gaps(t, x, gaps=gaps, degree=cfg.spline_degree)
    for g in gaps:
        msg = (f"{raw.info.trial_id}: filled {g.stop - g.start} missing sample(s) of '{role}' ({src.label}) "
               f"from t = {g.start_time_s:.3f} to {g.end_time_s:.3f} s by quintic spline")
        log.warning(msg)
        filled.append(msg)
    return out


def _check_forward(omega, t, src) -> None:
    """UserInputError if the filtered crank angular velocity is not positive everywhere."""
    bad = omega <= 0
    if not bad.any():
        return
    g = find_gaps(bad, time_s=t)[0]
    raise UserInputError(
        f"the crank stops or turns backwards from t = {g.start_time_s:.3f} to {g.end_time_s:.3f} s (filtered "
        f"angular velocity down to {np.degrees(omega.min()):.1f} deg/s); steady pedaling is required",
        path=src.path, key=src.label)


def _check_encoder_against_markers(theta, marker_pos, keep, src, cfg: ProcessConfig) -> None:
    """UserInputError if the encoder crank angle disagrees with the spindle markers' crank angle."""
    d = marker_pos["pedal_spindle"][keep] - marker_pos["crank_spindle"][keep]
    theta_markers = np.arctan2(d[:, 0], d[:, 1])  # P - C = r (sin theta, cos theta), conventions.py
    diff = np.degrees(np.angle(np.exp(1j * (theta_markers - theta))))
    med = float(np.median(np.abs(diff)))
    if med > cfg.checks.max_crank_angle_disagreement_deg:
        raise UserInputError(
            f"the encoder crank angle differs from the crank angle of the pedal-spindle marker about the "
            f"crank-spindle marker by {med:.1f} deg (median; signed median {np.median(diff):+.1f} deg, tolerance "
            f"process.checks.max_crank_angle_disagreement_deg = {cfg.checks.max_crank_angle_disagreement_deg:g}): "
            "the encoder zero must be at TDC and the angle must increase in the pedaling direction, with x "
            "forward and y up", path=src.path, key=src.label)
