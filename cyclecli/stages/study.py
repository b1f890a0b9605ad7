"""The study's robustness checks and post-hoc analyses (Neptune & Hull 1998, Results and Discussion).

Two pipeline stages of the ``[study]`` table (docs/pipelines.md):

* ``study.initial_state`` (:func:`run_initial_state`): the optimum excitations of one criterion simulated
  from the default initial state and from other initial states (muscle lengths and velocities); the largest
  difference of the 4th-revolution curves. NH98, Discussion: "The simulations were insensitive to the initial
  state (e.g., muscle length and velocity) since the tracking error was computed after the third cycle".
* ``study.report`` (:func:`run_study_report`): Table 2 as mean +- SD over seeds beside the paper's Table 2, the
  measured ranking of the criteria beside the paper's, the start-point spread (NH98: "the initial controls had
  no influence on the resulting rms errors"), the change of each Table 2 row with the peak isometric force
  scaled by +-10 % (NH98: "insensitive"), J6 confined to +-2 SD of the EMG timing, the negative muscle work per
  actuator of J6 vs J7 (BFsh and PSOAS singled out), the post-hoc criterion (JNEG; NH98: "nearly twice the
  errors of J7") and J4 + EMG timing, with Figure 3 (criteria selectable) and Figures 4-5.

Everything is read from result folders (no optimisation here); the muscle work is the package's one rule
(:mod:`cyclecli.model.work`, through :func:`cyclecli.report.figures.negative_work_J`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import numpy as np

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import write_text_atomic

logger = logging.getLogger(__name__)

PAPER_RANKING_NOTE = ("NH98 (Results, Table 2): J4, J6 and J7 lowest and close (71.0, 66.9, 66.3); the other "
                      "criteria 20-60 % above J6; J7's EMG timing error below J6's (10.1 vs 13.4 deg) with a small "
                      "rise in the mechanical errors.")


@dataclasses.dataclass(frozen=True)
class StudyPlan:
    """Which result folder is which run (built by :func:`cyclecli.pipeline.stages.build_stages`).

    Attributes
    ----------
    main : dict
        Label -> (criterion, seed, folder) of the criteria x seeds runs.
    start_points : dict
        Label -> (start excitations file, folder).
    start_point_criterion : str
    peak_force : dict
        Label -> (criterion, factor, folder).
    emg_window : dict
        Label -> (criterion, SD window, folder).
    initial_state : str
        Folder of ``study.initial_state`` ("" if none).
    negative_work_criteria, negative_work_highlight, figure3_criteria, figure45_criteria : tuple of str
    formats : tuple of str
        Figure formats.
    """

    main: dict
    start_points: dict
    start_point_criterion: str
    peak_force: dict
    emg_window: dict
    initial_state: str
    negative_work_criteria: tuple
    negative_work_highlight: tuple
    figure3_criteria: tuple
    figure45_criteria: tuple
    formats: tuple = ("png", "pdf")


# ----------------------------------------------------------------------------------------------------------
# initial-state sensitivity
# ----------------------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class InitialStateConfig:
    """The initial states of :func:`run_initial_state`.

    Attributes
    ----------
    states : tuple of dict
        :class:`cyclecli.pipeline.schema.InitialStateSpec` as dicts (name, cadence_rpm, pedal_angle_offset_deg,
        activation, fiber_length_scale).
    """

    states: tuple = ()


@claims_out_dir
def run_initial_state(result_dir, /, *, out_dir, config: InitialStateConfig) -> Path:
    """Simulate a result's excitations from several initial states; write the 4th-revolution differences.

    Parameters
    ----------
    result_dir : path-like
        Optimisation result folder (``excitations.toml``, ``result.json``: its model, revolutions, peak-force
        factor, bike fit and conditions are used).
    out_dir : path-like
        Writes ``initial_state.csv`` (state, quantity, max_abs_difference, unit, range_of_default,
        relative_difference) and ``initial_state.md``.

    Returns
    -------
    Path
        The Markdown summary.
    """
    from cyclecli.conventions import QUANTITY_UNITS, TRACKED_QUANTITIES
    from cyclecli.io.excitations import read_excitations
    from cyclecli.model.layout import StateLayout
    from cyclecli.model.record import TRACKED_KEYS
    from cyclecli.model.simulate import initial_state, simulate
    from cyclecli.optimize.parallel import ModelBatchSimulator

    result_dir = Path(result_dir)
    rec = _result_json(result_dir)
    cfg = rec.get("configuration", {})
    model_path = cfg.get("model") or None
    revolutions = int(cfg.get("revolutions", 4))
    # the bike fit and conditions the optimisation rode (results written before they were recorded: the file's)
    ride = {what: {k: float(r[k]) for k in keys} for what, keys in (("bike_fit", ("hip_x_m", "hip_y_m",
                                                                                  "crank_length_m")),
                                                                    ("conditions", ("cadence_rpm", "power_W")))
            if isinstance(r := rec.get(what), dict) and all(isinstance(r.get(k), (int, float)) for k in keys)}
    sim_src = ModelBatchSimulator(model_path, revolutions=revolutions,
                                  peak_force_scale=float(cfg.get("peak_force_scale", 1.0)), **ride)
    model, cm = sim_src.model, sim_src.compiled
    pattern = read_excitations(result_dir / "excitations.toml")
    states = [{"name": "default"}, *[dict(s) for s in config.states]]
    curves, summary = {}, {}
    for s in states:
        y0 = initial_state(model, pattern, compiled=cm, cadence_rpm=s.get("cadence_rpm"),
                           pedal_angle_offset_deg=float(s.get("pedal_angle_offset_deg", 0.0) or 0.0),
                           activation=s.get("activation"))
        y0[StateLayout.fiber_length] *= float(s.get("fiber_length_scale", 1.0) or 1.0)
        sim = simulate(model, pattern, revolutions=revolutions, initial=y0, compiled=cm)
        if sim.status != "ok":
            raise UserInputError(f"the simulation from initial state {s['name']!r} {sim.status}; choose a milder "
                                 "state", key="study.initial_states")
        last = sim.last_revolution
        curves[s["name"]] = {q: np.asarray(last[k], dtype=float) for q, k in zip(TRACKED_QUANTITIES, TRACKED_KEYS,
                                                                                strict=True)}
        summary[s["name"]] = {"cadence_rpm": float(sim.cadence_rpm_per_revolution[-1]),
                              "negative_work_J": float(np.sum(last["negative_work_J"]))}
    ref = curves["default"]
    lines = ["state,quantity,max_abs_difference,unit,range_of_default,relative_difference"]
    largest = {}
    for s in states[1:]:
        name = s["name"]
        rows = [(q, float(np.max(np.abs(curves[name][q] - ref[q]))), QUANTITY_UNITS[q],
                 float(np.ptp(ref[q]))) for q in TRACKED_QUANTITIES]
        rows.append(("cadence_rpm", abs(summary[name]["cadence_rpm"] - summary["default"]["cadence_rpm"]), "rpm",
                     float("nan")))
        rows.append(("total_negative_work", abs(summary[name]["negative_work_J"]
                                                - summary["default"]["negative_work_J"]), "J",
                     abs(summary["default"]["negative_work_J"])))
        for q, d, unit, rng in rows:
            rel = d / rng if rng > 0 else float("nan")
            lines.append(f"{name},{q},{d!r},{unit},{rng!r},{rel!r}")
            if q not in largest or d > largest[q][0]:
                largest[q] = (d, unit, rel, name)
    out = Path(out_dir)
    write_text_atomic(out / "initial_state.csv", "\n".join(lines) + "\n")
    md = ["## Initial-state sensitivity", "",
          f"Excitations of `{result_dir.name}` simulated for {revolutions} revolutions from the default initial "
          "state and from:", ""]
    md += [f"* `{s['name']}`: " + ", ".join(f"{k} = {v}" for k, v in s.items() if k != "name" and v is not None)
           for s in states[1:]]
    md += ["", "Largest difference of the last (4th) revolution from the default state (NH98: insensitive):", "",
           "| Quantity | Largest difference | Of the curve's range | State |", "|---|---:|---:|---|"]
    for q, (d, unit, rel, name) in largest.items():
        md.append(f"| {q} | {d:.3g} {unit} | {_pct(rel)} | {name} |")
    md.append("")
    return write_text_atomic(out / "initial_state.md", "\n".join(md))


def _pct(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{100 * v:.2f} %"


def _result_json(folder: Path) -> dict:
    p = Path(folder) / "result.json"
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise UserInputError(f"cannot read the optimisation result ({exc})", path=p) from None


# ----------------------------------------------------------------------------------------------------------
# the study report
# ----------------------------------------------------------------------------------------------------------

def paper_table2() -> dict:
    """NH98 Table 2 (:func:`cyclecli.report.tables.read_paper_table2`): row -> {criterion: value}."""
    from cyclecli.report.tables import read_paper_table2

    t = read_paper_table2()
    return {row: dict(zip(t.criteria, vals, strict=True)) for row, vals in t.values.items()}


class _Tables:
    """Table 2 rows and total of results against one set of targets, each result's forms computed once."""

    def __init__(self, targets):
        self.targets = targets
        self._forms = {}  # id(result) -> (result, forms); the result is kept so that its id stays unique

    def __call__(self, result, form=None) -> dict:
        """Rows and total of ``result`` in ``form`` (default: the form set beside the paper's Table 2,
        :data:`cyclecli.report.tables.PAPER_FORM`, % of the subjects' mean-curve range; docs/report.md says why).
        """
        from cyclecli.report.tables import PAPER_FORM, result_rms_forms

        hit = self._forms.get(id(result))
        if hit is None:
            hit = self._forms[id(result)] = (result, result_rms_forms(result, self.targets))
        return {k: float(v) for k, v in hit[1][str(form or PAPER_FORM)].items()}


