"""Drawing blocks of Figs. 5-8: the 3 x 3 grid of 8 x 8 force heatmaps, one zoomed cell, a key, a leg-pair matrix.

Grid layout as in the paper (III-A): columns of application points from left
(px = -0.1 m, above the rear legs) to right (px = +0.1 m, front); rows from
top (pz = +0.05 m) to bottom. Inside each cell fx runs left to right and fz
bottom to top with the origin at the cell's middle; the dashed line at
fx = 0 splits forward locomotion (left, fx < 0) from backward (right).

Three kinds of pixel are kept apart: a value (the colour map), a cell the
design was never evaluated in (grey, hatched: `style.NOT_EVALUATED`) and a
cell evaluated without a value (white: no trial's COT was counted).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.patches import Patch, Rectangle

from legrepurpose.analysis.maps import F_CENTRES_N, F_LIMIT_N, F_STEP_N, PX_CENTRES_M, PZ_CENTRES_M, PerformanceMap
from legrepurpose.figures import style
from legrepurpose.figures.style import cmap
from legrepurpose.robot.design import design_label

N_F = 8
"""Pixels per force axis in one cell."""


def not_evaluated_handle(label: str = "not evaluated") -> Patch:
    """Legend entry of the cells (or leg pairs) a design was never evaluated in."""
    return Patch(**style.NOT_EVALUATED, label=label)


def no_value_handle(label: str = "evaluated, no COT counted") -> Patch:
    """Legend entry of the cells evaluated without a value (white)."""
    return Patch(facecolor=style.NO_VALUE_COLOUR, edgecolor="0.5", lw=0.5, label=label)


def backdrop(ax: Axes, x0: float, y0: float, width: float, height: float) -> Rectangle:
    """Paint the 'not evaluated' fill under the heatmaps of `ax` over the given data rectangle."""
    return ax.add_patch(Rectangle((x0, y0), width, height, lw=0, zorder=-1, **style.NOT_EVALUATED))


def _no_value_layer(values: np.ndarray, evaluated: np.ndarray) -> np.ndarray:
    """1 where a cell was evaluated but has no value, NaN (transparent) elsewhere."""
    return np.where(evaluated & ~np.isfinite(values), 1.0, np.nan)


_NO_VALUE_CMAP = ListedColormap([style.NO_VALUE_COLOUR]).with_extremes(bad=(0, 0, 0, 0))


def grid_image(pmap: PerformanceMap, design: int, metric: str | np.ndarray) -> np.ndarray:
    """(24, 24) image of one design's metric: row 0 at the top (iz = 2, ifz = 7), column 0 left (ix = 0, ifx = 0)."""
    g = pmap.grid(design, metric)  # [ix, iz, ifx, ifz]
    img = np.transpose(g, (1, 3, 0, 2)).reshape(3 * N_F, 3 * N_F)  # rows (iz, ifz), columns (ix, ifx)
    return img[::-1]  # top row = highest iz, highest ifz


def evaluated_image(pmap: PerformanceMap, design: int) -> np.ndarray:
    """(24, 24) bool image, laid out as `grid_image`: True where the map has a row for the cell."""
    return np.isfinite(grid_image(pmap, design, np.ones(len(pmap))))


