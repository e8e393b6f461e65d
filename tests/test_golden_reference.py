"""The golden model against the float reference (golden.warp, golden.reference), and the host
coefficients (host.coeffs): signs, quantisation, overflow, threshold, IMU modes."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.model import GoldenPipeline, WarpUnit
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.reference import clip_mask, process_window, view_margins
from evcollide.golden.types import Camera, Imu, make_events
from evcollide.golden.warp import warp_pinhole
from evcollide.host.cluster import cluster_mask
from evcollide.host.coeffs import (CoeffRangeError, CoeffSource, flow_coefficients,
                                   quantise_coeffs, threshold_fx, window_coeffs)
from evcollide.host.errors import InputError

from conftest import shared_file

CAMERAS = {
    "davis240": (Camera(240, 180, 199.09, 198.83, 132.19, 110.71), 1),
    "davis346": (Camera(346, 260, 255.3, 254.9, 170.3, 131.1), 1),
    "hd_bin4": (Camera(1280, 720, 1000.3, 1000.7, 641.3, 359.6), 4),
}


def random_omega(rng, rate_max: float) -> np.ndarray:
    w = rng.normal(size=3)
    return w * (rng.uniform(0, rate_max) / np.linalg.norm(w))


# ---- per event: fixed-point warp vs the exact float warp ---------------------------------------

@pytest.mark.parametrize("preset", list(CAMERAS))
def test_warp_matches_pinhole(preset):
    """Rates up to 10 rad/s (random axes, plus 10 rad/s on each axis): the warped pixel equals
    rint(warp_pinhole) for >= 99 % of events and is never more than 1 px away."""
    cam, b = CAMERAS[preset]
    cfg = PipelineConfig.from_params(AlgorithmParams(binning=b), cam)
    wu = WarpUnit(cfg)
    rng = np.random.default_rng(11)
    omegas = [random_omega(rng, 10.0) for _ in range(8)]
    omegas += [10.0 * np.eye(3)[i] for i in range(3)] + [np.full(3, 10.0 / np.sqrt(3))]
    n = 20_000
    for w in omegas:
        x = rng.integers(0, cam.width, n)
        y = rng.integers(0, cam.height, n)
        dt = rng.integers(0, cfg.window_us, n)
        r = wu.warp(x, y, dt, quantise_coeffs(cfg, w, cam))
        fx, fy = warp_pinhole(x, y, dt * 1e-6, w, cam)
        rx, ry = np.rint(fx), np.rint(fy)
        same = (r.x == rx) & (r.y == ry)
        far = np.maximum(np.abs(r.x - rx), np.abs(r.y - ry))
        tag = f"{preset} omega {np.round(w, 2).tolist()}"
        assert same.mean() >= 0.99, f"{tag}: only {same.mean():.4f} identical"
        i = int(np.argmax(far))
        assert far[i] <= 1, (f"{tag}: event {i} (x={x[i]}, y={y[i]}, dt={dt[i]}) warped to "
                             f"({r.x[i]}, {r.y[i]}), float ({fx[i]:.3f}, {fy[i]:.3f})")


@pytest.mark.parametrize("preset", ["davis240", "davis346"])
def test_centre_reference_holds_long_windows(preset):
    """50 ms windows at 10 rad/s: one RK3 step from the window start misses 99 % identical
    pixels (an event is warped over up to 0.5 rad); from the window's centre (warp_reference
    "centre", the longest warp halves) RK3 is near the mark and the default order for that
    span, RK4, is far above it; never more than 1 px away. The float reference warps to the
    same reference time."""
    cam, b = CAMERAS[preset]
    rng = np.random.default_rng(17)
    n = 40_000
    x, y = rng.integers(0, cam.width, n), rng.integers(0, cam.height, n)
    dt = rng.integers(0, 50_000, n)
    w = np.array([2.0, -3.0, 1.0]) * (10 / np.sqrt(14))
    rate = {}
    for ref, order in (("start", 3), ("centre", 3), ("centre", None)):
        params = AlgorithmParams(window_us=50_000, warp_reference=ref)
        cfg = PipelineConfig.from_params(params, cam, warp_order=order)
        assert cfg.warp_origin_us == (25_000 if ref == "centre" else 0)
        r = WarpUnit(cfg).warp(x, y, dt, quantise_coeffs(cfg, w, cam))
        fx, fy = warp_pinhole(x, y, (dt - cfg.warp_origin_us) * 1e-6, w, cam)
        rx, ry = np.rint(fx), np.rint(fy)
        inside = (rx >= 0) & (rx < cam.width) & (ry >= 0) & (ry < cam.height)
        key = (ref, cfg.warp_order)
        rate[key] = float(np.mean(((r.x == rx) & (r.y == ry))[inside]))
        far = np.maximum(np.abs(r.x - rx), np.abs(r.y - ry))[inside]
        assert far.max() <= 1, f"{preset} {key}: {far.max()} px from the exact warp"
    assert set(rate) == {("start", 3), ("centre", 3), ("centre", 4)}, rate
    assert rate[("start", 3)] < 0.99 <= rate[("centre", 3)] < rate[("centre", 4)], rate
    assert rate[("centre", 4)] >= 0.999, rate


@pytest.mark.parametrize("preset", list(CAMERAS))
def test_default_profile_warps_its_rotating_windows_from_the_start(preset):
    """The default profile's rotating windows (ego-motion modes): 20 ms warped from the window
    start by the RK4 its 50 ms still windows select; at 10 rad/s the span (0.2 rad) is below
    the 0.25 rad of `still`'s centred 50 ms windows, and >= 99.9 % of the events land on the
    exact pixel, never more than 1 px away (docs/fixed-point.md, 'Warp reference')."""
    from evcollide.golden.params import profile
    cam, b = CAMERAS[preset]
    cfg = PipelineConfig.from_params(profile("default", binning=b), cam)
    assert (cfg.warp_origin_us, cfg.warp_order, cfg.window_min_us) == (0, 4, 20_000), cfg
    rng = np.random.default_rng(23)
    n = 40_000
    x, y = rng.integers(0, cam.width, n), rng.integers(0, cam.height, n)
    dt = rng.integers(0, 20_000, n)
    w = np.array([2.0, -3.0, 1.0]) * (10 / np.sqrt(14))
    r = WarpUnit(cfg).warp(x, y, dt, quantise_coeffs(cfg, w, cam))
    fx, fy = warp_pinhole(x, y, dt * 1e-6, w, cam)
    rx, ry = np.rint(fx), np.rint(fy)
    inside = (rx >= 0) & (rx < cam.width) & (ry >= 0) & (ry < cam.height)
    same = float(np.mean(((r.x == rx) & (r.y == ry))[inside]))
    far = np.maximum(np.abs(r.x - rx), np.abs(r.y - ry))[inside]
    print(f"{preset}: {100 * same:.3f} % identical, max {far.max()} px, "
          f"{100 * inside.mean():.1f} % in frame")
    assert far.max() <= 1 and same >= 0.999, (preset, same, far.max())


def test_warp_order_choice():
    """Why RK3 is the default: at 10 rad/s on the HD camera, Euler and RK2 miss the target of
    99 % identical pixels that RK3 meets (docs/fixed-point.md, 'Warp order')."""
    cam, _ = CAMERAS["hd_bin4"]
    rng = np.random.default_rng(5)
    n = 20_000
    x, y = rng.integers(0, 1280, n), rng.integers(0, 720, n)
    dt = rng.integers(0, 10_000, n)
    w = np.array([6.0, -7.0, 3.0]) * (10 / np.sqrt(94))
    fx, fy = warp_pinhole(x, y, dt * 1e-6, w, cam)
    rate = {}
    for order in (1, 2, 3):
        cfg = PipelineConfig.from_params(AlgorithmParams(binning=4), cam, warp_order=order)
        r = WarpUnit(cfg).warp(x, y, dt, quantise_coeffs(cfg, w, cam))
        rate[order] = float(np.mean((r.x == np.rint(fx)) & (r.y == np.rint(fy))))
    assert rate[1] < 0.9 and rate[2] < 0.99 <= rate[3], rate


# ---- per window: masks and detections vs the float reference ------------------------------------

def synth_window(rng, cam: Camera, omega, t_start: int, window_us: int, n_points: int,
                 per_px: float) -> np.ndarray:
    """One window of a rotating camera: static points (4 events each at uniform times) and two
    discs whose events all fall in the last quarter of the window (so their pixels' mean time
    is late: the time score finds them). Positions at time t come from the inverse of the
    exact warp, then are rounded to the pixel grid as a sensor does."""
    w, h = cam.width, cam.height
    x0 = rng.uniform(-0.1 * w, 1.1 * w, n_points)
    y0 = rng.uniform(-0.1 * h, 1.1 * h, n_points)
    i = rng.integers(0, n_points, 4 * n_points)
    dt = rng.integers(0, window_us, i.size)
    xs, ys, ts = [x0[i]], [y0[i]], [dt]
    for _ in range(2):
        cx, cy = rng.uniform(0.15 * w, 0.85 * w), rng.uniform(0.15 * h, 0.85 * h)
        r = rng.uniform(6, 14) * w / 240
        n = int(per_px * np.pi * r * r)
        d = rng.integers(int(0.75 * window_us), window_us, n)
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = r * np.sqrt(rng.uniform(0, 1, n))
        xs.append(cx + rad * np.cos(ang))
        ys.append(cy + rad * np.sin(ang))
        ts.append(d)
    t = np.concatenate(ts)
    xt, yt = warp_pinhole(np.concatenate(xs), np.concatenate(ys), -t * 1e-6, omega, cam)
    x, y = np.rint(xt), np.rint(yt)
    ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    order = np.argsort(t[ok], kind="stable")
    return make_events(t[ok][order] + t_start, x[ok][order], y[ok][order],
                       rng.integers(0, 2, order.size))


def boxes(dets):
    return [(d.center, d.bbox) for d in dets]


@pytest.mark.parametrize("preset, windows", [("davis240", 40), ("davis346", 40),
                                             ("hd_bin4", 40)])
def test_masks_match_float_reference(preset, windows):
    """Default configuration, rates up to 10 rad/s: mean mask IoU >= 0.97 over the windows
    with a mask, and identical detections (centre and box) in >= 95 % of the windows."""
    cam, b = CAMERAS[preset]
    params = AlgorithmParams(binning=b)
    cfg = PipelineConfig.from_params(params, cam)
    gp = GoldenPipeline(cfg)
    rng = np.random.default_rng(3)
    n_points = int(cam.width * cam.height / 43_200 * 3000 * (1 if b == 1 else 0.3))
    per_px = 3.0 if b == 1 else 0.6
    ious, same, found, saturated, events = [], 0, 0, 0, 0
    for k in range(windows):
        om = random_omega(rng, 10.0)
        t0 = 10_000 * k
        ev = synth_window(rng, cam, om, t0, cfg.window_us, n_points, per_px)
        g = gp.process_window(ev, k, t0, window_coeffs(cfg, params, cam, om))
        f = process_window(ev, t0, om, cam, params)
        union = np.count_nonzero(g.mask | f.mask)
        if union:
            ious.append(np.count_nonzero(g.mask & f.mask) / union)
        dg, df = cluster_mask(g.mask, scale=b), cluster_mask(f.mask, scale=b)
        same += boxes(dg) == boxes(df)
        found += len(df) > 0
        saturated += g.status.saturated
        events += g.status.events_in
    assert found >= windows // 2, f"{preset}: the scene gave detections in {found} windows only"
    assert len(ious) >= windows // 2 and np.mean(ious) >= 0.97, (
        f"{preset}: mean IoU {np.mean(ious):.4f} over {len(ious)} windows")
    assert same >= 0.95 * windows, f"{preset}: identical detections in {same}/{windows}"
    assert saturated <= 0.01 * events, f"{preset}: {saturated} of {events} events saturated"


def test_saturated_pixels_leave_the_mean_and_the_mask_as_the_float_reference_has_them():
    """A hot pixel firing 300 times in the window's second half saturates (C = 6: 63 stored):
    the window's mean is still the mean of every event (as the float reference's), so the
    time test keeps the same pixels. With totals of the stored events only (the rule until
    session 12) the mean came out early by the 237 late events dropped and the pixels just
    below the threshold passed in the golden model alone."""
    cam = Camera(240, 180)
    params = AlgorithmParams(window_us=20_000, threshold=0.15, morphology="none")
    cfg = PipelineConfig.from_params(params, cam)
    assert cfg.count_max == 63
    rng = np.random.default_rng(12)
    W, t0 = params.window_us, 40_000
    n_bg = 20_000
    bg_t = rng.integers(0, W, n_bg)
    bg_x, bg_y = rng.integers(0, 240, n_bg), rng.integers(0, 180, n_bg)
    hot_t = rng.integers(W // 2, W, 300)
    t = np.concatenate([bg_t, hot_t]) + t0
    x = np.concatenate([bg_x, np.full(300, 17)])
    y = np.concatenate([bg_y, np.full(300, 23)])
    order = np.argsort(t, kind="stable")
    ev = make_events(t[order], x[order], y[order], np.ones(t.size, dtype=np.int8))
    zero = np.zeros(3)
    g = GoldenPipeline(cfg).process_window(ev, 0, t0,
                                           window_coeffs(cfg, params, cam, zero, "none"))
    f = process_window(ev, t0, zero, cam, params, warp="none")
    assert g.status.saturated == 300 - 63 and g.status.stored == ev.size - 237
    # the golden mean in window units against the float's (tau steps of W / 2**T, floored)
    T, F = cfg.time_bits, cfg.frac_bits
    mean_g = g.status.mean_fx / (1 << (T + F))
    mean_f = f.global_mean_us / W
    assert abs(mean_g - mean_f) < 1.5 / (1 << T), (mean_g, mean_f)
    diff = np.count_nonzero(g.score_mask != f.score_mask)
    assert diff <= 0.002 * np.count_nonzero(f.score_mask), (diff, np.count_nonzero(f.score_mask))


# ---- the per-window time test: two-sided, floor, view clip ---------------------------------------

def test_view_margins():
    """No rotation: the whole frame. A yaw (about the camera's y axis) of 2 rad/s over 20 ms
    moves the scene ~8 px at the centre and ~11.5 px at the border: the strip that leaves
    the view is clipped on one side only, the other rotation sense clips the other side;
    binning halves the margins (a bin is in view only when all its pixels are); a rotation
    that moves the scene by more than the frame leaves nothing in view."""
    cam = CAMERAS["davis240"][0]
    p = AlgorithmParams(window_us=20_000)
    assert view_margins(0, 20_000, np.zeros(3), cam, p) == (0, 0, 0, 0)
    left, right, top, bottom = view_margins(0, 20_000, np.array([0, 2.0, 0]), cam, p)
    assert 10 <= left <= 13 and right == 0 and max(top, bottom) <= 3
    back = view_margins(0, 20_000, np.array([0, -2.0, 0]), cam, p)
    assert back[0] == 0 and 10 <= back[1] <= 13
    b2 = view_margins(0, 20_000, np.array([0, 2.0, 0]), cam, p.replace(binning=2))
    assert b2[0] in (left // 2, left // 2 + 1) and b2[1] == 0
    assert view_margins(0, 20_000, np.array([0, 0, 1.0]), cam, p, warp="none") == (0, 0, 0, 0)
    gone = view_margins(0, 20_000, np.array([0, 80.0, 0]), cam, p)
    assert not clip_mask((180, 240), gone).any()
    keep = clip_mask((180, 240), (left, right, top, bottom))
    assert keep.sum() == (240 - left - right) * (180 - top - bottom)
    assert keep[top, left] and not keep[top, left - 1]


def test_float_reference_two_sided_floor_and_clip():
    """One 20 ms window, warp none, threshold 0.15: a background of pixels with 8 events
    spread over the window; pixel A holds 5 early events (0-10 % of the window), B one event
    at 75 % (score ~0.25: above 0.15, below the floor's 0.289 for one event), C one event at
    95 %, D 5 late events at 80-90 % in the clip's margin."""
    cam = Camera(64, 48)
    W, t0 = 20_000, 100_000
    rng = np.random.default_rng(5)
    xs, ys, ts = [], [], []
    for yy in range(10, 40):
        for xx in range(10, 50, 3):
            xs += [xx] * 8
            ys += [yy] * 8
            ts += list(np.linspace(0, W - 1, 8).astype(int))
    for (x, y), times in {(5, 5): rng.integers(0, W // 10, 5), (6, 5): [3 * W // 4],
                          (7, 5): [19 * W // 20], (62, 20): rng.integers(8 * W // 10,
                                                                          9 * W // 10, 5)
                          }.items():
        xs += [x] * len(times)
        ys += [y] * len(times)
        ts += list(times)
    order = np.argsort(ts, kind="stable")
    ev = make_events(np.asarray(ts)[order] + t0, np.asarray(xs)[order], np.asarray(ys)[order],
                     np.ones(len(ts), dtype=np.int8))
    base = AlgorithmParams(window_us=W, threshold=0.15, morphology="none")

    def bits(params):
        m = process_window(ev, t0, np.zeros(3), cam, params, warp="none").score_mask
        return [bool(m[5, 5]), bool(m[5, 6]), bool(m[5, 7]), bool(m[20, 62])]

    assert bits(base) == [False, True, True, True]
    assert bits(base.replace(two_sided=True)) == [True, True, True, True]
    assert bits(base.replace(floor_z=1.0)) == [False, False, True, True]
    assert bits(base.replace(two_sided=True, floor_z=1.0)) == [True, False, True, True]
    # the clip with no rotation is the whole frame: nothing changes
    assert bits(base.replace(two_sided=True, clip_view=True)) == [True, True, True, True]
    m = process_window(ev, t0, np.zeros(3), cam, base.replace(two_sided=True),
                       warp="none").score_mask
    assert not m[12, 12:48].any(), "the background (events spread evenly) never passes"


@pytest.mark.parametrize("preset", ["davis240", "hd_bin4"])
def test_per_window_test_masks_match_float_reference(preset):
    """The rotating windows' test of the default (two-sided, floor z = 1, view clip; 20 ms,
    threshold 0.15, 12-of-16 erosion) in the golden model against the float reference, at
    rates up to 10 rad/s: the clip margins are the same integers (the host computes them with
    the float reference's function) and the detections identical in >= 95 % of the windows."""
    cam, b = CAMERAS[preset]
    params = AlgorithmParams(window_us=20_000, threshold=0.15, erode_rank=12, support=1,
                             eps=20.0, binning=b, two_sided=True, floor_z=1.0,
                             clip_view=True)
    cfg = PipelineConfig.from_params(params, cam)
    assert cfg.per_window_test and cfg.floor_z == 1.0
    gp = GoldenPipeline(cfg)
    rng = np.random.default_rng(21)
    n_points = int(cam.width * cam.height / 43_200 * 3000 * (1 if b == 1 else 0.3))
    per_px = 3.0 if b == 1 else 0.6
    same, found, clipped, windows = 0, 0, 0, 30
    for k in range(windows):
        om = random_omega(rng, 10.0)
        t0 = 20_000 * k
        ev = synth_window(rng, cam, om, t0, cfg.window_us, n_points, per_px)
        c = window_coeffs(cfg, params, cam, om)
        assert (c.clip_left, c.clip_right, c.clip_top, c.clip_bottom) == view_margins(
            t0, params.window_us, om, cam, params)
        assert c.two_sided == 1 and c.floor == 1
        clipped += (c.clip_left + c.clip_right + c.clip_top + c.clip_bottom) > 0
        g = gp.process_window(ev, k, t0, c)
        f = process_window(ev, t0, om, cam, params)
        dg, df = cluster_mask(g.mask, scale=b), cluster_mask(f.mask, scale=b)
        same += boxes(dg) == boxes(df)
        found += len(df) > 0
    assert clipped >= windows // 2 and found >= windows // 3, (clipped, found)
    assert same >= 0.95 * windows, f"{preset}: identical detections in {same}/{windows}"


# ---- host coefficients --------------------------------------------------------------------------

def test_flow_field_signs_against_pinhole():
    """v = dx/dt of a static point: over a short dt the exact warp moves an event at x back to
    x - dt * v(x). Checked per axis for the signs, and for a generic rate."""
    cam = Camera(240, 180, 199.09, 198.83, 132.19, 110.71)
    x = np.array([10.0, 200.0, 60.0, 132.19, 230.0])
    y = np.array([15.0, 170.0, 90.0, 110.71, 20.0])
    h = 1e-5
    for w in (np.eye(3)[0] * 3, np.eye(3)[1] * 3, np.eye(3)[2] * 3, np.array([1.0, -2.0, 0.5])):
        c = flow_coefficients(w, cam)
        X, Y = x - cam.cx, y - cam.cy
        vx = c["a"] + c["b"] * Y + c["p"] * X * Y + c["q"] * X * X
        vy = c["c"] + c["d"] * X + c["p"] * Y * Y + c["q"] * X * Y
        xb, yb = warp_pinhole(x, y, h, w, cam)
        np.testing.assert_allclose((x - xb) / h, vx, rtol=1e-3, atol=1e-2,
                                   err_msg=f"vx for omega {w.tolist()}")
        np.testing.assert_allclose((y - yb) / h, vy, rtol=1e-3, atol=1e-2,
                                   err_msg=f"vy for omega {w.tolist()}")
    # omega_y > 0: static points drift to -x, so late events move to +x (golden.warp's example)
    c = flow_coefficients([0, 1.0, 0], cam)
    assert c["a"] < 0 and c["q"] < 0 and c["c"] == 0 and c["p"] == 0


def test_quantise_coeffs_values():
    cam, _ = CAMERAS["davis240"]
    cfg = PipelineConfig.from_params(AlgorithmParams(), cam)
    w = np.array([2.0, -3.0, 1.5])
    q = quantise_coeffs(cfg, w, cam, thr_fx=99)
    fl = flow_coefficients(w, cam)
    for n in COEFF_NAMES:
        fmt = cfg.warp.format(n)
        exact = fl[n] * 1e-6 / 6 * 2 ** fmt.frac_bits
        assert abs(getattr(q, n) - exact) <= 0.5, (n, getattr(q, n), exact)
    assert q.thr_fx == 99
    assert quantise_coeffs(cfg, np.zeros(3), cam) == WindowCoeffs()


def test_coefficient_overflow_raises():
    cam, _ = CAMERAS["davis240"]
    cfg = PipelineConfig.from_params(AlgorithmParams(), cam)
    # The formats hold 32 rad/s for any focal length from 90 to 480 px: at fx = 199 px the
    # limits are higher (a: 117.7 rad/s on y, b: 91.4 on z, q: 71.2 on y).
    quantise_coeffs(cfg, [32.0, 32.0, 32.0], cam)
    quantise_coeffs(cfg, [0.0, 71.0, 91.0], cam)
    with pytest.raises(CoeffRangeError, match="^warp coefficient q = .* up to 71.2 rad/s"):
        quantise_coeffs(cfg, [0.0, 72.0, 0.0], cam)
    with pytest.raises(CoeffRangeError) as e:
        quantise_coeffs(cfg, [0.0, 150.0, 0.0], cam)
    msg = str(e.value)
    assert msg == ("warp coefficient a = -0.00497725 px/us (the field / 6 of RK3) at omega_y = "
                   "150.000 rad/s (|omega| = 150.000 rad/s, camera frame) exceeds its format "
                   "(signed 20 bits, 27 fraction bits, |a| <= 0.00390624): the davis240 "
                   "configuration holds |omega_y| up to 117.7 rad/s (raise max_rate when "
                   "building the PipelineConfig)"), msg
    assert isinstance(e.value, InputError) and isinstance(e.value, ValueError)
    with pytest.raises(CoeffRangeError, match="^warp coefficient b = .* at omega_z = 120.000 "
                                              ".* up to 91.4 rad/s"):
        quantise_coeffs(cfg, [0.0, 0.0, 120.0], cam)
    with pytest.raises(CoeffRangeError, match="^warp coefficient c = .* at omega_x = -130.000"):
        quantise_coeffs(cfg, [-130.0, 0.0, 0.0], cam)
    fast = PipelineConfig.from_params(AlgorithmParams(), cam, max_rate=64.0)
    quantise_coeffs(fast, [0.0, 140.0, 0.0], cam)   # q now holds 142.4 rad/s
    with pytest.raises(ValueError, match="^omega_cam must be finite"):
        quantise_coeffs(cfg, [np.nan, 0, 0], cam)


def test_principal_point_and_intrinsics_checks():
    cam, _ = CAMERAS["davis240"]
    centred = PipelineConfig.from_params(AlgorithmParams(), (240, 180))
    with pytest.raises(ValueError, match=r"^config principal point \(cx_fx, cy_fx\) must match "
                                         r"the camera's \(8460, 7085\)"):
        quantise_coeffs(centred, [0.1, 0, 0], cam)
    with pytest.raises(ValueError, match="^the pinhole warp needs camera intrinsics"):
        quantise_coeffs(centred, [0.1, 0, 0], Camera(240, 180))
    assert window_coeffs(centred, AlgorithmParams(), Camera(240, 180), [1, 2, 3],
                         warp="none") == WindowCoeffs(thr_fx=6554)


def test_threshold_fx():
    cfg = PipelineConfig.davis240()                      # T + F = 15
    assert threshold_fx(cfg, 0.2) == 6554                # round(0.2 * 32768 = 6553.6)
    assert threshold_fx(cfg.replace(time_bits=10), 0.2) == 3277
    assert threshold_fx(cfg, 0.0) == 0
    assert threshold_fx(cfg, -0.25) == -8192
    assert threshold_fx(cfg, 5.0) == 32768 and threshold_fx(cfg, -5.0) == -32768
    assert threshold_fx(cfg, 1 / 65536) == 1             # a tie (0.5) rounds up
    assert threshold_fx(cfg, -1 / 65536) == 0            # -0.5 rounds up to 0
    with pytest.raises(ValueError, match="^threshold must be finite, not nan$"):
        threshold_fx(cfg, float("nan"))
    cam, _ = CAMERAS["davis240"]
    cfg = PipelineConfig.from_params(AlgorithmParams(), cam)
    p = AlgorithmParams(threshold=0.2, adaptive_a=0.1)
    c = window_coeffs(cfg, p, cam, [0.0, 2.0, 0.0])      # 0.2 + 0.1 * 2 = 0.4
    assert c.thr_fx == threshold_fx(cfg, 0.4) == 13107


def test_coeff_source_offline_and_causal():
    """A gyro step at t = 20 ms: offline window 2 sees the new rate, causal sees it one
    window later; the IMU-to-camera rotation is applied."""
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cam = Camera(240, 180, 199.09, 198.83, 132.19, 110.71, r_cam_imu=rot)
    t = np.arange(0, 60_001, 500)
    gyro = np.zeros((t.size, 3))
    gyro[t >= 20_000, 0] = 2.0                           # IMU x -> camera y
    imu = Imu(t, gyro)
    params = AlgorithmParams()
    cfg = PipelineConfig.from_params(params, cam)
    off = CoeffSource(cfg, params, cam, imu, mode="offline")
    cau = CoeffSource(cfg, params, cam, imu, mode="causal")
    assert np.allclose(off.omega(20_000), [0, 2, 0], atol=0.06)
    assert np.allclose(off.omega(10_000), [0, 0.05, 0], atol=0.06)   # the ramp's last 0.5 ms
    assert np.allclose(cau.omega(20_000), off.omega(10_000))
    assert np.allclose(cau.omega(30_000), off.omega(20_000))
    c = off(2, 20_000)
    assert c == quantise_coeffs(cfg, off.omega(20_000), cam, 6554) and c.a < 0 and c.c == 0
    assert 2 in off.omegas
    const = CoeffSource(cfg, params, cam, gyro=[0.0, 0.0, 1.0])
    assert np.allclose(const.omega(0), [0, 0, 1])
    assert CoeffSource(cfg, params, cam, warp="none")(0, 0) == WindowCoeffs(thr_fx=6554)
    with pytest.raises(ValueError, match="^mode must be one of offline, causal, not 'live'$"):
        CoeffSource(cfg, params, cam, imu, mode="live")


# ---- real data: the warp's sign raises contrast ------------------------------------------------

def test_real_rotation_contrast():
    """RPG boxes_rotation with its estimated angular velocity (camera frame): the golden warp
    sharpens the count image (higher variance) far more than no warp or the opposite sign."""
    ev_path = shared_file("rpg_ecd_slices", "boxes_rotation", "events.txt")
    calib = np.loadtxt(shared_file("rpg_ecd_slices", "boxes_rotation", "calib.txt"))
    est = np.loadtxt(shared_file("rpg_ecd_slices", "boxes_rotation",
                                 "omega_estimate_event_st_ppp.txt"))
    a = np.loadtxt(ev_path)
    t = np.round(a[:, 0] * 1e6).astype(np.int64)
    ev = make_events(t - t[0], a[:, 1], a[:, 2], a[:, 3])
    cam = Camera(240, 180, *calib[:4])
    w = est[4:7]
    params = AlgorithmParams(score="count")
    cfg = PipelineConfig.from_params(params, cam, count_bits=8)
    gp = GoldenPipeline(cfg)
    assert int(ev["t"][-1]) < cfg.window_us

    def contrast(omega):
        win = gp.process_window(ev, 0, 0, quantise_coeffs(cfg, omega, cam))
        return float(np.var(win.count.astype(np.int64)))

    sharp, flat, wrong = contrast(w), contrast(np.zeros(3)), contrast(-w)
    assert sharp > 1.5 * max(flat, wrong), (sharp, flat, wrong)
