"""Offscreen pictures and animations of the robots with PyBullet's TinyRenderer (CPU, no display).

The simulation loads its URDFs without visual shapes for speed; pictures
need a world built with `visuals=True` (`RobotGroup(..., visuals=True)`,
`make_env(..., visuals=True)`), whose physics is the same.

`robot_frame` is the one picture of a robot that `render` (standing) and
`rollout --gif` (`Recorder`, every k-th step) both draw: a camera aimed at
the robot's base, close enough that its legs fill the picture (`Camera`), the
external force as a red arrow (TinyRenderer draws no debug lines) and a
caption naming the design (`design.design_label`) and the force
(`force_caption`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .sim import laws
from .sim.bullet import pb


@dataclass(frozen=True)
class Camera:
    """A camera aimed at a robot's body centre, at a fixed angle relative to a reference heading.

    At the default 0.45 m and 45 degrees the picture is about 0.37 m high, so
    the 0.2 m robot and its legs fill about half of it.
    """

    distance_m: float = 0.45
    yaw_offset_deg: float = 35.0
    """Camera yaw relative to the heading: 0 looks at the robot's right side (heading to the right), 90 at its front."""
    pitch_deg: float = -20.0
    fov_deg: float = 45.0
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


def force_caption(force_application=None) -> str:
    """'f = [fx, fz] N at p = [px, pz] m' of a force application [px, pz, fx, fz] (heading frame), or none."""
    if force_application is None:
        return "no external force"
    px, pz, fx, fz = (float(v) for v in np.asarray(force_application, float).reshape(4))
    return f"f = [{fx:+.2f}, {fz:+.2f}] N at p = [{px:+.3f}, {pz:+.3f}] m"


def _font(size: int) -> ImageFont.ImageFont:
    """DejaVu Sans (shipped with matplotlib, has the δ of the labels) at `size` px, else PIL's default font."""
    import matplotlib

    try:
        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"), size)
    except OSError:
        return ImageFont.load_default()


def annotate(image: Image.Image, lines: list[str]) -> None:
    """Write `lines` in black on a white box at the picture's top left, in place."""
    if not lines:
        return
    font = _font(max(9, image.size[1] // 22))
    draw = ImageDraw.Draw(image)
    text = "\n".join(lines)
    x0, y0, x1, y1 = draw.multiline_textbbox((6, 5), text, font=font, spacing=2)
    draw.rectangle((x0 - 3, y0 - 2, x1 + 3, y1 + 2), fill=(255, 255, 255), outline=(120, 120, 120))
    draw.multiline_text((6, 5), text, fill=(0, 0, 0), font=font, spacing=2)


def robot_frame(group, index: int, width: int, height: int, camera: Camera = Camera(), heading_rad: float = 0.0,
                caption: list[str] | None = None, force_application=None) -> tuple[Image.Image, list, list]:
    """One picture of robot `index` of a RobotGroup (built with visuals), aimed at its base; returns
    (image, view, projection).

    `heading_rad` sets the camera's yaw reference; `force_application` [4]
    (px, pz, fx, fz in the robot's load frame, `sim.load_frame`) draws the force arrow;
    `caption` lines are written on the picture.
    """
    if not getattr(group, "visuals", False):
        raise ValueError("render: the robot group was built without visual shapes (use visuals=True)")
    g, i = group, index
    view, proj = camera.matrices(g.base_pos[i], heading_rad, width, height)
    frame = snapshot(g.cid, view, proj, width, height)
    if force_application is not None:
        fa = np.asarray(force_application, float).reshape(1, 4)
        force, _, point = g.load_wrench(fa, [i])
        draw_force(frame, g.base_pos[i] + point[0], force[0], view, proj)
    annotate(frame, caption or [])
    return frame, view, proj


class Recorder:
    """Frames of robot `index` of a RobotGroup (built with visuals), the camera following its base (`robot_frame`).

    The camera keeps the heading the robot had at the first frame, so turning
    and drifting stay visible. Call `capture(step)` after every control step;
    it renders every `every`-th one, captioned with `label` (the design), the
    force and the time.
    """

    def __init__(self, group, index: int, width: int = 320, height: int = 240, every: int = 4,
                 camera: Camera = Camera(), label: str | None = None, control_dt_s: float = 0.01):
        if not getattr(group, "visuals", False):
            raise ValueError("render: the robot group was built without visual shapes (use visuals=True)")
        self.group, self.index, self.width, self.height = group, index, width, height
        self.every, self.camera, self.label, self.control_dt_s = every, camera, label, control_dt_s
        self.frames: list[Image.Image] = []
        self.views: list[tuple[list, list]] = []
        """(view, projection) of each frame, for checks of what the camera saw."""
        self._heading: float | None = None

    def capture(self, step: int, force_application=None) -> None:
        """Render a frame if `step` is a multiple of `every`; `force_application` [4] adds the force arrow."""
        if step % self.every:
            return
        g, i = self.group, self.index
        if self._heading is None:
            self._heading = float(g.load_frame.heading(laws.quat_to_matrix(g.base_quat[i:i + 1]), [i])[0])
        caption = [self.label] if self.label else []
        caption += [force_caption(force_application), f"t = {step * self.control_dt_s:.2f} s"]
        frame, view, proj = robot_frame(g, i, self.width, self.height, self.camera, self._heading, caption,
                                        force_application)
        self.frames.append(frame)
        self.views.append((view, proj))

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
    from .robot.design import design_label, get_design
    from .sim.bullet import new_client
    from .sim.robot_group import RobotGroup

    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ValueError(f"render: width and height must be in [16, 4096], got {width} x {height}")
    d = get_design(design)
    client = new_client()
    try:
        group = RobotGroup(client, [d], visuals=True)
        group.reset([0])
        image, _, _ = robot_frame(group, 0, width, height, Camera(yaw_offset_deg=40.0), 0.0,
                                  [design_label(d), "standing, " + force_caption(None)])
    finally:
        client.disconnect()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out)
    return out
