"""analysis: trial logs into thresholds, fits, figures and reports.

The package lands with its own issue; it builds on ``protocols`` only.
"""

__all__: list[str] = []
