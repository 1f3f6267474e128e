"""`legrepurpose rollout`: one robot under a given force and command, recorded to a GIF, with r_v and COT.

The robot runs in `make_env(1)` with the task inputs passed at reset; the
world is built with visual shapes so that the TinyRenderer can draw it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .metrics import COT_MIN_SPEED_M_PER_S, SETTLE_S, settle_steps, trial_metrics
from .task import INPUT_LIMITS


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
    from .rl.policy_file import PolicyFileError
    from .rl.resolve import resolve_policy

    try:
        return resolve_policy(spec, seed).fn
    except PolicyFileError as e:
        raise PolicyFileError(f"--policy: {e}") from None


def make_rollout_env(design, inputs: RolloutInputs, seed: int = 0, randomization: bool = True, visuals: bool = False,
                     gait_clock_hz: float = 0.0):
    """(env, first tensordict): `make_env(1)` for one episode of `inputs.seconds`, reset with the task inputs.

    `gait_clock_hz` is the policy's observation contract (`rl.policy.gait_clock_hz`).
    """
    import torch
    from tensordict import TensorDict

    from . import task
    from .design import DESIGNS, get_design
    from .env import EnvConfig, make_env

    steps = max(int(round(inputs.validate().seconds * 100)), 1)
    cfg = EnvConfig(episode_steps=steps, robots_per_client=1, gait_clock_hz=gait_clock_hz)
    if not randomization:
        cfg = replace(cfg, randomization=task.Randomization.none())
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

    from .design import design_label
    from .render import Recorder

    act = make_policy(policy, seed)
    env, td = make_rollout_env(design, inputs, seed, randomization, visuals=gif is not None,
                               gait_clock_hz=float(getattr(act, "gait_clock_hz", 0.0)))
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


def cmd_rollout(args) -> int:
    from .argcheck import checkpoint_file

    inputs = RolloutInputs(args.vx, args.wz, args.px, args.pz, args.fx, args.fz, args.seconds).validate()
    if args.every < 1:
        raise ValueError(f"rollout: --every = {args.every} must be >= 1")
    if args.policy not in ("zero", "random"):
        checkpoint_file(args.policy, "rollout: --policy", ("zero", "random"))  # before torch reads it
    out = run_rollout(args.design, inputs, policy=args.policy, gif=args.gif, seed=args.seed,
                      randomization=not args.no_randomization, every=args.every)
    t = len(out["r_v"]) / 100
    status = f"terminated at {t:.2f} s" if out["terminated_step"] else f"ran {t:.2f} s"
    print(f"design {args.design}, policy {args.policy}: {status}")
    settled = out["mean_r_v_settled"]
    print(f"mean r_v {out['mean_r_v']:.3f} (of 2)" + (f", over t >= {SETTLE_S:g} s {settled:.3f}"
                                                    if settled is not None else ""))
    mean_vx = out["mean_vx_settled"]
    if out["cot"] is not None:
        slow = (f" (|mean vx| <= {COT_MIN_SPEED_M_PER_S} m/s: the study leaves such trials out)"
                if abs(mean_vx) <= COT_MIN_SPEED_M_PER_S else "")
        print(f"cost of transport {out['cot']:.3f} (t >= {SETTLE_S:g} s, mean vx {mean_vx:.3f} m/s){slow}")
    elif abs(inputs.vx) <= COT_MIN_SPEED_M_PER_S:
        print(f"cost of transport: n/a (|vx_cmd| <= {COT_MIN_SPEED_M_PER_S} m/s)")
    elif mean_vx is None:
        print(f"cost of transport: n/a (the run ended before t = {SETTLE_S:g} s)")
    else:
        print(f"cost of transport: n/a (the robot did not move: mean vx {mean_vx:.3g} m/s over t >= {SETTLE_S:g} s)")
    if out["gif"] is not None:
        print(f"wrote {out['gif']}")
    return 0


def register(sub, add) -> None:
    """Add the `rollout` subcommand."""
    from .argcheck import design_index, output_file

    p = add(sub, "rollout", cmd_rollout, "run one robot under a force and command; GIF, mean r_v and COT")
    p.add_argument("--design", type=design_index, default=0, help="index 0-14 or name")
    p.add_argument("--vx", type=float, default=0.2, help="commanded forward speed, m/s (|vx| <= 0.3)")
    p.add_argument("--wz", type=float, default=0.0, help="commanded yaw rate, rad/s (|wz| <= 0.3)")
    p.add_argument("--px", type=float, default=0.0, help="force point x from the body centre, m (|px| <= 0.15)")
    p.add_argument("--pz", type=float, default=0.0, help="force point z from the body centre, m (|pz| <= 0.075)")
    p.add_argument("--fx", type=float, default=-1.0, help="horizontal force, N, heading frame (|fx| <= 4)")
    p.add_argument("--fz", type=float, default=0.0, help="vertical force, N (|fz| <= 4)")
    p.add_argument("--policy", default="zero",
                   help="'zero', 'random', 'shipped' (the package's policy) or a policy file")
    p.add_argument("--seconds", type=float, default=5.0, help="duration, s (> 0; episodes beyond 5 s are longer "
                   "than in training)")
    p.add_argument("--gif", type=output_file, help="write the animation to this GIF file")
    p.add_argument("--every", type=int, default=4, help="render every k-th control step")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-randomization", action="store_true", help="no domain randomisation (level floor, no noise)")
