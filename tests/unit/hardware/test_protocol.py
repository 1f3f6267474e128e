"""Properties of the serial-protocol codec (legrepurpose.hardware.protocol)."""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from legrepurpose.hardware import framing
from legrepurpose.hardware import protocol as p

# Values exactly representable in float32, so round trips compare equal.
Q = (0.5, -0.25, 1.0, -1.5, 0.125, 2.0, -0.75, 0.0)
DQ = (1.0, 2.0, -3.0, 4.0, -5.0, 6.0, 7.5, -8.25)
I_A = (0.1875, -0.5, 0.25, -0.125, 1.5, -2.0, 0.0625, 3.0)
KT = (0.5, 0.5, 0.75, 0.75, 0.5, 0.5, 0.75, 0.75)


def reference_crc(data: bytes) -> int:
    """Bit-by-bit CRC-16/CCITT-FALSE, written from the definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def hand_frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    """A frame built by hand with struct, independent of encode_frame."""
    body = struct.pack("<BBH", msg_type, seq, len(payload)) + payload
    return b"\xa5\x5a" + body + struct.pack("<H", reference_crc(body))


def telemetry(status: int = 0b0101, t_us: int = 123456) -> p.Telemetry:
    """A telemetry message with float32-exact values."""
    return p.Telemetry(t_us, Q, DQ, I_A, (0.5, -0.5, 0.25), (0.0, 0.0, -1.0), 12.5, status)


# (message, its type byte, its payload built by hand)
CASES = [
    (p.Ping(), 0x01, b""),
    (p.Enable(True), 0x02, b"\x01"),
    (p.Enable(False), 0x02, b"\x00"),
    (p.Targets(Q), 0x03, struct.pack("<8f", *Q)),
    (p.Stream(500), 0x04, struct.pack("<H", 500)),
    (p.Stream(0), 0x04, b"\x00\x00"),
    (p.Info(1, 0x0203, 0xBEEF, 8, KT), 0x81, struct.pack("<BHHB8f", 1, 0x0203, 0xBEEF, 8, *KT)),
    (p.Ack(0x02, 1), 0x82, b"\x02\x01"),
    (
        telemetry(),
        0x90,
        struct.pack(
            "<I8f8f8f3f3ffB", 123456, *Q, *DQ, *I_A, 0.5, -0.5, 0.25, 0.0, 0.0, -1.0, 12.5, 0b0101
        ),
    ),
    (p.Error(2, "clipped FL knee"), 0xEE, b"\x02clipped FL knee"),
    (p.Error(4), 0xEE, b"\x04"),
]
IDS = [f"{type(m).__name__}-{i}" for i, (m, _, _) in enumerate(CASES)]


def test_crc_check_value():
    """The CRC of b'123456789' is the CCITT-FALSE check value 0x29B1."""
    assert p.crc16_ccitt_false(b"123456789") == 0x29B1
    assert reference_crc(b"123456789") == 0x29B1


def test_crc_matches_bitwise_definition():
    """The fast CRC equals the bit-by-bit definition on assorted inputs."""
    for data in (b"", b"\x00", b"\xff" * 7, bytes(range(256)), b"\xa5\x5a" * 40):
        assert p.crc16_ccitt_false(data) == reference_crc(data)


@pytest.mark.parametrize("msg, type_byte, payload", CASES, ids=IDS)
def test_encode_matches_hand_built_bytes(msg, type_byte, payload):
    """encode gives exactly the bytes the protocol document prescribes."""
    assert msg.TYPE == type_byte
    assert p.encode(msg, 42) == hand_frame(type_byte, 42, payload)


@pytest.mark.parametrize("msg, type_byte, payload", CASES, ids=IDS)
def test_decode_payload_of_hand_built_bytes(msg, type_byte, payload):
    """decode_payload of the hand-built payload gives back the message."""
    assert p.decode_payload(type_byte, payload) == msg


@pytest.mark.parametrize("msg, type_byte, payload", CASES, ids=IDS)
def test_round_trip_through_decoder(msg, type_byte, payload):
    """A frame from encode, fed to a FrameDecoder, gives the same message, type and seq."""
    decoder = framing.FrameDecoder()
    (frame,) = decoder.feed(p.encode(msg, 200))
    assert (frame.type, frame.seq, frame.payload, frame.message) == (type_byte, 200, payload, msg)
    assert decoder.stats == framing.DecoderStats(frames_ok=1)


def test_telemetry_payload_is_129_bytes():
    """TELEMETRY's payload is 129 bytes, laid out as '<I8f8f8f3f3ffB'."""
    assert struct.calcsize("<I8f8f8f3f3ffB") == 129
    assert p.Telemetry.PAYLOAD_BYTES == 129
    assert len(telemetry().to_payload()) == 129
    assert len(p.encode(telemetry(), 0)) == 6 + 129 + 2


