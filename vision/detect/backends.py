"""Marker decoders behind one interface: OpenCV ArUco, AprilTag 3, and the hybrid of both.

Every backend returns :class:`RawMarker` records with corners in fidtrack's
conventions: order TL, TR, BR, BL of the code as printed, pixel centres at
integer coordinates (OpenCV). AprilTag 3 reports corners counter-clockwise
from the tag's own bottom-left, with the centre of the top-left pixel at
(0.5, 0.5); :data:`APRILTAG_TO_FIDTRACK` and the -0.5 shift convert, here
and nowhere else.

* ``opencv``: ``cv2.aruco.ArucoDetector`` (every ArUco dictionary and
  OpenCV's AprilTag dictionaries), no corner refinement of its own.
* ``apriltag3``: pupil-apriltags on the whole image (AprilTag families).
* ``hybrid``: OpenCV finds candidate quads and decodes most of them; each
  candidate it rejected is decoded again by AprilTag 3 on a small crop. On
  the real photos this recovers the small tags OpenCV alone misses, at a
  fraction of a full AprilTag 3 pass (see the README's backend table).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, replace
from typing import ClassVar

import numpy as np

from fidtrack.vision.errors import FamilyError
from fidtrack.markers.families import MarkerFamily

#: AprilTag 3 corner k -> fidtrack corner order (TL, TR, BR, BL)
APRILTAG_TO_FIDTRACK = (1, 0, 3, 2)
#: families pupil-apriltags can decode
APRILTAG3_FAMILIES = ("tag16h5", "tag25h9", "tag36h11")
BACKENDS = ("opencv", "apriltag3", "hybrid")


#: AprilTag 3's decision margin at which its score saturates: the margin is the mean distance, in grey
#: levels, of the code's bit intensities from the black/white threshold, so half the 8-bit range (127.5)
#: is a code read with full contrast, as OpenCV's confidence 1 is
APRILTAG_FULL_MARGIN = 127.5


def quality_score(quality: float, kind: str) -> float:
    """One decoding score in [0, 1] for every backend (0 for an unknown figure).

    ``"confidence"`` (OpenCV ArUco, already in [0, 1]) is kept; ``"decision_margin"`` (AprilTag 3, in grey
    levels) is divided by :data:`APRILTAG_FULL_MARGIN` and clipped. Faces decoded by different backends of
    the hybrid detector are ranked by this score, never by their raw figures (which differ by two orders of
    magnitude).
    """
    if not np.isfinite(quality):
        return 0.0
    if kind == "decision_margin":
        return float(min(max(quality / APRILTAG_FULL_MARGIN, 0.0), 1.0))
    return float(min(max(quality, 0.0), 1.0))


@dataclass(frozen=True, eq=False)
class RawMarker:
    """A decoded marker before registry lookup.

    ``quality`` is backend-specific: OpenCV's confidence in [0, 1]
    (``quality_kind = "confidence"``) or AprilTag 3's decision margin
    (``"decision_margin"``); ``decode_score`` is both on one scale (:func:`quality_score`);
    ``hamming`` is the number of corrected bits where the backend reports it. Set by the detector's later
    stages: ``refine`` (``"refined"``, ``"failed"``, ``"ran away"``: see
    :func:`fidtrack.vision.detect.refine.refine_quads_status`; ``"off"`` unrefined by choice), ``edge_rms_px``
    (the edge points' scatter about the fitted sides, px; NaN unrefined), ``cut`` (the quad touches or
    crosses the image border: its code cells are inside, its outer edge is not all seen) and ``rescued`` (read
    only on an enhanced crop: :meth:`HybridBackend.detect`).
    """

    marker_id: int
    corners: np.ndarray
    quality: float
    quality_kind: str
    hamming: int | None
    backend: str
    _: KW_ONLY  # set by the detector's stages, never positional
    refine: str = "off"
    edge_rms_px: float = float("nan")
    cut: bool = False
    rescued: bool = False

    @property
    def decode_score(self) -> float:
        """How well the code was read, in [0, 1] for every backend (:func:`quality_score`)."""
        return quality_score(self.quality, self.quality_kind)


def default_backend(family: MarkerFamily) -> str:
    """The backend chosen per family by the measurements in the README (hybrid where AprilTag 3 can help)."""
    return "hybrid" if family.name in APRILTAG3_FAMILIES else "opencv"


class OpenCVBackend:
    name = "opencv"

    def __init__(self, family: MarkerFamily, **params):
        import cv2

        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # fidtrack refines by edges
        p.perspectiveRemovePixelPerCell = 8  # measured: one more small real tag than the default 4
        for k, v in params.items():
            if not hasattr(p, k):
                raise FamilyError(f"unknown OpenCV detector parameter {k!r}")
            setattr(p, k, v)
        self.family = family
        self._det = cv2.aruco.ArucoDetector(family.opencv_dictionary(), p)
        self._with_conf = hasattr(self._det, "detectMarkersWithConfidence")

    def detect_with_rejected(self, gray: np.ndarray) -> tuple[list[RawMarker], list[np.ndarray]]:
        if self._with_conf:
            corners, ids, conf, rejected = self._det.detectMarkersWithConfidence(gray)
            conf = np.asarray(conf, float).ravel() if conf is not None and len(conf) else None
        else:  # pragma: no cover - OpenCV < 4.12
            corners, ids, rejected = self._det.detectMarkers(gray)
            conf = None
        out = []
        if ids is not None:
            for k, (i, c) in enumerate(zip(ids.ravel(), corners)):
                out.append(RawMarker(int(i), c.reshape(4, 2).astype(np.float64),
                                     float(conf[k]) if conf is not None else float("nan"), "confidence", None,
                                     self.name))
        return out, [r.reshape(4, 2).astype(np.float64) for r in rejected]

    def detect(self, gray: np.ndarray) -> list[RawMarker]:
        return self.detect_with_rejected(gray)[0]


_SAFE_DETECTOR = None


def _safe_apriltag_detector():
    """pupil-apriltags' ``Detector`` with a safe destructor.

    Its ``__del__`` destroys the tag families first and then the detector,
    whose destroy walks the same families again (``quick_decode_uninit`` on
    freed memory): a segfault now and then when a detector is collected
    (seen in about one ``fidtrack demo`` run in two). Detaching the families
    from the detector before that makes the order safe.
    """
    global _SAFE_DETECTOR
    if _SAFE_DETECTOR is None:
        import pupil_apriltags

        class SafeDetector(pupil_apriltags.Detector):
            def __del__(self):
                ptr, libc = getattr(self, "tag_detector_ptr", None), getattr(self, "libc", None)
                if ptr is not None and libc is not None:
                    libc.apriltag_detector_clear_families.restype = None
                    libc.apriltag_detector_clear_families(ptr)
                super().__del__()

        _SAFE_DETECTOR = SafeDetector
    return _SAFE_DETECTOR


class AprilTag3Backend:
    name = "apriltag3"

    def __init__(self, family: MarkerFamily, quad_decimate: float = 1.0, nthreads: int = 1,
                 refine_edges: bool = True, decode_sharpening: float = 0.25, quad_sigma: float = 0.0):
        if family.name not in APRILTAG3_FAMILIES:
            raise FamilyError(f"AprilTag 3 (pupil-apriltags) cannot decode {family.name}; "
                              f"it decodes {', '.join(APRILTAG3_FAMILIES)}; use backend 'opencv'")
        self.family = family
        self._det = _safe_apriltag_detector()(families=family.name, nthreads=int(nthreads),
                                             quad_decimate=float(quad_decimate), quad_sigma=float(quad_sigma),
                                             refine_edges=int(bool(refine_edges)),
                                             decode_sharpening=float(decode_sharpening))

    def detect(self, gray: np.ndarray, offset=(0.0, 0.0)) -> list[RawMarker]:
        out = []
        for d in self._det.detect(np.ascontiguousarray(gray)):
            c = np.asarray(d.corners, np.float64)[list(APRILTAG_TO_FIDTRACK)] - 0.5 + np.asarray(offset, float)
            out.append(RawMarker(int(d.tag_id), c, float(d.decision_margin), "decision_margin", int(d.hamming),
                                 self.name))
        return out


def _boxes_for(rejected: list[np.ndarray], shape, found: list[RawMarker], min_side: float = 6.0,
               max_short_side: float = np.inf, max_aspect: float = 2.0) -> list[tuple[int, int, int, int]]:
    """Crop boxes around rejected candidates (40 % margin), merged, skipping decoded markers' insides,
    candidates with a side under ``min_side`` px (too small to hold a decodable code) and big, near-frontal
    candidates (shortest side ``max_short_side`` px or more and longest side at most ``max_aspect`` times
    the shortest), where OpenCV would have read a code. ``rejected``: (4, 2) corner arrays, pixels."""
    if not rejected:
        return []
    H, W = shape[:2]
    q = np.asarray(rejected, np.float64).reshape(-1, 4, 2)
    sides = np.linalg.norm(q - np.roll(q, -1, axis=1), axis=2)
    short, long_ = sides.min(1), sides.max(1)
    keep = (short >= min_side) & ~((short >= max_short_side) & (long_ <= max_aspect * short))
    c = q.mean(1)
    if found and keep.any():
        fc = np.stack([m.corners for m in found])
        span = np.ptp(fc, axis=1).max(1)
        d = np.linalg.norm(c[:, None, :] - fc.mean(1)[None], axis=2)
        keep &= ~(d < 0.5 * span[None]).any(1)  # the inner square of a marker already decoded
    boxes = []
    for k in np.flatnonzero(keep):
        lo, hi = q[k].min(0), q[k].max(0)
        m = 0.4 * float((hi - lo).max()) + 4
        boxes.append([max(0, int(lo[0] - m)), max(0, int(lo[1] - m)), min(W, int(hi[0] + m) + 1),
                      min(H, int(hi[1] + m) + 1)])
    return [b for b in merge_boxes(boxes) if b[2] - b[0] >= 8 and b[3] - b[1] >= 8]


def merge_boxes(boxes) -> list[tuple[int, int, int, int]]:
    """Overlapping boxes ``(x0, y0, x1, y1)`` (pixels, x1 and y1 exclusive) merged into their bounding boxes,
    until none overlap, so that no marker is cut by a crop edge."""
    boxes = [list(b) for b in boxes]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        out = []
        for b in boxes:
            for o in out:
                if b[0] < o[2] and o[0] < b[2] and b[1] < o[3] and o[1] < b[3]:
                    o[:] = [min(o[0], b[0]), min(o[1], b[1]), max(o[2], b[2]), max(o[3], b[3])]
                    merged = True
                    break
            else:
                out.append(list(b))
        boxes = out
    return [tuple(b) for b in boxes]


class HybridBackend:
    name = "hybrid"

    #: a rejected candidate whose shortest side has this many px per code cell or more, and whose longest
    #: side is at most twice its shortest (big and near frontal), is not decoded again: OpenCV reads such
    #: codes, and AprilTag 3 found none that OpenCV missed there (rendered envelope, the standard tracking
    #: run, the real photos), while such crops (the robot's dark body, a 120 px square) cost it 3-15 ms each.
    #: Strongly foreshortened candidates are still retried (a real 31 x 118 px tag in dt-rotation is
    #: found only so). ``bench/bench_roi.py`` prints the markers found with and without this rule.
    RETRY_BELOW_PX_PER_CELL = 3.0

    #: OpenCV's adaptive-threshold windows in the hybrid: 3 and 13 px (``adaptiveThreshWinSizeMin`` 3,
    #: ``...Max`` 13, ``...Step`` 10), OpenCV's default three (3, 13, 23) without the 23 px one. Each window is
    #: a thresholding and contour pass, about a third of OpenCV's time. With the AprilTag 3 retries the two
    #: find every face the three find that the renderer counts as visible (rendered envelope, the standard
    #: tracking run at 640x480 and 1280x960) and every real tag (Duckietown photos, dt-rotation); the three
    #: find in addition a few faces seen too obliquely to count as visible (1 of 402 on the envelope, 11 of
    #: 1864 on the 640x480 run). Windows 3 and 23 lose the 70 degree dt-rotation tag; 5 and 19 move the ROI
    #: search's corners from the whole frame's by more (tests/test_tracking.py); 3 alone loses envelope faces and
    #: real tags, 13 alone a real tag and small ones. ``bench/bench_roi.py`` prints the markers found with two
    #: and with three.
    OPENCV_WINDOWS: ClassVar[dict] = {"adaptiveThreshWinSizeMin": 3, "adaptiveThreshWinSizeMax": 13,
                                      "adaptiveThreshWinSizeStep": 10, "minDistanceToBorder": 0}

    def __init__(self, family: MarkerFamily, opencv: dict | None = None, apriltag3: dict | None = None):
        self.family = family
        self._cv = OpenCVBackend(family, **{**self.OPENCV_WINDOWS, **(opencv or {})})
        self._at = AprilTag3Backend(family, **(apriltag3 or {}))
        self.last_dropped: list[tuple[int, str]] = []  # the last frame's markers dropped by mark_cut

    #: a crop is degraded, and an enhanced copy of it is decoded again (:func:`enhance_crop`), when its 99th
    #: percentile gradient (grey levels / px) is under this share of its 1-99 % grey range (blurred: sharp edges
    #: measure 0.44 on the rendered envelope, Gaussian defocus sigma 1.2 px 0.27, sigma 1.8 px 0.21, a 9 px motion
    #: blur 0.20-0.39), or when that range is under :attr:`LOW_RANGE` grey levels (low contrast or over-exposed:
    #: 221 clean, 123-161 at +2 stops, 56 at a quarter of the contrast). Measured by ``bench/bench_robustness.py``'s
    #: frames; clean crops are not enhanced, so a clean frame costs what it did.
    BLUR_SHARPNESS = 0.35
    LOW_RANGE = 170.0
    #: the image is padded by this many white pixels before OpenCV's quad search, so a code whose black border
    #: touches or crosses the image's edge gets a closed outline (OpenCV also refuses candidates within 3 px of
    #: the border); such a face is decoded when all its code cells are inside, and flagged ``cut``
    PAD_PX = 0
    #: a rejected candidate is retried only when its box's longer side is under this share of the image's shorter
    #: side: the padding also closes the floor and the background into large quads (crops of up to 432 x 648 px on
    #: the envelope, 25 ms each); without the padding the largest candidate retried on the envelope spanned
    #: about 180 px of 480 (a crop of 255 x 129 px), and a code that large is read by OpenCV itself
    MAX_CANDIDATE_SHARE = 0.4
    #: the false-id guard of the AprilTag 3 retries (:meth:`_guarded`): a read whose decision margin is under
    #: this share of half its crop's grey range is dropped. Measured (``bench/bench_robustness.py``'s harsh
    #: levels): every retried or rescued face of the degraded envelope read at 0.27 or more (margins 34.8 grey
    #: levels and up; 13.5 on the 56 grey-level range of a quarter of the contrast: 0.48); the false reads on the
    #: shared field photos (tag16h5) had margins of 0.6-3.3 grey levels, all dropped
    MIN_REL_MARGIN = 0.15

    def detect(self, gray: np.ndarray) -> list[RawMarker]:
        """Decoded markers of ``gray`` (H, W) uint8: OpenCV's, then AprilTag 3 on crops of OpenCV's rejected
        candidates (module text), then AprilTag 3 again on an enhanced copy of each degraded crop that held no
        code and of each large over-exposed candidate (:meth:`_large_clipped`), those faces flagged ``rescued``;
        corners in ``gray``'s pixels, faces touching the border flagged ``cut``, reads under the false-id guard
        and codes cut into their data cells dropped (``last_dropped``, with the reasons)."""
        H, W = gray.shape
        found, rejected = self._cv.detect_with_rejected(gray)
        weak = []
        for x0, y0, x1, y1 in _boxes_for(rejected, gray.shape, found, min_side=0.8 * self.family.cells,
                                         max_short_side=self.RETRY_BELOW_PX_PER_CELL * self.family.cells):
            crop, off = _padded_crop(gray, (x0, y0, x1, y1), self.PAD_PX)
            read = self._guarded(crop, self._at.detect(crop, offset=off), weak)
            if not read:  # nothing read: a degraded crop is read again enhanced
                better = enhance_crop(crop, self.BLUR_SHARPNESS, self.LOW_RANGE)
                if better is not None:
                    read = [replace(m, rescued=True) for m in
                            self._guarded(better, self._at.detect(better, offset=off), weak)]
            found += read
        for x0, y0, x1, y1 in self._large_clipped(rejected, gray, found):
            crop, off = _padded_crop(gray, (x0, y0, x1, y1), self.PAD_PX)
            better = enhance_crop(crop, self.BLUR_SHARPNESS, self.LOW_RANGE)
            if better is not None:
                found += [replace(m, rescued=True) for m in
                          self._guarded(better, self._at.detect(better, offset=off), weak)]
        found, cut = mark_cut(found, gray.shape, self.family.cells)
        self.last_dropped = weak + cut
        return found

    def _large_clipped(self, rejected, gray: np.ndarray, found) -> list[tuple[int, int, int, int]]:
        """Boxes (40 % margin) of the large near-frontal rejected candidates (those the retry leaves to OpenCV)
        whose inside has clipped whites (99th percentile >= 250: over-exposed) and holds no decoded marker's
        centre: over-exposure greys the black cells of a code of any size, and OpenCV then rejects it."""
        lim = self.RETRY_BELOW_PX_PER_CELL * self.family.cells
        H, W = gray.shape
        centres = np.array([m.corners.mean(0) for m in found]) if found else np.zeros((0, 2))
        out = []
        for q in rejected:
            d = q[[1, 2, 3, 0]] - q
            sides = np.sqrt((d * d).sum(1))
            if not (sides.min() >= lim and sides.max() <= 2.0 * sides.min()):
                continue  # retried already
            lo, hi = q.min(0), q.max(0)
            if len(centres) and np.any(np.all((centres >= lo) & (centres <= hi), axis=1)):
                continue
            inner = gray[max(int(lo[1]), 0):int(hi[1]) + 1:2, max(int(lo[0]), 0):int(hi[0]) + 1:2]  # every 2nd px
            if inner.size == 0 or _percentiles_u8(inner, (99,))[0] < 250:
                continue
            m = 0.4 * float((hi - lo).max()) + 4
            out.append((max(0, int(lo[0] - m)), max(0, int(lo[1] - m)), min(W, int(hi[0] + m) + 1),
                        min(H, int(hi[1] + m) + 1)))
        return merge_boxes(out)

    def _guarded(self, crop: np.ndarray, decoded: list[RawMarker], dropped: list) -> list[RawMarker]:
        """AprilTag 3's reads of ``crop`` that pass the false-id guard, as this backend's; the others appended
        to ``dropped`` with the reason. Guard: the decision margin (grey levels) at least :attr:`MIN_REL_MARGIN`
        of half the crop's 1-99 % grey range, so the margin is judged against the contrast the code has."""
        if not decoded:
            return []
        lo, hi = _percentiles_u8(crop, (1, 99))
        half = max(0.5 * (hi - lo), 1.0)
        out = []
        for m in decoded:
            if m.quality >= self.MIN_REL_MARGIN * half:
                out.append(replace(m, backend=self.name))
            else:
                dropped.append((m.marker_id, f"decision margin {m.quality:.1f} under {self.MIN_REL_MARGIN:g} of the "
                                             f"crop's half grey range {half:.0f}"))
        return out


def _padded_crop(gray: np.ndarray, box, pad: int):
    """(crop, offset): ``gray[y0:y1, x0:x1]`` with ``pad`` white (255) pixels added on each side where the box
    meets the image's border, and the offset (x, y) of the crop's pixel (0, 0) in ``gray``."""
    x0, y0, x1, y1 = box
    H, W = gray.shape[:2]
    crop = gray[y0:y1, x0:x1]
    if pad <= 0 or (x0 > 0 and y0 > 0 and x1 < W and y1 < H):
        return crop, (x0, y0)
    l, t, r, b = (pad if x0 == 0 else 0), (pad if y0 == 0 else 0), (pad if x1 == W else 0), (pad if y1 == H else 0)
    return np.pad(crop, ((t, b), (l, r)), mode="constant", constant_values=255), (x0 - l, y0 - t)


def _percentiles_u8(values: np.ndarray, qs) -> list[float]:
    """Percentiles ``qs`` (0-100) of integer grey values 0-255, by their histogram (the lower value at each
    rank: np.percentile's "lower" method, at a fraction of its cost on large crops)."""
    h = np.cumsum(np.bincount(values.ravel(), minlength=256))
    return [float(np.searchsorted(h, q / 100.0 * (h[-1] - 1) + 1)) for q in qs]


