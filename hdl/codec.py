"""Host-side encoding of the EventPipeline's input and decoding of its output words.

Pure Python/NumPy on integers (the ports' raw bits), so that the same functions serve the
amaranth.sim testbenches, cocotb testbenches on the exported Verilog and a host driver:

* :func:`event_words`: an EVENT_DTYPE array (plus an optional closing tick) as ``event_in``
  payload integers.
* :func:`coeff_word`: one :class:`WindowCoeffs` as a ``coeffs`` payload integer.
* :func:`decode_mask_words`: ``mask_word`` payload integers into :class:`DecodedWindow` s.
* :func:`expected_windows`: the golden model's windows in the same decoded form, which is
  what a testbench compares (``overflow`` and ``stalls`` are hardware-only and left out).

Bit positions come from the ``Layouts`` of the configuration (``StructLayout`` offsets), never
from hand-written offsets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.model import GoldenPipeline, MaskOutput

from .layouts import STATUS_WORDS, InputKind, MaskWordKind, layouts

__all__ = ["event_words", "tick_word", "coeff_word", "DecodedWindow", "decode_mask_words",
           "expected_windows"]


def _pack(layout, values: dict) -> int:
    """Raw bits of a flat struct given integer field values (two's complement for signed)."""
    out = 0
    for name, v in values.items():
        f = layout[name]
        width = f.width
        out |= (int(v) & ((1 << width) - 1)) << f.offset
    return out


def _field(layout, raw: int, name: str) -> int:
    f = layout[name]
    v = (raw >> f.offset) & ((1 << f.width) - 1)
    shape = f.shape
    signed = getattr(shape, "signed", False)
    if signed and v >> (f.width - 1):
        v -= 1 << f.width
    return v


def tick_word(config: PipelineConfig, t_us: int, t_bits: int = 32) -> int:
    """A time-only ``TICK`` item at ``t_us`` (modulo ``2**t_bits``)."""
    lay = layouts(config, t_bits)
    return _pack(lay.event_in, {"kind": InputKind.TICK.value, "x": 0, "y": 0, "p": 0,
                                "t": int(t_us) % (1 << t_bits)})


def event_words(config: PipelineConfig, events: np.ndarray, t_bits: int = 32) -> list[int]:
    """``event_in`` payloads of ``events`` (EVENT_DTYPE, in stream order)."""
    lay = layouts(config, t_bits)
    ev = lay.event_in
    t = (events["t"].astype(np.int64) % (1 << t_bits)).astype(np.uint64)
    raw = ((events["x"].astype(np.uint64) << np.uint64(ev["x"].offset))
           | (events["y"].astype(np.uint64) << np.uint64(ev["y"].offset))
           | ((events["p"].astype(np.uint64) & np.uint64(1)) << np.uint64(ev["p"].offset))
           | (t << np.uint64(ev["t"].offset))
           | np.uint64(InputKind.EVENT.value << ev["kind"].offset))
    return [int(v) for v in raw]


def coeff_word(config: PipelineConfig, coeffs: WindowCoeffs, t_bits: int = 32) -> int:
    """``coeffs`` payload of one window's set (validated against the formats first)."""
    config.check_coeffs(coeffs)
    lay = layouts(config, t_bits)
    fields = {**{n: getattr(coeffs, n) for n in COEFF_NAMES}, "thr_fx": coeffs.thr_fx}
    if config.per_window_rank:
        fields["erode_rank"] = config.rank_of(coeffs)
    fields.update({n: getattr(coeffs, n) for n in config.test_names})
    if config.variable_windows:
        w = config.window_of(coeffs)
        fields["len"] = (w | config.time_mult_of(w) << lay.window_len["time_mult"].offset)
    return _pack(lay.coeffs, fields)


@dataclass
class DecodedWindow:
    """One window as the host sees it: ``index``, ``pixels`` (n, 2) int64 ``(row, col)`` in
    raster order, ``status`` (golden ``WindowStatus`` field name -> value; hardware-only
    counters under ``overflow`` and ``stalls``)."""

    index: int
    pixels: np.ndarray
    status: dict = field(default_factory=dict)


def decode_mask_words(config: PipelineConfig, words, t_bits: int = 32) -> list[DecodedWindow]:
    """Split ``mask_word`` payload integers into windows; ValueError on a malformed sequence
    (naming the word index)."""
    lay = layouts(config, t_bits)
    mw, px = lay.mask_word, lay.pixel
    kinds = [MaskWordKind(_field(mw, int(w), "kind")) for w in words]
    datas = [_field(mw, int(w), "data") for w in words]
    names = {kind: (name or kind.name.lower()) for kind, name in STATUS_WORDS}
    out: list[DecodedWindow] = []
    cur = None
    pixels: list[tuple[int, int]] = []
    for n, (kind, d) in enumerate(zip(kinds, datas)):
        if kind == MaskWordKind.HEADER:
            if cur is not None:
                raise ValueError(f"mask word {n}: HEADER inside window {cur.index}")
            cur = DecodedWindow(d, np.zeros((0, 2), np.int64))
            pixels = []
        elif cur is None:
            raise ValueError(f"mask word {n}: {kind.name} outside a window")
        elif kind == MaskWordKind.PIXEL:
            if cur.status:
                raise ValueError(f"mask word {n}: PIXEL after the status record")
            pixels.append((_field(px, d, "row"), _field(px, d, "col")))
        else:
            if kind == MaskWordKind.K_FX and d >> (lay.word_bits - 1):
                d -= 1 << lay.word_bits
            cur.status[names[kind]] = d
            if kind == MaskWordKind.MASK_PIXELS:
                cur.pixels = np.array(pixels, np.int64).reshape(-1, 2)
                out.append(cur)
                cur = None
    if cur is not None:
        raise ValueError(f"mask words end inside window {cur.index}")
    return out


def expected_windows(config: PipelineConfig, events: np.ndarray, coeffs) -> list[DecodedWindow]:
    """The golden model's windows (``GoldenPipeline.run``) in :class:`DecodedWindow` form."""
    out = []
    for g in GoldenPipeline(config).run(events, coeffs):
        s = g.status
        status = {name: getattr(s, name) for _, name in STATUS_WORDS if name is not None}
        out.append(DecodedWindow(int(g.index), MaskOutput.set_pixels(g.mask), status))
    return out
