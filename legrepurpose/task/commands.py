"""The task's inputs and episode ends: velocity commands and force sampling over the task ranges, termination and
truncation (numpy only)."""

from __future__ import annotations

import numpy as np

from ..config import TaskRanges, Termination


def velocity_command_for(fx: np.ndarray, rng: np.random.Generator, ranges: TaskRanges = TaskRanges()) -> np.ndarray:
    """[n, 2] commands: vx opposite in sign to fx, |vx| ~ U(0, vx_max); wz ~ U(-wz_max, wz_max)."""
    n = len(fx)
    sign = np.where(np.asarray(fx) > 0, -1.0, 1.0)
    vx = sign * rng.uniform(0, ranges.vx_max_m_per_s, n)
    wz = rng.uniform(-ranges.wz_max_rad_per_s, ranges.wz_max_rad_per_s, n)
    return np.stack([vx, wz], -1)


def sample_task(n: int, n_designs: int, rng: np.random.Generator, ranges: TaskRanges = TaskRanges()):
    """Default task inputs: (design [n] int, force_application [n, 4], velocity_command [n, 2])."""
    design = rng.integers(0, n_designs, n)
    force = rng.uniform(-1, 1, (n, 4)) * np.asarray(ranges.force_box)
    return design, force, velocity_command_for(force[:, 2], rng, ranges)


def failed(base_pos, up_z, hip, hip_limit, cfg: Termination = Termination()) -> np.ndarray:
    """[n] bool, episodes to terminate: NaN state, a hip far outside its limits, or (optionally) a flipped body."""
    bad = ~np.isfinite(base_pos).all(-1) | ~np.isfinite(hip).all(-1)
    if cfg.end_on_flip:
        bad |= up_z < cfg.min_up_z
    bad |= (np.abs(np.nan_to_num(hip)) > hip_limit + cfg.max_hip_excess_rad).any(-1)
    return bad


def off_patch(base_pos, origin, cfg: Termination = Termination()) -> np.ndarray:
    """[n] bool, episodes to truncate: the body has left its own floor patch."""
    return np.linalg.norm(np.nan_to_num(base_pos[:, :2] - origin[:, :2]), axis=-1) > cfg.max_patch_radius_m
