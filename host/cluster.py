"""Host clustering: a window's binary mask -> obstacle detections (boxes and centres).

The published rule (REFERENCE_CODE.md, run.py): DBSCAN(eps=50, min_samples=2) on the
``(row, col)`` of the mask pixels taken in raster order; per cluster the bounding box of rows and
columns; kept only where both extents are ``> 5`` (``max - min > min_extent``); centre
``min + (max - min) // 2``; clusters in the order of sklearn's labels, i.e. of their first pixel
in raster order.

Methods of :func:`cluster_mask`:

* ``"fast"`` (default): exact for ``min_samples == 2``. There, a pixel with any neighbour within
  ``eps`` is a core point and an isolated pixel is noise, so the clusters are the connected
  components of the ``eps``-graph minus the singletons. The graph is built on row runs, not
  pixels (see :func:`cluster_labels`); about 100x faster than sklearn on masks of 10k pixels.
  For ``min_samples > 2`` it falls back to sklearn.
* ``"sklearn"``: ``sklearn.cluster.DBSCAN``, the oracle.
* Alternatives, for the evaluation only (not DBSCAN, not the published rule): ``"optics"``
  (sklearn OPTICS with ``max_eps = eps`` and DBSCAN extraction at ``eps``), ``"meanshift"``
  (sklearn MeanShift with ``bandwidth = eps``, bin seeding), ``"kmeans"`` (sklearn KMeans with
  ``k`` = the number of clusters the fast path finds, before the extent filter, since k-means
  cannot choose k itself; ``n_init=4``, ``random_state=0``). Their clusters are ordered by first
  pixel like the others; every pixel of meanshift/kmeans belongs to some cluster.

Binned masks (``scale = b > 1``): the clustering runs on full-resolution coordinates
``(row * b, col * b)`` with ``eps`` in full-resolution pixels, and the bounding box of a binned
pixel covers its whole ``b x b`` block: ``row_min = r_min * b``, ``row_max = r_max * b + b - 1``
(likewise columns). The extent filter and the centre use that full-resolution box;
``Detection.pixels`` counts mask pixels of the (binned) mask.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from fractions import Fraction
from math import isqrt

import numpy as np

__all__ = ["Detection", "METHODS", "cluster_mask", "cluster_labels", "detection_labels",
           "benchmark_cluster"]

METHODS = ("fast", "sklearn", "optics", "meanshift", "kmeans")


@dataclass(frozen=True)
class Detection:
    """One obstacle: ``center`` (row, col), ``bbox`` (row_min, col_min, row_max, col_max),
    inclusive, in full-resolution pixels; ``pixels``, the number of mask pixels in it."""

    center: tuple[int, int]
    bbox: tuple[int, int, int, int]
    pixels: int


def _check(mask, eps, min_samples, min_extent, method, scale) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.dtype != np.bool_:
        raise ValueError(f"mask must be a 2-D bool array, not {m.dtype} of shape {m.shape}")
    if not float(eps) > 0:
        raise ValueError(f"eps must be positive, not {eps!r}")
    if int(min_samples) < 1:
        raise ValueError(f"min_samples must be >= 1, not {min_samples!r}")
    if int(min_extent) < 0:
        raise ValueError(f"min_extent must be >= 0, not {min_extent!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    if int(scale) < 1:
        raise ValueError(f"scale must be >= 1, not {scale!r}")
    return m


def _radius2(eps: float, scale: int) -> int:
    """Largest integer n with n <= (eps / scale)^2, in exact rational arithmetic: integer
    offsets (dr, dc) of binned pixels are linked iff dr^2 + dc^2 <= n (eps inclusive)."""
    return int((Fraction(float(eps)) / int(scale)) ** 2)


def _runs(m: np.ndarray):
    """Row runs of set pixels in raster order: ``rows, a, b`` (inclusive columns), int64."""
    width = m.shape[1]
    idx = np.flatnonzero(m)
    if idx.size == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    brk = np.ones(idx.size, dtype=bool)
    brk[1:] = (np.diff(idx) != 1) | (idx[1:] % width == 0)
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:] - 1, idx.size - 1)
    first, last = idx[starts], idx[ends]
    return (first // width).astype(np.int64), first % width, last % width


def _components(n: int, src: list, dst: list) -> tuple[np.ndarray, int]:
    """Connected components of the undirected graph on ``n`` nodes with the given edges.

    Vectorised min-label hooking with full pointer jumping: each round every root that has an
    edge to a smaller root is hooked onto the smallest such root, then all pointers are
    shortcut to their roots. Opened masks converge in a few rounds (about 0.05 ms for the
    2k-run graphs of a 10k-pixel mask, against 0.2-0.4 ms through scipy's sparse matrix
    construction); after ``_MAX_ROUNDS`` rounds the contracted graph goes to
    ``scipy.sparse.csgraph.connected_components`` instead. Returns dense labels ``0..k-1``
    and ``k``.
    """
    s = np.concatenate(src) if src else np.zeros(0, dtype=np.int64)
    t = np.concatenate(dst) if dst else np.zeros(0, dtype=np.int64)
    lab = np.arange(n)
    for _ in range(_MAX_ROUNDS):
        ls, lt = lab[s], lab[t]
        cross = ls != lt
        if not cross.any():
            roots = lab == np.arange(n)  # each root is its component's smallest node
            return (np.cumsum(roots) - 1)[lab], int(np.count_nonzero(roots))
        s, t, ls, lt = s[cross], t[cross], ls[cross], lt[cross]
        np.minimum.at(lab, np.maximum(ls, lt), np.minimum(ls, lt))
        while True:
            jumped = lab[lab]
            if np.array_equal(jumped, lab):
                break
            lab = jumped
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(s.size, dtype=np.int8), (lab[s], lab[t])), shape=(n, n))
    k, labels = connected_components(graph.tocsr(), directed=False)
    return labels[lab], int(k)


_MAX_ROUNDS = 32


def _link_down(rows, a, b, start_key, end_key, width, sel, ds, ws, src, dst, chain):
    """Append the links from runs ``sel`` to the runs ``d`` rows below, for each ``d`` of
    ``ds`` with half-width ``w`` of ``ws``: ``(A, lo)`` edges, chain marks for ``[lo, hi)``."""
    m = sel.size
    if m == 0 or ds.size == 0:
        return
    r, aa, bb = rows[sel], a[sel], b[sel]
    block = max(1, 1_000_000 // m)
    for k in range(0, ds.size, block):
        d = ds[k:k + block, None]
        w = ws[k:k + block, None]
        target = (r[None, :] + d) * width
        lo = np.searchsorted(end_key, (target + np.maximum(aa[None, :] - w, 0)).ravel())
        hi = np.searchsorted(start_key, (target + np.minimum(bb[None, :] + w, width - 1)).ravel(),
                             side="right")
        ok = lo < hi
        lo, hi = lo[ok], hi[ok]
        src.append(sel[np.flatnonzero(ok) % m])
        dst.append(lo)
        # Every run in [lo, hi) is linked to A: chaining them keeps the partition.
        chain += np.bincount(lo, minlength=chain.size)
        chain -= np.bincount(hi - 1, minlength=chain.size)


def _run_components(rows, a, b, width: int, r2: int) -> tuple[np.ndarray, int]:
    """Connected components of the runs under the link rule of :func:`cluster_labels`.

    Two passes, to spend the long-range queries only where they can matter: (1) links at row
    offsets 0 and 1 give *local* components (subsets of the final ones); (2) a run queries the
    rows 2..isqrt(r2) below only if the bounding box of another local component comes within
    reach of it (row range and column gap within ``isqrt(r2)``). A run with no such component
    near it can only reach runs of its own local component, so the partition is unchanged.
    The pruning test costs n x k for k local components, so it is used only while k is small
    against the reach (opened masks); noisy masks query from every run.
    """
    n = rows.size
    start_key = rows * width + a
    end_key = rows * width + b
    src, dst = [], []
    chain = np.zeros(n + 1, dtype=np.int64)
    reach = isqrt(r2)
    # d = 0: consecutive runs of one row (any run between two linked runs is nearer to both).
    same = np.flatnonzero((rows[1:] == rows[:-1]) & (a[1:] - b[:-1] <= reach))
    src.append(same)
    dst.append(same + 1)
    everyone = np.arange(n)
    if reach >= 1:
        _link_down(rows, a, b, start_key, end_key, width, everyone, np.array([1]),
                   np.array([isqrt(r2 - 1)]), src, dst, chain)
    if reach >= 2:
        links = np.flatnonzero(np.cumsum(chain[:n]) > 0)
        local, k = _components(n, src + [links], dst + [links + 1])
        if k == 1:
            return local, 1
        if k <= 4 * reach:  # else the n x k test would cost more than the queries it saves
            (rmin, cmin), (rmax, cmax), _ = _group(local, [rows, a], [rows, b], a)
            sel = []
            step = max(1, 4_000_000 // k)
            for i0 in range(0, n, step):  # blocks of runs, vectorised over components
                i = everyone[i0:i0 + step, None]
                near = ((local[i] != np.arange(k)[None, :])
                        & (rmax[None, :] >= rows[i] + 2) & (rmin[None, :] <= rows[i] + reach)
                        & (cmin[None, :] <= b[i] + reach) & (cmax[None, :] >= a[i] - reach))
                sel.append(i0 + np.flatnonzero(near.any(axis=1)))
            sel = np.concatenate(sel)
        else:
            sel = everyone
        ds = np.arange(2, reach + 1, dtype=np.int64)
        ws = np.array([isqrt(r2 - int(d) * int(d)) for d in ds], dtype=np.int64)
        _link_down(rows, a, b, start_key, end_key, width, sel, ds, ws, src, dst, chain)
    links = np.flatnonzero(np.cumsum(chain[:n]) > 0)
    return _components(n, src + [links], dst + [links + 1])


def _relabel_first(labels: np.ndarray) -> np.ndarray:
    """Renumber labels >= 0 in order of first occurrence; -1 stays."""
    out = np.full(labels.shape, -1, dtype=np.int64)
    keep = labels >= 0
    if not keep.any():
        return out
    uniq, first, inv = np.unique(labels[keep], return_index=True, return_inverse=True)
    rank = np.empty(uniq.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(uniq.size)
    out[keep] = rank[inv]
    return out


def _fast_labels(m: np.ndarray, eps: float, scale: int):
    """Per-run labels (first-pixel order, -1 for singletons) and the runs."""
    rows, a, b = _runs(m)
    r2 = _radius2(eps, scale)
    if rows.size == 0 or r2 < 1:
        # eps below one pixel step: even the pixels of one run are apart, all are noise.
        return rows, a, b, np.full(rows.size, -1, dtype=np.int64)
    labels, ncomp = _run_components(rows, a, b, m.shape[1], r2)
    size = np.bincount(labels, weights=(b - a + 1), minlength=ncomp)
    labels = np.where(size[labels] >= 2, labels, -1)
    return rows, a, b, _relabel_first(labels)


def cluster_labels(mask: np.ndarray, eps: float = 50.0, min_samples: int = 2,
                   method: str = "fast", scale: int = 1) -> np.ndarray:
    """Cluster label of every set pixel of ``mask`` in raster order (``np.flatnonzero``
    order), ``-1`` for noise; labels numbered by first pixel in raster order.

    Fast path (``method="fast"``, ``min_samples == 2``): the mask rows are run-length encoded
    into runs ``(row, a, b)``. Pixels are linked iff their distance is ``<= eps``, i.e. (integer
    offsets, exact) ``dr^2 + dc^2 <= n`` with ``n = floor((eps/scale)^2)``. For each row offset
    ``d`` in ``0 .. isqrt(n)``, ``w_d = isqrt(n - d^2)``; a run A on row r and a run B on row
    r + d are linked iff their column gap ``max(0, a_B - b_A, a_A - b_B) <= w_d``. The runs of
    row r + d linked to A are a contiguous range of the sorted run list (found with
    ``np.searchsorted``); A is joined to the first of them and the range is chained. The
    components (scipy's ``connected_components``) minus the 1-pixel ones are DBSCAN's clusters.
    """
    m = _check(mask, eps, min_samples, 0, method, scale)
    if method == "fast" and int(min_samples) == 2:
        rows, a, b, run_labels = _fast_labels(m, eps, int(scale))
        return np.repeat(run_labels, b - a + 1)
    rr, cc = np.nonzero(m)
    if rr.size == 0:
        return np.zeros(0, dtype=np.int64)
    pts = np.column_stack([rr, cc]).astype(np.float64) * int(scale)
    if method in ("fast", "sklearn"):
        from sklearn.cluster import DBSCAN
        return DBSCAN(eps=float(eps), min_samples=int(min_samples)).fit(pts).labels_.astype(
            np.int64)
    if method == "optics":
        from sklearn.cluster import OPTICS
        if rr.size < 2:
            return np.full(rr.size, -1, dtype=np.int64)
        lab = OPTICS(min_samples=int(min_samples), max_eps=float(eps), cluster_method="dbscan",
                     eps=float(eps)).fit(pts).labels_
        return _relabel_first(lab.astype(np.int64))
    if method == "meanshift":
        from sklearn.cluster import MeanShift
        lab = MeanShift(bandwidth=float(eps), bin_seeding=True).fit(pts).labels_
        return _relabel_first(lab.astype(np.int64))
    # kmeans: k from the fast path (DBSCAN's cluster count, before the extent filter).
    from sklearn.cluster import KMeans
    k = int(cluster_labels(m, eps, 2, "fast", scale).max(initial=-1)) + 1
    if k == 0:
        return np.full(rr.size, -1, dtype=np.int64)
    lab = KMeans(n_clusters=k, n_init=4, random_state=0).fit(pts).labels_
    return _relabel_first(lab.astype(np.int64))


def _boxes(rmin, cmin, rmax, cmax, scale: int, min_extent: int):
    """Full-resolution boxes ``r0, c0, r1, c1`` of clusters' binned extremes (each binned
    pixel covers its ``scale x scale`` block) and which of them pass the extent filter."""
    s = int(scale)
    r0, c0 = rmin * s, cmin * s
    r1, c1 = rmax * s + (s - 1), cmax * s + (s - 1)
    return r0, c0, r1, c1, ((r1 - r0) > min_extent) & ((c1 - c0) > min_extent)


def _detections(rmin, cmin, rmax, cmax, pixels, scale: int, min_extent: int):
    r0, c0, r1, c1, keep = _boxes(rmin, cmin, rmax, cmax, scale, min_extent)
    out = []
    for i in np.flatnonzero(keep):  # one iteration per kept cluster, not per pixel
        out.append(Detection(
            center=(int(r0[i] + (r1[i] - r0[i]) // 2), int(c0[i] + (c1[i] - c0[i]) // 2)),
            bbox=(int(r0[i]), int(c0[i]), int(r1[i]), int(c1[i])),
            pixels=int(pixels[i])))
    return out


def _group(labels, keys_min, keys_max, weights):
    """Per label (0..k-1, -1 ignored): min of each ``keys_min``, max of each ``keys_max`` and
    the sum of ``weights``, with ``np.minimum/maximum.reduceat`` on the label-sorted order."""
    keep = labels >= 0
    lab = labels[keep]
    if lab.size == 0:
        e = np.zeros(0, dtype=np.int64)
        return [e for _ in keys_min], [e for _ in keys_max], e
    order = np.argsort(lab, kind="stable")
    sl = lab[order]
    starts = np.flatnonzero(np.r_[True, sl[1:] != sl[:-1]])
    mins = [np.minimum.reduceat(k[keep][order], starts) for k in keys_min]
    maxs = [np.maximum.reduceat(k[keep][order], starts) for k in keys_max]
    sums = np.add.reduceat(weights[keep][order], starts)
    return mins, maxs, sums


def detection_labels(mask: np.ndarray, labels: np.ndarray, scale: int = 1,
                     min_extent: int = 5) -> np.ndarray:
    """The cluster label of each detection that :func:`cluster_mask` gives for the clustering
    ``labels`` of ``mask`` (:func:`cluster_labels`, same method, ``eps`` and ``scale``), in
    the detections' order."""
    rr, cc = np.nonzero(np.asarray(mask))
    (rmin, cmin), (rmax, cmax), _ = _group(labels, [rr, cc], [rr, cc],
                                           np.ones(rr.size, dtype=np.int64))
    keep = _boxes(rmin, cmin, rmax, cmax, int(scale), int(min_extent))[4]
    return np.unique(labels[labels >= 0])[keep]


