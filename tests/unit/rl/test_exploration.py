"""Gait exploration noise (low-rank trot patterns on the gait clock): the transform's redraw rule, the
head's closed-form covariance, that the basis patterns walk, that collected noise is the pattern it should be,
config checks, and exact resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch.distributions import LowRankMultivariateNormal
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from legrepurpose.config import EnvConfig, Randomization, smoke
from legrepurpose.envs.leg_env import make_env
from legrepurpose.rl.exploration import NOISE_KEY, GaitExplorer, GaitNoise, collection_policy
from legrepurpose.rl.policy import GAIT_BASIS, GaitBasisHead, make_actor_critic
from legrepurpose.rl.runner import train

CLOCKED = EnvConfig(randomization=Randomization.none(), robots_per_client=2, gait_clock_hz=3.0)
GAIT_SMOKE = dataclasses.replace(smoke(), init_std=0.1, gait_noise_std=0.5, gait_noise_steps=5,
                                 env=dataclasses.replace(smoke().env, gait_clock_hz=3.0))


def noisy_env(n: int = 3, steps: int = 4, seed: int = 0) -> TransformedEnv:
    env = TransformedEnv(make_env(n, seed=seed, config=CLOCKED), GaitNoise(steps))
    env.set_seed(seed)
    return env


def test_noise_is_held_between_redraws_and_redrawn_every_k_steps_and_at_a_reset():
    """W stays fixed for `resample_steps` steps, changes on the k-th, and a partial reset redraws only the
    robots reset."""
    env = noisy_env(steps=4)
    td = env.reset()
    w = [td[NOISE_KEY].clone()]
    for _ in range(5):
        td["action"] = torch.zeros(3, 8)
        td = env.step(td)["next"]
        w.append(td[NOISE_KEY].clone())
    assert w[0].shape == (3, GAIT_BASIS)
    assert all(torch.equal(w[0], w[k]) for k in range(1, 4))
    assert not torch.equal(w[3], w[4]) and torch.equal(w[4], w[5])
    td["_reset"] = torch.tensor([[False], [True], [False]])
    after = env.reset(td)[NOISE_KEY]
    assert torch.equal(after[0], w[5][0]) and torch.equal(after[2], w[5][2]) and not torch.equal(after[1], w[5][1])
    env.close()


def test_noise_is_reproducible_under_set_seed():
    """Two envs seeded alike draw the same noise (exact resume depends on it); another seed draws other noise."""
    a, b, c = noisy_env(seed=1), noisy_env(seed=1), noisy_env(seed=2)
    assert torch.equal(a.reset()[NOISE_KEY], b.reset()[NOISE_KEY])
    assert not torch.equal(a.reset()[NOISE_KEY], c.reset()[NOISE_KEY])
    for e in (a, b, c):
        e.close()


def test_head_covariance_is_the_closed_form_and_the_explorer_samples_it():
    """cov = F F^T + diag(sigma_w^2) with F = trot_basis(phase) diag(sigma_b); over many draws of alpha and xi
    the explorer's action - loc has mean 0 and that covariance (within 0.01 absolute), and its log-prob is
    the low-rank Gaussian's."""
    torch.manual_seed(0)
    head = GaitBasisHead(48, 8, init_log_std=np.log(0.1), gait_noise_std=0.4)
    with torch.no_grad():
        head.log_std_gait.copy_(torch.log(torch.tensor([0.5, 0.2, 0.3, 0.1])))
    phase, n = 1.1, 50_000
    obs = torch.zeros(n, 48)
    obs[:, 46], obs[:, 47] = np.sin(phase), np.cos(phase)
    loc, factor, diag = head(obs)
    f = factor[0].detach().numpy()
    expected = f @ f.T + np.diag(np.full(8, 0.1**2))
    # Left forward pattern at this phase: hips g sin, knees 0.8 g cos on FL (g=+1) and RL (g=-1), times 0.5.
    np.testing.assert_allclose(f[:, 0], 0.5 * np.array([np.sin(phase), 0.8 * np.cos(phase), 0, 0,
                                                        -np.sin(phase), -0.8 * np.cos(phase), 0, 0]), atol=1e-6)
    _, _, _, action, log_prob = GaitExplorer(head)(obs, torch.randn(n, GAIT_BASIS))
    eps = (action - loc).detach().numpy()
    assert np.abs(eps.mean(0)).max() < 0.01
    np.testing.assert_allclose(np.cov(eps.T), expected, atol=0.01)
    torch.testing.assert_close(log_prob, LowRankMultivariateNormal(loc, factor, diag).log_prob(action))


