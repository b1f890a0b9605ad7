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
* ``paths``: the gait2392 path points (OpenSim records: fixed, conditional, moving) of the 25 muscles the 15
  Neptune & Hull (1998) actuators stand for (the representatives' paths and the others', which the torque-angle
  check ``bench/equivalent_muscles.py`` sums).
* ``actuators``: the 15 actuators in the model team's order with group, the components they stand for, force
  weights, the lumped Delp (1990) parameters (SIMM leg-model values, semimembranosus Lopt/Lts un-swapped as in
  gait2392; peak forces summed, optimal fibre length, tendon slack length and pennation force-weighted), and the
  representative (:data:`REPRESENTATIVES`), its reason, and a constant path offset (:data:`PATH_OFFSETS_M`).
* ``parameter_sets``: ``neptune_hull_1998`` = NH98 Table 1 (:data:`NH98_TABLE1`, the default) and ``delp1990`` =
  the lumped Delp values above (for comparison: Delp's summed strengths; their force-weighted lengths were made
  for the force-weighted mean paths this file no longer carries), per actuator (pennation in degrees).
* ``curves``: common constants, the SIMM (Schutte 1993) splines and the Thelen (2003) constants.
* ``polynomials``: per actuator, exponents and coefficients of the hot-path polynomial ``L(q)`` in the joint
  coordinates it crosses, with the fit range and the achieved maximum errors.

Equivalent actuators
--------------------
NH98 (Methods) lumped muscles into equivalent actuators the SIMM way: "the isometric force in each equivalent
muscle was adjusted so that the torque-angle curve matched the summed torque-angle curves of the lumped
muscles". An equivalent actuator is therefore one muscle's line of action with an adjusted force. Every Table 1
row but the vasti repeats one Delp (1990) muscle's optimal fibre length, tendon slack length and pennation; that
muscle is the representative (:data:`REPRESENTATIVES`) and its path is the actuator's path. VAS-1 and VAS-3 fit no
Delp vastus path (their Lopt + Lts are 0.308 and 0.168 m). VAS-1's line of action is the vastus lateralis path
with a proximal origin, a constant length offset in its femur-fixed first segment (:data:`PATH_OFFSETS_M`);
VAS-3 takes Delp's vastus medialis slack length instead of Table 1's (:data:`TABLE1_DEPARTURES`, the one Table 1
number not in force; docs/muscle-model.md). ``bench/equivalent_muscles.py`` checks the rule:
each actuator's isometric torque-angle curves against the summed curves of its components. (Until issue 21 the
path was the force-weighted mean of the components' paths; those polynomials are gone.)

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
from cyclecli.model.muscle_definitions import (
    ACTUATOR_COMPONENTS,
    NH98_TABLE1,
    PATH_OFFSETS_M,
    REPRESENTATIVES,
    TABLE1_ATTRIBUTION,
    TABLE1_DEPARTURES,
)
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

