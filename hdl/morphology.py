"""Streaming 4x4 binary erosion and dilation (OpenCV's anchor and borders), one pixel a clock.

Twins of :func:`evcollide.golden.morphology.erode4x4` / ``dilate4x4``: output pixel ``(r, c)``
is the AND (erosion) or OR (dilation) of input rows ``r-2 .. r+1`` and columns ``c-2 .. c+1``,
pixels outside the frame counting as 1 for erosion and 0 for dilation.

Stream contract (both blocks). ``i_stream`` / ``o_stream`` carry one mask bit per transfer, whole
frames of ``width x height`` pixels in raster order (row 0 first, column 0 first) with no
framing signal: the block counts positions itself, so frames must be complete. Output frames
are the same size and order as input frames.

Structure: a separable filter. A horizontal stage keeps the last three inputs of the row in a
shift register and emits ``h(r, c)`` (the 4-wide row operation) when input ``(r, c+1)`` arrives;
the last column's ``h(r, W-1)`` is emitted with the first input of the next row (its window
ends outside the frame), and the frame's final ``h`` on the next active cycle. A vertical stage
keeps, per column, the three previous ``h`` rows in a line buffer (``lib.memory.Memory``,
``width`` words of 3 bits, one asynchronous read port and one write port: LUT RAM) and emits output
``(r-1, c)`` when ``h(r, c)`` arrives. The frame's last row (whose window extends below the
frame) is flushed from the line buffer in ``width`` cycles after the frame ends; that flush runs
concurrently with row 0 of the next frame (which produces no output), so back-to-back frames
stream at one pixel a clock with no bubble.

Timing:

- throughput: one input and at most one output a clock; ``i_stream.ready`` is low only while
  the skid register holds an output (the output register held an untaken one when it was
  made): ``ready`` is a flip-flop, not a function of ``o_stream.ready``, so chained stages
  have no combinational ready path (they cut it for timing), and a sink that keeps up sees
  no stall;
- latency: output ``(r, c)`` leaves one clock after input ``(r+1, c+1)`` is taken (one row plus
  one pixel); the last row of a frame follows its last input by ``width + 2`` clocks;
- backpressure: ``o_stream`` low ``ready`` freezes the block one clock later, its last output
  kept in the skid register (nothing is lost, nothing skipped);
- reset clears position counters: a partial frame in flight is discarded.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .checks import check_int, reject

__all__ = ["Support3x3", "Erode4x4", "RankErode4x4", "Dilate4x4", "MorphologyChain"]


def _skid_output(m: Module):
    """The output side shared by the mask stages: returns ``(out_ok, finish)``. ``out_ok``
    (``~skid_valid``, a flip-flop) says the stage may make an output this clock; call
    ``finish(o, emit, val)`` once, with the stage's output stream, its "output made" condition
    and its value: an output made while ``o`` holds an untaken one goes to the skid register;
    when ``o`` is taken (or empty) it reloads from the skid register first, else from this
    clock's output. So neither a stage's ``ready`` nor its state depends combinationally on
    ``o.ready``, and a chain of stages has no combinational ready path."""
    skid_valid = Signal()
    skid_val = Signal()
    out_ok = Signal()
    m.d.comb += out_ok.eq(~skid_valid)

    def finish(o, emit, val):
        with m.If(~o.valid | o.ready):
            with m.If(skid_valid):
                m.d.sync += [o.valid.eq(1), o.payload.eq(skid_val), skid_valid.eq(0)]
            with m.Elif(emit):
                m.d.sync += [o.valid.eq(1), o.payload.eq(val)]
            with m.Else():
                m.d.sync += o.valid.eq(0)
        with m.Elif(emit):
            m.d.sync += [skid_valid.eq(1), skid_val.eq(val)]
    return out_ok, finish


class _MaskStage(wiring.Component):
    """A stage of whole ``width x height`` mask frames, one bit a transfer (both >= 2)."""

    def __init__(self, width: int, height: int, ports: dict | None = None):
        self._width = check_int(self, "width", width, 2)
        self._height = check_int(self, "height", height, 2)
        super().__init__({
            "i_stream": In(stream.Signature(1)),
            "o_stream": Out(stream.Signature(1)),
            **(ports or {}),
        })

    @property
    def width(self) -> int:
        return self._width

    @property
    def height(self) -> int:
        return self._height


class _Morph4x4(_MaskStage):
    """Common implementation. Subclasses set ``_fill`` (an input pixel outside the frame),
    ``_hbits`` (width of a horizontal sample ``h``), ``_hop`` (the 4-wide row operation on
    bits, giving ``h``), ``_hfill`` (``h`` of a row outside the frame) and ``_vop`` (the
    4-high column operation on ``h`` samples, giving the output bit)."""

    _fill: int
    _hbits = 1
    _name: str
    #: Widths above this register the line buffer's read address and write (see elaborate):
    #: all of them (the tests raise it to run the combinational form too).
    REGISTERED_FROM = 1

    @property
    def _hfill(self):
        return self._fill

    def _hop(self, *bits):
        return self._op(*bits)

    def _vop(self, *hs, flush=False):
        return self._op(*hs)

    # The line buffer word of a column: by default the three previous h samples (rows r-1,
    # r-2, r-3 in fields 0, 1, 2); a subclass may keep something else (RankErode4x4: their
    # prefix sums), through these hooks.
    @property
    def _lb_widths(self) -> tuple[int, int, int]:
        return (self._hbits,) * 3

    def _lb_fields(self, word):
        a, b, _ = self._lb_widths
        return word[:a], word[a:a + b], word[a + b:]

    def _lb_first(self, h):
        """The word written for h of row 0 (rows above the frame are ``_hfill``)."""
        hf = Const(self._hfill, self._hbits)
        return Cat(h, hf, hf)

    def _lb_next(self, fields, h):
        """The word written for h of a later row, from the column's word read."""
        return Cat(h, fields[0], fields[1])

    def _lb_out(self, fields, h, flush=False):
        """The output bit from the column's word read and the h of the row below (``_hfill``
        while flushing the frame's last row)."""
        return self._vop(fields[0], fields[1], fields[2], h, flush=flush)

    #: Width of what the vertical stage computes per output (1: the output bit itself).
    _out_bits = 1

    def _output(self, m):
        """The output side: ``(out_ok, finish)`` as :func:`_skid_output`."""
        return _skid_output(m)

    def _frames(self, m, first, last):
        """Per-frame state: ``first`` / ``last`` are high on the clock a frame's first / last
        input is taken. Returns the extra condition for taking a frame's first input."""
        return 1

    @classmethod
    def _op(cls, *bits):
        raise NotImplementedError

    def elaborate(self, platform):
        m = Module()
        W, H = self._width, self._height
        HB = self._hbits
        fill = Const(self._fill, 1)
        hfill = Const(self._hfill, HB)
        i, o = self.i_stream, self.o_stream

        # Line buffer: lb[c] = (h(r-1, c), h(r-2, c), h(r-3, c)) in bits 0, 1, 2 for the row r of
        # the next h sample in column c. The read port is asynchronous and its address comes
        # straight from registers (the flush column while flushing, else the next h sample's
        # column), so the stall decision never reaches the memory's address: the memory maps
        # to LUT RAM (TRELLIS_DPR16X4, read combinational) and its data feeds only the output
        # and write-data logic. A read sees the memory before this clock's write, which is what
        # a column's read-modify-write (read h rows r-1..r-3, write r..r-2) needs; the flush
        # column is never the column written (the flush stays ahead of the next frame's row-0
        # writes), and no_rw_check spares synthesis any collision logic (see hdl/bank.py).
        LB = sum(self._lb_widths)
        m.submodules.lb = lb = Memory(shape=LB, depth=W, init=[], attrs={"no_rw_check": 1})
        wr = lb.write_port()
        rd = lb.read_port(domain="comb")
        # Rows wider than REGISTERED_FROM columns (the LUT RAM then spans more than 16
        # TRELLIS_DPR16X4 blocks, and its read multiplexer more levels) register the line
        # buffer's read address and write: the address is loaded with what ``Mux(fl, fc, hc)``
        # will be, and the write lands one clock late. No read needs it sooner: the next read
        # of a written column is the next row's, at least ``width`` >= 2 clocks on, and the
        # reads in between are of other columns (the next h sample's, or the flush column,
        # which stays ahead of the columns written). Same results at every width (the tests
        # run both forms); davis346's and then davis240's builds had their critical path
        # through this read -> new column -> write (docs/board.md), so every width of 2 or
        # more registers; the combinational form stays for REGISTERED_FROM above the width.
        registered = W > self.REGISTERED_FROM
        # ``w``: what the stage writes this clock (the port itself, or its register)
        if registered:
            w = Signal(data.StructLayout({"addr": range(W), "data": LB, "en": 1}), name="wq")
            m.d.sync += [wr.addr.eq(w.addr), wr.data.eq(w.data), wr.en.eq(w.en)]
        else:
            w = wr

        # Input position of the next input pixel.
        r_in = Signal(range(H))
        c_in = Signal(range(W))
        # sr[0] = in(r, c-1), sr[1] = in(r, c-2), sr[2] = in(r, c-3) (fill outside the row).
        sr = Signal(3, init=0b111 if self._fill else 0)
        # Position of the next h sample; eof_h: the frame's last h, h(H-1, W-1), is pending.
        hr = Signal(range(H))
        hc = Signal(range(W))
        eof_h = Signal()
        # Flush of the last output row of the previous frame: active, and its column.
        fl = Signal()
        fc = Signal(range(W))
        # Position flags and successors kept in registers (updated with their counters), so
        # that no compare or carry chain lies on the path from the stall decision to the line
        # buffer's read address (a LUT RAM whose read is combinational up to its data
        # register): in_first = (r_in, c_in) == (0, 0), c_last = c_in == W-1, r_last =
        # r_in == H-1, hr0 = hr == 0, hc_last = hc == W-1, hc_p1 / fc_p1 = the column after
        # hc / fc (0 after W-1), fc_last = fc == W-1.
        in_first = Signal(init=1)
        c_last = Signal()
        r_last = Signal()
        hr0 = Signal(init=1)
        hc_last = Signal()
        hc_p1 = Signal(range(W), init=1)
        fc_last = Signal()
        fc_p1 = Signal(range(W), init=1)

        # Output: the register ``o`` plus a skid register (_skid_output). The block advances
        # while the skid register is empty, so neither ``i_stream.ready`` nor the line buffer's
        # read address depends combinationally on ``o_stream.ready``.
        out_ok, finish = self._output(m)

        # --- horizontal stage -----------------------------------------------------------
        # An input's own h emission: none for (0, 0); h(r-1, W-1) for column 0; else h(r, c-1).
        in_emits = ~in_first
        in_h = Mux(c_in == 0, self._hop(sr[0], sr[1], sr[2], fill),
                   self._hop(sr[0], sr[1], sr[2], i.payload))
        # Guard: while the flush runs only row-0 h samples (no vertical output) may be made.
        # With width, height >= 2 the flush (width clocks) always ends before row 1 needs it,
        # so this never stalls; it keeps the one-output-a-clock invariant explicit.
        guard = fl & ~hr0
        take = Signal()
        in_last = r_last & c_last
        first_ok = self._frames(m, take & in_first, take & in_last)
        m.d.comb += [
            i.ready.eq(out_ok & ~guard & (~in_first | first_ok)),
            take.eq(i.valid & i.ready),
        ]
        # eof_h pending: its h is emitted this active cycle, and any input taken now is (0, 0)
        # of the next frame, which emits no h of its own.
        h_emit = Signal()
        h_val = Signal(HB)
        m.d.comb += [
            h_emit.eq(out_ok & (eof_h | take & in_emits)),
            h_val.eq(Mux(eof_h, self._hop(sr[0], sr[1], sr[2], fill), in_h)),
        ]

        with m.If(take):
            with m.If(c_in == 0):
                m.d.sync += sr.eq(Cat(i.payload, fill, fill))
            with m.Else():
                m.d.sync += sr.eq(Cat(i.payload, sr[0], sr[1]))
            with m.If(c_last):
                m.d.sync += [c_in.eq(0), c_last.eq(0), in_first.eq(r_last)]
                m.d.sync += [r_in.eq(Mux(r_last, 0, r_in + 1)),
                             r_last.eq(Mux(r_last, 0, r_in + 1) == H - 1)]
            with m.Else():
                m.d.sync += [c_in.eq(c_in + 1), c_last.eq(c_in + 1 == W - 1), in_first.eq(0)]

        eof_next = Signal()
        m.d.comb += eof_next.eq(Mux(out_ok & eof_h, 0, eof_h) | take & in_last)
        m.d.sync += eof_h.eq(eof_next)

        # --- vertical stage -------------------------------------------------------------
        words = self._lb_fields(rd.data)
        hc_next = Signal.like(hc)
        hr_next = Signal.like(hr)
        fl_next = Signal()
        fc_next = Signal.like(fc)
        m.d.comb += [hc_next.eq(hc), hr_next.eq(hr), fl_next.eq(fl), fc_next.eq(fc)]

        v_emit = Signal()
        v_val = Signal(self._out_bits)
        with m.If(h_emit):
            m.d.comb += hc_next.eq(hc_p1)
            with m.If(hc_last):
                m.d.comb += hr_next.eq(Mux(hr == H - 1, 0, hr + 1))
            m.d.comb += [w.addr.eq(hc), w.en.eq(1)]
            with m.If(hr0):
                m.d.comb += w.data.eq(self._lb_first(h_val))
            with m.Else():
                m.d.comb += [
                    w.data.eq(self._lb_next(words, h_val)),
                    v_emit.eq(1),
                    v_val.eq(self._lb_out(words, h_val)),
                ]
            with m.If(eof_h):
                m.d.comb += [fl_next.eq(1), fc_next.eq(0)]
        with m.If(out_ok & fl):
            m.d.comb += [
                v_emit.eq(1),
                v_val.eq(self._lb_out(words, hfill, flush=True)),
            ]
            m.d.comb += fc_next.eq(fc_p1)
            with m.If(fc_last):
                m.d.comb += fl_next.eq(0)
        m.d.sync += [hc.eq(hc_next), hr.eq(hr_next), fl.eq(fl_next), fc.eq(fc_next)]
        m.d.sync += [
            hr0.eq(hr_next == 0),
            hc_last.eq(hc_next == W - 1),
            hc_p1.eq(Mux(hc_next == W - 1, 0, hc_next + 1)),
            fc_last.eq(fc_next == W - 1),
            fc_p1.eq(Mux(fc_next == W - 1, 0, fc_next + 1)),
        ]
        if registered:
            rd_addr = Signal(range(W), name="rd_addr")
            m.d.sync += rd_addr.eq(Mux(fl_next, fc_next, hc_next))
            m.d.comb += rd.addr.eq(rd_addr)
        else:
            m.d.comb += rd.addr.eq(Mux(fl, fc, hc))

        # --- output register and skid register (v_emit only while the skid one is empty) ---
        finish(o, v_emit, v_val)
        return m


