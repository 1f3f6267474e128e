"""Gait exploration noise (gSDE on the gait clock): the transform's redraw rule, the head's closed-form
variance, that collected noise is the periodic pattern it should be, config checks, and exact resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch.distributions import Normal
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from legrepurpose.env import EnvConfig, make_env
from legrepurpose.exploration import NOISE_KEY, GaitExplorer, GaitNoise, collection_policy
from legrepurpose.policy import GAIT_FEATURES, GaussianHead, make_actor_critic
from legrepurpose.task import Randomization
from legrepurpose.train import smoke, train

CLOCKED = EnvConfig(randomization=Randomization.none(), robots_per_client=2, gait_clock_hz=3.0)
GAIT_SMOKE = dataclasses.replace(smoke(), init_std=0.1, gait_noise_std=0.5, gait_noise_steps=5,
                                 env=dataclasses.replace(smoke().env, gait_clock_hz=3.0))


def noisy_env(n: int = 3, steps: int = 4, seed: int = 0) -> TransformedEnv:
    env = TransformedEnv(make_env(n, seed=seed, config=CLOCKED), GaitNoise(8, steps))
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
    assert w[0].shape == (3, GAIT_FEATURES, 8)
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


def test_head_scale_is_the_closed_form_std_and_the_explorer_samples_it():
    """scale^2 = sigma_w^2 + sin^2 s0^2 + cos^2 s1^2 + s2^2 per action, and over many draws of W and xi the
    explorer's action - loc has mean 0 and that variance (within 5 %); its log-prob is Normal(loc, scale)'s."""
    torch.manual_seed(0)
    head = GaussianHead(48, 8, gait_noise_std=0.4, init_log_std=np.log(0.2))
    with torch.no_grad():
        head.log_std_gait.copy_(torch.log(torch.tensor([[0.3] * 8, [0.5] * 8, [0.2] * 8])))
    phase = 1.1
    obs = torch.zeros(20_000, 48)
    obs[:, 46], obs[:, 47] = np.sin(phase), np.cos(phase)
    loc, scale = head(obs)
    expected = np.sqrt(0.2**2 + (np.sin(phase) * 0.3) ** 2 + (np.cos(phase) * 0.5) ** 2 + 0.2**2)
    np.testing.assert_allclose(scale.detach().numpy(), expected, rtol=1e-5)
    _, _, action, log_prob = GaitExplorer(head)(obs, torch.randn(20_000, GAIT_FEATURES, 8))
    eps = (action - loc).detach()
    assert abs(float(eps.mean())) < 0.01
    assert float(eps.var(0).mean()) == pytest.approx(expected**2, rel=0.05)
    torch.testing.assert_close(log_prob, Normal(loc, scale).log_prob(action).sum(-1))


def test_collected_noise_is_the_periodic_gait_pattern():
    """Through a TorchRL Collector, action - loc equals the gait pattern sum_j f_j sigma_j W_j plus white noise
    of the white std: its residual after removing the pattern has the white std (within 10 %), and the noise
    is smooth (lag-1 autocorrelation above 0.9) where white noise alone would give about 0."""
    torch.manual_seed(0)
    env = noisy_env(n=4, steps=50)
    actor, _ = make_actor_critic(env, gait_noise_std=0.5, init_log_std=np.log(0.05))
    collector = Collector(env, collection_policy(actor), frames_per_batch=4 * 40, total_frames=4 * 40)
    batch = next(iter(collector))
    collector.shutdown()
    head = actor.module[0].module
    eps = (batch["action"] - batch["loc"]).detach()
    pattern = head.gait_noise(batch["observation"], batch[NOISE_KEY]).detach()
    assert float((eps - pattern).std()) == pytest.approx(0.05, rel=0.10)
    x = eps.numpy()
    lag1 = np.mean([np.corrcoef(x[i, :-1, j], x[i, 1:, j])[0, 1] for i in range(4) for j in range(8)])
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
    from legrepurpose.policy import load_policy

    cfg = dataclasses.replace(GAIT_SMOKE, total_updates=1, checkpoint_every=1)
    torch.manual_seed(0)
    policy = load_policy(train(cfg, tmp_path / "r", progress=False))
    assert policy.gait_clock_hz == 3.0 and policy(np.zeros((1, 48))).shape == (1, 8)
