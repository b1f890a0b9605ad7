r"""Block excitation patterns of the nine NH98 muscle groups, as functions of crank angle.

Neptune & Hull (1998) excite each of the nine groups of :data:`cyclecli.conventions.EXCITATION_GROUPS` with one
block per crank revolution: excitation ``magnitude`` (0..1) from ``onset_deg`` to ``offset_deg`` and zero
elsewhere, the timing being defined in CRANK ANGLE (not time), as in the paper; the left leg uses the same
pattern half a revolution later. Here a block is on on the circular interval ``[onset, offset)`` of the crank
angle (0 = top dead centre, positive in the pedaling direction, see :mod:`cyclecli.conventions`), which may wrap
through 0 (e.g. onset 340 deg, offset 130 deg). Angles are read modulo 360 deg; onset == offset is an empty
block, while an offset a whole number of revolutions away from the onset (0 and 360 deg) is a block that is
always on.

Left leg: :math:`u_{left}(\theta) = u_{right}(\theta + \pi)`. The left pedal is half a revolution behind the
right one, so the left leg's own crank angle is :math:`\theta + \pi`.

Edges are sharp by default (``ramp_rad = 0``), exactly as in NH98. An optional ramp replaces each edge by a
linear ramp of width ``ramp_rad`` centred on the edge: the block convolved with a box of that width on the
circle, which keeps the mean excitation of the block unchanged. It exists for integrators that dislike
discontinuous right-hand sides; activation dynamics (eq. 2) already make the activation continuous, so the
default stays faithful to the paper.

Parameter vector (the optimiser's layout, :meth:`ExcitationPattern.to_vector`):
``x = [onset_deg x 9, offset_deg x 9, magnitude x 9]``, groups in ``EXCITATION_GROUPS`` order.

Muscle order within a leg (:data:`cyclecli.conventions.MUSCLE_NAMES`) and the group of each muscle
(:data:`cyclecli.conventions.MUSCLE_GROUPS`); right leg muscles are 0..14 and left leg 15..29 in state vectors.

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from cyclecli.conventions import EXCITATION_GROUPS, MUSCLE_GROUPS, MUSCLE_NAMES
from cyclecli.errors import UserInputError
from cyclecli.model.layout import N_GROUPS, N_PARAMS, P_MAGNITUDE, P_OFFSET, P_ONSET

__all__ = [
    "N_GROUPS",
    "N_MUSCLES_PER_LEG",
    "GroupExcitation",
    "ExcitationPattern",
    "muscle_group_index",
    "excitations_at",
]

N_MUSCLES_PER_LEG = len(MUSCLE_NAMES)

_TWO_PI = 2.0 * math.pi


def muscle_group_index(groups=MUSCLE_GROUPS, /) -> np.ndarray:
    """Index into ``EXCITATION_GROUPS`` of each muscle's group (int64 array, the ``excitations_at`` input).

    Raises
    ------
    ValueError
        If a group is not one of ``EXCITATION_GROUPS``.
    """
    try:
        return np.array([EXCITATION_GROUPS.index(g) for g in groups], dtype=np.int64)
    except ValueError:
        bad = [g for g in groups if g not in EXCITATION_GROUPS]
        raise ValueError(f"unknown excitation group(s) {bad}; expected {EXCITATION_GROUPS}") from None


@dataclasses.dataclass(frozen=True)
class GroupExcitation:
    """One group's block: on from ``onset_deg`` to ``offset_deg`` (crank angle, deg) at ``magnitude``."""

    onset_deg: float
    offset_deg: float
    magnitude: float

    @property
    def duration_deg(self) -> float:
        """Length of the block in crank angle (deg), in [0, 360]."""
        return math.degrees(_block_duration(math.radians(self.onset_deg), math.radians(self.offset_deg)))


