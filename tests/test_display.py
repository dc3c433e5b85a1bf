"""renderer_sim.display: frames out to PNG files, video files, memory and a real window.

The window tests open real windows on a private Xvfb server (started once for the module's
tests, on the first free display number from :90 up) and drive them with real X events
through xdotool; nothing is mocked. Xvfb and xdotool must be installed (``apt-get install
xvfb xdotool``): without them these tests fail, they do not skip.

What Xvfb with Mesa's llvmpipe shows: buffer swaps never block (there is no vertical blank;
presents with vsync on take a fraction of a millisecond each), pyglet reports the screen mode's
refresh rate as 0 (so ``refresh_hz`` is None), and GL timestamp queries work, GL_TIMESTAMP
running on the host's CLOCK_MONOTONIC.
"""

from __future__ import annotations

import itertools
import os
import struct
import subprocess
import sys
import tempfile
import textwrap
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from helpers import display_in_use, xdotool
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from renderer_sim import (
    MissingDependencyError,
    RendererFileExistsError,
    RendererFileNotFoundError,
    RendererInputError,
    SetupError,
    display,
)
from renderer_sim.display import (
    HeadlessSink,
    PngSequenceWriter,
    PngSink,
    PresentInfo,
    Sink,
    VideoSink,
    VideoWriter,
    Window,
    check_frame,
    encode_png,
    fit_rect,
    key_name,
    open_sink,
    read_png,
    read_video_frames,
)

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# Test images
# --------------------------------------------------------------------------------------------


