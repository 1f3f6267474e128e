"""The TorchRL environment of a group of simulated robots and the force curriculum transform. It builds on
`robot`, `sim` and `task`, and is the first layer to import torch; it imports nothing of `rl` or above."""
