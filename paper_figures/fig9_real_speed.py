"""Fig. 9: average speed of the tested designs under each loading condition; shaded: the trials' range.

Thin wrapper: the figure is `legrepurpose.figures.paper.fig9`. Usage:
  python paper_figures/fig9_real_speed.py --results results/hardware --out FILE.png
(every trials.csv under --results, written by `legrepurpose experiment`).
"""

from legrepurpose.figures.paper import fig9 as main
from legrepurpose.figures.style import results_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    results_figure_cli(__doc__.splitlines()[0], main, "folder searched for trials.csv (e.g. results/hardware)")
