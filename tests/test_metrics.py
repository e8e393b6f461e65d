"""Detection metrics (host/metrics.py) on hand-made windows; definitions in docs/evaluation.md."""

from __future__ import annotations

import math

import pytest

from evcollide.host.cluster import Detection
from evcollide.host.metrics import (Tally, box_centre, coverage, iou, overlaps, score_window,
                                    split_truth)
from evcollide.host.synth import Box

OBJ = (10, 10, 29, 29)            # a 20 x 20 object


def det(r0, c0, r1, c1) -> Detection:
    return Detection(((r0 + r1) // 2, (c0 + c1) // 2), (r0, c0, r1, c1), 1)


def check(s, **want):
    for k, v in want.items():
        got = getattr(s, k)
        assert got == v, f"{k}: got {got!r}, want {v!r} ({s})"


def test_box_helpers():
    assert overlaps((0, 0, 1, 1), (1, 1, 2, 2)), "boxes sharing pixel (1, 1) must overlap"
    assert not overlaps((0, 0, 1, 1), (2, 0, 3, 1)), "adjacent boxes share no pixel"
    assert iou((0, 0, 1, 1), (1, 1, 2, 2)) == pytest.approx(1 / 7), "inclusive pixel counts"
    assert iou(OBJ, OBJ) == 1.0
    assert iou((0, 0, 1, 1), (5, 5, 6, 6)) == 0.0
    assert box_centre((10, 20, 13, 25)) == (11, 22), "centre is min + (max - min) // 2"
    # a 10 x 10 detection whose left half lies on a box grown by the 2 px margin
    assert coverage((0, 0, 9, 9), [(0, 0, 9, 2)], margin=2) == pytest.approx(0.5)
    assert coverage((0, 0, 9, 9), [(0, 0, 9, 2)], margin=0) == pytest.approx(0.3)


def test_empty_window_succeeds():
    s = score_window([], [])
    check(s, objects=0, detections=0, detection_area=True, each_object=True, tp=0, fp=0, fn=0)


def test_exact_hit():
    s = score_window([OBJ], [det(*OBJ)])
    check(s, detection_area=True, each_object=True, tp=1, fp=0, fn=0, false_alarms=0)
    assert s.centre_errors == (0.0,), s.centre_errors


def test_miss():
    s = score_window([OBJ], [])
    check(s, detection_area=False, each_object=False, missed=1, tp=0, fp=0, fn=1)
    assert not s.all_found


def test_false_alarm_in_empty_window():
    s = score_window([], [det(100, 100, 120, 120)])
    check(s, detection_area=False, each_object=False, false_alarms=1, tp=0, fp=1, fn=0)


def test_false_alarm_beside_a_found_object():
    s = score_window([OBJ], [det(*OBJ), det(100, 100, 120, 120)])
    check(s, detection_area=False, each_object=False, false_alarms=1, missed=0, tp=1, fp=1)
    assert s.all_found, "the object itself was found"


def test_split_object():
    """Two detections on one object: the area is right, the count is not."""
    left, right = det(10, 10, 29, 18), det(10, 21, 29, 29)
    s = score_window([OBJ], [left, right])
    check(s, detection_area=True, each_object=False, false_alarms=0, missed=0)
    assert iou(OBJ, left.bbox) < 0.5 and iou(OBJ, right.bbox) < 0.5
    check(s, tp=0, fp=2, fn=1)


def test_merged_objects():
    """One detection covering two objects side by side: both found, but not one each."""
    a, b = (10, 10, 29, 29), (10, 32, 29, 51)
    s = score_window([a, b], [det(10, 10, 29, 51)])
    check(s, detection_area=True, each_object=False, missed=0, false_alarms=0, tp=0, fn=2)


def test_frame_sized_detection_is_a_false_alarm():
    """A box that covers a small object and mostly static background lies where nothing moves
    (coverage < 0.5), so it neither finds the object nor succeeds."""
    s = score_window([OBJ], [det(0, 0, 179, 239)])
    check(s, detection_area=False, false_alarms=1, missed=1, tp=0, fp=1, fn=1)


def test_detection_on_ignore_box_only_is_left_out():
    sliver = (50, 0, 70, 3)                    # an object entering at the left border
    s = score_window([OBJ], [det(*OBJ), det(50, 0, 70, 4)], ignore=[sliver])
    check(s, detection_area=True, each_object=True, ignored=1, false_alarms=0, tp=1, fp=0)


def test_split_truth():
    boxes = [Box(10, 10, 29, 29, 0, True), Box(50, 0, 70, 5, 1, True),
             Box(80, 80, 120, 120, 2, False), (0, 0, 9, 9)]
    req, ign = split_truth(boxes, min_extent=5)
    assert req == [(10, 10, 29, 29), (0, 0, 9, 9)], req
    assert ign == [(50, 0, 70, 5), (80, 80, 120, 120)], ign
    # Each extent (max - min) must exceed min_extent: exactly 5 rows or columns is too small.
    req, ign = split_truth([(100, 0, 105, 40), (100, 0, 106, 40), (0, 100, 40, 105),
                            (0, 100, 40, 106)], min_extent=5)
    assert req == [(100, 0, 106, 40), (0, 100, 40, 106)], req
    assert ign == [(100, 0, 105, 40), (0, 100, 40, 105)], ign


def test_half_covered_detection_is_on_the_object():
    """Exactly ``cover`` (half) of a detection's pixels inside the grown truth box is enough:
    OBJ grown by 2 is rows and columns 8..31; columns 20..43 put 12 of 24 inside."""
    d = (8, 20, 31, 43)
    assert coverage(d, [OBJ], margin=2) == 0.5
    s = score_window([OBJ], [det(*d)])
    check(s, detection_area=True, false_alarms=0, missed=0)
    s = score_window([OBJ], [det(8, 21, 31, 44)])           # 11 of 24: a false alarm
    check(s, detection_area=False, false_alarms=1, missed=1)


def test_hungarian_beats_greedy():
    """Greedy by IoU would pair t2-d1 (0.58) first and leave t1 unmatched; the Hungarian
    matching on IoU >= 0.5 pairs t1-d1 (0.50) and t2-d2 (0.54)."""
    t1, t2 = (0, 2, 9, 11), (0, 7, 9, 17)
    d1, d2 = det(0, 6, 9, 13), det(0, 11, 9, 19)
    assert iou(t2, d1.bbox) > iou(t1, d1.bbox) >= 0.5 and iou(t2, d2.bbox) >= 0.5
    s = score_window([t1, t2], [d1, d2])
    check(s, tp=2, fp=0, fn=0, each_object=True, detection_area=True)


def test_centre_error():
    s = score_window([OBJ], [det(13, 14, 32, 33)])           # moved by (3, 4)
    check(s, tp=1)
    assert s.centre_errors == (5.0,), s.centre_errors


def test_tally_rates_and_conventions():
    t = Tally()
    assert t.precision == 1.0 and t.recall == 1.0, "no detections, no objects: both 1"
    t.add(score_window([], []), 0)                       # empty: success
    t.add(score_window([OBJ], [det(*OBJ)]), 1)           # hit
    t.add(score_window([OBJ], []), 2)                    # miss
    t.add(score_window([], [det(100, 100, 120, 120)]), 3)  # false alarm
    s = t.summary()
    assert s["windows"] == 4
    assert s["detection_area"] == pytest.approx(0.5), s
    assert s["each_object"] == pytest.approx(0.5), s
    assert s["precision"] == pytest.approx(0.5) and s["recall"] == pytest.approx(0.5), s
    assert s["f1"] == pytest.approx(0.5), s
    assert s["found"] == pytest.approx(0.5), "1 of the 2 windows with objects"
    assert s["false_alarm_rate"] == pytest.approx(0.25), s
    assert t.failures == [2, 3], t.failures
    u = Tally()
    u.merge(t)
    u.merge(t)
    assert u.summary()["windows"] == 8 and u.tp == 2 * t.tp
    assert math.isnan(Tally().summary()["centre_error_px"])


def test_bad_boxes_raise():
    with pytest.raises(ValueError, match="max < min"):
        score_window([(5, 5, 4, 9)], [])
    with pytest.raises(ValueError, match="iou_threshold"):
        score_window([], [], iou_threshold=0.0)


def test_iou_truth_changes_only_the_iou_matching():
    """A trail box 40 px long whose object sits at its right end when the window closes: a
    detection of the arrival band (19 columns) has IoU just below 0.5 with the trail and 0.95
    with the position at the end; detection area and each object do not change."""
    trail = (10, 10, 29, 49)                      # 20 rows x 40 columns: the union box
    at_end = (10, 30, 29, 49)                     # the object when the window closes
    d = [det(10, 31, 29, 49)]                     # the arrival band, 19 columns
    s = score_window([trail], d)
    check(s, detection_area=True, each_object=True, tp=0, fp=1, fn=1)
    assert iou(trail, d[0].bbox) < 0.5, iou(trail, d[0].bbox)
    s_end = score_window([trail], d, iou_truth=[at_end])
    check(s_end, detection_area=True, each_object=True, tp=1, fp=0, fn=0)
    assert s_end.centre_errors == (pytest.approx(1.0),), s_end.centre_errors
    # a detection of the trail's start matches neither the end position nor (here) the trail
    s_old = score_window([trail], [det(10, 10, 29, 28)], iou_truth=[at_end])
    check(s_old, detection_area=True, tp=0, fp=1, fn=1)
    with pytest.raises(ValueError):
        score_window([trail], d, iou_truth=[])


def test_each_object_with_the_truth_as_mask():
    # The required boxes filled are a perfect detector's mask; clustered with the run's eps,
    # two objects apart get one detection each, two whose boxes overlap or come within eps
    # merge: "each object" fails for any detector that clusters a mask.
    from evcollide.golden.params import AlgorithmParams
    from evcollide.host.evaluate import truth_mask_each
    from evcollide.host.metrics import truth_mask
    m = truth_mask([(2, 3, 4, 5), (-3, 8, 1, 300)], 10, 12)     # clipped to the frame
    assert m.sum() == 3 * 3 + 2 * 4 and m[0, 11] and not m[2, 7], m.astype(int)
    p = AlgorithmParams(eps=20.0)
    apart = [(10, 10, 29, 29), (10, 80, 29, 99)]                # 50 px apart
    near = [(10, 10, 29, 29), (10, 45, 29, 64)]                 # 16 px apart, within eps 20
    crossing = [(10, 10, 29, 29), (20, 20, 39, 39)]             # overlapping boxes
    assert truth_mask_each(apart, [], p, "fast", 120, 160, 0.5) is True
    assert truth_mask_each(near, [], p, "fast", 120, 160, 0.5) is False
    assert truth_mask_each(near, [], p.replace(eps=10.0), "sklearn", 120, 160, 0.5) is True
    assert truth_mask_each(crossing, [], p.replace(eps=1.0), "fast", 120, 160, 0.5) is False
    assert truth_mask_each([], [], p, "fast", 120, 160, 0.5) is True   # empty window
    t = Tally()
    t.add(score_window(apart, [det(*apart[0]), det(*apart[1])]), 0, True)
    t.add(score_window(near, [det(*near[0]), det(*near[1])]), 1, False)
    t.add(score_window([], []), 2)                              # not measured
    s = t.summary()
    assert s["each_object"] == 1.0 and s["each_object_truth_mask"] == 0.5, s
    u = Tally()
    u.merge(t)
    assert u.summary()["each_object_truth_mask"] == 0.5
    assert math.isnan(Tally().summary()["each_object_truth_mask"])
