"""The force-based locomotion task: reward terms, commands and input ranges, termination, the observation and
the trial metrics (cost of transport, settled means). It may import `robot`; it imports numpy only, neither
torch nor pybullet."""
