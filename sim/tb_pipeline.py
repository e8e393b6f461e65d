"""cocotb tests of the exported EventPipeline Verilog (run by tests/test_cosim_cocotb.py).

The elaboration (frame, binning, morphology, ...) comes from pytest through the environment
(``EVCOLLIDE_TB``: JSON, see :func:`evcollide.sim.cocotb_run.bench_env`); the stimulus is
parametrised here: every test runs with source idles and sink backpressure in
{none, cycle, random} (:data:`~evcollide.sim.tb_stream.PACINGS`).

Bench (:class:`PipelineBench`): drivers on ``i_stream`` and ``i_coeff``, a ready driver on
``o_stream``, a monitor on each of the three; the reference model
(:class:`~evcollide.sim.tb_model.PipelineModel`) is fed from what the input monitors saw
transfer; the output monitor's words are assembled into windows and matched, in order, by the
scoreboard against the model's predictions. Every test ends with the drain (all expected windows
out within a clock budget) and the empty checks (nothing left expected, nothing extra,
drivers idle, no partial window, no output word for a quiet period afterwards).

Tests: random streams (all four score modes at run time), bursts on one pixel and saturation,
empty and out-of-frame windows and invalid coordinates, cells exactly on the time threshold,
timestamps wrapping at ``2**32``, reset in the middle of a window, a synthetic scene
(``host.scenarios.make_scene``) and windows of the real recordings (when pytest passes their
paths).
"""

from __future__ import annotations

import json
import os
import zlib

import cocotb
import numpy as np
from cocotb.clock import Clock

from evcollide.golden.config import PipelineConfig, WindowCoeffs
from evcollide.golden.types import make_events
from evcollide.hdl.codec import coeff_word, event_words, tick_word
from evcollide.hdl.layouts import ScoreMode

from .stimulus import (CoeffPlan, config_camera, pixel_bursts, profile_coeff_sets,
                       random_stream, sparse_stream, spec_config, threshold_ties)
from .tb_model import PipelineModel
from .tb_scoreboard import InOrderScoreboard, MaskWordAssembler, compare_windows
from .tb_stream import PACINGS, ClockPhases, ReadyDriver, StreamDriver, StreamMonitor

__all__ = ["bench_config", "PipelineBench"]


def bench_config() -> tuple[PipelineConfig, dict]:
    """The PipelineConfig and the options pytest passed in ``EVCOLLIDE_TB``."""
    spec = json.loads(os.environ.get("EVCOLLIDE_TB", "{}"))
    cfg = spec_config(spec.get("config", {"width": 16, "height": 12, "window_us": 2000}))
    return cfg, spec


def _seed(*parts) -> int:
    """A seed from the test's name and parameters (stable across processes)."""
    return zlib.crc32("/".join(map(str, parts)).encode()) & 0x7FFFFFFF


