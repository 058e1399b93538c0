import numpy as np
import pytest

from fidtrack.vision.errors import FamilyError
from fidtrack.markers.families import APRILTAG_FAMILIES, available_families, canonical_name, get_family


@pytest.mark.parametrize("name, canon", [
    ("tag36h11", "tag36h11"), ("DICT_APRILTAG_36h11", "tag36h11"), ("DICT_APRILTAG_36H11", "tag36h11"),
    ("apriltag_25h9", "tag25h9"), ("TAG16H5", "tag16h5"), ("DICT_4X4_50", "DICT_4X4_50"), ("4x4_50", "DICT_4X4_50"),
    ("dict_5x5_100", "DICT_5X5_100"), ("aruco_original", "DICT_ARUCO_ORIGINAL"),
    ("DICT_ARUCO_MIP_36h12", "DICT_ARUCO_MIP_36h12"),
])
def test_spellings(name, canon):
    assert canonical_name(name) == canon


@pytest.mark.parametrize("name", ["", "tag99h1", "DICT_4X4_51", "qr", None, "tagStandard41h12"])
def test_unknown_or_unsupported(name):
    with pytest.raises(FamilyError):
        canonical_name(name)


def test_every_opencv_dictionary_is_available():
    import cv2

    names = available_families()
    for n in dir(cv2.aruco):
        if n.startswith("DICT_"):
            assert canonical_name(n) in names
    for fam in APRILTAG_FAMILIES:
        assert fam in names


@pytest.mark.parametrize("name, bits, size", [("tag36h11", 6, 587), ("tag25h9", 5, 35), ("DICT_4X4_50", 4, 50),
                                              ("DICT_5X5_100", 5, 100)])
def test_family_properties(name, bits, size):
    f = get_family(name)
    assert (f.bits, f.size, f.cells) == (bits, size, bits + 2)


@pytest.mark.parametrize("name", ["tag36h11", "tag25h9", "DICT_4X4_50", "DICT_6X6_250", "DICT_ARUCO_ORIGINAL"])
def test_code_image_decodes_to_its_id(name):
    """The code image, upscaled with a quiet zone, is decoded by OpenCV as its id with corner TL first."""
    import cv2

    fam = get_family(name)
    mid = min(7, fam.size - 1)
    img = fam.code_image(mid, 20)
    assert img.shape == (fam.cells * 20, fam.cells * 20)
    assert np.all(img[0] == 0) and np.all(img[:, 0] == 0)  # black border
    page = np.pad(img, 40, constant_values=255)
    det = cv2.aruco.ArucoDetector(fam.opencv_dictionary(), cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(page)
    assert ids is not None and ids.ravel().tolist() == [mid]
    c = corners[0].reshape(4, 2)
    side = fam.cells * 20
    np.testing.assert_allclose(c, [[39.5, 39.5], [39.5 + side, 39.5], [39.5 + side, 39.5 + side],
                                   [39.5, 39.5 + side]], atol=1.0)


def test_apriltag3_decodes_the_same_id():
    """OpenCV's tag36h11 table is AprilTag's: pupil-apriltags reads the same id off our code image."""
    from fidtrack.vision.detect.backends import _safe_apriltag_detector

    fam = get_family("tag36h11")
    det = _safe_apriltag_detector()(families="tag36h11", nthreads=1)
    for mid in (0, 13, 586):
        page = np.pad(fam.code_image(mid, 12), 30, constant_values=255)
        found = det.detect(page)
        assert [d.tag_id for d in found] == [mid]


def test_bad_id():
    with pytest.raises(FamilyError):
        get_family("DICT_4X4_50").code_image(50)
