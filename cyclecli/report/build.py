"""The whole report: Table 2, Figures 3-5, muscle-level figures and ``report.md`` linking them with captions."""

from __future__ import annotations

import dataclasses
import enum
import logging
from pathlib import Path

from cyclecli.errors import UserInputError
from cyclecli.io.atomic import write_text_atomic
from cyclecli.report import figures, tables
from cyclecli.report.results import muscle_table, read_results, read_targets

logger = logging.getLogger(__name__)



class FigureFormat(enum.StrEnum):
    """File format of the report's figures."""

    PNG = "png"
    PDF = "pdf"


FIGURE_FORMATS = tuple(f.value for f in FigureFormat)
"""The figure formats, as strings (the default of :func:`build_report`: both)."""


@dataclasses.dataclass(frozen=True)
class ReportOutput:
    """What :func:`build_report` wrote.

    Attributes
    ----------
    table : cyclecli.report.tables.Table2
    paths : tuple of Path
        Every file written.
    muscle_criterion : str or None
        Criterion of the muscle-level figures (None when they were not drawn).
    muscle_work_J : dict
        Muscle -> (positive, negative) work per revolution (J) for that criterion.
    paper : PaperTable2
        NH98 Table 2 as transcribed (set beside ours in ``table2_paper.md``).
    energetics : dict
        Criterion -> the 4th revolution's energetics record of its ``result.json`` (None when not recorded).
    """

    table: tables.Table2
    paths: tuple
    muscle_criterion: str | None
    muscle_work_J: dict
    paper: tables.PaperTable2 | None = None
    energetics: dict = dataclasses.field(default_factory=dict)


def check_same_targets(result, targets, /, *, rtol: float = 1e-6) -> bool:
    """Warn when a result was optimised against other target curves than those of ``--targets``.

    Table 2 uses each result's own ``target_mean`` (what its criterion saw) while Figure 3 draws the targets
    folder's mean and SD; the two only describe the same comparison when they agree.
    """
    import numpy as np

    for q, d in result.tracking.items():
        t = targets.curves[q]
        a, b = d["crank_angle_deg"].to_numpy(float), t["crank_angle_deg"].to_numpy(float)
        m1, m2 = d["target_mean"].to_numpy(float), t["mean"].to_numpy(float)
        scale = max(float(np.max(np.abs(m2))), 1e-12)
        if a.shape != b.shape or not np.allclose(a, b) or np.max(np.abs(m1 - m2)) > rtol * scale:
            logger.warning("%s: the target curve of %s differs from %s: this result was optimised against other "
                           "targets (Table 2 uses the result's own, Figure 3 draws --targets)",
                           result.folder / "tracking.parquet", q, targets.folder / "targets.parquet")
            return False
    return True


def build_report(result_dirs, targets_dir, out_dir, /, *, muscle_criterion: str | None = None,
                 formats=FIGURE_FORMATS) -> ReportOutput:
    """Write Table 2, Figures 3-5 and the muscle-level figures into ``out_dir``.

    Parameters
    ----------
    result_dirs : sequence of path-like
        Optimisation result folders (one per criterion).
    targets_dir : path-like
        Targets folder of ``cyclecli inverse-dynamics``.
    out_dir : path-like
        Output folder (created).
    muscle_criterion : str, optional
        Criterion whose muscle forces, powers and work are drawn. Default: J7 if present, else the last
        criterion; skipped with a warning when that result has no usable ``simulation.parquet`` (an explicitly
        chosen criterion without one is an error).
    formats : tuple of str
        Figure formats.

    Returns
    -------
    ReportOutput

    Raises
    ------
    UserInputError
        Unreadable or incomplete inputs, or an unknown ``muscle_criterion``. Everything is read and checked
        before the first file is written.
    """
    result_dirs = [Path(d) for d in result_dirs]
    if not result_dirs:
        raise UserInputError("give at least one optimisation result folder", key="RESULT_DIR")
    for f in formats:
        if f not in FIGURE_FORMATS:
            raise UserInputError(f"unknown figure format {f!r}; allowed: {', '.join(FIGURE_FORMATS)}",
                                 key="formats")
    targets = read_targets(targets_dir)
    results = read_results(result_dirs)
    names = [r.criterion for r in results]
    sim = None
    chosen = None
    if muscle_criterion is not None:
        if muscle_criterion not in names:
            raise UserInputError(f"criterion {muscle_criterion!r} not among the results ({', '.join(names)})",
                                 key="muscle_criterion")
        chosen = results[names.index(muscle_criterion)]
        sim = muscle_table(chosen)
    else:
        chosen = results[names.index("J7")] if "J7" in names else results[-1]
        try:
            sim = muscle_table(chosen)
        except UserInputError as exc:
            logger.warning("muscle-level figures skipped: %s", exc)
            chosen = None
    for r in results:
        check_same_targets(r, targets)
    table = tables.build_table2(results, targets)
    paper = tables.read_paper_table2()
    energetics = energetics_rows(results)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = list(tables.write_table2(table, out, paper=paper))
    sections = []
    for fn, stem in ((figures.figure3_tracking, "figure3_tracking"),
                     (figures.figure4_emg_timing, "figure4_emg_timing"),
                     (figures.figure5_magnitudes, "figure5_excitation_magnitudes")):
        written, caption = fn(targets, results, out / stem, formats=formats)
        paths += written
        sections.append((stem, caption))
    work = {}
    if chosen is not None:
        written, captions, work = figures.muscle_figures(chosen, sim, out / f"muscles_{chosen.criterion}",
                                                          formats=formats)
        paths += written
        sections += [(Path(stem).name, cap) for stem, cap in captions.items()]
    md = [f"# cyclecli report: {', '.join(names)}", "",
          f"Targets: `{targets.folder}`. Results: " + ", ".join(f"`{r.folder}`" for r in results) + ".", "",
          tables.table2_markdown(table), tables.table2_normalised_markdown(table),
          tables.paper_comparison_markdown(table, paper), energetics_markdown(energetics)]
    for stem, caption in sections:
        md += [f"![{stem}]({stem}.png)", "", caption, ""]
    if chosen is not None:
        md += [f"Muscle work per revolution, criterion {chosen.criterion} (J):", "",
               "| Muscle | Positive | Negative |", "|---|---:|---:|"]
        md += [f"| {m} | {p:.2f} | {n:.2f} |" for m, (p, n) in work.items()]
        md.append("")
    paths.append(write_text_atomic(out / "report.md", "\n".join(md)))
    return ReportOutput(table=table, paths=tuple(paths), muscle_criterion=None if chosen is None
                        else chosen.criterion, muscle_work_J=work, paper=paper, energetics=energetics)


