"""Stream decoding of the robot protocol: frames out of a byte stream fed in chunks of any size.

Resynchronises after garbage, bad CRCs, unknown types and wrong lengths, which
it counts (never raises). Numpy- and torch-free, like the codec in `protocol`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import (
    _CRC,
    _HEADER,
    CRC_BYTES,
    HEADER_BYTES,
    MAX_PAYLOAD_BYTES,
    MESSAGE_CLASSES,
    SYNC,
    Message,
    crc16_ccitt_false,
    decode_payload,
    payload_length_ok,
    seq_gap,
)


@dataclass(frozen=True)
class Frame:
    """One good frame taken off the wire."""

    type: int
    """Message type byte."""
    seq: int
    """Sender's sequence number, 0..255."""
    payload: bytes
    """Raw payload bytes."""
    message: Message
    """The payload decoded."""


@dataclass
class DecoderStats:
    """Running counts of what a FrameDecoder saw (mutable: the decoder updates it)."""

    frames_ok: int = 0
    """Frames decoded and returned."""
    bad_crc: int = 0
    """Frames dropped because the CRC did not match."""
    unknown_type: int = 0
    """Frames with a good CRC dropped because their type names no message."""
    bad_length: int = 0
    """Frames dropped for len > 1024 or a payload length that does not fit the type."""
    garbage_bytes: int = 0
    """Bytes skipped while searching for a sync pair (outside frames and inside dropped ones)."""
    frames_missed: int = 0
    """Sequence numbers skipped between consecutive good frames (mod 256 per gap)."""


class FrameDecoder:
    """Turns a byte stream, fed in chunks of any size, into frames.

    A bad CRC or a len over 1024 makes the length untrustworthy, so the
    search for the next sync pair restarts just after the bad frame's sync;
    a frame with a good CRC but an unknown type or a misfitting length is
    skipped whole. Nothing is ever raised for malformed input: it is counted
    in `stats`. Buffered data is at most one unfinished frame (1032 bytes).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._last_seq: int | None = None
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Frame]:
        """Append `data` to the stream; return the frames it completed, in order."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        pos = 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # A trailing 0xA5 may be the first half of the next sync pair.
                end = len(buf) - 1 if len(buf) > pos and buf[-1] == SYNC[0] else len(buf)
                self.stats.garbage_bytes += end - pos
                pos = end
                break
            self.stats.garbage_bytes += start - pos
            pos = start
            advance = self._parse_at(start, frames)
            if advance == 0:
                break  # unfinished frame: wait for more bytes
            pos += advance
        del buf[:pos]
        return frames

    def _parse_at(self, start: int, frames: list[Frame]) -> int:
        """Parse the frame whose sync pair is at `start`; bytes consumed, 0 if unfinished."""
        buf = self._buf
        if len(buf) - start < HEADER_BYTES:
            return 0
        msg_type, seq, length = _HEADER.unpack_from(buf, start + len(SYNC))
        if length > MAX_PAYLOAD_BYTES:
            self.stats.bad_length += 1
            return len(SYNC)
        end = start + HEADER_BYTES + length + CRC_BYTES
        if len(buf) < end:
            return 0
        body = bytes(buf[start + len(SYNC) : end - CRC_BYTES])
        if crc16_ccitt_false(body) != _CRC.unpack_from(buf, end - CRC_BYTES)[0]:
            self.stats.bad_crc += 1
            return len(SYNC)
        payload = body[HEADER_BYTES - len(SYNC) :]
        if msg_type not in MESSAGE_CLASSES:
            self.stats.unknown_type += 1
        elif not payload_length_ok(msg_type, length):
            self.stats.bad_length += 1
        else:
            frames.append(Frame(msg_type, seq, payload, decode_payload(msg_type, payload)))
            self._count_good(seq)
        return end - start

    def _count_good(self, seq: int) -> None:
        """Update frames_ok and frames_missed for a good frame numbered `seq`."""
        if self._last_seq is not None:
            self.stats.frames_missed += seq_gap(self._last_seq, seq)
        self._last_seq = seq
        self.stats.frames_ok += 1
