"""The output-folder policy: one rule for every command that writes a folder.

``demo``, ``replay``, ``analyze``, ``simulate`` (and its ``--grid`` sweeps), ``render`` and
``bench --out`` all write their folder through :class:`OutputFolder`:

* **A manifest.** Every output folder holds :data:`MANIFEST` (``latency-lab-output.json``):
  the command, the software version, the arguments, the start and finish times (UTC) and
  every file written, with its size.
* **Refused: a foreign folder.** A folder that is not empty and is not this command's own
  earlier output (no manifest of the same command, or files in it that the manifest does
  not list) is refused: one line, exit 2, naming the folder and the remedy (another
  ``--out``, or ``--force``).
* **``--force`` deletes nothing.** It moves the old folder aside to
  ``NAME.replaced-<UTC time>`` (e.g. ``NAME.replaced-20261216T035500Z``, with ``-2``, ``-3``
  ... where that exists) and says so on stderr.
* **Replaced whole.** The command writes into a temporary sibling folder
  (``.NAME.partial-*``), which is renamed into place at the end: rerunning into the
  command's own earlier output leaves no stale file, and an interrupted or failed run
  leaves the old output as it was (and removes its partial one).
* **Participant data is out of bounds.** No command but ``session`` writes inside a
  participant data tree: a folder with ``sub-*/ses-*/session.json`` (:data:`SESSION_HEADER`)
  in it, at or below the output folder, or any of its parents being one. That is refused
  even with ``--force`` (a data tree is never moved aside either). ``simulate``'s own
  simulated sessions (listed in its manifest) are its output, not participant data.

The check runs twice: :class:`OutputFolder` checks when it is made, so a command makes it
before any long step (a render, a study, a sweep) and a bad ``--out`` costs nothing; and
:meth:`OutputFolder.writing` checks again when it renames the new folder into place.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from labio import fsync_dir, write_text_atomic
from latency_lab._version import __version__
from latency_lab.errors import BAD_PATH_ERRORS, CLIError, one_line

__all__ = [
    "FORMAT",
    "MANIFEST",
    "MAX_FOLDERS_CHECKED",
    "SESSION_HEADER",
    "OutputFolder",
    "TooManyFolders",
    "add_force_argument",
    "command_arguments",
    "data_tree_above",
    "data_tree_at_or_below",
    "read_manifest",
    "refuse_data_tree",
    "utc_stamp",
]

#: The policy's manifest, in every output folder.
MANIFEST = "latency-lab-output.json"
#: Its ``format`` field; ``version`` is the manifest's own version.
FORMAT = "latency-lab-output"
FORMAT_VERSION = 1
#: The header of a session (``protocols.schema.HEADER_FILE``): ``sub-*/ses-*/`` folders
#: holding one make a participant data tree. Not imported: protocols is not needed here.
SESSION_HEADER = "session.json"

Kind = Literal["new", "empty", "own", "foreign"]


def add_force_argument(parser: Any, command: str, folder: str = "DIR", *,
                       note: str = "") -> None:
    """The ``--force`` option of a command whose output folder follows this policy."""
    parser.add_argument("--force", action="store_true",
                        help=f"move a non-empty {folder} that no {command} wrote aside to "
                             f"{folder.removeprefix('--out ')}.replaced-<time> (nothing is "
                             f"deleted{note})")


def utc_stamp(t: float | None = None) -> str:
    """``20261216T035500Z``: a UTC time for a file name."""
    return datetime.fromtimestamp(time.time() if t is None else t, UTC).strftime(
        "%Y%m%dT%H%M%SZ")


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _header_in(folder: Path) -> Path | None:
    """A ``sub-*/ses-*/session.json`` directly under ``folder``, or None."""
    try:
        subs = sorted(e.path for e in os.scandir(folder)
                      if e.name.startswith("sub-") and e.is_dir(follow_symlinks=False))
    except OSError:
        return None
    for sub in subs:
        try:
            sessions = sorted(e.path for e in os.scandir(sub)
                              if e.name.startswith("ses-") and e.is_dir(follow_symlinks=False))
        except OSError:
            continue
        for ses in sessions:
            header = Path(ses) / SESSION_HEADER
            if header.is_file():
                return header
    return None


def data_tree_above(path: str | os.PathLike[str]) -> tuple[Path, Path] | None:
    """The participant data tree that one of ``path``'s parents is, as ``(root, a session
    header in it)``; None if none is. ``path`` itself is not looked at."""
    p = Path(os.path.abspath(path))
    for parent in p.parents:
        header = _header_in(parent)
        if header is not None:
            return parent, header
    return None


#: The most folders :func:`data_tree_at_or_below` looks through (``--out ~`` must not walk
#: a whole home folder); past it, a foreign folder is not moved aside.
MAX_FOLDERS_CHECKED = 20000


class TooManyFolders(Exception):
    """:func:`data_tree_at_or_below` gave up after ``limit`` folders."""


def data_tree_at_or_below(path: str | os.PathLike[str], own: frozenset[str] = frozenset(),
                          *, limit: int = MAX_FOLDERS_CHECKED) -> Path | None:
    """A session header (``sub-*/ses-*/session.json``) at or below ``path``, except those
    whose path relative to ``path`` is in ``own`` (a command's own, simulated, output).
    Raises :class:`TooManyFolders` past ``limit`` folders."""
    root = Path(path)
    for n, (dirpath, dirnames, filenames) in enumerate(os.walk(root)):
        if n >= limit:
            raise TooManyFolders(limit)
        dirnames.sort()
        d = Path(dirpath)
        if (SESSION_HEADER in filenames and d.name.startswith("ses-")
                and d.parent.name.startswith("sub-")):
            header = d / SESSION_HEADER
            if header.relative_to(root).as_posix() not in own:
                return header
    return None


def refuse_data_tree(path: str | os.PathLike[str], command: str, *,
                     what: str = "--out", remedy: str | None = None) -> None:
    """Raise the policy's refusal if ``path`` (a file or folder to write) lies inside a
    participant data tree (one of its parents is one, symbolic links resolved)."""
    hit = data_tree_above(os.path.realpath(path))
    if hit is not None:
        root, header = hit
        raise CLIError(f"{path}: inside the participant data tree {root} (it holds "
                       f"{header}); latency-lab {command} never writes there (only latency-lab "
                       f"session does): {remedy or f'choose a {what} outside it'}")


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of an output folder, or None if it has none or it is not one."""
    p = Path(folder) / MANIFEST
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        return None
    return d


def _files(folder: Path) -> list[dict[str, Any]]:
    """Every file under ``folder`` (the manifest excepted), relative, with its size."""
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames.sort()
        for name in sorted(filenames):
            p = Path(dirpath) / name
            rel = p.relative_to(folder).as_posix()
            if rel != MANIFEST:
                out.append({"path": rel, "bytes": p.lstat().st_size})
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, str | int | float | bool) or v is None:
        return v
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return str(v)


