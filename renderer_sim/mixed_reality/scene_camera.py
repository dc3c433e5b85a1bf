"""A scene file's ``[camera]`` table and ``[[cameras]]`` array (see
:mod:`~renderer_sim.mixed_reality.scene`'s notes), parsed with the scene parser's checks so
that every message names the file and the key.

``[camera]``: ``source``, ``fov_deg``, ``mix``, ``gain``, and the lights estimated from the
camera image (:mod:`~renderer_sim.mixed_reality.camera_lighting`): ``lights`` (K, a power of
two up to 1024; 0, the default, for none), ``light_smoothing`` (in [0, 1), default 0.5) and
``light_shadows`` (how many of them cast shadows; default as many as the texture units
allow). ``[[cameras]]``: several cameras (:mod:`~renderer_sim.mixed_reality.camera_rig`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

__all__ = ["CAMERA_KEYS", "parse_camera"]

#: The keys of ``[camera]``.
CAMERA_KEYS = {"source", "fov_deg", "mix", "gain", "lights", "light_smoothing",
               "light_shadows"}


def parse_camera(c: Any, d: dict, spec: type) -> Any:
    """The scene's camera spec (``spec``: the scene's CameraSpec class) from ``d``'s
    ``camera`` and ``cameras``; ``c`` is the scene parser's checker."""
    cam = spec()
    if "camera" in d:
        e = c.table(d["camera"], "camera", CAMERA_KEYS)
        cam = replace(cam, source="synthetic")
        if "source" in e:
            cam = replace(cam, source=c.string(e["source"], "camera.source"))
        if "fov_deg" in e:
            cam = replace(cam, fov_deg=c.number(e["fov_deg"], "camera.fov_deg", lo=1.0,
                                                hi=170.0))
        if "mix" in e:
            cam = replace(cam, mix=c.number(e["mix"], "camera.mix", lo=0.0, hi=1.0))
        if "gain" in e:
            cam = replace(cam, gain=c.number(e["gain"], "camera.gain", lo=0.0))
        if "lights" in e:
            k = e["lights"]
            if isinstance(k, bool) or not isinstance(k, int) or not (
                    k == 0 or (1 <= k <= 1024 and not k & (k - 1))):
                raise c.err("camera.lights", f"must be 0 or a power of two from 1 to 1024 "
                                             f"(the lights estimated from the camera), got {k!r}")
            cam = replace(cam, lights=k)
        if "light_smoothing" in e:
            v = c.number(e["light_smoothing"], "camera.light_smoothing", lo=0.0)
            if not v < 1.0:
                raise c.err("camera.light_smoothing", f"must be in [0, 1), got {v!r}")
            cam = replace(cam, light_smoothing=v)
        if "light_shadows" in e:
            n = e["light_shadows"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise c.err("camera.light_shadows", f"must be an integer >= 0, got {n!r}")
            cam = replace(cam, light_shadows=n)
        if ("light_smoothing" in e or "light_shadows" in e) and not cam.lights:
            raise c.err("camera", "light_smoothing and light_shadows need camera.lights")
    if "cameras" in d:
        cam = _rig(c, d, cam)
    return cam


def _rig(c: Any, d: dict, cam: Any) -> Any:
    """``[[cameras]]`` (:func:`~renderer_sim.mixed_reality.camera_rig.parse_rig`); one camera
    looking out of the display (+z, up +y) is the display's own camera, drawn as today."""
    from renderer_sim.mixed_reality.camera_rig import parse_rig

    if isinstance(d.get("camera"), dict) and "source" in d["camera"]:
        raise c.err("cameras", "give either camera.source or [[cameras]], not both ([camera] "
                               "keeps mix and gain for the rig)")
    rig = parse_rig(d["cameras"], c.err, c.vec3, c.number, c.string, c.table)
    if len(rig) == 1 and rig[0].direction == (0.0, 0.0, 1.0) and rig[0].up == (0.0, 1.0, 0.0):
        return replace(cam, source=rig[0].source, fov_deg=rig[0].fov_deg)
    return replace(cam, source=None, rig=rig)
