"""Binary 4x4 morphology, bit-exact with OpenCV's ``erode`` / ``dilate`` / ``morphologyEx``.

The oracle is ``cv2.<op>(m.astype(np.uint8), ..., np.ones((4, 4), np.uint8))`` with OpenCV's
defaults:

* anchor ``(-1, -1)``, which OpenCV resolves to ``(ksize // 2, ksize // 2) = (2, 2)`` for the
  even 4x4 kernel. OpenCV does *not* reflect the kernel for dilation, so both operations use
  the same window: output pixel ``(r, c)`` looks at input rows ``r-2 .. r+1`` and columns
  ``c-2 .. c+1`` (two before, one after);
* border ``BORDER_CONSTANT`` with ``morphologyDefaultBorderValue()``: pixels outside the image
  count as 1 (set) for erosion and 0 (clear) for dilation, so neither operation is affected
  by the frame edge beyond what the window shape implies. In ``morphologyEx`` each inner
  operation uses its own default border, which is what the compositions here do.

All functions take a 2-D ``bool`` array (any shape, including 1x1 and empty dimensions) and
return a new ``bool`` array of the same shape; the input is never modified. They are separable
sliding minimum (erosion) / maximum (dilation) passes, a 4-wide row pass then a 4-wide column
pass, each done as two shifted ANDs/ORs (pairs, then pairs of pairs), so the cost is a handful
of whole-array boolean operations (an opening of 1280 x 720 takes about 1 ms on one core).
"""

from __future__ import annotations

import numpy as np

from .params import MORPHOLOGIES

__all__ = ["KERNEL", "ANCHOR", "erode4x4", "dilate4x4", "rank_erode4x4", "open4x4",
           "close4x4", "apply_morphology", "support3x3", "check_rank"]

#: Kernel size (square) and the anchor OpenCV uses for it (row, column).
KERNEL = 4
ANCHOR = (2, 2)

# Window offsets relative to the output pixel: -ANCHOR .. KERNEL-1-ANCHOR, i.e. -2 .. +1.
_BEFORE = ANCHOR[0]
_AFTER = KERNEL - 1 - ANCHOR[0]


