"""The board link: message framing over the USB UART, and the host driver of ``evcollide run``.

Framing (both directions; docs/board.md has the budget). A *message* is one header byte
``1 T T T D D D D`` (bit 7 set, a 3-bit type, the payload's 4 low bits) followed by ``k``
continuation bytes ``0 D D D D D D D`` (bit 7 clear, 7 payload bits each, least significant
first): payload ``P`` has ``4 + 7k`` bits, ``k`` fixed per type by :class:`LinkFormat`. The
set bit 7 resynchronises a receiver after a lost byte: a header that arrives before the
message is complete, a continuation byte outside a message, an unknown type or a UART framing
error is counted (``rx_errors`` on the board, :attr:`MessageParser.errors` on the host) and the
partial message is discarded.

Board -> host (:class:`BoardMsg`), per window: ``WINDOW`` (index), the mask as runs of set
pixels in raster order (``ROW`` row, when the row changes; ``RUN`` ``col | (length - 1) <<
col_bits``), the pipeline's 11 status words (``STATUS`` ``field | value << 4``, fields in
:data:`~evcollide.hdl.layouts.STATUS_WORDS` order), the board's 16 cumulative counters
(``BOARD`` ``field | value << 4``, :data:`BOARD_COUNTERS`), then ``END`` (index). Once,
when the first event enters the pipeline: ``ORIGIN`` (its timestamp, which is window 0's
start). In answer to ``PING``: ``INFO`` (the configuration's :func:`config_fingerprint` in
bits 0..31, and bit 32 set once an event has entered the pipeline: the accumulator banks are
only clean after configuration, so a host refuses a board that has already run).

Host -> board (:class:`HostMsg`): ``COEFFS`` (one window's coefficient set, the
``Layouts.coeffs`` bits, in window order), ``CONFIG`` (``score | count_min << 2``: the run-time
inputs of the Scanner), ``PING``.

Mask budget: the board never stalls the pipeline for the link. Mask messages (ROW, RUN) that
find the board's 4096-byte transmit FIFO with less than the longest mask message plus
:attr:`LinkFormat.reserve` plus 2 bytes free are dropped, and so is every later mask message
of the same window: the host receives a raster-order prefix of the mask, ``BOARD`` counter
``mask_pixels_dropped`` counts the pixels lost and the window's pixel count falls short of its
``mask_pixels`` status word (:attr:`BoardWindow.truncated`). Control messages are never
dropped (the reserve keeps room for them).
"""

from __future__ import annotations

import math
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evcollide.golden.config import PipelineConfig

__all__ = [
    "BoardMsg", "HostMsg", "BOARD_COUNTERS", "LinkFormat", "config_fingerprint",
    "encode_message", "MessageParser", "BoardWindow", "WindowAssembler", "COEFF_AHEAD",
    "CLUSTER_QUEUE", "RunWindow", "BoardSession", "configure_parser", "run_cli",
]

PROTOCOL_VERSION = 1


class BoardMsg:
    """Board -> host message types."""
    WINDOW = 0
    ROW = 1
    RUN = 2
    STATUS = 3
    BOARD = 4
    END = 5
    ORIGIN = 6
    INFO = 7


class HostMsg:
    """Host -> board message types."""
    COEFFS = 0
    CONFIG = 1
    PING = 2


#: The board's cumulative counters, in ``BOARD`` field order (each ``counter_bits`` wide,
#: saturating): the EVT 3.0 decoder's (``words_in`` .. ``time_wraps``, see
#: hdl.evt3_decoder), sensor words lost at the word FIFO, the time clamp's, the link's.
BOARD_COUNTERS = (
    "words_in", "words_lost", "before_start", "skipped", "triggers", "unknown",
    "single_events", "vector_events", "orphan_events", "time_wraps", "time_raised",
    "out_of_sensor", "mask_pixels_dropped", "rx_errors", "coeff_sets", "coeff_wait_clocks",
)

#: Baud rate of the ULX3S's FT231X USB UART (its maximum, 3 Mbaud).
DEFAULT_BAUD = 3_000_000
#: Bytes of the board's transmit FIFO.
TX_FIFO_BYTES = 4096


