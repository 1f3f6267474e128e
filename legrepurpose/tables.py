"""CSV tables, plain or gzip-compressed: one home for reading and writing `NAME.csv` or `NAME.csv.gz`.

Bulky result tables (evaluation trials, training logs) are kept in the repository as `.csv.gz`. Every
reader of a results table opens it through `open_table`, which takes either form: a path ending in `.gz`
is read through gzip, and a plain `.csv` path that does not exist is read from `PATH.gz` when that does.
Tables written whole go through `write_table`; logs that grow row by row while a run goes on keep their
own writer. Standard library only.
"""

from __future__ import annotations

import csv
import gzip
import os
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


def read_columns(path: str | Path) -> dict:
    """A table's columns as float numpy arrays (empty and 'nan' fields are NaN); ValueError for a table with no
    rows."""
    import numpy as np

    rows = read_table(path)
    if not rows:
        raise ValueError(f"{path}: no rows")
    return {k: np.array([float(r[k]) if r[k] not in ("", "nan") else np.nan for r in rows]) for k in rows[0]}


def write_table(path: str | Path, rows, columns) -> Path:
    """Write dict rows under the header `columns` (gzip-compressed when `path` ends in .gz); returns `path`.

    Each value is written as `str` gives it (format numbers before); a key outside `columns` is a ValueError
    and a missing one an empty field. The table is written to a temporary file next to `path` and then
    renamed, so a reader never sees half a table (a failed write leaves neither).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    opener = gzip.open if path.suffix == GZ_SUFFIX else open
    try:
        with opener(tmp, "wt", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=list(columns))
            w.writeheader()
            w.writerows(rows)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path
