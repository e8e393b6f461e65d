"""The command line: bad input gives one line naming the file and line (or the option), exit
status 2 and no traceback; soft problems are processed and counted; outputs hold what was done."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evcollide.host.cli import main

from conftest import shared_file


def write_events(path, rows):
    path.write_text("".join(" ".join(str(v) for v in r) + "\n" for r in rows))
    return path


def steady(n=400, t0=1000, step=100, w=32, h=24, seed=0):
    rng = np.random.default_rng(seed)
    return [(t0 + i * step, int(rng.integers(w)), int(rng.integers(h)), int(rng.integers(2)))
            for i in range(n)]


def run_cli(capsys, *argv):
    argv = [str(a) for a in argv]
    if argv[0] in ("detect", "demo") and not any(a.startswith("--profile") for a in argv):
        # these tests are about input handling with the published 10 ms windows
        argv += ["--profile", "dissertation"]
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def expect_error(capsys, needle, *argv):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert "Traceback" not in err
    assert lines[0].startswith("evcollide: error: "), lines[0]
    assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


@pytest.fixture
def rec(tmp_path):
    return write_events(tmp_path / "ev.csv", steady())


def test_missing_file(capsys, tmp_path):
    expect_error(capsys, f"{tmp_path / 'nope.csv'}: no such file", "detect", tmp_path / "nope.csv",
                 "--warp", "none")


def test_malformed_line_names_file_and_line(capsys, tmp_path):
    rows = [" ".join(map(str, r)) for r in steady(20)]
    rows[11] = "1234 5"
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(rows) + "\n")
    expect_error(capsys, f"{p}:12:", "detect", p, "--warp", "none")


def test_unknown_format(capsys, tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(bytes(range(256)) * 4)
    expect_error(capsys, f"{p}:", "detect", p, "--warp", "none")


@pytest.mark.parametrize("option, value, needle", [
    ("--frame", "240by180", "option --frame"),
    ("--frame", "0x180", "option --frame"),
    ("--window-ms", "-5", "option --window-ms"),
    ("--warp", "affine", "option --warp"),
    ("--profile", "fastest", "option --profile"),
    ("--gyro", "1,2", "option --gyro"),
    ("--intrinsics", "-200,200,120,90", "option --intrinsics"),
    ("--imu-mode", "future", "option --imu-mode"),
    ("--score", "area", "option --score"),
    ("--binning", "3", "option --binning"),
    ("--morphology", "erode", "option --morphology"),
    ("--engine", "gpu", "option --engine"),
    ("--threshold-cap", "1.5", "option --threshold-cap: must be a number in [-1, 1] or none"),
    ("--threshold-cap", "high", "option --threshold-cap: must be a number in [-1, 1] or none"),
    ("--gate-rad-s", "-1", "option --gate-rad-s: must be a positive number or none"),
    ("--warp-reference", "end", "option --warp-reference: must be one of start, centre"),
    ("--moving-floor-z", "4", "option --moving-floor-z: must be a number in [0, 3.0], not 4.0"),
    ("--moving-floor-z", "nan", "option --moving-floor-z: must be a number in [0, 3.0]"),
])
def test_bad_option_values(capsys, rec, option, value, needle):
    warp = [] if option == "--warp" else ["--warp", "none"]
    expect_error(capsys, needle, "detect", rec, *warp, f"{option}={value}")


@pytest.mark.parametrize("option", ["--moving-two-sided", "--no-moving-clip-view",
                                    "--moving-floor-z=1"])
def test_moving_test_options_need_modes(capsys, rec, option):
    name = option.split("=")[0].replace("--no-", "--")
    expect_error(capsys, f"option {name}: needs a profile with ego-motion modes "
                 f"(default), not still", "detect", rec, "--warp", "none", "--profile", "still",
                 option)


def test_unknown_option(capsys, rec):
    expect_error(capsys, "unrecognized arguments: --speed", "detect", rec, "--speed", "3")


def test_pinhole_needs_intrinsics(capsys, rec):
    expect_error(capsys, "pinhole needs the camera intrinsics", "detect", rec,
                 "--gyro", "0,0,1", "--warp", "pinhole")


def test_warp_needs_angular_velocity(capsys, rec):
    expect_error(capsys, "needs the angular velocity", "detect", rec, "--warp", "seed")
    expect_error(capsys, "needs the angular velocity", "detect", rec,
                 "--intrinsics", "30,30,16,12", "--warp", "pinhole")


def test_default_warp_falls_back_with_a_note(capsys, rec, tmp_path):
    """Without --warp a recording lacking intrinsics or a rate runs unwarped, with a note
    saying why (as evaluate does), instead of failing."""
    for extra, why in ((["--gyro", "0,0,1"], "no intrinsics (give --intrinsics or --calib)"),
                       (["--intrinsics", "30,30,16,12"], "no angular velocity (no IMU in the "
                                                         "recording; give --imu FILE")):
        rc, out, err = run_cli(capsys, "detect", rec, *extra, "--json", tmp_path / "d.json")
        assert rc == 0, err
        notes = [ln for ln in err.splitlines() if ln.startswith(f"note: {rec.name}: no ")]
        assert len(notes) == 1 and why in notes[0], err
        assert json.loads((tmp_path / "d.json").read_text())["warp"] == "none"
    rc, out, err = run_cli(capsys, "detect", rec, "--intrinsics", "30,30,16,12", "--gyro",
                           "0,0,0", "--json", tmp_path / "d.json")
    assert rc == 0 and f"note: {rec.name}: no " not in err
    assert json.loads((tmp_path / "d.json").read_text())["warp"] == "pinhole"


def test_imu_gap_longer_than_a_window(capsys, tmp_path, rec):
    imu = tmp_path / "imu.csv"
    t = [0, 1000, 2000, 30000, 31000, 60000]
    imu.write_text("".join(f"{v} 0.1 0.0 0.0\n" for v in t))
    line = expect_error(capsys, f"{imu}:4", "detect", rec, "--imu", imu, "--warp", "seed")
    assert "gap" in line


def test_imu_far_outside_the_recording(capsys, tmp_path, rec):
    imu = tmp_path / "imu.csv"
    imu.write_text("".join(f"{v} 0.1 0.0 0.0\n" for v in range(500000, 600000, 1000)))
    expect_error(capsys, "more than a window outside", "detect", rec, "--imu", imu,
                 "--warp", "seed")


def test_backward_jump_names_line_and_keeps_done_windows(capsys, tmp_path):
    rows = steady(600, t0=0, step=100)          # 60 ms
    rows[500] = (1000, 3, 3, 1)                  # 49 ms back: more than a window
    p = write_events(tmp_path / "jump.csv", rows)
    js = tmp_path / "out.json"
    line = expect_error(capsys, f"{p}:501:", "detect", p, "--warp", "none", "--json", js)
    assert "jumps back" in line
    doc = json.loads(js.read_text())
    assert doc["error"] == line.removeprefix("evcollide: error: ")
    assert [w["index"] for w in doc["windows"]] == [0, 1, 2, 3], doc["windows"]


def test_frame_contradicted_by_the_data(capsys, rec):
    expect_error(capsys, "outside the 16x16 frame", "detect", rec, "--warp", "none",
                 "--frame", "16x16")


def test_slightly_out_of_order_is_sorted_and_counted(capsys, tmp_path):
    rows = steady(300, t0=0, step=100)
    rows[100], rows[101] = rows[101], rows[100]
    rows[200] = (rows[200][0] - 3000,) + rows[200][1:]
    p = write_events(tmp_path / "ooo.csv", rows)
    js = tmp_path / "o.json"
    rc, out, err = run_cli(capsys, "detect", p, "--warp", "none", "--json", js)
    assert rc == 0, err
    doc = json.loads(js.read_text())
    assert doc["summary"]["reordered"] == 2
    assert sum(w["events"] for w in doc["windows"]) == 300


def test_imu_starting_late_is_held_and_counted(capsys, tmp_path, rec):
    imu = tmp_path / "imu.csv"
    # events span 1000..40900 us; IMU from 5000 us: window 0 is held at the first sample
    imu.write_text("".join(f"{v} 0.0 0.0 0.2\n" for v in range(5000, 42000, 1000)))
    js = tmp_path / "o.json"
    rc, out, err = run_cli(capsys, "detect", rec, "--imu", imu, "--warp", "seed", "--json", js)
    assert rc == 0, err
    doc = json.loads(js.read_text())
    assert doc["summary"]["imu_held_windows"] == 1


def test_json_layout(capsys, rec, tmp_path):
    js = tmp_path / "o.json"
    rc, out, err = run_cli(capsys, "detect", rec, "--warp", "none", "--json", js)
    assert rc == 0, err
    doc = json.loads(js.read_text())
    for key in ("recording", "engine", "warp", "window_us", "frame", "windows"):
        assert key in doc, key
    assert doc["frame"] == [24, 32]
    assert doc["window_us"] == 10000
    w = doc["windows"][0]
    for key in ("index", "t_start_us", "t_end_us", "events", "events_in_frame", "detections"):
        assert key in w, key
    assert w["t_start_us"] == 1000 and w["t_end_us"] == 11000


def test_convert_then_detect_gives_identical_json(capsys, tmp_path):
    src = shared_file("dvxplorer_aedat4", "sample.aedat4")
    ev, imu = tmp_path / "event_data.csv", tmp_path / "imu_data.csv"
    rc, out, err = run_cli(capsys, "convert", src, ev, "--imu-out", imu)
    assert rc == 0, err
    common = ["--intrinsics", "300,300,160,120", "--profile", "default", "--quiet"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    rc, _, err = run_cli(capsys, "detect", src, "--json", a, *common)
    assert rc == 0, err
    rc, _, err = run_cli(capsys, "detect", ev, "--imu", imu, "--frame", "320x240", "--json", b,
                         *common)
    assert rc == 0, err
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    for d in (da, db):
        d.pop("recording")
        d["summary"].pop("seconds")
    assert da == db
    assert len(da["windows"]) >= 10


def _dumps(folder):
    return sorted(folder.glob("window_*.npz"))


@pytest.mark.parametrize("src, morphology, windows", [
    (("prophesee_evt2", "evt2_sample.raw"), "open", 5),
    (("dvxplorer_aedat4", "sample.aedat4"), "close_open", 25),
])
def test_dumped_masks_are_cv2_morphology_and_detections_are_sklearns(capsys, tmp_path, src,
                                                                     morphology, windows):
    import cv2
    from sklearn.cluster import DBSCAN

    src = shared_file(*src)
    dump, js = tmp_path / "npz", tmp_path / "o.json"
    rc, _, err = run_cli(capsys, "detect", src, "--warp", "none", "--profile", "dissertation",
                         "--score", "count", "--morphology", morphology, "--max-windows",
                         windows, "--dump", dump, "--json", js, "--quiet")
    assert rc == 0, err
    doc = json.loads(js.read_text())
    files = _dumps(dump)
    assert len(files) == len(doc["windows"]) == windows
    k4 = np.ones((4, 4), np.uint8)
    nonempty = 0
    for f, w in zip(files, doc["windows"]):
        d = np.load(f)
        assert d["count"].shape == d["time_sum"].shape == tuple(doc["frame"])
        m = d["score_mask"].astype(np.uint8)
        if morphology == "close_open":
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k4)
        want = cv2.morphologyEx(m, cv2.MORPH_OPEN, k4).astype(bool)
        assert np.array_equal(d["mask"], want), f"{f.name}: mask is not cv2's {morphology}"
        pts = np.argwhere(d["mask"])
        dets = []
        if pts.shape[0]:
            nonempty += 1
            labels = DBSCAN(eps=50, min_samples=2).fit(pts).labels_
            for lab in range(labels.max() + 1):
                p = pts[labels == lab]
                (r0, c0), (r1, c1) = p.min(axis=0), p.max(axis=0)
                if r1 - r0 > 5 and c1 - c0 > 5:
                    dets.append({"center": [int(r0 + (r1 - r0) // 2), int(c0 + (c1 - c0) // 2)],
                                 "bbox": [int(r0), int(c0), int(r1), int(c1)],
                                 "pixels": int(p.shape[0])})
        assert w["detections"] == dets, f"window {w['index']}: detections differ from sklearn"
    assert nonempty >= windows // 2, "the check needs windows with non-empty masks"


def test_pinhole_warp_raises_count_variance_on_boxes_rotation(capsys, tmp_path):
    folder = shared_file("rpg_ecd_slices", "boxes_rotation")
    est = np.loadtxt(folder / "omega_estimate_event_st_ppp.txt")
    gyro = ",".join(f"{v:.9f}" for v in est[4:7])
    var = {}
    for warp in ("pinhole", "none"):
        dump = tmp_path / warp
        rc, _, err = run_cli(capsys, "detect", folder / "events.txt", "--calib",
                             folder / "calib.txt", "--gyro", gyro, "--frame", "240x180",
                             "--warp", warp, "--dump", dump, "--quiet")
        assert rc == 0, err
        (f,) = _dumps(dump)
        var[warp] = float(np.load(f)["count"].astype(np.float64).var())
    assert var["pinhole"] > 1.5 * var["none"], var


def test_golden_engine_through_the_cli(capsys, tmp_path):
    folder = shared_file("rpg_ecd_slices", "boxes_rotation")
    est = np.loadtxt(folder / "omega_estimate_event_st_ppp.txt")
    gyro = ",".join(f"{v:.9f}" for v in est[4:7])
    out = {}
    for engine in ("float", "golden"):
        dump, js = tmp_path / engine, tmp_path / f"{engine}.json"
        rc, _, err = run_cli(capsys, "detect", folder, "--gyro", gyro, "--frame", "240x180",
                             "--engine", engine, "--morphology", "close_open", "--dump", dump,
                             "--json", js, "--quiet")
        assert rc == 0, err
        doc = json.loads(js.read_text())
        assert doc["engine"] == engine
        out[engine] = (doc, np.load(_dumps(dump)[0]))
    (fd, fz), (gd, gz) = out["float"], out["golden"]
    assert np.issubdtype(gz["count"].dtype, np.integer)
    assert np.issubdtype(gz["time_sum"].dtype, np.integer)
    moved = np.abs(fz["count"] - gz["count"].astype(np.int64)).sum() / 2
    assert moved <= 0.01 * fz["count"].sum(), f"{moved} events land elsewhere"
    inter = np.count_nonzero(fz["mask"] & gz["mask"])
    union = np.count_nonzero(fz["mask"] | gz["mask"])
    assert union and inter / union >= 0.97, (inter, union)


def test_golden_engine_rejects_the_seed_warp(capsys, rec):
    expect_error(capsys, "no hardware form", "detect", rec, "--engine", "golden", "--warp",
                 "seed", "--gyro", "0,0,1")


def test_plot_writes_one_png_per_window(capsys, rec, tmp_path):
    pics = tmp_path / "pics"
    rc, out, err = run_cli(capsys, "detect", rec, "--warp", "none", "--plot", pics)
    assert rc == 0, err
    pngs = sorted(pics.glob("window_*.png"))
    assert [p.name for p in pngs] == [f"window_{i:05d}.png" for i in range(4)]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_demo_runs_and_reports_against_ground_truth(capsys, tmp_path):
    js = tmp_path / "demo.json"
    rc, out, err = run_cli(capsys, "demo", "--plot", tmp_path / "pics", "--json", js)
    assert rc == 0, err
    assert "object-windows found" in out.splitlines()[-1]
    doc = json.loads(js.read_text())
    assert len(doc["windows"]) == len(list((tmp_path / "pics").glob("*.png"))) >= 20
    assert any(w["ground_truth"] for w in doc["windows"])


def test_verilog_command_writes_the_top_level(capsys, tmp_path):
    out = tmp_path / "top.v"
    rc, text, err = run_cli(capsys, "verilog", "--preset", "davis240", "-o", out)
    assert rc == 0, err
    src = out.read_text()
    assert "module evcollide_davis240" in src
    # the default profile's hardware: per-window lengths (the WindowClock's length FIFO)
    assert "len_fifo" in src
    expect_error(capsys, "option --preset", "verilog", "--preset", "vga", "-o", out)


def _imu_file(path, t, gyro):
    path.write_text("".join(f"{int(a)} {g[0]:.9f} {g[1]:.9f} {g[2]:.9f}\n"
                            for a, g in zip(t, gyro)))
    return path


def test_gyro_bias_auto_none_and_given(capsys, tmp_path, rec):
    # a still IMU reading 2 deg/s (0.035 rad/s) with noise: auto takes the median off and says
    # so; none keeps it; numbers subtract those; a bad value or no IMU is one line
    rng = np.random.default_rng(3)
    t = np.arange(0, 200_000, 1000)             # 0.2 s: ten 20 ms blocks
    g = np.array([0.01, 0.035, -0.01]) + rng.normal(0, 0.002, (t.size, 3))
    imu = _imu_file(tmp_path / "imu.csv", t, g)
    docs = {}
    for choice in ("auto", "none", "0.01,0.035,-0.01"):
        js = tmp_path / f"{choice}.json"
        rc, out, err = run_cli(capsys, "detect", rec, "--imu", imu, "--warp", "none",
                               "--gyro-bias", choice, "--json", js)
        assert rc == 0, err
        docs[choice] = json.loads(js.read_text())["summary"]["gyro_bias_rad_s"]
        assert ("gyro bias (" in err) == (choice == "auto"), err
    assert np.allclose(docs["auto"], np.median(g, axis=0), atol=1e-6), docs
    assert docs["none"] is None and docs["0.01,0.035,-0.01"] == [0.01, 0.035, -0.01]
    expect_error(capsys, "option --gyro-bias: expected 3 comma-separated numbers", "detect",
                 rec, "--imu", imu, "--gyro-bias", "x")
    expect_error(capsys, "option --gyro-bias: needs an IMU", "detect", rec, "--warp", "none",
                 "--gyro-bias", "0,0,0")


def test_still_bias_declines_motion_and_turns():
    from evcollide.golden.types import Imu
    from evcollide.host.imu import still_bias
    rng = np.random.default_rng(4)
    t = np.arange(0, 2_000_000, 1000)
    noise = rng.normal(0, 0.003, (t.size, 3))
    still = still_bias(Imu(t, noise + [0.02, -0.01, 0.005]))
    assert np.allclose(still.bias, [0.02, -0.01, 0.005], atol=5e-4), still
    assert "first 1.00 s" in still.reason
    # a rotation that swings (0.1 rad/s amplitude at 2 Hz) in the first second: kept raw
    swing = np.zeros((t.size, 3))
    swing[:, 1] = 0.1 * np.sin(2 * np.pi * 2 * t * 1e-6)
    moving = still_bias(Imu(t, noise + swing))
    assert moving.bias is None and "moves" in moving.reason, moving
    # handled for its first 1.3 s, then set down: the still spans after it give the bias
    t6 = np.arange(0, 6_000_000, 1000)
    noise6 = rng.normal(0, 0.003, (t6.size, 3))
    handled = noise6 + [0.02, -0.01, 0.005]
    handled[t6 < 1_300_000, 1] += 0.1 * np.sin(2 * np.pi * 2 * t6[t6 < 1_300_000] * 1e-6)
    later = still_bias(Imu(t6, handled))
    assert np.allclose(later.bias, [0.02, -0.01, 0.005], atol=5e-4), later
    assert "still 1 s spans of the IMU from 1.5 s" in later.reason, later
    # one span of a slow steady turn (2 deg/s) among the still ones does not set it
    panned = handled.copy()
    panned[(t6 >= 2_000_000) & (t6 < 3_200_000), 2] += 0.035
    assert np.allclose(still_bias(Imu(t6, panned)).bias, [0.02, -0.01, 0.005], atol=1e-3)
    # a steady turn of 0.1 rad/s (5.7 deg/s) is not a bias
    turn = still_bias(Imu(t, noise + [0.0, 0.1, 0.0]))
    assert turn.bias is None and "a turn, not a bias" in turn.reason, turn
    few = still_bias(Imu(t[:10], noise[:10]))
    assert few.bias is None and "too few" in few.reason, few


def test_number_or_none_options_combine():
    # --threshold-cap none used to return early and drop a --gate-rad-s given with it
    import argparse

    from evcollide.host.cli import _add_algorithm_options, _params
    ap = argparse.ArgumentParser()
    _add_algorithm_options(ap)
    p = _params(ap.parse_args(["--threshold-cap", "none", "--gate-rad-s", "0.4",
                               "--flicker-lock", "none"]))
    assert (p.threshold_cap, p.gate_rad_s, p.flicker_lock) == (None, 0.4, None), p
    p = _params(ap.parse_args(["--flicker-lock", "0.9"]))
    assert p.flicker_lock == 0.9 and p.threshold_cap is None
