"""VirtualRobot: one robot of our PyBullet model behind the serial protocol, behaving as the firmware does.

It answers on a pseudo-terminal it creates (`VirtualRobot(...).start().path`)
or on any port `serial.serial_for_url` opens, so the host code (RobotLink,
deploy, experiment) runs unchanged against it. Firmware behaviour, after
/work/shared/ROBOT_PROTOCOL.md:

- torque off at power-up (servos limp: no position drive, no back-EMF
  damping, gear friction only) and nothing streamed until STREAM;
- PING -> INFO (protocol 1, `FIRMWARE_VERSION`, a robot id in the virtual
  range `virtual_robot_id(design)`, 8 joints, the servos' torque constants);
  ENABLE and STREAM -> ACK (STREAM above 500 Hz is refused);
- TARGETS are clipped to the joint limits (status bit 3, ERROR 2 at most once
  a second); TARGETS while torque is off -> ERROR 4 (at most once a second);
  a bad frame seen -> ERROR 1 (at most once a second);
- watchdog: torque on and no TARGETS for 200 ms -> torque off, status bit 1
  until the next ENABLE 1;
- telemetry at the requested rate: q, dq, current = servo torque / torque
  constant (0 while limp), gyro and gravity in the body frame, a 7.4 V battery
  that slowly decays and sags under load, status bits. Above 100 Hz the
  frames repeat the latest 10 ms physics state with fresh time stamps.

The operator's side is emulated too: every ENABLE 1 that finds torque off
places the robot standing at rest on the start mark (the origin), as one
does before each real trial, and the torque-on period that follows is kept
as a `TorqueRun` (stopwatch time, tape-measured displacement). The load is a
constant wrench at the body centre, heading frame (`laws.heading_wrench`):
fz (a strapped-on payload) always, fx (the dragged box) only while torque is
on, since a box does not drag a robot that stands still.

`realtime=True` paces 10 ms physics steps and telemetry by the wall clock;
`realtime=False` is lockstep: one physics step per TARGETS frame received,
time stamps in simulated time and no watchdog (its clock only moves with
TARGETS), for fast tests that check no rates. Faults (`Faults`) corrupt
outgoing bytes, drop telemetry frames or close the port after a while.
PyBullet is imported when a robot starts, so the helpers here stay light.
"""

from __future__ import annotations

import logging
import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Self

import numpy as np

from legrepurpose.design import get_design
from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.framing import FrameDecoder

_log = logging.getLogger(__name__)

VIRTUAL_ROBOT_ID_BASE = 0xF000
"""Robot ids 0xF000..0xF0FF are virtual robots (low byte: design index); hardware ids lie below."""
FIRMWARE_VERSION = 0x0100
"""Firmware build number the virtual robot reports."""
CONTROL_DT_S = 0.01
"""One physics control step (SimConfig's 5 x 2 ms)."""
WATCHDOG_S = 0.2
"""Torque goes off when no TARGETS arrived for this long."""
ERROR_INTERVAL_S = 1.0
"""Each ERROR code is sent at most once per this interval."""
RESYNC_S = 0.1
"""A pacing clock more than this far behind the wall clock skips ahead (counted as an overrun)."""
_EPS_S = 1e-6
"""Slack in due-time comparisons, so that float sums of periods never skip a frame in lockstep."""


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

    corrupt_fraction: float = 0.0
    """Fraction of outgoing bytes replaced by another byte value."""
    drop_fraction: float = 0.0
    """Fraction of telemetry frames not sent (their sequence numbers are still used)."""
    disconnect_after_s: float | None = None
    """Close the port this long after start (simulated seconds in lockstep); None: never."""

    def __post_init__(self) -> None:
        _check_fraction("corrupt_fraction", self.corrupt_fraction)
        _check_fraction("drop_fraction", self.drop_fraction)
        if self.disconnect_after_s is not None and not self.disconnect_after_s > 0:
            raise ValueError(f"disconnect_after_s must be > 0 s or None; got {self.disconnect_after_s!r}")


