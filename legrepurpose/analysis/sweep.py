"""The evaluation sweep spread over processes: one task per design, on local cores or a Ray cluster.

Same results as `evaluate.evaluate`: each design's trials are seeded from
(seed, design) alone, so neither the backend nor the number of jobs changes
the table. Each task evaluates one design into its own folder; the parts are
then gathered into the sweep's `parts/` and `evaluate` assembles the table,
maps and meta.json from them (and resumes: finished designs are not rerun).

Local workers die with the sweep: each watches for its parent to be gone
(killed, even by SIGKILL) and exits, and a SIGTERM to the sweep terminates
its pool before it exits (`worker_pool`).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from ..config import EvalConfig
from .evaluate import check_designs, evaluate

if TYPE_CHECKING:
    from multiprocessing.pool import Pool


def design_part(policy: str, out_dir: str, cfg: EvalConfig, design: int, env_config=None) -> str:
    """Evaluate one design into out_dir/design_NN/ (a task body); returns its part file."""
    import torch

    torch.set_num_threads(1)
    folder = Path(out_dir) / f"design_{design:02d}"
    evaluate(policy, folder, cfg, designs=[design], progress=False, env_config=env_config)
    return str(folder / "parts" / f"design_{design:02d}.csv")


def _gather(out: Path, designs: list[int], run_tasks) -> tuple[float, list[int]]:
    """Run `run_tasks(todo)` for the designs without a part, then move each task's part into out/parts; returns
    the wall time (s) it took and the designs whose parts were already there (finished by an earlier run)."""
    t0 = time.time()
    (out / "parts").mkdir(parents=True, exist_ok=True)
    todo = [d for d in designs if not (out / "parts" / f"design_{d:02d}.csv").exists()]
    for d, part in run_tasks(todo):
        shutil.copy(part, out / "parts" / f"design_{d:02d}.csv")
        shutil.rmtree(Path(part).parents[1])
    return time.time() - t0, [d for d in designs if d not in todo]


def _assemble(policy: str, out: Path, cfg: EvalConfig, designs: list[int], env_config,
              gathered: tuple[float, list[int]], **backend) -> Path:
    """`evaluate` over the gathered parts, then meta.json's elapsed_s made this run's wall time (the fan-out
    and the assembly; `evaluate` alone would time only the assembly), resumed_designs the designs an earlier
    run finished (their time is not in elapsed_s), and the backend recorded."""
    fan_out_s, resumed = gathered
    t0 = time.time()
    trials = evaluate(policy, out, cfg, designs=designs, progress=False, env_config=env_config)
    meta_path = out / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["elapsed_s"] = fan_out_s + time.time() - t0
    meta["resumed_designs"] = resumed
    meta.update(backend)
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return trials


PARENT_POLL_S = 1.0
"""How often (s) a pool worker checks that the process that started it is still alive."""


def _exit_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Pool initializer: a daemon thread ends this worker (`os._exit(1)`) once its parent `parent_pid` is gone.

    An orphan is handed to another parent, so its `os.getppid()` changes; polling
    it works on any POSIX system (no prctl), at the cost of up to `poll_s` of delay.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _exit_on_sigterm(signum, frame) -> None:
    """SIGTERM handler of a process running a pool: leave through SystemExit, so the pool is terminated on the way."""
    raise SystemExit(128 + signum)


@contextmanager
def worker_pool(jobs: int) -> Iterator[Pool]:
    """A spawned `multiprocessing` pool of `jobs` workers that do not outlive this process.

    Each worker exits within `PARENT_POLL_S` of this process's death
    (`_exit_with_parent`); while the pool is open a SIGTERM here (from the
    main thread's handler) terminates the workers before this process exits.
    The pool is terminated when the block is left, the previous SIGTERM handler
    restored.
    """
    import multiprocessing as mp

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, not {jobs}")
    main = threading.current_thread() is threading.main_thread()  # signal handlers are the main thread's alone
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm) if main else None
    try:
        pool = mp.get_context("spawn").Pool(jobs, initializer=_exit_with_parent, initargs=(os.getpid(),))
        try:
            yield pool
        finally:
            pool.terminate()
            pool.join()
    finally:
        if main:  # a handler installed outside Python reads back as None: the default is the best left to restore
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _design_task(args) -> tuple[int, str]:
    """`design_part` for a process pool: (design, part file)."""
    policy, out_dir, cfg, design, env_config = args
    return design, design_part(policy, out_dir, cfg, design, env_config)


def evaluate_jobs(policy: str, out_dir, cfg: EvalConfig = EvalConfig(), designs: list[int] | None = None,
                  jobs: int = 2, env_config=None) -> Path:
    """Run the designs in `jobs` local processes (spawned, a design each at a time; `worker_pool`), then assemble."""
    designs = check_designs(designs)
    out = Path(out_dir)

    def run_tasks(todo):
        with worker_pool(jobs) as pool:
            yield from pool.imap_unordered(_design_task, [(policy, str(out), cfg, d, env_config) for d in todo])

    return _assemble(policy, out, cfg, designs, env_config, _gather(out, designs, run_tasks), backend="local",
                     jobs=jobs)


def evaluate_ray(policy: str, out_dir, cfg: EvalConfig = EvalConfig(), designs: list[int] | None = None,
                 address: str | None = None, env_config=None) -> Path:
    """Run each design as a Ray task, gather the parts, then assemble the table with `evaluate`."""
    import ray

    designs = check_designs(designs)
    out = Path(out_dir)
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1)(design_part)

    def run_tasks(todo):
        return zip(todo, ray.get([task.remote(policy, str(out), cfg, d, env_config) for d in todo]))

    return _assemble(policy, out, cfg, designs, env_config, _gather(out, designs, run_tasks), backend="ray")
