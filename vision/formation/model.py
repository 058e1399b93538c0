"""A formation as data: its robots, who follows whom and how, the lead robots' motion, the run's settings.

One YAML file describes a formation (docs/formation.md, docs/formats.md "formation")::

    name: wedge5
    duration: 60            # s
    rate: 30                # camera frames per second (every follower's camera, in step)
    seed: 0
    structure: default      # a structure file (relative to this file) or default; every robot carries it,
                            # with its own robot id (the structure's robot_ids become the formation's ids)
    camera: default         # a calibration file (its T_B_C is every follower's camera mount) or default
    effects: camera-like    # camera-like | clean (noise and blur of the rendered frames)
    supersample: 1          # render this many times larger and average down (the renderer's antialiasing)
    hold_s: 1.0             # a follower predicts across a hidden leader this long, then slows and stops
    stop_decel: 0.5         # m/s^2, the slowing down
    skip_s: 3.0             # error RMS counted after this time (the start-up transient)
    velocity_window_s: 2.0  # across a gap: the leader velocity, the filter's estimates averaged over this long
    modes: [vision, truth, raw]
    lead: {profile: figure-eight, speed: 0.3, radius: 1.5}      # the lead robot's motion (with shape)
    shape: {kind: wedge, robots: 5, separation: 1.0, bearing_deg: 20}
    # ... or the robots one by one:
    robots:
      - {id: 0, start: [0, 0, 0], motion: {profile: straight, speed: 0.2}}
      - {id: 1, follows: 0, separation: 1.0, bearing_deg: 0}          # separation-bearing
      - {id: 2, follows: [0, 1], distances: [1.0, 1.0]}              # separation-separation

Unknown keys are refused by name; a cycle, a follower without a leader, two robots with the same id are
refused with one line (:class:`~fidtrack.vision.errors.UsageError`, exit 2).

Motion profiles (``motion`` of a lead robot; speeds m/s, rates rad/s, times s):

* ``figure-eight`` (``speed``, ``radius``): a full circle to the left, then one to the right, at constant
  speed: ``w = +speed/radius`` for ``2 pi radius / speed`` s, then ``-speed/radius`` as long; repeating;
* ``lane-change`` (``speed``, ``offset``, ``at``, ``duration``): straight, then from ``at`` the yaw
  ``psi(s) = psi_m (1 - cos(2 pi s / duration)) / 2`` (``psi_m = 2 offset / (speed duration)``), a sideways
  move of about ``offset`` m (left positive), then straight again;
* ``straight`` (``speed``); ``pieces`` (``pieces: [[t, v, w], ...]`` piecewise constant);
* any named tracking scenario (``standard``, ``steps``, ``turn``, ``s-curve``, ``stop-and-go``:
  :mod:`fidtrack.vision.track.scenarios`), with its own speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fidtrack.vision.errors import UsageError
from fidtrack.vision.formation.graph import check_graph, depth, order

KEYS = ("name", "duration", "rate", "seed", "structure", "camera", "effects", "supersample", "hold_s", "stop_decel",
        "skip_s", "velocity_window_s", "modes", "lead", "shape", "robots", "speed_scale")
ROBOT_KEYS = ("id", "start", "motion", "follows", "separation", "bearing_deg", "distances", "offset")
MOTION_KEYS = ("profile", "speed", "radius", "offset", "at", "duration", "pieces")
SHAPE_KEYS = ("kind", "robots", "separation", "bearing_deg", "first_id")
SHAPES = ("column", "wedge", "diamond")
PROFILES = ("figure-eight", "lane-change", "straight", "pieces")
MODES = ("vision", "truth", "raw")
EFFECTS = ("camera-like", "clean")


@dataclass(frozen=True)
class Motion:
    """A lead robot's commanded ``(v, w)`` against time (see the module text for the profiles)."""

    profile: str = "straight"
    speed: float = 0.3
    radius: float = 1.5
    offset: float = 0.5
    at: float = 5.0
    duration: float = 4.0
    pieces: tuple = ()

    def vw(self, t: float) -> tuple[float, float]:
        """The commanded (v m/s, w rad/s) at time ``t`` (s)."""
        p = self.profile
        if p == "straight":
            return self.speed, 0.0
        if p == "figure-eight":
            half = 2 * math.pi * self.radius / self.speed
            w = self.speed / self.radius
            return self.speed, (w if (t % (2 * half)) < half else -w)
        if p == "lane-change":
            s = t - self.at
            if not 0.0 <= s < self.duration:
                return self.speed, 0.0
            psi_m = 2 * self.offset / (self.speed * self.duration)
            return self.speed, psi_m * math.pi / self.duration * math.sin(2 * math.pi * s / self.duration)
        if p == "pieces":
            v, w = self.pieces[0][1], self.pieces[0][2]
            for t0, pv, pw in self.pieces:
                if t >= t0:
                    v, w = pv, pw
            return float(v), float(w)
        from fidtrack.vision.track.scenarios import NAMED

        return NAMED[p].leader_vw(t)

    def scaled(self, k: float) -> "Motion":
        """The same path at ``k`` times the speed (figure eight and lane change keep their geometry)."""
        if self.profile in ("figure-eight", "lane-change", "straight"):
            return replace(self, speed=self.speed * k, duration=self.duration / k, at=self.at / k)
        raise UsageError(f"speed_scale needs a figure-eight, lane-change or straight lead, not {self.profile!r}")


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a formation: its id (a robot id of the structure's registry), its start pose (X, Y, yaw;
    m, m, rad; None: placed at its desired place behind its leader(s)), and either a ``motion`` (a lead
    robot) or the ids it ``follows``: one leader with the desired ``separation`` (m) and ``bearing``
    (rad; the leader's bearing seen from the follower, left positive: ``alpha12`` of docs/methods.md), or two
    leaders with the desired ``distances`` (m) from the follower's control point ``offset`` m ahead of its
    centre (separation-separation control)."""

    id: int
    follows: tuple = ()
    motion: Motion | None = None
    start: tuple | None = None
    separation: float = 1.0
    bearing: float = 0.0
    distances: tuple = ()
    offset: float = 0.15

    @property
    def control(self) -> str:
        """``lead``, ``separation-bearing`` or ``separation-separation``."""
        return "lead" if not self.follows else ("separation-bearing" if len(self.follows) == 1
                                                 else "separation-separation")


@dataclass(frozen=True)
class Formation:
    """A parsed formation file (see the module text); ``base``: the folder relative paths are read from."""

    robots: tuple
    name: str = "formation"
    duration: float = 60.0
    rate: float = 30.0
    seed: int = 0
    structure: str = "default"
    camera: str = "default"
    effects: str = "camera-like"
    supersample: int = 1
    hold_s: float = 1.0
    stop_decel: float = 0.5
    skip_s: float = 3.0
    velocity_window_s: float = 2.0
    modes: tuple = MODES
    base: Path = field(default_factory=Path)

    @property
    def follows(self) -> dict[int, tuple]:
        return {r.id: tuple(r.follows) for r in self.robots}

    @property
    def ids(self) -> list[int]:
        return [r.id for r in self.robots]

    def robot(self, rid: int) -> RobotSpec:
        return next(r for r in self.robots if r.id == rid)

    @property
    def order(self) -> list[int]:
        """Leaders before followers (:func:`fidtrack.vision.formation.graph.order`)."""
        return order(self.follows)

    @property
    def depth(self) -> dict[int, int]:
        return depth(self.follows)

    @property
    def followers(self) -> list[int]:
        return [r for r in self.order if self.robot(r).follows]

    @property
    def steps(self) -> int:
        return int(round(self.duration * self.rate))

    def with_(self, **kw) -> "Formation":
        return replace(self, **kw)

    def start_poses(self) -> dict[int, np.ndarray]:
        """Every robot's pose (X, Y, yaw) at t = 0: the given start, or its desired place behind its leader(s)
        with its leader's heading (leaders placed first)."""
        out: dict[int, np.ndarray] = {}
        for rid in self.order:
            r = self.robot(rid)
            if r.start is not None:
                out[rid] = np.array(r.start, float)
            elif not r.follows:
                out[rid] = np.zeros(3)
            elif len(r.follows) == 1:
                X, Y, yaw = out[r.follows[0]]
                a = yaw + r.bearing  # the leader is at bearing alpha from the follower, both headed yaw
                out[rid] = np.array([X - r.separation * math.cos(a), Y - r.separation * math.sin(a), yaw])
            else:
                out[rid] = _two_leader_start(out[r.follows[0]], out[r.follows[1]], r)
        return out


def _two_leader_start(p1, p2, r: RobotSpec) -> np.ndarray:
    """The pose whose control point is at ``r.distances`` from two leaders, behind them (headed as the
    first leader)."""
    yaw = float(p1[2])
    c1, c2 = np.asarray(p1[:2], float), np.asarray(p2[:2], float)
    d = float(np.linalg.norm(c2 - c1))
    l1, l2 = r.distances
    if d <= 0 or d > l1 + l2 or d < abs(l1 - l2):
        raise UsageError(f"formation: robot {r.id}'s distances {list(r.distances)} to robots {list(r.follows)} "
                         f"(at {d:.3f} m from each other) have no place")
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    h = math.sqrt(max(l1**2 - a**2, 0.0))
    m = c1 + a * (c2 - c1) / d
    n = np.array([-(c2 - c1)[1], (c2 - c1)[0]]) / d
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    P = min((m + h * n, m - h * n), key=lambda q: float(q @ fwd))  # behind the leaders
    c = P - r.offset * fwd
    return np.array([c[0], c[1], yaw])


def shape_robots(shape: dict, lead: Motion, where: str) -> list[RobotSpec]:
    """The robots of a named shape: ``column`` (each follows the one before, straight behind), ``wedge`` (a V:
    robot 0 leads, the left arm 1, 3, 5, ... and the right arm 2, 4, 6, ..., each following the robot ahead on
    its arm at the bearing ``-+bearing_deg``), ``diamond`` (4 robots: 1 and 2 behind 0 on either side, 3
    following 1 and 2 at the distances the shape's geometry gives: separation-separation)."""
    kind = shape.get("kind")
    if kind not in SHAPES:
        raise UsageError(f"{where}: shape.kind must be one of {', '.join(SHAPES)}, got {kind!r}")
    n = int(shape.get("robots", 4 if kind == "diamond" else 5))
    first = int(shape.get("first_id", 0))
    sep = float(shape.get("separation", 1.0))
    b = math.radians(float(shape.get("bearing_deg", 0.0 if kind == "column" else 20.0)))
    if not 2 <= n <= 64:
        raise UsageError(f"{where}: shape.robots must be 2 to 64, got {n}")
    robots = [RobotSpec(first, motion=lead, start=(0.0, 0.0, 0.0))]
    if kind == "column":
        robots += [RobotSpec(first + i, follows=(first + i - 1,), separation=sep) for i in range(1, n)]
    elif kind == "wedge":
        for i in range(1, n):
            ahead = first if i <= 2 else first + i - 2
            # the left arm (odd i) sees its leader ahead-right: negative bearing
            robots.append(RobotSpec(first + i, follows=(ahead,), separation=sep, bearing=-b if i % 2 else b))
    else:
        if n != 4:
            raise UsageError(f"{where}: a diamond has 4 robots, got {n}")
        robots += [RobotSpec(first + 1, follows=(first,), separation=sep, bearing=-b),
                   RobotSpec(first + 2, follows=(first,), separation=sep, bearing=b)]
        # robot 3 behind the middle of 1 and 2, one separation behind them
        lat = sep * math.sin(b)
        off = 0.15
        d = math.hypot(lat, sep - off)
        robots.append(RobotSpec(first + 3, follows=(first + 1, first + 2), distances=(d, d), offset=off))
    return robots


def _num(d: dict, k: str, where: str, default, kind=float):
    if k not in d:
        return default
    v = d[k]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int and not isinstance(v, int)):
        raise UsageError(f"{where}: {k} must be a number, got {v!r}")
    return kind(v)


