"""DAT, EVT 2.1 and Event Stream readers (host/readers/faery_formats.py): files written with
faery's encoders (DAT, Event Stream) or word by word here (EVT 2.1, which faery 0.7.1 cannot
write), read back and compared field by field; for DAT also with faery's own decoder as the
oracle where faery is right (monotonic, in-frame files), and the cases where it is not (backward
steps, a coordinate outside the frame) pinned both ways; chunking, sniffing, large timestamps,
faery's behaviours that the module docstring relies on, and the exact messages of bad input."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.golden.types import EVENT_DTYPE, make_events
from evcollide.host.errors import InputError
from evcollide.host.readers.faery_formats import (
    FAERY_FORMATS, DatState, FaeryRecording, decode_dat, decode_evt21_indexed, sniff_faery,
)

faery = pytest.importorskip("faery")

U = np.uint64


def collect(rec, chunk_events=None):
    """All events and origins, concatenated; checks the chunk bound (every chunk but the last
    holds exactly chunk_events)."""
    evs, origins = [], []
    for c in rec.chunks() if chunk_events is None else rec.chunks(chunk_events):
        assert c.events.dtype == EVENT_DTYPE and c.origin.shape == c.events.shape
        evs.append(c.events)
        origins.append(c.origin)
    if chunk_events is not None:
        sizes = [e.shape[0] for e in evs]
        assert all(s == chunk_events for s in sizes[:-1]) and 0 < sizes[-1] <= chunk_events
    if not evs:
        return np.zeros(0, EVENT_DTYPE), np.zeros(0, np.int64)
    return np.concatenate(evs), np.concatenate(origins)


def collect_until_error(rec, chunk_events=1000):
    """(events yielded, the InputError) of a recording whose stream ends in an error."""
    got = []
    with pytest.raises(InputError) as err:
        for c in rec.chunks(chunk_events):
            got.append(c.events)
    return (np.concatenate(got) if got else np.zeros(0, EVENT_DTYPE)), str(err.value)


def assert_events_equal(got, want, what=""):
    assert got.shape[0] == want.shape[0], f"{what}: {got.shape[0]} events, want {want.shape[0]}"
    for f in ("t", "x", "y", "p"):
        bad = np.flatnonzero(got[f].astype(np.int64) != want[f].astype(np.int64))
        assert bad.shape[0] == 0, (f"{what}: event {bad[0]} field {f}: {got[f][bad[0]]} != "
                                   f"{want[f][bad[0]]} ({bad.shape[0]} differ)")


def faery_events(n, size, t_range, seed):
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, faery.EVENTS_DTYPE)
    ev["t"] = np.sort(rng.integers(*t_range, n))
    ev["x"], ev["y"] = rng.integers(0, size[0], n), rng.integers(0, size[1], n)
    ev["on"] = rng.random(n) < 0.5
    ev["x"][:2], ev["y"][:2] = (0, size[0] - 1), (0, size[1] - 1)      # the frame's corners
    return ev


def want_events(ev, t_shift=0):
    return make_events(ev["t"].astype(np.int64) - t_shift, ev["x"], ev["y"],
                       ev["on"].astype(np.uint8))


def write_faery(tmp_path, name, ev, size, **options):
    path = tmp_path / name
    faery.events_stream_from_array(ev.copy(), dimensions=size).to_file(str(path), **options)
    return path


# --------------------------------------------------------------------------------------------
# DAT


def dat_words(t, x, y, p, version=2):
    t, x, y, p = (np.asarray(v, dtype=np.uint64) for v in (t, x, y, p))
    if version == 1:
        return (p << U(49)) | (y << U(41)) | (x << U(32)) | (t & U(0xFFFFFFFF))
    return (p << U(60)) | (y << U(46)) | (x << U(32)) | (t & U(0xFFFFFFFF))


DAT_HEADER = b"% Data file containing CD events\n% Version 2\n% Width 640\n% Height 480\n"


def write_dat(tmp_path, name, words, header=DAT_HEADER, type_size=b"\x0c\x08"):
    path = tmp_path / name
    path.write_bytes(header + type_size + np.asarray(words, "<u8").tobytes())
    return path


def dat_origins(rec, n):
    """Byte offsets of the first n records: after the '%' lines and the type and size bytes."""
    return rec.header.data_offset + 2 + 8 * np.arange(n)


def faery_dat(path):
    """The oracle: faery's own DAT decoder, its "+ T0" taken off, polarity the field's bit 0."""
    with faery.dat.Decoder(path, None, None) as dec:
        raw = np.concatenate([pk for pk in dec if len(pk)])
    t0 = FaeryRecording(path).t0_us or 0
    return make_events(raw["t"].astype(np.int64) - t0, raw["x"], raw["y"], raw["payload"] & 1)


@pytest.mark.parametrize("version, size", [("dat2", (1280, 720)), ("dat1", (320, 240))])
def test_dat_faery_round_trip(tmp_path, version, size):
    # faery writes the first timestamp as `% T0` and the times from 0; it adds T0 back when it
    # decodes; we keep the file's own times and report T0
    ev = faery_events(20000, size, (5_000_000_000, 5_030_000_000), 1)
    path = write_faery(tmp_path, "f.dat", ev, size, version=version)
    assert sniff_faery(path) == "dat"
    rec = FaeryRecording(path)
    assert (rec.format, rec.origin_kind, rec.width, rec.height) == ("dat", "byte", *size)
    assert (rec.camera().width, rec.camera().height) == size
    assert rec.t0_us == int(ev["t"][0])
    got, origin = collect(rec)
    assert_events_equal(got, want_events(ev, rec.t0_us), version)
    assert_events_equal(got, faery_dat(path), f"{version} against faery")
    assert np.array_equal(origin, dat_origins(rec, ev.shape[0]))
    assert got["p"].min() == 0 and got["p"].max() == 1
    for n in (1, 7, 4096, 8192, 30000):                     # any chunking, the same events
        got_n, origin_n = collect(rec, n)
        assert_events_equal(got_n, got, f"chunk_events={n}")
        assert np.array_equal(origin_n, origin)
    for block in (8, 8 * 5 + 3, 8 * 8191):                  # any read size (rounded to 8)
        rec.block_bytes = block
        got_b, origin_b = collect(rec, 1000)
        assert_events_equal(got_b, got, f"block_bytes={block}")
        assert np.array_equal(origin_b, origin)
    with faery.dat.Decoder(path, None, None) as dec:        # faery's own "+ T0"
        raw = np.concatenate(list(dec))
    assert np.array_equal(raw["t"].astype(np.int64), ev["t"].astype(np.int64))


def test_dat_timestamps_past_2_32(tmp_path):
    # 32-bit stamps in the file, unwrapped: t crosses 2**32 us (71.6 min), here twice (the
    # first event before 2**32: no file tells the wraps before its first record; the last past
    # 2**33)
    ev = faery_events(5000, (640, 480), (2**32 - 40_000, 2**33 + 60_000), 2)
    ev["t"][[0, -1]] = 2**32 - 40_000, 2**33 + 50_000
    path = write_faery(tmp_path, "f.dat", ev, (640, 480), zero_t0=False)
    rec = FaeryRecording(path)
    assert rec.t0_us is None
    for block in (rec.block_bytes, 8 * 3):                  # wraps inside and across reads
        rec.block_bytes = block
        got, _ = collect(rec, 999)
        assert_events_equal(got, want_events(ev), f"past 2**32, block_bytes={block}")
        assert_events_equal(got, faery_dat(path), "past 2**32 against faery")
    assert got["t"][-1] > 2**33 and got["t"][0] < 2**32


def test_dat_toolbox_layout_and_no_frame(tmp_path):
    # the Gen1 / 1 Mpx datasets' toolbox: "Event2D" (type 0x00), polarity bit 28 of the data
    # word; a header without Width / Height states no frame
    t, x, y, p = [10, 20, 30], [303, 0, 5], [0, 239, 7], [1, 0, 1]
    words = dat_words(t, x, y, p)
    hdr = b"% Data file containing Event2D events.\n% Version 2\n% Date 2019-3-1 10:0:0\n"
    path = write_dat(tmp_path, "g.dat", words, hdr + b"% Height 240\n% Width 304\n", b"\0\x08")
    rec = FaeryRecording(path)
    assert (rec.width, rec.height) == (304, 240)
    assert collect(rec)[0].tolist() == list(zip(t, x, y, p))
    path = write_dat(tmp_path, "n.dat", words, b"% Version 2\n")
    rec = FaeryRecording(path)
    assert (rec.width, rec.height, rec.camera()) == (None, None, None)
    assert collect(rec)[0].tolist() == list(zip(t, x, y, p))


@pytest.mark.parametrize("lines, size", [
    (b"% geometry 346x260\n", (346, 260)),
    (b"% Width 640\n% Height 480\n% geometry 346x260\n", (346, 260)),   # the last one wins
    (b"% geometry 346x260\n% Width 640\n", (640, 260)),
    (b"% Width 70000\n% Height 480\n", None),              # not a u16: ignored
    (b"% Width 640\n% Width x\n% Height 480\n", (640, 480)),
    (b"% Width 640\n", None),                                # both sizes needed
    (b"% geometry 640 x 480\n", None)], ids=range(7))
def test_dat_frame_size_from_the_header(tmp_path, lines, size):
    # as faery reads the header (the oracle where it states a frame)
    path = write_dat(tmp_path, "s.dat", dat_words([1], [0], [0], [1]), b"% Version 2\n" + lines)
    rec = FaeryRecording(path)
    assert (rec.width, rec.height) == (size or (None, None))
    with faery.dat.Decoder(path, (1, 1), None) as dec:      # (1, 1): its "no frame" fallback
        assert tuple(dec.dimensions) == (size or (1, 1))


def test_decode_dat_layouts_and_splits():
    rng = np.random.default_rng(11)
    n = 3000
    steps = rng.integers(0, 2**30, n)                       # several wraps of 2**32
    steps[::7] = -rng.integers(1, 1000, steps[::7].shape[0])    # and steps back
    t = 10**6 + np.cumsum(steps)                            # every step under 2**31: t itself
    for version, (xb, yb) in ((2, (14, 14)), (1, (9, 8))):
        x, y = rng.integers(0, 2**xb, n), rng.integers(0, 2**yb, n)
        nib = rng.integers(0, 16, n)                         # the whole 4-bit polarity field
        words = dat_words(t, x, y, nib, version)
        ev, state = decode_dat(words, version=version)
        assert_events_equal(ev, make_events(t, x, y, nib & 1), f"DAT {version}")
        assert state == DatState(int(t[-1] % 2**32), int(t[-1] >> 32))
        assert state.wraps > 2 and np.any(np.diff(ev["t"]) < 0)
        cuts = np.sort(rng.integers(0, n, 20))
        parts, st = [], None
        for part in np.split(words, cuts):
            e, st = decode_dat(part, st, version)
            parts.append(e)
        assert_events_equal(np.concatenate(parts), ev, f"DAT {version} split")
        assert st == state
    with pytest.raises(ValueError, match="version must be 1 or 2, not 3"):
        decode_dat(words, version=3)


def test_dat_backward_steps_kept_as_stored(tmp_path):
    """The fixed behaviour, with faery 0.7.1's pinned beside it: a step back by less than 2**31
    (150 after 200) comes out as stored (faery holds the running maximum, 200); a larger step
    is a wrap (both); exactly 2**31 back is not (faery clamps it too)."""
    stamps = [100, 200, 150, 2**32 - 10, 5, 2**31 + 5, 5]
    path = write_dat(tmp_path, "b.dat", dat_words(stamps, [1, 2, 3, 4, 5, 6, 7], [9] * 7,
                                                  [1, 0, 1, 0, 1, 0, 1]))
    got, origin = collect(FaeryRecording(path))
    w = 2**32
    assert got["t"].tolist() == [100, 200, 150, w - 10, w + 5, w + 2**31 + 5, w + 5]
    assert origin.tolist() == list(range(len(DAT_HEADER) + 2, len(DAT_HEADER) + 2 + 7 * 8, 8))
    assert faery_dat(path)["t"].tolist() == [100, 200, 200, w - 10, w + 5, w + 2**31 + 5,
                                             w + 2**31 + 5]


# --------------------------------------------------------------------------------------------
# Event Stream


def test_es_dvs_faery_round_trip(tmp_path):
    # Event Stream stores y from the bottom; faery's encoder flips, so do we (row = h - 1 - y)
    size = (346, 260)
    ev = faery_events(20000, size, (1_000, 9_000_000), 3)
    path = write_faery(tmp_path, "f.es", ev, size, zero_t0=False)
    assert sniff_faery(path) == "es"
    rec = FaeryRecording(path)
    assert (rec.format, rec.origin_kind, rec.width, rec.height, rec.t0_us) == \
        ("es", "event", *size, None)
    got, origin = collect(rec)
    assert_events_equal(got, want_events(ev), "es")
    assert origin.tolist() == list(range(ev.shape[0]))
    for n in (1, 13, 20000, 50000):
        got_n, origin_n = collect(rec, n)
        assert_events_equal(got_n, got, f"chunk_events={n}")
        assert np.array_equal(origin_n, origin)
    with faery.es.Decoder(path, 0) as dec:                  # y as stored in the file
        raw = np.concatenate([pk for pk in dec if len(pk)])
    assert np.array_equal(raw["y"], size[1] - 1 - ev["y"])
    # faery's default zero_t0: times from 0, the first timestamp kept nowhere
    path = write_faery(tmp_path, "z.es", ev, size)
    assert_events_equal(collect(FaeryRecording(path))[0], want_events(ev, int(ev["t"][0])))


def test_es_atis_drops_exposure_events(tmp_path):
    a = np.zeros(5, [("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("exposure", "?"),
                     ("polarity", "?")])
    a["t"], a["x"], a["y"] = [1, 2, 300, 4000, 4001], [1, 2, 3, 4, 5], [5, 6, 7, 8, 239]
    a["exposure"], a["polarity"] = [0, 1, 0, 1, 0], [1, 0, 0, 1, 1]
    path = tmp_path / "a.es"
    with faery.es.Encoder(path, "atis", False, (320, 240)) as enc:
        enc.write(a)
    rec = FaeryRecording(path)
    got, origin = collect(rec)
    assert got.tolist() == [(1, 1, 234, 1), (300, 3, 232, 0), (4001, 5, 0, 1)]
    assert origin.tolist() == [0, 2, 4]                     # index among all ATIS events


# --------------------------------------------------------------------------------------------
# EVT 2.1 (written word by word: faery 0.7.1 has no EVT 2.1 encoder)


def evt21_runs(n_runs, seed, t_range):
    """Events in runs of one word each: same t, y, polarity and 32-pixel group, increasing x
    (the order the decoder gives)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(*t_range, n_runs))
    masks = rng.integers(1, 2**32, n_runs, dtype=np.uint64)
    masks[::3] = U(1) << rng.integers(0, 32, masks[::3].shape[0]).astype(np.uint64)
    base, y, p = rng.integers(0, 40, n_runs) * 32, rng.integers(0, 720, n_runs), \
        rng.integers(0, 2, n_runs)
    bits = ((masks[:, None] >> np.arange(32, dtype=np.uint64)) & U(1)).astype(bool)
    run, col = np.nonzero(bits)
    ev = make_events(t[run], base[run] + col, y[run], p[run])
    return ev, (t, base, y, p, masks)


