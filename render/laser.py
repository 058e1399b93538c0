"""A synthetic 2-D laser range finder in a polygon world, with a scripted robot and noisy odometry.

Pure numpy ray casting (no pyrender): every beam is intersected with every wall segment and the nearest
hit wins. Units: metres, radians; poses are ``(x, y, yaw)`` in the world frame W; beams are bearings in the
robot frame (x forward, y left, counter-clockwise), spread evenly over the field of view, first and last at
the ends (as the CARMEN FLASER convention).

Noise model (SICK-class by default): range ``r + N(0, sigma_r^2)``, bearing jitter ``N(0, sigma_b^2)`` (the
beam is cast along the jittered bearing and reported at its nominal one), dropouts with probability
``p_dropout`` (no return, ``nan``), no return beyond ``max_range``.

Odometry (:func:`odometry_from_path`): each step's true increment ``(dx, dy, dyaw)`` (robot frame) is read
as ``(s dx + n_x, dy + n_y, dyaw + b d + k dyaw + n_yaw)`` with ``d`` the step length, a scale error ``s``, a
heading drift ``b`` per metre and a rotation scale ``k``: the defaults are fitted on the Intel Research Lab
log against its corrected reference (per step: translation error sd about 0.04 m; rotation error sd 3.0
deg, drift -0.065 rad per metre driven, +2 % of the turn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fidtrack.vision.geometry.transforms import wrap_angle


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """(4, 2, 2) the walls of an axis-aligned rectangle."""
    c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def wall(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """(1, 2, 2) one wall segment."""
    return np.array([[[x0, y0], [x1, y1]]], float)


def wall_with_doors(x0, y0, x1, y1, doors, width: float = 0.9) -> np.ndarray:
    """(K, 2, 2) a straight wall from (x0, y0) to (x1, y1) with door gaps centred at fractions ``doors``."""
    p0, p1 = np.array([x0, y0], float), np.array([x1, y1], float)
    L = float(np.linalg.norm(p1 - p0))
    u = (p1 - p0) / L
    cuts = [0.0]
    for f in sorted(doors):
        c = f * L
        cuts += [c - width / 2, c + width / 2]
    cuts.append(L)
    segs = [(cuts[i], cuts[i + 1]) for i in range(0, len(cuts), 2) if cuts[i + 1] - cuts[i] > 1e-6]
    return np.array([[p0 + a * u, p0 + b * u] for a, b in segs], float)


@dataclass
class World:
    """Wall segments ``segments`` (M, 2, 2) in W (metres); ``walls`` marks the long structural walls (the
    map truth), as opposed to clutter."""

    segments: np.ndarray
    is_wall: np.ndarray

    def true_lines(self, min_length: float = 0.0) -> np.ndarray:
        """(K, 2) ``(rho, theta)`` of each structural wall segment at least ``min_length`` long (W frame)."""
        S = self.segments[self.is_wall]
        S = S[np.linalg.norm(S[:, 1] - S[:, 0], axis=1) >= min_length]
        d = S[:, 1] - S[:, 0]
        n = np.column_stack([d[:, 1], -d[:, 0]]) / np.linalg.norm(d, axis=1, keepdims=True)
        rho = np.einsum("ij,ij->i", n, S[:, 0])
        n[rho < 0] *= -1
        return np.column_stack([np.abs(rho), np.arctan2(n[:, 1], n[:, 0])])


def office_world(seed: int = 0, n_clutter: int = 14) -> World:
    """An office floor 32 m x 20 m: outer walls, a corridor ring 2.6 m wide around a block of rooms (walls
    with doors), rooms on the outer side, and clutter boxes (cabinets, 0.3-0.8 m) along the corridor walls."""
    rng = np.random.default_rng(seed)
    W = 32.0, 20.0
    segs = [box(0, 0, W[0], W[1])]
    # outer rooms: partition walls from the outer wall to the corridor's outer side, at y = 3 and y = 17
    for x in (6.0, 11.0, 16.0, 21.0, 26.0):
        segs.append(wall(x, 0, x, 2.4))
        segs.append(wall(x, W[1] - 2.4, x, W[1]))
    segs.append(wall_with_doors(0, 2.4, W[0], 2.4, [0.09, 0.26, 0.42, 0.58, 0.74, 0.91]))
    segs.append(wall_with_doors(0, W[1] - 2.4, W[0], W[1] - 2.4, [0.09, 0.26, 0.42, 0.58, 0.74, 0.91]))
    # inner block [5, 27] x [5, 15] with doors and inner partitions
    segs.append(wall_with_doors(5, 5, 27, 5, [0.2, 0.5, 0.8]))
    segs.append(wall_with_doors(5, 15, 27, 15, [0.2, 0.5, 0.8]))
    segs.append(wall_with_doors(5, 5, 5, 15, [0.5]))
    segs.append(wall_with_doors(27, 5, 27, 15, [0.5]))
    for x in (10.5, 16.0, 21.5):
        segs.append(wall(x, 5, x, 15))
    segs.append(wall(5, 10, 27, 10))
    n_walls = sum(len(s) for s in segs)
    # clutter: small boxes against the corridor walls (not on the path centre line)
    boxes = []
    while len(boxes) < n_clutter:
        side = rng.integers(4)
        w, h = rng.uniform(0.3, 0.8, 2)
        if side == 0:
            x, y = rng.uniform(4, 28), 2.4 + 0.02 + h / 2
        elif side == 1:
            x, y = rng.uniform(4, 28), W[1] - 2.4 - 0.02 - h / 2
        elif side == 2:
            x, y = 5 - 0.02 - w / 2, rng.uniform(6, 14)
        else:
            x, y = 27 + 0.02 + w / 2, rng.uniform(6, 14)
        a = rng.uniform(-0.3, 0.3)
        c = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        c = c @ R.T + (x, y)
        boxes.append(np.stack([c, np.roll(c, -1, axis=0)], axis=1))
    segs += boxes
    S = np.concatenate(segs)
    return World(S, np.r_[np.ones(n_walls, bool), np.zeros(len(S) - n_walls, bool)])


def _runs(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(row, first column, last column + 1) of each run of True in each row of a 2-D mask."""
    out = []
    for r in range(mask.shape[0]):
        m = np.r_[False, mask[r], False]
        d = np.flatnonzero(np.diff(m.astype(np.int8)))
        out += [(r, a, b) for a, b in zip(d[::2], d[1::2])]
    return out


