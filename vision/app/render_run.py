"""Render a scene set to a folder: PNG images plus ``truth.jsonl``, written as it goes, resumable.

``DIR/render.json`` records the settings; a rerun into the same folder with the
same settings skips the frames already in ``truth.jsonl`` (a truncated last
line from a killed run is dropped and rendered again). Different settings are
refused rather than mixed.
"""

from __future__ import annotations

import json
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError
from fidtrack.markers.structure import StructureSpec
from fidtrack.render.calibration import calibration_world, floor_world
from fidtrack.render.effects import Effects, apply_effects
from fidtrack.render.scenes import DEFAULT_COUNT, scene_world
from fidtrack.vision.io.jsonl import load_done
from fidtrack.vision.camera.model import CameraModel


def render_to_dir(out: str | Path, scenes: str, count: int | None, seed: int, camera: CameraModel,
                  spec: StructureSpec, effects: Effects | None = None, supersample: int = 2,
                  progress: bool = False, renderer=None, board=None, workers: int = 1,
                  scheduler: str | None = None, floor: tuple | None = None, profile=None) -> dict:
    """Render ``count`` frames of the scene set ``scenes`` (:data:`fidtrack.render.scenes.SCENE_SETS`) into
    ``out``; returns a summary dict.

    The ``calibration`` scene set renders ``board`` (a
    :class:`fidtrack.vision.camera.calibration.BoardSpec`) instead of robots; its truth
    lines add ``dist`` and ``boards`` (``T_cam_board`` and the projected
    charuco corners), and ``render.json`` records the board.

    The ``floor`` scene set renders ``board`` lying on the ground at ``floor = (x, y, yaw, height)`` (m, m,
    rad, m; as :func:`fidtrack.vision.camera.calibration.board_on_floor`, the placement of ``fidtrack
    calibrate mount``) before the follower, seen through ``camera`` at its mount ``T_B_C``; every frame shows
    the same placement (only the effects' noise differs), and ``render.json`` records it.

    ``workers`` > 1 or ``scheduler`` render chunks of frames on Dask workers (:mod:`fidtrack.vision.app.cluster`):
    each returns its frames' PNG bytes and truth lines, written here as the chunks finish (``truth.jsonl``
    is then in the order the chunks finished; every line names its ``frame``).

    ``profile`` (:class:`fidtrack.render.camera.CameraProfile`, ``fidtrack render --effects``): every frame
    through the camera-effects model instead of ``effects`` (:func:`fidtrack.render.camera.render_frame`; the
    scene's motion during the exposure is the profile's ``motion`` velocities, auto-exposure meters each
    frame on itself); the truth lines add ``camera_effects`` and, with a rolling shutter, each marker's
    ``corners_shutter`` and ``corner_times_s``; ``render.json`` records the profile.
    """
    from fidtrack.vision.app.cluster import uses_cluster

    out = Path(out)
    count = DEFAULT_COUNT.get(scenes, 50) if count is None else int(count)
    if count < 0:
        raise UsageError(f"--count must be >= 0, got {count}")
    effects = effects or Effects()
    calib = scenes in ("calibration", "floor")
    if calib and board is None:
        raise UsageError(f"the {scenes} scene set needs a board: --board board.yaml "
                         "(write one with `fidtrack calibrate board --out board.pdf`)")
    if scenes == "floor" and floor is None:
        raise UsageError("the floor scene set needs the board's place on the ground: (x, y, yaw, height)")
    ctx = {"scenes": scenes, "seed": int(seed), "camera": camera, "spec": spec, "effects": effects,
           "supersample": int(supersample), "board": board,
           "floor": None if scenes != "floor" else tuple(float(v) for v in floor), "profile": profile}
    truth_path, done = prepare_dir(out, ctx, count)
    todo = [i for i in range(count) if f"{scenes}_{i:06d}.png" not in done]
    if uses_cluster(workers, scheduler) and todo:
        _render_on_cluster(out, ctx, todo, workers, scheduler, progress)
        return {"out": str(out), "frames": count, "rendered": len(todo), "skipped": count - len(todo),
                "truth": str(truth_path)}
    own = renderer is None
    if own and todo:
        from fidtrack.render.renderer import SceneRenderer

        from fidtrack.render.camera import sensor_camera

        renderer = SceneRenderer(camera if profile is None else sensor_camera(camera, profile), supersample=supersample)
    bar = _bar(progress and todo, len(todo), f"render {scenes}")

    def write(image, rng, name, rec, fh):
        write_frame(out, name, encode_png(image if profile is not None else apply_effects(image, effects, rng)),
                    rec, fh)

    pending: deque = deque()
    try:
        # one writer thread: effects and PNG encoding (mostly GIL-free) overlap the next GL pass
        with truth_path.open("a") as fh, ThreadPoolExecutor(max_workers=1) as pool:
            for i in todo:
                world = frame_world(ctx, i)
                frame = renderer.render(world) if profile is None else profile_frame(ctx, renderer, world, i)
                name, rec = frame_record(ctx, world, frame, i)
                pending.append(pool.submit(write, frame.image, effects_rng(seed, i), name, rec, fh))
                while len(pending) > 3 or (pending and pending[0].done()):
                    pending.popleft().result()
                    if bar:
                        bar.update()
            while pending:
                pending.popleft().result()
                if bar:
                    bar.update()
    finally:
        if bar:
            bar.close()
        if own and renderer is not None:
            renderer.close()
    return {"out": str(out), "frames": count, "rendered": len(todo), "skipped": count - len(todo),
            "truth": str(truth_path)}


