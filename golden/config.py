"""The one parameter object of the pipeline: every width, format and option of the hardware.

:class:`PipelineConfig` feeds both the golden model (:mod:`golden.model`) and the gateware, as
``amaranth.lib.crc.Parameters`` feeds both ``compute()`` and ``create()``. It is frozen and
validated on construction (``ValueError`` "... must be ..., not {x!r}"); derived widths are
read-only properties, so the RTL never recomputes a width on its own.

Formats in one line each (docs/fixed-point.md gives the reasons and the proofs):

* events: ``x`` column, ``y`` row (sensor pixels, unsigned), ``t`` integer microseconds.
* ``dt = t - t_start`` in ``[0, W)``: ``dt_bits`` unsigned, exact microseconds; the warp's time
  is ``dt - warp_origin_us`` (the window start or its centre; signed when not 0).
* ``tau = (dt * time_mult) >> time_shift``: ``T = time_bits`` unsigned, ``tau < 2**T`` proved,
  within one step of ``floor(dt * 2**T / W)``.
* warp coefficients: signed fixed point, a :class:`CoeffFormat` each, loaded per window
  (:class:`WindowCoeffs`).
* ``count``: ``C = count_bits`` unsigned, saturating at ``2**C - 1``; ``tsum``: ``C + T`` bits.
* totals ``N`` (``n_bits``) and ``S`` (``s_bits``) of the window's events in the frame,
  stored or saturated, up to ``2**n_bits - 1`` events (then they stop).
* ``mean_fx = floor(S * 2**F / N)``: ``T + F`` unsigned; ``thr_fx`` signed ``T + F + 2``;
  ``K_fx = clamp(mean_fx + thr_fx, -1, 2**(T+F) - 1)``: signed ``T + F + 1``.

Presets (:data:`PRESETS`): ``davis240`` (240 x 180), ``davis346`` (346 x 260), ``hd_bin4``
(1280 x 720 binned 4 -> 320 x 180) and ``hd`` (1280 x 720 unbinned, too big for the chip's
memory); anything else is ``custom``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace

from .params import FLOOR_COUNTS, MORPHOLOGIES, SCORES, AlgorithmParams, check_floor_z
from .types import Camera

__all__ = [
    "COEFF_NAMES", "TEST_NAMES", "EDGE_NAMES", "EDGE_FIELD_BITS", "EDGE_FIELD_MAX",
    "EDGE_D_FRAC", "EDGE_D_SHIFT", "EDGE_LEVELS",
    "WARP_ORDERS", "PRESETS", "MAX_RATE", "ERR_PX", "ERR_CONST_PX",
    "ECP5_EBR_BITS", "LFE5U_85F_EBR", "EXTERNAL_WORD_BITS", "RK3_SPAN_US", "default_warp_order",
    "CoeffFormat", "WarpFormat", "WindowCoeffs", "PipelineConfig", "morphology_stages",
]

#: The six per-window warp coefficients, in register order.
COEFF_NAMES = ("a", "b", "c", "d", "p", "q")
#: The per-window time test's fields of :class:`WindowCoeffs` (``per_window_test``).
TEST_NAMES = ("two_sided", "floor", "clip_left", "clip_right", "clip_top", "clip_bottom")
#: The edge reference's fields of :class:`WindowCoeffs` (``PipelineConfig.edge_ref``): the
#: window's switch, then per border (left, right, top, bottom) ``d0`` and ``dd`` of the
#: scene's displacement towards it over the window, ``D(a) = (d0 + dd * a) >> EDGE_D_SHIFT``
#: pixels with ``EDGE_D_FRAC`` fraction bits at the place ``a`` along the border
#: (docs/fixed-point.md, "The edge reference").
EDGE_NAMES = ("edge_ref",) + tuple(f"edge_{s}_{k}" for s in ("left", "right", "top", "bottom")
                                   for k in ("d0", "dd"))
#: Width of the displacement fields ``edge_*_d0``, ``edge_*_dd`` (signed: each in
#: ``[-EDGE_FIELD_MAX, EDGE_FIELD_MAX)``, and so is the line all along its border; the RTL's
#: accumulators along the borders are as wide).
EDGE_FIELD_BITS = 26
EDGE_FIELD_MAX = 1 << (EDGE_FIELD_BITS - 1)
_EDGE_RANGE = f"[-2**{EDGE_FIELD_BITS - 1}, 2**{EDGE_FIELD_BITS - 1})"
#: Fraction bits of the displacement ``D``.
EDGE_D_FRAC = 8
#: Extra fraction bits of ``d0`` and ``dd`` (the displacement changes by a small fraction of
#: a pixel a row).
EDGE_D_SHIFT = 10
#: The deficit ``1 - u`` is used in steps of ``1 / EDGE_LEVELS`` (a power of two; 64 since
#: session 19: with 16 or 32 the golden model's detections equal the float reference's in
#: 94.9 % of the 10 rad/s windows, with 64 in 96.8 %, docs/fixed-point.md).
EDGE_LEVELS = 64
#: Warp integration orders: 1 Euler, 2 midpoint (RK2), 3 Kutta's third order (RK3), 4 the
#: classic fourth order (RK4).
WARP_ORDERS = (1, 2, 3, 4)
#: Presets: name -> (sensor width, sensor height, binning).
PRESETS: dict[str, tuple[int, int, int]] = {
    "davis240": (240, 180, 1),
    "davis346": (346, 260, 1),
    "hd_bin4": (1280, 720, 4),
    "hd": (1280, 720, 1),
}
#: Design angular rate of the default coefficient formats, rad/s per axis (a DAVIS gyro's
#: full scale is 2000 deg/s = 34.9 rad/s; the formats round up to powers of two).
MAX_RATE = 32.0
#: Design quantisation errors of the default warp formats, in pixels of warped position (worst
#: case, at the end of the window): ERR_PX for the roundings whose weight grows towards the
#: frame corner (b, d, p, q, g: typical events see far less), ERR_CONST_PX for those that every
#: event sees in full (a, c and the velocities): they set the mismatch rate (docs/fixed-point.md).
ERR_PX = 2.0 ** -10
ERR_CONST_PX = 2.0 ** -12
#: Bits of one ECP5 EBR block (18 kbit; 1024 x 18 mode) and the EBR count of an LFE5U-85F.
ECP5_EBR_BITS = 18 * 1024
LFE5U_85F_EBR = 208

_INT64_SAFE = 62  # every intermediate of the golden model must stay below 2**62 in magnitude


def _check_int(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, not {value!r}")
    if lo is not None and value < lo:
        raise ValueError(f"{name} must be >= {lo}, not {value!r}")
    if hi is not None and value > hi:
        raise ValueError(f"{name} must be <= {hi}, not {value!r}")
    return int(value)


def morphology_stages(mode: str) -> tuple[str, ...]:
    """The 4x4 stages of a morphology mode, in order: ``open`` = erode, dilate;
    ``close_open`` = dilate, erode (the closing), erode, dilate (the opening); ``none`` = ()."""
    if mode == "open":
        return ("erode", "dilate")
    if mode == "close_open":
        return ("dilate", "erode", "erode", "dilate")
    if mode == "none":
        return ()
    raise ValueError(f"morphology must be one of {', '.join(MORPHOLOGIES)}, not {mode!r}")


@dataclass(frozen=True)
class CoeffFormat:
    """A signed two's-complement fixed-point format: ``value = raw * 2**-frac_bits`` with
    ``raw`` a ``width = 1 + int_bits + frac_bits`` bit signed integer. ``int_bits`` may be
    negative (a small coefficient: its most significant bit weighs ``2**(int_bits - 1)``), so
    ``|value| < 2**int_bits`` always."""

    int_bits: int
    frac_bits: int

    def __post_init__(self):
        _check_int("frac_bits", self.frac_bits, 0, 60)
        _check_int("int_bits", self.int_bits, -self.frac_bits + 1, 60)

    @property
    def width(self) -> int:
        return 1 + self.int_bits + self.frac_bits

    @property
    def raw_min(self) -> int:
        return -(1 << (self.width - 1))

    @property
    def raw_max(self) -> int:
        return (1 << (self.width - 1)) - 1

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac_bits

    @property
    def max_value(self) -> float:
        """Largest representable value (the negative range reaches ``-2**int_bits``)."""
        return self.raw_max * self.lsb

    def fits(self, raw: int) -> bool:
        return self.raw_min <= int(raw) <= self.raw_max

    def describe(self) -> str:
        return f"signed {self.width} bits, {self.frac_bits} fraction bits"


def _bits_for(value: float) -> int:
    """Smallest ``i`` with ``value < 2**i`` (strictly), for ``value > 0``."""
    return math.floor(math.log2(value)) + 1


def _frac_for(weight: float, err: float) -> int:
    """Fraction bits so that a rounding error of half an LSB times ``weight`` is ``<= err``."""
    return max(0, math.ceil(math.log2(weight / (2.0 * err))))


@dataclass(frozen=True)
class WarpFormat:
    """Formats of the WarpUnit datapath (golden.model.WarpUnit is the executable form).

    * ``order``: 1 Euler, 2 midpoint (RK2), 3 Kutta's RK3 (default; docs/fixed-point.md, 'Warp
      order', gives the measured errors that chose it).
    * ``coord_frac``: fraction bits ``Fp`` of the centred coordinates ``X = x - cx`` and of the
      intermediate stage points (and of the principal point ``cx_fx``).
    * ``a`` .. ``q``: the six coefficient formats. Units: the image velocity field divided by
      :attr:`divisor`, per microsecond of ``dt``: a, c in px/us, b, d in 1/us, p, q in
      1/(px us).
    * ``g_frac``: fraction bits of the shared term ``g = p*Y + q*X`` (1/us).
    * ``vel_frac``: fraction bits ``Fv`` of the evaluated velocities ``vx, vy`` (px/us).
    """

    coord_frac: int
    a: CoeffFormat
    b: CoeffFormat
    c: CoeffFormat
    d: CoeffFormat
    p: CoeffFormat
    q: CoeffFormat
    g_frac: int
    vel_frac: int
    order: int = 3

    def __post_init__(self):
        if self.order not in WARP_ORDERS:
            raise ValueError(f"warp order must be 1, 2, 3 or 4, not {self.order!r}")
        _check_int("coord_frac", self.coord_frac, 0, 16)
        _check_int("g_frac", self.g_frac, 0, 60)
        _check_int("vel_frac", self.vel_frac, 0, 60)
        for name in COEFF_NAMES:
            if not isinstance(getattr(self, name), CoeffFormat):
                raise ValueError(f"coefficient format {name} must be a CoeffFormat, not "
                                 f"{getattr(self, name)!r}")
        fp = self.coord_frac
        if self.vel_frac < fp + 1:
            raise ValueError(f"vel_frac must be >= coord_frac + 1 = {fp + 1}, "
                             f"not {self.vel_frac!r}")
        if max(self.p.frac_bits, self.q.frac_bits) + fp < self.g_frac:
            raise ValueError(f"g_frac must be <= max(p, q fraction bits) + coord_frac = "
                             f"{max(self.p.frac_bits, self.q.frac_bits) + fp}, not {self.g_frac!r}")
        for v, (k0, k1) in (("vx", ("a", "b")), ("vy", ("c", "d"))):
            fs = self.sum_frac(v)
            if fs < self.vel_frac:
                raise ValueError(f"vel_frac must be <= the {v} sum's fraction bits {fs} "
                                 f"(max of {k0}, {k1} + coord_frac, g_frac + coord_frac), "
                                 f"not {self.vel_frac!r}")

    @property
    def divisor(self) -> int:
        """The host divides the velocity field by this before quantising: 6 for RK3 and RK4 (so
        that Kutta's weights 1/2, 1, 2, 1/6, 4/6 become the integers 3, 6, 12, 1, 4, and the
        classic RK4's 1/2, 1/2, 1, 1/6, 2/6 the integers 3, 3, 6, 1, 2), else 1."""
        return _divisor(self.order)

    @property
    def pq_frac(self) -> int:
        return max(self.p.frac_bits, self.q.frac_bits)

    def sum_frac(self, v: str) -> int:
        """Fraction bits of the exact sum ``a + b*Y + g*X`` (``v = "vx"``) or ``c + d*X + g*Y``
        (``"vy"``) before it is rounded to ``vel_frac``."""
        k0, k1 = (self.a, self.b) if v == "vx" else (self.c, self.d)
        fp = self.coord_frac
        return max(k0.frac_bits, k1.frac_bits + fp, self.g_frac + fp)

    def format(self, name: str) -> CoeffFormat:
        if name not in COEFF_NAMES:
            raise ValueError(f"coefficient must be one of {', '.join(COEFF_NAMES)}, "
                             f"not {name!r}")
        return getattr(self, name)

    @classmethod
    def design(cls, width: int, height: int, window_us: int, order: int = 3,
               max_rate: float = MAX_RATE, f_range: tuple[float, float] | None = None,
               err_px: float = ERR_PX, err_const_px: float = ERR_CONST_PX,
               coord_frac: int = 6) -> "WarpFormat":
        """The default formats for a sensor frame and window.

        Range: every coefficient holds ``max_rate`` rad/s on its axis for any focal length in
        ``f_range`` (default ``(min(w, h) / 2, 2 * max(w, h))``: horizontal fields of view
        from 28 degrees to beyond 110), with ``fx / fy`` up to 1.5. Precision: each rounding
        of the datapath moves the warped position by at most ``err_px`` (coefficient LSB / 2
        times the largest ``dt`` times the largest factor it multiplies: ``|Y|``, ``|X|`` or
        ``|X| |Y|``, and times :attr:`divisor` for the RK3 weights that sum to 6), or
        ``err_const_px`` for the roundings with factor 1 (a, c, the velocities).
        """
        _check_int("width", width, 1)
        _check_int("height", height, 1)
        _check_int("window_us", window_us, 1)
        if not max_rate > 0:
            raise ValueError(f"max_rate must be positive, not {max_rate!r}")
        if f_range is None:
            f_range = (min(width, height) / 2.0, 2.0 * max(width, height))
        f_min, f_max = (float(v) for v in f_range)
        if not 0 < f_min <= f_max:
            raise ValueError(f"f_range must be 0 < f_min <= f_max, not {f_range!r}")
        div = _divisor(order)
        dt_max = max(int(window_us) - 1, 1)
        big = float(max(width, height))
        w_us = max_rate * 1e-6 / div          # rad per us, scaled
        weight = div * dt_max                 # how much one LSB of a velocity is amplified

        def fmt(rng, factor):
            return CoeffFormat(_bits_for(rng), _frac_for(weight * factor, err_px))

        a = CoeffFormat(_bits_for(f_max * w_us), _frac_for(weight, err_const_px))
        b = fmt(1.5 * w_us, float(height))
        d = fmt(1.5 * w_us, float(width))
        p = fmt(w_us / f_min, big * big)
        g_frac = _frac_for(weight * big, err_px)
        vel_frac = _frac_for(weight, err_const_px)
        # Alignment rules of __post_init__ (they hold for any sane frame; enforce anyway).
        g_frac = min(g_frac, p.frac_bits + coord_frac)
        vel_frac = max(vel_frac, coord_frac + 1)
        return cls(order=order, coord_frac=coord_frac, a=a, b=b, c=a, d=d, p=p, q=p,
                   g_frac=g_frac, vel_frac=vel_frac)


@dataclass(frozen=True)
class WindowCoeffs:
    """What the host loads into the hardware for one window: the six raw warp coefficients
    (signed integers in their :class:`CoeffFormat`), ``thr_fx``, the window's threshold
    (signed ``T + F + 2`` bits, units of ``2**-F`` tau steps), and ``window_us``, the window's
    length (0: the configuration's ``window_us``; another length only on a configuration with
    per-window lengths, ``window_min_us < window_us``), and ``erode_rank``, the rank of the
    window's opening erosion (0: the configuration's ``erode_rank``; 1..15 on a configuration
    with ``per_window_rank``). On a configuration with ``per_window_test`` also the window's
    time test: ``two_sided`` (0/1: the low side too), ``floor`` (0/1: the significance floor's
    per-count thresholds, ``PipelineConfig.floor_table``) and the view clip's margins
    ``clip_left``, ``clip_right`` (accumulator columns, each in ``[0, acc_width]``),
    ``clip_top``, ``clip_bottom`` (rows, ``[0, acc_height]``): the time test passes nothing
    in them (all 0 elsewhere). On a configuration with ``edge_ref`` also the window's edge
    reference (:data:`EDGE_NAMES`: ``edge_ref`` 0/1 and each border's displacement ``d0``,
    ``dd``, signed, in ``[-EDGE_FIELD_MAX, EDGE_FIELD_MAX)`` = ``[-2**25, 2**25)``): with it
    the pixels outside the clip are tested against their own view interval instead of
    passing nothing (:meth:`evcollide.golden.model.Scanner.score`).
    :meth:`PipelineConfig.check_coeffs` validates them."""

    a: int = 0
    b: int = 0
    c: int = 0
    d: int = 0
    p: int = 0
    q: int = 0
    thr_fx: int = 0
    window_us: int = 0
    erode_rank: int = 0
    two_sided: int = 0
    floor: int = 0
    clip_left: int = 0
    clip_right: int = 0
    clip_top: int = 0
    clip_bottom: int = 0
    edge_ref: int = 0
    edge_left_d0: int = 0
    edge_left_dd: int = 0
    edge_right_d0: int = 0
    edge_right_dd: int = 0
    edge_top_d0: int = 0
    edge_top_dd: int = 0
    edge_bottom_d0: int = 0
    edge_bottom_dd: int = 0

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _check_int(f.name, getattr(self, f.name)))

    def with_threshold(self, thr_fx: int) -> "WindowCoeffs":
        return replace(self, thr_fx=thr_fx)


