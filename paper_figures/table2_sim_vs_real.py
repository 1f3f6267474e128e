"""Table II: simulated total velocity reward and average COT next to the real average speed and COT, per design.

Thin wrapper: the table is `legrepurpose.figures.table2.table2`. Usage:
  python paper_figures/table2_sim_vs_real.py --results results/hardware --sim DIR --out FILE.png
  python paper_figures/table2_sim_vs_real.py --results results/hardware --sim-source paper --out FILE.png
Writes FILE.png, FILE.csv and FILE.md.
"""

import argparse
from pathlib import Path

from legrepurpose.figures.style import SOURCES
from legrepurpose.figures.table2 import build_table
from legrepurpose.figures.table2 import table2 as main

__all__ = ["build_table", "main"]

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, required=True, help="folder searched for trials.csv (results/hardware)")
    p.add_argument("--out", type=Path, required=True, help="output PNG; .csv and .md are written beside it")
    p.add_argument("--sim", type=Path, default=None, help="our evaluation maps: folder with maps.csv or trials.csv")
    p.add_argument("--sim-source", choices=SOURCES, default="ours", help="'paper': the paper's maps")
    a = p.parse_args()
    if a.sim_source == "ours" and a.sim is None:
        p.error("--sim DIR is required with --sim-source ours")
    out = main(a.results, a.out, a.sim, a.sim_source)
    print(f"wrote {out} {out.with_suffix('.csv')} {out.with_suffix('.md')}")
