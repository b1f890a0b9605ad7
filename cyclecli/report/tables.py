"""Table 2 of Neptune & Hull (1998): RMS tracking errors per quantity, one column per criterion, in three forms.

The RMS errors are recomputed from each result folder's ``tracking.parquet`` (simulated vs. target mean and SD)
and ``excitations.toml`` (vs. the EMG timing targets), so the table always matches the curves in Figure 3, and are
checked against the optimiser's own ``rms_errors.csv``; a disagreement is logged as a warning naming the file.
The row formulas are those of the optimiser (:func:`cyclecli.optimize.criteria.curve_rms_forms`,
:func:`~cyclecli.optimize.criteria.emg_rms_forms`).

Forms (:class:`~cyclecli.optimize.criteria.RmsForm`, docs/report.md): ``physical`` (deg, N, N m; sub-totals per
unit, no total across units), ``pct_of_range`` (percent of the peak-to-peak range of the subjects' mean curve;
EMG timing in percent of 360 deg) and ``sd_units`` (inter-subject SDs), each normalised form with the sum of its
rows as total. The paper's Table 2 (``cyclecli/data/neptune_hull_1998_table2.csv``, typed from the paper) states
no units; it is compared with the ``pct_of_range`` form (:data:`PAPER_FORM`, reasoning in docs/report.md).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import io
import logging
import math

import numpy as np

from cyclecli.conventions import (
    EMG_GROUP_OF,
    EXCITATION_GROUPS,
    QUANTITY_UNITS,
    TRACKED_QUANTITIES,
    circular_difference_deg,
)
from cyclecli.io.atomic import write_text_atomic
from cyclecli.optimize.criteria import (
    PHYSICAL_SUBTOTALS,
    RMS_ROWS,
    RmsForm,
    curve_rms_forms,
    emg_rms_forms,
    with_totals,
)
from cyclecli.report.results import CriterionResult, Targets

logger = logging.getLogger(__name__)

TABLE2_ROWS = (*RMS_ROWS, "total")
"""Rows of the normalised forms and of the paper's Table 2: the eight rows of
:data:`cyclecli.optimize.criteria.RMS_ROWS` (seven tracked quantities and the EMG timing, in the paper's order; the
one definition) and their sum. The transcription ``neptune_hull_1998_table2.csv`` lists them in this order (tested
against the paper's text)."""
PHYSICAL_ROWS = (*RMS_ROWS, *PHYSICAL_SUBTOTALS)
"""Rows of the physical form: the eight rows and one sub-total per unit."""
NORMALISED_FORMS = (RmsForm.PCT_OF_RANGE, RmsForm.SD_UNITS)

PAPER_FORM = RmsForm.PCT_OF_RANGE
"""The form of our table that is set beside the paper's Table 2 (see docs/report.md for why)."""
PAPER_TABLE2_FILE = "neptune_hull_1998_table2.csv"
"""Transcription of NH98 Table 2 in ``cyclecli/data`` (typed from the paper text)."""

ROW_LABELS = {
    "pedal_angle": "Pedal angle",
    "pedal_force_x": "Pedal force Fx",
    "pedal_force_y": "Pedal force Fy",
    "crank_torque": "Crank torque",
    "hip_moment": "Hip moment",
    "knee_moment": "Knee moment",
    "ankle_moment": "Ankle moment",
    "emg_timing": "EMG timing",
    "total": "Total",
    "total_deg": "Sub-total deg",
    "total_N": "Sub-total N",
    "total_N_m": "Sub-total N m",
}
ROW_UNITS = {**QUANTITY_UNITS, "emg_timing": "deg", "total": "", "total_deg": "deg", "total_N": "N",
             "total_N_m": "N m"}
FORM_UNITS = {RmsForm.PCT_OF_RANGE: "% of range", RmsForm.SD_UNITS: "SD"}
FORM_TITLES = {RmsForm.PHYSICAL: "physical units", RmsForm.PCT_OF_RANGE: "percent of the subjects' mean-curve range "
                                                                         "(EMG timing: of 360 deg)",
               RmsForm.SD_UNITS: "inter-subject SD units"}

CONSISTENCY_ATOL = 1e-3
"""Absolute tolerance (in each row's unit) for agreement with ``rms_errors.csv`` (written with finite precision)."""

EMG_SD_FALLBACK_DEG = 20.0
"""SD of an EMG onset/offset whose table gives none, when the result does not record its own (the default of
``cyclecli optimize``'s ``emg_sd_fallback_deg``)."""


@dataclasses.dataclass(frozen=True)
class Table2:
    """Table 2.

    Attributes
    ----------
    criteria : tuple of str
        Column names, in order.
    values : dict
        Physical form: row (one of :data:`PHYSICAL_ROWS`) -> tuple of floats, one per criterion (NaN when not
        available).
    normalised : dict
        Form value (``"pct_of_range"``, ``"sd_units"``) -> row (:data:`TABLE2_ROWS`) -> tuple of floats.
    """

    criteria: tuple
    values: dict
    normalised: dict = dataclasses.field(default_factory=dict)

    def value(self, row: str, criterion: str, form=RmsForm.PHYSICAL) -> float:
        """One cell of one form."""
        rows = self.values if RmsForm(form) is RmsForm.PHYSICAL else self.normalised[str(RmsForm(form))]
        return rows[row][self.criteria.index(criterion)]


@dataclasses.dataclass(frozen=True)
class PaperTable2:
    """NH98 Table 2 as transcribed: row (:data:`TABLE2_ROWS`) -> value per criterion J1..J7 (no units given)."""

    criteria: tuple
    values: dict
    labels: dict

    def value(self, row: str, criterion: str) -> float:
        """One cell (NaN for a criterion the paper does not have)."""
        if criterion not in self.criteria:
            return math.nan
        return self.values[row][self.criteria.index(criterion)]


def read_paper_table2(path=None, /) -> PaperTable2:
    """Read the transcription of NH98 Table 2 (default: the package's ``neptune_hull_1998_table2.csv``)."""
    import pandas as pd

    if path is None:
        path = importlib.resources.files("cyclecli") / "data" / PAPER_TABLE2_FILE
    df = pd.read_csv(str(path)).set_index("quantity")
    crits = tuple(c for c in df.columns if c != "label")
    return PaperTable2(criteria=crits, values={r: tuple(float(v) for v in df.loc[r, list(crits)]) for r in TABLE2_ROWS},
                       labels={r: str(df.loc[r, "label"]) for r in TABLE2_ROWS})


def emg_timing_residuals(result: CriterionResult, targets: Targets, /, *,
                         sd_fallback_deg: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Circular onset/offset differences (deg) of the result's blocks from the EMG targets, and their SDs.

    Over the model groups with EMG (:data:`~cyclecli.conventions.EMG_GROUP_OF`: HAMS timing for both BFsh and
    HAMS, PSOAS excluded); an SD the table lacks is ``sd_fallback_deg`` (default: the result's
    ``emg_sd_fallback_deg``, else :data:`EMG_SD_FALLBACK_DEG`), as in the optimiser. Empty without EMG targets.
    """
    if sd_fallback_deg is None:
        cfg = result.result.get("configuration") if isinstance(result.result, dict) else None
        sd_fallback_deg = float((cfg or {}).get("emg_sd_fallback_deg", EMG_SD_FALLBACK_DEG))
    diffs, sds = [], []
    if targets.emg is None:
        return np.array(diffs), np.array(sds)
    for g in EXCITATION_GROUPS:
        emg_group = EMG_GROUP_OF.get(g)
        if emg_group is None or emg_group not in targets.emg.index:
            continue
        ex = result.excitations[g]
        row = targets.emg.loc[emg_group]
        if not (math.isfinite(float(row["onset_deg"])) and math.isfinite(float(row["offset_deg"]))):
            continue
        for key in ("onset", "offset"):
            diffs.append(circular_difference_deg(ex[f"{key}_deg"], float(row[f"{key}_deg"])))
            sd = float(row.get(f"{key}_sd_deg", math.nan))
            sds.append(sd if math.isfinite(sd) and sd > 0 else sd_fallback_deg)
    return np.asarray(diffs, dtype=float), np.asarray(sds, dtype=float)


def result_rms_forms(result: CriterionResult, targets: Targets, /) -> dict:
    """The eight Table 2 rows of one result in the three forms, each with its totals (form value -> row -> v)."""
    rows = {f: {} for f in RmsForm}
    for q in TRACKED_QUANTITIES:
        d = result.tracking[q]
        forms = curve_rms_forms(d["simulated"].to_numpy(float), d["target_mean"].to_numpy(float),
                                d["target_sd"].to_numpy(float))
        for f, v in forms.items():
            rows[f][q] = v
    d, sd = emg_timing_residuals(result, targets)
    emg = emg_rms_forms(d, sd)
    if math.isnan(emg[RmsForm.PHYSICAL]) and "emg_timing" in result.rms_file:
        # no EMG targets here: the optimiser's own value (physical and, when written, the normalised forms)
        emg = {RmsForm.PHYSICAL: result.rms_file["emg_timing"],
               RmsForm.PCT_OF_RANGE: result.rms_file.get("emg_timing:pct_of_range", math.nan),
               RmsForm.SD_UNITS: result.rms_file.get("emg_timing:sd_units", math.nan)}
    for f, v in emg.items():
        rows[f]["emg_timing"] = v
    return {str(f): with_totals(rows[f], f) for f in RmsForm}


def build_table2(results, targets: Targets, /) -> Table2:
    """Table 2 from result folders.

    Parameters
    ----------
    results : sequence of CriterionResult
        One per criterion (column order).
    targets : Targets

    Returns
    -------
    Table2
        The physical form (eight rows and per-unit sub-totals) and the two normalised forms (eight rows and
        their sum; a missing EMG timing counting as 0).
    """
    phys = {row: [] for row in PHYSICAL_ROWS}
    norm = {str(f): {row: [] for row in TABLE2_ROWS} for f in NORMALISED_FORMS}
    for r in results:
        forms = result_rms_forms(r, targets)
        for row in PHYSICAL_ROWS:
            v = forms["physical"][row]
            phys[row].append(v)
            written = r.rms_file.get(row)
            if written is not None and math.isfinite(written) and not math.isnan(v) \
                    and abs(written - v) > CONSISTENCY_ATOL:
                logger.warning("%s: %s RMS %.4g differs from %.4g recomputed from the result files",
                               r.folder / "rms_errors.csv", row, written, v)
        for f in NORMALISED_FORMS:
            for row in TABLE2_ROWS:
                norm[str(f)][row].append(forms[str(f)][row])
    return Table2(criteria=tuple(r.criterion for r in results), values={k: tuple(v) for k, v in phys.items()},
                  normalised={f: {k: tuple(v) for k, v in rows.items()} for f, rows in norm.items()})


def _fmt(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.1f}"


def _cell(v: float) -> str:
    return "" if math.isnan(v) else repr(float(v))


def table2_markdown(table: Table2, /) -> str:
    """Table 2 in physical units as a GitHub-flavoured Markdown table (one decimal, as in the paper)."""
    head = "| Quantity | Unit | " + " | ".join(table.criteria) + " |"
    rule = "|---|---|" + "---:|" * len(table.criteria)
    lines = ["**Table 2.** RMS errors between the simulated and the subjects' mean quantities for each criterion, "
             "in physical units.", "", head, rule]
    for row in PHYSICAL_ROWS:
        cells = " | ".join(_fmt(v) for v in table.values[row])
        label = f"*{ROW_LABELS[row]}*" if row in PHYSICAL_SUBTOTALS else ROW_LABELS[row]
        lines.append(f"| {label} | {ROW_UNITS[row]} | {cells} |")
    lines += ["", "Sub-totals: sums of the rows of one unit. There is no total across units (deg, N and N m do not "
              "add); the normalised forms (table2_normalised.md) have totals."]
    return "\n".join(lines) + "\n"


def table2_csv(table: Table2, /) -> str:
    """Table 2 in physical units as CSV: ``quantity,unit,<criterion>...`` with full precision."""
    buf = io.StringIO()
    buf.write(",".join(["quantity", "unit", *table.criteria]) + "\n")
    for row in PHYSICAL_ROWS:
        buf.write(",".join([row, ROW_UNITS[row], *(_cell(v) for v in table.values[row])]) + "\n")
    return buf.getvalue()


def table2_normalised_markdown(table: Table2, /) -> str:
    """The normalised forms of Table 2 as Markdown (one table per form, totals in bold)."""
    lines = []
    for f in NORMALISED_FORMS:
        rows = table.normalised[str(f)]
        lines += [f"**Table 2, {FORM_TITLES[f]}** (form `{f}`).", "",
                  "| Quantity | " + " | ".join(table.criteria) + " |", "|---|" + "---:|" * len(table.criteria)]
        for row in TABLE2_ROWS:
            cells = " | ".join(_fmt(v) if f is RmsForm.PCT_OF_RANGE else
                               ("n/a" if math.isnan(v) else f"{v:.2f}") for v in rows[row])
            label = f"**{ROW_LABELS[row]}**" if row == "total" else ROW_LABELS[row]
            lines.append(f"| {label} | {cells} |")
        lines.append("")
    lines.append("Percent of range: 100 RMS / (max - min of the subjects' mean curve); EMG timing: 100 RMS / 360 deg. "
                 "SD units: RMS over the grid of (simulated - mean) / SD; EMG timing: RMS of each onset/offset "
                 "residual divided by its SD. Totals: sums of the eight rows.")
    return "\n".join(lines) + "\n"


def table2_normalised_csv(table: Table2, /) -> str:
    """The normalised forms as one CSV: ``quantity,form,unit,<criterion>...``."""
    buf = io.StringIO()
    buf.write(",".join(["quantity", "form", "unit", *table.criteria]) + "\n")
    for f in NORMALISED_FORMS:
        for row in TABLE2_ROWS:
            buf.write(",".join([row, str(f), FORM_UNITS[f], *(_cell(v) for v in table.normalised[str(f)][row])])
                      + "\n")
    return buf.getvalue()


def paper_comparison_rows(table: Table2, paper: PaperTable2, /) -> list:
    """``[(row, [(criterion, paper value, our value in PAPER_FORM), ...]), ...]`` for :data:`TABLE2_ROWS`."""
    ours = table.normalised[str(PAPER_FORM)]
    return [(row, [(c, paper.value(row, c), ours[row][k]) for k, c in enumerate(table.criteria)])
            for row in TABLE2_ROWS]


def paper_comparison_markdown(table: Table2, paper: PaperTable2, /) -> str:
    """The paper's Table 2 column by column beside ours (:data:`PAPER_FORM`)."""
    head = "| Quantity | " + " | ".join(f"{c} paper | {c} ours" for c in table.criteria) + " |"
    rule = "|---|" + "---:|---:|" * len(table.criteria)
    lines = [f"**Table 2 beside Neptune & Hull (1998).** Paper: Table 2 as printed (no units stated). Ours: form "
             f"`{PAPER_FORM}` ({FORM_TITLES[PAPER_FORM]}); see docs/report.md for why this form is compared.", "",
             head, rule]
    for row, cells in paper_comparison_rows(table, paper):
        txt = " | ".join(f"{_fmt(p)} | {_fmt(o)}" for _, p, o in cells)
        label = f"**{ROW_LABELS[row]}**" if row == "total" else ROW_LABELS[row]
        lines.append(f"| {label} | {txt} |")
    return "\n".join(lines) + "\n"


def paper_comparison_csv(table: Table2, paper: PaperTable2, /) -> str:
    """``quantity,<criterion>_paper,<criterion>_ours...`` (ours in :data:`PAPER_FORM`)."""
    buf = io.StringIO()
    buf.write(",".join(["quantity", *(f"{c}_{w}" for c in table.criteria for w in ("paper", "ours"))]) + "\n")
    for row, cells in paper_comparison_rows(table, paper):
        buf.write(",".join([row, *(x for _, p, o in cells for x in (_cell(p), _cell(o)))]) + "\n")
    return buf.getvalue()


def write_table2(table: Table2, out_dir, /, *, paper: PaperTable2 | None = None) -> list:
    """Write ``table2.md/.csv`` (physical), ``table2_normalised.md/.csv`` and, with ``paper``,
    ``table2_paper.md/.csv`` atomically into ``out_dir``; returns the paths.
    """
    from pathlib import Path

    out_dir = Path(out_dir)
    paths = [write_text_atomic(out_dir / "table2.md", table2_markdown(table)),
             write_text_atomic(out_dir / "table2.csv", table2_csv(table))]
    if table.normalised:
        paths += [write_text_atomic(out_dir / "table2_normalised.md", table2_normalised_markdown(table)),
                  write_text_atomic(out_dir / "table2_normalised.csv", table2_normalised_csv(table))]
    if paper is not None:
        paths += [write_text_atomic(out_dir / "table2_paper.md", paper_comparison_markdown(table, paper)),
                  write_text_atomic(out_dir / "table2_paper.csv", paper_comparison_csv(table, paper))]
    return paths
