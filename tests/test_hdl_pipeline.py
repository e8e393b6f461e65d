"""EventPipeline against GoldenPipeline.run over several windows of synthetic events.

Each case compares, per window: the index, the set pixels (row, col, raster order) and every
status field of golden.model.WindowStatus. The hardware-only counters (overflow, stalls) are
checked for their own invariants.
"""

import numpy as np
import pytest

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.types import Camera, make_events
from amaranth.hdl import ClockDomain, Module

from evcollide.hdl.codec import (coeff_word, decode_mask_words, event_words, expected_windows,
                                 tick_word)
from evcollide.hdl.layouts import MaskWordKind, ScoreMode, layouts
from evcollide.hdl.measure import simulate_pipeline, synthetic_events
from evcollide.hdl.pipeline import EventPipeline
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send
from evcollide.host.coeffs import quantise_coeffs, threshold_fx
from evcollide.sim.stimulus import CoeffPlan


def coeff_source(cfg, seed, rate=20.0, thr=0.2, extreme=()):
    """Realistic per-window coefficients (a pinhole camera, random rates); windows in
    ``extreme`` get the largest ``a`` and ``c`` (everything leaves the frame)."""
    rng = np.random.default_rng(seed)
    fp = cfg.warp.coord_frac
    cam = Camera(cfg.width, cfg.height, fx=0.9 * cfg.width, fy=0.9 * cfg.width,
                 cx=cfg.cx_fx / (1 << fp), cy=cfg.cy_fx / (1 << fp))
    cache = {}

    def coeffs(k, t_start):
        if k not in cache:
            if k in extreme:
                fa = cfg.warp.format("a")
                cache[k] = WindowCoeffs(a=fa.raw_max, c=fa.raw_max,
                                        thr_fx=threshold_fx(cfg, thr))
            else:
                w = rng.uniform(-rate, rate, 3)
                cache[k] = quantise_coeffs(cfg, w, cam, threshold_fx(cfg, thr))
        return cache[k]
    return coeffs


def compare(res, exp, label):
    assert len(res.windows) == len(exp), f"{label}: {len(res.windows)} windows, golden {len(exp)}"
    for g, e in zip(res.windows, exp):
        assert g.index == e.index, f"{label}: window {g.index}, golden {e.index}"
        if not np.array_equal(g.pixels, e.pixels):
            gs, es = set(map(tuple, g.pixels)), set(map(tuple, e.pixels))
            raise AssertionError(f"{label} window {e.index}: {len(g.pixels)} pixels, golden "
                                 f"{len(e.pixels)}; extra {sorted(gs - es)[:5]}, missing "
                                 f"{sorted(es - gs)[:5]}")
        for name, v in e.status.items():
            assert g.status[name] == v, \
                f"{label} window {e.index}: status {name} = {g.status[name]}, golden {v}"
        assert g.status["events_in"] == g.status["stored"] + g.status["dropped"]


CASES = {
    "time_or_count-open": dict(score="time_or_count", count_min=3, morphology="open"),
    "time-close_open": dict(score="time", morphology="close_open"),
    "time_and_count-none": dict(score="time_and_count", count_min=2, morphology="none"),
    # the default profile's chain with the support filter first
    "time-support1-close_open": dict(score="time", morphology="close_open", support=1),
    "count-support3-none": dict(score="count", morphology="none", support=3),
    "time-support1-open-rank12": dict(score="time", morphology="open", support=1,
                                      erode_rank=12),
    "count-close_open-rank9": dict(score="count", morphology="close_open", erode_rank=9),
}


@pytest.mark.parametrize("case", list(CASES))
def test_windows_match_golden(case):
    thr = 0.05 if case.startswith("time-") else 0.2
    cfg = PipelineConfig(width=16, height=12, window_us=2000, **CASES[case])
    ev = synthetic_events(cfg, 5, 100, seed=1, blob=6)
    coeffs = coeff_source(cfg, 3, thr=thr)
    res = simulate_pipeline(cfg, ev, coeffs, name=f"pipeline_{case}")
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, case)
    assert sum(len(e.pixels) for e in exp) > 0, "the case must produce some mask pixels"
    assert any(len(e.pixels) == 0 and e.status["events_in"] == 0 for e in exp), \
        "the case must contain an empty window"