def cluster_mask(mask: np.ndarray, eps: float = 50.0, min_samples: int = 2,
                 min_extent: int = 5, method: str = "fast", scale: int = 1) -> list[Detection]:
    """Detections of one mask (see the module docstring for the rules and the methods).

    ``mask`` is a 2-D bool array (the window's mask after morphology, possibly binned by
    ``scale``); ``eps`` and ``min_extent`` are in full-resolution pixels. Returns the
    :class:`Detection` of every cluster whose row and column extents both exceed
    ``min_extent``, ordered by the cluster's first pixel in raster order (sklearn's label order;
    for sklearn with ``min_samples > 2`` the order of its labels, i.e. of first core points).
    """
    m = _check(mask, eps, min_samples, min_extent, method, scale)
    if method == "fast" and int(min_samples) == 2:
        rows, a, b, lab = _fast_labels(m, eps, int(scale))
        (rmin, cmin), (rmax, cmax), pix = _group(lab, [rows, a], [rows, b], b - a + 1)
    else:
        lab = cluster_labels(m, eps, min_samples, method, scale)
        rr, cc = np.nonzero(m)
        (rmin, cmin), (rmax, cmax), pix = _group(lab, [rr, cc], [rr, cc],
                                                 np.ones(rr.size, dtype=np.int64))
    return _detections(rmin, cmin, rmax, cmax, pix, int(scale), int(min_extent))