def config_fingerprint(config: PipelineConfig, t_bits: int = 32) -> int:
    """CRC-32 of the configuration and the link version: the board answers ``PING`` with the
    fingerprint of the configuration it was built for, and the host refuses another one."""
    text = f"evcollide-link-{PROTOCOL_VERSION}|t_bits={t_bits}|{config!r}"
    return zlib.crc32(text.encode()) & 0xFFFFFFFF


def _k(bits: int) -> int:
    """Continuation bytes for a payload of ``bits`` bits (the header holds 4)."""
    return max(0, math.ceil((bits - 4) / 7))


class LinkFormat:
    """Payload widths and message lengths of one configuration (both ends use this).

    ``t_bits``: width of the ORIGIN timestamp; ``counter_bits``: width of the BOARD counters.
    ``payload_bits[type]`` / ``cont_bytes[type]`` per direction; ``reserve``: transmit FIFO
    bytes kept for control messages (two windows' worth of them)."""

    def __init__(self, config: PipelineConfig, t_bits: int = 32, counter_bits: int = 32):
        from evcollide.hdl.layouts import STATUS_WORDS, layouts
        from amaranth.hdl import Shape
        if not isinstance(config, PipelineConfig):
            raise TypeError(f"config must be a PipelineConfig, not {config!r}")
        lay = layouts(config, t_bits)
        self.config = config
        self.t_bits = int(t_bits)
        self.counter_bits = int(counter_bits)
        self.status_names = tuple((name or kind.name.lower()) for kind, name in STATUS_WORDS)
        self.col_bits = lay.pix_col_bits
        self.row_bits = lay.pix_row_bits
        self.word_bits = lay.word_bits
        self.status_bits = lay.status_bits
        self.coeff_bits = Shape.cast(lay.coeffs).width
        self.count_bits = lay.count_bits
        if self.word_bits > 35 or self.counter_bits > 35 or self.status_bits > 35:
            raise ValueError(f"link status words must be <= 35 bits wide, not "
                             f"{max(self.word_bits, self.counter_bits, self.status_bits)}")
        if self.row_bits > 11:
            raise ValueError(f"link rows must be <= 11 bits wide, not {self.row_bits}")
        self.board_bits = {
            BoardMsg.WINDOW: self.status_bits, BoardMsg.ROW: self.row_bits,
            BoardMsg.RUN: 2 * self.col_bits, BoardMsg.STATUS: 4 + self.word_bits,
            BoardMsg.BOARD: 4 + self.counter_bits, BoardMsg.END: self.status_bits,
            BoardMsg.ORIGIN: self.t_bits, BoardMsg.INFO: 33,
        }
        self.host_bits = {HostMsg.COEFFS: self.coeff_bits,
                          HostMsg.CONFIG: 2 + self.count_bits, HostMsg.PING: 4}
        self.board_cont = {t: _k(b) for t, b in self.board_bits.items()}
        self.host_cont = {t: _k(b) for t, b in self.host_bits.items()}
        self.fingerprint = config_fingerprint(config, t_bits)
        self.reserve = 2 * self.control_bytes

    @property
    def control_bytes(self) -> int:
        """Bytes of one window's messages other than the mask."""
        c = self.board_cont
        return ((1 + c[BoardMsg.WINDOW]) + len(self.status_names) * (1 + c[BoardMsg.STATUS])
                + len(BOARD_COUNTERS) * (1 + c[BoardMsg.BOARD]) + (1 + c[BoardMsg.END]))

    def mask_bytes(self, pixels: np.ndarray) -> int:
        """Bytes the mask messages of a window with set ``pixels`` ((n, 2) row, col, raster
        order) take: a RUN per run of adjacent pixels, a ROW per row that holds runs."""
        p = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
        if p.shape[0] == 0:
            return 0
        new_run = np.ones(p.shape[0], bool)
        new_run[1:] = (p[1:, 0] != p[:-1, 0]) | (p[1:, 1] != p[:-1, 1] + 1)
        rows = np.unique(p[:, 0]).shape[0]
        c = self.board_cont
        return int(new_run.sum()) * (1 + c[BoardMsg.RUN]) + rows * (1 + c[BoardMsg.ROW])

    def window_bytes(self, pixels: np.ndarray) -> int:
        return self.control_bytes + self.mask_bytes(pixels)

    # ---- host -> board
    def coeffs_message(self, coeffs) -> bytes:
        from evcollide.hdl.codec import coeff_word
        return encode_message(HostMsg.COEFFS, coeff_word(self.config, coeffs, self.t_bits),
                              self.host_cont[HostMsg.COEFFS])

    def config_message(self, score: str, count_min: int) -> bytes:
        from evcollide.hdl.layouts import ScoreMode
        cm = int(count_min)
        if not 1 <= cm <= self.config.count_max:
            raise ValueError(f"count_min must be in 1..{self.config.count_max}, not {cm!r}")
        return encode_message(HostMsg.CONFIG, ScoreMode.from_name(score).value | (cm << 2),
                              self.host_cont[HostMsg.CONFIG])

    def ping_message(self) -> bytes:
        return encode_message(HostMsg.PING, 0, 0)

    def parser(self, direction: str = "board") -> "MessageParser":
        """A parser of board -> host (``"board"``) or host -> board (``"host"``) bytes."""
        return MessageParser(self.board_cont if direction == "board" else self.host_cont)


