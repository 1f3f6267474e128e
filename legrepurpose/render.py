"""Offscreen pictures and animations of the robots with PyBullet's TinyRenderer (CPU, no display).

The simulation loads its URDFs without visual shapes for speed; pictures
need a world built with `visuals=True` (`RobotGroup(..., visuals=True)`,
`make_env(..., visuals=True)`), whose physics is the same. `Recorder` renders
one robot of a group with a camera that follows it, and can draw the
external force as an arrow over each frame (TinyRenderer draws no debug lines).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
from PIL import Image, ImageDraw

from . import laws


@dataclass(frozen=True)
class Camera:
    """A camera aimed at a robot's body centre, at a fixed angle relative to a reference heading."""

    distance_m: float = 0.7
    yaw_offset_deg: float = 30.0
    """Camera yaw relative to the heading: 0 looks at the robot's right side (heading to the right), 90 at its front."""
    pitch_deg: float = -20.0
    fov_deg: float = 50.0
    near_m: float = 0.01
    far_m: float = 10.0

    def matrices(self, target, heading_rad: float, width: int, height: int) -> tuple[list, list]:
        """(view, projection) matrices, PyBullet's column-major 16-lists, aimed at `target` [3] (m, world)."""
        yaw = np.degrees(heading_rad) + self.yaw_offset_deg
        view = pb.computeViewMatrixFromYawPitchRoll(list(map(float, target)), self.distance_m, float(yaw),
                                                    self.pitch_deg, 0.0, 2)
        proj = pb.computeProjectionMatrixFOV(self.fov_deg, width / height, self.near_m, self.far_m)
        return view, proj


def project(points_world: np.ndarray, view, proj, width: int, height: int) -> np.ndarray:
    """Pixel coordinates [k, 2] (x right, y down) of world points [k, 3] seen through (view, proj)."""
    m = np.array(proj).reshape(4, 4).T @ np.array(view).reshape(4, 4).T
    p = np.c_[np.asarray(points_world, float), np.ones(len(points_world))] @ m.T
    ndc = p[:, :2] / p[:, 3:4]
    return np.stack([(ndc[:, 0] + 1) * 0.5 * width, (1 - ndc[:, 1]) * 0.5 * height], -1)


def snapshot(client_id: int, view, proj, width: int, height: int) -> Image.Image:
    """One RGB frame of a client's world with the TinyRenderer."""
    w, h, rgb, _, _ = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                        physicsClientId=client_id)
    return Image.fromarray(np.reshape(np.asarray(rgb, np.uint8), (h, w, 4))[..., :3], "RGB")


def draw_force(image: Image.Image, start_world, force_world, view, proj, metres_per_newton: float = 0.05) -> None:
    """Draw the force [3] (N, world) acting at `start_world` [3] as a red arrow on the image, in place."""
    tip = np.asarray(start_world, float) + metres_per_newton * np.asarray(force_world, float)
    (x0, y0), (x1, y1) = project(np.stack([start_world, tip]), view, proj, *image.size)
    draw = ImageDraw.Draw(image)
    draw.line([(x0, y0), (x1, y1)], fill=(220, 30, 30), width=3)
    d = np.array([x1 - x0, y1 - y0])
    if np.linalg.norm(d) > 1e-6:
        d = 8.0 * d / np.linalg.norm(d)
        left, right = np.array([-d[1], d[0]]) * 0.5, np.array([d[1], -d[0]]) * 0.5
        draw.polygon([(x1, y1), (x1 - d[0] + left[0], y1 - d[1] + left[1]),
                      (x1 - d[0] + right[0], y1 - d[1] + right[1])], fill=(220, 30, 30))


class Recorder:
    """Frames of robot `index` of a RobotGroup (built with visuals), the camera following its body centre.

    The camera keeps the heading the robot had at the first frame, so turning
    and drifting stay visible. Call `capture(step)` after every control step;
    it renders every `every`-th one.
    """

    def __init__(self, group, index: int, width: int = 320, height: int = 240, every: int = 4,
                 camera: Camera = Camera()):
        if not getattr(group, "visuals", False):
            raise ValueError("render: the robot group was built without visual shapes (use visuals=True)")
        self.group, self.index, self.width, self.height = group, index, width, height
        self.every, self.camera = every, camera
        self.frames: list[Image.Image] = []
        self._heading: float | None = None

    def capture(self, step: int, force_application=None) -> None:
        """Render a frame if `step` is a multiple of `every`; `force_application` [4] adds the force arrow."""
        if step % self.every:
            return
        g, i = self.group, self.index
        rot = laws.quat_to_matrix(g.base_quat[i:i + 1])
        yaw = float(laws.heading_yaw(rot)[0])
        if self._heading is None:
            self._heading = yaw
        view, proj = self.camera.matrices(g.base_pos[i], self._heading, self.width, self.height)
        frame = snapshot(g.cid, view, proj, self.width, self.height)
        if force_application is not None:
            fa = np.asarray(force_application, float).reshape(1, 4)
            force, _ = laws.heading_wrench(fa, np.array([yaw]))
            p = laws.yaw_rotation(np.array([yaw]))[0] @ np.array([fa[0, 0], 0.0, fa[0, 1]])
            draw_force(frame, g.base_pos[i] + p, force[0], view, proj)
        self.frames.append(frame)

    def save_gif(self, path: str | Path, control_dt_s: float = 0.01) -> Path:
        """Write the frames as a looping GIF that plays in real time; returns the path."""
        if not self.frames:
            raise ValueError("render: no frames were captured")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        duration_ms = max(int(round(1000 * control_dt_s * self.every)), 20)
        self.frames[0].save(path, save_all=True, append_images=self.frames[1:], duration=duration_ms, loop=0,
                            optimize=False)
        return path


def render_design(design, out_path: str | Path, width: int = 640, height: int = 480) -> Path:
    """Render design (index or name) standing at its nominal pose on a level floor, to a PNG; returns the path."""
    from pybullet_utils import bullet_client

    from .design import get_design
    from .sim import RobotGroup

    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ValueError(f"render: width and height must be in [16, 4096], got {width} x {height}")
    d = get_design(design)
    client = bullet_client.BulletClient(pb.DIRECT)
    try:
        group = RobotGroup(client, [d], visuals=True)
        group.reset([0])
        view, proj = Camera(distance_m=0.6, yaw_offset_deg=40.0).matrices(group.base_pos[0], 0.0, width, height)
        image = snapshot(group.cid, view, proj, width, height)
    finally:
        client.disconnect()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out)
    return out
