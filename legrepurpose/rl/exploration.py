"""Gait exploration: action noise along trot patterns held for a while, not only white noise.

Why: with the study's white Gaussian noise at 100 Hz the servos (about 9 Hz
bandwidth) average a target perturbation away before it moves a leg, so no
sampled episode ever walks and PPO settles on standing (our laptop runs,
`results/training_runs/`); noise drawn independently per joint, even periodic,
mostly makes robots stumble. Here the exploration part of the action is

    eps = F(obs) alpha + sigma_w xi,   F = trot_basis(clock) diag(sigma_b)  [8, 4],

with alpha ~ N(0, I_4) drawn per robot at each reset and every
`resample_steps` steps (`GaitNoise`, a TorchRL transform on the training env)
and xi white. The four basis patterns are a forward and a backward trot of the
left legs and of the right legs at the gait clock's phase
(`rl.policy.GaitBasisHead`), so each draw is a random open-loop trot, turning
when the two sides differ, which does move robots (tests/unit/envs/test_env.py). Given
the observation the action is the low-rank Gaussian N(loc, F F^T +
diag(sigma_w^2)), exactly what PPO's ratio, entropy and KL use (as in
generalised state-dependent exploration, Raffin et al., 2021). The sigmas are
learned; the mean action is an unconstrained MLP, and evaluation and
deployment use it alone.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import LowRankMultivariateNormal
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from .policy import GAIT_BASIS, GaitBasisHead, actor_head

NOISE_KEY = "gait_noise"
"""[n, GAIT_BASIS] float32: each robot's current alpha."""


class GaitNoise(Transform):
    """Keeps per robot a standard-normal alpha [GAIT_BASIS], redrawn at each reset and every
    `resample_steps` steps, and writes it under "gait_noise" into every reset and step output.

    Draws come from the base env's seeded generator (so `env.set_seed` makes them reproducible, which
    exact resume needs), else from the transform's own.
    """

    def __init__(self, resample_steps: int, seed: int | None = None) -> None:
        super().__init__(in_keys=[], out_keys=[NOISE_KEY])
        if resample_steps < 1:
            raise ValueError(f"gait noise: resample_steps = {resample_steps} must be at least 1")
        self.resample_steps = resample_steps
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
            self._noise[mask] = self._generator().standard_normal((k, GAIT_BASIS))
            self._age[mask] = 0

    def _as_tensor(self, like: TensorDictBase) -> torch.Tensor:
        value = torch.as_tensor(self._noise, dtype=torch.float32, device=like.device)
        return value.reshape(*like.batch_size, GAIT_BASIS)

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        tensordict = super()._reset_env_preprocess(tensordict)
        n = int(np.prod(self.parent.batch_size))
        mask = None if tensordict is None else tensordict.get("_reset", None)
        mask = np.ones(n, bool) if mask is None else mask.reshape(n, -1).any(-1).cpu().numpy()
        if self._noise is None or len(self._noise) != n:
            self._noise, self._age = np.zeros((n, GAIT_BASIS)), np.zeros(n, np.int64)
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
        observation_spec[NOISE_KEY] = Unbounded(shape=(*batch, GAIT_BASIS), dtype=torch.float32,
                                                device=observation_spec.device)
        return observation_spec


class GaitExplorer(nn.Module):
    """The collection-time actor: (obs, alpha) -> loc, cov_factor, cov_diag, action, log-prob, where
    action = loc + cov_factor alpha + sqrt(cov_diag) xi.

    It shares `head`'s parameters, so PPO's actor (which re-evaluates the same low-rank Gaussian) and
    the collectors' copies stay in step through the usual weight updates.
    """

    def __init__(self, head: GaitBasisHead) -> None:
        super().__init__()
        self.head = head

    def forward(self, obs: torch.Tensor, alpha: torch.Tensor):
        loc, factor, diag = self.head(obs)
        action = loc + (factor @ alpha[..., None]).squeeze(-1) + diag.sqrt() * torch.randn_like(loc)
        log_prob = LowRankMultivariateNormal(loc, factor, diag).log_prob(action)
        return loc, factor, diag, action, log_prob


def collection_policy(actor) -> TensorDictModule:
    """The module collectors run for a gait-noise actor (one built with gait_noise_std > 0)."""
    head = actor_head(actor)
    if not isinstance(head, GaitBasisHead):
        raise ValueError("collection_policy: the actor has no gait noise (gait_noise_std = 0)")
    return TensorDictModule(GaitExplorer(head), in_keys=["observation", NOISE_KEY],
                            out_keys=["loc", "cov_factor", "cov_diag", "action", "action_log_prob"])
