"""Detection API and backends on rendered frames with known corners."""

from __future__ import annotations

import numpy as np
import pytest

from fidtrack.vision.errors import FamilyError, SpecError
from fidtrack.render.world import LooseMarker, Robot, World
from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.detect.backends import APRILTAG3_FAMILIES
from fidtrack.vision.detect.detector import Detector


@pytest.fixture(scope="module")
def frame(renderer, spec):
    renderer.set_camera(CameraModel.default())
    T = np.eye(4)
    from fidtrack.render.scenes import card_rotation

    T[:3, :3] = card_rotation(np.pi)
    T[:3, 3] = (1.4, -0.35, 0.3)
    bad = spec.unregistered_ids(1)[0]
    world = World(robots=(Robot.at(1, 0.9, 0.05, 0.35, spec),),
                  loose_markers=(LooseMarker(T_W_M=T, marker_id=bad, family=spec.family),))
    return renderer.render(world), bad


def visible_truth(fr):
    return {m["marker_id"]: np.asarray(m["corners"]) for m in fr.truth["markers"] if m["visible"]}


@pytest.mark.parametrize("backend", ["opencv", "apriltag3", "hybrid"])
def test_backends_agree_with_the_camera_model(frame, spec, backend):
    """Corners of every backend, after refinement, within 0.1 px of the projected truth (mean)."""
    fr, bad = frame
    det = Detector(registry=spec, backend=backend).detect(fr.image[:, :, ::-1])
    truth = visible_truth(fr)
    got = {f.marker_id: f for f in det.faces}
    assert set(truth) <= set(got)
    errs = np.concatenate([np.linalg.norm(got[i].corners - c, axis=1) for i, c in truth.items()])
    assert errs.mean() <= 0.1 and errs.max() <= 0.3
    assert got[bad].unknown and got[bad].robot_id is None
    for i in truth:
        if i != bad:
            assert (got[i].robot_id, got[i].face_index) == (1, i - 5)


def test_apriltag3_corner_convention_without_refinement(frame, spec):
    """The +0.5 px AprilTag convention and its corner order are converted: raw AT3 corners are close too."""
    fr, _ = frame
    det = Detector(registry=spec, backend="apriltag3", refine=False).detect(fr.image)
    truth = visible_truth(fr)
    errs = np.concatenate([np.linalg.norm(f.corners - truth[f.marker_id], axis=1) for f in det.faces
                           if f.marker_id in truth])
    assert np.median(errs) < 0.35
    shifted = np.concatenate([np.linalg.norm(f.corners + 0.5 - truth[f.marker_id], axis=1) for f in det.faces
                              if f.marker_id in truth])
    assert np.median(errs) < np.median(shifted)


def test_no_registry_returns_every_marker_unknown(frame, spec):
    fr, bad = frame
    det = Detector(family="DICT_APRILTAG_36h11").detect(fr.image)
    assert {f.marker_id for f in det.faces} >= set(visible_truth(fr))
    assert all(f.unknown for f in det.faces)


def test_grey_colour_and_16bit_inputs_give_the_same_ids(frame, spec):
    import cv2

    fr, _ = frame
    d = Detector(registry=spec)
    grey = cv2.cvtColor(fr.image, cv2.COLOR_RGB2GRAY)
    deep = grey.astype(np.uint16) * 64 + 100  # a 14-bit camera's range
    ids = [sorted(f.marker_id for f in d.detect(im).faces) for im in (grey, fr.image[:, :, ::-1], deep)]
    assert ids[0] == ids[1] == ids[2] and len(ids[0]) >= 3


def test_stage_timings_are_reported(frame, spec):
    det = Detector(registry=spec).detect(frame[0].image)
    assert set(det.timings) == {"convert", "decode", "refine", "reconcile"}
    assert all(v >= 0 for v in det.timings.values())


def test_nothing_in_a_blank_image(spec):
    assert Detector(registry=spec).detect(np.full((480, 640), 200, np.uint8)).faces == []


@pytest.mark.parametrize("kw, err", [
    (dict(family="DICT_4X4_50"), SpecError),  # differs from the structure's
    (dict(backend="magic"), FamilyError),
])
def test_bad_detector_arguments(spec, kw, err):
    with pytest.raises(err):
        Detector(registry=spec, **kw)


def test_apriltag3_refuses_families_it_cannot_decode():
    with pytest.raises(FamilyError, match="cannot decode"):
        Detector(family="DICT_4X4_50", backend="apriltag3")
    assert "tag36h11" in APRILTAG3_FAMILIES and Detector(family="DICT_4X4_50").backend_name == "opencv"


def test_apriltag3_detector_is_destroyed_in_a_safe_order():
    """pupil-apriltags destroys the tag families, then the detector, which walks them again (a use after
    free that segfaulted about one demo run in two). Ours detaches the families first."""
    from fidtrack.vision.detect.backends import _safe_apriltag_detector

    det = _safe_apriltag_detector()(families="tag36h11")
    calls = []

    class Recording:
        def __init__(self, lib):
            self._lib = lib

        def __getattr__(self, name):
            fn = getattr(self._lib, name)

            class Call:
                restype = None

                def __call__(self, *a):
                    calls.append(name)
                    fn.restype = self.restype
                    return fn(*a)

            return Call()

    det.libc = Recording(det.libc)
    det.__del__()
    det.tag_detector_ptr = None  # destroyed above; nothing left for the collector
    assert calls == ["apriltag_detector_clear_families", "tag36h11_destroy", "apriltag_detector_destroy"]


def test_the_peer_package_is_named_only_where_its_safe_detector_is_built():
    """A bench that built pupil-apriltags' ``Detector`` itself crashed a CI worker (a bus error in its
    ``__del__``, reproduced within 20 in-process runs of bench_marker_pose with MALLOC_PERTURB_). Every peer
    detector is built by ``backends._safe_apriltag_detector``: the package's import name appears in no source
    or page of the repository but vision/detect/backends.py, so no alias, submodule import or copied docs
    example can build one another way."""
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    name = "pupil" + "_apriltags"  # spelled apart: this file is scanned too
    folders = ("vision", "render", "markers", "bench", "tests", "docs", "assets")
    files = [p for d in folders for p in (repo / d).rglob("*")
             if p.suffix in (".py", ".md", ".yaml", ".txt") and "__pycache__" not in p.parts]
    files += [repo / "README.md"]
    offenders = [str(p.relative_to(repo)) for p in files
                 if p != repo / "vision" / "detect" / "backends.py" and name in p.read_text(errors="replace")]
    assert len(files) > 100 and offenders == []


def test_the_peer_runs_unsharpened_as_docs_commands_says():
    """docs/commands.md: pupil-apriltags stores ``decode_sharpening`` through ``int()``, so AprilTag 3's 0.25
    reaches the C detector as 0. Read back from the detector's own struct; a version of the bindings that
    passes 0.25 on fails this, and the page's sentence must go."""
    from fidtrack.vision.detect.backends import _safe_apriltag_detector

    det = _safe_apriltag_detector()(families="tag36h11", nthreads=1, decode_sharpening=0.25)
    assert det.tag_detector_ptr.contents.decode_sharpening == 0.0
    det.tag_detector_ptr.contents.decode_sharpening = 0.25  # the struct holds a double: 0.25 can be written
    assert det.tag_detector_ptr.contents.decode_sharpening == 0.25