def parse_motion(d, where: str) -> Motion:
    """A ``motion`` mapping (see the module text) as a :class:`Motion`."""
    from fidtrack.vision.config import check_keys
    from fidtrack.vision.track.scenarios import NAMED

    if not isinstance(d, dict):
        raise UsageError(f"{where}: motion must be a mapping, got {d!r}")
    check_keys(sorted(d), MOTION_KEYS, where, prefix="motion.")
    p = d.get("profile", "straight")
    if p not in PROFILES and p not in NAMED:
        raise UsageError(f"{where}: unknown motion profile {p!r}; known: {', '.join(dict.fromkeys(PROFILES + tuple(NAMED)))}")
    kw = {k: _num(d, k, where, getattr(Motion, k)) for k in ("speed", "radius", "offset", "at", "duration")}
    pieces = ()
    if p == "pieces":
        try:
            pieces = tuple((float(t), float(v), float(w)) for t, v, w in d["pieces"])
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"{where}: a pieces profile needs pieces: [[t, v, w], ...]") from None
        if not pieces:
            raise UsageError(f"{where}: a pieces profile needs pieces: [[t, v, w], ...]")
    m = Motion(profile=p, pieces=pieces, **kw)
    if p in ("figure-eight", "lane-change", "straight") and not (m.speed > 0 or p == "straight"):
        raise UsageError(f"{where}: motion.speed must be > 0")
    if p == "figure-eight" and not m.radius > 0:
        raise UsageError(f"{where}: motion.radius must be > 0")
    if p == "lane-change" and not m.duration > 0:
        raise UsageError(f"{where}: motion.duration must be > 0")
    return m