def raster_world(size, free, closed=(), clutter: int = 0, seed: int = 0, res: float = 0.1,
                 clutter_size=(0.3, 0.8)) -> World:
    """A floor plan from rectangles: ``free`` (x0, y0, x1, y1) m are the corridors, rooms, halls and door
    openings (their union is the free space), ``closed`` rectangles inside it are solid again (pillars,
    partitions); the walls are the boundary of the free space on a ``res`` m raster, merged into straight
    segments. ``clutter`` boxes (sides ``clutter_size`` m, turned up to 0.3 rad) stand free inside, away from
    the rectangles' centre lines (the robot's path), and are not structural walls."""
    W, H = int(round(size[0] / res)), int(round(size[1] / res))
    occ = np.ones((H, W), bool)
    for x0, y0, x1, y1 in free:
        occ[int(round(y0 / res)):int(round(y1 / res)), int(round(x0 / res)):int(round(x1 / res))] = False
    for x0, y0, x1, y1 in closed:
        occ[int(round(y0 / res)):int(round(y1 / res)), int(round(x0 / res)):int(round(x1 / res))] = True
    pad = np.pad(occ, 1, constant_values=True)
    segs = []
    # horizontal boundaries: between row r-1 and r where one is free and the other occupied
    h = pad[:-1, 1:-1] != pad[1:, 1:-1]                       # (H + 1, W): boundary below row r
    for r, a, b in _runs(h):
        segs.append([[a * res, r * res], [b * res, r * res]])
    v = (pad[1:-1, :-1] != pad[1:-1, 1:]).T                    # (W + 1, H)
    for c, a, b in _runs(v):
        segs.append([[c * res, a * res], [c * res, b * res]])
    segs = np.array(segs, float)
    n_walls = len(segs)
    rng = np.random.default_rng(seed)
    boxes, tries = [], 0
    fr = np.asarray(free, float)
    while len(boxes) < clutter and tries < 100 * max(clutter, 1):
        tries += 1
        x0, y0, x1, y1 = fr[rng.integers(len(fr))]
        w, hh = rng.uniform(*clutter_size, 2)
        if min(x1 - x0, y1 - y0) < 2.0:
            continue
        # against a long side of the rectangle, off its centre line
        if x1 - x0 >= y1 - y0:
            x = rng.uniform(x0 + 0.5, x1 - 0.5)
            y = (y0 + 0.05 + hh / 2) if rng.random() < 0.5 else (y1 - 0.05 - hh / 2)
        else:
            y = rng.uniform(y0 + 0.5, y1 - 0.5)
            x = (x0 + 0.05 + w / 2) if rng.random() < 0.5 else (x1 - 0.05 - w / 2)
        a = rng.uniform(-0.3, 0.3)
        c = np.array([[-w, -hh], [w, -hh], [w, hh], [-w, hh]]) / 2
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        c = c @ R.T + (x, y)
        ij = np.floor(c / res).astype(int)
        if (ij < 0).any() or (ij[:, 0] >= W).any() or (ij[:, 1] >= H).any() or occ[ij[:, 1], ij[:, 0]].any():
            continue
        boxes.append(np.stack([c, np.roll(c, -1, axis=0)], axis=1))
    S = np.concatenate([segs] + boxes) if boxes else segs
    return World(S, np.r_[np.ones(n_walls, bool), np.zeros(len(S) - n_walls, bool)])


