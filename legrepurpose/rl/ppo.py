"""PPO's pieces: the clipped loss that also gives the minibatch's exact KL, GAE, the KL rule of the learning rate,
and the running reward normalisation."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torch.distributions import LowRankMultivariateNormal, kl_divergence
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from ..config import TrainConfig


def make_loss(cfg: TrainConfig, actor, critic):
    """ClipPPOLoss with value clipping, and GAE over the critic."""
    loss = KLClipPPOLoss(actor, critic, clip_epsilon=cfg.clip_epsilon, entropy_coeff=cfg.entropy_coef,
                       critic_coeff=cfg.value_coef, loss_critic_type="l2", normalize_advantage=True,
                       clip_value=cfg.value_clip)
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=critic, average_gae=False)
    return loss, gae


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
        """The running statistics (what a checkpoint keeps)."""
        return {"ret": self.ret.copy(), "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, s: dict) -> None:
        """Take over statistics written by `state_dict`."""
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

    def last_loc(self) -> torch.Tensor:
        """The mean action of the last forward pass's distribution (with its gradient; the mirror loss reads it)."""
        dist = self._last_dist
        return dist.loc if isinstance(dist, LowRankMultivariateNormal) else dist.base_dist.loc

    def last_kl(self, mb: TensorDict) -> torch.Tensor:
        """The KL for `mb`, the minibatch of the last forward pass (no gradient). It must be the trainer's own
        minibatch: the forward pass wrote the current "loc" and "scale" into its own shallow copy of it."""
        dist, self._last_dist = self._last_dist, None
        with torch.no_grad():
            if isinstance(dist, LowRankMultivariateNormal):
                return _kl_to(mb, (dist.loc, dist.cov_factor, dist.cov_diag))
            return _kl_to(mb, (dist.base_dist.loc, dist.base_dist.scale))
