"""Tests of the encoder-stream frame (tracker.stream): CRC, encoders and the resync parser."""

from __future__ import annotations

import binascii
import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tracker.framing import Frames
from tracker.stream import (
    MAX_COUNTS,
    StreamParser,
    crc16_ccitt,
    crc16_ccitt_rows,
    encode_frame,
    encode_frames,
    frame_length,
)

SETTINGS = settings(deadline=None, max_examples=150)


# --- independent reference implementations -------------------------------------------------
def crc_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE bit by bit, straight from the definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def ref_parse(data: bytes, n_counts: int | None, final: bool) -> dict:
    """Byte-at-a-time reference of the parser's rules, on the whole input at once.

    Scan forward; at a sync word not inside an accepted frame: a bad version/n is a bad frame;
    a frame running past the end stops the scan (held back) unless ``final``, where it is a
    truncated bad frame; a good CRC accepts the frame and jumps past it; a bad CRC is a bad
    frame. A trailing 0xA5 is held back unless ``final``.
    """
    n = len(data)
    frames, in_frame = [], [False] * n
    bad = {"bad_header": 0, "bad_crc": 0, "truncated": 0}
    p, resolved = 0, n
    while p < n:
        if data[p] == 0xA5 and p + 1 == n and not final:
            resolved = p
            break
        if data[p] == 0xA5 and p + 1 < n and data[p + 1] == 0x5A:
            if p + 2 >= n:
                if not final:
                    resolved = p
                    break
                bad["truncated"] += 1
                p += 1
                continue
            ver, k = data[p + 2] >> 4, data[p + 2] & 0x0F
            if ver != 1 or k == 0 or (n_counts is not None and k != n_counts):
                bad["bad_header"] += 1
                p += 1
                continue
            length = 11 + 2 * k
            if p + length > n:
                if not final:
                    resolved = p
                    break
                bad["truncated"] += 1
                p += 1
                continue
            body = data[p + 2 : p + length - 2]
            if crc_bitwise(body) == int.from_bytes(data[p + length - 2 : p + length], "little"):
                seq = int.from_bytes(data[p + 3 : p + 5], "little")
                t = int.from_bytes(data[p + 5 : p + 9], "little")
                counts = tuple(
                    int.from_bytes(data[p + 9 + 2 * j : p + 11 + 2 * j], "little") for j in range(k)
                )
                frames.append((p, seq, t, counts))
                for q in range(p, p + length):
                    in_frame[q] = True
                p += length
                continue
            bad["bad_crc"] += 1
        p += 1
    runs = sum(1 for q in range(resolved) if not in_frame[q] and (q == 0 or in_frame[q - 1]))
    lost = sum((b[1] - a[1] - 1) % 65536 for a, b in itertools.pairwise(frames))
    return {
        "frames": frames,
        "bad": bad,
        "frames_bad": sum(bad.values()),
        "frames_lost": lost,
        "bytes_discarded": resolved - sum(in_frame[:resolved]),
        "resyncs": runs,
        "buffered": n - resolved,
    }


# --- helpers -------------------------------------------------------------------------------
def as_tuples(fr: Frames) -> list[tuple]:
    out = []
    for i in range(len(fr)):
        c = fr.counts[i]
        out.append((int(fr.offset[i]), int(fr.seq[i]), int(fr.device_ticks[i]), tuple(c[c >= 0])))
    return out


def feed_split(parser: StreamParser, data: bytes, cuts: list[int], flush: bool) -> Frames:
    bounds = [0, *sorted(set(cuts)), len(data)]
    batches = [parser.feed(data[a:b]) for a, b in itertools.pairwise(bounds)]
    if flush:
        batches.append(parser.flush())
    return Frames.concat(batches, parser.n_joints)


