"""Shipping a trained policy: its deployable file and one resumable copy of its run, and the comparison with the
zero-action baseline."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ..rl.checkpoint import latest_checkpoint
from ..robot.design import DESIGNS, design_label
from ..tables import read_columns, read_table
from ..task.limits import UNLOCK_THRESHOLD_RV
from ..task.rewards import velocity_reward

RUN_FILES = ("config.json", "git.json", "git.diff", "versions.json", "log.csv", "log.csv.gz", "init_actor.pt",
             "resumes.jsonl")
"""Files of a run folder that describe it (init_actor.pt: the warm start, when the run had one; the log plain or
packed, `rl.logger.pack_log`)."""
SHIPPED_POLICY_LABEL = "legrepurpose/data/shipped/policy.pt"
"""How results name the package's deployable policy (repository-relative; `--policy shipped` loads it)."""


def ship_checkpoint(run_dir, out_dir, policy_path=None) -> Path:
    """Ship a run's latest checkpoint: write its deployable policy and keep one resumable copy of the run.

    - policy_path (default: the package's `resources.shipped_policy_path()`) receives the deployable file
      (`rl.policy_file.write_deployable`: actor weights, what it takes to run them, the unlocked cells, provenance).
    - out_dir/run/ becomes the one resumable copy: the run's files (RUN_FILES) and its latest checkpoint only,
      so that `legrepurpose train --resume out_dir/run` continues it. A run resumed in place from out_dir/run
      is shipped from there: its older checkpoints are removed and its files kept.
    - out_dir/source.json records the provenance; copies an older version of this function left in out_dir
      (policy.pt and the run files beside run/) are removed, so each file exists once.

    Returns the deployable file's path.
    """
    from ..resources import shipped_policy_path
    from ..rl.policy_file import run_label, write_deployable
    from ..runinfo import file_sha256

    run_dir, out = Path(run_dir), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = latest_checkpoint(run_dir)
    target = shipped_policy_path() if policy_path is None else Path(policy_path)
    write_deployable(ckpt, target, source_run=run_dir)  # before anything is removed: a bad checkpoint stops here
    resumable = out / "run"
    in_place = resumable.exists() and resumable.resolve() == run_dir.resolve()
    if in_place:
        for old in (resumable / "checkpoints").glob("ckpt_*.pt"):
            if old.name != ckpt.name:
                old.unlink()
    else:
        if resumable.exists():
            shutil.rmtree(resumable)
        (resumable / "checkpoints").mkdir(parents=True)
        shutil.copy(ckpt, resumable / "checkpoints" / ckpt.name)
        for name in RUN_FILES:
            if (run_dir / name).exists():
                shutil.copy(run_dir / name, resumable / name)
    for name in ("policy.pt", *RUN_FILES):
        (out / name).unlink(missing_ok=True)
    label = SHIPPED_POLICY_LABEL if policy_path is None else target.name
    source = {"run_dir": run_label(run_dir), "checkpoint": ckpt.name, "checkpoint_sha256": file_sha256(ckpt),
              "resumable_copy": "run/", "policy": label, "policy_sha256": file_sha256(target)}
    (out / "source.json").write_text(json.dumps(source, indent=2) + "\n")
    return target


def per_design_rv(trials_csv) -> dict[int, tuple[float, float, int]]:
    """Per design: mean r_v over trials, its 95 % half-width (normal approximation), trial count."""
    by: dict[int, list[float]] = {}
    for r in read_table(trials_csv):
        by.setdefault(int(r["design"]), []).append(float(r["r_v"]))
    out = {}
    for d, v in sorted(by.items()):
        a = np.asarray(v)
        out[d] = (float(a.mean()), float(1.96 * a.std(ddof=1) / np.sqrt(len(a))) if len(a) > 1 else np.nan, len(a))
    return out


def start_cell_comparison(policy_trials, zero_trials) -> list[dict]:
    """Rows per design: mean r_v on the four start cells for the policy and the zero-action baseline."""
    pol, zero = per_design_rv(policy_trials), per_design_rv(zero_trials)
    rows = []
    for d in sorted(pol):
        rows.append({"design": d, "front": DESIGNS[d].front.name, "rear": DESIGNS[d].rear.name,
                     "policy_r_v": pol[d][0], "policy_ci95": pol[d][1], "zero_r_v": zero[d][0],
                     "zero_ci95": zero[d][1], "trials": pol[d][2],
                     "reaches_threshold": pol[d][0] >= UNLOCK_THRESHOLD_RV})
    return rows


