"""The ``evcollide`` command line.

Every bad input ends in one line on stderr, ``evcollide: error: <file:line or option>: ...``,
and exit status 2, never a traceback; outputs of the windows already processed are kept.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evcollide.golden.params import (EDGE_FORMS, FLOOR_Z_MAX, MORPHOLOGIES, PROFILES, SCORES,
                                     WARP_REFERENCES, WARPS, profile)
from evcollide.golden.types import Camera
from evcollide.host.errors import InputError, write_json
from evcollide.host.readers import FORMATS

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option in one line (no usage block) with exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        raise InputError(message)


# ----------------------------------------------------------------------------- option parsing

def _floats(name: str, text: str, n: int) -> list[float]:
    parts = text.replace(" ", "").split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError.option(name, f"expected {n} comma-separated numbers, not {text!r}")
    if len(vals) != n or not all(np.isfinite(vals)):
        raise InputError.option(name, f"expected {n} comma-separated finite numbers, not "
                                f"{text!r}")
    return vals


def _frame(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        w, h = int(w), int(h)
    except ValueError:
        raise InputError.option("--frame", f"expected WxH such as 240x180, not {text!r}")
    if w <= 0 or h <= 0 or w > 4096 or h > 4096:
        raise InputError.option("--frame", f"width and height must be in 1..4096, not {text!r}")
    return w, h


def _positive(name: str, value: float) -> float:
    if not np.isfinite(value) or value <= 0:
        raise InputError.option(name, f"must be a positive number, not {value!r}")
    return value


def _add_input_options(p: argparse.ArgumentParser) -> None:
    """A recording's format, IMU and camera options (detect, evaluate, cosim, run)."""
    p.add_argument("--format", default=None, help=", ".join(FORMATS) + " (default: from the "
                                                  "content)")
    p.add_argument("--topic", default=None, help="a ROS bag's event topic (default: its first)")
    p.add_argument("--sensor", default=None, help="an AEDAT 2.0 / 3.x file's sensor when its "
                                                  "header names none (DAVIS240, DVS128, ...)")
    p.add_argument("--imu", default=None, help="IMU file (t_us gx gy gz, or RPG imu.txt)")
    p.add_argument("--imu-offset-us", type=int, default=0, help="added to IMU timestamps")
    p.add_argument("--imu-mode", default="offline", help="offline or causal")
    p.add_argument("--imu-rotation", default=None, help="IMU-to-camera rotation, 9 numbers")
    p.add_argument("--calib", default=None, help="RPG calib.txt (fx fy cx cy k1 k2 p1 p2 k3)")
    p.add_argument("--intrinsics", default=None, help="fx,fy,cx,cy in pixels")
    p.add_argument("--gyro", default=None, help="constant angular velocity wx,wy,wz (rad/s)")
    p.add_argument("--gyro-bias", default="auto", metavar="auto|none|WX,WY,WZ",
                   help="gyro bias subtracted from the IMU (rad/s, IMU frame); auto: the "
                        "median of a still first second (default)")
    p.add_argument("--frame", default=None, help="sensor size WxH")


