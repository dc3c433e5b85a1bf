"""What each of a study's conditions sets on the live display: the update policy, the tracker
URL and the stage (light field and geometry), resolved and checked before anything opens.

``[[conditions]]`` (``protocols.config``) keeps a condition's settings as the study file gives
them; here they meet the session's own (``--update``, ``--tracker``, the study's stage): a
condition without ``update`` uses ``--update``, without ``tracker`` the session's tracker,
``motion`` sets query parameters on that URL (for a synthetic tracker its head-motion
profile: ``freq_hz``, ``amplitude_m``, ...), and a condition's ``stimulus`` is loaded and
checked as ``[stimulus]`` is. A bad setting is a :class:`~latency_lab.errors.CLIError` that
names the study file, the condition and the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

from latency_lab.errors import CLIError
from latency_lab.stimulus import Stage, resolve_stage, tracker_url
from protocols import StudyConfig
from renderer_sim import RenderConfig, RendererError
from tracker import TrackerError
from tracker.sources import open_source
from tracker.sources.url import parse_source_url

__all__ = ["ConditionSetup", "condition_setups", "with_params"]


@dataclass(frozen=True)
class ConditionSetup:
    """One condition on the display: its name, update policy, tracker URL and stage."""

    name: str
    policy: str
    url: str
    stage: Stage | None


def with_params(url: str, params: tuple[tuple[str, str], ...]) -> str:
    """``url`` with each ``(key, value)`` of ``params`` set in its query (replaced where the
    URL has the key, appended where not); the other parameters keep their order."""
    if not params:
        return url
    parts = urlsplit(url)
    new = dict(params)
    query = [(k, new.pop(k) if k in new else v)
             for k, v in parse_qsl(parts.query, keep_blank_values=True)]
    query += sorted(new.items())
    return urlunsplit(parts._replace(query=urlencode(query, safe=":/.,")))


def condition_setups(study: StudyConfig, *, source: str, policy: str, url: str,
                     stage: Stage, video_mode_name: str | None = None
                     ) -> dict[str, ConditionSetup]:
    """Each condition's setup (an empty dict for a study without conditions).

    ``policy`` and ``url`` are the session's own (``--update``, ``--tracker``: the URL as
    given, before the viewing distance is added); ``stage`` the study's. A condition without
    a stimulus of its own shares ``stage`` (the same object, so the presenter keeps one
    renderer for it).
    """
    out: dict[str, ConditionSetup] = {}
    for c in study.conditions:
        where = f"{source}: [[conditions]] {c.name!r}"
        pol = c.update if c.update is not None else policy
        try:
            pol = str(RenderConfig(policy=pol).policy)
        except RendererError as e:
            raise CLIError(f"{where}: update: {e}") from None
        base = c.tracker if c.tracker is not None else url
        full = with_params(base, c.motion)
        try:
            if parse_source_url(full)[0] == "synthetic":  # its parameters checked now
                src = open_source(full, realtime=False)
                close = getattr(src, "close", None)
                if close is not None:
                    close()
        except TrackerError as e:
            key = "tracker" if c.tracker is not None else "motion"
            raise CLIError(f"{where}: {key}: {e}") from None
        own = stage
        if c.stimulus is not None:
            own = resolve_stage(dataclasses.replace(study, stimulus=c.stimulus),
                                source=f"{where} (stimulus)", video_mode_name=video_mode_name)
            if own.mode != stage.mode:  # pragma: no cover - one video mode per study
                raise CLIError(f"{where}: stimulus: its video mode differs from the study's")
        out[c.name] = ConditionSetup(c.name, pol, tracker_url(full, own.viewing_distance_m),
                                     own)
    return out
