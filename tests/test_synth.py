"""The synthetic scene generator (host/synth.py) and the presets (host/scenarios.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.scenarios import (EXTRA_PRESETS, PRESETS, demo_scene, make_scene,
                                      parse_override, preset)
from evcollide.host.synth import (LABEL_BACKGROUND, LABEL_NOISE, Box, ObjectSpec, SceneConfig,
                                  SyntheticRecording, _exp_so3)

QUIET = dict(noise_rate_hz=0.0, hot_pixels=0)


def small(**kw) -> SceneConfig:
    """A 120 x 90 camera (fx = fy = 100): the same fields of view as 240 x 180 at 200."""
    base = dict(width=120, height=90, fx=100.0, fy=100.0, duration_s=0.05)
    base.update(kw)
    return SceneConfig(**base)


def labelled(rec: SyntheticRecording, chunk_events: int = 1 << 18):
    ev, lab = [], []
    for chunk, lb in rec.labelled_chunks(chunk_events):
        ev.append(chunk.events)
        lab.append(lb)
    if not ev:
        return np.zeros(0, EVENT_DTYPE), np.zeros(0, np.int16)
    return np.concatenate(ev), np.concatenate(lab)


def first_mismatch(a: np.ndarray, b: np.ndarray) -> str:
    for name in EVENT_DTYPE.names:
        bad = np.flatnonzero(a[name] != b[name])
        if len(bad):
            i = int(bad[0])
            return f"event {i} field {name}: {a[name][i]} != {b[name][i]}"
    return "equal"


ROTATING = small(omega_amp_dps=(80.0, 120.0, 40.0), objects=(
    ObjectSpec(size_px=(14, 14), start_px=(30, 40), velocity_pxps=(90, 10)),
    ObjectSpec("rect", (12, 10), (90, 60), (-40, -60), log_intensity=-1.0, bounce="frame")))


# ---- determinism, order, frame, streaming ---------------------------------------------------


def test_deterministic_by_seed():
    a = SyntheticRecording(ROTATING).events()
    b = SyntheticRecording(ROTATING).events()
    assert len(a) == len(b) and len(a) > 1000, (len(a), len(b))
    assert np.array_equal(a, b), first_mismatch(a, b)
    c = SyntheticRecording(ROTATING.replace(seed=1)).events()
    assert len(c) != len(a) or not np.array_equal(a, c), "seed 1 gave the events of seed 0"


def test_sorted_in_frame_and_typed():
    rec = SyntheticRecording(ROTATING)
    ev = rec.events()
    assert ev.dtype == EVENT_DTYPE
    dt = np.diff(ev["t"])
    assert (dt >= 0).all(), f"t decreases at event {int(np.flatnonzero(dt < 0)[0]) + 1}"
    assert ev["t"].min() >= 0 and ev["t"].max() <= rec.duration_us, (ev["t"].min(),
                                                                     ev["t"].max())
    assert ev["x"].max() < 120 and ev["y"].max() < 90, (ev["x"].max(), ev["y"].max())
    assert set(np.unique(ev["p"]).tolist()) == {0, 1}


def test_chunked_stream_equals_one_shot():
    rec = SyntheticRecording(ROTATING)
    whole = list(rec.chunks(chunk_events=10 ** 9))
    assert len(whole) == 1
    parts = list(rec.chunks(chunk_events=997))
    assert all(len(c.events) == 997 for c in parts[:-1]), [len(c.events) for c in parts[:3]]
    joined = np.concatenate([c.events for c in parts])
    assert np.array_equal(joined, whole[0].events), first_mismatch(joined, whole[0].events)
    origin = np.concatenate([c.origin for c in parts])
    assert np.array_equal(origin, np.arange(len(joined))), "origin is not the event index"
    assert rec.where(5) == "synthetic:synthetic:event 5"


def test_chunk_events_must_be_positive():
    with pytest.raises(InputError) as err:
        next(SyntheticRecording(small()).chunks(0))
    assert str(err.value) == "option chunk_events: must be positive, not 0"


# ---- event model ---------------------------------------------------------------------------


@pytest.mark.parametrize("brightness", [1.2, -1.2])
def test_polarity_at_leading_and_trailing_edges(brightness):
    """A disc moving right on a uniform background: ON at the leading edge when it is brighter
    than the background, OFF when darker, and the opposite at the trailing edge."""
    obj = ObjectSpec(size_px=(20, 20), start_px=(30, 45), velocity_pxps=(200, 0),
                     log_intensity=brightness)
    rec = SyntheticRecording(small(texture_contrast=0.0, objects=(obj,), **QUIET))
    ev = rec.events()
    assert len(ev) > 500, len(ev)
    centre = 30 + 200 * ev["t"] * 1e-6
    lead = ev["x"] > centre + 2
    trail = ev["x"] < centre - 2
    on = ev["p"] == 1
    lead_on = on[lead].mean()
    trail_on = on[trail].mean()
    if brightness > 0:
        assert lead_on > 0.98 and trail_on < 0.02, (lead_on, trail_on)
    else:
        assert lead_on < 0.02 and trail_on > 0.98, (lead_on, trail_on)


def test_event_count_follows_contrast_threshold():
    """A solid disc 1.0 log units brighter passing over a pixel: with C = 0.25 and no spread,
    each pixel on its centre line crosses the threshold 3 or 4 times up and 3 or 4 down."""
    obj = ObjectSpec(size_px=(16, 16), start_px=(10, 45), velocity_pxps=(300, 0),
                     log_intensity=1.0)
    cfg = small(texture_contrast=0.0, objects=(obj,), contrast=0.25, contrast_sigma=0.0,
                refractory_us=0.0, duration_s=0.4, **QUIET)
    ev = SyntheticRecording(cfg).events()
    row = ev[(ev["y"] == 45) & (ev["x"] >= 25) & (ev["x"] <= 95)]
    for pol in (0, 1):
        counts = np.bincount(row["x"][row["p"] == pol], minlength=96)[25:96]
        bad = np.flatnonzero((counts < 3) | (counts > 4))
        assert len(bad) == 0, f"polarity {pol}: column {25 + int(bad[0])} has {counts[bad[0]]}"


def test_refractory_period():
    refr = 3000.0
    cfg = ROTATING.replace(refractory_us=refr, **QUIET)
    ev, lab = labelled(SyntheticRecording(cfg))
    ev = ev[lab != LABEL_NOISE]
    pix = ev["y"].astype(np.int64) * 120 + ev["x"]
    order = np.lexsort((ev["t"], pix))
    same = np.diff(pix[order]) == 0
    gaps = np.diff(ev["t"][order])[same]
    assert len(gaps) > 100, len(gaps)
    # Times are floored to whole microseconds: a gap can be 1 us short of the period.
    assert gaps.min() >= refr - 1, f"gap of {gaps.min()} us < refractory {refr} us"


def test_static_camera_without_objects_gives_only_noise():
    quiet = SyntheticRecording(small(**QUIET))
    assert len(quiet.events()) == 0, "a static noise-free scene produced events"
    cfg = small(noise_rate_hz=5.0, hot_pixels=2, hot_pixel_rate_hz=1000.0, duration_s=0.2)
    ev, lab = labelled(SyntheticRecording(cfg))
    assert (lab == LABEL_NOISE).all(), "static scene produced non-noise events"
    pix = ev["y"].astype(np.int64) * 120 + ev["x"]
    counts = np.bincount(pix, minlength=120 * 90)
    hot = np.argsort(counts)[-2:]
    assert counts[hot].min() > 150, counts[hot]            # about 200 each
    rest = counts.sum() - counts[hot].sum()
    expect = 5.0 * 120 * 90 * 0.2                           # 10,800
    assert abs(rest - expect) < 5 * math.sqrt(expect), (rest, expect)
    cold = ~np.isin(pix, hot)
    assert 0.45 < ev["p"][cold].mean() < 0.55, ev["p"][cold].mean()


def test_background_rate_scales_with_rotation_rate():
    rates = []
    for dps in (40.0, 120.0):
        cfg = small(omega_offset_dps=(0.0, dps, 0.0), duration_s=0.03, **QUIET)
        ev, lab = labelled(SyntheticRecording(cfg))
        assert (lab == LABEL_BACKGROUND).all()
        rates.append(len(ev))
    ratio = rates[1] / rates[0]
    assert 2.0 < ratio < 4.5, f"3x the rotation rate gave {rates} events (ratio {ratio:.2f})"
    flat = small(omega_offset_dps=(0.0, 120.0, 0.0), texture_contrast=0.0, duration_s=0.03,
                 **QUIET)
    assert len(SyntheticRecording(flat).events()) == 0, "untextured background made events"


def test_rotational_warp_with_true_rotation_sharpens_events():
    """Mapping each event back to the window start with the exact rotation R(t0)^T R(t) makes
    the count image sharper than no warp, and the opposite rotation makes it blurrier: the
    texture moves as the rotation says."""
    cfg = small(omega_offset_dps=(30.0, 150.0, 20.0), duration_s=0.02, **QUIET)
    rec = SyntheticRecording(cfg)
    ev = rec.events()
    w = ev[(ev["t"] >= 10_000) & (ev["t"] < 20_000)]
    k = np.array([[100.0, 0, 59.5], [0, 100.0, 44.5], [0, 0, 1]])
    rays = np.linalg.solve(k, np.stack([w["x"], w["y"], np.ones(len(w))]).astype(float)).T
    rel = np.einsum("ji,njk->nik", rec.rotation([10_000])[0], rec.rotation(w["t"]))

    def variance(r):
        d = np.einsum("nij,nj->ni", r, rays)
        p = d @ k.T
        x = np.round(p[:, 0] / p[:, 2]).astype(int)
        y = np.round(p[:, 1] / p[:, 2]).astype(int)
        ok = (x >= 0) & (x < 120) & (y >= 0) & (y < 90)
        img = np.bincount(y[ok] * 120 + x[ok], minlength=120 * 90)
        return img.var()

    none = variance(np.broadcast_to(np.eye(3), rel.shape))
    good = variance(rel)
    wrong = variance(np.transpose(rel, (0, 2, 1)))
    assert good > 1.5 * none and wrong < none, (good, none, wrong)


# ---- rotation and IMU ----------------------------------------------------------------------


def test_attitude_matches_fine_integration():
    cfg = small(omega_amp_dps=(300.0, 250.0, 200.0), omega_freq_hz=(3.0, 5.0, 7.0),
                omega_offset_dps=(20.0, -30.0, 40.0))
    rec = SyntheticRecording(cfg)
    h = 5.0                                                  # us, midpoint rule
    ts = np.arange(0.0, 1_234_567.0, h)
    r = np.eye(3)
    for step in _exp_so3(cfg.omega((ts + h / 2) * 1e-6) * h * 1e-6):
        r = r @ step
    got = rec.rotation([ts[-1] + h])[0]
    assert np.abs(got - r).max() < 1e-7, np.abs(got - r).max()


def test_imu_rate_noise_bias_and_frame():
    r = _exp_so3(np.array([0.3, -1.1, 0.7]))
    cfg = small(omega_amp_dps=(100.0, 200.0, 50.0), duration_s=2.0, gyro_noise_rad_s=0.01,
                gyro_bias_rad_s=(0.02, -0.03, 0.01), r_cam_imu=r.tolist())
    rec = SyntheticRecording(cfg)
    imu = rec.imu()
    assert np.array_equal(np.diff(imu.t_us), np.full(len(imu) - 1, 1000)), "not 1 kHz"
    assert imu.t_us[0] == 0 and imu.t_us[-1] == 2_000_000, (imu.t_us[0], imu.t_us[-1])
    assert np.allclose(rec.camera().r_cam_imu, r)
    expect = rec.true_omega(imu.t_us) @ r                    # r^T omega_cam, row-wise
    res = imu.gyro - expect
    n = len(imu)
    bias = res.mean(axis=0)
    for axis in range(3):
        assert abs(bias[axis] - cfg.gyro_bias_rad_s[axis]) < 5 * 0.01 / math.sqrt(n), \
            f"axis {axis}: bias {bias[axis]} != {cfg.gyro_bias_rad_s[axis]}"
        std = res[:, axis].std()
        assert abs(std - 0.01) < 0.001, f"axis {axis}: noise std {std} != 0.01"
    back = (r @ (imu.gyro - np.asarray(cfg.gyro_bias_rad_s)).T).T
    err = np.abs(back - rec.true_omega(imu.t_us)).max()
    assert err < 6 * 0.01, f"r_cam_imu @ (gyro - bias) is {err} rad/s from true_omega"


def test_true_omega_shape_and_value():
    cfg = small(omega_amp_dps=(10.0, 0.0, 0.0), omega_freq_hz=(1.0, 1.0, 1.0),
                omega_offset_dps=(0.0, 5.0, 0.0))
    rec = SyntheticRecording(cfg)
    assert rec.true_omega(250_000).shape == (3,)
    assert np.allclose(rec.true_omega(250_000), np.radians([10.0, 5.0, 0.0]))
    assert rec.true_omega([0, 1, 2]).shape == (3, 3)


# ---- ground truth ---------------------------------------------------------------------------


def test_ground_truth_box_is_union_over_window():
    obj = ObjectSpec(size_px=(20, 20), start_px=(50, 60), velocity_pxps=(100, 0))
    rec = SyntheticRecording(small(objects=(obj,), duration_s=0.1))
    gt = rec.ground_truth(10_000, t_origin_us=0)
    assert len(gt) == 10
    assert gt[0] == [Box(50, 40, 70, 61, 0, True)], gt[0]
    assert gt[3] == [Box(50, 43, 70, 64, 0, True)], gt[3]
    assert gt[0][0].centre == (60, 50)
    auto = rec.ground_truth(10_000)
    assert len(auto) == 10 and rec.first_event_us() < 10_000
    with pytest.raises(InputError) as err:
        rec.ground_truth(0)
    assert str(err.value) == "option window_us: must be a positive integer, not 0"


def test_ground_truth_boxes_contain_object_events():
    rec = SyntheticRecording(ROTATING.replace(duration_s=0.1))
    ev, lab = labelled(rec)
    t0 = rec.first_event_us()
    gt = rec.ground_truth(10_000)
    win = (ev["t"] - t0) // 10_000
    for obj in range(2):
        mine = lab == obj
        assert mine.sum() > 200, f"object {obj}: only {mine.sum()} events"
        inside = np.zeros(len(ev), dtype=bool)
        for k, boxes in enumerate(gt):
            for b in boxes:
                if b.object_id == obj:
                    sel = mine & (win == k)
                    inside[sel] = b.contains(ev["y"][sel], ev["x"][sel])
        frac = inside[mine].mean()
        assert frac > 0.97, f"object {obj}: {frac:.3f} of its events inside its boxes"


def test_ground_truth_start_frame_follows_the_compensated_object():
    """frame="warped": the object's positions seen from the attitude at the warp's reference
    time (the window start by default). A
    world-fixed object that does not move is a constant box there (the camera's motion is
    compensated away), while its image box grows with the rotation; a still camera gives the
    same boxes in both frames."""
    still = ObjectSpec(size_px=(12, 12), start_px=(60, 45), velocity_pxps=(0, 0))
    rec = SyntheticRecording(small(omega_offset_dps=(0.0, 200.0, 0.0), objects=(still,),
                                   duration_s=0.04, **QUIET))
    image = rec.ground_truth(20_000, 0)
    start = rec.ground_truth(20_000, 0, frame="warped")
    for k in range(2):
        b, s = image[k][0], start[k][0]
        w_img, w_start = b.col_max - b.col_min + 1, s.col_max - s.col_min + 1
        # 200 deg/s = 3.49 rad/s at f = 100: 7 px of image motion in 20 ms
        assert w_img >= 12 + 6, f"window {k}: image box {w_img} px wide, expected >= 18"
        assert w_start <= 13, f"window {k}: start-frame box {w_start} px wide, expected <= 13"
        assert s.row_max - s.row_min == b.row_max - b.row_min, f"window {k}: rows differ"
        assert not s.moving and not b.moving, f"window {k}: a world-fixed object moved"
    # window 0 starts at R = I: its start-frame box is the reference-plane box
    assert (start[0][0].col_min, start[0][0].col_max) == (54, 66), start[0]
    # the window centre as reference: the box sits where the camera looks at mid-window,
    # 3.5 px (half the window's image motion) from the start frame's box
    centre = rec.ground_truth(20_000, 0, frame="warped", reference_us=10_000)
    shift = (centre[0][0].col_min + centre[0][0].col_max) / 2 - 60
    assert abs(abs(shift) - 3.5) <= 1.0, f"centre-frame box shifted by {shift} px, expected 3.5"
    plain = SyntheticRecording(small(objects=(ObjectSpec(),), duration_s=0.03))
    assert plain.ground_truth(10_000, 0, frame="warped") == plain.ground_truth(10_000, 0)
    with pytest.raises(InputError) as err:
        rec.ground_truth(10_000, frame="world")
    assert str(err.value) == "option frame: must be 'image' or 'warped', not 'world'"
    with pytest.raises(InputError) as err:
        rec.ground_truth(10_000, frame="warped", reference_us=20_000)
    assert str(err.value) == ("option reference_us: must be an integer in [0, window_us], "
                              "not 20000")


def test_ground_truth_end_extent_is_the_last_position():
    obj = ObjectSpec(size_px=(20, 20), start_px=(50, 60), velocity_pxps=(100, 0))
    rec = SyntheticRecording(small(objects=(obj,), duration_s=0.1))
    union = rec.ground_truth(10_000, t_origin_us=0)
    end = rec.ground_truth(10_000, t_origin_us=0, extent="end")
    # window 0: the centre moves from x = 50 to 51.0 (at 9,999 us); one sample covers
    # floor(x - 10 + 0.5) .. ceil(x + 10 - 0.5)
    assert union[0] == [Box(50, 40, 70, 61, 0, True)], union[0]
    assert end[0] == [Box(50, 41, 70, 61, 0, True)], end[0]
    for k, (u, e) in enumerate(zip(union, end)):
        assert len(u) == len(e) == 1, f"window {k}: {u}, {e}"
        assert u[0].col_min < e[0].col_min and e[0].col_max == u[0].col_max, f"window {k}"
        assert 19 <= e[0].col_max - e[0].col_min <= 20, f"window {k}: end box {e[0]}"
        assert e[0].moving, f"window {k}: moving is the window's displacement"
    with pytest.raises(InputError) as err:
        rec.ground_truth(10_000, extent="last")
    assert str(err.value) == "option extent: must be 'window' or 'end', not 'last'"


def test_ground_truth_hidden_and_static_objects():
    gone = ObjectSpec(start_px=(-100, 45), velocity_pxps=(0, 0))
    still = ObjectSpec(start_px=(60, 45), velocity_pxps=(0, 0))
    rec = SyntheticRecording(small(objects=(gone, still), duration_s=0.03))
    gt = rec.ground_truth(10_000, 0)
    assert [[(b.object_id, b.moving) for b in w] for w in gt] == [[(1, False)]] * 3, gt


def test_bounce_reflects_at_wall():
    obj = ObjectSpec(size_px=(10, 10), start_px=(80, 45), velocity_pxps=(200, 0),
                     bounce=(-math.inf, -math.inf, 100.0, math.inf))
    rec = SyntheticRecording(small(objects=(obj,), duration_s=0.3))
    gt = rec.ground_truth(10_000, 0)
    right = [w[0].col_max for w in gt]
    assert max(right) == 100, f"the object's edge reached column {max(right)}, wall at 100"
    assert right[-1] < right[len(right) // 2], "the object did not come back"


# ---- configuration and presets -------------------------------------------------------------


def test_config_errors_name_the_field():
    with pytest.raises(InputError) as err:
        SceneConfig(duration_s=-1)
    assert str(err.value) == "SceneConfig.duration_s: must be > 0, not -1.0"
    with pytest.raises(InputError) as err:
        SceneConfig(r_cam_imu=((1, 0, 0), (0, 1, 0), (0, 0, 2)))
    assert str(err.value).startswith("SceneConfig.r_cam_imu: must be a 3x3 rotation")
    with pytest.raises(InputError) as err:
        ObjectSpec(shape="star")
    assert str(err.value) == "ObjectSpec.shape: must be 'disc' or 'rect', not 'star'"


def test_preset_errors():
    with pytest.raises(InputError) as err:
        make_scene("nope")
    assert str(err.value).startswith("option --preset: unknown preset 'nope'; presets: static,")
    with pytest.raises(InputError) as err:
        PRESETS["static"](colour=3)
    assert str(err.value).startswith("option colour: preset static has no parameter 'colour'")
    with pytest.raises(InputError) as err:
        PRESETS["dynamic_1"](duration_s=0)
    assert str(err.value) == "option duration_s: must be > 0, not 0"
    assert parse_override("rotation_dps=200") == ("rotation_dps", 200.0)
    assert parse_override("rotation_dps=1,2,3") == ("rotation_dps", (1.0, 2.0, 3.0))
    assert parse_override("n_objects=2") == ("n_objects", 2)
    assert parse_override("contrast=0.3") == ("contrast", 0.3)
    with pytest.raises(InputError) as err:
        parse_override("seed")
    assert str(err.value) == "option --set: expected key=value, not 'seed'"


def test_preset_overrides():
    cfg = PRESETS["dynamic_2"](seed=4, rotation_dps=300, n_objects=4, speed_pxps=50,
                               size_px=20, noise_hz=0.5, duration_s=0.2, contrast=0.3)
    assert cfg.seed == 4 and cfg.duration_s == 0.2 and cfg.noise_rate_hz == 0.5
    assert cfg.contrast == 0.3 and max(cfg.omega_amp_dps) == 300.0
    assert len(cfg.objects) == 4
    assert math.isclose(math.hypot(*cfg.objects[0].velocity_pxps), 50.0)
    assert max(cfg.objects[0].size_px) == 20.0
    assert PRESETS["static"](n_objects=2).objects[1] == PRESETS["static"](n_objects=2).objects[1]
    assert PRESETS["dynamic_object_4"](n_objects=1).objects == \
        PRESETS["dynamic_object_4"]().objects[:1]
    assert PRESETS["static"](rotation_dps=(1, 2, 3)).omega_amp_dps == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("name", list(PRESETS) + list(EXTRA_PRESETS))
def test_every_preset_builds_and_yields_events(name):
    cfg = preset(name)()
    assert cfg.width == 240 and cfg.height == 180 and cfg.noise_rate_hz > 0
    assert cfg.hot_pixels > 0 and cfg.gyro_noise_rad_s > 0 and any(cfg.gyro_bias_rad_s)
    rotating = name == "dynamic_camera" or name.startswith("dynamic_") and \
        not name.startswith("dynamic_object")
    peak = max(cfg.omega_amp_dps) + max(np.abs(cfg.omega_offset_dps))
    assert (50 <= peak <= 500) if rotating else peak == 0, f"{name}: peak {peak} deg/s"
    n_obj = {"static": 0, "dynamic_camera": 0, "dynamic_object_1": 1, "dynamic_object_2": 1,
             "dynamic_object_3": 2, "dynamic_object_4": 3, "dynamic_1": 1, "dynamic_2": 2,
             "dynamic_3": 3, "dynamic_slow_1": 1, "dynamic_slow_2": 2, "dynamic_slow_3": 3}[name]
    assert len(cfg.objects) == n_obj
    if name in ("dynamic_1", "dynamic_2", "dynamic_3"):
        # UAV collision scenes: textured objects at several hundred px/s
        for i, o in enumerate(cfg.objects):
            speed = math.hypot(*o.velocity_pxps)
            assert 0.3 <= o.texture_contrast <= 0.8, f"{name}: object {i} texture"
            assert 300 <= speed <= 1500, f"{name}: object {i} at {speed:.0f} px/s"
    for o in cfg.objects:
        assert 15 <= max(o.size_px) <= 40, f"{name}: object size {o.size_px}"
    if name in ("dynamic_object_2", "dynamic_object_4"):
        assert any(o.bounce is not None for o in cfg.objects), f"{name}: nothing bounces"
    rec = SyntheticRecording(cfg.replace(duration_s=0.03 if rotating else 0.1))
    ev, lab = labelled(rec)
    assert len(ev) > 0, f"{name}: no events"
    n_bg, n_ob = int((lab == LABEL_BACKGROUND).sum()), int((lab >= 0).sum())
    if rotating:
        assert n_bg > 4 * max(n_ob, 1), f"{name}: background {n_bg}, objects {n_ob}"
    else:
        assert n_bg == 0, f"{name}: static camera made {n_bg} background events"
    if n_obj:
        assert n_ob > 0, f"{name}: objects made no events"
        assert any(rec.ground_truth(10_000)), f"{name}: no ground-truth boxes"


def test_extra_presets_are_outside_all():
    assert set(EXTRA_PRESETS) == {"dynamic_slow_1", "dynamic_slow_2", "dynamic_slow_3"}
    assert not set(EXTRA_PRESETS) & set(PRESETS)
    # the first study's rotating scenes, unchanged: untextured disc at 120 px/s
    o = EXTRA_PRESETS["dynamic_slow_1"]().objects[0]
    assert o.velocity_pxps == (120.0, 0.0) and o.texture_contrast == 0.0, o
    assert make_scene("dynamic_slow_2", duration_s=0.01).config.name == "dynamic_slow_2"


def test_demo_scene():
    rec = demo_scene()
    cfg = rec.config
    assert cfg.duration_s == 0.3 and len(cfg.objects) == 2 and cfg.rotates
    assert rec.camera().width == 240 and rec.camera().fx == 200.0
    gt = rec.ground_truth(10_000)
    assert len(gt) == 30 and all(len(w) >= 1 for w in gt)


def test_replace_moves_the_centre_with_the_frame():
    cfg = SceneConfig().replace(width=346, height=260)
    assert (cfg.cx, cfg.cy) == (172.5, 129.5)
    assert SceneConfig(cx=100.0).replace(width=346).cx == 100.0
    with pytest.raises(InputError) as err:
        SceneConfig().replace(colour=1)
    assert str(err.value) == "SceneConfig has no field 'colour'"
