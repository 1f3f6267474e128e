"""Servo, spring and wrench laws: pure, vectorised numpy over robots.

Shapes: [n, ...] over robots; joints in protocol order (8) or legs (4).
Sign conventions as in `legrepurpose.robot.design`: knee angle and foot slider
coordinate are retractions (positive towards the hip).
"""

from __future__ import annotations

import numpy as np


def servo_torque(q_des, q, dq, gain, limit, damping, friction, friction_speed):
    """Position-servo output torque (N m), all arrays broadcastable to [n, j].

    tau = clip(gain (q_des - q), +-limit) - damping dq - friction sat(dq / friction_speed).
    The damping sits outside the saturation, so the no-load speed is limit / damping.
    Coulomb friction is regularised below `friction_speed` (rad/s) to keep an
    explicit step stable.
    """
    # np.minimum(np.maximum(x, lo), hi) is np.clip's result at half its call cost (this runs every substep).
    drive = np.minimum(np.maximum(gain * (q_des - q), -limit), limit)
    return drive - damping * dq - friction * np.minimum(np.maximum(dq / friction_speed, -1.0), 1.0)


def series_spring_force(foot_retraction_m, carriage_retraction_m, foot_speed, carriage_speed, k_n_per_m, c_ns_per_m):
    """Force (N) that the series spring applies to the foot along +retraction.

    Compressed (foot retracted beyond the carriage) pushes the foot out:
    F = -k (s_f - s_c) - c (v_f - v_c). The carriage feels -F.
    """
    return -k_n_per_m * (foot_retraction_m - carriage_retraction_m) - c_ns_per_m * (foot_speed - carriage_speed)


def parallel_spring_torque(knee_angle_rad, k_nm_per_rad):
    """Torque (N m) of the parallel spring on the knee: resists retraction, zero at full extension."""
    return -k_nm_per_rad * knee_angle_rad


def step_knee_rotor(theta, omega, tau_net, inertia, dt, upper):
    """Semi-implicit Euler step of the knee rotor with hard stops at [0, upper] (inelastic).

    Returns (theta, omega) after dt. Shapes [n, 4].
    """
    omega = omega + dt * tau_net / inertia
    theta = theta + dt * omega
    low, high = theta < 0.0, theta > upper
    if np.count_nonzero(low | high):  # rare: the stops are only checked in full when one is reached
        theta = np.where(low, 0.0, np.where(high, upper, theta))
        omega = np.where((low & (omega < 0)) | (high & (omega > 0)), 0.0, omega)
    return theta, omega


def yaw_rotation(yaw):
    """[n, 3, 3] rotations about world z by yaw (rad)."""
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros(np.shape(yaw) + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


def load_wrench(force_application, yaw, point_rotation):
    """World force, moment about the body centre and application point from [px, pz, fx, fz] in the load frame.

    force_application: [n, 4] (m, m, N, N); yaw: [n] heading (rad) of the force; point_rotation: [n, 3, 3]
    taking the point p = [px, 0, pz] to the world (the heading rotation of `yaw` for an upright robot, see
    `legrepurpose.sim.load_frame`). Returns (force [n, 3] N, moment [n, 3] N m, point [n, 3] m) in the world
    frame: f_w = R(yaw) [fx, 0, fz], p_w = point_rotation p, moment = p_w x f_w.
    """
    fa = np.asarray(force_application, float)
    zeros = np.zeros(len(fa))
    p = np.stack([fa[:, 0], zeros, fa[:, 1]], -1)
    f = np.stack([fa[:, 2], zeros, fa[:, 3]], -1)
    p_w = np.einsum("nij,nj->ni", point_rotation, p)
    f_w = np.einsum("nij,nj->ni", yaw_rotation(yaw), f)
    return f_w, np.cross(p_w, f_w), p_w


def quat_to_matrix(quat):
    """[n, 3, 3] rotation matrices from [n, 4] quaternions (x, y, z, w), PyBullet's order."""
    q = np.asarray(quat, float)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return r


def heading_yaw(rot):
    """Yaw (rad) of the body's x axis projected on the horizontal plane, from [n, 3, 3] rotations."""
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def positive_power(torque, speed):
    """Positive mechanical power max(tau dq, 0) per joint (W)."""
    return np.maximum(torque * speed, 0.0)
