"""Figures 3-5 of Neptune & Hull (1998) and muscle-level figures, from result files only.

Every function draws one figure with the shared style (:mod:`cyclecli.report.style`), writes it as PNG and PDF
(atomically) and returns ``(paths, caption)``. No physics is recomputed: curves, intervals and magnitudes are
read from the targets folder and the optimisation result folders; the only arithmetic is the integration of
each muscle's fibre power over the revolution for its work, by the package's one rule
(:func:`cyclecli.model.work.muscle_work_J`, see :func:`negative_work_J`).
"""

from __future__ import annotations

import logging
import math
import textwrap

import numpy as np

from cyclecli.conventions import EMG_GROUP_OF, EXCITATION_GROUPS, QUANTITY_UNITS
from cyclecli.report import style

logger = logging.getLogger(__name__)

FIGURE3_ORDER = ("pedal_force_x", "pedal_force_y", "pedal_angle", "crank_torque", "ankle_moment", "knee_moment",
                 "hip_moment")
"""Panels of Figure 3, in the paper's order."""

QUANTITY_LABELS = {
    "pedal_force_x": "Pedal force Fx",
    "pedal_force_y": "Pedal force Fy",
    "pedal_angle": "Pedal angle",
    "crank_torque": "Crank torque",
    "ankle_moment": "Ankle moment",
    "knee_moment": "Knee moment",
    "hip_moment": "Hip moment",
}

SIGN_CONVENTIONS = (
    "Crank angle 0 deg = top dead centre, positive in the pedaling direction. Pedal force = force of the foot on "
    "the pedal: Fx positive forward, Fy positive up (pushing down is negative). Pedal angle: platform relative to "
    "horizontal, positive toe-up. Crank torque positive in the pedaling direction. Joint moments positive in "
    "extension (hip extension, knee extension, ankle plantarflexion). Right leg."
)

PEAK_EMG_COLUMN = "peak_emg_norm"
"""Optional column of ``emg_targets.parquet``: the subjects' peak EMG normalised to [0, 1] (``_sd`` suffix: SD)."""

MAGNITUDE_OFF = 1e-3
"""Excitation magnitude at or below which Figure 4 draws a group's block hollow (the group is off)."""

FIGURE_HEIGHT_CAPTION_IN = 0.65
"""Height of the caption strip under every figure (inches): room for five lines at 6.3 pt."""


def _unit_label(q: str) -> str:
    return f"{QUANTITY_LABELS[q]} ({QUANTITY_UNITS[q]})"


def _periodic(angle_deg, values):
    """Close a curve sampled on [0, 360) at 360 deg with its first value."""
    a = np.asarray(angle_deg, dtype=float)
    v = np.asarray(values, dtype=float)
    if a.size and a[0] == 0.0 and a[-1] < 360.0:
        return np.append(a, 360.0), np.append(v, v[0])
    return a, v


def _caption_panel(fig, caption: str, width_in: float):
    """Split ``fig`` into a plotting subfigure and a caption strip below it; returns the plotting subfigure."""
    top, bottom = fig.subfigures(2, 1, height_ratios=[fig.get_figheight() - FIGURE_HEIGHT_CAPTION_IN,
                                                      FIGURE_HEIGHT_CAPTION_IN])
    wrapped = textwrap.fill(caption, width=int(width_in * 19))
    bottom.text(0.01, 0.95, wrapped, ha="left", va="top", fontsize=6.3, color="#333333")
    return top


