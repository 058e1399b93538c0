"""Annotated images: faces, ids, and per robot its pose axes and a readable label, drawn on a frame.

One drawing module for ``fidtrack detect --annotate`` (images) and ``fidtrack live --record`` (video):

* every face: its outline (green known, red an id of no registered robot: a distractor, orange flagged;
  blue when no structure was given, so no id can be told a robot's or a distractor's), a dot at corner TL,
  and its id on a box of the outline's colour;
* every solved robot: the axes of its body frame B1 drawn at the structure's centre (the prism's axis at
  the face-centre height; x forward red, y left green, z up blue), projected through the camera model
  from the solved ``T_cam_robot``; and a label box (dark backing, white text of at least ~14 px at
  640x480, scaled with the image) with ``robot <id>``, e12, alpha12, theta12 and, in ``live``, the
  filter's v1 (m/s) and w1 (rad/s, the unit of the JSON lines). The box sits above the robot's faces and
  axes, or below or beside them where the image has no room above, and is kept inside the image; a value
  that rounds to zero is written ``0.0``, never ``-0.0`` or ``+0.0``.
"""

from __future__ import annotations

import math

import numpy as np

from fidtrack.vision.camera.model import CameraModel
from fidtrack.vision.geometry.transforms import apply_T

#: BGR colours of the axes: x red, y green, z blue
AXIS_COLOURS = ((0, 0, 255), (0, 255, 0), (255, 0, 0))
_FONT_SCALE = 0.65  # cv2.FONT_HERSHEY_SIMPLEX at 0.65: letters 13-17 px high at 640x480 (measured)


def text_scale(shape) -> tuple[float, int]:
    """cv2 font scale and stroke thickness for an image of ``shape`` (H, W[, C]): ~14 px text at 640x480,
    growing with the image."""
    k = max(1.0, min(shape[1] / 640.0, shape[0] / 480.0))
    return _FONT_SCALE * k, max(1, round(k))


#: BGR colours of the face outlines and their id boxes
KNOWN, DISTRACTOR, FLAGGED, NO_STRUCTURE = (40, 220, 40), (0, 0, 230), (0, 140, 255), (230, 140, 0)


def signed(x: float, decimals: int) -> str:
    """``x`` with its sign (``+1.5``, ``-0.3``), and ``0.0`` (no sign) where it rounds to zero."""
    s = f"{x:+.{decimals}f}"
    return s[1:] if float(s) == 0 else s


def robot_lines(robot: dict) -> list[str]:
    """The label lines of one robot record (``robot_id``, ``planar`` {e12 m, alpha12 rad, theta12 rad},
    optional ``velocity`` {v1 m/s, w1 rad/s}); distances in m, angles in deg, w1 in rad/s as the JSON lines."""
    lines = [f"robot {robot['robot_id']}"]
    p = robot.get("planar")
    if p:
        lines += [f"e12 {p['e12']:.3f} m", f"alpha12 {signed(math.degrees(p['alpha12']), 1)} deg",
                  f"theta12 {signed(math.degrees(p['theta12']), 1)} deg"]
    v = robot.get("velocity")
    if v:
        lines += [f"v1 {signed(v['v1'], 2)} m/s", f"w1 {signed(v['w1'], 2)} rad/s"]
    return lines


def label_box(lines: list[str], anchor, shape) -> tuple[int, int, int, int, int]:
    """(x0, y0, x1, y1, line_height) px of the label box for ``lines`` whose bottom centre is at ``anchor``
    (u, v), moved to lie inside an image of ``shape`` (H, W)."""
    import cv2

    s, th = text_scale(shape)
    sizes = [cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, s, th)[0] for t in lines]
    pad = max(3, round(4 * s))
    lh = max(h for _, h in sizes) + pad + 2
    w = max(w for w, _ in sizes) + 2 * pad
    h = lh * len(lines) + pad
    H, W = shape[:2]
    x0 = round(anchor[0] - w / 2)
    y0 = round(anchor[1] - h)
    x0 = min(max(x0, 0), max(0, W - w - 1))
    y0 = min(max(y0, 0), max(0, H - h - 1))
    return x0, y0, x0 + w, y0 + h, lh