def _check(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, not {m.ndim}-D with shape {m.shape}")
    if m.dtype != np.bool_:
        raise ValueError(f"mask must be a bool array, not {m.dtype}")
    return m


def _slide(m: np.ndarray, axis: int, fill: bool, op) -> np.ndarray:
    """``out[i] = op over m[i-2 .. i+1]`` along ``axis``, outside values ``fill``."""
    n = m.shape[axis]
    shape = list(m.shape)
    shape[axis] = n + KERNEL - 1
    p = np.empty(shape, dtype=np.bool_)
    idx = [slice(None), slice(None)]
    idx[axis] = slice(0, _BEFORE)
    p[tuple(idx)] = fill
    idx[axis] = slice(_BEFORE + n, None)
    p[tuple(idx)] = fill
    idx[axis] = slice(_BEFORE, _BEFORE + n)
    p[tuple(idx)] = m
    # Pairs: q[j] = p[j] op p[j+1]  (length n + 2); then out[i] = q[i] op q[i+2].
    a = [slice(None), slice(None)]
    b = [slice(None), slice(None)]
    a[axis] = slice(0, n + 2)
    b[axis] = slice(1, n + 3)
    q = op(p[tuple(a)], p[tuple(b)])
    a[axis] = slice(0, n)
    b[axis] = slice(2, n + 2)
    out = op(q[tuple(a)], q[tuple(b)])
    return np.ascontiguousarray(out)


def erode4x4(m: np.ndarray) -> np.ndarray:
    """Erosion: ``out[r, c]`` is set iff every pixel of ``m[r-2:r+2, c-2:c+2]`` inside the image
    is set (outside counts as set), as ``cv2.erode`` with a 4x4 kernel of ones."""
    m = _check(m)
    return _slide(_slide(m, 1, True, np.logical_and), 0, True, np.logical_and)


def dilate4x4(m: np.ndarray) -> np.ndarray:
    """Dilation: ``out[r, c]`` is set iff any pixel of ``m[r-2:r+2, c-2:c+2]`` inside the image
    is set (outside counts as clear), as ``cv2.dilate`` with a 4x4 kernel of ones."""
    m = _check(m)
    return _slide(_slide(m, 1, False, np.logical_or), 0, False, np.logical_or)


def check_rank(k) -> int:
    """``k`` as an int in 1..16 (the rank of a 4x4 erosion), else ValueError."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= int(k) <= 16:
        raise ValueError(f"erosion rank must be an integer in 1..16, not {k!r}")
    return int(k)


def rank_erode4x4(m: np.ndarray, k: int) -> np.ndarray:
    """"k of 16" erosion: ``out[r, c]`` is set iff at least ``k`` of the 16 pixels of
    ``m[r-2:r+2, c-2:c+2]`` are set. ``k = 16`` is :func:`erode4x4` exactly (outside the image
    counting as set, OpenCV's border). For ``k < 16`` outside the image counts as *clear*: with
    OpenCV's border a pixel near the frame's corner would pass with no set pixel at all (12
    of the top-left pixel's 16 lie outside), so the border would make detections of its own;
    counting it clear, a pixel near the border needs ``k`` set pixels inside the frame like
    any other. A sparse-tolerant erosion: an object whose mask has a few holes (one or two
    events missing in a 4x4 patch) survives an opening with ``k`` = 12, where the AND of 16
    removes it (docs/evaluation.md, "Ego-motion modes")."""
    m = _check(m)
    k = check_rank(k)
    if k == 16:
        return erode4x4(m)
    h, w = m.shape
    c = np.zeros((h + KERNEL, w + KERNEL), dtype=np.int32)
    c[_BEFORE + 1:_BEFORE + 1 + h, _BEFORE + 1:_BEFORE + 1 + w] = m
    c = c.cumsum(0).cumsum(1)
    # Window of output (r, c): padded rows r .. r+3, columns c .. c+3 (m's r-2 .. r+1).
    total = c[KERNEL:, KERNEL:] - c[:-KERNEL, KERNEL:] - c[KERNEL:, :-KERNEL] \
        + c[:-KERNEL, :-KERNEL]
    return np.ascontiguousarray(total[:h, :w] >= k)


def support3x3(m: np.ndarray, k: int) -> np.ndarray:
    """Raster-causal support filter: ``out[r, c]`` is set iff ``m[r, c]`` is set and at least
    ``k`` of its four neighbours that come *before* it in raster order are set: west ``(r,
    c-1)``, north-west ``(r-1, c-1)``, north ``(r-1, c)`` and north-east ``(r-1, c+1)``
    (outside the image counting as clear). ``k`` = 0 returns a copy.

    It runs before the 4x4 stages. An isolated background-activity pixel has no set
    neighbour and goes, so the closing cannot merge such pixels into blobs; a pixel of an
    object's outline keeps the neighbour it follows along the outline, so outlines lose only
    the first pixel (in raster order) of each piece. Why these four and not all eight: they
    are what a raster stream has already delivered when the pixel arrives (the line buffer
    holds the row above), so the stage adds one clock of latency and no row, where a
    symmetric 3x3 test needs the row below and adds a row to the window's close-to-mask time
    (docs/evaluation.md, "Background activity", measures both). The oracle is
    ``cv2.filter2D`` with the kernel of those four and ``BORDER_CONSTANT`` 0 (tests)."""
    m = _check(m)
    k = int(k)
    if not 0 <= k <= 4:
        raise ValueError(f"support k must be in 0..4, not {k}")
    if k == 0:
        return m.copy()
    h, w = m.shape
    p = np.zeros((h + 1, w + 2), dtype=np.uint8)
    p[1:, 1:w + 1] = m
    n = p[1:, 0:w] + p[:h, 0:w] + p[:h, 1:w + 1] + p[:h, 2:w + 2]
    return m & (n >= k)


def open4x4(m: np.ndarray) -> np.ndarray:
    """Opening: erosion then dilation (``cv2.MORPH_OPEN``)."""
    return dilate4x4(erode4x4(m))


def close4x4(m: np.ndarray) -> np.ndarray:
    """Closing: dilation then erosion (``cv2.MORPH_CLOSE``)."""
    return erode4x4(dilate4x4(m))


def apply_morphology(m: np.ndarray, mode: str, rank: int = 16) -> np.ndarray:
    """Apply one of :data:`golden.params.MORPHOLOGIES`: ``open`` (erode, dilate),
    ``close_open`` (close then open: dilate, erode, erode, dilate) or ``none`` (a copy). The
    opening's erosion is the rank-``rank`` erosion (:func:`rank_erode4x4`; 16: the AND of 16);
    the closing's is always the full one."""
    rank = check_rank(rank)
    if mode == "open":
        return dilate4x4(rank_erode4x4(m, rank))
    if mode == "close_open":
        return dilate4x4(rank_erode4x4(close4x4(m), rank))
    if mode == "none":
        return _check(m).copy()
    raise ValueError(f"morphology must be one of {', '.join(MORPHOLOGIES)}, not {mode!r}")
