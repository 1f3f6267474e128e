"""Left-right symmetry: the observation and action mirrors (task.symmetry), the mirrored twin in the env, and
PPO's mirror-twin augmentation and mirror loss (rl.symmetry)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from legrepurpose.config import EnvConfig, Randomization, smoke
from legrepurpose.envs.leg_env import make_env
from legrepurpose.rl import ppo
from legrepurpose.rl.policy import GaitBasisHead, GaussianHead, make_actor, make_critic
from legrepurpose.rl.runner import Trainer, train
from legrepurpose.rl.symmetry import Mirror, augmented, mirror_loss, mirror_twins
from legrepurpose.task import observation
from legrepurpose.task import symmetry as sym

OBS_DIMS = (observation.observation_size(False), observation.observation_size(True))


# ---------------------------------------------------------------- the mirror itself

@pytest.mark.parametrize("obs_dim", OBS_DIMS)
def test_mirror_of_the_mirror_is_the_identity_in_every_block(obs_dim):
    """Mirroring twice gives back every float of an observation (46 and 48 floats) and of an action exactly, and
    the mirror maps each block of the layout onto itself (no float crosses blocks)."""
    x = np.random.default_rng(0).normal(size=(5, obs_dim))
    np.testing.assert_array_equal(sym.mirror_observation(sym.mirror_observation(x)), x)
    a = np.random.default_rng(1).normal(size=(5, 8))
    np.testing.assert_array_equal(sym.mirror_action(sym.mirror_action(a)), a)
    perm, _ = sym.observation_mirror(obs_dim)
    for name, sl in sym.observation_layout(obs_dim == OBS_DIMS[1]).items():
        assert set(perm[sl]) == set(range(obs_dim)[sl]), name


def test_mirror_rules_in_closed_form():
    """The mirror of a built observation is the observation of the mirrored inputs: legs FL<->FR and RL<->RR
    swapped in joint angles, speeds and last action; wz, gravity y, roll and yaw rates negated; design and force
    kept; the gait clock's phase moved by pi."""
    rng = np.random.default_rng(2)
    n = 4
    q, dq, last = rng.normal(0, 0.3, (n, 8)), rng.normal(0, 5, (n, 8)), rng.uniform(-1, 1, (n, 8))
    grav, gyro = rng.normal(0, 0.3, (n, 3)), rng.normal(0, 1, (n, 3))
    cmd, force, dv = rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-0.1, 0.1, (n, 4)), rng.uniform(-1, 1, (n, 10))
    nominal, phase = rng.normal(0, 0.2, (n, 8)), rng.uniform(0, 2 * np.pi, n)
    swap = [2, 3, 0, 1, 6, 7, 4, 5]
    obs = observation.build_observation(cmd, observation.sensor_vector(q, dq, grav, gyro), nominal, last, dv,
                                        force, phase)
    mirrored_inputs = observation.build_observation(
        cmd * [1, -1], observation.sensor_vector(q[:, swap], dq[:, swap], grav * [1, -1, 1], gyro * [-1, 1, -1]),
        nominal[:, swap], last[:, swap], dv, force, phase + np.pi)
    np.testing.assert_allclose(sym.mirror_observation(obs), mirrored_inputs, atol=1e-12)


def test_a_block_without_a_mirror_rule_or_a_gap_in_the_layout_is_refused():
    """A layout block with no mirror rule, or indices that no block (or two blocks) cover, raise ValueError naming
    them, and an observation size the layout does not know is refused."""
    layout = {**observation.SLICES, "foot_contacts": slice(46, 50)}
    with pytest.raises(ValueError, match="'foot_contacts' has no mirror rule"):
        sym.mirror_vectors(layout, 50)
    with pytest.raises(ValueError, match=r"indices \[46, 47\]"):
        sym.mirror_vectors(dict(observation.SLICES), 48)
    with pytest.raises(ValueError, match="obs_dim = 47"):
        sym.observation_mirror(47)