@dataclasses.dataclass(frozen=True)
class ExcitationPattern:
    """Block excitations of the nine groups (right leg; the left leg is the same shifted by 180 deg).

    Parameters
    ----------
    onset_deg, offset_deg : tuple of 9 float
        Block start and end in crank angle (deg, 0 = TDC, positive in the pedaling direction), groups in
        ``EXCITATION_GROUPS`` order; any finite values, read modulo 360.
    magnitude : tuple of 9 float
        Excitation during the block, in [0, 1].

    Raises
    ------
    UserInputError
        On a wrong count, a non-finite angle or a magnitude outside [0, 1]; the key names the group and field
        as in the TOML file (``excitations.GMAX.magnitude``).
    """

    onset_deg: tuple
    offset_deg: tuple
    magnitude: tuple

    def __post_init__(self):
        for field in ("onset_deg", "offset_deg", "magnitude"):
            vals = tuple(float(v) for v in getattr(self, field))
            if len(vals) != N_GROUPS:
                raise UserInputError(f"expected {N_GROUPS} values (one per group {', '.join(EXCITATION_GROUPS)}),"
                                     f" found {len(vals)}", key=field)
            object.__setattr__(self, field, vals)
            for g, v in zip(EXCITATION_GROUPS, vals, strict=True):
                key = f"excitations.{g}.{field}"
                if not math.isfinite(v):
                    raise UserInputError(f"expected a finite number, found {v!r}", key=key)
                if field == "magnitude" and not 0.0 <= v <= 1.0:
                    raise UserInputError(f"expected a magnitude in [0, 1], found {v!r}", key=key)

    # --- constructors --------------------------------------------------------------------------------------
    @classmethod
    def from_vector(cls, x, /) -> ExcitationPattern:
        """Pattern from the optimiser's vector ``x = [onset_deg x 9, offset_deg x 9, magnitude x 9]``."""
        x = np.asarray(x, dtype=float)
        if x.shape != (N_PARAMS,):
            raise ValueError(f"excitation vector must have shape ({N_PARAMS},), got {x.shape}")
        n = N_GROUPS
        return cls(tuple(x[P_ONSET:P_ONSET + n]), tuple(x[P_OFFSET:P_OFFSET + n]),
                   tuple(x[P_MAGNITUDE:P_MAGNITUDE + n]))

    @classmethod
    def from_groups(cls, groups, /) -> ExcitationPattern:
        """Pattern from a mapping group -> ``GroupExcitation`` or ``(onset_deg, offset_deg, magnitude)``.

        Every group of ``EXCITATION_GROUPS`` must be present; unknown groups are errors.
        """
        unknown = sorted(set(groups) - set(EXCITATION_GROUPS))
        if unknown:
            raise UserInputError(f"unknown group(s) {unknown}; expected {list(EXCITATION_GROUPS)}",
                                 key=f"excitations.{unknown[0]}")
        rows = []
        for g in EXCITATION_GROUPS:
            if g not in groups:
                raise UserInputError("missing group", key=f"excitations.{g}")
            b = groups[g]
            row = (b.onset_deg, b.offset_deg, b.magnitude) if isinstance(b, GroupExcitation) else tuple(b)
            if len(row) != 3:
                raise UserInputError(f"expected (onset_deg, offset_deg, magnitude), found {b!r}",
                                     key=f"excitations.{g}")
            rows.append(row)
        on, off, mag = zip(*rows, strict=True)
        return cls(on, off, mag)

    @classmethod
    def silent(cls) -> ExcitationPattern:
        """All groups off (magnitude 0): the passive model."""
        z = (0.0,) * N_GROUPS
        return cls(z, z, z)

    # --- views ---------------------------------------------------------------------------------------------
    def to_vector(self) -> np.ndarray:
        """The optimiser's vector, shape (27,): ``[onset_deg x 9, offset_deg x 9, magnitude x 9]``."""
        return np.array(self.onset_deg + self.offset_deg + self.magnitude, dtype=float)

    def __getitem__(self, group: str) -> GroupExcitation:
        """The block of ``group`` (one of ``EXCITATION_GROUPS``)."""
        i = EXCITATION_GROUPS.index(group)
        return GroupExcitation(self.onset_deg[i], self.offset_deg[i], self.magnitude[i])

    def groups(self) -> dict:
        """Mapping group -> :class:`GroupExcitation`, in ``EXCITATION_GROUPS`` order."""
        return {g: self[g] for g in EXCITATION_GROUPS}

    def arrays_rad(self):
        """``(onsets_rad, offsets_rad, magnitudes)``, float64 arrays of shape (9,), for :func:`excitations_at`."""
        return (np.radians(np.array(self.onset_deg)), np.radians(np.array(self.offset_deg)),
                np.array(self.magnitude, dtype=float))

    def edges_rad(self) -> np.ndarray:
        """Right-crank angles in [0, 2 pi) at which some excitation of either leg jumps (sharp blocks).

        For integrators that place steps or events on the discontinuities of u. Groups with zero magnitude,
        empty blocks and always-on blocks contribute no edges; the left leg's edges are the right leg's shifted
        by half a revolution.

        Returns
        -------
        ndarray, shape (k,)
            Sorted unique angles (rad).
        """
        edges = []
        for g in EXCITATION_GROUPS:
            b = self[g]
            if b.magnitude == 0.0 or b.duration_deg in (0.0, 360.0):
                continue
            for ang in (b.onset_deg, b.offset_deg):
                r = math.radians(ang)
                edges += [r, r - math.pi]  # right leg; left leg (its crank is theta + pi)
        e = np.mod(np.array(edges, dtype=float), _TWO_PI)
        e[e >= _TWO_PI] = 0.0
        return np.unique(e)

    def excitations(self, crank_angle_rad, /, *, muscle_groups=MUSCLE_GROUPS, ramp_rad=0.0) -> np.ndarray:
        """Excitations of both legs at crank angles (convenience, not the hot path).

        Parameters
        ----------
        crank_angle_rad : array_like, shape (n,)
            Right crank angles.
        muscle_groups : sequence of str, length m
            Group of each muscle of one leg (default: the team's 15 muscles).
        ramp_rad : float
            Edge ramp width (rad); 0 = sharp blocks (NH98).

        Returns
        -------
        ndarray, shape (n, 2 m)
            Right leg muscles in columns 0..m-1, left leg m..2m-1.
        """
        if not 0.0 <= ramp_rad <= _TWO_PI:
            raise ValueError(f"ramp_rad must be in [0, 2 pi], got {ramp_rad!r}")
        th = np.atleast_1d(np.asarray(crank_angle_rad, dtype=float))
        idx = muscle_group_index(muscle_groups)
        on, off, mag = self.arrays_rad()
        out = np.empty((th.size, 2 * idx.size))
        for k in range(th.size):
            excitations_at(th[k], on, off, mag, idx, out[k], ramp_rad)
        return out


