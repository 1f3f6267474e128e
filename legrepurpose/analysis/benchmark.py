"""Throughput measurements (robot control steps per second), each next to the bare physics floor in one run."""

from __future__ import annotations

import time

import numpy as np

from ..config import SimConfig
from ..robot.design import DESIGNS
from ..sim.bullet import new_client, pb
from ..sim.robot_group import N_JOINTS, RobotGroup
from ..tables import read_table

ROBOTS_PER_CLIENT = 16


def make_groups(n_robots: int, cfg: SimConfig = SimConfig()) -> list[RobotGroup]:
    """n robots over designs 0..14 in turn, at most ROBOTS_PER_CLIENT per BulletClient."""
    groups, start = [], 0
    while start < n_robots:
        k = min(ROBOTS_PER_CLIENT, n_robots - start)
        designs = [DESIGNS[(start + j) % len(DESIGNS)] for j in range(k)]
        groups.append(RobotGroup(new_client(), designs, cfg))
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
    """Full model and floor throughput for each robot count, with their ratio, measured back to back.

    Two floors: `floor_steps_per_s`, the same bodies stepped with constant torques and no Python work
    (robots then sag into other contact states, so it is only roughly the same physics), and
    `physics_only_steps_per_s`, robot steps per second of the time the full model itself spent inside
    stepSimulation (the same trajectories; its ratio is the physics share of the full step).
    """
    rng = np.random.default_rng(seed)
    out = {}
    for n in robot_counts:
        groups = make_groups(n)
        time_full_model(groups, 20, rng)  # warm-up: let the robots settle into contact
        for g in groups:
            g.physics_time_s = 0.0
        full = time_full_model(groups, steps, rng)
        physics_only = n * steps / sum(g.physics_time_s for g in groups)
        floor = time_physics_floor(groups, steps)
        out[f"robots_{n}"] = {"full_steps_per_s": full, "floor_steps_per_s": floor, "ratio": full / floor,
                              "physics_only_steps_per_s": physics_only, "physics_share": full / physics_only}
    return out


# ----- the TorchRL env and the training loop ------------------------------------------------------
def time_env_rollout(env, steps: int) -> float:
    """Robot control steps per second of `env.rollout` with uniform random actions (auto-resets, no early stop)."""
    n = env.batch_size.numel()
    env.rollout(10, break_when_any_done=False)  # warm-up
    t0 = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    return n * steps / (time.perf_counter() - t0)


def time_collector(collector, batches: int) -> float:
    """Frames (robot control steps) per second a collector delivers, over `batches` batches after a first one."""
    iterator = iter(collector)
    next(iterator)  # warm-up: workers started, robots in contact
    frames, t0 = 0, time.perf_counter()
    for _ in range(batches):
        frames += next(iterator).numel()
    return frames / (time.perf_counter() - t0)


def _disconnect(groups: list[RobotGroup]) -> None:
    for g in groups:
        g.c.disconnect()


