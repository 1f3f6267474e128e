"""The load frame (legrepurpose/sim/load_frame.py): the heading frame while upright, held while tipped."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_group

from legrepurpose.sim import laws
from legrepurpose.sim.floors import Terrain
from legrepurpose.sim.load_frame import TIPPED_TILT_RAD, LoadFrame


def euler_rotation(roll, pitch, yaw) -> np.ndarray:
    """[n, 3, 3] Rz(yaw) Ry(pitch) Rx(roll), PyBullet's Euler convention."""
    roll, pitch, yaw = (np.atleast_1d(np.asarray(a, float)) for a in (roll, pitch, yaw))
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.zeros((len(roll), 3, 3))
    rx[:, 0, 0], rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = 1, cr, -sr, sr, cr
    ry = np.zeros((len(pitch), 3, 3))
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 1, 1], ry[:, 2, 0], ry[:, 2, 2] = cp, sp, 1, -sp, cp
    return laws.yaw_rotation(yaw) @ ry @ rx


def heading_frame_wrench(force_application, rot):
    """The heading frame's wrench written out: f and p = [px, 0, pz] both turned by the projected body x axis."""
    fa = np.asarray(force_application, float)
    zeros = np.zeros(len(fa))
    r = laws.yaw_rotation(np.arctan2(rot[:, 1, 0], rot[:, 0, 0]))
    f_w = np.einsum("nij,nj->ni", r, np.stack([fa[:, 2], zeros, fa[:, 3]], -1))
    p_w = np.einsum("nij,nj->ni", r, np.stack([fa[:, 0], zeros, fa[:, 1]], -1))
    return f_w, np.cross(p_w, f_w), p_w


