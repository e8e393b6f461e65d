"""The board's logic in amaranth.sim: UART, link framing, and BoardCore end to end.

BoardCore is driven at its pins (hdl.board.simulate.BoardBench): EVT 3.0 words on the word
clock, host bytes as UART frames. The windows the host side decodes from the UART line must
equal the golden model's (decoder, time clamp, GoldenPipeline) bit for bit, and the board's
counters must equal the golden decoder's.
"""

import numpy as np
import pytest

from evcollide.golden.config import PipelineConfig, WindowCoeffs
from evcollide.golden.types import Camera, make_events
from evcollide.hdl.board.core import BoardCore
from evcollide.hdl.board.simulate import (BoardBench, QueueLink, expected_board_windows,
                                          golden_events, sensor_words)
from evcollide.hdl.measure import synthetic_events
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send
from evcollide.hdl.uart import UARTRx, UARTTx, divisor_for
from evcollide.host.board import (BOARD_COUNTERS, BoardMsg, HostMsg, LinkFormat,
                                  MessageParser, WindowAssembler, encode_message)
from evcollide.host.coeffs import quantise_coeffs, threshold_fx


# ----------------------------------------------------------------------------- UART

@pytest.mark.parametrize("divisor", [2, 5, 33])
def test_uart_loopback(divisor):
    from amaranth.hdl import Module
    rng = np.random.default_rng(divisor)
    data = [int(v) for v in rng.integers(0, 256, 24 if divisor < 33 else 6)]
    m = Module()
    m.submodules.tx = tx = UARTTx(divisor)
    m.submodules.rx = rx = UARTRx(divisor)
    m.d.comb += rx.rx.eq(tx.tx)
    got = {}

    async def send(ctx):
        await stream_send(ctx, tx.i_stream, data, Pacing(0.3, 3 * divisor, 1))

    async def recv(ctx):
        got["t"] = await stream_collect(ctx, rx.o_stream, count=len(data))

    run_simulation(m, [send, recv], max_cycles=40 * divisor * len(data) + 1000,
                   name=f"uart_{divisor}")
    assert [int(v) for v in got["t"].payloads] == data


def test_uart_framing_error_and_divisor():
    assert divisor_for(100e6, 3e6) == 33
    rx = UARTRx(4)
    seen = {"err": 0, "bytes": []}

    async def drive(ctx):
        def frame(b, stop=1):
            return [0] + [(b >> k) & 1 for k in range(8)] + [stop]
        ctx.set(rx.o_stream.ready, 1)
        for level in frame(0x5A, stop=0) + [1] * 8 + frame(0xC3) + [1] * 4:
            ctx.set(rx.rx, level)
            for _ in range(4):
                _, _, err, valid, b = await ctx.tick().sample(rx.framing_error,
                                                              rx.o_stream.valid,
                                                              rx.o_stream.payload)
                seen["err"] += err
                if valid:
                    seen["bytes"].append(int(b))

    run_simulation(rx, [drive], max_cycles=2000, name="uart_framing")
    assert seen["err"] == 1, seen
    assert seen["bytes"] == [0xC3], seen


def test_uart_divisor_must_be_int():
    with pytest.raises(TypeError, match="UARTTx divisor must be an int, not 3.5"):
        UARTTx(3.5)
    with pytest.raises(ValueError, match="UARTRx divisor must be >= 2, not 1"):
        UARTRx(1)


# ----------------------------------------------------------------------------- framing (host)

