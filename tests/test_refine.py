"""The compiled edge-line corner fit against the numpy version and the rendered truth."""

from __future__ import annotations

import numpy as np
import pytest

from fidtrack.render.effects import Effects
from fidtrack.render.scenes import envelope_world
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.backends import OpenCVBackend
from fidtrack.vision.detect.refine import refine_quads, refine_quads_numpy
from fidtrack.vision.errors import GeometryError


@pytest.fixture(scope="module")
def frames(renderer, spec):
    """Envelope frames (noise sigma 2, blur 0.5 px) with OpenCV's raw quads and the truth corners."""
    import cv2

    cam = CameraModel.default()
    renderer.set_camera(cam)
    det = OpenCVBackend(spec.marker_family)
    out = []
    for i in range(0, 144, 9):
        fr = renderer.render(envelope_world(i, 0, cam, spec), Effects(noise_sigma=2.0, blur_sigma=0.5),
                             np.random.default_rng([0, i, 1]))
        g = cv2.cvtColor(fr.image, cv2.COLOR_RGB2GRAY)
        truth = {m["marker_id"]: np.asarray(m["corners"]) for m in fr.truth["markers"] if m["visible"]}
        raw = [m for m in det.detect(g) if m.marker_id in truth]
        if raw:
            out.append((g, np.stack([m.corners for m in raw]), np.stack([truth[m.marker_id] for m in raw])))
    return out


def test_compiled_fit_matches_the_numpy_version_and_the_truth(frames):
    """Same corners as the vectorised version (exact bilinear against remap's 1/32 px grid), and as close to
    the truth."""
    diff, err_c, err_n = [], [], []
    for g, q, truth in frames:
        a, b = refine_quads(g, q), refine_quads_numpy(g, q)
        diff += list(np.linalg.norm(a - b, axis=2).ravel())
        err_c += list(np.linalg.norm(a - truth, axis=2).ravel())
        err_n += list(np.linalg.norm(b - truth, axis=2).ravel())
    assert len(diff) >= 100
    assert np.max(diff) <= 0.004  # measured 0.0014 px (first-moment edges)
    assert np.median(err_c) <= 1.02 * np.median(err_n) + 1e-4  # measured 0.0328 vs 0.0328 px
    assert np.median(err_c) <= 0.08  # measured 0.033 px (0.065 with half-level crossings); raw OpenCV 0.62 px
    raw = np.median(np.concatenate([np.linalg.norm(q - t, axis=2).ravel() for _, q, t in frames]))
    assert np.median(err_c) < 0.5 * raw


def test_a_settled_quad_gets_one_pass(frames):
    """From corners already refined the first pass moves them under 0.02 px: the result is that pass's."""
    from fidtrack.vision.detect import refine as R
    from fidtrack.vision.detect.refine_kernel import refine_kernel

    g, q, _ = frames[0]
    done = refine_quads(g, q)
    out, used = np.empty_like(done), np.empty(len(done), np.int64)
    refine_kernel(g, done, 8, 3, R._SETTLED_PX, R._FRAC, R._U, R._R_CELLS, R._END, R._FLAT, out, used)
    assert np.all(used == 1)
    assert np.max(np.linalg.norm(out - done, axis=2)) < R._SETTLED_PX
    out2, used2 = np.empty_like(q), np.empty(len(q), np.int64)
    refine_kernel(g, np.ascontiguousarray(q + 1.5), 8, 3, R._SETTLED_PX, R._FRAC, R._U, R._R_CELLS, R._END, R._FLAT, out2, used2)
    assert np.all(used2 >= 2)  # 1.5 px off: more than one pass


def test_input_checks_and_degenerate_quads():
    g = np.full((40, 40), 200, np.uint8)
    with pytest.raises(GeometryError):
        refine_quads(g, np.full((1, 4, 2), np.nan))
    with pytest.raises(GeometryError):
        refine_quads(np.zeros((40, 40, 3), np.uint8), np.zeros((1, 4, 2)))
    q = np.array([[[5.0, 5], [20, 5], [20, 20], [5, 20]]])
    assert np.array_equal(refine_quads(g, q), q)  # no edge in a flat image: the input is kept
    tiny = np.array([[[5.0, 5], [7, 5], [7, 7], [5, 7]]])
    assert np.array_equal(refine_quads(g, tiny), tiny)  # sides under 4 px
    assert refine_quads(g, np.zeros((0, 4, 2))).shape == (0, 4, 2)


@pytest.mark.parametrize("polarity", [1.0, -1.0])
def test_edge_offset_of_a_pixel_integrated_step_is_exact(polarity):
    """A step at a known sub-pixel position, integrated over each sample's unit width (a camera pixel) and
    blurred by a symmetric ramp: the first moment puts it where it is (analytic truth), on both polarities,
    where the half-level crossing of the sampled profile is off by up to ~0.08 px; a profile without a
    plateau at an end takes the crossing; under 10 grey levels of contrast, NaN."""
    from fidtrack.vision.detect import refine as R

    s = np.linspace(-3.0, 3.0, 25)[None, :].repeat(7, 0)
    edges = np.linspace(-1.2, 1.2, 7)

    def profile(e, width):
        """Pixels (centres at integers) holding the light share of their unit area for a ramp of ``width``
        centred on the step at e, read linearly between pixel centres at the offsets s, as the fit reads
        an image."""
        k = np.arange(-6, 7, dtype=float)
        fine = np.linspace(-0.5, 0.5, 201)
        x = k[None, :, None] + fine[None, None, :] - e[:, None, None]
        light = np.clip(0.5 + x / width, 0, 1).mean(-1)  # (E, K): the ramp averaged over each pixel
        light = light if polarity > 0 else 1 - light
        return np.stack([np.interp(s[i], k, light[i]) for i in range(len(e))])

    prof = 20 + 200 * profile(edges, 1.0)
    np.testing.assert_allclose(R._edge_offsets(prof, s), edges, atol=0.02)  # measured 0.009 px at most
    cross = R._crossings(prof, s)
    assert np.max(np.abs(cross - edges)) > 0.03  # the bias the first moment removes (measured 0.072 px)
    # no plateau at an end (a ramp wider than the profile): the crossing, not the first moment
    wide = 20 + 200 * profile(edges, 24.0)
    np.testing.assert_allclose(R._edge_offsets(wide, s), R._crossings(wide, s), atol=1e-12)
    assert np.all(np.isnan(R._edge_offsets(20 + 5 * profile(edges, 1.0), s)))


def test_an_empty_image_is_refused():
    with pytest.raises(GeometryError, match="grey"):
        refine_quads(np.zeros((0, 0), np.uint8), np.zeros((1, 4, 2)) + 1)