class PipelineBench:
    """The top-level bench (see the module docstring). ``idle`` / ``backpressure``: pacings;
    ``score`` / ``count_min``: the run-time inputs (default the config's)."""

    def __init__(self, dut, config: PipelineConfig, idle: str, backpressure: str, seed: int,
                 score: str | None = None, count_min: int | None = None):
        self.dut = dut
        self.score = score or config.score
        self.count_min = int(config.count_min if count_min is None else count_min)
        # The model computes with the run-time choice (the golden model reads the config).
        self.config = config.replace(score=self.score, count_min=self.count_min)
        self.clock = cocotb.start_soon(Clock(dut.clk, 10, unit="ns").start())
        dut.rst.value = 1
        self.counter = ph = ClockPhases(dut.clk, dut.rst)
        has_ready = hasattr(dut, "i_stream__ready")
        ready = dut.i_stream__ready if has_ready else None
        self.events = StreamDriver(ph, dut.i_stream__valid, dut.i_stream__payload, ready,
                                   pacing=idle, seed=seed, name="events")
        self.coeffs = StreamDriver(ph, dut.i_coeff__valid, dut.i_coeff__payload,
                                   dut.i_coeff__ready, pacing=idle, seed=seed + 1,
                                   name="coeffs")
        self.sink = ReadyDriver(ph, dut.o_stream__ready, pacing=backpressure, seed=seed + 2)
        self.in_mon = StreamMonitor(ph, dut.i_stream__valid, dut.i_stream__payload, ready,
                                    name="in")
        self.co_mon = StreamMonitor(ph, dut.i_coeff__valid, dut.i_coeff__payload,
                                    dut.i_coeff__ready, name="coeff")
        self.out_mon = StreamMonitor(ph, dut.o_stream__valid, dut.o_stream__payload,
                                     dut.o_stream__ready, name="out")
        self.model = PipelineModel(self.config)
        self.scoreboard = InOrderScoreboard(compare_windows, name="windows")
        self.assembler = MaskWordAssembler(self.config)
        self.in_mon.callbacks.append(self.model.on_input)
        self.co_mon.callbacks.append(self.model.on_coeff)
        self.model.on_expected.append(self.scoreboard.add_expected)
        self.out_mon.callbacks.append(self.assembler.on_word)
        self.assembler.on_window.append(self.scoreboard.add_actual)
        self.windows_sent = 0
        dut.score.value = ScoreMode.from_name(self.score).value
        dut.count_min.value = self.count_min

    async def reset(self, cycles: int = 4) -> None:
        """Synchronous reset; drivers, model, scoreboard and assembler restart. The RTL then
        clears its banks (``pixels`` clocks of input backpressure)."""
        self.dut.rst.value = 1
        self.events.clear()
        self.coeffs.clear()
        await self.counter.wait(cycles)
        self.dut.rst.value = 0
        self.model.reset()
        self.scoreboard.reset()
        self.assembler.reset()
        self.windows_sent = 0
        await self.counter.wait(1)

    def send(self, events: np.ndarray, coeffs, t0: int | None = None,
             n_windows: int | None = None) -> int:
        """Queue ``events`` (sorted, first event opens window 0 at ``t0``), a closing tick at the
        end of the last window and one coefficient set per window (``coeffs(k)``). Returns
        the number of windows."""
        cfg = self.config
        t0 = int(events["t"][0]) if t0 is None else int(t0)
        # windows to the last event's (or n_windows), each as long as its set says
        sets, t_end, t_last = [], t0, int(events["t"][-1])
        while (t_end <= t_last) if n_windows is None else len(sets) < n_windows:
            c = coeffs(len(sets)) if callable(coeffs) else coeffs
            sets.append(c)
            t_end += cfg.window_of(c)
        n = len(sets)
        self.coeffs.send(coeff_word(cfg, c) for c in sets)
        self.events.send(event_words(cfg, events) + [tick_word(cfg, t_end)])
        self.windows_sent += n
        return n

    async def drain(self, n_windows: int, budget: int, quiet: int | None = None) -> None:
        """Wait until ``n_windows`` windows matched since the bench started (at most ``budget``
        clocks), then a quiet period (default four rows plus 200 clocks) with no output, and
        run the empty checks."""
        start = self.counter.cycle
        while self.scoreboard.matched < n_windows and self.counter.cycle - start < budget:
            if self.scoreboard.errors and len(self.scoreboard.errors) >= 5:
                break
            await self.counter.wait(64)
        quiet = 4 * self.config.acc_width + 200 if quiet is None else quiet
        words = len(self.out_mon.items)
        await self.counter.wait(quiet)
        errs = list(self.assembler.errors)
        if self.scoreboard.matched < n_windows:
            errs.append(f"drain: {self.scoreboard.matched} of {n_windows} windows out after "
                        f"{self.counter.cycle - start} clocks (budget {budget}); "
                        f"{len(self.in_mon.items)} inputs taken, {len(self.events.queue)} "
                        f"queued, coeff_wait = {int(self.dut.coeff_wait.value)}")
        if len(self.out_mon.items) != words:
            errs.append(f"{len(self.out_mon.items) - words} output words after the drain")
        if not self.events.idle or not self.coeffs.idle:
            errs.append(f"drivers not idle: {len(self.events.queue)} items, "
                        f"{len(self.coeffs.queue)} coefficient sets left")
        if self.assembler.partial:
            errs.append(f"a partial window of {len(self.assembler.words)} words is left")
        try:
            self.scoreboard.check(n_windows)
        except AssertionError as e:
            errs.append(str(e))
        if errs:
            raise AssertionError("\n".join(errs))

    def budget(self, n_windows: int, n_items: int) -> int:
        """A generous clock budget: every item and every scan paced at 1/4 speed, plus the
        bank clearing after reset."""
        return 4 * (n_items + n_windows * (self.config.pixels + 200)) + 2 * self.config.pixels \
            + 2000