def parse_robot(d, where: str) -> RobotSpec:
    from fidtrack.vision.config import check_keys

    if not isinstance(d, dict) or "id" not in d:
        raise UsageError(f"{where}: each robot is a mapping with an id, got {d!r}")
    check_keys(sorted(d), ROBOT_KEYS, where)
    rid = d["id"]
    if isinstance(rid, bool) or not isinstance(rid, int) or rid < 0:
        raise UsageError(f"{where}: id must be a non-negative integer, got {rid!r}")
    w = f"{where} (robot {rid})"
    follows = d.get("follows", ())
    follows = (follows,) if isinstance(follows, int) and not isinstance(follows, bool) else tuple(follows or ())
    if any(isinstance(f, bool) or not isinstance(f, int) for f in follows):
        raise UsageError(f"{w}: follows must be a robot id or a list of them, got {d.get('follows')!r}")
    if len(follows) > 2:
        raise UsageError(f"{w}: a robot follows one leader (separation-bearing) or two (separation-separation), "
                         f"not {len(follows)}")
    if len(set(follows)) != len(follows):
        raise UsageError(f"{w}: follows names robot {follows[0]} twice")
    if "motion" in d and follows:
        raise UsageError(f"{w}: a robot has either a motion (a lead robot) or follows, not both")
    if "motion" not in d and not follows:
        raise UsageError(f"{w}: robot {rid} has no leader (follows) and no motion of its own")
    start = d.get("start")
    if start is not None:
        try:
            start = tuple(float(v) for v in start)
        except (TypeError, ValueError):
            start = ()
        if len(start) != 3:
            raise UsageError(f"{w}: start must be [X, Y, yaw] (m, m, rad), got {d['start']!r}")
    kw = {}
    if len(follows) == 1:
        if "distances" in d:
            raise UsageError(f"{w}: distances is for a robot following two leaders")
        kw["separation"] = _num(d, "separation", w, 1.0)
        kw["bearing"] = math.radians(_num(d, "bearing_deg", w, 0.0))
        if not kw["separation"] > 0:
            raise UsageError(f"{w}: separation must be > 0")
    elif len(follows) == 2:
        dist = d.get("distances")
        if not isinstance(dist, list) or len(dist) != 2 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or x <= 0 for x in dist):
            raise UsageError(f"{w}: a robot following two leaders needs distances: [d1, d2] (m, > 0)")
        kw["distances"] = tuple(float(x) for x in dist)
        kw["offset"] = _num(d, "offset", w, 0.15)
    motion = parse_motion(d["motion"], w) if "motion" in d else None
    return RobotSpec(id=rid, follows=follows, motion=motion, start=start, **kw)