def encode_message(msg_type: int, payload: int, cont: int) -> bytes:
    """One message: header and ``cont`` continuation bytes of ``payload`` (must fit)."""
    p = int(payload)
    if p < 0 or p >> (4 + 7 * cont):
        raise ValueError(f"payload {p:#x} does not fit {4 + 7 * cont} bits")
    out = bytearray([0x80 | ((msg_type & 7) << 4) | (p & 0xF)])
    p >>= 4
    for _ in range(cont):
        out.append(p & 0x7F)
        p >>= 7
    return bytes(out)


class MessageParser:
    """Bytes in (any split), ``(type, payload)`` messages out; malformed input counted in
    :attr:`errors` (see the module docstring) and :attr:`bytes_seen`."""

    def __init__(self, cont: dict[int, int]):
        self.cont = dict(cont)
        self.errors = 0
        self.bytes_seen = 0
        self._type = None
        self._need = 0
        self._got = 0
        self._payload = 0

    def feed(self, data: bytes) -> list[tuple[int, int]]:
        out = []
        for b in data:  # bytes of a serial link: at most a few hundred per window
            self.bytes_seen += 1
            if b & 0x80:
                if self._type is not None:
                    self.errors += 1            # the previous message was cut short
                    self._type = None
                t = (b >> 4) & 7
                if t not in self.cont:
                    self.errors += 1
                    continue
                self._type, self._need, self._got, self._payload = t, self.cont[t], 0, b & 0xF
            elif self._type is None:
                self.errors += 1                # a continuation byte outside a message
                continue
            else:
                self._payload |= (b & 0x7F) << (4 + 7 * self._got)
                self._got += 1
            if self._type is not None and self._got == self._need:
                out.append((self._type, self._payload))
                self._type = None
        return out


@dataclass
class BoardWindow:
    """One window as received: ``index``; ``pixels`` (n, 2) int64 ``(row, col)`` in raster
    order; ``status`` (pipeline status words by golden name, ``overflow`` and ``stalls``);
    ``board`` (the cumulative :data:`BOARD_COUNTERS` at the window's end); ``truncated``:
    the link dropped part of the mask (fewer pixels than ``status['mask_pixels']``)."""

    index: int
    pixels: np.ndarray
    status: dict = field(default_factory=dict)
    board: dict = field(default_factory=dict)

    @property
    def truncated(self) -> bool:
        return self.pixels.shape[0] < int(self.status.get("mask_pixels", 0))

    def mask(self, height: int, width: int) -> np.ndarray:
        m = np.zeros((height, width), dtype=bool)
        if self.pixels.shape[0]:
            m[self.pixels[:, 0], self.pixels[:, 1]] = True
        return m


