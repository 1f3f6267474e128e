"""The batched TorchRL environment: robots of any of the designs under an external sagittal force.

`make_env(num_robots)` returns an `EnvBase` with batch size [num_robots];
robots are spread over several PyBullet clients (`robots_per_client` each).
Per-robot task inputs are read at reset from the input tensordict when
present (a curriculum or an evaluation sets them), else sampled:

- ``"design"`` int64 [n]: index into the design list;
- ``"force_application"`` float32 [n, 4]: px, pz (m, from the body centre), fx, fz (N), in the load frame
  (`legrepurpose.sim.load_frame`: the heading frame while upright, held while the robot is tipped);
- ``"velocity_command"`` float32 [n, 2]: vx (m/s), wz (rad/s).

An ``"action"`` [n, 8] is clipped to [-b, b] (b = `EnvConfig.action_bound`, the action spec's bounds) and sets
the joint targets nominal + `task.limits.ACTION_SCALE_RAD` x action, which the robot group clips to the joint
limits; the observation's last action is the clipped one.

Besides ``"observation"`` [n, 46] the env reports, per step, each reward
term under ``("reward_terms", name)``, the running episode mean of r_v
(``"episode_rv_mean"``), and metrics for evaluation: load-frame ``"vx"``,
``"wz"``, positive mechanical power ``"power"`` (W, all servos, the mean over the
step's substeps), the same at the step's last substep ``"power_step_end"``
(`task.metrics.POWER_SAMPLINGS`) and ``"abs_torque"`` [n, 8].
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..config import EnvConfig
from ..robot.design import DESIGNS, Design
from ..sim.bullet import new_client
from ..sim.floors import Terrain
from ..sim.robot_group import FOOT, HIP, N_JOINTS, RobotGroup, ServoParams
from ..task import commands, observation, rewards
from ..task.limits import ACTION_SCALE_RAD

HIP_WINDOW_STEPS = 100
"""Hip asymmetry is averaged over the last second."""
INFO_KEYS = ("episode_rv_mean", "vx", "wz", "power", "power_step_end")


class LegEnv(EnvBase):
    """Batched force-based locomotion env over PyBullet robot groups (see module docstring)."""

    batch_locked = True

    def __init__(self, num_robots: int, designs: list[Design] | None = None, seed: int = 0,
                 config: EnvConfig = EnvConfig(), device: str = "cpu", visuals: bool = False):
        super().__init__(batch_size=torch.Size([num_robots]), device=device)
        self.designs = list(DESIGNS if designs is None else designs)
        self.cfg, self.n = config, num_robots
        self.visuals = visuals  # URDF visual shapes, for rendering only; the physics is identical
        self.rng = np.random.default_rng(seed)
        self._design_vectors = np.stack([observation.design_vector(d) for d in self.designs])
        self._build_groups()
        self._init_state()
        self._make_specs()

    # ----- construction ------------------------------------------------------------------------
    def _build_groups(self) -> None:
        per = self.cfg.robots_per_client
        self.groups: list[RobotGroup] = []
        self.slices: list[slice] = []
        for start in range(0, self.n, per):
            stop = min(start + per, self.n)
            initial = [self.designs[i % len(self.designs)] for i in range(start, stop)]
            client = new_client()
            self.groups.append(RobotGroup(client, initial, self.cfg.sim, visuals=self.visuals))
            self.slices.append(slice(start, stop))

    def _init_state(self) -> None:
        n = self.n
        self.design_idx = np.array([i % len(self.designs) for i in range(n)])
        self.force_app = np.zeros((n, 4))
        self.vel_cmd = np.zeros((n, 2))
        self.last_action = np.zeros((n, N_JOINTS))
        self.steps = np.zeros(n, dtype=np.int64)
        self.latency = np.zeros(n)
        self.history = observation.SensorHistory(n)
        self.hip_window = np.zeros((n, HIP_WINDOW_STEPS, 4))
        self.rv_sum = np.zeros(n)
        self.clock_phase = np.zeros(n)

    def _make_specs(self) -> None:
        n, f32 = self.n, torch.float32
        scalar = Unbounded(shape=(n, 1), dtype=f32)
        terms = Composite({k: scalar.clone() for k in rewards.REWARD_WEIGHTS}, shape=(n,))
        self.observation_spec = Composite(
            observation=Unbounded(shape=(n, observation.observation_size(self.cfg.gait_clock_hz > 0)), dtype=f32),
            design=Categorical(len(self.designs), shape=(n,), dtype=torch.int64),
            force_application=Unbounded(shape=(n, 4), dtype=f32),
            velocity_command=Unbounded(shape=(n, 2), dtype=f32),
            reward_terms=terms,
            abs_torque=Unbounded(shape=(n, N_JOINTS), dtype=f32),
            **{k: scalar.clone() for k in INFO_KEYS},
            shape=(n,),
        )
        # The env clips to these bounds itself; the collector samples the actor's Gaussian and does not.
        bound = self.cfg.action_bound
        self.action_spec = Bounded(-bound, bound, shape=(n, N_JOINTS), dtype=f32)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=f32)
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool),
            shape=(n,),
        )

    def _set_seed(self, seed: int | None) -> None:
        """Re-seed and rebuild every PyBullet world from scratch (a reset must follow).

        A fresh world makes what follows depend on the seed alone (no contact
        caches or body ids carried over), which training uses for exact resume.
        Actions are sampled by the collector with torch's generator in this
        env's process, so it is seeded too.
        """
        self.rng = np.random.default_rng(seed)
        if seed is not None:
            torch.manual_seed(seed)
        if getattr(self, "groups", None):
            for g in self.groups:
                g.c.disconnect()
            self._build_groups()
            self._init_state()

    # ----- per-group helpers -------------------------------------------------------------------
    def _gather(self, fn) -> np.ndarray:
        return np.concatenate([fn(g) for g in self.groups])

    def _nominal(self) -> np.ndarray:
        return self._gather(lambda g: g.nominal)

    def _kinematics(self) -> dict[str, np.ndarray]:
        """True body kinematics of all robots (see `RobotGroup.kinematics`), concatenated over groups."""
        kins = [g.kinematics() for g in self.groups]
        return {k: np.concatenate([d[k] for d in kins]) for k in kins[0]}

    def _sensors(self, kin) -> np.ndarray:
        """[n, 22] true sensor readings: servo angles and speeds, gravity and gyro in the body frame."""
        q = self._gather(lambda g: g.servo_angles)
        dq = self._gather(lambda g: g.servo_speeds)
        return observation.sensor_vector(q, dq, kin["gravity"], kin["gyro"])

    def _noisy(self, sensors: np.ndarray) -> np.ndarray:
        if not self.cfg.randomization.sensor_noise:
            return sensors
        return sensors + self.rng.uniform(-1, 1, sensors.shape) * observation.SENSOR_NOISE

    def _observation(self) -> np.ndarray:
        r = self.cfg.randomization
        jitter = self.rng.uniform(-r.latency_jitter_s, r.latency_jitter_s, self.n)
        delayed = self.history.read(np.maximum(self.latency + jitter, 0.0))
        dv = self._design_vectors[self.design_idx]
        clock = self.clock_phase if self.cfg.gait_clock_hz > 0 else None
        return observation.build_observation(self.vel_cmd, delayed, self._nominal(), self.last_action, dv,
                                             self.force_app, clock)

    # ----- reset -------------------------------------------------------------------------------
    def _task_inputs(self, tensordict, ids: np.ndarray) -> None:
        design, force, cmd = commands.sample_task(len(ids), len(self.designs), self.rng, self.cfg.task_ranges)
        if tensordict is not None:
            if "design" in tensordict.keys():
                design = tensordict.get("design").cpu().numpy().reshape(-1)[ids]
            if "force_application" in tensordict.keys():
                force = tensordict.get("force_application").cpu().numpy().reshape(-1, 4)[ids]
            if "velocity_command" in tensordict.keys():
                cmd = tensordict.get("velocity_command").cpu().numpy().reshape(-1, 2)[ids]
        if np.any((design < 0) | (design >= len(self.designs))):
            raise ValueError(f"design: index outside the allowed range [0, {len(self.designs) - 1}]")
        self.design_idx[ids], self.force_app[ids], self.vel_cmd[ids] = design, force, cmd

    def _randomize(self, g: RobotGroup, local: np.ndarray) -> None:
        r, k = self.cfg.randomization, len(local)
        if r.terrain:
            tilt = self.rng.uniform(0, r.max_tilt_rad, k)
            direction = self.rng.uniform(-np.pi, np.pi, k)
            slope = np.tan(tilt)[:, None] * np.stack([np.cos(direction), np.sin(direction)], -1)
            terrain = Terrain(self.rng.uniform(*r.floor_friction, k), slope, self.rng.uniform(0, r.max_roughness_m, k))
            g.floor.set_terrain(local, terrain, self.rng)
        scales = self.rng.uniform(*r.servo_scale, (k, len(ServoParams.FIELDS), N_JOINTS))
        g.servo.set_scales(local, scales)
        if r.backlash_rad[1] > 0.0:  # drawn only when asked for, so that the default leaves the stream unchanged
            g.servo.backlash_rad[local] = self.rng.uniform(*r.backlash_rad, (k, N_JOINTS))

    def _reset(self, tensordict: TensorDict | None, **kwargs) -> TensorDict:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        ids = np.arange(self.n) if mask is None else np.flatnonzero(mask.reshape(self.n).cpu().numpy())
        self._task_inputs(tensordict, ids)
        r = self.cfg.randomization
        for g, sl in zip(self.groups, self.slices):
            glob = ids[(ids >= sl.start) & (ids < sl.stop)]
            if len(glob) == 0:
                continue
            local = glob - sl.start
            for i, gi in zip(local, glob):
                g.set_design(int(i), self.designs[self.design_idx[gi]])
            self._randomize(g, local)
            yaw = self.rng.uniform(-np.pi, np.pi, len(local)) if r.random_yaw else np.zeros(len(local))
            g.reset(local, yaw=yaw)
        self.latency[ids] = self.rng.uniform(*r.latency_s, len(ids))
        self.last_action[ids] = 0.0
        self.steps[ids] = 0
        self.rv_sum[ids] = 0.0
        self.clock_phase[ids] = self.rng.uniform(0.0, 2.0 * np.pi, len(ids)) if self.cfg.gait_clock_hz > 0 else 0.0
        hips = self._gather(lambda g: g.joint_pos[:, HIP])
        self.hip_window[ids] = hips[ids, None, :]
        sensors = self._sensors(self._kinematics())
        self.history.fill(ids, self._noisy(sensors[ids]))
        out = self._outputs(self._observation(), zeros=True)
        out.update(self._done_td(np.zeros(self.n, bool), np.zeros(self.n, bool)))
        return out

    # ----- step --------------------------------------------------------------------------------
    def _apply_wrench(self) -> None:
        wrenches = [g.load_wrench(self.force_app[sl]) for g, sl in zip(self.groups, self.slices)]
        force, moment = (np.concatenate([w[k] for w in wrenches]) for k in (0, 1))
        frac = self.cfg.randomization.disturbance_fraction
        if frac > 0:
            force = force + frac * np.linalg.norm(force, axis=-1, keepdims=True) * self.rng.uniform(-1, 1, force.shape)
            moment = moment + frac * np.linalg.norm(moment, axis=-1, keepdims=True) * self.rng.uniform(
                -1, 1, moment.shape)
        for g, sl in zip(self.groups, self.slices):
            g.set_wrench(force[sl], moment[sl])

    def _step(self, tensordict: TensorDict) -> TensorDict:
        bound = self.cfg.action_bound
        action = np.clip(tensordict.get("action").cpu().numpy().astype(float), -bound, bound)
        nominal = self._nominal()
        targets = nominal + ACTION_SCALE_RAD * action
        for g, sl in zip(self.groups, self.slices):
            g.set_targets(targets[sl])
        self._apply_wrench()
        for g in self.groups:
            g.step()
        self.steps += 1
        self.clock_phase = observation.advance_clock(self.clock_phase, self.cfg.gait_clock_hz,
                                                     self.cfg.sim.control_dt_s)
        kin = self._kinematics()
        sensors = self._sensors(kin)
        self.history.push(self._noisy(sensors))
        hips = sensors[:, HIP]
        self.hip_window = np.roll(self.hip_window, 1, axis=1)
        self.hip_window[:, 0] = hips
        terms, metrics = self._reward_terms(kin, action, targets)
        self.last_action = action
        weighted = rewards.weighted_terms(terms)
        reward = sum(weighted.values())
        self.rv_sum += terms["r_v"]
        up_z = kin["rot"][:, 2, 2]
        base = self._gather(lambda g: g.base_pos)
        origin = self._gather(lambda g: g.origins)
        terminated = commands.failed(base, up_z, hips, np.pi / 2, self.cfg.termination)
        truncated = ((self.steps >= self.cfg.episode_steps) | commands.off_patch(base, origin, self.cfg.termination))
        truncated &= ~terminated
        obs = self._observation()
        obs = np.where(np.isfinite(obs), obs, 0.0)
        out = self._outputs(obs, terms=terms, kin=metrics)
        reward = np.where(np.isfinite(reward), reward, 0.0)
        out.set("reward", torch.as_tensor(reward, dtype=torch.float32).reshape(-1, 1))
        out.update(self._done_td(terminated, truncated))
        return out

    def _reward_terms(self, kin, action, targets):
        v, wz, rot = kin["v_heading"], kin["wz"], kin["rot"]
        normals = np.concatenate([g.terrain.normals() for g in self.groups])
        normal_body = np.einsum("nji,nj->ni", rot, normals)
        torque = self._gather(lambda g: g.torque)
        power = self._gather(lambda g: g.mean_positive_power)
        terms = rewards.reward_terms(
            vx=v[:, 0], wz=wz, vz=v[:, 2], vel_cmd=self.vel_cmd, action=action, last_action=self.last_action,
            dt_s=self.cfg.sim.control_dt_s, floor_normal_body=normal_body, hip_window_mean=self.hip_window.mean(1),
            knee_target=targets[:, FOOT], knee_range=self._gather(lambda g: g.input_range),
            body_contacts=self._gather(lambda g: g.body_contacts()), torque=torque, power=power,
        )
        terms = {k: np.where(np.isfinite(t), t, 0.0) for k, t in terms.items()}
        power_end = self._gather(lambda g: g.step_end_positive_power).sum(-1)
        return terms, {"vx": v[:, 0], "wz": wz, "power": power.sum(-1), "power_step_end": power_end,
                       "torque": torque}

    # ----- output ------------------------------------------------------------------------------
    def _outputs(self, obs, terms=None, kin=None, zeros=False) -> TensorDict:
        n = self.n

        def col(x):
            return torch.as_tensor(np.asarray(x), dtype=torch.float32).reshape(n, -1)

        zero = np.zeros(n)
        terms = {k: zero for k in rewards.REWARD_WEIGHTS} if zeros else terms
        rv_mean = self.rv_sum / np.maximum(self.steps, 1)
        td = TensorDict({
            "observation": col(obs),
            "design": torch.tensor(self.design_idx, dtype=torch.int64),
            "force_application": col(self.force_app),
            "velocity_command": col(self.vel_cmd),
            "reward_terms": TensorDict({k: col(v) for k, v in terms.items()}, batch_size=[n]),
            "episode_rv_mean": col(rv_mean),
            "vx": col(zero if zeros else kin["vx"]),
            "wz": col(zero if zeros else kin["wz"]),
            "power": col(zero if zeros else kin["power"]),
            "power_step_end": col(zero if zeros else kin["power_step_end"]),
            "abs_torque": col(np.zeros((n, N_JOINTS)) if zeros else np.abs(kin["torque"])),
        }, batch_size=[n])
        return td

    def _done_td(self, terminated, truncated) -> dict:
        def flag(x):
            return torch.as_tensor(np.asarray(x, bool)).reshape(self.n, 1)

        return {"terminated": flag(terminated), "truncated": flag(truncated), "done": flag(terminated | truncated)}

    def _close(self, raise_if_closed: bool = True) -> None:
        """Disconnect every PyBullet client."""
        for g in getattr(self, "groups", []):
            try:
                g.c.disconnect()
            except Exception:  # already disconnected (pybullet.error)
                pass
        self.groups = []

    # ----- introspection -----------------------------------------------------------------------
    def robot(self, i: int) -> tuple[RobotGroup, int]:
        """(group, local index) of robot i, for tests and rendering."""
        for g, sl in zip(self.groups, self.slices):
            if sl.start <= i < sl.stop:
                return g, i - sl.start
        raise IndexError(f"robot index {i} outside [0, {self.n - 1}]")

    def masses(self) -> np.ndarray:
        """[n] total mass (kg) of each robot's current design."""
        return np.array([self.designs[d].total_mass_kg for d in self.design_idx])


def make_env(num_robots: int, designs: list[Design] | None = None, seed: int = 0, config: EnvConfig | None = None,
             **kwargs) -> LegEnv:
    """The batched env (see `LegEnv`); `config` defaults to the study's randomised task."""
    return LegEnv(num_robots, designs=designs, seed=seed, config=config or EnvConfig(), **kwargs)
