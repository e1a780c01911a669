"""Layer 3: the rig's binary protocol: frames, their encoding, and an incremental parser that resyncs.

Every message, either way, is one frame; integers and floats little-endian:

    offset  size  field
    0       2     start bytes 0xA5 0x5A
    2       1     protocol version (`VERSION`)
    3       1     message type ([`Message`][rip_gym.rig.protocol.Message])
    4       2     sequence number, uint16, counting up from 0 and wrapping
    6       1     payload length N, at most `MAX_PAYLOAD`
    7       N     payload (below)
    7+N     2     CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, not reflected, no
                  final XOR) of bytes 2 … 6+N: version, type, sequence, length and payload

Host to device:

- ``COMMAND`` (0x01): torque, float32, N·m. The device saturates it at its torque limit.
- ``CONFIG`` (0x02): period_us uint32 (the host's control period), watchdog_us uint32,
  torque_limit float32 (N·m), then the encoder counts per revolution of the arm and the
  pendulum, uint32 each. A device whose encoders differ refuses it (flag ``REFUSED``).
- ``ZERO`` (0x03): no payload; the encoder counts become 0 where the joints are.
- ``PING`` (0x04): no payload; asks for a reading.

Device to host, one for every valid frame received:

- ``STATE`` (0x81): echo uint16 (the sequence number of the frame it answers),
  device_us uint32 (the device's clock when the counts were sampled, µs, wrapping),
  arm and pendulum counts int32 each, applied torque float32 (N·m), flags uint8
  ([`Flag`][rip_gym.rig.protocol.Flag]).

The header is the same in every version, so that a host reads the version of any device
and refuses another one with a message naming both ([`decode_state`][rip_gym.rig.protocol.decode_state]). A receiver
drops a frame whose CRC is wrong and counts it; bytes that start no frame are skipped.
"""

from __future__ import annotations

import binascii
import enum
import struct
from dataclasses import dataclass

__all__ = [
    "HEADER",
    "MAX_PAYLOAD",
    "START",
    "VERSION",
    "Config",
    "Flag",
    "Frame",
    "Message",
    "Parser",
    "ProtocolError",
    "RigError",
    "State",
    "command_payload",
    "config_payload",
    "crc16",
    "decode_command",
    "decode_config",
    "decode_state",
    "encode",
    "encode_command",
    "encode_config",
    "encode_state",
]

START = b"\xa5\x5a"
VERSION = 1
#: Start bytes, version, type, sequence number and payload length.
HEADER = struct.Struct("<2sBBHB")
CRC = struct.Struct("<H")
#: Longest payload of any frame; a longer length byte starts no frame.
MAX_PAYLOAD = 32


class RigError(OSError):
    """A rig that cannot be used: it does not answer, refuses, or answers what cannot be read.

    An ``OSError``, as a failing serial port's error is, so that the command line reports
    it as one line with exit status 2.
    """


class ProtocolError(RigError):
    """A frame that is valid on the wire but cannot be read: another protocol version,
    an unknown type or a payload of the wrong length."""


class Message(enum.IntEnum):
    """The message types."""

    COMMAND = 0x01
    CONFIG = 0x02
    ZERO = 0x03
    PING = 0x04
    STATE = 0x81


class Flag(enum.IntFlag):
    """The flags of a STATE.

    ``WATCHDOG`` and ``LIMIT`` say what holds now (the torque is held at 0 because of them);
    ``LATE``, ``CRC`` and ``REFUSED`` what happened since the previous STATE.
    """

    WATCHDOG = 0x01  # no COMMAND for watchdog_us: the torque is 0 until the next one
    LIMIT = 0x02  # the arm is beyond the device's limit: a torque driving it further out is 0
    LATE = 0x04  # a COMMAND came more than 1.5 periods after the one before it
    CRC = 0x08  # a frame with a bad CRC was received and dropped
    REFUSED = 0x10  # a CONFIG was refused (encoder counts other than the device's)


@dataclass(frozen=True)
class Frame:
    """A frame whose CRC is right: its header's fields and its payload."""

    version: int
    kind: int
    seq: int
    payload: bytes


@dataclass(frozen=True)
class State:
    """The payload of a STATE: what the device measured and applied."""

    echo: int
    device_us: int
    counts: tuple[int, int]
    torque: float
    flags: Flag


@dataclass(frozen=True)
class Config:
    """The payload of a CONFIG."""

    period_us: int
    watchdog_us: int
    torque_limit: float
    counts_per_rev: tuple[int, int]


