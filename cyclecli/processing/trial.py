"""In-memory raw trial: metadata and channels as numpy arrays in SI units.

The readers in :mod:`cyclecli.io.trial` build a :class:`RawTrial` from CSV, Parquet or C3D files (the format of
docs/design.md section 1) and convert units at that boundary; everything here is SI (m, s, rad, N).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from cyclecli.conventions import MARKERS

ANALOG_CHANNELS = ("crank_angle", "pedal_angle", "pedal_force_normal", "pedal_force_tangential")
"""Analog channel roles of a raw trial."""


@dataclasses.dataclass(frozen=True)
class TrialInfo:
    """The ``[trial]`` table of a raw trial's metadata TOML (docs/design.md section 1).

    ``video_rate_hz`` and ``analog_rate_hz`` are required for CSV and Parquet trials; for C3D trials they are
    read from the C3D file and, if also given here, must agree with it.
    """

    subject_id: str
    trial_id: str
    height_m: float
    mass_kg: float
    crank_length_m: float
    side: Literal["right"] = "right"
    target_cadence_rpm: float | None = None
    target_power_W: float | None = None
    video_rate_hz: float | None = None
    analog_rate_hz: float | None = None


@dataclasses.dataclass(frozen=True)
class TrialChecks:
    """Thresholds of the plausibility checks on raw trials (all documented in docs/data-formats.md).

    Attributes
    ----------
    rate_tolerance : float
        Largest relative difference between the stated sample rate and the rate of the time stamps
        (``(n - 1) / (t_last - t_first)``); 0.01 = 1 %.
    max_interval_ratio : float
        Largest ratio of one sampling interval to the median interval (a larger one means dropped frames); the
        smallest allowed is its inverse.
    max_marker_coordinate_m : float
        Largest plausible |marker coordinate| (m) in a lab frame; values beyond it with markers declared in m
        mean the file is in mm (a factor 1000).
    crank_length_tolerance : float
        Largest relative difference between the median pedal-spindle to crank-spindle marker distance and
        ``crank_length_m``; catches a wrong marker unit in either direction and swapped marker columns.
    max_force_N : float
        Largest plausible |pedal force component| (N); seated pedaling stays below about 1500 N, sprinting
        below about 2500 N, so 5000 N means a wrong unit or raw amplifier counts.
    min_peak_force_N : float
        Smallest plausible peak |pedal force| over a trial (N); pedaling at 100-400 W gives peaks of 200-600 N,
        so a peak below 20 N means the file is in kN (or the channel is dead).
    max_crank_angle_disagreement_deg : float
        Largest median |difference| (deg) between the encoder crank angle and the crank angle of the
        pedal-spindle marker about the crank-spindle marker, ``atan2(Px - Cx, Py - Cy)`` (checked by
        ``process_trial`` on the filtered data). A larger one means an encoder zero away from TDC, an encoder
        counting the other way, or a lab frame whose x axis does not point forward.
    """

    rate_tolerance: float = 0.01
    max_interval_ratio: float = 1.5
    max_marker_coordinate_m: float = 5.0
    crank_length_tolerance: float = 0.2
    max_force_N: float = 5000.0
    min_peak_force_N: float = 20.0
    max_crank_angle_disagreement_deg: float = 10.0


@dataclasses.dataclass(frozen=True)
class ChannelSource:
    """Where a channel came from, for error messages: the file and the column(s) or C3D label."""

    path: str
    label: str


@dataclasses.dataclass(frozen=True)
class RawTrial:
    """A raw trial in SI units.

    Attributes
    ----------
    info : TrialInfo
        Subject and trial metadata.
    video_time_s : ndarray, shape (n,)
        Video frame times, s.
    markers : dict of str -> ndarray, shape (n, 2)
        Marker role (:data:`cyclecli.conventions.MARKERS`) -> sagittal (x, y) in m; NaN where missing.
    analog_time_s : ndarray, shape (m,)
        Analog sample times, s.
    analog : dict of str -> ndarray, shape (m,)
        ``crank_angle`` (rad, wrapped or continuous), ``pedal_angle`` (rad), ``pedal_force_normal`` and
        ``pedal_force_tangential`` (N, force of the foot on the pedal, pedal frame); NaN where missing.
    video_rate_hz, analog_rate_hz : float
        Nominal sample rates (checked against the time stamps by the reader).
    sources : dict of str -> ChannelSource
        Role -> file and column/label, plus ``"metadata"`` (the TOML), ``"video"`` and ``"analog"`` (the files).
    input_sha256 : dict of str -> str
        Input file path -> SHA-256, for provenance.
    events : tuple of (str, str, float)
        ``(context, label, time_s)`` of the events recorded with the trial (C3D ``EVENT`` group), passed through
        to the outputs; empty for CSV and Parquet trials.
    """

    info: TrialInfo
    video_time_s: np.ndarray
    markers: dict
    analog_time_s: np.ndarray
    analog: dict
    video_rate_hz: float
    analog_rate_hz: float
    sources: dict = dataclasses.field(default_factory=dict)
    input_sha256: dict = dataclasses.field(default_factory=dict)
    events: tuple = ()

    def source(self, role: str) -> ChannelSource:
        """File and column/label of a channel role (or of ``"metadata"``, ``"video"``, ``"analog"``)."""
        return self.sources.get(role, ChannelSource(path=self.sources.get("metadata", ChannelSource("", "")).path,
                                                    label=role))

    def __post_init__(self):
        missing = [m for m in MARKERS if m not in self.markers]
        if missing:
            raise ValueError(f"RawTrial lacks markers {missing}")
        missing = [a for a in ANALOG_CHANNELS if a not in self.analog]
        if missing:
            raise ValueError(f"RawTrial lacks analog channels {missing}")
