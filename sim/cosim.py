"""``evcollide cosim``: the golden model and the simulated RTL side by side on one recording.

Usage::

    evcollide cosim RECORDING [detect's input and algorithm options] [--activity-us US]
                    [--polarity P] [--clock-mhz 100] [--overflow stall|drop]
                    [--geometry sim|board] [--no-pace] [--json OUT]
    evcollide cosim --preset NAME [--seed N] [--duration S] [...]

The recording is cut into windows as ``detect`` does (same readers, camera, angular velocity
and coefficients: :func:`evcollide.host.coeffs.window_coeffs`, the ``golden`` engine's
configuration), and the host-side filters of ``detect`` (``--activity-us``, ``--polarity``:
:class:`evcollide.host.filters.EventFilter`) are applied to each window's events as
``detect`` applies them, before both the golden model and the RTL (``--adaptive-window`` is
rejected: the hardware cuts fixed windows). ``--geometry``: the simulated banks' block
structure (:mod:`evcollide.sim.verilog`; ``sim`` by default, ``board`` for the exact text of
``evcollide verilog``). Each window goes through :class:`~evcollide.golden.model.GoldenPipeline` and
through the RTL on the fast harness (:class:`~evcollide.sim.session.RtlSession`), in three
runs, each one continuous simulation of the whole recording from reset (a tick at each
window's end closes it, as a decoder's time word would; the first item is offered ``offset``
= the RTL's bank clearing after reset plus 64 clocks):

* **paced**: every event offered at the recording's own pace at ``--clock-mhz`` (an event at
  ``t`` from clock ``offset + (t - t_origin) * f``). Reported: input stall clocks (clocks an
  event was offered and not taken), dropped events (the ``OVERFLOW`` words: with
  ``--overflow stall``, the default, the input has backpressure and never drops, and zero stall
  clocks proves that the sensor variant ``--overflow drop`` with its 16-entry FIFO would drop
  nothing; ``--overflow drop`` simulates that variant itself), and per window the clocks from
  its close (the tick's transfer) to its last output word, against ``W*H + 4*W + 100``;
* **windows**: each window's items back to back, offered once the previous window's last
  word has left. Its events meet no close or bank swap, so the clocks from its first to its
  last event transfer, over its events, are the event path's cycles per event
  (``burst_cycles_per_event``: summed over the windows);
* **burst**: every item back to back, all queued at once, windows pipelined as in hardware
  under overload: ``pipelined_cycles_per_event`` (first to last event transfer, over the
  events) includes the closes and the waits of a close for the previous window's scan
  (``STALLS``; the events behind a waiting close wait too, once the 16-entry input FIFO and the
  warp pipeline are full).

Per window and run, ``identical`` means: the count and time-sum images, the score mask, the
mask, every golden status field and the detections (the host's clustering of each mask) are
equal. The exit status is 1 when any window differs in any run, else 0 (2 on bad input, as
every command).

``--json OUT`` writes ``{"windows": [{"index", "identical", "cycles", "events", ...}],
"identical", "clock_mhz", "stall_cycles", "dropped", "burst_cycles_per_event", "geometry",
"event_filter", "filtered_out", ...}``; a
window's ``cycles`` are the ``windows`` run's clocks from the first offer of its items to the
transfer of its closing tick (its events, the close, and any coefficient wait).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from evcollide.host.errors import InputError, write_json

__all__ = ["configure_parser", "run_cosim", "WindowCompare", "compare_window", "CosimResult",
           "cosim_windows", "PACE_OFFSET_EXTRA"]

#: Clocks after the RTL's bank clearing before the first paced event is due.
PACE_OFFSET_EXTRA = 64


def configure_parser(p: argparse.ArgumentParser) -> None:
    """Options of ``cosim``: detect's input and algorithm options plus the timing ones."""
    from evcollide.host.cli import _add_algorithm_options, _add_input_options
    p.add_argument("recording", nargs="?", default=None, help="the recording (or --preset)")
    p.add_argument("--preset", default=None, help="a synthetic scene preset instead")
    p.add_argument("--seed", type=int, default=0, help="preset seed (0)")
    p.add_argument("--duration", type=float, default=0.2, help="preset seconds (0.2)")
    _add_input_options(p)
    _add_algorithm_options(p)
    from evcollide.host.evaluate import add_future_options
    add_future_options(p)
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--clock-mhz", type=float, default=100.0,
                   help="RTL clock of the paced run (100 MHz)")
    p.add_argument("--overflow", default="stall",
                   help="input of the paced run: stall (backpressure, default) or drop "
                        "(always ready, 16-entry FIFO, drops counted)")
    p.add_argument("--geometry", default="sim",
                   help="bank blocks of the simulated RTL: sim (one memory per bank, default) "
                        "or board (the board's EBR blocks, the exact `evcollide verilog` text)")
    p.add_argument("--no-pace", action="store_true", help="skip the paced run")
    p.add_argument("--json", default=None, help="write the comparison and timing as JSON")
    p.add_argument("--quiet", action="store_true", help="no per-window lines")


