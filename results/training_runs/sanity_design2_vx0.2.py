"""Sanity check of the learning pipeline: one design (2), one command (vx = +0.2 m/s, wz = 0), single process."""
import dataclasses
import sys

import numpy as np
import torch

import legrepurpose.curriculum as C
from legrepurpose import train as T
from legrepurpose.env import EnvConfig


def fixed_sample(self, n):
    rng = self._generator()
    designs = np.full(n, 2)
    cells = C.sample_cells(self.curriculum.unlocked, designs, rng)
    force, command = C.sample_force_and_command(cells, rng, self.config)
    command[:, 0], command[:, 1] = 0.2, 0.0
    return designs, cells, force, command

C.CurriculumTransform._sample = fixed_sample
if __name__ == "__main__":
    # sanity_design2_vx0.2.py trot|white RUN_DIR MINUTES   (a new run)
    # sanity_design2_vx0.2.py resume RUN_DIR MINUTES       (continue one, its own config)
    mode, run_dir, minutes = sys.argv[1], sys.argv[2], float(sys.argv[3])
    torch.set_num_threads(1)
    if mode == "resume":
        T.train(None, run_dir, resume=True, overrides={"max_minutes": minutes}, progress=False)
        sys.exit(0)
    cfg = dataclasses.replace(T.laptop(), num_workers=0, robots_per_worker=64, trainer_threads=1,
                              max_minutes=minutes, checkpoint_every=100)
    if mode == "trot":
        cfg = dataclasses.replace(cfg, init_std=0.3, gait_noise_std=0.4, gait_noise_min=0.3,
                                  env=EnvConfig(gait_clock_hz=4.0))
    T.train(cfg, run_dir, progress=False)
