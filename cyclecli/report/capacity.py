"""The moment-capacity figure (``cyclecli capacity``): per joint, what the muscles can do against what is asked.

Draws only what :func:`cyclecli.stages.capacity.run_capacity` computed (arrays in, PNG and PDF out).
"""

from __future__ import annotations

import numpy as np

from cyclecli.report import style
from cyclecli.report.figures import _caption_panel

JOINT_LABELS = {"hip": "Hip moment", "knee": "Knee moment", "ankle": "Ankle moment"}
"""Panel titles, in the order of the panels."""


def _closed(a, v):
    a = np.asarray(a, dtype=float)
    v = np.asarray(v, dtype=float)
    return np.append(a, a[0] + 360.0), np.append(v, v[:1], axis=0)


def _target_band(ax, a0, mean, sd, /, *, mean_label):
    """The subjects' mean +- 1 SD over the closed crank cycle (``a0`` in deg), in the report's target style."""
    a, m = _closed(a0, mean)
    _, s = _closed(a0, sd)
    ax.fill_between(a, m - s, m + s, color=style.TARGET_COLOUR, alpha=style.TARGET_BAND_ALPHA, linewidth=0,
                    label="subjects ± 1 SD")
    ax.plot(a, m, color=style.TARGET_COLOUR, linewidth=1.0, label=mean_label)


def capacity_figure(crank_angle_deg, curves: dict, stem, /, *, pedal: dict, formats=("png", "pdf"), note: str = ""):
    """Capacity band, passive moment, targets and unweighting moment per joint vs crank angle.

    Parameters
    ----------
    crank_angle_deg : array_like, shape (n,)
    curves : dict
        Joint (``hip``, ``knee``, ``ankle``) -> dict of arrays (n,), N m, positive in extension:
        ``extensor_shortening``, ``flexor_shortening``, ``extensor_isometric``, ``flexor_isometric``,
        ``passive``, ``target_mean``, ``target_sd``, ``unweighting``, ``pedal_force`` (the model's moment for the
        targets' mean pedal force) and, optionally, ``shortfall`` (bool: the target lies beyond the band).
    stem : path-like
        Output path without extension.
    pedal : dict
        Arrays (n,), N: ``max_shortening``, ``max_isometric`` (largest upward pedal force Fy of any activation
        pattern), ``target_mean``, ``target_sd`` (subjects' Fy).
    formats : tuple of str
    note : str
        Appended to the caption (model, bike fit, cadence).

    Returns
    -------
    paths : list of Path
    caption : str
    """
    caption = ("Moment capacity of the model's right leg at the targets' mean kinematics. Blue band: flexor (lower "
               "edge) or extensor (upper edge) muscles of the joint at full activation, the others passive, fibres "
               "at the cycle's velocity; dashed: isometric. Green: all muscles passive. Grey: subjects' mean ± 1 SD. "
               "Orange: moment for zero pedal force (unweighting). Purple dotted: the model's moment for the "
               "subjects' mean pedal force. Red ticks: target beyond the band. Bottom: the largest upward pedal force "
               "of any activation pattern (all joints at once) against the subjects' Fy. Moments positive in extension "
               "(ankle: plantarflexion); crank angle 0 = TDC." + (" " + note if note else ""))
    width, height = style.DOUBLE_COLUMN_IN, 9.4
    a0 = np.asarray(crank_angle_deg, dtype=float)
    with style.new_figure(width, height) as fig:
        sub = _caption_panel(fig, caption, width)
        axes = sub.subplots(len(JOINT_LABELS) + 1, 1, sharex=True)
        for k, (joint, label) in enumerate(JOINT_LABELS.items()):
            ax = axes[k]
            c = curves[joint]
            a, lo = _closed(a0, c["flexor_shortening"])
            _, hi = _closed(a0, c["extensor_shortening"])
            ax.fill_between(a, lo, hi, color=style.OKABE_ITO[5], alpha=0.25, linewidth=0,
                            label="capacity (cycle's velocity)")
            for key in ("flexor_isometric", "extensor_isometric"):
                _, v = _closed(a0, c[key])
                ax.plot(a, v, color=style.OKABE_ITO[0], linestyle="--", linewidth=0.9,
                        label="capacity (isometric)" if key.startswith("flexor") else None)
            _target_band(ax, a0, c["target_mean"], c["target_sd"], mean_label="subjects' mean")
            _, p = _closed(a0, c["passive"])
            ax.plot(a, p, color=style.OKABE_ITO[2], linewidth=1.1, label="passive (all muscles off)")
            _, u = _closed(a0, c["unweighting"])
            ax.plot(a, u, color=style.OKABE_ITO[1], linewidth=1.3, label="unweighting (zero pedal force)")
            _, f = _closed(a0, c["pedal_force"])
            ax.plot(a, f, color=style.OKABE_ITO[3], linestyle=":", linewidth=1.2,
                    label="model moment for the mean pedal force")
            short = np.asarray(c.get("shortfall", np.zeros(a0.size, bool)), dtype=bool)
            if short.any():
                ax.plot(a0[short], np.asarray(c["target_mean"])[short], linestyle="none", marker="|",
                        color="#CC0000", markersize=6, label="target beyond capacity")
            ax.axhline(0.0, color="black", linewidth=0.5, alpha=0.5)
            ax.set_ylabel(f"{label} (N m)\n<- flexor | extensor ->" if joint != "ankle"
                          else f"{label} (N m)\n<- dorsi | plantar ->")
            style.style_crank_axis(ax, label=False)
            if k == 0:
                ax.legend(loc="upper right", ncol=3, frameon=False, fontsize=6.0)
        ax = axes[-1]
        _target_band(ax, a0, pedal["target_mean"], pedal["target_sd"], mean_label="subjects' mean Fy")
        _, v = _closed(a0, pedal["max_shortening"])
        ax.plot(a, v, color=style.OKABE_ITO[0], linewidth=1.3, label="largest Fy (cycle's velocity)")
        _, v = _closed(a0, pedal["max_isometric"])
        ax.plot(a, v, color=style.OKABE_ITO[0], linestyle="--", linewidth=0.9, label="largest Fy (isometric)")
        ax.axhline(0.0, color="black", linewidth=0.5, alpha=0.5)
        ax.set_ylabel("Pedal force Fy (N)\n<- down | up ->")
        ax.legend(loc="upper right", ncol=2, frameon=False, fontsize=6.0)
        style.style_crank_axis(ax, label=True)
        paths = style.save(fig, stem, formats=formats)
    return paths, caption
