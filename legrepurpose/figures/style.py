"""The one matplotlib style of the paper figures, and the loader of their data sources.

Colour maps follow the paper's captions with matplotlib's default 'viridis'
(the study's own plotting used it): velocity reward is 'lighter = better'
(Fig. 6: high r_v is yellow) and COT 'darker = better' (Fig. 7: low COT is
dark blue), so both metrics use viridis unreversed.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # offline figures: never open a window, work without a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from legrepurpose.maps import PerformanceMap, load_maps_dir, load_paper_maps  # noqa: E402

SOURCES = ("ours", "paper")
VELOCITY_CMAP = "viridis"
"""Lighter colour = higher velocity reward = better (Fig. 6)."""
COT_CMAP = "viridis"
"""Darker colour = lower COT = better (Fig. 7)."""
MISSING_COLOUR = "white"
"""Cells a design's curriculum never unlocked are left blank."""
DPI = 150


def apply_style() -> None:
    """Set the shared rcParams (small serif-free fonts sized for a two-column paper)."""
    plt.rcParams.update({
        "font.size": 8,
        "axes.titlesize": 9,
        "axes.labelsize": 8,
        "xtick.labelsize": 7,
        "ytick.labelsize": 7,
        "figure.dpi": 100,
        "savefig.dpi": DPI,
        "savefig.bbox": "tight",
        "image.interpolation": "nearest",
    })


def cmap(name: str) -> matplotlib.colors.Colormap:
    """A copy of colour map `name` that paints NaN (missing cells) blank."""
    return matplotlib.colormaps[name].with_extremes(bad=MISSING_COLOUR)


def source_label(source: str) -> str:
    """How a figure names its data: the paper's numbers are reference data, never ours."""
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, not {source!r}")
    return "paper (reference data)" if source == "paper" else "ours"


def titled(title: str, source: str) -> str:
    """A title that says whose data it shows."""
    return f"{title} [{source_label(source)}]"


def default_results_dir() -> Path:
    """The checkout's results/ folder (never the current directory)."""
    return Path(__file__).resolve().parents[2] / "results"


def default_out_path(name: str, source: str) -> Path:
    """results/figures/NAME.png for ours, NAME_paper.png for the reference data."""
    return default_results_dir() / "figures" / f"{name}{'_paper' if source == 'paper' else ''}.png"


def load_source(source: str, results_dir: str | Path | None) -> PerformanceMap:
    """The maps a figure draws: the paper's reference maps, or ours from results_dir (maps.csv or trials.csv)."""
    source_label(source)
    if source == "paper":
        return load_paper_maps()
    return load_maps_dir(default_results_dir() if results_dir is None else results_dir)


def velocity_limits(pmap: PerformanceMap) -> tuple[float, float]:
    """Colour range of velocity reward: the map's own min to max over all designs, as the study drew it."""
    v = pmap.velocity_reward[np.isfinite(pmap.velocity_reward)]
    if not len(v):
        return (0.0, 2.0)  # r_v = 2 exp(-25 |v - v_cmd|^2) lies in [0, 2]
    return (float(v.min()), float(v.max() if v.max() > v.min() else v.min() + 1.0))


def cot_limits(pmap: PerformanceMap) -> tuple[float, float]:
    """Colour range of COT: 1st to 99th percentile of the map's values, so a few outliers do not wash it out."""
    c = pmap.cot[np.isfinite(pmap.cot)]
    if not len(c):
        return (0.0, 1.0)
    lo, hi = np.percentile(c, [1, 99])
    return (float(lo), float(hi if hi > lo else lo + 1.0))


def save(fig: matplotlib.figure.Figure, out_path: str | Path) -> Path:
    """Write the figure (creating the folder) and close it."""
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def map_figure_cli(doc: str, name: str, main: Callable[[Path | None, Path, str], Path]) -> None:
    """The command line every map figure script shares: `--results DIR --out FILE --source ours|paper`; prints the
    file written (results/figures/NAME[_paper].png unless --out is given)."""
    p = argparse.ArgumentParser(description=doc)
    p.add_argument("--results", type=Path, default=None, help="folder with maps.csv or trials.csv (source ours)")
    p.add_argument("--out", type=Path, default=None, help="output PNG")
    p.add_argument("--source", choices=SOURCES, default="ours")
    a = p.parse_args()
    print(main(a.results, a.out or default_out_path(name, a.source), a.source))
