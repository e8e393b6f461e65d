"""golden.model, block by block: hand-computed cases, edges, and the fast paths against the
readable ones (the RTL tests feed the same inputs to each block and its twin)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from evcollide.golden.config import COEFF_NAMES, PRESETS, PipelineConfig, WindowCoeffs
from evcollide.golden.model import (Accumulator, Dilate4x4, Erode4x4, GoldenPipeline,
                                    MaskOutput, MeanUnit, Scanner, WarpUnit, WindowClock,
                                    rshift_round)
from evcollide.golden.types import empty_events, make_events

KERNEL = np.ones((4, 4), np.uint8)


def first_diff(a: np.ndarray, b: np.ndarray, what: str) -> str:
    bad = np.flatnonzero(np.asarray(a).ravel() != np.asarray(b).ravel())
    if bad.size == 0:
        return f"{what}: equal"
    i = int(bad[0])
    return f"{what}[{i}]: {np.asarray(a).ravel()[i]} != {np.asarray(b).ravel()[i]}"


# ---- rounding -----------------------------------------------------------------------------------

def test_rshift_round_ties_up():
    v = np.array([-6, -5, -4, -3, -2, -1, 0, 1, 2, 3, 5, 6, 7], dtype=np.int64)
    got = rshift_round(v, 2)            # v / 4 to nearest, ties toward +inf
    want = np.array([-1, -1, -1, -1, 0, 0, 0, 0, 1, 1, 1, 2, 2])
    assert np.array_equal(got, want), first_diff(got, want, "rshift_round")
    assert rshift_round(5, 0) == 5 and rshift_round(5, -2) == 20
    assert rshift_round(-(1 << 40) - (1 << 9), 10) == -(1 << 30)  # -2**30 - 0.5 -> -2**30


# ---- WindowClock --------------------------------------------------------------------------------

def test_window_clock_edges():
    cfg = PipelineConfig.davis240(time_bits=10)
    clock = WindowClock(cfg)
    t0 = 1_000_003
    t = np.array([t0, t0 + 9_999, t0 + 10_000, t0 + 29_999, t0 + 30_000])
    assert clock.window_index(t, t0).tolist() == [0, 0, 1, 2, 3]
    assert clock.window_start(3, t0) == t0 + 30_000
    dt = clock.dt(np.array([t0, t0 + 9_999]), t0)
    assert dt.tolist() == [0, 9_999]
    assert clock.tau(dt).tolist() == [0, 1023]
    with pytest.raises(ValueError, match=r"^events\[1\]\.t = 1010003 us must lie in the window "
                                         r"\[1000003, 1010003\) us$"):
        clock.dt(np.array([t0, t0 + 10_000]), t0)
    with pytest.raises(ValueError, match=r"^t\[0\] = 5 us must be >= t_origin 6 us$"):
        clock.window_index(np.array([5]), 6)


def test_window_clock_windows_include_empty():
    clock = WindowClock(PipelineConfig.davis240())
    t = np.array([100, 105, 10_099, 10_100, 40_100, 40_100])
    t0, bounds = clock.windows(t)
    assert t0 == 100
    # windows: [100, 10100) holds 3, [10100, 20100) 1, two empty, [40100, 50100) 2
    assert np.diff(bounds).tolist() == [3, 1, 0, 0, 2]
    t0, bounds = clock.windows(t, t_origin_us=0)
    assert np.diff(bounds).tolist() == [2, 2, 0, 0, 2]
    with pytest.raises(ValueError, match=r"^timestamps must be non-decreasing, not t\[2\] = 3 "
                                         r"us after t\[1\] = 4 us$"):
        clock.windows(np.array([1, 4, 3]))
    assert np.diff(clock.windows(np.zeros(0, np.int64))[1]).size == 0


# ---- WarpUnit -----------------------------------------------------------------------------------

def random_coeffs(cfg: PipelineConfig, rng, scale: float, thr: int = 0) -> WindowCoeffs:
    """Coefficients drawn up to ``scale`` of each format's range (scale 1: anywhere)."""
    raws = {}
    for n in COEFF_NAMES:
        f = cfg.warp.format(n)
        raws[n] = int(rng.integers(int(f.raw_min * scale), int(f.raw_max * scale) + 1))
    return WindowCoeffs(**raws, thr_fx=thr)


