"""Collectors for training: the local ones (`Collector`, `MultiSyncCollector`) and the Ray one, their
environments (resets drawn from the force curriculum), and the curriculum push to Ray workers."""

from __future__ import annotations

import functools
import multiprocessing
import signal

import torch
from torchrl.envs import Compose, EnvCreator, TransformedEnv

from ..config import EnvConfig, TrainConfig
from ..envs.curriculum import CurriculumTransform, ForceCurriculum
from ..envs.leg_env import make_env
from .exploration import GaitNoise, collection_policy


def make_training_env(curriculum: ForceCurriculum, num_robots: int, seed: int, env_config: EnvConfig,
                      gait_noise_steps: int = 0):
    """A LegEnv whose resets are drawn from the curriculum (and, with gait_noise_steps > 0, carrying gait noise)."""
    if multiprocessing.parent_process() is not None:
        # A collector worker: Ctrl-C in a terminal reaches the whole process group, but the trainer alone decides
        # how to stop (a checkpoint, then shutting the workers down); a worker that died first would leave no batch.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    env = make_env(num_robots, seed=seed, config=env_config)
    if gait_noise_steps <= 0:
        return TransformedEnv(env, CurriculumTransform(curriculum))
    return TransformedEnv(env, Compose(CurriculumTransform(curriculum), GaitNoise(gait_noise_steps)))


def make_collector(cfg: TrainConfig, curriculum: ForceCurriculum, actor):
    """`Collector` (num_workers 0), `MultiSyncCollector` (local) or the Ray collector (backend 'ray')."""
    from torchrl.collectors import Collector, MultiSyncCollector

    def factory(i):
        return functools.partial(make_training_env, curriculum, cfg.robots_per_worker, cfg.seed + 1000 * i,
                                 cfg.env, cfg.gait_noise_steps if cfg.gait_noise_std > 0 else 0)

    if cfg.gait_noise_std > 0:
        actor = collection_policy(actor)

    if cfg.backend == "ray":
        from torchrl.collectors.distributed import RayCollector

        # Each Ray worker holds its own copy of the curriculum; `push_curriculum` refreshes it every update.
        # (RayCollector stops at once with total_frames=-1: give it the run's whole budget.)
        return RayCollector([factory(i) for i in range(max(cfg.num_workers, 1))], actor,
                            frames_per_batch=cfg.frames_per_update,
                            total_frames=cfg.frames_per_update * cfg.total_updates,
                            num_collectors=max(cfg.num_workers, 1), sync=True,
                            ray_init_config={"include_dashboard": False, "log_to_driver": False},
                            remote_configs={"num_cpus": 1})
    if cfg.num_workers == 0:
        return Collector(factory(0)(), actor, frames_per_batch=cfg.frames_per_update, total_frames=-1,
                         auto_register_policy_transforms=False)
    # num_threads: left unset, MultiSyncCollector sets the trainer's torch threads to (cores - workers), which is
    # 1 on a 2-core machine, and the PPO epochs then ran on one thread while the idle workers wait.
    return MultiSyncCollector([EnvCreator(factory(i)) for i in range(cfg.num_workers)], actor,
                              frames_per_batch=cfg.frames_per_update, total_frames=-1, cat_results=0,
                              auto_register_policy_transforms=False, num_threads=cfg.trainer_threads)


def _set_worker_curriculum(collector, unlocked: torch.Tensor) -> None:
    """Runs inside a Ray collector actor: copy the trainer's unlocked mask into its env's curriculum."""
    transform = collector.env.transform
    for t in getattr(transform, "transforms", [transform]):
        if isinstance(t, CurriculumTransform):
            t.curriculum.unlocked_tensor.copy_(unlocked)


def push_curriculum(collector, curriculum: ForceCurriculum) -> None:
    """Send the trainer's unlocked mask to every Ray worker (local workers share its memory instead)."""
    import ray

    mask = curriculum.unlocked_tensor.clone()
    ray.get([a.__ray_call__.remote(_set_worker_curriculum, mask) for a in collector.remote_collectors])
