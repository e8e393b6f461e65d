"""Float warps of one window's events to the window start (the float reference's ego-motion step).

Every warp returns ``(x_new, y_new)``: float64 arrays of the warped **column** and **row**,
before any rounding (the reference rounds with :func:`numpy.rint`, round half to even, then drops
what lands outside the frame). Coordinates are pixel indices: column ``x`` grows to the right,
row ``y`` grows downwards, pixel centres at integers.

* :func:`warp_pinhole`: exact rotational compensation through the pinhole intrinsics.
* :func:`warp_seed`: the published code's transform, reproduced as it is (see its docstring).
* :func:`warp_none`: the identity.

Frames and signs (checked by a synthetic projection test in tests/test_reference.py): the
camera frame is x right, y down, z forward; ``omega`` is the camera's angular velocity in that
frame (what a gyro aligned with the camera measures, right-handed, rad/s). The camera
orientation evolves as ``R_wc(t0 + dt) = R_wc(t0) Exp(omega dt)``, so a static point seen along
the ray ``v1`` at ``t0 + dt`` was seen along ``v0 = Exp(omega dt) v1`` at ``t0``:

    x' ~ K Exp(omega dt) K^-1 [x, y, 1]^T

(DESIGN.md writes ``K R^T K^-1`` with ``R`` the rotation *from* the start frame *to* the event
frame, ``R = Exp(omega dt)^T``: the same map.) Example: ``omega_y > 0`` turns the optical axis
towards +x, static points drift to -x in the image, and the warp moves late events to +x.
"""

from __future__ import annotations

import numpy as np

from .types import Camera

__all__ = ["rodrigues", "rotate_rays", "warp_pinhole", "warp_seed", "warp_none"]


def rodrigues(rvec) -> np.ndarray:
    """Rotation matrices of rotation vectors (axis times angle in radians), vectorised.

    ``rvec`` has shape ``(..., 3)``; the result has shape ``(..., 3, 3)`` and equals
    ``cv2.Rodrigues`` of each vector (``R = cos t I + (1 - cos t) k k^T + sin t [k]_x``, identity
    for a zero vector). ``1 - cos t`` is computed as ``2 sin^2(t / 2)`` so that small angles keep
    full relative precision.
    """
    r = np.asarray(rvec, dtype=np.float64)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rotation vectors must have shape (..., 3), not {r.shape}")
    theta = np.linalg.norm(r, axis=-1)
    safe = np.where(theta > 0, theta, 1.0)
    k = r / safe[..., None]
    s = np.sin(theta)[..., None, None]
    c1 = (2.0 * np.sin(theta / 2.0) ** 2)[..., None, None]
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    skew = np.stack([np.stack([zero, -kz, ky], -1),
                     np.stack([kz, zero, -kx], -1),
                     np.stack([-ky, kx, zero], -1)], -2)
    outer = k[..., :, None] * k[..., None, :]
    eye = np.broadcast_to(np.eye(3), skew.shape)
    return eye + s * skew + c1 * (outer - eye)