def test_backpressure_idles_and_late_coefficients():
    cfg = PipelineConfig(width=16, height=12, window_us=2000, score="time_and_count",
                         count_min=2, morphology="none")
    ev = synthetic_events(cfg, 5, 80, seed=2, blob=6)
    coeffs = coeff_source(cfg, 4)
    # Output paused for bursts of up to two rows; random input idles; coefficients late.
    res = simulate_pipeline(cfg, ev, coeffs, src=Pacing(0.2, 4, 1),
                            snk=Pacing(0.1, 2 * cfg.acc_width, 2), csrc=Pacing(0.05, 80, 3),
                            name="pipeline_pacing")
    compare(res, expected_windows(cfg, ev, coeffs), "pacing")


def test_board_multipliers_equal_golden(monkeypatch):
    # The board's multipliers (MULT18X18D instances: the warp's products and the Scanner's
    # count * K with their output registers, the WindowClock's dt * M from the DSP's input
    # register) simulated through a behavioural model of the primitive, with stalls.
    import evcollide.hdl.dsp as dsp
    from evcollide.hdl.testbench import MULT18X18DModel
    made = []
    monkeypatch.setattr(dsp, "Instance",
                        lambda *a, **k: made.append(k["p_REG_INPUTA_CLK"]) or
                        MULT18X18DModel(*a, **k))
    cfg = PipelineConfig(width=16, height=12, window_us=2000, score="time_or_count",
                         count_min=2, morphology="close_open")
    ev = synthetic_events(cfg, 5, 80, seed=7, blob=6)
    coeffs = coeff_source(cfg, 4, thr=0.1)
    res = simulate_pipeline(cfg, ev, coeffs, src=Pacing(0.2, 4, 1), snk=Pacing(0.1, 20, 2),
                            name="pipeline_mult18x18d", mult_primitive="mult18x18d")
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, "mult18x18d")
    assert sum(len(e.pixels) for e in exp) > 0, "the case must produce some mask pixels"
    assert made.count("CLK0") == 1 and len(made) >= 10, f"DSP instances: {made}"


def test_out_of_frame_window_saturation_and_binning():
    # Binned 2x2 (32x24 sensor -> 16x12 cells); window 1 warps entirely out of frame; a hot
    # pixel saturates its count; bank blocks of 64 cells exercise the block multiplexers.
    cfg = PipelineConfig(width=32, height=24, binning=2, window_us=20_000, score="count",
                         count_min=2, morphology="open")
    ev = synthetic_events(cfg, 3, 120, seed=5, blob=10)
    W = cfg.window_us
    t0 = int(ev["t"][0])
    # Window 1: every event in the last tenth of the window, where the largest rate moves it
    # more than the frame.
    w1 = (ev["t"] >= t0 + W) & (ev["t"] < t0 + 2 * W)
    ev["t"][w1] = t0 + W + (9 * W) // 10 + (ev["t"][w1] - t0 - W) // 10
    n_hot = cfg.count_max + 20
    hot = make_events(np.full(n_hot, t0 + 2 * W + 100), np.full(n_hot, 7), np.full(n_hot, 9),
                      np.zeros(n_hot))
    ev = np.concatenate([ev, hot])
    ev = ev[np.argsort(ev["t"], kind="stable")]
    coeffs = coeff_source(cfg, 6, extreme=(1,))
    res = simulate_pipeline(cfg, ev, coeffs, lanes=((64, 18), (128, 16)),
                            name="pipeline_oof_sat")
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, "oof_sat")
    assert exp[1].status["out_of_frame"] == exp[1].status["events_in"] > 0
    assert exp[2].status["saturated"] > 0


def test_stalls_counted_when_windows_close_faster_than_scans():
    # Windows of a few events each, sent back to back: every close waits for the scan of the
    # previous window, and the wait is reported.
    cfg = PipelineConfig(width=16, height=12, window_us=1000, score="count", morphology="open")
    t = np.repeat(np.arange(6) * 1000 + 10, 4)
    rng = np.random.default_rng(7)
    ev = make_events(t, rng.integers(0, 16, t.size), rng.integers(0, 12, t.size), 0)
    res = simulate_pipeline(cfg, ev, WindowCoeffs(), name="pipeline_stalls")
    compare(res, expected_windows(cfg, ev, WindowCoeffs()), "stalls")
    stalls = [w.status["stalls"] for w in res.windows]
    assert all(s > 100 for s in stalls[1:]), f"stalls per window {stalls}"


