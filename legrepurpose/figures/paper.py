"""The paper's figures, one function each: `fig5` ... `fig10` (Table II: `figures.table2.table2`, the training
curve: `figures.training.training_curve`).

Map figures (Figs. 5-8) take `(results_dir, out_path, source)`: source 'ours'
reads results_dir/maps.csv or trials.csv (required), 'paper' the study's
published maps (package data; results_dir unused), and every title says
which. Figs. 9 and 10 read every trials.csv under results_dir (written by
`legrepurpose experiment`). Each returns the path of the PNG it wrote.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import Normalize

from legrepurpose.analysis.map_analysis import leg_pair_matrices
from legrepurpose.figures import style
from legrepurpose.figures.conditions import condition_figure, load_rows
from legrepurpose.figures.panels import (
    all_designs_figure,
    draw_cell,
    draw_grid,
    draw_leg_pair_matrix,
    not_evaluated_handle,
)
from legrepurpose.robot.design import DESIGNS, SIX_LEGS, design_label

FIG5_DESIGN = 0
FIG5_ZOOM_CELL = (0, 2)
"""(ix, iz) of Fig. 5 (b): p = [-0.1, 0.05] m, above the rear legs."""


def fig5(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Fig. 5: velocity reward of design 0, (a) the 3 x 3 grid of application points, (b) the top-left cell."""
    style.apply_style()
    pmap = style.load_source(source, results_dir)
    design = FIG5_DESIGN
    norm = Normalize(*style.velocity_limits(pmap))
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(7.0, 3.9), layout="constrained",
                                     gridspec_kw={"width_ratios": [1.15, 1]})
    im = draw_grid(ax_a, pmap, design, "velocity_reward", norm, style.VELOCITY_CMAP, axis_labels=True)
    ax_a.add_patch(plt.Rectangle((-0.5, -0.5), 8, 8, fill=False, ec="r", lw=1.2))
    ax_a.set_title("(a) all application points")
    draw_cell(ax_b, pmap, design, *FIG5_ZOOM_CELL, "velocity_reward", norm, style.VELOCITY_CMAP)
    ax_b.plot([-0.5], [-0.5], "o", color="k", ms=4)
    ax_b.annotate(r"$\hat f = [-0.5, -0.5]$", (-0.5, -0.5), (0.3, -1.6), fontsize=7,
                  arrowprops={"arrowstyle": "-", "lw": 0.5})
    ax_b.text(-3.9, 3.6, "forward", va="top", fontsize=7)
    ax_b.text(3.9, 3.6, "backward", va="top", ha="right", fontsize=7)
    ax_b.set_title(r"(b) top-left cell, $\hat p = [-0.1, 0.05]$ m")
    fig.colorbar(im, ax=[ax_a, ax_b], label="velocity reward (lighter = better)", shrink=0.8)
    fig.legend(handles=[not_evaluated_handle("not evaluated")], loc="outside lower center",
               fontsize=7, frameon=False)
    if (pmap.design == design).sum() == 0:
        fig.text(0.4, 0.5, f"no cells for design {design}", ha="center", color="r")
    fig.suptitle(style.titled(f"Velocity reward of design {design_label(design)}", source))
    return style.save(fig, out_path)


def fig6(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Fig. 6: velocity reward of all 15 designs (lighter = better)."""
    style.apply_style()
    return style.save(all_designs_figure(style.load_source(source, results_dir), "velocity_reward", source), out_path)


def fig7(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Fig. 7: cost of transport of all 15 designs (darker = better)."""
    style.apply_style()
    return style.save(all_designs_figure(style.load_source(source, results_dir), "cot", source), out_path)


def fig8(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Fig. 8: total velocity reward and average COT per leg pair, forward below the diagonal, backward above."""
    style.apply_style()
    pmap = style.load_source(source, results_dir)
    mats = leg_pair_matrices(pmap)
    idx = {leg.name: i for i, leg in enumerate(SIX_LEGS)}
    evaluated = np.zeros((6, 6), bool)
    for d in pmap.designs:
        r, f = idx[DESIGNS[d].rear.name], idx[DESIGNS[d].front.name]
        evaluated[r, f] = evaluated[f, r] = True
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 4.2))
    draw_leg_pair_matrix(axes[0], mats["total_velocity_reward"], mats["legs"], style.VELOCITY_CMAP, ".0f",
                         "Total velocity reward (lighter = better)", mats["excluded"], evaluated)
    draw_leg_pair_matrix(axes[1], mats["average_cot"], mats["legs"], style.COT_CMAP, ".2f",
                         "Average COT (darker = better)", mats["excluded"], evaluated)
    fig.suptitle(style.titled("Leg pairs: forward below the diagonal, backward above", source))
    fig.text(0.5, -0.06, "Diagonal: symmetric designs, mean of both headings. "
             "X: pair not among the 15 designs (excluded from training).", ha="center", fontsize=7)
    if not evaluated[~mats["excluded"]].all():
        fig.legend(handles=[not_evaluated_handle("design not evaluated")], loc="lower center",
                   bbox_to_anchor=(0.5, -0.13), fontsize=7, frameon=False)
    fig.tight_layout()
    return style.save(fig, out_path)


def fig9(results_dir: str | Path, out_path: str | Path) -> Path:
    """Fig. 9: average speed of the tested designs under each loading condition; shaded: the trials' range.

    One panel per walking direction; x: the box's drag |f_x|; one line per
    design and payload f_z through the mean of the trials, shaded between
    their min and max. A figure of virtual-robot trials says so in its title.
    """
    from legrepurpose.hardware.experiment import COMMAND_SPEED_M_PER_S

    rows = load_rows(style.require_results(results_dir))
    fig = condition_figure(rows, "speed_m_per_s", "average speed (m/s)",
                           "Average speed under loading conditions (line: mean of trials, band: their range)",
                           reference=COMMAND_SPEED_M_PER_S)
    return style.save(fig, out_path)


def fig10(results_dir: str | Path, out_path: str | Path) -> Path:
    """Fig. 10: cost of transport of the tested designs under each loading condition; shaded: the trials' range.

    COT = mean positive mechanical power / (m g speed) per trial; trials
    without a COT (no forward progress) are left out of the mean and band.
    """
    rows = load_rows(style.require_results(results_dir))
    fig = condition_figure(rows, "cot", "COT",
                           "Cost of transport under loading conditions (line: mean of trials, band: their range)")
    return style.save(fig, out_path)
