"""The task's reward: named terms, their weights and clipping (numpy only).

Reward (paper II-B.3 and the study's environment): per policy step each term
is computed as a named array [n], multiplied by its weight, clipped to +-3,
then summed. `r_v` alone (weight 1) is the velocity-tracking reward that the
curriculum and the performance maps score.
"""

from __future__ import annotations

import numpy as np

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
