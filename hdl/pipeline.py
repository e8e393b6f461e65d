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

The edge reference (``config.edge_ref``): its nine fields of each set (``Layouts.edge``, 209
bits) do not travel in the records. The set (after a register stage, ``coeff_reg``) is forked
into the WarpUnit's part (``Layouts.warp_coeffs``) and the edge path (``edge_tail``, a register
FIFO, then the LUT RAM ``edge_fifo``, then ``edge_head``, another register FIFO: one entry a
window, in window order), and at the Scanner the MeanUnit's record and the head's entry are
joined into the Scanner's record (``Layouts.scan_info``), both taken together. The edge path
never holds up a set the WarpUnit could take (:attr:`EventPipeline.EDGE_FIFO_DEPTH`).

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


def _all(values):
    """The AND of one or more 1-bit ``values``, in their order."""
    values = list(values)
    out = values[0]
    for v in values[1:]:
        out = out & v
    return out


class EventPipeline(wiring.Component):
    """The top level (see the module docstring).

    Parameters: ``config`` (:class:`PipelineConfig`); ``overflow`` (``"stall"`` or ``"drop"``);
    ``input_fifo_depth`` (>= 2); ``lanes`` (bank block structure, default from
    ``config.memory()``); ``t_bits`` (input timestamp width, default 32);
    ``poison_collisions`` (simulation only: a bank read colliding with a write returns all
    ones, proving the design never uses it; see :mod:`.bank`); ``bank_primitive``
    (``"memory"``, or ``"dp16kd"`` for an ECP5 board top: see :class:`.bank.Bank`);
    ``mult_primitive`` (``"fabric"``, or ``"mult18x18d"`` for an ECP5 board top: see
    :data:`.warp_unit.MULT_PRIMITIVES`); ``edge_fifo_depth`` (>= 2, default
    :attr:`EDGE_FIFO_DEPTH`; with the edge reference only; below :attr:`edge_bound` less
    :attr:`EDGE_TAIL_DEPTH` and :attr:`EDGE_HEAD_DEPTH` the coefficient input can wait for the
    edge path, which only tests want).
    """

    #: Entries of the edge FIFO (``config.edge_ref``) by default. A window's entry is written
    #: when the WarpUnit takes its set and read when the Scanner takes its record; in between
    #: the window is held by exactly one of: the WarpUnit (``WarpUnit.WINDOWS_HELD``: its two
    #: coefficient buffers, one of them the window whose CLOSE is in its pipeline, and its
    #: 4-entry close FIFO: 6), the Accumulator (the CLOSE it drains or holds for the
    #: hand-off, and the ``o_info`` register: 2) or the MeanUnit (1). Every hand-off between
    #: them moves a window on the clock it transfers, so the edge FIFO and the register FIFOs
    #: before and after it (the tail by the fork, :attr:`EDGE_TAIL_DEPTH` entries; the head
    #: by the Scanner, :attr:`EDGE_HEAD_DEPTH`) hold at most 6 + 2 + 1 = 9 entries together
    #: (:attr:`edge_bound`), and at most 8 while the WarpUnit's coefficient side is ready (a
    #: buffer free). The tail is full only when all three are (it takes a set a clock and
    #: passes it on the next), so with ``9 - 3 - 2 = 4`` entries or more in the edge FIFO the
    #: tail is never full when the WarpUnit could take a set, and the coefficient input never
    #: waits for the edge path where the WarpUnit would not (on the board the sets share the
    #: host link with the events, and a set held up there would hold up the events that close
    #: windows). 16: the LUT RAM's blocks are 16 words deep, so the margin costs no LUT RAM (a
    #: 15-entry ring and the output register, :class:`StreamFIFO` ``storage="lutram"``).
    #: tests/test_hdl_pipeline.py ``test_edge_fifo_never_holds_up_the_coefficients`` reaches
    #: the 9 and checks the tail is never full while the WarpUnit is ready (and
    #: ``test_edge_fifo_bound_is_tight`` that with an edge FIFO of 3 entries it is).
    EDGE_FIFO_DEPTH = 16
    #: Entries of the register FIFO between the fork and the edge FIFO (three: it takes a set
    #: a clock) and of the one between the edge FIFO and the Scanner's join.
    EDGE_TAIL_DEPTH = 3
    EDGE_HEAD_DEPTH = 2

    def __init__(self, config: PipelineConfig, *, overflow: str = "stall",
                 input_fifo_depth: int = 16, lanes=None, t_bits: int = 32,
                 poison_collisions: bool = False, bank_primitive: str = "memory",
                 mult_primitive: str = "fabric", edge_fifo_depth: int | None = None):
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
        self._edge_depth = check_int(self, "edge_fifo_depth", self.EDGE_FIFO_DEPTH
                                     if edge_fifo_depth is None else edge_fifo_depth, 2)
        #: Filled by :meth:`elaborate` with the edge reference, for tests: the levels of the
        #: edge FIFO, its tail and its head (``"level"``, ``"tail_level"``, ``"head_level"``),
        #: the tail's ``i_stream.ready`` (``"tail_ready"``) and the WarpUnit's
        #: ``i_coeff.ready`` (``"warp_ready"``).
        self.edge_probe: dict | None = None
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

    @property
    def edge_bound(self) -> int:
        """The most entries the edge FIFO and its tail and head FIFOs hold together
        (:attr:`EDGE_FIFO_DEPTH`): the windows whose set was taken and whose record the
        Scanner has not taken."""
        return WarpUnit.WINDOWS_HELD + Accumulator.WINDOWS_HELD + MeanUnit.WINDOWS_HELD

    def _status(self, info):
        """The status FIFO's record of a Scanner record ``info``: the fields the MaskOutput
        reads (``Layouts.status_info``; the whole record without the per-window time test)."""
        lay = self._lay
        if lay.status_info == lay.scan_info:
            return info
        return Cat(*(info[n] for n, _ in lay.status_info))

    def elaborate(self, platform):
        m = Module()
        cfg, tb, lay = self._config, self._t_bits, self._lay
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
            m.submodules.coeff_reg = coeff_reg = StreamFIFO(lay.coeffs, 2)
            wiring.connect(m, wiring.flipped(self.i_coeff), coeff_reg.i_stream)
            coeff_in = coeff_reg.o_stream
        # The fork of each set: the WarpUnit's part (``Layouts.warp_coeffs``, the set's low
        # bits), with per-window lengths the ``len`` into a two-entry FIFO of the WindowClock
        # (which needs window k+1's length at window k's close), with the edge reference its
        # fields into the edge FIFO; a set is taken when every one of them has room. (Three
        # entries of the length FIFO would place the board build differently: 97.5 MHz against
        # 101.6, docs/board.md "Session 11".)
        ic = coeff_in
        forks = [(warp.i_coeff, ic.payload)]
        if cfg.variable_windows:
            m.submodules.len_fifo = len_fifo = StreamFIFO(lay.window_len, 2)
            forks.append((len_fifo.i_stream, ic.payload.len))
        if cfg.edge_ref:
            # Beside the records: one entry a window, in window order, joined with the record
            # at the Scanner below (EDGE_FIFO_DEPTH: it never holds up a set). The WarpUnit's
            # part of the set is its low bits, the edge fields its high ones.
            assert all(lay.coeffs[n].offset == f.offset for n, f in lay.warp_coeffs)
            # The fork writes a three-entry register FIFO (it takes a set a clock) placed with
            # the coefficient register, which feeds the LUT RAM FIFO: without it the fork's
            # ready (the length FIFO's level -> coeff_reg's read side) ran on into the LUT
            # RAM FIFO's write side across the die (95.6 MHz, docs/board.md "Session 19").
            m.submodules.edge_tail = edge_tail = StreamFIFO(lay.edge, self.EDGE_TAIL_DEPTH)
            m.submodules.edge_fifo = edge_fifo = StreamFIFO(lay.edge, self._edge_depth,
                                                            storage="lutram")
            wiring.connect(m, edge_tail.o_stream, edge_fifo.i_stream)
            forks.append((edge_tail.i_stream, Cat(*(ic.payload[n] for n in lay.edge.members))))
            self.edge_probe = {"level": edge_fifo.level, "tail_level": edge_tail.level,
                               "tail_ready": edge_tail.i_stream.ready,
                               "warp_ready": warp.i_coeff.ready}
        if len(forks) == 1:
            wiring.connect(m, wiring.flipped(self.i_coeff), warp.i_coeff)
        else:
            # (statements in this order, the ready's terms last fork first: the netlist of a
            # configuration without the edge reference is the one before the edge FIFO)
            m.d.comb += [f.payload.eq(v) for f, v in forks]
            m.d.comb += [f.valid.eq(ic.valid & _all(g.ready for g, _ in forks if g is not f))
                         for f, _ in forks]
            m.d.comb += ic.ready.eq(_all(f.ready for f, _ in reversed(forks)))
        if cfg.variable_windows:
            wiring.connect(m, len_fifo.o_stream, clock.i_len)
        wiring.connect(m, warp.o_stream, acc.i_stream)
        # No register stage here with the edge reference either: its edge fields travel in
        # the edge FIFO, so the record the Accumulator hands off is the default's (with the
        # MeanUnit's edge_thr, constant there), and the default's builds meet 100 MHz with
        # this hand-off direct (the stage of session 18 was for the 794-bit record).
        wiring.connect(m, acc.o_info, mean.i_stream)
        if cfg.edge_ref:
            # The join: the Scanner takes the MeanUnit's record and the edge FIFO's head
            # together. (The head is always there first: a window's entry is written when
            # its set is taken, before its CLOSE can enter the WarpUnit.) The head comes
            # through a two-entry register FIFO placed with the Scanner: without it the
            # Scanner's start (``scanning`` -> its ready) ran through the join into the LUT
            # RAM FIFO's read side across the die (86.9 MHz, docs/board.md "Session 19").
            m.submodules.edge_head = edge_head = StreamFIFO(lay.edge, self.EDGE_HEAD_DEPTH)
            wiring.connect(m, edge_fifo.o_stream, edge_head.i_stream)
            self.edge_probe["head_level"] = edge_head.level
            mo, eo, si = mean.o_stream, edge_head.o_stream, scanner.i_info
            m.d.comb += [
                *[si.payload[n].eq(mo.payload[n]) for n in lay.window_info.members],
                *[si.payload[n].eq(eo.payload[n]) for n in lay.edge.members],
                si.valid.eq(mo.valid & eo.valid),
                mo.ready.eq(si.ready & eo.valid),
                eo.ready.eq(si.ready & mo.valid),
            ]
        else:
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
