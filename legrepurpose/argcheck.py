"""The command line's input checks, one per kind, shared by every subcommand (no torch, no PyBullet).

Two forms:

- argparse types (`finite_in_range`, `finite`, `integer_in_range`, `existing_file`, `existing_path`,
  `existing_dir`, `output_dir`, `output_file`, `design_index`, `design_or_all`): a bad value makes the parser
  print one line, `legrepurpose CMD: error: argument --NAME: ...`, and exit 2 (`legrepurpose.cli.Parser`).
- plain checks (`checkpoint_file`, `distinct`, `parse_design`) for what a handler checks itself, raising ValueError or
  FileNotFoundError, which `legrepurpose.cli.run` turns into the same one line (exit 2).
"""

from __future__ import annotations

import argparse
import math
import zipfile
from pathlib import Path


def _fmt(x: float) -> str:
    return f"{x:g}"


def finite_in_range(lo: float, hi: float, unit: str = "", lo_open: bool = False, hi_open: bool = False):
    """An argparse type: a finite float in [lo, hi] (open ends where asked); the error states the range."""
    interval = f"{'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}"
    interval += f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        inside = (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)
        if not (math.isfinite(value) and inside):
            raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range {interval}")
        return value

    parse.__name__ = "number"
    return parse


def finite(text: str) -> float:
    """An argparse type: any finite float (a range the library checks itself)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def integer_in_range(lo: int, hi: int):
    """An argparse type: an integer in [lo, hi]."""

    def parse(text: str) -> int:
        t = text.strip()
        if not t.lstrip("-").isdigit() or not lo <= int(t) <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range [{lo}, {hi}] (an integer)")
        return int(t)

    parse.__name__ = "integer"
    return parse


def existing_file(text: str) -> str:
    """An argparse type: a file that exists (not a folder)."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; a file is expected")
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"no file {text}")
    return text


def existing_path(text: str) -> str:
    """An argparse type: a file or folder that exists."""
    if not Path(text).exists():
        raise argparse.ArgumentTypeError(f"no file or folder {text}")
    return text


def existing_dir(text: str) -> str:
    """An argparse type: a folder that exists (not a file)."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file; a folder is expected")
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"no folder {text}")
    return text


def output_dir(text: str) -> str:
    """An argparse type: a folder to write into: it may not exist yet, but it must not be a file (nor lie under
    one)."""
    p = Path(text)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                what = "is a file" if q == p else f"lies under the file {q}"
                raise argparse.ArgumentTypeError(f"{text} {what}; a folder is expected")
            break
    return text


def output_file(text: str) -> str:
    """An argparse type: a file to write: it must not be a folder, and its folder must not be a file."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; a file is expected")
    try:
        output_dir(str(p.parent))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text}: its folder {p.parent} is not a folder") from None
    return text


def parse_design(text: str, allow_all: bool = False) -> int | str:
    """A design given on the command line, as its index: an index 0-14 or a name of the study's designs, or 'all'
    where `allow_all`. ValueError names the allowed range (and the names) otherwise."""
    from .robot.design import DESIGNS, DesignError, get_design

    t = str(text).strip()
    if allow_all and t == "all":
        return "all"
    also = ", or 'all'" if allow_all else ""
    try:
        return DESIGNS.index(get_design(t))
    except DesignError:
        if t.lstrip("-").isdigit():
            raise ValueError(f"{text!r} is outside the allowed range [0, {len(DESIGNS) - 1}] (a design index; or a "
                             f"design name{also})") from None
        raise ValueError(f"{text!r} is not a design: allowed an index in [0, {len(DESIGNS) - 1}] or a name "
                         f"({', '.join(d.name for d in DESIGNS)}){also}") from None