def draw_grid(ax: Axes, pmap: PerformanceMap, design: int, metric: str, norm: Normalize, cmap_name: str,
              axis_labels: bool = False, xticks: bool | None = None, yticks: bool | None = None):
    """Draw the 3 x 3 grid of one design into `ax`; returns the image (for a colour bar).

    `xticks` / `yticks` (default `axis_labels`) label the application points:
    p_x under the columns, p_z beside the rows.
    """
    xticks = axis_labels if xticks is None else xticks
    yticks = axis_labels if yticks is None else yticks
    n = 3 * N_F
    values = grid_image(pmap, design, metric)
    backdrop(ax, -0.5, -0.5, n, n)
    ax.imshow(_no_value_layer(values, evaluated_image(pmap, design)), cmap=_NO_VALUE_CMAP, vmin=0, vmax=1,
              interpolation="nearest")
    im = ax.imshow(values, cmap=cmap(cmap_name), norm=norm, interpolation="nearest")
    for k in range(3):
        ax.axvline(k * N_F + N_F / 2 - 0.5, color="k", ls="--", lw=0.4)  # fx = 0 of column k
    for k in range(1, 3):
        ax.axvline(k * N_F - 0.5, color="k", lw=0.6)
        ax.axhline(k * N_F - 0.5, color="k", lw=0.6)
    centres = np.arange(3) * N_F + N_F / 2 - 0.5
    cx, cy = np.meshgrid(centres, centres)
    ax.scatter(cx.ravel(), cy.ravel(), s=1, color="k")  # each cell's force origin f = 0
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_xticks(centres, [f"{p:g}" for p in PX_CENTRES_M] if xticks else [])
    ax.set_yticks(centres, [f"{p:g}" for p in PZ_CENTRES_M[::-1]] if yticks else [])
    ax.tick_params(axis="x", length=2 if xticks else 0, pad=1)
    ax.tick_params(axis="y", length=2 if yticks else 0, pad=1)
    if xticks:
        ax.set_xlabel("$p_x$ (m)  rear → front")
    if yticks:
        ax.set_ylabel("$p_z$ (m)")
    return im


def draw_cell(ax: Axes, pmap: PerformanceMap, design: int, ix: int, iz: int, metric: str, norm: Normalize,
              cmap_name: str):
    """One cell's 8 x 8 heatmap in force units (N), fx horizontal, fz vertical; returns the image."""
    g = pmap.grid(design, metric)[ix, iz]  # [ifx, ifz]
    evaluated = np.isfinite(pmap.grid(design, np.ones(len(pmap)))[ix, iz])
    extent = (-F_LIMIT_N, F_LIMIT_N, -F_LIMIT_N, F_LIMIT_N)
    backdrop(ax, -F_LIMIT_N, -F_LIMIT_N, 2 * F_LIMIT_N, 2 * F_LIMIT_N)
    ax.imshow(_no_value_layer(g, evaluated).T, origin="lower", extent=extent, cmap=_NO_VALUE_CMAP, vmin=0, vmax=1,
              interpolation="nearest")
    im = ax.imshow(g.T, origin="lower", extent=extent, cmap=cmap(cmap_name), norm=norm, interpolation="nearest")
    ax.axvline(0, color="k", ls="--", lw=0.6)
    _force_axes(ax)
    return im


def _force_axes(ax: Axes) -> None:
    ticks = np.arange(-F_LIMIT_N, F_LIMIT_N + 1, 2)
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_xlim(-F_LIMIT_N, F_LIMIT_N)
    ax.set_ylim(-F_LIMIT_N, F_LIMIT_N)
    ax.set_xlabel("$f_x$ (N)")
    ax.set_ylabel("$f_z$ (N)")


def draw_key(ax: Axes) -> None:
    """The key of a grid: one application point's cell, its 8 x 8 force squares with f_x and f_z in N."""
    for e in F_CENTRES_N[1:] - F_STEP_N / 2:
        ax.axvline(e, color="0.85", lw=0.4)
        ax.axhline(e, color="0.85", lw=0.4)
    ax.axvline(0, color="k", ls="--", lw=0.6)
    ax.plot([0], [0], "o", color="k", ms=2)
    ax.text(-F_LIMIT_N + 0.2, F_LIMIT_N - 0.3, "forward", va="top", fontsize=6)
    ax.text(F_LIMIT_N - 0.2, F_LIMIT_N - 0.3, "backward", va="top", ha="right", fontsize=6)
    ax.text(0.2, -0.4, "f = 0", va="top", fontsize=6)
    _force_axes(ax)
    ax.set_aspect("equal")
    ax.set_title("key: one square of a grid\n(one application point p)", fontsize=7)


