r"""The optimisation problem: parameter vector <-> excitation blocks, bounds, penalties.

Full parameter vector (``docs/design.md`` section 4): ``x = [onset_deg x 9, offset_deg x 9, magnitude x 9]``,
groups in ``EXCITATION_GROUPS`` order. Onsets and offsets are crank angles on a circle: a block may wrap
through 0 deg (offset < onset). The annealer works on a box; the angles are wrapped to [0, 360) before they
reach the model, so angle bounds may be any interval up to 360 deg wide (e.g. [-60, 120] for an onset around
TDC). A subset of the 27 values may be fixed (the twin experiment frees only a few).

Penalties (documented choice; NH98 only says the final-time constraint was enforced)
------------------------------------------------------------------------------------
* Cadence: the mean cadence c of the last revolution must lie within ``target_cadence_rpm +- cadence_band_rpm``
  (NH98: 90 +- 2 rpm; the target is the run's cadence, :mod:`cyclecli.model.conditions`). Outside, with
  d = |c - target| - band > 0,

  .. math:: J_{pen} = J + w_c\, n\, (d / band + (d / band)^2)

  where n is the number of tracking points of the criterion and :math:`w_c` =
  ``cadence_penalty_weight``: a candidate one band-width outside the band pays twice as much as being one SD
  off at every tracking point (times w_c). The penalty is continuous at the band edge, so annealing is steered
  back, and its linear term makes it exact (Fletcher 1987, ch. 12): with a purely quadratic penalty the
  optimum settles just outside the band whenever the tracking pulls the cadence away from the target (seen on
  the sample data: 87.98 rpm), while the linear term's slope at the edge, ``w_c n / band`` per rpm, is far
  above what tracking gains per rpm, so the optimum lies on or inside the band edge.
* Steady state (on by default; our reading of NH98's condition, the rider "pedaled at 90 rpm and 225 W" against
  a constant-workrate ergometer and the cadence constraint was applied to the 4th revolution "when the
  simulation had reached its steady state"): the change of the system kinetic energy over the last revolution,
  as a fraction s = |delta KE| / W_brake of the work the brake absorbed in it, must be at most
  ``steady_state_band`` (default 0.02, :data:`cyclecli.model.energetics.STEADY_STATE_TOLERANCE`). Outside,
  with e = s - band > 0, the same exact-penalty form as the cadence,

  .. math:: J_{pen} \mathrel{+}= w_s\, n\, (e / band + (e / band)^2),

  :math:`w_s` = ``steady_state_penalty_weight`` (0 switches the constraint off). Without it the quickstart J6
  and J7 optima coast down on the flywheel (crank 168 / 181 W against the 225 W brake, delta KE -34 % / -24 %
  of the work per revolution): tracking prefers the smaller pedal forces of a rider who is not supplying the
  brake's power. A simulation whose brake absorbed no work (W_brake <= 0) counts as failed.
* A failed or stalled simulation (``ok`` false, non-finite output, or a cadence below ``stall_cadence_rpm``) gets
  the constant ``failure_penalty`` (default 1e12, far above any tracking error), never an exception. Equal
  penalties of failed neighbours make the annealer walk freely until it finds a working point.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from cyclecli.conventions import EXCITATION_GROUPS
from cyclecli.model.energetics import STEADY_STATE_TOLERANCE
from cyclecli.model.layout import N_GROUPS, N_PARAMS, P_MAGNITUDE, P_OFFSET, P_ONSET, PARAMETER_FIELDS
from cyclecli.optimize.criteria import (
    DEFAULT_EMG_WEIGHT_READING,
    Criterion,
    EmgWeightReading,
    TrackingTargets,
    evaluate_criterion,
    n_tracking_points,
)

logger = logging.getLogger(__name__)



@dataclasses.dataclass(frozen=True)
class ProblemSettings:
    """Bounds and penalties of the excitation optimisation.

    Attributes
    ----------
    onset_bounds_deg, offset_bounds_deg : tuple of float
        Box of every onset / offset, width <= 360 deg (values are wrapped to [0, 360) for the model).
    magnitude_bounds : tuple of float
        Box of every excitation magnitude, within [0, 1].
    target_cadence_rpm, cadence_band_rpm : float
        Final-time constraint on the mean cadence of the last revolution (NH98: 90 +- 2 rpm). ``cyclecli
        optimize`` sets the target from the run's conditions (:mod:`cyclecli.model.conditions`: the cadence the
        targets record, or ``[conditions] cadence_rpm``); 90 rpm is only the default of this Python class.
    cadence_penalty_weight : float
        w_c of the cadence penalty (see module docstring).
    stall_cadence_rpm : float
        Mean cadence below which a simulation counts as stalled.
    failure_penalty : float
        Objective value of a failed or stalled simulation.
    steady_state_band : float
        Largest |delta KE| of the last revolution as a fraction of its brake work (default 0.02).
    steady_state_penalty_weight : float
        w_s of the steady-state penalty (see module docstring); 0 disables the constraint.
    emg_weight_reading : EmgWeightReading
        What n is in the EMG weight W = n / (2 n_mus) of J7 (:mod:`cyclecli.optimize.criteria`): ``time_steps``
        (default, NH98's formula: W = 6.25 on 100 points) or ``all_points`` (W = 43.75 for J7).
    emg_window_sd : float
        0 (default): every group has the onset/offset boxes above. k > 0: each group with EMG timing has its
        own boxes ``EMG mean +- k SD`` of its onset and offset (NH98, J6 "confined to within two standard
        deviations of the mean EMG timing": k = 2); groups without EMG (PSOAS) keep the boxes above.
    """

    onset_bounds_deg: tuple[float, float] = (0.0, 360.0)
    offset_bounds_deg: tuple[float, float] = (0.0, 360.0)
    magnitude_bounds: tuple[float, float] = (0.0, 1.0)
    target_cadence_rpm: float = 90.0
    cadence_band_rpm: float = 2.0
    cadence_penalty_weight: float = 10.0
    stall_cadence_rpm: float = 10.0
    failure_penalty: float = 1e12
    steady_state_band: float = STEADY_STATE_TOLERANCE
    steady_state_penalty_weight: float = 10.0
    emg_weight_reading: EmgWeightReading = DEFAULT_EMG_WEIGHT_READING
    emg_window_sd: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "emg_weight_reading", EmgWeightReading(self.emg_weight_reading))
        for name in ("onset_bounds_deg", "offset_bounds_deg", "magnitude_bounds"):
            if len(getattr(self, name)) != 2:
                raise ValueError(f"{name} must be [lower, upper]")
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
            lo, hi = getattr(self, name)
            if not hi > lo:
                raise ValueError(f"{name}: upper bound must exceed lower bound, got {(lo, hi)}")
        if self.onset_bounds_deg[1] - self.onset_bounds_deg[0] > 360 or \
                self.offset_bounds_deg[1] - self.offset_bounds_deg[0] > 360:
            raise ValueError("angle bounds must be at most 360 deg wide")
        if self.magnitude_bounds[0] < 0 or self.magnitude_bounds[1] > 1:
            raise ValueError("magnitude_bounds must lie within [0, 1]")
        if not self.cadence_band_rpm > 0:
            raise ValueError("cadence_band_rpm must be positive")
        if not self.steady_state_band > 0:
            raise ValueError("steady_state_band must be positive")
        if not self.steady_state_penalty_weight >= 0:
            raise ValueError("steady_state_penalty_weight must be >= 0 (0 disables the steady-state constraint)")
        if not (np.isfinite(self.emg_window_sd) and self.emg_window_sd >= 0):
            raise ValueError("emg_window_sd must be >= 0 (0 = no per-group EMG window)")

    def full_bounds(self, targets: TrackingTargets | None = None):
        """Lower and upper bounds of the full 27-vector, each shape (27,).

        With ``emg_window_sd > 0`` the onset/offset bounds of the groups with EMG timing in ``targets`` are
        ``mean +- emg_window_sd * SD`` (capped at 360 deg wide); ``targets`` is then required.
        """
        lo = np.concatenate([np.full(N_GROUPS, self.onset_bounds_deg[0]), np.full(N_GROUPS, self.offset_bounds_deg[0]),
                             np.full(N_GROUPS, self.magnitude_bounds[0])])
        hi = np.concatenate([np.full(N_GROUPS, self.onset_bounds_deg[1]), np.full(N_GROUPS, self.offset_bounds_deg[1]),
                             np.full(N_GROUPS, self.magnitude_bounds[1])])
        if self.emg_window_sd > 0:
            if targets is None:
                raise ValueError("emg_window_sd > 0 needs the EMG timing of the targets")
            k = self.emg_window_sd
            mask = targets.emg_mask
            for off, mean, sd in ((P_ONSET, targets.emg_onset_deg, targets.emg_onset_sd_deg),
                                  (P_OFFSET, targets.emg_offset_deg, targets.emg_offset_sd_deg)):
                half = np.minimum(k * sd[mask], 180.0)
                lo[off:off + N_GROUPS][mask] = mean[mask] - half
                hi[off:off + N_GROUPS][mask] = mean[mask] + half
        return lo.astype(float), hi.astype(float)


def parameter_names():
    """Names of the 27 parameters (layout :mod:`cyclecli.model.layout`): ``PSOAS.onset_deg``, ...,
    ``TA.magnitude``.
    """
    return [f"{g}.{field}" for field in PARAMETER_FIELDS for g in EXCITATION_GROUPS]


def to_model_vector(X, /):
    """Wrap the onsets and offsets of full vectors to [0, 360) deg; shape (m, 27) or (27,) preserved."""
    X = np.array(X, dtype=float)
    X[..., P_ONSET:P_MAGNITUDE] = np.mod(X[..., P_ONSET:P_MAGNITUDE], 360.0)
    return X


@dataclasses.dataclass
class EvaluationInfo:
    """Diagnostics of the last batch: raw criterion, cadence, flags; arrays of shape (m,).

    ``delta_ke_fraction`` is delta KE / brake work of the last revolution (NaN when the constraint is off or the
    run failed); ``not_steady`` flags candidates outside the steady-state band.
    """

    j: np.ndarray
    cadence_rpm: np.ndarray
    failed: np.ndarray
    out_of_band: np.ndarray
    delta_ke_fraction: np.ndarray | None = None
    not_steady: np.ndarray | None = None


class ExcitationProblem:
    """Objective of the annealer: free parameters -> penalised criterion.

    Parameters
    ----------
    simulate_batch : callable
        ``simulate_batch(X) -> result`` for full, wrapped vectors X of shape (m, 27), returning an object with
        ``tracked`` (m, 7, n_grid), ``mean_cadence_rpm`` (m,), ``ok`` (m,) and, unless the steady-state
        constraint is off, ``delta_kinetic_energy_J`` and ``brake_work_J`` (m,) (e.g.
        ``cyclecli.model.BatchResult``).
    criterion : Criterion
    targets : TrackingTargets
        Its grid must be the simulation's grid.
    settings : ProblemSettings
    free : array_like of bool, shape (27,), optional
        Parameters the annealer varies; default all.
    x_fixed : array_like, shape (27,), optional
        Values of the fixed parameters (required when some are fixed).

    Notes
    -----
    Calling the object with free vectors Z of shape (m, k) returns the penalised objective (m,); see the module
    docstring for the penalties. Counters ``n_failed``, ``n_out_of_band`` and ``n_not_steady`` accumulate over
    calls (:meth:`counters` / :meth:`set_counters` carry them through a checkpoint).
    """

    def __init__(self, simulate_batch, criterion: Criterion, targets: TrackingTargets, *,
                 settings: ProblemSettings | None = None, free=None, x_fixed=None):
        self.simulate_batch = simulate_batch
        self.criterion = criterion
        self.targets = targets
        settings = ProblemSettings() if settings is None else settings
        self.settings = settings
        self.free = np.ones(N_PARAMS, bool) if free is None else np.asarray(free, dtype=bool)
        if self.free.shape != (N_PARAMS,) or not self.free.any():
            raise ValueError("free must be a (27,) boolean mask with at least one True")
        if x_fixed is None:
            if not self.free.all():
                raise ValueError("x_fixed is required when some parameters are fixed")
            x_fixed = np.full(N_PARAMS, np.nan)
        self.x_fixed = np.asarray(x_fixed, dtype=float)
        lo, hi = settings.full_bounds(targets)
        self.lower, self.upper = lo[self.free], hi[self.free]
        # n of the cadence penalty: a criterion without tracked curves (JNEG) uses the grid size, so that one
        # band-width outside costs 2 w_c n_grid, far above its value (tens of J)
        self.n_points = max(n_tracking_points(criterion, targets), int(np.asarray(targets.crank_angle_deg).size))
        self.n_failed = 0
        self.n_out_of_band = 0
        self.n_not_steady = 0
        self.last_info: EvaluationInfo | None = None

    def counters(self) -> dict:
        """The penalty counters as a JSON-ready mapping."""
        return {"n_failed": self.n_failed, "n_out_of_band": self.n_out_of_band, "n_not_steady": self.n_not_steady}

    def set_counters(self, counters: dict, /) -> None:
        """Restore counters saved by :meth:`counters` (on resume)."""
        self.n_failed = int(counters["n_failed"])
        self.n_out_of_band = int(counters["n_out_of_band"])
        self.n_not_steady = int(counters["n_not_steady"])

    @property
    def names(self):
        """Names of the free parameters."""
        return [n for n, f in zip(parameter_names(), self.free, strict=True) if f]

    def expand(self, Z, /):
        """Full vectors (m, 27) from free vectors (m, k) (or (27,) from (k,))."""
        Z = np.asarray(Z, dtype=float)
        X = np.broadcast_to(self.x_fixed, Z.shape[:-1] + (N_PARAMS,)).copy()
        X[..., self.free] = Z
        return X

    def restrict(self, X, /):
        """Free part of full vectors."""
        return np.asarray(X, dtype=float)[..., self.free]

    def penalised(self, X, result, /) -> np.ndarray:
        """Penalised objective of full vectors X (m, 27) from their simulation result."""
        s = self.settings
        X = np.atleast_2d(X)
        m = X.shape[0]
        tracked = np.asarray(result.tracked, dtype=float)
        cadence = np.asarray(result.mean_cadence_rpm, dtype=float).reshape(m)
        ok = np.asarray(result.ok, dtype=bool).reshape(m)
        finite = np.all(np.isfinite(tracked.reshape(m, -1)), axis=1) & np.isfinite(cadence)
        failed = ~ok | ~finite | ~(cadence >= s.stall_cadence_rpm)
        steady_on = s.steady_state_penalty_weight > 0
        if steady_on:
            d_kin = getattr(result, "delta_kinetic_energy_J", None)
            w_brake = getattr(result, "brake_work_J", None)
            if d_kin is None or w_brake is None:
                raise ValueError("the steady-state constraint needs delta_kinetic_energy_J and brake_work_J from "
                                 "simulate_batch; set steady_state_penalty_weight = 0 to switch it off")
            d_kin = np.asarray(d_kin, dtype=float).reshape(m)
            w_brake = np.asarray(w_brake, dtype=float).reshape(m)
            failed |= ~np.isfinite(d_kin) | ~(w_brake > 0)
            frac = np.where(failed, np.nan, d_kin / np.where(failed, 1.0, w_brake))
            ss_excess = np.where(failed, 0.0, np.maximum(np.abs(np.nan_to_num(frac)) - s.steady_state_band, 0.0))
        else:
            frac = np.full(m, np.nan)
            ss_excess = np.zeros(m)
        j = np.full(m, np.nan)
        good = ~failed
        if good.any():
            neg = getattr(result, "negative_work_J", None)
            if neg is not None:
                neg = np.asarray(neg, dtype=float).reshape(m, -1)
                bad = ~np.all(np.isfinite(neg), axis=1)
                failed |= bad & (self.criterion.negative_work_weight > 0)
                good = ~failed
                neg = neg[good]
            j[good] = evaluate_criterion(self.criterion, tracked[good], X[good], self.targets,
                                        emg_weight_reading=s.emg_weight_reading, negative_work_J=neg)
        excess = np.maximum(np.abs(cadence - s.target_cadence_rpm) - s.cadence_band_rpm, 0.0)
        excess = np.where(failed, 0.0, excess)
        f = np.where(failed, s.failure_penalty,
                     j + s.cadence_penalty_weight * self.n_points * (excess / s.cadence_band_rpm
                                                                      + (excess / s.cadence_band_rpm) ** 2))
        if steady_on:
            e = ss_excess / s.steady_state_band
            f = np.where(failed, f, f + s.steady_state_penalty_weight * self.n_points * (e + e ** 2))
        self.n_failed += int(failed.sum())
        self.n_out_of_band += int(np.count_nonzero(excess > 0))
        self.n_not_steady += int(np.count_nonzero(ss_excess > 0))
        self.last_info = EvaluationInfo(j=j, cadence_rpm=cadence, failed=failed, out_of_band=excess > 0,
                                        delta_ke_fraction=frac, not_steady=ss_excess > 0)
        return f

    def __call__(self, Z, /) -> np.ndarray:
        """Penalised objective of free vectors Z, shape (m, k) -> (m,)."""
        X = self.expand(np.atleast_2d(Z))
        result = self.simulate_batch(to_model_vector(X))
        return self.penalised(X, result)