def _add_algorithm_options(p: argparse.ArgumentParser, support_auto: bool = True) -> None:
    """The algorithm options; ``support_auto``: also ``--support-auto`` (detect and evaluate,
    where the host chooses k; not ``run``, whose k is the bitstream's)."""
    g = p.add_argument_group("algorithm")
    g.add_argument("--profile", default="default", help=f"one of {', '.join(PROFILES)}")
    g.add_argument("--window-ms", type=float, default=None, help="window length (10 ms)")
    g.add_argument("--moving-window-ms", type=float, default=None,
                   help="a profile with ego-motion modes (modes): the rotating windows' length "
                        "(20 ms); --window-ms sets the still ones'")
    g.add_argument("--moving-two-sided", action=argparse.BooleanOptionalAction, default=None,
                   help="a profile with ego-motion modes: the rotating windows' time test also "
                        "passes pixels whose mean is the threshold before the global mean "
                        "(the default: on; modes: off)")
    g.add_argument("--moving-floor-z", type=float, default=None, metavar="Z",
                   help="a profile with ego-motion modes: a rotating window's pixel of c <= 4 "
                        "events must pass max(threshold, Z / sqrt(12 c)) (0: off; the "
                        "default's 1)")
    g.add_argument("--moving-clip-view", action=argparse.BooleanOptionalAction, default=None,
                   help="a profile with ego-motion modes: the rotating windows' time test only "
                        "where the scene is in view at the window's start and end (the "
                        "default: on; modes: off)")
    g.add_argument("--moving-edge-ref", action=argparse.BooleanOptionalAction, default=None,
                   help="a profile with ego-motion modes and the view clip: a rotating window "
                        "also tests the pixels outside the clip, each against the part of the "
                        "window its scene was in view (every engine; off by default; "
                        "--profile edge)")
    g.add_argument("--edge-form", choices=EDGE_FORMS, default=None,
                   help="the float engine's view fraction of a strip pixel under the edge "
                        "reference: linear (the default: from each border's depth line, the "
                        "form the golden model and the RTL quantise) or exact (the warp "
                        "inverted per pixel)")
    g.add_argument("--threshold-ms", type=float, default=None,
                   help="time-score threshold (2 ms at a 10 ms window, scaled with it)")
    g.add_argument("--adaptive-a", type=float, default=None,
                   help="adaptive threshold slope, fraction of the window per rad/s")
    g.add_argument("--threshold-cap", default=None, metavar="FRACTION|none",
                   help="largest threshold of the adaptive schedule, a fraction of the window "
                        "in [-1, 1] (min(b + a|omega|, cap)), or none")
    g.add_argument("--gate-rad-s", default=None, metavar="RATE|none",
                   help="rotation rate (rad/s) from which the threshold is 1 (nothing passes), "
                        "or none")
    g.add_argument("--warp-reference", default=None,
                   help="time the warp compensates to: start (as published) or centre")
    g.add_argument("--score", default=None, help=f"one of {', '.join(SCORES)}")
    g.add_argument("--count-min", type=int, default=None)
    g.add_argument("--morphology", default=None, help=f"one of {', '.join(MORPHOLOGIES)}")
    g.add_argument("--erode-rank", type=int, default=None, metavar="K",
                   help="the opening's 4x4 erosion keeps a pixel when K of its 16 are set (16: "
                        "the AND of 16, as published; below 16 outside the frame counts as "
                        "clear)")
    g.add_argument("--support", type=int, default=None, metavar="K",
                   help="support filter before the morphology: keep a mask pixel only when K "
                        "of its 4 neighbours before it in raster order (W, NW, N, NE) are set "
                        "(0: off; the default profile's 1)")
    if support_auto:
        g.add_argument("--support-auto", action=argparse.BooleanOptionalAction, default=True,
                       help="recordings: a run with the support filter (k = 1) uses k = 2 when "
                            "the recording's background activity, estimated over its "
                            "first second, exceeds 1.2 Hz per pixel (default on; off with "
                            "--support K)")
    g.add_argument("--binning", type=int, default=None, help="1, 2, 4 or 8")
    if support_auto:
        g.add_argument("--binning-auto", action=argparse.BooleanOptionalAction, default=True,
                       help="recordings: a run with the support filter and binning 1 bins 2 x 2 "
                            "on frames narrower than 640 px when the background activity over "
                            "the first second is at most 0.15 Hz per pixel (default on; off "
                            "with --binning B)")
    g.add_argument("--warp", default=None, help=f"one of {', '.join(WARPS)} (default: pinhole, "
                                                 f"or none with a note when the recording "
                                                 f"has no intrinsics or no angular velocity)")
    g.add_argument("--flicker-lock", default=None, metavar="R|none",
                   help="drop detections whose events lock to 100 / 120 Hz light with R >= "
                        "this (a lamp, a screen; the default profile's 0.8); none keeps them")
    g.add_argument("--flicker-filter", dest="flicker_filter_us", default=None, metavar="US|none",
                   help="drop events whose pixel fired with their polarity in two of the four "
                        "periods of 100 / 120 Hz light before them, within US microseconds (a "
                        "room lit by flickering lamps; the default profile's 500); none keeps "
                        "them")
    g.add_argument("--track-split", action=argparse.BooleanOptionalAction, default=None,
                   help="split a cluster that holds the predicted centres of two tracks "
                        "moving apart (objects that touch or cross; host side, every engine; "
                        "the default profile: on, the others: off)")
    g.add_argument("--engine", default="float", help="float, golden or rtl")
    g.add_argument("--cluster", default="fast",
                   help="fast (exact DBSCAN fast path), sklearn, optics, meanshift or kmeans")


def support_option(args) -> int | None:
    """``--support K`` checked (0..4), or None when not given (detect, evaluate, build)."""
    support = getattr(args, "support", None)
    if support is not None and not 0 <= support <= 4:
        raise InputError.option("--support", f"must be in 0..4, not {support}")
    return support


