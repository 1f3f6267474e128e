"""Training curves of a run: mean r_v and unlocked curriculum cells per design against updates (`training_curve`),
and coverage against samples beside the paper's maps and the study's sample budget (`coverage_curve`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from legrepurpose.analysis.agreement import COVERAGE_TARGET
from legrepurpose.figures.style import apply_style, require_results, save
from legrepurpose.robot.design import DESIGNS, design_label
from legrepurpose.tables import read_columns
from legrepurpose.task.limits import UNLOCK_THRESHOLD_RV

STUDY_SAMPLES = 1.5e10
"""Samples the study trained its policy on (paper, Sec. III)."""


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (NaN-aware) over `window` updates."""
    out = np.full_like(x, np.nan)
    for i in range(len(x)):
        seg = x[max(0, i - window + 1):i + 1]
        if np.isfinite(seg).any():
            out[i] = np.nanmean(seg)
    return out


def training_curve(results_dir: str | Path, out_path: str | Path, window: int = 20) -> Path:
    """Draw the curve from results_dir/log.csv (a run folder or results/policy) into out_path; returns the path."""
    import matplotlib.pyplot as plt

    apply_style()
    results_dir = require_results(results_dir)
    log = read_columns(results_dir / "log.csv")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    upd = log["update"]
    ax1.plot(upd, log["r_v"], color="0.8", lw=0.8, label="per update (stochastic policy)")
    ax1.plot(upd, smooth(log["r_v"], window), color="C0", label=f"moving mean ({window} updates)")
    if "episode_rv_mean" in log:
        ax1.plot(upd, smooth(log["episode_rv_mean"], window), color="C1", label="finished episodes' mean r_v")
    ax1.axhline(UNLOCK_THRESHOLD_RV, ls="--", color="k", lw=0.8, label=f"unlock threshold {UNLOCK_THRESHOLD_RV}")
    ax1.set_xlabel("PPO update")
    ax1.set_ylabel("mean r_v per step")
    ax1.legend(fontsize=7)
    for i in range(len(DESIGNS)):  # ten colours, then dashed: no two designs look alike
        ax2.plot(upd, log[f"unlocked_{i}"], label=design_label(i), lw=1, color=f"C{i % 10}", ls="-" if i < 10 else "--")
    ax2.set_xlabel("PPO update")
    ax2.set_ylabel("unlocked cells (of 576)")
    ax2.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    frames = int(log["frames"][-1])
    fig.suptitle(f"ours: training run {results_dir.resolve().name} ({int(upd[-1])} updates, {frames:,} samples)")
    return save(fig, out_path)


def coverage_curve(results_dir: str | Path, out_path: str | Path, window: int = 20) -> Path:
    """Unlocked cells against training samples (log axis): ours in all and the least-covered design's share of the
    paper's count for that design, with the paper's total, the 90 % aim and the study's 1.5e10 samples marked;
    and the moving-mean training r_v. Reads results_dir/log.csv; returns the path."""
    import matplotlib.pyplot as plt

    from legrepurpose.analysis.maps import load_paper_maps

    apply_style()
    results_dir = require_results(results_dir)
    log = read_columns(results_dir / "log.csv")
    paper = load_paper_maps()
    paper_counts = paper.cells_per_design(len(DESIGNS)).astype(float)
    ours = np.stack([log[f"unlocked_{i}"] for i in range(len(DESIGNS))], -1)
    samples = log["frames"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(samples, ours.sum(-1), color="C0", label="ours: unlocked cells, all designs")
    ax1.axhline(paper_counts.sum(), color="k", ls="--", lw=0.8, label=f"paper's maps: {int(paper_counts.sum())}")
    ax1.axhline(COVERAGE_TARGET * paper_counts.sum(), color="0.5", ls=":", lw=0.8, label="90 % of the paper's")
    ax1.axvline(STUDY_SAMPLES, color="C3", lw=0.8, label="the study's 1.5e10 samples")
    ax1.set_xscale("log")
    ax1.set_xlim(right=STUDY_SAMPLES * 2)
    ax1.set_xlabel("training samples")
    ax1.set_ylabel("unlocked cells")
    share = ours / paper_counts
    ax1b = ax1.twinx()
    ax1b.plot(samples, share.min(-1), color="C2", lw=0.8, label="ours: least-covered design, share of paper's")
    ax1b.set_ylim(0, 1.05)
    ax1b.set_ylabel("share of the paper's cells")
    lines = ax1.get_legend_handles_labels()[0] + ax1b.get_legend_handles_labels()[0]
    ax1.legend(lines, ax1.get_legend_handles_labels()[1] + ax1b.get_legend_handles_labels()[1], fontsize=6,
               loc="upper left")
    ax2.plot(samples, smooth(log["r_v"], window), color="C0", label=f"ours: training r_v ({window}-update mean)")
    ax2.axvline(STUDY_SAMPLES, color="C3", lw=0.8, label="the study's 1.5e10 samples")
    ax2.set_xscale("log")
    ax2.set_xlim(right=STUDY_SAMPLES * 2)
    ax2.set_xlabel("training samples")
    ax2.set_ylabel("mean r_v per step")
    ax2.legend(fontsize=7)
    fig.subplots_adjust(wspace=0.5)
    fig.suptitle(f"ours: coverage against training samples ({int(samples[-1]):,} so far)")
    return save(fig, out_path)
