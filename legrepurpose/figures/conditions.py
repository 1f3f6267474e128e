"""Loading-condition plots of the hardware (or virtual-robot) experiment: Fig. 9 and Fig. 10 share them."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from legrepurpose.analysis.map_analysis import design_label
from legrepurpose.figures import style
from legrepurpose.hardware.experiment import (
    COMMAND_SPEED_M_PER_S,
    DIRECTIONS,
    PULL_FORCES_N,
    condition_summary,
    load_trials,
    virtual_label,
)

LINESTYLES = ("-", "--", ":", "-.")


def load_rows(results_dir: str | Path) -> list[dict]:
    """All trials under `results_dir`; FileNotFoundError naming the folder if there are none."""
    rows = load_trials(results_dir)
    if not rows:
        raise FileNotFoundError(f"{results_dir}: no trials.csv found (run `legrepurpose experiment` first)")
    return rows


def condition_figure(rows: list[dict], field: str, ylabel: str, title: str, reference: float | None = None):
    """Two panels (forward, backward) of `field` against |f_x|: mean line and min-max band per design and f_z."""
    style.apply_style()
    summary = condition_summary(rows, field)
    designs = sorted({s["design"] for s in summary})
    payloads = sorted({s["fz_n"] for s in summary}, reverse=True)
    fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.2), sharey=True, layout="constrained")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, direction in zip(axes, DIRECTIONS):
        for i, design in enumerate(designs):
            virtual = any(s["virtual"] for s in summary if s["design"] == design)
            for j, fz in enumerate(payloads):
                key = (design, direction, fz)
                pts = sorted((s for s in summary if (s["design"], s["direction"], s["fz_n"]) == key),
                             key=lambda s: s["pull_n"])
                if not pts:
                    continue
                x = [s["pull_n"] for s in pts]
                colour = colours[i % len(colours)]
                label = f"{design_label(design)}{' (virtual)' if virtual else ''}, $f_z$ = {fz:g} N"
                ax.plot(x, [s["mean"] for s in pts], LINESTYLES[j % len(LINESTYLES)], marker="o", ms=3,
                        color=colour, label=label)
                ax.fill_between(x, [s["min"] for s in pts], [s["max"] for s in pts], color=colour, alpha=0.2, lw=0)
        if reference is not None:
            ax.axhline(reference, color="grey", ls=":", lw=0.8, label=f"commanded {reference:g} m/s")
        sign = "+" if direction > 0 else "-"
        ax.set_title(f"{'forward' if direction > 0 else 'backward'} ($v_x$ = {sign}{COMMAND_SPEED_M_PER_S:g} m/s)")
        ax.set_xlabel(r"drag of the box $|f_x|$ (N)")
        ax.set_xticks(PULL_FORCES_N)
    axes[0].set_ylabel(ylabel)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=6)
    mark = virtual_label(rows)
    fig.suptitle(f"{title} [{mark}]" if mark else title)
    return fig
