"""The shared, design-conditioned actor-critic (paper II-B.1): MLP 512-256-128, ELU.

Sizes come from the env's specs. The actor is a Gaussian over the 8 actions
with a learned, state-independent standard deviation; the env clips actions
to [-1, 1]. The critic is a separate MLP of the same hidden sizes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from .observation import observation_size

HIDDEN = (512, 256, 128)
INIT_LOG_STD = 0.0
"""Initial exploration: std 1 in action units (0.5 rad), the study's (its actor's log-std starts at 0).

The servos (about 9 Hz bandwidth) low-pass the 100 Hz target noise, so the
joints move far less than the targets; our first two laptop runs started at
std 0.3 and never explored a gait (results/training_runs/)."""


class GaussianHead(nn.Module):
    """Maps observations to (loc, scale) with a learned state-independent log-std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN):
        super().__init__()
        self.mlp = MLP(in_features=obs_dim, out_features=act_dim, num_cells=list(hidden), activation_class=nn.ELU)
        self.log_std = nn.Parameter(torch.full((act_dim,), INIT_LOG_STD))
        with torch.no_grad():
            # Small initial actions: the robot starts near its nominal pose.
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            last.weight.mul_(0.01)
            last.bias.zero_()

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mlp(obs)
        scale = self.log_std.clamp(-5.0, 1.0).exp().expand_as(loc)
        return loc, scale


def spec_sizes(env) -> tuple[int, int]:
    """(observation size, action size) read from an env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.full_action_spec[env.action_key].shape[-1]
    return int(obs_dim), int(act_dim)


def make_actor(obs_dim: int, act_dim: int, action_spec=None) -> ProbabilisticActor:
    """The stochastic actor: writes "loc", "scale", "action" and its log-probability."""
    head = TensorDictModule(GaussianHead(obs_dim, act_dim), in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        head, in_keys=["loc", "scale"], out_keys=["action"], spec=action_spec,
        distribution_class=IndependentNormal, return_log_prob=True,
    )


def make_critic(obs_dim: int) -> ValueOperator:
    """The state-value network."""
    mlp = MLP(in_features=obs_dim, out_features=1, num_cells=list(HIDDEN), activation_class=nn.ELU)
    return ValueOperator(mlp, in_keys=["observation"])


def make_actor_critic(env) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sized from the env's specs (no size typed twice)."""
    obs_dim, act_dim = spec_sizes(env)
    return make_actor(obs_dim, act_dim, env.full_action_spec[env.action_key]), make_critic(obs_dim)


class DeterministicPolicy:
    """numpy in, numpy out: the actor's mean action, clipped to [-1, 1] (deployment and evaluation).

    `gait_clock_hz` is the observation contract the policy was trained with
    (0: the study's 46 floats; else the gait clock is appended): whoever
    builds its observations (evaluation env, host controller) reads it here.
    """

    def __init__(self, head: GaussianHead, gait_clock_hz: float = 0.0):
        self.head = head.eval()
        self.gait_clock_hz = float(gait_clock_hz)
        self.obs_dim = head.mlp[0].in_features

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        loc, _ = self.head(torch.as_tensor(np.asarray(obs, np.float32)))
        return loc.clamp(-1.0, 1.0).numpy().astype(np.float64)


def load_policy(path: str | Path) -> DeterministicPolicy:
    """Load a training checkpoint (or a bare actor file) as a deterministic policy."""
    state = torch.load(Path(path), map_location="cpu", weights_only=False)
    obs_dim, act_dim = state["obs_dim"], state["act_dim"]
    head = GaussianHead(obs_dim, act_dim)
    prefix = "module.0.module."
    actor_state = state["actor"]
    head_state = {k[len(prefix):]: v for k, v in actor_state.items() if k.startswith(prefix)}
    head.load_state_dict(head_state)
    clock_hz = state.get("config", {}).get("env", {}).get("gait_clock_hz", 0.0)
    if obs_dim != observation_size(clock_hz > 0):
        raise ValueError(f"policy {path}: obs_dim {obs_dim} does not match its gait_clock_hz {clock_hz} "
                         f"(expected {observation_size(clock_hz > 0)})")
    return DeterministicPolicy(head, clock_hz)


def gait_clock_hz(policy) -> float:
    """The gait clock frequency a policy callable expects in its observation (0 for 'zero' and plain callables)."""
    return float(getattr(policy, "gait_clock_hz", 0.0))