def test_the_trot_basis_is_its_own_mirror_image_with_the_clock_half_a_period_on():
    """The gait exploration basis at the mirrored clock (phase + pi), mirrored leg by leg, is the basis at the
    original phase with its left and right patterns swapped: a trot is mirror-symmetric under this clock rule."""
    head = GaitBasisHead(OBS_DIMS[1], 8, gait_noise_std=0.5)
    obs = torch.randn(6, OBS_DIMS[1], generator=torch.Generator().manual_seed(3))
    phase = torch.rand(6) * 2 * np.pi
    obs[:, -2], obs[:, -1] = torch.sin(phase), torch.cos(phase)
    mirror = Mirror(OBS_DIMS[1])
    basis, basis_of_mirror = head.trot_basis(obs), head.trot_basis(mirror.observation(obs))
    mirrored_rows = basis_of_mirror[:, mirror.act_perm, :] * mirror.act_sign[:, None]
    torch.testing.assert_close(mirrored_rows, basis[:, :, [2, 3, 0, 1]], atol=1e-6, rtol=0)


# ---------------------------------------------------------------- the mirrored twin in the env

def _asymmetric_trot(steps: int) -> np.ndarray:
    """[steps, 8] a 4 Hz trot with a stronger left than right hip swing, plus noise: a turning, asymmetric gait."""
    t = np.arange(steps)[:, None] * 0.01
    phase = 2 * np.pi * 4.0 * t + np.array([0.0, np.pi, np.pi, 0.0])
    a = np.zeros((steps, 8))
    a[:, 0::2] = 0.5 * np.sin(phase) * np.array([1.0, 0.6, 1.0, 0.6])
    a[:, 1::2] = 0.4 * np.sin(phase + np.pi / 2)
    return a + 0.2 * np.random.default_rng(0).uniform(-1, 1, a.shape)


def test_a_mirrored_state_steps_to_the_mirrored_next_state_and_the_same_reward():
    """Two robots of one design in one world, on level floors with no randomisation: the second starts as the
    mirror image of the first (mirrored command, clock half a period on) and gets the mirrored actions; over
    60 steps of a turning gait its observations stay the mirror of the first's and its rewards equal the first's,
    to 0.02 (the contact solver's order makes the two differ at 1e-4 to 1e-3), while the first robot's own
    observation is far from its mirror (the gait is not symmetric, so a wrong mirror rule would show)."""
    cfg = EnvConfig(randomization=Randomization.none(), robots_per_client=2, gait_clock_hz=4.0)
    env = make_env(2, config=cfg)
    cmd = np.array([[0.2, 0.25], [0.2, -0.25]])
    force = np.array([[0.05, 0.03, 2.0, -1.0]] * 2)
    td = env.reset(TensorDict({"design": torch.tensor([8, 8]),
                               "force_application": torch.as_tensor(force, dtype=torch.float32),
                               "velocity_command": torch.as_tensor(cmd, dtype=torch.float32)}, batch_size=[2]))
    env.clock_phase[1] = np.mod(env.clock_phase[0] + np.pi, 2 * np.pi)
    obs_error, reward_error, asymmetry = 0.0, 0.0, 0.0
    for a in _asymmetric_trot(60):
        td["action"] = torch.as_tensor(np.stack([a, sym.mirror_action(a)]), dtype=torch.float32)
        td = env.step(td)["next"]
        obs, reward = td["observation"].numpy().astype(float), td["reward"].numpy().ravel()
        obs_error = max(obs_error, np.abs(obs[1] - sym.mirror_observation(obs[0])).max())
        reward_error = max(reward_error, abs(reward[1] - reward[0]))
        asymmetry = max(asymmetry, np.abs(obs[0] - sym.mirror_observation(obs[0]))[2:].max())
    env.close()
    assert obs_error < 0.02 and reward_error < 0.02, (obs_error, reward_error)
    assert asymmetry > 0.2


# ---------------------------------------------------------------- PPO augmentation

class SymmetricHead(GaussianHead):
    """A GaussianHead made exactly mirror-symmetric: loc(o) = (f(o) + M f(M o)) / 2."""

    def __init__(self, obs_dim: int):
        super().__init__(obs_dim, 8)
        self.mirror = Mirror(obs_dim)

    def forward(self, obs):
        loc, scale = super().forward(obs)
        loc_m, _ = super().forward(self.mirror.observation(obs))
        return 0.5 * (loc + self.mirror.action(loc_m)), scale


