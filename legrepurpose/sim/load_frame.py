"""The frame of the external load: which way the force pulls and where it acts, upright and tipped over.

The task's load is f = [fx, fz] at p = [px, pz] (`force_application`, m, m, N, N), given in the heading
frame: x along the body's x axis projected on the floor, z up, origin at the body centre.

- **Direction.** While the robot is upright the force's heading follows the robot's yaw
  (`laws.heading_yaw`, as the study's task defines it). Once the body's up axis is tilted more than
  `TIPPED_TILT_RAD` from the vertical the robot is *tipped*, and the heading is held at the last upright
  one: a tether does not turn over with the robot. (The projected x axis reverses when the body pitches
  over, so a heading read from it would turn the pull around and drag a flipped robot against it.)
- **Point.** p is a point on the robot, where the tether is attached. While upright it sits at p in the
  heading frame (the study's definition; it departs from a body-fixed point by at most |p| sin(tilt) of a
  walking robot's few degrees). From the last upright step on it moves with the body: its coordinates in
  the body frame are frozen at that step's, so the moment p_w x f_w of a tipped robot is that of a tether
  tied to it. The two agree at the moment of tipping, so the point does not jump.

Per robot the frame keeps the last upright heading and body rotation; `reset` sets them from the pose a
robot is reset to, `update` after every control step. The upright path reads the current pose alone, so
it is exactly the heading frame (bit for bit) whatever the updates.
"""

from __future__ import annotations

import numpy as np

from . import laws

TIPPED_TILT_RAD = float(np.deg2rad(60.0))
"""A body whose up axis is tilted more than this from the world vertical is tipped: the load's heading is
held. Below it the projected x axis keeps at least half its length (cos 60 deg), so the heading read from it
is well defined; a walking robot tilts a few degrees, a robot going over passes it on the way."""


class LoadFrame:
    """Per-robot load frame [n] (see the module docstring): held heading and attachment while tipped."""

    def __init__(self, n: int, tipped_tilt_rad: float = TIPPED_TILT_RAD):
        if not 0.0 < tipped_tilt_rad <= np.pi / 2:
            raise ValueError(f"load frame: tipped_tilt_rad = {tipped_tilt_rad} is outside the allowed range "
                             f"(0, {np.pi / 2:.4f}] rad")
        self.min_up_z = float(np.cos(tipped_tilt_rad))
        """Up-axis world z component below which a body is tipped (cos of the tilt)."""
        self.yaw = np.zeros(n)
        """[n] heading (rad) at the last upright update."""
        self.rot = np.tile(np.eye(3), (n, 1, 1))
        """[n, 3, 3] body-to-world rotation at the last upright update."""

    def tipped(self, rot: np.ndarray) -> np.ndarray:
        """[k] bool: bodies of rotations [k, 3, 3] whose up axis is tilted beyond the threshold."""
        return rot[:, 2, 2] < self.min_up_z

    def reset(self, ids, rot: np.ndarray) -> None:
        """Robots `ids` start afresh from rotations [len(ids), 3, 3] (upright or not: their heading is taken)."""
        self.yaw[ids] = laws.heading_yaw(rot)
        self.rot[ids] = rot

    def update(self, rot: np.ndarray) -> None:
        """Record the heading and rotation [n, 3, 3] of every robot that is upright now; tipped ones keep theirs."""
        up = ~self.tipped(rot)
        self.yaw[up] = laws.heading_yaw(rot[up])
        self.rot[up] = rot[up]

    def heading(self, rot: np.ndarray, ids=slice(None)) -> np.ndarray:
        """[k] heading (rad) of robots `ids` with rotations [k, 3, 3]: their yaw if upright, else the held one."""
        return np.where(self.tipped(rot), self.yaw[ids], laws.heading_yaw(rot))

    def point_rotation(self, rot: np.ndarray, ids=slice(None)) -> np.ndarray:
        """[k, 3, 3] that takes heading-frame points of robots `ids` to the world (relative to the body centre):
        the heading rotation if upright; if tipped, the body's rotation since the last upright step after it."""
        tipped = self.tipped(rot)
        upright = laws.yaw_rotation(laws.heading_yaw(rot))
        if not tipped.any():
            return upright
        held = rot @ np.swapaxes(self.rot[ids], -1, -2) @ laws.yaw_rotation(self.yaw[ids])
        return np.where(tipped[:, None, None], held, upright)

    def wrench(self, force_application, rot: np.ndarray, ids=slice(None)):
        """World force [k, 3] (N), moment about the body centre [k, 3] (N m) and application point relative to
        the body centre [k, 3] (m) of [k, 4] (px, pz, fx, fz) on robots `ids` with rotations [k, 3, 3]."""
        return laws.load_wrench(force_application, self.heading(rot, ids), self.point_rotation(rot, ids))
