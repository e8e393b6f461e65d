"""In-memory forms shared by readers, reference, golden model and engines.

Everything here is plain NumPy so that the golden model never imports the host or Amaranth.

* Events are structured arrays of :data:`EVENT_DTYPE`: ``t`` in integer microseconds,
  ``x`` the column, ``y`` the row, ``p`` the polarity (0 or 1).
* :class:`Imu` holds gyro samples in rad/s in the IMU's own frame, timestamps in microseconds
  on the event clock (any time offset is applied by the reader, never guessed).
* :class:`Camera` is the camera model: frame size, pinhole intrinsics, optional distortion and
  the rotation that takes IMU-frame vectors into the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EVENT_DTYPE", "empty_events", "make_events", "Imu", "Camera"]

EVENT_DTYPE = np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "u1")])


def empty_events(n: int = 0) -> np.ndarray:
    """A zeroed event array of length ``n``."""
    return np.zeros(n, dtype=EVENT_DTYPE)


def make_events(t, x, y, p) -> np.ndarray:
    """Build an event array from four equal-length sequences (no copy of semantics: values are
    cast to the field types, so callers check ranges first)."""
    t = np.asarray(t)
    ev = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    ev["t"] = t
    ev["x"] = np.asarray(x)
    ev["y"] = np.asarray(y)
    ev["p"] = np.asarray(p)
    return ev


@dataclass(frozen=True)
class Imu:
    """Gyro samples: ``t_us`` (N,) int64 microseconds, ``gyro`` (N, 3) float64 rad/s."""

    t_us: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray | None = None
    #: where each sample came from (1-based line number of a text file), for error messages
    origin: np.ndarray | None = None
    #: the file the samples were read from, for error messages
    source: str | None = None

    def __post_init__(self):
        t = np.asarray(self.t_us, dtype=np.int64)
        g = np.asarray(self.gyro, dtype=np.float64).reshape(-1, 3)
        if t.ndim != 1 or t.shape[0] != g.shape[0]:
            raise ValueError("IMU needs one timestamp per gyro sample, "
                             f"not {t.shape} and {g.shape}")
        object.__setattr__(self, "t_us", t)
        object.__setattr__(self, "gyro", g)

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: ``width`` x ``height`` pixels, focal lengths and principal point in
    pixels, optional distortion ``(k1, k2, p1, p2, k3)`` (recorded, not applied by the warps),
    and ``r_cam_imu``, the 3x3 rotation with ``omega_cam = r_cam_imu @ omega_imu``."""

    width: int
    height: int
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    dist: tuple[float, ...] | None = None
    r_cam_imu: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"frame size must be positive, not {self.width}x{self.height}")
        r = np.asarray(self.r_cam_imu, dtype=np.float64)
        if r.shape != (3, 3):
            raise ValueError(f"r_cam_imu must be 3x3, not {r.shape}")
        object.__setattr__(self, "r_cam_imu", r)

    @property
    def has_intrinsics(self) -> bool:
        return None not in (self.fx, self.fy, self.cx, self.cy)

    def with_frame(self, width: int, height: int) -> "Camera":
        return Camera(width, height, self.fx, self.fy, self.cx, self.cy, self.dist, self.r_cam_imu)

    def with_intrinsics(self, fx, fy, cx, cy, dist=None) -> "Camera":
        return Camera(self.width, self.height, float(fx), float(fy), float(cx), float(cy),
                      dist if dist is not None else self.dist, self.r_cam_imu)
