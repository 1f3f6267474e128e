"""Codec for the robot's serial protocol, version 1 (docs/protocol.md).

One frame on the wire, little-endian::

    A5 5A | type u8 | seq u8 | len u16 | payload (len <= 1024 bytes) | crc u16

The CRC is CRC-16/CCITT-FALSE over ``type`` up to the last payload byte.
Messages are frozen dataclasses in SI units; `encode` turns one into a
frame and `FrameDecoder` turns a byte stream back into `Frame`s, dropping
and counting whatever is malformed. Nothing here touches a port or a clock.
"""

from __future__ import annotations

import binascii
import enum
import math
import operator
import struct
from dataclasses import dataclass
from typing import ClassVar

PROTOCOL_VERSION = 1
"""The only protocol version this host speaks."""
SYNC = b"\xa5\x5a"
"""The two bytes that open every frame."""
MAX_PAYLOAD_BYTES = 1024
"""Largest payload a frame may carry, bytes."""
N_JOINTS = 8
"""Joints in every joint vector (order: FL hip, FL knee, FR, RL, RR)."""
MAX_STREAM_RATE_HZ = 500
"""Highest telemetry rate the firmware accepts, Hz."""
HEADER_BYTES = 6
"""Sync pair, type, seq and len, bytes."""
CRC_BYTES = 2
"""Trailing CRC, bytes."""

STATUS_TORQUE_ENABLED = 1 << 0
STATUS_WATCHDOG_TRIPPED = 1 << 1
STATUS_SERVO_FAULT = 1 << 2
STATUS_TARGET_CLIPPED = 1 << 3

_HEADER = struct.Struct("<BBH")  # type, seq, len: the four bytes after SYNC
_CRC = struct.Struct("<H")
_INFO = struct.Struct("<BHHB8f")
_TELEMETRY = struct.Struct("<I8f8f8f3f3ffB")
_F32_MAX = 3.4028234663852886e38


class MsgType(enum.IntEnum):
    """Message type byte: 0x01..0x04 host to robot, 0x81 and up robot to host."""

    PING = 0x01
    ENABLE = 0x02
    TARGETS = 0x03
    STREAM = 0x04
    INFO = 0x81
    ACK = 0x82
    TELEMETRY = 0x90
    ERROR = 0xEE


class AckStatus(enum.IntEnum):
    """Status byte of an ACK."""

    OK = 0
    REFUSED = 1


class ErrorCode(enum.IntEnum):
    """Code byte of an ERROR."""

    BAD_FRAME = 1
    TARGET_CLIPPED = 2
    SERVO_FAULT = 3
    REFUSED_TORQUE_OFF = 4


class ProtocolError(ValueError):
    """A payload that cannot be a message of protocol version 1."""


class UnknownTypeError(ProtocolError):
    """A type byte that names no message."""