class SymmetricValue(nn.Module):
    """A value network made exactly mirror-invariant: v(o) = (f(o) + f(M o)) / 2."""

    def __init__(self, obs_dim: int):
        super().__init__()
        self.f, self.mirror = nn.Sequential(nn.Linear(obs_dim, 64), nn.ELU(), nn.Linear(64, 1)), Mirror(obs_dim)

    def forward(self, obs):
        return 0.5 * (self.f(obs) + self.f(self.mirror.observation(obs)))


def _batch(actor, critic, n: int, obs_dim: int) -> TensorDict:
    """[n] a flat PPO batch: actions sampled by `actor` on random observations, random advantages and targets."""
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        flat = actor(TensorDict({"observation": torch.randn(n, obs_dim, generator=g)}, batch_size=[n]))
        flat["advantage"], flat["value_target"] = torch.randn(n, 1, generator=g), torch.randn(n, 1, generator=g)
        flat["state_value"] = critic(flat.select("observation"))["state_value"]
    return flat


@pytest.mark.parametrize("gait_noise_std", [0.0, 0.2])
def test_augmentation_doubles_the_minibatch_with_paired_twins(gait_noise_std):
    """An augmented minibatch holds the m sampled rows then their m twins: row m + i has the mirrored observation
    and action of row i, the same advantage and value target, and the log-probability and distribution
    parameters of the current actor at the mirrored observation; the sampled rows are untouched."""
    torch.manual_seed(0)
    obs_dim, n, m = OBS_DIMS[1], 64, 16
    actor, critic = make_actor(obs_dim, 8, gait_noise_std=gait_noise_std), make_critic(obs_dim)
    loss, _ = ppo.make_loss(smoke(), actor, critic)
    flat, mirror = _batch(actor, critic, n, obs_dim), Mirror(obs_dim)
    idx = torch.randperm(n)[:m]
    mb = augmented(flat, mirror_twins(flat, mirror, loss, actor, critic), idx)
    assert mb.shape == (2 * m,)
    first, twin = mb[:m], mb[m:]
    for key in mb.keys():
        torch.testing.assert_close(first[key], flat[key][idx], rtol=0, atol=0)
    torch.testing.assert_close(twin["observation"], mirror.observation(first["observation"]), rtol=0, atol=0)
    torch.testing.assert_close(twin["action"], mirror.action(first["action"]), rtol=0, atol=0)
    for key in ("advantage", "value_target"):
        torch.testing.assert_close(twin[key], first[key], rtol=0, atol=0)
    with torch.no_grad():
        probe = TensorDict({"observation": twin["observation"]}, batch_size=[m])
        dist = actor.get_dist(probe)
        torch.testing.assert_close(twin["action_log_prob"], dist.log_prob(twin["action"]))
        torch.testing.assert_close(twin["loc"], probe["loc"])
        torch.testing.assert_close(twin["state_value"], critic(probe)["state_value"])


def test_with_a_symmetric_policy_augmentation_leaves_the_loss_and_kl_unchanged_and_the_mirror_loss_zero():
    """For an exactly symmetric actor and critic the twins are copies of their rows seen in a mirror: the
    augmented minibatch gives the same PPO losses and KL as the sampled rows alone (after the actor moved too),
    and a mirror loss of zero; an asymmetric actor's mirror loss is positive."""
    torch.manual_seed(0)
    obs_dim, n = OBS_DIMS[1], 128
    head = SymmetricHead(obs_dim)
    actor = ProbabilisticActor(TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
                               in_keys=["loc", "scale"], out_keys=["action"], distribution_class=IndependentNormal,
                               return_log_prob=True)
    critic = ValueOperator(SymmetricValue(obs_dim), in_keys=["observation"])
    loss, _ = ppo.make_loss(smoke(), actor, critic)
    # Per-minibatch advantage normalisation divides by the unbiased std, which a doubled minibatch of pairs
    # changes by sqrt((2n - 1) / (2n - 2)); without it the two losses agree to rounding.
    loss.normalize_advantage = False
    flat, mirror = _batch(actor, critic, n, obs_dim), Mirror(obs_dim)
    twins = mirror_twins(flat, mirror, loss, actor, critic)
    with torch.no_grad():
        head.mlp[-1].bias += 0.05  # the current policy moves away from the collecting one (ratios != 1)
    idx = torch.arange(n)
    plain, kl_plain = loss(flat), loss.last_kl(flat)
    mb = augmented(flat, twins, idx)
    doubled = loss(mb)
    assert float(mirror_loss(loss.last_loc(), mirror).detach()) == pytest.approx(0.0, abs=1e-12)
    kl_doubled = loss.last_kl(mb)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        assert float(doubled[key].detach()) == pytest.approx(float(plain[key].detach()), rel=1e-5, abs=1e-7), key
    assert float(kl_doubled) == pytest.approx(float(kl_plain), rel=1e-5)
    asym = make_actor(obs_dim, 8)
    with torch.no_grad():
        asym.module[0].module.mlp[-1].weight.normal_()
        loc = asym.module[0].module(mb["observation"])[0]
    assert float(mirror_loss(loc, mirror)) > 1e-3


