"""A tracker device emulator: plays an arm speaking HCI or the stream frame over a serial link.

The emulator takes its motion from any tracker source (synthetic or a recorded trace), paces
its output at the link's baud rate (10 bit-times per byte, 8N1), and can inject faults into
what it sends: flipped bits, dropped and inserted bytes, bursts of garbage, a dropout (a
silence) and a disconnect.

* **Stream protocol:** the device sends one frame per sample at the sample rate. A frame that
  cannot start within one sample period of its time, because the link is still busy with
  earlier bytes, is skipped (a counter board with a one-frame buffer does the same); the
  sequence number still advances, so the host sees the gap.
* **HCI protocol:** the device waits for the host's "IMMC" handshake and "BEGIN", answers
  configuration commands (identity strings, field maxima, DH parameters), sends one packet per
  data command, and in motion mode (0xCF) sends packets as fast as the link and the requested
  minimum delay allow. Its timestamp is the 14-bit, 900 Hz counter of the real device.

Transports: a pseudo-terminal that the emulator opens itself (:func:`open_pty`), or any
pyserial URL. The clock and the sleep function are injected.
"""

from __future__ import annotations

import array
import contextlib
import fcntl
import os
import stat
import termios
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import serial

from tracker import hci, stream
from tracker._errors import PortError, TrackerInputError
from tracker.arm import ArmModel
from tracker.samples import Samples
from tracker.sources import Source

__all__ = ["Emulator", "EmulatorStats", "Faults", "PtyPort", "SerialPort", "open_pty"]

_NS = 1_000_000_000
_HCI_TICK_HZ = int(hci.TIMESTAMP_HZ)
_STREAM_T_MOD = 1 << 32  # the stream frame's microsecond timestamp wraps modulo this
_STREAM_MOD = 1 << 16  # and its sequence number and counters modulo this


