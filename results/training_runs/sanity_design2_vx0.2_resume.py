"""Sanity check of the learning pipeline: one design (2), one command (vx = +0.2 m/s, wz = 0), single process."""
import sys

import numpy as np
import torch

import legrepurpose.curriculum as C
from legrepurpose import train as T


def fixed_sample(self, n):
    rng = self._generator()
    designs = np.full(n, 2)
    cells = C.sample_cells(self.curriculum.unlocked, designs, rng)
    force, command = C.sample_force_and_command(cells, rng, self.config)
    command[:, 0], command[:, 1] = 0.2, 0.0
    return designs, cells, force, command

C.CurriculumTransform._sample = fixed_sample
if __name__ == "__main__":
    run_dir, minutes = sys.argv[1], float(sys.argv[2])
    torch.set_num_threads(1)
    T.train(None, run_dir, resume=True, overrides={"max_minutes": minutes}, progress=False)