def test_message_round_trip_and_resync():
    cfg = PipelineConfig.preset("davis240")
    fmt = LinkFormat(cfg)
    assert fmt.board_cont[BoardMsg.RUN] == 2 and fmt.board_cont[BoardMsg.ROW] == 1
    assert fmt.host_cont[HostMsg.COEFFS] == 18 and fmt.control_bytes == 172
    msgs = [(BoardMsg.STATUS, (3 << 4) | 0x7FFFFFFF), (BoardMsg.RUN, 0xABCD),
            (BoardMsg.ROW, 179)]
    raw = b"".join(encode_message(t, v, fmt.board_cont[t]) for t, v in msgs)
    p = fmt.parser()
    assert p.feed(raw[:3]) + p.feed(raw[3:]) == msgs
    # a lost byte: the cut message is dropped and counted, the next one decodes
    bad = raw[:2] + raw[6:]
    p2 = fmt.parser()
    assert p2.feed(bad) == msgs[1:] and p2.errors == 1
    # stray continuation byte, unknown type (host direction has 3 types)
    hp = MessageParser(fmt.host_cont)
    assert hp.feed(bytes([0x05, 0xF0])) == [] and hp.errors == 2
    with pytest.raises(ValueError, match="does not fit 11 bits"):
        encode_message(BoardMsg.ROW, 1 << 11, 1)


def test_budget_figures():
    # a 30 x 30 blob costs a ROW and a RUN per row: 30 * 5 bytes, against 2 per pixel as
    # coordinates; the link's 3000 bytes a window at 100 windows/s hold 2828 bytes of mask
    fmt = LinkFormat(PipelineConfig.preset("davis240"))
    rr, cc = np.meshgrid(np.arange(30) + 40, np.arange(30) + 100, indexing="ij")
    pix = np.stack([rr.ravel(), cc.ravel()], axis=1)
    assert fmt.mask_bytes(pix) == 150
    assert fmt.window_bytes(pix) == 322
    assert fmt.mask_bytes(np.zeros((0, 2))) == 0
    fmt346 = LinkFormat(PipelineConfig.preset("davis346"))
    assert fmt346.board_cont[BoardMsg.RUN] == 2 and fmt346.control_bytes == 172


def test_assembler_runs_to_pixels():
    fmt = LinkFormat(PipelineConfig(width=16, height=12, window_us=2000))
    asm = WindowAssembler(fmt)
    cb = fmt.col_bits
    seq = [(BoardMsg.WINDOW, 4), (BoardMsg.ROW, 2), (BoardMsg.RUN, 3 | (2 << cb)),
           (BoardMsg.RUN, 9 | (0 << cb)), (BoardMsg.ROW, 5), (BoardMsg.RUN, 0 | (15 << cb))]
    seq += [(BoardMsg.STATUS, n | (7 << 4)) for n in range(11)]
    seq += [(BoardMsg.BOARD, n | (n << 4)) for n in range(16)]
    out = [asm.add(t, v) for t, v in seq + [(BoardMsg.END, 4)]]
    win = out[-1]
    assert all(o is None for o in out[:-1])
    want = [(2, 3), (2, 4), (2, 5), (2, 9)] + [(5, c) for c in range(16)]
    assert win.pixels.tolist() == [list(p) for p in want]
    assert win.status["mask_pixels"] == 7 and win.truncated is False
    assert win.board["coeff_sets"] == BOARD_COUNTERS.index("coeff_sets")
    assert asm.add(BoardMsg.RUN, 1) is None and asm.errors == 1


# ----------------------------------------------------------------------------- BoardCore

def _coeffs(cfg, seed, rate=15.0):
    rng = np.random.default_rng(seed)
    fp = cfg.warp.coord_frac
    cam = Camera(cfg.width, cfg.height, fx=0.9 * cfg.width, fy=0.9 * cfg.width,
                 cx=cfg.cx_fx / (1 << fp), cy=cfg.cy_fx / (1 << fp))
    sets = [quantise_coeffs(cfg, rng.uniform(-rate, rate, 3), cam, threshold_fx(cfg, 0.2))
            for _ in range(16)]
    return lambda k, t: sets[k]