# ----------------------------------------------------------------------------- comparison

@dataclass
class WindowCompare:
    """One window of one RTL run against the golden model: ``identical`` and the names of the
    fields that differ (``count``, ``time_sum``, ``score_mask``, ``mask``, ``status.<field>``,
    ``detections``) with a short description each."""

    index: int
    identical: bool
    differences: dict = field(default_factory=dict)


def _image_diff(a: np.ndarray, b: np.ndarray) -> str | None:
    if a.shape != b.shape:
        return f"shape {a.shape} vs golden {b.shape}"
    bad = np.flatnonzero(a.ravel().astype(np.int64) != b.ravel().astype(np.int64))
    if bad.size == 0:
        return None
    i = int(bad[0])
    r, c = divmod(i, a.shape[1])
    return (f"{bad.size} pixels differ, first (row {r}, col {c}): rtl {int(a.ravel()[i])}, "
            f"golden {int(b.ravel()[i])}")


def compare_window(rtl, gold, rtl_dets=None, gold_dets=None) -> WindowCompare:
    """Compare an :class:`~evcollide.sim.session.RtlWindow` with a
    :class:`~evcollide.golden.model.GoldenWindow` (and their detections, if given)."""
    diffs = {}
    if rtl.index != gold.index:
        diffs["index"] = f"rtl {rtl.index}, golden {gold.index}"
    for name in ("count", "time_sum", "score_mask", "mask"):
        d = _image_diff(getattr(rtl, name), getattr(gold, name))
        if d:
            diffs[name] = d
    for f in gold.status.__dataclass_fields__:
        g = getattr(gold.status, f)
        r = rtl.status.get(f, rtl.index if f == "window" else None)
        if r != g:
            diffs[f"status.{f}"] = f"rtl {r}, golden {g}"
    if rtl_dets is not None and gold_dets is not None and rtl_dets != gold_dets:
        diffs["detections"] = f"rtl {len(rtl_dets)}, golden {len(gold_dets)}"
    return WindowCompare(gold.index, not diffs, diffs)


