"""ROS bags (ROS 1 ``.bag`` files and ROS 2 bag folders) through the ``rosbags`` package.

Event cameras on robots are recorded with their ROS drivers, and most public event datasets
with an IMU are ROS bags: the DAVIS driver of ``rpg_dvs_ros`` (``dvs_msgs/EventArray``,
``sensor_msgs/Imu``, ``sensor_msgs/CameraInfo``), among them the Extreme Event Dataset of
Mitrokhin et al. 2018 whose DAVIS240B quadrotor sequences the dissertation starts from (section
4.1.2), and Prophesee's ROS driver (``prophesee_event_msgs/EventArray``, the same layout). The
current drivers of the ros-event-camera project (``metavision_driver`` for Prophesee cameras,
``libcaer_driver`` for DAVIS / DVXplorer) publish ``event_camera_msgs/EventPacket`` instead.

* **Events**: one topic of type ``dvs_msgs/EventArray``, ``prophesee_event_msgs/EventArray``
  or ``event_camera_msgs/EventPacket`` (``topic=`` chooses; by default the only one, or the
  first in name order when the bag holds several, e.g. a stereo rig's left camera).
* **EventArray** messages are ``Header header, uint32 height, uint32 width, Event[] events``
  with ``Event = uint16 x, uint16 y, time ts, bool polarity``;
  ``t`` = ``ts.sec * 1e6 + ts.nsec // 1000`` (integer microseconds on the ROS clock, not
  shifted; DAVIS drivers stamp whole microseconds, so nothing is lost), ``x`` column, ``y``
  row, polarity true -> 1. ROS 1 messages are decoded with NumPy from their serialised bytes
  (13 packed bytes an event: about 100 times faster than deserialising objects); the message
  length is checked against its event count, so a different ``Event`` layout is an error, not
  garbage. ROS 2 messages (little-endian CDR: 13 bytes for the first event, then 16 with the
  alignment padding) are decoded the same way; one whose length does not match that layout
  (big-endian CDR, another ``Event``) goes through ``rosbags``' deserialiser.
  Events come in bag order (message receive time); the windowing layer sorts slight disorder.
* **EventPacket** messages are ``Header header, uint32 height, uint32 width, uint64 seq,
  uint64 time_base, string encoding, bool is_bigendian, uint8[] events``: the events are one
  encoded byte buffer. The fields are read with NumPy from the serialised bytes (ROS 1 packed;
  ROS 2 CDR of either byte order, with its alignment; a ROS 2 message that does not parse goes
  through ``rosbags``' deserialiser). Encodings read:

  - ``evt3``: Prophesee EVT 3.0 words (16-bit little-endian) exactly as the Metavision SDK
    delivers them; ``metavision_driver`` copies the SDK's raw buffers one after the other into
    the packets, so the packets of a topic are one continuous EVT 3.0 stream, split anywhere
    between words (also inside a vector or between TIME_HIGH and TIME_LOW). They are decoded
    by :func:`~evcollide.host.readers.evt.decode_evt3_indexed` with its state carried from
    packet to packet (the C++ decoder of ``event_camera_codecs`` likewise keeps one decoder,
    with its time, row and vector base, per topic), several packets at a time: the events are
    those of the concatenated payloads, whatever the split. ``time_base`` is unused for evt3
    (the driver writes 0) and ``is_bigendian`` is ignored (EVT 3.0 is little-endian). All of
    evt.py's rules hold: nothing before the first TIME_HIGH, trigger (EXT_TRIGGER) and other
    non-CD words skipped and counted in ``counters``.
  - ``mono``: 8 bytes an event, a 64-bit word in the byte order of ``is_bigendian``: bit 63
    polarity (1 = ON), bits 48..62 y, bits 32..47 x, bits 0..31 ``dt`` in nanoseconds.
  - ``libcaer_cmp`` (``libcaer_driver``'s default): 16-bit little-endian tokens, the code in
    bits 15..12: TIME_HIGH (0) sets the time offset's bits 23..12 to bits 11..0, TIME_LOW (1)
    its bits 11..0 (each leaves the other half alone; both are 0 at the start of every
    packet); ADDR_X (2) sets the column x = bits 10..0; ADDR_Y (3) emits one event at the current
    column, row bits 10..0, polarity bit 11; VECT_BASE_Y (4) sets the vector base row (bits
    10..0) and the vector polarity (bit 11); VECT_8 (5) emits an event at row base + i for
    each set bit i of bits 7..0 (in increasing i), then moves the base 8 rows on (a VECT_8
    with no bit set only moves it). The column, base row and vector polarity carry over from
    packet to packet (0 before any token), as in the codec's one decoder per topic. All
    events of a packet's tokens come in token order; an event outside the packet's ``width``
    x ``height`` is dropped (the codec's sanity check) and counted in ``outside_frame``. A
    word of code 6..15 is an error (no encoder writes one; the codec's decoder would skip it
    silently, its summary refuses it); ``is_bigendian`` is ignored.
  - ``libcaer``: libcaer's own polarity events as the driver copies them, 8 bytes each
    (little-endian): a 32-bit data word (bit 1 polarity, 1 = ON; bits 2..16 y; bits 17..31
    x; bit 0, libcaer's valid mark, is ignored, as the codec ignores it) and a 32-bit time
    stamp in microseconds, the low 31 bits of the camera clock; a time stamp smaller than the
    one before it in the same packet counts one 2**31 us rollover. A negative time stamp is
    an error.

  Time. For ``evt3`` and ``mono``, the rule of the ros-event-camera tools, so that a
  ``sensor_msgs/Imu`` stamped on the ROS clock lines up as it does for EventArray bags (the
  sensor clock itself never reaches ``t``); ``header.stamp`` is the host's ROS time when the
  packet's first data arrived:

  - ``evt3``: per packet, ``t = stamp_us + (s - s0)``, where ``s`` is the event's decoded
    sensor time (microseconds, 24-bit wraps counted across the whole topic), ``s0`` that of the
    packet's first CD event and ``stamp_us = stamp.sec * 1e6 + stamp.nsec // 1000``. This is
    what ``event_camera_tools``' republish node computes when it turns packets decoded by
    ``event_camera_codecs`` into ``dvs_msgs`` (it takes ``s0`` from the first CD or trigger
    event; triggers are not decoded here), and what ``metavision_driver`` did itself for its
    ``dvs_msgs`` output: the offset between sensor and ROS time is held constant within a
    message. Host jitter of ``header.stamp`` can put the first events of a packet slightly
    before the last ones of the previous packet; the windowing layer sorts that.
  - ``mono``: ``t = (stamp_ns + dt) // 1000`` with ``stamp_ns = stamp.sec * 1e9 + stamp.nsec``,
    the "best estimate ROS time" of the ``event_camera_msgs`` README (``time_base + dt`` would
    be the sensor time).

  For ``libcaer_cmp`` and ``libcaer``, sensor time, as the ``libcaer_driver`` README ("About
  time stamps") defines it and the codec decodes it: ``t = (time_base + 1000 * s) // 1000 =
  time_base // 1000 + s``, ``time_base`` in nanoseconds, ``s`` the event's offset in
  microseconds (libcaer_cmp: ``TIME_HIGH * 4096 + TIME_LOW`` of its packet; libcaer: the time
  stamp plus ``2**31`` per rollover). The driver writes as ``time_base`` its host time at the
  last camera time-stamp reset plus the camera clock of the message's first event (libcaer:
  only the camera clock's bits from 31 up), so ``t`` is that host time plus the camera clock,
  the clock of the same driver's ``sensor_msgs/Imu`` and image stamps. ``header.stamp`` (host
  arrival time of the message's first libcaer packet) is not used. The driver resets the
  camera clock ``time_reset_delay`` (2 s) after it starts and takes the host time then (until
  then the host part is 0, so ``t`` is near 1970): a reset shows as a jump of ``time_base``,
  and ``t`` follows it as written.

  Other encodings (``trigger``, ...) are refused with a message naming the encoding, topic
  and message. Frame size: the first packet's ``width`` and ``height``. Sources:
  ``event_camera_msgs`` (msg/EventPacket.msg and README.md, encodings),
  ``event_camera_codecs`` (evt3_decoder.h, mono_decoder.h, libcaer_cmp_decoder.h,
  libcaer_cmp_types.h, libcaer_decoder.h, decoder.h, decoder_factory.h),
  ``event_camera_tools`` (message_maker.h, republish), ``event_camera_py`` (README, "About
  timestamps"; decoder.h), ``metavision_driver`` (rawDataCallback) and ``libcaer_driver``
  (README "About time stamps", driver.cpp, message_converter.cpp, compression_tokens.hpp),
  all under https://github.com/ros-event-camera.
* **Origin** of an event: its 0-based index among the topic's events (``file: event N``).
* **Frame size**: the first event message with non-zero ``width`` and ``height``, else the
  first ``sensor_msgs/CameraInfo``.
* **IMU** (``imu()``): the first ``sensor_msgs/Imu`` topic (one whose name holds ``imu``
  first): ``header.stamp`` in microseconds (nanoseconds rounded down), ``angular_velocity`` in
  rad/s as stored (the IMU's own frame), ``linear_acceleration`` converted from m/s^2 to g
  (the unit of the AEDAT4 reader's accelerometer).
* **Camera** (``camera()``): the first ``sensor_msgs/CameraInfo``: width, height, ``K``'s fx,
  fy, cx, cy, and ``D`` as the distortion when the model is ``plumb_bob`` (k1 k2 p1 p2 k3, the
  order of RPG's calib.txt). Without CameraInfo, the frame size alone.

Bad input (a truncated or corrupt bag, no event topic, a message whose length does not match
its events, an EventPacket whose payload is cut, not whole words or records of its encoding,
holds a libcaer_cmp word of an unknown code or a negative libcaer time stamp, or is of an
encoding not read): :class:`~evcollide.host.errors.InputError` naming the bag, and the topic
and message where it lies, after the events before it have been yielded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from evcollide.golden.types import EVENT_DTYPE, Camera, Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.base import (DEFAULT_CHUNK_EVENTS, STANDARD_GRAVITY, EventChunk,
                                         Recording, reason)
from evcollide.host.readers.evt import DecodeCounters, Evt3State, decode_evt3_indexed

__all__ = ["ROSBAG1_MAGIC", "EVENT_MSGTYPES", "ARRAY_MSGTYPES", "PACKET_MSGTYPE",
           "PACKET_ENCODINGS", "RosbagRecording", "is_rosbag"]

ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
#: Event array types (both ``Header, height, width, Event[]`` with the same Event).
ARRAY_MSGTYPES = ("dvs_msgs/msg/EventArray", "prophesee_event_msgs/msg/EventArray")
#: The ros-event-camera drivers' packet of encoded events.
PACKET_MSGTYPE = "event_camera_msgs/msg/EventPacket"
#: Event message types read.
EVENT_MSGTYPES = ARRAY_MSGTYPES + (PACKET_MSGTYPE,)
#: ``EventPacket.encoding`` values decoded (see the module docstring).
PACKET_ENCODINGS = ("evt3", "mono", "libcaer_cmp", "libcaer")
# Payload unit of each encoding: bytes, and what the unit is called in errors.
_PAYLOAD_UNITS = {"evt3": (2, "16-bit EVT 3.0 words"), "mono": (8, "8-byte mono events"),
                  "libcaer_cmp": (2, "16-bit libcaer_cmp words"),
                  "libcaer": (8, "8-byte libcaer polarity events")}
# libcaer_cmp token codes (bits 15..12 of a word); 6..15 are not written by any encoder.
_CMP_TIME_HIGH, _CMP_TIME_LOW, _CMP_ADDR_X, _CMP_ADDR_Y, _CMP_BASE_Y, _CMP_VECT_8 = range(6)
# A libcaer polarity event: a 32-bit data word (bit 0 valid mark, bit 1 polarity, bits 2..16
# y, bits 17..31 x) and a 32-bit signed time stamp in microseconds, both little-endian.
_LIBCAER_EVENT = np.dtype([("data", "<u4"), ("ts", "<i4")])
IMU_MSGTYPE = "sensor_msgs/msg/Imu"
CAMINFO_MSGTYPE = "sensor_msgs/msg/CameraInfo"

# A ROS 1 dvs_msgs/Event as serialised: packed little-endian, 13 bytes.
_ROS1_EVENT = np.dtype([("x", "<u2"), ("y", "<u2"), ("sec", "<u4"), ("nsec", "<u4"),
                        ("p", "u1")])

# A ROS 2 (CDR, little-endian) dvs_msgs/Event after the first of its sequence: x and y, two
# bytes of padding (the time's 4-byte alignment), sec, nanosec, polarity, one byte of padding
# (the next x's 2-byte alignment): 16 bytes. The first element starts 4-aligned and has no
# padding before its time (13 bytes).
_ROS2_EVENT = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                        "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                        "offsets": [0, 2, 6, 10, 14], "itemsize": 16})
_ROS2_FIRST = np.dtype([("x", "<u2"), ("y", "<u2"), ("sec", "<u4"), ("nsec", "<u4"),
                        ("p", "u1")])

# Definitions registered for ROS 2 bags, whose standard type store lacks the event packages.
_EVENT_MSG = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
_ARRAY_MSG = "std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"
# event_camera_msgs/EventPacket (the same definition for ROS 1 and ROS 2).
_PACKET_MSG = ("std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\n"
               "uint64 time_base\nstring encoding\nbool is_bigendian\nuint8[] events\n")
# Payload bytes decoded at once: consecutive packets of one encoding are joined up to this.
_BATCH_BYTES = 1 << 22


class _CmpState(NamedTuple):
    """libcaer_cmp decoder state carried from packet to packet (the time is not: it restarts
    at 0 in every packet): the column of the last ADDR_X, the vector base row (already
    advanced 8 rows past each VECT_8 since its VECT_BASE_Y) and the vector polarity."""

    x: int = 0
    base_y: int = 0
    polarity: int = 0


class _Packet(NamedTuple):
    """The fields of one EventPacket that the reader uses; ``events``: the payload bytes."""

    stamp_sec: int
    stamp_nsec: int
    height: int
    width: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: memoryview


def is_rosbag(path: str | Path) -> bool:
    """A ROS 1 bag file (its ``#ROSBAG V2.0`` magic) or a ROS 2 bag folder (``metadata.yaml``)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    try:
        with open(path, "rb") as f:
            return f.read(len(ROSBAG1_MAGIC)) == ROSBAG1_MAGIC
    except OSError:
        return False


def _ros2_events(raw: bytes):
    """``(events, height, width)`` of a little-endian CDR event array decoded with NumPy, or
    None when the bytes are not that layout (big-endian, or a length that does not match its
    count: the caller then uses rosbags' deserialiser)."""
    if len(raw) < 4 or raw[:4] != b"\x00\x01\x00\x00":          # CDR, little-endian
        return None
    body = memoryview(raw)[4:]
    try:
        strlen = int(np.frombuffer(body, "<u4", 1, 8)[0])
        off = 12 + strlen
        off += -off % 4
        height, width, n = (int(v) for v in np.frombuffer(body, "<u4", 3, off))
    except ValueError:
        return None
    off += 12
    if len(body) != off + (13 + 16 * (n - 1) if n else 0):
        return None
    ev = np.empty(n, dtype=EVENT_DTYPE)
    if n:
        first = np.frombuffer(body, _ROS2_FIRST, 1, off)
        # the last event has no trailing pad byte: one is added for the 16-byte view
        rest = (np.frombuffer(bytes(body[off + 14:]) + b"\0", _ROS2_EVENT, n - 1)
                if n > 1 else first[:0])
        for name in ("x", "y"):
            ev[name][:1], ev[name][1:] = first[name], rest[name]
        ev["t"][:1] = _us(first["sec"], first["nsec"])
        ev["t"][1:] = _us(rest["sec"], rest["nsec"])
        ev["p"][:1], ev["p"][1:] = first["p"] != 0, rest["p"] != 0
    return ev, height, width


def _us(sec, nsec) -> np.ndarray:
    return np.asarray(sec, dtype=np.int64) * 1_000_000 + np.asarray(nsec, dtype=np.int64) // 1000


def _last_index(mask: np.ndarray) -> np.ndarray:
    """For every position, the index of the last True of ``mask`` at or before it, -1 if none."""
    return np.maximum.accumulate(np.where(mask, np.arange(mask.shape[0]), -1))


def _libcaer_cmp_events(w: np.ndarray, nwords: np.ndarray, base_us: np.ndarray,
                        width: np.ndarray, height: np.ndarray, state: _CmpState
                        ) -> tuple[np.ndarray, _CmpState, int]:
    """Events of consecutive libcaer_cmp packets (their 16-bit words ``w`` joined; ``nwords``
    words each), vectorised: ``(events, state after, events dropped outside the frame)``.
    ``base_us``: each packet's ``time_base // 1000``; ``width`` / ``height``: its frame (the
    codec's sanity check drops events outside it). Codes above 5 must have been refused."""
    n = w.shape[0]
    npk = nwords.shape[0]
    code = (w >> 12).astype(np.int8)
    pk_word = np.repeat(np.arange(npk), nwords)            # packet of each word
    first = (np.cumsum(nwords) - nwords)[pk_word]          # first word of that packet
    hi_at = _last_index(code == _CMP_TIME_HIGH)
    lo_at = _last_index(code == _CMP_TIME_LOW)
    x_at = _last_index(code == _CMP_ADDR_X)
    base_at = _last_index(code == _CMP_BASE_Y)
    n8 = np.cumsum(code == _CMP_VECT_8)                    # VECT_8 words up to here, inclusive
    body = (w & 0x0FFF).astype(np.int64)

    rows = np.flatnonzero((code == _CMP_ADDR_Y) | (code == _CMP_VECT_8))
    vec = code[rows] == _CMP_VECT_8
    # time: the last TIME_HIGH / TIME_LOW of the row's own packet, 0 before the first one
    hi = np.where(hi_at[rows] >= first[rows], body[hi_at[rows]], 0)
    lo = np.where(lo_at[rows] >= first[rows], body[lo_at[rows]], 0)
    pk = pk_word[rows]
    t_row = base_us[pk] + (hi << 12) + lo
    xa = x_at[rows]
    x_row = np.where(xa >= 0, body[xa] & 0x7FF, state.x)
    # single events: their own row and polarity; VECT_8: 8 rows from the base, which has
    # moved 8 rows for each VECT_8 since its VECT_BASE_Y (or since the carried-in state)
    ba = base_at[rows]
    has_base = ba >= 0
    base = np.where(has_base, body[ba] & 0x7FF, state.base_y)
    steps = n8[rows] - 1 - np.where(has_base, n8[ba], 0)
    y_row = np.where(vec, base + 8 * steps, body[rows] & 0x7FF)
    p_row = np.where(vec, np.where(has_base, body[ba] >> 11, state.polarity), body[rows] >> 11)
    bits = np.where(vec, w[rows] & 0xFF, 1).astype(np.uint8)
    r, b = np.nonzero(np.unpackbits(bits[:, None], axis=1, bitorder="little"))
    ev = np.empty(r.shape[0], dtype=EVENT_DTYPE)
    ev["t"] = t_row[r]
    x = x_row[r]
    y = (y_row[r] + b) & 0xFFFF
    keep = (x < width[pk[r]]) & (y < height[pk[r]])
    ev["x"], ev["y"], ev["p"] = x, y, p_row[r]
    if n:                                                  # the state after the last word
        col = int(body[x_at[-1]] & 0x7FF) if x_at[-1] >= 0 else state.x
        lb = int(base_at[-1])
        if lb >= 0:
            row, pol = int(body[lb] & 0x7FF) + 8 * int(n8[-1] - n8[lb]), int(body[lb] >> 11)
        else:
            row, pol = state.base_y + 8 * int(n8[-1]), state.polarity
        state = _CmpState(col, row & 0xFFFF, pol)
    return ev[keep], state, int(keep.shape[0] - np.count_nonzero(keep))


def _libcaer_events(raw: bytes, nrec: np.ndarray, base_us: np.ndarray) -> np.ndarray:
    """Events of consecutive libcaer packets (their 8-byte records joined; ``nrec`` each):
    time = ``base_us`` of the packet + the 31-bit time stamp + 2**31 us for every step back of
    the time stamp since the packet's first record."""
    a = np.frombuffer(raw, _LIBCAER_EVENT)
    pk = np.repeat(np.arange(nrec.shape[0]), nrec)
    ts = a["ts"].astype(np.int64)
    back = np.zeros(ts.shape[0], dtype=np.int64)
    back[1:] = ts[1:] < ts[:-1]
    starts = (np.cumsum(nrec) - nrec)[pk]
    wraps = np.cumsum(back)
    wraps -= wraps[starts]              # counted from each packet's first record, not before
    d = a["data"]
    ev = np.empty(a.shape[0], dtype=EVENT_DTYPE)
    ev["t"] = base_us[pk] + ts + (wraps << 31)
    ev["x"] = (d >> 17) & 0x7FFF
    ev["y"] = (d >> 2) & 0x7FFF
    ev["p"] = (d >> 1) & 1
    return ev


class _Cursor:
    """Reads the fields of a serialised message in order; a field past the end raises
    ValueError with the byte offset and the field's name. ``aligned`` (CDR): primitives are
    aligned to their size, counted from ``base``, the first byte after the encapsulation
    header."""

    def __init__(self, raw, order: str, base: int = 0, aligned: bool = False):
        self.buf = memoryview(raw).cast("B")
        self.order, self.base, self.aligned = order, base, aligned
        self.off = base

    def _take(self, size: int, name: str, align: bool = True) -> memoryview:
        """``size`` bytes; a primitive of 2, 4 or 8 bytes first aligned to its size (CDR),
        byte content (``align`` False) never."""
        if align and self.aligned and size in (2, 4, 8):
            self.off += -(self.off - self.base) % size
        end = self.off + size
        if end > len(self.buf):
            raise ValueError(f"truncated at byte {len(self.buf)}, inside {name} "
                             f"(bytes {self.off}..{end - 1})")
        out = self.buf[self.off:end]
        self.off = end
        return out

    def uint(self, size: int, name: str) -> int:
        return int.from_bytes(self._take(size, name), "little" if self.order == "<" else "big")

    def sint32(self, name: str) -> int:
        return int.from_bytes(self._take(4, name), "little" if self.order == "<" else "big",
                              signed=True)

    def string(self, name: str, nul: bool) -> str:
        n = self.uint(4, f"the length of {name}")
        b = bytes(self._take(n, name, align=False)) if n else b""
        if nul and b.endswith(b"\0"):
            b = b[:-1]
        return b.decode("utf-8", "replace")

    def array(self, name: str) -> memoryview:
        n = self.uint(4, f"the length of {name}")
        if self.off + n > len(self.buf):
            raise ValueError(f"truncated {name}: declares {n} bytes, "
                             f"{len(self.buf) - self.off} present")
        return self._take(n, name, align=False)


def _packet_ros1(raw) -> _Packet:
    """An EventPacket from its ROS 1 serialisation (packed little-endian, no padding, nothing
    after the events); ValueError naming the fault."""
    c = _Cursor(raw, "<")
    c.uint(4, "header.seq")
    sec, nsec = c.uint(4, "header.stamp"), c.uint(4, "header.stamp")
    return _packet_rest(c, sec, nsec, nul=False, slack=0)


def _packet_rest(c: _Cursor, sec: int, nsec: int, nul: bool, slack: int) -> _Packet:
    """The fields after ``header.stamp``; ``nul``: strings end in a NUL (CDR); ``slack``:
    bytes of padding allowed after the events."""
    c.string("header.frame_id", nul=nul)
    height, width = c.uint(4, "height"), c.uint(4, "width")
    c.uint(8, "seq")
    time_base = c.uint(8, "time_base")
    encoding = c.string("encoding", nul=nul)
    big = c.uint(1, "is_bigendian") != 0
    events = c.array("events")
    if len(c.buf) - c.off > slack:
        raise ValueError(f"{len(c.buf) - c.off} bytes after the events array")
    return _Packet(sec, nsec, height, width, time_base, encoding, big, events)


def _packet_ros2(raw) -> _Packet:
    """An EventPacket from its ROS 2 serialisation (CDR: a 4-byte encapsulation header, then
    the fields aligned to their size from there; either byte order; up to 3 bytes of padding
    after the events); ValueError naming the fault."""
    head = bytes(memoryview(raw).cast("B")[:4])
    if len(head) < 4 or head[0] != 0 or head[1] not in (0, 1):
        raise ValueError(f"not plain CDR (encapsulation header {head.hex(' ')})")
    c = _Cursor(raw, "<" if head[1] == 1 else ">", base=4, aligned=True)
    sec, nsec = c.sint32("header.stamp"), c.uint(4, "header.stamp")
    return _packet_rest(c, sec, nsec, nul=True, slack=3)


class RosbagRecording(Recording):
    """A ROS 1 bag file or ROS 2 bag folder (see the module docstring). ``topic``: the event
    topic to read (default: the only one, else the first in name order)."""

    format = "rosbag"
    origin_kind = "event"

    def __init__(self, path: str | Path, topic: str | None = None):
        super().__init__(path)
        self.ros2 = self.path.is_dir()
        if not is_rosbag(self.path):
            raise InputError(f"{self.path}: not a ROS bag (no '#ROSBAG V2.0' magic, no "
                             f"metadata.yaml)")
        with self._reader() as r:
            conns = list(r.connections)
        self.topics = {c.topic: c.msgtype for c in conns}
        events = sorted({c.topic for c in conns if c.msgtype in EVENT_MSGTYPES})
        if topic is not None:
            if topic not in self.topics:
                raise InputError(f"{self.path}: no topic {topic!r}; topics: "
                                 f"{self._topic_list()}")
            if self.topics[topic] not in EVENT_MSGTYPES:
                raise InputError(f"{self.path}: topic {topic!r} is {self.topics[topic]}, not "
                                 f"an event topic ({', '.join(EVENT_MSGTYPES)})")
            self.topic = topic
        elif events:
            self.topic = events[0]
        else:
            raise InputError(f"{self.path}: no event topic ({', '.join(EVENT_MSGTYPES)}); "
                             f"topics: {self._topic_list()}")
        self.event_topics = events
        self.packets = self.topics[self.topic] == PACKET_MSGTYPE
        #: EVT 3.0 decoder counters of the last ``chunks()`` pass (EventPacket evt3 topics).
        self.counters = DecodeCounters()
        #: libcaer_cmp events of the last ``chunks()`` pass dropped for lying outside their
        #: packet's ``width`` x ``height`` (the codec's sanity check).
        self.outside_frame = 0
        self._imu: Imu | None = None
        self._camera_info = None
        self._typestore = None
        self.width, self.height = self._frame_size()

    # ------------------------------------------------------------------ rosbags plumbing

    def _topic_list(self) -> str:
        return ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items())) or "none"

    def _reader(self):
        """An open-able rosbags reader of the bag; its errors become InputError."""
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2
        try:
            return _Guarded(self.path, Reader2(self.path) if self.ros2 else Reader1(self.path))
        except Exception as e:                 # rosbags' ReaderError and friends
            raise InputError(f"{self.path}: cannot read ROS bag ({reason(e)})") from None

    def _store(self):
        """The type store for deserialising (standard ROS types plus the event packages)."""
        if self._typestore is None:
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore
            store = get_typestore(Stores.ROS2_HUMBLE if self.ros2 else Stores.ROS1_NOETIC)
            add = {}
            for mt in ARRAY_MSGTYPES:
                pkg = mt.split("/")[0]
                add.update(get_types_from_msg(_EVENT_MSG, f"{pkg}/msg/Event"))
                add.update(get_types_from_msg(_ARRAY_MSG.format(pkg=pkg), mt))
            add.update(get_types_from_msg(_PACKET_MSG, PACKET_MSGTYPE))
            store.register(add)
            self._typestore = store
        return self._typestore

    def _deserialize(self, raw: bytes, msgtype: str):
        store = self._store()
        return (store.deserialize_cdr(raw, msgtype) if self.ros2
                else store.deserialize_ros1(raw, msgtype))

    def _messages(self, topic: str) -> Iterator[tuple[int, bytes]]:
        """``(index, raw bytes)`` of the topic's messages in bag order."""
        with self._reader() as r:
            conns = [c for c in r.connections if c.topic == topic]
            it = r.messages(connections=conns)
            index = 0
            try:
                while True:
                    try:
                        _, _, raw = next(it)
                    except StopIteration:
                        return
                    except Exception as e:
                        raise InputError(f"{self.path}: {topic} message {index}: cannot read "
                                         f"({reason(e)})") from None
                    yield index, raw
                    index += 1
            finally:
                # rosbags' message iterator first (a ROS 2 sqlite3 reader cannot be closed
                # while its query is open), then the reader
                close = getattr(it, "close", None)
                if close is not None:
                    close()

    # ------------------------------------------------------------------ events

    def _decode_ros1(self, raw: bytes, index: int) -> tuple[np.ndarray, int, int]:
        """Events, height and width of one serialised ROS 1 event array."""
        where = f"{self.path}: {self.topic} message {index}"
        try:
            frame_len = int(np.frombuffer(raw, "<u4", 1, 12)[0])
            off = 16 + frame_len
            height, width, n = (int(v) for v in np.frombuffer(raw, "<u4", 3, off))
        except ValueError:
            raise InputError(f"{where}: truncated event array ({len(raw)} bytes)") from None
        off += 12
        if len(raw) != off + n * _ROS1_EVENT.itemsize:
            raise InputError(f"{where}: {len(raw)} bytes do not hold {n} events of "
                             f"{_ROS1_EVENT.itemsize} bytes (not a dvs_msgs/Event array)")
        a = np.frombuffer(raw, _ROS1_EVENT, n, off)
        ev = np.empty(n, dtype=EVENT_DTYPE)
        ev["t"] = _us(a["sec"], a["nsec"])
        ev["x"] = a["x"]
        ev["y"] = a["y"]
        ev["p"] = a["p"] != 0
        return ev, height, width

    def _decode_ros2(self, raw: bytes, index: int) -> tuple[np.ndarray, int, int]:
        fast = _ros2_events(raw)
        if fast is not None:
            return fast
        try:
            m = self._deserialize(raw, self.topics[self.topic])
        except Exception as e:
            raise InputError(f"{self.path}: {self.topic} message {index}: cannot decode "
                             f"({reason(e)})") from None
        es = m.events
        ev = np.empty(len(es), dtype=EVENT_DTYPE)
        ev["t"] = _us([e.ts.sec for e in es], [e.ts.nanosec for e in es])
        ev["x"] = [e.x for e in es]
        ev["y"] = [e.y for e in es]
        ev["p"] = [bool(e.polarity) for e in es]
        return ev, int(m.height), int(m.width)

    def _arrays(self) -> Iterator[tuple[np.ndarray, int, int]]:
        decode = self._decode_ros2 if self.ros2 else self._decode_ros1
        for index, raw in self._messages(self.topic):
            yield decode(raw, index)

    # ------------------------------------------------------------------ event packets

    def _packet(self, raw, index: int) -> _Packet:
        """The fields of one serialised EventPacket, its encoding and payload length checked;
        InputError naming the message."""
        where = f"{self.path}: {self.topic} message {index}"
        try:
            pkt = _packet_ros2(raw) if self.ros2 else _packet_ros1(raw)
        except ValueError as e:
            pkt = self._packet_deserialized(raw) if self.ros2 else None
            if pkt is None:
                raise InputError(f"{where}: {e} (not an event_camera_msgs/EventPacket)"
                                 ) from None
        if pkt.encoding not in PACKET_ENCODINGS:
            raise InputError(f"{where}: encoding {pkt.encoding!r} is not supported "
                             f"(supported: {', '.join(PACKET_ENCODINGS)})")
        size, what = _PAYLOAD_UNITS[pkt.encoding]
        if len(pkt.events) % size:
            raise InputError(f"{where}: {pkt.encoding} payload of {len(pkt.events)} bytes is "
                             f"not a whole number of {what} (truncated)")
        if pkt.encoding == "libcaer_cmp":
            w = np.frombuffer(pkt.events, "<u2")
            bad = np.flatnonzero(w > 0x5FFF)
            if bad.shape[0]:
                i = int(bad[0])
                raise InputError(f"{where}: libcaer_cmp word {i} (0x{int(w[i]):04X}) has code "
                                 f"{int(w[i]) >> 12}, not a libcaer_cmp token (codes 0-5)")
        elif pkt.encoding == "libcaer":
            ts = np.frombuffer(pkt.events, _LIBCAER_EVENT)["ts"]
            bad = np.flatnonzero(ts < 0)
            if bad.shape[0]:
                i = int(bad[0])
                raise InputError(f"{where}: libcaer event {i} has the negative time stamp "
                                 f"{int(ts[i])} (not a libcaer polarity event)")
        return pkt

    def _packet_deserialized(self, raw) -> _Packet | None:
        """rosbags' reading of a ROS 2 EventPacket that the NumPy parser refused, or None."""
        try:
            m = self._deserialize(bytes(raw), PACKET_MSGTYPE)
        except Exception:
            return None
        events = memoryview(np.asarray(m.events, dtype=np.uint8).tobytes())
        return _Packet(int(m.header.stamp.sec), int(m.header.stamp.nanosec), int(m.height),
                       int(m.width), int(m.time_base), str(m.encoding), bool(m.is_bigendian),
                       events)

    def _decode_packets(self, batch: list[_Packet], state: tuple[Evt3State, _CmpState]
                        ) -> tuple[np.ndarray, tuple[Evt3State, _CmpState]]:
        """Events of consecutive packets of one encoding (and, for mono, one byte order), with
        the ROS-time mapping of the module docstring; ``state``: the EVT 3.0 and libcaer_cmp
        decoders' states, carried in from the packets before."""
        evt3_state, cmp_state = state
        enc = batch[0].encoding
        nbytes = np.array([len(p.events) for p in batch], dtype=np.int64)
        joined = b"".join(p.events for p in batch)
        if enc in ("libcaer_cmp", "libcaer"):
            base_us = np.array([p.time_base // 1000 for p in batch], dtype=np.int64)
            if enc == "libcaer":
                return _libcaer_events(joined, nbytes // 8, base_us), state
            ev, cmp_state, dropped = _libcaer_cmp_events(
                np.frombuffer(joined, "<u2"), nbytes // 2, base_us,
                np.array([p.width for p in batch], dtype=np.int64),
                np.array([p.height for p in batch], dtype=np.int64), cmp_state)
            self.outside_frame += dropped
            return ev, (evt3_state, cmp_state)
        sec = np.array([p.stamp_sec for p in batch], dtype=np.int64)
        nsec = np.array([p.stamp_nsec for p in batch], dtype=np.int64)
        if enc == "evt3":
            nwords = nbytes // 2
            starts = np.cumsum(nwords) - nwords           # first word of each packet
            ev, wi, evt3_state, cnt = decode_evt3_indexed(np.frombuffer(joined, "<u2"),
                                                          evt3_state)
            self.counters = self.counters + cnt
            if ev.shape[0]:
                pk = np.searchsorted(starts, wi, side="right") - 1   # packet of each event
                first = np.empty(pk.shape[0], dtype=bool)
                first[0] = True
                first[1:] = pk[1:] != pk[:-1]             # each packet's first CD event
                s0 = ev["t"][first][np.cumsum(first) - 1]
                ev["t"] = _us(sec, nsec)[pk] + (ev["t"] - s0)
            return ev, (evt3_state, cmp_state)
        w = np.frombuffer(joined, ">u8" if batch[0].is_bigendian else "<u8")
        pk = np.repeat(np.arange(len(batch)), nbytes // 8)
        ev = np.empty(w.shape[0], dtype=EVENT_DTYPE)
        ev["t"] = ((sec * 1_000_000_000 + nsec)[pk] + (w & 0xFFFFFFFF).astype(np.int64)) // 1000
        ev["x"] = (w >> 32) & 0xFFFF
        ev["y"] = (w >> 48) & 0x7FFF
        ev["p"] = w >> 63
        return ev, state

    def _packet_arrays(self) -> Iterator[np.ndarray]:
        """Events of the topic's EventPacket messages in bag order, decoded about
        ``_BATCH_BYTES`` of consecutive packets at a time; a bad message ends the stream with
        its InputError after the events of the packets before it."""
        self.counters = DecodeCounters()
        self.outside_frame = 0
        state = (Evt3State(), _CmpState())
        batch: list[_Packet] = []
        have = 0

        def key(p: _Packet):
            return p.encoding, p.encoding == "mono" and p.is_bigendian

        it = self._messages(self.topic)
        try:
            while True:
                try:
                    index, raw = next(it)
                    pkt = self._packet(raw, index)
                except StopIteration:
                    break
                except InputError:
                    if batch:
                        ev, state = self._decode_packets(batch, state)
                        yield ev
                    raise
                if batch and (have >= _BATCH_BYTES or key(pkt) != key(batch[0])):
                    ev, state = self._decode_packets(batch, state)
                    yield ev
                    batch, have = [], 0
                batch.append(pkt)
                have += len(pkt.events)
            if batch:
                yield self._decode_packets(batch, state)[0]
        finally:
            it.close()

    def _event_arrays(self) -> Iterator[np.ndarray]:
        if self.packets:
            yield from self._packet_arrays()
        else:
            for ev, _, _ in self._arrays():
                yield ev

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        n = int(chunk_events)
        if n <= 0:
            raise ValueError(f"chunk_events must be positive, not {chunk_events!r}")
        pend: list[np.ndarray] = []
        have = 0
        done = 0
        arrays = self._event_arrays()
        while True:
            try:
                ev = next(arrays)
            except StopIteration:
                break
            except InputError:
                if have:        # the events before the bad message, then its error
                    cat = np.concatenate(pend)
                    yield EventChunk(cat, np.arange(done, done + have, dtype=np.int64))
                raise
            pend.append(ev)
            have += ev.shape[0]
            while have >= n:
                cat = np.concatenate(pend) if len(pend) > 1 else pend[0]
                out, rest = cat[:n], cat[n:]
                yield EventChunk(out, np.arange(done, done + n, dtype=np.int64))
                done += n
                pend, have = ([rest] if rest.shape[0] else []), rest.shape[0]
        if have:
            cat = np.concatenate(pend)
            yield EventChunk(cat, np.arange(done, done + have, dtype=np.int64))

    def where(self, origin: int) -> str:
        return f"{self.path}: {self.topic} event {int(origin)}"

    # ------------------------------------------------------------------ frame, IMU, camera

    def _frame_size(self) -> tuple[int | None, int | None]:
        if self.packets:
            msgs = self._messages(self.topic)
            try:
                for index, raw in msgs:
                    pkt = self._packet(raw, index)  # an encoding not read fails here already
                    if pkt.height > 0 and pkt.width > 0:
                        return pkt.width, pkt.height
                    break
            finally:
                msgs.close()
        else:
            for ev, h, w in self._arrays():
                if h > 0 and w > 0:
                    return w, h
                break
        info = self._info()
        if info is not None:
            return int(info.width), int(info.height)
        return None, None

    def _first_of(self, msgtype: str, prefer: str) -> str | None:
        topics = sorted(t for t, m in self.topics.items() if m == msgtype)
        topics.sort(key=lambda t: prefer not in t.lower())
        return topics[0] if topics else None

    def _info(self):
        if self._camera_info is None:
            topic = self._first_of(CAMINFO_MSGTYPE, "camera_info")
            if topic is None:
                return None
            for index, raw in self._messages(topic):
                try:
                    self._camera_info = self._deserialize(raw, CAMINFO_MSGTYPE)
                except Exception as e:
                    raise InputError(f"{self.path}: {topic} message {index}: cannot decode "
                                     f"({reason(e)})") from None
                break
        return self._camera_info

    def camera(self) -> Camera | None:
        info = self._info()
        if info is None:
            return super().camera()
        k = np.asarray(getattr(info, "k", None) if self.ros2 else getattr(info, "K", None),
                       dtype=np.float64).reshape(-1)
        d = np.asarray(getattr(info, "d", None) if self.ros2 else getattr(info, "D", None),
                       dtype=np.float64).reshape(-1)
        w = self.width if self.width is not None else int(info.width)
        h = self.height if self.height is not None else int(info.height)
        if k.shape[0] != 9 or not k[0] > 0 or not k[4] > 0:
            return Camera(w, h)
        dist = tuple(float(v) for v in d) if (info.distortion_model == "plumb_bob"
                                               and d.shape[0] == 5 and np.any(d)) else None
        return Camera(w, h, float(k[0]), float(k[4]), float(k[2]), float(k[5]), dist)

    def imu(self) -> Imu | None:
        if self._imu is None:
            topic = self._first_of(IMU_MSGTYPE, "imu")
            if topic is None:
                return None
            t, g, a = [], [], []
            for index, raw in self._messages(topic):
                try:
                    m = self._deserialize(raw, IMU_MSGTYPE)
                except Exception as e:
                    raise InputError(f"{self.path}: {topic} message {index}: cannot decode "
                                     f"({reason(e)})") from None
                st = m.header.stamp
                t.append((st.sec, st.nanosec))
                g.append((m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z))
                a.append((m.linear_acceleration.x, m.linear_acceleration.y,
                          m.linear_acceleration.z))
            tt = np.asarray(t, dtype=np.int64).reshape(-1, 2)
            self._imu = Imu(_us(tt[:, 0], tt[:, 1]),
                            np.asarray(g, dtype=np.float64).reshape(-1, 3),
                            np.asarray(a, dtype=np.float64).reshape(-1, 3) / STANDARD_GRAVITY,
                            None, f"{self.path}: {topic}")
        return self._imu


class _Guarded:
    """A rosbags reader as a context manager whose open errors name the bag."""

    def __init__(self, path: Path, reader):
        self.path, self.reader = path, reader

    def __enter__(self):
        try:
            self.reader.open()
        except Exception as e:
            raise InputError(f"{self.path}: cannot read ROS bag ({reason(e)})") from None
        return self.reader

    def __exit__(self, *exc):
        self.reader.close()
        return False

