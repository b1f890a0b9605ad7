r"""Tracking criteria J1..J7 of Neptune & Hull (1998) and user-defined criteria.

A criterion is a list of ``(quantity, weight)`` terms. A tracked quantity's term is (NH98 eq. 4)

.. math:: J_q = \sum_{i=1}^{n_{grid}} \left(\frac{Y_{q,i} - \hat Y_{q,i}}{SD_{q,i}}\right)^2

with Y the simulated curve of the last revolution, :math:`\hat Y` the inter-subject mean and SD the inter-subject
standard deviation on the same crank-angle grid. The EMG timing term (J7) is

.. math:: J_{EMG} = W \sum_{g} \left[\left(\frac{\Delta(on_g, \hat{on}_g)}{SD^{on}_g}\right)^2
          + \left(\frac{\Delta(off_g, \hat{off}_g)}{SD^{off}_g}\right)^2\right],\qquad W = \frac{n}{2\,n_{mus}}

where :math:`\Delta` is the circular difference of crank angles (:func:`cyclecli.conventions.circular_difference_deg`),
on/off are the excitation block onset and offset of the candidate and :math:`n_{mus}` the number of excitation
groups with EMG timing. The HAMS EMG timing is used for both the BFsh and HAMS groups; PSOAS has no EMG and is
left out, so n_mus = 8 with the shipped timing table.

What n is (:class:`EmgWeightReading`). NH98 (J7 paragraph after eq. 12): "W was chosen to weight the number of EMG
data points (onset and offset timing for each muscle) equal to the number of data points in the other tracking
quantities (W = n/2nmus)", and in eqs. 7-10 n is the upper limit of every sum over i, i.e. "the number of time
steps" of one tracked curve. Two readings follow:

* ``time_steps`` (default, the formula as written): n = the crank-angle grid size, W = 100 / (2 x 8) = 6.25 on
  the 100-point grid: the 16 timing residuals together weigh as much as ONE tracked curve.
* ``all_points`` (the sentence read as "all the data points of the other quantities"): n = tracked quantities x
  grid size, W = 700 / 16 = 43.75 for J7: the timing weighs as much as all seven curves together. This was
  cyclecli's reading before; kept as an option to compare.

The named criteria (NH98 eqs. 5-12): J1 pedal forces Fx, Fy; J2 crank torque; J3 ankle, knee, hip moments;
J4 crank torque and pedal angle; J5 = J2 + J3; J6 = J1 + J3 + J4; J7 = J6 + J_EMG. In J6 and J7 the crank torque
enters once (its weight is 1, not 2), i.e. J6 tracks each of the seven quantities once.

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state cycling
using a forward dynamic model. J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from cyclecli.conventions import EMG_GROUP_OF, EXCITATION_GROUPS, TRACKED_QUANTITIES, circular_difference_deg

EMG_TIMING = "emg_timing"
"""Name of the EMG timing term in criterion definitions and RMS tables."""

NEGATIVE_WORK = "negative_muscle_work"
"""Name of the negative-muscle-work term (the post-hoc criterion, see the block after NAMED_CRITERIA)."""

N_GROUPS = len(EXCITATION_GROUPS)


class EmgWeightReading(enum.StrEnum):
    """What n is in the EMG weight W = n / (2 n_mus) of NH98 (see the module docstring)."""

    TIME_STEPS = "time_steps"
    """n = number of time steps (crank-angle grid points) of one tracked quantity: W = 6.25 on 100 points."""
    ALL_POINTS = "all_points"
    """n = tracked quantities x grid points of the criterion: W = 43.75 for J7 on 100 points."""


DEFAULT_EMG_WEIGHT_READING = EmgWeightReading.TIME_STEPS


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A tracking criterion: weighted terms over tracked quantities and optionally the EMG timing.

    Attributes
    ----------
    name : str
        Label (``"J1"`` .. ``"J7"`` or a user name).
    terms : tuple of (str, float)
        ``(quantity, weight)`` with quantity in ``TRACKED_QUANTITIES`` or ``"emg_timing"``; the EMG weight
        multiplies the automatic weight W = n / (2 n_mus) (:class:`EmgWeightReading`).
    """

    name: str
    terms: tuple

    def __post_init__(self):
        allowed = set(TRACKED_QUANTITIES) | {EMG_TIMING, NEGATIVE_WORK}
        seen = set()
        for q, w in self.terms:
            if q not in allowed:
                raise ValueError(f"unknown quantity {q!r} in criterion {self.name}; allowed: {sorted(allowed)}")
            if q in seen:
                raise ValueError(f"quantity {q!r} appears twice in criterion {self.name}")
            if not (np.isfinite(w) and w >= 0):
                raise ValueError(f"weight of {q!r} in criterion {self.name} must be finite and >= 0, got {w!r}")
            seen.add(q)
        if not any(w > 0 for q, w in self.terms):
            raise ValueError(f"criterion {self.name} has no term with positive weight")

    @property
    def quantity_weights(self) -> np.ndarray:
        """Weights of the tracked quantities in ``TRACKED_QUANTITIES`` order, shape (7,)."""
        d = dict(self.terms)
        return np.array([float(d.get(q, 0.0)) for q in TRACKED_QUANTITIES])

    @property
    def emg_weight(self) -> float:
        """Multiplier of the automatic EMG weight W (0 when the criterion has no timing term)."""
        return float(dict(self.terms).get(EMG_TIMING, 0.0))

    @property
    def negative_work_weight(self) -> float:
        """Weight (per J) of the summed negative fibre work of all actuators (0 for the tracking criteria)."""
        return float(dict(self.terms).get(NEGATIVE_WORK, 0.0))

    def to_dict(self) -> dict:
        """JSON/TOML-able form ``{"name": ..., "terms": [[quantity, weight], ...]}``."""
        return {"name": self.name, "terms": [[q, float(w)] for q, w in self.terms]}


