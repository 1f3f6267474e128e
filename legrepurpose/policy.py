"""The shared, design-conditioned actor-critic (paper II-B.1): MLP 512-256-128, ELU.

Sizes come from the env's specs. The actor is a Gaussian over the 8 actions
with a learned, state-independent standard deviation; the env clips actions
to [-1, 1]. The critic is a separate MLP of the same hidden sizes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from .observation import CLOCK_SIZE, OBS_SIZE, observation_size

HIDDEN = (512, 256, 128)
INIT_LOG_STD = 0.0
"""Initial exploration: std 1 in action units (0.5 rad), the study's (its actor's log-std starts at 0).

The servos (about 9 Hz bandwidth) low-pass the 100 Hz target noise, so the
joints move far less than the targets; our first two laptop runs started at
std 0.3 and never explored a gait (results/training_runs/)."""


GAIT_FEATURES = 3
"""Features of the gait noise (exploration module): sin and cos of the gait clock, and 1."""


class GaussianHead(nn.Module):
    """Maps observations to (loc, scale) with a learned state-independent log-std.

    With `gait_noise_std` > 0 (needs the gait clock in the observation) the
    head also holds learned log-sigmas [GAIT_FEATURES, act_dim] of the gait
    noise (`exploration`), and its scale is the state-dependent
    sqrt(sigma_w^2 + sum_j f_j^2 sigma_ji^2), f = [sin, cos, 1].
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN, gait_noise_std: float = 0.0,
                 init_log_std: float = INIT_LOG_STD):
        super().__init__()
        self.mlp = MLP(in_features=obs_dim, out_features=act_dim, num_cells=list(hidden), activation_class=nn.ELU)
        self.log_std = nn.Parameter(torch.full((act_dim,), init_log_std))
        self.gait = gait_noise_std > 0
        if self.gait:
            if obs_dim != observation_size(clock=True):
                raise ValueError(f"gait noise needs the gait clock in the observation ({observation_size(True)} "
                                 f"floats); got obs_dim {obs_dim}")
            self.log_std_gait = nn.Parameter(torch.full((GAIT_FEATURES, act_dim), math.log(gait_noise_std)))
        with torch.no_grad():
            # Small initial actions: the robot starts near its nominal pose.
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            last.weight.mul_(0.01)
            last.bias.zero_()

    def white_std(self) -> torch.Tensor:
        """[act_dim] std of the white (per-step) part of the noise."""
        return self.log_std.clamp(-5.0, 1.0).exp()

    def gait_std(self) -> torch.Tensor:
        """[GAIT_FEATURES, act_dim] sigmas of the gait noise."""
        return self.log_std_gait.clamp(-5.0, 1.0).exp()

    @staticmethod
    def gait_features(obs: torch.Tensor) -> torch.Tensor:
        """[..., GAIT_FEATURES]: the clock block of the observation, and 1."""
        clock = obs[..., OBS_SIZE:OBS_SIZE + CLOCK_SIZE]
        return torch.cat([clock, torch.ones_like(clock[..., :1])], -1)

    def gait_noise(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """[..., act_dim] gait part of the noise for standard-normal draws w [..., GAIT_FEATURES, act_dim]."""
        return (self.gait_features(obs)[..., :, None] * self.gait_std() * w).sum(-2)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mlp(obs)
        if not self.gait:
            return loc, self.white_std().expand_as(loc)
        var = self.white_std() ** 2 + self.gait_features(obs) ** 2 @ self.gait_std() ** 2
        return loc, var.sqrt()


def spec_sizes(env) -> tuple[int, int]:
    """(observation size, action size) read from an env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.full_action_spec[env.action_key].shape[-1]
    return int(obs_dim), int(act_dim)


def make_actor(obs_dim: int, act_dim: int, action_spec=None, gait_noise_std: float = 0.0,
               init_log_std: float = INIT_LOG_STD) -> ProbabilisticActor:
    """The stochastic actor: writes "loc", "scale", "action" and its log-probability."""
    head = TensorDictModule(GaussianHead(obs_dim, act_dim, gait_noise_std=gait_noise_std, init_log_std=init_log_std),
                            in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        head, in_keys=["loc", "scale"], out_keys=["action"], spec=action_spec,
        distribution_class=IndependentNormal, return_log_prob=True,
    )


def make_critic(obs_dim: int) -> ValueOperator:
    """The state-value network."""
    mlp = MLP(in_features=obs_dim, out_features=1, num_cells=list(HIDDEN), activation_class=nn.ELU)
    return ValueOperator(mlp, in_keys=["observation"])


def make_actor_critic(env, gait_noise_std: float = 0.0,
                      init_log_std: float = INIT_LOG_STD) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sized from the env's specs (no size typed twice)."""
    obs_dim, act_dim = spec_sizes(env)
    actor = make_actor(obs_dim, act_dim, env.full_action_spec[env.action_key], gait_noise_std, init_log_std)
    return actor, make_critic(obs_dim)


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
    prefix = "module.0.module."
    actor_state = state["actor"]
    head_state = {k[len(prefix):]: v for k, v in actor_state.items() if k.startswith(prefix)}
    # The gait sigmas only shape exploration; the mean action does not use them.
    head = GaussianHead(obs_dim, act_dim, gait_noise_std=1.0 if "log_std_gait" in head_state else 0.0)
    head.load_state_dict(head_state)
    clock_hz = state.get("config", {}).get("env", {}).get("gait_clock_hz", 0.0)
    if obs_dim != observation_size(clock_hz > 0):
        raise ValueError(f"policy {path}: obs_dim {obs_dim} does not match its gait_clock_hz {clock_hz} "
                         f"(expected {observation_size(clock_hz > 0)})")
    return DeterministicPolicy(head, clock_hz)


def gait_clock_hz(policy) -> float:
    """The gait clock frequency a policy callable expects in its observation (0 for 'zero' and plain callables)."""
    return float(getattr(policy, "gait_clock_hz", 0.0))
