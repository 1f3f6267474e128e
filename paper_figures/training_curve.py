"""Training curve of a run: mean r_v and unlocked curriculum cells per design against PPO updates.

Thin wrapper: the figure is `legrepurpose.figures.training.training_curve`. Usage:
  python paper_figures/training_curve.py --results results/policy --out results/policy/training_curve.png
"""

import argparse
from pathlib import Path

from legrepurpose.figures.training import training_curve as main

__all__ = ["main"]

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, required=True, help="run folder with log.csv (e.g. results/policy)")
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    p.add_argument("--window", type=int, default=20, help="moving-mean window, updates")
    a = p.parse_args()
    print(f"wrote {main(a.results, a.out, a.window)}")
