"""Contract tests of the batched env: specs, determinism, resets, memory, reward terms, applied wrench, done flags."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pybullet as pb
import pytest
import torch
from conftest import foot_depth_m
from tensordict import TensorDict
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs

from legrepurpose.config import EnvConfig, Randomization, SimConfig, TaskRanges, Termination
from legrepurpose.envs.leg_env import make_env
from legrepurpose.robot.design import DESIGNS
from legrepurpose.task import observation, rewards

QUIET = EnvConfig(randomization=Randomization.none())
"""No randomisation at all: level floors, no noise, no latency, no disturbance, yaw 0."""
G = 9.81


def task_td(design=None, force=None, command=None) -> TensorDict:
    """A reset tensordict carrying the given task inputs (design [n], force [n, 4], command [n, 2])."""
    entries = {}
    if design is not None:
        entries["design"] = torch.as_tensor(design, dtype=torch.int64)
    if force is not None:
        entries["force_application"] = torch.as_tensor(force, dtype=torch.float32)
    if command is not None:
        entries["velocity_command"] = torch.as_tensor(command, dtype=torch.float32)
    n = len(next(iter(entries.values())))
    return TensorDict(entries, batch_size=[n])


def random_actions(steps: int, n: int, seed: int = 0) -> torch.Tensor:
    """[steps, n, 8] actions uniform in [-1, 1] from their own generator."""
    return torch.rand(steps, n, 8, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def run(env, td, actions) -> list[TensorDict]:
    """Step the env through actions [T, n, 8] from td (no auto-reset); returns each step's "next" tensordict."""
    out = []
    for a in actions:
        td["action"] = a
        td = env.step(td)["next"]
        out.append(td)
    return out


def zero_steps(env, td, steps: int) -> list[TensorDict]:
    """`run` with zero actions."""
    return run(env, td, torch.zeros(steps, env.n, 8))


def sim_state(env, i: int) -> dict[str, np.ndarray]:
    """Everything that defines robot i's physical and bookkeeping state (PyBullet and numpy)."""
    g, j = env.robot(i)
    b, cid = g.bodies[j], g.cid
    pos, orn = pb.getBasePositionAndOrientation(b, physicsClientId=cid)
    lin, ang = pb.getBaseVelocity(b, physicsClientId=cid)
    joints = pb.getJointStates(b, list(range(pb.getNumJoints(b, physicsClientId=cid))), physicsClientId=cid)
    state = {"pose": np.r_[pos, orn], "velocity": np.r_[lin, ang], "joints": np.array([s[:2] for s in joints]),
             "floor_pose": np.r_[pb.getBasePositionAndOrientation(g.floor.bodies[j], physicsClientId=cid)[0]],
             "heights": g.floor.heights[j].copy(), "friction": g.terrain.friction[j].copy()}
    for name in ("knee", "knee_speed", "q_des", "nominal", "moment_arm", "k_series"):
        state[name] = getattr(g, name)[j].copy()
    for name in g.servo.FIELDS:
        state[f"servo_{name}"] = getattr(g.servo, name)[j].copy()
    for name in ("design_idx", "force_app", "vel_cmd", "last_action", "steps", "latency", "hip_window", "rv_sum"):
        state[name] = np.array(getattr(env, name)[i], copy=True)
    state["history"] = env.history.buf[i].copy()
    return state


def assert_same_state(a: dict, b: dict, what: str) -> None:
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what}: {key} changed")


def lift(env, i: int, yaw: float, height_m: float = 0.5) -> None:
    """Switch gravity off in robot i's world and place it level at heading `yaw`, `height_m` above its floor."""
    g, j = env.robot(i)
    g.c.setGravity(0, 0, 0)
    g.reset([j], yaw=[yaw], clearance_m=height_m)


def momentum(env, i: int) -> np.ndarray:
    """[3] linear momentum (kg m/s, world) of robot i: the sum of m v over its links."""
    g, j = env.robot(i)
    b, cid = g.bodies[j], g.cid
    p = pb.getDynamicsInfo(b, -1, physicsClientId=cid)[0] * np.array(pb.getBaseVelocity(b, physicsClientId=cid)[0])
    for k in range(pb.getNumJoints(b, physicsClientId=cid)):
        m = pb.getDynamicsInfo(b, k, physicsClientId=cid)[0]
        p += m * np.array(pb.getLinkState(b, k, computeLinkVelocity=1, physicsClientId=cid)[6])
    return p


