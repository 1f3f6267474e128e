"""PPO with TorchRL (collectors, GAE, ClipPPOLoss) and the per-design force curriculum; resumable runs.

A run folder holds `config.json`, `git.txt` and `git.diff`, `versions.json`,
`log.csv` (one row per update), and `checkpoints/ckpt_<update>.pt` (last K
kept, written atomically). Each checkpoint carries the actor, critic,
optimiser, learning rate, reward normaliser, curriculum and RNG states and the
counters, so `--resume DIR` continues exactly.

Exact resume: at every checkpoint boundary the collector's environments are
rebuilt from a seed derived from (run seed, update) and reset, both in an
uninterrupted run and after a resume; collection after a boundary therefore
depends only on what the checkpoint holds.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import multiprocessing
import os
import pickle
import shutil
import signal
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torch.distributions import LowRankMultivariateNormal, kl_divergence
from torchrl.envs import Compose, EnvCreator, TransformedEnv
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from . import task
from .curriculum import CurriculumTransform, ForceCurriculum
from .design import DESIGNS
from .env import EnvConfig, make_env
from .exploration import GaitNoise, collection_policy
from .policy import PolicyFileError, head_state_dict, is_deployable, make_actor_critic, read_policy_file
from .runinfo import git_state, write_run_info
from .sim import SimConfig
from .train_config import (  # noqa: F401  (re-exported: the configs are part of this module's API)
    PRESETS,
    RESUME_OVERRIDABLE,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    laptop,
    paper,
    smoke,
)


# ----- building blocks ---------------------------------------------------------------------------
def make_training_env(curriculum: ForceCurriculum, num_robots: int, seed: int, env_config: EnvConfig,
                      robots_per_client: int, gait_noise_steps: int = 0):
    """A LegEnv whose resets are drawn from the curriculum (and, with gait_noise_steps > 0, carrying gait noise)."""
    if multiprocessing.parent_process() is not None:
        # A collector worker: Ctrl-C in a terminal reaches the whole process group, but the trainer alone decides
        # how to stop (a checkpoint, then shutting the workers down); a worker that died first would leave no batch.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    cfg = replace(env_config, robots_per_client=robots_per_client)
    env = make_env(num_robots, seed=seed, config=cfg)
    if gait_noise_steps <= 0:
        return TransformedEnv(env, CurriculumTransform(curriculum))
    return TransformedEnv(env, Compose(CurriculumTransform(curriculum), GaitNoise(gait_noise_steps)))


def make_collector(cfg: TrainConfig, curriculum: ForceCurriculum, actor):
    """`Collector` (num_workers 0), `MultiSyncCollector` (local) or the Ray collector (backend 'ray')."""
    from torchrl.collectors import Collector, MultiSyncCollector

    def factory(i):
        return functools.partial(make_training_env, curriculum, cfg.robots_per_worker, cfg.seed + 1000 * i,
                                 cfg.env, cfg.robots_per_client, cfg.gait_noise_steps if cfg.gait_noise_std > 0 else 0)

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


def make_loss(cfg: TrainConfig, actor, critic):
    """ClipPPOLoss with value clipping, and GAE over the critic."""
    loss = KLClipPPOLoss(actor, critic, clip_epsilon=cfg.clip_epsilon, entropy_coeff=cfg.entropy_coef,
                       critic_coeff=cfg.value_coef, loss_critic_type="l2", normalize_advantage=True,
                       clip_value=cfg.value_clip)
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=critic, average_gae=False)
    return loss, gae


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


class ReturnNormalizer:
    """Running reward normalisation: rewards divided by the running std of the discounted return."""

    def __init__(self, gamma: float, n_envs: int):
        self.gamma, self.ret = gamma, np.zeros(n_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Normalise rewards [n_envs, T] (done [n_envs, T] ends a return); updates the statistics."""
        returns = np.empty_like(reward)
        for t in range(reward.shape[1]):
            self.ret = self.ret * self.gamma + reward[:, t]
            returns[:, t] = self.ret
            self.ret = np.where(done[:, t], 0.0, self.ret)
        batch_mean, batch_var, n = returns.mean(), returns.var(), returns.size
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total
        return reward / np.sqrt(self.var + 1e-8)

    def state_dict(self) -> dict:
        return {"ret": self.ret.copy(), "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, s: dict) -> None:
        self.ret, self.mean, self.var, self.count = s["ret"].copy(), s["mean"], s["var"], s["count"]


def adapt_lr(lr: float, kl: float, cfg: TrainConfig) -> float:
    """KL-adaptive learning rate: / factor above 2 x target, x factor below target / 2, bounded."""
    if kl > 2.0 * cfg.kl_target:
        lr = lr / cfg.lr_factor
    elif 0.0 < kl < 0.5 * cfg.kl_target:
        lr = lr * cfg.lr_factor
    return float(min(max(lr, cfg.lr_min), cfg.lr_max))


def gaussian_kl(loc0, scale0, loc1, scale1) -> torch.Tensor:
    """Mean KL(old || new) of diagonal Gaussians, summed over action dimensions."""
    kl = torch.log(scale1 / scale0) + (scale0**2 + (loc0 - loc1) ** 2) / (2.0 * scale1**2) - 0.5
    return kl.sum(-1).mean()


def _kl_to(mb: TensorDict, new: tuple) -> torch.Tensor:
    """Mean KL(collection-time policy in mb || the policy with parameters `new`): (loc, scale) for the diagonal
    head, (loc, cov_factor, cov_diag) for the gait-noise head."""
    if len(new) == 2:
        return gaussian_kl(mb["loc"], mb["scale"], *new)
    old = LowRankMultivariateNormal(mb["loc"], mb["cov_factor"], mb["cov_diag"])
    return kl_divergence(old, LowRankMultivariateNormal(*new)).mean()


class KLClipPPOLoss(ClipPPOLoss):
    """ClipPPOLoss that also gives the exact KL(collection-time policy || current policy) of the minibatch it just
    scored, from the distribution its own forward pass built: the KL rule of the learning rate then needs no
    second actor pass (about a tenth of an update). The state lives on the loss, which stays in the trainer; a
    hook on the actor would travel to the collector workers with it."""

    def _log_weight(self, tensordict, adv_shape):
        out = super()._log_weight(tensordict, adv_shape)
        self._last_dist = out[1]
        return out

    def last_kl(self, mb: TensorDict) -> torch.Tensor:
        """The KL for `mb`, the minibatch of the last forward pass (no gradient). It must be the trainer's own
        minibatch: the forward pass wrote the current "loc" and "scale" into its own shallow copy of it."""
        dist, self._last_dist = self._last_dist, None
        with torch.no_grad():
            if isinstance(dist, LowRankMultivariateNormal):
                return _kl_to(mb, (dist.loc, dist.cov_factor, dist.cov_diag))
            return _kl_to(mb, (dist.base_dist.loc, dist.base_dist.scale))


# ----- the trainer -------------------------------------------------------------------------------
class Trainer:
    """Owns the networks, optimiser, curriculum and run folder; `run()` trains until done."""

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, resume: bool = False):
        torch.set_num_threads(cfg.trainer_threads)
        self.cfg, self.run_dir = cfg.validate(), Path(run_dir)
        self.ckpt_dir = self.run_dir / "checkpoints"
        if not resume:
            refuse_existing_run(self.run_dir)
        self.curriculum = ForceCurriculum(len(DESIGNS))
        probe = make_env(1, config=replace(cfg.env, robots_per_client=1))
        with torch.random.fork_rng(devices=[]):
            # The initial weights come from the run's seed, not from whatever ran before in this process.
            torch.manual_seed(cfg.seed)
            self.actor, self.critic = make_actor_critic(probe, cfg.gait_noise_std, math.log(cfg.init_std),
                                                        cfg.gait_noise_min)
        probe.close()
        self.loss, self.gae = make_loss(cfg, self.actor, self.critic)
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        self.lr, self.update, self.frames = cfg.lr, 0, 0
        self.normalizer = ReturnNormalizer(cfg.gamma, cfg.n_envs)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.log_rows_dropped = 0
        if resume:
            self.load_state(*read_latest_intact_checkpoint(self.run_dir))
            # Updates logged after the checkpoint (a kill between checkpoints) are redone: each once in the log.
            self.log_rows_dropped = truncate_log(self.run_dir / "log.csv", self.update)
        else:
            if cfg.init_actor:
                load_actor_mean(self.actor, cfg.init_actor)
            self.run_dir.mkdir(parents=True, exist_ok=True)
            write_run_info(self.run_dir, config_to_dict(cfg))
            if cfg.init_actor:
                shutil.copyfile(cfg.init_actor, self.run_dir / "init_actor.pt")  # the run describes itself

    # --- checkpoints
    def state(self) -> dict:
        obs_dim = self.actor.module[0].module.mlp[0].in_features
        return {
            "update": self.update, "frames": self.frames, "lr": self.lr,
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "optimizer": self.optim.state_dict(), "reward_normalizer": self.normalizer.state_dict(),
            "curriculum": self.curriculum.state_dict(), "generator": self.gen.get_state(),
            "config": config_to_dict(self.cfg), "obs_dim": obs_dim, "act_dim": 8,
            "design_names": [d.name for d in DESIGNS],
        }

    def save(self) -> Path:
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        path = self.ckpt_dir / f"ckpt_{self.update:07d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        torch.save(self.state(), tmp)
        os.replace(tmp, path)
        for old in sorted(self.ckpt_dir.glob("ckpt_*.pt"))[: -self.cfg.keep_checkpoints]:
            old.unlink()
        return path

    def load(self, path: Path) -> None:
        self.load_state(path, read_checkpoint(path))

    def load_state(self, path: Path, s: dict) -> None:
        """Take over a checkpoint's state `s` (read from `path`, which errors name)."""
        try:
            self.actor.load_state_dict(s["actor"])
            self.critic.load_state_dict(s["critic"])
        except RuntimeError as e:
            detail = " ".join(str(e).split())[:300]
            raise ValueError(f"checkpoint {path} does not fit this run's networks: {detail}") from None
        self.optim.load_state_dict(s["optimizer"])
        self.update, self.frames, self.lr = s["update"], s["frames"], s["lr"]
        self._set_lr(self.lr)
        self.normalizer.load_state_dict(s["reward_normalizer"])
        self.curriculum.load_state_dict(s["curriculum"])
        self.gen.set_state(s["generator"])

    def _set_lr(self, lr: float) -> None:
        for group in self.optim.param_groups:
            group["lr"] = lr

    # --- one update
    def _prepare(self, batch: TensorDict) -> tuple[TensorDict, dict]:
        """Curriculum update, logging statistics, reward normalisation and GAE on a [n_envs, T] batch."""
        stats = batch_statistics(batch)
        stats["episodes"] = self.curriculum.update_from_batch(batch)
        reward = batch["next", "reward"].squeeze(-1).numpy().astype(float)
        done = batch["next", "done"].squeeze(-1).numpy()
        norm = self.normalizer(reward, done)
        batch["next", "reward"] = torch.as_tensor(norm, dtype=torch.float32).unsqueeze(-1)
        with torch.no_grad():
            self.gae(batch)
        return batch.reshape(-1), stats

    def _ppo_epochs(self, flat: TensorDict) -> dict:
        cfg, n = self.cfg, flat.shape[0]
        size = n // cfg.minibatches
        sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "kl": 0.0, "entropy": 0.0}
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, generator=self.gen)
            for k in range(cfg.minibatches):
                mb = flat[perm[k * size:(k + 1) * size]]
                losses = self.loss(mb)
                kl = float(self.loss.last_kl(mb))
                if self.update < cfg.critic_warmup_updates:
                    # A warm-started actor waits for a critic that knows its returns; lr and actor are held.
                    total = losses["loss_critic"]
                else:
                    total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                    self.lr = adapt_lr(self.lr, kl, cfg)
                    self._set_lr(self.lr)
                self.optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                self.optim.step()
                for key in ("loss_objective", "loss_critic", "loss_entropy"):
                    sums[key] += float(losses[key].detach())
                sums["kl"] += kl
                sums["entropy"] += float(losses.get("entropy", torch.tensor(0.0)).detach())
                count += 1
        return {k: v / count for k, v in sums.items()}

    def _boundary(self, collector) -> None:
        """Rebuild and reset all envs from a seed derived from (run seed, update): the exact-resume point."""
        collector.set_seed(self.cfg.seed * 1_000_003 + self.update)
        if self.cfg.backend == "ray":
            # RayCollector has no reset(): exact resume holds for the local backends only.
            push_curriculum(collector, self.curriculum)
            return
        collector.reset()

    # --- the loop
    def run(self, progress: bool = True) -> Path:
        """Train until total_updates (or max_minutes); returns the last checkpoint."""
        from tqdm import tqdm

        cfg = self.cfg
        collector = make_collector(cfg, self.curriculum, self.actor)
        logger = CsvLogger(self.run_dir / "log.csv")
        start, last = time.time(), None
        bar = tqdm(total=cfg.total_updates, initial=self.update, disable=not progress, unit="upd",
                   dynamic_ncols=True)
        interrupt = _DeferredInterrupt()
        try:
            interrupt.install()
            if cfg.backend == "ray":
                collector.update_policy_weights_()
            self._boundary(collector)
            iterator = iter(collector)
            while self.update < cfg.total_updates:
                t0 = time.time()
                batch = next(iterator)
                t_collect = time.time() - t0
                flat, stats = self._prepare(batch)
                losses = self._ppo_epochs(flat)
                if cfg.num_workers > 0 or cfg.backend == "ray":
                    collector.update_policy_weights_()
                if cfg.backend == "ray":
                    push_curriculum(collector, self.curriculum)
                self.update += 1
                self.frames += flat.shape[0]
                dt = time.time() - t0
                row = {"update": self.update, "frames": self.frames, "time_s": time.time() - start,
                       "fps": flat.shape[0] / dt, "collect_fps": flat.shape[0] / max(t_collect, 1e-9),
                       "lr": self.lr, **losses, **stats}
                row.update({f"unlocked_{i}": int(u) for i, u in enumerate(self.curriculum.n_unlocked())})
                logger.write(row)
                bar.update(1)
                bar.set_postfix(fps=f"{row['fps']:.0f}", r_v=f"{stats['r_v']:.2f}",
                                cells=int(self.curriculum.n_unlocked().sum()))
                timed_out = cfg.max_minutes > 0 and time.time() - start > 60 * cfg.max_minutes
                stop = timed_out or interrupt.requested
                if self.update % cfg.checkpoint_every == 0 or stop or self.update >= cfg.total_updates:
                    last = self.save()
                    if stop:
                        break
                    if self.update < cfg.total_updates and self.update % cfg.checkpoint_every == 0:
                        self._boundary(collector)
        finally:
            interrupt.uninstall()
            bar.close()
            logger.close()
            collector.shutdown()
        if interrupt.requested and self.update < cfg.total_updates:
            raise KeyboardInterrupt(f"wrote {last} (update {self.update}); continue with "
                                    f"legrepurpose train --resume {self.run_dir}")
        return last


