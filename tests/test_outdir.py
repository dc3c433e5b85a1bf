"""The output-folder policy (latency_lab.outdir), on real folders: manifest, refusal of a
foreign folder, --force moving aside, replacement whole, and participant data out of bounds."""

from __future__ import annotations

import json
import os
import re
import shutil

import pytest

from latency_lab import outdir
from latency_lab._version import __version__
from latency_lab.errors import CLIError
from latency_lab.outdir import MANIFEST, OutputFolder


def _tree(root):
    """Every file under ``root``, relative, with its bytes."""
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _write(folder, command="analyze", files=None, **kw):
    """``files`` (relative path: text) through the policy into ``folder``."""
    out = OutputFolder(folder, command, **kw)
    with out.writing() as tmp:
        for rel, text in (files or {"a.txt": "a"}).items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(text)
    return out


def _refused(folder, command, *needles, **kw):
    with pytest.raises(CLIError) as e:
        OutputFolder(folder, command, **kw)
    msg = str(e.value)
    assert e.value.code == 2 and "\n" not in msg
    for n in needles:
        assert n in msg, msg
    return msg


def _siblings(folder):
    return sorted(p.name for p in folder.parent.iterdir())


def test_a_new_folder_gets_the_files_and_a_manifest(tmp_path):
    out = tmp_path / "deep" / "rep"
    _write(out, files={"a.txt": "a", "figures/b.png": "bb"},
           arguments={"data_dir": "d", "bootstrap": 50, "path": tmp_path})
    assert _tree(out).keys() == {"a.txt", "figures/b.png", MANIFEST}
    m = json.loads((out / MANIFEST).read_text())
    assert m["format"] == "latency-lab-output" and m["command"] == "analyze"
    assert m["software_version"] == __version__
    assert m["arguments"] == {"data_dir": "d", "bootstrap": 50, "path": str(tmp_path)}
    assert m["files"] == [{"path": "a.txt", "bytes": 1}, {"path": "figures/b.png", "bytes": 2}]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", m["finished_utc"])
    assert m["started_utc"] <= m["finished_utc"]
    assert _siblings(out) == ["rep"]  # no temporary sibling left
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask():
    u = os.umask(0o022)
    os.umask(u)
    return u


def test_an_empty_folder_is_used(tmp_path):
    out = tmp_path / "rep"
    out.mkdir()
    _write(out)
    assert (out / "a.txt").read_text() == "a"


def test_rerun_into_own_output_replaces_it_whole(tmp_path):
    out = tmp_path / "rep"
    _write(out, files={"sub-S01/x.tsv": "1", "sub-S02/x.tsv": "2", "p.tsv": "S01 S02"})
    _write(out, files={"sub-P01/x.tsv": "1", "p.tsv": "P01"})
    assert _tree(out).keys() == {"sub-P01/x.tsv", "p.tsv", MANIFEST}  # nothing stale
    assert _siblings(out) == ["rep"]