def _terms(*qs):
    return tuple((q, 1.0) for q in qs)


_J1 = ("pedal_force_x", "pedal_force_y")
_J2 = ("crank_torque",)
_J3 = ("ankle_moment", "knee_moment", "hip_moment")
_J4 = ("crank_torque", "pedal_angle")
_J6 = _J1 + _J3 + ("crank_torque", "pedal_angle")

NAMED_CRITERIA = {
    "J1": Criterion("J1", _terms(*_J1)),
    "J2": Criterion("J2", _terms(*_J2)),
    "J3": Criterion("J3", _terms(*_J3)),
    "J4": Criterion("J4", _terms(*_J4)),
    "J5": Criterion("J5", _terms(*(_J2 + _J3))),
    "J6": Criterion("J6", _terms(*_J6)),
    "J7": Criterion("J7", _terms(*_J6, EMG_TIMING)),
}
"""The seven criteria of Neptune & Hull (1998), eqs. 5-12, and the two of its Discussion (below)."""

# --- criteria of the Discussion of NH98 (not in eqs. 5-12) ------------------------------------------------------
# JNEG, the post-hoc criterion: "minimise the negative muscle power" only, subject to the cadence constraint
# (the paper reports nearly twice the errors of J7). Its value is the negative fibre work of all 30 actuators over
# the last revolution, in J, made positive: J_NEG = -sum_m W^-_m (cyclecli.model.work). The paper does not say
# whether power or work, nor over which actuators; work over the revolution of both legs is the integral of the
# negative power, so the minimiser is the same as for the mean negative power.
# J4EMG: J4 (crank torque and pedal angle) plus the EMG timing term with the same W as J7 (emg_weight_w), as J7
# adds it to J6 (Discussion: "when the muscle timing was added to criterion J4").
NAMED_CRITERIA["JNEG"] = Criterion("JNEG", ((NEGATIVE_WORK, 1.0),))
NAMED_CRITERIA["J4EMG"] = Criterion("J4EMG", _terms(*_J4, EMG_TIMING))


