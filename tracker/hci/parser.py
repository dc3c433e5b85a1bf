"""The streaming, vectorised parser of normal HCI report packets.

The marker bit (bit 7) is set only in a packet's first byte, so packet starts are found again
after damage; see the :mod:`tracker.hci` docstring for what the parser can and cannot detect.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from tracker._chunked import ChunkedParser
from tracker._errors import TrackerInputError
from tracker.framing import Frames
from tracker.hci.packets import (
    CONFIG_BIT,
    MARKER_BIT,
    MAX_ANGLES,
    MAX_CONTROLLERS,
    TIMESTAMP_BIT,
    angle_count,
    check_report_command,
    controller_count,
    packet_length,
)

__all__ = ["HciParser"]


class HciParser(ChunkedParser):
    """Streaming, vectorised parser of normal HCI report packets.

    Parameters
    ----------
    expect : int or iterable of int, optional
        The report command byte(s) the host requested; bit 7 is ignored. Packets with any other
        header count as bad and are skipped to the next marker byte. None accepts every normal
        header (bit 6 clear).

    Attributes
    ----------
    stats : ParseStats
        Running counts. ``frames_bad`` = ``extra["cut_short"]`` (a marker byte, or the end of
        data at :meth:`flush`, arrived before the packet was complete) + ``extra
        ["unexpected_header"]`` (a marker byte that is not an expected header, configuration
        headers included). ``bytes_discarded`` counts bytes in no returned packet, ``resyncs``
        the runs of such bytes. ``frames_lost`` stays 0 (HCI has no sequence number).
    expect : frozenset of int or None
        The accepted header bytes (with bit 7 set).
    n_joints : int
        Columns of ``Frames.counts``: the largest angle count among the expected commands
        (7 if ``expect`` is None). A packet with fewer angles fills the rest with -1.
    last_controllers : (N, 8) ndarray of int64
        Controller values of the packets of the last batch returned, -1 where a packet does not
        carry that controller. Controller 7's LSB is never sent, so its value is even.

    Notes
    -----
    A packet is emitted as soon as its header and ``packet_length - 1`` MSB-clear bytes have
    arrived; MSB-clear bytes after a complete packet and before the next marker byte are
    discarded. Only an incomplete packet at the end of a chunk is held back (:attr:`buffered`);
    :meth:`flush` counts it as cut short, and returns no packets (a complete packet is never
    held back).

    :meth:`feed` returns the packets completed by each chunk: ``counts`` (N, n_joints) raw
    14-bit angles, ``device_ticks`` the 14-bit timestamp or -1, ``seq`` -1, ``buttons`` the
    button byte, ``offset`` the absolute offset of the header byte. Their controllers are in
    :attr:`last_controllers`.
    """

    def __init__(self, expect: int | Iterable[int] | None = None) -> None:
        super().__init__({"cut_short": 0, "unexpected_header": 0})
        exp_tab = np.zeros(256, dtype=bool)
        len_tab = np.zeros(256, dtype=np.int64)
        for h in range(0x80, 0x100):
            if not h & CONFIG_BIT:
                len_tab[h] = packet_length(h)
        if expect is None:
            self.expect: frozenset[int] | None = None
            exp_tab[len_tab > 0] = True
            self.n_joints = MAX_ANGLES
        else:
            codes = [expect] if isinstance(expect, int | np.integer) else list(expect)
            if not codes:
                raise TrackerInputError("expect is empty; pass None to accept every report command")
            heads = {check_report_command(c) | MARKER_BIT for c in codes}
            self.expect = frozenset(heads)
            exp_tab[sorted(heads)] = True
            self.n_joints = max(angle_count(h) for h in heads)
        self._exp_tab = exp_tab
        self._len_tab = len_tab
        self.last_controllers = np.zeros((0, MAX_CONTROLLERS), dtype=np.int64)

    def _process(self, b: np.ndarray, final: bool) -> Frames:
        st = self.stats
        n = b.size
        if n == 0:
            self.last_controllers = np.zeros((0, MAX_CONTROLLERS), dtype=np.int64)
            return Frames.empty(self.n_joints)
        marks = np.flatnonzero(b >= MARKER_BIT)
        resolved = n
        if marks.size:
            nxt = np.empty_like(marks)
            nxt[:-1] = marks[1:]
            nxt[-1] = n
            heads = b[marks]
            exp = self._exp_tab[heads]
            plen = self._len_tab[heads]
            complete = exp & (nxt - marks >= plen)
            cut = exp & ~complete
            if not final and cut[-1]:
                cut[-1] = False  # the last packet may still complete
                resolved = int(marks[-1])
            n_cut = int(np.count_nonzero(cut))
            n_unexp = int(marks.size - np.count_nonzero(exp))
            st.extra["cut_short"] += n_cut
            st.extra["unexpected_header"] += n_unexp
            st.frames_bad += n_cut + n_unexp
            starts = marks[complete]
            heads = heads[complete]
            lens = plen[complete]
        else:
            starts = marks
            heads = b[:0]
            lens = marks
        base = self._settle(b, starts, starts + lens, resolved)

        n_out = starts.size
        counts = np.full((n_out, self.n_joints), -1, dtype=np.int64)
        ticks = np.full(n_out, -1, dtype=np.int64)
        buttons = np.empty(n_out, dtype=np.int64)
        ctrl_out = np.full((n_out, MAX_CONTROLLERS), -1, dtype=np.int64)
        if n_out:
            present = np.flatnonzero(np.bincount(heads, minlength=256))
            for h in present.tolist():
                sel: slice | np.ndarray = (slice(None) if present.size == 1
                                           else np.flatnonzero(heads == h))
                length = int(self._len_tab[h])
                rows = sliding_window_view(b, length)[starts[sel]]
                _decode_rows(h, rows, sel, counts, ticks, buttons, ctrl_out)
        st.frames_ok += n_out
        self.last_controllers = ctrl_out
        return Frames(
            counts=counts,
            device_ticks=ticks,
            seq=np.full(n_out, -1, dtype=np.int64),
            buttons=buttons,
            offset=starts.astype(np.int64) + base,
        )


def _decode_rows(
    h: int,
    rows: np.ndarray,
    sel: slice | np.ndarray,
    counts: np.ndarray,
    ticks: np.ndarray,
    buttons: np.ndarray,
    ctrl_out: np.ndarray,
) -> None:
    """Decode packets of header ``h`` (rows of bytes) into the output arrays at ``sel``."""
    buttons[sel] = rows[:, 1]
    col = 2
    if h & TIMESTAMP_BIT:
        ticks[sel] = (rows[:, 2].astype(np.int64) << 7) | rows[:, 3]
        col = 4
    n_ctrl = controller_count(h)
    if n_ctrl:
        ctrl = rows[:, col : col + n_ctrl].astype(np.int64) << 1
        m = min(n_ctrl, 7)
        extra = rows[:, col + n_ctrl].astype(np.int64)
        ctrl[:, :m] |= (extra[:, None] >> (6 - np.arange(m))) & 1
        ctrl_out[sel, :n_ctrl] = ctrl
        col += n_ctrl + 1
    n_ang = angle_count(h)
    if n_ang:
        a = rows[:, col : col + 2 * n_ang].astype(np.int64)
        counts[sel, :n_ang] = (a[:, 0::2] << 7) | a[:, 1::2]

