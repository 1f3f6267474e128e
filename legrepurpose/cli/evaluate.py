"""`legrepurpose evaluate`: the performance-map sweep."""

from __future__ import annotations

from ..argcheck import checkpoint_file, design_index, finite, output_dir


def cmd_evaluate(args) -> int:
    from dataclasses import replace

    from ..analysis.evaluate import check_designs

    # Checked before torch or the policy load.
    check_designs(args.designs)
    if args.policy != "zero":
        checkpoint_file(args.policy, "evaluate: --policy", ("zero",))

    from ..analysis.evaluate import EvalConfig, evaluate
    from ..envs.leg_env import EnvConfig
    from ..sim.robot_group import SimConfig

    env_config = None if args.floor is None else replace(EnvConfig(), sim=SimConfig.for_floor(args.floor))
    cfg = EvalConfig(trials=args.trials, cells=args.cells, cot_gate=args.cot_gate, batch_robots=args.batch_robots,
                     seed=args.seed, seconds=args.seconds, settle_seconds=min(1.0, args.seconds / 2))
    if args.backend == "ray":
        from ..analysis.evaluate_ray import evaluate_ray

        path = evaluate_ray(args.policy, args.out, cfg, designs=args.designs, env_config=env_config)
    else:
        path = evaluate(args.policy, args.out, cfg, designs=args.designs, progress=not args.quiet,
                        env_config=env_config)
    print(f"wrote {path} and {path.parent / 'maps.csv'}")
    return 0


def register(sub, add) -> None:
    """Add the `evaluate` subcommand."""
    p = add(sub, "evaluate", cmd_evaluate, "evaluate a policy over designs and force cells (performance maps)")
    p.add_argument("--policy", required=True,
                   help="'shipped' (the package's policy), a policy file, or 'zero' for the zero-action baseline")
    p.add_argument("--trials", type=int, default=20, help="trials per cell (paper: 200)")
    p.add_argument("--out", type=output_dir, required=True, help="results folder (resumable)")
    p.add_argument("--designs", type=design_index, nargs="+",
                   help="designs (index 0-14 or name), each once (default: all 15)")
    p.add_argument("--cells", choices=["unlocked", "all", "start"], default="unlocked")
    p.add_argument("--cot-gate", choices=["command", "measured"], default="command",
                   help="count COT where the commanded (paper) or measured (study code) |vx| > 0.1 m/s")
    p.add_argument("--seconds", type=finite, default=2.0)
    p.add_argument("--batch-robots", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--floor", choices=["box", "height_field"],
                   help="floor model (SimConfig.floor; default: SimConfig's), e.g. the one a policy trained on")
    p.add_argument("--quiet", action="store_true")
