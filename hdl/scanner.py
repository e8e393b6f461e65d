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

The edge reference (``config.edge_ref``; the golden ``Scanner.edge_level`` and ``_edge_ok``):
the record brings each border's depth line (``d0``, ``dd``), which four accumulators step
beside the column and row counters, and the thresholds ``thr_c`` of the counts. Per read,
beside the read line, each border's ``D`` and ``N``, then its quotient
``floor((L (N - D) + D) / (2 D))`` (``L = EDGE_LEVELS``) by a restoring division two bits a
clock, then the largest level over the borders and the testable bit: six registered steps
(:meth:`Scanner._edge_level_stages`), two more than the bank's read, so with the edge
reference the read line is six long and the arriving cell waits two clocks for its level. At
the arriving cell: ``thr_c`` of its count, then ``mean +- thr_c`` beside the product ``L
thr_c`` (a second registered product), then ``K'`` and its clamp, then ``count * K'`` of both
sides: four clocks more than the clip-only test, and a 16-deep bit FIFO, so the Scanner still
issues one read a clock.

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

from evcollide.golden.config import EDGE_D_FRAC, EDGE_D_SHIFT, EDGE_LEVELS, PipelineConfig
from evcollide.golden.params import FLOOR_COUNTS

from .accumulator import ScanPort
from .bank import BANK_LATENCY
from .checks import reject
from .dsp import check_mult_primitive, registered_product
from .layouts import EDGE_FIELD_BITS, ScoreMode, layouts
from .streams import StreamFIFO

__all__ = ["Scanner"]

_SIDES = ("left", "right", "top", "bottom")


def _member(view, name: str):
    """A struct view's member by name, ``"thr[2]"`` an array member's element."""
    if name.endswith("]"):
        base, idx = name[:-1].split("[")
        return view[base][int(idx)]
    return view[name]