def check_consistent(parser: StreamParser, fr: Frames, data: bytes) -> None:
    st_ = parser.stats
    assert st_.bytes_in == len(data)
    assert st_.frames_ok == len(fr)
    framed = 0
    prev_end = 0
    for off, seq, t, counts in as_tuples(fr):
        enc = encode_frame(seq, t, counts)
        assert off >= prev_end
        assert data[off : off + len(enc)] == enc
        prev_end = off + len(enc)
        framed += len(enc)
    assert st_.bytes_in == st_.bytes_discarded + framed + parser.buffered
    assert st_.frames_bad == sum(st_.extra.values())
    assert min(st_.as_dict().values()) >= 0


cuts_st = st.lists(st.integers(0, 10_000), max_size=12)


@st.composite
def frame_bytes(draw, n: int | None = None) -> bytes:
    k = draw(st.integers(1, MAX_COUNTS)) if n is None else n
    seq = draw(st.integers(0, 0xFFFF))
    t = draw(st.integers(0, 0xFFFFFFFF))
    counts = draw(st.lists(st.integers(0, 0xFFFF), min_size=k, max_size=k))
    return encode_frame(seq, t, counts)


tricky = st.lists(st.sampled_from([0xA5, 0x5A, 0x11, 0x16, 0x1F, 0x21, 0x00, 0xFF]), max_size=24)


@st.composite
def mixed_stream(draw, n: int | None = None) -> bytes:
    """Frames, garbage, sync-heavy garbage, truncated and bit-damaged frames, back to back."""
    item = st.one_of(
        frame_bytes(n),
        st.binary(max_size=30),
        tricky.map(bytes),
        frame_bytes(n).flatmap(lambda f: st.integers(0, len(f) - 1).map(lambda k: f[:k])),
        frame_bytes(n).flatmap(
            lambda f: st.tuples(st.integers(0, len(f) - 1), st.integers(1, 255)).map(
                lambda ib: f[: ib[0]] + bytes((f[ib[0]] ^ ib[1],)) + f[ib[0] + 1 :]
            )
        ),
    )
    return b"".join(draw(st.lists(item, max_size=10)))


# --- CRC -----------------------------------------------------------------------------------
def test_crc_known_vector() -> None:
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc_bitwise(b"123456789") == 0x29B1
    rows = np.frombuffer(b"123456789", dtype=np.uint8)[None, :]
    assert crc16_ccitt_rows(rows).tolist() == [0x29B1]
    assert crc16_ccitt(b"") == 0xFFFF


@SETTINGS
@given(st.binary(max_size=64))
def test_crc_matches_bitwise_definition(data: bytes) -> None:
    assert crc16_ccitt(data) == crc_bitwise(data)
    # running CRC: continuing from a prefix's CRC gives the CRC of the whole
    half = len(data) // 2
    assert crc16_ccitt(data[half:], init=crc16_ccitt(data[:half])) == crc_bitwise(data)


@SETTINGS
@given(hnp.arrays(np.uint8, st.tuples(st.integers(0, 20), st.integers(0, 41))))
def test_crc_rows_match_scalar(rows: np.ndarray) -> None:
    got = crc16_ccitt_rows(rows)
    assert got.dtype == np.uint16
    assert got.tolist() == [crc_bitwise(r.tobytes()) for r in rows]


def test_crc_hqx_is_the_frame_crc_variant() -> None:
    """binascii.crc_hqx from 0xFFFF is CRC-16/CCITT-FALSE: the catalogue's check value, the
    bit-by-bit definition, and the byte layout of a hand-built frame all agree with it."""
    assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1  # the "check" of CCITT-FALSE
    assert binascii.crc_hqx(b"", 0xFFFF) == 0xFFFF
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 31, 64):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert binascii.crc_hqx(data, 0xFFFF) == crc_bitwise(data) == crc16_ccitt(data)
    f = encode_frame(7, 123456, [1, 2, 3])
    assert int.from_bytes(f[-2:], "little") == binascii.crc_hqx(f[2:-2], 0xFFFF)


