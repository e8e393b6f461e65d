"""Fixed point against float: the golden model measured against the float reference.

:func:`compare_engines` runs both engines on the same windows of one recording and measures,
per window and overall:

* **warped pixel**: the golden WarpUnit (the golden engine's own, with the coefficients the
  engine loads for the window) against ``rint`` of the float warp the float engine applies
  (``golden.reference.warp_window``: the exact pinhole rotation, or the identity for
  ``warp="none"``), on the window's events at full resolution. An event counts as *in frame*
  when either side keeps it (both apply the same frame, less the remainder that binning
  cannot hold); it is *identical* when both keep it on the same pixel. Events that only one
  side keeps are counted apart (``golden_drops``: the float reference keeps the event and the
  golden model drops it; ``float_drops``: the reverse; the float warp's NaN, a ray turned
  behind the camera, counts as a float drop). ``max_px`` is the largest Chebyshev distance
  ``max(|x_g - x_f|, |y_g - y_f|)`` over the in-frame events with a finite float warp.
* **masks**: intersection over union of the two masks after morphology; a window where both
  masks are empty has IoU 1 (``iou_mean``); ``iou_mean_nonempty`` averages only the windows
  where either mask has a pixel.
* **detections**: ``host.cluster.cluster_mask`` of both masks with the run's parameters;
  identical when the sorted lists of (centre, box) are equal (``detections_share``), and
  with the pixel counts too (``detections_pixels_share``).
* **saturation**: events the golden accumulator discarded (pixel count full) over the golden
  model's in-frame events.

The windows, angular velocities and float outputs come from :func:`host.pipeline.run` with
the float engine (``keep_events=True``); the golden engine (:class:`host.engines.
GoldenEngine`) processes each of those windows with the same angular velocity, and its masks
are clustered with the same call as the runner makes (a test checks the result equals
``run(..., engine="golden")``).

:func:`accuracy_report` runs, for each profile: every recording of the shared data folder
(with its own angular velocity, and again at a stated 10 rad/s), the nine synthetic presets at
their own rates and at a peak of 10 rad/s, and the seven with objects at 10 rad/s with one
fast object (the presets' own objects leave no mask under the dissertation's time score and
opening, so only these exercise the masks and detections at speed), plus hardware variants
(``count_bits``) as diagnostics; :func:`format_table` renders it as markdown
(``scripts/golden_accuracy.py``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera
from evcollide.host.errors import InputError
from evcollide.host.pipeline import OmegaSource, RunConfig, run
from evcollide.host.readers.base import EventChunk, Recording

__all__ = [
    "ACCEPTANCE", "STATED_AXIS", "DVXPLORER_NOMINAL", "PROPHESEE_FRAME", "DEFAULT_DATA",
    "PROPHESEE_VARIANTS", "SYNTHETIC_VARIANTS", "FAST_OBJECT_PXPS",
    "compare_engines", "passes", "Case", "report_cases", "accuracy_report", "format_table",
]

#: The issue's acceptance thresholds.
ACCEPTANCE = {"identical_share": 0.99, "max_px": 1, "iou_mean": 0.97, "detections_share": 0.95}
#: Unit axis of the stated 10 rad/s rotation applied to the real recordings (camera frame):
#: (2, -3, 1) / sqrt(14), i.e. (5.35, -8.02, 2.67) rad/s at 10 rad/s, every coefficient used.
STATED_AXIS = tuple(float(v) for v in np.array([2.0, -3.0, 1.0]) / math.sqrt(14.0))
#: Nominal pinhole of the DVXplorer sample (the file has no intrinsics): fx = fy = 320 px at
#: 320 x 240, principal point at the frame centre ((w - 1) / 2, (h - 1) / 2).
DVXPLORER_NOMINAL = (320.0, 320.0, 159.5, 119.5)
#: Frame of the Prophesee Gen3 EVT 2.0 sample (its header states none; events reach x 599,
#: y 475).
PROPHESEE_FRAME = (640, 480)
#: The shared recordings (tests and the report skip what is absent).
DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


# ---------------------------------------------------------------------------------------------
def _det_key(dets, pixels: bool) -> list:
    return sorted((tuple(d.center), tuple(d.bbox)) + ((int(d.pixels),) if pixels else ())
                  for d in dets)


def _iou(a: np.ndarray, b: np.ndarray) -> float | None:
    """IoU of two bool masks; None when both are empty (the caller counts that as 1)."""
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return None
    return int(np.count_nonzero(a & b)) / union


def _golden_engine(params: AlgorithmParams, camera: Camera, warp: str,
                   overrides: dict | None):
    from evcollide.golden.config import PipelineConfig
    from evcollide.golden.model import GoldenPipeline
    from evcollide.host.engines import GoldenEngine
    engine = GoldenEngine(params, camera, warp)
    if overrides:
        # A variant of the hardware (e.g. count_bits=6): the same engine, another config.
        try:
            engine.config = PipelineConfig.from_params(params, camera, **overrides)
        except ValueError as e:
            raise InputError(f"golden engine: {e}") from None
        engine.pipeline = GoldenPipeline(engine.config)
    return engine


def _warp_agreement(engine, events: np.ndarray, t_start_us: int, omega: np.ndarray,
                    camera: Camera, warp: str) -> dict:
    """Per-event agreement of one window (see the module docstring)."""
    from evcollide.golden.reference import warp_window
    cfg = engine.config
    dt = events["t"] - np.int64(t_start_us)
    wr = engine.pipeline.warp.warp(events["x"], events["y"], dt, engine.coeffs(omega))
    fx, fy = warp_window(events, t_start_us, omega, camera, warp,
                         reference_us=cfg.warp_origin_us)
    cover_w, cover_h = cfg.acc_width * cfg.binning, cfg.acc_height * cfg.binning
    with np.errstate(invalid="ignore"):
        rx, ry = np.rint(fx), np.rint(fy)
        f_in = (rx >= 0) & (rx < cover_w) & (ry >= 0) & (ry < cover_h)   # NaN -> False
    g_in = wr.in_frame
    any_in = f_in | g_in
    finite = np.isfinite(rx) & np.isfinite(ry)
    sel = any_in & finite
    same = f_in & g_in & (wr.x == rx) & (wr.y == ry)
    dist = np.maximum(np.abs(wr.x[sel] - rx[sel]), np.abs(wr.y[sel] - ry[sel]))
    return {"in_frame": int(np.count_nonzero(any_in)), "identical": int(np.count_nonzero(same)),
            "golden_drops": int(np.count_nonzero(f_in & ~g_in)),
            "float_drops": int(np.count_nonzero(g_in & ~f_in)),
            "float_nan": int(np.count_nonzero(g_in & ~finite)),
            "max_px": int(dist.max()) if dist.size else 0,
            "golden_in_frame": int(np.count_nonzero(g_in)),
            "float_in_frame": int(np.count_nonzero(f_in))}


def compare_engines(recording: Recording, camera: Camera, omega_source: OmegaSource,
                    params: AlgorithmParams, windows: int | None = None, *,
                    warp: str = "pinhole", golden_overrides: dict | None = None,
                    cluster_method: str = "fast") -> dict:
    """The golden model against the float reference on the first ``windows`` windows of
    ``recording`` (None: all), window by window (see the module docstring for every figure).

    ``camera`` (frame, and intrinsics for ``warp="pinhole"``), ``omega_source`` (the
    angular velocity of each window, camera frame) and ``params`` are what
    :func:`host.pipeline.run` takes; ``warp`` is ``pinhole`` or ``none`` (the golden model
    has no other); ``golden_overrides`` are PipelineConfig fields for a variant of the
    hardware (e.g. ``{"count_bits": 6}``), None for the configuration the golden engine
    builds. Raises InputError as the runner and the engines do.

    Returns a dict: ``windows`` (count), ``per_window`` (one dict per window: ``index``,
    ``t_start_us``, ``events``, ``omega`` (3,) and ``omega_norm`` rad/s, the per-event counts
    ``in_frame``, ``identical``, ``golden_drops``, ``float_drops``, ``float_nan``, ``max_px``,
    ``iou`` (None when both masks are empty), ``score_iou`` (the same before morphology),
    ``score_pixels_differ`` / ``mask_pixels_differ`` (pixels set in one engine's score mask /
    mask only), ``mask_pixels_float`` / ``_golden``, ``detections_float`` / ``_golden``
    (counts), ``detections_same``, ``detections_same_pixels``, ``saturated``), the totals
    ``events``, ``in_frame``, ``identical``, ``golden_drops``, ``float_drops``, ``float_nan``,
    ``saturated``, ``golden_in_frame``, and ``identical_share``, ``max_px``, ``iou_mean``
    (empty-empty windows count 1), ``iou_min``, ``iou_mean_nonempty`` (None without such
    windows), ``windows_nonempty``, ``score_iou_mean``, ``detections_share``,
    ``detections_pixels_share``, ``windows_with_detections``, ``saturation_share``,
    ``omega_max`` (largest window rate), ``config`` (the golden configuration: name, frame,
    binning, count_bits, time_bits, warp order) and ``seconds`` (wall time).
    """
    from evcollide.host.cluster import cluster_mask
    from evcollide.host.windows import Window
    if warp not in ("pinhole", "none"):
        raise InputError.option("--warp", f"{warp} has no hardware form; the golden model "
                                "takes pinhole or none")
    t_wall = time.perf_counter()
    engine = _golden_engine(params, camera, warp, golden_overrides)
    cfg = RunConfig(params=params, warp=warp, engine="float", cluster_method=cluster_method,
                    max_windows=windows)
    rows = []
    splitter = None
    if params.track_split:   # the golden masks' detections tracked as run() tracks the float's
        from evcollide.host.tracks import TrackSplitter
        splitter = TrackSplitter.for_params(params, cluster_method)
    for fo in run(recording, camera, omega_source, cfg, keep_events=True):
        ev, om = fo.raw_events, np.asarray(fo.omega, dtype=np.float64)
        win = Window(fo.index, fo.t_start_us, fo.t_end_us, ev)
        # ego-motion modes: the window's own mode, as host.pipeline.run gives the float engine
        mode = fo.extra.get("mode")
        go = engine.process(win, om, params=(params.for_mode(mode == "rotating")
                                             if mode is not None else None))
        # The same clustering call as host.pipeline.run makes for every engine.
        go.detections = cluster_mask(go.mask, eps=params.eps, min_samples=params.min_samples,
                                     min_extent=params.min_extent, method=cluster_method,
                                     scale=params.binning)
        if splitter is not None:
            go.detections = splitter.split(go.mask, go.detections, fo.t_start_us, fo.t_end_us)
        wa = _warp_agreement(engine, ev, fo.t_start_us, om, camera, warp)
        if wa["golden_in_frame"] != go.events_in_frame:
            raise RuntimeError(f"window {fo.index}: the WarpUnit kept {wa['golden_in_frame']} "
                               f"events, the golden engine {go.events_in_frame}")
        if wa["float_in_frame"] != fo.events_in_frame:
            raise RuntimeError(f"window {fo.index}: rint(warp_window) kept "
                               f"{wa['float_in_frame']} events, the float engine "
                               f"{fo.events_in_frame}")
        row = {"index": int(fo.index), "t_start_us": int(fo.t_start_us),
               "events": int(ev.shape[0]), "omega": [float(v) for v in om],
               "omega_norm": float(np.linalg.norm(om))}
        row.update(wa)
        row.update({
            "iou": _iou(fo.mask, go.mask), "score_iou": _iou(fo.score_mask, go.score_mask),
            "score_pixels_differ": int(np.count_nonzero(fo.score_mask != go.score_mask)),
            "mask_pixels_differ": int(np.count_nonzero(fo.mask != go.mask)),
            "mask_pixels_float": int(np.count_nonzero(fo.mask)),
            "mask_pixels_golden": int(np.count_nonzero(go.mask)),
            "detections_float": len(fo.detections), "detections_golden": len(go.detections),
            "detections_same": _det_key(fo.detections, False) == _det_key(go.detections,
                                                                          False),
            "detections_same_pixels": _det_key(fo.detections, True) == _det_key(
                go.detections, True),
            "saturated": int(go.extra.get("saturated", 0))})
        rows.append(row)
    out = _summarise(rows)
    c = engine.config
    out["config"] = {"name": c.name, "frame": [c.width, c.height], "binning": c.binning,
                     "count_bits": c.count_bits, "time_bits": c.time_bits,
                     "warp_order": c.warp.order}
    out["seconds"] = time.perf_counter() - t_wall
    return out


def _summarise(rows: list[dict]) -> dict:
    tot = {k: sum(r[k] for r in rows) for k in
           ("events", "in_frame", "identical", "golden_drops", "float_drops", "float_nan",
            "saturated", "golden_in_frame")}
    n = len(rows)
    ious = [1.0 if r["iou"] is None else r["iou"] for r in rows]
    nonempty = [r["iou"] for r in rows if r["iou"] is not None]
    sious = [1.0 if r["score_iou"] is None else r["score_iou"] for r in rows]
    out = {"windows": n, "per_window": rows}
    out.update(tot)
    out.update({
        "identical_share": tot["identical"] / tot["in_frame"] if tot["in_frame"] else 1.0,
        "max_px": max((r["max_px"] for r in rows), default=0),
        "iou_mean": float(np.mean(ious)) if n else 1.0,
        "iou_min": float(min(ious)) if n else 1.0,
        "iou_mean_nonempty": float(np.mean(nonempty)) if nonempty else None,
        "windows_nonempty": len(nonempty),
        "score_iou_mean": float(np.mean(sious)) if n else 1.0,
        "detections_share": sum(r["detections_same"] for r in rows) / n if n else 1.0,
        "detections_pixels_share": (sum(r["detections_same_pixels"] for r in rows) / n
                                    if n else 1.0),
        "windows_with_detections": sum(1 for r in rows
                                       if r["detections_float"] or r["detections_golden"]),
        "saturation_share": (tot["saturated"] / tot["golden_in_frame"]
                             if tot["golden_in_frame"] else 0.0),
        "omega_max": max((r["omega_norm"] for r in rows), default=0.0)})
    return out


def passes(result: dict) -> dict[str, bool]:
    """Which acceptance thresholds (:data:`ACCEPTANCE`) a result of :func:`compare_engines`
    (or a pooled one) meets: ``identical`` (>= 99 % identical pixels), ``max_px`` (<= 1),
    ``iou`` (mean IoU >= 0.97, empty-empty windows counting 1), ``detections`` (>= 95 % of
    windows), and ``all``."""
    p = {"identical": result["identical_share"] >= ACCEPTANCE["identical_share"],
         "max_px": result["max_px"] <= ACCEPTANCE["max_px"],
         "iou": result["iou_mean"] >= ACCEPTANCE["iou_mean"],
         "detections": result["detections_share"] >= ACCEPTANCE["detections_share"]}
    p["all"] = all(p.values())
    return p


# ---------------------------------------------------------------------------------------------
class _Materialised(Recording):
    """A recording read once and held in memory, so that every profile and hardware variant
    of a case sees the very same events without reading or rendering them again."""

    def __init__(self, rec: Recording):
        super().__init__(rec.path)
        self.format, self.origin_kind = rec.format, rec.origin_kind
        self.width, self.height = rec.width, rec.height
        self._source = rec
        self._chunks = [EventChunk(c.events.copy(), c.origin.copy()) for c in rec.chunks()]
        self._imu = rec.imu()

    def chunks(self, chunk_events: int = 0):
        yield from self._chunks

    def imu(self):
        return self._imu

    def where(self, origin: int) -> str:
        return self._source.where(origin)


@dataclass
class Case:
    """One recording of the report: ``name``; ``kind`` (``real`` or ``synthetic``: the pooled
    figures are per kind); ``open()`` returns ``(recording, camera)``; ``omega(recording,
    camera, window_us)`` the OmegaSource; ``warp``; ``omega_text`` says how the rate is
    given; ``windows`` (None: all); ``note``; ``variants``: hardware variants (PipelineConfig
    overrides) measured on the same events as diagnostic rows, left out of the pooled
    figures; ``group``, the line of the summary table it is pooled into."""

    name: str
    kind: str
    open: Callable[[], tuple[Recording, Camera]]
    omega: Callable[[Recording, Camera, int], OmegaSource]
    warp: str
    omega_text: str
    windows: int | None = None
    note: str = ""
    variants: tuple[dict, ...] = ()
    group: str = ""


def _constant(w) -> Callable[[Recording, Camera, int], OmegaSource]:
    w = np.asarray(w, dtype=np.float64)
    return lambda rec, cam, win_us: OmegaSource(cam, gyro=w, window_us=win_us)


def _zero(rec: Recording, cam: Camera, win_us: int) -> OmegaSource:
    return OmegaSource(cam, gyro=np.zeros(3), window_us=win_us)


def _recorded_imu(rec: Recording, cam: Camera, win_us: int) -> OmegaSource:
    imu = rec.imu()
    if imu is None:
        raise InputError(f"{rec.path}: the recording has no IMU")
    return OmegaSource(cam, imu=imu, mode="offline", window_us=win_us)


def _fmt_w(w) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in w) + ")"


def _real_cases(data_dir: Path, rate: float, windows: int | None) -> list[Case]:
    from evcollide.host.readers import open_recording
    cases: list[Case] = []
    stated = rate * np.asarray(STATED_AXIS)
    stated_text = f"stated {rate:g} rad/s"

    dvx = data_dir / "dvxplorer_aedat4" / "sample.aedat4"
    if dvx.is_file():
        def open_dvx():
            rec = open_recording(dvx)
            return rec, rec.camera().with_intrinsics(*DVXPLORER_NOMINAL)
        note = ("no intrinsics in the file: nominal pinhole fx = fy = 320 px, principal point "
                "(159.5, 119.5); IMU axes taken as the camera's")
        cases.append(Case("dvxplorer sample.aedat4", "real", open_dvx, _recorded_imu,
                          "pinhole", "IMU (offline)", windows, note))
        cases.append(Case("dvxplorer sample.aedat4", "real", open_dvx, _constant(stated),
                          "pinhole", stated_text, windows, note))

    rpg = data_dir / "rpg_ecd_slices"
    if rpg.is_dir():
        for seq in sorted(p.name for p in rpg.iterdir() if (p / "events.txt").is_file()):
            folder = rpg / seq

            def open_rpg(folder=folder):
                rec = open_recording(folder)
                rec.width, rec.height = 240, 180       # DAVIS240C; the folder states none
                return rec, rec.camera()               # calib.txt intrinsics
            est = folder / "omega_estimate_event_st_ppp.txt"
            if est.is_file():
                w = np.loadtxt(est, ndmin=2)[0, 4:7]
                cases.append(Case(f"rpg {seq}", "real", open_rpg, _constant(w), "pinhole",
                                  f"estimate {_fmt_w(w)}", windows,
                                  "Event-ST-PPP estimate of the slice (camera frame)"))
            else:
                cases.append(Case(f"rpg {seq}", "real", open_rpg, _zero, "none",
                                  "warp none", windows))
            cases.append(Case(f"rpg {seq}", "real", open_rpg, _constant(stated), "pinhole",
                              stated_text, windows))

    raw = data_dir / "prophesee_evt2" / "evt2_sample.raw"
    if raw.is_file():
        def open_raw():
            return open_recording(raw), Camera(*PROPHESEE_FRAME)
        cases.append(Case("prophesee evt2_sample.raw", "real", open_raw, _zero, "none",
                          "warp none", windows, "no intrinsics, no IMU: warp none; frame "
                          "640 x 480 (Gen3)", variants=PROPHESEE_VARIANTS))
    for c in cases:
        c.group = ("real recordings, stated rate" if c.omega_text == stated_text
                   else "real recordings, own rate")
    return cases


#: Hardware variants measured on the Prophesee sample (count width: its pixels reach 754
#: events in a window).
PROPHESEE_VARIANTS = ({"count_bits": 5}, {"count_bits": 6}, {"count_bits": 10})
#: Hardware variants measured on the synthetic scenes with fast objects.
SYNTHETIC_VARIANTS = ({"count_bits": 6},)
#: Speed of the first object in the "fast object" synthetic family, px/s: 25 px a window,
#: fast enough for the time score's late band to survive the 4x4 opening (the presets' own
#: objects, 90-220 px/s, leave no mask under the dissertation profile). Only the preset's
#: first object is kept: the others, sped up as much, are carried by the rotation past the
#: horizon, where the synthesiser's step estimate explodes (host/synth.py, _max_speed).
FAST_OBJECT_PXPS = 2500.0


def _synthetic_case(name: str, rate: float | None, duration_s: float, seed: int,
                    speed_pxps: float | None = None, variants: tuple = ()) -> Case:
    """A synthetic preset. ``rate`` None: as the preset defines it (its own rotation).
    Else a peak rate of ``rate`` rad/s: the preset's axis mix (the default mix for the
    presets that do not rotate), phases pi/2 so that every axis starts at its peak (the camera
    turns at most amplitude / (2 pi f) per axis, which keeps the scene in view), scaled so
    that the largest |omega| over the scene is ``rate``. ``speed_pxps``: only the preset's
    first object, at that speed."""
    from evcollide.host.scenarios import PRESETS, make_scene
    kw = {"duration_s": duration_s, "seed": seed}
    if speed_pxps is not None:
        kw.update(speed_pxps=speed_pxps, n_objects=1)
    if rate is not None:
        kw["omega_phase_rad"] = (math.pi / 2,) * 3
        unit = make_scene(name, rotation_dps=1.0, **kw).config
        ts = np.linspace(0.0, duration_s, 4001)
        peak_unit = float(np.linalg.norm(unit.omega(ts), axis=-1).max())  # rad/s per deg/s
        kw["rotation_dps"] = rate / peak_unit
    cfg = PRESETS[name](**kw)
    amp = np.radians(np.asarray(cfg.omega_amp_dps))
    ts = np.linspace(0.0, duration_s, 4001)
    peak = float(np.linalg.norm(cfg.omega(ts), axis=-1).max())

    def open_syn():
        rec = make_scene(name, **kw)
        return rec, rec.camera()
    label = f"synthetic {name}"
    if rate is None:
        label += " (own rate)"
    elif speed_pxps is not None:
        label += f", 1 object at {speed_pxps:g} px/s"
    rate_text = f"IMU, peak {peak:.2f} rad/s"
    note = (f"{duration_s:g} s, seed {seed}, amplitudes {_fmt_w(amp)} rad/s"
            + ("" if rate is None else ", phases pi/2"))
    group = ("synthetic presets, own rate" if rate is None else
             f"synthetic presets, peak {rate:g} rad/s" if speed_pxps is None else
             f"synthetic, one fast object, peak {rate:g} rad/s")
    return Case(label, "synthetic", open_syn, _recorded_imu, "pinhole", rate_text, None, note,
                variants, group)


def report_cases(data_dir: str | Path | None = None, rate: float = 10.0,
                 synthetic_s: float = 0.2, fast_s: float = 0.1,
                 real_windows: int | None = None, seed: int = 0, presets=None) -> list[Case]:
    """Every case of the report: the shared recordings found under ``data_dir`` (default
    :data:`DEFAULT_DATA`; each with its own rate, and again with the stated ``rate`` about
    :data:`STATED_AXIS`); the synthetic presets (``presets``, default all nine) for
    ``synthetic_s`` seconds at their own rates and again at a peak of ``rate`` rad/s; and
    those with objects for ``fast_s`` seconds at ``rate`` with their first object alone at
    :data:`FAST_OBJECT_PXPS` (``fast_s=0``: left out)."""
    from evcollide.host.scenarios import PRESETS
    data = Path(data_dir) if data_dir is not None else DEFAULT_DATA
    cases = _real_cases(data, rate, real_windows) if data.is_dir() else []
    names = list(PRESETS if presets is None else presets)
    for r in (None, rate):
        for name in names:
            cases.append(_synthetic_case(name, r, synthetic_s, seed))
    if fast_s:
        for name in names:
            if PRESETS[name]().objects:
                cases.append(_synthetic_case(name, rate, fast_s, seed, FAST_OBJECT_PXPS,
                                             SYNTHETIC_VARIANTS))
    return cases


def _pool(results: list[dict]) -> dict:
    out = _summarise([r for res in results for r in res["per_window"]])
    del out["per_window"]
    out["passes"] = passes(out)
    return out


def accuracy_report(data_dir: str | Path | None = None, profiles=("dissertation", "default"),
                    rate: float = 10.0, synthetic_s: float = 0.2, fast_s: float = 0.1,
                    real_windows: int | None = None, seed: int = 0, presets=None,
                    variants: bool = True,
                    progress: Callable[[str], None] | None = None) -> dict:
    """Run :func:`compare_engines` on every case of :func:`report_cases` for each profile
    (read from ``golden.params.PROFILES`` at call time; a profile whose parameters equal an
    earlier one's shares its results and says so), and on each case's hardware variants
    (``variants=False``: not).

    Returns ``{"settings": {...}, "profiles": {name: {"params": {...}, "same_as": name or
    None, "rows": [...], "pooled": {...}}}, "seconds"}``: a row per case and variant
    (``case``, ``kind`` (``diagnostic`` for a variant), ``group``, ``warp``, ``omega``,
    ``note``,
    ``overrides``, the figures of compare_engines (``per_window`` included), ``passes``; or
    ``error`` when the case raised InputError); ``pooled``: the figures over all windows of
    the ``real`` rows, of the ``synthetic`` rows and of both (``all``), with ``passes``.
    """
    from dataclasses import asdict

    from evcollide.golden import params as gparams
    t_wall = time.perf_counter()
    cases = report_cases(data_dir, rate, synthetic_s, fast_s, real_windows, seed, presets)
    report = {"settings": {"data_dir": str(data_dir or DEFAULT_DATA), "rate": rate,
                           "synthetic_s": synthetic_s, "fast_s": fast_s,
                           "fast_object_pxps": FAST_OBJECT_PXPS,
                           "real_windows": real_windows, "seed": seed,
                           "stated_axis": list(STATED_AXIS),
                           "stated_omega": [rate * v for v in STATED_AXIS]},
              "profiles": {}}
    runs: dict[str, AlgorithmParams] = {}
    for pname in profiles:
        params = gparams.PROFILES[pname]
        same = next((k for k, v in runs.items() if v == params), None)
        report["profiles"][pname] = {"params": asdict(params), "same_as": same, "rows": []}
        if same is None:
            runs[pname] = params
    results = {p: {"real": [], "synthetic": []} for p in runs}
    for case in cases:
        try:
            rec0, cam = case.open()
            rec = _Materialised(rec0)
        except InputError as e:
            for pname in runs:
                report["profiles"][pname]["rows"].append(
                    {"case": case.name, "kind": case.kind, "group": case.group,
                     "warp": case.warp, "omega": case.omega_text, "note": case.note,
                     "overrides": None, "error": str(e)})
            continue
        for pname, params in runs.items():
            for ov in (None,) + (tuple(case.variants) if variants else ()):
                kind = case.kind if ov is None else "diagnostic"
                row = {"case": case.name, "kind": kind, "group": case.group,
                       "warp": case.warp, "omega": case.omega_text, "note": case.note,
                       "overrides": ov}
                label = case.name + ("" if ov is None else f" {ov}")
                try:
                    res = compare_engines(rec, cam, case.omega(rec, cam, params.window_us),
                                          params, case.windows, warp=case.warp,
                                          golden_overrides=ov)
                except InputError as e:
                    row["error"] = str(e)
                    report["profiles"][pname]["rows"].append(row)
                    if progress:
                        progress(f"{pname}: {label} [{case.omega_text}]: error {e}")
                    continue
                if ov is None:
                    results[pname][case.kind].append(res)
                row.update(res)
                row["passes"] = passes(res)
                report["profiles"][pname]["rows"].append(row)
                if progress:
                    progress(f"{pname}: {label} [{case.omega_text}]: {res['windows']} windows,"
                             f" {res['identical_share'] * 100:.3f} % identical, max "
                             f"{res['max_px']} px, IoU {res['iou_mean']:.4f}, detections "
                             f"{res['detections_share'] * 100:.1f} %, saturated "
                             f"{res['saturation_share'] * 100:.2f} %, {res['seconds']:.1f} s")
        del rec
    for pname, entry in report["profiles"].items():
        src = entry["same_as"] or pname
        if entry["same_as"]:
            entry["rows"] = report["profiles"][src]["rows"]
        res = results[src]
        pooled = {k: _pool(v) for k, v in res.items() if v}
        if res["real"] and res["synthetic"]:
            pooled["all"] = _pool(res["real"] + res["synthetic"])
        entry["pooled"] = pooled
    report["seconds"] = time.perf_counter() - t_wall
    return report


# ---------------------------------------------------------------------------------------------
def _pct(v: float, digits: int = 2) -> str:
    return f"{100.0 * v:.{digits}f} %"


def _cells(r: dict) -> list[str]:
    nonempty = r.get("iou_mean_nonempty")
    p = r["passes"]
    return [
        str(r["windows"]), f"{r['omega_max']:.2f}", f"{r['events']:,}",
        _pct(r["identical_share"], 3), f"{r['golden_drops']} / {r['float_drops']}",
        str(r["max_px"]), f"{r['score_iou_mean']:.4f}",
        f"{r['iou_mean']:.4f} ({'-' if nonempty is None else f'{nonempty:.4f}'}, "
        f"{r['windows_nonempty']})",
        f"{_pct(r['detections_share'], 1)} ({_pct(r['detections_pixels_share'], 1)}), "
        f"{r['windows_with_detections']}",
        _pct(r["saturation_share"], 2),
        "yes" if p["all"] else "**no** (" + ", ".join(
            k for k, v in p.items() if k != "all" and not v) + ")"]


_COLUMNS = ("case", "rate", "windows", "max \\|w\\| rad/s", "events", "identical pixel",
            "drops g / f", "max px", "score-mask IoU", "mask IoU (with a mask, n)",
            "identical detections (+ pixels), n", "saturated", "meets")


def _variant_label(ov: dict | None) -> str:
    return "" if not ov else " *(variant " + ", ".join(f"{k}={v}" for k, v in ov.items()) + ")*"


def _summary_rows(rows: list[dict]) -> list[tuple[str, dict]]:
    """Rows pooled per (group, variant), in order of first appearance; the label names the
    failing cases of each group (a variant measured on one case only: that case)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if "error" not in r:
            key = (r["group"], json.dumps(r["overrides"], sort_keys=True))
            groups.setdefault(key, []).append(r)
    out = []
    for (group, ov), rs in groups.items():
        pooled = _pool([{"per_window": r["per_window"]} for r in rs])
        fails = [r["case"].removeprefix("synthetic ").split(",")[0]
                 + ("" if r["group"] != "real recordings, own rate" else f" ({r['omega']})")
                 for r in rs if not r["passes"]["all"]]
        name = group if len(rs) > 1 or ov == "null" else rs[0]["case"]
        label = f"{name}{_variant_label(json.loads(ov))} ({len(rs)})"
        if fails:
            label += ": fails " + ("all" if len(fails) == len(rs) else ", ".join(fails))
        out.append((label, pooled))
    return out


def format_table(report: dict, detail: bool = True) -> str:
    """The report as markdown: per profile, a summary table (the cases pooled per group and
    hardware variant, the failing cases named), then (``detail``) one row per case and the
    pooled rows (see :func:`accuracy_report`); the columns are explained below the tables."""
    out = []
    head = ["| " + " | ".join(_COLUMNS) + " |", "|" + " --- |" * len(_COLUMNS)]
    for pname, entry in report["profiles"].items():
        p = entry["params"]
        out.append(f"**Profile `{pname}`** (window {p['window_us']} us, threshold "
                   f"{p['threshold']}, adaptive a {p['adaptive_a']}, score {p['score']}, "
                   f"morphology {p['morphology']}, binning {p['binning']}, eps {p['eps']})"
                   + (f": the same parameters as `{entry['same_as']}`, the same figures."
                      if entry["same_as"] else ""))
        out.append("")
        if entry["same_as"]:
            continue
        out += head
        for label, v in _summary_rows(entry["rows"]):
            out.append("| " + " | ".join([label, ""] + _cells(v)) + " |")
        for kind, v in entry["pooled"].items():
            out.append("| " + " | ".join([f"**all {kind}**", ""] + _cells(v)) + " |")
        out.append("")
        if not detail:
            continue
        out.append(f"Per case, profile `{pname}`:")
        out.append("")
        out += head
        for r in entry["rows"]:
            label = r["case"] + _variant_label(r["overrides"])
            if "error" in r:
                out.append(f"| {label} | {r['omega']} | error: {r['error']} |"
                           + " |" * (len(_COLUMNS) - 3))
                continue
            out.append("| " + " | ".join([label, r["omega"]] + _cells(r)) + " |")
        out.append("")
    s = report["settings"]
    out.append(
        "Columns: *identical pixel*: events on the same full-resolution pixel in both, of the "
        "events either keeps in frame; *drops g / f*: events only the float reference keeps "
        "/ only the golden model keeps; *max px*: largest Chebyshev distance between the "
        "golden pixel and rint of the float warp; *score-mask IoU*: the per-pixel test before "
        "morphology; *mask IoU*: mean over all windows, a window with both masks empty "
        "counting 1 (in brackets: the mean over the n windows with a mask); *identical "
        "detections*: windows with the same centres and boxes (and pixel counts), n windows "
        "with a detection in either; *saturated*: events the golden accumulator discarded, "
        "of its in-frame events; *meets*: the acceptance (>= 99 % identical, <= 1 px, IoU "
        f">= 0.97, >= 95 % identical detections). Stated rate: {s['rate']:g} rad/s about "
        f"(2, -3, 1)/sqrt(14) = {_fmt_w(s['stated_omega'])} rad/s, camera frame. Synthetic: "
        f"{s['synthetic_s']:g} s per preset (seed {s['seed']}), the preset's axis mix with "
        f"phases pi/2, scaled to a peak |omega| of {s['rate']:g} rad/s (*own rate*: the "
        f"preset as defined); *1 object at {s['fast_object_pxps']:g} px/s*: the same at "
        f"{s['rate']:g} rad/s with the preset's first object alone at that speed, "
        f"{s['fast_s']:g} s. *all real* / *all synthetic* "
        f"pool the windows of their rows (variants left out); a summary line pools the "
        f"windows of its cases (their number in brackets).")
    notes = {}
    for entry in report["profiles"].values():
        for r in entry["rows"]:
            if r["kind"] == "real" and r.get("note"):
                notes.setdefault(r["case"], r["note"])
    if notes:
        out.append("")
        out.append("Notes: " + "; ".join(f"{k}: {v}" for k, v in notes.items()) + ".")
    return "\n".join(out)