def _number_or_none(option: str, text, ok, what: str) -> float | None:
    """``text`` of ``option`` as a float that ``ok`` accepts, or None for ``none``."""
    if str(text).strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not ok(value):
        raise InputError.option(option, f"must be {what}, not {text!r}")
    return value


def _params(args):
    if args.profile not in PROFILES:
        raise InputError.option("--profile", f"must be one of {', '.join(PROFILES)}, not "
                                f"{args.profile!r}")
    base = PROFILES[args.profile]
    window_us = base.window_us
    if args.window_ms is not None:
        window_us = int(round(_positive("--window-ms", args.window_ms) * 1000))
        if window_us < 100 or window_us > 10_000_000:
            raise InputError.option("--window-ms", f"must be in 0.1..10000, not {args.window_ms}")
    threshold = None
    if args.threshold_ms is not None:
        if not np.isfinite(args.threshold_ms):
            raise InputError.option("--threshold-ms", "must be a finite number")
        threshold = args.threshold_ms * 1000 / window_us
    if args.warp is not None and args.warp not in WARPS:
        raise InputError.option("--warp", f"must be one of {', '.join(WARPS)}, not {args.warp!r}")
    for name, val, allowed in (("--score", args.score, SCORES),
                               ("--morphology", args.morphology, MORPHOLOGIES)):
        if val is not None and val not in allowed:
            raise InputError.option(name, f"must be one of {', '.join(allowed)}, not {val!r}")
    if args.binning is not None and args.binning not in (1, 2, 4, 8):
        raise InputError.option("--binning", f"must be 1, 2, 4 or 8, not {args.binning}")
    if args.count_min is not None and args.count_min < 1:
        raise InputError.option("--count-min", f"must be >= 1, not {args.count_min}")
    moving_us = None
    if getattr(args, "moving_window_ms", None) is not None:
        if not base.has_modes:
            raise InputError.option("--moving-window-ms", f"needs a profile with ego-motion "
                                    f"modes (modes), not {args.profile}")
        moving_us = int(round(_positive("--moving-window-ms", args.moving_window_ms) * 1000))
        if moving_us < 100 or moving_us > 10_000_000:
            raise InputError.option("--moving-window-ms", f"must be in 0.1..10000, not "
                                    f"{args.moving_window_ms}")
    moving_test = {}
    for option, field in (("--moving-two-sided", "moving_two_sided"),
                          ("--moving-floor-z", "moving_floor_z"),
                          ("--moving-clip-view", "moving_clip_view"),
                          ("--moving-edge-ref", "moving_edge_ref")):
        v = getattr(args, field, None)
        if v is None:
            continue
        if field == "moving_floor_z":
            if not (np.isfinite(v) and 0.0 <= v <= FLOOR_Z_MAX):
                raise InputError.option(option, f"must be a number in [0, {FLOOR_Z_MAX}], not "
                                        f"{v}")
            v = float(v)
        if not base.has_modes:
            raise InputError.option(option, f"needs a profile with ego-motion modes (default), "
                                    f"not {args.profile}")
        moving_test[field] = v
    rank = getattr(args, "erode_rank", None)
    if rank is not None and not 1 <= rank <= 16:
        raise InputError.option("--erode-rank", f"must be in 1..16, not {rank}")
    support = support_option(args)
    try:
        params = profile(args.profile, window_us=window_us, threshold=threshold,
                         adaptive_a=args.adaptive_a, score=args.score,
                         count_min=args.count_min, morphology=args.morphology,
                         binning=args.binning, support=support, erode_rank=rank)
    except ValueError as e:   # a combination the profile's own checks refuse
        raise InputError.option("--profile", f"{args.profile}: {e}") from None
    if moving_us is not None:
        try:
            params = params.replace(moving_window_us=moving_us)
        except ValueError as e:
            raise InputError.option("--moving-window-ms", str(e)) from None
    if getattr(args, "edge_form", None) is not None:
        params = params.replace(edge_form=args.edge_form)
    if moving_test:
        try:
            params = params.replace(**moving_test)
        except ValueError as e:   # e.g. --moving-edge-ref with --no-moving-clip-view
            option = "--" + next(reversed(moving_test)).replace("_", "-")
            raise InputError.option(option, str(e)) from None
    for option, field, ok, what, kind in (
            ("--flicker-lock", "flicker_lock", lambda v: 0.0 < v <= 1.0,
             "a number in (0, 1] or none", float),
            ("--threshold-cap", "threshold_cap", lambda v: -1.0 <= v <= 1.0,
             "a number in [-1, 1] or none", float),
            ("--gate-rad-s", "gate_rad_s", lambda v: np.isfinite(v) and v > 0,
             "a positive number or none", float),
            ("--flicker-filter", "flicker_filter_us",
             lambda v: np.isfinite(v) and v == int(v) and 0 < v < 4166,
             "a whole number of microseconds in 1..4165 or none", int)):
        text = getattr(args, field, None)
        if text is not None:
            v = _number_or_none(option, text, ok, what)
            params = params.replace(**{field: None if v is None else kind(v)})
    if getattr(args, "track_split", None) is not None:
        params = params.replace(track_split=bool(args.track_split))
    ref = getattr(args, "warp_reference", None)
    if ref is not None:
        if ref not in WARP_REFERENCES:
            raise InputError.option("--warp-reference", f"must be one of "
                                    f"{', '.join(WARP_REFERENCES)}, not {ref!r}")
        params = params.replace(warp_reference=ref)
    return params


