"""Progress bars for long commands: they appear only after a moment, and only on a terminal.

A command passes :func:`progress` 's callback, ``(done, total, what)``, to the library
function doing the work. The bar (tqdm, on stderr) shows up once the work has taken
:data:`DELAY_S`, so quick runs stay quiet, and never when stderr is not a terminal (logs and
pipes get no control characters).
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from tqdm import tqdm

__all__ = ["DELAY_S", "progress"]

#: Seconds of work before a bar appears.
DELAY_S = 0.5


@contextmanager
def progress(desc: str, *, delay: float = DELAY_S, enabled: bool | None = None
             ) -> Iterator[Callable[[int, int, str], Any]]:
    """A ``(done, total, what)`` callback drawing one bar per ``what`` stage.

    ``enabled=None`` draws only when stderr is a terminal.
    """
    bars: dict[str, tqdm[Any]] = {}
    size = shutil.get_terminal_size()  # falls back to 80x24 where a pty reports 0x0
    disable = (not sys.stderr.isatty()) if enabled is None else not enabled

    def update(done: int, total: int, what: str = "") -> None:
        bar = bars.get(what)
        if bar is None:
            for other in bars.values():
                other.close()
            bar = bars[what] = tqdm(total=total, desc=f"{desc}: {what}" if what else desc,
                                    delay=delay, disable=disable, file=sys.stderr,
                                    leave=False, ncols=size.columns, nrows=size.lines)
        bar.total = total
        if done > bar.n:
            bar.update(done - bar.n)  # update() honours the delay; refresh() would not

    try:
        yield update
    finally:
        for bar in bars.values():
            bar.close()
