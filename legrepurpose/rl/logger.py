"""The training log: one CSV row per update (and TensorBoard scalars), the per-update batch statistics it
records, the truncation of log.csv to a checkpoint on resume, and its compressed form between runs.

A run appends to the plain `log.csv`. A log larger than `LOG_PACK_BYTES` is stored as `log.csv.gz` when a
run ends (`pack_log`; a long campaign's log stays a few MB in the repository) and made plain again when the
run is resumed (`unpack_log`). Readers take either form (`legrepurpose.tables`)."""

from __future__ import annotations

import csv
import gzip
import os
import shutil
from pathlib import Path

from tensordict import TensorDict

from ..task import rewards

LOG_PACK_BYTES = 1 << 20
"""A training log larger than this (bytes) is kept gzip-compressed between runs (`pack_log`)."""


def batch_statistics(batch: TensorDict) -> dict:
    """Per-update means of each reward term, of r_v, and of finished episodes' mean r_v."""
    nxt = batch["next"]
    out = {f"rew_{k}": float(nxt["reward_terms", k].mean()) for k in rewards.REWARD_WEIGHTS}
    out["r_v"] = out["rew_r_v"]
    out["reward"] = float(nxt["reward"].mean())
    done = nxt["done"].squeeze(-1)
    out["episode_rv_mean"] = float(nxt["episode_rv_mean"].squeeze(-1)[done].mean()) if done.any() else float("nan")
    out["terminated_frac"] = float(nxt["terminated"].float().mean())
    return out


class CsvLogger:
    """Appends one row per update to a CSV file (header from the first row), flushed every row.

    Also writes TensorBoard scalars under `tensorboard/` beside it when the
    tensorboard package is installed.
    """

    def __init__(self, path: Path):
        self.path, self.file, self.writer = path, None, None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(path.parent / "tensorboard"))
        except ImportError:  # tensorboard is optional
            self.tb = None

    def write(self, row: dict) -> None:
        """Append `row` (the header comes from the first row of a new file) and flush."""
        if self.tb is not None:
            for key, value in row.items():
                if key != "update" and isinstance(value, (int, float)):
                    self.tb.add_scalar(key, value, row["update"])
        if self.writer is None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            fields = list(row) if new else _extend_header(self.path, list(row))
            self.file = open(self.path, "a", newline="")
            self.writer = csv.DictWriter(self.file, fieldnames=fields, extrasaction="ignore")
            if new:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        """Close the CSV file and the TensorBoard writer."""
        if self.file:
            self.file.close()
        if self.tb is not None:
            self.tb.close()


def _extend_header(path: Path, keys: list[str]) -> list[str]:
    """The columns of the existing log `path` followed by those of `keys` it lacks (a resume that logs more, say
    "loss_mirror" after turning symmetry on); when there are such, the file is rewritten atomically with the
    longer header, its earlier rows blank in the new columns."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0] if rows else []
    extra = [k for k in keys if k not in header]
    if not extra:
        return header
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header + extra)
        w.writerows(r + [""] * len(extra) for r in rows[1:])
    os.replace(tmp, path)
    return header + extra


def truncate_log(path: Path, update: int) -> int:
    """Drop the rows of log.csv logged after `update` (the checkpoint a resume starts from: those updates are
    redone) and a last row cut short by a kill; returns how many rows went. Kept rows stay byte for byte; the file
    is replaced atomically."""
    if not path.is_file():
        return 0
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return 0
    header = next(csv.reader([lines[0]]))
    if "update" not in header:
        raise ValueError(f"{path}: no 'update' column; not a training log")
    col, keep = header.index("update"), [lines[0]]
    for line in lines[1:]:
        fields = next(csv.reader([line]), [])
        whole = line.endswith("\n") and len(fields) == len(header) and fields[col].strip().isdigit()
        if whole and int(fields[col]) <= update:
            keep.append(line)
    dropped = len(lines) - len(keep)
    if dropped:
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            f.write("".join(keep))
        os.replace(tmp, path)
    return dropped


def _packed(path: Path) -> Path:
    return path.with_name(path.name + ".gz")


def pack_log(path: Path, min_bytes: int | None = None) -> Path:
    """Store the log `path` (log.csv) as path.gz when it is larger than `min_bytes` (None: `LOG_PACK_BYTES`):
    the compressed copy is written atomically, then the plain file removed (a kill in between leaves two copies
    of the same rows, and the plain one is the log: `unpack_log`). Returns the file that holds the log."""
    min_bytes = LOG_PACK_BYTES if min_bytes is None else min_bytes
    if not path.is_file() or path.stat().st_size <= min_bytes:
        return path
    packed = _packed(path)
    tmp = packed.with_name(packed.name + ".tmp")
    with open(path, "rb") as src, gzip.open(tmp, "wb") as dst:
        shutil.copyfileobj(src, dst)
    os.replace(tmp, packed)
    path.unlink()
    return packed


def unpack_log(path: Path) -> None:
    """Make `path` (log.csv) the plain log a resumed run appends to: where only path.gz holds it, it is
    decompressed to `path` atomically and the .gz removed. Where both exist the plain file is the log (packing and
    unpacking remove the other copy only once theirs is whole, and a run appends only to the plain one), so the
    .gz goes."""
    packed = _packed(path)
    if not packed.is_file():
        return
    if not path.is_file():
        tmp = path.with_name(path.name + ".tmp")
        with gzip.open(packed, "rb") as src, open(tmp, "wb") as dst:
            shutil.copyfileobj(src, dst)
        os.replace(tmp, path)
    packed.unlink()
