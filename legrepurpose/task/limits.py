"""The task's fixed inputs, shared by its configs (`legrepurpose.config`), its checks and its reports: the largest
task inputs, the action's scale and the curriculum's unlock threshold (no imports)."""

INPUT_LIMITS: dict[str, float] = {"vx": 0.3, "wz": 0.3, "px": 0.15, "pz": 0.075, "fx": 4.0, "fz": 4.0}
"""Largest magnitude of each task input (m/s, rad/s, m, m, N, N): the box a reset samples from, the curriculum's
command range, and so what the policy was trained on. The rollout and hardware input checks read it."""
INPUT_UNITS: dict[str, str] = {"vx": "m/s", "wz": "rad/s", "px": "m", "pz": "m", "fx": "N", "fz": "N"}
"""Unit of each task input in INPUT_LIMITS."""

ACTION_SCALE_RAD = 0.5
"""Desired joint angle (rad) = nominal + ACTION_SCALE_RAD x clip(action, -b, b), for every joint: the study's value
(b: `EnvConfig.action_bound`, 1 by default). The env (`legrepurpose.envs.leg_env`) and the host on the robot
(`legrepurpose.hardware.deploy`) both read it here."""

UNLOCK_THRESHOLD_RV = 1.21
"""EMA of episode-mean r_v (max 2) above which a curriculum cell unlocks its neighbours (paper II-B.2); the
reports and the training figure read it from here. The paper prints 1.21; the study's code uses
2 exp(-25 (0.1^2 + 0.1^2)) = 1.2131, `task.rewards.velocity_reward` at a 0.1 m/s and 0.1 rad/s tracking error."""
