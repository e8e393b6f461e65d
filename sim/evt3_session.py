"""A RAW EVT 3.0 recording's words through the simulated board front end and pipeline.

:class:`Evt3Session` is an :class:`~evcollide.sim.session.RtlSession` on the word-input build
(:func:`~evcollide.sim.fastsim.build_fastsim` with ``evt3=True``:
:class:`~evcollide.sim.evt3_top.Evt3ProbedTop`): the host queues the file's 16-bit words as
they are, and the RTL's own Evt3Decoder and TimeClamp turn them into the pipeline's events and
ticks, as on the board. The host queues each window's coefficient set and collects the
window; it never hands the RTL a decoded event.

What the host still computes, with the golden twins of the front end
(:class:`FrontEndShadow`: :class:`evcollide.golden.evt3.Evt3Decoder` and
:class:`~evcollide.golden.evt3.TimeClamp`, each item with the index of the word that produced
it), is where the RTL's windows are, so that it can feed exactly the words a window needs:

* window 0 starts at the first event the clamp passes on (the WindowClock's ``t_origin``),
  window ``k`` is ``[origin + k W, origin + (k + 1) W)``;
* window ``k`` closes on the first item the clamp passes on (an event inside the sensor, or a
  TIME_HIGH tick) with ``t >= origin + (k + 1) W``; the host queues the words up to and
  including that item's word (none when an earlier word already closed the window);
* windows run from 0 to the window of the last event (as the host's own windowing,
  :func:`evcollide.host.windows.iter_windows`); after the file's last word the host appends
  TIME_HIGH words (:func:`closing_words`, what a silent sensor sends every 4096 us) until a
  tick closes the last window.

Per window (:class:`Evt3Window`): the :class:`~evcollide.sim.session.RtlWindow` (images
from the scan probes, mask, status, clocks; its ``events`` is the shadow's count), the events
the clamp delivered into the pipeline during the window (from ``probe_event``, times made
absolute again from the origin), the shadow's events (what the specification says it should
have delivered), and the front end's counters: ``totals`` are the ``counters`` port when the
window's ``MASK_PIXELS`` word left (cumulative since reset, as the board reports them after
each window; the words queued by then are the window's own through its closing word, all
decoded by that clock), ``counters`` the difference from the previous window's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from evcollide.golden.config import PipelineConfig, WindowCoeffs
from evcollide.golden.evt3 import ITEM_DTYPE, ITEM_EVENT, Evt3Decoder, TimeClamp
from evcollide.golden.types import EVENT_DTYPE
from evcollide.hdl.codec import coeff_word
from evcollide.hdl.layouts import layouts
from evcollide.host.readers.evt import decode_evt3_indexed

from .evt3_top import FRONT_END_COUNTERS
from .fastsim import FastBuild, build_fastsim
from .session import RtlSession, RtlWindow

__all__ = ["FrontEndShadow", "closing_words", "Evt3Window", "Evt3Session"]

_T_BITS = 32


class FrontEndShadow:
    """The front end's item stream on the host: the golden decoder (with ticks) and clamp of
    ``config``'s sensor frame, block by block, each item with its word's index in the whole
    stream (``words`` words seen so far)."""

    def __init__(self, config: PipelineConfig):
        self.decoder = Evt3Decoder(ticks=True)
        self.clamp = TimeClamp(config.width, config.height)
        self.words = 0

    def feed(self, words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(items, word_index)`` the clamp passes on for the next ``words`` (uint16):
        ITEM_DTYPE items (clamped times), int64 word indices counted from the stream's start."""
        w = np.ascontiguousarray(words, dtype=np.uint16)
        prev = self.decoder.state
        items = self.decoder.decode(w)
        _, wi, _, _ = decode_evt3_indexed(w, prev)
        # the golden decoder's items are its events and one tick per TIME_HIGH word (all of
        # them are at or after the start), merged in word order
        ticks = np.flatnonzero((w >> 12) == 0x8)
        idx = np.sort(np.concatenate([wi, ticks]))
        if idx.shape[0] != items.shape[0]:
            raise AssertionError(f"front-end shadow: {items.shape[0]} items, {idx.shape[0]} "
                                 f"word indices")
        bad = (items["kind"] == ITEM_EVENT) & ((items["x"] >= self.clamp.width)
                                               | (items["y"] >= self.clamp.height))
        kept = self.clamp.apply(items)
        idx = idx[~bad] + self.words
        self.words += int(w.shape[0])
        return kept, idx