def heading_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------- specs and determinism

def test_check_env_specs_serial():
    """make_env(4) passes TorchRL's check_env_specs (specs match what reset and step return)."""
    env = make_env(4, config=EnvConfig(robots_per_client=2))
    check_env_specs(env)
    env.close()


def test_check_env_specs_parallel():
    """ParallelEnv(2, partial(make_env, 2)) builds in spawned workers and passes check_env_specs."""
    env = ParallelEnv(2, functools.partial(make_env, 2), mp_start_method="spawn")
    try:
        check_env_specs(env)
        assert env.batch_size == torch.Size([2, 2])
    finally:
        env.close()


def test_same_seed_gives_the_same_rollout():
    """Two fresh envs with the same seed and actions give identical tensors (full randomisation, auto-resets);
    another seed gives a different rollout."""
    actions = random_actions(40, 4, seed=5)

    def rollout(seed):
        env = make_env(4, seed=seed, config=EnvConfig(robots_per_client=2))
        replay = iter(actions)
        out = env.rollout(len(actions), policy=lambda td: td.set("action", next(replay)), break_when_any_done=False)
        env.close()
        return out

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["next", "observation"], c["next", "observation"])


# ---------------------------------------------------------------- resets

def test_partial_reset_leaves_other_robots_untouched():
    """A reset of robot 0 alone (with a design change, which reloads its body) changes nothing of robots 1-3:
    their PyBullet state, servo, terrain and env bookkeeping are bit-identical before and after."""
    env = make_env(4, seed=2, config=EnvConfig(robots_per_client=2))
    td = env.reset()
    td = run(env, td, random_actions(10, 4, seed=1))[-1]
    before = {i: sim_state(env, i) for i in range(1, 4)}
    new_design = (int(env.design_idx[0]) + 1) % len(DESIGNS)
    reset = task_td(design=[new_design, 0, 0, 0], force=np.zeros((4, 4)), command=np.zeros((4, 2)))
    reset["_reset"] = torch.tensor([[True], [False], [False], [False]])
    out = env.reset(reset)
    for i in range(1, 4):
        assert_same_state(before[i], sim_state(env, i), f"robot {i}")
    # (For robots not in "_reset", TorchRL's reset returns the input tensordict's values, by its contract.)
    assert int(out["design"][0]) == env.design_idx[0] == new_design and env.steps[0] == 0
    np.testing.assert_array_equal(env.force_app[0], 0.0)


def test_partial_reset_does_not_change_other_robots_trajectories():
    """Without randomisation, robots 1-3 move as in a twin env where robot 0 was not reset: bit for bit, except for
    the solver's order. Robot 0's new design is a new body; Bullet removes the old one's joint motors by swapping
    the last motors of the world into their places, so a robot loaded after it has its hips' friction motors
    solved in another order, which moves it by the solver's tolerance (measured: 1e-7 m, 3e-5 rad in 10 steps)."""
    a, b = make_env(4, config=QUIET), make_env(4, config=QUIET)
    force = np.tile([0.05, 0.0, -1.0, 0.5], (4, 1))
    ta, tb = a.reset(task_td(force=force)), b.reset(task_td(force=force))
    actions = random_actions(20, 4, seed=7) * 0.3
    ta, tb = run(a, ta, actions[:10])[-1], run(b, tb, actions[:10])[-1]
    reset = task_td(design=[(int(a.design_idx[0]) + 3) % len(DESIGNS), 0, 0, 0], force=force)
    reset["_reset"] = torch.tensor([[True], [False], [False], [False]])
    ta = a.reset(reset)
    ra, rb = run(a, ta, actions[10:]), run(b, tb, actions[10:])
    for i in range(1, 4):
        sa, sb = sim_state(a, i), sim_state(b, i)
        if sa["pose"].tolist() == sb["pose"].tolist():
            assert_same_state(sb, sa, f"robot {i} after the twin's partial reset")
            assert torch.equal(ra[-1]["observation"][i], rb[-1]["observation"][i])
            continue
        # Its motors were reordered (the docstring): the same motion to the solver's tolerance, the rest exact.
        assert i == 3, f"robot {i}: only the last-loaded robot's motors are reordered"
        for key, tol in (("pose", 1e-6), ("velocity", 1e-4), ("joints", 1e-3)):
            np.testing.assert_allclose(sa[key], sb[key], atol=tol, err_msg=f"robot {i}: {key}")
        for key, tol in (("knee", 1e-6), ("knee_speed", 1e-3)):
            np.testing.assert_allclose(sa[key], sb[key], atol=tol, err_msg=f"robot {i}: {key}")
        physical = ("pose", "velocity", "joints", "knee", "knee_speed", "history", "rv_sum", "last_action",
                    "hip_window")
        assert_same_state({k: v for k, v in sb.items() if k not in physical}, sa, f"robot {i}'s bookkeeping")


