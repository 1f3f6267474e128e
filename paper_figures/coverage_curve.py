"""Coverage of a run against training samples: unlocked cells beside the paper's maps and the study's 1.5e10 samples.

Thin wrapper: the figure is `legrepurpose.figures.training.coverage_curve`. Usage:
  python paper_figures/coverage_curve.py --results results/policy/run --out results/policy/coverage_curve.png
"""

import argparse
from pathlib import Path

from legrepurpose.figures.training import coverage_curve as main

__all__ = ["main"]

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, required=True, help="run folder with log.csv (e.g. results/policy/run)")
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    p.add_argument("--window", type=int, default=20, help="moving-mean window, updates")
    a = p.parse_args()
    print(f"wrote {main(a.results, a.out, a.window)}")
