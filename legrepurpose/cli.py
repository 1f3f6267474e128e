"""The `legrepurpose` command line: one subcommand per job, each a thin call into the library.

Heavy imports (torch, torchrl, pybullet) happen inside the subcommands, so
`legrepurpose designs` and the hardware commands start fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _design_arg(value: str):
    from .design import DesignError, get_design

    if value == "all":
        return "all"
    try:
        get_design(value)
    except DesignError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return int(value) if value.lstrip("-").isdigit() else value


def cmd_designs(args) -> int:
    from .design import DESIGNS, format_design_table, load_user_designs

    designs = DESIGNS if not args.extra else load_user_designs(args.extra)[1]
    print(format_design_table(designs))
    return 0


def cmd_urdf(args) -> int:
    from .design import DESIGNS, get_design
    from .urdf import write_urdfs

    designs = DESIGNS if args.design == "all" else [get_design(args.design)]
    for p in write_urdfs(args.out, designs):
        print(f"wrote {p}")
    return 0


def cmd_render(args) -> int:
    from .render import render_design

    path = render_design(args.design, args.out, width=args.width, height=args.height)
    print(f"wrote {path}")
    return 0


def cmd_physics_check(args) -> int:
    from .physics_check import run_physics_check

    return 0 if run_physics_check(args.design, seconds=args.seconds) else 1


def cmd_demo(args) -> int:
    from .demo import run_demo

    return run_demo(out_dir=Path(args.out), urdf_reference=args.urdf_reference)


def _add(sub, name, fn, help_text):
    p = sub.add_parser(name, help=help_text, description=help_text)
    p.set_defaults(func=fn)
    return p


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (subcommands register here)."""
    parser = argparse.ArgumentParser(prog="legrepurpose", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = _add(sub, "designs", cmd_designs, "print the 15 designs with derived properties")
    p.add_argument("--extra", help="YAML/JSON file with extra legs and designs")

    p = _add(sub, "urdf", cmd_urdf, "write URDF files")
    p.add_argument("--design", type=_design_arg, default="all", help="index 0-14, name, or 'all'")
    p.add_argument("--out", required=True, help="folder for the URDF files")

    p = _add(sub, "render", cmd_render, "render one design standing, offscreen (TinyRenderer), to PNG")
    p.add_argument("--design", type=_design_arg, default=0)
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)

    p = _add(sub, "physics-check", cmd_physics_check, "run the closed-form physics checks on one design")
    p.add_argument("--design", type=_design_arg, default=0)
    p.add_argument("--seconds", type=float, default=2.0)

    p = _add(sub, "demo", cmd_demo, "the main job on its embedded defaults (what `make demo` runs)")
    p.add_argument("--out", required=True, help="folder for everything the demo writes (make demo: results/demo)")
    p.add_argument("--urdf-reference", help="folder of checked-in URDFs to compare the generated ones with")

    for register in _extensions():
        register(sub, _add)
    return parser


EXTENSION_MODULES = (
    "legrepurpose.env_cli",
    "legrepurpose.train_cli",
    "legrepurpose.evaluate_cli",
    "legrepurpose.select_cli",
    "legrepurpose.analyze_cli",
    "legrepurpose.hardware.cli",
)
"""Modules whose `register(sub, add)` adds their subcommands (imports inside their handlers stay lazy)."""


def _extensions():
    import importlib

    for name in EXTENSION_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        yield module.register


def run(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse argv and run the chosen subcommand; bad input becomes a one-line error and exit code 2."""
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"legrepurpose {args.command}: error: {e}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