def _has_mean_wz(rows: list[dict]) -> bool:
    """Whether every trial row has a mean yaw rate (tables written before TRIAL_COLUMNS had mean_wz do not)."""
    return bool(rows) and all(r.get("mean_wz", "") != "" for r in rows)


def has_yaw_rates(trials_csv) -> bool:
    """Whether a trials table records each trial's mean yaw rate (tables from before TRIAL_COLUMNS had mean_wz
    do not, and `command_following` / `tracking_budget` then give NaN for yaw)."""
    return _has_mean_wz(read_table(trials_csv))


def _slope_and_correlation(cmd: np.ndarray, value: np.ndarray) -> tuple[float, float]:
    slope = float(np.polyfit(cmd, value, 1)[0]) if np.ptp(cmd) > 0 else float("nan")
    corr = float(np.corrcoef(cmd, value)[0, 1]) if np.std(value) > 0 and np.std(cmd) > 0 else float("nan")
    return slope, corr


def command_following(trials_csv) -> dict[str, float]:
    """Does the robot move as commanded? Least-squares slope of the trials' mean vx on their vx command
    (1: tracks it, 0: ignores it), their correlation, and the mean |vx| (m/s); the same for the yaw rate wz
    (rad/s) where the table has it (`mean_wz`; older tables do not: NaN)."""
    rows = read_table(trials_csv)
    cmd = np.array([float(r["vx_cmd"]) for r in rows])
    vx = np.array([float(r["mean_vx"]) for r in rows])
    slope, corr = _slope_and_correlation(cmd, vx)
    out = {"slope": slope, "correlation": corr, "mean_abs_vx_m_per_s": float(np.abs(vx).mean()),
           "wz_slope": float("nan"), "wz_correlation": float("nan"), "mean_abs_wz_rad_per_s": float("nan")}
    if _has_mean_wz(rows):
        wz_cmd = np.array([float(r["wz_cmd"]) for r in rows])
        wz = np.array([float(r["mean_wz"]) for r in rows])
        out["wz_slope"], out["wz_correlation"] = _slope_and_correlation(wz_cmd, wz)
        out["mean_abs_wz_rad_per_s"] = float(np.abs(wz).mean())
    return out


def format_following(name: str, f: dict[str, float]) -> str:
    """One line of `command_following`."""
    line = (f"{name}: mean vx = {f['slope']:.3f} x vx command (correlation {f['correlation']:.2f}), "
            f"mean |vx| {f['mean_abs_vx_m_per_s']:.3f} m/s")
    if not np.isnan(f.get("wz_slope", float("nan"))):
        line += (f"; mean wz = {f['wz_slope']:.3f} x wz command (correlation {f['wz_correlation']:.2f}), "
                 f"mean |wz| {f['mean_abs_wz_rad_per_s']:.3f} rad/s")
    return line


def tracking_budget(trials_csv) -> dict[str, float]:
    """Where the velocity reward goes: mean r_v over the trials next to the r_v they would score if each trial's
    speeds were steady at their means (r_v of (mean_vx, mean_wz)), and the same for the vx and the wz error alone.

    r_v = 2 exp(-25 (dvx^2 + dwz^2)) is scored per step, so what separates the actual mean from the steady one is
    variation within a trial (stride wobble, start-up); what separates the steady one from 2 is the error of the
    mean speeds. Needs the mean_wz column."""
    rows = read_table(trials_csv)
    if not _has_mean_wz(rows):
        raise ValueError(f"tracking_budget: {trials_csv} has no mean_wz column (re-run `legrepurpose evaluate`)")
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("r_v", "vx_cmd", "wz_cmd", "mean_vx", "mean_wz")}
    vx, wz, vx_cmd, wz_cmd = col["mean_vx"], col["mean_wz"], col["vx_cmd"], col["wz_cmd"]
    return {"r_v": float(col["r_v"].mean()), "steady_r_v": float(velocity_reward(vx, wz, vx_cmd, wz_cmd).mean()),
            "steady_r_v_vx_only": float(velocity_reward(vx, wz_cmd, vx_cmd, wz_cmd).mean()),
            "steady_r_v_wz_only": float(velocity_reward(vx_cmd, wz, vx_cmd, wz_cmd).mean())}


