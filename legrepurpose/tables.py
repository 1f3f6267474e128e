"""Reading CSV tables that may be stored gzip-compressed: one home for `NAME.csv` or `NAME.csv.gz`.

Bulky result tables (evaluation trials, training logs) are kept in the repository as `.csv.gz`. Every
reader of a results table opens it through `open_table`, which takes either form: a path ending in `.gz`
is read through gzip, and a plain `.csv` path that does not exist is read from `PATH.gz` when that does.
Standard library only.
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path
from typing import TextIO

GZ_SUFFIX = ".gz"


def table_path(path: str | Path) -> Path:
    """The file that holds the table `path`: `path` itself, or `path.gz` when only the compressed form exists."""
    path = Path(path)
    if path.suffix != GZ_SUFFIX and not path.exists():
        packed = path.with_name(path.name + GZ_SUFFIX)
        if packed.exists():
            return packed
    return path


def table_exists(path: str | Path) -> bool:
    """Whether the table `path` exists, plain or compressed."""
    return table_path(path).is_file()


def open_table(path: str | Path) -> TextIO:
    """Open a CSV table for reading as text (newline='' as the csv module wants), plain or gzip-compressed."""
    path = table_path(path)
    if path.suffix == GZ_SUFFIX:
        return gzip.open(path, "rt", newline="", encoding="utf-8")
    return open(path, newline="", encoding="utf-8")


def read_table(path: str | Path) -> list[dict]:
    """The rows of a CSV table (plain or compressed) as dicts of strings."""
    with open_table(path) as f:
        return list(csv.DictReader(f))
