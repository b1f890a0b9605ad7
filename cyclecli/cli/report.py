"""``cyclecli report``: Table 2, Figures 3-5 and muscle-level figures from optimisation result folders."""

from __future__ import annotations

import math

import click

from cyclecli.cli._common import console, say_wrote
from cyclecli.report.build import FigureFormat


@click.command("report")
@click.argument("result_dirs", nargs=-1, required=True, type=click.Path(file_okay=False, path_type=str))
@click.option("--targets", "targets", required=True, type=click.Path(path_type=str),
              help="Targets folder written by `cyclecli inverse-dynamics` (targets.parquet, emg_targets.parquet).")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Output folder for table2.md/.csv (physical units), table2_normalised.md/.csv, "
                   "table2_paper.md/.csv (beside NH98), figures (PNG and PDF) and report.md.")
@click.option("--muscle-criterion", default=None,
              help="Criterion of the muscle-level figures [default: J7 if present, else the last one].")
@click.option("--format", "formats", multiple=True, default=(), type=click.Choice([f.value for f in FigureFormat]),
              help="Figure format(s) [default: png and pdf].")
def command(result_dirs, targets, out, muscle_criterion, formats):
    """Table 2 and Figures 3-5 of Neptune & Hull (1998) from RESULT_DIR... (one per criterion)."""
    from cyclecli.stages.report import ReportConfig, run_report

    config = ReportConfig(targets=targets, muscle_criterion=muscle_criterion,
                          formats=tuple(FigureFormat(f) for f in formats))
    output = run_report(result_dirs, out_dir=out, config=config)
    show(output)


def show(output, /, *, rename=None) -> None:
    """Show the tables of :func:`cyclecli.stages.report.run_report` and the files it wrote (``rename`` maps a
    written path to its final name; ``cyclecli run`` uses it).
    """
    from rich.table import Table

    from cyclecli.report.tables import (
        FORM_TITLES,
        FORM_UNITS,
        NORMALISED_FORMS,
        PAPER_FORM,
        PHYSICAL_ROWS,
        PHYSICAL_SUBTOTALS,
        ROW_LABELS,
        ROW_UNITS,
        TABLE2_ROWS,
        paper_comparison_rows,
    )

    t = output.table

    def cell(v, fmt="{:.1f}"):
        return "n/a" if math.isnan(v) else fmt.format(v)

    rt = Table(title="Table 2: RMS errors, simulated vs subjects' mean, physical units (no total across units)")
    rt.add_column("Quantity")
    rt.add_column("Unit")
    for c in t.criteria:
        rt.add_column(c, justify="right")
    for row in PHYSICAL_ROWS:
        rt.add_row(ROW_LABELS[row], ROW_UNITS[row], *(cell(v) for v in t.values[row]),
                   style="italic" if row in PHYSICAL_SUBTOTALS else None)
    console.print(rt)
    for f in NORMALISED_FORMS:
        nt = Table(title=f"Table 2, {FORM_TITLES[f]}")
        nt.add_column("Quantity")
        nt.add_column("Unit")
        for c in t.criteria:
            nt.add_column(c, justify="right")
        for row in TABLE2_ROWS:
            nt.add_row(ROW_LABELS[row], FORM_UNITS[f], *(cell(v, "{:.2f}") for v in t.normalised[str(f)][row]),
                       style="bold" if row == "total" else None)
        console.print(nt)
    pt = Table(title=f"Table 2 beside Neptune & Hull (1998): paper (no units stated) vs ours as {PAPER_FORM} "
                     f"({FORM_TITLES[PAPER_FORM]}; docs/report.md says why)")
    pt.add_column("Quantity")
    for c in t.criteria:
        pt.add_column(f"{c} paper", justify="right")
        pt.add_column(f"{c} ours", justify="right")
    for row, cells in paper_comparison_rows(t, output.paper):
        pt.add_row(ROW_LABELS[row], *(x for _, p, o in cells for x in (cell(p), cell(o))),
                   style="bold" if row == "total" else None)
    console.print(pt)
    for crit, e in output.energetics.items():
        if e is None:
            console.print(f"{crit}: no energetics in result.json (older result)")
        elif not e.get("steady_state", True):
            console.print(f"[yellow]{crit}: 4th revolution NOT at steady state[/yellow]: delta KE "
                          f"{e['delta_kinetic_energy_J']:+.2f} J = {100 * e['delta_kinetic_energy_fraction']:+.1f} % "
                          f"of the work per revolution")
        else:
            console.print(f"{crit}: crank power {e['crank_power_W']:.1f} W, muscle power {e['muscle_power_W']:.1f} W, "
                          f"steady state (delta KE {100 * e['delta_kinetic_energy_fraction']:+.1f} % of the work)")
    say_wrote(*map(rename or (lambda p: p), output.paths))