def test_drop_mode_counts_every_event():
    # An always-ready input with a 4-entry FIFO and a slow sink: events are dropped, and
    # every event is either counted in or counted as an input overflow.
    cfg = PipelineConfig(width=16, height=12, window_us=1000, score="count", morphology="open")
    ev = synthetic_events(cfg, 4, 60, seed=8, blob=4)
    res = simulate_pipeline(cfg, ev, WindowCoeffs(), overflow="drop", input_fifo_depth=4,
                            snk=Pacing(0.6, 30, 9), name="pipeline_drop")
    total_in = sum(w.status["events_in"] for w in res.windows)
    total_ovf = sum(w.status["overflow"] for w in res.windows)
    assert total_ovf > 0, "the test must overflow the input FIFO"
    assert total_in + total_ovf == len(ev), f"{total_in} in + {total_ovf} dropped != {len(ev)}"
    for w in res.windows:
        assert w.status["events_in"] == w.status["stored"] + w.status["dropped"], w.status


def test_constructor_errors():
    cfg = PipelineConfig(width=16, height=12)
    with pytest.raises(ValueError, match=r"EventPipeline overflow must be one of stall, drop, "
                                         r"not 'lossy'"):
        EventPipeline(cfg, overflow="lossy")
    with pytest.raises(TypeError, match=r"EventPipeline config must be a PipelineConfig, not 3"):
        EventPipeline(3)
    with pytest.raises(ValueError, match=r"EventPipeline input_fifo_depth must be >= 2, not 1"):
        EventPipeline(cfg, input_fifo_depth=1)
    assert set(COEFF_NAMES) <= set(layouts(cfg).coeffs.members)


def test_reset_mid_window_restarts_clean():
    # Part of a window goes in (its cells are written), then a reset; the whole stream then
    # runs and must match the golden model exactly: no stale counts survive.
    cfg = PipelineConfig(width=16, height=12, window_us=2000, score="count", count_min=3,
                         morphology="none")
    ev = synthetic_events(cfg, 3, 80, seed=11, blob=5)
    W, t0 = cfg.window_us, int(ev["t"][0])
    n_win = int((int(ev["t"][-1]) - t0) // W) + 1
    words = event_words(cfg, ev) + [tick_word(cfg, t0 + n_win * W)]
    # Before the reset: ten events on one corner pixel in window 0 (stale counts there would
    # set that pixel, count_min = 3, and raise its count).
    pre = event_words(cfg, make_events(np.full(10, t0), np.full(10, 15), np.full(10, 11), 0))
    cw = [coeff_word(cfg, WindowCoeffs()) for _ in range(n_win)]
    dut = EventPipeline(cfg)
    m = Module()
    m.domains.sync = cd = ClockDomain("sync")
    m.submodules.dut = dut
    phase = {"reset": False}
    got = {}

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, pre)
        await ctx.tick().repeat(40)           # let the events reach the banks
        ctx.set(cd.rst, 1)
        await ctx.tick()
        ctx.set(cd.rst, 0)
        phase["reset"] = True
        await stream_send(ctx, dut.i_stream, words, Pacing(0.1, 3, 2))

    async def coeff_producer(ctx):
        await stream_send(ctx, dut.i_coeff, cw[:2])
        while not phase["reset"]:
            await ctx.tick()
        await stream_send(ctx, dut.i_coeff, cw)

    async def consumer(ctx):
        ctx.set(dut.score, ScoreMode.COUNT)
        ctx.set(dut.count_min, 3)
        early = 0
        while not phase["reset"]:
            ctx.set(dut.o_stream.ready, 1)
            _, _, v = await ctx.tick().sample(dut.o_stream.valid)
            early += v
        assert early == 0, f"{early} words before any window closed"
        n = [0]

        def until(p):
            n[0] += p.kind == MaskWordKind.MASK_PIXELS
            return n[0] == n_win
        got["t"] = await stream_collect(ctx, dut.o_stream, until=until)

    run_simulation(m, [producer, coeff_producer, consumer], max_cycles=30_000, name="reset")
    wins = decode_mask_words(cfg, [p.as_bits() for p in got["t"].payloads])
    res = type("R", (), {"windows": wins})
    compare(res, expected_windows(cfg, ev, WindowCoeffs()), "reset")


