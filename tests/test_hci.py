"""Tests of the MicroScribe HCI protocol (tracker.hci): layout, encoders, parser, config replies."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tracker.framing import Frames
from tracker.hci import (
    BEGIN_REPLY,
    AnalogSelect,
    AngleSelect,
    ConfigCommand,
    HciParser,
    MaxFields,
    angle_count,
    command_byte,
    config_reply_length,
    controller_count,
    decode_ext_physical_params,
    decode_max_fields,
    decode_physical_params,
    decode_report_motion,
    decode_string_reply,
    encode_ext_physical_params,
    encode_max_fields,
    encode_packet,
    encode_packets,
    encode_physical_params,
    encode_report_motion,
    encode_string_reply,
    has_timestamp,
    packet_length,
)

SETTINGS = settings(deadline=None, max_examples=150)
NORMAL_CMDS = [c for c in range(0x80, 0x100) if not c & 0x40]


# --- independent reference: the manual's layout, byte by byte -------------------------------
def ref_fields(cmd: int) -> tuple[bool, int, int]:
    """(timestamp?, controllers, angles) straight from the manual's bit table."""
    ctrl = {0b00: 0, 0b01: 2, 0b10: 4, 0b11: 8}[(cmd >> 2) & 3]
    ang = {0b00: 0, 0b01: 5, 0b11: 6, 0b10: 7}[cmd & 3]
    return bool(cmd & 0x20), ctrl, ang


def ref_length(cmd: int) -> int:
    ts, ctrl, ang = ref_fields(cmd)
    return 2 + 2 * ts + (ctrl + 1 if ctrl else 0) + 2 * ang


def ref_decode(pkt: bytes) -> tuple:
    """(buttons, timestamp or -1, controllers, angles) of one packet."""
    h = pkt[0]
    ts, nc, na = ref_fields(h)
    i = 2
    t = -1
    if ts:
        t = pkt[2] * 128 + pkt[3]
        i = 4
    ctrl: list[int] = []
    if nc:
        extra = pkt[i + nc]
        ctrl = [pkt[i + j] * 2 + ((extra >> (6 - j)) & 1 if j < 7 else 0) for j in range(nc)]
        i += nc + 1
    ang = [pkt[i + 2 * j] * 128 + pkt[i + 2 * j + 1] for j in range(na)]
    return pkt[1], t, tuple(ctrl), tuple(ang)


def ref_parse(data: bytes, expect: set[int] | None, final: bool) -> dict:
    """Byte-at-a-time state machine of the parser's rules."""
    n = len(data)
    frames, in_pkt = [], [False] * n
    cut = unexpected = 0
    cur = None  # (start, length) of the packet being collected
    for i, x in enumerate(data):
        if x & 0x80:
            if cur is not None:
                cut += 1
            cur = None
            if not x & 0x40 and (expect is None or x in expect):
                cur = (i, ref_length(x))
            else:
                unexpected += 1
        elif cur is not None and i - cur[0] + 1 == cur[1]:
            pkt = data[cur[0] : i + 1]
            frames.append((cur[0], *ref_decode(pkt)))
            for q in range(cur[0], i + 1):
                in_pkt[q] = True
            cur = None
    resolved = n
    if cur is not None:
        if final:
            cut += 1
        else:
            resolved = cur[0]
    runs = sum(1 for q in range(resolved) if not in_pkt[q] and (q == 0 or in_pkt[q - 1]))
    return {
        "frames": frames,
        "cut_short": cut,
        "unexpected_header": unexpected,
        "bytes_discarded": resolved - sum(in_pkt[:resolved]),
        "resyncs": runs,
        "buffered": n - resolved,
    }


# --- helpers -------------------------------------------------------------------------------
def feed_split(
    parser: HciParser, data: bytes, cuts: list[int], flush: bool
) -> tuple[Frames, np.ndarray]:
    bounds = [0, *sorted(set(cuts)), len(data)]
    batches, ctrls = [], []
    for a, b in itertools.pairwise(bounds):
        batches.append(parser.feed(data[a:b]))
        ctrls.append(parser.last_controllers)
    if flush:
        batches.append(parser.flush())
        ctrls.append(parser.last_controllers)
    return Frames.concat(batches, parser.n_joints), np.concatenate(ctrls)


