"""The board's side of the host link: framing of masks and status (LinkTx), commands (LinkRx).

The message format, its widths and the budget rules are :class:`evcollide.host.board.
LinkFormat`'s (its module docstring is the specification both ends follow); this module is the
hardware that speaks it.

* :class:`LinkTx`: the pipeline's ``mask_word`` stream -> messages -> bytes. A run builder
  turns the set pixels (raster order) into ``ROW`` / ``RUN`` messages and forwards the header
  (``WINDOW``) and status words (``STATUS``); after a window's ``MASK_PIXELS`` word it adds the
  16 ``BOARD`` counters and ``END``. ``ORIGIN`` (once, when ``origin_strobe`` pulses) and
  ``INFO`` (after each ``info_request``: the fingerprint and ``started``) go between
  messages. A serialiser writes one byte a clock into a 4096-byte FIFO that feeds
  ``o_stream`` (the UART transmitter).
  Mask messages that find less than the longest mask message plus ``LinkFormat.reserve`` plus
  2 bytes free in the FIFO (a flag registered a clock ahead) are dropped, with every later
  mask message of the window (the host gets a raster prefix), and their pixels counted in
  ``pixels_dropped``: the link never stalls the pipeline for a dense mask. Control messages
  wait for room instead (the reserve makes that rare).
  Throughput: a run of ``n`` pixels is absorbed at one pixel a clock; closing it costs the
  message's clocks (a ROW 2, a RUN 3) while the input waits, so a mask of isolated pixels
  (impossible after the 4x4 opening) stalls the scan about 5 clocks a pixel.
* :class:`LinkRx`: bytes (the UART receiver) -> ``o_coeff`` (one coefficient set per
  ``COEFFS`` message), the ``score`` / ``count_min`` registers (``CONFIG``; reset to the
  configuration's values), ``info_request`` (``PING``) and ``error`` pulses (malformed
  messages, see LinkFormat; a COEFFS that finds ``o_coeff`` not ready also counts: the host
  keeps within its credit, so it means a lost message).
"""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import PipelineConfig
from evcollide.host.board import BOARD_COUNTERS, TX_FIFO_BYTES, BoardMsg, HostMsg, LinkFormat

from ..bank import DP16KDFIFO
from ..checks import reject
from ..layouts import MaskWordKind, ScoreMode, layouts
from ..streams import StreamFIFO, sat_add

__all__ = ["LinkTx", "LinkRx", "message_layout"]

_PAYLOAD_BITS = 4 + 7 * 5           # the widest board message: STATUS / BOARD with 35 bits


def message_layout() -> data.StructLayout:
    """A board message between the run builder and the serialiser: ``type``, ``payload``,
    ``mask`` (a ROW / RUN, which may be dropped), ``pixels`` (a RUN's length)."""
    return data.StructLayout({"type": 3, "payload": _PAYLOAD_BITS, "mask": 1, "pixels": 12})


