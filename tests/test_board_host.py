"""``evcollide run`` end to end against the simulated board through a pseudo-terminal.

The recording is an EVT 3.0 RAW file written here; its words drive the simulated BoardCore's
sensor pins while the real host driver (``run_cli``, pyserial on the pty's slave side) talks to
the simulated UART: PING / INFO, CONFIG, coefficients from a constant gyro through
CoeffSource, masks back, clustered in the worker thread. The masks the host dumps must be
exactly the golden model's, and its detections the golden masks' clusters.
"""

import argparse
import json
import threading

import numpy as np
import pytest

from evcollide.golden.model import GoldenPipeline
from evcollide.golden.params import profile
from evcollide.golden.types import Camera
from evcollide.hdl.board.core import BoardCore
from evcollide.hdl.board.simulate import BoardBench, PtyLink, golden_events, sensor_words
from evcollide.hdl.measure import synthetic_events
from evcollide.host.board import BoardSession, LinkFormat, configure_parser, run_cli
from evcollide.host.build import board_config
from evcollide.host.cluster import cluster_mask
from evcollide.host.coeffs import CoeffSource
from evcollide.host.errors import InputError
from evcollide.host.tracks import TrackSplitter


def write_raw(path, words, width, height):
    head = f"% evt 3.0\n% geometry {width}x{height}\n% end\n".encode()
    path.write_bytes(head + np.asarray(words, "<u2").tobytes())


def test_run_against_simulated_board(tmp_path):
    W, H = 16, 12
    gyro = "1.5,-2.0,3.0"
    intr = "14.0,14.0,7.5,5.5"
    opts = ["--window-ms", "2", "--score", "time_or_count", "--count-min", "2",
            "--gyro", gyro, "--intrinsics", intr]
    params = profile("default", window_us=2000, score="time_or_count", count_min=2)
    cam = Camera(W, H).with_intrinsics(14.0, 14.0, 7.5, 5.5)
    cfg = board_config(None, params, cam)
    # an 8 x 8 blob: after the default's support filter and 4x4 chain its cluster's extents
    # exceed min_extent (a 6 x 6 one is exactly 5 and gives no detection)
    ev = synthetic_events(cfg, 3, 40, seed=7, blob=8)
    words = sensor_words(cfg, ev)
    raw = tmp_path / "scene.raw"
    write_raw(raw, words, W, H)

    # golden: the board's events (decoder + clamp) through GoldenPipeline with the same source
    events, _ = golden_events(cfg, words)
    src = CoeffSource(cfg, params, cam, gyro=np.array([1.5, -2.0, 3.0]))
    gold = list(GoldenPipeline(cfg).run(events, src))
    assert sum(int(g.mask.sum()) for g in gold) > 0

    link = PtyLink()
    core = BoardCore(cfg, divisor=2, word_fifo_depth=2048)
    bench = BoardBench(core, link, words, gate=lambda: bench.bytes_to_board > 0)
    ap = argparse.ArgumentParser()
    configure_parser(ap)
    out = tmp_path / "run.json"
    args = ap.parse_args(["--port", link.slave_path, str(raw), *opts, "--max-windows",
                          str(len(gold)), "--json", str(out), "--dump", str(tmp_path / "m"),
                          "--idle-timeout", "120", "--start-timeout", "120"])
    result = {}

    def host():
        try:
            result["rc"] = run_cli(args)
        except BaseException as e:  # reported below
            result["error"] = e

    th = threading.Thread(target=host, daemon=True)
    th.start()
    try:
        bench.run(lambda b: not th.is_alive(), max_cycles=150_000, name="board_pty")
    finally:
        th.join(30)
        link.close()
    if "error" in result:
        raise result["error"]
    assert result["rc"] == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["fingerprint"] == f"{LinkFormat(cfg).fingerprint:08x}"
    assert [w["index"] for w in doc["windows"]] == [g.index for g in gold]
    s = doc["summary"]
    assert s["link_errors"] == 0 and s["framing_errors"] == 0
    assert s["board"]["words_lost"] == 0 and s["board"]["rx_errors"] == 0
    assert s["t_origin_us"] == int(ev["t"][0])
    assert params.track_split   # the default profile's tracks, as detect runs them
    tracks = TrackSplitter.for_params(params)
    for g, w in zip(gold, doc["windows"]):
        got = np.load(tmp_path / "m" / f"window_{g.index:05d}.npz")["mask"]
        assert np.array_equal(got, g.mask), \
            f"window {g.index}: {int(got.sum())} mask pixels, golden {int(g.mask.sum())}"
        assert w["events"] == g.status.events_in and not w["truncated"]
        dets = cluster_mask(g.mask, eps=params.eps, min_samples=params.min_samples,
                            min_extent=params.min_extent)
        t0 = s["t_origin_us"] + g.index * 2000
        dets = tracks.split(g.mask, dets, t0, t0 + 2000)
        want = [{"center": list(d.center), "bbox": list(d.bbox), "pixels": d.pixels}
                for d in dets]
        assert w["detections"] == want, f"window {g.index}: detections differ"
    assert sum(len(w["detections"]) for w in doc["windows"]) > 0