def crop_degradation(crop: np.ndarray) -> tuple[float, float]:
    """(grey range, sharpness) of a grey uint8 crop: the 1-99 % range of its grey levels and its 99th percentile
    gradient magnitude (Sobel / 8, grey levels per px, rounded) over that range (1 / px; a sharp step of the
    renderer's 0.5 px blur measures 0.44, Gaussian blur of sigma s about 1 / (2.5 s) below that)."""
    import cv2

    c = np.ascontiguousarray(crop, np.uint8)
    lo, hi = _percentiles_u8(c, (1, 99))
    rng = hi - lo
    gx = cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.clip(np.rint(cv2.magnitude(gx, gy) / 8.0), 0, 255).astype(np.uint8)
    return rng, _percentiles_u8(mag, (99,))[0] / max(rng, 1.0)


def enhance_crop(crop: np.ndarray, blur_sharpness: float = 0.35, low_range: float = 170.0) -> np.ndarray | None:
    """An enhanced copy of a degraded crop (uint8), or None when the crop is neither blurred nor flat
    (:func:`crop_degradation` against the two limits).

    Enhanced: an unsharp mask ``v + 1.5 (v - G_1.5 * v)`` (G_s a Gaussian of s px: it restores the code cells'
    contrast a blur of up to ~2 px took) and then the crop's own 1-99 % grey range stretched to 0-255 (local
    contrast normalisation: grey black cells of an over-exposed or low-contrast code back to black). The
    corners found on it are refined on the original image.
    """
    import cv2

    if crop.size == 0 or min(crop.shape) < 8:
        return None
    rng, sharp = crop_degradation(crop)
    if sharp >= blur_sharpness and rng >= low_range:
        return None
    f = crop.astype(np.float32)
    f = f + 1.5 * (f - cv2.GaussianBlur(f, (0, 0), 1.5))
    lo, hi = np.percentile(f, (1, 99))
    return np.clip((f - lo) * (255.0 / max(float(hi - lo), 1.0)), 0, 255).astype(np.uint8)


