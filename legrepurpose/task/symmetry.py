"""Left-right mirror symmetry of the task: the mirror image of an observation and of an action (numpy only).

Every design is mirror-symmetric about the body's sagittal (x-z) plane: the
two front legs are the same leg, so are the two rear legs, and every hip
turns about the same axis (-y) on both sides. The external force and its
point of application lie in that plane. Reflecting a state in the plane
(y -> -y) therefore gives another state of the same task whose future is the
reflection of the first one's, under the reflected actions, with the same
rewards. Per block of the observation (`observation.SLICES`):

====================  =====================================================
block                 mirror
====================  =====================================================
velocity command      vx kept, wz negated (a yaw rate is an axial vector)
joint angles/speeds   legs swapped FL <-> FR, RL <-> RR, signs kept (same
                      hip axis on both sides; the knee slides in the plane)
gravity direction     y component negated (a polar vector)
body angular velocity roll and yaw rates negated, pitch rate kept (axial)
last action           legs swapped, signs kept (as the joint angles)
design vectors        kept (front and rear legs, each the same on both sides)
force application     kept (px, pz, fx, fz lie in the sagittal plane)
gait clock            phase + pi: [sin, cos] negated (see below)
====================  =====================================================

The gait clock is an oscillator outside the robot, so the environment is
symmetric under the reflection combined with any fixed shift of the clock's
phase; which shift to pair with the reflection decides which gaits a
symmetric policy can make. A trot moves the diagonals FL+RR and FR+RL half
a period apart, so swapping left and right puts each leg on the other
diagonal: the mirrored trot is the same trot half a period later. With the
mirror phase -> phase + pi a trot is its own mirror image, as the policy's
gait exploration basis is (`rl.policy.GaitBasisHead`: its sin and cos parts
both flip sign, and its left and right columns swap). With phase -> phase a
symmetric policy would have to move left and right legs alike at mirror-
symmetric states (a pace or a bound), ruling the trot out. Applying the
mirror twice shifts the phase by 2 pi: the identity.

The mirror is a permutation with signs, out[..., i] = sign[i] * x[..., perm[i]],
built block by block from the layout's names; a block without a rule is an
error, not a silent pass-through.
"""

from __future__ import annotations

import numpy as np

from ..robot.design import LEG_SLOTS
from . import observation

JOINTS_PER_LEG = 2
"""Hip then knee of each leg, in protocol order FL, FR, RL, RR (`robot.design.LEG_SLOTS`)."""
MIRROR_SLOT = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}
"""The leg slot each slot's reading comes from in the mirror image."""


def _keep(size: int) -> tuple[np.ndarray, np.ndarray]:
    return np.arange(size), np.ones(size)


def _signs(*signs: float):
    def rule(size: int) -> tuple[np.ndarray, np.ndarray]:
        if size != len(signs):
            raise ValueError(f"symmetry: a block of {size} floats has a sign rule for {len(signs)}")
        return np.arange(size), np.asarray(signs, dtype=float)
    return rule


def _swap_legs(size: int) -> tuple[np.ndarray, np.ndarray]:
    if size != JOINTS_PER_LEG * len(LEG_SLOTS):
        raise ValueError(f"symmetry: a per-joint block has {size} floats, expected {JOINTS_PER_LEG * len(LEG_SLOTS)}")
    source = [LEG_SLOTS.index(MIRROR_SLOT[slot]) for slot in LEG_SLOTS]
    perm = np.array([JOINTS_PER_LEG * leg + j for leg in source for j in range(JOINTS_PER_LEG)])
    return perm, np.ones(size)


BLOCK_RULES = {
    "velocity_command": _signs(1.0, -1.0),
    "joint_angles": _swap_legs,
    "joint_velocities": _swap_legs,
    "gravity": _signs(1.0, -1.0, 1.0),
    "gyro": _signs(-1.0, 1.0, -1.0),
    "last_action": _swap_legs,
    "front_design": _keep,
    "rear_design": _keep,
    "force_application": _keep,
    "gait_clock": _signs(-1.0, -1.0),
}
"""Each observation block's mirror rule: block size -> (permutation within the block, signs)."""


def observation_layout(clock: bool) -> dict[str, slice]:
    """The observation's blocks by name (`observation.SLICES`, plus "gait_clock" when the clock is on)."""
    layout = dict(observation.SLICES)
    if clock:
        layout["gait_clock"] = slice(observation.OBS_SIZE, observation.OBS_SIZE + observation.CLOCK_SIZE)
    return layout


def mirror_vectors(layout: dict[str, slice], size: int) -> tuple[np.ndarray, np.ndarray]:
    """(perm [size] int, sign [size]) of the mirror of a vector laid out as `layout`; each index must lie in
    exactly one block and each block must have a rule in BLOCK_RULES (ValueError otherwise)."""
    perm, sign, covered = np.full(size, -1), np.zeros(size), np.zeros(size, int)
    for name, sl in layout.items():
        if name not in BLOCK_RULES:
            known = ", ".join(BLOCK_RULES)
            raise ValueError(f"symmetry: observation block {name!r} has no mirror rule; known: {known}")
        idx = np.arange(size)[sl]
        p, s = BLOCK_RULES[name](len(idx))
        perm[idx], sign[idx] = idx[p], s
        covered[idx] += 1
    if (covered != 1).any():
        raise ValueError(f"symmetry: observation indices {np.flatnonzero(covered != 1).tolist()} are covered by "
                         f"{sorted(set(covered[covered != 1].tolist()))} blocks, not exactly one")
    return perm, sign


def observation_mirror(obs_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) of the observation mirror for an observation of `obs_dim` floats (46, or 48 with the clock)."""
    sizes = {observation.observation_size(False): False, observation.observation_size(True): True}
    if obs_dim not in sizes:
        raise ValueError(f"symmetry: obs_dim = {obs_dim}; allowed: {', '.join(map(str, sizes))}")
    return mirror_vectors(observation_layout(sizes[obs_dim]), obs_dim)


def action_mirror() -> tuple[np.ndarray, np.ndarray]:
    """(perm [8], sign [8]) of the action mirror: joint targets, legs swapped like the joint angles."""
    return mirror_vectors({"last_action": slice(0, JOINTS_PER_LEG * len(LEG_SLOTS))},
                          JOINTS_PER_LEG * len(LEG_SLOTS))


def apply_mirror(x: np.ndarray, perm: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """The mirror image of x [..., size]: out[..., i] = sign[i] * x[..., perm[i]]."""
    return np.asarray(x)[..., perm] * sign


def mirror_observation(obs: np.ndarray) -> np.ndarray:
    """The mirror image of observations [..., 46 or 48]."""
    return apply_mirror(obs, *observation_mirror(np.shape(obs)[-1]))


def mirror_action(action: np.ndarray) -> np.ndarray:
    """The mirror image of actions (or joint-ordered arrays) [..., 8]."""
    return apply_mirror(action, *action_mirror())


def mirror_velocity_command(command: np.ndarray) -> np.ndarray:
    """The mirror image of velocity commands [..., 2] (vx, wz): wz negated."""
    return apply_mirror(command, *mirror_vectors({"velocity_command": slice(0, 2)}, 2))
