"""One continuous RTL simulation of a recording, window by window, on the fast harness.

:class:`RtlSession` wraps a :class:`~evcollide.sim.fastsim.FastSim`: the host queues each
window's events (encoded by :func:`evcollide.hdl.codec.event_words`), a time-only ``TICK`` at
the window's end (what a decoder's time word does: it closes the window at its end time rather
than at the next event) and the window's coefficient set (two are buffered in the RTL, so the
set of window k+1 may be queued while window k runs), then collects finished windows as
:class:`RtlWindow` records:

* the mask words decoded (:func:`evcollide.hdl.codec.decode_mask_words`): set pixels and the
  status record (golden fields plus the hardware-only ``overflow`` and ``stalls``);
* ``count`` / ``time_sum`` images and ``score_mask`` from the scan probes of the
  :class:`~evcollide.sim.verilog.ProbedPipeline` (the cells and bits the Scanner read and
  decided; a window with nothing stored is not scanned: zero images);
* timing, in clocks since reset: the first and last event transfer of the window, the transfer
  of its closing item (``close_cycle``), the clock its ``MASK_PIXELS`` word left
  (``done_cycle``), and the input stall clocks of its items.

Pacing: every queued item carries the earliest clock it may be offered (``due``); 0 for all
is back to back (``burst``); the recording's own pace at ``f`` MHz is
``due = (t - t_origin) * f``. Windows must be fed in order from window 0, whose start is the
RTL's time origin. The RTL takes its origin from its first event (it ignores ticks before
it), so when window 0 does not begin with an event at its start (a host-side filter removed
it, or the window is empty) the session sends an *origin marker* first: an event at the
window's start on a row (else a column) outside the frame, which the WindowClock counts as
invalid (``events_in``, ``out_of_frame``, ``dropped``) and never stores; window 0's status
is reported without it, and its event clocks exclude it. (A frame whose size fills the
port's coordinate widths, such as 256 rows on an 8-bit row field, has no such coordinate:
ValueError.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from evcollide.golden.config import PipelineConfig, WindowCoeffs
from evcollide.golden.types import EVENT_DTYPE
from evcollide.hdl.codec import DecodedWindow, coeff_word, decode_mask_words, event_words
from evcollide.hdl.layouts import InputKind, MaskWordKind, ScoreMode, layouts

from .fastsim import FastBuild, FastSim, build_fastsim

__all__ = ["RtlWindow", "RtlSession", "tick_words"]


@dataclass(eq=False)
class RtlWindow:
    """One window as the RTL produced it (see the module docstring). Images are
    ``acc_height x acc_width`` in the golden model's unsigned register types."""

    index: int
    pixels: np.ndarray
    status: dict
    mask: np.ndarray
    count: np.ndarray
    time_sum: np.ndarray
    score_mask: np.ndarray
    events: int
    first_cycle: int | None
    last_cycle: int | None
    close_cycle: int
    done_cycle: int
    stall_cycles: int = 0
    extra: dict = field(default_factory=dict)


def tick_words(config: PipelineConfig, t_us) -> np.ndarray:
    """``TICK`` payloads at the times ``t_us`` (uint64 array)."""
    lay = layouts(config)
    ev = lay.event_in
    t = (np.asarray(t_us, dtype=np.int64) % (1 << lay.t_bits)).astype(np.uint64)
    return (t << np.uint64(ev["t"].offset)) | np.uint64(InputKind.TICK.value
                                                        << ev["kind"].offset)


def _dtype(bits: int):
    return np.min_scalar_type((1 << int(bits)) - 1)


