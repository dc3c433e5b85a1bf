"""Light-field sequences as a study's stimulus (issue 17): which folders are one, loading, the
checks and what to record.

A folder is a sequence (:class:`renderer_sim.sequence.LightFieldSequence`'s format) when its
``manifest.json`` says so (``format`` ``latency-lab.lightfield-sequence``, as
:meth:`~renderer_sim.sequence.LightFieldSequence.save_folder` and ``latency-lab render SCENE
--frames N --fps F --lightfield K`` write it), or when it holds ``frame_0000/lightfield.npy``
and no ``lightfield.npy`` of its own. A study names one as ``[stimulus] sequence``; replay
also takes one as ``--lightfield FOLDER``.

Each content frame is a ``lightfield.npy``/``lightfield.json`` pair: the sidecar's geometry
holds, and frame 0 is checked against the config and the video mode as one light field is
(:func:`latency_lab.stimulus.check_fits`). The frame rate is ``stimulus.fps`` where given,
else the manifest's ``fps``. Only ``replay`` draws a sequence
(:class:`renderer_sim.seq_render.SequenceRenderer`); a session refuses one in one line.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from latency_lab.errors import CLIError
from protocols.config import GeometryConfig, StimulusConfig
from renderer_sim import LightField, RendererError
from renderer_sim.sequence import LightFieldSequence
from renderer_sim.timing import VideoMode

__all__ = ["SEQUENCE_FORMAT", "is_sequence", "load_sequence"]

#: ``format`` of a sequence folder's ``manifest.json``.
SEQUENCE_FORMAT = "latency-lab.lightfield-sequence"


def is_sequence(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a light-field sequence folder (module notes)."""
    p = Path(path)
    if not p.is_dir():
        return False
    man = p / "manifest.json"
    if man.is_file():
        try:
            if json.loads(man.read_text(encoding="utf-8")).get("format") == SEQUENCE_FORMAT:
                return True
        except (OSError, ValueError, AttributeError, UnicodeDecodeError):
            pass
    return (p / "frame_0000" / "lightfield.npy").exists() and not (p / "lightfield.npy").exists()


def _sha256(root: Path, n_frames: int) -> str:
    """sha256 of the sequence: of each frame's ``frame_NNNN/lightfield.npy`` name and sha256."""
    from latency_lab.stimulus import file_sha256

    h = hashlib.sha256()
    for f in range(n_frames):
        npy = root / f"frame_{f:04d}" / "lightfield.npy"
        h.update(f"{npy.parent.name}/{npy.name}\0{file_sha256(npy)}\n".encode())
    return h.hexdigest()


def load_sequence(stim: StimulusConfig, geo: GeometryConfig, mode: VideoMode, path: str,
                  where: str) -> tuple[LightFieldSequence, LightField, dict[str, Any]]:
    """The sequence at ``path``, its frame 0 (checked as one light field is, by the caller)
    and what to record of it; every refusal is one line naming ``where``."""
    from latency_lab.stimulus import _load

    p = Path(path)
    if not p.is_dir():
        raise CLIError(f"{path}: no such sequence folder ({where}); name the folder of "
                       "frame_NNNN/ light fields that latency-lab render SCENE --frames N "
                       "--lightfield K wrote")
    # Frame 0 as one light field: the sidecar's geometry against the config's.
    first = p / "frame_0000"
    if not (first / "lightfield.npy").exists():
        raise CLIError(f"{first / 'lightfield.npy'}: missing ({where}); each frame_NNNN/ of "
                       "a sequence needs lightfield.npy and lightfield.json")
    lf0, _ = _load(stim, geo, mode, str(first), where)
    try:
        seq = LightFieldSequence.from_folder(p, fps=stim.fps)
    except RendererError as e:
        hint = ("; give stimulus.fps in the study config" if "fps" in str(e) else "")
        raise CLIError(f"{e} ({where}{hint})") from None
    except OSError as e:
        raise CLIError(f"{e.filename or path}: cannot read the sequence ({e.strerror or e}; "
                       f"{where})") from None
    fps = seq.clock.fps
    rec: dict[str, Any] = {
        "kind": "sequence", "path": str(p.resolve()), "name": seq.name,
        "frames": seq.n_frames, "fps": f"{fps.numerator}/{fps.denominator}",
        "fps_hz": float(fps), "end": seq.end, "shape": list(seq.data.shape),
        "sha256": _sha256(p, seq.n_frames)}
    return seq, lf0, rec