def open_input(path, args):
    """The recording at ``path`` with the input options of ``args`` (``--format``, ``--topic``,
    ``--sensor``); detect, cosim, run and each of evaluate's ``--recording`` files."""
    from evcollide.host.readers import open_recording
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    return open_recording(path, args.format, getattr(args, "topic", None),
                          getattr(args, "sensor", None))


def _open(args):
    return open_input(args.recording, args)


def _camera(args, rec) -> Camera:
    """Frame size: --frame, else the file's, else the largest coordinate + 1 (a pre-scan).
    Intrinsics: --intrinsics, else --calib, else the recording's own."""
    cam = rec.camera()
    if args.frame is not None:
        w, h = _frame(args.frame)
        cam = cam.with_frame(w, h) if cam is not None else Camera(w, h)
    if cam is None:
        xmax = ymax = -1
        for ch in rec.chunks():
            if ch.events.shape[0]:
                xmax = max(xmax, int(ch.events["x"].max()))
                ymax = max(ymax, int(ch.events["y"].max()))
        if xmax < 0:
            raise InputError(f"{rec.path}: no events")
        cam = Camera(xmax + 1, ymax + 1)
    if args.intrinsics is not None:
        fx, fy, cx, cy = _floats("--intrinsics", args.intrinsics, 4)
        if fx <= 0 or fy <= 0:
            raise InputError.option("--intrinsics", "focal lengths must be positive")
        cam = cam.with_intrinsics(fx, fy, cx, cy)
    elif args.calib is not None:
        from evcollide.host.readers import read_calib
        c = read_calib(Path(args.calib))
        cam = cam.with_intrinsics(c["fx"], c["fy"], c["cx"], c["cy"], c.get("dist"))
    if getattr(args, "imu_rotation", None):
        r = np.array(_floats("--imu-rotation", args.imu_rotation, 9)).reshape(3, 3)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InputError.option("--imu-rotation", "must be a rotation matrix (row major)")
        cam = Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist, r)
    return cam


def _omega_source(args, rec, cam, params):
    from evcollide.host.pipeline import OmegaSource
    gyro = None
    if args.gyro is not None:
        gyro = np.array(_floats("--gyro", args.gyro, 3))
    imu = None
    if args.imu is not None:
        from evcollide.host.readers import read_imu
        imu = read_imu(Path(args.imu), time_offset_us=args.imu_offset_us)
    elif gyro is None:
        imu = rec.imu()
        if imu is not None and args.imu_offset_us:
            from evcollide.golden.types import Imu
            imu = Imu(imu.t_us + int(args.imu_offset_us), imu.gyro, imu.accel, imu.origin,
                      imu.source)
    if args.imu_mode not in ("offline", "causal"):
        raise InputError.option("--imu-mode", f"must be offline or causal, not {args.imu_mode!r}")
    imu, bias, note = _debiased(imu, getattr(args, "gyro_bias", "none"))
    omega = OmegaSource(cam, imu=imu, gyro=gyro, mode=args.imu_mode, window_us=params.window_us)
    omega.note, omega.bias = note, bias
    return omega


def resolve_warp(args, cam: Camera, omega_available: bool) -> tuple[str, str | None]:
    """``(warp, note)``: ``--warp`` as given (its own checks follow where it runs); without
    it ``pinhole``, or ``none`` with a note when the run has no angular velocity (no IMU in the
    recording, no --imu or --gyro: the rate is taken as zero, a still camera) or the camera no
    intrinsics. ``evaluate`` falls back the same way, per recording."""
    if args.warp is not None:
        return args.warp, None
    name = Path(str(getattr(args, "recording", "recording"))).name
    if not omega_available:
        return "none", (f"{name}: no angular velocity (no IMU in the recording; give --imu "
                        f"FILE or --gyro wx,wy,wz): no warp, and the rate taken as zero (a "
                        f"still camera)")
    if not cam.has_intrinsics:
        return "none", (f"{name}: no intrinsics (give --intrinsics or --calib): no warp "
                        f"(--warp pinhole needs them)")
    return "pinhole", None


