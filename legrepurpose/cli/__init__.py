"""The `legrepurpose` command line: one subcommand per job, each a thin call into the library.

One module per command group, each with `register(sub, add)`: `core` (designs, urdf, render, physics-check,
demo), `rollout`, `train` (train, warmstart), `evaluate`, `select` (select, analyze) and `hardware`
(virtual-robot, log, experiment). Heavy imports (torch, torchrl, pybullet) happen inside the subcommands, so
`legrepurpose designs` and the hardware commands start fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["COMMAND_MODULES", "USER_ERRORS", "Parser", "build_parser", "main", "run"]

COMMAND_MODULES = (
    "legrepurpose.cli.core",
    "legrepurpose.cli.rollout",
    "legrepurpose.cli.train",
    "legrepurpose.cli.evaluate",
    "legrepurpose.cli.select",
    "legrepurpose.cli.hardware",
)
"""The command groups, in the order their subcommands are listed; each module's `register(sub, add)` adds its
subcommands (imports inside their handlers stay lazy)."""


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
    """The full argument parser: every module of COMMAND_MODULES registers its subcommands."""
    parser = Parser(prog="legrepurpose", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub, _add)
    return parser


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
    """Entry point of the console script (and of `python -m legrepurpose.cli`)."""
    return run(build_parser(), argv)
