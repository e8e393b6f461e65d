"""Prophesee RAW files: the ``%`` header and vectorised EVT 2.0 / EVT 3.0 decoders.

The decoders are plain functions on word arrays with explicit state, so that a chunked file
reader, a hand-built word stream in a test and the RTL ``Evt3Decoder`` all run the very same
specification::

    state = Evt3State()                     # reset state: nothing seen yet
    for words in word_chunks:               # np.uint16 arrays, any split of the stream
        events, state, counters = decode_evt3(words, state)

The concatenated events do not depend on where the stream is split (chunk boundaries may fall
inside vectors, between TIME_HIGH and TIME_LOW, anywhere). ``counters`` describe that call only;
add them up with ``+``.

EVT 3.0 (16-bit little-endian words, type in bits [15:12]) as this module decodes it:

* Nothing is decoded before the first EVT_TIME_HIGH (those words are counted ``before_start``).
* EVT_TIME_HIGH (0x8) sets bits 23..12 of the time base, EVT_TIME_LOW (0x6) bits 11..0, each
  as is and leaving the other half unchanged (a register, as in Prophesee's specification). So
  the time steps back where a TIME_LOW is smaller than the previous one within one TIME_HIGH:
  that is kept, not hidden. The low half is 0 until the first TIME_LOW.
* The 24-bit time wraps every 2**24 us = 16.777216 s: a TIME_HIGH that is smaller than the
  previous one by 2048 or more (half the 12-bit range, 8.4 s) counts one wrap, and
  ``t = wraps * 2**24 + high * 2**12 + low``, so t keeps rising across the file. A smaller step
  back of TIME_HIGH is kept as is (no wrap).
* EVT_ADDR_Y (0x0) sets the row y = bits [10:0] (bit 11, the master/slave system type, is
  ignored). EVT_ADDR_X (0x2) emits one event at x = bits [10:0], polarity bit 11, the current
  row and time. VECT_BASE_X (0x3) sets the vector base x = bits [10:0] and the vector polarity
  (bit 11). VECT_12 (0x4) emits an event at base + i for every set bit i of bits [11:0], then
  base += 12; VECT_8 (0x5) likewise with bits [7:0] and base += 8. Events of one vector come
  in increasing x. x = base + i modulo 2**16 (the event's x field; the base register is 16
  bits wide too): only a malformed stream gets past 2047.
* An ADDR_X or vector seen before any ADDR_Y since the start (or a vector before any
  VECT_BASE_X) has no defined row or base: its events are dropped and counted ``orphan_events``
  (a recording cut at an arbitrary word starts like that).
* EXT_TRIGGER (0xA), OTHERS (0xE), CONTINUED_4 (0x7), CONTINUED_12 (0xF) and the types the
  specification does not define (0x1, 0x9, 0xB, 0xC, 0xD; e.g. the 0x9999 padding of Lucid
  cameras) are skipped and counted.

EVT 2.0 (32-bit little-endian words, type in bits [31:28]): CD_OFF (0x0) / CD_ON (0x1) carry
ts[5:0] in bits [27:22], x in [21:11], y in [10:0]; EVT_TIME_HIGH (0x8) holds ts[33:6] in bits
[27:0]. Decoding starts at the first TIME_HIGH; a TIME_HIGH smaller than the previous one by
2**27 or more counts a wrap of the 34-bit time (every 4.77 h); EXT_TRIGGER (0xA), OTHERS (0xE),
CONTINUED (0xF) and undefined types are skipped and counted.

Origins: each event's ``origin`` is the byte offset in the file of the word that produced it
(the vector word for vector events).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording

__all__ = [
    "RawHeader", "read_raw_header", "RawRecording",
    "Evt2State", "Evt3State", "DecodeCounters",
    "decode_evt2", "decode_evt3", "decode_evt2_indexed", "decode_evt3_indexed",
    "EVT2_TYPES", "EVT3_TYPES",
]

EVT2_TYPES = {0x0: "CD_OFF", 0x1: "CD_ON", 0x8: "EVT_TIME_HIGH", 0xA: "EXT_TRIGGER",
              0xE: "OTHERS", 0xF: "CONTINUED"}
EVT3_TYPES = {0x0: "EVT_ADDR_Y", 0x2: "EVT_ADDR_X", 0x3: "VECT_BASE_X", 0x4: "VECT_12",
              0x5: "VECT_8", 0x6: "EVT_TIME_LOW", 0x7: "CONTINUED_4", 0x8: "EVT_TIME_HIGH",
              0xA: "EXT_TRIGGER", 0xE: "OTHERS", 0xF: "CONTINUED_12"}

_MASK_BITS = ((np.arange(4096)[:, None] >> np.arange(12)) & 1).astype(bool)  # mask -> bits
_POPCOUNT = _MASK_BITS.sum(axis=1)
_EVT2_UNDEFINED = np.array(sorted(set(range(16)) - set(EVT2_TYPES)))
_EVT3_DEFINED = np.zeros(16, dtype=bool)
_EVT3_DEFINED[list(EVT3_TYPES)] = True
_EVT3_UNDEFINED = np.flatnonzero(~_EVT3_DEFINED)


# --------------------------------------------------------------------------------------------
# state and counters


@dataclass(frozen=True)
class Evt2State:
    """Decoder state between chunks. ``started``: a TIME_HIGH has been seen; ``time_high``:
    its 28-bit value; ``wraps``: 34-bit time wraps counted so far."""

    started: bool = False
    time_high: int = 0
    wraps: int = 0


@dataclass(frozen=True)
class Evt3State:
    """Decoder state between chunks (the registers of the specification).

    ``started``: a TIME_HIGH has been seen. ``time_high`` / ``time_low``: the 12-bit halves of
    the 24-bit time base; ``wraps``: 24-bit wraps counted. ``y``, ``y_valid``: the current row
    and whether an ADDR_Y has been seen since the start. ``base_x``, ``pol``, ``base_valid``:
    the vector base (already advanced past the last vector), its polarity and whether a
    VECT_BASE_X has been seen."""

    started: bool = False
    time_high: int = 0
    time_low: int = 0
    wraps: int = 0
    y: int = 0
    y_valid: bool = False
    base_x: int = 0
    pol: int = 0
    base_valid: bool = False


@dataclass
class DecodeCounters:
    """What a decoder call saw. ``words_by_type[k]``: words of type k (all words, also those
    before the start); ``before_start``: words before the first TIME_HIGH; ``skipped``: words
    after the start that neither emit events nor change state (EXT_TRIGGER, OTHERS,
    CONTINUED*, undefined types); ``triggers``: EXT_TRIGGER words after the start;
    ``unknown``: undefined-type words after the start (padding); ``single_events``: events of
    CD words (EVT 2.0) or ADDR_X words (EVT 3.0); ``vector_events``: events from VECT_12 /
    VECT_8; ``orphan_events``: EVT 3.0 events dropped for want of a row or base;
    ``time_wraps``: wraps of the time counter; ``trailing_bytes``: bytes at the end of a file
    too few for a whole word (set by the file reader)."""

    words_by_type: np.ndarray = field(default_factory=lambda: np.zeros(16, np.int64))
    before_start: int = 0
    skipped: int = 0
    triggers: int = 0
    unknown: int = 0
    single_events: int = 0
    vector_events: int = 0
    orphan_events: int = 0
    time_wraps: int = 0
    trailing_bytes: int = 0

    @property
    def words(self) -> int:
        return int(self.words_by_type.sum())

    @property
    def events(self) -> int:
        return self.single_events + self.vector_events

    def __add__(self, other: "DecodeCounters") -> "DecodeCounters":
        out = DecodeCounters()
        for f in fields(self):
            setattr(out, f.name, getattr(self, f.name) + getattr(other, f.name))
        return out

    def as_dict(self, names: dict[int, str] | None = None) -> dict:
        """Plain dict; ``words_by_type`` keyed by type name (``0x9`` style for undefined)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "words_by_type"}
        names = names or {}
        out["words_by_type"] = {names.get(k, f"0x{k:X}"): int(v)
                                for k, v in enumerate(self.words_by_type) if v}
        return out


