"""Readers against independent decoders (aedat, faery, expelliarmus, np.loadtxt, a per-word
reference of the EVT specifications), streaming, and the exact messages of bad input."""

from __future__ import annotations

import itertools
import shutil

import numpy as np
import pytest

from conftest import shared_file
from evcollide.golden.types import EVENT_DTYPE, make_events
from evcollide.host.errors import InputError
from evcollide.host.readers import (
    FORMATS, DecodeCounters, Evt2State, Evt3State, decode_evt2, decode_evt3, detect_format,
    open_recording, read_calib, read_imu,
)
from evcollide.host.readers.aedat4 import Aedat4Recording, walk_packets
from evcollide.host.readers.evt import (
    EVT3_TYPES, RawRecording, decode_evt3_indexed, read_raw_header,
)

AEDAT4 = ("dvxplorer_aedat4", "sample.aedat4")
EVT2 = ("prophesee_evt2", "evt2_sample.raw")
RPG_SLICES = ("boxes_rotation", "boxes_translation", "dynamic_translation", "poster_rotation",
              "poster_translation", "shapes_rotation", "shapes_translation")


def collect(rec, chunk_events=None):
    """All events and origins of a recording, concatenated; checks the chunk bound."""
    evs, origins = [], []
    chunks = rec.chunks() if chunk_events is None else rec.chunks(chunk_events)
    for c in chunks:
        if chunk_events is not None:
            assert c.events.shape[0] <= chunk_events, f"chunk of {c.events.shape[0]} events"
        assert c.events.dtype == EVENT_DTYPE and c.origin.shape == c.events.shape
        evs.append(c.events)
        origins.append(c.origin)
    if not evs:
        return np.zeros(0, EVENT_DTYPE), np.zeros(0, np.int64)
    return np.concatenate(evs), np.concatenate(origins)


def assert_events_equal(got, want, what=""):
    assert got.shape[0] == want.shape[0], f"{what}: {got.shape[0]} events, want {want.shape[0]}"
    for f in ("t", "x", "y", "p"):
        bad = np.flatnonzero(got[f].astype(np.int64) != want[f].astype(np.int64))
        assert bad.shape[0] == 0, (f"{what}: event {bad[0]} field {f}: {got[f][bad[0]]} != "
                                   f"{want[f][bad[0]]} ({bad.shape[0]} differ)")


def oracle_events(t, x, y, p):
    return make_events(np.asarray(t, np.int64), x, y, np.asarray(p).astype(np.uint8))


# --------------------------------------------------------------------------------------------
# AEDAT4


def test_aedat4_matches_aedat_package():
    import aedat

    path = shared_file(*AEDAT4)
    dec = aedat.Decoder(str(path))
    streams = dec.id_to_stream()
    sid = min(k for k, v in streams.items() if v["type"] == "events")
    parts = [pk["events"] for pk in dec if pk["stream_id"] == sid and "events" in pk]
    ref = np.concatenate(parts)
    rec = open_recording(path)
    assert rec.format == "aedat4" and rec.origin_kind == "byte"
    got, _ = collect(rec)
    assert_events_equal(got, oracle_events(ref["t"], ref["x"], ref["y"], ref["on"]), "aedat")
    assert (rec.width, rec.height) == (streams[sid]["width"], streams[sid]["height"]) == (320, 240)
    cam = rec.camera()
    assert (cam.width, cam.height) == (320, 240)


def test_aedat4_matches_faery():
    faery = pytest.importorskip("faery")
    path = shared_file(*AEDAT4)
    ref = np.concatenate(list(faery.events_stream_from_file(path)))
    got, _ = collect(open_recording(path))
    assert_events_equal(got, oracle_events(ref["t"], ref["x"], ref["y"], ref["on"]), "faery")


def test_aedat4_imu_in_rad_per_s():
    import aedat

    path = shared_file(*AEDAT4)
    dec = aedat.Decoder(str(path))
    sid = min(k for k, v in dec.id_to_stream().items() if v["type"] == "imus")
    ref = np.concatenate([pk["imus"] for pk in dec if pk["stream_id"] == sid and "imus" in pk])
    imu = open_recording(path).imu()
    assert len(imu) == ref.shape[0] == 475
    np.testing.assert_array_equal(imu.t_us, ref["t"].astype(np.int64))
    for i, c in enumerate("xyz"):
        want = ref[f"gyroscope_{c}"].astype(np.float64) * (np.pi / 180)
        np.testing.assert_array_equal(imu.gyro[:, i], want, err_msg=f"gyro {c}")
        np.testing.assert_array_equal(imu.accel[:, i], ref[f"accelerometer_{c}"], err_msg=c)
    # read_imu reads the same samples from the file, with an explicit clock offset
    shifted = read_imu(path, time_offset_us=-1000)
    np.testing.assert_array_equal(shifted.t_us, imu.t_us - 1000)
    np.testing.assert_array_equal(shifted.gyro, imu.gyro)
    assert shifted.source == imu.source == str(path) and imu.origin is None


def test_aedat4_origins_are_packet_offsets():
    faery = pytest.importorskip("faery")
    path = shared_file(*AEDAT4)
    rec = open_recording(path)
    got, origin = collect(rec)
    with faery.aedat.Decoder(path) as dec:
        defs = [d for d in dec.file_data_definitions() if d.track_id == rec.stream_id]
    # faery's byte_offset is the packet payload, after the 8-byte packet header
    want = np.repeat([d.byte_offset - 8 for d in defs], [d.elements_count for d in defs])
    np.testing.assert_array_equal(origin, want)
    offsets, ids = walk_packets(path)
    assert offsets.shape[0] == 118 and set(ids.tolist()) == {0, 2}
    assert rec.where(origin[0]) == f"{path}:byte 2334"