class _DeferredInterrupt:
    """Ctrl-C (SIGINT) during training asks the loop to stop after the update under way, with a checkpoint (as at
    the time limit), instead of raising inside collection or the PPO epochs, where the state is half updated. A
    second Ctrl-C raises KeyboardInterrupt at once (the previous checkpoint stays the newest). Only the main thread
    can take signals; elsewhere Ctrl-C keeps its usual effect."""

    def __init__(self):
        self.requested, self._previous = False, None

    def install(self) -> None:
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt("stopped at once, inside an update; the newest checkpoint is the last one written")
        self.requested = True

    def uninstall(self) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def batch_statistics(batch: TensorDict) -> dict:
    """Per-update means of each reward term, of r_v, and of finished episodes' mean r_v."""
    nxt = batch["next"]
    out = {f"rew_{k}": float(nxt["reward_terms", k].mean()) for k in task.REWARD_WEIGHTS}
    out["r_v"] = out["rew_r_v"]
    out["reward"] = float(nxt["reward"].mean())
    done = nxt["done"].squeeze(-1)
    out["episode_rv_mean"] = float(nxt["episode_rv_mean"].squeeze(-1)[done].mean()) if done.any() else float("nan")
    out["terminated_frac"] = float(nxt["terminated"].float().mean())
    return out


