"""Stream plumbing: a typed-stream FIFO and small helpers used by the pipeline blocks.

* :class:`StreamFIFO`: ``lib.fifo.SyncFIFOBuffered`` wrapped as a ``wiring.Component`` with
  ``i_stream`` / ``o_stream`` members of one payload shape (as Glasgow's ``Queue``). Its output
  is registered (the buffered FIFO's read data comes from a register), so it also cuts the
  combinational ``ready`` path between the blocks it joins. ``storage="lutram"`` builds it
  from a ring read asynchronously, marked ``ram_style = "distributed"``, and one output
  register, so Yosys keeps it in LUT RAM whatever its depth.
* :class:`StreamRegister`: one register stage between two streams (the payload leaves a
  flip-flop; for a source whose data comes straight from an EBR's slow clock-to-output).
* :func:`sat_add`: a saturating counter update expression.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Shape, Signal, Value
from amaranth.lib import fifo, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .checks import check_int, reject

__all__ = ["StreamFIFO", "StreamRegister", "sat_add"]


def sat_add(counter: Signal, inc) -> Value:
    """``min(counter + inc, 2**width - 1)`` for an unsigned ``counter`` (``inc`` >= 0)."""
    width = len(counter)
    top = (1 << width) - 1
    s = counter + inc
    return Mux(s > top, top, s)[:width]


class StreamFIFO(wiring.Component):
    """A synchronous FIFO between two streams of payload ``shape`` (``depth`` >= 1 entries).

    - ``i_stream.ready`` = not full; ``o_stream.valid`` = not empty; transfers on both sides in
      one clock are allowed (one in, one out).
    - latency: a payload written on clock n can leave on clock n + 1 at the earliest
      (``SyncFIFOBuffered``'s output register).
    - ``level``: entries held (0 .. depth), for credit-based flow control upstream.
    - rate: one payload a clock needs ``depth`` >= 3; with 1 or 2 the FIFO is full while its
      output register holds a payload and takes one every two clocks
      (tests/test_hdl_streams.py).
    - ``storage``: ``"auto"`` (``SyncFIFOBuffered``: Yosys picks LUT RAM or an EBR by size) or
      ``"lutram"`` (``depth - 1`` entries read asynchronously, then the output register: LUT
      RAM at any depth, never an EBR, whose 5.8 ns clock-to-output would feed the consumer;
      the same interface, level, rate and latency).
    """

    STORAGES = ("auto", "lutram")

    def __init__(self, shape, depth: int, storage: str = "auto"):
        try:
            Shape.cast(shape)
        except TypeError:
            raise reject(self, TypeError(f"StreamFIFO shape must be shape-castable, "
                                         f"not {shape!r}")) from None
        self._shape = shape
        self._depth = check_int(self, "depth", depth, 1)
        if storage not in self.STORAGES:
            raise reject(self, ValueError(f"StreamFIFO storage must be one of "
                                          f"{', '.join(self.STORAGES)}, not {storage!r}"))
        if storage == "lutram" and self._depth < 2:
            raise reject(self, ValueError("StreamFIFO storage 'lutram' needs depth >= 2"))
        self._storage = storage
        super().__init__({
            "i_stream": In(stream.Signature(shape)),
            "o_stream": Out(stream.Signature(shape)),
            "level": Out(range(self._depth + 1)),
        })

    @property
    def depth(self) -> int:
        return self._depth

    def elaborate(self, platform):
        m = Module()
        width = Shape.cast(self._shape).width
        if self._storage == "lutram":
            return self._elaborate_lutram(m, width)
        m.submodules.fifo = q = fifo.SyncFIFOBuffered(width=width, depth=self._depth)
        m.d.comb += [
            q.w_data.eq(self.i_stream.payload),
            q.w_en.eq(self.i_stream.valid),
            self.i_stream.ready.eq(q.w_rdy),
            self.o_stream.payload.eq(q.r_data),
            self.o_stream.valid.eq(q.r_rdy),
            q.r_en.eq(self.o_stream.ready),
            self.level.eq(q.level),
        ]
        return m

    def _elaborate_lutram(self, m, width):
        # depth - 1 entries in a ring read asynchronously, then the output register. The
        # memory says ram_style "distributed": Yosys would otherwise absorb the output register
        # into the read port and, above about 48 entries, choose an EBR.
        n = self._depth - 1
        store = m.submodules.storage = Memory(shape=width, depth=n, init=[],
                                              attrs={"ram_style": "distributed"})
        wr = store.write_port()
        rd = store.read_port(domain="comb")
        produce = Signal(range(n))
        consume = Signal(range(n))
        held = Signal(range(n + 1))                 # entries in the ring
        i, o = self.i_stream, self.o_stream
        out_data = Signal(width)
        out_valid = Signal()
        put = i.valid & (held != n)
        get = (held != 0) & (~out_valid | o.ready)

        def step(ptr):
            return Mux(ptr == n - 1, 0, ptr + 1)

        m.d.comb += [
            i.ready.eq(held != n),
            wr.addr.eq(produce), wr.data.eq(i.payload), wr.en.eq(put),
            rd.addr.eq(consume),
            o.payload.eq(out_data), o.valid.eq(out_valid),
            self.level.eq(held + out_valid),
        ]
        with m.If(put):
            m.d.sync += produce.eq(step(produce))
        with m.If(get):
            m.d.sync += [consume.eq(step(consume)), out_data.eq(rd.data), out_valid.eq(1)]
        with m.Elif(o.ready):
            m.d.sync += out_valid.eq(0)
        m.d.sync += held.eq(held + put - get)
        return m


class StreamRegister(wiring.Component):
    """One register stage from ``i_stream`` to ``o_stream`` (payload ``shape``).

    ``o_stream.payload`` / ``valid`` are flip-flops; ``i_stream.ready = ~o_stream.valid |
    o_stream.ready`` (one gate). One payload a clock when the sink takes one a clock; latency
    one clock; backpressure holds the register, nothing is lost.
    """

    def __init__(self, shape):
        try:
            Shape.cast(shape)
        except TypeError:
            raise reject(self, TypeError(f"StreamRegister shape must be shape-castable, "
                                         f"not {shape!r}")) from None
        super().__init__({
            "i_stream": In(stream.Signature(shape)),
            "o_stream": Out(stream.Signature(shape)),
        })

    def elaborate(self, platform):
        m = Module()
        i, o = self.i_stream, self.o_stream
        m.d.comb += i.ready.eq(~o.valid | o.ready)
        with m.If(o.ready):
            m.d.sync += o.valid.eq(0)
        with m.If(i.valid & i.ready):
            m.d.sync += [o.valid.eq(1), o.payload.eq(i.payload)]
        return m
