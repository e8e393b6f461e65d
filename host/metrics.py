"""Detection-quality metrics of one window and their totals over many (docs/evaluation.md).

Boxes are inclusive pixel rectangles ``(row_min, col_min, row_max, col_max)`` of the
full-resolution frame (what :class:`~evcollide.host.cluster.Detection` ``.bbox`` and the ground
truth :class:`~evcollide.host.synth.Box` hold). Two boxes *overlap* when they share at least one
pixel. For one window the ground truth is split into

* **required** boxes: moving objects large enough to be found (both extents of the box, clipped
  to the frame, ``> min_extent``: the detector's own box filter, so a box it can never output is
  never demanded);
* **ignore** boxes: moving objects too small in the frame to be required (a sliver at a border),
  and objects that move too little during the window to be demanded (the synthetic truth's
  ``moving`` flag is false below 0.5 px of motion against the background; a textured object
  creeping at 35 px/s still fires events). A detection on one is neither demanded nor a false
  alarm nor counted in precision.

A detection is **on a moving object** when at least ``cover`` (0.5) of its pixels lie inside
the union of the required and ignore boxes, each grown by ``margin`` (2) pixels on every side
(the 4x4 morphology moves a mask by up to 2 pixels and edges blur by one); otherwise it is a
**false alarm**, "a detection where nothing moves". A detection's pixels are the set pixels of
the window's mask inside its box when the mask is given (as ``evaluate`` does; on a binned mask
a pixel counts as inside when its ``b x b`` block touches a grown box), else every pixel of its
box. So a cluster of background pixels is a false alarm even when its box reaches an object,
while one detection made of the pixels of two nearby objects is not (it fails "each object").
The detections of the window are then

* ``D_F``: the false alarms;
* ``D_G``: the others that overlap at least one required box;
* ``D_I``: the rest (on ignore boxes only), left out of everything.

Per window (:func:`score_window`):

* a required box is **found** when it overlaps a detection of ``D_G``;
* **detection area** succeeds iff every required box is found and there is no false alarm (a
  window with no objects and no detections succeeds);
* **each object** succeeds iff detection area succeeds, ``|D_G|`` equals the number of required
  boxes and the overlap graph between them has a perfect matching (every object has its own
  detection: a split object or two objects merged into one detection fail);
* **precision / recall** at IoU >= ``iou_threshold`` (0.5): required boxes and the detections of
  ``D_G`` and ``D_F`` are matched one to one by the Hungarian method
  (``scipy.optimize.linear_sum_assignment``) on pairs with IoU >= 0.5, maximising first the
  number of pairs and then their total IoU. ``tp`` = pairs, ``fp`` = counted detections not
  paired, ``fn`` = required boxes not paired;
* **centre error**: the Euclidean distance in pixels between the centres (``min + (max - min)
  // 2`` per axis, as the clustering stage computes it) of each matched pair.

**Each object with the truth as mask** (:func:`truth_mask`): the required boxes of the window,
filled, are the mask a perfect detector would hand the clustering stage; clustered as the
detector's mask is (same method, ``eps``, ``min_extent``) and scored as above, its "each object"
tells whether the window's objects can be told apart at all by clustering a mask: objects whose
boxes overlap or come within ``eps`` merge into one detection. It is the reference against
which a profile's "each object" is read (not a strict bound: a sparse mask can split two
overlapping boxes where their filled union cannot).

Totals (:class:`Tally`) are window rates (detection area, each object, all found, false alarm)
and micro-averaged precision / recall / F1 over all windows. Conventions where a rate has no
denominator: precision is 1 with no counted detection, recall is 1 with no required object,
F1 = 2PR / (P + R) (0 when both are 0), ``found`` (windows where every required object is
overlapped, over windows with at least one) is 1 with no such window, centre error is NaN with
no pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

__all__ = ["BoxT", "WindowScore", "Tally", "score_window", "split_truth", "as_box", "iou",
           "overlaps", "box_centre", "coverage", "truth_mask"]

#: (row_min, col_min, row_max, col_max), inclusive, full-resolution pixels.
BoxT = tuple[int, int, int, int]


def as_box(b) -> BoxT:
    """A box from a 4-sequence, a :class:`Detection` (its ``bbox``) or a ground-truth ``Box``
    (its bounds). Raises ValueError for an inverted or malformed box."""
    if hasattr(b, "bbox"):
        b = b.bbox
    elif hasattr(b, "row_min"):
        b = (b.row_min, b.col_min, b.row_max, b.col_max)
    try:
        r0, c0, r1, c1 = (int(v) for v in b)
    except (TypeError, ValueError):
        raise ValueError(f"a box must be (row_min, col_min, row_max, col_max), not {b!r}")
    if r1 < r0 or c1 < c0:
        raise ValueError(f"box {b!r} has max < min")
    return r0, c0, r1, c1


def truth_mask(required: Sequence, height: int, width: int) -> np.ndarray:
    """A (height, width) bool mask with every pixel of the ``required`` boxes set (inclusive
    bounds, clipped to the frame): the mask of a perfect detector (module docstring)."""
    m = np.zeros((int(height), int(width)), dtype=bool)
    for b in required:
        r0, c0, r1, c1 = as_box(b)
        m[max(r0, 0):max(r1 + 1, 0), max(c0, 0):max(c1 + 1, 0)] = True
    return m


def overlaps(a: BoxT, b: BoxT) -> bool:
    """Inclusive boxes share at least one pixel."""
    return not (a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1])


def _area(a: BoxT) -> int:
    return (a[2] - a[0] + 1) * (a[3] - a[1] + 1)


def iou(a: BoxT, b: BoxT) -> float:
    """Intersection over union of two inclusive pixel boxes (pixel counts)."""
    ir = min(a[2], b[2]) - max(a[0], b[0]) + 1
    ic = min(a[3], b[3]) - max(a[1], b[1]) + 1
    if ir <= 0 or ic <= 0:
        return 0.0
    inter = ir * ic
    return inter / (_area(a) + _area(b) - inter)


def box_centre(a: BoxT) -> tuple[int, int]:
    """(row, col) = ``min + (max - min) // 2`` per axis."""
    return a[0] + (a[2] - a[0]) // 2, a[1] + (a[3] - a[1]) // 2


