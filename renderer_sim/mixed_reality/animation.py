r"""Motion in a mixed-reality scene: objects that move and spin, lights that turn.

A scene declares its motion in an ``[animation]`` table (the format is in
:mod:`~renderer_sim.mixed_reality.scene`'s notes)::

    [[animation.objects]]
    name = "vase"                  # an object of the scene
    move_m_s = [0.01, 0.0, 0.0]    # metres per second (at the scene's screen_w_m, scaled with it)
    spin_deg_s = [0.0, 90.0, 0.0]  # degrees per second about x, then y, then z

    [[animation.lights]]
    light = 0                      # the light's index in [[lights]]
    turn_deg_s = 30.0              # degrees per second about `axis` (right-handed)
    axis = [0.0, 1.0, 0.0]         # default: up
    pivot = [0.0, 0.0, -0.06]      # optional: the light's position orbits this point too

At time ``t`` (seconds, the frame time of ``render --frames N --fps F``: ``t = --time + i / F``)
an object is where the scene puts it, rotated about the centre of its bounds by
``spin_deg_s * t`` (Euler angles about x, then y, then z, as ``rotation_deg``), then moved by
``move_m_s * t`` (:meth:`Renderer.transform_object`). A light's direction is rotated by
``turn_deg_s * t`` about ``axis``; with a ``pivot`` its position is rotated about the pivot
too (a point light, which has no direction, turns only about a pivot). Motion is a pure
function of ``t``: a frame does not depend on the frames rendered before it, which is what
lets a cluster's workers render any frame in any order and still match a single process.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from renderer_sim.mixed_reality.raster import Renderer
    from renderer_sim.mixed_reality.scene import Light

__all__ = ["Animation", "Animator", "LightTurn", "ObjectMotion", "parse_animation",
           "rotate_about"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ObjectMotion:
    """An object moving at ``move_m_s`` and spinning at ``spin_deg_s`` (see the notes)."""

    name: str
    move_m_s: Vec3 = (0.0, 0.0, 0.0)
    spin_deg_s: Vec3 = (0.0, 0.0, 0.0)

    def at(self, t_s: float) -> tuple[Vec3, Vec3]:
        """``(position, rotation_deg)`` for :meth:`Renderer.transform_object` at ``t_s``."""
        m, s = self.move_m_s, self.spin_deg_s
        return ((m[0] * t_s, m[1] * t_s, m[2] * t_s), (s[0] * t_s, s[1] * t_s, s[2] * t_s))


@dataclass(frozen=True)
class LightTurn:
    """Light ``light`` turning at ``turn_deg_s`` about ``axis`` (through ``pivot``)."""

    light: int
    turn_deg_s: float
    axis: Vec3 = (0.0, 1.0, 0.0)
    pivot: Vec3 | None = None

    def at(self, light: Light, t_s: float) -> Light:
        """The light as it is at ``t_s`` (``light`` as the scene puts it)."""
        angle = self.turn_deg_s * t_s
        d = rotate_about(light.direction, self.axis, angle)
        if self.pivot is None:
            return replace(light, direction=d)
        p = np.asarray(light.position, dtype=np.float64) - np.asarray(self.pivot)
        q = np.asarray(rotate_about(tuple(p), self.axis, angle)) + np.asarray(self.pivot)
        return replace(light, direction=d, position=(float(q[0]), float(q[1]), float(q[2])))


@dataclass(frozen=True)
class Animation:
    """A scene's motion (empty: a still scene)."""

    objects: tuple[ObjectMotion, ...] = ()
    lights: tuple[LightTurn, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.objects or self.lights)

    def scaled(self, s: float) -> Animation:
        """The motion of the scene scaled uniformly by ``s`` (speeds and pivots in metres)."""
        if s == 1.0 or not self:
            return self
        objs = tuple(replace(m, move_m_s=_mul(m.move_m_s, s)) for m in self.objects)
        lights = tuple(replace(lt, pivot=None if lt.pivot is None else _mul(lt.pivot, s))
                       for lt in self.lights)
        return Animation(objs, lights)

    def lights_at(self, lights: Sequence[Light], t_s: float) -> tuple[Light, ...]:
        """``lights`` (as the scene puts them) at ``t_s``."""
        out = list(lights)
        for turn in self.lights:
            out[turn.light] = turn.at(lights[turn.light], t_s)
        return tuple(out)


def _mul(v: Vec3, s: float) -> Vec3:
    return float(v[0]) * s, float(v[1]) * s, float(v[2]) * s


