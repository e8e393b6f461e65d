"""Decoding speed of the readers (a measurement, not a test).

``python -m evcollide.host.readers.bench [--events N] [--repeat R]`` synthesises word streams
of about N events at a high event rate (EVT 3.0: rows of VECT_12 / VECT_8 vectors, as a
sensor sends under load; EVT 2.0: one CD word an event), then reports the best of R runs of
the plain decoders on the whole stream and of a RawRecording streaming the same words from a
file in its default blocks, in million events per second. Then the same N random DAVIS240
events written as an AEDAT 2.0 file, a Prophesee DAT file, a ROS 1 bag and a ROS 2 bag (20,000
events a ``dvs_msgs/EventArray`` message), each read through ``open_recording(...).chunks()``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from evcollide.host.readers.evt import RawRecording, decode_evt2, decode_evt3

__all__ = ["evt2_words", "evt3_words", "write_formats", "main"]


def evt2_words(n: int, seed: int = 0) -> np.ndarray:
    """About ``n`` CD events over n / 20 us (20 Mev/s), with their TIME_HIGH words."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, max(1, n // 20), n))
    cd = ((rng.integers(0, 2, n).astype(np.uint32) << 28) | ((t & 63).astype(np.uint32) << 22)
          | (rng.integers(0, 1280, n).astype(np.uint32) << 11)
          | rng.integers(0, 720, n).astype(np.uint32))
    high = t >> 6
    new = np.flatnonzero(np.diff(high, prepend=-1) != 0)
    th = (0x8 << 28) | high[new].astype(np.uint32)
    return np.insert(cd, new, th).astype(np.uint32)


