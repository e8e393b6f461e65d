"""The edge reference (``AlgorithmParams.edge_ref``): the float reference's view interval of
each pixel and the time test it gives the strip outside the view clip; the golden model's
integer form (per border a displacement linear along it from the host, the deficit in steps
of ``1 / EDGE_LEVELS``), which quantises the float reference's default (linear) form. The RTL's Scanner against the golden model: tests/test_hdl_scanner_edge.py; the
whole pipeline: tests/test_sim_fast.py."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from evcollide.golden.config import (EDGE_D_FRAC, EDGE_D_SHIFT, EDGE_LEVELS, EDGE_NAMES,
                                     PipelineConfig)
from evcollide.golden.model import EdgeTest, GoldenPipeline, Scanner
from evcollide.golden.params import EDGE_REF_MIN, PROFILES, AlgorithmParams
from evcollide.golden.reference import (_unwarp, clip_mask, edge_depths, edge_slopes,
                                        edge_view, process_window, view_fraction,
                                        view_margins)
from evcollide.host.cluster import cluster_mask
from evcollide.host.coeffs import window_coeffs
from evcollide.golden.types import Camera, make_events
from evcollide.golden.warp import warp_pinhole

W = 20_000
YAW = np.array([0.0, 2.0, 0.0])     # the scene leaves by the left border (test_view_margins)
DAVIS240 = Camera(240, 180, 199.09, 198.83, 132.19, 110.71)


def test_still_camera_is_in_view_all_window():
    cam = DAVIS240
    t_in, t_out = view_fraction(0, W, np.zeros(3), cam, AlgorithmParams(window_us=W))
    assert t_in.shape == (240 * 180,)
    assert (t_in == 0).all() and (t_out == W - 1).all()


def test_view_interval_against_the_forward_warp():
    """Under a yaw the left strip leaves the view: the scene at each warped pixel, placed at
    its raw position by the inverse, warps back to within a hundredth of a pixel; it is in
    view (rounded into the frame) 20 us before ``t_out`` and out of it 20 us after; the exit
    time grows with the column, and the frame's inside never leaves."""
    cam = DAVIS240
    p = AlgorithmParams(window_us=W)
    cols = np.arange(0, 30)
    pix = 90 * 240 + cols                       # row 90, the first 30 columns
    t_in, t_out = view_fraction(1_000, W, YAW, cam, p, pixels=pix)
    assert (t_in == 0).all()
    left = view_margins(1_000, W, YAW, cam, p)[0]
    # the margin is the corners' (the worst row): in row 90 all but its last column leave
    assert (t_out[:left - 1] < W - 1).all() and (t_out[left + 1:] == W - 1).all()
    assert (np.diff(t_out[:left - 1]) > 0).all()
    for c, t in zip(cols[:left - 1], t_out[:left - 1]):
        for dt, inside in ((-20.0, True), (20.0, False)):
            tt = np.array([t + dt])
            rx, ry = _unwarp(np.array([float(c)]), np.array([90.0]), tt, 1_000, YAW, cam,
                             "pinhole", 0, None, 0, None)
            assert (np.rint(rx[0]) >= 0) == inside, (c, t, dt, rx)
            # the inverse is the warp's: its raw point warps back onto the pixel
            wx, wy = warp_pinhole(rx, ry, tt * 1e-6, YAW, cam)
            assert abs(wx[0] - c) < 0.01 and abs(wy[0] - 90) < 0.01


def test_binned_pixel_is_in_view_while_all_its_pixels_are():
    cam = DAVIS240
    p = AlgorithmParams(window_us=W)
    _, fine = view_fraction(0, W, YAW, cam, p, pixels=np.array([90 * 240 + 8, 90 * 240 + 9]))
    _, coarse = view_fraction(0, W, YAW, cam, p.replace(binning=2),
                              pixels=np.array([45 * 120 + 4]))
    assert coarse[0] == pytest.approx(min(fine), abs=10)