@dataclass(frozen=True)
class VirtualRobotConfig:
    """What the virtual robot is and how it runs."""

    design_index: int = 2
    """Index into DESIGNS of the robot's legs."""
    fx_n: float = 0.0
    """Horizontal load at the body centre, heading frame, N (negative: pulls backward)."""
    fz_n: float = 0.0
    """Vertical load at the body centre, N (negative: a payload's weight)."""
    realtime: bool = True
    """Pace by the wall clock; False: one physics step per TARGETS frame (lockstep)."""
    faults: Faults = field(default_factory=Faults)
    """Injected link faults."""
    seed: int = 0
    """Seed of the fault injection's random generator."""
    place_on_enable: bool = True
    """ENABLE 1 with torque off places the robot standing on the start mark (the operator's job)."""
    battery_start_v: float = 7.4
    """Battery voltage at boot, V (2S LiPo)."""
    battery_decay_v_per_s: float = 2e-4
    """Slow discharge of the battery, V per second."""
    battery_resistance_ohm: float = 0.1
    """Internal resistance: the voltage sags by this times the summed |motor current|."""

    def __post_init__(self) -> None:
        get_design(self.design_index)  # DesignError names the allowed range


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
    """Times the pacing fell more than RESYNC_S behind the wall clock."""
    watchdog_trips: list = field(default_factory=list)
    """Seconds since the last TARGETS at each watchdog trip."""
    disconnected: bool = False


