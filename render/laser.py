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
    """Per-step odometry error (see the module text); defaults fitted on the Intel log."""

    scale: float = 1.02
    sigma_xy: float = 0.04
    drift_per_m: float = -0.065
    rot_scale: float = 0.02
    sigma_yaw: float = math.radians(3.0)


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
        ox = N.scale * dx + rng.normal(0, N.sigma_xy)
        oy = dy + rng.normal(0, N.sigma_xy)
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