@dataclass
class CosimResult:
    """Everything one cosim run measured (see the module docstring); :meth:`doc` is the JSON.

    ``runs`` maps a run name (``burst``, ``windows``, ``paced``) to its RtlWindow list and
    ``cmps`` to its WindowCompare list; ``starts`` holds, for the ``windows`` run, the clock at
    which each window's items were first offered."""

    config: object
    clock_mhz: float
    windows: list
    runs: dict
    cmps: dict
    starts: list
    pace_offset: int
    stall_cycles: dict
    overflow: str
    sim_cycles: int
    sim_cpu_seconds: float
    sim_wall_seconds: float

    @property
    def identical(self) -> bool:
        return all(c.identical for cmps in self.cmps.values() for c in cmps)

    def doc(self) -> dict:
        cfg = self.config
        W, H = cfg.acc_width, cfg.acc_height
        bound = W * H + 4 * W + 100
        win, burst, paced = self.runs["windows"], self.runs["burst"], self.runs.get("paced")
        n_ev = sum(w.events for w in win)
        spans = [(w.last_cycle - w.first_cycle + 1, w.events) for w in win if w.events]
        firsts = [w.first_cycle for w in burst if w.first_cycle is not None]
        lasts = [w.last_cycle for w in burst if w.last_cycle is not None]
        rows = []
        for k, w in enumerate(win):
            row = {"index": w.index,
                   "identical": all(c[k].identical for c in self.cmps.values()),
                   "cycles": int(w.close_cycle - self.starts[k] + 1), "events": int(w.events),
                   "burst_event_cycles": int(w.last_cycle - w.first_cycle + 1)
                   if w.events else 0,
                   "pipelined_close_stalls": int(burst[k].status["stalls"]),
                   "mask_pixels": int(w.status["mask_pixels"])}
            for name, cmps in self.cmps.items():
                if cmps[k].differences:
                    row[f"{name}_differences"] = cmps[k].differences
            if paced is not None:
                p = paced[k]
                row.update({"paced_close_to_mask_cycles": int(p.done_cycle - p.close_cycle),
                            "paced_stall_cycles": int(p.stall_cycles),
                            "paced_dropped": int(p.status["overflow"])})
            rows.append(row)
        out = {
            "frame": [W, H], "pixels": W * H, "windows": rows, "identical": self.identical,
            "runs": {name: all(c.identical for c in cmps) for name, cmps in self.cmps.items()},
            "clock_mhz": self.clock_mhz,
            "stall_cycles": None if paced is None else int(self.stall_cycles["paced"]),
            "dropped": None if paced is None else
            int(sum(p.status["overflow"] for p in paced)),
            "paced_overflow_mode": self.overflow,
            "burst_cycles_per_event": sum(c for c, _ in spans) / n_ev if n_ev else None,
            "burst_events": int(n_ev),
            "burst_max_window_events": int(max((e for _, e in spans), default=0)),
            "burst_max_window_cycles_per_event": max((c / e for c, e in spans), default=None),
            "pipelined_cycles_per_event": (max(lasts) - min(firsts) + 1) / n_ev
            if n_ev else None,
            "pipelined_close_stall_cycles": int(sum(w.status["stalls"] for w in burst)),
            "close_to_mask_bound_cycles": int(bound),
            "pace_offset_cycles": int(self.pace_offset),
            "sim_cycles": int(self.sim_cycles),
            "sim_cpu_seconds": round(self.sim_cpu_seconds, 3),
            "sim_wall_seconds": round(self.sim_wall_seconds, 3),
            "sim_cycles_per_cpu_second": round(self.sim_cycles / self.sim_cpu_seconds)
            if self.sim_cpu_seconds else None,
        }
        if paced is not None:
            lat = [p.done_cycle - p.close_cycle for p in paced]
            out["paced_close_to_mask_max_cycles"] = int(max(lat)) if lat else 0
            out["paced_close_to_mask_within_bound"] = bool(all(v <= bound for v in lat))
        return out


def _due(t_us, t0: int, f_mhz: float, offset: int) -> np.ndarray:
    return offset + np.floor((np.asarray(t_us, np.int64) - t0) * float(f_mhz)).astype(np.int64)