ENERGETICS_COLUMNS = (("mean_cadence_rpm", "Cadence (rpm)", "{:.1f}"), ("crank_power_W", "Crank power (W)", "{:.1f}"),
                      ("muscle_power_W", "Muscle power (W)", "{:.1f}"), ("fiber_power_W", "Fibre power (W)", "{:.1f}"),
                      ("brake_power_W", "Brake power (W)", "{:.1f}"),
                      ("delta_kinetic_energy_J", "Delta KE (J)", "{:+.2f}"),
                      ("delta_kinetic_energy_fraction", "Delta KE / work", "{:+.1%}"))
"""Columns of the energetics table of report.md: key of the record, header, format."""


def energetics_rows(results, /) -> dict:
    """Criterion -> the ``energetics`` record of its ``result.json`` (None when the result has none).

    A result whose 4th revolution is not at steady state (``steady_state`` false: |delta KE| above the tolerance,
    2 % of the work per revolution) is logged as a warning naming its folder.
    """
    out = {}
    for r in results:
        e = r.result.get("energetics") if isinstance(r.result, dict) else None
        out[r.criterion] = e if isinstance(e, dict) else None
        if out[r.criterion] is not None and not e.get("steady_state", True):
            logger.warning("%s: the 4th revolution is NOT at steady state: delta KE %+.2f J = %+.1f %% of the work "
                           "per revolution (tolerance %g %%)", r.folder / "result.json",
                           e.get("delta_kinetic_energy_J", float("nan")),
                           100 * e.get("delta_kinetic_energy_fraction", float("nan")),
                           100 * e.get("steady_state_tolerance", float("nan")))
    return out


def energetics_markdown(energetics: dict, /) -> str:
    """Power and steady state per criterion (4th revolution), non-steady solutions flagged."""
    head = "| Criterion | " + " | ".join(h for _, h, _ in ENERGETICS_COLUMNS) + " | Steady state |"
    lines = ["**Power and steady state of the 4th revolution** (`result.json` `energetics`, "
             "cyclecli.model.energetics): crank power = both pedals' crank torques x crank speed; muscle power = "
             "mean of the sum over the 30 musculotendons of -F_T v_MT; brake power absorbed by the crank load and "
             "bearing; delta KE = change of the system's kinetic energy over the revolution, relative to the work "
             "per revolution (mean crank power x period).", "", head,
             "|---|" + "---:|" * len(ENERGETICS_COLUMNS) + "---|"]
    for crit, e in energetics.items():
        if e is None:
            lines.append(f"| {crit} | " + " | ".join("n/a" for _ in ENERGETICS_COLUMNS) + " | not recorded |")
            continue
        cells = []
        for key, _, fmt in ENERGETICS_COLUMNS:
            v = e.get(key)
            cells.append("n/a" if v is None else fmt.format(v))
        tol = e.get("steady_state_tolerance", 0.02)
        flag = "yes" if e.get("steady_state") else f"**NO** (\\|delta KE\\| > {100 * tol:g} % of the work)"
        lines.append(f"| {crit} | " + " | ".join(cells) + f" | {flag} |")
    return "\n".join(lines) + "\n"
