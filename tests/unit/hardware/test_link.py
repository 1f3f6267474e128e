"""Properties of RobotLink over loop:// and over a pseudo-terminal with a fake firmware."""

from __future__ import annotations

import io
import itertools
import os
import select
import threading
import time
import tty

import pytest

from legrepurpose.hardware import framing
from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.link import (
    CommandRefused,
    LinkConfig,
    LinkTimeout,
    ProtocolVersionError,
    RobotLink,
    RobotLinkError,
    TelemetryTimeout,
)

Q = (0.5, -0.25, 1.0, -1.5, 0.125, 2.0, -0.75, 0.0)
KT = (0.5,) * 8


def wait_until(predicate, timeout_s: float = 1.0) -> bool:
    """Poll `predicate` every ms until true or `timeout_s` s passed; its last value."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def sample_telemetry(t_us: int, status: int = 0) -> p.Telemetry:
    """A plausible telemetry message at time `t_us` us."""
    return p.Telemetry(t_us, Q, (0.0,) * 8, (0.25,) * 8, (0.0,) * 3, (0.0, 0.0, -1.0), 12.0, status)


class FakeFirmware(threading.Thread):
    """A tiny robot on the master end of a pty: INFO, ACK, ERROR 4 and paced telemetry."""

    def __init__(self, fd: int, protocol_version: int = 1, refuse_enable: bool = False):
        super().__init__(daemon=True)
        self.fd = fd
        self.protocol_version = protocol_version
        self.refuse_enable = refuse_enable
        self.received: list = []
        self.telemetry_sent = 0
        self.torque_on = False
        self.rate_hz = 0
        self._seq = 0
        self._next_due_s = 0.0
        self._halt = threading.Event()
        self._decoder = framing.FrameDecoder()

    def stop(self) -> None:
        """Ask the loop to end and wait for it."""
        self._halt.set()
        self.join(timeout=2.0)

    def run(self) -> None:
        while not self._halt.is_set():
            wait_s = self._next_due_s - time.monotonic() if self.rate_hz else 0.005
            readable, _, _ = select.select([self.fd], [], [], min(max(wait_s, 0.0), 0.005))
            if readable:
                try:
                    data = os.read(self.fd, 4096)
                except OSError:  # the host closed its end of the pty
                    return
                for frame in self._decoder.feed(data):
                    self._answer(frame.message)
            if self.rate_hz and time.monotonic() >= self._next_due_s:
                self._send(sample_telemetry(self.telemetry_sent * 2000, int(self.torque_on)))
                self.telemetry_sent += 1
                self._next_due_s += 1.0 / self.rate_hz

    def _answer(self, msg) -> None:
        """Reply to one host message the way the protocol document says."""
        self.received.append(msg)
        if isinstance(msg, p.Ping):
            self._send(p.Info(self.protocol_version, 7, 42, 8, KT))
        elif isinstance(msg, p.Enable):
            self.torque_on = msg.on and not self.refuse_enable
            self._send(p.Ack(p.MsgType.ENABLE, int(self.refuse_enable)))
        elif isinstance(msg, p.Stream):
            self.rate_hz = msg.rate_hz
            self._next_due_s = time.monotonic()
            self._send(p.Ack(p.MsgType.STREAM, 0))
        elif isinstance(msg, p.Targets) and not self.torque_on:
            self._send(p.Error(p.ErrorCode.REFUSED_TORQUE_OFF, "torque is off"))

    def _send(self, msg) -> None:
        """Write one frame whole, with this firmware's running seq."""
        view = memoryview(p.encode(msg, self._seq))
        self._seq = p.next_seq(self._seq)
        while view:
            view = view[os.write(self.fd, view):]


@pytest.fixture
def robot():
    """Factory: start a FakeFirmware on a fresh pty; returns (pty path, firmware)."""
    made = []

    def make(**kwargs):
        master, slave = os.openpty()
        tty.setraw(slave)
        firmware = FakeFirmware(master, **kwargs)
        firmware.start()
        made.append((firmware, master, slave))
        return os.ttyname(slave), firmware

    yield make
    for firmware, master, slave in made:
        firmware.stop()
        os.close(master)
        os.close(slave)


