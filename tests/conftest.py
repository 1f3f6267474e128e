"""Shared fixtures of the design, URDF and physics tests: fresh PyBullet clients and robot groups."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pybullet
import pytest
from pybullet_utils import bullet_client

from legrepurpose.config import SimConfig
from legrepurpose.robot.design import DESIGNS, Design
from legrepurpose.sim import laws
from legrepurpose.sim.robot_group import FOOT, HIP, RobotGroup

SYMMETRIC = {d.front.name: i for i, d in enumerate(DESIGNS) if d.front is d.rear}
"""Index of the design that carries one leg type at all four slots, by leg name (one per leg)."""

SUBSTEP = SimConfig(substeps=1)
"""One physics step per `RobotGroup.step`. The servo and spring laws run once per physics step in either
config, so the physics is the default one; but a load applied just before `step()` then acts on exactly one
physics step (PyBullet clears external forces after each stepSimulation), and states are sampled every 2 ms."""


def leg_values(group: RobotGroup, field: str) -> np.ndarray:
    """[n, 4] a Leg attribute (e.g. 'series_stiffness_n_per_m') of every robot's legs, FL FR RL RR, taken from
    the design data rather than from the group's own arrays, so that tests check the sim against the design."""
    return np.array([[getattr(leg, field) for leg in d.legs] for d in group.designs])


def design_values(group: RobotGroup, method: str) -> np.ndarray:
    """[n, ...] a Design method's result (e.g. 'nominal_joint_angles_rad') for every robot."""
    return np.array([getattr(d, method)() for d in group.designs])


def new_client() -> bullet_client.BulletClient:
    """A fresh headless PyBullet world."""
    return bullet_client.BulletClient(pybullet.DIRECT)


@pytest.fixture
def client():
    """A fresh DIRECT BulletClient per test, disconnected afterwards."""
    c = new_client()
    yield c
    c.disconnect()


def make_group(client, designs: list[Design] | list[int], cfg: SimConfig = SimConfig(), reset: bool = True):
    """A RobotGroup of `designs` (Design objects or indices into DESIGNS), reset to standing unless told not."""
    designs = [DESIGNS[d] if isinstance(d, (int, np.integer)) else d for d in designs]
    group = RobotGroup(client, designs, cfg)
    if reset:
        group.reset(np.arange(group.n))
    return group


def hold_in_air(group: RobotGroup, height_m: float = 0.5, gravity: bool = False) -> None:
    """Lift every robot of the group `height_m` above its floor, level, and weld its body to the world.

    The legs stay free; gravity is switched off unless asked for, so that the
    only loads are the ones a test applies.
    """
    if not gravity:
        group.c.setGravity(0, 0, 0)
    for i, b in enumerate(group.bodies):
        pos = (group.origins[i] + [0.0, 0.0, height_m]).tolist()
        group.c.resetBasePositionAndOrientation(b, pos, [0, 0, 0, 1])
        cid = group.c.createConstraint(b, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos)
        group.c.changeConstraint(cid, maxForce=1e4)


def foot_load(force_n: np.ndarray) -> Callable[[RobotGroup], None]:
    """A `before` hook for `run` that pushes each foot along its leg with force_n [n, 4] (N, + = towards the hip).

    The force acts at the foot's centre of mass, along the slider axis. Needs a group with the SUBSTEP config.
    """

    def apply(group: RobotGroup) -> None:
        assert group.cfg.substeps == 1, "a load re-applied per step() needs one physics step per control step"
        for i, b in enumerate(group.bodies):
            for leg, j in enumerate(FOOT):
                if force_n[i, leg] == 0.0:
                    continue
                pos, orn = group.c.getLinkState(b, int(j))[:2]
                axis = np.array(group.c.getMatrixFromQuaternion(orn)).reshape(3, 3)[:, 2]
                group.c.applyExternalForce(b, int(j), (force_n[i, leg] * axis).tolist(), pos, pybullet.WORLD_FRAME)

    return apply