def as_tuples(fr: Frames, ctrl: np.ndarray) -> list[tuple]:
    out = []
    for i in range(len(fr)):
        c, a = ctrl[i], fr.counts[i]
        out.append(
            (
                int(fr.offset[i]),
                int(fr.buttons[i]),
                int(fr.device_ticks[i]),
                tuple(int(v) for v in c[c >= 0]),
                tuple(int(v) for v in a[a >= 0]),
            )
        )
    return out


def check_consistent(parser: HciParser, fr: Frames, ctrl: np.ndarray, data: bytes) -> None:
    s = parser.stats
    assert s.bytes_in == len(data)
    assert s.frames_ok == len(fr) == len(ctrl)
    framed, prev_end = 0, 0
    for off, *fields in as_tuples(fr, ctrl):
        length = packet_length(data[off])
        assert off >= prev_end
        assert ref_decode(data[off : off + length]) == tuple(fields)
        prev_end = off + length
        framed += length
    assert s.bytes_in == s.bytes_discarded + framed + parser.buffered
    assert s.frames_bad == s.extra["cut_short"] + s.extra["unexpected_header"]
    assert s.frames_lost == 0
    assert (fr.seq == -1).all()
    assert min(s.as_dict().values()) >= 0


cuts_st = st.lists(st.integers(0, 5000), max_size=12)


@st.composite
def packet(draw, cmd: int | None = None) -> bytes:
    c = draw(st.sampled_from(NORMAL_CMDS)) if cmd is None else cmd
    ts, nc, na = ref_fields(c)
    return encode_packet(
        c,
        buttons=draw(st.integers(0, 127)),
        timestamp=draw(st.integers(0, 16383)) if ts else None,
        controllers=draw(st.lists(st.integers(0, 255), min_size=nc, max_size=nc)),
        angles=draw(st.lists(st.integers(0, 16383), min_size=na, max_size=na)),
    )


@st.composite
def mixed_stream(draw, cmds: list[int] | None) -> bytes:
    """Packets, garbage, truncated packets and marker-heavy garbage, back to back."""
    pk = packet() if cmds is None else st.sampled_from(cmds).flatmap(packet)
    item = st.one_of(
        pk,
        pk,
        st.binary(max_size=20),
        pk.flatmap(lambda p: st.integers(1, len(p) - 1).map(lambda k: p[:k])),
        st.lists(st.sampled_from([0xA3, 0xA1, 0xC0, 0xFF, 0x80, 0x00, 0x7F]), max_size=6).map(
            bytes
        ),
    )
    return b"".join(draw(st.lists(item, max_size=12)))


# --- command byte --------------------------------------------------------------------------
def test_field_counts_match_manual_table() -> None:
    for c in NORMAL_CMDS:
        ts, nc, na = ref_fields(c)
        assert has_timestamp(c) == ts
        assert controller_count(c) == nc
        assert angle_count(c) == na
        assert packet_length(c) == ref_length(c)
        assert packet_length(c & 0x7F) == packet_length(c)  # bit 7 is ignored


def test_manual_examples() -> None:
    # 0xA2: timestamped report of angles 0-6
    assert (has_timestamp(0xA2), controller_count(0xA2), angle_count(0xA2)) == (True, 0, 7)
    assert packet_length(0xA2) == 1 + 1 + 2 + 14
    # 0x0F: angles 0-5 and all 8 controllers, no timestamp
    assert (has_timestamp(0x0F), controller_count(0x0F), angle_count(0x0F)) == (False, 8, 6)
    assert packet_length(0x0F) == 1 + 1 + 8 + 1 + 12
    assert command_byte(7) == 0xA2
    assert command_byte(6, 8, timestamp=False) == 0x0F | 0x80
    assert AngleSelect.ANGLES_0_6 == 0b10
    assert AnalogSelect.CTRL_0_7 == 0b1100


def test_command_byte_validation() -> None:
    for fn in (packet_length, angle_count, controller_count):
        with pytest.raises(ValueError, match="configuration bit"):
            fn(0xC0)
        with pytest.raises(ValueError, match="cmd"):
            fn(256)
    with pytest.raises(ValueError, match="n_angles"):
        command_byte(4)
    with pytest.raises(ValueError, match="n_controllers"):
        command_byte(6, 3)


