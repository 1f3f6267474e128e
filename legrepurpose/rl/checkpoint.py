"""Training checkpoints and run folders: writing a checkpoint (atomically, the last K kept), reading one (refusing
a damaged or incomplete file by name), the newest one and the fallback to the newest intact one, and on resume
the merge of the run's config with the allowed overrides and its record in `resumes.jsonl`.

A checkpoint is a dict of plain data (state dicts, tensors, numpy arrays, numbers, strings): no class of this
package is pickled, so checkpoints read whatever the modules are called.
"""

from __future__ import annotations

import json
import os
import pickle
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import torch

from ..config import FLOOR_CONTACTS, RESUME_OVERRIDABLE, TrainConfig, from_dict, to_dict, with_overrides
from ..runinfo import git_state
from ..tables import table_path

CHECKPOINT_KEYS = ("update", "frames", "lr", "actor", "critic", "optimizer", "reward_normalizer", "curriculum",
                   "generator")
"""What a training checkpoint must hold for an exact resume (`rl.runner.Trainer.state`)."""


class UnreadableCheckpoint(ValueError):
    """A checkpoint file that torch cannot read (truncated, damaged, not a torch file) or that lacks what a
    training checkpoint holds; the message names the file."""


def _torch_load(path: Path):
    """torch.load on the CPU; UnreadableCheckpoint naming `path` for a file torch cannot read."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except (PermissionError, FileNotFoundError, IsADirectoryError):
        raise  # the file is there or not, readable or not: not a damaged checkpoint
    except (RuntimeError, OSError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, TypeError,
            AttributeError, ImportError, IndexError, KeyError) as e:  # torch's reader fails on a cut file with EINVAL
        detail = " ".join(str(e).split())[:160]
        raise UnreadableCheckpoint(f"{path} is not a readable checkpoint (truncated, damaged or not a torch file: "
                                   f"{type(e).__name__}: {detail})") from None


def read_checkpoint(path: str | Path, keys: tuple[str, ...] = CHECKPOINT_KEYS) -> dict:
    """A training checkpoint's state; UnreadableCheckpoint naming the file if it is unreadable or lacks one of
    `keys` (default: all a resume needs; a reader of some parts names those)."""
    path = Path(path)
    state = _torch_load(path)
    missing = [k for k in keys if not isinstance(state, dict) or k not in state]
    if missing:
        raise UnreadableCheckpoint(f"{path} is not a training checkpoint (missing {', '.join(missing)})")
    return state


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The newest checkpoint of a run folder."""
    ckpts = sorted((Path(run_dir) / "checkpoints").glob("ckpt_*.pt"))
    if not ckpts:
        raise FileNotFoundError(f"no checkpoint under {Path(run_dir) / 'checkpoints'}")
    return ckpts[-1]