class PayloadLengthError(ProtocolError):
    """A payload whose length does not fit its message type."""


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of `data` (poly 0x1021, init 0xFFFF, MSB first, xorout 0)."""
    # binascii.crc_hqx is this MSB-first 0x1021 CRC with a caller-given start
    # value, written in C: fast enough for 500 Hz telemetry.
    return binascii.crc_hqx(data, 0xFFFF)


def next_seq(seq: int) -> int:
    """The sequence number after `seq`: +1, wrapping from 255 to 0."""
    return (seq + 1) % 256


def seq_gap(prev_seq: int, seq: int) -> int:
    """Frames missing between two consecutive received frames (0..255, mod 256)."""
    return (seq - prev_seq - 1) % 256


# --- validation helpers: each error names the field and what it allows ---


def _as_float_tuple(values):
    """`values` as a tuple of floats, or unchanged if it is not one (encode reports it)."""
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError):
        return values


def _check_floats(name: str, values, n: int, unit: str, finite: bool) -> tuple:
    """`values` if it is `n` floats that float32 can hold, else ValueError naming `name`."""
    rule = f"{name} must be {n} {'finite ' if finite else ''}float32 values ({unit})"
    if not isinstance(values, tuple) or not all(isinstance(v, float) for v in values):
        raise ValueError(f"{rule}; got {values!r}")
    if len(values) != n:
        raise ValueError(f"{rule}; got {len(values)} values")
    for i, v in enumerate(values):
        if (finite and not math.isfinite(v)) or (math.isfinite(v) and abs(v) > _F32_MAX):
            raise ValueError(f"{rule}; got {v!r} at index {i}")
    return values


def _check_int(name: str, value, lo: int, hi: int, unit: str = "") -> int:
    """`value` as an int if it is an integer in lo..hi, else ValueError naming `name`."""
    try:
        as_int = operator.index(value)
    except TypeError:
        as_int = None
    if as_int is None or not lo <= as_int <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi}{unit}; got {value!r}")
    return as_int


# --- messages, host to robot ---


@dataclass(frozen=True)
class Ping:
    """PING: asks the robot for INFO. Empty payload."""

    TYPE: ClassVar[MsgType] = MsgType.PING
    PAYLOAD_BYTES: ClassVar[int] = 0

    def to_payload(self) -> bytes:
        """Payload bytes (none)."""
        return b""

    @classmethod
    def from_payload(cls, payload: bytes) -> Ping:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        return cls()


@dataclass(frozen=True)
class Enable:
    """ENABLE: switches servo torque on or off; the robot answers ACK."""

    on: bool
    """True: torque on; False: torque off."""

    TYPE: ClassVar[MsgType] = MsgType.ENABLE
    PAYLOAD_BYTES: ClassVar[int] = 1

    def to_payload(self) -> bytes:
        """Payload bytes: u8 1 or 0."""
        return bytes([1 if self.on else 0])

    @classmethod
    def from_payload(cls, payload: bytes) -> Enable:
        """Message from a payload of PAYLOAD_BYTES bytes (any non-zero byte is on)."""
        return cls(on=payload[0] != 0)


@dataclass(frozen=True)
class Targets:
    """TARGETS: desired joint positions; the robot does not answer."""

    positions_rad: tuple[float, ...]
    """8 desired joint positions, rad, in the protocol's joint order."""

    TYPE: ClassVar[MsgType] = MsgType.TARGETS
    PAYLOAD_BYTES: ClassVar[int] = 4 * N_JOINTS

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions_rad", _as_float_tuple(self.positions_rad))

    def to_payload(self) -> bytes:
        """Payload bytes: 8 x f32; ValueError unless 8 finite floats."""
        q = _check_floats("Targets.positions_rad", self.positions_rad, N_JOINTS, "rad", True)
        return struct.pack(f"<{N_JOINTS}f", *q)

    @classmethod
    def from_payload(cls, payload: bytes) -> Targets:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        return cls(positions_rad=struct.unpack(f"<{N_JOINTS}f", payload))


@dataclass(frozen=True)
class Stream:
    """STREAM: sets the telemetry rate; the robot answers ACK."""

    rate_hz: int
    """Telemetry frames per second, 0 (stop) to 500."""

    TYPE: ClassVar[MsgType] = MsgType.STREAM
    PAYLOAD_BYTES: ClassVar[int] = 2

    def to_payload(self) -> bytes:
        """Payload bytes: u16; ValueError unless the rate is an integer in 0..500 Hz."""
        rate = _check_int("Stream.rate_hz", self.rate_hz, 0, MAX_STREAM_RATE_HZ, " Hz")
        return struct.pack("<H", rate)

    @classmethod
    def from_payload(cls, payload: bytes) -> Stream:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        return cls(rate_hz=struct.unpack("<H", payload)[0])


# --- messages, robot to host ---