def place_label(lines: list[str], pts, shape, gap: float) -> tuple[float, float]:
    """The anchor (bottom centre) of the label box for ``lines``: above the points ``pts`` (N, 2) px (a
    robot's face corners and points along its drawn axes) where the box fits there, else below them, right
    of them, left of them, or in one of the image's corners: the first place whose box (inside the image,
    :func:`label_box`) covers no point; where every place covers some, the one that covers fewest."""
    pts = np.asarray(pts, float)
    (u0, v0), (u1, v1) = pts.min(0), pts.max(0)
    x0, y0, x1, y1, _ = label_box(lines, (0, 0), shape)
    w, h = x1 - x0, y1 - y0
    H, W = shape[:2]
    tries = [((u0 + u1) / 2, v0 - gap), ((u0 + u1) / 2, v1 + gap + h), (u1 + gap + w / 2, (v0 + v1 + h) / 2),
             (u0 - gap - w / 2, (v0 + v1 + h) / 2), (0, h), (W, h), (0, H), (W, H)]
    best, fewest = tries[0], None
    for a in tries:
        bx0, by0, bx1, by1, _ = label_box(lines, a, shape)
        n = int(np.sum((pts[:, 0] >= bx0 - 1) & (pts[:, 0] <= bx1 + 1) & (pts[:, 1] >= by0 - 1)
                       & (pts[:, 1] <= by1 + 1)))
        if n == 0:
            return a
        if fewest is None or n < fewest:
            best, fewest = a, n
    return best


def draw_label(out: np.ndarray, lines: list[str], anchor) -> tuple[int, int, int, int]:
    """Draw ``lines`` in a dark box (65 % black over the image) above ``anchor``; returns the box."""
    import cv2

    s, th = text_scale(out.shape)
    x0, y0, x1, y1, lh = label_box(lines, anchor, out.shape)
    roi = out[y0:y1, x0:x1]
    roi[:] = (roi.astype(np.float32) * 0.35).astype(np.uint8)
    pad = max(3, round(4 * s))
    for i, t in enumerate(lines):
        cv2.putText(out, t, (x0 + pad, y0 + (i + 1) * lh - 2), cv2.FONT_HERSHEY_SIMPLEX, s, (255, 255, 255), th,
                    cv2.LINE_AA)
    return x0, y0, x1, y1


def axes_points(T_cam_robot, centre_height: float, length: float) -> np.ndarray:
    """(4, 3) camera-frame points: the structure centre (0, 0, ``centre_height``) of robot frame B1 and the
    tips of its x, y, z axes of ``length`` m."""
    o = np.array([0.0, 0.0, centre_height])
    P = np.array([o, o + [length, 0, 0], o + [0, length, 0], o + [0, 0, length]])
    return apply_T(np.asarray(T_cam_robot, float), P)


def draw_axes(out: np.ndarray, camera: CameraModel, T_cam_robot, centre_height: float, length: float):
    """The robot's body axes at its structure centre, projected through ``camera``; the (4, 2) projected
    points (origin, x, y, z tips), or None when the axes are behind the camera."""
    import cv2

    P = axes_points(T_cam_robot, centre_height, length)
    if np.any(P[:, 2] <= 1e-3):
        return None
    uv = camera.project(P)
    if not np.all(np.isfinite(uv)):
        return None
    _, th = text_scale(out.shape)
    o = tuple(int(v) for v in np.rint(uv[0]))
    for k in (1, 2, 3):
        cv2.line(out, o, tuple(int(v) for v in np.rint(uv[k])), AXIS_COLOURS[k - 1], 2 * th, cv2.LINE_AA)
    cv2.circle(out, o, 3 * th, (255, 255, 255), -1, cv2.LINE_AA)
    return uv


def frame_robots(result) -> list[dict]:
    """Robot records for :func:`annotate` from a :class:`fidtrack.vision.results.FrameResult`: each solved
    robot's ``T_cam_robot`` and planar measurement, and, from its filter's state after the frame, the
    estimated leader velocities ``w = (v1, w1)``."""
    out = []
    for r in result.robots:
        if r.pose is None:
            continue
        z = r.pose.planar
        rec = {"robot_id": r.robot_id, "T_cam_robot": r.pose.pose.T_cam_obj,
               "planar": {"e12": float(z[0]), "alpha12": float(z[1]), "theta12": float(z[2])}}
        if r.filter is not None:
            w = r.filter.w
            rec["velocity"] = {"v1": float(w[0]), "w1": float(w[1])}
        out.append(rec)
    return out