def cosim_windows(config, windows, coeffs, *, clock_mhz: float = 100.0, pace: bool = True,
                  overflow: str = "stall", geometry: str = "sim", golden=None,
                  log=None) -> CosimResult:
    """Run ``windows`` (``host.windows.Window`` list, in order from 0, with their
    ``WindowCoeffs`` in ``coeffs``) through the golden model and the RTL; ``golden``:
    precomputed GoldenWindows; ``geometry``: the simulated banks' block structure
    (:data:`evcollide.sim.verilog.GEOMETRIES`). Three RTL runs, each one continuous simulation
    from reset:

    * ``burst``: every item back to back, all queued at once (windows pipelined: window k+1
      accumulates while window k is scanned; a close that finds the other bank still being
      scanned waits, and the events behind it);
    * ``windows``: each window's items back to back, offered once the previous window's
      last word has left: its events meet no close or bank swap, so first-to-last event
      transfer over the events is the event path's cycles per event;
    * ``paced`` (with ``pace``): at the recording's own pace at ``clock_mhz``, in the
      ``overflow`` input mode.
    """
    from evcollide.golden.model import GoldenPipeline

    from .fastsim import build_fastsim
    from .session import RtlSession
    if golden is None:
        gp = GoldenPipeline(config)
        golden = [gp.process_window(w.events, w.index, w.t_start_us, c)
                  for w, c in zip(windows, coeffs)]
    offset = config.pixels + PACE_OFFSET_EXTRA
    W = config.window_us
    t0 = windows[0].t_start_us
    n_all = sum(len(w.events) for w in windows)
    dur = windows[-1].t_start_us + W - t0
    slack = len(windows) * (4 * config.pixels + 10_000) + 1_000_000
    runs, stalls, starts = {}, {}, []
    totals = [0, 0.0, 0.0]

    def account(s):
        totals[0] += s.sim.run_cycles
        totals[1] += s.sim.cpu_seconds
        totals[2] += s.sim.sim_seconds

    build = build_fastsim(config, geometry=geometry, log=log)
    with RtlSession(config, build=build) as s:
        for w, c in zip(windows, coeffs):
            s.feed(w.index, w.t_start_us, w.events, c,
                   due=np.full(w.events.shape[0], offset, np.int64), tick_due=offset)
        runs["burst"] = s.collect(max_cycles=offset + n_all + slack)
        stalls["burst"] = s.stall_cycles
        account(s)
    with RtlSession(config, build=build) as s:
        out = []
        for w, c in zip(windows, coeffs):
            start = offset if s.last is None else s.last.cycle
            starts.append(start)
            s.feed(w.index, w.t_start_us, w.events, c,
                   due=np.full(w.events.shape[0], start, np.int64), tick_due=start)
            out += s.collect(max_cycles=offset + len(w.events) + 4 * config.pixels + 10_000)
        runs["windows"] = out
        stalls["windows"] = s.stall_cycles
        account(s)
    if pace:
        pb = build if overflow == "stall" else build_fastsim(config, overflow=overflow,
                                                             geometry=geometry, log=log)
        with RtlSession(config, build=pb) as s:
            for w, c in zip(windows, coeffs):
                s.feed(w.index, w.t_start_us, w.events, c,
                       due=_due(w.events["t"], t0, clock_mhz, offset),
                       tick_due=int(_due([w.t_start_us + W], t0, clock_mhz, offset)[0]))
            runs["paced"] = s.collect(max_cycles=offset + int(dur * clock_mhz) + slack)
            stalls["paced"] = s.stall_cycles
            account(s)
    cmps = {name: [compare_window(r, g) for r, g in zip(run, golden)]
            for name, run in runs.items()}
    return CosimResult(config, clock_mhz, windows, runs, cmps, starts, offset, stalls,
                       overflow, totals[0], totals[1], totals[2])


# ----------------------------------------------------------------------------- command

def _recording(args):
    from evcollide.host.cli import _open
    if args.preset is not None:
        if args.recording is not None:
            raise InputError.option("--preset", "give a recording or --preset, not both")
        from evcollide.host.scenarios import make_scene
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise InputError.option("--duration", f"must be a positive number of seconds, "
                                    f"not {args.duration}")
        return make_scene(args.preset, seed=args.seed, duration_s=args.duration)
    if args.recording is None:
        raise InputError("cosim needs a recording (or --preset NAME)")
    return _open(args)