def test_hand_built_packet_a1() -> None:
    """Command 0xA1: header, buttons, timestamp, angles 0-4, built by hand from the manual."""
    pkt = bytes(
        [
            0xA1,  # header: command | 0x80
            0x05,  # buttons
            0x24, 0x34,  # timestamp 0x1234 = 36 * 128 + 52
            0x00, 0x00,  # angle 0 = 0
            0x00, 0x01,  # angle 1 = 1
            0x00, 0x7F,  # angle 2 = 127
            0x01, 0x00,  # angle 3 = 128
            0x7F, 0x7F,  # angle 4 = 16383
        ]
    )  # fmt: skip
    assert packet_length(0xA1) == len(pkt)
    parser = HciParser(expect=0x21)  # bit 7 is ignored
    fr = parser.feed(pkt)
    assert len(fr) == 1
    assert fr.counts.tolist() == [[0, 1, 127, 128, 16383]]
    assert fr.device_ticks.tolist() == [0x1234]
    assert fr.buttons.tolist() == [5]
    assert fr.seq.tolist() == [-1]
    assert fr.offset.tolist() == [0]
    assert parser.last_controllers.tolist() == [[-1] * 8]
    assert encode_packet(0xA1, buttons=5, timestamp=0x1234, angles=[0, 1, 127, 128, 16383]) == pkt


def test_hand_built_packet_with_controllers() -> None:
    """Command 0x8D (controllers 0-7, angles 0-4): the extra byte holds LSBs of 0-6."""
    ctrl = [0x81, 0x02, 0xFF, 0x00, 0x01, 0x7E, 0x03, 0xFE]  # controller 7 is even: LSB unsent
    extra = 0b1010101  # LSBs of controllers 0..6, controller 0 leftmost
    pkt = bytes([0x8D, 0x00, *(v >> 1 for v in ctrl), extra, *([0x00, 0x02] * 5)])
    assert len(pkt) == packet_length(0x8D) == 2 + 9 + 10
    assert encode_packet(0x0D, controllers=ctrl, angles=[2] * 5) == pkt
    parser = HciParser(0x8D)
    fr = parser.feed(pkt)
    assert fr.counts.tolist() == [[2] * 5]
    assert fr.device_ticks.tolist() == [-1]
    assert parser.last_controllers.tolist() == [ctrl]
    # controller 7's LSB is not transmitted
    odd = encode_packet(0x8D, controllers=[0] * 7 + [0xFF], angles=[0] * 5)
    assert parser.feed(odd) is not None
    assert parser.last_controllers[0, 7] == 0xFE


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"cmd": 0xA1, "timestamp": 0, "angles": [0] * 4}, "angles"),
        ({"cmd": 0xA1, "timestamp": 0, "angles": [0, 0, 0, 0, 16384]}, r"angles\[4\]"),
        ({"cmd": 0xA1, "angles": [0] * 5}, "timestamp is required"),
        ({"cmd": 0x81, "timestamp": 0, "angles": [0] * 5}, "no timestamp bit"),
        ({"cmd": 0xA1, "timestamp": 16384, "angles": [0] * 5}, "timestamp"),
        ({"cmd": 0x81, "buttons": 128, "angles": [0] * 5}, "buttons"),
        ({"cmd": 0x85, "angles": [0] * 5}, "controllers"),
        ({"cmd": 0x85, "angles": [0] * 5, "controllers": [0, 256]}, r"controllers\[1\]"),
        ({"cmd": 0xC0}, "configuration bit"),
        ({"cmd": -1}, "cmd"),
    ],
)
def test_encode_packet_rejects_bad_fields(kwargs: dict, field: str) -> None:
    cmd = kwargs.pop("cmd")
    with pytest.raises(ValueError, match=field):
        encode_packet(cmd, **kwargs)


def test_encode_packets_rejects_bad_arrays() -> None:
    z5 = np.zeros((2, 5), dtype=int)
    with pytest.raises(ValueError, match="angles has shape"):
        encode_packets(0xA1, np.zeros(2, dtype=int), np.zeros((2, 6), dtype=int))
    bad = z5.copy()
    bad[1, 2] = 1 << 14
    with pytest.raises(ValueError, match=r"angles\[\(1, 2\)\]"):
        encode_packets(0xA1, np.zeros(2, dtype=int), bad)
    with pytest.raises(ValueError, match="timestamps are required"):
        encode_packets(0xA1, None, z5)
    with pytest.raises(ValueError, match="timestamps given"):
        encode_packets(0x81, np.zeros(2, dtype=int), z5)
    with pytest.raises(ValueError, match=r"timestamps\[0\]"):
        encode_packets(0xA1, np.array([-1, 0]), z5)
    with pytest.raises(ValueError, match="buttons"):
        encode_packets(0x81, None, z5, np.array([0, 200]))
    with pytest.raises(ValueError, match="controllers has shape"):
        encode_packets(0x85, None, z5, controllers=np.zeros((2, 3), dtype=int))
    with pytest.raises(ValueError, match="must hold integers"):
        encode_packets(0x81, None, z5.astype(float))


