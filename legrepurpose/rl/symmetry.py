"""Left-right symmetry in PPO: the mirror (`task.symmetry`) on torch tensors, the mirror twin of a batch, and the
mirror loss on the actor's mean.

Augmentation (as rsl_rl's `symmetry_cfg` with `use_data_augmentation`):
every minibatch is the sampled rows followed by their mirror twins, which
carry the mirrored observation and action and the same advantage and value
target (returns are properties of the mirrored trajectory too). The twins'
behaviour-policy quantities, the distribution parameters and the
log-probability of the mirrored action and the critic's value at the
mirrored observation, are evaluated once per update, before its first
gradient step, when the networks are still the ones that collected the batch
(`mirror_twins`); rsl_rl instead repeats the sampled row's log-probability,
which is right only for a policy that is already symmetric. The mirror loss
(`use_mirror_loss`) is the mean squared difference between the actor's mean
at a mirrored observation and the mirror of its (detached) mean at the
original one.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from ..task import symmetry


class Mirror:
    """The observation and action mirrors of `task.symmetry` as torch index and sign tensors."""

    def __init__(self, obs_dim: int):
        perm, sign = symmetry.observation_mirror(obs_dim)
        self.obs_perm, self.obs_sign = torch.as_tensor(perm), torch.as_tensor(sign, dtype=torch.float32)
        perm, sign = symmetry.action_mirror()
        self.act_perm, self.act_sign = torch.as_tensor(perm), torch.as_tensor(sign, dtype=torch.float32)

    def observation(self, obs: torch.Tensor) -> torch.Tensor:
        """The mirror image of observations [..., obs_dim]."""
        return obs[..., self.obs_perm] * self.obs_sign

    def action(self, action: torch.Tensor) -> torch.Tensor:
        """The mirror image of actions [..., 8]."""
        return action[..., self.act_perm] * self.act_sign


def loss_keys(loss, actor) -> list:
    """The keys of a batch that the PPO loss reads: observation, action and its log-probability, advantage,
    value target, the critic's value and the actor's distribution parameters."""
    k = loss.tensor_keys
    return ["observation", k.action, k.sample_log_prob, k.advantage, k.value_target, k.value,
            *actor.module[0].out_keys]


@torch.no_grad()
def mirror_twins(flat: TensorDict, mirror: Mirror, loss, actor, critic) -> TensorDict:
    """[N] the mirror twin of each row of the flat batch (only the loss's keys): mirrored observation and action,
    the same advantage and value target, and the current actor's distribution parameters and log-probability of
    the mirrored action and the current critic's value, at the mirrored observation."""
    k = loss.tensor_keys
    twins = flat.select(*loss_keys(loss, actor)).clone()
    twins["observation"] = mirror.observation(flat["observation"])
    twins[k.action] = mirror.action(flat[k.action])
    probe = TensorDict({"observation": twins["observation"]}, batch_size=twins.batch_size)
    dist = actor.get_dist(probe)  # writes the head's outputs (loc, scale, ...) into probe
    for key in actor.module[0].out_keys:
        twins[key] = probe[key]
    twins[k.sample_log_prob] = dist.log_prob(twins[k.action]).reshape(flat[k.sample_log_prob].shape)
    twins[k.value] = critic(probe.select("observation"))[k.value]
    return twins


def augmented(flat: TensorDict, twins: TensorDict, idx: torch.Tensor) -> TensorDict:
    """[2 len(idx)] the rows idx of the flat batch followed by their mirror twins (pairs i and i + len(idx))."""
    return torch.cat([flat.select(*twins.keys(True, True))[idx], twins[idx]], 0)


def mirror_loss(loc: torch.Tensor, mirror: Mirror) -> torch.Tensor:
    """Mean squared asymmetry of the actor's mean over an augmented minibatch `loc` [2 m, 8] (rows m.. the twins
    of rows ..m): the twins' means against the mirror of the originals' (held fixed)."""
    half = loc.shape[0] // 2
    return ((loc[half:] - mirror.action(loc[:half]).detach()) ** 2).mean()