def _all_zero(values: dict, what: str) -> None:
    """ValueError naming the first of ``values`` (name -> int) that is not 0: fields of a
    ``what`` that the configuration does not have."""
    for n, v in values.items():
        if v:
            raise ValueError(f"{n} must be 0 (this configuration has no {what}), not {v!r}")


@dataclass(frozen=True)
class PipelineConfig:
    """Everything the pipeline's hardware is built for (see the module docstring).

    Fields: ``width``, ``height`` (sensor frame, pixels); ``binning`` (1, 2, 4, 8: the
    accumulator frame is ``width // b`` x ``height // b``; warped events in the remainder
    columns/rows are dropped as out of frame); ``window_us`` (W); ``time_bits`` (T, default
    11: docs/fixed-point.md, 'Time width'); ``count_bits`` (C; None: :func:`default_count_bits`);
    ``frac_bits`` (F, of the mean and threshold); ``time_shift`` (None: derived, see
    :attr:`time_shift`); ``warp`` (:class:`WarpFormat`, None: designed for the
    frame); ``cx_fx``, ``cy_fx`` (principal point with ``warp.coord_frac`` fraction bits, None:
    the frame centre); ``score``, ``count_min``, ``morphology``, ``erode_rank``, ``support`` (as in
    AlgorithmParams; ``support`` > 0 puts the support stage before the 4x4 stages);
    ``status_bits`` (width of the status counters, which saturate); ``name`` (preset name);
    ``warp_origin_us`` (the warp's reference time, as an offset from the window start in
    ``[0, W - 1]``: 0 warps to the window start as published, ``W // 2`` to its centre; the
    WarpUnit's time is then the signed ``dt - warp_origin_us``, see :attr:`warp_dt_range`);
    ``window_min_us`` (None: ``window_us``, every window ``W`` long; ``replace(window_us=...)``
    of a fixed-window configuration keeps it fixed; below it the host gives
    each window its length in ``[window_min_us, window_us]`` with its coefficients
    (``WindowCoeffs.window_us``), and tau's multiplier follows it: :meth:`time_mult_of`. The
    widths (dt, the warp formats, tau's shift) are those of the longest window.);
    ``per_window_rank`` (the opening's erosion rank comes with each window's coefficients,
    ``WindowCoeffs.erode_rank`` in 1..15; ``erode_rank`` is then the rank of a set that gives
    none and must be below 16: the chain's erosion is a rank erosion);
    ``per_window_test`` (each window's coefficients carry its time test: ``two_sided``,
    ``floor`` and the view clip's margins, :class:`WindowCoeffs`) and ``floor_z`` (the
    significance floor's z, 0: none; the thresholds of pixels of 1..``FLOOR_COUNTS`` events,
    :attr:`floor_table`, are constants of the hardware); ``edge_ref`` (each window's
    coefficients may carry the edge reference, :data:`EDGE_NAMES`; the golden model and the
    RTL's Scanner implement it).
    """

    width: int
    height: int
    binning: int = 1
    window_us: int = 10_000
    time_bits: int = 11
    count_bits: int | None = None
    frac_bits: int = 4
    time_shift: int | None = None
    warp: WarpFormat | None = None
    cx_fx: int | None = None
    cy_fx: int | None = None
    score: str = "time"
    count_min: int = 1
    morphology: str = "open"
    erode_rank: int = 16
    support: int = 0
    status_bits: int = 32
    name: str = "custom"
    warp_origin_us: int = 0
    window_min_us: int | None = None
    per_window_rank: bool = False
    per_window_test: bool = False
    floor_z: float = 0.0
    edge_ref: bool = False

    def __post_init__(self):
        _set = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        _set("width", _check_int("width", self.width, 1, 1 << 14))
        _set("height", _check_int("height", self.height, 1, 1 << 14))
        if self.binning not in (1, 2, 4, 8):
            raise ValueError(f"binning must be 1, 2, 4 or 8, not {self.binning!r}")
        if self.width < self.binning or self.height < self.binning:
            raise ValueError(f"frame {self.width}x{self.height} must be at least one bin "
                             f"({self.binning}) on each side")
        _set("window_us", _check_int("window_us", self.window_us, 1, 1 << 24))
        _set("time_bits", _check_int("time_bits", self.time_bits, 1, 20))
        if self.count_bits is None:
            # As wide as the LFE5U-85F holds, 6 bits at most, 4 at least (docs/fixed-point.md,
            # 'Count width': at 10 rad/s a compensated edge piles up to ~70 events a pixel).
            _set("count_bits", default_count_bits(self.width // self.binning,
                                                  self.height // self.binning, self.time_bits))
        _set("count_bits", _check_int("count_bits", self.count_bits, 1, 16))
        _set("frac_bits", _check_int("frac_bits", self.frac_bits, 0, 16))
        _set("status_bits", _check_int("status_bits", self.status_bits, 8, 62))
        if self.score not in SCORES:
            raise ValueError(f"score must be one of {', '.join(SCORES)}, not {self.score!r}")
        morphology_stages(self.morphology)
        _set("support", _check_int("support", self.support, 0, 4))
        _set("erode_rank", _check_int("erode_rank", self.erode_rank, 1, 16))
        if not isinstance(self.per_window_rank, bool):
            raise ValueError(f"per_window_rank must be a bool, not {self.per_window_rank!r}")
        if self.per_window_rank and (self.erode_rank == 16 or "erode" not in
                                     morphology_stages(self.morphology)):
            raise ValueError("per_window_rank needs an opening with a rank erosion "
                             "(erode_rank below 16)")
        _set("count_min", _check_int("count_min", self.count_min, 1, self.count_max))
        if not isinstance(self.per_window_test, bool):
            raise ValueError(f"per_window_test must be a bool, not {self.per_window_test!r}")
        _set("floor_z", check_floor_z("floor_z", self.floor_z))
        if self.floor_z and not self.per_window_test:
            raise ValueError("floor_z needs per_window_test (the floor is chosen per window)")
        if not isinstance(self.edge_ref, bool):
            raise ValueError(f"edge_ref must be a bool, not {self.edge_ref!r}")
        if self.edge_ref and not self.per_window_test:
            raise ValueError("edge_ref needs per_window_test (it tests the view clip's strip)")
        if self.edge_ref and self.warp_origin_us:
            raise ValueError("edge_ref needs warp_origin_us 0 (the scene at every warped "
                             "pixel is in view at the window start)")
        W, T = self.window_us, self.time_bits
        if self.window_min_us is None:
            _set("window_min_us", W)
        _set("window_min_us", _check_int("window_min_us", self.window_min_us, 1, W))
        if self.time_shift is None:
            # 2**(SHIFT+T) >= 2**bitlen(W^2) > W^2 > W(W-1)/2: the tau bound holds (below);
            # 2**SHIFT >= 2**bitlen(W) > W keeps |dt*M/2**SHIFT - dt*2**T/W| < 1/2.
            shift = max((W * W).bit_length() - T, W.bit_length())
            if self.window_min_us < W:
                # Per-window lengths: the smallest SHIFT of both conditions (the bound as
                # 2**(SHIFT+T+1) > W(W-1), exactly), which keeps the multiplier of the
                # shortest window one bit narrower (20 ms of 20-50 ms: 17 bits, so the
                # WindowClock's dt * M fits a MULT18X18D with its input registers).
                shift = max(W.bit_length(), (W * (W - 1)).bit_length() - T - 1)
            _set("time_shift", shift)
        _set("time_shift", _check_int("time_shift", self.time_shift, 0, 40))
        _set("warp_origin_us", _check_int("warp_origin_us", self.warp_origin_us, 0,
                                          self.window_min_us - 1))
        mult = self.time_mult
        if mult < 1 or ((W - 1) * mult) >> self.time_shift >= (1 << T):
            raise ValueError(f"time_shift must make tau = (dt * M) >> SHIFT < 2**{T} for "
                             f"dt < {W} (2**(SHIFT+T+1) > W*(W-1)), not {self.time_shift!r}")
        if self.variable_windows and (1 << (self.time_shift + T + 1)) <= W * (W - 1):
            # The bound of golden.model.WindowClock for every length up to W at once.
            raise ValueError(f"time_shift must make 2**(SHIFT+T+1) > W*(W-1) for per-window "
                             f"lengths up to {W} us, not {self.time_shift!r}")
        if self.warp is None:
            span = _warp_span(W, self.warp_origin_us)
            _set("warp", WarpFormat.design(self.width, self.height, span,
                                           order=default_warp_order(span)))
        if not isinstance(self.warp, WarpFormat):
            raise ValueError(f"warp must be a WarpFormat, not {self.warp!r}")
        fp = self.warp.coord_frac
        if self.cx_fx is None:
            _set("cx_fx", ((self.width - 1) << fp) // 2)
        if self.cy_fx is None:
            _set("cy_fx", ((self.height - 1) << fp) // 2)
        _set("cx_fx", _check_int("cx_fx", self.cx_fx, 0, ((self.width - 1) << fp)))
        _set("cy_fx", _check_int("cy_fx", self.cy_fx, 0, ((self.height - 1) << fp)))
        worst = max(b for _, b in self.warp_bounds().values())
        if worst >= 1 << _INT64_SAFE:
            raise ValueError(f"warp formats must keep every intermediate below 2**{_INT64_SAFE}"
                             f" (the golden model computes in int64), not 2**"
                             f"{math.log2(worst):.1f}")

    # ---- constructors ---------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str, **overrides) -> "PipelineConfig":
        """A preset by name (:data:`PRESETS`) with field overrides; ``warp_order=``,
        ``max_rate=`` and ``f_range=`` redesign the warp formats (see WarpFormat.design)."""
        if name not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)}, not {name!r}")
        w, h, b = PRESETS[name]
        kw = {"width": w, "height": h, "binning": b, "name": name}
        kw.update(overrides)
        return cls._build(kw)

    @classmethod
    def davis240(cls, **overrides) -> "PipelineConfig":
        return cls.preset("davis240", **overrides)

    @classmethod
    def davis346(cls, **overrides) -> "PipelineConfig":
        return cls.preset("davis346", **overrides)

    @classmethod
    def hd_bin4(cls, **overrides) -> "PipelineConfig":
        return cls.preset("hd_bin4", **overrides)

    @classmethod
    def hd(cls, **overrides) -> "PipelineConfig":
        return cls.preset("hd", **overrides)

    @classmethod
    def from_params(cls, params: AlgorithmParams, camera, **fx) -> "PipelineConfig":
        """The configuration that runs ``params`` on ``camera`` (a :class:`Camera` or a
        ``(width, height)`` pair): window, binning, score, count_min and morphology from
        ``params`` (and its support filter; with ego-motion modes the longest window and
        per-window lengths down to the shortest); the principal point from the camera's intrinsics
        (else the frame centre);
        the warp formats designed for the frame and the camera's focal lengths. ``fx``
        overrides fields (e.g. ``time_bits=12``) or the design knobs ``warp_order``,
        ``max_rate``, ``f_range``. The name is the matching preset's when the frame and binning
        are one, else ``custom``."""
        if not isinstance(params, AlgorithmParams):
            raise ValueError(f"params must be AlgorithmParams, not {params!r}")
        if isinstance(camera, Camera):
            width, height = int(camera.width), int(camera.height)
        else:
            try:
                width, height = (int(v) for v in camera)
            except (TypeError, ValueError):
                raise ValueError(f"camera must be a Camera or (width, height), "
                                 f"not {camera!r}") from None
            camera = None
        name = "custom"
        for k, (w, h, b) in PRESETS.items():
            if (w, h, b) == (width, height, params.binning):
                name = k
        w_min, w_max = params.window_lengths
        kw = {"width": width, "height": height, "binning": params.binning,
              "window_us": w_max, "score": params.score,
              "count_min": int(params.count_min), "morphology": params.morphology,
              "erode_rank": int(params.erode_rank), "support": int(params.support),
              "warp_origin_us": int(params.warp_origin_us), "name": name}
        if w_min < w_max:
            kw["window_min_us"] = w_min    # ego-motion modes: per-window lengths
        if params.has_modes and params.for_mode(True).erode_rank != params.erode_rank:
            kw["per_window_rank"] = True   # and per-window erosion ranks
        modes = (params.for_mode(False), params.for_mode(True)) if params.has_modes \
            else (params,)
        if any(m.two_sided or m.floor_z or m.clip_view for m in modes):
            kw["per_window_test"] = True   # and per-window time tests
            zs = {float(m.floor_z) for m in modes if m.floor_z}
            if len(zs) > 1:
                raise ValueError(f"the two modes' floor_z must be one value (the hardware's "
                                 f"table), not {sorted(zs)}")
            kw["floor_z"] = zs.pop() if zs else 0.0
            if any(m.edge_ref for m in modes):
                kw["edge_ref"] = True      # and the edge reference
        if camera is not None and camera.has_intrinsics:
            kw["_camera"] = camera
        kw.update(fx)
        return cls._build(kw)

    @classmethod
    def _build(cls, kw: dict) -> "PipelineConfig":
        camera = kw.pop("_camera", None)
        order = kw.pop("warp_order", None)
        max_rate = kw.pop("max_rate", MAX_RATE)
        f_range = kw.pop("f_range", None)
        names = {f.name for f in fields(cls) if f.init}
        bad = sorted(set(kw) - names)
        if bad:
            raise ValueError(f"unknown PipelineConfig field {bad[0]!r} (fields: "
                             f"{', '.join(sorted(names))}; design knobs: warp_order, "
                             f"max_rate, f_range)")
        w, h = int(kw["width"]), int(kw["height"])
        window = int(kw.get("window_us", 10_000))
        if "warp" in kw and kw["warp"] is not None:
            if order is not None and kw["warp"].order != order:
                raise ValueError(f"warp_order must match warp.order {kw['warp'].order}, "
                                 f"not {order!r}")
        else:
            if f_range is None:
                f_range = (min(w, h) / 2.0, 2.0 * max(w, h))
                if camera is not None:
                    fs = (float(camera.fx), float(camera.fy))
                    f_range = (min(f_range[0], *fs), max(f_range[1], *fs))
            span = _warp_span(window, int(kw.get("warp_origin_us", 0)))
            kw["warp"] = WarpFormat.design(w, h, span,
                                           order=default_warp_order(span) if order is None
                                           else order,
                                           max_rate=max_rate, f_range=f_range)
        if camera is not None:
            fp = kw["warp"].coord_frac
            kw.setdefault("cx_fx", _round_half_up(float(camera.cx) * (1 << fp)))
            kw.setdefault("cy_fx", _round_half_up(float(camera.cy) * (1 << fp)))
        return cls(**kw)

    def replace(self, **changes) -> "PipelineConfig":
        """A copy with fields changed. When ``window_us`` or ``time_bits`` change, the derived
        ``time_shift`` is recomputed unless given; when ``window_us``, ``width`` or ``height``
        change, the warp formats are redesigned (same order, default design knobs) unless
        ``warp`` is given, and the principal point is re-centred unless given."""
        if ("window_us" in changes or "time_bits" in changes) and "time_shift" not in changes:
            changes["time_shift"] = None
        if "window_us" in changes and "window_min_us" not in changes \
                and not self.variable_windows:
            changes["window_min_us"] = None   # fixed windows stay fixed at the new length
        geo = {"window_us", "width", "height"} & set(changes)
        if geo and "warp" not in changes:
            w = int(changes.get("width", self.width))
            h = int(changes.get("height", self.height))
            span = _warp_span(int(changes.get("window_us", self.window_us)),
                              int(changes.get("warp_origin_us", self.warp_origin_us)))
            changes["warp"] = WarpFormat.design(w, h, span, order=self.warp.order)
        new_fp = changes["warp"].coord_frac if changes.get("warp") else self.warp.coord_frac
        if {"width", "height"} & set(changes) or new_fp != self.warp.coord_frac:
            changes.setdefault("cx_fx", None)
            changes.setdefault("cy_fx", None)
        return replace(self, **changes)

    # ---- derived: time ----------------------------------------------------------------------
    @property
    def warp_order(self) -> int:
        return self.warp.order

    @property
    def stage_limit(self) -> tuple[int, int]:
        """``(Lx, Ly)``: the WarpUnit clamps its intermediate stage points (not the event's own
        centred coordinates) to ``[-Lx, Lx] x [-Ly, Ly]``, twice the sensor frame with
        ``coord_frac`` fraction bits. A point displaced that far lands out of frame in any
        real use; the clamp bounds every register of the later stages."""
        fp = self.warp.coord_frac
        return (2 * self.width) << fp, (2 * self.height) << fp

    @property
    def time_mult(self) -> int:
        """``M = round(2**(time_shift + T) / W)`` (half up): tau's constant multiplier."""
        return self.time_mult_of(self.window_us)

    def time_mult_of(self, window_us: int) -> int:
        """tau's multiplier for a window ``window_us`` long: ``round(2**(time_shift + T) /
        window_us)`` (half up)."""
        w = int(window_us)
        return ((1 << (self.time_shift + self.time_bits + 1)) + w) // (2 * w)

    @property
    def variable_windows(self) -> bool:
        """Each window's length comes with its coefficients (``window_min_us < window_us``)."""
        return self.window_min_us < self.window_us

    @property
    def mult_bits(self) -> int:
        """Width of tau's multiplier: that of the shortest window's, the largest."""
        return max(1, self.time_mult_of(self.window_min_us).bit_length())

    def rank_of(self, coeffs: WindowCoeffs) -> int:
        """The opening's erosion rank of the window ``coeffs`` belong to."""
        return int(coeffs.erode_rank) or int(self.erode_rank)

    def window_of(self, coeffs: WindowCoeffs) -> int:
        """The length of the window ``coeffs`` belong to (``coeffs.window_us`` or ``W``)."""
        return int(coeffs.window_us) or int(self.window_us)

    @property
    def dt_bits(self) -> int:
        """Unsigned width of ``dt = t - t_start`` in ``[0, W - 1]``."""
        return max(1, (self.window_us - 1).bit_length())

    @property
    def warp_dt_range(self) -> tuple[int, int]:
        """``(lo, hi)``: the WarpUnit's time ``dt - warp_origin_us`` lies in ``[lo, hi]``."""
        return -self.warp_origin_us, self.window_us - 1 - self.warp_origin_us

    @property
    def warp_dt_max(self) -> int:
        """The largest ``|dt - warp_origin_us|``: the span the warp formats are designed for."""
        return _warp_span(self.window_us, self.warp_origin_us) - 1

    @property
    def warp_dt_bits(self) -> tuple[int, bool]:
        """``(bits, signed)`` of the WarpUnit's time: ``dt_bits`` unsigned when the origin is
        the window start, else signed (two's complement, sign included)."""
        if self.warp_origin_us == 0:
            return self.dt_bits, False
        return self.warp_dt_max.bit_length() + 1, True

    @property
    def tau_max(self) -> int:
        """The largest tau, at ``dt = W - 1`` (``< 2**T``)."""
        return ((self.window_us - 1) * self.time_mult) >> self.time_shift

    # ---- derived: accumulator and threshold --------------------------------------------------
    @property
    def acc_width(self) -> int:
        return self.width // self.binning

    @property
    def acc_height(self) -> int:
        return self.height // self.binning

    @property
    def pixels(self) -> int:
        return self.acc_width * self.acc_height

    @property
    def binning_shift(self) -> int:
        return self.binning.bit_length() - 1

    @property
    def count_max(self) -> int:
        return (1 << self.count_bits) - 1

    @property
    def sum_bits(self) -> int:
        """Width of a pixel's tsum: ``C + T`` (``count_max * (2**T - 1) < 2**(C+T)``)."""
        return self.count_bits + self.time_bits

    @property
    def n_bits(self) -> int:
        """Width of the window total N, which stops at ``2**n_bits - 1``; wide enough for every
        event the banks can store (``pixels * count_max``), so up to that many events in a
        window the mean is exact whatever saturates."""
        return (self.pixels * self.count_max).bit_length()

    @property
    def s_bits(self) -> int:
        """Width of the window total S (at most ``(2**n_bits - 1) * (2**T - 1)``)."""
        return (((1 << self.n_bits) - 1) * ((1 << self.time_bits) - 1)).bit_length()

    @property
    def mean_bits(self) -> int:
        """Unsigned width of ``mean_fx = floor(S * 2**F / N)`` (at most ``(2**T-1) * 2**F``)."""
        return self.time_bits + self.frac_bits

    @property
    def thr_bits(self) -> int:
        """Signed width of ``thr_fx``, range ``[-2**(T+F), 2**(T+F)]``."""
        return self.time_bits + self.frac_bits + 2

    @property
    def thr_min(self) -> int:
        return -(1 << (self.time_bits + self.frac_bits))

    @property
    def thr_max(self) -> int:
        return 1 << (self.time_bits + self.frac_bits)

    @property
    def k_bits(self) -> int:
        """Signed width of ``K_fx``, range ``[-1, 2**(T+F) - 1]``."""
        return self.time_bits + self.frac_bits + 1

    @property
    def k_min(self) -> int:
        return -1

    @property
    def k_max(self) -> int:
        return (1 << (self.time_bits + self.frac_bits)) - 1

    @property
    def morphology_stages(self) -> tuple[str, ...]:
        """The 4x4 stages of ``morphology``, in order."""
        return morphology_stages(self.morphology)

    @property
    def mask_stages(self) -> tuple[str, ...]:
        """Every line-buffered stage after the scanner, in order: ``support`` (when
        ``support`` > 0), then :attr:`morphology_stages`."""
        return (("support",) if self.support else ()) + self.morphology_stages

    @property
    def stage_ranks(self) -> tuple[int | None, ...]:
        """Per :attr:`mask_stages` entry, the rank of an erosion (``erode_rank`` for the
        opening's, the last one; 16 for the closing's) and None for the other stages."""
        stages = self.mask_stages
        last = max((n for n, s in enumerate(stages) if s == "erode"), default=-1)
        return tuple((self.erode_rank if n == last else 16) if s == "erode" else None
                     for n, s in enumerate(stages))

    @property
    def status_max(self) -> int:
        return (1 << self.status_bits) - 1

    @property
    def floor_table(self) -> tuple[int, ...]:
        """The significance floor's thresholds of pixels of ``c = 1..FLOOR_COUNTS`` events, in
        ``thr_fx`` units: ``round(z / sqrt(12 c) * 2**(T+F))`` (ties up, as the host rounds
        ``thr_fx``); all 0 without a floor (``floor_z`` 0). A window with ``floor`` tests a
        pixel of ``c`` such events against ``max(thr_fx, floor_table[c - 1])``."""
        one = 1 << (self.time_bits + self.frac_bits)
        if not self.floor_z:
            return (0,) * FLOOR_COUNTS
        return tuple(min(math.floor(self.floor_z / math.sqrt(12.0 * c) * one + 0.5),
                         self.thr_max) for c in range(1, FLOOR_COUNTS + 1))

    @property
    def test_names(self) -> tuple[str, ...]:
        """The per-window time test's fields of :class:`WindowCoeffs` in each window's
        coefficient set: :data:`TEST_NAMES` on a configuration with ``per_window_test`` (in
        the hardware they travel with the window's records to the MeanUnit and the Scanner),
        and with ``edge_ref`` also :data:`EDGE_NAMES` (which travel beside the records to the
        Scanner, in the edge FIFO); none elsewhere."""
        if not self.per_window_test:
            return ()
        return TEST_NAMES + (EDGE_NAMES if self.edge_ref else ())

    @property
    def clip_bits(self) -> tuple[int, int]:
        """Widths of the view clip's column and row margins (``[0, acc_width]``,
        ``[0, acc_height]``)."""
        return self.acc_width.bit_length(), self.acc_height.bit_length()

    # ---- coefficients -------------------------------------------------------------------------
    def check_coeffs(self, coeffs: WindowCoeffs) -> WindowCoeffs:
        """``coeffs`` if every raw value fits its format, else ValueError naming it."""
        if not isinstance(coeffs, WindowCoeffs):
            raise ValueError(f"coeffs must be WindowCoeffs, not {coeffs!r}")
        for name in COEFF_NAMES:
            fmt = self.warp.format(name)
            raw = getattr(coeffs, name)
            if not fmt.fits(raw):
                raise ValueError(f"coefficient {name} must fit {fmt.describe()} "
                                 f"([{fmt.raw_min}, {fmt.raw_max}]), not {raw!r}")
        if not self.thr_min <= coeffs.thr_fx <= self.thr_max:
            raise ValueError(f"thr_fx must be in [{self.thr_min}, {self.thr_max}], "
                             f"not {coeffs.thr_fx!r}")
        r = coeffs.erode_rank
        if r and not ((self.per_window_rank and 1 <= r <= 15) or r == self.erode_rank):
            what = ("in 1..15" if self.per_window_rank else
                    f"0 or {self.erode_rank} (this configuration's rank is fixed)")
            raise ValueError(f"erode_rank must be {what}, not {r!r}")
        test = {n: getattr(coeffs, n) for n in TEST_NAMES}
        if not self.per_window_test:
            _all_zero(test, "per-window time test")
        else:
            for n in ("two_sided", "floor"):
                if test[n] not in (0, 1):
                    raise ValueError(f"{n} must be 0 or 1, not {test[n]!r}")
            if test["floor"] and not self.floor_z:
                raise ValueError("floor must be 0 (this configuration has no floor: floor_z "
                                 "0)")
            for n, top in (("clip_left", self.acc_width), ("clip_right", self.acc_width),
                           ("clip_top", self.acc_height), ("clip_bottom", self.acc_height)):
                if not 0 <= test[n] <= top:
                    raise ValueError(f"{n} must be in [0, {top}], not {test[n]!r}")
        edge = {n: getattr(coeffs, n) for n in EDGE_NAMES}
        if not self.edge_ref:
            _all_zero(edge, "edge reference")
        else:
            if edge["edge_ref"] not in (0, 1):
                raise ValueError(f"edge_ref must be 0 or 1, not {edge['edge_ref']!r}")
            for n, v in edge.items():
                if n != "edge_ref" and not -EDGE_FIELD_MAX <= v < EDGE_FIELD_MAX:
                    raise ValueError(f"{n} must be in {_EDGE_RANGE}, not {v!r}")
            # the displacement stays in range all along each border (the RTL's accumulators
            # are as wide as d0): checked at its far end, the line being straight
            for s, n in (("left", self.acc_height), ("right", self.acc_height),
                         ("top", self.acc_width), ("bottom", self.acc_width)):
                end = edge[f"edge_{s}_d0"] + edge[f"edge_{s}_dd"] * (n - 1)
                if not -EDGE_FIELD_MAX <= end < EDGE_FIELD_MAX:
                    raise ValueError(f"edge_{s}_d0 + edge_{s}_dd * {n - 1} must be in "
                                     f"{_EDGE_RANGE} (the displacement at the border's far "
                                     f"end), not {end!r}")
        w = coeffs.window_us
        if w and not self.window_min_us <= w <= self.window_us:
            what = (f"in [{self.window_min_us}, {self.window_us}]" if self.variable_windows
                    else f"0 or {self.window_us} (this configuration's windows are all one "
                         f"length)")
            raise ValueError(f"window_us must be {what}, not {w!r}")
        return coeffs

    # ---- warp bounds ------------------------------------------------------------------------
    def warp_bounds(self, coeffs: "WindowCoeffs | None" = None,
                    clamp: bool = True) -> dict[str, tuple[int, int]]:
        """Worst-case magnitude of every WarpUnit intermediate, as ``name -> (signed bits,
        bound)``: ``|value| <= bound`` for every event and every coefficient that fits its
        format (interval arithmetic along the same stages as golden.model.WarpUnit). The RTL
        sizes its registers from ``bits`` (two's complement, sign included). With ``coeffs``,
        the bounds for those coefficients only; ``clamp=False`` leaves out the stage-point
        clamp (so ``X2 <= Lx`` proves the clamp inactive)."""
        wf = self.warp
        fp, fv, fg = wf.coord_frac, wf.vel_frac, wf.g_frac
        dt = self.warp_dt_max
        if coeffs is None:
            mag = {n: -wf.format(n).raw_min for n in COEFF_NAMES}
        else:
            mag = {n: abs(int(getattr(coeffs, n))) for n in COEFF_NAMES}
        big = 1 << 200  # no clamp
        fpq = wf.pq_frac
        out: dict[str, int] = {}
        bx = max(self.cx_fx, ((self.width - 1) << fp) - self.cx_fx)
        by = max(self.cy_fx, ((self.height - 1) << fp) - self.cy_fx)
        out["X0"], out["Y0"] = bx, by
        stages = _STAGES[wf.order]
        xs, ys = [bx], [by]
        ks: list[tuple[int, int]] = []
        for j in range(len(stages[0]) + 1):
            X, Y = xs[j], ys[j]
            gs = ((mag["p"] << (fpq - wf.p.frac_bits)) * Y
                  + (mag["q"] << (fpq - wf.q.frac_bits)) * X)
            g = _rsr_bound(gs, fpq + fp - fg)
            fsx, fsy = wf.sum_frac("vx"), wf.sum_frac("vy")
            sx = ((mag["a"] << (fsx - wf.a.frac_bits)) + (mag["b"] << (fsx - wf.b.frac_bits - fp))
                  * Y + (g << (fsx - fg - fp)) * X)
            sy = ((mag["c"] << (fsy - wf.c.frac_bits)) + (mag["d"] << (fsy - wf.d.frac_bits - fp))
                  * X + (g << (fsy - fg - fp)) * Y)
            vx, vy = _rsr_bound(sx, fsx - fv), _rsr_bound(sy, fsy - fv)
            out[f"gsum{j + 1}"], out[f"g{j + 1}"] = gs, g
            out[f"sx{j + 1}"], out[f"sy{j + 1}"] = sx, sy
            out[f"vx{j + 1}"], out[f"vy{j + 1}"] = vx, vy
            ks.append((vx, vy))
            if j < len(stages[0]):
                wts, e = stages[0][j], stages[1][j]
                cx = sum(abs(w) * ks[i][0] for i, w in enumerate(wts))
                cy = sum(abs(w) * ks[i][1] for i, w in enumerate(wts))
                out[f"kx{j + 2}"], out[f"ky{j + 2}"] = cx, cy
                out[f"mx{j + 2}"], out[f"my{j + 2}"] = dt * cx, dt * cy
                lx, ly = self.stage_limit if clamp else (big, big)
                xs.append(min(bx + _rsr_bound(dt * cx, fv - fp + e), lx))
                ys.append(min(by + _rsr_bound(dt * cy, fv - fp + e), ly))
                out[f"X{j + 2}"], out[f"Y{j + 2}"] = xs[-1], ys[-1]
        fin = stages[2]
        cx = sum(abs(w) * ks[i][0] for i, w in enumerate(fin))
        cy = sum(abs(w) * ks[i][1] for i, w in enumerate(fin))
        out["kx_out"], out["ky_out"] = cx, cy
        out["mx_out"], out["my_out"] = dt * cx, dt * cy
        out["xq"] = (((self.width - 1) << fv) + dt * cx)
        out["yq"] = (((self.height - 1) << fv) + dt * cy)
        out["x_out"] = self.width + _rsr_bound(dt * cx, fv)
        out["y_out"] = self.height + _rsr_bound(dt * cy, fv)
        return {k: (int(v).bit_length() + 1, int(v)) for k, v in out.items()}

    # ---- memory -----------------------------------------------------------------------------
    def memory(self) -> dict:
        """On-chip memory: the two accumulator banks (``C + (C + T)`` bits a pixel: 19 for the
        defaults C = 4, T = 11; 18, one EBR word in 1024 x 18 mode, for T = 10) and one EBR
        of line buffer per 4x4
        stage (3 rows of ``acc_width`` bits as an ``acc_width x 3`` memory in 4096 x 4 mode).
        A bank's word may be split into lanes of different EBR modes (e.g. 20 bits = 18 in
        1024 x 18 plus 2 in 8192 x 2), all read at the same address: ``ebr_lanes`` is the
        cheapest such split. Returns ``bits_per_pixel``, ``pixels``, ``bank_bits``,
        ``both_banks_bits``, ``ebr_lanes`` ((depth, width) per lane), ``ebr_banks``,
        ``ebr_banks_1024x18`` (the same banks in 1024 x 18 mode only, for comparison),
        ``ebr_line_buffers``, ``ebr_total``, ``ebr_available`` (LFE5U-85F: 208) and
        ``fits_lfe5u_85f``."""
        bpp = self.count_bits + self.sum_bits
        words, lanes = _ebr_lanes(self.pixels, bpp)
        ebr_banks = 2 * words
        ebr_lines = len(self.mask_stages) * math.ceil(self.acc_width / 4096)
        total = ebr_banks + ebr_lines
        return {"preset": self.name, "frame": (self.acc_width, self.acc_height),
                "bits_per_pixel": bpp, "pixels": self.pixels, "bank_bits": bpp * self.pixels,
                "both_banks_bits": 2 * bpp * self.pixels, "ebr_lanes": lanes,
                "ebr_banks": ebr_banks,
                "ebr_banks_1024x18": 2 * math.ceil(self.pixels / 1024) * math.ceil(bpp / 18),
                "ebr_line_buffers": ebr_lines, "ebr_total": total,
                "ebr_available": LFE5U_85F_EBR, "fits_lfe5u_85f": total <= LFE5U_85F_EBR}

    def widths(self) -> dict[str, tuple[int, bool]]:
        """Every register of the pipeline as ``name -> (bits, signed)`` (docs/fixed-point.md)."""
        wf = self.warp
        out = {
            "x": (max(1, (self.width - 1).bit_length()), False),
            "y": (max(1, (self.height - 1).bit_length()), False),
            "dt": (self.dt_bits, False),
            "warp_dt": self.warp_dt_bits,
            "time_mult": (self.time_mult.bit_length(), False),
            "dt_times_mult": (((self.window_us - 1) * self.time_mult).bit_length(), False),
            "tau": (self.time_bits, False),
            "cx_fx": (max(1, ((self.width - 1) << wf.coord_frac).bit_length()), False),
            "cy_fx": (max(1, ((self.height - 1) << wf.coord_frac).bit_length()), False),
        }
        for n in COEFF_NAMES:
            out[f"coeff_{n}"] = (wf.format(n).width, True)
        for k, (bits, _) in self.warp_bounds().items():
            out[f"warp_{k}"] = (bits, True)
        out.update({
            "addr": (max(1, (self.pixels - 1).bit_length()), False),
            "count": (self.count_bits, False),
            "tsum": (self.sum_bits, False),
            "N": (self.n_bits, False),
            "S": (self.s_bits, False),
            "mean_fx": (self.mean_bits, False),
            "thr_fx": (self.thr_bits, True),
            "K_fx": (self.k_bits, True),
            "tsum_shifted": (self.sum_bits + self.frac_bits, False),
            "count_times_K": (self.count_bits + self.k_bits, True),
            "status_counter": (self.status_bits, False),
        })
        return out


#: ECP5 EBR (DP16KD) aspect ratios: (depth, width).
EBR_MODES = ((16384, 1), (8192, 2), (4096, 4), (2048, 9), (1024, 18), (512, 36))


#: Pixel word of accumulator banks held in external memory (see default_count_bits).
EXTERNAL_WORD_BITS = 32


def default_count_bits(acc_width: int, acc_height: int, time_bits: int) -> int:
    """The default count width C: the widest of 6, 5, 4 whose two banks (``2C + T`` bits a
    pixel) and four line buffers fit the LFE5U-85F's EBR. Where none fits, the banks need
    external memory, which the EBR does not bound: C is then the widest whose pixel word
    (count and time sum, ``2C + T`` bits) fits :data:`EXTERNAL_WORD_BITS` (one 32-bit word, two
    beats of the ULX3S's 16-bit SDRAM): 10 for T = 11. (A dense 640 x 480 recording with hot
    pixels saturates a 6-bit count in about 1 % of its events and changes detections; 10 bits
    do not: docs/results.md, 'Golden model against the float reference'.)"""
    pixels = int(acc_width) * int(acc_height)
    lines = 4 * math.ceil(int(acc_width) / 4096)
    for c in (6, 5, 4):
        words, _ = _ebr_lanes(pixels, 2 * c + int(time_bits))
        if 2 * words + lines <= LFE5U_85F_EBR:
            return c
    return max(1, (EXTERNAL_WORD_BITS - int(time_bits)) // 2)


def _ebr_lanes(pixels: int, bits: int) -> tuple[int, tuple[tuple[int, int], ...]]:
    """Fewest EBRs holding ``pixels`` words of ``bits`` bits, as lanes of EBR modes (exact
    dynamic programme over the bits still to place)."""
    best: list[tuple[int, tuple]] = [(0, ())]
    for b in range(1, bits + 1):
        best.append(min((best[max(0, b - w)][0] + math.ceil(pixels / d),
                         best[max(0, b - w)][1] + ((d, w),)) for d, w in EBR_MODES))
    return best[bits]


def _round_half_up(v: float) -> int:
    return int(math.floor(v + 0.5))


#: The longest warp (``max |dt - origin|``, us) the default RK3 serves; longer spans get RK4.
RK3_SPAN_US = 10_000


def default_warp_order(span_us: int) -> int:
    """The default integration order for a warp span (:func:`_warp_span`): Kutta's RK3 up to
    :data:`RK3_SPAN_US` (>= 99.87 % identical pixels at 10 rad/s on every preset), the
    classic RK4 beyond (at a 25 ms span, the `still` profile's 50 ms window warped to its
    centre, RK3 gives 96.7 % at HD and 99.05 % at davis346, RK4 >= 99.88 %:
    docs/fixed-point.md, 'Warp reference')."""
    return 3 if int(span_us) <= RK3_SPAN_US else 4


def _divisor(order: int) -> int:
    """:attr:`WarpFormat.divisor` of an integration order."""
    return 6 if order >= 3 else 1


def _warp_span(window_us: int, origin_us: int) -> int:
    """The window length whose ``dt`` range ``[0, span - 1]`` the warp formats are designed
    for: ``max |dt - origin| + 1`` (W for the window start, about W / 2 for the centre)."""
    w, o = int(window_us), int(origin_us)
    return max(o, w - 1 - o) + 1


def _rsr_bound(v: int, s: int) -> int:
    """Bound of ``|rshift_round(u, s)|`` for ``|u| <= v``."""
    if s <= 0:
        return v << (-s)
    return (v + (1 << (s - 1))) >> s


# Integration stages per order, in the datapath's integer weights (velocities already divided
# by WarpFormat.divisor): (stage-point weights over k1.., stage-point extra shift, final weights).
#   order 1 (Euler):  x' = x - dt*k1
#   order 2 (RK2):    P2 = P0 - (dt*k1)/2,             x' = x - dt*k2
#   order 3 (Kutta):  P2 = P0 - dt*(3 k1),  P3 = P0 - dt*(12 k2 - 6 k1),  x' = x - dt*(k1+4k2+k3)
#   order 4 (classic RK4): P2 = P0 - dt*(3 k1), P3 = P0 - dt*(3 k2), P4 = P0 - dt*(6 k3),
#                     x' = x - dt*(k1 + 2k2 + 2k3 + k4)
_STAGES: dict[int, tuple[tuple[tuple[int, ...], ...], tuple[int, ...], tuple[int, ...]]] = {
    1: ((), (), (1,)),
    2: (((1,),), (1,), (0, 1)),
    3: (((3,), (-6, 12)), (0, 0), (1, 4, 1)),
    4: (((3,), (0, 3), (0, 0, 6)), (0, 0, 0), (1, 2, 2, 1)),
}
