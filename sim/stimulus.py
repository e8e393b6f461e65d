"""Seeded stimulus for the co-simulation tests: event streams and per-window coefficients.

Everything is a pure function of its seed (NumPy ``default_rng``), vectorised per window. The
streams are sorted EVENT_DTYPE arrays whose first event opens window 0 at ``t0`` (so window
``k`` is ``[t0 + k W, t0 + (k + 1) W)``, as the RTL and the golden model cut them).

* :func:`random_stream`: windows of random size (some empty), uniform background, a dense
  square blob late in the window (mask pixels survive the 4x4 opening), and events on the
  window's first and last microsecond.
* :func:`pixel_bursts`: bursts on one to three pixels at every spacing (the accumulator's
  read-modify-write forwarding) and counts far beyond ``2**C - 1`` (saturation).
* :func:`sparse_stream`: long runs of empty windows between events.
* :func:`threshold_ties`: pixels exactly on the time test's threshold (and one LSB of
  ``thr_fx`` either side), the case that an off-by-one in a time sum, the mean or the compare
  flips.
* :func:`window_list`: the :class:`~evcollide.host.windows.Window` list of a stream.
* :func:`spec_config`: the PipelineConfig a bench names (a profile at a frame, a preset, or
  fields).
* :func:`profile_coeff_sets`: the coefficient sets a profile's host gives a stream's windows,
  each window starting where the one before ended (ego-motion modes: lengths and ranks).
* :class:`CoeffPlan`: per-window :class:`~evcollide.golden.config.WindowCoeffs`: zero,
  realistic (a pinhole camera at random rates, the config's principal point) or extreme
  (the largest ``a`` and ``c``: everything warps out of frame), and a threshold.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from evcollide.golden.config import EDGE_D_FRAC, EDGE_D_SHIFT, PipelineConfig, WindowCoeffs
from evcollide.golden.types import Camera, make_events

__all__ = ["random_stream", "pixel_bursts", "sparse_stream", "threshold_ties", "window_list",
           "CoeffPlan", "config_camera", "spec_config", "profile_coeff_sets"]


def spec_config(fields: dict) -> PipelineConfig:
    """The PipelineConfig of a bench's ``config`` entry: ``{"profile": NAME, "frame": [w, h]}``
    is that profile's hardware at that frame, as ``evcollide build`` and ``cosim`` elaborate it
    (:meth:`PipelineConfig.from_params`); ``{"preset": NAME, ...}`` a preset with the other
    fields replaced; otherwise the fields themselves."""
    fields = dict(fields)
    profile = fields.pop("profile", None)
    preset = fields.pop("preset", None)
    if profile is not None:
        from evcollide.golden.params import PROFILES
        w, h = fields.pop("frame")
        cfg = PipelineConfig.from_params(PROFILES[profile], (int(w), int(h)))
        return cfg.replace(**fields) if fields else cfg
    return PipelineConfig.preset(preset, **fields) if preset else PipelineConfig(**fields)


def profile_coeff_sets(config: PipelineConfig, source, t0: int, t_last: int) -> list:
    """The coefficient sets ``source(k, t_start_us)`` (a :class:`~evcollide.host.coeffs
    .CoeffSource`) gives the windows of a stream from ``t0`` to ``t_last``, each window
    starting where the one before ended (with ego-motion modes a set carries its window's
    length): what the host sends the pipeline for that stream."""
    sets, t = [], int(t0)
    while t <= int(t_last):
        sets.append(source(len(sets), t))
        t += config.window_of(sets[-1])
    return sets


def _sorted(t, x, y, p) -> np.ndarray:
    t = np.concatenate(t) if isinstance(t, list) else t
    x = np.concatenate(x) if isinstance(x, list) else x
    y = np.concatenate(y) if isinstance(y, list) else y
    p = np.concatenate(p) if isinstance(p, list) else p
    o = np.argsort(t, kind="stable")
    return make_events(t[o], x[o], y[o], p[o])


def random_stream(config: PipelineConfig, n_windows: int, seed: int, t0: int = 1000,
                  max_events: int = 300) -> np.ndarray:
    """See the module docstring. Window 0 always holds an event at ``t0``."""
    rng = np.random.default_rng(seed)
    W, w, h = config.window_us, config.width, config.height
    ts, xs, ys = [], [], []
    for k in range(n_windows):
        start = t0 + k * W
        kind = 0 if k == 0 else int(rng.integers(0, 5))
        if kind == 1:
            continue  # an empty window
        n = int(rng.integers(1, max_events + 1))
        ts.append(start + rng.integers(0, W, n))
        xs.append(rng.integers(0, w, n))
        ys.append(rng.integers(0, h, n))
        # edges of the window: its first and last microsecond
        ts.append(np.array([start, start + W - 1]))
        xs.append(rng.integers(0, w, 2))
        ys.append(rng.integers(0, h, 2))
        # a blob of late events: mean time above the window mean, dense enough to survive
        side = int(rng.integers(4, max(5, min(w, h) // 2 + 1)))
        bx = int(rng.integers(0, max(1, w - side + 1)))
        by = int(rng.integers(0, max(1, h - side + 1)))
        gy, gx = np.mgrid[by:min(h, by + side), bx:min(w, bx + side)]
        reps = int(rng.integers(1, 4))
        m = gx.size * reps
        ts.append(start + rng.integers(int(0.7 * W), W, m))
        xs.append(np.tile(gx.ravel(), reps))
        ys.append(np.tile(gy.ravel(), reps))
    ts.append(np.array([t0]))
    xs.append(np.array([0]))
    ys.append(np.array([0]))
    t = np.concatenate(ts)
    return _sorted(t, xs, ys, rng.integers(0, 2, t.shape[0]))


def pixel_bursts(config: PipelineConfig, n_windows: int, seed: int, t0: int = 1000
                 ) -> np.ndarray:
    """See the module docstring: per window, runs on a hot pixel with 0..6 other events
    between repeats, a pixel hit ``3 * 2**C`` times (its count saturates), and a 2x2 block hit
    in turn."""
    rng = np.random.default_rng(seed)
    W, w, h = config.window_us, config.width, config.height
    cap = (1 << config.count_bits) - 1
    ts, xs, ys = [], [], []
    for k in range(n_windows):
        start = t0 + k * W
        hx, hy = int(rng.integers(0, w)), int(rng.integers(0, h))
        seq_x, seq_y = [], []
        for gap in range(7):
            for _ in range(3):
                seq_x.append(hx)
                seq_y.append(hy)
                seq_x += list(rng.integers(0, w, gap))
                seq_y += list(rng.integers(0, h, gap))
        sx, sy = int(rng.integers(0, w)), int(rng.integers(0, h))
        seq_x += [sx] * (3 * (cap + 1))
        seq_y += [sy] * (3 * (cap + 1))
        bx, by = int(rng.integers(0, max(1, w - 1))), int(rng.integers(0, max(1, h - 1)))
        for _ in range(cap + 2):
            for dy in (0, 1):
                for dx in (0, 1):
                    seq_x.append(min(w - 1, bx + dx))
                    seq_y.append(min(h - 1, by + dy))
        n = len(seq_x)
        # Non-decreasing times (many equal): the stream order is the array order.
        t = start + np.sort(rng.integers(0, W, n))
        t[0] = start
        ts.append(t)
        xs.append(np.array(seq_x))
        ys.append(np.array(seq_y))
    t = np.concatenate(ts)
    x, y = np.concatenate(xs), np.concatenate(ys)
    return make_events(t, x, y, np.zeros(t.shape[0], np.int64))  # already in stream order


def sparse_stream(config: PipelineConfig, seed: int, t0: int = 1000, late=(1,)) -> np.ndarray:
    """Events in windows 0, 1, 7 and 8 only (five empty windows between), a dense blob each;
    the events of the windows in ``late`` lie in the last tenth of the window (where the
    largest warp coefficients move every pixel out of the frame)."""
    rng = np.random.default_rng(seed)
    W, w, h = config.window_us, config.width, config.height
    ts, xs, ys = [], [], []
    for k in (0, 1, 7, 8):
        gy, gx = np.mgrid[0:min(h, 6), 0:min(w, 6)]
        n = gx.size * 2
        lo = (9 * W) // 10 if k in late else 0
        ts.append(t0 + k * W + np.sort(rng.integers(lo, W, n)))
        xs.append(np.tile(gx.ravel(), 2))
        ys.append(np.tile(gy.ravel(), 2))
    ts[0][0] = t0
    return _sorted(ts, xs, ys, [np.zeros(len(t), np.int64) for t in ts])


def threshold_ties(config: PipelineConfig, t0: int = 1000, side: int = 6,
                   repeats: int = 2) -> tuple[np.ndarray, list[int], list[str]]:
    """Five windows on the time test's threshold, for the ``time`` score with zero warp
    coefficients: ``(events, thr_fx per window, expectation per window)``.

    Every event of a window's block has the same timestamp, so each cell of it has
    ``tsum = count * tau`` and the window's mean is exactly ``tau * 2**F``: with ``thr_fx = 0``
    the test ``(tsum << F) > count * K`` is a tie (nothing set), with ``thr_fx = -1`` it holds
    for every cell. Window 0: one event at ``t0`` (the origin); 1: block A, tie (``"none"``);
    2: block A, ``thr_fx = -1`` (``"A"``: all of A set before morphology); 3: blocks A and B
    at a quarter and three quarters of the window, tie on neither (``"B"``: B set, A not);
    4: block A, ``thr_fx = +1`` (``"none"``). Blocks are ``side x side`` cells (at most what
    the frame holds, at least 4 so that they survive a 4x4 opening), ``repeats`` events per
    cell, cell ``(r, c)`` fed from sensor pixel ``(r * binning, c * binning)``."""
    W, b = config.window_us, config.binning
    side = int(min(side, (config.acc_width - 2) // 2, config.acc_height - 2))
    if side < 4:
        raise ValueError(f"threshold_ties needs a frame of at least 10 x 6 cells, not "
                         f"{config.acc_width} x {config.acc_height}")
    rr, cc = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    rows = np.repeat((1 + rr).ravel(), repeats)
    a_cols = np.repeat((1 + cc).ravel(), repeats)
    b_cols = a_cols + side + 1

    def block(t, cols):
        n = rows.shape[0]
        return make_events(np.full(n, t, np.int64), cols * b, rows * b, np.zeros(n, np.uint8))

    parts = [make_events(np.array([t0]), np.array([0]), np.array([0]), np.array([0]))]
    parts.append(block(t0 + W + W // 2, a_cols))
    parts.append(block(t0 + 2 * W + W // 2, a_cols))
    parts.append(block(t0 + 3 * W + W // 4, a_cols))
    parts.append(block(t0 + 3 * W + 3 * W // 4, b_cols))
    parts.append(block(t0 + 4 * W + W // 2, a_cols))
    return np.concatenate(parts), [0, 0, -1, 0, 1], ["any", "none", "A", "B", "none"]


def window_list(config: PipelineConfig, events: np.ndarray, t0: int | None = None,
                n_windows: int | None = None):
    """The :class:`~evcollide.host.windows.Window` s of a sorted stream, from window 0 at
    ``t0`` (default the first event) to the last event's (or ``n_windows``)."""
    from evcollide.host.windows import Window
    W = config.window_us
    t0 = int(events["t"][0]) if t0 is None else int(t0)
    last = int((int(events["t"][-1]) - t0) // W) + 1 if events.shape[0] else 1
    n = last if n_windows is None else int(n_windows)
    edges = t0 + np.arange(n + 1, dtype=np.int64) * W
    b = np.searchsorted(events["t"], edges, side="left")
    return [Window(k, int(edges[k]), int(edges[k + 1]), events[b[k]:b[k + 1]])
            for k in range(n)]


def config_camera(config: PipelineConfig, f_scale: float = 0.9) -> Camera:
    """A pinhole camera of the config's frame whose principal point is the config's."""
    fp = config.warp.coord_frac
    f = f_scale * config.width
    return Camera(config.width, config.height, fx=f, fy=f, cx=config.cx_fx / (1 << fp),
                  cy=config.cy_fx / (1 << fp))


class CoeffPlan:
    """Per-window coefficients (see the module docstring): ``mix`` weights of ``zero``,
    ``real`` (uniform rates up to ``rate`` rad/s per axis) and ``extreme`` windows; ``thr``:
    threshold fractions drawn uniformly from the pair. On a configuration with per-window
    lengths (ranks) each set also draws its window's length, uniform in ``[window_min_us,
    window_us]`` (its erosion rank, uniform in 1..15); with per-window time tests, its
    ``two_sided`` and ``floor`` bits and clip margins (:meth:`_test`). ``plan(k)`` is cached,
    so any caller sees the same set for window ``k``."""

    def __init__(self, config: PipelineConfig, seed: int, *, rate: float = 20.0,
                 mix=(1, 6, 1), thr=(-0.05, 0.25)):
        from evcollide.host.coeffs import quantise_coeffs, threshold_fx
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._cam = config_camera(config)
        self._q, self._thr = quantise_coeffs, threshold_fx
        self.rate = float(rate)
        self.mix = np.asarray(mix, dtype=np.float64) / float(np.sum(mix))
        self.thr = thr
        self._cache: dict[int, WindowCoeffs] = {}
        self.kinds: dict[int, str] = {}

    def __call__(self, k: int, t_start_us: int = 0) -> WindowCoeffs:
        k = int(k)
        while len(self._cache) <= k:
            n = len(self._cache)
            kind = ("zero", "real", "extreme")[int(self._rng.choice(3, p=self.mix))]
            thr = self._thr(self.config, float(self._rng.uniform(*self.thr)))
            if kind == "zero":
                c = WindowCoeffs(thr_fx=thr)
            elif kind == "extreme":
                fa = self.config.warp.format("a")
                c = WindowCoeffs(a=fa.raw_max, c=fa.raw_min, thr_fx=thr)
            else:
                c = self._q(self.config, self._rng.uniform(-self.rate, self.rate, 3),
                            self._cam, thr)
            cfg = self.config
            if cfg.variable_windows:
                c = replace(c, window_us=int(self._rng.integers(cfg.window_min_us,
                                                                cfg.window_us + 1)))
            if cfg.per_window_rank:
                c = replace(c, erode_rank=int(self._rng.integers(1, 16)))
            if cfg.per_window_test:
                c = replace(c, **self._test())
            self._cache[n] = c
            self.kinds[n] = kind
        return self._cache[k]

    def _test(self) -> dict:
        """A per-window time test: random ``two_sided`` and ``floor`` (when the configuration
        has a floor) bits and clip margins, each 0 half the time, the whole side one time in
        twenty (the window passes no time test), else up to about half of it."""
        cfg, rng = self.config, self._rng

        def margin(top: int) -> int:
            r = float(rng.random())
            return 0 if r < 0.5 else top if r < 0.55 else int(rng.integers(1, top // 2 + 2))
        out = {"two_sided": int(rng.integers(0, 2)),
               "floor": int(rng.integers(0, 2)) if cfg.floor_z else 0,
               "clip_left": margin(cfg.acc_width), "clip_right": margin(cfg.acc_width),
               "clip_top": margin(cfg.acc_height), "clip_bottom": margin(cfg.acc_height)}
        if cfg.edge_ref:
            out.update(self._edge())
        return out

    def _edge(self) -> dict:
        """An edge reference (configurations with ``edge_ref``): on four windows of five,
        per border a strip that leaves over the window (up to about a third of the frame,
        tilted along the border so it may grow, shrink or end there) or one that moves
        inwards; off on the fifth."""
        cfg, rng = self.config, self._rng
        one = 1 << (EDGE_D_FRAC + EDGE_D_SHIFT)
        out = {"edge_ref": int(rng.random() < 0.8)}
        for s in ("left", "right", "top", "bottom"):
            along = cfg.acc_height if s in ("left", "right") else cfg.acc_width
            across = cfg.acc_width if s in ("left", "right") else cfg.acc_height
            reach = max(2.0, across * cfg.binning / 3)
            d = float(rng.uniform(-0.2, 1.0)) * reach
            end = d + float(rng.uniform(-0.5, 0.5)) * reach
            d0 = int(round(d * one))
            out[f"edge_{s}_d0"] = d0
            out[f"edge_{s}_dd"] = int(round((end - d) * one / max(along - 1, 1)))
        return out

