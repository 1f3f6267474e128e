"""Gait exploration: action noise that is a random periodic pattern held for a while, not white noise.

Why: with the study's white Gaussian noise at 100 Hz the servos (about 9 Hz
bandwidth) average a target perturbation away before it moves a leg, so no
sampled episode ever walks, and PPO settles on standing (our laptop runs 2-5,
`results/training_runs/`). This is generalised state-dependent exploration
(gSDE, Raffin et al., 2021) with the gait clock as its features: the
exploration part of the action is

    eps_i = sum_j f_j(obs) sigma_ji W_ji,   f = [sin phase, cos phase, 1],

with W ~ N(0, 1) [3, 8] drawn per robot at each reset and every
`resample_steps` steps (`GaitNoise`, a TorchRL transform on the training env),
on top of a white part sigma_w xi_t. Each draw is a random periodic pattern
at the clock's frequency (per joint a random amplitude and phase, and a random
posture offset): a random open-loop gait, which does move robots (an open-loop
trot walks at 0.1-0.5 m/s, tests/test_env.py). Given the observation the
action is Gaussian with variance sigma_w^2 + sum_j f_j^2 sigma_ji^2
(`policy.GaussianHead`), which is what PPO's ratio, entropy and KL use, as in
gSDE. The sigmas are learned; evaluation and deployment use the mean action.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Normal
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from .policy import GAIT_FEATURES, GaussianHead

NOISE_KEY = "gait_noise"
"""[n, GAIT_FEATURES, act_dim] float32: each robot's current W."""


class GaitNoise(Transform):
    """Keeps per robot a standard-normal W [GAIT_FEATURES, act_dim], redrawn at each reset and every
    `resample_steps` steps, and writes it under "gait_noise" into every reset and step output.

    Draws come from the base env's seeded generator (so `env.set_seed` makes them reproducible, which
    exact resume needs), else from the transform's own.
    """

    def __init__(self, act_dim: int, resample_steps: int, seed: int | None = None) -> None:
        super().__init__(in_keys=[], out_keys=[NOISE_KEY])
        if resample_steps < 1:
            raise ValueError(f"gait noise: resample_steps = {resample_steps} must be at least 1")
        self.act_dim, self.resample_steps = act_dim, resample_steps
        self.rng = np.random.default_rng(seed)
        self._noise: np.ndarray | None = None
        self._age: np.ndarray | None = None

    def _generator(self) -> np.random.Generator:
        parent = self.parent
        base = getattr(parent, "base_env", None) if parent is not None else None
        rng = getattr(base, "rng", None)
        return rng if isinstance(rng, np.random.Generator) else self.rng

    def _draw(self, mask: np.ndarray) -> None:
        k = int(mask.sum())
        if k:
            self._noise[mask] = self._generator().standard_normal((k, GAIT_FEATURES, self.act_dim))
            self._age[mask] = 0

    def _as_tensor(self, like: TensorDictBase) -> torch.Tensor:
        value = torch.as_tensor(self._noise, dtype=torch.float32, device=like.device)
        return value.reshape(*like.batch_size, GAIT_FEATURES, self.act_dim)

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        tensordict = super()._reset_env_preprocess(tensordict)
        n = int(np.prod(self.parent.batch_size))
        mask = None if tensordict is None else tensordict.get("_reset", None)
        mask = np.ones(n, bool) if mask is None else mask.reshape(n, -1).any(-1).cpu().numpy()
        if self._noise is None or len(self._noise) != n:
            self._noise, self._age = np.zeros((n, GAIT_FEATURES, self.act_dim)), np.zeros(n, np.int64)
            mask = np.ones(n, bool)
        self._draw(mask)
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.set(NOISE_KEY, self._as_tensor(tensordict_reset))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._age += 1
        self._draw(self._age >= self.resample_steps)
        next_tensordict.set(NOISE_KEY, self._as_tensor(next_tensordict))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        observation_spec[NOISE_KEY] = Unbounded(shape=(*batch, GAIT_FEATURES, self.act_dim), dtype=torch.float32,
                                                device=observation_spec.device)
        return observation_spec


class GaitExplorer(nn.Module):
    """The collection-time actor: (obs, W) -> loc, scale, action = loc + sigma_w xi + gait noise, log-prob.

    It shares `head`'s parameters, so PPO's actor (which re-evaluates the same Gaussian) and the
    collectors' copies stay in step through the usual weight updates.
    """

    def __init__(self, head: GaussianHead) -> None:
        super().__init__()
        self.head = head

    def forward(self, obs: torch.Tensor, noise: torch.Tensor):
        loc, scale = self.head(obs)
        action = loc + self.head.white_std() * torch.randn_like(loc) + self.head.gait_noise(obs, noise)
        log_prob = Normal(loc, scale).log_prob(action).sum(-1)
        return loc, scale, action, log_prob


def collection_policy(actor) -> TensorDictModule:
    """The module collectors run for a gait-noise actor (its head must have gait sigmas)."""
    head = actor.module[0].module
    if not head.gait:
        raise ValueError("collection_policy: the actor has no gait noise (gait_noise_std = 0)")
    return TensorDictModule(GaitExplorer(head), in_keys=["observation", NOISE_KEY],
                            out_keys=["loc", "scale", "action", "action_log_prob"])
