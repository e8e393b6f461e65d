"""Bank: one accumulator bank of ``pixels`` cells, split into EBR-sized blocks, registered reads.

A cell is ``Layouts.cell`` (count in the low ``C`` bits, tsum above), ``C + (C + T)`` bits. The
word is split into *lanes* of ``(block_depth, bits)`` (``PipelineConfig.memory()['ebr_lanes']``
by default: 18 bits in 1024-deep blocks for C = 4, T = 10; 18 + 2 bits in 1024- and 8192-deep
blocks for the binned 20-bit cell), so that each block is one ECP5 DP16KD in the named mode. A
lane holds bits ``[lo, lo + bits)`` of every cell; block ``b`` of a lane holds addresses
``b * depth .. (b + 1) * depth - 1`` (the last block is shorter).

Read timing (latency :data:`BANK_LATENCY` = 4, free-running, one read a clock): the address
presented during clock ``t`` is captured by every block's synchronous read port; the blocks'
outputs are registered (``t + 1``: a register next to the EBR), then multiplexed by a
registered tree selected by the delayed block index: ``t + 2`` one register per group of
:data:`GROUP` neighbouring blocks (their 8:1 multiplexer), ``t + 3`` the lane's register (the
groups' multiplexer); ``rd_data`` during ``t + 4`` is the cell as it was before the writes
presented during ``t`` (given no write of the same address in that clock, see below). This is
DESIGN.md's registered-output, registered-mux structure. Its first place-and-route with one
register behind each EBR and one flat multiplexer (nextpnr, LFE5U-85F) was limited at 92-95
MHz by the EBR's 5.8 ns clock-to-output followed by the route to that register; a second
register per block then fixed that, but left every block's 18 wires converging on one
88-input multiplexer per lane in davis346 (191 of 208 EBR): that build did not finish routing.
The tree sends 18 wires a group instead, and holds 1/8 of the registers.

Write (latency :data:`BANK_WRITE_LATENCY` = 1, one write a clock): ``wr_addr``, ``wr_data`` and
``wr_en`` presented during clock ``t`` are registered (the enable already decoded per block, one
flip-flop each, so no logic lies between a register and an EBR's write pins) and written at the
end of clock ``t + 1``: a read presented during ``t + 2`` or later sees it. The first
place-and-route without this register was limited at 91 MHz by the write-enable path (state and
block decode, then 5.5 ns of routing to the farthest EBR).

Collisions. A read and a write of the same address in the same clock are *not* used by the
pipeline: the Accumulator forwards the result of the write in flight to the read's event, the
Scanner clears an address one clock after it read it, the line buffers never read the column
they write. The memories therefore carry Yosys's ``no_rw_check`` attribute, which lets
synthesis map a block to one DP16KD without the read-after-write emulation (a write-data
register and a multiplexer after the EBR output) that it otherwise adds to give the
read-before-write result Amaranth's semantics promise: measured on davis240's accumulator,
that multiplexer sat on the critical path (EBR clock-to-output 5.8 ns, then routing, then the
LUT). ``poison_collisions=True`` (simulation only) makes the data of a colliding read all ones,
so the tests prove the results never depend on it.

Primitive (``primitive``). ``"memory"`` (default, portable, simulates): ``lib.memory.Memory``
blocks, which Yosys maps to DP16KD with ``REGMODE = NOREG`` (its ECP5 memory mapping cannot
absorb the first register into the block's output register), so every block's 5.8 ns
clock-to-output plus the route to its first register must fit in a clock: 86-101 MHz by
placement seed. ``"dp16kd"`` (the ULX3S top): each block is an ``Instance("DP16KD")`` with
``REGMODE_B = "OUTREG"``, the first register being the block's own output register (same
latency, same results; clock-to-output about 1 ns): the davis240 accumulator placed and routed
alone reaches 124 MHz. Port A writes, port B reads; the mode follows the block depth (1024 x 18,
2048 x 9, 4096 x 4, 8192 x 2, 16384 x 1). Tests simulate it with a behavioural model of the
primitive (tests/test_hdl_accumulator.py).
"""

