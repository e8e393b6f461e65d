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
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLICKER_PERIODS_US", "flicker_lock", "is_flicker", "drop_flicker"]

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
