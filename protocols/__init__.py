"""protocols: staircases, 2IFC trials, observers and the crash-safe session runner.

The package lands with its own issue; it is a pure library that imports no renderer.
"""

__all__: list[str] = []