# ---- per-window lengths -----------------------------------------------------------------------

LENGTHS = (2000, 700, 1300, 700, 700, 2000, 1000, 1999, 700)


def length_source(cfg, seed, lengths=LENGTHS, thr=0.1, ranks=None):
    """coeff_source's sets with the window lengths of ``lengths`` in turn (and the erosion
    ranks of ``ranks``)."""
    from dataclasses import replace
    base = coeff_source(cfg, seed, thr=thr)
    return lambda k, t: replace(base(k, t), window_us=lengths[k % len(lengths)],
                                erode_rank=ranks[k % len(ranks)] if ranks else 0)


VAR_CFG = dict(width=16, height=12, window_us=2000, window_min_us=700, score="time_or_count",
               count_min=2, morphology="open", support=1, erode_rank=12)


@pytest.mark.parametrize("paced", [False, True])
def test_per_window_lengths_match_golden(paced):
    # Each coefficient set carries its window's length (700 to 2000 us here) and the
    # WindowClock closes each window on it, with tau scaled by that window's multiplier; with
    # pacing the coefficients come late and the output stalls, so the clock waits for
    # lengths after closes (the host's end tick is taken without one).
    cfg = PipelineConfig(**VAR_CFG)
    assert cfg.variable_windows and cfg.mult_bits > cfg.time_mult.bit_length()
    ev = synthetic_events(cfg, 6, 60, seed=3, blob=6)
    ev = ev[(ev["t"] < 4000) | (ev["t"] >= 6500)]       # windows 3 and 4 (700 us) are empty
    coeffs = length_source(cfg, 5)
    kw = dict(src=Pacing(0.2, 4, 1), snk=Pacing(0.1, 20, 2), csrc=Pacing(0.3, 60, 3)) \
        if paced else {}
    res = simulate_pipeline(cfg, ev, coeffs, name=f"pipeline_lengths_{paced}", **kw)
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, "per-window lengths")
    assert len(exp) > 8 and sum(len(e.pixels) for e in exp) > 0
    assert any(e.status["events_in"] == 0 for e in exp), "the case must hold an empty window"


def test_per_window_lengths_on_board_multipliers(monkeypatch):
    # tau = dt * M with M the window's (a register) through the DSP's input registers
    import evcollide.hdl.dsp as dsp
    from evcollide.hdl.testbench import MULT18X18DModel
    monkeypatch.setattr(dsp, "Instance", MULT18X18DModel)
    cfg = PipelineConfig(**VAR_CFG)
    ev = synthetic_events(cfg, 6, 60, seed=4, blob=6)
    coeffs = length_source(cfg, 6, lengths=(700, 2000, 900))
    res = simulate_pipeline(cfg, ev, coeffs, src=Pacing(0.2, 4, 1), name="pipeline_lengths_dsp",
                            mult_primitive="mult18x18d")
    compare(res, expected_windows(cfg, ev, coeffs), "per-window lengths, mult18x18d")


def test_per_window_lengths_are_checked():
    cfg = PipelineConfig(**VAR_CFG)
    with pytest.raises(ValueError, match=r"^window_us must be in \[700, 2000\], not 600$"):
        cfg.check_coeffs(WindowCoeffs(window_us=600))
    fixed = PipelineConfig(width=16, height=12, window_us=2000)
    with pytest.raises(ValueError, match=r"window_us must be 0 or 2000 \(this configuration"):
        fixed.check_coeffs(WindowCoeffs(window_us=700))
    assert fixed.replace(window_us=3000).window_min_us == 3000
    with pytest.raises(ValueError, match=r"warp_origin_us must be <= 699"):
        PipelineConfig(**{**VAR_CFG, "warp_origin_us": 1000})


@pytest.mark.parametrize("paced", [False, True])
def test_per_window_lengths_and_ranks_match_golden(paced):
    # the modes' rotating windows erode 12 of 16, the still ones 8: each set carries its
    # window's rank, which reaches the chain's rank erosion with the window's frame
    cfg = PipelineConfig(**{**VAR_CFG, "erode_rank": 8, "per_window_rank": True})
    ev = synthetic_events(cfg, 6, 60, seed=8, blob=6)
    coeffs = length_source(cfg, 9, ranks=(8, 12, 5, 15, 1, 10))
    kw = dict(src=Pacing(0.2, 4, 1), snk=Pacing(0.1, 20, 2), csrc=Pacing(0.3, 60, 3)) \
        if paced else {}
    res = simulate_pipeline(cfg, ev, coeffs, name=f"pipeline_ranks_{paced}", **kw)
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, "per-window ranks")
    assert len({coeffs(k, 0).erode_rank for k in range(len(exp))}) >= 5
    assert sum(len(e.pixels) for e in exp) > 0