def draw_leg_pair_matrix(ax: Axes, matrix: np.ndarray, legs, cmap_name: str, fmt: str, title: str,
                         excluded: np.ndarray | None = None, evaluated: np.ndarray | None = None):
    """A 6 x 6 leg-pair matrix with its value in each square; returns the image.

    `excluded` pairs (no design uses them; default: every NaN) get an X as in
    the paper; a pair whose design was not `evaluated` (default: every
    non-excluded NaN) gets the hatched 'not evaluated' fill; an evaluated pair
    without a value says 'no value'.
    """
    excluded = ~np.isfinite(matrix) if excluded is None else excluded
    evaluated = np.isfinite(matrix) if evaluated is None else evaluated
    finite = matrix[np.isfinite(matrix)]
    norm = Normalize(*(finite.min(), finite.max()) if len(finite) else (0, 1))
    im = ax.imshow(matrix, cmap=cmap(cmap_name), norm=norm)
    c = cmap(cmap_name)
    for (r, k), v in np.ndenumerate(matrix):
        if np.isfinite(v):
            lum = np.dot(c(norm(v))[:3], (0.299, 0.587, 0.114))
            ax.text(k, r, format(v, fmt), ha="center", va="center", fontsize=6.5,
                    color="k" if lum > 0.5 else "w")
        elif excluded[r, k]:
            ax.plot([k - 0.4, k + 0.4], [r - 0.4, r + 0.4], "k", lw=0.8)
            ax.plot([k - 0.4, k + 0.4], [r + 0.4, r - 0.4], "k", lw=0.8)
        elif evaluated[r, k]:
            ax.text(k, r, "no value", ha="center", va="center", fontsize=5.5, color="0.4")
        else:
            backdrop(ax, k - 0.5, r - 0.5, 1, 1)
            ax.text(k, r, "not\nevaluated", ha="center", va="center", fontsize=5.5, color="0.2")
    ticks = [name.replace("d_", "$d_{") + "}$" for name in legs]
    ax.set_xticks(range(6), ticks)
    ax.set_yticks(range(6), ticks)
    ax.set_xlabel("leading leg (front when moving forward)")
    ax.set_ylabel("trailing leg (rear when moving forward)")
    ax.set_title(title)
    return im


def all_designs_figure(pmap: PerformanceMap, metric: str, source: str):
    """Figs. 6 and 7: each design's 3 x 3 grid of `metric` ('velocity_reward' or 'cot'), 3 x 5 panels and a key.

    Panels are titled with `design.design_label` (front and rear leg); the
    outer panels carry p_x and p_z, the key panel f_x and f_z in N.
    """
    if metric == "velocity_reward":
        norm, cmap_name, label = Normalize(*style.velocity_limits(pmap)), style.VELOCITY_CMAP, "velocity reward"
        note, title = "lighter colour = better", "Velocity reward of all designs"
    else:
        norm, cmap_name, label = Normalize(*style.cot_limits(pmap)), style.COT_CMAP, "COT"
        note, title = "darker colour = better", "COT of all designs"
    fig = plt.figure(figsize=(9.6, 6.3), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=[5, 1.15], wspace=0.01)
    axes = left.subplots(3, 5)
    im = None
    for i, ax in enumerate(axes.flat):
        row, col = divmod(i, 5)
        im = draw_grid(ax, pmap, i, metric, norm, cmap_name, xticks=row == 2, yticks=col == 0)
        ax.set_title(design_label(i), fontsize=6.5, pad=2)
        if not (pmap.design == i).any():
            ax.text(3 * N_F / 2 - 0.5, 3 * N_F / 2 - 0.5, "design not\nevaluated", ha="center", va="center",
                    fontsize=7, bbox={"facecolor": "white", "edgecolor": "0.5", "lw": 0.5})
    left.colorbar(im, ax=axes, location="top", shrink=0.5, aspect=40, label=f"{label} ({note})")
    key_ax, legend_ax = right.subplots(2, 1, height_ratios=[1, 1.1])
    draw_key(key_ax)
    legend_ax.axis("off")
    handles = [not_evaluated_handle("not evaluated")]
    if metric == "cot":
        handles.append(no_value_handle("evaluated, no COT\ncounted"))
    legend_ax.legend(handles=handles, loc="upper center", fontsize=6.5, frameon=False)
    legend_ax.text(0.5, 0.7, "Each panel: one design\n(front and rear leg);\ncolumns: $p_x$ = -0.1, 0, 0.1 m"
                   "\n(rear → front),\nrows: $p_z$ = 0.05, 0, -0.05 m;\ninside a square: $f_x$, $f_z$\nas in the key.",
                   ha="center", va="top", fontsize=6.5, transform=legend_ax.transAxes)
    fig.suptitle(style.titled(title, source))
    return fig