def format_budget(name: str, b: dict[str, float]) -> str:
    """One line of `tracking_budget`."""
    return (f"{name}: r_v {b['r_v']:.3f}; at steady mean speeds it would be {b['steady_r_v']:.3f} (vx error alone "
            f"{b['steady_r_v_vx_only']:.3f}, wz error alone {b['steady_r_v_wz_only']:.3f}; perfect tracking 2)")


def format_comparison(rows: list[dict]) -> str:
    """Markdown table of `start_cell_comparison` plus a summary line."""
    lines = ["| design | front | rear | policy r_v | zero-action r_v | trials |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['design']} | {r['front']} | {r['rear']} | {r['policy_r_v']:.3f} +- {r['policy_ci95']:.3f} "
                     f"| {r['zero_r_v']:.3f} +- {r['zero_ci95']:.3f} | {r['trials']} |")
    hits = sum(r["reaches_threshold"] for r in rows)
    lines.append("")
    lines.append(f"Designs whose policy r_v on the start cells reaches {UNLOCK_THRESHOLD_RV}: {hits} of {len(rows)}; "
                 f"mean policy r_v {np.mean([r['policy_r_v'] for r in rows]):.3f}, "
                 f"zero-action {np.mean([r['zero_r_v'] for r in rows]):.3f}.")
    return "\n".join(lines)


# ----- what holds coverage back ------------------------------------------------------------------
MIN_CONVERGED_EPISODES = 40
"""A frontier cell with this many finished episodes has an EMA that reads the policy (the start weighs 0.9^40 =
1.5 % at the curriculum's alpha 0.1), not a lack of visits."""
MIN_CORRECTED_EPISODES = 5
"""Episodes a frontier cell needs before its start-free EMA (`envs.curriculum.bias_corrected_ema`) is read as a
score: fewer and one lucky episode decides."""
BEST_EPISODE_RV = 2.0
"""The highest episode-mean r_v (perfect tracking): its episodes-to-pass is the rule's floor for one cell."""