def bench_env(n_robots: int = 64, steps: int = 200, workers: int = 2, rounds: int = 2) -> dict:
    """Env throughput next to the bare physics floor and the bare model, one process, then `workers` processes.

    One process: `make_env(n_robots)` through `env.rollout`, the same robots as
    RobotGroups stepped by the full model (no env) and by the physics floor,
    interleaved for `rounds` rounds, best of each kept (least disturbed by
    other load). Several: `ParallelEnv(workers, make_env(n_robots / workers))`
    (lockstep through pipes) and a `MultiSyncCollector` of as many workers
    with a random policy (each worker free-running within a batch, as in
    training), once each.
    """
    import functools

    from torchrl.collectors import MultiSyncCollector
    from torchrl.envs import ParallelEnv

    from ..envs.leg_env import make_env

    groups = make_groups(n_robots)
    rng = np.random.default_rng(0)
    time_full_model(groups, 20, rng)  # warm-up: let the robots settle into contact
    env = make_env(n_robots)
    best = {"floor": 0.0, "full": 0.0, "env": 0.0}
    for _ in range(rounds):
        best["floor"] = max(best["floor"], time_physics_floor(groups, steps))
        best["full"] = max(best["full"], time_full_model(groups, steps, rng))
        best["env"] = max(best["env"], time_env_rollout(env, steps))
    _disconnect(groups)
    _disconnect(env.groups)
    floor, full, serial = best["floor"], best["full"], best["env"]
    per_worker = n_robots // workers
    penv = ParallelEnv(workers, functools.partial(make_env, per_worker), mp_start_method="spawn")
    try:
        parallel = time_env_rollout(penv, steps)
    finally:
        penv.close()
    collector = MultiSyncCollector([functools.partial(make_env, per_worker)] * workers, None,
                                   frames_per_batch=n_robots * 50, total_frames=-1, cat_results=0)
    try:
        collected = time_collector(collector, max(steps // 50, 2))
    finally:
        collector.shutdown()
    return {
        "robots": n_robots, "workers": workers, "rounds": rounds,
        "floor_steps_per_s": floor, "full_model_steps_per_s": full, "env_steps_per_s": serial,
        "env_over_floor": serial / floor, "env_over_full_model": serial / full,
        "parallel_env_steps_per_s": parallel, "parallel_over_serial": parallel / serial,
        "parallel_over_floor": parallel / floor,
        "collector_steps_per_s": collected, "collector_over_serial": collected / serial,
        "collector_over_floor": collected / floor,
    }


def bench_train(updates: int = 6, **overrides) -> dict:
    """Training samples per second, end to end (`Trainer` updates) next to collection alone, in one run.

    The laptop preset shortened to `updates` updates (no checkpoint inside),
    in a temporary run folder. End to end is measured from the log's wall
    times after the first update (start-up excluded); collection alone is the
    same collector with the same actor, iterated without updates.
    """
    import tempfile
    from dataclasses import replace

    from ..config import laptop
    from ..envs.curriculum import ForceCurriculum
    from ..rl.collectors import make_collector
    from ..rl.runner import Trainer

    if updates < 2:
        raise ValueError(f"bench_train: updates = {updates} must be >= 2 (the first one is start-up)")
    cfg = replace(laptop(), total_updates=updates, checkpoint_every=10**6, **overrides)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, tmp)
        trainer.run(progress=False)
        rows = read_table(f"{tmp}/log.csv")
    t = [float(r["time_s"]) for r in rows]
    frames = [int(r["frames"]) for r in rows]
    end_to_end = (frames[-1] - frames[0]) / (t[-1] - t[0])
    collector = make_collector(cfg, ForceCurriculum(len(DESIGNS)), trainer.actor)
    try:
        collect = time_collector(collector, updates - 1)
    finally:
        collector.shutdown()
    return {
        "updates": updates, "frames_per_update": cfg.frames_per_update, "num_workers": cfg.num_workers,
        "robots_per_worker": cfg.robots_per_worker, "train_samples_per_s": end_to_end,
        "collect_samples_per_s": collect, "train_over_collect": end_to_end / collect,
        "update_share_of_time": 1.0 - end_to_end / collect,
    }


def bench_evaluate(trials: int = 8, robots: int = 32, seed: int = 0) -> dict:
    """Evaluation throughput: trial-seconds simulated per wall second (zero-action policy, one design's start
    cells, `trials` per cell, 2 s trials), next to the bare env rollout rate of the same batch."""
    import torch

    from ..config import EvalConfig
    from ..envs.leg_env import make_env
    from .evaluate import checkpoint_cells, design_trials, load_policy_fn

    torch.set_num_threads(1)
    cfg = EvalConfig(trials=trials, cells="start", batch_robots=robots, seed=seed)
    env = make_env(robots, seed=seed)
    cells = checkpoint_cells({}, "start", len(DESIGNS))[0]
    t0 = time.perf_counter()
    rows = design_trials(env, load_policy_fn("zero"), 0, cells, cfg)
    wall = time.perf_counter() - t0
    env.close()
    trial_seconds = len(rows) * cfg.seconds
    return {"trials": len(rows), "wall_s": wall, "trial_seconds_per_s": trial_seconds / wall,
            "robot_control_steps_per_s": trial_seconds / 0.01 / wall}