def test_upright_load_is_the_heading_frame_bit_for_bit():
    """Upright (tilts up to 50 degrees, any yaw, any history of updates): force, moment and point equal the
    heading frame's closed form exactly, so walking robots feel the same load as before the frame existed."""
    rng = np.random.default_rng(0)
    n = 200
    rot = euler_rotation(rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-np.pi, np.pi, n))
    assert (rot[:, 2, 2] > np.cos(TIPPED_TILT_RAD)).all()
    fa = rng.uniform(-1, 1, (n, 4)) * [0.15, 0.075, 4.0, 4.0]
    frame = LoadFrame(n)
    frame.reset(np.arange(n), euler_rotation(0.0, np.pi, rng.uniform(-np.pi, np.pi, n)))  # a stale, tipped past
    for got, want in zip(frame.wrench(fa, rot), heading_frame_wrench(fa, rot)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(frame.heading(rot), laws.heading_yaw(rot))


def test_robot_turned_upside_down_keeps_the_force_direction_it_had_upright():
    """Pitch pi (nose over) and roll pi after standing at yaw psi: the projected x axis reverses (pitch), yet
    the world force stays R(psi) [fx, 0, fz]; the point, tied to the body, is turned with it (pz goes under)."""
    yaw = np.array([0.4, -2.0])
    frame = LoadFrame(2)
    frame.reset([0, 1], euler_rotation(0.0, 0.0, yaw))
    flipped = euler_rotation([0.0, np.pi], [np.pi, 0.0], yaw)
    assert frame.tipped(flipped).all()
    np.testing.assert_allclose(np.cos(laws.heading_yaw(flipped[:1]) - yaw[:1]), -1.0, atol=1e-12)
    fa = np.array([[0.1, 0.05, 2.0, -1.0], [0.1, 0.05, 2.0, -1.0]])
    upright_force, _, upright_point = heading_frame_wrench(fa, euler_rotation(0.0, 0.0, yaw))
    force, moment, point = frame.wrench(fa, flipped)
    np.testing.assert_allclose(force, upright_force, atol=1e-12)
    np.testing.assert_allclose(point, np.einsum("nij,nj->ni", flipped, [[0.1, 0.0, 0.05]] * 2), atol=1e-12)
    assert point[:, 2] == pytest.approx([-0.05, -0.05])  # the point above the centre is now below it
    np.testing.assert_allclose(moment, np.cross(point, force), atol=1e-12)
    assert not np.allclose(point, upright_point)


def test_yaw_while_upright_turns_the_force_and_updates_hold_only_while_tipped():
    """Upright, a yaw of the robot turns the force by that yaw; after tipping the last upright heading is
    held through any turning; back upright, the force follows the yaw again."""
    frame = LoadFrame(1)
    fa = np.array([[0.0, 0.0, 3.0, 0.0]])
    frame.reset([0], euler_rotation(0.0, 0.0, 0.0))
    for yaw in (0.3, 1.2, -2.5):
        rot = euler_rotation(0.1, -0.05, yaw)
        frame.update(rot)
        force = frame.wrench(fa, rot)[0][0]
        assert np.arctan2(force[1], force[0]) == pytest.approx(yaw, abs=1e-12)
    for yaw in (0.0, 2.0, -1.0):
        rot = euler_rotation(0.0, 2.5, yaw)
        frame.update(rot)
        force = frame.wrench(fa, rot)[0][0]
        assert np.arctan2(force[1], force[0]) == pytest.approx(-2.5, abs=1e-12)
    rot = euler_rotation(0.0, 0.0, 0.9)
    frame.update(rot)
    assert np.arctan2(*frame.wrench(fa, rot)[0][0, 1::-1]) == pytest.approx(0.9, abs=1e-12)


def test_point_does_not_jump_when_the_robot_tips_and_reset_forgets_the_past():
    """Just past the tilt threshold the tipped point equals the upright one of the step before (to the small
    rotation between them); a reset takes the heading of the pose it resets to, tipped or not."""
    frame = LoadFrame(1)
    fa = np.array([[0.12, -0.03, 1.0, 1.0]])
    before = euler_rotation(0.0, TIPPED_TILT_RAD - 1e-4, 0.7)
    after = euler_rotation(0.0, TIPPED_TILT_RAD + 1e-4, 0.7)
    frame.reset([0], before)
    assert not frame.tipped(before)[0] and frame.tipped(after)[0]
    turn = 2e-4 * np.hypot(0.12, 0.03)  # the 2e-4 rad between the poses, at the point's distance
    np.testing.assert_allclose(frame.wrench(fa, after)[2], frame.wrench(fa, before)[2], atol=1.01 * turn)
    frame.reset([0], euler_rotation(0.0, np.pi, 0.7))
    assert frame.heading(euler_rotation(0.0, np.pi, 0.7))[0] == pytest.approx(0.7 - np.pi, abs=1e-12)
    with pytest.raises(ValueError, match="tipped_tilt_rad"):
        LoadFrame(1, tipped_tilt_rad=2.0)


def test_flipped_robot_under_fx_moves_with_the_force_not_against_it(client):
    """A robot standing at yaw psi is turned onto its back (pitch pi) and pulled by fx = 2.5 N for 1 s on a
    floor of friction 0.4, where it slides (1.6 m). Its projected x axis points backwards, yet it moves along
    R(psi) x, at most by the frictionless F t^2 / (2 m), never 5 mm against it, and sideways by less than a
    tenth of that (plus 5 mm). (With the body's own heading it slid 1.6 m against the force.)"""
    group = make_group(client, [2], reset=False)
    group.floor.set_terrain([0], Terrain.flat(1, friction=0.4), np.random.default_rng(0))
    yaw = 0.3
    group.reset([0], yaw=[yaw])
    quat = client.getQuaternionFromEuler([0.0, np.pi, yaw])
    client.resetBasePositionAndOrientation(group.bodies[0], (group.origins[0] + [0, 0, 0.06]).tolist(), quat)
    group._read_state()
    for _ in range(50):  # fall onto the back and come to rest, unloaded
        group.step()
    rot = laws.quat_to_matrix(group.base_quat)
    assert group.load_frame.tipped(rot)[0]
    assert np.cos(laws.heading_yaw(rot)[0] - yaw) < -0.99  # the body's own heading is reversed
    start, seconds = group.base_pos[0].copy(), 1.0
    fa = np.array([[0.0, 0.0, 2.5, 0.0]])
    for _ in range(int(round(seconds / group.cfg.control_dt_s))):
        force, moment, _ = group.load_wrench(fa)
        group.set_wrench(force, moment)
        group.step()
    moved = group.base_pos[0] - start
    along, side = np.array([np.cos(yaw), np.sin(yaw), 0.0]), np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    frictionless = 0.5 * 2.5 / group.mass[0] * seconds**2
    assert -0.005 < moved @ along <= frictionless
    assert moved @ along > 0.05  # it does slide, so a reversed pull would have dragged it backwards
    assert abs(moved @ side) < 0.005 + 0.1 * abs(moved @ along)