_SNAP_RAD = 1e-9  # onset and offset closer than this to a whole number of revolutions apart count as equal


@njit(cache=True, error_model="numpy")
def _block_duration(onset, offset):
    """Length of the block [onset, offset) on the circle (rad), in [0, 2 pi].

    Onset and offset equal modulo a revolution (to within ``_SNAP_RAD``, so that the degree-to-radian
    round-off of e.g. 10 -> 370 deg does not matter): an empty block if they are the same number, a block that
    is always on if they differ by one or more revolutions.
    """
    d = offset - onset
    k = math.floor(d / _TWO_PI + 0.5)
    if abs(d - k * _TWO_PI) < _SNAP_RAD:
        return 0.0 if k == 0 else _TWO_PI
    return d - _TWO_PI * math.floor(d / _TWO_PI)


@njit(cache=True, error_model="numpy")
def _block_value(theta, onset, offset, ramp):
    dur = _block_duration(onset, offset)
    x = theta - onset
    s = x - _TWO_PI * math.floor(x / _TWO_PI)
    if s >= _TWO_PI:  # round-off of floor at the top of the range
        s -= _TWO_PI
    if ramp <= 0.0:
        return 1.0 if s < dur else 0.0
    # block [0, dur] (and its copies one revolution either side) seen through a box window of width ramp
    lo = s - 0.5 * ramp
    hi = s + 0.5 * ramp
    overlap = 0.0
    for k in range(-1, 2):
        a = k * _TWO_PI
        b = a + dur
        ov = min(hi, b) - max(lo, a)
        if ov > 0.0:
            overlap += ov
    return overlap / ramp


@njit(cache=True, error_model="numpy")
def excitations_at(crank_angle_rad, onsets_rad, offsets_rad, magnitudes, muscle_group_index, out, ramp_rad=0.0):
    r"""Fill the excitations of both legs at one crank angle (allocation-free numba kernel).

    Parameters
    ----------
    crank_angle_rad : float
        Right crank angle (0 = TDC, positive in the pedaling direction), any real value.
    onsets_rad, offsets_rad, magnitudes : ndarray, shape (9,)
        Block per group, groups in ``EXCITATION_GROUPS`` order (:meth:`ExcitationPattern.arrays_rad`).
    muscle_group_index : ndarray of int, shape (m,)
        Group index of each muscle of one leg (:func:`muscle_group_index`; m = 15 for the model).
    out : ndarray, shape (2 m,)
        Filled with u: right leg muscles 0..m-1 at ``crank_angle_rad``, left leg m..2m-1 at
        ``crank_angle_rad + pi``.
    ramp_rad : float
        Width of the linear ramp centred on each block edge (rad); 0 (default) = sharp blocks as in NH98.
        Must be <= 2 pi.

    Notes
    -----
    Block on iff ``(theta - onset) mod 2 pi < (offset - onset) mod 2 pi`` (onset and offset a nonzero whole
    number of revolutions apart, to within 1e-9 rad, give a block that is always on; equal ones an empty one).
    With a ramp of width w, :math:`u(\theta) = m\,|[\theta - w/2, \theta + w/2] \cap \text{block}| / w` on the circle.
    """
    m = muscle_group_index.shape[0]
    left = crank_angle_rad + math.pi
    for i in range(m):
        g = muscle_group_index[i]
        on = onsets_rad[g]
        off = offsets_rad[g]
        mag = magnitudes[g]
        out[i] = mag * _block_value(crank_angle_rad, on, off, ramp_rad)
        out[m + i] = mag * _block_value(left, on, off, ramp_rad)