def grey_ramp(h: int, w: int) -> np.ndarray:
    """A diagonal grey ramp covering 0..255."""
    y, x = np.mgrid[0:h, 0:w]
    return ((x * 255 // max(w - 1, 1) + y * 97) % 256).astype(np.uint8)


def rgb_pattern(h: int, w: int) -> np.ndarray:
    """Distinct R, G and B: a horizontal ramp, a vertical ramp and a checkerboard."""
    y, x = np.mgrid[0:h, 0:w]
    r = x * 255 // max(w - 1, 1)
    g = y * 255 // max(h - 1, 1)
    b = np.where((x + y) % 2 == 0, 30, 220)
    return np.stack([r, g, b], axis=2).astype(np.uint8)


def moving_bar(h: int, w: int, n: int, *, rgb: bool) -> list[np.ndarray]:
    """``n`` frames of a smooth horizontal gradient with a bright bar moving to the right."""
    y, x = np.mgrid[0:h, 0:w]
    frames = []
    for k in range(n):
        g = (40 + 150 * x // max(w - 1, 1)).astype(np.uint8)
        g[:, (5 * k) % w:(5 * k) % w + 6] = 230
        if rgb:
            b = (y * 255 // max(h - 1, 1)).astype(np.uint8)
            frames.append(np.stack([g, 255 - g, b], axis=2))
        else:
            frames.append(g)
    return frames


def as_rgb(frame: np.ndarray) -> np.ndarray:
    return frame if frame.ndim == 3 else np.repeat(frame[:, :, None], 3, axis=2)


# --------------------------------------------------------------------------------------------
# check_frame, fit_rect
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("frame", "message"), [
    (np.zeros((4, 5)), "frame must be uint8, got float64"),
    (np.zeros((4, 5), dtype=np.int16), "frame must be uint8, got int16"),
    (np.zeros((4, 5, 2), dtype=np.uint8),
     r"frame must be \(H, W\) or \(H, W, 3\), got \(4, 5, 2\)"),
    (np.zeros((4, 5, 4), dtype=np.uint8), r"got \(4, 5, 4\)"),
    (np.zeros(5, dtype=np.uint8), r"got \(5,\)"),
    (np.zeros((2, 4, 5, 3), dtype=np.uint8), r"got \(2, 4, 5, 3\)"),
    (np.zeros((0, 5), dtype=np.uint8), r"frame must not be empty, got \(0, 5\)"),
    ([[1, 2], [3, 4]], "frame must be a numpy array, got list"),
])
def test_check_frame_rejects_bad_frames(frame, message):
    with pytest.raises(ValueError, match=message):
        check_frame(frame)


def test_check_frame_makes_frames_contiguous():
    base = grey_ramp(6, 8)
    same = check_frame(base)
    assert same is base
    view = base[:, ::2]
    fixed = check_frame(view)
    assert fixed.flags.c_contiguous and np.array_equal(fixed, view)


@given(st.integers(1, 300), st.integers(1, 300), st.integers(1, 300), st.integers(1, 300))
@settings(max_examples=200)
def test_fit_rect_fits_centres_and_keeps_aspect(sw, sh, dw, dh):
    x, y, w, h = fit_rect(sw, sh, dw, dh)
    assert x >= 0 and y >= 0 and x + w <= dw and y + h <= dh
    assert w == dw or h == dh  # the limiting side spans the target
    assert abs((dw - w) - 2 * x) <= 1 and abs((dh - h) - 2 * y) <= 1  # centred
    if w == dw:
        assert abs(h - sh * dw / sw) <= 0.5 or h == 1
    else:
        assert abs(w - sw * dh / sh) <= 0.5 or w == 1


def test_fit_rect_exact_cases():
    assert fit_rect(64, 48, 64, 48) == (0, 0, 64, 48)
    assert fit_rect(32, 16, 64, 64) == (0, 16, 64, 32)
    assert fit_rect(16, 32, 64, 64) == (16, 0, 32, 64)
    with pytest.raises(ValueError, match="dst_h must be a positive integer"):
        fit_rect(4, 4, 4, 0)


# --------------------------------------------------------------------------------------------
# PNG
# --------------------------------------------------------------------------------------------


def png_filter_types(data: bytes) -> list[int]:
    """The filter type byte of each row of a PNG this module wrote (one IDAT)."""
    w, h, _, colour = struct.unpack(">IIBB", data[16:26])
    n = struct.unpack(">I", data[33:37])[0]
    raw = zlib.decompress(data[41:41 + n])
    stride = 1 + w * (1 if colour == 0 else 3)
    return [raw[i * stride] for i in range(h)]


@pytest.mark.parametrize("shape", [(5, 7), (1, 1), (480, 640), (7, 5), (3, 4)])
@pytest.mark.parametrize("kind", ["grey", "rgb"])
def test_png_round_trip_and_independent_reader(tmp_path, shape, kind):
    import imageio.v3 as iio

    frame = grey_ramp(*shape) if kind == "grey" else rgb_pattern(*shape)
    with PngSequenceWriter(tmp_path) as w:
        path = w.write(frame)
    assert path == tmp_path / "frame_000000.png"
    assert np.array_equal(read_png(path), frame)
    other = iio.imread(path)  # Pillow's decoder
    assert other.dtype == np.uint8 and np.array_equal(other, frame)


@given(st.integers(1, 12), st.integers(1, 12), st.booleans(), st.data())
@settings(max_examples=40)
def test_png_round_trip_random_content(h, w, rgb, data):
    import imageio.v3 as iio

    shape = (h, w, 3) if rgb else (h, w)
    seed = data.draw(st.integers(0, 2**32 - 1))
    frame = np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)
    encoded = encode_png(frame)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.png"
        path.write_bytes(encoded)
        assert np.array_equal(read_png(path), frame)
        assert np.array_equal(iio.imread(path), frame)


def test_png_filters_follow_the_image(tmp_path):
    """Smooth images are filtered along their ramps (Sub or Paeth across, Up down) and shrink."""
    # Rows are ramps with random offsets: Sub leaves 1s, Up leaves the large row-to-row jumps.
    # (Paeth predicts the left neighbour here, as Sub does, and Pillow may pick either.)
    offsets = np.random.default_rng(2).integers(0, 256, (50, 1))
    x = ((np.arange(200)[None, :] + offsets) % 256).astype(np.uint8)
    horizontal = encode_png(x, compress_level=9)
    assert set(png_filter_types(horizontal)[1:]) <= {1, 4}
    vertical = encode_png(np.ascontiguousarray(x.T), compress_level=9)
    assert set(png_filter_types(vertical)[1:]) == {2}
    # Both filtered files are less than half the size of the unfiltered zlib stream.
    stored = zlib.compress(b"".join(b"\0" + r.tobytes() for r in x), 9)
    assert len(horizontal) < len(stored) / 2 and len(vertical) < len(stored) / 2
    for data, frame in ((horizontal, x), (vertical, x.T)):
        p = tmp_path / "f.png"
        p.write_bytes(data)
        assert np.array_equal(read_png(p), frame)


def _forward_filter(kind: int, row: np.ndarray, prev: np.ndarray, bpp: int) -> bytes:
    """Reference PNG filters, byte by byte, straight from the specification."""
    out = bytearray()
    for i, x in enumerate(row.tolist()):
        a = int(row[i - bpp]) if i >= bpp else 0
        b = int(prev[i])
        c = int(prev[i - bpp]) if i >= bpp else 0
        if kind == 3:
            pred = (a + b) // 2
        elif kind == 4:
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
        else:
            pred = {0: 0, 1: a, 2: b}[kind]
        out.append((x - pred) % 256)
    return bytes(out)


def _png_file(frame: np.ndarray, kinds: list[int], extra_chunks: bytes = b"") -> bytes:
    h, w = frame.shape[:2]
    bpp = 1 if frame.ndim == 2 else 3
    raw = frame.reshape(h, w * bpp)
    body = b"".join(bytes([k]) + _forward_filter(k, raw[y], raw[y - 1] if y else
                                                  np.zeros_like(raw[0]), bpp)
                    for y, k in enumerate(kinds))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0 if bpp == 1 else 2, 0, 0, 0)
    z = zlib.compress(body)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + extra_chunks
            + chunk(b"IDAT", z[:5]) + chunk(b"IDAT", z[5:]) + chunk(b"IEND", b""))