_PAYLOADS = {
    Message.COMMAND: struct.Struct("<f"),
    Message.CONFIG: struct.Struct("<IIfII"),
    Message.ZERO: struct.Struct("<"),
    Message.PING: struct.Struct("<"),
    Message.STATE: struct.Struct("<HIiifB"),
}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of `data` (check value 0x29B1 for ``b"123456789"``).

    ``binascii.crc_hqx`` is this CRC (polynomial 0x1021, not reflected) from the initial
    value given, in C: a frame costs a microsecond rather than the 30 of a Python loop.
    """
    return binascii.crc_hqx(data, 0xFFFF)


def encode(kind: int, seq: int, payload: bytes = b"", version: int = VERSION) -> bytes:
    """One frame of message type `kind` with sequence number `seq` (taken modulo 2¹⁶).

    Raises
    ------
    ValueError
        If the payload is longer than `MAX_PAYLOAD` bytes.
    """
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"a payload has at most {MAX_PAYLOAD} bytes, got {len(payload)}")
    body = HEADER.pack(START, version, kind, seq & 0xFFFF, len(payload))[2:] + payload
    return START + body + CRC.pack(crc16(body))


def command_payload(torque: float) -> bytes:
    """The payload of a COMMAND of `torque` (N·m)."""
    return _PAYLOADS[Message.COMMAND].pack(torque)


def config_payload(config: Config) -> bytes:
    """The payload of a CONFIG."""
    c = config
    return _PAYLOADS[Message.CONFIG].pack(c.period_us, c.watchdog_us, c.torque_limit, *c.counts_per_rev)


def encode_command(seq: int, torque: float) -> bytes:
    """A COMMAND frame of `torque` (N·m)."""
    return encode(Message.COMMAND, seq, command_payload(torque))


def encode_config(seq: int, config: Config) -> bytes:
    """A CONFIG frame."""
    return encode(Message.CONFIG, seq, config_payload(config))


def encode_state(seq: int, state: State, version: int = VERSION) -> bytes:
    """A STATE frame (what a device sends); `version` other than `VERSION` is for tests."""
    s = state
    fields = (s.echo, s.device_us & 0xFFFFFFFF, *s.counts, s.torque, int(s.flags))
    payload = _PAYLOADS[Message.STATE].pack(*fields)
    return encode(Message.STATE, seq, payload, version)


def _unpack(frame: Frame, kind: Message) -> tuple:
    """The payload's fields of a frame expected to be of type `kind`, or a ProtocolError."""
    if frame.version != VERSION:
        raise ProtocolError(
            f"the device speaks protocol version {frame.version}, this host version {VERSION}: "
            "update the firmware or rip-gym so that they match"
        )
    layout = _PAYLOADS[kind]
    if frame.kind != kind or len(frame.payload) != layout.size:
        raise ProtocolError(
            f"expected a {kind.name} frame of {layout.size} payload bytes, got type 0x{frame.kind:02x} "
            f"with {len(frame.payload)}"
        )
    return layout.unpack(frame.payload)


def decode_state(frame: Frame) -> State:
    """The STATE a frame holds.

    Raises
    ------
    ProtocolError
        For another protocol version (naming both), another type or payload length.
    """
    echo, device_us, c1, c2, torque, flags = _unpack(frame, Message.STATE)
    return State(echo, device_us, (c1, c2), torque, Flag(flags & 0xFF))


def decode_config(frame: Frame) -> Config:
    """The CONFIG a frame holds (raises [`ProtocolError`][rip_gym.rig.protocol.ProtocolError] as [`decode_state`][rip_gym.rig.protocol.decode_state] does)."""
    period_us, watchdog_us, torque_limit, n1, n2 = _unpack(frame, Message.CONFIG)
    return Config(period_us, watchdog_us, torque_limit, (n1, n2))


def decode_command(frame: Frame) -> float:
    """The torque (N·m) of a COMMAND frame (raises [`ProtocolError`][rip_gym.rig.protocol.ProtocolError] as [`decode_state`][rip_gym.rig.protocol.decode_state] does)."""
    return _unpack(frame, Message.COMMAND)[0]


class Parser:
    """Frames out of a byte stream fed in pieces of any size; garbage is skipped, bad CRCs dropped.

    [`feed`][rip_gym.rig.protocol.Parser.feed] never raises: a byte that starts no frame (no start bytes, or a length
    beyond `MAX_PAYLOAD`) is skipped and counted in `skipped`; a complete frame
    whose CRC is wrong is dropped, counted in `bad_crc`, and the search resumes one
    byte after its start, so that a frame hidden inside a corrupted one is still found.

    Attributes
    ----------
    bad_crc : int
        Frames dropped for their CRC.
    skipped : int
        Bytes skipped while looking for a start.
    run : int
        Bytes skipped since the last good frame (a receiver may give up on a stream of garbage).
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.bad_crc = self.skipped = self.run = 0

    def feed(self, data: bytes) -> list[Frame]:
        """The frames completed by `data`, in order."""
        self._buffer += data
        frames = []
        while True:
            frame = self._next()
            if frame is None:
                return frames
            frames.append(frame)

    def _skip(self, n: int) -> None:
        del self._buffer[:n]
        self.skipped += n
        self.run += n

    def _next(self) -> Frame | None:
        """The next good frame in the buffer, or None when more bytes are needed."""
        buf = self._buffer
        while True:
            start = buf.find(START)
            if start < 0:  # keep a last byte that may be the first start byte
                self._skip(len(buf) - 1 if buf.endswith(START[:1]) else len(buf))
                return None
            self._skip(start)
            if len(buf) < HEADER.size:
                return None
            _, version, kind, seq, length = HEADER.unpack_from(buf)
            if length > MAX_PAYLOAD:
                self._skip(1)
                continue
            end = HEADER.size + length
            if len(buf) < end + CRC.size:
                return None
            if crc16(bytes(buf[2:end])) == CRC.unpack_from(buf, end)[0]:
                frame = Frame(version, kind, seq, bytes(buf[HEADER.size : end]))
                del buf[: end + CRC.size]
                self.run = 0
                return frame
            self.bad_crc += 1
            self._skip(1)