def rotate_about(v: Vec3, axis: Vec3, angle_deg: float) -> Vec3:
    """``v`` rotated by ``angle_deg`` about ``axis`` (right-handed; Rodrigues' formula)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    x = np.asarray(v, dtype=np.float64)
    a = math.radians(angle_deg)
    r = x * math.cos(a) + np.cross(k, x) * math.sin(a) + k * float(k @ x) * (1 - math.cos(a))
    return float(r[0]), float(r[1]), float(r[2])


class Animator:
    """Puts a :class:`Renderer`'s scene where its animation has it at a time.

    Made on a renderer whose objects and lights are still as the scene puts them (it keeps
    those lights); :meth:`apply` is cheap when the time has not changed.
    """

    def __init__(self, renderer: Renderer):
        self.renderer = renderer
        self.animation: Animation = renderer.scene.animation
        self.base_lights = renderer.scene.lights
        self.t_s: float | None = None

    def apply(self, t_s: float) -> None:
        if not self.animation or self.t_s == t_s:
            return
        r = self.renderer
        for m in self.animation.objects:
            pos, rot = m.at(t_s)
            r.transform_object(m.name, position=pos, rotation_deg=rot)
        if self.animation.lights:
            r.set_lights(self.animation.lights_at(self.base_lights, t_s))
        self.t_s = t_s


_ANIM = {"objects", "lights"}
_OBJ = {"name", "move_m_s", "spin_deg_s"}
_LIGHT = {"light", "turn_deg_s", "axis", "pivot"}


def parse_animation(v: Any, c: Any, object_names: Sequence[str],
                    lights: Sequence[Light]) -> Animation:
    """The ``[animation]`` table ``v`` of a scene, checked with the scene parser's context
    ``c`` (its ``table``, ``string``, ``number``, ``vec3`` and ``err`` methods) against the
    scene's objects and lights."""
    d = c.table(v, "animation", _ANIM)

    def entries(k: str) -> list[Any]:
        return _entries(d.get(k, []), c, f"animation.{k}")

    objs = []
    seen: set[str] = set()
    for i, o in enumerate(entries("objects")):
        where = f"animation.objects[{i}]"
        o = c.table(o, where, _OBJ)
        if "name" not in o:
            raise c.err(where, "missing key 'name' (the object that moves)")
        name = c.string(o["name"], f"{where}.name")
        if name not in object_names:
            raise c.err(f"{where}.name", f"no object {name!r} in the scene (objects: "
                                         f"{', '.join(object_names)})")
        if name in seen:
            raise c.err(f"{where}.name", f"object {name!r} is animated twice")
        seen.add(name)
        objs.append(ObjectMotion(name, c.vec3(o.get("move_m_s", [0, 0, 0]), f"{where}.move_m_s"),
                                 c.vec3(o.get("spin_deg_s", [0, 0, 0]), f"{where}.spin_deg_s")))
    turns = []
    used: set[int] = set()
    for i, lt in enumerate(entries("lights")):
        where = f"animation.lights[{i}]"
        lt = c.table(lt, where, _LIGHT)
        k = lt.get("light")
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(lights):
            raise c.err(f"{where}.light", f"must be the index of a light, 0 to "
                                          f"{len(lights) - 1}, got {k!r}" if lights else
                        "the scene has no lights to turn")
        if k in used:
            raise c.err(f"{where}.light", f"light {k} is animated twice")
        used.add(k)
        if "turn_deg_s" not in lt:
            raise c.err(where, "missing key 'turn_deg_s' (degrees per second)")
        turn = c.number(lt["turn_deg_s"], f"{where}.turn_deg_s")
        axis = c.vec3(lt.get("axis", [0.0, 1.0, 0.0]), f"{where}.axis", nonzero=True)
        pivot = c.vec3(lt["pivot"], f"{where}.pivot") if "pivot" in lt else None
        if lights[k].type == "point" and pivot is None:
            raise c.err(where, f"light {k} is a point light, which has no direction: it "
                               f"turns only about a 'pivot'")
        if lights[k].type == "directional" and pivot is not None:
            raise c.err(f"{where}.pivot", f"light {k} is directional and has no position")
        turns.append(LightTurn(k, turn, axis, pivot))
    return Animation(tuple(objs), tuple(turns))


def _entries(v: Any, c: Any, where: str) -> list[Any]:
    if not isinstance(v, list):
        raise c.err(where, "must be a list of tables ([[" + where + "]])")
    return v
