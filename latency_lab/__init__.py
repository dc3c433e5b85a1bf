"""latency_lab: the application that wires tracker, renderer_sim, protocols and analysis."""

from latency_lab._version import __version__

__all__ = ["__version__"]
