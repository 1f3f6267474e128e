"""The force-based locomotion task: reward terms, task sampling, termination (numpy only).

Reward (paper II-B.3 and the study's environment): per policy step each term
is computed as a named array [n], multiplied by its weight, clipped to +-3,
then summed. `r_v` alone (weight 1) is the velocity-tracking reward that the
curriculum and the performance maps score.
"""

from __future__ import annotations

import numpy as np

from ..config import TaskRanges, Termination

REWARD_WEIGHTS: dict[str, float] = {
    "r_v": 1.0,
    "vertical_speed": -5.0,
    "action_rate": -1e-5,
    "roll": -10.0,
    "hip_asymmetry": -5.0,
    "knee_range": -100.0,
    "contacts": -1.0,
    "torque": -0.5,
    "power": -0.02,
}
"""Weight of each named term; the term arrays are defined in `reward_terms`."""
TERM_CLIP = 3.0


def velocity_reward(vx, wz, vx_cmd, wz_cmd):
    """r_v = 2 exp(-25 ((vx - vx_cmd)^2 + (wz - wz_cmd)^2)), heading-frame speeds (m/s, rad/s), [n]."""
    return 2.0 * np.exp(-25.0 * ((vx - vx_cmd) ** 2 + (wz - wz_cmd) ** 2))


def reward_terms(*, vx, wz, vz, vel_cmd, action, last_action, dt_s, floor_normal_body, hip_window_mean,
                 knee_target, knee_range, body_contacts, torque, power) -> dict[str, np.ndarray]:
    """Unweighted reward terms, each [n].

    vx, wz, vz: heading-frame body speeds; vel_cmd [n, 2]; action and
    last_action [n, 8]; floor_normal_body [n, 3]; hip_window_mean [n, 4]
    (mean hip angle over the last second, FL, FR, RL, RR); knee_target [n, 4]
    and knee_range [n, 4] (rad): the commanded knee angle is penalised beyond
    [0, range], since the modelled knee itself stops at its ends; body_contacts
    [n]; torque [n, 8] (N m); power [n, 8] positive mechanical power (W).
    """
    rate = (action - last_action) / dt_s
    excess = np.maximum(knee_target - knee_range, 0.0) + np.maximum(-knee_target, 0.0)
    return {
        "r_v": velocity_reward(vx, wz, vel_cmd[:, 0], vel_cmd[:, 1]),
        "vertical_speed": vz**2,
        "action_rate": (rate**2).sum(-1),
        "roll": floor_normal_body[:, 1] ** 2,
        "hip_asymmetry": (hip_window_mean[:, 0] - hip_window_mean[:, 1]) ** 2
        + (hip_window_mean[:, 2] - hip_window_mean[:, 3]) ** 2,
        "knee_range": (excess**2).sum(-1),
        "contacts": body_contacts,
        "torque": (torque**2).sum(-1),
        "power": power.sum(-1),
    }


def weighted_terms(terms: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each term times its weight, clipped to +-TERM_CLIP."""
    return {k: np.clip(REWARD_WEIGHTS[k] * v, -TERM_CLIP, TERM_CLIP) for k, v in terms.items()}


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
