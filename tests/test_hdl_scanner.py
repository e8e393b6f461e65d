"""Scanner against golden.model.Scanner: every score mode, ties, clearing, backpressure, and
the per-window time test (two-sided, floor, view clip)."""

import numpy as np
import pytest

from evcollide.golden.config import TEST_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.model import MeanUnit as GoldenMean
from evcollide.golden.model import Scanner as GoldenScanner
from evcollide.golden.params import FLOOR_COUNTS
from evcollide.hdl.bank import BANK_LATENCY
from evcollide.hdl.layouts import ScoreMode, layouts
from evcollide.hdl.scanner import Scanner
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send

CFG = PipelineConfig(width=8, height=6)


def make_window(rng, k_fx, ties=True):
    P = CFG.pixels
    count = rng.integers(0, CFG.count_max + 1, P)
    count[rng.random(P) < 0.3] = 0
    tsum = np.array([rng.integers(0, c * ((1 << CFG.time_bits) - 1) + 1) for c in count])
    if ties and k_fx >= 0:
        # (tsum << F) == count * K exactly where representable: the strict test must fail.
        tie = (count * k_fx) % (1 << CFG.frac_bits) == 0
        pick = tie & (rng.random(P) < 0.5) & (count > 0)
        tsum[pick] = (count[pick] * k_fx) >> CFG.frac_bits
    return count.astype(np.int64), tsum.astype(np.int64)


def run_scanner(windows, mode, count_min, snk=None, cfg=CFG, extra=None,
                src=Pacing(0.3, 10, 1)):
    """``windows``: list of (k_fx, count, tsum, empty); ``extra``: per window, more record
    fields (the time test's); ``src``: the records' pacing. A Python model of the bank answers
    the scan port with BANK_LATENCY clocks of delay and clears behind the read."""
    CFG = cfg
    dut = Scanner(CFG)
    lay = layouts(CFG)
    mem = [None, None]
    recs = []
    for n, (k_fx, count, tsum, empty) in enumerate(windows):
        recs.append(lay.scan_info.const({"window": n, "k_fx": k_fx, "bank": n % 2,
                                         "empty": int(empty), "n": int(count.sum()),
                                         **(extra[n] if extra else {})}))

    async def producer(ctx):
        await stream_send(ctx, dut.i_info, recs, src)

    got = {"info": []}
    n_bits = sum(CFG.pixels for w in windows if not w[3])
    done = []
    cleared = []

    async def bank_model(ctx):
        sp = dut.scan
        q = [0] * BANK_LATENCY
        while True:
            _, _, a, b, clr, ca, cb, dn = await ctx.tick().sample(
                sp.addr, sp.bank, sp.clear, sp.clear_addr, sp.clear_bank, sp.done)
            cell = 0
            if mem[b] is not None and a < CFG.pixels:
                cell = int(mem[b][0][a]) | (int(mem[b][1][a]) << CFG.count_bits)
            if clr:
                assert not (ca == a and cb == b), f"clear of {ca} in the clock it is read"
                mm = mem[cb]
                mm[0][ca] = 0
                mm[1][ca] = 0
                if dn:
                    done.append((int(ca), int(cb)))
                    cleared.append(bool((mm[0] == 0).all() and (mm[1] == 0).all()))
            q.append(cell)
            ctx.set(sp.data, lay.cell.from_bits(q[-BANK_LATENCY]))

    async def info_consumer(ctx):
        while len(got["info"]) < len(recs):
            ctx.set(dut.o_info.ready, 1)
            info, = await ctx.tick().sample(dut.o_info.payload).until(dut.o_info.valid)
            ctx.set(dut.o_info.ready, 0)
            k = int(info.window)
            # The bank model holds the window from the moment its record starts the scan.
            mem[k % 2] = [windows[k][1].copy(), windows[k][2].copy()]
            got["info"].append(k)

    async def consumer(ctx):
        ctx.set(dut.score, mode)
        ctx.set(dut.count_min, count_min)
        got["bits"] = await stream_collect(ctx, dut.o_stream, count=n_bits, pacing=snk)

    run_simulation(dut, [producer, consumer, info_consumer], background=[bank_model],
                   max_cycles=20 * n_bits + 2000, name="scanner")
    return got, done, cleared


