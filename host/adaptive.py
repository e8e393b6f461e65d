"""Adaptive time window (the dissertation's future work, section 6.2.1.1), host side.

Definition (docs/evaluation.md): windows start on a grid of ``quantum_us`` from the recording's
origin and their lengths are multiples of it. The first window is ``first_us`` long; after
window k (length ``W_k``, ``N_k`` events) the next one is

    ``W_{k+1} = clip(quantum * round(target * W_k / max(N_k, 1) / quantum), min_us, max_us)``

i.e. the length that would have held ``target`` events at window k's event rate. The rule is
causal: window k+1's length is known when it starts, so the hardware can be given it (and its
time constant) together with the window's warp coefficients, one window ahead. Busy scenes (a
rotating camera, many objects) get short windows, quiet ones long windows.

:func:`iter_adaptive_windows` builds these windows from the fixed ``quantum_us`` windows of
:func:`evcollide.host.windows.iter_windows` by concatenation, so ordering, reordering limits and
error messages are those of the fixed windowing.

**Ego-motion modes (a hardware-request prototype, float engine only).** No single profile of
the hardware's levers serves a still and a rotating camera (docs/evaluation.md, "Two
regimes"): the still camera needs 50 ms windows and the count mask, the rotating one short
windows, the time test warped to the window start and a sparser-tolerant erosion. With
:class:`MotionModes` the host picks each window's profile from the IMU *before* the window
starts (causal: the mean rate over ``lookback_us`` before it): below ``switch_rad_s`` the main
(still) profile, from it the ``moving`` profile, whose erosion may be a "k of 16" rank erosion
(:func:`rank_erode4x4`; 16 is the 4x4 erosion of today). :func:`run_modes` runs a recording
that way. It needs, in hardware, a per-window window length and warp reference and a rank
erosion (or a per-window ``count_min``): docs/evaluation.md, "Future hardware levers".

Two more levers of the moving mode (same status: prototype, float engine):

- ``two_sided``: the time test passes a pixel whose mean time lies ``thr`` *before* the
  global mean as well as after it (:func:`time_test`). Under rotation an object marks the band
  it entered (late events) and the band it left (early events): together they span its path,
  where one side marks only the arrival.
- ``clip_view``: the time test only inside the part of the (start-warped) frame still in view at
  the window's end (:func:`end_view_box`): scene that leaves the view during the window holds
  only early events and would pass the two-sided test along the leaving border. In hardware
  four per-window bounds with the coefficients, compared in the scanner.
- ``z``: a significance floor on the threshold (:func:`time_test`): a pixel with ``c`` events
  must pass ``max(thr, z / sqrt(12 c))``. The mean of ``c`` times spread uniformly over the
  window (a compensated background pixel) scatters by ``1 / sqrt(12 c)`` window lengths about
  the middle, so a fixed threshold passes a large share of the pixels with few events; the
  floor asks each pixel for ``z`` standard deviations of that scatter. In hardware a table of
  ``W * max(thr, z / sqrt(12 c))`` per count, loaded per window, in place of one threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from evcollide.golden.morphology import rank_erode4x4
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.windows import Window

__all__ = ["AdaptiveWindow", "iter_adaptive_windows", "rank_erode4x4", "rank_open4x4",
           "MotionModes", "iter_mode_windows", "iter_profile_windows", "profile_modes",
           "profile_quantum_us",
           "run_modes", "hardware_modes_error", "time_test", "end_view_box"]


@dataclass(frozen=True)
class AdaptiveWindow:
    """The rule's parameters, microseconds and events. ``min_us`` is also the quantum."""

    target_events: int
    first_us: int = 10_000
    min_us: int = 2_500
    max_us: int = 50_000

    def __post_init__(self):
        if int(self.target_events) < 1:
            raise ValueError(f"target_events must be >= 1, not {self.target_events!r}")
        if not 0 < int(self.min_us) <= int(self.max_us):
            raise ValueError(f"need 0 < min_us <= max_us, not {self.min_us}, {self.max_us}")
        if self.first_us % self.min_us or self.max_us % self.min_us:
            raise ValueError(f"first_us {self.first_us} and max_us {self.max_us} must be "
                             f"multiples of min_us {self.min_us}")
        if not self.min_us <= self.first_us <= self.max_us:
            raise ValueError(f"first_us {self.first_us} must lie in [min_us, max_us]")

    @property
    def quantum_us(self) -> int:
        return int(self.min_us)

    def next_length(self, length_us: int, events: int) -> int:
        """``W_{k+1}`` from ``W_k = length_us`` and ``N_k = events``."""
        q = self.quantum_us
        want = float(self.target_events) * float(length_us) / max(int(events), 1)
        w = q * int(np.floor(want / q + 0.5))
        return int(min(max(w, self.min_us), self.max_us))


