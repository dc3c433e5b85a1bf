"""The public API of each package is exactly its ``__all__`` (as httpx tests its own)."""

from __future__ import annotations

import importlib
import types

import pytest


@pytest.mark.parametrize("name", ["tracker", "renderer_sim", "protocols", "analysis",
                                  "latency_lab", "renderer_sim.mixed_reality"])
def test_all_lists_exactly_the_public_names(name):
    mod = importlib.import_module(name)
    public = {n for n, v in vars(mod).items()
              if (not n.startswith("_") or n == "__version__")
              and not isinstance(v, types.ModuleType) and n != "annotations"}
    assert set(mod.__all__) == public
    for n in mod.__all__:
        assert hasattr(mod, n)


@pytest.mark.parametrize("name", ["tracker.arm", "tracker.hci", "tracker.stream",
                                  "tracker.sources", "tracker.trace", "tracker.delay",
                                  "tracker.motion", "tracker.unwrap", "tracker.emulator",
                                  "tracker.framing", "tracker.samples", "renderer_sim.timing",
                                  "renderer_sim.lightfield", "renderer_sim.geometry",
                                  "renderer_sim.timeline", "renderer_sim.kernels",
                                  "renderer_sim.simulator", "renderer_sim.display",
                                  "renderer_sim.live", "protocols.psychometric",
                                  "protocols.staircase", "protocols.interleave",
                                  "protocols.observers", "protocols.schema", "protocols.config",
                                  "protocols.session", "protocols.simulate",
                                  "protocols.estimate", "protocols.validate",
                                  "protocols.fit", "analysis.load", "analysis.estimates",
                                  "analysis.group", "analysis.figures",
                                  "analysis.sim_figures", "analysis.report",
                                  "analysis.bids", "analysis.validate",
                                  "latency_lab.progress", "latency_lab.pipeline",
                                  "latency_lab.sweep", "latency_lab.live", "latency_lab.pump",
                                  "latency_lab.errors", "latency_lab.cli",
                                  "latency_lab.commands.analyze", "latency_lab.commands.bench",
                                  "latency_lab.commands.demo", "latency_lab.commands.render",
                                  "latency_lab.commands.replay", "latency_lab.commands.session",
                                  "latency_lab.commands.simulate",
                                  "latency_lab.commands.tracker", "latency_lab.bench.analysis",
                                  "latency_lab.bench.mixed_reality",
                                  "latency_lab.bench.protocols", "latency_lab.bench.renderer",
                                  "latency_lab.bench.tracker", "renderer_sim.mixed_reality.hpo",
                                  "renderer_sim.mixed_reality.raytrace",
                                  "renderer_sim.mixed_reality.projection",
                                  "renderer_sim.mixed_reality.mesh",
                                  "renderer_sim.mixed_reality.scene",
                                  "renderer_sim.mixed_reality.raster",
                                  "renderer_sim.mixed_reality.reference",
                                  "renderer_sim.mixed_reality.colour",
                                  "renderer_sim.mixed_reality.environment",
                                  "renderer_sim.mixed_reality.camera",
                                  "renderer_sim.mixed_reality.calibration",
                                  "renderer_sim.mixed_reality.outputs"])
def test_submodule_all_names_exist(name):
    mod = importlib.import_module(name)
    assert mod.__all__
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing
