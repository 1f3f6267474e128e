"""Fig. 10: cost of transport of the tested designs under each loading condition; shaded: the trials' range.

Thin wrapper: the figure is `legrepurpose.figures.paper.fig10`. Usage:
  python paper_figures/fig10_real_cot.py --results results/hardware --out FILE.png
(every trials.csv under --results, written by `legrepurpose experiment`).
"""

from legrepurpose.figures.paper import fig10 as main
from legrepurpose.figures.style import results_figure_cli

__all__ = ["main"]

if __name__ == "__main__":
    results_figure_cli(__doc__.splitlines()[0], main, "folder searched for trials.csv (e.g. results/hardware)")