def _bar(on, total: int, desc: str):
    if not on:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc=desc)


def prepare_dir(out: Path, ctx: dict, count: int) -> tuple[Path, set]:
    """Create ``out``, check or write ``render.json`` (other settings are refused) and return the truth file
    and the image names already in it."""
    out.mkdir(parents=True, exist_ok=True)
    calib = ctx["scenes"] in ("calibration", "floor")
    settings = {"scenes": ctx["scenes"], "seed": ctx["seed"], "camera": ctx["camera"].to_dict(),
                **({"board": ctx["board"].to_dict()} if calib else {"structure": ctx["spec"].to_dict()}),
                **({"floor": dict(zip(("x", "y", "yaw", "height"), ctx["floor"]))} if ctx.get("floor") else {}),
                "effects": asdict(ctx["effects"]), "supersample": ctx["supersample"],
                **({"profile": ctx["profile"].to_dict()} if ctx.get("profile") is not None else {})}
    meta = out / "render.json"
    old = json.loads(meta.read_text()) if meta.exists() else {}
    if old and json.loads(json.dumps(settings)) != {k: old.get(k) for k in settings}:
        raise UsageError(f"{out} holds a render with other settings (see {meta}); choose another --out")
    meta.write_text(json.dumps({**settings, "count": max(count, old.get("count", 0))}, indent=1))
    truth_path = out / "truth.jsonl"
    return truth_path, load_done(truth_path)[1]


def effects_rng(seed: int, i: int) -> np.random.Generator:
    """The noise of frame ``i``: drawn from (seed, i) alone."""
    return np.random.default_rng([seed, i, 1])


def frame_world(ctx: dict, i: int):
    """What frame ``i`` of the scene set shows (a function of the settings, the seed and ``i`` only)."""
    if ctx["scenes"] == "calibration":
        return calibration_world(i, ctx["seed"], ctx["camera"], ctx["board"])
    if ctx["scenes"] == "floor":
        from fidtrack.vision.camera.calibration import board_on_floor

        return floor_world(ctx["board"], board_on_floor(*ctx["floor"]), name=f"floor_{i:06d}")
    return scene_world(ctx["scenes"], i, ctx["seed"], ctx["camera"], ctx["spec"])