def test_telemetry_status_bits():
    """Each status property reads its own bit: 0 torque, 1 watchdog, 2 fault, 3 clipped."""
    names = ("torque_enabled", "watchdog_tripped", "servo_fault", "target_clipped")
    for bit, name in enumerate(names):
        t = telemetry(status=1 << bit)
        assert [getattr(t, n) for n in names] == [n == name for n in names]
    assert not any(getattr(telemetry(status=0), n) for n in names)


def test_sequence_numbers_wrap_at_255():
    """seq is taken mod 256 on encode; next_seq wraps 255 -> 0; seq_gap counts mod 256."""
    assert p.encode(p.Ping(), 256) == p.encode(p.Ping(), 0)
    assert p.encode(p.Ping(), 255)[3] == 255
    assert p.next_seq(255) == 0 and p.next_seq(7) == 8
    assert p.seq_gap(255, 0) == 0 and p.seq_gap(254, 1) == 2


def test_frames_missed_counts_sequence_gaps_across_wrap():
    """Gaps in the sender's seq, including across 255 -> 0, are counted as missed frames."""
    stream = b"".join(p.encode(p.Ping(), s) for s in (254, 255, 0, 2, 3))
    decoder = framing.FrameDecoder()
    assert len(decoder.feed(stream)) == 5
    assert decoder.stats.frames_missed == 1


def mixed_stream() -> tuple[bytes, list]:
    """Every message type, framed back to back, and the messages in order."""
    msgs = [m for m, _, _ in CASES]
    return b"".join(p.encode(m, i) for i, m in enumerate(msgs)), msgs


def test_stream_cut_at_every_byte_boundary():
    """Splitting the stream into two feeds at any byte gives the same frames."""
    stream, msgs = mixed_stream()
    for cut in range(len(stream) + 1):
        decoder = framing.FrameDecoder()
        frames = decoder.feed(stream[:cut]) + decoder.feed(stream[cut:])
        assert [f.message for f in frames] == msgs, f"cut at byte {cut}"
        assert decoder.stats == framing.DecoderStats(frames_ok=len(msgs))


def test_stream_fed_one_byte_at_a_time():
    """Feeding one byte per call gives the same frames as one big feed."""
    stream, msgs = mixed_stream()
    decoder = framing.FrameDecoder()
    frames = [f for i in range(len(stream)) for f in decoder.feed(stream[i : i + 1])]
    assert [f.message for f in frames] == msgs


def decode_with_fault(fault: bytes) -> tuple[list, framing.DecoderStats]:
    """Decode good frame, `fault`, good frame; return the messages and the stats."""
    decoder = framing.FrameDecoder()
    stream = p.encode(p.Stream(100), 1) + fault + p.encode(p.Targets(Q), 3)
    frames = decoder.feed(stream)
    return [f.message for f in frames], decoder.stats


GOOD_PAIR = [p.Stream(100), p.Targets(Q)]


def test_garbage_between_frames_is_counted_and_skipped():
    """Bytes outside frames (with lone sync halves) are counted; frames around them decode."""
    garbage = b"\x00\x5a\xa5hello\xff\xa5"
    msgs, stats = decode_with_fault(garbage)
    assert msgs == GOOD_PAIR
    assert stats.garbage_bytes == len(garbage)
    assert stats.frames_ok == 2 and stats.bad_crc == stats.bad_length == stats.unknown_type == 0


def test_garbage_before_first_frame_and_trailing_half_sync():
    """Leading garbage is skipped; a trailing 0xA5 waits for its 0x5A in the next feed."""
    decoder = framing.FrameDecoder()
    frame = p.encode(p.Ping(), 9)
    assert decoder.feed(b"noise" + frame[:1]) == []
    (got,) = decoder.feed(frame[1:])
    assert got.message == p.Ping() and decoder.stats.garbage_bytes == 5


def test_flipped_crc_byte_is_counted_and_next_frame_decodes():
    """A frame whose CRC byte is flipped is dropped as bad_crc; the next frame decodes."""
    bad = bytearray(p.encode(p.Enable(True), 2))
    bad[-1] ^= 0xFF
    msgs, stats = decode_with_fault(bytes(bad))
    assert msgs == GOOD_PAIR and stats.bad_crc == 1


def test_flipped_payload_byte_is_a_bad_crc():
    """A corrupted payload byte is caught by the CRC, not passed on as a message."""
    bad = bytearray(p.encode(telemetry(), 2))
    bad[40] ^= 0x10
    msgs, stats = decode_with_fault(bytes(bad))
    assert msgs == GOOD_PAIR and stats.bad_crc == 1


