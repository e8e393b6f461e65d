"""The default profile on simulated static-camera recordings of sensors we do not hold, written
in their own file formats (scripts/sensor_matrix.py, docs/evaluation.md "Sensors we do not
have"): the real-data criterion of issue 3 on each format and frame size, the event truth
against the scene's exact boxes, the support filter chosen from the noise, the gyro bias."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "sensor_matrix.py"


def test_sensor_matrix_formats_and_criterion(tmp_path):
    out = tmp_path / "m.json"
    argv = [sys.executable, str(SCRIPT), "--sensor", "davis240", "--sensor", "davis346",
            "--sensor", "gen3", "--sensor", "gen4", "--scene", "walk", "--scene", "walk_3hz",
            "--duration", "0.3", "--out", str(tmp_path / "files"), "--json", str(out),
            "--support2"]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = {(r["sensor"], r["scene"]): r for r in json.loads(out.read_text())}
    assert len(rows) == 8, sorted(rows)
    suffixes = {Path(r["file"]).suffix for r in rows.values()}
    assert suffixes == {".txt", ".aedat4", ".raw"}, suffixes
    for (sensor, scene), r in rows.items():
        where = f"{sensor}/{scene}"
        assert r["event_truth_vs_exact"]["detection_area"] == 1.0, (where, r)
        d, s2 = r["default"], r["default_support2"]
        assert d["windows"] == 6 and d["windows_with_objects"] == 6, (where, d)
        assert s2["found"] >= 0.9 and s2["false_alarm_rate"] <= 0.05, (where, s2)
        assert r["dissertation"]["found"] == 0.0, (where, r["dissertation"])
        assert d["found"] >= 0.9 and d["false_alarm_rate"] <= 0.05, (where, d)
        noisy = [n for n in r["notes"] if "background activity" in n]
        if scene == "walk":
            assert noisy == [], (where, noisy)
        else:
            # 3 Hz per pixel: beyond what the default's k = 1 holds (about 2 Hz); the run
            # estimates it and takes k = 2, without which the larger frames (more places for
            # noise to pile up) have false alarms
            assert any("support filter k = 2" in n for n in noisy), (where, r["notes"])
            if sensor in ("gen3", "gen4"):
                assert r["default_k1"]["false_alarm_rate"] > 0.05, (where, r["default_k1"])


def _one(tmp_path, sensor: str, scene: str, duration: str) -> dict:
    """The script's row for one sensor and scene."""
    out = tmp_path / f"{sensor}_{scene}.json"
    argv = [sys.executable, str(SCRIPT), "--sensor", sensor, "--scene", scene, "--duration",
            duration, "--out", str(tmp_path / "files"), "--json", str(out)]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    (r,) = json.loads(out.read_text())
    return r


def test_sensor_matrix_lit_room(tmp_path):
    # a DAVIS240 in a room lit at 120 Hz (a sine: a sixth of the frame flickering, each pixel
    # at its own phase, a period missed in ten): the event filter takes the light before the
    # pipeline and the truth, so the walker is found with no false alarm; without it the lit
    # patches are obstacles in every window
    r = _one(tmp_path, "davis240", "walk_lit", "0.3")
    assert r["event_truth_vs_exact"]["detection_area"] == 1.0, r
    assert r["default"]["found"] >= 0.9 and r["default"]["false_alarm_rate"] <= 0.05, r
    assert r["default_no_flicker_filter"]["false_alarm_rate"] >= 0.5, r


def test_sensor_matrix_uncalibrated_gyro(tmp_path):
    # a still DAVIS346 whose gyro reads 2 deg/s at rest: with the raw reading the default's
    # gate closes and finds nothing; the still-second bias estimate (the default) restores it
    r = _one(tmp_path, "davis346", "walk_bias", "0.3")
    assert r["default"]["found"] >= 0.9 and r["default"]["false_alarm_rate"] <= 0.05, r
    assert r["default_raw_gyro"]["found"] == 0.0, r["default_raw_gyro"]
    assert any("gyro bias (" in n and "subtracted" in n for n in r["notes"]), r["notes"]


def test_sensor_matrix_far_person_binned(tmp_path):
    # a person at 12 m on a quiet DAVIS240 (10 x 34 px, 1 px of motion per window): binning
    # 1 leaves a 1-2 px outline that the default's 8-of-16 erosion keeps in parts (the
    # `still` profile's full erosion removes it); the quiet small frame is binned 2 x 2
    # (--binning-auto, a note says so) and the person is found whole
    r = _one(tmp_path, "davis240", "far", "0.5")
    d, b1 = r["default"], r["default_bin1"]
    assert d["binning"] == 2 and b1["binning"] == 1, (d, b1)
    assert d["found"] >= 0.9 and d["false_alarm_rate"] <= 0.05, d
    assert d["precision"] >= 0.9 and d["recall"] >= 0.9, d
    assert b1["found"] >= 0.9 and b1["precision"] < d["precision"], b1
    assert any("binning 2 x 2" in n for n in r["notes"]), r["notes"]
