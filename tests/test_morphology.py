"""golden.morphology against OpenCV (the oracle), bit for bit, edges included."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from evcollide.golden.morphology import (apply_morphology, close4x4, dilate4x4, erode4x4,
                                         open4x4, rank_erode4x4)
from evcollide.golden.params import MORPHOLOGIES

KERNEL = np.ones((4, 4), np.uint8)
SIZES = [(180, 240), (260, 346), (180, 320), (720, 1280), (1, 1), (3, 5), (5, 3), (4, 4),
         (1, 9), (9, 1), (2, 2)]
DENSITIES = [0.0, 0.05, 0.5, 0.8, 0.95, 1.0]


def _cv(op: str, m: np.ndarray) -> np.ndarray:
    u = m.astype(np.uint8)
    if op == "erode":
        return cv2.erode(u, KERNEL).astype(bool)
    if op == "dilate":
        return cv2.dilate(u, KERNEL).astype(bool)
    if op == "open":
        return cv2.morphologyEx(u, cv2.MORPH_OPEN, KERNEL).astype(bool)
    if op == "close":
        return cv2.morphologyEx(u, cv2.MORPH_CLOSE, KERNEL).astype(bool)
    if op == "close_open":
        closed = cv2.morphologyEx(u, cv2.MORPH_CLOSE, KERNEL)
        return cv2.morphologyEx(closed, cv2.MORPH_OPEN, KERNEL).astype(bool)
    if op == "none":
        return m.copy()
    raise AssertionError(op)


OURS = {"erode": erode4x4, "dilate": dilate4x4, "open": open4x4, "close": close4x4,
        "close_open": lambda m: apply_morphology(m, "close_open"),
        "none": lambda m: apply_morphology(m, "none")}


def _assert_same(got: np.ndarray, want: np.ndarray, what: str):
    assert got.dtype == np.bool_ and got.shape == want.shape, f"{what}: {got.dtype} {got.shape}"
    bad = np.argwhere(got != want)
    assert bad.size == 0, (f"{what}: {len(bad)} pixels differ, first at (row, col) = "
                           f"{tuple(bad[0])}: ours {got[tuple(bad[0])]}, cv2 {want[tuple(bad[0])]}")


@pytest.mark.parametrize("shape", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_every_op_matches_cv2_on_random_masks(shape):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    for density in DENSITIES:
        m = rng.random(shape) < density
        for op, fn in OURS.items():
            _assert_same(fn(m), _cv(op, m), f"{op} {shape} density {density}")


@pytest.mark.parametrize("shape", [(180, 240), (20, 30), (6, 7)])
def test_blobs_and_edges_match_cv2(shape):
    """Blocky masks (what survives openings) with set pixels on every edge and corner."""
    rng = np.random.default_rng(7)
    for trial in range(20):
        m = np.kron(rng.random((shape[0] // 3 + 1, shape[1] // 3 + 1)) < 0.4,
                    np.ones((3, 3), bool))[:shape[0], :shape[1]].copy()
        m[0, :] |= rng.random(shape[1]) < 0.7
        m[-1, :] |= rng.random(shape[1]) < 0.7
        m[:, 0] |= rng.random(shape[0]) < 0.7
        m[:, -1] |= rng.random(shape[0]) < 0.7
        for op, fn in OURS.items():
            _assert_same(fn(m), _cv(op, m), f"{op} {shape} trial {trial}")


def test_every_single_pixel_position_dilate_and_erode():
    """Exhaustive on a 6x7 frame: one set pixel (dilate) and one clear pixel (erode)."""
    for r in range(6):
        for c in range(7):
            m = np.zeros((6, 7), bool)
            m[r, c] = True
            _assert_same(dilate4x4(m), _cv("dilate", m), f"dilate single pixel at {(r, c)}")
            _assert_same(erode4x4(~m), _cv("erode", ~m), f"erode single hole at {(r, c)}")


def test_anchor_shifts_square_by_one():
    """The documented effect of anchor (2, 2): a 4x4 square at rows/cols 3..6 opens to 4..7."""
    m = np.zeros((12, 12), bool)
    m[3:7, 3:7] = True
    out = open4x4(m)
    want = np.zeros((12, 12), bool)
    want[4:8, 4:8] = True
    _assert_same(out, want, "open of a 4x4 square")
    # window of dilation: rows r-2..r+1
    one = np.zeros((8, 8), bool)
    one[3, 3] = True
    assert np.array_equal(np.argwhere(dilate4x4(one)).min(0), [2, 2]), "dilate min corner"
    assert np.array_equal(np.argwhere(dilate4x4(one)).max(0), [5, 5]), "dilate max corner"


def test_corner_blob_survives_opening():
    """Border: outside counts as set for erosion, so a 4x4 blob in a corner survives."""
    for r0, c0 in [(0, 0), (0, 6), (6, 0), (6, 6)]:
        m = np.zeros((10, 10), bool)
        m[r0:r0 + 4, c0:c0 + 4] = True
        out = open4x4(m)
        assert out.any(), f"corner blob at {(r0, c0)} vanished"
        _assert_same(out, _cv("open", m), f"corner blob at {(r0, c0)}")


def test_input_untouched_and_validated():
    m = np.random.default_rng(1).random((30, 40)) < 0.5
    keep = m.copy()
    for mode in MORPHOLOGIES:
        apply_morphology(m, mode)
    assert np.array_equal(m, keep), "input mask was modified"
    with pytest.raises(ValueError, match="bool"):
        open4x4(m.astype(np.uint8))
    with pytest.raises(ValueError, match="2-D"):
        open4x4(np.zeros((2, 3, 4), bool))
    with pytest.raises(ValueError, match="morphology must be one of"):
        apply_morphology(m, "opening")


def _cv_rank(m: np.ndarray, k: int) -> np.ndarray:
    """The oracle of the rank erosion: the 4x4 window's count by ``cv2.filter2D`` (anchor
    (2, 2), outside the image 0), compared with k."""
    count = cv2.filter2D(m.astype(np.float32), -1, KERNEL.astype(np.float32), anchor=(2, 2),
                         borderType=cv2.BORDER_CONSTANT)
    return np.rint(count) >= k


@pytest.mark.parametrize("shape", [(180, 240), (3, 5), (4, 4), (1, 9), (2, 2), (7, 1)])
@pytest.mark.parametrize("k", [1, 5, 11, 12, 15])
def test_rank_erosion_equals_the_window_count(shape, k):
    rng = np.random.default_rng(k * 1000 + shape[0])
    for d in (0.05, 0.5, 0.8, 0.95, 1.0):
        m = rng.random(shape) < d
        _assert_same(rank_erode4x4(m, k), _cv_rank(m, k), f"rank {k} {shape} density {d}")


def test_rank_erosion_at_16_is_the_erosion_and_keeps_sparse_bands_below():
    rng = np.random.default_rng(5)
    m = rng.random((40, 50)) < 0.7
    assert np.array_equal(rank_erode4x4(m, 16), _cv("erode", m)), "k = 16 is not cv2.erode"
    assert np.array_equal(apply_morphology(m, "open", 16), _cv("open", m))
    assert np.array_equal(apply_morphology(m, "close_open", 16), _cv("close_open", m))
    # the closing's erosion stays the full one: close_open at rank k is rank-open of the closing
    assert np.array_equal(apply_morphology(m, "close_open", 12),
                          dilate4x4(rank_erode4x4(close4x4(m), 12)))
    # a 3 px band: the 4x4 opening removes it, 12 of 16 keeps it
    band = np.zeros((20, 30), dtype=bool)
    band[8:11, 5:25] = True
    assert not open4x4(band).any(), "the 4x4 opening should remove a 3 px band"
    kept = apply_morphology(band, "open", 12)
    assert kept[8:11, 8:22].all(), f"rank 12 lost the band: {np.argwhere(~kept[8:11, 8:22])}"
    # scattered pixels at 25 % density do not survive rank 12
    sparse = rng.random((60, 60)) < 0.25
    assert not apply_morphology(sparse, "open", 12).any(), "rank 12 kept scattered pixels"
    # hand count at one pixel: rows 0..3, columns 0..3 hold 12 set pixels
    one = np.zeros((6, 6), dtype=bool)
    one[0:4, 0:3] = True
    assert rank_erode4x4(one, 12)[2, 2] and not rank_erode4x4(one, 13)[2, 2]


def test_rank_erosion_border_counts_as_clear():
    # OpenCV's border (outside set) would pass the top-left pixel with nothing set (12 of its
    # 16 lie outside) and make a detection of the corner; below 16 the border is clear
    empty = np.zeros((10, 12), dtype=bool)
    assert not rank_erode4x4(empty, 12).any()
    full = np.ones((10, 12), dtype=bool)
    got = rank_erode4x4(full, 12)
    assert not got[0, :].any() and not got[:, 0].any(), "a border pixel lacks 12 inside"
    assert got[2:-1, 2:-1].all() and got[1, 2] and got[2, 1]    # 12 of 16 inside
    assert rank_erode4x4(full, 8)[0, 2] and not rank_erode4x4(full, 8)[0, 1]  # 8 / 6 inside


@pytest.mark.parametrize("k", [0, 17, True, 2.5])
def test_rank_erosion_rejects_bad_ranks(k):
    with pytest.raises(ValueError, match=r"erosion rank must be an integer in 1\.\.16"):
        rank_erode4x4(np.zeros((4, 4), dtype=bool), k)