#: :func:`auto_support`: the rate (Hz per pixel) above which events over most of the frame are
#: a moving scene or flicker, not sensor noise.
SUPPORT_AUTO_MAX_HZ = 10.0
#: :func:`auto_binning`: the frame width below which a quiet small-format recording is binned
#: 2 x 2 (docs/evaluation.md, "Binning").
BINNING_AUTO_MAX_PX = 640


@dataclass(frozen=True)
class NoiseLimits:
    """The background activity (Hz per pixel) one mask chain holds with the support filter at
    k = 1 and k = 2, at binning 1 and 2 x 2, with no false alarm in 20 windows of a still
    scene: the automatic choices' thresholds (docs/evaluation.md, "Background activity")."""
    k1: float
    k2: float
    binned_k1: float
    binned_k2: float


#: The rank-erosion opening of the default (an erosion below 16 of 16, no closing) holds about
#: twice the noise of the `still` profile's closing then opening, whose limits every other
#: chain takes. The highest rate of ``scripts/noise_limits.py`` with no false alarm on
#: 240 x 180, 640 x 480 and 1280 x 720 frames (binned: 240 x 180 and 346 x 260; the larger
#: frame holds less, having more places for noise to pile up).
NOISE_LIMITS_RANK_OPEN = NoiseLimits(k1=2.0, k2=3.0, binned_k1=0.3, binned_k2=0.6)
NOISE_LIMITS_CLOSE_OPEN = NoiseLimits(k1=1.2, k2=3.0, binned_k1=0.15, binned_k2=0.5)


def noise_limits(params) -> NoiseLimits:
    """The :class:`NoiseLimits` of ``params``' mask chain."""
    rank_open = params.morphology == "open" and max(
        params.erode_rank, params.moving_erode_rank or params.erode_rank) < 16
    return NOISE_LIMITS_RANK_OPEN if rank_open else NOISE_LIMITS_CLOSE_OPEN


def auto_binning(args, params, rec, cam, noise_hz: float):
    """``(params, note)``: ``params`` with 2 x 2 binning when ``--binning-auto`` is on (not
    with ``--binning B``), the run has binning 1 and the support filter (the default's family;
    ``dissertation`` keeps its published pixels), the frame is narrower than
    :data:`BINNING_AUTO_MAX_PX` and the recording's background activity ``noise_hz`` is at most
    what the chain holds binned with k = 1 (:func:`noise_limits`); up to what it holds binned
    with k = 2 with the support filter raised from k = 1 to 2 as well, unless ``--support K``
    was given (a binned pixel gathers the noise of four)."""
    if not getattr(args, "binning_auto", False) or getattr(args, "binning", None) is not None \
            or params.binning != 1 or params.support == 0:
        return params, None
    if max(cam.width, cam.height) >= BINNING_AUTO_MAX_PX:
        return params, None
    lim = noise_limits(params)
    raise_k = (noise_hz > lim.binned_k1 and params.support == 1
               and getattr(args, "support", None) is None)
    if noise_hz > (lim.binned_k2 if raise_k else lim.binned_k1):
        return params, None
    name = Path(str(rec.path)).name
    head = (f"{name}: a {cam.width} x {cam.height} frame, sensor noise about {noise_hz:.2f} Hz "
            f"per pixel (first second): binning 2 x 2")
    tail = "so thin and slow objects survive the 4x4 opening (--no-binning-auto keeps 1)"
    if raise_k:
        return params.replace(binning=2, support=2), (
            f"{head} with the support filter k = 2 (k = 1 holds about {lim.binned_k1:g} Hz "
            f"binned), {tail}")
    return params.replace(binning=2), f"{head}, {tail}"


def recording_noise(args, rec, cam) -> float | None:
    """The recording's background activity over its first second (Hz per pixel), or None
    when neither automatic choice needs it."""
    if not (getattr(args, "support_auto", False) or getattr(args, "binning_auto", False)):
        return None
    from evcollide.host.realtruth import estimate_noise_hz
    return estimate_noise_hz(rec, cam.width, cam.height)


