"""latency_lab: the application that wires tracker, renderer_sim, protocols and analysis.

Where things live (one rule: a module is named for what it holds):

* :mod:`latency_lab.cli`: the ``latency-lab`` parser, its table of subcommands and the one
  table that maps errors to exit codes; :mod:`latency_lab.errors`: the app's own error,
  :class:`~latency_lab.errors.CLIError`, and how a bad user path becomes one.
* :mod:`latency_lab.commands`: one module per subcommand, named for it (``analyze``,
  ``bench``, ``demo``, ``render``, ``replay``, ``session``, ``simulate``, ``tracker``): its
  arguments and the job it runs.
* :mod:`latency_lab.bench`: the benchmark rows that ``bench`` runs, one module per part of
  the platform measured (``analysis``, ``mixed_reality``, ``protocols``, ``renderer``,
  ``tracker``).
* Top level, the wiring that is not a subcommand, each module named for its concept:
  :mod:`~latency_lab.pipeline` (one interval through the delay line and the JIT simulator,
  in simulated time), :mod:`~latency_lab.pump` (live tracker samples to delayed poses, pure),
  :mod:`~latency_lab.live` (the live session's presenter and tracker reader),
  :mod:`~latency_lab.sweep` (design sweeps on dask.distributed) and
  :mod:`~latency_lab.progress` (progress bars).
"""

from latency_lab._version import __version__

__all__ = ["__version__"]
