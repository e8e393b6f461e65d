"""``evcollide evaluate``: detections scored against ground truth (docs/evaluation.md).

Two sources of truth:

* the synthetic presets (``--preset NAME``, all nine when neither ``--preset`` nor
  ``--recording`` is given): the exact boxes of :meth:`SyntheticRecording.ground_truth`;
* static-camera recordings (``--recording FILE``): boxes built from the recording's own events
  (:mod:`evcollide.host.realtruth`).

Both are scored window by window with :mod:`evcollide.host.metrics` and printed in the shape of
the dissertation's Table 5.1 (detection area, each object) plus precision, recall, F1 and the
centre error. ``--profile`` and ``--warp`` take comma-separated lists (``--compare-warps`` is
``--warp pinhole,seed,none``): every combination is one *run*, shown side by side. ``--json``
writes every figure; ``--plot DIR`` adds sweeps of detection area and F1 against the rotation
rate and the noise rate, per warp.

The host-side future-work options (:func:`add_future_options`: activity and polarity filters,
adaptive time window) are shared with ``detect``; the adaptive threshold (``--adaptive-a``) and
the clustering alternatives (``--cluster``) are algorithm options.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from evcollide.host.errors import InputError, write_json

__all__ = ["configure_parser", "run_evaluate", "add_future_options", "future_config",
           "merge_truth", "truth_frame", "end_boxes", "Run", "DEFAULT_SEED",
           "ROTATION_SWEEP_DPS", "NOISE_SWEEP_HZ"]

#: The preset seed of ``evaluate`` unless ``--seed`` is given (the tests never use it).
DEFAULT_SEED = 1000
ALL_WARPS = ("pinhole", "seed", "none")
#: Sweeps of ``--plot``: peak rotation rates (deg/s) and noise rates (Hz per pixel).
ROTATION_SWEEP_DPS = (0.0, 1.0, 2.0, 5.0, 10.0, 30.0, 100.0, 300.0)
NOISE_SWEEP_HZ = (0.0, 0.1, 0.3, 0.5, 1.0, 3.0, 10.0, 30.0)


# ----------------------------------------------------------------------------- options

def add_future_options(p: argparse.ArgumentParser, motion: bool = False) -> None:
    """The host-side future-work options of section 6.2.1 (also used by ``detect`` and
    ``cosim``); with ``motion`` also the ego-motion modes' prototype options, which only
    ``evaluate`` runs (its presets, float engine)."""
    g = p.add_argument_group("future work (host side, docs/evaluation.md)")
    g.add_argument("--activity-us", type=int, default=None, metavar="US",
                   help="background-activity filter: keep an event only if an 8-neighbour "
                        "fired at most US microseconds before it")
    g.add_argument("--polarity", type=int, default=None, metavar="P",
                   help="polarity filter: keep only events of polarity P (0 or 1)")
    g.add_argument("--adaptive-window", type=int, default=None, metavar="EVENTS",
                   help="adaptive time window: each window as long as the previous one's "
                        "event rate needs to hold EVENTS events (float engine)")
    g.add_argument("--window-min-ms", type=float, default=None,
                   help="adaptive window: shortest window and length quantum (W/4)")
    g.add_argument("--window-max-ms", type=float, default=None,
                   help="adaptive window: longest window (5 W)")
    if not motion:
        return
    g.add_argument("--motion-profile", default=None, metavar="NAME",
                   help="ego-motion modes (hardware-request prototype, float engine, "
                        "presets): windows starting while the camera rotates use this "
                        "profile (e.g. rotating, or rotating_open with --motion-rank 12), the "
                        "others the main profile (a one-mode profile: still unless --profile "
                        "is given)")
    g.add_argument("--motion-switch", type=float, default=0.04, metavar="RAD_S",
                   help="ego-motion modes: rate (rad/s, IMU mean over the 10 ms before a "
                        "window) from which a window is rotating (0.04)")
    g.add_argument("--motion-set", action="append", default=None, metavar="FIELD=VALUE",
                   help="ego-motion modes: override a field of the rotating profile, e.g. "
                        "window_us=15000 or threshold_cap=0.2 (repeatable)")
    g.add_argument("--motion-rank", type=int, default=16, metavar="K",
                   help="ego-motion modes: the rotating windows' erosion keeps a pixel when "
                        "K of its 16 are set (16: today's 4x4 erosion)")
    g.add_argument("--motion-two-sided", action="store_true",
                   help="ego-motion modes: the rotating windows' time test also passes pixels "
                        "whose mean time is the threshold before the global mean")
    g.add_argument("--motion-slope", action="store_true",
                   help="ego-motion modes: the rotating windows' warp takes the rate as linear "
                        "over the window (slope from the IMU means of its two halves)")
    g.add_argument("--motion-clip-view", action="store_true",
                   help="ego-motion modes: the rotating windows' time test only where the "
                        "scene stays in view to the window's end")
    g.add_argument("--motion-z", type=float, default=0.0, metavar="Z",
                   help="ego-motion modes: a pixel with c events must pass max(threshold, "
                        "Z / sqrt(12 c)) in the rotating windows (0: off)")


def future_config(args, camera, params) -> dict:
    """``RunConfig`` keywords for the future-work options of ``args`` (fresh, stateful
    objects: call once per run)."""
    from evcollide.host.adaptive import AdaptiveWindow
    from evcollide.host.filters import EventFilter
    act = getattr(args, "activity_us", None)
    pol = getattr(args, "polarity", None)
    if act is not None and act <= 0:
        raise InputError.option("--activity-us", f"must be a positive number of "
                                f"microseconds, not {act}")
    if pol is not None and pol not in (0, 1):
        raise InputError.option("--polarity", f"must be 0 or 1, not {pol}")
    flick = params.flicker_filter_us
    filt = EventFilter(camera.width, camera.height, act, pol, flick) \
        if (act or pol is not None or flick) else None
    adaptive = None
    target = getattr(args, "adaptive_window", None)
    if target is not None:
        if target < 1:
            raise InputError.option("--adaptive-window", f"must be >= 1 event, not {target}")
        w = int(params.window_us)
        lo = getattr(args, "window_min_ms", None)
        hi = getattr(args, "window_max_ms", None)
        lo_us = max(1, w // 4) if lo is None else int(round(lo * 1000))
        hi_us = 5 * w if hi is None else int(round(hi * 1000))
        if lo_us <= 0 or not math.isfinite(lo_us):
            raise InputError.option("--window-min-ms", f"must be positive, not {lo}")
        if w % lo_us or hi_us % lo_us or not lo_us <= w <= hi_us:
            raise InputError.option("--window-min-ms", f"the window ({w} us) and "
                                    f"--window-max-ms ({hi_us} us) must be multiples of "
                                    f"--window-min-ms ({lo_us} us), with min <= window <= max")
        adaptive = AdaptiveWindow(int(target), w, lo_us, hi_us)
    return {"event_filter": filt, "adaptive": adaptive}


def configure_parser(p: argparse.ArgumentParser) -> None:
    """Options of ``evaluate`` (the lead's CLI adds the algorithm options to ``p``)."""
    from evcollide.host.cli import _add_input_options
    p.add_argument("--preset", action="append", default=None, metavar="NAME",
                   help="a scene preset or 'all' (repeatable, comma lists; all nine when "
                        "neither --preset nor --recording is given)")
    p.add_argument("--seed", action="append", type=int, default=None,
                   help=f"preset seed (repeatable; default {DEFAULT_SEED})")
    p.add_argument("--duration", type=float, default=0.5, help="seconds of scene per preset")
    p.add_argument("--set", action="append", default=None, metavar="KEY=VALUE",
                   help="preset parameter override, e.g. rotation_dps=100 (repeatable)")
    p.add_argument("--compare-warps", action="store_true",
                   help="run every warp (pinhole, seed, none) side by side")
    p.add_argument("--iou", type=float, default=0.5, help="IoU of a true positive (0.5)")
    p.add_argument("--eps", type=float, default=None,
                   help="override the profile's DBSCAN eps (px, host clustering)")
    p.add_argument("--recording", action="append", default=None, metavar="FILE",
                   help="a static-camera recording, scored against truth from its events "
                        "(repeatable)")
    _add_input_options(p)
    p.add_argument("--add-noise-hz", type=float, default=None, metavar="RATE",
                   help="recordings: add Poisson background activity at RATE Hz per pixel to "
                        "what the detector sees (the truth keeps the recording's own events); "
                        "presets: use --set noise_hz=RATE")
    p.add_argument("--max-windows", type=int, default=None,
                   help="at most this many windows per recording")
    p.add_argument("--json", default=None, help="write every figure as JSON")
    p.add_argument("--plot", default=None, metavar="DIR",
                   help="write rotation.png and noise.png (sweeps, per warp)")
    p.add_argument("--sweep-preset", default="dynamic_object_2",
                   help="preset of the --plot sweeps (dynamic_object_2; rotation_dps and "
                        "noise_hz are set on it)")
    p.add_argument("--sweep-duration", type=float, default=0.3)
    p.add_argument("--quiet", action="store_true", help="tables only, no progress bar")
    add_future_options(p, motion=True)


# ----------------------------------------------------------------------------- runs

@dataclass
class Run:
    """One (profile, warp) combination and its tallies."""

    profile: str
    params: object
    warp: str
    presets: dict = field(default_factory=dict)
    recordings: dict = field(default_factory=dict)
    #: per recording: the support filter k it ran with and its noise estimate (Hz per pixel)
    recording_info: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    modes: object = None            # host.adaptive.MotionModes of --motion-profile, or None
    presets_end: dict = field(default_factory=dict)   # P / R against the position at the end

    @property
    def label(self) -> str:
        return f"{self.profile}/{self.warp}"

    def overall(self, end: bool = False):
        from evcollide.host.metrics import Tally
        t = Tally()
        for v in (self.presets_end if end else self.presets).values():
            t.merge(v)
        return t


def _split(text: str) -> list[str]:
    return [v.strip() for v in str(text).split(",") if v.strip()]


def _runs(args) -> list[Run]:
    from evcollide.host.cli import _params
    warps = list(ALL_WARPS) if args.compare_warps else _split(args.warp or "pinhole")
    for w in warps:
        if w not in ALL_WARPS:
            raise InputError.option("--warp", f"must be one of {', '.join(ALL_WARPS)} (or a "
                                    f"comma-separated list), not {w!r}")
    modes = _motion_modes(args)
    # the prototype's still windows run the one-mode `still` profile unless told otherwise
    profiles = _split(args.profile or ("default" if modes is None else "still"))
    runs = []
    for name in profiles:
        ns = argparse.Namespace(**vars(args))
        ns.profile = name
        ns.warp = "pinhole"
        params = _params(ns)
        if args.eps is not None:
            if not math.isfinite(args.eps) or args.eps <= 0:
                raise InputError.option("--eps", f"must be a positive number, not {args.eps}")
            params = params.replace(eps=float(args.eps))
        if modes is not None and params.has_modes:
            raise InputError.option("--motion-profile", f"the profile {name!r} has its own "
                                    f"ego-motion modes; the prototype runs on a one-mode "
                                    f"profile (e.g. --profile still)")
        if modes is not None and args.engine == "golden":
            from evcollide.host.adaptive import hardware_modes_error
            why = hardware_modes_error(params, modes)
            if why is not None:
                raise InputError.option("--motion-profile", f"--engine golden runs what the "
                                        f"hardware runs: {why}")
        for w in warps:
            label = name if modes is None else f"{name}+{args.motion_profile}"
            runs.append(Run(label, params, w, modes=modes))
    return runs


def _motion_modes(args):
    """The :class:`~evcollide.host.adaptive.MotionModes` of ``--motion-profile``, or None."""
    name = getattr(args, "motion_profile", None)
    if name is None:
        for flag in ("motion_two_sided", "motion_clip_view", "motion_slope", "motion_z"):
            if getattr(args, flag, False):
                raise InputError.option("--" + flag.replace("_", "-"),
                                        "needs --motion-profile")
        return None
    from evcollide.golden.params import PROFILES
    from evcollide.host.adaptive import MotionModes
    if name not in PROFILES:
        raise InputError.option("--motion-profile", f"must be one of {', '.join(PROFILES)}, "
                                f"not {name!r}")
    if args.engine not in ("float", "golden"):
        raise InputError.option("--motion-profile", "needs --engine float (the prototype) or "
                                "golden (the hardware's per-window lengths)")
    if getattr(args, "adaptive_window", None) is not None:
        raise InputError.option("--motion-profile", "cannot be combined with "
                                "--adaptive-window")
    sw, rank = args.motion_switch, args.motion_rank
    if not (math.isfinite(sw) and sw >= 0):
        raise InputError.option("--motion-switch", f"must be a rate >= 0 rad/s, not {sw}")
    if not 1 <= rank <= 16:
        raise InputError.option("--motion-rank", f"must be in 1..16, not {rank}")
    z = float(getattr(args, "motion_z", 0.0) or 0.0)
    if not (math.isfinite(z) and z >= 0):
        raise InputError.option("--motion-z", f"must be a number >= 0, not {z}")
    moving = PROFILES[name]
    if args.eps is not None:
        moving = moving.replace(eps=float(args.eps))
    moving = _profile_overrides(moving, getattr(args, "motion_set", None) or (), "--motion-set")
    if getattr(args, "binning", None) not in (None, 1):
        raise InputError.option("--binning", "must be 1 with --motion-profile (the prototype "
                                f"runs unbinned), not {args.binning}")
    if moving.binning != 1:
        raise InputError.option("--motion-set", f"binning must be 1 in the rotating windows "
                                f"(the prototype runs unbinned), not {moving.binning}")
    return MotionModes(moving, float(sw), int(rank),
                       two_sided=bool(getattr(args, "motion_two_sided", False)),
                       clip_view=bool(getattr(args, "motion_clip_view", False)),
                       slope=bool(getattr(args, "motion_slope", False)), z=z)


def _profile_overrides(params, items, option: str):
    """``params`` with ``FIELD=VALUE`` overrides (AlgorithmParams fields; ``none`` for an
    optional number), checked by AlgorithmParams itself."""
    from dataclasses import fields as dc_fields
    kinds = {f.name: f for f in dc_fields(params)}
    changes = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        key, text = key.strip(), text.strip()
        if not sep or key not in kinds or not text:
            raise InputError.option(option, f"expected FIELD=VALUE with FIELD one of "
                                    f"{', '.join(kinds)}, not {item!r}")
        current = getattr(params, key)
        try:
            if text.lower() == "none" and key in ("threshold_cap", "gate_rad_s", "flicker_lock",
                                                   "flicker_filter_us"):
                value = None
            elif isinstance(current, str):
                value = text
            elif isinstance(current, int) and not isinstance(current, bool):
                value = int(text)
            else:
                value = float(text)
        except ValueError:
            raise InputError.option(option, f"{key}: cannot read {text!r}") from None
        changes[key] = value
    try:
        return params.replace(**changes)
    except ValueError as e:
        raise InputError.option(option, str(e)) from None


def merge_truth(fine: list, t_origin_us: int, quantum_us: int, t_start_us: int,
                t_end_us: int) -> list:
    """Ground-truth boxes of ``[t_start_us, t_end_us)`` from per-quantum boxes ``fine``
    (``fine[k]`` for ``[t_origin + k q, t_origin + (k + 1) q)``): per object the union of its
    boxes, moving if it moves in any quantum (``evaluate`` then sets ``moving`` from the
    profile's fixed window, see ``_scene_tally``)."""
    from evcollide.host.synth import Box
    k0 = (t_start_us - t_origin_us) // quantum_us
    k1 = -(-(t_end_us - t_origin_us) // quantum_us)
    per: dict[int, Box] = {}
    for k in range(max(0, k0), min(len(fine), k1)):
        for b in fine[k]:
            o = per.get(b.object_id)
            per[b.object_id] = b if o is None else Box(
                min(o.row_min, b.row_min), min(o.col_min, b.col_min),
                max(o.row_max, b.row_max), max(o.col_max, b.col_max), b.object_id,
                o.moving or b.moving)
    return [per[k] for k in sorted(per)]


def _bar(total, enabled: bool, desc: str):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, unit="win", file=sys.stderr, leave=False, desc=desc,
                disable=None)


def end_boxes(boxes, ends, min_extent: int = 5) -> list:
    """The position-now truth aligned with ``split_truth(boxes)``'s required boxes: per
    required object its box at the window's end (``ends``, from ``ground_truth(...,
    extent="end")``), or its union box when it is out of view at the end."""
    from evcollide.host.metrics import as_box
    at_end = {b.object_id: b for b in ends}
    out = []
    for b in boxes:
        box = as_box(b)
        if b.moving and box[2] - box[0] > min_extent and box[3] - box[1] > min_extent:
            out.append(at_end.get(b.object_id, b))
    return out


def _score_run(rec, cam, omega, run: Run, args, truth_of, chunks=None, bar=None,
               end_of=None):
    """Run the pipeline once and score every window; ``truth_of(out)`` gives its boxes,
    ``end_of(out)`` (optional) the boxes at the window's end. Returns ``(tally, tally_end)``:
    ``tally_end`` (None without ``end_of``) has the same detection area and each-object
    figures, with P / R / F1 / centre error against the position at the window's end."""
    from evcollide.host.metrics import Tally, score_window, split_truth
    from evcollide.host.pipeline import RunConfig, run as run_pipeline
    params = run.params
    cfg = RunConfig(params=params, warp=run.warp, engine=args.engine,
                    cluster_method=args.cluster, max_windows=getattr(args, "max_windows", None),
                    **future_config(args, cam, params))
    tally = Tally()
    tally_end = Tally() if end_of is not None else None
    for out in run_pipeline(rec, cam, omega, cfg, chunks=chunks):
        boxes = truth_of(out)
        req, ign = split_truth(boxes, params.min_extent)
        each_truth = truth_mask_each(req, ign, params, args.cluster, cam.height, cam.width,
                                     args.iou)
        tally.add(score_window(req, out.detections, ign, args.iou, mask=out.mask,
                               scale=params.binning), out.index, each_truth)
        if tally_end is not None:
            ends = end_boxes(boxes, end_of(out), params.min_extent)
            tally_end.add(score_window(req, out.detections, ign, args.iou, mask=out.mask,
                                       scale=params.binning, iou_truth=ends), out.index)
        if bar is not None:
            bar.update(1)
    return tally, tally_end


def truth_mask_each(req, ign, params, cluster: str, height: int, width: int,
                    iou: float) -> bool:
    """"Each object" of one window with the truth as mask (host.metrics.truth_mask): the
    required boxes filled, clustered with the run's method, ``eps`` and ``min_extent``."""
    from evcollide.host.cluster import cluster_mask
    from evcollide.host.metrics import score_window, truth_mask
    m = truth_mask(req, height, width)
    det = cluster_mask(m, eps=params.eps, min_samples=params.min_samples,
                       min_extent=params.min_extent, method=cluster)
    return score_window(req, det, ign, iou, mask=m).each_object


def truth_frame(warp: str) -> str:
    """The ground-truth frame of a warp: ``warped`` (the camera frame at the warp's reference
    time) for the compensating warps ``pinhole`` and ``seed``, ``image`` for ``none``."""
    return "image" if warp == "none" else "warped"


def _modes_tally(rec, chunks, run: Run, args, bar=None):
    """Score the ego-motion modes prototype: each window against the truth of its own span
    (frame of its own warp reference)."""
    from evcollide.host.adaptive import run_modes
    from evcollide.host.metrics import Tally, score_window, split_truth
    from evcollide.host.pipeline import OmegaSource
    cam = rec.camera()
    omega = OmegaSource(cam, imu=rec.imu(), window_us=run.modes.quantum_us(run.params))
    filt = future_config(args, cam, run.params)["event_filter"]
    frame = truth_frame(run.warp)
    tally, tally_end = Tally(), Tally()
    for out in run_modes(rec, cam, omega, run.params, run.modes, run.warp, args.cluster,
                         chunks=iter(chunks), event_filter=filt, engine=args.engine):
        p = out.extra.pop("params")
        length = out.t_end_us - out.t_start_us
        ref = p.warp_origin_us if frame == "warped" else 0
        boxes = rec.ground_truth(length, out.t_start_us, frame, ref)
        boxes = boxes[0] if boxes else []
        ends = rec.ground_truth(length, out.t_start_us, frame, ref, extent="end")
        ends = end_boxes(boxes, ends[0] if ends else [], p.min_extent)
        req, ign = split_truth(boxes, p.min_extent)
        each_truth = truth_mask_each(req, ign, p, args.cluster, cam.height, cam.width,
                                     args.iou)
        tally.add(score_window(req, out.detections, ign, args.iou, mask=out.mask), out.index,
                  each_truth)
        tally_end.add(score_window(req, out.detections, ign, args.iou, mask=out.mask,
                                   iou_truth=ends), out.index)
        if bar is not None:
            bar.update(1)
    return tally, tally_end


def _scene_tally(rec, chunks, run: Run, args, fine_truth: dict, bar=None):
    from evcollide.host.pipeline import OmegaSource
    if run.modes is not None:
        return _modes_tally(rec, chunks, run, args, bar)
    cam = rec.camera()
    params = run.params
    from evcollide.host.adaptive import profile_quantum_us
    omega = OmegaSource(cam, imu=rec.imu(), window_us=profile_quantum_us(params)
                        if params.has_modes else params.window_us)
    t0 = rec.first_event_us()
    adaptive = future_config(args, cam, params)["adaptive"]
    if params.has_modes:
        # Ego-motion modes: each window is scored against the truth of its own span (its
        # mode's length), in the frame of its warp reference (the start).
        def span_truth(out, extent="window"):
            length = out.t_end_us - out.t_start_us
            ref_k = params.warp_origin_us if truth_frame(run.warp) == "warped" else 0
            got = rec.ground_truth(length, out.t_start_us, truth_frame(run.warp), ref_k,
                                   extent=extent)
            return got[0] if got else []
        return _score_run(rec, cam, omega, run, args, span_truth, iter(chunks), bar,
                          end_of=lambda out: span_truth(out, "end"))
    step = params.window_us if adaptive is None else adaptive.quantum_us
    # A compensating warp puts the mask in the camera frame at its reference time (window
    # start or centre): the truth follows it (SyntheticRecording.ground_truth, frame
    # "warped"); without one, the image.
    frame = truth_frame(run.warp)
    ref = params.warp_origin_us if frame == "warped" and adaptive is None else 0
    if (step, frame, ref) not in fine_truth:
        fine_truth[step, frame, ref] = rec.ground_truth(step, frame=frame, reference_us=ref)
    truth = fine_truth[step, frame, ref]
    end_of = None
    if adaptive is None:
        if (step, frame, ref, "end") not in fine_truth:
            fine_truth[step, frame, ref, "end"] = rec.ground_truth(
                step, frame=frame, reference_us=ref, extent="end")
        at_end = fine_truth[step, frame, ref, "end"]

        def truth_of(out):
            return truth[out.index] if out.index < len(truth) else []

        def end_of(out):
            return at_end[out.index] if out.index < len(at_end) else []
    else:
        # An object is required in an adaptive window when it moves in the fixed window of
        # the profile that holds the window's start: the demand does not shrink with the
        # window (objects move less than 0.5 px in a 2.5 ms window).
        w = params.window_us
        if (w, frame, 0) not in fine_truth:
            fine_truth[w, frame, 0] = rec.ground_truth(w, frame=frame)
        base = fine_truth[w, frame, 0]

        def truth_of(out):
            k = (out.t_start_us - t0) // w
            moving = {b.object_id for b in base[k] if b.moving} if k < len(base) else set()
            if frame == "warped" and rec.config.rotates:
                # the warp's reference time depends on this window's length
                length = out.t_end_us - out.t_start_us
                ref_k = params.replace(window_us=length).warp_origin_us
                boxes = rec.ground_truth(length, out.t_start_us, frame, ref_k)
                boxes = boxes[0] if boxes else []
            else:
                boxes = merge_truth(truth, t0, step, out.t_start_us, out.t_end_us)
            return [replace(b, moving=b.object_id in moving) for b in boxes]
    return _score_run(rec, cam, omega, run, args, truth_of, chunks=iter(chunks), bar=bar,
                      end_of=end_of)


def _preset_names(args) -> list[str]:
    from evcollide.host.scenarios import EXTRA_PRESETS, PRESETS
    if args.preset:
        names = []
        for n in args.preset:
            for v in _split(n):
                if v == "all":
                    names.extend(k for k in PRESETS if k not in names)
                    continue
                if v not in PRESETS and v not in EXTRA_PRESETS:
                    raise InputError.option("--preset", f"unknown preset {v!r}; presets: "
                                            f"{', '.join([*PRESETS, *EXTRA_PRESETS])}")
                names.append(v)
        return names
    return [] if args.recording else list(PRESETS)


def _overrides(args) -> dict:
    from evcollide.host.scenarios import parse_override
    return dict(parse_override(t) for t in (args.set or ()))


def _evaluate_presets(runs, names, seeds, args, show_bar: bool) -> None:
    from evcollide.host.scenarios import make_scene
    over = _overrides(args)
    windows = int(math.ceil(args.duration * 1e6 / min(r.params.window_us for r in runs)))
    adaptive = getattr(args, "adaptive_window", None) is not None
    bar = _bar(None if adaptive else windows * len(names) * len(seeds) * len(runs),
               show_bar, "presets")
    try:
        for name in names:
            for seed in seeds:
                rec = make_scene(name, seed=seed, duration_s=args.duration, **over)
                chunks = list(rec.chunks())
                fine: dict = {}
                for r in runs:
                    t, t_end = _scene_tally(rec, chunks, r, args, fine, bar)
                    if name in r.presets:
                        r.presets[name].merge(t)
                    else:
                        r.presets[name] = t
                    if t_end is not None:
                        if name in r.presets_end:
                            r.presets_end[name].merge(t_end)
                        else:
                            r.presets_end[name] = t_end
    finally:
        if bar is not None:
            bar.close()


def _recording_setup(path: str, run: Run, args):
    from evcollide.host.cli import _camera, _omega_source, open_input
    p = Path(path)
    rec = open_input(p, args)
    cam = _camera(args, rec)
    omega = _omega_source(args, rec, cam, run.params)
    warp = run.warp
    note = None
    if warp == "pinhole" and not cam.has_intrinsics:
        warp, note = "none", (f"{p.name}: no intrinsics (give --intrinsics or --calib): "
                              f"pinhole replaced by none")
    elif warp in ("pinhole", "seed") and not omega.available:
        warp, note = "none", f"{p.name}: no angular velocity: {run.warp} replaced by none"
    return rec, cam, omega, warp, note


def _evaluate_recordings(runs, args, show_bar: bool) -> None:
    from evcollide.host.pipeline import frame_checked
    from evcollide.host.cli import (SUPPORT_AUTO_MAX_HZ, auto_binning, noise_limits,
                                    auto_support)
    from evcollide.host.realtruth import estimate_noise_hz, iter_recording_truth
    from evcollide.host.windows import iter_windows
    for path in args.recording or ():
        truths: dict = {}
        noise_hz = None
        for r in runs:
            if r.modes is not None:
                note = ("--motion-profile applies to the presets only: recordings run the main "
                        "profile")
                if note not in r.notes:
                    r.notes.append(note)
            rec, cam, omega, warp, note = _recording_setup(path, r, args)
            for n in (note, omega.note):
                if n and n not in r.notes:
                    r.notes.append(n)
            params = r.params
            adaptive = future_config(args, cam, params)["adaptive"]
            key = (params.window_us, adaptive, params.moving_window_us,
                   params.motion_switch_rad_s)
            if key not in truths:
                from evcollide.host.adaptive import (iter_adaptive_windows,
                                                     iter_profile_windows, profile_quantum_us)
                src = frame_checked(rec.chunks(), cam.width, cam.height, rec.where)
                step = (adaptive.quantum_us if adaptive is not None else
                        profile_quantum_us(params) if params.has_modes else params.window_us)
                wins = iter_windows(src, step, source=str(rec.path),
                                    origin_kind=rec.origin_kind, where=rec.where)
                if adaptive is not None:
                    wins = iter_adaptive_windows(wins, adaptive)
                if params.has_modes:
                    # the truth of the same windows the run makes (each in its mode)
                    wins = (w for w, _ in iter_profile_windows(wins, params,
                                                               omega.camera_omega))
                out = []
                for boxes in iter_recording_truth(wins, cam.width, cam.height):
                    out.append(boxes)
                    if args.max_windows is not None and len(out) > args.max_windows:
                        break
                truths[key] = out
            truth = truths[key]
            if noise_hz is None:
                seen = None
                if args.add_noise_hz:
                    from evcollide.host.filters import add_background_activity
                    seen = add_background_activity(rec.chunks(), cam.width, cam.height,
                                                   args.add_noise_hz, seed=0)
                noise_hz = estimate_noise_hz(rec, cam.width, cam.height, chunks=seen)
            params, note = auto_support(args, params, rec, cam, noise_hz)
            # a run that keeps k < 2 on a noisy recording is told what would hold it
            lim = noise_limits(params)
            if note is None and lim.k1 < noise_hz <= SUPPORT_AUTO_MAX_HZ \
                    and params.support < 2:
                held = (f"more than the support filter k = 1 holds (about {lim.k1:g} Hz)"
                        if params.support == 1 else "and this run has no support filter "
                        f"(k = 1 holds about {lim.k1:g} Hz)")
                note = (f"{Path(path).name}: background activity about {noise_hz:.1f} Hz "
                        f"per pixel (first second), {held}; --support 2 holds about "
                        f"{lim.k2:g} Hz")
            if note and note not in r.notes:
                r.notes.append(note)
            params, note = auto_binning(args, params, rec, cam, noise_hz)
            if note and note not in r.notes:
                r.notes.append(note)
            bar = _bar(None, show_bar, Path(path).name)
            run_w = Run(r.profile, params, warp)
            chunks = None
            if args.add_noise_hz:
                from evcollide.host.filters import add_background_activity
                chunks = add_background_activity(rec.chunks(), cam.width, cam.height,
                                                 args.add_noise_hz, seed=0)
                note = (f"{Path(path).name}: {args.add_noise_hz:g} Hz per pixel of background "
                        f"activity added (seed 0)")
                if note not in r.notes:
                    r.notes.append(note)
            try:
                t, _ = _score_run(rec, cam, omega, run_w, args,
                               lambda o: truth[o.index] if o.index < len(truth) else [],
                               chunks=chunks, bar=bar)
            finally:
                if bar is not None:
                    bar.close()
            r.recordings[str(path)] = (warp, t)
            r.recording_info[str(path)] = {"support": int(params.support),
                                           "binning": int(params.binning),
                                           "noise_hz": round(float(noise_hz), 3)}


# ----------------------------------------------------------------------------- output

def _pct(v: float) -> str:
    return f"{100.0 * v:6.2f}"


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _pctn(v: float) -> str:
    return "   n/a" if _missing(v) else _pct(v)


def _num(v: float, fmt: str = "5.2f") -> str:
    return "  n/a" if _missing(v) else format(v, fmt)


def _preset_table(run: Run) -> str:
    """Table 5.1's shape plus P / R / F1 / centre error at IoU 0.5 against the union box and,
    when measured, P / R / F1 against the position at the window's end ("at end")."""
    end = bool(run.presets_end)
    head = (f"{'Sequence':18s} {'Windows':>7s}  {'Detection area [%]':>18s}  "
            f"{'Each object [%]':>15s}  {'Truth mask [%]':>14s}  {'Precision':>9s} "
            f"{'Recall':>6s} {'F1':>5s} "
            f"{'Centre [px]':>11s}" + (f"  {'P at end':>8s} {'R at end':>8s} "
                                        f"{'F1 at end':>9s}" if end else ""))
    lines = [head, "-" * len(head)]
    rows = [(n, t, run.presets_end.get(n)) for n, t in run.presets.items()]
    rows.append(("Total", run.overall(), run.overall(end=True) if end else None))
    for name, t, t_end in rows:
        s = t.summary()
        if name == "Total":
            lines.append("-" * len(head))
        line = (f"{name:18s} {s['windows']:7d}  {_pct(s['detection_area']):>18s}  "
                f"{_pct(s['each_object']):>15s}  {_pctn(s['each_object_truth_mask']):>14s}  "
                f"{_num(s['precision']):>9s} "
                f"{_num(s['recall']):>6s} {_num(s['f1']):>5s} "
                f"{_num(s['centre_error_px'], '5.1f'):>11s}")
        if end and t_end is not None:
            e = t_end.summary()
            line += (f"  {_num(e['precision']):>8s} {_num(e['recall']):>8s} "
                     f"{_num(e['f1']):>9s}")
        lines.append(line)
    return "\n".join(lines)


def _compare_table(runs: list[Run]) -> str:
    names = list(runs[0].presets)
    w = max(16, max(len(r.label) for r in runs) + 1)
    head = f"{'Sequence':18s}" + "".join(f" {r.label:>{w}s}" for r in runs)
    sub = f"{'':18s}" + "".join(f" {'area % / each %':>{w}s}" for _ in runs)
    lines = [head, sub, "-" * len(head)]
    for name in names + ["Total"]:
        cells = []
        for r in runs:
            s = (r.overall() if name == "Total" else r.presets[name]).summary()
            cell = f"{100 * s['detection_area']:.2f} / {100 * s['each_object']:.2f}"
            cells.append(f" {cell:>{w}s}")
        lines.append(f"{name:18s}" + "".join(cells))
    return "\n".join(lines)


def _recording_table(runs: list[Run]) -> str:
    head = (f"{'Recording':24s} {'Run':>22s} {'Warp':>7s} {'Windows':>7s} {'w/ obj':>6s} "
            f"{'Found [%]':>9s} {'False alarm [%]':>15s} {'Area [%]':>8s} {'Each [%]':>8s} "
            f"{'Truth mask [%]':>14s} "
            f"{'P':>5s} {'R':>5s} {'F1':>5s}")
    lines = [head, "-" * len(head)]
    for r in runs:
        for path, (warp, t) in r.recordings.items():
            s = t.summary()
            lines.append(f"{Path(path).name[:24]:24s} {r.label:>22s} {warp:>7s} "
                         f"{s['windows']:7d} {s['windows_with_objects']:6d} "
                         f"{_pct(s['found']):>9s} {_pct(s['false_alarm_rate']):>15s} "
                         f"{_pct(s['detection_area']):>8s} {_pct(s['each_object']):>8s} "
                         f"{_pctn(s['each_object_truth_mask']):>14s} "
                         f"{_num(s['precision']):>5s} {_num(s['recall']):>5s} "
                         f"{_num(s['f1']):>5s}")
    return "\n".join(lines)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return _clean(float(v))
    return v


def _iou_keys(summary: dict) -> dict:
    return {k: summary[k] for k in ("precision", "recall", "f1", "centre_error_px", "tp", "fp",
                                    "fn")}


def _run_doc(r: Run) -> dict:
    modes = None if r.modes is None else {
        "moving": asdict(r.modes.moving), "switch_rad_s": r.modes.switch_rad_s,
        "rank": r.modes.rank, "lookback_us": r.modes.lookback_us,
        "two_sided": r.modes.two_sided, "clip_view": r.modes.clip_view,
        "slope": r.modes.slope, "z": r.modes.z}
    end = {"overall": r.overall(end=True).summary() if r.presets_end else None,
           "presets": {n: _iou_keys(t.summary()) for n, t in r.presets_end.items()}}
    if end["overall"] is not None:
        end["overall"] = _iou_keys(end["overall"])
    return {"profile": r.profile, "warp": r.warp, "params": asdict(r.params), "modes": modes,
            "position_at_end": end,
            "overall": r.overall().summary() if r.presets else None,
            "presets": {n: t.summary() for n, t in r.presets.items()},
            "recordings": {p: dict(t.summary(), warp=w, **r.recording_info.get(p, {}))
                           for p, (w, t) in r.recordings.items()},
            "notes": list(r.notes)}


# ----------------------------------------------------------------------------- sweeps

def _sweeps(runs: list[Run], args, seeds, out_dir: Path, show_bar: bool) -> dict:
    """Detection area and F1 against rotation rate and noise rate, per warp, for the first
    run's profile on ``args.sweep_preset``; writes rotation.png and noise.png."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evcollide.host.metrics import Tally
    from evcollide.host.scenarios import PRESETS, make_scene
    if args.sweep_preset not in PRESETS:
        raise InputError.option("--sweep-preset", f"unknown preset {args.sweep_preset!r}")
    base = runs[0]
    sweep_runs = [Run(base.profile, base.params, w, modes=base.modes) for w in ALL_WARPS]
    spec = (("rotation", "rotation_dps", ROTATION_SWEEP_DPS, "peak rotation rate [deg/s]"),
            ("noise", "noise_hz", NOISE_SWEEP_HZ, "noise rate [Hz per pixel]"))
    doc = {"preset": args.sweep_preset, "profile": base.profile,
           "duration_s": args.sweep_duration, "seeds": list(seeds)}
    sub = argparse.Namespace(**vars(args))
    sub.max_windows = None
    total = len(spec[0][2]) + len(spec[1][2])
    bar = _bar(total * len(seeds), show_bar, "sweeps")
    try:
        for key, param, values, xlabel in spec:
            res = {w: {"detection_area": [], "f1": [], "each_object": []} for w in ALL_WARPS}
            for v in values:
                tallies = {w: Tally() for w in ALL_WARPS}
                for seed in seeds:
                    rec = make_scene(args.sweep_preset, seed=seed,
                                     duration_s=args.sweep_duration, **{param: v})
                    chunks = list(rec.chunks())
                    fine: dict = {}
                    for r in sweep_runs:
                        tallies[r.warp].merge(_scene_tally(rec, chunks, r, sub, fine)[0])
                    if bar is not None:
                        bar.update(1)
                for w in ALL_WARPS:
                    s = tallies[w].summary()
                    for m in res[w]:
                        res[w][m].append(s[m])
            doc[key] = {"parameter": param, "values": list(values), "warps": res}
            fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
            for w in ALL_WARPS:
                axes[0].plot(values, [100 * v for v in res[w]["detection_area"]], "o-",
                             label=w)
                axes[1].plot(values, res[w]["f1"], "o-", label=w)
            axes[0].set_ylabel("detection area [%]")
            axes[1].set_ylabel("F1 (IoU >= 0.5)")
            for ax in axes:
                ax.set_xscale("symlog", linthresh=1.0 if key == "rotation" else 0.1)
                ax.set_xlabel(xlabel)
                ax.grid(alpha=0.3)
                ax.legend()
            fig.suptitle(f"{args.sweep_preset}, profile {base.profile}, "
                         f"{args.sweep_duration:g} s x {len(seeds)} seed(s)")
            fig.savefig(out_dir / f"{key}.png", dpi=90)
            plt.close(fig)
    finally:
        if bar is not None:
            bar.close()
    return doc


# ----------------------------------------------------------------------------- command

def run_evaluate(args) -> int:
    from evcollide.host.cluster import METHODS
    if args.cluster not in METHODS:
        raise InputError.option("--cluster", f"must be one of {', '.join(METHODS)}, not "
                                f"{args.cluster!r}")
    if not math.isfinite(args.duration) or args.duration <= 0 or args.duration > 60:
        raise InputError.option("--duration", f"must be in (0, 60] seconds, not "
                                f"{args.duration}")
    if not 0 < args.iou <= 1:
        raise InputError.option("--iou", f"must be in (0, 1], not {args.iou}")
    if args.max_windows is not None and args.max_windows < 1:
        raise InputError.option("--max-windows", f"must be >= 1, not {args.max_windows}")
    noise = args.add_noise_hz
    if noise is not None:
        if not (math.isfinite(noise) and noise >= 0):
            raise InputError.option("--add-noise-hz", f"must be a rate >= 0 Hz, not {noise}")
        if not args.recording:
            raise InputError.option("--add-noise-hz", "applies to --recording (presets: "
                                    "--set noise_hz=RATE)")
    runs = _runs(args)
    names = _preset_names(args)
    seeds = args.seed or [DEFAULT_SEED]
    if any(s < 0 for s in seeds):
        raise InputError.option("--seed", "must be >= 0")
    _overrides(args)                                  # bad --set values fail before any work
    plot_dir = Path(args.plot) if args.plot else None
    if plot_dir is not None:
        try:
            plot_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{plot_dir}: cannot create the folder ({e.strerror})")
    show_bar = not args.quiet and sys.stderr.isatty()
    t_start = time.perf_counter()
    if names:
        _evaluate_presets(runs, names, seeds, args, show_bar)
    if args.recording:
        _evaluate_recordings(runs, args, show_bar)
    sweeps = _sweeps(runs, args, seeds, plot_dir, show_bar) if plot_dir is not None else None
    elapsed = time.perf_counter() - t_start

    filt = [f"{k} {getattr(args, k)}" for k in ("activity_us", "polarity", "adaptive_window")
            if getattr(args, k, None) is not None]
    print(f"evaluate: engine {args.engine}, cluster {args.cluster}"
          + (f", {', '.join(filt)}" if filt else "")
          + (f"; presets: seed(s) {', '.join(map(str, seeds))}, {args.duration:g} s each"
             if names else ""))
    if names:
        for r in runs:
            modes = "" if r.modes is None else (
                f" (from {r.modes.switch_rad_s:g} rad/s: {r.modes.moving.window_us / 1000:g} ms"
                f", erosion rank {r.modes.rank}"
                + (", two-sided" if r.modes.two_sided else "")
                + (", clipped to the end view" if r.modes.clip_view else "")
                + (", warp with the rate's slope" if r.modes.slope else "")
                + (f", significance floor z {r.modes.z:g}" if r.modes.z else "") + ")")
            print(f"\nprofile {r.profile}, warp {r.warp}, window {r.params.window_us / 1000:g} ms"
                  + modes)
            print(_preset_table(r))
        if len(runs) > 1:
            print("\nside by side")
            print(_compare_table(runs))
    if args.recording:
        print("\nrecordings (truth from their events; static camera)")
        print(_recording_table(runs))
    for r in runs:
        for n in r.notes:
            print(f"note: {n}")
    if plot_dir is not None:
        print(f"\nsweeps of {args.sweep_preset}: {plot_dir}/rotation.png, {plot_dir}/noise.png")
    print(f"({elapsed:.1f} s)")

    if args.json:
        first = runs[0]
        doc = {"engine": args.engine, "cluster": args.cluster, "seeds": list(seeds),
               "duration_s": args.duration, "iou": args.iou,
               "future_work": {k: getattr(args, k, None) for k in
                               ("activity_us", "polarity", "adaptive_window", "window_min_ms",
                                "window_max_ms")},
               "profile": first.profile, "warp": first.warp,
               "overall": first.overall().summary() if first.presets else None,
               "presets": {n: t.summary() for n, t in first.presets.items()},
               "recordings": {p: dict(t.summary(), warp=w, **first.recording_info.get(p, {}))
                              for p, (w, t) in first.recordings.items()},
               "runs": [_run_doc(r) for r in runs], "seconds": round(elapsed, 2)}
        if sweeps is not None:
            doc["sweeps"] = sweeps
        write_json(args.json, _clean(doc))
    return 0
