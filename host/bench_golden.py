"""Throughput of the golden model, measured in one run beside the float reference and a
per-event Python loop of the kind the published code uses (``evcollide bench``).

Figures (best of ``repeats`` wall-clock runs on one core, one process):

* ``golden_events_per_s``: the golden model (warp RK3, accumulate, mean, scan, morphology,
  status) on a dense synthetic 10 ms window of 200k events (davis240 frame, 10 rad/s).
* ``float_events_per_s``: the float reference (golden.reference.process_window) on the same.
* ``loop_events_per_s``: a per-event Python loop as in the published ``run.py``: per event a
  3x3 rotation-matrix product with ``[row, col, t]``, Python rounding, a bounds test and the
  accumulation into two images; timed on a subset and expressed per event.
* ``golden_hd_window_ms``: one full 1280 x 720 (unbinned) 10 ms window of 46k events, pixel
  work (scan of 921,600 pixels, threshold, 4x4 opening) included.
* ``golden_window_ms``: the same 46k-event window at every preset (davis240, davis346,
  hd_bin4, hd), and ``golden_dense_window_ms`` with 200k events.
* ``golden_real``: events/s of the golden model on the real recordings in the shared data
  folder when present (RPG DAVIS240C slices, the Prophesee EVT 2.0 sample), with
  ``golden_real_events_per_s`` the aggregate.
* ``golden_vs_loop`` and ``golden_vs_float``: the speed-up ratios (machine independent-ish).
* ``default_profile``: the same for the ``default`` profile's hardware (50 ms windows warped to
  their centre with RK4): ``events_per_s`` on the dense 200k-event window and
  ``window_ms`` per preset for a 50 ms window at the HD rate of DESIGN.md (230k events), which
  keeps up with real time when below 50.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from evcollide.golden.config import PRESETS, PipelineConfig
from evcollide.golden.params import profile
from evcollide.golden.model import GoldenPipeline
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera, make_events
from evcollide.host.coeffs import quantise_coeffs, window_coeffs

__all__ = ["bench_golden", "synthetic_window", "published_loop"]

_OMEGA = np.array([4.0, -8.0, 3.0]) * (10.0 / np.sqrt(89.0))   # |omega| = 10 rad/s


def _camera(width: int, height: int) -> Camera:
    """A nominal pinhole camera for a frame: f = 0.83 * width (about 62 degrees across, the
    DAVIS240C's field of view), principal point at the centre."""
    f = 0.83 * width
    return Camera(width, height, f, f, (width - 1) / 2, (height - 1) / 2)


def synthetic_window(width: int, height: int, n: int, seed: int = 0, t_start: int = 0,
                     window_us: int = 10_000) -> np.ndarray:
    """``n`` events uniform over the frame and the window, sorted by time."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, window_us, n)) + t_start
    return make_events(t, rng.integers(0, width, n), rng.integers(0, height, n),
                       rng.integers(0, 2, n))


def published_loop(events: np.ndarray, omega, width: int, height: int, t0_us: int = 0):
    """The published per-event loop: ``R = Rodrigues(omega)`` once, then per event
    ``[row', col'] = round(R[:2] @ [row, col, t_s])``, in-frame events counted and their
    times summed into two images. Returns ``(count, time_sum)``."""
    import cv2
    r, _ = cv2.Rodrigues(np.asarray(omega, dtype=np.float64).reshape(3, 1))
    count = np.zeros((height, width), dtype=np.int64)
    tsum = np.zeros((height, width), dtype=np.float64)
    for ev in events:                     # deliberately per event: this is what is measured
        t_s = (int(ev["t"]) - t0_us) * 1e-6
        v = r @ np.array([float(ev["y"]), float(ev["x"]), t_s])
        row, col = round(v[0]), round(v[1])
        if 0 <= row < height and 0 <= col < width:
            count[row, col] += 1
            tsum[row, col] += t_s
    return count, tsum


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _window_ms(preset: str, n: int, repeats: int, seed: int,
               params: AlgorithmParams | None = None) -> float:
    w, h, b = PRESETS[preset]
    cam = _camera(w, h)
    params = (params or AlgorithmParams()).replace(binning=b)
    cfg = PipelineConfig.from_params(params, cam)
    gp = GoldenPipeline(cfg)
    ev = synthetic_window(w, h, n, seed, window_us=params.window_us)
    c = window_coeffs(cfg, params, cam, _OMEGA)
    gp.process_window(ev, 0, 0, c)                       # warm-up
    return 1e3 * _best(lambda: gp.process_window(ev, 0, 0, c), repeats)


def _real_recordings(data: Path, limit: int):
    """(name, events, camera) of the shared recordings that are present."""
    out = []
    rpg = data / "rpg_ecd_slices"
    if rpg.is_dir():
        for seq in sorted(p for p in rpg.iterdir() if (p / "events.txt").is_file()):
            a = np.loadtxt(seq / "events.txt")
            t = np.round(a[:, 0] * 1e6).astype(np.int64)
            calib = np.loadtxt(seq / "calib.txt")
            ev = make_events(t, a[:, 1], a[:, 2], a[:, 3])
            out.append((f"rpg/{seq.name}", ev, Camera(240, 180, *calib[:4])))
    raw = data / "prophesee_evt2" / "evt2_sample.raw"
    if raw.is_file():
        from evcollide.host.readers.evt import RawRecording
        rec = RawRecording(raw)
        chunks = []
        for ch in rec.chunks():
            chunks.append(ch.events)
            if sum(c.shape[0] for c in chunks) >= limit:
                break
        ev = np.concatenate(chunks)[:limit]
        ev = ev[np.argsort(ev["t"], kind="stable")]
        w, h = rec.width or 640, rec.height or 480
        out.append(("prophesee/evt2_sample", ev, _camera(w, h)))
    return out


def bench_golden(quick: bool = False, seed: int = 0, data: str | Path | None = None) -> dict:
    """Measure the golden model, the float reference and the published-style loop in one run
    (see the module docstring for the keys). ``quick``: fewer repeats and a smaller loop
    subset. ``data``: the shared recordings folder (default ``EVCOLLIDE_DATA`` or
    ``../shared/data`` beside the repository)."""
    from evcollide.golden.reference import process_window

    repeats = 3 if quick else 7
    out: dict = {}
    # Dense window: 200k events on the DAVIS240 frame at 10 rad/s.
    n_dense = 200_000
    cam = _camera(240, 180)
    params = AlgorithmParams()
    cfg = PipelineConfig.from_params(params, cam)
    gp = GoldenPipeline(cfg)
    ev = synthetic_window(240, 180, n_dense, seed)
    c = window_coeffs(cfg, params, cam, _OMEGA)
    gp.process_window(ev, 0, 0, c)
    t_golden = _best(lambda: gp.process_window(ev, 0, 0, c), repeats)
    out["golden_events_per_s"] = n_dense / t_golden
    process_window(ev, 0, _OMEGA, cam, params)
    t_float = _best(lambda: process_window(ev, 0, _OMEGA, cam, params), max(2, repeats // 2))
    out["float_events_per_s"] = n_dense / t_float
    n_loop = 2_000 if quick else 10_000
    t_loop = _best(lambda: published_loop(ev[:n_loop], 0.01 * _OMEGA, 240, 180), 1)
    out["loop_events_per_s"] = n_loop / t_loop
    out["loop_window_ms_46k"] = 1e3 * t_loop / n_loop * 46_000
    out["golden_vs_float"] = out["golden_events_per_s"] / out["float_events_per_s"]
    out["golden_vs_loop"] = out["golden_events_per_s"] / out["loop_events_per_s"]
    # 10 ms windows at every preset: 46k events (the HD rate of DESIGN.md) and 200k.
    out["golden_window_ms"] = {p: _window_ms(p, 46_000, repeats, seed) for p in PRESETS}
    out["golden_dense_window_ms"] = {p: _window_ms(p, n_dense, max(2, repeats // 2), seed)
                                     for p in PRESETS}
    out["golden_hd_window_ms"] = out["golden_window_ms"]["hd"]
    # The default profile's hardware: windows of up to 50 ms (per-window lengths), RK4.
    dp = profile("default")
    dcfg = PipelineConfig.from_params(dp, cam)
    dgp = GoldenPipeline(dcfg)
    dev = synthetic_window(240, 180, n_dense, seed, window_us=dp.window_us)
    dc = window_coeffs(dcfg, dp, cam, _OMEGA)
    dgp.process_window(dev, 0, 0, dc)
    t_def = _best(lambda: dgp.process_window(dev, 0, 0, dc), max(2, repeats // 2))
    out["default_profile"] = {
        "window_us": dp.window_us, "warp_order": dcfg.warp_order,
        "warp_origin_us": dcfg.warp_origin_us, "events_per_s": n_dense / t_def,
        "window_ms": {p: _window_ms(p, 5 * 46_000, max(2, repeats // 2), seed, dp)
                      for p in PRESETS}}
    # Real recordings, whole files (windows from the first event).
    if data is None:
        data = os.environ.get("EVCOLLIDE_DATA",
                              Path(__file__).resolve().parents[1].parent / "shared" / "data")
    data = Path(data)
    real = {}
    tot_ev, tot_t = 0, 0.0
    for name, events, camera in (_real_recordings(data, 200_000 if quick else 1_000_000)
                                 if data.is_dir() else []):
        p = AlgorithmParams()
        rcfg = PipelineConfig.from_params(p, camera)
        rgp = GoldenPipeline(rcfg)
        coeffs = quantise_coeffs(rcfg, [0.5, -1.0, 0.3], camera, 0)   # exercise the warp

        def run_all():
            for _ in rgp.run(events, coeffs):
                pass

        run_all()
        dt = _best(run_all, max(2, repeats // 2))
        real[name] = {"events": int(events.shape[0]), "events_per_s": events.shape[0] / dt,
                      "frame": [camera.width, camera.height]}
        tot_ev += int(events.shape[0])
        tot_t += dt
    out["golden_real"] = real
    out["golden_real_events_per_s"] = (tot_ev / tot_t) if tot_t else None
    out["golden_config"] = {"time_bits": cfg.time_bits, "count_bits": cfg.count_bits,
                            "warp_order": cfg.warp_order}
    return out


def _main() -> None:  # pragma: no cover - manual use: python -m evcollide.host.bench_golden
    import json
    import sys
    print(json.dumps(bench_golden(quick="--quick" in sys.argv), indent=1, default=float))


if __name__ == "__main__":  # pragma: no cover
    _main()