class Support3x3(_MaskStage):
    """Raster-causal support filter: output ``(r, c)`` is input ``(r, c)`` and-ed with "at least
    ``k`` of ``(r, c-1)``, ``(r-1, c-1)``, ``(r-1, c)``, ``(r-1, c+1)`` are set" (outside the
    frame counting as clear). Golden twin: :func:`evcollide.golden.morphology.support3x3`.

    Parameters: ``width``, ``height`` (ints >= 2), ``k`` (1..4, fixed at elaboration). Members
    and stream contract as :class:`Erode4x4` (whole frames, raster order, one bit a transfer).

    Structure: a line buffer of the row above (``width`` bits, LUT RAM, read asynchronously
    one column ahead: input ``(r, c)`` reads ``(r-1, c+1)`` while it writes its own bit at
    column ``c``, a column the read never needs again), the two bits of the row above read
    before it (``(r-1, c)``, ``(r-1, c-1)``) and the input before it ``(r, c-1)`` in
    registers. Every neighbour has arrived when the pixel does, so each input makes its
    output at once: one clock of latency, no row, no flush.

    Timing: one pixel a clock; ``i_stream.ready`` is a flip-flop (the output register and skid
    register of the 4x4 stages); output ``(r, c)`` one clock after input ``(r, c)``;
    backpressure freezes the block one clock later; reset discards a partial frame.
    """

    def __init__(self, width: int, height: int, k: int):
        self._k = check_int(self, "k", k, 1, 4)
        super().__init__(width, height)

    @property
    def k(self) -> int:
        return self._k

    def elaborate(self, platform):
        m = Module()
        W, H, K = self._width, self._height, self._k
        i, o = self.i_stream, self.o_stream

        # lb[x] = in(r-1, x) for x >= c, in(r, x) for x < c (written as the row goes).
        m.submodules.lb = lb = Memory(shape=1, depth=W, init=[], attrs={"no_rw_check": 1})
        wr = lb.write_port()
        rd = lb.read_port(domain="comb")

        # Position of the next input: column c, the column after it (0 after W - 1: the last
        # input of a row reads lb[0] = in(r, 0), the north of the next row's first input),
        # and flags kept with them; the row only as "row 0" and "last row".
        c = Signal(range(W))
        c_ahead = Signal(range(W), init=1)
        c0 = Signal(init=1)
        c_last = Signal()
        row = Signal(range(H))
        r0 = Signal(init=1)
        r_last = Signal(init=H == 1)
        # in(r-1, c) and in(r-1, c-1) (read one and two inputs ago), in(r, c-1).
        n_c = Signal()
        n_cm1 = Signal()
        w_c = Signal()

        out_ok, finish = _skid_output(m)
        take = Signal()
        m.d.comb += [
            i.ready.eq(out_ok),
            take.eq(i.valid & i.ready),
            rd.addr.eq(c_ahead),
        ]
        west = Mux(c0, 0, w_c)
        north_west = Mux(r0 | c0, 0, n_cm1)
        north = Mux(r0, 0, n_c)
        north_east = Mux(r0 | c_last, 0, rd.data)
        total = sum((b.as_unsigned() for b in (west, north_west, north, north_east)),
                    Const(0, 3))
        v_val = Signal()
        m.d.comb += v_val.eq(i.payload & (total >= K))
        with m.If(take):
            m.d.comb += [wr.addr.eq(c), wr.data.eq(i.payload), wr.en.eq(1)]
            m.d.sync += [
                w_c.eq(i.payload), n_cm1.eq(n_c), n_c.eq(rd.data),
                c.eq(c_ahead), c_ahead.eq(Mux(c_ahead == W - 1, 0, c_ahead + 1)),
                c0.eq(c_last), c_last.eq(c_ahead == W - 1),
            ]
            with m.If(c_last):
                m.d.sync += [row.eq(Mux(r_last, 0, row + 1)), r0.eq(r_last),
                             r_last.eq(Mux(r_last, 0, row + 1) == H - 1)]

        finish(o, take, v_val)
        return m


