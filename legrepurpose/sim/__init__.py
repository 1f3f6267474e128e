"""The simulation: PyBullet clients, floor models, the servo and spring laws, and the group of robots stepped
together. It builds on `robot` (and may use `task`); it imports pybullet and numpy, never torch."""