def floor_plan(name: str, seed: int = 0):
    """``(World, corner lists)``: one of :data:`FLOOR_PLANS` and the laps its path drives (each a closed
    polygon of corners starting at the same corner, heading the same way: see :func:`route_path`).

    * ``office``: :func:`office_world` (32 x 20 m, a corridor ring with doors, rooms, 14 clutter boxes).
    * ``corridors``: a 70 x 14 m building, two 66 m corridors joined at both ends and in the middle, rooms
      with doors along them, clutter; laps around the whole ring and around its left half.
    * ``hall``: an open hall 30 x 24 m with 0.6 m pillars every 6 m and clutter; laps around it.
    * ``building``: a 40 x 26 m building of corridors and rooms with two loops (a ring and a middle
      corridor), clutter; laps around the ring and around its left loop (the stand-in for a second building).
    """
    if name == "office":
        return office_world(seed), [((3.7, 3.7), (28.3, 3.7), (28.3, 16.3), (3.7, 16.3))]
    if name == "corridors":
        c = 2.4
        free = [(1, 1, 69, 1 + c), (1, 13 - c, 69, 13), (1, 1, 1 + c, 13), (69 - c, 1, 69, 13),
                (34 - c / 2, 1, 34 + c / 2, 13)]
        rooms = []
        for x in range(4, 64, 7):
            if abs(x + 3 - 34) < 4:
                continue
            rooms += [(x, 1 + c + 0.2, x + 6, 6.3), (x + 2.5, 1 + c - 0.01, x + 3.5, 1 + c + 0.21)]
            rooms += [(x, 7.7, x + 6, 13 - c - 0.2), (x + 2.5, 13 - c - 0.21, x + 3.5, 13 - c + 0.01)]
        w = raster_world((70, 14), free + rooms, clutter=20, seed=seed)
        a, b = 1 + c / 2, 13 - c / 2
        return w, [((a, a), (69 - c / 2, a), (69 - c / 2, b), (a, b)), ((a, a), (34, a), (34, b), (a, b))]
    if name == "hall":
        free = [(1, 1, 31, 25)]
        closed = [(x - 0.3, y - 0.3, x + 0.3, y + 0.3) for x in range(7, 30, 6) for y in range(7, 24, 6)]
        w = raster_world((32, 26), free, closed, clutter=16, seed=seed)
        return w, [((4, 4), (28, 4), (28, 22), (4, 22))]
    if name == "building":
        c = 2.4
        free = [(1, 1, 39, 1 + c), (1, 25 - c, 39, 25), (1, 1, 1 + c, 25), (39 - c, 1, 39, 25),
                (20 - c / 2, 1, 20 + c / 2, 25)]
        rooms = []
        for x0, x1 in ((4, 18.5), (21.5, 36)):
            for y0, y1, dy0, dy1 in ((1 + c + 0.2, 12.3, 1 + c - 0.01, 1 + c + 0.21),
                                     (13.7, 25 - c - 0.2, 25 - c - 0.21, 25 - c + 0.01)):
                xm = (x0 + x1) / 2
                rooms += [(x0, y0, xm - 0.1, y1), (xm + 0.1, y0, x1, y1),
                          (x0 + 2, dy0, x0 + 3, dy1), (xm + 2, dy0, xm + 3, dy1)]
        w = raster_world((40, 26), free + rooms, clutter=16, seed=seed)
        a, b = 1 + c / 2, 25 - c / 2
        return w, [((a, a), (39 - c / 2, a), (39 - c / 2, b), (a, b)), ((a, a), (20, a), (20, b), (a, b))]
    raise ValueError(f"unknown floor plan {name!r}; one of {', '.join(FLOOR_PLANS)}")


