"""``evcollide demo``: the built-in synthetic scene through the pipeline, detections against
the scene's ground truth, and the four-phase pictures of every window.

The scene (:func:`hover_scene`) is the regime the ``default`` profile is built for: a hovering
UAV (the camera turns by less than a degree a second, gyro with noise and bias) over a textured
background with sensor noise and hot pixels, a textured ball thrown across the view and a dark
box bouncing off the bottom border. (Fast rotation is the other regime: ``evcollide evaluate
--preset dynamic_1 --profile default,rotating`` shows what each profile finds there.)"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["run_demo", "boxes_overlap", "hover_scene"]


def hover_scene(seed: int = 0):
    """The demo scene: 0.6 s of a hovering camera (peak 0.4 / 0.6 / 0.3 deg/s about x / y / z)
    with a 26 px textured ball at (260, 40) px/s and a 28 x 22 px dark box at (-90, 150) px/s
    that bounces off the frame, on the 240 x 180 DAVIS-like camera of host.synth."""
    from evcollide.host.synth import ObjectSpec, SceneConfig, SyntheticRecording
    return SyntheticRecording(SceneConfig(
        name="demo", seed=int(seed), duration_s=0.6, omega_amp_dps=(0.4, 0.6, 0.3),
        omega_freq_hz=(1.3, 1.7, 0.9), omega_phase_rad=(0.0, 0.5, 1.0),
        objects=(ObjectSpec("disc", (26, 26), (30, 60), (260, 40), log_intensity=1.0,
                            texture_contrast=0.5, depth_m=2.0),
                 ObjectSpec("rect", (28, 22), (170, 120), (-90, 150), log_intensity=-1.0,
                            texture_contrast=0.3, bounce="frame", depth_m=3.0))))


def boxes_overlap(a, b) -> bool:
    """Two inclusive (row_min, col_min, row_max, col_max) boxes share at least one pixel."""
    return not (a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1])


def run_demo(args) -> int:
    from evcollide.golden.params import profile
    from evcollide.host.errors import InputError
    from evcollide.host.pipeline import OmegaSource, RunConfig, run
    from evcollide.host.plot import plot_window

    try:
        params = profile(args.profile)
    except ValueError as e:
        raise InputError.option("--profile", str(e))
    rec = hover_scene(seed=args.seed)
    cam = rec.camera()
    omega = OmegaSource(cam, imu=rec.imu(), window_us=params.window_us)
    truth = rec.ground_truth(params.window_us)
    out_dir = Path(args.plot) if args.plot else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    cfg = RunConfig(params=params, warp=args.warp, engine=args.engine)
    hits = objects = false_alarms = windows = 0
    doc = {"recording": "synthetic demo", "engine": args.engine, "warp": args.warp,
           "window_us": params.window_us, "frame": [cam.height, cam.width], "windows": []}
    for out in run(rec, cam, omega, cfg, keep_events=out_dir is not None):
        gt = [(b.row_min, b.col_min, b.row_max, b.col_max) for b in truth[out.index]
              if b.moving] if out.index < len(truth) else []
        found = sum(any(boxes_overlap(g, d.bbox) for d in out.detections) for g in gt)
        false = sum(not any(boxes_overlap(g, d.bbox) for g in gt) for d in out.detections)
        hits += found
        objects += len(gt)
        false_alarms += false
        windows += 1
        wj = out.to_json()
        wj["ground_truth"] = [list(g) for g in gt]
        doc["windows"].append(wj)
        if not args.quiet:
            dets = ", ".join(f"({d.center[0]},{d.center[1]})" for d in out.detections)
            print(f"window {out.index:3d}: {out.events:6d} events, {len(gt)} object(s), "
                  f"{found} found, {false} false alarm(s){'  centres ' + dets if dets else ''}")
        if out_dir is not None:
            plot_window(out_dir / f"window_{out.index:05d}.png", out, out.raw_events, cam,
                        params, truth=gt)
    print(f"demo: {windows} windows, {hits}/{objects} object-windows found, "
          f"{false_alarms} false alarm(s), engine {args.engine}, warp {args.warp}"
          + (f"; pictures in {out_dir}/" if out_dir is not None else ""))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1))
    return 0
