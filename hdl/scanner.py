"""Scanner: reads the closed bank in raster order, one pixel a clock, clearing it behind the read,
and emits each pixel's score bit.

Golden twin: :class:`evcollide.golden.model.Scanner`. Per pixel, with ``K = k_fx`` of the
window (from the MeanUnit) and the run-time inputs ``score`` (:class:`ScoreMode`) and
``count_min``:

- time test: ``count > 0 and (tsum << F) > count * K`` (no per-pixel division);
- count test: ``count >= count_min``;
- bit: ``TIME``, ``COUNT``, ``TIME_AND_COUNT`` (both) or ``TIME_OR_COUNT`` (either).

Per-window time test (``config.per_window_test``; the golden ``Scanner.score(test=...)``):
the time test of a pixel of ``c`` events is ``(tsum << F) > c * K_hi(c)`` or ``(tsum << F) <
c * K_lo(c)``, and only inside the window's view clip (``clip_left <= col < acc_width -
clip_right``, ``clip_top <= row < acc_height - clip_bottom``). The record brings ``c * K(c)``
of ``c = 1..FLOOR_COUNTS`` ready (``small_hi``, ``small_lo``) and the two ``K`` of the larger
counts (``k_fx``, ``k_lo_fx``; a one-sided window's ``K_lo`` is -1, which nothing passes, see
the MeanUnit). Per read the column and row (counters beside ``addr``) give the clip bit, which
travels with the read like ``K``; as the cell arrives ``count * K_lo`` is a second registered
product beside ``count * K``, while the small-count products are selected by ``count``; then
the high and low compares (each of the product or of the selected small value, by ``count >
FLOOR_COUNTS``) are registered, and the bit combines them with the clip and the count test.
Same stages, latency and credits as without it.

Window slots (per-window time test only): a window's values (``K``, ``K_lo``, the small-count
products, the mode and ``count_min``: 184 bits on davis240) do not travel the read line. They
sit in two slots, one per window parity; each scan start toggles the tag, each read carries
the tag (one bit, with its clip bit), and the arriving read takes its window's values from
its slot into the cell's register. The slot of the next tag loads the record on offer on
every clock once no read of its previous window is left in the line before the arrival stage
(``drained``), so it holds the record taken at the next start. With ``pixels >=
BANK_LATENCY`` every start finds the line drained (the window in between issues that many
reads); a smaller frame's start waits for it.

``score`` and ``count_min`` are sampled when a window's scan starts, so changing them between
windows is safe; the PipelineConfig values are the intended ones (the golden model uses them).

Per window record on ``i_info`` (in window order): the record is passed on to ``o_info`` (for
the MaskOutput's status) as the scan starts. An ``empty`` record (N = 0: nothing was written, the
bank is still clean) is passed on with no scan and no bits; the MaskOutput emits its header and
status only. Otherwise ``pixels`` addresses are issued on the scan port, each read clearing the
cell one clock later, and ``done`` pulses with the last clear (the bank is clean from the next
clock, so the Accumulator may swap into it).

Timing: reads are issued one a clock while credits last: the bit FIFO (``12`` entries) plus the
reads in flight (bank latency 4, a register for the arriving cell, the product register, then
the tests' register before the FIFO) never exceed its depth, so ``o_stream`` backpressure
stops the issue of reads (never corrupts or drops) and a sink that keeps up sees one bit a
clock. Latency from the record's transfer to the first bit: 8 clocks. Parameter
``mult_primitive`` (:data:`.dsp.MULT_PRIMITIVES`): the ``count * K`` product as fabric or as a
MULT18X18D (with the per-window time test, ``count * K_lo`` is a second one). The next window's
scan starts on the clock after the last read of this one (its record is taken on that clock), so
consecutive windows scan with no bubble; ``K``, the mode and ``count_min`` (and the time test's
values) travel with each read, so the reads still in flight keep their window's values.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig
from evcollide.golden.params import FLOOR_COUNTS

from .accumulator import ScanPort
from .bank import BANK_LATENCY
from .checks import EDGE_REF_MISSING, reject
from .dsp import check_mult_primitive, registered_product
from .layouts import ScoreMode, layouts
from .streams import StreamFIFO

__all__ = ["Scanner"]


class Scanner(wiring.Component):
    """Raster scan, clear and per-pixel test (see the module docstring).

    Members: ``i_info`` (records with ``k_fx``), ``o_info`` (the same records, passed on at scan
    start), ``scan`` (``Out(ScanPort)``), ``o_stream`` (``stream.Signature(1)``: the score bits,
    ``pixels`` per non-empty window, raster order), ``score`` (``In(ScoreMode)``),
    ``count_min`` (``In(C bits)``), ``scanning`` (status).
    """

    FIFO_DEPTH = 12

    def __init__(self, config: PipelineConfig, t_bits: int = 32, mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"Scanner config must be a PipelineConfig, "
                                         f"not {config!r}"))
        if config.edge_ref:
            raise reject(self, ValueError(EDGE_REF_MISSING))
        self._mult = check_mult_primitive(self, mult_primitive)
        self._config = config
        self._lay = layouts(config, t_bits)
        lay = self._lay
        super().__init__({
            "i_info": In(stream.Signature(lay.window_info)),
            "o_info": Out(stream.Signature(lay.window_info)),
            "scan": Out(ScanPort(lay.addr_bits, lay.cell)),
            "o_stream": Out(stream.Signature(1)),
            "score": In(ScoreMode),
            "count_min": In(lay.count_bits),
            "scanning": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        P = cfg.pixels
        F = cfg.frac_bits
        addr = Signal(lay.addr_bits)
        bank = Signal()
        k_fx = Signal(signed(lay.k_bits))
        mode = Signal(ScoreMode)
        cmin = Signal(lay.count_bits)
        ii, oi = self.i_info, self.o_info

        test = cfg.per_window_test
        if test:
            # The window's values in two slots, one per window parity: the free slot loads the
            # record on offer, each read carries its window's tag, and the arriving read takes
            # its window's values from its slot (see "Window slots" in the module docstring).
            # The position of the next read: column and row step with ``addr`` (and wrap).
            cw, ch = cfg.clip_bits
            win = data.StructLayout({"k_fx": signed(lay.k_bits), "mode": ScoreMode,
                                     "cmin": unsigned(lay.count_bits),
                                     "k_lo": signed(lay.k_bits), "small_hi": lay.small_prod,
                                     "small_lo": lay.small_prod})
            slots = [Signal(win, name=f"win{n}", reset_less=True) for n in range(2)]
            wtag = Signal()     # the tag of the window being issued
            col_lo, col_end = Signal(cw), Signal(cw)
            row_lo, row_end = Signal(ch), Signal(ch)
            col = Signal(range(cfg.acc_width))
            row = Signal(range(cfg.acc_height))
            col_last = Signal(init=cfg.acc_width == 1)

        # ---- issue --------------------------------------------------------------------------
        depth = self.FIFO_DEPTH
        m.submodules.bits = bits = StreamFIFO(1, depth)
        reserved = Signal(range(depth + 1))
        issue = Signal()
        # Flip-flops, not compares, decide an issue: "room" = reserved < depth and "last" =
        # addr == P - 1 are kept as registers updated with their counters, so the Scanner's
        # window hand-off (issue & last -> ready to the Accumulator) is two LUTs deep.
        room = Signal(init=1)
        last = Signal(init=P == 1)
        scanning = Signal()    # a window's scan is under way
        m.d.comb += self.scanning.eq(scanning)
        m.d.comb += [
            issue.eq(scanning & room),
            self.scan.addr.eq(addr),
            self.scan.bank.eq(bank),
        ]
        # The clear of a cell follows its read by one clock (never the same address in the
        # same clock as a read: the banks need no read-during-write behaviour).
        m.d.sync += [
            self.scan.clear.eq(issue),
            self.scan.clear_addr.eq(addr),
            self.scan.clear_bank.eq(bank),
            self.scan.done.eq(issue & last),
        ]
        # The address wraps to 0 at a scan's last read, so a scan starts at 0 and ``last`` is
        # right without the start touching either: only issues update them, and the start
        # (a record taken: valid, ready, empty, from other blocks) reaches no more than the
        # record's registers and ``scanning`` (a davis240 build's critical path ran from
        # ``scanning`` through the start into ``last``'s set/reset).
        with m.If(issue):
            m.d.sync += [addr.eq(Mux(last, 0, addr + 1)),
                         last.eq(Mux(last, P == 1, addr + 1 == P - 1))]
            with m.If(last):
                m.d.sync += scanning.eq(0)
            if test:
                # (col, row) of ``addr``: like ``last``, a flag keeps the column's wrap a
                # flip-flop; ``last`` wraps both (the scan ends on the last row's last column).
                W = cfg.acc_width
                with m.If(col_last | last):
                    m.d.sync += [col.eq(0), col_last.eq(W == 1),
                                 row.eq(Mux(last, 0, row + 1))]
                with m.Else():
                    m.d.sync += [col.eq(col + 1), col_last.eq(col + 1 == W - 1)]

        # ---- window start: on an idle clock, or on the clock of the last issue (no bubble) ---
        # (issue & last, written from the flip-flops: one LUT)
        free = ~scanning | (room & last)
        if test:
            # ``drained``: no read of the other tag is left in the line but at its end (driven
            # below). A frame smaller than the read line could start a window before that; its
            # start waits. (From BANK_LATENCY pixels on, the window in between outlasts it.)
            drained = Signal()
            if P < BANK_LATENCY:
                free = free & drained
        m.d.comb += [
            oi.valid.eq(free & ii.valid),
            oi.payload.eq(ii.payload),
            ii.ready.eq(free & oi.ready),
        ]
        with m.If(ii.valid & ii.ready & ~ii.payload.empty):
            if not test:
                m.d.sync += [
                    scanning.eq(1),
                    bank.eq(ii.payload.bank),
                    k_fx.eq(ii.payload.k_fx),
                    mode.eq(self.score),
                    cmin.eq(self.count_min),
                ]
            else:
                ip = ii.payload
                m.d.sync += [
                    scanning.eq(1),
                    bank.eq(ip.bank),
                    wtag.eq(~wtag),
                    col_lo.eq(ip.clip_left), col_end.eq(cfg.acc_width - ip.clip_right),
                    row_lo.eq(ip.clip_top), row_end.eq(cfg.acc_height - ip.clip_bottom),
                ]
        out_xfer = self.o_stream.valid & self.o_stream.ready
        reserved_next = reserved + issue.as_unsigned() - out_xfer.as_unsigned()
        m.d.sync += [reserved.eq(reserved_next), room.eq(reserved_next < depth)]

        # ---- returning data: product, decision ----------------------------------------------
        # The window's K, mode and count_min travel with each read (the next window's scan may
        # start while the last reads of this one are in flight). With the per-window time test
        # the window's tag and the read's clip bit travel instead, and the arriving read takes
        # the values from its window's slot.
        if not test:
            tag = data.StructLayout({"valid": 1, "k_fx": signed(lay.k_bits), "mode": ScoreMode,
                                     "cmin": unsigned(lay.count_bits)})
        else:
            tag = data.StructLayout({"valid": 1, "wtag": 1, "inside": 1})
        line = [Signal(tag, name=f"rd{n}") for n in range(BANK_LATENCY)]
        if not test:
            m.d.sync += [line[0].valid.eq(issue), line[0].k_fx.eq(k_fx), line[0].mode.eq(mode),
                         line[0].cmin.eq(cmin)]
        else:
            m.d.sync += [line[0].valid.eq(issue), line[0].wtag.eq(wtag),
                         line[0].inside.eq((col >= col_lo) & (col < col_end)
                                           & (row >= row_lo) & (row < row_end))]
            m.d.comb += drained.eq(~Cat(*(r.valid & (r.wtag != wtag)
                                          for r in line[:-1])).any())
            # The free slot (of the next tag) loads the record on offer every clock once the
            # reads of its last window have drained, so at a start it holds the new window's
            # values; the start's logic enables none of these flip-flops (184 on davis240; a
            # davis240 build's critical path ran from ``scanning`` through the start into them).
            ip = ii.payload
            values = {"k_fx": ip.k_fx, "mode": self.score, "cmin": self.count_min,
                      "k_lo": ip.k_lo_fx, "small_hi": ip.small_hi, "small_lo": ip.small_lo}
            for n, slot in enumerate(slots):
                with m.If((wtag != n) & drained):
                    m.d.sync += [slot[f].eq(v) for f, v in values.items()]
        for a, b in zip(line, line[1:]):
            m.d.sync += b.eq(a)
        arrive = line[-1]
        if test:
            # the arriving read's window values (its slot holds them until the window two on
            # starts, which is after this read has arrived)
            arrive_win = win(Mux(arrive.wtag, slots[1].as_value(), slots[0].as_value()))
        cell = self.scan.data
        # The cell is registered as it arrives (the bank's data comes through the
        # Accumulator's bank select, from EBRs across the die), then count * K is one
        # registered product (a MULT18X18D with its output register on the board): neither
        # route shares a clock with the multiplier.
        q = {"valid": Signal(), "count": Signal(lay.count_bits, reset_less=True),
             "tsum": Signal(lay.tsum_bits, reset_less=True),
             "k_fx": Signal(signed(lay.k_bits), reset_less=True),
             "mode": Signal(ScoreMode, reset_less=True),
             "cmin": Signal(lay.count_bits, reset_less=True)}
        if not test:
            m.d.sync += [q["valid"].eq(arrive.valid), q["count"].eq(cell.count),
                         q["tsum"].eq(cell.tsum), q["k_fx"].eq(arrive.k_fx),
                         q["mode"].eq(arrive.mode), q["cmin"].eq(arrive.cmin)]
        else:
            q.update({"k_lo": Signal(signed(lay.k_bits), reset_less=True),
                      "small_hi": Signal(lay.small_prod, reset_less=True),
                      "small_lo": Signal(lay.small_prod, reset_less=True),
                      "inside": Signal(reset_less=True)})
            m.d.sync += [q["valid"].eq(arrive.valid), q["count"].eq(cell.count),
                         q["tsum"].eq(cell.tsum), q["inside"].eq(arrive.inside)]
            m.d.sync += [q[n].eq(arrive_win[n]) for n in win.members]
        p_valid = Signal()
        p_count = Signal(lay.count_bits, reset_less=True)
        p_tsh = Signal(lay.tsum_bits + F, reset_less=True)
        p_prod = registered_product(m, "p_prod", q["count"], q["k_fx"],
                                    signed(cfg.widths()["count_times_K"][0]), self._mult)
        p_mode = Signal(ScoreMode, reset_less=True)
        p_cmin = Signal(lay.count_bits, reset_less=True)
        m.d.sync += [
            p_valid.eq(q["valid"]),
            p_count.eq(q["count"]),
            p_tsh.eq(q["tsum"] << F),
            p_mode.eq(q["mode"]),
            p_cmin.eq(q["cmin"]),
        ]
        if test:
            # Beside the products: count * K_lo, the small-count products selected by count
            # (count mod FLOOR_COUNTS picks among them, FLOOR_COUNTS a power of two: 4 -> 0;
            # counts above FLOOR_COUNTS, and 0, use the products or are gated), whether the
            # product counts, and the gate (count > 0 and inside the clip).
            nsel = (FLOOR_COUNTS - 1).bit_length()
            assert FLOOR_COUNTS == 1 << nsel, "the small-count select needs a power of two"
            p_prod_lo = registered_product(m, "p_prod_lo", q["count"], q["k_lo"],
                                           signed(cfg.widths()["count_times_K"][0]),
                                           self._mult)
            p_small_hi = Signal(signed(lay.k_bits + 2), reset_less=True)
            p_small_lo = Signal(signed(lay.k_bits + 2), reset_less=True)
            p_big = Signal(reset_less=True)
            p_gate = Signal(reset_less=True)
            sel = Cat(q["count"], Const(0, nsel))[:nsel]
            with m.Switch(sel):
                for v in range(FLOOR_COUNTS):
                    idx = (v - 1) % FLOOR_COUNTS      # the index c - 1 of c = v (mod 2**nsel)
                    with m.Case(v):
                        m.d.sync += [p_small_hi.eq(q["small_hi"][idx]),
                                     p_small_lo.eq(q["small_lo"][idx])]
            m.d.sync += [p_big.eq(q["count"] > FLOOR_COUNTS),
                         p_gate.eq((q["count"] != 0) & q["inside"])]
        # The two tests' results are registered before the mode selects the bit (their carry
        # chains then end at flip-flops, not at the bit FIFO's LUT RAM: a davis240 build's
        # critical path ran from p_tsh through the compare into the FIFO's write data).
        d_valid = Signal()
        d_t_ok = Signal(reset_less=True)
        d_c_ok = Signal(reset_less=True)
        d_mode = Signal(ScoreMode, reset_less=True)
        if test:
            m.d.sync += [d_valid.eq(p_valid), d_c_ok.eq(p_count >= p_cmin), d_mode.eq(p_mode)]
            # Each side's compare (of the product, or of the selected small-count product) is
            # registered as the plain test's is; gate and sides combine in the bit's logic.
            d_hi = Signal(reset_less=True)
            d_lo = Signal(reset_less=True)
            d_gate = Signal(reset_less=True)
            m.d.sync += [d_hi.eq(Mux(p_big, p_tsh > p_prod, p_tsh > p_small_hi)),
                         d_lo.eq(Mux(p_big, p_tsh < p_prod_lo, p_tsh < p_small_lo)),
                         d_gate.eq(p_gate)]
            m.d.comb += d_t_ok.eq(d_gate & (d_hi | d_lo))
        else:
            # (as before the per-window test, statement for statement: the netlist of a
            # configuration without it is the one its board builds measured)
            m.d.sync += [d_valid.eq(p_valid), d_t_ok.eq((p_count != 0) & (p_tsh > p_prod)),
                         d_c_ok.eq(p_count >= p_cmin), d_mode.eq(p_mode)]
        bit = Mux(d_mode == ScoreMode.TIME, d_t_ok,
                  Mux(d_mode == ScoreMode.COUNT, d_c_ok,
                      Mux(d_mode == ScoreMode.TIME_AND_COUNT, d_t_ok & d_c_ok,
                          d_t_ok | d_c_ok)))
        # The credits guarantee room: bits.i_stream.ready is high whenever d_valid is.
        m.d.comb += [bits.i_stream.valid.eq(d_valid), bits.i_stream.payload.eq(bit)]
        wiring.connect(m, bits.o_stream, wiring.flipped(self.o_stream))
        return m