class Scanner(wiring.Component):
    """Raster scan, clear and per-pixel test (see the module docstring).

    Members: ``i_info`` (``Layouts.scan_info``: records with ``k_fx``, with the edge reference
    also the window's ``edge`` fields), ``o_info`` (the same records, passed on at scan
    start), ``scan`` (``Out(ScanPort)``), ``o_stream`` (``stream.Signature(1)``: the score
    bits, ``pixels`` per non-empty window, raster order), ``score`` (``In(ScoreMode)``),
    ``count_min`` (``In(C bits)``), ``scanning`` (status).
    """

    FIFO_DEPTH = 12
    #: With the edge reference the arriving cell takes four clocks more to its bit (the
    #: strip pixel's own K'), so the credits cover a deeper FIFO.
    EDGE_FIFO_DEPTH = 16

    def __init__(self, config: PipelineConfig, t_bits: int = 32, mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"Scanner config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._mult = check_mult_primitive(self, mult_primitive)
        self._config = config
        self._lay = layouts(config, t_bits)
        lay = self._lay
        super().__init__({
            "i_info": In(stream.Signature(lay.scan_info)),
            "o_info": Out(stream.Signature(lay.scan_info)),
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
        edge = cfg.edge_ref
        # The read line: a read's tag travels with it for the bank's latency; with the edge
        # reference for as long as its level takes, if longer (the cell then waits for it).
        line_len = max(BANK_LATENCY, self._edge_level_stages()) if edge else BANK_LATENCY
        if test:
            # The window's values in two slots, one per window parity: the free slot loads the
            # record on offer, each read carries its window's tag, and the arriving read takes
            # its window's values from its slot (see "Window slots" in the module docstring).
            # The position of the next read: column and row step with ``addr`` (and wrap).
            cw, ch = cfg.clip_bits
            if not edge:
                win = data.StructLayout({"k_fx": signed(lay.k_bits), "mode": ScoreMode,
                                         "cmin": unsigned(lay.count_bits),
                                         "k_lo": signed(lay.k_bits),
                                         "small_hi": lay.small_prod,
                                         "small_lo": lay.small_prod})
            else:
                # the edge reference forms every pixel's K' from the mean and its count's
                # threshold (thr_c of c = 1..FLOOR_COUNTS, then thr_fx)
                win = data.StructLayout({"mode": ScoreMode, "cmin": unsigned(lay.count_bits),
                                         "mean": unsigned(lay.mean_bits),
                                         "thr": data.ArrayLayout(signed(lay.thr_bits),
                                                                 FLOOR_COUNTS + 1),
                                         "two": 1, "edge_on": 1,
                                         # the displacement lines' start and step per border
                                         **{f"{f}_{n}": signed(EDGE_FIELD_BITS)
                                            for n in _SIDES for f in ("d0", "dd")}})
            slots = [Signal(win, name=f"win{n}", reset_less=True) for n in range(2)]
            wtag = Signal()     # the tag of the window being issued
            col_lo, col_end = Signal(cw), Signal(cw)
            row_lo, row_end = Signal(ch), Signal(ch)
            col = Signal(range(cfg.acc_width))
            row = Signal(range(cfg.acc_height))
            col_last = Signal(init=cfg.acc_width == 1)
            if edge:
                # The edge reference's displacement lines (left, right, top, bottom): ``acc``
                # holds d0 + dd * a at the next read's place a along each border (its row
                # for left and right, its column for top and bottom), in
                # [-EDGE_FIELD_MAX, EDGE_FIELD_MAX) all along (check_coeffs), so as wide as
                # the fields. The window's d0 and dd wait in its slot; ``fresh`` (set at the
                # start, cleared at the first read) makes the first read take d0 from there,
                # so the start enables one flip-flop here, not the lines (a davis240 build's
                # critical path ran from ``scanning`` through the start into their enables:
                # docs/board.md "Session 20").
                acc = [Signal(signed(EDGE_FIELD_BITS), name=f"edge_acc_{n}", reset_less=True)
                       for n in _SIDES]
                fresh = Signal()
                cur = Mux(wtag, slots[1].as_value(), slots[0].as_value())
                cur = win(cur)
                line_at = [Mux(fresh, cur[f"d0_{n}"], a) for a, n in zip(acc, _SIDES)]
                dd = [cur[f"dd_{n}"] for n in _SIDES]

        # ---- issue --------------------------------------------------------------------------
        depth = self.EDGE_FIFO_DEPTH if edge else self.FIFO_DEPTH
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
            if edge:
                m.d.sync += fresh.eq(0)
            if test:
                # (col, row) of ``addr``: like ``last``, a flag keeps the column's wrap a
                # flip-flop; ``last`` wraps both (the scan ends on the last row's last column).
                W = cfg.acc_width
                with m.If(col_last | last):
                    m.d.sync += [col.eq(0), col_last.eq(W == 1),
                                 row.eq(Mux(last, 0, row + 1))]
                    if edge:
                        # a new row: left and right step down their border, top and bottom
                        # start again at its first column
                        m.d.sync += [acc[0].eq(line_at[0] + dd[0]),
                                     acc[1].eq(line_at[1] + dd[1]),
                                     acc[2].eq(cur.d0_top), acc[3].eq(cur.d0_bottom)]
                with m.Else():
                    m.d.sync += [col.eq(col + 1), col_last.eq(col + 1 == W - 1)]
                    if edge:
                        m.d.sync += [acc[0].eq(line_at[0]), acc[1].eq(line_at[1]),
                                     acc[2].eq(line_at[2] + dd[2]),
                                     acc[3].eq(line_at[3] + dd[3])]

        # ---- window start: on an idle clock, or on the clock of the last issue (no bubble) ---
        # (issue & last, written from the flip-flops: one LUT)
        free = ~scanning | (room & last)
        if test:
            # ``drained``: no read of the other tag is left in the line but at its end (driven
            # below). A frame smaller than the read line could start a window before that; its
            # start waits. (From BANK_LATENCY pixels on, the window in between outlasts it.)
            drained = Signal()
            if P < line_len:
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
                if edge:
                    m.d.sync += fresh.eq(1)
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
        line = [Signal(tag, name=f"rd{n}") for n in range(line_len)]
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
            if not edge:
                values = {"k_fx": ip.k_fx, "mode": self.score, "cmin": self.count_min,
                          "k_lo": ip.k_lo_fx, "small_hi": ip.small_hi,
                          "small_lo": ip.small_lo}
            else:
                values = {"mode": self.score, "cmin": self.count_min, "mean": ip.mean_fx,
                          **{f"thr[{c}]": ip.edge_thr[c] for c in range(FLOOR_COUNTS)},
                          f"thr[{FLOOR_COUNTS}]": ip.thr_fx,
                          "two": ip.two_sided, "edge_on": ip.edge_ref,
                          **{f"{f}_{n}": ip[f"edge_{n}_{f}"]
                             for n in _SIDES for f in ("d0", "dd")}}
            for n, slot in enumerate(slots):
                with m.If((wtag != n) & drained):
                    m.d.sync += [_member(slot, f).eq(v) for f, v in values.items()]
        for a, b in zip(line, line[1:]):
            m.d.sync += b.eq(a)
        arrive = line[-1]
        if edge:
            # The strip pixel's level and testability, computed from the read's place while
            # its cell is read: registered steps beside the read line, which is as long as
            # they are, so they arrive with the cell (the module docstring, "The edge
            # reference").
            e_level, e_testable = self._edge_level(m, col, row, line_at)
            for n in range(line_len - self._edge_level_stages()):   # (a longer bank line)
                lv, ts = Signal(len(e_level), reset_less=True), Signal(reset_less=True)
                m.d.sync += [lv.eq(e_level), ts.eq(e_testable)]
                e_level, e_testable = lv, ts
        if test:
            # the arriving read's window values (its slot holds them until the window two on
            # starts, which is after this read has arrived)
            arrive_win = win(Mux(arrive.wtag, slots[1].as_value(), slots[0].as_value()))
        cell = self.scan.data
        for n in range(line_len - BANK_LATENCY):       # the cell waits for its edge level
            c_ = Signal.like(cell, name=f"cell_d{n}", reset_less=True)
            m.d.sync += c_.eq(cell)
            cell = c_
        if edge:
            d_valid, d_t_ok, d_c_ok, d_mode = self._edge_arrival(
                m, arrive, arrive_win, cell, e_level, e_testable)
        else:
            d_valid, d_t_ok, d_c_ok, d_mode = self._arrival(m, arrive, arrive_win
                                                            if test else None, cell)
        bit = Mux(d_mode == ScoreMode.TIME, d_t_ok,
                  Mux(d_mode == ScoreMode.COUNT, d_c_ok,
                      Mux(d_mode == ScoreMode.TIME_AND_COUNT, d_t_ok & d_c_ok,
                          d_t_ok | d_c_ok)))
        # The credits guarantee room: bits.i_stream.ready is high whenever d_valid is.
        m.d.comb += [bits.i_stream.valid.eq(d_valid), bits.i_stream.payload.eq(bit)]
        wiring.connect(m, bits.o_stream, wiring.flipped(self.o_stream))
        return m

    def _arrival(self, m, arrive, arrive_win, cell):
        """The arriving cell's test without the edge reference: ``(d_valid, d_t_ok, d_c_ok,
        d_mode)``, registered."""
        cfg, lay = self._config, self._lay
        F = cfg.frac_bits
        test = cfg.per_window_test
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
            m.d.sync += [q[n].eq(arrive_win[n]) for n in arrive_win.shape().members]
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
        return d_valid, d_t_ok, d_c_ok, d_mode

    #: The edge level's radix: each registered step of its division finds this many bits of
    #: the quotient (two: three steps for the 64 levels' six bits).
    EDGE_DIGIT_BITS = 2

    def _edge_level_stages(self) -> int:
        """Clocks from a read's issue to its edge level: ``D`` and ``N``, the remainder, the
        division's steps, the maximum over the borders."""
        s = EDGE_LEVELS.bit_length() - 1          # the quotient's bits (0 .. EDGE_LEVELS / 2)
        return 3 + -(-s // self.EDGE_DIGIT_BITS)

    def _edge_level(self, m, col, row, acc):
        """The edge reference's ``(level, testable)`` of the read issued
        :meth:`_edge_level_stages` clocks before (registered, arriving with its cell): the
        golden ``Scanner.edge_level``. Per border: ``D = acc >> EDGE_D_SHIFT`` and ``N = (2 b
        d + 1) << EDGE_D_FRAC`` (saturated at ``2**16``, above every ``2 D``); the border is
        left (``D > 0``, ``N < 2 D``), the pixel testable for it where ``N >= D``, and its
        level is ``L/2 - q`` with ``q = floor((L (N - D) + D) / (2 D))`` (``L`` =
        ``EDGE_LEVELS``; ``0 <= q <= L/2``), the golden ``L - floor((L N + D) / (2 D))``
        with ``L/2`` taken off the quotient. ``q`` comes from a restoring division,
        ``EDGE_DIGIT_BITS`` bits a clock: the remainder against the divisor's multiples
        ``j 2 D`` at the digit's place, compared side by side. Over the borders: the largest
        level, and a pixel is testable unless some border it leaves makes it not."""
        cfg = self._config
        b = cfg.binning
        levels = EDGE_LEVELS
        s = levels.bit_length() - 1
        r = self.EDGE_DIGIT_BITS
        digits = -(-s // r)
        dist = (col, cfg.acc_width - 1 - col, row, cfg.acc_height - 1 - row)
        n_sat = 1 << 16
        d_bits = EDGE_FIELD_BITS - EDGE_D_SHIFT              # D, signed
        # the remainder: below (L + 1) D < 2**(d_bits - 1 + s + 1)
        rem_shape = unsigned(d_bits + s + 1)
        lv_shape = unsigned(s)                                # 0 .. L/2 (L/2 = 2**(s - 1))
        # step 1: D and N of the issued read
        e_d = [Signal(signed(d_bits), name=f"edge_D_{n}", reset_less=True) for n in _SIDES]
        e_n = [Signal(range(n_sat + 1), name=f"edge_N_{n}", reset_less=True) for n in _SIDES]
        for k in range(4):
            half_n = Signal(range(2 * b * max(cfg.acc_width, cfg.acc_height) + 2),
                            name=f"edge_2bd1_{_SIDES[k]}")
            m.d.comb += half_n.eq(dist[k] * (2 * b) + 1)
            m.d.sync += [e_d[k].eq(acc[k][EDGE_D_SHIFT:].as_signed()),
                         e_n[k].eq(Mux(half_n >= n_sat >> EDGE_D_FRAC, n_sat,
                                       half_n << EDGE_D_FRAC))]
        # step 2: whether each border is left and allows the test; the division's remainder
        # L (N - D) + D (0 where the border is not left or not testable: the quotient is then
        # unused) and divisor 2 D
        leaves = [Signal(name=f"edge_leaves_{n}", reset_less=True) for n in _SIDES]
        allow = [Signal(name=f"edge_allow_{n}", reset_less=True) for n in _SIDES]
        rem = [Signal(rem_shape, name=f"edge_rem0_{n}", reset_less=True) for n in _SIDES]
        # the divisor's odd multiples j 2 D (2 D and, at radix 4, 6 D) travel with the
        # division; the even ones are their shifts (multiple(j), below)
        mult_shape = unsigned(d_bits + r)
        odd = [j for j in range(1, 1 << r) if j & 1]
        div = [{j: Signal(mult_shape, name=f"edge_{j}x2D0_{n}", reset_less=True) for j in odd}
               for n in _SIDES]

        def multiple(carried, j):
            """``j 2 D`` from the carried odd multiples: ``(j >> t) 2 D << t``."""
            t = (j & -j).bit_length() - 1
            return carried[j >> t] << t
        for k in range(4):
            d, n = e_d[k], e_n[k]
            use = (d > 0) & (n < (d << 1)) & (n >= d)
            m.d.sync += [leaves[k].eq((d > 0) & (n < (d << 1))), allow[k].eq(n >= d),
                         rem[k].eq(Mux(use, ((n - d) << s) + d, 0))]
            # j 2 D by shifts and adds (a product by a constant would become a DSP,
            # combinational and placed far off: docs/board.md "Session 19")
            m.d.sync += [div[k][j].eq(Mux(use, sum(d << (1 + i) for i in range(r)
                                                   if j >> i & 1), 0))
                         for j in odd]
        # the division's steps, most significant digit first: the remainder less each
        # multiple at the digit's place side by side; the digit is the largest that leaves it
        # non-negative (the differences' signs are a thermometer code)
        quo = [Const(0, lv_shape)] * 4
        half = levels // 2
        for step, g in enumerate(reversed(range(digits)), start=1):
            place = g * r
            width = min(r, s - place)
            n_rem = [Signal(rem_shape, name=f"edge_rem{step}_{n}", reset_less=True)
                     for n in _SIDES]
            n_div = [{j: Signal(mult_shape, name=f"edge_{j}x2D{step}_{n}", reset_less=True)
                      for j in odd} for n in _SIDES]
            n_quo = [Signal(lv_shape, name=f"edge_q{step}_{n}", reset_less=True)
                     for n in _SIDES]
            for k in range(4):
                diff = [rem[k] - (multiple(div[k], j) << place) for j in range(1, 1 << width)]
                fits = [~dj[-1] for dj in diff]                   # non-negative
                digit = Signal(range(1 << width), name=f"edge_digit{step}_{_SIDES[k]}")
                m.d.comb += digit.eq(sum(f.as_unsigned() for f in fits))
                new_rem = rem[k]
                for j in range(1, 1 << width):
                    new_rem = Mux(fits[j - 1], diff[j - 1][:rem_shape.width], new_rem)
                m.d.sync += [n_rem[k].eq(new_rem),
                             n_quo[k].eq(quo[k] | (digit << place)),
                             *[n_div[k][j].eq(div[k][j]) for j in odd]]
                if place == 0:
                    # the last digit: the border's level L/2 - q (0 where it is not left
                    # or not testable) chosen among the candidates L/2 - quo - j, formed
                    # beside the differences, so no subtractor follows the digit
                    lv = Const(0, lv_shape)
                    for j in range(1 << width):
                        cand = (half - quo[k] - j)[:lv_shape.width]
                        lv = cand if j == 0 else Mux(fits[j - 1], cand, lv)
                    m.d.sync += n_quo[k].eq(Mux(leaves[k] & allow[k], lv, 0))
            rem, div, quo = n_rem, n_div, n_quo
            # leaves and allow travel with the division
            n_leaves = [Signal(name=f"edge_leaves{step}_{n}", reset_less=True) for n in _SIDES]
            n_allow = [Signal(name=f"edge_allow{step}_{n}", reset_less=True) for n in _SIDES]
            m.d.sync += [a.eq(b_) for a, b_ in zip(n_leaves + n_allow, leaves + allow)]
            leaves, allow = n_leaves, n_allow
        # last step: over the borders, the largest level (the last division step left each
        # border's level in ``quo``): the six pairwise compares side by side, then the first
        # border whose level none exceeds (two compares and two selects in series had made
        # a davis240 build's critical path, docs/board.md "Session 20")
        level = Signal(lv_shape, name="edge_level", reset_less=True)
        testable = Signal(name="edge_testable", reset_less=True)
        lv = quo
        ge = {(a, b): lv[a] >= lv[b] for a in range(4) for b in range(a + 1, 4)}
        first = [ge[0, 1] & ge[0, 2] & ge[0, 3],
                 ~ge[0, 1] & ge[1, 2] & ge[1, 3],
                 ~ge[0, 2] & ~ge[1, 2] & ge[2, 3]]
        m.d.sync += [level.eq(Mux(first[0], lv[0], Mux(first[1], lv[1],
                                                      Mux(first[2], lv[2], lv[3])))),
                     testable.eq(~Cat(*(leaves[k] & ~allow[k] for k in range(4))).any())]
        return level, testable

    def _edge_arrival(self, m, arrive, arrive_win, cell, e_level, e_testable):
        """The arriving cell's test with the edge reference: ``(d_valid, d_t_ok, d_c_ok,
        d_mode)``, registered. A pixel inside the clip, or of a window without the edge
        reference, has level 0; outside the clip it is tested only in a window with it and
        where testable. Stages: the cell (and its window's values), the count's threshold
        ``thr_c``, ``mean +- thr_c`` and ``L thr_c``, ``K'`` before the clamp, the clamp, the
        two products ``count * K'``, the compares."""
        cfg, lay = self._config, self._lay
        F = cfg.frac_bits
        Q = cfg.mean_bits
        # levels of 1 / 2**sh, L <= 2**(sh - 1)
        sh = EDGE_LEVELS.bit_length() - 1
        lv_bits = len(e_level)
        # mean in [0, 2**Q), thr_c in [-2**Q, 2**Q]: L thr_c within 2**(Q + sh - 1), K'
        # before the clamp within 2**(Q + 2)
        wide = signed(Q + sh + 1)
        # the cell with its window's values
        q = {n: Signal(shape, name=f"eq_{n}", reset_less=True) for n, shape in (
            ("count", lay.count_bits), ("tsum", lay.tsum_bits), ("level", lv_bits),
            ("pre", 1))}
        q_valid = Signal()
        q_win = Signal(arrive_win.shape(), name="eq_win", reset_less=True)
        edge_here = arrive_win.edge_on & ~arrive.inside
        m.d.sync += [q_valid.eq(arrive.valid), q["count"].eq(cell.count),
                     q["tsum"].eq(cell.tsum), q_win.eq(arrive_win),
                     q["level"].eq(Mux(edge_here, e_level, 0)),
                     q["pre"].eq(arrive.inside | (arrive_win.edge_on & e_testable))]
        # the count's threshold (counts above FLOOR_COUNTS take thr_fx; 0 is gated)
        s1_valid = Signal()
        s1 = {n: Signal(shape, name=f"e1_{n}", reset_less=True) for n, shape in (
            ("count", lay.count_bits), ("tsh", lay.tsum_bits + F), ("level", lv_bits),
            ("gate", 1), ("thr", signed(lay.thr_bits)))}
        s1_win = Signal(q_win.shape(), name="e1_win", reset_less=True)
        cls = Mux(q["count"] > FLOOR_COUNTS, FLOOR_COUNTS, q["count"] - 1)
        with m.Switch(cls[:(FLOOR_COUNTS).bit_length()]):
            for c in range(FLOOR_COUNTS + 1):
                with m.Case(c):
                    m.d.sync += s1["thr"].eq(q_win.thr[c])
        m.d.sync += [s1_valid.eq(q_valid), s1["count"].eq(q["count"]),
                     s1["tsh"].eq(q["tsum"] << F), s1["level"].eq(q["level"]),
                     s1["gate"].eq(q["pre"] & (q["count"] != 0)), s1_win.eq(q_win)]
        # mean +- thr_c and the product L thr_c (a registered product: a MULT18X18D on the
        # board)
        s2_valid = Signal()
        s2 = {n: Signal(shape, name=f"e2_{n}", reset_less=True) for n, shape in (
            ("count", lay.count_bits), ("tsh", lay.tsum_bits + F), ("level", lv_bits),
            ("gate", 1), ("hi", wide), ("lo", wide))}
        s2_win = Signal(q_win.shape(), name="e2_win", reset_less=True)
        t, lv = s1["thr"], s1["level"]
        lt = registered_product(m, "e_lt", lv, t, wide, self._mult)
        mean = s1_win.mean
        m.d.sync += [s2_valid.eq(s1_valid), s2["count"].eq(s1["count"]),
                     s2["tsh"].eq(s1["tsh"]), s2["level"].eq(lv), s2["gate"].eq(s1["gate"]),
                     s2["hi"].eq(mean + t), s2["lo"].eq(mean - t), s2_win.eq(s1_win)]
        # K' before the clamp: mean +- thr_c - (L (half +- thr_c) >> sh), where L half is a
        # multiple of 2**sh: (L << (Q - 1 - sh)) + (+-L thr_c >> sh)
        s3_valid = Signal()
        s3 = {n: Signal(shape, name=f"e3_{n}", reset_less=True) for n, shape in (
            ("count", lay.count_bits), ("tsh", lay.tsum_bits + F), ("gate", 1),
            ("hi", wide), ("lo", wide))}
        s3_win = Signal(q_win.shape(), name="e3_win", reset_less=True)
        lhalf = s2["level"] << (Q - 1 - sh)
        m.d.sync += [s3_valid.eq(s2_valid), s3["count"].eq(s2["count"]),
                     s3["tsh"].eq(s2["tsh"]), s3["gate"].eq(s2["gate"]), s3_win.eq(s2_win),
                     s3["hi"].eq(s2["hi"] - lhalf - (lt >> sh)),
                     s3["lo"].eq(s2["lo"] - lhalf - ((-lt) >> sh))]
        # the clamp to [-1, 2**Q - 1] (bit tests: negative, or a bit from Q up set)
        assert cfg.k_min == -1 and cfg.k_max == (1 << Q) - 1

        def clamp(v):
            return Mux(v[-1], cfg.k_min, Mux(v[Q:-1].any(), cfg.k_max, v[:Q + 1]))
        s4_valid = Signal()
        s4 = {n: Signal(shape, name=f"e4_{n}", reset_less=True) for n, shape in (
            ("count", lay.count_bits), ("tsh", lay.tsum_bits + F), ("gate", 1),
            ("k_hi", signed(lay.k_bits)), ("k_lo", signed(lay.k_bits)), ("two", 1),
            ("mode", ScoreMode), ("cmin", lay.count_bits))}
        m.d.sync += [s4_valid.eq(s3_valid), s4["count"].eq(s3["count"]),
                     s4["tsh"].eq(s3["tsh"]), s4["gate"].eq(s3["gate"]),
                     s4["k_hi"].eq(clamp(s3["hi"])), s4["k_lo"].eq(clamp(s3["lo"])),
                     s4["two"].eq(s3_win.two), s4["mode"].eq(s3_win.mode),
                     s4["cmin"].eq(s3_win.cmin)]
        # count * K' of both sides
        shape = signed(cfg.widths()["count_times_K"][0])
        p_hi = registered_product(m, "e_prod_hi", s4["count"], s4["k_hi"], shape, self._mult)
        p_lo = registered_product(m, "e_prod_lo", s4["count"], s4["k_lo"], shape, self._mult)
        p_valid = Signal()
        p = {n: Signal(sh, name=f"e5_{n}", reset_less=True) for n, sh in (
            ("count", lay.count_bits), ("tsh", lay.tsum_bits + F), ("gate", 1), ("two", 1),
            ("mode", ScoreMode), ("cmin", lay.count_bits))}
        m.d.sync += [p_valid.eq(s4_valid), *[p[n].eq(s4[n]) for n in p]]
        # the compares, registered as the plain test's
        d_valid = Signal()
        d_hi, d_lo, d_gate = (Signal(name=n, reset_less=True) for n in ("e_hi", "e_lo", "e_gate"))
        d_c_ok = Signal(reset_less=True)
        d_mode = Signal(ScoreMode, reset_less=True)
        d_t_ok = Signal()
        m.d.sync += [d_valid.eq(p_valid), d_hi.eq(p["tsh"] > p_hi),
                     d_lo.eq(p["two"] & (p["tsh"] < p_lo)), d_gate.eq(p["gate"]),
                     d_c_ok.eq(p["count"] >= p["cmin"]), d_mode.eq(p["mode"])]
        m.d.comb += d_t_ok.eq(d_gate & (d_hi | d_lo))
        return d_valid, d_t_ok, d_c_ok, d_mode
