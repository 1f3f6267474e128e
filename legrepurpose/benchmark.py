"""Throughput measurements (robot control steps per second), each next to the bare physics floor in one run."""

from __future__ import annotations

import time

import numpy as np
import pybullet as pb

from .design import DESIGNS
from .sim import N_JOINTS, RobotGroup, SimConfig

ROBOTS_PER_CLIENT = 16


def make_groups(n_robots: int, cfg: SimConfig = SimConfig()) -> list[RobotGroup]:
    """n robots over designs 0..14 in turn, at most ROBOTS_PER_CLIENT per BulletClient."""
    from pybullet_utils import bullet_client

    groups, start = [], 0
    while start < n_robots:
        k = min(ROBOTS_PER_CLIENT, n_robots - start)
        designs = [DESIGNS[(start + j) % len(DESIGNS)] for j in range(k)]
        groups.append(RobotGroup(bullet_client.BulletClient(pb.DIRECT), designs, cfg))
        start += k
    for g in groups:
        g.reset(np.arange(g.n))
    return groups


def time_full_model(groups: list[RobotGroup], steps: int, rng: np.random.Generator) -> float:
    """Robot control steps per second of the full model with random targets around the nominal pose."""
    n = sum(g.n for g in groups)
    t0 = time.perf_counter()
    for _ in range(steps):
        for g in groups:
            g.set_targets(g.nominal + 0.2 * rng.uniform(-1, 1, (g.n, N_JOINTS)))
            g.step()
    return n * steps / (time.perf_counter() - t0)


def time_physics_floor(groups: list[RobotGroup], steps: int) -> float:
    """Robot control steps per second of the same bodies stepped with constant torques, no Python work per substep.

    Each substep still re-applies the (constant) joint torques, since PyBullet
    clears them after every stepSimulation; nothing is read back.
    """
    n = sum(g.n for g in groups)
    joints = list(range(N_JOINTS))
    efforts = [[g._substep_forces()[i].tolist() for i in range(g.n)] for g in groups]
    t0 = time.perf_counter()
    for _ in range(steps):
        for g, eff in zip(groups, efforts):
            for _ in range(g.cfg.substeps):
                for b, e in zip(g.bodies, eff):
                    g.c.setJointMotorControlArray(b, joints, pb.TORQUE_CONTROL, forces=e)
                g.c.stepSimulation()
    return n * steps / (time.perf_counter() - t0)


def bench_sim(robot_counts=(1, 16, 64), steps: int = 200, seed: int = 0) -> dict:
    """Full model and floor throughput for each robot count, with their ratio, measured back to back."""
    rng = np.random.default_rng(seed)
    out = {}
    for n in robot_counts:
        groups = make_groups(n)
        time_full_model(groups, 20, rng)  # warm-up: let the robots settle into contact
        full = time_full_model(groups, steps, rng)
        floor = time_physics_floor(groups, steps)
        full2 = time_full_model(groups, steps, rng)
        full = 0.5 * (full + full2)
        out[f"robots_{n}"] = {"full_steps_per_s": full, "floor_steps_per_s": floor, "ratio": full / floor}
    return out