@SETTINGS
@given(hnp.arrays(np.uint8, st.tuples(st.integers(1, 24), st.integers(0, 60))))
def test_crc_rows_match_crc_hqx(rows: np.ndarray) -> None:
    """The vectorised row CRC against the standard library's, row by row (odd and even
    lengths, the empty row included)."""
    assert crc16_ccitt_rows(rows).tolist() == [binascii.crc_hqx(r.tobytes(), 0xFFFF)
                                               for r in rows]


def test_crc_rows_rejects_1d() -> None:
    with pytest.raises(ValueError, match="2-D"):
        crc16_ccitt_rows(np.zeros(5, dtype=np.uint8))


# --- encoders ------------------------------------------------------------------------------
def test_frame_length() -> None:
    assert frame_length(6) == 23
    assert [frame_length(n) for n in (1, 15)] == [13, 41]
    for bad in (0, 16, 2.0):
        with pytest.raises(ValueError, match="n_counts"):
            frame_length(bad)


def test_encode_frame_layout_by_hand() -> None:
    f = encode_frame(0x1234, 0x89ABCDEF, [1, 0xFFFF])
    body = bytes([0x12, 0x34, 0x12, 0xEF, 0xCD, 0xAB, 0x89, 0x01, 0x00, 0xFF, 0xFF])
    crc = crc_bitwise(body)
    assert f == b"\xa5\x5a" + body + bytes([crc & 0xFF, crc >> 8])
    assert len(f) == frame_length(2)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((65536, 0, [0]), "seq"),
        ((-1, 0, [0]), "seq"),
        ((0, 1 << 32, [0]), "t_us"),
        ((0, -1, [0]), "t_us"),
        ((0, 0, []), "counts"),
        ((0, 0, [0] * 16), "counts"),
        ((0, 0, [0, 65536]), r"counts\[1\]"),
        ((0, 0, [-1]), r"counts\[0\]"),
        ((0.5, 0, [0]), "seq"),
        ((0, 0, 5), "counts"),
    ],
)
def test_encode_frame_rejects_bad_fields(args: tuple, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        encode_frame(*args)


@pytest.mark.parametrize(
    ("seq", "t", "counts", "field"),
    [
        ([65536], [0], [[0]], r"seq\[0\]"),
        ([0], [1 << 32], [[0]], r"t_us\[0\]"),
        ([0, 0], [0, 0], [[0, 1], [2, 70000]], r"counts\[\(1, 1\)\]"),
        ([0], [0], [[0.0]], "counts must hold integers"),
        ([0], [0], [0], "counts must be 2-dimensional"),
        ([0], [0], np.zeros((1, 16), dtype=int), "16 columns"),
        ([0, 1], [0], [[0]], "seq has shape"),
        ([0], [0, 1], [[0]], "t_us has shape"),
    ],
)
def test_encode_frames_rejects_bad_arrays(seq, t, counts, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        encode_frames(np.asarray(seq), np.asarray(t), np.asarray(counts))


@st.composite
def frame_arrays(draw, n: int | None = None, max_frames: int = 30):
    k = draw(st.integers(1, MAX_COUNTS)) if n is None else n
    m = draw(st.integers(0, max_frames))
    seq = draw(hnp.arrays(np.int64, m, elements=st.integers(0, 0xFFFF)))
    t = draw(hnp.arrays(np.int64, m, elements=st.integers(0, 0xFFFFFFFF)))
    counts = draw(hnp.arrays(np.int64, (m, k), elements=st.integers(0, 0xFFFF)))
    return seq, t, counts


@SETTINGS
@given(frame_arrays())
def test_encode_frames_matches_encode_frame(arrs) -> None:
    seq, t, counts = arrs
    expect = b"".join(
        encode_frame(s, u, c.tolist()) for s, u, c in zip(seq, t, counts, strict=True)
    )
    assert encode_frames(seq, t, counts) == expect
    # unsigned input dtypes work as well
    assert encode_frames(seq.astype(np.uint16), t.astype(np.uint32), counts.astype(np.uint16)) == (
        expect
    )


# --- parser: round trip, arbitrary input, split invariance -----------------------------------
@SETTINGS
@given(arrs=frame_arrays(), cuts=cuts_st, fixed=st.booleans())
def test_round_trip(arrs, cuts: list[int], fixed: bool) -> None:
    seq, t, counts = arrs
    m, k = counts.shape
    data = encode_frames(seq, t, counts)
    parser = StreamParser(k if fixed else None)
    fr = feed_split(parser, data, cuts, flush=False)
    assert len(fr) == m
    assert parser.buffered == 0
    assert fr.counts.shape == (m, k if fixed else MAX_COUNTS)
    np.testing.assert_array_equal(fr.counts[:, :k], counts)
    assert (fr.counts[:, k:] == -1).all()
    np.testing.assert_array_equal(fr.seq, seq)
    np.testing.assert_array_equal(fr.device_ticks, t)
    np.testing.assert_array_equal(fr.buttons, np.zeros(m))
    np.testing.assert_array_equal(fr.offset, np.arange(m) * frame_length(k))
    s = parser.stats
    assert (s.frames_ok, s.frames_bad, s.bytes_discarded, s.resyncs) == (m, 0, 0, 0)
    assert s.frames_lost == int(((np.diff(seq) - 1) % 65536).sum())
    for name in ("counts", "seq", "device_ticks", "offset"):
        assert getattr(fr, name).dtype == np.int64


@SETTINGS
@given(data=st.binary(max_size=400), cuts=cuts_st, n_counts=st.sampled_from([None, 1, 6]))
def test_arbitrary_bytes_never_raise(data: bytes, cuts: list[int], n_counts) -> None:
    parser = StreamParser(n_counts)
    fr = feed_split(parser, data, cuts, flush=False)
    check_consistent(parser, fr, data)
    fr2 = parser.flush()
    assert parser.buffered == 0
    check_consistent(parser, Frames.concat([fr, fr2], parser.n_joints), data)


@SETTINGS
@given(data=st.data(), n_counts=st.sampled_from([None, 6]), final=st.booleans())
def test_matches_reference(data, n_counts, final: bool) -> None:
    stream = data.draw(mixed_stream(n_counts))
    cuts = data.draw(cuts_st)
    parser = StreamParser(n_counts)
    fr = feed_split(parser, stream, cuts, flush=final)
    ref = ref_parse(stream, n_counts, final)
    assert as_tuples(fr) == ref["frames"]
    s = parser.stats
    assert s.extra == ref["bad"]
    assert s.frames_bad == ref["frames_bad"]
    assert s.frames_lost == ref["frames_lost"]
    assert s.bytes_discarded == ref["bytes_discarded"]
    assert s.resyncs == ref["resyncs"]
    assert parser.buffered == ref["buffered"]
    check_consistent(parser, fr, stream)


@SETTINGS
@given(data=st.data(), n_counts=st.sampled_from([None, 6]), final=st.booleans())
def test_split_invariance(data, n_counts, final: bool) -> None:
    stream = data.draw(mixed_stream(n_counts))
    one = StreamParser(n_counts)
    fr1 = feed_split(one, stream, [], flush=final)
    split = StreamParser(n_counts)
    fr2 = feed_split(split, stream, data.draw(cuts_st), flush=final)
    bytewise = StreamParser(n_counts)
    fr3 = feed_split(bytewise, stream, list(range(len(stream))), flush=final)
    for other, fr in ((split, fr2), (bytewise, fr3)):
        for name in ("counts", "device_ticks", "seq", "buttons", "offset"):
            np.testing.assert_array_equal(getattr(fr, name), getattr(fr1, name))
        assert other.stats == one.stats
        assert other.buffered == one.buffered


# --- corruption ----------------------------------------------------------------------------
def damage(draw, frame: bytes) -> bytes:
    """Damage a frame inside its own span: flip bits, delete, insert or replace bytes."""
    n = len(frame)
    kind = draw(st.sampled_from(["flip", "delete", "insert", "replace"]))
    b = bytearray(frame)
    if kind == "flip":
        for pos in draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3, unique=True)):
            b[pos] ^= 1 << draw(st.integers(0, 7))
    elif kind == "delete":
        start = draw(st.integers(0, n - 1))
        del b[start : start + draw(st.integers(1, n - start))]
    elif kind == "insert":
        pos = draw(st.integers(1, n - 1))
        b[pos:pos] = draw(st.binary(min_size=1, max_size=12))
    else:
        start = draw(st.integers(0, n - 1))
        size = draw(st.integers(1, n - start))
        new = bytearray(draw(st.binary(min_size=size, max_size=size)))
        if new == b[start : start + size]:
            new[0] ^= 0xFF
        b[start : start + size] = new
    return bytes(b)