def test_aedat4_truncated(tmp_path):
    src = shared_file(*AEDAT4).read_bytes()
    p = tmp_path / "cut.aedat4"
    p.write_bytes(src[:500000])
    with pytest.raises(InputError) as e:
        open_recording(p)
    assert str(e.value) == (f"{p}:byte 494090: truncated AEDAT4 packet (stream 0 declares "
                            f"22957 bytes, 5902 present)")
    p.write_bytes(src[:100])
    with pytest.raises(InputError) as e:
        open_recording(p)
    assert str(e.value) == f"{p}: truncated AEDAT4 header (2316 bytes declared, 82 present)"


def test_aedat4_streams_packet_by_packet():
    rec = open_recording(shared_file(*AEDAT4))
    it = rec.chunks(10)
    first = next(it)
    assert first.events.shape[0] == 10
    assert rec.packets_read == 1, "the first chunk must come from the first packet alone"
    for _ in itertools.islice(it, 200):
        pass
    assert rec.packets_read < 10


# --------------------------------------------------------------------------------------------
# EVT 2.0 (shared sample) against expelliarmus and faery


def test_evt2_matches_expelliarmus_and_faery():
    expelliarmus = pytest.importorskip("expelliarmus")
    faery = pytest.importorskip("faery")
    path = shared_file(*EVT2)
    rec = open_recording(path)
    assert rec.format == "evt2" and (rec.width, rec.height) == (None, None)
    assert rec.camera() is None, "the sample's header states no geometry"
    got, origin = collect(rec)
    ex = expelliarmus.Wizard(encoding="evt2", fpath=path).read()
    assert_events_equal(got, oracle_events(ex["t"], ex["x"], ex["y"], ex["p"]), "expelliarmus")
    with faery.evt.Decoder(path, (640, 480), None) as dec:
        fa = np.concatenate([pk["events"] for pk in dec if "events" in pk])
    assert_events_equal(got, oracle_events(fa["t"], fa["x"], fa["y"], fa["on"]), "faery")
    c = rec.counters
    assert c.single_events == got.shape[0] == 539481
    assert (c.words_by_type[0], c.words_by_type[1], c.words_by_type[8]) == (171626, 367855, 3126)
    assert c.words == c.words_by_type.sum() == (path.stat().st_size - 164) // 4
    assert c.skipped == c.before_start == c.time_wraps == c.trailing_bytes == 0
    # each origin is the byte offset of a CD word holding that very event
    raw = np.frombuffer(path.read_bytes(), np.uint8)
    words = raw[origin[:, None] + np.arange(4)].copy().view("<u4")[:, 0]
    np.testing.assert_array_equal(words >> 28, got["p"])
    np.testing.assert_array_equal((words >> 11) & 0x7FF, got["x"])
    np.testing.assert_array_equal(words & 0x7FF, got["y"])


# --------------------------------------------------------------------------------------------
# per-word references of the specifications (independent of the vectorised decoders)


def ref_evt2(words):
    out, started, high, wraps = [], False, 0, 0
    for w in (int(v) for v in words):
        typ = w >> 28
        if not started:
            if typ != 0x8:
                continue
            started, high = True, w & 0x0FFFFFFF
            continue
        if typ == 0x8:
            v = w & 0x0FFFFFFF
            wraps += high - v >= 1 << 27
            high = v
        elif typ in (0, 1):
            t = (((wraps << 28) + high) << 6) + ((w >> 22) & 0x3F)
            out.append((t, (w >> 11) & 0x7FF, w & 0x7FF, typ))
    return out


def ref_evt3(words):
    out = []
    started, high, low, wraps, y, base, pol = False, 0, 0, 0, None, None, 0
    for w in (int(v) for v in words):
        typ = w >> 12
        if not started:
            if typ != 0x8:
                continue
            started, high = True, w & 0xFFF
            continue
        t = (wraps << 24) + (high << 12) + low
        if typ == 0x8:
            v = w & 0xFFF
            wraps += high - v >= 2048
            high = v
        elif typ == 0x6:
            low = w & 0xFFF
        elif typ == 0x0:
            y = w & 0x7FF
        elif typ == 0x2:
            if y is not None:
                out.append((t, w & 0x7FF, y, (w >> 11) & 1))
        elif typ == 0x3:
            base, pol = w & 0x7FF, (w >> 11) & 1
        elif typ in (0x4, 0x5):
            nbits = 12 if typ == 0x4 else 8
            if base is not None:
                if y is not None:
                    out += [(t, (base + b) & 0xFFFF, y, pol) for b in range(nbits) if w >> b & 1]
                base = (base + nbits) & 0xFFFF
    return out


def as_events(rows):
    if not rows:
        return np.zeros(0, EVENT_DTYPE)
    return oracle_events(*np.array(rows, dtype=np.int64).T)


def decode_in_chunks(decode, state0, words, size):
    state, evs, total = state0, [], DecodeCounters()
    for i in range(0, max(1, words.shape[0]), size):
        ev, state, cnt = decode(words[i:i + size], state)
        evs.append(ev)
        total = total + cnt
    return np.concatenate(evs), state, total


# EVT 3.0 word builders
def TH(v): return 0x8000 | v                                     # noqa: E704
def TL(v): return 0x6000 | v                                     # noqa: E704
def AY(y, orig=0): return (orig << 11) | y                       # noqa: E704
def AX(x, p): return 0x2000 | (p << 11) | x                      # noqa: E704
def BX(x, p): return 0x3000 | (p << 11) | x                      # noqa: E704
def V12(m): return 0x4000 | m                                    # noqa: E704
def V8(m): return 0x5000 | m                                     # noqa: E704


