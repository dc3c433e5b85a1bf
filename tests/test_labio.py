"""labio.write_atomic: a file is replaced whole or not at all."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from labio import fsync_dir, write_atomic, write_text_atomic


def test_writes_bytes_text_and_callables_creating_parents(tmp_path):
    p = write_atomic(tmp_path / "a" / "b" / "f.bin", b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    write_text_atomic(p, "héllo\n")
    assert p.read_bytes() == "héllo\n".encode()
    write_atomic(p, lambda f: f.write(b"from a callable"))
    assert p.read_bytes() == b"from a callable"
    assert sorted(os.listdir(p.parent)) == ["f.bin"]  # no temporary file left


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "trials.json"
    p.write_bytes(b"old contents")

    def boom(f):
        f.write(b"half of the new")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        write_atomic(p, boom)
    assert p.read_bytes() == b"old contents"
    assert os.listdir(tmp_path) == ["trials.json"]


def test_keeps_an_existing_files_mode_and_gives_new_files_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        new = write_atomic(tmp_path / "new.txt", b"x")
        assert stat.S_IMODE(new.stat().st_mode) == 0o640
        kept = tmp_path / "kept.txt"
        kept.write_bytes(b"x")
        kept.chmod(0o600)
        write_atomic(kept, b"y")
        assert stat.S_IMODE(kept.stat().st_mode) == 0o600
    finally:
        os.umask(old)


def test_concurrent_writers_never_share_a_temporary_file(tmp_path):
    p = tmp_path / "report.md"
    payloads = [bytes([65 + i]) * 200_000 for i in range(8)]
    errors = []

    def write(data):
        try:
            for _ in range(5):
                write_atomic(p, data)
        except Exception as e:  # pragma: no cover - reported by the assertion below
            errors.append(e)

    threads = [threading.Thread(target=write, args=(d,)) for d in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert p.read_bytes() in payloads  # one writer's whole file, never a mixture
    assert os.listdir(tmp_path) == ["report.md"]


def test_a_path_under_a_regular_file_is_an_oserror_that_leaves_the_file(tmp_path):
    fsync_dir(tmp_path)  # a directory: no error
    blocker = tmp_path / "data"
    blocker.write_bytes(b"participant data")
    with pytest.raises((FileExistsError, NotADirectoryError)):
        write_atomic(blocker / "report.md", b"x")
    assert blocker.read_bytes() == b"participant data"
