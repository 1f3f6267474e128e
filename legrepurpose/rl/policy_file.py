"""Policy files, all read by `read_policy_file` (and loaded by `load_policy`), which every consumer uses
(evaluation, rollout, the host controller, warm starts):
- a deployable policy (`write_deployable`; the package ships one, `--policy shipped`): the actor's head
  only, with its sizes, gait clock, network class, action rule, unlocked cells per design and provenance,
  under 1 MB;
- a training checkpoint (`rl.checkpoint.save_checkpoint`: also critic, optimiser, normaliser, curriculum and
  RNG state);
- a `warmstart` actor file.
Anything else is refused with a `PolicyFileError` (a ValueError) that names the file and what is wrong.
All of them hold plain data only (state dicts, tensors, numpy arrays, numbers, strings): no class of this
package is pickled, so a file reads whatever the modules are called.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..task.observation import observation_size
from .policy import HIDDEN, DeterministicPolicy, GaitBasisHead, GaussianHead, actor_head, head_state_dict

DEPLOYABLE_FORMAT = "legrepurpose.deployable_policy"
DEPLOYABLE_VERSION = 1
"""The deployable policy file: the actor's head only, with what it takes to run it (see `deployable_policy`)."""
_CHECKPOINT_KEYS = ("actor", "obs_dim", "act_dim")
_DEPLOYABLE_KEYS = ("format_version", "actor_head", "network", "obs_dim", "act_dim", "gait_clock_hz", "unlocked_cells")


class PolicyFileError(ValueError):
    """A file given as a policy that is not one: missing, empty, truncated, not a torch file, or of another
    structure. The message names the file and what is wrong with it."""


def policy_path(spec: str | Path) -> Path:
    """The file a policy argument names: 'shipped' is the package's deployable policy, anything else a path."""
    from ..resources import SHIPPED, shipped_policy_path

    if str(spec) == SHIPPED:
        path = shipped_policy_path()
        if not path.is_file():
            raise PolicyFileError(f"policy file {path}: the package's shipped policy is missing "
                                  "(reinstall legrepurpose)")
        return path
    path = Path(spec)
    if not path.is_file():
        raise PolicyFileError(f"policy file {path}: no such file (give a policy file, a training checkpoint or "
                              f"'{SHIPPED}')")
    return path


def _first_line(e: BaseException) -> str:
    """An exception as one short line: its type and the first sentence of its message."""
    lines = str(e).strip().splitlines()
    if not lines:
        return type(e).__name__
    sentence = lines[0].split(". ")[0].rstrip(".")
    return f"{type(e).__name__}: {sentence[:160]}"


def is_deployable(state: dict) -> bool:
    """Whether a loaded policy file is the deployable format (else a training checkpoint or a bare actor file)."""
    return isinstance(state, dict) and state.get("format") == DEPLOYABLE_FORMAT


def read_policy_file(spec: str | Path) -> tuple[Path, dict]:
    """(path, contents) of a policy file: a deployable policy, a training checkpoint or a `warmstart` actor file.

    Raises PolicyFileError naming the file when it is missing, empty, unreadable (truncated, not a torch
    file) or lacks what a policy needs.
    """
    path = policy_path(spec)
    if path.stat().st_size == 0:
        raise PolicyFileError(f"policy file {path}: the file is empty")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # a truncated archive, random bytes, another pickle: torch and pickle raise many kinds
        raise PolicyFileError(f"policy file {path}: not a readable torch file, truncated or of another kind "
                              f"({_first_line(e)})") from None
    if not isinstance(state, dict):
        raise PolicyFileError(f"policy file {path}: holds a {type(state).__name__}, not a policy (a dict)")
    if is_deployable(state):
        missing = [k for k in _DEPLOYABLE_KEYS if k not in state]
        if missing:
            raise PolicyFileError(f"policy file {path}: deployable policy without {', '.join(missing)}")
        if state["format_version"] > DEPLOYABLE_VERSION:
            raise PolicyFileError(f"policy file {path}: deployable format version {state['format_version']} is newer "
                                  f"than this package reads ({DEPLOYABLE_VERSION}); update legrepurpose")
    else:
        missing = [k for k in _CHECKPOINT_KEYS if k not in state]
        if missing:
            raise PolicyFileError(f"policy file {path}: neither a deployable policy nor a training checkpoint "
                                  f"(no {', '.join(missing)})")
    return path, state