class Erode4x4(_Morph4x4):
    """4x4 erosion (AND over rows r-2..r+1, columns c-2..c+1; outside the frame counts as 1).

    Parameters: ``width``, ``height`` (ints >= 2): the frame. Members: ``i_stream``
    (``In(stream.Signature(1))``) and ``o_stream`` (``Out(stream.Signature(1))``), whole frames
    in raster order. See the module docstring for timing. Golden twin:
    :func:`evcollide.golden.morphology.erode4x4`.
    """

    _fill = 1

    @classmethod
    def _op(cls, *bits):
        acc = bits[0]
        for b in bits[1:]:
            acc = acc & b
        return acc


class Dilate4x4(_Morph4x4):
    """4x4 dilation (OR over rows r-2..r+1, columns c-2..c+1; outside the frame counts as 0).

    Same interface and timing as :class:`Erode4x4`. Golden twin:
    :func:`evcollide.golden.morphology.dilate4x4`.
    """

    _fill = 0

    @classmethod
    def _op(cls, *bits):
        acc = bits[0]
        for b in bits[1:]:
            acc = acc | b
        return acc


class RankErode4x4(_Morph4x4):
    """"k of 16" 4x4 erosion: output ``(r, c)`` is set iff at least ``k`` of input rows
    ``r-2 .. r+1``, columns ``c-2 .. c+1`` are set, outside the frame counting as clear. Golden
    twin: :func:`evcollide.golden.morphology.rank_erode4x4` (``k`` < 16; ``k = 16`` is
    :class:`Erode4x4`, whose border counts as set, as OpenCV's).

    Parameters: ``width``, ``height`` (ints >= 2), ``k`` (1..15, fixed at elaboration; or
    None: each frame's rank arrives on ``i_k``, a stream of 4-bit ranks in 1..15, one per frame
    in frame order, taken with the frame's first pixel, which waits for it). Same interface and
    timing as :class:`Erode4x4`: the same separable structure, with ``h`` the count of the
    row's four bits (3 bits, 0..4) instead of their AND; the line buffer holds, per column,
    the prefix sums of the three counts above (3 + 4 + 4 bits), and the output is the last
    prefix sum plus the row's own count compared with ``k``. With
    ``i_k`` the frame's rank is kept in a register from its first pixel, and copied at its last
    pixel for the flush of its last row, which runs while the next frame's first row (and
    rank) come in. Timing as :class:`Erode4x4` but two clocks more latency: the output is
    decided a clock after the line buffer's read and leaves through a small FIFO.
    """

    _fill = 0
    _hbits = 3

    def __init__(self, width: int, height: int, k: int | None):
        self._k = None if k is None else check_int(self, "k", k, 1, 15)
        super().__init__(width, height,
                         None if k is not None else {"i_k": In(stream.Signature(4))})

    @property
    def k(self) -> int | None:
        return self._k

    def _hop(self, *bits):
        return sum((Value.cast(b).as_unsigned() for b in bits), Const(0, 3))

    def _frames(self, m, first, last):
        if self._k is not None:
            return 1
        self._k_cur = Signal(4, name="k_cur")
        self._k_flush = Signal(4, name="k_flush")
        m.d.comb += self.i_k.ready.eq(first)
        with m.If(first):
            m.d.sync += self._k_cur.eq(self.i_k.payload)
        with m.If(last):
            m.d.sync += self._k_flush.eq(self._k_cur)
        return self.i_k.valid

    # The line buffer keeps, per column, the prefix sums of the h samples above: s1 = h(r-1),
    # s2 = h(r-1) + h(r-2), s3 = h(r-1) + h(r-2) + h(r-3) (3, 4 and 4 bits), so the output
    # after the LUT RAM's read is a compare (s3 >= k - h(r)), not three adds: the
    # read-to-output path was the critical path of the first modes builds (66, 92.7 MHz).
    @property
    def _lb_widths(self) -> tuple[int, int, int]:
        return (3, 4, 4)

    def _lb_first(self, h):
        h = Value.cast(h).as_unsigned()
        z = Cat(h, Const(0, 1))            # h zero-extended to 4 bits (rows above: 0)
        return Cat(h, z, z)

    def _lb_next(self, fields, h):
        s1, s2, _ = fields
        h = Value.cast(h).as_unsigned()
        return Cat(h, (h + s1)[:4], (h + s2)[:4])

    # The output is decided one clock after the read: the vertical stage registers the
    # compare's operands (s3 and max(k - h, 0)), and the decided bit goes through a 4-entry
    # FIFO, which the stage feeds only while the FIFO and the pipe register hold at most three
    # (nothing is lost, and ``i.ready`` depends on registers only). Two clocks more latency
    # than Erode4x4; the read -> compare path was the modes builds' critical path (66-93 MHz).
    _out_bits = 8

    def _lb_out(self, fields, h, flush=False):
        # s3 + h >= k as s3 >= max(k - h, 0), both 4 bits
        k = self._k if self._k is not None else (self._k_flush if flush else self._k_cur)
        h = Value.cast(h).as_unsigned()
        return Cat(fields[2], Mux(h >= k, 0, (k - h)[:4]))

    def _output(self, m):
        from .streams import StreamFIFO
        m.submodules.outq = q = StreamFIFO(1, 4)
        pv = Signal(name="pipe_valid")
        pval = Signal(self._out_bits, name="pipe_val")
        out_ok = Signal()
        m.d.comb += out_ok.eq(q.level + pv <= 3)

        def finish(o, emit, val):
            m.d.sync += [pv.eq(emit), pval.eq(val)]
            m.d.comb += [q.i_stream.valid.eq(pv),
                         q.i_stream.payload.eq(pval[:4] >= pval[4:8])]
            wiring.connect(m, q.o_stream, wiring.flipped(o))
        return out_ok, finish