@pytest.mark.parametrize("rgb", [False, True])
def test_read_png_reads_every_filter_type(tmp_path, rgb):
    """Files from other encoders: all five filters, split IDAT, an ancillary chunk."""
    import imageio.v3 as iio

    rng = np.random.default_rng(5)
    frame = rng.integers(0, 256, (10, 9, 3) if rgb else (10, 9), dtype=np.uint8)
    text = b"Comment\0made by the test"
    text_chunk = struct.pack(">I", len(text)) + b"tEXt" + text + struct.pack(
        ">I", zlib.crc32(b"tEXt" + text))
    path = tmp_path / "filters.png"
    path.write_bytes(_png_file(frame, [0, 1, 2, 3, 4, 4, 3, 2, 1, 0], text_chunk))
    assert np.array_equal(iio.imread(path), frame)  # the reference file is right
    assert np.array_equal(read_png(path), frame)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def test_read_png_rejects_what_it_does_not_read(tmp_path):
    import imageio.v3 as iio

    good = encode_png(grey_ramp(4, 4))
    idat = good.index(b"IDAT")
    bad_pixels = bytearray(good)
    bad_pixels[idat + 6] ^= 0xFF  # a byte of the zlib stream: the IDAT CRC no longer matches
    ihdr = good[8:33]
    cases = {
        "text.png": (b"hello", "not a PNG file"),
        "crc.png": (good[:-5] + bytes([good[-5] ^ 1]) + good[-4:], "corrupt or truncated PNG"),
        "idat_crc.png": (bytes(bad_pixels), r"corrupt or truncated PNG .*IDAT"),
        "short.png": (good[:40], "corrupt or truncated PNG"),
        "header.png": (good[:20], "truncated PNG"),
        "no_end.png": (good[:-12], "corrupt or truncated PNG"),
        "zlib.png": (good[:33] + _chunk(b"IDAT", b"not zlib") + _chunk(b"IEND", b""),
                     "corrupt or truncated PNG"),
        "no_idat.png": (good[:33] + _chunk(b"IEND", b""), r"corrupt PNG \(no image data\)"),
        # a well-formed zlib stream of two of the four rows: Pillow alone fills zeros
        "rows.png": (good[:33] + _chunk(b"IDAT", zlib.compress(b"\0" * 10))
                     + _chunk(b"IEND", b""), r"image data holds 10 bytes, .*4x4 size needs 20"),
        "not_ihdr.png": (good[:8] + _chunk(b"gAMA", b"\0\0\0\1") + ihdr + good[33:],
                         "corrupt PNG .*not a 13-byte IHDR"),
        "interlaced.png": (good[:8] + _chunk(b"IHDR", ihdr[8:20] + b"\1") + good[33:],
                           r"unsupported PNG \(interlaced\)"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(RendererInputError, match=message) as info:
            read_png(tmp_path / name)
        assert isinstance(info.value, ValueError)
        assert name in str(info.value) and "\n" not in str(info.value)
    iio.imwrite(tmp_path / "rgba.png", np.zeros((3, 3, 4), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"rgba\.png: unsupported PNG \(colour type 6"):
        read_png(tmp_path / "rgba.png")
    palette = Image.new("P", (16, 16))
    palette.putdata(list(range(256)))
    palette.putpalette(list(range(256)) * 3)
    palette.save(tmp_path / "palette.png")  # 256 colours: an 8-bit palette
    with pytest.raises(ValueError, match=r"palette\.png: unsupported PNG \(colour type 3"):
        read_png(tmp_path / "palette.png")
    iio.imwrite(tmp_path / "deep.png", np.zeros((3, 3), dtype=np.uint16) + 1000)
    with pytest.raises(ValueError, match=r"deep\.png: unsupported PNG \(bit depth 16"):
        read_png(tmp_path / "deep.png")
    with pytest.raises(RendererFileNotFoundError, match=r"missing\.png: no such PNG file"):
        read_png(tmp_path / "missing.png")


def test_read_png_returns_a_new_writable_array(tmp_path):
    frame = rgb_pattern(5, 6)
    (tmp_path / "f.png").write_bytes(encode_png(frame))
    back = read_png(tmp_path / "f.png")
    assert back.flags.writeable and back.flags.c_contiguous and back.dtype == np.uint8
    back[:] = 0
    assert np.array_equal(read_png(tmp_path / "f.png"), frame)


@pytest.mark.parametrize("level", [0, 1, 9])
def test_encode_png_levels_and_bad_levels(tmp_path, level):
    frame = grey_ramp(30, 40)
    (tmp_path / "f.png").write_bytes(encode_png(frame, compress_level=level))
    assert np.array_equal(read_png(tmp_path / "f.png"), frame)
    for bad in (-1, 10, 2.5, "6"):
        with pytest.raises(RendererInputError, match="compress_level must be an integer"):
            encode_png(frame, compress_level=bad)


def test_png_sequence_numbering_and_folder_creation(tmp_path):
    folder = tmp_path / "a" / "b"
    frames = [grey_ramp(5, 7), rgb_pattern(3, 4), grey_ramp(1, 1)]
    with PngSequenceWriter(folder, prefix="left_", start=98) as w:
        paths = [w.write(f) for f in frames]
        assert w.count == 3
    assert [p.name for p in paths] == ["left_000098.png", "left_000099.png", "left_000100.png"]
    assert sorted(p.name for p in folder.iterdir()) == [p.name for p in paths]
    for p, f in zip(paths, frames, strict=True):
        assert np.array_equal(read_png(p), f)
    with pytest.raises(RuntimeError, match="closed"):
        w.write(frames[0])


def test_png_sequence_refuses_to_overwrite(tmp_path):
    with PngSequenceWriter(tmp_path) as w:
        w.write(grey_ramp(4, 4))
    before = (tmp_path / "frame_000000.png").read_bytes()
    with PngSequenceWriter(tmp_path) as w, pytest.raises(
            RendererFileExistsError, match=r"frame_000000\.png exists; pass overwrite=True"):
        w.write(rgb_pattern(4, 4))
    assert (tmp_path / "frame_000000.png").read_bytes() == before
    assert w.count == 0
    with PngSequenceWriter(tmp_path, overwrite=True) as w:
        w.write(rgb_pattern(4, 4))
    assert np.array_equal(read_png(tmp_path / "frame_000000.png"), rgb_pattern(4, 4))


def test_png_sequence_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="prefix must be"):
        PngSequenceWriter(tmp_path, prefix="a/b")
    with pytest.raises(ValueError, match="start must be"):
        PngSequenceWriter(tmp_path, start=-1)
    with pytest.raises(RendererInputError, match="compress_level must be"):
        PngSequenceWriter(tmp_path, compress_level=10)
    with PngSequenceWriter(tmp_path) as w, pytest.raises(ValueError, match="must be uint8"):
        w.write(np.zeros((4, 4), dtype=np.float32))


# --------------------------------------------------------------------------------------------
# Video
# --------------------------------------------------------------------------------------------


def write_video(path, frames, **kwargs) -> VideoWriter:
    with VideoWriter(path, fps=30, **kwargs) as vw:
        for f in frames:
            vw.write(f)
    assert vw.count == len(frames)
    return vw


@pytest.mark.parametrize(("h", "w"), [(48, 64), (47, 65)])
def test_video_round_trip_grey_lossy(tmp_path, h, w):
    frames = moving_bar(h, w, 10, rgb=False)
    vw = write_video(tmp_path / "grey.mp4", frames)
    padded = (w + w % 2, h + h % 2)  # libx264 + yuv420p: even sizes, padded, not scaled
    assert vw.padded_size == padded
    back = list(read_video_frames(tmp_path / "grey.mp4"))
    assert len(back) == 10
    assert all(b.shape == (padded[1], padded[0], 3) for b in back)
    for k, (f, b) in enumerate(zip(frames, back, strict=True)):
        err = np.abs(b[:h, :w].astype(int) - as_rgb(f)).mean()
        assert err < 3, (k, err)
        # Each decoded frame is far from its neighbours: order and count are right.
        other = frames[(k + 1) % 10]
        assert np.abs(b[:h, :w].astype(int) - as_rgb(other)).mean() > 5 * err
        if padded != (w, h):
            assert b[h:].mean() < 8 and b[:, w:].mean() < 8  # black padding


@pytest.mark.parametrize(("h", "w"), [(48, 64), (47, 65)])
def test_video_round_trip_rgb_lossy(tmp_path, h, w):
    frames = moving_bar(h, w, 10, rgb=True)
    write_video(tmp_path / "rgb.mp4", frames, quality=8)
    back = [b[:h, :w].astype(int) for b in read_video_frames(tmp_path / "rgb.mp4")]
    assert len(back) == 10
    for k, b in enumerate(back):
        errs = [np.abs(b - f).mean() for f in frames]
        # 4:2:0 chroma averages colours across the bar's edges: a few levels on average.
        assert int(np.argmin(errs)) == k and errs[k] < 10, errs


@pytest.mark.parametrize("shape", [(47, 65, 3), (48, 64), (47, 65)])
def test_video_round_trip_lossless_is_exact(tmp_path, shape):
    frames = moving_bar(shape[0], shape[1], 6, rgb=len(shape) == 3)
    vw = write_video(tmp_path / "exact.mkv", frames, codec="libx264rgb", pix_fmt_out="rgb24",
                     output_params=("-qp", "0"))
    assert vw.padded_size == (shape[1], shape[0])  # no subsampling, no padding
    back = list(read_video_frames(tmp_path / "exact.mkv"))
    assert len(back) == 6
    for f, b in zip(frames, back, strict=True):
        assert np.array_equal(b, as_rgb(f))


def test_video_frames_must_keep_their_size_and_kind(tmp_path):
    with VideoWriter(tmp_path / "v.mp4", fps=25) as vw:
        vw.write(grey_ramp(48, 64))
        with pytest.raises(ValueError, match=r"keep the video's shape \(48, 64\), got \(48, 66\)"):
            vw.write(grey_ramp(48, 66))
        with pytest.raises(ValueError, match=r"got \(48, 64, 3\)"):
            vw.write(rgb_pattern(48, 64))
        with pytest.raises(ValueError, match="must be uint8"):
            vw.write(np.zeros((48, 64)))
        vw.write(grey_ramp(48, 64))
    assert len(list(read_video_frames(tmp_path / "v.mp4"))) == 2
    with pytest.raises(RuntimeError, match="closed"):
        vw.write(grey_ramp(48, 64))


def test_video_arguments_and_overwrite(tmp_path):
    for bad in (0, -1.0, float("nan"), "30", True):
        with pytest.raises(ValueError, match="fps must be"):
            VideoWriter(tmp_path / "v.mp4", fps=bad)
    with pytest.raises(ValueError, match="quality must be"):
        VideoWriter(tmp_path / "v.mp4", fps=30, quality=0)
    with pytest.raises(ValueError, match="output_params must be"):
        VideoWriter(tmp_path / "v.mp4", fps=30, output_params="-qp 0")
    write_video(tmp_path / "v.mp4", moving_bar(16, 16, 2, rgb=False))
    with pytest.raises(FileExistsError, match=r"v\.mp4 exists; pass overwrite=True"):
        VideoWriter(tmp_path / "v.mp4", fps=30)
    write_video(tmp_path / "v.mp4", moving_bar(16, 16, 3, rgb=False), overwrite=True)
    assert len(list(read_video_frames(tmp_path / "v.mp4"))) == 3
    # No frame, no file.
    with VideoWriter(tmp_path / "none.mp4", fps=30):
        pass
    assert not (tmp_path / "none.mp4").exists()
    with pytest.raises(FileNotFoundError, match=r"none\.mp4"):
        next(read_video_frames(tmp_path / "none.mp4"))


def test_read_video_frames_stops_early_and_reports_bad_files(tmp_path):
    write_video(tmp_path / "v.mp4", moving_bar(16, 16, 8, rgb=False))
    frames = read_video_frames(tmp_path / "v.mp4")
    first = next(frames)
    assert first.shape == (16, 16, 3)
    frames.close()  # ffmpeg is stopped; no pipe left open (warnings are errors here)
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 10)
    with pytest.raises(OSError, match=r"junk\.mp4: ffmpeg could not decode it"):
        list(read_video_frames(tmp_path / "junk.mp4"))


def test_missing_optional_packages_say_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(MissingDependencyError,
                       match=r"needs imageio-ffmpeg.*pip install 'latency-lab\[video\]'"):
        VideoWriter(tmp_path / "v.mp4", fps=30)
    with pytest.raises(ImportError, match=r"read_video_frames needs imageio-ffmpeg"):
        next(read_video_frames(tmp_path / "v.mp4"))
    monkeypatch.setitem(sys.modules, "moderngl", None)
    monkeypatch.setitem(sys.modules, "pyglet", None)
    with pytest.raises(ImportError, match=r"needs pyglet.*pip install 'latency-lab\[window\]'"
                       ) as info:
        Window(64, 48)
    assert isinstance(info.value, SetupError)  # a set-up error, not a bug


def test_import_needs_no_optional_package():
    code = textwrap.dedent("""
        import sys
        import renderer_sim.display
        loaded = {"pyglet", "moderngl", "imageio", "imageio_ffmpeg"} & set(sys.modules)
        assert not loaded, loaded
    """)
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, timeout=60)