def evt21_words(runs, legacy=False, extra=()):
    """TIME_HIGH where t >> 6 changes (28 bits kept: the 34-bit time wraps), one CD word a
    run; ``extra`` words (e.g. EXT_TRIGGER) after the first TIME_HIGH."""
    t, base, y, p, masks = (np.asarray(v).astype(np.uint64) for v in runs)
    high = (t >> U(6)) & U(0x0FFFFFFF)
    new = np.r_[True, high[1:] != high[:-1]]
    th = (U(0x8) << U(60)) | (high << U(32))
    cd = (p << U(60)) | ((t & U(63)) << U(54)) | (base << U(43)) | (y << U(32)) | masks
    words = np.stack([th, cd], axis=1)
    keep = np.stack([new, np.ones_like(new)], axis=1)
    words = words[keep]
    words = np.r_[words[:1], np.asarray(extra, np.uint64), words[1:]]
    if legacy:
        words = (words >> U(32)) | (words << U(32))
    return words


@pytest.mark.parametrize("header, legacy, size", [
    (b"% evt 2.1\n% geometry 640x480\n", False, (640, 480)),
    (b"% format EVT21;height=720;width=1280\n% end\n", False, (1280, 720)),
    (b"% format EVT21;height=720;width=1280;endianness=legacy\n% end\n", True, (1280, 720))],
    ids=["evt-2.1", "format-EVT21", "legacy"])