class CsvLogger:
    """Appends one row per update to a CSV file (header from the first row), flushed every row.

    Also writes TensorBoard scalars under `tensorboard/` beside it when the
    tensorboard package is installed.
    """

    def __init__(self, path: Path):
        self.path, self.file, self.writer = path, None, None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(path.parent / "tensorboard"))
        except ImportError:  # tensorboard is optional
            self.tb = None

    def write(self, row: dict) -> None:
        if self.tb is not None:
            for key, value in row.items():
                if key != "update" and isinstance(value, (int, float)):
                    self.tb.add_scalar(key, value, row["update"])
        if self.writer is None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            self.file = open(self.path, "a", newline="")
            self.writer = csv.DictWriter(self.file, fieldnames=list(row), extrasaction="ignore")
            if new:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        if self.file:
            self.file.close()
        if self.tb is not None:
            self.tb.close()


def load_actor_mean(actor, path: str | Path) -> None:
    """Copy the mean network (head.mlp) of the actor saved in `path` (a `warmstart` actor file, a training
    checkpoint or a deployable policy, read by `policy.read_policy_file`) into `actor`; its noise parameters stay
    as configured. Sizes must match."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"train config: field 'init_actor' = '{path}' is not a file")
    try:
        _, state = read_policy_file(path)
    except PolicyFileError as e:
        raise ValueError(f"train config: field 'init_actor': {e}") from None
    head_state = state["actor_head"] if is_deployable(state) else head_state_dict(state["actor"])
    mean = {k: v for k, v in head_state.items() if k.startswith("mlp.")}
    head = actor.module[0].module
    want = head.mlp[0].in_features
    if state.get("obs_dim") != want:
        raise ValueError(f"train config: field 'init_actor' = '{path}' has obs_dim {state.get('obs_dim')}; this run's "
                         f"observation has {want} floats (check --gait-clock-hz)")
    missing, unexpected = head.load_state_dict(mean, strict=False)
    if unexpected or any(k.startswith("mlp.") for k in missing):
        raise ValueError(f"init_actor '{path}': mean network does not match (missing {missing}, extra {unexpected})")


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The newest checkpoint of a run folder."""
    ckpts = sorted((Path(run_dir) / "checkpoints").glob("ckpt_*.pt"))
    if not ckpts:
        raise FileNotFoundError(f"no checkpoint under {Path(run_dir) / 'checkpoints'}")
    return ckpts[-1]