def profile_frame(ctx: dict, renderer, world, i: int):
    """Frame ``i`` through the camera profile ``ctx["profile"]``: the world moving at the profile's
    ``motion`` velocities during the exposure (:func:`fidtrack.render.camera.render_frame`)."""
    from fidtrack.render.camera import effects_rng as profile_rng
    from fidtrack.render.camera import moving_world, render_frame

    p = ctx["profile"]
    m = p.motion
    world_at = moving_world(world, (m.follower_v, m.follower_w), (m.robot_v, m.robot_w))
    return render_frame(renderer, world_at, p, profile_rng(ctx["seed"], i, p), ctx["camera"])


def frame_record(ctx: dict, world, frame, i: int) -> tuple[str, dict]:
    """The image name and the truth line of a rendered frame."""
    cam = ctx["camera"]
    rec = {"image": f"{world.name}.png", "frame": i, "ok": True, "scenes": ctx["scenes"], "width": cam.width,
           "height": cam.height, "K": cam.K.tolist(), "dist": cam.dist.tolist(), "T_B_C": cam.T_B_C.tolist(),
           **frame.truth}
    return rec["image"], rec


def encode_png(image_rgb: np.ndarray) -> bytes:
    """An RGB image as PNG bytes (fast settings: lossless, so a decoded frame equals the rendered one)."""
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE])
    if not ok:
        raise UsageError(f"cannot encode a {image_rgb.shape} image as PNG")
    return buf.tobytes()


def write_frame(out: Path, name: str, png: bytes, rec: dict, fh) -> None:
    """The image first, then its truth line: a line in truth.jsonl always has its image on disk."""
    (out / name).write_bytes(png)
    fh.write(json.dumps(rec) + "\n")
    fh.flush()


def worker_renderer(camera: CameraModel, supersample: int):
    """This process's one renderer (one GL context for its life), switched to ``camera`` when it differs."""
    from fidtrack.render.renderer import SceneRenderer
    from fidtrack.vision.app.cluster import worker_cached

    r = worker_cached("renderer", lambda: SceneRenderer(camera, supersample=supersample))
    if r.camera.to_dict() != camera.to_dict() or r.supersample != supersample:
        r.set_camera(camera, supersample)
    return r


def render_frames(ctx: dict, indices) -> list[tuple[int, str, np.ndarray, dict]]:
    """Render frames ``indices`` with this process's renderer: ``(i, name, RGB image with effects, truth)``."""
    p = ctx.get("profile")
    if p is None:
        r = worker_renderer(ctx["camera"], ctx["supersample"])
    else:
        from fidtrack.render.camera import sensor_camera

        r = worker_renderer(sensor_camera(ctx["camera"], p), ctx["supersample"])
    res = []
    for i in indices:
        world = frame_world(ctx, i)
        if p is not None:
            frame = profile_frame(ctx, r, world, i)
            name, rec = frame_record(ctx, world, frame, i)
            res.append((i, name, frame.image, rec))
            continue
        frame = r.render(world)
        name, rec = frame_record(ctx, world, frame, i)
        res.append((i, name, apply_effects(frame.image, ctx["effects"], effects_rng(ctx["seed"], i)), rec))
    return res


def render_chunk(ctx: dict, indices) -> list[tuple[int, str, bytes, dict]]:
    """A worker's task: frames ``indices`` as ``(i, name, PNG bytes, truth line)``."""
    return [(i, name, encode_png(img), rec) for i, name, img, rec in render_frames(ctx, indices)]


def _render_on_cluster(out: Path, ctx: dict, todo: list, workers, scheduler, progress: bool) -> None:
    from fidtrack.vision.app.cluster import Engine, chunk_size, chunked

    with Engine(workers, scheduler) as eng:
        bar = _bar(progress, len(todo), f"render {ctx['scenes']} ({eng.n_workers} workers)")
        try:
            with (out / "truth.jsonl").open("a") as fh:
                for _, frames in eng.map(render_chunk, chunked(todo, chunk_size(len(todo), eng.n_workers)), ctx):
                    for _, name, png, rec in frames:
                        write_frame(out, name, png, rec, fh)
                    if bar:
                        bar.update(len(frames))
        finally:
            if bar:
                bar.close()