def events_xyd(cfg, rng, n):
    return (rng.integers(0, cfg.width, n).astype(np.uint16),
            rng.integers(0, cfg.height, n).astype(np.uint16),
            rng.integers(0, cfg.window_us, n))


@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("order", [1, 2, 3])
def test_warp_fast_path_equals_spec_path(preset, order):
    """The chunked in-place path and the readable (trace) path are the same function, on
    realistic and on extreme coefficients (anywhere in their formats, so the clamp acts)."""
    cfg = PipelineConfig.preset(preset, warp_order=order)
    wu = WarpUnit(cfg)
    rng = np.random.default_rng(order)
    x, y, dt = events_xyd(cfg, rng, 20_000)
    dt[:2] = (0, cfg.window_us - 1)
    x[:4], y[:4] = (0, cfg.width - 1, 0, cfg.width - 1), (0, 0, cfg.height - 1, cfg.height - 1)
    bounds = cfg.warp_bounds()
    top = WindowCoeffs(**{n: cfg.warp.format(n).raw_max for n in COEFF_NAMES})
    for scale in (0.02, 0.3, 1.0, "max"):
        c = top if scale == "max" else random_coeffs(cfg, rng, scale)
        fast = wu.warp(x, y, dt, c)
        spec = wu.warp(x, y, dt, c, trace=True)
        assert np.array_equal(fast.x, spec.x), first_diff(fast.x, spec.x, f"x scale {scale}")
        assert np.array_equal(fast.y, spec.y), first_diff(fast.y, spec.y, f"y scale {scale}")
        assert np.array_equal(fast.addr, spec.addr), first_diff(fast.addr, spec.addr, "addr")
        assert fast.out_of_frame == spec.out_of_frame
        for name, v in spec.trace.items():
            bits, bound = bounds[name]
            got = int(np.abs(v).max())
            assert got <= bound, f"{preset} order {order}: |{name}| = {got} > bound {bound}"
        if scale == "max" and order == 3:   # every coefficient at its top: the clamp acts
            lx, ly = cfg.stage_limit
            hits = sum(int(np.count_nonzero(np.abs(spec.trace[f"{a}{j}"]) == lim))
                       for a, lim in (("X", lx), ("Y", ly)) for j in (2, 3))
            assert hits > 0, f"{preset}: the stage-point clamp never acted"


def test_warp_identity_and_small_chunks():
    cfg = PipelineConfig.davis240()
    wu = WarpUnit(cfg)
    rng = np.random.default_rng(0)
    x, y, dt = events_xyd(cfg, rng, 1000)
    r = wu.warp(x, y, dt, WindowCoeffs(thr_fx=7))
    assert np.array_equal(r.x, x) and np.array_equal(r.y, y) and r.out_of_frame == 0
    assert np.array_equal(r.addr, y.astype(np.int64) * 240 + x)
    traced = wu.warp(x, y, dt, WindowCoeffs(), trace=True)
    assert np.array_equal(traced.x, x) and np.array_equal(traced.y, y)
    c = random_coeffs(cfg, rng, 0.05)
    a = wu._integrate_fast(x, y, dt, c, chunk=7)
    b = wu._integrate_fast(x, y, dt, c)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    e = wu.warp(x[:0], y[:0], dt[:0], c)
    assert e.x.size == 0 and e.addr.size == 0 and e.out_of_frame == 0


