"""Angular velocity per window from IMU samples.

The dissertation takes a plain mean of the samples that fall inside a window. We integrate the
linearly interpolated gyro signal instead (a time-weighted mean), which does not depend on how
samples fall at the window edges and is exact for a piecewise-linear signal. Outside the IMU's
time span the signal is held at its nearest sample (and such windows are counted).

Two modes:

* ``offline``: window k uses the IMU over its own interval [t_start, t_end): replay of a
  recording, the best estimate.
* ``causal``: window k uses the IMU over [t_start - W, t_start): what a live system knows when
  the window starts (one window of lag).

Gyro bias (:func:`still_bias`): MEMS gyros read a zero-rate offset of up to a few deg/s until
calibrated, and recordings store the raw reading. The default profile's still windows keep
every pixel with an event only while ``-1 + 50 |w|`` stays low, and from 0.04 rad/s (2.3 deg/s)
its windows are the rotating mode's (20 ms, the time test), so an uncalibrated offset of that
size blinds it on a still camera. When a
recording's IMU is still over its first second (every 20 ms block mean within 0.01 rad/s of
every other, per axis) and its median rate is at most 0.06 rad/s, that median is taken as the
bias and subtracted (``--gyro-bias auto``, the default for recordings). When the first second
moves (the camera handled as the recording starts, then set down), the 1 s spans starting every
0.5 s over the first minute are tested the same way, and the per-axis median of the medians of
the still ones is the bias (session 9; a median, so one span of a slow steady turn among the
still ones does not set it); with no still span the raw gyro is kept. A camera that turns
slowly and steadily through the first second (or through every still-looking span) is
indistinguishable from a bias: ``--gyro-bias none`` keeps the raw reading, ``--gyro-bias
wx,wy,wz`` subtracts a calibrated one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evcollide.golden.types import Imu
from evcollide.host.errors import InputError

__all__ = ["ImuIntegrator", "window_omega", "IMU_MODES", "BiasEstimate", "still_bias",
           "subtract_bias"]

IMU_MODES = ("offline", "causal")


class ImuIntegrator:
    """Cumulative integral of a piecewise-linear gyro signal, for O(log n) window means.

    Construct once per recording; :meth:`mean` gives the mean angular velocity (rad/s, IMU
    frame) over any interval. Timestamps must be strictly increasing: duplicate timestamps are
    merged (their mean), a backward step raises :class:`InputError` naming the sample.
    """

    def __init__(self, imu: Imu):
        t = imu.t_us.astype(np.int64)
        g = imu.gyro.astype(np.float64)
        if t.shape[0] == 0:
            raise InputError(f"{imu.source or 'IMU'}: no IMU samples")
        back = np.nonzero(np.diff(t) < 0)[0]
        if back.size:
            i = int(back[0]) + 1
            raise InputError(f"{_where(imu, i)}: IMU timestamp {int(t[i])} us goes back from "
                             f"{int(t[i - 1])} us")
        if np.any(np.diff(t) == 0):
            tu, inv = np.unique(t, return_inverse=True)
            gs = np.zeros((tu.shape[0], 3))
            np.add.at(gs, inv, g)
            g = gs / np.bincount(inv)[:, None]
            t = tu
        self.imu = imu
        self.t = t
        self.g = g
        # integral at each sample, trapezoids, in (rad/s) * us
        seg = 0.5 * (g[1:] + g[:-1]) * np.diff(t)[:, None].astype(np.float64)
        self.cum = np.concatenate([np.zeros((1, 3)), np.cumsum(seg, axis=0)])

    @property
    def t_first(self) -> int:
        return int(self.t[0])

    @property
    def t_last(self) -> int:
        return int(self.t[-1])

    def integral(self, tq) -> np.ndarray:
        """Integral of the held/interpolated signal from the first sample to ``tq`` (us)."""
        tq = np.atleast_1d(np.asarray(tq, dtype=np.float64))
        t, g, cum = self.t, self.g, self.cum
        out = np.empty((tq.shape[0], 3))
        before = tq <= t[0]
        after = tq >= t[-1]
        out[before] = g[0] * (tq[before] - t[0])[:, None]
        out[after] = cum[-1] + g[-1] * (tq[after] - t[-1])[:, None]
        mid = ~(before | after)
        if np.any(mid):
            tm = tq[mid]
            i = np.searchsorted(t, tm, side="right") - 1
            h = (tm - t[i])
            span = (t[i + 1] - t[i]).astype(np.float64)
            slope = (g[i + 1] - g[i]) / span[:, None]
            out[mid] = cum[i] + g[i] * h[:, None] + 0.5 * slope * (h * h)[:, None]
        return out

    def mean(self, t0, t1) -> np.ndarray:
        """Mean angular velocity over [t0, t1) (us), rad/s, IMU frame; shape (n, 3)."""
        t0 = np.atleast_1d(np.asarray(t0, dtype=np.float64))
        t1 = np.atleast_1d(np.asarray(t1, dtype=np.float64))
        span = np.maximum(t1 - t0, 1e-9)
        return (self.integral(t1) - self.integral(t0)) / span[:, None]

    def check_gaps(self, window_us: int) -> None:
        """Raise InputError when two consecutive samples are further apart than a window."""
        gaps = np.diff(self.t)
        bad = np.nonzero(gaps > window_us)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(
                f"{_where(self.imu, i)}: IMU gap of {gaps[i - 1] / 1000:.3f} ms before this "
                f"sample is longer than a window ({window_us / 1000:g} ms)")

    def window_means(self, t_starts, window_us: int, mode: str = "offline") -> np.ndarray:
        """Mean gyro (rad/s, IMU frame) for windows starting at ``t_starts`` (us)."""
        if mode not in IMU_MODES:
            raise ValueError(f"mode must be one of {', '.join(IMU_MODES)}, not {mode!r}")
        ts = np.asarray(t_starts, dtype=np.float64)
        if mode == "offline":
            return self.mean(ts, ts + window_us)
        return self.mean(ts - window_us, ts)


def window_omega(imu: Imu, t_start_us: int, t_end_us: int, mode: str = "offline") -> np.ndarray:
    """Mean angular velocity (3,) in rad/s, IMU frame, for one window (convenience wrapper;
    build an :class:`ImuIntegrator` once for many windows)."""
    integ = ImuIntegrator(imu)
    w = int(t_end_us) - int(t_start_us)
    return integ.window_means([t_start_us], w, mode)[0]


def _where(imu: Imu, i: int) -> str:
    src = imu.source or "IMU"
    if imu.origin is not None:
        return f"{src}:{int(imu.origin[i])}"
    return f"{src}: sample {i + 1}"


#: :func:`still_bias`: the span examined, its block, the stillness bound, the largest bias;
#: and how far into the recording, at which step, later spans are searched.
STILL_SPAN_US = 1_000_000
STILL_SEARCH_US = 60_000_000
STILL_STEP_US = 500_000
STILL_BLOCK_US = 20_000
STILL_SPREAD_RAD_S = 0.01
BIAS_MAX_RAD_S = 0.06


@dataclass(frozen=True)
class BiasEstimate:
    """``bias`` (3,) rad/s in the IMU frame, or None when the IMU was not still; ``reason``:
    one line saying which and why."""

    bias: np.ndarray | None
    reason: str


def _span_test(t: np.ndarray, g: np.ndarray, lo: int, span_us: int, block_us: int):
    """``(median, spread, span_s)`` of the samples in ``[lo, lo + span_us)``: the per-axis
    median, the largest per-axis spread of the ``block_us`` block means, the span covered;
    None when it holds too few samples or blocks to tell a bias from motion."""
    sel = (t >= lo) & (t < lo + int(span_us))
    if int(sel.sum()) < 20:
        return None
    blocks = (t[sel] - lo) // int(block_us)
    if np.unique(blocks).shape[0] < 5:
        return None
    n = np.bincount(blocks)
    has = n > 0
    means = np.stack([np.bincount(blocks, weights=g[sel, a])[has] / n[has] for a in range(3)],
                     axis=1)
    spread = float((means.max(axis=0) - means.min(axis=0)).max())
    return np.median(g[sel], axis=0), spread, (int(t[sel][-1]) - lo) * 1e-6


def still_bias(imu: Imu, span_us: int = STILL_SPAN_US, block_us: int = STILL_BLOCK_US,
               max_spread: float = STILL_SPREAD_RAD_S, max_bias: float = BIAS_MAX_RAD_S,
               search_us: int = STILL_SEARCH_US, step_us: int = STILL_STEP_US
               ) -> BiasEstimate:
    """The gyro bias from the IMU's first ``span_us`` when the camera is still there (module
    docstring): the per-axis median, if every ``block_us`` block mean lies within
    ``max_spread`` of every other on each axis and the median's norm is at most ``max_bias``.
    When that span moves: the median of the medians of the still spans starting every
    ``step_us`` within ``search_us``."""
    t = np.asarray(imu.t_us, dtype=np.int64)
    g = np.asarray(imu.gyro, dtype=np.float64)
    if t.shape[0] == 0:
        return BiasEstimate(None, "no IMU samples")
    t0 = int(t[0])
    first = _span_test(t, g, t0, span_us, block_us)
    if first is None:
        return BiasEstimate(None, f"too few IMU samples in the first {span_us / 1e6:g} s to "
                                  f"tell a bias from motion")
    b, spread, span_s = first
    if spread <= max_spread:
        if float(np.linalg.norm(b)) > max_bias:
            return BiasEstimate(None, f"the IMU reads a steady {np.linalg.norm(b):.3f} rad/s "
                                      f"in its first {span_s:.2f} s (> {max_bias:g}: a turn, "
                                      f"not a bias): raw gyro kept")
        return BiasEstimate(b, f"gyro bias ({b[0]:.4f}, {b[1]:.4f}, {b[2]:.4f}) rad/s "
                               f"estimated over the IMU's still first {span_s:.2f} s and "
                               f"subtracted (--gyro-bias none keeps the raw gyro)")
    still = []
    end = min(int(t[-1]) - int(span_us), t0 + int(search_us))
    for lo in range(t0 + int(step_us), end + 1, int(step_us)):
        r = _span_test(t, g, lo, span_us, block_us)
        if r is not None and r[1] <= max_spread and float(np.linalg.norm(r[0])) <= max_bias:
            still.append((lo, r[0]))
    if not still:
        return BiasEstimate(None, f"the IMU moves in its first {span_s:.2f} s "
                                  f"({block_us / 1000:g} ms means spread {spread:.3f} rad/s > "
                                  f"{max_spread:g}) and is still in no {span_us / 1e6:g} s span "
                                  f"of its first {search_us / 1e6:g} s: raw gyro kept")
    b = np.median(np.stack([m for _, m in still]), axis=0)
    return BiasEstimate(b, f"gyro bias ({b[0]:.4f}, {b[1]:.4f}, {b[2]:.4f}) rad/s estimated "
                           f"over {len(still)} still {span_us / 1e6:g} s spans of the IMU from "
                           f"{(still[0][0] - t0) * 1e-6:.1f} s (its first second moves) and "
                           f"subtracted (--gyro-bias none keeps the raw gyro)")


def subtract_bias(imu: Imu, bias) -> Imu:
    """``imu`` with ``bias`` (3,) rad/s, IMU frame, subtracted from every gyro sample."""
    b = np.asarray(bias, dtype=np.float64).reshape(3)
    return Imu(imu.t_us, imu.gyro - b, imu.accel, imu.origin, imu.source)