def closing_words(time_high: int, wraps: int, t_us: int) -> np.ndarray:
    """TIME_HIGH words (uint16) that take a decoder whose time base stands at ``time_high``
    with ``wraps`` 24-bit wraps to a tick at or after ``t_us`` (absolute, wraps included):
    steps of at most 1024 (4.2 ms) so that each wrap past 2**24 is counted (a step down of
    2048 or more), the last one the first 4096 us period at or after ``t_us``; one word at the
    current value when the time base is there already."""
    now = (int(wraps) << 12) + int(time_high)
    goal = -(-int(t_us) // 4096)
    highs = np.arange(now + 1024, goal, 1024, dtype=np.int64) if goal > now else \
        np.zeros(0, np.int64)
    highs = np.concatenate([highs, [max(goal, now)]])
    return (0x8000 | (highs & 0xFFF)).astype(np.uint16)


@dataclass(eq=False)
class Evt3Window:
    """One window of a word-fed run (see the module docstring). ``delivered`` / ``expected``:
    EVENT_DTYPE, absolute times; ``counters`` / ``totals``: :data:`FRONT_END_COUNTERS` ->
    int; ``closing_words``: host TIME_HIGH words queued after the file's end for this
    window."""

    index: int
    t_start_us: int
    t_end_us: int
    rtl: RtlWindow
    delivered: np.ndarray
    expected: np.ndarray
    counters: dict
    totals: dict
    closing_words: int = 0


class Evt3Session(RtlSession):
    """An EVT 3.0 word stream through the simulated board front end and pipeline (see the
    module docstring). ``build``: an existing word-input :class:`FastBuild` of ``config``
    (default: built or taken from the cache, ``geometry`` banks); ``score`` / ``count_min``:
    the run-time inputs (default: the config's); ``log``: the build message."""

    def __init__(self, config: PipelineConfig, *, score: str | None = None,
                 count_min: int | None = None, build: FastBuild | None = None,
                 geometry: str = "sim", log=None):
        build = build or build_fastsim(config, geometry=geometry, evt3=True, log=log)
        if not build.front_end:
            raise ValueError("Evt3Session needs a word-input build (build_fastsim evt3=True)")
        super().__init__(config, build=build, score=score, count_min=count_min)
        ev = layouts(config, _T_BITS).event_in
        self._ev_fields = {f: (ev[f].offset, ev[f].width) for f in ("x", "y", "p", "t")}

    def _reset_state(self) -> None:
        super()._reset_state()
        self._front = np.zeros(0, np.uint64)
        self._snaps = np.zeros((0, len(FRONT_END_COUNTERS)), np.uint64)
        self._last_totals = dict.fromkeys(FRONT_END_COUNTERS, 0)
        self._in_base = 0

    def _run(self, target: int, max_cycles: int):
        r = super()._run(target, max_cycles)
        self._front = np.concatenate([self._front, r.front_events])
        self._snaps = np.concatenate([self._snaps, r.counter_snaps])
        return r

    def _item_cycles(self, index: int):
        # The per-word transfer clocks are kept only from the current window's closing word
        # on (the next window may start there), so a long recording does not hold 16 bytes a
        # word since the reset: ``_in_base`` is the stream index of ``_in_cyc[0]``.
        start, n = self._span[index]
        self._span[index] = (start - self._in_base, n)
        out = super()._item_cycles(index)
        cut = start - self._in_base + n - 1
        self._in_cyc, self._in_wait = self._in_cyc[cut:], self._in_wait[cut:]
        self._in_base += cut
        return out

    # ---- feeding -----------------------------------------------------------------------------
    def feed_words(self, index: int, words: np.ndarray, coeffs: WindowCoeffs,
                   events: int = 0) -> None:
        """Queue window ``index``'s coefficient set (windows in order from 0) and ``words``:
        the stream's next words through the one that closes the window (empty when an earlier
        word closed it already; then the window's clocks are that word's). ``events``: the
        window's expected event count (kept as ``RtlWindow.events``)."""
        if index != self.fed:
            raise ValueError(f"windows must be fed in order: expected window {self.fed}, "
                             f"not {index}")
        w = np.asarray(words, dtype=np.uint16).astype(np.uint64)
        n = int(w.shape[0])
        if n == 0 and self._queued == 0:
            raise ValueError(f"window {index} has no words and none were queued before it")
        self.sim.send_coeffs([coeff_word(self.config, coeffs)])
        self.sim.send_items(w)
        self._span[index] = (self._queued, n) if n else (self._queued - 1, 1)
        self._queued += n
        self._events[index] = int(events)
        self.fed += 1

    # ---- results -----------------------------------------------------------------------------
    def _take_delivered(self, origin: int, t_end: int) -> np.ndarray:
        """The probed events before ``t_end`` (absolute), removed from the probe buffer."""
        words = self._front
        f = self._ev_fields

        def field_of(name):
            off, width = f[name]
            return (words >> np.uint64(off)) & np.uint64((1 << width) - 1)

        t_mod = field_of("t").astype(np.int64)
        t = origin + ((t_mod - origin) % (1 << _T_BITS))
        n = int(np.searchsorted(t, t_end, side="left"))
        ev = np.empty(n, dtype=EVENT_DTYPE)
        ev["t"] = t[:n]
        for name in ("x", "y", "p"):
            ev[name] = field_of(name)[:n]
        self._front = words[n:]
        return ev

    def _take_totals(self) -> tuple[dict, dict]:
        if self._snaps.shape[0] == 0:
            raise RuntimeError("the harness reported no counter snapshot for a window")
        row = self._snaps[0]
        self._snaps = self._snaps[1:]
        totals = {name: int(v) for name, v in zip(FRONT_END_COUNTERS, row)}
        delta = {name: totals[name] - self._last_totals[name] for name in FRONT_END_COUNTERS}
        self._last_totals = totals
        return totals, delta

    # ---- a whole stream ----------------------------------------------------------------------
    def windows(self, blocks: Iterable[np.ndarray],
                coeffs_for: Callable[[int, int, int], WindowCoeffs], *,
                max_windows: int | None = None, max_cycles: int = 1 << 40
                ) -> Iterator[Evt3Window]:
        """Run the word stream ``blocks`` (uint16 arrays in stream order, any split) from a
        reset, yielding each window as it finishes (see the module docstring).
        ``coeffs_for(k, t_start_us, t_end_us)``: window k's coefficient set (``t_end_us`` its
        end at the configuration's window length; on a configuration with per-window lengths
        the set's own length, ``config.window_of``, places the window's end and the next
        window's start, so ``coeffs_for`` must not depend on ``t_end_us`` there);
        ``max_windows``: stop after that many. RuntimeError if the RTL does not finish a window
        within ``max_cycles`` clocks."""
        self.reset()
        cfg = self.config
        W = int(cfg.window_us)
        shadow = FrontEndShadow(cfg)
        source = iter(blocks)
        pend_w = np.zeros(0, np.uint16)       # words not yet queued; the first is word `fed_w`
        fed_w = 0
        items = np.zeros(0, ITEM_DTYPE)       # items not yet assigned to a window
        idx = np.zeros(0, np.int64)
        last_event_t = None
        eof = False

        def pull(block=None) -> None:
            nonlocal pend_w, items, idx, last_event_t, eof
            if block is None:
                try:
                    block = next(source)
                except StopIteration:
                    eof = True
                    return
            block = np.ascontiguousarray(block, dtype=np.uint16)
            pend_w = np.concatenate([pend_w, block])
            it, ix = shadow.feed(block)
            items = np.concatenate([items, it])
            idx = np.concatenate([idx, ix])
            ev_t = it["t"][it["kind"] == ITEM_EVENT]
            if ev_t.shape[0]:
                last_event_t = int(ev_t[-1])

        origin = None
        k = 0
        t_next = None
        while max_windows is None or k < max_windows:
            while origin is None:
                is_ev = np.flatnonzero(items["kind"] == ITEM_EVENT)
                if is_ev.shape[0]:
                    origin = int(items["t"][is_ev[0]])
                elif eof:
                    return
                else:
                    pull()
            t_start = origin if t_next is None else t_next
            t_end = t_start + W
            # window k exists while an event at or after its start does (the host's rule)
            while not eof and last_event_t < t_start:
                pull()
            if last_event_t < t_start:
                return
            coeffs = coeffs_for(k, t_start, t_end)
            t_end = t_start + cfg.window_of(coeffs)
            t_next = t_end
            extra_words = 0
            while True:
                j = int(np.searchsorted(items["t"], t_end, side="left"))
                if j < items.shape[0]:
                    break
                if eof:
                    st = shadow.decoder.state
                    cw = closing_words(st.time_high, st.wraps, t_end)
                    extra_words += int(cw.shape[0])
                    pull(cw)
                else:
                    pull()
            close = int(idx[j])
            n = max(0, close + 1 - fed_w)
            words, pend_w = pend_w[:n], pend_w[n:]
            fed_w += n
            mine = items[:j]
            expected = TimeClamp.events(mine)
            items, idx = items[j:], idx[j:]
            self.feed_words(k, words, coeffs, expected.shape[0])
            (r,) = self.collect(k + 1, max_cycles)
            delivered = self._take_delivered(origin, t_end)
            totals, delta = self._take_totals()
            yield Evt3Window(index=k, t_start_us=t_start, t_end_us=t_end, rtl=r,
                             delivered=delivered, expected=expected, counters=delta,
                             totals=totals, closing_words=extra_words)
            k += 1
