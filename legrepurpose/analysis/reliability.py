"""Split-half reliability of performance-map cell values: how far a cell's number would repeat in a new campaign.

Each cell's trials are split at random into two halves (sizes floor(n/2)
and ceil(n/2)); the two half-maps' cell values are correlated across cells,
and the Spearman-Brown formula 2 r / (1 + r) turns that into the reliability
of a value made from all n trials. The corrected values are averaged over
`n_splits` random splits. r_v uses the cells' mean r_v and Pearson's r;
COT, whose trial values have heavy tails (a robot that barely moves has a
huge one), uses the cells' median COT and Spearman's rank correlation, and
leaves flipped trials out as the maps do. The design line correlates the
designs' mean cell r_v (a mean, not the paper's sum, whose spread across
designs is mostly their cell counts and would look reliable for that alone); the design COT line ranks the
designs' median of their cells' median COT, the number the agreement's COT target ranks. Numpy and scipy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..tables import read_table
from .maps import _design_index, _float

DEFAULT_SPLITS = 50
"""Random splits averaged by default."""


@dataclass(frozen=True)
class TrialValues:
    """The trial values reliability needs, one entry per trial."""

    cell: np.ndarray
    """(n,) int index of the trial's (design, cell) among `keys`."""
    keys: np.ndarray
    """(k, 5) int unique [design, ix, iz, ifx, ifz]."""
    r_v: np.ndarray
    """(n,) mean velocity reward of the trial."""
    cot: np.ndarray
    """(n,) COT; NaN where not counted or the robot flipped."""

    @classmethod
    def from_rows(cls, rows: list[dict]) -> TrialValues:
        """From trial-table rows (a `flipped` column, where present, takes the trial out of COT)."""
        if not rows:
            raise ValueError("reliability: the trials table has no rows")
        keys = np.array([[_design_index(r["design"])] + [int(r[k]) for k in ("ix", "iz", "ifx", "ifz")]
                         for r in rows])
        flipped = np.array([r.get("flipped") not in (None, "") and float(r["flipped"]) != 0 for r in rows])
        cot = np.where(flipped, np.nan, [_float(r["cot"]) for r in rows])
        uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        return cls(inv.ravel(), uniq, np.array([float(r["r_v"]) for r in rows]), cot)


def spearman_brown(r: float) -> float:
    """Reliability of the full-length value from the correlation r of two halves: 2 r / (1 + r)."""
    return 2 * r / (1 + r) if r > -1 else math.nan


def _halves(cell: np.ndarray, n_cells: int, rng: np.random.Generator) -> np.ndarray:
    """(n,) bool: True for the trials of the first half of their cell under a random order."""
    order = np.lexsort((rng.random(len(cell)), cell))
    counts = np.bincount(cell, minlength=n_cells)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    position = np.empty(len(cell), int)
    position[order] = np.arange(len(cell)) - first[cell[order]]
    return position < counts[cell] // 2


