"""A policy argument as a callable: 'zero', 'random', 'shipped' or a policy file.

`resolve_policy` is the one place such an argument is turned into a policy
(rollout, evaluation and the host controller use it). Importing this module
imports no torch, and neither does resolving 'zero' or 'random': torch loads
only when a file is asked for (`rl.policy_file.read_policy_file`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ZERO, RANDOM = "zero", "random"
N_ACTIONS = 8


def zero_policy(obs: np.ndarray) -> np.ndarray:
    """The 'zero' policy: action 0 (the nominal pose) for every robot; obs [n, 46] -> [n, 8]."""
    return np.zeros((len(obs), N_ACTIONS))


def random_policy(seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """The 'random' policy: actions uniform in [-1, 1], drawn from a generator seeded with `seed`."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1.0, 1.0, (len(obs), N_ACTIONS))


@dataclass(frozen=True)
class ResolvedPolicy:
    """A resolved policy argument: the callable, its label, and for a file its path and contents."""

    fn: Callable[[np.ndarray], np.ndarray]
    label: str
    path: Path | None = None
    state: dict = field(default_factory=dict)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.fn(obs)

    @property
    def gait_clock_hz(self) -> float:
        """The gait clock the policy expects in its observation (0: none, the study's 46 floats)."""
        return float(getattr(self.fn, "gait_clock_hz", 0.0))

    @property
    def action_bound(self) -> float:
        """The clip of the policy's actions, [-this, this] (`EnvConfig.action_bound`; 1: the default)."""
        return float(getattr(self.fn, "action_bound", 1.0))


def resolve_policy(spec: str | os.PathLike, seed: int = 0, allow_random: bool = True) -> ResolvedPolicy:
    """'zero', 'random' (unless allow_random is False: then it names a file), 'shipped' or a policy file as a
    ResolvedPolicy; a file that is no policy raises PolicyFileError (a ValueError) naming it."""
    if isinstance(spec, str) and spec == ZERO:
        return ResolvedPolicy(zero_policy, ZERO)
    if isinstance(spec, str) and spec == RANDOM and allow_random:
        return ResolvedPolicy(random_policy(seed), RANDOM)
    from ..resources import SHIPPED
    from .policy_file import policy_from_state, read_policy_file

    path, state = read_policy_file(spec)
    # The package's own policy is labelled 'shipped' (not this machine's path to it), any other by its path.
    label = SHIPPED if str(spec) == SHIPPED else str(path.resolve())
    return ResolvedPolicy(policy_from_state(path, state), label, path, state)