# --------------------------------------------------------------------------------------------
# Sinks
# --------------------------------------------------------------------------------------------


def fake_clock(start: int = 1_000, step: int = 10):
    counter = itertools.count(start, step)
    return lambda: next(counter)


def test_headless_sink_keeps_the_newest_frames():
    sink = HeadlessSink(keep=2, clock=fake_clock())
    frames = [grey_ramp(4, 5), rgb_pattern(4, 5), grey_ramp(2, 2)]
    infos = [sink.present(f) for f in frames]
    assert infos == [PresentInfo(0, 1000, 1010), PresentInfo(1, 1020, 1030),
                     PresentInfo(2, 1040, 1050)]
    assert sink.count == 3 and len(sink.frames) == 2
    assert np.array_equal(sink.frames[0], frames[1]) and np.array_equal(sink.last, frames[2])
    assert sink.infos == infos[1:]
    frames[2][:] = 7  # the sink keeps copies
    assert not np.array_equal(sink.last, frames[2])
    sink.close()
    with pytest.raises(RuntimeError, match="closed"):
        sink.present(frames[0])
    counting = HeadlessSink(keep=0)
    counting.present(grey_ramp(3, 3))
    assert counting.count == 1 and counting.frames == [] and counting.last is None
    everything = HeadlessSink(keep=None)
    for _ in range(5):
        everything.present(grey_ramp(3, 3))
    assert len(everything.frames) == 5
    with pytest.raises(ValueError, match="keep must be"):
        HeadlessSink(keep=-1)
    with pytest.raises(ValueError, match="frame must be uint8"):
        everything.present(np.zeros((2, 2), dtype=bool))