def _window(cam, pixels):
    """Events at warped pixels: ``{(x, y): fractions}`` places one event per fraction of the
    pixel's view interval, at its raw position; returns the events in time order."""
    p = AlgorithmParams(window_us=W)
    where = np.array([y * cam.width + x for x, y in pixels])
    t_in, t_out = view_fraction(0, W, YAW, cam, p, pixels=where)
    px, py, ts = [], [], []
    for i, ((x, y), fracs) in enumerate(pixels.items()):
        f = np.asarray(fracs, dtype=np.float64)
        ts.append(np.floor(t_in[i] + f * (t_out[i] - t_in[i])))
        px.append(np.full(f.size, float(x)))
        py.append(np.full(f.size, float(y)))
    px, py, ts = np.concatenate(px), np.concatenate(py), np.concatenate(ts)
    rx, ry = _unwarp(px, py, ts, 0, YAW, cam, "pinhole", 0, None, 0, None)
    order = np.argsort(ts, kind="stable")
    return make_events(ts[order].astype(np.int64), np.rint(rx[order]).astype(np.int64),
                       np.rint(ry[order]).astype(np.int64), np.ones(ts.size, dtype=np.int8))


def _strip_scene(cam):
    """``(events, ca, cc)``: a background of pixels with 8 events spread over their view
    interval; in the left strip, at column ``ca`` (u above 0.7), 6 late events in row 60 and
    6 early ones in row 70, at column ``cc`` (u below EDGE_REF_MIN) 6 late ones in row 80."""
    p = AlgorithmParams(window_us=W)
    left = view_margins(0, W, YAW, cam, p)[0]
    t_in, t_out = view_fraction(0, W, YAW, cam, p,
                                pixels=np.array([60 * 240 + c for c in range(left)]))
    u = (t_out - t_in + 1) / W
    ca = int(np.flatnonzero(u > 0.7)[0])
    cc = int(np.flatnonzero(u < EDGE_REF_MIN - 0.05)[-1])
    spread = np.linspace(0.02, 0.98, 8)
    scene = {(x, y): spread for y in range(20, 160, 7) for x in range(0, 240, 3)}
    scene.update({(ca, 60): np.linspace(0.8, 0.97, 6), (ca, 70): np.linspace(0.03, 0.2, 6),
                  (cc, 80): np.linspace(0.8, 0.97, 6)})
    return _window(cam, scene), ca, cc


def test_strip_pixels_are_tested_against_their_view_interval():
    """A background of pixels with 8 events spread over their view interval (inside the
    clip and in the strip); in the left strip pixel A (u about 0.75) holds 6 events late in
    its interval, B (u about 0.75) 6 early ones, C (u below EDGE_REF_MIN) 6 late ones. The
    clip alone passes none of them; the edge reference passes A, and B two-sided, never C nor
    the background; inside the clip nothing changes."""
    cam = DAVIS240
    ev, ca, cc = _strip_scene(cam)
    base = AlgorithmParams(window_us=W, threshold=0.15, morphology="none", two_sided=True,
                           floor_z=1.0, clip_view=True)

    def mask(params):
        return process_window(ev, 0, YAW, cam, params).score_mask

    clip_only = mask(base)
    edge = mask(base.replace(edge_ref=True))
    one_sided = mask(base.replace(edge_ref=True, two_sided=False))
    keep = clip_mask((180, 240), view_margins(0, W, YAW, cam, base))
    assert not clip_only[60, ca] and not clip_only[70, ca] and not clip_only[80, cc]
    assert edge[60, ca] and edge[70, ca] and not edge[80, cc]
    assert one_sided[60, ca] and not one_sided[70, ca]
    assert (edge[keep] == clip_only[keep]).all()
    strip = ~keep
    strip[60, ca] = strip[70, ca] = False
    assert not edge[strip].any(), "the background of the strip never passes"