PAD = 0x9999


def random_evt3_words(rng, n):
    """Every word type, random payloads, TIME_HIGH mostly rising with wraps and steps back."""
    kinds = rng.choice(16, n, p=np.array([8, 1, 10, 6, 8, 6, 8, 1, 3, 1, 1, .5, .5, .5, 1, 1])
                       / 56.5)
    payload = rng.integers(0, 4096, n)
    words = (kinds << 12) | payload
    th = np.flatnonzero(kinds == 8)
    high = np.cumsum(rng.choice([0, 1, 1, 2, 300, -5], th.shape[0])) % 4096
    words[th] = 0x8000 | high
    words[kinds == 0] &= 0x0FFF if rng.random() < 0.5 else 0x07FF    # orig bit sometimes
    words[rng.random(n) < 0.01] = PAD
    return words.astype(np.uint16)


def random_evt2_words(rng, n):
    kinds = rng.choice([0, 1, 8, 0xA, 0xE, 0xF, 3], n, p=[.4, .4, .1, .025, .025, .025, .025])
    words = (kinds.astype(np.uint64) << 28) | rng.integers(0, 1 << 28, n).astype(np.uint64)
    th = np.flatnonzero(kinds == 8)
    high = np.cumsum(rng.choice([1, 1, 3, 1 << 26], th.shape[0])) % (1 << 28)
    words[th] = (8 << 28) | high.astype(np.uint64)
    return words.astype(np.uint32)


@pytest.mark.parametrize("seed", range(4))
def test_evt3_random_streams_match_reference_at_every_chunking(seed):
    rng = np.random.default_rng(seed)
    words = random_evt3_words(rng, 6000)
    want = as_events(ref_evt3(words))
    assert want.shape[0] > 1000
    results = []
    for size in (1, 2, 5, 7, 64, 1000, words.shape[0]):
        ws = words[:1200] if size < 5 else words      # tiny chunks: a prefix, for speed
        ref = want if size >= 5 else as_events(ref_evt3(ws))
        got, state, cnt = decode_in_chunks(decode_evt3, Evt3State(), ws, size)
        assert_events_equal(got, ref, f"seed {seed} chunk {size}")
        assert cnt.words == ws.shape[0] and cnt.events == ref.shape[0]
        if size >= 5:
            results.append((state, cnt.as_dict()))
    assert all(r == results[0] for r in results), "state and counters depend on the chunking"


@pytest.mark.parametrize("seed", range(3))
def test_evt2_random_streams_match_reference_at_every_chunking(seed):
    rng = np.random.default_rng(seed)
    words = random_evt2_words(rng, 5000)
    want = as_events(ref_evt2(words))
    assert want.shape[0] > 3000
    results = []
    for size in (1, 3, 7, 100, words.shape[0]):
        ws = words[:1000] if size < 5 else words      # tiny chunks: a prefix, for speed
        ref = want if size >= 5 else as_events(ref_evt2(ws))
        got, state, cnt = decode_in_chunks(decode_evt2, Evt2State(), ws, size)
        assert_events_equal(got, ref, f"seed {seed} chunk {size}")
        if size >= 5:
            results.append((state, cnt.as_dict()))
    assert all(r == results[0] for r in results), "state and counters depend on the chunking"
    assert results[0][1]["time_wraps"] > 0


HAND = [AY(5), AX(3, 1), TL(7), V12(0xFFF),                   # before the first TIME_HIGH
        TH(1), AX(9, 1),                                      # no row yet: orphan
        TL(100), AY(10, orig=1), AX(20, 1), TL(50), AX(21, 0),  # TIME_LOW steps back
        V8(0x01),                                             # no base yet: orphan
        BX(100, 1), V12(0b100000000101), V8(0b10000001),      # VECT_12 then VECT_8
        PAD, 0xA001, 0xE123, 0x7005, 0xF0AB, 0x1234,          # skipped words
        TL(4000), AY(11), AX(5, 0), V8(0x80),                 # base continues at 120
        TH(4095), TL(10), AX(6, 1), TH(0), TL(11), AX(7, 1),  # 24-bit wrap
        TH(3), AX(8, 0),                                      # TIME_HIGH keeps TIME_LOW
        TH(2), AX(9, 1)]                                      # small step back: no wrap
HAND_EVENTS = [  # (t, x, y, p)
    (4096 + 100, 20, 10, 1), (4096 + 50, 21, 10, 0),
    (4146, 100, 10, 1), (4146, 102, 10, 1), (4146, 111, 10, 1),
    (4146, 112, 10, 1), (4146, 119, 10, 1),
    (4096 + 4000, 5, 11, 0), (8096, 127, 11, 1),
    (4095 * 4096 + 10, 6, 11, 1), (2 ** 24 + 11, 7, 11, 1),
    (2 ** 24 + 3 * 4096 + 11, 8, 11, 0), (2 ** 24 + 2 * 4096 + 11, 9, 11, 1)]