# --------------------------------------------------------------------------------------------
# shared helpers


def _rank(is_set: np.ndarray, query: np.ndarray) -> np.ndarray:
    """How many ``is_set`` words come before each ``query`` position (the query words are
    never set words themselves): the index into :func:`_table` of the register's value."""
    return np.cumsum(is_set, dtype=np.int32)[query]


def _table(values: np.ndarray, carried) -> np.ndarray:
    """``[carried, *values]``: a register's value after 0, 1, 2, ... writes."""
    table = np.empty(values.shape[0] + 1, dtype=np.result_type(values.dtype, type(carried)))
    table[0] = carried
    table[1:] = values
    return table


def _events(t, x, y, p) -> np.ndarray:
    ev = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    ev["t"] = t
    ev["x"] = x
    ev["y"] = y
    ev["p"] = p
    return ev


def _wraps(vals: np.ndarray, prev: int, half: int) -> np.ndarray:
    """Cumulative wrap count at each of ``vals`` (time-high values in order), a wrap being a
    step down by ``half`` or more from the previous value (``prev`` before the first)."""
    before = np.empty_like(vals)
    if vals.shape[0]:
        before[0] = prev
        before[1:] = vals[:-1]
    return np.cumsum((before - vals) >= half, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# EVT 2.0


def decode_evt2_indexed(words: np.ndarray, state: Evt2State | None = None):
    """Decode EVT 2.0 words; returns ``(events, word_index, state, counters)`` where
    ``word_index[i]`` is the index in ``words`` of event i's word."""
    state = state or Evt2State()
    w = np.ascontiguousarray(words, dtype=np.uint32)
    cnt = DecodeCounters()
    typ = typ_all = (w >> 28).astype(np.uint8)
    cnt.words_by_type = np.bincount(typ, minlength=16).astype(np.int64)
    start = 0
    if not state.started:
        th = np.flatnonzero(typ == 0x8)
        if th.shape[0] == 0:
            cnt.before_start = int(w.shape[0])
            return _events(*(np.zeros(0, np.int64),) * 4), np.zeros(0, np.int64), state, cnt
        start = int(th[0])
        cnt.before_start = start
        state = Evt2State(True, int(w[start] & 0x0FFFFFFF), state.wraps)
        w, typ = w[start:], typ[start:]
    th_pos = np.flatnonzero(typ == 0x8)
    cd = np.flatnonzero(typ <= 0x1)
    th_vals = (w[th_pos] & 0x0FFFFFFF).astype(np.int64)
    wraps = state.wraps + _wraps(th_vals, state.time_high, 1 << 27)
    high = _table((wraps << 28) + th_vals, (state.wraps << 28) + state.time_high)
    high = high[_rank(typ == 0x8, cd)]
    cw = w[cd]
    t = (high << 6) + ((cw >> 22) & 0x3F)
    ev = _events(t, (cw >> 11) & 0x7FF, cw & 0x7FF, typ[cd])
    after = cnt.words_by_type - np.bincount(typ_all[:start], minlength=16)
    cnt.single_events = int(cd.shape[0])
    cnt.triggers = int(after[0xA])
    cnt.unknown = int(after[_EVT2_UNDEFINED].sum())
    cnt.skipped = int(w.shape[0] - cd.shape[0] - th_pos.shape[0])
    if th_vals.shape[0]:
        cnt.time_wraps = int(wraps[-1] - state.wraps)
        state = Evt2State(True, int(th_vals[-1]), int(wraps[-1]))
    return ev, cd + start, state, cnt


def decode_evt2(words: np.ndarray, state: Evt2State | None = None):
    """Decode EVT 2.0 words (np.uint32, little-endian values) from ``state`` (default: reset);
    returns ``(events, state, counters)``: EVENT_DTYPE events in word order, the state after
    the last word, and this call's :class:`DecodeCounters`. See the module docstring."""
    ev, _, state, cnt = decode_evt2_indexed(words, state)
    return ev, state, cnt


# --------------------------------------------------------------------------------------------
# EVT 3.0


def decode_evt3_indexed(words: np.ndarray, state: Evt3State | None = None):
    """Decode EVT 3.0 words; returns ``(events, word_index, state, counters)`` where
    ``word_index[i]`` is the index in ``words`` of the word that emitted event i."""
    state = state or Evt3State()
    w = np.ascontiguousarray(words, dtype=np.uint16)
    cnt = DecodeCounters()
    typ = typ_all = (w >> 12).astype(np.uint8)
    cnt.words_by_type = np.bincount(typ, minlength=16).astype(np.int64)
    start = 0
    if not state.started:
        th = np.flatnonzero(typ == 0x8)
        if th.shape[0] == 0:
            cnt.before_start = int(w.shape[0])
            return _events(*(np.zeros(0, np.int64),) * 4), np.zeros(0, np.int64), state, cnt
        start = int(th[0])
        cnt.before_start = start
        state = replace(state, started=True, time_high=int(w[start] & 0xFFF))
        w, typ = w[start:], typ[start:]
    n = int(w.shape[0])

    # the emitting words (ADDR_X, VECT_12, VECT_8) and, for each, how many words of every
    # state-setting type precede it: the registers' values there
    is_th, is_tl, is_y, is_bx = typ == 0x8, typ == 0x6, typ == 0x0, typ == 0x3
    em = np.flatnonzero((typ == 0x2) | (typ == 0x4) | (typ == 0x5))
    we = w[em].astype(np.int64)
    te = typ[em]
    r_th, r_tl, r_y, r_bx = (_rank(m, em) for m in (is_th, is_tl, is_y, is_bx))

    # time base: TIME_HIGH (with wraps) and TIME_LOW, each a register of its own
    th_vals = (w[is_th] & 0xFFF).astype(np.int64)
    wraps = state.wraps + _wraps(th_vals, state.time_high, 2048)
    high = _table((wraps << 12) + th_vals, (state.wraps << 12) + state.time_high)[r_th]
    tl_vals = (w[is_tl] & 0xFFF).astype(np.int64)
    t_em = (high << 12) + _table(tl_vals, state.time_low)[r_tl]

    # row
    y_vals = (w[is_y] & 0x7FF).astype(np.int64)
    y_em = _table(y_vals, state.y)[r_y]
    y_ok = (r_y > 0) | state.y_valid

    # vector base: set by VECT_BASE_X, advanced by 12 / 8 after each VECT_12 / VECT_8
    incr = np.where(te == 0x4, 12, np.where(te == 0x5, 8, 0))
    csz = np.zeros(em.shape[0] + 1, dtype=np.int64)
    np.cumsum(incr, out=csz[1:])                   # csz[k]: increments of the first k
    done = csz[:-1]                                # increments before each emitting word
    total = int(csz[-1])
    bx_pos = np.flatnonzero(is_bx)
    done_at_bx = csz[np.searchsorted(em, bx_pos)]  # increments before each VECT_BASE_X
    bx_w = w[bx_pos].astype(np.int64)
    bx_x = bx_w & 0x7FF
    base = _table(bx_x, state.base_x)[r_bx] + done - _table(done_at_bx, 0)[r_bx]
    pol = _table((bx_w >> 11) & 1, state.pol)[r_bx]
    base_ok = (r_bx > 0) | state.base_valid

    # expand: ADDR_X is a one-bit mask at its own x, vectors a mask from the base
    ax = te == 0x2
    mask = np.where(ax, 1, np.where(te == 0x4, we & 0xFFF, we & 0xFF))
    x0 = np.where(ax, we & 0x7FF, base)
    pe = np.where(ax, (we >> 11) & 1, pol)
    ok = y_ok & (ax | base_ok)
    cnt.orphan_events = int(_POPCOUNT[mask[~ok]].sum())
    mask[~ok] = 0
    flat = np.flatnonzero(_MASK_BITS[mask])        # row-major: word order, then bit order
    row = flat // 12
    col = flat - row * 12
    ev = _events(t_em[row], (x0[row] + col) & 0xFFFF, y_em[row], pe[row])
    cnt.single_events = int(np.count_nonzero(ax[row]))
    cnt.vector_events = int(row.shape[0] - cnt.single_events)

    after = cnt.words_by_type - np.bincount(typ_all[:start], minlength=16)
    cnt.triggers = int(after[0xA])
    cnt.unknown = int(after[_EVT3_UNDEFINED].sum())
    cnt.skipped = n - int(after[[0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8]].sum())

    new = {}
    if th_vals.shape[0]:
        cnt.time_wraps = int(wraps[-1] - state.wraps)
        new.update(time_high=int(th_vals[-1]), wraps=int(wraps[-1]))
    if tl_vals.shape[0]:
        new.update(time_low=int(tl_vals[-1]))
    if y_vals.shape[0]:
        new.update(y=int(y_vals[-1]), y_valid=True)
    if bx_pos.shape[0]:
        new.update(base_x=(int(bx_x[-1]) + total - int(done_at_bx[-1])) & 0xFFFF,
                   pol=int((bx_w[-1] >> 11) & 1), base_valid=True)
    else:
        new.update(base_x=(state.base_x + total) & 0xFFFF)
    return ev, em[row] + start, replace(state, **new), cnt


def decode_evt3(words: np.ndarray, state: Evt3State | None = None):
    """Decode EVT 3.0 words (np.uint16, little-endian values) from ``state`` (default: reset);
    returns ``(events, state, counters)``: EVENT_DTYPE events in stream order (a vector's
    events by increasing x), the state after the last word and this call's
    :class:`DecodeCounters`. See the module docstring for the exact rules."""
    ev, _, state, cnt = decode_evt3_indexed(words, state)
    return ev, state, cnt


# --------------------------------------------------------------------------------------------
# RAW files


@dataclass(frozen=True)
class RawHeader:
    """The ``%`` header of a RAW file: ``format`` ("evt2", "evt3", another name for formats
    this module does not decode, or None when the header names none), ``width`` / ``height``
    (None when absent), ``data_offset`` (byte where the words start), ``lines`` (header text
    without the leading ``%``), ``t0_us``: the ``% t0 N`` line that faery writes when it moves
    a recording's time origin to 0 (its original first timestamp; None when absent). The
    readers keep the file's own timestamps, as the hardware sees them in the words."""

    format: str | None
    width: int | None
    height: int | None
    data_offset: int
    lines: tuple[str, ...]
    t0_us: int | None = None


_PRINTABLE = frozenset(range(0x20, 0x7F)) | {0x09, 0x0D}


_FORMAT_NAMES = {"2.0": "evt2", "evt2": "evt2", "evt2.0": "evt2", "3.0": "evt3", "evt3": "evt3",
                 "evt3.0": "evt3", "2.1": "evt2.1", "evt21": "evt2.1", "evt2.1": "evt2.1"}


def _format_name(value: str, key: str) -> str:
    """"evt2" / "evt3" / "evt2.1" for the spellings of those, else the header's own words."""
    v = value.strip().lower().replace(" ", "")
    return _FORMAT_NAMES.get(v, f"{key} {value.strip()}" if key == "evt" else value.strip())


def read_raw_header(path: str | Path) -> RawHeader:
    """Read the header: the lines at the start of the file that begin with ``%`` (a line ends
    at ``\\n``; a ``%`` line holding a byte that is not printable ASCII is taken as data, and
    ``% end`` ends the header). Format from ``% evt 2.0`` / ``% evt 3.0`` or ``% format
    EVT3;...``; geometry from ``% geometry WxH`` or ``width=`` / ``height=`` in ``% format``.
    A file that does not start with ``%`` has an empty header (data_offset 0)."""
    fmt = width = height = t0 = None
    lines = []
    offset = 0
    with open(path, "rb") as f:
        while True:
            line = f.readline(1 << 16)
            if not line.startswith(b"%") or not line.endswith(b"\n"):
                break
            if not set(line[:-1]) <= _PRINTABLE:
                break
            offset += len(line)
            text = line[1:].decode("ascii").strip()
            lines.append(text)
            key, _, value = text.partition(" ")
            key = key.lower()
            if key == "end":
                break
            if key == "evt":
                fmt = _format_name(value, "evt")
            elif key == "format":
                name, *opts = value.split(";")
                fmt = _format_name(name, "format")
                for opt in opts:
                    k, _, v = opt.partition("=")
                    if k.strip().lower() == "width" and v.strip().isdigit():
                        width = int(v)
                    elif k.strip().lower() == "height" and v.strip().isdigit():
                        height = int(v)
            elif key == "geometry":
                m = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", value)
                if m:
                    width, height = int(m.group(1)), int(m.group(2))
            elif key == "t0" and value.strip().isdigit():
                t0 = int(value)
    return RawHeader(fmt, width, height, offset, tuple(lines), t0)


class RawRecording(Recording):
    """A Prophesee RAW file, EVT 2.0 or 3.0, streamed ``block_bytes`` at a time.

    ``fmt`` ("evt2" / "evt3") overrides the header's format; a file without a header needs it.
    Frame size from the header (None where it has none). After a full pass of ``chunks()``,
    ``counters`` holds the decoder's :class:`DecodeCounters` for the whole file and
    ``bytes_read`` the bytes read so far. :meth:`words` gives the undecoded words."""

    origin_kind = "byte"
    block_bytes = 1 << 22

    def __init__(self, path: str | Path, fmt: str | None = None):
        super().__init__(path)
        self.header = read_raw_header(self.path)
        name = fmt or self.header.format
        if name is None:
            raise InputError(f"{self.path}: RAW header names no event format "
                             f"('% evt 2.0', '% evt 3.0' or '% format EVT3'); give the format")
        if name not in ("evt2", "evt3"):
            raise InputError(f"{self.path}: RAW format {name!r} is not supported "
                             f"(evt2, evt3)")
        self.format = name
        self.width, self.height = self.header.width, self.header.height
        self.word = np.dtype("<u4") if name == "evt2" else np.dtype("<u2")
        self.counters = DecodeCounters()
        self.bytes_read = 0

    def words(self) -> Iterator[np.ndarray]:
        """The file's data words as they are, in file order: read-only arrays of
        ``block_bytes`` / word size words (the last one shorter; uint16 little-endian values
        for EVT 3.0, uint32 for EVT 2.0), from ``header.data_offset`` on. Bytes at the end too
        few for a whole word are not given (:meth:`chunks` counts them)."""
        size = self.word.itemsize
        block_words = max(1, self.block_bytes // size)
        with open(self.path, "rb") as f:
            f.seek(self.header.data_offset)
            while True:
                buf = f.read(block_words * size)
                if len(buf) < size:
                    break
                yield np.frombuffer(buf, dtype=self.word, count=len(buf) // size)

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, not {chunk_events!r}")
        decode = decode_evt2_indexed if self.format == "evt2" else decode_evt3_indexed
        state = Evt2State() if self.format == "evt2" else Evt3State()
        size = self.word.itemsize
        block_words = max(1, self.block_bytes // size)
        self.counters = DecodeCounters()
        self.bytes_read = self.header.data_offset
        with open(self.path, "rb") as f:
            f.seek(self.header.data_offset)
            offset = self.header.data_offset
            while True:
                buf = f.read(block_words * size)
                if not buf:
                    break
                self.bytes_read += len(buf)
                whole = len(buf) - len(buf) % size
                self.counters.trailing_bytes += len(buf) - whole
                words = np.frombuffer(buf, dtype=self.word, count=whole // size)
                ev, wi, state, cnt = decode(words, state)
                self.counters = self.counters + cnt
                origin = offset + wi * size
                offset += whole
                for i in range(0, ev.shape[0], chunk_events):
                    yield EventChunk(ev[i:i + chunk_events], origin[i:i + chunk_events])