class LinkTx(wiring.Component):
    """Board -> host framing (see the module docstring).

    Members: ``i_stream`` (``Layouts.mask_word``), ``o_stream`` (bytes), ``counters`` (array of
    the 16 :data:`BOARD_COUNTERS` values, ``counter_bits`` each; ``mask_pixels_dropped`` is
    replaced by this block's own count), ``origin`` / ``origin_strobe``, ``info_request``,
    ``started`` (reported in INFO),
    ``pixels_dropped`` (saturating count), ``fifo_level`` (bytes waiting).
    """

    def __init__(self, config: PipelineConfig, t_bits: int = 32, counter_bits: int = 32,
                 fifo_depth: int = TX_FIFO_BYTES, fifo_primitive: str = "memory"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"LinkTx config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._fmt = LinkFormat(config, t_bits, counter_bits)
        self._lay = layouts(config, t_bits)
        if not isinstance(fifo_depth, int) or fifo_depth < 2 * self._fmt.reserve:
            raise reject(self, ValueError(f"LinkTx fifo_depth must be an int >= "
                                          f"{2 * self._fmt.reserve}, not {fifo_depth!r}"))
        self._depth = fifo_depth
        if fifo_primitive not in ("memory", "dp16kd"):
            raise reject(self, ValueError(f"LinkTx fifo_primitive must be memory or dp16kd, "
                                          f"not {fifo_primitive!r}"))
        if fifo_primitive == "dp16kd" and fifo_depth & (fifo_depth - 1):
            raise reject(self, ValueError(f"LinkTx fifo_depth must be a power of two with "
                                          f"fifo_primitive dp16kd, not {fifo_depth}"))
        self._fifo_primitive = fifo_primitive
        # the DP16KD FIFO holds its small output queue beyond the block's depth
        held = fifo_depth + (DP16KDFIFO.QUEUE if fifo_primitive == "dp16kd" else 0)
        super().__init__({
            "i_stream": In(stream.Signature(self._lay.mask_word)),
            "o_stream": Out(stream.Signature(8)),
            "counters": In(data.ArrayLayout(counter_bits, len(BOARD_COUNTERS))),
            "origin": In(t_bits),
            "origin_strobe": In(1),
            "info_request": In(1),
            "started": In(1),
            "pixels_dropped": Out(counter_bits),
            "fifo_level": Out(range(held + 1)),
        })

    @property
    def format(self) -> LinkFormat:
        return self._fmt

    def elaborate(self, platform):
        m = Module()
        fmt, lay = self._fmt, self._lay
        cb = fmt.col_bits
        i = self.i_stream
        kind, word = i.payload.kind, i.payload.data
        pix = data.View(lay.pixel, word[:lay.pix_col_bits + lay.pix_row_bits])

        # ---- run builder -> msg (a one-entry message register)
        msg = Signal(message_layout())
        msg_valid = Signal()
        msg_ready = Signal()
        msg_ok = ~msg_valid | msg_ready
        with m.If(msg_ready):
            m.d.sync += msg_valid.eq(0)
        # A two-entry queue between the run builder and the serialiser: its ``ready`` comes
        # from its level register, so the serialiser's state does not reach the run builder's
        # (and the mask FIFO's) handshake combinationally.
        m.submodules.msg_queue = mq = StreamFIFO(message_layout(), 2)
        m.d.comb += [mq.i_stream.valid.eq(msg_valid), mq.i_stream.payload.eq(msg),
                     msg_ready.eq(mq.i_stream.ready)]
        q = mq.o_stream.payload
        q_ready = Signal()
        m.d.comb += mq.o_stream.ready.eq(q_ready)

        def emit(t, payload, mask=0, pixels=0):
            m.d.sync += [msg_valid.eq(1), msg.type.eq(t), msg.payload.eq(payload),
                         msg.mask.eq(mask), msg.pixels.eq(pixels)]

        run_valid = Signal()
        run_row = Signal(lay.pix_row_bits)
        run_col = Signal(lay.pix_col_bits)
        run_len = Signal(range((1 << cb) + 1))
        row_sent = Signal()
        last_row = Signal(lay.pix_row_bits)
        window = Signal(lay.status_bits)
        board_idx = Signal(range(len(BOARD_COUNTERS) + 1))
        in_board = Signal()

        is_pixel = kind == MaskWordKind.PIXEL
        run_next = Signal(lay.pix_col_bits + 1)     # the column that would extend the run
        extends = is_pixel & run_valid & (pix.row == run_row) & (pix.col == run_next)
        need_row = ~row_sent | (last_row != run_row)
        counters = self.counters
        dropped = Signal(len(self.pixels_dropped))

        with m.If(in_board):
            with m.If(msg_ok):
                with m.If(board_idx == len(BOARD_COUNTERS)):
                    emit(BoardMsg.END, window)
                    m.d.sync += in_board.eq(0)
                with m.Else():
                    val = Mux(board_idx == BOARD_COUNTERS.index("mask_pixels_dropped"), dropped,
                              counters[board_idx[:4]])
                    emit(BoardMsg.BOARD, Cat(board_idx[:4], val))
                    m.d.sync += board_idx.eq(board_idx + 1)
        with m.Elif(i.valid):
            with m.If(extends):
                m.d.comb += i.ready.eq(1)
                m.d.sync += [run_len.eq(run_len + 1), run_next.eq(run_next + 1)]
            with m.Elif(is_pixel & ~run_valid):
                m.d.comb += i.ready.eq(1)
                m.d.sync += [run_valid.eq(1), run_row.eq(pix.row), run_col.eq(pix.col),
                             run_len.eq(1), run_next.eq(pix.col + 1)]
            with m.Elif(run_valid):
                # close the run: its ROW first if the row changed, then the RUN
                with m.If(msg_ok):
                    with m.If(need_row):
                        emit(BoardMsg.ROW, run_row, mask=1)
                        m.d.sync += [row_sent.eq(1), last_row.eq(run_row)]
                    with m.Else():
                        emit(BoardMsg.RUN, Cat(run_col, (run_len - 1)[:cb]), mask=1,
                             pixels=run_len)
                        with m.If(is_pixel):
                            m.d.comb += i.ready.eq(1)
                            m.d.sync += [run_row.eq(pix.row), run_col.eq(pix.col),
                                         run_len.eq(1), run_next.eq(pix.col + 1)]
                        with m.Else():
                            m.d.sync += run_valid.eq(0)
            with m.Elif(msg_ok):
                m.d.comb += i.ready.eq(1)
                with m.If(kind == MaskWordKind.HEADER):
                    emit(BoardMsg.WINDOW, word[:lay.status_bits])
                    m.d.sync += [window.eq(word[:lay.status_bits]), row_sent.eq(0)]
                with m.Else():
                    # status words: field = position in STATUS_WORDS (= kind - EVENTS_IN)
                    fld = (kind.as_value() - MaskWordKind.EVENTS_IN.value)[:4]
                    emit(BoardMsg.STATUS, Cat(fld, word))
                    with m.If(kind == MaskWordKind.MASK_PIXELS):
                        m.d.sync += [in_board.eq(1), board_idx.eq(0)]

        # ---- one-off messages and the serialiser
        origin_pend = Signal()
        info_pend = Signal()
        with m.If(self.origin_strobe):
            m.d.sync += origin_pend.eq(1)
        with m.If(self.info_request):
            m.d.sync += info_pend.eq(1)

        # the board top's (fifo_primitive "dp16kd"): the block's output register, not its
        # 5.8 ns clock-to-output, in front of the UART (hdl/bank.py DP16KDFIFO)
        m.submodules.fifo = fifo = (DP16KDFIFO(8, self._depth)
                                    if self._fifo_primitive == "dp16kd" else
                                    SyncFIFOBuffered(width=8, depth=self._depth))
        m.d.comb += [self.o_stream.payload.eq(fifo.r_data), self.o_stream.valid.eq(fifo.r_rdy),
                     fifo.r_en.eq(self.o_stream.ready), self.fifo_level.eq(fifo.level)]
        # Room for a mask message, registered: the level rises by at most one byte a clock, so
        # a flag computed a clock early with two bytes of margin is safe (and keeps the FIFO's
        # level arithmetic off the serialiser's control path).
        max_mask = 1 + max(fmt.board_cont[BoardMsg.ROW], fmt.board_cont[BoardMsg.RUN])
        room = Signal()
        m.d.sync += room.eq(fifo.level + (max_mask + fmt.reserve + 2) <= self._depth)

        cont = {t: fmt.board_cont[t] for t in range(8)}
        s_busy = Signal()
        s_type = Signal(3)
        s_left = Signal(range(7))          # continuation bytes still to write
        s_shift = Signal(_PAYLOAD_BITS - 4)
        s_first = Signal()                 # the header byte is next
        s_head = Signal(4)
        truncated = Signal()
        msg_cont = Signal(range(7))
        with m.Switch(q.type):
            for t, k in cont.items():
                with m.Case(t):
                    m.d.comb += msg_cont.eq(k)

        def start(t, payload, k):
            m.d.sync += [s_busy.eq(1), s_type.eq(t), s_first.eq(1), s_left.eq(k),
                         s_head.eq(payload[:4]), s_shift.eq(payload[4:])]

        with m.If(~s_busy):
            with m.If(info_pend):
                start(BoardMsg.INFO, Cat(Const(fmt.fingerprint, 32), self.started),
                      cont[BoardMsg.INFO])
                m.d.sync += info_pend.eq(0)
            with m.Elif(origin_pend):
                start(BoardMsg.ORIGIN, self.origin, cont[BoardMsg.ORIGIN])
                m.d.sync += origin_pend.eq(0)
            with m.Elif(mq.o_stream.valid):
                m.d.comb += q_ready.eq(1)
                with m.If(q.mask):
                    with m.If(room & ~truncated):
                        start(q.type, q.payload, msg_cont)
                    with m.Else():
                        m.d.sync += truncated.eq(1)
                        with m.If(q.type == BoardMsg.RUN):
                            m.d.sync += dropped.eq(sat_add(dropped, q.pixels))
                with m.Else():
                    start(q.type, q.payload, msg_cont)
                    with m.If(q.type == BoardMsg.WINDOW):
                        m.d.sync += truncated.eq(0)
        with m.Else():
            with m.If(s_first):
                m.d.comb += [fifo.w_data.eq(Cat(s_head, s_type, Const(1, 1))),
                             fifo.w_en.eq(1)]
            with m.Else():
                m.d.comb += [fifo.w_data.eq(Cat(s_shift[:7], Const(0, 1))), fifo.w_en.eq(1)]
            with m.If(fifo.w_rdy):
                with m.If(s_first):
                    m.d.sync += s_first.eq(0)
                with m.Else():
                    m.d.sync += [s_shift.eq(s_shift[7:]), s_left.eq(s_left - 1)]
                with m.If((s_left == 0) | (~s_first & (s_left == 1))):
                    m.d.sync += s_busy.eq(0)
        m.d.comb += self.pixels_dropped.eq(dropped)
        return m


class LinkRx(wiring.Component):
    """Host -> board commands (see the module docstring).

    Members: ``i_stream`` (bytes), ``o_coeff`` (``Layouts.coeffs``), ``score``
    (:class:`ScoreMode`), ``count_min``, ``info_request`` and ``coeff_set`` (pulses),
    ``error`` (errors found on this clock's byte, 0..2: a cut message and an unknown type).
    """

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"LinkRx config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._config = config
        self._fmt = LinkFormat(config, t_bits)
        self._lay = layouts(config, t_bits)
        super().__init__({
            "i_stream": In(stream.Signature(8)),
            "o_coeff": Out(stream.Signature(self._lay.coeffs)),
            "score": Out(ScoreMode, init=ScoreMode.from_name(config.score)),
            "count_min": Out(self._lay.count_bits, init=config.count_min),
            "info_request": Out(1),
            "error": Out(2),
            "coeff_set": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        fmt = self._fmt
        kmax = max(fmt.host_cont.values())
        i = self.i_stream
        b = i.payload
        m.d.comb += i.ready.eq(1)

        active = Signal()
        typ = Signal(3)
        got = Signal(range(kmax + 1))
        need = Signal(range(kmax + 1))
        head = Signal(4)
        chunks = [Signal(7, name=f"chunk{j}") for j in range(kmax)]
        payload = Cat(head, *chunks)
        coeff = self.o_coeff
        finish = Signal()
        finish_type = Signal(3)

        with m.If(coeff.ready):
            m.d.sync += coeff.valid.eq(0)
        m.d.sync += finish.eq(0)

        with m.If(i.valid):
            with m.If(b[7]):
                cut = Signal()
                with m.If(active):
                    m.d.comb += cut.eq(1)            # the previous message was cut short
                t = b[4:7]
                known = Signal()
                k_of = Signal(range(kmax + 1))
                with m.Switch(t):
                    for code, k in fmt.host_cont.items():
                        with m.Case(code):
                            m.d.comb += [known.eq(1), k_of.eq(k)]
                with m.If(known):
                    m.d.sync += [active.eq(k_of != 0), typ.eq(t), head.eq(b[:4]), got.eq(0),
                                 need.eq(k_of)]
                    # PING is the only message without continuation bytes: act on its header
                    with m.If((k_of == 0) & (t == HostMsg.PING)):
                        m.d.comb += self.info_request.eq(1)
                    m.d.comb += self.error.eq(cut)
                with m.Else():
                    m.d.sync += active.eq(0)
                    m.d.comb += self.error.eq(cut + 1)   # and an unknown type
            with m.Elif(~active):
                m.d.comb += self.error.eq(1)         # a continuation byte outside a message
            with m.Else():
                with m.Switch(got):
                    for j in range(kmax):
                        with m.Case(j):
                            m.d.sync += chunks[j].eq(b[:7])
                m.d.sync += got.eq(got + 1)
                with m.If(got + 1 == need):
                    # act next clock, when the payload registers hold the last chunk
                    m.d.sync += [active.eq(0), finish.eq(1), finish_type.eq(typ)]
        with m.If(finish):
            with m.Switch(finish_type):
                with m.Case(HostMsg.COEFFS):
                    with m.If(coeff.valid & ~coeff.ready):
                        m.d.comb += self.error.eq(1)
                    with m.Else():
                        m.d.sync += [coeff.valid.eq(1),
                                     coeff.payload.as_value().eq(payload[:fmt.coeff_bits])]
                        m.d.comb += self.coeff_set.eq(1)
                with m.Case(HostMsg.CONFIG):
                    m.d.sync += [self.score.eq(payload[:2]),
                                 self.count_min.eq(payload[2:2 + self._lay.count_bits])]
        return m
