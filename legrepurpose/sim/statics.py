"""Statics of a robot standing still at its nominal pose: knees, foot sliders and body height (numpy only).

Given the load each series flexure carries (N, along the leg, positive compressing it: the floor's force on
the foot projected on the leg, less the foot's weight), each leg is solved with the simulator's own curves
(`RobotGroup`'s fits of `legrepurpose.robot.linkage`):

- series flexure at the crank: k (crank - knee) = J(crank) F, J = ds/dtheta;
- knee: the servo (gain, torque limit) holding nominal against the parallel flexure's curve and the
  series flexure's torsion, sat(gain (q0 - q)) + tau_p(q) + J F = 0. The knee rotor has stiction, so a
  robot settled by a drop rests anywhere within friction / stiffness of that (`knee_band_rad`, 12 mrad at
  the servo's gain): a slow load would stop it at the band's edge on the nominal side, but a settle
  overshoots, and the frictionless balance, the band's middle, is the better guess (measured within 8 mrad
  on the 15 designs);
- foot slider at s(crank), the exact inverse of the crank fit (`RobotGroup.carriage_retraction_m`);
- body centre (the hips' plane; not the body link's centre of mass, which sits `body_com` above it) with the
  hips upright, pitched until the four foot points (the feet's bottoms) are level, each foot sphere rolled
  with its leg's tilt (its bottom point up by r (1 - cos tilt)).

Left out: the hips' give under the part of the load across a leg of a pitched body (statically indeterminate:
it depends on the feet's friction; up to 0.8 mm on design 8), and where in its stiction band a knee rests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import laws

FOOT_COLS = slice(1, None, 2)
"""The knee columns of an [n, 8] servo array (`robot_group.FOOT_COLS`; this module stays free of PyBullet)."""


@dataclass(frozen=True)
class StandingStatics:
    """The static solution for every robot of a group, [n, 4] per leg (FL, FR, RL, RR) or [n]."""

    knee_rad: np.ndarray
    """Knee servo angle (rad) where the torques on it balance without friction."""
    knee_band_rad: np.ndarray
    """Half-width (rad) of the band about `knee_rad` in which the knee's stiction can hold it: friction over the
    knee's stiffness there (the servo's gain less the slope of the flexures' torque)."""
    crank_rad: np.ndarray
    """Crank angle (rad): the knee plus the series flexure's twist J F / k."""
    slider_m: np.ndarray
    """Foot slider position s(crank) (m, retraction)."""
    pitch_rad: np.ndarray
    """[n] body pitch (rad, PyBullet's Euler pitch) with the four foot points level."""
    height_m: np.ndarray
    """[n] body-centre height (m) above a level floor."""


def crank_rad(group, knee_rad: np.ndarray, load_n: np.ndarray) -> np.ndarray:
    """[n, 4] crank angle (rad) of legs whose knees are at knee_rad [n, 4] under series loads [n, 4] (N):
    k (crank - knee) = J(crank) F (fixed-point iteration; the twist is a small part of the range)."""
    crank = np.array(knee_rad, float)
    for _ in range(10):
        crank = knee_rad + group.travel_jacobian_m_per_rad(crank) * load_n / group.k_series_rot
    return crank


def _knee_torque_nm(group, knee_rad: np.ndarray, load_n: np.ndarray) -> np.ndarray:
    """[n, 4] torque (N m) on the knee rotors at knee_rad but friction: servo, parallel flexure, series torsion."""
    s = group.servo
    drive = laws.servo_drive_torque(group.nominal[:, FOOT_COLS], knee_rad, 0.0, s.gain[:, FOOT_COLS],
                                    s.limit[:, FOOT_COLS], 0.0)
    twist = crank_rad(group, knee_rad, load_n) - knee_rad
    return drive + laws.polyval_rows(group._parallel_poly, knee_rad) + group.k_series_rot * twist


def knee_equilibrium_rad(group, load_n: np.ndarray, iterations: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """([n, 4] knee angle (rad) where the torques on it balance without friction, [n, 4] the knee's stiffness
    there (N m/rad)), the servos holding the group's nominal pose against series loads [n, 4] (N); Newton's
    method on the torque, within the knee's stops."""
    knee, step = np.array(group.nominal[:, FOOT_COLS], float), 1e-6
    for _ in range(iterations):
        torque = _knee_torque_nm(group, knee, load_n)
        stiffness = (torque - _knee_torque_nm(group, knee + step, load_n)) / step
        knee = np.clip(knee + torque / stiffness, 0.0, group.input_range)
    return knee, stiffness


def standing_statics(group, load_n: np.ndarray) -> StandingStatics:
    """The static stance of every robot of `group` under series loads [n, 4] (N) on a level floor."""
    knee, stiffness = knee_equilibrium_rad(group, load_n)
    crank = crank_rad(group, knee, load_n)
    slider = group.carriage_retraction_m(crank)
    pitch, height = body_pose_on_level_floor(group, slider)
    return StandingStatics(knee, group.servo.friction[:, FOOT_COLS] / stiffness, crank, slider, pitch, height)


def body_pose_on_level_floor(group, slider_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([n] pitch (rad), [n] body-centre height (m)) with the hips upright and the foot points of legs
    shortened to `slider_m` [n, 4] level on the floor (their spheres rolled up by r (1 - cos pitch))."""
    hx = np.array([d.body.hip_x_m for d in group.designs])
    hz = np.array([d.body.hip_z_m for d in group.designs])
    radius = np.array([d.body.foot_radius_m for d in group.designs])
    length = np.array([[lg.total_length_m for lg in d.legs] for d in group.designs]) - slider_m
    front, rear = 0.5 * (length[:, 0] + length[:, 1]), 0.5 * (length[:, 2] + length[:, 3])
    pitch = np.arctan2(rear - front, 2 * hx)
    # The front foot point, body frame (hx, ., hz - front), rotated by the pitch about y: the roll-up above the floor.
    height = radius * (1 - np.cos(pitch)) + hx * np.sin(pitch) + (front - hz) * np.cos(pitch)
    return pitch, height
