"""golden.config: validation, presets, derived widths, the tau bound and the memory budget."""

from __future__ import annotations

import re

import numpy as np
import pytest

from evcollide.golden.config import (COEFF_NAMES, LFE5U_85F_EBR, PRESETS, CoeffFormat,
                                     PipelineConfig, WarpFormat, WindowCoeffs)
from evcollide.golden.model import WindowClock
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera


# ---- validation: exact messages ---------------------------------------------------------------

@pytest.mark.parametrize("kw, message", [
    (dict(width=0), "width must be >= 1, not 0"),
    (dict(width=240.0), "width must be an integer, not 240.0"),
    (dict(binning=3), "binning must be 1, 2, 4 or 8, not 3"),
    (dict(window_us=0), "window_us must be >= 1, not 0"),
    (dict(time_bits=0), "time_bits must be >= 1, not 0"),
    (dict(count_bits=0), "count_bits must be >= 1, not 0"),
    (dict(frac_bits=-1), "frac_bits must be >= 0, not -1"),
    (dict(score="mean"), "score must be one of time, count, time_and_count, time_or_count, "
                         "not 'mean'"),
    (dict(morphology="opening"), "morphology must be one of open, close_open, none, "
                                 "not 'opening'"),
    (dict(count_min=64), "count_min must be <= 63, not 64"),
    (dict(count_min=0), "count_min must be >= 1, not 0"),
    (dict(cx_fx=-1), "cx_fx must be >= 0, not -1"),
    (dict(time_shift=0), "time_shift must make tau = (dt * M) >> SHIFT < 2**11 for dt < 10000 "
                         "(2**(SHIFT+T+1) > W*(W-1)), not 0"),
    (dict(warp="rk3"), "warp must be a WarpFormat, not 'rk3'"),
])
def test_config_errors(kw, message):
    base = dict(width=240, height=180)
    base.update(kw)
    with pytest.raises(ValueError) as e:
        PipelineConfig(**base)
    assert str(e.value) == message


def test_preset_errors():
    with pytest.raises(ValueError, match="^preset must be one of davis240, davis346, hd_bin4, "
                                         "hd, not 'vga'$"):
        PipelineConfig.preset("vga")
    with pytest.raises(ValueError, match="^unknown PipelineConfig field 'colour'"):
        PipelineConfig.davis240(colour=1)
    with pytest.raises(ValueError, match="^warp_order must match warp.order 3, not 2$"):
        PipelineConfig.davis240(warp=PipelineConfig.davis240().warp, warp_order=2)


def test_format_errors():
    with pytest.raises(ValueError, match="^warp order must be 1, 2, 3 or 4, not 5$"):
        WarpFormat.design(240, 180, 10_000, order=5)
    with pytest.raises(ValueError, match="^int_bits must be >= -9, not -10$"):
        CoeffFormat(-10, 10)
    wf = PipelineConfig.davis240().warp
    with pytest.raises(ValueError, match="^vel_frac must be >= coord_frac \\+ 1 = 7, not 6$"):
        WarpFormat(6, wf.a, wf.b, wf.c, wf.d, wf.p, wf.q, wf.g_frac, 6)
    with pytest.raises(ValueError, match="^coefficient must be one of a, b, c, d, p, q, "
                                         "not 'e'$"):
        wf.format("e")


def test_coeff_format_ranges():
    f = CoeffFormat(-8, 24)
    assert f.width == 17
    assert (f.raw_min, f.raw_max) == (-(1 << 16), (1 << 16) - 1)
    assert f.max_value < 2.0 ** -8 <= f.max_value + f.lsb
    assert f.fits(f.raw_max) and f.fits(f.raw_min)
    assert not f.fits(f.raw_max + 1) and not f.fits(f.raw_min - 1)


