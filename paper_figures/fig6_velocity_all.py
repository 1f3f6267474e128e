"""Fig. 6: velocity reward of all 15 designs (lighter = better).

Thin wrapper: the figure is `legrepurpose.figures.paper.fig6`. Usage:
  python paper_figures/fig6_velocity_all.py --results DIR --out FILE.png   (our maps.csv or trials.csv)
  python paper_figures/fig6_velocity_all.py --source paper --out FILE.png  (the paper's maps)
"""

from legrepurpose.figures.paper import fig6 as main
from legrepurpose.figures.style import map_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    map_figure_cli(__doc__.splitlines()[0], main)
