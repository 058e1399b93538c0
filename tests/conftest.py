"""Shared fixtures. One renderer per test session (pyrender contexts are costly and fragile)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def spec():
    from fidtrack.markers.structure import load_structure

    return load_structure()


@pytest.fixture(scope="session")
def renderer():
    """A session-wide SceneRenderer on the default camera; tests switch cameras with set_camera."""
    from fidtrack.vision.errors import GLUnavailableError
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.camera.model import CameraModel

    try:
        r = SceneRenderer(CameraModel.default())
    except GLUnavailableError as e:  # pragma: no cover - the CI machine has EGL
        pytest.fail(f"headless OpenGL is required for the render tests: {e}")
    yield r
    r.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
