"""The shared, design-conditioned actor-critic (paper II-B.1): MLP 512-256-128, ELU.

Sizes come from the env's specs. The actor is a Gaussian over the 8 actions
with a learned, state-independent standard deviation; the env clips actions
to [-b, b] (`EnvConfig.action_bound`, 1 by default). The critic is a separate MLP of the same hidden sizes.
`actor_head` is the one way to the actor's network (its `GaussianHead`);
`DeterministicPolicy` runs the head's mean action. Policy files are read and
written by `rl.policy_file`; `rl.resolve.resolve_policy` turns a policy
argument ('zero', 'random', 'shipped' or a file) into a callable.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import LowRankMultivariateNormal
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from ..task.observation import CLOCK_SIZE, OBS_SIZE, observation_size

HIDDEN = (512, 256, 128)
INIT_LOG_STD = 0.0
"""Initial exploration: std 1 in action units (0.5 rad), the study's (its actor's log-std starts at 0).

The servos (about 9 Hz bandwidth) low-pass the 100 Hz target noise, so the
joints move far less than the targets; our first two laptop runs started at
std 0.3 and never explored a gait (results/training_runs/)."""


class GaussianHead(nn.Module):
    """Maps observations to (loc, scale) with a learned state-independent log-std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN, init_log_std: float = INIT_LOG_STD):
        super().__init__()
        self.mlp = MLP(in_features=obs_dim, out_features=act_dim, num_cells=list(hidden), activation_class=nn.ELU)
        self.log_std = nn.Parameter(torch.full((act_dim,), init_log_std))
        with torch.no_grad():
            # Small initial actions: the robot starts near its nominal pose.
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            last.weight.mul_(0.01)
            last.bias.zero_()

    def white_std(self) -> torch.Tensor:
        """[act_dim] std of the per-step (white) noise."""
        return self.log_std.clamp(-5.0, 1.0).exp()

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(loc [..., act_dim], scale [..., act_dim])."""
        loc = self.mlp(obs)
        return loc, self.white_std().expand_as(loc)


GAIT_BASIS = 4
"""Gait exploration patterns: a forward and a backward trot of the left legs, the same of the right legs."""
TROT_SIGN = np.array([1.0, -1.0, -1.0, 1.0])
"""Per leg (FL, FR, RL, RR): the diagonal pairs FL+RR and FR+RL swing half a period apart."""
KNEE_TO_HIP = 0.8
"""Knee amplitude relative to the hip's in a basis pattern (the open-loop trot of tests/unit/envs/test_env.py)."""


def _trot_matrices() -> tuple[torch.Tensor, torch.Tensor]:
    """(S, C), each [8, GAIT_BASIS]: a basis pattern is sin(phase) S + cos(phase) C.

    Column 2 side + d (side 0 left, 1 right; d 0 forward, 1 backward) moves
    that side's two legs: hip = g sin(phase), knee = +-KNEE_TO_HIP g cos(phase)
    with g the leg's trot sign; the knee leading the hip by a quarter period
    walks forward, lagging walks backward.
    """
    sin_part, cos_part = np.zeros((8, GAIT_BASIS)), np.zeros((8, GAIT_BASIS))
    for leg, g in enumerate(TROT_SIGN):
        side = 0 if leg in (0, 2) else 1
        for d, lead in enumerate((1.0, -1.0)):
            col = 2 * side + d
            sin_part[2 * leg, col] = g
            cos_part[2 * leg + 1, col] = lead * KNEE_TO_HIP * g
    return torch.as_tensor(sin_part, dtype=torch.float32), torch.as_tensor(cos_part, dtype=torch.float32)


class GaitBasisHead(GaussianHead):
    """A Gaussian head whose covariance adds a low-rank gait part (exploration module).

    Given the observation the action is N(loc, F F^T + diag(sigma_w^2)) with
    F = trot_basis(clock) diag(sigma_b) [8, GAIT_BASIS]: the same mean as
    GaussianHead, plus exploration along four trot patterns at the gait
    clock's phase, each with a learned sigma. Needs the gait clock.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN, init_log_std: float = INIT_LOG_STD,
                 gait_noise_std: float = 0.5, gait_noise_min: float = 0.0):
        if obs_dim != observation_size(clock=True) or act_dim != 8:
            raise ValueError(f"gait noise needs the gait clock in the observation ({observation_size(True)} floats) "
                             f"and 8 actions; got obs_dim {obs_dim}, act_dim {act_dim}")
        super().__init__(obs_dim, act_dim, hidden, init_log_std)
        self.log_std_gait = nn.Parameter(torch.full((GAIT_BASIS,), math.log(gait_noise_std)))
        # An optional floor keeps the gait exploration alive while the mean learns (the mean alone is deployed).
        self.min_log_gait = math.log(gait_noise_min) if gait_noise_min > 0 else -5.0
        sin_part, cos_part = _trot_matrices()
        self.register_buffer("sin_part", sin_part, persistent=False)
        self.register_buffer("cos_part", cos_part, persistent=False)

    def gait_std(self) -> torch.Tensor:
        """[GAIT_BASIS] sigma of each basis pattern's amplitude."""
        return self.log_std_gait.clamp(self.min_log_gait, 1.0).exp()

    def trot_basis(self, obs: torch.Tensor) -> torch.Tensor:
        """[..., 8, GAIT_BASIS] the basis patterns at the phase the observation's clock block shows."""
        clock = obs[..., OBS_SIZE:OBS_SIZE + CLOCK_SIZE]
        return clock[..., 0, None, None] * self.sin_part + clock[..., 1, None, None] * self.cos_part

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loc [..., 8], cov_factor [..., 8, GAIT_BASIS], cov_diag [..., 8])."""
        loc = self.mlp(obs)
        factor = self.trot_basis(obs) * self.gait_std()
        return loc, factor, (self.white_std() ** 2).expand_as(loc)


def spec_sizes(env) -> tuple[int, int]:
    """(observation size, action size) read from an env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.full_action_spec[env.action_key].shape[-1]
    return int(obs_dim), int(act_dim)


