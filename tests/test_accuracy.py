"""host.accuracy: the golden model against the float reference (a regression guard of the
acceptance thresholds on a short synthetic scene and on a real RPG slice), the bookkeeping of
compare_engines, the report and its command (scripts/golden_accuracy.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evcollide.golden import params as gparams
from evcollide.golden.params import AlgorithmParams
from evcollide.host import accuracy
from evcollide.host.accuracy import (ACCEPTANCE, STATED_AXIS, accuracy_report, compare_engines,
                                     format_table, passes)
from evcollide.host.errors import InputError
from evcollide.host.pipeline import OmegaSource, RunConfig, run

from conftest import REPO, shared_file

DISSERTATION = AlgorithmParams()


def assert_meets(res: dict, tag: str) -> None:
    """The acceptance thresholds, with the worst window named."""
    rows = res["per_window"]
    worst = min(rows, key=lambda r: r["identical"] / max(r["in_frame"], 1))
    assert res["identical_share"] >= ACCEPTANCE["identical_share"], (
        f"{tag}: {res['identical_share']:.5f} identical; worst window {worst['index']}: "
        f"{worst['identical']} of {worst['in_frame']}")
    far = max(rows, key=lambda r: r["max_px"])
    assert res["max_px"] <= ACCEPTANCE["max_px"], (
        f"{tag}: window {far['index']} has an event {far['max_px']} px from the float warp")
    bad = [r["index"] for r in rows if r["iou"] is not None and r["iou"] < 0.9]
    assert res["iou_mean"] >= ACCEPTANCE["iou_mean"], (
        f"{tag}: mean IoU {res['iou_mean']:.4f}; windows below 0.9: {bad}")
    diff = [r["index"] for r in rows if not r["detections_same"]]
    assert res["detections_share"] >= ACCEPTANCE["detections_share"], (
        f"{tag}: detections differ in windows {diff}")
    assert passes(res)["all"], f"{tag}: passes() disagrees: {passes(res)}"


def check_accounting(res: dict, tag: str) -> None:
    """Per window: the in-frame union splits into what each side keeps and drops."""
    for r in res["per_window"]:
        i = r["index"]
        assert r["golden_in_frame"] + r["golden_drops"] == r["in_frame"], (
            f"{tag}: window {i}: golden_in_frame + golden_drops != in_frame")
        assert r["float_in_frame"] + r["float_drops"] == r["in_frame"], (
            f"{tag}: window {i}: float_in_frame + float_drops != in_frame")
        assert r["identical"] <= r["in_frame"] - r["golden_drops"] - r["float_drops"], (
            f"{tag}: window {i}: more identical events than both sides keep")
        assert r["in_frame"] <= r["events"], f"{tag}: window {i}: in_frame > events"
    assert res["in_frame"] == sum(r["in_frame"] for r in res["per_window"]), f"{tag}: totals"


# ---- a short synthetic scene ------------------------------------------------------------------

@pytest.fixture(scope="module")
def fast_scene():
    """dynamic_object_2 for 30 ms: the camera at a peak of 3 rad/s, one ball at 2500 px/s
    (fast enough for the dissertation's time score to leave masks after the opening)."""
    case = accuracy._synthetic_case("dynamic_object_2", 3.0, 0.03, 0, 2500.0)
    rec, cam = case.open()
    return accuracy._Materialised(rec), cam


def test_synthetic_scene_meets_acceptance(fast_scene):
    rec, cam = fast_scene
    res = compare_engines(rec, cam, OmegaSource(cam, imu=rec.imu(), window_us=10_000),
                          DISSERTATION)
    assert res["windows"] == 3, res["windows"]
    assert res["windows_nonempty"] >= 2 and res["windows_with_detections"] >= 2, (
        f"the scene must give masks and detections: {res['windows_nonempty']} windows with a "
        f"mask, {res['windows_with_detections']} with detections")
    assert 2.0 < res["omega_max"] <= 3.0, res["omega_max"]
    assert_meets(res, "dynamic_object_2 at 3 rad/s")
    assert res["saturation_share"] < 0.01, res["saturation_share"]
    check_accounting(res, "dynamic_object_2 at 3 rad/s")
    assert res["config"] == {"name": "davis240", "frame": [240, 180], "binning": 1,
                             "count_bits": 6, "time_bits": 11, "warp_order": 3}


def test_golden_side_equals_the_runner(fast_scene):
    """The golden engine on the float run's windows gives what run(engine="golden") gives."""
    rec, cam = fast_scene
    omega = OmegaSource(cam, imu=rec.imu(), window_us=10_000)
    res = compare_engines(rec, cam, omega, DISSERTATION)
    outs = list(run(rec, cam, OmegaSource(cam, imu=rec.imu(), window_us=10_000),
                    RunConfig(DISSERTATION, "pinhole", "golden")))
    assert len(outs) == res["windows"]
    for r, o in zip(res["per_window"], outs):
        assert r["index"] == o.index, f"window {o.index}: index {r['index']}"
        assert r["mask_pixels_golden"] == int(np.count_nonzero(o.mask)), (
            f"window {o.index}: mask pixels {r['mask_pixels_golden']} vs the runner's "
            f"{int(np.count_nonzero(o.mask))}")
        assert r["detections_golden"] == len(o.detections), f"window {o.index}: detections"
        assert r["saturated"] == o.extra["saturated"], f"window {o.index}: saturated"
        assert np.allclose(r["omega"], o.omega), f"window {o.index}: omega"


def test_default_profile_modes_match_the_runner():
    """The default profile (ego-motion modes) on a rotating scene: compare_engines gives the
    golden engine each window's mode, as run(engine="golden") does; the two agree window by
    window and the golden model meets the acceptance against the float reference."""
    from evcollide.host.scenarios import make_scene
    scene = make_scene("dynamic_1", seed=3, duration_s=0.1)
    rec, cam = accuracy._Materialised(scene), scene.camera()
    params = gparams.profile("default")
    res = compare_engines(rec, cam, OmegaSource(cam, imu=rec.imu(), window_us=10_000),
                          params)
    outs = list(run(rec, cam, OmegaSource(cam, imu=rec.imu(), window_us=10_000),
                    RunConfig(params, "pinhole", "golden")))
    assert len(outs) == res["windows"] == 5, (len(outs), res["windows"])   # 20 ms windows
    assert {o.extra["mode"] for o in outs} == {"rotating"}
    assert res["windows_nonempty"] >= 3, res["windows_nonempty"]
    for r, o in zip(res["per_window"], outs):
        assert o.t_end_us - o.t_start_us == 20_000 and r["index"] == o.index, o.index
        assert r["mask_pixels_golden"] == int(np.count_nonzero(o.mask)), o.index
        assert r["detections_golden"] == len(o.detections), o.index
    assert_meets(res, "dynamic_1, default profile")


def test_windows_limit_and_warp_none(fast_scene):
    """``windows`` limits the run; with warp none both sides keep every event in place."""
    rec, cam = fast_scene
    res = compare_engines(rec, cam, OmegaSource(cam, gyro=np.zeros(3), window_us=10_000),
                          DISSERTATION, windows=2, warp="none")
    assert res["windows"] == 2, res["windows"]
    assert (res["identical"], res["golden_drops"], res["float_drops"], res["max_px"]) == (
        res["events"], 0, 0, 0), {k: res[k] for k in ("events", "identical", "max_px")}
    assert res["identical_share"] == 1.0


def test_count_width_at_10_rad_s():
    """At a peak of 10 rad/s a compensated edge piles up to ~70 events on one pixel in 10 ms:
    with count_bits=6 the golden model matches the float reference (masks present), where the
    default 4 bits saturate more than 10 % of the events (docs: 'Golden model against the
    float reference')."""
    case = accuracy._synthetic_case("dynamic_object_2", 10.0, 0.03, 0, 2500.0)
    rec, cam = case.open()
    rec = accuracy._Materialised(rec)
    omega = OmegaSource(cam, imu=rec.imu(), window_us=10_000)
    wide = compare_engines(rec, cam, omega, DISSERTATION, golden_overrides={"count_bits": 6})
    assert wide["config"]["count_bits"] == 6
    assert wide["windows_nonempty"] >= 2, wide["windows_nonempty"]
    assert wide["omega_max"] > 9.5, wide["omega_max"]
    assert_meets(wide, "dynamic_object_2 at 10 rad/s, count_bits=6")
    narrow = compare_engines(rec, cam, omega, DISSERTATION, windows=1,
                             golden_overrides={"count_bits": 4})
    assert narrow["saturation_share"] > 0.05, narrow["saturation_share"]


def test_empty_masks_count_as_iou_one():
    """A static scene without objects: no mask on either side; IoU 1 by convention, and the
    mean over windows with a mask is None."""
    case = accuracy._synthetic_case("static", None, 0.02, 0)
    rec, cam = case.open()
    res = compare_engines(rec, cam, case.omega(rec, cam, 10_000), DISSERTATION)
    assert res["windows"] == 2
    assert res["windows_nonempty"] == 0 and res["iou_mean_nonempty"] is None, res
    assert res["iou_mean"] == 1.0 and res["iou_min"] == 1.0
    assert all(r["iou"] is None for r in res["per_window"])
    assert res["detections_share"] == 1.0 and res["windows_with_detections"] == 0


def test_compare_engines_rejects_seed_warp(fast_scene):
    rec, cam = fast_scene
    with pytest.raises(InputError, match=r"^option --warp: seed has no hardware form; the "
                                         r"golden model takes pinhole or none$"):
        compare_engines(rec, cam, OmegaSource(cam, gyro=np.zeros(3)), DISSERTATION,
                        warp="seed")


# ---- a real slice ---------------------------------------------------------------------------

@pytest.mark.parametrize("rate", ["estimate", "stated"])
def test_rpg_boxes_rotation(rate):
    """RPG boxes_rotation (DAVIS240C, calib.txt) with its angular velocity estimate and with
    the stated 10 rad/s about (2, -3, 1)/sqrt(14)."""
    from evcollide.host.readers import open_recording
    folder = shared_file("rpg_ecd_slices", "boxes_rotation")
    est = np.loadtxt(folder / "omega_estimate_event_st_ppp.txt", ndmin=2)[0, 4:7]
    w = est if rate == "estimate" else 10.0 * np.asarray(STATED_AXIS)
    rec = open_recording(folder)
    rec.width, rec.height = 240, 180
    cam = rec.camera()
    res = compare_engines(rec, cam, OmegaSource(cam, gyro=w, window_us=10_000), DISSERTATION)
    assert res["events"] == 30_000 and res["windows"] == 1, (res["events"], res["windows"])
    assert res["omega_max"] == pytest.approx(float(np.linalg.norm(w)))
    assert res["in_frame"] > 25_000, res["in_frame"]
    assert_meets(res, f"boxes_rotation, {rate}")
    check_accounting(res, f"boxes_rotation, {rate}")


# ---- report, table, command -----------------------------------------------------------------

def test_report_table_and_shared_profiles(tmp_path, monkeypatch):
    """Two profiles with equal parameters share one run; the table has a row per case."""
    monkeypatch.setitem(gparams.PROFILES, "alias", gparams.PROFILES["dissertation"])
    rep = accuracy_report(tmp_path / "absent", profiles=("dissertation", "alias"),
                          presets=["dynamic_object_2"], synthetic_s=0.02, fast_s=0.02,
                          variants=False)
    d, a = rep["profiles"]["dissertation"], rep["profiles"]["alias"]
    assert d["same_as"] is None and a["same_as"] == "dissertation"
    names = [r["case"] for r in d["rows"]]
    assert names == ["synthetic dynamic_object_2 (own rate)", "synthetic dynamic_object_2",
                     "synthetic dynamic_object_2, 1 object at 2500 px/s"], names
    assert a["rows"] is d["rows"]
    assert set(d["pooled"]) == {"synthetic"}, set(d["pooled"])
    pooled = d["pooled"]["synthetic"]
    assert pooled["windows"] == sum(r["windows"] for r in d["rows"]), pooled["windows"]
    assert rep["settings"]["stated_omega"] == pytest.approx([10 * v for v in STATED_AXIS])
    table = format_table(rep)
    lines = table.splitlines()
    assert lines[0].startswith("**Profile `dissertation`** (window 10000 us"), lines[0]
    assert sum(ln.startswith("| synthetic dynamic_object_2") for ln in lines) == 3, table
    assert sum(ln.startswith("| **all synthetic**") for ln in lines) == 1, table
    assert "the same parameters as `dissertation`, the same figures." in table
    row = next(ln for ln in lines if ln.startswith("| synthetic dynamic_object_2 |"))
    assert len(row.split(" | ")) == len(accuracy._COLUMNS), row


SCRIPT = REPO / "scripts" / "golden_accuracy.py"


def test_script_writes_json(tmp_path):
    out = tmp_path / "acc.json"
    p = subprocess.run([sys.executable, str(SCRIPT), "--data", str(tmp_path / "absent"),
                        "--profiles", "dissertation", "--presets", "static",
                        "--synthetic-s", "0.02", "--fast-s", "0", "--json", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("**Profile `dissertation`**"), p.stdout[:200]
    rep = json.loads(Path(out).read_text())
    rows = rep["profiles"]["dissertation"]["rows"]
    assert [r["case"] for r in rows] == ["synthetic static (own rate)", "synthetic static"]
    assert all(r["passes"]["all"] for r in rows), [r["passes"] for r in rows]
    assert len(rows[1]["per_window"]) == rows[1]["windows"] == 2


def test_script_bad_profile(tmp_path):
    p = subprocess.run([sys.executable, str(SCRIPT), "--profiles", "fastest", "--json",
                        str(tmp_path / "x.json")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip() == ("golden_accuracy: option --profiles: unknown profile "
                                f"'fastest'; profiles: {', '.join(gparams.PROFILES)}"), p.stderr


def test_passes_thresholds():
    ok = {"identical_share": 0.99, "max_px": 1, "iou_mean": 0.97, "detections_share": 0.95}
    assert passes(ok) == {"identical": True, "max_px": True, "iou": True, "detections": True,
                          "all": True}
    for key, bad in (("identical_share", 0.9899), ("max_px", 2), ("iou_mean", 0.9699),
                     ("detections_share", 0.9499)):
        p = passes(dict(ok, **{key: bad}))
        assert not p["all"] and sum(not v for v in p.values()) == 2, (key, p)
