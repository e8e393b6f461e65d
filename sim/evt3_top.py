"""The word-input simulation top: EVT 3.0 words through the board's front end into the pipeline.

:class:`Evt3ProbedTop` is what the board runs between its word FIFO and its link
(:class:`~evcollide.hdl.board.core.BoardCore`), with the fast harness's probes::

    i_stream (16-bit words) -> Evt3Decoder -> TimeClamp -> ProbedPipeline -> o_stream
                                                 |  ^ i_coeff
                              probe_event (every event the clamp passes on)

The decoder, the clamp and their connection are the board's own (``Evt3Decoder(t_bits)``,
``TimeClamp(config, t_bits)``, ``dec.o_stream -> clamp.i_stream -> pipeline.i_stream``, the
pipeline with ``overflow="stall"``, as BoardCore wires them; the clamp is the whole adaptation
of the decoder's items to the pipeline's ``event_in``). Members: the
:class:`~evcollide.sim.verilog.ProbedPipeline`'s (``i_coeff``, ``o_stream``, ``score``,
``count_min``, ``coeff_wait``, the scan probes) with ``i_stream`` taking
``stream.Signature(16)`` (EVT 3.0 words in stream order), plus:

- ``counters`` (``ArrayLayout(32, 11)``): the decoder's :data:`~evcollide.hdl.evt3_decoder.
  COUNTER_NAMES` then the clamp's ``time_raised`` and ``out_of_sensor``
  (:data:`FRONT_END_COUNTERS` order), cumulative since reset, saturating;
- ``probe_event_valid`` / ``probe_event`` (``Layouts.event_in``): high on the clock an
  ``EVENT`` item transfers from the clamp into the pipeline, with that item (ticks are not
  probed). Read-only: the probes do not change what the design does.
"""

from __future__ import annotations

from amaranth.hdl import Module
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig
from evcollide.hdl.board.adapter import TimeClamp
from evcollide.hdl.evt3_decoder import COUNTER_NAMES, Evt3Decoder
from evcollide.hdl.layouts import InputKind

from .verilog import TOP_NAME, ProbedPipeline, export_block

__all__ = ["FRONT_END_COUNTERS", "COUNTER_BITS", "Evt3ProbedTop", "export_evt3_top"]

#: The ``counters`` port's entries, in order: the decoder's, then the clamp's.
FRONT_END_COUNTERS = COUNTER_NAMES + ("time_raised", "out_of_sensor")

#: Width of each counter (the board's).
COUNTER_BITS = 32


class Evt3ProbedTop(wiring.Component):
    """See the module docstring. Parameters: ``config``, ``t_bits`` (32: the board's),
    ``input_fifo_depth`` and ``lanes`` (the pipeline's)."""

    def __init__(self, config: PipelineConfig, *, t_bits: int = 32, input_fifo_depth: int = 16,
                 lanes=None):
        self._config = config
        self._t_bits = int(t_bits)
        self._probed = ProbedPipeline(config, overflow="stall", t_bits=self._t_bits,
                                      input_fifo_depth=input_fifo_depth, lanes=lanes)
        members = dict(self._probed.signature.members)
        members["i_stream"] = In(stream.Signature(16))
        members.update({
            "counters": Out(data.ArrayLayout(COUNTER_BITS, len(FRONT_END_COUNTERS))),
            "probe_event_valid": Out(1),
            "probe_event": Out(self._probed.pipeline.layouts.event_in),
        })
        super().__init__(members)

    @property
    def probed(self) -> ProbedPipeline:
        return self._probed

    def elaborate(self, platform):
        m = Module()
        cfg, tb = self._config, self._t_bits
        m.submodules.decoder = dec = Evt3Decoder(tb, counter_bits=COUNTER_BITS)
        m.submodules.clamp = clamp = TimeClamp(cfg, tb, counter_bits=COUNTER_BITS)
        m.submodules.probed = pp = self._probed
        wiring.connect(m, wiring.flipped(self.i_stream), dec.i_stream)
        wiring.connect(m, dec.o_stream, clamp.i_stream)
        wiring.connect(m, clamp.o_stream, pp.i_stream)
        wiring.connect(m, wiring.flipped(self.i_coeff), pp.i_coeff)
        wiring.connect(m, pp.o_stream, wiring.flipped(self.o_stream))
        m.d.comb += [pp.score.eq(self.score), pp.count_min.eq(self.count_min),
                     self.coeff_wait.eq(pp.coeff_wait)]
        for name in ("probe_cell_valid", "probe_cell", "probe_addr", "probe_bit_valid",
                     "probe_bit"):
            m.d.comb += getattr(self, name).eq(getattr(pp, name))
        values = [getattr(dec.counters, n) for n in COUNTER_NAMES]
        values += [clamp.time_raised, clamp.out_of_sensor]
        m.d.comb += [self.counters[i].eq(v) for i, v in enumerate(values)]
        co = clamp.o_stream
        m.d.comb += [
            self.probe_event_valid.eq(co.valid & co.ready
                                      & (co.payload.kind == InputKind.EVENT)),
            self.probe_event.eq(co.payload),
        ]
        return m


def export_evt3_top(config: PipelineConfig, path, **top_args) -> dict:
    """Write :class:`Evt3ProbedTop` of ``config`` as module :data:`TOP_NAME` to ``path``;
    returns ``{"module", "path", "ports"}`` (every port with its width)."""
    return export_block(Evt3ProbedTop(config, **top_args), path, TOP_NAME)
