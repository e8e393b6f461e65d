"""TimeClamp: the decoder's items -> the pipeline's ``event_in``, time non-decreasing.

Golden twin: :class:`evcollide.golden.evt3.TimeClamp`.

The pipeline needs non-decreasing timestamps (its WindowClock works on differences modulo
``2**t_bits``, so an event earlier than its window's start would look 71 minutes late and close
every window in between), while EVT 3.0 time steps back wherever a TIME_LOW is smaller than the
previous one within a TIME_HIGH (kept by the specification, docs/readers.md). Per item, in
order:

1. ``t`` is raised to ``last``, the largest time of the items before it, when it is behind
   (``(t - last) mod 2**t_bits >= 2**(t_bits - 1)``, exact for steps under 35 minutes); events
   raised are counted in ``time_raised``; ``last`` follows every item (dropped ones too).
2. An event with ``x >= width`` or ``y >= height`` (a malformed stream or the wrong sensor)
   is dropped and counted in ``out_of_sensor``; ticks always pass.
3. ``x`` and ``y`` are narrowed to the pipeline's widths.

``origin`` / ``origin_valid`` hold the time of the first event passed on (the WindowClock's
``t_origin``: window 0 starts there) and ``origin_strobe`` pulses on the clock it transfers.

Timing: one register stage, one item a clock, ``i_stream.ready = ~o_stream.valid |
o_stream.ready``. The two counters add registered increments (the behind compare's carry
chain does not run on into a 32-bit add): each lags its item by one clock more, exact.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig

from ..checks import check_int, reject
from ..evt3_decoder import evt3_item_layout
from ..layouts import InputKind, layouts
from ..streams import sat_add

__all__ = ["TimeClamp"]


class TimeClamp(wiring.Component):
    """See the module docstring. Parameters: ``config`` (frame and widths), ``t_bits``,
    ``counter_bits``. Members: ``i_stream`` (:func:`evt3_item_layout`), ``o_stream``
    (``Layouts.event_in``), ``time_raised``, ``out_of_sensor``, ``origin``,
    ``origin_valid``, ``origin_strobe``."""

    def __init__(self, config: PipelineConfig, t_bits: int = 32, counter_bits: int = 32):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"TimeClamp config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._t_bits = check_int(self, "t_bits", t_bits, 24, 64)
        self._lay = layouts(config, t_bits)
        super().__init__({
            "i_stream": In(stream.Signature(evt3_item_layout(t_bits))),
            "o_stream": Out(stream.Signature(self._lay.event_in)),
            "time_raised": Out(counter_bits),
            "out_of_sensor": Out(counter_bits),
            "origin": Out(t_bits),
            "origin_valid": Out(1),
            "origin_strobe": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        cfg, tb = self._config, self._t_bits
        i, o = self.i_stream, self.o_stream
        it = i.payload
        last = Signal(tb)
        have = Signal()
        behind = Signal()
        m.d.comb += behind.eq(have & (it.t - last)[tb - 1])
        t = Mux(behind, last, it.t)
        is_event = it.kind == InputKind.EVENT
        outside = is_event & ((it.x >= cfg.width) | (it.y >= cfg.height))
        out_ok = ~o.valid | o.ready
        m.d.comb += i.ready.eq(out_ok)
        with m.If(o.ready):
            m.d.sync += o.valid.eq(0)
        raised_inc, outside_inc = Signal(), Signal()
        m.d.sync += [raised_inc.eq(i.valid & out_ok & behind & is_event),
                     outside_inc.eq(i.valid & out_ok & outside),
                     self.time_raised.eq(sat_add(self.time_raised, raised_inc)),
                     self.out_of_sensor.eq(sat_add(self.out_of_sensor, outside_inc))]
        with m.If(i.valid & out_ok):
            m.d.sync += [last.eq(t), have.eq(1)]
            with m.If(~outside):
                m.d.sync += [o.valid.eq(1), o.payload.kind.eq(it.kind),
                             o.payload.x.eq(it.x[:self._lay.x_bits]),
                             o.payload.y.eq(it.y[:self._lay.y_bits]),
                             o.payload.p.eq(it.p), o.payload.t.eq(t[:self._lay.t_bits])]
        with m.If(o.valid & o.ready & (o.payload.kind == InputKind.EVENT) & ~self.origin_valid):
            m.d.sync += [self.origin.eq(o.payload.t), self.origin_valid.eq(1)]
            m.d.comb += self.origin_strobe.eq(1)
        return m
