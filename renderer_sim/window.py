"""The window sink: frames presented on a real display, timed, with key presses.

:class:`Window` opens a window with pyglet (window, events) and draws each frame in it with
moderngl (GL), scaled with :func:`~renderer_sim.frames.fit_rect`; every present returns host
and GPU timestamps (:class:`~renderer_sim.sinks.PresentInfo`), and key presses reach callbacks
on the same clock, by :func:`key_name`. pyglet and moderngl are optional
(``pip install 'latency-lab[window]'``) and imported only when a window is made; a machine
with no display raises :class:`DisplayUnavailable`, whose message says what to set or install.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError, SetupError
from renderer_sim._optional import WINDOW_HINT, require
from renderer_sim.frames import check_frame, fit_rect
from renderer_sim.sinks import Clock, PresentInfo

__all__ = ["DisplayUnavailable", "Window", "key_name", "ust_to_host_ns"]

_DISPLAY_HINT = "set DISPLAY to an X server, or run under xvfb-run (apt-get install xvfb)"


class DisplayUnavailable(SetupError):
    """No display to open a window on (no X server, DISPLAY unset or wrong).

    A :class:`~renderer_sim.SetupError` (and so a ``RuntimeError``); the message says what to
    set or install, e.g. ``no X display: DISPLAY is not set; set DISPLAY to an X server, or
    run under xvfb-run (apt-get install xvfb)``.
    """


def _import_pyglet() -> ModuleType:
    """Import pyglet (and pyglet.window) without its shadow window.

    pyglet makes a hidden "shadow" window with its own GL context when ``pyglet.window`` is
    first imported, so that later contexts can share objects with it. This module needs no
    sharing (moderngl draws in each window's own context), and the shadow window would make
    the import itself fail without a display -- as a bare NoSuchDisplayException instead of
    :class:`DisplayUnavailable` -- and cost one more X window. So the option is turned off
    before the first import; where pyglet.window is already imported, it stays as it is.
    """
    pyglet = require("pyglet", "pyglet", WINDOW_HINT, "Window")
    if "pyglet.window" not in sys.modules:
        pyglet.options["shadow_window"] = False
    # Optional and heavy, and the option above must be set first: imported here, not at the top.
    import pyglet.window
    import pyglet.window.key

    return pyglet


def key_name(symbol: int) -> str:
    """A stable name for a pyglet key symbol.

    Parameters
    ----------
    symbol : int
        A ``pyglet.window.key`` constant, as ``on_key_press`` receives it.

    Returns
    -------
    str
        pyglet's name for the key in lower case, with the underscore of the digit keys
        dropped: ``key._1`` -> ``"1"``, ``key.LEFT`` -> ``"left"``, ``key.RIGHT`` ->
        ``"right"``, ``key.ESCAPE`` -> ``"escape"``, ``key.SPACE`` -> ``"space"``,
        ``key.A`` -> ``"a"``, ``key.NUM_1`` -> ``"num_1"``, ``key.ENTER`` (Return) ->
        ``"enter"``. A symbol pyglet has no name for becomes its hex code, e.g.
        ``"0x1008ff13"``.
    """
    pyglet = _import_pyglet()
    name = pyglet.window.key.symbol_string(int(symbol))
    if name.startswith("_") and name[1:].isdigit():
        return name[1:]
    if name.isdigit():  # pyglet's fallback for unknown symbols: the decimal number
        return f"0x{int(symbol):x}"
    return name.lower()


_VERTEX_SHADER = """
#version 330 core
in vec2 in_pos;
uniform float v_sign;  // 1: frame row 0 is texture row 0 (an upload); -1: GL's rows (a target)
out vec2 uv;
void main() {
    // Frame row 0 (the top) is texture row 0: v runs from 0 at the top to 1 at the bottom.
    uv = vec2((in_pos.x + 1.0) * 0.5, (1.0 - v_sign * in_pos.y) * 0.5);
    gl_Position = vec4(in_pos, 0.0, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330 core
uniform sampler2D tex;
in vec2 uv;
out vec4 colour;
void main() {
    colour = vec4(texture(tex, uv).rgb, 1.0);
}
"""


def ust_to_host_ns(ust_us: int, clock_now_ns: int, monotonic_now_ns: int) -> int:
    """An OML_sync_control UST (microseconds of CLOCK_MONOTONIC, as Mesa's DRI drivers report
    it) on a window's clock: ``ust * 1000`` moved by the clock's offset from
    ``time.monotonic_ns`` (zero for the default clock), both read at the same moment."""
    return int(ust_us) * 1000 + (int(clock_now_ns) - int(monotonic_now_ns))


def _oml_sync_values(context: Any) -> Any:
    """``(glXGetSyncValuesOML, display, drawable)`` of a pyglet GLX context, or None where
    the X server's GLX has no GLX_OML_sync_control (Xvfb has none) or anything is missing."""
    try:
        from pyglet.gl import glx_info

        dpy = context.x_display
        if not glx_info.GLXInfo(dpy).have_extension("GLX_OML_sync_control"):
            return None
        lib = ctypes.CDLL("libGL.so.1")
        get = lib.glXGetProcAddressARB
        get.restype, get.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
        addr = get(b"glXGetSyncValuesOML")
        drawable = context.glx_window or context.canvas.x_window
        if not addr or not drawable:
            return None
        i64 = ctypes.POINTER(ctypes.c_int64)
        fn = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_ulong, i64, i64, i64)(addr)
        return fn, ctypes.cast(dpy, ctypes.c_void_p), int(drawable)
    except Exception:  # no GLX, an old pyglet: there is no vblank timestamp to read
        return None


class Window:
    """A real window that presents frames, via pyglet (window, events) and moderngl (GL).

    Parameters
    ----------
    width, height : int, optional
        Window size, pixels. Required for a windowed window. With ``fullscreen=True`` they
        may be omitted (the screen keeps its mode and the window covers it); given, pyglet
        switches the screen to the closest mode.
    title : str, optional
        Window title (what ``xdotool search --name`` finds); default ``"latency-lab"``.
    vsync : bool, optional
        Synchronise buffer swaps to the vertical blank; default True.
    fullscreen : bool, optional
        Cover the whole screen; default False.
    screen : int, optional
        Index of the screen among pyglet's screens; default the default screen.
    finish : bool, optional
        After the swap, wait for the GL pipeline to drain (``glFinish``), so that
        ``t_flip_done_ns`` is when the swap actually happened rather than when the driver
        queued it; default True. Most drivers return from the swap at once and block only
        a frame or two later, so without this the timestamps say little.
    clock : callable, optional
        Monotonic clock in ns for every timestamp; default :func:`time.monotonic_ns`.

    Raises
    ------
    RendererInputError
        If an argument is invalid (a size, the title, a screen that does not exist).
    DisplayUnavailable
        If no display can be opened (no X server, DISPLAY unset or wrong).
    MissingDependencyError
        If pyglet or moderngl is missing (an ``ImportError`` too).

    Notes
    -----
    :meth:`present` uploads the frame as a texture (grey frames as one channel shown as
    R = G = B, RGB as RGB; unpack alignment 1, so any width works) and draws it on a
    full-window quad with nearest-neighbour sampling, scaled to fit with its aspect ratio
    kept and black bars around (:func:`fit_rect`). Then it swaps buffers, and with vsync the
    swap waits for the monitor's refresh. Window events are dispatched after each present
    (and by :meth:`dispatch_events`), so key callbacks run inside ``present`` and their
    timestamps are when the event was dispatched -- up to one present after the key went
    down, not the moment it did.

    Pressing Escape or closing the window sets :attr:`has_exit` (pyglet's default
    handlers); the window stays open until :meth:`close`.

    GPU timing uses two GL timestamp queries (``glQueryCounter``, ARB_timer_query, core in
    GL 3.3) around the upload and draw, read as 64-bit results after the swap;
    :attr:`timer_queries` says whether they are available. moderngl's own
    ``ctx.query(time=True)`` is not used: its ``elapsed`` is read as a 32-bit value, and on
    llvmpipe the first query reads 0xFFFFFFFF.

    Use one thread: pyglet and GL contexts belong to the thread that made them.
    """

    def __init__(self, width: int | None = None, height: int | None = None, *,
                 title: str = "latency-lab", vsync: bool = True, fullscreen: bool = False,
                 screen: int | None = None, finish: bool = True,
                 clock: Clock = time.monotonic_ns):
        for name, v in (("width", width), ("height", height)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer)
                                  or v < 1):
                raise RendererInputError(f"{name} must be a positive integer, got {v!r}")
        if not fullscreen and (width is None or height is None):
            raise RendererInputError("width and height are required unless fullscreen=True")
        if (width is None) != (height is None):
            raise RendererInputError("width and height must be given together")
        if not isinstance(title, str):
            raise RendererInputError(f"title must be a str, got {title!r}")
        self._clock = clock
        self._finish = bool(finish)
        self._key_callbacks: list[Callable[[str, int], object]] = []
        self._closed = False
        self._count = 0
        # pyglet's window and moderngl's objects: imported at run time, untyped to mypy.
        self._win: Any = None
        self._queries: Any = None
        self._texture: Any = None
        self._texture_key: tuple[int, int, int] | None = None
        self._target: Any = None  # (texture, framebuffer) of frame_target
        self._target_key: tuple[int, int, int] | None = None

        pyglet = _import_pyglet()
        moderngl = require("moderngl", "moderngl", WINDOW_HINT, "Window")
        self._gl = pyglet.gl
        self._mgl = moderngl
        self._key_name = key_name

        where = os.environ.get("DISPLAY")
        try:
            display = pyglet.display.get_display()
            screens = display.get_screens()
            if screen is not None and not 0 <= screen < len(screens):
                raise RendererInputError(f"screen must be in 0..{len(screens) - 1}, got "
                                         f"{screen!r}")
            scr = screens[screen] if screen is not None else display.get_default_screen()
            self._win = pyglet.window.Window(
                width=None if width is None else int(width),
                height=None if height is None else int(height),
                caption=title, vsync=bool(vsync), fullscreen=bool(fullscreen),
                display=display, screen=scr, visible=True)
        except Exception as exc:
            # pyglet has one NoSuchDisplayException per backend (pyglet.display.xlib's is not
            # pyglet.window's), so match it by name.
            if type(exc).__name__ != "NoSuchDisplayException":
                raise
            if sys.platform.startswith("linux") and not where:
                msg = "no X display: DISPLAY is not set"
            else:
                msg = f"cannot open display {where!r} ({exc})"
            raise DisplayUnavailable(f"{msg}; {_DISPLAY_HINT}") from exc

        try:
            self._win.switch_to()
            self._init_gl()
        except BaseException:
            self._release_gl()
            self._win.close()
            raise
        self._oml = _oml_sync_values(self._win.context)
        self._handlers = {"on_key_press": self._on_key_press}
        self._win.push_handlers(**self._handlers)

    # ---- GL setup and teardown

    def _init_gl(self) -> None:
        mgl = self._mgl
        ctx = mgl.create_context()
        self._ctx = ctx
        self._prog = ctx.program(vertex_shader=_VERTEX_SHADER,
                                 fragment_shader=_FRAGMENT_SHADER)
        quad = np.array([-1.0, -1.0, 1.0, -1.0, -1.0, 1.0, 1.0, 1.0], dtype="f4")
        self._vbo = ctx.buffer(quad.tobytes())
        self._vao = ctx.vertex_array(self._prog, [(self._vbo, "2f", "in_pos")])
        self._max_texture = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        self._renderer = str(ctx.info.get("GL_RENDERER", ""))
        # Timer queries: GL 3.3 core or ARB_timer_query, with a counter of some bits.
        gl = self._gl
        self._timer = False
        if ctx.version_code >= 330 or "GL_ARB_timer_query" in ctx.extensions:
            bits = gl.GLint(0)
            gl.glGetQueryiv(gl.GL_TIMESTAMP, gl.GL_QUERY_COUNTER_BITS, ctypes.byref(bits))
            if bits.value > 0:
                ids = (gl.GLuint * 2)()
                gl.glGenQueries(2, ids)
                self._queries = ids
                self._timer = True

    def _release_gl(self) -> None:
        if self._texture is not None:
            self._texture.release()
            self._texture = None
        self._release_target()
        for name in ("_vao", "_vbo", "_prog"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)
        if self._queries is not None:
            self._gl.glDeleteQueries(2, self._queries)
            self._queries = None

    # ---- properties

    @property
    def has_exit(self) -> bool:
        """True once the user asked to close (Escape, the close button) or after close()."""
        return self._closed or bool(self._win.has_exit)

    @property
    def size(self) -> tuple[int, int]:
        """Framebuffer ``(width, height)``, pixels (what frames are fitted into)."""
        w, h = self._win.get_framebuffer_size()
        return int(w), int(h)

    @property
    def count(self) -> int:
        """Number of frames presented so far."""
        return self._count

    @property
    def refresh_hz(self) -> float | None:
        """The screen's refresh rate as pyglet reports it (its mode's rate), Hz, or None.

        None where pyglet reports no rate, as under Xvfb (rate 0).
        """
        try:
            rate = self._win.screen.get_mode().rate
        except Exception:  # pyglet backends raise various things where modes are unknown
            return None
        return float(rate) if rate else None

    @property
    def vsync(self) -> bool:
        """Whether buffer swaps wait for the vertical blank (see :meth:`set_vsync`)."""
        return bool(self._win.vsync)

    def set_vsync(self, on: bool) -> None:
        """Turn swap synchronisation on or off.

        Off, a swap replaces the picture at once, wherever the monitor's raster is: on a
        real display it tears there, which is what beam-raced frameslices use (each present
        swaps a whole frame whose lines below the raster are the new slice's). Under Xvfb
        there is no raster and nothing tears.
        """
        if self._closed:
            raise RuntimeError("Window is closed")
        self._win.set_vsync(bool(on))

    @property
    def timer_queries(self) -> bool:
        """Whether GL timestamp queries (ARB_timer_query / GL_TIMESTAMP) are available."""
        return self._timer

    @property
    def gl_renderer(self) -> str:
        """GL_RENDERER of the window's context, e.g. ``"llvmpipe (LLVM 15.0.6, 256 bits)"``."""
        return self._renderer

    # ---- events

    def on_key(self, callback: Callable[[str, int], object]) -> Callable[[str, int], object]:
        """Register ``callback(name, t_ns)`` for key presses; returns it (a decorator too).

        ``name`` is :func:`key_name` of the key (``"1"``, ``"left"``, ``"escape"``, ...) and
        ``t_ns`` the clock when the event was dispatched. Callbacks run in registration
        order, inside :meth:`present` or :meth:`dispatch_events`.
        """
        if not callable(callback):
            raise RendererInputError(f"callback must be callable, got {callback!r}")
        self._key_callbacks.append(callback)
        return callback

    def _on_key_press(self, symbol: int, modifiers: int) -> None:
        t_ns = self._clock()
        name = self._key_name(symbol)
        for cb in list(self._key_callbacks):
            cb(name, t_ns)
        # Returning None lets pyglet's default handler run too (Escape sets has_exit).

    def dispatch_events(self) -> None:
        """Process pending window events (keys, close requests) now."""
        if not self._closed:
            self._win.dispatch_events()

    # ---- presenting

    def _upload(self, frame: np.ndarray) -> Any:
        h, w = frame.shape[:2]
        comps = 1 if frame.ndim == 2 else 3
        if max(w, h) > self._max_texture:
            raise RendererInputError(f"frame is larger than the GL texture limit "
                             f"{self._max_texture}, got {frame.shape}")
        key = (w, h, comps)
        if self._texture_key != key:
            if self._texture is not None:
                self._texture.release()
            tex = self._ctx.texture((w, h), comps, alignment=1)
            tex.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            tex.repeat_x = False
            tex.repeat_y = False
            if comps == 1:
                tex.swizzle = "RRR1"
            self._texture = tex
            self._texture_key = key
        self._texture.write(frame, alignment=1)
        return self._texture

    # ---- drawing in the window's context (a renderer's GL kernel, no readback)

    def last_vblank(self) -> tuple[int, int] | None:
        """The display's last vertical blank from the driver: ``(t_ns, count)``, the host
        time (this window's clock) at which it ended -- the first visible line's scan-out
        -- and the driver's count of vblanks (MSC), from GLX_OML_sync_control's
        ``glXGetSyncValuesOML``. None where the driver has no such timestamps (Xvfb), so
        that a caller fits present times instead."""
        if self._oml is None or self._closed:
            return None
        fn, dpy, drawable = self._oml
        ust, msc, sbc = ctypes.c_int64(), ctypes.c_int64(), ctypes.c_int64()
        if not fn(dpy, drawable, ctypes.byref(ust), ctypes.byref(msc), ctypes.byref(sbc)) \
                or ust.value <= 0:
            return None
        return ust_to_host_ns(ust.value, self._clock(), time.monotonic_ns()), int(msc.value)

    @property
    def gl_context(self) -> Any:
        """The window's moderngl context: give it to a renderer (``JITRenderer(gl_ctx=)``) so
        that its GL kernel draws into :meth:`frame_target` in place."""
        return self._ctx

    def _release_target(self) -> None:
        if self._target is not None:
            for obj in reversed(self._target):
                obj.release()
            self._target = None
            self._target_key = None

    def frame_target(self, width: int, height: int, comps: int = 1) -> Any:
        """An offscreen framebuffer the size of the frames, in the window's context, kept
        between presents (remade, black, when the size or channels change): a renderer's GL
        kernel draws lines into it (:meth:`renderer_sim.gl_kernel.GLKernel.draw_to`, raster
        line 0 at the top) and :meth:`present_target` shows it. RGBA8; a grey frame
        (``comps=1``) is its red channel, shown as R = G = B; otherwise R, G, B."""
        if self._closed:
            raise RuntimeError("Window is closed")
        if comps not in (1, 3):
            raise RendererInputError(f"comps must be 1 or 3, got {comps!r}")
        w, h = int(width), int(height)
        if not (0 < w <= self._max_texture and 0 < h <= self._max_texture):
            raise RendererInputError(f"a frame target must be within the GL texture limit "
                                     f"{self._max_texture}, got {w}x{h}")
        key = (w, h, comps)
        if self._target_key != key:
            self._release_target()
            self._win.switch_to()
            tex = self._ctx.texture((w, h), 4)
            tex.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            tex.repeat_x = tex.repeat_y = False
            tex.swizzle = "RRR1" if comps == 1 else "RGB1"
            fbo = self._ctx.framebuffer(color_attachments=[tex])
            fbo.clear(0.0, 0.0, 0.0, 0.0)
            self._target, self._target_key = (tex, fbo), key
        return self._target[1]

    def read_target(self) -> np.ndarray:
        """The frame target's pixels as a frame: (H, W) uint8 for grey, (H, W, 3) for
        colour, rows top to bottom (for tests and checks; a present needs no readback)."""
        if self._target is None or self._target_key is None:
            raise RuntimeError("no frame target: call frame_target first")
        w, h, comps = self._target_key
        self._win.switch_to()
        data = self._target[1].read(components=4)  # normalised 8-bit: dtype "f1"
        px = np.frombuffer(data, dtype=np.uint8).reshape(h, w, 4)[::-1]
        return np.ascontiguousarray(px[..., 0] if comps == 1 else px[..., :3])

    def present_target(self) -> PresentInfo:
        """Show the frame target (:meth:`frame_target`) as :meth:`present` shows a frame:
        scaled to fit, swapped, timed. The GPU time covers showing it, not drawing it."""
        t_submit = self._clock()
        if self._closed:
            raise RuntimeError("Window is closed")
        if self._target is None or self._target_key is None:
            raise RuntimeError("no frame target: call frame_target first")
        self._win.switch_to()
        if self._timer:
            self._gl.glQueryCounter(self._queries[0], self._gl.GL_TIMESTAMP)
        w, h, _ = self._target_key
        return self._show(self._target[0], w, h, t_submit, -1.0)

    def present(self, frame: np.ndarray) -> PresentInfo:
        """Draw a frame, swap buffers, dispatch events.

        Parameters
        ----------
        frame : (H, W) or (H, W, 3) uint8 ndarray
            The frame, rows top to bottom.

        Returns
        -------
        PresentInfo
            Host timestamps of the submit and of the swap (and the pipeline drain, with
            ``finish``), and the GPU's draw time and completion time where timer queries
            are available.

        Raises
        ------
        RendererInputError
            If ``frame`` is not a valid frame or exceeds the GL texture size limit.
        RuntimeError
            If the window is closed.
        """
        t_submit = self._clock()
        if self._closed:
            raise RuntimeError("Window is closed")
        frame = check_frame(frame)
        gl = self._gl
        self._win.switch_to()
        if self._timer:
            gl.glQueryCounter(self._queries[0], gl.GL_TIMESTAMP)
        tex = self._upload(frame)
        h, w = frame.shape[:2]
        return self._show(tex, w, h, t_submit, 1.0)

    def _show(self, tex: Any, w: int, h: int, t_submit: int, v_sign: float) -> PresentInfo:
        """Draw ``tex`` (a w x h frame) on the window, swap, time it, dispatch events."""
        gl, ctx = self._gl, self._ctx
        fb_w, fb_h = self.size
        x, y, dw, dh = fit_rect(w, h, fb_w, fb_h)
        screen = ctx.screen
        screen.use()
        ctx.disable(self._mgl.BLEND | self._mgl.DEPTH_TEST | self._mgl.CULL_FACE)
        screen.viewport = (0, 0, fb_w, fb_h)
        screen.clear(0.0, 0.0, 0.0, 1.0)
        screen.viewport = (x, fb_h - y - dh, dw, dh)  # GL's origin is the bottom left
        tex.use(0)
        self._prog["v_sign"] = v_sign
        self._vao.render(self._mgl.TRIANGLE_STRIP)
        if self._timer:
            gl.glQueryCounter(self._queries[1], gl.GL_TIMESTAMP)
        self._win.flip()
        if self._finish:
            ctx.finish()
        t_done = self._clock()
        gpu_elapsed = t_gpu_done = None
        if self._timer:
            gpu_elapsed, t_gpu_done = self._read_timer()
        info = PresentInfo(self._count, t_submit, t_done, gpu_elapsed, t_gpu_done)
        self._count += 1
        self._win.dispatch_events()
        return info

    def _read_timer(self) -> tuple[int | None, int | None]:
        gl = self._gl
        result = gl.GLuint64(0)
        gl.glGetQueryObjectui64v(self._queries[0], gl.GL_QUERY_RESULT, ctypes.byref(result))
        begin = result.value
        gl.glGetQueryObjectui64v(self._queries[1], gl.GL_QUERY_RESULT, ctypes.byref(result))
        end = result.value
        now = gl.GLint64(0)
        gl.glGetInteger64v(gl.GL_TIMESTAMP, ctypes.byref(now))
        t_now = self._clock()
        if end < begin or begin == 0:
            return None, None
        return int(end - begin), int(end - now.value + t_now)

    def read_pixels(self) -> np.ndarray:
        """Read back what the window shows.

        Returns
        -------
        (H, W, 3) uint8 ndarray
            The window's pixels, rows top to bottom, of size :attr:`size`.

        Notes
        -----
        Meant for tests and diagnostics. Under X11 the pixels come from the X server
        (``XGetImage`` of the GL drawable, after ``glFinish`` and ``XSync``): what the swap
        actually put in the window, on screen. The window must be unobscured and inside the
        screen. Elsewhere they come from GL's front buffer. GL's front buffer is not used
        under X11 because Mesa's software rasteriser (llvmpipe under Xvfb) reads it as black.
        """
        if self._closed:
            raise RuntimeError("Window is closed")
        self._win.switch_to()
        self._ctx.finish()
        canvas = getattr(self._win, "canvas", None)
        if canvas is not None and hasattr(canvas, "x_window"):
            return self._read_x11(canvas)
        return self._read_gl_front()

    def _read_x11(self, canvas: Any) -> np.ndarray:
        # pyglet's Xlib bindings: optional (pyglet) and only where X11 is the backend.
        from pyglet.libs.x11 import xlib

        w, h = self.size
        xdisplay = canvas.display._display  # the X connection, a Display*
        xlib.XSync(xdisplay, False)
        all_planes = ctypes.c_ulong(-1).value
        image = xlib.XGetImage(xdisplay, canvas.x_window, 0, 0, w, h, all_planes,
                               xlib.ZPixmap)
        if not image:
            raise RuntimeError("XGetImage failed: the window must be mapped, unobscured and "
                               "inside the screen to be read back")
        try:
            im = image.contents
            # XImage.data is declared c_char_p (bytes up to the first NUL): take the pointer.
            data_ptr = ctypes.c_void_p.from_address(
                ctypes.addressof(im) + type(im).data.offset).value
            if data_ptr is None:
                raise RuntimeError("XGetImage returned an image without pixel data")
            bpp, stride = im.bits_per_pixel, im.bytes_per_line
            masks = (im.red_mask, im.green_mask, im.blue_mask)
            if bpp not in (24, 32) or sorted(masks) != [0xFF, 0xFF00, 0xFF0000]:
                raise RuntimeError(f"cannot read back an X visual of {bpp} bits per pixel "
                                   f"with masks {[hex(m) for m in masks]}")
            raw = np.frombuffer(ctypes.string_at(data_ptr, stride * h), dtype=np.uint8)
            nbytes = bpp // 8
            pixels = raw.reshape(h, stride)[:, :w * nbytes].reshape(h, w, nbytes)
            # Byte k of a pixel holds bits 8k..8k+7 (LSBFirst) or the reverse (MSBFirst).
            lsb_first = im.byte_order == xlib.LSBFirst
            out = np.empty((h, w, 3), dtype=np.uint8)
            for c, mask in enumerate(masks):
                k = (mask.bit_length() - 1) // 8
                out[:, :, c] = pixels[:, :, k if lsb_first else nbytes - 1 - k]
            return out
        finally:
            xlib.XFree(data_ptr)
            xlib.XFree(image)

    def _read_gl_front(self) -> np.ndarray:
        gl = self._gl
        fb_w, fb_h = self.size
        out = np.empty((fb_h, fb_w, 3), dtype=np.uint8)
        old_align = gl.GLint(4)
        gl.glGetIntegerv(gl.GL_PACK_ALIGNMENT, ctypes.byref(old_align))
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, 0)
        gl.glReadBuffer(gl.GL_FRONT)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        try:
            gl.glReadPixels(0, 0, fb_w, fb_h, gl.GL_RGB, gl.GL_UNSIGNED_BYTE,
                            out.ctypes.data_as(ctypes.POINTER(gl.GLubyte)))
        finally:
            gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, old_align.value)
            gl.glReadBuffer(gl.GL_BACK)
        return np.ascontiguousarray(out[::-1])

    def close(self) -> None:
        """Release the GL objects and close the window; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._win.remove_handlers(**getattr(self, "_handlers", {}))
            self._win.switch_to()
            self._release_gl()
        finally:
            self._win.close()

    def __enter__(self) -> Window:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
