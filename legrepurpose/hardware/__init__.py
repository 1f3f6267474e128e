"""Host side of the robot's serial protocol (version 1): codec and link.

`protocol` frames, checks and (de)serialises messages; `link` runs them over
a serial port. Both use the standard library and pyserial only (no torch, no
pybullet), so deployment and logging stay light. The contract they follow is
docs/protocol.md.
"""
