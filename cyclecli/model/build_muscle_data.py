r"""Generate ``cyclecli/model/data/muscles_neptune_hull_1998.json`` from the Delp-lineage reference geometry.

Run once, offline (the package never reads the reference folder at run time)::

    python3 -m cyclecli.model.build_muscle_data ../shared/reference/geometry/delp_sagittal_right_leg.json

or, to refresh only the parameter tables and curves of the shipped file (no refit of the paths)::

    python3 -m cyclecli.model.build_muscle_data --update-tables cyclecli/model/data/muscles_neptune_hull_1998.json

What it writes
--------------
* ``attribution``: gait2392 / Delp et al. (1990), opensim-models (Apache-2.0), and the SIMM leg-model file the
  musculotendon parameters come from.
* ``skeleton``: the joint offsets and the knee translation knots of the gait2392 right leg.
* ``paths``: the gait2392 path points (OpenSim records: fixed, conditional, moving) of the 25 muscles lumped into
  the 15 Neptune & Hull (1998) actuators.
* ``actuators``: the 15 actuators in the model team's order with group, components, force weights and lumped
  parameters: Delp (1990) SIMM leg-model values (semimembranosus Lopt/Lts un-swapped as in gait2392), peak forces
  summed, optimal fibre length, tendon slack length and pennation force-weighted.
* ``parameter_sets``: ``neptune_hull_1998`` = NH98 Table 1 (:data:`NH98_TABLE1`, the default),
  ``delp1990`` = the lumped Delp values above, and ``nh98_forces_delp_lengths`` = Table 1 peak forces and
  pennation with the delp1990 optimal fibre and tendon slack lengths (the lengths fit our gait2392 paths, the
  forces are the paper's strengths), all per actuator (pennation in degrees).
* ``curves``: common constants, the SIMM (Schutte 1993) splines and the Thelen (2003) constants.
* ``polynomials``: per actuator, exponents and coefficients of the hot-path polynomial ``L(q)`` in the joint
  coordinates it crosses, with the fit range and the achieved maximum errors.

Lumped actuators
----------------
A lumped actuator's path is the force-weighted mean of its components' paths: ``L = sum_i w_i L_i`` and hence
``r = sum_i w_i r_i`` with ``w_i = F0_i / sum F0``. This is the equivalent line of action for components sharing
one excitation and equal normalised force: the lumped force ``F = sum F_i`` then produces the summed joint torque
``sum F_i r_i`` exactly. It lies inside the envelope of the components by construction.

Polynomial fit
--------------
Each actuator's length is fitted by a polynomial in the raw joint coordinates (rad) over the cycling range of
motion (:data:`FIT_RANGE_DEG`), jointly to the exact lengths and the exact analytic moment arms, each residual
normalised by its tolerance (:data:`LENGTH_TOLERANCE_M`, :data:`MOMENT_ARM_TOLERANCE_M`). Lawson's iteratively
reweighted least squares turns the fit into an approximate minimax fit. The exponent set allows a separate degree
per coordinate and a lower total degree for the cross terms; the cheapest set (fewest terms) that meets both
tolerances with a margin on a finer validation grid is kept; where none does (discontinuities of the Delp paths),
the most accurate candidate within :data:`MAX_TERMS` terms is kept and its error recorded.

References
----------
Delp SL et al. (1990) IEEE Trans Biomed Eng 37:757-767.
Lawson CL (1961) Contributions to the theory of linear least maximum approximation. PhD thesis, UCLA.
Menegaldo LL, de Toledo Fleury A, Weber HI (2004) Moment arms and musculotendon lengths estimation for a
three-dimensional lower-limb model. J Biomech 37:1447-1453 (polynomial musculotendon lengths).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import logging
from pathlib import Path

import numpy as np

from cyclecli.conventions import MUSCLE_GROUPS, MUSCLE_NAMES
from cyclecli.model.musclegeometry import POLYNOMIAL_ORIGIN_RAD, skeleton_from_record
from cyclecli.model.paths import (
    CONDITIONAL_TOLERANCE_RAD,
    COORDINATES,
    MusclePath,
    PointKind,
    path_length_and_moment_arms,
    path_point_from_opensim,
)

logger = logging.getLogger(__name__)

DEFAULT_OUTPUT = Path(__file__).resolve().parent / "data" / "muscles_neptune_hull_1998.json"

FIT_RANGE_DEG = {"hip_flexion": (10.0, 110.0), "knee_flexion": (10.0, 130.0), "ankle_dorsiflexion": (-40.0, 30.0)}
"""Cycling range of motion over which the polynomials are fitted (deg)."""

LENGTH_TOLERANCE_M = 0.3e-3
MOMENT_ARM_TOLERANCE_M = 1.0e-3
TOLERANCE_OVERRIDES_M = {"iliacus": (0.33e-3, 1.1e-3), "rectus_femoris": (0.3e-3, 1.3e-3)}
"""(length, moment arm) tolerances where the exact path jumps at a via-point switch and no smooth fit can beat
half the jump: iliacus 0.564 mm / 1.889 mm at 45 deg hip flexion, rectus femoris 2.27 mm in moment arm at 83.65
deg knee flexion (docs/muscle-geometry.md)."""
FIT_MARGIN = 0.8
"""A candidate is accepted when its validation error is below ``FIT_MARGIN`` times each tolerance."""
MAX_TERMS = 45
LAWSON_ITERATIONS = 40
LAWSON_SCREEN = 2.5
"""Lawson refinement is tried only when the plain least-squares score is within this factor of acceptable."""

ACTUATOR_COMPONENTS = {
    "iliacus": ("iliacus_r",),
    "psoas": ("psoas_r",),
    "gluteus_maximus": ("glut_max1_r", "glut_max2_r", "glut_max3_r"),
    "adductor_magnus": ("add_mag1_r", "add_mag2_r", "add_mag3_r"),
    "vastus_medialis": ("vas_med_r",),
    "vastus_intermedius": ("vas_int_r",),
    "vastus_lateralis": ("vas_lat_r",),
    "medial_hamstrings": ("semimem_r", "semiten_r"),
    "biceps_femoris_long": ("bifemlh_r",),
    "soleus": ("soleus_r",),
    "other_plantarflexors": ("tib_post_r", "flex_dig_r", "flex_hal_r", "per_brev_r", "per_long_r"),
    "biceps_femoris_short": ("bifemsh_r",),
    "gastrocnemius": ("med_gas_r", "lat_gas_r"),
    "rectus_femoris": ("rect_fem_r",),
    "tibialis_anterior": ("tib_ant_r",),
}
"""gait2392 muscles lumped into each actuator of :data:`cyclecli.conventions.MUSCLE_NAMES` (its group:
:data:`cyclecli.conventions.MUSCLE_GROUPS`)."""


NH98_TABLE1 = {
    # actuator: (Table 1 row, peak isometric force N, optimal fibre length m, tendon slack length m, pennation deg)
    "biceps_femoris_short": ("BF-short", 502.0, 0.173, 0.100, 23.0),
    "gastrocnemius": ("GAS", 2225.0, 0.045, 0.408, 17.0),
    "adductor_magnus": ("Adductor Magnus", 1250.0, 0.131, 0.260, 5.0),
    "gluteus_maximus": ("Gluteus Maximus", 1250.0, 0.144, 0.145, 5.0),
    "medial_hamstrings": ("Medial Hamstrings", 1698.0, 0.080, 0.359, 15.0),
    "biceps_femoris_long": ("Biceps Femoris Long", 896.0, 0.109, 0.341, 0.0),
    "iliacus": ("Iliacus", 788.0, 0.100, 0.090, 7.0),
    "psoas": ("Psoas", 625.0, 0.104, 0.130, 8.0),
    "rectus_femoris": ("RF", 974.0, 0.084, 0.346, 5.0),
    "soleus": ("Soleus", 3549.0, 0.030, 0.268, 25.0),
    "other_plantarflexors": ("Other Plantarflexors", 3250.0, 0.031, 0.310, 12.0),
    "tibialis_anterior": ("TA", 1375.0, 0.098, 0.223, 5.0),
    # VAS-1/2/3: NH98 give no order. Mapped by the order of the Delp (1990) tendon slack lengths (VM 0.126 <
    # VI 0.136 < VL 0.157 m), which minimises the squared slack-length change; the alternative that keeps VL's
    # exact 0.157 m (VAS-2 -> VL, VAS-1 -> VI, VAS-3 -> VM) is discussed in docs/muscle-model.md.
    "vastus_lateralis": ("VAS-1", 2125.0, 0.087, 0.221, 3.0),
    "vastus_intermedius": ("VAS-2", 2125.0, 0.087, 0.157, 3.0),
    "vastus_medialis": ("VAS-3", 2125.0, 0.087, 0.081, 3.0),
}
"""Neptune & Hull (1998) Table 1 ("Musculotendon actuator parameters per leg"), typed from the paper, mapped to
our actuators (the paper's row name first)."""


TABLE1_ATTRIBUTION = ("parameter_sets.neptune_hull_1998 (the default) is Table 1 of Neptune & Hull (1998); the "
                      "Delp (1990) values lumped into the 15 actuators (the actuators table) are kept as "
                      "parameter_sets.delp1990; parameter_sets.nh98_forces_delp_lengths takes the Table 1 peak "
                      "forces and pennation with the delp1990 fibre and tendon slack lengths. Paths, and the force "
                      "weights of lumped paths, are Delp's for all three.")
"""Attribution of the parameter tables (``attribution.table1`` of the data file)."""


def parameter_sets_record(actuators: list, /) -> dict:
    """The parameter tables of the data file.

    NH98 Table 1 (default), the lumped Delp (1990) values, and NH98 forces/pennation with Delp lengths
    (``nh98_forces_delp_lengths``).
    """
    nh = {}
    for name in MUSCLE_NAMES:
        row, f0, lo, lts, pen = NH98_TABLE1[name]
        nh[name] = {"table1_row": row, "peak_isometric_force_N": f0, "optimal_fiber_length_m": lo,
                    "tendon_slack_length_m": lts, "pennation_at_optimal_deg": pen}
    delp = {a["name"]: {"peak_isometric_force_N": a["peak_isometric_force_N"],
                        "optimal_fiber_length_m": a["optimal_fiber_length_m"],
                        "tendon_slack_length_m": a["tendon_slack_length_m"],
                        "pennation_at_optimal_deg": float(np.degrees(a["pennation_at_optimal_rad"]))}
            for a in actuators}
    mixed = {name: {"table1_row": nh[name]["table1_row"],
                    "peak_isometric_force_N": nh[name]["peak_isometric_force_N"],
                    "optimal_fiber_length_m": delp[name]["optimal_fiber_length_m"],
                    "tendon_slack_length_m": delp[name]["tendon_slack_length_m"],
                    "pennation_at_optimal_deg": nh[name]["pennation_at_optimal_deg"]}
             for name in MUSCLE_NAMES}
    return {
        "default": "neptune_hull_1998",
        "neptune_hull_1998": {
            "source": "Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341, Table 1 (per leg), typed from the "
                      "paper; VAS-1/2/3 -> vastus lateralis/intermedius/medialis by the order of the Delp (1990) "
                      "tendon slack lengths (the paper gives no order).",
            "muscles": nh},
        "delp1990": {
            "source": "Delp SL et al. (1990) IEEE Trans Biomed Eng 37:757-767 (SIMM leg_r.msl values, "
                      "semimembranosus Lopt/Lts as gait2392), lumped into the 15 NH98 actuators: forces summed, "
                      "lengths and pennation force-weighted.",
            "muscles": delp},
        "nh98_forces_delp_lengths": {
            "source": "Rule: peak isometric force and pennation of Neptune RR, Hull ML (1998) J Biomech Eng "
                      "120:334-341, Table 1 (as parameter_sets.neptune_hull_1998); optimal fibre length and "
                      "tendon slack length of parameter_sets.delp1990 (Delp et al. 1990, lumped), because the "
                      "lengths must fit the paths, which are gait2392's (Delp lineage), not NH98's SIMM paths. "
                      "The VAS-1/2/3 mapping does not matter here (equal force and pennation).",
            "muscles": mixed},
    }


def curves_record() -> dict:
    """The normalised curves and common constants of the data file (read by ``HillCurves.from_record``)."""
    from cyclecli.model.musculotendon.curves import SIMM_ACTIVE_FL_KNOTS, SIMM_PASSIVE_FL_KNOTS, SIMM_TENDON_KNOTS

    return {
        "default": "simm_schutte1993",
        "common": {
            "source": "Zajac (1989) v_max = 10 l_o/s; Schutte et al. (1993) force-velocity (kv 0.15, slope_k 0.13, "
                      "fmax 1.4) and damping 0.1, as coded in OpenSim Schutte1993Muscle_Deprecated::"
                      "calcFiberVelocity.",
            "max_contraction_velocity_lopt_s": 10.0, "fv_curvature": 0.15, "fv_eccentric_max": 1.4,
            "fv_eccentric_slope_k": 0.13, "damping_norm": 0.1},
        "simm_schutte1993": {
            "source": "SIMM curves: default properties of OpenSim 4.6 Schutte1993Muscle_Deprecated "
                      "(constructProperties; read with bench/opensim_schutte1993_reference.py). Passive force "
                      "exp(8 (l - 1)) / e^4 (calcNonzeroPassiveForce, used while the passive spline is default).",
            "active_fl_knots": {"x": list(SIMM_ACTIVE_FL_KNOTS[0]), "y": list(SIMM_ACTIVE_FL_KNOTS[1])},
            "tendon_knots": {"x": list(SIMM_TENDON_KNOTS[0]), "y": list(SIMM_TENDON_KNOTS[1])},
            "passive_fl_exp_rate": 8.0, "passive_fl_exp_offset": 4.0,
            "passive_fl_knots_unused": {"x": list(SIMM_PASSIVE_FL_KNOTS[0]), "y": list(SIMM_PASSIVE_FL_KNOTS[1])}},
        "thelen2003": {
            "source": "Thelen DG (2003) J Biomech Eng 125:70-77 (gamma 0.45, passive strain 0.6, k_PE 4, toe 0.33, "
                      "k_toe 3); tendon strain at F0 0.033 (Zajac 1989).",
            "active_fl_shape_factor": 0.45, "passive_fl_strain_at_f0": 0.6, "passive_fl_shape_factor": 4.0,
            "tendon_strain_at_f0": 0.033, "tendon_toe_force_norm": 0.33, "tendon_toe_shape_factor": 3.0},
    }


def skeleton_record(reference: dict, /) -> dict:
    """Joint offsets and knee knots of the gait2392 right leg, from the reference JSON."""
    joints = reference["joints"]
    knee = reference["knee_translation"]
    return {
        "hip_in_pelvis_m": joints["hip_r"]["parent_offset_translation_m"],
        "ankle_in_tibia_m": joints["ankle_r"]["parent_offset_translation_m"],
        "calcn_in_talus_m": joints["subtalar_r"]["parent_offset_translation_m"],
        "toes_in_calcn_m": joints["mtp_r"]["parent_offset_translation_m"],
        "knee_tx_knots_knee_angle_rad": knee["tx_knots_x_rad"],
        "knee_tx_knots_m": knee["tx_knots_y_m"],
        "knee_ty_knots_knee_angle_rad": knee["ty_knots_x_rad"],
        "knee_ty_knots_m": knee["ty_knots_y_m"],
        "ankle_axis_gait2392": joints["ankle_r"]["spatial_transform"][0]["axis"],
    }


def _path_record(muscle: dict) -> list:
    keep = ("name", "type", "body", "x", "y", "z", "coordinate", "active_range_rad")
    out = []
    for p in muscle["path_points"]:
        rec = {k: p[k] for k in keep if k in p}
        for ax in "xyz":
            f = p.get(f"{ax}_function")
            if f is not None:
                rec[f"{ax}_function"] = {"knots_x_rad": f["knots_x_rad"], "knots_y_m": f["knots_y_m"]}
        out.append(rec)
    return out


def simm_parameters(reference: dict, /) -> dict:
    """Delp (1990) SIMM leg-model parameters per gait2392 muscle name, semimembranosus corrected.

    The SIMM ``leg_r.msl`` file has semimembranosus optimal fibre length and tendon slack length swapped
    (0.359 / 0.080 m; the gait92.msl header calls it a SIMM 4.0 error); Delp (1990) and gait2392 give
    Lopt = 0.080 m, Lts = 0.359 m, which are used here.
    """
    rows = {r["muscle"]: r for r in reference["supplementary_not_verified"]["simm_leg_model_muscles"]
            ["parameter_comparison"]}
    out = {}
    for name, r in rows.items():
        lopt, lts = r["Lopt_simm_leg"], r["Lts_simm_leg"]
        if name == "semimem_r":
            lopt, lts = min(lopt, lts), max(lopt, lts)
        out[name] = {"peak_isometric_force_N": r["Fmax_simm_leg"], "optimal_fiber_length_m": lopt,
                     "tendon_slack_length_m": lts, "pennation_at_optimal_deg": r["penn_deg_simm_leg"],
                     "gait2392_peak_isometric_force_N": r["Fmax_gait2392"],
                     "gait2392_optimal_fiber_length_m": r["Lopt_gait2392"],
                     "gait2392_tendon_slack_length_m": r["Lts_gait2392"],
                     "gait2392_pennation_at_optimal_deg": r["penn_deg_gait2392"]}
    return out


def actuator_records(params: dict, /) -> list:
    """The 15 lumped actuators: components, force weights and lumped Delp (1990) parameters."""
    out = []
    for name, group in zip(MUSCLE_NAMES, MUSCLE_GROUPS, strict=True):
        comps = ACTUATOR_COMPONENTS[name]
        f = np.array([params[c]["peak_isometric_force_N"] for c in comps], dtype=float)
        w = f / f.sum()

        def wmean(key, w=w, comps=comps):
            return float(np.dot(w, [params[c][key] for c in comps]))

        out.append({
            "name": name,
            "group": group,
            "components": list(comps),
            "weights": [float(x) for x in w],
            "peak_isometric_force_N": float(f.sum()),
            "optimal_fiber_length_m": wmean("optimal_fiber_length_m"),
            "tendon_slack_length_m": wmean("tendon_slack_length_m"),
            "pennation_at_optimal_rad": float(np.deg2rad(wmean("pennation_at_optimal_deg"))),
        })
    return out


def exponent_set(crossed, degrees, cross_degree) -> np.ndarray:
    """Exponents (n_terms, 3) of a polynomial in the crossed coordinates.

    Each coordinate ``crossed[i]`` has its own maximum degree ``degrees[i]``; mixed terms have total degree at
    most ``cross_degree``. Terms are sorted lexicographically.
    """
    terms = []
    for e in itertools.product(*[range(d + 1) for d in degrees]):
        if sum(1 for x in e if x > 0) > 1 and sum(e) > cross_degree:
            continue
        full = [0, 0, 0]
        for j, ej in zip(crossed, e, strict=True):
            full[j] = ej
        terms.append(full)
    return np.array(sorted(terms), dtype=np.int64)


def design_matrices(q, exponents, /):
    """Values (n, t) and partial derivatives (3, n, t) of the monomials in ``q - POLYNOMIAL_ORIGIN_RAD``.

    ``q`` (n, 3) are joint coordinates in rad; the monomials are in deviations from the centre of the cycling
    range, which keeps high-degree terms small and the fit and its evaluation well conditioned.
    """
    q = np.asarray(q, dtype=float) - np.asarray(POLYNOMIAL_ORIGIN_RAD)
    e = np.asarray(exponents)
    value = np.prod(q[:, None, :] ** e[None], axis=2)
    deriv = np.empty((3,) + value.shape)
    for j in range(3):
        ej = e.copy()
        ej[:, j] = np.maximum(ej[:, j] - 1, 0)
        deriv[j] = e[:, j] * np.prod(q[:, None, :] ** ej[None], axis=2)
    return value, deriv


def fit_grid(crossed, n_per_axis, /, *, extra_rad=None) -> np.ndarray:
    """Tensor grid (n, 3) over :data:`FIT_RANGE_DEG` in the crossed coordinates (others at mid-range), rad.

    ``extra_rad`` maps a coordinate index to additional abscissae (e.g. both sides of a via-point switch).
    """
    axes = []
    for j, name in enumerate(COORDINATES):
        lo, hi = np.deg2rad(FIT_RANGE_DEG[name])
        if j in crossed:
            ax = np.linspace(lo, hi, n_per_axis)
            extra = [v for v in (extra_rad or {}).get(j, ()) if lo <= v <= hi]
            axes.append(np.unique(np.concatenate([ax, extra])))
        else:
            axes.append(np.array([0.5 * (lo + hi)]))
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _lawson_fit(a, b, *, iterations=60):
    """Approximately minimax solution of ``a c ~ b`` by Lawson's reweighted least squares."""
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    an = a / scale
    w = np.full(b.size, 1.0 / b.size)
    best_c, best_err = None, np.inf
    for _ in range(iterations):
        sw = np.sqrt(w)
        c = np.linalg.lstsq(an * sw[:, None], b * sw, rcond=None)[0]
        res = np.abs(an @ c - b)
        err = res.max()
        if err < best_err:
            best_c, best_err = c, err
        w = w * res
        total = w.sum()
        if total <= 0:
            break
        w /= total
    return best_c / scale


def switch_abscissae(paths, /, *, offset_rad=1e-6) -> dict:
    """Both sides of every conditional point's switch: ``{coordinate index: [values, rad]}``.

    The exact path jumps there (slightly); sampling both sides lets the minimax fit balance the error across
    the jump instead of missing it between grid points.
    """
    out = {}
    for path in paths:
        for p in path.points:
            if p.kind is PointKind.CONDITIONAL:
                j = COORDINATES.index(p.coordinate)
                for edge in (p.active_range_rad[0] - CONDITIONAL_TOLERANCE_RAD,
                             p.active_range_rad[1] + CONDITIONAL_TOLERANCE_RAD):
                    out.setdefault(j, []).extend([edge - offset_rad, edge + offset_rad])
    return out


def fit_polynomial(length_fn, crossed, /, *, extra_rad=None, length_tolerance_m=LENGTH_TOLERANCE_M,
                   moment_arm_tolerance_m=MOMENT_ARM_TOLERANCE_M):
    """Choose exponents and fit coefficients for one actuator.

    Parameters
    ----------
    length_fn : callable
        ``length_fn(q) -> (length_m (n,), moment_arm_m (n, 3))`` exact path (unscaled leg).
    crossed : tuple of int
        Coordinates the actuator crosses.
    extra_rad : dict, keyword-only
        Extra abscissae per coordinate for the fit and validation grids (:func:`switch_abscissae`).
    length_tolerance_m, moment_arm_tolerance_m : float, keyword-only
        Tolerances that normalise the residuals and define acceptance.

    Returns
    -------
    dict
        ``exponents``, ``coefficients``, ``max_length_error_m``, ``max_moment_arm_error_m`` (3,), ``n_terms``,
        ``meets_tolerance``.
    """
    ndim = len(crossed)
    q_fit = fit_grid(crossed, 241 if ndim == 1 else 61, extra_rad=extra_rad)
    q_val = fit_grid(crossed, 1201 if ndim == 1 else 121, extra_rad=extra_rad)
    l_fit, r_fit = length_fn(q_fit)
    l_val, r_val = length_fn(q_val)
    if ndim == 1:
        candidates = [((d,), d) for d in range(3, 15)]
    else:
        candidates = [((d1, d2), dc) for d1 in range(3, 13) for d2 in range(3, 13) for dc in range(2, 7)
                      if dc <= max(d1, d2)]
    scored = []
    for degrees, dc in candidates:
        e = exponent_set(crossed, degrees, dc)
        if e.shape[0] > MAX_TERMS:
            continue
        scored.append((e.shape[0], degrees, dc, e))
    scored.sort(key=lambda s: (s[0], sum(s[1])))
    best = None
    best_plain = np.inf
    for n_terms, _degrees, _dc, e in scored:
        v, dv = design_matrices(q_fit, e)
        a = np.vstack([v / length_tolerance_m] + [-dv[j] / moment_arm_tolerance_m for j in crossed])
        b = np.concatenate([l_fit / length_tolerance_m] + [r_fit[:, j] / moment_arm_tolerance_m for j in crossed])
        v_val, dv_val = design_matrices(q_val, e)

        def score_of(c, v_val=v_val, dv_val=dv_val):
            err_l = float(np.abs(v_val @ c - l_val).max())
            err_r = [float(np.abs(-dv_val[j] @ c - r_val[:, j]).max()) if j in crossed else 0.0 for j in range(3)]
            return max(err_l / length_tolerance_m, max(err_r) / moment_arm_tolerance_m), err_l, err_r

        # plain least squares first; Lawson's minimax refinement (about 2x better) only for promising sets
        c = _lawson_fit(a, b, iterations=1)
        score, err_l, err_r = score_of(c)
        promising = score <= LAWSON_SCREEN * FIT_MARGIN or score < best_plain
        best_plain = min(best_plain, score)
        if promising:
            c = _lawson_fit(a, b, iterations=LAWSON_ITERATIONS)
            score, err_l, err_r = score_of(c)
        rec = {"exponents": e.tolist(), "coefficients": c.tolist(), "max_length_error_m": err_l,
               "max_moment_arm_error_m": err_r, "n_terms": n_terms, "score": score,
               "meets_tolerance": bool(score <= 1.0)}
        if best is None or score < best["score"]:
            best = rec
        if score <= FIT_MARGIN:
            return rec
    return best


def build(reference_path, /) -> dict:
    """Build the package muscle-data record from the reference JSON (see the module docstring)."""
    reference_path = Path(reference_path)
    raw = reference_path.read_bytes()
    reference = json.loads(raw)
    skel = skeleton_record(reference)
    params = simm_parameters(reference)
    actuators = actuator_records(params)
    if set(ACTUATOR_COMPONENTS) != set(MUSCLE_NAMES):
        raise RuntimeError("ACTUATOR_COMPONENTS must have one entry per conventions.MUSCLE_NAMES")
    paths = {c: _path_record(reference["muscles"][c]) for n in MUSCLE_NAMES for c in ACTUATOR_COMPONENTS[n]}
    skeleton = skeleton_from_record(skel)
    polys = {}
    for act in actuators:
        comp_paths = [MusclePath(c, tuple(path_point_from_opensim(p) for p in paths[c])) for c in act["components"]]
        crossed = tuple(sorted(set().union(*[p.coordinates_crossed for p in comp_paths])))

        def length_fn(q, comp_paths=comp_paths, weights=act["weights"]):
            total_l = 0.0
            total_r = 0.0
            for path, w in zip(comp_paths, weights, strict=True):
                ln, r = path_length_and_moment_arms(path, skeleton, q)
                total_l = total_l + w * ln
                total_r = total_r + w * r
            return total_l, total_r

        tol_l, tol_r = TOLERANCE_OVERRIDES_M.get(act["name"], (LENGTH_TOLERANCE_M, MOMENT_ARM_TOLERANCE_M))
        rec = fit_polynomial(length_fn, crossed, extra_rad=switch_abscissae(comp_paths), length_tolerance_m=tol_l,
                             moment_arm_tolerance_m=tol_r)
        rec["tolerance_m"] = {"length": tol_l, "moment_arm": tol_r}
        rec["coordinates"] = [COORDINATES[j] for j in crossed]
        polys[act["name"]] = rec
        logger.info("%s: %d terms, length error %.3f mm, moment arm error %s mm", act["name"], rec["n_terms"],
                    rec["max_length_error_m"] * 1e3, [round(x * 1e3, 3) for x in rec["max_moment_arm_error_m"]])
    prov = reference["provenance"]
    return {
        "format": "cyclecli-muscle-geometry",
        "schema_version": 1,
        "description": "Neptune & Hull (1998) bicycle-rider muscles: 15 actuators per leg on Delp (1990) lineage "
                       "paths (gait2392), right leg, unscaled 1.80 m model, OpenSim body frames.",
        "attribution": {
            "paths_and_skeleton": "gait2392 (Delp et al. 1990 lineage), opensim-models "
                                  f"{prov['repository']} @ {prov['repository_commit_read']}, {prov['model_file']}; "
                                  "Apache License 2.0.",
            "parameters": "Delp SL et al. (1990) IEEE Trans Biomed Eng 37:757-767, as in the SIMM leg model file "
                          "leg_r.msl (chrisdembia/opensim-pythonwrap @ 9275b4f7, OpenSim/Utilities/simmToOpenSim/"
                          "test); semimembranosus Lopt/Lts swap corrected as in gait2392.",
            "table1": TABLE1_ATTRIBUTION,
        },
        "generated_by": "python3 -m cyclecli.model.build_muscle_data",
        "source_sha256": hashlib.sha256(raw).hexdigest(),
        "coordinates": list(COORDINATES),
        "fit_range_deg": {k: list(v) for k, v in FIT_RANGE_DEG.items()},
        "polynomial_origin_rad": list(POLYNOMIAL_ORIGIN_RAD),
        "fit_tolerance_m": {"length": LENGTH_TOLERANCE_M, "moment_arm": MOMENT_ARM_TOLERANCE_M},
        "skeleton": skel,
        "paths": paths,
        "component_parameters": params,
        "actuators": actuators,
        "parameter_sets": parameter_sets_record(actuators),
        "curves": curves_record(),
        "polynomials": polys,
    }


def update_tables(record: dict, /) -> dict:
    """Refresh the parameter sets, curves and attribution of an existing record without refitting the paths."""
    out = dict(record)
    out["attribution"] = dict(record["attribution"])
    out["attribution"].pop("substitution", None)
    out["attribution"]["table1"] = TABLE1_ATTRIBUTION
    keys = list(record)
    tail = {k: out.pop(k) for k in keys[keys.index("actuators") + 1:] if k not in ("parameter_sets", "curves")}
    out["parameter_sets"] = parameter_sets_record(record["actuators"])
    out["curves"] = curves_record()
    out.update(tail)
    return out


def main(argv=None) -> int:
    """Command-line entry point: build and write the package JSON (atomically)."""
    from cyclecli.io.atomic import write_text_atomic

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reference", type=Path, help="delp_sagittal_right_leg.json of the shared reference data")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUTPUT)
    parser.add_argument("--update-tables", action="store_true",
                        help="treat REFERENCE as an existing package JSON and refresh only its parameter sets, "
                             "curves and attribution (no refit)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.update_tables:
        record = update_tables(json.loads(Path(args.reference).read_text(encoding="utf-8")))
    else:
        record = build(args.reference)
    write_text_atomic(args.out, json.dumps(record, indent=1) + "\n")
    logger.info("wrote %s", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
