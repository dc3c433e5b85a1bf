"""Shared test configuration.

Hypothesis profiles (``HYPOTHESIS_PROFILE``, default ``ci``):

* ``ci``: derandomized, so that every run, in CI and locally, tries the same examples; each
  test runs the number of examples it names (or 100);
* ``nightly``: fresh random examples, ten times as many (tests scale their own counts with
  :func:`hyp.examples`);
* ``dev``: fresh random examples at the ``ci`` counts, for exploring while editing.

Warnings are errors (pyproject.toml), and numpy floating-point faults raise. OpenGL is pinned to
Mesa's software rasteriser (llvmpipe), as pygfx pins its golden images, so that the golden
images and the bit-exactness tests mean the same on a machine with a GPU driver.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from hyp import PROFILE, examples
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "nightly", deadline=None, max_examples=examples(100),
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(PROFILE)

# Mesa's llvmpipe through EGL, whatever else the machine offers (set before any GL import, and
# inherited by the CLI subprocesses the tests start).
os.environ["__EGL_VENDOR_LIBRARY_FILENAMES"] = os.environ.get(
    "LATENCY_LAB_TEST_EGL_VENDOR", "/usr/share/glvnd/egl_vendor.d/50_mesa.json")
os.environ["LIBGL_ALWAYS_SOFTWARE"] = "1"
os.environ["GALLIUM_DRIVER"] = "llvmpipe"

# A test run started in the background by a non-interactive shell (`cmd &`, nohup) inherits
# SIGINT ignored, and so would every session the tests start: the tests that press Ctrl-C
# (SIGINT) would see sessions run to the end. A Python handler here makes the children the
# tests exec start with SIGINT's default action, as from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    with np.errstate(all="raise"):
        yield


@pytest.fixture(scope="session")
def default_lf():
    """The paper's 128 x 512 x 512 light field of the built-in analytic scene (32 MiB)."""
    from renderer_sim.lightfield import synthetic_lightfield

    return synthetic_lightfield()


@pytest.fixture(scope="session")
def rig():
    from tracker import Rig

    return Rig.default()


@pytest.fixture
def emulator():
    """Start emulators with ``emulator(*args)``; all are killed at the end of the test."""
    from helpers import Emulator

    made = []

    def make(*args):
        e = Emulator(*args)
        made.append(e)
        return e

    yield make
    for e in made:
        e.kill()


@pytest.fixture(scope="module")
def xvfb():
    """A private Xvfb server; DISPLAY points at it while the module's tests run."""
    import signal
    import subprocess
    import tempfile

    from helpers import start_xvfb

    with tempfile.TemporaryFile() as log:
        proc, name = start_xvfb(log)
        try:
            with pytest.MonkeyPatch.context() as mp:
                mp.setenv("DISPLAY", name)
                yield name
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="rewrite the golden reference images (tests/data/mr_golden) from "
                          "this machine's renders instead of comparing with them")


@pytest.fixture(scope="module")
def gl_ctx():
    """A headless OpenGL context (EGL; Mesa llvmpipe on these machines), checked for GL
    errors when the module's tests are done."""
    from renderer_sim.mixed_reality.gl import GLUnavailable, create_context

    try:
        ctx = create_context()
    except GLUnavailable as e:  # pragma: no cover - .ci/run installs Mesa's EGL
        pytest.skip(str(e))
    renderer = ctx.info.get("GL_RENDERER", "")
    assert "llvmpipe" in renderer, (
        f"the GL tests are pinned to Mesa llvmpipe, but EGL gave {renderer!r}")
    yield ctx
    err = ctx.error
    ctx.release()
    assert err == "GL_NO_ERROR", f"OpenGL error left at the end of the module: {err}"


@pytest.fixture
def gl(gl_ctx):
    """The module's GL context, asserted free of GL errors after each test."""
    yield gl_ctx
    assert gl_ctx.error == "GL_NO_ERROR"
