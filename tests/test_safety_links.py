"""``tracker emulate --pty --link PATH`` replaces nothing but an emulator's own symlink, and
removes its link when it ends, on SIGTERM too. Real files, real subprocesses."""

from __future__ import annotations

import hashlib
import os
import signal
import stat
import subprocess
import sys
import time

import pytest

from tracker import TrackerInputError
from tracker.emulator import open_pty

pytestmark = pytest.mark.serial

EMULATE = [sys.executable, "-m", "latency_lab", "tracker", "emulate", "--pty",
           "--protocol", "stream"]


def _emulate(link, *args, timeout=30):
    return subprocess.run([*EMULATE, "--link", str(link), "--duration", "0.3", *args],
                          capture_output=True, text=True, timeout=timeout)


def _refused(proc, link):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert str(link) in lines[0] and "left alone" in lines[0], lines[0]
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""  # no device path: nothing was opened for the host


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_an_existing_regular_file_survives_byte_for_byte(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_bytes(b"participant P07 consent form\n" * 100 + b"\x00\xff")
    before, mode, mtime = _digest(f), f.stat().st_mode, f.stat().st_mtime_ns
    _refused(_emulate(f), f)
    assert not f.is_symlink() and f.is_file()
    assert _digest(f) == before and f.stat().st_mode == mode and f.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # no temporary left


def test_an_empty_file_is_refused_too(tmp_path):
    f = tmp_path / "empty"
    f.touch()
    _refused(_emulate(f), f)
    assert f.is_file() and not f.is_symlink() and f.stat().st_size == 0


def test_a_folder_is_refused(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    (d / "keep.txt").write_text("x")
    _refused(_emulate(d), d)
    assert d.is_dir() and (d / "keep.txt").read_text() == "x"


def test_a_fifo_is_refused(tmp_path):
    p = tmp_path / "fifo"
    os.mkfifo(p)
    _refused(_emulate(p), p)
    assert stat.S_ISFIFO(os.lstat(p).st_mode)


def test_a_device_node_is_refused(tmp_path):
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # a private /dev/null
    except PermissionError:
        pytest.skip("mknod needs CAP_MKNOD; the library test below covers device nodes")
    _refused(_emulate(node), node)
    assert stat.S_ISCHR(os.lstat(node).st_mode)
    assert os.lstat(node).st_rdev == os.makedev(1, 3)


def test_open_pty_refuses_a_device_node_without_touching_it():
    # /dev/null is a device node nobody can replace without root; the check comes first
    before = os.lstat("/dev/null")
    with pytest.raises(TrackerInputError, match=r"/dev/null: .* a device node.* left alone"):
        open_pty("/dev/null")
    after = os.lstat("/dev/null")
    assert (after.st_ino, after.st_rdev, after.st_mode) == (before.st_ino, before.st_rdev,
                                                            before.st_mode)


def test_a_users_symlink_elsewhere_is_refused(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("t_ns,x\n1,2\n")
    link = tmp_path / "arm-tty"
    link.symlink_to(target)
    _refused(_emulate(link), link)
    assert os.readlink(link) == str(target) and target.read_text() == "t_ns,x\n1,2\n"


def test_a_killed_emulators_stale_link_is_replaced_and_removed_at_exit(tmp_path):
    link = tmp_path / "arm-tty"
    pty_dir = os.path.dirname(open_pty_path())
    link.symlink_to(os.path.join(pty_dir, "999999"))  # what an emulator killed -9 leaves
    proc = _emulate(link)
    assert proc.returncode == 0, proc.stderr
    device = proc.stdout.splitlines()[0]
    assert device.startswith(pty_dir + "/")
    assert not os.path.lexists(link)  # the run ended: its link went with it


def test_the_link_exists_while_running_and_is_removed_on_sigterm(tmp_path):
    link = tmp_path / "arm-tty"
    proc = subprocess.Popen([*EMULATE, "--link", str(link), "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = proc.stdout.readline().strip()
        assert device.startswith("/dev/"), proc.stderr.read()
        assert os.readlink(link) == device
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert '"emulator"' in out.splitlines()[-1]  # the summary still comes
    assert not os.path.lexists(link)


def test_a_newer_emulators_link_is_left_to_it(tmp_path):
    # Two emulators on one link: the second takes the path over, and the first, ending,
    # removes nothing of the second's.
    link = str(tmp_path / "arm-tty")
    first = open_pty(link)
    second = open_pty(link)
    try:
        assert os.readlink(link) == second.path
        first.close(drain_s=0)
        assert os.readlink(link) == second.path
    finally:
        first.close(drain_s=0)
        second.close(drain_s=0)
    assert not os.path.lexists(link)


def open_pty_path():
    p = open_pty()
    try:
        return p.path
    finally:
        p.close(drain_s=0)
