"""Reference models for the cocotb testbenches, fed from what the input monitors saw transfer.

* :class:`PipelineModel`: the whole EventPipeline. It decodes every transferred ``event_in``
  word (events and ticks, timestamps modulo ``2**t_bits`` unwrapped by their differences) and
  ``coeffs`` word, cuts windows exactly as the RTL's WindowClock does (the first event sets the
  origin; an item at or past a window's end closes it, empty windows included; ticks before
  the first event are ignored) and predicts each closed window with
  :class:`~evcollide.golden.model.GoldenPipeline` as soon as its coefficients have arrived,
  pushing a :class:`~evcollide.hdl.codec.DecodedWindow` to its ``on_expected`` callbacks (the
  scoreboard). Events with ``x >= width`` or ``y >= height``, which the golden model rejects,
  are what the RTL documents: counted in ``events_in`` and ``out_of_frame`` (so in ``dropped``),
  never accumulated.
* :class:`WarpModel`: the WarpUnit block on its own: clock items in, warp items out, from the
  golden :class:`~evcollide.golden.model.WarpUnit`.

Both are reset with :meth:`reset` when the test resets the DUT.
"""

from __future__ import annotations

import numpy as np

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.model import GoldenPipeline, MaskOutput, WarpUnit
from evcollide.golden.types import EVENT_DTYPE
from evcollide.hdl.codec import DecodedWindow
from evcollide.hdl.layouts import STATUS_WORDS, InputKind, ItemKind, layouts

__all__ = ["decode_coeffs", "PipelineModel", "WarpModel"]


def _fields(layout, raw: int, names) -> dict:
    """Integer fields of a flat struct from raw bits (two's complement for signed shapes)."""
    out = {}
    for n in names:
        f = layout[n]
        v = (int(raw) >> f.offset) & ((1 << f.width) - 1)
        if getattr(f.shape, "signed", False) and v >> (f.width - 1):
            v -= 1 << f.width
        out[n] = v
    return out


def decode_coeffs(config: PipelineConfig, raw: int, t_bits: int = 32) -> WindowCoeffs:
    """The :class:`WindowCoeffs` of a raw ``coeffs`` payload."""
    lay = layouts(config, t_bits)
    names = ((*COEFF_NAMES, "thr_fx") + (("erode_rank",) if config.per_window_rank else ())
             + config.test_names)
    f = _fields(lay.coeffs, raw, names)
    if config.variable_windows:
        ln = lay.coeffs["len"]
        f["window_us"] = ((int(raw) >> ln.offset) & ((1 << ln.width) - 1)) & (
            (1 << lay.window_len["window_us"].width) - 1)
    return WindowCoeffs(**f)


class PipelineModel:
    """The EventPipeline's reference model (see the module docstring)."""

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        self.config = config
        self.t_bits = t_bits
        self.lay = layouts(config, t_bits)
        self.on_expected: list = []
        self.reset()

    def reset(self) -> None:
        self.golden = GoldenPipeline(self.config)
        self.origin: int | None = None
        self._t_last: int | None = None    # unwrapped time of the last item
        self._raw_last = 0
        self.window = 0                    # open window
        self._t_open: int | None = None    # its start (unwrapped)
        self._starts: list[int] = []       # start of every window closed
        self._waiting: list[tuple] = []    # items not yet placed in a window
        self._events: list[tuple] = []     # (t, x, y, p) of the open window
        self._closed: list[list[tuple]] = []  # closed windows not yet predicted
        self.coeffs: list[WindowCoeffs] = []
        self.predicted = 0
        self.items = 0

    # ---- inputs ------------------------------------------------------------------------------
    def on_input(self, word: int, clock: int = 0) -> None:
        """One ``event_in`` transfer."""
        f = _fields(self.lay.event_in, word, ("kind", "x", "y", "p", "t"))
        self.items += 1
        raw = f["t"]
        if self._t_last is None:
            t = raw
        else:
            t = self._t_last + ((raw - self._raw_last) % (1 << self.t_bits))
        self._raw_last = raw
        is_event = f["kind"] == InputKind.EVENT.value
        if self.origin is None:
            if not is_event:
                return  # ticks before the first event are ignored
            self.origin = t
            self._t_open = t
        self._t_last = t
        self._waiting.append((t, is_event, f["x"], f["y"], f["p"]))
        self._place()
        self._predict()

    def _place(self) -> None:
        """Cut the items seen so far into windows. The open window closes at its length: the
        configuration's, or (per-window lengths) its coefficient set's. Items enter the
        pipeline's input FIFO before their window's set may have, so an item that needs a
        length not seen yet waits here (the RTL's WindowClock waits for it too)."""
        cfg = self.config
        while self._waiting:
            t, is_event, x, y, p = self._waiting[0]
            while True:
                if cfg.variable_windows:
                    if t - self._t_open < cfg.window_min_us:
                        break          # inside the open window whatever its length
                    if self.window >= len(self.coeffs):
                        return         # its window's length is not known yet
                    length = cfg.window_of(self.coeffs[self.window])
                else:
                    length = cfg.window_us
                if t - self._t_open < length:
                    break
                self._closed.append(self._events)
                self._starts.append(self._t_open)
                self._events = []
                self._t_open += length
                self.window += 1
            if is_event:
                self._events.append((t, x, y, p))
            self._waiting.pop(0)

    def on_coeff(self, word: int, clock: int = 0) -> None:
        """One ``coeffs`` transfer (window order)."""
        self.coeffs.append(decode_coeffs(self.config, word, self.t_bits))
        self._place()
        self._predict()

    # ---- predictions ---------------------------------------------------------------------------
    def _predict(self) -> None:
        while self._closed and self.predicted < len(self.coeffs):
            evs = self._closed.pop(0)
            out = self.window_output(self.predicted, evs, self.coeffs[self.predicted])
            self.predicted += 1
            for cb in self.on_expected:
                cb(out)

    def window_output(self, k: int, evs: list, coeffs: WindowCoeffs) -> DecodedWindow:
        cfg = self.config
        ev = np.zeros(len(evs), EVENT_DTYPE)
        if evs:
            a = np.array(evs, dtype=np.int64)
            ev["t"], ev["x"], ev["y"], ev["p"] = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
        bad = (ev["x"] >= cfg.width) | (ev["y"] >= cfg.height)
        t_start = self._starts[k]
        g = self.golden.process_window(ev[~bad], k, t_start, coeffs)
        s = g.status
        status = {name: getattr(s, name) for _, name in STATUS_WORDS if name is not None}
        n_bad = int(np.count_nonzero(bad))
        if n_bad:
            cap = cfg.status_max
            for name in ("events_in", "out_of_frame", "dropped"):
                status[name] = min(status[name] + n_bad, cap)
        return DecodedWindow(k, MaskOutput.set_pixels(g.mask), status)