def test_evt3_hand_built_stream_every_word_type():
    words = np.array(HAND, np.uint16)
    want = as_events(HAND_EVENTS)
    assert_events_equal(as_events(ref_evt3(words)), want, "reference")
    for size in range(1, len(HAND) + 1):
        got, state, cnt = decode_in_chunks(decode_evt3, Evt3State(), words, size)
        assert_events_equal(got, want, f"chunk {size}")
        assert cnt.as_dict(EVT3_TYPES) == {
            "before_start": 4, "skipped": 6, "triggers": 1, "unknown": 2, "single_events": 7,
            "vector_events": 6, "orphan_events": 2, "time_wraps": 1, "trailing_bytes": 0,
            "words_by_type": {"EVT_ADDR_Y": 3, "EVT_ADDR_X": 9, "VECT_BASE_X": 1, "VECT_12": 2,
                              "VECT_8": 3, "EVT_TIME_LOW": 6, "CONTINUED_4": 1,
                              "EVT_TIME_HIGH": 5, "0x1": 1, "0x9": 1, "EXT_TRIGGER": 1,
                              "OTHERS": 1, "CONTINUED_12": 1}}, f"chunk {size}"
        assert state == Evt3State(True, 2, 11, 1, 11, True, 128, 1, True), f"chunk {size}"
    _, wi, _, _ = decode_evt3_indexed(words)
    np.testing.assert_array_equal(wi, [8, 10, 13, 13, 13, 14, 14, 23, 24, 27, 30, 32, 34])


def test_evt3_chunk_boundaries_inside_vectors_and_between_time_words():
    words = np.array([TH(7), TL(1), AY(3), BX(0, 0), V12(0xFFF), V12(0xFFF), V8(0xFF),
                      TH(8), TL(2), V8(0xFF), TH(9), PAD, TL(3), AX(5, 1)], np.uint16)
    want = as_events(ref_evt3(words))
    assert want.shape[0] == 12 + 12 + 8 + 8 + 1
    np.testing.assert_array_equal(want["x"][:40], np.arange(40))
    for cut in range(words.shape[0] + 1):
        a, st, _ = decode_evt3(words[:cut])
        b, _, _ = decode_evt3(words[cut:], st)
        assert_events_equal(np.concatenate([a, b]), want, f"cut at word {cut}")


def raw_file(tmp_path, name, header: bytes, words: np.ndarray):
    p = tmp_path / name
    p.write_bytes(header + words.tobytes())
    return p


@pytest.mark.parametrize("suffix, version, size", [(".aedat4", None, (346, 260)),
                                                   (".raw", "evt2", (640, 480)),
                                                   (".raw", "evt3", (1280, 720))])
def test_faery_written_files_read_back(tmp_path, suffix, version, size):
    # what a user gets from `faery ... output file x.raw`: the time origin moved to 0 and the
    # original first timestamp in a `% t0` header line (EVT); AEDAT4 keeps the times
    faery = pytest.importorskip("faery")
    rng = np.random.default_rng(5)
    n = 4000
    ev = np.zeros(n, faery.EVENTS_DTYPE)
    ev["t"] = np.sort(rng.integers(1_500, 3_000_000, n))
    ev["x"], ev["y"] = rng.integers(0, size[0], n), rng.integers(0, size[1], n)
    ev["on"] = rng.random(n) < 0.5
    path = tmp_path / f"f{suffix}"
    faery.events_stream_from_array(ev, dimensions=size).to_file(
        str(path), **({"version": version} if version else {}))
    rec = open_recording(path)
    assert (rec.width, rec.height) == size
    got, _ = collect(rec)
    t0 = 0
    if version:
        assert rec.format == version and rec.header.t0_us == int(ev["t"][0]), rec.header
        t0 = rec.header.t0_us
    assert_events_equal(got, oracle_events(ev["t"] - t0, ev["x"], ev["y"], ev["on"]), "faery")