def run_board(cfg, words, coeffs, n_sets, *, host=b"", pacing=None, name="board", **core_kw):
    """Simulate BoardCore on ``words``; the host queues PING, ``host`` and ``n_sets``
    coefficient sets up front. Returns (windows, assembler, parser, bench)."""
    fmt = LinkFormat(cfg)
    core = BoardCore(cfg, divisor=2, word_fifo_depth=256, **core_kw)
    msgs = fmt.ping_message() + host + b"".join(
        fmt.coeffs_message(coeffs(k, 0)) for k in range(n_sets))
    link = QueueLink(msgs)
    bench = BoardBench(core, link, words, pacing=pacing)
    parser, asm = fmt.parser(), WindowAssembler(fmt)
    wins = []

    def until(b):
        for t, v in parser.feed(bytes(link.from_board)):
            w = asm.add(t, v)
            if w is not None:
                wins.append(w)
        link.from_board.clear()
        return len(wins) >= n_sets

    bench.run(until, max_cycles=60_000 * n_sets, name=name)
    return wins, asm, parser, bench


@pytest.mark.parametrize("primitive", ["memory", "dp16kd"])
def test_board_windows_match_golden(monkeypatch, primitive):
    # "dp16kd": the board top's banks and transmit FIFO (hdl/bank.py), through the
    # behavioural model of the primitive
    if primitive == "dp16kd":
        import evcollide.hdl.bank as bank
        from evcollide.hdl.testbench import DP16KDModel
        monkeypatch.setattr(bank, "Instance", DP16KDModel)
    cfg = PipelineConfig(width=16, height=12, window_us=2000, score="time_or_count",
                         count_min=2, morphology="open")
    ev = synthetic_events(cfg, 3, 50, seed=4, blob=6)
    # a vector run and an event outside the sensor frame (dropped by the clamp, counted)
    extra = make_events(np.full(6, ev["t"][40]), [2, 3, 4, 6, 7, 40], np.full(6, 5),
                        np.ones(6))
    ev = np.concatenate([ev[:41], extra, ev[41:]])
    words = sensor_words(cfg, ev)
    words = np.concatenate([[0x9999, 0x2001], words])       # junk before the start
    coeffs = _coeffs(cfg, 1)
    exp = expected_board_windows(cfg, words, coeffs)
    _, gcnt = golden_events(cfg, words)
    # CONFIG sets the run-time mode to the configuration's (also its reset value)
    fmt = LinkFormat(cfg)
    wins, asm, parser, bench = run_board(cfg, words, coeffs, len(exp),
                                         host=fmt.config_message("time_or_count", 2),
                                         pacing=Pacing(0.3, 4, 2), name="board_golden",
                                         bank_primitive=primitive)
    assert asm.fingerprint == fmt.fingerprint, "INFO must carry the configuration fingerprint"
    assert asm.origin == int(ev["t"][0])
    assert parser.errors == 0 and asm.errors == 0
    assert sum(len(e.pixels) for e in exp) > 0
    for w, e in zip(wins, exp):
        assert w.index == e.index
        assert np.array_equal(w.pixels, e.pixels), \
            f"window {e.index}: {len(w.pixels)} pixels, golden {len(e.pixels)}"
        for k, v in e.status.items():
            assert w.status[k] == v, f"window {e.index}: {k} = {w.status[k]}, golden {v}"
    board = wins[-1].board
    for k in ("words_in", "before_start", "single_events", "vector_events", "out_of_sensor",
              "time_raised"):
        assert board[k] == gcnt[k if k != "words_in" else "words"], \
            f"board counter {k} = {board[k]}, golden {gcnt[k if k != 'words_in' else 'words']}"
    assert board["vector_events"] >= 5 and board["out_of_sensor"] == 1
    assert board["words_lost"] == 0 and board["rx_errors"] == 0
    assert board["coeff_sets"] == len(exp) and board["mask_pixels_dropped"] == 0