def test_a_foreign_folder_is_refused_and_left_as_it_was(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    msg = _refused(out, "analyze", str(out), "latency-lab analyze", "--out", "--force",
                   "replaced-")
    assert "has no latency-lab-output.json" in msg
    assert _tree(out) == {"keep.txt": b"precious"}


def test_another_commands_output_is_foreign(tmp_path):
    out = tmp_path / "o"
    _write(out, "render")
    _refused(out, "analyze", "output of latency-lab render", "--force")
    _write(out, "render")  # its own command replaces it


def test_own_output_with_a_file_it_did_not_write_is_foreign(tmp_path):
    out = tmp_path / "o"
    _write(out)
    (out / "notes.txt").write_text("mine")
    _refused(out, "analyze", "notes.txt", "did not write", "--force")
    (out / MANIFEST).write_text("{not json")
    (out / "notes.txt").unlink()
    _refused(out, "analyze", "not readable")


def test_force_moves_the_old_folder_aside_and_deletes_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(outdir, "utc_stamp", lambda t=None: "20261216T035500Z")
    out = tmp_path / "mine"
    notes = []
    for k in range(2):
        out.mkdir()
        (out / "keep.txt").write_text(f"precious {k}")
        o = _write(out, force=True, echo=notes.append)
        assert _tree(out).keys() == {"a.txt", MANIFEST}
        assert o.replaced is not None
        assert "aside to" in notes[-1] and o.replaced.name in notes[-1]
        shutil.rmtree(out)
    # the second in the same second gets a name of its own
    assert _siblings(out) == ["mine.replaced-20261216T035500Z",
                              "mine.replaced-20261216T035500Z-2"]
    assert (tmp_path / "mine.replaced-20261216T035500Z" / "keep.txt").read_text() == "precious 0"
    assert (tmp_path / "mine.replaced-20261216T035500Z-2" / "keep.txt").read_text() == \
        "precious 1"


def test_utc_stamp_format():
    assert outdir.utc_stamp(0) == "19700101T000000Z"


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_a_failed_or_interrupted_run_leaves_the_old_output_intact(tmp_path, exc):
    out = tmp_path / "rep"
    _write(out, files={"old.txt": "old"})
    before = _tree(out)
    o = OutputFolder(out, "analyze")
    with pytest.raises(type(exc)), o.writing() as tmp:
        (tmp / "new.txt").write_text("half")
        raise exc
    assert _tree(out) == before
    assert _siblings(out) == ["rep"]  # the partial folder is gone


def test_a_folder_that_changed_meanwhile_is_checked_again(tmp_path):
    out = tmp_path / "rep"
    o = OutputFolder(out, "analyze")
    with pytest.raises(CLIError, match="not empty"), o.writing() as tmp:
        (tmp / "a.txt").write_text("a")
        out.mkdir()
        (out / "theirs.txt").write_text("theirs")  # another program wrote it meanwhile
    assert _tree(out) == {"theirs.txt": b"theirs"}
    assert _siblings(out) == ["rep"]


def test_a_file_in_the_way_is_refused(tmp_path):
    f = tmp_path / "rep"
    f.write_text("x")
    _refused(f, "analyze", "not a folder", "--out")


def test_the_current_folder_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(".", "render", "current folder", "--out")
    _refused(tmp_path.parent, "render", "current folder")


def _session(root, participant="P01", simulated=False):
    ses = root / f"sub-{participant}" / "ses-1"
    ses.mkdir(parents=True)
    (ses / "session.json").write_text(json.dumps({"simulated": True} if simulated else {}))
    (ses / "trials.csv").write_text("x\n")


def test_participant_data_is_out_of_bounds_even_with_force(tmp_path):
    data = tmp_path / "data"
    _session(data)
    before = _tree(data)
    # the data folder itself, anything inside it, and a folder that holds it
    for target in (data, data / "report", data / "sub-P01" / "figs", tmp_path):
        for force in (False, True):
            _refused(target, "analyze", "participant data", "latency-lab analyze",
                     "only latency-lab session", force=force)
    _refused(data, "simulate", "a folder of their own", force=True,
             tree_remedy="simulated participants go only into a folder of their own")
    assert _tree(data) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]
    # beside it is fine
    _write(tmp_path / "data-report")


def test_a_commands_own_simulated_sessions_are_its_output(tmp_path):
    sim = tmp_path / "sim"
    o = OutputFolder(sim, "simulate")
    with o.writing() as tmp:
        _session(tmp, "S01", simulated=True)
    _write(sim, "simulate", files={"sub-S02/ses-1/session.json": "{}"})  # rerun: replaced
    assert (sim / "sub-S02" / "ses-1" / "session.json").exists()
    assert not (sim / "sub-S01").exists()
    # but a session someone else put into it is participant data
    (sim / "sub-P09" / "ses-1").mkdir(parents=True)
    (sim / "sub-P09" / "ses-1" / "session.json").write_text("{}")
    _refused(sim, "simulate", "participant data", "sub-P09")
    # and nothing else writes inside simulate's data
    (sim / "sub-P09" / "ses-1" / "session.json").unlink()
    _refused(sim / "report", "analyze", "inside the participant data tree")


def test_a_symlinked_folder_is_replaced_where_it_points(tmp_path):
    real = tmp_path / "real"
    _write(real)
    link = tmp_path / "link"
    link.symlink_to(real)
    o = _write(link, files={"b.txt": "b"})
    assert link.is_symlink() and _tree(real).keys() == {"b.txt", MANIFEST}
    assert o.final(real / "b.txt") == link / "b.txt"


def test_staged_and_final_paths(tmp_path):
    out = tmp_path / "o"
    o = OutputFolder(out, "replay")
    outside = tmp_path / "elsewhere.mp4"
    with o.writing() as tmp:
        inside = o.staged(out / "v" / "clip.mp4")
        assert inside == tmp / "v" / "clip.mp4" and inside.parent.is_dir()
        inside.write_text("v")
        assert o.staged(outside) == outside
        assert o.final(inside) == out / "v" / "clip.mp4"
        assert o.final(outside) == outside
    assert (out / "v" / "clip.mp4").read_text() == "v"


def test_an_older_versions_output_can_count_as_own(tmp_path):
    out = tmp_path / "demo"
    (out / "data").mkdir(parents=True)
    (out / ".marker").write_text("")
    _refused(out, "demo", "no latency-lab-output.json")
    _write(out, "demo", legacy=lambda p: (p / ".marker").exists())
    assert _tree(out).keys() == {"a.txt", MANIFEST}


def test_a_huge_foreign_folder_is_not_walked_through(tmp_path, monkeypatch):
    monkeypatch.setattr(outdir, "MAX_FOLDERS_CHECKED", 5)
    monkeypatch.setattr(outdir.data_tree_at_or_below, "__kwdefaults__", {"limit": 5})
    big = tmp_path / "home"
    for k in range(10):
        (big / f"d{k}").mkdir(parents=True)
    _refused(big, "render", "not empty", "--force")
    _refused(big, "render", "more than 5 folders", "--out", force=True)
    assert len(list(big.iterdir())) == 10
