"""MeanUnit: the window's comparison constant ``K_fx``, one sequential division per window.

Golden twin: :class:`evcollide.golden.model.MeanUnit`:
``mean_fx = floor(S * 2**F / N)`` (0 when ``N == 0``) and
``K_fx = clamp(mean_fx + thr_fx, -1, 2**(T+F) - 1)``.

The division is a restoring long division producing the ``Q = T + F`` quotient bits, one a
clock, MSB first. Because ``S <= N * (2**T - 1)``, the dividend's top bits ``S >> T`` are
already below ``N``, so the remainder starts there and only the low ``Q`` dividend bits
(``(S mod 2**T) << F``) are shifted in: ``Q`` iterations, remainder ``n_bits + 1`` wide, one
``n_bits``-wide subtract a clock.

Per-window time test (``config.per_window_test``; golden :meth:`MeanUnit.time_test`): the
record also gets what the Scanner compares a pixel of ``c`` events with, so it selects among
ready values and multiplies only by ``count`` (no per-pixel threshold select before its
multipliers): ``k_lo_fx = clamp(mean_fx - thr_fx)`` (the low side's ``K`` of counts above
``FLOOR_COUNTS``), and for ``c = 1..FLOOR_COUNTS`` the products ``small_hi[c - 1] = c *
K_hi(c)`` and ``small_lo[c - 1] = c * K_lo(c)``, with ``thr_c = max(thr_fx, floor_table[c - 1])``
when the record's ``floor`` is set (else ``thr_fx``). A one-sided record (``two_sided`` 0) gets
``K_lo = -1`` everywhere, which no pixel passes (``tsum << F >= 0 > count * -1``). ``thr_c`` is
chosen as the record is taken, the ``K`` are clamped in the same clock as ``k_fx``, and the
products are shifts of those registers (``3 K`` an adder into the output): no clock more.
With the edge reference (``config.edge_ref``) the record also carries the ``thr_c``
themselves (``edge_thr``), from which the Scanner forms each strip pixel's own ``K'``.

Timing: ``i_stream`` is taken when the unit is idle; an empty window (``empty``, N = 0) skips the
division; the result (the input record with ``mean_fx`` and ``k_fx`` filled in) is held in the
``o_stream`` register until taken. Latency ``Q + 2`` clocks (``2`` when empty); the unit accepts
the next record only after its output has been taken, so with the Scanner taking a record at
the start of its scan, the division of window ``k + 1`` overlaps the scan of window ``k``.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, signed
from amaranth.lib import enum, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig
from evcollide.golden.params import FLOOR_COUNTS

from .checks import reject
from .layouts import layouts

__all__ = ["MeanUnit"]


class _MeanState(enum.Enum, shape=2):
    IDLE = 0
    DIVIDE = 1
    FINISH = 2
    DONE = 3


class MeanUnit(wiring.Component):
    """``K_fx`` of a window record (see the module docstring).

    Members: ``i_stream`` / ``o_stream`` (``Layouts.window_info``).
    """

    #: The most windows whose record it has taken and not yet passed on: one (it takes a
    #: record only when idle, after its output was taken).
    WINDOWS_HELD = 1

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"MeanUnit config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._lay = layouts(config, t_bits)
        super().__init__({
            "i_stream": In(stream.Signature(self._lay.window_info)),
            "o_stream": Out(stream.Signature(self._lay.window_info)),
        })

    @property
    def latency(self) -> int:
        """Clocks from input transfer to output valid for a non-empty window."""
        return self._config.mean_bits + 2

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        T, F = cfg.time_bits, cfg.frac_bits
        Q = cfg.mean_bits
        i, o = self.i_stream, self.o_stream
        state = Signal(_MeanState)
        rec = Signal(lay.window_info)
        rem = Signal(lay.n_bits + 1)
        low = Signal(Q)                  # dividend bits still to shift in, MSB first
        quo = Signal(Q)
        step = Signal(range(Q + 1))
        m.d.comb += [
            i.ready.eq(state == _MeanState.IDLE),
            o.valid.eq(state == _MeanState.DONE),
            o.payload.eq(rec),
        ]

        def clamp(v):
            if not cfg.per_window_test:
                # (the netlist of a configuration without the per-window test stays as it
                # was: its board builds' figures hold)
                return Mux(v < cfg.k_min, cfg.k_min, Mux(v > cfg.k_max, cfg.k_max, v))
            # v = mean +- thr lies in [-2**Q, 2**(Q+1) - 1] (mean: Q bits unsigned, thr within
            # +-2**Q), so the clamp to [-1, 2**Q - 1] is two bit tests, not two compares: a
            # negative v gives -1 (v = -1 stays -1), a non-negative one with bit Q set is
            # 2**Q or more. (Nine clamps of compares in one clock made the per-window test's
            # MeanUnit the davis240 build's critical path, 94 MHz.)
            assert cfg.k_min == -1 and cfg.k_max == (1 << Q) - 1
            neg = v[-1]
            return Mux(neg, cfg.k_min, Mux(v[Q], cfg.k_max, v))

        test = cfg.per_window_test
        if test:
            # Per-count thresholds (chosen as the record is taken: they need no mean), then
            # per-count K (clamped in FINISH beside k_fx).
            thr_c = [Signal(signed(cfg.thr_bits), name=f"thr_c{c}", reset_less=True)
                     for c in range(1, FLOOR_COUNTS + 1)]
            k_hi = [Signal(signed(cfg.k_bits), name=f"k_hi{c}", reset_less=True)
                    for c in range(1, FLOOR_COUNTS + 1)]
            k_lo = [Signal(signed(cfg.k_bits), name=f"k_lo{c}", reset_less=True)
                    for c in range(1, FLOOR_COUNTS + 1)]
            for c in range(1, FLOOR_COUNTS + 1):
                # c * K(c): shifts of the registers, 3 K one adder (no clock of its own).
                mul = {1: lambda k: k, 2: lambda k: k << 1, 3: lambda k: k + (k << 1),
                       4: lambda k: k << 2}[c]
                m.d.comb += [o.payload.small_hi[c - 1].eq(mul(k_hi[c - 1])),
                             o.payload.small_lo[c - 1].eq(mul(k_lo[c - 1]))]
                if cfg.edge_ref:
                    # the edge reference's Scanner forms its own K' from mean_fx and thr_c
                    m.d.comb += o.payload.edge_thr[c - 1].eq(thr_c[c - 1])
        with m.Switch(state):
            with m.Case(_MeanState.IDLE):
                with m.If(i.valid):
                    m.d.sync += [
                        rec.eq(i.payload),
                        rem.eq(i.payload.s >> T),
                        low.eq(i.payload.s[:T] << F),
                        quo.eq(0),
                        step.eq(0),
                    ]
                    if test:
                        thr = i.payload.thr_fx
                        for c, (reg, fl) in enumerate(zip(thr_c, cfg.floor_table), 1):
                            if cfg.floor_z:
                                m.d.sync += reg.eq(Mux(i.payload.floor & (thr < fl), fl, thr))
                            else:
                                m.d.sync += reg.eq(thr)
                    with m.If(i.payload.empty | (i.payload.n == 0)):
                        m.d.sync += state.eq(_MeanState.FINISH)
                    with m.Else():
                        m.d.sync += state.eq(_MeanState.DIVIDE)
            with m.Case(_MeanState.DIVIDE):
                trial = Cat(low[Q - 1], rem)          # (rem << 1) | next dividend bit
                ge = trial >= rec.n
                m.d.sync += [
                    rem.eq(Mux(ge, trial - rec.n, trial)),
                    quo.eq(Cat(ge, quo[:Q - 1])),
                    low.eq(low << 1),
                    step.eq(step + 1),
                ]
                with m.If(step == Q - 1):
                    m.d.sync += state.eq(_MeanState.FINISH)
            with m.Case(_MeanState.FINISH):
                ksum = Signal(signed(Q + 3))
                m.d.comb += ksum.eq(quo + rec.thr_fx)
                m.d.sync += [
                    rec.mean_fx.eq(quo),
                    rec.k_fx.eq(clamp(ksum)),
                    state.eq(_MeanState.DONE),
                ]
                if test:
                    # One-sided: K_lo = -1 (k_min), which no pixel's tsum goes below.
                    two = rec.two_sided

                    def low(t, name):
                        v = Signal(signed(Q + 3), name=name)
                        m.d.comb += v.eq(quo - t)
                        return Mux(two, clamp(v), cfg.k_min)
                    m.d.sync += rec.k_lo_fx.eq(low(rec.thr_fx, "ksum_lo"))
                    for c in range(1, FLOOR_COUNTS + 1):
                        hi = Signal(signed(Q + 3), name=f"ksum_hi{c}")
                        m.d.comb += hi.eq(quo + thr_c[c - 1])
                        m.d.sync += [k_hi[c - 1].eq(clamp(hi)),
                                     k_lo[c - 1].eq(low(thr_c[c - 1], f"ksum_lo{c}"))]
            with m.Case(_MeanState.DONE):
                with m.If(o.ready):
                    m.d.sync += state.eq(_MeanState.IDLE)
        return m