def _touches(corners: np.ndarray, shape, margin: float = 1.0) -> bool:
    """Whether a (4, 2) quad (pixels) touches or crosses the border of an image of ``shape`` (a corner within
    ``margin`` px of the outermost pixel centres 0 and W - 1, H - 1, or beyond)."""
    H, W = shape[:2]
    return bool(corners.min() <= margin or corners[:, 0].max() >= W - 1 - margin or
                corners[:, 1].max() >= H - 1 - margin)


def mark_cut(found: list[RawMarker], shape, cells: int) -> tuple[list[RawMarker], list[tuple[int, str]]]:
    """(kept, dropped): ``found`` with each marker whose quad touches or crosses the border of an image of ``shape`` flagged
    ``cut``, and each whose code cells are not all inside the image dropped (its code was read from pixels
    that are not there: the white padding; ``dropped`` says so, as ``(marker_id, reason)``).

    Cells: the quad's ``cells`` x ``cells`` grid (black border included); the data cells are the inner
    ``cells - 2``; their outer corners are mapped through the quad's homography. Touching: a corner within
    1 px of the border (pixel centres 0 ... W - 1)."""
    if not found:
        return found, []
    import cv2

    H, W = shape[:2]
    out, dropped = [], []
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64)
    inner = unit * (cells - 2) / cells + 1.0 / cells
    for m in found:
        c = m.corners
        if not _touches(c, shape):
            out.append(m)
            continue
        Hm = cv2.getPerspectiveTransform(unit.astype(np.float32), c.astype(np.float32))
        d = cv2.perspectiveTransform(inner.reshape(1, 4, 2), Hm).reshape(4, 2)
        if d.min() >= -0.5 and d[:, 0].max() <= W - 0.5 and d[:, 1].max() <= H - 0.5:
            out.append(replace(m, cut=True))
        else:
            dropped.append((m.marker_id, "code cells outside the image"))
    return out, dropped


def make_backend(name: str, family: MarkerFamily, **options):
    """A backend by name (``opencv``, ``apriltag3``, ``hybrid``, or ``auto`` for the family's default)."""
    if name == "auto":
        name = default_backend(family)
    if name == "opencv":
        return OpenCVBackend(family, **options)
    if name == "apriltag3":
        return AprilTag3Backend(family, **options)
    if name == "hybrid":
        return HybridBackend(family, **options)
    raise FamilyError(f"unknown detector backend {name!r}; use one of auto, {', '.join(BACKENDS)}")
