"""BoardCore: everything on the board except the PLL and the pins (simulatable as it is).

::

      word domain (sensor clock)          |  sync domain (pipeline clock, 100 MHz)
                                          |
  word_data/valid -> [in regs] -> AsyncFIFO -> skid (4) -> Evt3Decoder -> TimeClamp -> EventPipeline
                          | full: lost      |                               ^ i_coeff | o_stream
                          v                 |        coeff FIFO (16 sets) --+    mask FIFO (4)
                     Gray counter ----- sync -> words_lost          LinkRx    LinkTx (runs, status)
                                                                      ^          v
                                           uart_rx -> UARTRx ---------+  UARTTx -> uart_tx

Clock domains: ``word`` (the sensor's word clock; words are registered on its rising edge
when ``word_valid`` is high) and ``sync`` (the pipeline). The word FIFO is an
``amaranth.lib.fifo.AsyncFIFOBuffered`` (``word_fifo_depth`` + 1 words, default 1025: one EBR
and its output register); a word that finds it full is lost and counted in the word domain by
a Gray-coded counter that the sync
domain reads through a two-flop synchroniser and accumulates (``words_lost``, exact while the
word clock is below 2**15 times the sync clock). The sync side takes at most one word a clock
(the decoder's rate, lower while a vector expands or the pipeline stalls at a bank swap), so
the sustained word rate must stay below the pipeline clock and the FIFO covers the bursts.
A four-word ``StreamFIFO`` (the *skid*) sits between the word FIFO and the decoder: the
decoder's ``ready`` (which follows the pipeline's backpressure through the clamp) then ends at
a small LUT-RAM FIFO beside it instead of the AsyncFIFO's read pointer and EBR address (the
critical path of the 96.0 MHz davis240 build, docs/board.md). The skid keeps one word a clock
and adds a clock of latency.

The pipeline runs with ``overflow="stall"``: its backpressure reaches the word FIFO, never
drops an event itself. Coefficients from the host wait in a 16-set FIFO; the host keeps at
most :data:`evcollide.host.board.COEFF_AHEAD` sets ahead of the windows it has received.

``leds`` (8): 0 pipeline started (first event in), 1 word activity (toggles every 2**16
words), 2 a word was lost (sticky), 3 a host message error (sticky), 4 the pipeline waits for
coefficients, 5 a mask was truncated (sticky), 6 link transmitting, 7 the decoder started.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Signal
from amaranth.lib import data, wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.fifo import AsyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig
from evcollide.host.board import BOARD_COUNTERS

from ..checks import check_int, reject
from ..evt3_decoder import Evt3Decoder
from ..pipeline import EventPipeline
from ..streams import StreamFIFO, StreamRegister, sat_add
from ..uart import UARTRx, UARTTx
from .adapter import TimeClamp
from .link import LinkRx, LinkTx

__all__ = ["BoardCore", "gray_encode", "gray_decode"]


def gray_encode(v):
    return v ^ (v >> 1)


def gray_decode(g, width: int):
    """Binary value of the Gray code ``g`` (an Amaranth value of ``width`` bits)."""
    bits = [None] * width
    bits[width - 1] = g[width - 1]
    for k in reversed(range(width - 1)):
        bits[k] = bits[k + 1] ^ g[k]
    return Cat(*bits)


class BoardCore(wiring.Component):
    """The board's logic (see the module docstring).

    Parameters: ``config`` (:class:`PipelineConfig`), ``divisor`` (UART clocks per bit),
    ``word_fifo_depth`` (power of two), ``coeff_fifo_depth``, ``lanes`` (the pipeline's bank
    structure, default from the configuration), ``tx_fifo_bytes``, ``t_bits`` (32),
    ``bank_primitive`` (``"memory"``; the ULX3S top passes ``"dp16kd"``), ``mult_primitive``
    (``"fabric"``; the ULX3S top passes ``"mult18x18d"``).
    Members: ``word_data`` (16), ``word_valid`` (``word`` domain), ``uart_rx``, ``uart_tx``,
    ``leds`` (8), ``counters`` (the 16 :data:`BOARD_COUNTERS`, as the link reports them).
    """

    def __init__(self, config: PipelineConfig, *, divisor: int = 33,
                 word_fifo_depth: int = 1024, coeff_fifo_depth: int = 16, lanes=None,
                 tx_fifo_bytes: int = 4096, t_bits: int = 32, bank_primitive: str = "memory",
                 mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"BoardCore config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._divisor = check_int(self, "divisor", divisor, 2)
        self._word_depth = check_int(self, "word_fifo_depth", word_fifo_depth, 4)
        if self._word_depth & (self._word_depth - 1):
            raise reject(self, ValueError(f"BoardCore word_fifo_depth must be a power of two, "
                                          f"not {word_fifo_depth!r}"))
        self._coeff_depth = check_int(self, "coeff_fifo_depth", coeff_fifo_depth, 2)
        self._lanes = lanes
        self._primitive = bank_primitive
        self._mult = mult_primitive
        self._tx_bytes = check_int(self, "tx_fifo_bytes", tx_fifo_bytes, 64)
        self._t_bits = check_int(self, "t_bits", t_bits, 24, 32)
        super().__init__({
            "word_data": In(16),
            "word_valid": In(1),
            "uart_rx": In(1, init=1),
            "uart_tx": Out(1, init=1),
            "leds": Out(8),
            "counters": Out(data.ArrayLayout(32, len(BOARD_COUNTERS))),
        })

    @property
    def config(self) -> PipelineConfig:
        return self._config

    @property
    def divisor(self) -> int:
        return self._divisor

    def elaborate(self, platform):
        m = Module()
        cfg, tb = self._config, self._t_bits

        # ---- word domain: input registers, FIFO write, lost-word Gray counter
        w_data = Signal(16)
        w_valid = Signal()
        m.d.word += [w_data.eq(self.word_data), w_valid.eq(self.word_valid)]
        # Buffered: the read data comes from a register, not straight from the EBR (whose 5.8 ns
        # clock-to-output ahead of the decoder's logic was the critical path of the board logic)
        m.submodules.word_fifo = wf = AsyncFIFOBuffered(width=16, depth=self._word_depth + 1,
                                                        r_domain="sync", w_domain="word")
        lost_bin = Signal(16)
        lost_gray = Signal(16)
        m.d.comb += [wf.w_data.eq(w_data), wf.w_en.eq(w_valid)]
        with m.If(w_valid & ~wf.w_rdy):
            m.d.word += [lost_bin.eq(lost_bin + 1), lost_gray.eq(gray_encode(lost_bin + 1))]
        activity = Signal(17)
        with m.If(w_valid):
            m.d.word += activity.eq(activity + 1)

        # ---- sync domain: lost-word count, activity LED
        gray_s = Signal(16)
        m.submodules.lost_sync = FFSynchronizer(lost_gray, gray_s)
        # Three registered steps (a full build's critical path was the Gray decode, the
        # difference and the 32-bit saturating add in one clock): decode, difference, add.
        # The count lags the synchroniser by two clocks more; it stays exact.
        lost_now = Signal(16)
        lost_prev = Signal(16)
        lost_diff = Signal(16)
        words_lost = Signal(32)
        m.d.sync += [lost_now.eq(gray_decode(gray_s, 16)), lost_prev.eq(lost_now),
                     lost_diff.eq(lost_now - lost_prev),
                     words_lost.eq(sat_add(words_lost, lost_diff))]
        act_s = Signal()
        m.submodules.act_sync = FFSynchronizer(activity[16], act_s)

        # ---- decoder, clamp, pipeline
        m.submodules.word_skid = skid = StreamFIFO(16, 4)
        m.d.comb += [skid.i_stream.payload.eq(wf.r_data), skid.i_stream.valid.eq(wf.r_rdy),
                     wf.r_en.eq(skid.i_stream.ready)]
        m.submodules.decoder = dec = Evt3Decoder(tb)
        wiring.connect(m, skid.o_stream, dec.i_stream)
        m.submodules.clamp = clamp = TimeClamp(cfg, tb)
        wiring.connect(m, dec.o_stream, clamp.i_stream)
        m.submodules.pipeline = pipe = EventPipeline(cfg, overflow="stall", lanes=self._lanes,
                                                     t_bits=tb,
                                                     bank_primitive=self._primitive,
                                                     mult_primitive=self._mult)
        wiring.connect(m, clamp.o_stream, pipe.i_stream)

        # ---- host link
        div = self._divisor
        m.submodules.uart_rx = urx = UARTRx(div)
        m.submodules.uart_tx = utx = UARTTx(div)
        m.d.comb += [urx.rx.eq(self.uart_rx), self.uart_tx.eq(utx.tx)]
        m.submodules.link_rx = lrx = LinkRx(cfg, tb)
        wiring.connect(m, urx.o_stream, lrx.i_stream)
        m.submodules.coeff_fifo = cf = StreamFIFO(pipe.layouts.coeffs, self._coeff_depth)
        wiring.connect(m, lrx.o_coeff, cf.i_stream)
        wiring.connect(m, cf.o_stream, pipe.i_coeff)
        m.d.comb += [pipe.score.eq(lrx.score), pipe.count_min.eq(lrx.count_min)]
        m.submodules.link_tx = ltx = LinkTx(cfg, tb, fifo_depth=self._tx_bytes,
                                            fifo_primitive=self._primitive)
        # A registered FIFO between the pipeline and the run builder: its ``ready`` (not full)
        # cuts the combinational ready path that would otherwise run from the run builder's
        # adjacency compare back through MaskOutput and the morphology chain (the critical
        # path of the first davis240 build, docs/board.md).
        m.submodules.mask_fifo = mf = StreamFIFO(pipe.layouts.mask_word, 4)
        wiring.connect(m, pipe.o_stream, mf.i_stream)
        wiring.connect(m, mf.o_stream, ltx.i_stream)
        # the link FIFO's bytes come from its EBR (5.8 ns clock-to-output): a register before
        # the UART's shift register (the 98.1 MHz davis240 build's critical path)
        m.submodules.tx_reg = txr = StreamRegister(8)
        wiring.connect(m, ltx.o_stream, txr.i_stream)
        wiring.connect(m, txr.o_stream, utx.i_stream)
        m.d.comb += [ltx.origin.eq(clamp.origin), ltx.origin_strobe.eq(clamp.origin_strobe),
                     ltx.info_request.eq(lrx.info_request), ltx.started.eq(clamp.origin_valid)]

        rx_errors = Signal(32)
        coeff_sets = Signal(32)
        coeff_wait = Signal(32)
        err = (lrx.error != 0) | urx.framing_error | urx.overrun
        # The increments are registered a clock before their 32-bit saturating adds (a full
        # build's critical path ran from the UART's timer through the error decision into
        # rx_errors' carry chain); every count stays exact, one clock later.
        rx_inc = Signal(3)
        set_inc, wait_inc = Signal(), Signal()
        m.d.sync += [rx_inc.eq(lrx.error + urx.framing_error + urx.overrun),
                     set_inc.eq(lrx.coeff_set), wait_inc.eq(pipe.coeff_wait),
                     rx_errors.eq(sat_add(rx_errors, rx_inc)),
                     coeff_sets.eq(sat_add(coeff_sets, set_inc)),
                     coeff_wait.eq(sat_add(coeff_wait, wait_inc))]
        values = {
            "words_in": dec.counters.words, "words_lost": words_lost,
            "time_raised": clamp.time_raised, "out_of_sensor": clamp.out_of_sensor,
            "mask_pixels_dropped": ltx.pixels_dropped, "rx_errors": rx_errors,
            "coeff_sets": coeff_sets, "coeff_wait_clocks": coeff_wait,
        }
        for n, name in enumerate(BOARD_COUNTERS):
            v = values[name] if name in values else getattr(dec.counters, name)
            m.d.comb += [ltx.counters[n].eq(v), self.counters[n].eq(v)]

        # ---- LEDs
        sticky_lost, sticky_err, sticky_trunc = Signal(), Signal(), Signal()
        with m.If(words_lost != 0):
            m.d.sync += sticky_lost.eq(1)
        with m.If(err):
            m.d.sync += sticky_err.eq(1)
        with m.If(ltx.pixels_dropped != 0):
            m.d.sync += sticky_trunc.eq(1)
        m.d.comb += self.leds.eq(Cat(clamp.origin_valid, act_s, sticky_lost, sticky_err,
                                     pipe.coeff_wait, sticky_trunc, utx.busy, dec.started))
        return m