def test_mask_truncation_counted():
    # a checkerboard mask (no morphology, count score): every pixel its own run, so the masks
    # of back-to-back windows overrun a small transmit FIFO
    cfg = PipelineConfig(width=8, height=6, window_us=2000, score="count", morphology="none")
    yy, xx = np.nonzero((np.add.outer(np.arange(6), np.arange(8)) % 2) == 0)
    n_win = 3
    t = np.concatenate([1000 + k * 2000 + np.arange(yy.size) * 10 for k in range(n_win)])
    ev = make_events(t, np.tile(xx, n_win), np.tile(yy, n_win), np.zeros(t.size))
    words = sensor_words(cfg, ev)
    coeffs = lambda k, t0: WindowCoeffs()  # noqa: E731
    exp = expected_board_windows(cfg, words, coeffs)
    fmt = LinkFormat(cfg)
    wins, asm, parser, bench = run_board(cfg, words, coeffs, len(exp), name="board_trunc",
                                         tx_fifo_bytes=2 * fmt.reserve + 16)
    assert parser.errors == 0 and asm.errors == 0
    lost = 0
    for w, e in zip(wins, exp):
        assert w.status["mask_pixels"] == len(e.pixels) == yy.size
        n = len(w.pixels)
        assert np.array_equal(w.pixels, e.pixels[:n]), f"window {e.index}: not a raster prefix"
        lost += len(e.pixels) - n
    assert any(w.truncated for w in wins), "the FIFO must have overrun"
    assert wins[-1].board["mask_pixels_dropped"] == lost > 0


def test_link_errors_counted():
    cfg = PipelineConfig(width=16, height=12, window_us=2000)
    fmt = LinkFormat(cfg)
    # a stray continuation byte, a cut COEFFS (its header then a new header), an unknown type
    junk = bytes([0x12]) + fmt.coeffs_message(WindowCoeffs())[:5] + bytes([0xF0])
    core = BoardCore(cfg, divisor=2)
    link = QueueLink(junk + fmt.ping_message())
    bench = BoardBench(core, link)
    parser = fmt.parser()
    got = []

    def until(b):
        got.extend(parser.feed(bytes(link.from_board)))
        link.from_board.clear()
        return bool(got)

    seen = {}

    async def peek(ctx):
        while True:
            await ctx.tick()
            seen["rx_errors"] = ctx.get(core.counters[BOARD_COUNTERS.index("rx_errors")])
            seen["coeff_sets"] = ctx.get(core.counters[BOARD_COUNTERS.index("coeff_sets")])

    bench.run(until, max_cycles=20_000, name="board_errors", background=[peek])
    assert got == [(BoardMsg.INFO, fmt.fingerprint)]     # bit 32 clear: not started
    assert seen["rx_errors"] == 3, seen
    assert seen["coeff_sets"] == 0


def test_board_windows_match_golden_with_per_window_lengths():
    # ego-motion modes on the board: each coefficient set sent over the link carries its
    # window's length; the board's windows equal the golden model's, each cut at its length
    from dataclasses import replace
    cfg = PipelineConfig(width=16, height=12, window_us=2000, window_min_us=800,
                         score="time_or_count", count_min=2, morphology="open", erode_rank=12,
                         support=1)
    ev = synthetic_events(cfg, 3, 50, seed=5, blob=6)
    words = sensor_words(cfg, ev)
    base = _coeffs(cfg, 2)
    lengths = (2000, 800, 1200, 800, 2000, 800, 1600)
    coeffs = lambda k, t: replace(base(k, t), window_us=lengths[k % len(lengths)])  # noqa: E731
    exp = expected_board_windows(cfg, words, coeffs)
    assert len(exp) >= 5 and sum(len(e.pixels) for e in exp) > 0
    fmt = LinkFormat(cfg)
    assert fmt.coeff_bits > LinkFormat(cfg.replace(window_min_us=2000)).coeff_bits
    wins, asm, parser, _ = run_board(cfg, words, coeffs, len(exp), pacing=Pacing(0.3, 4, 3),
                                     name="board_lengths")
    assert parser.errors == 0 and asm.errors == 0
    for w, e in zip(wins, exp):
        assert w.index == e.index and np.array_equal(w.pixels, e.pixels), \
            f"window {e.index}: {len(w.pixels)} pixels, golden {len(e.pixels)}"
        for k, v in e.status.items():
            assert w.status[k] == v, f"window {e.index}: {k} = {w.status[k]}, golden {v}"