def test_returned_tensors_never_share_memory_with_later_steps():
    """No tensor returned by reset or step is changed by later steps or resets (every output is a fresh copy)."""
    env = make_env(3, seed=1, config=EnvConfig(robots_per_client=2))
    first = env.reset(task_td(design=[0, 1, 2]))
    outputs = [(first, first.clone())]
    for nxt in run(env, first, random_actions(3, 3)):
        outputs.append((nxt, nxt.clone()))
    env.reset(task_td(design=[5, 6, 7], force=np.ones((3, 4)), command=np.full((3, 2), 0.1)))
    run(env, env.reset(), random_actions(2, 3, seed=2))
    for k, (td, copy) in enumerate(outputs):
        for key in copy.keys(True, True):
            assert torch.equal(td[key], copy[key]), f"output {k}: {key} was changed by a later step or reset"


def test_observations_never_share_memory_between_steps():
    """The "observation" tensor of one step is not changed by later steps or resets, nor aliased with another."""
    env = make_env(3, seed=1, config=EnvConfig(robots_per_client=2))
    td = env.reset()
    kept = [(td["observation"], td["observation"].clone())]
    for nxt in run(env, td, random_actions(4, 3)):
        kept.append((nxt["observation"], nxt["observation"].clone()))
    env.reset(task_td(design=[5, 6, 7], force=np.ones((3, 4)), command=np.full((3, 2), 0.1)))
    for k, (obs, copy) in enumerate(kept):
        assert torch.equal(obs, copy), f"observation of step {k} changed later"
    pointers = {obs.untyped_storage().data_ptr() for obs, _ in kept}
    assert len(pointers) == len(kept)


def test_no_observation_entry_is_constant_over_a_random_rollout():
    """Each of the 46 observation entries varies over a short random rollout of all 15 designs."""
    env = make_env(15, seed=3, config=EnvConfig(robots_per_client=8))
    td = env.reset(task_td(design=np.arange(15)))
    obs = [td["observation"]] + [n["observation"] for n in run(env, td, random_actions(15, 15, seed=3))]
    std = torch.cat(obs).std(0)
    names = {i: f"{k}[{i - s.start}]" for k, s in observation.SLICES.items() for i in range(s.start, s.stop)}
    constant = [names[i] for i in torch.nonzero(std == 0).ravel().tolist()]
    assert not constant, f"constant observation entries: {constant}"