# ---- per-window time tests --------------------------------------------------------------------

#: (two_sided, floor, clip_left, clip_right, clip_top, clip_bottom) of the windows in turn: none,
#: each part alone, partial clips, a clip of everything, all together
TESTS = ((0, 0, 0, 0, 0, 0), (1, 0, 0, 0, 0, 0), (0, 1, 0, 0, 0, 0), (1, 1, 3, 2, 1, 4),
         (0, 0, 0, 0, 6, 0), (1, 1, 16, 0, 0, 0), (0, 1, 8, 8, 0, 0), (1, 0, 0, 5, 0, 12),
         (1, 1, 1, 1, 1, 1), (0, 0, 2, 0, 0, 3), (1, 1, 0, 0, 0, 0))


def time_test_source(cfg, seed, tests=TESTS, **kw):
    """length_source's sets with the time tests of ``tests`` in turn."""
    from dataclasses import replace
    from evcollide.golden.config import TEST_NAMES
    base = length_source(cfg, seed, **kw)
    return lambda k, t: replace(base(k, t), **dict(zip(TEST_NAMES, tests[k % len(tests)])))


@pytest.mark.parametrize("paced", [False, True])
def test_per_window_time_tests_match_golden(paced):
    # the modes' hardware with per-window time tests: each set carries its window's length,
    # rank, sides, floor and view clip; with pacing the coefficients come late, the input
    # idles and the output stalls
    cfg = PipelineConfig(**{**VAR_CFG, "erode_rank": 8, "per_window_rank": True,
                            "per_window_test": True, "floor_z": 1.0})
    ev = synthetic_events(cfg, 8, 60, seed=8, blob=6)
    coeffs = time_test_source(cfg, 9, ranks=(8, 12, 5, 15, 1, 10), thr=0.05)
    kw = dict(src=Pacing(0.2, 4, 1), snk=Pacing(0.1, 20, 2), csrc=Pacing(0.3, 60, 3)) \
        if paced else {}
    res = simulate_pipeline(cfg, ev, coeffs, name=f"pipeline_tests_{paced}", **kw)
    exp = expected_windows(cfg, ev, coeffs)
    compare(res, exp, "per-window time tests")
    assert len(exp) > len(TESTS) and sum(len(e.pixels) for e in exp) > 0
    # the time tests change masks (so a hardware that ignored them would fail)
    from dataclasses import replace
    plain = expected_windows(cfg, ev, lambda k, t: replace(coeffs(k, t), two_sided=0, floor=0,
                                                            clip_left=0, clip_right=0,
                                                            clip_top=0, clip_bottom=0))
    assert sum(not np.array_equal(e.pixels, p.pixels) for e, p in zip(exp, plain)) >= 3


def test_per_window_time_tests_on_board_multipliers(monkeypatch):
    # count * K_lo in a second MULT18X18D beside count * K (K_lo -1 on one-sided windows)
    import evcollide.hdl.dsp as dsp
    from evcollide.hdl.testbench import MULT18X18DModel
    monkeypatch.setattr(dsp, "Instance", MULT18X18DModel)
    cfg = PipelineConfig(**{**VAR_CFG, "per_window_test": True, "floor_z": 1.0})
    ev = synthetic_events(cfg, 6, 60, seed=5, blob=6)
    coeffs = time_test_source(cfg, 7, thr=0.05)
    res = simulate_pipeline(cfg, ev, coeffs, src=Pacing(0.2, 4, 1), name="pipeline_tests_dsp",
                            mult_primitive="mult18x18d")
    compare(res, expected_windows(cfg, ev, coeffs), "per-window time tests, mult18x18d")


