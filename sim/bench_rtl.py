"""RTL figures for ``evcollide bench`` (:func:`bench_rtl`), all measured on the simulated RTL.

Figures (keys of the returned dict):

* ``rtl_cycles_per_event``: clocks per event of a back-to-back burst inside one window (first
  to last event transfer over the events) on the fast simulation; bursts of ``10**5`` events
  on four pixels (every spacing of repeats, the accumulator's forwarding) and uniform;
  ``rtl_burst_events`` is the burst length.
* ``rtl_close_to_mask_cycles``: clocks from a window's close (its closing tick's transfer) to
  its last output word, window paced so the previous scan has ended; with
  ``rtl_close_to_mask_bound`` = ``W*H + 4*W + 100`` of the frame.
* ``fast_sim_cycles_per_s``: clocks the fast harness simulates per second of CPU time, the
  smallest over the frames of :data:`SPEED_FRAMES` (:func:`fast_sim_speed`: the ``sim`` bank
  geometry that ``cosim`` and ``--engine rtl`` use); ``fast_sim_cycles_per_s_<frame>`` per
  frame, ``fast_sim_cycles_per_wall_s_<frame>`` per second of wall time (protocol and the
  host's decoding included, lowered by other jobs on a shared machine), and
  ``fast_sim_board_cycles_per_s_davis240``: the board geometry (the exact ``evcollide
  verilog`` text) at davis240. ``burst_sim_cycles_per_s``: the speed during the burst
  figures.
* ``cocotb_cycles_per_s``: clocks per wall second of the cocotb bench (drivers, monitors,
  model, scoreboard) on the small top level, one test with random pacing.

``quick`` measures the small configuration of the tests (:data:`SMALL_CLI_OPTIONS`, builds
shared with them); the full run measures davis240 (``PipelineConfig.davis240()``) and the
speed at every frame of :data:`SPEED_FRAMES` (one Verilator build each, 15 to 40 s the first
time, cached after).
"""

from __future__ import annotations

import time

import numpy as np

from evcollide.golden.config import PipelineConfig, WindowCoeffs
from evcollide.golden.types import make_events

__all__ = ["SMALL_CLI_OPTIONS", "SPEED_FRAMES", "small_config", "frame_config", "bench_rtl",
           "burst_figures", "fast_sim_speed", "cocotb_speed"]

#: Frames of the fast-path speed figure: ``name -> (sensor width, height, binning)``, the
#: configuration ``detect`` / ``cosim`` derive for them with the default profile: the three
#: presets, the Prophesee sample's 600 x 476 and a 640 x 480 VGA sensor.
SPEED_FRAMES = {
    "davis240": (240, 180, 1),
    "davis346": (346, 260, 1),
    "hd_bin4": (1280, 720, 4),
    "prophesee_600x476": (600, 476, 1),
    "vga_640x480": (640, 480, 1),
}

#: detect/cosim options of the small configuration the tests and ``bench --quick`` share
#: (32 x 24 sensor, 2 ms windows, the published profile otherwise, a time-or-count score).
SMALL_CLI_OPTIONS = ("--profile", "dissertation", "--window-ms", "2", "--threshold-ms", "0.2",
                     "--morphology", "open", "--score", "time_or_count", "--count-min", "2",
                     "--frame", "32x24", "--intrinsics", "28,28,15.5,11.5")


def small_config() -> tuple[PipelineConfig, object, object]:
    """``(config, params, camera)`` of :data:`SMALL_CLI_OPTIONS`, exactly as the CLI's
    ``detect`` / ``cosim`` derive them."""
    from evcollide.golden.types import Camera
    from evcollide.host.cli import _params, build_parser
    args = build_parser().parse_args(["detect", "unused", *SMALL_CLI_OPTIONS])
    params = _params(args)
    cam = Camera(32, 24).with_intrinsics(28.0, 28.0, 15.5, 11.5)
    return PipelineConfig.from_params(params, cam), params, cam


def frame_config(width: int, height: int, binning: int = 1) -> PipelineConfig:
    """The PipelineConfig ``detect`` / ``cosim`` use for a ``width x height`` sensor with the
    default profile (and ``binning``)."""
    from evcollide.golden.params import profile
    from evcollide.golden.types import Camera
    return PipelineConfig.from_params(profile("default", binning=binning),
                                      Camera(width, height))


