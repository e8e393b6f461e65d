"""The golden model: the bit-exact, integer-only specification of the pipeline's hardware.

One class per RTL block, with the block's name (STYLE.md: a block's golden twin has the same
name). Each is usable on its own, on the same inputs an RTL testbench feeds to the block:

* :class:`WindowClock`: window index, ``dt`` and ``tau`` of each event.
* :class:`WarpUnit`: the per-event rotational warp (Euler, RK2 or RK3 in fixed point),
  rounding, out-of-frame drop and binning.
* :class:`Accumulator`: two banks of saturating ``count`` and ``tsum``, totals ``N`` and ``S``
  of every event in the frame (saturated ones too).
* :class:`MeanUnit`: ``K_fx`` from the totals and the window's threshold, one division.
* :class:`Scanner`: the per-pixel test in raster order, clearing the bank.
* :class:`Support3x3` (when ``config.support`` > 0), :class:`Erode4x4`, :class:`Dilate4x4`:
  the mask stages (golden.morphology, OpenCV semantics).
* :class:`MaskOutput`: the mask and the end-of-window status record.

:class:`GoldenPipeline` chains them for one window (:meth:`GoldenPipeline.process_window`) or a
whole stream (:meth:`GoldenPipeline.run`). Everything is integer NumPy (int64 for the warp,
int32 pixel memories) and vectorised over events and pixels; ``config.warp_bounds()`` proves
every intermediate fits int64. No float is used anywhere in this module.

Rounding everywhere: :func:`rshift_round`, ``(v + 2**(s-1)) >> s``, round to nearest with ties
toward plus infinity (arithmetic shift, two's complement), which is one adder in hardware.

Event order: the pipeline processes events in array order (the stream order). Timestamps must
be non-decreasing (as at the RTL input); ties keep array order. Order matters only through
accumulator saturation: the first ``2**C - 1`` stored events of a pixel are the ones that count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from .config import (_STAGES, COEFF_NAMES, EDGE_D_FRAC, EDGE_D_SHIFT, EDGE_LEVELS, PipelineConfig,
                     WindowCoeffs)
from .morphology import check_rank, dilate4x4, rank_erode4x4, support3x3
from .params import FLOOR_COUNTS
from .types import EVENT_DTYPE

__all__ = [
    "rshift_round", "WindowClock", "WarpResult", "WarpUnit", "AccumulateResult", "Accumulator",
    "MeanUnit", "TimeTest", "Scanner", "Support3x3", "Erode4x4", "Dilate4x4", "WindowStatus",
    "MaskOutput", "GoldenWindow", "GoldenPipeline",
]


def rshift_round(v, s: int):
    """``v / 2**s`` rounded to nearest, ties toward +infinity: ``(v + 2**(s-1)) >> s`` for
    ``s > 0`` (arithmetic shift), ``v`` for ``s == 0``, ``v << -s`` for ``s < 0``. Works on
    Python ints and integer arrays (a new array is returned for arrays)."""
    if s > 0:
        return (v + (1 << (s - 1))) >> s
    if s == 0:
        return v + 0 if isinstance(v, np.ndarray) else v
    return v << (-s)


def _shl(v, s: int):
    return v << s if s else v


# ---------------------------------------------------------------------------------------------
class WindowClock:
    """Window arithmetic (the RTL's WindowClock block).

    Window ``k`` holds ``t_origin + k*W <= t < t_origin + (k+1)*W`` (``t = t_start + W`` belongs
    to window ``k + 1``); windows without events exist. For an event of the window:
    ``dt = t - t_start`` in ``[0, W)`` (``dt_bits``, exact microseconds: the warp's time) and
    ``tau = (dt * M) >> SHIFT`` with ``M = round(2**(SHIFT+T) / W)``.

    Proof of ``tau < 2**T``: ``M <= 2**(SHIFT+T)/W + 1/2``, so for ``dt <= W - 1``,
    ``dt * M <= 2**(SHIFT+T) - 2**(SHIFT+T)/W + (W-1)/2``, which is ``< 2**(SHIFT+T)`` iff
    ``2**(SHIFT+T+1) > W (W - 1)``; the default ``SHIFT = max(0, bitlen(W*W) - T)`` gives
    ``2**(SHIFT+T) > W**2``. PipelineConfig checks ``((W-1) * M) >> SHIFT < 2**T`` exactly for
    any SHIFT (tau is non-decreasing in dt, so the largest dt bounds them all).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config
        self.window_us = int(config.window_us)
        self.time_mult = int(config.time_mult)
        self.time_shift = int(config.time_shift)

    def window_index(self, t, t_origin_us: int) -> np.ndarray:
        """``(t - t_origin) // W`` (int64); every ``t`` must be ``>= t_origin``."""
        t = np.asarray(t, dtype=np.int64)
        rel = t - np.int64(t_origin_us)
        if rel.size and int(rel.min()) < 0:
            i = int(np.flatnonzero(rel < 0)[0])
            raise ValueError(f"t[{i}] = {int(t[i])} us must be >= t_origin {t_origin_us} us")
        return rel // self.window_us

    def window_start(self, k: int, t_origin_us: int) -> int:
        return int(t_origin_us) + int(k) * self.window_us

    def dt(self, t, t_start_us: int, window_us: int | None = None) -> np.ndarray:
        """``t - t_start`` (int64), ValueError naming the first event outside ``[0, W)``
        (``window_us``: this window's length, default the configuration's)."""
        w = self.window_us if window_us is None else int(window_us)
        t = np.asarray(t, dtype=np.int64)
        dt = t - np.int64(t_start_us)
        if dt.size and (int(dt.min()) < 0 or int(dt.max()) >= w):
            bad = (dt < 0) | (dt >= w)
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"events[{i}].t = {int(t[i])} us must lie in the window "
                             f"[{int(t_start_us)}, {int(t_start_us) + w}) us")
        return dt

    def tau(self, dt, window_us: int | None = None) -> np.ndarray:
        """``(dt * M) >> SHIFT`` (int64), ``dt`` in ``[0, W)``; ``M`` that of ``window_us``
        (default the configuration's window), :meth:`PipelineConfig.time_mult_of`."""
        m = self.time_mult if window_us is None else self.config.time_mult_of(window_us)
        return (np.asarray(dt, dtype=np.int64) * m) >> self.time_shift

    def windows(self, t, t_origin_us: int | None = None):
        """Split sorted timestamps into windows: ``(t_origin, bounds)`` where ``bounds`` is an
        (n_windows + 1,) int64 array of event indices; window ``k`` is ``t[bounds[k]:bounds[k +
        1]]``, starting at ``t_origin + k*W``. Covers every window from 0 to the last event's
        (empty ones included); ``t_origin`` defaults to the first timestamp."""
        t = np.asarray(t, dtype=np.int64)
        _check_sorted(t)
        if t.size == 0:
            return (0 if t_origin_us is None else int(t_origin_us)), np.zeros(1, dtype=np.int64)
        t0 = int(t[0]) if t_origin_us is None else int(t_origin_us)
        k_last = int(self.window_index(t[-1:], t0)[0])
        edges = t0 + np.arange(k_last + 2, dtype=np.int64) * self.window_us
        return t0, np.searchsorted(t, edges, side="left").astype(np.int64)


def _check_sorted(t: np.ndarray) -> None:
    if t.size > 1 and bool(np.any(t[1:] < t[:-1])):
        i = int(np.flatnonzero(t[1:] < t[:-1])[0]) + 1
        raise ValueError(f"timestamps must be non-decreasing, not t[{i}] = {int(t[i])} us "
                         f"after t[{i - 1}] = {int(t[i - 1])} us")


# ---------------------------------------------------------------------------------------------
@dataclass(eq=False)
class WarpResult:
    """WarpUnit output for ``n`` events: ``x``, ``y`` (n,) int64 warped sensor coordinates
    (rounded, may lie outside the frame); ``in_frame`` (n,) bool; ``addr`` int64 accumulator
    addresses ``(y >> log2 b) * acc_width + (x >> log2 b)`` of the in-frame events, in order;
    ``out_of_frame``, the number dropped; ``trace``: every intermediate (names as in
    ``PipelineConfig.warp_bounds()``) when asked for."""

    x: np.ndarray
    y: np.ndarray
    in_frame: np.ndarray
    addr: np.ndarray
    out_of_frame: int
    trace: dict | None = None


class WarpUnit:
    """Per-event rotational warp to the warp's reference time, in fixed point (the RTL's
    WarpUnit).

    Its time is ``dt - config.warp_origin_us`` (signed; ``dt`` is the event's window time in
    ``[0, W)``): the window start when the origin is 0 (as published), its centre for
    ``W // 2``. Below, ``dt`` means that warp time. Per event (all arithmetic exact in
    integers except the named roundings; formats from ``config.warp``, ``Fp = coord_frac``,
    ``Fv = vel_frac``, ``Fg = g_frac``):

    1. ``X0 = (x << Fp) - cx_fx``, ``Y0 = (y << Fp) - cy_fx``.
    2. Velocity at a point ``(X, Y)`` (the flow field divided by ``divisor``, px/us):
       ``g = rshift_round(p'*Y + q'*X, Fpq + Fp - Fg)`` with ``p', q'`` aligned to
       ``Fpq = max`` of their fraction bits; ``vx = rshift_round(a' + b'*Y + g*X, Fsx - Fv)``,
       ``vy = rshift_round(c' + d'*X + g*Y, Fsy - Fv)``, the terms aligned (left shifts) to
       the sum's fraction bits ``Fsx`` / ``Fsy`` (``WarpFormat.sum_frac``).
    3. Stage points (none for Euler): ``P_j = clamp(P0 - rshift_round(dt * sum_i w_ji k_i,
       Fv - Fp + e_j), -L, L)`` per axis with ``L = config.stage_limit``: RK2 ``w = (1)``,
       ``e = 1``; RK3 ``w = (3)``, then ``(-6, 12)``, ``e = 0``; ``k_i = (vx_i, vy_i)``.
    4. Output: ``x' = rshift_round((x << Fv) - dt * sum_i f_i k_i, Fv)`` with ``f = (1)``
       (Euler), ``(0, 1)`` (RK2), ``(1, 4, 1)`` (RK3); ``y'`` likewise.
    5. In frame iff ``0 <= x' < acc_width * b`` and ``0 <= y' < acc_height * b`` (the sensor
       frame, less the remainder columns/rows that binning cannot hold); else dropped and
       counted. Then ``addr = (y' >> log2 b) * acc_width + (x' >> log2 b)``.

    All-zero coefficients give ``x' = x`` exactly (the identity warp, ``--warp none``).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config
        wf = config.warp
        self.fp, self.fv, self.fg = wf.coord_frac, wf.vel_frac, wf.g_frac
        self.fpq = wf.pq_frac
        self.fsx, self.fsy = wf.sum_frac("vx"), wf.sum_frac("vy")
        self.points, self.point_shift, self.final = _STAGES[wf.order]
        self.limit = config.stage_limit
        self.w_cover = config.acc_width * config.binning
        self.h_cover = config.acc_height * config.binning

    def _aligned(self, c: WindowCoeffs) -> dict[str, int]:
        """Coefficients shifted to the alignment of the sums they enter (wiring in RTL)."""
        wf, fp = self.config.warp, self.fp
        return {
            "p": c.p << (self.fpq - wf.p.frac_bits), "q": c.q << (self.fpq - wf.q.frac_bits),
            "a": c.a << (self.fsx - wf.a.frac_bits), "b": c.b << (self.fsx - wf.b.frac_bits - fp),
            "c": c.c << (self.fsy - wf.c.frac_bits), "d": c.d << (self.fsy - wf.d.frac_bits - fp),
        }

    def velocity(self, X: np.ndarray, Y: np.ndarray, coeffs: WindowCoeffs,
                 trace: dict | None = None, stage: int = 1):
        """``(vx, vy)`` (int64, ``Fv`` fraction bits) at centred points ``X, Y`` (``Fp``)."""
        k = self._aligned(coeffs)
        fp, fg = self.fp, self.fg
        gs = X * k["q"]
        gs += Y * k["p"]
        g = rshift_round(gs, self.fpq + fp - fg)
        sx = Y * k["b"]
        sx += _shl(g * X, self.fsx - fg - fp)
        sx += k["a"]
        vx = rshift_round(sx, self.fsx - self.fv)
        sy = X * k["d"]
        sy += _shl(g * Y, self.fsy - fg - fp)
        sy += k["c"]
        vy = rshift_round(sy, self.fsy - self.fv)
        if trace is not None:
            trace.update({f"gsum{stage}": gs, f"g{stage}": g, f"sx{stage}": sx,
                          f"sy{stage}": sy, f"vx{stage}": vx, f"vy{stage}": vy})
        return vx, vy

    def warp(self, x, y, dt, coeffs: WindowCoeffs, trace: bool = False) -> WarpResult:
        """Warp events at sensor ``x`` (column), ``y`` (row) and window time ``dt`` (us, from
        the window start) with one window's coefficients (the steps of the class docstring;
        the warp time is ``dt - config.warp_origin_us``)."""
        cfg = self.config
        cfg.check_coeffs(coeffs)
        x, y, dt = np.asarray(x), np.asarray(y), np.asarray(dt)
        for name, v in (("x", x), ("y", y), ("dt", dt)):
            if v.ndim != 1 or v.shape != x.shape or v.dtype.kind not in "iu":
                raise ValueError(f"{name} must be a 1-D integer array of {x.shape[0]} values, "
                                 f"not {v.dtype} of shape {v.shape}")
        origin = cfg.warp_origin_us
        if origin:
            dt = dt.astype(np.int64) - origin
        tr: dict | None = {} if trace else None
        if trace:
            xw, yw = self._integrate(x.astype(np.int64), y.astype(np.int64),
                                     dt.astype(np.int64), coeffs, tr)
        elif not any(getattr(coeffs, n) for n in COEFF_NAMES):
            xw, yw = x.astype(np.int64), y.astype(np.int64)
        else:
            xw, yw = self._integrate_fast(x, y, dt, coeffs)
        # Unsigned compare covers both ends (negative values wrap to huge).
        in_frame = ((xw.view(np.uint64) < self.w_cover)
                    & (yw.view(np.uint64) < self.h_cover))
        bs = cfg.binning_shift
        xi, yi = xw[in_frame], yw[in_frame]
        if bs:
            xi, yi = xi >> bs, yi >> bs
        addr = yi * cfg.acc_width
        addr += xi
        n_out = int(x.shape[0] - addr.shape[0])
        return WarpResult(xw, yw, in_frame, addr, n_out, tr)

    def _integrate_fast(self, x, y, dt, coeffs, chunk: int = 8192):
        """The same arithmetic as :meth:`_integrate` (tests prove them equal), in place on
        cache-sized chunks: rounding constants folded into the additive coefficients, common
        factors of the stage weights folded into ``dt``, and the stage-point clamp skipped when
        this window's coefficients cannot reach it (``warp_bounds(coeffs, clamp=False)``)."""
        cfg, fp, fv = self.config, self.fp, self.fv
        k = self._aligned(coeffs)
        sg = self.fpq + fp - self.fg
        svx, svy = self.fsx - self.fv, self.fsy - self.fv
        kgx, kgy = self.fsx - self.fg - fp, self.fsy - self.fg - fp
        hg = (1 << (sg - 1)) if sg > 0 else 0
        ax = k["a"] + ((1 << (svx - 1)) if svx > 0 else 0)
        cy = k["c"] + ((1 << (svy - 1)) if svy > 0 else 0)
        bounds = cfg.warp_bounds(coeffs, clamp=False)
        lx, ly = self.limit
        points = []
        for j, (wts, e) in enumerate(zip(self.points, self.point_shift)):
            gcd = math.gcd(*wts)
            s = fv - fp + e
            clip = bounds[f"X{j + 2}"][1] > lx or bounds[f"Y{j + 2}"][1] > ly
            points.append((tuple(w // gcd for w in wts), gcd, s, (1 << (s - 1)) if s else 0,
                           clip))
        fin = self.final
        fgcd = math.gcd(*fin)
        fin = tuple(w // fgcd for w in fin)
        n = x.shape[0]
        xo = np.empty(n, dtype=np.int64)
        yo = np.empty(n, dtype=np.int64)
        m = max(1, min(chunk, n))
        nst = len(points) + 1
        bufs = np.empty((11 + 2 * nst, m), dtype=np.int64)
        X0, Y0, g, t, cx, cyb, dtg, dtf, xb, yb, db = bufs[:11]
        vxs, vys = bufs[11:11 + nst], bufs[11 + nst:]

        def vel(X, Y, vx, vy, g, t):
            np.multiply(X, k["q"], out=g)
            np.multiply(Y, k["p"], out=t)
            g += t
            if sg:
                g += hg
                g >>= sg
            np.multiply(Y, k["b"], out=vx)
            np.multiply(g, X, out=t)
            if kgx:
                t <<= kgx
            vx += t
            vx += ax
            if svx:
                vx >>= svx
            np.multiply(X, k["d"], out=vy)
            np.multiply(g, Y, out=t)
            if kgy:
                t <<= kgy
            vy += t
            vy += cy
            if svy:
                vy >>= svy

        def comb(wts, ks, out, t):
            first = True
            for w, kk in zip(wts, ks):
                if w == 0:
                    continue
                if first:
                    np.multiply(kk, w, out=out) if w != 1 else np.copyto(out, kk)
                    first = False
                elif w == 1:
                    out += kk
                elif w == -1:
                    out -= kk
                else:
                    np.multiply(kk, w, out=t)
                    out += t
            return out

        for i in range(0, n, m):
            c = min(m, n - i)
            xs, ys, ds = xb[:c], yb[:c], db[:c]
            np.copyto(xs, x[i:i + c])  # any integer dtype (strided event fields) -> int64
            np.copyto(ys, y[i:i + c])
            np.copyto(ds, dt[i:i + c])
            X0c, Y0c, gc, tc = X0[:c], Y0[:c], g[:c], t[:c]
            np.left_shift(xs, fp, out=X0c)
            X0c -= cfg.cx_fx
            np.left_shift(ys, fp, out=Y0c)
            Y0c -= cfg.cy_fx
            vel(X0c, Y0c, vxs[0, :c], vys[0, :c], gc, tc)
            for j, (wts, gcd, s, h, clip) in enumerate(points):
                np.multiply(ds, gcd, out=dtg[:c]) if gcd != 1 else np.copyto(dtg[:c], ds)
                for src, X0a, P, lim in ((vxs, X0c, cx[:c], lx), (vys, Y0c, cyb[:c], ly)):
                    comb(wts, [src[q, :c] for q in range(j + 1)], dtf[:c], tc)
                    dtf[:c] *= dtg[:c]
                    if s:
                        dtf[:c] += h
                        dtf[:c] >>= s
                    np.subtract(X0a, dtf[:c], out=P)
                    if clip:
                        np.minimum(P, lim, out=P)
                        np.maximum(P, -lim, out=P)
                vel(cx[:c], cyb[:c], vxs[j + 1, :c], vys[j + 1, :c], gc, tc)
            hv = (1 << (fv - 1)) if fv else 0
            for src, xin, out in ((vxs, xs, xo), (vys, ys, yo)):
                o = out[i:i + c]
                comb(fin, [src[q, :c] for q in range(nst)], dtf[:c], tc)
                dtf[:c] *= ds
                if fgcd != 1:
                    dtf[:c] *= fgcd
                np.left_shift(xin, fv, out=o)
                o -= dtf[:c]
                if fv:
                    o += hv
                    o >>= fv
        return xo, yo

    def _integrate(self, x, y, dt, coeffs, tr):
        cfg, fp, fv = self.config, self.fp, self.fv
        X0 = (x << fp) - cfg.cx_fx
        Y0 = (y << fp) - cfg.cy_fx
        if tr is not None:
            tr.update(X0=X0, Y0=Y0)
        ks = [self.velocity(X0, Y0, coeffs, tr, 1)]
        lx, ly = self.limit
        for j, (wts, e) in enumerate(zip(self.points, self.point_shift)):
            kx = _combine(wts, [k[0] for k in ks])
            ky = _combine(wts, [k[1] for k in ks])
            mx, my = dt * kx, dt * ky
            Xj = X0 - rshift_round(mx, fv - fp + e)
            Yj = Y0 - rshift_round(my, fv - fp + e)
            np.clip(Xj, -lx, lx, out=Xj)
            np.clip(Yj, -ly, ly, out=Yj)
            if tr is not None:
                tr.update({f"kx{j + 2}": kx, f"ky{j + 2}": ky, f"mx{j + 2}": mx,
                           f"my{j + 2}": my, f"X{j + 2}": Xj, f"Y{j + 2}": Yj})
            ks.append(self.velocity(Xj, Yj, coeffs, tr, j + 2))
        kx = _combine(self.final, [k[0] for k in ks])
        ky = _combine(self.final, [k[1] for k in ks])
        mx, my = dt * kx, dt * ky
        xq = (x << fv) - mx
        yq = (y << fv) - my
        xw, yw = rshift_round(xq, fv), rshift_round(yq, fv)
        if tr is not None:
            tr.update(kx_out=kx, ky_out=ky, mx_out=mx, my_out=my, xq=xq, yq=yq,
                      x_out=xw, y_out=yw)
        return xw, yw


def _combine(weights, ks):
    """``sum_i w_i * k_i`` over the non-zero small integer weights (exact)."""
    out = None
    for w, k in zip(weights, ks):
        if w == 0:
            continue
        term = k if w == 1 else k * w
        out = term if out is None else out + term
    return out


def _register_dtype(bits: int):
    """The smallest unsigned NumPy type holding ``bits``-bit memory words."""
    for dt in (np.uint8, np.uint16, np.uint32):
        if bits <= np.iinfo(dt).bits:
            return dt
    return np.uint64


def _score_dtype(config: PipelineConfig):
    """int32 for the Scanner's products when they fit (defaults: 20 bits), else int64."""
    need = max(config.sum_bits + config.frac_bits, config.count_bits + config.k_bits)
    return np.int32 if need <= 31 else np.int64


# ---------------------------------------------------------------------------------------------
@dataclass(eq=False)
class AccumulateResult:
    """What one ``Accumulator.accumulate`` call did: ``stored`` (n,) bool per given event,
    ``saturated`` the number discarded because their pixel's count was full."""

    stored: np.ndarray
    saturated: int


class Accumulator:
    """Two banks of per-pixel ``count`` (``C`` bits) and ``tsum`` (``C + T`` bits) memories
    and per-bank totals ``N``, ``S`` (the RTL's Accumulator; window ``k`` uses bank ``k % 2``).

    An event at address ``addr`` with time ``tau`` is stored iff its pixel's count is below
    ``2**C - 1``: then ``count += 1``, ``tsum += tau``. Otherwise it is discarded from its
    pixel and counted as saturated; ``tsum <= count * (2**T - 1) < 2**(C+T)`` never overflows.
    The totals take every event, stored or saturated: ``N += 1``, ``S += tau`` while ``N <
    2**n_bits - 1`` (then neither changes), so the window's mean is its events' own. (Totals of
    the stored events only were the rule until session 12: a saturated pixel keeps its first
    events and drops the late ones, which biased the mean early and let more pixels pass the
    time test than the float reference's; docs/fixed-point.md, "Totals and saturation".)
    ``stored`` counts the stored events (the status record's).
    Events are applied in array order across calls (the RTL's read-modify-write order, with
    forwarding to back-to-back events on one pixel), so the first ``2**C - 1`` of a pixel are
    stored. Vectorised: per-pixel counts of a call find the pixels that would overflow; only
    their events are stably sorted by pixel and ranked. Memories are the smallest unsigned
    NumPy types holding ``C`` and ``C + T`` bits (uint8 and uint16 for the defaults).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config
        n = config.pixels
        self.count_dtype = _register_dtype(config.count_bits)
        self.tsum_dtype = _register_dtype(config.sum_bits)
        # One flat array per bank (count[bank][addr]); Scanner.scan hands a bank's arrays out
        # as its images and puts fresh zeroed ones in their place (the clear).
        self.count = [np.zeros(n, dtype=self.count_dtype) for _ in range(2)]
        self.tsum = [np.zeros(n, dtype=self.tsum_dtype) for _ in range(2)]
        self.n_total = [0, 0]
        self.s_total = [0, 0]
        self.n_stored = [0, 0]
        self._n_max = (1 << config.n_bits) - 1
        self._touched: list[list[np.ndarray]] = [[], []]
        self._scratch = np.zeros(n, dtype=np.int32)   # kept all-zero between calls

    def accumulate(self, bank: int, addr, tau, check: bool = True) -> AccumulateResult:
        """Add events (``addr`` int, ``tau`` int, same length) to ``bank`` (0 or 1).
        ``check=False`` skips the range checks of addr and tau (for callers that produced
        them, as GoldenPipeline does)."""
        if bank not in (0, 1):
            raise ValueError(f"bank must be 0 or 1, not {bank!r}")
        addr = np.asarray(addr, dtype=np.int64)
        tau = np.asarray(tau, dtype=np.int64)
        n = addr.shape[0]
        if tau.shape != addr.shape:
            raise ValueError(f"addr and tau must have one shape, not {addr.shape} and "
                             f"{tau.shape}")
        if check and n and (int(addr.min()) < 0 or int(addr.max()) >= self.config.pixels):
            i = int(np.flatnonzero((addr < 0) | (addr >= self.config.pixels))[0])
            raise ValueError(f"addr[{i}] must be in [0, {self.config.pixels}), "
                             f"not {int(addr[i])}")
        if check and n and (int(tau.min()) < 0 or int(tau.max()) >= 1 << self.config.time_bits):
            i = int(np.flatnonzero((tau < 0) | (tau >> self.config.time_bits != 0))[0])
            raise ValueError(f"tau[{i}] must be in [0, 2**{self.config.time_bits}), "
                             f"not {int(tau[i])}")
        count, tsum = self.count[bank], self.tsum[bank]
        # The totals take every event (stored or saturated) until N is full, in stream order.
        room = min(n, self._n_max - self.n_total[bank])
        self.n_total[bank] += room
        self.s_total[bank] += int(tau[:room].sum())
        cap = self.config.count_max
        n_sat = 0
        stored = np.ones(n, dtype=bool)
        if n:
            # Events of this call per pixel, without a frame-sized pass: add into a zero
            # scratch memory, read back per event, zero the touched words again.
            sc = self._scratch
            np.add.at(sc, addr, np.ones(n, dtype=np.int32))
            here = sc[addr]
            # One representative event per pixel (whichever index the scatter kept): the
            # pixels this call touches first join the bank's touched list (count > 0).
            idx = np.arange(n, dtype=np.int32)
            sc[addr] = idx
            rep = np.flatnonzero(sc[addr] == idx)
            sc[addr] = 0
            before = count[addr]
            fresh = addr[rep[before[rep] == 0]]
            if fresh.size:
                self._touched[bank].append(fresh)
            hot = np.flatnonzero(before.astype(np.int32) + here > cap)
            if hot.size:
                # Rank of each event among this call's events of its pixel, in order.
                ha = addr[hot]
                order = np.argsort(ha, kind="stable")
                sa = ha[order]
                first = np.flatnonzero(np.r_[True, sa[1:] != sa[:-1]])
                rank_sorted = np.arange(sa.size) - np.repeat(first, np.diff(np.r_[first,
                                                                                  sa.size]))
                rank = np.empty_like(rank_sorted)
                rank[order] = rank_sorted
                stored[hot[before[hot].astype(np.int64) + rank >= cap]] = False
                n_sat = int(n - np.count_nonzero(stored))
                addr, tau = addr[stored], tau[stored]
            # Matching dtypes: np.add.at has a fast path only then. No word can pass its
            # width: count stops at cap by construction, tsum <= cap * (2**T - 1).
            np.add.at(count, addr, np.ones(addr.shape[0], dtype=self.count_dtype))
            np.add.at(tsum, addr, tau.astype(self.tsum_dtype))
        self.n_stored[bank] += int(addr.shape[0])
        return AccumulateResult(stored, n_sat)

    def totals(self, bank: int) -> tuple[int, int]:
        """``(N, S)`` of ``bank``: its events (stored or saturated, up to ``2**n_bits - 1``)
        and the sum of their tau."""
        return self.n_total[bank], self.s_total[bank]

    def stored(self, bank: int) -> int:
        """Events stored in ``bank`` (not saturated)."""
        return self.n_stored[bank]

    def images(self, bank: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``bank``'s count and tsum as (acc_height, acc_width) images in the
        memories' unsigned types (convert before arithmetic that could wrap)."""
        h, w = self.config.acc_height, self.config.acc_width
        return self.count[bank].reshape(h, w).copy(), self.tsum[bank].reshape(h, w).copy()

    def touched(self, bank: int) -> np.ndarray:
        """Addresses of ``bank``'s pixels with ``count > 0`` (int64, no order)."""
        t = self._touched[bank]
        return np.concatenate(t) if t else np.zeros(0, dtype=np.int64)

    def take(self, bank: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(count, tsum, touched)`` of ``bank`` as images (no copy), and the bank cleared:
        fresh zeroed memories take the old ones' place (what the Scanner's read-and-clear
        leaves behind)."""
        h, w = self.config.acc_height, self.config.acc_width
        count, tsum, touched = self.count[bank], self.tsum[bank], self.touched(bank)
        n = self.config.pixels
        self.count[bank] = np.zeros(n, dtype=self.count_dtype)
        self.tsum[bank] = np.zeros(n, dtype=self.tsum_dtype)
        self.n_total[bank] = 0
        self.s_total[bank] = 0
        self.n_stored[bank] = 0
        self._touched[bank] = []
        return count.reshape(h, w), tsum.reshape(h, w), touched

    def clear(self, bank: int) -> None:
        self.count[bank].fill(0)
        self.tsum[bank].fill(0)
        self.n_total[bank] = 0
        self.s_total[bank] = 0
        self.n_stored[bank] = 0
        self._touched[bank] = []


# ---------------------------------------------------------------------------------------------
class MeanUnit:
    """The window's comparison constant (the RTL's MeanUnit, one division per window).

    ``mean_fx = floor(S * 2**F / N)`` (0 when ``N == 0``: an empty bank, every bit clear), in
    ``[0, (2**T - 1) * 2**F]``, ``T + F`` bits unsigned. ``K_fx = clamp(mean_fx + thr_fx, -1,
    2**(T+F) - 1)``, signed ``T + F + 1`` bits. The clamp changes no decision of the Scanner:
    for ``K <= -1`` every pixel with ``count > 0`` passes (``tsum * 2**F >= 0 > count * K``),
    for ``K >= (2**T - 1) * 2**F`` none does (``tsum <= count * (2**T - 1)``).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config

    def compute(self, n_total: int, s_total: int, thr_fx: int) -> tuple[int, int]:
        """``(mean_fx, K_fx)`` from the totals and the window's ``thr_fx``."""
        cfg = self.config
        n_total, s_total, thr_fx = int(n_total), int(s_total), int(thr_fx)
        if n_total < 0 or s_total < 0 or s_total > n_total * ((1 << cfg.time_bits) - 1):
            raise ValueError(f"totals must satisfy 0 <= S <= N * (2**T - 1), not N = "
                             f"{n_total}, S = {s_total}")
        if not cfg.thr_min <= thr_fx <= cfg.thr_max:
            raise ValueError(f"thr_fx must be in [{cfg.thr_min}, {cfg.thr_max}], not {thr_fx!r}")
        mean = (s_total << cfg.frac_bits) // n_total if n_total else 0
        return mean, self._clamp(mean + thr_fx)

    def _clamp(self, k: int) -> int:
        """``k`` clamped to ``K_fx``'s range ``[-1, 2**(T+F) - 1]``."""
        return min(max(int(k), self.config.k_min), self.config.k_max)

    def time_test(self, mean_fx: int, coeffs: WindowCoeffs) -> "TimeTest | None":
        """The window's per-window time test (``config.per_window_test``; None elsewhere):
        with ``thr_c = max(thr_fx, floor_table[c - 1])`` for pixels of ``c = 1..FLOOR_COUNTS``
        events when ``coeffs.floor`` (else ``thr_fx``), ``K_hi(c) = clamp(mean_fx + thr_c)``
        and, ``two_sided``, ``K_lo(c) = clamp(mean_fx - thr_c)`` (clamped as ``K_fx``)."""
        cfg = self.config
        if not cfg.per_window_test:
            return None
        thr = int(coeffs.thr_fx)
        table = cfg.floor_table if coeffs.floor else (thr,) * FLOOR_COUNTS
        thrs = tuple(max(thr, int(f)) for f in table) + (thr,)
        edge = None
        if cfg.edge_ref and coeffs.edge_ref:
            half = 1 << (cfg.time_bits + cfg.frac_bits - 1)
            sides = ("left", "right", "top", "bottom")
            edge = EdgeTest(
                d0=tuple(int(getattr(coeffs, f"edge_{s}_d0")) for s in sides),
                dd=tuple(int(getattr(coeffs, f"edge_{s}_dd")) for s in sides),
                hi=tuple(int(mean_fx) + t for t in thrs),
                lo=tuple(int(mean_fx) - t for t in thrs),
                d_hi=tuple(half + t for t in thrs), d_lo=tuple(half - t for t in thrs))
        return TimeTest(k_hi=tuple(self._clamp(int(mean_fx) + t) for t in thrs),
                        k_lo=tuple(self._clamp(int(mean_fx) - t) for t in thrs)
                        if coeffs.two_sided else None,
                        clip=(int(coeffs.clip_left), int(coeffs.clip_right),
                              int(coeffs.clip_top), int(coeffs.clip_bottom)),
                        edge=edge)


@dataclass(frozen=True)
class TimeTest:
    """One window's time test on a configuration with ``per_window_test``
    (:meth:`MeanUnit.time_test`): ``k_hi`` / ``k_lo`` hold ``K`` of pixels of ``1..FLOOR_COUNTS``
    events and then of every other count (``FLOOR_COUNTS + 1`` values); ``k_lo`` None: one
    sided; ``clip``: the view clip's margins ``(left, right, top, bottom)`` in accumulator
    columns and rows."""

    k_hi: tuple[int, ...]
    k_lo: tuple[int, ...] | None
    clip: tuple[int, int, int, int]
    edge: "EdgeTest | None" = None


@dataclass(frozen=True)
class EdgeTest:
    """A window's edge reference (:meth:`MeanUnit.time_test` with ``coeffs.edge_ref``): per
    border (left, right, top, bottom) the displacement's ``d0`` and ``dd``
    (:data:`~evcollide.golden.config.EDGE_NAMES`), and per count class (as ``TimeTest.k_hi``)
    the unclamped ``mean + thr_c`` (``hi``), ``mean - thr_c`` (``lo``) and the spans ``half
    + thr_c`` (``d_hi``), ``half - thr_c`` (``d_lo``), ``half`` being half the window (``2**(T
    + F - 1)``)."""

    d0: tuple[int, int, int, int]
    dd: tuple[int, int, int, int]
    hi: tuple[int, ...]
    lo: tuple[int, ...]
    d_hi: tuple[int, ...]
    d_lo: tuple[int, ...]


# ---------------------------------------------------------------------------------------------
class Scanner:
    """The per-pixel test, in raster order, one pixel a clock (the RTL's Scanner).

    * time test: ``count > 0 and (tsum << F) > count * K_fx`` (the pixel's mean tau exceeds
      the global mean plus the threshold; no per-pixel division);
    * count test: ``count >= count_min``;
    * bit per ``config.score``: ``time``, ``count``, ``time_and_count`` (both),
      ``time_or_count`` (either).

    :meth:`scan` reads a bank, returns its images and the score mask, and clears the bank (the
    RTL writes zero behind its read, ready for window ``k + 2``).
    """

    def __init__(self, config: PipelineConfig):
        self.config = config

    def score(self, count, tsum, k_fx: int, touched=None, test: TimeTest | None = None
              ) -> np.ndarray:
        """The score mask (bool, the shape of ``count``) of count/tsum images. ``touched``
        (optional): the flat indices of every pixel with ``count > 0`` (any order), which
        saves a pass over the frame. ``test`` (a :class:`TimeTest`, configurations with
        ``per_window_test``): a pixel of ``c`` events passes the time test when it lies inside
        the clip's margins and ``(tsum << F) > c * K_hi(c)`` or, two-sided, ``(tsum << F) <
        c * K_lo(c)``, with the ``K`` of its count (``k_fx`` is then not used)."""
        cfg = self.config
        count = np.asarray(count)
        tsum = np.asarray(tsum)
        k = int(k_fx)
        if not cfg.k_min <= k <= cfg.k_max:
            raise ValueError(f"K_fx must be in [{cfg.k_min}, {cfg.k_max}], not {k_fx!r}")
        if count.shape != tsum.shape:
            raise ValueError(f"count and tsum must have one shape, not {count.shape} and "
                             f"{tsum.shape}")
        mode = cfg.score
        dt = _score_dtype(cfg)
        # Every test needs count > 0 (count_min >= 1), so only the touched pixels are computed.
        nz = np.flatnonzero(count) if touched is None else np.asarray(touched, dtype=np.int64)
        c = count.ravel()[nz].astype(dt)
        if mode != "count" and test is None:
            t_ok = (tsum.ravel()[nz].astype(dt) << cfg.frac_bits) > c * dt(k)
        elif mode != "count":
            sel = np.minimum(c, FLOOR_COUNTS + 1).astype(np.int64) - 1
            tsh = tsum.ravel()[nz].astype(dt) << cfg.frac_bits
            t_ok = tsh > c * np.asarray(test.k_hi, dtype=dt)[sel]
            if test.k_lo is not None:
                t_ok |= tsh < c * np.asarray(test.k_lo, dtype=dt)[sel]
            left, right, top, bottom = test.clip
            if left or right or top or bottom:
                width = count.shape[-1]
                col, row = nz % width, nz // width
                inside = ((col >= left) & (col < width - right)
                          & (row >= top) & (row < count.shape[0] - bottom))
                t_ok &= inside
                if test.edge is not None:
                    out = np.flatnonzero(~inside)
                    t_ok[out] = self._edge_ok(test, col[out], row[out], c[out], tsh[out],
                                              sel[out], count.shape)
        if mode != "time":
            c_ok = c >= cfg.count_min
        if mode == "time":
            ok = t_ok
        elif mode == "count":
            ok = c_ok
        elif mode == "time_and_count":
            ok = t_ok & c_ok
        else:
            ok = t_ok | c_ok
        out = np.zeros(count.shape, dtype=bool)
        out.ravel()[nz[ok]] = True
        return out

    def edge_level(self, edge: "EdgeTest", col, row, shape) -> tuple[np.ndarray, np.ndarray]:
        """The edge reference's ``(level, testable)`` of pixels at ``col``, ``row`` (arrays)
        of an ``shape`` (rows, columns) image. Per border ``s``, with the pixel's distance
        ``d`` from it (left: the column, right: ``width - 1 -`` it; top, bottom: rows) and its
        place ``a`` along it (the row for left and right, the column for top and bottom):
        the scene's displacement towards the border over the window, ``D = (d0 + dd * a) >>
        EDGE_D_SHIFT`` (``EDGE_D_FRAC`` fraction bits), and ``N = (2 b d + 1) <<
        EDGE_D_FRAC`` (twice the distance of the pixel's centre in the same units). A border
        with ``D > 0`` and ``N < 2 D`` is left after ``u = N / (2 D)`` of the window: the pixel
        is testable where ``N >= D`` (``u >= 1/2``) and its level is the deficit ``1 - u`` in
        steps of ``1 / L`` (``L = EDGE_LEVELS``), rounded to the nearest: ``L - floor((L N +
        D) / (2 D))`` (0 .. L/2; in the RTL a restoring division). Over the borders: testable
        where every border is, and the largest level (the earliest exit). Elsewhere level 0
        (in view all window)."""
        height, width = shape
        b = self.config.binning
        col = np.asarray(col, dtype=np.int64)
        row = np.asarray(row, dtype=np.int64)
        level = np.zeros(col.shape, dtype=np.int64)
        testable = np.ones(col.shape, dtype=bool)
        top = EDGE_LEVELS // 2
        for k, (d, a) in enumerate(((col, row), (width - 1 - col, row),
                                    (row, col), (height - 1 - row, col))):
            disp = (edge.d0[k] + edge.dd[k] * a) >> EDGE_D_SHIFT
            n = (2 * b * d + 1) << EDGE_D_FRAC
            leaves = (disp > 0) & (n < 2 * disp)
            safe = np.maximum(disp, 1)
            lv = EDGE_LEVELS - (2 * top * n + safe) // (2 * safe)
            level = np.where(leaves, np.maximum(level, lv), level)
            testable &= ~leaves | (n >= disp)
        return np.where(testable, level, 0), testable

    def _edge_ok(self, test: "TimeTest", col, row, c, tsh, sel, shape) -> np.ndarray:
        """The time test of pixels outside the clip with the edge reference: with the
        pixel's ``level`` L (:meth:`edge_level`), ``K'_hi = clamp(hi - ((L * d_hi) >> s))``
        and ``K'_lo = clamp(lo - ((L * d_lo) >> s))`` of its count class (``2**s`` =
        ``EDGE_LEVELS``: levels of ``1 / EDGE_LEVELS``); it passes where testable and
        ``(tsum << F) > c * K'_hi`` or, two-sided, ``< c * K'_lo``."""
        e = test.edge
        level, testable = self.edge_level(e, col, row, shape)
        shift = EDGE_LEVELS.bit_length() - 1
        cfg = self.config

        def k_of(base, span):
            k = np.asarray(base, dtype=np.int64)[sel] - (
                (level * np.asarray(span, dtype=np.int64)[sel]) >> shift)
            return np.clip(k, cfg.k_min, cfg.k_max).astype(tsh.dtype)

        ok = tsh > c * k_of(e.hi, e.d_hi)
        if test.k_lo is not None:
            ok |= tsh < c * k_of(e.lo, e.d_lo)
        return ok & testable

    def scan(self, accumulator: Accumulator, bank: int, k_fx: int,
             test: TimeTest | None = None):
        """``(count, tsum, score_mask)`` of ``bank`` (images acc_height x acc_width), and the
        bank cleared (its totals too)."""
        count, tsum, touched = accumulator.take(bank)
        return count, tsum, self.score(count, tsum, k_fx, touched, test)


# ---------------------------------------------------------------------------------------------
class Support3x3:
    """The support filter: a bit stays set when at least ``k`` of its four neighbours before
    it in raster order (west, north-west, north, north-east) are set, outside the image
    counting as clear (golden.morphology.support3x3). It runs before the 4x4 stages."""

    op = "support"

    def __init__(self, k: int):
        self.k = int(k)

    def __call__(self, mask: np.ndarray) -> np.ndarray:
        return support3x3(mask, self.k)


class Erode4x4:
    """4x4 erosion of rank ``k`` (default 16): ``k = 16`` is ``cv2.erode`` with ``np.ones((4,
    4))``: anchor (2, 2), rows r-2..r+1 and columns c-2..c+1, outside the image counts as set;
    below 16 a pixel stays when at least ``k`` of its window are set, outside the image
    counting as clear (golden.morphology.rank_erode4x4)."""

    op = "erode"

    def __init__(self, k: int = 16):
        self.k = check_rank(k)

    def __call__(self, mask: np.ndarray) -> np.ndarray:
        return rank_erode4x4(mask, self.k)


class Dilate4x4:
    """4x4 dilation, ``cv2.dilate`` with ``np.ones((4, 4))``: same window as Erode4x4,
    outside the image counts as clear (golden.morphology.dilate4x4)."""

    op = "dilate"

    def __call__(self, mask: np.ndarray) -> np.ndarray:
        return dilate4x4(mask)


# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WindowStatus:
    """End-of-window status record (each counter ``status_bits`` wide, saturating).

    ``window``: index k; ``events_in``: events that entered the pipeline in the window;
    ``out_of_frame``: dropped by the WarpUnit; ``saturated``: discarded by the Accumulator
    (pixel count full); ``dropped = out_of_frame + saturated`` (all events not stored);
    ``stored`` (events stored, N less the saturated ones) and ``time_total`` (= S, the tau sum
    of every event in the frame, stored or saturated); ``mean_fx``, ``k_fx``; ``mask_pixels``:
    set bits of the output mask. ``events_in == stored + dropped`` unless a counter
    saturated."""

    window: int
    events_in: int
    out_of_frame: int
    saturated: int
    dropped: int
    stored: int
    time_total: int
    mean_fx: int
    k_fx: int
    mask_pixels: int


class MaskOutput:
    """The window's outputs (the RTL's MaskOutput): the mask as set-pixel coordinates or
    packed raster words, and the :class:`WindowStatus` record."""

    def __init__(self, config: PipelineConfig):
        self.config = config

    def status(self, window: int, events_in: int, out_of_frame: int, saturated: int,
               stored: int, time_total: int, mean_fx: int, k_fx: int,
               mask: np.ndarray) -> WindowStatus:
        sat = self.config.status_max
        c = lambda v: min(int(v), sat)  # noqa: E731
        return WindowStatus(window=c(window), events_in=c(events_in),
                            out_of_frame=c(out_of_frame), saturated=c(saturated),
                            dropped=c(out_of_frame + saturated), stored=int(stored),
                            time_total=int(time_total), mean_fx=int(mean_fx), k_fx=int(k_fx),
                            mask_pixels=c(np.count_nonzero(mask)))

    @staticmethod
    def set_pixels(mask: np.ndarray) -> np.ndarray:
        """(n, 2) int64 ``(row, col)`` of the set pixels in raster order."""
        idx = np.flatnonzero(np.asarray(mask, dtype=bool))
        w = mask.shape[1]
        return np.stack([idx // w, idx % w], axis=1).astype(np.int64)

    @staticmethod
    def pack_words(mask: np.ndarray, word_bits: int = 32) -> np.ndarray:
        """The mask in raster order packed into ``word_bits``-bit words (8, 16, 32 or 64):
        pixel ``i`` is bit ``i % word_bits`` of word ``i // word_bits`` (LSB first); the last
        word is zero padded."""
        if word_bits not in (8, 16, 32, 64):
            raise ValueError(f"word_bits must be 8, 16, 32 or 64, not {word_bits!r}")
        bits = np.asarray(mask, dtype=bool).ravel()
        pad = (-bits.size) % word_bits
        if pad:
            bits = np.concatenate([bits, np.zeros(pad, dtype=bool)])
        by = np.packbits(bits, bitorder="little")
        return by.view(f"<u{word_bits // 8}").copy()


# ---------------------------------------------------------------------------------------------
@dataclass(eq=False)
class GoldenWindow:
    """One window through the golden pipeline: ``count`` / ``time_sum`` the bank's registers
    (acc_height x acc_width images in the memories' unsigned types, uint8 / uint16 for the
    defaults; ``time_sum`` in tau units), ``score_mask`` before
    and ``mask`` after morphology (bool), ``status`` (:class:`WindowStatus`), the
    ``coeffs`` used, and ``warp`` (the WarpResult, with its trace when asked for)."""

    index: int
    t_start_us: int
    count: np.ndarray
    time_sum: np.ndarray
    score_mask: np.ndarray
    mask: np.ndarray
    status: WindowStatus
    coeffs: WindowCoeffs
    warp: WarpResult | None = field(default=None, repr=False)


class GoldenPipeline:
    """The whole pipeline of one configuration, block by block (see the module docstring).

    Stage objects are attributes (``clock``, ``warp``, ``accumulator``, ``mean_unit``,
    ``scanner``, ``morphology`` (tuple of Support3x3 / Erode4x4 / Dilate4x4 per
    ``config.mask_stages``),
    ``mask_output``) so tests can drive each on its own.
    """

    def __init__(self, config: PipelineConfig):
        if not isinstance(config, PipelineConfig):
            raise ValueError(f"config must be a PipelineConfig, not {config!r}")
        self.config = config
        self.clock = WindowClock(config)
        self.warp = WarpUnit(config)
        self.accumulator = Accumulator(config)
        self.mean_unit = MeanUnit(config)
        self.scanner = Scanner(config)
        self.morphology = tuple(
            Support3x3(config.support) if s == "support" else
            Erode4x4(k) if s == "erode" else Dilate4x4()
            for s, k in zip(config.mask_stages, config.stage_ranks))
        self.mask_output = MaskOutput(config)

    def check_events(self, events: np.ndarray, t_start_us: int,
                     window_us: int | None = None) -> np.ndarray:
        """Validate one window's events (``window_us`` long, default the configuration's
        window); returns their dt (int64)."""
        if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE or events.ndim != 1:
            got = getattr(events, "dtype", type(events))
            raise ValueError(f"events must be a 1-D EVENT_DTYPE array, not {got}")
        t = events["t"]
        dt = self.clock.dt(t, t_start_us, window_us)
        _check_sorted(t)
        cfg = self.config
        for name, lim in (("x", cfg.width), ("y", cfg.height)):
            v = events[name]
            if v.size and int(v.max()) >= lim:
                i = int(np.flatnonzero(v >= lim)[0])
                raise ValueError(f"events[{i}].{name} = {int(v[i])} must be < {lim} "
                                 f"(sensor frame {cfg.width}x{cfg.height})")
        return dt

    def process_window(self, events: np.ndarray, window_index: int, t_start_us: int,
                       coeffs: WindowCoeffs, trace: bool = False) -> GoldenWindow:
        """Run one window: its events (EVENT_DTYPE, every ``t`` in ``[t_start, t_start + W)``,
        non-decreasing, ``x < width``, ``y < height``; else ValueError naming the first bad
        index), its index ``k`` (bank ``k % 2``) and start, and its coefficients."""
        cfg = self.config
        k = int(window_index)
        if k < 0:
            raise ValueError(f"window_index must be >= 0, not {window_index!r}")
        cfg.check_coeffs(coeffs)
        w_k = cfg.window_of(coeffs)
        dt = self.check_events(events, t_start_us, w_k)
        bank = k % 2
        wr = self.warp.warp(events["x"], events["y"], dt, coeffs, trace=trace)
        tau = self.clock.tau(dt[wr.in_frame], w_k)
        acc = self.accumulator.accumulate(bank, wr.addr, tau, check=False)
        n_total, s_total = self.accumulator.totals(bank)
        n_stored = self.accumulator.stored(bank)
        mean_fx, k_fx = self.mean_unit.compute(n_total, s_total, coeffs.thr_fx)
        test = self.mean_unit.time_test(mean_fx, coeffs)
        count, tsum, score_mask = self.scanner.scan(self.accumulator, bank, k_fx, test)
        mask = score_mask
        stages = self.morphology
        if cfg.per_window_rank:
            # the opening's erosion at this window's rank (the last erosion of the chain)
            last = max(n for n, s in enumerate(stages) if s.op == "erode")
            stages = stages[:last] + (Erode4x4(cfg.rank_of(coeffs)),) + stages[last + 1:]
        for stage in stages:
            mask = stage(mask)
        if not self.morphology:
            mask = score_mask.copy()
        status = self.mask_output.status(k, events.shape[0], wr.out_of_frame, acc.saturated,
                                         n_stored, s_total, mean_fx, k_fx, mask)
        return GoldenWindow(k, int(t_start_us), count, tsum, score_mask, mask, status, coeffs,
                            wr if trace else None)

    def run(self, events: np.ndarray,
            coeffs: WindowCoeffs | Callable[[int, int], WindowCoeffs],
            t_origin_us: int | None = None) -> Iterator[GoldenWindow]:
        """Every window of a sorted event stream, empty ones included, from window 0 (at
        ``t_origin``, default the first event) to the last event's. ``coeffs`` is one
        WindowCoeffs for all windows or a callable ``(k, t_start_us) -> WindowCoeffs``; each
        window is as long as its coefficients say (:meth:`PipelineConfig.window_of`)."""
        if not self.config.variable_windows:
            t0, bounds = self.clock.windows(events["t"], t_origin_us)
            for k in range(bounds.shape[0] - 1):
                t_start = self.clock.window_start(k, t0)
                c = coeffs(k, t_start) if callable(coeffs) else coeffs
                yield self.process_window(events[bounds[k]:bounds[k + 1]], k, t_start, c)
            return
        t = np.asarray(events["t"], dtype=np.int64)
        _check_sorted(t)
        if t.size == 0:
            return
        t_start = int(t[0]) if t_origin_us is None else int(t_origin_us)
        if int(t[0]) < t_start:
            raise ValueError(f"t[0] = {int(t[0])} us must be >= t_origin {t_start} us")
        lo, k = 0, 0
        while lo < t.size:
            c = coeffs(k, t_start) if callable(coeffs) else coeffs
            end = t_start + self.config.window_of(c)
            hi = int(np.searchsorted(t, end, side="left"))
            yield self.process_window(events[lo:hi], k, t_start, c)
            lo, t_start, k = hi, end, k + 1
