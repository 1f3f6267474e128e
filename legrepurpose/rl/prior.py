"""A scripted trot prior, and behaviour cloning of it into the actor (a warm start for PPO; beyond the paper).

Why: the study trained from scratch for 1.5e10 samples. On a 2-core machine
a few hours of training reach about 1e7, and every from-scratch run we made
(`results/training_runs/`) settled on standing still, although an open-loop
trot earns about twice the per-step reward of standing (the calibration
below measures it). So we start PPO from a policy that already walks:

1. `calibrate` sweeps, per design and in the full randomised env, a grid of
   signed trot amplitudes for the left and the right legs (positive: the
   knee leads the hip, forward; negative: backward) and records the mean
   heading-frame speeds vx and wz and the mean of the other reward terms;
2. `GaitPrior` picks, per episode, the amplitude pair whose interpolated
   outcome maximises the expected reward for the commanded (vx, wz), and
   plays that trot open-loop on the gait clock (the same patterns as
   `policy.GaitBasisHead`'s exploration);
3. `demonstrations` rolls the prior out (with small action noise, so the
   states it visits are not only its own) and `behaviour_clone` fits the
   actor's mean to the prior's actions by least squares.

PPO (`train --init-actor`) then improves on the prior with the study's
reward and curriculum; the prior is used for nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from ..config import SETTLE_STEPS, EnvConfig, WarmStartConfig
from ..task import rewards
from ..task.observation import OBS_SIZE
from .policy import _trot_matrices

AMPLITUDE_MAX = 0.45
"""Largest trot amplitude swept (action units of the hip). Beyond it, at 6 Hz, the yaw wobble within a stride
(variance 0.14 (rad/s)^2 at 0.4) and body contacts cost more than the speed earns."""
GRID = np.round(np.linspace(-AMPLITUDE_MAX, AMPLITUDE_MAX, WarmStartConfig().grid_points), 3)
"""Signed trot amplitudes (knees KNEE_TO_HIP of the hip's) swept per side."""
FINE = np.linspace(-AMPLITUDE_MAX, AMPLITUDE_MAX, 25)
"""The finer grid the prior chooses from, by bilinear interpolation of the sweep."""


def side_coefficients(side: np.ndarray) -> np.ndarray:
    """[n, 4] basis coefficients (forward left, backward left, forward right, backward right) of signed side
    amplitudes [n, 2] (left, right): a positive amplitude plays the forward pattern, a negative one the backward."""
    side = np.asarray(side, float)
    out = np.zeros((len(side), 4))
    out[:, 0::2] = np.maximum(side, 0.0)
    out[:, 1::2] = np.maximum(-side, 0.0)
    return out


_TROT = tuple(m.numpy().astype(float) for m in _trot_matrices())
"""(S, C) [8, 4] of policy.GaitBasisHead's patterns, built once (trot_action runs every step)."""


def trot_action(obs: np.ndarray, side: np.ndarray) -> np.ndarray:
    """[n, 8] actions of the trot with signed side amplitudes [n, 2] at the phase in the observation's clock block."""
    sin_part, cos_part = _TROT
    coeff = side_coefficients(side)
    clock = np.asarray(obs, float)[:, OBS_SIZE:OBS_SIZE + 2]
    action = clock[:, :1] * (coeff @ sin_part.T) + clock[:, 1:] * (coeff @ cos_part.T)
    return np.clip(action, -1.0, 1.0)


def _require_clock(env) -> None:
    if env.cfg.gait_clock_hz <= 0:
        raise ValueError("gait prior: the env needs a gait clock (EnvConfig.gait_clock_hz in (0, 10] Hz)")


def calibrate(env, steps: int = 300, grid: np.ndarray = GRID, designs: list[int] | None = None,
              repeats: int = 1) -> dict:
    """Sweep every (left, right) amplitude pair of `grid` on every design, `repeats` randomised trials each,
    unloaded and with a zero command, in `env` (which must hold repeats x len(designs) x len(grid)^2 robots and a
    gait clock); the trials of a pair are averaged.

    Returns {"grid": [g], "designs": [d], and [d, g, g] arrays "vx", "wz" (mean heading-frame speeds, m/s and
    rad/s), "vx_var", "wz_var" (their variance over the steps of a trial: the wobble within a stride, which the
    per-step r_v pays for) and "penalty" (mean per-step sum of the weighted reward terms other than r_v)}, all
    after SETTLE_STEPS.
    """
    _require_clock(env)
    designs = list(range(len(env.designs))) if designs is None else list(designs)
    g = len(grid)
    left, right = np.meshgrid(grid, grid, indexing="ij")
    side = np.tile(np.stack([left.ravel(), right.ravel()], -1), (repeats * len(designs), 1))
    design = np.tile(np.repeat(designs, g * g), repeats)
    n = len(design)
    if env.n != n:
        raise ValueError(f"calibrate: env has {env.n} robots; the sweep needs {n} "
                         f"({repeats} repeats x {len(designs)} designs x {g}^2)")
    td = env.reset(TensorDict({"design": torch.as_tensor(design), "force_application": torch.zeros(n, 4),
                               "velocity_command": torch.zeros(n, 2)}, batch_size=[n]))
    sums = {key: np.zeros(n) for key in ("vx", "wz", "vx_sq", "wz_sq", "penalty")}
    for t in range(steps):
        td["action"] = torch.as_tensor(trot_action(td["observation"].numpy(), side), dtype=torch.float32)
        td = env.step(td)["next"]
        if t < SETTLE_STEPS:
            continue
        weighted = rewards.weighted_terms({k: td["reward_terms", k].numpy().ravel() for k in rewards.REWARD_WEIGHTS})
        vx, wz = td["vx"].numpy().ravel().astype(float), td["wz"].numpy().ravel().astype(float)
        sums["vx"] += vx
        sums["wz"] += wz
        sums["vx_sq"] += vx**2
        sums["wz_sq"] += wz**2
        sums["penalty"] += sum(v for k, v in weighted.items() if k != "r_v")
    shape, count = (repeats, len(designs), g, g), steps - SETTLE_STEPS
    mean = {k: (v / count).reshape(shape) for k, v in sums.items()}
    out = {k: mean[k].mean(0) for k in ("vx", "wz", "penalty")}
    for k in ("vx", "wz"):
        out[f"{k}_var"] = np.maximum(mean[f"{k}_sq"] - mean[k] ** 2, 0.0).mean(0)
    return {"grid": np.asarray(grid, float), "designs": np.asarray(designs), **out}


def expected_velocity_reward(vx_mean, vx_var, wz_mean, wz_var, vx_cmd, wz_cmd):
    """E[r_v] = E[2 exp(-25 ((vx - vx_cmd)^2 + (wz - wz_cmd)^2))] for independent Gaussian vx ~ N(vx_mean, vx_var)
    and wz ~ N(wz_mean, wz_var). Per axis, with d = 1 + 2 a s^2:
    E[exp(-a (x - c)^2)] = exp(-a (m - c)^2 / d) / sqrt(d)."""
    a = 25.0

    def axis(m, v, c):
        d = 1.0 + 2.0 * a * np.asarray(v)
        return np.exp(-a * (np.asarray(m) - c) ** 2 / d) / np.sqrt(d)

    return 2.0 * axis(vx_mean, vx_var, vx_cmd) * axis(wz_mean, wz_var, wz_cmd)


def _bilinear(table: np.ndarray, grid: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Interpolate table [g, g] on grid x grid at points [m] x [m] (a fine square grid): [m, m]."""
    rows = np.stack([np.interp(points, grid, table[:, j]) for j in range(len(grid))], -1)
    return np.stack([np.interp(points, grid, r) for r in rows])


@dataclass
class GaitPrior:
    """The scripted controller: per design the calibrated outcome of each (left, right) trot amplitude pair."""

    grid: np.ndarray
    designs: np.ndarray
    vx: np.ndarray
    wz: np.ndarray
    vx_var: np.ndarray
    wz_var: np.ndarray
    penalty: np.ndarray

    TABLES = ("vx", "wz", "vx_var", "wz_var", "penalty")

    def __post_init__(self) -> None:
        self._fine = {k: np.stack([_bilinear(t, self.grid, FINE) for t in getattr(self, k)]) for k in self.TABLES}

    @classmethod
    def from_calibration(cls, c: dict) -> GaitPrior:
        """The prior of a `calibrate` result (or a loaded calibration file); ValueError if a table is missing."""
        missing = [k for k in ("grid", "designs", *cls.TABLES) if k not in c]
        if missing:
            raise ValueError(f"gait prior: calibration lacks {missing} (recalibrate with `legrepurpose warmstart`)")
        return cls(*(np.asarray(c[k]) for k in ("grid", "designs", *cls.TABLES)))

    def save(self, path: str | Path) -> None:
        """Write the calibration tables to an .npz file (`load` reads it)."""
        np.savez(path, grid=self.grid, designs=self.designs, **{k: getattr(self, k) for k in self.TABLES})

    @classmethod
    def load(cls, path: str | Path) -> GaitPrior:
        """The prior of a calibration file written by `save`."""
        with np.load(path) as z:
            return cls.from_calibration(dict(z))

    def expected_reward(self, design: int, command: np.ndarray) -> np.ndarray:
        """[m, m] predicted per-step reward of each fine amplitude pair for one command: the expected r_v of the
        calibrated speeds, wobble included (`expected_velocity_reward`), plus the other terms."""
        rows = np.flatnonzero(self.designs == design)
        if len(rows) == 0:
            raise ValueError(f"gait prior: design {design} was not calibrated (calibrated: {self.designs.tolist()})")
        f = {key: table[rows[0]] for key, table in self._fine.items()}
        r_v = expected_velocity_reward(f["vx"], f["vx_var"], f["wz"], f["wz_var"], command[0], command[1])
        return r_v + f["penalty"]

    def side_amplitudes(self, design: np.ndarray, command: np.ndarray) -> np.ndarray:
        """[n, 2] the (left, right) amplitudes with the highest predicted reward for each robot's design and command."""
        out = np.zeros((len(design), 2))
        for i, (d, c) in enumerate(zip(np.asarray(design), np.asarray(command, float))):
            r = self.expected_reward(int(d), c)
            a, b = np.unravel_index(np.argmax(r), r.shape)
            out[i] = FINE[a], FINE[b]
        return out


def start_cell_tasks(n: int, n_designs: int, rng: np.random.Generator) -> TensorDict:
    """A reset tensordict of n tasks drawn as the curriculum draws them at its start (its four cells around the
    origin), designs uniform."""
    from ..envs.curriculum import ForceCurriculum

    design = rng.integers(0, n_designs, n)
    _, force, command = ForceCurriculum(n_designs).sample(design, rng)
    return TensorDict({"design": torch.as_tensor(design), "force_application": torch.as_tensor(force).float(),
                       "velocity_command": torch.as_tensor(command).float()}, batch_size=[n])


def demonstrations(env, prior: GaitPrior, episodes: int, steps: int, noise_std: float = 0.2,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Roll the prior out in `env` for `episodes` rounds of `steps` steps, every robot reset at each round's start
    on a start-cell task (`start_cell_tasks`). The env acts on the prior's action plus N(0, noise_std^2) noise, so
    the states are not only the prior's own. Returns (observations [episodes x steps x n, obs], the prior's
    noise-free actions for them [.., 8])."""
    _require_clock(env)
    if not 1 <= steps <= env.cfg.episode_steps:
        raise ValueError(f"demonstrations: steps = {steps} is outside the allowed range [1, {env.cfg.episode_steps}]")
    rng = np.random.default_rng(seed)
    obs_out, act_out = [], []
    for _ in range(episodes):
        td = env.reset(start_cell_tasks(env.n, len(env.designs), rng))
        side = prior.side_amplitudes(td["design"].numpy(), td["velocity_command"].numpy())
        for _ in range(steps):
            obs = td["observation"].numpy()
            expert = trot_action(obs, side)
            obs_out.append(obs.copy())
            act_out.append(expert)
            noisy = np.clip(expert + noise_std * rng.standard_normal(expert.shape), -1.0, 1.0)
            td["action"] = torch.as_tensor(noisy, dtype=torch.float32)
            td = env.step(td)["next"]
    return np.concatenate(obs_out), np.concatenate(act_out)


def behaviour_clone(head, obs: np.ndarray, actions: np.ndarray, epochs: int = 30, batch: int = 1024,
                    lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Fit head.mlp (the actor's mean) to the actions by mean squared error with Adam; returns the loss per epoch."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.float32)
    opt = torch.optim.Adam(head.mlp.parameters(), lr=lr)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        total = 0.0
        for k in range(0, len(x), batch):
            idx = perm[k:k + batch]
            loss = torch.nn.functional.mse_loss(head.mlp(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(x))
    return losses


def _warm_start_prior(cfg: WarmStartConfig, env_cfg, calibration: str | Path | None, log) -> GaitPrior:
    """The prior of the calibration file given, or of a fresh calibration run as `cfg` asks."""
    from ..envs.leg_env import make_env
    from ..robot.design import DESIGNS

    if calibration is not None:
        return GaitPrior.load(calibration)
    grid = np.round(np.linspace(-AMPLITUDE_MAX, AMPLITUDE_MAX, cfg.grid_points), 3)
    n_designs = len(DESIGNS)  # make_env's default design list
    env = make_env(cfg.calibration_repeats * n_designs * len(grid) ** 2, seed=cfg.seed, config=env_cfg)
    log(f"calibrating {n_designs} designs x {len(grid)}^2 trot amplitudes x {cfg.calibration_repeats} trials, "
        f"{cfg.calibration_steps} steps")
    prior = GaitPrior.from_calibration(calibrate(env, cfg.calibration_steps, grid, repeats=cfg.calibration_repeats))
    env.close()
    return prior


def warm_start(out_dir: str | Path, cfg: WarmStartConfig = WarmStartConfig(), calibration: str | Path | None = None,
               log=print) -> Path:
    """Calibrate the prior (or load `calibration`), record demonstrations, clone them into a fresh actor, and write
    out_dir/{calibration.npz, actor.pt, warmstart.json}. Returns the actor file (`train --init-actor` reads it)."""
    import json
    import math
    from dataclasses import asdict

    from ..envs.leg_env import make_env
    from .policy import actor_head, make_actor

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env_cfg = EnvConfig(gait_clock_hz=cfg.gait_clock_hz)
    prior = _warm_start_prior(cfg, env_cfg, calibration, log)
    prior.save(out / "calibration.npz")
    env = make_env(cfg.robots, seed=cfg.seed + 1, config=env_cfg)
    log(f"recording {cfg.episodes} x {cfg.steps} steps of {cfg.robots} robots")
    obs, actions = demonstrations(env, prior, cfg.episodes, cfg.steps, cfg.noise_std, cfg.seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.full_action_spec[env.action_key]
    env.close()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        actor = make_actor(obs_dim, 8, action_spec, init_log_std=math.log(cfg.init_std))
    losses = behaviour_clone(actor_head(actor), obs, actions, cfg.epochs, seed=cfg.seed)
    log(f"behaviour cloning: mse {losses[0]:.4f} -> {losses[-1]:.4f} over {len(obs)} samples")
    path = out / "actor.pt"
    tmp = path.with_suffix(".pt.tmp")
    torch.save({"actor": actor.state_dict(), "obs_dim": obs_dim, "act_dim": 8,
                "config": {"env": {"gait_clock_hz": cfg.gait_clock_hz}}, "warmstart": asdict(cfg)}, tmp)
    tmp.replace(path)
    summary = {**asdict(cfg), "samples": int(len(obs)), "mse_per_epoch": losses,
               "action_variance": float(actions.var(0).mean()), "calibration": str(calibration or "computed")}
    (out / "warmstart.json").write_text(json.dumps(summary, indent=2) + "\n")
    return path