def test_sinks_share_one_interface(tmp_path):
    frames = moving_bar(16, 24, 4, rgb=True)
    sinks = [
        open_sink("headless", keep=None, clock=fake_clock()),
        open_sink("png", folder=tmp_path / "png", clock=fake_clock()),
        open_sink("video", path=tmp_path / "v.mkv", fps=30, codec="libx264rgb",
                  pix_fmt_out="rgb24", output_params=["-qp", "0"], clock=fake_clock()),
    ]
    assert [type(s) for s in sinks] == [HeadlessSink, PngSink, VideoSink]
    for sink in sinks:
        assert isinstance(sink, Sink)
        with sink:
            infos = [sink.present(f) for f in frames]
        assert [i.index for i in infos] == [0, 1, 2, 3]
        assert [i.t_submit_ns for i in infos] == [1000, 1020, 1040, 1060]
        assert all(i.t_flip_done_ns == i.t_submit_ns + 10 for i in infos)
        assert all(i.gpu_elapsed_ns is None and i.t_gpu_done_ns is None for i in infos)
    assert all(np.array_equal(a, b) for a, b in zip(sinks[0].frames, frames, strict=True))
    pngs = sorted((tmp_path / "png").iterdir())
    assert all(np.array_equal(read_png(p), f) for p, f in zip(pngs, frames, strict=True))
    video = list(read_video_frames(tmp_path / "v.mkv"))
    assert all(np.array_equal(a, b) for a, b in zip(video, frames, strict=True))
    with pytest.raises(ValueError, match="kind must be one of 'window', 'png', 'video', "
                                         "'headless', got 'screen'"):
        open_sink("screen")