async def _start(dut, idle, backpressure, name, **kw) -> tuple[PipelineBench, int]:
    cfg, _ = bench_config()
    seed = _seed(name, idle, backpressure)
    tb = PipelineBench(dut, cfg, idle, backpressure, seed, **kw)
    await tb.reset()
    return tb, seed


PACE = {"idle": PACINGS, "backpressure": PACINGS}


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_random(dut, idle, backpressure):
    """Random windows (some empty), random realistic or extreme coefficients, a run-time
    score mode drawn from all four, timestamps that wrap at 2**32 in the middle."""
    cfg, _ = bench_config()
    rng = np.random.default_rng(_seed("random-mode", idle, backpressure))
    score = ("time", "count", "time_and_count", "time_or_count")[int(rng.integers(0, 4))]
    cmin = int(rng.integers(1, 4))
    tb, seed = await _start(dut, idle, backpressure, "random", score=score, count_min=cmin)
    W = cfg.window_us
    t0 = (1 << 32) - 3 * W - 17  # the 32-bit time wraps in window 3
    ev = random_stream(tb.config, 7, seed, t0=t0, max_events=3 * cfg.pixels // 2)
    plan = CoeffPlan(tb.config, seed)
    n = tb.send(ev, plan)
    await tb.drain(n, tb.budget(n, len(ev)))


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_pixel_bursts_and_saturation(dut, idle, backpressure):
    """Repeats on one pixel at every spacing 1..7 (forwarding), counts beyond 2**C - 1."""
    tb, seed = await _start(dut, idle, backpressure, "bursts", score="time_or_count",
                            count_min=3)
    ev = pixel_bursts(tb.config, 3, seed)
    plan = CoeffPlan(tb.config, seed, mix=(1, 0, 0))
    n = tb.send(ev, plan)
    await tb.drain(n, tb.budget(n, len(ev)))
    sat = [w.status["saturated"] for w in tb.assembler.windows]
    assert all(s > 0 for s in sat), f"every window must saturate a pixel, saturated = {sat}"


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_empty_out_of_frame_invalid(dut, idle, backpressure):
    """Runs of empty windows, a window whose late events the largest coefficients warp out of
    the frame, and events with a row outside the frame (counted in events_in and
    out_of_frame, never stored)."""
    cfg, _ = bench_config()
    tb, seed = await _start(dut, idle, backpressure, "empty", score="count", count_min=1)
    ev = sparse_stream(tb.config, seed)
    fa = tb.config.warp.format("a")
    zero = WindowCoeffs(thr_fx=0)
    out = WindowCoeffs(a=fa.raw_max, c=fa.raw_max, thr_fx=0)
    plan = {1: out}
    if (1 << tb.model.lay.y_bits) > cfg.height:  # a row the port can carry but the frame lacks
        W = cfg.window_us
        t = int(ev["t"][0])
        bad = make_events(np.full(5, t + 8 * W + W // 2), np.arange(5) % cfg.width,
                          np.full(5, cfg.height), 0)
        ev = np.concatenate([ev, bad])
        ev = ev[np.argsort(ev["t"], kind="stable")]
    n = tb.send(ev, lambda k: plan.get(k, zero))
    await tb.drain(n, tb.budget(n, len(ev)))
    wins = tb.assembler.windows
    st = wins[1].status
    assert st["events_in"] > 0 and 2 * st["out_of_frame"] >= st["events_in"], \
        f"window 1 must lose most of its events out of the frame: {st}"
    assert all(wins[k].status["events_in"] == 0 for k in range(2, 7)), \
        f"windows 2..6 must be empty: {[w.status['events_in'] for w in wins[2:7]]}"


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_threshold_ties(dut, idle, backpressure):
    """Cells exactly on the time test's threshold (stimulus.threshold_ties): a tie sets
    nothing, one LSB of thr_fx below sets the block, two blocks either side of the mean.
    An off-by-one in a cell's time sum, the totals, the mean or the compare flips a whole
    block here, where random streams rarely put a pixel on the threshold."""
    tb, seed = await _start(dut, idle, backpressure, "ties", score="time")
    ev, thr, expect = threshold_ties(tb.config)
    n = tb.send(ev, lambda k: WindowCoeffs(thr_fx=thr[k]))
    await tb.drain(n, tb.budget(n, len(ev)))
    # The stimulus is what it claims (the scoreboard has compared every window already).
    wins = tb.assembler.windows
    got = {k: len(wins[k].pixels) for k in range(1, 5)}
    assert got[1] == 0 and got[4] == 0, f"tie windows 1 and 4 must set nothing: {got}"
    assert got[2] > 0 and got[3] > 0, f"windows 2 and 3 must set pixels: {got}"
    side_b = min(int(p[1]) for p in wins[3].pixels)
    assert side_b > max(int(p[1]) for p in wins[2].pixels), \
        f"window 3 must set block B only (columns from {side_b})"


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_reset_mid_window(dut, idle, backpressure):
    """Reset while a window is half in: the RTL restarts clean (window 0 at the next first
    event, banks cleared), and a fresh stream afterwards matches the golden model."""
    cfg, _ = bench_config()
    tb, seed = await _start(dut, idle, backpressure, "reset")
    ev = random_stream(tb.config, 4, seed, max_events=cfg.pixels)
    plan = CoeffPlan(tb.config, seed)
    tb.send(ev, plan)
    W = cfg.window_us
    t0 = int(ev["t"][0])
    in_w2 = int(np.searchsorted(ev["t"], t0 + 2 * W + W // 2))  # half of window 2
    while len(tb.in_mon.items) < in_w2 and tb.counter.cycle < tb.budget(4, len(ev)):
        await tb.counter.wait(1)
    before = tb.scoreboard.matched
    await tb.reset(3)
    ev2 = random_stream(tb.config, 3, seed + 7, t0=t0 + 11 * W + 3,
                        max_events=cfg.pixels)
    plan2 = CoeffPlan(tb.config, seed + 7)
    n = tb.send(ev2, plan2)
    await tb.drain(before + n, tb.budget(n, len(ev2)))
    assert tb.assembler.windows[-n].index == 0, "the first window after reset must be 0"
    assert before <= 2, f"{before} windows came out before the reset in window 2"


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_scene(dut, idle, backpressure):
    """A synthetic scene (host.scenarios.make_scene, rotating camera) at the config's frame,
    with the pinhole coefficients of its own IMU. With a ``profile`` in the bench options the
    coefficient sets are the ones that profile's host sends (ego-motion modes: each window's
    length, threshold and erosion rank from the scene's gyro) and the run-time tests are the
    configuration's; without, fixed windows, threshold 0.1 and the count test at run time."""
    from evcollide.golden.params import PROFILES, AlgorithmParams
    from evcollide.host.coeffs import CoeffSource
    from evcollide.host.scenarios import make_scene
    cfg, spec = bench_config()
    profile = spec.get("profile")
    if profile is None:
        # the count test (2 events) at run time: a textured rotating scene then leaves mask
        # pixels after the opening, which the published time test alone does not
        tb, seed = await _start(dut, idle, backpressure, "scene", score="time_or_count",
                                count_min=2)
        params = AlgorithmParams(window_us=cfg.window_us, threshold=0.1)
    else:
        tb, seed = await _start(dut, idle, backpressure, "scene")
        params = PROFILES[profile]
    fp = cfg.warp.coord_frac
    duration_us = int(spec.get("scene_us", int(spec.get("scene_windows", 3)) * cfg.window_us))
    # one scene for every pacing (the pacing must not change what is checked)
    scene = make_scene(spec.get("scene", "dynamic_3"), seed=int(spec.get("scene_seed", 4)),
                       duration_s=duration_us * 1e-6, width=cfg.width,
                       height=cfg.height, fx=0.8 * cfg.width, fy=0.8 * cfg.width,
                       cx=cfg.cx_fx / (1 << fp), cy=cfg.cy_fx / (1 << fp))
    ev = np.concatenate([c.events for c in scene.chunks()])
    ev = ev[(ev["x"] < cfg.width) & (ev["y"] < cfg.height)]
    src = CoeffSource(tb.config, params, scene.camera(), imu=scene.imu())
    t0 = int(ev["t"][0])
    if params.has_modes:
        sets = profile_coeff_sets(tb.config, src, t0, int(ev["t"][-1]))
        n = tb.send(ev, sets.__getitem__)
        assert n == len(sets), (n, len(sets))
        want = spec.get("scene_modes")
        if want is not None:
            got = sorted(set(src.modes.values()))
            assert got == sorted(want), f"the scene's windows are {got}, not {sorted(want)}"
    else:
        n = tb.send(ev, lambda k: src(k, t0 + k * cfg.window_us))
    await tb.drain(n, tb.budget(n, len(ev)))
    pixels = [len(w.pixels) for w in tb.assembler.windows]
    dut._log.info(f"scene: {len(ev)} events, {n} windows "
                  f"({', '.join(src.modes.values()) or 'fixed'}), mask pixels {pixels}")
    if spec.get("scene_pixels", True):
        assert sum(pixels) > 0, "the scene must produce mask pixels"


@cocotb.test()
@cocotb.parametrize(**PACE)
async def test_recordings(dut, idle, backpressure):
    """The first windows of each real recording pytest named (``recordings``: paths), one
    stream without reset: each recording's events shifted in time so that its first event
    opens a window right after the previous recording's windows (the events, their order and
    their window-relative times are the recording's own); warp none, run-time count test, or
    with a ``profile`` in the bench options that profile's sets for a camera at rest (the
    default's still mode: 50 ms windows, every pixel with an event, the rank-8 opening)."""
    from evcollide.host.readers import open_recording
    cfg, spec = bench_config()
    paths = spec.get("recordings", [])
    assert paths, "pytest must pass the recordings for this test (or filter it out)"
    profile = spec.get("profile")
    if profile is None:
        tb, seed = await _start(dut, idle, backpressure, "recordings", score="time_or_count",
                                count_min=2)
        coeffs = WindowCoeffs(thr_fx=0)
    else:
        # the profile's sets for a camera at rest (no IMU): its still mode, warp none
        from evcollide.golden.params import PROFILES
        from evcollide.host.coeffs import CoeffSource
        tb, seed = await _start(dut, idle, backpressure, "recordings")
        params = PROFILES[profile]
        still = CoeffSource(tb.config, params, config_camera(cfg), warp="none")
        coeffs = still(0, 0)
        assert not params.has_modes or still.modes[0] == "still", still.modes
    n_win = int(spec.get("recording_windows", 1))
    W = cfg.window_of(coeffs)
    parts, base = [], 1000
    for path in paths:
        rec = open_recording(path, None)
        ev = np.concatenate([c.events for c in rec.chunks()])
        ev = ev[np.argsort(ev["t"], kind="stable")]
        ev = ev[(ev["x"] < cfg.width) & (ev["y"] < cfg.height)]
        t0 = int(ev["t"][0])
        ev = ev[ev["t"] < t0 + n_win * W].copy()
        ev["t"] += base - t0
        parts.append(ev)
        base += n_win * W
    ev = np.concatenate(parts)
    n = tb.send(ev, coeffs, n_windows=n_win * len(paths))
    await tb.drain(n, tb.budget(n, len(ev)))
    pixels = [len(w.pixels) for w in tb.assembler.windows]
    dut._log.info(f"recordings: {len(ev)} events, {n} windows of {W} us, mask pixels {pixels}")
    assert sum(pixels) > 0, "the recordings must produce mask pixels"
