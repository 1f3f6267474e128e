"""Fig. 5: velocity reward of design 0, (a) the whole 3 x 3 grid, (b) the top-left cell (above the rear legs).

Thin wrapper: the figure is `legrepurpose.figures.paper.fig5`. Usage:
  python paper_figures/fig5_design0_velocity.py --results DIR --out FILE.png   (our maps.csv or trials.csv)
  python paper_figures/fig5_design0_velocity.py --source paper --out FILE.png  (the paper's maps)
"""

from legrepurpose.figures.paper import fig5 as main
from legrepurpose.figures.style import map_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    map_figure_cli(__doc__.splitlines()[0], main)
