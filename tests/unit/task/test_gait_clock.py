"""The optional gait clock: its observation block, its phase in closed form, and that every consumer of a
policy (evaluation, rollout, the host controller) builds the observation the policy was trained with."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from legrepurpose.config import EnvConfig, Randomization, smoke
from legrepurpose.envs.leg_env import make_env
from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.deploy import Controller
from legrepurpose.hardware.host_policy import policy_latency_s, resolve_policy
from legrepurpose.rl.checkpoint import latest_checkpoint
from legrepurpose.rl.policy import gait_clock_hz
from legrepurpose.rl.policy_file import load_policy
from legrepurpose.rl.runner import train
from legrepurpose.robot.design import DESIGNS
from legrepurpose.task import observation

CLOCK_HZ = 3.0
CLOCKED = EnvConfig(randomization=Randomization.none(), robots_per_client=2, gait_clock_hz=CLOCK_HZ)


def clock_phase(obs: torch.Tensor) -> np.ndarray:
    """[n] phase (rad, in [0, 2 pi)) read back from the clock block of observations [n, 48]."""
    s, c = obs[:, observation.OBS_SIZE].numpy(), obs[:, observation.OBS_SIZE + 1].numpy()
    return np.mod(np.arctan2(s, c), 2 * np.pi)


def test_clock_block_is_sin_and_cos_after_the_study_layout():
    """The clock appends [sin, cos] of the phase after the study's 46 floats, which it leaves unchanged."""
    n = 3
    args = (np.zeros((n, 2)), np.zeros((n, observation.SENSOR_SIZE)), np.zeros((n, 8)), np.zeros((n, 8)),
            np.zeros((n, 10)), np.zeros((n, 4)))
    phase = np.array([0.0, np.pi / 2, 4.0])
    plain, clocked = observation.build_observation(*args), observation.build_observation(*args, phase)
    assert plain.shape == (n, observation.observation_size(False)) == (n, 46)
    assert clocked.shape == (n, observation.observation_size(True)) == (n, 48)
    np.testing.assert_array_equal(clocked[:, :46], plain)
    np.testing.assert_allclose(clocked[:, 46:], np.stack([np.sin(phase), np.cos(phase)], -1))


def test_env_with_a_clock_passes_the_spec_check_and_advances_the_phase_by_2_pi_f_dt():
    """check_env_specs holds at 48 floats, and after k steps the phase is phi_0 + 2 pi f k dt exactly (mod 2 pi)."""
    env = make_env(4, seed=3, config=CLOCKED)
    check_env_specs(env)
    assert env.observation_spec["observation"].shape[-1] == 48
    td = env.reset()
    phi0 = clock_phase(td["observation"])
    assert len(np.unique(np.round(phi0, 6))) == 4  # a random phase per robot at reset
    dt = CLOCKED.sim.control_dt_s
    for k in range(1, 8):
        td["action"] = torch.zeros(4, 8)
        td = env.step(td)["next"]
        expected = np.mod(phi0 + 2 * np.pi * CLOCK_HZ * k * dt, 2 * np.pi)
        diff = np.angle(np.exp(1j * (clock_phase(td["observation"]) - expected)))
        np.testing.assert_allclose(diff, 0.0, atol=1e-6)
    env.close()


def test_env_without_a_clock_keeps_the_study_observation():
    """gait_clock_hz 0 (the default) gives the study's 46-float observation."""
    env = make_env(2, config=dataclasses.replace(CLOCKED, gait_clock_hz=0.0))
    assert env.reset()["observation"].shape == (2, 46)
    env.close()


@pytest.fixture(scope="module")
def clocked_checkpoint(tmp_path_factory):
    """A smoke-preset checkpoint trained with the gait clock."""
    run_dir = tmp_path_factory.mktemp("clock") / "run"
    cfg = dataclasses.replace(smoke(), total_updates=1, checkpoint_every=1,
                              env=dataclasses.replace(smoke().env, gait_clock_hz=CLOCK_HZ))
    torch.manual_seed(0)
    train(cfg, run_dir, progress=False)
    return latest_checkpoint(run_dir)


def test_a_checkpoint_carries_its_clock_and_a_mismatch_is_refused(clocked_checkpoint, tmp_path):
    """load_policy reads the clock from the checkpoint's config; an obs size that contradicts it is refused."""
    policy = load_policy(clocked_checkpoint)
    assert gait_clock_hz(policy) == CLOCK_HZ and policy.obs_dim == 48
    assert policy(np.zeros((2, 48))).shape == (2, 8)
    state = torch.load(clocked_checkpoint, weights_only=False)
    state["config"]["env"]["gait_clock_hz"] = 0.0
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="gait_clock_hz"):
        load_policy(tmp_path / "bad.pt")


def test_evaluation_and_rollout_build_the_clocked_observation(clocked_checkpoint, tmp_path, capsys):
    """`evaluate` and `rollout` with a clocked checkpoint run (a 46-float env would fail the first matmul)."""
    from legrepurpose.cli import main

    assert main(["evaluate", "--policy", str(clocked_checkpoint), "--cells", "start", "--trials", "1",
                 "--designs", "2", "--seconds", "0.2", "--batch-robots", "4", "--out", str(tmp_path / "e"),
                 "--quiet"]) == 0
    assert (tmp_path / "e" / "trials.csv").exists()
    assert main(["rollout", "--policy", str(clocked_checkpoint), "--seconds", "0.2"]) == 0
    assert "mean r_v" in capsys.readouterr().out


def _telemetry() -> p.Telemetry:
    """A neutral telemetry sample: joints at 0, level, still."""
    return p.Telemetry(t_us=0, q_rad=(0.0,) * 8, dq_rad_per_s=(0.0,) * 8, current_a=(0.0,) * 8,
                       gyro_rad_per_s=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -1.0), battery_v=7.4, status=0)


def test_host_controller_gives_a_clocked_policy_its_clock(clocked_checkpoint):
    """On the host the clock starts at phase 0 and advances 2 pi f x 10 ms per policy step; the latency check
    feeds the policy an observation of its own size."""
    policy = resolve_policy(str(clocked_checkpoint))
    assert policy.gait_clock_hz == CLOCK_HZ and policy_latency_s(policy) > 0
    seen = []
    ctl = Controller(DESIGNS[2], lambda obs: (seen.append(obs.copy()), np.zeros((1, 8)))[1], 0.1, 0.0, -1.0, 0.0)
    ctl.clock_hz = CLOCK_HZ  # as if the callable had declared it
    for _ in range(3):
        ctl.step(_telemetry())
    phases = [np.mod(np.arctan2(o[0, 46], o[0, 47]), 2 * np.pi) for o in seen]
    np.testing.assert_allclose(phases, [2 * np.pi * CLOCK_HZ * 0.01 * k for k in range(3)], atol=1e-6)
    plain = Controller(DESIGNS[2], resolve_policy("zero"), 0.1, 0.0, -1.0, 0.0)
    assert plain.observation(_telemetry()).shape == (1, 46)