def test_evt21_round_trip(tmp_path, header, legacy, size):
    ev, runs = evt21_runs(3000, 4, (1_000, 5_000_000))
    trigger, unknown = U(0xA) << U(60), U(0x9) << U(60)
    words = evt21_words(runs, legacy, extra=[trigger, unknown])
    path = tmp_path / "e.raw"
    path.write_bytes(header + words.astype("<u8").tobytes())
    assert sniff_faery(path) == "evt21"
    rec = FaeryRecording(path)
    assert (rec.format, rec.origin_kind, rec.width, rec.height, rec.legacy) == \
        ("evt21", "byte", *size, legacy)
    got, origin = collect(rec)
    assert_events_equal(got, ev, header.decode())
    assert rec.counters.triggers == 1 and rec.counters.unknown == 1
    assert rec.counters.vector_events == ev.shape[0] > 3000
    # each origin is the byte offset of a CD word holding that event
    w = np.fromfile(path, "<u8", offset=len(header))
    w = (w >> U(32)) | (w << U(32)) if legacy else w
    cw = w[(origin - len(header)) // 8]
    assert np.all((origin - len(header)) % 8 == 0) and np.all(cw >> U(60) == got["p"])
    assert np.all((cw >> U(32)) & U(0x7FF) == got["y"])
    # the same events at any chunking and any read size (state carried across reads)
    rec.block_bytes = 8 * 5
    for n in (1, 32, 5000):
        got_n, origin_n = collect(rec, n)
        assert_events_equal(got_n, ev, f"chunk_events={n}")
        assert np.array_equal(origin_n, origin)


def test_evt21_timestamps_past_2_32_and_the_34_bit_wrap(tmp_path):
    ev, runs = evt21_runs(2000, 5, (2**34 - 3_000_000, 2**34 + 3_000_000))
    path = tmp_path / "w.raw"
    path.write_bytes(b"% evt 2.1\n% t0 1234\n" + evt21_words(runs).astype("<u8").tobytes())
    rec = FaeryRecording(path)
    got, _ = collect(rec, 777)
    assert_events_equal(got, ev, "34-bit wrap")
    assert got["t"][0] > 2**33 and got["t"][-1] > 2**34 and rec.counters.time_wraps == 1
    assert rec.t0_us == rec.header.t0_us == 1234           # reported, not applied


def test_evt21_words_before_the_first_time_high_are_dropped():
    cd = (U(1) << U(60)) | (U(5) << U(54)) | (U(0) << U(43)) | (U(3) << U(32)) | U(0b11)
    th = (U(0x8) << U(60)) | (U(2) << U(32))
    ev, wi, state, cnt = decode_evt21_indexed(np.array([cd, th, cd], np.uint64))
    assert ev.tolist() == [(133, 0, 3, 1), (133, 1, 3, 1)] and wi.tolist() == [2, 2]
    assert cnt.before_start == 1 and state.started and state.time_high == 2


def test_faery_has_no_evt21_decoder(tmp_path):
    """Pins why EVT 2.1 is decoded here: faery 0.7.1's decoder panics (todo!). When this
    fails, faery has learnt EVT 2.1: compare it with our decoding."""
    ev, runs = evt21_runs(10, 6, (0, 1000))
    path = tmp_path / "e.raw"
    path.write_bytes(b"% evt 2.1\n% geometry 1280x720\n" + evt21_words(runs).tobytes())
    with pytest.raises(BaseException, match="not yet implemented"):
        with faery.evt.Decoder(path, None, None) as dec:
            list(dec)


# --------------------------------------------------------------------------------------------
# sniffing


def test_sniff_faery(tmp_path):
    ev = faery_events(100, (640, 480), (0, 10_000), 7)
    cases = {
        "dat": write_faery(tmp_path, "a.dat", ev, (640, 480)),
        "es": write_faery(tmp_path, "a.es", ev, (640, 480)),
        "evt21": tmp_path / "a.raw",
        None: write_faery(tmp_path, "b.raw", ev, (640, 480), version="evt2"),
    }
    cases["evt21"].write_bytes(b"% format EVT21;height=480;width=640\n% end\n" + bytes(8))
    for want, path in cases.items():
        assert sniff_faery(path) == want, path
    others = {"e3.raw": b"% evt 3.0\n\x00\x80", "x.aedat4": b"#!AER-DAT4.0\r\n",
              "e.txt": b"0 1 2 1\n", "z.bin": b"", "d.dat": b"% Width 640\n\x0c\x08" + bytes(8)}
    for name, data in others.items():
        (tmp_path / name).write_bytes(data)
        assert sniff_faery(tmp_path / name) is None, name
    assert sniff_faery(tmp_path / "missing.dat") is None
    with pytest.raises(InputError, match=r"d.dat: not a DAT, EVT 2.1 RAW or Event Stream file"):
        FaeryRecording(tmp_path / "d.dat")
    rec = FaeryRecording(tmp_path / "d.dat", "dat")         # fmt overrides the sniffing
    assert collect(rec)[0].shape[0] == 1
    assert FAERY_FORMATS == ("dat", "evt21", "es")
    with pytest.raises(ValueError, match="fmt must be one of dat, evt21, es or None, not 'evt2'"):
        FaeryRecording(cases["dat"], "evt2")


def test_where(tmp_path):
    ev = faery_events(10, (640, 480), (0, 1000), 8)
    path = write_faery(tmp_path, "a.dat", ev, (640, 480))
    assert FaeryRecording(path).where(3) == f"{path}:byte 3"
    es = write_faery(tmp_path, "a.es", ev, (640, 480))
    assert FaeryRecording(es).where(3) == f"{es}:event 3"
    raw = tmp_path / "e.raw"
    raw.write_bytes(b"% evt 2.1\n" + bytes(8))
    assert FaeryRecording(raw).where(18) == f"{raw}:byte 18"


# --------------------------------------------------------------------------------------------
# bad input: exact messages; what was decoded before the fault is yielded first


def test_truncated_bodies(tmp_path):
    # faery 0.7.1 passes over a partial DAT record / Event Stream event silently
    ev = faery_events(3000, (640, 480), (0, 3_000_000), 9)
    for name, whole in (("t.dat", 8), ("t.es", 5)):
        path = write_faery(tmp_path, name, ev, (640, 480))
        path.write_bytes(path.read_bytes()[:-3])
        with (faery.dat.Decoder(path, None, None) if name.endswith("dat")
              else faery.es.Decoder(path, 0)) as dec:
            assert sum(len(pk) for pk in dec) == 2999       # no error from faery
        rec = FaeryRecording(path)
        for block in (rec.block_bytes, 8 * 1000):           # DAT: the last read ends partial
            rec.block_bytes = block
            got, msg = collect_until_error(rec)
            kind = "DAT" if whole == 8 else "Event Stream"
            where = f"byte {dat_origins(rec, 2999)[-1] + 8}" if whole == 8 else "event 2999"
            assert msg == (f"{path}:{where}: truncated {kind} file (the last event has "
                           f"{whole - 3} of {whole} bytes)")
            assert_events_equal(got, want_events(ev[:2999], int(ev["t"][0])), name)
    _, runs = evt21_runs(100, 10, (0, 100_000))
    words = evt21_words(runs)
    path = tmp_path / "t.raw"
    path.write_bytes(b"% evt 2.1\n" + words.tobytes()[:-3])
    got, msg = collect_until_error(FaeryRecording(path))
    off = 10 + 8 * (words.shape[0] - 1)
    assert msg == f"{path}:byte {off}: truncated EVT 2.1 file (the last word has 5 of 8 bytes)"
    assert got.shape[0] > 0


def test_corrupt_and_truncated_headers(tmp_path):
    cases = [
        ("v.dat", DAT_HEADER.replace(b"Version 2", b"Version 3") + b"\x0c\x08",
         "DAT version '3' is not supported (1, 2)"),
        ("b.dat", DAT_HEADER + b"% Width \xff\n\x0c\x08",
         "corrupt DAT header (a '%' line holds bytes that are not ASCII text)"),
        ("h.dat", DAT_HEADER + b"% Heig", "truncated DAT header (the last '%' line has no end)"),
        ("s.dat", DAT_HEADER + b"\x0c", "truncated DAT header (no event type and size bytes "
                                        "after the '%' lines)"),
        ("tr.dat", DAT_HEADER + b"\x0e\x08" + bytes(8),
         "DAT file holds external trigger events (type 0x0E), not CD events"),
        ("ty.dat", DAT_HEADER + b"\x07\x08", "DAT event type 0x07 is not supported (0x00 2D, "
                                             "0x0C CD)"),
        ("sz.dat", DAT_HEADER + b"\x0c\x10", "DAT event size 16 is not supported (8)"),
        ("v.es", b"Event Stream\x01\x00\x00\x01", "Event Stream version 1.0.0 is not "
                                                  "supported (2.x)"),
        ("c.es", b"Event Stream\x02\x00\x00\x04\x40\x01\xf0\x00",
         "Event Stream type 'color' is not supported (dvs, atis)"),
        ("h.es", b"Event Stream\x02\x00\x00\x01\x40", "truncated Event Stream header (17 of "
                                                      "20 bytes)"),
        ("e.raw", b"% format EVT21;endianness=big\n" + bytes(8),
         "EVT 2.1 endianness 'big' is not supported (little, legacy)"),
    ]
    for name, data, msg in cases:
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(InputError) as err:
            FaeryRecording(path)
        assert str(err.value) == f"{path}: {msg}", name
    (tmp_path / "empty.es").write_bytes(b"")
    with pytest.raises(InputError, match=r"empty.es: file is empty$"):
        FaeryRecording(tmp_path / "empty.es")


def test_dat_coordinate_outside_the_frame(tmp_path):
    # the culprit's byte is named after all the events before it; faery 0.7.1 (pinned below)
    # rejects the whole 8192-record read holding it: 808 events before it lost
    n = 10000
    x, y = np.arange(n) % 640, np.arange(n) % 480
    for k, field, value in ((9000, x, 700), (0, x, 640), (5, y, 480), (n - 1, y, 4000)):
        xk, yk = x.copy(), y.copy()
        (xk if field is x else yk)[k] = value
        path = write_dat(tmp_path, f"x{k}.dat", dat_words(np.arange(n), xk, yk, np.arange(n) % 2))
        rec = FaeryRecording(path)
        for block in (rec.block_bytes, 8 * 1000, 8):
            rec.block_bytes = block
            got, msg = collect_until_error(rec, 333)
            assert msg == (f"{path}:byte {dat_origins(rec, k + 1)[-1]}: event x={xk[k]} "
                           f"y={yk[k]} is outside the 640x480 frame of the DAT header"), block
            assert got["t"].tolist() == list(range(k)), (k, block)
        if k == 9000:
            got = []
            with pytest.raises(RuntimeError, match=r"x overflow \(x=700 must be strictly "
                                                   r"smaller than width=640\)"):
                with faery.dat.Decoder(path, None, None) as dec:
                    for pk in dec:
                        got.append(pk)
            assert sum(len(pk) for pk in got) == 8192 == k - 808


def test_es_coordinate_outside_the_frame(tmp_path):
    n = 20000
    x = np.arange(n) % 320
    x[-1] = 700
    body = np.zeros((n, 5), np.uint8)
    body[:, 0] = 2 << 1 | 1                                 # dt 2 us, on
    body[:, 1:3] = x.astype("<u2").view(np.uint8).reshape(n, 2)
    body[:, 3:5] = (np.arange(n) % 240).astype("<u2").view(np.uint8).reshape(n, 2)
    path = tmp_path / "x.es"
    path.write_bytes(b"Event Stream\x02\x00\x00\x01\x40\x01\xf0\x00" + body.tobytes())
    got, msg = collect_until_error(FaeryRecording(path), 1000)
    k = got.shape[0]
    assert 0 < k < n - 1 and got["t"].tolist() == list(range(2, 2 * k + 1, 2))
    assert msg == (f"{path}:event {k}: Event Stream data cannot be decoded from this event on "
                   f"(x overflow (x=700 must be strictly smaller than width=320))")