def test_evt3_faery_encoder_round_trip(tmp_path):
    faery = pytest.importorskip("faery")
    rng = np.random.default_rng(7)
    n = 60000
    # dense runs (vectors) and a gap: 40 s, so the 24-bit time wraps twice
    g = np.arange(n) // 6
    t = np.sort(rng.integers(0, 40_000_000, n // 6 + 1))[g]
    x = rng.integers(0, 1270, n // 6 + 1)[g] + np.arange(n) % 6
    y = rng.integers(0, 720, n // 6 + 1)[g]
    p = rng.integers(0, 2, n // 6 + 1)[g]
    keep = rng.random(n) < 0.8                           # holes in the runs
    ev = np.zeros(int(keep.sum()), faery.EVENTS_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["on"] = t[keep], x[keep], y[keep], p[keep]
    path = tmp_path / "f.raw"
    with faery.evt.Encoder(path, "evt3", False, (1280, 720), True) as enc:
        enc.write({"events": ev})
    rec = open_recording(path)
    assert (rec.format, rec.width, rec.height) == ("evt3", 1280, 720)
    got, origin = collect(rec)
    assert_events_equal(got, oracle_events(ev["t"], ev["x"], ev["y"], ev["on"]), "faery input")
    assert rec.counters.vector_events > 10000 and rec.counters.time_wraps == 2
    assert np.all(np.diff(origin) >= 0) and origin[0] >= rec.header.data_offset
    # the same words through the per-word reference
    words = np.fromfile(path, dtype="<u2", offset=rec.header.data_offset)
    assert_events_equal(got, as_events(ref_evt3(words)), "reference")


def test_evt3_expelliarmus_agrees_on_x_y_p(tmp_path):
    expelliarmus = pytest.importorskip("expelliarmus")
    faery = pytest.importorskip("faery")
    rng = np.random.default_rng(3)
    n = 20000
    ev = np.zeros(n, faery.EVENTS_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 2_000_000, n))
    ev["x"], ev["y"] = rng.integers(0, 1280, n), rng.integers(0, 720, n)
    ev["on"] = rng.integers(0, 2, n)
    path = tmp_path / "e.raw"
    with faery.evt.Encoder(path, "evt3", False, (1280, 720), True) as enc:
        enc.write({"events": ev})
    got, _ = collect(open_recording(path))
    ex = expelliarmus.Wizard(encoding="evt3", fpath=path).read()
    assert ex.shape[0] == got.shape[0]
    for f in ("x", "y", "p"):
        np.testing.assert_array_equal(ex[f].astype(np.int64), got[f], err_msg=f)
    # documented disagreement (docs/readers.md): expelliarmus 1.1.12 mis-decodes TIME_HIGH
    assert ex["t"][-1] > 1.5 * got["t"][-1]


def test_faery_disagreements_are_as_documented(tmp_path):
    """Pins what docs/readers.md says faery 0.7.1 does differently (fails if faery changes)."""
    faery = pytest.importorskip("faery")
    words = np.array([AY(5), AX(3, 1), TH(1), TL(100), AY(10), AX(20, 1), TL(50), AX(21, 0),
                      TH(2), AX(22, 1)], np.uint16)
    path = raw_file(tmp_path, "d.raw", b"% evt 3.0\n% geometry 1280x720\n", words)
    with faery.evt.Decoder(path, None, None) as dec:
        fa = np.concatenate([pk["events"] for pk in dec if "events" in pk])
    ours, _ = collect(open_recording(path))
    assert fa["t"].tolist() == [0, 4196, 4196, 8192]      # decodes before TIME_HIGH, holds,
    assert ours["t"].tolist() == [4196, 4146, 8242]       # and clears TIME_LOW on TIME_HIGH


def test_raw_headers_and_geometry(tmp_path):
    w3 = np.array([TH(0), TL(5), AY(2), AX(4, 1)], np.uint16)
    cases = [(b"% evt 3.0\n% geometry 640x480\n", ("evt3", 640, 480)),
             (b"% format EVT3;height=720;width=1280\n% end\n", ("evt3", 1280, 720)),
             (b"% Date x\n% evt 3.0\n", ("evt3", None, None))]
    for i, (hdr, want) in enumerate(cases):
        p = raw_file(tmp_path, f"h{i}.raw", hdr, w3)
        rec = open_recording(p)
        assert (rec.format, rec.width, rec.height) == want, hdr
        got, origin = collect(rec)
        assert got.tolist() == [(5, 4, 2, 1)] and origin.tolist() == [len(hdr) + 6], hdr
    w2 = np.array([0x80000001, (1 << 28) | (3 << 22) | (7 << 11) | 9], np.uint32)
    p = raw_file(tmp_path, "e2.raw", b"% format EVT2;width=640;height=480\n", w2)
    rec = open_recording(p)
    assert (rec.format, rec.width, rec.height) == ("evt2", 640, 480)
    assert collect(rec)[0].tolist() == [(64 + 3, 7, 9, 1)]
    # a data word that starts with '%' is not taken for a header line
    hdr = b"% evt 3.0\n"
    words = np.array([TH(0x25), AY(10), TL(1), AX(2, 0)], np.uint16)   # b"%\x80\n\0..."
    p = raw_file(tmp_path, "pct.raw", hdr, words)
    assert read_raw_header(p).data_offset == len(hdr)
    assert collect(open_recording(p))[0].tolist() == [(0x25 * 4096 + 1, 2, 10, 0)]


def test_raw_bad_headers(tmp_path):
    w = np.array([TH(0)], np.uint16).tobytes()
    p = tmp_path / "none.raw"
    p.write_bytes(b"% Date 2020\n% serial 1\n" + w)
    with pytest.raises(InputError) as e:
        open_recording(p)
    assert str(e.value) == (f"{p}: RAW header names no event format ('% evt 2.0', '% evt 3.0' "
                            f"or '% format EVT3'); give the format")
    p.write_bytes(b"% evt 4.0\n" + w)
    with pytest.raises(InputError) as e:
        open_recording(p)
    assert str(e.value) == f"{p}: RAW format 'evt 4.0' is not supported (evt2, evt21, evt3)"
    p.write_bytes(b"% format EVT21;width=640;height=480\n" + w)
    assert open_recording(p).format == "evt21"          # host/readers/faery_formats.py
    p.write_bytes(np.array([TH(0), TL(1), AY(2), AX(3, 0)], np.uint16).tobytes())
    with pytest.raises(InputError) as e:
        open_recording(p)
    assert str(e.value) == f"{p}: RAW file has no '%' header; give the format (evt2 or evt3)"
    rec = open_recording(p, "evt3")                        # a headerless file with a format
    assert collect(rec)[0].tolist() == [(1, 3, 2, 0)]


def test_raw_trailing_bytes_and_words_before_start(tmp_path):
    words = np.array([0x10000000, 0x80000002, 0x00400801, 0xA0000000, 0x30000000], np.uint32)
    p = raw_file(tmp_path, "t.raw", b"% evt 2.0\n", words)
    p.write_bytes(p.read_bytes() + b"\x01\x02")
    rec = open_recording(p)
    got, origin = collect(rec)
    assert got.tolist() == [(2 * 64 + 1, 1, 1, 0)] and origin.tolist() == [10 + 8]
    c = rec.counters
    assert (c.before_start, c.skipped, c.triggers, c.unknown, c.trailing_bytes) == (1, 2, 1, 1, 2)


# --------------------------------------------------------------------------------------------
# RPG text and the dissertation's text format


@pytest.mark.parametrize("seq", RPG_SLICES)
def test_rpg_events_match_loadtxt(seq):
    path = shared_file("rpg_ecd_slices", seq, "events.txt")
    ref = np.loadtxt(path)
    rec = open_recording(path)
    assert rec.format == "rpg" and rec.camera() is None
    got, lines = collect(rec)
    want = oracle_events(np.rint(ref[:, 0] * 1e6), ref[:, 1], ref[:, 2], ref[:, 3])
    assert_events_equal(got, want, seq)
    np.testing.assert_array_equal(lines, np.arange(1, ref.shape[0] + 1))
    calib = read_calib(path.parent / "calib.txt")
    c = np.loadtxt(path.parent / "calib.txt")
    assert [calib[k] for k in ("fx", "fy", "cx", "cy")] == c[:4].tolist()
    assert calib["dist"] == tuple(c[4:].tolist())


def test_rpg_folder_recording():
    folder = shared_file("rpg_ecd_slices", "boxes_rotation")
    rec = open_recording(folder)
    assert rec.format == "rpg" and rec.path == folder / "events.txt"
    ev, _ = collect(rec)
    cam = rec.camera()
    assert (cam.width, cam.height) == (int(ev["x"].max()) + 1, int(ev["y"].max()) + 1)
    assert cam.fx == 199.092366542 and cam.cy == 110.712660011
    assert cam.dist == (-0.368436311798, 0.150947243557, -0.000296130534385,
                        -0.000759431726241, 0.0)
    rec.width, rec.height = 240, 180                       # e.g. from --frame
    assert (rec.camera().width, rec.camera().height) == (240, 180)
    assert rec.imu() is None                               # the slices carry no imu.txt


def test_rpg_folder_with_imu(tmp_path):
    (tmp_path / "events.txt").write_text("0.000001 1 2 1\n0.000002 3 4 0\n")
    (tmp_path / "calib.txt").write_text("200 201 120 90\n")
    (tmp_path / "imu.txt").write_text("0.0000015 0.1 0.2 9.81 0.5 -0.25 0.125\n"
                                      "0.0000025 0 0 9.8 1e-3 2e-3 3e-3\n")
    rec = open_recording(tmp_path)
    imu = rec.imu()
    np.testing.assert_array_equal(imu.t_us, np.rint(np.array([1.5e-6, 2.5e-6]) * 1e6))
    np.testing.assert_array_equal(imu.gyro, [[0.5, -0.25, 0.125], [1e-3, 2e-3, 3e-3]])
    np.testing.assert_array_equal(imu.accel, [[0.1, 0.2, 9.81], [0, 0, 9.8]])
    cam = rec.camera()
    assert (cam.width, cam.height, cam.fx, cam.dist) == (4, 5, 200.0, None)
    np.testing.assert_array_equal(read_imu(tmp_path).t_us, imu.t_us)


def test_dissertation_text_variants(tmp_path):
    p = tmp_path / "events.csv"
    p.write_bytes(b"# recorded by hand\n\n1000 1 2 1\r\n1001,3,4,0\n  # indented comment\n"
                  b"\t1002  5\t6 -1\n1605537493718345 65535 0 1")
    rec = open_recording(p)
    assert rec.format == "dissertation" and detect_format(p) == "dissertation"
    got, lines = collect(rec)
    assert got.tolist() == [(1000, 1, 2, 1), (1001, 3, 4, 0), (1002, 5, 6, 0),
                            (1605537493718345, 65535, 0, 1)]
    assert lines.tolist() == [3, 4, 6, 7]
    assert rec.where(lines[2]) == f"{p}:6"
    # decided by content: seconds in a .csv are RPG
    q = tmp_path / "seconds.csv"
    q.write_text("1.5 1 2 1\n")
    assert open_recording(q).format == "rpg"


def test_rpg_seconds_to_microseconds(tmp_path):
    p = tmp_path / "e.txt"
    ts = ["49.006624999", "0.0000004", "1e-6", "3", "12345.678901234", "0.0000015"]
    p.write_text("".join(f"{t} 1 1 1\n" for t in ts))
    got, _ = collect(open_recording(p, "rpg"))
    assert got["t"].tolist() == [int(np.rint(float(t) * 1e6)) for t in ts]
    assert got["t"].tolist()[:5] == [49006625, 0, 1, 3000000, 12345678901]


@pytest.mark.parametrize("chunk", [1, 7, 1000, None])
def test_streaming_chunk_sizes_give_identical_events(chunk, tmp_path):
    cases = [shared_file(*AEDAT4), shared_file(*EVT2),
             shared_file("rpg_ecd_slices", "shapes_rotation", "events.txt")]
    diss = tmp_path / "d.txt"
    diss.write_text("".join(f"{1000 + i // 3} {i % 300} {i % 200} {i % 2}\n" for i in range(5000)))
    cases.append(diss)
    words = random_evt3_words(np.random.default_rng(11), 20000)
    cases.append(raw_file(tmp_path, "r3.raw", b"% evt 3.0\n", words))
    for path in cases:
        ref, ref_origin = collect(open_recording(path))
        rec = open_recording(path)
        rec.block_bytes = 4096                            # many blocks: text and RAW readers
        if chunk == 1:                                    # a prefix: 1-event chunks are slow
            parts = list(itertools.islice(rec.chunks(1), 3000))
            got = np.concatenate([c.events for c in parts])
            origin = np.concatenate([c.origin for c in parts])
            assert all(c.events.shape[0] == 1 for c in parts)
            ref, ref_origin = ref[:3000], ref_origin[:3000]
        else:
            got, origin = collect(rec, chunk)
        assert_events_equal(got, ref, f"{path.name} chunk {chunk}")
        np.testing.assert_array_equal(origin, ref_origin, err_msg=f"{path.name} origins")


def test_readers_read_lazily():
    for parts in (("rpg_ecd_slices", "poster_rotation", "events.txt"), EVT2):
        path = shared_file(*parts)
        rec = open_recording(path)
        rec.block_bytes = 4096
        it = rec.chunks(10)
        first = next(it)
        assert first.events.shape[0] == 10
        assert rec.bytes_read <= 4096 + 200 < path.stat().st_size // 100, (
            f"{path.name}: read {rec.bytes_read} bytes for the first chunk")
        n = 10 + sum(c.events.shape[0] for c in itertools.islice(it, 50))
        assert rec.bytes_read <= n * 40 + 4096 + 200 < path.stat().st_size // 10


# --------------------------------------------------------------------------------------------
# IMU and calibration files


def test_dissertation_imu(tmp_path):
    rng = np.random.default_rng(5)
    g = rng.normal(0, 2, (50, 3))
    t = 1_600_000_000_000_000 + np.arange(50) * 1250
    p = tmp_path / "imu_data.csv"
    p.write_text("# t_us gx gy gz\n" + "".join(
        f"{a} {b!r} {c!r} {d!r}\n" if i % 2 else f"{a},{b!r},{c!r},{d!r}\n"
        for i, (a, b, c, d) in enumerate(zip(t.tolist(), *g.T.tolist()))))
    imu = read_imu(p)
    np.testing.assert_array_equal(imu.t_us, t)
    np.testing.assert_array_equal(imu.gyro, g)                # bit-exact
    assert imu.accel is None
    np.testing.assert_array_equal(read_imu(p, "dissertation", time_offset_us=25).t_us, t + 25)
    np.testing.assert_array_equal(imu.origin, np.arange(2, 52))   # line numbers, for messages
    assert imu.source == str(p)


def test_imu_errors(tmp_path):
    p = tmp_path / "imu.csv"
    p.write_text("1000 0.1 0.2 0.3\n1001.5 0.1 0.2 0.3\n")
    with pytest.raises(InputError) as e:
        read_imu(p)
    assert str(e.value) == f"{p}:2: time t_us=1001.5 is not an integer below 2**53"
    p.write_text("1000 0.1 0.2 0.3\n1001 0.1 nan 0.3\n")
    with pytest.raises(InputError) as e:
        read_imu(p)
    assert str(e.value) == f"{p}:2: non-finite value"
    p.write_text("1000 0.1 0.2 0.3\n1001 0.1 0.2\n")
    with pytest.raises(InputError) as e:
        read_imu(p)
    assert str(e.value) == f"{p}:2: expected 4 numbers (t_us gx gy gz), got 3"
    p.write_text("1 2 3 4 5\n")
    with pytest.raises(InputError) as e:
        read_imu(p)
    assert str(e.value) == (f"{p}:1: expected 4 numbers (t_us gx gy gz) or 7 numbers "
                            f"(t ax ay az gx gy gz), got 5")
    with pytest.raises(InputError) as e:
        read_imu(p, time_offset_us=0.5)
    assert str(e.value) == "option time_offset_us: must be an integer, not 0.5"


def test_calib_errors(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("1 2 3 4 5\n")
    with pytest.raises(InputError) as e:
        read_calib(p)
    assert str(e.value) == f"{p}:1: expected 9 numbers (fx fy cx cy k1 k2 p1 p2 k3), got 5"
    p.write_text("1 2 3 4\n5 6 7 8\n")
    with pytest.raises(InputError) as e:
        read_calib(p)
    assert str(e.value) == f"{p}:2: expected one calibration line"


# --------------------------------------------------------------------------------------------
# bad input: exact messages


def write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


@pytest.mark.parametrize("name, text, message", [
    ("e.txt", "1 2 3 1\n2 3 4\n", "2: expected 4 numbers (t x y p), got 3"),
    ("e.txt", "# c\n1 2 3 1\n\n2 3 4 1 5\n", "4: expected 4 numbers (t x y p), got 5"),
    ("e.txt", "1 2 3 1\n2 3 x 1\n", "2: expected 4 integers (t x y p), got '2 3 x 1'"),
    ("e.txt", "1 2 3 1\n2.5 3 4 1\n", "2: expected 4 integers (t x y p), got '2.5 3 4 1'"),
    ("e.txt", "0.5 2 3 1\n0.6 3 4 1 # note\n", "2: expected 4 numbers (t x y p), got 6"),
    ("e.txt", "0.5 2 3 1\n0.6 3 4e 1\n", "2: expected 4 numbers (t x y p), got '0.6 3 4e 1'"),
    ("e.txt", "1 2 3 1\n2 3 4 2\n", "2: polarity must be 0, 1 or -1, got 2"),
    ("e.txt", "0.1 2 3 1\n0.2 3 4 0.5\n", "2: polarity must be 0, 1 or -1, got 0.5"),
    ("e.txt", "1 2 3 1\n2 -3 4 1\n", "2: negative coordinate x=-3"),
    ("e.txt", "1 2 3 1\n2 3 65536 1\n", "2: coordinate y=65536 exceeds 65535"),
    ("e.txt", "0.1 2 3 1\n0.2 2.5 3 1\n", "2: coordinate x=2.5 is not an integer"),
    ("e.txt", "0.1 2 3 1\nnan 2 3 1\n", "2: non-finite time nan"),
    ("e.txt", "inf 2 3 1\n", "1: non-finite time inf"),
    ("e.txt", "1 2 3 1\n99999999999999999999 2 3 1\n",
     "2: time out of range (int64 microseconds)"),
])
def test_bad_text_lines(tmp_path, name, text, message):
    p = write(tmp_path, name, text)
    with pytest.raises(InputError) as e:
        collect(open_recording(p))
    assert str(e.value) == f"{p}:{message}"


def test_bad_line_far_into_the_file(tmp_path):
    lines = [f"{i} {i % 100} {i % 50} 1\n" for i in range(20000)]
    lines[15432] = "15432 1 2\n"
    p = write(tmp_path, "big.txt", "".join(lines))
    rec = open_recording(p)
    rec.block_bytes = 1000                                  # the line is in a later block
    with pytest.raises(InputError) as e:
        collect(rec)
    assert str(e.value) == f"{p}:15433: expected 4 numbers (t x y p), got 3"
    lines[15432] = "15432 1 2 z\n"
    p.write_text("".join(lines))
    with pytest.raises(InputError) as e:
        collect(open_recording(p))                          # bisection inside one block
    assert str(e.value) == f"{p}:15433: expected 4 integers (t x y p), got '15432 1 2 z'"


def test_text_with_a_header_line(tmp_path):
    # CSV exports name their columns in a first line, in their own order: the header sets the
    # order (names case-insensitive, quoted or not), the time's unit is told from its values
    # (integers: us; decimals: s); --format dissertation reads the same; a bad value names
    # its line
    ev = [(100, 3, 4, 1), (250, 5, 6, 0), (400, 7, 8, 1)]
    expect = np.array(ev, dtype=EVENT_DTYPE)
    files = {
        "dv.csv": "timestamp,x,y,polarity\n" + "".join(f"{t},{x},{y},{p}\n" for t, x, y, p in ev),
        "mv.csv": "# exported\nx,y,p,t\n" + "".join(f"{x},{y},{p},{t}\n" for t, x, y, p in ev),
        "sec.txt": '"X" "Y" "T" "POL"\n' + "".join(f"{x} {y} {t * 1e-6:.6f} {p}\n"
                                                  for t, x, y, p in ev),
    }
    for name, text in files.items():
        p = write(tmp_path, name, text)
        assert detect_format(p) == ("rpg" if name == "sec.txt" else "dissertation"), name
        got = collect(open_recording(p))[0]
        assert np.array_equal(got, expect), (name, got)
    got = collect(open_recording(tmp_path / "dv.csv", "dissertation"))[0]
    assert np.array_equal(got, expect)
    p = write(tmp_path, "bad.csv", "x,y,p,t\n3,4,1,100\n5,6,2,200\n")
    with pytest.raises(InputError) as e:
        collect(open_recording(p))
    assert str(e.value) == f"{p}:3: polarity must be 0, 1 or -1, got 2"


def test_bad_files(tmp_path):
    cases = [
        (write(tmp_path, "empty.txt", b""), "{p}: file is empty"),
        (write(tmp_path, "c.txt", "# only\n\n# comments\n"),
         "{p}: no events (only comments and blank lines)"),
        (write(tmp_path, "blob.bin", bytes(range(256)) * 4),
         "{p}: unknown format (not AEDAT, RAW or DAT with a '%' header, Event Stream, HDF5, a "
         "ROS bag, or text 't x y p'); formats: dissertation, rpg, aedat4, aedat2, aedat3, "
         "evt2, evt3, evt21, dat, es, hdf5, rosbag"),
        (write(tmp_path, "hdr.txt", "t x y q\n1 2 3 1\n"),
         "{p}:1: header 't x y q' does not name the four event columns t, x, y, p (e.g. "
         "timestamp,x,y,polarity)"),
        (write(tmp_path, "words.txt", "a, b\n1 2 3 1\n"),
         "{p}:1: header 'a b' does not name the four event columns t, x, y, p (e.g. "
         "timestamp,x,y,polarity)"),
        (tmp_path / "missing.txt", "{p}: no such file"),
        (write(tmp_path, "fake.aedat4", b"#!AER-DAT4.0\r\n"), "{p}: truncated AEDAT4 header"),
    ]
    for p, message in cases:
        with pytest.raises(InputError) as e:
            open_recording(p)
        assert str(e.value) == message.format(p=p), p.name
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError) as e:
        open_recording(tmp_path / "folder")
    assert str(e.value) == f"{tmp_path / 'folder'}: folder has no events.txt"
    with pytest.raises(InputError) as e:
        open_recording(cases[3][0], "evt5")
    assert str(e.value) == ("option --format: must be one of dissertation, rpg, aedat4, "
                            "aedat2, aedat3, evt2, evt3, evt21, dat, es, hdf5, rosbag, not "
                            "'evt5'")
    assert collect(open_recording(cases[1][0], "dissertation"))[0].shape[0] == 0


def test_formats_and_detection(tmp_path):
    assert FORMATS == ("dissertation", "rpg", "aedat4", "aedat2", "aedat3", "evt2", "evt3",
                       "evt21", "dat", "es", "hdf5", "rosbag")
    assert detect_format(shared_file(*AEDAT4)) == "aedat4"
    assert detect_format(shared_file(*EVT2)) == "evt2"
    assert isinstance(open_recording(shared_file(*AEDAT4)), Aedat4Recording)
    p = raw_file(tmp_path, "x.raw", b"% evt 3.0\n", np.array([TH(0)], np.uint16))
    assert detect_format(p) == "evt3" and isinstance(open_recording(p), RawRecording)
    copy = tmp_path / "sample.txt"
    shutil.copy(shared_file(*AEDAT4), copy)
    assert open_recording(copy).format == "aedat4"         # content, not extension


def test_bench_formats_decode_alike(tmp_path):
    """The reader bench's AEDAT 2.0, DAT, ROS 1 and ROS 2 bag files, encoded from the formats'
    layouts, decode to the same events (cross-format check of four readers)."""
    from evcollide.host.readers.bench import write_formats
    files = write_formats(tmp_path, 50_000, seed=3)
    got = {k: collect(open_recording(p))[0] for k, p in files.items()}
    assert got["aedat2"].shape[0] == 50_000
    for k in ("dat", "rosbag", "rosbag2"):
        assert np.array_equal(got[k], got["aedat2"]), k
    assert open_recording(files["aedat2"]).format == "aedat2"