def criterion_from_mapping(mapping: dict, /) -> Criterion:
    """A user criterion from a mapping ``{"name": str, "terms": [[quantity, weight], ...]}``.

    Raises
    ------
    ValueError
        For unknown quantities, duplicate or negative weights (the caller names the file).
    """
    name = str(mapping.get("name", "custom"))
    raw = mapping.get("terms")
    if not isinstance(raw, (list, tuple)) or not raw:
        raise ValueError("'terms' must be a non-empty list of [quantity, weight] pairs")
    terms = []
    for t in raw:
        if not (isinstance(t, (list, tuple)) and len(t) == 2 and isinstance(t[0], str)
                and isinstance(t[1], (int, float)) and not isinstance(t[1], bool)):
            raise ValueError(f"each term must be [quantity, weight], got {t!r}")
        terms.append((t[0], float(t[1])))
    return Criterion(name, tuple(terms))


@dataclasses.dataclass(frozen=True)
class TrackingTargets:
    """Targets in the optimiser's layout.

    Attributes
    ----------
    crank_angle_deg : ndarray, shape (n_grid,)
        Grid of the curves (0 .. 360 - 360/n_grid).
    mean, sd : ndarray, shape (7, n_grid)
        Inter-subject mean and SD of the tracked quantities in ``TRACKED_QUANTITIES`` order, on-disk units.
    emg_onset_deg, emg_onset_sd_deg, emg_offset_deg, emg_offset_sd_deg : ndarray, shape (9,)
        EMG timing per excitation group (``EXCITATION_GROUPS`` order; BFsh carries the HAMS timing); NaN where a
        group has no EMG (PSOAS).
    """

    crank_angle_deg: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    emg_onset_deg: np.ndarray
    emg_onset_sd_deg: np.ndarray
    emg_offset_deg: np.ndarray
    emg_offset_sd_deg: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.crank_angle_deg).size
        for name in ("mean", "sd"):
            a = np.asarray(getattr(self, name))
            if a.shape != (len(TRACKED_QUANTITIES), n):
                raise ValueError(f"{name} must have shape (7, {n}), got {a.shape}")
        if np.any(~(np.asarray(self.sd) > 0)):
            raise ValueError("target SD must be positive everywhere (apply an SD floor)")
        for name in ("emg_onset_deg", "emg_onset_sd_deg", "emg_offset_deg", "emg_offset_sd_deg"):
            if np.asarray(getattr(self, name)).shape != (N_GROUPS,):
                raise ValueError(f"{name} must have shape ({N_GROUPS},)")

    @property
    def emg_mask(self) -> np.ndarray:
        """Excitation groups with EMG timing (finite onset, offset and positive SDs), shape (9,) bool."""
        vals = np.stack([self.emg_onset_deg, self.emg_offset_deg, self.emg_onset_sd_deg, self.emg_offset_sd_deg])
        return np.all(np.isfinite(vals), axis=0) & (self.emg_onset_sd_deg > 0) & (self.emg_offset_sd_deg > 0)


def emg_arrays_from_groups(emg: dict, /):
    """Map EMG timing per EMG group onto the excitation groups (HAMS -> HAMS and BFsh; PSOAS none).

    Parameters
    ----------
    emg : dict
        EMG group name -> ``(onset_deg, onset_sd_deg, offset_deg, offset_sd_deg)``.

    Returns
    -------
    onset_deg, onset_sd_deg, offset_deg, offset_sd_deg : ndarray, shape (9,)
        NaN for groups without EMG.
    """
    out = np.full((4, N_GROUPS), np.nan)
    for j, g in enumerate(EXCITATION_GROUPS):
        src = EMG_GROUP_OF.get(g)
        if src is not None and src in emg:
            out[:, j] = np.asarray(emg[src], dtype=float)
    return out[0], out[1], out[2], out[3]


