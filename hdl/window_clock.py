"""WindowClock: cuts the event stream into windows and times each event inside its window.

Golden twin: :class:`evcollide.golden.model.WindowClock` (window index, ``dt``, ``tau``).

Behaviour, per input item (``Layouts.event_in``):

- The first ``EVENT`` sets ``t_origin = t`` (window 0 starts there); ``TICK`` items before it are
  consumed and ignored.
- While the item's ``t - t_start >= W`` (window ``k`` is over) a ``CLOSE`` of window ``k`` is
  emitted, one a clock, and ``t_start += W``, ``k += 1``; the item waits. So windows with no
  events are closed too (one ``CLOSE`` each), and a ``TICK`` past the end closes the windows
  before it without being an event itself (the host ends a stream with a tick at or after the
  last window's end).
- Then an ``EVENT`` is emitted with ``dt = t - t_start`` (``dt_bits``, exact microseconds) and
  ``tau = (dt * M) >> SHIFT`` (``time_bits``); a ``TICK`` is consumed.
- An event with ``x >= width`` or ``y >= height`` (impossible for a correct source; the golden
  model rejects such input) is counted in ``events_in`` and in ``invalid`` and not emitted; the
  WarpUnit adds ``invalid`` to the window's ``out_of_frame``.

Per-window lengths (``config.variable_windows``, golden ``PipelineConfig.window_of``): ``W``
and tau's multiplier ``M`` are registers, loaded per window from ``i_len`` (the ``len`` field
of the window's coefficient set, forked by the pipeline): window 0's with its first event,
window k+1's at window k's ``CLOSE``. When the entry is not there yet the window is open with
its length unknown (``len_wait`` while an item waits for it) and takes it as soon as it
arrives; until then only a ``TICK`` at the window's start time is consumed (the host's tick
that closed the window before), so a stream that ends with the closing tick of its last
window needs no entry beyond it. The multiplier is sampled into the multiply's register with
the event's ``dt`` (``.dsp.product_of_register``).

Times are ``t_bits``-bit microseconds modulo ``2**t_bits``: every comparison is made on the
difference ``t - t_start`` modulo ``2**t_bits``, so the timestamp may wrap; timestamps must be
non-decreasing (``DESIGN.md``) and a gap between consecutive inputs must stay below
``2**t_bits - W`` microseconds.

A ``CLOSE`` carries ``window`` (k), ``events_in`` (events that entered window k), ``invalid``
and ``overflow`` (pulses on ``i_overflow`` during window k: events the top level dropped
before the WindowClock because its input FIFO was full), all saturating at ``status_bits``.

Timing: three register stages (the head item with its window test, the decision, then the
``tau`` multiply), one item a clock. The head register P holds the next input item with two
flags computed as it loads: ``late`` (its time is outside the open window: the input time
compared with the window's start and end registers, and the end's wrap flag, side by side)
and ``bad`` (coordinates outside the frame). The decision (close, emit, consume) then starts
from flip-flops: the compare's carry chain ends at a register instead of driving the input's
``ready`` and the window registers' enables (the critical path of a full davis240 build,
docs/board.md). Whenever the window changes (a ``CLOSE``, or the first event setting
``t_start``) the flag is stale and is recomputed from P on the next clock, so a ``CLOSE``
takes two clocks and the first event one bubble; events inside a window flow one a clock.
Latency three clocks from input transfer to output valid. The output stage has a skid
register: the output's ``ready`` (the WarpUnit's, a few LUTs from its own flip-flops) loads
only the output and skid registers, and the decision waits on the skid register's flag, so no
combinational path runs from the WarpUnit back into the decision and the ``tau`` multiplier's
enable (a davis346 build's critical path, docs/board.md); an item stalled at the output waits
in the skid register and the stages ahead hold.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig

from .checks import reject
from .dsp import DSP_OPERAND_BITS, check_mult_primitive, product_of_register
from .layouts import InputKind, ItemKind, layouts
from .streams import sat_add

__all__ = ["WindowClock"]


class WindowClock(wiring.Component):
    """Window index, ``dt`` and ``tau`` of each event; ``CLOSE`` items between windows.

    Parameters: ``config`` (:class:`PipelineConfig`), ``t_bits`` (input timestamp width),
    ``mult_primitive`` (:data:`.dsp.MULT_PRIMITIVES`: the ``dt * M`` multiply).
    Members: ``i_stream`` (``Layouts.event_in``), ``o_stream`` (``Layouts.clock_item``),
    ``i_overflow`` (one pulse per event dropped upstream), ``started`` (window 0 has begun),
    ``window`` (index of the open window).
    """

    def __init__(self, config: PipelineConfig, t_bits: int = 32, mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"WindowClock config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._mult = check_mult_primitive(self, mult_primitive)
        self._config = config
        self._lay = layouts(config, t_bits)
        lay = self._lay
        ports = {
            "i_stream": In(stream.Signature(lay.event_in)),
            "o_stream": Out(stream.Signature(lay.clock_item)),
            "i_overflow": In(1),
            "started": Out(1),
            "window": Out(lay.status_bits),
        }
        if config.variable_windows:
            ports["i_len"] = In(stream.Signature(lay.window_len))
            ports["len_wait"] = Out(1)
        super().__init__(ports)

    @property
    def config(self) -> PipelineConfig:
        return self._config

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        var = cfg.variable_windows
        i, o = self.i_stream, self.o_stream
        if var:
            # Per-window lengths: the open window's length and tau multiplier are registers,
            # loaded from ``i_len`` (one entry per window, in order) when the window opens.
            # ``len_ok``: the open window's length is known. After a CLOSE it is unknown until
            # the next entry arrives; meanwhile only a TICK at the new window's start time (the
            # host's closing tick of the window before) may be consumed.
            il = self.i_len
            W = Signal(lay.window_len["window_us"].shape, name="w_cur")
            m_cur = Signal(lay.window_len["time_mult"].shape, name="m_cur")
            len_ok = Signal()
            len_load = Signal()       # the open window takes its length this clock
            m.d.comb += il.ready.eq(len_load)
        else:
            W = cfg.window_us

        started = Signal()
        t_start = Signal(lay.t_bits)
        k = Signal(lay.status_bits)
        ev_cnt = Signal(lay.status_bits)
        inv_cnt = Signal(lay.status_bits)
        ovf_cnt = Signal(lay.status_bits)
        m.d.comb += [self.started.eq(started), self.window.eq(k)]

        # Stage A register: the decided item, with dt (tau is computed in stage B).
        a_valid = Signal()
        a_item = Signal(lay.clock_item)
        # Stage B takes stage A's item unless its skid register is full (a flip-flop: the
        # WarpUnit's ready reaches only stage B's registers, not the decision).
        b_ready = Signal()
        a_ok = Signal()
        s_valid = Signal()
        m.d.comb += [b_ready.eq(~s_valid), a_ok.eq(~a_valid | b_ready)]

        # The window [t_start, t_start + W) modulo 2**t_bits is kept as its end t_end and a
        # wrap flag (the carry of t_start + W), so "late" is two comparisons of the input with
        # registers side by side rather than a subtraction followed by a comparison (the
        # board top's critical path); dt's subtraction only feeds a register.
        t_end = Signal(lay.t_bits)
        wrapped = Signal()

        def outside(t):
            in_window = Mux(wrapped, (t >= t_start) | (t < t_end),
                            (t >= t_start) & (t < t_end))
            return started & ~in_window

        # Head register P: the next item, its window test and its frame test (see the module
        # docstring). ``p_fresh``: ``p_late`` holds for the open window (false for the clock
        # after the window changed, when it is recomputed from P).
        p_valid = Signal()
        p_item = Signal(lay.event_in)
        p_late = Signal()
        p_bad = Signal()
        p_fresh = Signal()
        window_moves = Signal()
        take = Signal()
        load = Signal()
        m.d.comb += [i.ready.eq(~p_valid | take), load.eq(i.valid & i.ready)]
        m.d.sync += [p_late.eq(Mux(load, outside(i.payload.t), outside(p_item.t))),
                     p_fresh.eq(~window_moves)]
        if var:
            # ``p_at_start``: the head item's time is the open window's start (registered like
            # ``p_late``, and stale with it when the window moves).
            p_at_start = Signal()
            m.d.sync += p_at_start.eq(Mux(load, i.payload.t == t_start, p_item.t == t_start))
        with m.If(take):
            m.d.sync += p_valid.eq(0)
        with m.If(load):
            m.d.sync += [p_valid.eq(1), p_item.eq(i.payload),
                         p_bad.eq((i.payload.x >= cfg.width) | (i.payload.y >= cfg.height))]

        t_in = p_item.t
        diff = Signal(lay.t_bits)
        m.d.comb += diff.eq(t_in - t_start)
        decide = Signal()
        late = Signal()
        bad_xy = p_bad
        is_event = p_item.kind == InputKind.EVENT
        if var:
            # Without the open window's length only its start tick is decided; the first
            # event needs the first length (it opens window 0 with it).
            # (While the length is unknown the window's end register is not, so "late" is not
            # either: the start tick is taken as inside.)
            known = Mux(started, len_ok | (~is_event & p_at_start), il.valid | ~is_event)
            m.d.comb += [self.len_wait.eq(p_valid & p_fresh & a_ok & ~known),
                         late.eq(p_late & len_ok)]
        else:
            known = 1
            m.d.comb += late.eq(p_late)
        m.d.comb += [decide.eq(p_valid & p_fresh & a_ok & known),
                     take.eq(decide & ~late)]

        # The event's dt, as stage A loads it, also goes to the tau multiply's own register on
        # the board (the DSP's input register: see .dsp.product_of_register), so stage B's
        # tau = (dt * M) >> SHIFT starts from a register next to the multiplier.
        dt_next = Mux(started, diff, 0)[:lay.dt_bits]
        load_event = take & is_event & ~bad_xy
        if var:
            # window 0's first event is multiplied by the multiplier it loads
            m_op = Mux(~started, il.payload.time_mult, m_cur)
        else:
            m_op = Const(cfg.time_mult, unsigned(max(1, cfg.time_mult.bit_length())))
        fits = max(lay.dt_bits + 1, len(m_op) + 1) <= DSP_OPERAND_BITS
        prod = product_of_register(
            m, "tau_prod", a_item.data.event.dt, dt_next, load_event, m_op,
            unsigned(lay.dt_bits + len(m_op)), self._mult if fits else "fabric")

        if var:
            # The window after a CLOSE, or window 0 at its first event, takes the next length
            # when it is there; a window left without one takes it as soon as it arrives (and
            # its late flag is then recomputed: the window moved).
            first = take & is_event & ~started
            close = decide & late
            late_len = started & ~len_ok & il.valid & ~close
            m.d.comb += len_load.eq(first | (close & il.valid) | late_len)
            with m.If(close):
                m.d.sync += len_ok.eq(il.valid)
            with m.Elif(first | late_len):
                m.d.sync += len_ok.eq(1)
            with m.If(len_load):
                m.d.sync += [W.eq(il.payload.window_us), m_cur.eq(il.payload.time_mult)]
            with m.If(late_len):
                m.d.sync += Cat(t_end, wrapped).eq(t_start + il.payload.window_us)
            w_next = Mux(first | close, il.payload.window_us, W)
            m.d.comb += window_moves.eq(close | first | late_len)
        else:
            w_next = W
            m.d.comb += window_moves.eq((decide & late) | (take & is_event & ~started))
        ovf_inc = self.i_overflow
        with m.If(a_ok):
            m.d.sync += a_valid.eq(0)
        with m.If(decide & late):
            # Close window k; the item stays at the input for window k + 1.
            m.d.sync += [
                a_valid.eq(1),
                a_item.kind.eq(ItemKind.CLOSE),
                a_item.data.close.window.eq(k),
                a_item.data.close.events_in.eq(ev_cnt),
                a_item.data.close.invalid.eq(inv_cnt),
                a_item.data.close.overflow.eq(ovf_cnt),
                k.eq(sat_add(k, 1)),
                t_start.eq(t_end),
                Cat(t_end, wrapped).eq(t_end + w_next),
                ev_cnt.eq(0),
                inv_cnt.eq(0),
                ovf_cnt.eq(ovf_inc),
            ]
        with m.Else():
            m.d.sync += ovf_cnt.eq(sat_add(ovf_cnt, ovf_inc))
            with m.If(take & is_event):
                m.d.sync += ev_cnt.eq(sat_add(ev_cnt, 1))
                with m.If(~started):
                    m.d.sync += [started.eq(1), t_start.eq(t_in),
                                 Cat(t_end, wrapped).eq(t_in + w_next)]
                with m.If(bad_xy):
                    m.d.sync += inv_cnt.eq(sat_add(inv_cnt, 1))
                with m.Else():
                    m.d.sync += [
                        a_valid.eq(1),
                        a_item.kind.eq(ItemKind.EVENT),
                        a_item.data.event.x.eq(p_item.x),
                        a_item.data.event.y.eq(p_item.y),
                        # The first event has dt = 0 (it sets t_start).
                        a_item.data.event.dt.eq(dt_next),
                        a_item.data.event.tau.eq(0),
                    ]

        # Stage B: tau = (dt * M) >> SHIFT, one constant multiply, into the output register,
        # or into the skid register when the output holds an item not taken this clock. The
        # output reloads from the skid register first; while the skid register is full stage
        # A waits, so no item is lost or reordered and the flow is one item a clock.
        s_item = Signal(lay.clock_item)
        b_item = Signal(lay.clock_item)
        m.d.comb += b_item.eq(a_item)
        with m.If(a_item.kind == ItemKind.EVENT):
            m.d.comb += b_item.data.event.tau.eq(prod >> cfg.time_shift)
        b_in = a_valid & b_ready
        with m.If(~o.valid | o.ready):
            with m.If(s_valid):
                m.d.sync += [o.valid.eq(1), o.payload.eq(s_item), s_valid.eq(0)]
            with m.Elif(b_in):
                m.d.sync += [o.valid.eq(1), o.payload.eq(b_item)]
            with m.Else():
                m.d.sync += o.valid.eq(0)
        with m.Elif(b_in):
            m.d.sync += [s_valid.eq(1), s_item.eq(b_item)]
        return m