@SETTINGS
@given(data=st.data(), n_counts=st.sampled_from([None, 6]))
def test_corruption_property(data, n_counts) -> None:
    """Damaged frames vanish, every intact frame comes back exactly, the gaps are counted.

    K frames with consecutive sequence numbers; a random subset (never the last) is damaged
    within its own span. The parser must return exactly the intact frames at their offsets,
    and frames_lost must equal the number of damaged frames after the first intact one (frames
    damaged before any intact frame leave no sequence gap to see).
    """
    k = data.draw(st.integers(2, 16))
    n = 6 if n_counts else data.draw(st.integers(1, MAX_COUNTS))
    seq0 = data.draw(st.integers(0, 0xFFFF))
    seqs = [(seq0 + i) % 65536 for i in range(k)]
    ts = data.draw(st.lists(st.integers(0, 0xFFFFFFFF), min_size=k, max_size=k))
    counts = data.draw(
        st.lists(st.lists(st.integers(0, 0xFFFF), min_size=n, max_size=n), min_size=k, max_size=k)
    )
    frames = [encode_frame(s, t, c) for s, t, c in zip(seqs, ts, counts, strict=True)]
    damaged = data.draw(st.sets(st.integers(0, k - 2)))
    pieces = [damage(data.draw, f) if i in damaged else f for i, f in enumerate(frames)]
    stream = b"".join(pieces)
    # A "damage" that recreates the frame elsewhere (e.g. an insertion ending in 0xA5 right
    # after the first sync byte) is no damage; seq numbers make each frame's bytes unique.
    assume(all(frames[i] not in stream for i in damaged))
    offsets = np.cumsum([0] + [len(p) for p in pieces])
    expect = [
        (int(offsets[i]), seqs[i], ts[i], tuple(counts[i])) for i in range(k) if i not in damaged
    ]
    parser = StreamParser(n_counts)
    fr = feed_split(parser, stream, data.draw(cuts_st), flush=True)
    assert as_tuples(fr) == expect
    first_intact = min(set(range(k)) - damaged)
    assert parser.stats.frames_lost == sum(1 for i in damaged if i > first_intact)
    check_consistent(parser, fr, stream)


