"""``latency-lab session``: one participant session of the study, in real time.

The tracker feeds the delay line, the JIT simulator renders each frame with per-scanline
viewpoints and presents it in a window (or headless), and the protocol runs the staircases;
:mod:`latency_lab.live` holds the presenter (the loop, the baseline latency of the display,
tracker dropouts). Here: the command's arguments, the observer (``--observer``), and the
session folder (refused if it exists, unless ``--resume`` or ``--force``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

from latency_lab._version import __version__
from latency_lab.conditions import ConditionSetup, condition_setups
from latency_lab.errors import CLIError, user_path
from latency_lab.live import (
    BaselineFileError,
    LivePresenter,
    PresentError,
    load_baseline,
    parse_present,
)
from latency_lab.lsl_out import SessionOutlets, require_pylsl
from latency_lab.stimulus import add_stage_arguments, resolve_stage, tracker_url, video_mode
from protocols import (
    ConfigError,
    KeyboardObserver,
    ProtocolError,
    ProtocolInputError,
    QueueKeySource,
    SessionRunner,
    SimulatedObserver,
    StudyConfig,
    TerminalKeySource,
    load_study,
    read_header,
    session_dir,
)
from protocols.estimate import staircase_threshold_text
from protocols.observers import KeySource
from protocols.schema import header_stage, write_header
from protocols.session import Interrupted, check_session_ids
from protocols.simulate import check_threshold
from renderer_sim import RenderConfig, RendererError
from renderer_sim.display import Window

__all__ = ["DEFAULT_TRACKER", "add_arguments", "git_exposure", "parse_observer"]

DEFAULT_TRACKER = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"


def parse_observer(spec: str, *, keys: KeySource | None = None,
                   on_pause: Callable[[], Any] | None = None,
                   on_resume: Callable[[], Any] | None = None
                   ) -> tuple[KeyboardObserver | SimulatedObserver, bool]:
    """``keyboard`` or ``simulated[:threshold=15,slope=3.5,lapse=0.02,seed=0,function=..]``.

    Returns ``(observer, waits_for_keys)``.
    """
    name, _, rest = spec.partition(":")
    if name == "keyboard":
        if rest:
            raise CLIError(f"--observer keyboard takes no parameters, got {rest!r}")
        return KeyboardObserver(keys if keys is not None else TerminalKeySource(),
                                on_pause=on_pause, on_resume=on_resume), True
    if name == "simulated":
        kw: dict[str, Any] = {"threshold_ms": 15.0, "slope": 3.5, "lapse": 0.02, "seed": 0}
        names = {"threshold": "threshold_ms", "threshold_ms": "threshold_ms", "slope": "slope",
                 "lapse": "lapse", "seed": "seed", "function": "function"}
        for part in filter(None, rest.split(",")):
            k, eq, v = part.partition("=")
            if not eq or k not in names:
                raise CLIError(f"--observer simulated: unknown parameter {part!r}; valid: "
                               f"threshold, slope, lapse, seed, function")
            try:
                kw[names[k]] = v if k == "function" else (int(v) if k == "seed" else float(v))
            except ValueError:
                raise CLIError(f"--observer simulated: {k}={v!r} is not a number") from None
        return SimulatedObserver(**kw), False
    raise CLIError(f"--observer {spec!r}: choose keyboard or simulated[:threshold=..,"
                   f"slope=..,lapse=..,seed=..]")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Run one session of the study in real time: the tracker feeds the delay "
                     "line, the JIT simulator renders each frame with per-scanline viewpoints "
                     "and presents it in a window (or headless); 1/2 or the arrow keys answer, "
                     "Escape pauses and a second Escape aborts with everything saved.")
    p.add_argument("--participant", required=True, metavar="ID")
    p.add_argument("--session", type=int, default=1, metavar="N")
    p.add_argument("--config", metavar="study.toml", help="the study design (default: built in)")
    p.add_argument("--tracker", default=DEFAULT_TRACKER, metavar="URL",
                   help="tracker source URL (default: synthetic sway paced by the clock)")
    p.add_argument("--observer", default="keyboard", metavar="SPEC",
                   help="keyboard (default) or simulated[:threshold=15,slope=3.5,lapse=0.02,"
                        "seed=0]")
    p.add_argument("--display", choices=("window", "headless"), default="window")
    p.add_argument("--data", default="data", metavar="DIR",
                   help="data directory (default ./data, relative to where the command runs; "
                        "a warning is printed when it lies inside a git work tree that does "
                        "not ignore it, as participant data could be committed by accident)")
    p.add_argument("--resume", action="store_true", help="continue a crashed or aborted session")
    p.add_argument("--force", action="store_true",
                   help="start over: the existing session folder is kept, renamed aside")
    p.add_argument("--fullscreen", action="store_true")
    p.add_argument("--update", default="scanline", metavar="POLICY",
                   help="viewpoint update policy (default scanline, the hardware)")
    add_stage_arguments(p, frames="the live frames")
    p.add_argument("--dropout-ms", type=float, default=300.0)
    p.add_argument("--recover-s", type=float, default=10.0)
    p.add_argument("--present", default="vsync", metavar="MODE",
                   help="vsync (default: whole frames at the vertical blank), frameslices:N "
                        "(vsync off, each of N slices drawn just before the raster reaches "
                        "it: a real display tears there) or auto (frameslices where the "
                        "display can tear, vsync headless and under Xvfb); the mode that "
                        "ran is printed and recorded as display.present_mode")
    p.add_argument("--baseline", metavar="FILE",
                   help="a photodiode.json (latency-lab calibrate photodiode) recorded as the "
                        "baseline latency instead of the session's own estimate")
    p.add_argument("--lsl-markers", action="store_true",
                   help="send the session's events (trials, intervals with their latency, "
                        "responses, pauses, aborts) as LSL markers (README: LSL outlets)")
    p.add_argument("--lsl-poses", action="store_true",
                   help="send the true and the delayed eye positions as an LSL stream at the "
                        "tracker's rate")
    p.add_argument("--lsl-name", default=None, metavar="PREFIX",
                   help="the LSL streams are named PREFIX-markers and PREFIX-poses (default "
                        "latency-lab)")
    p.add_argument("--lsl-wait", type=float, default=None, metavar="SECONDS",
                   help="before the first trial, wait up to this long for a recorder "
                        "(LabRecorder) to connect to every LSL outlet (default 0: do not wait)")
    p.set_defaults(func=_cmd)


def git_exposure(folder: str | os.PathLike[str]) -> Path | None:
    """The git work tree that holds ``folder`` without ignoring it, else None.

    The nearest folder above it (or itself) with a ``.git`` is the work tree; ``git
    check-ignore`` says whether its ignore rules cover ``folder``. Without git, or where git
    cannot say, a folder inside a work tree counts as exposed.
    """
    path = Path(os.path.abspath(folder))
    root = next((d for d in (path, *path.parents) if (d / ".git").exists()), None)
    if root is None:
        return None
    git = shutil.which("git")
    if git is not None:
        try:
            # The trailing slash: a rule like "/data/" matches only folders, and the data
            # folder may not exist yet.
            rc = subprocess.run([git, "-C", str(root), "check-ignore", "-q", "--",
                                 str(path.relative_to(root)) + "/"],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, timeout=10).returncode
        except (OSError, subprocess.SubprocessError):
            rc = 128
        if rc == 0:
            return None
    return root


def _check_early(args: argparse.Namespace) -> None:
    """Every argument that can be checked without opening anything, before the window, the
    tracker and the baseline run."""
    try:
        check_session_ids(args.participant, args.session)
    except ConfigError as exc:
        flag = "--participant" if "participant" in str(exc) else "--session"
        raise CLIError(f"session {flag}: {exc}") from None
    if not (math.isfinite(args.dropout_ms) and args.dropout_ms > 0):
        raise CLIError(f"session --dropout-ms must be a positive number, got {args.dropout_ms}")
    if not (math.isfinite(args.recover_s) and args.recover_s >= 0):
        raise CLIError(f"session --recover-s must be a number >= 0, got {args.recover_s}")
    try:
        RenderConfig(policy=args.update)
    except RendererError as exc:
        raise CLIError(f"session --update: {exc}") from None
    if args.kernel is not None:
        try:
            RenderConfig(kernel=args.kernel)
        except RendererError as exc:  # gl without moderngl: the line says what to install
            raise CLIError(f"session --kernel: {exc}") from None
    parse_observer(args.observer)  # a bad spec fails before anything opens
    try:
        parse_present(args.present)
    except PresentError as exc:
        raise CLIError(f"session {exc}") from None
    args.baseline_result = None
    if args.baseline is not None:
        try:
            args.baseline_result = load_baseline(args.baseline)
        except BaselineFileError as exc:
            raise CLIError(f"session --baseline {exc}") from None
    if args.video_mode is not None:
        video_mode(args.video_mode, what="session --video-mode")
    if os.path.exists(args.data) and not os.path.isdir(args.data):
        raise CLIError(f"session --data {args.data}: not a folder; name the data folder")
    args.pylsl = None
    given = [f for f, v in (("--lsl-name", args.lsl_name), ("--lsl-wait", args.lsl_wait))
             if v is not None]
    if given and not (args.lsl_markers or args.lsl_poses):
        raise CLIError(f"session {given[0]} names an LSL outlet, but none is open: add "
                       "--lsl-markers and/or --lsl-poses")
    args.lsl_name = "latency-lab" if args.lsl_name is None else args.lsl_name
    args.lsl_wait = 0.0 if args.lsl_wait is None else args.lsl_wait
    if not (args.lsl_name and all(ch.isascii() and (ch.isalnum() or ch in "-_.")
                                  for ch in args.lsl_name)):
        raise CLIError(f"session --lsl-name {args.lsl_name!r}: use ASCII letters, digits, "
                       "'-', '_' or '.'")
    if not (math.isfinite(args.lsl_wait) and args.lsl_wait >= 0):
        raise CLIError(f"session --lsl-wait must be a number of seconds >= 0, got "
                       f"{args.lsl_wait}")
    if args.lsl_markers or args.lsl_poses:  # pylsl, before anything opens
        args.pylsl = require_pylsl("--lsl-markers" if args.lsl_markers else "--lsl-poses")


def _warn_budget(msg: str) -> None:
    """An interval over its render budget: one line on the terminal, during the session."""
    print(f"latency-lab session: warning: {msg}", file=sys.stderr, flush=True)


def _with_overrides(study: StudyConfig, args: argparse.Namespace) -> StudyConfig:
    """The study with ``--video-mode`` and ``--lightfield`` in its geometry and stimulus (so
    that they are logged, hashed and checked on ``--resume`` as the config's own are)."""
    if args.video_mode is not None:
        study = dataclasses.replace(
            study, geometry=dataclasses.replace(study.geometry, mode=args.video_mode))
    if args.lightfield is not None:
        study = dataclasses.replace(study, stimulus=dataclasses.replace(
            study.stimulus, lightfield=os.path.abspath(args.lightfield), base_dir=""))
    return study


def _interrupted(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signal.Signals(signum).name)


def _cmd(args: argparse.Namespace) -> int:
    if args.resume and args.force:
        raise CLIError("session: give --resume or --force, not both")
    _check_early(args)
    # SIGTERM ends the session as Ctrl-C does: recorded in session.json as interrupted.
    old = signal.signal(signal.SIGTERM, _interrupted)
    try:
        return _session(args)
    except KeyboardInterrupt as exc:
        how = getattr(exc, "signal_name", "SIGINT")
        folder = session_dir(args.data, args.participant, args.session)
        try:
            hdr = read_header(folder)
        except Exception:
            hdr = {}
        if hdr.get("status") == "interrupted":
            print(f"latency-lab: the session was interrupted ({how}) after trial "
                  f"{hdr.get('last_trial', 0)}; everything so far is saved in {folder}: "
                  "continue with --resume", file=sys.stderr)
        else:
            print(f"latency-lab: interrupted ({how}) before the session began; nothing was "
                  "recorded", file=sys.stderr)
        return 128 + int(getattr(signal, how, signal.SIGINT))
    finally:
        signal.signal(signal.SIGTERM, old)


def _stage_of_old_session(folder: Path, study: Any, stage: Any,
                          args: argparse.Namespace) -> Any:
    """The stage a resumed session goes on with: a session recorded before the stimulus and
    geometry were (no ``display.stimulus`` in its header) showed the built-in light field
    captured at 0.6 m, so it goes on with that, not with today's default."""
    try:
        hdr = read_header(folder)
    except ProtocolError:
        return stage  # the runner reports a broken header, naming it
    old = header_stage(hdr)
    if (old["recorded"] or stage.stimulus.get("kind") != "builtin"
            or study.geometry.capture_z_m is not None):
        return stage
    then = dataclasses.replace(study, geometry=dataclasses.replace(
        study.geometry, capture_z_m=float(old["geometry"]["capture_z_m"])))
    return resolve_stage(then, source=args.config or "the built-in study design",
                         video_mode_name=args.video_mode, lightfield=args.lightfield)


def _session(args: argparse.Namespace) -> int:
    study = StudyConfig()
    if args.config:
        with user_path(args.config):
            study = load_study(args.config)
    study = _with_overrides(study, args)
    # The light field and the geometry, checked against each other before anything opens.
    stage = resolve_stage(study, source=args.config or "the built-in study design",
                          video_mode_name=args.video_mode, lightfield=args.lightfield)
    if args.observer.partition(":")[0] == "simulated":
        probe, _ = parse_observer(args.observer)
        assert isinstance(probe, SimulatedObserver)
        try:
            check_threshold(probe.threshold_ms, study)
        except ProtocolInputError as e:  # legal, but it cannot be measured: say so
            print(f"latency-lab session: warning: --observer: {e}", file=sys.stderr)
    folder = session_dir(args.data, args.participant, args.session)
    exists = (folder / "trials.csv").exists() or (folder / "session.json").exists()
    if exists and not (args.resume or args.force):
        raise CLIError(f"{folder}: this participant's session is already recorded; "
                       f"continue it with --resume or start over with --force")
    if args.resume and not exists:
        raise CLIError(f"{folder}: no session to resume")
    if args.resume and exists:
        stage = _stage_of_old_session(folder, study, stage, args)
    # Each condition's policy, tracker and stage, checked before anything is written.
    setups = condition_setups(study, source=args.config or "the built-in study design",
                              policy=args.update, url=args.tracker, stage=stage,
                              video_mode_name=args.video_mode)
    if args.force and exists:
        aside = folder.with_name(f"{folder.name}.replaced-{time.strftime('%Y%m%dT%H%M%S')}")
        with user_path(folder):
            shutil.move(str(folder), str(aside))
        print(f"the old session was moved aside to {aside}", file=sys.stderr)
    root = git_exposure(args.data)
    if root is not None:
        print(f"latency-lab session: warning: the data folder {args.data} is inside the git "
              f"work tree {root}, which does not ignore it: participant data could be "
              "committed by accident; add it to that .gitignore or choose --data outside",
              file=sys.stderr)
    lsl = None
    if args.pylsl is not None:  # markers from now on, so that a recorder can connect
        lsl = SessionOutlets(args.pylsl, prefix=args.lsl_name, participant=args.participant,
                             session=args.session, markers=args.lsl_markers,
                             poses=args.lsl_poses)
    try:
        return _live(args, study, stage, lsl, setups)
    finally:
        if lsl is not None:
            lsl.close()


def _open_lsl(args: argparse.Namespace, lsl: SessionOutlets, pres: LivePresenter) -> None:
    """The pose outlet (at the tracker's rate), the presenter's events, the record in
    ``display.lsl``, and the wait for a recorder (``--lsl-wait``)."""
    poses = lsl.open_poses(pres.rate_hz)
    if poses is not None:
        pres.pump.on_poses = poses.push
    pres.on_event = lsl.emit
    pres.display_info["lsl"] = lsl.record()
    print(f"latency-lab session: LSL outlets: {lsl.describe()}", file=sys.stderr, flush=True)
    if args.lsl_wait > 0 and not lsl.wait(args.lsl_wait):
        print(f"latency-lab session: warning: --lsl-wait: no recorder connected to every LSL "
              f"outlet within {args.lsl_wait:g} s; the session goes on", file=sys.stderr,
              flush=True)


def _resumes(folder: Path) -> int:
    try:
        return len(read_header(folder).get("resumes", []))
    except ProtocolError:
        return -1


def _record_resumed_lsl(folder: Path, lsl: SessionOutlets, before: int) -> None:
    """A resumed run's outlets, in its entry of the header's ``resumes`` (where the runner
    added one: a refused resume records nothing)."""
    try:
        hdr = read_header(folder)
    except ProtocolError:
        return
    if before >= 0 and len(hdr.get("resumes", [])) > before:
        hdr["resumes"][-1]["lsl"] = lsl.record()
        write_header(folder, hdr)


def _live(args: argparse.Namespace, study: StudyConfig, stage: Any,
          lsl: SessionOutlets | None, setups: dict[str, ConditionSetup] | None = None) -> int:
    folder = session_dir(args.data, args.participant, args.session)
    window = None
    keys = None
    if args.display == "window":
        window = Window(640, 480, title=f"latency-lab session {args.participant}",
                        fullscreen=args.fullscreen,
                        vsync=not args.present.startswith("frameslices"))
        keys = QueueKeySource()
    try:
        pres = LivePresenter(tracker_url(args.tracker, stage.viewing_distance_m),
                             window=window, keys=keys,
                             wait_for_keys=args.observer == "keyboard" and window is not None,
                             dropout_ms=args.dropout_ms, recover_s=args.recover_s,
                             renderer_config={"policy": args.update,
                                              **({"kernel": args.kernel} if args.kernel
                                                 else {}),
                                              **stage.renderer_config()},
                             stage=stage, present=args.present,
                             baseline=args.baseline_result, conditions=setups)
        if keys is not None:
            keys.pump = pres.idle
        on_pause, on_resume = pres.paused_screen, pres.respond_screen
        if lsl is not None:  # a pause while the response is awaited (the keyboard observer)
            on_pause = lsl.wrap("pause", on_pause, during="response")
            on_resume = lsl.wrap("resume", on_resume, during="response")
        observer, _ = parse_observer(args.observer, keys=keys, on_pause=on_pause,
                                     on_resume=on_resume)
        try:
            pres.open()
            di = pres.display_info
            if args.present != "vsync" or args.baseline is not None:  # say what ran
                print(f"latency-lab session: present mode: {di['present_mode']} "
                      f"({di['present_mode_reason']}); raster: {di['raster']}; baseline "
                      f"from {'the session' if di['baseline_source'] == 'swap' else args.baseline}",
                      file=sys.stderr, flush=True)
            b = pres.display_info.get("baseline_latency_ms")
            iqr = pres.display_info.get("baseline_iqr_ms")
            hz = pres.display_info.get("display_refresh_hz")
            print(f"baseline latency of this display: "
                  f"{'n/a' if b is None else f'{b:.2f} ms'} "
                  f"({pres.display_info.get('baseline_frames', 0)} frames"
                  f"{'' if iqr is None else f', IQR {iqr:.2f} ms'}"
                  f"{'' if hz is None else f', refresh {hz:.1f} Hz'})", flush=True)
            if lsl is not None:
                _open_lsl(args, lsl, pres)
            runner = SessionRunner(study, participant=args.participant, session=args.session,
                                   data_dir=args.data, observer=observer, presenter=pres,
                                   software_version=__version__, warn=_warn_budget,
                                   on_event=lsl.emit if lsl is not None else None)
            before = _resumes(folder) if args.resume else -1
            try:
                with user_path(args.data):  # the log and the traces go under --data
                    res = runner.resume() if args.resume else runner.run()
            finally:
                if lsl is not None and args.resume:
                    _record_resumed_lsl(folder, lsl, before)
        finally:
            pres.close()
    finally:
        if window is not None:
            window.close()
    summ = read_header(res.folder).get("summary", {}).get("staircases", [])
    th = ", ".join(staircase_threshold_text(s.get("threshold_ms"), s.get("flag") or "")
                   for s in summ) or ", ".join(map(staircase_threshold_text, res.thresholds_ms))
    print(f"session {res.status}: {res.n_trials} trials; staircase thresholds (reversal "
          f"averages): {th}")
    for n in pres.notices:
        print(f"note: {n}")
    print(f"data: {res.folder}")
    if res.status != "completed":
        why = read_header(res.folder).get("abort_reason", "")
        print(f"latency-lab: the session was {res.status} ({why}); everything so far is "
              f"saved: continue with --resume", file=sys.stderr)
        return 1
    return 0
