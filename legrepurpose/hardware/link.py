"""RobotLink: the robot's serial protocol over one pyserial port.

The port is opened with `serial.serial_for_url`, so a USB device
(``/dev/ttyACM0``), a pseudo-terminal path, ``socket://host:port`` and
``loop://`` all work. A background thread reads every byte, feeds a
`FrameDecoder`, queues telemetry and hands INFO, ACK and ERROR to whoever
waits for them; the caller's thread only writes. Typical use::

    with RobotLink("/dev/ttyACM0") as link:
        link.handshake()
        link.stream(500)
        link.enable(True)
        while running:
            sample = link.telemetry(timeout_s=0.05)
            link.send_targets(policy(sample.telemetry))
    # leaving the block sends ENABLE 0 and STREAM 0, then closes the port
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Self

import serial

from legrepurpose.fields import check_fields, param
from legrepurpose.hardware.framing import DecoderStats, Frame, FrameDecoder
from legrepurpose.hardware.protocol import (
    N_JOINTS,
    PROTOCOL_VERSION,
    Ack,
    Enable,
    Error,
    Info,
    Message,
    MsgType,
    Ping,
    Stream,
    Targets,
    Telemetry,
    encode,
    next_seq,
)

_log = logging.getLogger(__name__)
_STOPPED = object()  # queued once by the reader thread when it ends


class RobotLinkError(RuntimeError):
    """The link cannot do what was asked (not connected, closed, reader died)."""


class LinkTimeout(RobotLinkError, TimeoutError):
    """The robot did not answer in time."""


class TelemetryTimeout(LinkTimeout):
    """No telemetry arrived in time."""


class CommandRefused(RobotLinkError):
    """The robot answered ACK with status refused."""


class ProtocolVersionError(RobotLinkError):
    """The robot speaks a protocol version this host does not."""

    def __init__(self, got: int, supported: int = PROTOCOL_VERSION) -> None:
        super().__init__(
            f"robot speaks serial protocol version {got}, but this host supports "
            f"version {supported} only; flash matching firmware or update legrepurpose"
        )
        self.got = got
        self.supported = supported


@dataclass(frozen=True)
class LinkConfig:
    """How to open the port and how long to wait for the robot."""

    url: str = param(doc="Anything serial_for_url takes: /dev/ttyACM0, a pty path, socket://h:p, loop://.")
    baudrate: int = param(1_000_000, "Line rate, baud; ignored by USB CDC, a real UART needs >= 1 Mbaud for 500 Hz.",
                          low=300, high=100_000_000)
    read_timeout_s: float = param(0.02, "Longest a single read blocks, s; bounds how fast close() stops the reader.",
                                  low=1e-4, high=10.0)
    write_timeout_s: float = param(0.1, "Longest a write may block before serial.SerialTimeoutException, s.",
                                   low=1e-4, high=60.0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class TelemetrySample:
    """One telemetry frame as the host received it."""

    seq: int
    """Robot's sequence number of the frame, 0..255."""
    host_time_s: float
    """time.monotonic() when the reader decoded it, s."""
    telemetry: Telemetry
    """The decoded telemetry."""


@dataclass(eq=False)
class _Waiter:
    """A caller waiting for the first received message that `match` accepts."""

    match: Callable[[Message], bool]
    event: threading.Event = dataclasses.field(default_factory=threading.Event)
    message: Message | None = None


def _ack_of(msg_type: MsgType) -> Callable[[Message], bool]:
    """Predicate: the message is an ACK of `msg_type`."""
    return lambda m: isinstance(m, Ack) and m.acked_type == msg_type


def _as_writer(sink) -> Callable[[bytes], object] | None:
    """A function taking bytes from a callable, a file-like with write(), or None."""
    if sink is None or (callable(sink) and not hasattr(sink, "write")):
        return sink
    if hasattr(sink, "write"):
        return sink.write
    raise TypeError(f"raw_sink must be callable or have write(); got {type(sink).__name__}")