def test_unknown_type_is_counted_and_next_frame_decodes():
    """A well-formed frame of a type no message has is dropped as unknown_type."""
    msgs, stats = decode_with_fault(p.encode_frame(0x55, 2, b"abc"))
    assert msgs == GOOD_PAIR and stats.unknown_type == 1


def test_length_not_fitting_type_is_counted_and_next_frame_decodes():
    """An ENABLE with 2 payload bytes and an empty ERROR are dropped as bad_length."""
    for fault in (p.encode_frame(p.MsgType.ENABLE, 2, b"\x01\x02"),
                  p.encode_frame(p.MsgType.ERROR, 2, b"")):
        msgs, stats = decode_with_fault(fault)
        assert msgs == GOOD_PAIR and stats.bad_length == 1


def test_length_over_1024_is_counted_without_waiting():
    """A header claiming len > 1024 is dropped at once as bad_length; the next frame decodes."""
    header = b"\xa5\x5a" + struct.pack("<BBH", p.MsgType.TELEMETRY, 2, 2000)
    msgs, stats = decode_with_fault(header + b"\x00" * 10)
    assert msgs == GOOD_PAIR and stats.bad_length == 1


def test_decode_payload_rejects_unknown_type_and_bad_length():
    """decode_payload raises UnknownTypeError / PayloadLengthError (both ValueError)."""
    with pytest.raises(p.UnknownTypeError, match="0x55"):
        p.decode_payload(0x55, b"")
    with pytest.raises(p.PayloadLengthError, match="129"):
        p.decode_payload(p.MsgType.TELEMETRY, b"\x00" * 128)


@pytest.mark.parametrize(
    "msg, field, allowed",
    [
        (p.Targets(Q[:7]), "Targets.positions_rad", "8 finite"),
        (p.Targets(Q + (0.0,)), "Targets.positions_rad", "8 finite"),
        (p.Targets(Q[:7] + (math.nan,)), "Targets.positions_rad", "8 finite"),
        (p.Targets(Q[:7] + (math.inf,)), "Targets.positions_rad", "8 finite"),
        (p.Targets(Q[:7] + (1e39,)), "Targets.positions_rad", "8 finite"),
        (p.Targets("abcdefgh"), "Targets.positions_rad", "8 finite"),
        (p.Stream(501), "Stream.rate_hz", "0..500 Hz"),
        (p.Stream(-1), "Stream.rate_hz", "0..500 Hz"),
        (p.Stream(2.5), "Stream.rate_hz", "0..500 Hz"),
        (p.Error(1, "caf\u00e9"), "Error.message", "ASCII"),
    ],
)
def test_invalid_messages_raise_naming_field_and_range(msg, field, allowed):
    """Encoding an invalid message raises ValueError naming the field and what it allows."""
    with pytest.raises(ValueError) as info:
        p.encode(msg, 0)
    assert field in str(info.value) and allowed in str(info.value)


def test_targets_accept_any_sequence_of_numbers():
    """Targets built from a list or a numpy array encode like the float tuple."""
    np = pytest.importorskip("numpy")
    expected = p.encode(p.Targets(Q), 5)
    assert p.encode(p.Targets(list(Q)), 5) == expected
    assert p.encode(p.Targets(np.array(Q, dtype=np.float32)), 5) == expected


def test_decoder_keeps_up_with_500_hz_telemetry():
    """Ten seconds of 500 Hz telemetry, in 4 kB reads, decode in well under a second."""
    frames = [p.encode(telemetry(t_us=i), i) for i in range(5000)]
    stream = b"".join(frames)
    decoder = framing.FrameDecoder()
    start = time.perf_counter()
    n = sum(len(decoder.feed(stream[i : i + 4096])) for i in range(0, len(stream), 4096))
    elapsed_s = time.perf_counter() - start
    assert n == 5000 and decoder.stats.frames_missed == 0
    assert elapsed_s < 1.0, f"{elapsed_s:.3f} s to decode 10 s of telemetry"


def test_hardware_layer_imports_neither_torch_nor_pybullet():
    """Importing legrepurpose.hardware.{protocol,link} loads no torch and no pybullet."""
    root = Path(__file__).resolve().parents[3]
    code = (
        "import sys, legrepurpose.hardware.protocol, legrepurpose.hardware.link\n"
        "bad = sorted(m for m in ('torch', 'pybullet') if m in sys.modules)\n"
        "assert not bad, bad\n"
    )
    path = os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])
    result = subprocess.run(
        [sys.executable, "-c", code],
        env=dict(os.environ, PYTHONPATH=path), capture_output=True, text=True, check=False,
    )
    assert result.returncode == 0, result.stderr
