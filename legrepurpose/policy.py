"""The shared, design-conditioned actor-critic (paper II-B.1): MLP 512-256-128, ELU.

Sizes come from the env's specs. The actor is a Gaussian over the 8 actions
with a learned, state-independent standard deviation; the env clips actions
to [-1, 1]. The critic is a separate MLP of the same hidden sizes.

Policy files, all read by `read_policy_file` (and loaded by `load_policy`), which every consumer uses
(evaluation, rollout, the host controller, warm starts):
- a deployable policy (`write_deployable`; the package ships one, `--policy shipped`): the actor's head
  only, with its sizes, gait clock, network class, action rule, unlocked cells per design and provenance,
  under 1 MB;
- a training checkpoint (`train.Trainer.save`: also critic, optimiser, normaliser, curriculum and RNG state);
- a `warmstart` actor file.
Anything else is refused with a `PolicyFileError` (a ValueError) that names the file and what is wrong.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import LowRankMultivariateNormal
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from .observation import CLOCK_SIZE, OBS_SIZE, observation_size

HIDDEN = (512, 256, 128)
INIT_LOG_STD = 0.0
"""Initial exploration: std 1 in action units (0.5 rad), the study's (its actor's log-std starts at 0).

The servos (about 9 Hz bandwidth) low-pass the 100 Hz target noise, so the
joints move far less than the targets; our first two laptop runs started at
std 0.3 and never explored a gait (results/training_runs/)."""


class GaussianHead(nn.Module):
    """Maps observations to (loc, scale) with a learned state-independent log-std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN, init_log_std: float = INIT_LOG_STD):
        super().__init__()
        self.mlp = MLP(in_features=obs_dim, out_features=act_dim, num_cells=list(hidden), activation_class=nn.ELU)
        self.log_std = nn.Parameter(torch.full((act_dim,), init_log_std))
        with torch.no_grad():
            # Small initial actions: the robot starts near its nominal pose.
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            last.weight.mul_(0.01)
            last.bias.zero_()

    def white_std(self) -> torch.Tensor:
        """[act_dim] std of the per-step (white) noise."""
        return self.log_std.clamp(-5.0, 1.0).exp()

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mlp(obs)
        return loc, self.white_std().expand_as(loc)


GAIT_BASIS = 4
"""Gait exploration patterns: a forward and a backward trot of the left legs, the same of the right legs."""
TROT_SIGN = np.array([1.0, -1.0, -1.0, 1.0])
"""Per leg (FL, FR, RL, RR): the diagonal pairs FL+RR and FR+RL swing half a period apart."""
KNEE_TO_HIP = 0.8
"""Knee amplitude relative to the hip's in a basis pattern (the open-loop trot of tests/test_env.py)."""


def _trot_matrices() -> tuple[torch.Tensor, torch.Tensor]:
    """(S, C), each [8, GAIT_BASIS]: a basis pattern is sin(phase) S + cos(phase) C.

    Column 2 side + d (side 0 left, 1 right; d 0 forward, 1 backward) moves
    that side's two legs: hip = g sin(phase), knee = +-KNEE_TO_HIP g cos(phase)
    with g the leg's trot sign; the knee leading the hip by a quarter period
    walks forward, lagging walks backward.
    """
    sin_part, cos_part = np.zeros((8, GAIT_BASIS)), np.zeros((8, GAIT_BASIS))
    for leg, g in enumerate(TROT_SIGN):
        side = 0 if leg in (0, 2) else 1
        for d, lead in enumerate((1.0, -1.0)):
            col = 2 * side + d
            sin_part[2 * leg, col] = g
            cos_part[2 * leg + 1, col] = lead * KNEE_TO_HIP * g
    return torch.as_tensor(sin_part, dtype=torch.float32), torch.as_tensor(cos_part, dtype=torch.float32)