class UnreadableCheckpoint(ValueError):
    """A checkpoint file that torch cannot read (truncated, damaged, not a torch file) or that lacks what a
    training checkpoint holds; the message names the file."""


CHECKPOINT_KEYS = ("update", "frames", "lr", "actor", "critic", "optimizer", "reward_normalizer", "curriculum",
                   "generator")
"""What a training checkpoint must hold for an exact resume (`Trainer.state`)."""


def _torch_load(path: Path):
    """torch.load on the CPU; UnreadableCheckpoint naming `path` for a file torch cannot read."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except (PermissionError, FileNotFoundError, IsADirectoryError):
        raise  # the file is there or not, readable or not: not a damaged checkpoint
    except (RuntimeError, OSError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, TypeError,
            AttributeError, ImportError, IndexError, KeyError) as e:  # torch's reader fails on a cut file with EINVAL
        detail = " ".join(str(e).split())[:160]
        raise UnreadableCheckpoint(f"{path} is not a readable checkpoint (truncated, damaged or not a torch file: "
                                   f"{type(e).__name__}: {detail})") from None


def read_checkpoint(path: str | Path) -> dict:
    """A training checkpoint's state; UnreadableCheckpoint naming the file if it is unreadable or incomplete."""
    path = Path(path)
    state = _torch_load(path)
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(state, dict) or k not in state]
    if missing:
        raise UnreadableCheckpoint(f"{path} is not a training checkpoint (missing {', '.join(missing)})")
    return state


