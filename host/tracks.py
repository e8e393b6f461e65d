"""Track-assisted splitting of merged clusters (host side, every engine; the default profile's
``track_split``).

A mask clustered with DBSCAN gives one cluster where two objects come within ``eps`` of each
other or cross paths, however good the mask is (docs/evaluation.md, "Each object with the
truth as mask"). The host knows more than one window: :class:`TrackSplitter` keeps the
detections of the previous windows as tracks (centre, velocity) and, when one cluster of the
current window holds the predicted centres of two or more tracks that move apart from each
other, divides the cluster's pixels between them. The rule, exactly:

1. **Tracks.** After each window the final detections are matched to the tracks, greedily by
   the distance of a detection's centre to a track's predicted centre, nearest pairs first,
   within the gate ``max(eps, half the track's box diagonal)``. A matched track takes the
   detection's centre, box and time (the window's middle) and the velocity ``(centre - old
   centre) / dt``; its age grows by one. An unmatched detection starts a track of age 1 with
   velocity 0; an unmatched track is dropped. A detection that is a part of a split (step 3)
   keeps its track's velocity: its centre is pulled towards the other parts.
2. **Prediction.** A track's centre at the current window's middle: ``centre + velocity *
   (t_mid - t_track)``.
3. **Split.** For each cluster of the current mask (clustered as the run clusters it; a
   binned pixel stands at its block's centre ``row * b + (b - 1) / 2``), the candidates are
   the tracks of age >= 2 whose predicted centre lies in the cluster's box grown by ``eps``.
   Two candidates are *distinct* when their velocities differ by at least ``min_rel_px_s``
   px/s (parts of one object move together: an object that a window's mask broke in two
   stays one). When two or more distinct candidates remain (the first of each group of
   candidates that move together, oldest first), the cluster's pixels go to the nearest of
   their centres, then two Lloyd steps (each centre to the mean of its pixels, pixels
   reassigned). Each part becomes a detection by the published rule (box, ``min_extent``
   filter, centre); the split stands when two or more parts pass the filter, otherwise the
   cluster stays whole.

Detections come out in the order of their first pixel in raster order, as
:func:`evcollide.host.cluster.cluster_mask` orders them. A window without tracks, or whose
clusters each hold at most one candidate, keeps exactly the clustering's detections.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evcollide.host.cluster import Detection, _detections, cluster_labels, detection_labels

__all__ = ["TrackSplitter"]


@dataclass
class _Track:
    center: np.ndarray      # (row, col), float, full-resolution pixels
    velocity: np.ndarray    # px per microsecond
    t_us: float             # the window's middle when last seen
    half_diag: float
    age: int


class TrackSplitter:
    """Stateful: one instance per run, called once per window in order (see the module
    docstring for the rule). ``eps``, ``min_samples``, ``min_extent``, ``method`` and
    ``scale`` are the run's clustering parameters."""

    def __init__(self, eps: float, min_samples: int = 2, min_extent: int = 5,
                 method: str = "fast", scale: int = 1, min_rel_px_s: float = 60.0):
        if not min_rel_px_s >= 0:
            raise ValueError(f"min_rel_px_s must be >= 0, not {min_rel_px_s!r}")
        self.eps = float(eps)
        self.min_samples = int(min_samples)
        self.min_extent = int(min_extent)
        self.method = method
        self.scale = int(scale)
        self.min_rel = float(min_rel_px_s) * 1e-6    # px per microsecond
        self.tracks: list[_Track] = []
        self._parts_of_splits: set[int] = set()
        #: clusters split so far
        self.splits = 0

    @classmethod
    def for_params(cls, params, method: str = "fast") -> "TrackSplitter":
        """The splitter of a run with ``params`` (an AlgorithmParams) clustered by
        ``method``."""
        return cls(params.eps, params.min_samples, params.min_extent, method, params.binning)

    def _predicted(self, t_mid: float) -> np.ndarray:
        if not self.tracks:
            return np.zeros((0, 2))
        return np.array([tr.center + tr.velocity * (t_mid - tr.t_us) for tr in self.tracks])

    def _distinct(self, cand: list[int]) -> list[int]:
        """The candidates (track indices, oldest first) that move apart from every one kept
        before them."""
        cand = sorted(cand, key=lambda i: -self.tracks[i].age)
        kept: list[int] = []
        for i in cand:
            v = self.tracks[i].velocity
            if all(np.hypot(*(v - self.tracks[j].velocity)) >= self.min_rel for j in kept):
                kept.append(i)
        return kept

    def split(self, mask: np.ndarray, detections: list[Detection], t_start_us: int,
              t_end_us: int) -> list[Detection]:
        """This window's detections after the split; updates the tracks."""
        t_mid = 0.5 * (float(t_start_us) + float(t_end_us))
        pred = self._predicted(t_mid)
        out = list(detections)
        eligible = [i for i, tr in enumerate(self.tracks) if tr.age >= 2]
        if len(eligible) >= 2 and detections:
            out = self._split_clusters(np.asarray(mask), out, pred, eligible) or out
        self._update(out, pred, t_mid)
        return out

    def _candidates(self, d: Detection, pred: np.ndarray, eligible: list[int]) -> list[int]:
        """The distinct candidates of the cluster of detection ``d``: its box spans the
        centres of its binned pixels' blocks, ``(b - 1) / 2`` inside it, grown by ``eps``."""
        h = (self.scale - 1) / 2.0
        r0, c0, r1, c1 = d.bbox
        lo_r, hi_r = r0 + h - self.eps, r1 - h + self.eps
        lo_c, hi_c = c0 + h - self.eps, c1 - h + self.eps
        cand = [i for i in eligible
                if lo_r <= pred[i, 0] <= hi_r and lo_c <= pred[i, 1] <= hi_c]
        return self._distinct(cand) if len(cand) >= 2 else cand

    def _split_clusters(self, mask: np.ndarray, dets: list[Detection], pred: np.ndarray,
                        eligible: list[int]) -> list[Detection] | None:
        # Only a detection's cluster can split into parts that pass the extent filter (the
        # parts' boxes lie inside the cluster's), and the mask is clustered again only when
        # one of them holds two distinct candidates.
        wanted = {i: c for i, d in enumerate(dets)
                  if len(c := self._candidates(d, pred, eligible)) >= 2}
        if not wanted:
            return None
        labels = cluster_labels(mask, self.eps, self.min_samples, self.method, self.scale)
        of_det = detection_labels(mask, labels, self.scale, self.min_extent)
        rr, cc = np.nonzero(mask)
        pieces: list[tuple[int, Detection]] = []   # (first pixel's raster index, detection)
        self._parts_of_splits = set()
        for i, d in enumerate(dets):
            idx = np.flatnonzero(labels == of_det[i])   # its pixels, in raster order
            parts = self._split_one(idx, rr, cc, pred[wanted[i]]) if i in wanted else None
            if parts is None:
                pieces.append((int(idx[0]), d))
                continue
            pieces.extend(parts)
            self._parts_of_splits.update(id(p) for _, p in parts)
        if not self._parts_of_splits:
            return None
        pieces.sort(key=lambda p: p[0])
        return [d for _, d in pieces]

    def _split_one(self, idx, rr, cc, centres):
        """The parts of the cluster of pixels ``idx`` around the predicted ``centres`` (the
        nearest centre, then two Lloyd steps), or None when fewer than two pass the extent
        filter."""
        s = self.scale
        pts = np.column_stack([rr[idx], cc[idx]]) * s + (s - 1) / 2.0
        centres = centres.astype(np.float64).copy()
        for step in range(3):
            d2 = ((pts[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
            assign = np.argmin(d2, axis=1)
            if step == 2:
                break
            for k in range(len(centres)):
                sel = assign == k
                if sel.any():
                    centres[k] = pts[sel].mean(axis=0)
        parts = []
        for k in range(len(centres)):
            sub = idx[assign == k]
            if sub.size == 0:
                continue
            r, c = rr[sub], cc[sub]
            got = _detections(r.min(keepdims=True), c.min(keepdims=True), r.max(keepdims=True),
                              c.max(keepdims=True), np.array([sub.size]), s, self.min_extent)
            parts += [(int(sub[0]), g) for g in got]
        if len(parts) < 2:
            return None
        self.splits += 1
        return parts

    def _update(self, dets: list[Detection], pred: np.ndarray, t_mid: float) -> None:
        split_parts, self._parts_of_splits = self._parts_of_splits, set()
        pairs = []
        for j, d in enumerate(dets):
            c = np.array(d.center, dtype=np.float64)
            for i, tr in enumerate(self.tracks):
                dist = float(np.hypot(*(c - pred[i])))
                if dist <= max(self.eps, tr.half_diag):
                    pairs.append((dist, i, j))
        pairs.sort()
        used_t, used_d = set(), set()
        new: list[_Track] = []
        for _, i, j in pairs:
            if i in used_t or j in used_d:
                continue
            used_t.add(i)
            used_d.add(j)
            tr, d = self.tracks[i], dets[j]
            c = np.array(d.center, dtype=np.float64)
            dt = t_mid - tr.t_us
            # a part of a split keeps its track's velocity: its centre is biased towards the
            # other parts, the track's history is not
            vel = ((c - tr.center) / dt if dt > 0 and id(d) not in split_parts
                   else tr.velocity)
            new.append(_Track(c, vel, t_mid, _half_diag(d), tr.age + 1))
        for j, d in enumerate(dets):
            if j not in used_d:
                new.append(_Track(np.array(d.center, dtype=np.float64), np.zeros(2), t_mid,
                                  _half_diag(d), 1))
        self.tracks = new


def _half_diag(d: Detection) -> float:
    r0, c0, r1, c1 = d.bbox
    return 0.5 * float(np.hypot(r1 - r0, c1 - c0))
