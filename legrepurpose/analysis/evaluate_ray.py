"""The evaluation sweep with one Ray task per design (a cluster, or `ray.init()` locally).

Same results as `evaluate.evaluate`: each design's trials are seeded from
(seed, design) alone, so the backend does not change the table.
"""

from __future__ import annotations

from pathlib import Path

from ..config import EvalConfig
from .evaluate import evaluate


def _design_part(policy: str, out_dir: str, cfg: EvalConfig, design: int, env_config=None) -> str:
    """Evaluate one design into out_dir/parts (a Ray task body)."""
    import torch

    torch.set_num_threads(1)
    evaluate(policy, Path(out_dir) / f"ray_design_{design:02d}", cfg, designs=[design], progress=False,
             env_config=env_config)
    return str(Path(out_dir) / f"ray_design_{design:02d}" / "parts" / f"design_{design:02d}.csv")


def evaluate_ray(policy: str, out_dir, cfg: EvalConfig = EvalConfig(), designs: list[int] | None = None,
                 address: str | None = None, env_config=None) -> Path:
    """Run each design as a Ray task, gather the parts, then assemble the table with `evaluate`."""
    import shutil

    import ray

    from .evaluate import check_designs

    designs = check_designs(designs)
    out = Path(out_dir)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1)(_design_part)
    todo = [d for d in designs if not (out / "parts" / f"design_{d:02d}.csv").exists()]
    for d, part in zip(todo, ray.get([task.remote(policy, str(out), cfg, d, env_config) for d in todo])):
        shutil.copy(part, out / "parts" / f"design_{d:02d}.csv")
        shutil.rmtree(Path(part).parents[1])
    return evaluate(policy, out, cfg, designs=designs, progress=False, env_config=env_config)