class _PtyTransport:
    """The master end of a new pseudo-terminal; the host opens `path` (the slave)."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        # Holding the slave open keeps master reads from failing while no host has the port open.
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)

    def read(self, timeout_s: float) -> bytes:
        readable, _, _ = select.select([self.master], [], [], max(0.0, timeout_s))
        if not readable:
            return b""
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""

    def write(self, data: bytes) -> int:
        """Bytes the pty did not take (its buffer is full when nobody reads)."""
        try:
            written = os.write(self.master, data)
        except BlockingIOError:
            written = 0
        return len(data) - written

    def close(self) -> None:
        """Close both ends once (a second close could hit a reused descriptor number)."""
        fds, self._fds = getattr(self, "_fds", (self.master, self._slave)), ()
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass


class _SerialTransport:
    """A port that `serial.serial_for_url` opens (a device, one end of a socat pty pair, ...)."""

    POLL_S = 0.002

    def __init__(self, url: str) -> None:
        import serial

        self._timeout_error = serial.SerialTimeoutException
        self.port = serial.serial_for_url(url, timeout=self.POLL_S, write_timeout=0.05)
        self.path = url

    def read(self, timeout_s: float) -> bytes:
        return self.port.read(self.port.in_waiting or 1)

    def write(self, data: bytes) -> int:
        try:
            self.port.write(data)
        except self._timeout_error:
            return len(data)
        return 0

    def close(self) -> None:
        self.port.close()


class _SimulatedBody:
    """The PyBullet model of one robot, seen as the firmware sees its servos."""

    def __init__(self, design) -> None:
        import pybullet as pb
        from pybullet_utils import bullet_client

        from legrepurpose import laws
        from legrepurpose.sim import RobotGroup, SimConfig

        self._laws = laws
        self.client = bullet_client.BulletClient(pb.DIRECT)
        self.group = RobotGroup(self.client, [design], SimConfig())
        self.group.reset([0])
        self._gain = self.group.servo.gain.copy()
        self._damping = self.group.servo.damping.copy()
        self.kt = np.full(p.N_JOINTS, design.body.servo.torque_constant_nm_per_a)
        self.set_torque(False)
        self.snapshot = self._snapshot(False)

    def set_torque(self, on: bool) -> None:
        """Torque off: no position drive and no back-EMF damping (windings open); gear friction stays."""
        self.group.servo.gain[:] = self._gain if on else 0.0
        self.group.servo.damping[:] = self._damping if on else 0.0

    def place(self) -> None:
        """Standing at rest in the nominal pose on the start mark, targets = that pose."""
        self.group.reset([0])

    def hold(self) -> None:
        """Targets := present angles (torque comes on without a jump)."""
        self.group.set_targets(self.group.servo_angles)

    def step(self, fx_n: float, fz_n: float, torque_on: bool) -> None:
        """One 10 ms control step under the load [fx, fz] at the body centre, heading frame."""
        yaw = self._laws.heading_yaw(self._laws.quat_to_matrix(self.group.base_quat))
        force, moment = self._laws.heading_wrench(np.array([[0.0, 0.0, fx_n, fz_n]]), yaw)
        self.group.set_wrench(force, moment)
        self.group.step()
        self.snapshot = self._snapshot(torque_on)

    def _snapshot(self, torque_on: bool) -> dict:
        kin = self.group.kinematics()
        current = self.group.torque[0] / self.kt if torque_on else np.zeros(p.N_JOINTS)
        return {
            "q": tuple(self.group.servo_angles[0]), "dq": tuple(self.group.servo_speeds[0]),
            "current": tuple(current), "gyro": tuple(kin["gyro"][0]), "gravity": tuple(kin["gravity"][0]),
            "current_sum": float(np.abs(current).sum()),
        }

    def xy(self) -> tuple[float, float]:
        return float(self.group.base_pos[0, 0]), float(self.group.base_pos[0, 1])

    def close(self) -> None:
        self.client.disconnect()


class VirtualRobot:
    """The firmware of one simulated robot on a serial port, run by a background thread (see module docs)."""

    def __init__(self, config: VirtualRobotConfig | None = None, port_url: str | None = None) -> None:
        self.config = config or VirtualRobotConfig()
        self.design = get_design(self.config.design_index)
        self.port_url = port_url
        """None: a pseudo-terminal is created; else the URL to open."""
        self.stats = VirtualRobotStats()
        self.error: BaseException | None = None
        """The exception that stopped the robot's thread, if one did."""
        self.lower = np.array([lo for lo, _ in self.design.joint_limits_rad()])
        self.upper = np.array([hi for _, hi in self.design.joint_limits_rad()])
        self._rng = np.random.default_rng(self.config.seed)
        self._load = (float(self.config.fx_n), float(self.config.fz_n))
        self._lock = threading.Lock()
        self._runs: list[TorqueRun] = []
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._transport = None
        self._body: _SimulatedBody | None = None
        self._decoder = FrameDecoder()
        self._bad_seen = 0
        self._tx_seq = 0
        self._torque_on = False
        self._watchdog_tripped = False
        self._clipped = False
        self._rate_hz = 0
        self._next_telemetry_s = 0.0
        self._next_step_s = CONTROL_DT_S
        self._last_targets_s = 0.0
        self._last_error_s: dict[int, float] = {}
        self._boot = 0.0

    # --- lifetime ---

    def start(self) -> Self:
        """Open the port, build the simulation and start the firmware thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("virtual robot already started")
        self._transport = _PtyTransport() if self.port_url is None else _SerialTransport(self.port_url)
        self._body = _SimulatedBody(self.design)
        self._boot = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"VirtualRobot {self.path}", daemon=True)
        self._thread.start()
        return self

    @property
    def path(self) -> str:
        """What the host opens: the pty's slave path, or the URL given."""
        return self._transport.path if self._transport is not None else str(self.port_url)

    @property
    def running(self) -> bool:
        """True while the firmware thread runs (False after stop, a disconnect or a crash)."""
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        """Stop the thread, close the port and the simulation; calling it again does nothing."""
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._transport is not None:
            self._transport.close()
        if self._body is not None:
            self._body.close()
            self._body = None

    def __enter__(self) -> Self:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- the operator's side ---

    def set_load(self, fx_n: float, fz_n: float) -> None:
        """Change the load (the box and the payload), heading frame, N; takes effect at the next step."""
        self._load = (float(fx_n), float(fz_n))

    @property
    def load(self) -> tuple[float, float]:
        """The current load (fx, fz), N."""
        return self._load

    @property
    def runs(self) -> list[TorqueRun]:
        """Every torque-on period so far, oldest first (the last may still be on)."""
        with self._lock:
            return list(self._runs)

    def last_run(self) -> TorqueRun | None:
        """The latest finished torque-on period, or None."""
        done = [r for r in self.runs if r.end_s is not None]
        return done[-1] if done else None

    @property
    def torque_on(self) -> bool:
        return self._torque_on

    @property
    def rate_hz(self) -> int:
        """The telemetry rate the host asked for (0: not streaming)."""
        return self._rate_hz

    # --- the firmware loop ---

    def _now(self) -> float:
        """Robot time since boot, s: wall clock, or simulated time in lockstep."""
        return time.monotonic() - self._boot if self.config.realtime else self.stats.physics_steps * CONTROL_DT_S

    def _run(self) -> None:
        try:
            while not self._halt.is_set():
                if self._disconnect_due():
                    return
                self._serve(self._transport.read(self._wait_s()))
                if self.config.realtime:
                    self._advance_realtime()
        # Blind on purpose: keep the failure for whoever checks `error`, and stop the firmware.
        except Exception as e:  # noqa: BLE001
            if not self._halt.is_set():
                _log.error("virtual robot stopped: %r", e)
                self.error = e
        finally:
            self._end_run("stop")

    def _disconnect_due(self) -> bool:
        after = self.config.faults.disconnect_after_s
        if after is None or self._now() < after:
            return False
        _log.info("virtual robot: disconnecting after %.3f s (fault injection)", after)
        self.stats.disconnected = True
        self._transport.close()
        return True

    def _wait_s(self) -> float:
        """How long the next read may block."""
        if not self.config.realtime:
            return 0.05
        due = [self._next_step_s]
        if self._rate_hz:
            due.append(self._next_telemetry_s)
        if self._torque_on:
            due.append(self._last_targets_s + WATCHDOG_S + _EPS_S)
        return min(max(0.0, min(due) - self._now()), 0.05)

    def _advance_realtime(self) -> None:
        now = self._now()
        while now + _EPS_S >= self._next_step_s:
            self._step()
            self._next_step_s += CONTROL_DT_S
            if now - self._next_step_s > RESYNC_S:
                self.stats.overruns += 1
                self._next_step_s = now + CONTROL_DT_S
        if self._torque_on and now - self._last_targets_s > WATCHDOG_S:
            self.stats.watchdog_trips.append(now - self._last_targets_s)
            self._watchdog_tripped = True
            self._torque_off("watchdog")
        self._stream(now)

    def _step(self) -> None:
        fx, fz = self._load
        self._body.step(fx if self._torque_on else 0.0, fz, self._torque_on)
        self.stats.physics_steps += 1

    def _stream(self, now: float) -> None:
        """Send every telemetry frame due by `now`, keeping the long-term rate exact."""
        if not self._rate_hz:
            return
        period = 1.0 / self._rate_hz
        while now + _EPS_S >= self._next_telemetry_s:
            self._send_telemetry(now if self.config.realtime else self._next_telemetry_s)
            self._next_telemetry_s += period
            if now - self._next_telemetry_s > RESYNC_S:
                self.stats.overruns += 1
                self._next_telemetry_s = now + period

    # --- receiving ---

    def _serve(self, data: bytes) -> None:
        if not data:
            return
        frames = self._decoder.feed(data)
        s = self._decoder.stats
        bad = s.bad_crc + s.bad_length + s.unknown_type
        if bad > self._bad_seen:
            self.stats.bad_frames_received += bad - self._bad_seen
            self._bad_seen = bad
            self._error(p.ErrorCode.BAD_FRAME, "bad frame seen")
        for frame in frames:
            self.stats.frames_received += 1
            self._handle(frame.message)

    def _handle(self, msg: p.Message) -> None:
        if isinstance(msg, p.Ping):
            kt = (self.design.body.servo.torque_constant_nm_per_a,) * p.N_JOINTS
            self._send(p.Info(p.PROTOCOL_VERSION, FIRMWARE_VERSION, virtual_robot_id(self.config.design_index),
                              p.N_JOINTS, kt))
        elif isinstance(msg, p.Enable):
            self._enable(msg.on)
            self._send(p.Ack(p.MsgType.ENABLE, p.AckStatus.OK))
        elif isinstance(msg, p.Stream):
            self._set_rate(msg.rate_hz)
        elif isinstance(msg, p.Targets):
            self._targets(msg.positions_rad)
        # Robot-to-host types arriving here are ignored, as the firmware does.

    def _enable(self, on: bool) -> None:
        if on:
            self.stats.enable_on += 1
            if not self._torque_on:
                if self.config.place_on_enable:
                    self._body.place()
                else:
                    self._body.hold()
                with self._lock:
                    self._runs.append(TorqueRun(self._now(), self._body.xy()))
            self._torque_on, self._watchdog_tripped = True, False
            self._body.set_torque(True)
            self._last_targets_s = self._now()
        else:
            self.stats.enable_off += 1
            self._torque_off("enable 0")

    def _torque_off(self, reason: str) -> None:
        if self._torque_on:
            self._end_run(reason)
        self._torque_on = False
        self._body.set_torque(False)

    def _end_run(self, reason: str) -> None:
        with self._lock:
            if self._runs and self._runs[-1].end_s is None and self._body is not None:
                run = self._runs[-1]
                run.end_s, run.end_xy_m, run.ended_by = self._now(), self._body.xy(), reason

    def _set_rate(self, rate_hz: int) -> None:
        self.stats.stream_commands += 1
        if rate_hz > p.MAX_STREAM_RATE_HZ:
            self._send(p.Ack(p.MsgType.STREAM, p.AckStatus.REFUSED))
            return
        if rate_hz and not self._rate_hz:
            # Realtime: frames start with the next physics step, so each 100 Hz frame follows a fresh step.
            self._next_telemetry_s = self._next_step_s if self.config.realtime else self._now()
        self._rate_hz = rate_hz
        self._send(p.Ack(p.MsgType.STREAM, p.AckStatus.OK))
        if not self.config.realtime:
            self._stream(self._now())  # lockstep: a first frame, so that the host has something to act on

    def _targets(self, positions_rad) -> None:
        self.stats.targets_received += 1
        if not self._torque_on:
            self.stats.targets_refused += 1
            self._error(p.ErrorCode.REFUSED_TORQUE_OFF, "TARGETS refused: torque is off")
        else:
            q = np.array(positions_rad, dtype=float)
            clipped = np.clip(q, self.lower, self.upper)
            self._clipped = bool(np.any(clipped != q))
            if self._clipped:
                self.stats.targets_clipped += 1
                joint = int(np.flatnonzero(clipped != q)[0])
                self._error(p.ErrorCode.TARGET_CLIPPED, f"joint {joint} target {q[joint]:.4f} rad clipped")
            self._body.group.set_targets(clipped[None])
            self._last_targets_s = self._now()
        if not self.config.realtime:
            self._step()
            self._stream(self._now())

    # --- sending ---

    def _status(self) -> int:
        return ((p.STATUS_TORQUE_ENABLED if self._torque_on else 0)
                | (p.STATUS_WATCHDOG_TRIPPED if self._watchdog_tripped else 0)
                | (p.STATUS_TARGET_CLIPPED if self._clipped else 0))

    def _send_telemetry(self, t_s: float) -> None:
        s, c = self._body.snapshot, self.config
        battery = c.battery_start_v - c.battery_decay_v_per_s * t_s - c.battery_resistance_ohm * s["current_sum"]
        msg = p.Telemetry(int(t_s * 1e6) % (1 << 32), s["q"], s["dq"], s["current"], s["gyro"], s["gravity"],
                          battery, self._status())
        if c.faults.drop_fraction and self._rng.random() < c.faults.drop_fraction:
            self.stats.telemetry_dropped += 1
            self._tx_seq = p.next_seq(self._tx_seq)  # the frame's number is used up: the host sees the gap
            return
        self._send(msg)
        self.stats.telemetry_sent += 1

    def _error(self, code: p.ErrorCode, message: str) -> None:
        now = self._now()
        last = self._last_error_s.get(code)
        if last is not None and now - last < ERROR_INTERVAL_S:
            return
        self._last_error_s[code] = now
        self.stats.errors_sent[int(code)] = self.stats.errors_sent.get(int(code), 0) + 1
        self._send(p.Error(code, message))

    def _send(self, msg: p.Message) -> None:
        frame = p.encode(msg, self._tx_seq)
        self._tx_seq = p.next_seq(self._tx_seq)
        fraction = self.config.faults.corrupt_fraction
        if fraction:
            hit = self._rng.random(len(frame)) < fraction
            if hit.any():
                raw = np.frombuffer(frame, np.uint8).copy()
                raw[hit] ^= self._rng.integers(1, 256, int(hit.sum()), dtype=np.uint8)  # never XOR 0: always changed
                frame = raw.tobytes()
                self.stats.bytes_corrupted += int(hit.sum())
                self.stats.frames_corrupted += 1
        self.stats.bytes_sent += len(frame)
        self.stats.bytes_lost += self._transport.write(frame)