@st.composite
def packet_arrays(draw, cmd: int | None = None, max_n: int = 25):
    c = draw(st.sampled_from(NORMAL_CMDS)) if cmd is None else cmd
    ts, nc, na = ref_fields(c)
    n = draw(st.integers(0, max_n))
    t = draw(hnp.arrays(np.int64, n, elements=st.integers(0, 16383))) if ts else None
    ang = draw(hnp.arrays(np.int64, (n, na), elements=st.integers(0, 16383)))
    but = draw(hnp.arrays(np.int64, n, elements=st.integers(0, 127)))
    ctrl = draw(hnp.arrays(np.int64, (n, nc), elements=st.integers(0, 255))) if nc else None
    return c, t, ang, but, ctrl


@SETTINGS
@given(packet_arrays())
def test_encode_packets_matches_encode_packet(arrs) -> None:
    c, t, ang, but, ctrl = arrs
    n = len(ang)
    expect = b"".join(
        encode_packet(
            c,
            buttons=int(but[i]),
            timestamp=None if t is None else int(t[i]),
            angles=ang[i].tolist(),
            controllers=[] if ctrl is None else ctrl[i].tolist(),
        )
        for i in range(n)
    )
    assert encode_packets(c, t, ang, but, controllers=ctrl) == expect


# --- parser --------------------------------------------------------------------------------
@SETTINGS
@given(arrs=packet_arrays(), cuts=cuts_st, expect_any=st.booleans())
def test_round_trip(arrs, cuts: list[int], expect_any: bool) -> None:
    c, t, ang, but, ctrl = arrs
    n, k = ang.shape
    data = encode_packets(c, t, ang, but, controllers=ctrl)
    parser = HciParser(None if expect_any else c)
    fr, got_ctrl = feed_split(parser, data, cuts, flush=False)
    assert len(fr) == n
    assert parser.n_joints == (7 if expect_any else k)
    np.testing.assert_array_equal(fr.counts[:, :k], ang)
    assert (fr.counts[:, k:] == -1).all()
    np.testing.assert_array_equal(fr.device_ticks, -np.ones(n) if t is None else t)
    np.testing.assert_array_equal(fr.buttons, but)
    np.testing.assert_array_equal(fr.offset, np.arange(n) * packet_length(c))
    nc = controller_count(c)
    if nc:
        sent = ctrl.copy()
        if nc == 8:
            sent[:, 7] &= 0xFE  # controller 7's LSB is not transmitted
        np.testing.assert_array_equal(got_ctrl[:, :nc], sent)
    assert (got_ctrl[:, nc:] == -1).all()
    s = parser.stats
    assert (s.frames_ok, s.frames_bad, s.bytes_discarded, s.resyncs) == (n, 0, 0, 0)
    assert parser.buffered == 0


@SETTINGS
@given(
    data=st.binary(max_size=400),
    cuts=cuts_st,
    expect=st.sampled_from([None, 0xA3, (0x81, 0x2F)]),
)
def test_arbitrary_bytes_never_raise(data: bytes, cuts: list[int], expect) -> None:
    parser = HciParser(expect)
    fr, ctrl = feed_split(parser, data, cuts, flush=False)
    check_consistent(parser, fr, ctrl, data)
    fr2 = parser.flush()
    assert len(fr2) == 0
    assert parser.buffered == 0
    check_consistent(parser, fr, ctrl, data)


@SETTINGS
@given(data=st.data(), expect=st.sampled_from([None, [0xA3], [0xA1, 0x8F]]), final=st.booleans())
def test_matches_reference(data, expect, final: bool) -> None:
    stream = data.draw(mixed_stream(expect))
    parser = HciParser(expect)
    fr, ctrl = feed_split(parser, stream, data.draw(cuts_st), flush=final)
    ref = ref_parse(stream, None if expect is None else set(expect), final)
    assert as_tuples(fr, ctrl) == ref["frames"]
    s = parser.stats
    assert s.extra == {"cut_short": ref["cut_short"], "unexpected_header": ref["unexpected_header"]}
    assert s.frames_bad == ref["cut_short"] + ref["unexpected_header"]
    assert s.bytes_discarded == ref["bytes_discarded"]
    assert s.resyncs == ref["resyncs"]
    assert parser.buffered == ref["buffered"]
    check_consistent(parser, fr, ctrl, stream)


