"""AEDAT 2.0 / 3.0 / 3.1 reader on files written here from the documented layouts, one
``struct.pack`` per record (independent of the reader's NumPy decoding), and the exact
messages of bad input."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers.aedat_legacy import (
    AEDAT2_MAGIC, AEDAT30_MAGIC, AEDAT31_MAGIC, CHIP_SIZES, AedatLegacyRecording,
    sniff_aedat_legacy,
)

RNG_SEED = 20240611


# --------------------------------------------------------------------------------------------
# writers, from the bit layouts in the format documents and jAER's chip classes


def header(magic: bytes, lines) -> bytes:
    return magic + b"\r\n" + b"".join(b"#" + ln.encode() + b"\r\n" for ln in lines)


def int32(t: int) -> int:
    """The int32 that a 32-bit timestamp counter shows at time t."""
    return ((t + (1 << 31)) % (1 << 32)) - (1 << 31)


def records(pairs) -> bytes:
    return b"".join(struct.pack(">Ii", a, int32(t)) for a, t in pairs)


def davis_dvs(x, y, p, w, h):
    """jAER stores the columns and rows of the top-left image mirrored."""
    return ((h - 1 - y) << 22) | ((w - 1 - x) << 12) | (p << 11)


def davis_aps(x, y, adc, signal):
    return (1 << 31) | (y << 22) | (x << 12) | (signal << 10) | adc


def davis_imu(kind, value):
    return (1 << 31) | (kind << 28) | ((value & 0xFFFF) << 12) | (3 << 10)


DAVIS_EXTERNAL = 1 << 10


def dvs128_dvs(x, y, p):
    """DVS128: both axes mirrored, raw polarity bit 0 = ON."""
    return ((127 - y) << 8) | ((127 - x) << 1) | (1 - p)


def packet(typ, src, esize, overflow, body, number, valid=None, tsoffset=4):
    return struct.pack("<hhiiiiii", typ, src, esize, tsoffset, overflow, number, number,
                       number if valid is None else valid) + body


def polarity_packet(src, overflow, events):
    """events: (t31, x, y, p, valid)."""
    body = b"".join(struct.pack("<Ii", (x << 17) | (y << 2) | (p << 1) | v, t)
                    for t, x, y, p, v in events)
    return packet(1, src, 8, overflow, body, len(events), sum(e[4] for e in events))


def imu6_packet(src, overflow, samples):
    """samples: (t31, valid, (ax, ay, az), (gx, gy, gz), temp)."""
    body = b"".join(struct.pack("<Ii7f", v, t, *a, *g, temp) for t, v, a, g, temp in samples)
    return packet(3, src, 36, overflow, body, len(samples))


AEDAT31_LINES = ("Format: RAW", "Source 1: DAVIS240C", "Start-Time: 2017-03-01 10:00:00 (TZ+0100)",
                 "!END-HEADER")


def write(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def collect(rec, chunk_events=None):
    evs, origins = [], []
    for c in (rec.chunks() if chunk_events is None else rec.chunks(chunk_events)):
        if chunk_events is not None:
            assert 1 <= c.events.shape[0] <= chunk_events, f"chunk of {c.events.shape[0]}"
        assert c.events.dtype == EVENT_DTYPE and c.origin.dtype == np.int64
        assert c.origin.shape == c.events.shape
        evs.append(c.events)
        origins.append(c.origin)
    if not evs:
        return np.zeros(0, EVENT_DTYPE), np.zeros(0, np.int64)
    return np.concatenate(evs), np.concatenate(origins)


def as_rows(ev):
    return [tuple(int(v) for v in e) for e in ev.tolist()]


def random_events(rng, n, w, h, t0=0):
    t = t0 + np.cumsum(rng.integers(0, 50, n))
    x = rng.integers(0, w, n)
    y = rng.integers(0, h, n)
    x[:4], y[:4] = [0, w - 1, 0, w - 1], [0, 0, h - 1, h - 1]       # the four corners
    p = rng.integers(0, 2, n)
    return [(int(a), int(b), int(c), int(d)) for a, b, c, d in zip(t, x, y, p)]


# --------------------------------------------------------------------------------------------
# sniffing


def test_sniff():
    assert sniff_aedat_legacy(AEDAT2_MAGIC + b"\r\n# x") == "aedat2"
    assert sniff_aedat_legacy(AEDAT31_MAGIC + b"\r\n") == "aedat3"
    assert sniff_aedat_legacy(AEDAT30_MAGIC + b"\n") == "aedat3"
    assert sniff_aedat_legacy(AEDAT2_MAGIC) == "aedat2"
    for head in (b"#!AER-DAT4.0\r\n", b"#!AER-DAT2.01\r\n", b"#!AER-DAT1.0\r\n", b"% evt 3.0",
                 b"#!AER-DAT", b""):
        assert sniff_aedat_legacy(head) is None, head


# --------------------------------------------------------------------------------------------
# AEDAT 2.0


def test_aedat2_davis_events_and_skipped_words(tmp_path):
    w, h = 346, 260
    rng = np.random.default_rng(RNG_SEED)
    evs = random_events(rng, 300, w, h, t0=5)
    recs, want, want_origin = [], [], []
    hdr = header(AEDAT2_MAGIC, ["This is a raw AE data file - do not edit",
                                "HardwareInterface: DAVIS FX3 0002-INI",
                                "AEChip: eu.seebetter.ini.chips.davis.Davis346B"])
    for i, (t, x, y, p) in enumerate(evs):
        if i % 50 == 7:                                   # an APS column: reset and signal reads
            recs += [(davis_aps(x, yy, 100 + yy, s), t) for s in (0, 1) for yy in range(3)]
        if i % 60 == 11:                                  # one IMU sample: 7 words
            recs += [(davis_imu(k, -300 + k), t) for k in range(7)]
        if i % 70 == 13:
            recs.append((DAVIS_EXTERNAL, t))
        want_origin.append(len(hdr) + 8 * len(recs))
        recs.append((davis_dvs(x, y, p, w, h), t))
        want.append((t, x, y, p))
    p = write(tmp_path, "davis.aedat", hdr + records(recs))
    rec = AedatLegacyRecording(p)
    assert (rec.format, rec.version, rec.origin_kind) == ("aedat2", "2.0", "byte")
    assert (rec.chip, rec.layout, rec.width, rec.height) == ("DAVIS346", "davis", 346, 260)
    assert rec.data_offset == len(hdr)
    assert rec.header_lines[-1] == "AEChip: eu.seebetter.ini.chips.davis.Davis346B"
    got, origin = collect(rec)
    assert as_rows(got) == want
    assert origin.tolist() == want_origin
    assert rec.counters == {"events": 300, "aps": 6 * 6, "imu_words": 7 * 5, "special": 5}
    assert rec.imu() is None                               # AEDAT 2.0 IMU scale is not stated
    assert (rec.camera().width, rec.camera().height) == (346, 260)


def test_aedat2_literal_addresses(tmp_path):
    # DAVIS240 named by the interface line: raw (0, 0) is the bottom-right pixel of the image
    hdr = header(AEDAT2_MAGIC, ["HardwareInterface: DAVIS240C FX2"])
    p = write(tmp_path, "d240.aedat", hdr + records([(0x00000000, 10), (0x00C01800, 11)]))
    rec = AedatLegacyRecording(p)
    assert (rec.chip, rec.width, rec.height) == ("DAVIS240", 240, 180)
    assert as_rows(collect(rec)[0]) == [(10, 239, 179, 0), (11, 238, 176, 1)]
    # DVS128: raw polarity bit 0 is 0 for ON
    hdr = header(AEDAT2_MAGIC, ["AEChip: ch.unizh.ini.jaer.chip.retina.DVS128"])
    p = write(tmp_path, "d128.aedat", hdr + records([(0x0000, 1), (0x0103, 2)]))
    rec = AedatLegacyRecording(p)
    assert (rec.chip, rec.layout, rec.width, rec.height) == ("DVS128", "dvs128", 128, 128)
    assert as_rows(collect(rec)[0]) == [(1, 127, 127, 1), (2, 126, 126, 0)]


def test_aedat2_dvs128_events_and_special(tmp_path):
    rng = np.random.default_rng(RNG_SEED + 1)
    evs = random_events(rng, 200, 128, 128)
    hdr = header(AEDAT2_MAGIC, ["AEChip: ch.unizh.ini.jaer.chip.retina.DVS128"])
    recs = []
    for i, (t, x, y, p) in enumerate(evs):
        if i % 40 == 3:
            recs += [(0x8000, t), (0x80000000 | dvs128_dvs(x, y, p), t)]   # sync, special
        recs.append((dvs128_dvs(x, y, p), t))
    rec = AedatLegacyRecording(write(tmp_path, "dvs128.aedat", hdr + records(recs)))
    got, _ = collect(rec)
    assert as_rows(got) == [tuple(e) for e in evs]
    assert rec.counters == {"events": 200, "aps": 0, "imu_words": 0, "special": 10}


def test_aedat2_timestamp_wrap_across_blocks(tmp_path):
    w, h = 240, 180
    # steps below 2**31 (a 32-bit counter shows nothing longer); one step back: a reset
    ts = [0, 1000, (1 << 31) - 5, (1 << 31) + 3, (1 << 32) - 1, 1 << 32, (1 << 32) + 7,
          (1 << 32) + (1 << 31) + 1, (1 << 33) + 11, (1 << 33) + 11 - 1000, (1 << 33) + 20]
    pairs = [(davis_dvs(i, i, i & 1, w, h), t) for i, t in enumerate(ts)]
    pairs.insert(5, (davis_aps(1, 1, 5, 0), (1 << 32) - 1))             # APS words count too
    p = write(tmp_path, "wrap.aedat",
              header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C"])
              + records(pairs))
    for block_bytes in (8, 16, 24, 1 << 22):
        rec = AedatLegacyRecording(p)
        rec.block_bytes = block_bytes
        got, _ = collect(rec, chunk_events=1)
        assert got["t"].tolist() == ts, block_bytes


def test_aedat2_header_end_line_before_hash_byte(tmp_path):
    # jAER's end line ends the header, so a first event whose first byte is '#' is data
    a = davis_dvs(10, 180 - 1 - 140, 1, 240, 180)
    assert (a >> 24) == 0x23
    hdr = header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C",
                                "End Of ASCII Header"])
    rec = AedatLegacyRecording(write(tmp_path, "hash.aedat", hdr + records([(a, 7), (0, 8)])))
    assert rec.data_offset == len(hdr)
    assert as_rows(collect(rec)[0]) == [(7, 10, 39, 1), (8, 239, 179, 0)]


def test_aedat2_header_only_is_empty(tmp_path):
    hdr = header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.Davis640"])
    rec = AedatLegacyRecording(write(tmp_path, "empty.aedat", hdr))
    assert (rec.width, rec.height) == (640, 480)
    assert collect(rec)[0].shape == (0,)


# --------------------------------------------------------------------------------------------
# AEDAT 3.1 and 3.0


def aedat31_sample():
    """A 3.1 file: special, polarity (overflow 0 and 3, invalid events), IMU6, frame and a
    foreign source; returns (bytes, expected events, expected origins, expected IMU)."""
    hdr = header(AEDAT31_MAGIC, AEDAT31_LINES)
    pk, want, want_origin = [], [], []

    def add(data, evs=()):
        off = len(hdr) + sum(len(b) for b in pk)
        pk.append(data)
        for e in evs:
            want.append(e)
            want_origin.append(off)

    add(packet(0, 1, 8, 0, struct.pack("<Ii", 1, 0), 1))                 # special: skipped
    ev0 = [(100, 0, 0, 1, 1), (105, 239, 179, 0, 1), (106, 5, 6, 1, 0), (110, 17, 3, 0, 1)]
    add(polarity_packet(1, 0, ev0), [(t, x, y, p) for t, x, y, p, v in ev0 if v])
    samples = [(120, 1, (0.5, -1.0, 0.25), (10.0, -20.5, 0.125), 31.5),
               (130, 0, (9.0, 9.0, 9.0), (9.0, 9.0, 9.0), 9.0),             # invalid
               ((1 << 31) - 1, 1, (0.0, 0.0, 1.0), (-1e-3, 360.0, 1.5), 32.0)]
    add(imu6_packet(1, 0, samples))
    add(packet(2, 1, 20, 0, bytes(40), 2))                                 # frames: skipped
    add(polarity_packet(2, 0, [(115, 1, 1, 1, 1)]))                        # other source
    ev1 = [(7, 1, 2, 1, 1), ((1 << 31) - 1, 238, 178, 0, 1), (9, 3, 4, 0, 0)]
    add(polarity_packet(1, 3, ev1), [((3 << 31) | t, x, y, p) for t, x, y, p, v in ev1 if v])
    add(imu6_packet(1, 1, [(5, 1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 30.0)]))
    add(packet(1, 1, 8, 4, b"", 0))                                         # empty polarity
    imu = [(120, samples[0]), ((1 << 31) - 1, samples[2]),
           ((1 << 31) | 5, (5, 1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 30.0))]
    return hdr + b"".join(pk), want, want_origin, imu


def test_aedat31_polarity_packets(tmp_path):
    data, want, want_origin, _ = aedat31_sample()
    rec = AedatLegacyRecording(write(tmp_path, "s.aedat", data))
    assert (rec.format, rec.version, rec.source_id, rec.chip) == ("aedat3", "3.1", 1, "DAVIS240")
    assert (rec.width, rec.height) == (240, 180)
    got, origin = collect(rec)
    assert as_rows(got) == want
    assert origin.tolist() == want_origin
    assert rec.counters == {"events": 5, "invalid": 2, "other_packets": 4, "other_sources": 1}


def test_aedat31_imu6_in_rad_per_s(tmp_path):
    data, _, _, want = aedat31_sample()
    imu = AedatLegacyRecording(write(tmp_path, "s.aedat", data)).imu()
    assert imu.t_us.tolist() == [t for t, _ in want]
    gyro = np.array([s[3] for _, s in want], dtype=np.float32).astype(np.float64)
    accel = np.array([s[2] for _, s in want], dtype=np.float32).astype(np.float64)
    np.testing.assert_array_equal(imu.gyro, gyro * (np.pi / 180.0))
    np.testing.assert_array_equal(imu.accel, accel)
    assert imu.gyro[0, 1] == pytest.approx(-20.5 * np.pi / 180, rel=1e-15)
    assert imu.origin is None and imu.source.endswith("s.aedat")
    # no IMU6 packet: no IMU
    hdr = header(AEDAT31_MAGIC, AEDAT31_LINES)
    rec = AedatLegacyRecording(write(tmp_path, "n.aedat",
                                     hdr + polarity_packet(1, 0, [(1, 2, 3, 1, 1)])))
    assert rec.imu() is None


def test_aedat30_rows_count_from_the_bottom(tmp_path):
    hdr = header(AEDAT30_MAGIC, ["Format: RAW", "Source 1: DVS128"])
    body = polarity_packet(1, 0, [(1, 0, 0, 1, 1), (2, 127, 127, 0, 1), (3, 10, 20, 1, 1)])
    rec = AedatLegacyRecording(write(tmp_path, "v30.aedat", hdr + body))
    assert (rec.version, rec.format, rec.data_offset) == ("3.0", "aedat3", len(hdr))
    assert as_rows(collect(rec)[0]) == [(1, 0, 127, 1), (2, 127, 0, 0), (3, 10, 107, 1)]


@pytest.mark.parametrize("magic, line, size", [
    (AEDAT2_MAGIC, "AEChip: eu.seebetter.ini.chips.davis.Davis640", (640, 480)),
    (AEDAT2_MAGIC, "AEChip: eu.seebetter.ini.chips.davis.DAVIS240A", (240, 180)),
    (AEDAT2_MAGIC, "AEChip: eu.seebetter.ini.chips.davis.Davis346cBSI", (346, 260)),
    (AEDAT2_MAGIC, "AEChip: eu.seebetter.ini.chips.sbret10.SBret10", (240, 180)),
    (AEDAT2_MAGIC, "HardwareInterface: CypressFX2DVS128HardwareInterface", (128, 128)),
    (AEDAT31_MAGIC, "Source 1: DAVIS346B", (346, 260)),
    (AEDAT31_MAGIC, "Source 1: DAVISHet640", (320, 240)),
    (AEDAT31_MAGIC, "Source 1: DVS128", (128, 128)),
    (AEDAT31_MAGIC, "Source 3: File,dvsSizeX=208,dvsSizeY=192,apsSizeX=0,apsSizeY=0,"
                    "dataSizeX=208,dataSizeY=192,visualizerSizeX=0,visualizerSizeY=0", (208, 192)),
    (AEDAT31_MAGIC, "Source 1: DYNAPSE", None),
])
def test_frame_size_from_header(tmp_path, magic, line, size):
    lines = [line, "!END-HEADER"] if magic == AEDAT31_MAGIC else [line]
    rec = AedatLegacyRecording(write(tmp_path, "f.aedat", header(magic, lines)))
    if size is None:
        assert (rec.width, rec.height, rec.camera()) == (None, None, None)
    else:
        assert (rec.width, rec.height) == size
        assert (rec.camera().width, rec.camera().height) == size


def test_chip_override_and_unknown_sensor(tmp_path):
    p = write(tmp_path, "u.aedat",
              header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.CDAVIS"])
              + records([(0x00C01800, 1)]))
    with pytest.raises(InputError) as e:
        AedatLegacyRecording(p)
    assert str(e.value) == (f"{p}: AEDAT 2.0 header names no known sensor ('AEChip' / "
                            f"'HardwareInterface' lines); jAER stores rows and columns mirrored, "
                            f"so the frame size is needed: give the sensor (--sensor / chip=: "
                            f"DVS128, DAVIS128, DAVIS208, DAVIS240, DAVIS346, DAVIS640, "
                            f"DAVISHET640)")
    rec = AedatLegacyRecording(p, chip="davis240")
    assert (rec.chip, rec.width, rec.height) == ("DAVIS240", 240, 180)
    assert as_rows(collect(rec)[0]) == [(1, 238, 176, 1)]
    rec = AedatLegacyRecording(p, chip="DVS128")          # the layout follows the chip
    assert as_rows(collect(rec)[0]) == [(1, 127, 127 - 0x18, 1)]     # raw y = bits 14-8
    p30 = write(tmp_path, "u30.aedat", header(AEDAT30_MAGIC, ["Source 1: Network"]))
    with pytest.raises(InputError) as e:
        AedatLegacyRecording(p30)
    assert str(e.value).startswith(f"{p30}: AEDAT 3.0 header names no known sensor ('Source' "
                                   f"line); its rows count from the bottom, so the frame size")
    with pytest.raises(ValueError) as e:
        AedatLegacyRecording(p, chip="DAVIS999")
    assert str(e.value) == ("chip must be one of DVS128, DAVIS128, DAVIS208, DAVIS240, DAVIS346, "
                            "DAVIS640, DAVISHET640, not 'DAVIS999'")
    assert set(CHIP_SIZES) == {"DVS128", "DAVIS128", "DAVIS208", "DAVIS240", "DAVIS346",
                               "DAVIS640", "DAVISHET640"}


# --------------------------------------------------------------------------------------------
# chunking


def test_chunks_are_bounded_and_equal_one_pass(tmp_path):
    rng = np.random.default_rng(RNG_SEED + 2)
    evs = random_events(rng, 1000, 240, 180)
    p2 = write(tmp_path, "c2.aedat",
               header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C"])
               + records([(davis_dvs(x, y, q, 240, 180), t) for t, x, y, q in evs]))
    big = [(t, x, y, q, 1) for t, x, y, q in evs]
    p3 = write(tmp_path, "c3.aedat", header(AEDAT31_MAGIC, AEDAT31_LINES)
               + polarity_packet(1, 0, big[:700]) + polarity_packet(1, 1, big[700:]))
    want3 = [(t if i < 700 else (1 << 31) | t, x, y, q) for i, (t, x, y, q) in enumerate(evs)]
    for p, want in ((p2, [tuple(e) for e in evs]), (p3, want3)):
        whole, origin = collect(AedatLegacyRecording(p))
        assert as_rows(whole) == want
        for chunk_events, block_bytes in ((1, 1 << 22), (3, 80), (7, 8), (1000, 24), (5000, 800)):
            rec = AedatLegacyRecording(p)
            rec.block_bytes = block_bytes
            got, got_origin = collect(rec, chunk_events)
            assert as_rows(got) == want, (p.name, chunk_events, block_bytes)
            assert got_origin.tolist() == origin.tolist()
    with pytest.raises(ValueError) as e:
        next(AedatLegacyRecording(p2).chunks(0))
    assert str(e.value) == "chunk_events must be >= 1, not 0"


# --------------------------------------------------------------------------------------------
# bad input: exact messages, and nothing before the bad byte lost


def raises(path, **kw):
    """Open and read ``path`` to the end; returns (events yielded before, message)."""
    got = []
    with pytest.raises(InputError) as e:
        rec = AedatLegacyRecording(path, **kw)
        for c in rec.chunks(2):
            got += as_rows(c.events)
    return got, str(e.value)


def test_bad_version_lines(tmp_path):
    for data, msg in (
            (b"hello world\r\n", "byte 0: not an AEDAT file (no '#!AER-DAT' version line)"),
            (b"", "byte 0: not an AEDAT file (no '#!AER-DAT' version line)"),
            (b"#!AER-DAT4.0\r\n", "byte 0: unsupported AEDAT version '4.0' (2.0, 3.0 and 3.1 "
                                  "are read here)"),
            (b"#!AER-DAT2.01\r\n", "byte 0: unsupported AEDAT version '2.01' (2.0, 3.0 and "
                                   "3.1 are read here)"),
            (AEDAT2_MAGIC, "byte 0: truncated AEDAT 2.0 header (line without end of line)")):
        p = write(tmp_path, "v.aedat", data)
        assert raises(p) == ([], f"{p}:{msg}")


def test_truncated_headers(tmp_path):
    lines = ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C"]
    full = header(AEDAT2_MAGIC, lines)
    p = write(tmp_path, "h2.aedat", full + b"# cut her")
    assert raises(p) == ([], f"{p}:byte {len(full)}: truncated AEDAT 2.0 header (line without "
                             f"end of line)")
    h31 = header(AEDAT31_MAGIC, AEDAT31_LINES[:3])
    p = write(tmp_path, "h31.aedat", h31)
    assert raises(p) == ([], f"{p}:byte {len(h31)}: truncated AEDAT 3.1 header (no "
                             f"'#!END-HEADER' line)")
    p = write(tmp_path, "h31b.aedat", h31 + polarity_packet(1, 0, [(1, 2, 3, 1, 1)]))
    assert raises(p) == ([], f"{p}:byte {len(h31)}: truncated AEDAT 3.1 header (no "
                             f"'#!END-HEADER' line)")
    p = write(tmp_path, "fmt.aedat", header(AEDAT31_MAGIC, ["Format: SerializedTS",
                                                           "Source 1: DVS128", "!END-HEADER"]))
    assert raises(p) == ([], f"{p}: AEDAT 3.1 format 'SerializedTS' is not supported (RAW only)")


def test_aedat2_trailing_partial_event(tmp_path):
    hdr = header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C"])
    body = records([(davis_dvs(i, i, 1, 240, 180), 10 + i) for i in range(5)])
    p = write(tmp_path, "tail.aedat", hdr + body + b"\x00\x01\x02\x03\x04")
    rec = AedatLegacyRecording(p)
    rec.block_bytes = 16
    got = []
    with pytest.raises(InputError) as e:
        for c in rec.chunks(2):
            got += as_rows(c.events)
    assert got == [(10 + i, i, i, 1) for i in range(5)]
    assert str(e.value) == (f"{p}:byte {len(hdr) + 40}: truncated AEDAT 2.0 event "
                            f"(5 of 8 bytes)")
    assert raises(p)[1] == str(e.value)                   # same with the default block size


def test_aedat2_address_outside_the_frame(tmp_path):
    hdr = header(AEDAT2_MAGIC, ["AEChip: eu.seebetter.ini.chips.davis.DAVIS240C"])
    body = records([(davis_dvs(1, 2, 0, 240, 180), 1), (davis_dvs(3, 4, 1, 240, 180), 2),
                    ((5 << 22) | (300 << 12), 3), (davis_dvs(5, 6, 1, 240, 180), 4)])
    p = write(tmp_path, "out.aedat", hdr + body)
    assert raises(p) == ([(1, 1, 2, 0), (2, 3, 4, 1)],
                         f"{p}:byte {len(hdr) + 16}: DVS address x=300 y=5 outside the DAVIS240 "
                         f"frame (240x180)")


def test_aedat3_bad_packets(tmp_path):
    hdr = header(AEDAT31_MAGIC, AEDAT31_LINES)
    good = polarity_packet(1, 0, [(1, 2, 3, 1, 1), (2, 4, 5, 0, 1), (3, 6, 7, 1, 1)])
    before = [(1, 2, 3, 1), (2, 4, 5, 0), (3, 6, 7, 1)]
    at = len(hdr) + len(good)
    cut = polarity_packet(1, 0, [(4, 1, 1, 1, 1)] * 10)
    cases = (
        (cut[:10], f"byte {at}: truncated AEDAT 3.1 packet header (10 of 28 bytes)"),
        (cut[:28 + 40], f"byte {at}: truncated AEDAT 3.1 packet (type 1 declares 80 bytes of "
                        f"events, 40 present)"),
        (packet(1, 1, 8, 0, b"", -1), f"byte {at}: corrupt AEDAT 3.1 packet header "
                                      f"(eventSize 8, eventNumber -1, eventTSOverflow 0)"),
        (packet(1 | -0x8000, 1, 8, 0, bytes(8), 1), f"byte {at}: compressed AEDAT 3.1 packet "
                                                    f"(type 1) is not supported"),
        (packet(1, 1, 12, 0, bytes(12), 1), f"byte {at}: polarity packet with eventSize 12 "
                                            f"(8 expected)"),
        (packet(7, 1, 10, 0, bytes(20), 2) + b"\x01", f"byte {at + 48}: truncated AEDAT 3.1 "
                                                      f"packet header (1 of 28 bytes)"),
    )
    for tail, msg in cases:
        p = write(tmp_path, "bad.aedat", hdr + good + tail)
        assert raises(p) == (before, f"{p}:{msg}"), msg
    p = write(tmp_path, "badimu.aedat", hdr + good + packet(3, 1, 32, 0, bytes(32), 1))
    with pytest.raises(InputError) as e:
        AedatLegacyRecording(p).imu()
    assert str(e.value) == f"{p}:byte {at}: IMU6 packet with eventSize 32 (36 expected)"
    p = write(tmp_path, "cutimu.aedat", hdr + imu6_packet(1, 0, [(1, 1, (0, 0, 0), (0, 0, 0),
                                                                  0)])[:50])
    with pytest.raises(InputError) as e:
        AedatLegacyRecording(p).imu()
    assert str(e.value) == (f"{p}:byte {len(hdr)}: truncated AEDAT 3.1 packet (type 3 declares "
                            f"36 bytes of events, 22 present)")


def test_aedat30_row_outside_the_frame(tmp_path):
    hdr = header(AEDAT30_MAGIC, ["Format: RAW", "Source 1: DVS128"])
    body = polarity_packet(1, 0, [(1, 0, 0, 1, 1)]) + polarity_packet(1, 0, [(2, 0, 128, 1, 1)])
    p = write(tmp_path, "r30.aedat", hdr + body)
    assert raises(p) == ([(1, 0, 127, 1)],
                         f"{p}:byte {len(hdr) + 36}: polarity event y=128 outside the 128-row "
                         f"frame (AEDAT 3.0 rows count from the bottom)")
