"""Run a recording through an engine, window by window.

The runner owns what every engine shares: the camera model, the angular velocity of each
window (IMU, constant ``--gyro``, or none), windowing, clustering of the mask into detections,
and the counts of the summary. An engine only turns one window of events into images and a
mask (:class:`WindowOutput`).

One exception: ``--engine rtl`` on a RAW EVT 3.0 recording (``rec.format == "evt3"``, no
host-side event filter, no ``chunks`` given) feeds the file's words through the RTL's own
EVT 3.0 decoder and time clamp (the board's front end; :meth:`evcollide.sim.engine.RtlEngine.
run_words`): the windows are then the RTL's (window 0 starts at the first event the clamp
passes on; the host windowing's origin is the earliest time of the reader's first chunk, the
same unless an event there is earlier than the first), events whose time steps back are raised
to the latest time (counted ``time_raised``) where the host sorts them into place, and events
outside the frame are dropped (counted ``out_of_sensor``) where the host refuses the file
(docs/cosim.md, "RAW EVT 3.0 through the RTL decoder").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera, Imu
from evcollide.host.cluster import Detection, cluster_mask
from evcollide.host.errors import InputError
from evcollide.host.imu import ImuIntegrator
from evcollide.host.readers.base import EventChunk, Recording
from evcollide.host.windows import Window, WindowStats, iter_windows

__all__ = ["RunConfig", "WindowOutput", "OmegaSource", "run", "make_engine", "ENGINES",
           "frame_checked"]

ENGINES = ("float", "golden", "rtl")


@dataclass
class WindowOutput:
    """What one window produced. ``count``/``time_sum`` are engine-typed images (float engine:
    int64 counts and float64 sums of dt in us; golden/rtl: their integer registers)."""

    index: int
    t_start_us: int
    t_end_us: int
    events: int
    events_in_frame: int
    count: np.ndarray
    time_sum: np.ndarray
    score_mask: np.ndarray
    mask: np.ndarray
    detections: list[Detection] = field(default_factory=list)
    omega: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    raw_events: np.ndarray | None = None

    def to_json(self) -> dict:
        d = {"index": self.index, "t_start_us": int(self.t_start_us),
             "t_end_us": int(self.t_end_us), "events": int(self.events),
             "events_in_frame": int(self.events_in_frame),
             "detections": [{"center": [int(det.center[0]), int(det.center[1])],
                             "bbox": [int(v) for v in det.bbox], "pixels": int(det.pixels)}
                            for det in self.detections]}
        for k, v in self.extra.items():
            if isinstance(v, (int, float, str, bool)):
                d[k] = v
        return d


class OmegaSource:
    """Angular velocity per window, in rad/s, camera frame (and the raw IMU-frame plain mean
    that the published ``seed`` warp uses)."""

    def __init__(self, camera: Camera, imu: Imu | None = None, gyro: np.ndarray | None = None,
                 mode: str = "offline", window_us: int = 10_000):
        self.camera = camera
        self.imu = imu
        self.gyro = None if gyro is None else np.asarray(gyro, dtype=np.float64).reshape(3)
        self.mode = mode
        self.window_us = int(window_us)
        self.held_windows = 0
        #: one line on how the IMU was prepared (its gyro bias), set by the CLI, or None
        self.note: str | None = None
        #: the gyro bias (3,) rad/s, IMU frame, subtracted from ``imu`` before it came here
        self.bias: np.ndarray | None = None
        self._integ = None
        if imu is not None:
            self._integ = ImuIntegrator(imu)
            self._integ.check_gaps(self.window_us)

    @property
    def available(self) -> bool:
        return self.imu is not None or self.gyro is not None

    @property
    def kind(self) -> str:
        if self.gyro is not None:
            return "constant"
        if self.imu is not None:
            return f"imu-{self.mode}"
        return "none"

    def camera_omega(self, t_start_us: int, t_end_us: int) -> np.ndarray:
        if self.gyro is not None:
            return self.gyro.copy()
        if self._integ is None:
            return np.zeros(3)
        integ = self._integ
        w = t_end_us - t_start_us
        lo = t_start_us - w if self.mode == "causal" else t_start_us
        hi = t_start_us if self.mode == "causal" else t_end_us
        if lo < integ.t_first or hi > integ.t_last:
            # a little outside the IMU's span: held at the nearest sample, counted
            if lo < integ.t_first - w or hi > integ.t_last + w:
                raise InputError(
                    f"{self.imu.source or 'IMU'}: IMU covers {integ.t_first}..{integ.t_last} us"
                    f" but window [{t_start_us}, {t_end_us}) us lies more than a window outside"
                    f" it (wrong file or time offset?)")
            self.held_windows += 1
        om = integ.window_means([t_start_us], w, self.mode)[0]
        return self.camera.r_cam_imu @ om

    def seed_omega(self, t_start_us: int, t_end_us: int) -> np.ndarray:
        """Plain mean of the IMU-frame samples in [closest(t_start), closest(t_end)), as the
        published code does (zero vector when no sample falls in)."""
        if self.gyro is not None:
            return self.camera.r_cam_imu.T @ self.gyro
        if self.imu is None:
            return np.zeros(3)
        t = self.imu.t_us
        i0, i1 = (int(np.argmin(np.abs(t - v))) for v in (t_start_us, t_end_us))
        if i1 <= i0:
            return np.zeros(3)
        return self.imu.gyro[i0:i1].mean(axis=0)


@dataclass
class RunConfig:
    params: AlgorithmParams
    warp: str = "pinhole"
    engine: str = "float"
    cluster_method: str = "fast"
    max_windows: int | None = None
    #: host-side future work (docs/evaluation.md): a callable applied to each window's sorted
    #: events (evcollide.host.filters.EventFilter), and the adaptive time window
    #: (evcollide.host.adaptive.AdaptiveWindow; float engine only)
    event_filter: Callable[[np.ndarray], np.ndarray] | None = None
    adaptive: object | None = None


def frame_checked(chunks, width: int, height: int, where: Callable[[int], str]
                  ) -> Iterator[EventChunk]:
    """Pass chunks through, raising InputError at the first event outside the frame (the file
    contradicts the frame size it states or the user gave)."""
    for ch in chunks:
        ev = ch.events
        bad = (ev["x"] >= width) | (ev["y"] >= height)
        if np.any(bad):
            i = int(np.nonzero(bad)[0][0])
            raise InputError(f"{where(int(ch.origin[i]))}: event at x={int(ev['x'][i])}, "
                             f"y={int(ev['y'][i])} lies outside the {width}x{height} frame "
                             f"(use --frame WxH with the sensor's size)")
        yield ch


def make_engine(name: str, params: AlgorithmParams, camera: Camera, warp: str):
    if name == "float":
        from evcollide.host.engines import FloatEngine
        return FloatEngine(params, camera, warp)
    if name == "golden":
        from evcollide.host.engines import GoldenEngine
        return GoldenEngine(params, camera, warp)
    if name == "rtl":
        from evcollide.host.engines import RtlEngine
        return RtlEngine(params, camera, warp)
    raise InputError.option("--engine", f"must be one of {', '.join(ENGINES)}, not {name!r}")


def _clustered(out: WindowOutput, params: AlgorithmParams, cfg: RunConfig,
               events: np.ndarray | None = None, splitter=None) -> WindowOutput:
    """``out`` with its detections: the clusters of its mask, split between tracks by
    ``splitter`` (a TrackSplitter) when given, less those on a flicker source when
    ``params.flicker_lock`` is set and the window's ``events`` are at hand (their count in
    ``out.extra["flicker_dropped"]``)."""
    out.detections = cluster_mask(out.mask, eps=params.eps, min_samples=params.min_samples,
                                  min_extent=params.min_extent, method=cfg.cluster_method,
                                  scale=params.binning)
    if splitter is not None:
        before = splitter.splits
        out.detections = splitter.split(out.mask, out.detections, out.t_start_us,
                                        out.t_end_us)
        out.extra["track_splits"] = splitter.splits - before
    if params.flicker_lock is not None and events is not None and out.detections:
        from evcollide.host.flicker import drop_flicker
        out.detections, dropped = drop_flicker(out.detections, events, params.flicker_lock)
        out.extra["flicker_dropped"] = len(dropped)
    return out


def run(rec: Recording, camera: Camera, omega: OmegaSource, cfg: RunConfig,
        stats: WindowStats | None = None, chunks=None, keep_events: bool = False
        ) -> Iterator[WindowOutput]:
    """Yield one :class:`WindowOutput` per window of ``rec`` (detections included)."""
    params = cfg.params
    if cfg.warp in ("pinhole", "seed") and not omega.available:
        raise InputError.option("--warp", f"{cfg.warp} needs the angular velocity: give --imu "
                                "FILE, a recording with IMU, --gyro wx,wy,wz, or --warp none")
    if cfg.warp == "pinhole" and not camera.has_intrinsics:
        raise InputError.option("--warp", "pinhole needs the camera intrinsics: give --calib "
                                "FILE or --intrinsics fx,fy,cx,cy, or --warp seed|none")
    engine = make_engine(cfg.engine, params, camera, cfg.warp)
    splitter = None
    if params.track_split:   # a fresh splitter per run (host.tracks)
        from evcollide.host.tracks import TrackSplitter
        splitter = TrackSplitter.for_params(params, cfg.cluster_method)
    stats = stats if stats is not None else WindowStats()
    filt = cfg.event_filter
    # the profile's flicker filter alone does not keep the RTL from the file's own words (the
    # board has no such filter either); a filter the user asked for does
    from evcollide.host.filters import EventFilter
    flicker_only = (isinstance(filt, EventFilter) and filt.flicker is not None
                    and filt.activity is None and filt.polarity is None)
    if (cfg.engine == "rtl" and chunks is None and (filt is None or flicker_only)
            and getattr(rec, "format", None) == "evt3" and hasattr(rec, "words")):
        if flicker_only:
            stats.extra["flicker_filter"] = ("not applied: --engine rtl decodes the RAW EVT "
                                             "3.0 words itself, as the board does")
        for out in engine.run_words(rec.words(), omega.camera_omega,
                                    max_windows=cfg.max_windows, keep_events=keep_events,
                                    stats=stats):
            yield _clustered(out, params, cfg, splitter=splitter)
        return
    src = chunks if chunks is not None else rec.chunks()
    src = frame_checked(src, camera.width, camera.height, rec.where)
    t_origin = None
    adaptive = cfg.adaptive
    if adaptive is not None and cfg.engine != "float":
        raise InputError.option("--adaptive-window", "needs --engine float")
    if adaptive is not None and params.has_modes:
        raise InputError.option("--adaptive-window", "cannot be combined with a profile with "
                                "ego-motion modes (each window's length is its mode's): "
                                "take a one-mode profile, e.g. --profile still")
    from evcollide.host.adaptive import profile_quantum_us
    quantum = (adaptive.quantum_us if adaptive is not None else
               profile_quantum_us(params) if params.has_modes else params.window_us)
    windows = iter_windows(src, quantum, source=str(rec.path), origin_kind=rec.origin_kind,
                           where=rec.where, stats=stats)
    if adaptive is not None:
        from evcollide.host.adaptive import iter_adaptive_windows
        windows = iter_adaptive_windows(windows, adaptive)
    if params.has_modes:
        from evcollide.host.adaptive import iter_profile_windows
        moded = iter_profile_windows(windows, params, omega.camera_omega)
    else:
        moded = ((w, None) for w in windows)
    for n, (win, moving) in enumerate(moded):
        if cfg.max_windows is not None and n >= cfg.max_windows:
            break
        if t_origin is None:
            t_origin = stats.t_origin_us
        raw_events = win.events
        if cfg.event_filter is not None:
            win = Window(win.index, win.t_start_us, win.t_end_us, cfg.event_filter(win.events))
        if adaptive is not None:
            engine.params = params.replace(window_us=win.t_end_us - win.t_start_us)
        om = omega.camera_omega(win.t_start_us, win.t_end_us)
        seed = omega.seed_omega(win.t_start_us, win.t_end_us) if cfg.warp == "seed" else None
        if moving is None:
            out = engine.process(win, om, t_origin_us=t_origin, omega_seed=seed)
        else:
            # ego-motion modes: the window's own mode (its length and threshold)
            out = engine.process(win, om, t_origin_us=t_origin, omega_seed=seed,
                                 params=params.for_mode(moving))
            out.extra["mode"] = "rotating" if moving else "still"
        out.omega = om
        _clustered(out, params, cfg, raw_events, splitter)
        if cfg.event_filter is not None:
            out.extra["filtered_out"] = int(raw_events.shape[0]) - int(win.events.shape[0])
        if keep_events:
            out.raw_events = raw_events
        yield out
