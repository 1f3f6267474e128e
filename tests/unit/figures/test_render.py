"""`render` and `rollout --gif` draw one picture (render.robot_frame): the camera follows the robot's base close
up, and the design and the force are written on it."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from conftest import new_client
from PIL import Image

from legrepurpose.render import Camera, Recorder, force_caption, robot_frame, snapshot
from legrepurpose.robot.design import DESIGNS, design_label
from legrepurpose.sim.robot_group import RobotGroup

W, H = 320, 240


def robot_pixels(group: RobotGroup, view, proj) -> np.ndarray:
    """[k, 2] (x, y) pixels where the robot's own body (not floor, not foot plates) is seen through (view, proj)."""
    _, _, _, _, seg = pb.getCameraImage(W, H, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=group.cid)
    seg = np.reshape(np.asarray(seg), (H, W))
    ys, xs = np.nonzero((seg >= 0) & ((seg & ((1 << 24) - 1)) == group.bodies[0]))
    return np.stack([xs, ys], -1)


@pytest.fixture
def group():
    client = new_client()
    g = RobotGroup(client, [DESIGNS[2]], visuals=True)
    g.reset([0])
    yield g
    client.disconnect()


def move_robot(g: RobotGroup, dx_m: float) -> None:
    """Shift the standing robot `dx_m` along x and take one control step (state read back from PyBullet)."""
    pos, quat = g.c.getBasePositionAndOrientation(g.bodies[0])
    g.c.resetBasePositionAndOrientation(g.bodies[0], [pos[0] + dx_m, pos[1], pos[2]], quat)
    g.step()


def test_frames_follow_the_robot_after_it_moved(group):
    """After the robot has moved 0.3 m (more than half the picture's width at the robot), its pixels still sit at
    the picture's centre and fill a good part of it; seen through the first frame's camera it has left the centre."""
    rec = Recorder(group, 0, W, H, every=1, label=design_label(2))
    seen = []
    for step in range(2):
        if step:
            move_robot(group, 0.3)
        rec.capture(step, [0.0, 0.0, -1.0, 0.0])
        seen.append(robot_pixels(group, *rec.views[-1]))
    assert len(rec.frames) == 2 and rec.frames[1].size == (W, H)
    for px in seen:
        assert len(px) > 0.04 * W * H  # close up: the robot covers a good part of the picture
        cx, cy = px.mean(0)
        assert abs(cx - W / 2) < 0.15 * W and abs(cy - H / 2) < 0.2 * H
        assert np.ptp(px[:, 0]) > 0.3 * W  # ~0.2 m of robot spans a third of the width or more
    old = robot_pixels(group, *rec.views[0])  # the first frame's camera, robot moved
    assert len(old) < 0.5 * len(seen[0]) or abs(old[:, 0].mean() - W / 2) > 0.3 * W


def test_caption_names_the_design_and_the_force(group):
    """The frame carries a caption box: dark text on white at the top left where the plain picture is floor or
    sky, and the caption's lines name the design's front and rear legs and the force with its point."""
    assert force_caption([0.1, -0.05, -1.5, 0.5]) == "f = [-1.50, +0.50] N at p = [+0.100, -0.050] m"
    assert force_caption(None) == "no external force"
    label = design_label(2)
    frame, view, proj = robot_frame(group, 0, W, H, Camera(), 0.0, [label, force_caption([0, 0, -1, 0])])
    plain = np.asarray(snapshot(group.cid, view, proj, W, H), float)
    box = np.asarray(frame, float)[4:40, 4:200]
    assert (box.max(-1) < 80).sum() > 100  # text strokes
    assert (np.abs(box - plain[4:40, 4:200]).max(-1) > 40).sum() > 100
    assert np.array_equal(np.asarray(frame)[H // 2:, :], plain[H // 2:, :].astype(np.uint8))  # robot untouched


def test_rollout_gif_is_captioned_and_render_png_too(tmp_path):
    """`rollout --gif` (run_rollout) and `render` (render_design) both caption their pictures (dark text at the
    top left), the GIF's first frame with the design's label."""
    from legrepurpose.analysis.rollout import RolloutInputs, run_rollout
    from legrepurpose.render import render_design

    out = run_rollout(2, RolloutInputs(seconds=0.1), gif=tmp_path / "r.gif", randomization=False, every=5)
    with Image.open(out["gif"]) as im:
        first = np.asarray(im.convert("RGB"), float)
    assert (first[4:40, 4:200].max(-1) < 80).sum() > 100
    png = render_design(2, tmp_path / "d.png", width=W, height=H)
    assert (np.asarray(Image.open(png).convert("RGB"), float)[4:40, 4:200].max(-1) < 80).sum() > 100