def load_formation(path: str | Path) -> Formation:
    """Read and check a formation file (see the module text); bad input raises one-line :class:`UsageError`."""
    from fidtrack.vision.config import read_mapping

    p = Path(path)
    return formation_from_dict(read_mapping(p, "formation file"), p.parent.resolve(), f"formation {p}", p.stem)


def formation_from_dict(d: dict, base: Path, where: str, stem: str = "formation") -> Formation:
    """A formation from the mapping of a formation file (:func:`load_formation`); ``base``: the folder its
    relative paths are read from; ``where`` names it in the messages."""
    from fidtrack.vision.config import check_keys

    check_keys(sorted(d), KEYS, where)
    if ("shape" in d) == ("robots" in d):
        raise UsageError(f"{where}: give either shape (a column, wedge or diamond) or robots (a list), one of them")
    if "shape" in d:
        if not isinstance(d["shape"], dict):
            raise UsageError(f"{where}: shape must be a mapping")
        check_keys(sorted(d["shape"]), SHAPE_KEYS, where, prefix="shape.")
        lead = parse_motion(d.get("lead", {"profile": "straight"}), where)
        if _num(d, "speed_scale", where, 1.0) != 1.0:
            lead = lead.scaled(float(d["speed_scale"]))
        robots = shape_robots(d["shape"], lead, where)
    else:
        if "lead" in d:
            raise UsageError(f"{where}: lead is for a shape; with robots, give the lead robot its motion")
        if not isinstance(d["robots"], list) or not d["robots"]:
            raise UsageError(f"{where}: robots must be a non-empty list")
        robots = [parse_robot(r, f"{where}, robots[{i}]") for i, r in enumerate(d["robots"])]
        k = _num(d, "speed_scale", where, 1.0)
        if k != 1.0:
            robots = [replace(r, motion=r.motion.scaled(k)) if r.motion else r for r in robots]
    ids = [r.id for r in robots]
    seen = set()
    for rid in ids:
        if rid in seen:
            raise UsageError(f"{where}: two robots have the id {rid} (each robot carries its own id)")
        seen.add(rid)
    check_graph({r.id: tuple(r.follows) for r in robots}, where)
    modes = d.get("modes", list(MODES))
    modes = [modes] if isinstance(modes, str) else modes
    if not isinstance(modes, list) or not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
        raise UsageError(f"{where}: modes must be a list of distinct {', '.join(MODES)}, got {d.get('modes')!r}")
    if d.get("effects", "camera-like") not in EFFECTS:
        raise UsageError(f"{where}: effects must be one of {', '.join(EFFECTS)}, got {d['effects']!r}")
    f = Formation(robots=tuple(robots), name=str(d.get("name", stem)), duration=_num(d, "duration", where, 60.0),
                  rate=_num(d, "rate", where, 30.0), seed=_num(d, "seed", where, 0, int),
                  structure=str(d.get("structure", "default")), camera=str(d.get("camera", "default")),
                  effects=str(d.get("effects", "camera-like")), supersample=_num(d, "supersample", where, 1, int),
                  hold_s=_num(d, "hold_s", where, 1.0),
                  stop_decel=_num(d, "stop_decel", where, 0.5), skip_s=_num(d, "skip_s", where, 3.0),
                  velocity_window_s=_num(d, "velocity_window_s", where, 2.0),
                  modes=tuple(modes), base=Path(base))
    if not (f.duration > 0 and f.rate > 0 and f.hold_s > 0 and f.stop_decel > 0 and f.skip_s >= 0
            and f.velocity_window_s >= 0 and f.supersample >= 1):
        raise UsageError(f"{where}: duration, rate, hold_s and stop_decel must be > 0, skip_s and velocity_window_s "
                         ">= 0, supersample >= 1")
    if f.skip_s >= f.duration:
        raise UsageError(f"{where}: skip_s ({f.skip_s:g} s) must be shorter than the duration ({f.duration:g} s)")
    f.start_poses()  # a two-leader follower with no place is refused here
    return f