MODES = {"time": ScoreMode.TIME, "count": ScoreMode.COUNT,
         "time_and_count": ScoreMode.TIME_AND_COUNT, "time_or_count": ScoreMode.TIME_OR_COUNT}


@pytest.mark.parametrize("score", list(MODES))
def test_score_modes_match_golden(score):
    rng = np.random.default_rng(len(score))
    kmax = CFG.k_max
    ks = [-1, 0, 1000, int(rng.integers(0, kmax)), kmax, 17]
    windows = []
    for n, k in enumerate(ks):
        c, t = make_window(rng, k)
        windows.append((k, c, t, n == 3))  # window 3 is empty: no scan, no bits
    cmin = 3
    got, done, cleared = run_scanner(windows, MODES[score], cmin, snk=Pacing(0.2, 12, 4))
    g = GoldenScanner(PipelineConfig(width=8, height=6, score=score, count_min=cmin))
    bits = np.array(got["bits"].payloads, dtype=bool)
    pos = 0
    for n, (k, c, t, empty) in enumerate(windows):
        if empty:
            continue
        exp = g.score(c.reshape(6, 8), t.reshape(6, 8), k).ravel()
        out = bits[pos:pos + CFG.pixels]
        pos += CFG.pixels
        bad = np.flatnonzero(out != exp)
        assert bad.size == 0, (f"{score} window {n} (K={k}): pixel {bad[0]} bit {int(out[bad[0]])},"
                               f" golden {int(exp[bad[0]])} (count {c[bad[0]]}, tsum {t[bad[0]]})")
    assert got["info"] == list(range(len(windows))), got["info"]
    n_scans = sum(1 for w in windows if not w[3])
    assert done == [(CFG.pixels - 1, n % 2) for n in range(len(windows)) if not windows[n][3]]
    assert len(done) == n_scans and all(cleared), f"done pulses {done}, cleared {cleared}"


def test_one_bit_per_clock_and_stall_by_backpressure():
    rng = np.random.default_rng(3)
    windows = [(50, *make_window(rng, 50), False) for _ in range(2)]
    got, _, _ = run_scanner(windows, ScoreMode.TIME, 1)
    cyc = np.array(got["bits"].cycles)
    assert (np.diff(cyc) == 1).all(), f"gap of {np.diff(cyc).max()} clocks between bits"
    # A sink paused for long bursts: the bits are the same (checked against full rate).
    got2, _, _ = run_scanner(windows, ScoreMode.TIME, 1, snk=Pacing(0.05, 40, 5))
    assert got2["bits"].payloads == got["bits"].payloads


# ---- per-window time test ----------------------------------------------------------------------
TEST_CFG = PipelineConfig(width=16, height=12, per_window_test=True, floor_z=1.0)


def scan_record(cfg, mean_fx, coeffs):
    """The MeanUnit's record fields for ``coeffs`` (its contract, from the golden
    ``MeanUnit.time_test``): ``k_fx``, ``k_lo_fx`` and the small-count products."""
    g = GoldenMean(cfg)
    tt = g.time_test(mean_fx, coeffs)
    lo = tt.k_lo if tt.k_lo is not None else (cfg.k_min,) * (FLOOR_COUNTS + 1)
    rec = {"k_fx": tt.k_hi[FLOOR_COUNTS], "k_lo_fx": lo[FLOOR_COUNTS],
           "small_hi": [c * tt.k_hi[c - 1] for c in range(1, FLOOR_COUNTS + 1)],
           "small_lo": [c * lo[c - 1] for c in range(1, FLOOR_COUNTS + 1)],
           **{n: getattr(coeffs, n) for n in TEST_NAMES}}
    return rec, tt


