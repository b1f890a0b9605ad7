r"""Hill-type musculotendon mechanics (Zajac 1989) with a damped, invertible force-velocity relation.

The fibre length is the state. Given the musculotendon (MT) length, the fibre length and the activation, the
tendon force follows from the tendon strain, and the fibre velocity follows by inverting the fibre's force
balance in closed form (NH98 eq. 1; Schutte et al. 1993). All muscles share the same normalised curves; a
muscle is described by four numbers (peak isometric force, optimal fibre length, tendon slack length,
pennation at optimal length).

This module is the readable reference: the curves in plain numpy (:func:`active_force_length`,
:func:`passive_force_length`, :func:`force_velocity`, :func:`tendon_force_length`,
:func:`tendon_strain_from_force`, :func:`fiber_force_norm`, :func:`pennation_cosine`), each with its equation
and source, and the curve constants (:class:`HillCurves`, packed for the compiled kernels by
:meth:`HillCurves.as_array` in the layout of :mod:`cyclecli.model.musculotendon.parameters`). The compiled
kernels (:mod:`~cyclecli.model.musculotendon.kernels`, :mod:`~cyclecli.model.musculotendon.simd`) evaluate
the same equations and are tested against these functions (tests/test_model_musculotendon_reference.py).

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
  All compiled kernels evaluate the splines with one evaluator over the packed coefficients
  (:func:`cyclecli.model.musculotendon.kernels.spline_packed`).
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

from cyclecli.model.musculotendon.parameters import (
    C_AFL_LUT,
    C_AFL_N,
    C_AFL_OFF,
    C_DAMPING,
    C_FL_INV_WIDTH,
    C_FV_A,
    C_FV_ECC_D,
    C_FV_ECC_MAX,
    C_INV_SIN_MAX,
    C_KIND,
    C_MIN_LEN,
    C_PE_FLOOR,
    C_PE_INV_DENOM,
    C_PE_RATE,
    C_PE_SHIFT,
    C_T_EPS_TOE,
    C_T_F_TOE,
    C_T_K_LIN,
    C_T_K_TOE,
    C_T_LUT,
    C_T_N,
    C_T_OFF,
    C_T_TOE_DENOM_INV,
    C_VMAX,
    N_CURVE,
    spline_interval_lookup_table,
)
from cyclecli.model.splines import simm_spline_table

__all__ = [
    "CurveSet",
    "HillCurves",
    "SIMM_ACTIVE_FL_KNOTS",
    "SIMM_TENDON_KNOTS",
    "SIMM_TENDON_STRAIN_AT_F0",
    "SIMM_PASSIVE_FL_KNOTS",
    "active_force_length",
    "passive_force_length",
    "force_velocity",
    "tendon_force_length",
    "tendon_strain_from_force",
    "pennation_cosine",
    "fiber_force_norm",
]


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
        p = np.empty(N_CURVE)
        p[C_VMAX] = self.max_contraction_velocity_lopt_s
        p[C_FL_INV_WIDTH] = 1.0 / self.active_fl_shape_factor
        p[C_PE_RATE] = self.passive_fl_shape_factor / self.passive_fl_strain_at_f0
        p[C_PE_INV_DENOM] = 1.0 / math.expm1(self.passive_fl_shape_factor)
        p[C_FV_A] = self.fv_curvature
        p[C_FV_ECC_MAX] = self.fv_eccentric_max
        p[C_FV_ECC_D] = self.eccentric_d
        p[C_DAMPING] = self.damping_norm
        p[C_T_EPS_TOE] = self.tendon_toe_strain
        p[C_T_F_TOE] = self.tendon_toe_force_norm
        p[C_T_K_TOE] = self.tendon_toe_shape_factor
        p[C_T_K_LIN] = self.tendon_linear_stiffness_norm
        p[C_T_TOE_DENOM_INV] = 1.0 / math.expm1(self.tendon_toe_shape_factor)
        p[C_INV_SIN_MAX] = 1.0 / math.sin(self.max_pennation_rad)
        p[C_MIN_LEN] = self.min_fiber_length_norm
        p[C_PE_SHIFT] = 1.0
        p[C_PE_FLOOR] = 1.0
        p[C_KIND] = 0.0
        p[C_AFL_OFF] = p[C_AFL_N] = p[C_T_OFF] = p[C_T_N] = p[C_AFL_LUT] = p[C_T_LUT] = 0.0
        if self.curve_set is CurveSet.THELEN2003:
            return p
        p[C_KIND] = 1.0
        p[C_PE_RATE] = self.passive_fl_exp_rate
        p[C_PE_INV_DENOM] = math.exp(-self.passive_fl_exp_offset)
        p[C_PE_SHIFT] = 0.0
        p[C_PE_FLOOR] = 0.0  # no floor in practice: fibres stay above min_fiber_length_norm
        afl = self.active_fl_table()
        ten = self.tendon_table()
        p[C_AFL_OFF] = N_CURVE
        p[C_AFL_N] = afl.shape[1]
        p[C_T_OFF] = N_CURVE + afl.size
        p[C_T_N] = ten.shape[1]
        # the O(1) interval lookups of the SIMD muscle loop (same interval as spline_packed's select loop)
        # (slot 0 and no block when the knots are too irregular for a small table: the SIMD entry point then
        # hands the muscles to the scalar kernel)
        blocks = [p, afl.ravel(), ten.ravel()]
        end = N_CURVE + afl.size + ten.size
        for slot, table in ((C_AFL_LUT, afl), (C_T_LUT, ten)):
            lut = spline_interval_lookup_table(table[0])
            if lut is not None:
                p[slot] = end
                end += lut.size
                blocks.append(lut)
        return np.concatenate(blocks)

    def active_fl_table(self) -> np.ndarray:
        """Packed SimmSpline (5, n) of the active force-length curve (SIMM curves only)."""
        return simm_spline_table(*self.active_fl_knots)

    def tendon_table(self) -> np.ndarray:
        """Packed SimmSpline (5, n) of the tendon curve, strain axis scaled to ``tendon_strain_at_f0``."""
        x, y = (np.asarray(v, dtype=float) for v in self.tendon_knots)
        return simm_spline_table(x * (self.tendon_strain_at_f0 / SIMM_TENDON_STRAIN_AT_F0), y)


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
