#!/usr/bin/env python3
"""How far a constant-rate warp is from a preset's true camera rotation, in pixels.

For every window of a synthetic preset's first second, the camera attitude from the window
start is integrated finely from the scene's true rate (``SceneConfig.omega``, no IMU noise);
the frame's four corners and its centre, as that camera sees them, are warped back to the
window start by ``warp_pinhole`` twice: with the window's mean rate held constant (what every
engine does), and with the rate linear over the window (``omega_slope``, the
``--motion-slope`` prototype). The residual is the distance from where they started.
Prints the median, 90th percentile and largest residual per window of each.

    python scripts/warp_residual.py dynamic_3 --window-ms 20

Runtime: a few seconds per preset.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from evcollide.golden.warp import rodrigues, warp_pinhole
from evcollide.host.errors import InputError
from evcollide.host.scenarios import PRESETS, make_scene


def residuals(name: str, window_s: float, steps: int = 200) -> dict:
    scene = make_scene(name, duration_s=1.0)
    cfg, cam = scene.config, scene.camera()
    px = np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1],
                   [cam.width - 1, cam.height - 1], [cam.width / 2, cam.height / 2]], float)
    rays = np.c_[(px[:, 0] - cam.cx) / cam.fx, (px[:, 1] - cam.cy) / cam.fy, np.ones(len(px))]
    h = window_s / steps
    tau = np.repeat((np.arange(steps) + 1) * h, len(px))
    want = np.tile(px, (steps, 1))

    def worst(xw, yw):
        return float(np.abs(np.c_[xw, yw] - want).max())

    const, linear = [], []
    for n in range(int(round(1.0 / window_s))):
        om = cfg.omega(n * window_s + (np.arange(steps) + 0.5) * h)
        mean = om.mean(axis=0)
        half = steps // 2
        slope = (om[half:].mean(axis=0) - om[:half].mean(axis=0)) / (window_s / 2)
        # the frame's points as the rotating camera sees them after each step (its attitude
        # integrated in small rotations), then warped back to the window start
        r = np.eye(3)
        seen = []
        for i in range(steps):
            r = r @ rodrigues(om[i] * h)
            seen.append(rays @ r)  # r.T applied to each ray
        u = np.concatenate(seen)
        x, y = cam.fx * u[:, 0] / u[:, 2] + cam.cx, cam.fy * u[:, 1] / u[:, 2] + cam.cy
        const.append(worst(*warp_pinhole(x, y, tau, mean, cam)))
        linear.append(worst(*warp_pinhole(x, y, tau, mean - slope * window_s / 2, cam,
                                          omega_slope=slope)))
    return {"windows": len(const), "constant": np.array(const), "linear": np.array(linear)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("preset", nargs="+")
    p.add_argument("--window-ms", type=float, default=20.0)
    args = p.parse_args(argv)
    try:
        for name in args.preset:
            if name not in PRESETS:
                raise InputError(f"preset: unknown {name!r} (one of {', '.join(PRESETS)})")
        if not 0 < args.window_ms <= 1000:
            raise InputError(f"--window-ms: must be in (0, 1000], not {args.window_ms}")
    except InputError as e:
        print(f"warp_residual: {e}", file=sys.stderr)
        return 2
    print(f"| preset | windows of {args.window_ms:g} ms | constant rate: median / p90 / max px "
          f"| with slope: median / p90 / max px |")
    print("| --- | --- | --- | --- |")
    for name in args.preset:
        r = residuals(name, args.window_ms * 1e-3)
        f = lambda a: " / ".join(f"{v:.2f}" for v in (np.median(a), np.percentile(a, 90),
                                                       a.max()))
        print(f"| {name} | {r['windows']} | {f(r['constant'])} | {f(r['linear'])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