class WindowAssembler:
    """Board messages in, complete :class:`BoardWindow` s out (:meth:`add` returns one at each
    END); ``origin`` (window 0's start, us), ``fingerprint`` and ``board_started`` (from INFO)
    when they arrive; ``errors``
    counts messages out of place (e.g. a RUN outside a window, an END of another index)."""

    def __init__(self, fmt: LinkFormat):
        self.fmt = fmt
        self.origin: int | None = None
        self.fingerprint: int | None = None
        self.board_started = False
        self.errors = 0
        self._cur: BoardWindow | None = None
        self._runs: list[tuple[int, int, int]] = []
        self._row: int | None = None

    def add(self, msg_type: int, payload: int) -> BoardWindow | None:
        f = self.fmt
        if msg_type == BoardMsg.ORIGIN:
            self.origin = payload
        elif msg_type == BoardMsg.INFO:
            self.fingerprint = payload & 0xFFFFFFFF
            self.board_started = bool(payload >> 32)
        elif msg_type == BoardMsg.WINDOW:
            if self._cur is not None:
                self.errors += 1
            self._cur = BoardWindow(payload, np.zeros((0, 2), np.int64))
            self._runs, self._row = [], None
        elif self._cur is None:
            self.errors += 1
        elif msg_type == BoardMsg.ROW:
            self._row = payload
        elif msg_type == BoardMsg.RUN:
            if self._row is None:
                self.errors += 1
            else:
                cm = (1 << f.col_bits) - 1
                self._runs.append((self._row, payload & cm, (payload >> f.col_bits) + 1))
        elif msg_type == BoardMsg.STATUS:
            fld, v = payload & 0xF, payload >> 4
            if fld >= len(f.status_names):
                self.errors += 1
                return None
            name = f.status_names[fld]
            if name == "k_fx" and v >> (f.word_bits - 1):
                v -= 1 << f.word_bits
            self._cur.status[name] = v
        elif msg_type == BoardMsg.BOARD:
            self._cur.board[BOARD_COUNTERS[payload & 0xF]] = payload >> 4
        elif msg_type == BoardMsg.END:
            win, self._cur = self._cur, None
            if payload != win.index:
                self.errors += 1
                return None
            win.pixels = _runs_to_pixels(self._runs)
            return win
        return None