def split_truth(boxes: Iterable, min_extent: int = 5) -> tuple[list[BoxT], list[BoxT]]:
    """Ground-truth boxes (objects with a ``moving`` attribute, default True, or plain
    4-sequences, taken as moving) -> ``(required, ignore)``. Required: moving, and both extents
    ``> min_extent``; the others are ignore boxes."""
    req, ign = [], []
    for b in boxes:
        box = as_box(b)
        moving = bool(getattr(b, "moving", True))
        if moving and box[2] - box[0] > min_extent and box[3] - box[1] > min_extent:
            req.append(box)
        else:
            ign.append(box)
    return req, ign


@dataclass(frozen=True)
class WindowScore:
    """The scores of one window (see the module docstring)."""

    objects: int                 # required boxes
    detections: int              # all detections, D_G + D_F + D_I
    false_alarms: int            # |D_F|
    missed: int                  # required boxes overlapped by no detection
    ignored: int                 # |D_I|
    detection_area: bool
    each_object: bool
    tp: int
    fp: int
    fn: int
    centre_errors: tuple[float, ...] = ()

    @property
    def all_found(self) -> bool:
        """Every required object overlaps some detection (false alarms not considered)."""
        return self.missed == 0

    def to_json(self) -> dict:
        return {"objects": self.objects, "detections": self.detections,
                "false_alarms": self.false_alarms, "missed": self.missed,
                "ignored": self.ignored, "detection_area": self.detection_area,
                "each_object": self.each_object, "tp": self.tp, "fp": self.fp, "fn": self.fn,
                "centre_errors": [round(v, 3) for v in self.centre_errors]}


def _perfect_matching(adj: np.ndarray) -> bool:
    """A square boolean overlap matrix has a perfect matching (Hungarian on -adj)."""
    from scipy.optimize import linear_sum_assignment
    if adj.shape[0] == 0:
        return True
    r, c = linear_sum_assignment(~adj)        # cost 0 for an edge, 1 for a non-edge
    return bool(adj[r, c].all())