class _SilentPort:
    """A port that never answers (the board is not there)."""

    port = "/dev/null-board"
    in_waiting = 0

    def __init__(self, reply=b""):
        self.reply = bytearray(reply)
        self.written = bytearray()

    def reset_input_buffer(self):
        pass

    def write(self, data):
        self.written += data

    def read(self, n):
        out, self.reply = bytes(self.reply[:n]), self.reply[n:]
        return out


def test_session_errors():
    from evcollide.golden.config import PipelineConfig, WindowCoeffs
    from evcollide.host.board import BoardMsg, encode_message
    cfg = PipelineConfig(width=16, height=12, window_us=2000)
    s = BoardSession(_SilentPort(), cfg, lambda k, t: WindowCoeffs(), hello_timeout=0.2)
    with pytest.raises(InputError, match="/dev/null-board: no answer to PING within 0.2 s"):
        s.run()
    other = encode_message(BoardMsg.INFO, 0x1234, 5)
    s = BoardSession(_SilentPort(other), cfg, lambda k, t: WindowCoeffs())
    with pytest.raises(InputError, match="the board runs configuration 00001234, this host's"):
        s.run()
    fp = LinkFormat(cfg).fingerprint
    s = BoardSession(_SilentPort(encode_message(BoardMsg.INFO, fp, 5)), cfg,
                     lambda k, t: WindowCoeffs(), start_timeout=0.2)
    with pytest.raises(InputError, match="no event reached the pipeline within 0.2 s"):
        s.run()
    s = BoardSession(_SilentPort(encode_message(BoardMsg.INFO, fp | (1 << 32), 5)), cfg,
                     lambda k, t: WindowCoeffs())
    with pytest.raises(InputError, match="already processed events since it was configured"):
        s.run()
    with pytest.raises(ValueError, match="ahead must be in 1..16"):
        BoardSession(_SilentPort(), cfg, None, ahead=17)


@pytest.mark.parametrize("argv, message", [
    (["--port", "/dev/nonexistent-tty", "--frame", "240x180", "--warp", "none"],
     "/dev/nonexistent-tty: cannot open the serial port"),
    (["--port", "/dev/x", "--frame", "240x180", "--warp", "pinhole"],
     "option --warp: pinhole needs the angular velocity: give --imu FILE"),
    (["--port", "/dev/x", "--frame", "240x180", "--warp", "seed"],
     "option --warp: the board implements pinhole, none, not 'seed'"),
    (["--port", "/dev/x"], "option --frame: give the sensor frame (--frame WxH), a --preset"),
    (["--port", "/dev/x", "--preset", "davis240", "--frame", "346x260", "--warp", "none"],
     "option --preset: davis240 is 240x180, the camera 346x260"),
])
def test_run_cli_bad_options(argv, message):
    ap = argparse.ArgumentParser()
    configure_parser(ap)
    with pytest.raises(InputError) as err:
        run_cli(ap.parse_args(argv))
    assert str(err.value).startswith(message), str(err.value)


def test_coefficient_source_picks_each_windows_mode_and_length():
    # the board's host decides each window's mode from the IMU before the window starts and
    # sends its length with its coefficients; the golden model then cuts the same windows
    from evcollide.golden.types import Imu
    params = profile("modes")
    cam = Camera(240, 180).with_intrinsics(200.0, 200.0, 119.5, 89.5)
    cfg = board_config("davis240", params, cam)
    assert (cfg.window_min_us, cfg.window_us) == (20_000, 50_000)
    # still for 60 ms, then a yaw of 1 rad/s
    t = np.arange(0, 200_000, 1000)
    gyro = np.zeros((t.size, 3))
    gyro[t >= 60_000, 1] = 1.0
    src = CoeffSource(cfg, params, cam, imu=Imu(t, gyro))
    starts, lengths, t0 = [], [], 0
    for k in range(5):
        c = src(k, t0)
        starts.append(t0)
        lengths.append(cfg.window_of(c))
        t0 += lengths[-1]
    # window 1 starts at 50 ms (still before it), window 2 at 100 ms (rotating before it)
    assert lengths == [50_000, 50_000, 20_000, 20_000, 20_000], (starts, lengths)
    assert src.modes == {0: "still", 1: "still", 2: "rotating", 3: "rotating", 4: "rotating"}
    from evcollide.host.coeffs import threshold_fx
    # still: b = -1 (every pixel with an event); rotating: the cap 0.15 of the time test
    assert src(0, 0).thr_fx == threshold_fx(cfg, -1.0)
    assert src(2, 100_000).thr_fx == threshold_fx(cfg, 0.15)