@SETTINGS
@given(
    garbage=st.one_of(st.binary(max_size=200), tricky.map(bytes)),
    arrs=frame_arrays(n=6, max_frames=5).filter(lambda a: len(a[0]) > 0),
    cuts=cuts_st,
)
def test_resync_within_one_frame_after_garbage(garbage: bytes, arrs, cuts: list[int]) -> None:
    seq, t, counts = arrs
    stream = garbage + encode_frames(seq, t, counts)
    parser = StreamParser(6)
    fr = feed_split(parser, stream, cuts, flush=False)
    # the very first frame after the garbage is found, and every one after it
    np.testing.assert_array_equal(fr.offset, len(garbage) + 23 * np.arange(len(seq)))
    np.testing.assert_array_equal(fr.seq, seq)
    np.testing.assert_array_equal(fr.counts, counts)
    assert parser.stats.bytes_discarded == len(garbage)
    assert parser.stats.resyncs == (1 if garbage else 0)


# --- specific cases ------------------------------------------------------------------------
def test_sync_word_inside_a_frame_is_not_counted() -> None:
    f = encode_frame(0x5AA5, 0xA55AA55A, [0x5AA5, 0x5AA5, 0x5AA5, 0x5AA5, 0x5AA5, 0x5AA5])
    assert f.count(b"\xa5\x5a") > 3
    parser = StreamParser()
    fr = parser.feed(f * 3)
    assert len(fr) == 3
    assert parser.stats.frames_bad == 0
    assert parser.stats.frames_lost == 2 * 65535  # repeated seq: a full wrap each time