def iter_adaptive_windows(fine: Iterable[Window], rule: AdaptiveWindow) -> Iterator[Window]:
    """Concatenate consecutive ``rule.quantum_us`` windows (``fine``, from ``iter_windows``)
    into adaptive windows, numbered from 0. The last window keeps its nominal length even
    when the recording ends inside it."""
    q = rule.quantum_us
    need = rule.first_us // q
    buf: list[Window] = []
    index = 0
    for fw in fine:
        buf.append(fw)
        if len(buf) < need:
            continue
        ev = np.concatenate([b.events for b in buf]) if len(buf) > 1 else buf[0].events
        win = Window(index, buf[0].t_start_us, buf[0].t_start_us + need * q, ev)
        yield win
        need = rule.next_length(need * q, int(ev.shape[0])) // q
        buf = []
        index += 1
    if buf:
        parts = [b.events for b in buf]
        ev = np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)
        yield Window(index, buf[0].t_start_us, buf[0].t_start_us + need * q, ev)


# ----------------------------------------------------------------------------- ego-motion modes


def rank_open4x4(m: np.ndarray, k: int, close_first: bool = False) -> np.ndarray:
    """The opening with the rank-``k`` erosion (:func:`evcollide.golden.morphology.rank_erode4x4`),
    after the 4x4 closing when ``close_first`` (``close_open``). ``k = 16`` equals ``open4x4`` /
    ``close_open``."""
    from evcollide.golden.morphology import apply_morphology
    return apply_morphology(np.asarray(m, dtype=bool), "close_open" if close_first else "open",
                            k)


