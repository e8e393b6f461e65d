"""Payload layouts of the pipeline's streams, all derived from one :class:`PipelineConfig`.

Every width comes from the golden configuration (``config.widths()``, ``config.warp``), so the
RTL never recomputes a width of its own. :class:`Layouts` builds and caches them per
configuration; the same layout objects encode and decode values in testbenches
(``layout.const({...})``, ``ctx.get(...)`` returns a ``data.Const`` view).

Streams (producer -> consumer):

* ``event_in`` (host/sensor -> WindowClock): :class:`InputKind` ``kind`` (an event or a
  time-only tick), ``x`` column, ``y`` row, ``p`` polarity, ``t`` microseconds modulo
  ``2**t_bits`` (window arithmetic is done on differences, so only gaps must stay below
  ``2**t_bits``).
* ``clock_item`` (WindowClock -> WarpUnit): :class:`ItemKind` ``kind``; for an event
  ``x, y, dt, tau``; for a window close ``window, events_in, invalid, overflow``.
* ``warp_item`` (WarpUnit -> Accumulator): events as ``addr, tau``; closes additionally carry
  ``out_of_frame`` and the window's ``thr_fx``.
* ``window_info`` (Accumulator -> MeanUnit -> Scanner): one record per window (its status
  counters, totals ``n``/``s`` of every event in the frame, ``stored`` (events stored, not
  saturated), ``bank``, ``empty``, and ``mean_fx``/``k_fx`` once the MeanUnit filled them in).
* ``scan_info`` (MeanUnit and edge FIFO -> Scanner -> status FIFO): the window record as the
  Scanner reads it: with the edge reference ``window_info`` and the window's ``edge`` fields,
  joined at the Scanner's input; elsewhere ``window_info`` itself. ``status_info`` (status
  FIFO -> MaskOutput): the part the MaskOutput reads.
* ``coeffs`` (host -> pipeline): one window's six raw warp coefficients and ``thr_fx``; on a
  configuration with per-window lengths also ``len`` (``window_len``: the window's length in
  microseconds and tau's multiplier for it), which the pipeline forks to the WindowClock; with
  per-window ranks ``erode_rank``; with per-window time tests ``two_sided``, ``floor`` and the
  clip margins (``TEST_NAMES``), with the edge reference also its switch and each border's
  displacement line (``EDGE_NAMES``; all of them ``PipelineConfig.test_names``). The test's
  fields (``record_test_names``) travel through the CLOSE item and the window record (there
  with the MeanUnit's ``k_lo_fx``, ``small_hi``, ``small_lo``, and with the edge reference
  ``edge_thr``) to the Scanner; the edge reference's (``edge``) are forked from the set at the
  top level into a FIFO beside the records and rejoin the record at the Scanner
  (:class:`~.pipeline.EventPipeline`). ``warp_coeffs`` (-> WarpUnit) is the set without them.
* ``mask_word`` (MaskOutput -> host): :class:`MaskWordKind` ``kind`` and ``data``
  (``word_bits`` wide); a ``PIXEL`` word's data is a ``pixel`` struct (``col``, ``row``).
"""

from __future__ import annotations

from functools import lru_cache

from amaranth.hdl import signed, unsigned
from amaranth.lib import data, enum

from evcollide.golden.config import COEFF_NAMES, EDGE_FIELD_BITS, EDGE_NAMES, PipelineConfig
from evcollide.golden.params import FLOOR_COUNTS

__all__ = ["InputKind", "ItemKind", "MaskWordKind", "ScoreMode", "STATUS_WORDS", "Layouts",
           "layouts"]


class InputKind(enum.Enum, shape=1):
    """``EVENT``: a camera event; ``TICK``: time only (closes windows that ended before ``t``,
    carries no event; used by the host at the end of a stream and by decoders on time words)."""
    EVENT = 0
    TICK = 1


class ItemKind(enum.Enum, shape=1):
    """Inside the pipeline: an ``EVENT`` of the current window, or the ``CLOSE`` of it."""
    EVENT = 0
    CLOSE = 1


class ScoreMode(enum.Enum, shape=2):
    """The per-pixel test (``PipelineConfig.score``), a run-time input of the Scanner."""
    TIME = 0
    COUNT = 1
    TIME_AND_COUNT = 2
    TIME_OR_COUNT = 3

    @classmethod
    def from_name(cls, name: str) -> "ScoreMode":
        return {"time": cls.TIME, "count": cls.COUNT, "time_and_count": cls.TIME_AND_COUNT,
                "time_or_count": cls.TIME_OR_COUNT}[name]


class MaskWordKind(enum.Enum, shape=4):
    """Output words of one window, in this order: ``HEADER`` (data = window index), one
    ``PIXEL`` per set mask pixel in raster order (data = ``pixel`` struct), then the status
    record: ``EVENTS_IN`` .. ``MASK_PIXELS`` as listed in :data:`STATUS_WORDS`;
    ``MASK_PIXELS`` is the window's last word."""
    HEADER = 0
    PIXEL = 1
    EVENTS_IN = 2
    OUT_OF_FRAME = 3
    SATURATED = 4
    DROPPED = 5
    STORED = 6
    TIME_TOTAL = 7
    MEAN_FX = 8
    K_FX = 9
    OVERFLOW = 10
    STALLS = 11
    MASK_PIXELS = 12