def _iou_match(truth: Sequence[BoxT], dets: Sequence[BoxT], thr: float):
    """Hungarian matching on IoU >= thr: most pairs, then largest total IoU. Returns the list
    of (truth index, detection index) pairs."""
    from scipy.optimize import linear_sum_assignment
    if not truth or not dets:
        return []
    m = np.array([[iou(t, d) for d in dets] for t in truth])
    ok = m >= thr
    if not ok.any():
        return []
    big = float(min(len(truth), len(dets)) + 1)
    weight = np.where(ok, big + m, 0.0)
    r, c = linear_sum_assignment(-weight)
    return [(int(i), int(j)) for i, j in zip(r, c) if ok[i, j]]


def coverage(det: BoxT, boxes: Sequence[BoxT], margin: int = 2, mask: np.ndarray | None = None,
             scale: int = 1) -> float:
    """Fraction of the pixels of detection box ``det`` inside the union of ``boxes``, each grown
    by ``margin`` pixels on every side. With ``mask`` (the window's binned mask, bin ``scale``),
    only the set mask pixels inside ``det`` count (a binned pixel is inside when its block
    touches a grown box); without one, or when none is set there, every pixel of the box."""
    b = int(scale)
    if mask is not None:
        r0, c0, r1, c1 = det[0] // b, det[1] // b, det[2] // b, det[3] // b
        sub = np.asarray(mask, dtype=bool)[r0:r1 + 1, c0:c1 + 1]
        n = int(np.count_nonzero(sub))
        if n:
            inside = np.zeros(sub.shape, dtype=bool)
            for g in boxes:
                gr0 = max((g[0] - margin) // b - r0, 0)
                gc0 = max((g[1] - margin) // b - c0, 0)
                gr1 = min((g[2] + margin) // b - r0, sub.shape[0] - 1)
                gc1 = min((g[3] + margin) // b - c0, sub.shape[1] - 1)
                if gr0 <= gr1 and gc0 <= gc1:
                    inside[gr0:gr1 + 1, gc0:gc1 + 1] = True
            return float(np.count_nonzero(sub & inside)) / n
    h, w = det[2] - det[0] + 1, det[3] - det[1] + 1
    inside = np.zeros((h, w), dtype=bool)
    for g in boxes:
        r0 = max(g[0] - margin - det[0], 0)
        c0 = max(g[1] - margin - det[1], 0)
        r1 = min(g[2] + margin - det[0], h - 1)
        c1 = min(g[3] + margin - det[1], w - 1)
        if r0 <= r1 and c0 <= c1:
            inside[r0:r1 + 1, c0:c1 + 1] = True
    return float(inside.mean())


def score_window(required: Sequence, detections: Sequence, ignore: Sequence = (),
                 iou_threshold: float = 0.5, cover: float = 0.5, margin: int = 2,
                 mask: np.ndarray | None = None, scale: int = 1,
                 iou_truth: Sequence | None = None) -> WindowScore:
    """Score one window: ``required`` and ``ignore`` ground-truth boxes, ``detections``
    (Detection objects or boxes), optionally the window's ``mask`` (bin ``scale``) that the
    detections were clustered from. See the module docstring for every definition.

    ``iou_truth``: optional boxes of the same required objects, in the same order, used
    instead of ``required`` for the IoU matching only (precision, recall, centre error), e.g.
    each object's position at the window's end; detection area, each object and the false
    alarms always use ``required`` and ``ignore``."""
    if not 0.0 < float(iou_threshold) <= 1.0:
        raise ValueError(f"iou_threshold must be in (0, 1], not {iou_threshold!r}")
    if not 0.0 < float(cover) <= 1.0:
        raise ValueError(f"cover must be in (0, 1], not {cover!r}")
    req = [as_box(b) for b in required]
    ign = [as_box(b) for b in ignore]
    det = [as_box(d) for d in detections]
    on = np.array([coverage(d, req + ign, margin, mask, scale) >= cover for d in det],
                  dtype=bool)
    ov_req = np.array([[overlaps(g, d) for d in det] for g in req], dtype=bool).reshape(
        len(req), len(det)) & on[None, :]
    hit_req = ov_req.any(axis=0)
    dg = np.flatnonzero(hit_req)
    df = np.flatnonzero(~on)
    di = np.flatnonzero(on & ~hit_req)
    missed = int((~ov_req.any(axis=1)).sum()) if len(req) else 0
    area_ok = missed == 0 and len(df) == 0
    each_ok = area_ok and len(dg) == len(req) and _perfect_matching(ov_req[:, dg])
    counted = np.concatenate([dg, df]).astype(np.int64)
    truth = req
    if iou_truth is not None:
        truth = [as_box(b) for b in iou_truth]
        if len(truth) != len(req):
            raise ValueError(f"iou_truth must hold one box per required box ({len(req)}), "
                             f"not {len(truth)}")
    pairs = _iou_match(truth, [det[j] for j in counted], iou_threshold)
    errs = []
    for i, j in pairs:
        (r0, c0), (r1, c1) = box_centre(truth[i]), box_centre(det[counted[j]])
        errs.append(math.hypot(r0 - r1, c0 - c1))
    tp = len(pairs)
    return WindowScore(objects=len(req), detections=len(det), false_alarms=len(df),
                       missed=missed, ignored=len(di), detection_area=bool(area_ok),
                       each_object=bool(each_ok), tp=tp, fp=len(counted) - tp,
                       fn=len(req) - tp, centre_errors=tuple(errs))


def _ratio(num: int, den: int, empty: float) -> float:
    return num / den if den else empty


@dataclass
class Tally:
    """Totals over windows; ``add`` a :class:`WindowScore`, ``merge`` another Tally."""

    windows: int = 0
    detection_area: int = 0
    each_object: int = 0
    windows_with_objects: int = 0
    all_found: int = 0
    false_alarm_windows: int = 0
    objects: int = 0
    detections: int = 0
    false_alarms: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    centre_error_sum: float = 0.0
    centre_pairs: int = 0
    truth_mask_windows: int = 0
    truth_mask_each: int = 0
    failures: list[int] = field(default_factory=list)

    def add(self, s: WindowScore, index: int | None = None,
            truth_mask_each: bool | None = None) -> None:
        """Count one window's score; ``truth_mask_each``: the window's "each object" with the
        truth as mask (None: not measured)."""
        if truth_mask_each is not None:
            self.truth_mask_windows += 1
            self.truth_mask_each += bool(truth_mask_each)
        self.windows += 1
        self.detection_area += s.detection_area
        self.each_object += s.each_object
        if s.objects:
            self.windows_with_objects += 1
            self.all_found += s.all_found
        self.false_alarm_windows += s.false_alarms > 0
        self.objects += s.objects
        self.detections += s.detections
        self.false_alarms += s.false_alarms
        self.tp += s.tp
        self.fp += s.fp
        self.fn += s.fn
        self.centre_error_sum += float(sum(s.centre_errors))
        self.centre_pairs += len(s.centre_errors)
        if index is not None and not s.detection_area:
            self.failures.append(int(index))

    def merge(self, other: "Tally") -> None:
        for f in ("windows", "detection_area", "each_object", "windows_with_objects",
                  "all_found", "false_alarm_windows", "objects", "detections", "false_alarms",
                  "tp", "fp", "fn", "centre_error_sum", "centre_pairs", "truth_mask_windows",
                  "truth_mask_each"):
            setattr(self, f, getattr(self, f) + getattr(other, f))

    @property
    def precision(self) -> float:
        return _ratio(self.tp, self.tp + self.fp, 1.0)

    @property
    def recall(self) -> float:
        return _ratio(self.tp, self.tp + self.fn, 1.0)

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r > 0 else 0.0

    def summary(self) -> dict:
        """Rates as fractions in [0, 1] and the counts behind them."""
        return {
            "windows": self.windows,
            "detection_area": _ratio(self.detection_area, self.windows, 1.0),
            "each_object": _ratio(self.each_object, self.windows, 1.0),
            "each_object_truth_mask": _ratio(self.truth_mask_each, self.truth_mask_windows,
                                             float("nan")),
            "precision": self.precision, "recall": self.recall, "f1": self.f1,
            "centre_error_px": (self.centre_error_sum / self.centre_pairs
                                if self.centre_pairs else float("nan")),
            "found": _ratio(self.all_found, self.windows_with_objects, 1.0),
            "false_alarm_rate": _ratio(self.false_alarm_windows, self.windows, 0.0),
            "windows_with_objects": self.windows_with_objects, "objects": self.objects,
            "detections": self.detections, "false_alarms": self.false_alarms,
            "tp": self.tp, "fp": self.fp, "fn": self.fn,
        }