def fast_sim_speed(config: PipelineConfig, *, geometry: str = "sim", windows: int = 3,
                   seed: int = 0, log=None) -> dict:
    """Simulation speed of the fast harness on ``config``: ``windows`` windows of
    ``pixels / 2`` uniform events each, offered back to back, each closed by its tick and
    scanned, so the clocks mix the event path, the scans and the morphology as a recording
    does. Returns ``cycles`` (simulated from the first offer), ``cpu_seconds`` (the harness's
    simulation loop), ``wall_seconds`` (the runs seen from Python: protocol and decoding
    included), ``cycles_per_s`` / ``cycles_per_wall_s``, ``build_seconds`` (0 when cached)."""
    from .fastsim import build_fastsim
    from .session import RtlSession
    rng = np.random.default_rng(seed)
    build = build_fastsim(config, geometry=geometry, log=log)
    W = config.window_us
    n = max(1, config.pixels // 2)
    with RtlSession(config, build=build) as s:
        off = config.pixels + 64
        for k in range(windows):
            t = k * W + np.sort(rng.integers(0, W, n))
            t[0] = k * W
            ev = make_events(t, rng.integers(0, config.width, n),
                             rng.integers(0, config.height, n), 0)
            s.feed(k, k * W, ev, WindowCoeffs(), due=np.full(n, off, np.int64),
                   tick_due=off)
        s.collect()
        cyc, cpu, wall = s.sim.run_cycles, s.sim.cpu_seconds, s.sim.sim_seconds
    return {"cycles": int(cyc), "cpu_seconds": cpu, "wall_seconds": wall,
            "cycles_per_s": cyc / cpu, "cycles_per_wall_s": cyc / wall,
            "build_seconds": build.seconds}


def burst_figures(config: PipelineConfig, n_events: int, seed: int = 0) -> dict:
    """Back-to-back bursts of ``n_events`` (four pixels, then uniform over the frame), each
    its own window, and a paced empty-ish window for the close-to-mask clocks."""
    from .session import RtlSession
    rng = np.random.default_rng(seed)
    W = config.window_us
    out = {}
    with RtlSession(config) as s:
        off = config.pixels + 64
        hot_x = rng.integers(0, config.width, 4)
        hot_y = rng.integers(0, config.height, 4)
        pick = rng.integers(0, 4, n_events)
        bursts = {
            "few_pixels": (hot_x[pick], hot_y[pick]),
            "uniform": (rng.integers(0, config.width, n_events),
                        rng.integers(0, config.height, n_events)),
        }
        wins = []
        for k, (x, y) in enumerate(bursts.values()):
            t = k * W + np.sort(rng.integers(0, W, n_events))
            t[0] = k * W
            ev = make_events(t, x, y, 0)
            start = off if s.last is None else s.last.cycle
            s.feed(k, k * W, ev, WindowCoeffs(), due=np.full(n_events, start, np.int64),
                   tick_due=start)
            wins += s.collect()
        for name, w in zip(bursts, wins):
            out[f"rtl_cycles_per_event_{name}"] = (w.last_cycle - w.first_cycle + 1) / w.events
        # Close to mask: a few events, the window closed by its tick long after the scan of
        # the previous window has finished.
        k = len(wins)
        ev = make_events(np.array([k * W, k * W + 1]), np.array([0, 1]), np.array([0, 0]), 0)
        start = s.last.cycle + 10
        s.feed(k, k * W, ev, WindowCoeffs(), due=np.full(2, start, np.int64),
               tick_due=start + 100)
        (w,) = s.collect()
        out["rtl_close_to_mask_cycles"] = int(w.done_cycle - w.close_cycle)
        out["burst_sim_cycles_per_s"] = s.sim.run_cycles / s.sim.cpu_seconds
    out["rtl_cycles_per_event"] = max(out["rtl_cycles_per_event_few_pixels"],
                                      out["rtl_cycles_per_event_uniform"])
    out["rtl_burst_events"] = int(n_events)
    out["rtl_close_to_mask_bound"] = int(config.pixels + 4 * config.acc_width + 100)
    return out


def cocotb_speed() -> float:
    """Clocks per wall second of one cocotb test of the small top level (random pacing)."""
    import re

    from .cocotb_run import COCOTB_CASES, run_cocotb
    export, module, bench, _ = COCOTB_CASES["top_16x12_open"]
    r = run_cocotb("top_16x12_open", export, module, bench=bench,
                   test_filter=r"test_random/idle=random/backpressure=random$")
    text = r.log.read_text()
    m = re.search(r"test_random/idle=random/backpressure=random\s+PASS\s+([\d.]+)\s+([\d.]+)",
                  text)
    if not m:
        raise RuntimeError(f"no timing line for the cocotb test in {r.log}")
    ns, secs = float(m.group(1)), float(m.group(2))
    return ns / 10.0 / secs  # 10 ns clock


def bench_rtl(quick: bool = False, log=None) -> dict:
    """The figures of the module docstring (a dict of numbers and the frame)."""
    cfg = small_config()[0] if quick else PipelineConfig.davis240()
    t = time.perf_counter()
    out = {"rtl_frame": f"{cfg.acc_width}x{cfg.acc_height}"}
    out.update(burst_figures(cfg, 20_000 if quick else 100_000))
    frames = {"small_32x24": cfg} if quick else {
        name: frame_config(*f) for name, f in SPEED_FRAMES.items()}
    speeds = {}
    for name, c in frames.items():
        r = fast_sim_speed(c, log=log)
        speeds[name] = r["cycles_per_s"]
        out[f"fast_sim_cycles_per_s_{name}"] = r["cycles_per_s"]
        out[f"fast_sim_cycles_per_wall_s_{name}"] = r["cycles_per_wall_s"]
    out["fast_sim_cycles_per_s"] = min(speeds.values())
    out["fast_sim_slowest_frame"] = min(speeds, key=speeds.get)
    if not quick:
        r = fast_sim_speed(frame_config(*SPEED_FRAMES["davis240"]), geometry="board", log=log)
        out["fast_sim_board_cycles_per_s_davis240"] = r["cycles_per_s"]
    out["cocotb_cycles_per_s"] = cocotb_speed()
    out["rtl_bench_seconds"] = time.perf_counter() - t
    return out