def test_check_coeffs_messages():
    cfg = PipelineConfig.davis240()
    fa = cfg.warp.a
    with pytest.raises(ValueError, match=f"^coefficient a must fit signed {fa.width} bits"):
        cfg.check_coeffs(WindowCoeffs(a=fa.raw_max + 1))
    with pytest.raises(ValueError, match="^thr_fx must be in \\[-32768, 32768\\], not 32769$"):
        cfg.check_coeffs(WindowCoeffs(thr_fx=32769))
    with pytest.raises(ValueError, match="^b must be an integer, not 0.5$"):
        WindowCoeffs(b=0.5)


# ---- presets and derived values ---------------------------------------------------------------

def test_presets():
    for name, (w, h, b) in PRESETS.items():
        cfg = PipelineConfig.preset(name)
        assert (cfg.width, cfg.height, cfg.binning, cfg.name) == (w, h, b, name)
        assert (cfg.acc_width, cfg.acc_height) == (w // b, h // b), name
        assert cfg.count_bits == {"davis240": 6, "davis346": 4, "hd_bin4": 6, "hd": 10}[name], name
        assert cfg.sum_bits == cfg.count_bits + cfg.time_bits, name
        assert cfg.warp_order == 3, name
    hd4 = PipelineConfig.hd_bin4()
    assert (hd4.acc_width, hd4.acc_height, hd4.pixels) == (320, 180, 57_600)
    assert PipelineConfig.davis346().pixels == 89_960


def test_memory_budget():
    """DESIGN.md's table (C = 4, T = 10: 18 bits a pixel), the defaults (T = 11, and C = 5
    binned) and the LFE5U-85F verdicts."""
    want = {"davis240": (1_555_200, 86), "davis346": (3_238_560, 176), "hd": (33_177_600, 1800)}
    for name, (bits, ebr) in want.items():
        m = PipelineConfig.preset(name, count_bits=4, time_bits=10).memory()
        assert m["bits_per_pixel"] == 18, name
        assert (m["both_banks_bits"], m["ebr_banks"]) == (bits, ebr), (name, m)
        assert m["ebr_total"] == ebr + 2, (name, m)
        assert m["fits_lfe5u_85f"] == (ebr + 2 <= LFE5U_85F_EBR), name
    m4 = PipelineConfig.hd_bin4(count_bits=4, time_bits=10).memory()
    assert (m4["ebr_banks"], m4["fits_lfe5u_85f"]) == (114, True), m4
    # C = 4, T = 11: 19 bits = an 18-bit lane plus a 1-bit lane; C = 5 binned: 21 = 18 + 2 + 1.
    for name, lanes, banks in (("davis240", ((1024, 18), (16384, 1)), 92),
                               ("davis346", ((1024, 18), (16384, 1)), 188),
                               ("hd_bin4", ((1024, 18), (8192, 2), (16384, 1)), 138)):
        m = PipelineConfig.preset(name, count_bits=4 if name != "hd_bin4" else 5).memory()
        assert m["ebr_lanes"] == lanes and m["ebr_banks"] == banks, (name, m)
        assert m["ebr_banks_1024x18"] > banks, (name, m)     # two 18-bit words a pixel
        assert m["ebr_total"] == banks + 2 and m["fits_lfe5u_85f"], (name, m)
    assert PipelineConfig.hd().memory()["fits_lfe5u_85f"] is False
    # Defaults: the widest count (6, 5, 4) that fits: davis240 and hd_bin4 6, davis346 4.
    for name, c, total in (("davis240", 6, 116), ("davis346", 4, 190), ("hd_bin4", 6, 154)):
        m = PipelineConfig.preset(name).memory()
        assert (PipelineConfig.preset(name).count_bits, m["ebr_total"]) == (c, total), (name, m)
        assert m["fits_lfe5u_85f"], (name, m)
    co = PipelineConfig.davis346(morphology="close_open").memory()
    assert (co["ebr_line_buffers"], co["ebr_total"]) == (4, 192), co


def test_widths_and_bounds():
    for name in PRESETS:
        cfg = PipelineConfig.preset(name)
        w = cfg.widths()
        assert w["tau"] == (11, False) and w["count"] == (cfg.count_bits, False), name
        assert w["tsum"] == (cfg.count_bits + 11, False), name
        assert w["K_fx"] == (16, True) and w["thr_fx"] == (17, True), name
        assert w["dt"] == (14, False), name
        b = cfg.warp_bounds()
        assert max(v for _, v in b.values()) < 2 ** 62, name
        for n in COEFF_NAMES:
            assert cfg.warp.format(n).width <= 22, (name, n, cfg.warp.format(n))
        # the totals: N <= pixels * count_max, S <= N * (2**T - 1)
        assert (1 << cfg.n_bits) > cfg.pixels * cfg.count_max, name
        assert (1 << cfg.s_bits) > cfg.pixels * cfg.count_max * 2047, name


# ---- the tau bound ------------------------------------------------------------------------------

@pytest.mark.parametrize("window_us", [1, 2, 3, 7, 999, 1000, 1023, 1024, 1025, 5000, 9999,
                                       10_000, 20_000, 65_537, 100_000])
@pytest.mark.parametrize("time_bits", [4, 8, 10, 12])
def test_tau_bound_exhaustive(window_us, time_bits):
    """Every dt in [0, W): tau < 2**T, tau non-decreasing, within 1 of dt * 2**T / W."""
    cfg = PipelineConfig(240, 180, window_us=window_us, time_bits=time_bits)
    clock = WindowClock(cfg)
    dt = np.arange(window_us, dtype=np.int64)
    tau = clock.tau(dt)
    assert int(tau[0]) == 0
    assert int(tau.max()) < 2 ** time_bits, (window_us, time_bits, int(tau.max()))
    assert int(tau.max()) == cfg.tau_max
    assert np.all(np.diff(tau) >= 0), "tau must be non-decreasing in dt"
    ideal = (dt << time_bits) // window_us   # floor(dt * 2**T / W), exact integers
    bad = np.flatnonzero(np.abs(tau - ideal) > 1)
    assert bad.size == 0, f"dt = {bad[:1]}: tau {tau[bad[:1]]} vs floor {ideal[bad[:1]]}"
    assert (1 << (cfg.time_shift + time_bits + 1)) > window_us * (window_us - 1)
    assert (1 << cfg.time_shift) > window_us


def test_time_shift_minimal_and_override():
    assert PipelineConfig(240, 180).time_shift == 16
    cfg = PipelineConfig(240, 180, time_bits=10)
    assert (cfg.time_shift, cfg.time_mult) == (17, 13_422)
    # 2**(SHIFT+T+1) > W*(W-1) for W = 10000, T = 10 from SHIFT = 16 on: sufficient. The
    # config checks the exact condition, which SHIFT = 15 also meets and 14 does not.
    for shift in (15, 16):
        ok = PipelineConfig(240, 180, time_bits=10, time_shift=shift)
        assert int(WindowClock(ok).tau(np.array([9999]))[0]) == 1023, shift
    with pytest.raises(ValueError, match="^time_shift must make tau"):
        PipelineConfig(240, 180, time_bits=10, time_shift=14)
    with pytest.raises(ValueError, match="^time_shift must make tau"):
        PipelineConfig(240, 180, time_bits=10, time_shift=2)   # M = 0
    r = cfg.replace(window_us=5000)
    assert r.time_shift == max(0, (5000 * 5000).bit_length() - 10) and r.tau_max < 1024


# ---- constructors -----------------------------------------------------------------------------

def test_from_params():
    cam = Camera(240, 180, 199.1, 198.8, 132.19, 110.71)
    p = AlgorithmParams(score="time_or_count", count_min=3, morphology="close_open",
                        window_us=5000)
    cfg = PipelineConfig.from_params(p, cam)
    assert cfg.name == "davis240"
    assert (cfg.score, cfg.count_min, cfg.morphology, cfg.window_us) == (
        "time_or_count", 3, "close_open", 5000)
    assert (cfg.cx_fx, cfg.cy_fx) == (round(132.19 * 64), round(110.71 * 64))
    assert cfg.morphology_stages == ("dilate", "erode", "erode", "dilate")
    c2 = PipelineConfig.from_params(AlgorithmParams(binning=4), (1280, 720), warp_order=2,
                                    time_bits=12)
    assert (c2.name, c2.acc_width, c2.warp_order, c2.time_bits) == ("hd_bin4", 320, 2, 12)
    assert (c2.cx_fx, c2.cy_fx) == ((1279 << 6) // 2, (719 << 6) // 2)
    assert PipelineConfig.from_params(AlgorithmParams(), (640, 480)).name == "custom"
    with pytest.raises(ValueError, match="^camera must be a Camera or \\(width, height\\)"):
        PipelineConfig.from_params(AlgorithmParams(), "davis")
    with pytest.raises(ValueError, match="^params must be AlgorithmParams"):
        PipelineConfig.from_params({"binning": 1}, (240, 180))


def test_frozen():
    cfg = PipelineConfig.davis240()
    with pytest.raises(AttributeError):
        cfg.width = 10
    assert cfg == PipelineConfig.davis240() and hash(cfg) == hash(PipelineConfig.davis240())


def test_per_window_lengths_scale_tau_and_split_the_stream():
    from evcollide.golden.model import GoldenPipeline, WindowClock
    from evcollide.golden.types import make_events
    cfg = PipelineConfig(width=16, height=12, window_us=50_000, window_min_us=20_000)
    clock = WindowClock(cfg)
    for w in (20_000, 33_333, 50_000):
        tau = clock.tau(np.arange(w), w)
        assert int(tau.max()) < 1 << cfg.time_bits <= int(tau.max()) + 2, w
        assert cfg.time_mult_of(w).bit_length() <= cfg.mult_bits
    # run() cuts each window at its own length
    t = np.array([0, 19_999, 20_000, 69_999, 70_000, 89_999, 90_000])
    ev = make_events(t, np.zeros(7, int), np.zeros(7, int), np.ones(7, int))
    lengths = {0: 20_000, 1: 50_000, 2: 20_000, 3: 50_000}
    got = [(w.index, w.t_start_us, int(w.status.events_in)) for w in GoldenPipeline(cfg).run(
        ev, lambda k, t0: WindowCoeffs(window_us=lengths[k]))]
    assert got == [(0, 0, 2), (1, 20_000, 2), (2, 70_000, 2), (3, 90_000, 1)]


def test_modes_profile_splits_into_its_two_modes_and_one_hardware_configuration():
    from evcollide.golden.params import PROFILES, profile
    p = profile("default")
    # its name in session 13, the default of sessions 14-20: the default without the host's
    # tracks (the same masks, the same hardware configuration)
    assert PROFILES["strict"] == p.replace(track_split=False)
    assert PipelineConfig.from_params(PROFILES["strict"], (240, 180)) == \
        PipelineConfig.from_params(p, (240, 180))
    assert p.has_modes and p.window_lengths == (20_000, 50_000)
    still, rot = p.for_mode(False), p.for_mode(True)
    assert not still.has_modes and not rot.has_modes
    assert (still.window_us, rot.window_us) == (50_000, 20_000)
    assert still.window_threshold(0.0) == -1.0 and still.window_threshold(0.05) >= 1.0
    assert rot.window_threshold(0.0) == -1.0 and rot.window_threshold(3.0) == 0.15
    for one in (still, rot):       # the chain is shared: only the erosion's rank switches
        assert (one.morphology, one.support, one.warp_origin_us) == ("open", 1, 0)
    assert (still.erode_rank, rot.erode_rank) == (8, 12)
    # the rotating windows' test (session 13, the default since session 14): two-sided,
    # floor z = 1, clipped to the view; the still windows keep the one-sided test of every
    # pixel; `modes` (the default of sessions 11-13) has the one-sided rotating test
    assert (rot.two_sided, rot.floor_z, rot.clip_view) == (True, 1.0, True)
    assert (still.two_sided, still.floor_z, still.clip_view) == (False, 0.0, False)
    modes = profile("modes")
    m_rot = modes.for_mode(True)
    assert (m_rot.two_sided, m_rot.floor_z, m_rot.clip_view) == (False, 0.0, False)
    assert p.replace(moving_two_sided=False, moving_floor_z=0.0, moving_clip_view=False,
                     track_split=False) == modes
    assert not PipelineConfig.from_params(modes, (240, 180)).per_window_test
    cfg = PipelineConfig.from_params(p, (240, 180))
    assert cfg.per_window_test and cfg.floor_z == 1.0
    assert (cfg.window_min_us, cfg.window_us, cfg.erode_rank) == (20_000, 50_000, 8)
    assert cfg.variable_windows and cfg.per_window_rank
    # the smallest shift of the exact tau bound: the 20 ms multiplier fits a MULT18X18D's
    # unsigned 17 bits beside dt (16 bits), with tau below 2**T at every length
    assert (cfg.time_shift, cfg.mult_bits, cfg.dt_bits) == (20, 17, 16)
    for w in (20_000, 50_000):
        assert ((w - 1) * cfg.time_mult_of(w)) >> cfg.time_shift == (1 << cfg.time_bits) - 1
    assert profile("still").window_lengths == (50_000, 50_000)
    assert not PipelineConfig.from_params(p.replace(moving_erode_rank=8), (240, 180)
                                          ).per_window_rank


def test_per_window_test_parameters():
    """The rotating windows' test travels to for_mode(True) only; a configuration of a
    profile that uses it has per_window_test and the floor's z; the two modes share one z."""
    p = AlgorithmParams(window_us=50_000, moving_window_us=20_000, moving_two_sided=True,
                        moving_floor_z=1.0, moving_clip_view=True)
    still, rot = p.for_mode(False), p.for_mode(True)
    assert (still.two_sided, still.floor_z, still.clip_view) == (False, 0.0, False)
    assert (rot.two_sided, rot.floor_z, rot.clip_view) == (True, 1.0, True)
    assert not rot.moving_two_sided and rot.moving_floor_z == 0.0
    cfg = PipelineConfig.from_params(p, (240, 180))
    assert cfg.per_window_test and cfg.floor_z == 1.0
    cfg = PipelineConfig.from_params(p.replace(moving_floor_z=0.0), (240, 180))
    assert cfg.per_window_test and cfg.floor_z == 0.0
    assert not PipelineConfig.from_params(p.replace(moving_two_sided=False, moving_floor_z=0.0,
                                                    moving_clip_view=False), (240, 180)
                                          ).per_window_test
    with pytest.raises(ValueError, match=re.escape("the two modes' floor_z must be one value")):
        PipelineConfig.from_params(p.replace(floor_z=2.0), (240, 180))


@pytest.mark.parametrize("kw, message", [
    (dict(two_sided=1), "two_sided must be True or False, not 1"),
    (dict(floor_z=-0.5), "floor_z must be a number in [0, 3.0], not -0.5"),
    (dict(floor_z=True), "floor_z must be a number in [0, 3.0], not True"),
    (dict(moving_floor_z=4.0), "moving_floor_z must be a number in [0, 3.0], not 4.0"),
    (dict(moving_clip_view=True), "need ego-motion modes (moving_window_us)"),
])
def test_time_test_parameters_are_checked(kw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        AlgorithmParams(**kw)


@pytest.mark.parametrize("kw, message", [
    (dict(moving_window_us=20_000, warp_reference="centre"), "need warp_reference 'start'"),
    (dict(moving_window_us=0), "moving_window_us must be None or a positive integer"),
    (dict(moving_window_us=20_050, window_us=50_000), "must share a grid of at least 100 us"),
    (dict(moving_threshold_cap=2.0), "moving_threshold_cap must be None or in [-1, 1]"),
    (dict(motion_switch_rad_s=-1.0), "motion_switch_rad_s must be a rate >= 0"),
    (dict(moving_erode_rank=12), "two erosion ranks need both below 16"),
    (dict(moving_erode_rank=17), "moving_erode_rank must be None or an integer in 1..16"),
])
def test_modes_parameters_are_checked(kw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        AlgorithmParams(**kw)
