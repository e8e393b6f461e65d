"""MeanUnit against golden.model.MeanUnit: the division, the threshold and the clamp, and the
per-window time test's values (``MeanUnit.time_test``)."""

import numpy as np
import pytest

from evcollide.golden.config import TEST_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.model import MeanUnit as GoldenMean
from evcollide.golden.params import FLOOR_COUNTS
from evcollide.hdl.layouts import layouts
from evcollide.hdl.mean_unit import MeanUnit
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send


def run_paced(cfg, recs, name):
    """The MeanUnit of ``cfg`` on the window records ``recs``, both sides paused at random;
    ``{"t": the collected output}``."""
    dut = MeanUnit(cfg)
    got = {}

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, recs, Pacing(0.3, 5, 1))

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=len(recs),
                                        pacing=Pacing(0.3, 5, 2))

    run_simulation(dut, [producer, consumer], max_cycles=40 * len(recs) + 100, name=name)
    return got


@pytest.mark.parametrize("binning", [1, 2])
def test_mean_and_k_match_golden(binning):
    cfg = PipelineConfig(width=16, height=12, binning=binning)
    lay = layouts(cfg)
    rng = np.random.default_rng(binning)
    tmax = (1 << cfg.time_bits) - 1
    nmax = cfg.pixels * cfg.count_max
    cases = [(0, 0, 0), (0, 0, cfg.thr_min), (0, 0, cfg.thr_max), (1, 0, 0), (1, tmax, 0),
             (nmax, nmax * tmax, 0), (nmax, 0, cfg.thr_min), (nmax, nmax * tmax, cfg.thr_max),
             (3, 2, 5), (7, 7 * tmax - 1, -3)]
    for _ in range(30):
        n = int(rng.integers(1, nmax + 1))
        cases.append((n, int(rng.integers(0, n * tmax + 1)),
                      int(rng.integers(cfg.thr_min, cfg.thr_max + 1))))
    recs = [lay.window_info.const({"window": k, "n": n, "s": s, "thr_fx": thr,
                                   "empty": int(n == 0), "events_in": k + 1})
            for k, (n, s, thr) in enumerate(cases)]
    got = run_paced(cfg, recs, "mean")
    g = GoldenMean(cfg)
    for k, ((n, s, thr), p) in enumerate(zip(cases, got["t"].payloads)):
        mean, kfx = g.compute(n, s, thr)
        assert (int(p.mean_fx), int(p.k_fx)) == (mean, kfx), \
            f"case {k} (N={n}, S={s}, thr={thr}): mean_fx, k_fx = {int(p.mean_fx)}, " \
            f"{int(p.k_fx)}, golden {mean}, {kfx}"
        assert (int(p.window), int(p.events_in), int(p.n)) == (k, k + 1, n), f"case {k} fields"


def test_latency_one_division():
    cfg = PipelineConfig(width=16, height=12)
    lay = layouts(cfg)
    dut = MeanUnit(cfg)
    rec = lay.window_info.const({"n": 5, "s": 77, "thr_fx": 0})
    got = {}
    cyc = []

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, [rec], cycles=cyc)

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=1)

    run_simulation(dut, [producer, consumer], max_cycles=200, name="mean_latency")
    assert got["t"].cycles[0] - cyc[0] == dut.latency == cfg.mean_bits + 2, \
        f"latency {got['t'].cycles[0] - cyc[0]}"