UNREADABLE_SUFFIX = ".unreadable"
"""An unreadable checkpoint a resume skipped is renamed to ckpt_<update>.pt.unreadable: kept, but no longer the
newest checkpoint, nor counted among the kept ones."""


def read_latest_intact_checkpoint(run_dir: str | Path) -> tuple[Path, dict]:
    """(path, state) of the newest checkpoint of a run that reads whole.

    Newer ones that do not read are set aside (UNREADABLE_SUFFIX) and named in one line on stderr. With no
    checkpoint: FileNotFoundError; with none that reads: ValueError naming them (nothing is renamed then).
    """
    ckpts = sorted((Path(run_dir) / "checkpoints").glob("ckpt_*.pt"))
    if not ckpts:
        raise FileNotFoundError(f"no checkpoint under {Path(run_dir) / 'checkpoints'} to resume from")
    bad = []
    for path in reversed(ckpts):
        try:
            state = read_checkpoint(path)
        except UnreadableCheckpoint:
            bad.append(path)
            continue
        for b in bad:
            os.replace(b, b.with_name(b.name + UNREADABLE_SUFFIX))
        if bad:
            print(f"legrepurpose train: warning: {', '.join(b.name for b in bad)} in {path.parent} does not read "
                  f"(truncated or damaged; kept as *{UNREADABLE_SUFFIX}); resuming from the newest intact checkpoint, "
                  f"{path.name} (update {state['update']})", file=sys.stderr)
        return path, state
    raise ValueError(f"no intact checkpoint under {ckpts[0].parent}: {', '.join(b.name for b in bad)} do not read "
                     "(truncated or damaged)")


