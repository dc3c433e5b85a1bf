"""Scene motion (``[animation]``, renderer_sim.mixed_reality.animation) and the pieces the
cluster render is made of, in one process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality import Renderer, get_display
from renderer_sim.mixed_reality.animation import Animator, LightTurn, rotate_about
from renderer_sim.mixed_reality.distributed import GivenFrames, assign_modules
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, Light, parse_scene


def _scene(animation=None, **changes):
    d = json.loads(json.dumps(BUILTIN_SCENES["museum-case"]))
    d.update(changes)
    if animation is not None:
        d["animation"] = animation
    return parse_scene(d, source="test scene")


def test_rotation_and_light_turns():
    assert rotate_about((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 90.0) == pytest.approx((0, 0, -1))
    assert rotate_about((0.0, 0.0, 1.0), (0.0, 2.0, 0.0), 90.0) == pytest.approx((1, 0, 0))
    spot = Light(type="spot", position=(1.0, 0.5, 0.0), direction=(0.0, -1.0, 1.0))
    turned = LightTurn(0, 45.0, pivot=(0.0, 0.0, 0.0)).at(spot, 2.0)  # 90 degrees
    assert turned.position == pytest.approx((0.0, 0.5, -1.0))
    assert turned.direction == pytest.approx((1.0, -1.0, 0.0))
    assert LightTurn(0, 45.0).at(spot, 2.0).position == spot.position


def test_animation_is_parsed_checked_and_scaled():
    sc = _scene({"objects": [{"name": "vase", "move_m_s": [0.01, 0, 0],
                              "spin_deg_s": [0, 30, 0]}],
                 "lights": [{"light": 0, "turn_deg_s": 10, "pivot": [0, 0, -0.06]}]})
    anim = sc.animation
    assert anim.objects[0].at(2.0) == ((0.02, 0.0, 0.0), (0.0, 60.0, 0.0))
    big = sc.scaled(sc.screen_w_m * 3).animation
    assert big.objects[0].move_m_s == pytest.approx((0.03, 0, 0))
    assert big.lights[0].pivot == pytest.approx((0, 0, -0.18))
    assert big.objects[0].spin_deg_s == (0.0, 30.0, 0.0)  # angles do not scale
    assert not _scene().animation


@pytest.mark.parametrize(("animation", "needle"), [
    ({"bogus": []}, "unknown key 'bogus'"),
    ({"objects": {"name": "vase"}}, "animation.objects: must be a list"),
    ({"objects": [{"spin_deg_s": [0, 1, 0]}]}, "missing key 'name'"),
    ({"objects": [{"name": "vase"}, {"name": "vase"}]}, "animated twice"),
    ({"objects": [{"name": "vase", "move_m_s": [0, 1]}]}, "move_m_s: must be a list of 3"),
    ({"lights": [{"light": 5, "turn_deg_s": 1}]}, "must be the index of a light, 0 to 1"),
    ({"lights": [{"light": 0}]}, "missing key 'turn_deg_s'"),
    ({"lights": [{"light": 1, "turn_deg_s": 1, "pivot": [0, 0, 0]}]}, "directional"),
    ({"lights": [{"light": 0, "turn_deg_s": 1, "axis": [0, 0, 0]}]}, "non-zero vector"),
])
def test_bad_animations_say_where(animation, needle):
    with pytest.raises(RendererInputError, match="test scene: animation") as e:
        _scene(animation)
    assert needle in str(e.value)


def test_a_turned_light_renders_as_a_scene_authored_that_way(gl):
    """set_lights refits and redraws the shadow maps: the spot turned by the animation gives
    the image of a scene whose spot was written turned (and differs from the still one)."""
    display = get_display("small")
    turn = LightTurn(0, 20.0, axis=(0.0, 1.0, 0.0), pivot=(0.0, 0.0, -0.06))
    moving = _scene({"lights": [{"light": 0, "turn_deg_s": 20.0, "pivot": [0, 0, -0.06]}]})
    lt = turn.at(moving.lights[0], 1.5)
    d = json.loads(json.dumps(BUILTIN_SCENES["museum-case"]))
    d["lights"][0].update(position=list(lt.position), direction=list(lt.direction))
    authored = parse_scene(d, source="turned")
    with Renderer(moving, display, ctx=gl) as r:
        still = r.render_module(8, 0.0)
        Animator(r).apply(1.5)
        got = r.render_module(8, 0.0)
        assert r.stats.shadow_passes == 2  # the maps were drawn again for the turned light
    with Renderer(authored, display, ctx=gl) as r:
        want = r.render_module(8, 0.0)
    assert np.array_equal(got, want)
    assert np.abs(got.astype(int) - still).max() > 20
    with Renderer(moving, display, ctx=gl) as r, \
            pytest.raises(RendererInputError, match="same types"):
        r.set_lights(r.scene.lights[:1])


def test_modules_are_striped_over_workers_and_pictures_are_given():
    assert assign_modules(list(range(7)), 3) == [[0, 3, 6], [1, 4], [2, 5]]
    assert assign_modules([4, 5], 3) == [[4], [5]]  # a worker with none is left out
    with pytest.raises(RendererInputError):
        assign_modules([1], 0)
    feed = GivenFrames("video:x.mp4", 8, 6)
    pic = np.zeros((6, 8, 3), np.uint8)
    feed.give(0.5, pic)
    assert feed.frame(0.5) is pic
    with pytest.raises(RendererInputError, match=r"t = 0\.6"):
        feed.frame(0.6)