def _half_means(values: np.ndarray, cell: np.ndarray, mask: np.ndarray, n_cells: int) -> np.ndarray:
    ok = mask & np.isfinite(values)
    n = np.bincount(cell[ok], minlength=n_cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.bincount(cell[ok], values[ok], minlength=n_cells) / n


def _half_medians(values: np.ndarray, cell: np.ndarray, mask: np.ndarray, n_cells: int) -> np.ndarray:
    ok = mask & np.isfinite(values)
    out = np.full(n_cells, np.nan)
    order = np.argsort(cell[ok], kind="stable")
    c, v = cell[ok][order], values[ok][order]
    bounds = np.searchsorted(c, np.arange(n_cells + 1))
    for i in np.flatnonzero(np.diff(bounds)):
        out[i] = np.median(v[bounds[i]:bounds[i + 1]])
    return out


def _design_medians(cell_medians: np.ndarray, designs: np.ndarray) -> np.ndarray:
    """Per design (sorted), the median of its cells' finite median COT (NaN where it has none)."""
    out = []
    for d in np.unique(designs):
        v = cell_medians[(designs == d) & np.isfinite(cell_medians)]
        out.append(float(np.median(v)) if len(v) else math.nan)
    return np.array(out)


def _corr(a: np.ndarray, b: np.ndarray, rank: bool) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return math.nan
    f = stats.spearmanr if rank else stats.pearsonr
    return float(f(a[ok], b[ok]).statistic)


def split_half_reliability(trials: TrialValues, rng: np.random.Generator, n_splits: int = DEFAULT_SPLITS) -> dict:
    """Spearman-Brown corrected split-half reliability of cell mean r_v, cell median COT and design mean r_v,
    each the mean over `n_splits` random splits (see the module docstring), with the cells that entered.

    Cells with fewer than 2 trials cannot be split and are left out; a COT
    cell enters a split only where both halves have a counted COT.
    """
    if not 1 <= n_splits <= 10_000:
        raise ValueError(f"reliability: n_splits = {n_splits} is outside the allowed range [1, 10000]")
    k = len(trials.keys)
    splittable = np.bincount(trials.cell, minlength=k) >= 2
    designs = trials.keys[:, 0]
    rv, cot, tot, dcot = [], [], [], []
    for _ in range(n_splits):
        first = _halves(trials.cell, k, rng)
        a = _half_means(trials.r_v, trials.cell, first, k)
        b = _half_means(trials.r_v, trials.cell, ~first, k)
        a[~splittable] = b[~splittable] = np.nan
        rv.append(_corr(a, b, rank=False))
        ok = splittable & np.isfinite(a) & np.isfinite(b)
        ta = np.array([a[ok & (designs == d)].mean() for d in np.unique(designs)])
        tb = np.array([b[ok & (designs == d)].mean() for d in np.unique(designs)])
        tot.append(_corr(ta, tb, rank=False))
        ca, cb = _half_medians(trials.cot, trials.cell, first, k), _half_medians(trials.cot, trials.cell, ~first, k)
        cot.append(_corr(ca, cb, rank=True))
        dcot.append(_corr(_design_medians(ca, designs), _design_medians(cb, designs), rank=True))

    def mean_sb(rs: list[float]) -> float:
        sb = [spearman_brown(r) for r in rs if math.isfinite(r)]
        return float(np.mean(sb)) if sb else math.nan

    n = np.bincount(trials.cell, minlength=k)
    return {"n_splits": n_splits, "n_cells": int(splittable.sum()), "median_trials_per_cell": float(np.median(n)),
            "cell_velocity_reward": mean_sb(rv), "cell_cot_median": mean_sb(cot),
            "design_mean_velocity_reward": mean_sb(tot), "design_median_cot": mean_sb(dcot),
            "cell_velocity_reward_half_r": float(np.nanmean(rv)) if np.isfinite(rv).any() else math.nan}


def reliability_of_table(trials_csv, seed: int = 0, n_splits: int = DEFAULT_SPLITS) -> dict:
    """`split_half_reliability` of a trials table (plain or .csv.gz), its splits drawn from `seed`."""
    return split_half_reliability(TrialValues.from_rows(read_table(trials_csv)), np.random.default_rng(seed),
                                  n_splits)


def format_reliability(r: dict) -> str:
    """`split_half_reliability`'s numbers as text lines."""
    return "\n".join([
        f"Split-half reliability (Spearman-Brown corrected, mean of {r['n_splits']} random splits; "
        f"{r['n_cells']} cells, median {r['median_trials_per_cell']:g} trials per cell):",
        f"  cell mean r_v (Pearson):      {r['cell_velocity_reward']:.3f}",
        f"  cell median COT (Spearman):   {r['cell_cot_median']:.3f}",
        f"  design mean r_v (Pearson):    {r['design_mean_velocity_reward']:.3f}",
        f"  design median COT (Spearman): {r['design_median_cot']:.3f}",
    ])


TARGET_HALF_SPLITS = 5
"""Random splits (two half-maps each) for `agreement_on_halves` by default."""


def agreement_on_halves(rows: list[dict], paper, rng: np.random.Generator, n_splits: int = TARGET_HALF_SPLITS,
                        path: str = "trials") -> dict:
    """How far each agreement target (`agreement.TARGETS`, and the count-free rank of the designs' mean r_v)
    moves with the trials drawn: each cell's trials split at random into halves, as for the reliability, a map
    made from each half (`maps.maps_from_rows`) and compared with the paper's `paper` map; per target the
    minimum, mean and maximum over the 2 n_splits half-maps. A half has half the trials, so the full map's
    targets move less than this spread."""
    from .agreement import TARGETS, agreement
    from .maps import maps_from_rows

    if not 1 <= n_splits <= 1000:
        raise ValueError(f"reliability: n_splits = {n_splits} is outside the allowed range [1, 1000]")
    trials = TrialValues.from_rows(rows)
    names = [*TARGETS, "spearman_design_mean_velocity_reward"]
    values: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(n_splits):
        first = _halves(trials.cell, len(trials.keys), rng)
        for half in (first, ~first):
            a = agreement(maps_from_rows([r for r, keep in zip(rows, half, strict=True) if keep], path), paper)
            for k in names:
                values[k].append(a[k])
    return {"n_splits": n_splits, "n_half_maps": 2 * n_splits,
            "targets": {k: {"min": float(np.min(v)), "mean": float(np.mean(v)), "max": float(np.max(v))}
                        for k, v in values.items()}}


def format_agreement_on_halves(h: dict) -> str:
    """`agreement_on_halves` as text lines."""
    lines = [f"Agreement targets on half-maps (each cell's trials halved at random, {h['n_half_maps']} half-maps; "
             "min / mean / max against the paper's maps):"]
    for k, v in h["targets"].items():
        lines.append(f"  {k}: {v['min']:.3f} / {v['mean']:.3f} / {v['max']:.3f}")
    return "\n".join(lines)