def _head_from_state(path: Path, state: dict) -> tuple[GaussianHead, float]:
    """(the actor's head with its weights, gait clock Hz) of a policy file's contents."""
    if is_deployable(state):
        net = state["network"]
        classes = {"GaussianHead": GaussianHead, "GaitBasisHead": GaitBasisHead}
        if net.get("class") not in classes:
            raise PolicyFileError(f"policy file {path}: unknown network class {net.get('class')!r}")
        hidden = tuple(int(h) for h in net.get("hidden", HIDDEN))
        head_state, clock_hz = state["actor_head"], float(state["gait_clock_hz"])
        build = classes[net["class"]]
    else:
        head_state = head_state_dict(state["actor"])
        clock_hz = float(state.get("config", {}).get("env", {}).get("gait_clock_hz", 0.0))
        hidden = HIDDEN
        # The gait sigmas only shape exploration; the mean action does not use them.
        build = GaitBasisHead if "log_std_gait" in head_state else GaussianHead
    obs_dim, act_dim = int(state["obs_dim"]), int(state["act_dim"])
    if obs_dim != observation_size(clock_hz > 0):
        raise PolicyFileError(f"policy {path}: obs_dim {obs_dim} does not match its gait_clock_hz {clock_hz} "
                              f"(expected {observation_size(clock_hz > 0)})")
    head = build(obs_dim, act_dim, hidden)
    try:
        head.load_state_dict(head_state)
    except (RuntimeError, KeyError, TypeError) as e:
        raise PolicyFileError(f"policy file {path}: actor weights do not fit a {build.__name__} {obs_dim}-"
                              f"{'-'.join(map(str, hidden))}-{act_dim} ({_first_line(e)})") from None
    return head, clock_hz


def action_bound_of(path: Path, state: dict) -> float:
    """The action clip b (actions in [-b, b]) a policy file's contents record: a deployable policy's action.high
    (action.low = -b), a checkpoint's train config (env.action_bound); 1 for files written before the bound was a
    setting. PolicyFileError unless -low = high = b lies in (0, 3] (`EnvConfig.action_bound`)."""
    if is_deployable(state):
        action = state.get("action", {})
        low, high = float(action.get("low", -1.0)), float(action.get("high", 1.0))
    else:
        high = float(state.get("config", {}).get("env", {}).get("action_bound", 1.0))
        low = -high
    if not (low == -high and 0.0 < high <= 3.0):
        raise PolicyFileError(f"policy file {path}: action bounds [{low:g}, {high:g}] are not [-b, b] with b in "
                              "(0, 3]")
    return high


def policy_from_state(path: Path, state: dict) -> DeterministicPolicy:
    """The deterministic policy of a policy file already read (`read_policy_file`), clipping to the file's action
    bound (`action_bound_of`)."""
    head, clock_hz = _head_from_state(Path(path), state)
    return DeterministicPolicy(head, clock_hz, action_bound_of(Path(path), state))


def load_policy(path: str | Path) -> DeterministicPolicy:
    """Load a deployable policy file, a training checkpoint or a bare actor file (or 'shipped', the package's
    deployable policy) as a deterministic policy. PolicyFileError (a ValueError) names a file that is not one."""
    return policy_from_state(*read_policy_file(path))


def unlocked_cells(state: dict, n_designs: int, path: str | Path = "policy") -> list[np.ndarray]:
    """Per design, the [k, 4] cell indices its curriculum unlocked, from a policy file's contents (a deployable
    policy lists them; a training checkpoint holds the curriculum's state)."""
    if is_deployable(state):
        cells = [np.asarray(c, dtype=int).reshape(-1, 4) for c in state["unlocked_cells"]]
    elif "curriculum" in state:
        from ..envs.curriculum import ForceCurriculum

        cur = ForceCurriculum(n_designs)
        cur.load_state_dict(state["curriculum"])
        cells = [np.array(cur.unlocked_cells(d), dtype=int).reshape(-1, 4) for d in range(n_designs)]
    else:
        raise PolicyFileError(f"policy file {path}: has no curriculum, so no unlocked cells (use --cells start|all)")
    if len(cells) != n_designs:
        raise PolicyFileError(f"policy file {path}: lists unlocked cells of {len(cells)} designs, not {n_designs}")
    return cells


def run_label(run_dir: Path) -> str:
    """A run folder as provenance names it: relative to the checkout when it lies inside it, else its name (never
    this machine's absolute path)."""
    root = Path(__file__).resolve().parents[2]
    try:
        return run_dir.resolve().relative_to(root).as_posix()
    except ValueError:
        return run_dir.resolve().name