def coverage_limits(run_dir, window_samples: float = 10e6,
                    min_episodes: int = MIN_CONVERGED_EPISODES) -> dict:
    """What limits a run's curriculum coverage, from its latest checkpoint and log.

    Per design: the paper's cell count and 90 % of it (the aim), our unlocked cells, and the curriculum's frontier
    split by `envs.curriculum.frontier_counts` into cells the policy has been scored in often enough (so below the
    threshold because of what it does there) and cells with too few episodes yet. Over the run: unlocked cells per
    million samples in the last `window_samples` of the log, and at that rate the samples and hours (at the
    window's own samples per hour) that the missing cells would take.

    Three limits, each with its number per design:

    - samples: finished episodes per unlocked cell per hour (the window's episodes, designs drawn uniformly,
      cells uniformly within a design), and the hours a cell needs at that rate to pass even with perfect
      tracking (`BEST_EPISODE_RV`, whose episodes-to-pass from the EMA's start is the rule's floor);
    - the rule: frontier cells held back only by the EMA's start at `initial_ema` (their start-free mean of at
      least `MIN_CORRECTED_EPISODES` episodes is above the threshold);
    - capability: converged frontier cells the paper's map scores above the threshold (its policy manages them,
      ours does not yet) and those it scores below or lacks (the study's policy did not manage them either).
    """
    import torch

    from ..envs.curriculum import bias_corrected_ema, cell_centres, episodes_to_pass, frontier_counts, frontier_masks
    from .agreement import COVERAGE_TARGET
    from .maps import load_paper_maps

    run_dir = Path(run_dir)
    ckpt = latest_checkpoint(run_dir)
    state = torch.load(ckpt, map_location="cpu", weights_only=False)["curriculum"]
    cfg = state["config"]
    threshold, alpha, start = float(cfg["threshold_rv"]), float(cfg["smoothing"]), float(cfg["initial_ema"])
    unlocked, ema, count = (np.asarray(state[k]) for k in ("unlocked", "ema", "count"))
    unlocked = unlocked.astype(bool)
    counts = frontier_counts(unlocked, ema, count, threshold, min_episodes)
    paper = load_paper_maps()
    n = len(counts["unlocked"])
    masks = frontier_masks(unlocked, ema, count, threshold, min_episodes)
    frontier, converged = masks["frontier"], masks["frontier_converged"]
    corrected = bias_corrected_ema(ema, count, alpha, start)
    held_by_start = frontier & (count >= MIN_CORRECTED_EPISODES) & (np.nan_to_num(corrected) > threshold)
    paper_rv = np.full(unlocked.shape, np.nan)
    paper_rv[(paper.design, *paper.cell.T)] = paper.velocity_reward
    paper_passes = converged & (np.nan_to_num(paper_rv) > threshold)
    per_design = lambda m: m.reshape(n, -1).sum(axis=1)  # noqa: E731
    abs_fx = np.abs(cell_centres(np.indices(unlocked.shape[1:]).reshape(4, -1).T)[:, 2]).reshape(unlocked.shape[1:])
    by_fx = [{"abs_fx_N": float(f), "frontier_converged": int((converged & (abs_fx == f)).sum()),
              "converged_paper_passes": int((paper_passes & (abs_fx == f)).sum())} for f in np.unique(abs_fx)]
    paper_cells = paper.cells_per_design(n)
    aim = np.ceil(COVERAGE_TARGET * paper_cells).astype(int)
    log = read_columns(run_dir / "log.csv")
    frames, hours = log["frames"], log["time_s"] / 3600.0
    total = np.stack([log[f"unlocked_{d}"] for d in range(n)], -1).sum(-1)
    recent = frames >= frames[-1] - window_samples
    first = int(np.argmax(recent))
    d_samples = float(frames[-1] - frames[first])
    d_cells = float(total[-1] - total[first])
    # time_s restarts at each resume: sum the positive steps of the window instead.
    d_hours = float(np.clip(np.diff(hours[first:]), 0.0, None).sum())
    episodes_per_hour = float(log["episodes"][first + 1:].sum()) / d_hours if "episodes" in log and d_hours > 0 \
        else float("nan")
    per_cell_hour = episodes_per_hour / n / np.maximum(counts["unlocked"], 1)
    floor_episodes = float(episodes_to_pass(BEST_EPISODE_RV, threshold, alpha, start))
    missing = int(np.clip(aim - counts["unlocked"], 0, None).sum())
    per_million = d_cells / (d_samples / 1e6) if d_samples > 0 else float("nan")
    samples_needed = missing / per_million * 1e6 if per_million > 0 else float("inf")
    hours_needed = samples_needed / (d_samples / d_hours) if d_hours > 0 and d_samples > 0 else float("inf")
    rows = []
    for d in range(n):
        rows.append({"design": d, "label": design_label(d), "paper_cells": int(paper_cells[d]), "aim": int(aim[d]),
                     **{k: (float(v[d]) if k == "frontier_median_ema" else int(v[d])) for k, v in counts.items()},
                     "episodes_per_cell_hour": float(per_cell_hour[d]),
                     "hours_to_pass_at_best": float(floor_episodes / per_cell_hour[d]),
                     "frontier_held_by_start": int(per_design(held_by_start)[d]),
                     "converged_paper_passes": int(per_design(paper_passes)[d]),
                     "converged_paper_fails": int(per_design(converged & ~paper_passes)[d])})
    return {"checkpoint": ckpt.name, "update": int(log["update"][-1]), "samples": int(frames[-1]),
            "threshold_rv": threshold, "smoothing": alpha, "initial_ema": start,
            "min_episodes": int(min_episodes), "min_corrected_episodes": MIN_CORRECTED_EPISODES,
            "episodes_to_pass_at_best": floor_episodes, "designs": rows, "converged_by_abs_fx": by_fx,
            "window": {"samples": d_samples, "hours": d_hours, "new_cells": d_cells,
                       "cells_per_million_samples": per_million, "episodes_per_hour": episodes_per_hour},
            "missing_cells": missing, "samples_to_aim": samples_needed, "hours_to_aim": hours_needed}


