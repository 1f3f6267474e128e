"""Fig. 8: total velocity reward and average COT per leg pair, forward below the diagonal, backward above."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from legrepurpose.figures import style
from legrepurpose.figures.panels import draw_leg_pair_matrix
from legrepurpose.map_analysis import leg_pair_matrices

NAME = "fig8_leg_pairs"


def main(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Draw Fig. 8 from `source` ('ours': results_dir/maps.csv or trials.csv; 'paper': the reference maps)."""
    style.apply_style()
    mats = leg_pair_matrices(style.load_source(source, results_dir))
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 4.0))
    draw_leg_pair_matrix(axes[0], mats["total_velocity_reward"], mats["legs"], style.VELOCITY_CMAP, ".0f",
                         "Total velocity reward (lighter = better)", mats["excluded"])
    draw_leg_pair_matrix(axes[1], mats["average_cot"], mats["legs"], style.COT_CMAP, ".2f",
                         "Average COT (darker = better)", mats["excluded"])
    fig.suptitle(style.titled("Leg pairs: forward below the diagonal, backward above", source))
    fig.text(0.5, -0.06, "Diagonal: symmetric designs, mean of both headings. "
             "X: pair not among the 15 designs (excluded from training).", ha="center", fontsize=7)
    fig.tight_layout()
    return style.save(fig, out_path)


if __name__ == "__main__":
    style.map_figure_cli(__doc__, NAME, main)
