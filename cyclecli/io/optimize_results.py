"""The result folder of ``cyclecli optimize``: its file formats and the criterion file reader.

Output folder (docs/design.md section 5)::

    excitations.toml     optimal excitations in the `simulate` format
    tracking.parquet     kind tracking_result: quantity, crank_angle_deg, simulated, target_mean, target_sd
    rms_errors.csv       quantity,rms,unit,rms_pct_of_range,rms_sd_units; rows as Table 2 of NH98, then the
                         total of the normalised forms (no physical total across units)
    result.json          criterion, J, status, method (anneal | cmaes), n_eval, n_generations, penalty counters
                         (n_failed, n_out_of_band, n_not_steady),
                         wall time, seed, configuration, versions, bike_fit (hip
                         position, crank length, their sources and the loop check), conditions (cadence
                         and brake power ridden, and their sources), energetics of the 4th revolution
                         (cyclecli.model.energetics) (written last)
    simulation.parquet   kind simulation_result: the last revolution, muscle rows (muscle, group, crank_angle_deg,
                         time_s, force_N, power_W, activation, ...) of the optimal solution
    checkpoint.json      the annealer's (or CMA-ES's) state (resume with --resume)

The stage that fills it (configuration, resume decision, bike fit, the optimisation) is
:mod:`cyclecli.stages.optimize`.

A user criterion file::

    [criterion]
    name = "forces_and_timing"
    terms = [["pedal_force_x", 1.0], ["pedal_force_y", 1.0], ["emg_timing", 1.0]]
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli import __version__
from cyclecli.config import load_toml
from cyclecli.conventions import QUANTITY_UNITS, TRACKED_QUANTITIES
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import file_sha256, write_text_atomic
from cyclecli.io.tables import write_table
from cyclecli.optimize.criteria import (
    EMG_TIMING,
    NAMED_CRITERIA,
    RMS_ROWS,
    Criterion,
    TrackingTargets,
    criterion_from_mapping,
    rms_table,
)

TRACKING_KIND = "tracking_result"
SIMULATION_KIND = "simulation_result"
SCHEMA_VERSION = 1
RESULT_FILES = ("excitations.toml", "tracking.parquet", "rms_errors.csv", "simulation.parquet", "result.json")

def load_criterion(spec: str, /) -> Criterion:
    """``J1``..``J7`` or the path of a criterion TOML file (``[criterion]`` with ``name`` and ``terms``)."""
    if spec in NAMED_CRITERIA:
        return NAMED_CRITERIA[spec]
    path = Path(spec)
    if path.suffix != ".toml":
        raise UserInputError(f"unknown criterion {spec!r}; expected one of {', '.join(NAMED_CRITERIA)} or a "
                             ".toml file", key="criterion")
    raw = load_toml(path)
    if set(raw) != {"criterion"} or not isinstance(raw["criterion"], dict):
        raise UserInputError("expected exactly one [criterion] table with 'name' and 'terms'", path=path,
                             key="criterion")
    unknown = sorted(set(raw["criterion"]) - {"name", "terms"})
    if unknown:
        raise UserInputError(f"unknown key(s) {unknown}; allowed: name, terms", path=path,
                             key=f"criterion.{unknown[0]}")
    try:
        return criterion_from_mapping({"name": path.stem, **raw["criterion"]})
    except ValueError as exc:
        raise UserInputError(str(exc), path=path, key="criterion.terms") from None


def tracking_frame(tracked, targets: TrackingTargets, /) -> pd.DataFrame:
    """Long table of the simulated curves next to the targets (kind ``tracking_result``)."""
    tracked = np.asarray(tracked, dtype=float)
    rows = []
    for k, q in enumerate(TRACKED_QUANTITIES):
        rows.append(pd.DataFrame({"quantity": q, "crank_angle_deg": targets.crank_angle_deg,
                                  "simulated": tracked[k], "target_mean": targets.mean[k],
                                  "target_sd": targets.sd[k], "units": QUANTITY_UNITS[q]}))
    return pd.concat(rows, ignore_index=True)


def rms_csv(table: dict, /) -> str:
    """``rms_errors.csv`` text: ``quantity,rms,unit,rms_pct_of_range,rms_sd_units`` in Table 2 order, then
    ``total``.

    ``table`` is :func:`~cyclecli.optimize.criteria.rms_table` (or just its physical rows). ``rms`` is in the
    row's unit; ``rms_pct_of_range`` in percent of the subjects' mean-curve range (EMG timing: of 360 deg);
    ``rms_sd_units`` in inter-subject SDs. The ``total`` row sums the normalised forms; its ``rms`` is ``nan``:
    the physical rows have different units and are not summed (per-unit sub-totals are in ``result.json``).
    """
    if "physical" not in table:  # physical rows only
        table = {"physical": table}
    phys = table["physical"]
    pct = table.get("pct_of_range", {})
    sdu = table.get("sd_units", {})
    units = {**QUANTITY_UNITS, EMG_TIMING: "deg", "total": ""}

    def fmt(v):
        return "nan" if v is None or not math.isfinite(v) else repr(float(v))

    lines = ["quantity,rms,unit,rms_pct_of_range,rms_sd_units"]
    for q in RMS_ROWS:
        lines.append(f"{q},{fmt(phys.get(q))},{units[q]},{fmt(pct.get(q))},{fmt(sdu.get(q))}")
    lines.append(f"total,nan,,{fmt(pct.get('total'))},{fmt(sdu.get('total'))}")
    return "\n".join(lines) + "\n"


def versions() -> dict:
    """Versions of cyclecli, Python and the numerical libraries (pycma's: the CMA-ES method's)."""
    import cma
    import numba
    import scipy

    return {"cyclecli": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "cma": cma.__version__,
            "platform": platform.platform()}


def write_optimize_results(out_dir, /, *, result, criterion: Criterion,
                           targets: TrackingTargets, tracked, simulation: pd.DataFrame | None,
                           configuration: dict, provenance: dict, bike_fit: dict | None = None,
                           energetics: dict | None = None, conditions: dict | None = None) -> list[Path]:
    """Write the output folder (all but ``checkpoint.json``); every file atomically, ``result.json`` last.

    Parameters
    ----------
    out_dir : path-like
    result : cyclecli.optimize.run.OptimizationResult
    criterion : Criterion
    targets : TrackingTargets
    tracked : ndarray, shape (7, n_grid)
        The tracked curves of the optimal solution (what the criterion saw).
    simulation : pandas.DataFrame or None
        The last-revolution muscle table of the optimal solution.
    configuration : dict
        Everything needed to reproduce the run (criterion, settings, seed, workers...).
    provenance : dict
        Input files -> sha256.
    bike_fit : dict, optional
        Hip position and crank length used, their sources and the loop check (``result.json`` ``bike_fit``).
    energetics : dict, optional
        :meth:`~cyclecli.model.energetics.RevolutionEnergetics.to_dict` of the optimum's 4th revolution.
    conditions : dict, optional
        Cadence and brake power ridden and their sources (:meth:`cyclecli.model.conditions.RideConditions.to_dict`,
        ``result.json`` ``conditions``).
    """
    from cyclecli.io.excitations import write_excitations
    from cyclecli.model.excitation import ExcitationPattern

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    pattern = ExcitationPattern.from_vector(result.x)
    paths.append(write_excitations(pattern, out / "excitations.toml",
                                   header=f"cyclecli optimize: criterion {criterion.name}, J = {result.j:.6g}, "
                                          f"status {result.status}, seed {result.seed}"))
    write_table(tracking_frame(tracked, targets), out / "tracking.parquet", kind=TRACKING_KIND,
                schema_version=SCHEMA_VERSION, units={"crank_angle_deg": "deg", "simulated": "see units column",
                                                      "target_mean": "see units column",
                                                      "target_sd": "see units column"},
                criterion=criterion.name, provenance=provenance)
    paths.append(out / "tracking.parquet")
    rms_all = rms_table(tracked, result.x, targets)
    rms = rms_all["physical"]
    paths.append(write_text_atomic(out / "rms_errors.csv", rms_csv(rms_all)))
    if simulation is not None:
        write_table(simulation, out / "simulation.parquet", kind=SIMULATION_KIND, schema_version=SCHEMA_VERSION,
                    criterion=criterion.name, provenance=provenance)
        paths.append(out / "simulation.parquet")
    record = {
        "criterion": criterion.name, "criterion_terms": criterion.to_dict()["terms"],
        "J": result.j, "objective": result.f, "mean_cadence_rpm": result.cadence_rpm,
        "status": result.status, "message": result.message, "n_eval": result.n_eval,
        "method": getattr(result, "method", "anneal"),
        "n_wasted_speculative": result.n_wasted, "n_temperatures": result.n_temperatures,
        "n_generations": getattr(result, "n_generations", 0),
        "n_failed": result.n_failed, "n_out_of_band": result.n_out_of_band,
        "n_not_steady": result.n_not_steady,
        "wall_time_s": result.wall_time_s, "seed": result.seed, "resumed": result.resumed,
        "rms": rms, "rms_normalised": {k: v for k, v in rms_all.items() if k != "physical"},
        "bike_fit": bike_fit, "conditions": conditions, "energetics": energetics, "configuration": configuration,
        "provenance": provenance, "versions": versions(),
        "written_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    paths.append(write_text_atomic(out / "result.json", json.dumps(_clean(record), indent=2, allow_nan=False)
                                   + "\n"))
    return paths


def _clean(obj):
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def input_provenance(*paths) -> dict:
    """Input file -> sha256 for existing files."""
    return {str(p): file_sha256(p) for p in paths if p is not None and Path(p).is_file()}


_RENAME = {"muscle_force_N": "force_N", "muscle_power_W": "power_W"}


def simulation_table(last_revolution: dict, /) -> pd.DataFrame:
    """Long muscle table of ``simulation.parquet`` from a ``SimulationResult.last_revolution`` record.

    One row per (muscle, crank-angle sample) of the right leg: ``muscle``, ``group``, ``crank_angle_deg``,
    ``time_s``, ``force_N`` (tendon force), ``power_W`` (musculotendon power, positive when generating) and every
    other per-muscle array of the record (2-D, samples x muscles; right leg = first 15 columns) under its own
    name, plus the per-sample curves (tracked quantities, joint angles, cadence) repeated per muscle.
    """
    from cyclecli.conventions import MUSCLE_GROUPS, MUSCLE_NAMES

    rec = {k: np.asarray(v) for k, v in last_revolution.items() if isinstance(v, (np.ndarray, list, tuple))}
    angle = np.asarray(last_revolution["crank_angle_deg"], dtype=float)
    n = angle.size
    per_muscle = {k: v for k, v in rec.items() if v.ndim == 2 and v.shape[0] == n and v.shape[1] >= len(MUSCLE_NAMES)}
    per_sample = {k: v for k, v in rec.items() if v.ndim == 1 and v.shape[0] == n and k != "crank_angle_deg"}
    rows = []
    for i, (m, g) in enumerate(zip(MUSCLE_NAMES, MUSCLE_GROUPS, strict=True)):
        d = {"muscle": m, "group": g, "crank_angle_deg": angle}
        d.update({k: v for k, v in per_sample.items()})
        d.update({_RENAME.get(k, k): v[:, i] for k, v in per_muscle.items()})
        rows.append(pd.DataFrame(d))
    return pd.concat(rows, ignore_index=True)