# ---------------------------------------------------------------- training

def test_symmetry_none_steps_on_the_sampled_rows_alone(tmp_path, monkeypatch):
    """With symmetry 'none' (the default) the trainer builds no mirror and each PPO step sees exactly the
    minibatch rows of the batch, with the batch's keys, and logs no mirror loss: training runs as before."""
    trainer = Trainer(smoke(), tmp_path / "run")
    assert smoke().symmetry == "none" and trainer.mirror is None
    seen = []
    step = trainer._step
    monkeypatch.setattr(trainer, "_step", lambda mb: (seen.append(mb), step(mb))[1])
    actor, critic = trainer.actor, trainer.critic
    flat = _batch(actor, critic, 64, OBS_DIMS[0])
    gen = torch.Generator().set_state(trainer.gen.get_state())
    means = trainer._ppo_epochs(flat)
    assert "loss_mirror" not in means and len(seen) == smoke().epochs * smoke().minibatches
    size = 64 // smoke().minibatches
    for e in range(smoke().epochs):
        perm = torch.randperm(64, generator=gen)
        for k in range(smoke().minibatches):
            mb = seen[e * smoke().minibatches + k]
            assert set(mb.keys()) == set(flat.keys())
            torch.testing.assert_close(mb["observation"], flat["observation"][perm[k * size:(k + 1) * size]],
                                       rtol=0, atol=0)


def test_a_resume_that_turns_symmetry_on_records_it_logs_the_mirror_loss_and_keeps_the_log_aligned(tmp_path):
    """One 'none' update, then a resume with symmetry 'augment+loss': config.json and resumes.jsonl record the
    change, the trainer builds the mirror, and log.csv gains a loss_mirror column (blank for the first update,
    finite and non-negative after) with every row still as long as the header."""
    cfg = dataclasses.replace(smoke(), total_updates=1, checkpoint_every=1)
    torch.manual_seed(0)
    train(cfg, tmp_path / "r", progress=False)
    train(cfg, tmp_path / "r", resume=True, overrides={"total_updates": 2, "symmetry": "augment+loss"},
          progress=False)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["symmetry"] == "augment+loss"
    line = json.loads((tmp_path / "r" / "resumes.jsonl").read_text().splitlines()[-1])
    assert line["changed"]["symmetry"] == ["none", "augment+loss"]
    import csv

    with open(tmp_path / "r" / "log.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert "loss_mirror" in header and all(len(r) == len(header) for r in body)
    col = header.index("loss_mirror")
    assert body[0][col] == "" and float(body[1][col]) >= 0.0


def test_a_bad_symmetry_mode_is_refused_naming_the_field():
    """An unknown symmetry mode or a negative mirror-loss weight raises ValueError naming the field."""
    with pytest.raises(ValueError, match="'symmetry' is 'mirror'; allowed: none, augment, augment\\+loss"):
        dataclasses.replace(smoke(), symmetry="mirror").validate()
    with pytest.raises(ValueError, match="'mirror_loss_coef'"):
        dataclasses.replace(smoke(), mirror_loss_coef=-1.0).validate()