def _runs_to_pixels(runs: list[tuple[int, int, int]]) -> np.ndarray:
    if not runs:
        return np.zeros((0, 2), np.int64)
    r = np.array(runs, dtype=np.int64)
    n = r[:, 2]
    rows = np.repeat(r[:, 0], n)
    starts = np.repeat(r[:, 1] - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
    cols = starts + np.arange(n.sum())
    return np.stack([rows, cols], axis=1)


# ============================================================================ the host driver

#: Coefficient sets the host keeps ahead of the windows it has received (the board buffers
#: 16 in its FIFO and 2 in the WarpUnit, so this never overflows them).
COEFF_AHEAD = 8
#: Windows the clustering worker may fall behind the receiver before windows go unclustered.
CLUSTER_QUEUE = 8


@dataclass
class RunWindow:
    """One received window and what the host made of it: ``t_start_us`` (from ORIGIN),
    ``detections`` (None when the clustering worker was too far behind to take it)."""

    window: BoardWindow
    t_start_us: int
    detections: list | None
    omega: np.ndarray | None = None


class BoardSession:
    """One run against a board on an open serial port (a pyserial ``Serial`` or anything with
    ``read``, ``write``, ``in_waiting`` and ``reset_input_buffer``).

    Protocol (see the module docstring): PING until INFO (``hello_timeout`` s; the
    fingerprint must be this host's configuration's), CONFIG, wait for ORIGIN
    (``start_timeout`` s), then send coefficient sets ``0 .. ahead - 1`` and one more per
    window received (``coeffs(k, t_start_us)``, e.g. a :class:`~evcollide.host.coeffs.
    CoeffSource`). The receiver (the calling thread) never blocks on clustering: each window
    goes to a worker thread through a queue of ``queue_windows``; when it is full the window is
    passed on unclustered and counted (``windows_unclustered``), so the host falls at most
    ``queue_windows`` windows behind the board and never stops reading the port (a stopped
    reader would overflow the FT231X's buffer and lose bytes). The run ends after
    ``max_windows`` windows or ``idle_timeout`` s without a byte.
    """

    def __init__(self, port, config: PipelineConfig, coeffs, *, params=None,
                 cluster_method: str = "fast", ahead: int = COEFF_AHEAD,
                 queue_windows: int = CLUSTER_QUEUE, hello_timeout: float = 5.0,
                 start_timeout: float = 60.0, idle_timeout: float = 2.0,
                 max_windows: int | None = None, on_window=None, t_bits: int = 32):
        from evcollide.golden.params import AlgorithmParams
        self.port = port
        self.config = config
        self.fmt = LinkFormat(config, t_bits)
        self.coeffs = coeffs
        self.params = params if params is not None else AlgorithmParams()
        self.cluster_method = cluster_method
        if not 1 <= int(ahead) <= 16:
            raise ValueError(f"ahead must be in 1..16 (the board's coefficient FIFO), "
                             f"not {ahead!r}")
        self.ahead = int(ahead)
        self.queue_windows = int(queue_windows)
        self.hello_timeout = float(hello_timeout)
        self.start_timeout = float(start_timeout)
        self.idle_timeout = float(idle_timeout)
        self.max_windows = max_windows
        self.on_window = on_window
        self.parser = self.fmt.parser()
        self.assembler = WindowAssembler(self.fmt)
        self.results: list[RunWindow] = []
        self.sent_sets = 0
        self._starts: dict[int, int] = {}   # window index -> start (us), as sent
        self._lengths: dict[int, int] = {}  # window index -> length (us), as sent
        self.unclustered = 0
        self.max_backlog = 0
        self._pending: list[BoardWindow] = []

    # ---- low level
    def _read(self, timeout: float) -> list[tuple[int, int]]:
        """Messages from the bytes that arrive within ``timeout`` s (at least one read)."""
        import time
        end = time.monotonic() + timeout
        msgs = []
        while True:
            n = getattr(self.port, "in_waiting", 0) or 1
            data = self.port.read(n)
            if data:
                msgs += self.parser.feed(data)
                if msgs:
                    return msgs
            if time.monotonic() >= end:
                return msgs

    def _take(self, msgs) -> None:
        for t, v in msgs:
            w = self.assembler.add(t, v)
            if w is not None:
                self._pending.append(w)

    def _send_coeffs(self) -> None:
        # Window k starts where window k-1 ends: with per-window lengths (ego-motion modes)
        # each set's own length (config.window_of) places the next.
        k = self.sent_sets
        t = self.assembler.origin if k == 0 else self._starts[k - 1] + self._lengths[k - 1]
        c = self.coeffs(k, t)
        self._starts[k], self._lengths[k] = t, self.config.window_of(c)
        self.port.write(self.fmt.coeffs_message(c))
        self.sent_sets += 1

    # ---- the run
    def hello(self) -> None:
        """PING until INFO; InputError when the board is silent or runs another configuration."""
        import time
        from evcollide.host.errors import InputError
        self.port.reset_input_buffer()
        end = time.monotonic() + self.hello_timeout
        while self.assembler.fingerprint is None:
            if time.monotonic() >= end:
                raise InputError(f"{_port_name(self.port)}: no answer to PING within "
                                 f"{self.hello_timeout:g} s (is the bitstream loaded and the "
                                 f"baud rate {DEFAULT_BAUD}?)")
            self.port.write(self.fmt.ping_message())
            self._take(self._read(0.5))
        if self.assembler.fingerprint != self.fmt.fingerprint:
            raise InputError(f"{_port_name(self.port)}: the board runs configuration "
                             f"{self.assembler.fingerprint:08x}, this host's is "
                             f"{self.fmt.fingerprint:08x} ({self.config.name}, "
                             f"{self.config.width}x{self.config.height}, window "
                             f"{self.config.window_us} us): build and load the bitstream for "
                             f"these options (evcollide build)")
        if self.assembler.board_started:
            raise InputError(f"{_port_name(self.port)}: the board has already processed "
                             f"events since it was configured (its accumulator banks are only "
                             f"clean after configuration): reload the bitstream")
        self.port.write(self.fmt.config_message(self.config.score, self.config.count_min))

    def run(self) -> dict:
        """Hello, then receive until the end; returns the summary (see :func:`run_cli`)."""
        import queue
        import threading
        import time
        from evcollide.host.errors import InputError
        t0 = time.perf_counter()
        self.hello()
        work: queue.Queue = queue.Queue(maxsize=self.queue_windows)
        failure: list[BaseException] = []
        worker = threading.Thread(target=self._worker, args=(work, failure), daemon=True)
        worker.start()
        try:
            start_end = time.monotonic() + self.start_timeout
            while self.assembler.origin is None:
                if time.monotonic() >= start_end:
                    raise InputError(f"{_port_name(self.port)}: no event reached the pipeline "
                                     f"within {self.start_timeout:g} s (is the sensor "
                                     f"connected and sending?)")
                self._take(self._read(0.2))
            while self.sent_sets < self.ahead:
                self._send_coeffs()
            received = 0
            last = time.monotonic()
            while self.max_windows is None or received < self.max_windows:
                if failure:
                    break
                msgs = self._read(0.05)
                if msgs:
                    last = time.monotonic()
                    self._take(msgs)
                elif time.monotonic() - last >= self.idle_timeout:
                    break
                while self._pending:
                    win = self._pending.pop(0)
                    received += 1
                    self._send_coeffs()
                    self.max_backlog = max(self.max_backlog, work.qsize())
                    try:
                        work.put_nowait(win)
                    except queue.Full:
                        self.unclustered += 1
                        self._deliver(win, None)
        finally:
            work.put(None)
            worker.join()
        if failure:
            raise failure[0]
        self.results.sort(key=lambda r: r.window.index)
        last_board = self.results[-1].window.board if self.results else {}
        return {
            "windows": len(self.results),
            "windows_truncated": sum(r.window.truncated for r in self.results),
            "windows_unclustered": self.unclustered,
            "max_cluster_backlog": self.max_backlog,
            "detections": sum(len(r.detections or ()) for r in self.results),
            "coeff_sets_sent": self.sent_sets,
            "link_errors": self.parser.errors,
            "framing_errors": self.assembler.errors,
            "t_origin_us": self.assembler.origin,
            "board": dict(last_board),
            "seconds": round(time.perf_counter() - t0, 3),
        }

    def _deliver(self, win: BoardWindow, detections) -> None:
        t_start = self._starts.get(win.index,
                                   self.assembler.origin + win.index * self.config.window_us)
        omega = getattr(self.coeffs, "omegas", {}).get(win.index)
        r = RunWindow(win, t_start, detections, omega)
        self.results.append(r)
        if self.on_window is not None:
            self.on_window(r)

    def _worker(self, work, failure) -> None:
        from evcollide.host.cluster import cluster_mask
        from evcollide.host.tracks import TrackSplitter
        cfg, p = self.config, self.params
        # one worker, windows in order: the tracks see them as detect's run does
        splitter = (TrackSplitter(p.eps, p.min_samples, p.min_extent, self.cluster_method,
                                  cfg.binning) if p.track_split else None)
        while True:
            win = work.get()
            if win is None:
                return
            try:
                mask = win.mask(cfg.acc_height, cfg.acc_width)
                dets = cluster_mask(mask, eps=p.eps, min_samples=p.min_samples,
                                    min_extent=p.min_extent, method=self.cluster_method,
                                    scale=cfg.binning)
                if splitter is not None:
                    t0 = self._starts.get(win.index, self.assembler.origin
                                          + win.index * cfg.window_us)
                    length = self._lengths.get(win.index, cfg.window_us)
                    dets = splitter.split(mask, dets, t0, t0 + length)
                self._deliver(win, dets)
            except BaseException as e:  # reported by the receiver thread
                failure.append(e)
                return


def _port_name(port) -> str:
    return str(getattr(port, "port", None) or getattr(port, "name", None) or port)


# ----------------------------------------------------------------------------- evcollide run


def configure_parser(p) -> None:
    """Options of ``evcollide run`` (detect's camera, IMU and algorithm options)."""
    from evcollide.host.cli import _add_algorithm_options, _add_input_options
    p.add_argument("recording", nargs="?", default=None,
                   help="recording whose frame, intrinsics and IMU to use (its events go to "
                        "the board through the sensor input, not through the host)")
    p.add_argument("--port", required=True, help="serial port of the board (e.g. /dev/ttyUSB0)")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    p.add_argument("--preset", default=None, help="the bitstream's preset (davis240, ...); "
                   "default: the frame of --frame or the recording")
    _add_input_options(p)
    _add_algorithm_options(p, support_auto=False)
    p.add_argument("--ahead", type=int, default=COEFF_AHEAD,
                   help=f"coefficient sets kept ahead of the board ({COEFF_AHEAD})")
    p.add_argument("--json", default=None, help="write detections per window")
    p.add_argument("--dump", default=None, help="write window_NNNNN.npz masks as received")
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--start-timeout", type=float, default=60.0,
                   help="seconds to wait for the first event (60)")
    p.add_argument("--idle-timeout", type=float, default=2.0,
                   help="stop after this many seconds without a byte (2)")
    p.add_argument("--quiet", action="store_true", help="no per-window lines")


