"""A small region of the X screen read through ctypes on libX11 (``XGetImage`` of the root).

The photodiode emulator's eye: one X connection kept open, one ``XGetImage`` per poll of a
few pixels (tens of µs on a local server). No Python X library is needed, only libX11.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from typing import Any

import numpy as np

from tracker._errors import TrackerError, TrackerInputError

__all__ = ["ScreenRegion", "ScreenUnavailable"]

_ZPIXMAP = 2
_LSB_FIRST = 0


class ScreenUnavailable(TrackerError, RuntimeError):
    """No X display to watch (DISPLAY unset or wrong, or libX11 missing)."""


class _XImage(ctypes.Structure):
    _fields_ = [("width", ctypes.c_int), ("height", ctypes.c_int), ("xoffset", ctypes.c_int),
                ("format", ctypes.c_int), ("data", ctypes.c_void_p),
                ("byte_order", ctypes.c_int), ("bitmap_unit", ctypes.c_int),
                ("bitmap_bit_order", ctypes.c_int), ("bitmap_pad", ctypes.c_int),
                ("depth", ctypes.c_int), ("bytes_per_line", ctypes.c_int),
                ("bits_per_pixel", ctypes.c_int), ("red_mask", ctypes.c_ulong),
                ("green_mask", ctypes.c_ulong), ("blue_mask", ctypes.c_ulong)]


_ERROR_HANDLER = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
_x_errors = [0]


@_ERROR_HANDLER
def _on_x_error(display: Any, event: Any) -> int:  # an X error must not end the process
    _x_errors[0] += 1
    return 0


def _libx11() -> Any:
    name = ctypes.util.find_library("X11") or "libX11.so.6"
    try:
        lib = ctypes.CDLL(name)
    except OSError as e:
        raise ScreenUnavailable(f"libX11 is not installed ({e}); apt-get install libx11-6") \
            from None
    lib.XOpenDisplay.restype = ctypes.c_void_p
    lib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    lib.XDefaultRootWindow.restype = ctypes.c_ulong
    lib.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    lib.XDefaultScreen.argtypes = [ctypes.c_void_p]
    lib.XDisplayWidth.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.XDisplayHeight.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.XGetImage.restype = ctypes.POINTER(_XImage)
    lib.XGetImage.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_int,
                              ctypes.c_uint, ctypes.c_uint, ctypes.c_ulong, ctypes.c_int]
    lib.XFree.argtypes = [ctypes.c_void_p]
    lib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    lib.XSetErrorHandler.argtypes = [_ERROR_HANDLER]
    lib.XSetErrorHandler.restype = ctypes.c_void_p
    return lib


class ScreenRegion:
    """The pixels of ``(x, y, width, height)`` of the X screen, read on demand.

    Raises
    ------
    ScreenUnavailable
        If no X display can be opened.
    TrackerInputError
        If the region is empty or not inside the screen (the message names ``--region``).
    """

    def __init__(self, x: int, y: int, width: int, height: int,
                 display: str | None = None):
        self._lib = _libx11()
        where = display if display is not None else os.environ.get("DISPLAY")
        if not where:
            raise ScreenUnavailable("no X display: DISPLAY is not set; set DISPLAY to the X "
                                    "server the window is on")
        self._dpy = self._lib.XOpenDisplay(where.encode())
        if not self._dpy:
            raise ScreenUnavailable(f"cannot open X display {where!r}; set DISPLAY to the X "
                                    "server the window is on")
        self._lib.XSetErrorHandler(_on_x_error)
        scr = self._lib.XDefaultScreen(self._dpy)
        sw, sh = self._lib.XDisplayWidth(self._dpy, scr), self._lib.XDisplayHeight(self._dpy, scr)
        if width < 1 or height < 1 or x < 0 or y < 0 or x + width > sw or y + height > sh:
            self.close()
            raise TrackerInputError(f"--region {x},{y},{width},{height} is not inside the "
                                    f"{sw}x{sh} screen of {where}; give X,Y,W,H within it")
        self.region = (int(x), int(y), int(width), int(height))
        self._root = self._lib.XDefaultRootWindow(self._dpy)

    def mean(self) -> float:
        """Mean brightness of the region, 0..255 (the mean of R, G and B)."""
        x, y, w, h = self.region
        img = self._lib.XGetImage(self._dpy, self._root, x, y, w, h, ctypes.c_ulong(-1).value,
                                  _ZPIXMAP)
        if not img:
            raise ScreenUnavailable("XGetImage failed on the X screen; is the display still "
                                    "there?")
        try:
            im = img.contents
            bpp, stride = im.bits_per_pixel, im.bytes_per_line
            raw = np.frombuffer(ctypes.string_at(im.data, stride * h), dtype=np.uint8)
            if bpp not in (24, 32):
                raise ScreenUnavailable(f"cannot read an X visual of {bpp} bits per pixel")
            nb = bpp // 8
            px = raw.reshape(h, stride)[:, :w * nb].reshape(h, w, nb)
            masks = (im.red_mask, im.green_mask, im.blue_mask)
            lsb = im.byte_order == _LSB_FIRST
            total = 0.0
            for m in masks:
                k = (int(m).bit_length() - 1) // 8
                total += float(px[:, :, k if lsb else nb - 1 - k].mean())
            return total / 3.0
        finally:
            if img.contents.data:
                self._lib.XFree(img.contents.data)
            self._lib.XFree(img)

    def close(self) -> None:
        if getattr(self, "_dpy", None):
            self._lib.XCloseDisplay(self._dpy)
            self._dpy = None
