"""Gait metrics of evaluation trials (legrepurpose.analysis.gait) on hand-computed series, and the recorder's swing
clearance on robots placed at known heights in the simulator."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import make_group

from legrepurpose.analysis.gait import (
    GaitRecorder,
    action_limit_share,
    design_gait_summary,
    slip_load_share,
    swing_clearance_m,
    up_z_from_quat,
)
from legrepurpose.config import EnvConfig
from legrepurpose.sim.robot_group import FOOT


def test_up_z_of_upright_tilted_and_flipped_bodies():
    """Identity: 1; rolled 90 deg about x: 0; upside down (180 deg about y): -1; yaw alone leaves it at 1."""
    s = math.sqrt(0.5)
    q = np.array([[0, 0, 0, 1], [s, 0, 0, s], [0, 1, 0, 0], [0, 0, s, s]], float)
    assert np.allclose(up_z_from_quat(q), [1, 0, -1, 1])


def test_swing_clearance_is_the_mean_of_each_swing_phases_peak():
    """One foot swings twice (peaks 0.02 and 0.04 m) and one once (peak 0.01 m): mean of the three peaks, 0.0233 m;
    a trial whose feet never leave the floor has none (NaN)."""
    stance = np.ones((2, 4, 10), bool)
    height = np.zeros((2, 4, 10))
    stance[0, 0, 1:3], height[0, 0, 1:3] = False, [0.01, 0.02]
    stance[0, 0, 5:8], height[0, 0, 5:8] = False, [0.03, 0.04, 0.01]
    stance[0, 2, 8:], height[0, 2, 8:] = False, [0.01, 0.005]  # cut by the window's end: still a phase
    out = swing_clearance_m(height, stance)
    assert out[0] == pytest.approx((0.02 + 0.04 + 0.01) / 3) and np.isnan(out[1])


def test_recorded_swing_clearance_is_the_foot_bottoms_height_above_the_floor(client):
    """Swing clearance of a robot placed at known heights: two designs (design 8 pitched by its unequal legs) are
    put in their standing pose with every foot point h above the flat floor (`RobotGroup.reset`'s clearance), with
    no physics step between (no contact force: swing), and twice a stance step standing on the floor between. Each
    recorded swing height equals h (1e-6 m); Bullet's own gap between the foot's collision sphere (radius r,
    centred r above the foot point along the leg) and the floor is h - r (1 - cos pitch), so the foot point is the
    foot's bottom; the trial's clearance is the mean of the two swing peaks, (0.03 + 0.02) / 2 m, to 1e-6 m: a foot
    radius (6 mm) added or taken off anywhere fails it."""
    group = make_group(client, [0, 8])
    env = SimpleNamespace(n=group.n, groups=[group], slices=[slice(0, group.n)], cfg=EnvConfig())
    plan = [0.01, 0.03, None, None, 0.02, 0.005]  # clearance h (m) of each swing step; None: a stance step
    recorder = GaitRecorder(env, len(plan))
    ids = np.arange(group.n)
    pitch = np.array([group.standing_pose(i)[0] for i in ids])
    radius = np.array([d.body.foot_radius_m for d in group.designs])
    for t, h in enumerate(plan):
        group.reset(ids, clearance_m=0.0 if h is None else h)
        if h is None:
            group.step()  # standing on the floor: the feet carry the body's weight
        else:
            client.performCollisionDetection()  # contact points without a solver step: no normal force
        recorder.record(t, np.zeros((group.n, 8)))
        if h is not None:
            gap = [[min(p[8] for p in client.getClosestPoints(b, group.floor.bodies[i], 0.1, linkIndexA=int(j)))
                    for j in FOOT] for i, b in enumerate(group.bodies)]
            np.testing.assert_allclose(recorder.height[:, :, t], h, rtol=0, atol=1e-6)
            np.testing.assert_allclose(gap, np.repeat((h - radius * (1 - np.cos(pitch)))[:, None], 4, 1), rtol=0,
                                       atol=1e-6)
    stance = [t for t, h in enumerate(plan) if h is None]
    assert np.all(recorder.load[:, :, stance] > 0.1) and np.all(np.delete(recorder.load, stance, axis=2) == 0)
    np.testing.assert_allclose(recorder.metrics(0)["swing_clearance_m"], (0.03 + 0.02) / 2, rtol=0, atol=1e-6)


def test_slip_load_share_weights_by_normal_force():
    """Feet carrying 3 N and 1 N, the 1 N foot sliding at 0.2 m/s: a quarter of the load slipped; no load: NaN."""
    force = np.zeros((2, 4, 1))
    force[0, 0], force[0, 1] = 3.0, 1.0
    speed = np.zeros((2, 4, 1))
    speed[0, 1] = 0.2
    speed[0, 2] = 5.0  # fast but unloaded: a swinging foot, not a slip
    out = slip_load_share(speed, force, 0.1)
    assert out[0] == pytest.approx(0.25) and np.isnan(out[1])


def test_action_limit_share_counts_steps_at_the_clip_bound():
    """Joint 0 at +1 for 2 of 4 steps, joint 1 at -1 for all, joint 2 at 0.99: 0.5, 1, 0."""
    a = np.zeros((1, 4, 8))
    a[0, :2, 0], a[0, :, 1], a[0, :, 2] = 1.0, -1.0, 0.99
    assert np.allclose(action_limit_share(a)[0, :3], [0.5, 1.0, 0.0])


def test_design_gait_summary_averages_per_design():
    """Two trials of design 3, one flipped: flipped share 0.5; clearances 10 and 20 mm give 15 mm; an empty field
    (undefined metric) is left out of its mean."""
    base = {f"action_limit_share_{j}": "0" for j in ("FL_hip", "FL_knee", "FR_hip", "FR_knee", "RL_hip", "RL_knee",
                                                   "RR_hip", "RR_knee")}
    rows = [{"design": "3", "flipped": "1", "swing_clearance_m": "0.01", "slip_load_share": "", **base},
            {"design": "3", "flipped": "0", "swing_clearance_m": "0.02", "slip_load_share": "0.2", **base}]
    (s,) = design_gait_summary(rows)
    assert s["trials"] == 2 and s["flipped_share"] == 0.5
    assert s["swing_clearance_mm"] == pytest.approx(15.0) and s["slip_load_share"] == pytest.approx(0.2)