def _blob_mask(n_pixels: int, rng: np.random.Generator, height: int = 720,
               width: int = 1280) -> np.ndarray:
    """A realistic opened mask of about ``n_pixels`` set pixels: elliptical blobs of random
    size (radii 6..40 px) with ragged edges (random pixel dropout), after a 4x4 opening."""
    from evcollide.golden.morphology import open4x4

    m = np.zeros((height, width), dtype=bool)
    rr, cc = np.ogrid[:height, :width]
    while True:
        ry, rx = rng.uniform(6, 40, 2)
        y0, x0 = rng.uniform(0, height), rng.uniform(0, width)
        r0, r1 = max(int(y0 - ry), 0), min(int(y0 + ry) + 1, height)
        c0, c1 = max(int(x0 - rx), 0), min(int(x0 + rx) + 1, width)
        sub = ((rr[r0:r1] - y0) / ry) ** 2 + ((cc[:, c0:c1] - x0) / rx) ** 2 <= 1.0
        sub &= rng.random(sub.shape) < 0.9
        m[r0:r1, c0:c1] |= sub
        opened = open4x4(m | (rng.random(m.shape) < 0.002))
        if np.count_nonzero(opened) >= n_pixels:
            return opened


def _best_ms(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def benchmark_cluster(n_pixels_list=(3000, 10000, 21000), seed: int = 0,
                      repeats: int = 3) -> dict:
    """Time the fast path against sklearn's DBSCAN on realistic 1280 x 720 opened blob masks.

    Both run in the same process on the same masks, best of ``repeats`` (fast: 5x more
    repeats). Returns ``{"masks": [{"n_pixels", "pixels" (the same number), "clusters",
    "detections", "fast_ms", "sklearn_ms", "speedup", "same"}, ...],
    "cluster_speedup_vs_sklearn": min speedup over the masks with >= 10k pixels (None if there
    are none)}``; ``same`` says whether both gave the same detections.
    """
    rng = np.random.default_rng(seed)
    rows = []
    for n in n_pixels_list:
        m = _blob_mask(int(n), rng)
        fast = cluster_mask(m, method="fast")
        slow = cluster_mask(m, method="sklearn")
        fast_ms = _best_ms(lambda: cluster_mask(m, method="fast"), 5 * repeats)
        sk_ms = _best_ms(lambda: cluster_mask(m, method="sklearn"), repeats)
        npx = int(np.count_nonzero(m))
        rows.append({"n_pixels": npx, "pixels": npx,
                     "clusters": int(cluster_labels(m).max(initial=-1)) + 1,
                     "detections": len(fast), "fast_ms": fast_ms, "sklearn_ms": sk_ms,
                     "speedup": sk_ms / fast_ms, "same": fast == slow})
    big = [r["speedup"] for r in rows if r["n_pixels"] >= 10_000]
    return {"masks": rows, "cluster_speedup_vs_sklearn": min(big) if big else None}