# --- loop:// : what the link writes comes back to its own reader ---


def test_loop_written_frames_are_read_back_decoded_and_teed():
    """Frames written over loop:// come back decoded, in order, and raw_sink sees every byte."""
    frames, raw = [], io.BytesIO()
    with RobotLink("loop://", raw_sink=raw, on_frame=frames.append) as link:
        assert link.send_targets(Q) == 0
        assert link.send(p.Stream(10)) == 1
        assert wait_until(lambda: len(frames) == 2)
        assert link.stats.frames_ok == 2
    assert [(f.seq, f.message) for f in frames] == [(0, p.Targets(Q)), (1, p.Stream(10))]
    assert raw.getvalue() == p.encode(p.Targets(Q), 0) + p.encode(p.Stream(10), 1)


def test_loop_raw_sink_may_be_a_callable():
    """A plain callable works as raw_sink and receives the bytes read."""
    chunks: list[bytes] = []
    with RobotLink("loop://", raw_sink=chunks.append) as link:
        link.send(p.Ping())
        assert wait_until(lambda: b"".join(chunks) == p.encode(p.Ping(), 0))


def test_loop_telemetry_is_queued_in_order():
    """Telemetry frames come out of telemetry() in arrival order with their seq numbers."""
    with RobotLink("loop://") as link:
        for i in range(3):
            link.send(sample_telemetry(i))
        samples = [link.telemetry(timeout_s=1.0) for _ in range(3)]
        assert [(s.seq, s.telemetry.t_us) for s in samples] == [(0, 0), (1, 1), (2, 2)]
        assert link.last_telemetry_age_s() < 1.0
        assert link.drain_telemetry() == []


def test_loop_telemetry_timeout():
    """With nothing streaming, telemetry() raises TelemetryTimeout after about timeout_s."""
    with RobotLink("loop://") as link:
        assert link.last_telemetry_age_s() == float("inf")
        start = time.monotonic()
        with pytest.raises(TelemetryTimeout, match="no telemetry within 0.05 s"):
            link.telemetry(timeout_s=0.05)
        assert time.monotonic() - start >= 0.045


def test_loop_commands_without_answer_time_out():
    """ENABLE, STREAM and the handshake raise LinkTimeout when no ACK / INFO comes."""
    with RobotLink("loop://") as link:
        with pytest.raises(LinkTimeout, match="ACK of ENABLE"):
            link.enable(True, timeout_s=0.05)
        with pytest.raises(LinkTimeout, match="ACK of STREAM"):
            link.stream(100, timeout_s=0.05)
        with pytest.raises(LinkTimeout, match="INFO"):
            link.handshake(timeout_s=0.1, resend_s=0.03)
        assert link.info is None


def test_invalid_commands_raise_before_sending():
    """A bad stream rate or target vector raises ValueError and writes nothing."""
    frames: list = []
    with RobotLink("loop://", on_frame=frames.append) as link:
        with pytest.raises(ValueError, match=r"Stream.rate_hz.*0..500"):
            link.stream(501)
        with pytest.raises(ValueError, match="Targets.positions_rad"):
            link.send_targets(Q[:7])
        time.sleep(0.05)
    assert frames == []


def test_safe_stop_never_raises():
    """safe_stop returns False instead of raising: unconnected, unanswered, or closed."""
    link = RobotLink("loop://")
    assert link.safe_stop() is False
    link.connect()
    assert link.safe_stop(timeout_s=0.02) is False
    link.close()
    assert link.safe_stop() is False


def test_close_is_idempotent_and_final():
    """close() twice is fine; afterwards connect, send and telemetry raise RobotLinkError."""
    link = RobotLink(LinkConfig(url="loop://")).connect()
    link.close()
    link.close()
    for call in (link.connect, lambda: link.send(p.Ping()), link.telemetry):
        with pytest.raises(RobotLinkError):
            call()


