"""Shipping a trained policy: its deployable file and one resumable copy of its run, and the comparison with the
zero-action baseline."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ..rl.checkpoint import latest_checkpoint
from ..robot.design import DESIGNS
from ..tables import read_table
from ..task.limits import UNLOCK_THRESHOLD_RV
from ..task.rewards import velocity_reward

RUN_FILES = ("config.json", "git.json", "git.diff", "versions.json", "log.csv", "init_actor.pt", "resumes.jsonl")
"""Files of a run folder that describe it (init_actor.pt: the warm start, when the run had one)."""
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