def test_task_inputs_given_at_reset_appear_in_the_output():
    """Design, force application and command given at reset are echoed in the output, scaled into the
    observation, and kept through steps; masses follow the designs."""
    design = [4, 11, 14]
    force = [[0.1, -0.05, 3.0, -2.0], [-0.15, 0.075, -4.0, 4.0], [0.0, 0.0, 0.5, 0.0]]
    command = [[-0.2, 0.1], [0.3, -0.3], [-0.1, 0.0]]
    env = make_env(3, config=EnvConfig(robots_per_client=2))
    td = env.reset(task_td(design, force, command))
    for out in (td, zero_steps(env, td, 2)[-1]):
        assert out["design"].tolist() == design
        torch.testing.assert_close(out["force_application"], torch.tensor(force))
        torch.testing.assert_close(out["velocity_command"], torch.tensor(command))
        obs = out["observation"].numpy()
        np.testing.assert_allclose(obs[:, observation.SLICES["velocity_command"]],
                                   np.array(command) * observation.COMMAND_SCALE, rtol=1e-6)
        np.testing.assert_allclose(obs[:, observation.SLICES["force_application"]],
                                   np.clip(np.array(force) * observation.FORCE_SCALE, -3, 3), rtol=1e-6)
        dv = np.stack([observation.design_vector(DESIGNS[d]) for d in design])
        np.testing.assert_allclose(obs[:, 32:42], np.clip(dv, -3, 3), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(env.masses(), [DESIGNS[d].total_mass_kg for d in design])


def test_default_reset_samples_the_full_box_with_vx_opposite_to_fx():
    """Without given inputs, resets draw [px, pz, fx, fz] over the whole box +-[0.15, 0.075, 4, 4], commands
    with |vx| <= 0.3, |wz| <= 0.3 and vx opposite in sign to fx, and designs over all 15."""
    env = make_env(16, seed=4)
    force, command, design = [], [], []
    for _ in range(4):
        td = env.reset()
        # clone: keep this reset's values independent of later ones
        force.append(td["force_application"].clone().numpy())
        command.append(td["velocity_command"].clone().numpy())
        design.append(td["design"].clone().numpy())
    force, command, design = np.concatenate(force), np.concatenate(command), np.concatenate(design)
    box = np.array(TaskRanges().force_box)
    np.testing.assert_array_equal(box, [0.15, 0.075, 4.0, 4.0])
    assert (np.abs(force) <= box + 1e-6).all()
    assert (force.max(0) > 0.8 * box).all() and (force.min(0) < -0.8 * box).all(), "the box is not covered"
    assert (np.abs(command) <= 0.3 + 1e-6).all()
    assert (command[:, 0] * force[:, 2] <= 0).all(), "vx must be opposite in sign to fx"
    assert len(np.unique(design)) >= 12 and design.min() >= 0 and design.max() < len(DESIGNS)


# ---------------------------------------------------------------- reward terms in closed form

def test_reward_terms_closed_form():
    """Each term of rewards.reward_terms on hand-made inputs equals its hand-computed value."""
    n = 1
    terms = rewards.reward_terms(
        vx=np.array([0.1]), wz=np.array([0.1]), vz=np.array([0.2]), vel_cmd=np.array([[0.2, 0.0]]),
        action=np.array([[0.01, 0, 0, 0, 0, 0, 0, -0.02]]), last_action=np.zeros((n, 8)), dt_s=0.01,
        floor_normal_body=np.array([[0.0, 0.1, np.sqrt(0.99)]]),
        hip_window_mean=np.array([[0.1, -0.1, 0.05, 0.05]]),
        knee_target=np.array([[-0.1, 0.5, 1.2, 0.3]]), knee_range=np.ones((n, 4)),
        body_contacts=np.array([2.0]), torque=np.full((n, 8), 0.1), power=np.full((n, 8), 0.5),
    )
    expected = {
        "r_v": 2 * np.exp(-25 * (0.1**2 + 0.1**2)),  # 1.2131
        "vertical_speed": 0.04,
        "action_rate": 1.0**2 + 2.0**2,  # rates 1 and 2 per second
        "roll": 0.01,
        "hip_asymmetry": 0.2**2 + 0.0,
        "knee_range": 0.1**2 + 0.2**2,  # 0.1 below 0, 0.2 beyond the range
        "contacts": 2.0,
        "torque": 8 * 0.01,
        "power": 8 * 0.5,
    }
    assert set(terms) == set(expected) == set(rewards.REWARD_WEIGHTS)
    for k, v in expected.items():
        np.testing.assert_allclose(terms[k], [v], rtol=1e-12, err_msg=k)
    weighted = rewards.weighted_terms(terms)
    np.testing.assert_allclose(weighted["knee_range"], [-3.0])  # -100 x 0.05 = -5, clipped
    np.testing.assert_allclose(weighted["vertical_speed"], [-0.2])
    np.testing.assert_allclose(weighted["power"], [-0.08])


def test_velocity_reward_peaks_at_the_command():
    """r_v is 2 on the command and 2 exp(-25 d^2) off it (d = 0.2 gives 2 exp(-1))."""
    np.testing.assert_allclose(rewards.velocity_reward(0.2, -0.1, 0.2, -0.1), 2.0)
    np.testing.assert_allclose(rewards.velocity_reward(0.0, 0.0, 0.2, 0.0), 2 * np.exp(-1.0))
    np.testing.assert_allclose(rewards.velocity_reward(0.0, 0.2, 0.0, 0.0), 2 * np.exp(-1.0))


def test_weighted_terms_clip_at_plus_minus_three():
    """Weighted terms are clipped to +-3 in both directions; values inside pass unchanged."""
    raw = {"r_v": np.array([4.0, 1.5]), "contacts": np.array([10.0, 1.0]), "torque": np.array([100.0, 2.0])}
    w = rewards.weighted_terms(raw)
    np.testing.assert_allclose(w["r_v"], [3.0, 1.5])
    np.testing.assert_allclose(w["contacts"], [-3.0, -1.0])
    np.testing.assert_allclose(w["torque"], [-3.0, -1.0])


def test_env_reward_is_the_sum_of_clipped_weighted_terms():
    """The env's reward equals the sum over its logged ("reward_terms", k) of clip(weight x term, +-3)."""
    env = make_env(4, seed=6, config=EnvConfig(robots_per_client=2))
    for nxt in run(env, env.reset(), random_actions(10, 4, seed=6)):
        terms = {k: nxt["reward_terms", k].numpy().astype(float) for k in rewards.REWARD_WEIGHTS}
        expected = sum(rewards.weighted_terms(terms).values())
        np.testing.assert_allclose(nxt["reward"].numpy(), expected, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- the wrench given at reset

FORCE_CASES = [  # px, pz, fx, fz
    [0.0, 0.0, 2.0, 0.0],
    [0.0, 0.0, 0.0, -3.0],
    [0.0, 0.0, -1.5, 2.5],
]


def test_force_given_at_reset_accelerates_the_lifted_robot_at_f_over_m_along_the_heading():
    """With gravity off and the robot in the air at a random yaw, its momentum grows at exactly the force given
    at reset, turned into the heading frame: a = F / m (total mass); the reported heading-frame vx follows."""
    rng = np.random.default_rng(11)
    yaws = rng.uniform(-np.pi, np.pi, len(FORCE_CASES))
    env = make_env(len(FORCE_CASES), config=QUIET)
    td = env.reset(task_td(design=[2, 9, 13], force=FORCE_CASES, command=np.zeros((3, 2))))
    for i, yaw in enumerate(yaws):
        lift(env, i, yaw)
    steps = 20
    out = zero_steps(env, td, steps)[-1]
    t = steps * env.cfg.sim.control_dt_s
    masses = env.masses()
    for i, (yaw, (_, _, fx, fz)) in enumerate(zip(yaws, FORCE_CASES)):
        expected_v = heading_rotation(yaw) @ np.array([fx, 0.0, fz]) / masses[i] * t
        np.testing.assert_allclose(momentum(env, i) / masses[i], expected_v, atol=0.01 * np.abs(expected_v).max(),
                                   err_msg=f"robot {i}: centre-of-mass velocity")
        # The reported vx is the body's (not the centre of mass's) speed along the heading; the servo-held legs lag
        # the pushed body by a few per cent.
        g, j = env.robot(i)
        body_vx = (heading_rotation(yaw).T @ g.base_vel[j])[0]
        assert float(out["vx"][i]) == pytest.approx(body_vx, abs=1e-6)
        assert body_vx == pytest.approx(fx / masses[i] * t, abs=0.1 * max(abs(fx), 1.0) * t / masses[i])


def test_moment_of_an_offset_force_spins_the_robot_in_the_right_sense():
    """A force at p in the heading frame adds the moment p x f: an upward push in front (px > 0, fz > 0) lifts
    the nose, a forward push above the centre (pz > 0, fx > 0) dips it; the spin is about the heading's y axis."""
    cases = [[0.1, 0.0, 0.0, 2.0], [0.0, 0.05, 2.0, 0.0], [-0.1, 0.0, 0.0, 2.0]]
    nose_up = [True, False, False]
    yaws = np.random.default_rng(12).uniform(-np.pi, np.pi, len(cases))
    env = make_env(len(cases), config=QUIET)
    td = env.reset(task_td(design=[0, 0, 0], force=cases, command=np.zeros((3, 2))))
    for i, yaw in enumerate(yaws):
        lift(env, i, yaw)
    nose0 = np.array([env.robot(i)[0].kinematics()["rot"][env.robot(i)[1], 2, 0] for i in range(3)])
    zero_steps(env, td, 10)
    for i, (yaw, (px, pz, fx, fz)) in enumerate(zip(yaws, cases)):
        g, j = env.robot(i)
        omega = heading_rotation(yaw).T @ g.base_ang_vel[j]
        assert np.sign(omega[1]) == np.sign(pz * fx - px * fz), f"robot {i}: spin {omega}"
        assert abs(omega[1]) > 10 * max(abs(omega[0]), abs(omega[2])), f"robot {i}: spin axis {omega}"
        nose = g.kinematics()["rot"][j, 2, 0]
        assert (nose > nose0[i]) == nose_up[i], f"robot {i}: nose height {nose0[i]:.4f} -> {nose:.4f}"


def test_heading_frame_follows_the_robots_yaw():
    """Turn one robot to several yaws, moving along its own body x (and up, and sideways): the reported "vx" is
    the speed along its heading, "wz" the world yaw rate."""
    env = make_env(1, config=QUIET)
    td = env.reset(task_td(design=[5], force=np.zeros((1, 4)), command=np.zeros((1, 2))))
    g, j = env.robot(0)
    for yaw in (0.0, 1.0, 2.5, -2.0, -0.4):
        lift(env, 0, yaw)
        heading, side = heading_rotation(yaw)[:, 0], heading_rotation(yaw)[:, 1]
        for velocity, expected in ((0.25 * heading, 0.25), (0.1 * side + 0.1 * np.array([0, 0, 1]), 0.0)):
            g.c.resetBaseVelocity(g.bodies[j], velocity.tolist(), [0.0, 0.0, 0.2])
            td = zero_steps(env, td, 1)[-1]
            assert float(td["vx"][0]) == pytest.approx(expected, abs=2e-3), f"yaw {yaw}, velocity {velocity}"
            assert float(td["wz"][0]) == pytest.approx(0.2, abs=2e-3)


# ---------------------------------------------------------------- done flags

def _flip(env, robot: int) -> None:
    g, j = env.robot(robot)
    pos = (g.origins[j] + [0, 0, 0.3]).tolist()
    g.c.resetBasePositionAndOrientation(g.bodies[j], pos, pb.getQuaternionFromEuler([np.pi, 0, 0]))


def test_flipped_robot_carries_on_penalised():
    """As in the study, a flipped robot is not a failure: its episode goes on (no done flag), and once it lies
    on its back the body-contact penalty applies to it alone."""
    env = make_env(4, config=QUIET)
    td = env.reset(TensorDict({"force_application": torch.zeros(4, 4)}, [4]))
    _flip(env, 2)
    steps = zero_steps(env, td, 60)
    assert not any(s["done"].any() for s in steps)
    contacts = torch.stack([s["reward_terms", "contacts"].ravel() for s in steps[-10:]])
    assert (contacts[:, 2] > 0).all() and (contacts[:, [0, 1, 3]] == 0).all()


def test_termination_of_one_robot_flags_only_that_robot():
    """With `end_on_flip`, a robot turned upside down terminates alone: the others carry on, the batch does not
    crash, and a partial reset brings it back upright."""
    env = make_env(4, config=dataclasses.replace(QUIET, termination=Termination(end_on_flip=True)))
    td = env.reset()
    _flip(env, 2)
    td = zero_steps(env, td, 1)[-1]
    assert td["terminated"].ravel().tolist() == [False, False, True, False]
    assert td["done"].ravel().tolist() == [False, False, True, False]
    assert not td["truncated"].any()
    assert torch.isfinite(td["observation"]).all() and torch.isfinite(td["reward"]).all()
    td["_reset"] = td["done"].clone()
    td = env.reset(td)
    assert env.steps.tolist() == [1, 1, 0, 1]
    td = zero_steps(env, td, 1)[-1]
    assert not td["done"].any()
    assert env.robot(2)[0].kinematics()["rot"][env.robot(2)[1], 2, 2] > 0.9


def test_leaving_the_floor_patch_truncates():
    """A robot beyond `max_patch_radius_m` from its patch centre is truncated (bootstrapped), not terminated,
    like the study's out-of-bounds; the others carry on."""
    env = make_env(3, config=QUIET)
    td = env.reset()
    g, j = env.robot(1)
    pos, orn = g.c.getBasePositionAndOrientation(g.bodies[j])
    g.c.resetBasePositionAndOrientation(g.bodies[j], [pos[0] + 1.9, pos[1], pos[2]], orn)
    td = zero_steps(env, td, 1)[-1]
    assert td["truncated"].ravel().tolist() == [False, True, False]
    assert not td["terminated"].any()


def test_episodes_truncate_after_episode_steps():
    """Episodes are truncated (not terminated) after `episode_steps` (500 by default), counted per robot."""
    assert EnvConfig().episode_steps == 500
    env = make_env(2, config=EnvConfig(episode_steps=5, randomization=Randomization.none()))
    td = env.reset()
    flags = []
    for step in range(8):
        td = zero_steps(env, td, 1)[-1]
        flags.append(td["truncated"].ravel().tolist())
        assert not td["terminated"].any()
        if step == 1:  # robot 0 restarts after 2 steps
            td["_reset"] = torch.tensor([[True], [False]])
            td = env.reset(td)
        if td["truncated"].any():
            td["_reset"] = td["truncated"].clone()
            td = env.reset(td)
    truncated_at = {r: [s + 1 for s, f in enumerate(flags) if f[r]] for r in range(2)}
    assert truncated_at == {0: [7], 1: [5]}


def trot_actions(steps: int, direction: np.ndarray, hz: float = 4.0, hip: float = 0.6, knee: float = 0.5):
    """[steps, n, 8] open-loop trot: diagonal pairs (FL+RR, FR+RL) half a period apart, hips swinging
    hip x sin(phase), knees knee x sin(phase + direction x pi / 2): the knee's quarter-period lead or lag
    decides which half of the hip swing the foot is loaded in, hence the walking direction (+1 or -1 per robot)."""
    t = np.arange(steps)[:, None, None] * 0.01
    phase = 2 * np.pi * hz * t + np.array([0.0, np.pi, np.pi, 0.0])
    lead = np.asarray(direction, float)[None, :, None] * np.pi / 2
    a = np.empty((steps, len(direction), 8))
    a[..., 0::2] = hip * np.sin(phase)
    a[..., 1::2] = knee * np.sin(phase + lead)
    return torch.as_tensor(a, dtype=torch.float32)


def test_an_open_loop_trot_walks_both_ways():
    """Walking is physically reachable in the model: an open-loop 4 Hz trot within the action range moves each of
    the paper's three hardware designs (2, 8, 11) faster than 0.1 m/s, forward with the knee leading and backward
    with it lagging (the learned policy's task is reachable; friction and contacts propel the body)."""
    designs = [2, 8, 11]
    direction = np.array([1.0, -1.0] * len(designs))
    env = make_env(6, config=QUIET)
    td = env.reset(task_td(design=np.repeat(designs, 2), force=np.zeros((6, 4)), command=np.zeros((6, 2))))
    vx = torch.stack([o["vx"].ravel() for o in run(env, td, trot_actions(300, direction))])[100:].mean(0).numpy()
    env.close()
    assert np.all(vx * direction > 0.1), dict(zip(np.repeat(designs, 2).tolist(), np.round(vx, 3)))


def test_env_on_box_floors_draws_rough_floors_under_the_feet():
    """Box floors with the study's randomisation: the env builds and steps, each robot's floor is re-drawn at
    reset with roughness (up to 1 cm) and tilt, and the feet stand on plates lying on that rough floor (each foot
    within 0.5 mm of the plane under it after 0.5 s of zero action and no force)."""
    env = make_env(4, seed=0, config=EnvConfig(sim=SimConfig.for_floor("box")))
    td = env.rollout(10, break_when_any_done=False)
    assert torch.isfinite(td["next", "reward"]).all()
    zero_steps(env, env.reset(task_td(design=[0, 2, 8, 11], force=np.zeros((4, 4)), command=np.zeros((4, 2)))), 50)
    for g in env.groups:
        assert g.cfg.floor == "box" and np.all(g.terrain.roughness_m > 0) and np.all(g.terrain.slope != 0)
        assert np.ptp(g.floor.heights[0] - g.floor.heights[0].mean()) > 0.5 * g.terrain.roughness_m[0]
        gap = -foot_depth_m(g)
        assert np.all(np.abs(gap) < 5e-4), np.round(gap * 1e3, 2)
    env.close()


# ---------------------------------------------------------------- the action bound

def _stepped(bound: float, actions: torch.Tensor) -> tuple[list[TensorDict], np.ndarray]:
    """(each step's "next" tensordict, the group's q_des [T, n, 8] after each step) of a quiet 2-robot env with
    `EnvConfig.action_bound` = bound driven through actions [T, 2, 8] from a fixed reset."""
    env = make_env(2, config=dataclasses.replace(QUIET, action_bound=bound))
    td = env.reset(task_td(design=[0, 11], force=np.zeros((2, 4)), command=np.zeros((2, 2))))
    out, q_des = [], []
    for a in actions:
        td["action"] = a
        td = env.step(td)["next"]
        out.append(td.clone())  # before the next action (and step) is written into it
        q_des.append(np.concatenate([g.q_des for g in env.groups]))
    env.close()
    return out, np.stack(q_des)


def test_the_action_bound_only_clips_the_action():
    """With the default bound (1) actions beyond +-1 give the bit-identical trajectory of the same actions clipped
    to [-1, 1] by hand, and a bound of 2 with actions inside [-1, 1] gives that trajectory too: the bound changes
    the clip and nothing else; the spec's bounds are [-b, b]."""
    wide = random_actions(15, 2, seed=3) * 2.0
    clipped = wide.clamp(-1.0, 1.0)
    (a, qa), (b, qb), (c, qc) = _stepped(1.0, wide), _stepped(1.0, clipped), _stepped(2.0, clipped)
    assert np.array_equal(qa, qb) and np.array_equal(qa, qc)
    for x, y, z in zip(a, b, c):
        for key in x.keys(True, True):
            assert torch.equal(x[key], y[key]) and torch.equal(x[key], z[key]), key
    for bound in (1.0, 2.0):
        env = make_env(1, config=dataclasses.replace(QUIET, action_bound=bound))
        spec = env.full_action_spec[env.action_key]
        assert float(spec.space.low.min()) == float(spec.space.low.max()) == -bound
        assert float(spec.space.high.min()) == float(spec.space.high.max()) == bound
        env.close()


def test_targets_with_bound_2_are_nominal_plus_half_a_radian_per_unit_action_up_to_the_bound():
    """Closed form, bound 2: a hip action of 1.5 sets q_des = nominal + 0.75 rad, 3.0 and -3.0 are clipped to
    nominal +-1.0 rad (2 x ACTION_SCALE_RAD), a knee action of 3 is clipped to the bound and then to the knee's
    joint limit (its input range); the observation's last action is the action clipped to [-2, 2]."""
    action = torch.tensor([[1.5, 0.0, 3.0, 0.0, -3.0, 0.0, 0.0, 3.0]] * 2)
    out, q_des = _stepped(2.0, action[None])
    env = make_env(2, config=dataclasses.replace(QUIET, action_bound=2.0))
    env.reset(task_td(design=[0, 11], force=np.zeros((2, 4)), command=np.zeros((2, 2))))
    nominal, upper = env._nominal(), np.concatenate([g.upper for g in env.groups])
    env.close()
    expected = nominal + np.array([0.75, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 1.0])
    expected[:, 7] = np.minimum(expected[:, 7], upper[:, 7])
    assert np.all(nominal[:, 7] + 1.0 > upper[:, 7])  # so the knee shows the joint-limit clip
    np.testing.assert_allclose(q_des[0], expected, rtol=0, atol=1e-15)
    last = out[0]["observation"][:, observation.SLICES["last_action"]].numpy()
    np.testing.assert_array_equal(last, np.clip(action.numpy(), -2.0, 2.0))


def test_check_env_specs_with_a_wider_bound():
    """make_env with action_bound 3 passes check_env_specs (its random actions fill [-3, 3])."""
    env = make_env(2, config=EnvConfig(robots_per_client=2, action_bound=3.0))
    check_env_specs(env)
    env.close()
