"""The policy as the host runs it on the robot, and how fast it answers.

`resolve_policy` turns 'zero' (action 0: the nominal pose), a policy file ('shipped', a deployable policy or a
training checkpoint, loaded with torch, here only, on one thread, by `legrepurpose.rl.resolve.resolve_policy`), a
callable obs [n, 46] float32 -> actions [n, 8], or a `legrepurpose.rl.resolve.ResolvedPolicy` into a
ResolvedPolicy, whose label meta.json records. `policy_latency_s` times one call on a neutral observation, the
check `deploy.run_trial` makes before it touches the robot. Importing this module imports no torch.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np

from legrepurpose.rl.resolve import ResolvedPolicy
from legrepurpose.rl.resolve import resolve_policy as resolve_policy_spec
from legrepurpose.task.observation import observation_size


def resolve_policy(policy) -> ResolvedPolicy:
    """'zero', a policy file ('shipped', a deployable policy or a checkpoint; loaded with torch, here only), a
    callable or a ResolvedPolicy, as a ResolvedPolicy."""
    if isinstance(policy, ResolvedPolicy):
        return policy
    if isinstance(policy, (str, os.PathLike)):
        # 'random' names a file here: the robot takes no random actions. A file that is no policy raises
        # PolicyFileError (a ValueError) naming it.
        resolved = resolve_policy_spec(policy, allow_random=False)
        if resolved.path is not None:
            import torch

            # One small MLP every 10 ms: a single thread is fastest and leaves the other cores to the link's reader
            # (on a 2-core laptop two torch threads took 34 ms a step against 0.4 ms for one).
            torch.set_num_threads(1)
        return resolved
    if callable(policy):
        return ResolvedPolicy(policy, getattr(policy, "__name__", type(policy).__name__))
    raise TypeError(f"policy must be 'zero', a checkpoint path or a callable; got {policy!r}")


def policy_latency_s(policy: Callable[[np.ndarray], np.ndarray], calls: int = 5) -> float:
    """Median time of one policy call on a neutral observation, s, after a warm-up call (lazy initialisation)."""
    obs = np.zeros((1, observation_size(getattr(policy, "gait_clock_hz", 0.0) > 0)), dtype=np.float32)
    policy(obs)
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        policy(obs)
        times.append(time.perf_counter() - t)
    return float(np.median(times))