@pytest.mark.parametrize("order, divisor", [(1, 1), (2, 1), (3, 6)])
def test_warp_constant_flow_hand_computed(order, divisor):
    """Only ``a`` = 2**-s px/us (the largest power of two its format holds): a constant flow,
    so every order gives x' = x - dt * divisor / 2**s rounded to nearest with ties up;
    dt * divisor = 2**(s-1) is the tie x - 0.5 -> x."""
    cfg = PipelineConfig.davis240(warp_order=order)
    fmt = cfg.warp.a
    s = 1 - fmt.int_bits
    a_raw = 1 << (fmt.frac_bits - s)
    assert fmt.fits(a_raw) and not fmt.fits(2 * a_raw)
    wu = WarpUnit(cfg)
    h = 1 << (s - 1)
    x = np.array([100, 100, 100, 100, 100, 0, 239], dtype=np.uint16)
    y = np.full(7, 50, dtype=np.uint16)
    if divisor == 1:   # displacements 0, 0.5 - 2**-s, 0.5 (tie), 0.5 + 2**-s, 1.5 (tie), 100
        dt = np.array([0, h - 1, h, h + 1, 3 * h, h, 200 * h])
        r = wu.warp(x, y, dt, WindowCoeffs(a=a_raw))
        assert r.x.tolist() == [100, 100, 100, 99, 99, 0, 139], (order, r.x.tolist())
    else:
        dt = np.array([0, h // 6, h // 6 + 1, 3 * h // 6 + 1, 200 * h // 6, h // 6, 7])
        r = wu.warp(x, y, dt, WindowCoeffs(a=a_raw))
    # x' = floor((x * 2**s - divisor * dt + 2**(s-1)) / 2**s), exact integers
    want = ((x.astype(np.int64) << s) - divisor * dt + h) >> s
    assert r.x.tolist() == want.tolist(), (order, r.x.tolist(), want.tolist())
    assert r.y.tolist() == [50] * 7
    assert r.in_frame.tolist() == [True] * 7
    traced = wu.warp(x, y, dt, WindowCoeffs(a=a_raw), trace=True)
    assert traced.x.tolist() == r.x.tolist()


def test_warp_out_of_frame_and_binning():
    cfg = PipelineConfig.davis346(binning=4)    # 86 x 65 cells: columns 344, 345 have none
    wu = WarpUnit(cfg)
    assert (cfg.acc_width, cfg.acc_height) == (86, 65)
    x = np.array([0, 3, 4, 343, 344, 345, 100], dtype=np.uint16)
    y = np.array([0, 3, 4, 259, 0, 0, 7], dtype=np.uint16)
    r = wu.warp(x, y, np.zeros(7, np.int64), WindowCoeffs())
    assert r.in_frame.tolist() == [True, True, True, True, False, False, True]
    assert r.out_of_frame == 2
    assert r.addr.tolist() == [0, 0, 86 + 1, 64 * 86 + 85, 1 * 86 + 25]
    # a flow to the right of 2**-s px/us (x' = x - displacement): 100 px at the largest dt
    fmt = cfg.warp.a
    s = 1 - fmt.int_bits
    dt = (100 << s) // 6                          # RK3: the field is 6 * a
    xx = np.arange(346, dtype=np.uint16)
    r2 = wu.warp(xx, np.full(346, 10, np.uint16), np.full(346, dt),
                 WindowCoeffs(a=1 << (fmt.frac_bits - s)))
    want = np.arange(346) - 100                   # dt * 6 / 2**s = 100 - 4/2**s: rounds to 100
    assert r2.x.tolist() == want.tolist()
    assert r2.out_of_frame == 100 and r2.addr.size == 246
    assert r2.in_frame.tolist() == [False] * 100 + [True] * 246
    assert r2.addr.tolist() == (10 // 4 * 86 + np.arange(246) // 4).tolist()


def test_warp_rejects_bad_inputs():
    wu = WarpUnit(PipelineConfig.davis240())
    with pytest.raises(ValueError, match=r"^y must be a 1-D integer array of 2 values, not "
                                         r"float64 of shape \(2,\)$"):
        wu.warp(np.array([1, 2]), np.array([1.0, 2.0]), np.array([0, 0]), WindowCoeffs())
    with pytest.raises(ValueError, match="^coefficient p must fit"):
        wu.warp(np.array([1]), np.array([1]), np.array([0]), WindowCoeffs(p=1 << 40))


# ---- Accumulator --------------------------------------------------------------------------------

def test_accumulator_saturation_hand_computed():
    cfg = PipelineConfig.davis240(count_bits=4)
    acc = Accumulator(cfg)
    tau = np.arange(100, 120)                    # 20 events on pixel 7: first 15 count
    r = acc.accumulate(0, np.full(20, 7), tau)
    assert r.saturated == 5 and r.stored.tolist() == [True] * 15 + [False] * 5
    assert int(acc.count[0][7]) == 15 and int(acc.tsum[0][7]) == sum(range(100, 115))
    assert acc.touched(0).tolist() == [7]
    # The totals take the saturated events too (the window's mean is its events' own).
    assert acc.totals(0) == (20, sum(range(100, 120))) and acc.stored(0) == 15
    assert acc.totals(1) == (0, 0) and int(acc.count[1].sum()) == 0
    # Later events of the saturated pixel add nothing to it, others still accumulate.
    r = acc.accumulate(0, np.array([7, 8, 7]), np.array([1, 2, 3]))
    assert r.saturated == 2 and r.stored.tolist() == [False, True, False]
    assert acc.totals(0) == (23, sum(range(100, 120)) + 6) and acc.stored(0) == 16
    count, tsum = acc.images(0)
    assert count.shape == (180, 240) and int(count[0, 7]) == 15 and int(tsum[0, 8]) == 2
    acc.clear(0)
    assert acc.totals(0) == (0, 0) and acc.stored(0) == 0 and int(acc.count[0].max()) == 0


def test_accumulator_totals_stop_when_full():
    """N stops at 2**n_bits - 1 and S with it (the first events of the window, in order),
    within a call and across calls; the pixels go on as before."""
    cfg = PipelineConfig(width=4, height=2, count_bits=2, time_bits=4, window_us=1000)
    assert cfg.n_bits == (8 * 3).bit_length() == 5          # N stops at 31
    acc = Accumulator(cfg)
    addr = np.arange(40) % 8
    tau = np.arange(40) % 16
    r = acc.accumulate(0, addr[:20], tau[:20])
    assert acc.totals(0) == (20, int(tau[:20].sum())) and r.saturated == 0
    r = acc.accumulate(0, addr[20:], tau[20:])
    assert acc.totals(0) == (31, int(tau[:31].sum()))
    assert r.saturated == 40 - 24 and acc.stored(0) == 24
    split = Accumulator(cfg)
    split.accumulate(0, addr, tau)
    assert split.totals(0) == acc.totals(0) and split.stored(0) == 24


def test_accumulator_bursts_order_and_chunks():
    """Interleaved bursts on two pixels; the stored set depends on the order (the first 15 of
    each pixel), and splitting the stream into calls changes nothing."""
    cfg = PipelineConfig.davis240(count_bits=4)
    rng = np.random.default_rng(1)
    addr = rng.choice(np.array([5, 9, 300]), 200, p=[0.45, 0.45, 0.1])
    tau = rng.integers(0, 1024, 200)
    one = Accumulator(cfg)
    r1 = one.accumulate(1, addr, tau)
    for a in (5, 9, 300):
        idx = np.flatnonzero(addr == a)[:15]
        assert int(one.count[1][a]) == idx.size, a
        assert int(one.tsum[1][a]) == int(tau[idx].sum()), f"tsum of pixel {a}"
    assert r1.saturated == 200 - sum(min(15, int(np.sum(addr == a))) for a in (5, 9, 300))
    split = Accumulator(cfg)
    sat = 0
    for lo, hi in ((0, 1), (1, 60), (60, 61), (61, 200)):
        sat += split.accumulate(1, addr[lo:hi], tau[lo:hi]).saturated
    assert sat == r1.saturated
    assert np.array_equal(split.count[1], one.count[1])
    assert np.array_equal(split.tsum[1], one.tsum[1])
    assert sorted(split.touched(1).tolist()) == sorted(one.touched(1).tolist()) == [5, 9, 300]
    assert split.totals(1) == one.totals(1)
    rev = Accumulator(cfg)
    rev.accumulate(1, addr[::-1], tau[::-1])
    assert int(rev.tsum[1][5]) == int(tau[np.flatnonzero(addr == 5)[-15:]].sum())


def test_accumulator_errors_and_empty():
    acc = Accumulator(PipelineConfig.davis240())
    r = acc.accumulate(0, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert r.saturated == 0 and acc.totals(0) == (0, 0)
    with pytest.raises(ValueError, match=r"^addr\[1\] must be in \[0, 43200\), not 43200$"):
        acc.accumulate(0, np.array([0, 43200]), np.array([0, 0]))
    with pytest.raises(ValueError, match=r"^tau\[0\] must be in \[0, 2\*\*11\), not 2048$"):
        acc.accumulate(0, np.array([0]), np.array([2048]))
    with pytest.raises(ValueError, match="^bank must be 0 or 1, not 2$"):
        acc.accumulate(2, np.array([0]), np.array([0]))


# ---- MeanUnit -----------------------------------------------------------------------------------

def test_mean_unit():
    cfg = PipelineConfig.davis240(time_bits=10)   # T = 10, F = 4
    mu = MeanUnit(cfg)
    assert mu.compute(3, 10, 0) == (53, 53)     # floor(10 * 16 / 3)
    assert mu.compute(3, 10, 3277) == (53, 3330)
    assert mu.compute(0, 0, 3277) == (0, 3277)  # empty window
    assert mu.compute(1, 1023, 16384) == (16368, 16383)   # clamped to 2**(T+F) - 1
    assert mu.compute(1, 0, -16384) == (0, -1)            # clamped to -1
    with pytest.raises(ValueError, match="^totals must satisfy 0 <= S <= N"):
        mu.compute(1, 1024, 0)
    with pytest.raises(ValueError, match=r"^thr_fx must be in \[-16384, 16384\], not 16385$"):
        mu.compute(1, 0, 16385)


def test_mean_unit_time_test():
    """The per-window time test's K values (T = 10, F = 4: one window = 16384): the floor's
    table rounds z / sqrt(12 c) * 16384 for c = 1..4; a window with the floor tests a pixel of
    c events against max(thr_fx, table[c - 1]); K_lo mirrors K_hi about the mean."""
    cfg = PipelineConfig(3, 2, time_bits=10, per_window_test=True, floor_z=1.0)
    assert cfg.floor_table == (4730, 3344, 2731, 2365)
    mu = MeanUnit(cfg)
    t = mu.time_test(8000, WindowCoeffs(thr_fx=2458, two_sided=1, floor=1, clip_left=2))
    assert t.k_hi == (12730, 11344, 10731, 10458, 10458)
    assert t.k_lo == (3270, 4656, 5269, 5542, 5542)
    assert t.clip == (2, 0, 0, 0)
    t = mu.time_test(8000, WindowCoeffs(thr_fx=2458))
    assert t.k_hi == (10458,) * 5 and t.k_lo is None
    # clamped as K_fx: [-1, 2**(T+F) - 1]
    t = mu.time_test(1000, WindowCoeffs(thr_fx=16000, two_sided=1))
    assert t.k_hi == (16383,) * 5 and t.k_lo == (-1,) * 5
    assert MeanUnit(PipelineConfig(3, 2, time_bits=10)).time_test(
        8000, WindowCoeffs(thr_fx=2458)) is None


def test_per_window_test_coefficients_are_checked():
    plain = PipelineConfig(3, 2, time_bits=10)
    with pytest.raises(ValueError, match=r"^two_sided must be 0 \(this configuration has no "
                                         r"per-window time test\), not 1$"):
        plain.check_coeffs(WindowCoeffs(two_sided=1))
    cfg = PipelineConfig(3, 2, time_bits=10, per_window_test=True)
    assert cfg.floor_table == (0, 0, 0, 0)
    with pytest.raises(ValueError, match=r"^floor must be 0 \(this configuration has no floor"):
        cfg.check_coeffs(WindowCoeffs(floor=1))
    with pytest.raises(ValueError, match=r"^clip_left must be in \[0, 3\], not 4$"):
        cfg.check_coeffs(WindowCoeffs(clip_left=4))
    with pytest.raises(ValueError, match=r"^two_sided must be 0 or 1, not 2$"):
        cfg.check_coeffs(WindowCoeffs(two_sided=2))
    with pytest.raises(ValueError, match="^floor_z needs per_window_test"):
        PipelineConfig(3, 2, floor_z=1.0)


# ---- Scanner ------------------------------------------------------------------------------------

@pytest.mark.parametrize("two_sided, floor, clip, want", [
    (1, 1, (0, 0, 0, 0), [[1, 0, 1, 0], [1, 1, 0, 0]]),
    (1, 0, (0, 0, 0, 0), [[1, 1, 1, 0], [1, 1, 0, 1]]),
    (0, 1, (0, 0, 0, 0), [[1, 0, 0, 0], [1, 1, 0, 0]]),
    (0, 0, (0, 0, 0, 0), [[1, 1, 0, 0], [1, 1, 0, 1]]),
    (1, 1, (1, 0, 0, 1), [[0, 0, 1, 0], [0, 0, 0, 0]]),
    (1, 1, (0, 2, 1, 0), [[0, 0, 0, 0], [1, 1, 0, 0]]),
    (1, 1, (4, 0, 0, 0), [[0, 0, 0, 0], [0, 0, 0, 0]]),
])
def test_scanner_per_window_test(two_sided, floor, clip, want):
    """Mean tau 500 (mean_fx 8000), thr_fx 2458 (0.15 of the window), floor z = 1 (T = 10, F
    = 4). Pixels (count, tsum) and why: (1, 900): 14400 > 12730 passes high with or without
    the floor; (1, 700): 11200 passes 10458 but not the floor's 12730; (2, 300): 4800 below
    2 * 4656 = 9312 (the floor's K_lo) and 2 * 5542: the low side only; (5, 2500): at the
    mean; (5, 3500): 56000 > 5 * 10458; (4, 2720): 43520 > 4 * 10458 (the table's 2365 is
    below thr); (0, 0): empty; (3, 1990): 31840 passes 3 * 10458 = 31374, not 3 * 10731."""
    cfg = PipelineConfig(4, 2, time_bits=10, per_window_test=True, floor_z=1.0)
    count = np.array([[1, 1, 2, 5], [5, 4, 0, 3]], np.int32)
    tsum = np.array([[900, 700, 300, 2500], [3500, 2720, 0, 1990]], np.int32)
    coeffs = WindowCoeffs(thr_fx=2458, two_sided=two_sided, floor=floor, clip_left=clip[0],
                          clip_right=clip[1], clip_top=clip[2], clip_bottom=clip[3])
    test = MeanUnit(cfg).time_test(8000, cfg.check_coeffs(coeffs))
    sc = Scanner(cfg)
    got = sc.score(count, tsum, 10458, test=test)
    assert got.astype(int).tolist() == want
    touched = np.flatnonzero(count)[::-1]
    assert (sc.score(count, tsum, 10458, touched, test) == got).all()
    # the one-sided K of the plain test gives the same bits as a test without floor and sides
    if (two_sided, floor, clip) == (0, 0, (0, 0, 0, 0)):
        assert (sc.score(count, tsum, 10458) == got).all()


@pytest.mark.parametrize("score, want", [
    ("time", [[False, True, False], [False, False, True]]),
    ("count", [[False, True, True], [True, True, False]]),
    ("time_and_count", [[False, True, False], [False, False, False]]),
    ("time_or_count", [[False, True, True], [True, True, True]]),
])
def test_scanner_modes(score, want):
    """K_fx = 100 (a mean tau of 6.25 with F = 4), count_min = 2. Pixels (count, tsum):
    (0, 0) empty; (2, 120) passes both; (3, 15): 240 > 300 no, count yes; (2, 0): count only;
    (4, 25): 400 > 400 is a tie, so no, count yes; (1, 7): 112 > 100 yes, count no."""
    cfg = PipelineConfig(3, 2, score=score, count_min=2, time_bits=10)
    count = np.array([[0, 2, 3], [2, 4, 1]], np.int32)
    tsum = np.array([[0, 120, 15], [0, 25, 7]], np.int32)
    got = Scanner(cfg).score(count, tsum, 100)
    assert got.tolist() == want, (score, got.tolist())


def test_scanner_tie_and_clear():
    cfg = PipelineConfig(2, 1, time_bits=10)
    sc = Scanner(cfg)
    count = np.array([[4, 4]], np.int32)
    tsum = np.array([[25, 26]], np.int32)       # 25*16 = 400 = 4*100: tie -> clear
    assert sc.score(count, tsum, 100).tolist() == [[False, True]]
    assert sc.score(np.zeros((1, 2), np.int32), np.zeros((1, 2), np.int32), -1).tolist() == [
        [False, False]]                          # count 0 never passes the time test
    acc = Accumulator(cfg)
    acc.accumulate(1, np.array([0, 1, 1]), np.array([5, 6, 7]))
    c, t, m = sc.scan(acc, 1, 0)
    assert c.tolist() == [[1, 2]] and t.tolist() == [[5, 13]] and m.tolist() == [[True, True]]
    assert int(acc.count[1].max()) == 0 and acc.totals(1) == (0, 0)
    with pytest.raises(ValueError, match=r"^K_fx must be in \[-1, 16383\], not -2$"):
        sc.score(c, t, -2)


# ---- morphology against OpenCV ------------------------------------------------------------------

@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("mode", ["open", "close_open", "none"])
def test_morphology_stages_equal_cv2(preset, mode):
    cfg = PipelineConfig.preset(preset, morphology=mode)
    gp = GoldenPipeline(cfg)
    rng = np.random.default_rng(len(preset))
    for density in (0.03, 0.5, 0.9):
        m = rng.random((cfg.acc_height, cfg.acc_width)) < density
        got = m
        for stage in gp.morphology:
            got = stage(got)
        u = m.astype(np.uint8)
        if mode == "open":
            want = cv2.morphologyEx(u, cv2.MORPH_OPEN, KERNEL)
        elif mode == "close_open":
            want = cv2.morphologyEx(cv2.morphologyEx(u, cv2.MORPH_CLOSE, KERNEL),
                                    cv2.MORPH_OPEN, KERNEL)
        else:
            want = u
        assert np.array_equal(got, want.astype(bool)), first_diff(got, want, f"{mode} {density}")
    e = rng.random((cfg.acc_height, cfg.acc_width)) < 0.5
    assert np.array_equal(Erode4x4()(e), cv2.erode(e.astype(np.uint8), KERNEL).astype(bool))
    assert np.array_equal(Dilate4x4()(e), cv2.dilate(e.astype(np.uint8), KERNEL).astype(bool))


# ---- MaskOutput ---------------------------------------------------------------------------------

def test_mask_output_words_and_pixels():
    rng = np.random.default_rng(2)
    m = rng.random((7, 13)) < 0.3
    for wb in (8, 16, 32, 64):
        words = MaskOutput.pack_words(m, wb)
        assert words.dtype.itemsize * 8 == wb and words.size == -(-91 // wb)
        bits = np.unpackbits(words.view(np.uint8), bitorder="little")[:91]
        assert np.array_equal(bits.astype(bool), m.ravel()), f"word_bits {wb}"
    px = MaskOutput.set_pixels(m)
    rr, cc = np.nonzero(m)
    assert np.array_equal(px[:, 0], rr) and np.array_equal(px[:, 1], cc)
    with pytest.raises(ValueError, match="^word_bits must be 8, 16, 32 or 64, not 12$"):
        MaskOutput.pack_words(m, 12)
    mo = MaskOutput(PipelineConfig.davis240(status_bits=8))
    st = mo.status(3, 1000, 300, 2, 698, 5000, 7, 9, m)
    assert (st.events_in, st.out_of_frame, st.dropped, st.mask_pixels) == (255, 255, 255,
                                                                          int(m.sum()))


# ---- GoldenPipeline ------------------------------------------------------------------------------

def test_pipeline_empty_window_and_all_out_of_frame():
    cfg = PipelineConfig.davis240()
    gp = GoldenPipeline(cfg)
    w = gp.process_window(empty_events(), 4, 40_000, WindowCoeffs(thr_fx=3277))
    assert not w.mask.any() and not w.score_mask.any() and int(w.count.sum()) == 0
    s = w.status
    assert (s.window, s.events_in, s.stored, s.dropped, s.mean_fx, s.k_fx) == (4, 0, 0, 0, 0,
                                                                              3277)
    # A flow of 1/4 px/us (field a = 6 * a_raw for RK3) over dt >= 2000 us moves every event
    # by >= 3000 px: all out of frame.
    fa = cfg.warp.a.frac_bits
    c = WindowCoeffs(a=cfg.warp.a.raw_max, thr_fx=0)
    n = 500
    rng = np.random.default_rng(3)
    ev = make_events(np.sort(rng.integers(5000, 10_000, n)) + 40_000,
                     rng.integers(0, 100, n), rng.integers(0, 180, n), np.zeros(n))
    assert (cfg.warp.a.raw_max * 6 * 5000) >> fa > 100   # every x' = x - disp < 0
    w = gp.process_window(ev, 4, 40_000, c)
    assert (w.status.out_of_frame, w.status.stored, w.status.dropped) == (n, 0, n)
    assert not w.mask.any()


def test_pipeline_window_edges_and_errors():
    cfg = PipelineConfig.davis240(score="count", morphology="none", time_bits=10)
    gp = GoldenPipeline(cfg)
    ev = make_events([0, 9_999, 9_999], [1, 2, 2], [1, 1, 1], [0, 1, 0])
    w = gp.process_window(ev, 0, 0, WindowCoeffs())
    assert int(w.count[1, 2]) == 2 and int(w.time_sum[1, 2]) == 2 * 1023 and w.mask[1, 1]
    assert w.status.stored == 3 and w.status.time_total == 2046
    late = make_events([0, 10_000], [1, 1], [1, 1], [0, 0])
    with pytest.raises(ValueError, match=r"^events\[1\]\.t = 10000 us must lie in the window "
                                         r"\[0, 10000\) us$"):
        gp.process_window(late, 0, 0, WindowCoeffs())
    unsorted = make_events([5, 3], [1, 1], [1, 1], [0, 0])
    with pytest.raises(ValueError, match=r"^timestamps must be non-decreasing"):
        gp.process_window(unsorted, 0, 0, WindowCoeffs())
    wide = make_events([5], [240], [1], [0])
    with pytest.raises(ValueError, match=r"^events\[0\]\.x = 240 must be < 240"):
        gp.process_window(wide, 0, 0, WindowCoeffs())
    with pytest.raises(ValueError, match="^events must be a 1-D EVENT_DTYPE array"):
        gp.process_window(np.zeros(3), 0, 0, WindowCoeffs())


def test_pipeline_run_banks_and_empty_windows():
    cfg = PipelineConfig.davis240(score="count", morphology="none")
    gp = GoldenPipeline(cfg)
    t = np.array([0, 5, 10_000, 35_000, 35_001])
    ev = make_events(t, [3, 3, 4, 5, 5], [0, 0, 0, 0, 0], [1, 1, 1, 1, 1])
    seen = []
    out = list(gp.run(ev, lambda k, ts: (seen.append((k, ts)), WindowCoeffs())[1]))
    assert seen == [(0, 0), (1, 10_000), (2, 20_000), (3, 30_000)]
    assert [w.status.events_in for w in out] == [2, 1, 0, 2]
    assert [int(w.count.sum()) for w in out] == [2, 1, 0, 2]
    assert out[3].count[0, 5] == 2 and out[2].mask.sum() == 0
    acc = gp.accumulator                             # both banks cleared by the scanner
    assert int(acc.count[0].sum()) == int(acc.count[1].sum()) == 0
    assert acc.touched(0).size == acc.touched(1).size == 0
    tr = gp.process_window(ev[:2], 0, 0, WindowCoeffs(), trace=True)
    assert tr.warp is not None and "X0" in tr.warp.trace


@pytest.mark.parametrize("score", ["time", "count", "time_and_count", "time_or_count"])
def test_scanner_touched_subset_equals_full_frame(score):
    """The Scanner computes only pixels with events; the full-frame formula agrees, with and
    without the Accumulator's touched list (in any order)."""
    cfg = PipelineConfig(37, 23, score=score, count_min=3)
    rng = np.random.default_rng(7)
    count = np.where(rng.random((23, 37)) < 0.4, rng.integers(1, 16, (23, 37)), 0)
    tsum = (rng.random((23, 37)) * count * 2047).astype(np.int64)
    sc = Scanner(cfg)
    for k in (-1, 0, 5000, 16_000, 32_767):
        c, t = count.astype(np.int64), tsum
        t_ok = (c > 0) & ((t << cfg.frac_bits) > c * k)
        c_ok = c >= 3
        want = {"time": t_ok, "count": c_ok, "time_and_count": t_ok & c_ok,
                "time_or_count": t_ok | c_ok}[score]
        got = sc.score(count.astype(np.uint8), tsum.astype(np.uint16), k)
        assert np.array_equal(got, want), first_diff(got, want, f"{score} K={k}")
        touched = rng.permutation(np.flatnonzero(count))
        got2 = sc.score(count.astype(np.uint8), tsum.astype(np.uint16), k, touched)
        assert np.array_equal(got2, want), first_diff(got2, want, f"{score} K={k} touched")


def test_accumulator_memory_types_and_take():
    cfg = PipelineConfig.hd_bin4(count_bits=5)   # C = 5, T = 11: uint8 count, uint16 tsum
    acc = Accumulator(cfg)
    assert acc.count[0].dtype == np.uint8 and acc.tsum[0].dtype == np.uint16
    addr = np.array([7, 7, 9] + [11] * 40)
    tau = np.full(43, 2047)
    r = acc.accumulate(0, addr, tau)
    assert r.saturated == 40 - 31
    count, tsum, touched = acc.take(0)
    assert int(count.ravel()[11]) == 31 and int(tsum.ravel()[11]) == 31 * 2047 == 63_457
    assert sorted(touched.tolist()) == [7, 9, 11]
    assert int(acc.count[0].max()) == 0 and acc.totals(0) == (0, 0)
    assert acc.touched(0).size == 0
