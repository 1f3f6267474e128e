"""Drawing blocks of Figs. 5-8: the 3 x 3 grid of 8 x 8 force heatmaps, one zoomed cell, a leg-pair matrix.

Grid layout as in the paper (III-A): columns of application points from left
(px = -0.1 m, above the rear legs) to right (px = +0.1 m, front); rows from
top (pz = +0.05 m) to bottom. Inside each cell fx runs left to right and fz
bottom to top with the origin at the cell's middle; the dashed line at
fx = 0 splits forward locomotion (left, fx < 0) from backward (right).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import Normalize

from legrepurpose.design import DESIGNS
from legrepurpose.figures import style
from legrepurpose.figures.style import cmap
from legrepurpose.maps import PX_CENTRES_M, PZ_CENTRES_M, PerformanceMap

N_F = 8
"""Pixels per force axis in one cell."""


def grid_image(pmap: PerformanceMap, design: int, metric: str) -> np.ndarray:
    """(24, 24) image of one design's metric: row 0 at the top (iz = 2, ifz = 7), column 0 left (ix = 0, ifx = 0)."""
    g = pmap.grid(design, metric)  # [ix, iz, ifx, ifz]
    img = np.transpose(g, (1, 3, 0, 2)).reshape(3 * N_F, 3 * N_F)  # rows (iz, ifz), columns (ix, ifx)
    return img[::-1]  # top row = highest iz, highest ifz


def draw_grid(ax: Axes, pmap: PerformanceMap, design: int, metric: str, norm: Normalize, cmap_name: str,
              axis_labels: bool = False):
    """Draw the 3 x 3 grid of one design into `ax`; returns the image (for a colour bar)."""
    im = ax.imshow(grid_image(pmap, design, metric), cmap=cmap(cmap_name), norm=norm, interpolation="nearest")
    n = 3 * N_F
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
    if axis_labels:
        ax.set_xticks(centres, [f"{p:g}" for p in PX_CENTRES_M])
        ax.set_yticks(centres, [f"{p:g}" for p in PZ_CENTRES_M[::-1]])
        ax.set_xlabel("$p_x$ (m)  rear  →  front")
        ax.set_ylabel("$p_z$ (m)")
    else:
        ax.set_xticks([])
        ax.set_yticks([])
    return im


def draw_cell(ax: Axes, pmap: PerformanceMap, design: int, ix: int, iz: int, metric: str, norm: Normalize,
              cmap_name: str):
    """One cell's 8 x 8 heatmap in force units (N), fx horizontal, fz vertical; returns the image."""
    g = pmap.grid(design, metric)[ix, iz]  # [ifx, ifz]
    im = ax.imshow(g.T, origin="lower", extent=(-4, 4, -4, 4), cmap=cmap(cmap_name), norm=norm,
                   interpolation="nearest")
    ax.axvline(0, color="k", ls="--", lw=0.6)
    ax.set_xticks(np.arange(-4, 5, 2))
    ax.set_yticks(np.arange(-4, 5, 2))
    ax.set_xlabel("$f_x$ (N)")
    ax.set_ylabel("$f_z$ (N)")
    return im


def draw_leg_pair_matrix(ax: Axes, matrix: np.ndarray, legs, cmap_name: str, fmt: str, title: str,
                         excluded: np.ndarray | None = None):
    """A 6 x 6 leg-pair matrix with its value in each square, an X on `excluded` pairs (default: every NaN) and
    'no data' on other NaN squares; returns the image."""
    excluded = ~np.isfinite(matrix) if excluded is None else excluded
    finite = matrix[np.isfinite(matrix)]
    norm = Normalize(*(finite.min(), finite.max()) if len(finite) else (0, 1))
    im = ax.imshow(matrix, cmap=cmap(cmap_name), norm=norm)
    c = cmap(cmap_name)
    for (r, k), v in np.ndenumerate(matrix):
        if np.isfinite(v):
            lum = np.dot(c(norm(v))[:3], (0.299, 0.587, 0.114))
            ax.text(k, r, format(v, fmt), ha="center", va="center", fontsize=6.5,
                    color="k" if lum > 0.5 else "w")
        elif not excluded[r, k]:
            ax.text(k, r, "no data", ha="center", va="center", fontsize=5.5, color="0.4")
        else:
            ax.plot([k - 0.4, k + 0.4], [r - 0.4, r + 0.4], "k", lw=0.8)
            ax.plot([k - 0.4, k + 0.4], [r + 0.4, r - 0.4], "k", lw=0.8)
    ticks = [name.replace("d_", "$d_{") + "}$" for name in legs]
    ax.set_xticks(range(6), ticks)
    ax.set_yticks(range(6), ticks)
    ax.set_xlabel("leading leg (front when moving forward)")
    ax.set_ylabel("trailing leg (rear when moving forward)")
    ax.set_title(title)
    return im


def all_designs_figure(pmap: PerformanceMap, metric: str, source: str):
    """Figs. 6 and 7: each design's 3 x 3 grid of `metric` ('velocity_reward' or 'cot'), 3 x 5 panels."""
    if metric == "velocity_reward":
        norm, cmap_name, label = Normalize(*style.velocity_limits(pmap)), style.VELOCITY_CMAP, "velocity reward"
        note, title = "lighter colour = better", "Velocity reward of all designs"
    else:
        norm, cmap_name, label = Normalize(*style.cot_limits(pmap)), style.COT_CMAP, "COT"
        note, title = "darker colour = better", "COT of all designs"
    fig, axes = plt.subplots(3, 5, figsize=(8.0, 6.0), layout="constrained")
    im = None
    for i, ax in enumerate(axes.flat):
        im = draw_grid(ax, pmap, i, metric, norm, cmap_name)
        d = DESIGNS[i]
        ax.set_xlabel(rf"$\delta_{{{i}}}$ [{d.rear.name}, {d.front.name}]", fontsize=7)
    fig.colorbar(im, ax=axes, location="top", shrink=0.5, aspect=40, label=f"{label} ({note})")
    fig.suptitle(style.titled(title, source))
    return fig
