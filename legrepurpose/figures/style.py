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

from legrepurpose.analysis.maps import PerformanceMap, load_maps_dir, load_paper_maps  # noqa: E402

SOURCES = ("ours", "paper")
VELOCITY_CMAP = "viridis"
"""Lighter colour = higher velocity reward = better (Fig. 6)."""
COT_CMAP = "viridis"
"""Darker colour = lower COT = better (Fig. 7)."""
NOT_EVALUATED = {"facecolor": "0.82", "edgecolor": "0.55", "hatch": "////"}
"""Patch style of cells a design was never evaluated in (its curriculum never unlocked them): hatched grey,
a colour viridis never takes, so it cannot be read as a low or a high value."""
NO_VALUE_COLOUR = "white"
"""Cells evaluated without a value (no trial's COT counted)."""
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
    """A copy of colour map `name` that paints NaN transparent, so the layers beneath (`panels.backdrop`) show."""
    return matplotlib.colormaps[name].with_extremes(bad=(0.0, 0.0, 0.0, 0.0))


def source_label(source: str) -> str:
    """How a figure names its data: the paper's numbers are reference data, never ours."""
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, not {source!r}")
    return "paper (reference data)" if source == "paper" else "ours"


def titled(title: str, source: str) -> str:
    """A title that says whose data it shows."""
    return f"{title} [{source_label(source)}]"


def load_source(source: str, results_dir: str | Path | None) -> PerformanceMap:
    """The maps a figure draws: the paper's reference maps (results_dir unused), or ours from results_dir
    (maps.csv or trials.csv), which source 'ours' requires."""
    source_label(source)
    if source == "paper":
        return load_paper_maps()
    return load_maps_dir(require_results(results_dir))


def require_results(results_dir: str | Path | None) -> Path:
    """`results_dir` as a Path; ValueError when it is None (figures of our data have no default folder)."""
    if results_dir is None:
        raise ValueError("figure: our data need a results folder (--results DIR)")
    return Path(results_dir)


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


def map_figure_cli(doc: str, main: Callable[[Path | None, Path, str], Path]) -> None:
    """The command line every map figure script shares: `--results DIR --out FILE --source ours|paper`.

    --out is required, and so is --results with source ours (the paper's maps are package data); prints the
    file written.
    """
    p = argparse.ArgumentParser(description=doc)
    p.add_argument("--results", type=Path, default=None, help="folder with maps.csv or trials.csv (source ours)")
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    p.add_argument("--source", choices=SOURCES, default="ours",
                   help="'paper': the paper's published maps (reference data), no --results needed")
    a = p.parse_args()
    if a.source == "ours" and a.results is None:
        p.error("--results DIR is required with --source ours")
    print(f"wrote {main(a.results, a.out, a.source)}")


def results_figure_cli(doc: str, main: Callable[[Path, Path], Path], what: str) -> None:
    """The command line of a figure of one results folder: `--results DIR --out FILE`, both required."""
    p = argparse.ArgumentParser(description=doc)
    p.add_argument("--results", type=Path, required=True, help=what)
    p.add_argument("--out", type=Path, required=True, help="output PNG")
    a = p.parse_args()
    print(f"wrote {main(a.results, a.out)}")
