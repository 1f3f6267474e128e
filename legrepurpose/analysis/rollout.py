"""One robot under a given force and command, recorded to a GIF, with r_v and COT (`legrepurpose rollout`).

The robot runs in `make_env(1)` with the task inputs passed at reset; the
world is built with visual shapes so that the TinyRenderer can draw it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..task.limits import INPUT_LIMITS
from ..task.metrics import SETTLE_S, settle_steps, trial_metrics


@dataclass(frozen=True)
class RolloutInputs:
    """Task inputs of one rollout, in the heading frame."""

    vx: float = 0.2
    """Commanded forward speed (m/s)."""
    wz: float = 0.0
    """Commanded yaw rate (rad/s)."""
    px: float = 0.0
    """Force application point, x from the body centre (m)."""
    pz: float = 0.0
    """Force application point, z from the body centre (m)."""
    fx: float = -1.0
    """Horizontal force (N)."""
    fz: float = 0.0
    """Vertical force (N)."""
    seconds: float = 5.0
    """Duration (s)."""

    def validate(self) -> RolloutInputs:
        """Raise ValueError naming the field and its allowed range for any value outside it."""
        for name, limit in INPUT_LIMITS.items():
            value = getattr(self, name)
            if not (np.isfinite(value) and abs(value) <= limit):
                raise ValueError(f"rollout: --{name} = {value} is outside the allowed range [{-limit}, {limit}]")
        if not (np.isfinite(self.seconds) and 0 < self.seconds <= 600):
            raise ValueError(f"rollout: --seconds = {self.seconds} must be in (0, 600]")
        return self


def make_policy(spec: str, seed: int = 0):
    """obs [n, 46] -> action [n, 8] numpy callable for 'zero', 'random' (uniform in [-1, 1]) or a policy file
    ('shipped', a deployable policy or a training checkpoint): `rl.resolve.resolve_policy`, which refuses anything
    else by name."""
    from ..rl.policy_file import PolicyFileError
    from ..rl.resolve import resolve_policy

    try:
        return resolve_policy(spec, seed).fn
    except PolicyFileError as e:
        raise PolicyFileError(f"--policy: {e}") from None


def make_rollout_env(design, inputs: RolloutInputs, seed: int = 0, randomization: bool = True, visuals: bool = False,
                     gait_clock_hz: float = 0.0, action_bound: float = 1.0):
    """(env, first tensordict): `make_env(1)` for one episode of `inputs.seconds`, reset with the task inputs.

    `gait_clock_hz` is the policy's observation contract (`rl.policy.gait_clock_hz`) and `action_bound` its action
    clip (`rl.policy.action_bound`).
    """
    import torch
    from tensordict import TensorDict

    from ..config import EnvConfig, Randomization
    from ..envs.leg_env import make_env
    from ..robot.design import DESIGNS, get_design

    steps = max(int(round(inputs.validate().seconds * 100)), 1)
    cfg = EnvConfig(episode_steps=steps, robots_per_client=1, gait_clock_hz=gait_clock_hz, action_bound=action_bound)
    if not randomization:
        cfg = replace(cfg, randomization=Randomization.none())
    env = make_env(1, seed=seed, config=cfg, visuals=visuals)
    td = env.reset(TensorDict({
        "design": torch.tensor([DESIGNS.index(get_design(design))]),
        "force_application": torch.tensor([[inputs.px, inputs.pz, inputs.fx, inputs.fz]], dtype=torch.float32),
        "velocity_command": torch.tensor([[inputs.vx, inputs.wz]], dtype=torch.float32),
    }, batch_size=[1]))
    return env, td


def run_rollout(design, inputs: RolloutInputs, policy: str = "zero", gif: str | Path | None = None, seed: int = 0,
                randomization: bool = True, every: int = 4, size: tuple[int, int] = (320, 240)) -> dict:
    """Run one robot for `inputs.seconds` (until it fails), optionally recording a GIF; returns the numbers.

    Returns `summarise`'s dict plus "terminated_step" (or None) and "gif" (path or None).
    """
    import torch

    from ..render import Recorder
    from ..robot.design import design_label

    act = make_policy(policy, seed)
    env, td = make_rollout_env(design, inputs, seed, randomization, visuals=gif is not None,
                               gait_clock_hz=float(getattr(act, "gait_clock_hz", 0.0)),
                               action_bound=float(getattr(act, "action_bound", 1.0)))
    force = [inputs.px, inputs.pz, inputs.fx, inputs.fz]
    recorder = None
    if gif is not None:
        label = f"{design_label(design)}, v_cmd = {inputs.vx:+.2f} m/s"
        recorder = Recorder(*env.robot(0), *size, every=every, label=label, control_dt_s=env.cfg.sim.control_dt_s)
    rv, vx, power, ended = [], [], [], None
    for t in range(env.cfg.episode_steps):
        if recorder is not None:
            recorder.capture(t, force)
        td["action"] = torch.as_tensor(np.asarray(act(td["observation"].numpy())), dtype=torch.float32)
        td = env.step(td)["next"]
        rv.append(float(td["reward_terms", "r_v"]))
        vx.append(float(td["vx"]))
        power.append(float(td["power"]))
        if bool(td["terminated"]):
            ended = t + 1
            break
    dt = env.cfg.sim.control_dt_s
    out = summarise(np.array(rv), np.array(vx), np.array(power), float(env.masses()[0]), inputs.vx, dt)
    out["terminated_step"] = ended
    out["gif"] = recorder.save_gif(gif, dt) if recorder is not None else None
    env.close()
    return out


def summarise(rv, vx, power, mass_kg: float, vx_cmd: float, dt_s: float = 0.01) -> dict:
    """Mean r_v over all steps, and the settled-window scores of `metrics.trial_metrics` (t >= SETTLE_S): mean r_v,
    mean vx and COT. The settled values are None where the run is shorter than SETTLE_S; COT is also None for a
    command of |vx| <= COT_MIN_SPEED_M_PER_S and for a robot that did not move (`metrics.cost_of_transport`)."""
    rv, vx, power = (np.asarray(a, dtype=float) for a in (rv, vx, power))
    settle = settle_steps(SETTLE_S, dt_s)
    m = trial_metrics(rv[None], vx[None], power[None], np.ones((1, len(rv))), settle, np.array([vx_cmd]), mass_kg)

    def value(key):
        return float(m[key][0]) if np.isfinite(m[key][0]) else None

    return {"r_v": rv, "vx": vx, "power": power, "mass_kg": mass_kg, "mean_r_v": float(np.mean(rv)),
            "mean_r_v_settled": value("r_v"), "mean_vx_settled": value("mean_vx"), "cot": value("cot")}