@SETTINGS
@given(data=st.data(), expect=st.sampled_from([None, [0xA3]]), final=st.booleans())
def test_split_invariance(data, expect, final: bool) -> None:
    stream = data.draw(mixed_stream(expect))
    one = HciParser(expect)
    fr1, c1 = feed_split(one, stream, [], flush=final)
    for cuts in (data.draw(cuts_st), list(range(len(stream)))):
        other = HciParser(expect)
        fr2, c2 = feed_split(other, stream, cuts, flush=final)
        for name in ("counts", "device_ticks", "seq", "buttons", "offset"):
            np.testing.assert_array_equal(getattr(fr2, name), getattr(fr1, name))
        np.testing.assert_array_equal(c2, c1)
        assert other.stats == one.stats
        assert other.buffered == one.buffered


@SETTINGS
@given(data=st.data(), cmd=st.sampled_from([0xA3, 0xA2, 0x8F, 0x85, 0xA0, 0x81, 0xBE]))
def test_corruption_property(data, cmd: int) -> None:
    """Detectable damage: every intact packet comes back exactly, damaged ones are counted.

    HCI has no checksum and no length field, so this is the strongest property it permits.
    A data-bit flip that keeps the MSB clear gives a well-formed packet with a wrong value; an
    extra or missing MSB-clear byte inside a packet shifts its fields, and the packet still
    completes at its nominal length; an inserted byte equal to an expected header starts a
    plausible packet. No parser can tell any of these from good data. What a parser *can* see is
    the marker bit: a marker byte that is not an expected header, and a packet that has fewer
    than ``packet_length - 1`` bytes before the next marker. So the corruption model is
    (a) insertion, anywhere, of MSB-set bytes that are not the expected header, and
    (b) truncation of a packet (a non-empty suffix of its data bytes deleted, never the header).
    Under it every intact packet must be recovered exactly, nothing else returned, each damaged
    packet counted once as cut short, and each inserted byte once as an unexpected header.
    """
    length = packet_length(cmd)
    intruders = st.sampled_from([h for h in range(0x80, 0x100) if h != cmd])
    k = data.draw(st.integers(2, 15))
    pkts = [data.draw(packet(cmd)) for _ in range(k)]
    damaged = data.draw(st.sets(st.integers(0, k - 2)))
    pieces: list[bytes] = []
    n_inserted = 0
    expect = []
    pos = 0
    for i, pkt in enumerate(pkts):
        between = bytes(data.draw(st.lists(intruders, max_size=2)))
        n_inserted += len(between)
        pos += len(between)
        pieces.append(between)
        if i in damaged:
            kind = data.draw(st.sampled_from(["truncate", "insert", "both"]))
            body = pkt
            if kind != "insert":
                body = pkt[: data.draw(st.integers(1, length - 1))]
            if kind != "truncate":
                limit = length - 1 if kind == "insert" else len(body)
                cuts = sorted(data.draw(st.lists(st.integers(1, limit), min_size=1, max_size=3)))
                parts, prev = [], 0
                for c in cuts:
                    parts += [body[prev:c], bytes([data.draw(intruders)])]
                    n_inserted += 1
                    prev = c
                body = b"".join([*parts, body[prev:]])
            pieces.append(body)
            pos += len(body)
        else:
            expect.append((pos, *ref_decode(pkt)))
            pieces.append(pkt)
            pos += len(pkt)
    stream = b"".join(pieces)
    parser = HciParser(cmd)
    fr, ctrl = feed_split(parser, stream, data.draw(cuts_st), flush=True)
    assert as_tuples(fr, ctrl) == expect
    s = parser.stats
    assert s.extra["cut_short"] == len(damaged)
    assert s.extra["unexpected_header"] == n_inserted
    assert s.frames_bad == len(damaged) + n_inserted
    check_consistent(parser, fr, ctrl, stream)


