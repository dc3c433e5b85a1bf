"""renderer_sim: the fixed-timestep simulator of the just-in-time light-field renderer.

A software twin of the hardware in the paper: a 1-axis light field (:class:`LightField`) is
scanned out at the pixel clock of a video mode (:class:`VideoMode`), and at each horizontal
sync the renderer latches the newest coefficients ``s(x) = s0 + ds·x`` that the host loop
(:class:`HostLoop`) has computed from the pose timeline (:class:`PoseTimeline`), exactly in
the hardware's fixed point (:class:`FixedPoint`). :class:`JITRenderer` renders frames with a
per-line log and metrics (latency, registration error, swim), or metrics only.
:class:`JITRenderer2` does the same for a 2-axis light field (:class:`LightField2`, vertical
parallax), latching ``t`` beside ``s``.

``renderer_sim`` imports no ``tracker``: its input is arrays of ``t_ns`` and eye positions.
Frames go out through :mod:`renderer_sim.display` (PNG sequences, video, a real window).
Errors raised on purpose derive from :class:`RendererError`: :class:`RendererInputError` (a
``ValueError``) for bad input, :class:`SetupError` for what the machine lacks.
"""

from renderer_sim._errors import (
    MissingDependencyError,
    RendererError,
    RendererFileExistsError,
    RendererFileNotFoundError,
    RendererInputError,
    SetupError,
)
from renderer_sim.geometry import FixedPoint, eye_coefficients, quantize_line
from renderer_sim.lightfield import LightField, LightFieldGeometry, synthetic_lightfield
from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2, synthetic_lightfield2
from renderer_sim.live import LiveRenderer, PoseBuffer
from renderer_sim.simulator import FrameResult, JITRenderer, LineLog, RenderConfig, intensity_rmse
from renderer_sim.simulator2 import JITRenderer2, LineLog2
from renderer_sim.timeline import HostLoop, Policy, PoseTimeline, parse_policy
from renderer_sim.timing import MODES, VGA_60, VGA_60_PAPER, VideoMode, get_mode

__all__ = [
    "MODES",
    "VGA_60",
    "VGA_60_PAPER",
    "FixedPoint",
    "FrameResult",
    "HostLoop",
    "JITRenderer",
    "JITRenderer2",
    "LightField",
    "LightField2",
    "LightFieldGeometry",
    "LightFieldGeometry2",
    "LineLog",
    "LineLog2",
    "LiveRenderer",
    "MissingDependencyError",
    "Policy",
    "PoseBuffer",
    "PoseTimeline",
    "RenderConfig",
    "RendererError",
    "RendererFileExistsError",
    "RendererFileNotFoundError",
    "RendererInputError",
    "SetupError",
    "VideoMode",
    "eye_coefficients",
    "get_mode",
    "intensity_rmse",
    "parse_policy",
    "quantize_line",
    "synthetic_lightfield",
    "synthetic_lightfield2",
]
