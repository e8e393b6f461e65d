"""Algorithm parameters and the named profiles, shared by every engine.

``AlgorithmParams`` says *what* the pipeline computes (the float reference implements it in
floating point, the golden model and the RTL in fixed point). Profiles:

* ``dissertation``: the published parameters exactly (time score, one-sided threshold of 0.2 of
  the window, i.e. 2 ms at 10 ms, 4x4 opening, DBSCAN eps 50 / min_samples 2, extents > 5).
* ``default``: the profile the evaluation settles on (docs/evaluation.md, "The profiles"):
  ego-motion modes, each window still or rotating by the IMU; every option it uses is
  implemented by the golden model and the RTL. ``modes`` is its earlier name (session 10).
* ``still``: the default of sessions 2-10, a still-camera detector whose ego-motion gate
  silences it while the camera rotates (the default's still mode, with a closing).
* ``edge``: the default with the edge reference in its rotating windows (float reference,
  golden model and RTL; not the default: its fixed-point form is looser, docs/fixed-point.md).
* ``rotating``: the best single profile for a rotating camera (fast textured objects), with
  the same levers; it misses slow objects of a still camera.
  ``rotating_open``: its time-test-only variant, the base of the rank-erosion prototype.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["AlgorithmParams", "PROFILES", "profile", "SCORES", "MORPHOLOGIES", "WARPS",
           "WARP_REFERENCES", "FLOOR_COUNTS", "FLOOR_Z_MAX", "EDGE_REF_MIN", "floor_threshold",
           "check_floor_z"]

SCORES = ("time", "count", "time_and_count", "time_or_count")
MORPHOLOGIES = ("open", "close_open", "none")
WARPS = ("pinhole", "seed", "none")
WARP_REFERENCES = ("start", "centre")
#: The significance floor (``floor_z``) applies to pixels of 1..FLOOR_COUNTS events (the
#: hardware's table of per-count thresholds; beyond it ``z / sqrt(12 c)`` is below any
#: threshold the rotating windows use: 0.129 at c = 5 for z = 1).
FLOOR_COUNTS = 4
#: Largest ``floor_z``: the floor ``z / sqrt(12)`` of a one-event pixel stays below 1 window.
FLOOR_Z_MAX = 3.0
#: The edge reference (``edge_ref``) tests a pixel outside the view clip's box only when its
#: scene is in view for at least this fraction of the window (shorter: too few events to
#: judge; such pixels pass nothing, as under the clip alone).
EDGE_REF_MIN = 0.5
#: How the float reference finds a strip pixel's view fraction ``u`` (``edge_form``):
#: ``linear`` (the default) from each border's depth line, the form the golden model and the
#: RTL quantise (:func:`evcollide.golden.reference.edge_view`); ``exact`` by inverting the
#: warp per pixel (:func:`evcollide.golden.reference.view_fraction`, session 17's study form).
EDGE_FORMS = ("linear", "exact")


def check_floor_z(name: str, z) -> float:
    """``z`` as a float if it is a significance floor's z (a number in ``[0, FLOOR_Z_MAX]``),
    else ValueError naming ``name`` (AlgorithmParams' and PipelineConfig's fields)."""
    if isinstance(z, bool) or not isinstance(z, (int, float)) \
            or not (math.isfinite(float(z)) and 0.0 <= float(z) <= FLOOR_Z_MAX):
        raise ValueError(f"{name} must be a number in [0, {FLOOR_Z_MAX}], not {z!r}")
    return float(z)


@dataclass(frozen=True)
class AlgorithmParams:
    """What one window's processing computes.

    - ``window_us``: window length W in microseconds.
    - ``threshold``: b, the time-score threshold as a fraction of the window (0.2 = 2 ms at
      10 ms). A pixel's time score is ``(mean_t_pixel - mean_t_global) / W``.
    - ``adaptive_a``: a, in fractions of the window per rad/s: the threshold of a window is
      ``b + a * |omega|`` (Falanga et al. 2020); 0 disables it.
    - ``threshold_cap``: ``None`` (no cap) or the largest threshold the adaptive term may
      reach: the window's threshold is ``min(b + a * |omega|, threshold_cap)`` (a host-side
      schedule: b = -1 keeps every pixel with an event while the camera is still, the cap is
      the time test used while it rotates).
    - ``gate_rad_s``: ``None`` (no gate) or a rotation rate in rad/s from which the window's
      threshold is 1, i.e. nothing passes (``K`` exceeds every pixel mean): the detector stays
      silent where the time test cannot separate objects from the compensated background.
    - ``score``: which per-pixel test sets a mask bit before morphology: ``time`` (score >
      threshold), ``count`` (count >= count_min), or both combined.
    - ``count_min``: the count test's minimum number of events in a pixel.
    - ``morphology``: ``open`` (erode, dilate), ``close_open`` (dilate, erode, erode, dilate),
      or ``none``; always with the 4x4 kernel and OpenCV's anchor and borders.
    - ``erode_rank``: k in 1..16, the rank of the opening's erosion: a pixel stays when at
      least k of its 4x4 window are set (16, the published AND of 16, is OpenCV's erosion;
      below 16 outside the frame counts as clear: :func:`golden.morphology.rank_erode4x4`).
      The closing's erosion (``close_open``) is always the full one.
    - ``support``: 0 (off) or k in 1..4: before the morphology a mask bit is kept only when at
      least k of its four neighbours before it in raster order (west, north-west, north,
      north-east) are set (:func:`golden.morphology.support3x3`), which removes isolated
      background-activity pixels.
    - ``binning``: events are binned ``binning x binning`` before accumulation (1 = off).
    - ``eps``, ``min_samples``, ``min_extent``: DBSCAN and the box filter (extents > min_extent),
      in pixels of the full-resolution frame.
    - ``flicker_lock``: ``None`` (off) or R in (0, 1]: the host drops a detection whose box's
      events of the window lock to the period of 100 / 120 Hz light with ``R >= flicker_lock``
      over at least 2.5 periods (a lamp or a screen, :mod:`evcollide.host.flicker`); host-side,
      after the clustering, like ``min_extent``: no part of the golden model or the RTL.
    - ``flicker_filter_us``: ``None`` (off) or a tolerance in microseconds: the host drops, before
      the pipeline, every event whose pixel fired with its polarity in two of the four periods
      of 100 or 120 Hz light before it, within the tolerance (a room lit by flickering lamps:
      :class:`evcollide.host.flicker.FlickerFilter`); host-side, no part of the golden model or
      the RTL.
    - ``track_split``: the host splits a cluster that holds the predicted centres of two or
      more tracks moving apart (objects that touch or cross; :mod:`evcollide.host.tracks`);
      host-side, after the clustering and before the flicker lock, for every engine: no part
      of the golden model or the RTL.
    - ``moving_window_us``: ``None`` (one mode) or the window length of the *rotating* mode
      (ego-motion modes): the host decides each window's mode as it starts, from the
      IMU's mean rate over the ``motion_lookback_us`` before it (causal): from
      ``motion_switch_rad_s`` on the window is ``moving_window_us`` long and its threshold is
      capped at ``moving_threshold_cap`` and its opening's erosion of rank
      ``moving_erode_rank`` (None: ``erode_rank``); below, it is ``window_us`` long with the
      threshold of ``window_threshold``. Everything else (score, morphology, support,
      binning, warp reference) is shared: the hardware takes each window's length, threshold
      and erosion rank with its coefficients and nothing else per window (:meth:`for_mode`;
      docs/evaluation.md, "Ego-motion modes").
    - ``two_sided``: the time test also passes a pixel whose mean lies the threshold *before*
      the global mean (``(global mean - mean) / W > thr``): the band an object left during the
      window as well as the band it entered (docs/evaluation.md, "The rotating windows' test in the
      hardware").
    - ``floor_z``: 0 (off) or z: a pixel with ``c <= FLOOR_COUNTS`` events is tested against
      ``max(thr, z / sqrt(12 c))`` (:func:`floor_threshold`), z standard deviations of the
      scatter of a mean of ``c`` uniform times, so one or two events no longer carry a pixel.
    - ``clip_view``: the time test only inside the box of warped coordinates that is in view
      at the window's first and last microsecond
      (:func:`evcollide.golden.reference.view_margins`); outside it (scene that leaves the
      view during the window, whose events are all early) no pixel passes the time test.
    - ``edge_ref`` (needs ``clip_view``; the float reference, the golden model and the RTL
      implement it): outside the view clip's box a pixel is tested against the part of the
      window its scene was in view, ``[t_in, t_out]``, instead of the whole window: its mean
      against ``(t_in + t_out) / 2`` (shifted by the global mean's offset from the window's
      middle) with the threshold scaled by ``u = (t_out - t_in) / W``; pixels with ``u <
      EDGE_REF_MIN`` pass nothing (:func:`evcollide.golden.reference.view_fraction`;
      docs/evaluation.md, "The edge reference").
    - ``moving_two_sided``, ``moving_floor_z``, ``moving_clip_view``, ``moving_edge_ref``: the
      same for the rotating windows of a profile with ego-motion modes (the still ones keep
      their own).
    - ``warp_reference``: the time the warp compensates every event to: ``start`` (the window
      start, as published: ``t_0``) or ``centre`` (``t_start + window_us // 2``). The centre
      halves the longest rotation an event is warped over, which keeps the hardware's one
      integration step accurate at long windows and fast rotation (RK4 beyond a 10 ms span)
      and drops fewer events at the borders
      (docs/fixed-point.md, 'Warp reference'); the mask is then in the camera's view at the
      window's middle.
    """

    window_us: int = 10_000
    threshold: float = 0.2
    adaptive_a: float = 0.0
    threshold_cap: float | None = None
    gate_rad_s: float | None = None
    score: str = "time"
    count_min: int = 1
    morphology: str = "open"
    erode_rank: int = 16
    support: int = 0
    binning: int = 1
    eps: float = 50.0
    min_samples: int = 2
    min_extent: int = 5
    warp_reference: str = "start"
    flicker_lock: float | None = None
    flicker_filter_us: int | None = None
    track_split: bool = False
    moving_window_us: int | None = None
    moving_threshold_cap: float | None = None
    moving_erode_rank: int | None = None
    two_sided: bool = False
    floor_z: float = 0.0
    clip_view: bool = False
    moving_two_sided: bool = False
    moving_floor_z: float = 0.0
    moving_clip_view: bool = False
    edge_ref: bool = False
    moving_edge_ref: bool = False
    edge_form: str = "linear"
    motion_switch_rad_s: float = 0.04
    motion_lookback_us: int = 10_000

    def __post_init__(self):
        if int(self.window_us) <= 0:
            raise ValueError(f"window_us must be positive, not {self.window_us!r}")
        if self.score not in SCORES:
            raise ValueError(f"score must be one of {', '.join(SCORES)}, not {self.score!r}")
        if self.morphology not in MORPHOLOGIES:
            raise ValueError(
                f"morphology must be one of {', '.join(MORPHOLOGIES)}, not {self.morphology!r}")
        if self.binning not in (1, 2, 4, 8):
            raise ValueError(f"binning must be 1, 2, 4 or 8, not {self.binning!r}")
        if isinstance(self.support, bool) or int(self.support) != self.support \
                or not 0 <= int(self.support) <= 4:
            raise ValueError(f"support must be an integer in 0..4, not {self.support!r}")
        if isinstance(self.erode_rank, bool) or int(self.erode_rank) != self.erode_rank \
                or not 1 <= int(self.erode_rank) <= 16:
            raise ValueError(f"erode_rank must be an integer in 1..16, not {self.erode_rank!r}")
        if int(self.count_min) < 1:
            raise ValueError(f"count_min must be >= 1, not {self.count_min!r}")
        if self.threshold_cap is not None and not -1.0 <= float(self.threshold_cap) <= 1.0:
            raise ValueError(f"threshold_cap must be None or in [-1, 1], not "
                             f"{self.threshold_cap!r}")
        if self.gate_rad_s is not None and not float(self.gate_rad_s) > 0:
            raise ValueError(f"gate_rad_s must be None or > 0, not {self.gate_rad_s!r}")
        if self.flicker_lock is not None and not 0.0 < float(self.flicker_lock) <= 1.0:
            raise ValueError(f"flicker_lock must be None or in (0, 1], not "
                             f"{self.flicker_lock!r}")
        f = self.flicker_filter_us
        if f is not None and (isinstance(f, bool) or not isinstance(f, int)
                              or not 0 < f < 4166):
            raise ValueError(f"flicker_filter_us must be None or an integer in 1..4165 (below "
                             f"half of the 8.33 ms period), not {f!r}")
        if self.warp_reference not in WARP_REFERENCES:
            raise ValueError(f"warp_reference must be one of {', '.join(WARP_REFERENCES)}, "
                             f"not {self.warp_reference!r}")
        mw = self.moving_window_us
        if mw is not None:
            if isinstance(mw, bool) or not isinstance(mw, int) or mw <= 0:
                raise ValueError(f"moving_window_us must be None or a positive integer, "
                                 f"not {mw!r}")
            if self.warp_reference != "start":
                raise ValueError("ego-motion modes (moving_window_us) need warp_reference "
                                 "'start' (one reference for windows of two lengths)")
            if math.gcd(int(self.window_us), mw) < 100:
                raise ValueError(f"window_us {self.window_us} and moving_window_us {mw} must "
                                 f"share a grid of at least 100 us")
        mr = self.moving_erode_rank
        if mr is not None:
            if isinstance(mr, bool) or not isinstance(mr, int) or not 1 <= mr <= 16:
                raise ValueError(f"moving_erode_rank must be None or an integer in 1..16, not "
                                 f"{mr!r}")
            if mr != self.erode_rank and (mr == 16 or self.erode_rank == 16):
                raise ValueError("ego-motion modes with two erosion ranks need both below 16 "
                                 "(one rank erosion stage, its rank per window)")
        for name in ("two_sided", "clip_view", "moving_two_sided", "moving_clip_view",
                     "edge_ref", "moving_edge_ref"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, not {getattr(self, name)!r}")
        for name in ("floor_z", "moving_floor_z"):
            check_floor_z(name, getattr(self, name))
        if mw is None and (self.moving_two_sided or self.moving_clip_view
                           or self.moving_edge_ref or float(self.moving_floor_z) > 0):
            raise ValueError("moving_two_sided, moving_floor_z, moving_clip_view and "
                             "moving_edge_ref need ego-motion modes (moving_window_us)")
        if self.edge_form not in EDGE_FORMS:
            raise ValueError(f"edge_form must be one of {', '.join(EDGE_FORMS)}, not "
                             f"{self.edge_form!r}")
        if self.edge_ref and self.edge_form == "linear" and self.warp_reference != "start":
            raise ValueError("edge_ref's linear form needs warp_reference 'start' (the scene "
                             "at every warped pixel is in view at the window start)")
        if self.edge_ref and not self.clip_view:
            raise ValueError("edge_ref needs clip_view (it tests the pixels outside the clip)")
        if self.moving_edge_ref and not self.moving_clip_view:
            raise ValueError("moving_edge_ref needs moving_clip_view (it tests the pixels "
                             "outside the clip)")
        cap = self.moving_threshold_cap
        if cap is not None and not -1.0 <= float(cap) <= 1.0:
            raise ValueError(f"moving_threshold_cap must be None or in [-1, 1], not {cap!r}")
        sw = self.motion_switch_rad_s
        if isinstance(sw, bool) or not (math.isfinite(float(sw)) and float(sw) >= 0):
            raise ValueError(f"motion_switch_rad_s must be a rate >= 0, not {sw!r}")
        if int(self.motion_lookback_us) <= 0:
            raise ValueError(f"motion_lookback_us must be positive, not "
                             f"{self.motion_lookback_us!r}")

    @property
    def has_modes(self) -> bool:
        """Ego-motion modes: each window still or rotating (``moving_window_us``)."""
        return self.moving_window_us is not None

    @property
    def window_lengths(self) -> tuple[int, int]:
        """``(shortest, longest)`` window of the profile (one length without modes)."""
        ws = (int(self.window_us), int(self.moving_window_us or self.window_us))
        return min(ws), max(ws)

    def for_mode(self, moving: bool) -> "AlgorithmParams":
        """The one-mode parameters of a still (``moving`` False) or rotating window: the
        rotating one ``moving_window_us`` long with the threshold capped at
        ``moving_threshold_cap`` (and no gate); both without the modes' own fields."""
        if not self.has_modes:
            return self
        one = replace(self, moving_window_us=None, moving_threshold_cap=None,
                      moving_erode_rank=None, moving_two_sided=False, moving_floor_z=0.0,
                      moving_clip_view=False, moving_edge_ref=False)
        if moving:
            one = replace(one, window_us=int(self.moving_window_us),
                          threshold_cap=self.moving_threshold_cap, gate_rad_s=None,
                          erode_rank=int(self.moving_erode_rank or self.erode_rank),
                          two_sided=bool(self.moving_two_sided),
                          floor_z=float(self.moving_floor_z),
                          clip_view=bool(self.moving_clip_view),
                          edge_ref=bool(self.moving_edge_ref))
        return one

    @property
    def warp_origin_us(self) -> int:
        """Offset of the warp's reference time from the window start, in microseconds."""
        return int(self.window_us) // 2 if self.warp_reference == "centre" else 0

    def replace(self, **changes) -> "AlgorithmParams":
        return replace(self, **changes)

    def window_threshold(self, omega_norm: float) -> float:
        """The threshold of one window, as a fraction of the window: ``b + a |omega|``
        (``omega_norm`` in rad/s), capped at ``threshold_cap`` when that is set, and 1 (nothing
        passes) from ``|omega| >= gate_rad_s`` when that is set."""
        if self.gate_rad_s is not None and float(omega_norm) >= float(self.gate_rad_s):
            return 1.0
        thr = float(self.threshold) + float(self.adaptive_a) * float(omega_norm)
        if self.threshold_cap is not None:
            thr = min(thr, float(self.threshold_cap))
        return thr


def floor_threshold(thr: float, count, z: float):
    """The time test's threshold of pixels with ``count`` events under a significance floor
    ``z`` (``AlgorithmParams.floor_z``): ``max(thr, z / sqrt(12 c))`` for ``1 <= c <=
    FLOOR_COUNTS``, ``thr`` otherwise (and everywhere when ``z`` is 0). ``count``: a scalar
    or an array (the result has its shape)."""
    c = np.asarray(count)
    thr_c = np.full(c.shape, float(thr))
    if float(z) > 0:
        sel = (c >= 1) & (c <= FLOOR_COUNTS)
        thr_c[sel] = np.maximum(float(thr), float(z) / np.sqrt(12.0 * c[sel]))
    return thr_c if c.ndim else float(thr_c)


PROFILES: dict[str, AlgorithmParams] = {
    "dissertation": AlgorithmParams(),
    # docs/evaluation.md, "The default profile" (the default of sessions 2-10, `still` since
    # session 11): a static-camera detector with an ego-motion gate. 50 ms windows; the time
    # test at b = -1 keeps every pixel with an event while the camera is still, and b + a|omega|
    # rises with the rotation rate (0.2 at 0.024 rad/s; 1, i.e. nothing kept, from 0.04 rad/s
    # = 2.3 deg/s), because no setting of these levers separates
    # the presets' slow objects from a compensated rotating background; 4x4 closing then
    # opening; DBSCAN eps 20 px (the published 50 px merges objects on a 240 x 180 frame);
    # events warped to the window's centre (halves the longest warp; with RK4 for the 25 ms
    # span the warp stays exact to the pixel at 10 rad/s: docs/fixed-point.md, 'Warp
    # reference').
    # The support filter (k = 1) first drops mask pixels with no set neighbour before them in
    # raster order: isolated background activity, which the closing would merge into blobs
    # (docs/evaluation.md, "Background activity": the noise the default holds doubles).
    # Detections of a flickering lamp or screen (events locked to 100 / 120 Hz light, R >= 0.8:
    # a box of lamp events alone, not a lamp merged with a moving object) are dropped by the
    # host after the clustering (host/flicker.py; docs/evaluation.md, "Flicker"), and before
    # the pipeline every event whose pixel fired in two of the four periods of that light
    # before it (within 0.5 ms: a room lit by flickering lamps, each surface at its phase).
    "still": AlgorithmParams(window_us=50_000, threshold=-1.0, adaptive_a=50.0, score="time",
                             morphology="close_open", support=1, eps=20.0,
                             warp_reference="centre", flicker_lock=0.8,
                             flicker_filter_us=500),
    # docs/evaluation.md, "Two regimes": the best single profile found for a ROTATING camera
    # (fast textured objects) with the hardware's levers: 20 ms windows, the time test at
    # min(-1 + 50|omega|, 0.15) (the count mask only while still) with at least 3 events a
    # pixel, 4x4 closing then opening, warped to the window START (the centre makes the time
    # test fire along the border where new scene enters). It does not find slow objects of a
    # still camera (thin outlines at 20 ms, count_min 3) nor the DVXplorer person.
    "rotating": AlgorithmParams(window_us=20_000, threshold=-1.0, adaptive_a=50.0,
                                threshold_cap=0.15, score="time_and_count", count_min=3,
                                morphology="close_open", eps=20.0, warp_reference="start"),
    # The same with the time test alone and the published opening: the base of the "k of 16"
    # rank-erosion prototype (evaluate --motion-profile rotating_open --motion-rank 12); with
    # the all-16 erosion of today it keeps almost nothing.
    "rotating_open": AlgorithmParams(window_us=20_000, threshold=-1.0, adaptive_a=50.0,
                                     threshold_cap=0.15, score="time", morphology="open",
                                     eps=20.0, warp_reference="start"),
    # The ego-motion modes (session 10; the default of sessions 11-13; docs/evaluation.md,
    # "Ego-motion modes in the hardware"): each window still or rotating, chosen by the host
    # from the IMU's rate over the 10 ms before it (0.04 rad/s = 2.3 deg/s). Still: 50 ms with
    # the `still` profile's schedule (b = -1: every pixel with an event) and an "8 of 16"
    # erosion; rotating: 20 ms with the time test at min(-1 + 50|omega|, 0.15) and a "12 of
    # 16" erosion. One mask chain for both, as in the hardware: the support filter (k = 1),
    # then the 4x4 opening (the rank erosion tolerates the sparse masks of both modes without
    # the closing, which would turn the rotating background's scattered pixels into blobs);
    # all warped to the window start (one reference for two lengths). The rotating windows'
    # time test is one-sided here: the commands of docs/results.md recorded with
    # ``--profile modes`` (or as the default before session 14) run these parameters.
    "modes": AlgorithmParams(window_us=50_000, threshold=-1.0, adaptive_a=50.0, score="time",
                             morphology="open", erode_rank=8, support=1, eps=20.0,
                             warp_reference="start", flicker_lock=0.8, flicker_filter_us=500,
                             moving_window_us=20_000, moving_threshold_cap=0.15,
                             moving_erode_rank=12),
}
# The default since session 14 (`strict` in session 13): the ego-motion modes with the
# rotating windows' time test two-sided, with a significance floor (z = 1) and clipped to the
# part of the frame in view all window long (docs/evaluation.md, "The rotating windows' test
# in the hardware": 85.1 -> 90.6 % detection area on the acceptance seeds). The float
# reference, the golden model and the RTL run it; its davis240 board build meets 100 MHz
# since the Scanner's window slots (docs/board.md, "Session 14").
# Since session 21 the host also splits merged clusters between tracks (``track_split``:
# docs/evaluation.md, "Tracks": 74.9 -> 80.0 % each object on the acceptance seeds, detection
# area unchanged); the masks, and so the golden model and the RTL, are the same.
PROFILES["default"] = PROFILES["modes"].replace(moving_two_sided=True, moving_floor_z=1.0,
                                                moving_clip_view=True, track_split=True)
# Its name in session 13 and the default of sessions 14-20: without the tracks. The commands
# recorded with ``--profile strict``, or without ``--profile`` in sessions 14-20, run it.
PROFILES["strict"] = PROFILES["default"].replace(track_split=False)
# Session 17: the default with the edge reference in its rotating windows (the strip outside
# the view clip tested against each pixel's own view interval; docs/evaluation.md, "The edge
# reference": 90.6 -> 92.4 % detection area on the acceptance seeds). The float reference,
# the golden model and (since session 18) the RTL run it; it is not the default because its
# fixed-point form agrees with the float window by window less than issue 4 asks (92.9 % of
# identical detections at 10 rad/s against 95 %, docs/fixed-point.md).
PROFILES["edge"] = PROFILES["strict"].replace(moving_edge_ref=True)


def profile(name: str, **overrides) -> AlgorithmParams:
    """The named profile with ``overrides`` applied (``None`` values are ignored)."""
    if name not in PROFILES:
        raise ValueError(f"profile must be one of {', '.join(PROFILES)}, not {name!r}")
    return PROFILES[name].replace(**{k: v for k, v in overrides.items() if v is not None})