@SETTINGS
@given(garbage=st.binary(max_size=200), arrs=packet_arrays(cmd=0xA3, max_n=5), cuts=cuts_st)
def test_resync_within_one_packet_after_garbage(garbage: bytes, arrs, cuts: list[int]) -> None:
    """After a garbage burst the first real packet is found (its header cuts any fake packet the
    garbage began). Garbage can itself hold an expected header with enough data bytes, which
    HCI cannot tell from a real packet; such frames lie inside the garbage."""
    c, t, ang, but, _ = arrs
    n = len(ang)
    data = garbage + encode_packets(c, t, ang, but)
    parser = HciParser(c)
    fr, _ = feed_split(parser, data, cuts, flush=False)
    real = fr.offset >= len(garbage)
    assert (fr.offset[~real] + packet_length(c) <= len(garbage)).all()
    np.testing.assert_array_equal(fr.offset[real], len(garbage) + 16 * np.arange(n))
    np.testing.assert_array_equal(fr.counts[real], ang)
    np.testing.assert_array_equal(fr.device_ticks[real], t)
    np.testing.assert_array_equal(fr.buttons[real], but)


def test_packet_is_emitted_without_waiting_for_next_header() -> None:
    pkt = encode_packet(0xA3, timestamp=1, angles=[1, 2, 3, 4, 5, 6])
    parser = HciParser(0xA3)
    assert len(parser.feed(pkt[:-1])) == 0
    assert parser.buffered == len(pkt) - 1
    assert len(parser.feed(pkt[-1:])) == 1
    assert parser.buffered == 0
    # trailing MSB-clear bytes are discarded, one run
    assert len(parser.feed(b"\x01\x02\x03")) == 0
    assert len(parser.feed(b"\x04" + pkt)) == 1
    s = parser.stats
    assert (s.bytes_discarded, s.resyncs, s.frames_bad) == (4, 1, 0)


def test_marker_cuts_packet_short_and_flush() -> None:
    pkt = encode_packet(0xA3, timestamp=1, angles=[1, 2, 3, 4, 5, 6])
    parser = HciParser(0xA3)
    fr = parser.feed(pkt[:5] + pkt)
    assert fr.offset.tolist() == [5]
    assert parser.stats.extra["cut_short"] == 1
    parser.feed(pkt[:7])
    assert parser.stats.frames_bad == 1
    parser.flush()
    assert parser.stats.extra["cut_short"] == 2
    assert parser.stats.bytes_discarded == 12
    assert parser.buffered == 0


def test_unexpected_and_config_headers_are_skipped() -> None:
    a3 = encode_packet(0xA3, timestamp=1, angles=[1, 2, 3, 4, 5, 6])
    a1 = encode_packet(0xA1, timestamp=2, angles=[1, 2, 3, 4, 5])
    stream = a1 + b"\xc0\x24" + a3
    parser = HciParser(0xA3)
    fr = parser.feed(stream)
    assert fr.offset.tolist() == [len(a1) + 2]
    assert parser.stats.extra["unexpected_header"] == 2
    assert parser.stats.resyncs == 1
    # expect=None accepts any normal header, never a configuration one
    anyp = HciParser()
    fr = anyp.feed(stream)
    assert fr.offset.tolist() == [0, len(a1) + 2]
    assert anyp.stats.extra["unexpected_header"] == 1
    assert fr.counts[0].tolist() == [1, 2, 3, 4, 5, -1, -1]


def test_several_expected_commands_pad_with_minus_one() -> None:
    a3 = encode_packet(0xA3, timestamp=1, angles=[1, 2, 3, 4, 5, 6])
    a1 = encode_packet(0x81, angles=[7, 8, 9, 10, 11])
    parser = HciParser([0xA3, 0x01])
    assert parser.n_joints == 6
    assert parser.expect == frozenset({0xA3, 0x81})
    fr = parser.feed(a1 + a3 + a1)
    assert fr.counts.tolist() == [[7, 8, 9, 10, 11, -1], [1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, -1]]
    assert fr.device_ticks.tolist() == [-1, 1, -1]


def test_expect_validation() -> None:
    with pytest.raises(ValueError, match="configuration bit"):
        HciParser(0xC0)
    with pytest.raises(ValueError, match="empty"):
        HciParser([])
    with pytest.raises(ValueError, match="cmd"):
        HciParser(300)


# --- configuration replies -----------------------------------------------------------------
def test_physical_params_round_trip_manual_values() -> None:
    alpha = [0.0, -90.0, 89.94, 0.12, -89.9, 90.0]
    a = [0.0, 0.0, 8.5, 0.001, 0.0, 0.0]
    d = [8.25, -0.016, 0.0, 9.0, 0.0, 1.5]
    reply = encode_physical_params(alpha, a, d)
    assert len(reply) == config_reply_length(ConfigCommand.GET_PHYSICAL_PARAMS) == 38
    assert reply[:2] == b"\xc0\x24"
    assert reply[2:4] == b"\x00\x00"
    assert reply[4:6] == (-16384).to_bytes(2, "big", signed=True)  # -90 degrees
    ga, gaa, gd = decode_physical_params(reply)
    for got, want in zip(ga, alpha, strict=True):
        assert abs(got - want) <= 0.5 * 180 / 32768 + 1e-12
    for got, want in zip(gaa + gd, a + d, strict=True):
        assert abs(got - want) <= 0.0005 + 1e-12


