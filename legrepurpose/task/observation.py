"""The policy's observation (paper eq. 1), built the same way from simulation and from robot telemetry.

Numpy only: the hardware layer imports this without torch or PyBullet.
Layout (46 floats), with the study's fixed scales:

====================  =====  ===========================================
block                 size   scale
====================  =====  ===========================================
velocity command      2      vx x 2, wz x 0.25
joint angles          8      (q - nominal) x 1
joint velocities      8      dq x 0.05
gravity direction     3      x 1 (unit vector, body frame)
body angular velocity 3      x 0.25 (body frame)
last action           8      x 1
front design vector   5      each parameter mapped from its range to [-1, 1]
rear design vector    5      same
force application     4      px x 5, pz x 5, fx x 0.2, fz x 0.2
====================  =====  ===========================================

The whole vector is clipped to +-3. The sensor block (joint angles to angular
velocity) is what the robot's telemetry carries.

Optionally (not in the study) a gait clock, [sin phase, cos phase] of a fixed
frequency oscillator, is appended as floats 46 and 47 (`observation_size`):
an MLP without memory can then make a periodic gait as a function of the
clock instead of having to find a limit cycle through the body's feedback.
"""

from __future__ import annotations

import numpy as np

from ..robot.design import Design

OBS_SIZE = 46
"""The study's observation; `observation_size(clock=True)` adds the gait clock."""
CLOCK_SIZE = 2
SENSOR_SIZE = 22
"""Joint angles (8), joint velocities (8), gravity (3), gyro (3)."""
COMMAND_SCALE = np.array([2.0, 0.25])
SENSOR_SCALE = np.concatenate([np.ones(8), np.full(8, 0.05), np.ones(3), np.full(3, 0.25)])
FORCE_SCALE = np.array([5.0, 5.0, 0.2, 0.2])
CLIP = 3.0
DESIGN_RANGES = np.array([
    [0.04, 0.12],  # offset_m
    [0.02, 0.10],  # travel_m
    [0.3, 1.5],  # input_range_rad
    [0.0, 0.5],  # parallel_stiffness_nm_per_rad
    [0.4, 2.0],  # series_stiffness_nm_per_rad
])
"""Ranges of the five leg parameters over the study's 409-leg design space."""
SENSOR_NOISE = np.concatenate([np.full(8, 0.05), np.full(8, 1.0), np.full(3, 0.05), np.full(3, 0.2)])
"""Half-widths of the uniform sensor noise (rad, rad/s, unit, rad/s), before scaling."""
SLICES = {
    "velocity_command": slice(0, 2),
    "joint_angles": slice(2, 10),
    "joint_velocities": slice(10, 18),
    "gravity": slice(18, 21),
    "gyro": slice(21, 24),
    "last_action": slice(24, 32),
    "front_design": slice(32, 37),
    "rear_design": slice(37, 42),
    "force_application": slice(42, 46),
}


def observation_size(clock: bool) -> int:
    """Length of the observation with or without the gait clock."""
    return OBS_SIZE + (CLOCK_SIZE if clock else 0)


def clock_vector(phase_rad) -> np.ndarray:
    """[n, 2] gait clock block: sin and cos of each robot's oscillator phase (rad)."""
    phase = np.asarray(phase_rad, dtype=float)
    return np.stack([np.sin(phase), np.cos(phase)], -1)


def advance_clock(phase_rad, hz: float, dt_s: float) -> np.ndarray:
    """The gait clock phase one control step of dt_s later, wrapped to [0, 2 pi)."""
    return np.mod(np.asarray(phase_rad) + 2.0 * np.pi * hz * dt_s, 2.0 * np.pi)


def design_vector(design: Design) -> np.ndarray:
    """[10] front then rear leg parameters, each mapped linearly from DESIGN_RANGES to [-1, 1]."""
    raw = np.array([design.front.design_vector(), design.rear.design_vector()])
    low, high = DESIGN_RANGES[:, 0], DESIGN_RANGES[:, 1]
    return (2.0 * (raw - low) / (high - low) - 1.0).ravel()


def sensor_vector(q, dq, gravity, gyro) -> np.ndarray:
    """[n, 22] raw sensor readings (rad, rad/s, unit vector, rad/s) in the observation's order."""
    return np.concatenate([q, dq, gravity, gyro], axis=-1)


def build_observation(velocity_command, sensors, nominal_q, last_action, design_vectors, force_application,
                      clock_phase_rad=None):
    """[n, 46] observation from task inputs and (delayed, noisy or real) sensor readings.

    velocity_command [n, 2] (m/s, rad/s); sensors [n, 22] from `sensor_vector`;
    nominal_q [n, 8] (rad); last_action [n, 8]; design_vectors [n, 10]
    (`design_vector`); force_application [n, 4] (m, m, N, N). With
    `clock_phase_rad` [n] the gait clock is appended ([n, 48]).
    """
    s = np.array(sensors, dtype=float, copy=True)
    s[:, :8] -= nominal_q
    obs = np.concatenate([
        np.asarray(velocity_command) * COMMAND_SCALE,
        s * SENSOR_SCALE,
        last_action,
        design_vectors,
        np.asarray(force_application) * FORCE_SCALE,
        *([] if clock_phase_rad is None else [clock_vector(clock_phase_rad)]),
    ], axis=-1)
    return np.clip(obs, -CLIP, CLIP)


class SensorHistory:
    """A 100 Hz ring of sensor readings per robot, read back with a latency by linear interpolation.

    The observation at step t uses the readings around `latency` seconds ago
    (the study: 30 to 70 ms per episode, +-5 ms per step).
    """

    def __init__(self, n: int, length: int = 10, dt_s: float = 0.01):
        self.dt, self.length = dt_s, length
        self.buf = np.zeros((n, length, SENSOR_SIZE))

    def fill(self, ids, reading: np.ndarray) -> None:
        """Start robots `ids` with a history that holds only `reading` [k, 22]."""
        self.buf[ids] = reading[:, None, :]

    def push(self, reading: np.ndarray) -> None:
        """Append the newest reading [n, 22] of every robot."""
        self.buf[:, 1:] = self.buf[:, :-1]
        self.buf[:, 0] = reading

    def read(self, latency_s: np.ndarray) -> np.ndarray:
        """[n, 22] readings interpolated at `latency_s` [n] seconds before the newest one."""
        age = np.clip(np.asarray(latency_s) / self.dt, 0.0, self.length - 1.001)
        k = np.floor(age).astype(int)
        t = (age - k)[:, None]
        rows = np.arange(len(k))
        return self.buf[rows, k] * (1 - t) + self.buf[rows, k + 1] * t