def run_cosim(args) -> int:
    """The ``cosim`` command (see the module docstring); returns the exit status."""
    from evcollide.golden.config import PipelineConfig
    from evcollide.golden.model import GoldenPipeline
    from evcollide.host.cli import _camera, _omega_source, _params, resolve_warp
    from evcollide.host.cluster import cluster_mask
    from evcollide.host.coeffs import window_coeffs
    from evcollide.host.evaluate import future_config
    from evcollide.host.pipeline import frame_checked
    from evcollide.host.windows import Window, WindowStats, iter_windows

    from .verilog import GEOMETRIES

    from .toolchain import ToolchainError

    params = _params(args)
    if args.warp is not None and args.warp not in ("pinhole", "none"):
        raise InputError.option("--warp", f"{args.warp} has no hardware form; cosim takes "
                                "pinhole or none")
    if not (math.isfinite(args.clock_mhz) and args.clock_mhz > 0):
        raise InputError.option("--clock-mhz", f"must be a positive number, not "
                                f"{args.clock_mhz}")
    if args.overflow not in ("stall", "drop"):
        raise InputError.option("--overflow", f"must be stall or drop, not {args.overflow!r}")
    if args.max_windows is not None and args.max_windows < 1:
        raise InputError.option("--max-windows", f"must be >= 1, not {args.max_windows}")
    if args.geometry not in GEOMETRIES:
        raise InputError.option("--geometry", f"must be one of {', '.join(GEOMETRIES)}, not "
                                f"{args.geometry!r}")
    if args.adaptive_window is not None:
        raise InputError.option("--adaptive-window", "needs --engine float (the hardware cuts "
                                "fixed windows); cosim takes the filters only")
    rec = _recording(args)
    cam = _camera(args, rec)
    filt = future_config(args, cam, params)["event_filter"]
    omega = _omega_source(args, rec, cam, params)
    args.warp, note = resolve_warp(args, cam, omega.available)
    if note:
        print(f"note: {note}", file=sys.stderr)
    if args.warp == "pinhole":
        if not omega.available:
            raise InputError.option("--warp", "pinhole needs the angular velocity: give --imu "
                                    "FILE, a recording with IMU, --gyro wx,wy,wz, or --warp "
                                    "none")
        if not cam.has_intrinsics:
            raise InputError.option("--warp", "pinhole needs the camera intrinsics: give "
                                    "--calib FILE or --intrinsics fx,fy,cx,cy, or --warp none")
    try:
        config = PipelineConfig.from_params(params, cam)
    except ValueError as e:
        raise InputError(f"cosim: {e}") from None
    stats = WindowStats()
    src = frame_checked(rec.chunks(), cam.width, cam.height, rec.where)
    windows, coeffs, filtered = [], [], []
    from evcollide.host.adaptive import iter_profile_windows, profile_quantum_us
    wins = iter_windows(src, profile_quantum_us(params) if params.has_modes else
                        params.window_us, source=str(rec.path), origin_kind=rec.origin_kind,
                        where=rec.where, stats=stats)
    # ego-motion modes: each window in its mode (its length, threshold and rank), as detect
    moded = iter_profile_windows(wins, params, omega.camera_omega) if params.has_modes \
        else ((w, None) for w in wins)
    for n, (win, moving) in enumerate(moded):
        if args.max_windows is not None and n >= args.max_windows:
            break
        removed = 0
        if filt is not None:  # as detect does: windows cut from the raw stream, then filtered
            kept = filt(win.events)
            removed = int(win.events.shape[0]) - int(kept.shape[0])
            win = Window(win.index, win.t_start_us, win.t_end_us, kept)
        filtered.append(removed)
        windows.append(win)
        coeffs.append(window_coeffs(config, params if moving is None else
                                    params.for_mode(moving), cam,
                                    omega.camera_omega(win.t_start_us, win.t_end_us),
                                    args.warp))
    if not windows:
        raise InputError(f"{rec.path}: no events")
    quiet = args.quiet
    log = None if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    t = time.perf_counter()
    gp = GoldenPipeline(config)
    golden = [gp.process_window(w.events, w.index, w.t_start_us, c)
              for w, c in zip(windows, coeffs)]
    t_gold = time.perf_counter() - t
    try:
        res = cosim_windows(config, windows, coeffs, clock_mhz=args.clock_mhz,
                            pace=not args.no_pace, overflow=args.overflow,
                            geometry=args.geometry, golden=golden, log=log)
    except ToolchainError as e:
        raise InputError(f"cosim: {e}".splitlines()[0]) from None
    except ValueError as e:  # the session's checks of what it is fed
        raise InputError(f"cosim: {e}") from None
    # Detections of each mask, as detect clusters them.
    def dets(mask):
        return cluster_mask(mask, eps=params.eps, min_samples=params.min_samples,
                            min_extent=params.min_extent, method=args.cluster,
                            scale=params.binning)
    n_dets = 0
    for k, g in enumerate(golden):
        gd = dets(g.mask)
        n_dets += len(gd)
        for name, run in res.runs.items():
            rd = dets(run[k].mask)
            if rd != gd:
                cmp = res.cmps[name][k]
                cmp.differences["detections"] = f"rtl {len(rd)}, golden {len(gd)}"
                cmp.identical = False
    doc = res.doc()
    doc["recording"] = str(rec.path)
    doc["warp"] = args.warp
    doc["omega_source"] = omega.kind
    doc["detections"] = int(n_dets)
    doc["golden_seconds"] = round(t_gold, 3)
    doc["geometry"] = args.geometry
    doc["event_filter"] = filt.describe() if filt is not None else "none"
    doc["filtered_out"] = int(sum(filtered))
    for row, f in zip(doc["windows"], filtered):
        row["filtered_out"] = f
    if not quiet:
        for row in doc["windows"]:
            pace = ""
            if "paced_close_to_mask_cycles" in row:
                pace = (f" | paced: close->mask {row['paced_close_to_mask_cycles']:7d}, "
                        f"stall {row['paced_stall_cycles']}, dropped {row['paced_dropped']}")
            diffs = {f"{run}: {k}": v for run in ("burst", "windows", "paced")
                     for k, v in row.get(f"{run}_differences", {}).items()}
            diff = "" if row["identical"] else "  DIFFERS: " + "; ".join(
                f"{k} {v}" for k, v in diffs.items())
            print(f"window {row['index']:4d} {row['events']:7d} ev "
                  f"{'identical' if row['identical'] else 'DIFFERENT'} | burst "
                  f"{row['burst_event_cycles']:7d} clocks for the events{pace}{diff}")
    _summary(doc)
    if args.json:
        write_json(args.json, doc)
    return 0 if doc["identical"] else 1