def figure3_tracking(targets, results, stem, /, *, formats=("png", "pdf")):
    """Figure 3: subjects' mean ± 1 SD and each criterion's simulated curve, seven panels vs crank angle.

    Parameters
    ----------
    targets : cyclecli.report.results.Targets
    results : sequence of CriterionResult
    stem : path-like
        Output path without extension.
    formats : tuple of str
        File formats.

    Returns
    -------
    paths : list of Path
    caption : str
    """
    names = ", ".join(r.criterion for r in results)
    n_subj = f", n = {targets.n_subjects}" if targets.n_subjects else ""
    caption = (f"Figure 3. Experimental (grey: subjects' mean ± 1 SD{n_subj}) and simulated quantities for "
               f"criteria {names} over one crank cycle. " + SIGN_CONVENTIONS)
    width, height = style.DOUBLE_COLUMN_IN, 8.2
    with style.new_figure(width, height) as fig:
        sub = _caption_panel(fig, caption, width)
        axes = sub.subplots(4, 2)
        flat = axes.ravel()
        handles = []
        for k, q in enumerate(FIGURE3_ORDER):
            ax = flat[k]
            t = targets.curves[q]
            a, m = _periodic(t["crank_angle_deg"], t["mean"])
            _, s = _periodic(t["crank_angle_deg"], t["sd"])
            band = ax.fill_between(a, m - s, m + s, color=style.TARGET_COLOUR, alpha=style.TARGET_BAND_ALPHA,
                                   linewidth=0, label="subjects ± 1 SD")
            (mean_line,) = ax.plot(a, m, color=style.TARGET_COLOUR, linewidth=1.0, label="subjects' mean")
            lines = []
            for i, r in enumerate(results):
                d = r.tracking[q]
                ra, rv = _periodic(d["crank_angle_deg"], d["simulated"])
                (line,) = ax.plot(ra, rv, color=style.criterion_colour(r.criterion, i),
                                  linestyle=style.criterion_linestyle(i), label=r.criterion)
                lines.append(line)
            if k == 0:
                handles = [mean_line, band, *lines]
            if q not in ("pedal_angle",):
                ax.axhline(0.0, color="black", linewidth=0.5, alpha=0.5)
            ax.set_ylabel(_unit_label(q))
            style.style_crank_axis(ax, label=k >= 5)
        legend_ax = flat[-1]
        legend_ax.axis("off")
        legend_ax.legend(handles=handles, loc="center", frameon=False, ncol=1, title="Neptune & Hull (1998) Fig. 3")
        paths = style.save(fig, stem, formats=formats)
    return paths, caption


def circular_arcs(onset_deg: float, offset_deg: float):
    """Pieces of the circular interval from onset to offset (pedaling direction) as (start, width) in [0, 360].

    As in :class:`cyclecli.model.excitation.GroupExcitation`: equal onset and offset mean an empty block, unless
    they differ by whole revolutions (e.g. 0 and 360 deg), which is the whole cycle.
    """
    on = float(onset_deg) % 360.0
    off = float(offset_deg) % 360.0
    if off == on:
        return [(0.0, 360.0)] if float(offset_deg) != float(onset_deg) else [(on, 0.0)]
    if off > on:
        return [(on, off - on)]
    return [(on, 360.0 - on), (0.0, off)]


def _circular_errorbar(ax, x_deg, y, sd_deg, colour):
    """Horizontal +- SD error bar at a crank angle, drawn again one revolution away when it crosses 0/360."""
    if sd_deg is None or not math.isfinite(sd_deg) or sd_deg <= 0:
        return
    x = float(x_deg) % 360.0
    for shift in (-360.0, 0.0, 360.0):
        lo, hi = x + shift - sd_deg, x + shift + sd_deg
        if hi < 0.0 or lo > 360.0:
            continue
        ax.errorbar([x + shift], [y], xerr=[[sd_deg], [sd_deg]], fmt="none", ecolor=colour, elinewidth=0.9,
                    capsize=2.0, capthick=0.9)


