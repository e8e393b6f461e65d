"""Cut a stream of event chunks into fixed time windows.

Window k holds ``t_origin + k*W <= t < t_origin + (k+1)*W``; ``t_origin`` is the earliest
timestamp of the first chunk unless given. Windows with no events are still emitted (an empty
window is a valid window with an empty mask).

Ordering: readers give events in file order. Events that arrive out of order by less than one
window are sorted into place (stable, so equal timestamps keep file order) and counted;
a timestamp more than one window behind the latest seen is a corrupt or concatenated file and
raises :class:`InputError` naming the file and line (or byte offset). To allow that sorting,
window k is emitted once an event at or past ``t_end(k) + W`` has been seen, or at the end.
Memory is bounded by about two windows of events plus one chunk.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers.base import EventChunk

__all__ = ["Window", "WindowStats", "iter_windows"]


@dataclass
class Window:
    index: int
    t_start_us: int
    t_end_us: int
    events: np.ndarray  # EVENT_DTYPE, sorted by t (stable)


@dataclass
class WindowStats:
    """Counts over a whole run, reported in the summary."""

    events: int = 0
    reordered: int = 0
    windows: int = 0
    t_origin_us: int | None = None
    extra: dict = field(default_factory=dict)


def iter_windows(chunks: Iterable[EventChunk], window_us: int, *, source: str = "recording",
                 origin_kind: str = "line", t_origin_us: int | None = None,
                 stats: WindowStats | None = None, t_stop_us: int | None = None,
                 where: Callable[[int], str] | None = None) -> Iterator[Window]:
    """Yield :class:`Window` s in order from ``chunks``.

    ``source`` and ``origin_kind`` ("line", "byte" or "event") only shape error messages, as
    ``file:LINE``, ``file:byte N``, ``file:event N``; ``where`` (a recording's own
    ``Recording.where``) replaces them.
    ``t_stop_us`` ends the stream early (events at or after it are not read further).
    """
    W = int(window_us)
    if W <= 0:
        raise ValueError(f"window_us must be positive, not {window_us!r}")
    stats = stats if stats is not None else WindowStats()
    pend_ev = np.zeros(0, dtype=EVENT_DTYPE)
    max_t = None
    k = 0
    t0 = t_origin_us

    def _where(origin) -> str:
        if where is not None:
            return where(int(origin))
        if origin_kind == "line":
            return f"{source}:{int(origin)}"
        return f"{source}:{origin_kind} {int(origin)}"

    for chunk in chunks:
        ev = chunk.events
        if ev.shape[0] == 0:
            continue
        t = ev["t"]
        if t0 is None:
            t0 = int(t.min())
            stats.t_origin_us = t0
        # backward jumps: against the running maximum, inside the chunk and across chunks
        run_max = np.maximum.accumulate(t)
        if max_t is not None:
            run_max = np.maximum(run_max, max_t)
        prev_max = np.concatenate([[max_t if max_t is not None else t[0]], run_max[:-1]])
        late = t < prev_max
        if np.any(late):
            lag = prev_max - t
            bad = np.nonzero(lag > W)[0]
            if bad.size:
                i = int(bad[0])
                error = InputError(
                    f"{_where(chunk.origin[i])}: timestamp {int(t[i])} us jumps back "
                    f"{int(lag[i]) / 1000:.3f} ms, more than a window (corrupt or "
                    f"concatenated file?)")
                # keep what came before the culprit: its windows are emitted, then the error
                ev, t, run_max, late = ev[:i], t[:i], run_max[:i], late[:i]
                if i:
                    max_t = int(run_max[-1])
                pend_ev = np.concatenate([pend_ev, ev]) if pend_ev.shape[0] else ev
                pend_ev = pend_ev[np.argsort(pend_ev["t"], kind="stable")]
                stats.events += int(ev.shape[0])
                stats.reordered += int(np.count_nonzero(late))
                if max_t is not None:
                    while t0 + (k + 1) * W <= max_t:
                        t_end = t0 + (k + 1) * W
                        n = int(np.searchsorted(pend_ev["t"], t_end, side="left"))
                        yield Window(k, t0 + k * W, t_end, pend_ev[:n])
                        stats.windows += 1
                        pend_ev = pend_ev[n:]
                        k += 1
                raise error
            stats.reordered += int(np.count_nonzero(late))
        if np.any(t < t0):
            i = int(np.nonzero(t < t0)[0][0])
            raise InputError(f"{_where(chunk.origin[i])}: timestamp {int(t[i])} us lies before "
                             f"the recording's start {t0} us")
        max_t = int(run_max[-1])
        stats.events += int(ev.shape[0])
        pend_ev = np.concatenate([pend_ev, ev]) if pend_ev.shape[0] else ev
        if np.any(late):
            pend_ev = pend_ev[np.argsort(pend_ev["t"], kind="stable")]
        # emit every window whose end is at least a window behind the latest event
        # complete: no event within the one-window tolerance can still fall into them
        ready_k = (max_t - W - t0) // W - 1
        while k <= ready_k:
            if t_stop_us is not None and t0 + k * W >= t_stop_us:
                return
            t_end = t0 + (k + 1) * W
            n = int(np.searchsorted(pend_ev["t"], t_end, side="left"))
            yield Window(k, t0 + k * W, t_end, pend_ev[:n])
            stats.windows += 1
            pend_ev = pend_ev[n:]
            k += 1
        if t_stop_us is not None and max_t >= t_stop_us + W:
            break
    if t0 is None:
        return
    last_k = (max_t - t0) // W
    if t_stop_us is not None:
        last_k = min(last_k, (t_stop_us - 1 - t0) // W)
    while k <= last_k:
        t_end = t0 + (k + 1) * W
        n = int(np.searchsorted(pend_ev["t"], t_end, side="left"))
        yield Window(k, t0 + k * W, t_end, pend_ev[:n])
        stats.windows += 1
        pend_ev = pend_ev[n:]
        k += 1
