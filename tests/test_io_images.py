"""Image files (vision/io/images.py): complete images or ImageError, and to_gray8."""

import numpy as np
import pytest

from fidtrack.vision.io.images import ImageError, decode_image, load_image, to_gray8


@pytest.fixture
def png_bytes():
    import cv2

    img = (np.arange(64 * 48) % 251).astype(np.uint8).reshape(48, 64)
    return img, cv2.imencode(".png", img)[1].tobytes()


def test_png_jpg_bmp_tif_grey_colour_16bit(tmp_path):
    import cv2

    rng = np.random.default_rng(0)
    grey = rng.integers(0, 255, (40, 50), dtype=np.uint8)
    colour = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    deep = rng.integers(0, 65535, (40, 50), dtype=np.uint16)
    for name, img in [("g.png", grey), ("c.bmp", colour), ("d.png", deep), ("d.tif", deep), ("c.tif", colour)]:
        cv2.imwrite(str(tmp_path / name), img)
        np.testing.assert_array_equal(load_image(tmp_path / name), img)
    cv2.imwrite(str(tmp_path / "c.jpg"), colour)
    assert load_image(tmp_path / "c.jpg").shape == (40, 50, 3)


@pytest.mark.parametrize("mutate, match", [
    (lambda b: b[: len(b) // 2], "truncated PNG"),
    (lambda b: b"", "empty"),
    (lambda b: b"hello, not an image at all" * 10, "not a readable image"),
    (lambda b: b[:8] + bytes(200) + b[-12:], "not a readable image"),
])
def test_bad_png_bytes(png_bytes, mutate, match):
    with pytest.raises(ImageError, match=match):
        decode_image(mutate(png_bytes[1]), "x.png")


def test_truncated_jpeg_is_not_half_an_image(tmp_path):
    import cv2

    img = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    data = cv2.imencode(".jpg", img)[1].tobytes()
    with pytest.raises(ImageError, match="truncated JPEG"):
        decode_image(data[: len(data) * 2 // 3], "x.jpg")


def test_truncated_bmp(tmp_path):
    import cv2

    data = cv2.imencode(".bmp", np.zeros((30, 30), np.uint8))[1].tobytes()
    with pytest.raises(ImageError, match="truncated BMP"):
        decode_image(data[:-100], "x.bmp")


def test_missing_and_directory(tmp_path):
    with pytest.raises(ImageError, match="not found"):
        load_image(tmp_path / "nope.png")
    with pytest.raises(ImageError, match="directory"):
        load_image(tmp_path)


def test_to_gray8():
    a16 = np.linspace(0, 4095, 100 * 100).reshape(100, 100).astype(np.uint16)  # 12-bit data in 16 bits
    g = to_gray8(a16)
    assert g.dtype == np.uint8 and g.max() == 255 and g.min() == 0
    bgr = np.zeros((4, 4, 3), np.uint8)
    bgr[..., 2] = 255  # pure red in BGR
    assert to_gray8(bgr)[0, 0] == 76
    assert to_gray8(np.zeros((3, 3, 4), np.uint8)).shape == (3, 3)
    with pytest.raises(ImageError):
        to_gray8(np.zeros((0, 5), np.uint8))
    with pytest.raises(ImageError):
        to_gray8(np.zeros((2, 2, 2, 2), np.uint8))
    with pytest.raises(ImageError, match="NaN"):
        to_gray8(np.full((3, 3), np.nan, np.float32))
