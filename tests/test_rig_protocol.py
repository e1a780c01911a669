"""The rig's frame format (issue 18, item 1): round trips, resync on garbage, bad CRCs
dropped and counted, another protocol version refused naming both, and a fuzzed parser."""

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_gym.rig import protocol as p

STATE = p.State(7, 123_456, (-1024, 513), 0.25, p.Flag.WATCHDOG | p.Flag.CRC)


FRAME = p.encode_state(2, STATE)


def crc16_bitwise(data):
    """CRC-16/CCITT-FALSE bit by bit, as a firmware without a table computes it."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        crc &= 0xFFFF
    return crc


def test_the_crc_is_ccitt_false():
    assert p.crc16(b"123456789") == 0x29B1  # the catalogue's check value
    for data in (b"", b"\x00", bytes(range(40))):
        assert p.crc16(data) == crc16_bitwise(data)


def test_a_frame_is_laid_out_as_the_table_says():
    frame = p.encode_command(0x1234, 0.5)
    assert frame[:2] == b"\xa5\x5a" and frame[2] == p.VERSION and frame[3] == p.Message.COMMAND
    assert frame[4:6] == b"\x34\x12" and frame[6] == 4 and struct.unpack("<f", frame[7:11]) == (0.5,)
    assert frame[11:] == struct.pack("<H", crc16_bitwise(frame[2:11])) and len(frame) == 13


def test_round_trips():
    parser = p.Parser()
    config = p.Config(period_us=5000, watchdog_us=50_000, torque_limit=0.375, counts_per_rev=(1024, 4096))
    stream = p.encode_state(3, STATE) + p.encode_config(4, config) + p.encode_command(5, -0.125)
    stream += p.encode(p.Message.ZERO, 6) + p.encode(p.Message.PING, 65536 + 7)
    frames = parser.feed(stream)
    assert [f.kind for f in frames] == [p.Message.STATE, p.Message.CONFIG, p.Message.COMMAND, p.Message.ZERO,
                                        p.Message.PING]  # fmt: skip
    assert [f.seq for f in frames] == [3, 4, 5, 6, 7]  # wrapping at 2**16
    assert p.decode_state(frames[0]) == STATE
    assert p.decode_config(frames[1]) == config
    assert p.decode_command(frames[2]) == -0.125
    assert parser.bad_crc == parser.skipped == 0


def test_frames_fed_a_byte_at_a_time_come_out_whole():
    parser = p.Parser()
    stream = p.encode_state(1, STATE) * 3
    frames = [f for byte in stream for f in parser.feed(bytes([byte]))]
    assert [p.decode_state(f) for f in frames] == [STATE] * 3


def test_garbage_is_skipped_and_a_bad_crc_is_counted_and_dropped():
    parser = p.Parser()
    good = p.encode_state(1, STATE)
    bad = bytearray(good)
    bad[10] ^= 0x40  # one bit flipped inside the payload
    long = b"\xa5\x5a\x01\x81\x00\x00\xff"  # a length of 255: no frame
    stream = b"\x00\xa5junk\xa5" + bytes(bad) + long + good
    frames = parser.feed(stream)
    assert [p.decode_state(f) for f in frames] == [STATE]
    assert parser.bad_crc == 1 and parser.skipped > 0 and parser.run == 0


def test_a_frame_inside_a_corrupted_one_is_found():
    inner = p.encode(p.Message.PING, 9)
    outer = bytearray(p.encode(p.Message.STATE, 1, bytes(19)))
    outer[8 : 8 + len(inner)] = inner  # the outer frame's CRC is now wrong
    frames = p.Parser().feed(bytes(outer))
    assert [(f.kind, f.seq) for f in frames] == [(p.Message.PING, 9)]


def test_another_version_is_refused_naming_both():
    frame = p.Parser().feed(p.encode_state(1, STATE, version=2))[0]
    with pytest.raises(p.ProtocolError, match="device speaks protocol version 2, this host version 1"):
        p.decode_state(frame)


def test_a_wrong_type_or_length_is_a_protocol_error():
    ping = p.Parser().feed(p.encode(p.Message.PING, 1))[0]
    with pytest.raises(p.ProtocolError, match="a STATE frame of 19 payload bytes, got type 0x04 with 0"):
        p.decode_state(ping)
    with pytest.raises(ValueError, match="at most 32 bytes"):
        p.encode(p.Message.STATE, 1, bytes(33))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.one_of(st.binary(max_size=40), st.sampled_from([p.START, FRAME])), max_size=30),
    st.integers(1, 17),
)
def test_fuzz_the_parser_never_raises_and_never_returns_a_bad_crc(pieces, chunk):
    """Random bytes, start bytes and good frames mixed, fed in chunks: the parser does not raise,
    every frame it returns has a right CRC, and reading one raises nothing but ProtocolError;
    every good frame comes out once the stream goes on long enough to end a false start."""
    stream = b"".join(pieces) + bytes(p.HEADER.size + p.MAX_PAYLOAD + 2)
    parser = p.Parser()
    frames = [f for i in range(0, len(stream), chunk) for f in parser.feed(stream[i : i + chunk])]
    for f in frames:
        body = bytes([f.version, f.kind]) + struct.pack("<HB", f.seq, len(f.payload)) + f.payload
        assert p.encode(f.kind, f.seq, f.payload, f.version) in stream
        assert crc16_bitwise(body) == p.crc16(body)
        try:
            p.decode_state(f)
        except p.ProtocolError:
            pass
    assert sum(piece == FRAME for piece in pieces) <= len(frames) + parser.bad_crc


def test_a_payload_of_max_payload_bytes_is_a_frame():
    longest = p.encode(p.Message.STATE, 4, bytes(range(p.MAX_PAYLOAD)))
    assert len(longest) == p.HEADER.size + 32 + p.CRC.size
    for pieces in ([longest], [bytes([b]) for b in longest]):  # whole, and a byte at a time
        parser = p.Parser()
        frames = [f for piece in pieces for f in parser.feed(piece)]
        assert [f.payload for f in frames] == [bytes(range(32))] and parser.skipped == 0


@pytest.mark.parametrize("seq", [0x02, 0xFF])  # the false header's length: 2 (a bad CRC) or 255 (too long)
def test_a_false_start_just_before_a_frame_loses_only_its_own_two_bytes(seq):
    """The start bytes, then a frame: the false header is that frame's first five bytes and its
    length byte the frame's sequence number's low byte; the search resumes one byte on, not a
    header's length on, so the frame is found."""
    good = p.encode_state(seq, STATE)
    parser = p.Parser()
    frames = parser.feed(p.START + good)
    assert [(f.seq, p.decode_state(f)) for f in frames] == [(seq, STATE)]
    assert parser.skipped == 2 and parser.bad_crc == (seq <= p.MAX_PAYLOAD)