def auto_support(args, params, rec, cam, noise_hz: float | None = None):
    """``(params, note)``: ``params`` with the support filter raised from 1 to 2 when the
    recording's background activity exceeds what k = 1 holds (:func:`noise_limits`;
    ``--support-auto``, on
    unless ``--support K`` was given; profiles without the filter, as ``dissertation``, keep
    theirs), and not beyond :data:`SUPPORT_AUTO_MAX_HZ` (there the events are a scene).
    ``noise_hz``: the estimate if known (else :func:`evcollide.host.realtruth.estimate_noise_hz`
    over the first second)."""
    if not getattr(args, "support_auto", False) or getattr(args, "support", None) is not None \
            or params.support != 1:
        return params, None
    if noise_hz is None:
        from evcollide.host.realtruth import estimate_noise_hz
        noise_hz = estimate_noise_hz(rec, cam.width, cam.height)
    lim = noise_limits(params)
    if noise_hz <= lim.k1:
        return params, None
    if noise_hz > SUPPORT_AUTO_MAX_HZ:
        return params, (f"{Path(str(rec.path)).name}: events over most of the frame, about "
                        f"{noise_hz:.0f} Hz per pixel (first second): a moving camera or "
                        f"flicker, not sensor noise; support filter kept at k = 1")
    return params.replace(support=2), (
        f"{Path(str(rec.path)).name}: background activity about {noise_hz:.1f} Hz per pixel "
        f"(first second): support filter k = 2 (k = 1 holds about {lim.k1:g} Hz; "
        f"--no-support-auto keeps 1)")


def _debiased(imu, choice: str | None):
    """``(imu, bias, note)``: ``imu`` with the ``--gyro-bias`` choice applied, the bias
    subtracted (None: none), and a one-line note on what auto did (None otherwise)."""
    from evcollide.host.imu import still_bias, subtract_bias
    text = (choice or "none").strip().lower()
    if text == "none":
        return imu, None, None
    if text == "auto":
        if imu is None:
            return imu, None, None
        est = still_bias(imu)
        name = Path(imu.source).name if imu.source else "IMU"
        if est.bias is None:
            return imu, None, f"{name}: {est.reason}"
        return subtract_bias(imu, est.bias), est.bias, f"{name}: {est.reason}"
    b = np.array(_floats("--gyro-bias", choice, 3))
    if imu is None:
        raise InputError.option("--gyro-bias", "needs an IMU (the recording's own or --imu FILE)")
    return subtract_bias(imu, b), b, None


# ----------------------------------------------------------------------------- outputs

class _Outputs:
    """Per-window outputs written as the windows come, so an error keeps what was done."""

    def __init__(self, args, rec_name: str, engine: str, warp: str, window_us: int,
                 frame_hw, quiet: bool = False):
        self.args = args
        self.doc = {"recording": rec_name, "engine": engine, "warp": warp,
                    "window_us": int(window_us), "frame": [int(frame_hw[0]), int(frame_hw[1])],
                    "windows": []}
        self.quiet = quiet
        self.dump = Path(args.dump) if getattr(args, "dump", None) else None
        self.plot = Path(args.plot) if getattr(args, "plot", None) else None
        for d in (self.dump, self.plot):
            if d is not None:
                try:
                    d.mkdir(parents=True, exist_ok=True)
                except OSError as e:
                    raise InputError(f"{d}: cannot create the folder ({e.strerror})")
        self.detections = 0

    def add(self, out, raw_events=None, camera=None, params=None):
        self.doc["windows"].append(out.to_json())
        self.detections += len(out.detections)
        if not self.quiet:
            dets = "; ".join(f"centre ({d.center[0]},{d.center[1]}) box "
                             f"[{d.bbox[0]},{d.bbox[1]}..{d.bbox[2]},{d.bbox[3]}]"
                             for d in out.detections)
            print(f"window {out.index:5d} {out.t_start_us / 1000:10.3f} ms {out.events:7d} ev "
                  f"{len(out.detections)} obstacle(s){': ' + dets if dets else ''}", flush=True)
        if self.dump is not None:
            np.savez_compressed(self.dump / f"window_{out.index:05d}.npz", count=out.count,
                                time_sum=out.time_sum, score_mask=out.score_mask,
                                mask=out.mask)
        if self.plot is not None:
            from evcollide.host.plot import plot_window
            plot_window(self.plot / f"window_{out.index:05d}.png", out, raw_events, camera,
                        params)

    def finish(self, summary: dict, error: str | None = None):
        self.doc["summary"] = summary
        if error:
            self.doc["error"] = error
        if getattr(self.args, "json", None):
            write_json(self.args.json, self.doc)


