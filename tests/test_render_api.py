"""renderer_sim's modules outside mixed_reality: what each exports, the error hierarchy, and
the names that renderer_sim.display keeps for the modules that used to live in it."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import renderer_sim
from renderer_sim import (
    MissingDependencyError,
    RendererError,
    RendererFileExistsError,
    RendererFileNotFoundError,
    RendererInputError,
    SetupError,
    display,
)

MODULES = ["frames", "images", "video", "sinks", "window", "display", "geometry", "kernels",
           "lightfield", "live", "simulator", "timeline", "timing"]


@pytest.mark.parametrize("name", MODULES)
def test_module_all_names_exist_and_are_sorted(name):
    mod = importlib.import_module(f"renderer_sim.{name}")
    assert mod.__all__ and sorted(mod.__all__) == mod.__all__
    assert not [n for n in mod.__all__ if not hasattr(mod, n)]


def test_display_re_exports_the_split_modules():
    """Every name display exported before the split is the same object in its new module."""
    homes = {"frames": ["check_frame", "fit_rect"],
             "images": ["PngSequenceWriter", "encode_png", "read_png"],
             "video": ["VideoWriter", "read_video_frames"],
             "sinks": ["HeadlessSink", "PngSink", "PresentInfo", "Sink", "VideoSink"],
             "window": ["DisplayUnavailable", "Window", "key_name"]}
    moved = sorted(n for names in homes.values() for n in names)
    assert sorted(set(display.__all__) - {"open_sink"}) == moved
    for home, names in homes.items():
        mod = importlib.import_module(f"renderer_sim.{home}")
        for n in names:
            assert getattr(display, n) is getattr(mod, n), n


def test_error_hierarchy():
    assert issubclass(RendererInputError, RendererError) and issubclass(RendererInputError,
                                                                        ValueError)
    assert issubclass(RendererFileNotFoundError, FileNotFoundError)
    assert issubclass(RendererFileExistsError, FileExistsError)
    assert issubclass(SetupError, RuntimeError)
    assert issubclass(MissingDependencyError, SetupError)
    assert issubclass(MissingDependencyError, ImportError)
    assert issubclass(display.DisplayUnavailable, SetupError)
    for cls in (RendererInputError, RendererFileNotFoundError, RendererFileExistsError,
                SetupError, MissingDependencyError):
        assert issubclass(cls, RendererError)
        assert cls.__name__ in renderer_sim.__all__


@pytest.mark.parametrize("make", [
    lambda: renderer_sim.get_mode("no-such-mode"),
    lambda: renderer_sim.parse_policy("sometimes"),
    lambda: renderer_sim.VideoMode("bad", 25_175_000, 640, 16, 96, 48, 480, 10, 2, -1),
    lambda: renderer_sim.HostLoop(period_ns=0),
    lambda: renderer_sim.FixedPoint(weight_bits=0),
    lambda: renderer_sim.LightFieldGeometry(n_views=1),
    lambda: renderer_sim.LightField(np.zeros((2, 4, 4), dtype=np.float32)),
    lambda: renderer_sim.synthetic_lightfield("cubes"),
    lambda: renderer_sim.RenderConfig(blend="cubic"),
    lambda: renderer_sim.PoseTimeline(np.array([0, 0]), np.zeros((2, 3)), np.zeros((2, 3))),
    lambda: renderer_sim.PoseBuffer(keep_ns=0),
    lambda: renderer_sim.PoseBuffer().timeline(),
    lambda: renderer_sim.eye_coefficients(np.zeros(2), renderer_sim.LightFieldGeometry()),
    lambda: display.open_sink("screen"),
    lambda: display.HeadlessSink(keep=-1),
    lambda: display.check_frame(np.zeros((2, 2))),
])
def test_bad_input_is_a_renderer_input_error(make):
    with pytest.raises(RendererInputError) as info:
        make()
    assert isinstance(info.value, ValueError)  # callers that catch ValueError still do


def test_missing_light_field_files_are_renderer_file_not_found(tmp_path):
    with pytest.raises(RendererFileNotFoundError, match=r"no such light-field file"):
        renderer_sim.LightField.from_npy(tmp_path / "none.npy")
    with pytest.raises(RendererFileNotFoundError, match=r"no files match '\*\.png'"):
        renderer_sim.LightField.from_folder(tmp_path)
