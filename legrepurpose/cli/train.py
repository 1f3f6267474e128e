"""`legrepurpose train`: presets, overrides, resume."""

from __future__ import annotations

import dataclasses

from ..argcheck import existing_dir, existing_file, finite, output_dir

PRESET_NAMES = ("smoke", "laptop", "paper")
"""Named presets of legrepurpose.train_config.PRESETS (kept here so the parser starts without torch)."""


def cmd_train(args) -> int:
    from ..rl.runner import train
    from ..train_config import PRESETS

    cfg = PRESETS[args.preset]()
    overrides = {k: getattr(args, k) for k in ("num_workers", "robots_per_worker", "steps_per_update",
                                               "total_updates", "max_minutes", "seed", "backend",
                                               "checkpoint_every", "init_std", "gait_noise_std", "gait_noise_steps",
                                               "gait_noise_min", "init_actor", "critic_warmup_updates", "lr",
                                               "entropy_coef", "symmetry", "mirror_loss_coef")
                 if getattr(args, k) is not None}
    cfg = dataclasses.replace(cfg, **overrides)
    if args.gait_clock_hz is not None:
        if not 0.0 <= args.gait_clock_hz <= 10.0:
            raise ValueError(f"train: --gait-clock-hz = {args.gait_clock_hz} is outside the allowed range [0, 10] Hz")
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, gait_clock_hz=args.gait_clock_hz))
    if args.floor is not None:
        from ..sim.robot_group import SimConfig

        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, sim=SimConfig.for_floor(args.floor)))
        overrides["floor"] = args.floor
    if args.resume and args.run_dir:
        raise ValueError("train: give --run-dir DIR for a new run or --resume DIR to continue one, not both")
    if args.resume:
        last = train(cfg, args.resume, resume=True, overrides=overrides, progress=not args.quiet)
    else:
        if not args.run_dir:
            raise ValueError("train: --run-dir DIR is required (or --resume DIR)")
        last = train(cfg, args.run_dir, progress=not args.quiet)
    print(f"last checkpoint: {last}")
    return 0


def cmd_warmstart(args) -> int:
    from ..rl.prior import WarmStartConfig, warm_start

    fields = {f.name for f in dataclasses.fields(WarmStartConfig)}
    given = {k: v for k, v in vars(args).items() if k in fields and v is not None}
    path = warm_start(args.out, WarmStartConfig(**given), calibration=args.calibration)
    print(f"actor: {path}")
    return 0


def register(sub, add) -> None:
    """Add the `train` subcommand."""
    p = add(sub, "train", cmd_train, "train the shared policy with PPO and the force curriculum")
    p.add_argument("--preset", choices=PRESET_NAMES, default="laptop")
    p.add_argument("--run-dir", type=output_dir, help="new run folder (one that holds a run is refused: --resume)")
    p.add_argument("--resume", metavar="DIR", type=existing_dir,
                   help="continue the run in DIR exactly where its last checkpoint left")
    p.add_argument("--num-workers", type=int)
    p.add_argument("--robots-per-worker", type=int)
    p.add_argument("--steps-per-update", type=int)
    p.add_argument("--total-updates", type=int)
    p.add_argument("--max-minutes", type=finite, help="stop after this wall time, with a checkpoint")
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--backend", choices=["local", "ray"])
    p.add_argument("--gait-clock-hz", type=float,
                   help="append a gait clock of this frequency to the observation (0: none, the study's)")
    p.add_argument("--init-std", type=float, help="initial std of the white action noise (study: 1)")
    p.add_argument("--gait-noise-std", type=float,
                   help="initial sigma of the gait exploration noise (needs a gait clock; 0: white noise only)")
    p.add_argument("--gait-noise-steps", type=int, help="steps between redraws of each robot's gait noise")
    p.add_argument("--gait-noise-min", type=float, help="floor of the learned gait sigmas during training")
    p.add_argument("--init-actor", metavar="FILE",
                   help="start the actor's mean from this file (`legrepurpose warmstart`'s actor.pt, or a checkpoint)")
    p.add_argument("--critic-warmup-updates", type=int, help="first updates train the critic alone")
    p.add_argument("--lr", type=float, help="initial learning rate (then adapted on the KL; study: 1e-3)")
    p.add_argument("--entropy-coef", type=float,
                   help="PPO entropy bonus (study: 0.01); with --resume it changes from there on (see resumes.jsonl)")
    p.add_argument("--symmetry", choices=["none", "augment", "augment+loss"],
                   help="left-right symmetry in PPO: mirror-twin augmentation, optionally with the mirror loss "
                        "(default none); with --resume it changes from there on (see resumes.jsonl)")
    p.add_argument("--mirror-loss-coef", type=float, help="weight of the mirror loss with --symmetry augment+loss")
    p.add_argument("--floor", choices=["box", "height_field"],
                   help="floor model (SimConfig.floor; new runs default to box); with --resume it changes from there "
                        "on (see resumes.jsonl)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    w = add(sub, "warmstart", cmd_warmstart,
            "calibrate a scripted trot per design and clone it into an actor that PPO can start from")
    w.add_argument("--out", type=output_dir, required=True, help="folder for calibration.npz, actor.pt, warmstart.json")
    w.add_argument("--calibration", metavar="FILE", type=existing_file,
                   help="reuse this calibration.npz instead of sweeping")
    # The fields of prior.WarmStartConfig (listed here so the parser starts without torch; tests/test_prior.py
    # passes every field through these flags).
    for name, kind in (("gait-clock-hz", float), ("grid-points", int), ("calibration-repeats", int),
                       ("calibration-steps", int), ("robots", int), ("episodes", int), ("steps", int),
                       ("noise-std", float), ("epochs", int), ("init-std", float), ("seed", int)):
        w.add_argument(f"--{name}", type=kind)