def _progress(total_windows: int | None, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total_windows, unit="win", file=sys.stderr, disable=None, leave=False)


def _run_to_outputs(rec, cam, omega, params, args, outputs: _Outputs, ground_truth=None):
    from evcollide.host.pipeline import RunConfig, run
    from evcollide.host.windows import WindowStats
    stats = WindowStats()
    from evcollide.host.evaluate import future_config
    cfg = RunConfig(params=params, warp=args.warp, engine=args.engine,
                    cluster_method=args.cluster, max_windows=getattr(args, "max_windows", None),
                    **future_config(args, cam, params))
    bar = _progress(None, not outputs.quiet and sys.stderr.isatty())
    dropped = 0
    flicker = 0
    error = None
    t0 = time.perf_counter()
    try:
        for out in run(rec, cam, omega, cfg, stats=stats, keep_events=outputs.plot is not None):
            dropped += int(out.extra.get("dropped_out_of_frame", 0))
            flicker += int(out.extra.get("flicker_dropped", 0))
            outputs.add(out, out.raw_events, cam, params)
            if ground_truth is not None:
                ground_truth(out)
            if bar is not None:
                bar.update(1)
    except InputError as e:
        error = str(e)
    finally:
        if bar is not None:
            bar.close()
    summary = {"windows": len(outputs.doc["windows"]), "events": stats.events,
               "dropped_out_of_frame": dropped, "reordered": stats.reordered,
               "imu_held_windows": omega.held_windows, "omega_source": omega.kind,
               "support": int(params.support), "binning": int(params.binning),
               "gyro_bias_rad_s": (None if omega.bias is None
                                   else [round(float(v), 6) for v in omega.bias]),
               "detections": outputs.detections, "flicker_dropped": flicker,
               "flicker_filtered": (None if getattr(cfg.event_filter, "flicker", None) is None
                                    or "flicker_filter" in stats.extra
                                    else int(cfg.event_filter.flicker.dropped)),
               "seconds": round(time.perf_counter() - t0, 3)}
    if "flicker_filter" in stats.extra and not outputs.quiet:
        print(f"note: flicker filter {stats.extra['flicker_filter']}", file=sys.stderr)
    outputs.finish(summary, error)
    if True:  # the summary is printed even with --quiet
        print(f"summary: {summary['windows']} windows, {summary['events']} events, "
              f"{summary['detections']} detections, {dropped} out of frame after the warp, "
              f"{stats.reordered} reordered, {omega.held_windows} windows with IMU held, "
              f"angular velocity: {omega.kind}, {summary['seconds']} s")
    if error:
        raise InputError(error)
    return summary


# ----------------------------------------------------------------------------- commands

def cmd_detect(args) -> int:
    params = _params(args)
    rec = _open(args)
    cam = _camera(args, rec)
    omega = _omega_source(args, rec, cam, params)
    if omega.note and omega.bias is not None and not args.quiet:
        print(f"note: {omega.note}", file=sys.stderr)
    noise_hz = recording_noise(args, rec, cam)
    params, support_note = auto_support(args, params, rec, cam, noise_hz)
    binning_note = None
    if noise_hz is not None:
        params, binning_note = auto_binning(args, params, rec, cam, noise_hz)
    args.warp, warp_note = resolve_warp(args, cam, omega.available)
    for note in (support_note, binning_note, warp_note):
        if note and not args.quiet:
            print(f"note: {note}", file=sys.stderr)
    outputs = _Outputs(args, str(args.recording), args.engine, args.warp, params.window_us,
                       (cam.height, cam.width), quiet=args.quiet)
    _run_to_outputs(rec, cam, omega, params, args, outputs)
    return 0


def cmd_convert(args) -> int:
    from evcollide.host.convert import convert
    rec = _open(args)
    imu = rec.imu()
    if args.imu_out is None and imu is not None:
        print(f"note: {args.recording} holds IMU samples; --imu-out FILE writes them",
              file=sys.stderr)
    res = convert(rec, Path(args.out), imu=imu, imu_out=Path(args.imu_out) if args.imu_out
                  else None)
    print(f"wrote {args.out}: {res}")
    return 0


def cmd_demo(args) -> int:
    from evcollide.host.demo import run_demo
    return run_demo(args)


