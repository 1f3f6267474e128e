"""The `legrepurpose` command line: one subcommand per job, each a thin call into the library.

Heavy imports (torch, torchrl, pybullet) happen inside the subcommands, so
`legrepurpose designs` and the hardware commands start fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .argcheck import (
    design_index,
    design_or_all,
    existing_dir,
    existing_file,
    finite_in_range,
    integer_in_range,
    output_dir,
    output_file,
)

PHYSICS_CHECK_S = (0.1, 60.0)
"""Allowed `physics-check --seconds` (each check simulates this long; the default is 2 s)."""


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


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, `legrepurpose CMD: error: ...`, and exit code 2 (no usage
    block); subcommand parsers made by `add_subparsers` are of this class too."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (subcommands register here)."""
    parser = Parser(prog="legrepurpose", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = _add(sub, "designs", cmd_designs, "print the 15 designs with derived properties")
    p.add_argument("--extra", type=existing_file, help="YAML/JSON file with extra legs and designs")

    p = _add(sub, "urdf", cmd_urdf, "write URDF files")
    p.add_argument("--design", type=design_or_all, default="all", help="index 0-14, name, or 'all'")
    p.add_argument("--out", type=output_dir, required=True, help="folder for the URDF files")

    p = _add(sub, "render", cmd_render, "render one design standing, offscreen (TinyRenderer), to PNG")
    p.add_argument("--design", type=design_index, default=0, help="index 0-14 or name")
    p.add_argument("--out", type=output_file, required=True, help="PNG file to write")
    p.add_argument("--width", type=integer_in_range(16, 4096), default=640)
    p.add_argument("--height", type=integer_in_range(16, 4096), default=480)

    p = _add(sub, "physics-check", cmd_physics_check, "run the closed-form physics checks on one design")
    p.add_argument("--design", type=design_index, default=0, help="index 0-14 or name")
    p.add_argument("--seconds", type=finite_in_range(*PHYSICS_CHECK_S, "s"), default=2.0,
                   help="simulated time of each check, s, in [{:g}, {:g}]".format(*PHYSICS_CHECK_S))

    p = _add(sub, "demo", cmd_demo, "the main job on its embedded defaults (what `make demo` runs)")
    p.add_argument("--out", type=output_dir, required=True,
                   help="folder for everything the demo writes (make demo: results/demo)")
    p.add_argument("--urdf-reference", type=existing_dir,
                   help="folder of checked-in URDFs to compare the generated ones with")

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


USER_ERRORS = (ValueError, OSError)
"""What a subcommand raises for bad input or an unusable file, folder or port (FileNotFoundError, IsADirectoryError,
PermissionError, serial.SerialException are OSErrors; DesignError, JSON errors and the checks of
`legrepurpose.argcheck` are ValueErrors): answered with one line naming it, exit code 2, no traceback."""


def _one_line(e: BaseException, command: str) -> str:
    """The exception's message on one line, without a leading 'command: ' (the line starts with it already)."""
    text = " ".join(str(e).split())
    if isinstance(e, OSError) and e.filename is not None and str(e.filename) not in text:
        text += f": {e.filename}"
    text = text.removeprefix(f"{command}: ")
    return text or type(e).__name__


def run(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse argv and run the chosen subcommand, for every subcommand alike: bad input (USER_ERRORS) becomes a
    one-line error and exit code 2; Ctrl-C a one-line notice (the KeyboardInterrupt's message, if it has one:
    what was kept) and exit code 130."""
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # what parse_args would say, but naming the subcommand whose arguments they are not
        parser.exit(2, f"legrepurpose {args.command}: error: unrecognized arguments: {' '.join(unknown)}\n")
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as e:
        print(f"legrepurpose {args.command}: error: {_one_line(e, args.command)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"legrepurpose {args.command}: interrupted" + (f"; {_one_line(e, args.command)}" if str(e) else ""),
              file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