def deployable_policy(checkpoint: str | Path, source_run: str | None = None) -> dict:
    """The deployable form of a training checkpoint: the actor's head (the mean MLP and its noise parameters,
    which the deterministic policy does not use) and everything needed to run it and to say where it came from.

    Keys: format, format_version; actor_head (state dict), network (class, hidden sizes, activation),
    obs_dim, act_dim, gait_clock_hz, action (how the deterministic action is formed, and its bounds low = -b,
    high = b: the run's `EnvConfig.action_bound`, 1 for runs from before it was a setting); unlocked_cells (per design,
    [k, 4] cell indices) and design_names; update, frames; train_config (the run's config); provenance (source run,
    checkpoint name and sha256, update, samples, floor model, the training code's and the writer's git commits).
    """
    from ..config import SimConfig, from_dict
    from ..robot.design import DESIGNS
    from ..runinfo import file_sha256, git_state

    path, state = read_policy_file(checkpoint)
    if is_deployable(state):
        raise PolicyFileError(f"policy file {path}: already a deployable policy, not a training checkpoint")
    head, clock_hz = _head_from_state(path, state)
    bound = action_bound_of(path, state)
    cells = unlocked_cells(state, len(DESIGNS), path)
    config = state.get("config", {})
    run_dir = Path(source_run) if source_run is not None else path.parent.parent
    train_commit = ""
    if (run_dir / "resumes.jsonl").is_file():
        lines = [json.loads(x) for x in (run_dir / "resumes.jsonl").read_text().splitlines() if x.strip()]
        train_commit = lines[-1].get("git_commit", "") if lines else ""
    if not train_commit and (run_dir / "git.json").is_file():
        train_commit = json.loads((run_dir / "git.json").read_text()).get("commit", "")
    writer = git_state()
    return {
        "format": DEPLOYABLE_FORMAT, "format_version": DEPLOYABLE_VERSION,
        "actor_head": {k: v.detach().clone() for k, v in head.state_dict().items()},
        "network": {"class": type(head).__name__, "activation": "ELU",
                    "hidden": [m.out_features for m in head.mlp.modules() if isinstance(m, nn.Linear)][:-1]},
        "obs_dim": int(state["obs_dim"]), "act_dim": int(state["act_dim"]), "gait_clock_hz": clock_hz,
        "action": {"deterministic": f"mean of the Gaussian (actor_head's mlp), clipped to [{-bound:g}, {bound:g}]",
                   "low": -bound, "high": bound},
        "unlocked_cells": [torch.as_tensor(c, dtype=torch.int16) for c in cells],
        "design_names": list(state.get("design_names", [d.name for d in DESIGNS])),
        "update": state.get("update"), "frames": state.get("frames"), "train_config": config,
        "provenance": {
            "source_run": run_label(run_dir), "checkpoint": path.name, "checkpoint_sha256": file_sha256(path),
            "update": state.get("update"), "samples": state.get("frames"),
            "floor": from_dict(SimConfig, config.get("env", {}).get("sim"), config.get("version", 0)).floor,
            "training_git_commit": train_commit, "written_by_git_commit": writer["commit"],
            "written_by_git_dirty": writer["dirty"],
        },
    }


def write_deployable(checkpoint: str | Path, out_path: str | Path, source_run: str | None = None) -> Path:
    """Write `deployable_policy(checkpoint)` to out_path atomically; returns out_path."""
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(deployable_policy(checkpoint, source_run), tmp)
    tmp.replace(out)
    return out


def load_actor_mean(actor, path: str | Path) -> None:
    """Copy the mean network (head.mlp) of the actor saved in `path` (a `warmstart` actor file, a training
    checkpoint or a deployable policy, read by `read_policy_file`) into `actor`; its noise parameters stay
    as configured. Sizes must match."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"train config: field 'init_actor' = '{path}' is not a file")
    try:
        _, state = read_policy_file(path)
    except PolicyFileError as e:
        raise ValueError(f"train config: field 'init_actor': {e}") from None
    head_state = state["actor_head"] if is_deployable(state) else head_state_dict(state["actor"])
    mean = {k: v for k, v in head_state.items() if k.startswith("mlp.")}
    head = actor_head(actor)
    want = head.mlp[0].in_features
    if state.get("obs_dim") != want:
        raise ValueError(f"train config: field 'init_actor' = '{path}' has obs_dim {state.get('obs_dim')}; this run's "
                         f"observation has {want} floats (check --gait-clock-hz)")
    missing, unexpected = head.load_state_dict(mean, strict=False)
    if unexpected or any(k.startswith("mlp.") for k in missing):
        raise ValueError(f"init_actor '{path}': mean network does not match (missing {missing}, extra {unexpected})")