def _summary(doc: dict) -> None:
    n = len(doc["windows"])
    same = sum(r["identical"] for r in doc["windows"])
    bpe = doc["burst_cycles_per_event"]
    print(f"cosim: {n} windows, {same} identical ({'all' if same == n else 'NOT all'}), "
          f"{doc['burst_events']} events, {doc['detections']} detections, "
          f"{doc['geometry']} bank geometry")
    if doc["event_filter"] != "none":
        print(f"  host filters ({doc['event_filter']}): {doc['filtered_out']} events removed "
              f"before the golden model and the RTL")
    if bpe is not None:
        print(f"  back to back: {bpe:.4f} clocks per event inside windows (largest window "
              f"{doc['burst_max_window_events']} events, worst window "
              f"{doc['burst_max_window_cycles_per_event']:.4f}); windows pipelined: "
              f"{doc['pipelined_cycles_per_event']:.4f} per event, closes and bank-swap waits "
              f"({doc['pipelined_close_stall_cycles']} clocks) included")
    if doc["stall_cycles"] is not None:
        print(f"  own pace at {doc['clock_mhz']:g} MHz ({doc['paced_overflow_mode']} input): "
              f"{doc['stall_cycles']} input stall clocks, {doc['dropped']} dropped; "
              f"close to mask at most {doc['paced_close_to_mask_max_cycles']} clocks "
              f"(bound W*H + 4W + 100 = {doc['close_to_mask_bound_cycles']})")
    print(f"  simulated {doc['sim_cycles']:,} clocks in {doc['sim_cpu_seconds']} s CPU "
          f"({doc['sim_wall_seconds']} s wall)")