def test_without_a_strip_the_edge_reference_changes_nothing():
    cam = DAVIS240
    rng = np.random.default_rng(3)
    n = 20_000
    ev = make_events(np.sort(rng.integers(0, W, n)), rng.integers(0, 240, n),
                     rng.integers(0, 180, n), np.ones(n, dtype=np.int8))
    p = AlgorithmParams(window_us=W, threshold=0.15, two_sided=True, floor_z=1.0,
                        clip_view=True)
    a = process_window(ev, 0, np.zeros(3), cam, p)
    b = process_window(ev, 0, np.zeros(3), cam, p.replace(edge_ref=True))
    assert (a.score_mask == b.score_mask).all() and (a.mask == b.mask).all()


def test_params_and_configs():
    with pytest.raises(ValueError, match="edge_ref needs clip_view"):
        AlgorithmParams(edge_ref=True)
    with pytest.raises(ValueError, match="moving_edge_ref need"):
        AlgorithmParams(moving_edge_ref=True, moving_clip_view=True)
    d = PROFILES["default"].replace(moving_edge_ref=True)
    assert d.for_mode(True).edge_ref and not d.for_mode(False).edge_ref
    assert not PROFILES["default"].moving_edge_ref
    cfg = PipelineConfig.from_params(d, DAVIS240)
    assert cfg.edge_ref and cfg.per_window_test
    assert not PipelineConfig.from_params(PROFILES["default"], (240, 180)).edge_ref
    with pytest.raises(ValueError, match="edge_ref needs per_window_test"):
        PipelineConfig(240, 180, edge_ref=True)
    # the still windows' coefficients carry no edge reference, the rotating ones do
    still = window_coeffs(cfg, d.for_mode(False), DAVIS240, np.zeros(3))
    rot = window_coeffs(cfg, d.for_mode(True), DAVIS240, YAW)
    assert not any(getattr(still, n) for n in EDGE_NAMES)
    assert rot.edge_ref == 1 and rot.edge_left_d0 > 0 and rot.edge_right_d0 < 0
    plain = PipelineConfig.from_params(PROFILES["default"], DAVIS240)
    with pytest.raises(ValueError, match="edge_ref must be 0"):
        plain.check_coeffs(rot)
    with pytest.raises(ValueError, match="edge_left_d0 must be in"):
        cfg.check_coeffs(window_coeffs(cfg, d.for_mode(True), DAVIS240, YAW).__class__(
            edge_ref=1, edge_left_d0=1 << 25))


def test_golden_edge_level_by_hand():
    """Left border only, the scene within 10 px of it leaves over the window (``D = 10``): a
    pixel ``d`` columns in leaves after ``(d + 1/2) / 10`` of the window. Column 0: u 0.05, not
    testable; column 7: u 0.75, level 16 (of 64); column 9: u 0.95, level 3 (3.2, rounded);
    column 10 and on: in view all window. Where ``dd`` takes the displacement to 0 or below (from row 5 on here) the
    border is not left: level 0."""
    cfg = PipelineConfig.from_params(AlgorithmParams(window_us=W, threshold=0.15,
                                                     clip_view=True, edge_ref=True), (240, 180))
    one = 1 << (EDGE_D_FRAC + EDGE_D_SHIFT)
    e = EdgeTest(d0=(10 * one, 0, 0, 0), dd=(-2 * one, 0, 0, 0), hi=(0,) * 5, lo=(0,) * 5,
                 d_hi=(0,) * 5, d_lo=(0,) * 5)
    level, ok = Scanner(cfg).edge_level(e, np.array([0, 7, 9, 10, 30, 0, 0]),
                                        np.array([0, 0, 0, 0, 0, 4, 5]), (180, 240))
    assert list(ok) == [False, True, True, True, True, False, True]
    assert EDGE_LEVELS == 64
    assert list(level[1:5]) == [16, 3, 0, 0] and level[6] == 0
    # row 4: D = 2, column 0 leaves after 0.25: not testable


