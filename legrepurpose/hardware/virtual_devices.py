"""What the virtual robot's firmware drives: the serial port it answers on and the simulated body behind it.

`PtyTransport` (a new pseudo-terminal whose slave end the host opens) and
`SerialTransport` (any port `serial.serial_for_url` opens) share one small
interface: `read(timeout_s)`, `write(data)` returning the bytes not taken,
`close()`. `SimulatedBody` is one robot of our PyBullet model as the
firmware sees its servos and IMU: torque on or off, placed on the start
mark, stepped 10 ms at a time under a load, read back as a telemetry
snapshot. pyserial is imported when a `SerialTransport` is built and PyBullet
(with `legrepurpose.sim.robot_group`) when a `SimulatedBody` is, so importing this module
stays light.
"""

from __future__ import annotations

import os
import select
import tty

import numpy as np

from legrepurpose.hardware import protocol as p


class PtyTransport:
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


class SerialTransport:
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


class SimulatedBody:
    """The PyBullet model of one robot, seen as the firmware sees its servos."""

    def __init__(self, design) -> None:
        from legrepurpose.config import SimConfig
        from legrepurpose.sim.bullet import new_client
        from legrepurpose.sim.robot_group import RobotGroup

        self.client = new_client()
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
        """One 10 ms control step under the load [fx, fz] at the body centre, in the load frame (held while tipped)."""
        force, moment, _ = self.group.load_wrench(np.array([[0.0, 0.0, fx_n, fz_n]]))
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