#: The edge reference on a small frame: per-window lengths (800 to 2000 us), ranks and time
#: tests, as the cocotb case ``top_16x12_edge``.
EDGE_CFG = PipelineConfig(width=16, height=12, window_us=2000, window_min_us=800,
                          morphology="open", erode_rank=8, per_window_rank=True, support=1,
                          per_window_test=True, floor_z=1.0, edge_ref=True)


def edge_fifo_run(depth=None, seed=0):
    """The edge configuration on clusters of events with long gaps between them (each gap
    closes a run of empty windows back to back), the coefficient sets offered as fast as they
    are taken and the output stalled for up to 1500 clocks at a time (``depth``: the edge
    FIFO's, default the pipeline's). Returns the result, the expected windows and ``seen``:
    the highest level of the edge FIFO and its tail and head FIFOs together (``max``) and of
    the edge FIFO alone (``max_fifo``), the clocks on which the fork's side of the edge path
    (the tail) was full while the WarpUnit's coefficient side was ready (``full_ready``) and
    the pipeline (``dut``)."""
    cfg = EDGE_CFG
    rng = np.random.default_rng(seed)
    # per cluster 40 events anywhere and 80 late ones in a 5 x 4 blob (mask pixels)
    t, x, y = [], [], []
    for t0 in (1000, 21_000, 22_000, 46_000):
        t += [t0 + rng.integers(0, 300, 40), t0 + rng.integers(500, 700, 80)]
        x += [rng.integers(0, 16, 40), rng.integers(5, 10, 80)]
        y += [rng.integers(0, 12, 40), rng.integers(4, 8, 80)]
    t, x, y = (np.concatenate(v) for v in (t, x, y))
    order = np.argsort(t, kind="stable")
    ev = make_events(t[order], x[order], y[order], rng.integers(0, 2, t.size))
    plan = CoeffPlan(cfg, 5)
    full = EventPipeline.EDGE_FIFO_DEPTH if depth is None else depth
    seen = {"max": 0, "max_fifo": 0, "full_ready": 0, "dut": None}

    async def probe(ctx, dut):
        # every clock: the FIFOs' levels and whether the WarpUnit's coefficient side is ready
        seen["dut"] = dut
        pr = dut.edge_probe
        while True:
            _, _, level, tail, head, tail_ready, ready = await ctx.tick().sample(
                pr["level"], pr["tail_level"], pr["head_level"], pr["tail_ready"],
                pr["warp_ready"])
            seen["max"] = max(seen["max"], level + tail + head)
            seen["max_fifo"] = max(seen["max_fifo"], level)
            seen["full_ready"] += int(not tail_ready and ready)

    res = simulate_pipeline(cfg, ev, plan, snk=Pacing(0.02, 1500, seed + 1),
                            edge_fifo_depth=depth, monitors=[probe],
                            name=f"pipeline_edge_fifo_{full}")
    return res, expected_windows(cfg, ev, plan), seen


def test_edge_fifo_never_holds_up_the_coefficients():
    # The edge FIFO and its tail and head FIFOs (the edge reference's fields beside the
    # records) reach their bound, the windows held by the WarpUnit, the Accumulator and the
    # MeanUnit (9), and the fork's side of them is never full while the WarpUnit could take
    # a set; every window equals the golden model's.
    res, exp, seen = edge_fifo_run()
    dut = seen["dut"]
    compare(res, exp, "edge FIFO")
    assert len(exp) > 30 and sum(len(e.pixels) for e in exp) > 0
    assert EventPipeline.EDGE_FIFO_DEPTH > dut.edge_bound == 9
    assert seen["max"] == dut.edge_bound, seen
    assert seen["full_ready"] == 0, seen


@pytest.mark.parametrize("depth", [3, 4])
def test_edge_fifo_bound_is_tight(depth):
    # The same run with the edge FIFO at the bound less its tail's three and head's two (4:
    # the three full together only while the WarpUnit's buffers are both loaded) and one
    # entry below it, where the check above fails (the tail is full while the WarpUnit could
    # take a set: it would hold up the coefficient input). The windows equal the golden
    # model's either way.
    res, exp, seen = edge_fifo_run(depth)
    compare(res, exp, f"edge FIFO of {depth}")
    dut = seen["dut"]
    assert seen["max_fifo"] == depth
    need = dut.edge_bound - dut.EDGE_TAIL_DEPTH - dut.EDGE_HEAD_DEPTH
    assert need == 4 and (seen["full_ready"] > 0) == (depth < need), seen
