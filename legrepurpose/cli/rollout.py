"""`legrepurpose rollout`: one robot under a given force and command, recorded to a GIF, with r_v and COT."""

from __future__ import annotations

from ..analysis.rollout import RolloutInputs, run_rollout
from ..argcheck import checkpoint_file, design_index, output_file
from ..task.metrics import COT_MIN_SPEED_M_PER_S, SETTLE_S


def cmd_rollout(args) -> int:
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
