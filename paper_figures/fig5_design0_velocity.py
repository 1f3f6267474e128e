"""Fig. 5: velocity reward of design 0, (a) the whole 3 x 3 grid, (b) the top-left cell (above the rear legs)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.colors import Normalize

from legrepurpose.figures import style
from legrepurpose.figures.panels import draw_cell, draw_grid

NAME = "fig5_design0_velocity"
DESIGN = 0
ZOOM_CELL = (0, 2)
"""(ix, iz) of Fig. 5 (b): p = [-0.1, 0.05] m, above the rear legs."""


def main(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Draw Fig. 5 from `source` ('ours': results_dir/maps.csv or trials.csv; 'paper': the reference maps)."""
    style.apply_style()
    pmap = style.load_source(source, results_dir)
    norm = Normalize(*style.velocity_limits(pmap))
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(7.0, 3.6), layout="constrained",
                                     gridspec_kw={"width_ratios": [1.15, 1]})
    im = draw_grid(ax_a, pmap, DESIGN, "velocity_reward", norm, style.VELOCITY_CMAP, axis_labels=True)
    ax_a.add_patch(plt.Rectangle((-0.5, -0.5), 8, 8, fill=False, ec="r", lw=1.2))
    ax_a.set_title("(a) all application points")
    draw_cell(ax_b, pmap, DESIGN, *ZOOM_CELL, "velocity_reward", norm, style.VELOCITY_CMAP)
    ax_b.plot([-0.5], [-0.5], "o", color="k", ms=4)
    ax_b.annotate(r"$\hat f = [-0.5, -0.5]$", (-0.5, -0.5), (0.3, -1.6), fontsize=7,
                  arrowprops={"arrowstyle": "-", "lw": 0.5})
    ax_b.text(-3.9, 3.6, "forward", va="top", fontsize=7)
    ax_b.text(3.9, 3.6, "backward", va="top", ha="right", fontsize=7)
    ax_b.set_title(r"(b) top-left cell, $\hat p = [-0.1, 0.05]$ m")
    fig.colorbar(im, ax=[ax_a, ax_b], label="velocity reward (lighter = better)", shrink=0.8)
    if (pmap.design == DESIGN).sum() == 0:
        fig.text(0.4, 0.5, f"no cells for design {DESIGN}", ha="center", color="r")
    fig.suptitle(style.titled(r"Velocity reward of design $\delta_0$", source))
    return style.save(fig, out_path)


if __name__ == "__main__":
    style.map_figure_cli(__doc__, NAME, main)
