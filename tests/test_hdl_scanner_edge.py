"""Scanner with the edge reference (``PipelineConfig.edge_ref``) against golden.model.Scanner:
the strip pixels' levels from the displacement lines, their own K', testability, windows
with and without it, both sides, the floor; one bit a clock and backpressure."""

import numpy as np
import pytest

from evcollide.golden.config import EDGE_D_FRAC, EDGE_D_SHIFT, PipelineConfig, WindowCoeffs
from evcollide.golden.model import MeanUnit as GoldenMean
from evcollide.golden.model import Scanner as GoldenScanner
from evcollide.golden.params import FLOOR_COUNTS
from evcollide.hdl.layouts import ScoreMode
from evcollide.hdl.testbench import Pacing

from test_hdl_scanner import (MODES, TEST_CFG, first_bit_latency, run_scanner, scan_record,
                              time_test_window, tiny_frames_back_to_back)

EDGE_CFG = PipelineConfig(width=40, height=30, per_window_test=True, floor_z=1.0,
                          edge_ref=True)
SIDES = ("left", "right", "top", "bottom")
ONE = 1 << (EDGE_D_FRAC + EDGE_D_SHIFT)        # one pixel of d0 / dd


def edge_record(cfg, mean_fx, coeffs):
    """The record fields of ``coeffs`` (scan_record's) and the edge reference's: its fields
    and the MeanUnit's ``edge_thr``; with the golden TimeTest."""
    rec, tt = scan_record(cfg, mean_fx, coeffs)
    thr = int(coeffs.thr_fx)
    table = cfg.floor_table if coeffs.floor else (thr,) * FLOOR_COUNTS
    rec.update({n: getattr(coeffs, n) for n in cfg.test_names})
    rec["edge_thr"] = [max(thr, int(f)) for f in table]
    rec["mean_fx"] = int(mean_fx)
    rec["thr_fx"] = thr
    return rec, GoldenMean(cfg).time_test(mean_fx, coeffs)


def random_edges(rng, cfg, n):
    """Edge lines of window ``n``: most borders leave with a strip of 2 to 20 px, some
    tilted so the strip grows, shrinks or ends along the border, some move inwards."""
    out = {"edge_ref": int(n % 5 != 3)}
    for s in SIDES:
        along = cfg.acc_height if s in ("left", "right") else cfg.acc_width
        d = float(rng.choice([rng.uniform(2, 20), rng.uniform(-6, 0), 0.0],
                             p=[0.7, 0.2, 0.1]))
        slope = float(rng.choice([0.0, rng.uniform(-1, 1) * 12 / along]))
        if n == 7:                       # at the fields' limit: a strip wider than the frame
            d, slope = 127.0, 0.0
        out[f"edge_{s}_d0"] = int(round(d * ONE)) + int(rng.integers(0, 1 << EDGE_D_SHIFT))
        out[f"edge_{s}_dd"] = int(round(slope * ONE))
    return out


