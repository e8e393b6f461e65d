"""How much sensor noise each mask chain holds: the thresholds of the automatic choices.

``evcollide detect`` and ``evaluate --recording`` estimate a recording's background activity
over its first second and raise the support filter from k = 1 to 2 (``--support-auto``) or bin
a small frame 2 x 2 (``--binning-auto``) when the chain holds that noise
(``host.cli.noise_limits``). This script measures those limits: a still scene (240 x 180 unless
``--frame``) with nothing moving and uniform background activity at each rate, written as a
recording in the dissertation's text format, run through ``evaluate --recording`` for each
profile, support filter and binning with the automatic choices off; the figure is the fraction
of windows with a detection (every detection is a false alarm: nothing moves).

    python scripts/noise_limits.py [--rate HZ ...] [--profile NAME ...] [--support K ...]
        [--binning B ...] [--duration 1] [--frame 240x180] [--seed 7] [--json OUT]

docs/evaluation.md, "Background activity".
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path


def false_alarms(path: Path, frame: str, profile: str, support: int, binning: int) -> float:
    """The fraction of windows of the recording ``path`` with a detection."""
    from evcollide.host.cli import main
    out = path.with_suffix(".json")
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        rc = main(["evaluate", "--recording", str(path), "--format", "dissertation",
                   "--frame", frame, "--no-support-auto", "--no-binning-auto",
                   "--support", str(support), "--binning", str(binning), "--profile", profile,
                   "--json", str(out), "--quiet"])
    if rc != 0:
        raise SystemExit(f"noise_limits: evaluate failed on {path}: {sink.getvalue()[-500:]}")
    (rec,) = json.loads(out.read_text())["recordings"].values()
    return float(rec["false_alarm_rate"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, action="append",
                    help="background activity in Hz per pixel (repeat; default 0.1 to 5)")
    ap.add_argument("--profile", action="append", help="profile (repeat; default, still)")
    ap.add_argument("--support", type=int, action="append", help="k (repeat; 1, 2)")
    ap.add_argument("--binning", type=int, action="append", help="binning (repeat; 1, 2)")
    ap.add_argument("--duration", type=float, default=1.0, help="seconds of scene (1)")
    ap.add_argument("--frame", default="240x180", help="WxH of the sensor (240x180)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args(argv)
    from evcollide.host.convert import format_event_lines
    from evcollide.host.scenarios import make_scene
    rates = args.rate or [0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0]
    configs = [(p, k, b) for p in (args.profile or ["default", "still"])
               for b in (args.binning or [1, 2]) for k in (args.support or [1, 2])]
    rows = []
    print("rate_hz " + " ".join(f"{p}/k{k}/b{b}" for p, k, b in configs))
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            path = Path(tmp) / f"noise_{rate:g}.txt"
            w, _, h = args.frame.partition("x")
            scene = make_scene("static", noise_hz=rate, seed=args.seed,
                               duration_s=args.duration, width=int(w), height=int(h))
            path.write_bytes(format_event_lines(scene.events()))
            row = {"rate_hz": rate, "false_alarm_rate": {}}
            for p, k, b in configs:
                row["false_alarm_rate"][f"{p}/k{k}/b{b}"] = false_alarms(path, args.frame, p, k, b)
            rows.append(row)
            print(f"{rate:g} " + " ".join(f"{v:.2f}" for v in row["false_alarm_rate"].values()),
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"duration_s": args.duration, "seed": args.seed,
                                               "frame": args.frame, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