def save_checkpoint(ckpt_dir: Path, update: int, state: dict, keep: int) -> Path:
    """Write `state` as ckpt_<update>.pt in ckpt_dir atomically, keep the newest `keep`; returns its path."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    path = ckpt_dir / f"ckpt_{update:07d}.pt"
    tmp = path.with_suffix(".pt.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    for old in sorted(ckpt_dir.glob("ckpt_*.pt"))[: -keep]:
        old.unlink()
    return path


UNREADABLE_SUFFIX = ".unreadable"
"""An unreadable checkpoint a resume skipped is renamed to ckpt_<update>.pt.unreadable: kept, but no longer the
newest checkpoint, nor counted among the kept ones."""


def read_latest_intact_checkpoint(run_dir: str | Path) -> tuple[Path, dict]:
    """(path, state) of the newest checkpoint of a run that reads whole.

    Newer ones that do not read are set aside (UNREADABLE_SUFFIX) and named in one line on stderr. With no
    checkpoint: FileNotFoundError; with none that reads: ValueError naming them (nothing is renamed then).
    """
    ckpts = sorted((Path(run_dir) / "checkpoints").glob("ckpt_*.pt"))
    if not ckpts:
        raise FileNotFoundError(f"no checkpoint under {Path(run_dir) / 'checkpoints'} to resume from")
    bad = []
    for path in reversed(ckpts):
        try:
            state = read_checkpoint(path)
        except UnreadableCheckpoint:
            bad.append(path)
            continue
        for b in bad:
            os.replace(b, b.with_name(b.name + UNREADABLE_SUFFIX))
        if bad:
            print(f"legrepurpose train: warning: {', '.join(b.name for b in bad)} in {path.parent} does not read "
                  f"(truncated or damaged; kept as *{UNREADABLE_SUFFIX}); resuming from the newest intact checkpoint, "
                  f"{path.name} (update {state['update']})", file=sys.stderr)
        return path, state
    raise ValueError(f"no intact checkpoint under {ckpts[0].parent}: {', '.join(b.name for b in bad)} do not read "
                     "(truncated or damaged)")


def refuse_existing_run(run_dir: Path) -> None:
    """ValueError unless `run_dir` can start a new run: a new run in a folder with another run's checkpoints or log
    would mix the two (config overwritten, old checkpoints kept, log.csv restarted). A folder with only the run
    information of a start that never logged an update may be started over."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"train: --run-dir {run_dir} is a file; a folder is expected")
    ckpts = sorted((run_dir / "checkpoints").glob("ckpt_*.pt"))
    if ckpts:
        raise ValueError(f"train: --run-dir {run_dir} already holds a run (checkpoints up to {ckpts[-1].name}); "
                         f"continue it with --resume {run_dir}, or choose a new --run-dir")
    log = table_path(run_dir / "log.csv")  # plain, or packed between runs (`logger.pack_log`)
    if log.is_file() and log.stat().st_size > 0:
        raise ValueError(f"train: --run-dir {run_dir} already holds a run (log.csv, no checkpoint yet); delete it "
                         "or choose a new --run-dir")


def resume_config(run_dir: str | Path, overrides: dict | None = None) -> tuple[TrainConfig, dict]:
    """(config, changed) of a resume: the run's own config.json with only RESUME_OVERRIDABLE fields of `overrides`
    and the floor model (`overrides["floor"]`, with its contact settings) changed; `changed` maps each field the
    resume changes to [before, after]."""
    saved = json.loads((Path(run_dir) / "config.json").read_text())
    allowed = {k: v for k, v in (overrides or {}).items() if k in RESUME_OVERRIDABLE}
    before = from_dict(TrainConfig, saved)
    cfg = with_overrides(before, allowed)
    changed = {k: [_value_at(before, k), v] for k, v in allowed.items() if _value_at(before, k) != v}
    floor = (overrides or {}).get("floor")
    if floor is not None and floor != before.env.sim.floor:
        # Another floor model from here on, with the contact settings it is built for.
        sim = replace(before.env.sim, floor=floor, **FLOOR_CONTACTS[floor])
        cfg = replace(cfg, env=replace(cfg.env, sim=sim))
        keys = ("floor", *FLOOR_CONTACTS[floor])
        changed["env.sim"] = [{k: getattr(before.env.sim, k) for k in keys}, {k: getattr(sim, k) for k in keys}]
    return cfg, changed


def _value_at(cfg, path: str):
    """The value of a dotted field path of `cfg` (e.g. "env.action_bound")."""
    for name in path.split("."):
        cfg = getattr(cfg, name)
    return cfg


def record_resume(run_dir: Path, cfg: TrainConfig, update: int, changed: dict, log_rows_dropped: int = 0) -> None:
    """Write the resumed run's config.json (`cfg`) and append its line to resumes.jsonl (`append_resume`)."""
    (run_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2) + "\n")
    append_resume(run_dir, update, changed, log_rows_dropped)


def append_resume(run_dir: Path, update: int, changed: dict, log_rows_dropped: int = 0) -> None:
    """Append one line to the run's `resumes.jsonl`: the update it resumes from, when, each field the resume
    changed as [before, after], and the code's git commit (git.json is the run's start). config.json holds only
    the latest values, so this is how a run that changed `entropy_coef` or `steps_per_update` part way still
    describes itself."""
    git = git_state()
    line = {"from_update": update, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "changed": changed,
            "git_commit": git["commit"], "git_dirty": git["dirty"]}
    if log_rows_dropped:
        line["log_rows_dropped"] = log_rows_dropped  # rows logged after the checkpoint, redone from it
    with open(run_dir / "resumes.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")
