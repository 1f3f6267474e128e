"""The scripted trot prior and its behaviour cloning (legrepurpose.rl.prior), and PPO warm-started from it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from legrepurpose import cli
from legrepurpose.config import SETTLE_STEPS, WarmStartConfig, smoke
from legrepurpose.rl import prior
from legrepurpose.rl.policy import KNEE_TO_HIP, TROT_SIGN, GaussianHead
from legrepurpose.rl.policy_file import load_policy
from legrepurpose.rl.runner import Trainer, train
from legrepurpose.task import rewards
from legrepurpose.task.observation import OBS_SIZE, observation_size

CLOCK_OBS = observation_size(clock=True)


def clock_obs(phase: np.ndarray) -> np.ndarray:
    """Observations [n, 48] that are zero but for the gait clock block at the given phases."""
    obs = np.zeros((len(phase), CLOCK_OBS))
    obs[:, OBS_SIZE], obs[:, OBS_SIZE + 1] = np.sin(phase), np.cos(phase)
    return obs


def test_a_positive_side_amplitude_plays_the_forward_trot_and_a_negative_one_the_backward():
    """With equal amplitude a on both sides, hip i = a g_i sin(phase) and knee i = +-KNEE_TO_HIP a g_i cos(phase)
    (knee leading for a > 0, lagging for a < 0), g the trot signs: the open-loop trot that walks in test_env."""
    phase = np.linspace(0, 2 * np.pi, 13)
    for a in (0.3, -0.45):
        act = prior.trot_action(clock_obs(phase), np.full((13, 2), a))
        hip = abs(a) * TROT_SIGN[None] * np.sin(phase)[:, None]
        knee = np.sign(a) * KNEE_TO_HIP * abs(a) * TROT_SIGN[None] * np.cos(phase)[:, None]
        np.testing.assert_allclose(act[:, 0::2], hip, atol=1e-6)
        np.testing.assert_allclose(act[:, 1::2], knee, atol=1e-6)


def test_side_amplitudes_move_their_own_legs_only():
    """A left-only amplitude moves the left legs (FL, RL: actions 0-1, 4-5) and leaves the right ones at zero."""
    act = prior.trot_action(clock_obs(np.array([0.7])), np.array([[0.5, 0.0]]))[0]
    assert np.all(act[[2, 3, 6, 7]] == 0) and np.all(np.abs(act[[0, 1, 4, 5]]) > 0.05)


def synthetic_prior(k: float = 0.5, c: float = 1.0, wobble: float = 0.0) -> prior.GaitPrior:
    """A calibration where vx = k (left + right) / 2, wz = c (right - left), the penalty is -0.1 (l^2 + r^2) and
    the yaw-rate variance within a stride is wobble (l^2 + r^2)."""
    g = prior.GRID
    left, right = np.meshgrid(g, g, indexing="ij")
    vx, wz, pen = k * (left + right) / 2, c * (right - left), -0.1 * (left**2 + right**2)
    two = lambda a: np.stack([a, a])  # noqa: E731
    return prior.GaitPrior(g, np.arange(2), two(vx), two(wz), two(0 * vx), two(wobble * (left**2 + right**2)),
                           two(pen))


def test_expected_velocity_reward_matches_monte_carlo():
    """The closed-form E[2 exp(-25 ((vx - c)^2 + (wz - c')^2))] for Gaussian speeds equals a 400k-sample Monte Carlo
    mean within 0.5 %, and with zero variance it is the plain r_v."""
    rng = np.random.default_rng(1)
    m = (0.12, 0.04, -0.1, 0.09)  # vx mean, var, wz mean, var
    vx = rng.normal(m[0], np.sqrt(m[1]), 400_000)
    wz = rng.normal(m[2], np.sqrt(m[3]), 400_000)
    mc = rewards.velocity_reward(vx, wz, 0.2, 0.1).mean()
    assert prior.expected_velocity_reward(*m, 0.2, 0.1) == pytest.approx(mc, rel=5e-3)
    assert prior.expected_velocity_reward(0.12, 0, -0.1, 0, 0.2, 0.1) == pytest.approx(
        rewards.velocity_reward(0.12, -0.1, 0.2, 0.1), rel=1e-12)


def test_the_prior_trades_speed_for_less_wobble():
    """When the yaw wobble grows with amplitude, the prior picks a smaller amplitude for the same command than
    without wobble (it walks slower than commanded rather than wobble)."""
    cmd = np.array([[0.2, 0.0]])
    calm = synthetic_prior().side_amplitudes(np.zeros(1, int), cmd)
    wobbly = synthetic_prior(wobble=0.5).side_amplitudes(np.zeros(1, int), cmd)
    assert np.abs(wobbly).sum() < np.abs(calm).sum()


def test_the_prior_inverts_a_linear_calibration():
    """For vx = k (l + r) / 2 and wz = c (r - l) the chosen amplitudes solve l + r = 2 vx_cmd / k and
    r - l = wz_cmd / c to within the fine grid's step (the small penalty only breaks ties)."""
    p, k, c = synthetic_prior(), 0.5, 1.0
    commands = np.array([[0.1, 0.0], [-0.15, 0.2], [0.0, -0.3], [0.2, 0.1]])
    side = p.side_amplitudes(np.zeros(4, int), commands)
    step = prior.FINE[1] - prior.FINE[0]
    np.testing.assert_allclose(k * side.sum(1) / 2, commands[:, 0], atol=k * step)
    np.testing.assert_allclose(c * (side[:, 1] - side[:, 0]), commands[:, 1], atol=2 * c * step)


def test_the_prior_refuses_an_uncalibrated_design():
    """Asking for a design outside the calibration names it and the calibrated ones."""
    with pytest.raises(ValueError, match="design 5 was not calibrated"):
        synthetic_prior().side_amplitudes(np.array([5]), np.zeros((1, 2)))


def test_a_saved_prior_loads_back_identical(tmp_path):
    """save/load round-trips the calibration exactly."""
    p = synthetic_prior()
    p.save(tmp_path / "c.npz")
    q = prior.GaitPrior.load(tmp_path / "c.npz")
    for key in ("grid", "designs", *prior.GaitPrior.TABLES):
        np.testing.assert_array_equal(getattr(p, key), getattr(q, key))


def test_behaviour_cloning_fits_a_trot_of_the_clock():
    """The actor's mean learns a trot that depends on the observation's clock and command: its mean squared error
    falls below 5 % of the actions' variance."""
    rng = np.random.default_rng(0)
    obs = clock_obs(rng.uniform(0, 2 * np.pi, 2048))
    obs[:, 0] = rng.uniform(-0.6, 0.6, 2048)  # a command-like input deciding the amplitude
    actions = prior.trot_action(obs, np.repeat(obs[:, :1], 2, 1))
    torch.manual_seed(0)
    head = GaussianHead(CLOCK_OBS, 8)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small matrices: one thread is fastest, and it does not fight other jobs
    try:
        losses = prior.behaviour_clone(head, obs, actions, epochs=30, batch=128)
    finally:
        torch.set_num_threads(threads)
    assert losses[-1] < 0.05 * actions.var(0).mean(), losses[-5:]


TINY = WarmStartConfig(grid_points=3, calibration_repeats=1, calibration_steps=SETTLE_STEPS + 10,
                             robots=8, episodes=1, steps=16, epochs=2)
"""A warm start small enough for the test suite (the 15 designs x 3^2 amplitude pairs, 110 steps)."""


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """`legrepurpose warmstart` on the tiny settings, through the CLI."""
    out = tmp_path_factory.mktemp("warm")
    args = ["warmstart", "--out", str(out)]
    for f in dataclasses.fields(TINY):
        args += [f"--{f.name.replace('_', '-')}", str(getattr(TINY, f.name))]
    assert cli.main(args) == 0
    return out


def test_warmstart_writes_a_calibration_an_actor_and_a_summary(warm):
    """The command writes calibration.npz (15 designs x 3 x 3), actor.pt (a deterministic policy with the
    gait clock) and warmstart.json (its settings and per-epoch losses)."""
    import json

    cal = prior.GaitPrior.load(warm / "calibration.npz")
    assert cal.vx.shape == (15, 3, 3) and np.isfinite(cal.vx).all() and (cal.wz_var >= 0).all()
    pol = load_policy(warm / "actor.pt")
    assert pol.gait_clock_hz == TINY.gait_clock_hz and pol.obs_dim == CLOCK_OBS
    summary = json.loads((warm / "warmstart.json").read_text())
    assert summary["samples"] == TINY.robots * TINY.steps and len(summary["mse_per_epoch"]) == TINY.epochs


def test_a_warm_started_run_begins_with_the_cloned_mean_and_critic_warmup_holds_it(warm, tmp_path):
    """`init_actor` copies the cloned mean network into a fresh run (and the file into the run folder); with
    every update a critic warm-up update, the actor's mean is unchanged after training while the critic moved."""
    cfg = dataclasses.replace(smoke(), init_actor=str(warm / "actor.pt"), critic_warmup_updates=10,
                              total_updates=2, env=dataclasses.replace(smoke().env, gait_clock_hz=TINY.gait_clock_hz))
    cloned = torch.load(warm / "actor.pt", weights_only=False)["actor"]
    torch.manual_seed(0)
    trainer = Trainer(cfg, tmp_path / "run")
    critic0 = {k: v.clone() for k, v in trainer.critic.state_dict().items()}
    trainer.run(progress=False)
    actor = trainer.actor.state_dict()
    for key, value in cloned.items():
        if ".mlp." in key:
            torch.testing.assert_close(actor[key], value, rtol=0, atol=0)
    assert any(not torch.equal(v, critic0[k]) for k, v in trainer.critic.state_dict().items())
    assert (tmp_path / "run" / "init_actor.pt").is_file()


def test_an_init_actor_with_another_observation_is_refused(warm, tmp_path):
    """A clock actor cannot start a run without the clock: the error names the field and the sizes."""
    cfg = dataclasses.replace(smoke(), init_actor=str(warm / "actor.pt"))
    with pytest.raises(ValueError, match="init_actor.*obs_dim 48.*46 floats"):
        train(cfg, tmp_path / "run", progress=False)


@pytest.mark.parametrize("args, field", [
    (["--grid-points", "2"], "grid_points"), (["--steps", "0"], "steps"), (["--gait-clock-hz", "0"], "gait_clock_hz"),
])
def test_warmstart_rejects_bad_settings_naming_the_field(tmp_path, args, field, capsys):
    """Out-of-range settings exit with code 2 and a message naming the field and its range."""
    assert cli.main(["warmstart", "--out", str(tmp_path), *args]) == 2
    assert f"'{field}'" in capsys.readouterr().err


def test_train_refuses_a_missing_init_actor(tmp_path, capsys):
    """`train --init-actor` with no such file exits with code 2 naming the field."""
    code = cli.main(["train", "--preset", "smoke", "--run-dir", str(tmp_path / "r"), "--init-actor",
                     str(tmp_path / "nope.pt"), "--quiet"])
    assert code == 2 and "'init_actor'" in capsys.readouterr().err
