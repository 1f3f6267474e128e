"""Training curve of a run: mean r_v and unlocked curriculum cells per design against PPO updates."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from legrepurpose.design import DESIGNS
from legrepurpose.figures.style import apply_style, save
from legrepurpose.tables import read_table

REPO_ROOT = Path(__file__).resolve().parents[1]


def read_log(path: Path) -> dict[str, np.ndarray]:
    """Columns of a run's log.csv (or log.csv.gz) as float arrays."""
    rows = read_table(path)
    if not rows:
        raise ValueError(f"{path}: no rows")
    return {k: np.array([float(r[k]) if r[k] not in ("", "nan") else np.nan for r in rows]) for k in rows[0]}


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (NaN-aware) over `window` updates."""
    out = np.full_like(x, np.nan)
    for i in range(len(x)):
        seg = x[max(0, i - window + 1):i + 1]
        if np.isfinite(seg).any():
            out[i] = np.nanmean(seg)
    return out


def main(results_dir, out_path, window: int = 20) -> Path:
    """Draw the curve from results_dir/log.csv (a run folder, e.g. results/policy/run) into out_path."""
    import matplotlib.pyplot as plt

    apply_style()
    log = read_log(Path(results_dir) / "log.csv")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    upd = log["update"]
    ax1.plot(upd, log["r_v"], color="0.8", lw=0.8, label="per update (stochastic policy)")
    ax1.plot(upd, smooth(log["r_v"], window), color="C0", label=f"moving mean ({window} updates)")
    if "episode_rv_mean" in log:
        ax1.plot(upd, smooth(log["episode_rv_mean"], window), color="C1", label="finished episodes' mean r_v")
    ax1.axhline(1.21, ls="--", color="k", lw=0.8, label="unlock threshold 1.21")
    ax1.set_xlabel("PPO update")
    ax1.set_ylabel("mean r_v per step")
    ax1.legend(fontsize=7)
    for i, d in enumerate(DESIGNS):
        ax2.plot(upd, log[f"unlocked_{i}"], label=f"{i} {d.front.name}/{d.rear.name}", lw=1)
    ax2.set_xlabel("PPO update")
    ax2.set_ylabel("unlocked cells (of 576)")
    ax2.legend(fontsize=6, ncol=3)
    frames = int(log["frames"][-1])
    fig.suptitle(f"ours: training run {Path(results_dir).name} ({int(upd[-1])} updates, {frames:,} samples)")
    return save(fig, out_path)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--results", default=str(REPO_ROOT / "results" / "policy" / "run"), help="folder with log.csv")
    parser.add_argument("--out", default=str(REPO_ROOT / "results" / "policy" / "training_curve.png"))
    parser.add_argument("--window", type=int, default=20)
    args = parser.parse_args()
    print(f"wrote {main(args.results, args.out, args.window)}")
