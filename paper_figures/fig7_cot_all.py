"""Fig. 7: cost of transport of all 15 designs (darker = better).

Thin wrapper: the figure is `legrepurpose.figures.paper.fig7`. Usage:
  python paper_figures/fig7_cot_all.py --results DIR --out FILE.png   (our maps.csv or trials.csv)
  python paper_figures/fig7_cot_all.py --source paper --out FILE.png  (the paper's maps)
"""

from legrepurpose.figures.paper import fig7 as main
from legrepurpose.figures.style import map_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    map_figure_cli(__doc__.splitlines()[0], main)