def test_failing_callback_stops_reader_loudly():
    """If on_frame raises, the reader stops; telemetry() and enable() raise at once, not time out."""
    def explode(frame):
        raise RuntimeError("logger full")

    with RobotLink("loop://", on_frame=explode) as link:
        link.send(p.Ping())
        with pytest.raises(RobotLinkError, match="stopped"):
            link.telemetry(timeout_s=1.0)
        assert isinstance(link.reader_error, RuntimeError)
        start = time.monotonic()
        with pytest.raises(RobotLinkError, match="stopped reading"):
            link.enable(True, timeout_s=1.0)
        assert time.monotonic() - start < 0.5


# --- pseudo-terminal with a fake firmware ---


def test_handshake_returns_info(robot):
    """PING over a pty is answered by INFO, which handshake returns and keeps."""
    path, _ = robot()
    with RobotLink(path) as link:
        info = link.handshake(timeout_s=1.0)
    assert info == p.Info(1, 7, 42, 8, KT) and link.info == info


def test_handshake_refuses_other_protocol_version(robot):
    """A robot speaking protocol version 2 makes handshake raise ProtocolVersionError."""
    path, _ = robot(protocol_version=2)
    with RobotLink(path) as link, pytest.raises(ProtocolVersionError) as info:
        link.handshake(timeout_s=1.0)
    assert info.value.got == 2 and info.value.supported == 1
    assert "version 2" in str(info.value) and "version 1" in str(info.value)
    assert link.info is None


def test_enable_and_stream_wait_for_ack(robot):
    """enable and stream return once ACKed, and the firmware has acted on them."""
    path, firmware = robot()
    with RobotLink(path) as link:
        link.handshake()
        link.enable(True)
        assert firmware.torque_on
        link.stream(50)
        assert link.telemetry(timeout_s=0.5).telemetry.torque_enabled
        link.stream(0)
        assert firmware.rate_hz == 0


def test_refused_enable_raises(robot):
    """An ACK with status refused makes enable raise CommandRefused."""
    path, _ = robot(refuse_enable=True)
    with RobotLink(path) as link, pytest.raises(CommandRefused, match="ENABLE 1"):
        link.enable(True)


def test_targets_arrive_and_robot_errors_are_kept(robot):
    """TARGETS reach the firmware intact; its ERROR answer is returned by pop_errors."""
    path, firmware = robot()
    with RobotLink(path) as link:
        link.send_targets(Q)
        assert wait_until(lambda: link.pop_errors() == [p.Error(4, "torque is off")])
    assert firmware.received == [p.Targets(Q)]


def test_500_hz_for_one_second_loses_no_frame(robot):
    """At 500 Hz for 1 s every telemetry frame arrives: count = sent, seq unbroken mod 256."""
    path, firmware = robot()
    with RobotLink(path) as link:
        link.handshake()
        link.stream(500)
        time.sleep(1.0)
        link.stream(0)  # its ACK follows the last telemetry frame on the wire
        samples = link.drain_telemetry()
        stats = link.stats
    assert firmware.telemetry_sent >= 400  # the pacing really ran near 500 Hz
    assert len(samples) == firmware.telemetry_sent
    seqs = [s.seq for s in samples]
    assert all(p.seq_gap(a, b) == 0 for a, b in itertools.pairwise(seqs))
    assert [s.telemetry.t_us for s in samples] == [2000 * i for i in range(len(samples))]
    assert (stats.frames_missed, stats.bad_crc, stats.garbage_bytes) == (0, 0, 0)


def test_stopped_telemetry_is_detected(robot):
    """When the robot stops streaming, telemetry() times out and the age keeps growing."""
    path, _ = robot()
    with RobotLink(path) as link:
        link.handshake()
        link.stream(200)
        link.telemetry(timeout_s=0.5)
        link.stream(0)
        link.drain_telemetry()
        with pytest.raises(TelemetryTimeout):
            link.telemetry(timeout_s=0.05)
        assert link.last_telemetry_age_s() >= 0.05


def test_leaving_context_sends_safe_stop(robot):
    """After a handshake, leaving the with-block turns torque off and stops streaming."""
    path, firmware = robot()
    with RobotLink(path) as link:
        link.handshake()
        link.enable(True)
        link.stream(100)
    assert not firmware.torque_on and firmware.rate_hz == 0
    assert firmware.received[-2:] == [p.Enable(False), p.Stream(0)]
