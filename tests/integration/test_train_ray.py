"""Scale-out: training with TorchRL's Ray collector on a local 2-worker Ray cluster (skipped without ray)."""

import csv
import dataclasses

import pytest
import torch

ray = pytest.importorskip("ray")

from legrepurpose.config import smoke  # noqa: E402
from legrepurpose.rl.collectors import push_curriculum  # noqa: E402
from legrepurpose.rl.runner import Trainer  # noqa: E402


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_backend_trains_and_syncs_the_curriculum(ray_cluster, tmp_path):
    """--backend ray: two remote collectors feed PPO updates (log rows, a checkpoint), and the trainer's
    curriculum mask reaches every remote env (read back from the workers after a push)."""
    cfg = dataclasses.replace(smoke(), backend="ray", num_workers=2, robots_per_worker=4, steps_per_update=8,
                              total_updates=2, checkpoint_every=1)
    trainer = Trainer(cfg, tmp_path)
    last = trainer.run(progress=False)
    assert last is not None and last.exists()
    with open(tmp_path / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert all(int(r["frames"]) == cfg.frames_per_update * (i + 1) for i, r in enumerate(rows))

    from legrepurpose.rl.collectors import make_collector

    collector = make_collector(cfg, trainer.curriculum, trainer.actor)
    try:
        trainer.curriculum.unlocked[3, 0, 0, 0, 0] = True
        push_curriculum(collector, trainer.curriculum)
        masks = ray.get([a.__ray_call__.remote(
            lambda c: c.env.transform.curriculum.unlocked_tensor.clone()) for a in collector.remote_collectors])
        for mask in masks:
            assert torch.equal(mask, trainer.curriculum.unlocked_tensor)
    finally:
        collector.shutdown()