class RobotLink:
    """Host end of the serial link to one robot; thread-safe for one reader, many senders.

    Telemetry goes into an unbounded queue.Queue: no frame is ever dropped,
    so a consumer that falls behind sees a growing backlog (see
    drain_telemetry) rather than gaps. The last 256 ERROR messages are kept
    for pop_errors. `raw_sink` (a callable or a file-like) receives every
    byte read, before decoding; `on_frame` receives every decoded Frame.
    Both run on the reader thread; if one raises, the reader stops and the
    next call that waits on it raises RobotLinkError.
    """

    def __init__(
        self,
        config: LinkConfig | str,
        raw_sink=None,
        on_frame: Callable[[Frame], None] | None = None,
    ) -> None:
        self.config = LinkConfig(url=config) if isinstance(config, str) else config
        self.info: Info | None = None
        """INFO from the last successful handshake, else None."""
        self._raw_sink = _as_writer(raw_sink)
        self._on_frame = on_frame
        self._port: serial.SerialBase | None = None
        self._reader: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._decoder = FrameDecoder()
        self._telemetry: queue.Queue = queue.Queue()  # unbounded on purpose
        self._errors: collections.deque[Error] = collections.deque(maxlen=256)
        self._waiters: list[_Waiter] = []
        self._lock = threading.Lock()  # decoder, waiters, errors
        self._write_lock = threading.Lock()  # whole frames, seq counter
        self._tx_seq = 0
        self._last_telemetry_s: float | None = None
        self._reader_error: BaseException | None = None
        self._reader_done = False

    # --- lifetime ---

    def connect(self) -> RobotLink:
        """Open the port and start the reader thread; returns self."""
        if self._closed:
            raise RobotLinkError("link is closed; make a new RobotLink")
        if self._port is not None:
            raise RobotLinkError(f"already connected to {self.config.url}")
        self._port = serial.serial_for_url(
            self.config.url,
            baudrate=self.config.baudrate,
            timeout=self.config.read_timeout_s,
            write_timeout=self.config.write_timeout_s,
        )
        self._reader = threading.Thread(
            target=self._read_loop, name=f"RobotLink reader {self.config.url}", daemon=True
        )
        self._reader.start()
        return self

    def close(self) -> None:
        """Stop the reader and close the port; calling it again does nothing."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._reader is not None:
            self._reader.join(timeout=1.0 + 10 * self.config.read_timeout_s)
        else:
            self._telemetry.put(_STOPPED)
        if self._port is not None:
            self._port.close()

    def __enter__(self) -> Self:
        """Connect unless already connected; returns self."""
        if self._port is None:
            self.connect()
        return self

    def __exit__(self, *exc) -> None:
        """safe_stop() if a handshake succeeded, then close()."""
        # Only a link that has seen a robot (handshake done) sends the stop.
        if self.info is not None:
            self.safe_stop()
        self.close()

    # --- commands ---

    def send(self, msg: Message) -> int:
        """Write one frame carrying `msg`, no answer awaited; returns its seq (0..255)."""
        with self._write_lock:
            port = self._require_port()
            seq = self._tx_seq
            port.write(encode(msg, seq))
            self._tx_seq = next_seq(seq)
        return seq

    def handshake(self, timeout_s: float = 2.0, resend_s: float = 0.25) -> Info:
        """PING (repeated every `resend_s` s) until INFO, at most `timeout_s` s; check it."""
        info = self._request(Ping(), lambda m: isinstance(m, Info), "INFO", timeout_s, resend_s)
        if info.protocol_version != PROTOCOL_VERSION:
            raise ProtocolVersionError(info.protocol_version)
        if info.n_joints != N_JOINTS:
            raise RobotLinkError(f"robot reports {info.n_joints} joints; expected {N_JOINTS}")
        self.info = info
        return info

    def enable(self, on: bool, timeout_s: float = 0.5) -> None:
        """Torque on or off; waits up to `timeout_s` s for the ACK, raises if refused."""
        ack = self._request(Enable(on), _ack_of(MsgType.ENABLE), "ACK of ENABLE", timeout_s)
        if not ack.ok:
            raise CommandRefused(f"robot refused ENABLE {int(on)} (ACK status {ack.status})")

    def stream(self, rate_hz: int, timeout_s: float = 0.5) -> None:
        """Telemetry at `rate_hz` Hz (0 stops, at most 500); waits for the ACK, raises if refused."""
        ack = self._request(Stream(rate_hz), _ack_of(MsgType.STREAM), "ACK of STREAM", timeout_s)
        if not ack.ok:
            raise CommandRefused(f"robot refused STREAM {rate_hz} Hz (ACK status {ack.status})")

    def send_targets(self, positions_rad: Iterable[float]) -> int:
        """Desired joint positions, 8 values in rad (sequence or array); returns the frame's seq."""
        return self.send(Targets(positions_rad))

    def safe_stop(self, timeout_s: float = 0.2) -> bool:
        """Try ENABLE 0, then STREAM 0; True if both were acknowledged. Never raises."""
        ok = True
        for name, command in (("ENABLE 0", lambda: self.enable(False, timeout_s)),
                              ("STREAM 0", lambda: self.stream(0, timeout_s))):
            try:
                command()
            # Blind on purpose: this runs on the way out of failures; report and go on.
            except Exception as e:  # noqa: BLE001
                _log.warning("safe_stop: %s not confirmed: %s", name, e)
                ok = False
        return ok

    # --- what came back ---

    def telemetry(self, timeout_s: float = 0.1) -> TelemetrySample:
        """The oldest telemetry not yet taken; TelemetryTimeout if none within `timeout_s` s."""
        if self._port is None and not self._closed:
            raise RobotLinkError("not connected; call connect() first")
        try:
            item = self._telemetry.get(timeout=timeout_s)
        except queue.Empty:
            raise TelemetryTimeout(
                f"no telemetry within {timeout_s} s "
                f"(last one {self.last_telemetry_age_s():.3f} s ago)"
            ) from None
        if item is _STOPPED:
            self._telemetry.put(_STOPPED)  # for the next caller too
            raise RobotLinkError("link stopped reading") from self._reader_error
        return item

    def drain_telemetry(self) -> list[TelemetrySample]:
        """All queued telemetry, oldest first, without waiting (may be empty)."""
        samples = []
        while True:
            try:
                item = self._telemetry.get_nowait()
            except queue.Empty:
                return samples
            if item is _STOPPED:
                self._telemetry.put(_STOPPED)
                return samples
            samples.append(item)

    def last_telemetry_age_s(self) -> float:
        """Seconds since the last telemetry frame was received; inf if none yet."""
        last = self._last_telemetry_s
        return math.inf if last is None else time.monotonic() - last

    def pop_errors(self) -> list[Error]:
        """ERROR messages received since the last call (at most the latest 256)."""
        with self._lock:
            errors = list(self._errors)
            self._errors.clear()
        return errors

    @property
    def stats(self) -> DecoderStats:
        """A copy of the decoder's counts (good frames, bad CRC, garbage, ...)."""
        with self._lock:
            return dataclasses.replace(self._decoder.stats)

    @property
    def reader_error(self) -> BaseException | None:
        """The exception that stopped the reader thread, if one did."""
        return self._reader_error

    # --- internals ---

    def _require_port(self) -> serial.SerialBase:
        """The open port, or RobotLinkError."""
        if self._closed:
            raise RobotLinkError("link is closed")
        if self._port is None:
            raise RobotLinkError("not connected; call connect() first")
        return self._port

    def _request(self, msg: Message, match, what: str, timeout_s: float,
                 resend_s: float | None = None) -> Message:
        """Send `msg` (again every `resend_s` s) until a message `match` accepts arrives."""
        waiter = _Waiter(match)
        with self._lock:  # registered before sending, so a fast answer is not missed
            if self._reader_done:
                raise RobotLinkError(f"link stopped reading; cannot wait for {what}") from self._reader_error
            self._waiters.append(waiter)
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                self.send(msg)
                remaining = deadline - time.monotonic()
                pause = remaining if resend_s is None else min(resend_s, remaining)
                if waiter.event.wait(max(0.0, pause)) or time.monotonic() >= deadline:
                    break
        finally:
            with self._lock:
                if waiter in self._waiters:
                    self._waiters.remove(waiter)
        # Checked after the waiter is removed, so an answer that raced the deadline still counts.
        if waiter.message is not None:
            return waiter.message
        if waiter.event.is_set():
            raise RobotLinkError(f"link stopped while waiting for {what}") from self._reader_error
        raise LinkTimeout(f"no {what} within {timeout_s} s of sending {type(msg).__name__}")

    def _read_loop(self) -> None:
        """Reader thread: read, tee, decode, dispatch until stopped or failed."""
        port = self._port
        try:
            while not self._stop.is_set():
                data = port.read(port.in_waiting or 1)
                if data:
                    self._handle_bytes(data)
        # Blind on purpose: port gone or a callback failed; record it, wake everyone.
        except Exception as e:  # noqa: BLE001
            if not self._stop.is_set():
                _log.error("RobotLink reader stopped: %r", e)
                self._reader_error = e
        finally:
            self._telemetry.put(_STOPPED)
            with self._lock:
                self._reader_done = True
                waiters, self._waiters = self._waiters, []
            for waiter in waiters:
                waiter.event.set()

    def _handle_bytes(self, data: bytes) -> None:
        """Tee `data` to the raw sink, decode it and dispatch each frame."""
        if self._raw_sink is not None:
            self._raw_sink(data)
        with self._lock:
            frames = self._decoder.feed(data)
        for frame in frames:
            if self._on_frame is not None:
                self._on_frame(frame)
            self._dispatch(frame)

    def _dispatch(self, frame: Frame) -> None:
        """Telemetry to the queue; anything else to the first waiter that wants it."""
        msg = frame.message
        if isinstance(msg, Telemetry):
            now = time.monotonic()
            self._telemetry.put(TelemetrySample(frame.seq, now, msg))
            self._last_telemetry_s = now
            return
        with self._lock:
            if isinstance(msg, Error):
                self._errors.append(msg)
            for waiter in self._waiters:
                if waiter.match(msg):
                    self._waiters.remove(waiter)
                    waiter.message = msg
                    waiter.event.set()
                    break
