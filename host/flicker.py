"""Flicker: event clusters phase-locked to the light of 50 / 60 Hz mains (docs/evaluation.md).

A lamp, a screen or a reflection of them driven from the mains changes its brightness at 100
or 120 Hz, so a still camera sees its pixels fire at one phase of that period, window after
window, at the same place. A moving object's events are spread over the period. Two users:
the event truth of static-camera recordings (``host/realtruth.py``, step 4: such a cluster is
an ignore box, not a moving object) and the host's detection filter (``drop_flicker``: the
``default`` profile's ``flicker_lock``), which runs after the clustering, on the window's
events inside each detection's box, like the box filter ``min_extent``.

``R`` (:func:`flicker_lock`): the event-weighted mean over the two polarities of the resultant
length ``|mean(exp(2 pi i t / P))|`` of the events' phases; about ``1 / sqrt(n)`` for ``n``
times spread over the period, 1 for events at one phase. A cluster is flicker
(:func:`is_flicker`) when it holds at least ``min_events`` events spanning at least
``periods`` (2.5) periods and ``R >= lock`` for ``P`` = 10 ms or 8.33 ms: the span test keeps
an object seen only for a moment (its events within a few ms: trivially at one phase) an
object.

The cluster lock misses light that flickers over much of the scene: a room lit by lamps whose
light follows a sine, where every bright surface fires at its own phase of the period (pixels
spread over the rising half: ``R`` of their union far below any lock, and the walker in front
merged with them). :class:`FlickerFilter` tests each event instead, before the pipeline (the
``default`` profile's ``flicker_filter_us``): an event is flicker when its pixel fired with the
same polarity in at least two of the four periods before it (``t - k P``, k = 1..4, within
``tol_us``), for ``P`` = 10 ms or 8.33 ms. Light on the mains does that period after period at
a stable phase whatever its waveform (two of four: a period missed now and then, a phase off
by more than the tolerance once, still caught); a moving object's texture passes a pixel at no
fixed period (chance matches at ``r`` events a second per pixel and polarity: about
``6 (2 tol r)^2`` of its events, 0.6 % at 50 events a second and 0.5 ms; a walker loses 1 %).
An event in the stream's first four periods, without that history, also counts the four
periods after it (as far as the events of the call reach: the filter sees a whole window at a
time). A source that fires in fewer than half of its periods passes. Light at a divisor of
those periods (50 / 60 Hz, 200 / 240 Hz, PWM at multiples of them) matches too.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLICKER_PERIODS_US", "flicker_lock", "is_flicker", "drop_flicker", "FlickerFilter"]

#: The periods of mains light: 100 Hz (50 Hz mains) and 120 Hz (60 Hz mains).
FLICKER_PERIODS_US = (10_000.0, 1e6 / 120)


def flicker_lock(t_us, p, period_us: float) -> float:
    """``R`` of the events at times ``t_us`` (us) with polarities ``p`` for ``period_us``;
    0 with no events."""
    t = np.asarray(t_us, dtype=np.float64)
    n = int(t.shape[0])
    if n == 0:
        return 0.0
    ph = np.exp(2j * np.pi * (t % period_us) / period_us)
    pol = np.asarray(p)
    return float(sum(abs(ph[pol == v].sum()) for v in (0, 1))) / n


def is_flicker(t_us, p, lock: float = 0.6, min_events: int = 20, periods: float = 2.5,
               periods_us=FLICKER_PERIODS_US) -> bool:
    """Whether the events ``(t_us, p)`` of one cluster are a flicker source (module
    docstring)."""
    t = np.asarray(t_us)
    if t.shape[0] < int(min_events):
        return False
    span = float(t.max() - t.min())
    return any(span >= float(periods) * per and flicker_lock(t, p, per) >= float(lock)
               for per in periods_us)


def drop_flicker(detections, events: np.ndarray, lock: float, min_events: int = 20):
    """``(kept, dropped)``: the detections whose box (full-resolution, inclusive) holds events
    of ``events`` (the window's) that :func:`is_flicker` calls flicker are dropped."""
    kept, dropped = [], []
    x, y = events["x"], events["y"]
    for d in detections:
        r0, c0, r1, c1 = d.bbox
        sel = (y >= r0) & (y <= r1) & (x >= c0) & (x <= c1)
        if is_flicker(events["t"][sel], events["p"][sel], lock, min_events):
            dropped.append(d)
        else:
            kept.append(d)
    return kept, dropped


class FlickerFilter:
    """Drops events of pixels that fire at the period of mains light (module docstring).

    ``__call__(events)`` (sorted by time, consecutive calls consecutive in time: a run's
    windows) returns the events kept and keeps the last ``4 P + tol`` of events for the next
    call. ``seen`` / ``dropped`` count events. Cost O(n log n) a call (one sort), no loop over
    events."""

    def __init__(self, width: int, height: int, tol_us: int = 500,
                 periods_us=FLICKER_PERIODS_US, repeats: int = 4, need: int = 2):
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"frame must be positive, not {width}x{height}")
        periods = tuple(float(v) for v in periods_us)
        if int(tol_us) <= 0 or any(int(tol_us) * 2 >= v for v in periods):
            raise ValueError(f"tol_us must be positive and below half of every period, not "
                             f"{tol_us!r}")
        if not 1 <= int(need) <= int(repeats):
            raise ValueError(f"need 1 <= need <= repeats, not need {need!r} of {repeats!r}")
        self.width, self.height = int(width), int(height)
        self.tol_us, self.periods_us = int(tol_us), periods
        self.repeats, self.need = int(repeats), int(need)
        self._back = int(round(self.repeats * max(periods))) + self.tol_us
        self._tail = None
        self._t_first = None
        self.seen = 0
        self.dropped = 0

    def flicker(self, events: np.ndarray) -> np.ndarray:
        """Per event of ``events``, whether it is flicker; updates the history."""
        n = int(events.shape[0])
        if n == 0:
            return np.zeros(0, dtype=bool)
        hist = events if self._tail is None else np.concatenate([self._tail, events])
        n_old = hist.shape[0] - n
        t = hist["t"].astype(np.int64)
        if np.any(np.diff(t) < 0):
            raise ValueError("FlickerFilter needs events sorted by time")
        if self._t_first is None:
            self._t_first = int(t[0])
        # events with less than the look-back of history before them (the stream's start)
        # also look forward, as far as this call's events reach
        early = t[n_old:] < self._t_first + self._back
        t = t - int(t[0])
        key = ((hist["y"].astype(np.int64) * self.width + hist["x"].astype(np.int64)) * 2
               + (hist["p"] > 0))
        # one sorted line: pixel-polarity groups far enough apart that no look-back window
        # of one reaches into the next
        span = int(t[-1]) + self._back + 1
        k_all = key * span + t
        k_sorted = np.sort(k_all)
        # the queries in sorted order too: searchsorted walks the array once (10x faster
        # than in time order on a few million events)
        q_order = np.argsort(k_all[n_old:], kind="stable")
        q = k_all[n_old:][q_order]
        early = early[q_order]
        flick = np.zeros(n, dtype=bool)

        def matched(centre):
            lo = np.searchsorted(k_sorted, centre - self.tol_us, side="left")
            return np.searchsorted(k_sorted, centre + self.tol_us, side="right") > lo

        for period in self.periods_us:
            hits = np.zeros(n, dtype=np.int32)
            for k in range(1, self.repeats + 1):
                back = int(round(k * period))
                hits += matched(q - back)
                if early.any():
                    hits[early] += matched(q[early] + back)
            flick |= hits >= self.need
        out = np.empty(n, dtype=bool)
        out[q_order] = flick
        self._tail = hist[t >= int(t[-1]) - self._back]
        return out

    def __call__(self, events: np.ndarray) -> np.ndarray:
        flick = self.flicker(events)
        self.seen += int(events.shape[0])
        self.dropped += int(flick.sum())
        return events[~flick]
