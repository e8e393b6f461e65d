"""Accumulator: two banks of saturating per-pixel count and time sum, one event a clock.

Golden twin: :class:`evcollide.golden.model.Accumulator`. An event ``(addr, tau)`` of the open
window is stored iff its pixel's count is below ``2**C - 1``: ``count += 1``, ``tsum += tau``;
otherwise it is discarded from its pixel and counted as ``saturated``. Every event, stored or
saturated, adds to the totals (``N += 1``, ``S += tau``) until ``N`` reaches ``2**n_bits - 1``
(then neither changes), so the window's mean is its events' own; ``stored`` counts the stored
ones for the status record. Events apply in stream order.

Read-modify-write pipeline (one event a clock, free-running; ``R`` = :data:`BANK_LATENCY` = 4,
the bank's write register adds :data:`BANK_WRITE_LATENCY` = 1, so ``F = R + 3`` = 7 events
ahead are forwarded):

=========== ====================================================================
``e0``      event register; its address goes to the bank's read port
``e1..``    (bank read in flight)
``e[R-1]``  address compared with the ``F`` events ahead (``e[R]``, ``e[R+1]``, ``r``,
            ``h1`` .. ``h[F-3]``): match flags registered
``e[R]``    bank data arrives; pre-forward: the newest matching result among the events
            2 .. F ahead (``r``, ``h1`` .. ``h[F-2]``) or the bank data
``e[R+1]``  final forward from the event 1 ahead (``r``), saturating increment and add
``r``       result register drives the bank's write port (written at the end of the clock)
``h1..``    the last ``F - 2`` results, kept for forwarding
=========== ====================================================================

An event's read sees every write committed before it, i.e. all but the ``F`` = 7 events ahead
of it; those are forwarded, newest first, so
back-to-back events on one pixel (any spacing) read-modify-write correctly. The compare runs a
stage ahead of its use and the final 2:1 forward is the only logic between the result register
and the adder (the loop ``r -> mux -> +1/+tau -> r``).

Window close (``CLOSE`` item from the WarpUnit): the input stops (``ready`` low) until the
pipeline is empty (``R + F + 2`` = 13 clocks: the emptiness flag is registered), then a
:data:`Layouts.window_info` record is loaded into the output register ``o_info`` (window
counters, ``thr_fx`` and the other coefficient fields of the CLOSE (``erode_rank``, the
time test's: ``Layouts.record_test_names``), totals ``n``/``s``, ``saturated``, ``bank``,
``empty = (n == 0)``, ``stalls``) and the totals restart. A non-empty window hands its bank
to the Scanner and the accumulator swaps to the other bank, which must be clean: if the
Scanner has not finished clearing it (window k+1 closed before the scan of window k ended), or
``o_info`` still holds the previous record, the close waits; every clock it waits (after the
drain) is counted in that window's ``stalls``. An empty window keeps its bank (nothing was
written), so runs of empty windows cost no scan and no swap. Hence the bank of window k is not
``k % 2`` as in the golden model but toggles at each non-empty window: the observable results
are the same.

Reset: registers restart, and before the first event both banks are cleared, one address a
clock (``pixels`` clocks, ``i_stream`` not ready meanwhile), so a reset in the middle of a window
leaves no stale counts behind.

Scan port (:class:`ScanPort`, driven by the Scanner): ``addr`` reads the Scanner's ``bank``
(``data`` returns :data:`BANK_LATENCY` clocks later); ``clear`` writes zero at ``clear_addr`` of
``clear_bank`` (the address read the clock before); a ``done`` pulse with the last clear marks
that bank clean.

Collisions: the bank's read of ``e0`` and the write of ``r`` hit one address in one clock only
when the event ``F`` ahead is on the same pixel, and that read's data is then replaced by the
forwarded result, so the memories need no read-during-write behaviour (see :mod:`.bank`).
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import enum, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig

from .bank import BANK_LATENCY, BANK_WRITE_LATENCY, Bank
from .checks import reject
from .layouts import ItemKind, layouts
from .streams import sat_add

__all__ = ["ScanPort", "Accumulator"]


class ScanPort(wiring.Signature):
    """The Scanner's access to the closed bank, members from the Scanner's side:

    - ``addr``, ``bank`` (out): read this cell (every clock; ``data`` returns it
      :data:`BANK_LATENCY` clocks later);
    - ``clear``, ``clear_addr``, ``clear_bank`` (out): write zero to that cell (the Scanner
      clears a cell the clock after it read it, so no read and write of one address share a
      clock);
    - ``done`` (out): with the last clear of ``clear_bank``: that bank is clean from the next
      clock;
    - ``data`` (in): a ``Layouts.cell``.
    """

    def __init__(self, addr_bits: int, cell_layout):
        super().__init__({
            "addr": Out(addr_bits),
            "bank": Out(1),
            "clear": Out(1),
            "clear_addr": Out(addr_bits),
            "clear_bank": Out(1),
            "done": Out(1),
            "data": In(cell_layout),
        })


class _AccState(enum.Enum, shape=2):
    INIT = 0     # after reset: both banks are cleared, one address a clock
    RUN = 1
    CLOSE = 2


class Accumulator(wiring.Component):
    """Two banks and the read-modify-write pipeline (see the module docstring).

    Parameters: ``config``; ``lanes``: the banks' block structure (default
    ``config.memory()['ebr_lanes']``; tests pass small depths to exercise the block
    multiplexers); ``poison_collisions`` (simulation only, see :class:`Bank`);
    ``bank_primitive``: the banks' memories (:data:`~.bank.PRIMITIVES`: ``"memory"``, the
    portable default, or ``"dp16kd"``, ECP5 instances for the board top). Members:
    ``i_stream`` (``Layouts.warp_item``), ``o_info``
    (``Layouts.window_info``), ``scan`` (``In(ScanPort)``), ``acc_bank`` and ``busy`` (status).
    """

    #: The most windows whose CLOSE it has taken and whose record has not left ``o_info``: the
    #: CLOSE being drained or waiting for its hand-off (no item is taken meanwhile) and the
    #: record in the ``o_info`` register.
    WINDOWS_HELD = 2

    def __init__(self, config: PipelineConfig, lanes=None, t_bits: int = 32,
                 poison_collisions: bool = False, bank_primitive: str = "memory"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"Accumulator config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._lay = layouts(config, t_bits)
        self._lanes = tuple(config.memory()["ebr_lanes"] if lanes is None else lanes)
        self._poison = bool(poison_collisions)
        self._primitive = bank_primitive
        lay = self._lay
        super().__init__({
            "i_stream": In(stream.Signature(lay.warp_item)),
            "o_info": Out(stream.Signature(lay.window_info)),
            "scan": In(ScanPort(lay.addr_bits, lay.cell)),
            "acc_bank": Out(1),
            "busy": Out(2),
        })

    @property
    def config(self) -> PipelineConfig:
        return self._config

    @property
    def lanes(self) -> tuple:
        return self._lanes

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        cmax = cfg.count_max
        banks = []
        for b in range(2):
            bank = Bank(cfg.pixels, lay.cell_bits, self._lanes, self._poison,
                        primitive=self._primitive)
            m.submodules[f"bank{b}"] = bank
            banks.append(bank)

        i = self.i_stream
        state = Signal(_AccState)
        acc_bank = Signal()
        busy = Signal(2)
        m.d.comb += [self.acc_bank.eq(acc_bank), self.busy.eq(busy)]

        # Only the valid flags are reset: addresses, times and values are data, used where
        # valid is set, so a reset does not fan out to them (see hdl/warp_unit.py).
        def slot(name, with_val=False):
            s = {"valid": Signal(name=f"{name}_valid"),
                 "addr": Signal(lay.addr_bits, name=f"{name}_addr", reset_less=True)}
            if with_val:
                s["val"] = Signal(lay.cell, name=f"{name}_val", reset_less=True)
            return s

        R = BANK_LATENCY
        # e[0] presents the address; e[R] receives the bank data; e[R + 1] computes.
        e = [slot(f"e{n}") for n in range(R + 2)]
        for st in e:
            st["tau"] = Signal(lay.tau_bits, name=st["addr"].name.replace("addr", "tau"),
                               reset_less=True)
        # Events ahead whose write the bank read cannot see: the result register presents the
        # write R + 2 clocks after the read, the bank commits it BANK_WRITE_LATENCY later.
        n_fwd = R + 2 + BANK_WRITE_LATENCY
        r = slot("r", True)
        h = [slot(f"h{n}", True) for n in range(1, n_fwd - 1)]
        mflags = Signal(n_fwd)       # at e[R]: bit k-1 set = same pixel as the event k ahead
        m1 = Signal()                # at e[R + 1]: same pixel as the event 1 ahead
        pre = Signal(lay.cell, reset_less=True)

        # ---- input ---------------------------------------------------------------------------
        is_close = i.payload.kind == ItemKind.CLOSE
        m.d.comb += i.ready.eq(state == _AccState.RUN)
        take = i.valid & i.ready
        m.d.sync += [
            e[0]["valid"].eq(take & ~is_close),
            e[0]["addr"].eq(i.payload.data.event.addr),
            e[0]["tau"].eq(i.payload.data.event.tau),
        ]
        # ---- pipeline ------------------------------------------------------------------------
        for a, b in zip(e, e[1:]):
            m.d.sync += [b["valid"].eq(a["valid"]), b["addr"].eq(a["addr"]),
                         b["tau"].eq(a["tau"])]

        def same(a, b):
            return a["valid"] & b["valid"] & (a["addr"] == b["addr"])

        # One clock before the data arrives (e[R-1]) the events 1 .. n_fwd ahead sit in
        # e[R], e[R+1], r, h1 ..: compare there, register the flags.
        ahead = [e[R], e[R + 1], r] + h[:n_fwd - 3]
        m.d.sync += mflags.eq(Cat(*(same(e[R - 1], a) for a in ahead)))
        bank_data = Signal(lay.cell)
        m.d.comb += bank_data.eq(Mux(acc_bank, banks[1].rd_data, banks[0].rd_data))
        # At e[R] the results of the events 2 .. n_fwd ahead are in r, h1 ..: the newest match
        # wins, else the bank data.
        pre_c = bank_data
        for k in range(n_fwd, 1, -1):
            src = r if k == 2 else h[k - 3]
            pre_c = Mux(mflags[k - 1], src["val"].as_value(), pre_c)
        m.d.sync += [pre.eq(pre_c), m1.eq(mflags[0])]

        ec = e[R + 1]
        base = Signal(lay.cell)
        m.d.comb += base.eq(Mux(m1, r["val"], pre))
        full = base.count == cmax
        stored = Signal()
        m.d.comb += stored.eq(ec["valid"] & ~full)
        with m.If(full):
            m.d.sync += r["val"].eq(base)
        with m.Else():
            m.d.sync += [r["val"].count.eq(base.count + 1),
                         r["val"].tsum.eq(base.tsum + ec["tau"])]
        m.d.sync += [r["valid"].eq(ec["valid"]), r["addr"].eq(ec["addr"])]
        for a, b in zip([r] + h, h):
            m.d.sync += [b["valid"].eq(a["valid"]), b["addr"].eq(a["addr"]),
                         b["val"].eq(a["val"])]

        # ---- totals --------------------------------------------------------------------------
        n_tot = Signal(lay.n_bits)
        s_tot = Signal(lay.s_bits)
        n_st = Signal(lay.n_bits)
        sat = Signal(lay.status_bits)
        # any_stored = (n_tot != 0) and n_full = (n_tot == 2**n_bits - 1), kept as flip-flops so
        # neither the close's hand-off nor the totals' enable waits for a wide compare.
        any_stored = Signal()
        n_full = Signal()
        restart = Signal()
        with m.If(restart):
            m.d.sync += [n_tot.eq(0), s_tot.eq(0), n_st.eq(0), sat.eq(0), any_stored.eq(0),
                         n_full.eq(0)]
        with m.Else():
            with m.If(ec["valid"] & ~n_full):
                m.d.sync += [n_tot.eq(n_tot + 1), s_tot.eq(s_tot + ec["tau"]),
                             n_full.eq(n_tot == (1 << lay.n_bits) - 2)]
            with m.If(stored):
                m.d.sync += [n_st.eq(n_st + 1), any_stored.eq(1)]
            with m.Elif(ec["valid"]):
                m.d.sync += sat.eq(sat_add(sat, 1))

        # ---- banks ---------------------------------------------------------------------------
        sp = self.scan
        # After a reset the memories may hold a half-accumulated window: clear both banks
        # (one address a clock, P clocks) before the first event is taken.
        init = state == _AccState.INIT
        clr = Signal(lay.addr_bits)
        with m.If(init):
            m.d.sync += clr.eq(clr + 1)
            with m.If(clr == cfg.pixels - 1):
                m.d.sync += state.eq(_AccState.RUN)
        for b, bank in enumerate(banks):
            mine = acc_bank == b
            m.d.comb += [
                bank.rd_addr.eq(Mux(mine, e[0]["addr"], sp.addr)),
                bank.wr_addr.eq(Mux(init, clr, Mux(mine, r["addr"], sp.clear_addr))),
                bank.wr_data.eq(Mux(mine & ~init, r["val"].as_value(), 0)),
                bank.wr_en.eq(init | Mux(mine, r["valid"], sp.clear & (sp.clear_bank == b))),
            ]
        sel = Signal(BANK_LATENCY)
        m.d.sync += sel.eq((sel << 1) | sp.bank)
        m.d.comb += sp.data.eq(Mux(sel[BANK_LATENCY - 1], banks[1].rd_data, banks[0].rd_data))

        # ---- close ---------------------------------------------------------------------------
        close_f = Signal(lay.warp_item)
        stalls = Signal(lay.status_bits)
        o = self.o_info
        # drained: no event in the read-modify-write pipeline, registered (it is the state of
        # the clock before; in CLOSE no event enters, so it stays true once true).
        drained = Signal()
        m.d.sync += drained.eq(~Cat(*(st["valid"] for st in e + [r] + h)).any())
        empty = ~any_stored
        bank_free = empty | ~busy.bit_select(~acc_bank, 1)
        out_free = ~o.valid | o.ready
        handoff = Signal()
        m.d.comb += handoff.eq((state == _AccState.CLOSE) & drained & bank_free & out_free)
        m.d.comb += restart.eq(handoff)

        with m.If(take & is_close):
            m.d.sync += [state.eq(_AccState.CLOSE), close_f.eq(i.payload), stalls.eq(0)]
        with m.If((state == _AccState.CLOSE) & drained & ~handoff):
            m.d.sync += stalls.eq(sat_add(stalls, 1))

        with m.If(o.ready):
            m.d.sync += o.valid.eq(0)
        c = close_f.data.close
        busy_set = Signal(2)
        busy_clr = Signal(2)
        with m.If(handoff):
            m.d.sync += [
                state.eq(_AccState.RUN),
                o.valid.eq(1),
                o.payload.window.eq(c.window),
                o.payload.events_in.eq(c.events_in),
                o.payload.out_of_frame.eq(c.out_of_frame),
                o.payload.overflow.eq(c.overflow),
                o.payload.thr_fx.eq(c.thr_fx),
                *([o.payload.erode_rank.eq(c.erode_rank)] if self._config.per_window_rank
                  else []),
                *[o.payload[n].eq(c[n]) for n in lay.record_test_names],
                o.payload.saturated.eq(sat),
                o.payload.stalls.eq(stalls),
                o.payload.n.eq(n_tot),
                o.payload.s.eq(s_tot),
                o.payload.stored.eq(n_st),
                o.payload.mean_fx.eq(0),
                o.payload.k_fx.eq(0),
                o.payload.bank.eq(acc_bank),
                o.payload.empty.eq(empty),
            ]
            with m.If(~empty):
                m.d.sync += acc_bank.eq(~acc_bank)
                m.d.comb += busy_set.eq(Mux(acc_bank, 0b10, 0b01))
        # The last clear commits BANK_WRITE_LATENCY clocks after ``done``: the bank is clean
        # (and may be swapped in) only then.
        done_d, bank_d = sp.done, sp.clear_bank
        for n in range(BANK_WRITE_LATENCY):
            d1, b1 = Signal(name=f"done_d{n}"), Signal(name=f"done_bank_d{n}")
            m.d.sync += [d1.eq(done_d), b1.eq(bank_d)]
            done_d, bank_d = d1, b1
        m.d.comb += busy_clr.eq(Mux(done_d, Mux(bank_d, 0b10, 0b01), 0))
        m.d.sync += busy.eq((busy | busy_set) & ~busy_clr)
        return m