def figure4_emg_timing(targets, results, stem, /, *, formats=("png", "pdf")):
    """Figure 4: subjects' EMG onset-offset intervals (± 1 SD) next to each criterion's excitation interval.

    Intervals are circular: one that wraps through 0/360 deg (onset later than offset) is drawn as two pieces,
    and an SD error bar crossing 0/360 deg is drawn on both sides.

    Parameters
    ----------
    targets : Targets
        ``targets.emg`` may be None (no EMG bars).
    results : sequence of CriterionResult
    stem : path-like
    formats : tuple of str

    Returns
    -------
    paths : list of Path
    caption : str
    """
    emg = targets.emg
    estimates = []
    if emg is not None and "status" in emg.columns:
        estimates = [g for g in emg.index if str(emg.loc[g, "status"]).upper() != "QUOTED"]
    caption = ("Figure 4. Muscle excitation timing: subjects' EMG onset-offset intervals (grey, ± 1 SD error "
               "bars at onset and offset where known) and the simulated excitation interval of each criterion, "
               "over the crank cycle (0 deg = top dead centre, pedaling direction). Intervals wrapping through "
               "0/360 deg are drawn in two pieces; a hollow bar is a block of zero magnitude (group off). "
               "The HAMS EMG timing is used for both BFsh and HAMS; PSOAS has no EMG.")
    if estimates:
        caption += (" EMG timing marked * is an ESTIMATE, not a measured value (see the 'source' column of "
                    "emg_targets.parquet): " + ", ".join(estimates) + ".")
    if emg is None:
        caption += " No EMG table was found in the targets folder."
    n_rows_per_group = 1 + len(results)
    n_groups = len(EXCITATION_GROUPS)
    width = style.DOUBLE_COLUMN_IN
    height = 1.2 + 0.22 * n_groups * n_rows_per_group * 0.75 + FIGURE_HEIGHT_CAPTION_IN
    bar_h = 0.8
    with style.new_figure(width, height) as fig:
        sub = _caption_panel(fig, caption, width)
        ax = sub.subplots()
        yticks, ylabels = [], []
        y = 0.0
        legend_done = set()
        for g in EXCITATION_GROUPS:
            emg_group = EMG_GROUP_OF.get(g)
            rows_y = []
            # EMG bar
            if emg is not None and emg_group is not None and emg_group in emg.index:
                row = emg.loc[emg_group]
                on, off = float(row["onset_deg"]), float(row["offset_deg"])
                est = emg_group in estimates
                ax.broken_barh(circular_arcs(on, off), (y - bar_h / 2, bar_h), facecolors=style.TARGET_COLOUR,
                               alpha=0.45 if est else 0.75, hatch="////" if est else None, edgecolor="white",
                               linewidth=0.0, label=None if "emg" in legend_done else "subjects' EMG")
                legend_done.add("emg")
                _circular_errorbar(ax, on, y, float(row["onset_sd_deg"]), "black")
                _circular_errorbar(ax, off, y, float(row["offset_sd_deg"]), "black")
                label = f"{g} EMG" + (f" ({emg_group})" if emg_group != g else "") + ("*" if est else "")
            else:
                label = f"{g} EMG: none"
            rows_y.append(y)
            yticks.append(y)
            ylabels.append(label)
            y += 1.0
            for i, r in enumerate(results):
                ex = r.excitations[g]
                colour = style.criterion_colour(r.criterion, i)
                off_group = ex["magnitude"] <= MAGNITUDE_OFF
                ax.broken_barh(circular_arcs(ex["onset_deg"], ex["offset_deg"]), (y - bar_h / 2, bar_h * 0.8),
                               facecolors="none" if off_group else colour, edgecolors=colour,
                               linewidth=0.8 if off_group else 0.0,
                               label=None if r.criterion in legend_done else r.criterion)
                legend_done.add(r.criterion)
                yticks.append(y)
                ylabels.append(f"{g} {r.criterion}")
                y += 1.0
            ax.axhline(y - 0.5, color="black", linewidth=0.4, alpha=0.4)
            y += 0.4
        ax.set_yticks(yticks)
        ax.set_yticklabels(ylabels)
        ax.invert_yaxis()
        ax.grid(axis="y", visible=False)
        style.style_crank_axis(ax)
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=1 + len(results), frameon=False,
                  fontsize=6.5)
        ax.set_ylim(y - 0.4, -0.8)
        paths = style.save(fig, stem, formats=formats)
    return paths, caption


