"""Why do the hips sit at their action limit? The shipped policy under other hip limits, and what it asks for.

For every design, three conditions (standing: no command, no force; walking: 0.3 m/s, no force; the start cells'
forces and commands), each run with the hips' action clipped to +-2 and +-1.5 (wider than trained: the policy's
unclipped mean is executed up to there), +-1 (as trained), +-0.75 and +-0.5; the knees stay clipped at the
policy's own bound. Per condition and limit it reports r_v, forward speed, the hips' share of steps at the
limit, the mean hip angle of front and rear legs, how far beyond 1 the policy's unclipped mean asks for, foot
clearance and the slipping load share. If the policy only rested against the limit, tightening it would cost
little; if it uses the range, r_v falls. Wider limits run actions the policy never had executed in training.

    python scripts/diagnose_gait.py --policy shipped --trials 8 --out results/gait
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

CONDITIONS = ("standing", "walking", "start_cells")
HIP_LIMITS = (2.0, 1.5, 1.0, 0.75, 0.5)


class HipLimitedPolicy:
    """The deterministic policy's mean, with the hips clipped to +-limit; records the unclipped hip means."""

    def __init__(self, policy, limit: float, bound: float):
        import torch

        self.policy, self.limit, self.bound, self.torch = policy, float(limit), float(bound), torch
        self.raw: list[np.ndarray] = []

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        from legrepurpose.sim.robot_group import HIP_COLS

        with self.torch.no_grad():
            loc = self.policy.head(self.torch.as_tensor(np.asarray(obs, np.float32)))[0].numpy().astype(float)
        self.raw.append(loc[:, HIP_COLS].copy())
        action = np.clip(loc, -self.bound, self.bound)
        action[:, HIP_COLS] = np.clip(loc[:, HIP_COLS], -self.limit, self.limit)
        return action


