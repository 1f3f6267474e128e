"""Fig. 10: cost of transport of the tested designs under each loading condition; shaded: the trials' range.

Same layout and data as Fig. 9 (`legrepurpose.figures.conditions.condition_figure`), with
COT = mean positive mechanical power (servo current x torque constant x
joint velocity) / (m g speed) per trial. Trials without a COT (no forward
progress) are left out of the mean and the band.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from legrepurpose.figures import style
from legrepurpose.figures.conditions import condition_figure, default_results_dir, load_rows

NAME = "fig10_real_cot"


def main(results_dir: str | Path | None, out_path: str | Path) -> Path:
    """Draw Fig. 10 from the trials.csv files under `results_dir` (default results/hardware)."""
    rows = load_rows(default_results_dir() if results_dir is None else results_dir)
    fig = condition_figure(rows, "cot", "COT",
                                "Cost of transport under loading conditions (line: mean of trials, band: their range)")
    return style.save(fig, out_path)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=None, help="folder searched for trials.csv (results/hardware)")
    p.add_argument("--out", type=Path, default=None, help="output PNG (results/figures/fig10_real_cot.png)")
    a = p.parse_args()
    print(main(a.results, a.out or style.default_out_path(NAME, "ours")))
