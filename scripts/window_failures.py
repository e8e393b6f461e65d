"""Why the windows of a preset fail "detection area": each failed window sorted into causes.

Runs a profile (the default unless ``--profile``) on synthetic presets, scores every window as
``evcollide evaluate`` does (the truth of the window's own span, in the frame of its warp
reference; ``host.metrics.score_window``), and sorts each failed window's faults:

* ``border``: a required object overlapped by no detection, whose box touches the frame's edge
  (objects leaving the view as the camera turns: the rotating windows' view clip passes
  nothing in the strip that is not in view all window long);
* ``inside, mask``: a missed object away from the edge with mask pixels in its box (the mask
  kept something there, but no detection overlaps it: a blob the clustering's ``min_extent``
  filter drops, e.g. one 4 x 4 block);
* ``inside, no mask``: a missed object away from the edge with no mask pixel in its box (the
  time test or the erosion removed it);
* ``false alarm``: a detection away from every moving object.

A window may have several faults. Printed: the counts per preset and mode, and with
``--list`` every failed window (its mode, rate, missed boxes with their mask and score pixels,
and its detections).

    python scripts/window_failures.py dynamic_2 dynamic_3 [--seed 101 --seed 102]
        [--duration 1] [--profile default] [--moving-edge-ref] [--list]

docs/evaluation.md, "Where the rotating presets fail".
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from evcollide.golden.params import PROFILES
from evcollide.host.adaptive import profile_quantum_us
from evcollide.host.metrics import as_box, overlaps, score_window, split_truth
from evcollide.host.pipeline import OmegaSource, RunConfig, run as run_pipeline
from evcollide.host.scenarios import make_scene

CAUSES = ("border", "inside, mask", "inside, no mask", "false alarm")


def window_faults(req, dets, mask, score_mask, false_alarms: int) -> list[tuple[str, str]]:
    """The faults ``(cause, detail)`` of one window (see the module docstring)."""
    h, w = mask.shape
    faults = []
    for b in req:
        if any(overlaps(b, d) for d in dets):
            continue
        r0, c0, r1, c1 = (int(v) for v in b[:4])
        m = int(mask[r0:r1 + 1, c0:c1 + 1].sum())
        s = int(score_mask[r0:r1 + 1, c0:c1 + 1].sum())
        edge = r0 <= 0 or c0 <= 0 or r1 >= h - 1 or c1 >= w - 1
        cause = "border" if edge else ("inside, mask" if m else "inside, no mask")
        faults.append((cause, f"missed {(r0, c0, r1, c1)} mask {m} score {s}"))
    if false_alarms:
        faults.append(("false alarm", f"{false_alarms} false"))
    return faults


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="+")
    ap.add_argument("--seed", type=int, action="append")
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--profile", default="default")
    ap.add_argument("--moving-edge-ref", action="store_true",
                    help="the rotating windows with the edge reference (float engine)")
    ap.add_argument("--list", action="store_true", help="print every failed window")
    args = ap.parse_args(argv)
    params = PROFILES[args.profile]
    if args.moving_edge_ref:
        params = params.replace(moving_edge_ref=True)
    seeds = args.seed or [101]
    quantum = profile_quantum_us(params) if params.has_modes else params.window_us
    for name in args.presets:
        tally: Counter = Counter()
        for seed in seeds:
            rec = make_scene(name, seed=seed, duration_s=args.duration)
            cam = rec.camera()
            omega = OmegaSource(cam, imu=rec.imu(), window_us=quantum)
            for out in run_pipeline(rec, cam, omega, RunConfig(params=params, warp="pinhole")):
                length = out.t_end_us - out.t_start_us
                mode = out.extra.get("mode", "still")      # the pipeline's own mode decision
                got = rec.ground_truth(length, out.t_start_us, "warped", params.warp_origin_us)
                req, ign = split_truth(got[0] if got else [], params.min_extent)
                sc = score_window(req, out.detections, ign, 0.5, mask=out.mask,
                                  scale=params.binning)
                tally[mode, "windows"] += 1
                if sc.detection_area:
                    continue
                tally[mode, "failed"] += 1
                dets = [as_box(d) for d in out.detections]
                faults = window_faults(req, dets, out.mask, out.score_mask, sc.false_alarms)
                for cause in {c for c, _ in faults}:
                    tally[mode, cause] += 1
                if args.list:
                    rate = float(np.linalg.norm(out.omega)) if out.omega is not None else 0.0
                    print(f"{name} seed {seed} window {out.index} ({mode}, |w| {rate:.2f} "
                          f"rad/s): " + "; ".join(f"{c}: {d}" for c, d in faults)
                          + f"; detections {[tuple(int(v) for v in d[:4]) for d in dets]}")
        for mode in ("still", "rotating"):
            n = tally[mode, "windows"]
            if not n:
                continue
            parts = ", ".join(f"{c} {tally[mode, c]}" for c in CAUSES)
            print(f"{name} ({mode}): {n} windows, {tally[mode, 'failed']} failed; windows "
                  f"with a fault of each kind: {parts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