def parameter_sets_record(actuators: list, /) -> dict:
    """The parameter tables of the data file: NH98 Table 1 (default) and the lumped Delp (1990) values."""
    nh = {}
    for name in MUSCLE_NAMES:
        row, f0, lo, lts, pen = NH98_TABLE1[name]
        nh[name] = {"table1_row": row, "peak_isometric_force_N": f0, "optimal_fiber_length_m": lo,
                    "tendon_slack_length_m": lts, "pennation_at_optimal_deg": pen}
        if name in TABLE1_DEPARTURES:
            key, value, reason = TABLE1_DEPARTURES[name]
            nh[name][key] = value
            nh[name]["departure"] = {"key": key, "table1_value": {"tendon_slack_length_m": lts}[key],
                                     "reason": reason}
    delp = {a["name"]: {"peak_isometric_force_N": a["peak_isometric_force_N"],
                        "optimal_fiber_length_m": a["optimal_fiber_length_m"],
                        "tendon_slack_length_m": a["tendon_slack_length_m"],
                        "pennation_at_optimal_deg": float(np.degrees(a["pennation_at_optimal_rad"]))}
            for a in actuators}
    return {
        "default": "neptune_hull_1998",
        "neptune_hull_1998": {
            "source": "Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341, Table 1 (per leg), typed from the "
                      "paper; 59 of its 60 numbers (VAS-3's tendon slack length is Delp's: muscles.*.departure); "
                      "each actuator on its representative's path (actuators.*.representative); VAS-1/2/3 -> "
                      "vastus lateralis/intermedius/medialis by the order of the Delp (1990) tendon slack lengths "
                      "(the paper gives no order), VAS-1 with the path offset of actuators.*.path_offset_m.",
            "muscles": nh},
        "delp1990": {
            "source": "Delp SL et al. (1990) IEEE Trans Biomed Eng 37:757-767 (SIMM leg_r.msl values, "
                      "semimembranosus Lopt/Lts as gait2392), lumped into the 15 NH98 actuators: forces summed, "
                      "lengths and pennation force-weighted. For comparison only: the lengths were made for the "
                      "force-weighted mean paths, and the actuators now ride their representatives' paths.",
            "muscles": delp},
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
            "representative": REPRESENTATIVES[name][0],
            "representative_reason": REPRESENTATIVES[name][1],
            "path_offset_m": PATH_OFFSETS_M.get(name, (0.0, "none"))[0],
            "path_offset_reason": PATH_OFFSETS_M.get(name, (0.0, "none: the representative's path as it is"))[1],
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


def _reusable_polynomial(previous, name, rep, offset, tolerances):
    """The polynomial record of ``previous`` (an earlier data file) if it was fitted to exactly this function.

    That is: the same single representative path, no offset, the same fit range, origin and tolerances (the fit
    is deterministic, so a refit would give the same record). ``None`` otherwise.
    """
    if previous is None:
        return None
    acts = {a["name"]: a for a in previous.get("actuators", [])}
    old = acts.get(name)
    poly = previous.get("polynomials", {}).get(name)
    if old is None or poly is None or offset != 0.0:
        return None
    same_path = old.get("representative", rep) == rep and (old.get("components") == [rep]
                                                          or "representative" in old)
    same_fit = (previous.get("fit_range_deg") == {k: list(v) for k, v in FIT_RANGE_DEG.items()}
                and previous.get("polynomial_origin_rad") == list(POLYNOMIAL_ORIGIN_RAD)
                and poly.get("tolerance_m") == {"length": tolerances[0], "moment_arm": tolerances[1]}
                and old.get("path_offset_m", 0.0) == 0.0)
    return dict(poly) if same_path and same_fit else None


def build(reference_path, /, *, previous=None) -> dict:
    """Build the package muscle-data record from the reference JSON (see the module docstring).

    ``previous``: an earlier data file's record whose polynomials are reused where they were fitted to the same
    function (:func:`_reusable_polynomial`; the rectus femoris fit alone takes tens of minutes).
    """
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
        rep = act["representative"]
        comp_paths = [MusclePath(rep, tuple(path_point_from_opensim(p) for p in paths[rep]))]
        if act["path_offset_m"]:
            comp_paths = [comp_paths[0].with_origin_moved(act["path_offset_m"])]
        crossed = tuple(sorted(comp_paths[0].coordinates_crossed))

        def length_fn(q, path=comp_paths[0]):
            return path_length_and_moment_arms(path, skeleton, q)

        tol_l, tol_r = TOLERANCE_OVERRIDES_M.get(act["name"], (LENGTH_TOLERANCE_M, MOMENT_ARM_TOLERANCE_M))
        rec = _reusable_polynomial(previous, act["name"], rep, act["path_offset_m"], (tol_l, tol_r))
        if rec is not None:
            polys[act["name"]] = rec
            logger.info("%s: polynomial reused from the previous file (same path and fit)", act["name"])
            continue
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
    """Refresh the parameter sets, curves, attribution and the actuators' reasons of an existing record (no refit).

    The representatives and path offsets, which the polynomials were fitted to, must be unchanged.
    """
    out = dict(record)
    out["attribution"] = dict(record["attribution"])
    out["attribution"].pop("substitution", None)
    out["attribution"]["table1"] = TABLE1_ATTRIBUTION
    keys = list(record)
    tail = {k: out.pop(k) for k in keys[keys.index("actuators") + 1:] if k not in ("parameter_sets", "curves")}
    acts = []
    for a in record["actuators"]:
        rep, reason = REPRESENTATIVES[a["name"]]
        offset, offset_reason = PATH_OFFSETS_M.get(a["name"], (0.0, "none: the representative's path as it is"))
        if a.get("representative") != rep or a.get("path_offset_m") != offset:
            raise ValueError(f"{a['name']}: representative or path offset changed; rebuild (no --update-tables)")
        acts.append(dict(a, representative_reason=reason, path_offset_reason=offset_reason))
    out["actuators"] = acts
    out["parameter_sets"] = parameter_sets_record(acts)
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
    parser.add_argument("--reuse", type=Path, default=None, metavar="JSON",
                        help="an earlier data file whose polynomials are reused where fitted to the same function")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.update_tables:
        record = update_tables(json.loads(Path(args.reference).read_text(encoding="utf-8")))
    else:
        previous = None if args.reuse is None else json.loads(args.reuse.read_text(encoding="utf-8"))
        record = build(args.reference, previous=previous)
    write_text_atomic(args.out, json.dumps(record, indent=1) + "\n")
    logger.info("wrote %s", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