def time_test_window(cfg, rng, mean_fx, coeffs):
    """count/tsum of a window around ``mean_fx``: every count 1..FLOOR_COUNTS + 1, saturated
    counts, zeros; pixel means spread over both sides of the thresholds, and exact ties."""
    P, F, tmax = cfg.pixels, cfg.frac_bits, (1 << cfg.time_bits) - 1
    count = rng.choice(np.r_[0, 1, 2, 3, 4, 5, 6, 17, cfg.count_max], P,
                       p=[.2, .12, .12, .12, .12, .06, .06, .05, .15])
    spread = rng.normal(0.0, 0.35, P) * (1 << (cfg.time_bits + F))
    tsum = np.clip(np.round(count * (mean_fx + spread) / (1 << F)), 0, count * tmax)
    _, tt = scan_record(cfg, mean_fx, coeffs)
    sel = np.minimum(np.maximum(count, 1), FLOOR_COUNTS + 1) - 1
    for ks, frac in ((tt.k_hi, 0.1), (tt.k_lo, 0.1)):
        if ks is None:
            continue
        prod = count * np.asarray(ks)[sel]
        pick = (prod % (1 << F) == 0) & (prod >= 0) & (count > 0) & (rng.random(P) < frac)
        tsum[pick] = prod[pick] >> F        # (tsum << F) == c * K(c): neither side passes
    return count.astype(np.int64), tsum.astype(np.int64)