@dataclass(frozen=True)
class _State:
    kind: Kind
    why: str = ""  # foreign: what makes it so
    own_files: frozenset[str] = frozenset()


class OutputFolder:
    """One command's output folder under the policy (see the module notes).

    Making one checks ``path`` at once (raising the one-line :class:`CLIError` of a refusal);
    :meth:`writing` gives the temporary sibling to write into and renames it into place.

    Parameters
    ----------
    path : path-like
        The folder (``--out``), as the user gave it: messages and :meth:`final` spell it so.
    command : str
        The subcommand (``analyze``, ``simulate``, ...): its manifest names it, and only its
        own earlier output is replaced without ``--force``.
    force : bool
        Move a foreign folder aside instead of refusing it.
    arguments : mapping, optional
        The command's arguments, for the manifest.
    flag : str
        The option that names the folder, for the messages (``--out``).
    tree_remedy : str, optional
        The remedy a data-tree refusal gives (default: choose another ``--out``).
    legacy : callable, optional
        ``legacy(folder)`` is true for a folder with no manifest that is nonetheless this
        command's own earlier output (an older version's); all of its files count as its own.
    echo : callable
        Where the note that a folder was moved aside goes (default stderr).
    """

    def __init__(self, path: str | os.PathLike[str], command: str, *, force: bool = False,
                 arguments: Mapping[str, Any] | None = None, flag: str = "--out",
                 tree_remedy: str | None = None,
                 legacy: Callable[[Path], bool] | None = None,
                 echo: Callable[[str], Any] | None = None):
        self.requested = Path(path)
        self.path = Path(os.path.realpath(path))
        self.command = command
        self.force = force
        self.arguments = dict(arguments or {})
        self.flag = flag
        self.tree_remedy = tree_remedy
        self.legacy = legacy
        self.echo = echo or (lambda m: print(m, file=sys.stderr, flush=True))
        self.staging: Path | None = None
        self.replaced: Path | None = None
        self.manifest: dict[str, Any] | None = None
        self._check()

    # -- the checks ------------------------------------------------------------------------
    def _remedy(self) -> str:
        return (f"choose another {self.flag}, or give --force to move it aside to "
                f"{self.requested}.replaced-<time>")

    def _classify(self) -> _State:
        p = self.path
        if not p.is_dir():
            return _State("new")
        try:
            entries = sorted(os.listdir(p))
        except OSError as exc:
            raise CLIError(f"{self.requested}: {one_line(exc)}") from None
        if not entries:
            return _State("empty")
        m = read_manifest(p)
        if m is None:
            if self.legacy is not None and self.legacy(p):
                return _State("own", own_files=frozenset(f["path"] for f in _files(p)))
            why = ("its " + MANIFEST + " is not readable" if (p / MANIFEST).exists()
                   else "it has no " + MANIFEST)
            return _State("foreign", why)
        if m.get("command") != self.command:
            return _State("foreign", f"it is the output of latency-lab {m.get('command')}")
        listed = {str(f.get("path")) for f in m.get("files", []) if isinstance(f, dict)}
        extra = sorted({f["path"] for f in _files(p)} - listed)
        if extra:
            more = f" and {len(extra) - 1} more" if len(extra) > 1 else ""
            return _State("foreign", f"it holds {extra[0]}{more}, which the earlier "
                                     f"latency-lab {self.command} did not write")
        return _State("own", own_files=frozenset(listed))

    def _check(self) -> _State:
        p, req = self.path, self.requested
        if p.exists() and not p.is_dir():
            raise CLIError(f"{req}: exists and is not a folder; choose another {self.flag}")
        cwd = Path(os.path.realpath(os.getcwd()))
        if cwd == p or p in cwd.parents:
            raise CLIError(f"{req}: is the current folder or holds it; latency-lab "
                           f"{self.command} replaces its output folder whole: choose another "
                           f"{self.flag}, e.g. a new folder inside this one")
        refuse_data_tree(req, self.command, what=self.flag, remedy=self.tree_remedy)
        state = self._classify()
        if state.kind in ("own", "foreign"):
            try:
                header = data_tree_at_or_below(p, state.own_files)
            except TooManyFolders:
                if state.kind == "foreign" and not self.force:
                    header = None  # refused below as foreign, whatever it holds
                else:
                    raise CLIError(f"{req}: holds more than {MAX_FOLDERS_CHECKED} folders, "
                                   f"too many to check for participant data; latency-lab "
                                   f"{self.command} will not replace or move it: choose "
                                   f"another {self.flag}") from None
            if header is not None:
                rel = header.relative_to(p)
                raise CLIError(f"{req}: holds participant data ({req / rel}); latency-lab "
                               f"{self.command} never writes into it or moves it (only "
                               f"latency-lab session writes there): "
                               f"{self.tree_remedy or f'choose another {self.flag}'}")
        if state.kind == "foreign" and not self.force:
            raise CLIError(f"{req}: not empty and not the output of an earlier latency-lab "
                           f"{self.command} ({state.why}); {self._remedy()}")
        return state

    # -- paths -----------------------------------------------------------------------------
    def final(self, path: str | os.PathLike[str]) -> Path:
        """Where ``path`` (a file written into the temporary folder) is once in place,
        spelled from the folder the user gave; other paths are returned as they are."""
        p = Path(path)
        if self.staging is not None:
            with contextlib.suppress(ValueError):
                return self.requested / p.relative_to(self.staging)
        with contextlib.suppress(ValueError):
            return self.requested / Path(os.path.realpath(p)).relative_to(self.path)
        return p

    def staged(self, path: str | os.PathLike[str]) -> Path:
        """Where to write ``path`` now: inside the temporary folder if ``path`` lies in the
        output folder (e.g. ``--video OUT/clip.mp4``; its folder is made), else ``path``."""
        p = Path(path)
        if self.staging is None:
            return p
        try:
            rel = Path(os.path.realpath(p)).relative_to(self.path)
        except ValueError:
            return p
        staged = self.staging / rel
        staged.parent.mkdir(parents=True, exist_ok=True)
        return staged

    # -- writing ---------------------------------------------------------------------------
    @contextmanager
    def writing(self) -> Iterator[Path]:
        """The temporary sibling folder to write into; on leaving, the manifest is written
        and the folder renamed into place (the old one replaced, or moved aside with
        ``--force``). On an error or an interrupt, the partial folder is removed and the old
        one left as it was."""
        self._check()
        started = time.time()
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.partial-", dir=parent))
        except BAD_PATH_ERRORS as exc:
            raise CLIError(f"{self.requested}: {exc.strerror or one_line(exc)}") from exc
        umask = os.umask(0o022)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # as a plain mkdir would make it
        self.staging = staging
        try:
            yield staging
            self._commit(started)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        finally:
            self.staging = None

    def _commit(self, started: float) -> None:
        staging = self.staging
        assert staging is not None
        self.manifest = {
            "format": FORMAT, "version": FORMAT_VERSION, "command": self.command,
            "software_version": __version__, "arguments": _jsonable(self.arguments),
            "started_utc": _iso(started),
            "finished_utc": _iso(time.time()), "files": _files(staging)}
        write_text_atomic(staging / MANIFEST, json.dumps(self.manifest, indent=2) + "\n")
        state = self._check()  # again: the folder may have changed while this ran
        p, parent = self.path, self.path.parent
        if state.kind in ("new", "empty"):
            os.replace(staging, p)  # an empty folder is replaced by the rename itself
        elif state.kind == "own":
            old = Path(tempfile.mkdtemp(prefix=f".{p.name}.old-", dir=parent))
            os.rename(p, old / p.name)
            try:
                os.rename(staging, p)
            except BaseException:
                os.rename(old / p.name, p)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:  # foreign, with --force
            aside = self._aside()
            os.rename(p, aside)
            try:
                os.rename(staging, p)
            except BaseException:
                os.rename(aside, p)
                raise
            self.replaced = aside
            self.echo(f"latency-lab {self.command}: moved the old {self.requested} aside to "
                      f"{self.requested.parent / aside.name} (--force; nothing deleted)")
        fsync_dir(parent)

    def _aside(self) -> Path:
        base = self.path.parent / f"{self.path.name}.replaced-{utc_stamp()}"
        aside, k = base, 1
        while aside.exists() or aside.is_symlink():
            k += 1
            aside = base.with_name(f"{base.name}-{k}")
        return aside


def command_arguments(args: Any) -> dict[str, Any]:
    """An argparse namespace's arguments, for the manifest (the handler left out)."""
    return {k: v for k, v in vars(args).items() if k != "func"}