def figure5_magnitudes(targets, results, stem, /, *, formats=("png", "pdf")):
    """Figure 5: excitation magnitude of each group for each criterion, next to the subjects' normalised peak EMG
    when the EMG table has a :data:`PEAK_EMG_COLUMN` column.

    Parameters
    ----------
    targets : Targets
    results : sequence of CriterionResult
    stem : path-like
    formats : tuple of str

    Returns
    -------
    paths : list of Path
    caption : str
    """
    emg = targets.emg
    has_peak = emg is not None and PEAK_EMG_COLUMN in emg.columns
    caption = "Figure 5. Excitation magnitude (0-1) of each muscle group for each criterion."
    if has_peak:
        caption += " Grey: subjects' normalised peak EMG (± 1 SD where given); HAMS EMG shown for BFsh and HAMS."
    else:
        caption += (" The EMG table of the targets has no normalised peak EMG (column "
                    f"'{PEAK_EMG_COLUMN}'), so only the simulated magnitudes are shown.")
    n_bars = len(results) + (1 if has_peak else 0)
    width = style.DOUBLE_COLUMN_IN
    height = 3.0 + FIGURE_HEIGHT_CAPTION_IN
    with style.new_figure(width, height) as fig:
        sub = _caption_panel(fig, caption, width)
        ax = sub.subplots()
        x = np.arange(len(EXCITATION_GROUPS), dtype=float)
        w = 0.8 / max(n_bars, 1)
        k = 0
        if has_peak:
            vals, errs = [], []
            for g in EXCITATION_GROUPS:
                eg = EMG_GROUP_OF.get(g)
                if eg is not None and eg in emg.index:
                    vals.append(float(emg.loc[eg, PEAK_EMG_COLUMN]))
                    sd_col = PEAK_EMG_COLUMN + "_sd"
                    errs.append(float(emg.loc[eg, sd_col]) if sd_col in emg.columns else 0.0)
                else:
                    vals.append(np.nan)
                    errs.append(0.0)
            ax.bar(x - 0.4 + w * (k + 0.5), vals, w, yerr=errs, color=style.TARGET_COLOUR, alpha=0.7,
                   label="subjects' peak EMG", capsize=1.5, error_kw={"elinewidth": 0.7})
            k += 1
        for i, r in enumerate(results):
            mags = [r.excitations[g]["magnitude"] for g in EXCITATION_GROUPS]
            ax.bar(x - 0.4 + w * (k + 0.5), mags, w, color=style.criterion_colour(r.criterion, i),
                   label=r.criterion)
            k += 1
        ax.set_xticks(x)
        ax.set_xticklabels(EXCITATION_GROUPS)
        ax.set_ylim(0.0, 1.05)
        ax.set_ylabel("Excitation magnitude (-)")
        ax.set_xlabel("Muscle group")
        ax.grid(axis="x", visible=False)
        ax.legend(ncol=n_bars, frameon=False, loc="upper right")
        paths = style.save(fig, stem, formats=formats)
    return paths, caption


def negative_work_J(time_s, power_W, /):
    """Negative work of a muscle over one revolution (J, <= 0): :func:`cyclecli.model.work.muscle_work_J`.

    Parameters
    ----------
    time_s : array_like, shape (n,)
        Times of the crank-angle samples of the revolution (0 .. 360 - 360/n deg), increasing (any origin).
    power_W : array_like, shape (n,)
        Fibre power at those samples (positive when the fibre generates).

    Returns
    -------
    float
        ``W_neg = integral over the revolution of min(P, 0) dt`` of the periodic piecewise-linear interpolant of
        P; the revolution lasts :func:`cyclecli.model.work.revolution_period_s` (the package's one rule).
    """
    return _periodic_signed_work(time_s, power_W)[1]


def positive_work_J(time_s, power_W, /):
    """Positive work over one revolution (J, >= 0): the positive part, as :func:`negative_work_J`."""
    return _periodic_signed_work(time_s, power_W)[0]


def _periodic_signed_work(time_s, power_W):
    from cyclecli.model.work import muscle_work_J, revolution_period_s

    t = np.asarray(time_s, dtype=float)
    if t.size < 2:
        return 0.0, 0.0
    pos, neg = muscle_work_J(power_W, t, period_s=revolution_period_s(t))
    return float(pos), float(neg)


def muscle_curves(sim):
    """Muscle -> (group, crank angle, time, force, fibre power), muscles in file order.

    The power is the fibre power ``fiber_power_W`` (cyclecli.model.work); results written before that column
    existed only have the musculotendon power ``power_W``, which is used instead (logged).
    """
    col = "fiber_power_W"
    if col not in sim.columns:
        logger.warning("simulation.parquet has no fiber_power_W column (an older result): muscle work from the "
                       "musculotendon power power_W instead; re-run the optimisation for fibre work")
        col = "power_W"
    out = {}
    for m in dict.fromkeys(sim["muscle"]):
        d = sim[sim["muscle"] == m].sort_values("crank_angle_deg")
        out[m] = (str(d["group"].iloc[0]), d["crank_angle_deg"].to_numpy(float), d["time_s"].to_numpy(float),
                  d["force_N"].to_numpy(float), d[col].to_numpy(float))
    return out


def _grid(n: int):
    ncols = min(5, max(n, 1))
    nrows = math.ceil(n / ncols)
    return nrows, ncols