class WarpModel:
    """The WarpUnit block's reference model: ``on_item`` (a transferred ``clock_item`` word)
    and ``on_coeff`` (a ``coeffs`` word) in; expected ``warp_item`` records out, to the
    ``on_expected`` callbacks, as dicts: ``{"kind": "event", "addr", "tau"}`` per in-frame
    event, ``{"kind": "close", "window", "events_in", "invalid", "overflow", "out_of_frame",
    "thr_fx"}`` per close (``out_of_frame`` = the window's warp drops plus ``invalid``)."""

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        self.config = config
        self.t_bits = t_bits
        self.lay = layouts(config, t_bits)
        self.warp = WarpUnit(config)
        self.on_expected: list = []
        self.reset()

    def reset(self) -> None:
        self.coeffs: list[WindowCoeffs] = []
        self._pending: list[tuple] = []   # items of windows whose coefficients are missing
        self._events: list[tuple] = []    # (x, y, dt, tau) of the current window
        self.window = 0

    def on_coeff(self, word: int, clock: int = 0) -> None:
        self.coeffs.append(decode_coeffs(self.config, word, self.t_bits))
        self._flush()

    def on_item(self, word: int, clock: int = 0) -> None:
        lay = self.lay.clock_item
        kind = (int(word) >> lay["kind"].offset) & 1
        data = int(word) >> lay["data"].offset
        if kind == ItemKind.EVENT.value:
            f = _fields(lay["data"].shape["event"].shape, data, ("x", "y", "dt", "tau"))
            self._pending.append(("event", f))
        else:
            f = _fields(lay["data"].shape["close"].shape, data,
                        ("window", "events_in", "invalid", "overflow"))
            self._pending.append(("close", f))
        self._flush()

    def _flush(self) -> None:
        out = []
        while self._pending and self.window < len(self.coeffs):
            kind, f = self._pending.pop(0)
            if kind == "event":
                self._events.append(f)
                continue
            out += self._window(f)
        for rec in out:
            for cb in self.on_expected:
                cb(rec)

    def _window(self, close: dict) -> list[dict]:
        c = self.coeffs[self.window]
        evs = self._events
        self._events = []
        self.window += 1
        recs = []
        n_out = 0
        if evs:
            x = np.array([e["x"] for e in evs], np.int64)
            y = np.array([e["y"] for e in evs], np.int64)
            dt = np.array([e["dt"] for e in evs], np.int64)
            tau = np.array([e["tau"] for e in evs], np.int64)
            r = self.warp.warp(x, y, dt, c)
            recs = [{"kind": "event", "addr": int(a), "tau": int(t)}
                    for a, t in zip(r.addr, tau[r.in_frame])]
            n_out = r.out_of_frame
        cap = self.config.status_max
        recs.append({"kind": "close", **close,
                     "out_of_frame": min(n_out + close["invalid"], cap),
                     "thr_fx": c.thr_fx})
        return recs
