"""renderer_sim: the fixed-timestep simulator of the just-in-time light-field renderer.

The simulator itself lands with its own issue. The package exists now so that the layout of
import packages is fixed: it takes a pose timeline (arrays of ``t_ns`` and eye positions) and
never imports ``tracker``.
"""

__all__: list[str] = []