@pytest.mark.parametrize("floor_z", [1.0, 0.0])
def test_time_test_values_match_golden(floor_z):
    # k_lo_fx and c * K(c) of c = 1..4 on both sides, against MeanUnit.time_test: thresholds
    # below, at and above the floor's, both clamps, one- and two-sided, floor on and off
    cfg = PipelineConfig(width=16, height=12, per_window_test=True, floor_z=floor_z)
    lay = layouts(cfg)
    rng = np.random.default_rng(int(floor_z) + 5)
    tmax = (1 << cfg.time_bits) - 1
    nmax = cfg.pixels * cfg.count_max
    W, H = cfg.acc_width, cfg.acc_height
    table = cfg.floor_table
    thrs = [0, cfg.thr_min, cfg.thr_max, -1, 1, *table, *(f - 1 for f in table),
            *(f + 1 for f in table)]
    cases = []
    for k in range(60):
        n = 0 if k == 7 else nmax if k == 8 else int(rng.integers(1, nmax + 1))
        s_tot = int(rng.integers(0, n * tmax + 1)) if k % 5 else (n * tmax if k % 2 else 0)
        thr = thrs[k] if k < len(thrs) else int(rng.integers(cfg.thr_min, cfg.thr_max + 1))
        clip = [int(rng.integers(0, W + 1)), int(rng.integers(0, W + 1)),
                int(rng.integers(0, H + 1)), int(rng.integers(0, H + 1))]
        c = WindowCoeffs(thr_fx=thr, two_sided=int(rng.integers(0, 2)),
                         floor=int(rng.integers(0, 2)) if floor_z else 0,
                         **dict(zip(TEST_NAMES[2:], clip)))
        cfg.check_coeffs(c)
        cases.append((n, s_tot, c))
    recs = [lay.window_info.const({"window": k, "n": n, "s": s_tot, "thr_fx": c.thr_fx,
                                   "empty": int(n == 0),
                                   **{f: getattr(c, f) for f in TEST_NAMES}})
            for k, (n, s_tot, c) in enumerate(cases)]
    got = run_paced(cfg, recs, f"mean_test_{floor_z}")
    g = GoldenMean(cfg)
    n_floor = 0
    for k, ((n, s_tot, c), p) in enumerate(zip(cases, got["t"].payloads)):
        mean, kfx = g.compute(n, s_tot, c.thr_fx)
        tt = g.time_test(mean, c)
        assert (int(p.mean_fx), int(p.k_fx)) == (mean, kfx), f"case {k}: mean_fx, k_fx"
        assert tt.k_hi[FLOOR_COUNTS] == kfx
        for f in TEST_NAMES:
            assert int(p[f]) == getattr(c, f), f"case {k}: {f} = {int(p[f])}, not passed on"
        if n == 0:
            continue      # an empty window is not scanned: its time test is not used
        lo = tt.k_lo if tt.k_lo is not None else (cfg.k_min,) * (FLOOR_COUNTS + 1)
        exp = {"k_lo_fx": lo[FLOOR_COUNTS],
               "small_hi": [cc * tt.k_hi[cc - 1] for cc in range(1, FLOOR_COUNTS + 1)],
               "small_lo": [cc * lo[cc - 1] for cc in range(1, FLOOR_COUNTS + 1)]}
        out = {"k_lo_fx": int(p.k_lo_fx),
               "small_hi": [int(p.small_hi[j]) for j in range(FLOOR_COUNTS)],
               "small_lo": [int(p.small_lo[j]) for j in range(FLOOR_COUNTS)]}
        assert out == exp, f"case {k} (N={n}, S={s_tot}, {c}): {out}, golden {exp}"
        n_floor += len(set(tt.k_hi)) > 1
    # the floor raises some small-count K above the plain one (or none without a floor)
    assert (n_floor > 0) == bool(floor_z), n_floor


def test_latency_unchanged_by_the_time_test():
    cfg = PipelineConfig(width=16, height=12, per_window_test=True, floor_z=2.0)
    dut = MeanUnit(cfg)
    rec = layouts(cfg).window_info.const({"n": 5, "s": 77, "thr_fx": 0, "floor": 1})
    got, cyc = {}, []

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, [rec], cycles=cyc)

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=1)

    run_simulation(dut, [producer, consumer], max_cycles=200, name="mean_latency_test")
    assert got["t"].cycles[0] - cyc[0] == dut.latency == cfg.mean_bits + 2
    assert int(got["t"].payloads[0].small_hi[0]) == cfg.floor_table[0] + 77 * 16 // 5
