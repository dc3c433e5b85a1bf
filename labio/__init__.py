"""labio: the file-writing primitives every latency-lab package shares.

The bottom layer of the project: it imports nothing from the other packages, so the four
libraries and the application can all use it without breaking the layering. It holds one
atomic-write helper (:func:`write_atomic`), so that a crash, a full disk or a Ctrl-C leaves
either the old file or the new one, never half of either.
"""

from labio.atomic import fsync_dir, write_atomic, write_text_atomic

__all__ = ["fsync_dir", "write_atomic", "write_text_atomic"]
