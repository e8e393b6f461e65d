"""``evcollide evaluate`` through the CLI on short presets, the event truth of static
recordings, the future-work hooks (filters, adaptive window)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evcollide.golden.types import make_events
from evcollide.host.adaptive import AdaptiveWindow, iter_adaptive_windows
from evcollide.host.cli import main
from evcollide.host.filters import ActivityFilter, EventFilter, polarity_filter
from evcollide.host.realtruth import window_truth
from evcollide.host.windows import Window

from conftest import shared_file

RATES = ("detection_area", "each_object", "precision", "recall", "f1")


def _run(tmp_path, *argv):
    out = tmp_path / "eval.json"
    rc = main(["evaluate", *argv, "--json", str(out), "--quiet"])
    assert rc == 0, f"evaluate {argv} returned {rc}"
    return json.loads(out.read_text())


def _check_rates(doc: dict, where: str) -> None:
    for k in RATES:
        assert k in doc, f"{where}: key {k!r} missing"
        v = doc[k]
        assert isinstance(v, float) and 0.0 <= v <= 1.0, f"{where}.{k} = {v!r} not in [0, 1]"


def test_evaluate_one_short_preset(tmp_path, capsys):
    doc = _run(tmp_path, "--preset", "dynamic_object_1", "--seed", "3", "--duration", "0.2")
    _check_rates(doc["overall"], "overall")
    assert set(doc["presets"]) == {"dynamic_object_1"}, doc["presets"].keys()
    p = doc["presets"]["dynamic_object_1"]
    _check_rates(p, "presets.dynamic_object_1")
    assert p["windows"] == 4, f"0.2 s of 50 ms windows gives 4 windows, not {p['windows']}"
    # the default profile finds the bright disc of a static camera in every window
    assert p["detection_area"] == 1.0 and p["recall"] == 1.0, p
    text = capsys.readouterr().out
    assert "Detection area [%]" in text and "Each object [%]" in text, text


def test_evaluate_runs_side_by_side(tmp_path, capsys):
    doc = _run(tmp_path, "--preset", "dynamic_object_1", "--seed", "3", "--duration", "0.1",
               "--profile", "default,dissertation", "--warp", "pinhole,none")
    labels = [(r["profile"], r["warp"]) for r in doc["runs"]]
    assert labels == [("default", "pinhole"), ("default", "none"), ("dissertation", "pinhole"),
                      ("dissertation", "none")], labels
    for r in doc["runs"]:
        _check_rates(r["overall"], f"runs[{r['profile']}/{r['warp']}]")
    diss = doc["runs"][2]["presets"]["dynamic_object_1"]
    assert diss["recall"] == 0.0, "the published 4x4 opening leaves no detection here"
    assert "side by side" in capsys.readouterr().out


def test_evaluate_future_work_options(tmp_path):
    doc = _run(tmp_path, "--preset", "dynamic_object_2", "--seed", "3", "--duration", "0.15",
               "--activity-us", "5000", "--polarity", "1", "--adaptive-window", "2000",
               "--cluster", "sklearn", "--profile", "still")
    fw = doc["future_work"]
    assert fw["activity_us"] == 5000 and fw["polarity"] == 1 and fw["adaptive_window"] == 2000
    _check_rates(doc["overall"], "overall")
    assert doc["overall"]["windows"] >= 1


@pytest.mark.parametrize("argv, needle", [
    (["--preset", "nope"], "unknown preset 'nope'"),
    (["--warp", "pinhole,bad"], "option --warp"),
    (["--polarity", "2"], "option --polarity"),
    (["--cluster", "magic"], "option --cluster"),
    (["--duration", "0"], "option --duration"),
    (["--adaptive-window", "100", "--window-min-ms", "3"], "option --window-min-ms"),
    # the default's window lengths are its modes': the adaptive window needs a one-mode profile
    (["--adaptive-window", "2000"], "e.g. --profile still"),
])
def test_evaluate_bad_options(argv, needle, capsys):
    rc = main(["evaluate", "--preset", "static", "--duration", "0.05", *argv, "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, f"{argv}: exit {rc}, stderr {err!r}"
    assert needle in err and err.count("\n") == 1, f"{argv}: stderr {err!r}"


def test_evaluate_recording(tmp_path):
    path = shared_file("dvxplorer_aedat4", "sample.aedat4")
    doc = _run(tmp_path, "--recording", str(path), "--max-windows", "4",
               "--profile", "default,dissertation")
    rec = doc["recordings"][str(path)]
    _check_rates(rec, "recordings.sample")
    assert rec["windows"] == 4 and rec["warp"] == "none", rec
    assert rec["found"] == 1.0 and rec["false_alarm_rate"] == 0.0, rec
    diss = doc["runs"][1]["recordings"][str(path)]
    assert diss["found"] == 0.0, "the dissertation profile finds nothing in this recording"
    assert 0.0 <= rec["each_object_truth_mask"] <= 1.0, rec


def test_evaluate_recording_with_added_noise(tmp_path, capsys):
    # 3 Hz per pixel more than the recording's own: the support filter holds it (no false
    # alarm), without it most windows are false alarms; the truth is the recording's own
    path = shared_file("dvxplorer_aedat4", "sample.aedat4")
    args = ("--recording", str(path), "--max-windows", "4", "--add-noise-hz", "3")
    on = _run(tmp_path, *args)
    off = _run(tmp_path, *args, "--support", "0")
    r_on, r_off = on["recordings"][str(path)], off["recordings"][str(path)]
    assert on["runs"][0]["params"]["support"] == 1 and off["runs"][0]["params"]["support"] == 0
    assert r_on["objects"] == r_off["objects"], "the added noise must not change the truth"
    assert r_on["false_alarm_rate"] == 0.0 and r_on["found"] == 1.0, r_on
    assert r_off["false_alarm_rate"] >= 0.5, r_off
    assert any("3 Hz per pixel of background activity added" in n
               for n in on["runs"][0]["notes"]), on["runs"][0]["notes"]
    for bad, msg in ((["--add-noise-hz", "-1"], "--add-noise-hz: must be a rate >= 0 Hz"),
                     ([], "--add-noise-hz: applies to --recording")):
        argv = ["evaluate", "--preset", "static", "--duration", "0.05", "--quiet"]
        argv += bad if bad else ["--add-noise-hz", "1"]
        if bad:
            argv += ["--recording", str(path)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err, err
    assert main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet",
                 "--support", "5"]) == 2
    assert "--support: must be in 0..4, not 5" in capsys.readouterr().err


def test_add_background_activity_rate_order_and_origins():
    from evcollide.golden.types import EVENT_DTYPE
    from evcollide.host.filters import add_background_activity
    from evcollide.host.readers.base import EventChunk
    ev = np.zeros(4, EVENT_DTYPE)
    ev["t"] = [0, 300_000, 300_000, 1_000_000]
    ev["x"], ev["y"] = 3, 4
    chunks = [EventChunk(ev[:2], np.array([10, 11])), EventChunk(ev[2:], np.array([12, 13]))]
    out = list(add_background_activity(chunks, 20, 10, 5.0, seed=2))
    e = np.concatenate([c.events for c in out])
    o = np.concatenate([c.origin for c in out])
    assert np.all(np.diff(e["t"]) >= 0), "merged in time order"
    noise = ~((e["x"] == 3) & (e["y"] == 4) & np.isin(e["t"], ev["t"]))
    # 5 Hz x 200 pixels x 1 s = 1000 events, Poisson
    assert 900 < int(noise.sum()) < 1100, int(noise.sum())
    assert e["x"].max() < 20 and e["y"].max() < 10 and set(np.unique(e["p"])) <= {0, 1}
    # the recording's own events keep their origins, and a noise event takes the origin of the
    # recording's event after it
    assert o[~noise].tolist() == [10, 11, 12, 13]
    first_chunk = len(out[0].events)
    assert set(o[:first_chunk][noise[:first_chunk]].tolist()) <= {11}
    assert set(o[first_chunk:][noise[first_chunk:]].tolist()) <= {12, 13}
    same = list(add_background_activity(chunks, 20, 10, 0.0))
    assert all(a is b for a, b in zip(same, chunks)), "rate 0 passes the chunks through"
    with pytest.raises(ValueError):
        list(add_background_activity(chunks, 20, 10, float("nan")))


# ---- event truth ------------------------------------------------------------------------------

def _blob(rng, r0, c0, h, w, n, t0=0, t1=10_000):
    return make_events(rng.integers(t0, t1, n), rng.integers(c0, c0 + w, n),
                       rng.integers(r0, r0 + h, n), rng.integers(0, 2, n))


def test_window_truth_blob_noise_and_hot_pixel():
    rng = np.random.default_rng(11)
    blob = _blob(rng, 40, 60, 20, 30, 400)
    noise = make_events(rng.integers(0, 10_000, 60), rng.integers(0, 160, 60),
                        rng.integers(0, 120, 60), 0)
    near = ((noise["y"] >= 28) & (noise["y"] < 72) & (noise["x"] >= 48) & (noise["x"] < 102))
    noise = noise[~near]              # noise next to the object would (rightly) join it
    hot = make_events(np.arange(0, 10_000, 100), np.full(100, 5), np.full(100, 7), 1)
    ev = np.concatenate([blob, noise, hot])
    boxes = window_truth(ev, [], 160, 120)
    assert len(boxes) == 1, f"one object expected, got {boxes}"
    r0, c0, r1, c1 = boxes[0]
    assert 40 <= r0 <= 42 and 57 <= r1 <= 59 and 60 <= c0 <= 62 and 87 <= c1 <= 89, boxes[0]


def test_window_truth_two_objects_and_small_one():
    rng = np.random.default_rng(12)
    ev = np.concatenate([_blob(rng, 10, 10, 15, 15, 300), _blob(rng, 60, 100, 15, 15, 300),
                         _blob(rng, 100, 10, 4, 4, 60)])        # 4 x 4: extents not > 5
    boxes = window_truth(ev, [], 160, 120)
    assert len(boxes) == 2, boxes
    assert boxes[0][:2] == (10, 10) and boxes[1][:2] == (60, 100), boxes


def _lamp(rng, r0, c0, size, t0, t1, period_us=10_000, per_edge=1):
    """A flickering light: every pixel of a size x size square fires ON at phase 0 and OFF at
    half a period (0.3 ms of jitter), ``per_edge`` events each."""
    ys, xs = np.mgrid[r0:r0 + size, c0:c0 + size]
    parts = []
    for k in range(int((t1 - t0) // period_us)):
        for phase, pol in ((0, 1), (period_us // 2, 0)):
            for _ in range(per_edge):
                t = t0 + k * period_us + phase + rng.integers(0, 300, xs.size)
                parts.append(make_events(t, xs.ravel(), ys.ravel(), pol))
    ev = np.concatenate(parts)
    return ev[np.argsort(ev["t"], kind="stable")]


def test_window_truth_flicker_is_ignored_not_required():
    # a lamp at 100 Hz (and a screen at 120 Hz) beside a moving blob, 50 ms windows: the lamp
    # is an ignore box (moving false), the blob an object; a blob seen for 3 ms only (all its
    # events near one phase) stays an object; the published 10 ms windows judge the lamp over
    # their 30 ms context
    from evcollide.host.metrics import split_truth
    from evcollide.host.flicker import flicker_lock
    rng = np.random.default_rng(5)
    blob = _blob(rng, 40, 60, 20, 30, 600, 0, 50_000)
    lamp = _lamp(rng, 90, 120, 10, 0, 50_000)
    screen = _lamp(rng, 10, 10, 12, 0, 50_000, period_us=1e6 / 120)
    assert flicker_lock(lamp["t"], lamp["p"], 10_000) > 0.9
    assert flicker_lock(blob["t"], blob["p"], 10_000) < 0.2
    boxes = window_truth(np.concatenate([blob, lamp, screen]), [], 160, 120)
    req, ign = split_truth(boxes)
    assert len(req) == 1 and req[0][:2] == (40, 60), boxes
    assert sorted(b[:2] for b in ign) == [(10, 10), (90, 120)], boxes
    brief = _blob(rng, 40, 60, 20, 30, 600, 20_000, 23_000)
    assert len(split_truth(window_truth(brief, [], 160, 120))[0]) == 1
    ten = [_lamp(rng, 90, 120, 10, k * 10_000, (k + 1) * 10_000) for k in range(3)]
    own = np.concatenate([ten[1], blob[(blob["t"] >= 10_000) & (blob["t"] < 20_000)]])
    req, ign = split_truth(window_truth(own, [ten[0], ten[2]], 160, 120))
    assert len(req) == 1 and len(ign) == 1 and ign[0][:2] == (90, 120), (req, ign)


def test_drop_flicker_detections(tmp_path, capsys):
    # the host's filter drops a detection on a lamp (its box's events lock to 100 Hz) and
    # keeps one on a moving blob and one whose box holds both (R about 0.63 < 0.8: the blob's
    # events dilute the lock); detect on a recording with a lamp reports the blob only
    # (summary.flicker_dropped), --flicker-lock none keeps both
    from evcollide.host.cluster import Detection
    from evcollide.host.convert import format_event_lines
    from evcollide.host.flicker import drop_flicker
    rng = np.random.default_rng(6)
    blob = _blob(rng, 40, 60, 20, 30, 600, 0, 50_000)
    lamp = _lamp(rng, 90, 120, 10, 0, 50_000)
    ev = np.concatenate([blob, lamp])
    ev = ev[np.argsort(ev["t"], kind="stable")]
    dets = [Detection((50, 75), (40, 60, 59, 89), 1), Detection((95, 125), (90, 120, 99, 129), 1),
            Detection((70, 95), (40, 60, 99, 129), 1)]
    kept, dropped = drop_flicker(dets, ev, 0.8)
    assert dropped == [dets[1]] and kept == [dets[0], dets[2]], (kept, dropped)
    path = tmp_path / "lamp.txt"
    moving = np.concatenate([_blob(rng, 40, 10 + 2 * k, 20, 30, 300, k * 10_000,
                                   (k + 1) * 10_000) for k in range(30)])
    lamp = _lamp(rng, 90, 120, 10, 0, 300_000, per_edge=2)
    ev = np.concatenate([moving, lamp])
    path.write_bytes(format_event_lines(ev[np.argsort(ev["t"], kind="stable")]))
    counts = {}
    for extra in ((), ("--flicker-lock", "none")):
        js = tmp_path / "d.json"
        # the event filter off: it would take the lamp's events before the clustering
        assert main(["detect", str(path), "--format", "dissertation", "--frame", "160x120",
                     "--quiet", "--json", str(js), "--flicker-filter", "none", *extra]) == 0, \
            capsys.readouterr().err
        doc = json.loads(js.read_text())
        counts[extra] = ([len(w["detections"]) for w in doc["windows"]],
                         doc["summary"]["flicker_dropped"])
    on, off = counts[()], counts[("--flicker-lock", "none")]
    assert on[1] >= 5 and off[1] == 0, (on, off)
    assert sum(off[0]) - sum(on[0]) == on[1], (on, off)
    assert main(["detect", str(path), "--flicker-lock", "0"]) == 2
    assert "option --flicker-lock: must be a number in (0, 1] or none, not '0'" in \
        capsys.readouterr().err


def _lit(rng, ys, xs, t0, t1, period_us, miss=0.0, jitter_us=150.0):
    """Pixels ``(ys, xs)`` lit by light following a sine: each fires one ON a period at its own
    phase in the rising half and one OFF half a period later, ``jitter_us`` of normal jitter,
    missing a period with probability ``miss``."""
    phase = np.arcsin(rng.uniform(-1, 1, xs.size)) / np.pi * period_us / 2
    parts = []
    for k in range(int((t1 - t0) // period_us)):
        for off, pol in ((0.0, 1), (period_us / 2, 0)):
            fire = rng.random(xs.size) >= miss
            t = t0 + k * period_us + period_us / 4 + off + phase + rng.normal(0, jitter_us,
                                                                             xs.size)
            t = np.clip(np.round(t), t0, t1 - 1).astype(np.int64)
            parts.append(make_events(t[fire], xs[fire], ys[fire], pol))
    ev = np.concatenate(parts)
    return ev[np.argsort(ev["t"], kind="stable")]


def _windows_of(ev, window_us):
    t0 = int(ev["t"][0])
    k = (ev["t"].astype(np.int64) - t0) // window_us
    return [ev[k == i] for i in range(int(k.max()) + 1)]


def test_flicker_filter_drops_lit_pixels_keeps_moving_texture():
    # a room lit at 120 Hz (a sine: every pixel at its own phase, so no lock over a group)
    # and at 100 Hz; a textured blob moving over clean pixels. The filter drops nearly all
    # light (a period missed in ten still caught: two of the four before), < 1 % of the
    # blob's events (no period at a pixel); chunks cut anywhere give the same answer
    from evcollide.host.flicker import FlickerFilter, flicker_lock
    rng = np.random.default_rng(9)
    ys, xs = np.mgrid[0:40, 0:60]
    lit120 = _lit(rng, ys.ravel(), xs.ravel(), 0, 300_000, 1e6 / 120, miss=0.1)
    lit100 = _lit(rng, ys.ravel() + 60, xs.ravel(), 0, 300_000, 10_000.0)
    assert flicker_lock(lit120["t"], lit120["p"], 1e6 / 120) < 0.8     # the lock misses it
    blob = np.concatenate([_blob(rng, 50, 80 + k, 30, 30, 400, k * 10_000, (k + 1) * 10_000)
                           for k in range(30)])
    ev = np.concatenate([lit120, lit100, blob])
    label = np.concatenate([np.zeros(len(lit120) + len(lit100), bool), np.ones(len(blob), bool)])
    order = np.argsort(ev["t"], kind="stable")
    ev, label = ev[order], label[order]
    f = FlickerFilter(160, 120)
    flick = np.concatenate([f.flicker(w) for w in _windows_of(ev, 50_000)])
    late = ev["t"] >= 40_000
    assert flick[~label & late].mean() > 0.99, flick[~label & late].mean()
    assert flick[label].mean() < 0.01, flick[label].mean()
    # the stream's first four periods look forward: light caught from the first event
    early = ev["t"] < 40_000
    assert flick[~label & early].mean() > 0.98 and flick[label & early].mean() < 0.01
    # cut anywhere after the first 50 ms (the forward look ends with the first call's events)
    g = FlickerFilter(160, 120)
    start = int(np.searchsorted(ev["t"], 50_000))
    cuts = np.concatenate([[start], np.sort(rng.choice(np.arange(start + 1, len(ev)), 7,
                                                       replace=False))])
    assert np.array_equal(np.concatenate([g.flicker(c) for c in np.split(ev, cuts)]), flick)
    h = FlickerFilter(160, 120)
    kept = np.concatenate([h(w) for w in _windows_of(ev, 50_000)])
    assert len(kept) == int((~flick).sum())
    assert h.dropped == int(flick.sum()) == h.seen - len(kept)
    with pytest.raises(ValueError, match="sorted by time"):
        FlickerFilter(160, 120).flicker(ev[::-1])
    with pytest.raises(ValueError, match="tol_us"):
        FlickerFilter(160, 120, tol_us=5000)


def test_flicker_filter_in_detect_and_truth(tmp_path, capsys):
    # a lit room (120 Hz sine) with a blob moving in front of a clean part: the default drops
    # the light's events before the pipeline (detect's filtered_out) and finds the blob alone;
    # --flicker-filter none reports the light too. The event truth also drops them: one
    # moving object a window and nothing else
    from evcollide.host.convert import format_event_lines
    from evcollide.host.metrics import split_truth
    from evcollide.host.realtruth import TruthParams, iter_recording_truth
    from evcollide.host.windows import Window
    rng = np.random.default_rng(10)
    ys, xs = np.mgrid[0:30, 100:160]
    lit = _lit(rng, ys.ravel(), xs.ravel(), 0, 300_000, 1e6 / 120)
    moving = np.concatenate([_blob(rng, 60, 10 + 2 * k, 20, 30, 300, k * 10_000,
                                   (k + 1) * 10_000) for k in range(30)])
    ev = np.concatenate([moving, lit])
    ev = ev[np.argsort(ev["t"], kind="stable")]
    path = tmp_path / "lit.txt"
    path.write_bytes(format_event_lines(ev))
    dets = {}
    for extra in ((), ("--flicker-filter", "none")):
        js = tmp_path / "d.json"
        assert main(["detect", str(path), "--format", "dissertation", "--frame", "160x120",
                     "--quiet", "--json", str(js), *extra]) == 0, capsys.readouterr().err
        doc = json.loads(js.read_text())
        dets[extra] = [[d["bbox"] for d in w["detections"]] for w in doc["windows"][1:]]
    on, off = dets[()], dets[("--flicker-filter", "none")]
    assert all(len(b) == 1 and 55 <= b[0][0] <= 65 for b in on), on
    assert all(any(b[0] < 30 and b[1] >= 95 for b in w) for w in off), off
    wins = [Window(i, 0, 0, w) for i, w in enumerate(_windows_of(ev, 50_000))]
    truth = list(iter_recording_truth(wins, 160, 120))
    assert all(len(b) == 1 and len(split_truth(b)[0]) == 1 for b in truth[1:]), truth
    # without it the lit patch is a group of its own, an ignore box by its lock (R near pi / 4)
    raw = list(iter_recording_truth(wins, 160, 120, TruthParams(flicker_filter_us=None)))
    assert all(len(split_truth(b)[1]) == 1 for b in raw[1:]), raw
    assert main(["detect", str(path), "--flicker-filter", "5000"]) == 2
    assert ("option --flicker-filter: must be a whole number of microseconds in 1..4165 or "
            "none, not '5000'") in capsys.readouterr().err


def test_flicker_filter_leaves_the_rtl_its_raw_words(monkeypatch):
    # --engine rtl on a RAW EVT 3.0 file feeds the file's words to the RTL's own decoder (as
    # the board); the default profile's flicker filter alone does not take that path away (it
    # is not applied, and the run says so), an activity filter the user asked for does
    from evcollide.golden.params import profile
    from evcollide.golden.types import Camera
    from evcollide.host import pipeline
    from evcollide.host.filters import EventFilter
    from evcollide.host.windows import WindowStats

    class Words:
        format, path, where, origin_kind = "evt3", "f.raw", str, "byte"

        def words(self):
            return iter(())

        def chunks(self):
            return iter(())

    class Engine:
        def run_words(self, blocks, omega_for, **kw):
            return iter(())

        def process(self, *a, **kw):
            raise AssertionError("not the word path")

    monkeypatch.setattr(pipeline, "make_engine", lambda *a: Engine())
    cam = Camera(32, 24)
    for act, word_path in ((None, True), (1000, False)):
        cfg = pipeline.RunConfig(profile("default"), warp="none", engine="rtl",
                                 event_filter=EventFilter(32, 24, act, None, 500))
        stats = WindowStats()
        called = []
        monkeypatch.setattr(Engine, "run_words", lambda self, *a, **kw: called.append(1)
                            or iter(()))
        list(pipeline.run(Words(), cam, pipeline.OmegaSource(cam), cfg, stats=stats))
        assert bool(called) == word_path, act
        assert ("flicker_filter" in stats.extra) == word_path, stats.extra


def _noise(rng, rate_hz, t0, t1, width, height):
    n = int(rng.poisson(rate_hz * (t1 - t0) * 1e-6 * width * height))
    return make_events(np.sort(rng.integers(t0, t1, n)), rng.integers(0, width, n),
                       rng.integers(0, height, n), 0)


def test_window_truth_follows_the_noise_rate():
    # 1 Hz per pixel over three 50 ms windows: fixed minimums call noise clumps objects, the
    # noise-adaptive ones keep only the blob
    from evcollide.host.realtruth import TruthParams, noise_level, support_minimums
    rng = np.random.default_rng(21)
    w, h = 160, 120
    wins = [_noise(rng, 1.0, k * 50_000, (k + 1) * 50_000, w, h) for k in range(3)]
    wins[1] = np.concatenate([wins[1], _blob(rng, 40, 60, 20, 30, 400, 50_000, 100_000)])
    boxes = window_truth(wins[1], [wins[0], wins[2]], w, h)
    assert len(boxes) == 1, boxes
    r0, c0, r1, c1 = boxes[0]
    # (noise right beside the object joins it: 2 px of slack)
    assert 38 <= r0 <= 43 and 57 <= r1 <= 62 and 58 <= c0 <= 63 and 86 <= c1 <= 91, boxes
    fixed = window_truth(wins[1], [wins[0], wins[2]], w, h,
                         TruthParams(noise_adaptive=False, own_min=0))
    assert len(fixed) > 1, f"the fixed support should fail here: {fixed}"
    ctx = sum(np.bincount(e["y"].astype(int) * w + e["x"], minlength=w * h) for e in wins)
    lam = noise_level(ctx.reshape(h, w))
    assert 0.1 <= lam <= 0.2, f"3 x 50 ms at 1 Hz is 0.15 events a pixel, estimated {lam}"
    m_ctx, m_own = support_minimums(ctx.reshape(h, w), 3, TruthParams())
    assert m_ctx > 3 and m_own > 1, (m_ctx, m_own)
    assert support_minimums(np.zeros((h, w), np.int64), 3, TruthParams()) == (3, 1)
    # the tail per pixel shrinks with frames above 320 x 240: as many chance passes a frame
    assert TruthParams().tail(320 * 240) == TruthParams().tail(160 * 120) == 1e-3
    assert TruthParams().tail(1280 * 720) == pytest.approx(1e-3 / 12)


def test_window_truth_leaves_out_a_fast_objects_trail():
    # the object covers columns 20-49 in window k-1 and 50-79 in window k; noise where it
    # was is supported by its old events, but has no support of window k's own: the box of
    # window k starts at column 50, not at the noise
    from evcollide.host.realtruth import TruthParams
    rng = np.random.default_rng(22)
    prev = _blob(rng, 40, 20, 20, 30, 600, 0, 50_000)
    cur = _blob(rng, 40, 50, 20, 30, 600, 50_000, 100_000)
    # single events 3 px apart (no two within each other's 5 x 5), linked to the object
    trail = make_events(np.arange(50_000, 50_005), np.arange(35, 50, 3), np.full(5, 45), 0)
    boxes = window_truth(np.concatenate([cur, trail]), [prev], 160, 120)
    assert len(boxes) == 1 and boxes[0][1] >= 50, boxes
    old = window_truth(np.concatenate([cur, trail]), [prev], 160, 120,
                       TruthParams(noise_adaptive=False, own_min=0))
    assert old[0][1] < 50, f"without the own-window test the trail joins the box: {old}"


@pytest.mark.parametrize("s", [1, 2, 3, 4, 7, 19, 38])
def test_link_grow_is_the_square_dilation(s):
    from scipy import ndimage

    from evcollide.host.realtruth import link_grow
    rng = np.random.default_rng(s)
    for _ in range(10):
        h, w = (int(v) for v in rng.integers(3, 90, 2))
        m = rng.random((h, w)) < rng.uniform(0.002, 0.1)
        square = ndimage.binary_dilation(m, structure=np.ones((s, s), bool)) if s > 1 else m
        assert np.array_equal(link_grow(m, s), square), (s, h, w)


# ---- filters and adaptive window -----------------------------------------------------------

def _brute_activity(ev, width, height, dt):
    last = {}
    keep = []
    for e in ev:
        x, y, t = int(e["x"]), int(e["y"]), int(e["t"])
        lt = last.get((x, y))
        keep.append(lt is not None and t - lt <= dt)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx or dy:
                    last[(x + dx, y + dy)] = t
    return np.array(keep, dtype=bool)


@pytest.mark.parametrize("seed", range(6))
def test_activity_filter_matches_event_loop(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 600))
    w, h = (int(v) for v in rng.integers(1, 14, 2))
    ev = make_events(np.sort(rng.integers(0, 4000, n)), rng.integers(0, w, n),
                     rng.integers(0, h, n), rng.integers(0, 2, n))
    f = ActivityFilter(w, h, 250)
    cut = int(rng.integers(0, n + 1))                       # state carries across calls
    got = np.concatenate([f(ev[:cut]), f(ev[cut:])])
    want = ev[_brute_activity(ev, w, h, 250)]
    assert np.array_equal(got, want), (f"seed {seed}: {len(got)} kept, want {len(want)}; "
                                       f"first difference at {np.argmax(got != want[:len(got)])}")


def test_activity_filter_rejects_unsorted():
    ev = make_events([5, 3], [0, 1], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="sorted"):
        ActivityFilter(4, 4)(ev)


def test_polarity_and_chain():
    ev = make_events([0, 1, 2, 3], [0, 1, 1, 2], [0, 0, 0, 0], [1, 0, 1, 1])
    assert list(polarity_filter(ev, 1)["t"]) == [0, 2, 3]
    f = EventFilter(4, 1, activity_us=10, polarity=1)
    out = f(ev)
    # event 1 (p 0) is supported but dropped by polarity; 2 and 3 have a neighbour before
    assert list(out["t"]) == [2, 3], out
    assert f.seen == 4 and f.kept == 2 and f.describe() == "activity 10 us, polarity 1"


def test_adaptive_window_rule_and_windows():
    rule = AdaptiveWindow(100, first_us=10_000, min_us=2_500, max_us=50_000)
    assert rule.next_length(10_000, 100) == 10_000
    assert rule.next_length(10_000, 400) == 2_500, "4x the rate: a quarter of the window"
    assert rule.next_length(10_000, 10) == 50_000, "clipped to max_us"
    assert rule.next_length(10_000, 0) == 50_000
    assert rule.next_length(10_000, 30) == 32_500, "rounded to the 2.5 ms quantum"
    fine = [Window(k, 2_500 * k, 2_500 * (k + 1),
                   make_events(2_500 * k + np.arange(50), np.zeros(50), np.zeros(50), 1))
            for k in range(12)]
    wins = list(iter_adaptive_windows(fine, rule))
    spans = [(w.t_start_us, w.t_end_us, len(w.events)) for w in wins]
    # 10 ms = 200 events (2x target) -> 5 ms windows of 100 events from then on
    assert spans[0] == (0, 10_000, 200) and spans[1] == (10_000, 15_000, 100), spans
    assert all(e - s == 5_000 for s, e, _ in spans[1:]), spans
    assert [w.index for w in wins] == list(range(len(wins)))
    with pytest.raises(ValueError, match="multiples"):
        AdaptiveWindow(10, first_us=10_000, min_us=3_000)


def test_threshold_schedule_cap_and_gate():
    """min(b + a|omega|, cap), and 1 (nothing passes) from the gate rate on."""
    from evcollide.golden.params import AlgorithmParams, profile
    p = AlgorithmParams(threshold=-1.0, adaptive_a=50.0, threshold_cap=0.15, gate_rad_s=1.0)
    for w, want in ((0.0, -1.0), (0.01, -0.5), (0.023, 0.15), (0.5, 0.15), (0.999, 0.15),
                    (1.0, 1.0), (7.0, 1.0)):
        got = p.window_threshold(w)
        assert got == pytest.approx(want), f"|omega| = {w} rad/s: threshold {got}, not {want}"
    # without cap and gate it is the published b + a|omega| (backward compatible)
    assert AlgorithmParams(threshold=0.2, adaptive_a=2.0).window_threshold(0.5) == 1.2
    assert profile("dissertation").window_threshold(3.0) == 0.2
    for bad in (dict(threshold_cap=1.5), dict(gate_rad_s=0.0)):
        with pytest.raises(ValueError) as err:
            AlgorithmParams(**bad)
        assert next(iter(bad)) in str(err.value), err.value


def test_evaluate_threshold_cap_option_and_extra_preset(tmp_path):
    doc = _run(tmp_path, "--preset", "dynamic_slow_1", "--seed", "3", "--duration", "0.04",
               "--window-ms", "20", "--threshold-cap", "0.15")
    run = doc["runs"][0]
    assert run["params"]["threshold_cap"] == 0.15, run["params"]
    assert set(doc["presets"]) == {"dynamic_slow_1"}, doc["presets"].keys()
    assert doc["presets"]["dynamic_slow_1"]["windows"] == 2, doc["presets"]["dynamic_slow_1"]


def test_truth_frame_follows_the_warp():
    from evcollide.host.evaluate import truth_frame
    assert [truth_frame(w) for w in ("pinhole", "seed", "none")] == ["warped", "warped", "image"]


def test_mode_windows_follow_the_rate_before_each_window():
    from evcollide.golden.params import profile
    from evcollide.host.adaptive import MotionModes, iter_mode_windows
    still, moving = profile("default"), profile("rotating")
    modes = MotionModes(moving, switch_rad_s=0.5)
    assert modes.quantum_us(still) == 10_000
    fine = [Window(k, k * 10_000, (k + 1) * 10_000, make_events([], [], [], []))
            for k in range(20)]

    def omega(t0, t1):                       # rotating from 80 ms on
        return np.array([0.0, 1.0 if t0 >= 80_000 else 0.0, 0.0])

    got = [(w.t_start_us, w.t_end_us, mv) for w, mv in iter_mode_windows(fine, still, modes,
                                                                         omega)]
    # 0-50 still; 50-100 still (its lookback 40-50 is still); then rotating 20 ms windows:
    # the one at 100 looks back at 90-100 (rotating)
    assert got[:2] == [(0, 50_000, False), (50_000, 100_000, False)], got
    assert got[2:] == [(100_000, 120_000, True), (120_000, 140_000, True),
                       (140_000, 160_000, True), (160_000, 180_000, True),
                       (180_000, 200_000, True)], got
    with pytest.raises(ValueError):
        MotionModes(moving, rank=17)


def test_time_test_two_sided_and_the_reference_form():
    from evcollide.golden.params import AlgorithmParams
    from evcollide.golden.reference import process_window
    from evcollide.golden.types import Camera
    from evcollide.host.adaptive import time_test
    # three pixels: one early (events at 0-1 ms), one in the middle, one late (9-10 ms)
    ev = make_events([100, 900, 4_900, 5_100, 9_100, 9_900], [2, 2, 5, 5, 8, 8],
                     [3, 3, 3, 3, 3, 3], [0, 1, 0, 1, 0, 1])
    cam = Camera(width=12, height=6)
    params = AlgorithmParams(window_us=10_000, threshold=0.2, morphology="none")
    im = process_window(ev, 0, np.zeros(3), cam, params, warp="none")
    one = time_test(im.count, im.time_sum, 0.2, 10_000)
    assert np.array_equal(one, im.score_mask), "one-sided test differs from the reference"
    assert np.argwhere(one).tolist() == [[3, 8]], np.argwhere(one)
    two = time_test(im.count, im.time_sum, 0.2, 10_000, two_sided=True)
    assert np.argwhere(two).tolist() == [[3, 2], [3, 8]], np.argwhere(two)
    # the middle pixel fails both; an empty window passes nothing
    assert not time_test(np.zeros((2, 2)), np.zeros((2, 2)), 0.0, 10_000, True).any()


def test_time_test_significance_floor():
    from evcollide.host.adaptive import MotionModes, time_test
    from evcollide.golden.params import profile
    # global mean 5 ms of a 10 ms window; pixel a: one event at 8 ms (score 0.3), pixel b:
    # four events with mean 8 ms (score 0.3), pixel c: the balancing early events
    count = np.array([[1, 4, 5]])
    time_sum = np.array([[8_000, 32_000, 10_000]])
    assert time_test(count, time_sum, 0.15, 10_000).tolist() == [[True, True, False]]
    # z = 1.5: pixel a needs 1.5 / sqrt(12) = 0.433 > 0.3 and fails, b needs 0.217 and passes
    assert time_test(count, time_sum, 0.15, 10_000, z=1.5).tolist() == [[False, True, False]]
    # the floor never lowers the threshold: z = 0.1 floors at 0.029 < 0.15 (as z = 0)
    assert np.array_equal(time_test(count, time_sum, 0.15, 10_000, z=0.1),
                          time_test(count, time_sum, 0.15, 10_000))
    assert time_test(count, time_sum, 0.35, 10_000, z=0.1).tolist() == [[False, False, False]]
    # two-sided: c's mean 2 ms (score -0.3, 5 events) passes with the floor at 0.19
    assert time_test(count, time_sum, 0.15, 10_000, True, 1.5).tolist() == [[False, True, True]]
    moving = profile("rotating_open")
    assert MotionModes(moving, z=1.0).retests and not MotionModes(moving).retests
    with pytest.raises(ValueError):
        MotionModes(moving, z=-1.0)


def test_end_view_box_clips_the_side_that_leaves_the_view():
    from evcollide.golden.params import profile
    from evcollide.golden.types import Camera
    from evcollide.host.adaptive import end_view_box
    cam = Camera(width=240, height=180, fx=200.0, fy=200.0, cx=120.0, cy=90.0)
    p = profile("rotating_open")                  # 20 ms, warp to the window start
    assert end_view_box(0, 20_000, np.zeros(3), cam, p) == (0.0, 239.0, 0.0, 179.0)
    # a yaw: the scene moves sideways by f * w * W * (1 + (x - cx)**2 / f**2) over the window,
    # 8 px at the centre, 10.9 px at a corner (200 * 2 * 0.02 * 1.36); one vertical border
    # loses those columns, the other none; the rows lose at most the corners' small tilt
    x_lo, x_hi, y_lo, y_hi = end_view_box(0, 20_000, np.array([0.0, 2.0, 0.0]), cam, p)
    lost = x_lo + (239.0 - x_hi)
    assert 10.0 < lost < 11.5 and min(x_lo, 239.0 - x_hi) == 0.0, (x_lo, x_hi)
    assert y_lo < 3.0 and y_hi > 176.0, (y_lo, y_hi)


def test_motion_options_are_refused_where_they_would_do_nothing(capsys):
    assert main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet",
                 "--motion-clip-view"]) == 2
    assert "--motion-clip-view: needs --motion-profile" in capsys.readouterr().err
    # detect and cosim run no ego-motion modes, so they do not take the options at all.
    for cmd in ("detect", "cosim"):
        for opt in (["--motion-profile", "rotating"], ["--motion-two-sided"]):
            assert main([cmd, "nowhere.aedat4", *opt]) == 2
            err = capsys.readouterr().err
            assert "unrecognized arguments: " + " ".join(opt) in err, err
            assert "Traceback" not in err


def test_motion_two_sided_clip_view_options(tmp_path):
    doc = _run(tmp_path, "--preset", "dynamic_1", "--seed", "3", "--duration", "0.06",
               "--motion-profile", "rotating_open", "--motion-switch", "0", "--motion-rank",
               "12", "--motion-two-sided", "--motion-clip-view")
    modes = doc["runs"][0]["modes"]
    assert modes["two_sided"] is True and modes["clip_view"] is True, modes
    assert modes["slope"] is False and modes["z"] == 0.0, modes
    assert doc["presets"]["dynamic_1"]["windows"] == 3, doc["presets"]["dynamic_1"]


def test_motion_z_option(tmp_path, capsys, monkeypatch):
    # --motion-z reaches the moving windows' time test
    import evcollide.host.adaptive as adaptive
    seen = []
    real = adaptive.time_test
    monkeypatch.setattr(adaptive, "time_test", lambda *a: seen.append(a[5]) or real(*a))
    doc = _run(tmp_path, "--preset", "dynamic_1", "--seed", "3", "--duration", "0.06",
               "--motion-profile", "rotating_open", "--motion-switch", "0", "--motion-z", "1")
    assert doc["runs"][0]["modes"]["z"] == 1.0 and seen == [1.0, 1.0, 1.0], seen
    assert main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet",
                 "--motion-z", "1"]) == 2
    assert "--motion-z: needs --motion-profile" in capsys.readouterr().err
    assert main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet",
                 "--motion-profile", "rotating_open", "--motion-z", "-1"]) == 2
    assert "--motion-z: must be a number >= 0" in capsys.readouterr().err


@pytest.mark.parametrize("extra, needle", [
    (["--binning", "2"], "option --binning: must be 1 with --motion-profile"),
    (["--motion-set", "binning=2"], "option --motion-set: binning must be 1"),
])
def test_motion_modes_refuse_binning(extra, needle, capsys):
    rc = main(["evaluate", "--preset", "dynamic_1", "--duration", "0.05", "--quiet",
               "--motion-profile", "rotating_open", *extra])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1, err


def test_motion_slope_option(tmp_path, capsys, monkeypatch):
    # --motion-slope reaches the moving windows' warp: each gets a slope, from the IMU.
    import evcollide.golden.reference as ref
    seen = []
    real = ref.warp_pinhole
    monkeypatch.setattr(ref, "warp_pinhole", lambda *a: seen.append(a[5]) or real(*a))
    args = ("--preset", "dynamic_3", "--seed", "3", "--duration", "0.06", "--motion-profile",
            "rotating_open", "--motion-switch", "0")
    plain = _run(tmp_path, *args)
    assert len(seen) == 3 and all(a is None for a in seen), seen
    seen.clear()
    slope = _run(tmp_path, *args, "--motion-slope")
    assert slope["runs"][0]["modes"]["slope"] is True
    assert plain["presets"]["dynamic_3"]["windows"] == slope["presets"]["dynamic_3"]["windows"]
    assert len(seen) == 3 and all(np.linalg.norm(a) > 1.0 for a in seen), seen
    assert main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet",
                 "--motion-slope"]) == 2
    assert "--motion-slope: needs --motion-profile" in capsys.readouterr().err


def test_motion_profile_option(tmp_path):
    doc = _run(tmp_path, "--preset", "dynamic_object_1", "--seed", "3", "--duration", "0.1",
               "--motion-profile", "rotating_open", "--motion-rank", "12")
    run = doc["runs"][0]
    assert run["profile"] == "still+rotating_open", run["profile"]
    assert run["modes"]["rank"] == 12 and run["modes"]["moving"]["window_us"] == 20_000, run
    p = doc["presets"]["dynamic_object_1"]
    # a still camera: every window is in the still mode, i.e. the default's 50 ms windows
    assert p["windows"] == 2 and p["detection_area"] == 1.0, p
    rc = main(["evaluate", "--preset", "static", "--duration", "0.1", "--quiet",
               "--motion-profile", "nope"])
    assert rc == 2
    doc = _run(tmp_path, "--preset", "static", "--duration", "0.04", "--motion-profile",
               "rotating_open", "--motion-switch", "0", "--motion-set", "window_us=10000",
               "--motion-set", "threshold_cap=none")
    modes = doc["runs"][0]["modes"]
    assert modes["moving"]["window_us"] == 10_000 and modes["moving"]["threshold_cap"] is None
    # switch 0: every window is rotating, i.e. 10 ms long
    assert doc["presets"]["static"]["windows"] == 4, doc["presets"]["static"]
    # a rotating preset: every window rotating, 20 ms long, scored in the warp's frame
    doc = _run(tmp_path, "--preset", "dynamic_1", "--seed", "3", "--duration", "0.06",
               "--motion-profile", "rotating_open", "--motion-rank", "12")
    d1 = doc["presets"]["dynamic_1"]
    assert d1["windows"] == 3 and d1["windows_with_objects"] == 3, d1
    for bad in ("colour=1", "window_us=fast", "count_min=0"):
        rc = main(["evaluate", "--preset", "static", "--duration", "0.04", "--quiet",
                   "--motion-profile", "rotating_open", "--motion-set", bad])
        assert rc == 2, f"--motion-set {bad} returned {rc}"


def test_position_at_end_figures_beside_the_union_ones(tmp_path, capsys):
    doc = _run(tmp_path, "--preset", "dynamic_object_1", "--seed", "3", "--duration", "0.1",
               "--warp-reference", "start")
    run = doc["runs"][0]
    assert run["params"]["warp_reference"] == "start", run["params"]
    end = run["position_at_end"]
    assert set(end["presets"]) == {"dynamic_object_1"}, end
    e = end["presets"]["dynamic_object_1"]
    for k in ("precision", "recall", "f1"):
        assert 0.0 <= e[k] <= 1.0, f"position_at_end.{k} = {e[k]}"
    # the same windows and objects: as many true and missed objects in total
    p = doc["presets"]["dynamic_object_1"]
    assert e["tp"] + e["fn"] == p["tp"] + p["fn"] == p["objects"], (e, p)
    assert "P at end" in capsys.readouterr().out


def test_noisy_recording_raises_the_support_filter(tmp_path, capsys):
    # a still scene at 4 Hz per pixel, written as a recording: the default's run estimates
    # the noise over the first second and uses k = 2 (a note says so); --no-support-auto keeps
    # k = 1 and points at --support 2; the presets' 0.1 Hz changes nothing; the `still`
    # profile (closing then opening) raises k from about 1 Hz on
    from evcollide.host.convert import format_event_lines
    from evcollide.host.scenarios import make_scene
    paths = {}
    for rate in (0.1, 1.5, 4.0):
        paths[rate] = tmp_path / f"noise_{rate}.txt"
        paths[rate].write_bytes(format_event_lines(make_scene(
            "static", noise_hz=rate, seed=4, duration_s=0.3).events()))
    args = ("--format", "dissertation", "--frame", "240x180")

    def notes(rate, *extra):
        doc = _run(tmp_path, "--recording", str(paths[rate]), *args, *extra)
        return [n for n in doc["runs"][0]["notes"] if "activity" in n], \
            doc["recordings"][str(paths[rate])]

    quiet, _ = notes(0.1)
    assert quiet == [], quiet
    auto, rec = notes(4.0)
    assert len(auto) == 1 and "support filter k = 2" in auto[0], auto
    est = float(auto[0].split("about ")[1].split(" Hz")[0])
    assert 3.5 <= est <= 4.2, auto
    assert rec["false_alarm_rate"] == 0.0 and rec["support"] == 2, rec
    assert rec["noise_hz"] == pytest.approx(est, abs=0.05), rec
    kept, rec1 = notes(4.0, "--no-support-auto")
    assert len(kept) == 1 and "--support 2 holds about 3 Hz" in kept[0], kept
    assert rec1["false_alarm_rate"] > 0.5 and rec1["support"] == 1, rec1
    given, _ = notes(4.0, "--support", "1")
    assert "--support 2 holds" in given[0], given
    # 1.5 Hz: the default's k = 1 holds it, the `still` profile's does not
    assert notes(1.5)[0] == [], notes(1.5)
    still, rec2 = notes(1.5, "--profile", "still")
    assert len(still) == 1 and "k = 1 holds about 1.2 Hz" in still[0], still
    assert rec2["support"] == 2 and rec2["false_alarm_rate"] == 0.0, rec2
    # detect: the same choice, in its note and its JSON summary
    js = tmp_path / "d.json"
    assert main(["detect", str(paths[4.0]), *args, "--warp", "none", "--json", str(js)]) == 0
    assert "support filter k = 2" in capsys.readouterr().err
    assert json.loads(js.read_text())["summary"]["support"] == 2


def test_quiet_small_frame_is_binned(tmp_path, capsys):
    # a quiet 240 x 180 still scene written as a recording: the default's run bins 2 x 2 (a
    # note says so, JSON "binning": 2); at 0.45 Hz with the support filter k = 2 too (unless
    # --support is given); --no-binning-auto, --binning 1, a noisier recording, a 640-wide
    # frame and the dissertation profile keep binning 1
    from evcollide.host.convert import format_event_lines
    from evcollide.host.scenarios import make_scene
    paths = {}
    for rate in (0.1, 0.45, 0.9):
        paths[rate] = tmp_path / f"n_{rate}.txt"
        paths[rate].write_bytes(format_event_lines(make_scene(
            "dynamic_object_1", noise_hz=rate, seed=4, duration_s=0.3).events()))

    def run(path, *extra, frame="240x180"):
        doc = _run(tmp_path, "--recording", str(path), "--format", "dissertation", "--frame",
                   frame, "--profile", "default,dissertation", *extra)
        notes = [n for r in doc["runs"] for n in r["notes"] if "binning 2 x 2" in n]
        rec = [r["recordings"][str(path)] for r in doc["runs"]]
        return notes, [r["binning"] for r in rec], [r["support"] for r in rec]

    notes, binning, support = run(paths[0.1])
    assert len(notes) == 1 and "a 240 x 180 frame" in notes[0], notes
    assert "support filter" not in notes[0], notes
    assert (binning, support) == ([2, 1], [1, 0]), (binning, support)  # default, dissertation
    notes, binning, support = run(paths[0.45])
    assert len(notes) == 1 and "with the support filter k = 2" in notes[0], notes
    assert (binning, support) == ([2, 1], [2, 0]), (binning, support)
    assert run(paths[0.45], "--support", "1")[1:] == ([1, 1], [1, 1])  # both runs k = 1
    for extra in (("--no-binning-auto",), ("--binning", "1")):
        assert run(paths[0.1], *extra)[:2] == ([], [1, 1]), extra
    assert run(paths[0.9])[:2] == ([], [1, 1])
    assert run(paths[0.1], frame="640x480")[:2] == ([], [1, 1])
    js = tmp_path / "d.json"
    assert main(["detect", str(paths[0.1]), "--format", "dissertation", "--frame", "240x180",
                 "--json", str(js)]) == 0
    assert "binning 2 x 2" in capsys.readouterr().err
    assert json.loads(js.read_text())["summary"]["binning"] == 2


HW_MODES = ("--morphology", "open", "--erode-rank", "12", "--warp-reference", "start",
            "--motion-profile", "rotating_open", "--motion-rank", "12", "--motion-set",
            "support=1")


def test_motion_modes_on_the_golden_engine_equal_the_rtl_twin(tmp_path, monkeypatch):
    # --engine golden runs the modes on one bit-exact pipeline with per-window lengths: the
    # still windows 50 ms, the rotating ones 20 ms, each with its mode's threshold
    from evcollide.golden.model import GoldenPipeline
    seen = []
    real = GoldenPipeline.process_window
    monkeypatch.setattr(GoldenPipeline, "process_window", lambda self, ev, k, t, c, **kw: (
        seen.append((self.config.window_min_us, self.config.window_us, c.window_us))
        or real(self, ev, k, t, c, **kw)))
    doc = _run(tmp_path, "--preset", "dynamic_1", "--seed", "3", "--duration", "0.12",
               "--engine", "golden", *HW_MODES)
    assert doc["presets"]["dynamic_1"]["windows"] == len(seen) >= 3, (doc, seen)
    assert {s[:2] for s in seen} == {(20_000, 50_000)}, seen
    assert {s[2] for s in seen} == {20_000}, "dynamic_1 rotates in every window"


@pytest.mark.parametrize("extra, needle", [
    ((), "both modes need the same morphology (still 'close_open', rotating 'open')"),
    (("--profile", "default"), "the profile 'default' has its own ego-motion modes"),
    (("--morphology", "open", "--erode-rank", "12", "--warp-reference", "start",
      "--motion-set", "support=1", "--motion-two-sided"), "the two-sided test, the view clip"),
])
def test_motion_modes_on_the_golden_engine_refuse_what_the_hardware_lacks(extra, needle,
                                                                          capsys):
    rc = main(["evaluate", "--preset", "dynamic_1", "--duration", "0.05", "--quiet",
               "--engine", "golden", "--motion-profile", "rotating_open", "--motion-rank", "12",
               *extra])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1 and "Traceback" not in err, err


@pytest.mark.parametrize("engine", ["float", "golden"])
def test_modes_profile_windows_follow_the_rotation(tmp_path, engine):
    # the modes profile through the ordinary pipeline: a still camera gets 50 ms windows, a
    # rotating one 20 ms windows, each scored against the truth of its own span
    doc = _run(tmp_path, "--preset", "static,dynamic_1", "--seed", "3", "--duration", "0.2",
               "--profile", "modes", "--engine", engine)
    assert doc["presets"]["static"]["windows"] == 4, doc["presets"]["static"]
    assert doc["presets"]["dynamic_1"]["windows"] == 10, doc["presets"]["dynamic_1"]
    assert doc["presets"]["dynamic_1"]["detection_area"] > 0.5, doc["presets"]["dynamic_1"]


def test_modes_profile_refuses_the_adaptive_window(capsys):
    rc = main(["evaluate", "--preset", "static", "--duration", "0.05", "--quiet", "--profile",
               "modes", "--adaptive-window", "1000"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot be combined with a profile with ego-motion modes" in err, err


def test_noise_limits_follow_the_mask_chain():
    # the automatic support filter and binning take the limits of the run's chain: the
    # default's rank-erosion opening holds more noise than a closing or a full erosion
    from evcollide.golden.params import profile
    from evcollide.host.cli import (NOISE_LIMITS_CLOSE_OPEN, NOISE_LIMITS_RANK_OPEN,
                                    noise_limits)
    assert noise_limits(profile("default")) is NOISE_LIMITS_RANK_OPEN
    for name in ("still", "dissertation", "rotating"):
        assert noise_limits(profile(name)) is NOISE_LIMITS_CLOSE_OPEN, name
    assert noise_limits(profile("default", erode_rank=16, moving_erode_rank=16)) \
        is NOISE_LIMITS_CLOSE_OPEN
    for lim in (NOISE_LIMITS_RANK_OPEN, NOISE_LIMITS_CLOSE_OPEN):
        assert lim.binned_k1 < lim.binned_k2 <= lim.k1 < lim.k2, lim
    assert NOISE_LIMITS_RANK_OPEN.k1 > NOISE_LIMITS_CLOSE_OPEN.k1
