"""Simulation helpers shared by the block tests and the throughput measurements.

Everything here drives ``amaranth.sim`` through async testbenches (``add_testbench``), one
coroutine per stream end, so that a producer, a consumer and a scoreboard never share state:

* :class:`Pacing`: a seeded random pattern of idle cycles (producers) or backpressure
  (consumers); ``Pacing.none()`` is full rate.
* :func:`stream_send`: a producer coroutine for one ``stream.Signature`` input: puts each payload
  on the stream, holds it until it transfers, inserts the pacing's idle cycles between transfers.
* :func:`stream_collect`: a consumer coroutine for one output: drives ``ready`` per the pacing and
  records every transferred payload (as ``lib.data.Const`` views for struct payloads, ints for
  plain ones) and the cycle it transferred on.
* :class:`MULT18X18DModel`: the behaviour of the ECP5 multiplier as :mod:`.dsp` instantiates
  it, to stand in for ``Instance("MULT18X18D", ...)`` (monkeypatch ``evcollide.hdl.dsp.Instance``).
* :func:`run_simulation`: builds the simulator with one clock, adds the testbenches and a
  watchdog (a hung design fails with :class:`SimulationTimeout` instead of hanging the suite),
  optionally writes waves when ``EVCOLLIDE_WAVES`` names a directory.

The stream rules these coroutines follow (and so check): a payload is taken on a clock edge where
``valid & ready``; the producer never waits for ``ready`` before raising ``valid``; payloads are
sampled at the edge (``ctx.tick().sample``), so a consumer sees exactly what transferred.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
from amaranth.hdl import Cat, Elaboratable, Module, Mux, Signal
from amaranth.lib import data
from amaranth.lib.memory import Memory
from amaranth.sim import Simulator

__all__ = ["Pacing", "SimulationTimeout", "Transfers", "stream_send", "stream_collect",
           "run_simulation", "MULT18X18DModel"]


class SimulationTimeout(AssertionError):
    """The watchdog fired: the design did not finish within the cycle budget."""


@dataclass
class Pacing:
    """Random pacing of one stream end.

    - ``p``: probability that a given cycle is idle (producer: ``valid`` low before the next
      payload) or stalled (consumer: ``ready`` low); 0 means full rate.
    - ``burst``: when a pause starts it lasts a uniform 1..``burst`` cycles (long bursts model a
      sink paused for whole rows).
    - ``seed``: the pattern is a pure function of the seed.
    """

    p: float = 0.0
    burst: int = 1
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        if not 0.0 <= float(self.p) < 1.0:
            raise ValueError(f"pacing probability must be in [0, 1), not {self.p!r}")
        if int(self.burst) < 1:
            raise ValueError(f"pacing burst must be >= 1, not {self.burst!r}")
        self._rng = np.random.default_rng(self.seed)

    @classmethod
    def none(cls) -> "Pacing":
        return cls(0.0)

    def pause(self) -> int:
        """Cycles to pause before the next beat (0 most of the time)."""
        if self.p == 0.0 or self._rng.random() >= self.p:
            return 0
        return int(self._rng.integers(1, int(self.burst) + 1))


@dataclass
class Transfers:
    """What a consumer saw: ``payloads[i]`` transferred on clock ``cycles[i]``."""

    payloads: list = field(default_factory=list)
    cycles: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.payloads)


async def _count_cycles(ctx, box):
    # Plain awaits, not ``async for``: a background coroutine still pending when the simulation
    # ends is closed by the garbage collector, which an async generator would complain about.
    while True:
        await ctx.tick()
        box[0] += 1


def _set_payload(ctx, stream, payload):
    # A raw integer for a struct payload sets its bits (host-side encoders work on integers).
    if isinstance(payload, (int, np.integer)) and isinstance(stream.payload, data.View):
        ctx.set(stream.payload.as_value(), int(payload))
    else:
        ctx.set(stream.payload, payload)


async def stream_send(ctx, stream, payloads, pacing: Pacing | None = None, cycles=None):
    """Send ``payloads`` (ints (raw bits), dicts or layout consts) over ``stream``, in order.

    ``valid`` is raised with each payload and held with it until a clock edge where ``ready`` is
    sampled high; between payloads the pacing inserts idle cycles with ``valid`` low. If
    ``cycles`` is a list, the transfer cycle (counted from the coroutine's start) is appended.
    """
    pacing = pacing or Pacing.none()
    n = 0
    for payload in payloads:
        idle = pacing.pause()
        if idle:
            ctx.set(stream.valid, 0)
            await ctx.tick().repeat(idle)
            n += idle
        _set_payload(ctx, stream, payload)
        ctx.set(stream.valid, 1)
        while True:
            _, _, ready = await ctx.tick().sample(stream.ready)
            n += 1
            if ready:
                break
        if cycles is not None:
            cycles.append(n)
    ctx.set(stream.valid, 0)


async def stream_collect(ctx, stream, count=None, until=None, pacing: Pacing | None = None,
                         out: Transfers | None = None) -> Transfers:
    """Collect transfers from ``stream`` until ``count`` payloads arrived or ``until(payload)``
    returns true for one (that payload is kept). ``ready`` follows the pacing: a stall holds
    ``ready`` low for the drawn number of cycles, otherwise it is high."""
    if count is None and until is None:
        raise ValueError("stream_collect needs count or until")
    pacing = pacing or Pacing.none()
    out = out if out is not None else Transfers()
    cycle = 0
    stall = 0
    while count is None or len(out) < count:
        if stall == 0:
            stall = -pacing.pause()  # negative: that many stalled cycles remain
        ready = stall == 0
        if stall < 0:
            stall += 1
        ctx.set(stream.ready, ready)
        _, _, valid, payload = await ctx.tick().sample(stream.valid, stream.payload)
        cycle += 1
        if valid and ready:
            out.payloads.append(payload)
            out.cycles.append(cycle)
            if until is not None and until(payload):
                break
    ctx.set(stream.ready, 0)
    return out


def run_simulation(dut, testbenches, *, max_cycles: int, name: str = "sim",
                   background=()) -> int:
    """Simulate ``dut`` with a 1 MHz ``sync`` clock until every testbench returned.

    ``testbenches``: async callables ``f(ctx)``; ``background``: async callables that may run
    forever (monitors). Raises :class:`SimulationTimeout` if they have not all finished after
    ``max_cycles`` clocks. Returns the number of clock cycles simulated. Waves (VCD) are written
    to ``$EVCOLLIDE_WAVES/<name>.vcd`` when that variable is set.
    """
    sim = Simulator(dut)
    sim.add_clock(1e-6)
    box = [0]

    async def watchdog(ctx):
        for _ in range(int(max_cycles)):
            await ctx.tick()
        raise SimulationTimeout(f"{name}: testbenches did not finish within {max_cycles} cycles")

    async def counter(ctx):
        await _count_cycles(ctx, box)

    sim.add_testbench(counter, background=True)
    sim.add_testbench(watchdog, background=True)
    for tb in background:
        sim.add_testbench(tb, background=True)
    for tb in testbenches:
        sim.add_testbench(tb)
    waves = os.environ.get("EVCOLLIDE_WAVES")
    if waves:
        os.makedirs(waves, exist_ok=True)
        with sim.write_vcd(os.path.join(waves, f"{name}.vcd")):
            sim.run()
    else:
        sim.run()
    return box[0]


class MULT18X18DModel(Elaboratable):
    """Behaviour of the ECP5 MULT18X18D as :mod:`evcollide.hdl.dsp` uses it (Lattice TN1267 /
    Yosys's ECP5 cells): A and B 18 bits, signed where SIGNEDA / SIGNEDB is high, P = A * B
    (36 bits), either through the output register (``REG_OUTPUT_CLK = "CLK0"``, enabled by CE0)
    or from the A and B input registers (``REG_INPUTA_CLK = REG_INPUTB_CLK = "CLK0"``, loaded
    where CE0 is high),
    clocked by ``sync``. Stands in for ``Instance("MULT18X18D", ...)`` so the design's wiring
    of the primitive (extension, signs, port order, enables) is simulated."""

    def __init__(self, kind, **kw):
        assert kind == "MULT18X18D", kind
        self.kw = kw

    def elaborate(self, platform):
        k = self.kw
        out_reg = k["p_REG_OUTPUT_CLK"] == "CLK0"
        in_reg = k["p_REG_INPUTA_CLK"] == "CLK0"
        assert out_reg != in_reg, "one register: A's input register or the output register"
        assert k["p_REG_PIPELINE_CLK"] == "NONE"
        assert k["p_REG_INPUTB_CLK"] == k["p_REG_INPUTA_CLK"], "A and B registered alike"
        assert "i_SRIA0" not in k, "SRIA/SRIB have no fabric route (leave them open)"
        assert k["i_RST0"] == 0
        m = Module()
        a = Cat(*(k[f"i_A{i}"] for i in range(18)))
        b = Cat(*(k[f"i_B{i}"] for i in range(18)))
        if in_reg:
            a_r, b_r = Signal(18), Signal(18)
            with m.If(k["i_CE0"]):
                m.d.sync += [a_r.eq(a), b_r.eq(b)]
            a, b = a_r, b_r
        a = Mux(k["i_SIGNEDA"], a.as_signed(), a.as_unsigned())
        b = Mux(k["i_SIGNEDB"], b.as_signed(), b.as_unsigned())
        p = Cat(*(k[f"o_P{i}"] for i in range(36)))
        if out_reg:
            with m.If(k["i_CE0"]):
                m.d.sync += p.eq(a.as_signed() * b.as_signed())
        else:
            m.d.comb += p.eq(a.as_signed() * b.as_signed())
        return m


class DP16KDModel(Elaboratable):
    """Behaviour of the ECP5 DP16KD as the board's banks use it (Lattice TN1264 / Yosys's
    ECP5 map): DATA_WIDTH 18, 9, 4, 2 or 1 with the address on AD[13:4], [13:3], [13:2],
    [13:1], [13:0]; in x18 mode AD[1:0] are port A's byte enables; port A writes on WEA & CEA,
    port B reads synchronously, REGMODE_B = OUTREG adds its output register. Stands in for
    ``Instance("DP16KD", ...)`` so the bank's wiring of the primitive is simulated."""

    def __init__(self, kind, **kw):
        assert kind == "DP16KD", kind
        self.kw = kw

    def elaborate(self, platform):
        k = self.kw
        m = Module()
        w = k["p_DATA_WIDTH_B"]
        assert k["p_DATA_WIDTH_A"] == w, "port widths differ"
        shift = {18: 4, 9: 3, 4: 2, 2: 1, 1: 0}[w]
        assert k["p_REGMODE_A"] == "NOREG" and k["p_REGMODE_B"] in ("NOREG", "OUTREG")
        mem = Memory(shape=w, depth=16384 >> shift, init=[])
        m.submodules.mem = mem
        we = k["i_WEA"] & k["i_CEA"]
        if w == 18:  # two 9-bit bytes, written where AD[1:0] enables them
            wp = mem.write_port(granularity=9)
            en = Cat(we & k["i_ADA0"], we & k["i_ADA1"])
        else:
            wp = mem.write_port()
            en = we
        rp = mem.read_port()
        m.d.comb += [
            wp.addr.eq(Cat(*(k[f"i_ADA{i}"] for i in range(shift, 14)))),
            wp.data.eq(Cat(*(k[f"i_DIA{i}"] for i in range(w)))),
            wp.en.eq(en),
            rp.addr.eq(Cat(*(k[f"i_ADB{i}"] for i in range(shift, 14)))),
        ]
        do = Cat(*(k[f"o_DOB{i}"] for i in range(w)))
        if k["p_REGMODE_B"] == "OUTREG":
            m.d.sync += do.eq(rp.data)
        else:
            m.d.comb += do.eq(rp.data)
        return m
