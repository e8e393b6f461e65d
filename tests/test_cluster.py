"""host.cluster: the fast path gives sklearn's DBSCAN partition and detections exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evcollide.golden.morphology import open4x4
from evcollide.host.cluster import Detection, benchmark_cluster, cluster_labels, cluster_mask


def _same_as_sklearn(mask, eps=50.0, scale=1, what=""):
    fast = cluster_labels(mask, eps, method="fast", scale=scale)
    slow = cluster_labels(mask, eps, method="sklearn", scale=scale)
    assert fast.shape == slow.shape, f"{what}: {fast.shape} labels vs {slow.shape}"
    bad = np.flatnonzero(fast != slow)
    if bad.size:
        rr, cc = np.nonzero(mask)
        i = bad[0]
        raise AssertionError(f"{what}: {bad.size} pixels differ, first pixel {i} at "
                             f"(row, col) = ({rr[i]}, {cc[i]}): fast {fast[i]}, sklearn {slow[i]}")
    for min_extent in (0, 5):
        df = cluster_mask(mask, eps, min_extent=min_extent, method="fast", scale=scale)
        ds = cluster_mask(mask, eps, min_extent=min_extent, method="sklearn", scale=scale)
        assert df == ds, f"{what}, min_extent {min_extent}: detections\n{df}\n!=\n{ds}"
    return fast


@pytest.mark.parametrize("density", [0.0005, 0.003, 0.02, 0.1, 0.4])
@pytest.mark.parametrize("eps", [1.0, 1.5, 3.0, 7.3, 20.0, 50.0])
def test_sparse_noise(density, eps):
    rng = np.random.default_rng(int(density * 1e4) + int(eps * 10))
    m = rng.random((70, 110)) < density
    _same_as_sklearn(m, eps, what=f"noise {density} eps {eps}")


def test_opened_blobs_full_frame():
    rng = np.random.default_rng(11)
    m = np.zeros((180, 240), bool)
    for _ in range(25):
        r, c = rng.integers(0, 180), rng.integers(0, 240)
        h, w = rng.integers(3, 25, 2)
        m[r:r + h, c:c + w] = True
    m &= rng.random(m.shape) < 0.97
    m = open4x4(m)
    n_clusters = {}
    for eps in (5.0, 12.0, 30.0, 50.0):
        n_clusters[eps] = _same_as_sklearn(m, eps, what=f"blobs eps {eps}").max() + 1
    assert n_clusters[5.0] >= 5, f"the test needs several clusters: {n_clusters}"


@pytest.mark.parametrize("offset,linked", [((30, 40), True), ((40, 30), True), ((0, 50), True),
                                           ((50, 0), True), ((14, 48), True), ((48, -14), True),
                                           ((0, 51), False), ((1, 50), False),
                                           ((36, 36), False), ((35, 35), True)])
def test_pairs_at_the_radius(offset, linked):
    """Two 2-pixel blobs: linked iff a pixel pair is within 50 (inclusive, like sklearn)."""
    m = np.zeros((120, 140), bool)
    r0, c0 = 10, 60
    m[r0, c0:c0 + 2] = True
    r1, c1 = r0 + offset[0], c0 + 1 + offset[1]  # offset from the blob's right pixel
    m[r1, c1:c1 + 2] = True
    labels = _same_as_sklearn(m, 50.0, what=f"pair {offset}")
    assert (labels.max() == 0) == linked, f"pair {offset}: labels {labels}"


def test_distance_sqrt_2501_needs_eps_50_01():
    m = np.zeros((60, 60), bool)
    m[0, 0:2] = True
    m[50, 2:4] = True  # nearest pair (0, 1) - (50, 2): sqrt(2501) = 50.0099...
    assert _same_as_sklearn(m, 50.0, what="eps 50").tolist() == [0, 0, 1, 1], "split at 50"
    assert _same_as_sklearn(m, 50.01, what="eps 50.01").tolist() == [0] * 4, "joined at 50.01"


def test_lines_single_pixels_empty_full():
    m = np.zeros((100, 100), bool)
    m[5, 3:90] = True                   # horizontal
    m[20:95, 50] = True                 # vertical, crossing nothing
    idx = np.arange(60)
    m[30 + idx // 2, idx] = True        # shallow diagonal
    m[99, 99] = True                    # lone corner pixel
    for eps in (1.0, 1.5, 10.0, 50.0):
        _same_as_sklearn(m, eps, what=f"lines eps {eps}")
    one = np.zeros((7, 9), bool)
    one[3, 4] = True
    assert cluster_labels(one).tolist() == [-1] and cluster_mask(one) == [], "single pixel"
    assert cluster_mask(np.zeros((720, 1280), bool)) == [], "empty mask"
    assert cluster_labels(np.zeros((0, 5), bool)).size == 0, "zero-size mask"
    full = np.ones((40, 50), bool)
    _same_as_sklearn(full, 50.0, what="full")
    assert cluster_mask(full) == [Detection(center=(19, 24), bbox=(0, 0, 39, 49), pixels=2000)]


def test_extent_filter_centre_and_order():
    m = np.zeros((80, 80), bool)
    m[60:67, 2:9] = True    # 7x7: extents 6 > 5, kept; its first pixel comes second
    m[10:16, 40:60] = True  # 6 rows: row extent 5, dropped
    m[20:30, 70:77] = True  # 10 x 7, kept; first pixel first
    m[40:60, 20:26] = True  # 6 columns: column extent 5, dropped
    det = cluster_mask(m, eps=3.0)
    assert det == [Detection(center=(24, 73), bbox=(20, 70, 29, 76), pixels=70),
                   Detection(center=(63, 5), bbox=(60, 2, 66, 8), pixels=49)], f"{det}"
    assert cluster_mask(m, eps=3.0, method="sklearn") == det, "sklearn"
    assert len(cluster_mask(m, eps=3.0, min_extent=4)) == 4, "min_extent 4 keeps all four"


def test_scale_gives_full_resolution_boxes():
    m = np.zeros((40, 60), bool)
    m[3:6, 10:13] = True   # binned 3x3 block at scale 4: full-res rows 12..23, cols 40..51
    m[3, 22] = True        # 10 binned columns away = 40 px at scale 4 (<= 50: same cluster)
    m[30, 50] = True       # far away: noise
    det = cluster_mask(m, scale=4)
    assert det == [Detection(center=(17, 65), bbox=(12, 40, 23, 91), pixels=10)], f"{det}"
    for scale in (2, 4, 8):
        _same_as_sklearn(m, 50.0, scale=scale, what=f"scale {scale}")
    # at scale 8 the lone pixel at 10 binned columns = 80 px is noise: the box shrinks
    assert cluster_mask(m, scale=8)[0].bbox == (24, 80, 47, 103), "scale 8"


def test_min_samples_above_two_falls_back_to_sklearn():
    rng = np.random.default_rng(2)
    m = rng.random((50, 70)) < 0.05
    for ms in (3, 5):
        a = cluster_labels(m, 4.0, min_samples=ms, method="fast")
        b = cluster_labels(m, 4.0, min_samples=ms, method="sklearn")
        assert np.array_equal(a, b), f"min_samples {ms}"
        assert (a == -1).any(), "min_samples > 2 should leave some noise here"


@pytest.mark.parametrize("method", ["optics", "meanshift", "kmeans"])
def test_alternatives_find_two_separate_blobs(method):
    m = np.zeros((120, 200), bool)
    m[10:22, 10:22] = True
    m[80:92, 150:170] = True
    det = cluster_mask(m, method=method)
    assert [d.bbox for d in det] == [(10, 10, 21, 21), (80, 150, 91, 169)], f"{method}: {det}"


def test_bad_arguments():
    m = np.zeros((4, 4), bool)
    with pytest.raises(ValueError, match="bool"):
        cluster_mask(m.astype(np.uint8))
    with pytest.raises(ValueError, match="method must be one of"):
        cluster_mask(m, method="hdbscan")
    with pytest.raises(ValueError, match="eps must be positive"):
        cluster_mask(m, eps=0)
    with pytest.raises(ValueError, match="scale must be"):
        cluster_mask(m, scale=0)


def test_benchmark_structure():
    out = benchmark_cluster(n_pixels_list=(1500,), seed=1, repeats=1)
    row = out["masks"][0]
    assert row["n_pixels"] == row["pixels"] >= 1500 and row["same"], f"{row}"
    assert row["fast_ms"] > 0 and row["sklearn_ms"] > 0, f"{row}"
    assert out["cluster_speedup_vs_sklearn"] is None, "no mask >= 10k pixels was asked for"


@st.composite
def _masks(draw):
    h = draw(st.integers(1, 40))
    w = draw(st.integers(1, 60))
    seed = draw(st.integers(0, 2 ** 31))
    density = draw(st.sampled_from([0.01, 0.05, 0.2, 0.6]))
    rng = np.random.default_rng(seed)
    m = rng.random((h, w)) < density
    if draw(st.booleans()):
        m = open4x4(m | (rng.random((h, w)) < 0.5))
    return m


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(m=_masks(), eps=st.sampled_from([1.0, 1.9, 2.0, 4.5, 9.0, 15.0, 50.0]),
       scale=st.sampled_from([1, 2, 4]))
def test_property_fast_equals_sklearn(m, eps, scale):
    _same_as_sklearn(m, eps, scale=scale, what=f"{m.shape} eps {eps} scale {scale}")


@pytest.mark.parametrize("rounds", [0, 1])
def test_components_fallback_to_scipy(monkeypatch, rounds):
    """The union-find hands unfinished graphs to scipy: same partition either way."""
    import evcollide.host.cluster as cluster

    monkeypatch.setattr(cluster, "_MAX_ROUNDS", rounds)
    rng = np.random.default_rng(4)
    m = rng.random((70, 110)) < 0.05
    for eps in (1.5, 5.0, 50.0):
        _same_as_sklearn(m, eps, what=f"{rounds} rounds, eps {eps}")