def format_coverage_limits(c: dict) -> str:
    """`coverage_limits` as markdown."""
    w = c["window"]
    cols = ["design", "label", "paper_cells", "aim", "unlocked", "passed", "frontier", "frontier_converged",
            "frontier_unvisited", "frontier_median_ema", "locked_next"]
    tot = {k: sum(r[k] for r in c["designs"]) for k in cols[2:] if k != "frontier_median_ema"}
    lines = [f"# What holds coverage back: ours, {c['checkpoint']} ({c['samples']:,} samples)", "",
             f"A cell unlocks its axis neighbours once the EMA of its episodes' mean r_v passes "
             f"{c['threshold_rv']:.4g}. The frontier is the unlocked cells that have not passed. 'converged': at "
             f"least {c['min_episodes']} finished episodes, so the EMA reads what the policy does there; "
             f"'unvisited': fewer, so samples alone would settle them. 'locked_next': locked cells beside an "
             f"unlocked one. The aim is 90 % of the paper's cell count per design.", "",
             f"Totals: {tot['unlocked']} unlocked against an aim of {tot['aim']} ({c['missing_cells']} missing "
             f"over the designs short of it); {tot['passed']} passed, {tot['frontier_converged']} converged and "
             f"{tot['frontier_unvisited']} unvisited frontier cells.", "",
             f"Rate over the last {w['samples'] / 1e6:.1f} M samples ({w['hours']:.2f} h of training): "
             f"{w['new_cells']:.0f} new cells, {w['cells_per_million_samples']:.1f} per million samples. At that "
             f"rate the missing cells take {c['samples_to_aim'] / 1e6:.0f} M more samples, about "
             f"{c['hours_to_aim']:.0f} h on this machine.", "",
             "| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for r in c["designs"]:
        lines.append("| " + " | ".join(f"{r[k]:.2f}" if k == "frontier_median_ema" else str(r[k]) for k in cols)
                     + " |")
    lim = ["design", "episodes_per_cell_hour", "hours_to_pass_at_best", "frontier_held_by_start",
           "converged_paper_passes", "converged_paper_fails"]
    held = sum(r["frontier_held_by_start"] for r in c["designs"])
    passes = sum(r["converged_paper_passes"] for r in c["designs"])
    fails = sum(r["converged_paper_fails"] for r in c["designs"])
    rate = [r["episodes_per_cell_hour"] for r in c["designs"]]
    floor = [r["hours_to_pass_at_best"] for r in c["designs"]]
    lines += ["", "## Samples, the rule, capability", "",
              f"- Samples: {w['episodes_per_hour']:,.0f} finished episodes per hour in the window, "
              f"{min(rate):.1f}-{max(rate):.1f} per unlocked cell per hour. A new cell's EMA starts at "
              f"{c['initial_ema']:g} and, with alpha {c['smoothing']:g}, passes {c['threshold_rv']:.4g} after "
              f"{c['episodes_to_pass_at_best']:.0f} episodes even at the best score ({BEST_EPISODE_RV:g}): "
              f"{min(floor):.1f}-{max(floor):.1f} h per cell at that rate, before its neighbours can open.",
              f"- The rule: {held} frontier cells have a start-free mean score (the EMA without its start, of at "
              f"least {c['min_corrected_episodes']} episodes) above the threshold; only the EMA's start holds "
              f"them back.",
              f"- Capability: of the {passes + fails} converged frontier cells, the paper's map scores {passes} "
              f"above the threshold (its policy manages them, ours does not yet) and {fails} below it or not at "
              f"all. By |fx| (N): " + ", ".join(
                  f"{r['abs_fx_N']:g}: {r['converged_paper_passes']} of {r['frontier_converged']}"
                  for r in c["converged_by_abs_fx"]) + ".", "",
              "| " + " | ".join(lim) + " |", "|" + " --- |" * len(lim)]
    for r in c["designs"]:
        lines.append("| " + " | ".join(f"{r[k]:.2f}" if isinstance(r[k], float) else str(r[k]) for k in lim)
                     + " |")
    return "\n".join(lines) + "\n"


def write_coverage_limits(run_dir, out_dir) -> Path:
    """Write out_dir/coverage_limits.md and .json for a run; returns the markdown's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = coverage_limits(run_dir)
    (out / "coverage_limits.json").write_text(json.dumps(c, indent=1) + "\n")
    path = out / "coverage_limits.md"
    path.write_text(format_coverage_limits(c))
    return path
