"""``fidtrack calibrate mount``: the camera mount ``T_B_C`` from one photo of the calibration board lying on
the ground at a measured place in front of the robot (docs/calibration.md, step 5)."""

from __future__ import annotations

from pathlib import Path


def mount_from_photo(image, calib, board, x: float, y: float, yaw: float, height: float = 0.0, out=None):
    """Detect the board in ``image``, solve its pose with the calibration's intrinsics, and write
    ``T_B_C = T_B_board @ inv(T_C_board)`` into ``calib`` (or ``out``).

    Parameters
    ----------
    image, calib, board : paths of the photo, the camera calibration and the board file
    x, y : float, the board origin on the ground in the robot frame B, m
    yaw : float, the board's x axis from B's forward axis, counter-clockwise, rad
    height : float, the printed surface above the ground, m

    Returns
    -------
    (MountResult, Path written)

    Raises
    ------
    CalibrationError
        The board is not found in the photo (or too few corners), the photo is not the calibration's size.
    """
    from fidtrack.vision.camera.files import load_camera, write_mount
    from fidtrack.vision.camera.calibration import board_on_floor, detect_board, load_board, solve_mount
    from fidtrack.vision.io.images import ImageError, load_image, to_gray8
    from fidtrack.vision.errors import CalibrationError, UsageError

    cam = load_camera(calib)
    spec = load_board(board)
    try:
        gray = to_gray8(load_image(image))
    except ImageError as e:  # the photo's name in the one line, and exit 2 like every other bad argument
        raise UsageError(f"--image {image}: {e}") from None
    if (gray.shape[1], gray.shape[0]) != (cam.width, cam.height):
        raise CalibrationError(f"{image} is {gray.shape[1]}x{gray.shape[0]}, the calibration {calib} is for "
                               f"{cam.width}x{cam.height}: take the photo at the calibrated resolution")
    view = detect_board(gray, spec, name=str(image))
    if view is None:
        raise CalibrationError(f"{image}: the board of {board} is not found (at least 6 corners, not on one "
                               "line); is the whole board in view, lit, and the right board file?")
    res = solve_mount(view, cam, board_on_floor(x, y, yaw, height))
    written = write_mount(calib, res.T_B_C, out)
    return res, Path(written)