finite = st.floats(allow_nan=False, allow_infinity=False)


@SETTINGS
@given(
    alpha=st.lists(finite.filter(lambda x: abs(x) < 1e6), min_size=6, max_size=6),
    lengths=st.lists(st.floats(-32.767, 32.767), min_size=12, max_size=12),
)
def test_physical_params_round_trip(alpha: list[float], lengths: list[float]) -> None:
    a, d = lengths[:6], lengths[6:]
    ga, gaa, gd = decode_physical_params(encode_physical_params(alpha, a, d))
    for got, want in zip(ga, alpha, strict=True):
        diff = (got - want + 180.0) % 360.0 - 180.0  # angles are circular
        assert abs(diff) <= 0.5 * 180 / 32768 + 1e-9
        assert -180.0 <= got < 180.0
    for got, want in zip(gaa + gd, a + d, strict=True):
        assert abs(got - want) <= 0.0005 + 1e-12


def test_physical_params_rejects() -> None:
    good = encode_physical_params([0.0] * 6, [0.0] * 6, [0.0] * 6)
    with pytest.raises(ValueError, match="a_in"):
        encode_physical_params([0.0] * 6, [0.0] * 5 + [40.0], [0.0] * 6)
    with pytest.raises(ValueError, match="d_in"):
        encode_physical_params([0.0] * 6, [0.0] * 6, [0.0] * 5)
    with pytest.raises(ValueError, match="alpha_deg"):
        encode_physical_params([math.nan] * 6, [0.0] * 6, [0.0] * 6)
    with pytest.raises(ValueError, match="expected echo 0xC0"):
        decode_physical_params(b"\xc6" + good[1:])
    with pytest.raises(ValueError, match="count byte"):
        decode_physical_params(good[:1] + b"\x20" + good[2:])
    with pytest.raises(ValueError, match="37 bytes"):
        decode_physical_params(good[:-1])
    with pytest.raises(ValueError, match="empty"):
        decode_physical_params(b"")


def test_ext_physical_params() -> None:
    reply = encode_ext_physical_params(-0.5)
    assert reply[:2] == b"\xd3\x02"
    assert len(reply) == config_reply_length(0xD3)
    assert abs(decode_ext_physical_params(reply) + 0.5) <= 0.5 * 180 / 32768
    with pytest.raises(ValueError, match="echo 0xD3"):
        decode_ext_physical_params(b"\xc0" + reply[1:])
    with pytest.raises(ValueError, match="count byte"):
        decode_ext_physical_params(b"\xd3\x03" + reply[2:])
    with pytest.raises(ValueError, match="beta_deg"):
        encode_ext_physical_params(math.inf)


@SETTINGS
@given(
    angles=st.lists(st.integers(0, 0xFFFF), min_size=6, max_size=6),
    buttons=st.integers(0, 255),
    timestamp=st.integers(0, 0xFFFF),
    controllers=st.lists(st.integers(0, 255), min_size=8, max_size=8),
    ad_extra=st.integers(0, 255),
)
def test_max_fields_round_trip(angles, buttons, timestamp, controllers, ad_extra) -> None:
    reply = encode_max_fields(
        angles, buttons=buttons, timestamp=timestamp, controllers=controllers, ad_extra=ad_extra
    )
    assert len(reply) == 25 == config_reply_length(0xC6)
    assert reply[0] == 0xC6
    got = decode_max_fields(reply)
    assert got == MaxFields(tuple(angles), buttons, timestamp, tuple(controllers), ad_extra)
    assert got.pulses_per_rev == tuple(a + 1 for a in angles)


def test_max_fields_layout_and_rejects() -> None:
    reply = encode_max_fields([0x3FFF] * 6)
    assert reply == bytes([0xC6, 0x7F, 0x3F, 0xFF, *[0xFF] * 8, 0x7F, *[0x3F, 0xFF] * 6])
    with pytest.raises(ValueError, match="24 bytes"):
        decode_max_fields(reply[:-1])
    with pytest.raises(ValueError, match="echo 0xC6"):
        decode_max_fields(b"\xc0" + reply[1:])
    with pytest.raises(ValueError, match="angles"):
        encode_max_fields([0] * 5)
    with pytest.raises(ValueError, match=r"controllers\[2\]"):
        encode_max_fields([0] * 6, controllers=[0, 0, 256, 0, 0, 0, 0, 0])