def test_valid_frame_inside_a_valid_frame_is_ignored() -> None:
    inner = encode_frame(7, 7, [7])  # 13 bytes
    payload = b"\x00\x00" + inner + b"\x00" * (30 - 2 - len(inner))
    outer_counts = [int.from_bytes(payload[2 * i : 2 * i + 2], "little") for i in range(15)]
    outer = encode_frame(1, 2, outer_counts)
    after = encode_frame(2, 3, [4])
    stream = outer + after
    parser = StreamParser()
    fr = parser.feed(stream)
    assert [(o, s) for o, s, _, _ in as_tuples(fr)] == [(0, 1), (len(outer), 2)]
    assert parser.stats.frames_bad == 0
    assert parser.stats.frames_lost == 0
    # alone, the inner frame is found
    assert len(StreamParser().feed(inner)) == 1


def test_held_back_tail_and_flush() -> None:
    f = encode_frame(1, 2, [3, 4, 5, 6, 7, 8])
    parser = StreamParser(6)
    assert len(parser.feed(f[:10])) == 0
    assert parser.buffered == 10
    fr = parser.feed(f[10:] + f[:1])  # the trailing 0xA5 is held back too
    assert len(fr) == 1
    assert parser.buffered == 1
    assert len(parser.flush()) == 0
    assert parser.buffered == 0
    assert parser.stats.bytes_discarded == 1
    assert parser.stats.frames_bad == 0
    # a sync word whose frame the end of data cuts short counts as truncated at flush
    parser.feed(f[:15])
    parser.flush()
    assert parser.stats.extra["truncated"] == 1
    assert parser.stats.frames_bad == 1


def test_n_counts_filter_and_padding() -> None:
    f1 = encode_frame(1, 10, [1])
    f6 = encode_frame(2, 20, [1, 2, 3, 4, 5, 6])
    parser = StreamParser(6)
    fr = parser.feed(f1 + f6)
    assert fr.seq.tolist() == [2]
    assert fr.counts.shape == (1, 6)
    assert parser.stats.extra["bad_header"] == 1
    any_n = StreamParser()
    fr = any_n.feed(f1 + f6)
    assert fr.seq.tolist() == [1, 2]
    assert fr.counts.shape == (2, MAX_COUNTS)
    assert fr.counts[0].tolist() == [1] + [-1] * 14
    assert fr.counts[1, :6].tolist() == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="n_counts"):
        StreamParser(16)


def test_frames_lost_across_chunks_and_wrap() -> None:
    parser = StreamParser(1)
    parser.feed(encode_frame(65534, 0, [0]) + encode_frame(65535, 0, [0]))
    parser.feed(encode_frame(0, 0, [0]))
    assert parser.stats.frames_lost == 0
    parser.feed(encode_frame(3, 0, [0]))
    assert parser.stats.frames_lost == 2


def test_accepts_bytearray_and_memoryview() -> None:
    f = encode_frame(1, 2, [3])
    parser = StreamParser()
    assert len(parser.feed(bytearray(f))) == 1
    assert len(parser.feed(memoryview(f))) == 1
    assert len(parser.feed(b"")) == 0


def test_encode_frames_accepts_non_contiguous_counts():
    counts = np.asfortranarray(np.arange(12, dtype=np.int64).reshape(3, 4))
    seq = np.arange(3, dtype=np.int64)
    t_us = np.arange(3, dtype=np.int64) * 200
    wire = encode_frames(seq, t_us, counts)
    assert wire == b"".join(encode_frame(int(seq[i]), int(t_us[i]), counts[i].tolist())
                            for i in range(3))
