"""Fig. 7: cost of transport of all 15 designs (darker = better)."""

from __future__ import annotations

from pathlib import Path

from legrepurpose.figures import style
from legrepurpose.figures.panels import all_designs_figure

NAME = "fig7_cot_all"


def main(results_dir: str | Path | None, out_path: str | Path, source: str = "ours") -> Path:
    """Draw Fig. 7 from `source` ('ours': results_dir/maps.csv or trials.csv; 'paper': the reference maps)."""
    style.apply_style()
    pmap = style.load_source(source, results_dir)
    return style.save(all_designs_figure(pmap, "cot", source), out_path)


if __name__ == "__main__":
    style.map_figure_cli(__doc__, NAME, main)