def _run_camera(args):
    """The camera: the recording's (cli._camera), else --frame / the preset with
    --intrinsics or --calib and --imu-rotation."""
    from evcollide.golden.config import PRESETS
    from evcollide.golden.types import Camera
    from evcollide.host.cli import _camera, _floats, _frame, _open
    from evcollide.host.errors import InputError
    if args.recording is not None:
        rec = _open(args)
        return _camera(args, rec), rec
    if args.frame is not None:
        w, h = _frame(args.frame)
    elif args.preset is not None and args.preset in PRESETS:
        w, h, _ = PRESETS[args.preset]
    else:
        raise InputError.option("--frame", "give the sensor frame (--frame WxH), a --preset "
                                "or a recording")
    cam = Camera(w, h)
    if args.intrinsics is not None:
        fx, fy, cx, cy = _floats("--intrinsics", args.intrinsics, 4)
        if fx <= 0 or fy <= 0:
            raise InputError.option("--intrinsics", "focal lengths must be positive")
        cam = cam.with_intrinsics(fx, fy, cx, cy)
    elif args.calib is not None:
        from evcollide.host.readers import read_calib
        c = read_calib(Path(args.calib))
        cam = cam.with_intrinsics(c["fx"], c["fy"], c["cx"], c["cy"], c.get("dist"))
    if args.imu_rotation:
        r = np.array(_floats("--imu-rotation", args.imu_rotation, 9)).reshape(3, 3)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InputError.option("--imu-rotation", "must be a rotation matrix (row major)")
        cam = Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist, r)
    return cam, None


