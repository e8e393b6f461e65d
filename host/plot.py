"""Four-phase pictures of a window, after figure 5.1 of the dissertation: the events as they
came, the warped count image, the thresholded pixels, and the mask after the 4x4 morphology
with the boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_window"]


def plot_window(path: Path, out, raw_events, camera, params, truth=None) -> None:
    """Write one PNG for ``out`` (a WindowOutput). ``raw_events`` are the window's events
    before the warp (may be None); ``truth`` an optional list of ground-truth boxes
    (row_min, col_min, row_max, col_max) drawn dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    h, w = camera.height, camera.width
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.9), constrained_layout=True)
    raw = np.zeros((h, w), dtype=np.int32)
    if raw_events is not None and raw_events.shape[0]:
        np.add.at(raw, (raw_events["y"].astype(np.intp), raw_events["x"].astype(np.intp)),
                  np.where(raw_events["p"] > 0, 1, -1))
    lim = max(1, int(np.percentile(np.abs(raw[raw != 0]), 99)) if np.any(raw) else 1)
    axes[0].imshow(raw, cmap="bwr", vmin=-lim, vmax=lim, interpolation="nearest")
    axes[0].set_title(f"1. events ({out.events}, ON red / OFF blue)")
    cnt = np.asarray(out.count, dtype=np.float64)
    axes[1].imshow(cnt, cmap="magma", vmin=0, vmax=max(1.0, np.percentile(cnt, 99.5)),
                   interpolation="nearest")
    axes[1].set_title("2. warped count image")
    axes[2].imshow(out.score_mask, cmap="gray", interpolation="nearest")
    axes[2].set_title(f"3. thresholded ({int(np.count_nonzero(out.score_mask))} px)")
    axes[3].imshow(out.mask, cmap="gray", interpolation="nearest")
    morph = {"open": "4x4 opening", "close_open": "4x4 closing + opening",
             "none": "no morphology"}.get(getattr(params, "morphology", "open"), "morphology")
    axes[3].set_title(f"4. {morph}, {len(out.detections)} obstacle(s)")
    b = params.binning if params is not None else 1
    for det in out.detections:
        r0, c0, r1, c1 = det.bbox
        for ax, s in ((axes[0], 1), (axes[3], b)):
            ax.add_patch(Rectangle((c0 / s - 0.5, r0 / s - 0.5), (c1 - c0 + 1) / s,
                                   (r1 - r0 + 1) / s, fill=False, ec="lime", lw=1.5))
        axes[3].plot(det.center[1] / b, det.center[0] / b, "+", color="yellow", ms=10)
    for box in truth or ():
        r0, c0, r1, c1 = box
        axes[0].add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1,
                                    fill=False, ec="orange", lw=1, ls="--"))
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"window {out.index}: {out.t_start_us / 1000:.1f}-{out.t_end_us / 1000:.1f} ms")
    fig.savefig(path, dpi=80)
    plt.close(fig)
