"""The scores of a run: cost of transport and the settled-window means (numpy only).

Paper II-C.1: per trial, mean r_v and cost of transport over the settled
window t >= 1 s (the start-up transient left out), with
COT = mean positive mechanical power / (m g |mean vx|). COT is counted only
where the commanded |vx| > 0.1 m/s by the paper's text; the study's code,
which made the paper's published maps, counts it where the measured |mean vx|
> 0.1 m/s instead (`gated_cot`, the two `cot_gate`s). The evaluation sweep, the rollout command
and the hardware experiment all score through this module, so a simulated
trial, a rollout and a real trial given the same power, mass and speed get
the same COT.

A robot that does not move has no COT: at |mean vx| <= STILL_SPEED_M_PER_S,
or with a speed or power that is not finite, `cost_of_transport` is NaN
(written as an empty field in trials.csv and maps.csv), never inf. NaN is the
answer the maps already use for "not counted", so a standing robot is left
out of a cell's mean COT exactly like a slow command or a failed trial.
"""

from __future__ import annotations

import numpy as np

from ..robot.design import GRAVITY_M_PER_S2
from .rewards import velocity_reward

SETTLE_S = 1.0
"""Trial metrics are averaged over t >= this (s): the start-up transient is left out (paper II-C.1)."""
COT_MIN_SPEED_M_PER_S = 0.1
"""COT is counted only for speeds (by default commanded ones) faster than this (paper II-C.1)."""
STILL_SPEED_M_PER_S = 1e-6
"""|mean vx| at or below this is standing still: no COT (NaN)."""


def cost_of_transport(mean_power_w, mass_kg, mean_vx_m_per_s):
    """COT = P / (m g |v|) (dimensionless), P the mean positive mechanical power (W) and v the mean speed (m/s).

    Arrays broadcast; a scalar call returns a float. NaN where |v| <= STILL_SPEED_M_PER_S or where P or v is
    not finite (see the module docstring).
    """
    power = np.asarray(mean_power_w, dtype=float)
    speed = np.abs(np.asarray(mean_vx_m_per_s, dtype=float))
    counted = np.isfinite(power) & np.isfinite(speed) & (speed > STILL_SPEED_M_PER_S)
    weight_n = np.asarray(mass_kg, dtype=float) * GRAVITY_M_PER_S2
    cot = np.where(counted, power / (weight_n * np.where(counted, speed, 1.0)), np.nan)
    return float(cot) if cot.ndim == 0 else cot


COT_GATES = ("measured", "command")
"""Which speed must exceed the minimum for a trial's COT to count: the measured |mean vx| (the study's code, which
made the paper's maps) or the commanded |vx| (the paper's text)."""


POWER_SAMPLINGS = ("substep_mean", "step_end")
"""How a trial's mean positive power is sampled: the mean over every physics substep (ours: the mean power the
servos deliver) or one sample at the end of each control step (the study's code, which read tau dq once per 10 ms
step; on the same trajectories it reads 8-21 % lower than the substep mean, since the servos' power peaks between
samples)."""


def gated_cot(mean_power_w, mean_vx_m_per_s, vx_cmd_m_per_s, terminated, mass_kg, cot_gate: str,
              min_speed=COT_MIN_SPEED_M_PER_S):
    """Per-trial COT (`cost_of_transport`) where the gate's speed (`COT_GATES`) exceeds min_speed and the trial
    did not terminate; NaN elsewhere. Arrays broadcast."""
    if cot_gate not in COT_GATES:
        raise ValueError(f"cot_gate = {cot_gate!r} must be one of {COT_GATES}")
    mean_vx = np.asarray(mean_vx_m_per_s, dtype=float)
    speed = np.abs(np.asarray(vx_cmd_m_per_s, dtype=float)) if cot_gate == "command" else np.abs(mean_vx)
    counted = (speed > min_speed) & ~np.asarray(terminated, dtype=bool)
    return np.where(counted, cost_of_transport(mean_power_w, mass_kg, mean_vx), np.nan)


def settle_steps(settle_s: float, dt_s: float) -> int:
    """Index of the first step of the settled window for a step of `dt_s` (s)."""
    return int(round(settle_s / dt_s))


def settled_mean(series, settle: int):
    """Mean over the last axis from step `settle` on; NaN where that window is empty (a run shorter than it)."""
    x = np.asarray(series, dtype=float)[..., settle:]
    if x.shape[-1] == 0:
        return np.full(x.shape[:-1], np.nan)
    return x.mean(-1)


def trial_metrics(r_v, vx, power, alive, settle_steps: int, vx_cmd, mass_kg, cot_gate="command",
                  min_speed=COT_MIN_SPEED_M_PER_S, wz=None):
    """Per-trial mean r_v and COT from step series [n, T] (r_v, heading-frame vx, positive power W, alive mask;
    optionally the yaw rate wz).

    Averages run over steps >= settle_steps (`settled_mean`). Dead steps count
    r_v = 0; a trial with any dead step has no COT. COT is `gated_cot`: counted
    where the commanded |vx| (cot_gate 'command', the paper's text; the default
    here, for single rollouts) or the measured |mean vx| (cot_gate 'measured',
    the study's code; the evaluation sweep's default) exceeds min_speed. Returns dict of [n]
    arrays: r_v, mean_vx, mean_power_w, cot, terminated, mean_wz (NaN
    without wz) and r_v_yaw_exact: the mean r_v the trial would have scored
    with the same vx and its yaw rate exactly on command, 2 exp(-25 (vx -
    vx_cmd)^2) per live step (`yaw_exact_velocity_reward`); r_v_yaw_exact -
    r_v is what its yaw tracking cost it.
    """
    r_v, vx, power, alive = (np.asarray(a, float) for a in (r_v, vx, power, alive))
    rv = settled_mean(r_v * alive, settle_steps)
    mean_vx, mean_p = settled_mean(vx, settle_steps), settled_mean(power, settle_steps)
    terminated = alive.min(1) < 1 if alive.shape[1] else np.zeros(len(alive), bool)
    cot = gated_cot(mean_p, mean_vx, vx_cmd, terminated, mass_kg, cot_gate, min_speed)
    mean_wz = settled_mean(wz, settle_steps) if wz is not None else np.full(len(rv), np.nan)
    rv_yaw_exact = settled_mean(yaw_exact_velocity_reward(vx, np.asarray(vx_cmd, float)[:, None]) * alive,
                                settle_steps)
    return {"r_v": rv, "mean_vx": mean_vx, "mean_wz": mean_wz, "mean_power_w": mean_p, "cot": cot,
            "terminated": terminated, "r_v_yaw_exact": rv_yaw_exact}


def yaw_exact_velocity_reward(vx, vx_cmd):
    """r_v with the yaw rate exactly on command: `rewards.velocity_reward` at wz = wz_cmd, 2 exp(-25 (vx -
    vx_cmd)^2). Minus the r_v scored, it is what the velocity reward lost to yaw tracking."""
    return velocity_reward(vx, 0.0, vx_cmd, 0.0)