@dataclass(frozen=True)
class MotionModes:
    """Per-window choice between the main (still) profile and ``moving``.

    A window starting at ``t`` is *moving* iff the camera-frame rate averaged over
    ``[t - lookback_us, t)`` (the first window: its first ``lookback_us``) is at least
    ``switch_rad_s``. ``rank``: erosion rank of the moving mode (16 = the 4x4 erosion of
    ``moving.morphology``; below 16 the rank erosion of :func:`rank_open4x4`, with the closing
    first when ``moving.morphology`` is ``close_open``). ``two_sided`` and ``clip_view``: the
    moving mode's time test (module docstring). ``slope``: the moving mode's ``pinhole`` warp
    takes the rate as linear over the window, its slope from the means of the two halves
    (:func:`window_slope`)."""

    moving: AlgorithmParams
    switch_rad_s: float = 0.04
    rank: int = 16
    lookback_us: int = 10_000
    two_sided: bool = False
    clip_view: bool = False
    slope: bool = False
    z: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(float(self.switch_rad_s)) and float(self.switch_rad_s) >= 0):
            raise ValueError(f"switch_rad_s must be >= 0, not {self.switch_rad_s!r}")
        if isinstance(self.rank, bool) or int(self.rank) != self.rank \
                or not 1 <= int(self.rank) <= 16:
            raise ValueError(f"rank must be an integer in 1..16, not {self.rank!r}")
        if int(self.lookback_us) <= 0:
            raise ValueError(f"lookback_us must be positive, not {self.lookback_us!r}")
        for name in ("two_sided", "clip_view", "slope"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, not {getattr(self, name)!r}")
        if isinstance(self.z, bool) or not (math.isfinite(float(self.z)) and float(self.z) >= 0):
            raise ValueError(f"z must be a number >= 0, not {self.z!r}")

    @property
    def retests(self) -> bool:
        """The moving mode recomputes the engine's score mask (a two-sided, clipped or
        floored test)."""
        return self.two_sided or self.clip_view or float(self.z) > 0

    def quantum_us(self, still: AlgorithmParams) -> int:
        """The window grid: the gcd of both window lengths."""
        return math.gcd(int(still.window_us), int(self.moving.window_us))

    def is_moving(self, omega_fn: Callable[[int, int], np.ndarray], t_us: int,
                  t_origin_us: int) -> bool:
        lo = int(t_us) - int(self.lookback_us)
        if lo < t_origin_us:
            lo = int(t_origin_us)
        w = np.asarray(omega_fn(lo, lo + int(self.lookback_us)), dtype=np.float64)
        return float(np.linalg.norm(w)) >= float(self.switch_rad_s)


def window_slope(omega_fn: Callable[[int, int], np.ndarray], t_start_us: int,
                 t_end_us: int) -> np.ndarray:
    """The rate's slope over a window in rad/s^2: the mean of its second half less the mean
    of its first, over the half window between their centres."""
    mid = (int(t_start_us) + int(t_end_us)) // 2
    a = np.asarray(omega_fn(int(t_start_us), mid), dtype=np.float64)
    b = np.asarray(omega_fn(mid, int(t_end_us)), dtype=np.float64)
    return (b - a) / ((int(t_end_us) - int(t_start_us)) / 2 * 1e-6)


def time_test(count: np.ndarray, time_sum: np.ndarray, thr: float, window_us: int,
              two_sided: bool = False, z: float = 0.0) -> np.ndarray:
    """The float reference's time test (:func:`evcollide.golden.reference.time_test`) on a
    window's ``count`` and ``time_sum`` images (sums of ``t - t_start`` in us): a pixel with
    events passes when ``(mean - global mean) / W > thr``, or, ``two_sided``, also when
    ``(global mean - mean) / W > thr``. With ``z > 0`` a pixel with ``c`` events is tested
    against ``max(thr, z / sqrt(12 c))`` instead of ``thr`` (the significance floor of the
    module docstring). An empty window passes nothing."""
    from evcollide.golden.reference import time_test as reference_test
    c = np.asarray(count).astype(np.int64)
    ts = np.rint(np.asarray(time_sum, dtype=np.float64)).astype(np.int64)
    ok = np.zeros(c.shape, dtype=bool)
    n_tot, s_tot = int(c.sum()), int(ts.sum())
    if n_tot == 0:
        return ok
    act = c > 0
    if float(z) <= 0:
        ok[act] = reference_test(ts[act], c[act], n_tot, s_tot, float(thr), int(window_us),
                                 two_sided)
        return ok
    # one reference test per distinct count: the floor is a threshold per count
    for n in np.unique(c[act]):
        sel = c == n
        t_n = max(float(thr), float(z) / math.sqrt(12.0 * int(n)))
        ok[sel] = reference_test(ts[sel], c[sel], n_tot, s_tot, t_n, int(window_us), two_sided)
    return ok


def end_view_box(t_start_us: int, t_end_us: int, omega_cam, camera, params: AlgorithmParams,
                 warp: str = "pinhole", t_origin_us: int = 0, omega_seed=None
                 ) -> tuple[float, float, float, float]:
    """``(x_lo, x_hi, y_lo, y_hi)``: the largest axis-aligned box of warped coordinates whose
    scene is in view both at the warp's reference and at the window's last microsecond (the
    four frame corners at ``t_end - 1``, warped as events are, bound it; intersected with the
    frame). With no rotation it is the whole frame."""
    from evcollide.golden.reference import warp_window
    w, h = int(camera.width), int(camera.height)
    c = np.zeros(4, dtype=EVENT_DTYPE)
    c["x"] = [0, w - 1, 0, w - 1]
    c["y"] = [0, 0, h - 1, h - 1]
    c["t"] = int(t_end_us) - 1
    xw, yw = warp_window(c, int(t_start_us), omega_cam, camera, warp, t_origin_us, omega_seed,
                         reference_us=params.warp_origin_us)
    return (max(xw[0], xw[2], 0.0), min(xw[1], xw[3], w - 1.0),
            max(yw[0], yw[1], 0.0), min(yw[2], yw[3], h - 1.0))


def iter_mode_windows(fine: Iterable[Window], still: AlgorithmParams, modes: MotionModes,
                      omega_fn: Callable[[int, int], np.ndarray]
                      ) -> Iterator[tuple[Window, bool]]:
    """Windows of the two modes from the quantum windows ``fine`` (``iter_windows`` with
    ``modes.quantum_us(still)``): ``(window, moving)``, numbered from 0; each window's mode is
    decided at its start by :meth:`MotionModes.is_moving`. The last window keeps its nominal
    length even when the recording ends inside it."""
    return _two_length_windows(fine, modes.quantum_us(still), int(still.window_us),
                               int(modes.moving.window_us),
                               lambda t, t0: modes.is_moving(omega_fn, t, t0))


def profile_quantum_us(params: AlgorithmParams) -> int:
    """The window grid of a profile with ego-motion modes: the gcd of its two lengths."""
    return math.gcd(*params.window_lengths)


def profile_modes(params: AlgorithmParams) -> MotionModes:
    """The :class:`MotionModes` of a profile with ego-motion modes: its rotating mode, switch
    and lookback (the one mode decision every path makes: windows, the board's coefficient
    source, the RTL's word path)."""
    return MotionModes(params.for_mode(True), float(params.motion_switch_rad_s),
                       lookback_us=int(params.motion_lookback_us))


def iter_profile_windows(fine: Iterable[Window], params: AlgorithmParams,
                         omega_fn: Callable[[int, int], np.ndarray]
                         ) -> Iterator[tuple[Window, bool]]:
    """The windows of a profile with ego-motion modes (``params.has_modes``) from the
    quantum windows ``fine`` (``iter_windows`` with :func:`profile_quantum_us`):
    ``(window, moving)``. A window is rotating when the camera-frame rate averaged over the
    ``motion_lookback_us`` before its start (window 0: its first ``motion_lookback_us``) is
    at least ``motion_switch_rad_s``: a causal choice, made before the window starts, which
    the host sends to the hardware with the window's coefficients (its length)."""
    modes = profile_modes(params)
    return _two_length_windows(fine, profile_quantum_us(params), int(params.window_us),
                               int(params.moving_window_us),
                               lambda t, t0: modes.is_moving(omega_fn, t, t0))


def _two_length_windows(fine, q: int, still_us: int, moving_us: int, decide
                        ) -> Iterator[tuple[Window, bool]]:
    buf: list[Window] = []
    need = 0
    moving = False
    index = 0
    t_origin = None
    for fw in fine:
        if t_origin is None:
            t_origin = fw.t_start_us
        if not buf:
            moving = bool(decide(fw.t_start_us, t_origin))
            need = (moving_us if moving else still_us) // q
        buf.append(fw)
        if len(buf) < need:
            continue
        ev = np.concatenate([b.events for b in buf]) if len(buf) > 1 else buf[0].events
        yield Window(index, buf[0].t_start_us, buf[0].t_start_us + need * q, ev), moving
        buf = []
        index += 1
    if buf:
        ev = np.concatenate([b.events for b in buf])
        yield Window(index, buf[0].t_start_us, buf[0].t_start_us + need * q, ev), moving


def hardware_modes_error(still: AlgorithmParams, modes: MotionModes) -> str | None:
    """Why the hardware cannot run ``modes`` (None when it can): it takes each window's
    length and threshold with the coefficients, and nothing else per window, so both modes
    must share the score test, ``count_min``, the mask chain (support, morphology, the
    opening's erosion rank), binning and the warp reference; the moving mode's extra tests
    (two-sided, clip, floor, slope) have no hardware."""
    mv = modes.moving
    rank = int(modes.rank) if int(modes.rank) < 16 else int(mv.erode_rank)
    for name, a, b in (("score", still.score, mv.score), ("count_min", still.count_min,
                                                          mv.count_min),
                       ("morphology", still.morphology, mv.morphology),
                       ("support", still.support, mv.support),
                       ("erode_rank", still.erode_rank, rank),
                       ("binning", still.binning, mv.binning),
                       ("warp_reference", still.warp_reference, mv.warp_reference)):
        if a != b:
            return f"both modes need the same {name} (still {a!r}, rotating {b!r})"
    if modes.retests or modes.slope:
        return "the two-sided test, the view clip, the floor and the slope have no hardware"
    return None


def run_modes(rec, camera, omega, still: AlgorithmParams, modes: MotionModes, warp: str =
              "pinhole", cluster_method: str = "fast", chunks=None, event_filter=None,
              engine: str = "float"):
    """Run ``rec`` each window in its mode (see the module docstring); yields
    ``WindowOutput`` with detections and ``extra["mode"]`` (``still`` or ``moving``) and
    ``extra["params"]`` (the window's AlgorithmParams). ``omega``: an
    :class:`~evcollide.host.pipeline.OmegaSource` (its ``camera_omega`` gives both the
    window's warp rate and the causal mode decision). ``engine``: ``float`` (the
    prototype, every lever) or ``golden``: the bit-exact model of the hardware, one pipeline
    with per-window lengths (:attr:`PipelineConfig.window_min_us`) given each window's length
    and its mode's threshold with its coefficients (:func:`hardware_modes_error` says what
    it cannot run)."""
    from evcollide.host.cluster import cluster_mask
    from evcollide.host.engines import FloatEngine
    from evcollide.host.pipeline import frame_checked
    from evcollide.host.windows import WindowStats, iter_windows
    if still.binning != 1 or modes.moving.binning != 1:
        raise ValueError("run_modes: binning must be 1 in both modes")
    stats = WindowStats()
    src = chunks if chunks is not None else rec.chunks()
    src = frame_checked(src, camera.width, camera.height, rec.where)
    q = modes.quantum_us(still)
    fine = iter_windows(src, q, source=str(rec.path), origin_kind=rec.origin_kind, where=rec.where,
                        stats=stats)
    from evcollide.golden.morphology import apply_morphology
    rank = int(modes.rank)
    if engine == "golden":
        from evcollide.host.engines import GoldenEngine
        why = hardware_modes_error(still, modes)
        if why is not None:
            raise ValueError(f"run_modes: the golden engine cannot run these modes: {why}")
        lengths = (int(still.window_us), int(modes.moving.window_us))
        hw = GoldenEngine(still.replace(window_us=max(lengths)), camera, warp,
                          window_min_us=min(lengths))
        rank, own_morphology = 16, False
        engines = {False: hw, True: hw}
    elif engine == "float":
        own_morphology = rank < 16 or modes.retests
        moving_run = modes.moving.replace(morphology="none") if own_morphology \
            else modes.moving
        engines = {False: FloatEngine(still, camera, warp),
                   True: FloatEngine(moving_run, camera, warp)}
    else:
        raise ValueError(f"run_modes: engine must be float or golden, not {engine!r}")
    t_origin = None
    for win, moving in iter_mode_windows(fine, still, modes, omega.camera_omega):
        if t_origin is None:
            t_origin = stats.t_origin_us
        if event_filter is not None:
            win = Window(win.index, win.t_start_us, win.t_end_us, event_filter(win.events))
        params = modes.moving if moving else still
        om = omega.camera_omega(win.t_start_us, win.t_end_us)
        seed = omega.seed_omega(win.t_start_us, win.t_end_us) if warp == "seed" else None
        slope = window_slope(omega.camera_omega, win.t_start_us, win.t_end_us) \
            if moving and modes.slope and warp == "pinhole" else None
        if engine == "golden":
            out = hw.process(win, om, t_origin_us=t_origin, params=params)
        else:
            out = engines[moving].process(win, om, t_origin_us=t_origin, omega_seed=seed,
                                          omega_slope=slope)
        if moving and modes.retests:
            mp = modes.moving
            sm = time_test(out.count, out.time_sum, out.extra["threshold"], mp.window_us,
                           modes.two_sided, modes.z)
            if mp.score in ("count", "time_and_count", "time_or_count"):
                c_ok = out.count >= int(mp.count_min)
                sm = {"count": c_ok, "time_and_count": sm & c_ok,
                      "time_or_count": sm | c_ok}[mp.score]
            if modes.clip_view and mp.score != "count":
                x_lo, x_hi, y_lo, y_hi = end_view_box(win.t_start_us, win.t_end_us, om, camera,
                                                      mp, warp, t_origin, seed)
                xs = np.arange(sm.shape[1])
                ys = np.arange(sm.shape[0])
                sm = sm & (((ys >= y_lo) & (ys <= y_hi))[:, None]
                           & ((xs >= x_lo) & (xs <= x_hi))[None, :])
            out.score_mask = sm
        if moving and rank < 16:
            out.mask = rank_open4x4(out.score_mask, rank,
                                    close_first=modes.moving.morphology == "close_open")
        elif moving and own_morphology:
            out.mask = apply_morphology(out.score_mask, modes.moving.morphology)
        out.detections = cluster_mask(out.mask, eps=params.eps, min_samples=params.min_samples,
                                      min_extent=params.min_extent, method=cluster_method)
        out.omega = om
        out.extra["mode"] = "moving" if moving else "still"
        out.extra["params"] = params
        yield out