# --------------------------------------------------------------------------------------------
# A real window on Xvfb
# --------------------------------------------------------------------------------------------


@pytest.fixture
def window(xvfb):
    """Open windows with ``window(w, h, **kwargs)``; all are closed at the end of the test."""
    made: list[Window] = []

    def make(*args, **kwargs):
        w = Window(*args, **kwargs)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()


@pytest.mark.parametrize(("h", "w"), [(48, 64), (47, 65), (1, 1)])
def test_window_shows_frames_pixel_exact(window, h, w):
    win = window(w, h, title="latency-lab-exact")
    assert win.size == (w, h)
    grey = grey_ramp(h, w)
    win.present(grey)
    shown = win.read_pixels()
    assert shown.shape == (h, w, 3) and shown.dtype == np.uint8
    assert np.array_equal(shown, as_rgb(grey))  # grey as R = G = B, rows top to bottom
    rgb = rgb_pattern(h, w)
    win.present(rgb)
    assert np.array_equal(win.read_pixels(), rgb)
    assert win.count == 2


def test_window_scales_with_nearest_sampling_and_black_bars(window):
    win = window(64, 64, title="latency-lab-fit")
    rng = np.random.default_rng(1)
    wide = rng.integers(1, 256, (16, 32, 3), dtype=np.uint8)
    win.present(wide)
    shown = win.read_pixels()
    assert np.array_equal(shown[16:48], np.repeat(np.repeat(wide, 2, axis=0), 2, axis=1))
    assert not shown[:16].any() and not shown[48:].any()
    tall = rng.integers(1, 256, (32, 16), dtype=np.uint8)  # grey, bars left and right
    win.present(tall)
    shown = win.read_pixels()
    assert np.array_equal(shown[:, 16:48], as_rgb(np.repeat(np.repeat(tall, 2, 0), 2, 1)))
    assert not shown[:, :16].any() and not shown[:, 48:].any()


def test_window_fullscreen_covers_the_screen(window):
    win = window(fullscreen=True, title="latency-lab-fullscreen")
    assert win.size == (1024, 768)  # the Xvfb screen; its mode is kept
    frame = np.random.default_rng(3).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    win.present(frame)  # 16x in both directions: no bars
    assert np.array_equal(win.read_pixels(), np.repeat(np.repeat(frame, 16, 0), 16, 1))


@pytest.mark.parametrize("vsync", [True, False])
def test_window_present_timestamps(window, vsync):
    win = window(64, 48, title="latency-lab-timing", vsync=vsync)
    assert win.refresh_hz is None or win.refresh_hz > 0  # Xvfb reports no rate: None
    if "llvmpipe" in win.gl_renderer:
        assert win.timer_queries
    frames = moving_bar(48, 64, 30, rgb=False)
    t0 = time.monotonic_ns()
    infos = [win.present(f) for f in frames]
    t1 = time.monotonic_ns()
    assert [i.index for i in infos] == list(range(30))
    for prev, info in itertools.pairwise(infos):
        assert prev.t_flip_done_ns <= info.t_submit_ns
    for info in infos:
        assert t0 <= info.t_submit_ns <= info.t_flip_done_ns <= t1
        if win.timer_queries:
            assert info.gpu_elapsed_ns is not None and 0 < info.gpu_elapsed_ns < 1_000_000_000
            # GPU completion, mapped to the host clock: inside the present (with a margin
            # for the offset's calibration, which reads two clocks one after the other).
            assert info.t_gpu_done_ns is not None
            assert info.t_submit_ns - 1_000_000 <= info.t_gpu_done_ns
            assert info.t_gpu_done_ns <= info.t_flip_done_ns + 1_000_000
    # Xvfb has no vertical blank, so nothing paces the swaps: all 30 are done far quicker
    # than 30 refreshes of any real monitor would take (0.5 s at 60 Hz).
    assert t1 - t0 < 30 * 1_000_000_000 // 60 or win.refresh_hz is not None