class RtlSession:
    """A recording through the RTL as one simulation (see the module docstring).

    ``config``: the pipeline; ``overflow`` / ``input_fifo_depth``: the top level's input mode;
    ``score`` / ``count_min``: the run-time inputs (default: the config's). ``build``: an
    existing :class:`FastBuild` of the same configuration (default: built or taken from the
    cache); ``geometry``: the banks' block structure of that build (``sim`` or ``board``, see
    :mod:`evcollide.sim.verilog`). ``log``: progress lines (the build message).
    """

    def __init__(self, config: PipelineConfig, *, overflow: str = "stall",
                 input_fifo_depth: int = 16, score: str | None = None,
                 count_min: int | None = None, build: FastBuild | None = None,
                 geometry: str = "sim", log=None):
        self.config = config
        self.build = build or build_fastsim(config, overflow=overflow,
                                            input_fifo_depth=input_fifo_depth,
                                            geometry=geometry, log=log)
        self.sim = FastSim(self.build)
        lay = layouts(config)
        self._c_bits = lay.count_bits
        self._cell_mask = (1 << lay.count_bits) - 1
        self._kind_lsb = lay.mask_word["kind"].offset
        self._kind_mask = (1 << lay.mask_word["kind"].width) - 1
        self._count_dt = _dtype(lay.count_bits)
        self._tsum_dt = _dtype(lay.tsum_bits)
        self.sim.set_mode(ScoreMode.from_name(score or config.score).value,
                          int(config.count_min if count_min is None else count_min))
        self._reset_state()

    def _reset_state(self) -> None:
        self.fed = 0            # windows queued
        self.done = 0           # windows collected
        self.t_origin_us: int | None = None
        self._span: dict[int, tuple[int, int]] = {}  # window -> (first item, items incl. tick)
        self._queued = 0        # items queued since reset
        self._in_cyc = np.zeros(0, np.int64)    # transfer clock per item received, queue order
        self._in_wait = np.zeros(0, np.int64)   # clocks each was offered and not taken
        self._words = np.zeros(0, np.uint64)
        self._wcyc = np.zeros(0, np.uint64)
        self._cells = (np.zeros(0, np.uint64), np.zeros(0, np.uint64))
        self._bits = np.zeros(0, np.uint64)
        self._scanned = 0       # non-empty windows whose probe block was consumed
        self._events: dict[int, int] = {}
        self._marked: set[int] = set()  # windows fed with an origin marker in front
        self.stall_cycles = 0
        self.last = None

    def reset(self) -> None:
        """Reset the RTL (4 clocks of ``rst``) and forget every queued window."""
        self.sim.reset(4)
        self._reset_state()

    def close(self) -> None:
        self.sim.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- feeding -----------------------------------------------------------------------------
    def feed(self, index: int, t_start_us: int, events: np.ndarray, coeffs: WindowCoeffs, *,
             due: np.ndarray | None = None, tick_due: int | None = None) -> None:
        """Queue window ``index`` (the next one: windows are fed in order from 0): its events
        (EVENT_DTYPE, all in ``[t_start, t_start + W)``, sorted), the closing tick at
        ``t_start + W`` and its coefficient set (``W`` the window's length:
        ``config.window_of(coeffs)``). ``due`` (per event) and ``tick_due``: the
        earliest clock each may be offered (default 0)."""
        if index != self.fed:
            raise ValueError(f"windows must be fed in order: expected window {self.fed}, "
                             f"not {index}")
        cfg = self.config
        n = int(events.shape[0])
        marker = None
        if index == 0:
            self.t_origin_us = int(t_start_us)
            if n and int(events["t"][0]) < self.t_origin_us:
                raise ValueError(f"window 0 starts at {t_start_us} us but holds an event at "
                                 f"{int(events['t'][0])} us")
            if n == 0 or int(events["t"][0]) != self.t_origin_us:
                marker = self._origin_marker(int(t_start_us))
        words = np.empty(n + 1, np.uint64)
        if n:
            words[:n] = np.asarray(event_words(cfg, events), dtype=np.uint64)
        words[n] = tick_words(cfg, [int(t_start_us) + cfg.window_of(coeffs)])[0]
        d = np.zeros(n + 1, np.uint64)
        if due is not None:
            d[:n] = np.asarray(due, np.uint64)
        if tick_due is not None:
            d[n] = np.uint64(tick_due)
        if marker is not None:
            words = np.concatenate([np.array([marker], np.uint64), words])
            d = np.concatenate([d[:1], d])  # offered with the first item
            self._marked.add(index)
        self.sim.send_coeffs([coeff_word(cfg, coeffs)])
        self.sim.send_items(words, d)
        self._span[index] = (self._queued, words.shape[0])
        self._queued += words.shape[0]
        self._events[index] = n
        self.fed += 1

    def _origin_marker(self, t_us: int) -> int:
        """The ``event_in`` word of the origin marker at ``t_us``: an event on a row (else a
        column) the port can carry but the frame lacks, which the WindowClock counts as
        ``invalid`` after taking its time as the origin."""
        cfg = self.config
        lay = layouts(cfg)
        if (1 << lay.y_bits) > cfg.height:
            x, y = 0, cfg.height
        elif (1 << lay.x_bits) > cfg.width:
            x, y = cfg.width, 0
        else:
            raise ValueError(f"window 0 has no event at its start ({t_us} us) and the "
                             f"{cfg.width}x{cfg.height} frame fills the event port's "
                             f"coordinates, so no origin marker can be sent")
        ev = np.zeros(1, EVENT_DTYPE)
        ev["t"], ev["x"], ev["y"] = t_us, x, y
        return int(event_words(cfg, ev)[0])

    # ---- collecting ---------------------------------------------------------------------------
    def collect(self, upto: int | None = None, max_cycles: int = 1 << 40) -> list[RtlWindow]:
        """Simulate until windows ``done .. upto - 1`` (default: every fed window) have left and
        return them in order. RuntimeError if the RTL does not finish within ``max_cycles``."""
        upto = self.fed if upto is None else int(upto)
        if upto > self.fed:
            raise ValueError(f"cannot collect {upto} windows, {self.fed} were fed")
        if upto <= self.done:
            return []
        r = self._run(upto, max_cycles)
        if r.status != 0:
            raise RuntimeError(f"the RTL did not finish window {upto - 1} within {max_cycles} "
                               f"clocks ({self.done} windows done, clock {r.cycle})")
        kinds = ((self._words >> np.uint64(self._kind_lsb)) & np.uint64(self._kind_mask)
                 ).astype(np.int64)
        last = np.flatnonzero(kinds == MaskWordKind.MASK_PIXELS.value)
        n_new = upto - self.done
        if last.shape[0] < n_new:
            raise RuntimeError(f"harness reported {upto} windows but {last.shape[0]} "
                               f"MASK_PIXELS words arrived")
        cut = int(last[n_new - 1]) + 1
        words, wcyc = self._words[:cut], self._wcyc[:cut]
        self._words, self._wcyc = self._words[cut:], self._wcyc[cut:]
        decoded = decode_mask_words(self.config, [int(w) for w in words])
        ends = wcyc[kinds[:cut] == MaskWordKind.MASK_PIXELS.value]
        out = [self._window(d, int(c)) for d, c in zip(decoded, ends)]
        self.done = upto
        return out

    def _run(self, target: int, max_cycles: int):
        r = self.sim.run(target, max_cycles)
        self.last = r
        self.stall_cycles = r.stall_cycles
        self._in_cyc = np.concatenate([self._in_cyc, r.in_cycles.astype(np.int64)])
        self._in_wait = np.concatenate([self._in_wait, r.in_waits.astype(np.int64)])
        self._words = np.concatenate([self._words, r.out_words])
        self._wcyc = np.concatenate([self._wcyc, r.out_cycles])
        self._cells = (np.concatenate([self._cells[0], r.cell_seq]),
                       np.concatenate([self._cells[1], r.cells]))
        self._bits = np.concatenate([self._bits, r.bit_seq])
        return r

    def advance(self, cycles: int) -> None:
        """Simulate exactly ``cycles`` clocks whatever is queued (e.g. to stop in the middle
        of a window before a :meth:`reset`); transfers are kept for a later
        :meth:`collect`."""
        self._run(1 << 62, int(cycles))

    def _item_cycles(self, index: int):
        """(event transfer clocks, tick transfer clock, input stall clocks: the clocks its
        items were offered and not taken) of window ``index``."""
        start, n = self._span.pop(index)
        if start + n > self._in_cyc.shape[0]:
            raise RuntimeError(f"window {index} left the RTL before its items were taken")
        cyc = self._in_cyc[start:start + n]
        first = 1 if index in self._marked else 0  # the origin marker is not an event
        return cyc[first:-1], int(cyc[-1]), int(self._in_wait[start:start + n].sum())

    def _window(self, d: DecodedWindow, done_cycle: int) -> RtlWindow:
        cfg = self.config
        h, w = cfg.acc_height, cfg.acc_width
        P = cfg.pixels
        count = np.zeros(P, self._count_dt)
        tsum = np.zeros(P, self._tsum_dt)
        score = np.zeros(P, bool)
        if d.status.get("stored", 0) > 0:
            lo, hi = self._scanned * P, (self._scanned + 1) * P
            seq, cells = self._cells
            sel = (seq >= lo) & (seq < hi)
            addr = (seq[sel] - np.uint64(lo)).astype(np.int64)
            count[addr] = (cells[sel] & np.uint64(self._cell_mask)).astype(self._count_dt)
            tsum[addr] = (cells[sel] >> np.uint64(self._c_bits)).astype(self._tsum_dt)
            keep = seq >= hi
            self._cells = (seq[keep], cells[keep])
            bsel = (self._bits >= lo) & (self._bits < hi)
            score[(self._bits[bsel] - np.uint64(lo)).astype(np.int64)] = True
            self._bits = self._bits[self._bits >= hi]
            self._scanned += 1
        mask = np.zeros(P, bool)
        if d.pixels.shape[0]:
            mask[d.pixels[:, 0] * w + d.pixels[:, 1]] = True
        ev_cyc, close, stall = self._item_cycles(d.index)
        if d.index in self._marked:
            # The origin marker entered window 0 as an invalid event: not one of its events.
            for f in ("events_in", "out_of_frame", "dropped"):
                d.status[f] = int(d.status[f]) - 1
            self._marked.discard(d.index)
        return RtlWindow(index=d.index, pixels=d.pixels, status=d.status,
                         mask=mask.reshape(h, w), count=count.reshape(h, w),
                         time_sum=tsum.reshape(h, w), score_mask=score.reshape(h, w),
                         events=self._events.get(d.index, 0),
                         first_cycle=int(ev_cyc[0]) if ev_cyc.shape[0] else None,
                         last_cycle=int(ev_cyc[-1]) if ev_cyc.shape[0] else None,
                         close_cycle=close, done_cycle=done_cycle, stall_cycles=stall)
