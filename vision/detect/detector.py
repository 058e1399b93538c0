"""Face detection: image -> decoded markers with robot and face, in named stages.

Stages (each timed, AprilTag-style):

1. ``decode``: the backend finds quads and decodes their codes
   (:mod:`fidtrack.vision.detect.backends`).
2. ``refine``: corners are refined to sub-pixel by edge-line fitting
   (:func:`fidtrack.vision.detect.refine.refine_quad_edges`), the same for every backend.
3. ``reconcile``: one marker decoded twice at the same place (hybrid) is kept
   once, with the better quality; ids are looked up in the registry. Ids that
   belong to no registered robot are kept, flagged ``unknown``; nothing is
   dropped silently.

Corners are in the structure's documented order (TL, TR, BR, BL), OpenCV
pixels (centre of the top-left pixel at (0, 0)), in the *distorted* image:
undistort them (:meth:`CameraModel.pixels_to_normalised`) before any pose.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from fidtrack.vision.errors import SpecError
from fidtrack.markers.families import MarkerFamily, get_family
from fidtrack.markers.registry import Registry
from fidtrack.vision.io.images import to_gray8
from fidtrack.vision.detect.backends import RawMarker, default_backend, make_backend
from fidtrack.vision.detect.refine import refine_quads_status


@dataclass(frozen=True, eq=False)
class FaceDetection(RawMarker):
    """One decoded marker, looked up in the registry.

    Attributes
    ----------
    marker_id : int
    corners : (4, 2) float array
        TL, TR, BR, BL; OpenCV pixel convention; distorted image coordinates.
    quality : float
        Backend's figure: OpenCV confidence in [0, 1] or AprilTag 3 decision margin.
    quality_kind : str
        ``"confidence"`` or ``"decision_margin"``.
    decode_score : float (property)
        Both on one scale in [0, 1] (:func:`fidtrack.vision.detect.backends.quality_score`): what faces are ranked by.
    hamming : int or None
        Corrected bit errors, where the backend reports them.
    backend : str
    refine : str
        ``"refined"``; ``"failed"`` or ``"ran away"`` (the decoder's corners kept: flagged, counted in
        :attr:`Detections.counts`, and the corner-noise model gives them the unrefined corners' noise); ``"off"``.
    edge_rms_px : float
        The edge points' RMS scatter about the fitted sides (px; NaN unrefined): blur and noise raise it.
    cut : bool
        The quad touches or crosses the image border (code cells all inside; the outer edge is not all seen).
    rescued : bool
        Read only on an enhanced (sharpened, contrast-stretched) crop.
    robot_id, face_index : int or None
        From the registry; ``None`` for an id no registered robot carries.
    """

    robot_id: int | None = None
    face_index: int | None = None

    @property
    def unknown(self) -> bool:
        return self.robot_id is None

    def to_dict(self) -> dict:
        q = None if not np.isfinite(self.quality) else round(float(self.quality), 4)
        return {"marker_id": self.marker_id, "robot_id": self.robot_id, "face_index": self.face_index,
                "unknown": self.unknown, "corners": np.round(self.corners, 4).tolist(), "quality": q,
                "quality_kind": self.quality_kind, "score": round(self.decode_score, 4), "hamming": self.hamming,
                "backend": self.backend, "refine": self.refine,
                "edge_rms_px": None if not np.isfinite(self.edge_rms_px) else round(float(self.edge_rms_px), 4),
                "cut": self.cut, "rescued": self.rescued}


class StageTimes(dict):
    """Seconds spent in each named stage of one frame, each added up over the stage's runs (AprilTag 3's
    ``timeprofile``): ``with times.stage("decode"): ...``. A stage named at construction starts at 0."""

    def __init__(self, *names: str):
        super().__init__(dict.fromkeys(names, 0.0))

    @contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self[name] = self.get(name, 0.0) + time.perf_counter() - t0


#: the stages of :meth:`Detector.detect`, in order
STAGES = ("convert", "decode", "refine", "reconcile")


#: the per-frame counters of :attr:`Detections.counts`
COUNT_KEYS = ("refine_failed", "refine_ran_away", "faces_cut", "faces_rescued", "decodes_dropped")


def face_counts(faces) -> dict:
    """:data:`COUNT_KEYS` over ``faces`` (decoded faces): refinements that failed or ran away (the decoder's
    corners kept), faces cut by the image border, faces read only on an enhanced crop."""
    return {"refine_failed": sum(f.refine == "failed" for f in faces),
            "refine_ran_away": sum(f.refine == "ran away" for f in faces),
            "faces_cut": sum(bool(f.cut) for f in faces), "faces_rescued": sum(bool(f.rescued) for f in faces)}


@dataclass
class Detections:
    """What :meth:`Detector.detect` returns: every decoded marker and per-stage timings (s).

    ``dropped``: decodes not kept, ``(marker_id, reason)`` (a code whose cells are not all inside the image, a
    retried read under the false-id guard). ``counts`` (property): the faces' flags counted
    (:func:`face_counts`) and ``decodes_dropped``, the dropped."""

    faces: list[FaceDetection]
    width: int
    height: int
    timings: dict = field(default_factory=dict)
    dropped: list = field(default_factory=list)

    @property
    def counts(self) -> dict:
        return {**face_counts(self.faces), "decodes_dropped": len(self.dropped)}

    @property
    def known(self) -> list[FaceDetection]:
        return [f for f in self.faces if not f.unknown]

    @property
    def unknown(self) -> list[FaceDetection]:
        return [f for f in self.faces if f.unknown]


def _same_place(a: RawMarker, b: RawMarker) -> bool:
    span = max(np.ptp(a.corners, axis=0).max(), 1.0)
    return float(np.linalg.norm(a.corners.mean(0) - b.corners.mean(0))) < 0.3 * span


class Detector:
    """Decode marker faces in images.

    Parameters
    ----------
    family : str, optional
        Marker family; defaults to the registry's (a mismatch is an error), or
        ``tag36h11`` with no registry.
    registry : Registry or StructureSpec or list of StructureSpec, optional
        Which ids name which robot and face. ``None``: every decoded marker of
        the family is returned, all ``unknown``.
    backend : str
        ``auto`` (the family's measured default), ``opencv``, ``apriltag3`` or ``hybrid``.
    refine : bool
        Edge-fit corner refinement (stage 2).
    backend_options : dict
        Passed to the backend (e.g. ``{"quad_decimate": 2.0}`` for apriltag3).
    """

    def __init__(self, family: str | None = None, registry=None, backend: str = "auto", refine: bool = True,
                 backend_options: dict | None = None):
        if registry is not None and not isinstance(registry, Registry):
            registry = Registry(registry)
        self.registry = registry
        if family is None:
            family = registry.family if registry is not None else "tag36h11"
        fam = get_family(family)
        if registry is not None and fam.name != registry.family:
            raise SpecError(f"--family {fam.name} differs from the structure's family {registry.family}")
        self.family: MarkerFamily = fam
        self.backend_name = default_backend(fam) if backend == "auto" else backend
        self._backend = make_backend(self.backend_name, fam, **(backend_options or {}))
        self.refine = refine
        self.dropped: list = []  # the current search's decodes dropped by the backend (see decode)

    # ---- stages ---------------------------------------------------------
    def decode(self, gray: np.ndarray) -> list[RawMarker]:
        """The backend's markers in ``gray``; those it dropped (a code cut by the border) are added to
        ``self.dropped``, the current search's list."""
        out = self._backend.detect(gray)
        self.dropped += list(getattr(self._backend, "last_dropped", []))
        return out

    def refine_corners(self, gray: np.ndarray, raw: list[RawMarker]) -> list[RawMarker]:
        if self.refine and raw:
            refined, status, scatter = refine_quads_status(gray, np.stack([m.corners for m in raw]),
                                                           cells=self.family.cells)
            raw = [replace(m, corners=c, refine=st, edge_rms_px=float(e))
                   for m, c, st, e in zip(raw, refined, status, scatter)]
        return raw

    def face(self, m: RawMarker) -> FaceDetection:
        """``m`` looked up in the registry: its robot and face (None for an id no registered robot carries)."""
        ref = self.registry.lookup(m.marker_id) if self.registry is not None else None
        return FaceDetection(m.marker_id, m.corners, m.quality, m.quality_kind, m.hamming, m.backend,
                             ref.robot_id if ref else None, ref.face_index if ref else None, refine=m.refine,
                             edge_rms_px=m.edge_rms_px, cut=m.cut, rescued=m.rescued)

    def reconcile(self, raw: list[RawMarker]) -> list[FaceDetection]:
        kept: list[RawMarker] = []
        for m in sorted(raw, key=lambda m: -m.decode_score):
            if any(k.marker_id == m.marker_id and _same_place(k, m) for k in kept):
                continue
            kept.append(m)
        return [self.face(m) for m in sorted(kept, key=lambda m: (m.marker_id, float(m.corners[0, 0])))]

    def decode_regions(self, gray: np.ndarray, regions=None, scale: int = 1) -> list[RawMarker]:
        """Decode the whole image (default), only inside ``regions`` or over the whole image at reduced resolution.

        ``regions``: boxes ``(x0, y0, x1, y1)`` (pixels, x1 and y1 exclusive, not overlapping: see
        :func:`fidtrack.vision.detect.backends.merge_boxes`), each decoded as a crop, its corners shifted back.
        ``scale``: an integer factor > 1 decodes the image averaged down by ``scale`` (``INTER_AREA``) and
        maps the corners back to full resolution: pixel centre ``x`` of the small image is at
        ``scale * x + (scale - 1) / 2`` of the full one. Corners are refined at full resolution afterwards.
        """
        if regions is None and scale == 1:
            return self.decode(gray)
        if regions is None:
            import cv2

            H, W = gray.shape
            small = cv2.resize(gray, (W // scale, H // scale), interpolation=cv2.INTER_AREA)
            return [replace(m, corners=m.corners * scale + (scale - 1) / 2) for m in self.decode(small)]
        out = []
        H, W = gray.shape[:2]
        for x0, y0, x1, y1 in regions:
            off = np.array([x0, y0], float)
            for m in self.decode(gray[y0:y1, x0:x1]):
                c = m.corners + off  # cut: by the image's border, not the region's
                out.append(replace(m, corners=c, cut=m.cut and not (c.min() > 1.0 and c[:, 0].max() < W - 2.0 and
                                                                   c[:, 1].max() < H - 2.0)))
        return out

    def detect(self, image: np.ndarray, regions=None, scale: int = 1, times: StageTimes | None = None) -> Detections:
        """Detect faces in a grey or colour (BGR), 8- or 16-bit image (``regions``, ``scale``: see
        :meth:`decode_regions`; the default searches the whole image at full resolution). ``times``: the
        frame's :class:`StageTimes` to add this search's stages to (a search of a frame's boxes, then of the
        whole frame, is one frame's time); None: this search's own."""
        times = StageTimes(*STAGES) if times is None else times
        with times.stage("convert"):
            gray = to_gray8(image)
        with times.stage("decode"):
            self.dropped = []
            raw = self.decode_regions(gray, regions, scale)
            dropped, self.dropped = self.dropped, []
        with times.stage("refine"):
            raw = self.refine_corners(gray, raw)
        with times.stage("reconcile"):
            faces = self.reconcile(raw)
        return Detections(faces, gray.shape[1], gray.shape[0], times, dropped)