def test_forward_and_backward_basis_patterns_walk_that_way():
    """The basis is physical: with the warm start's 6 Hz clock, driving design 2 with both sides' forward pattern
    (alpha = 1.5 on columns 0 and 2, sigma 0.5) walks it forward faster than 0.1 m/s, the backward patterns
    walk it backward (measured 0.66 and -0.84 m/s; at 5 Hz 0.59 and -0.81; at 4 Hz the forward pattern stalls,
    -0.03 m/s, on the leg and bodies as built; at 3 Hz neither walks)."""
    head = GaitBasisHead(48, 8, gait_noise_std=0.5)
    env = make_env(2, config=dataclasses.replace(CLOCKED, gait_clock_hz=6.0))
    td = env.reset(TensorDict({"design": torch.tensor([2, 2]), "force_application": torch.zeros(2, 4),
                               "velocity_command": torch.zeros(2, 2)}, batch_size=[2]))
    alpha = torch.tensor([[1.5, 0.0, 1.5, 0.0], [0.0, 1.5, 0.0, 1.5]])
    vx = []
    for t in range(300):
        factor = head(td["observation"])[1].detach()
        td["action"] = (factor @ alpha[..., None]).squeeze(-1)
        td = env.step(td)["next"]
        if t >= 100:
            vx.append(td["vx"].ravel().numpy())
    env.close()
    vx = np.mean(vx, 0)
    assert vx[0] > 0.1 and vx[1] < -0.1, vx


def test_collected_noise_is_the_trot_pattern_plus_white_noise():
    """Through a TorchRL Collector, action - loc is F alpha (alpha the transform's) plus white noise of the
    white std (within 10 %), and it is smooth (lag-1 autocorrelation above 0.9)."""
    torch.manual_seed(0)
    env = noisy_env(n=4, steps=50)
    actor, _ = make_actor_critic(env, gait_noise_std=0.5, init_log_std=np.log(0.05))
    collector = Collector(env, collection_policy(actor), frames_per_batch=4 * 40, total_frames=4 * 40)
    batch = next(iter(collector))
    collector.shutdown()
    eps = (batch["action"] - batch["loc"]).detach()
    pattern = (batch["cov_factor"] @ batch[NOISE_KEY][..., None]).squeeze(-1)
    assert float((eps - pattern).std()) == pytest.approx(0.05, rel=0.10)
    x = eps.numpy()
    active = [(i, j) for i in range(4) for j in range(8) if x[i, :, j].std() > 0.1]
    assert len(active) >= 16
    lag1 = np.mean([np.corrcoef(x[i, :-1, j], x[i, 1:, j])[0, 1] for i, j in active])
    assert lag1 > 0.9


def test_gait_noise_without_a_clock_is_refused_naming_the_field():
    """A gait-noise config whose env has no gait clock is refused, naming gait_noise_std and the clock's range."""
    cfg = dataclasses.replace(GAIT_SMOKE, env=dataclasses.replace(GAIT_SMOKE.env, gait_clock_hz=0.0))
    with pytest.raises(ValueError, match="gait_noise_std.*gait_clock_hz"):
        cfg.validate()
    with pytest.raises(ValueError, match="init_std"):
        dataclasses.replace(GAIT_SMOKE, init_std=0.0).validate()


def test_resume_with_gait_noise_is_exact(tmp_path):
    """With gait noise, 2 updates + resume + 2 updates give bit-identical actor parameters (gait sigmas
    included) to 4 uninterrupted updates."""
    cfg = dataclasses.replace(GAIT_SMOKE, total_updates=4, checkpoint_every=2)
    torch.manual_seed(0)
    straight = train(cfg, tmp_path / "a", progress=False)
    torch.manual_seed(0)
    train(dataclasses.replace(cfg, total_updates=2), tmp_path / "b", progress=False)
    torch.manual_seed(999)
    resumed = train(cfg, tmp_path / "b", resume=True, overrides={"total_updates": 4}, progress=False)
    a, b = torch.load(straight, weights_only=False)["actor"], torch.load(resumed, weights_only=False)["actor"]
    assert any("log_std_gait" in k for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_gait_checkpoint_loads_as_a_deterministic_policy(tmp_path):
    """A gait-noise checkpoint loads for evaluation: the mean action of a 48-float observation, clock 3 Hz."""
    from legrepurpose.rl.policy_file import load_policy

    cfg = dataclasses.replace(GAIT_SMOKE, total_updates=1, checkpoint_every=1)
    torch.manual_seed(0)
    policy = load_policy(train(cfg, tmp_path / "r", progress=False))
    assert policy.gait_clock_hz == 3.0 and policy(np.zeros((1, 48))).shape == (1, 8)


def test_gait_sigma_floor_holds_the_exploration():
    """With gait_noise_min the learned gait sigmas never act below the floor, however low their parameters go."""
    head = GaitBasisHead(48, 8, gait_noise_std=0.4, gait_noise_min=0.3)
    with torch.no_grad():
        head.log_std_gait.copy_(torch.log(torch.tensor([0.01, 0.3, 0.5, 0.2])))
    torch.testing.assert_close(head.gait_std(), torch.tensor([0.3, 0.3, 0.5, 0.3]))
