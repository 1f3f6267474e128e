"""The force-based locomotion task: reward terms, task sampling, termination (numpy only).

Reward (paper II-B.3 and the study's environment): per policy step each term
is computed as a named array [n], multiplied by its weight, clipped to +-3,
then summed. `r_v` alone (weight 1) is the velocity-tracking reward that the
curriculum and the performance maps score.
"""

from __future__ import annotations

from dataclasses import dataclass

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


UNLOCK_THRESHOLD_RV = 1.21
"""EMA of episode-mean r_v (max 2) above which a curriculum cell unlocks its neighbours (paper II-B.2); the
reports and the training figure read it from here. The paper prints 1.21; the study's code uses
2 exp(-25 (0.1^2 + 0.1^2)) = 1.2131, `velocity_reward` at a 0.1 m/s and 0.1 rad/s tracking error."""


def weighted_terms(terms: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each term times its weight, clipped to +-TERM_CLIP."""
    return {k: np.clip(REWARD_WEIGHTS[k] * v, -TERM_CLIP, TERM_CLIP) for k, v in terms.items()}


INPUT_LIMITS: dict[str, float] = {"vx": 0.3, "wz": 0.3, "px": 0.15, "pz": 0.075, "fx": 4.0, "fz": 4.0}
"""Largest magnitude of each task input (m/s, rad/s, m, m, N, N): the box a reset samples from, the curriculum's
command range, and so what the policy was trained on. The rollout and hardware input checks read it."""
INPUT_UNITS: dict[str, str] = {"vx": "m/s", "wz": "rad/s", "px": "m", "pz": "m", "fx": "N", "fz": "N"}
"""Unit of each task input in INPUT_LIMITS."""


@dataclass(frozen=True)
class TaskRanges:
    """Ranges of the task inputs a reset samples when none are given."""

    force_box: tuple[float, float, float, float] = tuple(INPUT_LIMITS[k] for k in ("px", "pz", "fx", "fz"))
    """Half-widths of the uniform box of [px, pz, fx, fz] (m, m, N, N)."""
    vx_max_m_per_s: float = INPUT_LIMITS["vx"]
    wz_max_rad_per_s: float = INPUT_LIMITS["wz"]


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


@dataclass(frozen=True)
class Randomization:
    """Domain randomisation ranges (the study's, legrepurpose/data/reference/README.md)."""

    floor_friction: tuple[float, float] = (0.4, 1.0)
    max_tilt_rad: float = float(np.deg2rad(5.0))
    max_roughness_m: float = 0.01
    servo_scale: tuple[float, float] = (0.9, 1.1)
    latency_s: tuple[float, float] = (0.030, 0.070)
    latency_jitter_s: float = 0.005
    disturbance_fraction: float = 0.1
    """Disturbance wrench: uniform up to this fraction of the applied force and moment, per axis, every step."""
    sensor_noise: bool = True
    random_yaw: bool = True
    terrain: bool = True
    """Re-draw floor friction, tilt and roughness at each reset."""
    backlash_rad: tuple[float, float] = (0.0, 0.0)
    """Servo backlash (rad), drawn uniformly per robot and joint at each reset; (0, 0) draws nothing (rigid)."""

    def __post_init__(self) -> None:
        """Refuse a backlash range outside [0, 0.2] rad or upside down, naming the field."""
        low, high = self.backlash_rad
        if not 0.0 <= low <= high <= 0.2:
            raise ValueError(f"randomization: field 'backlash_rad' = {self.backlash_rad!r} must be (low, high) with "
                             "0 <= low <= high <= 0.2 rad")

    @staticmethod
    def none() -> Randomization:
        """No randomisation at all (tests, deterministic demos)."""
        return Randomization((0.8, 0.8), 0.0, 0.0, (1.0, 1.0), (0.0, 0.0), 0.0, 0.0, False, False, False)


@dataclass(frozen=True)
class Termination:
    """When an episode ends before its time limit.

    As in the study, an episode is *terminated* only when the simulation has
    failed (NaN state, a hip far beyond its limit). A flipped robot is not a
    failure: it lies there, penalised for each body contact, until the time
    limit. Ending it early would pay whenever the per-step reward is negative,
    as it is under the study's initial action noise (std 1: the action-rate
    term alone is about -0.8 per step), and would teach the policy to flip;
    our third laptop run showed exactly that. Leaving the robot's floor patch
    *truncates* the episode (bootstrapped), like the study's out-of-bounds.
    """

    max_hip_excess_rad: float = 0.3
    """A hip this far beyond its limit: the simulation has failed."""
    end_on_flip: bool = False
    """Also terminate a flipped robot (body z axis' world-up component below `min_up_z`)."""
    min_up_z: float = 0.0
    """Flip threshold used when `end_on_flip` is set."""
    max_patch_radius_m: float = 1.8
    """Leaving the robot's own floor patch (4 m square) truncates the episode."""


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