def rotate_rays(v: np.ndarray, axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate rays ``v`` (N, 3) about one unit ``axis`` (3,) by per-ray angles ``theta`` (N,),
    right-handed (Rodrigues' rotation formula; the same as ``rodrigues(axis * theta) @ v``)."""
    v = np.asarray(v, dtype=np.float64)
    k = np.asarray(axis, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    s = np.sin(theta)[:, None]
    c1 = (2.0 * np.sin(theta / 2.0) ** 2)[:, None]
    kv = v @ k
    cross = np.cross(np.broadcast_to(k, v.shape), v)
    # R v = v + sin t (k x v) + (1 - cos t) (k (k . v) - v)
    return v + s * cross + c1 * (k[None, :] * kv[:, None] - v)


def warp_pinhole(x, y, dt_s, omega_cam, camera: Camera,
                 omega_slope=None) -> tuple[np.ndarray, np.ndarray]:
    """Exact rotational compensation of events to the window start.

    - ``x``, ``y``: event column and row (any numeric arrays of one length N).
    - ``dt_s``: event time minus the window start, in seconds (float, N values or a scalar).
    - ``omega_cam``: (3,) angular velocity of the camera in its own frame, rad/s, constant over
      the window (the window's mean gyro reading rotated into the camera frame).
    - ``camera``: needs intrinsics ``fx, fy, cx, cy`` (pixels); distortion is ignored.

    - ``omega_slope``: None, or (3,) the rate's slope in rad/s^2 (a prototype lever,
      docs/evaluation.md): the rate is ``omega_cam + omega_slope * dt``, ``omega_cam`` being
      the rate at the reference time, so an event rotates by ``omega dt + slope dt^2 / 2``
      (exact for a rate linear in time about a fixed direction, second order otherwise).

    Returns float64 ``(x_new, y_new)`` with ``x_new ~ K Exp(omega dt) K^-1 [x, y, 1]``. A ray
    that the rotation turns to ``z <= 0`` (behind the camera: only for rotations beyond about
    90 degrees) gives NaN for both, which the reference counts as out of frame. A zero
    ``omega`` or ``dt`` returns the input coordinates exactly.
    """
    if not camera.has_intrinsics:
        raise ValueError("warp_pinhole needs camera intrinsics (fx, fy, cx, cy), not None")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = x.shape[0]
    dt = np.broadcast_to(np.asarray(dt_s, dtype=np.float64), (n,))
    w = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    a = None if omega_slope is None else np.asarray(omega_slope, dtype=np.float64).reshape(3)
    if a is not None and not a.any():
        a = None
    rate = float(np.linalg.norm(w))
    if (rate == 0.0 and a is None) or n == 0:
        return x.copy(), y.copy()
    fx, fy, cx, cy = float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy)
    rays = np.empty((n, 3))
    rays[:, 0] = (x - cx) / fx
    rays[:, 1] = (y - cy) / fy
    rays[:, 2] = 1.0
    if a is None:
        r = rotate_rays(rays, w / rate, rate * dt)
    else:
        # each event its own rotation vector: one Rodrigues matrix per event
        rv = w[None, :] * dt[:, None] + a[None, :] * (dt * dt / 2)[:, None]
        r = np.einsum("nij,nj->ni", rodrigues(rv), rays)
    z = r[:, 2]
    ahead = z > 0
    zs = np.where(ahead, z, 1.0)
    x_new = np.where(ahead, fx * (r[:, 0] / zs) + cx, np.nan)
    y_new = np.where(ahead, fy * (r[:, 1] / zs) + cy, np.nan)
    # Where the rotation is exactly zero (dt == 0) give the input back bit-exactly.
    still = dt == 0
    x_new[still] = x[still]
    y_new[still] = y[still]
    return x_new, y_new


def warp_seed(row, col, t_abs_s, omega_mean) -> tuple[np.ndarray, np.ndarray]:
    """The published code's "ego-motion" transform, reproduced as it is.

    ``R = Rodrigues(omega_mean)``: the window's plain mean gyro vector (rad/s, in whatever frame
    the IMU reports) is used as a rotation vector directly, its magnitude as an angle in radians,
    never multiplied by a time. Then, with ``t_abs_s`` the event time in seconds since the start
    of the recording (not of the window) and no intrinsics or centring (rotation about pixel
    (0, 0)):

        row_new = a00 * row + a01 * col + a02 * t
        col_new = a10 * row + a11 * col + a12 * t

    The published code names these ``x_linha`` and ``y_linha`` and indexes the image
    ``[x_linha, y_linha]`` = ``[row, column]``: its "x" is the row. Here the result is returned
    in this module's common order, **(column, row)** = ``(col_new, row_new)``, unrounded;
    rounding with :func:`numpy.rint` reproduces Python's ``round`` (half to even).
    """
    row = np.asarray(row, dtype=np.float64)
    col = np.asarray(col, dtype=np.float64)
    t = np.asarray(t_abs_s, dtype=np.float64)
    a = rodrigues(np.asarray(omega_mean, dtype=np.float64).reshape(3))
    row_new = a[0, 0] * row + a[0, 1] * col + a[0, 2] * t
    col_new = a[1, 0] * row + a[1, 1] * col + a[1, 2] * t
    return col_new, row_new


def warp_none(x, y) -> tuple[np.ndarray, np.ndarray]:
    """No compensation: the event coordinates as float64 ``(x_new, y_new)``."""
    return np.asarray(x, dtype=np.float64).copy(), np.asarray(y, dtype=np.float64).copy()
