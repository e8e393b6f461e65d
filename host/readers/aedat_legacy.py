"""Legacy iniVation recordings: AEDAT 2.0 (jAER) and AEDAT 3.0 / 3.1 (cAER, early DV).

Streams EventChunks in file order in bounded blocks, as the other readers do. The format facts
relied on and where they come from (public documents and code, read, not copied):

[F] iniVation, "AEDAT file formats" (docs.inivation.com, file-formats pages; the same text in
    inivation-docs, "Software user guides/AEDAT_file_formats.md").
[J] jAER sources: ``eu.seebetter.ini.chips.DavisChip`` (address masks),
    ``DavisBaseCamera.DavisEventExtractor``, ``DAViSFX3HardwareInterface`` (how jAER writes
    the addresses it records), ``ch.unizh.ini.jaer.chip.retina.DVS128.Extractor``.
[L] libcaer: ``events/common.h`` (packet header), ``polarity.h``, ``imu6.h``, ``dvs128.c``.
[C] cAER ``input_common.c`` (its AEDAT 3.x file reader: source names and sizes, the AEDAT 3.0
    row flip, packet data size, the compression flag).

Common header [F]: lines starting with ``#`` and ending with CRLF (LF accepted); the first is
the version line ``#!AER-DATx.y``. Known first bytes: :data:`AEDAT2_MAGIC`,
:data:`AEDAT30_MAGIC`, :data:`AEDAT31_MAGIC` (:func:`sniff_aedat_legacy`).

AEDAT 2.0 [F, J]
    The header is the ``#`` lines up to the first line that does not start with ``#``, or up to
    and including jAER's ``#End Of ASCII Header`` line (any case and spacing), which settles a
    first event whose first byte is ``#``. Then 8-byte big-endian records ``int32 address,
    int32 timestamp`` (microseconds), one per address, in file order; ``origin`` is the byte
    offset of the record. Timestamps are 32-bit and wrap: a step back of more than 2**31 us
    from the previous record (any record, DVS or not) counts one wrap, and
    ``t = int32 + wraps * 2**32``; smaller steps back (a timestamp reset) are kept as they are.
    The address layout is the jAER chip class's, chosen from the header lines ``# AEChip:``
    (first) and ``# HardwareInterface:`` matched against DVS128 / Tmpdiff128, DAVIS240 (and
    SBret10/20/21), DAVIS346, DAVIS640 (not preceded by a letter, so CDavis640 is no DAVIS640),
    or by ``chip=``; DAVIS when neither names DVS128.

    * DAVIS: bit 31 set = APS pixel sample (bits 11-10 = 00 reset read, 01 signal read) or IMU
      word (bits 11-10 = 11): skipped. Bit 31 clear and bit 10 set = external input event:
      skipped. Else a DVS event: raw y = bits 30-22, raw x = bits 21-12, polarity = bit 11
      (1 = ON). jAER records both axes mirrored with respect to the image (top-left origin)
      convention that DV, AEDAT 3.1 and AEDAT4 use: its hardware interface stores
      ``sizeX-1-x`` and ``sizeY-1-y`` of the logic's top-left coordinates [J], and its chip
      class shows ``x = sizeX-1-raw_x``, ``y = raw_y`` with the origin at the bottom. So this
      reader returns ``x = W-1-raw_x``, ``y = H-1-raw_y`` (a top-left image, like our AEDAT4
      reader), which needs the frame size: an AEDAT 2.0 DAVIS file whose header names no known
      sensor is refused unless ``chip=`` is given. A raw address beyond the frame is an error
      naming its byte (the named sensor is then wrong). SensorsINI's v2e AEDAT 2.0 writer
      flips both axes the same way; their aedat4to2 flips only y (we follow jAER, the reader
      these files are written for). [F] says "(0, 0) in lower left" for the raw x, which is
      what jAER shows, not what it stores.
    * IMU samples are 7 consecutive words (bit 31 and bits 11-10 = 11, sample type in bits
      30-28: accel x, y, z, temperature, gyro x, y, z; a 16-bit raw value in bits 27-12) [F].
      Their scale (LSB per deg/s) is the IMU full-scale setting, which the file does not state
      in a documented field, so they are skipped and counted, and ``imu()`` is None.
    * DVS128: bit 15 (external / sync) or bit 31 (special) set: skipped. Else raw x = bits
      7-1, raw y = bits 14-8, bit 0 = 0 for ON (jAER's extractor and libcaer both invert the
      raw bit; [F]'s table says 1 = ON, which the code that reads the files contradicts).
      ``x = 127-raw_x``, ``y = 127-raw_y`` for the same reasons as DAVIS [J, L].

AEDAT 3.1 [F, L, C]
    Header lines up to and including ``#!END-HEADER``; ``#Format: RAW`` (other formats are
    refused); ``#Source <id>: <description>``: the first such line names the camera. Then
    packets: a 28-byte little-endian header ``int16 eventType, int16 eventSource,
    int32 eventSize, int32 eventTSOffset, int32 eventTSOverflow, int32 eventCapacity,
    int32 eventNumber, int32 eventValid`` and ``eventNumber * eventSize`` bytes of events (the
    size cAER's reader uses; capacity equals number in files). Bit 15 of eventType marks a
    compressed packet: refused. Packets of other sources than the camera's are skipped. Bit 0
    of an event's first word is its validity; invalid events are dropped. Full time =
    ``(eventTSOverflow << 31) | timestamp``. ``origin`` is the byte offset of the packet header.

    * POLARITY_EVENT (type 1, eventSize 8): ``uint32 data`` (bit 0 valid, bit 1 polarity ON,
      y = bits 16-2, x = bits 31-17, origin top-left), ``int32 timestamp``.
    * IMU6_EVENT (type 3, eventSize 36): ``uint32 info, int32 timestamp``, then float32
      ``accel_x, accel_y, accel_z`` (g), ``gyro_x, gyro_y, gyro_z`` (deg/s), ``temp`` (deg C):
      libcaer's struct and [F] agree that the temperature comes last. ``imu()`` returns the
      gyro as ``float64(deg/s) * (pi / 180)`` (as the AEDAT4 reader), accel kept in g.
    * Every other type (special, frame, config, IMU9, ...) is skipped and counted.
    * Frame size from the source description: DVS128 128x128, DAVIS240A/B/C 240x180, DAVIS128
      128x128, DAVIS346A/B/Cbsi 346x260, DAVIS640 640x480, DAVISHet640 320x240 (its DVS),
      DAVIS208 208x192, or ``dvsSizeX=`` / ``dvsSizeY=`` (cAER's ``File,...`` re-logged
      sources) [C]; else None.

AEDAT 3.0 [F, C]: the same packets; no ``#!END-HEADER`` (the header ends at the first line not
starting with ``#``) and polarity rows count from the bottom, so ``y = H-1-y`` as cAER's reader
does, which needs the frame size from the source line or ``chip=`` (else refused).

Bad input is an InputError naming the file and byte (``file:byte N: ...``): a wrong version
line, a truncated header, a trailing partial AEDAT 2.0 record, a truncated packet header, a
packet larger than the rest of the file. Events before the bad byte have been yielded by then.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE, Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording

__all__ = [
    "AEDAT2_MAGIC", "AEDAT30_MAGIC", "AEDAT31_MAGIC", "CHIP_SIZES",
    "sniff_aedat_legacy", "AedatLegacyRecording",
]

AEDAT2_MAGIC = b"#!AER-DAT2.0"
AEDAT30_MAGIC = b"#!AER-DAT3.0"
AEDAT31_MAGIC = b"#!AER-DAT3.1"

#: DVS array size (width, height) of the sensors this reader knows, by name for ``chip=``.
CHIP_SIZES = {
    "DVS128": (128, 128), "DAVIS128": (128, 128), "DAVIS208": (208, 192),
    "DAVIS240": (240, 180), "DAVIS346": (346, 260), "DAVIS640": (640, 480),
    "DAVISHET640": (320, 240),
}

_VERSIONS = {AEDAT2_MAGIC: "2.0", AEDAT30_MAGIC: "3.0", AEDAT31_MAGIC: "3.1"}
_MAX_LINE = 1 << 20
_JAER_END = re.compile(rb"#\s*end\s+of\s+ascii\s+header\s*$", re.IGNORECASE)
# AEDAT 2.0 header values -> sensor (jAER class and interface names)
_JAER_CHIPS = tuple((name, re.compile(r"(?<![a-z])" + pat, re.IGNORECASE)) for name, pat in (
    ("DVS128", r"(?:dvs128|tmpdiff128)"), ("DAVIS240", r"(?:davis240|sbret(?:10|20|21))"),
    ("DAVIS346", r"davis346"), ("DAVIS640", r"davis640")))
# AEDAT 3.x source descriptions -> sensor (cAER's names)
_CAER_CHIPS = tuple((name, re.compile(pat + r"(?![0-9])", re.IGNORECASE)) for name, pat in (
    ("DVS128", r"dvs128"), ("DAVIS240", r"davis240"), ("DAVIS128", r"davis128"),
    ("DAVIS346", r"davis346"), ("DAVIS640", r"davis640"), ("DAVISHET640", r"davishet640"),
    ("DAVIS208", r"davis208")))
_SIZE_X = re.compile(r"(?<![a-z])(?:dvs)?sizex\s*[=:]\s*(\d+)", re.IGNORECASE)
_SIZE_Y = re.compile(r"(?<![a-z])(?:dvs)?sizey\s*[=:]\s*(\d+)", re.IGNORECASE)
_SOURCE = re.compile(r"source\s+(-?\d+)\s*:\s*(.*)", re.IGNORECASE)

_RECORD = np.dtype([("a", ">u4"), ("t", ">i4")])
_POLARITY = np.dtype([("data", "<u4"), ("t", "<i4")])
_IMU6 = np.dtype([("info", "<u4"), ("t", "<i4")]
                 + [(f, "<f4") for f in ("ax", "ay", "az", "gx", "gy", "gz", "temp")])
_PACKET_HEADER = struct.Struct("<hhiiiiii")
_POLARITY_EVENT, _IMU6_EVENT = 1, 3
_DEG_TO_RAD = np.pi / 180.0


def sniff_aedat_legacy(head: bytes) -> str | None:
    """"aedat2" or "aedat3" when ``head`` (a file's first bytes, 12 or more) starts with an
    AEDAT 2.0 / 3.0 / 3.1 version line, else None."""
    version = _VERSIONS.get(bytes(head[:12]))
    if version is None or head[12:13] not in (b"", b"\r", b"\n"):
        return None
    return "aedat2" if version == "2.0" else "aedat3"


def _events(t, x, y, p) -> np.ndarray:
    ev = np.empty(np.shape(t)[0], dtype=EVENT_DTYPE)
    ev["t"] = t
    ev["x"] = x
    ev["y"] = y
    ev["p"] = p
    return ev


class AedatLegacyRecording(Recording):
    """An AEDAT 2.0, 3.0 or 3.1 file (see the module docstring for the exact rules).

    ``chip`` (a key of :data:`CHIP_SIZES`, any case) overrides the sensor the header names: it
    sets the frame size and, for AEDAT 2.0, the address layout (DVS128 or DAVIS). Attributes:
    ``format`` ("aedat2" or "aedat3"), ``version`` ("2.0", "3.0", "3.1"), ``chip`` (the sensor
    name or None), ``layout`` (AEDAT 2.0 address layout: "davis" or "dvs128"),
    ``header_lines`` (the header text without the leading ``#``),
    ``data_offset`` (first byte after the header), ``source_id`` (AEDAT 3.x camera source or
    None). ``counters`` describes the last full ``chunks()`` pass: ``events`` yielded, and what
    was skipped (``aps``, ``imu_words``, ``special`` for AEDAT 2.0; ``invalid`` events,
    ``other_packets``, ``other_sources`` packets for AEDAT 3.x). ``block_bytes`` bounds what
    one read holds (4 MiB)."""

    origin_kind = "byte"
    block_bytes = 1 << 22

    def __init__(self, path: str | Path, chip: str | None = None):
        super().__init__(path)
        if chip is not None and (not isinstance(chip, str) or chip.upper() not in CHIP_SIZES):
            raise ValueError(f"chip must be one of {', '.join(CHIP_SIZES)}, not {chip!r}")
        self.version, raw_lines, self.data_offset = self._read_header()
        self.format = "aedat2" if self.version == "2.0" else "aedat3"
        self.header_lines = tuple(ln[1:].decode("latin-1").strip() for ln in raw_lines)
        self.source_id: int | None = None
        if self.version == "2.0":
            named = self._jaer_chip()
        else:
            named = self._caer_source()
        if chip is not None:
            self.chip = chip.upper()
            self.width, self.height = CHIP_SIZES[self.chip]
        else:
            self.chip = named if isinstance(named, str) else None
            if isinstance(named, str):
                self.width, self.height = CHIP_SIZES[named]
            elif isinstance(named, tuple):
                self.width, self.height = named
        self.layout = "dvs128" if self.version == "2.0" and self.chip == "DVS128" else "davis"
        if self.version in ("2.0", "3.0") and self.height is None:
            what = ("'AEChip' / 'HardwareInterface' lines" if self.version == "2.0"
                    else "'Source' line")
            why = ("jAER stores rows and columns mirrored" if self.version == "2.0"
                   else "its rows count from the bottom")
            raise InputError(f"{self.path}: AEDAT {self.version} header names no known sensor "
                             f"({what}); {why}, so the frame size is needed: give the sensor "
                             f"(--sensor / chip=: {', '.join(CHIP_SIZES)})")
        self.counters = self._zero_counters()
        self._imu: Imu | None | bool = False      # False: not read yet

    # ----------------------------------------------------------------------------------------
    # header

    def _read_header(self) -> tuple[str, list[bytes], int]:
        where = self.path
        with open(self.path, "rb") as f:
            first = f.readline(_MAX_LINE)
            if not first.startswith(b"#!AER-DAT"):
                raise InputError(f"{where}:byte 0: not an AEDAT file (no '#!AER-DAT' version "
                                 f"line)")
            version = _VERSIONS.get(first[:12])
            if version is None or first[12:] not in (b"\r\n", b"\n", b"\r", b""):
                token = re.split(rb"[\r\n\s]", first[9:], maxsplit=1)[0][:16]
                raise InputError(f"{where}:byte 0: unsupported AEDAT version "
                                 f"{token.decode('latin-1')!r} (2.0, 3.0 and 3.1 are read here)")
            name = f"AEDAT {version}"
            if not first.endswith(b"\n"):
                raise InputError(f"{where}:byte 0: truncated {name} header (line without end "
                                 f"of line)")
            lines, offset = [first], len(first)
            while True:
                line = f.readline(_MAX_LINE)
                if version == "3.1":
                    if not line.startswith(b"#") or not line.endswith(b"\n"):
                        if len(line) >= _MAX_LINE:
                            raise InputError(f"{where}:byte {offset}: {name} header line longer "
                                             f"than {_MAX_LINE} bytes")
                        raise InputError(f"{where}:byte {offset}: truncated {name} header (no "
                                         f"'#!END-HEADER' line)")
                elif not line.startswith(b"#"):
                    break
                elif not line.endswith(b"\n"):
                    if len(line) >= _MAX_LINE:
                        raise InputError(f"{where}:byte {offset}: {name} header line longer "
                                         f"than {_MAX_LINE} bytes")
                    raise InputError(f"{where}:byte {offset}: truncated {name} header (line "
                                     f"without end of line)")
                lines.append(line)
                offset += len(line)
                if line.rstrip(b"\r\n") == b"#!END-HEADER" or (
                        version == "2.0" and _JAER_END.match(line.rstrip(b"\r\n"))):
                    break
        return version, lines, offset

    def _jaer_chip(self) -> str | None:
        for key in ("aechip:", "hardwareinterface:"):
            for line in self.header_lines:
                if line.lower().startswith(key):
                    for name, pattern in _JAER_CHIPS:
                        if pattern.search(line[len(key):]):
                            return name
        return None

    def _caer_source(self) -> str | tuple[int, int] | None:
        fmt = [ln.split(":", 1)[1].strip() for ln in self.header_lines
               if ln.lower().startswith("format:")]
        if fmt and fmt[0].upper() != "RAW":
            raise InputError(f"{self.path}: AEDAT {self.version} format {fmt[0]!r} is not "
                             f"supported (RAW only)")
        for line in self.header_lines:
            m = _SOURCE.fullmatch(line)
            if m is None:
                continue
            self.source_id = int(m.group(1))
            desc = m.group(2).strip()
            sx, sy = _SIZE_X.search(desc), _SIZE_Y.search(desc)
            if sx and sy and int(sx.group(1)) > 0 and int(sy.group(1)) > 0:
                return int(sx.group(1)), int(sy.group(1))
            for name, pattern in _CAER_CHIPS:
                if pattern.match(desc):
                    return name
            return None
        return None

    def _zero_counters(self) -> dict[str, int]:
        keys = (("events", "aps", "imu_words", "special") if self.version == "2.0"
                else ("events", "invalid", "other_packets", "other_sources"))
        return dict.fromkeys(keys, 0)

    # ----------------------------------------------------------------------------------------
    # events

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, not {chunk_events!r}")
        self.counters = self._zero_counters()
        blocks = self._aedat2_blocks() if self.version == "2.0" else self._aedat3_blocks()
        for ev, origin in blocks:
            self.counters["events"] += ev.shape[0]
            for i in range(0, ev.shape[0], chunk_events):
                yield EventChunk(ev[i:i + chunk_events], origin[i:i + chunk_events])

    def _aedat2_blocks(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(events, origins) per block of records; raises after yielding what precedes a
        bad byte."""
        n = max(1, self.block_bytes // _RECORD.itemsize)
        last, wraps = None, 0
        with open(self.path, "rb") as f:
            f.seek(self.data_offset)
            offset = self.data_offset
            while True:
                buf = f.read(n * _RECORD.itemsize)
                if not buf:
                    return
                count = len(buf) // _RECORD.itemsize
                rec = np.frombuffer(buf, dtype=_RECORD, count=count)
                t, last, wraps = _unwrap(rec["t"], last, wraps)
                ev, index, bad = self._decode_aedat2(rec["a"], t)
                yield ev, offset + index * _RECORD.itemsize
                if bad is not None:
                    raise InputError(f"{self.path}:byte {offset + bad[0] * 8}: DVS address "
                                     f"x={bad[1]} y={bad[2]} outside the {self.chip} frame "
                                     f"({self.width}x{self.height})")
                if count * _RECORD.itemsize < len(buf):
                    at = offset + count * _RECORD.itemsize
                    raise InputError(f"{self.path}:byte {at}: truncated AEDAT 2.0 event "
                                     f"({len(buf) - count * _RECORD.itemsize} of 8 bytes)")
                offset += len(buf)

    def _decode_aedat2(self, a: np.ndarray, t: np.ndarray):
        """DVS events of one block of addresses ``a`` (uint32) with unwrapped times ``t``:
        ``(events, record index of each, None or (index, raw x, raw y) of the first address
        outside the frame)``; the events stop before that one."""
        c = self.counters
        if self.layout == "dvs128":
            special = (a & np.uint32(0x80008000)) != 0
            keep = np.flatnonzero(~special)
            c["special"] += int(special.sum())
            ak = a[keep]
            raw_x = ((ak >> 1) & 0x7F).astype(np.int64)
            raw_y = ((ak >> 8) & 0x7F).astype(np.int64)
            p = 1 - (ak & 1)
        else:
            aps_imu = (a >> 31) != 0
            imu = aps_imu & (((a >> 10) & 3) == 3)
            special = ~aps_imu & (((a >> 10) & 1) != 0)
            keep = np.flatnonzero(~aps_imu & ~special)
            c["aps"] += int(aps_imu.sum() - imu.sum())
            c["imu_words"] += int(imu.sum())
            c["special"] += int(special.sum())
            ak = a[keep]
            raw_x = ((ak >> 12) & 0x3FF).astype(np.int64)
            raw_y = ((ak >> 22) & 0x1FF).astype(np.int64)
            p = (ak >> 11) & 1
        x = (self.width - 1) - raw_x
        y = (self.height - 1) - raw_y
        out = np.flatnonzero((x < 0) | (y < 0))
        bad = None
        if out.shape[0]:
            k = int(out[0])
            bad = (int(keep[k]), int(raw_x[k]), int(raw_y[k]))
            keep, x, y, p = keep[:k], x[:k], y[:k], p[:k]
        return _events(t[keep], x, y, p), keep.astype(np.int64), bad

    def _packets(self, f) -> Iterator[tuple[int, int, int, int, int, int]]:
        """``(offset, eventType, eventSource, eventSize, eventTSOverflow, eventNumber)`` of
        every AEDAT 3.x packet in file order, each checked to fit the file before it is
        given; the caller may read its events from ``offset + 28`` meanwhile."""
        size = self.path.stat().st_size
        name = f"AEDAT {self.version}"
        pos = self.data_offset
        while pos < size:
            f.seek(pos)
            head = f.read(_PACKET_HEADER.size)
            if len(head) < _PACKET_HEADER.size:
                raise InputError(f"{self.path}:byte {pos}: truncated {name} packet header "
                                 f"({len(head)} of {_PACKET_HEADER.size} bytes)")
            typ, src, esize, _, overflow, _, number, _ = _PACKET_HEADER.unpack(head)
            if typ < 0:
                raise InputError(f"{self.path}:byte {pos}: compressed {name} packet (type "
                                 f"{typ & 0x7FFF}) is not supported")
            if esize < 0 or number < 0 or overflow < 0:
                raise InputError(f"{self.path}:byte {pos}: corrupt {name} packet header "
                                 f"(eventSize {esize}, eventNumber {number}, eventTSOverflow "
                                 f"{overflow})")
            nbytes = esize * number
            present = size - pos - _PACKET_HEADER.size
            if nbytes > present:
                raise InputError(f"{self.path}:byte {pos}: truncated {name} packet (type {typ} "
                                 f"declares {nbytes} bytes of events, {present} present)")
            yield pos, typ, src, esize, overflow, number
            pos += _PACKET_HEADER.size + nbytes

    def _check_size(self, pos: int, what: str, esize: int, want: int) -> None:
        if esize != want:
            raise InputError(f"{self.path}:byte {pos}: {what} packet with eventSize {esize} "
                             f"({want} expected)")

    def _aedat3_blocks(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        c = self.counters
        piece = max(1, self.block_bytes // _POLARITY.itemsize)
        with open(self.path, "rb") as f:
            for pos, typ, src, esize, overflow, number in self._packets(f):
                if self.source_id is not None and src != self.source_id:
                    c["other_sources"] += 1
                    continue
                if typ != _POLARITY_EVENT:
                    c["other_packets"] += 1
                    continue
                self._check_size(pos, "polarity", esize, _POLARITY.itemsize)
                f.seek(pos + _PACKET_HEADER.size)
                for start in range(0, number, piece):
                    count = min(piece, number - start)
                    ev = np.frombuffer(f.read(count * _POLARITY.itemsize), _POLARITY, count)
                    valid = (ev["data"] & 1) != 0
                    d = ev["data"][valid]
                    c["invalid"] += count - d.shape[0]
                    t = (np.int64(overflow) << 31) | ev["t"][valid].astype(np.uint32).astype(
                        np.int64)
                    y = ((d >> 2) & 0x7FFF).astype(np.int64)
                    if self.version == "3.0":
                        high = np.flatnonzero(y >= self.height)
                        if high.shape[0]:
                            raise InputError(f"{self.path}:byte {pos}: polarity event "
                                             f"y={int(y[high[0]])} outside the "
                                             f"{self.height}-row frame (AEDAT 3.0 rows count "
                                             f"from the bottom)")
                        y = (self.height - 1) - y
                    yield (_events(t, d >> 17, y, (d >> 1) & 1),
                           np.full(d.shape[0], pos, dtype=np.int64))

    # ----------------------------------------------------------------------------------------
    # IMU

    def imu(self) -> Imu | None:
        """The IMU6 samples of an AEDAT 3.x file (valid ones of the camera source, in file
        order), loaded whole: gyro in rad/s, accel in g; None for AEDAT 2.0 (see the module
        docstring) and for a file without IMU6 packets. ``origin`` None, ``source`` the
        file."""
        if self._imu is not False:
            return self._imu
        self._imu = None
        if self.version == "2.0":
            return None
        parts = []
        with open(self.path, "rb") as f:
            for pos, typ, src, esize, overflow, number in self._packets(f):
                if typ != _IMU6_EVENT or (self.source_id is not None and src != self.source_id):
                    continue
                self._check_size(pos, "IMU6", esize, _IMU6.itemsize)
                f.seek(pos + _PACKET_HEADER.size)
                s = np.frombuffer(f.read(number * _IMU6.itemsize), _IMU6, number)
                s = s[(s["info"] & 1) != 0]
                t = (np.int64(overflow) << 31) | s["t"].astype(np.uint32).astype(np.int64)
                parts.append((t, s))
        if parts:
            t = np.concatenate([p[0] for p in parts])
            s = np.concatenate([p[1] for p in parts])
            gyro = np.stack([s[k] for k in ("gx", "gy", "gz")], axis=1).astype(np.float64)
            accel = np.stack([s[k] for k in ("ax", "ay", "az")], axis=1).astype(np.float64)
            self._imu = Imu(t, gyro * _DEG_TO_RAD, accel, None, str(self.path))
        return self._imu


def _unwrap(t32: np.ndarray, last: int | None, wraps: int):
    """Unwrap 32-bit timestamps: ``(t int64, last raw value, wraps)``; a step back of more than
    2**31 from the previous value (``last`` before the first) counts one wrap."""
    t = t32.astype(np.int64)
    if t.shape[0] == 0:
        return t, last, wraps
    prev = np.empty_like(t)
    prev[0] = t[0] if last is None else last
    prev[1:] = t[:-1]
    w = wraps + np.cumsum((prev - t) > (1 << 31), dtype=np.int64)
    return t + (w << 32), int(t[-1]), int(w[-1])