class GaitBasisHead(GaussianHead):
    """A Gaussian head whose covariance adds a low-rank gait part (exploration module).

    Given the observation the action is N(loc, F F^T + diag(sigma_w^2)) with
    F = trot_basis(clock) diag(sigma_b) [8, GAIT_BASIS]: the same mean as
    GaussianHead, plus exploration along four trot patterns at the gait
    clock's phase, each with a learned sigma. Needs the gait clock.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=HIDDEN, init_log_std: float = INIT_LOG_STD,
                 gait_noise_std: float = 0.5, gait_noise_min: float = 0.0):
        if obs_dim != observation_size(clock=True) or act_dim != 8:
            raise ValueError(f"gait noise needs the gait clock in the observation ({observation_size(True)} floats) "
                             f"and 8 actions; got obs_dim {obs_dim}, act_dim {act_dim}")
        super().__init__(obs_dim, act_dim, hidden, init_log_std)
        self.log_std_gait = nn.Parameter(torch.full((GAIT_BASIS,), math.log(gait_noise_std)))
        # An optional floor keeps the gait exploration alive while the mean learns (the mean alone is deployed).
        self.min_log_gait = math.log(gait_noise_min) if gait_noise_min > 0 else -5.0
        sin_part, cos_part = _trot_matrices()
        self.register_buffer("sin_part", sin_part, persistent=False)
        self.register_buffer("cos_part", cos_part, persistent=False)

    def gait_std(self) -> torch.Tensor:
        """[GAIT_BASIS] sigma of each basis pattern's amplitude."""
        return self.log_std_gait.clamp(self.min_log_gait, 1.0).exp()

    def trot_basis(self, obs: torch.Tensor) -> torch.Tensor:
        """[..., 8, GAIT_BASIS] the basis patterns at the phase the observation's clock block shows."""
        clock = obs[..., OBS_SIZE:OBS_SIZE + CLOCK_SIZE]
        return clock[..., 0, None, None] * self.sin_part + clock[..., 1, None, None] * self.cos_part

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loc [..., 8], cov_factor [..., 8, GAIT_BASIS], cov_diag [..., 8])."""
        loc = self.mlp(obs)
        factor = self.trot_basis(obs) * self.gait_std()
        return loc, factor, (self.white_std() ** 2).expand_as(loc)


def spec_sizes(env) -> tuple[int, int]:
    """(observation size, action size) read from an env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.full_action_spec[env.action_key].shape[-1]
    return int(obs_dim), int(act_dim)


def make_actor(obs_dim: int, act_dim: int, action_spec=None, gait_noise_std: float = 0.0,
               init_log_std: float = INIT_LOG_STD, gait_noise_min: float = 0.0) -> ProbabilisticActor:
    """The stochastic actor: writes "loc" and "scale" (or, with gait noise, "cov_factor" and "cov_diag"),
    "action" and its log-probability."""
    if gait_noise_std <= 0:
        head = TensorDictModule(GaussianHead(obs_dim, act_dim, init_log_std=init_log_std),
                                in_keys=["observation"], out_keys=["loc", "scale"])
        return ProbabilisticActor(head, in_keys=["loc", "scale"], out_keys=["action"], spec=action_spec,
                                  distribution_class=IndependentNormal, return_log_prob=True)
    keys = ["loc", "cov_factor", "cov_diag"]
    head = TensorDictModule(GaitBasisHead(obs_dim, act_dim, init_log_std=init_log_std, gait_noise_std=gait_noise_std,
                                          gait_noise_min=gait_noise_min), in_keys=["observation"], out_keys=keys)
    return ProbabilisticActor(head, in_keys=keys, out_keys=["action"], spec=action_spec,
                              distribution_class=LowRankMultivariateNormal, return_log_prob=True)


def make_critic(obs_dim: int) -> ValueOperator:
    """The state-value network."""
    mlp = MLP(in_features=obs_dim, out_features=1, num_cells=list(HIDDEN), activation_class=nn.ELU)
    return ValueOperator(mlp, in_keys=["observation"])


