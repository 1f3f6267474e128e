"""What a virtual robot is and what it records: its id range, its configuration and faults, its counters.

`VirtualRobotConfig` (design, load, lockstep or real time, battery model)
and `Faults` (corrupted bytes, dropped telemetry, a disconnect) are what
`legrepurpose.hardware.virtual_robot.VirtualRobot` is built from;
`TorqueRun` (one torque-on period, as a stopwatch and a tape measure see
it) and `VirtualRobotStats` (what it received and sent) are what it keeps.
The robot-id range lets the host (`deploy`) tell a virtual robot from
hardware by its INFO frame. Standard library, `legrepurpose.fields` and `legrepurpose.robot.design` only:
no PyBullet, no serial port.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from legrepurpose.fields import check_fields, param
from legrepurpose.robot.design import get_design

VIRTUAL_ROBOT_ID_BASE = 0xF000
"""Robot ids 0xF000..0xF0FF are virtual robots (low byte: design index); hardware ids lie below."""


def virtual_robot_id(design_index: int) -> int:
    """The INFO robot id of a virtual robot of design `design_index`."""
    return VIRTUAL_ROBOT_ID_BASE | (int(design_index) & 0xFF)


def is_virtual_robot_id(robot_id: int) -> bool:
    """True for robot ids that the virtual robot reports (0xF000..0xF0FF)."""
    return (int(robot_id) & 0xFF00) == VIRTUAL_ROBOT_ID_BASE


def _check_fraction(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and 0.0 <= value < 1.0):
        raise ValueError(f"{name} must be a fraction in [0, 1); got {value!r}")


@dataclass(frozen=True)
class Faults:
    """Faults the virtual robot injects into its side of the link."""

    corrupt_fraction: float = param(0.0, "Fraction of outgoing bytes replaced by another byte value.")
    drop_fraction: float = param(0.0, "Fraction of telemetry frames not sent (their sequence numbers are still "
                                 "used).")
    disconnect_after_s: float | None = param(None, "Close the port this long after start (simulated seconds in "
                                             "lockstep); None: never.")

    def __post_init__(self) -> None:
        check_fields(self)
        _check_fraction("corrupt_fraction", self.corrupt_fraction)
        _check_fraction("drop_fraction", self.drop_fraction)
        if self.disconnect_after_s is not None and not self.disconnect_after_s > 0:
            raise ValueError(f"disconnect_after_s must be > 0 s or None; got {self.disconnect_after_s!r}")


@dataclass(frozen=True)
class VirtualRobotConfig:
    """What the virtual robot is and how it runs."""

    design_index: int = param(2, "Index into DESIGNS of the robot's legs.")
    fx_n: float = param(0.0, "Horizontal load at the body centre, heading frame, N (negative: pulls backward).")
    fz_n: float = param(0.0, "Vertical load at the body centre, N (negative: a payload's weight).")
    realtime: bool = param(True, "Pace by the wall clock; False: one physics step per TARGETS frame (lockstep).")
    faults: Faults = param(doc="Injected link faults.", factory=Faults)
    seed: int = param(0, "Seed of the fault injection's random generator.")
    place_on_enable: bool = param(True, "ENABLE 1 with torque off places the robot standing on the start mark (the "
                                  "operator's job).")
    battery_start_v: float = param(7.4, "Battery voltage at boot, V (2S LiPo).")
    battery_decay_v_per_s: float = param(2e-4, "Slow discharge of the battery, V per second.")
    battery_resistance_ohm: float = param(0.1, "Internal resistance: the voltage sags by this times the summed |motor "
                                          "current|.")

    def __post_init__(self) -> None:
        get_design(self.design_index)  # DesignError names the allowed range
        check_fields(self)


@dataclass
class TorqueRun:
    """One torque-on period: what a stopwatch and a tape measure see of a trial."""

    start_s: float
    """Robot time when torque went on, s."""
    start_xy_m: tuple[float, float]
    """Body centre on the floor when torque went on, world frame, m."""
    end_s: float | None = None
    """Robot time when torque went off (ENABLE 0 or watchdog), s; None while on."""
    end_xy_m: tuple[float, float] | None = None
    """Body centre when torque went off, m."""
    ended_by: str = ""
    """'enable 0', 'watchdog' or 'stop'."""

    @property
    def time_s(self) -> float:
        """Stopwatch time of the run, s (NaN while it lasts)."""
        return math.nan if self.end_s is None else self.end_s - self.start_s

    @property
    def distance_m(self) -> float:
        """Horizontal distance between the start and end positions, m (NaN while it lasts)."""
        if self.end_xy_m is None:
            return math.nan
        return math.hypot(self.end_xy_m[0] - self.start_xy_m[0], self.end_xy_m[1] - self.start_xy_m[1])

    def progress_m(self, direction: int) -> float:
        """Ground gained along the commanded direction (+1: +x, the heading it is placed with), m, >= 0.

        What a tape laid from the start mark along the walking line reads; a robot pushed back by its
        load gains nothing (NaN while the run lasts).
        """
        if self.end_xy_m is None:
            return math.nan
        return max(0.0, (self.end_xy_m[0] - self.start_xy_m[0]) * (1.0 if direction > 0 else -1.0))


@dataclass
class VirtualRobotStats:
    """Running counts of what the virtual robot received and sent."""

    frames_received: int = 0
    bad_frames_received: int = 0
    targets_received: int = 0
    targets_clipped: int = 0
    """TARGETS frames with at least one joint outside its limits."""
    targets_refused: int = 0
    """TARGETS frames that arrived while torque was off."""
    enable_on: int = 0
    enable_off: int = 0
    stream_commands: int = 0
    telemetry_sent: int = 0
    telemetry_dropped: int = 0
    errors_sent: dict = field(default_factory=dict)
    """ERROR frames sent, by code."""
    bytes_sent: int = 0
    bytes_corrupted: int = 0
    frames_corrupted: int = 0
    bytes_lost: int = 0
    """Bytes the port would not take (nobody reading the other end)."""
    physics_steps: int = 0
    overruns: int = 0
    """Times the pacing fell more than `virtual_robot.RESYNC_S` behind the wall clock."""
    watchdog_trips: list = field(default_factory=list)
    """Seconds since the last TARGETS at each watchdog trip."""
    disconnected: bool = False