def cmd_verilog(args) -> int:
    from evcollide.golden.config import PRESETS as HW_PRESETS, PipelineConfig
    from evcollide.hdl.export import export_verilog
    if args.profile not in PROFILES:
        raise InputError.option("--profile", f"must be one of {', '.join(PROFILES)}, not "
                                f"{args.profile!r}")
    if args.preset not in HW_PRESETS:
        raise InputError.option("--preset", f"must be one of {', '.join(HW_PRESETS)}, not "
                                f"{args.preset!r}")
    w, h, b = HW_PRESETS[args.preset]
    # everything of the profile the hardware implements (per-window lengths and erosion
    # ranks, the warp's reference and order), as `build` and `cosim` configure it
    cfg = PipelineConfig.from_params(PROFILES[args.profile].replace(binning=b), (w, h))
    info = export_verilog(cfg, Path(args.output))
    print(f"wrote {args.output}: module {info['module']}, {len(info['ports'])} ports "
          f"(docs/hardware.md lists them)")
    return 0


def cmd_bench(args) -> int:
    from evcollide.host.bench import run_bench
    return run_bench(args)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="evcollide", description="Event-camera collision detection: readers, "
                "float reference, golden model and RTL of the pipeline.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    d = sub.add_parser("detect", help="run a recording through the pipeline")
    d.add_argument("recording")
    _add_input_options(d)
    _add_algorithm_options(d)
    from evcollide.host.evaluate import add_future_options
    add_future_options(d)
    d.add_argument("--json", default=None, help="write detections per window")
    d.add_argument("--dump", default=None, help="write window_NNNNN.npz images")
    d.add_argument("--plot", default=None, help="write window_NNNNN.png four-phase pictures")
    d.add_argument("--max-windows", type=int, default=None)
    d.add_argument("--quiet", action="store_true", help="no per-window lines")
    d.set_defaults(func=cmd_detect)

    c = sub.add_parser("convert", help="write a recording in the dissertation's text format")
    c.add_argument("recording")
    c.add_argument("out")
    c.add_argument("--imu-out", default=None)
    c.add_argument("--format", default=None, help=", ".join(FORMATS))
    c.add_argument("--topic", default=None, help="a ROS bag's event topic (default: its first)")
    c.add_argument("--sensor", default=None, help="an AEDAT 2.0 / 3.x file's sensor")
    c.set_defaults(func=cmd_convert)

    m = sub.add_parser("demo", help="the built-in synthetic scene through the pipeline")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--plot", default="evcollide-demo", help="folder for the PNGs")
    m.add_argument("--json", default=None)
    m.add_argument("--engine", default="float")
    m.add_argument("--warp", default="pinhole")
    m.add_argument("--profile", default="default")
    m.add_argument("--quiet", action="store_true")
    m.set_defaults(func=cmd_demo)

    e = sub.add_parser("evaluate", help="score detections against ground truth (presets, "
                       "recordings)")
    from evcollide.host import evaluate as _evaluate
    _evaluate.configure_parser(e)
    _add_algorithm_options(e)
    # no --profile: the default, or `still` under the ego-motion prototype (--motion-profile)
    e.set_defaults(func=_evaluate.run_evaluate, profile=None)

    v = sub.add_parser("verilog", help="export the pipeline's top level as Verilog")
    v.add_argument("--preset", default="davis240", help="davis240, davis346 or hd_bin4")
    v.add_argument("-o", "--output", required=True, help="the .v file to write")
    v.add_argument("--profile", default="default", help="profile whose options it implements")
    v.set_defaults(func=cmd_verilog)

    s = sub.add_parser("cosim", help="run golden model and RTL side by side on a recording")
    try:
        from evcollide.sim import cosim as _cosim
    except ImportError:
        _cosim = None
    if _cosim is not None and hasattr(_cosim, "configure_parser"):
        _cosim.configure_parser(s)
        s.set_defaults(func=_cosim.run_cosim)
    else:
        s.add_argument("recording", nargs="?")
        s.set_defaults(func=lambda a: (_ for _ in ()).throw(
            InputError("cosim is not available yet (co-simulation issue)")))

    from evcollide.host import build as _build
    bb = sub.add_parser("build", help="build a bitstream for a board and report Fmax and "
                        "resources")
    _build.configure_parser(bb)
    bb.set_defaults(func=_build.run_build)
    rr = sub.add_parser("run", help="drive a board over its serial port: coefficients out, "
                        "masks in, detections printed")
    _build.configure_run_parser(rr)
    rr.set_defaults(func=_build.run_board)

    b = sub.add_parser("bench", help="measure throughput (figures for docs/results.md)")
    b.add_argument("--json", default=None)
    b.add_argument("--quick", action="store_true", help="smaller inputs, fewer repeats")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"evcollide: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover - e.g. piped into head
        return 0
    except KeyboardInterrupt:  # pragma: no cover
        print("evcollide: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
