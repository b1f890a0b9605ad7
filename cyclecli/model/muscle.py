r"""Hill-type musculotendon mechanics (Zajac 1989) with a damped, invertible force-velocity relation.

The fibre length is the state. Given the musculotendon (MT) length, the fibre length and the activation, the
tendon force follows from the tendon strain, and the fibre velocity follows by inverting the fibre's force
balance in closed form (NH98 eq. 1; Schutte et al. 1993). All muscles share the same normalised curves; a
muscle is described by four numbers (peak isometric force, optimal fibre length, tendon slack length,
pennation at optimal length).

Two routes are provided:

* numpy functions for tables, plots and tests (:func:`active_force_length`, :func:`passive_force_length`,
  :func:`force_velocity`, :func:`tendon_force_length`, :func:`tendon_strain_from_force`,
  :func:`fiber_force_norm`, :func:`pennation_cosine`);
* allocation-free numba kernels over arrays of muscles for the right-hand side of the equations of motion
  (:func:`tendon_force_and_fiber_velocity`; with the analytic Jacobian diagonal
  :func:`tendon_force_fiber_velocity_and_stiffness`; the L-stable :func:`fiber_lengths_implicit_step`;
  initial states :func:`equilibrium_fiber_lengths`), which read two packed arrays: the per-muscle table of
  :func:`pack_muscle_parameters` / :func:`muscle_table_from_set` and the curve constants of
  :meth:`HillCurves.as_array`.

Model (all forces normalised by the peak isometric force :math:`F_0`, lengths by the optimal fibre length
:math:`l_o`, fibre velocity by the maximum contraction velocity :math:`v_{max} = 10\,l_o/s`)
-----------------------------------------------------------------------------------------------------------
.. math::

    \tilde F_M &= a\, f_L(\tilde l_M)\, f_V(\tilde v_M) + f_{PE}(\tilde l_M) + \beta\, \tilde v_M \\
    F_T &= F_0\, f_T(\varepsilon_T), \quad \varepsilon_T = (l_{MT} - l_M\cos\alpha - l_{Ts}) / l_{Ts} \\
    F_T &= F_0\, \tilde F_M \cos\alpha, \qquad l_M \sin\alpha = l_o \sin\alpha_o \ \text{(constant thickness)}

Two named curve sets (:class:`CurveSet`, ``[muscles] muscle_curves`` of the model file; constants in the muscle
data file's ``curves`` record):

* ``simm_schutte1993`` (default, :meth:`HillCurves.simm_schutte1993`): SIMM's curves as OpenSim's
  ``Schutte1993Muscle_Deprecated`` has them by default: :math:`f_L` and :math:`f_T` are SimmSplines (the
  cubic spline of Forsythe-Malcolm-Moler, linear outside the knots; :data:`SIMM_ACTIVE_FL_KNOTS`,
  :data:`SIMM_TENDON_KNOTS`; F0 at strain 0.0322), :math:`f_{PE} = e^{8(\tilde l_M - 1)}/e^4` at every length.
  All kernels evaluate the splines with one compiled evaluator over the packed coefficients.
* ``thelen2003`` (:meth:`HillCurves.thelen2003`): :math:`f_L = \exp(-(\tilde l_M - 1)^2/\gamma)`,
  :math:`\gamma = 0.45`; :math:`f_{PE} = (\exp(k_{PE}(\tilde l_M - 1)/\varepsilon_{PE}) - 1)/(\exp(k_{PE}) - 1)`
  for :math:`\tilde l_M > 1`, else 0, :math:`k_{PE} = 4`, :math:`\varepsilon_{PE} = 0.6`; :math:`f_T`:
  exponential toe and linear region with the strain at :math:`F_0` set to :math:`\varepsilon_0 = 0.033` (Zajac
  1989), toe force 0.33 and toe shape factor 3; the toe strain and the linear stiffness follow in closed form
  from :math:`f_T(\varepsilon_0) = 1` and a continuous slope (Thelen 2003).

Common to both:

* :math:`f_V`: Hill hyperbola :math:`(1 + \tilde v)/(1 - \tilde v/A)` for :math:`-1 \le \tilde v \le 0`,
  0 for :math:`\tilde v < -1`, and the eccentric hyperbola
  :math:`(f_{ecc}\tilde v + d)/(\tilde v + d)` with :math:`d = k_{ecc} A / (A + 1)` for :math:`\tilde v > 0`;
  :math:`A = 0.15`, :math:`f_{ecc} = 1.4`, :math:`k_{ecc} = 0.13` and damping :math:`\beta = 0.1`: the
  constants of Schutte et al. (1993) as coded in the SIMM Dynamics Pipeline / OpenSim ``Schutte1993Muscle``.
* A fibre does not shorten below ``min_fiber_length_norm`` = 0.4441 l_o (Millard et al. 2013), nor is its
  pennation taken beyond ``max_pennation_rad`` = acos(0.1).

Sign conventions: fibre velocity is positive when lengthening; forces are tensile positive. Power is positive
when the muscle generates (shortens under tension): :math:`P = -F v`.

References
----------
Zajac FE (1989) Muscle and tendon: properties, models, scaling, and application to biomechanics and motor
control. Crit Rev Biomed Eng 17:359-411.

Schutte LM, Rodgers MM, Zajac FE, Glaser RM (1993) Improving the efficacy of electrical stimulation-induced leg
cycle ergometry: an analysis based on a dynamic musculoskeletal model. IEEE Trans Rehabil Eng 1:109-125.

Thelen DG (2003) Adjustment of muscle mechanics model parameters to simulate dynamic contractions in older
adults. J Biomech Eng 125:70-77.

Millard M, Uchida T, Seth A, Delp SL (2013) Flexing computational muscle: modeling and simulation of
musculotendon dynamics. J Biomech Eng 135:021005.

Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from numba import njit

from cyclecli.model.splines import simm_spline_table

__all__ = [
    "CurveSet",
    "HillCurves",
    "MP_PEAK_FORCE",
    "MP_OPTIMAL_FIBER_LENGTH",
    "MP_TENDON_SLACK_LENGTH",
    "MP_THICKNESS",
    "N_MUSCLE_PARAMS",
    "pack_muscle_parameters",
    "tendon_forces_and_fiber_velocities_simd",
    "tendon_forces_and_fiber_velocities_into",
    "project_onto_hard_stop",
    "muscle_table_from_set",
    "active_force_length",
    "passive_force_length",
    "force_velocity",
    "tendon_force_length",
    "tendon_strain_from_force",
    "fiber_force_norm",
    "pennation_cosine",
    "fiber_velocity_norm",
    "tendon_force_and_fiber_velocity",
    "tendon_force_and_fiber_velocity_one",
    "tendon_force_fiber_velocity_and_stiffness",
    "tendon_force_fiber_velocity_and_stiffness_one",
    "fiber_lengths_implicit_step",
    "musculotendon_outputs",
    "equilibrium_fiber_lengths",
    "fiber_power_W",
    "musculotendon_power_W",
    "positive_negative_work_J",
]

# --- packed per-muscle table: one row per muscle -------------------------------------------------------------
MP_PEAK_FORCE = 0
"""Column of :func:`pack_muscle_parameters`: peak isometric force F0 (N)."""
MP_OPTIMAL_FIBER_LENGTH = 1
"""Column: optimal fibre length l_o (m)."""
MP_TENDON_SLACK_LENGTH = 2
"""Column: tendon slack length l_Ts (m)."""
MP_THICKNESS = 3
"""Column: fibre 'thickness' h = l_o sin(alpha_o) (m), constant with fibre length."""
N_MUSCLE_PARAMS = 4

# --- packed curve constants (HillCurves.as_array) -----------------------------------------------------------
_C_VMAX = 0  # max contraction velocity, l_o / s
_C_FL_INV_WIDTH = 1  # 1 / gamma
_C_PE_RATE = 2  # k_PE / eps_PE
_C_PE_INV_DENOM = 3  # 1 / (exp(k_PE) - 1)
_C_FV_A = 4  # Hill curvature A
_C_FV_ECC_MAX = 5  # eccentric asymptote
_C_FV_ECC_D = 6  # d = k_ecc A / (A + 1)
_C_DAMPING = 7  # beta
_C_T_EPS_TOE = 8  # toe strain
_C_T_F_TOE = 9  # toe force
_C_T_K_TOE = 10  # toe shape factor k_toe
_C_T_K_LIN = 11  # linear stiffness (F0 per unit strain)
_C_T_TOE_DENOM_INV = 12  # 1 / (exp(k_toe) - 1)
_C_INV_SIN_MAX = 13  # 1 / sin(max pennation)
_C_MIN_LEN = 14  # shortest fibre length / l_o (hard stop)
_C_KIND = 15  # 0: Thelen (2003) closed forms, 1: SIMM splines (Schutte 1993)
_C_PE_SHIFT = 16  # f_PE = scale (exp(rate (max(l, floor) - 1)) - shift); scale at _C_PE_INV_DENOM
_C_PE_FLOOR = 17
_C_AFL_OFF = 18  # offset of the packed active force-length spline (rows x, y, b, c, d of n knots)
_C_AFL_N = 19
_C_T_OFF = 20  # offset of the packed tendon force-strain spline
_C_T_N = 21
_N_CURVE = 22
"""Number of fixed slots of :meth:`HillCurves.as_array`; the spline tables follow them."""

# LLVM fast-math flags safe for this code: no 'nnan'/'ninf' (inf is a documented return value)
_FASTMATH = {"nsz", "arcp", "contract"}


class CurveSet(enum.Enum):
    """Which normalised force-length and tendon curves a :class:`HillCurves` uses."""

    SIMM_SCHUTTE1993 = "simm_schutte1993"
    THELEN2003 = "thelen2003"


SIMM_ACTIVE_FL_KNOTS = (
    (-5.307692, -4.307692, -1.923077, -0.884615, -0.269231, 0.230769, 0.461538, 0.52725, 0.62875, 0.71875, 0.86125,
     1.045, 1.2175, 1.43875, 1.5, 1.615385, 2.0, 2.961538, 3.692308, 5.461538, 9.901902),
    (0.012188, 0.021899, 0.036466, 0.052493, 0.075312, 0.114158, 0.157859, 0.226667, 0.636667, 0.856667, 0.95,
     0.993333, 0.77, 0.246667, 0.193821, 0.133252, 0.072683, 0.044417, 0.036341, 0.021899, 0.007332),
)
"""SIMM active force-length curve (normalised fibre length, normalised force): the default knots of OpenSim's
``Schutte1993Muscle_Deprecated`` (read from OpenSim 4.6, bench/opensim_schutte1993_reference.py)."""

SIMM_TENDON_KNOTS = (
    (-10.0, -0.002, -0.001, 0.0, 0.00131, 0.00281, 0.00431, 0.00581, 0.00731, 0.00881, 0.0103, 0.0118, 0.0123, 9.2,
     9.201, 9.202, 20.0),
    (0.0, 0.0, 0.0, 0.0, 0.0108, 0.0257, 0.0435, 0.0652, 0.0915, 0.123, 0.161, 0.208, 0.227, 345.0, 345.0, 345.0,
     345.0),
)
"""SIMM tendon force-strain curve (strain, normalised force): the default knots of OpenSim's
``Schutte1993Muscle_Deprecated``; F0 is reached at strain 0.03221."""

SIMM_TENDON_STRAIN_AT_F0 = 0.03221064805165348
"""Strain at which the SimmSpline through :data:`SIMM_TENDON_KNOTS` reaches F0 (root of s(e) = 1; tested)."""

SIMM_PASSIVE_FL_KNOTS = (
    (-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, 1.602, 5.0),
    (0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, 2.0),
)
"""The passive force-length spline stored as the default of OpenSim's ``Schutte1993Muscle_Deprecated``. OpenSim
does NOT use it while it is the default: ``calcNonzeroPassiveForce`` then evaluates Raasch & Schutte's
exponential ``exp(8 (l - 1)) / e^4`` instead (so do we); kept for the record."""


@dataclasses.dataclass(frozen=True)
class HillCurves:
    r"""Normalised Hill-model curves shared by all muscles (Zajac 1989), with their literature constants.

    Parameters
    ----------
    max_contraction_velocity_lopt_s : float
        Maximum contraction velocity in optimal fibre lengths per second; 10 (Zajac 1989; NH98).
    active_fl_shape_factor : float
        Width gamma of the Gaussian active force-length curve ``exp(-(l - 1)^2 / gamma)``; 0.45 (Thelen 2003).
    passive_fl_strain_at_f0 : float
        Fibre strain at which passive force reaches F0; 0.6 (Thelen 2003, young adults).
    passive_fl_shape_factor : float
        Exponential shape factor k_PE of the passive curve; 4 (Thelen 2003).
    fv_curvature : float
        Hill curvature A = a/F0 of the concentric hyperbola; 0.15 (Schutte et al. 1993, ``kv``).
    fv_eccentric_max : float
        Eccentric asymptote of f_V (force / isometric force at infinite lengthening velocity); 1.4
        (Schutte et al. 1993, ``fmax``).
    fv_eccentric_slope_k : float
        Eccentric shape constant k_ecc; the eccentric hyperbola has ``d = k_ecc A / (A + 1)``, so its slope at
        zero velocity is ``(f_ecc - 1) / k_ecc`` times the concentric one; 0.13 (Schutte et al. 1993,
        ``slope_k``).
    damping_norm : float
        Parallel damping beta, in F0 per v_max; 0.1 (Schutte et al. 1993). It makes the force balance
        invertible for the fibre velocity at zero activation. Must be > 0 for :func:`fiber_velocity_norm`
        to be defined everywhere; 0 is allowed for evaluating forward curves.
    tendon_strain_at_f0 : float
        Tendon strain at F0; 0.033 (Zajac 1989).
    tendon_toe_force_norm : float
        Normalised tendon force at the end of the exponential toe region; 0.33 (Thelen 2003).
    tendon_toe_shape_factor : float
        Exponential shape factor of the toe region; 3 (Thelen 2003).
    max_pennation_rad : float
        Largest pennation angle allowed; shorter fibres are treated as at this angle when computing pennation,
        which keeps ``1/cos(alpha)`` bounded. ``acos(0.1)`` = 84.3 deg, the default of OpenSim's
        Millard2012EquilibriumMuscle (Millard et al. 2013).
    min_fiber_length_norm : float
        Shortest fibre length / l_o: a fibre at or below it does not shorten further (its velocity is set to 0
        when it would be negative), as the thick filaments reach the Z discs. 0.4441 = 0.47 - 0.0259, the
        minimum active fibre length of OpenSim's ActiveForceLengthCurve (Millard et al. 2013). It matters only
        for a slack musculotendon (e.g. a gastrocnemius at full knee flexion and plantarflexion), where an
        active fibre would otherwise shorten without limit because the Gaussian f_L never reaches 0.
    curve_set : CurveSet
        ``THELEN2003`` (the closed forms above; the field default) or ``SIMM_SCHUTTE1993``: the active
        force-length and tendon force-strain curves are SIMM's cubic splines (the knots below,
        evaluated as OpenSim's SimmSpline, :mod:`cyclecli.model.splines`) and the passive curve is
        ``exp(passive_fl_exp_rate (l - 1) - passive_fl_exp_offset)``, as OpenSim's Schutte1993Muscle_Deprecated
        computes them with its default properties. :meth:`simm_schutte1993` fills the knots.
    active_fl_knots : tuple of two tuples
        (normalised lengths, values) of the SIMM active force-length spline; values < 0 are clipped to 0.
    tendon_knots : tuple of two tuples
        (strains, normalised forces) of the SIMM tendon spline, the strain axis as stored; with SIMM curves the
        strain axis is scaled so that F0 is reached at ``tendon_strain_at_f0`` (no scaling when that equals
        the spline's own value, :data:`SIMM_TENDON_STRAIN_AT_F0`).
    passive_fl_exp_rate, passive_fl_exp_offset : float
        Constants 8 and 4 of the SIMM/Schutte passive exponential (1 F0 at 1.5 l_o, 0.018 F0 at l_o); it is
        positive at every length, so with SIMM curves a fibre carries a small passive force below l_o too.

    Notes
    -----
    Tendon curve (strain :math:`\varepsilon`, toe strain :math:`\varepsilon_t`, toe force :math:`F_t`, toe
    factor :math:`k`, stiffness :math:`k_{lin}`):

    .. math::

        f_T = F_t \frac{e^{k\varepsilon/\varepsilon_t} - 1}{e^{k} - 1}\ (0 < \varepsilon \le
        \varepsilon_t), \quad f_T = F_t + k_{lin}(\varepsilon - \varepsilon_t)\ (\varepsilon >
        \varepsilon_t),

    with :math:`s = F_t k e^k / (e^k - 1)`, :math:`\varepsilon_t = \varepsilon_0 / (1 + (1 - F_t)/s)` and
    :math:`k_{lin} = s/\varepsilon_t`, so that :math:`f_T(\varepsilon_0) = 1` exactly and the slope is
    continuous. With the defaults :math:`\varepsilon_t = 0.0201` and :math:`k_{lin} = 51.9`.
    """

    max_contraction_velocity_lopt_s: float = 10.0
    active_fl_shape_factor: float = 0.45
    passive_fl_strain_at_f0: float = 0.6
    passive_fl_shape_factor: float = 4.0
    fv_curvature: float = 0.15
    fv_eccentric_max: float = 1.4
    fv_eccentric_slope_k: float = 0.13
    damping_norm: float = 0.1
    tendon_strain_at_f0: float = 0.033
    tendon_toe_force_norm: float = 0.33
    tendon_toe_shape_factor: float = 3.0
    max_pennation_rad: float = math.acos(0.1)
    min_fiber_length_norm: float = 0.4441
    curve_set: CurveSet = CurveSet.THELEN2003
    active_fl_knots: tuple = ()
    tendon_knots: tuple = ()
    passive_fl_exp_rate: float = 8.0
    passive_fl_exp_offset: float = 4.0

    def __post_init__(self):
        if not isinstance(self.curve_set, CurveSet):
            object.__setattr__(self, "curve_set", CurveSet(self.curve_set))
        for name in ("active_fl_knots", "tendon_knots"):
            knots = getattr(self, name)
            if knots:
                xs, ys = (tuple(float(v) for v in row) for row in knots)
                if len(xs) != len(ys) or len(xs) < 4 or not all(b > a for a, b in zip(xs, xs[1:], strict=False)):
                    raise ValueError(f"HillCurves.{name} must be (x, y) of >= 4 knots with increasing x")
                if not all(math.isfinite(v) for v in xs + ys):
                    raise ValueError(f"HillCurves.{name} must be finite")
                object.__setattr__(self, name, (xs, ys))
        if self.curve_set is CurveSet.SIMM_SCHUTTE1993 and not (self.active_fl_knots and self.tendon_knots):
            raise ValueError("HillCurves with curve_set simm_schutte1993 need active_fl_knots and tendon_knots")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (tuple, CurveSet)):
                continue
            if not math.isfinite(v):
                raise ValueError(f"HillCurves.{f.name} must be finite, got {v!r}")
        positive = ("max_contraction_velocity_lopt_s", "active_fl_shape_factor", "passive_fl_strain_at_f0",
                    "passive_fl_shape_factor", "fv_curvature", "fv_eccentric_slope_k", "tendon_strain_at_f0",
                    "tendon_toe_shape_factor")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"HillCurves.{name} must be > 0, got {getattr(self, name)!r}")
        if self.fv_eccentric_max <= 1.0:
            raise ValueError(f"HillCurves.fv_eccentric_max must be > 1, got {self.fv_eccentric_max!r}")
        if self.damping_norm < 0.0:
            raise ValueError(f"HillCurves.damping_norm must be >= 0, got {self.damping_norm!r}")
        if not 0.0 < self.tendon_toe_force_norm < 1.0:
            raise ValueError(f"HillCurves.tendon_toe_force_norm must be in (0, 1), got {self.tendon_toe_force_norm!r}")
        if not 0.0 < self.min_fiber_length_norm < 1.0:
            raise ValueError(f"HillCurves.min_fiber_length_norm must be in (0, 1), got {self.min_fiber_length_norm!r}")
        if not 0.0 < self.max_pennation_rad < math.pi / 2:
            raise ValueError(f"HillCurves.max_pennation_rad must be in (0, pi/2), got {self.max_pennation_rad!r}")

    @classmethod
    def neptune_hull_1998(cls) -> HillCurves:
        """The curve set of the NH98 re-creation: SIMM's curves (:meth:`simm_schutte1993`).

        NH98 used SIMM / Dynamics Pipeline muscles (Delp et al. 1990; Schutte et al. 1993), whose force-length
        and tendon curves are the splines of :meth:`simm_schutte1993`.

        References
        ----------
        Neptune & Hull (1998), Methods; Schutte et al. (1993); Delp et al. (1990).
        """
        return cls.simm_schutte1993()

    @classmethod
    def simm_schutte1993(cls, **overrides) -> HillCurves:
        """SIMM's curves as OpenSim's ``Schutte1993Muscle_Deprecated`` has them by default.

        Active force-length and tendon force-strain: SimmSpline knots (:data:`SIMM_ACTIVE_FL_KNOTS`,
        :data:`SIMM_TENDON_KNOTS`); passive: ``exp(8 (l - 1)) / e^4``; force-velocity ``kv = 0.15``,
        ``slope_k = 0.13``, ``fmax = 1.4``, damping 0.1, ``v_max = 1 l_o / time_scale = 10 l_o/s``: the field
        defaults. ``tendon_strain_at_f0`` is the spline's own (:data:`SIMM_TENDON_STRAIN_AT_F0`).

        References
        ----------
        Schutte LM et al. (1993) IEEE Trans Rehabil Eng 1:109-125; OpenSim 4.6
        ``OpenSim/Actuators/Schutte1993Muscle_Deprecated.cpp`` (constructProperties, calcNonzeroPassiveForce,
        calcFiberVelocity).
        """
        kw = {"curve_set": CurveSet.SIMM_SCHUTTE1993, "active_fl_knots": SIMM_ACTIVE_FL_KNOTS,
              "tendon_knots": SIMM_TENDON_KNOTS, "tendon_strain_at_f0": SIMM_TENDON_STRAIN_AT_F0}
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def thelen2003(cls, **overrides) -> HillCurves:
        """Thelen (2003) force-length and tendon curves with Schutte (1993) force-velocity (the field defaults)."""
        return cls(**overrides)

    @classmethod
    def from_record(cls, record, /, *, curve_set) -> HillCurves:
        """Curves from the ``curves`` record of a muscle data file (constants as data, see docs/muscle-model.md).

        Parameters
        ----------
        record : dict
            ``{"common": {...}, "simm_schutte1993": {...}, "thelen2003": {...}}`` with the field names of this
            class (knots as ``{"x": [...], "y": [...]}``); missing constants keep their literature defaults.
        curve_set : CurveSet or str
        """
        curve_set = CurveSet(curve_set)
        kw = {}
        for part in ("common", curve_set.value):
            for key, val in record.get(part, {}).items():
                if key in ("source", "note", "passive_fl_knots_unused"):
                    continue
                if key in ("active_fl_knots", "tendon_knots"):
                    kw[key] = (tuple(val["x"]), tuple(val["y"]))
                else:
                    kw[key] = float(val)
        if curve_set is CurveSet.SIMM_SCHUTTE1993:
            return cls.simm_schutte1993(**kw)
        return cls.thelen2003(**kw)

    @classmethod
    def from_muscle_set(cls, muscle_set, /, **overrides) -> HillCurves:
        """Thelen (2003) curves with the common constants a muscle set carries, so they are defined once.

        Parameters
        ----------
        muscle_set : MuscleSet
            Any object with ``max_contraction_velocity_Lopt_per_s`` and ``tendon_strain_at_peak_force``
            (``cyclecli.model.musclegeometry.MuscleSet``).
        **overrides
            Further fields of :class:`HillCurves` to change.
        """
        return dataclasses.replace(
            cls.thelen2003(),
            max_contraction_velocity_lopt_s=float(muscle_set.max_contraction_velocity_Lopt_per_s),
            tendon_strain_at_f0=float(muscle_set.tendon_strain_at_peak_force), **overrides)

    @property
    def eccentric_d(self) -> float:
        """Eccentric hyperbola constant ``d = k_ecc A / (A + 1)`` (normalised velocity)."""
        a = self.fv_curvature
        return self.fv_eccentric_slope_k * a / (a + 1.0)

    @property
    def tendon_toe_strain(self) -> float:
        """Strain at the end of the toe region (derived; see Notes of the class)."""
        k, ft = self.tendon_toe_shape_factor, self.tendon_toe_force_norm
        s = ft * k * math.exp(k) / math.expm1(k)
        return self.tendon_strain_at_f0 / (1.0 + (1.0 - ft) / s)

    @property
    def tendon_linear_stiffness_norm(self) -> float:
        """Slope of the linear tendon region, F0 per unit strain (derived)."""
        k, ft = self.tendon_toe_shape_factor, self.tendon_toe_force_norm
        s = ft * k * math.exp(k) / math.expm1(k)
        return s / self.tendon_toe_strain

    def as_array(self) -> np.ndarray:
        """Pack the constants (and derived ones) into the float64 array read by the numba kernels."""
        p = np.empty(_N_CURVE)
        p[_C_VMAX] = self.max_contraction_velocity_lopt_s
        p[_C_FL_INV_WIDTH] = 1.0 / self.active_fl_shape_factor
        p[_C_PE_RATE] = self.passive_fl_shape_factor / self.passive_fl_strain_at_f0
        p[_C_PE_INV_DENOM] = 1.0 / math.expm1(self.passive_fl_shape_factor)
        p[_C_FV_A] = self.fv_curvature
        p[_C_FV_ECC_MAX] = self.fv_eccentric_max
        p[_C_FV_ECC_D] = self.eccentric_d
        p[_C_DAMPING] = self.damping_norm
        p[_C_T_EPS_TOE] = self.tendon_toe_strain
        p[_C_T_F_TOE] = self.tendon_toe_force_norm
        p[_C_T_K_TOE] = self.tendon_toe_shape_factor
        p[_C_T_K_LIN] = self.tendon_linear_stiffness_norm
        p[_C_T_TOE_DENOM_INV] = 1.0 / math.expm1(self.tendon_toe_shape_factor)
        p[_C_INV_SIN_MAX] = 1.0 / math.sin(self.max_pennation_rad)
        p[_C_MIN_LEN] = self.min_fiber_length_norm
        p[_C_PE_SHIFT] = 1.0
        p[_C_PE_FLOOR] = 1.0
        p[_C_KIND] = 0.0
        p[_C_AFL_OFF] = p[_C_AFL_N] = p[_C_T_OFF] = p[_C_T_N] = 0.0
        if self.curve_set is CurveSet.THELEN2003:
            return p
        p[_C_KIND] = 1.0
        p[_C_PE_RATE] = self.passive_fl_exp_rate
        p[_C_PE_INV_DENOM] = math.exp(-self.passive_fl_exp_offset)
        p[_C_PE_SHIFT] = 0.0
        p[_C_PE_FLOOR] = 0.0  # no floor in practice: fibres stay above min_fiber_length_norm
        afl = self.active_fl_table()
        ten = self.tendon_table()
        p[_C_AFL_OFF] = _N_CURVE
        p[_C_AFL_N] = afl.shape[1]
        p[_C_T_OFF] = _N_CURVE + afl.size
        p[_C_T_N] = ten.shape[1]
        return np.concatenate([p, afl.ravel(), ten.ravel()])

    def active_fl_table(self) -> np.ndarray:
        """Packed SimmSpline (5, n) of the active force-length curve (SIMM curves only)."""
        return simm_spline_table(*self.active_fl_knots)

    def tendon_table(self) -> np.ndarray:
        """Packed SimmSpline (5, n) of the tendon curve, strain axis scaled to ``tendon_strain_at_f0``."""
        x, y = (np.asarray(v, dtype=float) for v in self.tendon_knots)
        return simm_spline_table(x * (self.tendon_strain_at_f0 / SIMM_TENDON_STRAIN_AT_F0), y)


def pack_muscle_parameters(*, peak_isometric_force_N, optimal_fiber_length_m, tendon_slack_length_m,
                           pennation_at_optimal_rad) -> np.ndarray:
    """Per-muscle table read by the numba kernels.

    Parameters
    ----------
    peak_isometric_force_N, optimal_fiber_length_m, tendon_slack_length_m, pennation_at_optimal_rad : array_like
        Musculotendon parameters of n muscles, shape (n,) each (lengths already scaled to the rider).

    Returns
    -------
    ndarray, shape (n, 4)
        Columns ``MP_PEAK_FORCE`` (N), ``MP_OPTIMAL_FIBER_LENGTH`` (m), ``MP_TENDON_SLACK_LENGTH`` (m),
        ``MP_THICKNESS`` = l_o sin(alpha_o) (m).

    Raises
    ------
    ValueError
        On non-positive forces or lengths, pennation outside [0, pi/2) or mismatched shapes.
    """
    f0 = np.atleast_1d(np.asarray(peak_isometric_force_N, dtype=float))
    lo = np.atleast_1d(np.asarray(optimal_fiber_length_m, dtype=float))
    lts = np.atleast_1d(np.asarray(tendon_slack_length_m, dtype=float))
    pen = np.atleast_1d(np.asarray(pennation_at_optimal_rad, dtype=float))
    if not (f0.shape == lo.shape == lts.shape == pen.shape) or f0.ndim != 1:
        raise ValueError("muscle parameter arrays must share one shape (n,)")
    if not (np.all(f0 > 0) and np.all(lo > 0) and np.all(lts > 0)):
        raise ValueError("peak force, optimal fibre length and tendon slack length must be > 0")
    if not np.all((pen >= 0) & (pen < np.pi / 2)):
        raise ValueError("pennation at optimal length must be in [0, pi/2) rad")
    out = np.empty((f0.size, N_MUSCLE_PARAMS))
    out[:, MP_PEAK_FORCE] = f0
    out[:, MP_OPTIMAL_FIBER_LENGTH] = lo
    out[:, MP_TENDON_SLACK_LENGTH] = lts
    out[:, MP_THICKNESS] = lo * np.sin(pen)
    return out


def muscle_table_from_set(muscle_set, /, *, legs: int = 2) -> np.ndarray:
    """Packed table of a one-leg muscle set repeated for ``legs`` legs (right leg rows first).

    Parameters
    ----------
    muscle_set : MuscleSet
        Any object with arrays ``peak_isometric_force_N``, ``optimal_fiber_length_m``, ``tendon_slack_length_m``
        and ``pennation_at_optimal_rad`` of shape (m,), e.g. ``cyclecli.model.musclegeometry.MuscleSet``.
    legs : int
        Number of legs; 2 gives the (30, 4) table of the state layout (right 0..14, left 15..29).

    Returns
    -------
    ndarray, shape (legs * m, 4)
        :func:`pack_muscle_parameters` of the repeated set.
    """
    one = pack_muscle_parameters(peak_isometric_force_N=muscle_set.peak_isometric_force_N,
                                 optimal_fiber_length_m=muscle_set.optimal_fiber_length_m,
                                 tendon_slack_length_m=muscle_set.tendon_slack_length_m,
                                 pennation_at_optimal_rad=muscle_set.pennation_at_optimal_rad)
    return np.tile(one, (int(legs), 1))


# =============================================================================================================
# numpy route: the curves as plain vectorised functions
# =============================================================================================================

def _spline_numpy(table, t):
    """Readable numpy evaluation of a packed SimmSpline (5, n): value and slope, linear outside the knots."""
    t = np.asarray(t, dtype=float)
    x, y, b, c, d = table
    n = x.size
    j = np.clip(np.searchsorted(x, t, side="right") - 1, 0, n - 2)
    h = t - x[j]
    val = y[j] + h * (b[j] + h * (c[j] + h * d[j]))
    slope = b[j] + h * (2.0 * c[j] + 3.0 * d[j] * h)
    left = t < x[0]
    right = t > x[-1]
    val = np.where(left, y[0] + (t - x[0]) * b[0], np.where(right, y[-1] + (t - x[-1]) * b[-1], val))
    slope = np.where(left, b[0], np.where(right, b[-1], slope))
    return val, slope


def active_force_length(fiber_length_norm, /, *, curves: HillCurves):
    """Active force-length multiplier f_L of ``l = l_M / l_o``.

    Thelen (2003): ``exp(-(l - 1)^2 / gamma)``, f_L(1) = 1. SIMM: the SimmSpline of
    :data:`SIMM_ACTIVE_FL_KNOTS`, clipped at 0 (as OpenSim's Schutte1993Muscle_Deprecated).
    """
    x = np.asarray(fiber_length_norm, dtype=float)
    if curves.curve_set is CurveSet.SIMM_SCHUTTE1993:
        return np.maximum(_spline_numpy(curves.active_fl_table(), x)[0], 0.0)
    return np.exp(-((x - 1.0) ** 2) / curves.active_fl_shape_factor)


def passive_force_length(fiber_length_norm, /, *, curves: HillCurves):
    """Passive fibre force / F0 of ``l = l_M / l_o``.

    Thelen (2003): ``(exp(k (l - 1)/eps) - 1) / (exp(k) - 1)`` for l > 1, else 0. SIMM (Raasch & Schutte, as
    OpenSim's ``calcNonzeroPassiveForce``): ``exp(8 (l - 1)) / e^4`` at every length.
    """
    x = np.asarray(fiber_length_norm, dtype=float)
    if curves.curve_set is CurveSet.SIMM_SCHUTTE1993:
        return np.exp(curves.passive_fl_exp_rate * (x - 1.0) - curves.passive_fl_exp_offset)
    k = curves.passive_fl_shape_factor
    val = np.expm1(k * (x - 1.0) / curves.passive_fl_strain_at_f0) / math.expm1(k)
    return np.where(x > 1.0, val, 0.0)


def force_velocity(fiber_velocity_norm, /, *, curves: HillCurves):
    r"""Force-velocity multiplier f_V of the normalised fibre velocity ``v / v_max`` (lengthening positive).

    Notes
    -----
    .. math::

        f_V = 0\ (\tilde v < -1), \quad \frac{1 + \tilde v}{1 - \tilde v / A}\ (-1 \le \tilde v \le 0),
        \quad \frac{f_{ecc}\tilde v + d}{\tilde v + d}\ (\tilde v > 0)

    so ``f_V(-1) = 0``, ``f_V(0) = 1`` and ``f_V -> f_ecc`` for fast lengthening (Schutte et al. 1993).
    """
    v = np.asarray(fiber_velocity_norm, dtype=float)
    a = curves.fv_curvature
    d = curves.eccentric_d
    vc = np.minimum(v, 0.0)
    ve = np.maximum(v, 0.0)
    conc = (1.0 + vc) / (1.0 - vc / a)
    ecc = (curves.fv_eccentric_max * ve + d) / (ve + d)
    return np.where(v < -1.0, 0.0, np.where(v <= 0.0, conc, ecc))


def tendon_force_length(tendon_strain, /, *, curves: HillCurves):
    """Tendon force / F0 of the tendon strain: 0 when slack; Thelen: exponential toe, then linear (see
    HillCurves); SIMM: the SimmSpline of :data:`SIMM_TENDON_KNOTS`.
    """
    e = np.asarray(tendon_strain, dtype=float)
    if curves.curve_set is CurveSet.SIMM_SCHUTTE1993:
        return np.where(e <= 0.0, 0.0, _spline_numpy(curves.tendon_table(), np.maximum(e, 0.0))[0])
    et = curves.tendon_toe_strain
    ft = curves.tendon_toe_force_norm
    k = curves.tendon_toe_shape_factor
    toe = ft * np.expm1(k * np.clip(e, 0.0, et) / et) / math.expm1(k)
    lin = ft + curves.tendon_linear_stiffness_norm * (e - et)
    return np.where(e <= 0.0, 0.0, np.where(e <= et, toe, lin))


def tendon_strain_from_force(tendon_force_norm, /, *, curves: HillCurves):
    """Inverse of :func:`tendon_force_length` for forces >= 0 (closed form for Thelen, bisection on the
    monotonic spline for SIMM); 0 for a zero force.
    """
    f = np.asarray(tendon_force_norm, dtype=float)
    if np.any(f < 0):
        raise ValueError("tendon force must be >= 0")
    if curves.curve_set is CurveSet.SIMM_SCHUTTE1993:
        table = curves.tendon_table()
        lo = np.zeros_like(f)
        hi = np.full_like(f, 10.0 * curves.tendon_strain_at_f0)
        while np.any(tendon_force_length(hi, curves=curves) < f):
            hi = np.where(tendon_force_length(hi, curves=curves) < f, 2.0 * hi, hi)
        for _ in range(200):  # bisection: the spline is increasing for strain > 0
            mid = 0.5 * (lo + hi)
            below = _spline_numpy(table, mid)[0] < f
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
            if np.all(hi - lo <= 1e-16 + 1e-15 * hi):
                break
        return np.where(f <= 0.0, 0.0, 0.5 * (lo + hi))
    et = curves.tendon_toe_strain
    ft = curves.tendon_toe_force_norm
    k = curves.tendon_toe_shape_factor
    toe = et / k * np.log1p(np.minimum(f, ft) * math.expm1(k) / ft)
    lin = et + (f - ft) / curves.tendon_linear_stiffness_norm
    return np.where(f <= ft, toe, lin)


def pennation_cosine(fiber_length_m, /, *, thickness_m, curves: HillCurves):
    """cos(alpha) for constant fibre thickness ``l_M sin(alpha) = h``, alpha limited to ``max_pennation_rad``."""
    lm = np.asarray(fiber_length_m, dtype=float)
    h = np.asarray(thickness_m, dtype=float)
    lm_eff = np.maximum(lm, h / math.sin(curves.max_pennation_rad))
    return np.sqrt(lm_eff**2 - h**2) / lm_eff


def fiber_force_norm(fiber_length_norm, fiber_velocity_norm, activation, /, *, curves: HillCurves):
    """Fibre force / F0: ``a f_L f_V + f_PE + beta v`` (the forward relation that the kernels invert)."""
    return (np.asarray(activation, dtype=float) * active_force_length(fiber_length_norm, curves=curves)
            * force_velocity(fiber_velocity_norm, curves=curves)
            + passive_force_length(fiber_length_norm, curves=curves)
            + curves.damping_norm * np.asarray(fiber_velocity_norm, dtype=float))


# =============================================================================================================
# numba route: scalar kernels and array loops for the hot path
# =============================================================================================================

@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _invert_force_velocity(g, c, p):
    """Normalised fibre velocity solving ``c f_V(v) + beta v = g`` (closed form, branch-wise).

    ``c = a f_L >= 0`` is the isometric active force, ``g = F_T/cos(alpha) - f_PE`` the force the
    velocity-dependent elements must carry. The left side is continuous and strictly increasing in v when
    beta > 0, so the solution is unique: g <= -beta -> v = g/beta (faster than v_max, damping only);
    -beta < g <= c -> concentric quadratic; g > c -> eccentric quadratic. Roots are taken in the
    cancellation-free form.
    """
    beta = p[_C_DAMPING]
    A = p[_C_FV_A]
    if g <= -beta:
        if beta > 0.0:
            return g / beta
        return -1.0  # no damping: the limit of the concentric branch (only g == 0 is then solvable)
    if g <= c:
        # c (1+v) + beta v (1 - v/A) = g (1 - v/A)  ->  beta v^2 - pc v + qc = 0, root in [-1, 0]
        pc = A * (c + beta) + g
        qc = A * (g - c)  # <= 0
        disc = pc * pc - 4.0 * beta * qc
        sq = math.sqrt(disc)
        if pc > 0.0:
            return 2.0 * qc / (pc + sq)
        return (pc - sq) / (2.0 * beta)
    # eccentric: c (fe v + d) + beta v (v + d) = g (v + d)  ->  beta v^2 + pe v + d (c - g) = 0, root > 0
    d = p[_C_FV_ECC_D]
    fe = p[_C_FV_ECC_MAX]
    pe = c * fe + beta * d - g
    qe = d * (g - c)  # > 0
    disc = pe * pe + 4.0 * beta * qe
    sq = math.sqrt(disc)
    if pe > 0.0:
        return 2.0 * qe / (pe + sq)
    if beta > 0.0:
        return (sq - pe) / (2.0 * beta)
    return math.inf  # no damping and a force above the eccentric asymptote: no solution


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, inline="always")
def _spline_packed(p, off, n, t):
    """Value and slope of the SimmSpline packed in ``p[off : off + 5 n]`` (rows x, y, b, c, d) at ``t``.

    The one compiled curve evaluator of every kernel. Branch-light: the interval is found by a select loop
    over the interior knots (no data-dependent jumps, so a loop over muscles calling it can vectorise), and the
    linear extrapolation outside the knots (OpenSim's SimmSpline) is selected, not branched to.
    """
    j = 0
    for k in range(1, n - 1):
        j = k if t >= p[off + k] else j
    x0 = p[off]
    xn = p[off + n - 1]
    h = t - p[off + j]
    b = p[off + 2 * n + j]
    c = p[off + 3 * n + j]
    d = p[off + 4 * n + j]
    val = p[off + n + j] + h * (b + h * (c + h * d))
    slope = b + h * (2.0 * c + 3.0 * d * h)
    b0 = p[off + 2 * n]
    bn = p[off + 3 * n - 1]
    val = p[off + n] + (t - x0) * b0 if t < x0 else val
    slope = b0 if t < x0 else slope
    val = p[off + 2 * n - 1] + (t - xn) * bn if t > xn else val
    slope = bn if t > xn else slope
    return val, slope


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _tendon_force_norm(strain, p):
    if strain <= 0.0:
        return 0.0
    if p[_C_KIND] > 0.5:
        return _spline_packed(p, int(p[_C_T_OFF]), int(p[_C_T_N]), strain)[0]
    et = p[_C_T_EPS_TOE]
    if strain <= et:
        # exp(.) - 1 rather than expm1: the absolute error (~1e-16 F0) is irrelevant and exp is faster
        return p[_C_T_F_TOE] * (math.exp(p[_C_T_K_TOE] * strain / et) - 1.0) * p[_C_T_TOE_DENOM_INV]
    return p[_C_T_F_TOE] + p[_C_T_K_LIN] * (strain - et)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _active_fl(ln, p):
    if p[_C_KIND] > 0.5:
        v = _spline_packed(p, int(p[_C_AFL_OFF]), int(p[_C_AFL_N]), ln)[0]
        return v if v > 0.0 else 0.0
    x = ln - 1.0
    return math.exp(-x * x * p[_C_FL_INV_WIDTH])


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _active_fl_slope(ln, p):
    """Slope d f_L / d l of the active force-length curve; 0 where the SIMM spline is clipped at 0."""
    if p[_C_KIND] > 0.5:
        v, dv = _spline_packed(p, int(p[_C_AFL_OFF]), int(p[_C_AFL_N]), ln)
        return dv if v > 0.0 else 0.0
    x = ln - 1.0
    return -2.0 * x * p[_C_FL_INV_WIDTH] * math.exp(-x * x * p[_C_FL_INV_WIDTH])


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _passive_fl(ln, p):
    """``scale (exp(rate (max(l, floor) - 1)) - shift)``: Thelen (floor 1, shift 1) or SIMM (shift 0)."""
    if ln <= p[_C_PE_FLOOR]:
        ln = p[_C_PE_FLOOR]
    return (math.exp(p[_C_PE_RATE] * (ln - 1.0)) - p[_C_PE_SHIFT]) * p[_C_PE_INV_DENOM]


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _force_velocity(v, p):
    if v < -1.0:
        return 0.0
    if v <= 0.0:
        return (1.0 + v) / (1.0 - v / p[_C_FV_A])
    d = p[_C_FV_ECC_D]
    return (p[_C_FV_ECC_MAX] * v + d) / (v + d)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _along_tendon(lm, h, p):
    """(fibre length projected on the tendon, cos(alpha)) for constant thickness h, alpha <= alpha_max."""
    lm_min = h * p[_C_INV_SIN_MAX]
    if lm_min < 1e-9:  # unpennated fibre: keep cos(alpha) = 1 defined even for a (non-physical) zero length
        lm_min = 1e-9
    lm_eff = lm if lm > lm_min else lm_min
    x = math.sqrt(lm_eff * lm_eff - h * h)
    return x, x / lm_eff


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _mt_kernel(lmt, lm, a, f0, lo, lts, h, p):
    """One muscle: (tendon force N, fibre velocity m/s, cos alpha, f_L, f_PE)."""
    x, cosa = _along_tendon(lm, h, p)
    strain = (lmt - x - lts) / lts
    ft = _tendon_force_norm(strain, p)
    ln = lm / lo
    fl = _active_fl(ln, p)
    fpe = _passive_fl(ln, p)
    g = ft / cosa - fpe
    v = _invert_force_velocity(g, a * fl, p)
    if v < 0.0 and lm <= p[_C_MIN_LEN] * lo:  # hard stop: the fibre cannot shorten below its minimum length
        v = 0.0
    return ft * f0, v * p[_C_VMAX] * lo, cosa, fl, fpe


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def fiber_velocity_norm(force_norm_velocity_part, isometric_active_norm, curve_params):
    r"""Normalised fibre velocity from the velocity-dependent force (scalar numba kernel, closed form).

    Parameters
    ----------
    force_norm_velocity_part : float
        ``g = F_T / (F0 cos alpha) - f_PE(l)``: the force carried by the contractile and damping elements.
    isometric_active_norm : float
        ``c = a f_L(l) >= 0``.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.

    Returns
    -------
    float
        ``v / v_max`` solving ``c f_V(v) + beta v = g`` (lengthening positive).

    Notes
    -----
    Concentric branch (:math:`-\beta < g \le c`): :math:`\beta v^2 - (A(c + \beta) + g) v + A(g - c) = 0`;
    eccentric branch (:math:`g > c`): :math:`\beta v^2 + (c f_{ecc} + \beta d - g) v + d(c - g) = 0`;
    :math:`g \le -\beta`: :math:`v = g/\beta`. The same structure as Schutte's ``calcFiberVelocity``.
    """
    return _invert_force_velocity(force_norm_velocity_part, isometric_active_norm, curve_params)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def tendon_force_and_fiber_velocity(lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N, vm_out_m_s):
    r"""Tendon force and fibre velocity of n muscles: the musculotendon right-hand side (NH98 eq. 1).

    Allocation-free numba kernel; call it from compiled code with preallocated outputs.

    Parameters
    ----------
    lmt_m : ndarray, shape (n,)
        Musculotendon lengths (origin to insertion along the path), m.
    lm_m : ndarray, shape (n,)
        Fibre lengths (the muscle states), m.
    activation : ndarray, shape (n,)
        Activations in [0, 1].
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.
    force_out_N : ndarray, shape (n,)
        Filled with the tendon force F_T (N), the force the musculotendon applies along its path.
    vm_out_m_s : ndarray, shape (n,)
        Filled with the fibre velocity dl_M/dt (m/s, lengthening positive): the state derivative.

    Notes
    -----
    :math:`\varepsilon_T = (l_{MT} - l_M\cos\alpha - l_{Ts})/l_{Ts}`, :math:`F_T = F_0 f_T(\varepsilon_T)`,
    then :math:`\tilde v` solves :math:`a f_L f_V(\tilde v) + \beta\tilde v = F_T/(F_0\cos\alpha) - f_{PE}`
    in closed form (:func:`fiber_velocity_norm`) and :math:`\dot l_M = \tilde v\, v_{max}\, l_o`.
    """
    n = lmt_m.shape[0]
    for i in range(n):
        ft, v, _, _, _ = _mt_kernel(lmt_m[i], lm_m[i], activation[i], muscle_params[i, MP_PEAK_FORCE],
                                    muscle_params[i, MP_OPTIMAL_FIBER_LENGTH], muscle_params[i, MP_TENDON_SLACK_LENGTH],
                                    muscle_params[i, MP_THICKNESS], curve_params)
        force_out_N[i] = ft
        vm_out_m_s[i] = v


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def tendon_force_and_fiber_velocity_one(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                        tendon_slack_length_m, thickness_m, curve_params):
    """Scalar form of :func:`tendon_force_and_fiber_velocity` for one muscle: ``(F_T N, dl_M/dt m/s)``.

    The compiled right-hand side calls this per muscle with scalars, so that no array views (and their
    reference counting) are created per call. Same equations as the array kernel (NH98 eq. 1).
    """
    ft, v, _, _, _ = _mt_kernel(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m, tendon_slack_length_m,
                                thickness_m, curve_params)
    return ft, v


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def tendon_force_fiber_velocity_and_stiffness_one(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                                  tendon_slack_length_m, thickness_m, curve_params):
    """Scalar form of :func:`tendon_force_fiber_velocity_and_stiffness`: ``(F_T, dl_M/dt, d/dl_M, d/dl_MT)``."""
    return _mt_kernel_with_slopes(lmt_m, lm_m, activation, peak_force_N, optimal_fiber_length_m,
                                  tendon_slack_length_m, thickness_m, curve_params)


_INV_FACTORIAL = tuple(1.0 / math.factorial(j) for j in range(20))
"""1/j! for j < 20 (polynomial exp here, phi functions of the ETDRK4 integrator)."""
EXP_POLY_RANGE = 32.0
"""Arguments of :func:`_exp_poly` are clamped to +-32 (e^-32 = 1.3e-14; e^32 is a passive force at 4.9 l_o)."""


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, inline="always")
def _exp_poly(x):
    """``exp(x)`` as straight-line arithmetic, so that loops calling it vectorise (no libm call).

    ``exp(x) = (exp(x / 64))^64``: Taylor polynomial of degree 13 on ``|x / 64| <= 0.5`` (truncation 7e-16
    relative), then six squarings (the rounding grows to at most 8e-14 relative, 1.3e-14 for ``|x| < 10``;
    tested against ``math.exp``). The argument is clamped to ``[-EXP_POLY_RANGE, EXP_POLY_RANGE]``, far outside
    the range any curve of the model reaches in a simulation (|x| < 10).
    """
    x = min(max(x, -EXP_POLY_RANGE), EXP_POLY_RANGE) * (1.0 / 64.0)
    p = _INV_FACTORIAL[13]
    p = p * x + _INV_FACTORIAL[12]
    p = p * x + _INV_FACTORIAL[11]
    p = p * x + _INV_FACTORIAL[10]
    p = p * x + _INV_FACTORIAL[9]
    p = p * x + _INV_FACTORIAL[8]
    p = p * x + _INV_FACTORIAL[7]
    p = p * x + _INV_FACTORIAL[6]
    p = p * x + _INV_FACTORIAL[5]
    p = p * x + _INV_FACTORIAL[4]
    p = p * x + _INV_FACTORIAL[3]
    p = p * x + 0.5
    p = p * x + 1.0
    p = p * x + 1.0
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def tendon_forces_and_fiber_velocities_simd(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                             curve_params, out, force_row, velocity_row):
    """Tendon force (N) and fibre velocity (m/s) of ``n`` muscles in one loop that LLVM vectorises.

    The same equations as :func:`_mt_kernel` (NH98 eq. 1 with the Schutte damping), written without branches
    (every branch is computed and the valid one selected) and with :func:`_exp_poly`, so that the loop runs
    four muscles per AVX2 instruction. Agrees with the scalar kernel to about 1e-14 relative (tested).

    Parameters
    ----------
    n : int
        Number of muscles.
    lmt_m : ndarray, 2-D
        Musculotendon lengths at ``lmt_m[lmt_row, lmt_offset + i]``.
    y : ndarray
        State vector: fibre length of muscle i at ``y[lm_offset + i]``, activation at ``y[a_offset + i]``.
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters` table, best in Fortran order (each column contiguous).
    curve_params : ndarray
        :meth:`HillCurves.as_array`; damping must be > 0 (checked by the caller).
    out : ndarray, 2-D
        ``out[force_row, i]`` = tendon force, ``out[velocity_row, i]`` = fibre velocity.
    """
    p = curve_params
    beta = p[_C_DAMPING]
    A = p[_C_FV_A]
    d = p[_C_FV_ECC_D]
    fe = p[_C_FV_ECC_MAX]
    et = p[_C_T_EPS_TOE]
    k_toe_et = p[_C_T_K_TOE] / et
    f_toe = p[_C_T_F_TOE]
    k_lin = p[_C_T_K_LIN]
    toe_den = p[_C_T_TOE_DENOM_INV]
    inv_w = p[_C_FL_INV_WIDTH]
    pe_rate = p[_C_PE_RATE]
    pe_den = p[_C_PE_INV_DENOM]
    inv_sin = p[_C_INV_SIN_MAX]
    min_len = p[_C_MIN_LEN]
    vmax = p[_C_VMAX]
    pe_shift = p[_C_PE_SHIFT]
    pe_floor = p[_C_PE_FLOOR]
    simm = p[_C_KIND] > 0.5
    afl_off = int(p[_C_AFL_OFF])
    afl_n = int(p[_C_AFL_N])
    t_off = int(p[_C_T_OFF])
    t_n = int(p[_C_T_N])
    half_inv_beta = 0.5 / beta
    for i in range(n):
        f0 = muscle_params[i, MP_PEAK_FORCE]
        lo = muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = muscle_params[i, MP_TENDON_SLACK_LENGTH]
        h = muscle_params[i, MP_THICKNESS]
        lm = y[lm_offset + i]
        act = y[a_offset + i]
        # fibre projected on the tendon (constant thickness, pennation capped)
        lm_eff = max(lm, max(h * inv_sin, 1e-9))
        x = math.sqrt(lm_eff * lm_eff - h * h)
        cosa = x / lm_eff
        strain = (lmt_m[lmt_row, lmt_offset + i] - x - lts) / lts
        ln = lm / lo
        if simm:  # loop-invariant: LLVM unswitches the loop
            ft = _spline_packed(p, t_off, t_n, max(strain, 0.0))[0]
            fl = max(_spline_packed(p, afl_off, afl_n, ln)[0], 0.0)
        else:
            toe = f_toe * (_exp_poly(k_toe_et * min(max(strain, 0.0), et)) - 1.0) * toe_den
            lin = f_toe + k_lin * (strain - et)
            ft = toe if strain <= et else lin
            xx = ln - 1.0
            fl = _exp_poly(-xx * xx * inv_w)
        ft = 0.0 if strain <= 0.0 else ft
        c = act * fl  # a f_L
        g = ft / cosa - (_exp_poly(pe_rate * (max(ln, pe_floor) - 1.0)) - pe_shift) * pe_den  # F_T/cos(alpha) - f_PE
        # the three branches of _invert_force_velocity, cancellation-free roots
        pc = A * (c + beta) + g
        qc = A * (g - c)
        sq = math.sqrt(max(pc * pc - 4.0 * beta * qc, 0.0))
        v_con = 2.0 * qc / (pc + sq) if pc > 0.0 else (pc - sq) * half_inv_beta
        pe = c * fe + beta * d - g
        qe = d * (g - c)
        sq = math.sqrt(max(pe * pe + 4.0 * beta * qe, 0.0))
        v_ecc = 2.0 * qe / (pe + sq) if pe > 0.0 else (sq - pe) * half_inv_beta
        v = 2.0 * g * half_inv_beta if g <= -beta else (v_con if g <= c else v_ecc)
        if v < 0.0 and lm <= min_len * lo:  # hard stop
            v = 0.0
        out[force_row, i] = ft * f0
        out[velocity_row, i] = v * vmax * lo


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH, _nrt=False)
def tendon_forces_and_fiber_velocities_into(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                            curve_params, out, force_row, velocity_row):
    """Tendon force (N) and fibre velocity (m/s) of ``n`` muscles, arguments as
    :func:`tendon_forces_and_fiber_velocities_simd`: the vectorised loop when the damping is positive, otherwise
    the scalar kernel (whose force-velocity inversion handles the undamped limits).
    """
    if curve_params[_C_DAMPING] > 0.0:
        tendon_forces_and_fiber_velocities_simd(n, lmt_m, lmt_row, lmt_offset, y, lm_offset, a_offset, muscle_params,
                                                curve_params, out, force_row, velocity_row)
        return
    for i in range(n):
        f, v = tendon_force_and_fiber_velocity_one(lmt_m[lmt_row, lmt_offset + i], y[lm_offset + i],
                                                   y[a_offset + i], muscle_params[i, 0], muscle_params[i, 1],
                                                   muscle_params[i, 2], muscle_params[i, 3], curve_params)
        out[force_row, i] = f
        out[velocity_row, i] = v


@njit(cache=True, error_model="numpy", _nrt=False)
def project_onto_hard_stop(n, y, lm_offset, muscle_params, curve_params):
    """Raise every fibre length ``y[lm_offset + i]`` (m) below ``min_fiber_length_norm * l_o`` to that length.

    ``l_M >= l_min`` is an invariant of the model (the hard stop freezes a fibre that reaches it): a fixed-step
    integrator whose step crossed it projects back onto it, so that the overshoot of one step does not persist
    as an O(h) error.
    """
    lmin = curve_params[_C_MIN_LEN]
    for i in range(n):
        lm_min = lmin * muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        if y[lm_offset + i] < lm_min:
            y[lm_offset + i] = lm_min


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _tendon_slope_norm(strain, p):
    """Slope of the tendon curve, d f_T / d strain."""
    if strain <= 0.0:
        return 0.0
    if p[_C_KIND] > 0.5:
        return _spline_packed(p, int(p[_C_T_OFF]), int(p[_C_T_N]), strain)[1]
    et = p[_C_T_EPS_TOE]
    if strain <= et:
        k = p[_C_T_K_TOE]
        return p[_C_T_F_TOE] * k / et * math.exp(k * strain / et) * p[_C_T_TOE_DENOM_INV]
    return p[_C_T_K_LIN]


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _force_velocity_slope(v, p):
    """Slope of the force-velocity curve, d f_V / d v (normalised velocity)."""
    if v < -1.0:
        return 0.0
    if v <= 0.0:
        A = p[_C_FV_A]
        q = 1.0 - v / A
        return (1.0 + 1.0 / A) / (q * q)
    d = p[_C_FV_ECC_D]
    w = v + d
    return d * (p[_C_FV_ECC_MAX] - 1.0) / (w * w)


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def tendon_force_fiber_velocity_and_stiffness(lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N,
                                              vm_out_m_s, dvm_dlm_out_per_s, dvm_dlmt_out_per_s):
    r"""As :func:`tendon_force_and_fiber_velocity`, plus the partial derivatives of the fibre velocity.

    For implicit or linearly implicit (Rosenbrock) integration of the fibre states and for choosing explicit
    step sizes: each fibre velocity depends on its own fibre length only, so :math:`\partial\dot l_M/\partial
    l_M` is the (diagonal) muscle block of the Jacobian, and :math:`\partial\dot l_M/\partial l_{MT}` couples it
    to the joint angles through the moment arms.

    Parameters
    ----------
    lmt_m, lm_m, activation, muscle_params, curve_params, force_out_N, vm_out_m_s
        As :func:`tendon_force_and_fiber_velocity`.
    dvm_dlm_out_per_s : ndarray, shape (n,)
        Filled with :math:`\partial\dot l_M/\partial l_M` (1/s, negative: the fibre state is stable).
    dvm_dlmt_out_per_s : ndarray, shape (n,)
        Filled with :math:`\partial\dot l_M/\partial l_{MT}` (1/s).

    Notes
    -----
    Implicit function theorem on :math:`H(\tilde v, l_M) = c f_V(\tilde v) + \beta\tilde v - g = 0` with
    :math:`c = a f_L`, :math:`g = f_T/\cos\alpha - f_{PE}`:
    :math:`\partial\tilde v/\partial l = (g_l - c_l f_V)/(c f_V' + \beta)`, where with constant thickness
    :math:`\partial(l_M\cos\alpha)/\partial l_M = 1/\cos\alpha` and
    :math:`\partial\cos\alpha/\partial l_M = h^2/(l_M^3\cos\alpha)`. Below the pennation limit the projected
    length is frozen, so only the fibre-length dependence of the curves remains. Where the damping is zero and
    the velocity lies below -v_max the derivative is undefined and 0 is returned.
    """
    n = lmt_m.shape[0]
    for i in range(n):
        ft, v, dv_dl, dv_dlmt = _mt_kernel_with_slopes(
            lmt_m[i], lm_m[i], activation[i], muscle_params[i, MP_PEAK_FORCE],
            muscle_params[i, MP_OPTIMAL_FIBER_LENGTH], muscle_params[i, MP_TENDON_SLACK_LENGTH],
            muscle_params[i, MP_THICKNESS], curve_params)
        force_out_N[i] = ft
        vm_out_m_s[i] = v
        dvm_dlm_out_per_s[i] = dv_dl
        dvm_dlmt_out_per_s[i] = dv_dlmt


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _mt_kernel_with_slopes(lmt, lm, a, f0, lo, lts, h, p):
    """One muscle: (F_T N, v_M m/s, d v_M / d l_M 1/s, d v_M / d l_MT 1/s)."""
    vmax = p[_C_VMAX]
    beta = p[_C_DAMPING]
    ft, v, cosa, fl, fpe = _mt_kernel(lmt, lm, a, f0, lo, lts, h, p)
    if v == 0.0 and lm <= p[_C_MIN_LEN] * lo:  # at the hard stop (or exactly isometric there): frozen
        return ft, v, 0.0, 0.0
    ftn = ft / f0
    vn = v / (vmax * lo)
    # tendon slope from the force already computed (no second exp): in the toe, f' = k/eps_t (f + F_t/(e^k - 1))
    et = p[_C_T_EPS_TOE]
    if ftn <= 0.0:
        kt = 0.0
    elif p[_C_KIND] > 0.5:
        xt, _ = _along_tendon(lm, h, p)
        kt = _tendon_slope_norm((lmt - xt - lts) / lts, p)
    elif ftn <= p[_C_T_F_TOE]:
        kt = p[_C_T_K_TOE] / et * (ftn + p[_C_T_F_TOE] * p[_C_T_TOE_DENOM_INV])
    else:
        kt = p[_C_T_K_LIN]
    if lm > h * p[_C_INV_SIN_MAX]:
        dx_dl = 1.0 / cosa
        dcos_dl = h * h / (lm * lm * lm * cosa)
    else:  # below the pennation limit the projected length and the angle are frozen
        dx_dl = 0.0
        dcos_dl = 0.0
    dft_dl = -kt * dx_dl / lts
    ln = lm / lo
    dfpe_dl = 0.0
    if ln > p[_C_PE_FLOOR]:  # f_PE' = rate (f_PE + shift scale) / l_o, from the value already computed
        dfpe_dl = p[_C_PE_RATE] * (fpe + p[_C_PE_SHIFT] * p[_C_PE_INV_DENOM]) / lo
    dg_dl = dft_dl / cosa - ftn * dcos_dl / (cosa * cosa) - dfpe_dl
    if p[_C_KIND] > 0.5:
        dc_dl = a * _active_fl_slope(ln, p) / lo
    else:  # from the value already computed (no second exp)
        dc_dl = -2.0 * (ln - 1.0) * p[_C_FL_INV_WIDTH] * a * fl / lo
    dh_dv = a * fl * _force_velocity_slope(vn, p) + beta
    if dh_dv > 0.0:
        dvn_dl = (dg_dl - dc_dl * _force_velocity(vn, p)) / dh_dv
        dvn_dlmt = kt / (lts * cosa) / dh_dv
    else:
        dvn_dl = 0.0
        dvn_dlmt = 0.0
    return ft, v, vmax * lo * dvn_dl, vmax * lo * dvn_dlmt


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def fiber_lengths_implicit_step(lmt_m, lm_m, activation, dt_s, muscle_params, curve_params, lm_out_m,
                                tol_m=1e-12, max_iter=30):
    r"""Backward-Euler update of the fibre lengths over one step (L-stable; for stiff fibre states).

    Solves :math:`l_M^+ = l_M + \Delta t\, \dot l_M(l_{MT}^+, l_M^+, a^+)` per muscle with a Newton iteration
    on the analytic slope of :func:`tendon_force_fiber_velocity_and_stiffness`. The fibre ODE becomes stiff at
    low activation with a taut tendon (eigenvalue :math:`\partial\dot l_M/\partial l_M` down to about
    :math:`-10^4` 1/s, see docs/muscle-model.md), where explicit RK4 with a 1 ms step is unstable; this update
    is stable for any step and lands on the force equilibrium for large steps. First-order accurate.

    Parameters
    ----------
    lmt_m : ndarray, shape (n,)
        Musculotendon lengths at the END of the step, m.
    lm_m : ndarray, shape (n,)
        Fibre lengths at the start of the step, m.
    activation : ndarray, shape (n,)
        Activations at the end of the step.
    dt_s : float
        Step, s.
    muscle_params, curve_params : ndarray
        :func:`pack_muscle_parameters`, :meth:`HillCurves.as_array`.
    lm_out_m : ndarray, shape (n,)
        Filled with the fibre lengths at the end of the step (may be ``lm_m`` itself).
    tol_m : float
        Residual at which the Newton iteration stops, m (the error in l is at most the residual, since the
        residual's slope is >= 1).
    max_iter : int
        Iteration cap per muscle (typically 2-4 are used). ``max_iter=1`` gives the linearly implicit
        (Rosenbrock-Euler) step :math:`l^+ = l + \Delta t\,\dot l_M / (1 - \Delta t\,\partial\dot l_M/\partial
        l)` with one evaluation per muscle: the cheap choice for a hot path (stable for the linearised fibre
        dynamics, first order).

    Returns
    -------
    float
        Largest residual :math:`|l - l_M - \Delta t\,\dot l_M(l)|` at the last evaluated iterate (m), for
        checking convergence (with ``max_iter=1``: at the start point, i.e. :math:`\Delta t |\dot l_M|`).

    Notes
    -----
    The residual :math:`r(l) = l - l_M - \Delta t\,\dot l_M(l)` has slope :math:`1 - \Delta t\,\partial\dot
    l_M/\partial l \ge 1` wherever the fibre state is stable, so Newton's method is well conditioned; it is
    safeguarded by a bracket (bisection when a Newton step leaves it) between the fibre's stop
    (``min_fiber_length_norm``) and the length at which the tendon would vanish. A fibre that reaches its
    stop rests there (the root is then the jump of the velocity at the stop).
    """
    n = lmt_m.shape[0]
    worst = 0.0
    for i in range(n):
        f0 = muscle_params[i, MP_PEAK_FORCE]
        lo = muscle_params[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = muscle_params[i, MP_TENDON_SLACK_LENGTH]
        h = muscle_params[i, MP_THICKNESS]
        l0 = lm_m[i]
        # the fibre stops at its minimum length (or where it starts, if it starts below it)
        lmin = min(l0, curve_params[_C_MIN_LEN] * lo)
        lmax = max(l0, math.sqrt(lmt_m[i] * lmt_m[i] + h * h))  # beyond this the tendon would be inverted
        x = l0
        a_br = lmin  # bracket of the root of r(x) = x - l0 - dt v(x), which increases with x
        b_br = lmax
        r = 0.0
        for _ in range(max_iter):
            _, v, dv, _ = _mt_kernel_with_slopes(lmt_m[i], x, activation[i], f0, lo, lts, h, curve_params)
            r = x - l0 - dt_s * v
            if abs(r) <= tol_m:
                break
            if r > 0.0:
                b_br = x
            else:
                a_br = x
            slope = 1.0 - dt_s * dv
            x_new = x - r / slope if slope > 0.0 else 0.5 * (a_br + b_br)
            if not (a_br < x_new < b_br):  # Newton left the bracket: bisect
                x_new = 0.5 * (a_br + b_br)
            x = x_new
            if b_br - a_br <= tol_m:  # the root is a jump of v (the fibre resting on its stop)
                break
        r = abs(r)
        if r > worst:
            worst = r
        lm_out_m[i] = x
    return worst


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _outputs_kernel(lmt, lm, act, mp, cp, out):
    n = lmt.shape[0]
    for i in range(n):
        f0 = mp[i, MP_PEAK_FORCE]
        ft, v, cosa, fl, fpe = _mt_kernel(lmt[i], lm[i], act[i], f0, mp[i, MP_OPTIMAL_FIBER_LENGTH],
                                          mp[i, MP_TENDON_SLACK_LENGTH], mp[i, MP_THICKNESS], cp)
        vn = v / (cp[_C_VMAX] * mp[i, MP_OPTIMAL_FIBER_LENGTH])
        out[i, 0] = ft
        out[i, 1] = v
        out[i, 2] = ft / cosa
        out[i, 3] = math.acos(min(1.0, cosa))
        out[i, 4] = act[i] * fl * _force_velocity(vn, cp) * f0
        out[i, 5] = fpe * f0
        out[i, 6] = cp[_C_DAMPING] * vn * f0


def musculotendon_outputs(lmt_m, lm_m, activation, /, *, muscle_params, curve_params) -> dict:
    """Full muscle record for result tables (not the hot path): forces, velocity, pennation, components.

    Parameters
    ----------
    lmt_m, lm_m, activation : array_like, shape (n,)
        Musculotendon lengths (m), fibre lengths (m), activations; any number of muscles or samples
        (each entry uses the row of ``muscle_params`` with the same index).
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.

    Returns
    -------
    dict of ndarray, shape (n,)
        ``tendon_force_N``, ``fiber_velocity_m_s``, ``fiber_force_N`` (= F_T / cos alpha),
        ``pennation_rad``, ``active_force_N``, ``passive_force_N``, ``damping_force_N``.
    """
    lmt = np.ascontiguousarray(lmt_m, dtype=float).ravel()
    lm = np.ascontiguousarray(lm_m, dtype=float).ravel()
    act = np.ascontiguousarray(activation, dtype=float).ravel()
    mp = np.ascontiguousarray(muscle_params, dtype=float)
    if not (lmt.shape == lm.shape == act.shape) or mp.shape != (lmt.size, N_MUSCLE_PARAMS):
        raise ValueError("lmt_m, lm_m, activation must have shape (n,) and muscle_params (n, 4)")
    out = np.empty((lmt.size, 7))
    _outputs_kernel(lmt, lm, act, mp, np.ascontiguousarray(curve_params, dtype=float), out)
    names = ("tendon_force_N", "fiber_velocity_m_s", "fiber_force_N", "pennation_rad", "active_force_N",
             "passive_force_N", "damping_force_N")
    return {k: out[:, j].copy() for j, k in enumerate(names)}


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _equilibrium_residual(x, lmt, vmt, a, f0, lo, lts, h, p):
    """Normalised force mismatch F_T/F0 - cos(alpha) F_M/F0 at along-tendon fibre length x."""
    lm = math.sqrt(x * x + h * h)
    cosa = x / lm
    ft = _tendon_force_norm((lmt - x - lts) / lts, p)
    ln = lm / lo
    # rigid-tendon velocity split: d(l_M cos alpha)/dt = v_M / cos(alpha) = v_MT
    vn = vmt * cosa / (p[_C_VMAX] * lo)
    fm = a * _active_fl(ln, p) * _force_velocity(vn, p) + _passive_fl(ln, p) + p[_C_DAMPING] * vn
    return ft - cosa * fm


@njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
def _equilibrium_kernel(lmt, vmt, act, mp, cp, tol_m, max_iter, out):
    n = lmt.shape[0]
    for i in range(n):
        lo = mp[i, MP_OPTIMAL_FIBER_LENGTH]
        lts = mp[i, MP_TENDON_SLACK_LENGTH]
        h = mp[i, MP_THICKNESS]
        f0 = mp[i, MP_PEAK_FORCE]
        lm_min = max(h * cp[_C_INV_SIN_MAX], cp[_C_MIN_LEN] * lo)
        x_lo = math.sqrt(lm_min * lm_min - h * h)
        x_hi = lmt[i] - lts  # tendon exactly slack
        if x_hi <= x_lo:  # slack even with the fibre on its stop
            out[i] = lm_min
            continue
        r_hi = _equilibrium_residual(x_hi, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
        if r_hi >= 0.0:  # the fibre carries no tension at tendon slack: tendon stays slack
            out[i] = math.sqrt(x_hi * x_hi + h * h)
            continue
        r_lo = _equilibrium_residual(x_lo, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
        if r_lo <= 0.0:  # cannot balance even at the shortest fibre: it rests on its stop
            out[i] = lm_min
            continue
        # Illinois regula falsi on [x_lo, x_hi] with r_lo > 0 > r_hi, falling back to bisection
        a_, b_ = x_lo, x_hi
        fa, fb = r_lo, r_hi
        side = 0
        c_ = 0.5 * (a_ + b_)
        fc = 1.0
        for _ in range(max_iter):
            c_ = (a_ * fb - b_ * fa) / (fb - fa)
            if not (a_ < c_ < b_):
                c_ = 0.5 * (a_ + b_)
            fc = _equilibrium_residual(c_, lmt[i], vmt[i], act[i], f0, lo, lts, h, cp)
            if fc > 0.0:
                a_, fa = c_, fc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b_, fb = c_, fc
                if side == 1:
                    fa *= 0.5
                side = 1
            if b_ - a_ < tol_m or fc == 0.0:
                break
        x = 0.5 * (a_ + b_) if fc != 0.0 else c_
        out[i] = math.sqrt(x * x + h * h)


def equilibrium_fiber_lengths(lmt_m, activation, /, *, muscle_params, curve_params, vmt_m_s=None,
                              tol_m=1e-13, max_iter=200):
    r"""Fibre lengths at which tendon and fibre forces balance (initial states).

    Parameters
    ----------
    lmt_m : array_like, shape (n,)
        Musculotendon lengths, m.
    activation : array_like, shape (n,)
        Activations.
    muscle_params : ndarray, shape (n, 4)
        :func:`pack_muscle_parameters`.
    curve_params : ndarray
        :meth:`HillCurves.as_array`.
    vmt_m_s : array_like, shape (n,), optional
        Musculotendon lengthening velocities (m/s). None: isometric equilibrium (fibre velocity zero).
    tol_m : float
        Bracket width at which the root search stops, m.
    max_iter : int
        Iteration cap of the safeguarded regula falsi.

    Returns
    -------
    ndarray, shape (n,)
        Fibre lengths l_M (m).

    Notes
    -----
    Solves :math:`f_T(\varepsilon_T(l_M)) = \cos\alpha\,(a f_L f_V(\tilde v) + f_{PE} + \beta\tilde v)` for
    :math:`l_M`, with :math:`\tilde v = v_{MT}\cos\alpha / v_{max}`: the whole MT velocity is taken up by the
    fibre, so the tendon length and force are momentarily stationary (:math:`dF_T/dt = 0`); with
    :math:`v_{MT} = 0` the fibre velocity is exactly zero. The root is bracketed between the shortest fibre
    (pennation at ``max_pennation_rad``) and the fibre length at which the tendon is exactly slack; a slack
    musculotendon returns the latter. On the descending limb several equilibria can exist; the one found lies
    in that bracket.
    """
    lmt = np.ascontiguousarray(lmt_m, dtype=float).ravel()
    act = np.ascontiguousarray(activation, dtype=float).ravel()
    vmt = np.zeros_like(lmt) if vmt_m_s is None else np.ascontiguousarray(vmt_m_s, dtype=float).ravel()
    mp = np.ascontiguousarray(muscle_params, dtype=float)
    if not (lmt.shape == act.shape == vmt.shape) or mp.shape != (lmt.size, N_MUSCLE_PARAMS):
        raise ValueError("lmt_m, activation, vmt_m_s must have shape (n,) and muscle_params (n, 4)")
    out = np.empty_like(lmt)
    _equilibrium_kernel(lmt, vmt, act, mp, np.ascontiguousarray(curve_params, dtype=float), float(tol_m),
                        int(max_iter), out)
    return out


def fiber_power_W(fiber_force_N, fiber_velocity_m_s, /):
    """Power delivered by the fibres, ``-F_M v_M`` (W): positive when shortening under tension (generation)."""
    return -np.asarray(fiber_force_N, dtype=float) * np.asarray(fiber_velocity_m_s, dtype=float)


def musculotendon_power_W(tendon_force_N, mt_velocity_m_s, /):
    """Power delivered by the whole musculotendon to the skeleton, ``-F_T v_MT`` (W), generation positive."""
    return -np.asarray(tendon_force_N, dtype=float) * np.asarray(mt_velocity_m_s, dtype=float)


def positive_negative_work_J(power_W, time_s, /):
    """Positive and negative work of sampled powers (generation > 0), integrating each sign separately.

    Parameters
    ----------
    power_W : array_like, shape (n,) or (n, m)
        Power samples (time on axis 0), e.g. :func:`fiber_power_W` of m muscles.
    time_s : array_like, shape (n,)
        Increasing sample times.

    Returns
    -------
    positive_J, negative_J : ndarray, shape () or (m,)
        Integrals of ``max(P, 0)`` and ``min(P, 0)`` of the piecewise-linear interpolant of P; an interval
        whose ends differ in sign is split at its zero crossing, so ``positive + negative`` equals the
        trapezoidal integral of P exactly.
    """
    p = np.asarray(power_W, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if p.shape[0] != t.shape[0] or t.ndim != 1:
        raise ValueError("power_W must have the samples of time_s on axis 0")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time_s must be strictly increasing")
    dt = np.diff(t).reshape((-1,) + (1,) * (p.ndim - 1))
    p0, p1 = p[:-1], p[1:]
    pos0, pos1 = np.maximum(p0, 0.0), np.maximum(p1, 0.0)
    neg0, neg1 = np.minimum(p0, 0.0), np.minimum(p1, 0.0)
    cross = (p0 * p1) < 0.0
    # at a crossing the positive end contributes a triangle 0.5 * P_pos * dt * P_pos / (P_pos - P_neg)
    denom = np.where(cross, np.abs(p0) + np.abs(p1), 1.0)
    pos = np.where(cross, 0.5 * dt * (pos0 + pos1) ** 2 / denom, 0.5 * dt * (pos0 + pos1))
    neg = np.where(cross, -0.5 * dt * (neg0 + neg1) ** 2 / denom, 0.5 * dt * (neg0 + neg1))
    return pos.sum(axis=0), neg.sum(axis=0)
