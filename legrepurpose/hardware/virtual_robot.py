"""VirtualRobot: one robot of our PyBullet model behind the serial protocol, behaving as the firmware does.

It answers on a pseudo-terminal it creates (`VirtualRobot(...).start().path`)
or on any port `serial.serial_for_url` opens, so the host code (RobotLink,
deploy, experiment) runs unchanged against it. Firmware behaviour, after
docs/protocol.md:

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
constant wrench at the body centre, in the load frame (`sim.load_frame`: the
heading frame while upright, the last upright heading while tipped):
fz (a strapped-on payload) always, fx (the dragged box) only while torque is
on, since a box does not drag a robot that stands still.

`realtime=True` paces 10 ms physics steps and telemetry by the wall clock;
`realtime=False` is lockstep: one physics step per TARGETS frame received,
time stamps in simulated time and no watchdog (its clock only moves with
TARGETS), for fast tests that check no rates. Faults (`Faults`) corrupt
outgoing bytes, drop telemetry frames or close the port after a while.
PyBullet is imported when a robot starts, so the helpers here stay light.

Its configuration, faults, robot-id range and records live in
`virtual_config`; the port and the PyBullet body it drives in `virtual_devices`.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Self

import numpy as np

from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.framing import FrameDecoder
from legrepurpose.hardware.virtual_config import TorqueRun, VirtualRobotConfig, VirtualRobotStats, virtual_robot_id
from legrepurpose.hardware.virtual_devices import PtyTransport, SerialTransport, SimulatedBody
from legrepurpose.robot.design import get_design

_log = logging.getLogger(__name__)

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
        self._body: SimulatedBody | None = None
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
        self._transport = PtyTransport() if self.port_url is None else SerialTransport(self.port_url)
        self._body = SimulatedBody(self.design)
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