def muscle_figures(result, sim, stem_prefix, /, *, formats=("png", "pdf")):
    """Muscle-level figures for one criterion: force and power of each muscle over the crank cycle, and each
    muscle's positive and negative work per revolution.

    Parameters
    ----------
    result : CriterionResult
    sim : pandas.DataFrame
        Muscle rows of ``simulation.parquet`` (:func:`cyclecli.report.results.muscle_table`).
    stem_prefix : path-like
        Output paths are ``<prefix>_forces``, ``<prefix>_powers`` and ``<prefix>_work`` plus extension.
    formats : tuple of str

    Returns
    -------
    paths : list of Path
    captions : dict
        Figure stem -> caption.
    work : dict
        Muscle -> (positive work J, negative work J).
    """
    curves = muscle_curves(sim)
    names = list(curves)
    nrows, ncols = _grid(len(names))
    crit = result.criterion
    colour = style.criterion_colour(crit, 0)
    width = style.DOUBLE_COLUMN_IN
    height = 1.25 * nrows + 0.6 + FIGURE_HEIGHT_CAPTION_IN
    paths, captions = [], {}
    work = {m: _periodic_signed_work(c[2], c[4]) for m, c in curves.items()}  # (positive, negative): one pass

    cap_f = (f"Muscle forces, criterion {crit}: musculotendon force (N, tension positive) of each right-leg "
             "muscle over the crank cycle (0 deg = top dead centre, pedaling direction); group in brackets.")
    cap_p = (f"Muscle powers, criterion {crit}: fibre power -F_M v_M (W; positive = the fibre delivers energy, "
             "shortening under tension; shaded = negative power, energy absorbed) over the crank cycle; the "
             "negative work per revolution is given in each panel.")
    cap_w = (f"Muscle work per revolution, criterion {crit}: positive and negative work (J) of each right-leg "
             "muscle, integrals of the positive and negative parts of its fibre power over the last simulated "
             "revolution.")
    for kind, cap in (("forces", cap_f), ("powers", cap_p)):
        with style.new_figure(width, height, layout=None) as fig:
            sub = _caption_panel(fig, cap, width)
            # explicit spacing: the constrained-layout solver is slow on 15 panels
            axes = sub.subplots(nrows, ncols, squeeze=False, gridspec_kw={
                "left": 0.085, "right": 0.975, "bottom": 0.55 / (height - FIGURE_HEIGHT_CAPTION_IN),
                "top": 1.0 - 0.25 / (height - FIGURE_HEIGHT_CAPTION_IN), "wspace": 0.45, "hspace": 0.55}).ravel()
            for k, m in enumerate(names):
                group, ang, _t, force, power = curves[m]
                ax = axes[k]
                a, v = _periodic(ang, force if kind == "forces" else power)
                ax.plot(a, v, color=colour)
                if kind == "powers":
                    ax.fill_between(a, np.minimum(v, 0.0), 0.0, color=colour, alpha=0.3, linewidth=0)
                    ax.axhline(0.0, color="black", linewidth=0.5, alpha=0.5)
                    ax.text(0.97, 0.05, f"W- = {work[m][1]:.1f} J", transform=ax.transAxes, ha="right",
                            va="bottom", fontsize=6, bbox={"facecolor": "white", "alpha": 0.7, "linewidth": 0,
                                                           "pad": 1.0})
                ax.set_title(f"{m.replace('_', ' ')} ({group})", fontsize=7)
                style.style_crank_axis(ax, label=k >= len(names) - ncols)
                if k % ncols == 0:
                    ax.set_ylabel("Force (N)" if kind == "forces" else "Power (W)")
            for ax in axes[len(names):]:
                ax.axis("off")
            stem = f"{stem_prefix}_{kind}"
            paths += style.save(fig, stem, formats=formats)
            captions[stem] = cap
    with style.new_figure(width, 3.0 + FIGURE_HEIGHT_CAPTION_IN) as fig:
        sub = _caption_panel(fig, cap_w, width)
        ax = sub.subplots()
        x = np.arange(len(names), dtype=float)
        ax.bar(x, [work[m][0] for m in names], 0.7, color=colour, label="positive work")
        ax.bar(x, [work[m][1] for m in names], 0.7, color=colour, alpha=0.4, hatch="////", edgecolor="white",
               label="negative work")
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.set_xticks(x)
        ax.set_xticklabels([m.replace("_", " ") for m in names], rotation=45, ha="right")
        ax.set_ylabel("Work per revolution (J)")
        ax.grid(axis="x", visible=False)
        ax.legend(frameon=False)
        stem = f"{stem_prefix}_work"
        paths += style.save(fig, stem, formats=formats)
        captions[stem] = cap_w
    return paths, captions, work
