"""Embedded defaults: the default structure spec, the default camera, sample calibrations."""

from pathlib import Path

ASSET_DIR = Path(__file__).resolve().parent
DEFAULT_STRUCTURE = ASSET_DIR / "structures" / "truncated_octagon.yaml"
DEFAULT_CAMERA = ASSET_DIR / "cameras" / "default_opencv.yaml"
DEFAULT_CAMERA_INFO = ASSET_DIR / "cameras" / "default_camera_info.yaml"