from __future__ import annotations

from amaranth.hdl import Cat, ClockSignal, Const, Instance, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .checks import check_int, reject

__all__ = ["BANK_LATENCY", "BANK_WRITE_LATENCY", "PRIMITIVES", "Bank"]

BANK_LATENCY = 4
BANK_WRITE_LATENCY = 1
#: Blocks per first-level group of the registered read multiplexer (a power of two).
GROUP = 8
GROUP_BITS = GROUP.bit_length() - 1
#: Memory implementations: ``"memory"`` (``lib.memory.Memory``, portable, simulates) and
#: ``"dp16kd"`` (an ECP5 ``DP16KD`` instance per block with its output register in use).
PRIMITIVES = ("memory", "dp16kd")

# DP16KD data width by block depth (the 16 kbit block's modes) and the address shift: in the
# x18 mode the address sits on AD[13:4] (AD[1:0] are the write port's byte enables), x9 on
# AD[13:3], x4 on AD[13:2], x2 on AD[13:1], x1 on AD[13:0].
_DP16KD_MODE = {1024: (18, 4), 2048: (9, 3), 4096: (4, 2), 8192: (2, 1), 16384: (1, 0)}


def _mux_tree(values, sel):
    """``values[sel]`` as a balanced tree of 2:1 multiplexers on the bits of ``sel`` (the
    largest power of two below the length on one side), so its depth is ``ceil(log2(n))``
    levels whatever the synthesis makes of a ``Switch`` (a flat 43-way ``Switch`` became a
    chain of seven LUTs, the critical path of a davis240 build). An index beyond the values
    gives one of them (the callers never present one)."""
    n = len(values)
    if n == 1:
        return values[0]
    top = (n - 1).bit_length() - 1
    half = 1 << top
    return Mux(sel[top], _mux_tree(values[half:], sel), _mux_tree(values[:half], sel))


def _dp16kd(m, name, depth, bits, rd_addr, wr_addr, wr_data, wr_en, rd_q):
    """One memory block of ``depth`` x ``bits`` as DP16KD primitives side by side (one unless
    ``bits`` exceeds the mode's width): port A writes, port B reads with ``REGMODE_B =
    "OUTREG"``, so ``rd_q`` is the data of the address presented two clocks earlier (the
    synchronous read and the block's own output register: the same timing as a ``Memory``
    read port followed by one register, without the 5.8 ns clock-to-output of the
    unregistered mode)."""
    width = _DP16KD_MODE[max(1024, depth)][0]
    if bits > width:
        for n, lo in enumerate(range(0, bits, width)):
            hi = min(bits, lo + width)
            _dp16kd(m, f"{name}_{n}", depth, hi - lo, rd_addr, wr_addr, wr_data[lo:hi], wr_en,
                    rd_q[lo:hi])
        return
    width, shift = _DP16KD_MODE[max(1024, depth)]
    wa = Signal(14 - shift, name=f"{name}_wa")
    ra = Signal(14 - shift, name=f"{name}_ra")
    m.d.comb += [wa.eq(wr_addr), ra.eq(rd_addr)]
    # x18: AD[1:0] are the byte enables (both bytes written), AD[3:2] unused.
    low = Const(0b11, shift) if shift == 4 else Const(0, shift)
    ada = Cat(low, wa)
    adb = Cat(Const(0, shift), ra)
    di = Cat(wr_data, Const(0, 18 - bits))
    do = Signal(18, name=f"{name}_do")
    ports = {}
    for k in range(14):
        ports[f"i_ADA{k}"] = ada[k]
        ports[f"i_ADB{k}"] = adb[k]
    for k in range(18):
        ports[f"i_DIA{k}"] = di[k]
        ports[f"i_DIB{k}"] = 0
        ports[f"o_DOB{k}"] = do[k]
    for k in range(3):
        ports[f"i_CSA{k}"] = 0
        ports[f"i_CSB{k}"] = 0
    m.submodules[name] = Instance(
        "DP16KD",
        p_DATA_WIDTH_A=width, p_DATA_WIDTH_B=width, p_REGMODE_A="NOREG",
        p_REGMODE_B="OUTREG", p_RESETMODE="SYNC", p_ASYNC_RESET_RELEASE="SYNC",
        p_CSDECODE_A="0b000", p_CSDECODE_B="0b000", p_WRITEMODE_A="NORMAL",
        p_WRITEMODE_B="NORMAL", p_GSR="DISABLED",
        i_CLKA=ClockSignal(), i_CEA=1, i_OCEA=1, i_WEA=wr_en, i_RSTA=0,
        i_CLKB=ClockSignal(), i_CEB=1, i_OCEB=1, i_WEB=0, i_RSTB=0,
        **ports)
    m.d.comb += rd_q.eq(do[:bits])


