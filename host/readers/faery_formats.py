"""Prophesee DAT, Prophesee RAW EVT 2.1 and Event Stream (``.es``) recordings.

Event Stream is decoded by faery's own decoder (``faery.es.Decoder``, faery 0.7.1), packet by
packet, re-chunked to ``chunk_events``. DAT and EVT 2.1 are decoded here, vectorised, in the
manner of :mod:`evcollide.host.readers.evt` (bounded blocks of ``block_bytes``, byte-offset
origins): faery 0.7.1 has no EVT 2.1 decoder (``faery.evt.Decoder`` and ``faery.evt.Encoder``
stop on Rust's ``todo!()``: a ``PanicException``, a BaseException, for any EVT 2.1 file), and
its DAT decoder alters data (below). faery stays the oracle of the DAT tests: on the files its
encoder writes (time stamps monotonic, coordinates in the frame) both decoders give the same
events.

Formats and what faery does with them (all checked on files written with faery's encoders or by
hand, pinned in ``tests/test_readers_faery.py``):

* **DAT** (Prophesee's older SDK, the Gen1 / 1 Mpx automotive datasets): ``%`` header lines
  (``% Data file containing CD events``, ``% Version 2``, ``% Width 640``, ``% Height 480``;
  the datasets' toolbox writes ``Event2D``), then two bytes, event type (0x00 2D, 0x0C CD,
  0x0E external triggers) and event size (8), then 8-byte little-endian records, read
  ``block_bytes`` (4 MiB) at a time: bits [31:0] the time stamp (us), bits [63:32] the data
  word with x / y / polarity: DAT 2 x [13:0], y [27:14], polarity bit 28 (record bits [45:32],
  [59:46], 60); DAT 1 x [8:0], y [16:9], polarity bit 17 (record bits [40:32], [48:41], 49).
  The layout follows ``% Version`` (1, or 2 / 2.0; none: DAT 2, as faery's reader does).
  Accepted types: 2D and CD (faery's high-level ``events_stream_from_file`` refuses 2D, the
  datasets' type); triggers are refused. Polarity is that one bit, as Prophesee's toolbox reads
  it; the other bits of the 4-bit field [31:28] (DAT 1: [20:17]) that faery gives as
  ``payload`` are not part of the event (faery's high-level reader clips the field to 0/1).
  Time: the 32-bit stamps are unwrapped: a step back of more than 2**31 us from the previous
  record is a wrap (t keeps rising by 2**32: past 2**32 us = 71.6 min), a smaller step back is
  kept as stored (stamps 100, 200, 150 come out 100, 200, 150), for the windowing layer to sort
  or report. ``% T0 N`` (the first time stamp, which faery's encoder subtracts when it writes,
  ``zero_t0=True``) is not applied: events keep the file's own clock, the header value is in
  ``t0_us`` (the last ``% T0`` line, as faery; None without one), as ``RawHeader.t0_us`` for
  RAW files. Frame size: ``% Width`` and ``% Height``, or ``% geometry WxH`` (each number a
  u16; the last line wins; both sizes needed), as faery reads them; without them ``width`` /
  ``height`` are None and nothing is checked. A record outside the frame is an InputError
  naming its byte, raised after the events before it have been yielded. Throughput: about
  90 M events/s through ``chunks()`` (a 4 M-event file, best of 3), twice the faery-based path
  this replaced (44 M events/s).
  Why not ``faery.dat.Decoder`` (faery 0.7.1, each point measured in the tests): (1) it
  **clamps a step back** smaller than 2**31 us to the running maximum (100, 200, 150 come out
  100, 200, 200): out-of-order events are altered, which cannot be undone from its output;
  (2) it **rejects a whole 64 KiB read** (8192 records) on a coordinate outside the frame: the
  events of that read before the culprit are lost (808 of 9000 in the test), and its message
  names no event; (3) it gives no byte offsets. It also passes over a partial record at the
  end silently and adds ``% T0`` to every time.
* **EVT 2.1** (``.raw``; ``% evt 2.1`` or ``% format EVT21;...``, read by
  :func:`~evcollide.host.readers.evt.read_raw_header`): 64-bit words, type in [63:60].
  EVT_NEG 0x0 / EVT_POS 0x1: ts[5:0] in [59:54], x base in [53:43] (a multiple of 32 on the
  sensors), y in [42:32], and a 32-bit mask in [31:0]: one event at x base + i for each set
  bit i, in increasing x, polarity = type. EVT_TIME_HIGH 0x8: ts[33:6] in [59:32]. The rest
  (EXT_TRIGGER 0xA, OTHERS 0xE, CONTINUED 0xF, undefined) is skipped and counted. As for
  EVT 2.0: nothing before the first TIME_HIGH; a TIME_HIGH below the previous one by 2**27 or
  more is a wrap of the 34-bit time (t keeps rising). Word layout: ``% format EVT21`` is a
  little-endian 64-bit word (GenX320), ``endianness=legacy`` in ``% format`` (IMX636, as
  OpenEB's ``Evt21LegacyRaw``) two little-endian 32-bit halves, the type / ts / x / y half
  first; ``% evt 2.1`` alone is read as little-endian (``endianness=`` overrides). ``% t0``:
  kept in ``header.t0_us``, not applied. Origins are byte offsets of the words (as for
  EVT 2.0 / 3.0); a partial word at the end is an error.
* **Event Stream** (``Event Stream`` magic, version 2.x.y, type byte, width and height u16):
  faery decodes DVS and ATIS streams (ATIS exposure events are dropped, as faery's own reader
  does). Event Stream stores y from the bottom (faery's encoder writes ``height - 1 - y``, its
  reader flips back): row ``y = height - 1 - y_file``. Times are stored as deltas from 0
  (faery's encoder subtracts the first timestamp and keeps it nowhere); the decoder's ``t0``
  is passed as 0, so events keep the file's times. A DVS event is 5 bytes (``(dt % 127) << 1
  | on``, x u16, y u16) after ``dt // 127`` overflow bytes 0xFF (127 us each); 0xFE is a reset.
  Timestamps past 2**32 us are possible but cost 34 MB of overflow bytes each 2**32 us.

Origins: DAT and EVT 2.1 events carry the byte offset in the file of their record / word
(``origin_kind = "byte"``, ``where`` gives ``file:byte N``, as for EVT 2.0 / 3.0); Event Stream
events the 0-based index of the event in the file (``origin_kind = "event"``, ``file:event N``):
faery gives no byte offsets.

Bad input is an InputError naming the file (and the byte, or the event for Event Stream): a
header that cannot be read when the recording is opened; while streaming, events decoded before
a fault are yielded first. A partial DAT record or EVT 2.1 word at the end is an error naming
its byte. faery 0.7.1 passes over a truncated Event Stream body silently (it drops the partial
event at the end); this reader detects it for DVS streams by counting the bytes of the decoded
events (5 each plus ``dt // 127``) and checking the last one sits where expected (a file with
reset bytes cannot be checked; it is read as faery reads it). faery rejects a whole 64 KiB read
of an Event Stream on a coordinate beyond the header's frame: the events of that read before
the culprit are lost, and the message names the first event of the read.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording
# the EVT 2.0 helpers: EVT 2.1 keeps EVT 2.0's 34-bit time and its wrap rule
from evcollide.host.readers.evt import (
    DecodeCounters, Evt2State, RawHeader, _events, _rank, _table, _wraps, read_raw_header,
)

__all__ = ["FAERY_FORMATS", "FaeryRecording", "sniff_faery", "DatState", "decode_dat",
           "decode_evt21_indexed", "ES_MAGIC"]

FAERY_FORMATS = ("dat", "evt21", "es")
ES_MAGIC = b"Event Stream"

_DAT_TYPES = {0x00: "2D", 0x0C: "CD"}
_ES_TYPES = {0: "generic", 1: "dvs", 2: "atis", 3: "amd", 4: "color", 5: "liquid"}
_ES_HEADER = 20                            # magic 12, version 3, type 1, width 2, height 2
_EVT21_DEFINED = np.zeros(16, dtype=bool)
_EVT21_DEFINED[[0x0, 0x1, 0x8, 0xA, 0xE, 0xF]] = True
_U32, _U60 = np.uint64(32), np.uint64(60)


def _faery():
    import faery

    return faery


def _is_faery_fault(e: BaseException) -> bool:
    """A decoder error of faery's (RuntimeError, OSError, ...) or a Rust panic (pyo3's
    PanicException derives from BaseException), not an interrupt."""
    return isinstance(e, Exception) or type(e).__name__ == "PanicException"


def _header_words(header: RawHeader) -> list[list[str]]:
    """The header lines split as faery's ``read_prophesee_header`` splits them."""
    return [w for w in (re.split(r"[ ;]+", line.strip()) for line in header.lines) if w[0]]


