"""`legrepurpose train`: presets, overrides, resume; `legrepurpose warmstart`. Their flags are generated from the
configs' declarations (`legrepurpose.config`)."""

from __future__ import annotations

from dataclasses import fields

from ..argcheck import add_config_flags, config_overrides, existing_dir, existing_file, output_dir
from ..config import (
    PRESET_NAMES,
    RESUME_OVERRIDABLE,
    TRAIN_FLAGS,
    SimConfig,
    TrainConfig,
    WarmStartConfig,
    with_overrides,
)
from ..fields import field_choices

RESUME_NOTE = " With --resume it changes from there on (see resumes.jsonl)."
"""What the help of a flag that a resume may change adds."""


def cmd_train(args) -> int:
    from ..config import PRESETS
    from ..rl.runner import train

    given = config_overrides(args, TRAIN_FLAGS)
    cfg = with_overrides(PRESETS[args.preset](), given)
    overrides = dict(given)  # a resume keeps only the RESUME_OVERRIDABLE ones (rl.checkpoint.resume_config)
    if args.floor is not None:
        cfg = with_overrides(cfg, {"env.sim": SimConfig.for_floor(args.floor)})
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
    from ..rl.prior import warm_start

    given = config_overrides(args, [f.name for f in fields(WarmStartConfig)])
    path = warm_start(args.out, WarmStartConfig(**given), calibration=args.calibration)
    print(f"actor: {path}")
    return 0


def register(sub, add) -> None:
    """Add the `train` and `warmstart` subcommands."""
    p = add(sub, "train", cmd_train, "train the shared policy with PPO and the force curriculum")
    p.add_argument("--preset", choices=PRESET_NAMES, default="laptop")
    p.add_argument("--run-dir", type=output_dir, help="new run folder (one that holds a run is refused: --resume)")
    p.add_argument("--resume", metavar="DIR", type=existing_dir,
                   help="continue the run in DIR exactly where its last checkpoint left")
    add_config_flags(p, TrainConfig, TRAIN_FLAGS, show_defaults=False,
                     notes={name: RESUME_NOTE for name in RESUME_OVERRIDABLE})
    p.add_argument("--floor", choices=field_choices(SimConfig, "floor"),
                   help="floor model (SimConfig.floor, with its contact settings; new runs default to "
                        f"{SimConfig().floor}).{RESUME_NOTE}")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    w = add(sub, "warmstart", cmd_warmstart,
            "calibrate a scripted trot per design and clone it into an actor that PPO can start from")
    w.add_argument("--out", type=output_dir, required=True, help="folder for calibration.npz, actor.pt, warmstart.json")
    w.add_argument("--calibration", metavar="FILE", type=existing_file,
                   help="reuse this calibration.npz instead of sweeping")
    add_config_flags(w, WarmStartConfig, [f.name for f in fields(WarmStartConfig)])
