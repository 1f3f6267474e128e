"""Servo, spring and wrench laws: pure, vectorised numpy over robots.

Shapes: [n, ...] over robots; joints in protocol order (8) or legs (4).
Sign conventions as in `legrepurpose.robot.design`: knee angle and foot slider
coordinate are retractions (positive towards the hip).
"""

from __future__ import annotations

import numpy as np


def servo_drive_torque(q_des, q, dq, gain, limit, damping):
    """Position-servo torque (N m) before Coulomb friction, arrays broadcastable to [n, j].

    tau = clip(gain (q_des - q), +-limit) - damping dq. The damping sits outside
    the saturation, so the no-load speed is limit / damping.
    """
    # np.minimum(np.maximum(x, lo), hi) is np.clip's result at half its call cost (this runs every substep).
    return np.minimum(np.maximum(gain * (q_des - q), -limit), limit) - damping * dq


def hip_backlash(gap_rad, joint_speed, drive_nm, damping, band_rad, dt):
    """(torque on the joint (N m), gap after dt) of a servo driving its joint through a dead band (backlash).

    gap = servo output angle - joint angle, in [-band / 2, band / 2]; drive_nm is the servo's proportional
    torque clip(K (q_des - servo angle), +-limit). The output side is massless: at a band edge, pushing into
    it, the servo is engaged and the joint gets drive - damping joint_speed (the rigid servo law); anywhere
    else no torque reaches the joint and the output turns at its no-load speed drive / damping while the
    joint drifts freely, until the gap closes at the other edge. With band 0 the torque is the rigid law's,
    exactly. Shapes broadcast ([n, j]).
    """
    half = 0.5 * band_rad
    pushing = drive_nm - damping * joint_speed
    engaged = ((gap_rad >= half) & (pushing > 0)) | ((gap_rad <= -half) & (pushing < 0))
    # A servo without damping (tests) would turn infinitely fast: cap its no-load speed through a tiny damping.
    free_gap = np.clip(gap_rad + dt * (drive_nm / np.maximum(damping, 1e-9) - joint_speed), -half, half)
    return np.where(engaged, pushing, 0.0), np.where(engaged, gap_rad, free_gap)


def knee_backlash(rotor_rad, free_joint_rad, band_rad):
    """(gap = rotor - joint (rad), engaged) of a knee whose massless joint side sits at free_joint_rad (where its
    springs balance) unless the dead band holds it within band / 2 of the rotor; engaged where it does (then
    the springs' torque reaches the rotor). With band 0 the joint is the rotor, always engaged."""
    half = 0.5 * band_rad
    gap = np.clip(rotor_rad - free_joint_rad, -half, half)
    return gap, np.abs(gap) >= half


def series_spring_force(foot_retraction_m, carriage_retraction_m, foot_speed, carriage_speed, k_n_per_m, c_ns_per_m):
    """Force (N) that a linear series spring applies to the foot along +retraction.

    Compressed (foot retracted beyond the carriage) pushes the foot out:
    F = -k (s_f - s_c) - c (v_f - v_c). The carriage feels -F.
    """
    return -k_n_per_m * (foot_retraction_m - carriage_retraction_m) - c_ns_per_m * (foot_speed - carriage_speed)


def crank_series_spring(knee_rad, knee_speed, crank_rad, jacobian_m_per_rad, foot_speed, k_nm_per_rad, c_ns_per_m):
    """(force on the foot along +retraction (N), torque on the knee (N m)) of a torsional series flexure.

    The flexure joins the servo horn (knee angle) to the crank (crank_rad, the
    angle the foot's position implies through the linkage): torsion
    k (knee - crank) plus a damper c on the relative travel speed J knee_speed - v_f.
    The foot gets torsion / J (virtual work through the rigid linkage past the
    crank), the knee the reaction -J f. Shapes broadcast ([n, 4]).
    """
    force = (k_nm_per_rad * (knee_rad - crank_rad) / jacobian_m_per_rad
             + c_ns_per_m * (jacobian_m_per_rad * knee_speed - foot_speed))
    return force, -jacobian_m_per_rad * force


def parallel_spring_torque(knee_angle_rad, k_nm_per_rad):
    """Torque (N m) of a linear parallel spring on the knee: resists retraction, zero at full extension."""
    return -k_nm_per_rad * knee_angle_rad


def polyval_rows(coeffs, x):
    """Per-element polynomials: coeffs [d + 1, ...] (an array, or a sequence of d + 1 arrays) highest power first,
    x [...]; Horner's rule, vectorised."""
    out = coeffs[0] * x
    for c in coeffs[1:-1]:
        out += c
        out *= x
    out += coeffs[-1]
    return out


def step_knee_rotor(theta, omega, tau_net, inertia, dt, upper, friction=0.0):
    """Semi-implicit Euler step of the knee rotor with Coulomb friction, stiction and hard stops at [0, upper].

    tau_net: every torque but friction (N m); friction: its magnitude (N m).
    A rotor at rest stays at rest while |tau_net| <= friction; a moving one is
    slowed by friction against its motion; where the step would reverse it, it
    stops if |tau_net| <= friction, else turns back with friction now against the
    new motion for the rest of the step (piecewise-constant torque, exactly). The
    stops are inelastic. Returns (theta, omega) after dt. Shapes [n, 4].
    """
    # Every substep: the rare cases (at rest, reversing) are fixed up only where they occur.
    direction = np.sign(omega)
    at_rest = direction == 0.0
    resting = np.count_nonzero(at_rest)
    if resting:
        direction = np.where(at_rest, np.sign(tau_net), direction)
    omega_new = omega + (tau_net - friction * direction) * (dt / inertia)
    reversed_ = omega_new * omega < 0.0  # never where at rest
    reversing = np.count_nonzero(reversed_)
    if reversing:
        # Time to come to rest, then the remaining time under tau + friction (friction now opposes -direction).
        t_rest = np.abs(omega) * inertia / np.where(reversed_, np.abs(tau_net) + friction, 1.0)
        omega_new = np.where(reversed_, (dt - t_rest) * (tau_net + friction * direction) / inertia, omega_new)
    if resting or reversing:
        omega_new = np.where((at_rest | reversed_) & (np.abs(tau_net) <= friction), 0.0, omega_new)
    omega = omega_new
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
