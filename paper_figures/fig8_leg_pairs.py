"""Fig. 8: total velocity reward and average COT per leg pair, forward below the diagonal, backward above.

Thin wrapper: the figure is `legrepurpose.figures.paper.fig8`. Usage:
  python paper_figures/fig8_leg_pairs.py --results DIR --out FILE.png   (our maps.csv or trials.csv)
  python paper_figures/fig8_leg_pairs.py --source paper --out FILE.png  (the paper's maps)
"""

from legrepurpose.figures.paper import fig8 as main
from legrepurpose.figures.style import map_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    map_figure_cli(__doc__.splitlines()[0], main)
