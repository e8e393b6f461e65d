"""Synthetic event-camera scenes with exact ground truth: a rotating camera, a textured static
background at infinity, moving objects, a DVS pixel model, noise and a gyro.

The model (docs/synthetic.md has the full story):

* **Camera.** Pinhole ``K`` (default 240 x 180, fx = fy = 200, principal point at the centre),
  camera frame x right, y down, z forward. Pixel ``(col, row)`` has its centre at integer
  coordinates. The camera only rotates: ``R(t)`` (camera to world, ``R(0) = I``) obeys
  ``dR/dt = R [omega(t)]x`` with ``omega(t)`` in rad/s in the camera frame, per axis
  ``offset + amplitude * sin(2 pi f t + phase)``; it is integrated with a fourth-order Magnus
  step of 1 ms on a fixed grid, so ``R(t)`` does not depend on who asks or in what order.
* **Background.** A seeded procedural log-intensity texture on the sphere of directions (3-D
  value noise: fine octaves plus thresholded blobs with sharp edges), stored as a cube map with
  about one texel per pixel and sampled bilinearly. A pixel sees direction ``R(t) K^-1 x``, so
  rotation moves the texture exactly as a homography does; translation does not exist.
* **Objects.** Discs (ellipses) or rectangles of given size, brightness (log intensity relative
  to the background's mean) and optional own texture, at a given depth (only the drawing order
  depends on it). Their centre follows ``start + v t + A sin(2 pi f t + phase)`` in the
  reference image plane (the image at ``R = I``), folded into a bounce box so that the object's
  edge reflects off walls (image borders or lines). ``anchor="world"`` (default) means that
  path is fixed in the world, so camera rotation moves the object's image as it moves the
  background's; ``anchor="image"`` puts the path in the image itself. Edges are anti-aliased
  over one pixel; compositing is in linear intensity.
* **Events.** The log intensity is rendered at steps small enough that nothing in the image
  moves more than ``max_step_px`` (0.5) per step (the step is derived per 10 ms slice from the
  fastest background flow and object motion). Per pixel, each crossing of ``ref + n C`` between
  two steps gives one event with a linearly interpolated time (floored to integer us), ON
  (p = 1) for brightening. ``C`` varies per pixel and polarity; a refractory period drops
  crossings that come too soon after the last event of the pixel (the reference still moves,
  so the change is lost, as in a real pixel). Background activity: Poisson events at
  ``noise_rate_hz`` per pixel, random polarity, plus a few hot pixels firing at
  ``hot_pixel_rate_hz`` with a fixed polarity each.
* **IMU.** Gyro at ``imu_rate_hz`` in rad/s in the IMU frame:
  ``r_cam_imu.T @ omega(t) + bias + N(0, gyro_noise_rad_s^2)``.

Everything is deterministic by ``seed`` and is generated in 10 ms slices, so memory stays
bounded for any duration and the event stream does not depend on ``chunk_events``.
"""

from __future__ import annotations

__all__ = [
    "SLICE_US", "LABEL_BACKGROUND", "LABEL_NOISE", "ObjectSpec", "SceneConfig", "Box",
    "SyntheticRecording",
]

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE, Camera, Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording

#: Generation slice and orientation block length, in microseconds.
SLICE_US = 10_000
#: Event label of events caused by the background texture.
LABEL_BACKGROUND = -1
#: Event label of noise and hot-pixel events.
LABEL_NOISE = -2

_MAGNUS_STEP_US = 1000.0            # attitude integration step
_GROUP_STEPS = 1000                 # steps per attitude checkpoint (1 s)
_GT_SAMPLE_US = 100                 # ground-truth sampling of object paths
_SQRT3 = math.sqrt(3.0)
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _bad(field_name: str, message: str, value) -> InputError:
    return InputError(f"SceneConfig.{field_name}: {message}, not {value!r}")


def _vec(value, n: int, name: str, owner: str = "SceneConfig") -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except TypeError:
        out = (float(value),) * n
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise InputError(f"{owner}.{name}: must be {n} finite numbers, not {value!r}")
    return out