def _coeff_source(args, config, params, camera, rec):
    from evcollide.host.cli import _floats
    from evcollide.host.coeffs import COEFF_WARPS, CoeffSource
    from evcollide.host.errors import InputError
    if args.warp is not None and args.warp not in COEFF_WARPS:
        raise InputError.option("--warp", f"the board implements {', '.join(COEFF_WARPS)}, "
                                f"not {args.warp!r}")
    if args.imu_mode not in ("offline", "causal"):
        raise InputError.option("--imu-mode", f"must be offline or causal, not "
                                f"{args.imu_mode!r}")
    gyro = np.array(_floats("--gyro", args.gyro, 3)) if args.gyro is not None else None
    imu = None
    if args.imu is not None:
        from evcollide.host.readers import read_imu
        imu = read_imu(Path(args.imu), time_offset_us=args.imu_offset_us)
    elif gyro is None and rec is not None:
        imu = rec.imu()
        if imu is not None and args.imu_offset_us:
            from evcollide.golden.types import Imu
            imu = Imu(imu.t_us + int(args.imu_offset_us), imu.gyro, imu.accel, imu.origin,
                      imu.source)
    from evcollide.host.cli import resolve_warp
    args.warp, note = resolve_warp(args, camera, imu is not None or gyro is not None)
    if note:
        print(f"note: {note}", file=sys.stderr)
    if args.warp == "pinhole":
        if imu is None and gyro is None:
            raise InputError.option("--warp", "pinhole needs the angular velocity: give --imu "
                                    "FILE, a recording with IMU, --gyro wx,wy,wz, or --warp none")
        if not camera.has_intrinsics:
            raise InputError.option("--warp", "pinhole needs the camera intrinsics: give "
                                    "--calib FILE or --intrinsics fx,fy,cx,cy, or --warp none")
    try:
        return CoeffSource(config, params, camera, imu=imu, mode=args.imu_mode, warp=args.warp,
                           gyro=gyro)
    except ValueError as e:
        raise InputError(f"coefficients: {e}") from None