def make_actor_critic(env, gait_noise_std: float = 0.0, init_log_std: float = INIT_LOG_STD,
                      gait_noise_min: float = 0.0) -> tuple[ProbabilisticActor, ValueOperator]:
    """Actor and critic sized from the env's specs (no size typed twice)."""
    obs_dim, act_dim = spec_sizes(env)
    actor = make_actor(obs_dim, act_dim, env.full_action_spec[env.action_key], gait_noise_std, init_log_std,
                       gait_noise_min)
    return actor, make_critic(obs_dim)


class DeterministicPolicy:
    """numpy in, numpy out: the actor's mean action, clipped to [-1, 1] (deployment and evaluation).

    `gait_clock_hz` is the observation contract the policy was trained with
    (0: the study's 46 floats; else the gait clock is appended): whoever
    builds its observations (evaluation env, host controller) reads it here.
    """

    def __init__(self, head: GaussianHead, gait_clock_hz: float = 0.0):
        self.head = head.eval()
        self.gait_clock_hz = float(gait_clock_hz)
        self.obs_dim = head.mlp[0].in_features

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        loc = self.head(torch.as_tensor(np.asarray(obs, np.float32)))[0]
        return loc.clamp(-1.0, 1.0).numpy().astype(np.float64)


def head_state_dict(actor_state: dict) -> dict:
    """The head's own entries (mlp.*, log_std, ...) of a saved `make_actor` state dict."""
    prefix = "module.0.module."
    return {k[len(prefix):]: v for k, v in actor_state.items() if k.startswith(prefix)}


# ----- policy files ------------------------------------------------------------------------------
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
    from .resources import SHIPPED, shipped_policy_path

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


def policy_from_state(path: Path, state: dict) -> DeterministicPolicy:
    """The deterministic policy of a policy file already read (`read_policy_file`)."""
    head, clock_hz = _head_from_state(Path(path), state)
    return DeterministicPolicy(head, clock_hz)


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
        from .curriculum import ForceCurriculum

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
    root = Path(__file__).resolve().parents[1]
    try:
        return run_dir.resolve().relative_to(root).as_posix()
    except ValueError:
        return run_dir.resolve().name


def deployable_policy(checkpoint: str | Path, source_run: str | None = None) -> dict:
    """The deployable form of a training checkpoint: the actor's head (the mean MLP and its noise parameters,
    which the deterministic policy does not use) and everything needed to run it and to say where it came from.

    Keys: format, format_version; actor_head (state dict), network (class, hidden sizes, activation),
    obs_dim, act_dim, gait_clock_hz, action (how the deterministic action is formed); unlocked_cells (per design,
    [k, 4] cell indices) and design_names; update, frames; train_config (the run's config); provenance (source run,
    checkpoint name and sha256, update, samples, floor model, the training code's and the writer's git commits).
    """
    from .design import DESIGNS
    from .evaluate import file_sha256
    from .runinfo import git_state
    from .sim import SimConfig

    path, state = read_policy_file(checkpoint)
    if is_deployable(state):
        raise PolicyFileError(f"policy file {path}: already a deployable policy, not a training checkpoint")
    head, clock_hz = _head_from_state(path, state)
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
        "action": {"deterministic": "mean of the Gaussian (actor_head's mlp), clipped to [-1, 1]",
                   "low": -1.0, "high": 1.0},
        "unlocked_cells": [torch.as_tensor(c, dtype=torch.int16) for c in cells],
        "design_names": list(state.get("design_names", [d.name for d in DESIGNS])),
        "update": state.get("update"), "frames": state.get("frames"), "train_config": config,
        "provenance": {
            "source_run": run_label(run_dir), "checkpoint": path.name, "checkpoint_sha256": file_sha256(path),
            "update": state.get("update"), "samples": state.get("frames"),
            "floor": SimConfig.from_dict(config.get("env", {}).get("sim")).floor,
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


def gait_clock_hz(policy) -> float:
    """The gait clock frequency a policy callable expects in its observation (0 for 'zero' and plain callables)."""
    return float(getattr(policy, "gait_clock_hz", 0.0))