def _mean_sd(values) -> tuple[float, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan")


def _cell(mean: float, sd: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    return f"{mean:.1f}" if not math.isfinite(sd) else f"{mean:.1f} ± {sd:.1f}"


@claims_out_dir
def run_study_report(targets_dir, /, *, out_dir, config: StudyPlan) -> Path:
    """Write the study's tables, figures and ``report.md`` (see the module docstring).

    Parameters
    ----------
    targets_dir : path-like
        Targets folder of ``cyclecli inverse-dynamics``.
    out_dir : path-like
    config : StudyPlan
        Which result folder is which run.

    Returns
    -------
    Path
        ``report.md``.
    """
    from cyclecli.report import figures
    from cyclecli.report.results import muscle_table, read_result, read_targets
    from cyclecli.report.tables import PHYSICAL_ROWS, ROW_LABELS, ROW_UNITS, TABLE2_ROWS

    plan = config
    out = Path(out_dir)
    targets = read_targets(targets_dir)
    _table = _Tables(targets)
    paper = paper_table2()
    by_crit: dict = {}
    first: dict = {}
    for _label, (crit, seed, folder) in plan.main.items():
        r = read_result(folder)
        by_crit.setdefault(crit, []).append((seed, r, _table(r)))
        first.setdefault(crit, r)
    crits = list(by_crit)
    stats = {c: {row: _mean_sd([t[row] for _s, _r, t in by_crit[c]]) for row in TABLE2_ROWS} for c in crits}
    record: dict = {"table2_pct_of_range": {c: {row: {"mean": m, "sd": s, "n_seeds": len(by_crit[c]),
                                                     "paper": paper.get(row, {}).get(c)}
                                   for row, (m, s) in stats[c].items()} for c in crits}}

    # --- Table 2, mean +- SD over seeds, beside the paper ---
    csv = ["criterion,quantity,mean,sd,n_seeds,unit,paper"]
    for c in crits:
        for row, (m, s) in stats[c].items():
            p = paper.get(row, {}).get(c)
            csv.append(f"{c},{row},{m!r},{s!r},{len(by_crit[c])},% of range,"
                       f"{'' if p is None or not math.isfinite(p) else repr(p)}")
    write_text_atomic(out / "table2_seeds.csv", "\n".join(csv) + "\n")
    seeds_used = sorted({s for c in crits for s, _r, _t in by_crit[c]}, key=str)
    md = ["# Neptune & Hull (1998): the study", "",
          f"Targets: `{targets.folder}`. Seeds per criterion: {', '.join(map(str, seeds_used))}. Budget and schedule: "
          "see each run's `result.json` (`configuration`).", "",
          "## Table 2: RMS errors, mean ± SD over seeds (paper's value in brackets)", "",
          "In percent of the subjects' mean-curve range (EMG timing: of 360 deg), the form set beside the paper's "
          "Table 2 (docs/report.md); the physical form follows.", "",
          "| Quantity | " + " | ".join(crits) + " |", "|---|" + "---:|" * len(crits)]
    for row in TABLE2_ROWS:
        cells = []
        for c in crits:
            p = paper.get(row, {}).get(c)
            cells.append(_cell(*stats[c][row]) + ("" if p is None or not math.isfinite(p) else f" ({p:.1f})"))
        md.append(f"| {ROW_LABELS.get(row, row)} | " + " | ".join(cells) + " |")
    phys = {c: {row: _mean_sd([_table(r, "physical")[row] for _s, r, _t in by_crit[c]])
                for row in PHYSICAL_ROWS} for c in crits}
    md += ["", "Physical units (per-unit sub-totals):", "",
           "| Quantity | " + " | ".join(crits) + " |", "|---|" + "---:|" * len(crits)]
    for row in PHYSICAL_ROWS:
        unit = ROW_UNITS.get(row, "")
        md.append(f"| {ROW_LABELS.get(row, row)}{f' ({unit})' if unit else ''} | "
                  + " | ".join(_cell(*phys[c][row]) for c in crits) + " |")
    md.append("")
    record["table2_physical"] = {c: {row: {"mean": m, "sd": s} for row, (m, s) in phys[c].items()} for c in crits}

    # --- ranking ---
    md += ["## Ranking of the criteria (total RMS error)", ""]
    ranked = sorted(crits, key=lambda c: (not math.isfinite(stats[c]["total"][0]), stats[c]["total"][0]))
    ref6 = stats.get("J6", {}).get("total", (float("nan"),))[0]
    md += ["| Rank | Criterion | Total (measured) | vs J6 | Total (paper) | vs J6 (paper) |",
           "|---:|---|---:|---:|---:|---:|"]
    p6 = paper["total"].get("J6")
    for k, c in enumerate(ranked, start=1):
        m = stats[c]["total"][0]
        p = paper["total"].get(c)
        md.append(f"| {k} | {c} | {_cell(*stats[c]['total'])} | {_rel(m, ref6)} | "
                  f"{'' if p is None else f'{p:.1f}'} | {'' if p is None else _rel(p, p6)} |")
    paper_rank = sorted(paper["total"], key=paper["total"].get)
    measured_rank = [c for c in ranked if c in paper["total"]]
    md += ["", f"Measured ranking (J1-J7): {' < '.join(measured_rank)}. Paper: {' < '.join(paper_rank)}.",
           "", PAPER_RANKING_NOTE, ""]
    md += _paper_checks(stats)
    record["ranking"] = {"measured": measured_rank, "paper": paper_rank, "all_measured": ranked}

    # --- start points ---
    if plan.start_points:
        c = plan.start_point_criterion
        rows = [("default start (EMG timing)", first[c].folder.name, _table(first[c])["total"])]
        for _label, (sp, folder) in plan.start_points.items():
            rows.append((sp, Path(folder).name, _table(read_result(folder))["total"]))
        tot = [t for _a, _b, t in rows]
        spread = max(tot) - min(tot)
        md += [f"## Start-point insensitivity ({c})", "",
               "NH98: \"the initial controls had no influence on the resulting rms errors\".", "",
               "| Start | Run | Total RMS |", "|---|---|---:|"]
        md += [f"| {a} | `{b}` | {t:.2f} |" for a, b, t in rows]
        md += ["", f"Spread of the totals: {spread:.2f} ({_pct(spread / np.mean(tot))} of their mean).", ""]
        record["start_points"] = {"totals": {b: t for _a, b, t in rows}, "spread": spread}

    # --- peak isometric force ---
    if plan.peak_force:
        md += ["## Peak isometric force ±10 % (all actuators together)", "",
               "NH98: \"the simulations were insensitive to changes (± 10 percent) in the maximum isometric force\". "
               "Change of each Table 2 row (% of range) from the unscaled run of the same criterion and seed:", ""]
        runs = [(crit, f, folder) for crit, f, folder in plan.peak_force.values()]
        md += ["| Quantity | " + " | ".join(f"{c} ×{f:g}" for c, f, _ in runs) + " |", "|---|" + "---:|" * len(runs)]
        tabs = [(_table(read_result(folder)), _table(first[c])) for c, _f, folder in runs]
        record["peak_force"] = {}
        for row in TABLE2_ROWS:
            cells = [f"{t[row] - b[row]:+.2f} ({_rel(t[row], b[row])})" for t, b in tabs]
            md.append(f"| {ROW_LABELS.get(row, row)} | " + " | ".join(cells) + " |")
        for (c, f, _), (t, b) in zip(runs, tabs, strict=True):
            record["peak_force"][f"{c}x{f:g}"] = {row: t[row] - b[row] for row in TABLE2_ROWS}
        md.append("")

    # --- EMG window ---
    if plan.emg_window:
        for _label, (c, k, folder) in plan.emg_window.items():
            t = _table(read_result(folder))
            b = _table(first[c])
            md += [f"## {c} started at the mean EMG timing and confined to ±{k:g} SD of it", "",
                   "NH98 (Discussion): \"the rms errors increased, but simulation results still reproduced the "
                   "major features of pedaling\".", "",
                   f"| Quantity | {c} (free) | {c} (±{k:g} SD) |", "|---|---:|---:|"]
            md += [f"| {ROW_LABELS.get(row, row)} | {b[row]:.1f} | {t[row]:.1f} |" for row in TABLE2_ROWS]
            md.append("")
            record["emg_window"] = {"criterion": c, "sd": k, "free": b, "window": t}

    # --- negative muscle work ---
    nw = [c for c in plan.negative_work_criteria if c in first]
    if nw:
        work = {}
        for c in nw:
            curves = figures.muscle_curves(muscle_table(first[c]))
            work[c] = {m: (v[0], figures.negative_work_J(v[2], v[4])) for m, v in curves.items()}
        muscles = list(work[nw[0]])
        hl = set(plan.negative_work_highlight)
        md += ["## Negative muscle work per revolution (right leg, fibre work, J)", "",
               "NH98 (Discussion): J6 \"allowed substantial negative muscle work to occur, especially for the BFsh "
               "and PSOAS muscles\"; J7 reduced it. Rows in bold: " + ", ".join(sorted(hl)) + ".", "",
               "| Muscle | Group | " + " | ".join(nw) + " |", "|---|---|" + "---:|" * len(nw)]
        csvw = ["muscle,group," + ",".join(f"negative_work_{c}_J" for c in nw)]
        for m in muscles:
            g = work[nw[0]][m][0]
            vals = [work[c][m][1] if m in work[c] else float("nan") for c in nw]
            bold = m in hl or g in hl or any(m.startswith(h) for h in hl)
            name = f"**{m}**" if bold else m
            md.append(f"| {name} | {g} | " + " | ".join(f"{v:.2f}" for v in vals) + " |")
            csvw.append(f"{m},{g}," + ",".join(repr(v) for v in vals))
        totals = [sum(work[c][m][1] for m in work[c]) for c in nw]
        md.append("| all | | " + " | ".join(f"{v:.2f}" for v in totals) + " |")
        md.append("")
        write_text_atomic(out / "negative_work.csv", "\n".join(csvw) + "\n")
        record["negative_work_J"] = {c: {m: v[1] for m, v in work[c].items()} for c in nw}

    # --- post-hoc criterion and J4 + EMG ---
    md += ["## The Discussion's criteria", ""]
    if "JNEG" in stats and "J7" in stats:
        mech = [r for r in TABLE2_ROWS if r not in ("emg_timing", "total")]
        jn = sum(stats["JNEG"][r][0] for r in mech)
        j7 = sum(stats["J7"][r][0] for r in mech)
        md.append(f"* Post-hoc criterion JNEG (negative muscle work only, cadence constrained): mechanical RMS errors "
                  f"sum to {jn:.1f} vs {j7:.1f} for J7 ({jn / j7:.2f}x; NH98: \"nearly twice\").")
        record["posthoc_ratio_to_J7"] = jn / j7
    if "J4EMG" in stats and "J4" in stats:
        md.append(f"* J4 + EMG timing: EMG timing error {_cell(*stats['J4EMG']['emg_timing'])} % vs "
                  f"{_cell(*stats['J4']['emg_timing'])} for J4; total {_cell(*stats['J4EMG']['total'])} vs "
                  f"{_cell(*stats['J4']['total'])} (NH98: timing improved, the other errors increased considerably).")
    md.append("")

    # --- initial state ---
    if plan.initial_state:
        md += [(Path(plan.initial_state) / "initial_state.md").read_text(encoding="utf-8"), ""]

    # --- figures ---
    f3 = [first[c] for c in plan.figure3_criteria if c in first]
    f45 = [first[c] for c in plan.figure45_criteria if c in first]
    for fn, stem, chosen in ((figures.figure3_tracking, "figure3_tracking", f3),
                             (figures.figure4_emg_timing, "figure4_emg_timing", f45),
                             (figures.figure5_magnitudes, "figure5_excitation_magnitudes", f45)):
        if not chosen:
            continue
        _paths, caption = fn(targets, chosen, out / stem, formats=plan.formats)
        md += [f"![{stem}]({stem}.png)", "", caption, ""]
    write_text_atomic(out / "study.json", json.dumps(_json_safe(record), indent=2, allow_nan=False) + "\n")
    return write_text_atomic(out / "report.md", "\n".join(md))


def _rel(value: float, ref: float) -> str:
    if not (math.isfinite(value) and math.isfinite(ref)) or ref == 0:
        return "n/a"
    return f"{100 * (value / ref - 1):+.0f} %"


def _paper_checks(stats: dict) -> list[str]:
    """The paper's qualitative findings, each stated as measured here (a finding, not a test)."""
    need = {"J4", "J6", "J7"}
    if not need <= set(stats):
        return []
    tot = {c: stats[c]["total"][0] for c in stats}
    low = sorted(tot, key=tot.get)[:3]
    others = [c for c in ("J1", "J2", "J3", "J5") if c in tot]
    excess = {c: 100 * (tot[c] / tot["J6"] - 1) for c in others}
    mech = [r for r in stats["J6"] if r not in ("emg_timing", "total")]
    mech6 = sum(stats["J6"][r][0] for r in mech)
    mech7 = sum(stats["J7"][r][0] for r in mech)
    out = ["Measured against the paper's findings:", "",
           f"* Lowest three totals: {', '.join(low)} (paper: J4, J6, J7) -> "
           f"{'agrees' if set(low) == need else 'differs'}."]
    if excess:
        agree = all(20 <= round(v) <= 60 for v in excess.values())
        out.append("* Other criteria above J6 by " + ", ".join(f"{c} {v:+.0f} %" for c, v in excess.items())
                   + f" (paper: +20 to +60 %) -> {'agrees' if agree else 'differs'}.")
    e6, e7 = stats["J6"]["emg_timing"][0], stats["J7"]["emg_timing"][0]
    out.append(f"* EMG timing error J7 {e7:.1f} vs J6 {e6:.1f} (paper: 10.1 vs 13.4) -> "
               f"{'agrees' if e7 < e6 else 'differs'}; mechanical errors J7 {mech7:.1f} vs J6 {mech6:.1f} "
               f"(paper: a small rise, 60.1 vs 53.5) -> {'agrees' if mech7 >= mech6 else 'differs'}.")
    out.append("")
    return out


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
