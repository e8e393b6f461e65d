"""Event filters of the dissertation's future work (section 6.2.1.4), host side, vectorised.

* :class:`ActivityFilter`: the background-activity filter (Delbruck 2008, the "activity
  filter" of the dissertation's reference [46]). Every event writes its timestamp into the eight
  neighbouring cells of a timestamp map (not its own); an event passes iff the value in its own
  cell is at most ``dt_us`` older than the event, i.e. iff some 8-neighbour (never the pixel
  itself, so a lone hot pixel cannot support itself) fired at most ``dt_us`` before it (ties in
  time count as before when the neighbour comes first in the stream). Pixels outside the frame
  never fire. The map persists across calls (windows), so the first events of a window see the
  last events of the one before.
* :func:`polarity_filter`: keep only events of one polarity (reference [45]: "only positive or
  negative events are processed, never both").
* :class:`EventFilter`: the chain the runner applies to every window (flicker, activity, then
  polarity; the flicker filter is :class:`evcollide.host.flicker.FlickerFilter`).
* :func:`add_background_activity`: the opposite, for robustness studies: a recording's chunks
  with Poisson background activity added (``evaluate --add-noise-hz``).

Events are ``EVENT_DTYPE`` arrays; every filter returns a new array of the events kept, in
their input order. ``ActivityFilter`` wants non-decreasing timestamps (the windowing layer
delivers them sorted) and raises ValueError otherwise.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ActivityFilter", "polarity_filter", "EventFilter", "add_background_activity"]

_NEVER = np.iinfo(np.int64).min // 2

_NEIGHBOURS = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx)


class ActivityFilter:
    """Background-activity filter with support time ``dt_us`` on a ``width x height`` frame.

    ``__call__(events)`` returns the events that pass and updates the timestamp map; cost
    O(n log n) for n events (one sort of 9 n keys), no loop over events.
    """

    def __init__(self, width: int, height: int, dt_us: int = 2000):
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"frame must be positive, not {width}x{height}")
        if int(dt_us) <= 0:
            raise ValueError(f"dt_us must be positive, not {dt_us!r}")
        self.width, self.height, self.dt_us = int(width), int(height), int(dt_us)
        # padded by one cell on every side so that neighbour writes never leave the map
        self._pw = self.width + 2
        self._last = np.full((self.height + 2) * self._pw, _NEVER, dtype=np.int64)
        self.seen = 0
        self.kept = 0

    def reset(self) -> None:
        self._last.fill(_NEVER)

    def support_time(self, events: np.ndarray) -> np.ndarray:
        """Per event, the latest time (us) any 8-neighbour fired before it (earlier calls
        included), or a very negative number when none did; updates the map."""
        n = int(events.shape[0])
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        t = events["t"].astype(np.int64)
        if np.any(np.diff(t) < 0):
            raise ValueError("ActivityFilter needs events sorted by time")
        x = events["x"].astype(np.int64)
        y = events["y"].astype(np.int64)
        if int(x.max()) >= self.width or int(y.max()) >= self.height:
            raise ValueError(f"event outside the {self.width}x{self.height} frame")
        pix = (y + 1) * self._pw + (x + 1)
        offs = np.array([dy * self._pw + dx for dy, dx in _NEIGHBOURS], dtype=np.int64)
        writes = (pix[:, None] + offs[None, :]).ravel()          # event i -> 8 cells
        idx = np.arange(n, dtype=np.int64)
        cell = np.concatenate([pix, writes])
        # queries of event i sort before the writes of event i, after those of events < i
        seq = np.concatenate([2 * idx, 2 * np.repeat(idx, len(offs)) + 1])
        when = np.concatenate([t, np.repeat(t, len(offs))])
        order = np.lexsort((seq, cell))
        c_s = cell[order]
        w_s = order >= n
        t_s = when[order]
        pos = np.arange(order.shape[0], dtype=np.int64)
        last_w = np.maximum.accumulate(np.where(w_s, pos, -1))
        new_cell = np.empty(order.shape[0], dtype=bool)
        new_cell[0] = True
        new_cell[1:] = c_s[1:] != c_s[:-1]
        start = np.maximum.accumulate(np.where(new_cell, pos, 0))
        inside = last_w >= start                       # a write to this cell earlier in chunk
        prev = np.where(inside, t_s[np.maximum(last_w, 0)], self._last[c_s])
        support = np.empty(n, dtype=np.int64)
        q = ~w_s
        support[order[q]] = prev[q]
        # the map keeps, per cell, the time of the last write of this chunk
        end = np.flatnonzero(np.append(new_cell[1:], True))
        has = last_w[end] >= start[end]
        self._last[c_s[end[has]]] = t_s[last_w[end[has]]]
        return support

    def __call__(self, events: np.ndarray) -> np.ndarray:
        sup = self.support_time(events)
        keep = (events["t"].astype(np.int64) - sup) <= self.dt_us
        self.seen += int(events.shape[0])
        self.kept += int(keep.sum())
        return events[keep]


def polarity_filter(events: np.ndarray, polarity: int) -> np.ndarray:
    """The events of polarity ``polarity`` (0 or 1)."""
    if polarity not in (0, 1):
        raise ValueError(f"polarity must be 0 or 1, not {polarity!r}")
    return events[events["p"] == polarity]


class EventFilter:
    """The host-side filters of one run, applied to each window's events in order: the
    flicker filter (``flicker_us``, its tolerance), the activity filter (``activity_us`` > 0)
    and then the polarity filter (``polarity`` 0 or 1). ``seen`` / ``kept`` count events over
    the run."""

    def __init__(self, width: int, height: int, activity_us: int | None = None,
                 polarity: int | None = None, flicker_us: int | None = None):
        from evcollide.host.flicker import FlickerFilter
        self.flicker = FlickerFilter(width, height, flicker_us) if flicker_us else None
        self.activity = ActivityFilter(width, height, activity_us) if activity_us else None
        if polarity is not None and polarity not in (0, 1):
            raise ValueError(f"polarity must be 0 or 1, not {polarity!r}")
        self.polarity = polarity
        self.seen = 0
        self.kept = 0

    def __bool__(self) -> bool:
        return (self.flicker is not None or self.activity is not None
                or self.polarity is not None)

    def describe(self) -> str:
        parts = []
        if self.flicker is not None:
            parts.append(f"flicker {self.flicker.tol_us} us")
        if self.activity is not None:
            parts.append(f"activity {self.activity.dt_us} us")
        if self.polarity is not None:
            parts.append(f"polarity {self.polarity}")
        return ", ".join(parts) or "none"

    def __call__(self, events: np.ndarray) -> np.ndarray:
        self.seen += int(events.shape[0])
        out = events
        if self.flicker is not None:
            out = self.flicker(out)
        if self.activity is not None:
            out = self.activity(out)
        if self.polarity is not None:
            out = polarity_filter(out, self.polarity)
        self.kept += int(out.shape[0])
        return out


def add_background_activity(chunks, width: int, height: int, rate_hz: float, seed: int = 0):
    """The ``chunks`` (EventChunk iterable, a recording's) with background activity added:
    Poisson events at ``rate_hz`` per pixel, uniform over the frame and in time, random
    polarity, seeded, over the span from the first event to the last. Each chunk gets the
    noise of the time since the previous chunk's latest event up to its own, merged in time
    order (a stable sort, so the chunk's own events keep their order among equal times); a
    noise event's origin is that of the recording's event after it (or before it, at the
    chunk's end), so a message about it points near its place in the file."""
    from evcollide.host.readers.base import EventChunk
    rate = float(rate_hz)
    if not (np.isfinite(rate) and rate >= 0):
        raise ValueError(f"rate_hz must be a finite number >= 0, not {rate_hz!r}")
    rng = np.random.default_rng(seed)
    per_us = rate * int(width) * int(height) * 1e-6
    last = None
    for ch in chunks:
        ev = ch.events
        if rate == 0 or ev.shape[0] == 0:
            yield ch
            continue
        t = ev["t"].astype(np.int64)
        hi = int(t.max())
        lo = int(t.min()) if last is None else last
        last = max(hi, lo)
        span = hi - lo
        n = int(rng.poisson(per_us * span)) if span > 0 else 0
        if n == 0:
            yield ch
            continue
        noise = np.zeros(n, dtype=ev.dtype)
        noise["t"] = lo + 1 + rng.integers(0, span, n)
        noise["x"] = rng.integers(0, int(width), n)
        noise["y"] = rng.integers(0, int(height), n)
        noise["p"] = rng.integers(0, 2, n)
        merged = np.concatenate([ev, noise])
        order = np.argsort(merged["t"], kind="stable")
        real = order < ev.shape[0]
        # the origin of the next real event in the merged order (the last real one at the end)
        idx = np.where(real, order, -1)
        nxt = np.minimum.accumulate(np.where(real, np.arange(order.size), order.size)[::-1])[::-1]
        prev = np.maximum.accumulate(np.where(real, np.arange(order.size), -1))
        src = np.where(nxt < order.size, nxt, prev)
        origin = np.asarray(ch.origin)[np.where(real, idx, order[src])]
        yield EventChunk(merged[order], origin)