# ------------------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class ObjectSpec:
    """One moving object.

    - ``shape``: ``"disc"`` (an ellipse of diameters ``size_px``) or ``"rect"``.
    - ``size_px``: (width, height) in pixels.
    - ``start_px``: centre (x = column, y = row) at t = 0 in the reference image plane.
    - ``velocity_pxps``: (vx, vy) in px/s in that plane.
    - ``wobble_amp_px``, ``wobble_hz``, ``wobble_phase_rad``: a sinusoid added to the straight
      path (a curved path); amplitude 0 disables it.
    - ``bounce``: ``None`` (no walls), ``"frame"`` (the image borders) or walls
      ``(x_min, y_min, x_max, y_max)`` in the reference plane (``+-inf`` for an open side): the
      object's edge reflects off them, i.e. its centre folds into
      ``[x_min + w/2, x_max - w/2]`` (and the same in y).
    - ``log_intensity``: brightness relative to the background's mean log intensity (> 0 is
      brighter); ``texture_contrast``: amplitude of the object's own texture (0 = solid).
    - ``depth_m``: distance; nearer objects are drawn over farther ones.
    - ``anchor``: ``"world"`` (the path is fixed in the world: the image moves with camera
      rotation too) or ``"image"`` (the path is in the image itself).
    """

    shape: str = "disc"
    size_px: tuple[float, float] = (24.0, 24.0)
    start_px: tuple[float, float] = (60.0, 90.0)
    velocity_pxps: tuple[float, float] = (100.0, 0.0)
    wobble_amp_px: tuple[float, float] = (0.0, 0.0)
    wobble_hz: float = 0.0
    wobble_phase_rad: float = 0.0
    bounce: str | tuple[float, float, float, float] | None = None
    log_intensity: float = 1.0
    texture_contrast: float = 0.0
    depth_m: float = 2.0
    anchor: str = "world"

    def __post_init__(self):
        own = "ObjectSpec"
        if self.shape not in ("disc", "rect"):
            raise InputError(f"{own}.shape: must be 'disc' or 'rect', not {self.shape!r}")
        size = _vec(self.size_px, 2, "size_px", own)
        if min(size) <= 0:
            raise InputError(f"{own}.size_px: must be positive, not {self.size_px!r}")
        object.__setattr__(self, "size_px", size)
        for name in ("start_px", "velocity_pxps", "wobble_amp_px"):
            object.__setattr__(self, name, _vec(getattr(self, name), 2, name, own))
        for name in ("wobble_hz", "wobble_phase_rad", "log_intensity", "texture_contrast",
                     "depth_m"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise InputError(f"{own}.{name}: must be a finite number, not {v!r}")
            object.__setattr__(self, name, v)
        if self.wobble_hz < 0 or self.texture_contrast < 0 or self.depth_m <= 0:
            raise InputError(f"{own}: wobble_hz and texture_contrast must be >= 0 and depth_m "
                             f"> 0, not {self.wobble_hz!r}, {self.texture_contrast!r}, "
                             f"{self.depth_m!r}")
        if self.anchor not in ("world", "image"):
            raise InputError(f"{own}.anchor: must be 'world' or 'image', not {self.anchor!r}")
        if self.bounce is not None and self.bounce != "frame":
            try:
                walls = tuple(float(v) for v in self.bounce)
            except (TypeError, ValueError):
                walls = ()
            if len(walls) != 4 or any(math.isnan(v) for v in walls):
                raise InputError(f"{own}.bounce: must be None, 'frame' or (x_min, y_min, x_max, "
                                 f"y_max), not {self.bounce!r}")
            object.__setattr__(self, "bounce", walls)


@dataclass(frozen=True)
class SceneConfig:
    """A synthetic scene. Units: seconds, pixels, deg/s for rotation rates, rad/s for the gyro.

    Camera: ``width`` x ``height``, ``fx``, ``fy``, ``cx``/``cy`` (None = the frame centre,
    ``(width - 1) / 2``). Rotation per camera axis (x right, y down, z forward):
    ``omega_offset_dps + omega_amp_dps * sin(2 pi omega_freq_hz t + omega_phase_rad)``.
    Background: ``texture_contrast`` scales its log-intensity texture (0 = uniform grey: no
    background events even when rotating). Sensor: ``contrast`` C (log units) with per-pixel
    relative spread ``contrast_sigma``, ``refractory_us``, ``noise_rate_hz`` per pixel,
    ``hot_pixels`` pixels at ``hot_pixel_rate_hz``. IMU: ``imu_rate_hz``, ``gyro_noise_rad_s``
    (standard deviation per sample), ``gyro_bias_rad_s`` (IMU frame), ``r_cam_imu`` (3 x 3,
    ``omega_cam = r_cam_imu @ omega_imu``). ``max_step_px``: the largest image motion between
    two rendered frames.
    """

    name: str = "synthetic"
    seed: int = 0
    duration_s: float = 1.0
    width: int = 240
    height: int = 180
    fx: float = 200.0
    fy: float = 200.0
    cx: float | None = None
    cy: float | None = None
    omega_amp_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_freq_hz: tuple[float, float, float] = (1.3, 1.7, 0.9)
    omega_phase_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_offset_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    texture_contrast: float = 1.0
    objects: tuple[ObjectSpec, ...] = ()
    contrast: float = 0.25
    contrast_sigma: float = 0.03
    refractory_us: float = 100.0
    noise_rate_hz: float = 0.1
    hot_pixels: int = 3
    hot_pixel_rate_hz: float = 300.0
    imu_rate_hz: float = 1000.0
    gyro_noise_rad_s: float = 0.003
    gyro_bias_rad_s: tuple[float, float, float] = (0.008, -0.005, 0.003)
    r_cam_imu: tuple[tuple[float, float, float], ...] = _IDENTITY
    max_step_px: float = 0.5

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        for name in ("seed", "width", "height", "hot_pixels"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise _bad(name, "must be an integer", v)
            set_(name, int(v))
        if self.seed < 0:
            raise _bad("seed", "must be >= 0", self.seed)
        if self.width < 8 or self.height < 8 or self.width > 4096 or self.height > 4096:
            raise _bad("width", "frame must be 8 to 4096 pixels a side",
                       (self.width, self.height))
        if self.hot_pixels < 0 or self.hot_pixels > self.width * self.height:
            raise _bad("hot_pixels", "must be between 0 and the pixel count", self.hot_pixels)
        positive = ("duration_s", "fx", "fy", "contrast", "imu_rate_hz", "max_step_px")
        non_negative = ("texture_contrast", "contrast_sigma", "refractory_us", "noise_rate_hz",
                        "hot_pixel_rate_hz", "gyro_noise_rad_s")
        for name in positive + non_negative:
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise _bad(name, "must be a number", v) from None
            if not math.isfinite(v) or (v <= 0 if name in positive else v < 0):
                raise _bad(name, "must be > 0" if name in positive else "must be >= 0", v)
            set_(name, v)
        if self.contrast_sigma > 0.5:
            raise _bad("contrast_sigma", "must be <= 0.5", self.contrast_sigma)
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if v is None:
                v = ((self.width if name == "cx" else self.height) - 1) / 2.0
            set_(name, float(v))
        for name in ("omega_amp_dps", "omega_freq_hz", "omega_phase_rad", "omega_offset_dps",
                     "gyro_bias_rad_s"):
            set_(name, _vec(getattr(self, name), 3, name))
        if min(self.omega_freq_hz) < 0:
            raise _bad("omega_freq_hz", "must be >= 0", self.omega_freq_hz)
        try:
            r = np.asarray(self.r_cam_imu, dtype=np.float64)
        except (TypeError, ValueError):
            raise _bad("r_cam_imu", "must be a 3x3 rotation", self.r_cam_imu) from None
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) \
                or np.linalg.det(r) < 0:
            raise _bad("r_cam_imu", "must be a 3x3 rotation", self.r_cam_imu)
        set_("r_cam_imu", tuple(tuple(float(v) for v in row) for row in r))
        objs = tuple(self.objects)
        for i, o in enumerate(objs):
            if not isinstance(o, ObjectSpec):
                raise _bad(f"objects[{i}]", "must be an ObjectSpec", o)
        set_("objects", objs)
        set_("name", str(self.name))

    @property
    def duration_us(self) -> int:
        return int(round(self.duration_s * 1e6))

    def omega(self, t_s) -> np.ndarray:
        """Camera angular velocity in rad/s, camera frame, at times ``t_s`` (seconds):
        shape ``t_s.shape + (3,)``."""
        t = np.asarray(t_s, dtype=np.float64)[..., None]
        amp = np.radians(self.omega_amp_dps)
        off = np.radians(self.omega_offset_dps)
        return off + amp * np.sin(2 * np.pi * np.asarray(self.omega_freq_hz) * t
                                  + np.asarray(self.omega_phase_rad))

    @property
    def rotates(self) -> bool:
        return any(self.omega_amp_dps) or any(self.omega_offset_dps)

    def replace(self, **changes) -> "SceneConfig":
        """A copy with ``changes`` (field names are checked; a principal point at the frame
        centre moves with a new frame size, unlike ``dataclasses.replace``)."""
        names = {f.name for f in fields(self)}
        for k in changes:
            if k not in names:
                raise InputError(f"SceneConfig has no field {k!r}")
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        # A principal point that was the frame centre follows a change of frame size.
        for size, centre in (("width", "cx"), ("height", "cy")):
            if size in changes and centre not in changes \
                    and kw[centre] == (kw[size] - 1) / 2.0:
                kw[centre] = None
        kw.update(changes)
        return SceneConfig(**kw)


@dataclass(frozen=True)
class Box:
    """Ground truth of one object in one window: inclusive pixel bounds (rows, columns) of the
    union of the object's image over the window, clipped to the frame; ``object_id`` is the
    index in ``SceneConfig.objects``; ``moving`` is true when the object moves at least 0.5 px
    against the static background (in the reference plane) during the window."""

    row_min: int
    col_min: int
    row_max: int
    col_max: int
    object_id: int
    moving: bool = True

    @property
    def centre(self) -> tuple[int, int]:
        """(row, col), ``min + (max - min) // 2`` as the clustering stage computes it."""
        return (self.row_min + (self.row_max - self.row_min) // 2,
                self.col_min + (self.col_max - self.col_min) // 2)

    def contains(self, row, col) -> np.ndarray:
        """Element-wise: is (row, col) inside the box."""
        row = np.asarray(row)
        col = np.asarray(col)
        return ((row >= self.row_min) & (row <= self.row_max)
                & (col >= self.col_min) & (col <= self.col_max))


# ------------------------------------------------------------------------------------------------
# Rotations


def _exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vectors (..., 3) to matrices (..., 3, 3)."""
    phi = np.asarray(phi, dtype=np.float64)
    th2 = np.sum(phi * phi, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros(phi.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -phi[..., 2], phi[..., 1]
    k[..., 1, 0], k[..., 1, 2] = phi[..., 2], -phi[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -phi[..., 1], phi[..., 0]
    return np.eye(3) + a * k + b * (k @ k)


class _Attitude:
    """R(t), camera to world, for ``dR/dt = R [omega]x`` with R(0) = I.

    Fourth-order Magnus (two Gauss points) on a fixed 1 ms grid; checkpoints every second
    (re-orthonormalised); a time between grid points is reached with one more Magnus step
    from the grid point before it. Results depend only on t.
    """

    def __init__(self, omega_fn):
        self._omega = omega_fn
        self._starts = [np.eye(3)]
        self._cache: dict[int, np.ndarray] = {}

    def _magnus(self, ta_us: np.ndarray, tb_us: np.ndarray) -> np.ndarray:
        h = (tb_us - ta_us) * 1e-6
        ta = ta_us * 1e-6
        w1 = self._omega(ta + (0.5 - _SQRT3 / 6) * h)
        w2 = self._omega(ta + (0.5 + _SQRT3 / 6) * h)
        h = h[..., None]
        phi = 0.5 * h * (w1 + w2) + (_SQRT3 / 12) * h * h * np.cross(w1, w2)
        return _exp_so3(phi)

    def _grid(self, g: int) -> np.ndarray:
        grid = self._cache.get(g)
        if grid is not None:
            return grid
        while len(self._starts) <= g:
            k = len(self._starts) - 1
            end = self._build(k, self._starts[k])[-1]
            u, _, vt = np.linalg.svd(end)
            self._starts.append(u @ vt)
        grid = self._build(g, self._starts[g])
        if len(self._cache) >= 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[g] = grid
        return grid

    def _build(self, g: int, start: np.ndarray) -> np.ndarray:
        base = g * _GROUP_STEPS * _MAGNUS_STEP_US
        tj = base + _MAGNUS_STEP_US * np.arange(_GROUP_STEPS + 1, dtype=np.float64)
        steps = self._magnus(tj[:-1], tj[1:])
        # Inclusive prefix product (Hillis-Steele): steps[i] <- steps[0] @ ... @ steps[i].
        shift = 1
        while shift < len(steps):
            steps[shift:] = steps[:-shift] @ steps[shift:]
            shift *= 2
        out = np.empty((_GROUP_STEPS + 1, 3, 3))
        out[0] = start
        out[1:] = start @ steps
        return out

    def at(self, t_us) -> np.ndarray:
        """R at times ``t_us`` (float microseconds >= 0): shape ``(n, 3, 3)``."""
        t = np.atleast_1d(np.asarray(t_us, dtype=np.float64))
        out = np.empty(t.shape + (3, 3))
        span = _GROUP_STEPS * _MAGNUS_STEP_US
        g = np.floor(np.maximum(t, 0.0) / span).astype(np.int64)
        for gi in np.unique(g):
            sel = g == gi
            ts = np.maximum(t[sel], 0.0)
            j = np.clip(np.floor((ts - gi * span) / _MAGNUS_STEP_US).astype(np.int64),
                        0, _GROUP_STEPS - 1)
            tj = gi * span + j * _MAGNUS_STEP_US
            out[sel] = self._grid(int(gi))[j] @ self._magnus(tj, ts)
        return out


# ------------------------------------------------------------------------------------------------
# Procedural texture


_HASH_MUL = (np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F))


def _mix(h: np.ndarray) -> np.ndarray:
    """A 32-bit integer finaliser (xorshift-multiply), in place; returns ``h``."""
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x7FEB352D)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x846CA68B)
    h ^= h >> np.uint32(16)
    return h


def _value_noise(p: np.ndarray, spacing: float, salt: int) -> np.ndarray:
    """Smooth value noise (float32) at points ``p`` (n, 2 or 3) with lattice ``spacing``:
    values in [-1, 1], C1-continuous (smoothstep interpolation of lattice values hashed from
    the integer lattice coordinates and ``salt``)."""
    q = np.asarray(p, dtype=np.float64) / spacing + 65536.0
    i = np.floor(q)
    f = (q - i).astype(np.float32)
    w = f * f * (np.float32(3.0) - np.float32(2.0) * f)
    i = i.astype(np.int64).astype(np.uint32)
    dim = q.shape[1]
    # Per axis, the hashed lattice term of the lower and upper corner.
    terms = [(i[:, a] * _HASH_MUL[a], (i[:, a] + np.uint32(1)) * _HASH_MUL[a])
             for a in range(dim)]
    salt32 = np.uint32(salt & 0xFFFFFFFF)
    scale = np.float32(2.0 / 4294967296.0)

    def corner_value(bits):
        h = terms[0][bits[0]] ^ salt32
        for a in range(1, dim):
            h = h ^ terms[a][bits[a]]
        return _mix(h).astype(np.float32) * scale - np.float32(1.0)

    def lerp_axis(a, bits):                  # interpolate axes a..dim-1, lower bits fixed
        if a == dim:
            return corner_value(bits)
        lo = lerp_axis(a + 1, bits + (0,))
        hi = lerp_axis(a + 1, bits + (1,))
        return lo + w[:, a] * (hi - lo)

    return lerp_axis(0, ())


class _Background:
    """The background's log intensity as a function of world direction: a cube map of
    ``n x n`` texels a face (about one texel per pixel at the face centre), faces made on first
    use from a 3-D procedural function, so faces meet without seams."""

    def __init__(self, seed: int, focal: float, contrast: float):
        self.n = int(min(4096, max(64, math.ceil(2.0 * focal))))
        self._px = 1.0 / focal           # one pixel, in tangent units
        self._contrast = contrast
        self._seed = seed
        self._tex = np.zeros((6, self.n, self.n), dtype=np.float32)
        self._ready = np.zeros(6, dtype=bool)
        self._flat = self._tex.reshape(-1)

    def _face_dirs(self, face: int) -> np.ndarray:
        g = np.linspace(-1.0, 1.0, self.n)
        v, u = np.meshgrid(g, g, indexing="ij")
        axis, sign = divmod(face, 2)
        d = np.empty((self.n * self.n, 3))
        others = [a for a in range(3) if a != axis]
        d[:, axis] = -1.0 if sign else 1.0
        d[:, others[0]] = u.ravel()
        d[:, others[1]] = v.ravel()
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def _make_face(self, face: int) -> None:
        d = self._face_dirs(face)
        px, s = self._px, self._seed * 16
        fine = (_value_noise(d, 2.5 * px, s + 1) + 0.7 * _value_noise(d, 6 * px, s + 2)
                + 0.4 * _value_noise(d, 14 * px, s + 3))
        blob = _value_noise(d, 28 * px, s + 4) + 0.6 * _value_noise(d, 12 * px, s + 5)
        # Value noise at spacing S px changes by about 1/S per px: edges about 1.5 px wide.
        regions = np.tanh(blob * np.float32(1.0 / 0.06))
        shade = _value_noise(d, 120 * px, s + 6)
        log_i = self._contrast * (0.25 * fine + 0.5 * regions + 0.3 * shade)
        self._tex[face] = log_i.reshape(self.n, self.n).astype(np.float32)
        self._ready[face] = True

    def _face_of(self, d: np.ndarray):
        dx, dy, dz = d
        ax, ay, az = np.abs(d)
        isx = (ax >= ay) & (ax >= az)
        isz = ~isx & (az > ay)
        isy = ~isx & ~isz
        major = np.where(isx, dx, np.where(isy, dy, dz))
        face = np.where(isx, 0, np.where(isy, 2, 4)).astype(np.int32) + (major < 0)
        return face, major, isx, isz

    def sample(self, d: np.ndarray, corners=None) -> np.ndarray:
        """Log intensity (float32) along directions ``d`` (3, P) float32, bilinear in the cube
        map. ``corners``: indices of the four corner pixels when ``d`` are the rays of a pinhole
        image; a face's region in such an image is convex, so when all four corners see one
        face, every pixel does (the fast path)."""
        n = self.n
        if corners is not None:
            face_c = self._face_of(d[:, corners])[0]
            single = bool((face_c == face_c[0]).all())
        else:
            single = False
        if single:
            f = int(face_c[0])
            axis, neg = divmod(f, 2)
            others = [a for a in range(3) if a != axis]
            if not self._ready[f]:
                self._make_face(f)
            scale = np.float32(0.5 * (n - 1)) / np.abs(d[axis])
            half = np.float32(0.5 * (n - 1))
            fu = d[others[0]] * scale + half
            fv = d[others[1]] * scale + half
            base0 = f * (n * n)
        else:
            face, major, isx, isz = self._face_of(d)
            if not self._ready.all():
                for f in np.flatnonzero((np.bincount(face, minlength=6) > 0) & ~self._ready):
                    self._make_face(int(f))
            scale = np.float32(0.5 * (n - 1)) / np.abs(major)
            half = np.float32(0.5 * (n - 1))
            fu = np.where(isx, d[1], d[0]) * scale + half
            fv = np.where(isz, d[1], d[2]) * scale + half
            base0 = face * (n * n)
        iu = np.minimum(fu.astype(np.int32), n - 2)
        iv = np.minimum(fv.astype(np.int32), n - 2)
        wu = fu - iu.astype(np.float32)
        wv = fv - iv.astype(np.float32)
        base = iv * n + iu + base0
        flat = self._flat
        t00 = np.take(flat, base)
        t01 = np.take(flat, base + 1)
        t10 = np.take(flat, base + n)
        t11 = np.take(flat, base + (n + 1))
        top = t00 + wu * (t01 - t00)
        bot = t10 + wu * (t11 - t10)
        return top + wv * (bot - top)


# ------------------------------------------------------------------------------------------------
# Objects


def _fold(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Reflect ``x`` off walls at ``lo`` and ``hi`` (either may be infinite)."""
    if math.isfinite(lo) and math.isfinite(hi):
        if hi <= lo:
            return np.full_like(x, 0.5 * (lo + hi))
        span = hi - lo
        y = np.mod(x - lo, 2 * span)
        return lo + np.where(y <= span, y, 2 * span - y)
    if math.isfinite(lo):
        return lo + np.abs(x - lo)
    if math.isfinite(hi):
        return hi - np.abs(hi - x)
    return x


class _Object:
    """Geometry of one ObjectSpec in a scene: centre paths and rasterisation."""

    def __init__(self, spec: ObjectSpec, index: int, cfg: SceneConfig):
        self.spec = spec
        self.index = index
        self.hw, self.hh = spec.size_px[0] / 2.0, spec.size_px[1] / 2.0
        if spec.bounce is None:
            walls = (-math.inf, -math.inf, math.inf, math.inf)
        elif spec.bounce == "frame":
            walls = (-0.5, -0.5, cfg.width - 0.5, cfg.height - 0.5)
        else:
            walls = spec.bounce
        self._walls = (walls[0] + self.hw, walls[1] + self.hh,
                       walls[2] - self.hw, walls[3] - self.hh)
        self._salt = cfg.seed * 16 + 1000 + index
        self.moves = bool(any(spec.velocity_pxps) or (any(spec.wobble_amp_px)
                                                      and spec.wobble_hz > 0))

    def path(self, t_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre in the object's own plane (reference plane or image) at ``t_us``."""
        s = self.spec
        t = np.asarray(t_us, dtype=np.float64) * 1e-6
        wob = np.sin(2 * np.pi * s.wobble_hz * t + s.wobble_phase_rad)
        x = s.start_px[0] + s.velocity_pxps[0] * t + s.wobble_amp_px[0] * wob
        y = s.start_px[1] + s.velocity_pxps[1] * t + s.wobble_amp_px[1] * wob
        w = self._walls
        return _fold(x, w[0], w[2]), _fold(y, w[1], w[3])

    def render(self, log_i: np.ndarray, labels: np.ndarray, cx: float, cy: float) -> None:
        """Composite the object with centre (cx, cy) (pixels) over ``log_i`` (H, W) in place;
        write its index into ``labels`` where it covers a pixel at all."""
        h, w = log_i.shape
        r0 = max(0, int(math.floor(cy - self.hh - 1)))
        r1 = min(h, int(math.ceil(cy + self.hh + 2)))
        c0 = max(0, int(math.floor(cx - self.hw - 1)))
        c1 = min(w, int(math.ceil(cx + self.hw + 2)))
        if r0 >= r1 or c0 >= c1:
            return
        dy = np.arange(r0, r1, dtype=np.float64)[:, None] - cy
        dx = np.arange(c0, c1, dtype=np.float64)[None, :] - cx
        if self.spec.shape == "disc":
            rho = np.sqrt((dx / self.hw) ** 2 + (dy / self.hh) ** 2)
            alpha = np.clip((1.0 - rho) * min(self.hw, self.hh) + 0.5, 0.0, 1.0)
        else:
            alpha = (np.clip(self.hw - np.abs(dx) + 0.5, 0.0, 1.0)
                     * np.clip(self.hh - np.abs(dy) + 0.5, 0.0, 1.0))
        cover = alpha > 0
        if not cover.any():
            return
        obj = np.full(alpha.shape, self.spec.log_intensity)
        if self.spec.texture_contrast > 0:
            pts = np.stack(np.broadcast_arrays(dx, dy), axis=-1).reshape(-1, 2)
            tex = _value_noise(pts, 4.0, self._salt) + 0.5 * _value_noise(pts, 9.0, self._salt + 7)
            obj = obj + self.spec.texture_contrast * tex.reshape(alpha.shape)
        region = log_i[r0:r1, c0:c1]
        mixed = np.log((1.0 - alpha) * np.exp(region) + alpha * np.exp(obj))
        log_i[r0:r1, c0:c1] = np.where(cover, mixed, region)
        labels[r0:r1, c0:c1][cover] = self.index


# ------------------------------------------------------------------------------------------------
# The recording


class SyntheticRecording(Recording):
    """A synthetic scene behind the :class:`Recording` interface.

    ``chunks()`` streams the events (EVENT_DTYPE, ``t`` integer us from 0, non-decreasing,
    0 <= t <= duration_us, x < width, y < height, p = 1 for ON); ``origin`` is the 0-based
    event index. ``labelled_chunks()`` adds, per event, the index of the object that caused it,
    :data:`LABEL_BACKGROUND` or :data:`LABEL_NOISE`. ``imu()``, ``camera()``, ``true_omega()``
    and ``ground_truth()`` give the gyro, the camera model, the exact angular velocity and the
    per-window object boxes.
    """

    format = "synthetic"
    origin_kind = "event"

    def __init__(self, config: SceneConfig):
        if not isinstance(config, SceneConfig):
            raise TypeError(f"config must be a SceneConfig, not {config!r}")
        super().__init__(Path(f"synthetic:{config.name}"))
        self.config = config
        self.width = config.width
        self.height = config.height
        self._attitude = _Attitude(config.omega)
        self._objects = [_Object(o, i, config) for i, o in enumerate(config.objects)]
        self._draw_order = sorted(self._objects, key=lambda o: (-o.spec.depth_m, o.index))
        w, h = config.width, config.height
        self._corners = np.array([0, w - 1, (h - 1) * w, h * w - 1])
        self._first_event_us: int | None = None
        self._imu: Imu | None = None

    # ---- interface --------------------------------------------------------------------------

    @property
    def duration_us(self) -> int:
        return self.config.duration_us

    def where(self, origin: int) -> str:
        return f"{self.path}:event {int(origin)}"

    def camera(self) -> Camera:
        c = self.config
        return Camera(c.width, c.height, c.fx, c.fy, c.cx, c.cy, None, np.array(c.r_cam_imu))

    def true_omega(self, t_us) -> np.ndarray:
        """Exact camera angular velocity in rad/s, camera frame, at ``t_us`` (microseconds):
        shape ``(3,)`` for a scalar, ``(n, 3)`` for an array."""
        return self.config.omega(np.asarray(t_us, dtype=np.float64) * 1e-6)

    def rotation(self, t_us) -> np.ndarray:
        """Camera-to-world rotation R(t) (R(0) = I) at ``t_us``: shape ``(n, 3, 3)``."""
        return self._attitude.at(t_us)

    def imu(self) -> Imu:
        """Gyro samples at ``imu_rate_hz`` from t = 0 to the end of the scene, rad/s, IMU frame:
        ``r_cam_imu.T @ omega_cam + bias + white noise`` (seeded)."""
        if self._imu is None:
            c = self.config
            period = 1e6 / c.imu_rate_hz
            n = int(math.floor(c.duration_us / period)) + 1
            t = np.round(np.arange(n) * period).astype(np.int64)
            r = np.array(c.r_cam_imu)
            rng = np.random.default_rng([c.seed, 3])
            gyro = (self.true_omega(t) @ r + np.asarray(c.gyro_bias_rad_s)
                    + rng.normal(0.0, c.gyro_noise_rad_s, (n, 3)))
            self._imu = Imu(t, gyro)
        return self._imu

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        for chunk, _ in self.labelled_chunks(chunk_events):
            yield chunk

    def labelled_chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS
                        ) -> Iterator[tuple[EventChunk, np.ndarray]]:
        """As :meth:`chunks`, with an int16 label per event (object index, or
        LABEL_BACKGROUND / LABEL_NOISE)."""
        if int(chunk_events) <= 0:
            raise InputError.option("chunk_events", f"must be positive, not {chunk_events!r}")
        chunk_events = int(chunk_events)
        pend_ev: list[np.ndarray] = []
        pend_lab: list[np.ndarray] = []
        pending = 0
        emitted = 0
        for ev, lab in self._slices():
            if len(ev) == 0:
                continue
            pend_ev.append(ev)
            pend_lab.append(lab)
            pending += len(ev)
            if pending < chunk_events:
                continue
            all_ev = np.concatenate(pend_ev)
            all_lab = np.concatenate(pend_lab)
            start = 0
            while pending - start >= chunk_events:
                stop = start + chunk_events
                yield (EventChunk(all_ev[start:stop],
                                  np.arange(emitted, emitted + chunk_events, dtype=np.int64)),
                       all_lab[start:stop])
                emitted += chunk_events
                start = stop
            pend_ev, pend_lab = [all_ev[start:]], [all_lab[start:]]
            pending -= start
        if pending:
            all_ev = np.concatenate(pend_ev)
            yield (EventChunk(all_ev, np.arange(emitted, emitted + pending, dtype=np.int64)),
                   np.concatenate(pend_lab))

    def events(self) -> np.ndarray:
        """All events at once (for small scenes and tests)."""
        parts = [c.events for c in self.chunks()]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)

    def first_event_us(self) -> int:
        """Timestamp of the first event (0 for a scene without events): the windowing layer's
        default ``t_origin``."""
        if self._first_event_us is None:
            self._first_event_us = 0
            for ev, _ in self._slices():
                if len(ev):
                    self._first_event_us = int(ev["t"][0])
                    break
        return self._first_event_us

    # ---- geometry ----------------------------------------------------------------------------

    def _project(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame directions (..., 3) to pixel (x, y) and a visibility flag (z > 0)."""
        z = d[..., 2]
        ok = z > 1e-6
        zs = np.where(ok, z, 1.0)
        x = self.config.fx * d[..., 0] / zs + self.config.cx
        y = self.config.fy * d[..., 1] / zs + self.config.cy
        return x, y, ok

    def _rays(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return np.stack([(x - self.config.cx) / self.config.fx,
                         (y - self.config.cy) / self.config.fy, np.ones_like(x)], axis=-1)

    def _object_image(self, obj: _Object, t_us: np.ndarray, rots: np.ndarray | None):
        """Image centre (x, y, visible) of ``obj`` at times ``t_us`` (rots = R(t), (n, 3, 3))."""
        px, py = obj.path(t_us)
        if obj.spec.anchor == "image" or rots is None:
            return px, py, np.ones(px.shape, dtype=bool)
        d_cam = np.einsum("nji,nj->ni", rots, self._rays(px, py))   # R^T d_world
        return self._project(d_cam)

    def _object_start_frame(self, obj: _Object, t_us: np.ndarray, rots: np.ndarray,
                            start_rots: np.ndarray):
        """Centre (x, y, visible) of ``obj`` at ``t_us`` seen from the attitudes
        ``start_rots`` (R at the windows' reference times, per sample) instead of R(t)."""
        px, py = obj.path(t_us)
        d = self._rays(px, py)
        if obj.spec.anchor == "image":
            d = np.einsum("nij,nj->ni", rots, d)                     # R(t) d: world direction
        return self._project(np.einsum("nji,nj->ni", start_rots, d))

    def _object_reference(self, obj: _Object, t_us: np.ndarray, rots: np.ndarray | None):
        """Centre in the reference (world) plane at ``t_us``."""
        px, py = obj.path(t_us)
        if obj.spec.anchor == "world" or rots is None:
            return px, py
        d_world = np.einsum("nij,nj->ni", rots, self._rays(px, py))
        x, y, _ = self._project(d_world)
        return x, y

    def _max_speed(self, s0: float, s1: float) -> float:
        """An upper estimate of the fastest image motion (px/s) during [s0, s1] us."""
        c = self.config
        speed = 0.0
        if c.rotates and c.texture_contrast > 0:
            ts = np.linspace(s0, s1, 11)
            w = self.true_omega(ts)                                     # (n, 3)
            xs = np.array([0.0, c.width / 2.0, c.width - 1.0])
            ys = np.array([0.0, c.height / 2.0, c.height - 1.0])
            gx, gy = np.meshgrid(xs, ys)
            d = self._rays(gx.ravel(), gy.ravel())                      # (9, 3)
            dd = -np.cross(w[:, None, :], d[None, :, :])                # d' = -omega x d
            vx = c.fx * (dd[..., 0] - d[None, :, 0] * dd[..., 2])
            vy = c.fy * (dd[..., 1] - d[None, :, 1] * dd[..., 2])
            speed = float(np.sqrt(vx * vx + vy * vy).max()) * 1.1
        if self._objects:
            ts = np.linspace(s0, s1, 41)
            rots = self._attitude.at(ts) if c.rotates else None
            for obj in self._objects:
                if not obj.moves and (rots is None or obj.spec.anchor == "image"):
                    continue
                x, y, vis = self._object_image(obj, ts, rots)
                # only where the object is in front of the camera and near the frame: a centre
                # behind the camera or at the horizon projects to huge, meaningless speeds
                r = max(c.width, c.height) + max(obj.spec.size_px)
                near = (vis & np.isfinite(x) & np.isfinite(y) & (x > -r) & (x < c.width + r)
                        & (y > -r) & (y < c.height + r))
                pair = near[1:] & near[:-1]
                if np.any(pair):
                    v = np.hypot(np.diff(x), np.diff(y))[pair] / ((ts[1] - ts[0]) * 1e-6)
                    speed = max(speed, float(v.max()) * 1.1)
        return speed

    # ---- rendering and events ----------------------------------------------------------------

    def _render(self, bg: _Background, rays: np.ndarray, t_us: float, rot: np.ndarray,
                still: np.ndarray | None):
        """Log intensity (H, W) float64 and the object label map (H, W) int16 at ``t_us``;
        ``still`` is the background frame when the camera does not rotate."""
        c = self.config
        if still is not None:
            log_i = still.copy()
        elif c.texture_contrast > 0:
            log_i = bg.sample(rot.astype(np.float32) @ rays, self._corners)
            log_i = log_i.reshape(c.height, c.width).astype(np.float64)
        else:
            log_i = np.zeros((c.height, c.width))
        labels = np.full((c.height, c.width), LABEL_BACKGROUND, dtype=np.int16)
        if self._draw_order:
            ta = np.array([t_us])
            for obj in self._draw_order:
                x, y, ok = self._object_image(obj, ta, rot[None] if c.rotates else None)
                if ok[0]:
                    obj.render(log_i, labels, float(x[0]), float(y[0]))
        return log_i, labels

    def _slices(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Per 10 ms slice: the sorted events and their labels."""
        c = self.config
        npix = c.width * c.height
        rng = np.random.default_rng([c.seed, 1])
        c_on = c.contrast * np.maximum(0.25, 1.0 + c.contrast_sigma * rng.standard_normal(npix))
        c_off = c.contrast * np.maximum(0.25, 1.0 + c.contrast_sigma * rng.standard_normal(npix))
        hot = rng.choice(npix, size=c.hot_pixels, replace=False) if c.hot_pixels else \
            np.zeros(0, dtype=np.int64)
        hot_p = rng.integers(0, 2, size=len(hot))
        yy, xx = np.mgrid[0:c.height, 0:c.width]
        rays = self._rays(xx.ravel(), yy.ravel()).T.astype(np.float32)  # (3, P)
        bg = _Background(c.seed, max(c.fx, c.fy), c.texture_contrast)
        state = _PixelState(c_on, c_off, c.refractory_us)
        still = None
        if not c.rotates:
            still = np.zeros((c.height, c.width))
            if c.texture_contrast > 0:
                still = bg.sample(rays, self._corners).reshape(c.height, c.width)
                still = still.astype(np.float64)
        log0, lab0 = self._render(bg, rays, 0.0, np.eye(3), still)
        state.reset(log0.ravel(), rng)
        prev_log, prev_lab, prev_t = log0.ravel(), lab0.ravel(), 0.0
        dur = c.duration_us
        for s in range(max(1, -(-dur // SLICE_US))):
            s0, s1 = s * SLICE_US, min((s + 1) * SLICE_US, dur)
            if s1 <= s0:
                break
            speed = self._max_speed(float(s0), float(s1))
            # at most one step a microsecond: bounds the work of a pathological scene
            n_steps = min(max(1, math.ceil(speed * (s1 - s0) * 1e-6 / c.max_step_px)),
                          max(1, int(s1 - s0)))
            times = s0 + (s1 - s0) * np.arange(1, n_steps + 1) / n_steps
            rots = self._attitude.at(times) if c.rotates else np.broadcast_to(
                np.eye(3), (n_steps, 3, 3))
            parts_t, parts_i, parts_p, parts_l = [], [], [], []
            for k in range(n_steps):
                log1, lab1 = self._render(bg, rays, float(times[k]), rots[k], still)
                log1, lab1 = log1.ravel(), lab1.ravel()
                out = state.step(prev_log, log1, prev_t, float(times[k]))
                if out is not None:
                    t_ev, idx, pol = out
                    parts_t.append(t_ev)
                    parts_i.append(idx)
                    parts_p.append(pol)
                    parts_l.append(np.where(lab1[idx] >= 0, lab1[idx], prev_lab[idx]))
                prev_log, prev_lab, prev_t = log1, lab1, float(times[k])
            nrng = np.random.default_rng([c.seed, 2, s])
            span = s1 - s0
            n_noise = nrng.poisson(c.noise_rate_hz * npix * span * 1e-6)
            n_hot = nrng.poisson(c.hot_pixel_rate_hz * span * 1e-6, size=len(hot))
            which = np.repeat(np.arange(len(hot)), n_hot)
            idx = np.concatenate([nrng.integers(0, npix, n_noise), hot[which]])
            parts_t.append(nrng.integers(s0, s1, len(idx)).astype(np.float64))
            parts_i.append(idx.astype(np.int64))
            parts_p.append(np.concatenate([nrng.integers(0, 2, n_noise), hot_p[which]]))
            parts_l.append(np.full(len(idx), LABEL_NOISE, dtype=np.int16))
            t_all = np.floor(np.concatenate(parts_t)).astype(np.int64)
            order = np.argsort(t_all, kind="stable")
            i_all = np.concatenate(parts_i)[order]
            ev = np.empty(len(order), dtype=EVENT_DTYPE)
            ev["t"] = t_all[order]
            ev["x"] = i_all % c.width
            ev["y"] = i_all // c.width
            ev["p"] = np.concatenate(parts_p)[order]
            yield ev, np.concatenate(parts_l).astype(np.int16)[order]

    # ---- ground truth -------------------------------------------------------------------------

    def ground_truth(self, window_us: int, t_origin_us: int | None = None,
                     frame: str = "image", reference_us: int = 0,
                     extent: str = "window") -> list[list[Box]]:
        """Per window ``k`` (``t_origin + k W <= t < t_origin + (k + 1) W``, until the end of the
        scene), one :class:`Box` per object whose image overlaps the frame at some time in the
        window (sampled every 100 us and at the window's last microsecond, never after the
        scene's end), ordered by object index; occlusion by nearer objects is ignored.
        ``t_origin_us`` defaults to the first event's time, as in the windowing layer.

        ``frame``: ``"image"`` (default) boxes the object's image as the sensor saw it during
        the window (camera motion included); ``"warped"`` boxes it in the camera frame at the
        warp's reference time ``t_ref = t_start + reference_us`` (0: the window start, as
        published; ``W // 2``: the centre), where a rotation-compensated detector puts its mask
        (every event is warped to ``t_ref``): the object's positions over the window mapped
        through ``R(t_ref)^T R(t)``, so only its own motion against the world spreads the box.
        For a camera that does not rotate both frames are the same.

        ``extent``: ``"window"`` (default) boxes the union over the window; ``"end"`` boxes only
        the object's position at the window's last sample (its last microsecond, or the scene's
        end), in the same frame: where the object *is* when the window closes (an object seen
        earlier in the window but out of view at its end gets no box); ``moving`` is still the
        window's displacement."""
        if isinstance(window_us, bool) or int(window_us) != window_us or window_us <= 0:
            raise InputError.option("window_us", f"must be a positive integer, not {window_us!r}")
        if frame not in ("image", "warped"):
            raise InputError.option("frame", f"must be 'image' or 'warped', not {frame!r}")
        if extent not in ("window", "end"):
            raise InputError.option("extent", f"must be 'window' or 'end', not {extent!r}")
        if isinstance(reference_us, bool) or int(reference_us) != reference_us \
                or not 0 <= reference_us <= window_us:
            raise InputError.option("reference_us", f"must be an integer in [0, window_us], "
                                    f"not {reference_us!r}")
        window_us = int(window_us)
        t0 = self.first_event_us() if t_origin_us is None else int(t_origin_us)
        dur = self.duration_us
        n_win = max(0, -(-(dur - t0) // window_us))
        out: list[list[Box]] = [[] for _ in range(n_win)]
        if not self._objects or n_win == 0:
            return out
        c = self.config
        offs = np.unique(np.append(np.arange(0, window_us, _GT_SAMPLE_US), window_us - 1))
        batch = max(1, 200_000 // len(offs))
        for w0 in range(0, n_win, batch):
            wins = np.arange(w0, min(n_win, w0 + batch))
            ts = (t0 + wins[:, None] * window_us + offs[None, :]).astype(np.float64)
            flat = np.clip(ts.ravel(), 0.0, float(dur))         # the scene ends at dur
            rots = self._attitude.at(flat) if c.rotates else None
            start_rots = None
            if rots is not None and frame == "warped":
                refs = np.clip(ts[:, 0] + int(reference_us), 0.0, float(dur))
                start_rots = np.repeat(self._attitude.at(refs), len(offs), axis=0)
            for obj in self._objects:
                if start_rots is None:
                    x, y, ok = self._object_image(obj, flat, rots)
                else:
                    x, y, ok = self._object_start_frame(obj, flat, rots, start_rots)
                shape = ts.shape
                col_lo = np.floor(x - obj.hw + 0.5).reshape(shape)
                col_hi = np.ceil(x + obj.hw - 0.5).reshape(shape)
                row_lo = np.floor(y - obj.hh + 0.5).reshape(shape)
                row_hi = np.ceil(y + obj.hh - 0.5).reshape(shape)
                vis = (ok.reshape(shape) & (col_hi >= 0) & (col_lo <= c.width - 1)
                       & (row_hi >= 0) & (row_lo <= c.height - 1))
                if extent == "end":
                    vis = vis & (np.arange(shape[1]) == shape[1] - 1)[None, :]
                big = np.float64(1e18)
                cmin = np.where(vis, col_lo, big).min(axis=1)
                cmax = np.where(vis, col_hi, -big).max(axis=1)
                rmin = np.where(vis, row_lo, big).min(axis=1)
                rmax = np.where(vis, row_hi, -big).max(axis=1)
                rx, ry = self._object_reference(obj, flat, rots)
                rx, ry = rx.reshape(shape), ry.reshape(shape)
                disp = np.hypot(rx - rx[:, :1], ry - ry[:, :1]).max(axis=1)
                seen = vis.any(axis=1)
                for j in np.flatnonzero(seen):
                    out[int(wins[j])].append(Box(
                        int(max(0, rmin[j])), int(max(0, cmin[j])),
                        int(min(c.height - 1, rmax[j])), int(min(c.width - 1, cmax[j])),
                        obj.index, bool(disp[j] >= 0.5)))
        return out


class _PixelState:
    """Per-pixel DVS state: reference level, thresholds, last event time (float us)."""

    def __init__(self, c_on: np.ndarray, c_off: np.ndarray, refractory_us: float):
        self.c_on = c_on
        self.c_off = c_off
        self.refr = float(refractory_us)
        self.ref = np.zeros_like(c_on)
        self.last = np.full(c_on.shape, -1e18)

    def reset(self, log_i: np.ndarray, rng: np.random.Generator) -> None:
        """Reference levels at a random point inside each pixel's dead band, so pixels do not
        fire in lockstep at the first motion."""
        u = rng.random(log_i.shape)
        self.ref = log_i + (u * (self.c_on + self.c_off) - self.c_on) * 0.999

    def step(self, log0: np.ndarray, log1: np.ndarray, t0: float, t1: float):
        """Events for the linear change log0 -> log1 over (t0, t1] us, or None: (float times,
        pixel indices, polarities)."""
        up = log1 - self.ref
        sel = np.flatnonzero((up >= self.c_on) | (up <= -self.c_off))
        if len(sel) == 0:
            return None
        up = up[sel]
        on = up > 0
        c = np.where(on, self.c_on[sel], self.c_off[sel])
        n = np.floor(np.abs(up) / c)
        sign = np.where(on, 1.0, -1.0)
        l0, ref = log0[sel], self.ref[sel]
        slope = (log1[sel] - l0) / (t1 - t0)                 # log units per us
        slope = np.where(slope * sign > 0, slope, sign * 1e-12)
        a = t0 + (ref - l0) / slope                            # crossing n at a + b n
        b = sign * c / slope
        self.ref[sel] = ref + sign * c * n
        n0 = np.clip(np.ceil((self.last[sel] + self.refr - a) / b), 1.0, n + 1.0)
        m = np.maximum(1.0, np.ceil(self.refr / b)) if self.refr > 0 else np.ones_like(b)
        keep = np.where(n0 <= n, np.floor((n - n0) / m) + 1.0, 0.0).astype(np.int64)
        got = keep > 0
        if not got.any():
            return None
        self.last[sel[got]] = np.minimum(a + b * (n0 + (keep - 1) * m), t1)[got]
        rep = np.repeat(np.arange(len(sel)), keep)
        first = np.cumsum(keep) - keep
        k = np.arange(len(rep)) - first[rep]
        t = np.clip(a[rep] + b[rep] * (n0[rep] + k * m[rep]), t0, t1)
        return t, sel[rep], on[rep].astype(np.uint8)