def design_index(text: str) -> int:
    """An argparse type: one design, by index 0-14 or name (`parse_design`), as its index."""
    try:
        return parse_design(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def design_or_all(text: str) -> int | str:
    """An argparse type: one design, by index 0-14 or name, as its index; or 'all' (`parse_design`)."""
    try:
        return parse_design(text, allow_all=True)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def distinct(option: str, values) -> list:
    """`values` as a list, or ValueError naming `option` when a value repeats."""
    values = list(values)
    seen, repeated = set(), []
    for v in values:
        if v in seen and v not in repeated:
            repeated.append(v)
        seen.add(v)
    if repeated:
        raise ValueError(f"{option} lists {', '.join(map(str, repeated))} more than once; give each value once")
    return values


def checkpoint_file(path, option: str, keywords: tuple[str, ...] = ()) -> Path:
    """A torch checkpoint file that reads whole, or FileNotFoundError/ValueError naming `option` and the file.

    `keywords` are other values the option takes ('zero', 'random'); 'shipped' names the package's deployable
    policy. A path is checked without torch: torch.save writes a zip archive (with a data.pkl), so a truncated or
    foreign file fails its directory or its CRCs here, before torch would raise a bare unpickling error.
    """
    from .resources import SHIPPED, shipped_policy_path

    p = shipped_policy_path() if str(path) == SHIPPED else Path(path)
    alternatives = ", ".join(f"'{k}'" for k in (*keywords, SHIPPED)) + " or "
    if p.is_dir():
        raise ValueError(f"{option}: {p} is a folder; expected {alternatives}a checkpoint file")
    if not p.is_file():
        raise FileNotFoundError(f"{option}: no file {p} (expected {alternatives}a checkpoint file)")
    problem = _zip_problem(p)
    if problem:
        raise ValueError(f"{option}: {p} is not a readable checkpoint ({problem})")
    return p


def _zip_problem(p: Path) -> str:
    """Why `p` is not a whole torch zip archive ('' if it is)."""
    try:
        with zipfile.ZipFile(p) as z:
            if not any(n.endswith("data.pkl") for n in z.namelist()):
                return "a zip archive without torch's data.pkl"
            bad = z.testzip()
            return f"damaged entry {bad}" if bad else ""
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        return f"truncated or not a torch file: {e}"


def integer(text: str) -> int:
    """An argparse type: any integer (a range the config checks itself)."""
    t = text.strip()
    if not t.lstrip("-").isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(t)


def add_config_flags(parser, cls, paths, show_defaults: bool = True, notes: dict[str, str] | None = None) -> tuple:
    """Add one `--field-name` flag per field path of config class `cls` (`legrepurpose.config`; dotted for a nested
    field, whose flag takes its last name), typed, with the field's choices and its docstring as help; a flag not
    given parses to None. The field's range is checked where the config is built (`config.check_fields`), which
    names the field and the range in one line. Returns the paths (the flags' dests, for `config_overrides`)."""
    import typing

    from .config import field_at

    kinds = {int: integer, float: finite, str: str}
    for path in paths:
        owner, f = field_at(cls, path)
        kind = typing.get_type_hints(owner)[f.name]
        if kind not in kinds:
            raise TypeError(f"{cls.__name__}.{path}: a {kind} field has no flag")
        help_text = " ".join(f.metadata.get("doc", "").split())
        low, high = f.metadata.get("low"), f.metadata.get("high")
        if low is not None and high is not None:
            help_text += f" Allowed: [{_fmt(low)}, {_fmt(high)}]."
        if show_defaults:
            help_text += f" Default: {f.default!r}."
        help_text += (notes or {}).get(path, "")
        choices = f.metadata.get("choices")
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=path, type=kinds[kind], default=None,
                            choices=choices, metavar=None if choices else f.name.upper(),
                            help=help_text.replace("%", "%%"))
    return tuple(paths)


def config_overrides(args, paths) -> dict:
    """{field path: value} of the config flags (`add_config_flags`) given on the command line."""
    return {p: getattr(args, p) for p in paths if getattr(args, p) is not None}