#: the synthetic floor plans of :func:`floor_plan`
FLOOR_PLANS = ("office", "corridors", "hall", "building")


def route_path(laps, length: float, step: float = 0.5, turn_step: float = math.radians(15),
               radius: float = 1.0) -> np.ndarray:
    """(K, 3) poses driving the closed polygons ``laps`` in turn (each once, then again) for ``length`` m;
    see :func:`loop_path` for the spacing. The laps share their first corner and the first leg's direction."""
    out, total, k = [], 0.0, 0
    while total < length:
        one = _lap(laps[k % len(laps)], step, turn_step, radius)
        d = float(np.hypot(*np.diff(np.r_[one[:, :2], one[:1, :2]], axis=0).T).sum())
        if total + d > length:
            n = np.searchsorted(np.cumsum(np.hypot(*np.diff(one[:, :2], axis=0).T)), length - total) + 1
            one = one[:n]
        out.append(one)
        total += d
        k += 1
    return np.concatenate(out)


def _lap(corners, step: float, turn_step: float, radius: float) -> np.ndarray:
    """(K, 3) poses of one lap of the closed polygon ``corners`` (as :func:`loop_path`), starting with the arc
    at its first corner."""
    C = np.asarray(corners, float)
    n = len(C)
    poses = []
    for k in range(n):
        a, b, c = C[k - 1], C[k], C[(k + 1) % n]
        u0 = (b - a) / np.linalg.norm(b - a)
        u1 = (c - b) / np.linalg.norm(c - b)
        h0, h1 = math.atan2(u0[1], u0[0]), math.atan2(u1[1], u1[0])
        p_in, p_out = b - radius * u0, b + radius * u1
        dh = wrap_angle(h1 - h0)
        m = max(int(math.ceil(abs(dh) / turn_step)), 1)
        ctr = p_in + radius * np.array([-math.sin(h0), math.cos(h0)]) * np.sign(dh)
        for i in range(m):
            h = h0 + dh * i / m
            p = ctr - radius * np.array([-math.sin(h), math.cos(h)]) * np.sign(dh)
            poses.append((p[0], p[1], wrap_angle(h)))
        d = C[(k + 2) % n] - c
        q_in = c - radius * u1
        L = float(np.linalg.norm(q_in - p_out))
        m = max(int(round(L / step)), 1)
        for i in range(m):
            p = p_out + (q_in - p_out) * i / m
            poses.append((p[0], p[1], wrap_angle(h1)))
        del d
    return np.array(poses)


