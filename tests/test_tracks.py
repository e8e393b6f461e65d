"""Track-assisted splitting (host.tracks): hand-made windows of discs that approach, touch
and part, one object that a mask breaks in two, binned masks, and the profiles' switch."""

import numpy as np
import pytest

from evcollide.golden.params import PROFILES, profile
from evcollide.host.cluster import cluster_mask
from evcollide.host.tracks import TrackSplitter

H, W = 120, 200
WIN = 50_000   # us


def disc(mask, row, col, r=8):
    rr, cc = np.ogrid[:mask.shape[0], :mask.shape[1]]
    mask |= (rr - row) ** 2 + (cc - col) ** 2 <= r * r
    return mask


def window(*centres, r=8, shape=(H, W)):
    m = np.zeros(shape, dtype=bool)
    for row, col in centres:
        disc(m, row, col, r)
    return m


def run(splitter, masks, eps=20.0):
    out = []
    for k, m in enumerate(masks):
        det = cluster_mask(m, eps=eps, min_extent=5)
        out.append(splitter.split(m, det, k * WIN, (k + 1) * WIN))
    return out


def approaching():
    """Two discs 8 px per window towards each other on one row: apart, within eps (window 6),
    overlapping (window 7)."""
    return [window((60, 40 + 8 * k), (60, 160 - 8 * k)) for k in range(8)]


def test_two_objects_that_touch_stay_two():
    masks = approaching()
    plain = [cluster_mask(m, eps=20.0, min_extent=5) for m in masks]
    assert [len(d) for d in plain] == [2] * 6 + [1, 1]
    split = run(TrackSplitter(20.0), masks)
    assert [len(d) for d in split] == [2] * 8
    # each part is its own disc: the left part's box ends left of the right part's start
    for k in (6, 7):
        left, right = sorted(split[k], key=lambda d: d.center[1])
        assert left.bbox[3] < right.bbox[1]
        assert left.pixels + right.pixels == int(masks[k].sum())
    left, right = sorted(split[6], key=lambda d: d.center[1])
    assert left.center == (60, 88) and right.center == (60, 112)


def test_crossing_objects_are_split_while_they_overlap():
    # rows 60 and 68: the discs overlap while they pass each other
    masks = [window((60, 30 + 20 * k), (68, 170 - 20 * k)) for k in range(8)]
    plain = [len(cluster_mask(m, eps=20.0, min_extent=5)) for m in masks]
    split = [len(d) for d in run(TrackSplitter(20.0), masks)]
    assert min(plain) == 1
    assert split == [2] * 8


def test_no_tracks_no_change():
    """Windows without two tracks of age 2 (first two windows, one object) keep the
    clustering's detections exactly, order included."""
    s = TrackSplitter(20.0)
    masks = approaching()
    for k, m in enumerate(masks[:2]):
        det = cluster_mask(m, eps=20.0, min_extent=5)
        assert s.split(m, det, k * WIN, (k + 1) * WIN) == det
    one = [window((60, 40 + 10 * k)) for k in range(4)]
    s = TrackSplitter(20.0)
    for k, m in enumerate(one):
        det = cluster_mask(m, eps=20.0, min_extent=5)
        assert s.split(m, det, k * WIN, (k + 1) * WIN) == det
    assert s.splits == 0


def test_an_object_broken_in_two_is_not_split_again():
    """Two parts of one object move together: a window that sees them joined keeps them
    joined (the relative velocity is below min_rel_px_s)."""
    broken = [window((60, 40 + 10 * k), (60, 75 + 10 * k), r=6) for k in range(3)]  # gap > eps
    joined = [window((60, 40 + 10 * k), (60, 62 + 10 * k), r=6) for k in range(3, 5)]
    split = run(TrackSplitter(20.0), broken + joined)
    assert [len(d) for d in split] == [2, 2, 2, 1, 1]


def test_detections_in_raster_order_and_extent_filter():
    masks = approaching()
    masks = [m | window((10, 100), r=1) for m in masks]   # a speck: fails min_extent
    split = run(TrackSplitter(20.0), masks)
    for k, dets in enumerate(split):
        firsts = []
        flat = np.flatnonzero(masks[k])
        for d in dets:
            r0, c0, r1, c1 = d.bbox
            assert r1 - r0 > 5 and c1 - c0 > 5
            sub = np.zeros_like(masks[k])
            sub[r0:r1 + 1, c0:c1 + 1] = masks[k][r0:r1 + 1, c0:c1 + 1]
            firsts.append(np.flatnonzero(sub)[0])
        assert firsts == sorted(firsts)
        assert len(dets) == 2 and flat.size


def test_binned_mask_boxes_cover_whole_blocks():
    b = 2
    masks = [window((30, 20 + 5 * k), (30, 80 - 5 * k), r=4, shape=(H // b, W // b))
             for k in range(6)]
    s = TrackSplitter(20.0, scale=b)
    counts = []
    for k, m in enumerate(masks):
        det = cluster_mask(m, eps=20.0, min_extent=5, scale=b)
        out = s.split(m, det, k * WIN, (k + 1) * WIN)
        counts.append(len(out))
        for d in out:
            r0, c0, r1, c1 = d.bbox
            assert r0 % b == 0 and c0 % b == 0 and r1 % b == b - 1 and c1 % b == b - 1
    assert counts == [2] * 6


def test_profiles():
    assert PROFILES["default"].track_split
    assert not PROFILES["dissertation"].track_split
    assert not PROFILES["strict"].track_split
    assert PROFILES["strict"] == PROFILES["default"].replace(track_split=False)
    assert not profile("default", track_split=False).track_split
    with pytest.raises(ValueError):
        TrackSplitter(20.0, min_rel_px_s=-1)


def test_track_split_option():
    import argparse

    from evcollide.host.cli import _add_algorithm_options, _params
    ap = argparse.ArgumentParser()
    _add_algorithm_options(ap)
    assert _params(ap.parse_args([])).track_split
    assert not _params(ap.parse_args(["--no-track-split"])).track_split
    assert not _params(ap.parse_args(["--profile", "dissertation"])).track_split
    assert _params(ap.parse_args(["--profile", "dissertation", "--track-split"])).track_split


def test_pipeline_runs_the_tracks():
    """host.pipeline.run on a preset whose objects touch: the default splits what DBSCAN
    joins (each window counts its splits), `strict` (the default without the tracks) gives
    the clusters alone, on the same masks."""
    from evcollide.host.adaptive import profile_quantum_us
    from evcollide.host.pipeline import OmegaSource, RunConfig, run
    from evcollide.host.scenarios import make_scene
    rec = make_scene("dynamic_object_4", seed=1000, duration_s=0.6)
    cam = rec.camera()
    outs = {}
    for name in ("default", "strict"):
        params = PROFILES[name]
        omega = OmegaSource(cam, imu=rec.imu(), window_us=profile_quantum_us(params))
        outs[name] = list(run(rec, cam, omega, RunConfig(params=params)))
    on, off = outs["default"], outs["strict"]
    assert [np.array_equal(a.mask, b.mask) for a, b in zip(on, off)] == [True] * len(on)
    assert sum(o.extra["track_splits"] for o in on) > 0
    assert sum(len(o.detections) for o in on) > sum(len(o.detections) for o in off)
    assert all("track_splits" not in o.extra for o in off)