def condition_inputs(name: str, trials: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cells [k, 4], forces [k, 4], commands [k, 2]) of one condition for one design."""
    from legrepurpose.config import CurriculumConfig
    from legrepurpose.envs.curriculum import sample_force_and_command

    cfg = CurriculumConfig()
    start = np.repeat(np.asarray(cfg.start_cells, dtype=int), max(1, trials // len(cfg.start_cells)), axis=0)
    if name == "start_cells":
        forces, commands = sample_force_and_command(start, rng, cfg)
        return start, forces, commands
    cells = start[:trials]
    forces = np.zeros((len(cells), 4))
    commands = np.zeros((len(cells), 2))
    if name == "walking":
        commands[:, 0] = cfg.vx_max_m_per_s
    return cells, forces, commands


def run(policy, trials: int, designs: list[int], seed: int) -> list[dict]:
    """One row per (design, condition, hip limit) of a deterministic policy (`rl.policy_file.load_policy`)."""
    import torch

    from legrepurpose.analysis.evaluate import run_trials
    from legrepurpose.config import EnvConfig, EvalConfig
    from legrepurpose.envs.leg_env import make_env
    from legrepurpose.rl.policy import action_bound, gait_clock_hz
    from legrepurpose.robot.design import DESIGNS
    from legrepurpose.task.metrics import settle_steps

    torch.set_num_threads(1)
    cfg = EvalConfig(trials=trials, cells="start")
    bound = action_bound(policy)
    # The env lets the widest hip limit through; the wrapper clips the knees at the policy's own bound.
    env = make_env(max(trials, 4), seed=seed, config=replace(EnvConfig(), gait_clock_hz=gait_clock_hz(policy),
                                                              action_bound=max(bound, *HIP_LIMITS)))
    rows = []
    try:
        for d in designs:
            for c, name in enumerate(CONDITIONS):
                cells, forces, commands = condition_inputs(name, trials, np.random.default_rng([seed, d, c]))
                for limit in HIP_LIMITS:
                    fn = HipLimitedPolicy(policy, limit, bound)
                    m = run_trials(env, fn, d, cells, forces, commands, cfg, seed=seed + 1000 * d + c)
                    raw = np.stack(fn.raw, axis=1)[: len(cells)]  # [k, T, 4] FL FR RL RR
                    raw = raw[:, settle_steps(cfg.settle_seconds, env.cfg.sim.control_dt_s):]
                    clipped = np.clip(raw, -limit, limit)
                    rows.append({
                        "design": d, "name": DESIGNS[d].name, "condition": name, "hip_limit": limit,
                        "r_v": float(np.mean(m["r_v"])), "mean_vx": float(np.mean(m["mean_vx"])),
                        "hip_at_limit_share": float(np.mean(np.abs(raw) >= limit)),
                        "front_hip_action": float(np.mean(clipped[..., :2])),
                        "rear_hip_action": float(np.mean(clipped[..., 2:])),
                        "front_hip_raw": float(np.mean(raw[..., :2])),
                        "rear_hip_raw": float(np.mean(raw[..., 2:])),
                        "raw_beyond_1_share": float(np.mean(np.abs(raw) > 1.0)),
                        "swing_clearance_mm": 1e3 * float(np.nanmean(m["swing_clearance_m"])),
                        "slip_load_share": float(np.nanmean(m["slip_load_share"])),
                        "flipped_share": float(np.mean(m["flipped"])),
                    })
                    print(json.dumps(rows[-1]), flush=True)
    finally:
        env.close()
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """Means over designs per (condition, hip limit)."""
    out = []
    keys = [k for k in rows[0] if k not in ("design", "name", "condition", "hip_limit")]
    for name in CONDITIONS:
        for limit in HIP_LIMITS:
            sel = [r for r in rows if r["condition"] == name and r["hip_limit"] == limit]
            if sel:
                out.append({"condition": name, "hip_limit": limit,
                            **{k: float(np.nanmean([r[k] for r in sel])) for k in keys}})
    return out


def write_markdown(summary: list[dict], rows: list[dict], path: Path, policy: str, trials: int,
                   update: int | None = None) -> None:
    """The summary table (means over designs) as markdown."""
    cols = ["condition", "hip_limit", "r_v", "mean_vx", "hip_at_limit_share", "front_hip_action", "rear_hip_action",
            "front_hip_raw", "rear_hip_raw", "raw_beyond_1_share", "swing_clearance_mm", "slip_load_share",
            "flipped_share"]
    designs = sorted({r["design"] for r in rows})
    command = (f"python scripts/diagnose_gait.py --policy {policy} --trials {trials} --designs "
               + " ".join(str(d) for d in designs) + f" --out {path.parent.as_posix()}")
    at = "" if update is None else f" (update {update})"
    lines = [f"# Hips at their action limit: policy `{policy}`{at}, designs {', '.join(str(d) for d in designs)}, "
             f"{trials} trials per condition", "",
             "Means over designs. Hip action +1 swings a foot forward (front legs) and -1 backward (rear legs): "
             "+1 front and -1 rear is a splayed stance. `*_raw` is the policy's unclipped mean; the sim clips "
             "it to the trained bound [-1, 1], and the hips here to the row's limit. Settled window: as the maps' "
             "(`EvalConfig.settle_seconds`). Regenerate: "
             f"`{command}`.",
             "", "| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for s in summary:
        lines.append("| " + " | ".join(s[c] if isinstance(s[c], str) else f"{s[c]:.3g}" for c in cols) + " |")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="shipped")
    parser.add_argument("--trials", type=int, default=8, help="trials per design and condition (multiple of 4)")
    parser.add_argument("--designs", type=int, nargs="*", default=None, help="design indices (default all 15)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/gait")
    args = parser.parse_args()
    if args.trials < 4 or args.trials % 4:
        parser.error(f"--trials = {args.trials} must be a positive multiple of 4 (one share per start cell)")
    from legrepurpose.analysis.evaluate import check_designs

    designs = check_designs(args.designs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from legrepurpose.rl.policy_file import policy_from_state, read_policy_file

    path, state = read_policy_file(args.policy)
    update = state.get("update")
    rows = run(policy_from_state(path, state), args.trials, designs, args.seed)
    summary = summarise(rows)
    (out / "hip_limit_diagnosis.json").write_text(json.dumps({"policy": args.policy, "update": update,
                                                              "trials": args.trials, "summary": summary,
                                                              "rows": rows}, indent=1) + "\n")
    write_markdown(summary, rows, out / "hip_limit_diagnosis.md", args.policy, args.trials, update)
    print((out / "hip_limit_diagnosis.md").read_text())


if __name__ == "__main__":
    main()
