"""MaskOutput: frames each window's mask as set-pixel coordinates, then its status record.

Golden twin: :class:`evcollide.golden.model.MaskOutput` (``set_pixels`` and ``status``).

Format choice: **set-pixel coordinates**, one ``Layouts.mask_word`` per set pixel, because the
masks after the 4x4 opening are sparse (a few % of the frame at most) and the host clusters
coordinates directly (DBSCAN on (row, col)); a dense mask costs one word per pixel, which the
output still sustains at one word a clock. (``MaskOutput.pack_words`` of the golden model, the
packed raster alternative, would cost ``pixels / 32`` words a window regardless of content.)

Words of one window, in order (:class:`MaskWordKind`):

1. ``HEADER``: data = window index;
2. ``PIXEL`` per set pixel in raster order: data = ``Layouts.pixel`` (``col`` in the low bits,
   ``row`` above), binned accumulator coordinates;
3. the status record, :data:`STATUS_WORDS` in order: ``EVENTS_IN``, ``OUT_OF_FRAME``,
   ``SATURATED``, ``DROPPED`` (= out of frame + saturated, saturating), ``STORED`` (N),
   ``TIME_TOTAL`` (S), ``MEAN_FX``, ``K_FX`` (two's complement, sign-extended), ``OVERFLOW``
   (events dropped at the input FIFO, hardware only), ``STALLS`` (clocks the window's close
   waited for the previous scan, hardware only), ``MASK_PIXELS`` (last word of the window).

Inputs: ``i_info`` (one record per window, in order, from the Scanner through a FIFO) and
``i_stream`` (the morphology's bits: ``pixels`` per non-empty window; an empty window has
none). Timing: one input bit a clock (a set bit leaves as a word the next clock); the output
register holds each word until taken, and a stalled output stops the input (nothing is lost).
Per window ``pixels + 12`` clocks at least (header and status), ``12`` for an empty window.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import enum, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig

from .checks import reject
from .layouts import STATUS_WORDS, MaskWordKind, layouts
from .streams import sat_add

__all__ = ["MaskOutput"]


class _OutState(enum.Enum, shape=2):
    IDLE = 0
    PIXELS = 1
    STATUS = 2


class MaskOutput(wiring.Component):
    """Window framing and status (see the module docstring).

    Members: ``i_info`` (``Layouts.status_info``), ``i_stream`` (``stream.Signature(1)``),
    ``o_stream`` (``Layouts.mask_word``).
    """

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"MaskOutput config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._lay = layouts(config, t_bits)
        lay = self._lay
        super().__init__({
            "i_info": In(stream.Signature(lay.status_info)),
            "i_stream": In(stream.Signature(1)),
            "o_stream": Out(stream.Signature(lay.mask_word)),
        })

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        W, H = cfg.acc_width, cfg.acc_height
        ii, i, o = self.i_info, self.i_stream, self.o_stream
        info = ii.payload
        state = Signal(_OutState)
        col = Signal(range(W))
        row = Signal(range(H))
        npix = Signal(lay.status_bits)
        widx = Signal(range(len(STATUS_WORDS)))
        out_ok = ~o.valid | o.ready
        with m.If(o.ready):
            m.d.sync += o.valid.eq(0)
        # DROPPED's saturating sum, registered: the record stays at the FIFO's output from its
        # HEADER to the last status word, and DROPPED is the fourth status word, so the register
        # holds the current record's sum by then; the status FIFO's read data then reaches the
        # word multiplexer without the carry chain (hd_bin4's and davis346's critical path).
        dropped = Signal(lay.status_bits)
        m.d.sync += dropped.eq(sat_add(info.out_of_frame, info.saturated))

        def emit(kind, value):
            m.d.sync += [o.valid.eq(1), o.payload.kind.eq(kind), o.payload.data.eq(value)]

        m.d.comb += i.ready.eq((state == _OutState.PIXELS) & out_ok)
        with m.Switch(state):
            with m.Case(_OutState.IDLE):
                with m.If(ii.valid & out_ok):
                    emit(MaskWordKind.HEADER, info.window)
                    m.d.sync += [col.eq(0), row.eq(0), npix.eq(0), widx.eq(0),
                                 state.eq(Mux(info.empty, _OutState.STATUS, _OutState.PIXELS))]
            with m.Case(_OutState.PIXELS):
                with m.If(i.valid & i.ready):
                    with m.If(i.payload):
                        pix = Signal(lay.pixel)
                        m.d.comb += [pix.col.eq(col), pix.row.eq(row)]
                        emit(MaskWordKind.PIXEL, pix.as_value())
                        m.d.sync += npix.eq(sat_add(npix, 1))
                    with m.If(col == W - 1):
                        m.d.sync += col.eq(0)
                        with m.If(row == H - 1):
                            m.d.sync += state.eq(_OutState.STATUS)
                        with m.Else():
                            m.d.sync += row.eq(row + 1)
                    with m.Else():
                        m.d.sync += col.eq(col + 1)
            with m.Case(_OutState.STATUS):
                values = {
                    "events_in": info.events_in,
                    "out_of_frame": info.out_of_frame,
                    "saturated": info.saturated,
                    "dropped": dropped,
                    "stored": info.stored,
                    "time_total": info.s,
                    "mean_fx": info.mean_fx,
                    "k_fx": info.k_fx,  # signed: sign-extended into the word
                    "mask_pixels": npix,
                    MaskWordKind.OVERFLOW: info.overflow,
                    MaskWordKind.STALLS: info.stalls,
                }
                with m.If(out_ok):
                    with m.Switch(widx):
                        for n, (kind, field) in enumerate(STATUS_WORDS):
                            with m.Case(n):
                                emit(kind, values[field if field is not None else kind])
                    with m.If(widx == len(STATUS_WORDS) - 1):
                        m.d.sync += state.eq(_OutState.IDLE)
                        m.d.comb += ii.ready.eq(1)
                    with m.Else():
                        m.d.sync += widx.eq(widx + 1)
        return m