class Bank(wiring.Component):
    """One bank (see the module docstring).

    Parameters: ``pixels`` (cells), ``cell_bits`` (word width), ``lanes`` (sequence of
    ``(block_depth, bits)``, depths powers of two; the cell's bits fill the lanes in order, so
    the widths must add up to at least ``cell_bits``; :attr:`lanes` gives the placed widths).
    ``poison_collisions`` (simulation only): a read in the same clock as a write of its address
    returns all ones. Members: ``rd_addr`` (In), ``rd_data`` (Out, :data:`BANK_LATENCY` clocks
    later), ``wr_addr``, ``wr_data``, ``wr_en`` (In).
    """

    def __init__(self, pixels: int, cell_bits: int, lanes, poison_collisions: bool = False,
                 primitive: str = "memory"):
        if primitive not in PRIMITIVES:
            raise reject(self, ValueError(f"Bank primitive must be one of "
                                          f"{', '.join(PRIMITIVES)}, not {primitive!r}"))
        self._primitive = primitive
        self._pixels = check_int(self, "pixels", pixels, 1)
        self._cell_bits = check_int(self, "cell_bits", cell_bits, 1)
        try:
            lanes = tuple((int(d), int(b)) for d, b in lanes)
        except (TypeError, ValueError):
            raise reject(self, TypeError(f"Bank lanes must be (depth, bits) pairs, "
                                         f"not {lanes!r}")) from None
        if not lanes or any(d < 1 or d & (d - 1) or b < 1 for d, b in lanes):
            raise reject(self, ValueError(f"Bank lanes must be (power-of-two depth, bits >= 1) "
                                          f"pairs, not {lanes!r}"))
        if sum(b for _, b in lanes) < cell_bits:
            raise reject(self, ValueError(f"Bank lane bits must add up to at least cell_bits = "
                                          f"{cell_bits}, not {sum(b for _, b in lanes)}"))
        # A lane's width is its capacity (an EBR mode's word); the cell's bits fill the lanes
        # in order, so the last lane used may be narrower than its mode.
        placed, left = [], cell_bits
        for d, b in lanes:
            if left:
                placed.append((d, min(b, left)))
                left -= min(b, left)
        self._lanes = tuple(placed)
        if primitive == "dp16kd" and any(d > 16384 for d, _ in placed):
            raise reject(self, ValueError(f"Bank lanes of DP16KD blocks must be at most 16384 "
                                          f"deep, not {lanes!r}"))
        self._poison = bool(poison_collisions)
        addr_bits = max(1, (pixels - 1).bit_length())
        super().__init__({
            "rd_addr": In(addr_bits),
            "rd_data": Out(cell_bits),
            "wr_addr": In(addr_bits),
            "wr_data": In(cell_bits),
            "wr_en": In(1),
        })

    @property
    def lanes(self) -> tuple:
        return self._lanes

    def blocks(self) -> list[tuple[int, int, int]]:
        """``(lane, block, depth)`` of every memory block."""
        out = []
        for li, (depth, _) in enumerate(self._lanes):
            n = -(-self._pixels // depth)
            for b in range(n):
                out.append((li, b, min(depth, self._pixels - b * depth)))
        return out

    def elaborate(self, platform):
        m = Module()
        wa = Signal.like(self.wr_addr, name="wa_r", reset_less=True)
        wd = Signal.like(self.wr_data, name="wd_r", reset_less=True)
        we_any = Signal(name="we_r")
        m.d.sync += [wa.eq(self.wr_addr), wd.eq(self.wr_data), we_any.eq(self.wr_en)]
        lane_out = []
        lo = 0
        for li, (depth, bits) in enumerate(self._lanes):
            shift = depth.bit_length() - 1
            n_blocks = -(-self._pixels // depth)
            sel_bits = max(1, (n_blocks - 1).bit_length())
            sel1 = Signal(sel_bits, name=f"l{li}_sel1", reset_less=True)
            sel2 = Signal(sel_bits, name=f"l{li}_sel2", reset_less=True)
            sel3 = Signal(sel_bits, name=f"l{li}_sel3", reset_less=True)
            m.d.sync += [sel1.eq(self.rd_addr >> shift), sel2.eq(sel1), sel3.eq(sel2)]
            q1s = []
            for b in range(n_blocks):
                bd = min(depth, self._pixels - b * depth)
                we = Signal(name=f"l{li}_b{b}_we")
                m.d.sync += we.eq(self.wr_en & ((self.wr_addr >> shift) == b))
                # A reset-less register behind each EBR (the EBR's clock-to-output alone is
                # 5.8 ns on ECP5 without its output register), so neither the route nor the
                # multiplexer below shares a clock with that delay. With the DP16KD
                # primitive it is the block's own output register.
                q1 = Signal(bits, name=f"l{li}_b{b}_q1", reset_less=True)
                if self._primitive == "dp16kd":
                    _dp16kd(m, f"l{li}_b{b}", depth, bits,
                            self.rd_addr[:shift] if shift else Const(0, 1),
                            wa[:shift] if shift else Const(0, 1), wd[lo:lo + bits], we, q1)
                else:
                    mem = Memory(shape=bits, depth=bd, init=[], attrs={"no_rw_check": 1})
                    m.submodules[f"l{li}_b{b}"] = mem
                    rd = mem.read_port()
                    wr = mem.write_port()
                    m.d.comb += [
                        rd.addr.eq(self.rd_addr[:shift] if shift else 0),
                        wr.addr.eq(wa[:shift] if shift else 0),
                        wr.data.eq(wd[lo:lo + bits]),
                        wr.en.eq(we),
                    ]
                    m.d.sync += q1.eq(rd.data)
                q1s.append(q1)
            # The block multiplexer as a registered tree: groups of GROUP neighbouring blocks
            # are multiplexed into one register each (the second register of the read path),
            # then the groups into the lane's output register.
            groups = []
            for g in range(0, n_blocks, GROUP):
                q2 = Signal(bits, name=f"l{li}_g{g // GROUP}_q2", reset_less=True)
                m.d.sync += q2.eq(_mux_tree(q1s[g:g + GROUP], sel2[:GROUP_BITS]))
                groups.append(q2)
            q = Signal(bits, name=f"l{li}_q", reset_less=True)
            m.d.sync += q.eq(_mux_tree(groups, sel3[GROUP_BITS:]))
            lane_out.append(q)
            lo += bits
        if self._poison:
            hit = Signal(BANK_LATENCY)
            m.d.sync += hit.eq((hit << 1) | (we_any & (wa == self.rd_addr)))
            m.d.comb += self.rd_data.eq(Mux(hit[BANK_LATENCY - 1], (1 << self._cell_bits) - 1,
                                            Cat(*lane_out)))
        else:
            m.d.comb += self.rd_data.eq(Cat(*lane_out))
        return m


class DP16KDFIFO(wiring.Component):
    """A first-word-fall-through FIFO of ``width``-bit words on DP16KD blocks whose read
    side uses the block's output register (``REGMODE_B = "OUTREG"``, :func:`_dp16kd`), with
    the ports of ``amaranth.lib.fifo.SyncFIFOBuffered``: ``w_data``, ``w_en``, ``w_rdy``,
    ``r_data``, ``r_en``, ``r_rdy``, ``level``.

    Why: ``SyncFIFOBuffered`` maps to a DP16KD without its output register, whose 5.8 ns
    clock-to-output then feeds the consumer's logic (the host link's transmit FIFO -> the
    UART was the critical path of a davis240 and a davis346 build, docs/board.md). Here the
    block's data reaches only a small queue of :data:`QUEUE` words in flip-flops, which the
    consumer reads.

    Behaviour: a word written on clock ``n`` (``w_en & w_rdy``) can leave on clock ``n + 5``
    at the earliest (one clock to the block, two in its read, two through the queue, measured
    in tests/test_hdl_bank_fifo.py); one word a
    clock in and out; ``w_rdy`` while the block holds fewer than ``depth`` words not yet read
    out of it, so it holds up to ``depth + QUEUE`` words in all; ``level`` counts them all.
    Reads are issued while the queue plus the reads in flight leave room, so no read is lost.
    ``depth`` is a power of two, 2 .. 16384 (the blocks' address space)."""

    QUEUE = 6

    def __init__(self, width: int, depth: int):
        if not isinstance(width, int) or not 1 <= width <= 36:
            raise reject(self, ValueError(f"DP16KDFIFO width must be an int in 1..36, "
                                          f"not {width!r}"))
        if not isinstance(depth, int) or depth < 2 or depth > 16384 or depth & (depth - 1):
            raise reject(self, ValueError(f"DP16KDFIFO depth must be a power of two in "
                                          f"2..16384, not {depth!r}"))
        self._width, self._depth = width, depth
        super().__init__({
            "w_data": In(width), "w_en": In(1), "w_rdy": Out(1),
            "r_data": Out(width), "r_en": In(1), "r_rdy": Out(1),
            "level": Out(range(depth + self.QUEUE + 1)),
        })

    @property
    def depth(self) -> int:
        """Words the block holds; the FIFO holds up to ``depth + QUEUE``."""
        return self._depth

    def elaborate(self, platform):
        from .streams import StreamFIFO
        m = Module()
        D, Q = self._depth, self.QUEUE
        ab = (D - 1).bit_length()
        wp = Signal(ab)
        rp = Signal(ab)
        stored = Signal(range(D + 1))       # words in the block, not yet read out of it
        flight = Signal(2)                  # reads issued one and two clocks ago
        m.submodules.queue = q = StreamFIFO(self._width, Q)
        rd_q = Signal(self._width)
        # A read only of words written on an earlier clock (``stored`` counts them), while the
        # queue has room for it and the reads in flight.
        issue = (stored != 0) & (q.level + flight[0] + flight[1] < Q)
        # ``w_rdy`` = ``stored != D``, kept as a flip-flop: the compare on the counter would sit
        # between the counter and every write decision of the producer (a davis346 build's
        # critical path ran from ``stored`` through ``w_rdy`` into the link's serialiser and
        # back into ``stored``). Its next value is one of three compares of the counter,
        # chosen by the clock's net change (at most one word in and one out a clock).
        w_rdy = Signal(init=1)
        write = self.w_en & w_rdy
        grow = write & ~issue
        shrink = issue & ~write
        m.d.sync += w_rdy.eq(Mux(grow, stored < D - 1, Mux(shrink, 1, stored != D)))
        _dp16kd(m, "block", max(D, 1024), self._width, rp, wp,
                self.w_data, write, rd_q)
        m.d.comb += [
            self.w_rdy.eq(w_rdy),
            q.i_stream.valid.eq(flight[1]),
            q.i_stream.payload.eq(rd_q),
            self.r_data.eq(q.o_stream.payload),
            self.r_rdy.eq(q.o_stream.valid),
            q.o_stream.ready.eq(self.r_en),
            self.level.eq(stored + flight[0] + flight[1] + q.level),
        ]
        m.d.sync += [
            flight.eq(Cat(issue, flight[0])),
            stored.eq(stored + write - issue),
        ]
        with m.If(write):
            m.d.sync += wp.eq(wp + 1)
        with m.If(issue):
            m.d.sync += rp.eq(rp + 1)
        return m