def evt3_words(n: int, seed: int = 0) -> np.ndarray:
    """About ``n`` events in groups ``TIME_LOW, ADDR_Y, VECT_BASE_X, VECT_12, VECT_8`` (half
    the vector bits set), with TIME_HIGH words where the high half of the time changes."""
    rng = np.random.default_rng(seed)
    g = max(1, n // 10)
    t = np.sort(rng.integers(0, max(1, g // 2), g))
    grp = np.empty((g, 5), dtype=np.uint16)
    grp[:, 0] = 0x6000 | (t & 0xFFF)
    grp[:, 1] = rng.integers(0, 720, g)
    grp[:, 2] = 0x3000 | (rng.integers(0, 2, g) << 11) | rng.integers(0, 1260, g)
    grp[:, 3] = 0x4000 | rng.integers(0, 4096, g)
    grp[:, 4] = 0x5000 | rng.integers(0, 256, g)
    flat = grp.reshape(-1)
    high = (t >> 12) & 0xFFF
    new = np.flatnonzero(np.diff(high, prepend=-1) != 0)
    return np.insert(flat, new * 5, (0x8000 | high[new]).astype(np.uint16)).astype(np.uint16)


def write_formats(folder: Path, n: int, seed: int = 0) -> dict[str, Path]:
    """``n`` random 240 x 180 events (1 M events/s) as ``aedat2``, ``dat``, ``rosbag`` (ROS 1)
    and ``rosbag2`` files in ``folder``, encoded here from the formats' layouts
    (docs/readers.md)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, max(1, n), n)).astype(np.int64)
    x = rng.integers(0, 240, n).astype(np.uint32)
    y = rng.integers(0, 180, n).astype(np.uint32)
    p = rng.integers(0, 2, n).astype(np.uint32)
    out = {}
    rec = np.empty(n, dtype=[("a", ">u4"), ("t", ">i4")])
    rec["a"] = ((179 - y) << 22) | ((239 - x) << 12) | (p << 11)   # jAER's mirrored axes
    rec["t"] = t
    out["aedat2"] = folder / "b.aedat"
    out["aedat2"].write_bytes(b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis."
                              b"DAVIS240C\r\n" + rec.tobytes())
    dat = np.empty(n, dtype=[("t", "<u4"), ("d", "<u4")])
    dat["t"] = t
    dat["d"] = x | (y << 14) | (p << 28)
    out["dat"] = folder / "b.dat"
    out["dat"].write_bytes(b"% Data file containing CD events.\n% Version 2\n% Width 240\n"
                           b"% Height 180\n" + bytes([0x0C, 8]) + dat.tobytes())
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS1_NOETIC)
    types = get_types_from_msg("uint16 x\nuint16 y\ntime ts\nbool polarity\n",
                               "dvs_msgs/msg/Event")
    types.update(get_types_from_msg("std_msgs/Header header\nuint32 height\nuint32 width\n"
                                    "dvs_msgs/Event[] events\n", "dvs_msgs/msg/EventArray"))
    store.register(types)
    ev = np.empty(n, dtype=[("x", "<u2"), ("y", "<u2"), ("s", "<u4"), ("ns", "<u4"),
                            ("p", "u1")])
    ev["x"], ev["y"], ev["p"] = x, y, p
    ev["s"], ev["ns"] = t // 1_000_000, t % 1_000_000 * 1000
    out["rosbag"] = folder / "b.bag"
    with Writer(out["rosbag"]) as w:
        conn = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=store)
        for k in range(0, n, 20_000):
            part = ev[k:k + 20_000]
            head = np.array([k, part["s"][0], part["ns"][0], 0, 180, 240, part.shape[0]],
                            dtype="<u4").tobytes()
            w.write(conn, int(t[k]) * 1000, head + part.tobytes())
    # the same messages as ROS 2 CDR (the first event 13 bytes, the others 16 with padding)
    from rosbags.rosbag2 import Writer as Writer2
    from evcollide.host.readers.rosbag import _ROS2_EVENT
    store2 = get_typestore(Stores.ROS2_HUMBLE)
    store2.register({**get_types_from_msg("uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\n"
                                          "bool polarity\n", "dvs_msgs/msg/Event"),
                     **get_types_from_msg("std_msgs/Header header\nuint32 height\nuint32 "
                                          "width\ndvs_msgs/Event[] events\n",
                                          "dvs_msgs/msg/EventArray")})
    out["rosbag2"] = folder / "b2"
    with Writer2(out["rosbag2"], version=8) as w:
        conn = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=store2)
        for k in range(0, n, 20_000):
            part = ev[k:k + 20_000]
            m = part.shape[0]
            head = b"\x00\x01\x00\x00" + np.array([part["s"][0], part["ns"][0], 1],
                                                   dtype="<u4").tobytes() + b"\0\0\0\0"
            head += np.array([180, 240, m], dtype="<u4").tobytes()
            first = part[:1].tobytes()
            rest = np.zeros(m - 1, dtype=_ROS2_EVENT)
            for f in ("x", "y", "p"):
                rest[f] = part[f][1:]
            rest["sec"], rest["nsec"] = part["s"][1:], part["ns"][1:]
            # a pad byte aligns the second x; the last event ends without its pad byte
            w.write(conn, int(t[k]) * 1000, head + first + b"\0" + rest.tobytes()[:-1])
    return out


def _best(fn, repeat: int) -> tuple[float, int]:
    best, count = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        count = fn()
        best = min(best, time.perf_counter() - t0)
    return best, count


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=4_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name, words, decode, header in (
                ("evt2", evt2_words(args.events), decode_evt2, b"% evt 2.0\n"),
                ("evt3", evt3_words(args.events), decode_evt3, b"% evt 3.0\n")):
            sec, n = _best(lambda: decode(words)[0].shape[0], args.repeat)
            print(f"{name} decode: {n} events from {words.shape[0]} words in {sec * 1e3:.1f} ms"
                  f" = {n / sec / 1e6:.1f} M events/s")
            path = Path(tmp) / f"{name}.raw"
            path.write_bytes(header + words.tobytes())
            rec = RawRecording(path)
            sec, n = _best(lambda: sum(c.events.shape[0] for c in rec.chunks()), args.repeat)
            print(f"{name} file reader: {n} events in {sec * 1e3:.1f} ms"
                  f" = {n / sec / 1e6:.1f} M events/s")
        from evcollide.host.readers import open_recording
        for name, path in write_formats(Path(tmp), args.events).items():
            rec = open_recording(path)
            sec, n = _best(lambda: sum(c.events.shape[0] for c in rec.chunks()), args.repeat)
            print(f"{name} file reader: {n} events in {sec * 1e3:.1f} ms"
                  f" = {n / sec / 1e6:.1f} M events/s")


if __name__ == "__main__":
    main()
