#!/usr/bin/env python3
"""How far a constant-rate warp is from a preset's true camera rotation, in pixels.

For every window of a synthetic preset's first second, the camera attitude from the window
start is integrated finely from the scene's true rate (``SceneConfig.omega``, no IMU noise)
and compared, at the frame's four corners and its centre, with two warps to the window start:
the window's mean rate held constant (what every engine does), and the rate linear over the
window with its slope (``warp_pinhole(..., omega_slope)``, the ``--motion-slope`` prototype).
Prints the median, 90th percentile and largest residual per window of each.

    python scripts/warp_residual.py dynamic_3 --window-ms 20

Runtime: a few seconds per preset.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from evcollide.golden.warp import rodrigues
from evcollide.host.errors import InputError
from evcollide.host.scenarios import PRESETS, make_scene


def residuals(name: str, window_s: float, steps: int = 200) -> dict:
    scene = make_scene(name, duration_s=1.0)
    cfg, cam = scene.config, scene.camera()
    k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
    px = np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1],
                   [cam.width - 1, cam.height - 1], [cam.width / 2, cam.height / 2]], float)
    rays = np.c_[(px[:, 0] - cam.cx) / cam.fx, (px[:, 1] - cam.cy) / cam.fy, np.ones(len(px))]

    def image(r):
        u = (r @ rays.T).T @ k.T
        return u[:, :2] / u[:, 2:]

    const, linear = [], []
    for n in range(int(round(1.0 / window_s))):
        t = n * window_s + (np.arange(steps) + 0.5) * (window_s / steps)
        om = cfg.omega(t)
        mean = om.mean(axis=0)
        half = steps // 2
        slope = (om[half:].mean(axis=0) - om[:half].mean(axis=0)) / (window_s / 2)
        start = mean - slope * window_s / 2
        r = np.eye(3)
        worst_c = worst_l = 0.0
        for i in range(steps):
            r = r @ rodrigues(om[i] * (window_s / steps))
            tau = (i + 1) * window_s / steps
            true = image(r)
            worst_c = max(worst_c, np.abs(image(rodrigues(mean * tau)) - true).max())
            worst_l = max(worst_l, np.abs(
                image(rodrigues(start * tau + slope * tau * tau / 2)) - true).max())
        const.append(worst_c)
        linear.append(worst_l)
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