def n_tracking_points(criterion: Criterion, targets: TrackingTargets, /) -> int:
    """Tracked quantities with a positive weight times the grid size (all tracking points of the criterion)."""
    return int(np.count_nonzero(criterion.quantity_weights > 0)) * int(np.asarray(targets.crank_angle_deg).size)


def emg_weight_n(criterion: Criterion, targets: TrackingTargets, /, *,
                 reading: EmgWeightReading = DEFAULT_EMG_WEIGHT_READING) -> int:
    """The n of W = n / (2 n_mus) under ``reading``: the grid size (``time_steps``) or all tracking points."""
    reading = EmgWeightReading(reading)
    if reading is EmgWeightReading.TIME_STEPS:
        return int(np.asarray(targets.crank_angle_deg).size)
    return n_tracking_points(criterion, targets)


def emg_weight_w(criterion: Criterion, targets: TrackingTargets, /, *,
                 reading: EmgWeightReading = DEFAULT_EMG_WEIGHT_READING) -> float:
    """Automatic EMG weight W = n / (2 n_mus) of NH98 (0 when no group has EMG timing).

    Parameters
    ----------
    criterion : Criterion
    targets : TrackingTargets
    reading : EmgWeightReading
        What n is (module docstring): ``time_steps`` (default, W = 6.25 on 100 points with 8 EMG groups) or
        ``all_points`` (W = 43.75 for J7).
    """
    n_mus = int(np.count_nonzero(targets.emg_mask))
    if n_mus == 0:
        return 0.0
    return emg_weight_n(criterion, targets, reading=reading) / (2.0 * n_mus)


def tracking_terms(tracked, targets: TrackingTargets, /) -> np.ndarray:
    """Per-quantity sums of squared SD-normalised residuals (NH98 eq. 4).

    Parameters
    ----------
    tracked : ndarray, shape (m, 7, n_grid)
        Simulated curves of the last revolution (``TRACKED_QUANTITIES`` order, on-disk units).
    targets : TrackingTargets

    Returns
    -------
    ndarray, shape (m, 7)
        ``sum_i ((Y - mean) / sd)**2`` for each quantity.
    """
    y = np.asarray(tracked, dtype=float)
    z = (y - targets.mean[None]) / targets.sd[None]
    return np.sum(z * z, axis=-1)