class MorphologyChain(wiring.Component):
    """The stages of ``config.mask_stages`` in order: Support3x3 when ``config.support`` > 0,
    then the 4x4 stages of ``config.morphology`` (the opening's erosion a RankErode4x4 when
    ``config.erode_rank`` < 16; ``open``: Erode4x4, Dilate4x4;
    ``close_open``: Dilate4x4, Erode4x4, Erode4x4, Dilate4x4; ``none``: none; no stage at all:
    a wire), chosen at elaboration time (golden twin: the ``GoldenPipeline.morphology``
    stages).

    Members: ``i_stream`` / ``o_stream`` (``stream.Signature(1)``, whole frames of
    ``acc_width x acc_height`` in raster order); with ``config.per_window_rank`` also
    ``i_rank`` (each frame's opening erosion rank, in frame order: the RankErode4x4's
    ``i_k``). Throughput one pixel a clock; latency the sum of the stages' (one row and two
    clocks each).
    """

    def __init__(self, config):
        from evcollide.golden.config import PipelineConfig
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"MorphologyChain config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._stages = config.mask_stages
        super().__init__({
            "i_stream": In(stream.Signature(1)),
            "o_stream": Out(stream.Signature(1)),
            **({"i_rank": In(stream.Signature(4))} if config.per_window_rank else {}),
        })

    @property
    def stages(self) -> tuple:
        return self._stages

    def elaborate(self, platform):
        m = Module()
        cfg = self._config
        src = wiring.flipped(self.i_stream)
        last_erode = max(n for n, s in enumerate(self._stages) if s == "erode") \
            if "erode" in self._stages else -1
        for n, (kind, rank) in enumerate(zip(self._stages, cfg.stage_ranks)):
            if kind == "support":
                block = Support3x3(cfg.acc_width, cfg.acc_height, cfg.support)
            elif kind == "erode" and cfg.per_window_rank and n == last_erode:
                block = RankErode4x4(cfg.acc_width, cfg.acc_height, None)
                wiring.connect(m, wiring.flipped(self.i_rank), block.i_k)
            elif kind == "erode" and rank < 16:
                block = RankErode4x4(cfg.acc_width, cfg.acc_height, rank)
            else:
                block = (Erode4x4 if kind == "erode" else Dilate4x4)(cfg.acc_width,
                                                                      cfg.acc_height)
            m.submodules[f"{kind}{n}"] = block
            wiring.connect(m, src, block.i_stream)
            src = block.o_stream
        wiring.connect(m, src, wiring.flipped(self.o_stream))
        return m