def test_window_uses_the_injected_clock(window):
    win = window(32, 32, title="latency-lab-clock", clock=fake_clock(5_000, 1))
    a = win.present(grey_ramp(32, 32))
    b = win.present(grey_ramp(32, 32))
    assert a.t_submit_ns == 5_000 and a.t_submit_ns < a.t_flip_done_ns < b.t_submit_ns < 5_100


def test_window_receives_real_key_presses(window):
    title = f"latency-lab-keys-{os.getpid()}"
    win = window(64, 48, title=title)
    got: list[tuple[str, int]] = []
    assert win.on_key(lambda name, t_ns: got.append((name, t_ns))) is not None
    win.present(grey_ramp(48, 64))
    deadline = time.monotonic() + 10
    wids: list[str] = []
    while not wids and time.monotonic() < deadline:
        try:
            wids = xdotool("search", "--name", title).split()
        except AssertionError:  # not mapped yet: search finds nothing and exits 1
            time.sleep(0.05)
    assert wids, f"xdotool found no window named {title!r}"
    assert not win.has_exit
    t_sent = time.monotonic_ns()
    # No window manager under Xvfb: focus the window directly (windowactivate needs one).
    xdotool("windowfocus", "--sync", wids[0], "key", "1", "Left", "space", "Escape")
    deadline = time.monotonic() + 10
    while len(got) < 4 and time.monotonic() < deadline:
        win.present(grey_ramp(48, 64))  # dispatches events
        time.sleep(0.01)
    assert [name for name, _ in got] == ["1", "left", "space", "escape"]
    t_ns = [t for _, t in got]
    assert t_sent <= t_ns[0] and t_ns == sorted(t_ns) and t_ns[-1] <= time.monotonic_ns()
    assert win.has_exit  # Escape asks to close, as pyglet does by default


def test_key_names(xvfb):
    assert key_name(0x31) == "1"  # imports pyglet as Window does (without a shadow window)
    import pyglet.window.key as k

    assert [key_name(s) for s in (k._1, k._2, k.LEFT, k.RIGHT, k.ESCAPE, k.SPACE, k.A,
                                  k.NUM_1)] == [
        "1", "2", "left", "right", "escape", "space", "a", "num_1"]
    assert key_name(0x1234_5678) == "0x12345678"


def test_window_close_and_bad_arguments(window):
    win = window(16, 16, title="latency-lab-close")
    with win:
        win.present(grey_ramp(16, 16))
    assert win.has_exit
    win.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        win.present(grey_ramp(16, 16))
    with pytest.raises(ValueError, match="width must be a positive integer"):
        Window(0, 16)
    with pytest.raises(ValueError, match="width and height are required"):
        Window(16)
    with pytest.raises(ValueError, match=r"screen must be in 0\.\.0, got 3"):
        Window(16, 16, screen=3)
    win = window(16, 16, title="latency-lab-bad-frame")
    with pytest.raises(ValueError, match=r"frame must be \(H, W\) or \(H, W, 3\)"):
        win.present(np.zeros((16, 16, 4), dtype=np.uint8))
    assert isinstance(win, Sink)


def _free_display_number() -> int:
    return next(n for n in range(199, 400) if not display_in_use(n))


@pytest.mark.parametrize("display_env", ["missing", "unset"])
def test_no_display_raises_display_unavailable(display_env):
    # pyglet keeps its first X connection for the whole process, so this runs in a child.
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    if display_env == "missing":
        env["DISPLAY"] = f":{_free_display_number()}"
    code = textwrap.dedent("""
        import sys
        from renderer_sim.display import DisplayUnavailable, Window
        try:
            Window(64, 48)
        except DisplayUnavailable as exc:
            from renderer_sim import SetupError
            assert isinstance(exc, SetupError) and isinstance(exc, RuntimeError)
            print(exc, file=sys.stderr)
            sys.exit(3)
    """)
    r = subprocess.run([sys.executable, "-W", "error", "-c", code], env=env, cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    message = r.stderr.strip()
    assert "\n" not in message
    assert message.endswith("; set DISPLAY to an X server, or run under xvfb-run "
                            "(apt-get install xvfb)")
    if display_env == "missing":
        assert f"cannot open display '{env['DISPLAY']}'" in message
    else:
        assert message.startswith("no X display: DISPLAY is not set")


def test_module_all_is_public_api():
    assert sorted(display.__all__) == display.__all__
    for name in display.__all__:
        assert hasattr(display, name)


def test_simulated_vga_frames_through_a_live_renderer_into_a_real_window(window):
    """The whole display path: the JIT simulator renders 640x480 frames (mono and anaglyph
    stereo) from a live pose buffer, and a real window shows exactly those pixels."""
    from renderer_sim import JITRenderer, RenderConfig, synthetic_lightfield
    from renderer_sim.live import LiveRenderer, PoseBuffer

    lf = synthetic_lightfield(n_views=32, height=512, width=512)
    buf = PoseBuffer()
    t = np.arange(0, 300_000_000, 200_000, dtype=np.int64)
    x = 0.1 * np.sin(2 * np.pi * 0.5 * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.6)])
    buf.push(t, c - np.array([0.03, 0, 0]), c + np.array([0.03, 0, 0]))
    for stereo in (None, "line"):
        win = window(640, 480, title=f"latency-lab-sim-{stereo}")
        live = LiveRenderer(JITRenderer(lf, RenderConfig(stereo=stereo), t0_ns=0), win,
                            clock=lambda: 250_000_000)
        res, info = live.step(buf)
        assert info.t_flip_done_ns >= info.t_submit_ns
        shown = win.read_pixels()
        expect = as_rgb(res.image) if res.image.ndim == 2 else res.image
        assert np.array_equal(shown, expect)


