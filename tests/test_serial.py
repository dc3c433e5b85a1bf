"""Serial I/O over real transports: pseudo-terminals to an emulator in a child process, and
pyserial's loop://. No mocks."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
import serial
from helpers import write_synthetic_trace

from tracker import (
    DisconnectedError,
    PortError,
    Samples,
    SerialSource,
    TrackerError,
    open_source,
    stream,
)
from tracker.emulator import Emulator, Faults, SerialPort, open_pty
from tracker.motion import eyes_from_head

pytestmark = pytest.mark.serial

MOTION = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"


def _read_until_disconnect(src, limit_s=30):
    parts, t_end = [], time.monotonic() + limit_s
    with pytest.raises(DisconnectedError):
        while time.monotonic() < t_end:
            s = src.read(timeout_s=0.2)
            if len(s):
                parts.append(s)
    return Samples.concat(parts, src.n_joints)


def _expected_counts(seq):
    """The counts the emulator's synthetic motion has at these sample indices."""
    gen = open_source(MOTION)
    return gen.generate(0, int(seq.max()) + 1).counts[seq]


def test_stream_over_pty_delivers_every_frame_exactly(emulator):
    emu = emulator("--protocol", "stream", "--rate", "5000", "--duration", "2")
    src = SerialSource(emu.path, protocol="stream", baud=2_000_000, timeout_s=2.0)
    s = _read_until_disconnect(src)
    summ = emu.summary()
    assert summ["frames_sent"] >= 9900 and summ["frames_skipped_baud"] == 0
    # The device streams whether or not the host reads: bytes the pty cannot take overrun
    # (counted by the emulator, as a UART's would be lost). Every frame lost is accounted for
    # by an overrun; normally none is lost at all.
    lost = summ["frames_sent"] - len(s)
    gaps = int(np.count_nonzero(np.diff(s.seq) != 1))
    assert lost == src.stats["frames_lost_seq"] + s.seq[0] + (summ["frames_sent"] - 1 - s.seq[-1])
    if summ["bytes_overrun"] == 0:
        # Frames sent before the host opened the port are flushed by the open (pyserial
        # resets the input buffer, as drivers do); after the first received none is lost.
        assert src.stats["frames_lost_seq"] == 0
        assert s.seq[-1] == summ["frames_sent"] - 1
        assert s.seq[0] < 2500
    else:
        assert summ["bytes_overrun"] // 21 <= lost <= summ["bytes_overrun"] // 21 + gaps + 1
    assert src.stats["frames_bad"] <= gaps  # at most the frames cut by an overrun
    np.testing.assert_array_equal(s.counts, _expected_counts(s.seq))
    np.testing.assert_array_equal(np.diff(s.device_t_ns), 200_000 * np.diff(s.seq))
    assert np.all(np.diff(s.t_ns) > 0) and np.all(s.t_ns <= s.recv_t_ns)


def test_stream_with_faults_recovers_intact_frames_and_counts_damage(emulator):
    emu = emulator("--protocol", "stream", "--duration", "1.5", "--flip-rate", "0.002",
                      "--drop-rate", "0.0005", "--insert-rate", "0.0005", "--burst-every", "0.4")
    # Bursts at 0.4, 0.8 and 1.2 s: none in the last 0.3 s, so the frames lost after the last
    # one received are those of a random flip, drop or insert (a burst at 1.5 s, with the
    # old period of 0.5 s, could wipe the last 3 frames and leave the bound below to chance).
    src = SerialSource(emu.path, protocol="stream", timeout_s=2.0)
    s = _read_until_disconnect(src)
    summ = emu.summary()
    st = src.stats
    assert summ["bits_flipped"] > 0 and summ["bursts"] >= 2
    assert st["frames_bad"] > 0 and st["frames_lost_seq"] > 0
    # Sequence gaps count exactly the frames lost between the first and last frame received;
    # a damaged frame before the first or after the last good one leaves no gap.
    assert len(s) + st["frames_lost_seq"] == s.seq[-1] - s.seq[0] + 1
    assert summ["frames_sent"] - (s.seq[-1] - s.seq[0] + 1) <= 5
    # Every frame that got through is exact: the CRC let no damaged frame pass.
    np.testing.assert_array_equal(s.counts, _expected_counts(s.seq))