@pytest.mark.parametrize(
    ("code", "text"),
    [
        (0xC8, "MicroScribe-3D"),
        (0xC9, "MSCR"),
        (0xCA, "DX"),
        (0xCB, "12345"),
        (0xCC, "Standard"),
        (0xCD, "Format DH0.5"),
        (0xCE, ""),
    ],
)
def test_string_reply_round_trip(code: int, text: str) -> None:
    reply = encode_string_reply(code, text)
    assert reply == bytes([code]) + text.encode() + b"\x00"
    assert decode_string_reply(reply) == (code, text)
    assert config_reply_length(code) is None


def test_string_reply_rejects() -> None:
    with pytest.raises(ValueError, match="not a string command"):
        encode_string_reply(0xC0, "x")
    with pytest.raises(ValueError, match="not a known configuration command"):
        encode_string_reply(0xC1, "x")
    with pytest.raises(ValueError, match="ASCII"):
        encode_string_reply(0xC8, "µ")
    with pytest.raises(ValueError, match="NUL"):
        encode_string_reply(0xC8, "a\x00b")
    with pytest.raises(ValueError, match="no terminating NUL"):
        decode_string_reply(b"\xc8abc")
    with pytest.raises(ValueError, match="after the NUL"):
        decode_string_reply(b"\xc8abc\x00d")
    with pytest.raises(ValueError, match="not a string command"):
        decode_string_reply(b"\xc0abc\x00")
    with pytest.raises(ValueError, match="not ASCII"):
        decode_string_reply(b"\xc8\xff\x00")
    with pytest.raises(ValueError, match="empty"):
        decode_string_reply(b"")
    assert BEGIN_REPLY == b"MSCR\x00"


@SETTINGS
@given(
    delay=st.integers(0, 0xFFFF),
    cmd=st.sampled_from([c & 0x7F for c in NORMAL_CMDS] + NORMAL_CMDS),
    mask=st.integers(0, 255),
    ct=st.lists(st.integers(0, 255), min_size=8, max_size=8),
    at=st.lists(st.integers(0, 0xFFFF), min_size=6, max_size=6),
)
def test_report_motion_round_trip(delay, cmd, mask, ct, at) -> None:
    msg = encode_report_motion(delay, cmd, mask, ct, at)
    assert len(msg) == 25
    assert msg[0] == 0xCF
    assert msg[1:3] == delay.to_bytes(2, "big")
    want = {
        "min_delay_ticks": delay,
        "cmd": cmd,
        "button_mask": mask,
        "controller_thresh": tuple(ct),
        "angle_thresh": tuple(at),
    }
    assert decode_report_motion(msg[1:]) == want
    assert decode_report_motion(msg) == want
    assert encode_report_motion(**decode_report_motion(msg)) == msg


def test_report_motion_fixed_rate_and_rejects() -> None:
    msg = encode_report_motion(10, 0xA3)
    assert msg == bytes([0xCF, 0x00, 0x0A, 0xA3]) + bytes(21)
    assert config_reply_length(ConfigCommand.REPORT_MOTION) == 1
    with pytest.raises(ValueError, match="configuration bit"):
        encode_report_motion(10, 0xC0)
    with pytest.raises(ValueError, match="min_delay_ticks"):
        encode_report_motion(70000, 0xA3)
    with pytest.raises(ValueError, match="controller_thresh"):
        encode_report_motion(1, 0xA3, controller_thresh=(0,) * 7)
    with pytest.raises(ValueError, match=r"angle_thresh\[5\]"):
        encode_report_motion(1, 0xA3, angle_thresh=(0,) * 5 + (1 << 16,))
    with pytest.raises(ValueError, match="23 bytes"):
        decode_report_motion(msg[1:-1])
    with pytest.raises(ValueError, match="configuration bit"):
        decode_report_motion(msg[1:3] + b"\xc0" + msg[4:])


def test_config_reply_lengths() -> None:
    assert config_reply_length(0xC2) == 1
    assert config_reply_length(0xC5) == 1
    assert config_reply_length(0xD2) == 2
    with pytest.raises(ValueError, match="not a known configuration command"):
        config_reply_length(0xC1)