@pytest.mark.parametrize("stereo", [None, "line", "field"])
def test_the_gl_kernel_draws_in_place_into_a_real_window_bit_exact(window, stereo):
    """With the GL kernel made in the window's context, draw_now draws the lines straight
    into the window's frame target (no readback, no upload) and shows it: the pixels are the
    numpy reference's, whole frames and frameslices alike, and field stereo clears the eye a
    line showed before."""
    from renderer_sim import JITRenderer, RenderConfig, synthetic_lightfield
    from renderer_sim.live import LiveRenderer, PoseBuffer

    lf = synthetic_lightfield(n_views=32, height=512, width=512)
    buf = PoseBuffer()
    t = np.arange(0, 400_000_000, 200_000, dtype=np.int64)
    x = 0.12 * np.sin(2 * np.pi * 0.7 * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.45)])
    buf.push(t, c - np.array([0.03, 0, 0]), c + np.array([0.03, 0, 0]))
    win = window(640, 480, title=f"latency-lab-in-place-{stereo}")
    r = JITRenderer(lf, RenderConfig(stereo=stereo, kernel="gl"), gl_ctx=win.gl_context)
    live = LiveRenderer(r, win)
    assert live.draws_in_place
    ref = JITRenderer(lf, RenderConfig(stereo=stereo, kernel="numpy"))
    tl = buf.timeline()
    res, info = live.draw_now(buf, 10)
    assert res.image is None and info.t_flip_done_ns >= info.t_submit_ns
    ref10 = ref.render_frame(tl, 10)
    want = ref10.image.copy()
    assert np.array_equal(win.read_target(), want)
    assert np.array_equal(win.read_pixels(), as_rgb(want) if want.ndim == 2 else want)
    assert res.summary["clamped_pixels"] == ref10.summary["clamped_pixels"] > 0
    # Frame 11 in two slices: after the first, the top half is frame 11's and the bottom
    # still frame 10's; after the second, all of it is frame 11's.
    n = r.lines.size
    res, _ = live.draw_now(buf, 11, lines=(0, n // 2))
    assert res.log.line.size == n // 2
    want11 = ref.render_frame(tl, 11).image.copy()
    got = win.read_target()
    half = int(r.lines[n // 2])
    assert np.array_equal(got[:half], want11[:half]) and np.array_equal(got[half:], want[half:])
    live.draw_now(buf, 11, lines=(n // 2, n))
    assert np.array_equal(win.read_target(), want11)
    # Without the window's context the renderer draws on the CPU side and uploads.
    other = LiveRenderer(JITRenderer(lf, RenderConfig(stereo=stereo, kernel="gl")), win)
    assert not other.draws_in_place
    res, _ = other.draw_now(buf, 12)
    assert np.array_equal(res.image, ref.render_frame(tl, 12).image)


def test_the_drivers_vblank_timestamps_where_there_are_none(window):
    """Xvfb's GLX has no GLX_OML_sync_control: last_vblank says so (None), and a session
    fits present times instead. The UST conversion is checked on its own."""
    from renderer_sim.window import ust_to_host_ns

    win = window(64, 48, title="latency-lab-oml")
    assert win.last_vblank() is None
    # UST is CLOCK_MONOTONIC in µs; on a clock 5 s ahead of it, 5 s later.
    assert ust_to_host_ns(1_234_567, 9_000_000_123, 4_000_000_123) == 1_234_567_000 + 5 * 10**9
    assert ust_to_host_ns(10, 7, 7) == 10_000


@pytest.mark.slow
def test_the_window_in_place_bench_row(xvfb, monkeypatch):
    from latency_lab.bench.live_window import bench_window_in_place

    (row,) = bench_window_in_place(quick=True, repeat=2)
    assert "error" not in row, row.get("error")
    assert row["in_place_ms_per_frame"] > 0 and row["readback_ms_per_frame"] > 0
    assert row["ratio"] == pytest.approx(row["in_place_ms_per_frame"]
                                         / row["readback_ms_per_frame"], rel=2e-3)
    monkeypatch.delenv("DISPLAY")
    (row,) = bench_window_in_place(quick=True)
    assert "xvfb-run" in row["error"]