def refuse_existing_run(run_dir: Path) -> None:
    """ValueError unless `run_dir` can start a new run: a new run in a folder with another run's checkpoints or log
    would mix the two (config overwritten, old checkpoints kept, log.csv restarted). A folder with only the run
    information of a start that never logged an update may be started over."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"train: --run-dir {run_dir} is a file; a folder is expected")
    ckpts = sorted((run_dir / "checkpoints").glob("ckpt_*.pt"))
    if ckpts:
        raise ValueError(f"train: --run-dir {run_dir} already holds a run (checkpoints up to {ckpts[-1].name}); "
                         f"continue it with --resume {run_dir}, or choose a new --run-dir")
    log = run_dir / "log.csv"
    if log.is_file() and log.stat().st_size > 0:
        raise ValueError(f"train: --run-dir {run_dir} already holds a run (log.csv, no checkpoint yet); delete it "
                         "or choose a new --run-dir")


def truncate_log(path: Path, update: int) -> int:
    """Drop the rows of log.csv logged after `update` (the checkpoint a resume starts from: those updates are
    redone) and a last row cut short by a kill; returns how many rows went. Kept rows stay byte for byte; the file
    is replaced atomically."""
    if not path.is_file():
        return 0
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return 0
    header = next(csv.reader([lines[0]]))
    if "update" not in header:
        raise ValueError(f"{path}: no 'update' column; not a training log")
    col, keep = header.index("update"), [lines[0]]
    for line in lines[1:]:
        fields = next(csv.reader([line]), [])
        whole = line.endswith("\n") and len(fields) == len(header) and fields[col].strip().isdigit()
        if whole and int(fields[col]) <= update:
            keep.append(line)
    dropped = len(lines) - len(keep)
    if dropped:
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            f.write("".join(keep))
        os.replace(tmp, path)
    return dropped




def _record_resume(run_dir: Path, update: int, changed: dict, log_rows_dropped: int = 0) -> None:
    """Append one line to the run's `resumes.jsonl`: the update it resumes from, when, each field the resume
    changed as [before, after], and the code's git commit (git.json is the run's start). config.json holds only
    the latest values, so this is how a run that changed `entropy_coef` or `steps_per_update` part way still
    describes itself."""
    git = git_state()
    line = {"from_update": update, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "changed": changed,
            "git_commit": git["commit"], "git_dirty": git["dirty"]}
    if log_rows_dropped:
        line["log_rows_dropped"] = log_rows_dropped  # rows logged after the checkpoint, redone from it
    with open(run_dir / "resumes.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")


def train(cfg: TrainConfig, run_dir, resume: bool = False, overrides: dict | None = None,
          progress: bool = True) -> Path:
    """Train (or resume) a run; returns its last checkpoint.

    On resume the run's own config.json is used; only RESUME_OVERRIDABLE fields
    given in `overrides`, and the floor model (`overrides["floor"]`), change (and are written back).
    """
    if resume:
        saved = json.loads((Path(run_dir) / "config.json").read_text())
        allowed = {k: v for k, v in (overrides or {}).items() if k in RESUME_OVERRIDABLE}
        before = config_from_dict(saved)
        cfg = replace(before, **allowed)
        changed = {k: [getattr(before, k), v] for k, v in allowed.items() if getattr(before, k) != v}
        floor = (overrides or {}).get("floor")
        if floor is not None and floor != before.env.sim.floor:
            # Another floor model from here on, with the contact settings it is built for.
            sim = replace(before.env.sim, floor=floor, **SimConfig.FLOOR_CONTACTS[floor])
            cfg = replace(cfg, env=replace(cfg.env, sim=sim))
            keys = ("floor", *SimConfig.FLOOR_CONTACTS[floor])
            changed["env.sim"] = [{k: getattr(before.env.sim, k) for k in keys}, {k: getattr(sim, k) for k in keys}]
    trainer = Trainer(cfg, run_dir, resume=resume)
    if resume:  # written once the config is valid and a checkpoint has loaded, recorded from the update it holds
        (Path(run_dir) / "config.json").write_text(json.dumps(config_to_dict(cfg), indent=2) + "\n")
        _record_resume(Path(run_dir), trainer.update, changed, trainer.log_rows_dropped)
    return trainer.run(progress=progress)