@pytest.mark.parametrize("score", ["time", "time_or_count"])
def test_per_window_time_test_matches_golden(score):
    cfg = TEST_CFG.replace(score=score, count_min=5)
    rng = np.random.default_rng(40 + len(score))
    W, H = cfg.acc_width, cfg.acc_height
    one = 1 << (cfg.time_bits + cfg.frac_bits)
    # (two_sided, floor, clip): every combination of the bits, no clip, partial clips, a clip
    # that keeps one pixel, and ones that cover everything
    clips = [(0, 0, 0, 0), (3, 5, 2, 1), (0, W, 0, 0), (W - 1, 0, H - 1, 0), (5, 4, 0, H),
             (W // 2, W - W // 2, 0, 0), (1, 1, 1, 1), (0, 0, 4, 0)]
    windows, extra, tests = [], [], []
    for n in range(12):
        two, fl = n % 2, (n // 2) % 2
        left, right, top, bottom = clips[n % len(clips)]
        mean = int(rng.integers(0, ((1 << cfg.time_bits) - 1) << cfg.frac_bits))
        thr = int(rng.choice([0, one // 50, one // 10, one // 3, -one // 20,
                              int(rng.integers(cfg.thr_min, cfg.thr_max + 1))]))
        if n == 9:
            mean, thr = 0, cfg.thr_max            # every K clamped
        c = WindowCoeffs(thr_fx=thr, two_sided=two, floor=fl, clip_left=left,
                         clip_right=right, clip_top=top, clip_bottom=bottom)
        cfg.check_coeffs(c)
        rec, tt = scan_record(cfg, mean, c)
        count, tsum = time_test_window(cfg, rng, mean, c)
        windows.append((rec.pop("k_fx"), count, tsum, n == 5))
        extra.append(rec)
        tests.append(tt)
    got, done, cleared = run_scanner(windows, MODES[score], cfg.count_min,
                                     snk=Pacing(0.2, 12, 4), cfg=cfg, extra=extra)
    g = GoldenScanner(cfg)
    bits = np.array(got["bits"].payloads, dtype=bool)
    pos, n_set = 0, 0
    for n, ((k, c, t, empty), tt) in enumerate(zip(windows, tests)):
        if empty:
            continue
        exp = g.score(c.reshape(H, W), t.reshape(H, W), k, test=tt).ravel()
        plain = g.score(c.reshape(H, W), t.reshape(H, W), k).ravel()
        out = bits[pos:pos + cfg.pixels]
        pos += cfg.pixels
        n_set += int(exp.sum())
        bad = np.flatnonzero(out != exp)
        assert bad.size == 0, (
            f"{score} window {n} ({extra[n]}): pixel {bad[0]} (row {bad[0] // W}, col "
            f"{bad[0] % W}) bit {int(out[bad[0]])}, golden {int(exp[bad[0]])} (count "
            f"{c[bad[0]]}, tsum {t[bad[0]]})")
        if n in (1, 2, 3) and score == "time":
            # the low side, the floor and the clip each change bits (the test can fail)
            assert (exp != plain).any(), f"window {n}: the time test changes no bit"
    assert n_set > 0 and pos == bits.size
    assert got["info"] == list(range(len(windows)))
    assert len(done) == 11 and all(cleared)


def test_per_window_time_test_full_rate_and_backpressure():
    # one bit a clock with a sink that keeps up (no stage more than the plain test's), and
    # the same bits with long sink pauses
    cfg = TEST_CFG
    rng = np.random.default_rng(7)
    windows, extra = [], []
    for n in range(3):
        c = WindowCoeffs(thr_fx=300 * n, two_sided=1, floor=1, clip_left=n, clip_bottom=2)
        rec, _ = scan_record(cfg, 20_000, c)
        windows.append((rec.pop("k_fx"), *time_test_window(cfg, rng, 20_000, c), False))
        extra.append(rec)
    got, _, _ = run_scanner(windows, ScoreMode.TIME, 1, cfg=cfg, extra=extra)
    cyc = np.array(got["bits"].cycles)
    assert (np.diff(cyc) == 1).all(), f"gap of {np.diff(cyc).max()} clocks between bits"
    got2, _, _ = run_scanner(windows, ScoreMode.TIME, 1, snk=Pacing(0.05, 40, 5), cfg=cfg,
                             extra=extra)
    assert got2["bits"].payloads == got["bits"].payloads


def tiny_frames_back_to_back(cfg, record=scan_record, more=None):
    """16 windows of the frame of ``cfg``, records back to back at full rate, each window
    with other values (``record(cfg, mean, coeffs)`` gives the record fields and the golden
    test; ``more(rng, n)`` more coefficient fields of window ``n``), two of them empty: every
    bit as the golden Scanner's, every bank cleared."""
    w, h = cfg.width // cfg.binning, cfg.height // cfg.binning
    rng = np.random.default_rng(w * 10 + h)
    windows, extra, tests = [], [], []
    for n in range(16):
        mean = int(rng.integers(0, ((1 << cfg.time_bits) - 1) << cfg.frac_bits))
        c = WindowCoeffs(**{"thr_fx": int(rng.integers(0, cfg.thr_max // 4)),
                            "two_sided": n % 2, "floor": (n // 2) % 2,
                            "clip_left": int(n % 3 == 2), **(more(rng, n) if more else {})})
        cfg.check_coeffs(c)
        rec, tt = record(cfg, mean, c)
        # (two empty windows: the test's banks alternate with the window's index)
        windows.append((rec.pop("k_fx"), *time_test_window(cfg, rng, mean, c), n in (7, 8)))
        extra.append(rec)
        tests.append(tt)
    got, done, cleared = run_scanner(windows, ScoreMode.TIME, 1, cfg=cfg, extra=extra,
                                     src=None)
    g = GoldenScanner(cfg)
    exp = np.concatenate([g.score(c.reshape(h, w), t.reshape(h, w), k, test=tt).ravel()
                          for (k, c, t, empty), tt in zip(windows, tests) if not empty])
    out = np.array(got["bits"].payloads, dtype=bool)
    assert out.size == exp.size and exp.any() and not exp.all()
    bad = np.flatnonzero(out != exp)
    assert bad.size == 0, f"{w} x {h}: bit {bad[0]} ({bad.size} differ)"
    assert len(done) == 14 and all(cleared)


@pytest.mark.parametrize("shape", [(2, 1), (3, 1), (2, 2), (5, 1)])
def test_per_window_time_test_tiny_frames_back_to_back(shape):
    # Frames of fewer pixels than the read line: the windows' values sit in two slots by
    # window parity, so a scan start waits while a read of the window two back is in flight.
    tiny_frames_back_to_back(TEST_CFG.replace(width=shape[0], height=shape[1]))


def first_bit_latency(cfg) -> int:
    """Clocks from a one-record window's transfer to its first bit."""
    dut = Scanner(cfg)
    rec = layouts(cfg).scan_info.const({"k_fx": 5, "n": 1})
    cyc, got = [], {}

    async def producer(ctx):
        await stream_send(ctx, dut.i_info, [rec], cycles=cyc)

    async def sinks(ctx):
        ctx.set(dut.o_info.ready, 1)
        got["b"] = await stream_collect(ctx, dut.o_stream, count=1)

    run_simulation(dut, [producer, sinks], max_cycles=200, name="scanner_latency")
    return got["b"].cycles[0] - cyc[0]


def test_latency_unchanged_by_the_time_test():
    # the first bit as many clocks after the record's transfer on both kinds of configuration
    lat = [first_bit_latency(cfg) for cfg in (CFG, TEST_CFG)]
    assert lat[0] == lat[1], f"latency {lat[1]} with the time test, {lat[0]} without"