def make_actor(obs_dim: int, act_dim: int, action_spec=None, gait_noise_std: float = 0.0,
               init_log_std: float = INIT_LOG_STD, gait_noise_min: float = 0.0) -> ProbabilisticActor:
    """The stochastic actor: writes "loc" and "scale" (or, with gait noise, "cov_factor" and "cov_diag"),
    "action" and its log-probability."""
    if gait_noise_std <= 0:
        head = TensorDictModule(GaussianHead(obs_dim, act_dim, init_log_std=init_log_std),
                                in_keys=["observation"], out_keys=["loc", "scale"])
        return ProbabilisticActor(head, in_keys=["loc", "scale"], out_keys=["action"], spec=action_spec,
                                  distribution_class=IndependentNormal, return_log_prob=True)
    keys = ["loc", "cov_factor", "cov_diag"]
    head = TensorDictModule(GaitBasisHead(obs_dim, act_dim, init_log_std=init_log_std, gait_noise_std=gait_noise_std,
                                          gait_noise_min=gait_noise_min), in_keys=["observation"], out_keys=keys)
    return ProbabilisticActor(head, in_keys=keys, out_keys=["action"], spec=action_spec,
                              distribution_class=LowRankMultivariateNormal, return_log_prob=True)


def make_critic(obs_dim: int) -> ValueOperator:
    """The state-value network."""
    mlp = MLP(in_features=obs_dim, out_features=1, num_cells=list(HIDDEN), activation_class=nn.ELU)
    return ValueOperator(mlp, in_keys=["observation"])


def make_actor_critic(env, gait_noise_std: float = 0.0, init_log_std: float = INIT_LOG_STD,
                      gait_noise_min: float = 0.0) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sized from the env's specs (no size typed twice)."""
    obs_dim, act_dim = spec_sizes(env)
    actor = make_actor(obs_dim, act_dim, env.full_action_spec[env.action_key], gait_noise_std, init_log_std,
                       gait_noise_min)
    return actor, make_critic(obs_dim)


class DeterministicPolicy:
    """numpy in, numpy out: the actor's mean action, clipped to [-action_bound, action_bound] (deployment and
    evaluation).

    `gait_clock_hz` is the observation contract the policy was trained with
    (0: the study's 46 floats; else the gait clock is appended) and
    `action_bound` the clip of its actions (`EnvConfig.action_bound`): whoever
    builds its observations or steps its env (evaluation env, host
    controller) reads them here.
    """

    def __init__(self, head: GaussianHead, gait_clock_hz: float = 0.0, action_bound: float = 1.0):
        self.head = head.eval()
        self.gait_clock_hz = float(gait_clock_hz)
        self.action_bound = float(action_bound)
        self.obs_dim = head.mlp[0].in_features

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        loc = self.head(torch.as_tensor(np.asarray(obs, np.float32)))[0]
        return loc.clamp(-self.action_bound, self.action_bound).numpy().astype(np.float64)


def actor_head(actor: ProbabilisticActor) -> GaussianHead:
    """The network of a `make_actor` actor: its GaussianHead (or GaitBasisHead)."""
    return actor.module[0].module


def head_state_dict(actor_state: dict) -> dict:
    """The head's own entries (mlp.*, log_std, ...) of a saved `make_actor` state dict."""
    prefix = "module.0.module."
    return {k[len(prefix):]: v for k, v in actor_state.items() if k.startswith(prefix)}


def gait_clock_hz(policy) -> float:
    """The gait clock frequency a policy callable expects in its observation (0 for 'zero' and plain callables)."""
    return float(getattr(policy, "gait_clock_hz", 0.0))


def action_bound(policy) -> float:
    """The action clip a policy callable was trained with (`EnvConfig.action_bound`; 1 for 'zero' and plain
    callables)."""
    return float(getattr(policy, "action_bound", 1.0))
