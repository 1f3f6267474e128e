"""The training loop: PPO with TorchRL (collectors, GAE, ClipPPOLoss) and the per-design force curriculum; resumable
runs.

A run folder holds `config.json`, `git.json` and `git.diff`, `versions.json`,
`log.csv` (one row per update; stored as `log.csv.gz` between runs once it
passes `logger.LOG_PACK_BYTES`), and `checkpoints/ckpt_<update>.pt` (last K
kept, written atomically). Each checkpoint carries the actor, critic,
optimiser, learning rate, reward normaliser, curriculum and RNG states and the
counters, so `--resume DIR` continues exactly.

Exact resume: at every checkpoint boundary the collector's environments are
rebuilt from a seed derived from (run seed, update) and reset, both in an
uninterrupted run and after a resume; collection after a boundary therefore
depends only on what the checkpoint holds.
"""

from __future__ import annotations

import math
import shutil
import signal
import time
from dataclasses import replace
from pathlib import Path

import torch
from tensordict import TensorDict

from ..config import TrainConfig, to_dict
from ..envs.curriculum import ForceCurriculum
from ..envs.leg_env import make_env
from ..robot.design import DESIGNS
from ..runinfo import write_run_info
from .checkpoint import (
    read_checkpoint,
    read_latest_intact_checkpoint,
    record_resume,
    refuse_existing_run,
    resume_config,
    save_checkpoint,
)
from .collectors import make_collector, push_curriculum
from .logger import CsvLogger, batch_statistics, pack_log, truncate_log, unpack_log
from .policy import actor_head, make_actor_critic
from .policy_file import load_actor_mean
from .ppo import ReturnNormalizer, adapt_lr, make_loss
from .symmetry import Mirror, augmented, mirror_loss, mirror_twins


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
        self.mirror = Mirror(actor_head(self.actor).mlp[0].in_features) if cfg.symmetry != "none" else None
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        self.lr, self.update, self.frames = cfg.lr, 0, 0
        self.normalizer = ReturnNormalizer(cfg.gamma, cfg.n_envs)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.log_rows_dropped = 0
        if resume:
            self.load_state(*read_latest_intact_checkpoint(self.run_dir))
            # Updates logged after the checkpoint (a kill between checkpoints) are redone: each once in the log.
            unpack_log(self.run_dir / "log.csv")
            self.log_rows_dropped = truncate_log(self.run_dir / "log.csv", self.update)
        else:
            self._start_run()

    def _start_run(self) -> None:
        """A new run: the warm-start actor (if any) loaded, the run folder and its run information written."""
        cfg = self.cfg
        if cfg.init_actor:
            load_actor_mean(self.actor, cfg.init_actor)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_run_info(self.run_dir, to_dict(cfg))
        if cfg.init_actor:
            shutil.copyfile(cfg.init_actor, self.run_dir / "init_actor.pt")  # the run describes itself

    # --- checkpoints
    def state(self) -> dict:
        """Everything an exact resume needs (`checkpoint.CHECKPOINT_KEYS`) and what a policy file reads."""
        obs_dim = actor_head(self.actor).mlp[0].in_features
        return {
            "update": self.update, "frames": self.frames, "lr": self.lr,
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "optimizer": self.optim.state_dict(), "reward_normalizer": self.normalizer.state_dict(),
            "curriculum": self.curriculum.state_dict(), "generator": self.gen.get_state(),
            "config": to_dict(self.cfg), "obs_dim": obs_dim, "act_dim": 8,
            "design_names": [d.name for d in DESIGNS],
        }

    def save(self) -> Path:
        """Write a checkpoint of the current state (atomically; the last keep_checkpoints kept); returns its path."""
        return save_checkpoint(self.ckpt_dir, self.update, self.state(), self.cfg.keep_checkpoints)

    def load(self, path: Path) -> None:
        """Take over the checkpoint in `path`."""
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
        """cfg.epochs passes of cfg.minibatches minibatches over the flat batch; returns the mean losses and KL.

        With cfg.symmetry other than 'none' each minibatch is followed by its rows' mirror twins (rl.symmetry),
        evaluated under the networks that collected the batch, before the first step; "loss_mirror" is logged.
        """
        cfg, n = self.cfg, flat.shape[0]
        size = n // cfg.minibatches
        twins = None if self.mirror is None else mirror_twins(flat, self.mirror, self.loss, self.actor, self.critic)
        sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "kl": 0.0, "entropy": 0.0}
        if twins is not None:
            sums["loss_mirror"] = 0.0
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, generator=self.gen)
            for k in range(cfg.minibatches):
                idx = perm[k * size:(k + 1) * size]
                losses, kl = self._step(flat[idx] if twins is None else augmented(flat, twins, idx))
                for key in ("loss_objective", "loss_critic", "loss_entropy", "loss_mirror"):
                    if key in sums:
                        sums[key] += float(losses[key].detach())
                sums["kl"] += kl
                sums["entropy"] += float(losses.get("entropy", torch.tensor(0.0)).detach())
                count += 1
        return {k: v / count for k, v in sums.items()}

    def _step(self, mb: TensorDict) -> tuple[TensorDict, float]:
        """One gradient step on the minibatch `mb` (the learning rate adapted to its KL); returns (losses, KL)."""
        cfg = self.cfg
        losses = self.loss(mb)
        if self.mirror is not None:
            losses["loss_mirror"] = mirror_loss(self.loss.last_loc(), self.mirror)
        kl = float(self.loss.last_kl(mb))
        if self.update < cfg.critic_warmup_updates:
            # A warm-started actor waits for a critic that knows its returns; lr and actor are held.
            total = losses["loss_critic"]
        else:
            total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            if cfg.symmetry == "augment+loss":
                total = total + cfg.mirror_loss_coef * losses["loss_mirror"]
            self.lr = adapt_lr(self.lr, kl, cfg)
            self._set_lr(self.lr)
        self.optim.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
        self.optim.step()
        return losses, kl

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
                row = self._update(iterator, collector, start)
                logger.write(row)
                bar.update(1)
                bar.set_postfix(fps=f"{row['fps']:.0f}", r_v=f"{row['r_v']:.2f}",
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
            pack_log(self.run_dir / "log.csv")
            collector.shutdown()
        if interrupt.requested and self.update < cfg.total_updates:
            raise KeyboardInterrupt(f"wrote {last} (update {self.update}); continue with "
                                    f"legrepurpose train --resume {self.run_dir}")
        return last

    def _update(self, iterator, collector, start: float) -> dict:
        """Collect one batch, run the PPO epochs on it and refresh the workers; returns the update's log row."""
        cfg = self.cfg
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
        return row


class _DeferredInterrupt:
    """Ctrl-C (SIGINT) during training asks the loop to stop after the update under way, with a checkpoint (as at
    the time limit), instead of raising inside collection or the PPO epochs, where the state is half updated. A
    second Ctrl-C raises KeyboardInterrupt at once (the previous checkpoint stays the newest). Only the main thread
    can take signals; elsewhere Ctrl-C keeps its usual effect."""

    def __init__(self):
        self.requested, self._previous = False, None

    def install(self) -> None:
        """Take over SIGINT (main thread only)."""
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt("stopped at once, inside an update; the newest checkpoint is the last one written")
        self.requested = True

    def uninstall(self) -> None:
        """Give SIGINT back to the handler it had before `install`."""
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def train(cfg: TrainConfig, run_dir, resume: bool = False, overrides: dict | None = None,
          progress: bool = True) -> Path:
    """Train (or resume) a run; returns its last checkpoint.

    On resume the run's own config.json is used; only RESUME_OVERRIDABLE fields
    given in `overrides`, and the floor model (`overrides["floor"]`), change (and are written back).
    """
    if resume:
        cfg, changed = resume_config(run_dir, overrides)
    trainer = Trainer(cfg, run_dir, resume=resume)
    if resume:  # written once the config is valid and a checkpoint has loaded, recorded from the update it holds
        record_resume(Path(run_dir), cfg, trainer.update, changed, trainer.log_rows_dropped)
    return trainer.run(progress=progress)
