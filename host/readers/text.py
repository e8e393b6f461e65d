"""Text recordings: the dissertation's ``t_us x y p`` and RPG's ``t[s] x y p``, IMU and calib.

Parsing is block-wise and vectorised: a block of whole lines (``block_bytes``, 4 MiB by default)
is tokenised with NumPy (separators: space, tab, CR, comma, LF), every line is checked to hold 0
or exactly the expected number of tokens, lines whose first token starts with ``#`` are
comments, and the numbers of the block are parsed in one ``np.fromstring`` call. Where that
fails, a bisection over the block's lines finds the first line that does not parse, so every
error names ``file:LINE``. Memory stays bounded by the block size, whatever the file size.

* ``dissertation``: ``t_us x y p``, all integers (t parsed as int64, exact), space or comma
  separated.
* ``rpg``: ``t x y p`` with t in seconds, parsed as float64 and turned into integer microseconds
  by ``np.rint(t * 1e6)`` (round half to even on the float64 product; RPG writes nine decimals,
  so this equals the decimal value rounded to the microsecond except where the product falls on
  a tie). x and y must be integral.
* polarity 0, 1 or -1 (-1 is mapped to 0); coordinates 0..65535; time finite.
* A **header line** naming the four columns, in any order, before the first event (as CSV
  exports write: ``timestamp,x,y,polarity``, ``x,y,p,t``; names ``t``, ``ts``, ``time``,
  ``timestamp`` (also with ``_us`` or ``_s``), ``x``, ``y``, ``p``, ``pol``, ``polarity``,
  ``on``; case and quotes ignored) sets the column order (session 9); the unit of the time is
  still told from its values: integers are microseconds (``dissertation``), decimals seconds
  (``rpg``). A header naming anything else is an error that names it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE, Camera, Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.base import (DEFAULT_CHUNK_EVENTS, EventChunk, Recording,
                                         first_bad)

__all__ = [
    "TextRecording", "RpgFolderRecording", "read_text_table", "iter_text_table",
    "sniff_text", "read_imu_text", "read_calib", "EVENT_COLUMNS",
]

EVENT_COLUMNS = "(t x y p)"
BLOCK_BYTES = 1 << 22
MAX_LINE_BYTES = 1 << 20

_SEP = np.zeros(256, dtype=bool)
_SEP[[9, 10, 13, 32, 44]] = True          # tab, LF, CR, space, comma
_INT_RE = re.compile(rb"[+-]?\d+")
_FLOAT_RE = re.compile(rb"[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf)", re.I)
#: Header names of the event columns (module docstring), lower case.
_HEADER_NAMES = {**{n: "t" for n in ("t", "ts", "time", "timestamp", "t_us", "ts_us", "time_us",
                                     "timestamp_us", "t_s", "time_s", "timestamp_s")},
                 "x": "x", "y": "y",
                 **{n: "p" for n in ("p", "pol", "polarity", "on")}}
_NAME_RE = re.compile(rb"[A-Za-z_\"'][A-Za-z0-9_\"'\[\]]*")


def _show(text: bytes) -> str:
    s = text.decode("latin-1").strip()
    return repr(s if len(s) <= 60 else s[:57] + "...")


def _num(v) -> str:
    """A value for a message: integral values without a fraction."""
    v = v.item() if hasattr(v, "item") else v
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return repr(v)


@dataclass
class _Block:
    values: np.ndarray            # (n, ncols)
    lines: np.ndarray             # (n,) int64, 1-based line numbers
    n_lines: int                  # lines in the block (all kinds)


def _parse(text: str, dtype) -> np.ndarray | None:
    try:
        return np.fromstring(text, dtype=dtype, sep=" ")
    except ValueError:
        return None


def _scan(buf: bytes, first_line: int, ncols: int, dtype, where, columns: str,
          noun: str, skip_line: int | None = None) -> _Block:
    """Tokenise and parse one block of whole lines (see the module docstring); line
    ``skip_line`` (1-based, a header) counts as a comment."""
    b = np.frombuffer(buf, dtype=np.uint8)
    nl = np.flatnonzero(b == 10)
    n_lines = int(nl.shape[0]) + int(b.shape[0] > 0 and b[-1] != 10)
    line_start = np.concatenate(([0], nl + 1))[:n_lines]
    line_end = np.concatenate((nl, [b.shape[0]]))[:n_lines]
    sep = _SEP[b]
    tok = ~sep
    tok[1:] &= sep[:-1]
    tpos = np.flatnonzero(tok)
    tline = np.searchsorted(nl, tpos)
    first = np.ones(tpos.shape[0], dtype=bool)
    first[1:] = tline[1:] != tline[:-1]
    comment = np.zeros(n_lines, dtype=bool)
    comment[tline[first & (b[tpos] == 35)]] = True
    if skip_line is not None and first_line <= skip_line < first_line + n_lines:
        comment[skip_line - first_line] = True
    counts = np.bincount(tline, minlength=n_lines)
    counts[comment] = 0
    bad = np.flatnonzero((counts != 0) & (counts != ncols))
    if bad.shape[0]:
        k = int(bad[0])
        raise InputError.at(where, first_line + k,
                            f"expected {ncols} {noun} {columns}, got {int(counts[k])}")
    data = np.flatnonzero(counts == ncols)
    if data.shape[0] == 0:
        return _Block(np.zeros((0, ncols), dtype), np.zeros(0, np.int64), n_lines)
    arr = b
    if comment.any() or b"," in buf:
        arr = b.copy()
        if comment.any():
            mark = np.zeros(b.shape[0] + 1, dtype=np.int32)
            mark[line_start[comment]] += 1
            mark[line_end[comment]] -= 1
            arr[np.cumsum(mark[:-1]) > 0] = 32
        arr[arr == 44] = 32
    text = arr.tobytes().decode("latin-1")
    vals = _parse(text, dtype)
    if vals is None or vals.shape[0] != ncols * data.shape[0]:
        # bisect: the smallest number of data lines whose prefix fails to parse
        lo, hi = 1, int(data.shape[0])
        while lo < hi:
            mid = (lo + hi) // 2
            got = _parse(text[:line_end[data[mid - 1]] + 1], dtype)
            if got is not None and got.shape[0] == ncols * mid:
                lo = mid + 1
            else:
                hi = mid
        k = int(data[lo - 1])
        kind = "integers" if np.dtype(dtype).kind == "i" else noun
        raise InputError.at(where, first_line + k,
                            f"expected {ncols} {kind} {columns}, "
                            f"got {_show(buf[line_start[k]:line_end[k]])}")
    return _Block(vals.reshape(-1, ncols), first_line + data.astype(np.int64), n_lines)


def iter_text_table(path: str | Path, ncols: int, dtype=np.float64, columns: str = "",
                    noun: str = "numbers", block_bytes: int = BLOCK_BYTES,
                    progress: dict | None = None, skip_line: int | None = None
                    ) -> Iterator[_Block]:
    """Stream a whitespace/comma separated numeric table ``block_bytes`` at a time: blocks of
    ``values`` (n, ncols) and 1-based ``lines``. ``progress["bytes_read"]`` (if given) is kept
    up to date. A line longer than 1 MiB is an error (memory stays bounded). ``skip_line``:
    a header line, read as a comment."""
    path = Path(path)
    line_no = 1
    carry = b""
    with open(path, "rb") as f:
        while True:
            data = f.read(block_bytes)
            if progress is not None:
                progress["bytes_read"] = progress.get("bytes_read", 0) + len(data)
            if not data:
                if carry:
                    yield _scan(carry, line_no, ncols, dtype, path, columns, noun, skip_line)
                return
            buf = carry + data
            cut = buf.rfind(b"\n")
            if cut < 0:
                if len(buf) > MAX_LINE_BYTES:
                    raise InputError.at(path, line_no, "line longer than 1 MiB")
                carry = buf
                continue
            block = _scan(buf[:cut + 1], line_no, ncols, dtype, path, columns, noun,
                          skip_line)
            line_no += block.n_lines
            carry = buf[cut + 1:]
            yield block


def read_text_table(path, ncols, dtype=np.float64, columns="", noun="numbers"):
    """The whole table at once (for small files: IMU, calibration): ``(values, lines)``."""
    blocks = list(iter_text_table(path, ncols, dtype, columns, noun))
    if not blocks:
        return np.zeros((0, ncols), dtype), np.zeros(0, np.int64)
    return (np.concatenate([b.values for b in blocks]),
            np.concatenate([b.lines for b in blocks]))


def _head_lines(path, limit: int):
    """``(line_no, tokens)`` of the data lines (not blank, not ``#``) in the first ``limit``
    bytes; None for binary data."""
    with open(path, "rb") as f:
        head = f.read(limit)
    if b"\0" in head:
        return None
    lines = head.split(b"\n")
    if len(head) == limit and len(lines) > 1:
        lines = lines[:-1]                                  # last one may be cut
    out = []
    for i, line in enumerate(lines):
        tokens = line.replace(b",", b" ").split()
        if tokens and not tokens[0].startswith(b"#"):
            out.append((i + 1, tokens))
    return out


def sniff_header(path: str | Path, limit: int = 1 << 16, found=None
                 ) -> tuple[int, tuple] | None:
    """``(line_no, order)`` when the first data line names the four event columns (module
    docstring): ``order`` the file's column of t, x, y and p; None when it holds no names.
    InputError when it holds names that are not four distinct event columns. ``found``: the
    head's data lines if already read (:func:`_head_lines`)."""
    if found is None:
        found = _head_lines(path, limit)
    if not found or not all(_NAME_RE.fullmatch(tok) for tok in found[0][1]):
        return None
    line_no, tokens = found[0]
    names = [tok.decode("latin-1").strip("\"'").lower() for tok in tokens]
    canon = [_HEADER_NAMES.get(n.replace("[us]", "_us").replace("[s]", "_s")) for n in names]
    if None in canon or sorted(canon) != ["p", "t", "x", "y"]:
        raise InputError.at(path, line_no, f"header {' '.join(names)!r} does not name the four "
                                           f"event columns t, x, y, p (e.g. timestamp,x,y,"
                                           f"polarity)")
    return line_no, tuple(canon.index(c) for c in ("t", "x", "y", "p"))


def sniff_text(path: str | Path, limit: int = 1 << 16, header: bool = False):
    """Look at the first data line (not blank, not ``#``) within the first ``limit`` bytes:
    returns ``(kind, line_no, tokens)`` where kind is "dissertation" (first token an
    integer), "rpg" (a decimal or exponent number), or None (not a number, binary data, or no
    data line: then line_no is None when there is none). ``header``: a first line naming the
    event columns (:func:`sniff_header`) is passed over, and the kind is that of the time
    column of the line after it."""
    found = _head_lines(path, limit)
    if found is None:
        return None, None, []
    col = 0
    if header and found:
        h = sniff_header(path, limit, found)
        if h is not None:
            found, col = found[1:], h[1][0]
    for line_no, tokens in found[:1]:
        tok = tokens[col] if col < len(tokens) else tokens[0]
        if _INT_RE.fullmatch(tok):
            return "dissertation", line_no, tokens
        if _FLOAT_RE.fullmatch(tok):
            return "rpg", line_no, tokens
        return None, line_no, tokens
    return None, None, []


def _to_events(values: np.ndarray, lines: np.ndarray, kind: str, where) -> np.ndarray:
    """Validate one parsed block and build events (see the module docstring)."""
    t, x, y, p = values.T
    checks = []
    if kind == "rpg":
        fin = np.isfinite(t)
        with np.errstate(invalid="ignore", over="ignore"):
            us = np.rint(t * 1e6)
        big = fin & ~(np.abs(us) < 2.0 ** 63)
        checks += [(~fin, lambda i: f"non-finite time {_num(t[i])}"),
                   (big, lambda i: f"time {_num(t[i])} s is out of range")]
        for name, v in (("x", x), ("y", y)):
            checks.append((~np.isfinite(v) | (v != np.floor(v)),
                           lambda i, n=name, v=v: f"coordinate {n}={_num(v[i])} is not an integer"))
    else:
        lim = np.iinfo(np.int64)
        checks.append(((t == lim.max) | (t == lim.min),
                       lambda i: "time out of range (int64 microseconds)"))
    for name, v in (("x", x), ("y", y)):
        checks.append((v < 0, lambda i, n=name, v=v: f"negative coordinate {n}={_num(v[i])}"))
        checks.append((~(v <= 65535),
                       lambda i, n=name, v=v: f"coordinate {n}={_num(v[i])} exceeds 65535"))
    checks.append((~((p == 0) | (p == 1) | (p == -1)),
                   lambda i: f"polarity must be 0, 1 or -1, got {_num(p[i])}"))
    bad = first_bad(*checks)
    if bad is not None:
        raise InputError.at(where, int(lines[bad[0]]), bad[1])
    ev = np.empty(values.shape[0], dtype=EVENT_DTYPE)
    ev["t"] = us.astype(np.int64) if kind == "rpg" else t
    ev["x"] = x
    ev["y"] = y
    ev["p"] = p == 1
    return ev


class TextRecording(Recording):
    """A text event file, ``dissertation`` (``t_us x y p``) or ``rpg`` (``t[s] x y p``).

    Streams ``block_bytes`` of the file at a time; origins are 1-based line numbers. Frame
    size unknown (None). ``bytes_read`` counts the bytes read so far by ``chunks()``."""

    origin_kind = "line"

    def __init__(self, path: str | Path, fmt: str):
        super().__init__(path)
        if fmt not in ("dissertation", "rpg"):
            raise ValueError(f"fmt must be 'dissertation' or 'rpg', not {fmt!r}")
        self.format = fmt
        self.block_bytes = BLOCK_BYTES
        self.bytes_read = 0
        h = sniff_header(self.path) if self.path.is_file() else None
        #: the header line and the file's columns of t, x, y, p (module docstring), or None
        self.header_line, self.order = (None, None) if h is None else h

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, not {chunk_events!r}")
        dtype = np.int64 if self.format == "dissertation" else np.float64
        progress = {"bytes_read": 0}
        for block in iter_text_table(self.path, 4, dtype, EVENT_COLUMNS, "numbers",
                                     self.block_bytes, progress, self.header_line):
            self.bytes_read = progress["bytes_read"]
            values = block.values if self.order is None else block.values[:, self.order]
            ev = _to_events(values, block.lines, self.format, self.path)
            for i in range(0, ev.shape[0], chunk_events):
                yield EventChunk(ev[i:i + chunk_events], block.lines[i:i + chunk_events])
        self.bytes_read = progress["bytes_read"]


class RpgFolderRecording(TextRecording):
    """An RPG dataset folder: ``events.txt`` (``t[s] x y p``), optional ``imu.txt`` and
    ``calib.txt``. ``imu()`` reads imu.txt (None without it); ``camera()`` carries calib.txt's
    intrinsics and distortion (None without it) with the frame size ``width`` x ``height``
    when set (the caller may set them, e.g. from --frame), else the maximum x and y of the
    events plus one (one streaming pass, cached): RPG folders do not state the frame size."""

    def __init__(self, folder: str | Path, fmt: str | None = None):
        self.folder = Path(folder)
        events = self.folder / "events.txt"
        if not events.is_file():
            raise InputError(f"{self.folder}: folder has no events.txt")
        super().__init__(events, fmt or "rpg")
        self._extent = None

    def imu(self) -> Imu | None:
        path = self.folder / "imu.txt"
        return read_imu_text(path, "rpg") if path.is_file() else None

    def camera(self) -> Camera | None:
        path = self.folder / "calib.txt"
        if not path.is_file():
            return super().camera()
        calib = read_calib(path)
        width, height = self.width, self.height
        if width is None or height is None:
            if self._extent is None:
                mx = my = -1
                for c in self.chunks():
                    if c.events.shape[0]:
                        mx = max(mx, int(c.events["x"].max()))
                        my = max(my, int(c.events["y"].max()))
                if mx < 0:
                    raise InputError(f"{self.path}: no events to take the frame size from")
                self._extent = (mx + 1, my + 1)
            width, height = self._extent
        return Camera(width, height, calib["fx"], calib["fy"], calib["cx"], calib["cy"],
                      calib["dist"])


_IMU_LAYOUTS = {
    # fmt: (ncols, column names, time scale to us (None: integer us), gyro cols, accel cols)
    "dissertation": (4, "(t_us gx gy gz)", None, slice(1, 4), None),
    "rpg": (7, "(t ax ay az gx gy gz)", 1e6, slice(4, 7), slice(1, 4)),
}


def read_imu_text(path: str | Path, fmt: str | None = None, time_offset_us: int = 0) -> Imu:
    """Read a text IMU file whole.

    * ``dissertation`` (``imu_data.csv``): ``t_us gx gy gz``, t integer microseconds, gyro
      rad/s, space or comma separated.
    * ``rpg`` (``imu.txt``): ``t[s] ax ay az gx gy gz``, t in seconds (turned into us by
      ``np.rint(t * 1e6)``), accel m/s^2 kept in ``accel``, gyro rad/s.

    ``fmt`` None: decided by the number of columns of the first data line (4 or 7). All values
    are parsed as float64 (gyro exact to the last bit of the text); a dissertation t must be an
    integer below 2**53. Timestamps stay on the file's clock (unlike the published code, which
    zeroes IMU time on its own first sample); ``time_offset_us`` (an integer, Kalibr-style
    shift) is added to every timestamp: ``t_event_clock = t_imu + time_offset_us``. The
    samples' ``origin`` are their 1-based line numbers, ``source`` the file."""
    path = Path(path)
    if int(time_offset_us) != time_offset_us:
        raise InputError.option("time_offset_us", f"must be an integer, not {time_offset_us!r}")
    if not path.is_file():
        raise InputError(f"{path}: no such IMU file")
    if fmt is None:
        _, line, tokens = sniff_text(path)
        if line is None:
            raise InputError(f"{path}: no IMU samples")
        fmt = {4: "dissertation", 7: "rpg"}.get(len(tokens))
        if fmt is None:
            raise InputError.at(path, line, f"expected 4 numbers (t_us gx gy gz) or 7 numbers "
                                            f"(t ax ay az gx gy gz), got {len(tokens)}")
    if fmt not in _IMU_LAYOUTS:
        raise InputError.option("imu format", f"must be 'dissertation' or 'rpg', not {fmt!r}")
    ncols, columns, scale, gcols, acols = _IMU_LAYOUTS[fmt]
    vals, lines = read_text_table(path, ncols, np.float64, columns)
    if vals.shape[0] == 0:
        raise InputError(f"{path}: no IMU samples")
    bad = np.flatnonzero(~np.isfinite(vals).all(axis=1))
    if bad.shape[0]:
        raise InputError.at(path, int(lines[bad[0]]), "non-finite value")
    t = vals[:, 0]
    if scale is None:
        bad = np.flatnonzero((t != np.floor(t)) | ~(np.abs(t) < 2.0 ** 53))
        if bad.shape[0]:
            raise InputError.at(path, int(lines[bad[0]]),
                                f"time t_us={_num(t[bad[0]])} is not an integer below 2**53")
        t_us = t.astype(np.int64)
    else:
        us = np.rint(t * scale)
        bad = np.flatnonzero(~(np.abs(us) < 2.0 ** 63))
        if bad.shape[0]:
            raise InputError.at(path, int(lines[bad[0]]),
                                f"time {_num(t[bad[0]])} s is out of range")
        t_us = us.astype(np.int64)
    accel = None if acols is None else vals[:, acols].copy()
    return Imu(t_us + int(time_offset_us), vals[:, gcols].copy(), accel,
               origin=np.asarray(lines, dtype=np.int64), source=str(path))


def read_calib(path: str | Path) -> dict:
    """RPG ``calib.txt``: one line ``fx fy cx cy k1 k2 p1 p2 k3`` (pixels; distortion as in
    OpenCV). Returns ``dict(fx, fy, cx, cy, dist)`` with floats and ``dist`` the 5-tuple
    ``(k1, k2, p1, p2, k3)``; a line of only ``fx fy cx cy`` gives ``dist`` None."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration file")
    _, line, tokens = sniff_text(path)
    if line is None:
        raise InputError(f"{path}: no calibration line")
    ncols = 4 if len(tokens) == 4 else 9
    vals, lines = read_text_table(path, ncols, np.float64, "(fx fy cx cy k1 k2 p1 p2 k3)")
    if vals.shape[0] != 1:
        raise InputError.at(path, int(lines[1]), "expected one calibration line")
    if not np.isfinite(vals).all():
        raise InputError.at(path, int(lines[0]), "non-finite value")
    v = [float(a) for a in vals[0]]
    return dict(fx=v[0], fy=v[1], cx=v[2], cy=v[3], dist=tuple(v[4:]) if ncols == 9 else None)
