"""The edge reference's integer form against the float reference's exact view intervals.

For each rate (camera frame, rad/s) one 20 ms window of a camera (the DAVIS240 intrinsics of
the presets by default) is taken apart pixel by pixel over the strip that leaves the view
(float ``0.5 <= u < 1``): ``u_float`` from :func:`evcollide.golden.reference.view_fraction`
(the warp inverted, the window bisected), and the golden model's ``u = (d + 1/2) / D`` with
``D`` from the host's line along each border (:func:`~evcollide.golden.reference.edge_slopes`,
as the Scanner steps it: the depth reached at ``EDGE_SPAN_AT`` of the window, scaled) and, for
comparison, with the line through the depth reached at the window's end, and with that depth
exact at every place along the border (each border pixel warped). Printed per rate: the
strip's size, the mean and 95th percentile of ``|u - u_float|``, the share of strip pixels whose
level (``u`` rounded down to sixteenths) equals the float's, the share within one, and the pixels
whose testability (``u >= 1/2``) differs.

    python scripts/edge_levels.py [--rate 2,-3,1 --rate 0,6.5,0 ...] [--window-us 20000]

docs/fixed-point.md, "The edge reference".
"""

from __future__ import annotations

import argparse

import numpy as np

from evcollide.golden.config import EDGE_D_FRAC, EDGE_D_SHIFT
from evcollide.golden.params import AlgorithmParams
from evcollide.golden import reference
from evcollide.golden.reference import edge_slopes, view_fraction
from evcollide.golden.types import Camera
from evcollide.golden.warp import warp_pinhole

RATES = ((2, -3, 1), (0, 6.5, 0), (0, 0, 5), (3, 3, 0), (2, 0, 0), (-4, 5, 2))
SIDES = ("left", "right", "top", "bottom")


def strip_u(shape, depth) -> np.ndarray:
    """Per pixel (flat, raster order) the fraction of the window in view, ``u = (d + 1/2) /
    D`` of the earliest border left; ``depth(side, place)`` gives ``D`` in pixels."""
    h, w = shape
    idx = np.arange(h * w)
    col, row = idx % w, idx // w
    u = np.ones(idx.size)
    for side, d, a in zip(SIDES, (col, w - 1 - col, row, h - 1 - row), (row, row, col, col)):
        big = depth(side, a)
        leaves = (big > 0) & (d + 0.5 < big)
        u = np.minimum(u, np.where(leaves, (d + 0.5) / np.maximum(big, 1e-9), 1.0))
    return u


def exact_depth(camera: Camera, window_us: int, omega):
    """``depth(side, place)``: ``D`` of every border pixel by the float warp at the window's
    last microsecond, as a function of where its scene lies at the start."""
    w, h = camera.width, camera.height
    table = {}
    for side in SIDES:
        n = h if side in ("left", "right") else w
        along = np.arange(-n // 2, n + n // 2, dtype=np.float64)   # past both ends
        fixed = np.full(along.size, 0.0 if side in ("left", "top") else
                        (w if side == "right" else h) - 1.0)
        px, py = (fixed, along) if side in ("left", "right") else (along, fixed)
        xw, yw = warp_pinhole(px, py, (window_us - 1) * 1e-6, omega, camera)
        move = {"left": xw - px, "right": px - xw, "top": yw - py, "bottom": py - yw}[side]
        place = yw if side in ("left", "right") else xw
        order = np.argsort(place)
        table[side] = (place[order], move[order])
    return lambda side, a: np.interp(a, *table[side])


def line_depth(camera: Camera, window_us: int, omega, params: AlgorithmParams,
               span_at: float | None = None):
    """``depth(side, place)``: the host's line (``edge_slopes``) as the Scanner steps it;
    ``span_at``: the fraction of the window at which the host measures ``D`` (default
    ``EDGE_SPAN_AT``)."""
    e = edge_slopes(window_us, omega, camera, params,
                    span_at=reference.EDGE_SPAN_AT if span_at is None else span_at)
    one = float(1 << EDGE_D_FRAC)
    return lambda side, a: ((e[f"edge_{side}_d0"] + e[f"edge_{side}_dd"] * a)
                            >> EDGE_D_SHIFT) / one


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", action="append", default=None,
                    help="camera-frame rate wx,wy,wz in rad/s (repeatable; default six mixes)")
    ap.add_argument("--window-us", type=int, default=20_000)
    args = ap.parse_args(argv)
    rates = ([tuple(float(v) for v in r.split(",")) for r in args.rate] if args.rate
             else RATES)
    cam = Camera(240, 180, 199.09, 198.83, 132.19, 110.71)
    win = int(args.window_us)
    params = AlgorithmParams(window_us=win)
    shape = (cam.height, cam.width)
    print("| rate rad/s | strip px | form | mean |du| | p95 |du| | level equal | within one "
          "| testable differs |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for rate in rates:
        omega = np.asarray(rate, dtype=np.float64)
        t_in, t_out = view_fraction(0, win, omega, cam, params)
        u_f = (t_out - t_in + 1.0) / win
        strip = (u_f >= 0.5) & (u_f < 1.0)
        lv_f = np.floor(16 * (1 - u_f) + 1e-9)
        for form, depth in ((f"host line, D at {reference.EDGE_SPAN_AT:g}",
                             line_depth(cam, win, omega, params)),
                            ("host line, D at the end", line_depth(cam, win, omega, params,
                                                                   1.0)),
                            ("exact per place, D at the end", exact_depth(cam, win, omega))):
            u = strip_u(shape, depth)
            du = np.abs(u - u_f)[strip]
            lv = np.floor(16 * (1 - u) + 1e-9)
            same = lv[strip] == lv_f[strip]
            near = np.abs(lv[strip] - lv_f[strip]) <= 1
            flips = int(np.count_nonzero((u >= 0.5) != (u_f >= 0.5)))
            print(f"| {rate} | {int(strip.sum())} | {form} | {du.mean():.4f} | "
                  f"{np.percentile(du, 95):.4f} | {same.mean():.1%} | {near.mean():.1%} | "
                  f"{flips} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