def loop_path(length: float = 200.0, step: float = 0.5, turn_step: float = math.radians(15),
              corners=((3.7, 3.7), (28.3, 3.7), (28.3, 16.3), (3.7, 16.3)), radius: float = 1.0) -> np.ndarray:
    """(K, 3) poses along a closed loop of straight legs and circular corners, repeated up to ``length`` m;
    one pose every ``step`` metres on the legs and every ``turn_step`` of heading on the corners (like a
    log that keeps a scan when the robot moved)."""
    C = np.asarray(corners, float)
    pts = []
    n = len(C)
    for k in range(n):
        a, b, c = C[k - 1], C[k], C[(k + 1) % n]
        u0 = (b - a) / np.linalg.norm(b - a)
        u1 = (c - b) / np.linalg.norm(c - b)
        pts.append((b - radius * u0, b + radius * u1, math.atan2(u0[1], u0[0]), math.atan2(u1[1], u1[0])))
    poses, total = [], 0.0
    while total < length:
        for k in range(n):
            p_in, p_out, h0, h1 = pts[k]
            q_in = pts[(k + 1) % n][0]
            # corner arc of pts[k]
            dh = wrap_angle(h1 - h0)
            m = max(int(math.ceil(abs(dh) / turn_step)), 1)
            ctr = p_in + radius * np.array([-math.sin(h0), math.cos(h0)]) * np.sign(dh)
            for i in range(m):
                h = h0 + dh * i / m
                p = ctr - radius * np.array([-math.sin(h), math.cos(h)]) * np.sign(dh)
                poses.append((p[0], p[1], wrap_angle(h)))
            total += abs(dh) * radius
            # straight leg to the next corner
            L = float(np.linalg.norm(q_in - p_out))
            m = max(int(round(L / step)), 1)
            for i in range(m):
                p = p_out + (q_in - p_out) * i / m
                poses.append((p[0], p[1], wrap_angle(h1)))
            total += L
            if total >= length:
                break
    return np.array(poses)


@dataclass
class Laser:
    """Beam geometry and noise: ``n_beams`` over ``fov`` (rad) centred on the robot's x axis."""

    n_beams: int = 361
    fov: float = math.pi
    max_range: float = 30.0
    sigma_r: float = 0.01
    sigma_b: float = 1e-4
    p_dropout: float = 0.01

    @property
    def angles(self) -> np.ndarray:
        return np.linspace(-self.fov / 2, self.fov / 2, self.n_beams)

    def cast(self, world: World, pose, rng=None, noise: bool = True) -> np.ndarray:
        """(n_beams,) ranges (m; ``nan`` for no return) from ``pose`` (x, y, yaw) in W."""
        rng = np.random.default_rng() if rng is None else rng
        a = self.angles + pose[2]
        if noise and self.sigma_b > 0:
            a = a + rng.normal(0, self.sigma_b, a.shape)
        r = ray_cast(world.segments, np.asarray(pose[:2], float), a, self.max_range)
        if noise:
            r = r + rng.normal(0, self.sigma_r, r.shape)
            r[rng.random(r.shape) < self.p_dropout] = np.nan
        r[~(r < self.max_range) | ~(r > 0)] = np.nan
        return r


