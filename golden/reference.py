"""The float reference of one window: the algorithm as the dissertation describes it, in float64.

:func:`process_window` takes the events of one window and returns its images and masks
(:class:`WindowImages`). Stages, in order (docs/algorithm.md explains each and where it departs
from the published code):

1. **Warp** each event to the window start (:mod:`golden.warp`): ``pinhole`` (exact rotation
   through the intrinsics, the default), ``seed`` (the published transform) or ``none``.
2. **Round** the warped column and row to the nearest integer with :func:`numpy.rint` (half to
   even, as Python's ``round``).
3. **Drop** events that land outside the frame (``0 <= x < width``, ``0 <= y < height``), and
   count them. The published ``run.py`` clamps them to the nearest edge pixel instead; its
   timing scripts drop them. Nothing is ever clamped here.
4. **Bin** (``params.binning = b > 1``): the rounded full-resolution coordinates become
   ``(x // b, y // b)`` on a ``(height // b) x (width // b)`` grid; where the frame is not a
   multiple of ``b`` the last ``width % b`` columns / ``height % b`` rows cannot be held and
   their events are dropped and counted as out of frame (as the golden model and the RTL do).
   Binning always follows the warp at full resolution.
5. **Accumulate** per pixel the event count and the sum of ``dt = t - t_start_us`` (integer
   microseconds, exact).
6. **Score**: ``score = (time_sum / count - S / N) / window_us`` with ``N, S`` the totals of the
   stored events (event-weighted global mean, exact: the published code accumulates ``S`` in
   float32). NaN where ``count == 0``.
7. **Test** per ``params.score``: ``time`` sets a pixel iff ``count > 0`` and ``score >
   params.window_threshold(|omega_cam|)`` (the threshold fraction plus the adaptive term),
   evaluated exactly as ``time_sum * N - S * count > thr * window_us * count * N`` (integer left
   side), so ties at the threshold are decided without division rounding; ``count`` sets it
   iff ``count >= params.count_min``; ``time_and_count`` / ``time_or_count`` combine the two.
8. **Morphology**: the support filter when ``params.support`` > 0
   (:func:`golden.morphology.support3x3`), then ``params.morphology``
   (:func:`golden.morphology.apply_morphology`, the opening's erosion of rank
   ``params.erode_rank``).

Everything is vectorised over events and pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .morphology import apply_morphology, support3x3
from .params import EDGE_REF_MIN, WARPS, AlgorithmParams, floor_threshold
from .types import EVENT_DTYPE, Camera
from .warp import warp_none, warp_pinhole, warp_seed

__all__ = ["WindowImages", "process_window", "warp_window", "view_margins", "clip_mask",
           "view_fraction", "edge_depths", "edge_slopes", "edge_view"]

# Above this, the exact int64 form of the time test could overflow: fall back to float64.
_INT_LIMIT = 2 ** 62


@dataclass(frozen=True, eq=False)
class WindowImages:
    """The float reference's result for one window (H x W = the binned grid).

    - ``count``: (H, W) int64 events stored per pixel.
    - ``time_sum``: (H, W) float64 sum of ``t - t_start_us`` in microseconds of those events
      (integer valued).
    - ``score``: (H, W) float64 ``(pixel mean - global mean) / window_us``, NaN where
      ``count == 0``.
    - ``score_mask``: (H, W) bool, the per-pixel test before morphology.
    - ``mask``: (H, W) bool, after morphology.
    - ``events``: events given; ``events_in_frame``: stored after the warp;
      ``dropped_out_of_frame = events - events_in_frame``.
    - ``threshold``: the window's threshold as a fraction of the window (with the adaptive term).
    - ``global_mean_us``: ``S / N`` in microseconds after the window start (NaN if ``N == 0``).
    """

    count: np.ndarray
    time_sum: np.ndarray
    score: np.ndarray
    score_mask: np.ndarray
    mask: np.ndarray
    events: int
    events_in_frame: int
    dropped_out_of_frame: int
    threshold: float
    global_mean_us: float


def _check_events(events: np.ndarray, t_start_us: int, window_us: int) -> np.ndarray:
    if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE:
        got = getattr(events, "dtype", type(events))
        raise ValueError(f"events must be an EVENT_DTYPE array, not {got}")
    if events.ndim != 1:
        raise ValueError(f"events must be 1-D, not shape {events.shape}")
    t = events["t"]
    outside = (t < t_start_us) | (t >= t_start_us + window_us)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"events[{i}].t = {int(t[i])} us is outside the window "
                         f"[{t_start_us}, {t_start_us + window_us}) us")
    return t


def warp_window(events: np.ndarray, t_start_us: int, omega_cam, camera: Camera,
                warp: str = "pinhole", t_origin_us: int = 0,
                omega_seed=None, reference_us: int = 0,
                omega_slope=None) -> tuple[np.ndarray, np.ndarray]:
    """Warped, unrounded float64 ``(x_new, y_new)`` (column, row) of a window's events.

    ``pinhole`` uses ``dt = (t - t_start_us - reference_us) * 1e-6`` s (``reference_us``: the
    warp's reference time after the window start, ``AlgorithmParams.warp_origin_us``: 0 as
    published, ``W // 2`` for ``warp_reference="centre"``) and ``omega_cam``; ``seed`` uses
    ``t = (t - t_origin_us) * 1e-6`` s (seconds since the recording start, as published) and
    ``omega_seed`` (the raw mean gyro vector the published code feeds to Rodrigues; defaults to
    ``omega_cam``); ``none`` is the identity. ``omega_slope``: the ``pinhole`` warp's rate
    slope (rad/s^2, :func:`~evcollide.golden.warp.warp_pinhole`; ``omega_cam`` is then the
    rate at the reference time; a prototype lever that no hardware engine has).
    """
    x = events["x"].astype(np.float64)
    y = events["y"].astype(np.float64)
    if warp == "pinhole":
        dt_s = (events["t"] - np.int64(t_start_us + int(reference_us))).astype(np.float64) * 1e-6
        return warp_pinhole(x, y, dt_s, omega_cam, camera, omega_slope)
    if warp == "seed":
        t_s = (events["t"] - np.int64(t_origin_us)).astype(np.float64) * 1e-6
        omega = omega_cam if omega_seed is None else omega_seed
        return warp_seed(y, x, t_s, omega)
    if warp == "none":
        return warp_none(x, y)
    raise ValueError(f"warp must be one of {', '.join(WARPS)}, not {warp!r}")


def time_test(ts_act: np.ndarray, c_act: np.ndarray, n_tot: int, s_tot: int, thr: float,
              window_us: int, two_sided: bool = False) -> np.ndarray:
    """The time test of pixels with events (``count`` ``c_act`` > 0, integer sums of ``t -
    t_start`` ``ts_act``; window totals ``n_tot`` > 0 and ``s_tot``): ``(mean - global mean) / W
    > thr`` as ``tsum * N - S * c > thr * W * c * N`` (exact integers while they fit), or with
    ``two_sided`` also ``(global mean - mean) / W > thr`` (a prototype lever,
    host/adaptive.py)."""
    rhs = thr * window_us * c_act.astype(np.float64) * n_tot
    if s_tot * n_tot < _INT_LIMIT:
        lhs = ts_act * n_tot - s_tot * c_act  # exact integers
    else:
        lhs = ts_act.astype(np.float64) * n_tot - float(s_tot) * c_act
    ok = lhs > rhs
    if two_sided:
        ok |= -lhs > rhs
    return ok


def view_margins(t_start_us: int, window_us: int, omega_cam, camera: Camera,
                 params: AlgorithmParams, warp: str = "pinhole", t_origin_us: int = 0,
                 omega_seed=None) -> tuple[int, int, int, int]:
    """The view clip of a window (``params.clip_view``) as margins of the binned grid:
    ``(left, right, top, bottom)``, the columns and rows at each border where the time test
    passes nothing. The box in view is the largest axis-aligned box of warped coordinates
    whose scene is in the frame at the window's first and its last microsecond: the four
    frame corners at ``t_start_us`` and at ``t_start_us + window_us - 1``, warped as events
    are (:func:`warp_window`), bound it, intersected with the frame; integer full-resolution
    columns ``ceil(x_lo) .. floor(x_hi)`` (rows likewise). A grid pixel of binning ``b`` is in
    view when all its ``b x b`` pixels are. Margins lie in ``[0, grid width]`` (``[0, grid
    height]``); a box that is empty, or a warp that is not finite, gives margins that cover
    the grid. The host computes the same margins for the hardware
    (:class:`evcollide.host.coeffs.CoeffSource`), so float and golden clip alike."""
    w, h, b = int(camera.width), int(camera.height), int(params.binning)
    gw, gh = w // b, h // b
    c = np.zeros(8, dtype=EVENT_DTYPE)
    c["x"] = [0, w - 1, 0, w - 1] * 2
    c["y"] = [0, 0, h - 1, h - 1] * 2
    c["t"] = [int(t_start_us)] * 4 + [int(t_start_us) + int(window_us) - 1] * 4
    xw, yw = warp_window(c, int(t_start_us), omega_cam, camera, warp, t_origin_us, omega_seed,
                         reference_us=params.warp_origin_us)
    if not (np.all(np.isfinite(xw)) and np.all(np.isfinite(yw))):
        return gw, 0, gh, 0
    # corners: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right (+4: the last us)
    x_lo = math.ceil(max(0.0, *(float(xw[i]) for i in (0, 2, 4, 6))))
    x_hi = math.floor(min(w - 1.0, *(float(xw[i]) for i in (1, 3, 5, 7))))
    y_lo = math.ceil(max(0.0, *(float(yw[i]) for i in (0, 1, 4, 5))))
    y_hi = math.floor(min(h - 1.0, *(float(yw[i]) for i in (2, 3, 6, 7))))

    def margins(lo: int, hi: int, n: int) -> tuple[int, int]:
        first = -(-lo // b)               # ceil(lo / b): the first grid index inside
        last = (hi + 1) // b - 1          # the last grid index whose b pixels are inside
        if last < first:
            return n, 0
        return min(first, n), max(0, n - 1 - last)

    ml, mr = margins(x_lo, x_hi, gw)
    mt, mb = margins(y_lo, y_hi, gh)
    return ml, mr, mt, mb


def _unwarp(px: np.ndarray, py: np.ndarray, dt_us: np.ndarray, t_start_us: int,
            omega_cam, camera: Camera, warp: str, t_origin_us: int, omega_seed,
            reference_us: int, omega_slope, iterations: int = 4):
    """Raw positions, at ``dt_us`` after the window start, of the scene whose warped position
    is ``(px, py)``: the warp inverted by fixed-point iteration (``raw = p - (warp(raw) -
    raw)``; the displacement changes little across the pixels it moves over, so a few
    iterations reach a hundredth of a pixel at the presets' rates)."""
    if warp not in ("pinhole", "seed"):
        return px.copy(), py.copy()
    # each warp's time, as warp_window computes it from the events' integer timestamps
    t_abs = np.int64(t_start_us) + dt_us.astype(np.int64)
    dt_s = (dt_us - float(reference_us)) * 1e-6
    t_s = (t_abs - np.int64(t_origin_us)).astype(np.float64) * 1e-6
    omega = omega_cam if omega_seed is None else omega_seed
    rx, ry = px.copy(), py.copy()
    for _ in range(iterations):
        if warp == "pinhole":
            wx, wy = warp_pinhole(rx, ry, dt_s, omega_cam, camera, omega_slope)
        else:
            wx, wy = warp_seed(ry, rx, t_s, omega)
        rx = rx - (wx - px)
        ry = ry - (wy - py)
    return rx, ry


def view_fraction(t_start_us: int, window_us: int, omega_cam, camera: Camera,
                  params: AlgorithmParams, warp: str = "pinhole", t_origin_us: int = 0,
                  omega_seed=None, omega_slope=None, pixels=None, steps: int = 12):
    """The edge reference's view interval (``params.edge_ref``) of grid pixels: ``(t_in,
    t_out)`` in microseconds after the window start, the part of the window in which the
    scene at the pixel's warped position is in the frame. A grid pixel of binning ``b`` is in
    view when all four corner pixels of its ``b x b`` block are, each as an event is
    (rounded into ``[0, width) x [0, height)``). The scene is in view at the warp's reference
    time (the warp is the identity there); ``t_out`` is the first time after it, and ``t_in``
    the last before it, at which it is out, found by bisection (``steps`` halvings of
    the window, about 5 us at 20 ms; the view is taken as one interval: a window turns the
    camera by a few degrees). ``pixels``: flat grid indices (default every pixel). Returns
    float64 arrays ``(t_in, t_out)`` of ``pixels``' shape."""
    w, h, b = int(camera.width), int(camera.height), int(params.binning)
    gw = w // b
    idx = np.arange((h // b) * gw) if pixels is None else np.asarray(pixels, dtype=np.int64)
    gx, gy = idx % gw, idx // gw
    ref = float(params.warp_origin_us)
    omega = np.asarray(omega_cam, dtype=np.float64).reshape(3)

    corners = sorted({(0, 0), (b - 1, 0), (0, b - 1), (b - 1, b - 1)})   # one when b is 1

    def in_view(t_us: np.ndarray) -> np.ndarray:
        ok = np.ones(idx.size, dtype=bool)
        for ox, oy in corners:
            rx, ry = _unwarp((gx * b + ox).astype(np.float64), (gy * b + oy).astype(np.float64),
                             t_us, t_start_us, omega, camera, warp, t_origin_us, omega_seed,
                             ref, omega_slope)
            with np.errstate(invalid="ignore"):
                ok &= (np.rint(rx) >= 0) & (np.rint(rx) < w) & (np.rint(ry) >= 0) \
                    & (np.rint(ry) < h)
        return ok

    def boundary(inside_t: float, outside_t: float) -> np.ndarray:
        """Per pixel the time between ``inside_t`` (in view) and ``outside_t`` where the
        scene leaves the view; ``outside_t`` itself where it is still in view there."""
        good = np.full(idx.size, inside_t)
        edge = np.full(idx.size, outside_t)
        out_at_end = ~in_view(edge)
        for _ in range(steps):
            mid = (good + edge) / 2
            ok = in_view(mid)
            good = np.where(ok, mid, good)
            edge = np.where(ok, edge, mid)
        return np.where(out_at_end, (good + edge) / 2, outside_t)

    last = float(window_us) - 1.0
    t_out = boundary(ref, last) if ref < last else np.full(idx.size, last)
    t_in = boundary(ref, 0.0) if ref > 0 else np.zeros(idx.size)
    return t_in, t_out


#: The edge reference's depth ``D`` is measured at this fraction of the window
#: (:func:`edge_slopes`).
EDGE_SPAN_AT = 0.75


def edge_depths(window_us: int, omega_cam, camera: Camera, params: AlgorithmParams,
                warp: str = "pinhole", span_at: float = EDGE_SPAN_AT) -> dict:
    """The edge reference's depth ``D`` per border of a window, in pixels, as the line along
    the border that the hardware steps along: ``{side: (D at the first grid place, D at the
    last)}`` for ``side`` in left, right, top, bottom (``(0, 0)`` where it cannot be placed).
    ``D`` is how far in from the border the scene lies that reaches it at the window's last
    microsecond, taken as 4/3 of the depth of the scene that reaches it at 3/4 of the window
    (``span_at``, default ``EDGE_SPAN_AT``): the warp of the border's two end pixels at that
    time (as events are warped), measured from the border (0 or less where the scene moves
    inwards). The pinhole flow slows towards the frame's centre, so the exit is not quite
    linear in the depth; the line through the exit at 3/4 fits the strip's pixels in view for
    1/2 to 1 of the window (the only ones tested) twice as closely as the line through the
    exit at the end (docs/fixed-point.md). ``D`` is taken linear along the border (the
    pinhole flow's component across a border is nearly linear along it), as a function of
    where along it that scene lies *at the window start*, the frame the pixels are tested
    in: the line through the two warped end pixels. (Indexed by the border pixels' own place
    instead, a roll, which moves the scene along the border as it leaves, gets levels one
    off in most of the strip.) A pixel ``d`` pixels from the border then leaves after ``u =
    (d + 1/2) / D`` of the window, the line through the border's exit at the start and the
    scene at ``D`` leaving at the end (:func:`edge_view`). The warp reference must be the
    window start (every warped pixel is in view then)."""
    w, h, b = int(camera.width), int(camera.height), int(params.binning)
    omega = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    out = {}
    for side in ("left", "right", "top", "bottom"):
        n = h if side in ("left", "right") else w
        along = np.array([0.0, n - 1.0])
        if side in ("left", "right"):
            px = np.full(2, 0.0 if side == "left" else w - 1.0)
            py = along
        else:
            px = along
            py = np.full(2, 0.0 if side == "top" else h - 1.0)
        ev = np.zeros(2, dtype=EVENT_DTYPE)
        # the scene that reaches the border at span_at of the window, its depth scaled to
        # the whole window (where the strip's tests are decided: see the docstring)
        t_at = int(round(span_at * (int(window_us) - 1)))
        ev["x"], ev["y"], ev["t"] = px.astype(np.int64), py.astype(np.int64), t_at
        xw, yw = warp_window(ev, 0, omega, camera, warp)
        move = {"left": xw - px, "right": px - xw, "top": yw - py,
                "bottom": py - yw}[side] * ((int(window_us) - 1) / max(t_at, 1))
        place = yw if side in ("left", "right") else xw      # where that scene is at the start
        grid = n // b
        ends = (0.0, 0.0)
        if np.isfinite(move).all() and np.isfinite(place).all() and place[1] - place[0] > 0.5:
            slope = (move[1] - move[0]) / (place[1] - place[0])
            e = move[0] + slope * (np.array([0.0, (grid - 1) * b]) - place[0])
            ends = (float(e[0]), float(e[1]))
        out[side] = ends
    return out


def edge_slopes(window_us: int, omega_cam, camera: Camera, params: AlgorithmParams,
                warp: str = "pinhole", span_at: float = EDGE_SPAN_AT) -> dict:
    """The hardware's edge reference of a window (``WindowCoeffs`` fields
    ``edge_{left,right,top,bottom}_{d0,dd}``, :data:`evcollide.golden.config.EDGE_NAMES`),
    computed by the host as it computes the clip's margins: the lines of
    :func:`edge_depths` as ``d0`` (``D`` at the border's first grid row or column) and ``dd``
    (its change per grid step) with ``EDGE_D_FRAC + EDGE_D_SHIFT`` fraction bits
    (:meth:`evcollide.golden.model.Scanner.edge_level`). Both ends are clamped into the
    fields' range with room for ``dd``'s rounding (``n - 1`` steps of at most half a unit),
    so the line the hardware steps along stays in range to the far end
    (``PipelineConfig.check_coeffs``)."""
    from .config import EDGE_D_FRAC, EDGE_D_SHIFT, EDGE_FIELD_MAX
    w, h, b = int(camera.width), int(camera.height), int(params.binning)
    scale = float(1 << (EDGE_D_FRAC + EDGE_D_SHIFT))
    top = EDGE_FIELD_MAX - 1
    out = {}
    for side, ends in edge_depths(window_us, omega_cam, camera, params, warp,
                                  span_at).items():
        grid = (h if side in ("left", "right") else w) // b
        lim = top - grid
        d0, d1 = (int(min(max(round(v * scale), -lim), lim)) for v in ends)
        out[f"edge_{side}_d0"] = d0
        dd = int(round((d1 - d0) / max(grid - 1, 1)))
        out[f"edge_{side}_dd"] = min(max(dd, -top - 1), top)     # (frames under 3 px)
    return out


def edge_view(depths: dict, shape: tuple[int, int], binning: int, pixels) -> np.ndarray:
    """The edge reference's view fraction ``u`` of grid ``pixels`` (flat indices of a
    ``shape`` (rows, columns) grid of binning ``binning``) from the borders' depth lines
    ``depths`` (:func:`edge_depths`): per border, with the pixel's distance ``d`` from it in
    grid units and ``D`` the line's value at its place along it, ``u = (b d + 1/2) / D``
    where ``D > 0`` and that is below 1; the smallest over the borders, 1 where it leaves by
    none. This is the hardware's form in float (the golden model rounds ``D`` to
    ``EDGE_D_FRAC`` bits and ``1 - u`` to steps of ``1 / EDGE_LEVELS``)."""
    gh, gw = shape
    b = int(binning)
    idx = np.asarray(pixels, dtype=np.int64)
    col, row = idx % gw, idx // gw
    u = np.ones(idx.shape)
    for side, d, a, grid in (("left", col, row, gh), ("right", gw - 1 - col, row, gh),
                             ("top", row, col, gw), ("bottom", gh - 1 - row, col, gw)):
        e0, e1 = depths[side]
        disp = e0 + (e1 - e0) * a / max(grid - 1, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            uk = np.where(disp > 0, (b * d + 0.5) / np.where(disp > 0, disp, 1.0), 1.0)
        u = np.minimum(u, uk)
    return u


def clip_mask(shape: tuple[int, int], margins: tuple[int, int, int, int]) -> np.ndarray:
    """The bool mask of a ``shape`` grid that the view clip's ``margins`` (:func:`view_margins`)
    leave in view."""
    gh, gw = shape
    left, right, top, bottom = (int(v) for v in margins)
    keep = np.zeros((gh, gw), dtype=bool)
    keep[top:max(top, gh - bottom), left:max(left, gw - right)] = True
    return keep


def _edge_test(time_ok, keep, act, c_act, ts_act, g_mean, thr, t_start_us, window_us, omega,
               camera, params, warp, t_origin_us, omega_seed, slope) -> None:
    """The edge reference (``params.edge_ref``): sets ``time_ok`` (in place) of the pixels
    with events outside the clip box ``keep`` that are in view for at least ``EDGE_REF_MIN``
    of the window and whose mean lies the threshold, scaled by that fraction ``u``, after
    (or, two-sided, before) the middle of their view interval shifted as the global mean is
    from the window's middle."""
    sel = ~keep.reshape(-1)[act]
    if not np.any(sel):
        return
    pix = act[sel]
    if params.edge_form == "exact":
        t_in, t_out = view_fraction(t_start_us, window_us, omega, camera, params, warp,
                                    t_origin_us, omega_seed, slope, pixels=pix)
        u = (t_out - t_in + 1.0) / window_us       # inclusive microseconds, 1 in full view
    else:
        # the hardware's form: the interval [0, u W) from the borders' depth lines
        u = edge_view(edge_depths(window_us, omega, camera, params, warp), keep.shape,
                      params.binning, pix)
        t_in, t_out = np.zeros(u.shape), u * window_us - 1.0
    c = c_act[sel]
    thr_c = floor_threshold(thr, c, params.floor_z)      # thr everywhere when z is 0
    ref = (t_in + t_out) / 2 + (g_mean - (window_us - 1) / 2)
    d = (ts_act[sel] / c - ref) / (u * window_us)
    ok = d > thr_c
    if params.two_sided:
        ok |= -d > thr_c
    flat = time_ok.reshape(-1)
    flat[pix] = ok & (u >= EDGE_REF_MIN)


def process_window(events: np.ndarray, t_start_us: int, omega_cam, camera: Camera,
                   params: AlgorithmParams, warp: str = "pinhole", t_origin_us: int = 0,
                   omega_seed=None, omega_slope=None) -> WindowImages:
    """Run the float reference on one window (see the module docstring for the stages).

    - ``events``: EVENT_DTYPE array, every ``t`` in ``[t_start_us, t_start_us + window_us)``
      (else ValueError naming the first offending index); any order.
    - ``omega_cam``: (3,) the window's angular velocity in the camera frame, rad/s (used by the
      ``pinhole`` warp and by the adaptive threshold, ``|omega_cam|``).
    - ``camera``: frame size (and intrinsics for ``pinhole``).
    - ``warp``, ``t_origin_us``, ``omega_seed``: see :func:`warp_window`.
    - ``omega_slope``: None, or (3,) rad/s^2: the ``pinhole`` warp takes the rate as linear in
      time, ``omega_cam`` (the window's mean) at the window's centre, and this slope (a
      prototype lever: host.adaptive's ``--motion-slope``; the threshold still uses
      ``|omega_cam|``).

    A window with no event in the frame gives zero ``count`` / ``time_sum``, an all-NaN
    ``score`` and empty masks.
    """
    t_start_us = int(t_start_us)
    window_us = int(params.window_us)
    t = _check_events(events, t_start_us, window_us)
    width, height, b = int(camera.width), int(camera.height), int(params.binning)
    gw, gh = width // b, height // b
    cover_w, cover_h = gw * b, gh * b  # a remainder that binning cannot hold is dropped
    omega = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    thr = params.window_threshold(float(np.linalg.norm(omega)))

    slope = None
    w_ref = omega
    if omega_slope is not None and warp == "pinhole":
        slope = np.asarray(omega_slope, dtype=np.float64).reshape(3)
        # the mean of a linear rate is its value at the centre
        w_ref = omega + slope * ((int(params.warp_origin_us) - window_us / 2) * 1e-6)
    xw, yw = warp_window(events, t_start_us, w_ref, camera, warp, t_origin_us, omega_seed,
                         reference_us=params.warp_origin_us, omega_slope=slope)
    with np.errstate(invalid="ignore"):
        xr = np.rint(xw)
        yr = np.rint(yw)
        inside = (xr >= 0) & (xr < cover_w) & (yr >= 0) & (yr < cover_h)  # NaN -> False
    n_in = int(np.count_nonzero(inside))
    xi = xr[inside].astype(np.int64) // b
    yi = yr[inside].astype(np.int64) // b
    dt = t[inside] - np.int64(t_start_us)

    addr = yi * gw + xi
    npix = gh * gw
    count_flat = np.bincount(addr, minlength=npix).astype(np.int64, copy=False)
    # bincount sums in float64, exact here: every partial sum is an integer below
    # count * window_us, far under 2**53.
    tsum_flat = np.bincount(addr, weights=dt.astype(np.float64), minlength=npix)
    count = count_flat.reshape(gh, gw)

    # Per-pixel arithmetic only on the pixels that hold events (a few % of an HD frame).
    act = np.flatnonzero(count_flat > 0)
    c_act = count_flat[act]
    ts_act = tsum_flat[act].astype(np.int64)
    n_tot = n_in
    s_tot = int(dt.sum())
    score = np.full(npix, np.nan)
    time_flat = np.zeros(npix, dtype=bool)
    if n_tot:
        g_mean = s_tot / n_tot
        score[act] = (ts_act / c_act - g_mean) / window_us
        thr_act = floor_threshold(thr, c_act, params.floor_z) if params.floor_z else thr
        time_flat[act] = time_test(ts_act, c_act, n_tot, s_tot, thr_act, window_us,
                                   params.two_sided)
    else:
        g_mean = float("nan")
    score = score.reshape(gh, gw)
    time_ok = time_flat.reshape(gh, gw)
    if params.clip_view:
        keep = clip_mask((gh, gw), view_margins(t_start_us, window_us, omega, camera,
                                                params, warp, t_origin_us, omega_seed))
        time_ok &= keep
        if params.edge_ref and n_tot:
            _edge_test(time_ok, keep, act, c_act, ts_act, g_mean, thr, t_start_us, window_us,
                       w_ref, camera, params, warp, t_origin_us, omega_seed, slope)
    count_ok = count >= int(params.count_min)
    if params.score == "time":
        score_mask = time_ok
    elif params.score == "count":
        score_mask = count_ok
    elif params.score == "time_and_count":
        score_mask = time_ok & count_ok
    else:  # time_or_count (AlgorithmParams validates the name)
        score_mask = time_ok | count_ok
    mask = apply_morphology(support3x3(score_mask, params.support), params.morphology,
                            params.erode_rank)
    return WindowImages(count=count, time_sum=tsum_flat.reshape(gh, gw), score=score,
                        score_mask=score_mask, mask=mask, events=int(events.shape[0]),
                        events_in_frame=n_in, dropped_out_of_frame=int(events.shape[0]) - n_in,
                        threshold=float(thr), global_mean_us=float(g_mean))