def edge_windows(cfg, rng, count):
    windows, extra, tests = [], [], []
    W, H = cfg.acc_width, cfg.acc_height
    one = 1 << (cfg.time_bits + cfg.frac_bits)
    clips = [(8, 6, 5, 4), (12, 0, 0, 9), (0, 10, 7, 0), (3, 3, 3, 3), (0, 0, 0, 0),
             (W, 0, 0, 0), (20, 19, 14, 15)]
    for n in range(count):
        two, fl = n % 2, (n // 2) % 2
        left, right, top, bottom = clips[n % len(clips)]
        mean = int(rng.integers(0, ((1 << cfg.time_bits) - 1) << cfg.frac_bits))
        thr = int(rng.choice([0, one // 50, one // 10, one // 3, -one // 20,
                              int(rng.integers(cfg.thr_min, cfg.thr_max + 1))]))
        if n == 9:
            mean, thr = 0, cfg.thr_max
        c = WindowCoeffs(thr_fx=thr, two_sided=two, floor=fl, clip_left=left,
                         clip_right=right, clip_top=top, clip_bottom=bottom,
                         **random_edges(rng, cfg, n))
        cfg.check_coeffs(c)
        rec, tt = edge_record(cfg, mean, c)
        cnt, tsum = time_test_window(cfg, rng, mean, c)
        windows.append((rec.pop("k_fx"), cnt, tsum, n == 5))
        extra.append(rec)
        tests.append(tt)
    return windows, extra, tests


def golden_bits(cfg, windows, tests):
    g = GoldenScanner(cfg)
    H, W = cfg.acc_height, cfg.acc_width
    return [g.score(c.reshape(H, W), t.reshape(H, W), k, test=tt).ravel()
            for (k, c, t, empty), tt in zip(windows, tests) if not empty]


@pytest.mark.parametrize("score", ["time", "time_and_count"])
def test_edge_reference_matches_golden(score):
    cfg = EDGE_CFG.replace(score=score, count_min=3)
    rng = np.random.default_rng(90 + len(score))
    windows, extra, tests = edge_windows(cfg, rng, 14)
    got, done, cleared = run_scanner(windows, MODES[score], cfg.count_min,
                                     snk=Pacing(0.2, 12, 4), cfg=cfg, extra=extra)
    bits = np.array(got["bits"].payloads, dtype=bool)
    exp = golden_bits(cfg, windows, tests)
    assert bits.size == sum(e.size for e in exp)
    pos, strip_set, changed = 0, 0, 0
    g = GoldenScanner(cfg)
    H, W = cfg.acc_height, cfg.acc_width
    live = [(n, w) for n, w in enumerate(windows) if not w[3]]
    for (n, (k, c, t, _)), e in zip(live, exp):
        out = bits[pos:pos + e.size]
        pos += e.size
        bad = np.flatnonzero(out != e)
        assert bad.size == 0, (
            f"{score} window {n}: pixel {bad[0]} (row {bad[0] // W}, col {bad[0] % W}) bit "
            f"{int(out[bad[0]])}, golden {int(e[bad[0]])} ({bad.size} differ; count "
            f"{c[bad[0]]}, tsum {t[bad[0]]})")
        tt = tests[n]
        if tt.edge is not None:
            # the edge reference passes strip pixels the clip alone drops (it can fail)
            plain = g.score(c.reshape(H, W), t.reshape(H, W), k,
                            test=type(tt)(tt.k_hi, tt.k_lo, tt.clip)).ravel()
            changed += int((plain != e).sum())
            strip_set += int((e & ~plain).sum())
    assert changed > 50 and strip_set > 20, (changed, strip_set)
    assert len(done) == 13 and all(cleared)


def test_edge_reference_full_rate_and_backpressure():
    """One bit a clock with a sink that keeps up (the deeper FIFO covers the longer test),
    and the same bits with long sink pauses."""
    cfg = EDGE_CFG
    rng = np.random.default_rng(3)
    windows, extra, tests = edge_windows(cfg, rng, 4)
    got, _, _ = run_scanner(windows, ScoreMode.TIME, 1, cfg=cfg, extra=extra)
    cyc = np.array(got["bits"].cycles)
    assert (np.diff(cyc) == 1).all(), f"gap of {np.diff(cyc).max()} clocks between bits"
    exp = np.concatenate(golden_bits(cfg, windows, tests))
    assert (np.array(got["bits"].payloads, dtype=bool) == exp).all()
    got2, _, _ = run_scanner(windows, ScoreMode.TIME, 1, snk=Pacing(0.05, 40, 5), cfg=cfg,
                             extra=extra)
    assert got2["bits"].payloads == got["bits"].payloads


@pytest.mark.parametrize("shape", [(2, 1), (3, 2)])
def test_edge_reference_tiny_frames_back_to_back(shape):
    # (the slots of test_hdl_scanner's tiny frames, with the edge reference's values in them)
    cfg = EDGE_CFG.replace(width=shape[0], height=shape[1])
    tiny_frames_back_to_back(cfg, record=edge_record, more=lambda rng, n: {
        **random_edges(rng, cfg, n), "clip_left": int(n % 3 != 0), "clip_bottom": int(n % 4 == 1)})


def test_edge_reference_latency():
    """Six clocks more than the clip-only test from the record to the first bit: four for
    the strip pixel's K' before its products, two for its level's division, which takes
    longer than the bank's read (``Scanner._edge_level_stages``); at one bit a clock (the
    full-rate test)."""
    from evcollide.hdl.bank import BANK_LATENCY
    from evcollide.hdl.scanner import Scanner
    extra = Scanner(EDGE_CFG)._edge_level_stages() - BANK_LATENCY
    assert extra == 2
    lat = [first_bit_latency(cfg) for cfg in (TEST_CFG, EDGE_CFG)]
    assert lat[1] == lat[0] + 4 + extra, lat