#: Status words after the pixels, in output order, with the golden ``WindowStatus`` field each
#: carries (None: hardware-only counters that the golden model has no notion of).
STATUS_WORDS = (
    (MaskWordKind.EVENTS_IN, "events_in"),
    (MaskWordKind.OUT_OF_FRAME, "out_of_frame"),
    (MaskWordKind.SATURATED, "saturated"),
    (MaskWordKind.DROPPED, "dropped"),
    (MaskWordKind.STORED, "stored"),
    (MaskWordKind.TIME_TOTAL, "time_total"),
    (MaskWordKind.MEAN_FX, "mean_fx"),
    (MaskWordKind.K_FX, "k_fx"),
    (MaskWordKind.OVERFLOW, None),
    (MaskWordKind.STALLS, None),
    (MaskWordKind.MASK_PIXELS, "mask_pixels"),
)


class Layouts:
    """All stream layouts and derived widths for one configuration (use :func:`layouts`).

    ``t_bits``: width of the input timestamp (default 32: microseconds modulo ``2**32``, so
    gaps between consecutive inputs must stay below 71 minutes).
    """

    def __init__(self, config: PipelineConfig, t_bits: int = 32):
        if not isinstance(config, PipelineConfig):
            raise TypeError(f"config must be a PipelineConfig, not {config!r}")
        w = config.widths()
        self.config = config
        self.t_bits = int(t_bits)
        if self.t_bits < config.dt_bits + 1:
            raise ValueError(f"t_bits must be >= dt_bits + 1 = {config.dt_bits + 1}, "
                             f"not {t_bits!r}")
        self.x_bits = w["x"][0]
        self.y_bits = w["y"][0]
        self.dt_bits = config.dt_bits
        self.tau_bits = config.time_bits
        self.addr_bits = w["addr"][0]
        self.count_bits = config.count_bits
        self.tsum_bits = config.sum_bits
        self.status_bits = config.status_bits
        self.n_bits = config.n_bits
        self.s_bits = config.s_bits
        self.mean_bits = config.mean_bits
        self.thr_bits = config.thr_bits
        self.k_bits = config.k_bits
        self.coeff_bits = {n: config.warp.format(n).width for n in COEFF_NAMES}
        # Mask word data: wide enough for every status counter, total and a pixel struct.
        self.pix_col_bits = max(1, (config.acc_width - 1).bit_length())
        self.pix_row_bits = max(1, (config.acc_height - 1).bit_length())
        self.word_bits = max(32, self.status_bits, self.n_bits, self.s_bits, self.k_bits,
                             self.pix_col_bits + self.pix_row_bits)

        self.event_in = data.StructLayout({
            "kind": InputKind,
            "x": unsigned(self.x_bits),
            "y": unsigned(self.y_bits),
            "p": unsigned(1),
            "t": unsigned(self.t_bits),
        })
        close_common = {
            "window": unsigned(self.status_bits),
            "events_in": unsigned(self.status_bits),
            "invalid": unsigned(self.status_bits),
            "overflow": unsigned(self.status_bits),
        }
        #: Per-window erosion ranks (``config.per_window_rank``): the rank travels from the
        #: coefficient set through the CLOSE record and the window record to the morphology.
        rank = {"erode_rank": unsigned(4)} if config.per_window_rank else {}
        #: Per-window time tests (``config.per_window_test``): ``two_sided``, ``floor`` and the
        #: view clip's margins travel the same way to the MeanUnit, which resolves them into
        #: the values the Scanner compares with (``k_lo_fx``, ``small_hi``, ``small_lo``).
        cw, ch = config.clip_bits
        clip_shape = {"two_sided": unsigned(1), "floor": unsigned(1), "clip_left": unsigned(cw),
                      "clip_right": unsigned(cw), "clip_top": unsigned(ch),
                      "clip_bottom": unsigned(ch),
                      #: the edge reference: d0 and dd in EDGE_FIELD_BITS signed (check_coeffs)
                      **{n: unsigned(1) if n == "edge_ref" else signed(EDGE_FIELD_BITS)
                         for n in EDGE_NAMES}}
        #: The per-window test's fields that travel inside the records (the CLOSE item, the
        #: window record): ``config.test_names`` without the edge reference's, which travel
        #: beside them (``edge``).
        self.record_test_names = tuple(n for n in config.test_names if n not in EDGE_NAMES)
        test = {n: clip_shape[n] for n in self.record_test_names}
        edge = {n: clip_shape[n] for n in config.test_names if n in EDGE_NAMES}
        #: The edge reference's fields of one window (``config.edge_ref``; else None): the
        #: switch and the four borders' ``d0``, ``dd``. The pipeline forks them from the
        #: coefficient set into its edge FIFO and joins them to the record at the Scanner.
        self.edge = data.StructLayout(edge) if edge else None
        #: ``c * K(c)`` of pixels of ``c = 1..FLOOR_COUNTS`` events (at most ``4 K``).
        self.small_prod = data.ArrayLayout(signed(self.k_bits + 2), FLOOR_COUNTS)
        #: the edge reference's thresholds ``thr_c`` of ``c = 1..FLOOR_COUNTS`` (the MeanUnit's
        #: choice; counts above use ``thr_fx``)
        edge_thr = ({"edge_thr": data.ArrayLayout(signed(self.thr_bits), FLOOR_COUNTS)}
                    if config.edge_ref else {})
        scan_test = ({"k_lo_fx": signed(self.k_bits), "small_hi": self.small_prod,
                      "small_lo": self.small_prod, **edge_thr} if config.per_window_test
                     else {})
        self.clock_item = data.StructLayout({
            "kind": ItemKind,
            "data": data.UnionLayout({
                "event": data.StructLayout({
                    "x": unsigned(self.x_bits),
                    "y": unsigned(self.y_bits),
                    "dt": unsigned(self.dt_bits),
                    "tau": unsigned(self.tau_bits),
                }),
                "close": data.StructLayout(close_common),
            }),
        })
        self.warp_item = data.StructLayout({
            "kind": ItemKind,
            "data": data.UnionLayout({
                "event": data.StructLayout({
                    "addr": unsigned(self.addr_bits),
                    "tau": unsigned(self.tau_bits),
                }),
                "close": data.StructLayout({
                    **close_common,
                    "out_of_frame": unsigned(self.status_bits),
                    "thr_fx": signed(self.thr_bits),
                    **rank,
                    **test,
                }),
            }),
        })
        #: A window's length and tau's multiplier for it (configurations with per-window
        #: lengths only): the WindowClock's part of the coefficient set.
        self.window_len = data.StructLayout({
            "window_us": unsigned(max(1, config.window_us.bit_length())),
            "time_mult": unsigned(config.mult_bits),
        })
        warp_coeffs = {
            **{n: signed(self.coeff_bits[n]) for n in COEFF_NAMES},
            "thr_fx": signed(self.thr_bits),
            **({"len": self.window_len} if config.variable_windows else {}),
            **rank,
            **test,
        }
        #: The WarpUnit's part of a coefficient set: ``coeffs`` without the edge reference's
        #: fields (``coeffs`` itself without the edge reference). ``coeffs`` places those
        #: last, so this is its low ``Shape.cast(warp_coeffs).width`` bits.
        self.warp_coeffs = data.StructLayout(warp_coeffs)
        #: One window's coefficient set as the host sends it (the board link's set): the
        #: WarpUnit's part, then the edge reference's fields.
        self.coeffs = (data.StructLayout({**warp_coeffs, **edge}) if edge
                       else self.warp_coeffs)
        self.window_info = data.StructLayout({
            "window": unsigned(self.status_bits),
            "events_in": unsigned(self.status_bits),
            "out_of_frame": unsigned(self.status_bits),
            "saturated": unsigned(self.status_bits),
            "overflow": unsigned(self.status_bits),
            "stalls": unsigned(self.status_bits),
            "thr_fx": signed(self.thr_bits),
            **rank,
            **test,
            "n": unsigned(self.n_bits),
            "s": unsigned(self.s_bits),
            "stored": unsigned(self.n_bits),
            "mean_fx": unsigned(self.mean_bits),
            "k_fx": signed(self.k_bits),
            **scan_test,
            "bank": unsigned(1),
            "empty": unsigned(1),
        })
        #: The window record as the Scanner reads it (``i_info``) and passes it on
        #: (``o_info``): with the edge reference ``window_info`` and, after it, the window's
        #: ``edge`` fields from the pipeline's edge FIFO; elsewhere ``window_info`` itself.
        self.scan_info = (data.StructLayout({**{n: f.shape for n, f in self.window_info},
                                             **edge}) if edge else self.window_info)
        #: The window record as the MaskOutput reads it (from the Scanner, through the status
        #: FIFO): without the per-window time test's fields, which the Scanner has used. (On a
        #: configuration without that test, ``window_info`` itself.)
        self.status_info = data.StructLayout({
            n: f.shape for n, f in self.window_info
            if n not in test and n not in scan_test})
        self.pixel = data.StructLayout({
            "col": unsigned(self.pix_col_bits),
            "row": unsigned(self.pix_row_bits),
        })
        self.mask_word = data.StructLayout({
            "kind": MaskWordKind,
            "data": unsigned(self.word_bits),
        })
        # One accumulator cell: count in the low bits, tsum above.
        self.cell = data.StructLayout({
            "count": unsigned(self.count_bits),
            "tsum": unsigned(self.tsum_bits),
        })

    @property
    def cell_bits(self) -> int:
        return self.count_bits + self.tsum_bits


@lru_cache(maxsize=64)
def layouts(config: PipelineConfig, t_bits: int = 32) -> Layouts:
    """The (cached) :class:`Layouts` of ``config``."""
    return Layouts(config, t_bits)