def test_hci_over_pty_handshake_config_and_motion_stream(emulator, rig):
    emu = emulator("--protocol", "hci", "--duration", "2.5")
    src = SerialSource(emu.path, protocol="hci", baud=115200, timeout_s=2.0)
    info = src.device_info
    assert info["product_id"] == "MSCR" and info["model"] == "DX"
    assert info["product_name"] == "MicroScribe-3D" and info["param_format"] == "Format DH0.5"
    assert info["pulses_per_rev"][:5] == [16384, 16384, 8192, 4096, 4096]
    # DH parameters read from the device match the model within the wire's quantisation.
    np.testing.assert_allclose(src.rig.arm.alpha_deg, rig.arm.alpha_deg, atol=180 / 32768)
    np.testing.assert_allclose(src.rig.arm.d_in, rig.arm.d_in, atol=0.0005)
    s = _read_until_disconnect(src)
    summ = emu.summary()
    assert len(s) == summ["frames_sent"]  # every motion packet arrived
    rate = len(s) / 2.5
    # 14-byte packets at 115200 baud: 1.215 ms each, so ~820 Hz at most.
    assert 300 < rate <= 830
    # Eye positions track the motion at the device timestamps (1.111 ms resolution,
    # 0.47 m/s peak: < 0.6 mm of motion per tick, plus quantisation).
    left, _right, _ = src.rig.eyes_from_counts(s.counts)
    dev_t = s.device_t_ns - s.device_t_ns[0] + (s.device_t_ns[0] // 10**6) * 10**6
    gen = open_source(MOTION)
    c, r = gen.motion.head(dev_t)
    l0, _ = eyes_from_head(c, r, src.rig.mount.ipd_m)
    assert np.percentile(np.linalg.norm(left - l0, axis=1), 95) < 1.5e-3


def test_stream_over_pyserial_loop_url():
    port = serial.serial_for_url("loop://", timeout=0)
    motion = open_source("synthetic://random?seed=4&rate_hz=2000&duration_s=0.5")
    emu = Emulator("stream", SerialPort("loop://", 2_000_000, port=port), motion,
                   baud=2_000_000)
    th = threading.Thread(target=emu.run)
    th.start()
    src = SerialSource("loop://", protocol="stream", port=port, timeout_s=0.5)
    parts = []
    while th.is_alive() or port.in_waiting:
        s = src.read(timeout_s=0.05)
        if len(s):
            parts.append(s)
    th.join()
    s = Samples.concat(parts, 5)
    assert len(s) == emu.stats.frames_sent == 1000
    ref = open_source("synthetic://random?seed=4&rate_hz=2000&duration_s=0.5").read_all()
    np.testing.assert_array_equal(s.counts, ref.counts)


def test_missing_port_is_a_clear_port_error():
    with pytest.raises(PortError, match="/dev/no-such-tty: no such serial port"):
        open_source("serial:///dev/no-such-tty?protocol=stream")


def test_busy_port_is_a_clear_port_error(emulator):
    emu = emulator("--protocol", "stream", "--duration", "5")
    first = SerialSource(emu.path, protocol="stream")
    with pytest.raises(PortError, match="busy"):
        SerialSource(emu.path, protocol="stream")
    first.close()


def test_disconnect_gives_a_clear_error(emulator):
    emu = emulator("--protocol", "stream", "--disconnect-after", "0.5")
    src = SerialSource(emu.path, protocol="stream", timeout_s=5.0)
    t0 = time.monotonic()
    s = _read_until_disconnect(src)
    assert time.monotonic() - t0 < 4.0  # seen as a disconnect, not as a silence timeout
    assert len(s) > 1000
    emu.summary()


def test_dropout_longer_than_timeout_is_reported_as_silence(emulator):
    emu = emulator("--protocol", "stream", "--duration", "3", "--dropout-at", "0.5",
                      "--dropout-for", "2")
    src = SerialSource(emu.path, protocol="stream", timeout_s=0.5)
    with pytest.raises(DisconnectedError, match=r"no data from the device for 0\.5 s"):
        while True:
            src.read(timeout_s=0.2)
    src.close()


def test_reconnect_to_a_restarted_device_through_a_stable_link(emulator, tmp_path):
    link = str(tmp_path / "arm-tty")
    emulator("--protocol", "stream", "--link", link, "--disconnect-after", "0.6")
    src = open_source(f"serial://{link}?protocol=stream&reconnect_s=10&timeout_s=2")
    second = []

    def restart():
        time.sleep(1.0)
        second.append(emulator("--protocol", "stream", "--link", link, "--duration", "1"))

    th = threading.Thread(target=restart)
    th.start()
    got = 0
    with pytest.raises(DisconnectedError):
        while True:
            got += len(src.read(timeout_s=0.2))
    th.join()
    assert src.reconnects == 1
    assert got > 6000  # data from both devices
    assert not os.path.lexists(link)  # each emulator removed its own link when it ended


def test_hci_handshake_timeout_when_nothing_answers():
    pty = open_pty()
    try:
        with pytest.raises(DisconnectedError, match="no HCI device answered"):
            SerialSource(pty.path, protocol="hci", timeout_s=0.3)
    finally:
        pty.close(drain_s=0)


def test_emulator_faults_validate():
    with pytest.raises(ValueError, match="flip_rate"):
        Faults(flip_rate=2.0)


def test_emulator_plays_a_recorded_trace(emulator, tmp_path):
    trace = tmp_path / "mj.trace.csv"
    s = write_synthetic_trace(trace, "synthetic://minjerk?amplitude_m=0.12&rate_hz=2000&"
                                     "duration_s=1.5")
    emu = emulator("--protocol", "stream", "--motion", str(trace))
    src = SerialSource(emu.path, protocol="stream", timeout_s=2.0)
    got = _read_until_disconnect(src)
    assert emu.summary()["frames_sent"] == len(s)
    # Counts arrive exactly as recorded, at the recorded timing (2 kHz, 500 us apart).
    np.testing.assert_array_equal(got.counts, s.counts[got.seq])
    np.testing.assert_array_equal(np.diff(got.device_t_ns), 500_000 * np.diff(got.seq))


def test_hci_with_injected_marker_bytes_counts_damage_and_keeps_good_packets(emulator):
    emu = emulator("--protocol", "hci", "--duration", "2", "--insert-rate", "0.01",
                      "--seed", "3")
    # The handshake itself may be hit by a fault; a real host retries, so do we.
    for _attempt in range(5):
        try:
            src = SerialSource(emu.path, protocol="hci", timeout_s=1.0)
            break
        except TrackerError:  # a garbled handshake: retry
            time.sleep(0.05)
    else:
        pytest.fail("no clean HCI handshake in 5 attempts")
    s = _read_until_disconnect(src)
    summ = emu.summary()
    assert summ["bytes_inserted"] > 0
    assert src.stats["frames_bad"] > 0
    assert len(s) < summ["frames_sent"]
    # Good packets are continuous in time: device ticks never go backwards.
    assert np.all(np.diff(s.device_t_ns) >= 0)


def test_a_read_sleeps_in_the_port_and_wakes_on_data():
    pty = open_pty()
    try:
        src = SerialSource(pty.path, protocol="stream", timeout_s=30.0)
        t0, c0 = time.monotonic(), time.process_time()
        assert len(src.read(timeout_s=1.0)) == 0
        wall, cpu = time.monotonic() - t0, time.process_time() - c0
        assert wall >= 1.0
        # Blocked in the port, not polling: the old 0.2 ms sleep loop spent ~15 % of a core.
        assert cpu < 0.05, cpu
        frame = stream.encode_frame(0, 0, [1, 2, 3, 4, 5])
        timer = threading.Timer(0.2, pty.write, (frame,))
        timer.start()
        t0 = time.monotonic()
        s = src.read(timeout_s=10.0)
        assert len(s) == 1 and s.seq.tolist() == [0]
        assert time.monotonic() - t0 < 5.0  # woken by the frame, not by the timeout
        timer.join()
        src.close()
    finally:
        pty.close(drain_s=0)
