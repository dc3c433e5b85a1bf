"""``latency-lab replay`` of a light-field sequence (issue 17): the flags, the latency split,
the renderer and what the summary adds.

A replay draws a sequence when its ``--config``'s ``[stimulus]`` names a ``sequence`` or its
``--lightfield`` is a sequence folder (:mod:`latency_lab.stimulus_seq`). ``--latency-ms L``
is split as ``latency_applies`` says (:func:`renderer_sim.seq_render.split_latency`): the
viewpoint part delays the poses in the delay line, the content part shows the content that
much late (``SequenceRenderer.content_latency_ns``). Content time 0 is the simulated raster's
start (host time 0 of the replay's timeline). ``--content-policy`` and ``--latency-applies``
override the config's ``content_policy`` and ``latency_applies``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from latency_lab.errors import CLIError, user_path
from latency_lab.stimulus import Stage
from protocols import StudyConfig, load_study
from renderer_sim import RenderConfig, RendererInputError
from renderer_sim.seq_render import (
    CONTENT_SUMMARY_COLUMNS,
    LATENCY_APPLIES,
    SequenceRenderer,
    split_latency,
)
from renderer_sim.sequence import CONTENT_POLICIES

__all__ = ["SEQ_LINE_COLUMNS", "SeqOptions", "add_sequence_arguments", "seq_options"]

#: lines.csv's column of a sequence (``--per-line``).
SEQ_LINE_COLUMNS = ("content_err_ns",)


def add_sequence_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--content-policy", choices=CONTENT_POLICIES, default=None,
                   help="with a light-field sequence: the content frame a line draws, the one "
                        "current at the frame's start, at the line's latch, or the two around "
                        "it blended (default: the config's stimulus.content_policy, else line)")
    p.add_argument("--latency-applies", choices=LATENCY_APPLIES, default=None,
                   help="with a light-field sequence: what --latency-ms delays, the viewpoint "
                        "(the poses), the content (the scene's time) or both (default: the "
                        "config's stimulus.latency_applies, else viewpoint)")


@dataclass(frozen=True)
class SeqOptions:
    """How a replay draws its sequence."""

    content_policy: str
    latency_applies: str

    def split_ns(self, latency_ns: int) -> tuple[int, int]:
        """``(viewpoint_ns, content_ns)`` of the injected latency."""
        return split_latency(latency_ns, self.latency_applies)

    def renderer(self, stage: Stage, cfg: RenderConfig, latency_ns: int) -> SequenceRenderer:
        assert stage.sequence is not None
        try:
            return SequenceRenderer(stage.sequence, cfg, content_policy=self.content_policy,
                                    content_latency_ns=self.split_ns(latency_ns)[1])
        except RendererInputError as e:
            raise CLIError(f"--update {cfg.policy}: {e}") from None

    def record(self, latency_ns: int) -> dict[str, Any]:
        """What the summary's ``stimulus`` adds: the policy and the latency split."""
        vp, ct = self.split_ns(latency_ns)
        return {"content_policy": self.content_policy, "latency_applies": self.latency_applies,
                "latency_split_ms": {"viewpoint": vp / 1e6, "content": ct / 1e6}}

    @staticmethod
    def summary(met: dict[str, np.ndarray]) -> dict[str, float]:
        """The run's content-time error: the RMS over frames of each frame's RMS (every frame
        has the same lines) and the largest magnitude."""
        rms, mx = (np.asarray(met[c], dtype=np.float64) for c in CONTENT_SUMMARY_COLUMNS)
        return {"content_err_rms_ms": float(np.sqrt(np.mean(rms**2))),
                "content_err_max_ms": float(np.max(mx))}


def seq_options(stage: Stage, config: str | os.PathLike[str] | None,
                content_policy: str | None, latency_applies: str | None,
                vq: str | None) -> SeqOptions | None:
    """The sequence options of a replay (None without a sequence), checked before anything
    is written: the flags over the config's keys; --vq and the flags without a sequence are
    refused in one line."""
    flags = [f for f, v in (("--content-policy", content_policy),
                            ("--latency-applies", latency_applies)) if v is not None]
    if stage.sequence is None:
        if flags:
            raise CLIError(f"replay: {' and '.join(flags)} go{'es' if len(flags) == 1 else ''}"
                           " with a light-field sequence (stimulus.sequence in --config, or "
                           "--lightfield FOLDER of frame_NNNN/ light fields); leave "
                           f"{'it' if len(flags) == 1 else 'them'} out")
        return None
    if vq is not None:
        raise CLIError(f"replay: --vq compresses one light field, not the sequence "
                       f"{stage.stimulus.get('path')}; leave out --vq")
    study = StudyConfig()
    if config is not None:
        with user_path(config):
            study = load_study(config)
    st = study.stimulus
    return SeqOptions(content_policy or st.content_policy,
                      latency_applies or st.latency_applies)