def run(group: RobotGroup, steps: int, record: Callable[[RobotGroup], np.ndarray] | None = None,
        before: Callable[[RobotGroup], None] | None = None) -> np.ndarray | None:
    """Step the group `steps` control steps, calling `before(group)` ahead of each step.

    Returns `record(group)` after every step, stacked along a new first axis, if `record` is given.
    """
    out = []
    for _ in range(steps):
        if before is not None:
            before(group)
        group.step()
        if record is not None:
            out.append(np.array(record(group), copy=True))
    return np.stack(out) if record is not None else None


def foot_depth_m(group) -> np.ndarray:
    """[n, 4] depth (m, < 0 above) of each foot's collision shape below the floor, from the state last read:
    geometry alone, independent of Bullet's contacts and of the foot plates. The shape's centre is foot_radius_m
    above the foot point along the thigh; for a capsule (across the foot, along the body's y) each end sphere is
    measured against the plane of the floor triangle under it and the deeper end counts."""
    feet = group.feet_world()
    rot = laws.quat_to_matrix(np.array([q for _, q in group._poses]))  # [n, 3, 3] body to world
    hip = group.joint_pos[:, HIP]
    up = np.einsum("nij,nkj->nki", rot, np.stack([-np.sin(hip), np.zeros_like(hip), np.cos(hip)], -1))
    radius = np.array([d.body.foot_radius_m for d in group.designs])[:, None, None]
    half = np.array([d.body.foot_half_length_m for d in group.designs])[:, None, None]
    across = rot[:, None, :, 1]
    ids = np.repeat(np.arange(group.n), 4)
    depth = np.full((group.n, 4), -np.inf)
    for side in (1.0, -1.0):
        end = (feet + radius * up + side * half * across).reshape(-1, 3)
        z, grad = group.floor.planes(ids, end[:, :2])
        n_z = 1.0 / np.sqrt(1.0 + (grad**2).sum(1))
        depth = np.maximum(depth, (radius.ravel()[ids] - (end[:, 2] - z) * n_z).reshape(group.n, 4))
    return depth


def write_small_checkpoint(path, update: int = 4, clock_hz: float = 6.0, unlock_extra: int = 3, seed: int = 0,
                           action_bound: float | None = None):
    """Write a training checkpoint of the trainer's layout (actor, curriculum, config, sizes) without training:
    a freshly initialised actor (seeded) for the observation the gait clock implies, and a curriculum with the
    start cells plus `unlock_extra` more cells of design 1 unlocked; its env config holds `action_bound` unless
    None (as configs written before the field). Returns the path."""
    import torch

    from legrepurpose.envs.curriculum import ForceCurriculum
    from legrepurpose.rl.policy import make_actor
    from legrepurpose.task.observation import observation_size

    obs_dim = observation_size(clock_hz > 0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        actor = make_actor(obs_dim, 8)
        with torch.no_grad():  # a mean that is not near zero, so that equal actions mean equal weights
            for prm in actor.parameters():
                prm.add_(0.05 * torch.randn_like(prm))
    cur = ForceCurriculum(len(DESIGNS))
    locked = np.argwhere(~cur.unlocked[1])[:unlock_extra]
    for cell in locked:
        cur.unlocked[1][tuple(cell)] = True
    state = {"update": update, "frames": 1000 * update, "lr": 1e-4, "actor": actor.state_dict(),
             "critic": {}, "optimizer": {}, "curriculum": cur.state_dict(),
             "config": {"env": {"gait_clock_hz": clock_hz, "sim": {"floor": "box"},
                                **({} if action_bound is None else {"action_bound": action_bound})}},
             "obs_dim": obs_dim,
             "act_dim": 8, "design_names": [d.name for d in DESIGNS]}
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)
    return path


def fresh_train(cfg, run_dir, **kwargs):
    """`train` from a fixed global torch seed: the Trainer draws its initial weights from torch's global RNG
    (see test_two_trainers_with_the_same_seed_start_from_the_same_weights)."""
    import torch

    from legrepurpose.rl.runner import train

    torch.manual_seed(0)
    return train(cfg, run_dir, progress=False, **kwargs)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> tuple:
    """The smoke preset, checkpointing every update and keeping 2, run once in a temporary run folder."""
    import dataclasses

    from legrepurpose.config import smoke

    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    cfg = dataclasses.replace(smoke(), checkpoint_every=1, keep_checkpoints=2)
    fresh_train(cfg, run_dir)
    return run_dir, cfg


