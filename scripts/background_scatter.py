"""How much of a rotating scene's background passes the time test, and why.

For each window of a synthetic preset, only the background's events (the scene's labels) are
warped to the window start three ways -- the pipeline's constant-rate ``pinhole`` warp with the
IMU's mean rate, the scene's exact rotation ``R(t0)^T R(t)`` (no warp error at all), and no
warp -- and accumulated into count and time-sum images (nearest pixel). Printed per window: the
share of pixels with events whose score ``|(mean - global mean) / W|`` exceeds the threshold
(the two-sided test), and the same share for the *same counts* with times drawn uniformly over
the window (what the scatter of a perfect warp with independent events gives). If the exact
rotation passes as much as the constant warp, the warp is not what makes the background pass;
if the uniform draw passes as much, it is the sampling scatter of few events per pixel
(``1 / sqrt(12 c)`` window lengths for ``c`` events).

    python scripts/background_scatter.py dynamic_3 [--seed 101] [--duration 0.4]
        [--window-ms 20] [--threshold 0.15]

docs/evaluation.md, "What makes the rotating background pass".
"""

from __future__ import annotations

import argparse

import numpy as np

from evcollide.golden.warp import warp_pinhole
from evcollide.host.pipeline import OmegaSource
from evcollide.host.scenarios import make_scene
from evcollide.host.synth import LABEL_BACKGROUND


def _images(x, y, t_rel, height, width):
    xi, yi = np.rint(x), np.rint(y)
    ok = np.isfinite(xi) & np.isfinite(yi) & (xi >= 0) & (xi < width) & (yi >= 0) & (yi < height)
    idx = yi[ok].astype(np.int64) * width + xi[ok].astype(np.int64)
    count = np.bincount(idx, minlength=height * width)
    tsum = np.bincount(idx, weights=t_rel[ok], minlength=height * width)
    return count, tsum


def _passing(count, tsum, window_us, thr):
    act = count > 0
    if not act.any():
        return 0.0, 0
    mean = tsum.sum() / count.sum()
    score = (tsum[act] / count[act] - mean) / window_us
    return float(np.mean(np.abs(score) > thr)), int(act.sum())


def _uniform(count, window_us, thr, rng):
    """The same counts, each pixel's times drawn uniformly over the window."""
    act = count > 0
    c = count[act]
    sums = np.zeros(c.size)
    for n in np.unique(c):
        sel = c == n
        sums[sel] = rng.uniform(0, window_us, (int(sel.sum()), int(n))).sum(axis=1)
    full = np.zeros(count.shape)
    full[act] = sums
    return _passing(count, full, window_us, thr)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("preset")
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--window-ms", type=float, default=20.0)
    ap.add_argument("--threshold", type=float, default=0.15)
    a = ap.parse_args()
    w_us = int(round(a.window_ms * 1000))
    rec = make_scene(a.preset, seed=a.seed, duration_s=a.duration)
    cam = rec.camera()
    parts = [(ch.events, lab) for ch, lab in rec.labelled_chunks()]
    ev = np.concatenate([p[0] for p in parts])
    bg = np.concatenate([p[1] for p in parts]) == LABEL_BACKGROUND
    omega = OmegaSource(cam, imu=rec.imu(), window_us=w_us)
    rng = np.random.default_rng(0)
    t_first = int(ev["t"].min())
    n_win = (int(ev["t"].max()) - t_first) // w_us
    print(f"{a.preset} seed {a.seed}: share of background pixels with |score| > "
          f"{a.threshold:g} ({a.window_ms:g} ms windows)")
    print(f"{'window':>6s} {'|w| rad/s':>9s} {'pixels':>7s} {'events/px':>9s} "
          f"{'IMU warp':>8s} {'exact':>6s} {'uniform':>7s} {'no warp':>7s}")
    tot = np.zeros(4)
    for k in range(n_win):
        t0 = t_first + k * w_us
        sel = bg & (ev["t"] >= t0) & (ev["t"] < t0 + w_us)
        e = ev[sel]
        x, y = e["x"].astype(np.float64), e["y"].astype(np.float64)
        t_rel = (e["t"] - t0).astype(np.float64)
        om = omega.camera_omega(t0, t0 + w_us)
        xc, yc = warp_pinhole(x, y, t_rel * 1e-6, om, cam)
        r0 = rec.rotation(np.array([t0]))[0]
        rays = np.stack([(x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, np.ones_like(x)], 1)
        ref = np.einsum("nij,nj->ni", rec.rotation(e["t"].astype(np.int64)), rays) @ r0
        xe = cam.fx * ref[:, 0] / ref[:, 2] + cam.cx
        ye = cam.fy * ref[:, 1] / ref[:, 2] + cam.cy
        c_imu, s_imu = _images(xc, yc, t_rel, cam.height, cam.width)
        c_ex, s_ex = _images(xe, ye, t_rel, cam.height, cam.width)
        p_imu, _ = _passing(c_imu, s_imu, w_us, a.threshold)
        p_ex, n_px = _passing(c_ex, s_ex, w_us, a.threshold)
        p_uni = _uniform(c_ex, w_us, a.threshold, rng)
        p_none, _ = _passing(*_images(x, y, t_rel, cam.height, cam.width), w_us, a.threshold)
        row = np.array([p_imu, p_ex, p_uni, p_none])
        tot += row
        print(f"{k:6d} {np.linalg.norm(om):9.2f} {n_px:7d} {c_ex.sum() / max(n_px, 1):9.2f} "
              + " ".join(f"{100 * v:7.1f}%" for v in row))
    if n_win:
        print(f"{'mean':>6s} {'':9s} {'':7s} {'':9s} "
              + " ".join(f"{100 * v / n_win:7.1f}%" for v in tot))


if __name__ == "__main__":
    main()
