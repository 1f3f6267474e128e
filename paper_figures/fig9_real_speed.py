"""Fig. 9: average speed of the tested designs under each loading condition; shaded: the trials' range.

Reads every results/hardware/**/trials.csv (one row per real-world trial,
written by `legrepurpose experiment`). One panel per walking direction;
x: the box's drag |f_x|; one line per design and payload f_z, drawn through
the mean of the trials and shaded between their min and max, as in the
paper's Fig. 9. A figure drawn from virtual-robot trials says so in its title.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from legrepurpose.figures import style
from legrepurpose.figures.conditions import condition_figure, default_results_dir, load_rows
from legrepurpose.hardware.experiment import COMMAND_SPEED_M_PER_S

NAME = "fig9_real_speed"


def main(results_dir: str | Path | None, out_path: str | Path) -> Path:
    """Draw Fig. 9 from the trials.csv files under `results_dir` (default results/hardware)."""
    rows = load_rows(default_results_dir() if results_dir is None else results_dir)
    fig = condition_figure(rows, "speed_m_per_s", "average speed (m/s)",
                           "Average speed under loading conditions (line: mean of trials, band: their range)",
                           reference=COMMAND_SPEED_M_PER_S)
    return style.save(fig, out_path)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=None, help="folder searched for trials.csv (results/hardware)")
    p.add_argument("--out", type=Path, default=None, help="output PNG (results/figures/fig9_real_speed.png)")
    a = p.parse_args()
    print(main(a.results, a.out or style.default_out_path(NAME, "ours")))