@dataclass(frozen=True)
class Faults:
    """Faults injected into the bytes the device sends.

    Attributes
    ----------
    flip_rate, drop_rate, insert_rate : float
        Per-byte probabilities of flipping one random bit, dropping the byte, and inserting a
        random byte after it.
    burst_every_s : float
        Every this many seconds, overwrite ``burst_bytes`` bytes with random garbage (0: off).
    burst_bytes : int
    dropout_at_s, dropout_s : float
        Send nothing from ``dropout_at_s`` for ``dropout_s`` seconds (0: off).
    disconnect_after_s : float
        Close the link after this many seconds (0: never).
    seed : int
    """

    flip_rate: float = 0.0
    drop_rate: float = 0.0
    insert_rate: float = 0.0
    burst_every_s: float = 0.0
    burst_bytes: int = 32
    dropout_at_s: float = 0.0
    dropout_s: float = 0.0
    disconnect_after_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("flip_rate", "drop_rate", "insert_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise TrackerInputError(f"{name} must be a probability in [0, 1], got {v}")
        for name in ("burst_every_s", "dropout_at_s", "dropout_s", "disconnect_after_s"):
            if not getattr(self, name) >= 0:
                raise TrackerInputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.burst_bytes < 1:
            raise TrackerInputError(f"burst_bytes must be >= 1, got {self.burst_bytes}")

    @property
    def any_byte_faults(self) -> bool:
        return bool(self.flip_rate or self.drop_rate or self.insert_rate)


@dataclass
class EmulatorStats:
    """What the emulator did."""

    frames_sent: int = 0
    frames_skipped_baud: int = 0
    frames_skipped_dropout: int = 0
    bytes_sent: int = 0
    bytes_overrun: int = 0
    bits_flipped: int = 0
    bytes_dropped: int = 0
    bytes_inserted: int = 0
    bursts: int = 0
    host_commands: int = 0
    disconnected: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d.update(self.extra)
        return d


# --------------------------------------------------------------------------- transports
class PtyPort:
    """The master side of a pseudo-terminal, non-blocking.

    Writes that the pty cannot take (the host is not reading) are dropped and counted, as a
    UART's bytes are lost when the receiver overruns.
    """

    def __init__(self, master_fd: int, slave_fd: int, path: str, link: str | None = None):
        self.master_fd, self.slave_fd, self.path = master_fd, slave_fd, path
        #: The symlink to the device that :func:`open_pty` made, removed again by :meth:`close`.
        self.link = link
        self.overrun = 0
        self._closed = False

    def write(self, data: bytes) -> int:
        if not data:
            return 0
        try:
            n = os.write(self.master_fd, data)
        except BlockingIOError:
            n = 0
        self.overrun += len(data) - n
        return n

    def read(self) -> bytes:
        try:
            return os.read(self.master_fd, 4096)
        except (BlockingIOError, OSError):
            return b""

    def pending_to_host(self) -> int:
        """Bytes written that the host has not read yet."""
        buf = array.array("i", [0])
        try:
            fcntl.ioctl(self.slave_fd, termios.FIONREAD, buf, True)
        except OSError:
            return 0
        return int(buf[0])

    def close(self, drain_s: float = 1.0, sleep: Callable[[float], None] = time.sleep) -> None:
        """Wait up to ``drain_s`` for the host to read what was sent, then close."""
        if self._closed:
            return
        try:
            t_end = time.monotonic() + drain_s
            while self.pending_to_host() and time.monotonic() < t_end:
                sleep(0.005)
        finally:  # an interrupted drain still removes the link and closes
            self._closed = True
            self.remove_link()
            for fd in (self.master_fd, self.slave_fd):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def remove_link(self) -> None:
        """Remove :attr:`link` if it is still the symlink to this device (another emulator
        may have taken the path over since: its link is left alone)."""
        link, self.link = self.link, None
        if link is not None and _points_to(link, self.path):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(link)


def open_pty(link: str | None = None) -> PtyPort:
    """Open a pseudo-terminal pair in raw mode; optionally symlink ``link`` to the device.

    The symlink gives a stable path across emulator restarts, as udev's
    ``/dev/serial/by-id`` links do for real adapters; a host configured to reconnect
    reopens it. Only an emulator's own link (a symlink to a pty) is replaced; anything else at
    ``link`` (a file, a folder, a device node) is refused with :class:`TrackerInputError` and
    left as it was. :meth:`PtyPort.close` removes the link.
    """
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing: bytes pass through unchanged
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    fl = fcntl.fcntl(master, fcntl.F_GETFL)
    fcntl.fcntl(master, fcntl.F_SETFL, fl | os.O_NONBLOCK)
    path = os.ttyname(slave)
    if link:
        try:
            _make_link(path, link)
        except BaseException:
            for fd in (master, slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
            raise
    return PtyPort(master, slave, path, link=link or None)


def _points_to(link: str, target: str) -> bool:
    try:
        return os.path.islink(link) and os.readlink(link) == target
    except OSError:
        return False


def _emulator_link(link: str, pty_dir: str) -> bool:
    """Whether ``link`` is a symlink that an emulator made: one to a pseudo-terminal (live or
    gone, as a killed emulator leaves it)."""
    try:
        target = os.readlink(link)
    except OSError:
        return False
    return os.path.dirname(target) == pty_dir


def _make_link(path: str, link: str) -> None:
    """Make ``link`` a symlink to the device ``path``, replacing only an emulator's own link.

    An existing regular file, folder, device node, or a symlink to anything but a
    pseudo-terminal is refused (:class:`TrackerInputError`): it is not ours to replace.
    """
    pty_dir = os.path.dirname(path)
    if os.path.lexists(link) and not _emulator_link(link, pty_dir):
        st = os.lstat(link)
        kind = ("a folder" if stat.S_ISDIR(st.st_mode)
                else "a device node" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a symlink to " + repr(os.readlink(link)) if stat.S_ISLNK(st.st_mode)
                else "a file" if stat.S_ISREG(st.st_mode) else "not a symlink")
        raise TrackerInputError(
            f"{link}: the device link exists and is {kind}, not an emulator's link to a pty; "
            "it is left alone: name a new path for the link, or remove it yourself")
    try:
        os.symlink(path, link)  # fails if anything appeared at link meanwhile
        return
    except FileExistsError:
        if not _emulator_link(link, pty_dir):
            raise TrackerInputError(
                f"{link}: the device link appeared while it was being made and is not an "
                "emulator's link to a pty; it is left alone: name a new path for the link"
            ) from None
    # An emulator's old link (its emulator killed, or still running): replace it atomically.
    tmp = os.path.join(os.path.dirname(link) or ".",
                       f".{os.path.basename(link)}.tmp{os.getpid()}")
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)
    os.symlink(path, tmp)
    try:
        os.replace(tmp, link)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class SerialPort:
    """Any pyserial port (a device path or URL), used by the emulator."""

    def __init__(self, url: str, baud: int, *, port: serial.Serial | None = None):
        self.path = url
        self.overrun = 0
        if port is not None:  # an already-open port object, e.g. a shared loop://
            self._port = port
            return
        try:
            self._port = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as e:
            raise PortError(f"{url}: cannot open serial port: {e}") from e

    def write(self, data: bytes) -> int:
        try:
            n = self._port.write(data) or 0
        except serial.SerialTimeoutException:
            n = 0
        self.overrun += len(data) - n
        return n

    def read(self) -> bytes:
        return bytes(self._port.read(self._port.in_waiting or 0))

    def close(self, drain_s: float = 1.0, sleep: Callable[[float], None] = time.sleep) -> None:
        with contextlib.suppress(Exception):
            self._port.flush()
        self._port.close()


# --------------------------------------------------------------------------- the device
class _Motion:
    """Counts at any device time, by sample-and-hold over a source, read ahead in chunks.

    Generating synthetic motion runs inverse kinematics, which takes time; reading it just
    when a frame is due would delay that frame. So the motion is read ahead of the device
    clock (``lookahead_ns``) in small chunks, and short runs are generated in full before the
    device starts (:meth:`prefill`).
    """

    chunk = 1000
    lookahead_ns = 500_000_000

    def __init__(self, source: Source):
        self.source = source
        self.t = np.zeros(0, dtype=np.int64)
        self.c = np.zeros((0, source.n_joints), dtype=np.int64)
        self.t_first: int | None = None
        self._drop_before = 0

    def _read(self, n: int) -> None:
        s: Samples = self.source.read(n)
        if len(s):
            if self.t_first is None:
                self.t_first = int(s.t_ns[0])
            # Keep what is still needed (one sample before the oldest time asked for).
            keep = max(0, int(np.searchsorted(self.t, self._drop_before, side="right")) - 1)
            self.t = np.concatenate([self.t[keep:], s.t_ns - self.t_first])
            self.c = np.concatenate([self.c[keep:], s.counts])

    def prefill(self, t_end_ns: int) -> None:
        """Read everything up to ``t_end_ns`` now."""
        while (self.t.size == 0 or self.t[-1] < t_end_ns) and not self.source.exhausted:
            self._read(50_000)

    def ensure(self, t_rel_ns: int) -> bool:
        """Hold samples up to ``t_rel_ns`` (and read ahead); False when exhausted before it."""
        self._drop_before = t_rel_ns - 1_000_000_000
        while (self.t.size == 0 or self.t[-1] < t_rel_ns) and not self.source.exhausted:
            self._read(self.chunk)
        if self.t.size and self.t[-1] < t_rel_ns + self.lookahead_ns and not self.source.exhausted:
            self._read(self.chunk)  # one chunk ahead per call keeps the stalls short
        return self.t.size > 0 and self.t[-1] >= t_rel_ns

    def counts_at(self, t_rel_ns: np.ndarray) -> np.ndarray:
        i = np.searchsorted(self.t, t_rel_ns, side="right") - 1
        return self.c[np.clip(i, 0, self.t.size - 1)]

    def times(self, start_ns: int, end_ns: int) -> np.ndarray:
        """Sample times in ``[start_ns, end_ns)``, relative to the first sample."""
        lo = np.searchsorted(self.t, start_ns, side="left")
        hi = np.searchsorted(self.t, end_ns, side="left")
        return self.t[lo:hi]

    @property
    def exhausted(self) -> bool:
        return self.source.exhausted


class Emulator:
    """A MicroScribe-like arm on a serial link.

    Parameters
    ----------
    protocol : {"stream", "hci"}
    port : PtyPort or SerialPort
        Anything with ``write(bytes) -> int``, ``read() -> bytes`` and ``close()``.
    motion : tracker.sources.Source
        Where the counts come from. For the stream protocol one frame is sent per sample.
    baud : int
    duration_s : float, optional
        Stop after this long (default: when the motion source is exhausted).
    faults : Faults
    clock, sleep : callables
        Monotonic ns clock and a sleep function (seconds).
    serial_number : str
    """

    def __init__(
        self,
        protocol: str,
        port: PtyPort | SerialPort,
        motion: Source,
        *,
        baud: int,
        duration_s: float | None = None,
        faults: Faults | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        serial_number: str = "EMU-0001",
    ):
        if protocol not in ("stream", "hci"):
            raise TrackerInputError(f"protocol must be 'stream' or 'hci', got {protocol!r}")
        if baud <= 0:
            raise TrackerInputError(f"baud must be positive, got {baud}")
        self.protocol = protocol
        self.port = port
        self.motion = _Motion(motion)
        self.arm: ArmModel = motion.rig.arm
        self.baud = int(baud)
        self.duration_ns = None if duration_s is None else int(duration_s * _NS)
        self.faults = faults or Faults()
        self.clock = clock
        self.sleep = sleep
        self.serial_number = serial_number
        self.stats = EmulatorStats()
        self._rng = np.random.default_rng(self.faults.seed)
        self._link_free = 0  # device-relative ns at which the link is idle again
        self._next_burst = (int(self.faults.burst_every_s * _NS)
                            if self.faults.burst_every_s else None)

    # -- link ---------------------------------------------------------------------------
    def _byte_ns(self, n: int) -> int:
        return n * 10 * _NS // self.baud

    def _in_dropout(self, t_rel: int) -> bool:
        f = self.faults
        if not f.dropout_s:
            return False
        a = int(f.dropout_at_s * _NS)
        return a <= t_rel < a + int(f.dropout_s * _NS)

    def _corrupt(self, data: bytes, t_rel: int) -> bytes:
        f = self.faults
        if not (f.any_byte_faults or self._next_burst is not None) or not data:
            return data
        a = np.frombuffer(data, dtype=np.uint8).copy()
        rng = self._rng
        if self._next_burst is not None and t_rel >= self._next_burst:
            n = min(f.burst_bytes, a.size)
            start = int(rng.integers(0, a.size - n + 1))
            a[start:start + n] = rng.integers(0, 256, n, dtype=np.uint8)
            self.stats.bursts += 1
            self._next_burst += int(f.burst_every_s * _NS)
        if f.flip_rate:
            hit = rng.random(a.size) < f.flip_rate
            k = int(hit.sum())
            if k:
                a[hit] ^= (np.uint8(1) << rng.integers(0, 8, k).astype(np.uint8))
                self.stats.bits_flipped += k
        keep = np.ones(a.size, dtype=bool)
        if f.drop_rate:
            keep = rng.random(a.size) >= f.drop_rate
            self.stats.bytes_dropped += int((~keep).sum())
        if f.insert_rate:
            ins = rng.random(a.size) < f.insert_rate
            k = int(ins.sum())
            if k:
                self.stats.bytes_inserted += k
                reps = 1 + ins.astype(np.int64)
                reps[~keep] = 0
                ins_keep = ins & keep
                out = np.repeat(a, reps)
                # The second copy of each repeated byte becomes a random byte.
                pos = np.cumsum(reps) - 1
                out[pos[ins_keep]] = rng.integers(0, 256, int(ins_keep.sum()), dtype=np.uint8)
                return out.tobytes()
        return a[keep].tobytes()

    def _send(self, data: bytes, t_rel: int) -> None:
        data = self._corrupt(data, t_rel)
        n = self.port.write(data)
        self.stats.bytes_sent += n

    # -- main loops -----------------------------------------------------------------------
    def run(self) -> EmulatorStats:
        """Run until the duration ends, the motion runs out, or the fault disconnects."""
        if self.duration_ns is not None and self.duration_ns <= 120 * _NS:
            self.motion.prefill(self.duration_ns)
        else:
            self.motion.ensure(0)
        self._t0 = self.clock()
        try:
            if self.protocol == "stream":
                self._run_stream()
            else:
                self._run_hci()
        finally:
            self.stats.bytes_overrun = getattr(self.port, "overrun", 0)
        return self.stats

    def _should_stop(self, t_rel: int) -> bool:
        if self.duration_ns is not None and t_rel >= self.duration_ns:
            return True
        if self.faults.disconnect_after_s and t_rel >= int(self.faults.disconnect_after_s * _NS):
            self.stats.disconnected = True
            return True
        return False

    def _run_stream(self) -> None:
        n = self.arm.n_joints
        flen = stream.frame_length(n)
        mot = self.motion
        sent_upto = 0  # device-relative ns: samples before this are handled
        seq = 0
        period = None
        while True:
            t_rel = self.clock() - self._t0
            if self._should_stop(t_rel):
                return
            if not mot.ensure(t_rel) and mot.exhausted and (mot.t.size == 0 or
                                                              mot.t[-1] < sent_upto):
                return
            times = mot.times(sent_upto, t_rel + 1)
            if times.size:
                if period is None and mot.t.size > 1:
                    period = int(np.median(np.diff(mot.t[: min(mot.t.size, 1000)])))
                counts = mot.counts_at(times) % _STREAM_MOD
                keep = np.ones(times.size, dtype=bool)
                for i, ts in enumerate(times.tolist()):
                    if self._in_dropout(ts):
                        keep[i] = False
                        self.stats.frames_skipped_dropout += 1
                        continue
                    start = max(ts, self._link_free)
                    if period and start - ts > period:
                        keep[i] = False
                        self.stats.frames_skipped_baud += 1
                        continue
                    self._link_free = start + self._byte_ns(flen)
                seqs = (seq + np.arange(times.size, dtype=np.int64)) % _STREAM_MOD
                seq += times.size
                if keep.any():
                    t_us = (times[keep] // 1000) % _STREAM_T_MOD
                    data = stream.encode_frames(seqs[keep], t_us, counts[keep])
                    self._send(data, t_rel)
                    self.stats.frames_sent += int(keep.sum())
                sent_upto = int(times[-1]) + 1
            # Sleep until the next sample is due (or a short while if none is known).
            nxt = mot.times(sent_upto, sent_upto + 10 * _NS)
            wait_ns = (int(nxt[0]) - (self.clock() - self._t0)) if nxt.size else 200_000
            if wait_ns > 0:
                self.sleep(min(wait_ns, 50_000_000) / _NS)

    # -- HCI -----------------------------------------------------------------------------
    def _hci_now(self) -> tuple[int, np.ndarray]:
        t_rel = self.clock() - self._t0
        self.motion.ensure(t_rel)
        c = self.motion.counts_at(np.array([t_rel], dtype=np.int64))[0]
        return t_rel, c

    def _hci_packet(self, cmd: int, t_rel: int, counts: np.ndarray) -> bytes:
        k = hci.angle_count(cmd)
        ang = np.zeros(k, dtype=np.int64)
        m = min(k, counts.size)
        ang[:m] = counts[:m] % hci.ANGLE_MODULUS
        ts = (((t_rel * _HCI_TICK_HZ) // _NS) % hci.TIMESTAMP_MODULUS
              if cmd & hci.TIMESTAMP_BIT else None)
        ctrl = (0,) * hci.controller_count(cmd)
        return hci.encode_packet(cmd, buttons=0, timestamp=ts, angles=tuple(ang.tolist()),
                                 controllers=ctrl)

    def _config_reply(self, code: int, args: bytes) -> bytes | None:
        cc = hci.ConfigCommand
        arm = self.arm
        if code == cc.GET_PHYSICAL_PARAMS:
            return hci.encode_physical_params(arm.alpha_deg, arm.a_in, arm.d_in)
        if code == cc.GET_EXT_PHYSICAL_PARAMS:
            return hci.encode_ext_physical_params(arm.beta_deg)
        if code == cc.GET_MAX_FIELDS:
            angles = [c - 1 for c in arm.cpr] + [0] * (6 - len(arm.cpr))
            return hci.encode_max_fields(angles[:6], buttons=0b11,
                                         timestamp=hci.TIMESTAMP_MODULUS - 1,
                                         controllers=(0,) * 8, ad_extra=0)
        strings: dict[int, str] = {
            cc.PRODUCT_NAME: "MicroScribe-3D",
            cc.PRODUCT_ID: "MSCR",
            cc.MODEL_NAME: "DX",
            cc.SERIAL_NUMBER: self.serial_number,
            cc.COMMENT: "Standard+Beta" if arm.beta_deg else "Standard",
            cc.PARAM_FORMAT: "Format DH0.5",
            cc.VERSION: "MSCR1-1C (latency-lab emulator)",
        }
        if code in strings:
            return hci.encode_string_reply(code, strings[code])
        if code in (cc.HOME, cc.END, cc.SET_BAUD_RATE):
            return bytes([code])
        if code == cc.INSERT_MARKER:
            return bytes([code, args[0] & 0xFF])
        return None

    def _run_hci(self) -> None:
        state = "sync"
        inbuf = b""
        motion_cmd: int | None = None
        motion_delay_ns = 0
        next_motion = 0
        while True:
            t_rel = self.clock() - self._t0
            if self._should_stop(t_rel):
                return
            if self.motion.exhausted and self.motion.t.size and t_rel > self.motion.t[-1] and \
                    self.duration_ns is None:
                return
            got = self.port.read()
            if got:
                inbuf += got
            progressed = True
            while progressed:
                progressed = False
                if state in ("sync", "begin"):
                    # The start-up strings: SYNC is echoed, BEGIN answered with BEGIN_REPLY.
                    want, answer, after = ((hci.SYNC, hci.SYNC, "begin") if state == "sync"
                                           else (hci.BEGIN, hci.BEGIN_REPLY, "normal"))
                    i = inbuf.find(want)
                    if i >= 0:
                        inbuf = inbuf[i + len(want):]
                        self._send(answer, t_rel)
                        state = after
                        progressed = True
                    else:
                        inbuf = inbuf[-(len(want) - 1):]
                elif inbuf:
                    c = inbuf[0]
                    code = c | hci.MARKER_BIT
                    if code & hci.CONFIG_BIT:
                        nargs = hci.CONFIG_ARG_LENGTHS.get(code, 0)
                        if len(inbuf) < 1 + nargs:
                            break
                        args, inbuf = inbuf[1:1 + nargs], inbuf[1 + nargs:]
                        self.stats.host_commands += 1
                        motion_cmd = None  # any new command ends motion mode
                        if code == hci.ConfigCommand.END:
                            self._send(hci.END_REPLY, t_rel)
                            rest = hci.END[len(hci.END_SHORT):]  # "END" is "E" + "ND"
                            if inbuf.startswith(rest):
                                inbuf = inbuf[len(rest):]
                            state = "sync"
                        elif code == hci.ConfigCommand.REPORT_MOTION:
                            try:
                                m = hci.decode_report_motion(args)
                            except ValueError:
                                continue  # a garbled request: a real device ignores it too
                            motion_cmd = m["cmd"] | hci.MARKER_BIT
                            motion_delay_ns = int(m["min_delay_ticks"]) * 1_000_000
                            self._send(bytes([hci.ConfigCommand.REPORT_MOTION]), t_rel)
                            next_motion = t_rel
                        else:
                            reply = self._config_reply(code, args)
                            if reply is not None:
                                self._send(reply, t_rel)
                    else:
                        inbuf = inbuf[1:]
                        self.stats.host_commands += 1
                        motion_cmd = None
                        t_now, counts = self._hci_now()
                        self._send(self._hci_packet(code, t_now, counts), t_now)
                        self.stats.frames_sent += 1
                    progressed = True
            if motion_cmd is not None:
                t_now, counts = self._hci_now()
                if t_now >= next_motion and t_now >= self._link_free:
                    if not self._in_dropout(t_now):
                        pkt = self._hci_packet(motion_cmd, t_now, counts)
                        self._send(pkt, t_now)
                        self.stats.frames_sent += 1
                        self._link_free = t_now + self._byte_ns(len(pkt))
                    else:
                        self.stats.frames_skipped_dropout += 1
                        self._link_free = t_now + self._byte_ns(hci.packet_length(motion_cmd))
                    next_motion = max(self._link_free, t_now + motion_delay_ns)
                wait = max(0, min(next_motion, self._link_free) - (self.clock() - self._t0))
                self.sleep(min(max(wait, 100_000), 2_000_000) / _NS)
            else:
                self.sleep(0.0005)
