"""Optional packages: import one when a feature first needs it, or say how to install it.

The video writer and reader need imageio-ffmpeg, the window pyglet and moderngl. None of them
is imported when :mod:`renderer_sim` or :mod:`renderer_sim.display` is, so the simulator runs
without them; :func:`require` imports one at the point of use, and a missing one raises
:class:`~renderer_sim.MissingDependencyError` (an ``ImportError`` and a set-up error) with the
line that installs it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from renderer_sim._errors import MissingDependencyError

__all__ = ["VIDEO_HINT", "WINDOW_HINT", "require"]

VIDEO_HINT = "pip install 'latency-lab[video]'"
WINDOW_HINT = "pip install 'latency-lab[window]'"


def require(module: str, package: str, hint: str, what: str) -> ModuleType:
    """Import ``module``, or raise naming ``package`` and how to install it.

    Parameters
    ----------
    module : str
        The module to import, e.g. ``"imageio_ffmpeg"``.
    package : str
        Its distribution's name, e.g. ``"imageio-ffmpeg"``.
    hint : str
        The command that installs it, e.g. :data:`VIDEO_HINT`.
    what : str
        What needs it, for the message, e.g. ``"VideoWriter"``.

    Raises
    ------
    MissingDependencyError
        ``"{what} needs {package}, which is not installed: {hint}"``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"{what} needs {package}, which is not installed: {hint}") from exc
