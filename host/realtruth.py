"""Ground truth of static-camera recordings from their own events (docs/evaluation.md).

With a camera that does not move, a static scene makes no events: what fires is moving objects,
sensor noise, hot pixels and flicker. The truth of window k is built from the raw events alone,
with none of the pipeline's stages (no warp, no time score, no 4x4 morphology, no DBSCAN):

1. **Context**: the events of windows k-1, k and k+1 (a window at the start or end of the
   recording has only the neighbours it has). ``C(x)`` = context events at pixel x.
2. **Support** (noise and hot pixels out): a pixel is *supported* iff the context holds at
   least ``m_ctx`` events in the other pixels of its ``(2 r + 1)^2`` square,
   ``r = support_radius`` (2), i.e. ``box(C)(x) - C(x) >= m_ctx`` (the pixel itself never
   counts, so a hot pixel alone is never supported). It is a *core* pixel iff window k alone
   also holds at least ``m_own`` events there. An event of window k is supported iff its
   pixel is. The two minimums follow the recording's noise (``noise_adaptive``, default):
   ``lambda`` = the 25th percentile over 16 x 16 blocks of the context's events per pixel
   (moving objects and hot pixels fill few blocks); ``m_ctx`` = the smallest ``m >=
   support_min`` (3) and ``m_own`` the smallest ``m >= own_min`` (1) that a Poisson count of
   the noise alone (mean ``(n - 1) lambda`` over the context, ``(n - 1) lambda / windows`` in
   window k, ``n`` pixels in the square) reaches with probability at most ``noise_tail``
   (1e-3; scaled by ``320 * 240 / (width * height)`` on larger frames, so that a frame holds
   as many chance passes at any size). Without noise they are 3 and 1; at 1 Hz per pixel
   over 50 ms windows on 320 x 240, 12 and 7. The core test keeps the noise that a fast
   object's trail supports (its events of window k-1 or k+1) out of the box.
3. **Objects**: supported pixels holding events of window k are linked when their Chebyshev
   distance is at most ``link_px`` (default ``max(3, round(0.03 * max(width, height)))``:
   7 px at 240 x 180, 10 px at 320 x 240, 19 px at 640 x 480); every linked group with at least
   ``min_events`` (20) supported events of window k is one moving object, its box the
   bounding box of its *core* pixels (those that also pass window k's own test), kept when
   both extents are ``> min_extent`` (5).
4. **Flicker** (session 8): a group whose events (window k and its context, in the group's
   linked region) span at least ``flicker_periods`` (2.5) periods of 100 Hz or 120 Hz light
   (50 / 60 Hz mains) and lock to that period, ``R >= flicker_lock`` (0.6) where ``R`` is the
   event-weighted mean over the two polarities of ``|mean(exp(2 pi i t / P))|`` (0 for
   uniformly spread times, 1 for events at one phase; :mod:`evcollide.host.flicker`), is a
   lamp, a screen or a reflection of them: not a moving object. It becomes an *ignore* box
   (``synth.Box`` with ``moving`` false): a detection on it is neither demanded nor a false
   alarm. A moving object's events are
   spread over the period (``R`` about ``1 / sqrt(n)``); one seen only for a moment (its
   events within a few milliseconds) fails the span test and stays an object.
   Before step 1 (session 9), the events that :class:`evcollide.host.flicker.FlickerFilter`
   calls flicker (their pixel fired with their polarity in two of the four periods of that
   light before them, within ``flicker_filter_us``, 500 us; None: off) are dropped, and so
   is every event of a pixel where such events are at least half of its events in windows
   k-1..k+1 (the light the test let through). A room lit by flickering lamps, where every
   bright surface fires at its own phase and their union does not lock, would otherwise be
   one group with the objects in front of it.

Every other box is "moving" (the camera is static). This is a truth for *static-camera* recordings
only: with a moving camera every edge of the scene fires and becomes an "object".

``python -m evcollide.host.realtruth`` checks the construction on the static synthetic presets,
where the exact truth is known (it scores these boxes as if they were detections).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from evcollide.host.flicker import FLICKER_PERIODS_US, FlickerFilter, is_flicker
from evcollide.host.metrics import BoxT

__all__ = ["TruthParams", "link_grow", "noise_level", "poisson_minimum", "support_minimums",
           "against_exact", "estimate_noise_hz", "window_truth", "recording_truth",
           "iter_recording_truth"]


@dataclass(frozen=True)
class TruthParams:
    support_radius: int = 2
    support_min: int = 3
    own_min: int = 1
    noise_adaptive: bool = True
    noise_tail: float = 1e-3
    link_px: int | None = None
    min_events: int = 20
    min_extent: int = 5
    flicker_lock: float = 0.6
    flicker_periods: float = 2.5
    flicker_periods_us: tuple = FLICKER_PERIODS_US
    flicker_filter_us: int | None = 500

    def tail(self, pixels: int) -> float:
        """The per-pixel tail for a frame of ``pixels``: ``noise_tail`` up to 320 x 240,
        scaled down with the area beyond it (as many chance passes per frame at 1280 x 720)."""
        return float(self.noise_tail) * min(1.0, 76_800 / max(1, int(pixels)))

    def link(self, width: int, height: int) -> int:
        if self.link_px is not None:
            return int(self.link_px)
        return max(3, int(round(0.03 * max(width, height))))


def _box_sum(img: np.ndarray, r: int) -> np.ndarray:
    """Sum over the (2r+1)^2 square centred on each pixel, zero outside; exact integers."""
    h, w = img.shape
    p = np.zeros((h + 2 * r + 1, w + 2 * r + 1), dtype=np.int64)
    p[r + 1:r + 1 + h, r + 1:r + 1 + w] = img
    c = p.cumsum(0).cumsum(1)
    k = 2 * r + 1
    return c[k:k + h, k:k + w] - c[0:h, k:k + w] - c[k:k + h, 0:w] + c[0:h, 0:w]


def _grow_axis(mask: np.ndarray, s: int, axis: int) -> np.ndarray:
    """``mask`` dilated by ``s`` ones along ``axis`` (scipy's centred origin: offsets
    ``-(s - 1 - s // 2) .. s // 2`` around each output), by a running sum."""
    m = np.moveaxis(mask, axis, 0).astype(np.int32)
    n = m.shape[0]
    hi, lo = s // 2, s - 1 - s // 2          # output i sees inputs i - lo .. i + hi
    c = np.zeros((n + 1,) + m.shape[1:], dtype=np.int32)
    np.cumsum(m, axis=0, out=c[1:])
    idx = np.arange(n)
    top = np.minimum(idx + hi + 1, n)
    bot = np.maximum(idx - lo, 0)
    return np.moveaxis((c[top] - c[bot]) > 0, 0, axis)


def link_grow(mask: np.ndarray, s: int) -> np.ndarray:
    """``mask`` dilated by the ``s`` x ``s`` square (scipy's origin: the centre, ``s // 2``
    for an even ``s``), as a column then a row of running sums: the same set as
    ``scipy.ndimage.binary_dilation`` with the square, without its per-element passes (a
    38 x 38 square at 1280 x 720)."""
    if s <= 1:
        return mask.copy()
    return _grow_axis(_grow_axis(mask, s, 0), s, 1)


def noise_level(ctx: np.ndarray, block: int = 16) -> float:
    """Noise events per pixel of a count image: the 25th percentile over ``block`` x ``block``
    blocks (the frame's remainder left out) of the block's events per pixel."""
    h, w = ctx.shape
    hb, wb = h // block, w // block
    if hb == 0 or wb == 0:
        return float(ctx.mean()) if ctx.size else 0.0
    sums = ctx[:hb * block, :wb * block].reshape(hb, block, wb, block).sum(axis=(1, 3))
    return float(np.percentile(sums, 25)) / (block * block)


def poisson_minimum(mean: float, tail: float, floor: int) -> int:
    """The smallest ``m >= floor`` with ``P(Poisson(mean) >= m) <= tail``."""
    if mean <= 0:
        return int(floor)
    from scipy.stats import poisson
    return max(int(floor), int(poisson.isf(tail, mean)) + 1)


def support_minimums(ctx: np.ndarray, windows: int, params: "TruthParams"
                     ) -> tuple[int, int]:
    """``(m_ctx, m_own)`` of the support test (module docstring, step 2) for the context
    count image ``ctx`` over ``windows`` windows."""
    if not params.noise_adaptive:
        return int(params.support_min), int(params.own_min)
    n_other = (2 * params.support_radius + 1) ** 2 - 1
    lam = noise_level(ctx)
    tail = params.tail(ctx.size)
    return (poisson_minimum(n_other * lam, tail, params.support_min),
            poisson_minimum(n_other * lam / max(1, windows), tail,
                            params.own_min))


def estimate_noise_hz(rec, width: int, height: int, span_us: int = 1_000_000,
                      chunks=None) -> float:
    """Background activity of a recording in Hz per pixel: :func:`noise_level` of the event
    counts of its first ``span_us`` (or all of it, if shorter), over that span. Moving objects
    and hot pixels fill few of the 16 x 16 blocks; a moving camera's scene fills many (then
    the figure is the scene's event rate, not noise). ``chunks``: the event chunks to use
    instead of ``rec.chunks()`` (what the detector sees, e.g. with noise added)."""
    from evcollide.host.pipeline import frame_checked
    counts = np.zeros((height, width), dtype=np.int64)
    t0 = t_last = None
    src = rec.chunks() if chunks is None else chunks
    for ch in frame_checked(src, width, height, rec.where):
        ev = ch.events
        if ev.shape[0] == 0:
            continue
        if t0 is None:
            t0 = int(ev["t"][0])
        ev = ev[ev["t"] < t0 + int(span_us)]
        if ev.shape[0]:
            counts += _counts(ev, width, height)
            t_last = int(ev["t"][-1])
        if ev.shape[0] < ch.events.shape[0]:
            break
    if t0 is None or t_last is None or t_last <= t0:
        return 0.0
    return noise_level(counts) / ((t_last - t0) * 1e-6)


def _counts(events: np.ndarray, width: int, height: int) -> np.ndarray:
    if events.shape[0] == 0:
        return np.zeros((height, width), dtype=np.int64)
    addr = events["y"].astype(np.int64) * width + events["x"].astype(np.int64)
    return np.bincount(addr, minlength=width * height).reshape(height, width)


def _is_flicker(t: np.ndarray, p: np.ndarray, params: "TruthParams") -> bool:
    return is_flicker(t, p, params.flicker_lock, params.min_events, params.flicker_periods,
                      params.flicker_periods_us)


def window_truth(window_events: np.ndarray, context_events: list[np.ndarray], width: int,
                 height: int, params: TruthParams = TruthParams()) -> list:
    """The object boxes of one window: ``window_events`` are its events, ``context_events``
    the events of the neighbouring windows (not including the window's own). Moving objects'
    boxes are (row_min, col_min, row_max, col_max), inclusive; a flicker source's (step 4) is a
    :class:`evcollide.host.synth.Box` with ``moving`` false; in raster order of their first
    pixel."""
    from scipy import ndimage
    own = _counts(window_events, width, height)
    ctx = own.copy()
    for e in context_events:
        ctx += _counts(e, width, height)
    m_ctx, m_own = support_minimums(ctx, 1 + len(context_events), params)
    r = params.support_radius
    sup = (own > 0) & ((_box_sum(ctx, r) - ctx) >= m_ctx)
    # pixels that also have window k's own support: they alone set the boxes
    core = sup & ((_box_sum(own, r) - own) >= m_own) if m_own > 0 else sup
    if not sup.any():
        return []
    s = params.link(width, height)
    grown = link_grow(sup, s)
    labels, n = ndimage.label(grown, structure=np.ones((3, 3), dtype=bool))
    ev = np.bincount(np.where(sup, labels, 0).ravel(), weights=own.ravel(), minlength=n + 1)
    region = labels
    labels = np.where(core, labels, 0)
    boxes = []
    group_events = None
    for lab, sl in enumerate(ndimage.find_objects(labels, max_label=n), start=1):
        if sl is None or ev[lab] < params.min_events:
            continue
        r0, r1 = sl[0].start, sl[0].stop - 1
        c0, c1 = sl[1].start, sl[1].stop - 1
        if not (r1 - r0 > params.min_extent and c1 - c0 > params.min_extent):
            continue
        if group_events is None:                   # every event of the context, by region
            allev = np.concatenate([window_events, *context_events])
            group_events = (allev, region[allev["y"], allev["x"]])
        sel = group_events[1] == lab
        if _is_flicker(group_events[0]["t"][sel], group_events[0]["p"][sel], params):
            from evcollide.host.synth import Box
            boxes.append(Box(int(r0), int(c0), int(r1), int(c1), -1, moving=False))
        else:
            boxes.append((int(r0), int(c0), int(r1), int(c1)))
    return boxes


def iter_recording_truth(windows, width: int, height: int,
                         params: TruthParams = TruthParams()) -> Iterator[list[BoxT]]:
    """Truth boxes per window of an iterator of windows (objects with ``.events``, in order,
    consecutive), one list per window; holds three windows of events at a time."""
    flick = (FlickerFilter(width, height, params.flicker_filter_us, params.flicker_periods_us)
             if params.flicker_filter_us else None)
    buf: deque = deque()                     # _flagged windows k-1, k, k+1

    def truth(own: int) -> list[BoxT]:
        kept = _without_flicker(list(buf))
        return window_truth(kept[own], kept[:own] + kept[own + 1:], width, height, params)

    first = True
    for win in windows:
        ev = win.events
        buf.append(_flagged(ev, flick, width, height))
        if len(buf) == 2 and first:                  # window 0, its context window 1
            yield truth(0)
            first = False
        elif len(buf) == 3:
            yield truth(1)
            buf.popleft()
    if buf:                                          # the last window (or the only one)
        yield truth(len(buf) - 1)


def _flagged(ev: np.ndarray, flick, width: int, height: int) -> tuple:
    """One window for :func:`_without_flicker`: ``(events, flags, counts, flicker counts)``,
    each computed once (a window serves as context of its neighbours too); flags and counts
    None without a filter."""
    if flick is None:
        return ev, None, None, None
    f = flick.flicker(ev)
    return ev, f, _counts(ev, width, height), _counts(ev[f], width, height)


def _without_flicker(parts) -> list[np.ndarray]:
    """The events of ``parts`` (:func:`_flagged` of consecutive windows) less the flicker
    filter's events and every event of a pixel where they are at least half of that pixel's
    events in ``parts`` (a lit pixel's light that the test let through: a period it missed,
    a phase outside the tolerance)."""
    if parts[0][1] is None:
        return [p[0] for p in parts]
    total = sum(p[2] for p in parts)
    lit = sum(p[3] for p in parts)
    bad = (2 * lit >= np.maximum(total, 1)) & (lit > 0)
    return [ev[~f & ~bad[ev["y"], ev["x"]]] for ev, f, _, _ in parts]


def recording_truth(rec, window_us: int, width: int, height: int,
                    params: TruthParams = TruthParams(), max_windows: int | None = None
                    ) -> list[list[BoxT]]:
    """Truth of every window of ``rec`` (windowed as the runner does: origin = first event)."""
    from itertools import islice

    from evcollide.host.pipeline import frame_checked
    from evcollide.host.windows import iter_windows
    src = frame_checked(rec.chunks(), width, height, rec.where)
    wins = iter_windows(src, window_us, source=str(rec.path), origin_kind=rec.origin_kind,
                        where=rec.where)
    if max_windows is not None:
        wins = islice(wins, max_windows + 1)             # one more: the last one's context
    out = list(iter_recording_truth(wins, width, height, params))
    return out[:max_windows] if max_windows is not None else out


def against_exact(rec, window_us: int, params: TruthParams = TruthParams()):
    """The event truth of a synthetic recording ``rec`` scored as if it were a detector
    against the scene's exact boxes (a ``metrics.Tally``): detection area and recall near 1
    mean it marks every moving object and nothing else. Its flicker (ignore) boxes claim no
    object and are left out."""
    from evcollide.host.metrics import Tally, score_window, split_truth
    exact = rec.ground_truth(window_us)
    ours = recording_truth(rec, window_us, rec.width, rec.height, params)
    t = Tally()
    for k, boxes in enumerate(ours):
        req, ign = split_truth(exact[k] if k < len(exact) else [])
        t.add(score_window(req, [b for b in boxes if getattr(b, "moving", True)], ign), k)
    return t


def _validate(seed: int = 7, duration_s: float = 0.5, window_us: int = 10_000) -> None:
    """Score the event truth against the exact truth on the static synthetic presets."""
    from evcollide.host.metrics import Tally
    from evcollide.host.scenarios import make_scene
    total = Tally()
    print(f"{'preset':18s} {'windows':>7s} {'area %':>7s} {'each %':>7s} {'P':>5s} {'R':>5s}")
    for name in ("static", "dynamic_object_1", "dynamic_object_2", "dynamic_object_3",
                 "dynamic_object_4"):
        t = against_exact(make_scene(name, seed=seed, duration_s=duration_s), window_us)
        total.merge(t)
        s = t.summary()
        print(f"{name:18s} {s['windows']:7d} {100 * s['detection_area']:7.1f} "
              f"{100 * s['each_object']:7.1f} {s['precision']:5.2f} {s['recall']:5.2f}")
    s = total.summary()
    print(f"{'total':18s} {s['windows']:7d} {100 * s['detection_area']:7.1f} "
          f"{100 * s['each_object']:7.1f} {s['precision']:5.2f} {s['recall']:5.2f}")


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description="Check the event truth on static presets.")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--window-ms", type=float, default=10.0)
    a = ap.parse_args()
    _validate(a.seed, a.duration, int(round(a.window_ms * 1000)))