def _bgr(image: np.ndarray) -> np.ndarray:
    import cv2

    from fidtrack.vision.io.images import to_gray8

    img = image
    if img.dtype != np.uint8 or img.ndim == 2 or img.shape[2] == 1:
        img = cv2.cvtColor(to_gray8(img), cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img.copy()


def annotate(image: np.ndarray, markers: list[dict], camera: CameraModel | None = None,
             axis_length: float | None = None, robots: list[dict] | None = None, structure=None) -> np.ndarray:
    """A BGR copy of ``image`` with each marker record and each robot record drawn.

    Parameters
    ----------
    image : (H, W[, C]) array
    markers : list of dict
        Face records as in a detect JSON line (``marker_id``, ``corners`` (4, 2) px, ``robot_id``,
        ``face_index``, ``unknown``, ``flagged``; with ``T_cam_marker`` and a camera, the marker's axes).
    camera : CameraModel, optional
        Needed for any axes.
    robots : list of dict, optional
        Robot records (``robot_id``, ``T_cam_robot`` (4, 4), ``planar`` {e12, alpha12, theta12} in m and
        rad, optional ``velocity`` {v1, w1} in m/s and rad/s): axes and a label box each.
    structure : StructureSpec or Registry, optional
        Where the structure centre is (face-centre height) and the axis length (the apothem); without it
        the axes start at the robot frame's origin with ``axis_length`` (default 0.1 m).
    """
    import cv2

    out = _bgr(image)
    s, th = text_scale(out.shape)
    for m in markers:
        c = np.asarray(m["corners"], float)
        col = ((NO_STRUCTURE if structure is None else DISTRACTOR) if m.get("unknown")
               else FLAGGED if m.get("flagged") else KNOWN)
        cv2.polylines(out, [np.rint(c * 16).astype(np.int32)], True, col, th, cv2.LINE_AA, shift=4)
        cv2.circle(out, tuple(np.rint(c[0]).astype(int)), 2 * th, (255, 60, 0), -1, cv2.LINE_AA)
        label = str(m["marker_id"]) if m.get("unknown") else f"{m['marker_id']} r{m['robot_id']}f{m['face_index']}"
        fs = 0.7 * s
        (tw, tht), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, fs, th)
        pad = max(2, th * 2)  # the id on a box of the outline's colour, in black or white, whichever reads
        # under the face's top edge (the robot's axes cross the faces at their centres' height)
        top = (c[0] + c[1]) / 2
        down = (c[3] + c[2]) / 2 - top
        at = top + down * min(0.5, (tht + 3 * pad) / max(np.linalg.norm(down), 1e-9))
        org = tuple(np.rint(at + [-tw / 2, tht / 2]).astype(int))
        cv2.rectangle(out, (org[0] - pad, org[1] - tht - pad), (org[0] + tw + pad, org[1] + pad), col, -1)
        ink = (0, 0, 0) if 0.114 * col[0] + 0.587 * col[1] + 0.299 * col[2] > 100 else (255, 255, 255)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, fs, ink, th, cv2.LINE_AA)
        T = m.get("T_cam_marker")
        if camera is not None and T is not None:
            L = axis_length or 0.5 * float(m.get("marker_size", 0.05))
            pts = apply_T(np.asarray(T), np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]], float))
            if np.all(pts[:, 2] > 1e-3):
                uv = camera.project(pts)
                o = tuple(np.rint(uv[0]).astype(int))
                for k in range(1, 4):
                    cv2.line(out, o, tuple(np.rint(uv[k]).astype(int)), AXIS_COLOURS[k - 1], 2 * th, cv2.LINE_AA)
    for r in robots or []:
        spec = None
        if structure is not None:
            spec = structure.spec_of(r["robot_id"]) if hasattr(structure, "spec_of") else structure
        T = r.get("T_cam_robot")
        drawn = None
        if camera is not None and T is not None:
            h = spec.center_height if spec is not None else 0.0
            L = 1.5 * spec.apothem if spec is not None else (axis_length or 0.1)  # out of the prism
            drawn = draw_axes(out, camera, T, h, L)
        pts = [np.asarray(m["corners"], float) for m in markers if m.get("robot_id") == r["robot_id"]]
        if drawn is not None:  # the axes as drawn: points along each of the three segments
            f = np.linspace(0.0, 1.0, 25)[:, None]
            pts += [drawn[0] + f * (drawn[k] - drawn[0]) for k in (1, 2, 3)]
        if not pts:
            continue
        pts = np.concatenate(pts)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts):  # above the faces and the axes, or where the box covers none of them
            lines = robot_lines(r)
            draw_label(out, lines, place_label(lines, pts, out.shape, 4 * th))
    return out


def annotate_result(image: np.ndarray, result, structure=None) -> np.ndarray:
    """The overlay of ``fidtrack live --record`` and of the live view: ``image`` with the faces of a
    :class:`fidtrack.vision.results.FrameResult` and each solved robot's axes and label (:func:`annotate`
    over its detections, :func:`frame_robots` and the camera it used).

    Parameters
    ----------
    image : (H, W[, C]) array
        The frame the result is of.
    result : FrameResult
    structure : StructureSpec or Registry, optional
        As for :func:`annotate`.

    Returns
    -------
    (H, W, 3) uint8 array
        A BGR copy of ``image``, drawn on.
    """
    return annotate(image, [d.to_dict() for d in result.detections.faces], result.camera,
                    robots=frame_robots(result), structure=structure)
