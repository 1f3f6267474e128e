"""The evaluation sweep spread over processes: one task per design, on local cores or a Ray cluster.

Same results as `evaluate.evaluate`: each design's trials are seeded from
(seed, design) alone, so neither the backend nor the number of jobs changes
the table. Each task evaluates one design into its own folder; the parts are
then gathered into the sweep's `parts/` and `evaluate` assembles the table,
maps and meta.json from them (and resumes: finished designs are not rerun).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from ..config import EvalConfig
from .evaluate import check_designs, evaluate


def design_part(policy: str, out_dir: str, cfg: EvalConfig, design: int, env_config=None) -> str:
    """Evaluate one design into out_dir/design_NN/ (a task body); returns its part file."""
    import torch

    torch.set_num_threads(1)
    folder = Path(out_dir) / f"design_{design:02d}"
    evaluate(policy, folder, cfg, designs=[design], progress=False, env_config=env_config)
    return str(folder / "parts" / f"design_{design:02d}.csv")


def _gather(out: Path, designs: list[int], run_tasks) -> None:
    """Run `run_tasks(todo)` for the designs without a part, then move each task's part into out/parts."""
    (out / "parts").mkdir(parents=True, exist_ok=True)
    todo = [d for d in designs if not (out / "parts" / f"design_{d:02d}.csv").exists()]
    for d, part in run_tasks(todo):
        shutil.copy(part, out / "parts" / f"design_{d:02d}.csv")
        shutil.rmtree(Path(part).parents[1])


def _design_task(args) -> tuple[int, str]:
    """`design_part` for a process pool: (design, part file)."""
    policy, out_dir, cfg, design, env_config = args
    return design, design_part(policy, out_dir, cfg, design, env_config)


def evaluate_jobs(policy: str, out_dir, cfg: EvalConfig = EvalConfig(), designs: list[int] | None = None,
                  jobs: int = 2, env_config=None) -> Path:
    """Run the designs in `jobs` local processes (spawned, a design each at a time), then assemble."""
    import multiprocessing as mp

    designs = check_designs(designs)
    out = Path(out_dir)

    def run_tasks(todo):
        with mp.get_context("spawn").Pool(jobs) as pool:
            yield from pool.imap_unordered(_design_task, [(policy, str(out), cfg, d, env_config) for d in todo])

    _gather(out, designs, run_tasks)
    return evaluate(policy, out, cfg, designs=designs, progress=False, env_config=env_config)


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

    _gather(out, designs, run_tasks)
    return evaluate(policy, out, cfg, designs=designs, progress=False, env_config=env_config)
