"""Exceptions raised by the renderer_sim package (the JIT simulator and mixed reality).

Library code raises; only the CLI chooses exit codes. As in :mod:`tracker._errors`, an error
that means "the input you gave is wrong" derives from ``ValueError`` (or ``FileNotFoundError``
for a missing input file, ``FileExistsError`` for an output that would overwrite a file) as
well as :class:`RendererError`, so callers can catch it by meaning. :class:`SetupError` means
the machine lacks something (a display, OpenGL, an optional package); its message says what to
install or set. A missing optional package is a :class:`MissingDependencyError`, which is an
``ImportError`` too.
"""

from __future__ import annotations

__all__ = [
    "MissingDependencyError",
    "RendererError",
    "RendererFileExistsError",
    "RendererFileNotFoundError",
    "RendererInputError",
    "SetupError",
]


class RendererError(Exception):
    """Base class of every error the renderer_sim package raises on purpose."""


class RendererInputError(RendererError, ValueError):
    """A parameter, scene, light field, mode or file given to the renderer is invalid."""


class RendererFileNotFoundError(RendererError, FileNotFoundError):
    """An input file named by the user (a scene, mesh, probe, video or light field) is missing."""


class RendererFileExistsError(RendererError, FileExistsError):
    """An output file (a PNG of a sequence, a video) exists and overwriting was not asked for."""


class SetupError(RendererError, RuntimeError):
    """This machine lacks a display, an OpenGL driver or an optional package the call needs."""


class MissingDependencyError(SetupError, ImportError):
    """An optional package the call needs is not installed; the message names the extra."""
