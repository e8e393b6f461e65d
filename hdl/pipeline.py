"""EventPipeline: the whole streaming pipeline, events in, per-window masks and status out.

Golden twin: :class:`evcollide.golden.model.GoldenPipeline` (``run``: every window from the first
event's to the last, empty ones included).

::

    i_stream -> [input FIFO] -> WindowClock -> WarpUnit -> Accumulator (2 banks)
                                                 ^             | window record   ^ scan port
    i_coeff -------------------------------------+             v                 |
                                                           MeanUnit -> Scanner --+
                                                                         | bits   | record
                                                                         v        v
                                                         MorphologyChain -> MaskOutput -> o_stream

Members:

- ``i_stream`` (``Layouts.event_in``): events and time-only ticks, timestamps non-decreasing.
  With ``overflow="stall"`` (default) it has backpressure and nothing is ever dropped. With
  ``overflow="drop"`` it is ``always_ready`` (a sensor that cannot wait): events that find the
  ``input_fifo_depth``-entry input FIFO full are dropped and counted in the ``OVERFLOW`` word
  of the window open at the WindowClock when the drop happens. A tick that finds the FIFO
  full is kept (the latest one) until there is room or a later item supersedes it, so ticks
  are never lost in effect.
- ``i_coeff`` (``Layouts.coeffs``): one coefficient set per window in window order (empty
  windows too); two are buffered, so the host loads window k+1's set while window k runs.
- ``score`` (:class:`ScoreMode`), ``count_min``: run-time inputs, sampled at each scan start
  (drive them with ``config.score`` / ``config.count_min`` to match the golden model).
- ``o_stream`` (``Layouts.mask_word``): per window a ``HEADER``, the set pixels, the status
  record (see :mod:`.mask_output`). Backpressure stalls the scan (never corrupts it).
- ``coeff_wait``: an item is waiting for its window's coefficients (or, with per-window
  lengths, for its window's length at the WindowClock).

Per-window lengths (``config.variable_windows``): each coefficient set carries its window's
length and tau multiplier (``Layouts.coeffs.len``), forked to the WindowClock; window k+1's
set must be loaded for window k to close on anything but the host's closing tick at its end.

Elaboration-time: the frame, binning, widths (the whole :class:`PipelineConfig`), the warp
order and formats, the morphology sequence, the bank block structure (``lanes``), the input
mode and FIFO depth. Run-time: the per-window coefficients and threshold, the score mode and
``count_min``.

Flow of a window through the ping-pong: window k accumulates into bank A while the Scanner reads
and clears bank B (window k-1); at window k's close the Accumulator drains (13 clocks), hands
the record of window k to the MeanUnit and swaps to bank B, which must be clean: if window k
closed before the scan of window k-1 finished, the close waits (input backpressure) and the wait
is counted in window k's ``STALLS`` word. An empty window keeps its bank and costs no scan.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig

from .accumulator import Accumulator
from .checks import check_int, reject
from .layouts import InputKind, ScoreMode, layouts
from .mask_output import MaskOutput
from .mean_unit import MeanUnit
from .morphology import MorphologyChain
from .scanner import Scanner
from .streams import StreamFIFO
from .warp_unit import WarpUnit
from .window_clock import WindowClock

__all__ = ["OVERFLOW_MODES", "EventPipeline"]

OVERFLOW_MODES = ("stall", "drop")


class EventPipeline(wiring.Component):
    """The top level (see the module docstring).

    Parameters: ``config`` (:class:`PipelineConfig`); ``overflow`` (``"stall"`` or ``"drop"``);
    ``input_fifo_depth`` (>= 2); ``lanes`` (bank block structure, default from
    ``config.memory()``); ``t_bits`` (input timestamp width, default 32);
    ``poison_collisions`` (simulation only: a bank read colliding with a write returns all
    ones, proving the design never uses it; see :mod:`.bank`); ``bank_primitive``
    (``"memory"``, or ``"dp16kd"`` for an ECP5 board top: see :class:`.bank.Bank`);
    ``mult_primitive`` (``"fabric"``, or ``"mult18x18d"`` for an ECP5 board top: see
    :data:`.warp_unit.MULT_PRIMITIVES`).
    """

    def __init__(self, config: PipelineConfig, *, overflow: str = "stall",
                 input_fifo_depth: int = 16, lanes=None, t_bits: int = 32,
                 poison_collisions: bool = False, bank_primitive: str = "memory",
                 mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"EventPipeline config must be a PipelineConfig, "
                                         f"not {config!r}"))
        if overflow not in OVERFLOW_MODES:
            raise reject(self, ValueError(f"EventPipeline overflow must be one of "
                                          f"{', '.join(OVERFLOW_MODES)}, not {overflow!r}"))
        self._config = config
        self._overflow = overflow
        self._fifo_depth = check_int(self, "input_fifo_depth", input_fifo_depth, 2)
        self._lanes = lanes
        self._poison = bool(poison_collisions)
        self._primitive = bank_primitive
        self._mult = mult_primitive
        self._t_bits = check_int(self, "t_bits", t_bits, 2, 64)
        self._lay = lay = layouts(config, t_bits)
        super().__init__({
            "i_stream": In(stream.Signature(lay.event_in, always_ready=overflow == "drop")),
            "i_coeff": In(stream.Signature(lay.coeffs)),
            "o_stream": Out(stream.Signature(lay.mask_word)),
            "score": In(ScoreMode),
            "count_min": In(lay.count_bits),
            "coeff_wait": Out(1),
        })

    @property
    def config(self) -> PipelineConfig:
        return self._config

    @property
    def layouts(self):
        return self._lay

    @property
    def overflow(self) -> str:
        return self._overflow

    def _status(self, info):
        """The status FIFO's record of a window record ``info``: the fields the MaskOutput
        reads (``Layouts.status_info``; the whole record without the per-window time test)."""
        lay = self._lay
        if lay.status_info == lay.window_info:
            return info
        return Cat(*(info[n] for n, _ in lay.status_info))

    def elaborate(self, platform):
        m = Module()
        cfg, tb = self._config, self._t_bits
        m.submodules.in_fifo = in_fifo = StreamFIFO(self._lay.event_in, self._fifo_depth)
        m.submodules.clock = clock = WindowClock(cfg, tb, mult_primitive=self._mult)
        m.submodules.warp = warp = WarpUnit(cfg, tb, mult_primitive=self._mult)
        m.submodules.acc = acc = Accumulator(cfg, lanes=self._lanes, t_bits=tb,
                                             poison_collisions=self._poison,
                                             bank_primitive=self._primitive)
        m.submodules.mean = mean = MeanUnit(cfg, tb)
        m.submodules.scanner = scanner = Scanner(cfg, tb, mult_primitive=self._mult)
        m.submodules.status_fifo = status_fifo = StreamFIFO(self._lay.status_info, 4)
        m.submodules.morph = morph = MorphologyChain(cfg)
        m.submodules.out = out = MaskOutput(cfg, tb)

        i = self.i_stream
        if self._overflow == "stall":
            wiring.connect(m, wiring.flipped(i), in_fifo.i_stream)
        else:
            # Events that find the FIFO full are dropped and counted. A tick that finds it full
            # waits in ``pend`` until there is room (a later tick replaces it, a later item
            # written supersedes it: its time is later), so the tick that closes the last
            # window is never lost.
            fi = in_fifo.i_stream
            pend_valid = Signal()
            pend = Signal(self._lay.event_in)
            is_event = i.payload.kind == InputKind.EVENT
            m.d.comb += [
                fi.valid.eq(i.valid | pend_valid),
                fi.payload.eq(Mux(i.valid, i.payload.as_value(), pend.as_value())),
                clock.i_overflow.eq(i.valid & ~fi.ready & is_event),
            ]
            with m.If(fi.ready & fi.valid):
                m.d.sync += pend_valid.eq(0)
            with m.If(i.valid & ~fi.ready & ~is_event):
                m.d.sync += [pend_valid.eq(1), pend.eq(i.payload)]
        wiring.connect(m, in_fifo.o_stream, clock.i_stream)
        wiring.connect(m, clock.o_stream, warp.i_stream)
        coeff_in = self.i_coeff
        if cfg.edge_ref:
            # The edge reference's sets are twice as wide (426 bits on davis240): a register
            # stage takes them first, so the board's coefficient FIFO, placed far from the
            # WarpUnit, sees a registered ready (without it the fork's ready ran from the
            # length FIFO through that FIFO's read side into the WarpUnit's buffer flags:
            # 97.3 MHz, docs/board.md "Session 18").
            m.submodules.coeff_reg = coeff_reg = StreamFIFO(self._lay.coeffs, 2)
            wiring.connect(m, wiring.flipped(self.i_coeff), coeff_reg.i_stream)
            coeff_in = coeff_reg.o_stream
        if cfg.variable_windows:
            # Per-window lengths: each coefficient set is forked, its ``len`` into a two-entry
            # FIFO of the WindowClock (which needs window k+1's length at window k's close),
            # the whole set into the WarpUnit's buffers; a set is taken when both have room.
            # (Three entries would place the board build differently: 97.5 MHz against 101.6,
            # docs/board.md "Session 11".)
            m.submodules.len_fifo = len_fifo = StreamFIFO(self._lay.window_len, 2)
            ic, lf = coeff_in, len_fifo.i_stream
            m.d.comb += [
                warp.i_coeff.payload.eq(ic.payload),
                lf.payload.eq(ic.payload.len),
                warp.i_coeff.valid.eq(ic.valid & lf.ready),
                lf.valid.eq(ic.valid & warp.i_coeff.ready),
                ic.ready.eq(lf.ready & warp.i_coeff.ready),
            ]
            wiring.connect(m, len_fifo.o_stream, clock.i_len)
        elif cfg.edge_ref:
            wiring.connect(m, coeff_in, warp.i_coeff)
        else:
            wiring.connect(m, wiring.flipped(self.i_coeff), warp.i_coeff)
        wiring.connect(m, warp.o_stream, acc.i_stream)
        if cfg.edge_ref:
            # The edge reference's records are wider (794 bits on davis240) and so spread
            # further across the die: a register stage between the Accumulator and the
            # MeanUnit gives the Accumulator's hand-off a registered ready (without it the
            # davis240 build's critical path ran from the MeanUnit's state through the
            # hand-off into the Accumulator's restart: 98.0 MHz, docs/board.md "Session 18").
            m.submodules.info_reg = info_reg = StreamFIFO(self._lay.window_info, 2)
            wiring.connect(m, acc.o_info, info_reg.i_stream)
            wiring.connect(m, info_reg.o_stream, mean.i_stream)
        else:
            wiring.connect(m, acc.o_info, mean.i_stream)
        wiring.connect(m, mean.o_stream, scanner.i_info)
        wiring.connect(m, scanner.scan, acc.scan)
        if cfg.per_window_rank:
            # Each scanned window's erosion rank to the morphology chain, in frame order: a
            # record passes to the status FIFO only when its rank (if it has a frame) fits.
            m.submodules.rank_fifo = rank_fifo = StreamFIFO(4, 4)
            so, si, ri = scanner.o_info, status_fifo.i_stream, rank_fifo.i_stream
            scanned = ~so.payload.empty
            m.d.comb += [
                si.payload.eq(self._status(so.payload)),
                si.valid.eq(so.valid & (ri.ready | ~scanned)),
                ri.payload.eq(so.payload.erode_rank),
                ri.valid.eq(so.valid & scanned & si.ready),
                so.ready.eq(si.ready & (ri.ready | ~scanned)),
            ]
            wiring.connect(m, rank_fifo.o_stream, morph.i_rank)
        elif cfg.per_window_test:
            so, si = scanner.o_info, status_fifo.i_stream
            m.d.comb += [si.payload.eq(self._status(so.payload)), si.valid.eq(so.valid),
                         so.ready.eq(si.ready)]
        else:
            wiring.connect(m, scanner.o_info, status_fifo.i_stream)
        wiring.connect(m, status_fifo.o_stream, out.i_info)
        wiring.connect(m, scanner.o_stream, morph.i_stream)
        wiring.connect(m, morph.o_stream, out.i_stream)
        wiring.connect(m, out.o_stream, wiring.flipped(self.o_stream))
        m.d.comb += [
            scanner.score.eq(self.score),
            scanner.count_min.eq(self.count_min),
            self.coeff_wait.eq(warp.coeff_wait | clock.len_wait if cfg.variable_windows
                               else warp.coeff_wait),
        ]
        return m
