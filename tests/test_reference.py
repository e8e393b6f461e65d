"""golden.warp and golden.reference: warps against geometry and the published formula, and the
window semantics (out-of-frame drop, empty windows, thresholds, binning, score modes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import shared_file
from evcollide.golden.morphology import apply_morphology
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.reference import process_window, warp_window
from evcollide.golden.types import Camera, empty_events, make_events
from evcollide.golden.warp import rodrigues, warp_none, warp_pinhole, warp_seed

CAM = Camera(346, 260, fx=260.0, fy=255.5, cx=171.3, cy=128.9)
P = AlgorithmParams()


def _ev(t, x, y, p=None):
    t = np.asarray(t)
    return make_events(t, x, y, np.zeros(t.shape[0]) if p is None else p)


def test_rodrigues_matches_cv2():
    rng = np.random.default_rng(0)
    vecs = np.concatenate([rng.normal(size=(20, 3)) * s for s in (1e-9, 1e-4, 0.1, 1, 3)])
    got = rodrigues(vecs)
    for i, v in enumerate(vecs):
        want = cv2.Rodrigues(v)[0]
        assert np.allclose(got[i], want, rtol=0, atol=1e-14), f"rvec[{i}] = {v}"
    assert np.array_equal(rodrigues(np.zeros(3)), np.eye(3)), "zero vector is not identity"


@pytest.mark.parametrize("omega", [(0.0, 3.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 4.0),
                                   (0.7, -2.0, 1.3), (-5.0, 1.0, 2.5)])
def test_pinhole_undoes_camera_rotation(omega):
    """Project static 3-D points at t_start and with the camera rotated by Exp(omega dt)
    (the camera frame at t is R_wc(t) = R_wc(0) Exp(omega t)); the warp maps the latter
    onto the former."""
    rng = np.random.default_rng(1)
    n = 2000
    pts = rng.normal(size=(n, 3))
    pts[:, 2] = np.abs(pts[:, 2]) + 2.0
    omega = np.asarray(omega)
    dt = rng.uniform(0, 0.02, n)
    k = np.array([[CAM.fx, 0, CAM.cx], [0, CAM.fy, CAM.cy], [0, 0, 1.0]])

    def project(p):
        u = p @ k.T
        return u[:, 0] / u[:, 2], u[:, 1] / u[:, 2]

    x0, y0 = project(pts)
    seen = np.einsum("nji,nj->ni", rodrigues(omega[None, :] * dt[:, None]), pts)
    x1, y1 = project(seen)
    assert np.abs(x1 - x0).max() > 1.0, "test rotation too small to mean anything"
    xw, yw = warp_pinhole(x1, y1, dt, omega, CAM)
    i = int(np.argmax(np.abs(xw - x0) + np.abs(yw - y0)))
    assert abs(xw[i] - x0[i]) < 1e-9 and abs(yw[i] - y0[i]) < 1e-9, (
        f"point {i}: warped ({xw[i]}, {yw[i]}), imaged at t_start ({x0[i]}, {y0[i]})")


def test_pinhole_direction_and_identity():
    # omega_y > 0 turns the optical axis to +x: late events move to +x, by about fx*omega*dt.
    xw, yw = warp_pinhole([CAM.cx], [CAM.cy], [0.01], (0.0, 1.0, 0.0), CAM)
    assert xw[0] - CAM.cx == pytest.approx(CAM.fx * np.tan(0.01), rel=1e-12), "x shift"
    assert yw[0] == pytest.approx(CAM.cy, abs=1e-12), "y unchanged"
    x = np.array([0.0, 17.0, 345.0])
    y = np.array([259.0, 3.0, 0.0])
    for omega, dt in [((0, 0, 0), [0.005] * 3), ((1.0, 2.0, 3.0), [0.0] * 3)]:
        xw, yw = warp_pinhole(x, y, dt, omega, CAM)
        assert np.array_equal(xw, x) and np.array_equal(yw, y), f"not identity for {omega} {dt}"
    with pytest.raises(ValueError, match="intrinsics"):
        warp_pinhole(x, y, 0.0, (1, 0, 0), Camera(346, 260))


def _seen_under_linear_rate(pts, w0, slope, dt, k, steps=200):
    """Image of static points seen by a camera whose rate is ``w0 + slope * t`` (attitude
    integrated in ``steps`` small rotations per point: exact up to the integration's error)."""
    out = np.empty_like(pts)
    for n in range(len(pts)):
        r = np.eye(3)
        h = dt[n] / steps
        for i in range(steps):
            r = r @ rodrigues((w0 + slope * (i + 0.5) * h) * h)
        out[n] = r.T @ pts[n]
    u = out @ k.T
    return u[:, 0] / u[:, 2], u[:, 1] / u[:, 2]


@pytest.mark.parametrize("parallel", [True, False])
def test_pinhole_with_rate_slope(parallel):
    # The prototype's slope lever (--motion-slope): the warp of a rate linear in time undoes
    # it (exactly about a fixed axis, to the second order otherwise), where a constant rate
    # leaves pixels of error; a zero slope is the constant warp bit for bit.
    rng = np.random.default_rng(5)
    n = 30
    pts = rng.normal(size=(n, 3))
    pts[:, 2] = np.abs(pts[:, 2]) + 2.0
    k = np.array([[CAM.fx, 0, CAM.cx], [0, CAM.fy, CAM.cy], [0, 0, 1.0]])
    u0 = pts @ k.T
    x0, y0 = u0[:, 0] / u0[:, 2], u0[:, 1] / u0[:, 2]
    w0 = np.array([1.0, 4.0, 0.5])
    slope = 25.0 * w0 if parallel else np.array([60.0, -90.0, 30.0])
    dt = rng.uniform(0, 0.02, n)
    x1, y1 = _seen_under_linear_rate(pts, w0, slope, dt, k)
    xs, ys = warp_pinhole(x1, y1, dt, w0, CAM, omega_slope=slope)
    xc, yc = warp_pinhole(x1, y1, dt, w0, CAM)
    err_s = np.hypot(xs - x0, ys - y0).max()
    err_c = np.hypot(xc - x0, yc - y0).max()
    assert err_c > 0.5, f"constant-rate error {err_c} px: the test rate is too gentle"
    # (about a turning axis the rotations do not commute: a third-order term, 0.05 px here)
    assert err_s < (1e-6 if parallel else 0.1), f"slope warp error {err_s} px"
    xz, yz = warp_pinhole(x1, y1, dt, w0, CAM, omega_slope=np.zeros(3))
    assert np.array_equal(xz, xc) and np.array_equal(yz, yc)


@pytest.mark.parametrize("reference", ["start", "centre"])
def test_process_window_slope_takes_the_mean_at_the_centre(reference):
    # process_window's omega_cam is the window's mean rate; with a slope the warp's rate at the
    # reference is the mean moved by slope * (reference - W/2): events of static points seen
    # under that linear rate all land on their pixels at the reference time.
    from evcollide.host.adaptive import window_slope
    w_us = 20_000
    params = AlgorithmParams(window_us=w_us, warp_reference=reference)
    k = np.array([[CAM.fx, 0, CAM.cx], [0, CAM.fy, CAM.cy], [0, 0, 1.0]])
    mean = np.array([0.5, 3.0, 0.0])
    slope = 100.0 * mean
    ref_s = params.warp_origin_us * 1e-6
    w_ref = mean + slope * (ref_s - w_us / 2 * 1e-6)
    pixels = np.array([[40.0, 30.0], [170.0, 128.0], [300.0, 200.0]])
    rays = np.c_[(pixels[:, 0] - CAM.cx) / CAM.fx, (pixels[:, 1] - CAM.cy) / CAM.fy, np.ones(3)]
    t_us = np.array([0, 3_000, 9_000, 14_000, 19_999])
    pts = np.repeat(rays, len(t_us), axis=0)
    tt = np.tile(t_us, len(pixels))
    tau = tt * 1e-6 - ref_s
    # seen at t: the reference frame's points rotated back by the rotation from the reference
    seen = np.einsum("nji,nj->ni", rodrigues(w_ref[None, :] * tau[:, None]
                                             + slope[None, :] * (tau * tau / 2)[:, None]), pts)
    u = seen @ k.T
    ev = _ev(100_000 + tt, np.rint(u[:, 0] / u[:, 2]), np.rint(u[:, 1] / u[:, 2]))
    # pixel rounding of the seen events moves them by up to half a pixel: compare the warped
    # positions unrounded, before the accumulation
    xw, yw = warp_window(ev, 100_000, w_ref, CAM, "pinhole",
                         reference_us=params.warp_origin_us, omega_slope=slope)
    want = np.repeat(pixels, len(t_us), axis=0)
    assert np.abs(xw - want[:, 0]).max() < 1.0 and np.abs(yw - want[:, 1]).max() < 1.0
    im = process_window(ev, 100_000, mean, CAM, params, omega_slope=slope)
    im_c = process_window(ev, 100_000, mean, CAM, params)
    on = {(int(y), int(x)) for x, y in pixels}
    hit = {(int(r), int(c)) for r, c in zip(*np.nonzero(im.count))}
    near = {(y + dy, x + dx) for y, x in on for dy in (-1, 0, 1) for dx in (-1, 0, 1)}
    assert not hit - near, sorted(hit)
    hit_c = {(int(r), int(c)) for r, c in zip(*np.nonzero(im_c.count))}
    assert hit_c - near, "the constant-rate warp should leave events off their pixels"
    assert im.count.sum() == im_c.count.sum() == len(tt)
    # window_slope: the half means of a linear rate give its slope exactly
    rate = lambda a, b: mean + slope * (((a + b) / 2 - 100_000) * 1e-6 - w_us / 2 * 1e-6)
    assert np.allclose(window_slope(rate, 100_000, 100_000 + w_us), slope, rtol=1e-12)


def test_pinhole_behind_camera_is_nan_and_dropped():
    xw, yw = warp_pinhole([CAM.cx], [CAM.cy], [1.0], (0.0, np.pi * 0.75, 0.0), CAM)
    assert np.isnan(xw[0]) and np.isnan(yw[0]), f"ray behind the camera gave ({xw}, {yw})"
    ev = _ev([0], [171], [129])
    r = process_window(ev, 0, (0.0, np.pi * 75.0, 0.0), CAM, P.replace(window_us=10_000))
    # 75*pi rad/s for 0 us is still identity: the event stays
    assert r.events_in_frame == 1, "dt = 0 must not move the event"


def _published_round(v: float) -> int:
    return round(v)  # Python's round: half to even


def test_seed_warp_matches_published_per_event_formula():
    """A direct transcription of run.py's loop on a few events: x = row, y = col,
    x' = round(a00 x + a01 y + a02 t), y' = round(a10 x + a11 y + a12 t), image[x', y']."""
    omega = np.array([0.012, -0.03, 0.021])  # a mean gyro vector, used as a rotation vector
    rows = np.array([0, 10, 300, 719, 359])
    cols = np.array([0, 1279, 640, 5, 700])
    t_s = np.array([0.0, 1.234567, 12.5, 99.99, 4.0])
    a = cv2.Rodrigues(omega)[0]
    col_new, row_new = warp_seed(rows, cols, t_s, omega)
    for i in range(rows.size):
        x, y, t = float(rows[i]), float(cols[i]), float(t_s[i])
        x_l = _published_round(a[0, 0] * x + a[0, 1] * y + a[0, 2] * t)
        y_l = _published_round(a[1, 0] * x + a[1, 1] * y + a[1, 2] * t)
        assert int(np.rint(row_new[i])) == x_l, f"event {i}: row {np.rint(row_new[i])} != {x_l}"
        assert int(np.rint(col_new[i])) == y_l, f"event {i}: col {np.rint(col_new[i])} != {y_l}"
    # Through the reference: t is seconds since t_origin_us, and the event lands on [row, col].
    cam = Camera(1280, 720)
    t_origin = 1_000_000
    ev = _ev([t_origin + 12_500_000], [640], [300])
    r = process_window(ev, t_origin + 12_500_000, np.zeros(3), cam, P, warp="seed",
                       t_origin_us=t_origin, omega_seed=omega)
    want_row = _published_round(a[0, 0] * 300 + a[0, 1] * 640 + a[0, 2] * 12.5)
    want_col = _published_round(a[1, 0] * 300 + a[1, 1] * 640 + a[1, 2] * 12.5)
    assert r.count[want_row, want_col] == 1, (
        f"seed event not at ({want_row}, {want_col}): {np.argwhere(r.count)}")


def test_seed_rounding_is_half_to_even():
    col_new, row_new = warp_seed([2.5, 3.5, -0.5], [0.5, 1.5, 2.5], [0, 0, 0], np.zeros(3))
    assert list(np.rint(row_new)) == [2.0, 4.0, -0.0], f"rows {row_new}"
    assert list(np.rint(col_new)) == [0.0, 2.0, 2.0], f"cols {col_new}"


def test_out_of_frame_events_are_dropped_and_counted_never_clamped():
    rng = np.random.default_rng(3)
    n = 5000
    ev = _ev(np.sort(rng.integers(0, 10_000, n)), rng.integers(0, CAM.width, n),
             rng.integers(0, CAM.height, n))
    omega = np.array([0.0, 8.0, 2.0])
    r = process_window(ev, 0, omega, CAM, P.replace(morphology="none"))
    xw, yw = warp_window(ev, 0, omega, CAM)
    xr, yr = np.rint(xw), np.rint(yw)
    inside = (xr >= 0) & (xr < CAM.width) & (yr >= 0) & (yr < CAM.height)
    assert r.events == n and r.events_in_frame == int(inside.sum()), "events_in_frame"
    assert r.dropped_out_of_frame == n - int(inside.sum()) > 100, "dropped_out_of_frame"
    assert int(r.count.sum()) == r.events_in_frame, "count total"
    want_edge = np.bincount(yr[inside & (xr == CAM.width - 1)].astype(int),
                            minlength=CAM.height)
    assert np.array_equal(r.count[:, -1], want_edge), "right edge column holds clamped events"


def test_empty_window_and_all_out_of_frame():
    for ev in (empty_events(0), _ev([10], [0], [0])):
        r = process_window(ev, 0, (0.0, -200.0, 0.0), CAM, P.replace(score="time_or_count"))
        assert r.events_in_frame == 0, f"{r.events} events: in frame {r.events_in_frame}"
        assert r.dropped_out_of_frame == r.events, "dropped"
        assert not r.count.any() and not r.time_sum.any(), "images not zero"
        assert np.isnan(r.score).all(), "score must be NaN where count == 0"
        assert not r.score_mask.any() and not r.mask.any(), "masks not empty"
        assert np.isnan(r.global_mean_us), "global mean of nothing"


def _three(dts, counts=(1, 1, 1), params=P, omega=(0.0, 0.0, 0.0)):
    """Pixels (0,0), (0,1), (0,2) with the given per-event dts (one list per pixel)."""
    t, x = [], []
    for col, (pix, k) in enumerate(zip(dts, counts)):
        ts = pix if isinstance(pix, (list, tuple)) else [pix] * k
        t += list(ts)
        x += [col] * len(ts)
    ev = _ev(np.asarray(t) + 50_000, x, [0] * len(t))
    return process_window(ev, 50_000, omega, Camera(3, 1), params.replace(morphology="none"),
                          warp="none")


def test_threshold_hand_computed():
    # mean = 3000 us; scores -0.3, 0, +0.3 of the window: only the third pixel passes 0.2
    r = _three([0, 3000, 6000])
    assert r.global_mean_us == 3000.0, f"global mean {r.global_mean_us}"
    assert np.allclose(r.score[0], [-0.3, 0.0, 0.3]), f"scores {r.score[0]}"
    assert r.score_mask[0].tolist() == [False, False, True], f"mask {r.score_mask[0]}"
    assert r.time_sum[0].tolist() == [0.0, 3000.0, 6000.0], f"time_sum {r.time_sum[0]}"
    # exact tie: mean 1000, third pixel 2000 above = 0.2 of the window: not kept (strict >)
    r = _three([0, 0, 3000])
    assert r.score_mask[0].tolist() == [False, False, False], f"tie kept: {r.score[0]}"
    r = _three([0, 0, 3001])
    assert r.score_mask[0].tolist() == [False, False, True], f"just above: {r.score[0]}"
    # tie at a threshold that is not a binary fraction: 0.3 of 10 ms = 3000 us
    r = _three([0, 0, 4500], params=P.replace(threshold=0.3))
    assert r.score_mask[0].tolist() == [False, False, False], f"0.3 tie kept: {r.score[0]}"
    # event weighting: pixel 0 holds 3 events at 0, so mean = (0+0+0+1000+5000)/5 = 1200
    r = _three([0, 1000, 5000], counts=(3, 1, 1))
    assert r.global_mean_us == 1200.0, f"event-weighted mean {r.global_mean_us}"
    assert r.score_mask[0].tolist() == [False, False, True], f"mask {r.score[0]}"
    # adaptive term: 0.2 + 0.1 * |omega| (|omega| = 1 rad/s) = 0.3 rejects 0.2 < score <= 0.3
    ada = P.replace(adaptive_a=0.1)
    r = _three([0, 0, 3001], params=ada, omega=(0.0, 0.6, 0.8))
    assert r.threshold == pytest.approx(0.3), f"threshold {r.threshold}"
    assert not r.score_mask.any(), f"adaptive threshold ignored: {r.score[0]}"
    r = _three([0, 0, 6000], params=ada, omega=(0.0, 0.6, 0.8))
    assert r.score_mask[0].tolist() == [False, False, True], f"adaptive: {r.score[0]}"


def test_score_modes():
    # counts 3, 1, 1; times: pixel 2 late (passes time), pixel 0 dense (passes count_min 2)
    dts = [[0, 100, 200], 1000, 5000]
    got = {}
    for score in ("time", "count", "time_and_count", "time_or_count"):
        got[score] = _three(dts, params=P.replace(score=score, count_min=2)).score_mask[0].tolist()
    assert got["time"] == [False, False, True], f"time {got['time']}"
    assert got["count"] == [True, False, False], f"count {got['count']}"
    assert got["time_and_count"] == [False, False, False], f"and {got['time_and_count']}"
    assert got["time_or_count"] == [True, False, True], f"or {got['time_or_count']}"
    r = _three([[0, 9000], 0, 0], params=P.replace(score="time_and_count", count_min=2))
    assert r.score_mask[0].tolist() == [True, False, False], f"and, both pass: {r.score[0]}"


def test_morphology_applied_to_score_mask():
    rng = np.random.default_rng(5)
    n = 40_000
    ev = _ev(np.sort(rng.integers(0, 10_000, n)), rng.integers(0, 60, n), rng.integers(0, 40, n))
    for mode in ("open", "close_open", "none"):
        r = process_window(ev, 0, np.zeros(3), CAM, P.replace(score="count", count_min=2,
                                                              morphology=mode), warp="none")
        assert r.score_mask.any(), "test needs a non-empty score mask"
        assert np.array_equal(r.mask, apply_morphology(r.score_mask, mode)), f"mode {mode}"


def test_binning_after_full_resolution_warp():
    ev = _ev([0, 1, 2, 3, 4], [0, 1, 2, 3, 345], [0, 1, 1, 3, 259])
    r = process_window(ev, 0, np.zeros(3), CAM, P.replace(binning=2, morphology="none"),
                       warp="none")
    assert r.count.shape == (130, 173), f"binned shape {r.count.shape}"
    assert r.count[0, 0] == 2 and r.count[0, 1] == 1 and r.count[1, 1] == 1, f"{r.count[:2, :2]}"
    assert r.count[129, 172] == 1 and r.count.sum() == 5, "last bin"
    assert r.time_sum[0, 0] == 1.0, f"time sum of the first bin {r.time_sum[0, 0]}"
    # The warp runs at full resolution: an event warped by 1.2 px crosses a bin edge
    shift = np.array([0.0, 1.2 / CAM.fx / 0.01, 0.0])  # about +1.2 px in x over 10 ms
    ev = _ev([9_999], [int(round(CAM.cx))], [int(round(CAM.cy))])
    xw, _ = warp_pinhole(ev["x"], ev["y"], [0.009999], shift, CAM)
    col = int(np.rint(xw[0]))
    r = process_window(ev, 0, shift, CAM, P.replace(binning=2, morphology="none"))
    assert r.count[int(round(CAM.cy)) // 2, col // 2] == 1, f"binned after warp to col {col}"
    # a frame that is not a multiple of the bin: the last column cannot be held, its events
    # are dropped and counted (as in the golden model)
    ev = _ev([0, 1, 2], [343, 344, 0], [5, 5, 0])
    r = process_window(ev, 0, np.zeros(3), Camera(345, 260, 1, 1, 1, 1),
                       P.replace(binning=2, morphology="none"), warp="none")
    assert r.count.shape == (130, 172), f"binned shape {r.count.shape}"
    assert r.dropped_out_of_frame == 1 and r.count.sum() == 2, (r.dropped_out_of_frame,
                                                                r.count.sum())


def test_bad_inputs():
    ev = _ev([0, 10_000], [1, 1], [1, 1])
    with pytest.raises(ValueError, match=r"events\[1\]\.t = 10000 us is outside the window"):
        process_window(ev, 0, np.zeros(3), CAM, P)
    with pytest.raises(ValueError, match="warp must be one of"):
        process_window(ev[:1], 0, np.zeros(3), CAM, P, warp="affine")
    with pytest.raises(ValueError, match="EVENT_DTYPE"):
        process_window(np.zeros(3), 0, np.zeros(3), CAM, P)
    assert np.array_equal(warp_none([1, 2], [3, 4])[1], [3.0, 4.0]), "warp_none"


def test_pinhole_sign_raises_contrast_on_real_rotation():
    """boxes_rotation (DAVIS240C): with the slice's angular velocity estimate, the warp with
    our sign sharpens the count image far more than the opposite sign."""
    ev_path = shared_file("rpg_ecd_slices", "boxes_rotation", "events.txt")
    base = ev_path.parent
    d = np.loadtxt(ev_path)
    fx, fy, cx, cy = np.loadtxt(base / "calib.txt")[:4]
    omega = np.loadtxt(base / "omega_estimate_event_st_ppp.txt")[4:7]
    t_us = np.rint(d[:, 0] * 1e6).astype(np.int64)
    ev = _ev(t_us, d[:, 1], d[:, 2], d[:, 3])
    cam = Camera(240, 180, fx, fy, cx, cy)
    prm = P.replace(morphology="none")
    var = {}
    for name, w, warp in (("none", omega, "none"), ("+", omega, "pinhole"),
                          ("-", -omega, "pinhole")):
        var[name] = process_window(ev, int(t_us[0]), w, cam, prm, warp=warp).count.var()
    assert var["+"] > 2.0 * var["none"] and var["+"] > 1.5 * var["-"], f"variances {var}"