def emg_timing_residuals_deg(X, targets: TrackingTargets, /):
    """Circular onset and offset differences of candidates' excitation blocks from the EMG timing.

    Parameters
    ----------
    X : ndarray, shape (m, 27)
        Full parameter vectors ``[onset_deg x 9, offset_deg x 9, magnitude x 9]``.
    targets : TrackingTargets

    Returns
    -------
    d_on, d_off : ndarray, shape (m, n_mus)
        ``circular_difference_deg(simulated, emg)`` for the groups of ``targets.emg_mask``.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    mask = targets.emg_mask
    d_on = circular_difference_deg(X[:, :N_GROUPS][:, mask], targets.emg_onset_deg[mask])
    d_off = circular_difference_deg(X[:, N_GROUPS:2 * N_GROUPS][:, mask], targets.emg_offset_deg[mask])
    return d_on, d_off


def emg_timing_term(X, targets: TrackingTargets, /) -> np.ndarray:
    """Unweighted EMG timing sum ``sum_g (d_on / sd_on)**2 + (d_off / sd_off)**2``, shape (m,)."""
    d_on, d_off = emg_timing_residuals_deg(X, targets)
    mask = targets.emg_mask
    return (np.sum((d_on / targets.emg_onset_sd_deg[mask]) ** 2, axis=-1)
            + np.sum((d_off / targets.emg_offset_sd_deg[mask]) ** 2, axis=-1))


def evaluate_criterion(criterion: Criterion, tracked, X, targets: TrackingTargets, /, *,
                       emg_weight_reading: EmgWeightReading = DEFAULT_EMG_WEIGHT_READING,
                       negative_work_J=None) -> np.ndarray:
    """Criterion values of a batch of candidates.

    Parameters
    ----------
    criterion : Criterion
    tracked : ndarray, shape (m, 7, n_grid)
        Simulated tracked curves.
    X : ndarray, shape (m, 27)
        The candidates' full parameter vectors (for the EMG timing term).
    targets : TrackingTargets
    emg_weight_reading : EmgWeightReading
        What n is in W = n / (2 n_mus) (module docstring).
    negative_work_J : ndarray, shape (m, n_actuators), optional
        Negative fibre work per actuator over the last revolution (J, <= 0); required when the criterion has a
        ``negative_muscle_work`` term (``simulate_batch(..., muscle_work=True)``).

    Returns
    -------
    ndarray, shape (m,)
        ``sum_q w_q J_q + w_EMG W J_EMG - w_neg sum_m W^-_m`` (see the module docstring and ``JNEG``).
    """
    # a row-wise sum, not a matrix product: BLAS may sum differently for different batch sizes, and a resumed
    # or speculative run must see bit-identical values whatever the batch
    j = np.sum(tracking_terms(tracked, targets) * criterion.quantity_weights, axis=-1)
    if criterion.emg_weight > 0:
        w = emg_weight_w(criterion, targets, reading=emg_weight_reading)
        j = j + criterion.emg_weight * w * emg_timing_term(X, targets)
    if criterion.negative_work_weight > 0:
        if negative_work_J is None:
            raise ValueError(f"criterion {criterion.name} needs the negative muscle work of the simulations "
                             "(simulate_batch(..., muscle_work=True))")
        j = j - criterion.negative_work_weight * np.sum(np.asarray(negative_work_J, dtype=float), axis=-1)
    return j


RMS_ROWS = ("pedal_angle", "pedal_force_x", "pedal_force_y", "crank_torque", "hip_moment", "knee_moment",
            "ankle_moment", EMG_TIMING)
"""Rows of the RMS error table, in the order of Table 2 of NH98 (the totals follow)."""


class RmsForm(enum.StrEnum):
    """Forms of a Table 2 RMS error (docs/report.md).

    PHYSICAL: in the row's unit (deg, N, N m; EMG timing deg). PCT_OF_RANGE: percent of the peak-to-peak range
    of the subjects' mean curve (EMG timing: percent of 360 deg, one crank cycle). SD_UNITS: RMS of
    (simulated - mean) / SD over the grid, in units of the inter-subject SD (EMG timing: RMS of the onset and
    offset residuals each divided by its SD; the square of this row times 2 n_mus is the unweighted J_EMG).
    """

    PHYSICAL = "physical"
    PCT_OF_RANGE = "pct_of_range"
    SD_UNITS = "sd_units"


PHYSICAL_SUBTOTALS = {"total_deg": ("pedal_angle", EMG_TIMING), "total_N": ("pedal_force_x", "pedal_force_y"),
                      "total_N_m": ("crank_torque", "hip_moment", "knee_moment", "ankle_moment")}
"""Sub-totals of the physical form, one per unit (there is no total across units)."""

EMG_CYCLE_DEG = 360.0
"""Reference of the EMG timing row in the percentage form: one crank cycle."""


def curve_rms_forms(simulated, mean, sd, /) -> dict:
    """The three RMS forms of one tracked curve on its grid.

    Parameters
    ----------
    simulated, mean, sd : array_like, shape (n_grid,)
        Simulated curve, subjects' mean and inter-subject SD (same unit).

    Returns
    -------
    dict
        ``{RmsForm.PHYSICAL: sqrt(mean(r^2)), RmsForm.PCT_OF_RANGE: 100 rms / ptp(mean),
        RmsForm.SD_UNITS: sqrt(mean((r / sd)^2))}`` with ``r = simulated - mean`` (NaN percentage for a flat
        mean).
    """
    y, m, s = (np.asarray(v, dtype=float) for v in (simulated, mean, sd))
    r = y - m
    rms = float(np.sqrt(np.mean(r * r)))
    span = float(np.ptp(m))
    return {RmsForm.PHYSICAL: rms, RmsForm.PCT_OF_RANGE: 100.0 * rms / span if span > 0 else float("nan"),
            RmsForm.SD_UNITS: float(np.sqrt(np.mean((r / s) ** 2)))}


def emg_rms_forms(residuals_deg, sd_deg, /) -> dict:
    """The three RMS forms of the EMG timing row from the 2 n_mus circular residuals and their SDs (deg)."""
    d = np.asarray(residuals_deg, dtype=float)
    s = np.asarray(sd_deg, dtype=float)
    if d.size == 0:
        return {f: float("nan") for f in RmsForm}
    rms = float(np.sqrt(np.mean(d * d)))
    return {RmsForm.PHYSICAL: rms, RmsForm.PCT_OF_RANGE: 100.0 * rms / EMG_CYCLE_DEG,
            RmsForm.SD_UNITS: float(np.sqrt(np.mean((d / s) ** 2)))}


def with_totals(rows: dict, form, /) -> dict:
    """Rows of one form followed by its totals: per-unit sub-totals (physical) or the sum of all rows.

    A missing row (NaN, e.g. no EMG timing) counts as 0 in a sum, as in NH98's total.
    """
    out = {q: float(rows[q]) for q in RMS_ROWS}
    if RmsForm(form) is RmsForm.PHYSICAL:
        for name, members in PHYSICAL_SUBTOTALS.items():
            out[name] = float(np.nansum([out[q] for q in members]))
    else:
        out["total"] = float(np.nansum([out[q] for q in RMS_ROWS]))
    return out


def rms_table(tracked, x, targets: TrackingTargets, /) -> dict:
    """Table 2 rows of one solution in the three forms (:class:`RmsForm`), each with its totals.

    Parameters
    ----------
    tracked : ndarray, shape (7, n_grid)
        Simulated curves of the solution.
    x : ndarray, shape (27,)
        Its parameter vector.
    targets : TrackingTargets

    Returns
    -------
    dict
        ``form value -> {row -> rms}`` for ``RMS_ROWS`` plus :data:`PHYSICAL_SUBTOTALS` (physical) or
        ``"total"`` (the normalised forms). EMG timing over the 2 n_mus onset/offset residuals; NaN without EMG.
    """
    y = np.asarray(tracked, dtype=float)
    rows = {f: {} for f in RmsForm}
    for k, q in enumerate(TRACKED_QUANTITIES):
        for f, v in curve_rms_forms(y[k], targets.mean[k], targets.sd[k]).items():
            rows[f][q] = v
    d_on, d_off = emg_timing_residuals_deg(np.asarray(x)[None, :], targets)
    mask = targets.emg_mask
    d = np.concatenate([d_on.ravel(), d_off.ravel()])
    sd = np.concatenate([targets.emg_onset_sd_deg[mask], targets.emg_offset_sd_deg[mask]])
    for f, v in emg_rms_forms(d, sd).items():
        rows[f][EMG_TIMING] = v
    return {str(f): with_totals(rows[f], f) for f in RmsForm}


def rms_errors(tracked, x, targets: TrackingTargets, /) -> dict:
    """RMS errors of one solution in physical units with per-unit sub-totals (Table 2 of NH98).

    Returns ``rms_table(...)["physical"]``: ``quantity -> rms`` for ``RMS_ROWS`` (EMG timing in deg, NaN without
    EMG timing) and the sub-totals ``total_deg``, ``total_N``, ``total_N_m``; no total across units.
    """
    return rms_table(tracked, x, targets)[str(RmsForm.PHYSICAL)]
