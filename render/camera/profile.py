"""Camera profiles: the effects of one real camera, in its own units, read from YAML.

A profile file is a mapping of sections (every key optional; an unknown key is refused by name, exit 2)::

    name: webcam
    seed: 0                      # the effects' noise: frame i draws from (seed, i)
    exposure: {time_s: 0.010, auto: {target: 0.45, delay_frames: 2, rate: 0.6, min_s: 1.0e-4, max_s: 0.030}}
    shutter: {line_delay_s: 30.0e-6}          # 0: global shutter
    motion: {subframe_px: 0.5, max_subframes: 48,
             follower_v: 0.0, follower_w: 0.0, robot_v: 0.0, robot_w: 0.0}
    lighting: {ambient: 0.35, light: 3.0, change: 0.0, change_period_s: 10.0}
    sensor: {white_e_per_s: 6.0e5, full_well_e: 6000, read_noise_e: 6.0, gain_dn_per_e: 0.17,
             black_level_dn: 16, adc_bits: 10, vignetting: 0.35}
    optics: {f_number: 2.0, focus_m: 1.0, pixel_pitch_m: 3.0e-6}
    output: {bayer: true, gamma: 2.2, jpeg_quality: 75, downsample: 1}

The physics of each section is in :mod:`fidtrack.render.camera` (docs/methods.md, "The camera-effects
model"); the shipped profiles are ``assets/cameras/profiles/*.yaml`` (:func:`profile_path`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from fidtrack.vision.errors import UsageError


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise UsageError(msg)


@dataclass(frozen=True)
class AutoExposure:
    """Auto-exposure: the exposure time steered so the frame's mean output level is ``target`` (0-1).

    ``log t_k = log t_(k-1) + rate * log(target / m_(k-1-delay_frames))``, clamped to ``[min_s, max_s]``
    (:class:`fidtrack.render.camera.sensor.ExposureControl`); a single frame of a scene set is metered
    on itself (the converged exposure, no delay)."""

    target: float = 0.45
    delay_frames: int = 2
    rate: float = 0.6
    min_s: float = 1e-4
    max_s: float = 0.030


@dataclass(frozen=True)
class Exposure:
    """``time_s``: the exposure (integration) time of every row, s; ``auto``: :class:`AutoExposure` or None."""

    time_s: float = 0.010
    auto: AutoExposure | None = None


@dataclass(frozen=True)
class Shutter:
    """``line_delay_s``: read-out delay between consecutive rows, s (0: a global shutter)."""

    line_delay_s: float = 0.0


@dataclass(frozen=True)
class Motion:
    """Sub-frame integration of the motion blur and the motion of a static scene set.

    ``subframe_px``: the largest image motion between two sub-frames, px (the count follows the motion:
    :func:`fidtrack.render.camera.motion.subframe_count`); ``max_subframes``: its cap. ``follower_v``,
    ``follower_w``, ``robot_v``, ``robot_w``: constant unicycle velocities (m/s, rad/s) given to a scene
    set's follower and robots during the exposure (the tracker uses the run's own motion instead)."""

    subframe_px: float = 0.5
    max_subframes: int = 48
    follower_v: float = 0.0
    follower_w: float = 0.0
    robot_v: float = 0.0
    robot_w: float = 0.0


@dataclass(frozen=True)
class Lighting:
    """The renderer's lights: ``ambient`` level, ``light`` intensity of the head and key directional
    lights (the renderer's defaults 0.35 and 3.0), a lighting change over a sequence (the scene's radiance
    times ``1 + change * sin(2 pi t / change_period_s)``), more ``lights`` (each a mapping: ``kind``
    directional with ``direction`` [x, y, z], where the light travels in the world frame, or point with
    ``position`` [x, y, z] m; ``intensity``), ``shadows`` (the lights cast shadows: a robot's or a box's
    shadow across the faces), and ``face_roughness`` (1: matte paper; lower: laminated, with specular
    glare)."""

    ambient: float = 0.35
    light: float = 3.0
    change: float = 0.0
    change_period_s: float = 10.0
    lights: tuple = ()
    shadows: bool = False
    face_roughness: float = 1.0


@dataclass(frozen=True)
class Sensor:
    """The pixel, in electrons (docs/methods.md, eq. CE-3..CE-5).

    ``white_e_per_s``: photo-electrons per second a white surface (rendered linear value 1) gives at the
    image centre; ``full_well_e``: saturation, e-; ``read_noise_e``: read noise sigma, e-;
    ``gain_dn_per_e``: conversion gain, DN per e-; ``black_level_dn``: the ADC's offset, DN (removed
    after quantisation, as a camera's black-level subtraction); ``adc_bits``: ADC resolution;
    ``vignetting``: relative fall-off at the image corner, ``V(r) = 1 - vignetting * r^2`` with ``r``
    = 1 at the corner. ``white_e_per_s`` None: no sensor model (the rendered values pass through)."""

    white_e_per_s: float | None = None
    full_well_e: float = 1e9
    read_noise_e: float = 0.0
    gain_dn_per_e: float = 1.0
    black_level_dn: float = 0.0
    adc_bits: int = 10
    vignetting: float = 0.0


@dataclass(frozen=True)
class Optics:
    """The thin lens (eq. CE-6): ``f_number`` N, ``focus_m`` the focus distance, ``pixel_pitch_m`` (with
    K's fx it gives the focal length ``f = fx * pitch``). ``f_number`` None: no defocus."""

    f_number: float | None = None
    focus_m: float = 1.0
    pixel_pitch_m: float = 3e-6


@dataclass(frozen=True)
class Output:
    """What leaves the camera: ``bayer`` (an RGGB mosaic demosaicked by OpenCV's edge-aware method),
    ``gamma`` (output = signal ** (1 / gamma)), ``jpeg_quality`` (1-100, None: none), ``downsample``
    (the sensor has ``downsample`` times the output's rows and columns; area-averaged down)."""

    bayer: bool = False
    gamma: float = 1.0
    jpeg_quality: int | None = None
    downsample: int = 1


_SECTIONS = {"exposure": Exposure, "shutter": Shutter, "motion": Motion, "lighting": Lighting, "sensor": Sensor,
             "optics": Optics, "output": Output}


@dataclass(frozen=True)
class CameraProfile:
    """A camera's effects (see the module's docstring); ``CameraProfile()`` changes nothing but renders the
    frame through the linear-light path."""

    name: str = "profile"
    seed: int = 0
    exposure: Exposure = field(default_factory=Exposure)
    shutter: Shutter = field(default_factory=Shutter)
    motion: Motion = field(default_factory=Motion)
    lighting: Lighting = field(default_factory=Lighting)
    sensor: Sensor = field(default_factory=Sensor)
    optics: Optics = field(default_factory=Optics)
    output: Output = field(default_factory=Output)

    def __post_init__(self):
        e, s, m, o, se, op = self.exposure, self.shutter, self.motion, self.output, self.sensor, self.optics
        _check(e.time_s >= 0 and math.isfinite(e.time_s), f"exposure.time_s must be >= 0 s, got {e.time_s}")
        if e.auto is not None:
            a = e.auto
            _check(0 < a.target < 1, f"exposure.auto.target must be in (0, 1), got {a.target}")
            _check(0 < a.min_s <= a.max_s, f"exposure.auto needs 0 < min_s <= max_s, got {a.min_s}, {a.max_s}")
            _check(a.delay_frames >= 0 and 0 < a.rate <= 1,
                   f"exposure.auto needs delay_frames >= 0 and 0 < rate <= 1, got {a.delay_frames}, {a.rate}")
        _check(s.line_delay_s >= 0, f"shutter.line_delay_s must be >= 0 s, got {s.line_delay_s}")
        _check(m.subframe_px > 0 and m.max_subframes >= 1,
               f"motion needs subframe_px > 0 and max_subframes >= 1, got {m.subframe_px}, {m.max_subframes}")
        if se.white_e_per_s is None:  # no sensor model: a sensor setting given would do nothing, so refuse it
            unused = [k for k, v in asdict(se).items() if k != "white_e_per_s" and v != getattr(Sensor(), k)]
            _check(not unused, f"sensor.{', sensor.'.join(unused)} given without sensor.white_e_per_s (the "
                               "electrons a white pixel collects per second, which turns the sensor model on)")
        else:
            _check(se.white_e_per_s > 0 and se.full_well_e > 0 and se.read_noise_e >= 0 and se.gain_dn_per_e > 0
                   and 1 <= se.adc_bits <= 16 and 0 <= se.vignetting < 1 and se.black_level_dn >= 0,
                   "sensor needs white_e_per_s > 0, full_well_e > 0, read_noise_e >= 0, gain_dn_per_e > 0, "
                   "1 <= adc_bits <= 16, 0 <= vignetting < 1, black_level_dn >= 0")
        if op.f_number is not None:
            _check(op.f_number > 0 and op.focus_m > 0 and op.pixel_pitch_m > 0,
                   "optics needs f_number > 0, focus_m > 0 and pixel_pitch_m > 0")
        _check(o.gamma > 0, f"output.gamma must be > 0, got {o.gamma}")
        _check(o.jpeg_quality is None or 1 <= o.jpeg_quality <= 100,
               f"output.jpeg_quality must be in 1..100, got {o.jpeg_quality}")
        _check(int(o.downsample) == o.downsample and o.downsample >= 1,
               f"output.downsample must be an integer >= 1, got {o.downsample}")

    @property
    def time_domain(self) -> bool:
        """Whether frames need sub-frames (an exposure with motion) or per-row times (a rolling shutter)."""
        return self.shutter.line_delay_s > 0 or self.exposure.time_s > 0

    def to_dict(self) -> dict:
        return asdict(self)

    def with_(self, **sections) -> "CameraProfile":
        """A copy with sections replaced: ``p.with_(shutter={"line_delay_s": 0})`` (dicts update a section)."""
        kw = {}
        for k, v in sections.items():
            cur = getattr(self, k)
            kw[k] = replace(cur, **v) if isinstance(v, dict) else v
        return replace(self, **kw)


def check_keys(keys, known, where: str, prefix: str = "") -> None:
    """:class:`UsageError` naming the first of ``keys`` not in ``known``, with the nearest known key (the
    message of :func:`fidtrack.vision.config.check_keys`, which render may not import)."""
    import difflib

    for k in keys:
        if k not in known:
            close = difflib.get_close_matches(str(k), [str(x) for x in known], n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UsageError(f"{where}: unknown key {prefix}{k!r}{hint}; known keys: {', '.join(map(str, known))}")


def profile_from_dict(d: dict, where: str = "camera profile") -> CameraProfile:
    """A :class:`CameraProfile` from a mapping (unknown keys refused by name, :class:`UsageError`)."""
    check_keys(d, ("name", "seed", *_SECTIONS), where)
    kw = {}
    for sec, cls in _SECTIONS.items():
        v = d.get(sec)
        if v is None:
            continue
        if not isinstance(v, dict):
            raise UsageError(f"{where}: {sec} must be a mapping, got {type(v).__name__}")
        known = [f.name for f in fields(cls)]
        check_keys(v, known, where, prefix=f"{sec}.")
        v = dict(v)
        if sec == "lighting" and v.get("lights") is not None:
            v["lights"] = _lights(v["lights"], where)
        if sec == "exposure" and isinstance(v.get("auto"), dict):
            check_keys(v["auto"], [f.name for f in fields(AutoExposure)], where, prefix="exposure.auto.")
            v["auto"] = AutoExposure(**v["auto"])
        try:
            kw[sec] = cls(**{k: (None if x is None else _num(x, f"{sec}.{k}", where)) for k, x in v.items()})
        except TypeError as e:
            raise UsageError(f"{where}: {sec}: {e}") from None
    return CameraProfile(name=str(d.get("name", "profile")), seed=int(d.get("seed", 0)), **kw)


def _lights(lights, where: str) -> tuple:
    if not isinstance(lights, list):
        raise UsageError(f"{where}: lighting.lights must be a list of lights")
    out = []
    for k, L in enumerate(lights):
        if not isinstance(L, dict):
            raise UsageError(f"{where}: lighting.lights[{k}] must be a mapping")
        kind = L.get("kind", "directional")
        if kind not in ("directional", "point"):
            raise UsageError(f"{where}: lighting.lights[{k}].kind must be directional or point, got {kind!r}")
        need = "direction" if kind == "directional" else "position"
        check_keys(L, ("kind", "intensity", need), where, prefix=f"lighting.lights[{k}].")
        v = L.get(need)
        if not (isinstance(v, list) and len(v) == 3 and all(isinstance(c, (int, float)) for c in v)):
            raise UsageError(f"{where}: lighting.lights[{k}].{need} must be [x, y, z]")
        if not isinstance(L.get("intensity"), (int, float)) or L["intensity"] < 0:
            raise UsageError(f"{where}: lighting.lights[{k}].intensity must be a number >= 0")
        out.append({"kind": kind, "intensity": float(L["intensity"]), need: [float(c) for c in v]})
    return tuple(out)


def _num(x, key: str, where: str):
    if isinstance(x, (bool, AutoExposure, tuple)):
        return x
    if isinstance(x, (int, float)):
        return x
    raise UsageError(f"{where}: {key} must be a number, got {x!r}")




def profile_path(name_or_path: str | Path) -> Path:
    """A shipped profile by name (``webcam``, ``machine-vision``, ``harsh``) or a file's path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    from importlib import resources

    q = Path(str(resources.files("fidtrack.assets") / "cameras" / "profiles" / f"{p.name}.yaml"))
    if not q.exists():
        known = sorted(f.stem for f in q.parent.glob("*.yaml"))
        raise UsageError(f"no camera profile {str(name_or_path)!r}: give a PROFILE.yaml or one of {', '.join(known)}")
    return q


def load_profile(name_or_path: str | Path) -> CameraProfile:
    """Read a profile file (or a shipped profile by name); :class:`UsageError` (exit 2) on a bad file."""
    import yaml

    p = profile_path(name_or_path)
    try:
        d = yaml.safe_load(p.read_text())
    except OSError as e:
        raise UsageError(f"cannot read camera profile {p}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise UsageError(f"camera profile {p} is not valid YAML: {str(e).splitlines()[0]}") from None
    if not isinstance(d, dict):
        raise UsageError(f"camera profile {p} must be a mapping of keys, got {type(d).__name__}")
    return profile_from_dict(d, where=f"camera profile {p}")