def _open_port(name: str, baud: int):
    from evcollide.host.errors import InputError
    try:
        import serial
    except ImportError:  # pragma: no cover - pyserial is a dependency
        raise InputError.option("--port", "pyserial is not installed") from None
    try:
        return serial.Serial(name, baudrate=int(baud), timeout=0.05, write_timeout=5.0)
    except (serial.SerialException, OSError, ValueError) as e:
        raise InputError(f"{name}: cannot open the serial port ({e})") from None


def run_cli(args) -> int:
    """``evcollide run``: the board's host. Prints one line per window (as ``detect``) and a
    summary; ``--json`` writes ``{"port", "config", "windows": [...], "summary"}``."""
    from evcollide.host.build import board_config
    from evcollide.host.cli import _params
    from evcollide.host.errors import InputError, write_json
    params = _params(args)
    camera, rec = _run_camera(args)
    config = board_config(args.preset, params, camera, args.binning)
    coeffs = _coeff_source(args, config, params, camera, rec)
    if args.max_windows is not None and args.max_windows < 1:
        raise InputError.option("--max-windows", f"must be >= 1, not {args.max_windows}")
    dump = Path(args.dump) if args.dump else None
    if dump is not None:
        try:
            dump.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{dump}: cannot create the folder ({e.strerror})") from None
    rows = []

    def on_window(r: RunWindow) -> None:
        w = r.window
        dets = r.detections
        row = {"index": w.index, "t_start_us": int(r.t_start_us),
               "events": int(w.status.get("events_in", 0)),
               "mask_pixels": int(w.status.get("mask_pixels", 0)),
               "pixels_received": int(w.pixels.shape[0]), "truncated": bool(w.truncated),
               "clustered": dets is not None,
               "detections": [{"center": [int(d.center[0]), int(d.center[1])],
                               "bbox": [int(v) for v in d.bbox], "pixels": int(d.pixels)}
                              for d in (dets or [])]}
        rows.append(row)
        if dump is not None:
            np.savez_compressed(dump / f"window_{w.index:05d}.npz",
                                mask=w.mask(config.acc_height, config.acc_width),
                                pixels=w.pixels)
        if not args.quiet:
            text = "; ".join(f"centre ({d.center[0]},{d.center[1]}) box "
                             f"[{d.bbox[0]},{d.bbox[1]}..{d.bbox[2]},{d.bbox[3]}]"
                             for d in (dets or []))
            flags = (" (mask truncated)" if w.truncated else "") + (
                " (not clustered: host behind)" if dets is None else "")
            print(f"window {w.index:5d} {r.t_start_us / 1000:10.3f} ms {row['events']:7d} ev "
                  f"{len(dets or [])} obstacle(s){': ' + text if text else ''}{flags}",
                  flush=True)

    port = _open_port(args.port, args.baud)
    try:
        session = BoardSession(port, config, coeffs, params=params,
                               cluster_method=args.cluster, ahead=args.ahead,
                               start_timeout=args.start_timeout,
                               idle_timeout=args.idle_timeout, max_windows=args.max_windows,
                               on_window=on_window)
        summary = session.run()
    finally:
        port.close()
    b = summary["board"]
    print(f"summary: {summary['windows']} windows, {summary['detections']} detections, "
          f"{summary['windows_truncated']} truncated masks, {summary['windows_unclustered']} "
          f"unclustered, {b.get('words_lost', 0)} sensor words lost, "
          f"{b.get('rx_errors', 0) + summary['link_errors']} link errors, "
          f"{summary['seconds']} s")
    if args.json:
        doc = {"port": args.port, "config": {"name": config.name, "width": config.width,
                                             "height": config.height,
                                             "window_us": config.window_us,
                                             "fingerprint": f"{session.fmt.fingerprint:08x}"},
               "windows": sorted(rows, key=lambda r: r["index"]), "summary": summary}
        write_json(args.json, doc)
    return 0