def ray_cast(segments: np.ndarray, origin: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
    """(N,) distance along each ray from ``origin`` to the nearest segment (``inf`` for none within range)."""
    d = np.column_stack([np.cos(angles), np.sin(angles)])          # (N, 2)
    p0 = segments[:, 0] - origin                                   # (M, 2)
    e = segments[:, 1] - segments[:, 0]                            # (M, 2)
    # origin + t d = p0 + s e  ->  t = cross(p0, e) / cross(d, e), s = cross(p0, d) / cross(d, e)
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]   # (N, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p0[None, :, 0] * e[None, :, 1] - p0[None, :, 1] * e[None, :, 0]) / den
        s = (p0[None, :, 0] * d[:, None, 1] - p0[None, :, 1] * d[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (t > 1e-9) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf)
    r = t.min(axis=1)
    r[r > max_range] = np.inf
    return r


@dataclass
class OdometryNoise:
    """Per-step odometry error (see the module text); defaults fitted on the Intel log. ``slip_prob``: the
    probability that a step slips, its measured translation then short by a fraction uniform in
    ``[0, slip_max]`` (a wheel spinning on the floor)."""

    scale: float = 1.02
    sigma_xy: float = 0.04
    drift_per_m: float = -0.065
    rot_scale: float = 0.02
    sigma_yaw: float = math.radians(3.0)
    slip_prob: float = 0.0
    slip_max: float = 0.0


def odometry_from_path(true_poses, rng, noise: OdometryNoise | None = None) -> np.ndarray:
    """(K, 3) odometry poses: the true increments corrupted step by step (``noise``), integrated from the
    first true pose."""
    N = noise or OdometryNoise()
    P = np.asarray(true_poses, float)
    out = [P[0].copy()]
    for a, b in zip(P[:-1], P[1:]):
        c, s = math.cos(a[2]), math.sin(a[2])
        dx, dy = c * (b[0] - a[0]) + s * (b[1] - a[1]), -s * (b[0] - a[0]) + c * (b[1] - a[1])
        dth = wrap_angle(b[2] - a[2])
        d = math.hypot(dx, dy)
        slip = 1.0 - (rng.uniform(0, N.slip_max) if N.slip_prob > 0 and rng.random() < N.slip_prob else 0.0)
        ox = slip * N.scale * dx + rng.normal(0, N.sigma_xy)
        oy = slip * dy + rng.normal(0, N.sigma_xy)
        oth = dth + N.drift_per_m * d + N.rot_scale * dth + rng.normal(0, N.sigma_yaw)
        q = out[-1]
        cq, sq = math.cos(q[2]), math.sin(q[2])
        out.append(np.array([q[0] + cq * ox - sq * oy, q[1] + sq * ox + cq * oy, wrap_angle(q[2] + oth)]))
    return np.array(out)


@dataclass
class SyntheticRun:
    """A simulated log: true poses, odometry poses, scans (ranges), times, and the world."""

    world: World
    laser: Laser
    truth: np.ndarray
    odom: np.ndarray
    ranges: np.ndarray
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))


def simulate_floor(name: str, length: float = 200.0, seed: int = 0, laser: Laser | None = None,
                   noise: OdometryNoise | None = None, step: float = 0.5, turn_step: float = math.radians(15),
                   dt: float = 1.0) -> SyntheticRun:
    """The floor plan ``name`` (:func:`floor_plan`) driven along its laps for ``length`` m, one scan per
    ``step`` m or ``turn_step`` rad, odometry with ``noise``."""
    rng = np.random.default_rng(seed)
    world, laps = floor_plan(name, seed)
    las = laser or Laser()
    truth = route_path(laps, length, step, turn_step)
    odom = odometry_from_path(truth, rng, noise)
    ranges = np.array([las.cast(world, p, rng) for p in truth])
    return SyntheticRun(world, las, truth, odom, ranges, np.arange(len(truth)) * dt)


def simulate_office(length: float = 200.0, seed: int = 0, laser: Laser | None = None,
                    noise: OdometryNoise | None = None, dt: float = 1.0) -> SyntheticRun:
    """The office world driven around its corridor ring for ``length`` metres, one scan per pose."""
    rng = np.random.default_rng(seed)
    world = office_world(seed)
    las = laser or Laser()
    truth = loop_path(length)
    odom = odometry_from_path(truth, rng, noise)
    ranges = np.array([las.cast(world, p, rng) for p in truth])
    return SyntheticRun(world, las, truth, odom, ranges, np.arange(len(truth)) * dt)
