"""`legrepurpose evaluate`: the performance-map sweep. Its flags for the sweep's settings are generated from
`EvalConfig`'s declaration (`legrepurpose.config`)."""

from __future__ import annotations

from pathlib import Path

from ..argcheck import add_config_flags, checkpoint_file, config_overrides, design_index, integer_in_range, output_dir
from ..config import EvalConfig, SimConfig, TrainConfig
from ..fields import field_choices

EVAL_FLAGS = ("trials", "cells", "cot_gate", "power_sampling", "seconds", "batch_robots", "seed")
"""The EvalConfig fields `legrepurpose evaluate` sets from flags."""


def eval_config(args) -> EvalConfig:
    """The sweep's config from the flags given; a given --seconds also settles at half of it, at most at the
    default settle time."""
    given = config_overrides(args, EVAL_FLAGS)
    if "seconds" in given:
        given["settle_seconds"] = min(EvalConfig().settle_seconds, given["seconds"] / 2)
    return EvalConfig(**given).validate()


def cmd_evaluate(args) -> int:
    from dataclasses import replace

    from ..analysis.evaluate import check_designs

    # Checked before torch or the policy load.
    check_designs(args.designs)
    cfg = eval_config(args)
    if args.regate:
        from ..analysis.evaluate import regate_cot
        from ..analysis.maps import sweep_meta

        given = config_overrides(args, ("cot_gate", "power_sampling"))
        path = regate_cot(args.out, given.get("cot_gate"), given.get("power_sampling"))
        _, meta = sweep_meta(args.out)
        print(f"re-counted the COT of {path} under cot_gate={meta['config']['cot_gate']!r}, power_sampling="
              f"{meta['config']['power_sampling']!r}; wrote {Path(args.out) / 'maps.csv'}")
        return 0
    if args.policy is None:
        raise ValueError("evaluate: --policy is required (unless --regate)")
    if args.policy != "zero":
        checkpoint_file(args.policy, "evaluate: --policy", ("zero",))

    from ..analysis.evaluate import evaluate
    from ..config import EnvConfig

    env_config = None if args.floor is None else replace(EnvConfig(), sim=SimConfig.for_floor(args.floor))
    if args.backend == "ray":
        from ..analysis.sweep import evaluate_ray

        path = evaluate_ray(args.policy, args.out, cfg, designs=args.designs, env_config=env_config)
    elif args.jobs > 1:
        from ..analysis.sweep import evaluate_jobs

        path = evaluate_jobs(args.policy, args.out, cfg, designs=args.designs, jobs=args.jobs, env_config=env_config)
    else:
        path = evaluate(args.policy, args.out, cfg, designs=args.designs, progress=not args.quiet,
                        env_config=env_config)
    print(f"wrote {path} and {path.parent / 'maps.csv'}")
    return 0


def register(sub, add) -> None:
    """Add the `evaluate` subcommand."""
    p = add(sub, "evaluate", cmd_evaluate, "evaluate a policy over designs and force cells (performance maps)")
    p.add_argument("--policy",
                   help="'shipped' (the package's policy), a policy file, or 'zero' for the zero-action baseline")
    p.add_argument("--out", type=output_dir, required=True, help="results folder (resumable)")
    p.add_argument("--designs", type=design_index, nargs="+",
                   help="designs (index 0-14 or name), each once (default: all 15)")
    add_config_flags(p, EvalConfig, EVAL_FLAGS)
    p.add_argument("--backend", choices=field_choices(TrainConfig, "backend"), default="local")
    p.add_argument("--jobs", type=integer_in_range(1, 64), default=1,
                   help="local processes, a design each at a time (same table as one; default 1)")
    p.add_argument("--floor", choices=field_choices(SimConfig, "floor"),
                   help="floor model (SimConfig.floor; default: SimConfig's), e.g. the one a policy trained on")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--regate", action="store_true",
                   help="do not simulate: re-count the COT of the finished sweep in --out under --cot-gate and "
                        "--power-sampling (each not given: the sweep's own), from the powers, speed and command "
                        "each trial kept")