def test_edge_slopes_against_the_view_interval():
    """The host's displacements give each strip pixel's exit within a few hundredths of the
    window of the float reference's exact interval, along the border (away from its corners,
    where the scene leaves by the top or bottom first: those borders' own lines)."""
    cam = DAVIS240
    p = AlgorithmParams(window_us=W)
    e = edge_slopes(W, YAW, cam, p)
    assert e["edge_left_d0"] > 0 and e["edge_right_d0"] < 0
    rows = np.arange(10, 171, 10)
    one = float(1 << EDGE_D_FRAC)
    for col in (2, 5, 8):
        pix = rows * 240 + col
        _, t_out = view_fraction(0, W, YAW, cam, p, pixels=pix)
        disp = ((e["edge_left_d0"] + e["edge_left_dd"] * rows) >> EDGE_D_SHIFT) / one
        u = np.minimum((col + 0.5) / disp, 1.0)
        assert np.abs(u - (t_out + 1) / W).max() < 0.04, (col, u, (t_out + 1) / W)


def _golden_levels(cfg, p, omega, strip):
    """The golden model's ``(level, testable)`` of the davis240 grid pixels ``strip`` in a
    window at ``omega`` rad/s, from the host's displacement lines."""
    e = edge_slopes(W, omega, DAVIS240, p)
    names = ("left", "right", "top", "bottom")
    et = EdgeTest(d0=tuple(e[f"edge_{s}_d0"] for s in names),
                  dd=tuple(e[f"edge_{s}_dd"] for s in names), hi=(0,) * 5, lo=(0,) * 5,
                  d_hi=(0,) * 5, d_lo=(0,) * 5)
    return Scanner(cfg).edge_level(et, strip % 240, strip // 240, (180, 240))


@pytest.mark.parametrize("rate", [(0.0, 0.0, 5.0), (0.0, 6.5, 0.0)])
def test_edge_slopes_follow_the_scene_along_the_border(rate):
    """Under a roll the scene slides along the left and right borders as it leaves them, so
    ``D`` must be placed where that scene lies at the window start: the golden levels then
    are within a sixteenth of the float reference's exact interval nearly everywhere (62 %
    with ``D`` at the border pixel's own row). Under a yaw the flow slows towards the centre: ``D`` measured at 3/4 of
    the window gets the testability (u >= 1/2) of all but 1 % of the strip right (6.5 % with
    ``D`` measured at the end; scripts/edge_levels.py)."""
    cam = DAVIS240
    p = AlgorithmParams(window_us=W, threshold=0.15, two_sided=True, clip_view=True,
                        edge_ref=True)
    roll = np.array(rate)
    cfg = PipelineConfig.from_params(p, cam)
    t_in, t_out = view_fraction(0, W, roll, cam, p)
    u = (t_out - t_in + 1.0) / W
    strip = np.flatnonzero((u >= 0.5) & (u < 1.0))
    assert strip.size > 500
    level, ok = _golden_levels(cfg, p, roll, strip)
    deficit = 1.0 - u[strip]
    got = level / EDGE_LEVELS
    assert ok.mean() > 0.95
    assert (np.abs(got - deficit) <= 1 / 16).mean() > 0.98
    assert (ok != (u[strip] >= 0.5)).mean() < 0.01


@pytest.mark.parametrize("rate", [(0.0, 0.0, 5.0), (0.0, 6.5, 0.0), (-4.0, 5.0, 2.0)])
def test_golden_levels_quantise_the_float_linear_form(rate):
    """The float reference's default form (``edge_form`` linear: ``u`` from each border's
    depth line, :func:`edge_view`) is what the golden model quantises: every strip pixel's
    level is ``EDGE_LEVELS (1 - u)`` rounded to the nearest (but where ``D``'s rounding to
    ``EDGE_D_FRAC`` bits moves it: a pixel or less from its line's zero), and its
    testability is ``u >= 1/2`` (but for one pixel in a thousand). The exact form
    (``edge_form`` exact, the warp inverted per pixel) stays within a few hundredths of it
    on the pixels both test."""
    cam = DAVIS240
    p = AlgorithmParams(window_us=W, threshold=0.15, two_sided=True, clip_view=True,
                        edge_ref=True)
    om = np.array(rate)
    cfg = PipelineConfig.from_params(p, cam)
    keep = clip_mask((180, 240), view_margins(0, W, om, cam, p))
    strip = np.flatnonzero(~keep.ravel())
    assert strip.size > 500
    u = edge_view(edge_depths(W, om, cam, p), (180, 240), 1, strip)
    level, ok = _golden_levels(cfg, p, om, strip)
    assert (ok != (u >= 0.5)).mean() < 1e-3
    t = ok & (u < 1.0)
    assert t.sum() > 300
    err = np.abs(level[t] - EDGE_LEVELS * (1 - u[t]))
    # (beyond the half level only where D is a pixel or less, near its line's zero: 2 % of
    # the strip under the roll)
    assert (err <= 0.5 + 1e-3).mean() > 0.97 and err.max() < 1.0
    t_in, t_out = view_fraction(0, W, om, cam, p, pixels=strip)
    exact = (t_out - t_in + 1.0) / W
    both = t & (exact >= 0.5)
    assert np.abs(exact[both] - u[both]).mean() < 0.02


def test_edge_form_exact_is_the_study_form():
    """``edge_form`` exact tests the strip against each pixel's exact view interval, linear
    against the depth lines: both pass the strip scene's late pixel A; the forms differ only
    in the strip; the linear form needs the window start as the warp reference."""
    cam = DAVIS240
    ev, ca, cc = _strip_scene(cam)
    base = AlgorithmParams(window_us=W, threshold=0.15, morphology="none", two_sided=True,
                           floor_z=1.0, clip_view=True, edge_ref=True)
    lin = process_window(ev, 0, YAW, cam, base).score_mask
    ex = process_window(ev, 0, YAW, cam, base.replace(edge_form="exact")).score_mask
    assert lin[60, ca] and ex[60, ca] and not lin[80, cc] and not ex[80, cc]
    keep = clip_mask((180, 240), view_margins(0, W, YAW, cam, base))
    assert (lin[keep] == ex[keep]).all()
    with pytest.raises(ValueError, match="edge_form must be one of"):
        base.replace(edge_form="bisect")
    with pytest.raises(ValueError, match="linear form needs warp_reference 'start'"):
        base.replace(warp_reference="centre")
    base.replace(warp_reference="centre", edge_form="exact")


def test_edge_displacement_must_stay_in_range_along_the_border():
    p = AlgorithmParams(window_us=W, threshold=0.15, clip_view=True, edge_ref=True)
    cfg = PipelineConfig.from_params(p, DAVIS240)
    base = window_coeffs(cfg, p, DAVIS240, YAW)
    cfg.check_coeffs(base)
    bad = dataclasses.replace(base, edge_left_d0=(1 << 25) - 1, edge_left_dd=1 << 20)
    with pytest.raises(ValueError, match=r"edge_left_d0 \+ edge_left_dd \* 179"):
        cfg.check_coeffs(bad)
    # the host clamps a line that would leave the range (D beyond 128 px)
    fast = window_coeffs(cfg, p, DAVIS240, np.array([0.0, 60.0, 60.0]))
    cfg.check_coeffs(fast)
    assert abs(fast.edge_left_d0) > (1 << 25) - 300


def test_golden_strip_pixels_as_the_float_reference():
    """The window of test_strip_pixels_are_tested_against_their_view_interval in the golden
    model: the same pixels pass (A, and B two-sided), C and the strip's background do not."""
    cam = DAVIS240
    ev, ca, cc = _strip_scene(cam)
    params = AlgorithmParams(window_us=W, threshold=0.15, morphology="none", two_sided=True,
                             floor_z=1.0, clip_view=True, edge_ref=True)
    cfg = PipelineConfig.from_params(params, cam)
    g = GoldenPipeline(cfg).process_window(ev, 0, 0, window_coeffs(cfg, params, cam, YAW))
    f = process_window(ev, 0, YAW, cam, params)
    assert g.score_mask[60, ca] and g.score_mask[70, ca] and not g.score_mask[80, cc]
    keep = clip_mask((180, 240), view_margins(0, W, YAW, cam, params))
    strip = ~keep
    assert (g.score_mask[strip] == f.score_mask[strip]).mean() > 0.999
    strip[60, ca] = strip[70, ca] = False
    assert not g.score_mask[strip].any()


def test_golden_detections_as_the_float_reference():
    """Rotating windows of random rates up to 10 rad/s with two late discs (the golden
    model's test of test_golden_reference): with the edge reference the golden model's
    detections equal the float reference's in at least 90 % of the windows."""
    from test_golden_reference import boxes, random_omega, synth_window
    cam = DAVIS240
    params = AlgorithmParams(window_us=W, threshold=0.15, erode_rank=12, support=1, eps=20.0,
                             two_sided=True, floor_z=1.0, clip_view=True, edge_ref=True)
    cfg = PipelineConfig.from_params(params, cam)
    gp = GoldenPipeline(cfg)
    rng = np.random.default_rng(22)
    same, found, windows = 0, 0, 30
    for k in range(windows):
        om = random_omega(rng, 10.0)
        t0 = W * k
        ev = synth_window(rng, cam, om, t0, W, 3000, 3.0)
        g = gp.process_window(ev, k, t0, window_coeffs(cfg, params, cam, om))
        f = process_window(ev, t0, om, cam, params)
        same += boxes(cluster_mask(g.mask)) == boxes(cluster_mask(f.mask))
        found += len(cluster_mask(f.mask)) > 0
    assert found >= windows // 3 and same >= 0.9 * windows, (same, found)


@pytest.mark.parametrize("extra, needle", [
    (["--engine", "golden", "--duration", "0.02"], None),
    (["--no-moving-clip-view"], "--moving-edge-ref"),
    (["--profile", "still"], "--moving-edge-ref"),
])
def test_cli_refuses_what_has_no_edge_reference(extra, needle):
    r = subprocess.run([sys.executable, "-m", "evcollide.host.cli", "evaluate", "--preset",
                        "dynamic_1", "--duration", "0.05", "--moving-edge-ref", *extra],
                       capture_output=True, text=True)
    if needle is None:   # the golden engine runs it
        assert r.returncode == 0 and "Total" in r.stdout, r.stderr
        return
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_rtl_engine_runs_the_edge_profile_as_the_golden_engine(tmp_path):
    """`evaluate --profile edge --engine rtl` (the generated Verilog under Verilator, fed
    the host's coefficient sets with their displacement lines) scores every window of a
    rotating preset as the golden engine does, and the edge reference changes the scores
    (against the default's, the same engines)."""
    import json
    docs = {}
    for profile, engine in (("edge", "golden"), ("edge", "rtl"), ("default", "golden")):
        out = tmp_path / f"{profile}_{engine}.json"
        r = subprocess.run([sys.executable, "-m", "evcollide.host.cli", "evaluate", "--preset",
                            "dynamic_3", "--seed", "1000", "--duration", "0.1", "--profile",
                            profile, "--engine", engine, "--json", str(out)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        docs[profile, engine] = json.loads(out.read_text())
    g, r = docs["edge", "golden"], docs["edge", "rtl"]
    assert g["overall"] == r["overall"] and g["presets"] == r["presets"]
    assert g["overall"] != docs["default", "golden"]["overall"]