def sniff_faery(path: str | Path) -> str | None:
    """``"dat"``, ``"evt21"`` or ``"es"`` from the content of ``path``, else None.

    * ``es``: starts with ``Event Stream``.
    * ``evt21``: a ``%`` header naming EVT 2.1 (``% evt 2.1``, ``% format EVT21``), as
      :func:`~evcollide.host.readers.evt.read_raw_header` reads it.
    * ``dat``: a ``%`` header naming no RAW format, with a ``% Data file containing ...`` line
      or a ``% Version`` line (both mandatory in Prophesee's DAT specification). The event type
      and size bytes that follow are checked when the file is opened."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(ES_MAGIC))
    except OSError:
        return None
    if head == ES_MAGIC:
        return "es"
    if not head.startswith(b"%"):
        return None
    header = read_raw_header(path)
    if header.format == "evt2.1":
        return "evt21"
    if header.format is None:
        for line in header.lines:
            if line.startswith("Data file containing") or line.split(" ")[0] == "Version":
                return "dat"
    return None


@dataclass(frozen=True)
class DatState:
    """DAT decoder state between blocks: ``t_low``, the previous record's 32-bit time stamp
    (0 before the first: no step back from it); ``wraps``, 32-bit wraps counted so far."""

    t_low: int = 0
    wraps: int = 0


def decode_dat(words: np.ndarray, state: DatState | None = None, version: int = 2):
    """Decode DAT records (np.uint64, little-endian values; ``version`` 1 or 2: the data word
    layout) from ``state`` (default: reset). Returns ``(events, state)``: one EVENT_DTYPE event
    per record, in record order, and the state after the last record. t is the 32-bit stamp
    unwrapped: a step back of more than 2**31 from the previous record adds 2**32, a smaller
    one is kept as stored. No frame check here (the reader does it). The events do not depend
    on how the records are split into calls. See the module docstring for the layouts."""
    if version not in (1, 2):
        raise ValueError(f"version must be 1 or 2, not {version!r}")
    state = state or DatState()
    halves = np.ascontiguousarray(words, dtype="<u8").view("<u4").reshape(-1, 2)
    lo, hi = halves[:, 0], halves[:, 1]
    ev = np.empty(lo.shape[0], dtype=EVENT_DTYPE)
    if lo.shape[0] == 0:
        return ev, state
    t = ev["t"]
    t[...] = lo
    wraps = state.wraps
    # a wrap needs a step back of more than 2**31: impossible when the block's stamps (and
    # the previous one) span no more than that, the usual case, so the diff is skipped then
    if max(int(lo.max()), state.t_low) - int(lo.min()) > 1 << 31:
        wrap = np.diff(t, prepend=state.t_low) < -(1 << 31)
        counts = np.cumsum(wrap, dtype=np.int64)
        counts += wraps
        wraps = int(counts[-1])
        t += counts << 32
    elif wraps:
        t += wraps << 32
    t_low = int(lo[-1])
    # masked straight into the fields ("unsafe" only names the narrowing from uint32: each
    # mask fits its field), one temporary in all: 2.4 times faster than assigning masked copies
    (xm, ys, ym, ps) = (0x3FFF, 14, 0x3FFF, 14) if version == 2 else (0x1FF, 9, 0xFF, 8)
    np.bitwise_and(hi, xm, out=ev["x"], casting="unsafe")
    rest = hi >> ys
    np.bitwise_and(rest, ym, out=ev["y"], casting="unsafe")
    rest >>= ps
    np.bitwise_and(rest, 1, out=ev["p"], casting="unsafe")
    return ev, DatState(t_low, wraps)


def _u16(word: str) -> int | None:
    """The header number faery's ``read_prophesee_header`` takes as a u16 (Rust's ``parse``:
    an optional ``+`` and decimal digits, at most 65535), else None."""
    if re.fullmatch(r"\+?[0-9]+", word) is None or int(word) > 0xFFFF:
        return None
    return int(word)


def decode_evt21_indexed(words: np.ndarray, state: Evt2State | None = None,
                         legacy: bool = False):
    """Decode EVT 2.1 words (np.uint64, little-endian values; ``legacy``: the 32-bit halves
    swapped, as IMX636 writes them) from ``state`` (default: reset). Returns ``(events,
    word_index, state, counters)``: EVENT_DTYPE events in word order (a word's events in
    increasing x), the index in ``words`` of each event's word, the state after the last word
    and this call's DecodeCounters (CD events count as ``vector_events``). The events do not
    depend on how the stream is split into calls. See the module docstring for the rules."""
    state = state or Evt2State()
    w = np.ascontiguousarray(words, dtype=np.uint64)
    if legacy:
        w = (w >> _U32) | (w << _U32)
    cnt = DecodeCounters()
    typ = typ_all = (w >> _U60).astype(np.uint8)
    cnt.words_by_type = np.bincount(typ, minlength=16).astype(np.int64)
    start = 0
    if not state.started:
        th = np.flatnonzero(typ == 0x8)
        if th.shape[0] == 0:
            cnt.before_start = int(w.shape[0])
            return _events(*(np.zeros(0, np.int64),) * 4), np.zeros(0, np.int64), state, cnt
        start = int(th[0])
        cnt.before_start = start
        state = Evt2State(True, int((w[start] >> _U32) & np.uint64(0x0FFFFFFF)), state.wraps)
        w, typ = w[start:], typ[start:]
    th_pos = np.flatnonzero(typ == 0x8)
    cd = np.flatnonzero(typ <= 0x1)
    th_vals = ((w[th_pos] >> _U32) & np.uint64(0x0FFFFFFF)).astype(np.int64)
    wraps = state.wraps + _wraps(th_vals, state.time_high, 1 << 27)
    high = _table((wraps << 28) + th_vals, (state.wraps << 28) + state.time_high)
    high = high[_rank(typ == 0x8, cd)]
    cw = w[cd]
    t = (high << 6) + ((cw >> np.uint64(54)) & np.uint64(0x3F)).astype(np.int64)
    base = ((cw >> np.uint64(43)) & np.uint64(0x7FF)).astype(np.int64)
    y = ((cw >> _U32) & np.uint64(0x7FF)).astype(np.int64)
    mask = (cw & np.uint64(0xFFFFFFFF)).astype("<u4")
    bits = np.unpackbits(mask.view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
    flat = np.flatnonzero(bits)                    # row-major: word order, then increasing x
    row, col = flat >> 5, flat & 31
    ev = _events(t[row], base[row] + col, y[row], typ[cd][row])
    after = cnt.words_by_type - np.bincount(typ_all[:start], minlength=16)
    cnt.vector_events = int(row.shape[0])
    cnt.triggers = int(after[0xA])
    cnt.unknown = int(after[~_EVT21_DEFINED].sum())
    cnt.skipped = int(w.shape[0] - cd.shape[0] - th_pos.shape[0])
    if th_vals.shape[0]:
        cnt.time_wraps = int(wraps[-1] - state.wraps)
        state = Evt2State(True, int(th_vals[-1]), int(wraps[-1]))
    return ev, cd[row] + start, state, cnt


def _rechunk(pieces: Iterable[tuple[np.ndarray, np.ndarray]], n: int) -> Iterator[EventChunk]:
    """Chunks of exactly ``n`` events (the last one shorter) from pieces of any size, in
    order; at most ``n`` + one piece held. An InputError from ``pieces`` is raised after the
    events before it have been yielded."""
    pend_ev: list[np.ndarray] = []
    pend_org: list[np.ndarray] = []
    have = 0
    try:
        for ev, org in pieces:
            if ev.shape[0] == 0:
                continue
            pend_ev.append(ev)
            pend_org.append(org)
            have += ev.shape[0]
            if have < n:
                continue
            if len(pend_ev) == 1:                  # nothing to join: no copy
                ev, org = pend_ev[0], pend_org[0]
            else:
                ev, org = np.concatenate(pend_ev), np.concatenate(pend_org)
            cut = have - have % n
            for i in range(0, cut, n):
                yield EventChunk(ev[i:i + n], org[i:i + n])
            have -= cut
            pend_ev, pend_org = ([ev[cut:]], [org[cut:]]) if have else ([], [])
    except InputError:
        if have:
            yield EventChunk(np.concatenate(pend_ev), np.concatenate(pend_org))
        raise
    if have:
        yield EventChunk(np.concatenate(pend_ev), np.concatenate(pend_org))


class FaeryRecording(Recording):
    """A DAT, EVT 2.1 or Event Stream file (see the module docstring).

    ``fmt``: "dat", "evt21" or "es"; None tells it from the content (:func:`sniff_faery`).
    ``endianness`` ("little" or "legacy") overrides the EVT 2.1 word layout of the header.
    Frame size from the file (None for a DAT header without ``% Width`` / ``% Height``).
    ``t0_us``: a DAT's ``% T0`` or a RAW's ``% t0`` header value (not applied; None when
    absent). DAT and EVT 2.1 also have ``header`` (the RawHeader of the ``%`` lines; DAT
    records start 2 bytes after its ``data_offset``, past the type and size bytes), EVT 2.1
    after a full pass ``counters``. The header is read and checked here; ``chunks()`` streams
    the events."""

    block_bytes = 1 << 22                   # DAT, EVT 2.1: bytes read at a time

    def __init__(self, path: str | Path, fmt: str | None = None,
                 endianness: str | None = None):
        super().__init__(path)
        if fmt is not None and fmt not in FAERY_FORMATS:
            raise ValueError(f"fmt must be one of {', '.join(FAERY_FORMATS)} or None, "
                             f"not {fmt!r}")
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        if self.path.stat().st_size == 0:
            raise InputError(f"{self.path}: file is empty")
        fmt = fmt or sniff_faery(self.path)
        if fmt is None:
            raise InputError(f"{self.path}: not a DAT, EVT 2.1 RAW or Event Stream file")
        self.format = fmt
        self.origin_kind = "event" if fmt == "es" else "byte"
        self.t0_us: int | None = None
        self.header: RawHeader | None = None
        self.counters = DecodeCounters()
        {"dat": self._open_dat, "evt21": self._open_evt21, "es": self._open_es}[fmt](endianness)

    def where(self, origin: int) -> str:
        """``file:event N`` (Event Stream) or ``file:byte N`` (DAT, EVT 2.1)."""
        if self.origin_kind == "event":
            return f"{self.path}:event {int(origin)}"
        return super().where(origin)

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, not {chunk_events!r}")
        pieces = {"dat": self._dat_pieces, "evt21": self._evt21_pieces,
                  "es": self._es_pieces}[self.format]()
        return _rechunk(pieces, chunk_events)

    # ----------------------------------------------------------------------------------------
    # DAT

    def _open_dat(self, endianness):
        self.header = header = read_raw_header(self.path)
        version, width, height = "2", None, None
        for words in _header_words(header):         # as faery's read_prophesee_header
            if len(words) < 2:
                continue
            key, value = words[0], words[1]
            if key in ("T0", "t0") and value.isdigit():
                self.t0_us = int(value)
            elif key == "Version":
                version = value
            elif key == "Width" and _u16(value) is not None:
                width = _u16(value)
            elif key == "Height" and _u16(value) is not None:
                height = _u16(value)
            elif key == "geometry":
                size = [_u16(v.strip()) for v in value.split("x") if v.strip()]
                if len(size) == 2 and None not in size:
                    width, height = size
        if version not in ("1", "2", "2.0"):
            raise InputError(f"{self.path}: DAT version {version!r} is not supported (1, 2)")
        self._dat_version = 1 if version == "1" else 2
        self._data_offset = header.data_offset + 2
        with open(self.path, "rb") as f:
            f.seek(header.data_offset)
            ts = f.read(2)
            ended = ts[:1] == b"%" and b"\n" in f.read(1 << 16)
        if ts[:1] == b"%":                  # a '%' line read_raw_header did not take
            if not ended:
                raise InputError(f"{self.path}: truncated DAT header (the last '%' line has "
                                 f"no end)")
            raise InputError(f"{self.path}: corrupt DAT header (a '%' line holds bytes that "
                             f"are not ASCII text)")
        if len(ts) < 2:
            raise InputError(f"{self.path}: truncated DAT header (no event type and size bytes "
                             f"after the '%' lines)")
        if ts[0] == 0x0E:
            raise InputError(f"{self.path}: DAT file holds external trigger events (type "
                             f"0x0E), not CD events")
        if ts[0] not in _DAT_TYPES:
            raise InputError(f"{self.path}: DAT event type 0x{ts[0]:02X} is not supported "
                             f"(0x00 2D, 0x0C CD)")
        if ts[1] != 8:
            raise InputError(f"{self.path}: DAT event size {ts[1]} is not supported (8)")
        if width is not None and height is not None:
            self.width, self.height = width, height

    def _words64(self, offset: int) -> Iterator[tuple[np.ndarray, int, int]]:
        """``(words, byte offset of the first, partial)``: the file's 64-bit little-endian
        words from ``offset`` in blocks of about ``block_bytes``; ``partial`` is the length of
        a final incomplete word (0 elsewhere)."""
        with open(self.path, "rb") as f:
            f.seek(offset)
            while True:
                buf = f.read(max(8, self.block_bytes - self.block_bytes % 8))
                if not buf:
                    return
                whole = len(buf) - len(buf) % 8
                yield np.frombuffer(buf, dtype="<u8", count=whole // 8), offset, len(buf) - whole
                offset += whole

    def _dat_pieces(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        state = DatState()
        frame = self.width is not None
        for words, offset, partial in self._words64(self._data_offset):
            ev, state = decode_dat(words, state, self._dat_version)
            origin = np.arange(offset, offset + 8 * words.shape[0], 8, dtype=np.int64)
            x, y = ev["x"], ev["y"]
            if frame and ev.shape[0] and (x.max() >= self.width or y.max() >= self.height):
                i = int(np.argmax((x >= self.width) | (y >= self.height)))
                yield ev[:i], origin[:i]
                raise InputError(f"{self.where(origin[i])}: event x={x[i]} y={y[i]} is outside "
                                 f"the {self.width}x{self.height} frame of the DAT header")
            yield ev, origin
            if partial:
                raise InputError(f"{self.where(offset + 8 * words.shape[0])}: truncated DAT file "
                                 f"(the last event has {partial} of 8 bytes)")

    # ----------------------------------------------------------------------------------------
    # EVT 2.1

    def _open_evt21(self, endianness):
        self.header = header = read_raw_header(self.path)
        self.width, self.height, self.t0_us = header.width, header.height, header.t0_us
        if endianness is None:
            endianness = "little"
            for words in _header_words(header):
                if words[0] == "format":
                    for opt in words[2:]:
                        k, _, v = opt.partition("=")
                        if k.lower() == "endianness":
                            endianness = v.lower()
        if endianness not in ("little", "legacy"):
            raise InputError(f"{self.path}: EVT 2.1 endianness {endianness!r} is not supported "
                             f"(little, legacy)")
        self.legacy = endianness == "legacy"

    def _evt21_pieces(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        state = Evt2State()
        self.counters = DecodeCounters()
        for words, offset, partial in self._words64(self.header.data_offset):
            ev, wi, state, cnt = decode_evt21_indexed(words, state, self.legacy)
            self.counters = self.counters + cnt
            yield ev, offset + wi * 8
            if partial:
                self.counters.trailing_bytes = partial
                raise InputError(f"{self.where(offset + 8 * words.shape[0])}: truncated EVT 2.1 "
                                 f"file (the last word has {partial} of 8 bytes)")

    # ----------------------------------------------------------------------------------------
    # Event Stream

    def _open_es(self, endianness):
        with open(self.path, "rb") as f:
            head = f.read(_ES_HEADER)
        if head[:len(ES_MAGIC)] != ES_MAGIC:
            raise InputError(f"{self.path}: not an Event Stream file (no 'Event Stream' magic)")
        if len(head) >= 15 and head[12] != 2:
            raise InputError(f"{self.path}: Event Stream version {head[12]}.{head[13]}."
                             f"{head[14]} is not supported (2.x)")
        if len(head) >= 16 and head[15] not in (1, 2):
            name = _ES_TYPES.get(head[15], f"0x{head[15]:02X}")
            raise InputError(f"{self.path}: Event Stream type {name!r} is not supported "
                             f"(dvs, atis)")
        if len(head) < _ES_HEADER:
            raise InputError(f"{self.path}: truncated Event Stream header ({len(head)} of "
                             f"{_ES_HEADER} bytes)")
        with self._es_decoder() as dec:
            self._es_type = dec.event_type
            self.width, self.height = (int(v) for v in dec.dimensions)

    def _es_decoder(self):
        try:
            return _faery().es.Decoder(self.path, 0)
        except BaseException as e:
            if not _is_faery_fault(e):
                raise
            raise InputError(f"{self.path}: Event Stream file cannot be read ({e})") from None

    def _es_pieces(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        dvs = self._es_type == "dvs"
        n = 0                                   # events in the file so far (ATIS: all kinds)
        prev_t, overflows, last = 0, 0, None    # DVS: byte accounting for the end check
        with self._es_decoder() as dec:
            it = iter(dec)
            while True:
                try:
                    src = next(it)
                except StopIteration:
                    break
                except BaseException as e:
                    if not _is_faery_fault(e):
                        raise
                    raise InputError(f"{self.where(n)}: Event Stream data cannot be decoded "
                                     f"from this event on ({e})") from None
                if src.shape[0] == 0:
                    continue
                index = np.arange(n, n + src.shape[0], dtype=np.int64)
                n += src.shape[0]
                if dvs:
                    t = src["t"].astype(np.int64)
                    dt = np.diff(t, prepend=prev_t)
                    overflows += int((dt // 127).sum())
                    prev_t, last = int(t[-1]), (src[-1], int(dt[-1]))
                    pol = src["on"]
                else:                           # ATIS: keep the change detections
                    keep = ~src["exposure"]
                    src, index, pol = src[keep], index[keep], src["polarity"][keep]
                ev = np.empty(src.shape[0], dtype=EVENT_DTYPE)
                ev["t"] = src["t"]
                ev["x"] = src["x"]
                ev["y"] = self.height - 1 - src["y"].astype(np.int64)
                ev["p"] = pol
                yield ev, index
        if dvs:
            self._es_check_end(n, overflows, last)

    def _es_check_end(self, n: int, overflows: int, last) -> None:
        """Raise for a partial DVS event at the end (see the module docstring)."""
        size = self.path.stat().st_size
        end = _ES_HEADER + 5 * n + overflows      # where the last event ends, without resets
        if end >= size or size - end > 1 << 20:
            return
        with open(self.path, "rb") as f:
            f.seek(end - 5 if n else end)
            seen = f.read(5) if n else b""
            tail = f.read(size - end)
        if n:
            ev, dt = last
            want = bytes([(dt % 127) << 1 | int(ev["on"])]) + int(ev["x"]).to_bytes(2, "little")
            if seen != want + int(ev["y"]).to_bytes(2, "little"):
                return                          # reset bytes in the file: cannot tell
        data = tail.lstrip(b"\xfe\xff")            # trailing overflow / reset bytes are legal
        if 0 < len(data) < 5:
            raise InputError(f"{self.where(n)}: truncated Event Stream file (the last event "
                             f"has {len(data)} of 5 bytes)")