@dataclass(frozen=True)
class Info:
    """INFO: who the robot is; the answer to PING."""

    protocol_version: int
    """Protocol version the firmware speaks (this host: 1)."""
    firmware_version: int
    """Firmware build number, u16."""
    robot_id: int
    """Identifier of this robot, u16."""
    n_joints: int
    """Number of joints (8)."""
    torque_constants_nm_per_a: tuple[float, ...]
    """Torque constant of each servo, N m per A, 8 values in joint order."""

    TYPE: ClassVar[MsgType] = MsgType.INFO
    PAYLOAD_BYTES: ClassVar[int] = _INFO.size

    def __post_init__(self) -> None:
        kt = _as_float_tuple(self.torque_constants_nm_per_a)
        object.__setattr__(self, "torque_constants_nm_per_a", kt)

    def to_payload(self) -> bytes:
        """Payload bytes: u8, u16, u16, u8, 8 x f32."""
        return _INFO.pack(
            _check_int("Info.protocol_version", self.protocol_version, 0, 255),
            _check_int("Info.firmware_version", self.firmware_version, 0, 0xFFFF),
            _check_int("Info.robot_id", self.robot_id, 0, 0xFFFF),
            _check_int("Info.n_joints", self.n_joints, 0, 255),
            *_check_floats(
                "Info.torque_constants_nm_per_a",
                self.torque_constants_nm_per_a, N_JOINTS, "N m/A", True,
            ),
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> Info:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        v = _INFO.unpack(payload)
        return cls(v[0], v[1], v[2], v[3], v[4:])


@dataclass(frozen=True)
class Ack:
    """ACK: the robot's answer to ENABLE and STREAM."""

    acked_type: int
    """Type byte of the command acknowledged (MsgType.ENABLE or MsgType.STREAM)."""
    status: int
    """AckStatus: 0 ok, 1 refused."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    PAYLOAD_BYTES: ClassVar[int] = 2

    @property
    def ok(self) -> bool:
        """True when the command was carried out."""
        return self.status == AckStatus.OK

    def to_payload(self) -> bytes:
        """Payload bytes: u8 type acknowledged, u8 status."""
        return bytes([
            _check_int("Ack.acked_type", self.acked_type, 0, 255),
            _check_int("Ack.status", self.status, 0, 255),
        ])

    @classmethod
    def from_payload(cls, payload: bytes) -> Ack:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        return cls(acked_type=payload[0], status=payload[1])


@dataclass(frozen=True)
class Telemetry:
    """TELEMETRY: one sample of the robot's state, body frame, SI units."""

    t_us: int
    """Time since the robot booted, us (u32, wraps after about 71.6 min)."""
    q_rad: tuple[float, ...]
    """8 joint positions, rad."""
    dq_rad_per_s: tuple[float, ...]
    """8 joint velocities, rad/s."""
    current_a: tuple[float, ...]
    """8 motor currents, A, positive when driving towards positive angle."""
    gyro_rad_per_s: tuple[float, ...]
    """Body angular velocity (x, y, z), rad/s, body frame."""
    gravity: tuple[float, ...]
    """Gravity direction (x, y, z), unit vector, body frame."""
    battery_v: float
    """Battery voltage, V."""
    status: int
    """Status bits, u8 (see the properties below)."""

    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    PAYLOAD_BYTES: ClassVar[int] = _TELEMETRY.size
    _VECTORS: ClassVar[tuple] = (
        ("q_rad", N_JOINTS, "rad"),
        ("dq_rad_per_s", N_JOINTS, "rad/s"),
        ("current_a", N_JOINTS, "A"),
        ("gyro_rad_per_s", 3, "rad/s"),
        ("gravity", 3, "unit vector"),
    )

    def __post_init__(self) -> None:
        for name, _, _ in self._VECTORS:
            object.__setattr__(self, name, _as_float_tuple(getattr(self, name)))

    @property
    def torque_enabled(self) -> bool:
        """Status bit 0: servo torque is on."""
        return bool(self.status & STATUS_TORQUE_ENABLED)

    @property
    def watchdog_tripped(self) -> bool:
        """Status bit 1: no TARGETS for 200 ms turned torque off (until ENABLE 1)."""
        return bool(self.status & STATUS_WATCHDOG_TRIPPED)

    @property
    def servo_fault(self) -> bool:
        """Status bit 2: a servo reports a fault."""
        return bool(self.status & STATUS_SERVO_FAULT)

    @property
    def target_clipped(self) -> bool:
        """Status bit 3: a joint target was clipped to its limit."""
        return bool(self.status & STATUS_TARGET_CLIPPED)

    def to_payload(self) -> bytes:
        """Payload bytes, 129 of them: '<I8f8f8f3f3ffB'."""
        vectors = []
        for name, n, unit in self._VECTORS:
            vectors += _check_floats(f"Telemetry.{name}", getattr(self, name), n, unit, False)
        (battery_v,) = _check_floats(
            "Telemetry.battery_v", _as_float_tuple((self.battery_v,)), 1, "V", False
        )
        return _TELEMETRY.pack(
            _check_int("Telemetry.t_us", self.t_us, 0, 0xFFFFFFFF, " us"),
            *vectors,
            battery_v,
            _check_int("Telemetry.status", self.status, 0, 255),
        )

    @classmethod
    def from_payload(cls, payload: bytes) -> Telemetry:
        """Message from a payload of PAYLOAD_BYTES bytes."""
        v = _TELEMETRY.unpack(payload)
        return cls(v[0], v[1:9], v[9:17], v[17:25], v[25:28], v[28:31], v[31], v[32])


@dataclass(frozen=True)
class Error:
    """ERROR: something the robot wants the host to know (see ErrorCode)."""

    code: int
    """ErrorCode: 1 bad frame, 2 target clipped, 3 servo fault, 4 refused, torque off."""
    message: str = ""
    """ASCII text, may be empty."""

    TYPE: ClassVar[MsgType] = MsgType.ERROR
    PAYLOAD_BYTES: ClassVar[int | None] = None  # variable: u8 code, then text

    def to_payload(self) -> bytes:
        """Payload bytes: u8 code, then the ASCII message."""
        code = _check_int("Error.code", self.code, 0, 255)
        try:
            text = self.message.encode("ascii")
        except UnicodeEncodeError as e:
            raise ValueError(f"Error.message must be ASCII; got {self.message!r}") from e
        if len(text) > MAX_PAYLOAD_BYTES - 1:
            raise ValueError(
                f"Error.message must be at most {MAX_PAYLOAD_BYTES - 1} bytes; got {len(text)}"
            )
        return bytes([code]) + text

    @classmethod
    def from_payload(cls, payload: bytes) -> Error:
        """Message from a payload of at least 1 byte; non-ASCII bytes become U+FFFD."""
        return cls(code=payload[0], message=payload[1:].decode("ascii", errors="replace"))


Message = Ping | Enable | Targets | Stream | Info | Ack | Telemetry | Error
MESSAGE_CLASSES: dict[int, type] = {
    cls.TYPE: cls for cls in (Ping, Enable, Targets, Stream, Info, Ack, Telemetry, Error)
}
"""Message class of each type byte."""


def payload_length_ok(msg_type: int, n_bytes: int) -> bool:
    """Whether a payload of `n_bytes` fits message type `msg_type` (False if unknown)."""
    cls = MESSAGE_CLASSES.get(msg_type)
    if cls is None:
        return False
    if cls.PAYLOAD_BYTES is None:
        return 1 <= n_bytes <= MAX_PAYLOAD_BYTES
    return n_bytes == cls.PAYLOAD_BYTES


def encode_frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    """One frame: sync, type, seq (taken mod 256), len, payload, CRC."""
    msg_type = _check_int("type", msg_type, 0, 255)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload must be 0..{MAX_PAYLOAD_BYTES} bytes; got {len(payload)}")
    body = _HEADER.pack(msg_type, operator.index(seq) % 256, len(payload)) + bytes(payload)
    return SYNC + body + _CRC.pack(crc16_ccitt_false(body))


def encode(msg: Message, seq: int) -> bytes:
    """The frame carrying `msg` with sequence number `seq` (mod 256); ValueError if invalid."""
    return encode_frame(msg.TYPE, seq, msg.to_payload())


def decode_payload(msg_type: int, payload: bytes) -> Message:
    """The message in `payload`; UnknownTypeError or PayloadLengthError if it cannot be one."""
    cls = MESSAGE_CLASSES.get(msg_type)
    if cls is None:
        raise UnknownTypeError(f"unknown message type 0x{msg_type:02X}")
    if not payload_length_ok(msg_type, len(payload)):
        expected = "1.." + str(MAX_PAYLOAD_BYTES) if cls.PAYLOAD_BYTES is None else cls.PAYLOAD_BYTES
        raise PayloadLengthError(
            f"{cls.__name__} payload must be {expected} bytes; got {len(payload)}"
        )
    return cls.from_payload(bytes(payload))
